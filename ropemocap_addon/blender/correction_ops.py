"""Fixing what the tracker got wrong: swap two traces, give a fragment to a trace (or take it off the rope),
mark samples as not observed, track again from a frame, and the corrections' file.

Each operator adds absolute statements (core.corrections) to the take's stored corrections, applies all
of them to the stored tracker result (result_store) and rebuilds the rope and character from it, so undo,
save/reload and a later Track Rope all see the same list. The work is in :func:`correct`; the operators
pass what the user chose and report. A problem the user can fix is one ERROR report, nothing changed.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..core import corrections as cx
from ..core.tracker.api import OBSERVED
from . import marker_slots, result_store, session_store, tags, timeline
from .track_ops import UserError, _frame_index, _take, params_from, show_result


class State:
    """What a correction works on, gathered from the scene: the take, its points, the stored result with and
    without the stored corrections, and the current frame's index."""

    def __init__(self, context, apply: bool = True):
        self.take = _take(context)
        try:
            self.session, self.options = session_store.load(self.take)
            if apply:
                self.result, self.raw, self.fixes = result_store.corrected(self.take, self.session)
            else:  # (Clear Corrections: it must work even when the stored ones no longer fit the take)
                self.raw = self.result = result_store.load_result(self.take, self.session)
                self.fixes = []
        except (LookupError, cx.CorrectionError) as exc:
            raise UserError(f"{exc}; Clear Corrections forgets them" if isinstance(exc, cx.CorrectionError)
                            else str(exc)) from exc
        self.scene_frame = context.scene.frame_current
        self.k = _frame_index(self.session, self.options, self.scene_frame)

    def capture(self, k: int) -> int:
        return int(self.session.frame_numbers[k])

    def scene_frame_of(self, k: int) -> int:
        return int(self.session.frame_numbers[k] - self.session.frame_numbers[0]) + int(self.options["start_frame"])

    def frame_index(self, scene_frame: int) -> int:
        return _frame_index(self.session, self.options, scene_frame)


def correct(context, state: State, new, *, raw=None) -> str:
    """Add the statements `new` to the take's corrections, apply them all to the stored result (or `raw`, a
    new uncorrected result, stored too) and rebuild; returns the report line. Nothing is stored when the
    statements do not fit the take."""
    fixes = [*state.fixes, *new]
    base = state.raw if raw is None else raw
    try:
        result = cx.apply(state.session, base, fixes, source=f"the corrections of take '{state.take.name}'")
    except cx.CorrectionError as exc:
        raise UserError(str(exc)) from exc
    if raw is not None:
        result_store.save_result(state.take, raw)
    result_store.save_corrections(state.take, fixes, traces=base.n_traces)
    same_character = np.array_equal(result.point_track, state.result.point_track)
    line = show_result(context, state.take, state.session, state.options, result, raw=base, hide_raw=False,
                       keep_character=same_character)
    context.scene.frame_set(context.scene.frame_current)
    return line


def trace_number(ob) -> int | None:
    """The trace index of a rope trace empty (0 = the higher end), or None for another object."""
    return int(ob["ropemocap_trace"]) if tags.role_of(ob) == "rope_trace" and "ropemocap_trace" in ob else None


def active_trace(context, state: State, given: int) -> int:
    """The trace to work on: `given` (1-based, 0 = choose), else the active object when it is a trace of the
    take, else the one active in the panel's results list."""
    r = state.raw.n_traces
    if given:
        if not 1 <= given <= r:
            raise UserError(f"trace {given} does not exist: the take has traces 1-{r}")
        return given - 1
    ob = context.active_object
    if ob is not None and tags.take_of(ob) == state.take and trace_number(ob) is not None:
        return trace_number(ob)
    props = context.scene.ropemocap
    if 0 <= props.results_index < len(props.results) and props.results[props.results_index].trace_object:
        j = trace_number(props.results[props.results_index].trace_object)
        if j is not None:
            return j
    raise UserError("no rope trace chosen: click a rope trace empty (or pick one in the Results list)")


def _frames_note(state, k_from, k_to):
    a, b = state.scene_frame_of(k_from), state.scene_frame_of(k_to)
    return (f"frame {timeline.take_frame_text(state.take, a)}" if a == b else
            f"frames {timeline.take_frame_text(state.take, a)}-{timeline.take_frame_text(state.take, b)}")


class _CorrectionOperator:
    bl_options = {'REGISTER', 'UNDO'}

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "ropemocap", None)
        return props is not None and tags.is_take(props.take) and result_store.has_result(props.take)

    #: whether the stored corrections are applied before the operator runs
    applies_stored = True

    def execute(self, context):
        try:
            state = State(context, apply=self.applies_stored)
            line = self.run(context, state)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, line)
        return {'FINISHED'}


# --- swap -------------------------------------------------------------------------------------------------------

def swap_traces(context, state: State, a: int, b: int, scene_frame_to: int = 0) -> str:
    if a == b:
        raise UserError(f"trace {a + 1} twice: choose two different rope traces")
    k = state.k
    res = state.result
    if not (res.rope_status[k, a] == OBSERVED and res.rope_status[k, b] == OBSERVED):
        unseen = [str(j + 1) for j in (a, b) if res.rope_status[k, j] != OBSERVED]
        raise UserError(f"trace {', '.join(unseen)} has no real marker at frame "
                        f"{timeline.take_frame_text(state.take, state.scene_frame)}: swap at a frame where both "
                        "traces are seen")
    k_to = state.frame_index(scene_frame_to) if scene_frame_to else cx.both_observed_run_end(res, a, b, k)
    if k_to < k:
        raise UserError(f"frame {scene_frame_to} is before the current frame: give a later last frame")
    new = cx.swap(state.session, res, a, b, k, k_to)
    line = correct(context, state, new)
    return f"traces {a + 1} and {b + 1} swapped on {_frames_note(state, k, k_to)}. {line}"


class ROPEMOCAP_OT_swap_traces(_CorrectionOperator, bpy.types.Operator):
    """Exchange two rope traces' markers from the current frame to the end of the run where both are seen
    (a tracker's swap fixed); the rope and the character are rebuilt"""

    bl_idname = "ropemocap.swap_traces"
    bl_label = "Swap Traces"

    trace_a: IntProperty(name="Trace A", default=0, min=0,
                         description="First trace (1 = the rope's higher end); 0: the selected trace empties")
    trace_b: IntProperty(name="Trace B", default=0, min=0,
                         description="Second trace; 0: the selected trace empties")
    frame_end: IntProperty(name="Last Frame", default=0, min=0,
                           description="Last scene frame to swap; 0: to the end of the run where both are seen")

    def run(self, context, state):
        if self.trace_a and self.trace_b:
            a, b = active_trace(context, state, self.trace_a), active_trace(context, state, self.trace_b)
        else:
            chosen = sorted({trace_number(ob) for ob in context.selected_objects
                             if tags.take_of(ob) == state.take and trace_number(ob) is not None})
            if len(chosen) != 2:
                raise UserError(f"{len(chosen)} rope trace empties selected: select exactly the two traces to swap "
                                "(click one, shift-click the other)")
            a, b = chosen
        return swap_traces(context, state, a, b, self.frame_end)


# --- a fragment onto a trace, or off the rope ----------------------------------------------------------------------

def chosen_point(context, state: State, fragment: str = "") -> int:
    """The point the animator means at the current frame: fragment `fragment` (its name), else the selected
    raw marker empty's fragment, else the selected character empty's point. Its index in the take's points."""
    s, k = state.session, state.k
    lo, hi = int(s.offsets[k]), int(s.offsets[k + 1])
    if fragment:
        if s.fragment_ids is None or fragment not in s.fragment_names:
            raise UserError(f"the take has no fragment named '{fragment}'")
        fid = s.fragment_names.index(fragment)
        hit = np.flatnonzero(s.fragment_ids[lo:hi] == fid)
        if not len(hit):
            raise UserError(f"fragment '{fragment}' has no marker at frame "
                            f"{timeline.take_frame_text(state.take, state.scene_frame)}")
        return lo + int(hit[0])
    candidates = [ob for ob in context.selected_objects if tags.take_of(ob) == state.take
                  and tags.role_of(ob) in ("marker", "character_marker")]
    if context.active_object in candidates:
        candidates = [context.active_object] + [ob for ob in candidates if ob != context.active_object]
    for ob in candidates:
        if tags.role_of(ob) == "marker" and s.fragment_ids is not None:
            fid = marker_slots.fragment_at(s, session_store.fragment_lanes(state.take), k).get(
                int(ob.get("ropemocap_lane", -1)))
            if fid is not None:
                return lo + int(np.flatnonzero(s.fragment_ids[lo:hi] == fid)[0])
        elif tags.role_of(ob) == "character_marker":
            hit = np.flatnonzero(state.result.point_track[lo:hi] == int(ob.get("ropemocap_trajectory", -9)))
            if len(hit):
                return lo + int(hit[0])
    raise UserError(f"no marker chosen at frame {timeline.take_frame_text(state.take, state.scene_frame)}: select "
                    "the marker to use (a raw marker empty, Raw Markers shows them, or a character empty) that is "
                    "visible at this frame, then the rope trace last (active)")


def fragment_end(state: State, p: int, scene_frame_to: int) -> int:
    """The last frame index to assign point p's fragment over: `scene_frame_to`, else its fragment's last frame."""
    s = state.session
    if scene_frame_to:
        k_to = state.frame_index(scene_frame_to)
        if k_to < state.k:
            raise UserError(f"frame {scene_frame_to} is before the current frame: give a later last frame")
        return k_to
    if s.fragment_ids is None or s.fragment_ids[p] < 0:
        return state.k
    hits = np.flatnonzero(s.fragment_ids[int(s.offsets[state.k]):] == s.fragment_ids[p])
    last_point = int(s.offsets[state.k]) + int(hits[-1])
    return int(np.searchsorted(s.offsets, last_point, side="right") - 1)


def assign_fragment(context, state: State, trace: int | None, *, off_rope=False, fragment="", scene_frame_to=0):
    p = chosen_point(context, state, fragment)
    k_to = fragment_end(state, p, scene_frame_to)
    frame, name, xyz = cx.point_identity(state.session, p)
    last = state.capture(k_to)
    if name is None:
        last = frame  # a point without a fragment is one frame's
        k_to = state.k
    what = name or "the marker"
    if off_rope:
        line = correct(context, state, [cx.Unassign(frame, last, name, xyz)])
        return f"{what} taken off the rope on {_frames_note(state, state.k, k_to)}. {line}"
    line = correct(context, state, [cx.Assign(trace, frame, last, name, xyz)])
    return f"{what} is trace {trace + 1} on {_frames_note(state, state.k, k_to)}. {line}"


class ROPEMOCAP_OT_assign_fragment(_CorrectionOperator, bpy.types.Operator):
    """Make the selected marker (a raw marker or character empty) part of the active rope trace from the
    current frame on, or take it off the rope back to the character; the trace's other samples there are
    estimated again"""

    bl_idname = "ropemocap.assign_fragment"
    bl_label = "Assign Marker to Trace"

    action: EnumProperty(name="Action", default="ASSIGN",
                         items=[("ASSIGN", "Assign to Trace", "The marker becomes the active rope trace"),
                                ("UNASSIGN", "Off the Rope", "The marker is no rope marker: it goes back to the "
                                                            "character")],
                         description="Give the marker to the trace, or take it off the rope")
    trace: IntProperty(name="Trace", default=0, min=0,
                       description="The rope trace (1 = the rope's higher end); 0: the active trace empty")
    fragment: StringProperty(name="Fragment", default="",
                             description="The marker's name in the capture file; empty: the selected marker empty")
    frame_end: IntProperty(name="Last Frame", default=0, min=0,
                           description="Last scene frame; 0: to the end of the marker's fragment")

    def run(self, context, state):
        if self.action == "UNASSIGN":
            return assign_fragment(context, state, None, off_rope=True, fragment=self.fragment,
                                   scene_frame_to=self.frame_end)
        return assign_fragment(context, state, active_trace(context, state, self.trace), fragment=self.fragment,
                               scene_frame_to=self.frame_end)


# --- not observed ---------------------------------------------------------------------------------------------------

def delete_samples(context, state: State, trace: int, scene_from: int, scene_to: int) -> str:
    k_from = state.frame_index(scene_from) if scene_from else state.k
    k_to = state.frame_index(scene_to) if scene_to else k_from
    if k_to < k_from:
        raise UserError(f"the last frame ({scene_to}) is before the first ({scene_from or state.scene_frame})")
    line = correct(context, state, [cx.NotObserved(trace, state.capture(k_from), state.capture(k_to))])
    return f"trace {trace + 1} not observed on {_frames_note(state, k_from, k_to)} (repaired). {line}"


class ROPEMOCAP_OT_delete_samples(_CorrectionOperator, bpy.types.Operator):
    """Mark the active rope trace's samples in a frame range as not observed (a ghost taken as rope): the
    gap is repaired from the rope around it"""

    bl_idname = "ropemocap.delete_samples"
    bl_label = "Delete Samples"

    trace: IntProperty(name="Trace", default=0, min=0,
                       description="The rope trace (1 = the rope's higher end); 0: the active trace empty")
    frame_start: IntProperty(name="First Frame", default=0, min=0,
                             description="First scene frame; 0: the current frame")
    frame_end: IntProperty(name="Last Frame", default=0, min=0,
                           description="Last scene frame; 0: the first frame (one frame)")

    def run(self, context, state):
        return delete_samples(context, state, active_trace(context, state, self.trace), self.frame_start,
                              self.frame_end)


# --- track again from the current frame -------------------------------------------------------------------------------

def retrack_from_frame(context, state: State, progress=None) -> str:
    params = params_from(context.scene.ropemocap)
    try:
        new_raw = cx.retrack_from(state.session, state.raw, state.k, params, progress=progress, start=state.result)
    except cx.CorrectionError as exc:
        raise UserError(str(exc)) from exc
    except Exception as exc:  # noqa: BLE001 - the tracker's refusals (TrackError) are the user's to read
        if type(exc).__name__ in ("TrackError", "Cancelled"):
            raise UserError(f"re-tracking failed: {exc}") from exc
        raise
    line = correct(context, state, [], raw=new_raw)
    return (f"tracked again from frame {timeline.take_frame_text(state.take, state.scene_frame)} "
            f"({len(state.fixes)} correction(s) kept). {line}")


class ROPEMOCAP_OT_retrack_from_frame(_CorrectionOperator, bpy.types.Operator):
    """Track the rope again from the current frame on, starting from the traces' markers here (every trace
    must be seen); the earlier frames and every correction are kept"""

    bl_idname = "ropemocap.retrack_from_frame"
    bl_label = "Re-track from Frame"

    def run(self, context, state):
        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        try:
            return retrack_from_frame(context, state, progress=lambda f: wm.progress_update(f) or True)
        finally:
            wm.progress_end()


# --- the list: clear, export, import ------------------------------------------------------------------------------

class ROPEMOCAP_OT_clear_corrections(_CorrectionOperator, bpy.types.Operator):
    """Forget every correction of the take: the rope goes back to what the tracker found"""

    bl_idname = "ropemocap.clear_corrections"
    bl_label = "Clear Corrections"
    applies_stored = False

    def run(self, context, state):
        try:
            n = str(len(result_store.load_corrections(state.take)))
        except cx.CorrectionError:
            n = "the unreadable"
        line = correct(context, state, [])
        return f"{n} correction(s) cleared. {line}"


class ROPEMOCAP_OT_export_corrections(bpy.types.Operator, ExportHelper):
    """Write the take's corrections as a small JSON file (track ... --corrections FILE applies them)"""

    bl_idname = "ropemocap.export_corrections"
    bl_label = "Export Corrections"
    bl_options = {'REGISTER'}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    @classmethod
    def poll(cls, context):
        return _CorrectionOperator.poll.__func__(cls, context)

    def execute(self, context):
        try:
            take = _take(context)
            fixes = result_store.load_corrections(take)
            traces = result_store.load_result(take, session_store.load(take)[0]).n_traces
            cx.save(self.filepath, fixes, traces=traces, take=take.name)
        except (UserError, LookupError, cx.CorrectionError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"{len(fixes)} correction(s) written to {self.filepath}")
        return {'FINISHED'}


class ROPEMOCAP_OT_import_corrections(_CorrectionOperator, bpy.types.Operator, ImportHelper):
    """Read corrections from a JSON file (exported from this or another .blend of the same take) and apply
    them after the take's own"""

    bl_idname = "ropemocap.import_corrections"
    bl_label = "Import Corrections"

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={'HIDDEN'})

    def run(self, context, state):
        try:
            new = cx.load(self.filepath)
        except cx.CorrectionError as exc:
            raise UserError(str(exc)) from exc
        line = correct(context, state, new)
        return f"{len(new)} correction(s) read from {self.filepath}. {line}"


def corrections_of(take) -> list[str]:
    """The take's corrections, one line each, for the panel."""
    try:
        return [cx.describe(c) for c in result_store.load_corrections(take)]
    except cx.CorrectionError as exc:
        return [str(exc)]


class ROPEMOCAP_MT_corrections(bpy.types.Menu):
    """The correction operators (Object > Rope Mocap Corrections; F3 search finds them through this menu)"""

    bl_idname = "ROPEMOCAP_MT_corrections"
    bl_label = "Rope Mocap Corrections"

    def draw(self, _context):
        layout = self.layout
        layout.operator("ropemocap.swap_traces")
        layout.operator("ropemocap.assign_fragment", text="Assign Marker to Trace").action = "ASSIGN"
        layout.operator("ropemocap.assign_fragment", text="Take Marker off Rope").action = "UNASSIGN"
        layout.operator("ropemocap.delete_samples")
        layout.operator("ropemocap.retrack_from_frame")
        layout.separator()
        layout.operator("ropemocap.export_corrections")
        layout.operator("ropemocap.import_corrections")
        layout.operator("ropemocap.clear_corrections")


def menu_func(self, _context):
    self.layout.menu(ROPEMOCAP_MT_corrections.bl_idname)


def register_extra():
    bpy.types.VIEW3D_MT_object.append(menu_func)


def unregister_extra():
    bpy.types.VIEW3D_MT_object.remove(menu_func)


classes = (
    ROPEMOCAP_MT_corrections,
    ROPEMOCAP_OT_swap_traces,
    ROPEMOCAP_OT_assign_fragment,
    ROPEMOCAP_OT_delete_samples,
    ROPEMOCAP_OT_retrack_from_frame,
    ROPEMOCAP_OT_clear_corrections,
    ROPEMOCAP_OT_export_corrections,
    ROPEMOCAP_OT_import_corrections,
)

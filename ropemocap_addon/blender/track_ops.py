"""The tracking workflow's operators: pick the rope markers, track, look at the gaps.

The work is in plain functions (`pick_rope_markers`, `prepare`, `finish`), the
operators only pass the user's context and report; problems the user can
fix raise UserError, become one ERROR report and leave the scene unchanged.
Track Rope runs the tracker in a worker thread with a progress bar and
Esc to cancel when there is a window (modal), and in-line otherwise (scripts,
background mode); the tracker is pure numpy and touches no Blender data, so
only the build after it runs on Blender's thread.
"""

from __future__ import annotations

import threading

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty

from ..core import corrections
from ..core.errors import CommandError
from ..core.tracker.api import INVENTED, RopeSelection, TrackParams
from ..core.tracker.pipeline import selection_order
from . import (
    anim_keys,
    build_character,
    build_rope,
    gap_view,
    marker_slots,
    properties,
    raw_take,
    result_store,
    session_store,
    stage,
    tags,
    timeline,
)
from .import_session import to_blender

MIN_ROPE_MARKERS = 3


class UserError(Exception):
    """A problem the user can fix; the message says what to do."""


def _take(context):
    take = context.scene.ropemocap.take
    if not tags.is_take(take):
        raise UserError("no take chosen: import a capture file (File > Import > Rope Mocap Session) "
                        "or pick an imported take in the Rope Mocap panel")
    return take


def _frame_index(session, options, scene_frame):
    k = timeline.frame_index_at(session.frame_numbers, options["start_frame"], scene_frame)
    if k is None:
        first = int(timeline.scene_frames(session.frame_numbers[:1], options["start_frame"])[0])
        last = first + int(session.frame_numbers[-1] - session.frame_numbers[0])
        numbers = session.frame_numbers
        raise UserError(f"frame {scene_frame} is not a frame of the take (it covers frames {first}-{last}, "
                        f"capture frames {int(numbers[0])}-{int(numbers[-1])}): go to a frame inside the take")
    return k


# --- 2. the rope selection --------------------------------------------------------------------------

def _store_rope_markers(props, markers):
    """Replace scene.ropemocap's rope marker list with `markers`: (fragment name, height m) pairs in order."""
    properties.clear_selection(props)
    for name, height in markers:
        item = props.rope_markers.add()
        item.name = name
        item.height = height


def _select_only(context, take, chosen) -> int:
    """Select exactly the objects of `chosen` (None entries skipped) among the take's objects in the
    view layer, deselecting the take's others; returns how many were selected."""
    in_view = context.view_layer.objects
    chosen = [ob for ob in chosen if ob is not None and ob.name in in_view]
    for ob in take.all_objects:
        if ob.name in in_view:
            ob.select_set(False)
    for ob in chosen:
        ob.select_set(True)
    return len(chosen)


def pick_rope_markers(context, objects):
    """Store the rope markers among `objects` at the current frame in scene.ropemocap.

    Returns (fragment names in rope order, names of the empties left out because
    they show no marker at this frame, number of objects that are not markers of
    the take). Raises UserError when fewer than MIN_ROPE_MARKERS remain.
    """
    scene = context.scene
    take = _take(context)
    session, options = session_store.load(take)
    frame = scene.frame_current
    k = _frame_index(session, options, frame)
    markers = [ob for ob in objects if tags.role_of(ob) == "marker" and tags.take_of(ob) == take]
    others = len(objects) - len(markers)
    lanes = session_store.fragment_lanes(take)
    # the fragment each selected empty shows at this frame (an empty may show several over the take)
    showing = marker_slots.fragment_at(session, lanes, k)
    lo, hi = int(session.offsets[k]), int(session.offsets[k + 1])
    position_of = {int(i): lo + n for n, i in enumerate(session.fragment_ids[lo:hi]) if i >= 0}
    present, absent, rows = [], [], []
    for ob in markers:
        frag = showing.get(int(ob.get("ropemocap_lane", -1)))
        if frag is None:
            absent.append(ob.name)
        else:
            present.append(session.fragment_names[frag])
            rows.append(position_of[frag])
    if len(present) < MIN_ROPE_MARKERS:
        at = timeline.take_frame_text(take, frame)
        detail = f" ({len(absent)} selected empties have no marker at frame {at})" if absent else ""
        raise UserError(f"{len(present)} rope marker(s) selected at frame {at}{detail}: lasso-select at "
                        f"least {MIN_ROPE_MARKERS} visible marker empties of the take '{take.name}' on a frame "
                        "where the rope hangs still")
    heights = to_blender(session.points[rows], options)[:, 2]
    # Along the rope, from the higher end: the order the default tracker gives its traces (trace 0 first),
    # read from the markers' motion around this frame
    order = selection_order(session, np.asarray(rows, dtype=np.int64), k)
    props = scene.ropemocap
    _store_rope_markers(props, [(present[i], float(heights[i])) for i in order])
    props.init_frame = frame
    props.selection_mode = "SELECTED"
    return [present[i] for i in order], absent, others


class ROPEMOCAP_OT_set_rope_markers(bpy.types.Operator):
    """Use the selected marker empties, at the current frame, as the rope's markers"""

    bl_idname = "ropemocap.set_rope_markers"
    bl_label = "Set Rope Markers from Selection"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        try:
            names, absent, others = pick_rope_markers(context, list(context.selected_objects))
        except (UserError, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        frame = timeline.take_frame_text(context.scene.ropemocap.take, context.scene.frame_current)
        if absent:
            listed = ", ".join(absent[:5]) + (" ..." if len(absent) > 5 else "")
            self.report({'WARNING'}, f"{len(absent)} selected empties have no marker at frame {frame} and were "
                                     f"left out: {listed}")
        if others:
            self.report({'WARNING'}, f"{others} selected objects are not marker empties of this take: ignored")
        self.report({'INFO'}, f"{len(names)} rope markers set at frame {frame}, in order along the rope from "
                              "its higher end")
        return {'FINISHED'}


class ROPEMOCAP_OT_select_rope_markers(bpy.types.Operator):
    """Select the marker empties stored as the rope's markers (and go to their frame)"""

    bl_idname = "ropemocap.select_rope_markers"
    bl_label = "Select Rope Markers"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        props = context.scene.ropemocap
        try:
            take = _take(context)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        try:
            session, options = session_store.load(take)
            k = _frame_index(session, options, props.init_frame)
            lanes = session_store.fragment_lanes(take)
        except (UserError, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        wanted = marker_slots.empties_showing(take, session, lanes, [m.name for m in props.rope_markers], k)
        context.scene.frame_set(props.init_frame)
        found = _select_only(context, take, wanted)
        at = timeline.take_frame_text(take, props.init_frame)
        self.report({'INFO'}, f"{found} rope markers selected at frame {at}")
        return {'FINISHED'}


# --- 4. tracking ------------------------------------------------------------------------------------

def _tracker():
    try:
        from ..core import tracker
        return tracker.track, getattr(tracker, "Cancelled", None)
    except (ImportError, AttributeError) as exc:
        raise UserError(f"the rope tracker is not available in this build ({exc})") from exc


def params_from(props) -> TrackParams:
    """TrackParams from the panel's settings (Auto -> None: the tracker chooses)."""
    return TrackParams(
        method=props.method,
        online=props.online,
        gamma_m=None if props.auto_gamma else float(props.gamma_m),
        max_temp_markers=None if props.auto_max_temp_markers else int(props.max_temp_markers),
        init_window=None if props.auto_init_window else int(props.init_window),
    )


class TrackJob:
    """Everything the tracker needs, gathered on Blender's thread; run() needs no bpy."""

    def __init__(self, take, session, options, selection, init_frame_number, params):
        self.take_name = take.name
        self.session = session
        self.options = options
        self.selection = selection
        self.init_frame_number = init_frame_number
        self.params = params
        self.fraction = 0.0
        self.cancel = False
        self.result = None
        self.error = None
        self.cancelled = False
        self.warnings: list[str] = []

    def progress(self, fraction):
        self.fraction = float(fraction)
        return not self.cancel

    def run(self):
        """Run the tracker; sets result, or error (message) / cancelled."""
        cancelled_type = None
        try:
            track, cancelled_type = _tracker()
            self.result = track(self.session, self.selection, self.init_frame_number, self.params,
                                progress=self.progress)
        except Exception as exc:  # noqa: BLE001 - the tracker's failures are shown to the user
            if type(exc).__name__ == "Cancelled" or (cancelled_type is not None and isinstance(exc, cancelled_type)):
                self.cancelled = True
            elif isinstance(exc, UserError | CommandError | ValueError | LookupError):
                self.error = f"tracking failed: {exc}"
            else:
                self.error = f"tracking failed unexpectedly ({type(exc).__name__}: {exc}); nothing was changed"


def prepare(context) -> TrackJob:
    """Gather the take, its session and the selection; UserError when something is missing."""
    props = context.scene.ropemocap
    take = _take(context)
    try:
        session, options = session_store.load(take)
    except LookupError as exc:
        raise UserError(str(exc)) from exc
    k = _frame_index(session, options, props.init_frame)
    if props.selection_mode == "AUTO":
        selection = RopeSelection(kind="auto")
    else:
        names = [m.name for m in props.rope_markers]
        if len(names) < MIN_ROPE_MARKERS:
            raise UserError(f"{len(names)} rope markers set: select at least {MIN_ROPE_MARKERS} rope marker "
                            "empties on an idle frame and press Set Rope Markers from Selection "
                            "(or use Auto-detect Rope)")
        lo, hi = int(session.offsets[k]), int(session.offsets[k + 1])
        index_of = {session.fragment_names[i]: lo + n for n, i in enumerate(session.fragment_ids[lo:hi]) if i >= 0}
        missing = [n for n in names if n not in index_of]
        if missing:
            at = timeline.take_frame_text(take, props.init_frame)
            raise UserError(f"rope markers {', '.join(missing[:5])} have no sample at frame {at}: "
                            "set the rope markers again")
        selection = RopeSelection(kind="ids", names=names,
                                  point_indices=np.array([index_of[n] for n in names], dtype=np.int64))
    return TrackJob(take, session, options, selection, int(session.frame_numbers[k]), params_from(props))


def _markers_in_trace_order(props, session, result):
    """Re-list the picked markers in the tracker's trace order (trace 0 first).

    The tracker picks the first end from the init window's average height, so
    on a rope with level ends it may start from the other end than the list.
    """
    if props.selection_mode != "SELECTED" or session.fragment_ids is None:
        return
    try:
        k0 = session.frame_index(int(result.init_frame))
    except KeyError:
        return
    rows = np.asarray(result.rope_point_index[k0])
    if np.any(rows < 0):
        return
    names = [session.fragment_names[int(session.fragment_ids[r])] for r in rows]
    old = {m.name: m.height for m in props.rope_markers}
    if sorted(names) != sorted(old) or names == list(old):
        return
    _store_rope_markers(props, [(n, old[n]) for n in names])


def _take_extent(session, result, options):
    """(P, 3) Blender metres: where the rope and the character go over the take (what the camera frames)."""
    rope = to_blender(result.rope, options).reshape(-1, 3)
    body = np.flatnonzero(np.asarray(result.point_track) >= 0)
    body = body[:: max(1, len(body) // stage.MAX_POINTS)]
    return np.concatenate([rope, to_blender(session.points[body], options)])


def finish(context, job: TrackJob) -> str:
    """Build the rope (and character) objects from a finished job; returns the report line.

    The tracker's result is stored with the take (result_store) and the take's stored corrections are
    applied to it: the scene shows the corrected rope. Corrections that no longer fit the new run (another
    selection of the rope) are kept, not applied, and said so in `job.warnings`."""
    take = bpy.data.collections.get(job.take_name)
    if not tags.is_take(take):
        raise UserError(f"the take '{job.take_name}' was removed or renamed while tracking: track it again")
    result = job.result
    result_store.save_result(take, result)
    fixes = result_store.load_corrections(take)
    if fixes:
        try:
            result = corrections.apply(job.session, result, fixes,
                                       source=f"the corrections stored with take '{take.name}'")
        except corrections.CorrectionError as exc:
            job.warnings.append(f"{len(fixes)} stored correction(s) were not applied to this run ({exc}); they are "
                                "kept: clear them or track with the rope selection they were made for")
    return show_result(context, take, job.session, job.options, result, raw=job.result)


def show_result(context, take, session, options, result, *, raw=None, hide_raw: bool = True,
                keep_character: bool = False) -> str:
    """Build (or update) the take's rope, character and stage for `result` and fill the panel's results;
    returns the report line. `raw`: the tracker's result before the corrections (the gap view shows where
    they differ). `hide_raw`: remove the raw marker empties first (a correction keeps them, the animator
    may be picking fragments among them). `keep_character`: the character empties are already those of
    `result` (a correction that moved no point between rope and character): not built again."""
    props = context.scene.ropemocap
    if hide_raw:  # first, so a long take never holds its raw keys and the new ones at once (raw_take.py)
        raw_take.hide(take)
    build_rope.build(context, take, result, options, radius=props.rope_radius,
                     resolution=props.curve_resolution, length_m=props.rope_length)
    n_char = noise = 0
    if props.build_character and keep_character and build_character.exists(take):
        n_char, noise = props.character_count, int(np.count_nonzero(np.asarray(result.point_track) == -1))
    elif props.build_character:
        _coll, n_char, noise = build_character.build(context, take, session, result, options)
    else:
        build_character.remove(take)
    stage.build(context, take, _take_extent(session, result, options))
    _markers_in_trace_order(props, session, result)
    gap_view.store_spans(_trace_objects(take), raw, result, options)
    percent, longest = build_rope.trace_stats(result)
    active = props.results_index
    properties.clear_results(props)
    for j, ob in enumerate(_trace_objects(take)):
        item = props.results.add()
        item.name = ob.name
        item.invented_percent = float(percent[j])
        item.longest_gap = int(longest[j])
        item.trace_object = ob
    props.results_index = min(active, max(0, len(props.results) - 1))
    total = float((result.rope_status == INVENTED).mean() * 100.0) if result.rope_status.size else 0.0
    props.tracked_frames = len(result.frame_numbers)
    props.invented_percent = total
    props.longest_gap = int(longest.max(initial=0))
    props.character_count = n_char
    props.noise_points = noise
    worst = int(np.argmax(longest)) if len(longest) else 0
    line = (f"Tracked {result.n_traces} rope traces over {len(result.frame_numbers)} frames: "
            f"{total:.1f}% invented, longest gap {props.longest_gap} frames"
            + (f" ({build_rope.trace_name(take.name, worst)})" if len(longest) else ""))
    if props.build_character:
        line += f"; {n_char} character trajectories, {noise} noise points left out"
    props.last_report = line
    # (no frame_set here: evaluating the scene copies every action it holds; the panel's operator shows the
    # result at once, a headless build need not evaluate before recombining or saving)
    return line


class ROPEMOCAP_OT_track_rope(bpy.types.Operator):
    """Separate the rope from the character: follow the rope markers through the take and build the rope"""

    bl_idname = "ropemocap.track_rope"
    bl_label = "Track Rope"
    bl_options = {'REGISTER', 'UNDO'}

    _job = None
    _thread = None
    _timer = None

    def _report_job(self, context, job):
        if job.cancelled:
            self.report({'WARNING'}, "Track Rope cancelled: nothing was changed")
            return {'CANCELLED'}
        if job.error:
            self.report({'ERROR'}, job.error)
            return {'CANCELLED'}
        try:
            line = finish(context, job)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        except Exception as exc:  # a bug while building: keep no half-built rope, the raw take as it was
            take = bpy.data.collections.get(job.take_name)
            if tags.is_take(take):
                tags.remove_owned(build_rope.ROLES + build_character.ROLES + stage.ROLES, take)
                raw_take.show(context, take)
            self.report({'ERROR'}, f"building the rope failed ({type(exc).__name__}: {exc}); please report this")
            return {'CANCELLED'}
        context.scene.frame_set(context.scene.frame_current)
        for warning in job.warnings:
            self.report({'WARNING'}, warning)
        for note in getattr(job.result, "notes", []):
            self.report({'INFO'}, f"tracker: {note}")
        self.report({'INFO'}, line)
        return {'FINISHED'}

    def execute(self, context):
        try:
            job = prepare(context)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        update = job.progress

        def progress(fraction):
            wm.progress_update(fraction)
            return update(fraction)

        job.progress = progress
        try:
            job.run()
        finally:
            wm.progress_end()
        return self._report_job(context, job)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        try:
            job = prepare(context)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self._job = job
        self._thread = threading.Thread(target=job.run, name="ropemocap-track", daemon=True)
        self._thread.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        context.workspace.status_text_set("Tracking the rope...  Esc: cancel")
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS':
            job.cancel = True
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'} if event.type == 'ESC' else {'PASS_THROUGH'}
        wm = context.window_manager
        wm.progress_update(job.fraction)
        context.workspace.status_text_set(f"Tracking the rope: {job.fraction * 100:.0f}%   Esc: cancel")
        if self._thread.is_alive():
            return {'PASS_THROUGH'}
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        return self._report_job(context, job)


# --- 5. results -------------------------------------------------------------------------------------

def _trace_objects(take):
    objs = [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take]
    return sorted(objs, key=lambda ob: ob.get("ropemocap_trace", 0))


def _chosen_traces(props, take, only_active):
    """The take's rope trace empties, or only the one active in the results list when `only_active`
    (none when that entry's object is gone); all of them when the list has no active entry."""
    if only_active and 0 <= props.results_index < len(props.results):
        active = props.results[props.results_index].trace_object
        return [active] if active is not None else []
    return _trace_objects(take)


def invented_intervals(ob):
    """Scene-frame intervals [start, stop) where trace empty `ob` is invented, from its keyed mark."""
    fc = anim_keys.find_fcurve(ob, '["ropemocap_invented"]')
    if fc is None:
        return []
    frames, values = anim_keys.read_keys(fc)
    end = np.inf
    stops = np.r_[frames[1:], end]
    return [(float(a), float(b)) for a, b, v in zip(frames, stops, values, strict=True) if v > 0.5]


class ROPEMOCAP_OT_jump_to_gap(bpy.types.Operator):
    """Go to the next (or previous) frame where a rope trace starts being invented"""

    bl_idname = "ropemocap.jump_to_gap"
    bl_label = "Jump to Gap"
    bl_options = {'REGISTER', 'UNDO'}

    previous: BoolProperty(name="Previous", default=False, description="Jump backwards instead of forwards")
    only_active: BoolProperty(name="Active Trace Only", default=False,
                              description="Only the trace chosen in the results list")

    def execute(self, context):
        props = context.scene.ropemocap
        try:
            take = _take(context)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        objs = _chosen_traces(props, take, self.only_active)
        starts = sorted({int(a) for ob in objs for a, _b in invented_intervals(ob)})
        now = context.scene.frame_current
        target = ([f for f in starts if f < now][-1:] if self.previous else [f for f in starts if f > now][:1])
        if not target:
            at = timeline.take_frame_text(take, now)
            self.report({'INFO'}, f"no gap {'before' if self.previous else 'after'} frame {at}")
            return {'CANCELLED'}
        context.scene.frame_set(target[0])
        return {'FINISHED'}


class ROPEMOCAP_OT_select_invented(bpy.types.Operator):
    """Select the rope traces' keyframes on invented frames (see them in the Dope Sheet and Graph Editor)"""

    bl_idname = "ropemocap.select_invented"
    bl_label = "Select Invented Frames"
    bl_options = {'REGISTER', 'UNDO'}

    only_active: BoolProperty(name="Active Trace Only", default=False,
                              description="Only the trace chosen in the results list")
    mode: EnumProperty(name="Mode", default="SET",
                       items=[("SET", "Set", "Select the invented keys only"),
                              ("EXTEND", "Extend", "Add the invented keys to the selection")])

    def execute(self, context):
        props = context.scene.ropemocap
        try:
            take = _take(context)
        except UserError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        objs = _chosen_traces(props, take, self.only_active)
        selected = unbaked = 0
        for ob in objs:
            intervals = invented_intervals(ob)
            for index in range(3):
                fc = anim_keys.find_fcurve(ob, "location", index)
                if fc is None:
                    continue
                if anim_keys.unbake(fc):  # a long take's trace holds baked samples: keys to select
                    unbaked += index == 0
                frames, _values = anim_keys.read_keys(fc)
                hit = np.zeros(len(frames), dtype=bool)
                for a, b in intervals:
                    hit |= (frames >= a) & (frames < b)
                if self.mode == "EXTEND":
                    old = np.zeros(len(frames), dtype=bool)
                    fc.keyframe_points.foreach_get("select_control_point", old)
                    hit |= old
                fc.keyframe_points.foreach_set("select_control_point", hit)
                if index == 0:
                    selected += int(hit.sum())
            if ob.name in context.view_layer.objects:
                ob.select_set(bool(intervals) or (self.mode == "EXTEND" and ob.select_get()))
        keys = f" ({unbaked} of them turned from baked samples into keys)" if unbaked else ""
        self.report({'INFO'}, f"{selected} invented frames selected on {len(objs)} rope traces{keys}")
        return {'FINISHED'}


classes = (
    ROPEMOCAP_OT_set_rope_markers,
    ROPEMOCAP_OT_select_rope_markers,
    ROPEMOCAP_OT_track_rope,
    ROPEMOCAP_OT_jump_to_gap,
    ROPEMOCAP_OT_select_invented,
)

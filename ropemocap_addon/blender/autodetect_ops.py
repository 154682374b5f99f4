"""Auto-detect Rope: find the rope's markers without a lasso and store them as the rope selection.

The detection is the tracker's (core/tracker/selection.py); this module only
passes the user's take and frame, selects the found empties and reports.
Problems the user can fix raise track_ops.UserError and become one ERROR
report that leaves the scene unchanged.
"""

from __future__ import annotations

import bpy

from ..core.errors import CommandError
from . import marker_slots, properties, session_store, timeline
from .track_ops import UserError, _frame_index, _select_only, _take, params_from, pick_rope_markers


def detect_rope_markers(context):
    """Find the rope with the tracker's detector, select and store its markers.

    At the current frame when the rope found there hangs still through the init window; otherwise (the
    detector refuses there, or the rope moves) at the frame `--init-frame auto` picks, where the rope found
    in the take's motion is stillest with every marker seen: the scene goes to that frame.
    Returns (fragment names in rope order, the detector's note, why the current frame was left or None),
    or None when this tracker build has no separate detector (then Track Rope detects).
    Raises UserError when the detector is unsure (its message says why).
    """
    take = _take(context)
    session, options = session_store.load(take)
    here = context.scene.frame_current
    k = _frame_index(session, options, here)
    try:
        from ..core.tracker.params import resolve
        from ..core.tracker.selection import auto_init_frame, detect_rope, rope_still_at
    except ImportError:
        return None
    params = params_from(context.scene.ropemocap)
    res = resolve(params, session.fps, session.metres_per_unit, session.n_frames - k)
    left = None
    try:
        point_indices, note = detect_rope(session, k, res)
        still, why = rope_still_at(session, point_indices, k, res)
    except CommandError as exc:
        still, why = False, f"no rope found there ({exc})"
    if not still:
        try:
            frame_no, note, point_indices = auto_init_frame(session, params)
        except CommandError as exc:
            raise UserError(str(exc)) from exc
        k = session.frame_index(frame_no)
        target = int(timeline.scene_frames(session.frame_numbers[k:k + 1], options["start_frame"])[0])
        left = f"frame {timeline.take_frame_text(take, here)} is not still: {why}"
        context.scene.frame_set(target)
    lanes = session_store.fragment_lanes(take)
    by_lane = marker_slots.objects_by_lane(take)
    found = [by_lane.get(int(lanes[session.fragment_ids[i]])) for i in point_indices if session.fragment_ids[i] >= 0]
    found = [ob for ob in found if ob is not None]
    try:
        names, _absent, _others = pick_rope_markers(context, found)
    except UserError:
        if left is not None:
            context.scene.frame_set(here)  # a refusal leaves the scene as it was
        raise
    _select_only(context, take, found)
    return names, note, left


class ROPEMOCAP_OT_auto_detect_rope(bpy.types.Operator):
    """Find the rope's markers automatically (at the current frame when the rope hangs still there, else at \
the frame where it is stillest with every marker seen)"""

    bl_idname = "ropemocap.auto_detect_rope"
    bl_label = "Auto-detect Rope"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        props = context.scene.ropemocap
        try:
            found = detect_rope_markers(context)
        except (UserError, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        if found is None:
            props.selection_mode = "AUTO"
            properties.clear_selection(props)
            props.init_frame = context.scene.frame_current
            at = timeline.take_frame_text(props.take, props.init_frame)
            self.report({'INFO'}, f"Track Rope will find the rope by itself at frame {at}")
            return {'FINISHED'}
        names, note, left = found
        at = timeline.take_frame_text(props.take, props.init_frame)
        if left is not None:
            self.report({'INFO'}, f"{left}; moved to frame {at}: {note}")
        self.report({'INFO'}, f"Found {len(names)} rope markers at frame {at} (selected): {note}")
        return {'FINISHED'}

classes = (
    ROPEMOCAP_OT_auto_detect_rope,
)

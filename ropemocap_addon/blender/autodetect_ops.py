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
    """Find the rope at the current frame with the tracker's detector, select and store its markers.

    Returns (fragment names in rope order, the detector's note), or None when
    this tracker build has no separate detector (then Track Rope detects).
    Raises UserError when the detector is unsure (its message says why).
    """
    take = _take(context)
    session, options = session_store.load(take)
    k = _frame_index(session, options, context.scene.frame_current)
    try:
        from ..core.tracker.params import resolve
        from ..core.tracker.selection import detect_rope
    except ImportError:
        return None
    res = resolve(params_from(context.scene.ropemocap), session.fps, session.metres_per_unit, session.n_frames - k)
    try:
        point_indices, note = detect_rope(session, k, res)
    except CommandError as exc:
        raise UserError(str(exc)) from exc
    lanes = session_store.fragment_lanes(take)
    by_lane = marker_slots.objects_by_lane(take)
    found = [by_lane.get(int(lanes[session.fragment_ids[i]])) for i in point_indices if session.fragment_ids[i] >= 0]
    found = [ob for ob in found if ob is not None]
    names, _absent, _others = pick_rope_markers(context, found)
    _select_only(context, take, found)
    return names, note


class ROPEMOCAP_OT_auto_detect_rope(bpy.types.Operator):
    """Find the rope's markers automatically at the current frame (the rope should hang or lie still)"""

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
        names, note = found
        at = timeline.take_frame_text(props.take, props.init_frame)
        self.report({'INFO'}, f"Found {len(names)} rope markers at frame {at} (selected): {note}")
        return {'FINISHED'}


classes = (
    ROPEMOCAP_OT_auto_detect_rope,
)

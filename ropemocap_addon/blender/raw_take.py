"""Showing and hiding a take's raw imported markers once it is tracked.

After tracking, the rope traces and the character set show every point of the
take again, sorted; drawing the raw empties as well would draw each marker
twice. And they weigh: a keyframe is 72 bytes, and Blender's depsgraph holds a
second copy of every action it evaluates, so a 10-minute take's raw empties
cost about 1.6 GB and their evaluation on every frame, even hidden (the take
collection is referenced by the scene's take setting and by every object the
add-on tags, which pulls it into the depsgraph). So "hidden" means removed:
their points stay in the take's stored session (session_store), and Show Raw
Markers builds the empties again from it, in the same slots, exactly as the
import made them (a few seconds for ten minutes of capture).
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty

from . import session_store, tags


def is_shown(take) -> bool:
    """Whether the take has its raw marker empties."""
    return any(tags.role_of(ob) == "marker" for ob in take.objects)


def hide(take) -> int:
    """Remove the take's raw marker empties (and their actions); returns how many were removed."""
    return tags.remove_owned({"marker"}, take)


def show(context, take) -> int:
    """Build the take's raw marker empties again from its stored session; returns how many were made.
    Raises LookupError when the take has no stored session."""
    from .import_session import build_markers

    if is_shown(take):
        return 0
    session, options = session_store.load(take)
    build_markers(session, take, options, context.scene.frame_current, lanes=session_store.fragment_lanes(take))
    return sum(1 for ob in take.objects if tags.role_of(ob) == "marker")


class ROPEMOCAP_OT_show_raw_markers(bpy.types.Operator):
    """Show the take's raw imported markers again, or hide them (tracking hides them: the rope and the
    character show the same points)"""

    bl_idname = "ropemocap.show_raw_markers"
    bl_label = "Raw Markers"
    bl_options = {'REGISTER', 'UNDO'}

    show: BoolProperty(name="Show", default=True, description="Show the raw markers (off: hide them)")

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "ropemocap", None)
        return props is not None and tags.is_take(props.take)

    def execute(self, context):
        take = context.scene.ropemocap.take
        if not self.show:
            self.report({'INFO'}, f"{hide(take)} raw marker empties of '{take.name}' hidden (Show Raw Markers "
                                  "brings them back)")
            return {'FINISHED'}
        try:
            n = show(context, take)
        except LookupError as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        context.scene.frame_set(context.scene.frame_current)
        self.report({'INFO'}, f"{n} raw marker empties of '{take.name}' shown")
        return {'FINISHED'}


classes = (ROPEMOCAP_OT_show_raw_markers,)

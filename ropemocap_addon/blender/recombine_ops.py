"""Operators and the "Skeleton & Export" sub-panel: export for a solver, bring the solved
skeleton back, attach the rope ends to its hands, render a preview.

The operators are doorways: each passes the user's choices to one function
(recombine.recombine_take, recombine.attach_take_rope_ends,
export_ops.export_take, render.preview) and reports its result.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import name_markers, recombine, tags
from .panel import short_name


def _take(context):
    props = getattr(context.scene, "ropemocap", None)
    take = props.take if props is not None else None
    return take if tags.is_take(take) else None


class ROPEMOCAP_OT_import_skeleton(bpy.types.Operator, ImportHelper):
    """Import the solved skeleton (BVH or FBX) and line it up with the take in time and space"""

    bl_idname = "ropemocap.import_skeleton"
    bl_label = "Import Solved Skeleton"
    bl_options = {'REGISTER', 'UNDO'}

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh;*.fbx", options={'HIDDEN'})
    auto_offset: BoolProperty(
        name="Find Start Frame", default=True,
        description="Find where the skeleton starts by matching its wrists, hands and feet to the character "
                    "markers over the whole take")
    start_frame: IntProperty(
        name="Skeleton Starts At", default=0,
        description="Capture frame number (as in the file) where the skeleton's first frame lies, "
                    "used when Find Start Frame is off")
    scale_mode: EnumProperty(
        name="Scale", default="CAPTURE",
        items=[("CAPTURE", "Automatic", "A BVH's unit (m, cm, mm, inch) is guessed from its body's size "
                                         "and fit against the character markers; an FBX is in the unit it states"),
               ("CUSTOM", "Custom", "Metres per skeleton unit, given below")],
        description="The skeleton file's length unit")
    scale: FloatProperty(name="Metres per Unit", default=0.01, min=1e-6, max=1e3,
                         description="How many metres one unit of the skeleton file is (0.01 for centimetres)")
    up_axis: EnumProperty(
        name="Up Axis", default="Y",
        items=[("Y", "Y Up", "The skeleton file's Y axis points up (the BVH/FBX convention)"),
               ("Z", "Z Up", "The skeleton file's Z axis points up")],
        description="Which axis of the skeleton file points up")
    attach: BoolProperty(
        name="Attach Rope Ends to Hands", default=False,
        description="Make rope ends that stay near a hand for most of the take follow that hand bone")
    hand_radius: FloatProperty(
        name="Hand Radius", default=0.0, min=0.0, max=1.0, subtype='DISTANCE', unit='LENGTH',
        description="A rope end this close to a hand (metres) counts as held; 0: from the rope "
                    "(a hand's reach of 12 cm plus the length of the rope's end segment)")

    @classmethod
    def poll(cls, context):
        return _take(context) is not None

    def execute(self, context):
        take = _take(context)
        try:
            alignment, attached = recombine.recombine_take(
                context, take, self.filepath, start_frame=None if self.auto_offset else self.start_frame,
                scale=self.scale if self.scale_mode == "CUSTOM" else None, up_axis=self.up_axis,
                attach=self.attach, hand_radius_m=self.hand_radius or None, report=self.report)
        except (recombine.SkeletonError, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, alignment.message() + (f"; {len(attached)} rope ends attached" if attached else ""))
        return {'FINISHED'}


class ROPEMOCAP_OT_attach_rope_ends(bpy.types.Operator):
    """Make each rope end that stays near a hand follow that hand bone (even after retargeting)"""

    bl_idname = "ropemocap.attach_rope_ends"
    bl_label = "Attach Rope Ends to Hands"
    bl_options = {'REGISTER', 'UNDO'}

    hand_radius: FloatProperty(
        name="Hand Radius", default=0.0, min=0.0, max=1.0, subtype='DISTANCE', unit='LENGTH',
        description="A rope end this close to a hand (metres) counts as held; 0: from the rope "
                    "(a hand's reach of 12 cm plus the length of the rope's end segment)")
    min_fraction: FloatProperty(
        name="Held For", default=0.6, min=0.05, max=1.0, subtype='FACTOR',
        description="Share of the take a rope end must stay near the hand")

    @classmethod
    def poll(cls, context):
        take = _take(context)
        return take is not None and recombine.skeleton_of(take) is not None

    def execute(self, context):
        try:
            attached = recombine.attach_take_rope_ends(context, _take(context), hand_radius_m=self.hand_radius or None,
                                                       min_fraction=self.min_fraction, report=self.report)
        except (recombine.SkeletonError, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        return {'FINISHED'} if attached else {'CANCELLED'}


class ROPEMOCAP_PT_recombine(bpy.types.Panel):
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Rope Mocap"
    bl_label = "Skeleton & Export"
    bl_parent_id = "ROPEMOCAP_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        take = _take(context)
        col = layout.column(align=True)
        col.enabled = take is not None
        col.label(text="For the skeleton solver:")
        op = col.operator("ropemocap.export_trajectories", text="Export Character...", icon='EXPORT')
        op.what = "character"
        op = col.operator("ropemocap.export_trajectories", text="Export Rope...", icon='EXPORT')
        op.what = "rope"
        layout.separator()
        col = layout.column(align=True)
        col.enabled = take is not None
        col.operator("ropemocap.import_skeleton", text="Import Solved Skeleton...", icon='ARMATURE_DATA')
        armature = recombine.skeleton_of(take) if take is not None else None
        if armature is not None:
            box = layout.box()
            col = box.column(align=True)
            col.label(text=short_name(take, armature.name), icon='OUTLINER_OB_ARMATURE')
            residual = armature.get(recombine.PROP_RESIDUAL)
            if residual is not None:
                col.label(text=f"Offset {armature.get(recombine.PROP_OFFSET, 0.0):g} frames, "
                               f"{armature.get(recombine.PROP_RATE, 0.0):g} fps")
                col.label(text=f"Residual {residual * 1000:.1f} mm")
                col.label(text=f"Varies by {armature.get(recombine.PROP_SPREAD, 0.0) * 1000:.1f} mm")
            named = sum(1 for ob in name_markers.character_objects(take).values() if name_markers.PROP_BONE in ob)
            if named:
                col.label(text=f"{named} markers named after bones")
            offer = armature.get(recombine.PROP_HOLDS, "")
            for hold in [h for h in offer.split("; ") if h]:  # near a hand at import, not attached yet
                col.label(text=short_name(take, hold.split(" (")[0]), icon='HAND')  # "Rope 01 -> LeftHand"
            box.operator("ropemocap.attach_rope_ends", icon='CONSTRAINT')
        layout.separator()
        layout.operator("ropemocap.render_preview", icon='RENDER_STILL')


classes = (ROPEMOCAP_OT_import_skeleton, ROPEMOCAP_OT_attach_rope_ends, ROPEMOCAP_PT_recombine)

"""3D View ▸ Sidebar ▸ Rope Mocap: the workflow in five steps, top to bottom.

1 Take (import or pick), 2 Rope Markers (pick at an idle frame), 3 Parameters,
4 Track, 5 Results. Panels only draw; every action is an operator.
"""

from __future__ import annotations

import bpy

from . import correction_ops, gap_view, raw_take, rope_ends, tags, timeline
from .track_ops import MIN_ROPE_MARKERS

#: what the labels of these panels must fit in at Blender's default sidebar width (220 px at UI scale 1,
#: less the panel's margins), in pixels of the UI font; tests/blender/test_ui.py measures every label
LABEL_WIDTH_PX = 200


def short_name(take, name: str) -> str:
    """`name` without the take's name in front ("Rope 05"): the sidebar is narrow."""
    return name[len(take.name) + 1:] if take is not None and name.startswith(take.name + " ") else name


def draw_raw_toggle(layout, take):
    """A "Raw Markers" toggle button: pressed while the take's raw empties are shown (tracking hides them)."""
    shown = raw_take.is_shown(take)
    op = layout.operator("ropemocap.show_raw_markers", text="Raw Markers", depress=shown,
                         icon='HIDE_OFF' if shown else 'HIDE_ON')
    op.show = not shown


def rope_object(take):
    """The take's rope object (the tube), or None."""
    if not tags.is_take(take):
        return None
    return next((ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_curve" and tags.take_of(ob) == take), None)


class ROPEMOCAP_UL_traces(bpy.types.UIList):
    """The tracked rope traces with how much of each the tracker had to invent."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=short_name(context.scene.ropemocap.take, item.name), icon='OUTLINER_OB_EMPTY')
        sub = row.row()
        sub.alignment = 'RIGHT'
        sub.alert = item.invented_percent > 20.0
        sub.label(text=f"{item.invented_percent:.1f}%  gap {item.longest_gap}")


class ROPEMOCAP_UL_markers(bpy.types.UIList):
    """The picked rope markers in order along the rope (1 = its higher end at the init frame)."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"{index + 1}. {item.name}")
        sub = row.row()
        sub.alignment = 'RIGHT'
        sub.label(text=f"{item.height:.3f} m")


class _RopeMocapPanel:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Rope Mocap"


class ROPEMOCAP_PT_main(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Rope Mocap"

    def draw(self, context):
        layout = self.layout
        props = context.scene.ropemocap
        layout.operator("ropemocap.import_session", text="Import Session...", icon='IMPORT')
        layout.prop(props, "take")
        take = props.take
        if tags.is_take(take):
            n = sum(1 for ob in take.objects if tags.role_of(ob) == "marker")
            col = layout.column(align=True)
            col.label(text=f"{n} marker empties" if n else "Raw markers hidden", icon='EMPTY_DATA')
            col.label(text=f"{take.get('ropemocap_fragments', n)} fragments", icon='BLANK1')
            col.label(text=f"{take.get('ropemocap_frames', 0)} frames at {take.get('ropemocap_fps', 0.0):g} fps",
                      icon='TIME')
            draw_raw_toggle(layout, take)


class ROPEMOCAP_PT_selection(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Rope Markers"
    bl_parent_id = "ROPEMOCAP_PT_main"

    def draw(self, context):
        layout = self.layout
        props = context.scene.ropemocap
        layout.enabled = tags.is_take(props.take)
        col = layout.column(align=True)
        col.operator("ropemocap.set_rope_markers", icon='RESTRICT_SELECT_OFF')
        col.operator("ropemocap.auto_detect_rope", icon='VIEWZOOM')
        at = timeline.take_frame_text(props.take, props.init_frame)
        if props.selection_mode == "AUTO":
            col = layout.column(align=True)
            col.label(text="Auto-detect the rope", icon='INFO')
            col.label(text=f"at frame {at}")
            return
        n = len(props.rope_markers)
        if n == 0:
            col = layout.column(align=True)
            col.label(text="Lasso-select the rope's markers", icon='INFO')
            col.label(text="on a frame where it hangs still")
            return
        col = layout.column(align=True)
        row = col.row()
        row.label(text=f"{n} markers in rope order")
        row.prop(props, "show_order", text="", icon='HIDE_OFF' if props.show_order else 'HIDE_ON')
        col.label(text=f"at frame {at}")
        layout.template_list("ROPEMOCAP_UL_markers", "", props, "rope_markers", props, "rope_markers_index", rows=3)
        layout.operator("ropemocap.select_rope_markers", icon='RESTRICT_SELECT_OFF')


class ROPEMOCAP_PT_parameters(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Parameters"
    bl_parent_id = "ROPEMOCAP_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        # no property split: at the sidebar's default width its label column cuts "Max Temporary Markers"
        layout = self.layout
        props = context.scene.ropemocap
        layout.prop(props, "method")
        layout.prop(props, "online")
        for auto, value in (("auto_gamma", "gamma_m"), ("auto_max_temp_markers", "max_temp_markers"),
                            ("auto_init_window", "init_window")):
            col = layout.column(align=True)
            col.label(text=props.bl_rna.properties[value].name)
            row = col.row(align=True)
            row.prop(props, auto, text="Auto", toggle=True)
            sub = row.row(align=True)
            sub.active = not getattr(props, auto)
            sub.prop(props, value, text="")
        layout.separator()
        col = layout.column(align=True)
        col.prop(props, "rope_radius")
        col.prop(props, "curve_resolution")
        col.prop(props, "rope_length")
        layout.prop(props, "build_character")


class ROPEMOCAP_PT_track(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Track"
    bl_parent_id = "ROPEMOCAP_PT_main"

    def draw(self, context):
        layout = self.layout
        props = context.scene.ropemocap
        ready = tags.is_take(props.take) and (props.selection_mode == "AUTO"
                                              or len(props.rope_markers) >= MIN_ROPE_MARKERS)
        row = layout.row()
        row.scale_y = 1.4
        row.enabled = ready
        row.operator("ropemocap.track_rope", icon='PLAY')


class ROPEMOCAP_PT_results(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Results"
    bl_parent_id = "ROPEMOCAP_PT_main"

    @classmethod
    def poll(cls, context):
        return len(context.scene.ropemocap.results) > 0

    def draw(self, context):
        layout = self.layout
        props = context.scene.ropemocap
        col = layout.column(align=True)
        col.label(text=f"{len(props.results)} traces, {props.tracked_frames} frames")
        col.label(text=f"Invented {props.invented_percent:.1f}%")
        col.label(text=f"Longest gap {props.longest_gap} frames")
        if props.character_count or props.noise_points:
            col.label(text=f"{props.character_count} character trajectories")
            col.label(text=f"{props.noise_points} noise points left out")
        rope = rope_object(props.take)
        if rope is not None and rope_ends.PROP_LENGTH in rope:
            layout.prop(rope, f'["{rope_ends.PROP_LENGTH}"]', text="Rope Length")
        layout.template_list("ROPEMOCAP_UL_traces", "", props, "results", props, "results_index", rows=4)
        row = layout.row(align=True)
        op = row.operator("ropemocap.jump_to_gap", text="Previous Gap", icon='TRIA_LEFT')
        op.previous = True
        op = row.operator("ropemocap.jump_to_gap", text="Next Gap", icon='TRIA_RIGHT')
        op.previous = False
        layout.operator("ropemocap.select_invented", icon='KEYFRAME')
        layout.prop(props, "show_gap_view")
        gap_view.draw_panel(layout, props.take)


class ROPEMOCAP_PT_corrections(_RopeMocapPanel, bpy.types.Panel):
    bl_label = "Corrections"
    bl_parent_id = "ROPEMOCAP_PT_main"

    @classmethod
    def poll(cls, context):
        return len(context.scene.ropemocap.results) > 0

    def draw(self, context):
        layout = self.layout
        props = context.scene.ropemocap
        col = layout.column(align=True)
        col.operator("ropemocap.swap_traces", icon='UV_SYNC_SELECT')
        col.operator("ropemocap.assign_fragment", text="Assign Marker to Trace", icon='LINKED').action = "ASSIGN"
        col.operator("ropemocap.assign_fragment", text="Take Marker off Rope", icon='UNLINKED').action = "UNASSIGN"
        col.operator("ropemocap.delete_samples", text="Not Observed Here", icon='X')
        layout.operator("ropemocap.retrack_from_frame", icon='FILE_REFRESH')
        lines = correction_ops.corrections_of(props.take)
        row = layout.row(align=True)
        row.prop(props, "show_corrections", text=f"{len(lines)} corrections",
                 icon='DISCLOSURE_TRI_DOWN' if props.show_corrections else 'DISCLOSURE_TRI_RIGHT', emboss=False)
        if props.show_corrections:
            col = layout.column(align=True)
            for text in lines[-12:]:
                col.label(text=text)
        row = layout.row(align=True)
        row.operator("ropemocap.export_corrections", text="Export", icon='EXPORT')
        row.operator("ropemocap.import_corrections", text="Import", icon='IMPORT')
        row.operator("ropemocap.clear_corrections", text="Clear", icon='TRASH')


classes = (
    ROPEMOCAP_UL_traces,
    ROPEMOCAP_UL_markers,
    ROPEMOCAP_PT_main,
    ROPEMOCAP_PT_selection,
    ROPEMOCAP_PT_parameters,
    ROPEMOCAP_PT_track,
    ROPEMOCAP_PT_results,
    ROPEMOCAP_PT_corrections,
)

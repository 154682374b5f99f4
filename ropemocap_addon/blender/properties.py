"""The add-on's settings and results for a scene: ``scene.ropemocap``.

One PropertyGroup (plus two small item types for its lists), so the whole
workflow state is saved with the .blend and restored by undo like any other
scene setting.
"""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from . import tags


def _is_take(_self, collection):
    return tags.is_take(collection)


def _take_changed(self, _context):
    # the picked markers and the results list belong to one take
    clear_selection(self)
    clear_results(self)


# These are module functions, not methods of the PropertyGroup: Blender 4.2
# segfaults at interpreter exit once a registered PropertyGroup class has
# methods of its own (seen with the 4.2.23 module; 4.5 and 5.0 are fine).
def clear_selection(props):
    """Forget the picked rope markers of `props` (a ROPEMOCAP_PG_scene)."""
    props.rope_markers.clear()


def _rope_display_changed(self, context):
    # the tracked ropes' tubes follow the panel's Radius and Resolution at once
    from . import build_rope

    build_rope.apply_display(context.scene, radius=self.rope_radius, resolution=self.curve_resolution)


def clear_results(props):
    """Forget the last tracking run's results shown in the panel."""
    props.results.clear()
    props.results_index = 0
    props.tracked_frames = 0
    props.invented_percent = 0.0
    props.longest_gap = 0
    props.character_count = 0
    props.noise_points = 0
    props.last_report = ""


# Blender 4.2 segfaults at interpreter exit once a PropertyGroup holds a
# PointerProperty with a Python poll or update callback (seen with the 4.2.23
# module; 4.5 and 5.0 are fine). On 4.2 the picker therefore lists every
# collection and picking another take does not clear the stored markers and
# results; Track Rope still checks that the take is a take and that every
# stored marker exists at the init frame ("set the rope markers again").
_TAKE_CALLBACKS = {"poll": _is_take, "update": _take_changed} if bpy.app.version >= (4, 3, 0) else {}


class ROPEMOCAP_PG_rope_marker(bpy.types.PropertyGroup):
    """One selected rope marker: the fragment name the capture gave it at the init frame."""

    # `name` (inherited) is the fragment name, e.g. "Unlabeled 1036".
    height: FloatProperty(name="Height", unit='LENGTH',
                          description="Height of the marker at the init frame, in metres (Blender Z)")


class ROPEMOCAP_PG_trace_result(bpy.types.PropertyGroup):
    """What the tracker did for one rope trace (trace 0 = the higher end at the init frame)."""

    # `name` (inherited) is the trace empty's name.
    invented_percent: FloatProperty(
        name="Invented", subtype='PERCENTAGE', min=0.0, max=100.0,
        description="Share of frames where this trace had no real marker and the tracker estimated it")
    longest_gap: IntProperty(
        name="Longest Gap", min=0,
        description="Longest run of consecutive estimated (invented) frames of this trace, in frames")
    trace_object: PointerProperty(type=bpy.types.Object, name="Trace",
                                  description="The empty that follows this trace")


class ROPEMOCAP_PG_scene(bpy.types.PropertyGroup):
    """Scene settings for tracking a rope in an imported take."""

    # --- 1. the take ---------------------------------------------------------
    take: PointerProperty(
        type=bpy.types.Collection, name="Take",
        description="The imported capture take (its collection of marker empties) to work on",
        **_TAKE_CALLBACKS)

    # --- 2. the rope selection ----------------------------------------------
    selection_mode: EnumProperty(
        name="Rope Markers", default="SELECTED",
        items=[("SELECTED", "Selected", "Use the marker empties you selected at the init frame"),
               ("AUTO", "Auto-detect", "Let the tracker find the rope's markers at the init frame")],
        description="How the tracker learns which markers belong to the rope")
    rope_markers: CollectionProperty(type=ROPEMOCAP_PG_rope_marker, name="Rope Markers")
    rope_markers_index: IntProperty(name="Active Rope Marker", default=0)
    init_frame: IntProperty(
        name="Init Frame", default=1,
        description="Scene frame where the rope markers were picked (the rope should hang still there)")
    show_order: BoolProperty(
        name="Show Order", default=True,
        description="Draw the picked markers' order along the rope in the 3D View")

    # --- 3. parameters ------------------------------------------------------
    method: EnumProperty(
        name="Method", default="default",
        items=[("default", "Default", "This add-on's tracker: the thesis method with better prediction and "
                                     "gap repair"),
               ("thesis", "Thesis", "Porter (2012) exactly as published, for comparison")],
        description="Which tracking method to run")
    online: BoolProperty(
        name="Online", default=False,
        description="Track forward only, frame by frame, as a live system would (as the thesis does). "
                    "Off: use the whole take, before and after each frame, for better gap repair")
    auto_gamma: BoolProperty(
        name="Auto", default=True,
        description="Choose the search radius from the rope's spacing and the capture rate")
    gamma_m: FloatProperty(
        name="Search Radius (γ)", default=0.05, min=0.001, soft_max=0.5, subtype='DISTANCE', unit='LENGTH',
        precision=3,
        description="How far, in metres, a marker may be from where a rope point is predicted and still be "
                    "taken as that rope point")
    auto_max_temp_markers: BoolProperty(
        name="Auto", default=True, description="Choose the limit from the init window's length")
    max_temp_markers: IntProperty(
        name="Max Temporary Markers", default=5, min=0, soft_max=100,
        description="While learning the rope (init window), a picked marker missing on more frames than "
                    "this is dropped from the rope")
    auto_init_window: BoolProperty(
        name="Auto", default=True, description="Choose the init window from the capture rate")
    init_window: IntProperty(
        name="Init Window", default=30, min=2, soft_max=600, subtype='TIME',
        description="Frames followed after the init frame to learn the rest spacing between rope markers")

    # --- 4. building --------------------------------------------------------
    rope_radius: FloatProperty(
        name="Rope Radius", default=0.005, min=0.0, soft_max=0.05, subtype='DISTANCE', unit='LENGTH',
        precision=4, update=_rope_display_changed,
        description="Radius of the rope's tube, in metres (the tracked ropes in this scene change at once)")
    curve_resolution: IntProperty(
        name="Resolution", default=12, min=1, max=64, update=_rope_display_changed,
        description="Curve points drawn between two rope markers: more is smoother and slower (the tracked "
                    "ropes in this scene change at once)")
    rope_length: FloatProperty(
        name="Rope Length", default=0.0, min=0.0, soft_max=20.0, subtype='DISTANCE', unit='LENGTH', precision=3,
        description="The whole rope's length, in metres, for the next Track Rope: its ends reach past the end "
                    "markers along the rope. 0: measured at the init frame (the markers' spacing, plus half a "
                    "spacing past each end marker)")
    build_character: BoolProperty(
        name="Character Empties", default=True,
        description="Also make one empty per character trajectory (the points that are not rope)")

    # --- 5. results ---------------------------------------------------------
    results: CollectionProperty(type=ROPEMOCAP_PG_trace_result, name="Traces")
    results_index: IntProperty(name="Active Trace", default=0)
    tracked_frames: IntProperty(name="Frames", description="Frames in the last tracked take")
    invented_percent: FloatProperty(
        name="Invented", subtype='PERCENTAGE',
        description="Share of all rope samples the tracker had to estimate in the last run")
    longest_gap: IntProperty(name="Longest Gap", description="Longest invented run of any trace, in frames")
    character_count: IntProperty(name="Character Trajectories",
                                 description="Character trajectories found in the last run")
    noise_points: IntProperty(name="Noise Points", description="Points that were neither rope nor character")
    last_report: StringProperty(name="Last Run", description="What the last Track Rope did")
    show_gap_view: BoolProperty(
        name="Gap View", default=True,
        description="Draw a bar per rope trace along the bottom of the Timeline and Dope Sheet: orange where its "
                    "marker was seen, red where the tracker invented it, green where you corrected it (click a "
                    "bar to go there)")
    show_corrections: BoolProperty(name="List Corrections", default=False,
                                   description="List the take's corrections in the panel")



classes = (ROPEMOCAP_PG_rope_marker, ROPEMOCAP_PG_trace_result, ROPEMOCAP_PG_scene)


def register_extra():
    bpy.types.Scene.ropemocap = PointerProperty(type=ROPEMOCAP_PG_scene)


def unregister_extra():
    del bpy.types.Scene.ropemocap

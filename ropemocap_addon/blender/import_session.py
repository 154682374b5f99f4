"""File ▸ Import ▸ Rope Mocap Session: a capture file becomes a take of animated empties.

`load()` does the work (read, link, convert, build, store); the operator only
collects the user's choices, like Blender's own importers (io_anim_bvh).

What the scene gets, for a take called T:

* Collection "T" (tagged role "take"), one empty per fragment/trajectory the
  file gives, named after it (custom property ``ropemocap_fragment`` holds the
  exact fragment name, since Blender may add ".001" to object names). Formats
  without IDs are linked into short trajectories first (core.linking). Option
  "Marker Empties": Reuse (or Automatic, above AUTO_REUSE_FRAGMENTS
  fragments) makes one empty per slot of non-overlapping fragments instead
  (marker_slots), named "T Marker 001"..., for long takes.
* Location keys at the frames the fragment has a sample, in Blender metres,
  Z-up, via ``core.units.file_to_blender(points, units, up_axis, scale)``;
  hidden (keyed hide_viewport/hide_render, CONSTANT) where it has none.
* The session itself, stored in the .blend (session_store), with the import
  options, so tracking and building use the same conversion later.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..core import linking, units
from ..core.session import UNIT_TO_METRES, ReadError, Session
from . import empties, marker_slots, properties, session_store, tags, timeline

FILE_EXTENSIONS = (".csv", ".c3d", ".tsv", ".trc")

#: "Marker Empties: Automatic" reuses empties above this many fragments. Blender's cost
#: per object (first evaluation, every played frame) makes thousands of empties sluggish:
#: see `bench import` (a 10-minute take: ~7,000 fragments, ~60 at any moment; one empty per
#: fragment played 5.5 frames/s, about 25 microseconds per empty and frame): 1000 empties
#: still play at about 40 frames/s.
AUTO_REUSE_FRAGMENTS = 1000


class ImportFailed(Exception):
    """A problem the user can fix (bad file, empty take); the message says how."""


def conversion(session: Session, units_override: str = "FILE", global_scale: float = 1.0,
               up_axis_override: str = "FILE") -> dict:
    """The import's unit/axis choice as stored with the take.

    Returns {"units", "up_axis", "scale"}: the file unit and up axis used and
    the metres per file unit (unit factor x `global_scale`).
    """
    unit = session.units if units_override == "FILE" else units_override.lower()
    up = session.up_axis if up_axis_override == "FILE" else up_axis_override
    return {"units": unit, "up_axis": up, "scale": UNIT_TO_METRES[unit] * float(global_scale)}


def to_blender(points, options: dict) -> np.ndarray:
    """(..., 3) file points -> Blender metres, Z-up, with a take's stored options (float64)."""
    return units.file_to_blender(points, options["units"], options["up_axis"], scale=options["scale"])


def take_name_of(session: Session, filepath: str = "") -> str:
    """The take's name: the file's own take name when it has one, else the file name."""
    for key in ("take", "Take Name", "take_name", "name"):
        value = session.metadata.get(key)
        if value:
            return str(value)
    if filepath or session.source:
        return os.path.splitext(os.path.basename(filepath or session.source))[0]
    return "Take"


def read_file(filepath: str, **reader_options) -> Session:
    """Read a capture file with core.formats; ImportFailed with the reader's message on failure.

    `reader_options` go to core.formats.read (each reader takes the ones it knows).
    """
    try:
        from ..core import formats
        reader = formats.read
    except (ImportError, AttributeError) as exc:
        raise ImportFailed(f"no capture-file reader is installed in this build ({exc})") from exc
    try:
        return reader(filepath, **reader_options)
    except ReadError as exc:
        raise ImportFailed(str(exc)) from exc
    except OSError as exc:
        raise ImportFailed(f"{filepath}: {exc.strerror or exc}") from exc


def build_take(context, session: Session, take_name: str, *, units_override="FILE", global_scale=1.0,
               up_axis_override="FILE", start_frame=1, set_scene_fps=True, set_frame_range=True,
               display_type="SPHERE", display_size=0.02, reuse_empties=None):
    """Turn `session` into a take in `context.scene`; returns the take Collection.

    `reuse_empties`: True = empties reused for fragments that never overlap
    (marker_slots), False = one empty per fragment, None = reuse only when the
    take has more than AUTO_REUSE_FRAGMENTS fragments.
    Raises ImportFailed (scene unchanged) when the session has no points.
    On any other failure everything made so far is removed before re-raising.
    """
    if session.n_frames == 0 or session.n_points == 0:
        where = session.source or "the session"
        raise ImportFailed(f"{where} has no marker samples (a take exported without markers?): "
                           "re-export it from the capture software with the markers included")
    linked = linking.with_linked_fragments(session)
    options = conversion(linked, units_override, global_scale, up_axis_override)
    options["start_frame"] = int(start_frame)
    if reuse_empties is None:  # automatic: only long, heavily fragmented takes
        reuse_empties = len(linked.fragment_names) > AUTO_REUSE_FRAGMENTS
    options["reuse_empties"] = bool(reuse_empties)
    options["display_type"], options["display_size"] = display_type, float(display_size)  # to rebuild them
    scene = context.scene
    frames = timeline.scene_frames(linked.frame_numbers, start_frame)
    now = scene.frame_current
    if set_frame_range and not frames[0] <= now <= frames[-1]:
        now = int(frames[0])  # land on the take, not on an empty stretch before it
    take = bpy.data.collections.new(take_name)
    tags.tag(take, "take")
    try:
        scene.collection.children.link(take)
        lanes = build_markers(linked, take, options, now)
        session_store.save(linked, take, options, lanes)
        # a few facts for the panel (reading the stored session on every redraw would be slow)
        take["ropemocap_frames"] = int(linked.n_frames)
        take["ropemocap_fps"] = float(linked.fps)
        take["ropemocap_fragments"] = len(linked.fragment_names)
        take["ropemocap_first_frame"] = int(linked.frame_numbers[0])  # capture frame number at start_frame
        take["ropemocap_start_frame"] = int(start_frame)
    except BaseException:
        remove_take(take)
        raise
    if set_scene_fps:
        scene.render.fps, scene.render.fps_base = timeline.fps_to_scene(linked.fps)
    if set_frame_range:
        scene.frame_start = int(frames[0])
        scene.frame_end = int(frames[-1])
    scene.frame_current = now  # (no frame_set: see below)
    props = scene.ropemocap
    props.take = take
    properties.clear_selection(props)
    # No scene.frame_set() here: on a long take the first evaluation of thousands of empties
    # costs seconds; each empty's rest state is already this frame's (animated_empty).
    return take


def remove_take(take):
    """Delete a take made by the add-on: its empties, actions, stored session and collection."""
    tags.remove_owned({"marker", "session"}, take)
    for text in [t for t in bpy.data.texts if tags.take_of(t) == take]:
        bpy.data.texts.remove(text)
    bpy.data.collections.remove(take)


def build_markers(session: Session, take, options, current_frame, lanes=None):
    """The marker empties of `take` (see the module docstring); returns (T,) the slot of each fragment.

    `lanes`: the slots to use (those stored with the take, when its raw markers are shown again);
    default: one per fragment, or packed (marker_slots) with options["reuse_empties"].
    """
    display_type = options.get("display_type", "SPHERE")
    display_size = options.get("display_size", 0.02)
    located = to_blender(session.points, options).astype(np.float32)  # (N, 3) metres, Z-up
    frames = timeline.scene_frames(session.frame_numbers, options["start_frame"])
    frame_of_point = session.point_frame_index
    n_frag = len(session.fragment_names)
    if lanes is not None:
        lanes = np.asarray(lanes, dtype=np.int32)
    elif options["reuse_empties"]:
        lanes = marker_slots.pack(*marker_slots.fragment_spans(session.fragment_ids, frame_of_point, n_frag))
    else:
        lanes = np.arange(n_frag, dtype=np.int32)
    lane_of_point = np.where(session.fragment_ids >= 0, lanes[np.maximum(session.fragment_ids, 0)], -1)
    for lane, idx in empties.group_by_trajectory(lane_of_point, frame_of_point):
        if options["reuse_empties"]:
            name = f"{take.name} Marker {lane + 1:03d}"
        else:
            name = session.fragment_names[lane]
        ob = empties.animated_empty(name, take, frame_of_point[idx], located[idx], frames,
                                    display_type=display_type, size=display_size, role="marker",
                                    take_collection=take, current_frame=current_frame,
                                    bake=empties.should_bake(session.n_frames))
        ob["ropemocap_lane"] = int(lane)
        if not options["reuse_empties"]:
            ob["ropemocap_fragment"] = name
    return lanes


def load(context, filepath, *, report=None, include_asset_markers=False, **options):
    """Read `filepath` and build its take (options as :func:`build_take`). Returns the take Collection.

    `include_asset_markers`: Motive files: also the Rigid Body / Bone Marker columns.
    Raises ImportFailed for problems the user can fix; reader warnings go to `report`.
    """
    session = read_file(filepath, include_asset_markers=include_asset_markers)
    take = build_take(context, session, take_name_of(session, filepath), **options)
    if report is not None:
        for warning in session.warnings:
            report({'WARNING'}, f"{os.path.basename(filepath)}: {warning}")
    return take


def summary(take) -> str:
    """One line for the status bar after an import."""
    n = sum(1 for ob in take.objects if tags.role_of(ob) == "marker")
    opts = session_store.options(take)
    return (f"Imported '{take.name}': {n} marker empties, {opts['units']} -> metres "
            f"(x{opts['scale']:g}), {opts['up_axis']}-up -> Z-up")


UNIT_ITEMS = [
    ("FILE", "From File", "Use the length unit the file states (Motive and C3D headers say it)"),
    ("M", "Metres", "Treat the file's numbers as metres"),
    ("CM", "Centimetres", "Treat the file's numbers as centimetres"),
    ("MM", "Millimetres", "Treat the file's numbers as millimetres"),
]

UP_ITEMS = [
    ("FILE", "From File", "Use the up axis of the file's software (Motive: Y, Vicon/C3D: Z)"),
    ("X", "X Up", "The file's X axis points up"),
    ("Y", "Y Up", "The file's Y axis points up (OptiTrack Motive)"),
    ("Z", "Z Up", "The file's Z axis points up already (like Blender)"),
]


#: The import options' sections in the file browser: (panel id, heading, operator properties shown in it).
IMPORT_OPTION_SECTIONS = (
    ("ROPEMOCAP_import_transform", "Transform", ("units_override", "global_scale", "up_axis_override")),
    ("ROPEMOCAP_import_time", "Timing", ("set_scene_fps", "set_frame_range", "start_frame")),
    ("ROPEMOCAP_import_display", "Markers", ("display_type", "display_size", "marker_empties",
                                             "include_asset_markers")),
)


class ROPEMOCAP_OT_import_session(bpy.types.Operator, ImportHelper):
    """Import a motion capture take (Motive CSV, C3D, Qualisys TSV, OpenSim TRC) as animated empties"""

    bl_idname = "ropemocap.import_session"
    bl_label = "Import Rope Mocap Session"
    bl_options = {'REGISTER', 'UNDO', 'PRESET'}

    filename_ext = ".csv"
    filter_glob: StringProperty(default=";".join(f"*{ext}" for ext in FILE_EXTENSIONS), options={'HIDDEN'})
    # Several files (drag and drop, or shift-click in the browser) import as several takes.
    files: CollectionProperty(type=bpy.types.OperatorFileListElement, options={'HIDDEN', 'SKIP_SAVE'})
    directory: StringProperty(subtype='DIR_PATH', options={'HIDDEN', 'SKIP_SAVE'})

    units_override: EnumProperty(
        name="Units", items=UNIT_ITEMS, default="FILE",
        description="The file's length unit; its numbers are converted to metres from it")
    global_scale: FloatProperty(
        name="Scale", default=1.0, min=1e-4, max=1e4, soft_min=0.01, soft_max=100.0,
        description="Extra scale applied after converting to metres (1 keeps real size)")
    up_axis_override: EnumProperty(
        name="Up Axis", items=UP_ITEMS, default="FILE",
        description="Which of the file's axes points up; it is turned into Blender's Z up")
    set_scene_fps: BoolProperty(
        name="Set Frame Rate", default=True,
        description="Set the scene's frame rate to the file's, so one file frame is one scene frame")
    set_frame_range: BoolProperty(
        name="Set Frame Range", default=True,
        description="Set the scene's start and end frames to the take's first and last frame")
    include_asset_markers: BoolProperty(
        name="Asset Markers", default=False,
        description="Motive files: also import the Rigid Body and Bone Marker columns (the solved asset's "
                    "expected marker positions), not only the measured markers")
    start_frame: IntProperty(
        name="Start Frame", default=1,
        description="Scene frame at which the take's first frame is placed")
    display_type: EnumProperty(
        name="Display As", default="SPHERE",
        items=[("SPHERE", "Sphere", "Draw each marker as a small sphere"),
               ("PLAIN_AXES", "Plain Axes", "Draw each marker as a small cross")],
        description="How the marker empties are drawn in the viewport")
    display_size: FloatProperty(
        name="Size", default=0.02, min=0.0001, soft_max=0.2, subtype='DISTANCE', unit='LENGTH',
        description="Drawn size of each marker empty, in metres")
    marker_empties: EnumProperty(
        name="Marker Empties", default="AUTO",
        items=[("AUTO", "Automatic", f"One empty per fragment, unless the take has more than "
                                     f"{AUTO_REUSE_FRAGMENTS} fragments: then reuse empties"),
               ("FRAGMENT", "One per Fragment", "One empty per fragment ID the file gives, named after it"),
               ("REUSE", "Reuse", "One empty shows several fragment IDs that never overlap in time (with a hidden "
                                  "frame between them): far fewer objects, much faster playback on long takes")],
        description="How fragments of the file become empties")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        for panel_id, heading, names in IMPORT_OPTION_SECTIONS:
            header, body = layout.panel(panel_id, default_closed=False)
            header.label(text=heading)
            if body:
                for name in names:
                    body.prop(self, name)

    def invoke(self, context, event):
        # A dropped file opens a confirm popup with these options; the menu opens the browser.
        return self.invoke_popup(context)

    def paths(self):
        names = [f.name for f in self.files if f.name]
        if len(names) > 1 and self.directory:
            return [os.path.join(self.directory, n) for n in names]
        return [self.filepath]

    def execute(self, context):
        options = self.as_keywords(ignore=("filepath", "filter_glob", "check_existing", "files", "directory",
                                           "marker_empties"))
        options["reuse_empties"] = {"AUTO": None, "FRAGMENT": False, "REUSE": True}[self.marker_empties]
        takes = []
        try:
            for path in self.paths():
                takes.append(load(context, path, report=self.report, **options))
        except ImportFailed as exc:
            # All or nothing: takes already made by this call are removed again.
            for take in takes:
                remove_take(take)
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        for take in takes:
            self.report({'INFO'}, summary(take))
        return {'FINISHED'}


def menu_func_import(self, context):
    self.layout.operator(ROPEMOCAP_OT_import_session.bl_idname, text="Rope Mocap Session (.csv, .c3d, .tsv, .trc)")


class ROPEMOCAP_FH_import_session(bpy.types.FileHandler):
    """Drag and drop a capture file onto the 3D View to import it."""

    bl_idname = "ROPEMOCAP_FH_import_session"
    bl_label = "Rope Mocap Session"
    bl_import_operator = "ropemocap.import_session"
    bl_file_extensions = ";".join(FILE_EXTENSIONS)

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == 'VIEW_3D'


classes = (ROPEMOCAP_OT_import_session, ROPEMOCAP_FH_import_session)


def register_extra():
    bpy.types.TOPBAR_MT_file_import.append(menu_func_import)


def unregister_extra():
    bpy.types.TOPBAR_MT_file_import.remove(menu_func_import)

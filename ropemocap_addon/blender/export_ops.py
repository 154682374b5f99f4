"""Export the character set (or the rope traces) for a skeleton solver, and render previews.

The trajectories are read back from the take's empties (their location keys
sit exactly at the frames a trajectory has a sample, in Blender metres) and
turned back into the capture's units and axes with the take's stored import
options, or kept in Blender's metres, Z up. Writing is the core's
(``core.commands.export.write_export``: .c3d, .trc, .csv by extension), the
same code the `export` command runs.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper

from ..core import units
from ..core.commands import export as export_cmd
from ..core.errors import CommandError
from ..core.session import Session
from . import anim_keys, session_store, tags, timeline
from .pose_sampling import keyed_paths

WHAT_ROLES = {"character": "character_marker", "rope": "rope_trace"}


class ExportFailed(Exception):
    """A problem the user can fix; the message says what to do."""


def _objects(take, role):
    obs = [ob for ob in bpy.data.objects if tags.role_of(ob) == role and tags.take_of(ob) == take]
    if role == "rope_trace":
        return sorted(obs, key=lambda ob: int(ob.get("ropemocap_trace", 0)))
    # in trajectory order, whatever their names (after recombination: the bones they ride)
    return sorted(obs, key=lambda ob: (int(ob.get("ropemocap_trajectory", 0)), ob.name))


def _keys(ob, data_path, index):
    fc = anim_keys.find_fcurve(ob, data_path, index)
    if fc is None:
        return np.zeros(0, np.float32), np.zeros(0, np.float32)
    return anim_keys.read_keys(fc)


def _invented_at(ob, frames) -> np.ndarray:
    """(len(frames),) bool: the trace's keyed ``ropemocap_invented`` at each scene frame (CONSTANT keys)."""
    key_frames, values = _keys(ob, '["ropemocap_invented"]', 0)
    if len(key_frames) == 0:
        return np.zeros(len(frames), dtype=bool)
    at = np.searchsorted(key_frames, np.asarray(frames, dtype=np.float64) + 1e-4, side="right") - 1
    return np.where(at >= 0, values[np.maximum(at, 0)] > 0.5, values[0] > 0.5)


def take_trajectories(take, what: str = "character", axes: str = "file", observed_only: bool = False) -> Session:
    """The take's character trajectories (or rope traces) as a labelled Session.

    Names: the empties' names without the take prefix, spaces as underscores
    ("Character_001", "Rope_01"). `axes` "file": the capture's units and axes;
    "blender": metres, Z up.
    """
    if what not in WHAT_ROLES:
        raise ExportFailed(f"unknown export {what!r}: choose character or rope")
    session, options = session_store.load(take)
    objects = _objects(take, WHAT_ROLES[what])
    if not objects:
        raise ExportFailed(f"the take '{take.name}' has no {what} empties yet: track the rope first (Track Rope)")
    scene_frames = timeline.scene_frames(session.frame_numbers, options["start_frame"])
    dense = keyed_paths(objects, scene_frames)  # NaN where an empty is hidden (no sample there)
    for m, ob in enumerate(objects):
        if what == "rope" and observed_only:
            dense[_invented_at(ob, scene_frames), m] = np.nan
    prefix = f"{take.name} "
    names = [(ob.name[len(prefix):] if ob.name.startswith(prefix) else ob.name).replace(" ", "_") for ob in objects]
    if axes == "file":
        dense = units.blender_to_file(dense, options["units"], options["up_axis"], scale=options["scale"])
        unit, up = options["units"], options["up_axis"]
    elif axes == "blender":
        unit, up = "m", "Z"
    else:
        raise ExportFailed(f"unknown axes {axes!r}: choose file or blender")
    return Session.from_dense(dense.astype(np.float32), names=names, frame_numbers=session.frame_numbers,
                              fps=session.fps, units=unit, up_axis=up, source=session.source,
                              metadata={"ropemocap_export": what})


def export_take(take, filepath, what: str = "character", axes: str = "file", observed_only: bool = False):
    """Write the take's trajectories to `filepath` (.c3d, .trc, .csv); returns the labelled Session."""
    labelled = take_trajectories(take, what, axes, observed_only)
    try:
        export_cmd.write_export(labelled, filepath)
    except (CommandError, ValueError, OSError) as exc:
        raise ExportFailed(str(exc)) from None
    return labelled


def _take(context):
    props = getattr(context.scene, "ropemocap", None)
    take = props.take if props is not None else None
    if not tags.is_take(take):
        raise ExportFailed("no take chosen: import a capture file and pick its take in the Rope Mocap panel")
    return take


class ROPEMOCAP_OT_export_trajectories(bpy.types.Operator, ExportHelper):
    """Write the character markers (or the rope traces) to C3D, TRC or CSV for a skeleton solver"""

    bl_idname = "ropemocap.export_trajectories"
    bl_label = "Export Trajectories"
    bl_options = {'REGISTER'}

    filename_ext = ".c3d"
    filter_glob: StringProperty(default="*.c3d;*.trc;*.csv", options={'HIDDEN'})
    what: EnumProperty(
        name="Export", default="character",
        items=[("character", "Character", "The character's marker trajectories (what a skeleton solver labels)"),
               ("rope", "Rope", "The rope traces, one trajectory per rope marker")],
        description="Which trajectories to write")
    file_format: EnumProperty(
        name="Format", default=".c3d",
        items=[(".c3d", "C3D", "C3D: labels, rate and units in the header (Vicon, Motive, OpenSim, Visual3D)"),
               (".trc", "TRC", "OpenSim's marker trajectory text file"),
               (".csv", "Motive CSV", "Motive-style wide CSV, one column triple per trajectory")],
        description="File format (the file name's extension follows it)")
    axes: EnumProperty(
        name="Axes", default="file",
        items=[("file", "Capture's", "The capture's own length unit and up axis (what the solver expects)"),
               ("blender", "Blender's", "Metres, Z up, as in this scene")],
        description="Coordinate system of the written positions")
    observed_only: BoolProperty(
        name="Observed Only", default=False,
        description="Rope: leave frames where the tracker estimated a trace out, as gaps")

    def check(self, context):
        self.filename_ext = self.file_format
        return super().check(context)

    def execute(self, context):
        path = Path(self.filepath)
        if path.suffix.lower() != self.file_format:
            path = path.with_suffix(self.file_format)
        try:
            labelled = export_take(_take(context), path, self.what, self.axes, self.observed_only)
        except (ExportFailed, LookupError) as exc:
            self.report({'ERROR'}, str(exc))
            return {'CANCELLED'}
        self.report({'INFO'}, f"Wrote {len(labelled.fragment_names)} {self.what} trajectories, "
                              f"{labelled.n_frames} frames, to {path}")
        return {'FINISHED'}


class ROPEMOCAP_OT_render_preview(bpy.types.Operator):
    """Render a few frames with Workbench (rope, markers, skeleton) and a contact sheet into a folder"""

    bl_idname = "ropemocap.render_preview"
    bl_label = "Render Preview"
    bl_options = {'REGISTER'}

    directory: StringProperty(name="Folder", subtype='DIR_PATH', description="Folder the PNGs are written to")
    frame_count: IntProperty(name="Frames", default=6, min=1, max=64,
                             description="How many frames, spread evenly over the scene's frame range")

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        from . import render

        if not self.directory:
            self.report({'ERROR'}, "choose a folder for the preview")
            return {'CANCELLED'}
        scene = context.scene
        frames = render.pick_frames(scene.frame_start, scene.frame_end, self.frame_count)
        try:
            paths, sheet = render.preview(context, self.directory, frames)
        except (RuntimeError, OSError, ValueError) as exc:
            self.report({'ERROR'}, f"the preview could not be rendered: {exc}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"Rendered {len(paths)} frames and {sheet}")
        return {'FINISHED'}


classes = (ROPEMOCAP_OT_export_trajectories, ROPEMOCAP_OT_render_preview)

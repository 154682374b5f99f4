"""Collection "<take> Rope": the tracked rope as animated empties and a curve hooked to them.

* One empty per trace ("<take> Rope 01" = trace 0, the higher end at the init
  frame), keyed at every frame the tracker gave a position. Invented samples
  are marked by a keyed custom property ``ropemocap_invented`` (1 = the tracker
  estimated this frame, 0 = a real marker) and a keyed object colour
  (INVENTED_COLOUR / OBSERVED_COLOUR), both CONSTANT keys at transitions only.
* A Curve object "<take> Rope Curve" with one spline point per trace, each
  point moved by a Hook modifier onto its trace empty: the curve follows
  the empties with no per-frame curve keys. Bevel depth = rope radius.

All lengths are Blender metres, Z-up, converted with the take's stored
import options (import_session.to_blender).
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..core.tracker.api import INVENTED, TrackResult
from . import anim_keys, empties, tags, timeline
from .import_session import to_blender

ROLES = ("rope", "rope_trace", "rope_curve")
OBSERVED_COLOUR = (0.15, 0.8, 0.3, 1.0)
INVENTED_COLOUR = (1.0, 0.15, 0.1, 1.0)


def trace_name(take_name: str, j: int) -> str:
    return f"{take_name} Rope {j + 1:02d}"


def invented_runs(status_column):
    """(start, length) of every run of INVENTED in a (F,) status column, as two int arrays."""
    inv = np.asarray(status_column) == INVENTED
    padded = np.r_[False, inv, False].astype(np.int8)
    edges = np.diff(padded)
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return starts, stops - starts


def trace_stats(result: TrackResult):
    """Per trace: (invented %, longest gap in frames), as two (R,) arrays."""
    inv = result.rope_status == INVENTED  # (F, R)
    percent = inv.mean(axis=0) * 100.0 if len(inv) else np.zeros(result.n_traces)
    longest = np.array([int(invented_runs(result.rope_status[:, j])[1].max(initial=0))
                        for j in range(result.n_traces)], dtype=np.int64)
    return percent, longest


def _key_status(ob, frame_index, status, frames):
    """Key ``["ropemocap_invented"]`` and ``color`` at the frames where `status` changes."""
    status = np.asarray(status)
    change = np.r_[True, status[1:] != status[:-1]]
    key_frames = frames[frame_index[change]]
    values = (status[change] == INVENTED).astype(np.float32)
    ob["ropemocap_invented"] = int(values[0])
    anim_keys.key_property(ob, '["ropemocap_invented"]', key_frames, values, interpolation="CONSTANT",
                           group="Rope Mocap")
    colours = np.where(values[:, None] > 0, np.array(INVENTED_COLOUR), np.array(OBSERVED_COLOUR))
    anim_keys.key_vector(ob, "color", key_frames, colours, interpolation="CONSTANT", group="Rope Mocap")


def build(context, take, result: TrackResult, options: dict, *, radius=0.005, resolution=4, smooth=False,
          display_size=0.02):
    """Replace the take's rope objects with new ones for `result`; returns the "<take> Rope" collection.

    `options`: the take's import options (units, up_axis, scale, start_frame).
    """
    tags.remove_owned(ROLES, take)
    frames = timeline.scene_frames(result.frame_numbers, options["start_frame"])  # (F,)
    rope_blender = to_blender(result.rope, options).astype(np.float32)  # (F, R, 3)
    coll = bpy.data.collections.new(f"{take.name} Rope")
    tags.tag(coll, "rope", take)
    context.scene.collection.children.link(coll)
    traces = []
    for j in range(result.n_traces):
        have = np.flatnonzero(np.all(np.isfinite(rope_blender[:, j]), axis=1))
        ob = empties.animated_empty(trace_name(take.name, j), coll, have, rope_blender[have, j], frames,
                                    display_type="SPHERE", size=display_size, role="rope_trace",
                                    take_collection=take)
        ob["ropemocap_trace"] = j
        if len(have):
            _key_status(ob, have, result.rope_status[have, j], frames)
        traces.append(ob)
    if traces:
        _curve(take, coll, traces, radius=radius, resolution=resolution, smooth=smooth)
    return coll


def _curve(take, coll, traces, *, radius, resolution, smooth):
    """The rope curve: one spline point per trace, each hooked to its trace empty."""
    curve = bpy.data.curves.new(f"{take.name} Rope", 'CURVE')
    curve.dimensions = '3D'
    curve.bevel_depth = radius
    curve.bevel_resolution = 2
    curve.resolution_u = resolution
    curve.use_fill_caps = True
    tags.tag(curve, "rope_curve", take)
    spline = curve.splines.new('NURBS' if smooth else 'POLY')
    spline.points.add(len(traces) - 1)
    # Points at the origin + identity hook inverse: each point sits exactly on its empty.
    spline.points.foreach_set("co", np.tile(np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32), len(traces)))
    if smooth:
        spline.order_u = min(4, len(traces))
        spline.use_endpoint_u = True
    spline.resolution_u = resolution
    ob = bpy.data.objects.new(f"{take.name} Rope Curve", curve)
    tags.tag(ob, "rope_curve", take)
    coll.objects.link(ob)
    for j, empty in enumerate(traces):
        hook = ob.modifiers.new(f"Hook {empty.name}", 'HOOK')
        hook.object = empty
        hook.vertex_indices_set([j])
        hook.matrix_inverse = Matrix.Identity(4)
        hook.center = (0.0, 0.0, 0.0)
        hook.falloff_type = 'NONE'
        hook.strength = 1.0
    return ob

"""Collection "<take> Rope": the tracked rope as animated empties and a tube drawn live through them.

* One empty per trace ("<take> Rope 01" = trace 0, the higher end at the init
  frame), keyed at every frame the tracker gave a position. Invented samples
  are marked by a keyed custom property ``ropemocap_invented`` (1 = the tracker
  estimated this frame, 0 = a real marker) and a keyed object colour
  (INVENTED_COLOUR / OBSERVED_COLOUR), both CONSTANT keys at transitions only.
* Two end objects, "<take> Rope End A/B" (rope_ends.py), where the rope
  carries on past its end markers to its full length.
* The rope object "<take> Rope Curve": a mesh of one vertex per knot (end A,
  the traces, end B), each moved onto its object by a Hook modifier, and the
  "Rope Mocap Rope" Geometry Nodes modifier (rope_nodes.py) that draws the
  smooth curve through them (core.rope_curve) as a tube with a ball on each
  marker, orange where seen and red near an invented marker. Nothing is keyed
  per frame on it: move a trace empty and the rope follows. Its Resolution and
  Radius inputs are driven by the panel's Resolution and Rope Radius.

All lengths are Blender metres, Z-up, converted with the take's stored
import options (import_session.to_blender).
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..core.tracker.api import INVENTED, TrackResult
from . import anim_keys, empties, palette, rope_ends, rope_nodes, tags, timeline
from .import_session import to_blender

ROLES = ("rope", "rope_trace", "rope_curve", "rope_end", "rope_end_direction")
OBSERVED_COLOUR = palette.COLOURS["rope"]
INVENTED_COLOUR = palette.COLOURS["invented"]
MODIFIER = "Rope"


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


def rope_length(result: TrackResult, options: dict, typed_m: float = 0.0):
    """(rope length, marked length) in metres: `typed_m` when given (> 0), else measured at the init
    frame: the markers' rest spacing plus half a spacing past each end marker (markers at the middle
    of equal sections, the usual marking)."""
    rest = np.asarray(result.rest_spacing, dtype=np.float64) * float(options["scale"])
    marked = float(rest.sum())
    measured = marked + (float(rest.mean()) if len(rest) else 0.0)
    return (float(typed_m) if typed_m and typed_m > 0 else measured), marked


def build(context, take, result: TrackResult, options: dict, *, radius=0.005, resolution=12, display_size=0.02,
          length_m: float = 0.0):
    """Replace the take's rope objects with new ones for `result`; returns the "<take> Rope" collection.

    `options`: the take's import options (units, up_axis, scale, start_frame).
    `length_m`: the whole rope's length (0: measured, see :func:`rope_length`).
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
    if len(traces) >= 2:
        rest = np.asarray(result.rest_spacing, dtype=np.float64) * float(options["scale"])
        _rope_object(context, take, coll, traces, rest, rope_length(result, options, length_m), radius=radius,
                     resolution=resolution, display_size=display_size)
    return coll


def knot_attributes(n_traces: int, rest) -> dict:
    """The rope mesh's static point attributes (see rope_nodes), for knots [end A, traces, end B]
    followed by one status probe per trace: {name: (data type, (V,) values)}."""
    n_knots = n_traces + 2
    knot = np.arange(n_knots)
    rest_after = np.zeros(n_knots)
    rest_after[1:n_traces] = rest  # the end segments (0) are as long as their chords
    rest_before = np.r_[0.0, rest_after[:-1]]
    probe = n_knots + np.clip(knot - 1, 0, n_traces - 1)  # an end shows its end marker's status
    pad = np.zeros(n_traces)
    return {
        "rope_before": ('INT', np.r_[np.maximum(knot - 1, 0), pad]),
        "rope_after": ('INT', np.r_[np.minimum(knot + 1, n_knots - 1), pad]),
        "rope_rest_before": ('FLOAT', np.r_[rest_before, pad]),
        "rope_rest_after": ('FLOAT', np.r_[rest_after, pad]),
        "rope_probe": ('INT', np.r_[probe, pad]),
        "rope_marker": ('FLOAT', np.r_[0.0, np.ones(n_traces), 0.0, pad]),
    }


def _rope_mesh(take, traces, rest):
    """The rope object's mesh: knots at the origin (the hooks move them), edges along the rope, probes."""
    n = len(traces)
    n_knots = n + 2
    mesh = bpy.data.meshes.new(f"{take.name} Rope")
    tags.tag(mesh, "rope_curve", take)
    edges = [(k, k + 1) for k in range(n_knots - 1)]
    mesh.from_pydata([(0.0, 0.0, 0.0)] * (n_knots + n), edges, [])
    for name, (kind, values) in knot_attributes(n, rest).items():
        attr = mesh.attributes.new(name, kind, 'POINT')
        attr.data.foreach_set("value", values.astype(np.int32 if kind == 'INT' else np.float32))
    return mesh


def _status_probes(rope, traces, n_knots):
    """Shape key "Invented NN" per trace lifts its probe vertex to z = 1, driven by the trace's mark."""
    rope.shape_key_add(name="Basis", from_mix=False)
    for j, trace in enumerate(traces):
        key = rope.shape_key_add(name=f"Invented {j + 1:02d}", from_mix=False)
        key.data[n_knots + j].co = (0.0, 0.0, 1.0)
        driver = key.driver_add("value").driver
        driver.type = 'AVERAGE'
        var = driver.variables.new()
        var.type = 'SINGLE_PROP'
        var.targets[0].id = trace
        var.targets[0].data_path = '["ropemocap_invented"]'


def _rope_object(context, take, coll, traces, rest, lengths, *, radius, resolution, display_size):
    """The rope object: hooked knots [end A, traces, end B] and the Geometry Nodes tube.
    `lengths`: (rope length, marked length), metres."""
    ends = [rope_ends.make_end(take, coll, "A", traces[0], traces[1], display_size),
            rope_ends.make_end(take, coll, "B", traces[-1], traces[-2], display_size)]
    knots = [ends[0], *traces, ends[1]]
    ob = bpy.data.objects.new(f"{take.name} Rope Curve", _rope_mesh(take, traces, rest))
    tags.tag(ob, "rope_curve", take)
    coll.objects.link(ob)
    rope_ends.set_rope_length(ob, *lengths)
    for end in ends:
        rope_ends.drive_extension(end, ob)
    for k, target in enumerate(knots):
        hook = ob.modifiers.new(f"Hook {target.name}", 'HOOK')
        hook.object = target
        hook.vertex_indices_set([k])
        hook.matrix_inverse = Matrix.Identity(4)  # the knot sits at the origin: on its object exactly
        hook.falloff_type = 'NONE'
        hook.strength = 1.0
    _status_probes(ob, traces, len(knots))
    group = rope_nodes.rope_group()
    mod = ob.modifiers.new(MODIFIER, 'NODES')
    mod.node_group = group
    for name, value in (("Resolution", int(resolution)), ("Radius", float(radius)),
                        ("Rope Material", palette.material("rope")),
                        ("Invented Material", palette.material("invented"))):
        mod[rope_nodes.input_identifier(group, name)] = value
    for mat in (palette.material("rope"), palette.material("invented")):
        ob.data.materials.append(mat)  # so the material slots list them (the tube sets them per face)
    return ob


def apply_display(scene, *, radius: float, resolution: int) -> int:
    """Set the Radius and Resolution of every rope tube in `scene` (the panel's controls); returns how
    many ropes changed."""
    ropes = [ob for ob in scene.objects if tags.role_of(ob) == "rope_curve" and MODIFIER in ob.modifiers]
    for ob in ropes:
        mod = ob.modifiers[MODIFIER]
        if mod.node_group is None:
            continue
        mod[rope_nodes.input_identifier(mod.node_group, "Radius")] = float(radius)
        mod[rope_nodes.input_identifier(mod.node_group, "Resolution")] = int(resolution)
        ob.update_tag()
    return len(ropes)

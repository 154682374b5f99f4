"""Collection "<take> Rope": the tracked rope as animated empties and a tube drawn live through them.

* One empty per trace ("<take> Rope 01" = trace 0, the higher end at the init
  frame), keyed at every frame the tracker gave a position (above
  empties.BAKE_ABOVE_FRAMES frames, as baked samples, like the raw markers and
  the character: a key is 72 bytes and Blender holds a second copy of every
  action it evaluates, 440 MB for a ten-minute take's 14 traces; Select
  Invented Frames gives the traces it selects on their keys back, and so does
  the Graph Editor's Channel > Keys > Unbake Curve). Invented samples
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
from . import anim_keys, empties, made, palette, rope_ends, rope_nodes, tags, timeline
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
    """Make or update the take's rope objects for `result`; returns the "<take> Rope" collection.

    A re-run updates the objects the last run made (made.py) in place: a trace empty keeps its name,
    parent, children, constraints and collections and gets its new motion; the rope object keeps the
    modifiers the user added; the collection keeps the user's objects. A user's copy of one of them is
    left alone (its tags removed). Only objects the new result has no use for are deleted (traces beyond
    its trace count).

    `options`: the take's import options (units, up_axis, scale, start_frame).
    `length_m`: the whole rope's length (0: measured, see :func:`rope_length`).
    """
    coll = _rope_collection(context, take)
    old = made.registry(coll) if made.has_registry(coll) else _legacy_registry(take)
    made.adopt_strays(take, OBJECT_ROLES, old.values())
    frames = timeline.scene_frames(result.frame_numbers, options["start_frame"])  # (F,)
    rope_blender = to_blender(result.rope, options).astype(np.float32)  # (F, R, 3)
    traces, entries = [], {}
    bake = empties.should_bake(len(frames))
    for j in range(result.n_traces):
        have = np.flatnonzero(np.all(np.isfinite(rope_blender[:, j]), axis=1))
        ob = old.pop(f"trace {j}", None)
        if ob is None:
            ob = empties.animated_empty(trace_name(take.name, j), coll, have, rope_blender[have, j], frames,
                                        display_type="SPHERE", size=display_size, role="rope_trace",
                                        take_collection=take, bake=bake)
        else:
            empties.animate(ob, have, rope_blender[have, j], frames, role="rope_trace", take_collection=take,
                            bake=bake)
        ob["ropemocap_trace"] = j
        if len(have):
            _key_status(ob, have, result.rope_status[have, j], frames)
        traces.append(ob)
        entries[f"trace {j}"] = ob
    if len(traces) >= 2:
        rest = np.asarray(result.rest_spacing, dtype=np.float64) * float(options["scale"])
        entries.update(_rope_object(context, take, coll, traces, rest, rope_length(result, options, length_m),
                                    old, radius=radius, resolution=resolution, display_size=display_size))
    made.remove([ob for ob in old.values() if ob not in entries.values()])
    made.remember(coll, entries)
    return coll


#: the object roles of the rope (the collection's role is "rope")
OBJECT_ROLES = ("rope_trace", "rope_curve", "rope_end", "rope_end_direction")


def _rope_collection(context, take):
    """The take's "<take> Rope" collection: the one the last run made (with whatever the user put in it),
    or a new one linked to the scene."""
    for coll in tags.owned(bpy.data.collections, ["rope"], take):
        return coll
    coll = bpy.data.collections.new(f"{take.name} Rope")
    tags.tag(coll, "rope", take)
    context.scene.collection.children.link(coll)
    return coll


def _legacy_registry(take) -> dict:
    """A file from before the registry: the first tagged object per key (the one with the expected name
    first), so a copy the user made is not taken for the original."""
    out = {}
    objs = sorted(tags.owned(bpy.data.objects, OBJECT_ROLES, take), key=lambda ob: ob.name)
    expected = {trace_name(take.name, int(ob.get("ropemocap_trace", -1))) for ob in objs}
    expected |= {rope_ends.end_name(take.name, side) for side in rope_ends.SIDES}
    expected |= {f"{n} Direction" for n in list(expected)} | {f"{take.name} Rope Curve"}
    objs.sort(key=lambda ob: ob.name not in expected)
    for ob in objs:
        role = tags.role_of(ob)
        if role == "rope_trace" and "ropemocap_trace" in ob:
            out.setdefault(f"trace {int(ob['ropemocap_trace'])}", ob)
        elif role == "rope_end" and "ropemocap_end" in ob:
            side = rope_ends.SIDES[int(ob["ropemocap_end"])]
            if f"end {side}" not in out:
                out[f"end {side}"] = ob
                if ob.parent is not None and tags.role_of(ob.parent) == "rope_end_direction":
                    out[f"end {side} direction"] = ob.parent
        elif role == "rope_curve" and ob.type == 'MESH':
            out.setdefault("curve", ob)
    return out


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


def _end(take, coll, side, end_trace, next_trace, old, display_size):
    """{key: object} of rope end `side` ("A"/"B"): the last run's end and direction objects, following
    their new end markers, or new ones."""
    end, direction = old.pop(f"end {side}", None), old.pop(f"end {side} direction", None)
    if end is None or direction is None or end.parent != direction:
        made.remove([ob for ob in (end, direction) if ob is not None])
        end = rope_ends.make_end(take, coll, side, end_trace, next_trace, display_size)
        direction = end.parent
    else:
        for name, target in (("On End Marker", end_trace), ("Along Rope", next_trace)):
            if name in direction.constraints:
                direction.constraints[name].target = target
    return {f"end {side}": end, f"end {side} direction": direction}


def _rope_object(context, take, coll, traces, rest, lengths, old, *, radius, resolution, display_size):
    """{key: object} of the rope object and its ends: hooked knots [end A, traces, end B] and the Geometry
    Nodes tube. The last run's rope object is kept (its new mesh swapped in, its modifiers updated, the
    user's left where they are). `lengths`: (rope length, marked length), metres."""
    entries = _end(take, coll, "A", traces[0], traces[1], old, display_size)
    entries.update(_end(take, coll, "B", traces[-1], traces[-2], old, display_size))
    knots = [entries["end A"], *traces, entries["end B"]]
    mesh = _rope_mesh(take, traces, rest)
    ob = old.pop("curve", None)
    if ob is None:
        ob = bpy.data.objects.new(f"{take.name} Rope Curve", mesh)
        tags.tag(ob, "rope_curve", take)
        coll.objects.link(ob)
    else:
        previous, ob.data = ob.data, mesh
        if previous is not None and previous.users == 0:
            bpy.data.meshes.remove(previous)
    entries["curve"] = ob
    rope_ends.set_rope_length(ob, *lengths)
    for end in (entries["end A"], entries["end B"]):
        rope_ends.drive_extension(end, ob)
    _rope_modifiers(ob, knots)
    _status_probes(ob, traces, len(knots))
    group = rope_nodes.rope_group()
    mod = ob.modifiers[MODIFIER]
    mod.node_group = group
    for name, value in (("Resolution", int(resolution)), ("Radius", float(radius)),
                        ("Rope Material", palette.material("rope")),
                        ("Invented Material", palette.material("invented"))):
        mod[rope_nodes.input_identifier(group, name)] = value
    for mat in (palette.material("rope"), palette.material("invented")):
        ob.data.materials.append(mat)  # so the material slots list them (the tube sets them per face)
    return entries


def _ours(modifier) -> bool:
    return ((modifier.type == 'HOOK' and modifier.name.startswith("Hook "))
            or (modifier.type == 'NODES' and modifier.name == MODIFIER))


def _rope_modifiers(ob, knots) -> None:
    """A Hook per knot, then the "Rope" Geometry Nodes modifier, first in the stack: the last run's updated
    in place when there are as many, else made again and moved to the top; a modifier the user added keeps
    its place after them."""
    ours = [m for m in ob.modifiers if _ours(m)]
    fits = (len(ours) == len(knots) + 1 and all(m.type == 'HOOK' for m in ours[:-1]) and ours[-1].type == 'NODES'
            and [m.name for m in ob.modifiers[:len(ours)]] == [m.name for m in ours])
    if not fits:
        for m in ours:
            ob.modifiers.remove(m)
        ours = [ob.modifiers.new(f"Hook {target.name}", 'HOOK') for target in knots]
        ours.append(ob.modifiers.new(MODIFIER, 'NODES'))
        for i, m in enumerate(ours):
            ob.modifiers.move(ob.modifiers.find(m.name), i)
    for k, (hook, target) in enumerate(zip(ours[:-1], knots, strict=True)):
        hook.name = f"Hook {target.name}"
        hook.object = target
        hook.vertex_indices_set([k])
        hook.matrix_inverse = Matrix.Identity(4)  # the knot sits at the origin: on its object exactly
        hook.falloff_type = 'NONE'
        hook.strength = 1.0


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

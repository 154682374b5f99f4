"""F-curves and bulk keyframes on every Blender we support (4.2 LTS, 4.5 LTS, 5.0).

Blender changed where F-curves live twice:

* 4.2: ``Action.fcurves`` (the legacy, slot-less action).
* 4.4+: *slotted* actions. An action has slots (one per animated ID), layers and
  keyframe strips; a strip's *channelbag* for a slot holds that ID's F-curves.
  4.4/4.5 still offer ``Action.fcurves`` for the first slot, 5.0 removed it.

This module is the only place that knows; everything else calls
:func:`new_fcurve` and :func:`set_keys`. Keys are written in bulk
(``keyframe_points.add`` + ``foreach_set``), never with ``keyframe_insert``,
which costs seconds for a few thousand frames (see bench_import).
"""

from __future__ import annotations

import bpy
import numpy as np

#: Blender's slotted-action API arrived in 4.4.
HAS_SLOTS = bpy.app.version >= (4, 4, 0)

#: Keyframe.interpolation enum values (DNA's BEZT_IPO_*), for foreach_set.
INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


def _bootstrap_object_action(ob, action_name: str | None):
    """4.4+: let Blender's C keying code make `ob`'s action, slot and channelbag, then drop its key.

    Why: ``Action.slots.new()`` from Python costs time proportional to the
    actions already in the file (5.0.1: 0.4 ms each at 6,000 actions, so an
    import of thousands of empties goes quadratic); the path behind one
    ``keyframe_insert`` makes the same action + slot in ~0.03 ms, flat.
    Returns True when it worked.
    """
    try:
        ok = ob.keyframe_insert("location", index=0, frame=0.0)
    except (RuntimeError, TypeError):
        return False
    adt = ob.animation_data
    if not ok or adt is None or adt.action is None or adt.action_slot is None:
        return False
    bag = _channelbag(adt.action, adt.action_slot)
    for fc in list(bag.fcurves):
        bag.fcurves.remove(fc)
    if action_name and adt.action.name != action_name:
        adt.action.name = action_name
    return True


def _ensure_action(id_block, action_name: str | None = None):
    """The action animating `id_block` (made when missing), and on 4.4+ its slot."""
    if HAS_SLOTS and isinstance(id_block, bpy.types.Object) and (
            id_block.animation_data is None or id_block.animation_data.action is None):
        if _bootstrap_object_action(id_block, action_name):
            adt = id_block.animation_data
            return adt.action, adt.action_slot
    adt = id_block.animation_data or id_block.animation_data_create()
    action = adt.action
    if action is None:
        action = bpy.data.actions.new(action_name or f"{id_block.name}Action")
        adt.action = action
    if not HAS_SLOTS:
        return action, None
    slot = adt.action_slot
    if slot is None:
        slot = action.slots.new(id_type=id_block.id_type, name=id_block.name)
        adt.action_slot = slot
    return action, slot


def _channelbag(action, slot):
    """4.4+: the channelbag of `slot` in the action's first layer/strip (made when missing)."""
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type='KEYFRAME')
    return strip.channelbag(slot, ensure=True)


def fcurves_of(id_block):
    """The F-curve collection animating `id_block` (empty list when not animated)."""
    adt = id_block.animation_data
    if adt is None or adt.action is None:
        return []
    if not HAS_SLOTS:
        return adt.action.fcurves
    if adt.action_slot is None:
        return []
    for layer in adt.action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(adt.action_slot)
            if bag is not None:
                return bag.fcurves
    return []


def find_fcurve(id_block, data_path: str, index: int = 0):
    """The F-curve for (data_path, index) on `id_block`, or None."""
    for fc in fcurves_of(id_block):
        if fc.data_path == data_path and fc.array_index == index:
            return fc
    return None


def new_fcurve(id_block, data_path: str, index: int = 0, group: str | None = None, action_name: str | None = None):
    """A new, empty F-curve animating `id_block`'s `data_path[index]`.

    Makes the action (named `action_name`, default "<id name>Action"), on 4.4+
    its slot and channelbag, when `id_block` has none. `group` names the
    channel group shown in the Graph Editor (e.g. "Object Transforms").
    """
    action, slot = _ensure_action(id_block, action_name)
    if not HAS_SLOTS:
        if group is not None:
            return action.fcurves.new(data_path, index=index, action_group=group)
        return action.fcurves.new(data_path, index=index)
    bag = _channelbag(action, slot)
    fc = bag.fcurves.new(data_path, index=index)
    if group is not None:
        grp = bag.groups.get(group) or bag.groups.new(group)
        fc.group = grp
    return fc


def set_keys(fcurve, frames, values, interpolation: str = "LINEAR"):
    """Append keys (frames[i], values[i]) to `fcurve` in one bulk write.

    `frames`, `values`: (K,) array-likes (frames in Blender scene frames, values
    in the property's own unit). `interpolation`: "CONSTANT", "LINEAR" or
    "BEZIER", the same for every key. Frames must be strictly increasing and
    later than any key already on the curve.
    """
    frames = np.asarray(frames, dtype=np.float32).ravel()
    values = np.asarray(values, dtype=np.float32).ravel()
    if frames.shape != values.shape:
        raise ValueError(f"set_keys: {len(frames)} frames but {len(values)} values")
    k = len(frames)
    if k == 0:
        return fcurve
    points = fcurve.keyframe_points
    start = len(points)
    points.add(k)
    if start == 0:
        co = np.empty(2 * k, dtype=np.float32)
        co[0::2] = frames
        co[1::2] = values
        points.foreach_set("co", co)
        points.foreach_set("interpolation", np.full(k, INTERPOLATION[interpolation], dtype=np.int32))
    else:
        # foreach_set writes whole collections: read the old keys back and rewrite all.
        n = start + k
        co = np.empty(2 * n, dtype=np.float32)
        points.foreach_get("co", co)
        co[2 * start::2] = frames
        co[2 * start + 1::2] = values
        points.foreach_set("co", co)
        ipo = np.empty(n, dtype=np.int32)
        points.foreach_get("interpolation", ipo)
        ipo[start:] = INTERPOLATION[interpolation]
        points.foreach_set("interpolation", ipo)
    fcurve.update()
    return fcurve


def key_property(id_block, data_path, frames, values, index: int = 0, interpolation: str = "LINEAR",
                 group: str | None = None, action_name: str | None = None):
    """Shortcut: a new F-curve on `id_block` with the given keys (see :func:`set_keys`)."""
    fc = new_fcurve(id_block, data_path, index=index, group=group, action_name=action_name)
    return set_keys(fc, frames, values, interpolation)


def key_vector(id_block, data_path, frames, vectors, interpolation: str = "LINEAR",
               group: str | None = None, action_name: str | None = None):
    """Key every component of a vector property at once.

    `vectors`: (K, C) values; component c goes to ``data_path[c]``.
    """
    vectors = np.asarray(vectors, dtype=np.float32)
    return [key_property(id_block, data_path, frames, vectors[:, c], index=c, interpolation=interpolation,
                         group=group, action_name=action_name)
            for c in range(vectors.shape[1])]


def bake(fcurves, first: int, last: int):
    """Turn the keys of `fcurves` into baked samples, one per frame first..last (FCurve.convert_to_samples).

    A key is a 72-byte Bezier triple, a sample 16 bytes, and Blender's depsgraph (and its file writer)
    copies every action it evaluates: a ten-minute take keyed at every frame is gigabytes, baked a fifth
    of that. Baked curves play the same (linear between frames); to edit one in the Graph Editor, Channel
    ▸ Keys ▸ Unbake Curve (Convert to Keyframes) gives the keys back.
    """
    for fc in fcurves:
        fc.convert_to_samples(int(first), int(last) + 1)  # [start, end): one sample per frame, last included


def is_baked(fcurve) -> bool:
    """Whether `fcurve` holds baked samples (and so no keys)."""
    return not len(fcurve.keyframe_points) and bool(len(fcurve.sampled_points))


def points_of(fcurve):
    """`fcurve`'s keys, or its baked samples when it is baked (both have `co`)."""
    return fcurve.sampled_points if is_baked(fcurve) else fcurve.keyframe_points


def unbake(fcurve) -> bool:
    """Give a baked `fcurve` its keys back, one per sample (FCurve.convert_to_keyframes: the Graph Editor's
    Unbake Curve), so they can be selected and edited; returns whether it was baked."""
    if not is_baked(fcurve):
        return False
    samples = fcurve.sampled_points
    first, last = samples[0].co[0], samples[len(samples) - 1].co[0]
    fcurve.convert_to_keyframes(int(round(first)), int(round(last)) + 1)
    points = fcurve.keyframe_points  # LINEAR, as the keys were before baking: sub-frames play as the samples did
    points.foreach_set("interpolation", np.full(len(points), INTERPOLATION["LINEAR"], dtype=np.int32))
    fcurve.update()
    return True


def read_keys(fcurve):
    """(K,) frames and (K,) values of `fcurve`'s keys (or of its baked samples), float32."""
    points = points_of(fcurve)
    k = len(points)
    co = np.empty(2 * k, dtype=np.float32)
    points.foreach_get("co", co)
    return co[0::2].copy(), co[1::2].copy()

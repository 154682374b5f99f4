"""The pose of things over a take, read from Blender: bone heads, bone matrices, object paths.

The samplers step the scene through the given scene frames (frame_set, which
evaluates animation, drivers and constraints) and put the current frame back
afterwards. A frame change evaluates every action in the depsgraph, and a
ten-minute take holds millions of keys: while they step, only the collections
holding what is sampled stay in the view layer (:func:`evaluating_only`), so
sampling a skeleton over 72,000 frames costs the skeleton's evaluation, not the
whole take's. Keyed empties (the rope traces, the character markers) are not
stepped at all: :func:`keyed_paths` reads their keys. Positions are world
metres (Blender's Z up).
"""

from __future__ import annotations

import math
from contextlib import contextmanager

import bpy
import numpy as np

from . import anim_keys


def _settings_pointers(scene, keep):
    """[(item, property, object)]: the add-on's scene settings that point at an object not in `keep`
    (the panel's per-trace results point at the trace empties)."""
    props = getattr(scene, "ropemocap", None)
    found = []
    if props is None:
        return found
    for prop in props.bl_rna.properties:
        if prop.type != 'COLLECTION':
            continue
        for item in getattr(props, prop.identifier):
            for sub in item.bl_rna.properties:
                if sub.type == 'POINTER' and sub.identifier != "rna_type":
                    value = getattr(item, sub.identifier)
                    if isinstance(value, bpy.types.Object) and value not in keep:
                        found.append((item, sub.identifier, value))
    return found


@contextmanager
def evaluating_only(scene, objects):
    """Exclude, for the duration, every top-level collection of the view layer holding none of
    `objects` (objects in the scene's root collection always stay).

    The scene's own settings that point at other objects (the panel's trace results) are cleared for
    the duration too: the depsgraph evaluates the animation of whatever a scene's properties point at,
    excluded or not (a ten-minute take's 14 trace actions: 145 MB copied at the first evaluation)."""
    view_layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
    needed = {coll for ob in objects for coll in ob.users_collection}
    pointers = _settings_pointers(scene, set(objects))
    for item, name, _value in pointers:
        setattr(item, name, None)
    changed = []
    for layer in view_layer.layer_collection.children:
        coll = layer.collection
        if layer.exclude or coll in needed or any(c in needed for c in coll.children_recursive):
            continue
        layer.exclude = True
        changed.append(layer.collection.name)
    try:
        yield
    finally:
        for layer in view_layer.layer_collection.children:
            if layer.collection.name in changed:
                layer.exclude = False
        for item, name, value in pointers:
            setattr(item, name, value)


def release_evaluation(scene) -> None:
    """Drop the evaluated copies the view layer's depsgraph holds (every collection out of it for one
    update): a long take's skeleton action is copied there, 76 MB, until the next evaluation needs it."""
    with evaluating_only(scene, []):
        view_layer = bpy.context.view_layer if bpy.context.scene == scene else scene.view_layers[0]
        view_layer.update()


def keyed_paths(objects, frames) -> np.ndarray:
    """(len(frames), M, 3) float32 positions of empties animated by location keys (LINEAR, the add-on's),
    NaN where their keyed visibility hides them, read from the keys without evaluating the scene.

    For the add-on's trace and character empties (no parent, no constraint): their world position is
    their keyed location. Float32, the keys' own precision: a long take's character set is
    (72,000, 300, 3), 260 MB so and twice that in float64."""
    frames = np.asarray(frames, dtype=np.float64)
    out = np.full((len(frames), len(objects), 3), np.nan, dtype=np.float32)
    for m, ob in enumerate(objects):
        for axis in range(3):
            fc = anim_keys.find_fcurve(ob, "location", axis)
            if fc is None:
                out[:, m, axis] = ob.location[axis]
                continue
            key_frames, values = anim_keys.read_keys(fc)
            out[:, m, axis] = np.interp(frames, key_frames, values)
        hidden = anim_keys.find_fcurve(ob, "hide_viewport", 0)
        if hidden is not None:
            key_frames, values = anim_keys.read_keys(hidden)
            at = np.searchsorted(key_frames, frames, side="right") - 1  # CONSTANT: the last key at or before
            out[(at >= 0) & (values[np.maximum(at, 0)] > 0.5), m] = np.nan
        elif ob.hide_viewport:
            out[:, m] = np.nan
    return out


def sample_bone_world_matrices(scene, armature, frames) -> np.ndarray:
    """(len(frames), B, 4, 4) world matrices (armature world @ pose matrix: the bone's head frame) of
    every pose bone, in ``armature.pose.bones`` order, at the given scene frames."""
    frame_before = scene.frame_current
    bones = list(armature.pose.bones)
    out = np.empty((len(frames), len(bones), 4, 4), dtype=np.float64)
    with evaluating_only(scene, [armature]):
        for i, frame in enumerate(frames):
            scene.frame_set(int(frame))
            mw = armature.matrix_world
            for j, pb in enumerate(bones):
                out[i, j] = np.array(mw @ pb.matrix)
        scene.frame_set(frame_before)
    return out


def sample_bone_heads(scene, armature, bone_names, frames) -> np.ndarray:
    """(len(frames), J, 3) world positions (metres) of the bones' heads at the given scene frames."""
    frame_before = scene.frame_current
    out = np.empty((len(frames), len(bone_names), 3), dtype=np.float64)
    bones = [armature.pose.bones[name] for name in bone_names]
    with evaluating_only(scene, [armature]):
        for i, frame in enumerate(frames):
            whole = int(math.floor(frame))
            scene.frame_set(whole, subframe=float(frame - whole))
            mw = armature.matrix_world
            for j, pb in enumerate(bones):
                out[i, j] = mw @ pb.head
        scene.frame_set(frame_before)
    return out


def sample_object_paths(scene, objects, frames) -> np.ndarray:
    """(len(frames), M, 3) world positions of objects at scene frames; NaN where hidden.

    What the panel uses when the character markers exist only as animated
    empties (a hidden empty is a gap in its trajectory).
    """
    frame_before = scene.frame_current
    out = np.full((len(frames), len(objects), 3), np.nan, dtype=np.float64)
    with evaluating_only(scene, objects):
        for i, frame in enumerate(frames):
            scene.frame_set(int(frame))
            for m, ob in enumerate(objects):
                if not ob.hide_viewport:
                    out[i, m] = ob.matrix_world.translation
        scene.frame_set(frame_before)
    return out


def object_paths(scene, objects, frames) -> np.ndarray:
    """(len(frames), M, 3) world positions of objects (NaN where hidden): read from their keys when they
    are keyed empties with no parent and no constraint (:func:`keyed_paths`, float32), else sampled."""
    plain = all(ob.parent is None and not ob.constraints and anim_keys.find_fcurve(ob, "location", 0) is not None
                for ob in objects)
    return keyed_paths(objects, frames) if plain else sample_object_paths(scene, objects, frames)

"""The pose of things over a take, read from Blender: bone heads, bone matrices, object paths.

Each function steps the scene through the given scene frames (frame_set,
which evaluates animation, drivers and constraints) and puts the current
frame back afterwards. Positions are world metres (Blender's Z up).
"""

from __future__ import annotations

import math

import numpy as np


def sample_bone_world_matrices(scene, armature, frames) -> np.ndarray:
    """(len(frames), B, 4, 4) world matrices (armature world @ pose matrix: the bone's head frame) of
    every pose bone, in ``armature.pose.bones`` order, at the given scene frames."""
    frame_before = scene.frame_current
    bones = list(armature.pose.bones)
    out = np.empty((len(frames), len(bones), 4, 4), dtype=np.float64)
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
    for i, frame in enumerate(frames):
        scene.frame_set(int(frame))
        for m, ob in enumerate(objects):
            if not ob.hide_viewport:
                out[i, m] = ob.matrix_world.translation
    scene.frame_set(frame_before)
    return out

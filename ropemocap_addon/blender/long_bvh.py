"""A long BVH imported by Blender's own importer a stretch of frames at a time.

Blender's BVH importer (io_anim_bvh) holds the whole motion as Python objects
while it works: every word of the file, then a tuple per joint and frame, then
its 72-byte keys. A ten-minute 120 Hz take of a 22-joint skeleton costs a
gigabyte that way (measured by ``bench import --build-skeleton``), and its
reference cycles keep most of it until the garbage collector runs. So a long
BVH is cut at its frame lines into stretches of :data:`STRETCH_FRAMES`: each
stretch is a BVH of its own (the file's hierarchy and ``Frame Time:`` line as
they are, ``Frames:`` the stretch's count, then its lines; nothing of the
motion is parsed here), imported by the importer with the same options. Each
F-curve's values are copied into one array, the stretch's armature is deleted,
and the first stretch's armature gets the whole motion back: keys at the same
frames as one import would have made, or baked samples (one per frame, 16
bytes instead of 72; :func:`ropemocap_addon.blender.anim_keys.bake`).

Stretches overlap by one frame. The importer keeps each Euler rotation
continuous with the frame before, so a stretch starts from its own choice among
the angles giving the same rotation (a whole turn on any axis, and
``(a + pi, pi - b, c + pi)`` along the rotation order); the shared frame says
which choice continues the stretch before, and the whole stretch is moved onto
it (both are isometries of the angles, so the importer's own continuity is kept
frame to frame). The result is what one import gives, to float precision
(tests/blender/test_long_bvh.py).
"""

from __future__ import annotations

import gc
import math
import tempfile
from pathlib import Path

import bpy
import numpy as np

from . import anim_keys

#: frames per stretch: the importer's own memory is about 14 kB a frame (22 joints), 60 MB a stretch
STRETCH_FRAMES = 4000


def frame_count(path) -> int | None:
    """The ``Frames:`` count of a BVH's MOTION header (None when it has none). Reads only the header."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            words = line.split()
            if len(words) == 2 and words[0].lower() == "frames:":
                try:
                    return int(words[1])
                except ValueError:
                    return None
            if len(words) == 3 and words[0].lower() == "frame" and words[1].lower() == "time:":
                return None
    return None


def stretches(path, length: int = STRETCH_FRAMES):
    """Yield (index of the stretch's first frame in the file, BVH text of the stretch).

    Each stretch holds up to `length` frames, the first one the last of the
    stretch before. Blank lines are skipped, as the importer does.
    """
    if length < 2:
        raise ValueError("a stretch must hold at least 2 frames")
    with open(path, encoding="utf-8", errors="replace") as fh:
        header = []
        for line in fh:
            words = line.split()
            header.append(None if len(words) == 2 and words[0].lower() == "frames:" else line.rstrip("\r\n"))
            if len(words) == 3 and words[0].lower() == "frame" and words[1].lower() == "time:":
                break

        def text(lines):
            head = [f"Frames: {len(lines)}" if h is None else h for h in header]
            return "\n".join(head + lines) + "\n"

        first, lines = 0, []
        for line in fh:
            if not line.strip():
                continue
            lines.append(line.rstrip("\r\n"))
            if len(lines) == length:
                yield first, text(lines)
                first += length - 1
                lines = lines[-1:]
        if len(lines) > 1 or (first == 0 and lines):
            yield first, text(lines)


def _curve_values(armature):
    """[(data_path, index)], (K,) key frames of the first curve and (K, C) values of every F-curve."""
    curves = list(anim_keys.fcurves_of(armature))
    keys = [(fc.data_path, fc.array_index) for fc in curves]
    values, frames = [], None
    for fc in curves:
        k_frames, k_values = anim_keys.read_keys(fc)
        frames = k_frames if frames is None else frames
        values.append(k_values)
    return keys, frames, (np.stack(values, axis=1) if values else np.zeros((0, 0), np.float32))


def euler_flip(angles, order: str) -> np.ndarray:
    """(..., 3) Euler angles (x, y, z) -> the other angles of the same rotation in rotation order `order`
    ("XYZ", "ZXY", ...): the first and last axis turned by pi, the middle one mirrored."""
    out = np.array(angles, dtype=np.float64, copy=True)
    axis = {"X": 0, "Y": 1, "Z": 2}
    a, b, c = (axis[ch] for ch in order)
    out[..., a] += math.pi
    out[..., b] = math.pi - out[..., b]
    out[..., c] += math.pi
    return out


def continue_euler(previous, block, order: str) -> np.ndarray:
    """(S, 3) Euler angles of a stretch moved onto the angles that continue `previous` (3,).

    `block[0]` and `previous` are the same frame's rotation; of the angles
    giving that rotation (a whole turn on any axis, with or without
    :func:`euler_flip`), the nearest to `previous` is taken, and the same move
    is applied to the whole stretch.
    """
    previous = np.asarray(previous, dtype=np.float64)
    block = np.asarray(block, dtype=np.float64)
    best = None
    for flipped in (False, True):
        moved = euler_flip(block, order) if flipped else block
        turns = np.round((previous - moved[0]) / (2 * math.pi))
        error = float(np.abs(moved[0] + 2 * math.pi * turns - previous).max())
        if best is None or error < best[0]:
            best = (error, moved, turns)
    _, moved, turns = best
    return moved + 2 * math.pi * turns


def _continue_rotations(armature, keys, previous, block):
    """(S, C) a stretch's values with every Euler rotation continued from `previous` (C,)."""
    block = block.astype(np.float64)
    by_path = {}
    for c, (path, index) in enumerate(keys):
        if path.endswith(".rotation_euler"):
            by_path.setdefault(path, {})[index] = c
    for path, columns in by_path.items():
        if sorted(columns) != [0, 1, 2]:
            continue
        owner = armature.path_resolve(path.rsplit(".", 1)[0])
        order = getattr(owner, "rotation_mode", "XYZ")
        if len(order) != 3:  # not an Euler mode (keys on rotation_euler all the same)
            continue
        cols = [columns[0], columns[1], columns[2]]
        block[:, cols] = continue_euler(previous[cols], block[:, cols], order)
    return block


def give_back_freed_memory() -> None:
    """Return the free pages of the C heap to the system (glibc's ``malloc_trim``; elsewhere nothing).

    glibc keeps what is freed in its heap for the next allocation, so after the importer's millions
    of small objects the process would stay as large as at its busiest: measured on a ten-minute take,
    200 MB resident that nothing uses.
    """
    try:
        import ctypes

        trim = getattr(ctypes.CDLL(None), "malloc_trim", None)
    except (OSError, TypeError, AttributeError):
        return
    if trim is not None:
        trim(0)


def remove_armature(armature) -> None:
    """Delete an armature object with its armature data and action when nothing else uses them
    (a long take's skeleton keys weigh hundreds of megabytes)."""
    data = armature.data
    action = armature.animation_data.action if armature.animation_data else None
    bpy.data.objects.remove(armature)
    if data is not None and data.users == 0:
        bpy.data.armatures.remove(data)
    if action is not None and action.users == 0:
        bpy.data.actions.remove(action)


def import_in_stretches(path, import_file, *, length: int = STRETCH_FRAMES, bake: bool = False):
    """Import the BVH at `path` stretch by stretch; returns the armature object.

    import_file(stretch_path) -> armature: one import of a BVH file with
    Blender's importer (the caller's options); the stretch files carry the
    original file's name. The armature returned is the first stretch's, with
    every frame's keys (LINEAR, one per frame from the first stretch's first
    key frame on), baked into samples when `bake`.
    """
    path = Path(path)
    main, keys, start, blocks = None, None, 0.0, []
    with tempfile.TemporaryDirectory(prefix="ropemocap_bvh_") as tmp:
        part = Path(tmp) / path.name
        for _first, text in stretches(path, length):
            part.write_text(text, encoding="utf-8")
            armature = import_file(part)
            these, frames, values = _curve_values(armature)
            if main is None:
                main, keys, blocks = armature, these, [values]
                start = float(frames[0]) if frames is not None and len(frames) else 1.0
            else:
                remove_armature(armature)
                if these != keys:
                    raise ValueError(f"{path}: a stretch of the file animates other channels than its first")
                blocks.append(_continue_rotations(main, keys, blocks[-1][-1], values)[1:].astype(np.float32))
            del armature, values
            gc.collect()  # the importer's joints hold their motion in reference cycles
            give_back_freed_memory()
    if main is None:
        raise ValueError(f"{path}: the BVH has no motion")
    values = np.concatenate(blocks, axis=0)
    del blocks
    frames = start + np.arange(values.shape[0], dtype=np.float64)
    curves = list(anim_keys.fcurves_of(main))
    for c, fc in enumerate(curves):
        fc.keyframe_points.clear()
        anim_keys.set_keys(fc, frames, values[:, c], interpolation="LINEAR")
        if bake:
            anim_keys.bake([fc], int(round(frames[0])), int(round(frames[-1])))
    return main

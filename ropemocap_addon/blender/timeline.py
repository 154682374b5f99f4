"""File frame numbers <-> Blender scene frames.

A take's frame index k (0..F-1) with file frame number ``frame_numbers[k]`` is
shown at scene frame ``start_frame + frame_numbers[k] - frame_numbers[0]``:
the file's spacing is kept (a take exported every 2nd frame keeps its gaps),
and the first frame lands on the import option "start frame".
"""

from __future__ import annotations

import numpy as np


def scene_frames(frame_numbers, start_frame: int) -> np.ndarray:
    """(F,) int64 scene frame of each take frame."""
    frame_numbers = np.asarray(frame_numbers, dtype=np.int64)
    if len(frame_numbers) == 0:
        return frame_numbers.copy()
    return frame_numbers - frame_numbers[0] + int(start_frame)


def frame_index_at(frame_numbers, start_frame: int, scene_frame: int) -> int | None:
    """Take frame index shown at `scene_frame`, or None when the take has no frame there."""
    frames = scene_frames(frame_numbers, start_frame)
    k = int(np.searchsorted(frames, scene_frame))
    if k < len(frames) and frames[k] == scene_frame:
        return k
    return None


def fps_to_scene(fps: float) -> tuple[int, float]:
    """(render.fps, render.fps_base) that give `fps` exactly enough (29.97 -> 30, 1.001)."""
    rounded = round(fps)
    if abs(fps - rounded) < 1e-6 * max(1.0, fps):
        return int(rounded), 1.0
    whole = int(np.ceil(fps))
    return whole, whole / fps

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


def capture_frame(scene_frame: int, first_number: int, start_frame: int) -> int:
    """The file's own frame number shown at `scene_frame` (the take's first frame `first_number` sits at
    scene frame `start_frame`)."""
    return int(scene_frame) - int(start_frame) + int(first_number)


def frame_text(scene_frame: int, first_number: int, start_frame: int) -> str:
    """How a frame is written everywhere in the add-on: the scene frame, and the capture file's frame
    number beside it where they differ ("61 (capture 60)"), so the README's and the command line's
    capture frame numbers and the timeline's scene frames can be matched at a glance."""
    capture = capture_frame(scene_frame, first_number, start_frame)
    return f"{int(scene_frame)}" if capture == int(scene_frame) else f"{int(scene_frame)} (capture {capture})"


def take_frame_text(take, scene_frame: int) -> str:
    """:func:`frame_text` for a take collection (its first capture frame and start frame are stored
    on it at import); just the scene frame for a take imported without them."""
    if take is None or "ropemocap_first_frame" not in take:
        return f"{int(scene_frame)}"
    return frame_text(scene_frame, int(take["ropemocap_first_frame"]), int(take["ropemocap_start_frame"]))

"""Points that ride a moving frame rigidly: a rope's end in the hand, a skin marker on its bone.

A frame is a (4, 4) matrix from its own space to the world at each of T
frames (a bone's pose in Blender: armature world matrix @ pose matrix). A
point fixed in it at offset o sits at ``M_t @ o`` in the world. Given the
world path of something (a rope end, a marker), the offset that fits it best
in the least-squares sense is the mean of the path seen from the frame,
``mean_t(M_t^-1 @ x_t)`` (exact for rigid frames), and how far the path
strays from that fixed point says whether it rides the frame at all.

Lengths are in the world's unit (metres in Blender); NaN marks a missing sample.
"""

from __future__ import annotations

import numpy as np


def to_local(matrices, points):
    """(..., 3) `points` seen from the frames: matrices (..., 4, 4), points (..., 3), broadcast."""
    inverse = np.linalg.inv(np.asarray(matrices, dtype=np.float64))
    points = np.asarray(points, dtype=np.float64)
    return np.einsum("...ij,...j->...i", inverse[..., :3, :3], points) + inverse[..., :3, 3]


def to_world(matrices, offset):
    """(..., 3) world path of the point fixed at `offset` (3,) (or (..., 3)) in the frames."""
    matrices = np.asarray(matrices, dtype=np.float64)
    return np.einsum("...ij,...j->...i", matrices[..., :3, :3], np.asarray(offset, dtype=np.float64)) + \
        matrices[..., :3, 3]


def fixed_point(matrices, points):
    """The offset (3,) in the frames that best follows `points` (T, 3), and (T,) how far its world
    path is from them. matrices: (T, 4, 4). Frames where a point is NaN are left out."""
    local = to_local(matrices, points)  # (T, 3)
    offset = np.nanmean(local, axis=0)
    return offset, np.linalg.norm(to_world(matrices, offset) - points, axis=-1)


def rider_residuals(matrices, points):
    """(M, B) RMS distance (world unit) of each point path from the best point fixed in each frame.

    matrices: (T, B, 4, 4) B frames (bones) at T frames; points: (T, M, 3)
    paths, NaN where absent. A marker that rides bone b rigidly has a small
    residual in column b. Points seen on fewer than 3 frames get +inf.
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    inverse = np.linalg.inv(matrices)  # (T, B, 4, 4)
    local = np.einsum("tbij,tmj->tmbi", inverse[..., :3, :3], points) + inverse[:, None, :, :3, 3]  # (T, M, B, 3)
    seen = np.all(np.isfinite(points), axis=-1)  # (T, M)
    count = seen.sum(axis=0)  # (M,)
    local = np.where(seen[..., None, None], local, 0.0)
    mean = local.sum(axis=0) / np.maximum(count, 1)[:, None, None]  # (M, B, 3)
    # the spread in the bone's own space equals the world distance for rigid (unscaled) frames
    spread = np.where(seen[..., None], np.sum((local - mean[None]) ** 2, axis=-1), 0.0)  # (T, M, B)
    residual = np.sqrt(spread.sum(axis=0) / np.maximum(count, 1)[:, None])
    residual[count < 3] = np.inf
    return residual


def segment_distances(matrices, lengths, points, head_weight=0.25):
    """(M, B) how far each point path sits from each bone: the mean distance from the bone's segment (its
    head, the frame's origin, to its tail, `lengths` (B,) along the frame's +Y: Blender's bone axis), plus
    `head_weight` x the distance from its head (a marker at a joint sits on the bone that starts there).
    matrices: (T, B, 4, 4); points: (T, M, 3), NaN where absent."""
    matrices = np.asarray(matrices, dtype=np.float64)
    head = matrices[..., :3, 3]  # (T, B, 3)
    axis = matrices[..., :3, 1] * np.asarray(lengths, dtype=np.float64)[None, :, None]  # head -> tail
    rel = np.asarray(points, dtype=np.float64)[:, :, None, :] - head[:, None]  # (T, M, B, 3)
    along = np.clip(np.sum(rel * axis[:, None], axis=-1) / np.maximum(np.sum(axis * axis, axis=-1), 1e-12)[:, None],
                    0.0, 1.0)
    distance = np.linalg.norm(rel - along[..., None] * axis[:, None], axis=-1)  # (T, M, B), NaN where absent
    distance = distance + head_weight * np.linalg.norm(rel, axis=-1)
    seen = np.isfinite(distance)
    return np.where(seen, distance, 0.0).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)


def rider_names(frame_names, residuals, max_residual, distances=None, tie=(0.0005, 0.25)):
    """Name each point after the frame it rides: (M,) names or None, (M,) the residual of that fit and
    (M,) the index of that frame.

    residuals: (M, B) as :func:`rider_residuals`. A point rides its best frame
    when that residual is at most `max_residual`; several riders of one frame
    are named "Frame", "Frame.001", ... from the best fit on (Blender's style).
    Bones that never move against each other fit a marker equally well: among
    the frames fitting within `tie` = (absolute, relative) of the best (0.5 mm
    + 25 %: the capture's noise), the one the point sits nearest
    (`distances`, (M, B) as :func:`segment_distances`) wins (a skin marker sits
    on its own bone).
    """
    residuals = np.asarray(residuals, dtype=np.float64)
    if distances is not None and residuals.size:
        best_fit = residuals.min(axis=1, keepdims=True)
        close = residuals <= best_fit * (1.0 + tie[1]) + tie[0]
        best = np.argmin(np.where(close, np.asarray(distances, dtype=np.float64), np.inf), axis=1)
    else:
        best = np.argmin(residuals, axis=1) if residuals.size else np.zeros(len(residuals), dtype=np.int64)
    fit = residuals[np.arange(len(residuals)), best] if residuals.size else np.full(len(residuals), np.inf)
    names: list[str | None] = [None] * len(residuals)
    for b in np.unique(best):
        riders = [m for m in np.flatnonzero(best == b) if fit[m] <= max_residual]
        for rank, m in enumerate(sorted(riders, key=lambda m: fit[m])):
            names[m] = frame_names[b] if rank == 0 else f"{frame_names[b]}.{rank:03d}"
    return names, fit, best

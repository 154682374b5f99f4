"""Gap-filling baselines, as commercial tools run them on *labelled* trajectories.

Each function fills frames ``start .. stop - 1`` of one marker trajectory
``traj``: an (F, 3) float array in any length unit, NaN where the marker has no
sample (the gap itself is NaN too). It returns the (stop - start, 3) estimate
in the same unit. Frames are equally spaced, so time is the frame index.

- ``linear_fill``: straight line between the last sample before and the first after.
- ``spline_fill``: a cubic spline through a few samples on each side (Vicon's
  and Motive's "spline fill").
- ``pattern_fill``: the gap follows a donor's motion (here the interpolation of
  the block's two rope neighbours), offset so it joins both ends (Vicon's
  "pattern fill", Motive's "pattern-based" fill).
- ``neighbour_fill``: the causal form (what a live tool can do, and what the thesis's
  N term is): the marker's last sample moved as its rope neighbours moved since,
  from past samples only (the online target's baseline).
"""

from __future__ import annotations

import numpy as np


class FillError(ValueError):
    """The trajectory has no sample on one side of the gap."""


def _finite_rows(traj: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(traj), axis=1)


def _neighbour_samples(traj: np.ndarray, start: int, stop: int, count: int, search: int):
    """Frame indices of up to `count` samples before `start` and after `stop - 1`
    (nearest first, at most `search` frames away). FillError when a side has none."""
    seen = _finite_rows(traj)
    before = [k for k in range(start - 1, max(start - 1 - search, -1), -1) if seen[k]][:count]
    after = [k for k in range(stop, min(stop + search, len(traj))) if seen[k]][:count]
    if not before or not after:
        raise FillError(f"no sample on {'the left' if not before else 'the right'} of the gap at frame {start}")
    return sorted(before), after


def linear_fill(traj: np.ndarray, start: int, stop: int) -> np.ndarray:
    """(n, 3): linear interpolation between the nearest samples around the gap."""
    before, after = _neighbour_samples(traj, start, stop, 1, len(traj))
    a, b = before[-1], after[0]
    t = (np.arange(start, stop) - a) / float(b - a)
    return traj[a] + t[:, None] * (traj[b] - traj[a])


def spline_fill(traj: np.ndarray, start: int, stop: int, context: int = 4, search: int = 15) -> np.ndarray:
    """(n, 3): cubic spline (scipy's, not-a-knot ends) through up to `context`
    samples on each side, taken within `search` frames of the gap.

    With fewer than four samples in all the spline is not defined; the fill then
    falls back to linear interpolation (it is what a tool would do).
    """
    before, after = _neighbour_samples(traj, start, stop, context, search)
    knots = np.array(before + after)
    if len(knots) < 4:
        return linear_fill(traj, start, stop)
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(knots.astype(np.float64), traj[knots].astype(np.float64), axis=0)
    return spline(np.arange(start, stop, dtype=np.float64))


def _interpolated_over(traj: np.ndarray, first: int, last: int) -> np.ndarray | None:
    """(last - first + 1, 3) the donor over frames first..last, its own missing
    samples filled linearly; None when it has no sample at or before `first` or
    at or after `last` (it cannot be a donor without extrapolating)."""
    seen = np.flatnonzero(_finite_rows(traj))
    if len(seen) == 0 or seen[0] > first or seen[-1] < last:
        return None
    frames = np.arange(first, last + 1)
    return np.stack([np.interp(frames, seen, traj[seen, c]) for c in range(3)], axis=1)


def pattern_fill(traj: np.ndarray, start: int, stop: int, donors, weights) -> np.ndarray:
    """(n, 3): fill that follows the donors' motion, offset to join both ends.

    donors: list of (F, 3) trajectories (NaN where missing; their own short gaps
    are filled linearly), weights: one non-negative weight each. The donor
    motion is d(t) = Σ w_i d_i(t) / Σ w_i; with a = last sample before the gap
    and b = first after, the offset x - d is blended linearly from its value at
    a to its value at b. Exact whenever x(t) - d(t) changes linearly over the
    gap, e.g. a marker that moves rigidly (in translation) with its neighbours.
    With no usable donor it falls back to linear interpolation.
    """
    before, after = _neighbour_samples(traj, start, stop, 1, len(traj))
    a, b = before[-1], after[0]
    motion = _donor_motion(donors, weights, a, b, _interpolated_over)
    if motion is None:
        return linear_fill(traj, start, stop)
    off_a = traj[a] - motion[0]
    off_b = traj[b] - motion[-1]
    t = (np.arange(start, stop) - a) / float(b - a)
    offset = off_a + t[:, None] * (off_b - off_a)
    return motion[start - a:stop - a] + offset


def _donor_motion(donors, weights, first: int, last: int, over) -> np.ndarray | None:
    """(last - first + 1, 3) the donors' weighted mean motion Σ w_i d_i / Σ w_i over frames first..last, each
    donor's frames read by `over(donor, first, last)` (None: that donor cannot be used); None when no donor
    can."""
    motion = np.zeros((last - first + 1, 3))
    total = 0.0
    for donor, w in zip(donors, weights, strict=True):
        if w <= 0:
            continue
        d = over(np.asarray(donor, dtype=np.float64), first, last)
        if d is None:
            continue
        motion += w * d
        total += w
    return motion / total if total > 0.0 else None


def _held_over(traj: np.ndarray, first: int, last: int) -> np.ndarray | None:
    """(last - first + 1, 3) the donor over frames first..last, each missing sample its last sample before
    (causal: nothing after a frame is used for it); None when it has no sample at or before `first`."""
    seen = np.flatnonzero(_finite_rows(traj[:last + 1]))
    if len(seen) == 0 or seen[0] > first:
        return None
    frames = np.arange(first, last + 1)
    return traj[seen[np.searchsorted(seen, frames, side="right") - 1]].astype(np.float64)


def neighbour_fill(traj: np.ndarray, start: int, stop: int, donors, weights) -> np.ndarray:
    """(n, 3): the causal neighbour-displacement fill: x(k) = x(a) + d(k) - d(a), with a the last sample
    before the gap and d(t) = Σ w_i d_i(t) / Σ w_i the donors' motion, each donor held at its last sample
    where it is missing itself. Uses no sample after frame k for frame k (a live fill). Exact for a marker
    that moves rigidly (in translation) with its neighbours; with no usable donor it holds x(a).
    FillError when the marker has no sample before the gap."""
    seen = np.flatnonzero(_finite_rows(traj[:start]))
    if len(seen) == 0:
        raise FillError(f"no sample on the left of the gap at frame {start}")
    a = int(seen[-1])
    motion = _donor_motion(donors, weights, a, stop - 1, _held_over)
    if motion is None:
        return np.repeat(traj[a][None].astype(np.float64), stop - start, axis=0)
    return traj[a] + (motion[start - a:] - motion[0])


def neighbour_donors(first_marker: int, n_markers: int, n_rope: int, marker: int):
    """The rope neighbours of a held-back block, and marker `marker`'s weights for them.

    Block = first_marker .. first_marker + n_markers - 1 of a rope of n_rope
    markers. Returns ([donor marker indices], [weights]): the marker just before
    and just after the block (those that exist), weighted by closeness along the
    rope (index distance), so a marker next to one neighbour follows it most.
    """
    lo, hi = first_marker - 1, first_marker + n_markers
    donors, weights = [], []
    span = float(hi - lo)
    if lo >= 0:
        donors.append(lo)
        weights.append((hi - marker) / span if hi < n_rope else 1.0)
    if hi < n_rope:
        donors.append(hi)
        weights.append((marker - lo) / span if lo >= 0 else 1.0)
    return donors, weights

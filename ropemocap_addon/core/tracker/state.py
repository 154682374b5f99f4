"""The rope tracking state both methods fill in: per frame and trace, a position and a status."""

from __future__ import annotations

import numpy as np

from .api import INVENTED, OBSERVED


class RopeArrays:
    """F = frames, R = traces, N = input points. Positions in file units/axes.

    pos       (F, R, 3) float32: observed point or invented estimate (NaN until a pass reaches it).
    status    (F, R) uint8: OBSERVED / INVENTED.
    pidx      (F, R) int64: index into session.points of the observed point, -1 when invented.
    point_trace (N,) int32: per input point, the trace that took it, -1 none.
    """

    def __init__(self, n_frames: int, n_traces: int, n_points: int):
        self.pos = np.full((n_frames, n_traces, 3), np.nan, dtype=np.float32)
        self.status = np.full((n_frames, n_traces), INVENTED, dtype=np.uint8)
        self.pidx = np.full((n_frames, n_traces), -1, dtype=np.int64)
        self.point_trace = np.full(n_points, -1, dtype=np.int32)

    def reset(self, k_from: int, k_to: int):
        """Frames k_from..k_to-1 back to untracked, and no point taken (after a probe run)."""
        self.pos[k_from:k_to] = np.nan
        self.status[k_from:k_to] = INVENTED
        self.pidx[k_from:k_to] = -1
        self.point_trace.fill(-1)

    def observe(self, k, traces, point_indices, points):
        """Frame index k: traces (array) took point_indices (array) with coordinates points (M, 3)."""
        self.pos[k, traces] = points
        self.status[k, traces] = OBSERVED
        self.pidx[k, traces] = point_indices
        self.point_trace[point_indices] = traces

    def observe_frames(self, frames, trace: int, point_indices, points):
        """Trace `trace` took point_indices (M,) with coordinates points (M, 3) at frame indices frames (M,)."""
        self.pos[frames, trace] = points
        self.status[frames, trace] = OBSERVED
        self.pidx[frames, trace] = point_indices
        self.point_trace[point_indices] = trace

    def invent(self, k, traces, points):
        self.pos[k, traces] = points
        self.status[k, traces] = INVENTED
        self.pidx[k, traces] = -1

    def release_points(self, point_indices: np.ndarray, offsets: np.ndarray):
        """The traces that took point_indices (M,) let them go: those samples become invented (their
        positions kept until something re-estimates them). offsets: (F+1,) the session's."""
        if len(point_indices) == 0:
            return
        k = np.searchsorted(offsets, point_indices, side="right") - 1
        traces = self.point_trace[point_indices]
        self.status[k, traces] = INVENTED
        self.pidx[k, traces] = -1
        self.point_trace[point_indices] = -1

    def hold_outside(self, k_first: int, k_last: int):
        """Frames outside k_first..k_last get the nearest processed frame's positions, invented
        (used by the online/thesis methods for the frames before the init frame)."""
        if k_first > 0:
            self.pos[:k_first] = self.pos[k_first]
            self.status[:k_first] = INVENTED
            self.pidx[:k_first] = -1
        if k_last < len(self.pos) - 1:
            self.pos[k_last + 1:] = self.pos[k_last]
            self.status[k_last + 1:] = INVENTED
            self.pidx[k_last + 1:] = -1


def nearest_observed_neighbours(observed: np.ndarray):
    """(R,) bool -> (left, right) (R,) int64: the nearest observed trace index below / above each j
    (-1 / R when none)."""
    r = len(observed)
    ar = np.arange(r)
    left = np.maximum.accumulate(np.where(observed, ar, -1))
    left = np.concatenate(([-1], left[:-1]))
    right = np.minimum.accumulate(np.where(observed, ar, r)[::-1])[::-1]
    right = np.concatenate((right[1:], [r]))
    return left, right


#: the rope's length between two markers is estimated as this percentile of the chords seen
REST_PERCENTILE = 99.0


def refine_rest_spacing(arrays: RopeArrays, rest: np.ndarray) -> np.ndarray:
    """(R-1,) rest spacing = max(init estimate, 99th percentile of the chords observed over the take).

    A chord is never longer than the rope between two markers, and a rope that was bent at the
    init frame is taut at some time; the percentile keeps a rare wrong sample from counting.
    """
    out = rest.copy()
    obs = arrays.status == OBSERVED
    for j in range(len(rest)):
        both = obs[:, j] & obs[:, j + 1]
        if np.count_nonzero(both) >= 10:
            d = np.sqrt(((arrays.pos[both, j + 1].astype(np.float64) - arrays.pos[both, j]) ** 2).sum(axis=1))
            out[j] = max(out[j], float(np.percentile(d, REST_PERCENTILE)))
    return out

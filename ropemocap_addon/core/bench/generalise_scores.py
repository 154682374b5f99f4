"""Scores of one tracked random take against its truth, and how they pool over sessions.

Traces are mapped to true rope markers by majority (`labelling.match_traces`):
each trace to the true marker it observes most often (`trace_marker`, for
id_acc), each true marker to the trace with most votes among those mapped to it
(`marker_trace`, for cover5 and lost markers).

- id_acc: share of observed rope samples (a trace took an input point) whose
  point truly is the marker the trace is mapped to;
- false rope: share of observed rope samples whose point is a body marker or a ghost;
- cover5: share of (frame, true rope marker) pairs, hidden frames included,
  where the trace mapped to the marker is within 5 cm of its true position;
- markers lost: true rope markers (all of them are selected at the init frame)
  that no trace is mapped to;
- cubic_cover5: cover5 of an oracle that knows which point is which: a cubic
  spline through each marker's true positions at the frames it was seen (held
  beyond the first and last), the floor a tracker's cover5 must reach.

Shapes: F frames, T traces, R true rope markers, N written points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..tracker.api import OBSERVED
from .labelling import WITHIN_M, match_traces

KIND_ROPE = 0


@dataclass
class TakeScores:
    """One session's counts; pooled numbers are ratios of their sums."""

    #: observed rope samples in the scored frames, those on the trace's own marker, those on no rope at all
    observed: int
    right: int
    false: int
    #: (frame, true rope marker) pairs scored, those the mapped trace covers, those the oracle spline covers
    pairs: int
    covered: int
    oracle_covered: int
    markers: int
    lost: int

    @property
    def id_acc(self) -> float:
        return self.right / self.observed if self.observed else 0.0

    @property
    def false_rope(self) -> float:
        return self.false / self.observed if self.observed else 0.0

    @property
    def cover5(self) -> float:
        return self.covered / self.pairs if self.pairs else 0.0

    @property
    def cubic_cover5(self) -> float:
        return self.oracle_covered / self.pairs if self.pairs else 0.0


def identity_counts(rope_status: np.ndarray, rope_point_index: np.ndarray, trace_marker: np.ndarray,
                    point_kind: np.ndarray, point_marker: np.ndarray, first: int) -> tuple[int, int, int]:
    """(observed, right, false) over frames `first`.. of (F, T) status / point index; trace_marker (T,)."""
    status, pidx = rope_status[first:], rope_point_index[first:]
    observed = (status == OBSERVED) & (pidx >= 0)                 # (F', T)
    pts = pidx[observed]                                          # (S,) the points the traces took
    own = np.broadcast_to(trace_marker, observed.shape)[observed]  # (S,) each sample's trace's marker
    right = (point_kind[pts] == KIND_ROPE) & (point_marker[pts] == own) & (own >= 0)
    false = point_kind[pts] != KIND_ROPE
    return int(len(pts)), int(right.sum()), int(false.sum())


def covered_pairs(estimate: np.ndarray, truth_rope: np.ndarray, first: int, limit: float) -> int:
    """(frame, marker) pairs from frame `first` on where an (F, R, 3) estimate is within `limit` of the
    (F, R, 3) truth (same unit; NaN never covers)."""
    d = np.linalg.norm(estimate[first:].astype(np.float64) - truth_rope[first:], axis=2)  # (F', R)
    return int(np.count_nonzero(d <= limit))


def traced_positions(rope: np.ndarray, marker_trace: np.ndarray) -> np.ndarray:
    """(F, R, 3) each true marker's mapped trace positions from (F, T, 3) traces; NaN for a lost marker."""
    out = np.full((rope.shape[0], len(marker_trace), 3), np.nan)
    for j, r in enumerate(marker_trace):
        if r >= 0:
            out[:, j] = rope[:, r]
    return out


def spline_oracle(truth_rope: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(F, R, 3) cubic spline through each marker's true (F, R, 3) positions where (F, R) `seen`, held
    constant before its first and after its last seen frame; NaN for a marker never seen."""
    from scipy.interpolate import CubicSpline

    n_frames, n_rope = seen.shape
    out = np.full(truth_rope.shape, np.nan)
    frames = np.arange(n_frames, dtype=np.float64)
    for j in range(n_rope):
        knots = np.flatnonzero(seen[:, j])
        if len(knots) == 0:
            continue
        if len(knots) == 1:
            out[:, j] = truth_rope[knots[0], j]
            continue
        spline = CubicSpline(knots.astype(np.float64), truth_rope[knots, j].astype(np.float64), axis=0)
        out[:, j] = spline(np.clip(frames, knots[0], knots[-1]))
    return out


def score_take(result, truth_rope: np.ndarray, seen: np.ndarray, point_kind: np.ndarray, point_marker: np.ndarray,
               first: int, metres_per_unit: float) -> TakeScores:
    """Score a TrackResult (None: the tracker failed, nothing is covered) from frame index `first` on.

    truth_rope (F, R, 3) true positions in the session's units, seen (F, R) bool, point_kind and
    point_marker (N,) per written point as in Truth.
    """
    n_frames, n_rope = seen.shape
    limit = WITHIN_M / metres_per_unit
    oracle = covered_pairs(spline_oracle(truth_rope, seen), truth_rope, first, limit)
    pairs = (n_frames - first) * n_rope
    if result is None:
        return TakeScores(observed=0, right=0, false=0, pairs=pairs, covered=0, oracle_covered=oracle,
                          markers=n_rope, lost=n_rope)
    trace_marker, marker_trace = match_traces(result.point_trace, point_kind, point_marker, result.n_traces, n_rope)
    observed, right, false = identity_counts(result.rope_status, result.rope_point_index, trace_marker, point_kind,
                                             point_marker, first)
    covered = covered_pairs(traced_positions(result.rope, marker_trace), truth_rope, first, limit)
    return TakeScores(observed=observed, right=right, false=false, pairs=pairs, covered=covered,
                      oracle_covered=oracle, markers=n_rope, lost=int(np.sum(marker_trace < 0)))


def pooled(scores: list[TakeScores]) -> TakeScores:
    """The sum of every session's counts (its ratios are the pooled ratios)."""
    return TakeScores(**{name: sum(getattr(s, name) for s in scores) for name in TakeScores.__dataclass_fields__})


def worst_decile(values, higher_is_worse: bool = False) -> float:
    """Mean of the worst 10 % of per-session values (at least one session); NaN when there are none."""
    v = np.sort(np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64))
    if len(v) == 0:
        return float("nan")
    n = max(1, math.ceil(0.1 * len(v)))
    return float(v[-n:].mean() if higher_is_worse else v[:n].mean())

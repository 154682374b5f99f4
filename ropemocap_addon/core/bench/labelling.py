"""Labelling scores of a tracker result against ground truth.

Traces are matched to true rope markers by majority: a trace is the marker that
most of the rope points it took belong to; when two traces claim one marker,
the one with more votes keeps it and the other is unmatched.

Shapes: F frames, T tracker traces, R true rope markers, N points.
Per-point truth: kind (0 rope, 1 character, 2 ghost), marker (rope marker j or
body marker k, -1 ghost), as in :class:`ropemocap_addon.core.synth.Truth`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tracker.api import OBSERVED

#: a frame counts as "whole rope right" when every marker's trace is this close (m)
WITHIN_M = 0.05
#: an identity swap is a trace following another marker for more than this many frames
SWAP_MIN_FRAMES = 5


def match_traces(point_trace: np.ndarray, point_kind: np.ndarray, point_marker: np.ndarray, n_traces: int,
                 n_rope: int) -> tuple[np.ndarray, np.ndarray]:
    """Majority matching of traces to true rope markers.

    point_trace: (N,) the trace each point was given (-1 none). Returns
    (trace_marker (T,) true marker of each trace or -1, marker_trace (R,) the
    trace that represents each true marker or -1).
    """
    votes = np.zeros((n_traces, n_rope), dtype=np.int64)
    use = (point_trace >= 0) & (point_kind == 0) & (point_marker >= 0)
    np.add.at(votes, (point_trace[use], point_marker[use]), 1)
    trace_marker = np.where(votes.max(axis=1, initial=0) > 0, votes.argmax(axis=1) if n_rope else -1, -1)
    marker_trace = np.full(n_rope, -1, dtype=np.int64)
    for j in range(n_rope):
        claimants = np.flatnonzero(trace_marker == j)
        if len(claimants):
            marker_trace[j] = claimants[np.argmax(votes[claimants, j])]
    return trace_marker.astype(np.int64), marker_trace


@dataclass
class LabellingScores:
    """Percentages over the scored frames (from the init frame to the end)."""

    #: % of observed rope samples (written points that are rope) given to their marker's trace
    right_trace_pct: float
    #: % of observed rope samples on no trace at all (the rest of the wrong ones are on another trace)
    unclaimed_pct: float
    #: % of points the tracker put on the rope that are not rope (character or ghost)
    false_rope_pct: float
    #: % of frames where every true rope marker has a trace within WITHIN_M of it
    all_within_pct: float
    #: runs of more than SWAP_MIN_FRAMES frames where a trace follows a point that is not its marker
    #: (another rope marker or a body marker); a two-trace exchange counts two
    swaps: int
    #: true markers no trace represents
    unmatched_markers: int
    rope_samples: int
    rope_claimed: int
    frames: int
    #: (T,) the true marker each trace was matched to (-1 none): traces out of rope order mean the
    #: init phase ordered (or later swapped) them wrongly
    trace_marker: tuple = ()


def swap_runs(ids: np.ndarray, frames: np.ndarray, own: int, min_frames: int = SWAP_MIN_FRAMES) -> int:
    """Count runs where a trace's observed identity is not `own` for more than `min_frames` frames.

    ids: (S,) identity of each observed sample of one trace, in time order;
    frames: (S,) their frame indices. Invented frames in between do not break a
    run; a run's length is from its first to its last frame, inclusive.
    """
    count = 0
    i = 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[i]:
            j += 1
        if ids[i] != own and frames[j] - frames[i] + 1 > min_frames:
            count += 1
        i = j + 1
    return count


def labelling_scores(rope: np.ndarray, rope_status: np.ndarray, rope_point_index: np.ndarray,
                     point_trace: np.ndarray, point_frame: np.ndarray, point_kind: np.ndarray,
                     point_marker: np.ndarray, truth_rope: np.ndarray, first_frame: int,
                     metres_per_unit: float) -> LabellingScores:
    """Score a tracker's labelling of an untouched session.

    rope (F, T, 3) trace positions, rope_status (F, T), rope_point_index (F, T),
    point_trace (N,) as in TrackResult; point_frame (N,) frame index per point;
    truth_rope (F, R, 3) true positions, same unit as `rope`. Only frames from
    index `first_frame` on are scored (the online methods start at the init frame).
    """
    n_traces, n_rope = rope.shape[1], truth_rope.shape[1]
    trace_marker, marker_trace = match_traces(point_trace, point_kind, point_marker, n_traces, n_rope)
    scored = point_frame >= first_frame
    rope_pts = scored & (point_kind == 0) & (point_marker >= 0)
    wanted = marker_trace[point_marker[rope_pts]]
    right = (wanted >= 0) & (point_trace[rope_pts] == wanted)
    claimed = scored & (point_trace >= 0)
    false_rope = claimed & (point_kind != 0)

    frames = np.arange(first_frame, rope.shape[0])
    ok = np.ones(len(frames), dtype=bool)
    limit = WITHIN_M / metres_per_unit
    for j in range(n_rope):
        r = marker_trace[j]
        if r < 0:
            ok[:] = False
            break
        d = np.linalg.norm(rope[frames, r].astype(np.float64) - truth_rope[frames, j], axis=1)
        ok &= d <= limit  # NaN (no position) compares False

    swaps = 0
    for r in range(n_traces):
        if trace_marker[r] < 0:
            continue
        seen = np.flatnonzero((rope_status[first_frame:, r] == OBSERVED) & (rope_point_index[first_frame:, r] >= 0))
        if len(seen) == 0:
            continue
        pts = rope_point_index[first_frame + seen, r]
        # identity = (kind, marker) folded into one integer; own marker is (0, trace_marker)
        ids = point_kind[pts].astype(np.int64) * 1_000_000 + point_marker[pts]
        swaps += swap_runs(ids, seen, int(trace_marker[r]))

    n_rope_samples = int(rope_pts.sum())
    n_claimed = int(claimed.sum())
    return LabellingScores(
        right_trace_pct=100.0 * float(right.sum()) / max(n_rope_samples, 1),
        unclaimed_pct=100.0 * float(np.sum(point_trace[rope_pts] < 0)) / max(n_rope_samples, 1),
        false_rope_pct=100.0 * float(false_rope.sum()) / max(n_claimed, 1),
        all_within_pct=100.0 * float(ok.mean()) if len(ok) else 0.0,
        swaps=int(swaps),
        unmatched_markers=int(np.sum(marker_trace < 0)),
        rope_samples=n_rope_samples,
        rope_claimed=n_claimed,
        frames=int(len(frames)),
        trace_marker=tuple(int(m) for m in trace_marker),
    )

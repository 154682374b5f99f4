"""Held-back gaps for the accuracy benchmark (the thesis's Fig. 4.4 protocol).

A gap is n consecutive frames of k adjacent rope markers whose real samples are
removed from a session. Ground truth says which written point is which rope
marker, so the removed samples are real observations, and the true positions
over the gap are known. Several gaps far apart in time share one tracker run:
each is at least ``separation`` seconds clear of every other gap in the run, so
one gap's repair cannot help or hurt another's.

Shapes: F frames, R rope markers, N points of the session.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..session import Session


@dataclass(frozen=True)
class Gap:
    """k adjacent rope markers held back for n frames."""

    #: first rope marker (rope order) of the block; the block is first .. first + k - 1
    first_marker: int
    #: number of adjacent markers held back (k)
    n_markers: int
    #: frame index (0-based, into the session's frames) of the first held-back frame
    start: int
    #: gap length in frames (n)
    length: int

    @property
    def stop(self) -> int:
        """Frame index just after the gap."""
        return self.start + self.length

    @property
    def markers(self) -> range:
        return range(self.first_marker, self.first_marker + self.n_markers)


def rope_point_table(point_frame: np.ndarray, point_kind: np.ndarray, point_marker: np.ndarray,
                     point_merged: np.ndarray, n_frames: int, n_markers: int, alone: bool = True) -> np.ndarray:
    """(F, R) int64: the index of the point that is rope marker j at frame k, -1 when none.

    point_frame, point_kind, point_marker, point_merged: (N,) per point (truth's
    arrays, kind 0 = rope). With `alone`, a point that is two merged markers'
    midpoint does not count (its position is not the marker's own).
    """
    table = np.full((n_frames, n_markers), -1, dtype=np.int64)
    rope = (point_kind == 0) & (point_marker >= 0)
    if alone:
        rope &= ~point_merged.astype(bool)
    idx = np.flatnonzero(rope)
    table[point_frame[idx], point_marker[idx]] = idx
    return table


def valid_starts(observed: np.ndarray, n_markers: int, length: int, context: int, first_index: int) -> np.ndarray:
    """(F, R - k + 1) bool: may a gap of `length` frames on markers j..j+k-1 start at frame s?

    observed: (F, R) bool, marker j is seen alone at frame k. A start is valid when
    every marker of the block is seen at every frame of the gap (the held-back
    samples are real) and for `context` frames on each side (the gap is exactly
    `length` frames long for every method), and the gap starts at or after
    `first_index` (after the idle stretch).
    """
    n_frames, n_rope = observed.shape
    blocks = n_rope - n_markers + 1
    out = np.zeros((n_frames, max(blocks, 0)), dtype=bool)
    if blocks <= 0:
        return out
    # a block is seen at frame k when all k of its markers are
    block_seen = np.stack([observed[:, j:j + n_markers].all(axis=1) for j in range(blocks)], axis=1)
    span = length + 2 * context
    csum = np.concatenate([np.zeros((1, blocks), np.int64), np.cumsum(block_seen, axis=0)])
    lo = max(first_index, context)
    hi = n_frames - length - context  # last valid start (inclusive)
    if hi < lo:
        return out
    s = np.arange(lo, hi + 1)
    out[s] = (csum[s - context + span] - csum[s - context]) == span
    return out


def plan_runs(observed: np.ndarray, fps: float, first_index: int, cases, per_case: int, rng: np.random.Generator,
              separation_s: float = 2.0, context: int = 2, max_runs: int = 200) -> list[list[Gap]]:
    """Pack `per_case` gaps of every case into tracker runs.

    cases: iterable of (k markers, n frames). Returns a list of runs, each a list
    of Gaps at least `separation_s` seconds apart (end of one to start of the next).
    Start frames and marker blocks are drawn at random among the valid ones, so
    the gaps sample many moments of the motion. A case that no frame of the
    session can hold gets fewer gaps (none at all when the session is too short).
    """
    cases = [(int(k), int(n)) for k, n in cases]
    n_frames = observed.shape[0]
    sep = int(round(separation_s * fps))
    window = max(1, int(round(0.5 * fps)))  # how far ahead of the cursor a start may be drawn
    valid = {c: valid_starts(observed, c[0], c[1], context, first_index) for c in cases}  # consumed as drawn
    remaining = {c: (per_case if valid[c].any() else 0) for c in cases}
    runs: list[list[Gap]] = []
    empty_tries = 0
    while any(remaining.values()) and len(runs) < max_runs:
        run: list[Gap] = []
        # a random phase spreads the starts; after an empty run, start right at the first frame
        cursor = first_index + (int(rng.integers(0, window)) if empty_tries == 0 else 0)
        while cursor < n_frames:
            # Most-needed cases first, longer gaps first among equals (they are the hardest to place).
            todo = sorted((c for c in cases if remaining[c] > 0), key=lambda c: (-remaining[c], -c[1], rng.random()))
            if not todo:
                break
            placed = False
            for case in todo:
                rows = valid[case][cursor:cursor + window]
                s_rel, blocks = np.nonzero(rows)
                if len(s_rel) == 0:
                    continue
                pick = int(rng.integers(0, len(s_rel)))
                start = cursor + int(s_rel[pick])
                gap = Gap(first_marker=int(blocks[pick]), n_markers=case[0], start=start, length=case[1])
                valid[case][start, gap.first_marker] = False  # never the same gap twice
                run.append(gap)
                remaining[case] -= 1
                cursor = gap.stop + sep
                placed = True
                break
            if not placed:
                cursor += window
        if not run:
            empty_tries += 1
            if empty_tries > 1:
                break  # nothing left that the session can hold
            continue
        empty_tries = 0
        runs.append(run)
    return runs


def _fresh_names(existing: list[str], count: int) -> list[str]:
    """`count` new fragment names in Motive's style, numbered above every existing one."""
    numbers = [int(m.group(1)) for m in (re.search(r"(\d+)\s*$", n) for n in existing) if m]
    first = max(numbers, default=999) + 1
    return [f"Unlabeled {first + i}" for i in range(count)]


def hold_back(session: Session, table: np.ndarray, gaps: list[Gap]) -> tuple[Session, np.ndarray]:
    """A new Session without the gaps' samples, and the (N,) bool mask of the points kept.

    table: (F, R) point index of rope marker j at frame k (``rope_point_table``).
    A passive optical system gives a marker a new ID after every gap, so a
    fragment that spans a held-back gap is renamed after it: the tracker cannot
    re-link the two sides by name (that would be an unfair hint).
    """
    keep = np.ones(session.n_points, dtype=bool)
    frame_of = session.point_frame_index
    frag = None if session.fragment_ids is None else session.fragment_ids.copy()
    renamed: list[tuple[np.ndarray, int]] = []
    # in time order, so a fragment spanning two gaps of one marker ends up with three names
    for gap in sorted(gaps, key=lambda g: g.start):
        for j in gap.markers:
            idx = table[gap.start:gap.stop, j]
            if np.any(idx < 0):
                raise ValueError(f"marker {j} is not seen throughout the gap at frame index {gap.start}")
            keep[idx] = False
            if frag is None:
                continue
            after = table[gap.stop, j] if gap.stop < session.n_frames else -1
            if after < 0:
                continue
            f = frag[after]
            if f < 0:
                continue
            same = frag == f
            if np.any(same & (frame_of < gap.start)):
                renamed.append((same & (frame_of >= gap.stop), int(f)))
    names = list(session.fragment_names)
    if frag is not None and renamed:
        new = _fresh_names(names, len(renamed))
        for i, (mask, _old) in enumerate(renamed):
            frag[mask] = len(names) + i
        names += new
    counts = np.bincount(frame_of[keep], minlength=session.n_frames)
    offsets = np.zeros(session.n_frames + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    gapped = Session(
        points=session.points[keep], offsets=offsets, frame_numbers=session.frame_numbers.copy(), fps=session.fps,
        units=session.units, up_axis=session.up_axis,
        fragment_ids=None if frag is None else frag[keep], fragment_names=names,
        source=session.source, format=session.format, format_version=session.format_version,
        metadata=dict(session.metadata),
    )
    return gapped, keep

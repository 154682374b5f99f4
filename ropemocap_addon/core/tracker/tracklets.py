"""Tracklets: stretches of consecutive frames in which one point is surely one marker.

The capture software's fragment IDs ("Unlabeled 1036") are exactly that: a
marker keeps its ID while the software tracks it and gets a new one after an
occlusion. Working on tracklets instead of single points is what makes the
tracker fast: once a rope trace has taken a tracklet, it follows it along its
whole run with one slice, and the frame-by-frame search is needed only where
a tracklet ends. A fragment is split where it skips a frame or jumps further
in one frame than a rope marker can move (an ID the software reused).

When the session has no fragment IDs, points are linked frame to frame first
(constant-velocity prediction, mutual nearest neighbours: core.linking), and
those trajectories serve as fragments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CHUNK = 1 << 18  # points per chunk for the chunked whole-take passes (bounded memory)


@dataclass
class Tracklets:
    """All tracklets of a take. N = points, T = tracklets.

    Tracklet t's points, in frame order, are ``order[start[t] : start[t] + length[t]]``;
    its point at frame index k is ``order[start[t] + k - first[t]]``.
    """

    #: (N,) int32: per point, its tracklet.
    point_tracklet: np.ndarray
    #: (N,) int32 or int64: point indices sorted by (tracklet, frame).
    order: np.ndarray
    #: (T,) int64: index into `order` of each tracklet's first point.
    start: np.ndarray
    #: (T,) int64: frame index of each tracklet's first point.
    first: np.ndarray
    #: (T,) int64: number of points (= frames) of each tracklet.
    length: np.ndarray
    #: "fragment-ids" or "linked" (how they were made).
    source: str
    #: (T,) int64: frame index of each tracklet's last point (first + length - 1).
    last: np.ndarray = None

    def __post_init__(self):
        if self.last is None:
            self.last = self.first + self.length - 1

    @property
    def n_tracklets(self) -> int:
        return len(self.start)

    def positions(self, points: np.ndarray, tracklets: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """(n, m, 3) float64 the points of `tracklets` (m,) at frame indices `frames` (n,), NaN at the
        frames where a tracklet is not alive. `points` (N, 3): the session's points."""
        t = np.asarray(tracklets, dtype=np.int64)
        frames = np.asarray(frames, dtype=np.int64)[:, None]
        first, last = self.first[t][None, :], self.last[t][None, :]
        rel = np.clip(frames - first, 0, self.length[t][None, :] - 1)
        out = points[self.order[self.start[t][None, :] + rel]].astype(np.float64)
        out[(frames < first) | (frames > last)] = np.nan
        return out


def frame_index_of_points(offsets: np.ndarray) -> np.ndarray:
    """(F+1,) offsets -> (N,) int32 frame index per point (int32 halves the memory of a long take)."""
    counts = np.diff(offsets)
    return np.repeat(np.arange(len(counts), dtype=np.int32), counts)


def _from_keys(points: np.ndarray, frame: np.ndarray, key: np.ndarray, jump: float, source: str,
               order: np.ndarray | None = None) -> Tracklets:
    """Group points by `key` (-1 = a point of its own), split runs at skipped frames and jumps.
    `order`: the points sorted by (key, frame) when already known."""
    n = len(points)
    idx_dtype = np.int32 if n < 2**31 - 1 else np.int64
    if order is None:
        order = np.argsort(key, kind="stable").astype(idx_dtype, copy=False)  # frame order within a key
    brk = np.empty(n, dtype=bool)
    if n:
        brk[0] = True
    jump2 = np.float32(jump * jump)
    # one gather per array and chunk (random access into 26 M points is what costs here)
    for a in range(1, n, CHUNK):
        b = min(n, a + CHUNK)
        idx = order[a - 1:b]
        k = key[idx]
        f = frame[idx]
        p = np.take(points, idx, axis=0)  # np.take: ~3x faster than fancy indexing for rows
        step = p[1:] - p[:-1]
        far = np.einsum("ij,ij->i", step, step) > jump2
        brk[a:b] = (k[1:] != k[:-1]) | (k[1:] < 0) | (f[1:] != f[:-1] + 1) | far
    start = np.flatnonzero(brk)
    tid_sorted = np.cumsum(brk, dtype=np.int32)
    tid_sorted -= 1
    point_tracklet = np.empty(n, dtype=np.int32)
    point_tracklet[order] = tid_sorted
    del tid_sorted, brk
    length = np.diff(np.append(start, n))
    first = frame[order[start]].astype(np.int64)
    return Tracklets(point_tracklet, order, start.astype(np.int64), first, length.astype(np.int64), source)


def from_fragment_ids(points, offsets, fragment_ids, jump: float) -> Tracklets:
    """Tracklets from the capture software's fragment IDs; `jump` in file units."""
    frame = frame_index_of_points(offsets)
    order = order_by_fragment(frame, fragment_ids)
    return _from_keys(points, frame, fragment_ids, jump, "fragment-ids", order)


def order_by_fragment(frame: np.ndarray, fid: np.ndarray) -> np.ndarray:
    """(N,) point indices sorted by (fragment ID, frame), points without an ID last, in O(N).

    A capture software's fragment is one run of consecutive frames with one point each, so a
    point's place is its fragment's start + (its frame − the fragment's first frame): a counting
    sort with no N log N sort and no int64 N-sized temporaries (a one-hour take has 26 M points).
    Fragments that are not such runs (a skipped frame, two points in a frame) are sorted apart.
    """
    n = len(fid)
    idx_dtype = np.int32 if n < 2**31 - 1 else np.int64
    order = np.empty(n, dtype=idx_dtype)
    named = fid >= 0
    n_frag = int(fid.max()) + 1 if n and named.any() else 0
    if n_frag == 0:
        order[:] = np.arange(n, dtype=idx_dtype)
        return order
    first = np.full(n_frag, np.iinfo(np.int64).max, dtype=np.int64)
    last = np.full(n_frag, -1, dtype=np.int64)
    count = np.zeros(n_frag, dtype=np.int64)
    for a in range(0, n, CHUNK):  # chunked: no N-sized copies
        m = named[a:a + CHUNK]
        # intp indices and int64 values: ufunc.at takes its fast path only when nothing is cast
        f_id, f_fr = fid[a:a + CHUNK][m].astype(np.intp), frame[a:a + CHUNK][m].astype(np.int64)
        np.minimum.at(first, f_id, f_fr)
        np.maximum.at(last, f_id, f_fr)
        count += np.bincount(f_id, minlength=n_frag)
    run = (last - first + 1) == count  # one point in each frame of [first, last]
    start = np.zeros(n_frag, dtype=np.int64)
    np.cumsum(np.where(run, count, 0)[:-1], out=start[1:])
    n_run = int(np.where(run, count, 0).sum())
    for a in range(0, n, CHUNK):
        b = min(n, a + CHUNK)
        f_id = fid[a:b]
        ok = f_id >= 0
        ok[ok] = run[f_id[ok]]
        pos = start[f_id[ok]] + (frame[a:b][ok] - first[f_id[ok]])
        order[pos] = (a + np.flatnonzero(ok)).astype(idx_dtype)
    irregular = np.flatnonzero(~run)
    rest = np.flatnonzero(np.isin(fid, irregular)) if len(irregular) else np.zeros(0, dtype=np.int64)
    # irregular fragments are sorted apart
    rest = rest[np.argsort(fid[rest], kind="stable")]
    order[n_run:n_run + len(rest)] = rest
    order[n_run + len(rest):] = np.flatnonzero(~named)
    return order


def build(session, jump: float) -> Tracklets:
    """Tracklets from the session's fragment IDs when most points have one; otherwise from
    trajectories linked frame to frame by constant-velocity prediction
    (:func:`ropemocap_addon.core.linking.link_points`, the same linking the importer uses).
    `jump` in file units: the farthest a marker moves in one frame."""
    fragment_ids = session.fragment_ids
    n = 0 if fragment_ids is None else len(fragment_ids)
    if not (n and np.count_nonzero(fragment_ids >= 0) >= 0.5 * n):
        from ..linking import link_points

        fragment_ids = link_points(session, max_step=jump)
        source = "linked"
    else:
        source = "fragment-ids"
    tl = from_fragment_ids(session.points, session.offsets, fragment_ids, jump)
    tl.source = source
    return tl

"""Character and noise: link every point the rope did not take into character trajectories.

Offline, before that, :func:`rope_claims_on_character` finds the body markers a rope trace rode
(the same joins, run over the rope's pieces too); the pipeline lets them go.

1. *Pieces*: the tracklets (fragment IDs or our frame links) cut wherever the
   rope took a point, so a piece is a run of consecutive frames of one marker.
2. *Joins*: a piece ending at frame e is joined to a piece starting at frame
   s, e < s ≤ e + char_gap_frames, when the start lies within
   tol + ½·a_max·(gap time)² of the end's constant-velocity extrapolation (and
   the same holds backwards from the start). Joins are one-to-one, cheapest
   first, so a trajectory never has two points in one frame.
3. *Ids*: the joined chains are numbered 0..C−1 by their first frame (then by
   their first point), so ids are stable for a given input.
4. *Noise*: a chain shorter than noise_frames whose every point is further
   than noise_distance from every other non-rope point of its frame is noise
   (−1): a reflection off the rope, a stray light, not a body marker.
"""

from __future__ import annotations

import numpy as np

from .tracklets import CHUNK, Tracklets


def _greedy_pairs(a_idx, b_idx, cost, n_a, n_b):
    """One-to-one selection of (a, b) pairs by increasing cost -> (n_a,) successor, -1 none."""
    succ = np.full(n_a, -1, dtype=np.int64)
    if len(cost) == 0:
        return succ
    by = np.argsort(cost, kind="stable")
    used_b = np.zeros(n_b, dtype=bool)
    for ia, ib in zip(a_idx[by].tolist(), b_idx[by].tolist(), strict=True):
        if succ[ia] < 0 and not used_b[ib]:
            succ[ia] = ib
            used_b[ib] = True
    return succ


def link_character(points, offsets, tracklets: Tracklets, point_trace: np.ndarray, res) -> np.ndarray:
    """(N,) int32 point_track: character id per non-rope point, -1 noise, -2 rope points."""
    n = len(points)
    order = tracklets.order
    # per position in `order` (memory: one bool and one int32 per point, plus what the result needs)
    is_rope_sorted = np.empty(n, dtype=bool)
    for a in range(0, n, CHUNK):
        is_rope_sorted[a:a + CHUNK] = point_trace[order[a:a + CHUNK]] >= 0
    # a piece starts at a tracklet start or after a rope point, and ends before a rope point or
    # a tracklet start (or at the end)
    p_start, p_end, f_first, f_last, (x_first, v_first), (x_last, v_last) = _pieces(
        points, offsets, tracklets, is_rope_sorted, ~is_rope_sorted)
    starts = np.zeros(n, dtype=bool)
    starts[p_start] = True
    piece_sorted = np.cumsum(starts, dtype=np.int32)
    piece_sorted -= 1
    del starts
    piece_sorted[is_rope_sorted] = -1
    n_pieces = len(p_start)
    point_track = np.full(n, -2, dtype=np.int32)
    if n_pieces == 0:
        return point_track
    first_pt = order[p_start]
    length = f_last - f_first + 1
    a_idx, b_idx, _, rel = _joins((f_last, x_last, v_last), (f_first, x_first, v_first), res)
    succ = _greedy_pairs(a_idx, b_idx, rel, n_pieces, n_pieces)
    # chain heads by pointer jumping on predecessors
    pred = np.full(n_pieces, -1, dtype=np.int64)
    has = succ >= 0
    pred[succ[has]] = np.flatnonzero(has)
    head = np.where(pred >= 0, pred, np.arange(n_pieces))
    while True:
        nxt = head[head]
        if np.array_equal(nxt, head):
            break
        head = nxt
    heads, chain_of_piece = np.unique(head, return_inverse=True)
    chain_of_piece = chain_of_piece.reshape(-1)
    # stable ids: by first frame, then first point index
    rank = np.lexsort((first_pt[heads], f_first[heads]))
    chain_id = np.empty(len(heads), dtype=np.int64)
    chain_id[rank] = np.arange(len(heads))
    piece_id = chain_id[chain_of_piece]
    # noise: short chains far from everything
    chain_len = np.bincount(chain_of_piece, weights=length, minlength=len(heads))
    short_chain = chain_len < res.noise_frames
    if short_chain.any():
        cand_pieces = np.flatnonzero(short_chain[chain_of_piece])
        far = _pieces_far_from_everything(points, offsets, order, p_start, length, cand_pieces,
                                          res.units(res.noise_distance_m), point_trace)
        chain_far = np.ones(len(heads), dtype=bool)
        np.logical_and.at(chain_far, chain_of_piece[cand_pieces], far)
        noise_chain = short_chain & chain_far
        piece_id = np.where(noise_chain[chain_of_piece], -1, piece_id)
        # renumber the remaining chains densely, keeping their order
        keep_ids = np.sort(np.unique(piece_id[piece_id >= 0]))
        remap = np.full(len(heads), -1, dtype=np.int64)
        remap[keep_ids] = np.arange(len(keep_ids))
        piece_id = np.where(piece_id >= 0, remap[np.maximum(piece_id, 0)], -1)
    piece_id = piece_id.astype(np.int32)
    for a in range(0, n, CHUNK):  # chunked scatter: no N-sized temporaries
        pid = piece_sorted[a:a + CHUNK]
        m = pid >= 0
        point_track[order[a:a + CHUNK][m]] = piece_id[pid[m]]
    return point_track


def _joins(ends, starts, res):
    """Candidate joins of piece ends to piece starts: b starts within (e, e + char_gap_frames] of a's
    end e, within tol + ½·a_max·(gap time)² of a's constant-velocity extrapolation (and back from b's).
    ends = (frame (A,), position (A, 3), velocity per frame (A, 3)) of the pieces' last points, starts
    the same (B,) of first points. Returns (a (J,), b (J,), error (J,), error / radius (J,) <= 1)."""
    f_last, x_last, v_last = ends
    f_first, x_first, v_first = starts
    by_start = np.argsort(f_first, kind="stable")
    fs_sorted = f_first[by_start]
    lo = np.searchsorted(fs_sorted, f_last + 1, side="left")
    hi = np.searchsorted(fs_sorted, f_last + res.char_gap_frames, side="right")
    cnt = hi - lo
    a_idx = np.repeat(np.arange(len(f_last)), cnt)
    if len(a_idx) == 0:
        return a_idx, a_idx, np.zeros(0), np.zeros(0)
    within = np.arange(len(a_idx)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    b_idx = by_start[np.repeat(lo, cnt) + within]
    gap = (f_first[b_idx] - f_last[a_idx]).astype(np.float64)
    fwd = x_last[a_idx] + v_last[a_idx] * gap[:, None] - x_first[b_idx]
    bwd = x_first[b_idx] - v_first[b_idx] * gap[:, None] - x_last[a_idx]
    err = 0.5 * (np.sqrt((fwd * fwd).sum(axis=1)) + np.sqrt((bwd * bwd).sum(axis=1)))
    dt = gap / res.fps
    radius = res.units(res.spacing_tol_m + 0.5 * res.char_accel_m * dt * dt)
    ok = err <= radius
    return a_idx[ok], b_idx[ok], err[ok], err[ok] / radius[ok]


def _pieces(points, offsets, tracklets: Tracklets, label_sorted: np.ndarray, every: np.ndarray):
    """Runs of one label within a tracklet (label_sorted (N,) per position in tracklets.order), of the
    positions where `every` (N,) bool is true -> (first (P,), last (P,) positions in order; frames
    (P,), (P,); positions and end velocities per frame (P, 3) at the first and the last point)."""
    n = len(label_sorted)
    order = tracklets.order
    boundary = np.zeros(n + 1, dtype=bool)
    boundary[tracklets.start] = True
    boundary[n] = True
    boundary[1:n] |= label_sorted[1:] != label_sorted[:-1]
    p_first = np.flatnonzero(boundary[:n] & every)
    p_last = np.flatnonzero(boundary[1:] & every)
    first_pt, last_pt = order[p_first], order[p_last]
    f_first, f_last = _frame_of(offsets, first_pt), _frame_of(offsets, last_pt)
    x_first, x_last = points[first_pt].astype(np.float64), points[last_pt].astype(np.float64)
    long = f_last > f_first
    v_first, v_last = np.zeros_like(x_first), np.zeros_like(x_last)
    v_first[long] = points[order[p_first[long] + 1]] - x_first[long]
    v_last[long] = x_last[long] - points[order[p_last[long] - 1]]
    return p_first, p_last, f_first, f_last, (x_first, v_first), (x_last, v_last)


def rope_claims_on_character(points, offsets, tracklets: Tracklets, point_trace: np.ndarray, observed: np.ndarray,
                             res, selected=()) -> np.ndarray:
    """(N,) bool: the rope-claimed points that are a character marker's. observed: (F, R) bool, the
    rope's observed samples. selected: the point indices the user selected as the rope; a piece holding
    one is the rope's whatever its joins (where the labelling took nothing else for a trace, its selected
    fragment is joined on both sides to its own marker's unlabelled pieces, which look like a body marker's).

    Every run of one label (a trace, or none) within a tracklet is a piece; pieces join as
    :func:`link_character` joins the character's, whatever their label, one to one, the nearest
    first. A rope piece joined on both sides (the piece before it, the piece after it) to pieces the
    rope did not take is a character marker's: the marker was seen before the claim and is seen
    after it, off the rope. (A rope trace riding through a long occlusion of its marker can pass a
    body marker that keeps the rope's spacing to the neighbours, a swing past the chest, which no
    per-frame test tells from the rope; their histories do. A held rope end beside its hand's
    markers keeps its own pieces' joins, which are the better ones.)

    Both pieces must be a real marker's, seen res.noise_frames or more: a short-lived ghost beside
    the rope can join a rope piece as well as its own marker does. And only a claim made and left
    while its trace was invented counts: one that follows the trace's own last sample is its
    marker's next fragment (a rope end flickering beside its hand, whose one-frame pieces join
    badly)."""
    n = len(points)
    order = tracklets.order
    label = np.empty(n, dtype=np.int32)
    for a in range(0, n, CHUNK):
        label[a:a + CHUNK] = point_trace[order[a:a + CHUNK]]
    out = np.zeros(n, dtype=bool)
    p_first, p_last, f_first, f_last, at_start, at_end = _pieces(points, offsets, tracklets, label,
                                                                 np.ones(n, dtype=bool))
    is_rope = label[p_first] >= 0
    if not is_rope.any() or is_rope.all():
        return out
    a_idx, b_idx, err, _ = _joins((f_last, *at_end), (f_first, *at_start), res)
    # one to one, the nearest first (not the nearest relative to the join radius, which grows with the
    # gap: that would prefer joining around a piece to joining through it)
    succ = _greedy_pairs(a_idx, b_idx, err, len(p_first), len(p_first))
    pred = np.full(len(p_first), -1, dtype=np.int64)
    pred[succ[succ >= 0]] = np.flatnonzero(succ >= 0)
    both = is_rope & (pred >= 0) & (succ >= 0)
    # ... both a real marker's: a ghost lives a few frames, and one beside the rope joins it as well
    seen_long = ~is_rope & (f_last - f_first + 1 >= res.noise_frames)
    both &= seen_long[np.maximum(pred, 0)] & seen_long[np.maximum(succ, 0)]
    trace = np.maximum(label[p_first], 0)
    n_frames = observed.shape[0]
    both &= (f_first == 0) | ~observed[np.maximum(f_first - 1, 0), trace]
    both &= (f_last == n_frames - 1) | ~observed[np.minimum(f_last + 1, n_frames - 1), trace]
    selected = np.asarray(selected, dtype=np.int64)
    for p in np.flatnonzero(both).tolist():
        piece = order[p_first[p]:p_last[p] + 1]
        if not np.isin(piece, selected).any():
            out[piece] = True
    return out


def _frame_of(offsets: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Frame index of point indices (searchsorted on the offsets)."""
    return np.searchsorted(offsets, idx, side="right").astype(np.int64) - 1


def _pieces_far_from_everything(points, offsets, order, p_start, length, cand, dist, point_trace):
    """(len(cand),) bool: every point of the piece is further than `dist` from every other non-rope point."""
    lens = length[cand]
    pts_idx = order[np.repeat(p_start[cand], lens) + (np.arange(lens.sum()) - np.repeat(np.cumsum(lens) - lens, lens))]
    piece_of = np.repeat(np.arange(len(cand)), lens)
    fr = _frame_of(offsets, pts_idx)
    counts = (offsets[fr + 1] - offsets[fr]).astype(np.int64)
    owner = np.repeat(np.arange(len(pts_idx)), counts)
    other = np.repeat(offsets[fr], counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    d = points[other] - points[pts_idx[owner]]
    d2 = (d.astype(np.float64) ** 2).sum(axis=1)
    d2[(other == pts_idx[owner]) | (point_trace[other] >= 0)] = np.inf
    near = np.zeros(len(pts_idx), dtype=bool)
    np.logical_or.at(near, owner, d2 <= dist * dist)
    piece_near = np.zeros(len(cand), dtype=bool)
    np.logical_or.at(piece_near, piece_of, near)
    return ~piece_near

"""Offline gap repair: once both ends of a gap are known, re-estimate every invented sample.

Called by the default offline pipeline after every trace is labelled. Trace j
is missing at frame k (status INVENTED); a = the last observed frame of j before
k, b = the first one after.

1. *Neighbours' motion carried into the gap, both ends pinned* (first pass, every
   invented sample): from each end, j's known position moved by the displacement
   its nearest observed neighbours (one on each side along the rope, weighted by
   arc length) made between that end and k; the two blended linearly in time so
   the estimate meets both real samples. A gap open at the take's start or end
   uses its one side only; a sample seen from one side of the rope only (a rope
   end) is carried in the local frame of its three nearest observed markers.
   Repeated twice because a neighbour's position at a or b may be invented.
2. *Candidates* (every sample of a gap with both ends observed), see
   :mod:`.fillers`: linear, cubic Hermite from the end velocities, pattern fill
   from the nearest fully seen neighbour on the left, on the right and both
   blended, the first-pass estimate, and structural versions (moved onto the
   balls of rest-spacing radius around the rope neighbours) of three of them.
3. *Self-validation*: which candidate is best depends on the motion (a slow
   swing suits the cubic, a rope dragged rigidly suits pattern fill, a fast
   whip suits neither). The take itself says which: for every trace and gap
   length bucket that has real gaps, up to ``VALIDATION_GAPS`` artificial gaps of
   the same length are cut into that trace's observed stretches nearest in time
   to the real gaps, every candidate fills them, and its mean squared error
   against the hidden observed samples is its score (only the input capture is
   used, never any ground truth). Scores are shrunk towards the bucket's score
   pooled over all traces (few validation gaps are noisy); the candidates are
   then blended with weights ∝ 1 / score² , so a clearly better filler takes
   nearly all the weight while near-ties are averaged.
4. *Rest spacing*: a few projection passes shorten every segment touching an
   invented sample to at most its rest length (observed samples never move).

Everything is vectorised over samples; the validation work is bounded by
VALIDATION_GAPS per (trace, bucket), whatever the take's length.
"""

from __future__ import annotations

import numpy as np

from . import fillers
from .api import OBSERVED
from .state import RopeArrays

#: candidate fillers, in the order of :func:`candidates`' first axis
CANDIDATES = ("linear", "hermite", "pattern_left", "pattern_right", "pattern_both", "neighbours", "spline",
              "structural_spline", "structural_neighbours", "structural_pattern")
FALLBACK = CANDIDATES.index("neighbours")
#: gap length buckets (missing frames): 1-2, 3-5, 6-11, 12-23, 24-47, 48-95, 96-191, 192+
BUCKET_EDGES = np.array([3, 6, 12, 24, 48, 96, 192])
#: artificial gaps per (trace, bucket) for self-validation
VALIDATION_GAPS = 12
#: observed samples needed on each side of an artificial gap (the spline uses four)
VALIDATION_CONTEXT = 4
#: weight (in validation gaps) of the bucket's pooled score in a trace's score
POOL_WEIGHT = 6.0
#: blend weights ∝ score ** -BLEND_POWER
BLEND_POWER = 4.0
#: invented samples are repaired this many (frame, trace) entries at a time
REPAIR_CHUNK = 1 << 18


def _nearest_observed_along_rope(obs: np.ndarray):
    """(F, R) bool -> (left, right) (F, R) int32: the nearest observed trace below / above j at each frame."""
    f, r = obs.shape
    ar = np.arange(r, dtype=np.int32)
    left = np.maximum.accumulate(np.where(obs, ar, -1).astype(np.int32), axis=1)
    left = np.concatenate((np.full((f, 1), -1, np.int32), left[:, :-1]), axis=1)
    right = np.minimum.accumulate(np.where(obs, ar, r).astype(np.int32)[:, ::-1], axis=1)[:, ::-1]
    right = np.concatenate((right[:, 1:], np.full((f, 1), r, np.int32)), axis=1)
    return left, right


def _prev_next_observed(obs: np.ndarray):
    """(F, R) bool -> (prev, next) (F, R) int32: last observed frame at or before k (-1 none), first at
    or after k (F none)."""
    n_frames = obs.shape[0]
    fr = np.arange(n_frames, dtype=np.int32)[:, None]
    prev = np.maximum.accumulate(np.where(obs, fr, -1).astype(np.int32), axis=0)
    nxt = np.minimum.accumulate(np.where(obs, fr, n_frames).astype(np.int32)[::-1], axis=0)[::-1]
    return prev, nxt


def repair_gaps(arrays: RopeArrays, rest_spacing: np.ndarray, sweeps: int = 2, projection_passes: int = 4,
                validate: bool = True, seed: int = 0):
    """Replace every invented position of `arrays` (in place); observed samples never change.

    rest_spacing (R-1,) in file units. validate=False keeps the first-pass estimate (step 1 only).
    seed: the validation gaps' tie-breaking (the result is deterministic for a given seed).
    """
    pos, status = arrays.pos, arrays.status
    n_frames, r = status.shape
    obs = status == OBSERVED
    if obs.all() or not obs.any():
        return
    prev, nxt = _prev_next_observed(obs)
    left, right = _nearest_observed_along_rope(obs)
    rows = max(1, REPAIR_CHUNK // max(1, r))
    for f0 in range(0, n_frames, rows):  # in chunks of frames: bounded memory when much is invented
        _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, min(n_frames, f0 + rows))
    if validate:
        refine_by_validation(pos, obs, prev, nxt, left, right, rest_spacing, seed)
    del prev, nxt, left, right
    project_rest_spacing(arrays, rest_spacing, projection_passes)


def _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, f1):
    """Step 1 for the invented samples of frames f0..f1-1 (in place)."""
    n_frames = obs.shape[0]
    kk, jj = np.nonzero(~obs[f0:f1])
    kk = kk + f0
    a, b = prev[kk, jj].astype(np.int64), nxt[kk, jj].astype(np.int64)
    seen = (a >= 0) | (b < n_frames)
    kk, jj, a, b = kk[seen], jj[seen], a[seen], b[seen]
    for _ in range(sweeps):
        est = fillers.neighbours_motion(pos, obs, left, right, rest_spacing, kk, jj, a, b)
        pos[kk, jj] = est.astype(np.float32)


def candidates(pos, obs, left, right, rest_spacing, kk, jj, a, b) -> np.ndarray:
    """(C, M, 3) float64: every filler of CANDIDATES for the two-sided gap samples (kk, jj, a, b);
    a filler that cannot run on a sample (no donor on that side) gives the first-pass estimate there."""
    arc = np.concatenate(([0.0], np.cumsum(rest_spacing)))
    out = np.empty((len(CANDIDATES), len(kk), 3))
    out[0] = fillers.linear(pos, kk, jj, a, b)
    out[1] = fillers.hermite(pos, obs, kk, jj, a, b)
    dl, dr = fillers.donors(obs, jj, a, b)
    out[2] = fillers.pattern(pos, kk, jj, a, b, dl)
    out[3] = fillers.pattern(pos, kk, jj, a, b, dr)
    out[4] = fillers.blend_two(out[2], out[3], fillers.arc_weights(arc, jj, dl, dr))
    out[5] = fillers.neighbours_motion(pos, obs, left, right, rest_spacing, kk, jj, a, b)
    out[6] = fillers.spline(pos, obs, kk, jj, a, b)
    no_spline = ~np.isfinite(out[6, :, 0])
    out[6, no_spline] = out[1, no_spline]  # too few samples around the gap: the Hermite cubic instead
    bad = ~np.isfinite(out[:7]).all(axis=2)
    out[:7] = np.where(bad[:, :, None], out[FALLBACK][None], out[:7])
    out[7] = fillers.structural(out[6], pos, kk, jj, rest_spacing)
    out[8] = fillers.structural(out[5], pos, kk, jj, rest_spacing)
    out[9] = fillers.structural(out[4], pos, kk, jj, rest_spacing)
    return out


def bucket_of(n_missing: np.ndarray) -> np.ndarray:
    """(M,) int gap length bucket of a gap with n_missing frames (see BUCKET_EDGES)."""
    return np.searchsorted(BUCKET_EDGES, n_missing, side="right")


def refine_by_validation(pos, obs, prev, nxt, left, right, rest_spacing, seed: int = 0):
    """Steps 2-3 for every two-sided gap sample of pos (in place, invented samples only)."""
    n_frames, r = obs.shape
    kk, jj = np.nonzero(~obs)
    if len(kk) == 0:
        return
    a, b = prev[kk, jj].astype(np.int64), nxt[kk, jj].astype(np.int64)
    two = (a >= 0) & (b < n_frames)
    kk, jj, a, b = kk[two], jj[two], a[two], b[two]
    if len(kk) == 0:
        return
    n_missing = b - a - 1
    bucket = bucket_of(n_missing)
    n_buckets = len(BUCKET_EDGES) + 1
    group = jj * n_buckets + bucket
    below = jj - left[kk, jj].astype(np.int64) - 1  # missing neighbours at k: the block j is part of
    above = right[kk, jj].astype(np.int64) - jj - 1
    weights = validation_weights(pos, obs, rest_spacing, group, a, n_missing, below, above, n_buckets, seed)
    cand = candidates(pos, obs, left, right, rest_spacing, kk, jj, a, b)
    w = weights[group].T  # (C, M)
    pos[kk, jj] = np.einsum("cm,cmx->mx", w, cand).astype(np.float32)


def _start_grid(n_frames: int, length: int, near: np.ndarray, rng) -> np.ndarray:
    """Candidate first frames s of artificial gaps s..s+length-1, spaced so that their windows (with
    VALIDATION_CONTEXT samples each side) never overlap, nearest in time to `near` (frames) first."""
    c = VALIDATION_CONTEXT
    span = length + 2 * c
    last = n_frames - length - c
    if last < c:
        return np.zeros(0, np.int64)
    phase = int(rng.integers(0, span))
    s = np.arange(c + phase, last + 1, span)
    if len(s) == 0:
        s = np.arange(c, last + 1, span)
    near = np.sort(near)
    i = np.clip(np.searchsorted(near, s), 0, len(near) - 1)
    dist = np.minimum(np.abs(s - near[i]), np.abs(s - near[np.maximum(i - 1, 0)]))
    return s[np.argsort(dist, kind="stable")]


def _valid_starts(obs_j: np.ndarray, grid: np.ndarray, length: int, count: int) -> np.ndarray:
    """The first `count` of `grid` where trace j is observed over the gap and VALIDATION_CONTEXT
    frames on each side."""
    c = VALIDATION_CONTEXT
    cum = np.concatenate(([0], np.cumsum(obs_j, dtype=np.int64)))
    ok = (cum[grid + length + c] - cum[grid - c]) == length + 2 * c
    return grid[ok][:count]


def validation_weights(pos, obs, rest_spacing, group, a, n_missing, below, above, n_buckets,
                       seed: int = 0) -> np.ndarray:
    """(R·n_buckets, C) blend weights per (trace, bucket) group from artificial gaps (step 3).

    Per two-sided gap sample (M,): group = trace·n_buckets + bucket, a its gap's last observed frame,
    n_missing its gap's length, below/above how many rope neighbours are missing with it at that frame.
    An artificial gap hides the same block of neighbours as the real ones (median extent), filled by
    the first pass as the real ones are, so a filler that leans on neighbours is judged fairly.
    """
    n_frames, r = obs.shape
    n_cand = len(CANDIDATES)
    rng = np.random.default_rng(seed)
    n_groups = r * n_buckets
    weights = np.zeros((n_groups, n_cand))
    weights[:, FALLBACK] = 1.0
    sums = np.zeros((n_cand, n_groups))
    counts = np.zeros(n_groups)
    length_of = np.zeros(n_groups)
    bucket = group % n_buckets
    # one round per bucket: all its traces share the artificial gaps' frames (one length), so the
    # hidden blocks of neighbouring traces coincide and every gap's ends stay really observed
    for bk in np.unique(bucket):
        in_b = bucket == bk
        length = max(1, int(np.median(n_missing[in_b])))
        grid = _start_grid(n_frames, length, np.unique(a[in_b] + 1), rng)
        vk, vj, vg, va, hk, hj = [], [], [], [], [], []
        for g in np.unique(group[in_b]):
            sel = group == g
            j = int(g // n_buckets)
            starts = _valid_starts(obs[:, j], grid, length, VALIDATION_GAPS)
            if len(starts) == 0:
                continue
            k = (starts[:, None] + np.arange(length)[None, :]).ravel()
            vk.append(k)
            vj.append(np.full(len(k), j, np.int64))
            va.append(np.repeat(starts - 1, length))
            vg.append(np.full(len(k), g, np.int64))
            lo, hi = max(0, j - int(np.median(below[sel]))), min(r - 1, j + int(np.median(above[sel])))
            for q in range(lo, hi + 1):
                hk.append(k)
                hj.append(np.full(len(k), q, np.int64))
        if not vk:
            continue
        vk, vj, va, vg, hk, hj = (np.concatenate(x) for x in (vk, vj, va, vg, hk, hj))
        vb = va + length + 1
        err = _validation_errors(pos, obs, rest_spacing, vk, vj, va, vb, hk, hj)  # (C, Mv)
        for c in range(n_cand):
            sums[c] += np.bincount(vg, weights=err[c], minlength=n_groups)
        counts += np.bincount(vg, minlength=n_groups)
        length_of[np.unique(vg)] = length
    if not counts.any():
        return weights
    # pooled over traces, per bucket
    bsum = sums.reshape(n_cand, r, n_buckets).sum(axis=1)  # (C, B)
    bcnt = counts.reshape(r, n_buckets).sum(axis=0)  # (B,)
    pooled = bsum / np.maximum(bcnt, 1)[None]
    gb = np.arange(n_groups) % n_buckets
    # shrink a trace's MSE towards the pooled one; weights in samples (POOL_WEIGHT gaps' worth)
    prior = POOL_WEIGHT * np.maximum(length_of, 1.0)
    have_pool = bcnt[gb] > 0
    score = (sums + prior[None] * pooled[:, gb]) / np.maximum(counts + prior, 1e-12)[None]
    usable = have_pool & (counts + prior > 0)
    # a group without its own validation gaps but with a pooled score uses the pooled one
    score = np.where((counts > 0)[None], score, pooled[:, gb])
    score = np.maximum(score, 1e-12)
    inv = score ** -BLEND_POWER
    w = (inv / inv.sum(axis=0, keepdims=True)).T  # (G, C)
    weights[usable] = w[usable]
    return weights


def _validation_errors(pos, obs, rest_spacing, vk, vj, va, vb, hk, hj):
    """(C, Mv) squared error of every candidate on artificial gap samples (vk, vj) with ends va, vb;
    (hk, hj) are all samples hidden (the targets and their hidden neighbours)."""
    obs_v = obs.copy()
    obs_v[hk, hj] = False
    left_v, right_v = _nearest_observed_along_rope(obs_v)
    prev_v, next_v = _prev_next_observed(obs_v)
    pos_v = pos.copy()  # hidden samples get the first pass's estimates, as real missing ones have
    ha, hb = prev_v[hk, hj].astype(np.int64), next_v[hk, hj].astype(np.int64)
    for _ in range(2):
        pos_v[hk, hj] = fillers.neighbours_motion(pos_v, obs_v, left_v, right_v, rest_spacing, hk, hj, ha, hb)
    cand = candidates(pos_v, obs_v, left_v, right_v, rest_spacing, vk, vj, va, vb)
    return ((cand - pos[vk, vj].astype(np.float64)[None]) ** 2).sum(axis=2)


def project_rest_spacing(arrays: RopeArrays, rest_spacing: np.ndarray, passes: int = 4):
    """Shorten every over-long segment touching an invented sample to its rest length; observed
    samples have infinite mass (never move). Vectorised over frames, one loop over segments."""
    pos, status = arrays.pos, arrays.status
    inv = status != OBSERVED
    all_rows = np.flatnonzero(inv.any(axis=1))
    step = max(1, REPAIR_CHUNK // max(1, status.shape[1]))
    for c0 in range(0, len(all_rows), step):  # frames are independent here: chunks bound the memory
        rows = all_rows[c0:c0 + step]
        p = pos[rows].astype(np.float64)  # (M, R, 3)
        m = inv[rows].astype(np.float64)  # inverse mass: 1 invented, 0 observed
        for _ in range(passes):
            for j in range(len(rest_spacing)):
                wa, wb = m[:, j], m[:, j + 1]
                wsum = wa + wb
                d = p[:, j + 1] - p[:, j]
                n = np.sqrt((d * d).sum(axis=1))
                over = (wsum > 0) & (n > rest_spacing[j])
                if not over.any():
                    continue
                safe_n, safe_w = np.where(n > 0, n, 1.0), np.where(wsum > 0, wsum, 1.0)
                corr = np.where(over, (n - rest_spacing[j]) / safe_n / safe_w, 0.0)
                p[:, j] += (wa * corr)[:, None] * d
                p[:, j + 1] -= (wb * corr)[:, None] * d
        pos[rows] = np.where(inv[rows][:, :, None], p, pos[rows]).astype(np.float32)

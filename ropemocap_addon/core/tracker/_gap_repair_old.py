"""Offline gap repair: once both ends of a gap are known, re-estimate every invented sample.

For an invented sample of trace j at frame k, with a = the last observed frame
of j before k and b = the first one after:

1. *Neighbours' motion carried into the gap*: from each end, j's known
   position moved by the displacement its nearest observed neighbours (one on
   each side along the rope, weighted by arc length; the nearer counts more)
   made between that end and k:
   P_a(k) = m_j(a) + D(a -> k),  P_b(k) = m_j(b) + D(b -> k).
2. *Both ends pinned*: P(k) = (1 − w)·P_a(k) + w·P_b(k), w = (k − a)/(b − a), so
   the estimate meets both real samples exactly (a gap open at the take's start or
   end uses its one side only). With no observed neighbour at k this is plain
   linear interpolation in time.
3. *Rest spacing*: a few projection passes pull invented samples so that no
   segment is longer than its rest spacing (observed samples do not move), as an
   inextensible rope would.

A sample seen from one side only (a rope end, or the last markers all missing)
is carried instead in the local frame of its three nearest observed markers
(see default.py): the end of a rope turns with the rope around the handle.
Steps 1-2 are repeated twice because a neighbour's position at a or b may itself
be invented. Everything is vectorised over the invented samples.
"""

from __future__ import annotations

import numpy as np

from .api import OBSERVED
from .geometry import chain_frames_masked
from .state import RopeArrays


def _nearest_observed_along_rope(obs: np.ndarray):
    """(F, R) bool -> (left, right) (F, R) int32: the nearest observed trace below / above j at each frame."""
    f, r = obs.shape
    ar = np.arange(r, dtype=np.int32)
    left = np.maximum.accumulate(np.where(obs, ar, -1).astype(np.int32), axis=1)
    left = np.concatenate((np.full((f, 1), -1, np.int32), left[:, :-1]), axis=1)
    right = np.minimum.accumulate(np.where(obs, ar, r).astype(np.int32)[:, ::-1], axis=1)[:, ::-1]
    right = np.concatenate((right[:, 1:], np.full((f, 1), r, np.int32)), axis=1)
    return left, right


def repair_gaps(arrays: RopeArrays, rest_spacing: np.ndarray, sweeps: int = 2, projection_passes: int = 4):
    """Replace every invented position of `arrays` (in place). rest_spacing (R-1,) in file units."""
    pos, status = arrays.pos, arrays.status
    n_frames, r = status.shape
    obs = status == OBSERVED
    if obs.all() or not obs.any():
        return
    fr = np.arange(n_frames, dtype=np.int32)[:, None]
    prev = np.maximum.accumulate(np.where(obs, fr, -1).astype(np.int32), axis=0)
    nxt = np.minimum.accumulate(np.where(obs, fr, n_frames).astype(np.int32)[::-1], axis=0)[::-1]
    left, right = _nearest_observed_along_rope(obs)
    rows = max(1, REPAIR_CHUNK // max(1, r))
    for f0 in range(0, n_frames, rows):  # in chunks of frames: bounded memory when much is invented
        _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, min(n_frames, f0 + rows))
    del prev, nxt, left, right
    project_rest_spacing(arrays, rest_spacing, projection_passes)


#: invented samples are repaired this many (frame, trace) entries at a time
REPAIR_CHUNK = 1 << 18


def _repair_rows(pos, obs, prev, nxt, left, right, rest_spacing, sweeps, f0, f1):
    """Steps 1-2 for the invented samples of frames f0..f1-1 (in place)."""
    n_frames, r = obs.shape
    kk, jj = np.nonzero(~obs[f0:f1])
    kk = kk + f0
    a, b = prev[kk, jj].astype(np.int64), nxt[kk, jj].astype(np.int64)
    seen = (a >= 0) | (b < n_frames)
    kk, jj, a, b = kk[seen], jj[seen], a[seen], b[seen]
    lf, rf = left[kk, jj].astype(np.int64), right[kk, jj].astype(np.int64)
    arc = np.concatenate(([0.0], np.cumsum(rest_spacing)))
    has_l, has_r = lf >= 0, rf < r
    lc, rc = np.clip(lf, 0, r - 1), np.clip(rf, 0, r - 1)
    dl = np.where(has_l, arc[jj] - arc[lc], 1.0)
    dr = np.where(has_r, arc[rc] - arc[jj], 1.0)
    wl = np.where(has_l & has_r, dr / (dl + dr), has_l.astype(np.float64))[:, None]
    wr = np.where(has_l & has_r, dl / (dl + dr), has_r.astype(np.float64))[:, None]
    has_a, has_b = a >= 0, b < n_frames
    ac, bc = np.clip(a, 0, n_frames - 1), np.clip(b, 0, n_frames - 1)
    w = np.where(has_a & has_b, (kk - a) / np.maximum(b - a, 1), np.where(has_a, 0.0, 1.0))[:, None]
    # seen from one side only (a rope end, or the last markers all missing): local-frame carry
    one_sided = has_l ^ has_r
    chain = None
    if one_sided.any() and r >= 4:
        ch = np.empty((len(kk), 3), dtype=np.int64)
        ch[:, 0] = np.where(has_r, rc, lc)
        nxt_r, nxt_l = right[kk, np.clip(ch[:, 0], 0, r - 1)], left[kk, np.clip(ch[:, 0], 0, r - 1)]
        ch[:, 1] = np.where(has_r, nxt_r, nxt_l)
        c1 = np.clip(ch[:, 1], 0, r - 1)
        ch[:, 2] = np.where(has_r, right[kk, c1], left[kk, c1])
        chain_ok = one_sided & np.all((ch >= 0) & (ch < r), axis=1)
        chain = np.clip(ch, 0, r - 1)
    for _ in range(sweeps):
        here_l = pos[kk, lc].astype(np.float64)
        here_r = pos[kk, rc].astype(np.float64)

        def carried(end, end_ok, here_l=here_l, here_r=here_r):
            disp = wl * (here_l - pos[end, lc]) + wr * (here_r - pos[end, rc])
            est = pos[end, jj] + disp
            if chain is not None:
                use = chain_ok & end_ok & np.all(obs[end[:, None], chain], axis=1)
                if use.any():
                    e, c, jn = end[use], chain[use], jj[use]
                    m_then, ok_then = chain_frames_masked(pos[e[:, None], c].astype(np.float64))
                    now = pos[kk[use][:, None], c].astype(np.float64)
                    m_now, ok_now = chain_frames_masked(now)
                    rel = np.einsum("nij,nj->ni", m_then, pos[e, jn] - pos[e, c[:, 0]])
                    local = now[:, 0] + np.einsum("nij,ni->nj", m_now, rel)
                    good = ok_then & ok_now
                    sub = est[use]
                    sub[good] = local[good]
                    est[use] = sub
            return est

        est = (1.0 - w) * carried(ac, has_a) + w * carried(bc, has_b)
        pos[kk, jj] = est.astype(np.float32)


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

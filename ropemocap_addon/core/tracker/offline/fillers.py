"""Candidate gap fillers for offline gap repair, vectorised over many gap samples at once.

Every filler estimates trace j at frame k inside a two-sided gap: a = the last
observed frame of j before k, b = the first after (a < k < b). The samples of
all gaps are given as flat (M,) int arrays ``kk, jj, a, b``; ``pos`` is the
(F, R, 3) trace array in file units whose every entry is finite (observed, or
an earlier estimate), ``obs`` (F, R) bool says which entries are observed.
Each filler returns (M, 3) float64 positions in file units.

- :func:`linear`: straight line from p_j(a) to p_j(b).
- :func:`spline`: cubic spline through four samples on each side (what Vicon's and
  Motive's "spline fill" do); exact on any cubic path.
- :func:`hermite`: cubic Hermite from p_j(a), p_j(b) and the end velocities
  (second-order one-sided differences of the samples just outside the gap);
  exact on any quadratic path; needs only two samples on each side.
- :func:`spline` with donors: the same spline through j's offset to its
  neighbours' blended motion (pattern fill with a cubic offset).
- :func:`pattern`: the gap follows a donor trace's motion, its offset to the
  donor blended linearly from a to b (Vicon's "pattern fill"); exact when j
  moves rigidly in translation with the donor. :func:`donors` picks the nearest
  trace on each side that is seen over the whole gap.
- :func:`neighbours_motion`: j carried from each end by the motion of its
  nearest neighbours observed at frame k (the rope end instead in the local
  frame of three markers), both ends pinned.
- :func:`structural`: a temporal estimate moved onto the rope constraints: no
  farther from its rope neighbours at frame k than the rest spacing.
"""

from __future__ import annotations

import functools

import numpy as np

from ..geometry import chain_frames_masked


def gap_fraction(kk, a, b):
    """(M,) float: w = (k - a) / (b - a), 0 at a and 1 at b."""
    return (kk - a) / np.maximum(b - a, 1).astype(np.float64)


def linear(pos, kk, jj, a, b):
    """(M, 3) straight line between the gap's two ends."""
    w = gap_fraction(kk, a, b)[:, None]
    return (1.0 - w) * pos[a, jj] + w * pos[b, jj]


def end_velocity(pos, obs, jj, end, direction):
    """(M, 3) velocity (file units per frame) of trace jj at frame `end`, from the samples at
    end - direction and end - 2·direction (direction +1: the gap lies after `end`, i.e. end = a; -1: end = b).
    Second order when both are observed, first order with one, None where neither (NaN rows)."""
    n_frames = obs.shape[0]
    e1 = end - direction
    e2 = end - 2 * direction
    ok1 = (e1 >= 0) & (e1 < n_frames)
    ok2 = (e2 >= 0) & (e2 < n_frames)
    c1, c2 = np.clip(e1, 0, n_frames - 1), np.clip(e2, 0, n_frames - 1)
    ok1 &= obs[c1, jj]
    ok2 &= ok1 & obs[c2, jj]
    p0 = pos[end, jj].astype(np.float64)
    p1 = pos[c1, jj].astype(np.float64)
    p2 = pos[c2, jj].astype(np.float64)
    v = np.full(p0.shape, np.nan)
    first = (p0 - p1) * direction
    second = (1.5 * p0 - 2.0 * p1 + 0.5 * p2) * direction
    v[ok1] = first[ok1]
    v[ok2] = second[ok2]
    return v


def hermite(pos, obs, kk, jj, a, b):
    """(M, 3) cubic Hermite between the ends with their measured velocities (a missing velocity
    is taken as the chord's, which makes that end quadratic)."""
    pa, pb = pos[a, jj].astype(np.float64), pos[b, jj].astype(np.float64)
    h = np.maximum(b - a, 1).astype(np.float64)[:, None]
    chord = (pb - pa) / h
    va = end_velocity(pos, obs, jj, a, 1)
    vb = end_velocity(pos, obs, jj, b, -1)
    va = np.where(np.isfinite(va), va, chord) * h
    vb = np.where(np.isfinite(vb), vb, chord) * h
    t = gap_fraction(kk, a, b)[:, None]
    t2, t3 = t * t, t * t * t
    return ((2 * t3 - 3 * t2 + 1) * pa + (t3 - 2 * t2 + t) * va + (-2 * t3 + 3 * t2) * pb + (t3 - t2) * vb)


def donors(obs, jj, a, b, seen=None):
    """Per sample (M,): (left, right) donor traces, -1 where none: the nearest trace below / above j
    observed at a, at b and at every frame between (so its motion over the gap is measured), else the
    nearest observed at a and b only. seen: (M, R) int count of observed frames in a..b per trace
    when the caller has it (else counted here)."""
    n_frames, r = obs.shape
    if seen is None:
        cum = np.concatenate((np.zeros((1, r), np.int64), np.cumsum(obs, axis=0)), axis=0)  # (F+1, R)
        seen = cum[b + 1] - cum[a]  # (M, R) observed frames in a..b
    full = seen == (b - a + 1)[:, None]
    ends = obs[a] & obs[b]
    ar = np.arange(r)[None, :]
    below, above = ar < jj[:, None], ar > jj[:, None]

    def nearest(mask, side_below):
        cand = np.where(mask & (below if side_below else above), ar, -1 if side_below else r)
        best = cand.max(axis=1) if side_below else cand.min(axis=1)
        return np.where((best >= 0) & (best < r), best, -1)

    left = nearest(full, True)
    left = np.where(left >= 0, left, nearest(ends, True))
    right = nearest(full, False)
    right = np.where(right >= 0, right, nearest(ends, False))
    return left, right


def pattern(pos, kk, jj, a, b, donor):
    """(M, 3) pattern fill from one donor trace per sample (M,); rows with donor -1 are NaN."""
    out = np.full((len(kk), 3), np.nan)
    ok = donor >= 0
    if not ok.any():
        return out
    k, j, ea, eb, d = kk[ok], jj[ok], a[ok], b[ok], donor[ok]
    w = gap_fraction(k, ea, eb)[:, None]
    off_a = pos[ea, j].astype(np.float64) - pos[ea, d]
    off_b = pos[eb, j].astype(np.float64) - pos[eb, d]
    out[ok] = pos[k, d] + (1.0 - w) * off_a + w * off_b
    return out


def arc_weights(arc, jj, left, right):
    """(M,) weights of the right donor (the left's is 1 - it) by closeness along the rope: arc (R,)
    cumulative rest length; a side with no donor gets weight 0."""
    has_l, has_r = left >= 0, right >= 0
    lc, rc = np.clip(left, 0, None), np.clip(right, 0, None)
    dl, dr = arc[jj] - arc[lc], arc[rc] - arc[jj]
    both = dl + dr
    w = np.where(both > 0, dl / np.where(both > 0, both, 1.0), 0.5)
    return np.where(has_l & has_r, w, has_r.astype(np.float64))


def blend_two(left_est, right_est, w_right):
    """(M, 3) (1 - w)·left + w·right, the one that is finite where the other is not."""
    w = w_right[:, None]
    both = np.isfinite(left_est[:, 0]) & np.isfinite(right_est[:, 0])
    out = np.where(np.isfinite(left_est), left_est, right_est)
    mix = (1.0 - w) * left_est + w * right_est
    out[both] = mix[both]
    return out


def neighbours_motion(pos, obs, left, right, rest_spacing, kk, jj, a, b):
    """(M, 3) neighbours' motion carried from both ends, pinned at both (see gap_repair's docstring).

    left/right: (F, R) int32 nearest observed trace below / above each (frame, trace), -1 / R none.
    Also works with a = -1 or b = F (a gap open at the take's start or end: one side only).
    """
    n_frames, r = obs.shape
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
    here_l = pos[kk, lc].astype(np.float64)
    here_r = pos[kk, rc].astype(np.float64)

    def carried(end, end_ok):
        disp = wl * (here_l - pos[end, lc]) + wr * (here_r - pos[end, rc])
        est = pos[end, jj] + disp
        if chain is not None:
            use = chain_ok & end_ok & np.all(obs[end[:, None], chain], axis=1)
            if use.any():
                e, c, jn = end[use], chain[use], jj[use]
                m_then, ok_then = chain_frames_masked(pos[e[:, None], c].astype(np.float64))
                now = pos[kk[use][:, None], c].astype(np.float64)
                m_now, ok_now = chain_frames_masked(now)
                # geometry.carry_with_frame, except that the offset is taken in the positions' float32:
                # in float64 it moves gap-repair results at rounding level
                rel = np.einsum("nij,nj->ni", m_then, pos[e, jn] - pos[e, c[:, 0]])
                local = now[:, 0] + np.einsum("nij,ni->nj", m_now, rel)
                good = ok_then & ok_now
                sub = est[use]
                sub[good] = local[good]
                est[use] = sub
        return est

    return (1.0 - w) * carried(ac, has_a) + w * carried(bc, has_b)


def structural(est, pos, kk, jj, rest_spacing, passes: int = 3):
    """(M, 3) `est` moved the least onto the balls around trace j's rope neighbours at frame k
    (j-1 within rest_spacing[j-1], j+1 within rest_spacing[j]): an inextensible rope. A taut rope
    (neighbours nearly a rest length apart) leaves little room, which pins the estimate."""
    out = np.array(est, dtype=np.float64)
    r = pos.shape[1]
    sides = []
    if r > 1:
        lo = jj > 0
        sides.append((lo, np.clip(jj - 1, 0, r - 1), rest_spacing[np.clip(jj - 1, 0, r - 2)]))
        hi = jj < r - 1
        sides.append((hi, np.clip(jj + 1, 0, r - 1), rest_spacing[np.clip(jj, 0, r - 2)]))
    for _ in range(passes):
        for ok, nb, limit in sides:
            centre = pos[kk, nb].astype(np.float64)
            d = out - centre
            n = np.sqrt((d * d).sum(axis=1))
            over = ok & (n > limit) & np.isfinite(n)
            if over.any():
                out[over] = centre[over] + d[over] * (limit[over] / n[over])[:, None]
    return out


#: samples each side of a gap that the cubic spline passes through
SPLINE_CONTEXT = 4


def spline_weights(knots: np.ndarray, query: np.ndarray) -> np.ndarray:
    """(Q, m) W such that W @ y is the cubic spline through (knots (m,) increasing, y (m,)) at query (Q,),
    with not-a-knot ends (as scipy's CubicSpline): it reproduces any cubic exactly. m >= 4."""
    x = np.asarray(knots, dtype=np.float64)
    m = len(x)
    h = np.diff(x)
    # second derivatives M (m,) solve a_mat M = b_mat y; the end rows make the third derivative
    # continuous across the second and the last-but-one knot (not-a-knot)
    a_mat = np.zeros((m, m))
    b_mat = np.zeros((m, m))
    a_mat[0, :3] = 1.0 / h[0], -1.0 / h[0] - 1.0 / h[1], 1.0 / h[1]
    a_mat[-1, -3:] = 1.0 / h[-2], -1.0 / h[-2] - 1.0 / h[-1], 1.0 / h[-1]
    for i in range(1, m - 1):
        a_mat[i, i - 1], a_mat[i, i], a_mat[i, i + 1] = h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]
        b_mat[i, i - 1], b_mat[i, i], b_mat[i, i + 1] = 6.0 / h[i - 1], -6.0 / h[i - 1] - 6.0 / h[i], 6.0 / h[i]
    second = np.linalg.solve(a_mat, b_mat)  # (m, m): M = second @ y
    q = np.asarray(query, dtype=np.float64)
    i = np.clip(np.searchsorted(x, q, side="right") - 1, 0, m - 2)
    hi = h[i]
    t0, t1 = x[i + 1] - q, q - x[i]
    w = np.zeros((len(q), m))
    rows = np.arange(len(q))
    w[rows, i] += t0 / hi
    w[rows, i + 1] += t1 / hi
    w += (t0 ** 3 / (6 * hi) - hi * t0 / 6)[:, None] * second[i]
    w += (t1 ** 3 / (6 * hi) - hi * t1 / 6)[:, None] * second[i + 1]
    return w


@functools.lru_cache(maxsize=256)
def gap_spline_weights(n: int, context: int) -> np.ndarray:
    """(n-1, 2·context) read-only spline weights for a gap from a to b = a + n, knots a-context+1..a and
    b..b+context-1, queried at a+1..b-1 (the same for every gap of that length: computed once)."""
    offs = np.concatenate((np.arange(-context + 1, 1), np.arange(0, context)))
    knots = np.where(np.arange(2 * context) >= context, n, 0) + offs
    w = spline_weights(knots, np.arange(1, n))
    w.flags.writeable = False
    return w


def spline(pos, obs, kk, jj, a, b, context: int = SPLINE_CONTEXT, donor_l=None, donor_r=None, w_right=None):
    """(M, 3) cubic spline (not-a-knot) through `context` consecutive observed samples on each side
    (a-context+1..a and b..b+context-1); NaN rows where those are not all observed. Exact on any
    cubic path.

    With donors (M,) (-1 none) and w_right (M,) (see :func:`arc_weights`): the spline runs through j's
    offset to the donors' blended motion instead, which is added back (pattern fill whose offset follows
    a cubic: exact when j's motion minus its neighbours' is cubic); NaN rows without any donor."""
    n_frames = obs.shape[0]
    out = np.full((len(kk), 3), np.nan)
    offs = np.concatenate((np.arange(-context + 1, 1), np.arange(0, context)))  # relative to a | b
    side_b = np.arange(2 * context) >= context
    frames = np.where(side_b[None], b[:, None], a[:, None]) + offs[None]  # (M, 2c)
    inside = (frames >= 0) & (frames < n_frames)
    fc = np.clip(frames, 0, n_frames - 1)
    ok = inside.all(axis=1) & obs[fc, jj[:, None]].all(axis=1)
    if donor_l is not None:
        ok &= (donor_l >= 0) | (donor_r >= 0)
    if not ok.any():
        return out

    def motion(frames_, rows):  # (S, n, 3) donor motion at frames_ (S, n) of samples rows, or 0
        if donor_l is None:
            return 0.0
        dl, dr, w = donor_l[rows], donor_r[rows], w_right[rows]
        w = np.where(dl < 0, 1.0, np.where(dr < 0, 0.0, w))[:, None, None]
        ml = pos[frames_, np.maximum(dl, 0)[:, None]].astype(np.float64)
        mr = pos[frames_, np.maximum(dr, 0)[:, None]].astype(np.float64)
        return (1.0 - w) * ml + w * mr

    length = b - a
    for n in np.unique(length[ok]):
        sel = np.flatnonzero(ok & (length == n))
        w = gap_spline_weights(int(n), context)  # (n-1, 2c) for k - a = 1..n-1
        y = pos[fc[sel], jj[sel, None]].astype(np.float64) - motion(fc[sel], sel)  # (S, 2c, 3)
        here = np.einsum("sk,skx->sx", w[kk[sel] - a[sel] - 1], y)
        out[sel] = here + (motion(kk[sel, None], sel)[:, 0] if donor_l is not None else 0.0)
    return out


def local_frame(pos, obs, kk, jj, a, b, left, right):
    """(M, 3) pattern fill in the moving frame of the donors: j's coordinates in the orthonormal frame
    of three markers (the left and right donors and the next trace beyond one of them, see
    :func:`..geometry.chain_frames_masked`) are blended linearly from a to b and carried by the frame.
    Exact when j moves rigidly (rotation included) with its neighbours, e.g. a rope swinging round
    like a skipping rope. NaN rows where a donor is missing or the three are in a line."""
    n_frames, r = obs.shape
    out = np.full((len(kk), 3), np.nan)
    ok = (left >= 0) & (right >= 0)
    lc, rc = np.clip(left, 0, r - 1), np.clip(right, 0, r - 1)
    # the third marker: beyond the left donor if it is seen at both ends, else beyond the right one
    beyond_l, beyond_r = np.clip(lc - 1, 0, r - 1), np.clip(rc + 1, 0, r - 1)
    use_l = (lc >= 1) & obs[a, beyond_l] & obs[b, beyond_l]
    use_r = (rc <= r - 2) & obs[a, beyond_r] & obs[b, beyond_r]
    ok &= use_l | use_r
    if not ok.any():
        return out
    chain = np.where(use_l[:, None], np.stack([rc, lc, beyond_l], axis=1), np.stack([lc, rc, beyond_r], axis=1))
    k, j, ea, eb, ch = kk[ok], jj[ok], a[ok], b[ok], chain[ok]
    m_a, ok_a = chain_frames_masked(pos[ea[:, None], ch].astype(np.float64))
    m_b, ok_b = chain_frames_masked(pos[eb[:, None], ch].astype(np.float64))
    now = pos[k[:, None], ch].astype(np.float64)
    m_k, ok_k = chain_frames_masked(now)
    rel_a = np.einsum("nij,nj->ni", m_a, pos[ea, j] - pos[ea, ch[:, 1]])
    rel_b = np.einsum("nij,nj->ni", m_b, pos[eb, j] - pos[eb, ch[:, 1]])
    w = gap_fraction(k, ea, eb)[:, None]
    est = now[:, 1] + np.einsum("nij,ni->nj", m_k, (1.0 - w) * rel_a + w * rel_b)
    good = ok_a & ok_b & ok_k
    sub = np.full((len(k), 3), np.nan)
    sub[good] = est[good]
    out[ok] = sub
    return out

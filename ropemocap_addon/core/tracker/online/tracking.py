"""The default online method (``--online``): one-to-one, tracklet-riding, causal, forward from the init frame.

Every frame is decided from the past only (what a live preview needs). The offline default is
:mod:`..offline.fragment_labelling`; the rules below are the online method's, listed so that each can be replaced
by a causal form of that one objective (docs/tracker.md). How the pass works:

* Every trace *rides* a tracklet (a fragment the capture software, or our own
  frame linking, already followed). Whole stretches of frames are copied with
  one gather (a *block*), up to the first frame where some tracklet ends. This
  is why the method runs at tens of thousands of frames per second: the
  frame-by-frame work happens only at *events*.
* Each block is checked against the rope's structure: two traces riding next
  to each other (among the riding ones) may not be further apart than the rope
  between them, arc·(1 + stretch) + tolerance. A violation means a fragment ID
  wandered off the rope (a swap with a hand marker, a reused ID): the trace
  whose claim is the most recent lets go of that tracklet from there on and may
  not take it again (ghost rejection).
* A free trace is predicted for all frames of a block at once: its own
  constant-velocity extrapolation blended with its last position moved as its
  nearest riding neighbours moved since (weighted by arc length), α = 1/gap as
  in thesis eq. 3.6. A trace seen from one side only (a rope end, or the last
  few markers all missing) is instead carried in the local frame of its three
  nearest riding markers, which turns with the rope around a handle. The
  search radius grows with the gap (γ·(1 + 0.5·(gap − 1)), 0.1 per frame for
  local-frame predictions, at most gamma_max), so the rope is re-acquired after
  several consecutive markers vanished.
* Gates for a candidate: (a) not taken, (b) within reach of the nearest
  observed traces on both sides (rest spacing·(1 + stretch) + tolerance),
  (c) not part of a tracklet that existed while the trace was still seen on
  another point (two points of one frame are two markers), (d) not banned.
  The first frame of a block with a passing candidate is an event, done by
  :meth:`DefaultPass._frame`: free traces and candidates are matched
  one-to-one by cost = distance/radius + relative spacing error (stretch
  fully, compression and folding a little): cheapest pair first, unless that
  leaves traces without a point a one-to-one assignment could have served
  (then the most traces served at least cost); two traces claiming in one
  frame with no riding trace between them must keep the rope's reach to each
  other, and a trace may not take a point twice as near a free neighbour's
  prediction (j ± 1, left without a point) as its own, which would shift the
  identities along the rope; nor, with its prediction off by more than half a
  spacing, a point within one spacing of its nearest riding neighbour (or of a
  new claim with only free traces between) while the trace next to that
  neighbour is left without one; nor a point that a trace getting nothing,
  with at most half its search radius (seen more recently), predicts nearer;
  nor, with the larger radius, a point within reach of both neighbours (riding,
  or claiming in the same frame) of a free trace that gets nothing
  (:meth:`DefaultPass._assign`).
* Rope ends next to hand markers: when the end trace took a hand marker during
  an occlusion (or when the hand's and the end's fragments begin together), the
  true end comes back beside it; of the two, the one that keeps the rest spacing
  to the neighbour is the end, or, for a hand rigidly beside the handle (which
  keeps the spacing too), the one nearer where the end is carried in the local
  frame of its three nearest markers from its last trusted sight
  (:meth:`_end_swap`). Fragments that existed at that last trusted sight are
  other markers and never candidates.
* Which of two traces breaking the rest spacing lets go (:meth:`_suspect`): the
  one that does not keep the spacing to its other riding neighbour (a rope end
  has none: it goes when the inner one is consistent); else the more recent
  claim.
* Merged markers (two rope markers seen as one point): the point goes to one
  trace, the other is invented (never two traces on one point).
* A trace that finds nothing is invented at its prediction, pulled back within
  reach of its riding neighbours. A trace missing 0.1 s or more between two
  riding neighbours is gated at its prediction moved within reach of both
  (carried far off, a long-lost trace would otherwise never find its marker
  again beside them).
"""

from __future__ import annotations

import numpy as np

from ..api import INVENTED, OBSERVED
from ..assign import best_assign
from ..errors import Cancelled
from ..geometry import carry_with_frame
from ..state import RopeArrays
from .frame_geometry import FrameGeometry

#: frames handled at once while some trace is free (bounds the candidate arrays)
BLOCK_FRAMES = 128
#: cost weight of a chord shorter than the rest spacing (a rope bends between markers; stretch weighs 1)
COMPRESSION_WEIGHT = 0.25
#: cost weight of a rope folded back on itself between a trace and a further observed neighbour
FOLD_WEIGHT = 0.25
#: search radius growth per gap frame for a rope end predicted from its local frame (γ's growth otherwise)
END_LOCAL_GROWTH = 0.1
#: a new fragment beside a rope end is compared with the ridden one over this long
END_SWAP_SECONDS = 0.1
#: ... and, when the ridden one was taken after a gap or just begun, already switches to it when the
#: ridden one's mean spacing error is over this fraction of the spacing tolerance (else half of it)
FRESH_SPACING_FLOOR = 0.2
#: ... by fragments that began within this long of the claim (the hand and the end reappear together)
FRESH_SECONDS = 0.25
#: a trace does not take a point this many times nearer a free neighbour's prediction than its own
#: (at 1 it also refused right claims where both predictions were poor: whip labelling fell to 99.92 %)
STEAL_RATIO = 2.0
#: a point claimed by a trace goes to an unserved trace whose prediction is nearer it and whose search
#: radius is at most 1/this of the claimant's (:meth:`DefaultPass._taken_from_surer`)
SURER_RADIUS_RATIO = 2.0
#: a trace missing this long is predicted within reach of its riding neighbours for the gates too
PULL_BACK_GATE_SECONDS = 0.1
#: a prediction nearer a point than this many rest spacings tells its marker from the next one
#: (DefaultPass._next_to_anchor)
ANCHOR_TRUST = 0.5


class DefaultPass:
    """Shared context of the forward and backward passes over one take."""

    def __init__(self, session, tracklets, init, res, arrays: RopeArrays, progress=None, progress_span=(0.0, 1.0)):
        self.points = session.points
        self.offsets = session.offsets
        self.tl = tracklets
        self.res = res
        self.a = arrays
        self.n_frames = session.n_frames
        self.rest = init.rest_spacing.astype(np.float64)  # (R-1,) file units
        self.arc = np.concatenate(([0.0], np.cumsum(self.rest)))  # (R,) arc length of each trace
        self.n_traces = len(init.init_points)
        self.init_points = init.init_points
        tol = res.units(res.spacing_tol_m)
        self.tol = tol
        self.gamma = res.units(res.gamma_m)
        self.gamma_max = max(self.gamma, res.units(res.gamma_max_m))
        self.progress = progress
        self.progress_span = progress_span
        # tracklets by first / last frame, to find the fragments starting inside a block
        self.by_first = np.argsort(tracklets.first, kind="stable")
        self.first_sorted = tracklets.first[self.by_first]
        self.by_last = np.argsort(tracklets.last, kind="stable")
        self.last_sorted = tracklets.last[self.by_last]
        self.swap_window = max(3, round(END_SWAP_SECONDS * res.fps))
        self.pull_back_frames = max(1, round(PULL_BACK_GATE_SECONDS * res.fps))
        self.fresh_frames = max(3, round(FRESH_SECONDS * res.fps))

    # --- claims ------------------------------------------------------------------------

    def _suffix(self, t: int, k: int, step: int) -> np.ndarray:
        """Points of tracklet t from frame k onward in the pass direction."""
        tl = self.tl
        s, f, n = int(tl.start[t]), int(tl.first[t]), int(tl.length[t])
        if step > 0:
            return tl.order[s + k - f: s + n]
        return tl.order[s: s + k - f + 1]

    def claim(self, j: int, t: int, k: int, step: int, prev_obs: int | None = None):
        """Trace j rides tracklet t from frame k on; prev_obs = j's last observed frame before k
        (its last trusted sight, should this claim turn out wrong)."""
        self.a.point_trace[self._suffix(t, k, step)] = j
        self.cur[j] = t
        self.claim_k[j] = k
        self.end[j] = self.tl.last[t] if step > 0 else self.tl.first[t]
        self.claim_prev[j] = k if prev_obs is None else prev_obs

    def release(self, j: int, k: int, step: int):
        t = int(self.cur[j])
        pts = self._suffix(t, k, step)
        mine = pts[self.a.point_trace[pts] == j]
        self.a.point_trace[mine] = -1
        self.banned[j].add(t)
        self.cur[j] = -1

    def _suspect(self, j: int, i: int, step: int, riding=None, pts=None, k: int | None = None) -> int:
        """Of the riding traces j < i (next to each other among the riding ones) breaking the rest
        spacing at frame k, the one to let go.

        First the rope's structure: with the riding traces' points `pts` (len(riding), 3) at the
        violation frame, a trace that keeps the spacing to its other riding neighbour (j's below, i's
        above) stays and the other goes (a rope end has no other neighbour: it goes when the inner one
        is consistent; a hand marker beside a handle breaks only the end's spacing). Otherwise the one
        whose claim is more recent (in the pass direction) goes; ties -> i."""
        if riding is not None and len(riding) > 2:
            cj, ci = int(np.searchsorted(riding, j)), int(np.searchsorted(riding, i))
            ok_j = ok_i = None
            if cj > 0:
                lim_j = (self.arc[j] - self.arc[riding[cj - 1]]) * (1.0 + self.res.stretch) + self.tol
                ok_j = bool(np.sum((pts[cj] - pts[cj - 1]) ** 2) <= lim_j * lim_j)
            if ci < len(riding) - 1:
                lim_i = (self.arc[riding[ci + 1]] - self.arc[i]) * (1.0 + self.res.stretch) + self.tol
                ok_i = bool(np.sum((pts[ci + 1] - pts[ci]) ** 2) <= lim_i * lim_i)
            if ok_j and not ok_i:
                return i
            if ok_i and not ok_j:
                return j
        cj, ci = self.claim_k[j] * step, self.claim_k[i] * step
        return j if cj > ci else i

    def _pair_limits(self, riding: np.ndarray) -> np.ndarray:
        """(len(riding)-1,) largest allowed distance between consecutive riding traces: the rope
        between them (arc of rest spacings) stretched by `stretch`, plus the tolerance."""
        arc = self.arc[riding[1:]] - self.arc[riding[:-1]]
        lim = arc * (1.0 + self.res.stretch) + self.tol
        return lim

    # --- a pass ----------------------------------------------------------------------

    def run(self, k0: int, step: int, k_stop: int):
        """Track frames k0+step, k0+2·step, ... while before k_stop (exclusive); frame k0 is the
        init frame, whose points are given."""
        r = self.n_traces
        a = self.a
        self.cur = np.full(r, -1, dtype=np.int64)
        self.claim_k = np.zeros(r, dtype=np.int64)
        self.claim_prev = np.full(r, k0, dtype=np.int64)
        self.end = np.zeros(r, dtype=np.int64)
        self.banned = [set() for _ in range(r)]
        self.k0 = k0
        self.step = step
        self.event_cache = None
        self.swap_checked = set()
        self.last_obs = np.full(r, k0, dtype=np.int64)
        init_t = self.tl.point_tracklet[self.init_points]
        a.observe(k0, np.arange(r), self.init_points, self.points[self.init_points])
        for j in range(r):
            self.claim(j, int(init_t[j]), k0, step)
        self.cur[self.end == k0] = -1  # tracklets ending at the init frame
        k = k0 + step
        total = max(1, abs(k_stop - k0))
        next_report = k0
        lo, hi = self.progress_span
        while (k_stop - k) * step > 0:
            if self.progress is not None and (k - next_report) * step >= 0:
                next_report = k + step * 4096
                if self.progress(lo + (hi - lo) * abs(k - k0) / total) is False:
                    raise Cancelled()
            k, event = self._block(k, step, k_stop)
            if event and (k_stop - k) * step > 0:
                self._frame(k, step)
                k += step

    def _block(self, k: int, step: int, k_stop: int):
        """Frames k, k+step, ... up to the next *event*, all at once -> (next frame, event?).

        Riding traces copy their tracklets; free traces are invented at their
        prediction. The block stops before the first frame where (a) two adjacent
        riding traces break the rest spacing (the suspect is released and the
        block ends there), or (b) some unclaimed point passes every gate of some
        free trace (event: that frame is then done by :meth:`_frame`, which does the
        one-to-one assignment), or (c) a riding tracklet ends (after that frame).
        This gives exactly what a frame-by-frame loop would, because a free
        trace's prediction depends only on its last observation and its riding
        neighbours, never on its own invented positions.
        """
        tl = self.tl
        riding = np.flatnonzero(self.cur >= 0)
        free = np.flatnonzero(self.cur < 0)
        last_frame = k_stop - step
        if len(riding):
            e = int(self.end[riding].min()) if step > 0 else int(self.end[riding].max())
            e = min(e, last_frame) if step > 0 else max(e, last_frame)
        else:
            e = last_frame
        n = abs(e - k) + 1
        if len(free):
            n = min(n, BLOCK_FRAMES)
        rows = np.arange(n)
        frames = k + step * rows
        t = self.cur[riding]
        pidx = tl.order[(tl.start[t] + (k - tl.first[t]))[None, :] + step * rows[:, None]]  # (n, Rr)
        pts = np.take(self.points, pidx, axis=0)  # (n, Rr, 3) float32
        n_ok = n
        viol_row = -1
        if len(riding) > 1:
            seg = pts[:, 1:] - pts[:, :-1]
            bad = np.einsum("frc,frc->fr", seg, seg) > (self._pair_limits(riding) ** 2)[None, :]
            if bad.any():
                viol_row = int(np.argmax(bad.any(axis=1)))
                n_ok = viol_row
        swap = self._end_swap(k, step, n_ok, riding, pidx)
        if swap is not None:
            n_ok = swap[0]
        hit = False
        if len(free) and n_ok > 0:
            geom = self._predict_rows(frames[:n_ok], free, riding, pts[:n_ok])
            if step > 0:
                c0, c1 = int(self.offsets[k]), int(self.offsets[k + n_ok])
            else:
                c0, c1 = int(self.offsets[k - n_ok + 1]), int(self.offsets[k + 1])
            cidx = c0 + np.flatnonzero(self.a.point_trace[c0:c1] < 0)
            if len(cidx):
                crow = (np.searchsorted(self.offsets, cidx, side="right") - 1 - k) * step
                ok, cost = self._gate(free, geom, cidx, crow)
                passing = ok.any(axis=0)
                if passing.any():
                    n_ok = int(crow[passing].min())
                    hit = True
                    # _frame at that frame needs exactly this gating again, unless a riding trace is released
                    sel = crow == n_ok
                    row = slice(n_ok, n_ok + 1)
                    self.event_cache = (k + step * n_ok, free, cidx[sel], ok[:, sel], cost[:, sel],
                                        geom.at_rows(row))
        if n_ok:
            self._fill(k, step, n_ok, riding, pidx, pts, free, geom if len(free) else None)
        if hit:
            return k + step * n_ok, True
        if swap is not None:
            _, j, t_new = swap
            kb = k + step * n_ok
            prev = int(self.claim_prev[j])
            self.release(j, kb, step)  # the ridden tracklet was the hand
            self.claim(j, t_new, kb, step, prev)
            return kb, False
        if viol_row >= 0:
            kb = k + step * viol_row
            for i in np.flatnonzero(bad[viol_row]).tolist():
                s = self._suspect(int(riding[i]), int(riding[i + 1]), step, riding, pts[viol_row], kb)
                if self.cur[s] >= 0:
                    self.release(s, kb, step)
            return kb, False
        kb = k + step * (n - 1)
        self.cur[(self.cur >= 0) & (self.end == kb)] = -1
        return kb + step, False

    def _end_swap(self, k, step, n_ok, riding, pidx):
        """Is a rope end riding a hand marker? -> (row, trace, tracklet to take) or None.

        When a rope end marker is occluded and a hand marker next to the handle reappears first,
        the end trace takes the hand (nothing tells them apart at that frame). When the true end
        marker comes back, a new fragment starts right beside the trace while it still rides the
        hand (or is already there when a block starts): of the two, the rope end is the one that
        keeps the rest spacing to its neighbour (a taut rope's last segment hardly changes
        length, a hand's distance to it does). Over
        END_SWAP_SECONDS after the new fragment starts, if the ridden one's mean spacing error is
        over half the spacing tolerance and the new one's is below half of it, the end trace
        switches to it (and never takes the old one back).
        """
        if n_ok <= 0 or len(riding) < 2:
            return None
        tl = self.tl
        best = None
        k_end = k + step * (n_ok - 1)
        lo_f, hi_f = min(k, k_end), max(k, k_end)
        # fragments starting (in the pass direction) inside the block
        if step > 0:
            a, b = np.searchsorted(self.first_sorted, [lo_f, hi_f + 1])
            new_t = self.by_first[a:b]
            new_f = tl.first[new_t]
        else:
            a, b = np.searchsorted(self.last_sorted, [lo_f, hi_f + 1])
            new_t = self.by_last[a:b]
            new_f = tl.last[new_t]
        for j, nb in ((0, 1), (self.n_traces - 1, self.n_traces - 2)):
            if self.cur[j] < 0 or self.cur[nb] < 0 or self.claim_k[j] == self.k0:
                continue
            col = int(np.searchsorted(riding, j))
            col_nb = int(np.searchsorted(riding, nb))
            # cheap first: while the ridden end keeps its rest spacing, it is the rope end, unless it was
            # taken after a gap or as a fragment just begun (a hand marker beside the handle keeps the
            # spacing too, and reappears together with the end)
            w = min(n_ok, self.swap_window)
            seg = np.take(self.points, pidx[:w, col], axis=0) - np.take(self.points, pidx[:w, col_nb], axis=0)
            err_block = np.abs(np.sqrt(np.einsum("ij,ij->i", seg, seg)) - self.rest[min(j, nb)]).mean()
            t_cur = int(self.cur[j])
            begun = self.claim_k[j] == (tl.first[t_cur] if step > 0 else tl.last[t_cur])
            after_gap = (self.claim_k[j] - self.claim_prev[j]) * step > 1 or begun
            # only for a while: fresh candidates begin within fresh_frames of the claim
            after_gap = after_gap and (k - self.claim_k[j]) * step <= self.fresh_frames + self.swap_window
            if err_block <= 0.5 * self.tol and not after_gap:
                continue
            # candidates: fragments starting in the block, and the unclaimed points at its first frame
            o0, o1 = int(self.offsets[k]), int(self.offsets[k + 1])
            here0 = o0 + np.flatnonzero(self.a.point_trace[o0:o1] < 0)
            c_t = np.concatenate([new_t, tl.point_tracklet[here0]])
            c_f = np.concatenate([new_f, np.full(len(here0), k)])
            if len(c_t) == 0:
                continue
            c_pt = tl.order[tl.start[c_t] + c_f - tl.first[c_t]]
            # a fragment that existed when the trace was last seen before its current claim is another marker
            kp = int(self.claim_prev[j])
            free_pt = (self.a.point_trace[c_pt] < 0) & ~((tl.first[c_t] <= kp) & (kp <= tl.last[c_t]))
            row = (c_f - k) * step
            here = self.points[pidx[row, col]]
            near = free_pt & (np.sqrt(((self.points[c_pt] - here) ** 2).sum(axis=1)) <= 2 * self.gamma)
            # a fresh claim is questioned only by fragments that began about when it was made
            begin = tl.first[c_t] if step > 0 else tl.last[c_t]
            fresh_c = after_gap & (np.abs(begin - self.claim_k[j]) <= self.fresh_frames)
            if err_block <= 0.5 * self.tol:
                near &= fresh_c
            for t_new, f0, r0, fresh in zip(c_t[near].tolist(), c_f[near].tolist(), row[near].tolist(),
                                            fresh_c[near].tolist(), strict=True):
                if t_new in self.banned[j] or t_new == self.cur[j]:
                    continue
                key = (j, int(self.cur[j]), t_new, f0 // self.swap_window)  # re-check once per window
                if key in self.swap_checked or (best is not None and r0 >= best[0]):
                    continue
                spacing = self._spacing_errors(j, nb, t_new, f0, step)
                if spacing is None:  # too few frames to tell yet: look again in a later block
                    continue
                self.swap_checked.add(key)
                err_new, err_cur, frames, p_new, p_cur = spacing
                if err_cur > 0.5 * self.tol and err_new < 0.5 * err_cur:  # the ridden one breaks the spacing
                    best = (r0, j, t_new)
                    break
                # a fresh claim (after a gap, or a fragment just begun) is questioned more readily: of two
                # fragments that appeared together, the one keeping the spacing better (and not further from
                # the end's place in the rope's shape) is the end, or the one far nearer that place
                if not (fresh and err_new <= err_cur + 0.5 * self.tol):
                    continue
                loc = self._local_carry(j, step, frames)
                loc_new = loc_cur = None
                if loc is not None:
                    loc_new = float(np.sqrt(((p_new - loc) ** 2).sum(axis=1)).mean())
                    loc_cur = float(np.sqrt(((p_cur - loc) ** 2).sum(axis=1)).mean())
                by_spacing = (err_cur > FRESH_SPACING_FLOOR * self.tol and err_new < 0.5 * err_cur
                              and (loc_new is None or loc_new <= loc_cur))
                by_shape = (loc_new is not None and fresh and loc_cur > self.tol and loc_new < 0.5 * loc_cur
                            and err_new <= err_cur + 0.5 * self.tol)
                if by_spacing or by_shape:
                    best = (r0, j, t_new)
                    break
        return best

    def _spacing_errors(self, j, nb, t_new, f0, step):
        """Mean |distance to trace nb − rest| of tracklet t_new and of trace j's ridden tracklet over
        the frames from f0 where the three tracklets all exist (at most END_SWAP_SECONDS) -> (err_new,
        err_cur, those frames (n,), the two tracklets' points there (n, 3) each), None when under 3 frames."""
        tl = self.tl
        w = self.swap_window
        ts = [t_new, int(self.cur[j]), int(self.cur[nb])]
        if step > 0:
            n = min([int(tl.last[t]) - f0 + 1 for t in ts] + [w])
            frames = f0 + np.arange(max(n, 0))
        else:
            n = min([f0 - int(tl.first[t]) + 1 for t in ts] + [w])
            frames = f0 - np.arange(max(n, 0))
        if len(frames) < 3:
            return None
        p = [self.points[tl.order[tl.start[t] + frames - tl.first[t]]].astype(np.float64) for t in ts]
        rest = self.rest[min(j, nb)]
        err_new = np.abs(np.sqrt(((p[0] - p[2]) ** 2).sum(axis=1)) - rest).mean()
        err_cur = np.abs(np.sqrt(((p[1] - p[2]) ** 2).sum(axis=1)) - rest).mean()
        return float(err_new), float(err_cur), frames, p[0], p[1]

    def _local_carry(self, j, step, frames):
        """(n, 3) end trace j carried from its last trusted sight in the local frame of its three nearest
        markers that ride tracklets covering `frames` and were seen then, or None. A hand marker beside
        the handle keeps the spacing to the neighbour but not the end's place in the rope's shape."""
        tl, a = self.tl, self.a
        kp = int(self.claim_prev[j])
        if a.status[kp, j] != OBSERVED:
            return None
        side = np.arange(j + 1, self.n_traces) if j == 0 else np.arange(j - 1, -1, -1)
        t_all = self.cur[side]
        usable = (t_all >= 0) & (a.status[kp, side] == OBSERVED)
        usable[usable] &= (tl.first[t_all[usable]] <= frames.min()) & (tl.last[t_all[usable]] >= frames.max())
        chain = side[usable][:3]
        if len(chain) < 3:
            return None
        t = self.cur[chain]
        now = self.points[tl.order[tl.start[t][None, :] + frames[:, None] - tl.first[t][None, :]]].astype(np.float64)
        carried, ok = carry_with_frame(a.pos[kp, chain].astype(np.float64)[None], now,
                                       a.pos[kp, j].astype(np.float64)[None])
        return carried if ok.all() else None

    def _fill(self, k, step, n_ok, riding, pidx, pts, free, geom: FrameGeometry | None):
        """Write rows 0..n_ok-1 of a block: riding observed, free invented."""
        a = self.a
        if step > 0:
            sl, rows = slice(k, k + n_ok), slice(0, n_ok)
        else:  # frames k, k-1, ...: store in increasing frame order
            sl, rows = slice(k - n_ok + 1, k + 1), slice(n_ok - 1, None, -1)
        if len(riding):
            a.pos[sl, riding] = pts[rows]
            a.pidx[sl, riding] = pidx[rows]
            a.status[sl, riding] = OBSERVED
            self.last_obs[riding] = k + step * (n_ok - 1)
        if len(free):
            inv = self._pull_back(geom.pred[:n_ok], geom, slice(0, n_ok))
            a.pos[sl, free] = inv[rows]
            a.pidx[sl, free] = -1
            a.status[sl, free] = INVENTED

    def _frame(self, k: int, step: int):
        """One event frame: riding traces checked and written, free traces matched one-to-one."""
        a = self.a
        tl = self.tl
        riding = np.flatnonzero(self.cur >= 0)
        if len(riding):
            t = self.cur[riding]
            pidx = tl.order[tl.start[t] + (k - tl.first[t])]
            pts = np.take(self.points, pidx, axis=0)
            if len(riding) > 1:
                dd = pts[1:] - pts[:-1]
                bad = np.einsum("ij,ij->i", dd, dd) > self._pair_limits(riding) ** 2
                if bad.any():
                    for i in np.flatnonzero(bad).tolist():
                        s = self._suspect(int(riding[i]), int(riding[i + 1]), step, riding, pts, k)
                        if self.cur[s] >= 0:
                            self.release(s, k, step)
                    keep = self.cur[riding] >= 0
                    riding, pidx, pts = riding[keep], pidx[keep], pts[keep]
            a.observe(k, riding, pidx, pts)
            self.last_obs[riding] = k
        else:
            pts = np.zeros((0, 3), np.float32)
        free = np.flatnonzero(self.cur < 0)
        cache, self.event_cache = self.event_cache, None
        if len(free):
            if cache is not None and cache[0] == k and np.array_equal(cache[1], free):
                _, _, cidx, ok, cost, geom = cache  # the block that found this event gated it already
            else:
                geom = self._predict_rows(np.array([k]), free, riding, pts[None])
                o0, o1 = int(self.offsets[k]), int(self.offsets[k + 1])
                cidx = o0 + np.flatnonzero(a.point_trace[o0:o1] < 0)
                ok = cost = None
                if len(cidx):
                    ok, cost = self._gate(free, geom, cidx, np.zeros(len(cidx), dtype=np.int64))
            got = np.full(len(free), -1, dtype=np.int64)
            if len(cidx):
                got = self._assign(free, riding, cidx, np.where(ok, cost, np.inf), geom)
            took = got >= 0
            if took.any():
                fj = free[took]
                pidx_new = cidx[got[took]]
                prev_obs = self.last_obs[fj].copy()
                a.observe(k, fj, pidx_new, self.points[pidx_new])
                self.last_obs[fj] = k
                for j, tt, pk in zip(fj.tolist(), self.tl.point_tracklet[pidx_new].tolist(), prev_obs.tolist(),
                                     strict=True):
                    self.claim(j, int(tt), k, step, int(pk))
            if (~took).any():
                inv = self._pull_back(geom.pred, geom, slice(0, 1))[0]
                a.invent(k, free[~took], inv[~took])
        self.cur[(self.cur >= 0) & (self.end == k)] = -1

    def _assign(self, free: np.ndarray, riding: np.ndarray, cidx: np.ndarray, cost: np.ndarray,
                geom: FrameGeometry) -> np.ndarray:
        """(Fr,) candidate column per free trace (-1 none) from the gated (Fr, P) cost (+inf = not allowed),
        with geom the free traces' geometry at this one frame (:meth:`_predict_rows`).

        The most traces possible get a point, at least total cost (:func:`..assign.best_assign`), and the
        new claims keep the rope's structure among themselves: two traces claiming points in one frame with
        no riding trace between them (the gates checked each only against riding ones) may not be further
        apart than the rope between them. Of a pair that is, the dearer claim is forbidden and the
        assignment solved again. And a trace may not take a point at less than half the distance from the
        prediction (geom.pred[0]) of a free neighbour (j ± 1) that gets no point here than from its own
        prediction: that is the neighbour's marker come back (its gates may still refuse it, e.g. its
        radius is small), and taking it would shift the identities along the rope. The same holds when
        the neighbour gets another point but could take this one and, seen at the frame before,
        predicts it within γ: serving both would swap them. For the same reason a trace with free traces
        between it and its nearest riding neighbour may not take a point within one spacing's reach of
        that neighbour while the trace next to the neighbour gets no point (:meth:`_next_to_anchor`).
        """
        cost = cost.copy()
        allowed = np.isfinite(cost)
        # a prediction from the frame before (its search radius is still γ): one that lands on a point
        # is that point's marker; after a longer gap one may land on another marker by chance
        pred = geom.pred[0]
        fresh = geom.radius[0] <= self.gamma * (1.0 + 1e-9)
        stretch, tol = self.res.stretch, self.tol
        for _ in range(2 * len(free)):
            got = best_assign(cost)
            rows = np.flatnonzero(got >= 0)  # in rope order (free is sorted)
            if len(rows) == 0:
                return got
            if len(rows) < len(free) or fresh.any():  # else nobody's marker can be taken
                p = np.take(self.points, cidx[got[rows]], axis=0).astype(np.float64)  # (n, 3)
                d_own = np.sum((p - pred[rows]) ** 2, axis=1)
                stolen = -1
                for side in (-1, 1):
                    # the free neighbour's row, when it is trace j ± 1 and gets nothing, or could take this
                    # point and its fresh prediction is on it (within γ)
                    nb = rows + side
                    valid = (nb >= 0) & (nb < len(free))
                    nbc = np.clip(nb, 0, len(free) - 1)
                    d_nb = np.sum((p - pred[nbc]) ** 2, axis=1)
                    valid &= (free[nbc] == free[rows] + side) & (
                        (got[nbc] < 0) | (allowed[nbc, got[rows]] & fresh[nbc] & (d_nb <= self.gamma ** 2)))
                    hit = np.flatnonzero(valid & (STEAL_RATIO ** 2 * d_nb < d_own))  # squared distances
                    if len(hit):
                        stolen = int(rows[hit[0]])
                        break
                if stolen < 0:
                    stolen = self._taken_from_surer(rows, got, p, pred, geom.radius[0], allowed)
                if stolen < 0:
                    stolen = self._taken_between(free, rows, got, p, geom)
                if stolen < 0:
                    stolen = self._next_to_anchor(free, riding, rows, got, p, d_own, geom)
                if stolen >= 0:
                    cost[stolen, got[stolen]] = np.inf
                    continue
            if len(rows) < 2:
                return got
            js = free[rows]
            p = np.take(self.points, cidx[got[rows]], axis=0).astype(np.float64)
            # consecutive new claims with no riding trace between them
            between = np.searchsorted(riding, js[1:]) - np.searchsorted(riding, js[:-1])
            d2 = np.einsum("ij,ij->i", p[1:] - p[:-1], p[1:] - p[:-1])
            lim = (self.arc[js[1:]] - self.arc[js[:-1]]) * (1.0 + stretch) + tol
            bad = np.flatnonzero((between == 0) & (d2 > lim * lim))
            if len(bad) == 0:
                return got
            i = int(bad[0])
            ra, rb = int(rows[i]), int(rows[i + 1])
            r = ra if cost[ra, got[ra]] > cost[rb, got[rb]] else rb
            cost[r, got[r]] = np.inf
        return best_assign(cost)

    def _taken_from_surer(self, rows, got, p, pred, radius, allowed) -> int:
        """The row of a claim of a point that a surer trace would take: one that gets nothing here, whose
        gates pass the point, whose search radius is at most half the claimant's (it was seen more
        recently) and whose prediction is nearer the point; -1 when none. The cost (distance over
        radius) cannot tell: after a long gap the radius is large, so a rope end lost for half a second
        takes, at a lower cost, the marker of a trace two spacings along the rope hidden for two frames."""
        unserved = np.flatnonzero(got < 0)
        if len(unserved) == 0:
            return -1
        for i, r in enumerate(rows.tolist()):
            d_own = np.sum((pred[r] - p[i]) ** 2)
            d_u = np.sum((pred[unserved] - p[i]) ** 2, axis=1)
            surer = (SURER_RADIUS_RATIO * radius[unserved] <= radius[r]) & (d_u < d_own)
            if np.any(surer & allowed[unserved, got[r]]):
                return r
        return -1

    def _taken_between(self, free, rows, got, p, geom: FrameGeometry) -> int:
        """The row of a claim of a point within reach of both neighbours of another free trace m that
        gets nothing (m - 1 and m + 1 each riding, or claiming a point in this frame), by a trace whose
        search radius is the larger; -1 when none. Such a point is marker m come back, even while m's
        own gates refuse it (a marker that flickers for a few frames leaves m with no velocity to
        predict by); for another marker to be there the rope would have to fold onto it."""
        waiting = np.flatnonzero(got < 0)
        if len(waiting) == 0:
            return -1
        claimed_at = {int(free[r]): p[i] for i, r in enumerate(rows.tolist())}
        radius = geom.radius[0]
        stretch = 1.0 + self.res.stretch
        sides = []  # (row of m, left point, right point, reach left, reach right)
        for u in waiting.tolist():
            m = int(free[u])
            left = geom.pl[0, u] if geom.adj_l[u] else claimed_at.get(m - 1)
            right = geom.pr[0, u] if geom.adj_r[u] else claimed_at.get(m + 1)
            if left is not None and right is not None:
                sides.append((u, left, right, (self.arc[m] - self.arc[m - 1]) * stretch + self.tol,
                              (self.arc[m + 1] - self.arc[m]) * stretch + self.tol))
        for i, r in enumerate(rows.tolist()):
            for u, left, right, reach_l, reach_r in sides:
                if (radius[u] < radius[r] and np.sum((left - p[i]) ** 2) <= reach_l ** 2
                        and np.sum((right - p[i]) ** 2) <= reach_r ** 2):
                    return r
        return -1

    def _next_to_anchor(self, free, riding, rows, got, p, d_own, geom: FrameGeometry) -> int:
        """The row of a claim (rows (n,) of free traces that got points p (n, 3), squared distances
        d_own (n,) from their predictions) two or more markers from its nearest riding neighbour on
        some side (the anchor), of a point within reach of the anchor as the marker next to it would
        be, while that marker's trace (free, as everything between) gets no point, and with its
        prediction more than ANCHOR_TRUST spacings off; -1 when none. When many end markers were
        hidden a while (a whip's lash), every prediction is off by more than a spacing and the radius
        gates alone let a trace take its neighbour's marker. A prediction that near is trusted: a
        rope hanging folded (a U from a hook) has its markers within a spacing of the anchor. A claim
        of this frame anchors as well: the end markers of a rope all back at once after a gap are
        taken one along (the end trace on the marker before it) when nothing rides between them."""
        if len(free) < 2:  # a trace two markers from its anchor has a free one between
            return -1
        at = np.searchsorted(riding, free[rows])
        j = free[rows]
        reach_of = (1.0 + self.res.stretch)
        for side, has, anchor_at in ((-1, geom.has_l, geom.pl[0]), (1, geom.has_r, geom.pr[0])):
            ok = has[rows]
            if len(riding) == 0 or not ok.any():
                continue
            n = riding[np.clip(at - 1 if side < 0 else at, 0, len(riding) - 1)]  # the anchor
            q = n - side  # the marker next to it, on j's side
            ok &= np.abs(n - j) >= 2
            q_row = np.clip(np.searchsorted(free, q), 0, len(free) - 1)
            ok &= (free[q_row] == q) & (got[q_row] < 0)
            d = np.sqrt(np.sum((p - anchor_at[rows]) ** 2, axis=1))
            spacing = np.abs(self.arc[n] - self.arc[q])
            ok &= (d <= spacing * reach_of + self.tol) & (d_own > (ANCHOR_TRUST * spacing) ** 2)
            hit = np.flatnonzero(ok)
            if len(hit):
                return int(rows[hit[0]])
        # the same with a new claim of this frame as the anchor: of two claims with only free traces
        # getting nothing between them, the one whose prediction is the nearer its point anchors the other
        for i in range(len(rows) - 1):
            jn, jm = int(j[i]), int(j[i + 1])
            if jm - jn < 2 or at[i] != at[i + 1]:  # neighbours, or a riding trace between them
                continue
            anchor, other = (i, i + 1) if d_own[i] <= d_own[i + 1] else (i + 1, i)
            q = int(j[anchor]) + (1 if anchor == i else -1)
            spacing = abs(self.arc[j[anchor]] - self.arc[q])
            d = np.sqrt(np.sum((p[other] - p[anchor]) ** 2))
            if d <= spacing * reach_of + self.tol and d_own[other] > (ANCHOR_TRUST * spacing) ** 2:
                return int(rows[other])
        return -1

    def _predict_rows(self, frames: np.ndarray, free: np.ndarray, riding: np.ndarray, riding_pts: np.ndarray,
                      lk: np.ndarray | None = None) -> FrameGeometry:
        """Predictions of the free traces at `frames` (n,) given the riding traces' points there (n, Rr, 3),
        with their nearest riding neighbours and search radii (:class:`.frame_geometry.FrameGeometry`).
        Prediction: α·(own constant velocity) + (1 − α)·(last position moved as the nearest riding
        neighbours moved since then, weighted by arc length), α = 1/gap; for a trace missing
        PULL_BACK_GATE_SECONDS or more, pulled within reach of those neighbours (:meth:`_pull_back`).
        """
        a = self.a
        lk = self.last_obs[free] if lk is None else lk
        g = np.abs(frames[:, None] - lk[None, :]).astype(np.float64)  # (n, Fr)
        p_last = a.pos[lk, free].astype(np.float64)  # (Fr, 3)
        prev = lk - self._step_of(frames, lk)
        valid = (prev >= 0) & (prev < self.n_frames)
        prev_c = np.clip(prev, 0, self.n_frames - 1)
        vel_ok = valid & (a.status[prev_c, free] == OBSERVED)
        vel = np.where(vel_ok[:, None], p_last - a.pos[prev_c, free], 0.0)
        own = p_last[None] + vel[None] * g[:, :, None]
        at = np.searchsorted(riding, free)  # riding[at-1] < free < riding[at]
        has_l, has_r = at > 0, at < len(riding)
        li, ri = np.clip(at - 1, 0, max(len(riding) - 1, 0)), np.clip(at, 0, max(len(riding) - 1, 0))
        n = len(frames)
        if len(riding):
            ln, rn = riding[li], riding[ri]
            pl, pr = riding_pts[:, li].astype(np.float64), riding_pts[:, ri].astype(np.float64)
        else:
            ln = rn = np.zeros(len(free), dtype=np.int64)
            pl = pr = np.zeros((n, len(free), 3))
        arc_j = self.arc[free]
        dl = np.where(has_l, arc_j - self.arc[ln], 1.0)
        dr = np.where(has_r, self.arc[rn] - arc_j, 1.0)
        both = has_l & has_r
        wl = np.where(both, dr / (dl + dr), has_l.astype(np.float64))
        wr = np.where(both, dl / (dl + dr), has_r.astype(np.float64))
        disp = np.zeros((n, len(free), 3))
        if has_l.any():
            disp += np.where(has_l[None, :, None], wl[None, :, None] * (pl - a.pos[lk, ln][None]), 0.0)
        if has_r.any():
            disp += np.where(has_r[None, :, None], wr[None, :, None] * (pr - a.pos[lk, rn][None]), 0.0)
        alpha = np.where((has_l | has_r)[None, :], 1.0 / np.maximum(g, 1.0), 1.0)
        struct = p_last[None] + disp
        growth = np.full(len(free), self.res.gamma_growth)
        self._end_local_frames(free, riding, riding_pts, lk, p_last, struct, growth)
        pred = alpha[:, :, None] * own + (1.0 - alpha)[:, :, None] * struct
        radius = np.minimum(self.gamma * (1.0 + growth[None, :] * (g - 1.0)), self.gamma_max)
        # after a long gap the carried position can drift far off (the neighbours' displacement since the
        # last sight is from where they were then, which may itself have been an estimate), and a
        # prediction more than gamma_max from a marker that is back beside its neighbours never finds
        # it again: the gates get it pulled within reach of both. The drift grows with the gap, so the
        # block's last frame tells; the invented samples are pulled back when written (_fill); a trace
        # seen from one side only is carried in its neighbours' local frame instead (_end_local_frames)
        cols = np.flatnonzero((g[-1] >= self.pull_back_frames) & has_l & has_r)
        if len(cols):  # of those, the ones out of reach (beyond the gates' tolerance) at the block's last frame
            last = pred[-1, cols]
            far_l = np.sum((last - pl[-1, cols]) ** 2, axis=1) > (dl[cols] * (1.0 + self.res.stretch) + self.tol) ** 2
            far_r = np.sum((last - pr[-1, cols]) ** 2, axis=1) > (dr[cols] * (1.0 + self.res.stretch) + self.tol) ** 2
            cols = cols[far_l | far_r]
        if len(cols):
            pred[:, cols] = self._into_both_reaches(pred[:, cols], pl[:, cols], pr[:, cols], dl[cols], dr[cols])
        return FrameGeometry(pred=pred, radius=radius, pl=pl, pr=pr, has_l=has_l, has_r=has_r,
                             adj_l=has_l & (ln == free - 1), adj_r=has_r & (rn == free + 1), dl=dl, dr=dr, lk=lk)

    def _end_local_frames(self, free, riding, riding_pts, lk, p_last, struct, growth):
        """Traces seen from one side only (a rope end, or the last few markers all missing): carry
        them along with the local frame of the three nearest riding markers on that side.

        The rope near a handle turns around it, which the neighbours' displacement misses; in the
        orthonormal frame built from the three nearest markers (their chain direction and its bend)
        the missing part hardly moves over a short gap. Fills struct[:, i] (in place) and uses the
        slower END_LOCAL_GROWTH of the search radius for such traces.
        """
        a = self.a
        at = np.searchsorted(riding, free)
        one_sided = (at == 0) != (at == len(riding))
        for i in np.flatnonzero(one_sided).tolist():
            j = int(free[i])
            above = riding[riding > j]
            below = riding[riding < j]
            if len(below) == 0 and len(above) >= 3:
                chain = above[:3]
            elif len(above) == 0 and len(below) >= 3:
                chain = below[::-1][:3]
            else:
                continue
            if np.any(a.status[lk[i], chain] != OBSERVED):
                continue
            cols = np.searchsorted(riding, chain)
            # the marker in the local frame at its last sight, carried to now
            carried, ok = carry_with_frame(a.pos[lk[i], chain].astype(np.float64)[None],
                                           riding_pts[:, cols].astype(np.float64), p_last[i][None])
            if not ok.all():
                continue
            struct[:, i] = carried
            growth[i] = END_LOCAL_GROWTH

    @staticmethod
    def _step_of(frames, lk):
        """+1 when the pass runs forward (frames after lk), -1 backward."""
        return np.where(frames[0] >= lk, 1, -1)

    def _gate(self, free, geom: FrameGeometry, cidx, crow):
        """(Fr, P) ok mask and cost of candidate points cidx (at block rows crow) for the free traces."""
        cpos = np.take(self.points, cidx, axis=0).astype(np.float64)  # (P, 3)
        pred = geom.pred[crow]  # (P, Fr, 3)
        diff = cpos[:, None, :] - pred
        dist = np.sqrt(np.einsum("pfc,pfc->pf", diff, diff)).T  # (Fr, P)
        radius = geom.radius[crow].T
        ok = dist <= radius
        near = np.flatnonzero(ok.any(axis=0))
        if len(near) == 0:
            return ok, dist
        if len(near) < len(cidx):  # the remaining gates only on candidates within some radius
            sub_ok, sub_cost = self._gate_near(free, geom, cidx[near], crow[near], cpos[near], ok[:, near],
                                               dist[:, near] / radius[:, near])
            ok[:] = False
            ok[:, near] = sub_ok
            cost = np.full(ok.shape, np.inf)
            cost[:, near] = sub_cost
            return ok, cost
        return self._gate_near(free, geom, cidx, crow, cpos, ok, dist / radius)

    def _gate_near(self, free, geom: FrameGeometry, cidx, crow, cpos, ok, cost):
        """The structural gates of :meth:`_gate` on candidates already within radius of some trace."""
        stretch, tol = self.res.stretch, self.tol
        has_l, has_r, dl, dr = geom.has_l, geom.has_r, geom.dl, geom.dr
        dvl = cpos[:, None, :] - geom.pl[crow]
        to_l = np.sqrt(np.einsum("pfc,pfc->pf", dvl, dvl)).T
        dvr = cpos[:, None, :] - geom.pr[crow]
        to_r = np.sqrt(np.einsum("pfc,pfc->pf", dvr, dvr)).T
        ok &= ~has_l[:, None] | (to_l <= (dl * (1.0 + stretch) + tol)[:, None])
        ok &= ~has_r[:, None] | (to_r <= (dr * (1.0 + stretch) + tol)[:, None])
        adj_l, adj_r = geom.adj_l, geom.adj_r
        # relative rest-spacing error to the adjacent observed neighbours (_spacing_error)
        def spacing_err(to, d):
            return _spacing_error(to / d[:, None] - 1.0)

        err = np.where(adj_l[:, None], spacing_err(to_l, dl), 0.0)
        err += np.where(adj_r[:, None], spacing_err(to_r, dr), 0.0)
        # further observed neighbours: prefer a rope that is not folded back on itself (keeps the order)
        err += FOLD_WEIGHT * np.where((has_l & ~adj_l)[:, None], np.maximum(0.0, 1.0 - to_l / dl[:, None]), 0.0)
        err += FOLD_WEIGHT * np.where((has_r & ~adj_r)[:, None], np.maximum(0.0, 1.0 - to_r / dr[:, None]), 0.0)
        # a tracklet seen together with the trace's last point is another marker, unless (offline, where
        # a wrong claim is undone when it breaks the spacing) that point was a short fragment (a ghost,
        # or a marker seen for a moment) and the tracklet began after it, while the trace rode it (the
        # trace never had the choice): then the trace's sight before the short fragment counts
        tl = self.tl
        ct = tl.point_tracklet[cidx]
        lk = geom.lk

        def seen_at(frames):  # (Fr, P): candidate tracklet exists at each trace's frame
            return (tl.first[ct][None, :] <= frames[:, None]) & (frames[:, None] <= tl.last[ct][None, :])

        other = seen_at(lk)
        ok &= ~other
        for i, j in enumerate(free.tolist()):
            if self.banned[j]:
                ok[i] &= ~np.isin(ct, np.fromiter(self.banned[j], dtype=np.int64))
        return ok, cost + err

    def _pull_back(self, pred, geom: FrameGeometry, rows):
        """Invented positions: predictions pulled within reach (rest spacing·(1+stretch)) of the
        nearest riding neighbours, onto one ball then the other. pred (n, Fr, 3) -> same shape."""
        p = pred
        for has, anchor, d in ((geom.has_l, geom.pl[rows], geom.dl), (geom.has_r, geom.pr[rows], geom.dr)):
            if not has.any():
                continue
            v = p - anchor
            nrm = np.sqrt(np.einsum("nfc,nfc->nf", v, v))
            reach = (d * (1.0 + self.res.stretch))[None, :]
            over = has[None, :] & (nrm > reach)
            if over.any():
                scale = np.where(over, reach / np.where(nrm > 0, nrm, 1.0), 1.0)
                p = np.where(over[:, :, None], anchor + v * scale[:, :, None], p)
        return p

    def _into_both_reaches(self, pred, pl, pr, dl, dr):
        """pred (n, m, 3) of traces with riding neighbours on both sides at pl, pr (n, m, 3), arc distances
        dl, dr (m,): the nearest points within reach of both (the lens where the two balls of radius
        spacing·(1+stretch) meet; where they do not meet, the point between the two at the arc's share)."""
        ra, rb = (dl * (1.0 + self.res.stretch))[None, :], (dr * (1.0 + self.res.stretch))[None, :]

        def onto_ball(x, c, r):
            v = x - c
            n = np.sqrt(np.einsum("nmc,nmc->nm", v, v))
            return np.where((n > r)[..., None], c + v * (r / np.maximum(n, 1e-12))[..., None], x)

        def inside(x, c, r):
            v = x - c
            return np.einsum("nmc,nmc->nm", v, v) <= (r * r) * (1.0 + 1e-9)

        pa = onto_ball(pred, pl, ra)
        in_b = inside(pa, pr, rb)
        if in_b.all():  # the usual case: the nearest point of the left ball is within the right one's reach
            return pa
        pb = onto_ball(pred, pr, rb)
        ab = pr - pl
        dist = np.sqrt(np.einsum("nmc,nmc->nm", ab, ab))
        u = ab / np.maximum(dist, 1e-12)[..., None]
        # the circle where the spheres meet: centre c on the axis, radius rho, in the plane normal to u
        t = (dist * dist + ra * ra - rb * rb) / (2.0 * np.maximum(dist, 1e-12))
        c = pl + u * t[..., None]
        rho = np.sqrt(np.maximum(ra * ra - t * t, 0.0))
        w = pred - c
        w = w - u * np.einsum("nmc,nmc->nm", w, u)[..., None]
        wn = np.sqrt(np.einsum("nmc,nmc->nm", w, w))
        on_circle = c + w * (rho / np.maximum(wn, 1e-12))[..., None]
        between = pl + u * (dist * ra / (ra + rb))[..., None]  # the balls do not meet
        out = np.where((dist > ra + rb)[..., None], between, on_circle)
        out = np.where(inside(pb, pl, ra)[..., None], pb, out)
        return np.where(in_b[..., None], pa, out)


def _spacing_error(rel):
    """A chord's error from its rest spacing, given its relative length minus 1 (any shape): stretch counts
    fully, a shorter chord (the rope bends between two markers) only by COMPRESSION_WEIGHT."""
    return np.where(rel > 0, rel, -COMPRESSION_WEIGHT * rel)


def track_default(session, tracklets, init, res, arrays: RopeArrays, k0: int, progress=None):
    """The default online method: one causal pass forward from the init frame, filling `arrays` (the
    frames before the init frame hold its positions, invented)."""
    pas = DefaultPass(session, tracklets, init, res, arrays, progress, (0.0, 0.7))
    pas.run(k0, +1, session.n_frames)
    arrays.hold_outside(k0, session.n_frames - 1)

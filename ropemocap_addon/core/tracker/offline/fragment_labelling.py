"""The default offline association: whole fragments labelled, the surest first, so that the rope stays a rope.

The capture's fragments (tracklets, :mod:`..tracklets`) are the unit of decision: a fragment is one
marker for its whole life, so it goes to one rope trace, or to none, as a whole.

The labelling grows from the user's selection (each selected point's fragment is its trace's) by
taking, again and again, the cheapest admissible (fragment, trace) pairing next to what is labelled,
in time or along the rope (:class:`FragmentLabeller`). For trace j and fragment t:

* **the rope's prediction** of j at each of t's frames (:meth:`FragmentLabeller.predict`): each thing
  labelled that bears on j gives a position and the farthest the marker can be from it, fused by
  precision -- the labelled traces on both sides (the marker lies in the ellipsoid the rope between
  them allows), two labelled traces in a row on one side (the thesis's N_j continued along the rope),
  and j's own samples before and after t (its last velocity blended with its neighbours' displacement,
  thesis eq. 3.6, within the marker noise + ½·a_max·gap² its own motion allows);
* **admissible** when j holds nothing else in t's frames, t keeps within the rope's reach of every
  labelled trace (a chord is never longer than the rope between two markers), the prediction tells
  j's marker from its neighbours' somewhere in t's life (its scale under DECISIVE of the spacing), and
  t is there (within GATE scales on average over those frames);
* **cost**: that mean distance in scales, plus SHORT_COST over the number of frames that decided.

Cheapest first means a fragment that the rope pins down is placed before one it barely constrains,
and a body marker or a ghost beside the rope has to fit between the rope's own fragments placed around
it. A pairing whose cost rose since it was queued (something was labelled next to it) is queued again
at its new cost. A fragment that is cheaper than the one labelled fragment in its way takes its place
(that one is let go and may go elsewhere; never a selected fragment, never the same pairing twice).

Where the growth stops because most of the rope is unlabelled for a while (hidden at once, or moved farther
than its own motion can tell), the rope is picked up again as a chain at one frame
(:meth:`FragmentLabeller.reacquire`), and the growth goes on from there. See docs/tracker.md.
"""

from __future__ import annotations

import bisect
import heapq

import numpy as np

from ..params import ROPE_ACCEL_MAX, ROPE_SPEED_MAX
from ..state import RopeArrays

#: share of a fragment's frames that may break the rope's reach (merges, noise); none below 1 / this
VIOLATION_SHARE = 0.02
#: how far the rope bends: the farthest a marker is from the straight continuation of the two labelled
#: markers beside it, per unit of arc out to it (0.5: about 30°)
BEND = 0.5
#: the rope's prediction of a trace tells its marker from its neighbours' where its scale (a bound, about
#: twice the typical miss) is below this share of the spacing to them
DECISIVE = 1.0
#: a fragment farther than this many scales from the prediction (mean over its decisive frames) is not
#: the trace's marker
GATE = 1.5
#: cost of thin evidence: SHORT_COST / the pairing's decisive frames
SHORT_COST = 1.0
#: a longer fragment is judged on this many of its frames, spread over its life (first and last included)
EVIDENCE_FRAMES = 48
#: a fragment takes a labelled one's place when its cost is lower by this much
DISPLACE_MARGIN = 0.1
#: at most this many labelled fragments are let go for one that is cheaper than each of them
MAX_DISPLACED = 3
#: fragments this far (in seconds) before or after a labelled one are proposed as its continuation, and a
#: trace's own samples this far away still bear on where it is
PROPOSE_SECONDS = 0.5
#: traces that fit one word of FragmentLabeller.held_bits: its highest bit is found through float64, exact below 2**53
MAX_BIT_TRACES = 53
#: where the whole rope was lost, it is picked up again as a chain at most this many times
MAX_REACQUIRED = 50
#: a chain picked up again may pass over at most this many traces in a row hidden at its frame
REACQUIRE_SKIP = 2
#: frames of one stretch looked at for the chain per attempt (the next attempt goes on from there)
REACQUIRE_TRIES = 64


def _sides_of_held(held: np.ndarray, j):
    """FragmentLabeller._sides from (n, R) bool `held` (which traces are labelled at each frame) and the trace
    j, one for all frames or (n,) one a frame."""
    n_traces = held.shape[1]
    ar = np.arange(n_traces)
    j = np.asarray(j).reshape(-1, 1)
    below = np.where(held & (ar[None, :] < j), ar[None, :], -1)
    l1 = below.max(axis=1)
    l2 = np.where(ar[None, :] < l1[:, None], below, -1).max(axis=1)
    above = np.where(held & (ar[None, :] > j), ar[None, :], n_traces)
    r1 = above.min(axis=1)
    r2 = np.where(ar[None, :] > r1[:, None], above, n_traces).min(axis=1)
    r1 = np.where(r1 < n_traces, r1, -1)
    r2 = np.where(r2 < n_traces, r2, -1)
    return l1, l2, r1, r2


def _median(values: np.ndarray) -> float:
    """np.median of a 1-D float array without NaN, by one partition (np.median's own general path
    costs more than the partition on the few dozen values a pairing is judged on)."""
    half = len(values) // 2
    if len(values) % 2:
        return np.partition(values, half)[half]
    part = np.partition(values, [half - 1, half])
    return (part[half - 1] + part[half]) / 2.0


def _highest_bit(words: np.ndarray) -> np.ndarray:
    """(n,) int64 the index of each word's highest set bit, -1 for 0 (words below 2**53, exact in float64:
    the biased exponent of a float64 in [2**k, 2**(k + 1)) is k + 1023, of 0.0 it is 0)."""
    return np.maximum((words.astype(np.float64).view(np.int64) >> 52) - 1023, -1)


def _lowest_bit(words: np.ndarray) -> np.ndarray:
    """(n,) int64 the index of each word's lowest set bit, -1 for 0."""
    return _highest_bit(words & -words)


class FragmentLabeller:
    """Grows the rope's labelling of fragments from the selection. F frames, R traces, T fragments.

    occ (F, R) int32: the fragment each trace holds at each frame (-1 none); pos (F, R, 3) float64 its
    point (NaN where none); label (T,) int32: each fragment's trace (-1 none). Lengths in file units.
    """

    def __init__(self, points, offsets, tracklets, init_points, rest_spacing, res):
        self.points = points
        self.offsets = offsets
        self.tl = tracklets
        self.n_frames = len(offsets) - 1
        self.rest = np.asarray(rest_spacing, dtype=np.float64)
        self.arc = np.concatenate(([0.0], np.cumsum(self.rest)))  # (R,) arc length of each trace
        self.n_traces = len(init_points)
        # (R,) each trace's spacing to its nearer neighbour: what its prediction must resolve
        self.spacing = np.minimum(np.concatenate(([np.inf], self.rest)), np.concatenate((self.rest, [np.inf])))
        self.init_points = np.asarray(init_points, dtype=np.int64)
        self.occ = np.full((self.n_frames, self.n_traces), -1, dtype=np.int32)
        # (F,) int64 bit j set where trace j holds a fragment: occ >= 0 as one word a frame, so that the
        # nearest labelled traces beside one are found by bit arithmetic (:meth:`_sides`), not over (n, R)
        # (a rope of more traces than an int64 has bits keeps to the (n, R) search)
        self.held_bits = np.zeros(self.n_frames, dtype=np.int64) if self.n_traces <= MAX_BIT_TRACES else None
        self.pos = np.full((self.n_frames, self.n_traces, 3), np.nan)
        self.label = np.full(tracklets.n_tracklets, -1, dtype=np.int32)
        self.seed = np.zeros(tracklets.n_tracklets, dtype=bool)  # the selection's fragments: never let go
        self.displaced: set = set()  # (fragment, trace) pairings let go for a cheaper one: never again
        self.stretch = res.stretch
        self.tol = res.units(res.spacing_tol_m)
        self.noise = res.units(res.spacing_tol_m)  # the floor of every bound: a marker's width, merges
        self.gamma_max = max(self.noise, res.units(res.gamma_max_m))
        # (R, R) the rope's reach between two traces: no chord between their markers is longer
        self.reach = np.abs(self.arc[:, None] - self.arc[None, :]) * (1.0 + self.stretch) + self.tol
        self.accel = res.units(ROPE_ACCEL_MAX) / (res.fps * res.fps)  # file units per frame²
        self.speed = res.units(ROPE_SPEED_MAX) / res.fps  # file units per frame
        self.propose_frames = max(1, round(PROPOSE_SECONDS * res.fps))
        # each fragment's first and last frame and start in tl.order, as Python ints for the per-fragment loops
        self._first, self._last = tracklets.first.tolist(), tracklets.last.tolist()
        self._start = tracklets.start.tolist()
        # per trace, its labelled fragments' first and last frames, sorted by first
        self.firsts = [[] for _ in range(self.n_traces)]
        self.lasts = [[] for _ in range(self.n_traces)]
        self.heap: list = []
        self.counter = 0
        self.tried: set = set()  # frames where the rope was looked for as a chain (reacquire)
        self._picks: dict = {}  # fragment length -> the frames it is judged on
        self._evidence_cache: dict = {}  # fragment -> _evidence, while _keep_evidence
        self._keep_evidence = False
        #: (fragment, trace) pairings refused only for breaking the rope's reach to labelled traces: what the
        #: rope order is judged by afterwards (offline/order_evidence.py)
        self.reach_refused: set = set()

    # --- fragments held -------------------------------------------------------------------

    def path(self, t: int) -> np.ndarray:
        """(length, 3) float64 the points of fragment t, frame by frame."""
        tl = self.tl
        s = int(tl.start[t])
        return self.points[tl.order[s:s + int(tl.length[t])]].astype(np.float64)

    def take(self, t: int, j: int):
        """Trace j holds fragment t for its whole life."""
        f0, f1 = self._first[t], self._last[t]
        self.occ[f0:f1 + 1, j] = t
        if self.held_bits is not None:
            self.held_bits[f0:f1 + 1] |= np.int64(1) << j
        self.pos[f0:f1 + 1, j] = self.path(t)
        self.label[t] = j
        i = bisect.bisect(self.firsts[j], f0)
        self.firsts[j].insert(i, f0)
        self.lasts[j].insert(i, f1)

    def release(self, t: int):
        """Fragment t is no longer its trace's."""
        j = int(self.label[t])
        f0, f1 = self._first[t], self._last[t]
        self.occ[f0:f1 + 1, j] = -1
        if self.held_bits is not None:
            self.held_bits[f0:f1 + 1] &= ~(np.int64(1) << j)
        self.pos[f0:f1 + 1, j] = np.nan
        self.label[t] = -1
        i = self.firsts[j].index(f0)
        del self.firsts[j][i], self.lasts[j][i]

    # --- the rope's prediction of a trace -----------------------------------------------------

    def _sides(self, j, frames: np.ndarray):
        """Per frame of `frames` (n,), the two nearest labelled traces below j and the two above:
        (l1, l2, r1, r2), each (n,) int64, -1 where there is none. j: one trace, or (n,) one a frame."""
        if self.held_bits is None:
            return _sides_of_held(self.occ[frames] >= 0, j)
        bits = self.held_bits[frames]
        below = bits & ((np.int64(1) << j) - 1)
        l1 = _highest_bit(below)
        l2 = _highest_bit(below & ~np.left_shift(np.int64(1), np.maximum(l1, 0)))  # l1 < 0: below is 0
        above = bits & ~((np.int64(1) << (j + 1)) - 1)
        r1 = _lowest_bit(above)
        r2 = _lowest_bit(above & (above - 1))  # the lowest bit cleared
        return l1, l2, r1, r2

    def _own_motion(self, j: int, k_end: int, side: int):
        """Where trace j's own nearest labelled sample on `side` (-1 before, +1 after) of frame k_end
        puts it at k_end: (prediction (3,), bound) or None when there is none within PROPOSE_SECONDS.

        The bound is :meth:`own_extrapolation`'s. The prediction is the thesis's blend (eq. 3.6):
        α·(own velocity) + (1 − α)·(its adjacent neighbours' displacement), α = 1/gap."""
        got = self.own_extrapolation(j, k_end, side)
        if got is None:
            return None
        kb, own, bound, _moving = got
        gap = abs(k_end - kb)
        disp = [self.pos[k_end, n] - self.pos[kb, n] for n in (j - 1, j + 1)
                if 0 <= n < self.n_traces and self.occ[kb, n] >= 0 and self.occ[k_end, n] >= 0]
        alpha = 1.0 / max(gap, 1)
        struct = self.pos[kb, j] + sum(disp[1:], disp[0]) / len(disp) if disp else own  # (np.mean's sum, cheaper)
        return alpha * own + (1.0 - alpha) * struct, bound

    def own_extrapolation(self, j: int, k_end: int, side: int):
        """Trace j's own nearest labelled sample on `side` (-1 before, +1 after) of frame k_end, moved on to
        k_end by its own velocity alone: (its frame kb, position (3,), bound, whether its velocity was
        known) or None when there is none within PROPOSE_SECONDS. From the last sample and its velocity a
        marker strays at most marker noise + ½·a_max·gap² (with no velocity known: the sample itself,
        within noise + v_max·gap)."""
        kb = self._own_sample(j, k_end, side)
        if kb is None:
            return None
        gap = abs(k_end - kb)
        if gap > self.propose_frames:
            return None
        base = self.pos[kb, j]
        k_prev = kb + side  # the sample before kb, seen from kb looking away from the fragment
        if 0 <= k_prev < self.n_frames and self.occ[k_prev, j] >= 0:
            return kb, base + (base - self.pos[k_prev, j]) * gap, self.noise + 0.5 * self.accel * gap * gap, True
        return kb, base, self.noise + self.speed * gap, False

    def _own_sample(self, j: int, k: int, side: int):
        """Frame of trace j's nearest labelled sample before (side -1) or after (+1) frame k, or None."""
        if side < 0:
            i = bisect.bisect_left(self.firsts[j], k) - 1
            return self.lasts[j][i] if i >= 0 else None
        i = bisect.bisect_right(self.firsts[j], k)
        return self.firsts[j][i] if i < len(self.firsts[j]) else None

    def _between_own(self, j: int, frames: np.ndarray):
        """Offline, with trace j labelled on both sides of frames f0..f1 (within PROPOSE_SECONDS each):
        (mean (n, 3), bound (n,)), the straight line between the two samples, which a path with
        acceleration at most a_max leaves by at most ½·a_max·(k − kb)·(ka − k); else None."""
        f0, f1 = int(frames[0]), int(frames[-1])
        kb, ka = self._own_sample(j, f0, -1), self._own_sample(j, f1, 1)
        if kb is None or ka is None or f0 - kb > self.propose_frames or ka - f1 > self.propose_frames:
            return None
        k = frames
        w = ((k - kb) / (ka - kb))[:, None]
        mean = (1.0 - w) * self.pos[kb, j] + w * self.pos[ka, j]
        return mean, self.noise + 0.5 * self.accel * (k - kb) * (ka - k)

    def predict(self, traces: list, frames: np.ndarray, bounds: np.ndarray):
        """Where the rope puts trace j = traces[i] at frames[bounds[i]:bounds[i + 1]] (each increasing), from
        what is labelled, for several pairings at once: (mean (n, 3), scale (n,)), scale = inf where
        nothing bears on it. The sources that do not depend on where a fragment begins and ends are
        computed for all frames in one go.

        Each source gives a position and the farthest the marker can be from it, fused by precision
        (1 / scale²):
        * labelled traces l < j < r: the point at j's share f of the arc on the chord x_l → x_r; the
          marker lies in the ellipsoid the rope between them allows, within about sqrt(f(1 − f))·slack
          of that point (slack = sqrt(arc² − chord²): a taut span pins it, a slack one does not);
        * two labelled traces in a row on one side (the thesis's N_j, eq. 3.4-3.5): the nearer moved by
          the arc to j along the line from the farther; off by at most BEND per unit of that arc, plus the
          slack of the rope between the two (a fold there says nothing of the way on), in proportion;
        * at the first and last of `frames`, j's own samples before and after (:meth:`_own_motion`), and
          over all frames the line between them where there are both (:meth:`_between_own`).
        """
        n = len(frames)
        rows = frames
        j = np.repeat(np.asarray(traces, dtype=np.int64), np.diff(bounds))  # (n,) the trace at each row
        l1, l2, r1, r2 = self._sides(j, frames)
        arc, pos = self.arc, self.pos
        prec = np.zeros(n)
        acc = np.zeros((n, 3))

        def add(mask, mean, scale, sl=slice(None)):
            w = np.where(mask, 1.0 / np.maximum(scale, 1e-9) ** 2, 0.0)
            acc[sl] += np.where(mask[:, None], mean, 0.0) * w[:, None]
            prec[sl] += w

        xl1, xl2 = pos[rows, np.maximum(l1, 0)], pos[rows, np.maximum(l2, 0)]
        xr1, xr2 = pos[rows, np.maximum(r1, 0)], pos[rows, np.maximum(r2, 0)]
        both = (l1 >= 0) & (r1 >= 0)
        if both.any():
            a_l, a_r = arc[np.maximum(l1, 0)], arc[np.maximum(r1, 0)]
            span = a_r - a_l
            f = np.where(both, (arc[j] - a_l) / np.where(span > 0, span, 1.0), 0.5)
            chord_v = xr1 - xl1
            chord = np.sqrt(np.sum(chord_v ** 2, axis=1))
            slack = np.sqrt(np.maximum(span ** 2 - chord ** 2, 0.0))
            add(both, xl1 + f[:, None] * chord_v, self.noise + slack * np.sqrt(np.clip(f * (1.0 - f), 0, None)))
        for s1, s2, x1, x2 in ((l1, l2, xl1, xl2), (r1, r2, xr1, xr2)):
            d = x1 - x2
            nd = np.sqrt(np.sum(d * d, axis=1))
            one = (s1 >= 0) & (s2 >= 0) & (nd > 0)
            if not one.any():
                continue
            out = np.abs(arc[j] - arc[np.maximum(s1, 0)])
            back = np.abs(arc[np.maximum(s1, 0)] - arc[np.maximum(s2, 0)])
            mean = x1 + d * (out / np.where(nd > 0, nd, 1.0))[:, None]
            # the line from the farther one only points the way where the rope between the two is straight:
            # its slack there (as for the bracket) widens the bound in proportion
            slack_back = np.sqrt(np.maximum(back ** 2 - nd ** 2, 0.0))
            add(one, mean, self.noise + BEND * out + slack_back * out / np.where(back > 0, back, 1.0))
        for jj, a, b in zip(traces, bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
            between = self._between_own(jj, frames[a:b])
            if between is not None:
                add(np.ones(b - a, dtype=bool), *between, sl=slice(a, b))
            for side, k in ((-1, a), (1, b - 1)):
                own = self._own_motion(jj, int(frames[k]), side)
                if own is not None:  # add() at the one frame k
                    bound = max(own[1], 1e-9)
                    w = 1.0 / (bound * bound)
                    acc[k] += own[0] * w
                    prec[k] += w
        known = prec > 0
        mean = np.divide(acc, prec[:, None], out=np.full((n, 3), np.nan), where=known[:, None])
        scale = np.divide(1.0, np.sqrt(prec), out=np.full(n, np.inf), where=known)
        return mean, scale

    # --- the cost of a pairing ------------------------------------------------------------

    def evidence(self, t: int):
        """Fragment t's points x (n, 3) at its evidence frames (n,), which traces are labelled there (n, R)
        and its chords to them (n, R), NaN where none. Kept while :meth:`propose` weighs t for several
        traces (nothing is labelled meanwhile)."""
        return self.evidence_many([t])[0]

    def evidence_many(self, fragments: list) -> list:
        """[:meth:`evidence` (t) for t in fragments], those not kept computed together."""
        cache = self._evidence_cache if self._keep_evidence else {}
        missing = list(dict.fromkeys(t for t in fragments if t not in cache))
        if missing:
            first, last, start = self._first, self._last, self._start
            picks = [self._evidence_frames(last[t] - first[t] + 1) for t in missing]
            bounds = np.concatenate(([0], np.cumsum([len(p) for p in picks])))
            frames = np.concatenate([first[t] + p for t, p in zip(missing, picks, strict=True)])
            index = np.concatenate([start[t] + p for t, p in zip(missing, picks, strict=True)])
            x = self.points[self.tl.order[index]].astype(np.float64)
            held_all = self.occ[frames] >= 0
            d = self.pos[frames] - x[:, None, :]  # (n, R, 3)
            chord = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)  # (np.sum's order, without its cost)
            for t, a, b in zip(missing, bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
                cache[t] = (x[a:b], frames[a:b], held_all[a:b], chord[a:b])
        return [cache[t] for t in fragments]

    def _evidence_frames(self, n: int) -> np.ndarray:
        """The frames (offsets into a fragment of n frames) it is judged on: all, or EVIDENCE_FRAMES spread
        over its life, first and last included (a fragment is one marker: a sample speaks for all of it)."""
        pick = self._picks.get(n)
        if pick is None:
            pick = np.arange(n)
            if n > EVIDENCE_FRAMES:
                pick = np.unique(np.linspace(0, n - 1, EVIDENCE_FRAMES).round().astype(np.int64))
            self._picks[n] = pick
        return pick

    def cost(self, t: int, j: int) -> float | None:
        """The cost of trace j taking fragment t, or None when the pairing is not admissible."""
        return self.evaluate(t, j)[0]

    def evaluate(self, t: int, j: int):
        """(cost or None, obstacles): trace j taking fragment t as things stand; when it is not admissible
        only because of labelled fragments in its way (holding trace j in t's frames, or out of the rope's
        reach of t), the set of those (else an empty set)."""
        return self.evaluate_many([(t, j)])[0]

    def evaluate_many(self, pairs: list) -> list:
        """[:meth:`evaluate` (t, j) for (t, j) in pairs] as things stand (nothing is labelled meanwhile), in
        one rope prediction over all their frames."""
        if not pairs:
            return []
        fragments = [t for t, _j in pairs]
        traces = np.array([j for _t, j in pairs], dtype=np.int64)
        evidence = self.evidence_many(fragments)
        lengths = np.array([len(e[0]) for e in evidence])
        bounds = np.concatenate(([0], np.cumsum(lengths)))
        row_trace = np.repeat(traces, lengths)  # (n,)
        held_all = np.concatenate([e[2] for e in evidence])
        chord = np.concatenate([e[3] for e in evidence])
        viol = held_all & (chord > self.reach[row_trace])  # (a NaN chord, where none is held, compares False)
        broken = np.add.reduceat(viol.any(axis=1).astype(np.int64), bounds[:-1])  # frames breaking the reach
        viol_other = viol & (np.arange(self.n_traces)[None, :] != row_trace[:, None])  # ... not by j's own
        broken_other = np.add.reduceat(viol_other.any(axis=1).astype(np.int64), bounds[:-1])
        results: list = [None] * len(pairs)
        judged = []  # the pairings that keep within the rope's reach: judged on the rope's prediction
        first, last = self._first, self._last
        for i, (t, j), n, n_broken, n_broken_other in zip(
                range(len(pairs)), pairs, lengths.tolist(), broken.tolist(), broken_other.tolist(), strict=True):
            allowed = int(VIOLATION_SHARE * n)
            in_way = self.held_on(j, first[t], last[t])
            if in_way:
                # in the way on trace j itself: worth letting go only if t keeps the reach of the others
                results[i] = (None, set()) if n_broken_other > allowed else (None, set(in_way))
            elif n_broken > allowed:
                self.reach_refused.add((t, j))
                fr, tr = np.nonzero(viol[bounds[i]:bounds[i + 1]])
                results[i] = (None, set(self.occ[evidence[i][1][fr], tr].tolist()))
            else:
                judged.append(i)
        if not judged:
            return results
        frames = np.concatenate([evidence[i][1] for i in judged])
        x = np.concatenate([evidence[i][0] for i in judged])
        seg = np.concatenate(([0], np.cumsum(lengths[judged])))
        mean, scale = self.predict(traces[judged].tolist(), frames, seg)
        decisive = scale < DECISIVE * self.spacing[np.repeat(traces[judged], lengths[judged])]
        miss = np.sqrt(np.sum((x - mean) ** 2, axis=1)) / scale
        for i, a, b in zip(judged, seg[:-1].tolist(), seg[1:].tolist(), strict=True):
            dec = decisive[a:b]
            n_dec = np.count_nonzero(dec)
            if not n_dec:
                results[i] = (None, set())
                continue
            fit = float(_median(miss[a:b][dec]))  # where the rope decides, t is there in most frames
            results[i] = (None, set()) if fit > GATE else (fit + SHORT_COST / n_dec, set())
        return results

    def held_on(self, j: int, f0: int, f1: int) -> list:
        """The fragments trace j holds in frames f0..f1 (its labelled fragments never overlap in time, so
        their lasts are in the order of their firsts)."""
        firsts, lasts = self.firsts[j], self.lasts[j]
        i = bisect.bisect_right(firsts, f1) - 1
        held = []
        while i >= 0 and lasts[i] >= f0:
            held.append(int(self.occ[firsts[i], j]))
            i -= 1
        return held

    def displacing_cost(self, t: int, j: int, obstacles: tuple) -> float | None:
        """The cost of trace j taking fragment t once `obstacles` (labelled fragments) are let go, when that
        is lower by DISPLACE_MARGIN than each obstacle's own cost without t (each would have come after t,
        had t been seen first); else None."""
        return self.displacing_costs(obstacles, [(t, j)])[0]

    def displacing_costs(self, obstacles: tuple, pairs: list) -> list:
        """[:meth:`displacing_cost` (t, j, obstacles) for (t, j) in pairs], the obstacles let go once for all."""
        was = [(o, int(self.label[o])) for o in obstacles]
        keep, self._keep_evidence = self._keep_evidence, False  # what is labelled changes meanwhile
        for o, _ in was:
            self.release(o)
        try:
            mine = [c for c, _obstacles in self.evaluate_many(pairs)]
            theirs = [self.cost(o, jo) for o, jo in was] if any(c is not None for c in mine) else []
        finally:
            for o, jo in was:
                self.take(o, jo)
            self._keep_evidence = keep
        return [None if c is None or any(o is not None and c > o - DISPLACE_MARGIN for o in theirs) else c
                for c in mine]

    # --- growing ------------------------------------------------------------------------

    def _push(self, c: float, t: int, j: int, obstacles: tuple = ()):
        self.counter += 1
        heapq.heappush(self.heap, (c, self.counter, t, j, obstacles))

    def _consider(self, t: int, j: int):
        """Queue trace j taking fragment t: as things stand, or in place of the one labelled fragment in
        its way when that is the cheaper labelling."""
        self._consider_all([(t, j)])

    def _consider_all(self, pairs: list):
        """:meth:`_consider` each of `pairs` in turn. Considering one leaves the labelling as it was (a
        displacing cost lets go and takes back), so they are judged together: all in one rope prediction,
        those in the way of the same labelled fragments with them let go once."""
        evaluated = self.evaluate_many(pairs)
        displacing: dict = {}  # obstacles -> indices into pairs
        for i, ((t, j), (c, obstacles)) in enumerate(zip(pairs, evaluated, strict=True)):
            if c is None and 0 < len(obstacles) <= MAX_DISPLACED and (t, j) not in self.displaced:
                obstacles = tuple(sorted(obstacles))
                if not self.seed[list(obstacles)].any():
                    displacing.setdefault(obstacles, []).append(i)
        instead: dict = {}  # index into pairs -> (displacing cost, obstacles)
        for obstacles, which in displacing.items():
            costs = self.displacing_costs(obstacles, [pairs[i] for i in which])
            instead.update((i, (c, obstacles)) for i, c in zip(which, costs, strict=True) if c is not None)
        for i, ((t, j), (c, _obstacles)) in enumerate(zip(pairs, evaluated, strict=True)):
            if c is not None:
                self._push(c, t, j)
            elif i in instead:
                self._push(instead[i][0], t, j, instead[i][1])

    def propose(self, t: int, j: int):
        """Queue the pairings that fragment t on trace j bears on: unlabelled fragments alive within
        PROPOSE_SECONDS of it and near it, for traces j-2 .. j+2."""
        tl = self.tl
        f0, f1 = int(tl.first[t]), int(tl.last[t])
        lo, hi = max(0, f0 - self.propose_frames), min(self.n_frames - 1, f1 + self.propose_frames)
        alive = np.zeros(tl.n_tracklets, dtype=bool)  # (the fragments seen then, sorted: np.unique costs a sort)
        alive[tl.point_tracklet[self.offsets[lo]:self.offsets[hi + 1]]] = True
        cand = np.flatnonzero(alive & (self.label < 0))
        if len(cand) == 0:
            return
        # near: where the two overlap in time, within two spacings' reach at their first common frame;
        # else, the time between them bridged within gamma_max and that reach
        c0 = np.maximum(tl.first[cand], f0)
        c1 = np.minimum(tl.last[cand], f1)
        overlap = c0 <= c1
        later = tl.first[cand] > f1
        k_u = np.where(overlap, c0, np.where(later, tl.first[cand], tl.last[cand]))
        k_t = np.where(overlap, c0, np.where(later, f1, f0))
        p_u = self.points[tl.order[tl.start[cand] + k_u - tl.first[cand]]].astype(np.float64)
        p_t = self.path(t)[k_t - f0]  # from the fragment: t may just have been let go
        d = np.sqrt(np.sum((p_u - p_t) ** 2, axis=1))
        # its continuation on trace j: a fragment that begins (ends) within PROPOSE_SECONDS after (before) it
        follows = (later & (tl.first[cand] - f1 <= self.propose_frames)) | (
            (tl.last[cand] < f0) & (f0 - tl.last[cand] <= self.propose_frames))
        pairs = []
        for jj in range(max(0, j - 2), min(self.n_traces, j + 3)):
            if jj == j:  # bridged within what the marker can move
                near = follows & (d <= self.gamma_max)
            else:  # beside it: within the rope's reach of it (those not beside it have nearer neighbours)
                near = overlap & (d <= self.reach[j, jj])
            pairs += [(u, jj) for u in cand[near].tolist()]
        self._keep_evidence = True
        try:
            self._consider_all(pairs)
        finally:
            self._keep_evidence = False
            self._evidence_cache.clear()

    def run(self, progress=None):
        """Label from the selection outward until no admissible pairing is left; where the whole rope was
        lost (nothing labelled), pick it up again as a chain (:meth:`reacquire`) and grow from there."""
        seeds = self.seed_selection()
        for j, t in enumerate(seeds.tolist()):
            self.propose(t, j)
        self.run_queue(progress)
        for _ in range(MAX_REACQUIRED):
            if not self.reacquire():
                break
            self.run_queue(progress)

    # --- picking the rope up again ------------------------------------------------------------

    def reacquire(self) -> bool:
        """Where most traces are unlabelled for a while (the rope hidden, or moved farther than its own
        motion can tell), label at one frame the unlabelled fragments that are the rope *as a chain*
        (with the traces still labelled there as they are):
        the assignment of traces to fragments seen there that keeps every two of them within the rope's
        reach over the time they are seen together (:meth:`_chain_at`), near where each trace was last
        labelled as far as its speed allows. A fragment alone is not decisive there; the whole chain is.
        Returns whether anything was labelled."""
        lost = (self.occ >= 0).sum(axis=1) < self.n_traces / 2  # (F,) most of the rope unlabelled
        edges = np.flatnonzero(np.diff(np.concatenate(([0], lost.view(np.int8), [0]))))
        for a, b in zip(edges[::2].tolist(), (edges[1::2] - 1).tolist(), strict=True):
            if b - a + 1 < self.propose_frames:
                continue
            # look from the side where the rope was labelled, so its last positions are near
            step = max(1, self.propose_frames // 8)
            frames = range(a, b + 1, step) if a > 0 or b == self.n_frames - 1 else range(b, a - 1, -step)
            tries = 0
            for k in frames:
                if tries >= REACQUIRE_TRIES:
                    break
                if k in self.tried:
                    continue
                tries += 1
                self.tried.add(k)
                chain = self._chain_at(k)
                if chain is not None:
                    for j, u in chain:
                        self.take(u, j)
                    for j, u in chain:
                        self.propose(u, j)
                    return True
        return False

    def _chain_at(self, k: int):
        """[(trace, fragment)] for the rope's chain among the unlabelled fragments seen at frame k, or None.

        Dynamic programming along the traces: trace j on fragment p, then trace j+d (d - 1 traces hidden at
        k, at most REACQUIRE_SKIP) on fragment q, where the longest distance between p and q over the
        frames they are seen together (within PROPOSE_SECONDS of k) is within the rope's reach between
        them, and each fragment within the distance its trace can have moved since it was last labelled.
        Cost: a hidden trace costs 1, a span (1 - chord / rope)², a fragment its distance from where its
        trace was last labelled over the distance the trace can have moved since (at most 1); so a chain
        through all the traces beats a shorter one, a taut one a bent one, and of a chain's two
        directions the one that keeps its ends nearer where they were. Taken only when at most a quarter of the traces
        are missing and every two fragments of the chain keep within reach."""
        tl = self.tl
        lo, hi = self.offsets[k], self.offsets[k + 1]
        cand = np.unique(tl.point_tracklet[lo:hi])
        cand = cand[(self.label[cand] < 0) & (tl.length[cand] >= 3)]
        held = self.occ[k]
        cand = np.concatenate((cand, held[held >= 0])).astype(np.int64)  # the labelled ones stay theirs
        R, n = self.n_traces, len(cand)
        if n < max(3, R - R // 4):
            return None
        # (n, m, 3) the fragments' points at up to 32 frames around k, NaN where one is not seen
        w = self.propose_frames
        fr = np.unique(np.linspace(max(0, k - w), min(self.n_frames - 1, k + w), 32).round().astype(np.int64))
        pts = tl.positions(self.points, cand, fr).transpose(1, 0, 2)
        d = np.sqrt(((pts[:, None] - pts[None, :]) ** 2).sum(axis=3))  # (n, n, m)
        longest = np.max(np.where(np.isnan(d), -np.inf, d), axis=2)  # (n, n); k itself is common
        at_k = pts[np.arange(n), np.searchsorted(fr, k)]  # (n, 3)
        # where each trace can be at k: within its speed of where it was last labelled
        moved = np.zeros((R, n))  # how far each candidate is from trace j's last labelled place, in reaches
        for j in range(R):
            for side in (-1, 1):
                kb = self._own_sample(j, k, side)
                if kb is not None:
                    reach = self.noise + self.speed * abs(k - kb)
                    moved[j] = np.maximum(moved[j], np.sqrt(((at_k - self.pos[kb, j]) ** 2).sum(axis=1)) / reach)
        near = moved <= 1.0
        labelled = self.label[cand]  # (n,) -1 for the unlabelled
        near &= (labelled[None, :] < 0) | (labelled[None, :] == np.arange(R)[:, None])
        for j in np.flatnonzero(held >= 0).tolist():
            near[j] = labelled == j
        chain = self._best_chain(longest, np.where(near, moved, np.inf))
        if chain is None or len(chain) < max(3, R - R // 4) or len({p for _, p in chain}) < len(chain):
            return None
        js = np.array([c[0] for c in chain])
        ps = np.array([c[1] for c in chain])
        if (longest[np.ix_(ps, ps)] > self.reach[np.ix_(js, js)]).any():
            return None
        out = [(int(j), int(cand[p])) for j, p in chain if labelled[p] < 0]
        if not out:
            return None
        if any(self.held_on(j, self._first[u], self._last[u]) for j, u in out):
            return None
        return out

    def _best_chain(self, longest: np.ndarray, moved: np.ndarray):
        """[(trace, candidate)] the cheapest chain (see :meth:`_chain_at`) over candidates with (n, n)
        `longest` chords and (R, n) `moved` (the cost of trace j on each, inf where it cannot be), or
        None. The state is a trace's candidate and the one before it in the chain, so a chain never
        steps straight back to the point it came from."""
        R, n = moved.shape
        near = np.isfinite(moved)
        inf = np.inf
        start = n  # the 'point before' of a chain's first trace
        cost = np.full((R, n + 1, n), inf)  # cost[j, a, b]: trace j on b, the chain's point before it a
        back = np.full((R, n + 1, n, 2), -1, dtype=np.int64)  # (trace, point) before a on the best chain
        cost[:, start, :] = np.arange(R)[:, None] * 1.0 + moved  # the traces before j missing
        cols = np.arange(n)
        for j in range(1, R):
            for dj in range(1, min(REACQUIRE_SKIP + 1, j) + 1):
                i = j - dj
                span = self.arc[j] - self.arc[i]
                ok = (longest <= self.reach[i, j]) & near[j][None, :]
                np.fill_diagonal(ok, False)
                step = np.where(ok, (1.0 - np.clip(longest / span, 0.0, 1.0)) ** 2 + (dj - 1), inf)  # (b, c)
                # per b, the best and second best a (so that c == a can take the second)
                ci = cost[i]  # (n + 1, n): a, b
                order = np.argsort(ci, axis=0)[:2]  # (2, n)
                m1, m2 = ci[order[0], cols], ci[order[1], cols]
                pick = np.where(order[0][:, None] == cols[None, :], 1, 0)  # (b, c): take the second best a
                best_a = np.where(pick == 1, order[1][:, None], order[0][:, None])
                val = np.where(pick == 1, m2[:, None], m1[:, None]) + step + moved[j][None, :]  # (b, c)
                better = val < cost[j, :n, :]
                cost[j, :n, :] = np.where(better, val, cost[j, :n, :])
                bb, cc = np.nonzero(better)
                back[j, bb, cc, 0] = i
                back[j, bb, cc, 1] = best_a[bb, cc]
        final = cost + (R - 1 - np.arange(R))[:, None, None]
        j, a, b = np.unravel_index(int(np.argmin(final)), final.shape)
        if not np.isfinite(final[j, a, b]) or final[j, a, b] > R // 4 + 1.0:
            return None
        chain = [(int(j), int(b))]
        while a != start:
            i, a_before = int(back[j, a, b, 0]), int(back[j, a, b, 1])
            j, a, b = i, a_before, a
            chain.append((int(j), int(b)))
        return chain[::-1]

    def seed_selection(self) -> np.ndarray:
        """Each selected point's fragment is its trace's, for good -> (R,) those fragments."""
        seeds = self.tl.point_tracklet[self.init_points].astype(np.int64)
        for j, t in enumerate(seeds.tolist()):
            self.take(t, j)
            self.seed[t] = True
        return seeds

    def run_queue(self, progress=None):
        """Take the queued pairings, cheapest first, until none is admissible. progress(share) is called
        now and then with a rough share done (pairings taken over fragments in the take)."""
        taken = 0
        while self.heap:
            c, _, t, j, obstacles = heapq.heappop(self.heap)
            if self.label[t] >= 0:
                continue
            if obstacles:
                if (self.label[list(obstacles)] < 0).any():  # some gone already: as things stand now
                    self._consider(t, j)
                    continue
                now = self.displacing_cost(t, j, obstacles)
            else:
                now = self.cost(t, j)
            if now is None:
                self._consider(t, j)  # something else may be in its way now
                continue
            if now > c + 1e-9:  # something labelled next to it since: queue it again at its new cost
                self._push(now, t, j, obstacles)
                continue
            was = [(o, int(self.label[o])) for o in obstacles]
            for o, jo in was:
                self.release(o)
                self.displaced.add((o, jo))
            self.take(t, j)
            for o, jo in was:
                self.propose(o, jo)  # it may be another trace's marker, and what it blocked is free
            self.propose(t, j)
            taken += 1
            if progress is not None and taken % 32 == 0:
                progress(min(1.0, taken / max(1, self.tl.n_tracklets)))

    def held_samples(self) -> int:
        """How many (frame, trace) samples the labelling holds: how much of the take it explains."""
        return int(np.count_nonzero(self.occ >= 0))

    def write(self, arrays: RopeArrays):
        """The labelling into `arrays`: held samples observed; the others invented, linearly interpolated
        along each trace in time (held at the take's ends) until gap repair re-estimates them."""
        tl = self.tl
        held = self.occ >= 0
        for j in range(self.n_traces):
            k = np.flatnonzero(held[:, j])
            t = self.occ[k, j]
            pidx = tl.order[tl.start[t] + k - tl.first[t]].astype(np.int64)
            arrays.observe_frames(k, j, pidx, self.points[pidx])
            miss = np.flatnonzero(~held[:, j])
            if len(miss) and len(k):
                for c in range(3):
                    arrays.pos[miss, j, c] = np.interp(miss, k, self.pos[k, j, c])
        return arrays


def label_fragments(session, tracklets, init_points, rest_spacing, res, arrays: RopeArrays, progress=None):
    """The default offline method: fill `arrays` with the fragment labelling grown from the selection."""
    lab = FragmentLabeller(session.points, session.offsets, tracklets, init_points, rest_spacing, res)
    lab.run(progress)
    lab.write(arrays)
    return lab

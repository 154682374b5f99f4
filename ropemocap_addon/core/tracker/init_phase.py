"""Thesis 3.4, generalised: follow the chosen markers through the init window,
drop unreliable traces, order the rest along the rope, record the rest spacing.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .assign import greedy_assign
from .chain import END_TIE_M, chain_order, chain_order_from_distances, orient_high_end_first
from .errors import TrackError
from .state import REST_PERCENTILE

MIN_MARKERS = 3


@dataclass
class InitResult:
    """What initialisation hands to the tracking methods. R = kept traces, W = window frames."""

    #: (R,) int64 indices into session.points of each trace's point at the init frame, rope order.
    init_points: np.ndarray
    #: (W, R) int64 window assignment (frame init+w), -1 = temporary marker; rope order.
    window_points: np.ndarray
    #: (W, R, 3) float64 trace positions in the window (temporary markers at the average position).
    window_positions: np.ndarray
    #: (R, 3) float64 average position of each trace over the window (file units).
    average: np.ndarray
    #: (R-1,) float64 rest spacing l_j between trace j and j+1 (file units).
    rest_spacing: np.ndarray
    notes: list = field(default_factory=list)
    #: (R, R) float64 the longest chord each two traces' fragments show (default methods; rope order), or None
    longest: np.ndarray | None = None

    def reordered(self, order: np.ndarray, metres_per_unit: float) -> InitResult:
        """The same selection with its traces in `order` (R,) (indices into this one's traces): the window
        and the rest spacing as :func:`init_from_selection` reads them for that order."""
        return _in_order(self.init_points, self.window_points, self.window_positions, self.longest,
                         list(self.notes), order, metres_per_unit)


def follow_average(session, init_points: np.ndarray, k0: int, window: int, gamma: float):
    """Follow markers through frames k0 .. k0+window-1 by their average position (thesis 3.4).

    In each frame a trace takes the unassigned point closest to its running
    average position if it is within `gamma` (file units); otherwise it gets a
    temporary marker at that average (which leaves the average unchanged).
    Returns ((W, R) point indices with -1 for temporary, (W, R, 3) positions).
    Choice: assignment is one-to-one (greedy by distance), the thesis does not say.
    """
    r = len(init_points)
    pts0 = session.points[init_points].astype(np.float64)
    sums = pts0.copy()
    n = np.ones(r)
    idx = np.full((window, r), -1, dtype=np.int64)
    pos = np.empty((window, r, 3))
    idx[0] = init_points
    pos[0] = pts0
    for w in range(1, window):
        k = k0 + w
        avg = sums / n[:, None]
        o0 = int(session.offsets[k])
        pts = session.frame_points(k).astype(np.float64)
        if len(pts):
            d = np.sqrt(((avg[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2))
            got = greedy_assign(np.where(d <= gamma, d, np.inf))
        else:
            got = np.full(r, -1)
        ok = got >= 0
        idx[w, ok] = o0 + got[ok]
        pos[w] = avg
        pos[w, ok] = pts[got[ok]]
        sums[ok] += pts[got[ok]]
        n[ok] += 1
    return idx, pos


def initialise(session, init_points: np.ndarray, k0: int, res, tracklets=None) -> InitResult:
    """Run the init phase for the points chosen at frame index `k0` (res: params.Resolved).

    Two generalisations of thesis 3.4, both for a rope that is slack at the init frame
    (part of it lying on the floor, say):

    * order: the chain order of the window averages, unless the markers' own fragments
      (`tracklets`) reach a frame within EXTENDED_SECONDS where the rope is more stretched out
      (longest shortest-path through the markers); the order is taken there, where markers lying
      in a heap at the init frame have separated.
    * trace 0: the higher end on the file's up axis; when the ends are within END_TIE_M (2 cm) of
      one height (a jump rope in two hands, a rope laid out on the floor), the end with the larger
      coordinate along the first horizontal file axis (see chain.orient_high_end_first).
    * rest spacing: markers are taped at a regular interval, so a segment whose init chord is
      shorter than the median chord is taken as bent, and gets the median (a chord is never
      longer than the rope between two markers, so longer ones are kept as measured).
    """
    frame_no = int(session.frame_numbers[k0])
    init_points = np.asarray(init_points, dtype=np.int64)
    gamma = res.units(res.gamma_m)
    idx, pos = follow_average(session, init_points, k0, res.init_window, gamma)
    temps = (idx < 0).sum(axis=0)
    keep = temps <= res.max_temp_markers
    notes = []
    if not np.all(keep):
        notes.append(f"init: dropped {int((~keep).sum())} of {len(keep)} selected markers with more than "
                     f"{res.max_temp_markers} temporary markers in the {res.init_window}-frame init window")
    if keep.sum() < MIN_MARKERS:
        raise TrackError(
            f"only {int(keep.sum())} of the {len(keep)} selected markers can be followed through the "
            f"{res.init_window} frames after init frame {frame_no} (a rope needs at least {MIN_MARKERS}): "
            f"pick a frame where the rope hangs still, or raise --max-temp-markers / --gamma")
    idx, pos, init_points = idx[:, keep], pos[:, keep], init_points[keep]
    average = pos.mean(axis=0)
    order = rope_order(session, tracklets, init_points, k0, res, average, notes)
    idx, pos, init_points, average = idx[:, order], pos[:, order], init_points[order], average[order]
    rest = _rest_from_window(idx, pos, average, notes, session.metres_per_unit, BENT_FRACTION)
    return InitResult(init_points, idx, pos, average, rest, notes)


def init_from_selection(session, init_points: np.ndarray, k0: int, res, tracklets) -> InitResult:
    """The default method's init: every selected point is a trace, whatever happens around the init frame.

    The user picked these points at frame k0, so each is a rope marker there: a marker hidden in the
    frames after it, or one already moving fast, has a gap or a motion, not a doubt about being rope.
    The window is the stretch of each point's own fragment within `res.init_window` frames of k0
    (temporary where the fragment has ended).

    Order and spacing come from one fact: a chord is never longer than the rope between its two
    markers. Two markers side by side on the rope are never seen farther apart than their spacing,
    while two that are only near each other at k0 (the arms of a folded or coiled rope) move apart as
    the rope moves. So the order is the path through the points with the least total *longest chord*
    their fragments show (:func:`longest_chords`; where the fragments show nothing but k0, that is the
    chain order of the points there). Each rest spacing is the chord in the init window, or the
    longest chord of its two markers where that is longer (both lower bounds: the tracking that follows
    measures it again, methods.RELABEL_PASSES). Trace 0 as in :func:`initialise`.
    """
    init_points = np.asarray(init_points, dtype=np.int64)
    pts0 = session.points[init_points].astype(np.float64)
    window = max(1, min(int(res.init_window), session.n_frames - k0))
    t = tracklets.point_tracklet[init_points].astype(np.int64)
    frames = k0 + np.arange(window)
    alive = frames[:, None] <= tracklets.last[t][None, :]  # (W, R): the fragment still runs
    idx = np.where(alive, tracklets.order[tracklets.start[t][None, :] + np.minimum(
        frames[:, None], tracklets.last[t][None, :]) - tracklets.first[t][None, :]], -1).astype(np.int64)
    pos = np.where(alive[:, :, None], session.points[np.maximum(idx, 0)].astype(np.float64), pts0[None])
    notes = []
    order, longest = order_from_motion(session, tracklets, init_points, k0)
    at_k0 = chain_order(pts0)
    if not (np.array_equal(order, at_k0) or np.array_equal(order, at_k0[::-1])):
        notes.append("init: rope order read from the markers' motion around the init frame (at the init "
                     "frame itself some markers of different parts of the rope are closer "
                     "than neighbours)")
    return _in_order(init_points, idx, pos, longest, notes, order, session.metres_per_unit)


def _in_order(init_points, window_points, window_positions, longest, notes, order, metres_per_unit) -> InitResult:
    """The default methods' InitResult of the selected points `init_points` (R,) with their init window
    (W, R) / (W, R, 3) (row 0 the init frame) and (R, R) longest chords, its traces in `order` (R,)."""
    idx, pos = window_points[:, order], window_positions[:, order]
    longest = longest[np.ix_(order, order)]
    # the chords as seen in the window (a marker taped off its even place gives a short chord that is no
    # bend, so none is raised to the median), or the longest chord where the fragments show more: both
    # are lower bounds of the rope between the two
    seen = _rest_from_window(idx, pos, pos[0], notes, metres_per_unit, bent_fraction=None)
    rest = np.maximum(seen, np.diagonal(longest, 1))
    # ... but no taping puts two markers closer than SURELY_BENT of the spacing: a chord shorter than that
    # was bent all along, and as the gate of the rope's reach it would refuse the marker once the rope
    # pulls out; the median spacing stands for it (the tracking lengthens it where it sees more)
    typical = float(np.median(rest)) if len(rest) else 0.0
    bent = rest < SURELY_BENT * typical
    notes = [n for n in notes if BENT_NOTE not in n]  # an order read again says it for itself
    if bent.any():
        rest = np.where(bent, typical, rest)
        notes.append(f"init: {int(bent.sum())} spacing(s) under {SURELY_BENT:.0%} of the median {BENT_NOTE} "
                     f"(taken as the median, {typical * metres_per_unit:.3f} m)")
    return InitResult(init_points[order], idx, pos, pos.mean(axis=0), rest, notes, longest)


#: how unevenly a rope is taped: each marker within this share of the spacing of its even place ...
TAPING_IRREGULARITY = 0.2
#: ... so no two neighbours are closer than this share of the spacing
SURELY_BENT = 1.0 - 2.0 * TAPING_IRREGULARITY
BENT_NOTE = "seen only bent"


def order_from_motion(session, tracklets, init_points: np.ndarray, k0: int):
    """((R,) order along the rope, trace 0 the higher end; (R, R) longest chords) of the points
    `init_points` (R,) selected at frame index k0: the path through them with the least total longest
    chord (:func:`longest_chords`)."""
    longest = longest_chords(session, tracklets, init_points, k0)
    pts0 = session.points[init_points].astype(np.float64)
    order = orient_high_end_first(chain_order_from_distances(longest), pts0, session.up_index,
                                  END_TIE_M / session.metres_per_unit)
    return order, longest


#: the longest chords are read at most at this many frames, spread over the fragments' lives
CHORD_FRAMES = 2048
#: a measured chord's REST_PERCENTILE-th percentile overshoots the true one by this many sigmas of its
#: noise (2.33: the normal distribution's 99th percentile)
NOISE_SIGMAS = 2.33


def longest_chords(session, tracklets, init_points: np.ndarray, k0: int) -> np.ndarray:
    """(R, R) float64, for each two of the selected points (R,), the longest distance between them that
    their fragments show where both are seen (at k0 they are; a fragment is one marker all its life),
    less the markers' noise: the REST_PERCENTILE-th percentile of the measured chords, less that
    percentile of the chord's noise (NOISE_SIGMAS of its sigma, read from how the chord jitters from
    one frame to the next). A measured chord is the true one plus noise, so its high percentile
    overshoots the rope by about that much where the rope is often taut, and a spacing too long loosens
    every bound built on it.
    Read at CHORD_FRAMES frames at most (in pairs of consecutive frames, for the jitter), spread over
    the fragments' lives, k0 among them."""
    t = tracklets.point_tracklet[init_points].astype(np.int64)
    lo, hi = int(tracklets.first[t].min()), int(tracklets.last[t].max())
    frames = np.arange(lo, hi + 1)
    if len(frames) > CHORD_FRAMES:
        starts = np.linspace(lo, hi - 1, CHORD_FRAMES // 2).round().astype(np.int64)
        frames = np.union1d(np.concatenate((starts, starts + 1)), [k0])
    pts = tracklets.positions(session.points, t, frames)  # (n, R, 3)
    d = np.sqrt(((pts[:, :, None, :] - pts[:, None, :, :]) ** 2).sum(axis=3))  # (n, R, R), NaN unseen
    # the noise: a robust sigma of the chord's change between consecutive frames (two noisy chords)
    step = np.where((np.diff(frames) == 1)[:, None, None], np.abs(np.diff(d, axis=0)), np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # pairs never seen in consecutive frames: NaN
        sigma = 1.4826 * np.nanmedian(step, axis=0) / np.sqrt(2.0)
    sigma = np.where(np.isfinite(sigma), sigma, 0.0)
    # the percentile as np.percentile computes it (state.refine_rest_spacing's estimator), interpolated
    # between the two nearest of the seen chords (the unseen sort first)
    seen = np.count_nonzero(np.isfinite(d), axis=0)  # (R, R), >= 1: k0
    d = np.sort(np.where(np.isfinite(d), d, -np.inf), axis=0)
    rank = REST_PERCENTILE / 100.0 * (seen - 1)  # among the seen
    below = np.floor(rank).astype(np.int64)
    lo = np.take_along_axis(d, (len(frames) - seen + below)[None], axis=0)[0]
    hi = np.take_along_axis(d, (len(frames) - seen + np.minimum(below + 1, seen - 1))[None], axis=0)[0]
    return np.maximum(lo + (rank - below) * (hi - lo) - NOISE_SIGMAS * sigma, 0.0)


def rope_order(session, tracklets, init_points, k0: int, res, positions: np.ndarray, notes: list) -> np.ndarray:
    """(R,) the traces' order along the rope, trace 0 first: the chain order of `positions` (R, 3), unless
    the points' fragments (`tracklets`, may be None) reach a frame within EXTENDED_SECONDS where the rope is
    clearly more stretched out (then the order there; a note says so); trace 0 the higher end."""
    order = chain_order(positions)
    if tracklets is not None:
        later = _extended_positions(session, tracklets, init_points, k0, res, positions, order)
        if later is not None:
            order = chain_order(later)
            notes.append("init: rope order taken at a later frame where the rope is more stretched out")
    return orient_high_end_first(order, positions, session.up_index, END_TIE_M / session.metres_per_unit)


def _rest_from_window(idx, pos, average, notes, metres_per_unit, bent_fraction=0.1):
    """(R-1,) rest spacing from the window's chords: the mean chord where both markers are seen (else
    the chord of `average`), and (unless bent_fraction is None) a chord shorter than the median by
    bent_fraction taken as bent (the median instead: a chord is never longer than the rope between two
    markers)."""
    both = (idx[:, :-1] >= 0) & (idx[:, 1:] >= 0)
    seg = np.sqrt(((pos[:, 1:] - pos[:, :-1]) ** 2).sum(axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        rest = np.where(both.any(axis=0), (seg * both).sum(axis=0) / both.sum(axis=0),
                        np.sqrt(((average[1:] - average[:-1]) ** 2).sum(axis=1)))
    if bent_fraction is None:
        return rest
    median = float(np.median(rest))
    bent = rest < (1.0 - bent_fraction) * median
    if bent.any():
        notes.append(f"init: {int(bent.sum())} segment(s) shorter than the median spacing taken as bent "
                     f"(rest spacing {median * metres_per_unit:.3f} m)")
        rest = np.where(bent, median, rest)
    return rest


#: a segment more than this fraction shorter than the median init chord is bent (slack rope)
BENT_FRACTION = 0.1
#: look this far ahead along the markers' fragments for a more stretched-out rope
EXTENDED_SECONDS = 2.0


def _path_length(p: np.ndarray, order: np.ndarray) -> float:
    return float(np.sqrt(((p[order[1:]] - p[order[:-1]]) ** 2).sum(axis=1)).sum())


def _extended_positions(session, tracklets, init_points, k0, res, average, order):
    """(R, 3) positions at the frame (≤ EXTENDED_SECONDS after k0, all init fragments alive) where the
    shortest path through the markers is longest, if clearly longer (5 %) than at init; else None."""
    t = tracklets.point_tracklet[init_points]
    last = int(tracklets.last[t].min())
    stop = min(last, k0 + int(EXTENDED_SECONDS * res.fps))
    if stop <= k0:
        return None
    frames = np.arange(k0, stop + 1, max(1, int(res.fps // 30)))  # every ~1/30 s
    idx = tracklets.order[tracklets.start[t][None, :] + (frames[:, None] - tracklets.first[t][None, :])]
    pts = session.points[idx].astype(np.float64)  # (n, R, 3)
    # cheap proxy first: the spread of the markers; the chain order only for the best few
    spread = ((pts - pts.mean(axis=1, keepdims=True)) ** 2).sum(axis=(1, 2))
    best_len, best = _path_length(average, order) * 1.05, None
    for i in np.argsort(spread)[::-1][:5].tolist():
        o = chain_order(pts[i])
        length = _path_length(pts[i], o)
        if length > best_len:
            best_len, best = length, pts[i]
    return best

"""Find the rope among still points at one frame: a chain of evenly spaced markers, with a confidence.

Input: P still points (their averages over the init window), in metres, file axes. The rope's
markers are taped at one spacing s along it, so along the rope

* each chord between consecutive markers is ≈ s where the rope is straight and shorter where it
  bends or piles up, never longer (a chord never exceeds the arc): chords in
  [BEND_MIN·s, s·(1 + EQUAL_TOL) + MARKER_NOISE_M] are allowed; those within EQUAL_TOL of s weigh 1
  ("straight"), shorter ones less ("bent", BENT_WEIGHT falling to 0 at BEND_MIN·s);
* the chain is a simple, self-avoiding path (no chain marker closer than BEND_MIN·s to another);
* a rope at rest bends sharply only where something supports it: a bent chord, or a turn above
  MAX_TURN_AIR, needs a marker within FLOOR_BAND_M of the floor (the lowest still point); in the air an
  idle rope hangs smoothly, while a hand marker beside its end sits at any distance and angle;
* rope markers are lonely, a body's are not: a point with others within CROWD_FRACTION·s is
  "crowded" and costs CROWD_PENALTY per such neighbour (a hand has several markers within 10-15 cm),
  and each point beyond two within reach (s·(1 + EQUAL_TOL)) costs EXTRA_PENALTY (a body's marker is
  linked to many others at varied distances; a rope marker has its two neighbours). A bent chord may
  not touch a crowded point.

Search: for each candidate spacing (the most common distances of points to their two nearest
points), a chain is grown greedily from every straight pair of uncrowded points, at both ends,
each step taking the allowed marker with the best gain (chord weight + the point's cost) plus the
best gain of the step after it, minus TURN_COST per radian of turn. A step that gains nothing is
still taken along a straight chord into a point with at most one crowding neighbour (a rope passing
a body marker); afterwards the run at each end that does not pay for itself is cut off. So the chain
never runs on into a hand marker, at the price of sometimes missing the rope's end marker when it
sits right beside the hand: the notes then say that end is uncertain. The chain with the best
score over all spacings wins; its confidence is the product of

* markers: 0 at 3 markers, 1 at ≥ FULL_MARKERS (short runs of evenly spaced markers are common on
  a body, along a limb or in a shoulder cluster: with MIN_CONFIDENCE 0.6 a chain needs 8 markers);
* regularity: the mean chord weight (1 when every chord is ≈ s);
* uniqueness: 1 − (score of the best chain at that spacing sharing no point with it) / its score.

Below MIN_CONFIDENCE the caller refuses (selection.detect_rope). Measured (tests/core/
test_tracker_autodetect.py and the report of issue 3): the sample sessions' idle frames 0.66-1.00,
real captures without a rope (ezc3d Vicon/Qualisys, Motive, hmv-s16) at most 0.43; the worst
wrong chain seen, 7 body markers of a synthetic whip take in mid-motion, 0.52.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: a chord within this fraction of the spacing s counts as straight (plus MARKER_NOISE_M)
EQUAL_TOL = 0.03
#: absolute slack on every chord test (marker centroid noise, m)
MARKER_NOISE_M = 0.004
#: chords shorter than this fraction of s are not consecutive markers (a rope bends, never folds flat)
BEND_MIN = 0.6
#: weight of a bent chord at s (falls linearly to 0 at BEND_MIN·s); a straight one weighs 1
BENT_WEIGHT = 0.7
#: a point with another point closer than CROWD_FRACTION·s is crowded (a body cluster, or a chain that
#: skips markers: the skipped one is within s/2)
CROWD_FRACTION = 0.6
#: score lost per crowding neighbour: one neighbour cancels a straight chord
CROWD_PENALTY = 1.0
#: score lost per point within reach (s·(1 + EQUAL_TOL)) beyond two: a rope marker has its two chain
#: neighbours there, a body's marker is linked to many others at varied distances
EXTRA_PENALTY = 0.3
#: a rope at rest bends sharply only where something supports it: a bent chord needs one of its markers
#: within this height (m) of the floor (the lowest still point); mid-air, an idle rope hangs smoothly
FLOOR_BAND_M = 0.1
#: consecutive chords turn by less than this (radians) on the floor (FLOOR_BAND_M): a rope bends, a walk
#: through a body zigzags
MAX_TURN = np.radians(110.0)
#: ... and by less than this in the air: a rope at rest hangs smoothly, only its support (the floor)
#: turns it sharply; a hand marker beside its end sits at any angle
MAX_TURN_AIR = np.radians(60.0)
#: choosing the next marker: the value of a step falls by this per radian of turn
TURN_COST = 0.5
#: spacings considered: nearest-neighbour distances in this range (m) ...
MIN_SPACING_M = 0.03
MAX_SPACING_M = 1.0
#: ... at most this many of them (the most common first)
N_SPACINGS = 12
#: confidence: the markers term rises from 0 at 3 markers to 1 at this many
FULL_MARKERS = 10
#: refuse below this confidence
MIN_CONFIDENCE = 0.6


@dataclass
class Detection:
    """The best chain found: indices into the P input points, in chain order (either end first)."""

    path: list
    spacing_m: float
    confidence: float
    markers_term: float
    regularity: float
    uniqueness: float
    #: (len(path)-1,) chord lengths along the path (m)
    chords_m: np.ndarray
    #: human-readable remarks (uncertain ends, bends)
    remarks: list = field(default_factory=list)


def crowding(dist_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """(P, P) distances (m) -> (P,) int number of other points within the crowd radius of each."""
    return (dist_m < CROWD_FRACTION * spacing_m).sum(axis=1) - 1


def node_penalties(dist_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """(P, P) distances -> (P,) score each point costs: crowding and neighbours beyond two within reach."""
    reach = spacing_m * (1 + EQUAL_TOL) + MARKER_NOISE_M
    extra = np.maximum((dist_m <= reach).sum(axis=1) - 3, 0)  # minus itself and two chain neighbours
    return -CROWD_PENALTY * crowding(dist_m, spacing_m) - EXTRA_PENALTY * extra


def edge_weights(dist_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """(P, P) distances -> (P, P) chord weights: 1 straight, (0, BENT_WEIGHT] bent, NaN not allowed."""
    s = spacing_m
    lo_equal = s * (1 - EQUAL_TOL) - MARKER_NOISE_M
    hi = s * (1 + EQUAL_TOL) + MARKER_NOISE_M
    lo = BEND_MIN * s
    w = np.full(dist_m.shape, np.nan)
    bent = (dist_m >= lo) & (dist_m < lo_equal)
    w[bent] = BENT_WEIGHT * (dist_m[bent] - lo) / max(lo_equal - lo, 1e-12)
    w[(dist_m >= lo_equal) & (dist_m <= hi)] = 1.0
    np.fill_diagonal(w, np.nan)
    return w


def candidate_spacings(dist_m: np.ndarray) -> list[float]:
    """Up to N_SPACINGS spacings to try (m): the most common distances of points to their nearest and
    second nearest points, most common first.

    A rope marker's two nearest points are usually its chain neighbours, at the spacing s (shorter at
    bends), so a rope of R markers gives about 2R - 2 such distances near s; a body's are spread out.
    (All pair distances would not do: their density grows with the distance.)
    """
    d = np.sort(dist_m, axis=1)[:, 1:3]  # each point's nearest and second nearest (its two chain neighbours)
    nn = np.sort(d.ravel())
    nn = nn[(nn >= MIN_SPACING_M) & (nn <= MAX_SPACING_M)]
    if len(nn) == 0:
        return []
    tol = EQUAL_TOL * nn + MARKER_NOISE_M
    support = np.searchsorted(nn, nn + tol, side="right") - np.searchsorted(nn, nn - tol, side="left")
    out: list[float] = []
    for i in np.argsort(-support, kind="stable").tolist():
        near = nn[np.abs(nn - nn[i]) <= tol[i]]
        s = float(np.median(near))  # centred on the distances it stands for
        if all(abs(s - t) > EQUAL_TOL * t for t in out):
            out.append(s)
        if len(out) >= N_SPACINGS:
            break
    return out


def _steps(path: list, in_path: np.ndarray, p: np.ndarray, dist: np.ndarray, w: np.ndarray, node: np.ndarray,
           crowd: np.ndarray, near_floor: np.ndarray, lo: float):
    """The allowed next markers after the tail of `path` -> (candidates, their gain, their turn (rad))."""
    a, b = path[-2], path[-1]
    cand = np.flatnonzero(~np.isnan(w[b]) & ~in_path)
    if len(cand) == 0:
        return cand, np.zeros(0), np.zeros(0)
    gain = w[b, cand] + node[cand]
    bent = w[b, cand] < 1.0
    # a step that adds nothing is still allowed along a straight chord into a point with at most one
    # crowding neighbour (a rope passing a body marker); _trim cuts end runs that do not pay
    ok = (gain > 0) | (~bent & (crowd[cand] <= 1))
    # a bent chord lies on the floor (FLOOR_BAND_M) and touches no crowded point (not at the hand)
    crowded = crowd > 0
    ok &= ~(bent & (crowded[cand] | crowded[b] | ~(near_floor[cand] | near_floor[b])))
    # self-avoiding: the new marker is no closer than BEND_MIN·s to any earlier chain marker
    ok &= dist[np.ix_(cand, path[:-1])].min(axis=1) >= lo
    u = p[b] - p[a]
    v = p[cand] - p[b]
    cosang = (v @ u) / (np.linalg.norm(v, axis=1) * np.linalg.norm(u) + 1e-12)
    turn = np.arccos(np.clip(cosang, -1.0, 1.0))
    ok &= turn < np.where(near_floor[cand] | near_floor[b], MAX_TURN, MAX_TURN_AIR)
    return cand[ok], gain[ok], turn[ok]


def _grow(path: list, p: np.ndarray, dist: np.ndarray, w: np.ndarray, node: np.ndarray,
          crowd: np.ndarray, near_floor: np.ndarray, lo: float) -> float:
    """Grow `path` in place at its tail; returns the score added.

    Each step takes the allowed marker with the best gain + the best gain of the step after it
    (one step of look-ahead: a rope marker beside a body marker costs, the rope beyond it pays)
    − TURN_COST per radian of turn (a rope continues smoothly; a hand marker beside its end does not).
    """
    added = 0.0
    in_path = np.zeros(len(p), dtype=bool)
    in_path[path] = True
    while True:
        cand, gain, turn = _steps(path, in_path, p, dist, w, node, crowd, near_floor, lo)
        if len(cand) == 0:
            break
        ahead = np.zeros(len(cand))
        for i, c in enumerate(cand.tolist()):
            in_path[c] = True
            _, g2, _ = _steps(path + [c], in_path, p, dist, w, node, crowd, near_floor, lo)
            in_path[c] = False
            ahead[i] = max(0.0, float(g2.max())) if len(g2) else 0.0
        value = gain + ahead - TURN_COST * turn
        best = int(np.lexsort((turn, -value))[0])
        path.append(int(cand[best]))
        in_path[cand[best]] = True
        added += float(gain[best])
    return added


def _trim(path: list, w: np.ndarray, node: np.ndarray) -> float:
    """Cut from each end (in place) the run of points that costs more than it brings (a seed may start
    on a hand marker beside the rope's end); returns the score removed (≤ 0)."""
    removed = 0.0
    for _ in range(2):
        # gain of the m outermost points: Σ (chord to the next point inward + the point's own cost)
        gains = [w[path[-1 - i], path[-2 - i]] + node[path[-1 - i]] for i in range(len(path) - 2)]
        cum = np.concatenate(([0.0], np.cumsum(gains)))
        m = len(cum) - 1 - int(np.argmin(cum[::-1]))  # the longest cut among the cheapest ones
        if cum[m] <= 0 and m > 0:
            removed += float(cum[m])
            del path[len(path) - m:]
        path.reverse()
    return removed


def chains_for_spacing(p: np.ndarray, dist: np.ndarray, spacing_m: float,
                       near_floor: np.ndarray) -> list[tuple[float, list]]:
    """All distinct greedy chains at spacing s -> [(score, path)], best first.

    p (P, 3) and dist (P, P) in metres; near_floor (P,) bool: the points where a chord may be bent.
    """
    w = edge_weights(dist, spacing_m)
    crowd = crowding(dist, spacing_m)
    crowded = crowd > 0
    node = node_penalties(dist, spacing_m)
    lo = BEND_MIN * spacing_m
    seeds = np.argwhere(np.triu((w == 1.0) & ~crowded[:, None] & ~crowded[None, :], 1))
    out, seen, used_seed = [], set(), set()
    for i, j in seeds.tolist():
        if (i, j) in used_seed:
            continue
        path = [i, j]
        score = 1.0 + node[i] + node[j]
        score += _grow(path, p, dist, w, node, crowd, near_floor, lo)
        path.reverse()
        score += _grow(path, p, dist, w, node, crowd, near_floor, lo)
        score -= _trim(path, w, node)
        for a, b in zip(path[:-1], path[1:], strict=True):
            used_seed.add((min(a, b), max(a, b)))
        key = tuple(sorted(path))
        if key in seen:
            continue
        seen.add(key)
        out.append((float(score), path))
    out.sort(key=lambda c: -c[0])
    return out


def detect_chain(points_m: np.ndarray, up_index: int) -> Detection | None:
    """(P, 3) still points in metres (file axes; up_index = the up axis) -> the best rope chain, or None
    when no chain of 3 exists."""
    p = np.asarray(points_m, dtype=np.float64)
    if len(p) < 3:
        return None
    dist = np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))
    height = p[:, up_index]
    near_floor = height <= height.min() + FLOOR_BAND_M
    best = None  # (score, path, spacing, all chains at that spacing)
    for s in candidate_spacings(dist):
        chains = chains_for_spacing(p, dist, s, near_floor)
        if chains and len(chains[0][1]) >= 3 and (best is None or chains[0][0] > best[0]):
            best = (chains[0][0], chains[0][1], s, chains)
    if best is None:
        return None
    score, path, s, chains = best
    members = set(path)
    other = next((c[0] for c in chains if not members & set(c[1]) and len(c[1]) >= 3), 0.0)
    chords = dist[path[:-1], path[1:]]
    w = edge_weights(dist, s)[path[:-1], path[1:]]
    markers_term = min(1.0, (len(path) - 3) / (FULL_MARKERS - 3))
    regularity = float(np.mean(w))
    uniqueness = max(0.0, 1.0 - max(other, 0.0) / score) if score > 0 else 0.0
    det = Detection(path=path, spacing_m=s, confidence=markers_term * regularity * uniqueness,
                    markers_term=markers_term, regularity=regularity, uniqueness=uniqueness, chords_m=chords)
    det.remarks = _remarks(det, dist, s)
    return det


def _remarks(det: Detection, dist: np.ndarray, s: float) -> list[str]:
    out = []
    n_bent = int(np.count_nonzero(det.chords_m < s * (1 - EQUAL_TOL) - MARKER_NOISE_M))
    if n_bent:
        out.append(f"{n_bent} chord(s) shorter than the spacing taken as bends")
    in_path = np.zeros(len(dist), dtype=bool)
    in_path[det.path] = True
    for name, end in (("first", det.path[0]), ("last", det.path[-1])):
        near = np.flatnonzero(~in_path & (dist[end] <= s * (1 + EQUAL_TOL) + MARKER_NOISE_M))
        if len(near):
            d = float(dist[end, near].min())
            out.append(f"the {name} end is uncertain: a point {d * 1000:.0f} mm from it was left out "
                       f"(a hand or body marker, or the rope's last marker beside one: check it)")
    return out


# --- the rope in the take's motion ----------------------------------------------------------------------
#
# One frame cannot tell a rope at rest from a standing person's markers; the take's motion can. For the
# points of one frame, their fragments over a window of frames around it give each pair's distance
# through time. Rope neighbours never stretch apart beyond the rope between them (their distance stays at
# most their rest spacing, and is near it most of the time), the rope bends (the distance to the
# next-but-one changes), and a body's cluster keeps every pairwise distance while it moves (rigid). A body
# marker that sits one spacing from a rope marker at one instant is far from it a moment later.

#: the rope's markers are taped irregularly by up to ±20 %: consecutive rest spacings within this factor
#: of the chain's spacing (plus MARKER_NOISE_M)
TAPING_TOL = 0.3
#: rope neighbours are never farther apart over the window than at the (still) frame by more than this
STRETCH_TOL = 0.05
#: weight of a pair seen together for too short a time to judge its motion
NO_EVIDENCE_WEIGHT = 0.5
#: at the frame, a chord is at least this fraction of its pair's rest spacing (the rope bends, never folds)
MOTION_BEND_MIN = 0.55
#: a pair's distance is "taut" at this fraction of its largest distance over the window
TAUT_FRACTION = 0.85
#: a pair is well observed when both are seen together over this many seconds of the window
FULL_EVIDENCE_S = 0.5
#: a triple "bends" when its outer distance changes by more than this (m) + BEND_CHANGE_FRACTION·s
BEND_CHANGE_M = 0.02
BEND_CHANGE_FRACTION = 0.05
#: ... and keeps its shape (rigid) when every distance of it changes by less than this (m) + RIGID·s
RIGID_CHANGE_M = 0.008
RIGID_CHANGE_FRACTION = 0.03
#: points that moved less than this (m) over the window show no motion (their shape says nothing)
MOVED_M = 0.08
#: the chain shows its motion when at least this share of its triples (and two) move
MOVED_SHARE = 0.25
#: score lost per rigid triple in a chain (a body's cluster moves as one; the rope bends)
RIGID_PENALTY = 1.5
#: while either moves, rope neighbours' distance changes by at most this share of its largest
LINK_CHANGE = 0.2
#: rope neighbours move together: over the frames both are seen, the one that moves less moves at least
#: this share of what the other does (a still body marker beside a swinging rope does not)
MOVE_TOGETHER = 0.3
#: score won per bending triple in a chain (the rope bends as it moves; what does not move shows nothing)
BEND_BONUS = 0.5
#: points that showed no motion kept inside a chain's moving run (seen only briefly)
MAX_STILL_INSIDE = 2
#: a body's rigid cluster: points this close (m) keeping their distances (RIGID_CHANGE_M) while they move
CLUSTER_REACH_M = 0.4
#: at each spacing, this many of the best-scoring chains are judged
JUDGED_CHAINS = 4
#: consecutive chords turn by less than this at the frame (a rope curves, a walk through a body zigzags)
MOTION_MAX_TURN = np.radians(120.0)
#: the markers term rises from 0 at 3 markers to 1 at this many when the motion shows a bending chain
MOTION_FULL_MARKERS = 10
#: the motion term: a moving chain whose triples bend in at least this share is surely not rigid
BEND_SHARE_FULL = 0.75


@dataclass
class MotionDetection(Detection):
    """The best chain found in the take's motion: indices into the P points of the frame, chain order;
    chords_m at the frame. Beyond Detection's terms:"""

    motion_term: float = 1.0
    #: interior triples of the chain: how many bend, how many keep their shape, how many moved at all
    n_bending: int = 0
    n_rigid: int = 0
    n_moving: int = 0
    #: (len(path)-1,) each consecutive pair's largest distance over the window (its rest spacing, m)
    rest_m: np.ndarray = None
    moved: bool = False

    def why_not(self) -> str:
        """Plain words: what makes this chain not (surely) a rope."""
        out = []
        if len(self.path) < MOTION_FULL_MARKERS:
            out.append(f"only {len(self.path)} markers in a row")
        if self.n_moving and self.n_rigid:
            out.append(f"{self.n_rigid} of its {self.n_moving} moving bends keep their shape (a rigid body's cluster)")
        elif self.moved and self.n_bending == 0:
            out.append("it moves without bending (a rigid body's cluster)")
        elif not self.moved:
            out.append("nothing in it moves around this frame (at one instant a rope at rest and a standing person "
                       "look alike)")
        if self.regularity < 0.8:
            out.append(f"its spacings are irregular (regularity {self.regularity:.2f})")
        if self.uniqueness < 0.8:
            out.append(f"another chain of points scores nearly as well (uniqueness {self.uniqueness:.2f})")
        return "; ".join(out) or "its confidence is low"


def window_distances(traj_m: np.ndarray):
    """(W, P, 3) positions in metres (NaN: not seen) -> (W, P, P) distances (NaN where either is unseen)."""
    return np.sqrt(((traj_m[:, :, None, :] - traj_m[:, None, :, :]) ** 2).sum(axis=3))


def detect_moving_chain(traj_m: np.ndarray, w0: int, fps: float) -> MotionDetection | None:
    """(W, P, 3) the frame's P points followed along their fragments over W frames (metres, NaN where a
    fragment is not there; row w0 is the frame itself, all seen) -> the best rope chain, or None when no
    chain of 3 exists. `fps`: frames per second of the window's rows."""
    traj = np.asarray(traj_m, dtype=np.float64)
    w, p_n = traj.shape[:2]
    if p_n < 3:
        return None
    p0 = traj[w0]
    dd = window_distances(traj)
    seen = np.isfinite(dd)
    n_ov = seen.sum(axis=0)
    with np.errstate(invalid="ignore", all="ignore"):
        dmax = np.where(n_ov > 0, np.nanmax(np.where(seen, dd, -np.inf), axis=0), np.nan)
        dmin = np.where(n_ov > 0, np.nanmin(np.where(seen, dd, np.inf), axis=0), np.nan)
        taut = (np.where(seen, dd >= TAUT_FRACTION * dmax[None], False).sum(axis=0) / np.maximum(n_ov, 1))
    d0 = dd[w0]
    change = dmax - dmin
    disp = np.sqrt(np.nanmax(((traj - p0[None]) ** 2).sum(axis=2), axis=0))  # (P,) farthest from the frame
    moving = disp >= MOVED_M
    # each point's farthest from the frame over the frames where the other is seen too
    step = np.sqrt(((traj - p0[None]) ** 2).sum(axis=2))  # (W, P)
    pair_disp = np.nanmax(np.where(seen, step[:, :, None], -np.inf), axis=0)
    pair_disp = np.where(n_ov > 0, pair_disp, 0.0)
    together = np.minimum(pair_disp, pair_disp.T) >= MOVE_TOGETHER * np.maximum(pair_disp, pair_disp.T)
    together |= np.maximum(pair_disp, pair_disp.T) < MOVED_M
    evidence = np.minimum(1.0, n_ov / max(1.0, FULL_EVIDENCE_S * fps))
    np.fill_diagonal(dmax, np.inf)
    # a body's cluster: a point that keeps its distances to two others close by while they move (a hand's
    # markers); the rope's own neighbours keep theirs too, but its next-but-one does not
    near = (dmax <= CLUSTER_REACH_M) & (change < RIGID_CHANGE_M) & (n_ov >= 3)
    np.fill_diagonal(near, False)
    near &= moving[:, None] | moving[None, :]
    nf = near.astype(np.float64)
    cluster = ((nf @ nf) * nf).sum(axis=1) > 0  # in a triangle of mutually rigid pairs
    stats = dict(d0=d0, dmax=dmax, change=change, taut=taut, n_ov=n_ov, moving=moving, cluster=cluster)
    judged = []
    # the chains that score best at each spacing are judged; the most confident of those the motion shows
    # wins (a long chain of a body at rest may outscore the rope, it does not show the rope's motion), and
    # its uniqueness is against the most confident other chain sharing no point with it
    for sp in candidate_spacings(np.where(np.isfinite(dmax), dmax, np.inf)):
        found = _moving_chains(p0, d0, dmax, change, taut, evidence, moving, sp, together)
        judged += [_judge(path, stats) for _score, path in found[:JUDGED_CHAINS] if len(path) >= 3]
    if not judged:
        return None
    judged.sort(key=lambda d: (d.moved, d.confidence, len(d.path)), reverse=True)
    det = judged[0]
    members = set(det.path)
    rival = next((d.confidence for d in judged[1:] if d.moved == det.moved and not members & set(d.path)), 0.0)
    det.uniqueness = max(0.0, 1.0 - rival / det.confidence) if det.confidence > 0 else 0.0
    det.confidence *= det.uniqueness
    path, med = det.path, det.spacing_m
    in_path = np.zeros(p_n, dtype=bool)
    in_path[path] = True
    for name, end in (("first", path[0]), ("last", path[-1])):
        near = np.flatnonzero(~in_path & (d0[end] <= med * (1 + TAPING_TOL)))
        if len(near):
            det.remarks.append(f"the {name} end is uncertain: a point {float(d0[end, near].min()) * 1000:.0f} mm "
                               "from it was left out (a hand marker, or the rope's last marker beside one: check it)")
    return det


def _judge(path, st) -> MotionDetection:
    """One chain's confidence, before its uniqueness, from the window's pair statistics (detect_moving_chain)."""
    moving, change, n_ov, dmax, taut = st["moving"], st["change"], st["n_ov"], st["dmax"], st["taut"]
    path = list(path)
    # the rope moves as a whole: when some of the chain moves, what showed no motion beyond it (a body at
    # rest beyond the hand that holds the rope) is not shown to be rope: the chain is cut to its moving run
    # (a marker or two that showed no motion inside it, seen only briefly, is kept)
    mv = moving[path]
    if np.count_nonzero(mv) >= 3:
        runs, cur = [], None
        for i in np.flatnonzero(mv).tolist():
            if cur is not None and i - cur[1] <= MAX_STILL_INSIDE + 1:
                cur[1] = i
                cur[2] += 1
            else:
                cur = [i, i, 1]
                runs.append(cur)
        a, b, _n = max(runs, key=lambda r: r[2])
        if b - a >= 2:  # (scattered moving points form no run: the chain stays whole, and shows little motion)
            path = path[a:b + 1]
    # an end in a body's rigid cluster is the hand holding the rope (or a body chain): it is cut off
    cluster = st["cluster"]
    while len(path) > 3 and cluster[path[-1]]:
        path = path[:-1]
    while len(path) > 3 and cluster[path[0]]:
        path = path[1:]
    rest = dmax[path[:-1], path[1:]]
    med = float(np.median(rest))
    regular = np.abs(rest - med) <= TAPING_TOL * med + MARKER_NOISE_M
    regularity = float(np.mean(regular * taut[path[:-1], path[1:]] ** 0.5))
    n_bend = n_rigid = n_mov = 0
    for a, b, c in zip(path[:-2], path[1:-1], path[2:], strict=True):
        if not (moving[a] or moving[b] or moving[c]) or n_ov[a, c] < 3:
            continue
        n_mov += 1
        n_bend += change[a, c] > BEND_CHANGE_M + BEND_CHANGE_FRACTION * med
        n_rigid += _rigid(change, a, b, c, med)
    moved = n_mov >= max(2, MOVED_SHARE * (len(path) - 2))
    if moved and n_mov:
        motion_term = min(1.0, (n_bend / n_mov) / BEND_SHARE_FULL) * (1.0 - n_rigid / n_mov)
        # only the markers whose motion was seen count (n_mov triples span n_mov + 2 markers)
        markers_term = min(1.0, (n_mov - 1) / (MOTION_FULL_MARKERS - 3))
    else:  # no motion seen: one frame's shape only, judged as strictly as the still detector judges it
        motion_term = 1.0
        markers_term = min(1.0, (len(path) - 3) / (FULL_MARKERS - 3))
    return MotionDetection(path=path, spacing_m=med, confidence=markers_term * regularity * motion_term,
                           markers_term=markers_term, regularity=regularity, uniqueness=1.0,
                           chords_m=st["d0"][path[:-1], path[1:]],
                           motion_term=motion_term, n_bending=int(n_bend), n_rigid=int(n_rigid), n_moving=int(n_mov),
                           rest_m=rest, moved=moved)


def _rigid(change, a, b, c, s) -> bool:
    lim = RIGID_CHANGE_M + RIGID_CHANGE_FRACTION * s
    return bool(change[a, b] < lim and change[b, c] < lim and change[a, c] < lim)


def _moving_chains(p0, d0, dmax, change, taut, evidence, moving, s, together) -> list[tuple[float, list]]:
    """Greedy chains at spacing s over the window's pair statistics -> [(score, path)], best first."""
    lo_r, hi_r = s * (1 - TAPING_TOL) - MARKER_NOISE_M, s * (1 + TAPING_TOL) + MARKER_NOISE_M
    # rope neighbours never stretch apart: over the window, never farther than the rope between them
    # (at a still frame the rope hangs, its chords are its spacings: never farther than at the frame)
    ok = (dmax >= lo_r) & (dmax <= hi_r) & (d0 >= MOTION_BEND_MIN * dmax)
    ok &= dmax <= d0 * (1 + STRETCH_TOL) + MARKER_NOISE_M
    # ... and move with each other: while either moves, their distance stays near the rope between them
    # (a body marker beside the rope at one instant is elsewhere the next; across a joint it swings)
    either = moving[:, None] | moving[None, :]
    ok &= ~either | (change <= LINK_CHANGE * dmax + MARKER_NOISE_M)
    ok &= together
    # a pair seen together only briefly says little either way: its weight tends to NO_EVIDENCE_WEIGHT
    weight = np.where(ok, evidence * taut + (1 - evidence) * NO_EVIDENCE_WEIGHT, np.nan)
    crowd = (d0 < MOTION_BEND_MIN * s).sum(axis=1) - 1
    node = -0.5 * crowd
    p_n = len(p0)

    def gain_of(path, c):
        b = path[-1]
        g = weight[b, c] + node[c]
        if len(path) >= 2:
            a = path[-2]
            if moving[a] or moving[b] or moving[c]:
                if _rigid(change, a, b, c, s):
                    g -= RIGID_PENALTY
                elif change[a, c] > BEND_CHANGE_M + BEND_CHANGE_FRACTION * s:
                    g += BEND_BONUS
        return g

    def step(path, in_path):
        b = path[-1]
        cand = np.flatnonzero(~np.isnan(weight[b]) & ~in_path)
        if len(cand) == 0:
            return None, 0.0
        keep = d0[np.ix_(cand, path[:-1])].min(axis=1) >= MOTION_BEND_MIN * s if len(path) > 1 else \
            np.ones(len(cand), bool)
        if len(path) >= 2:
            u = p0[b] - p0[path[-2]]
            v = p0[cand] - p0[b]
            cosang = (v @ u) / (np.linalg.norm(v, axis=1) * np.linalg.norm(u) + 1e-12)
            turn = np.arccos(np.clip(cosang, -1, 1))
            keep &= turn < MOTION_MAX_TURN
        else:
            turn = np.zeros(len(cand))
        cand, turn = cand[keep], turn[keep]
        if len(cand) == 0:
            return None, 0.0
        gains = np.array([gain_of(path, int(c)) for c in cand]) - 0.2 * turn
        i = int(np.argmax(gains))
        return int(cand[i]), float(gains[i] + 0.2 * turn[i])

    seeds = np.argwhere(np.triu(weight >= 0.5, 1) & (crowd[:, None] == 0) & (crowd[None, :] == 0))
    order = np.argsort(-weight[seeds[:, 0], seeds[:, 1]], kind="stable") if len(seeds) else []
    out, seen, used = [], set(), set()
    for si in order:
        i, j = (int(x) for x in seeds[si])
        if (i, j) in used:
            continue
        path = [i, j]
        in_path = np.zeros(p_n, bool)
        in_path[path] = True
        gains = [node[i], weight[i, j] + node[j]]
        for _ in range(2):
            while True:
                c, g = step(path, in_path)
                if c is None or g <= 0:
                    break
                path.append(c)
                in_path[c] = True
                gains.append(g)
            path.reverse()
            gains = gains[::-1]
        score = float(sum(gains))
        for a, b in zip(path[:-1], path[1:], strict=True):
            used.add((min(a, b), max(a, b)))
        key = tuple(sorted(path))
        if key not in seen:
            seen.add(key)
            out.append((score, path))
    out.sort(key=lambda c: -c[0])
    return out

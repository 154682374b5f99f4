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
# One frame cannot tell a rope at rest from a standing person's markers; the take's motion can. The points
# of one frame are followed along their fragments over the take; every pair seen together then has a
# distance through time. The one criterion (docs/tracker.md, "Auto-detect"):
#
#   the rope is the longest chain of points in which every consecutive pair is a LINK and every interior
#   triple BENDS.
#
# A LINK is a pair seen together long enough (LINK_SEEN_S), both of which moved (MOVED_M) while seen
# together, neither of which is in a body's rigid cluster, whose distance never exceeds one constant, its
# rest spacing (the pair's largest distance), and that spacing is within the taping tolerance of the
# chain's spacing: rope neighbours are held within the rope between them however the rope moves, while
# two unrelated markers that both move drift apart (their largest distance is no constant near the spacing).
# A triple BENDS when the distance between its outer markers changes (a rope bends as it moves); a body's
# rigid cluster keeps all of its distances while it moves (a point in a triangle of such pairs is no rope
# marker). What never moves shows nothing: a still body and a rope at rest look alike.

#: the rope's markers are taped irregularly by up to ±20 % of the spacing each, so a gap between two is
#: within ±40 %: rest spacings within this factor of the chain's spacing (plus MARKER_NOISE_M)
TAPING_TOL = 0.45
#: a link's pair is seen together at least this long (s): shorter says nothing about its motion
LINK_SEEN_S = 0.25
#: points that moved less than this (m) while seen together show no motion
MOVED_M = 0.08
#: ... or less than this many times the spread of their distance: they did not move together
MOVES_WITH = 2.0
#: at the frame a link's chord is at least this share of its rest spacing, and no chain marker is closer
#: than this share of the spacing to an earlier one (the rope may bend and pile up, it never folds flat)
FOLD_MIN = 0.35
#: a pair's distance is robustly "never more than" its QUANTILE over the frames seen together (a ghost
#: or a wrong link across a gap lasts a few samples)
CEILING_QUANTILE = 0.99
#: a triple bends when its outer distance changes by more than this (m) + BEND_CHANGE_FRACTION·s
BEND_CHANGE_M = 0.02
BEND_CHANGE_FRACTION = 0.05
#: a rigid pair keeps its distance within this (m) + RIGID_CHANGE_FRACTION of it while both move
RIGID_CHANGE_M = 0.01
RIGID_CHANGE_FRACTION = 0.03
#: a body's rigid cluster: three points within this (m) of each other, every pair rigid
CLUSTER_REACH_M = 0.4
#: keeping a shape says "rigid" only when the points were seen moving together at least this long (s): a
#: stretch of rope also keeps its shape for a moment as it swings
RIGID_SEEN_S = 1.0
#: ... and only a shape that is no straight line: a triple whose outer distance stays within this share of
#: the sum of its two others is a taut stretch of rope (a swung rope keeps a straight shape)
STRAIGHT = 0.97
#: the motion term is full when this share of a chain's triples seen moving long enough (RIGID_SEEN_S) bend
#: or stay a taut straight line (0 when none bent and none was seen that long: its shape was not seen)
ROPE_LIKE_FULL = 0.75
#: a disjoint chain at least this share as confident as the best one is its rival (uniqueness)
RIVAL_SHARE = 0.9
#: a rope has at least this many markers: the confidence's markers term is full from here
MOTION_FULL_MARKERS = 5
#: the longest-path search gives up after this many extensions at one spacing (the link graph of a rope
#: is a path; a body's moving links are few)
SEARCH_BUDGET = 20000


@dataclass
class MotionDetection(Detection):
    """The best chain found in the take's motion: indices into the P points of the frame, chain order;
    chords_m at the frame. Beyond Detection's terms:"""

    motion_term: float = 1.0
    #: interior triples of the chain: how many bend, how many keep their shape, how many moved at all
    n_bending: int = 0
    n_rigid: int = 0
    n_moving: int = 0
    #: (len(path)-1,) each consecutive pair's largest distance over the take (its rest spacing, m)
    rest_m: np.ndarray = None
    moved: bool = False
    #: the longest chain of links sharing no point with this one (its number of markers)
    rival_markers: int = 0
    #: triples seen moving long enough to tell a rope's bends (or taut line) from a body's kept shape
    n_judged: int = 0

    @property
    def shown(self) -> bool:
        """The motion showed this chain's shape is a body's, not a rope's: some of its triples kept a shape that
        is no straight line while they moved (then the frame's shape alone must not call it a rope)."""
        return self.moved and self.n_judged > 0 and (self.motion_term < 1.0 or self.n_rigid > 0)

    def why_not(self) -> str:
        """Plain words: what makes this chain not (surely) a rope."""
        out = []
        if not self.moved:
            out.append("nothing in it moves over the take (at one instant a rope at rest and a standing person "
                       "look alike)")
        elif len(self.path) < MOTION_FULL_MARKERS:
            out.append(f"only {len(self.path)} points in a row keep within one spacing of each other while they "
                       f"move and bend (a rope has at least {MOTION_FULL_MARKERS})")
        if self.n_rigid:
            out.append(f"{self.n_rigid} of its {self.n_moving} moving bends keep their shape (a rigid body's cluster)")
        if self.moved and not self.n_judged:
            out.append("its shape was not seen long enough to tell a rope's bends from a body's kept shape")
        elif self.moved and self.motion_term < 1.0:
            out.append(f"few of its moving bends bend or stay taut (motion {self.motion_term:.2f}: a body's markers "
                       "shift a little against each other, a rope bends)")
        if self.regularity < 0.8:
            out.append(f"its spacings are irregular (regularity {self.regularity:.2f})")
        if self.uniqueness < 0.8:
            out.append(f"another chain of {self.rival_markers} points is as rope-like (uniqueness "
                       f"{self.uniqueness:.2f})")
        return "; ".join(out) or "its confidence is low"


def window_distances(traj_m: np.ndarray):
    """(W, P, 3) positions in metres (NaN: not seen) -> (W, P, P) distances (NaN where either is unseen)."""
    return np.sqrt(((traj_m[:, :, None, :] - traj_m[:, None, :, :]) ** 2).sum(axis=3))


def pair_motion(traj_m: np.ndarray, w0: int, fps: float) -> dict:
    """The pair statistics the criterion reads, from (W, P, 3) positions (row w0: the frame, all seen):
    d0 (P, P) at the frame; ceiling (the pair's rest spacing), change (its distance's spread), n_ov (samples
    seen together), moved (both moved while seen together), seen_long (LINK_SEEN_S), cluster (P,) bool."""
    traj = np.asarray(traj_m, dtype=np.float64)
    p_n = traj.shape[1]
    dd = window_distances(traj)
    seen = np.isfinite(dd)
    n_ov = seen.sum(axis=0)
    with np.errstate(invalid="ignore", all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            ceiling = np.nanquantile(dd, CEILING_QUANTILE, axis=0)
            floor = np.nanquantile(dd, 1.0 - CEILING_QUANTILE, axis=0)
    change = ceiling - floor
    step = np.sqrt(((traj - traj[w0][None]) ** 2).sum(axis=2))  # (W, P) each point's distance from the frame
    # each point's farthest from where it was at the frame, over the samples where the other is seen too
    pair_disp = np.where(n_ov > 0, np.nanmax(np.where(seen, step[:, :, None], -np.inf), axis=0), 0.0)
    # ... and moved together: each farther than their rest spacing and than MOVES_WITH times the spread of
    # their distance (held within one spacing says something only of points that travel farther than it;
    # markers that each shift a little do not)
    moved = np.minimum(pair_disp, pair_disp.T) >= np.maximum(np.maximum(MOVED_M, MOVES_WITH * change), ceiling)
    seen_long = n_ov >= max(3.0, LINK_SEEN_S * fps)
    seen_rigid = n_ov >= max(3.0, RIGID_SEEN_S * fps)
    rigid = (moved & seen_rigid & (ceiling <= CLUSTER_REACH_M)
             & (change < RIGID_CHANGE_M + RIGID_CHANGE_FRACTION * ceiling))
    np.fill_diagonal(rigid, False)
    cluster = np.zeros(p_n, dtype=bool)  # in a triangle of mutually rigid pairs that is no straight line
    for i, j in np.argwhere(np.triu(rigid, 1)).tolist():
        for k in np.flatnonzero(rigid[i] & rigid[j]).tolist():
            sides = sorted((ceiling[i, j], ceiling[j, k], ceiling[i, k]))
            if sides[2] < STRAIGHT * (sides[0] + sides[1]):
                cluster[[i, j, k]] = True
    return dict(d0=dd[w0], ceiling=ceiling, change=change, n_ov=n_ov, moved=moved, seen_long=seen_long,
                seen_rigid=seen_rigid, cluster=cluster, p_n=p_n)


def _bends(st, a, b, c, s):
    """A triple's motion: BENDS (its outer distance changes), STRAIGHT (kept a straight line while it moved:
    a taut stretch of rope), RIGID (kept another shape), 0 (neither surely), None (not seen moving together)."""
    if not (st["seen_long"][a, c] and st["moved"][a, c]):
        return None
    ch, cl = st["change"], st["ceiling"]
    if ch[a, c] > BEND_CHANGE_M + BEND_CHANGE_FRACTION * s:
        return BENDS
    if not st["seen_rigid"][a, c]:
        return 0
    if cl[a, c] >= STRAIGHT * (cl[a, b] + cl[b, c]):
        return STRAIGHT_LINE
    lim = RIGID_CHANGE_M + RIGID_CHANGE_FRACTION * s
    return RIGID if (ch[a, b] < lim and ch[b, c] < lim and ch[a, c] < lim) else KEPT


#: _bends' verdicts (KEPT: kept a shape that is no straight line, not as strictly as RIGID)
BENDS, STRAIGHT_LINE, RIGID, KEPT = 1, 2, -1, -2


def _longest_chain(st, link, s) -> list:
    """The longest chain over the link graph at spacing s in which every interior triple bends (or was not
    seen moving) and no marker comes closer than FOLD_MIN·s at the frame to an earlier one; ties go to the
    chain whose spacings are nearest s. Depth-first over simple paths; a step b -> c is not tried again
    from a path no longer than one that already took it (a rope's link graph is a path, so this prunes
    little of it), and the search stops after SEARCH_BUDGET steps."""
    d0, ceiling = st["d0"], st["ceiling"]
    nbrs = [sorted(np.flatnonzero(link[i]).tolist(), key=lambda j, i=i: abs(ceiling[i, j] - s))
            for i in range(len(link))]
    best = ([], np.inf)
    budget = [SEARCH_BUDGET]
    reached = {}  # (b, c) -> the longest path length that stepped b -> c

    def cost(path):
        return float(np.abs(ceiling[path[:-1], path[1:]] - s).sum())

    def extend(path, on):
        nonlocal best
        grown = False
        b = path[-1]
        for c in nbrs[b]:
            if on[c] or budget[0] <= 0 or reached.get((b, c), 0) >= len(path):
                continue
            if len(path) >= 2 and (_bends(st, path[-2], b, c, s) == RIGID or d0[c, path[:-1]].min() < FOLD_MIN * s):
                continue
            reached[(b, c)] = len(path)
            budget[0] -= 1
            on[c] = True
            path.append(c)
            extend(path, on)
            path.pop()
            on[c] = False
            grown = True
        if not grown and len(path) >= 2:
            key = (len(path), -cost(path))
            if key > (len(best[0]), -best[1]):
                best = (list(path), cost(path))

    on = np.zeros(len(link), bool)
    # from the graph's end points (one link) first: a rope's link graph is a path
    for i in sorted(range(len(link)), key=lambda i: (len(nbrs[i]) != 1, len(nbrs[i]))):
        if nbrs[i] and budget[0] > 0:
            on[i] = True
            extend([i], on)
            on[i] = False
    return best[0]


def detect_moving_chain(traj_m: np.ndarray, w0: int, fps: float) -> MotionDetection | None:
    """(W, P, 3) the frame's P points followed along their fragments over W frames (metres, NaN where a
    fragment is not there; row w0 is the frame itself, all seen) -> the longest chain of links whose
    interior triples bend (the criterion above), or None when no two points are linked.
    `fps`: frames per second of the window's rows."""
    traj = np.asarray(traj_m, dtype=np.float64)
    if traj.shape[1] < 3:
        return None
    st = pair_motion(traj, w0, fps)
    d0, ceiling, cluster = st["d0"], st["ceiling"], st["cluster"]
    base = (st["seen_long"] & st["moved"] & ~cluster[:, None] & ~cluster[None, :]
            & (d0 >= FOLD_MIN * ceiling) & np.isfinite(ceiling))
    np.fill_diagonal(base, False)
    if not base.any():
        return None
    # rope neighbours are each other's nearest along it: a pair with a common linked point nearer to both
    # than they are to each other skips it (two markers apart along the rope are linked too: within the
    # arc between them); no link
    via = np.where(base, ceiling, np.inf)
    nearer = np.maximum(via[:, None, :], via[None, :, :]).min(axis=2)  # (P, P): min over m of the larger
    base &= ~(nearer < ceiling)
    chains = []
    for sp in candidate_spacings(np.where(base, ceiling, np.inf)):
        lo, hi = sp * (1 - TAPING_TOL) - MARKER_NOISE_M, sp * (1 + TAPING_TOL) + MARKER_NOISE_M
        link = base & (ceiling >= lo) & (ceiling <= hi)
        path = _longest_chain(st, link, sp)
        if len(path) >= 2:
            chains.append((path, sp))
    if not chains:
        return None
    # the most rope-like chain wins (then the longest); another as rope-like sharing no point makes it unsure
    judged = sorted((_judge(path, 0, st) for path, _sp in chains), key=lambda d: (d.confidence, len(d.path)),
                    reverse=True)
    best = judged[0]
    members = set(best.path)
    rival = max((len(d.path) for d in judged[1:] if not members & set(d.path) and d.confidence >= best.confidence
                 * RIVAL_SHARE), default=0)
    return _judge(best.path, rival, st) if rival else best


def _judge(path, rival, st) -> MotionDetection:
    """The chain's confidence: markers (full at MOTION_FULL_MARKERS) × regularity × motion (the share of its
    triples seen moving that bend or stay a taut straight line, full at ROPE_LIKE_FULL) × uniqueness."""
    rest = st["ceiling"][path[:-1], path[1:]]
    med = float(np.median(rest))
    regularity = float(np.mean(np.abs(rest - med) <= TAPING_TOL * med + MARKER_NOISE_M))
    verdicts = [_bends(st, a, b, c, med) for a, b, c in zip(path[:-2], path[1:-1], path[2:], strict=True)]
    seen = [v for v in verdicts if v is not None]
    n_bend, n_rigid = sum(v == BENDS for v in seen), sum(v == RIGID for v in seen)
    # triples seen long enough to say: bent or taut (a rope) against kept another shape (a body)
    rope_like = sum(v in (BENDS, STRAIGHT_LINE) for v in seen)
    judged = rope_like + sum(v in (RIGID, KEPT) for v in seen)
    moved = len(seen) > 0  # (every link moved; a chain of two has no triple)
    motion_term = min(1.0, rope_like / judged / ROPE_LIKE_FULL) if judged else 0.0
    markers_term = min(1.0, max(0.0, (len(path) - 2) / (MOTION_FULL_MARKERS - 2)))
    # a rival chain that is no rope by itself (fewer markers than a rope has) does not make this one unsure
    uniqueness = max(0.0, 1.0 - rival / len(path)) if rival >= MOTION_FULL_MARKERS else 1.0
    det = MotionDetection(path=list(path), spacing_m=med,
                          confidence=markers_term * regularity * motion_term * uniqueness,
                          markers_term=markers_term, regularity=regularity, uniqueness=uniqueness,
                          chords_m=st["d0"][path[:-1], path[1:]], motion_term=motion_term, n_bending=int(n_bend),
                          n_rigid=int(n_rigid), n_moving=len(seen), rest_m=rest, moved=moved, rival_markers=rival,
                          n_judged=int(judged))
    in_path = np.zeros(st["p_n"], dtype=bool)
    in_path[path] = True
    for name, end in (("first", path[0]), ("last", path[-1])):
        near = np.flatnonzero(~in_path & (st["d0"][end] <= med * (1 + TAPING_TOL)))
        if len(near):
            mm = float(st["d0"][end, near].min()) * 1000
            det.remarks.append(f"the {name} end is uncertain: a point {mm:.0f} mm from it was left out (a hand "
                               "marker, or the rope's last marker beside one: check it)")
    return det

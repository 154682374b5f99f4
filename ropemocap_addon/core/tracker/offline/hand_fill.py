"""Gap fill of a rope end from the hand that holds it (rigid-body fill from the character's markers).

A rope is held by its ends: the end marker then moves with the hand, whose
markers (wrist, hand) are in the capture as character points. Rope fillers see
only the rope, and at an end only from one side; this one borrows the hand.

For each gap a..b of an end trace, the character trajectories (see
:mod:`..character`) seen within ``reach`` of the rope end at both a and b and at
every frame between are the donor candidates, the MAX_DONORS nearest at a. Of
their triples, the one whose shape and distances to the rope end change least
between a and b (a hand is rigid, a forearm and a hand are not) is the hand.
The rope end is then carried in that triangle's moving frame from a and from b,
and the two blended linearly, so the estimate meets both real samples (as
Vicon's rigid-body fill does).

The end marker sits some centimetres of free rope beyond the grip, so it is not
truly rigid with the hand; how much this filler is worth on a take is for gap
repair's self-validation to say.

Every array is in the file's units; F frames, R traces, N points.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..geometry import carry_with_frame

#: how far (m) from a rope end the markers of the hand holding it may be: a jump rope's handle is
#: 12 cm long and its first marker half a spacing down the rope
HAND_REACH_M = 0.35
#: donor candidates per gap (the nearest character trajectories to the rope end at a)
MAX_DONORS = 6
#: a donor triangle is usable if its smallest height is at least this share of its longest side
MIN_TRIANGLE_SHAPE = 0.15
#: a hand is rigid: its triangle's sides may change by at most this share of the reach between a
#: and b (summed over the three; markers on skin move a little)
MAX_CHANGE = 0.1
#: weight of the changes of the distances to the rope end in the choice of the triangle: the end
#: marker swings on the rope beyond the grip, so they change some centimetres even on the right hand
REACH_WEIGHT = 0.25
#: trajectory-at-frame queries answered at a time (each compares with every point of its frame)
FIND_CHUNK = 1 << 14
#: gap frames (gaps x the batch's longest) handled at once: the memory is this x MAX_DONORS x 3 floats
BATCH_FRAMES = 1 << 15
#: every triple of MAX_DONORS candidates, (T, 3)
_TRIPLES = np.array(list(itertools.combinations(range(MAX_DONORS), 3)), np.int64)


@dataclass(frozen=True)
class CharacterPoints:
    """The capture's non-rope points and the character trajectory each belongs to.

    points: (N, 3) float32 session points; offsets: (F + 1,) int64 frame k's points are
    points[offsets[k]:offsets[k + 1]]; point_track: (N,) int32 character trajectory id (>= 0), -1
    noise, -2 rope (:func:`..character.link_character`); reach: file units, how far from a rope end
    the markers of the hand holding it can be.
    """

    points: np.ndarray
    offsets: np.ndarray
    point_track: np.ndarray
    reach: float

    def near(self, frames: np.ndarray, centres: np.ndarray):
        """Character points within reach of centres (G, 3) at frames (G,) -> (gap (P,), track (P,),
        distance (P,)), one row per trajectory point found."""
        counts = (self.offsets[frames + 1] - self.offsets[frames]).astype(np.int64)
        gap = np.repeat(np.arange(len(frames)), counts)
        first = np.repeat(self.offsets[frames].astype(np.int64) - np.cumsum(counts) + counts, counts)
        idx = first + np.arange(int(counts.sum()))
        track = self.point_track[idx]
        d = np.sqrt(((self.points[idx].astype(np.float64) - centres[gap]) ** 2).sum(axis=1))
        keep = (track >= 0) & (d <= self.reach)
        return gap[keep], track[keep].astype(np.int64), d[keep]

    def positions(self, track: np.ndarray, first: np.ndarray, last: np.ndarray, span: int):
        """(Q, span, 3) positions of trajectories track (Q,) at frames first .. first + span - 1, NaN
        where not seen or past last (Q,)."""
        out = np.full((len(track), span, 3), np.nan)
        frames = first[:, None] + np.arange(span)[None]
        inside = frames <= last[:, None]
        rows, cols = np.nonzero(inside)
        f = frames[rows, cols]
        tr = track[rows]
        for c0 in range(0, len(f), FIND_CHUNK):  # bounded memory: queries x points per frame
            c = slice(c0, c0 + FIND_CHUNK)
            found, idx = self._find(f[c], tr[c])
            out[rows[c][found], cols[c][found]] = self.points[idx[found]]
        return out

    def _find(self, frames: np.ndarray, track: np.ndarray):
        """(found (Q,) bool, point index (Q,)): the point of trajectory track at each frame (a
        trajectory has at most one point per frame)."""
        counts = (self.offsets[frames + 1] - self.offsets[frames]).astype(np.int64)
        if len(frames) == 0 or not counts.any():
            return np.zeros(len(frames), bool), np.zeros(len(frames), np.int64)
        width = int(counts.max())
        # a frame holds a few dozen points: compare each query with its frame's points
        cols = np.arange(width)[None]
        idx = np.minimum(self.offsets[frames].astype(np.int64)[:, None] + cols, len(self.point_track) - 1)
        match = (cols < counts[:, None]) & (self.point_track[idx] == track[:, None])
        found = match.any(axis=1)
        return found, idx[np.arange(len(frames)), match.argmax(axis=1)]


def fill(pos, kk, jj, a, b, character: CharacterPoints) -> np.ndarray:
    """(M, 3) estimates of trace jj at frame kk of two-sided gaps a < kk < b from the hand holding
    it; NaN rows where no rigid donor triangle is seen over the whole gap. pos (F, R, 3)."""
    out = np.full((len(kk), 3), np.nan)
    if len(kk) == 0:
        return out
    gaps, sample_gap = np.unique(np.stack((jj, a, b), axis=1), axis=0, return_inverse=True)
    sample_gap = sample_gap.ravel()
    span = gaps[:, 2] - gaps[:, 1] + 1
    order = np.argsort(span, kind="stable")
    local = np.full(len(gaps), -1)  # a gap's row in its batch
    start = 0
    while start < len(order):  # batches of similar length: the donors' paths are padded to the longest
        stop = start + 1
        while stop < len(order) and (stop + 1 - start) * span[order[stop]] <= BATCH_FRAMES:
            stop += 1
        batch = order[start:stop]
        local[:] = -1
        local[batch] = np.arange(len(batch))
        s = np.flatnonzero(local[sample_gap] >= 0)
        out[s] = _fill_gaps(pos, kk[s], local[sample_gap[s]], gaps[batch], character)
        start = stop
    return out


def _fill_gaps(pos, kk, sample_gap, gaps, character) -> np.ndarray:
    """(M, 3) :func:`fill` for samples kk (M,) of gaps (G, 3) = (trace, a, b), sample_gap (M,) the
    row of each sample's gap."""
    out = np.full((len(kk), 3), np.nan)
    gj, ga, gb = gaps.T
    donors, valid = _donors(pos, gj, ga, gb, character)  # (G, D) track ids, bool
    if not valid.any():
        return out
    g_count = len(gaps)
    rows, cols = np.nonzero(valid)
    span = int((gb - ga).max()) + 1
    track_pos = np.full((g_count, MAX_DONORS, span, 3), np.nan)
    track_pos[rows, cols] = character.positions(donors[rows, cols], ga[rows], gb[rows], span)
    seen_all = np.zeros((g_count, MAX_DONORS), bool)
    length = gb - ga
    t = np.arange(track_pos.shape[2])[None, None]
    finite = np.isfinite(track_pos[..., 0]) | (t > length[:, None, None])
    seen_all[rows, cols] = finite[rows, cols].all(axis=1)
    end_a, end_b = pos[ga, gj].astype(np.float64), pos[gb, gj].astype(np.float64)
    at_a = track_pos[:, :, 0]
    at_b = track_pos[np.arange(g_count), :, length]
    triple, ok = _best_triple(at_a, at_b, end_a, end_b, seen_all, MAX_CHANGE * character.reach)
    s = np.flatnonzero(ok[sample_gap])
    if len(s) == 0:
        return out
    g = sample_gap[s]
    tri = triple[g]  # (S, 3) donor slots
    k_off = kk[s] - ga[g]
    p_k = track_pos[g[:, None], tri, k_off[:, None]]  # (S, 3 donors, 3)
    p_a = at_a[g[:, None], tri]
    p_b = at_b[g[:, None], tri]
    w = (k_off / np.maximum(length[g], 1))[:, None]
    from_a = _carry(p_a, p_k, end_a[g])
    from_b = _carry(p_b, p_k, end_b[g])
    out[s] = (1.0 - w) * from_a + w * from_b
    return out


def _donors(pos, gj, ga, gb, character):
    """(G, MAX_DONORS) candidate trajectory ids per gap and (G, MAX_DONORS) bool valid: seen within
    reach of the rope end at a and at b, nearest at a first."""
    g_count = len(gj)
    donors = np.zeros((g_count, MAX_DONORS), np.int64)
    valid = np.zeros((g_count, MAX_DONORS), bool)
    gap_a, track_a, d_a = character.near(ga, pos[ga, gj].astype(np.float64))
    gap_b, track_b, _ = character.near(gb, pos[gb, gj].astype(np.float64))
    if len(gap_a) == 0 or len(gap_b) == 0:
        return donors, valid
    big = int(max(track_a.max(), track_b.max())) + 1
    at_b = np.isin(gap_a * big + track_a, gap_b * big + track_b)
    gap_a, track_a, d_a = gap_a[at_b], track_a[at_b], d_a[at_b]
    order = np.lexsort((d_a, gap_a))
    gap_a, track_a = gap_a[order], track_a[order]
    first = np.searchsorted(gap_a, gap_a, side="left")
    rank = np.arange(len(gap_a)) - first
    keep = rank < MAX_DONORS
    donors[gap_a[keep], rank[keep]] = track_a[keep]
    valid[gap_a[keep], rank[keep]] = True
    return donors, valid


def _best_triple(at_a, at_b, end_a, end_b, usable, max_change):
    """Per gap the donor triple (G, 3) slots that moves most rigidly with the rope end from a to b,
    and (G,) bool whether there is one. A triple is rigid if its three sides change by at most
    max_change (file units, summed) between a and b; the chosen one changes least in its sides and
    (with REACH_WEIGHT) its distances to the rope end. at_a / at_b (G, D, 3) donor positions at a
    and b, end_a / end_b (G, 3) the rope end's, usable (G, D)."""
    tri_a, tri_b = at_a[:, _TRIPLES], at_b[:, _TRIPLES]  # (G, T, 3, 3)
    ok = usable[:, _TRIPLES].all(axis=2)

    def sides(p):
        return np.stack([np.linalg.norm(p[:, :, i] - p[:, :, (i + 1) % 3], axis=2) for i in range(3)], axis=2)

    side_a, side_b = sides(tri_a), sides(tri_b)
    reach_a = np.linalg.norm(tri_a - end_a[:, None, None], axis=3)
    reach_b = np.linalg.norm(tri_b - end_b[:, None, None], axis=3)
    bend = np.abs(side_a - side_b).sum(axis=2)
    change = bend + REACH_WEIGHT * np.abs(reach_a - reach_b).sum(axis=2)
    area2 = np.linalg.norm(np.cross(tri_a[:, :, 1] - tri_a[:, :, 0], tri_a[:, :, 2] - tri_a[:, :, 0]), axis=2)
    longest = side_a.max(axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        shape = area2 / np.maximum(longest, 1e-12) / np.maximum(longest, 1e-12)  # smallest height / longest side
    ok &= (np.nan_to_num(shape) >= MIN_TRIANGLE_SHAPE) & (np.nan_to_num(bend, nan=np.inf) <= max_change)
    change = np.where(ok, np.nan_to_num(change, nan=np.inf), np.inf)
    best = change.argmin(axis=1)
    return _TRIPLES[best], ok.any(axis=1)


def _carry(p_from, p_to, point):
    """(S, 3): point (S, 3) carried rigidly with the donor triangle from p_from to p_to (S, 3, 3), NaN
    where a triangle is degenerate."""
    out, ok = carry_with_frame(p_from, p_to, point, about_centroid=True)
    out[~ok] = np.nan
    return out

"""Turn a RopeSelection into the rope's points at the init frame, with clear errors.

Automatic detection (no commercial tool has it) looks, at the init frame, for
the longest chain of points that (a) stay still over the init window and
(b) are evenly spaced along the chain (a rope's markers are taped at regular
intervals; a body's markers are not). It reports a confidence and refuses
when unsure instead of picking character markers.
"""

from __future__ import annotations

import numpy as np

from .chain import pairwise_distances
from .errors import TrackError
from .init_phase import MIN_MARKERS, follow_average

#: Auto detection: a point "moves little" when it stays within this of its window average.
AUTO_STILL_M = 0.05
#: ... chain edges whose length is within this fraction of the chain's spacing.
AUTO_SPACING_TOL = 0.2
#: ... refuse below this confidence.
AUTO_MIN_CONFIDENCE = 0.5


def init_frame_index(session, init_frame: int) -> int:
    """File frame number -> frame index, TrackError when the take has no such frame."""
    if session.n_frames == 0:
        raise TrackError("the session has no frames to track")
    try:
        return session.frame_index(int(init_frame))
    except KeyError:
        raise TrackError(
            f"init frame {init_frame} is not in the take (frames {int(session.frame_numbers[0])}.."
            f"{int(session.frame_numbers[-1])}): pass one of the file's frame numbers") from None


def select_points(session, selection, k0: int, res) -> tuple[np.ndarray, list[str]]:
    """RopeSelection -> ((R,) int64 indices into session.points at frame index k0, notes)."""
    frame_no = int(session.frame_numbers[k0])
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    notes: list[str] = []
    kind = selection.kind
    if kind == "ids":
        idx = _by_names(session, selection.names, k0)
    elif kind == "box":
        idx = _by_box(session, selection.box, k0)
    elif kind == "points":
        idx = np.unique(np.asarray(selection.point_indices, dtype=np.int64).ravel())
        bad = idx[(idx < o0) | (idx >= o1)]
        if len(bad):
            raise TrackError(f"selected point index {int(bad[0])} is not a point of init frame {frame_no} "
                             f"(its points are {o0}..{o1 - 1})")
    elif kind == "auto":
        idx, note = detect_rope(session, k0, res)
        notes.append(note)
    else:
        raise TrackError(f"unknown selection kind {kind!r}: use 'ids', 'box', 'points' or 'auto'")
    if len(idx) < MIN_MARKERS:
        raise TrackError(f"the selection has {len(idx)} marker(s) at frame {frame_no}; a rope needs at least "
                         f"{MIN_MARKERS}: select more rope markers")
    return idx, notes


def _by_names(session, names, k0: int) -> np.ndarray:
    frame_no = int(session.frame_numbers[k0])
    if not names:
        raise TrackError("no marker names given: pass the rope's names as written in the file")
    if session.fragment_ids is None:
        raise TrackError(f"{session.source or 'the session'} has no marker names/IDs: select the rope with a box "
                         f"or automatically")
    index = {name: i for i, name in enumerate(session.fragment_names)}
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    ids_here = session.fragment_ids[o0:o1]
    out = []
    for name in names:
        if name not in index:
            raise TrackError(f"unknown marker name {name!r}: no point in the take has it (names look like "
                             f"{session.fragment_names[0]!r})" if session.fragment_names else
                             f"unknown marker name {name!r}: the take has no names")
        hit = np.flatnonzero(ids_here == index[name])
        if len(hit) == 0:
            raise TrackError(f"marker {name!r} has no point at init frame {frame_no}: pick a frame where it "
                             f"is visible or leave it out")
        out.append(o0 + int(hit[0]))
    return np.unique(np.asarray(out, dtype=np.int64))


def _by_box(session, box, k0: int) -> np.ndarray:
    frame_no = int(session.frame_numbers[k0])
    box = np.asarray(box, dtype=np.float64).reshape(2, 3)
    lo, hi = box.min(axis=0), box.max(axis=0)
    pts = session.frame_points(k0)
    inside = np.all((pts >= lo) & (pts <= hi), axis=1)
    if not inside.any():
        raise TrackError(f"the box {lo.tolist()}..{hi.tolist()} holds no point at init frame {frame_no} "
                         f"(coordinates are in the file's units, {session.units})")
    return int(session.offsets[k0]) + np.flatnonzero(inside).astype(np.int64)


def detect_rope(session, k0: int, res) -> tuple[np.ndarray, str]:
    """Find the rope at frame index k0 -> ((R,) point indices, note with the confidence).

    Raises TrackError when no chain is found or the confidence is below
    AUTO_MIN_CONFIDENCE. Chains score markers × evenness (1 − CV/0.15 of their
    spacings); confidence = (markers: 0 at 2, 1 at ≥ 8) × (evenness) × (uniqueness:
    1 − score of the best disjoint other chain / this one's). A chain only grows
    through segments that turn less than AUTO_MAX_TURN, so a rope never continues
    into a body's scattered markers.
    """
    frame_no = int(session.frame_numbers[k0])
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    all_idx = np.arange(o0, o1, dtype=np.int64)
    if len(all_idx) < MIN_MARKERS:
        raise TrackError(f"automatic detection: frame {frame_no} has only {len(all_idx)} points")
    idx, pos = follow_average(session, all_idx, k0, res.init_window, res.units(res.gamma_m))
    seen = (idx >= 0).sum(axis=0)
    avg = pos.mean(axis=0)
    spread = np.sqrt(((pos - avg[None]) ** 2).sum(axis=2)).max(axis=0)
    still = (seen >= res.init_window - res.max_temp_markers) & (spread <= res.units(AUTO_STILL_M))
    cand = np.flatnonzero(still)
    if len(cand) < MIN_MARKERS:
        raise TrackError(f"automatic detection found no still chain of points at frame {frame_no}: choose an init "
                         f"frame where the rope hangs still, or select it with --select-ids/--select-box")
    p = avg[cand]
    dist = pairwise_distances(p)
    chains = _smooth_chains(p, dist, res.units(0.01))
    if not chains:
        raise TrackError(f"automatic detection found no evenly spaced chain of still points at frame {frame_no}: "
                         f"select the rope with --select-ids or --select-box")
    def score(c):  # markers × evenness: a long, regular chain
        return c[0] * max(0.0, 1.0 - c[5] / 0.15)

    chains.sort(key=lambda c: (score(c), c[0]), reverse=True)
    n_best, _, key, path, spacing, cv = chains[0]
    others = [c for c in chains if not set(c[2]) & set(key)]
    score_other = score(others[0]) if others else 0.0
    c_markers = min(1.0, (n_best - 2) / 6.0)
    c_even = max(0.0, 1.0 - cv / 0.15)
    c_unique = 1.0 - score_other / score(chains[0]) if score(chains[0]) > 0 else 0.0
    confidence = c_markers * c_even * c_unique
    note = (f"auto: {n_best} rope markers at frame {frame_no}, spacing {spacing * session.metres_per_unit:.3f} m "
            f"(CV {cv:.1%}), confidence {confidence:.2f} (markers {c_markers:.2f}, evenness {c_even:.2f}, "
            f"uniqueness {c_unique:.2f})")
    if confidence < AUTO_MIN_CONFIDENCE:
        raise TrackError(f"automatic detection is unsure at frame {frame_no} ({note}): select the rope with "
                         f"--select-ids or --select-box")
    return np.sort(all_idx[cand[path]]), note


#: Auto detection: consecutive rope segments turn by less than this (radians); a body's markers do not line up.
AUTO_MAX_TURN = np.radians(50.0)


def _smooth_chains(p: np.ndarray, dist: np.ndarray, min_spacing: float) -> list:
    """Chains of points with near-constant spacing and smooth turning, grown greedily.

    For each candidate spacing l (every point's nearest-neighbour distance), pairs
    within AUTO_SPACING_TOL·l of l are the allowed segments; from every allowed
    segment the chain grows at both ends by the allowed segment turning least
    (below AUTO_MAX_TURN). Returns tuples (n, -cv, key, path, mean spacing, cv).
    """
    n = len(p)
    d = dist + np.diag(np.full(n, np.inf))
    cands = np.sort(d.min(axis=1))
    spacings: list[float] = []
    for c in cands:
        if c > min_spacing and (not spacings or c > spacings[-1] * (1 + AUTO_SPACING_TOL / 2)):
            spacings.append(float(c))
    chains = []
    seen = set()
    for spacing in spacings:
        allowed = np.abs(d - spacing) <= AUTO_SPACING_TOL * spacing
        nbrs = [np.flatnonzero(allowed[i]) for i in range(n)]
        for i in range(n):
            for j in nbrs[i].tolist():
                if j < i:
                    continue
                path = [i, j]
                for _ in range(2):  # grow the tail, then (reversed) the other end
                    while True:
                        a, b = path[-2], path[-1]
                        u = p[b] - p[a]
                        best, best_turn = -1, AUTO_MAX_TURN
                        for c in nbrs[b].tolist():
                            if c in path:
                                continue
                            v = p[c] - p[b]
                            cosang = float(u @ v) / (np.linalg.norm(u) * np.linalg.norm(v))
                            turn = float(np.arccos(np.clip(cosang, -1.0, 1.0)))
                            if turn < best_turn:
                                best, best_turn = c, turn
                        if best < 0:
                            break
                        path.append(best)
                    path.reverse()
                key = tuple(sorted(path))
                if len(path) < MIN_MARKERS or key in seen:
                    continue
                seen.add(key)
                seg = dist[path[:-1], path[1:]]
                cv = float(seg.std() / seg.mean())
                chains.append((len(path), -cv, key, path, float(seg.mean()), cv))
    return chains

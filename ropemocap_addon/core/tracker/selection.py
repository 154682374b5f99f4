"""Turn a RopeSelection into the rope's points at the init frame, with clear errors.

Automatic detection (no commercial tool has it) follows the frame's points along their fragments over the
whole take and takes the longest chain of links (pairs seen moving together whose distance never exceeds one
rest spacing, regular along the chain) whose triples bend or stay a taut straight line (autodetect.py;
docs/tracker.md, "Auto-detect"). Where nothing moves, the frame's shape alone is judged (a chain of still,
evenly spaced points). It reports a confidence and refuses when unsure instead of picking character markers,
naming what it saw and what to do.
"""

from __future__ import annotations

import numpy as np

from .autodetect import MIN_CONFIDENCE, detect_chain, detect_moving_chain
from .errors import TrackError
from .init_phase import MIN_MARKERS, follow_average
from .tracklets import build as build_tracklets

#: Auto detection: a point "moves little" when it stays within this (m) of its window average.
AUTO_STILL_M = 0.05
#: ... refuse below this confidence (0..1, see autodetect.py for how it is made).
AUTO_MIN_CONFIDENCE = MIN_CONFIDENCE
#: Auto detection in the take's motion: each point followed along its fragment this long (s) before and
#: after the frame (a rope at rest and a standing person look alike at one instant)
MOTION_WINDOW_S = 1000.0
#: ... sampled at most this many frames in all
MOTION_SAMPLES = 200
#: ... a chain the motion shows is taken from this confidence (below it, the still detector judges the frame)
AUTO_MOTION_MIN_CONFIDENCE = 0.9
#: --init-frame auto: frames tried, spread over the take (each sees the whole take's motion; the frames
#: differ in which markers are seen there)
AUTO_FRAME_TRIES = 8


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


def fragment_window(session, k0: int, tracklets=None, window_s: float = MOTION_WINDOW_S,
                    samples: int = MOTION_SAMPLES):
    """The points of frame index k0 followed along their fragments -> ((P,) point indices, (W, P, 3) metres
    with NaN where a fragment is not there, row index of k0, the rows' rate in frames per second)."""
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    idx = np.arange(o0, o1, dtype=np.int64)
    if tracklets is None:
        tracklets = build_tracklets(session, 20.0 / session.metres_per_unit / max(session.fps, 1.0))
    half = max(1, int(round(window_s * session.fps)))
    lo, hi = max(0, k0 - half), min(session.n_frames - 1, k0 + half)
    stride = max(1, int(np.ceil((hi - lo + 1) / samples)))
    frames = np.unique(np.concatenate([np.arange(k0, lo - 1, -stride)[::-1], np.arange(k0, hi + 1, stride)]))
    w0 = int(np.searchsorted(frames, k0))
    chains = [_linked_fragments(session, tracklets, int(t), lo, hi) for t in tracklets.point_tracklet[idx].tolist()]
    traj = np.full((len(frames), len(idx), 3), np.nan)
    for j, chain in enumerate(chains):
        for t in chain:
            a, b = max(lo, int(tracklets.first[t])), min(hi, int(tracklets.last[t]))
            rows = np.flatnonzero((frames >= a) & (frames <= b))
            if len(rows):
                pi = tracklets.order[int(tracklets.start[t]) + frames[rows] - int(tracklets.first[t])]
                traj[rows, j] = session.points[pi]
    traj *= session.metres_per_unit
    traj[w0] = session.points[idx] * session.metres_per_unit
    return idx, traj, w0, session.fps / stride


#: following a point past its fragment's end: the next fragment must start within this (s) ...
LINK_GAP_S = 0.1
#: ... within this (m) of where the marker was, + LINK_SPEED_M_S per second of gap; and be the only one there
LINK_RADIUS_M = 0.03
LINK_SPEED_M_S = 1.0


def _linked_fragments(session, tracklets, t: int, lo: int, hi: int) -> list[int]:
    """Fragment t and the fragments that continue it over frames lo..hi across short gaps (a marker hidden
    for a moment comes back as a new fragment near where it was; taken only when it is the only candidate)."""
    if not hasattr(tracklets, "_by_first"):
        tracklets._by_first = np.argsort(tracklets.first, kind="stable")
        tracklets._by_last = np.argsort(tracklets.last, kind="stable")
    gap = max(1, int(round(LINK_GAP_S * session.fps)))
    m = session.metres_per_unit

    def pos(tt, at_end):
        i = int(tracklets.start[tt]) + (int(tracklets.length[tt]) - 1 if at_end else 0)
        return session.points[tracklets.order[i]].astype(np.float64) * m

    out = [t]
    for forward in (True, False):
        cur, used = t, {t}
        while True:
            edge = int(tracklets.last[cur]) if forward else int(tracklets.first[cur])
            if (forward and edge >= hi) or (not forward and edge <= lo):
                break
            if forward:
                keys = tracklets.first[tracklets._by_first]
                a, b = np.searchsorted(keys, edge + 1), np.searchsorted(keys, edge + gap, side="right")
                cand = tracklets._by_first[a:b]
            else:
                keys = tracklets.last[tracklets._by_last]
                a, b = np.searchsorted(keys, edge - gap), np.searchsorted(keys, edge - 1, side="right")
                cand = tracklets._by_last[a:b]
            cand = [int(c) for c in cand if int(c) not in used]
            if not cand:
                break
            x = pos(cur, forward)
            dist = np.array([np.linalg.norm(pos(c, not forward) - x) for c in cand])
            dt = np.array([abs(int(tracklets.first[c] if forward else tracklets.last[c]) - edge) for c in cand])
            near = dist <= LINK_RADIUS_M + LINK_SPEED_M_S * dt / session.fps
            if np.count_nonzero(near) != 1:
                break
            cur = cand[int(np.flatnonzero(near)[0])]
            used.add(cur)
            out.append(cur)
    return out


def _names(session, point_indices) -> str:
    if session.fragment_ids is None or not session.fragment_names:
        return ", ".join(f"point {int(i)}" for i in point_indices)
    out = []
    for i in point_indices:
        f = int(session.fragment_ids[i])
        out.append(session.fragment_names[f] if f >= 0 else f"point {int(i)}")
    return ", ".join(out)


def detect_rope(session, k0: int, res, tracklets=None) -> tuple[np.ndarray, str]:
    """Find the rope at frame index k0 -> ((R,) sorted point indices, note with the confidence).

    First in the take's motion (autodetect.detect_moving_chain: the frame's points followed along their
    fragments MOTION_WINDOW_S before and after it; docs/tracker.md, "Auto-detect"). When nothing around the
    frame moves, the still detector judges the frame's shape alone (autodetect.detect_chain, over the points
    that stay within AUTO_STILL_M through the init window). Raises TrackError saying what it saw (the best
    chain's markers and why it is not a rope) and what to do instead.
    """
    frame_no = int(session.frame_numbers[k0])
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    all_idx = np.arange(o0, o1, dtype=np.int64)
    if len(all_idx) < MIN_MARKERS:
        raise TrackError(f"automatic detection: frame {frame_no} has only {len(all_idx)} points: "
                         f"{_WHAT_TO_DO}")
    det = motion_detection(session, k0, tracklets)
    if det is not None and det.moved and det.confidence >= AUTO_MOTION_MIN_CONFIDENCE:
        found = np.sort(all_idx[det.path])
        # where the rope also hangs still, the frame's shape may carry it on past a marker the motion could
        # not judge (an end held taut with the hand keeps its shape): the still chain is taken when it holds
        # all of the moving one
        try:
            still, still_note, _still_det = _still_chain(session, k0, res, all_idx, None)
        except TrackError:
            still = None
        if still is not None and len(still) > len(found) and np.isin(found, still).all():
            return still, (_motion_note(det, frame_no) + f"; carried on to {len(still)} markers by the frame's "
                           f"shape ({still_note})")
        return found, _motion_note(det, frame_no)
    # not shown by the motion: the frame's shape alone, as strictly as before (the refusal says both), unless
    # it takes points whose shape the motion showed to be a body's
    idx, note = _detect_still(session, k0, res, all_idx, det)
    if det is not None and det.shown and np.isin(idx, all_idx[det.path]).any():
        raise TrackError(f"automatic detection is unsure at frame {frame_no}: in the take's motion the best "
                         f"chain ({_names(session, all_idx[det.path])}) is not surely a rope: {det.why_not()} "
                         f"({_motion_note(det, frame_no)}): {_WHAT_TO_DO}")
    return idx, note


def motion_detection(session, k0: int, tracklets=None):
    """autodetect.detect_moving_chain on the points of frame index k0 (or None: no chain of 3)."""
    _idx, traj, w0, rate = fragment_window(session, k0, tracklets)
    return detect_moving_chain(traj, w0, rate)


def _note(det, frame_no: int, terms: str) -> str:
    """The detection's note: markers, spacing, confidence and its terms (`terms` adds to them), remarks."""
    note = (f"auto: {len(det.path)} rope markers at frame {frame_no}, spacing {det.spacing_m:.3f} m, "
            f"confidence {det.confidence:.2f} (markers {det.markers_term:.2f}, regularity {det.regularity:.2f}, "
            f"uniqueness {det.uniqueness:.2f}{terms})")
    if det.remarks:
        note += "; " + "; ".join(det.remarks)
    return note


def _motion_note(det, frame_no: int) -> str:
    return _note(det, frame_no, f", motion {det.motion_term:.2f}: {det.n_bending} of {det.n_moving} moving bends "
                                f"change, {det.n_rigid} keep their shape; refused below {AUTO_MOTION_MIN_CONFIDENCE}")


def _detect_still(session, k0, res, all_idx, motion_det):
    idx, note, _det = _still_chain(session, k0, res, all_idx, motion_det)
    return idx, note


def _still_chain(session, k0, res, all_idx, motion_det):
    """The still detector at frame index k0 -> (point indices, note, its Detection); TrackError when unsure."""
    frame_no = int(session.frame_numbers[k0])
    saw = ""
    if motion_det is not None:
        saw = (f" (in the take's motion around this frame, the best chain, "
               f"{_names(session, all_idx[motion_det.path])}, is not surely a rope either: {motion_det.why_not()})")
    idx, pos = follow_average(session, all_idx, k0, res.init_window, res.units(res.gamma_m))
    seen = (idx >= 0).sum(axis=0)
    avg = pos.mean(axis=0)
    spread = np.sqrt(((pos - avg[None]) ** 2).sum(axis=2)).max(axis=0)
    still = (seen >= res.init_window - res.max_temp_markers) & (spread <= res.units(AUTO_STILL_M))
    cand = np.flatnonzero(still)
    if len(cand) < MIN_MARKERS:
        raise TrackError(f"automatic detection found no still chain of points at frame {frame_no} (only "
                         f"{len(cand)} of {len(all_idx)} points stay within {AUTO_STILL_M * 100:.0f} cm over the "
                         f"{res.init_window}-frame init window){saw}: choose an init frame where the rope hangs or "
                         f"lies still, or {_WHAT_TO_DO}")
    det = detect_chain(avg[cand] * session.metres_per_unit, session.up_index)
    if det is None:
        raise TrackError(f"automatic detection found no evenly spaced chain of still points at frame {frame_no}"
                         f"{saw}: {_WHAT_TO_DO}")
    note = _note(det, frame_no, f"; refused below {AUTO_MIN_CONFIDENCE}; nothing moves around this frame, judged "
                                f"on its shape alone")
    if det.confidence < AUTO_MIN_CONFIDENCE:
        raise TrackError(f"automatic detection is unsure at frame {frame_no}: the best chain "
                         f"({_names(session, all_idx[cand[det.path]])}) is not surely a rope ({note}){saw}: "
                         f"{_WHAT_TO_DO}")
    return np.sort(all_idx[cand[det.path]]), note, det


def auto_init_frame(session, params=None) -> tuple[int, str, np.ndarray]:
    """`--init-frame auto`: the rope found in the take's motion, at the frame where it is stillest with every
    one of its markers seen -> (frame number, note saying which and why, (R,) the rope's point indices at
    that frame). Raises TrackError (saying what it saw and what to do) when no tried frame shows a rope."""
    from .api import TrackParams
    from .params import resolve

    params = params or TrackParams()
    if session.n_frames == 0:
        raise TrackError("the session has no frames to track")
    jump = 20.0 / session.metres_per_unit / max(session.fps, 1.0)
    tracklets = build_tracklets(session, jump)
    res = resolve(params, session.fps, session.metres_per_unit, session.n_frames)
    win = res.init_window
    tries = np.unique(np.linspace(0, max(0, session.n_frames - win), AUTO_FRAME_TRIES).round().astype(int))
    found, best_refusal, refuted = [], None, {}
    for k in tries.tolist():
        o0 = int(session.offsets[k])
        det = motion_detection(session, k, tracklets)
        if det is None:
            continue
        if det.confidence < AUTO_MOTION_MIN_CONFIDENCE or not det.moved:
            if det.shown:
                refuted[k] = o0 + np.asarray(det.path)
            worst = best_refusal[1] if best_refusal else None
            if worst is None or (det.shown, det.confidence) > (worst.shown, worst.confidence):
                best_refusal = (k, det, o0)
            continue
        found.append((k, det, o0))
    if not found:
        # only when the motion judged no chain's shape anywhere (nothing rope-like moves) does the frame's
        # shape alone decide
        still = _still_init_frame(session, res, tries, refuted)
        if still is not None:
            return still
        if best_refusal is None:
            raise TrackError(f"automatic detection found no chain of points in {len(tries)} frames tried across the "
                             f"take: {_WHAT_TO_DO}")
        k, det, o0 = best_refusal
        at = int(session.frame_numbers[k])
        raise TrackError(f"automatic detection found no rope in {len(tries)} frames tried across the take: the best "
                         f"chain, at frame {at} ({_names(session, o0 + np.asarray(det.path))}), is not surely a rope: "
                         f"{det.why_not()} (confidence {det.confidence:.2f}): {_WHAT_TO_DO}")
    found = _agreed(found, tracklets)
    n_rope = max(len(d.path) for _k, d, _o in found)
    # the rope's markers are the fragments of a chain of all of them; while every one of those fragments
    # lasts, every marker is seen: the frame there whose init window moves least is the stillest
    best = None
    for k, det, o0 in found:
        if len(det.path) < n_rope:
            continue
        frags = tracklets.point_tracklet[o0 + np.asarray(det.path)]
        lo, last = int(tracklets.first[frags].max()), int(tracklets.last[frags].min())
        span = min(win, last - lo + 1)  # all of them seen together over this many frames (k among them)
        for c in sorted(set(range(lo, last - span + 2, max(1, span // 2))) | {min(k, last - span + 1)}):
            speed = _fragments_speed(session, tracklets, frags, c, span)
            if best is None or (span, -speed) > (best[5], -best[0]):
                best = (speed, c, k, det, frags, span)
    speed, c, k, det, frags, _span = best
    frame_no = int(session.frame_numbers[c])
    points = tracklets.order[tracklets.start[frags] + (c - tracklets.first[frags])].astype(np.int64)
    complete = sum(1 for _k, d, _o in found if len(d.path) >= n_rope)
    note = (f"init frame auto: frame {frame_no}, where the rope found ({n_rope} markers, every one seen) is "
            f"stillest: its markers move {speed * 100:.1f} cm/s on average over the {win}-frame init window "
            f"(the rope was found in the take's motion at {len(found)} of {len(tries)} frames tried, all of it at "
            f"{complete}; these markers at frame {int(session.frame_numbers[k])}, confidence {det.confidence:.2f})")
    return frame_no, note, np.sort(points)


def _agreed(found, tracklets):
    """The frames tried see the same rope: a point of one frame's chain whose fragment lasts through other
    frames where the rope was found too, but is in fewer than half of their chains, was taken there by mistake
    (a hand or body marker beside an end at that moment): it is left out of that chain."""
    sets = [(k, set(tracklets.point_tracklet[o0 + np.asarray(d.path)].tolist())) for k, d, o0 in found]
    out = []
    for (k, det, o0), (_k, _own) in zip(found, sets, strict=True):
        keep = []
        for i in det.path:
            f = int(tracklets.point_tracklet[o0 + i])
            others = [fs for kj, fs in sets if kj != k and tracklets.first[f] <= kj <= tracklets.last[f]]
            if not others or 2 * sum(f in fs for fs in others) >= len(others):
                keep.append(i)
        if len(keep) >= MIN_MARKERS:
            det.path = keep
            out.append((k, det, o0))
    return out or found


def _still_init_frame(session, res, tries, refuted):
    """No rope in the take's motion: the frames tried judged on their shape alone (the still detector, at
    frames where nothing moves) -> (frame number, note, point indices) of the most confident, or None.
    A still chain that takes a point of refuted[k] (a chain whose shape the motion showed to be a body's at
    frame index k) is no rope."""
    best = None
    for k in tries.tolist():
        o0, o1 = int(session.offsets[k]), int(session.offsets[k + 1])
        if o1 - o0 < MIN_MARKERS:
            continue
        try:
            idx, note, det = _still_chain(session, k, res, np.arange(o0, o1, dtype=np.int64), None)
        except TrackError:
            continue
        if k in refuted and np.isin(idx, refuted[k]).any():
            continue
        if best is None or det.confidence > best[0]:
            best = (det.confidence, k, idx, note)
    if best is None:
        return None
    _conf, k, idx, note = best
    frame_no = int(session.frame_numbers[k])
    return frame_no, (f"init frame auto: frame {frame_no}, where the still rope was found with the most confidence "
                      f"of {len(tries)} frames tried (nothing rope-like moves in the take): {note}"), np.sort(idx)


def rope_still_at(session, point_indices, k0: int, res) -> tuple[bool, str]:
    """Is the rope at `point_indices` (points of frame index k0) still there, as the init phase needs it?
    -> (every marker followed through the init window, all within AUTO_STILL_M of their average; why not)."""
    idx, pos = follow_average(session, np.asarray(point_indices, dtype=np.int64), k0, res.init_window,
                              res.units(res.gamma_m))
    lost = int(((idx < 0).sum(axis=0) > res.max_temp_markers).sum())
    spread = np.sqrt(((pos - pos.mean(axis=0)[None]) ** 2).sum(axis=2)).max(axis=0) * session.metres_per_unit
    moving = int((spread > AUTO_STILL_M).sum())
    if lost or moving:
        why = []
        if moving:
            why.append(f"{moving} of its {len(spread)} markers move more than {AUTO_STILL_M * 100:.0f} cm over the "
                       f"{res.init_window}-frame init window (up to {spread.max() * 100:.0f} cm)")
        if lost:
            why.append(f"{lost} are not seen through it")
        return False, " and ".join(why)
    return True, ""


def _fragments_speed(session, tracklets, frags, k0: int, window: int) -> float:
    """Mean speed (m/s) of fragments `frags` over frames k0 .. k0 + window - 1 (each alive through them)."""
    if window < 2:
        return 0.0
    speeds = []
    for tt in frags.tolist():
        s0 = int(tracklets.start[tt]) + k0 - int(tracklets.first[tt])
        pts = session.points[tracklets.order[s0:s0 + window]].astype(np.float64) * session.metres_per_unit
        speeds.append(float(np.linalg.norm(np.diff(pts, axis=0), axis=1).mean() * session.fps))
    return float(np.mean(speeds))


_WHAT_TO_DO = ("select the rope's markers yourself, at a frame where the rope hangs still (--select-ids NAME ... or "
               "--select-box X0 Y0 Z0 X1 Y1 Z1; in Blender lasso them and use Set Rope Markers from Selection)")

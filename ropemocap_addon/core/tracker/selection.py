"""Turn a RopeSelection into the rope's points at the init frame, with clear errors.

Automatic detection (no commercial tool has it) looks, at the init frame, for
the chain of points that (a) stay still over the init window and (b) are
evenly spaced along the chain, chords never longer than the spacing (a rope's
markers are taped at regular intervals; a body's markers sit in clusters at
varied distances): autodetect.py. It reports a confidence and refuses when
unsure instead of picking character markers.
"""

from __future__ import annotations

import numpy as np

from .autodetect import MIN_CONFIDENCE, detect_chain
from .errors import TrackError
from .init_phase import MIN_MARKERS, follow_average

#: Auto detection: a point "moves little" when it stays within this (m) of its window average.
AUTO_STILL_M = 0.05
#: ... refuse below this confidence (0..1, see autodetect.py for how it is made).
AUTO_MIN_CONFIDENCE = MIN_CONFIDENCE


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
    """Find the rope at frame index k0 -> ((R,) sorted point indices, note with the confidence).

    Candidates are the points of frame k0 that can be followed through the init
    window (res.init_window frames) and stay within AUTO_STILL_M of their
    average; among their averages `autodetect.detect_chain` finds the evenly
    spaced chain (see that module for the score and the confidence).
    Raises TrackError, saying what to do instead, when there are too few still
    points, no chain, or the confidence is below AUTO_MIN_CONFIDENCE.
    """
    frame_no = int(session.frame_numbers[k0])
    o0, o1 = int(session.offsets[k0]), int(session.offsets[k0 + 1])
    all_idx = np.arange(o0, o1, dtype=np.int64)
    if len(all_idx) < MIN_MARKERS:
        raise TrackError(f"automatic detection: frame {frame_no} has only {len(all_idx)} points: "
                         f"{_WHAT_TO_DO}")
    idx, pos = follow_average(session, all_idx, k0, res.init_window, res.units(res.gamma_m))
    seen = (idx >= 0).sum(axis=0)
    avg = pos.mean(axis=0)
    spread = np.sqrt(((pos - avg[None]) ** 2).sum(axis=2)).max(axis=0)
    still = (seen >= res.init_window - res.max_temp_markers) & (spread <= res.units(AUTO_STILL_M))
    cand = np.flatnonzero(still)
    if len(cand) < MIN_MARKERS:
        raise TrackError(f"automatic detection found no still chain of points at frame {frame_no} (only "
                         f"{len(cand)} of {len(all_idx)} points stay within {AUTO_STILL_M * 100:.0f} cm over the "
                         f"{res.init_window}-frame init window): choose an init frame where the rope hangs or lies "
                         f"still, or {_WHAT_TO_DO}")
    det = detect_chain(avg[cand] * session.metres_per_unit, session.up_index)
    if det is None:
        raise TrackError(f"automatic detection found no evenly spaced chain of still points at frame {frame_no}: "
                         f"{_WHAT_TO_DO}")
    note = (f"auto: {len(det.path)} rope markers at frame {frame_no}, spacing {det.spacing_m:.3f} m, "
            f"confidence {det.confidence:.2f} (markers {det.markers_term:.2f}, regularity {det.regularity:.2f}, "
            f"uniqueness {det.uniqueness:.2f}; refused below {AUTO_MIN_CONFIDENCE})")
    if det.remarks:
        note += "; " + "; ".join(det.remarks)
    if det.confidence < AUTO_MIN_CONFIDENCE:
        raise TrackError(f"automatic detection is unsure at frame {frame_no} ({note}): {_WHAT_TO_DO}")
    return np.sort(all_idx[cand[det.path]]), note


_WHAT_TO_DO = ("select the rope's markers yourself (--select-ids NAME ... or --select-box X0 Y0 Z0 X1 Y1 Z1; in "
               "Blender pick them and use Set Rope Markers from Selection)")

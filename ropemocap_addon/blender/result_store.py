"""Keep the tracker's last result and the animator's corrections inside the .blend, with the take.

Where: beside the take's points, as custom properties of the same Text datablock (session_store.py,
whose reasons hold here: packed in the .blend, undone and saved like any data, and no Custom Properties
panel to freeze on a long take). The result is the tracker's own output, *before* the corrections; what
the scene shows is ``core.corrections.apply(session, result, corrections)``, so a correction can be
undone, removed or re-applied after a re-track without anything being lost.

    _result_rope        (F*R*3,) float32  each trace's position per frame, file units/axes
    _result_status      (F*R,)  int32     OBSERVED / INVENTED
    _result_pidx        (F*R,)  int32     the observed point's index in the take's points, -1 invented
    _result_point_track (N,)    int32     per point: character trajectory, -1 noise, -2 rope
    _result_rest        (R-1,)  float64   rest spacing, file units
    _result_facts       JSON              traces, init frame, parameters, notes
    _corrections        JSON              core.corrections.dumps (the file the command line reads)

(point_trace is not stored: it is the inverse of _result_pidx.)
"""

from __future__ import annotations

import json

import numpy as np

from ..core import corrections as cx
from ..core.tracker.api import TrackResult
from . import session_store

STORE_VERSION = 1


def _text(take):
    text = session_store.find(take)
    if text is None:
        raise LookupError(f"the take '{take.name}' has no stored session data: import the capture file again")
    return text


def save_result(take, result: TrackResult) -> None:
    """Store `result` (the tracker's, uncorrected) for `take`, replacing the one stored before."""
    text = _text(take)
    f, r = result.rope_status.shape
    for key in [k for k in text.keys() if k.startswith("_result_")]:
        del text[key]  # an array assigned over one of another length corrupts the heap (Blender 5.0.1)
    text["_result_rope"] = np.ascontiguousarray(result.rope, dtype=np.float32).ravel()
    text["_result_status"] = result.rope_status.astype(np.int32).ravel()
    text["_result_pidx"] = result.rope_point_index.astype(np.int32).ravel()
    text["_result_point_track"] = np.asarray(result.point_track, dtype=np.int32)
    text["_result_rest"] = np.asarray(result.rest_spacing, dtype=np.float64)
    text["_result_facts"] = json.dumps({"version": STORE_VERSION, "frames": int(f), "traces": int(r),
                                        "init_frame": int(result.init_frame), "params": result.params,
                                        "notes": list(result.notes)}, default=str)


def has_result(take) -> bool:
    text = session_store.find(take)
    return text is not None and "_result_facts" in text


def load_result(take, session) -> TrackResult:
    """The stored (uncorrected) result for `take` and its `session`; LookupError when there is none."""
    text = _text(take)
    if "_result_facts" not in text:
        raise LookupError(f"the take '{take.name}' has not been tracked yet: press Track Rope first")
    facts = json.loads(text["_result_facts"])
    f, r = int(facts["frames"]), int(facts["traces"])
    if facts.get("version") != STORE_VERSION or f != session.n_frames:
        raise LookupError(f"the take '{take.name}''s stored tracking does not fit its points: press Track Rope again")
    pidx = np.array(np.asarray(text["_result_pidx"]), dtype=np.int64).reshape(f, r)
    point_trace = np.full(session.n_points, -1, dtype=np.int32)
    seen = pidx >= 0
    point_trace[pidx[seen]] = np.nonzero(seen)[1].astype(np.int32)
    rest = np.array(np.asarray(text["_result_rest"]), dtype=np.float64) if r > 1 else np.zeros(0)
    return TrackResult(
        frame_numbers=session.frame_numbers.copy(),
        rope=np.array(np.asarray(text["_result_rope"]), dtype=np.float32).reshape(f, r, 3),
        rope_status=np.array(np.asarray(text["_result_status"]), dtype=np.uint8).reshape(f, r),
        rope_point_index=pidx,
        point_trace=point_trace,
        point_track=np.array(np.asarray(text["_result_point_track"]), dtype=np.int32),
        rest_spacing=rest.reshape(max(r - 1, 0)),
        init_frame=int(facts["init_frame"]),
        params=dict(facts.get("params", {})),
        notes=list(facts.get("notes", [])),
    )


def load_corrections(take) -> list:
    """The take's stored corrections (oldest first); [] when it has none."""
    text = session_store.find(take)
    if text is None or "_corrections" not in text:
        return []
    return cx.loads(text["_corrections"], f"the corrections stored with take '{take.name}'")[0]


def save_corrections(take, corrections, traces: int | None = None) -> None:
    _text(take)["_corrections"] = cx.dumps(list(corrections), traces=traces, take=take.name)


def corrected(take, session):
    """(the stored result with the stored corrections applied, the uncorrected result, the corrections)."""
    raw = load_result(take, session)
    fixes = load_corrections(take)
    return cx.apply(session, raw, fixes, source=f"the corrections stored with take '{take.name}'"), raw, fixes

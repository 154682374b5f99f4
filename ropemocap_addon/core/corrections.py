"""The animator's fixes to a tracked take, as absolute statements about its points (pure Python + numpy).

A correction says what *is*, never what to change: "trace 3 is fragment 'Unlabeled 1036' on capture
frames 120-180", "that point is no rope marker", "trace 2 saw nothing real on frames 40-44". Applying
a list of them twice, or to a result that already agrees (after a re-track), changes nothing. Later
statements win over earlier ones where they disagree. A swap of two traces is recorded as the two
assignments it implies (each trace is the other's points from then on).

Point identity (it must survive a re-import of the same file, which gives new point indices):

* a take with fragment ids (Motive, C3D labels, ...): ``(capture frame, fragment name)`` -- the name the
  file gives the marker, e.g. "Unlabeled 1036"; one :class:`Assign` covers a whole run of frames of one
  fragment (on the frames of its span where the fragment has no point, the trace is not observed);
* a take without them: ``(capture frame, position)`` -- the point's file coordinates rounded to 0.01 mm
  (:func:`position_decimals`), found again as the nearest point of that frame within
  POSITION_TOLERANCE_M; such an Assign covers one frame.

Frames are the capture's own frame numbers (as the command line and the tracker's outputs write them),
traces are the tracker's trace numbers (0 = the higher rope end at the init frame).

:func:`apply` turns a tracker result plus corrections into the corrected result: a pinned sample is
forced onto its trace (any other trace that had that point loses it, and the point the trace had there is
let go to the character), a not-observed sample loses its point (to noise: a ghost taken as rope), a point
taken off the rope goes back to the character; then the corrected traces' samples that are now missing
are re-estimated by the tracker's own gap repair (:func:`..tracker.offline.gap_repair.repair_gaps`, from both
sides, whatever the method; the samples of the traces no correction touched keep their positions).

The JSON file (:func:`dumps` / :func:`load`)::

    {"format": "ropemocap-corrections", "version": 1, "traces": 8, "take": "jump_rope",
     "corrections": [
       {"op": "assign", "trace": 3, "from": 120, "to": 180, "fragment": "Unlabeled 1036"},
       {"op": "assign", "trace": 3, "from": 181, "to": 181, "xyz": [12.5, 1403.25, -3.5]},
       {"op": "unassign", "from": 200, "to": 260, "fragment": "Unlabeled 2004"},
       {"op": "not_observed", "trace": 2, "from": 40, "to": 44}]}
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .errors import CommandError
from .tracker.api import INVENTED, OBSERVED, TrackResult

FORMAT = "ropemocap-corrections"
#: bumped when the file's layout changes; :func:`loads` refuses others
VERSION = 1
#: a position identity matches the nearest point of its frame within this distance
POSITION_TOLERANCE_M = 1e-4
#: ... and is written rounded to this (a tenth of the tolerance)
POSITION_ROUNDING_M = 1e-5


class CorrectionError(CommandError):
    """A corrections file or statement that cannot be used; the message names it and says what to do."""


@dataclass(frozen=True)
class Assign:
    """Trace `trace` is this point on capture frames frame_from..frame_to (inclusive).

    fragment: the fragment's name (takes with fragment ids): on the span's frames where the fragment
    has no point, the trace is not observed. xyz: the point's file coordinates (takes without fragment
    ids; frame_from == frame_to)."""

    trace: int
    frame_from: int
    frame_to: int
    fragment: str | None = None
    xyz: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Unassign:
    """This point is no rope marker on frames frame_from..frame_to: it belongs to the character."""

    frame_from: int
    frame_to: int
    fragment: str | None = None
    xyz: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class NotObserved:
    """Trace `trace` saw no real marker on frames frame_from..frame_to (what it took there was a ghost)."""

    trace: int
    frame_from: int
    frame_to: int


Correction = Assign | Unassign | NotObserved
_OPS = {Assign: "assign", Unassign: "unassign", NotObserved: "not_observed"}


# --- describing -----------------------------------------------------------------------------------------

def describe(c: Correction) -> str:
    """One line for a person, e.g. "trace 4 = Unlabeled 1036, frames 120-180"."""
    span = f"frame {c.frame_from}" if c.frame_from == c.frame_to else f"frames {c.frame_from}-{c.frame_to}"
    fragment, xyz = getattr(c, "fragment", None), getattr(c, "xyz", None)
    what = fragment if fragment is not None else ("the point at " + ", ".join(f"{v:g}" for v in xyz) if xyz else "")
    if isinstance(c, Assign):
        return f"trace {c.trace + 1} = {what}, {span}"
    if isinstance(c, Unassign):
        return f"{what} off the rope, {span}"
    return f"trace {c.trace + 1} not observed, {span}"


# --- JSON -------------------------------------------------------------------------------------------------

def to_dict(c: Correction) -> dict:
    d = {"op": _OPS[type(c)]}
    if not isinstance(c, Unassign):
        d["trace"] = int(c.trace)
    d["from"], d["to"] = int(c.frame_from), int(c.frame_to)
    if getattr(c, "fragment", None) is not None:
        d["fragment"] = c.fragment
    if getattr(c, "xyz", None) is not None:
        d["xyz"] = [float(v) for v in c.xyz]
    return d


def dumps(corrections, *, traces: int | None = None, take: str = "") -> str:
    """The JSON text of `corrections` (a list), with the take's name and trace count for the reader."""
    doc = {"format": FORMAT, "version": VERSION}
    if traces is not None:
        doc["traces"] = int(traces)
    if take:
        doc["take"] = take
    doc["corrections"] = [to_dict(c) for c in corrections]
    return json.dumps(doc, indent=1)


def save(path, corrections, *, traces: int | None = None, take: str = "") -> None:
    from .atomic import atomic_file

    try:
        with atomic_file(path) as tmp:
            Path(tmp).write_text(dumps(corrections, traces=traces, take=take) + "\n", encoding="utf-8")
    except OSError as exc:
        raise CorrectionError(f"cannot write {path}: {exc.strerror or exc}") from None


def _int(d: dict, key: str, where: str) -> int:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or int(v) != v:
        raise CorrectionError(f"{where}: '{key}' must be a whole number, got {v!r}")
    return int(v)


def from_dict(d, where: str = "correction") -> Correction:
    """One statement from its JSON object; CorrectionError naming `where` and what is wrong."""
    if not isinstance(d, dict):
        raise CorrectionError(f"{where}: expected an object like {{\"op\": \"assign\", ...}}, got {d!r}")
    op = d.get("op")
    if op not in _OPS.values():
        raise CorrectionError(f"{where}: unknown op {op!r} (expected one of {', '.join(_OPS.values())})")
    frame_from, frame_to = _int(d, "from", where), _int(d, "to", where)
    if frame_to < frame_from:
        raise CorrectionError(f"{where}: 'to' ({frame_to}) is before 'from' ({frame_from})")
    if op == "not_observed":
        return NotObserved(_trace(d, where), frame_from, frame_to)
    fragment, xyz = d.get("fragment"), d.get("xyz")
    if (fragment is None) == (xyz is None):
        raise CorrectionError(f"{where}: give the point as either 'fragment' (its name in the file) or 'xyz' "
                              "(its file coordinates), not both or neither")
    if fragment is not None and not isinstance(fragment, str):
        raise CorrectionError(f"{where}: 'fragment' must be the fragment's name as text, got {fragment!r}")
    if xyz is not None:
        ok = isinstance(xyz, list) and len(xyz) == 3 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in xyz)
        if not ok:
            raise CorrectionError(f"{where}: 'xyz' must be three finite numbers, got {xyz!r}")
        if frame_from != frame_to:
            raise CorrectionError(f"{where}: a point given by 'xyz' is one frame's: 'from' and 'to' must be equal")
        xyz = tuple(float(v) for v in xyz)
    if op == "assign":
        return Assign(_trace(d, where), frame_from, frame_to, fragment, xyz)
    return Unassign(frame_from, frame_to, fragment, xyz)


def _trace(d, where):
    t = _int(d, "trace", where)
    if t < 0:
        raise CorrectionError(f"{where}: 'trace' must be 0 or more (0 = the rope's higher end), got {t}")
    return t


def loads(text: str, source: str = "corrections") -> tuple[list[Correction], dict]:
    """(corrections, facts {"traces", "take"}) from JSON text; CorrectionError naming `source`."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CorrectionError(f"{source}: not a corrections file: invalid JSON at line {exc.lineno}, column "
                              f"{exc.colno} ({exc.msg}); export it again from Blender (Rope Mocap > "
                              "Corrections > Export)") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise CorrectionError(f"{source}: not a corrections file (no \"format\": \"{FORMAT}\"); export one from "
                              "Blender (Rope Mocap > Corrections > Export)")
    if doc.get("version") != VERSION:
        raise CorrectionError(f"{source}: corrections file version {doc.get('version')!r}, this Rope Mocap reads "
                              f"version {VERSION}: export it again with this version")
    items = doc.get("corrections")
    if not isinstance(items, list):
        raise CorrectionError(f"{source}: 'corrections' must be a list of statements")
    out = [from_dict(d, f"{source}: correction {i + 1}") for i, d in enumerate(items)]
    return out, {"traces": doc.get("traces"), "take": doc.get("take", "")}


def load(path) -> list[Correction]:
    """The corrections in the JSON file `path`; CorrectionError (file, what is wrong, what to do)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CorrectionError(f"{path}: no such corrections file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CorrectionError(f"{path}: cannot read the corrections file ({exc})") from None
    return loads(text, str(path))[0]


# --- point identity ----------------------------------------------------------------------------------------

def position_decimals(metres_per_unit: float) -> int:
    """Decimals of a file coordinate that keep POSITION_ROUNDING_M (mm files: 2, metre files: 5)."""
    return max(0, int(math.ceil(-math.log10(POSITION_ROUNDING_M / metres_per_unit) - 1e-9)))


def point_identity(session, point_index: int) -> tuple[int, str | None, tuple | None]:
    """(capture frame, fragment name, None) or (capture frame, None, rounded xyz) of a session point."""
    k = int(np.searchsorted(session.offsets, point_index, side="right") - 1)
    frame = int(session.frame_numbers[k])
    if session.fragment_ids is not None and session.fragment_ids[point_index] >= 0:
        return frame, session.fragment_names[int(session.fragment_ids[point_index])], None
    dec = position_decimals(session.metres_per_unit)
    return frame, None, tuple(round(float(v), dec) for v in session.points[point_index])


def assignments_for(session, trace: int, frame_indices, point_indices) -> list[Assign]:
    """The Assign statements that say trace `trace` is point_indices (M,) at frame indices (M,):
    runs of consecutive frames of one fragment become one statement; points without a fragment one each."""
    out: list[Assign] = []
    for k, p in zip(np.asarray(frame_indices).tolist(), np.asarray(point_indices).tolist(), strict=True):
        frame, fragment, xyz = point_identity(session, int(p))
        last = out[-1] if out else None
        if (fragment is not None and last is not None and last.fragment == fragment
                and last.frame_to == int(session.frame_numbers[k - 1]) and k > 0):
            out[-1] = replace(last, frame_to=frame)
        else:
            out.append(Assign(int(trace), frame, frame, fragment, xyz))
    return out


def swap(session, result: TrackResult, trace_a: int, trace_b: int, k_from: int, k_to: int) -> list[Assign]:
    """The assignments of swapping traces a and b on frame indices k_from..k_to: each becomes the points the
    other observed there (a frame where one of them saw nothing swaps nothing: CorrectionError)."""
    ks = np.arange(int(k_from), int(k_to) + 1)
    pa, pb = result.rope_point_index[ks, trace_a], result.rope_point_index[ks, trace_b]
    both = (pa >= 0) & (pb >= 0)
    if not both.any():
        raise CorrectionError(f"traces {trace_a + 1} and {trace_b + 1} are never both observed in frames "
                              f"{int(session.frame_numbers[k_from])}-{int(session.frame_numbers[k_to])}: "
                              "swap them at a frame where both are seen")
    ks, pa, pb = ks[both], pa[both], pb[both]
    return assignments_for(session, trace_a, ks, pb) + assignments_for(session, trace_b, ks, pa)


def both_observed_run_end(result: TrackResult, trace_a: int, trace_b: int, k: int) -> int:
    """The last frame index of the run from k on where traces a and b are both observed (k - 1: not at k)."""
    both = (result.rope_status[:, trace_a] == OBSERVED) & (result.rope_status[:, trace_b] == OBSERVED)
    if not both[k]:
        return k - 1
    off = np.flatnonzero(~both[k:])
    return int(k + off[0] - 1) if len(off) else len(both) - 1


# --- applying ------------------------------------------------------------------------------------------------

class _Resolver:
    """Capture frame numbers and point identities -> frame and point indices of one session."""

    def __init__(self, session, source: str):
        self.session = session
        self.source = source
        self.names = {n: i for i, n in enumerate(session.fragment_names)} if session.fragment_ids is not None else {}
        self.tol = POSITION_TOLERANCE_M / session.metres_per_unit

    def frames(self, c, where) -> np.ndarray:
        numbers = self.session.frame_numbers
        lo, hi = int(np.searchsorted(numbers, c.frame_from)), int(np.searchsorted(numbers, c.frame_to, "right"))
        if lo >= hi:
            raise CorrectionError(f"{self.source}: {where} ({describe(c)}): no frame of the take in that span (it "
                                  f"covers capture frames {int(numbers[0])}-{int(numbers[-1])}): are these "
                                  "corrections for another take?")
        return np.arange(lo, hi)

    def points(self, c, ks, where) -> np.ndarray:
        """(len(ks),) point index of c's point at each frame index, -1 where it has none."""
        s = self.session
        out = np.full(len(ks), -1, dtype=np.int64)
        if c.fragment is not None:
            fid = self.names.get(c.fragment)
            if fid is None:
                raise CorrectionError(f"{self.source}: {where} ({describe(c)}): the take has no fragment named "
                                      f"{c.fragment!r}: are these corrections for another take?")
            lo, hi = int(s.offsets[ks[0]]), int(s.offsets[ks[-1] + 1])
            hits = lo + np.flatnonzero(s.fragment_ids[lo:hi] == fid)
            kk = np.searchsorted(s.offsets, hits, side="right") - 1
            first = np.r_[True, kk[1:] != kk[:-1]]  # a fragment twice in one frame: its first point
            out[kk[first] - ks[0]] = hits[first]
            return out
        k = int(ks[0])
        pts = s.points[s.offsets[k]:s.offsets[k + 1]].astype(np.float64)
        if len(pts):
            d = np.linalg.norm(pts - np.asarray(c.xyz), axis=1)
            i = int(np.argmin(d))
            if d[i] <= self.tol:
                out[0] = int(s.offsets[k]) + i
                return out
        raise CorrectionError(f"{self.source}: {where} ({describe(c)}): no point of frame {c.frame_from} there "
                              f"(within {POSITION_TOLERANCE_M * 1000:g} mm): are these corrections for another take?")


def apply(session, result: TrackResult, corrections, *, source: str = "corrections", repair: bool = True
          ) -> TrackResult:
    """The corrected result (a new TrackResult; `result` is not changed). See the module's docstring.

    CorrectionError when a statement does not fit the take (a frame span outside it, an unknown
    fragment, a trace it does not have), naming `source` and the statement."""
    corrections = list(corrections)
    if not corrections:
        return result
    r = result.n_traces
    pos = result.rope.copy()
    status = result.rope_status.copy()
    pidx = result.rope_point_index.copy()
    point_trace = result.point_trace.copy()
    point_track = result.point_track.copy()
    resolver = _Resolver(session, source)
    touched = np.zeros(r, dtype=bool)
    freed = np.zeros(session.n_points, dtype=bool)  # let go by the rope -> character
    ghost = np.zeros(session.n_points, dtype=bool)  # declared not rope by not_observed -> noise

    def drop_sample(ks, trace, to_ghost):
        had = pidx[ks, trace]
        had = had[had >= 0]
        point_trace[had] = -1
        (ghost if to_ghost else freed)[had] = True
        status[ks, trace] = INVENTED
        pidx[ks, trace] = -1
        touched[trace] = True

    def free_points(ks, pts):
        ok = pts >= 0
        ks, pts = ks[ok], pts[ok]
        owner = point_trace[pts]
        on = owner >= 0
        status[ks[on], owner[on]] = INVENTED
        pidx[ks[on], owner[on]] = -1
        touched[np.unique(owner[on])] = True
        point_trace[pts] = -1
        return ks, pts

    for i, c in enumerate(corrections):
        where = f"correction {i + 1}"
        if not isinstance(c, Unassign) and not 0 <= c.trace < r:
            raise CorrectionError(f"{source}: {where} ({describe(c)}): the take was tracked with {r} traces "
                                  f"(1-{r}): are these corrections for another selection of the rope?")
        ks = resolver.frames(c, where)
        if isinstance(c, NotObserved):
            drop_sample(ks, c.trace, to_ghost=True)
            continue
        pts = resolver.points(c, ks, where)
        if isinstance(c, Unassign):
            _ks, gone = free_points(ks, pts)
            freed[gone] = True
            ghost[gone] = False
            continue
        # Assign: the point leaves whatever trace had it, the trace lets go of what it had, then takes it
        drop_sample(ks, c.trace, to_ghost=False)
        kk, pp = free_points(ks, pts)
        status[kk, c.trace] = OBSERVED
        pidx[kk, c.trace] = pp
        pos[kk, c.trace] = session.points[pp]
        point_trace[pp] = c.trace
        freed[pp] = ghost[pp] = False
    now_rope = point_trace >= 0
    point_track[now_rope] = -2
    point_track[ghost & ~now_rope] = -1
    _to_character(session, point_track, freed & ~ghost & ~now_rope & (point_track == -2))
    out = replace(result, rope=pos, rope_status=status, rope_point_index=pidx, point_trace=point_trace,
                  point_track=point_track, notes=[*result.notes, f"corrections: {len(corrections)} applied"])
    if repair and touched.any():
        repair_touched(session, out, touched)
    return out


def _to_character(session, point_track: np.ndarray, let_go: np.ndarray) -> None:
    """Points the corrections took off the rope become character trajectories: one per fragment (or one
    per point where the take has no fragment ids), numbered after the tracker's."""
    idx = np.flatnonzero(let_go)
    if not len(idx):
        return
    start = int(point_track.max(initial=-1)) + 1
    if session.fragment_ids is not None:
        keys = session.fragment_ids[idx].astype(np.int64)
        keys = np.where(keys >= 0, keys, -1 - np.arange(len(idx)))
    else:
        keys = -1 - np.arange(len(idx))
    _u, inverse = np.unique(keys, return_inverse=True)
    point_track[idx] = start + inverse.astype(np.int32)


def repair_touched(session, result: TrackResult, touched: np.ndarray) -> None:
    """Re-estimate, in place, the invented samples of the traces `touched` (R,) bool with the tracker's gap
    repair; the other traces' samples are kept as they are."""
    from .tracker.offline.gap_repair import repair_gaps
    from .tracker.offline.hand_fill import HAND_REACH_M, CharacterPoints
    from .tracker.offline.rope_dynamics import RopeDynamics
    from .tracker.pipeline import lowest_rope_height
    from .tracker.state import RopeArrays

    f, r = result.rope_status.shape
    arrays = RopeArrays(0, r, 0)
    arrays.pos = result.rope.copy()
    arrays.status = result.rope_status
    arrays.pidx = result.rope_point_index
    arrays.point_trace = result.point_trace
    if not (arrays.status == OBSERVED).any(axis=0).all():
        # a trace with nothing observed has nothing to repair from: hold its last estimate
        keep = ~(arrays.status == OBSERVED).any(axis=0)
        touched = touched & ~keep
    dynamics = RopeDynamics.for_capture(session.fps, session.metres_per_unit, session.up_index,
                                        lowest_rope_height(arrays, session.up_index))
    character = CharacterPoints(session.points, session.offsets, result.point_track,
                                HAND_REACH_M / session.metres_per_unit)
    repair_gaps(arrays, np.asarray(result.rest_spacing, dtype=np.float64), dynamics=dynamics, character=character)
    redo = (result.rope_status == INVENTED) & touched[None, :]
    result.rope[redo] = arrays.pos[redo]


# --- tracking again from a frame on ---------------------------------------------------------------------------

def frames_from(session, k: int):
    """The take's frames k..F-1 as a Session of their own (point indices shifted by offsets[k])."""
    o = int(session.offsets[k])
    return replace(session, points=session.points[o:], offsets=session.offsets[k:] - o,
                   frame_numbers=session.frame_numbers[k:],
                   fragment_ids=None if session.fragment_ids is None else session.fragment_ids[o:],
                   warnings=[])


def retrack_from(session, result: TrackResult, k: int, params=None, progress=None, start=None) -> TrackResult:
    """Track frames k..F-1 again (both directions offline, within that range), started from the traces'
    points at frame index k in `start` (default `result`; the Blender layer passes the corrected result, so
    the new run starts from the corrected traces), and splice them after `result`'s frames 0..k-1 (a new
    result; the corrections are for the caller to apply again). Every trace must be observed at k in
    `start`; CorrectionError otherwise, naming the nearest frame where all are."""
    from .tracker import track
    from .tracker.api import RopeSelection

    start = result if start is None else start
    r = result.n_traces
    here = start.rope_point_index[k]
    if np.any(here < 0):
        missing = ", ".join(str(j + 1) for j in np.flatnonzero(here < 0)[:6])
        all_seen = np.flatnonzero((start.rope_status == OBSERVED).all(axis=1))
        hint = ""
        if len(all_seen):
            near = all_seen[np.argsort(np.abs(all_seen - k), kind="stable")[:1]]
            hint = (" (the nearest frame where every trace is seen: capture frame "
                    f"{int(session.frame_numbers[near[0]])})")
        raise CorrectionError(f"trace(s) {missing} have no real marker at capture frame "
                              f"{int(session.frame_numbers[k])}: re-tracking starts from every trace's marker, go to "
                              f"a frame where all are seen{hint}")
    o = int(session.offsets[k])
    part = frames_from(session, k)

    new = track(part, RopeSelection(kind="points", point_indices=here - o), int(session.frame_numbers[k]), params,
                progress=progress)
    if new.n_traces != r:
        raise CorrectionError(f"re-tracking from capture frame {int(session.frame_numbers[k])} kept {new.n_traces} of "
                              f"the {r} traces: use the default method (it keeps every marker)")
    first = new.rope_point_index[0]
    old_trace = {int(p): j for j, p in enumerate(here)}
    perm = np.array([old_trace.get(int(p) + o, -1) for p in first])  # new trace i is old trace perm[i]
    if np.any(perm < 0) or len(set(perm.tolist())) != r:
        raise CorrectionError("re-tracking lost a trace at its first frame: track the whole take again")
    inv = np.argsort(perm)  # old trace j is new trace inv[j]
    pos, status, pidx = result.rope.copy(), result.rope_status.copy(), result.rope_point_index.copy()
    pos[k:] = new.rope[:, inv]
    status[k:] = new.rope_status[:, inv]
    tail = new.rope_point_index[:, inv]
    pidx[k:] = np.where(tail >= 0, tail + o, -1)
    point_trace = result.point_trace.copy()
    point_trace[o:] = np.where(new.point_trace >= 0, perm[np.maximum(new.point_trace, 0)], -1)
    point_track = result.point_track.copy()
    shift = int(result.point_track[:o].max(initial=-1)) + 1
    point_track[o:] = np.where(new.point_track >= 0, new.point_track + shift, new.point_track)
    return replace(result, rope=pos, rope_status=status, rope_point_index=pidx, point_trace=point_trace,
                   point_track=point_track, timings={**result.timings, "retrack": new.timings.get("total", 0.0)},
                   notes=[*result.notes, f"re-tracked from capture frame {int(session.frame_numbers[k])}"])

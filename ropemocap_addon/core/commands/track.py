"""`track SESSION --out DIR --init-frame N (--select-ids ...|--select-box ...|--select-auto)`.

    python -m ropemocap_addon track take.csv --out out/take --init-frame 120 --select-ids "Unlabeled 1036" ...
    python -m ropemocap_addon track take.c3d --out out/take --init-frame 0 --select-box -500 800 -200 500 2000 200
    python -m ropemocap_addon track take.csv --out out/take --init-frame 60 --select-auto --method thesis

Writes DIR/rope_traces.csv (frame,trace,x,y,z,status: every frame × trace, rope
order, observed = the input point's own coordinates, or invented),
DIR/character.csv (frame,track,x,y,z: every point not taken as rope, track -1
= noise) and DIR/report.json. Frame numbers, box corners and coordinates are
the file's own. The three files are written into a fresh hidden folder beside
DIR that replaces DIR in one step when complete (core.atomic), so a failure or
a kill leaves the old three files or the new three, never a mix; DIR may hold
nothing else, since all of it is replaced.

The selection options and the writer are reusable: `add_selection_arguments`,
`selection_from_args`, `write_track_outputs`, `read_track_outputs`.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from .. import progress
from ..atomic import atomic_folder
from ..errors import CommandError
from ..tracker.api import INVENTED, OBSERVED, RopeSelection, TrackParams, TrackResult

ROPE_FILE = "rope_traces.csv"
CHARACTER_FILE = "character.csv"
REPORT_FILE = "report.json"
ROPE_HEADER = "frame,trace,x,y,z,status"
CHARACTER_HEADER = "frame,track,x,y,z"
OUTPUT_FILES = (ROPE_FILE, CHARACTER_FILE, REPORT_FILE)

#: The most markers a rope selection may hold. A rope is marked along its length, one marker every
#: 10 cm or more (closer, the capture system merges them); a 4 m rope so marked has 40. A selection
#: of more is not a rope but a body or a whole room (a full-body marker set alone has 40-60), and
#: would be tracked as that many "rope" traces.
MAX_ROPE_MARKERS = 40


def add_selection_arguments(parser: argparse.ArgumentParser) -> None:
    """--init-frame N and exactly one of --select-ids / --select-box / --select-auto."""
    parser.add_argument("--init-frame", type=_init_frame_arg, required=True, metavar="N|auto",
                        help="frame number (as in the file) where the rope hangs still and is selected; 'auto' "
                             "(with --select-auto): the frame where the rope found is stillest, all of it seen")
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--select-ids", nargs="+", metavar="NAME",
                       help="the rope markers' names at the init frame, as written in the file")
    group.add_argument("--select-box", nargs=6, type=float, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                       help="the rope markers are the points inside this box at the init frame (file units)")
    group.add_argument("--select-auto", action="store_true",
                       help="find the rope automatically (refuses when unsure)")


def _init_frame_arg(text: str):
    """--init-frame: a frame number, or 'auto'."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a frame number or 'auto', got {text!r}") from None


def resolve_init_frame(args, session, selection: RopeSelection, params=None):
    """The init frame number and selection: as given, or for `--init-frame auto` the frame the rope detection
    chooses and the rope's points there (selection.auto_init_frame) -> (frame number, RopeSelection, the note
    saying which frame and why, or None)."""
    if args.init_frame != "auto":
        return int(args.init_frame), selection, None
    from ..tracker.selection import auto_init_frame

    frame, note, points = auto_init_frame(session, params)
    return frame, RopeSelection(kind="points", point_indices=points), note


def selection_from_args(args, session=None) -> tuple[RopeSelection, int]:
    """Parsed selection options -> (RopeSelection, init frame number). With `session`, a box is
    also checked to hold no more than a rope's markers (:func:`check_rope_size`), and `--init-frame
    auto` is resolved to a frame number (without it, the init frame is returned as 'auto')."""
    if getattr(args, "init_frame", None) == "auto" and not getattr(args, "select_auto", False):
        raise CommandError("--init-frame auto chooses the frame where the rope found automatically is stillest: "
                           "use it with --select-auto, or give the frame number where you selected the rope")
    if getattr(args, "select_ids", None):
        names = list(args.select_ids)
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise CommandError(f"--select-ids names {', '.join(repr(n) for n in twice)} more than once: give each "
                               "rope marker once, in any order")
        if len(names) > MAX_ROPE_MARKERS:
            raise CommandError(f"--select-ids names {len(names)} markers, more than a rope has (at most "
                               f"{MAX_ROPE_MARKERS}: one every 10 cm along 4 m): select the rope's markers only")
        sel = RopeSelection(kind="ids", names=names)
    elif getattr(args, "select_box", None):
        box = np.asarray(args.select_box, dtype=np.float64)
        if not np.all(np.isfinite(box)):
            raise CommandError("--select-box needs six finite numbers X0 Y0 Z0 X1 Y1 Z1")
        sel = RopeSelection(kind="box", box=box.reshape(2, 3))
    elif getattr(args, "select_auto", False):
        sel = RopeSelection(kind="auto")
    else:
        raise CommandError("choose the rope with --select-ids, --select-box or --select-auto")
    if args.init_frame == "auto":
        if session is None:
            return sel, "auto"
        frame, sel, _note = resolve_init_frame(args, session, sel)
        return sel, frame
    if session is not None:
        check_rope_size(sel, int(args.init_frame), session)
    return sel, int(args.init_frame)


def check_rope_size(selection: RopeSelection, init_frame: int, session) -> None:
    """CommandError when a box holds more points at the init frame than a rope has markers."""
    if selection.kind != "box":
        return
    try:
        pts = session.frame_points(session.frame_index(init_frame))
    except KeyError:
        return  # the tracker says what is wrong with the init frame
    lo, hi = np.min(selection.box, axis=0), np.max(selection.box, axis=0)
    inside = int(np.count_nonzero(np.all((pts >= lo) & (pts <= hi), axis=1)))
    if inside > MAX_ROPE_MARKERS:
        raise CommandError(f"the box holds {inside} points at frame {init_frame}, more than a rope has markers (at "
                           f"most {MAX_ROPE_MARKERS}: one every 10 cm along 4 m): draw it around the rope only "
                           f"(the take has {len(pts)} points in that frame)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", metavar="SESSION", help="the capture file (Motive CSV, C3D, ...)")
    parser.add_argument("--out", required=True, metavar="DIR", help="folder to write the results into")
    add_selection_arguments(parser)
    add_tracker_arguments(parser)
    parser.add_argument("--corrections", metavar="FILE",
                        help="the animator's fixes exported from Blender (Rope Mocap > Corrections > Export, JSON): "
                             "applied to the tracked rope as constraints")


def add_tracker_arguments(parser) -> None:
    """The tracker's settings (read back by params_from_args); `build` offers the same ones."""
    parser.add_argument("--method", choices=("default", "thesis"), default="default",
                        help="default (both directions, gap repair) or the thesis's method as published")
    parser.add_argument("--online", action="store_true", help="causal tracking: forward from the init frame only")
    parser.add_argument("--gamma", type=float, metavar="METRES",
                        help="search radius around a predicted marker position, metres (default from the fps)")
    parser.add_argument("--max-temp-markers", type=int, metavar="K",
                        help="init: drop a marker missing in more than K frames of the init window")


def params_from_args(args) -> TrackParams:
    if args.gamma is not None and not (args.gamma > 0 and math.isfinite(args.gamma)):
        raise CommandError(f"--gamma must be a positive length in metres, got {args.gamma}")
    if args.max_temp_markers is not None and args.max_temp_markers < 0:
        raise CommandError(f"--max-temp-markers must be 0 or more, got {args.max_temp_markers}")
    return TrackParams(method=args.method, online=bool(args.online), gamma_m=args.gamma,
                       max_temp_markers=args.max_temp_markers)


def run(args) -> int:
    from .. import formats
    from ..tracker import TrackError, track

    params = params_from_args(args)
    selection, init_frame = selection_from_args(args)
    check_out_dir(args.out)  # before the long work, not after it
    corrections = None
    if getattr(args, "corrections", None):
        from ..corrections import load as load_corrections

        corrections = load_corrections(args.corrections)  # a bad file is refused before the long work
    session = formats.read(args.session)
    try:
        init_frame, selection, frame_note = resolve_init_frame(args, session, selection, params)
        check_rope_size(selection, init_frame, session)
        with progress.bar(desc=f"track {Path(args.session).name}") as bar:  # a bar on a terminal only
            result = track(session, selection, init_frame, params, progress=bar.fraction,
                           corrections=corrections)
    except TrackError as exc:  # the tracker's messages are about this take: name its file
        raise TrackError(f"{args.session}: {exc}") from None
    if frame_note:
        result.notes.insert(0, frame_note)
    out = write_track_outputs(result, session, args.out)
    obs = int(np.count_nonzero(result.rope_status == OBSERVED))
    print(f"{out}: {result.n_traces} rope traces over {session.n_frames} frames "
          f"({obs / max(1, result.rope_status.size):.1%} observed), "
          f"{int(result.point_track.max(initial=-1)) + 1} character trajectories")
    for note in result.notes:
        print(f"  {note}")
    return 0


# --- writing -----------------------------------------------------------------------


def _decimals(values: np.ndarray) -> int:
    """Decimals that print every float32 value so it reads back identical (at least 6)."""
    if values.size == 0:
        return 6
    big = float(np.max(np.abs(values)))
    half_ulp = float(np.spacing(np.float32(max(big, 1e-30)))) / 2
    return max(6, int(math.ceil(-math.log10(half_ulp))) if half_ulp < 1 else 6)


def _write_rows(fh, fmt_row: str, columns, chunk: int = 20000):
    """Write rows (one per index of the columns) with one %-format per chunk (fast, no numpy savetxt)."""
    n = len(columns[0])
    for a in range(0, n, chunk):
        b = min(n, a + chunk)
        cols = [c[a:b].tolist() for c in columns]
        flat = [v for row in zip(*cols, strict=True) for v in row]
        fh.write((fmt_row * (b - a)) % tuple(flat))


def longest_runs(flags: np.ndarray) -> np.ndarray:
    """(F, R) bool -> (R,) int64 longest run of True per column."""
    f, r = flags.shape
    out = np.zeros(r, dtype=np.int64)
    for j in range(r):
        x = np.concatenate(([0], flags[:, j].astype(np.int8), [0]))
        d = np.diff(x)
        starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        if len(starts):
            out[j] = int((ends - starts).max())
    return out


def check_out_dir(out_dir) -> Path:
    """The --out folder as a Path; CommandError when it cannot take the three files: no name
    ('', '.', '..': the outputs would land in a folder of other things), not a folder, or a
    folder holding files `track` did not write (it is replaced as a whole)."""
    out = Path(out_dir)
    if not str(out_dir).strip() or out.name in ("", ".", ".."):
        raise CommandError(f"--out {str(out_dir)!r} names no folder: give a new folder for the three result "
                           "files, e.g. --out out/take")
    if out.exists() and not out.is_dir():
        raise CommandError(f"{out} exists and is not a folder: choose another --out")
    if out.is_dir():
        foreign = sorted(p.name for p in out.iterdir() if p.name not in OUTPUT_FILES)
        if foreign:
            raise CommandError(f"{out} holds files 'track' did not write ({', '.join(foreign[:3])}"
                               f"{', ...' if len(foreign) > 3 else ''}): the folder is replaced as a whole so that "
                               "it is never half-written; move them out or choose another --out")
    return out


def write_track_outputs(result: TrackResult, session, out_dir) -> Path:
    """Write rope_traces.csv, character.csv and report.json as the folder `out_dir`, all or nothing:
    they go into a fresh folder beside it that replaces it in one step (core.atomic). Returns the folder."""
    t0 = time.perf_counter()
    out = check_out_dir(out_dir)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_folder(out, legacy_files=OUTPUT_FILES) as tmp:
            _write_all(result, session, tmp)
            report_path = tmp / REPORT_FILE
            report = json.loads(report_path.read_text())
            report["timings"]["write"] = time.perf_counter() - t0
            report_path.write_text(json.dumps(report, indent=2))
    except OSError as exc:
        raise CommandError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out


def _write_all(result: TrackResult, session, folder: Path) -> None:
    f, r = result.rope_status.shape
    frames = session.frame_numbers
    dec = _decimals(session.points)
    # rope: observed rows print the input point itself (not a copy that could drift)
    pos = result.rope.reshape(-1, 3).copy()
    pidx = result.rope_point_index.reshape(-1)
    obs = pidx >= 0
    pos[obs] = session.points[pidx[obs]]
    dec = max(dec, _decimals(pos))
    status = np.where(result.rope_status.reshape(-1) == OBSERVED, "observed", "invented")
    coord = f"%.{dec}f"
    with open(folder / ROPE_FILE, "w", newline="\n") as fh:
        fh.write(ROPE_HEADER + "\n")
        _write_rows(fh, f"%d,%d,{coord},{coord},{coord},%s\n",
                    [np.repeat(frames, r), np.tile(np.arange(r), f), pos[:, 0], pos[:, 1], pos[:, 2], status])
    # character: every point not taken as rope
    keep = np.flatnonzero(result.point_trace < 0)
    pframe = frames[np.searchsorted(session.offsets, keep, side="right") - 1]
    pts = session.points[keep]
    with open(folder / CHARACTER_FILE, "w", newline="\n") as fh:
        fh.write(CHARACTER_HEADER + "\n")
        _write_rows(fh, f"%d,%d,{coord},{coord},{coord}\n",
                    [pframe, result.point_track[keep], pts[:, 0], pts[:, 1], pts[:, 2]])
    inv = result.rope_status == INVENTED
    report = {
        "source": session.source,
        "frames": int(f),
        "first_frame": int(frames[0]) if f else None,
        "last_frame": int(frames[-1]) if f else None,
        "fps": float(session.fps),
        "units": session.units,
        "up_axis": session.up_axis,
        "traces": int(r),
        "init_frame": int(result.init_frame),
        "observed": int(np.count_nonzero(~inv)),
        "invented": int(np.count_nonzero(inv)),
        "observed_per_trace": (~inv).sum(axis=0).astype(int).tolist(),
        "invented_per_trace": inv.sum(axis=0).astype(int).tolist(),
        "longest_gap_per_trace": longest_runs(inv).astype(int).tolist(),
        "rest_spacing": [float(x) for x in result.rest_spacing],
        "character_trajectories": int(result.point_track.max(initial=-1)) + 1,
        "character_points": int(len(keep)),
        "noise_points": int(np.count_nonzero(result.point_track == -1)),
        "timings": {k: float(v) for k, v in result.timings.items()},
        "parameters": result.params,
        "notes": list(result.notes),
    }
    (folder / REPORT_FILE).write_text(json.dumps(report, indent=2))


# --- reading back ---------------------------------------------------------------------


def read_track_outputs(out_dir, session) -> TrackResult:
    """A TrackResult from a folder written by :func:`write_track_outputs` for `session`.

    Observed rope rows and character rows are matched back to the session's points
    by frame and exact coordinates. Raises CommandError when the folder does not fit the session.
    """
    folder = Path(out_dir)
    try:
        report = json.loads((folder / REPORT_FILE).read_text())
        rope = np.loadtxt(folder / ROPE_FILE, delimiter=",", skiprows=1, usecols=(0, 1, 2, 3, 4), ndmin=2)
        status_txt = np.loadtxt(folder / ROPE_FILE, delimiter=",", skiprows=1, usecols=(5,), dtype=str, ndmin=1)
        char = np.loadtxt(folder / CHARACTER_FILE, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError, KeyError) as exc:
        raise CommandError(f"{folder}: not a complete 'track' output folder ({exc})") from None
    f, r = session.n_frames, int(report["traces"])
    if len(rope) != f * r:
        raise CommandError(f"{folder}: {ROPE_FILE} has {len(rope)} rows, the session needs {f} frames × {r} traces")
    pos = rope[:, 2:5].astype(np.float32).reshape(f, r, 3)
    status = np.where(status_txt == "observed", OBSERVED, INVENTED).astype(np.uint8).reshape(f, r)
    point_trace = np.full(session.n_points, -1, dtype=np.int32)
    point_track = np.full(session.n_points, -2, dtype=np.int32)
    rows = np.flatnonzero(status.reshape(-1) == OBSERVED)
    pidx_flat = np.full(f * r, -1, dtype=np.int64)
    pidx_flat[rows] = _match_points(session, rope[rows, 0].astype(np.int64), pos.reshape(-1, 3)[rows], folder)
    point_trace[pidx_flat[rows]] = (rows % r).astype(np.int32)
    if len(char):
        ci = _match_points(session, char[:, 0].astype(np.int64), char[:, 2:5].astype(np.float32), folder)
        point_track[ci] = char[:, 1].astype(np.int32)
    return TrackResult(frame_numbers=session.frame_numbers.copy(), rope=pos, rope_status=status,
                       rope_point_index=pidx_flat.reshape(f, r), point_trace=point_trace, point_track=point_track,
                       rest_spacing=np.asarray(report.get("rest_spacing", []), dtype=np.float64),
                       init_frame=int(report["init_frame"]), params=report.get("parameters", {}),
                       timings=report.get("timings", {}), notes=report.get("notes", []))


def _match_points(session, frame_numbers, xyz, folder) -> np.ndarray:
    """Point indices of (frame number, float32 x, y, z) rows; CommandError when one is not in the session."""
    k = np.searchsorted(session.frame_numbers, frame_numbers)
    if np.any(k >= session.n_frames) or np.any(session.frame_numbers[np.minimum(k, session.n_frames - 1)]
                                               != frame_numbers):
        raise CommandError(f"{folder}: frame numbers do not match the session")
    def key(frame_index, pts):
        bits = np.ascontiguousarray(pts, dtype=np.float32).view(np.uint32).reshape(-1, 3).astype(np.uint64)
        with np.errstate(over="ignore"):
            return (frame_index.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
                    ^ bits[:, 0] * np.uint64(0xC2B2AE3D27D4EB4F)
                    ^ bits[:, 1] * np.uint64(0x165667B19E3779F9) ^ bits[:, 2])

    skey = key(session.point_frame_index, session.points)
    qxyz = np.ascontiguousarray(xyz, dtype=np.float32)
    qkey = key(k, qxyz)
    order = np.argsort(skey, kind="stable")
    sorted_keys = skey[order]
    lo = np.searchsorted(sorted_keys, qkey, side="left")
    hi = np.searchsorted(sorted_keys, qkey, side="right")
    out = np.full(len(qkey), -1, dtype=np.int64)
    one = (hi - lo) >= 1
    cand = order[np.minimum(lo, len(order) - 1)]
    exact = one & np.all(session.points[cand] == qxyz, axis=1)
    out[exact] = cand[exact]
    for i in np.flatnonzero(~exact & one):  # hash collisions: check the equal-key candidates
        for c in order[lo[i]:hi[i]]:
            if np.array_equal(session.points[c], qxyz[i]):
                out[i] = c
                break
    if np.any(out < 0):
        raise CommandError(f"{folder}: a row's coordinates are not a point of the session (another take?)")
    return out

"""`export TRACK_DIR --out FILE`: tracked trajectories for a skeleton solver.

    python -m ropemocap_addon track take.csv --out out/take --init-frame 120 --select-auto
    python -m ropemocap_addon export out/take --out out/take_character.c3d
    python -m ropemocap_addon export out/take --out out/take_rope.trc --what rope --observed-only
    python -m ropemocap_addon export out/take --session moved/take.csv --out body.csv --axes blender

TRACK_DIR is a folder written by `track SESSION --out TRACK_DIR`; the capture
file it was tracked from is found through its report.json (``--session``
gives it when it has moved). ``--what character`` (the default) writes the
character's trajectories, the markers a skeleton solver labels and solves;
``--what rope`` writes the rope traces (``--observed-only`` leaves the
tracker's invented positions out as gaps). The format follows FILE's
extension: .c3d, .trc (OpenSim) or .csv (Motive-style wide CSV). Coordinates
stay in the capture's own units and axes (``--axes file``, the default) or
are converted to Blender's metres, Z up (``--axes blender``). Trajectory
names: a labelled input keeps its labels; otherwise "Character_001"... and
"Rope_01"... (as the Blender scene names them).
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

import numpy as np

from ..errors import CommandError
from ..session import Session
from ..tracker.api import OBSERVED, TrackResult

#: Export formats by extension (the writers live in core.formats).
EXTENSIONS = (".c3d", ".trc", ".csv")
WHAT = ("character", "rope")
AXES = ("file", "blender")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("track_dir", metavar="TRACK_DIR", help="a folder written by 'track SESSION --out TRACK_DIR'")
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="output file: .c3d, .trc (OpenSim) or .csv (Motive-style wide CSV)")
    parser.add_argument("--session", metavar="SESSION",
                        help="the capture file TRACK_DIR was tracked from (default: the one its report.json names)")
    parser.add_argument("--what", choices=WHAT, default="character",
                        help="character trajectories (for a skeleton solver, default) or rope traces")
    parser.add_argument("--axes", choices=AXES, default="file",
                        help="keep the capture's units and axes (default) or write Blender's metres, Z up")
    parser.add_argument("--observed-only", action="store_true",
                        help="rope traces: leave invented positions out as gaps")
    parser.add_argument("--min-frames", type=int, default=1, metavar="N",
                        help="character: skip trajectories shorter than N frames (default 1: keep all)")


# --- track result -> labelled trajectory sessions ---------------------------------


def character_names(session: Session, point_track: np.ndarray, n_traj: int) -> list[str]:
    """Names for the C character trajectories.

    A trajectory keeps its input label when every one of its points carries
    the same fragment name and no other trajectory uses it (a labelled C3D
    stays labelled); otherwise it is "Character_NNN" (1-based, zero-padded, as the
    Blender character set names its empties).
    Un-indexed fragment IDs ("Unlabeled 1036") are never used as names: one
    physical marker appears under many of them.
    """
    default = [f"Character_{i + 1:03d}" for i in range(n_traj)]
    if session.fragment_ids is None or n_traj == 0:
        return default
    names = list(default)
    label_of: dict[int, str] = {}
    mask = point_track >= 0
    for traj, frag in _unique_pairs(point_track[mask], session.fragment_ids[mask]):
        if traj in label_of:
            label_of[traj] = ""  # two labels: not a labelled trajectory
        elif frag >= 0:
            label_of[traj] = session.fragment_names[frag]
        else:
            label_of[traj] = ""
    uses = Counter(label for label in label_of.values() if label)
    for traj, label in label_of.items():
        if label and uses[label] == 1 and not label.lower().startswith("unlabeled"):
            names[traj] = label
    return names


def _unique_pairs(a: np.ndarray, b: np.ndarray):
    if len(a) == 0:
        return []
    pairs = np.unique(np.stack([a.astype(np.int64), b.astype(np.int64)], axis=1), axis=0)
    return [(int(x), int(y)) for x, y in pairs]


def character_dense(session: Session, result: TrackResult, frames: tuple[int, int] | None = None) -> np.ndarray:
    """(F, C, 3) float32 character trajectories in file units/axes, NaN where absent; with `frames` = (k0, k1),
    only frame indices k0 .. k1 - 1: (k1 - k0, C, 3), C still every trajectory of the tracking (a long take
    made a stretch at a time never holds the whole take's index arrays)."""
    point_track = np.asarray(result.point_track)
    if point_track.shape != (session.n_points,):
        raise CommandError(f"the tracking has {point_track.shape[0]} points but {session.source or 'the session'} "
                           f"has {session.n_points}: was it made from this capture file?")
    n_traj = int(point_track.max()) + 1 if point_track.size and point_track.max() >= 0 else 0
    k0, k1 = (0, session.n_frames) if frames is None else (int(frames[0]), int(frames[1]))
    a, b = int(session.offsets[k0]), int(session.offsets[k1])
    track = point_track[a:b]  # the stretch's points
    frame = np.repeat(np.arange(k1 - k0, dtype=np.int64), np.diff(session.offsets[k0:k1 + 1]))  # row of each
    dense = np.full((k1 - k0, n_traj, 3), np.nan, dtype=np.float32)
    mine = np.flatnonzero(track >= 0)
    # a tracker never gives one trajectory two points in a frame; if it did, the first wins
    flat = frame[mine] * max(n_traj, 1) + track[mine]
    _, first = np.unique(flat, return_index=True)
    keep = mine[first]
    dense[frame[keep], track[keep]] = session.points[a + keep]
    return dense


def character_session(session: Session, result: TrackResult, min_frames: int = 1) -> Session:
    """The character trajectories as a labelled Session (fragment names = trajectory names),
    same frame numbers, rate, units and axes as `session`."""
    dense = character_dense(session, result)
    names = character_names(session, np.asarray(result.point_track), dense.shape[1])
    present = np.all(np.isfinite(dense), axis=2).sum(axis=0)
    keep = np.flatnonzero(present >= max(min_frames, 1))
    return _labelled(session, dense[:, keep], [names[i] for i in keep], what="character")


def rope_session(session: Session, result: TrackResult, observed_only: bool = False) -> Session:
    """The rope traces (trace 0 first) as a labelled Session named "Rope_01".."Rope_RR"."""
    rope = np.asarray(result.rope, dtype=np.float32).copy()
    if observed_only:
        rope[np.asarray(result.rope_status) != OBSERVED] = np.nan
    names = [f"Rope_{j + 1:02d}" for j in range(rope.shape[1])]
    return _labelled(session, rope, names, what="rope")


def _labelled(session: Session, dense: np.ndarray, names: list[str], what: str) -> Session:
    metadata = {k: v for k, v in session.metadata.items() if isinstance(v, str)}
    metadata["ropemocap_export"] = what
    return Session.from_dense(dense, names=names, frame_numbers=session.frame_numbers, fps=session.fps,
                              units=session.units, up_axis=session.up_axis, source=session.source,
                              metadata=metadata)


def to_blender_axes(labelled: Session) -> Session:
    """The same trajectories in Blender's metres, Z up (the `--axes blender` option)."""
    from .. import units

    points = units.file_to_blender(labelled.points, labelled.units, labelled.up_axis).astype(np.float32)
    return Session(points=points, offsets=labelled.offsets.copy(), frame_numbers=labelled.frame_numbers.copy(),
                   fps=labelled.fps, units="m", up_axis="Z", fragment_ids=labelled.fragment_ids,
                   fragment_names=list(labelled.fragment_names), source=labelled.source,
                   metadata=dict(labelled.metadata))


def export_session(session: Session, result: TrackResult, what: str = "character", axes: str = "file",
                   observed_only: bool = False, min_frames: int = 1) -> Session:
    """The labelled Session `export` writes: `what` in `WHAT`, `axes` in `AXES`."""
    if what not in WHAT:
        raise CommandError(f"--what must be one of {', '.join(WHAT)}, not {what!r}")
    if axes not in AXES:
        raise CommandError(f"--axes must be one of {', '.join(AXES)}, not {axes!r}")
    if what == "character":
        labelled = character_session(session, result, min_frames=min_frames)
    else:
        labelled = rope_session(session, result, observed_only=observed_only)
    return to_blender_axes(labelled) if axes == "blender" else labelled


def write_export(labelled: Session, out: str | Path) -> Path:
    """Write a labelled Session by extension (.c3d, .trc, .csv); returns the path written."""
    from .. import formats

    out = Path(out)
    if out.suffix.lower() not in EXTENSIONS:
        raise CommandError(f"{out}: unknown export format {out.suffix!r}; use one of {', '.join(EXTENSIONS)}")
    if labelled.n_points == 0:
        raise CommandError(f"{out}: nothing to export (no {labelled.metadata.get('ropemocap_export', '')} "
                           "trajectories were found)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        formats.write(labelled, out)  # all or nothing: a temporary file renamed when whole
    except ValueError as exc:
        raise CommandError(f"cannot write {out}: {exc}") from None
    except OSError as exc:
        raise CommandError(f"cannot write {out}: {exc.strerror or exc}") from None
    return out


# --- the command --------------------------------------------------------------------


def session_path_of(track_dir, given: str | None) -> Path:
    """The capture file a track folder was made from: `given`, else its report.json's source."""
    if given:
        return Path(given)
    report = Path(track_dir) / "report.json"
    try:
        source = json.loads(report.read_text(encoding="utf-8")).get("source") or ""
    except (OSError, ValueError) as exc:
        raise CommandError(f"{track_dir}: not a 'track' output folder ({report.name}: {exc}); "
                           "make one with 'track SESSION --out DIR'") from None
    if not source:
        raise CommandError(f"{report}: names no capture file; give it with --session SESSION")
    path = Path(source)
    if not path.is_absolute() and not path.exists():
        path = Path(track_dir) / source
    if not path.exists():
        raise CommandError(f"{report} was made from {source}, which is not there any more: "
                           "give the capture file with --session SESSION")
    return path


def run(args) -> int:
    from .. import formats
    from .track import read_track_outputs

    session = formats.read(session_path_of(args.track_dir, args.session))
    result = read_track_outputs(args.track_dir, session)
    labelled = export_session(session, result, what=args.what, axes=args.axes,
                              observed_only=args.observed_only, min_frames=args.min_frames)
    out = write_export(labelled, args.out)
    print(f"{out}: {len(labelled.fragment_names)} {args.what} trajectories, {labelled.n_frames} frames at "
          f"{labelled.fps:g} fps, {labelled.units}, {labelled.up_axis} up")
    return 0

"""Legacy OptiTrack CSV (Arena / Tracking Tools / early Motive, format 1.0 and 1.1): read only.

Every row says what it is in its first cell::

    comment,<free text>
    righthanded                              (or lefthanded)
    info,version,1.1
    info,framecount,250
    info,rigidbodycount,1
    rigidbody,<name>,<id>,<marker count>,...  (one definition row per rigid body)
    frame,<index>,<time s>,<rigid bodies K>,[id,x,y,z,qx,qy,qz,qw,yaw,pitch,roll] x K,
          <markers M>,[x,y,z,id,name] x M     (1.1; 1.0 has [x,y,z,id] x M)
    rigidbody,...                             (per-frame extra rows: ignored)

Each frame row lists a variable number of markers; a marker's ID (its name
when given, else the ID as written) is its fragment. A field holding "#" is a
missing value (the marker is dropped). Coordinates are metres, Y up. The file
gives no frame rate: it is taken from the time column (with a warning).
"""

from __future__ import annotations

from array import array
from pathlib import Path

import numpy as np

from ..session import ReadError, Session
from .text import (
    ABSURD_METRES,
    MAX_FRAME_NUMBER,
    build_session,
    check_values,
    is_number,
    open_capture,
    read_line,
    split_line,
)

FORMAT = "motive-legacy-csv"
RIGID_BODY_FIELDS = 11
KNOWN_VERSIONS = {"1.0", "1.1"}
ROW_TYPES = {"comment", "righthanded", "lefthanded", "info", "frame", "rigidbody", "trackable"}
#: Common capture rates: an estimate within 0.5 % of one of these is snapped to it.
COMMON_RATES = (25, 30, 50, 60, 100, 120, 180, 200, 240, 250, 360, 480, 500, 1000)


def read_motive_legacy_csv(path) -> Session:
    """Read a legacy row-typed OptiTrack CSV (see module doc).

    The file is read a line at a time and every marker goes straight into typed
    arrays (float32 coordinates, int32 IDs), so memory stays near the session's
    own size instead of a Python object per value.
    """
    path = Path(path)
    warnings_out: list[str] = []
    info: dict[str, str] = {}
    handed = "right"
    take = _Take()
    per_marker = None
    with open_capture(path) as stream:
        lineno = 0
        while True:
            raw = read_line(stream, path, lineno + 1)
            lineno += 1
            if not raw:
                break
            row = _cells(raw, path, lineno)
            if not row:
                continue
            kind = row[0].strip().lower()
            if kind == "info" and len(row) >= 3:
                info[row[1].strip().lower()] = row[2].strip()
            elif kind == "lefthanded":
                handed = "left"
            elif kind == "frame":
                if per_marker is None:
                    per_marker = 4 if info.get("version", "") == "1.0" else 5
                _read_frame_row(path, row, lineno, per_marker, take)
            elif kind not in ROW_TYPES and kind:
                raise ReadError(path, f"unknown row type {row[0][:30]!r}: a legacy OptiTrack CSV has only "
                                      "comment/righthanded/info/frame/rigidbody rows", line=lineno, column=1)
    version = info.get("version", "")
    if version and version not in KNOWN_VERSIONS:
        warnings_out.append(f"unknown legacy format version {version!r}: read as 1.1; check the result")
    if handed == "left":
        warnings_out.append("the file says its coordinates are left-handed: they are kept as written")
    frames = np.frombuffer(take.frame_index, dtype=np.float64)
    _check_frames(path, frames, take.frame_time, take.frame_line)
    points = np.frombuffer(take.xyz, dtype=np.float32).reshape(-1, 3)
    counts = np.frombuffer(take.counts, dtype=np.int64)
    declared = info.get("framecount", "")
    if declared.isdigit() and int(declared) != len(counts):
        warnings_out.append(f"the header says {declared} frames but the file has {len(counts)} frame rows")
    fps = _estimate_fps(frames, np.frombuffer(take.frame_time, dtype=np.float64), warnings_out)
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    if not len(counts):
        warnings_out.append("the file has no frame rows: the session is empty")
    return build_session(path, points=points, offsets=offsets, frame_numbers=frames.astype(np.int64), fps=fps,
                         units="m", up_axis="Y", fragment_ids=np.frombuffer(take.ids, dtype=np.int32),
                         fragment_names=list(take.index), source=str(path), format=FORMAT, format_version=version,
                         metadata={k: v for k, v in info.items()}, warnings=warnings_out)


class _Take:
    """What the frame rows give, in typed arrays (4 bytes a coordinate, not a Python float each)."""

    def __init__(self):
        self.frame_index, self.frame_time = array("d"), array("d")
        self.frame_line, self.counts = array("q"), array("q")
        self.xyz, self.ids = array("f"), array("i")
        self.index: dict[str, int] = {}


def _cells(raw: bytes, path, lineno: int) -> list[str]:
    """The cells of one line (UTF-8; a BOM on the first line is dropped)."""
    if b"\x00" in raw:
        raise ReadError(path, "the file holds binary data (NUL bytes): it is not a CSV export", line=lineno)
    try:
        text = raw.decode("utf-8-sig" if lineno == 1 else "utf-8")
    except UnicodeDecodeError:
        raise ReadError(path, "the file is not UTF-8 text: save it as UTF-8", line=lineno) from None
    return split_line(text.rstrip("\r\n"), path, lineno)


def _read_frame_row(path, row, lineno, per_marker, take: _Take) -> None:
    """Append one frame row and its markers to `take`."""
    def number(col, kind=float):
        try:
            return kind(row[col])
        except IndexError:
            raise ReadError(path, f"the frame row ends early (no field {col + 1}): the file is truncated or "
                                  "damaged; re-export it", line=lineno) from None
        except ValueError:
            raise ReadError(path, f"field {row[col][:30]!r} is not a number", line=lineno, column=col + 1) from None

    take.frame_index.append(number(1))
    take.frame_time.append(number(2))
    take.frame_line.append(lineno)
    n_bodies = number(3, int)
    if n_bodies < 0:
        raise ReadError(path, "negative rigid body count", line=lineno, column=4)
    col = 4 + RIGID_BODY_FIELDS * n_bodies
    n_markers = number(col, int)
    if n_markers < 0:
        raise ReadError(path, "negative marker count", line=lineno, column=col + 1)
    col += 1
    fields = row[col:]
    while fields and not fields[-1].strip():
        fields = fields[:-1]  # trailing empty cells
    if len(fields) == 4 * n_markers and per_marker == 5 and n_markers:
        per_marker = 4  # 1.0 layout in a file that does not say so
    if len(fields) != per_marker * n_markers and not (per_marker == 5 and len(fields) == 5 * n_markers - 1):
        raise ReadError(path, f"the frame row announces {n_markers} markers but has {len(fields)} marker fields "
                              f"(expected {per_marker} per marker): the file is truncated or damaged",
                        line=lineno)
    kept = 0
    for m in range(n_markers):
        f = fields[m * per_marker:(m + 1) * per_marker]
        if any("#" in c for c in f[:3]):
            continue  # '#' marks a missing value
        first_col = col + m * per_marker + 1
        try:
            xyz = (float(f[0]), float(f[1]), float(f[2]))
        except ValueError:
            bad = next(k for k in range(3) if not is_number(f[k]))
            raise ReadError(path, f"field {f[bad][:30]!r} is not a number", line=lineno,
                            column=first_col + bad) from None
        # checked before the float32 store, which would turn an absurd value into inf
        if not (abs(xyz[0]) <= ABSURD_METRES and abs(xyz[1]) <= ABSURD_METRES and abs(xyz[2]) <= ABSURD_METRES):
            check_values(path, np.asarray(xyz), "m", line_of=lambda i: lineno,
                         column_of=lambda i, c=first_col: c + i)
        name = f[4].strip() if per_marker == 5 and len(f) > 4 and f[4].strip() else f[3].strip()
        take.xyz.extend(xyz)
        take.ids.append(take.index.setdefault(name, len(take.index)))
        kept += 1
    take.counts.append(kept)


def _check_frames(path, frames, times, lines):
    """Frame indices whole, within 2^53 and increasing; times finite (each error names its row's line)."""
    line_of = np.frombuffer(lines, dtype=np.int64)
    bad = np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)) | (np.abs(frames) >= MAX_FRAME_NUMBER))
    if len(bad):
        raise ReadError(path, f"frame index {frames[bad[0]]:g} is not a whole number below 2^53: the file is "
                              "damaged; fix or re-export it", line=int(line_of[bad[0]]), column=2)
    steps = np.diff(frames)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise ReadError(path, f"frame {int(frames[k])} follows frame {int(frames[k - 1])}: frame indices must "
                              "increase", line=int(line_of[k]), column=2)
    bad = np.flatnonzero(~np.isfinite(np.frombuffer(times, dtype=np.float64)))
    if len(bad):
        raise ReadError(path, "a frame time is not a finite number", line=int(line_of[bad[0]]), column=3)


def _estimate_fps(frames, times, warnings_out) -> float:
    if len(frames) >= 2 and times[-1] > times[0]:
        fps = float((frames[-1] - frames[0]) / (times[-1] - times[0]))
        snapped = min(COMMON_RATES, key=lambda r: abs(r - fps))
        if abs(snapped - fps) <= 0.005 * snapped:
            fps = float(snapped)
        warnings_out.append(f"legacy CSV gives no frame rate: {fps:g} fps from the time column")
        return fps
    warnings_out.append("legacy CSV gives no frame rate and too few frames to tell: assumed 120 fps")
    return 120.0

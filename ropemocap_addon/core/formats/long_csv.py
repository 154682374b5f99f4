"""Plain long CSV: one point per row, ``frame,time,x,y,z[,name]``.

Optional leading comment lines carry what the columns cannot::

    # ropemocap long csv: fps=120 units=mm up_axis=Y
    frame,time,x,y,z,name
    0,0.000000,12.500000,1500.000000,-3.250000,Unlabeled 1036
    0,0.000000,40.000000,1480.000000,2.000000,

Rows of one frame are consecutive; frames increase. An empty name means the
point has no fragment ID. Without comments: fps from the frame and time
columns, units "m" and up axis "Y" (with a warning each).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..session import UNIT_TO_METRES, UP_AXES, ReadError, Session
from .text import check_frame_numbers, check_values, decode_line, is_number, read_capture_bytes

FORMAT = "long-csv"
HEADER = ["frame", "time", "x", "y", "z", "name"]


def read_long_csv(path) -> Session:
    """Read a long CSV (see module doc). Points (N, 3) float32 in the stated units."""
    path = Path(path)
    warnings_out: list[str] = []
    raw = read_capture_bytes(path)
    lines = raw.splitlines()
    facts: dict[str, str] = {}
    k = 0
    while k < len(lines) and lines[k].lstrip().startswith(b"#"):
        text = decode_line(lines[k], path, k + 1)
        for word in text.lstrip("#").replace(":", " ").split():
            if "=" in word:
                key, _, value = word.partition("=")
                facts[key.strip().lower()] = value.strip()
        k += 1
    if k >= len(lines):
        raise ReadError(path, "no 'frame,time,x,y,z' header row: the file is empty or only comments")
    header_line = k + 1
    header = [c.strip().lower() for c in next(csv.reader([decode_line(lines[k], path, header_line)]))]
    if header[:5] != HEADER[:5]:
        raise ReadError(path, f"the header row must start frame,time,x,y,z (got {','.join(header[:5])!r})",
                        line=header_line)
    has_name = len(header) > 5 and header[5] == "name"
    n_cols = 6 if has_name else 5
    body = b"\n".join(lines[k + 1:])
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = header_line + 1 + body[: exc.start].count(b"\n")
        raise ReadError(path, "the file is not UTF-8 text: save it as UTF-8", line=line) from None
    frames_col, coords, names, point_rows = [], [], [], []
    for i, row in enumerate(csv.reader(io.StringIO(text))):
        lineno = header_line + 1 + i
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) < 5 or len(row) > n_cols:
            raise ReadError(path, f"row has {len(row)} cells, the header has {n_cols}: fix or re-export",
                            line=lineno)
        empty_frame = not (row[2].strip() or row[3].strip() or row[4].strip())
        try:
            frame = float(row[0])
            xyz = None if empty_frame else (float(row[2]), float(row[3]), float(row[4]))
        except ValueError:
            col = next(c for c in (0, 2, 3, 4) if not is_number(row[c]))
            raise ReadError(path, f"cell {row[col][:40]!r} is not a number", line=lineno, column=col + 1) from None
        frames_col.append((frame, lineno))
        if xyz is None:  # a frame without points: "frame,time,,,"
            continue
        point_rows.append(len(frames_col) - 1)
        coords.append(xyz)
        names.append(row[5] if has_name and len(row) > 5 else "")
    units = facts.get("units", "")
    if units not in UNIT_TO_METRES:
        if units:
            raise ReadError(path, f"unknown units={units!r} in the comment line: use m, cm or mm", line=1)
        units = "m"
        warnings_out.append("the file does not say its units (# units=...): assumed metres")
    up_axis = facts.get("up_axis", "Y").upper()
    if up_axis not in UP_AXES:
        raise ReadError(path, f"unknown up_axis={up_axis!r}: use X, Y or Z", line=1)
    frame_values = np.array([f for f, _ in frames_col], dtype=np.float64)
    line_of_row = np.array([ln for _, ln in frames_col], dtype=np.int64)
    points = np.asarray(coords, dtype=np.float64).reshape(-1, 3)
    point_rows_a = np.asarray(point_rows, dtype=np.int64)
    check_values(path, points, units, line_of=lambda i: int(line_of_row[point_rows_a[i // 3]]),
                 column_of=lambda i: 3 + i % 3)
    if len(frame_values) and (np.any(frame_values != np.round(frame_values)) or np.any(np.diff(frame_values) < 0)):
        bad = np.flatnonzero((frame_values != np.round(frame_values)) |
                             np.r_[False, np.diff(frame_values) < 0])[0]
        raise ReadError(path, "frame numbers must be whole and rows sorted by frame", line=int(line_of_row[bad]),
                        column=1)
    frame_numbers, inverse = np.unique(frame_values.astype(np.int64), return_inverse=True)
    counts = np.bincount(inverse.reshape(-1)[point_rows_a], minlength=len(frame_numbers))
    check_frame_numbers(path, frame_numbers.astype(np.float64), header_line + 1)
    fps = _fps(path, facts, frame_values, lines, k, warnings_out)
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    index: dict[str, int] = {}
    ids = np.array([index.setdefault(n, len(index)) if n else -1 for n in names], dtype=np.int32)
    return Session(points=points, offsets=offsets, frame_numbers=frame_numbers, fps=fps, units=units,
                   up_axis=up_axis, fragment_ids=ids if has_name else None,
                   fragment_names=list(index) if has_name else [], source=str(path), format=FORMAT,
                   format_version="", metadata={}, warnings=warnings_out)


def _fps(path, facts, frame_values, lines, k, warnings_out) -> float:
    if "fps" in facts:
        try:
            fps = float(facts["fps"])
        except ValueError:
            raise ReadError(path, f"fps={facts['fps']!r} is not a number", line=1) from None
        if not (np.isfinite(fps) and fps > 0):
            raise ReadError(path, f"fps={facts['fps']!r} must be positive", line=1)
        return fps
    # No comment: from the first and last rows' frame and time.
    rows = list(csv.reader([lines[k + 1].decode("utf-8", "replace"), lines[-1].decode("utf-8", "replace")]))
    try:
        (f0, t0), (f1, t1) = (float(rows[0][0]), float(rows[0][1])), (float(rows[1][0]), float(rows[1][1]))
    except (ValueError, IndexError):
        f0 = f1 = t0 = t1 = 0.0
    if f1 > f0 and t1 > t0:
        fps = (f1 - f0) / (t1 - t0)
        warnings_out.append(f"no '# fps=' comment: frame rate {fps:.3f} from the frame and time columns")
        return round(fps, 3)
    warnings_out.append("no '# fps=' comment and too few frames to tell: assumed 120 fps")
    return 120.0


def write_long_csv(session: Session, path) -> None:
    """Write one point per row: frame,time,x,y,z,name (6 decimals, time = frame / fps).

    A frame without points is written as one row with empty x,y,z so that the
    frame range survives a round trip."""
    names = session.fragment_names
    ids = session.fragment_ids
    counts = session.counts
    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write(f"# ropemocap long csv: fps={float(session.fps)!r} units={session.units} "
                  f"up_axis={session.up_axis}\n")
        out.write(",".join(HEADER) + "\n")
        block = 5000
        for a in range(0, session.n_frames, block):
            b = min(a + block, session.n_frames)
            lo, hi = int(session.offsets[a]), int(session.offsets[b])
            pts = session.points[lo:hi].astype(np.float64).tolist()
            if ids is None:
                labels = [""] * (hi - lo)
            else:
                labels = [names[i] if i >= 0 else "" for i in ids[lo:hi].tolist()]
            rows = []
            j = 0
            for fr, n in zip(session.frame_numbers[a:b].tolist(), counts[a:b].tolist(), strict=True):
                t = f"{fr / session.fps:.6f}"
                if n == 0:
                    rows.append(f"{fr},{t},,,,\n")
                for x, y, z in pts[j:j + n]:
                    rows.append(f"{fr},{t},{x:.6f},{y:.6f},{z:.6f},{_quote(labels[j])}\n")
                    j += 1
            out.write("".join(rows))


def _quote(name: str) -> str:
    if any(c in name for c in ',"\n\r'):
        return '"' + name.replace('"', '""') + '"'
    return name

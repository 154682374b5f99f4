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
from pathlib import Path

import numpy as np

from ..session import UNIT_TO_METRES, UP_AXES, ReadError, Session
from .cells import CHUNK_BYTES, iter_line_chunks, parse_chunk
from .text import PointCollector, check_frame_values, check_values, decode_line, is_number, open_capture, read_line

FORMAT = "long-csv"
HEADER = ["frame", "time", "x", "y", "z", "name"]
#: Names wider than this are taken one by one (the vectorised gather costs rows x width bytes).
WIDE_NAME_BYTES = 256


def read_long_csv(path, chunk_bytes: int = CHUNK_BYTES) -> Session:
    """Read a long CSV (see module doc). Points (N, 3) float32 in the stated units.

    The rows are parsed a chunk of lines at a time (core.formats.cells) straight
    into the output arrays, so memory stays near the float32 points, their
    fragment IDs and one chunk, however long the take.
    """
    path = Path(path)
    warnings_out: list[str] = []
    with open_capture(path) as stream:
        facts, has_name, header_line = _read_header(stream, path)
        units = _units(path, facts, warnings_out)
        up_axis = facts.get("up_axis", "Y").upper()
        if up_axis not in UP_AXES:
            raise ReadError(path, f"unknown up_axis={up_axis!r}: use X, Y or Z", line=1)
        names = _Names(path)
        collector = PointCollector()
        first = last = None  # (frame, time text) of the first and the last row: the rate without a comment
        for buf, line, truncated in iter_line_chunks(stream, path, header_line + 1, chunk_bytes):
            parse = _quoted_rows if b'"' in buf else _plain_rows  # quotes: a name with a comma in it
            rows = parse(buf, path, line, has_name, truncated)
            _check_order(path, rows.frames, line, last[0] if last else None)
            check_values(path, rows.xyz, units, line_of=lambda i, r=rows, ln=line: ln + int(r.point_row[i // 3]),
                         column_of=lambda i: 3 + i % 3)
            new_run = np.diff(rows.frames, prepend=np.nan) != 0  # a run of rows with one frame number
            run_of_row = np.cumsum(new_run) - 1
            counts = np.bincount(run_of_row[rows.point_row], minlength=int(new_run.sum()))
            ids = names.ids(rows.names, line, rows.point_row) if has_name else None
            collector.add(rows.xyz.astype(np.float32), ids, counts, rows.frames[new_run].astype(np.int64))
            first = first or (rows.frames[0], rows.times[0])
            last = (rows.frames[-1], rows.times[-1])
    points, offsets, chunk_frames, ids = collector.build()
    frame_numbers, offsets = _merge_runs(chunk_frames, np.diff(offsets))
    if has_name and ids is None:
        ids = np.zeros(0, np.int32)
    return Session(points=points, offsets=offsets, frame_numbers=frame_numbers,
                   fps=_fps(path, facts, first, last, warnings_out), units=units, up_axis=up_axis,
                   fragment_ids=ids if has_name else None, fragment_names=names.names if has_name else [],
                   source=str(path), format=FORMAT, format_version="", metadata={}, warnings=warnings_out)


def _read_header(stream, path):
    """-> (facts of the comment lines, whether there is a name column, the header row's line number)."""
    facts: dict[str, str] = {}
    lineno = 0
    while True:
        raw = read_line(stream, path, lineno + 1)
        lineno += 1
        if not raw:
            raise ReadError(path, "no 'frame,time,x,y,z' header row: the file is empty or only comments")
        if not raw.lstrip().startswith(b"#"):
            break
        text = decode_line(raw, path, lineno)
        for word in text.lstrip("#").replace(":", " ").split():
            if "=" in word:
                key, _, value = word.partition("=")
                facts[key.strip().lower()] = value.strip()
    header = [c.strip().lower() for c in next(csv.reader([decode_line(raw, path, lineno)]), [])]
    if header[:5] != HEADER[:5]:
        raise ReadError(path, f"the header row must start frame,time,x,y,z (got {','.join(header[:5])!r})",
                        line=lineno)
    return facts, len(header) > 5 and header[5] == "name", lineno


def _units(path, facts, warnings_out) -> str:
    units = facts.get("units", "")
    if units in UNIT_TO_METRES:
        return units
    if units:
        raise ReadError(path, f"unknown units={units!r} in the comment line: use m, cm or mm", line=1)
    warnings_out.append("the file does not say its units (# units=...): assumed metres")
    return "m"


class _Rows:
    """One chunk's rows: frames (R,) float64; per point row: point_row (P,) index into the rows,
    xyz (P, 3) float64, names (P,) bytes or None; times: the first and last row's time text."""

    def __init__(self, frames, point_row, xyz, names, times):
        self.frames, self.point_row, self.xyz, self.names, self.times = frames, point_row, xyz, names, times


def _plain_rows(buf: bytes, path, line: int, has_name: bool, truncated: bool) -> _Rows:
    """The rows of a chunk without quotes, parsed by numpy (cells.parse_chunk); time and name are text."""
    n_cols = 6 if has_name else 5
    chunk = parse_chunk(buf, path, line, n_cols, ragged=True, truncated=truncated,
                        text_cols=(1, 5) if has_name else (1,), min_cols=5)
    n = chunk.n_rows
    rows, cols, values = chunk.rows, chunk.cols, chunk.values
    is_frame = cols == 0
    if int(is_frame.sum()) != n:
        have = np.zeros(n, dtype=bool)
        have[rows[is_frame]] = True
        raise ReadError(path, "the frame cell is empty: every row needs its frame number",
                        line=line + int(np.flatnonzero(~have)[0]), column=1)
    frames = values[is_frame]
    is_xyz = (cols >= 2) & (cols <= 4)
    per_row = np.bincount(rows[is_xyz], minlength=n)
    partial = np.flatnonzero((per_row != 0) & (per_row != 3))
    if len(partial):
        r = int(partial[0])
        have = set(cols[is_xyz & (rows == r)].tolist())
        col = next(c for c in (2, 3, 4) if c not in have)
        raise ReadError(path, "cell '' is not a number: a point needs all of x, y, z (leave all three empty for "
                              "a frame without points)", line=line + r, column=col + 1)
    point_row = np.flatnonzero(per_row == 3)
    xyz = values[is_xyz].reshape(-1, 3)  # cells come row by row, x y z in order
    names = None
    text_rows, text_cols = chunk.text_rows, chunk.text_cols
    if has_name:
        k = np.flatnonzero(text_cols == 5)
        slot = np.searchsorted(point_row, text_rows[k])  # names of rows without a point are dropped
        on_point = (slot < len(point_row)) & (point_row[np.minimum(slot, len(point_row) - 1)] == text_rows[k])
        k, slot = k[on_point], slot[on_point]
        names = _gather(chunk, k, slot, len(point_row))
    times = [b"", b""]
    k_time = np.flatnonzero(text_cols == 1)
    for j, r in ((0, 0), (1, n - 1)):
        hit = k_time[text_rows[k_time] == r]
        times[j] = chunk.text(int(hit[0])) if len(hit) else b""
    return _Rows(frames, point_row, xyz, names, times)


def _gather(chunk, k: np.ndarray, slot: np.ndarray, n_points: int) -> np.ndarray:
    """(n_points,) fixed-width bytes: the text cells `k` of `chunk` at points `slot`, b"" elsewhere.

    One fancy-indexing gather for the whole chunk instead of a Python slice per row."""
    start, end = chunk.text_start[k], chunk.text_end[k]
    width = int((end - start).max(initial=0))
    if width > WIDE_NAME_BYTES:
        out = np.zeros(n_points, dtype=f"S{width}")
        out[slot] = [chunk.text(int(i)) for i in k]
        return out
    raw = np.frombuffer(chunk.buf, dtype=np.uint8)
    offsets = np.arange(max(width, 1))
    grid = raw[np.minimum(start[:, None] + offsets, len(raw) - 1)]
    grid[offsets >= (end - start)[:, None]] = 0
    out = np.zeros(n_points, dtype=f"S{max(width, 1)}")
    out[slot] = np.ascontiguousarray(grid).view(f"S{max(width, 1)}").reshape(-1)
    return out


def _quoted_rows(buf: bytes, path, line: int, has_name: bool, truncated: bool) -> _Rows:
    """The rows of a chunk with quoted cells, split by the csv module (slow, but only where quotes are)."""
    n_cols = 6 if has_name else 5
    frames, point_row, xyz, names = [], [], [], []
    lines = buf.split(b"\n")[:-1]
    for r, raw in enumerate(lines):
        lineno = line + r
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise ReadError(path, "the line is not UTF-8 text: save the file as UTF-8", line=lineno) from None
        row = next(csv.reader([text]), [])
        if len(row) < 5 or len(row) > n_cols:
            raise ReadError(path, f"row has {len(row)} cells, the header has {n_cols}: fix or re-export",
                            line=lineno)
        cells = [row[0], row[2], row[3], row[4]]
        bad = next((c for c, v in zip((0, 2, 3, 4), cells, strict=True) if v.strip() and not is_number(v)), None)
        if bad is not None or not row[0].strip():
            col = 0 if bad is None else bad
            raise ReadError(path, f"cell {row[col][:40]!r} is not a number", line=lineno, column=col + 1)
        frames.append(float(row[0]))
        filled = [bool(v.strip()) for v in cells[1:]]
        if any(filled) and not all(filled):
            col = 2 + filled.index(False)
            raise ReadError(path, "cell '' is not a number: a point needs all of x, y, z", line=lineno,
                            column=col + 1)
        if all(filled):
            point_row.append(r)
            xyz.append([float(v) for v in cells[1:]])
            names.append(row[5].encode("utf-8") if has_name and len(row) > 5 else b"")
    times = [_time_cell(lines[0]), _time_cell(lines[-1])]
    return _Rows(np.asarray(frames, dtype=np.float64), np.asarray(point_row, dtype=np.int64),
                 np.asarray(xyz, dtype=np.float64).reshape(-1, 3), np.asarray(names, dtype=object), times)


def _time_cell(raw: bytes) -> bytes:
    cells = raw.split(b",")
    return cells[1] if len(cells) > 1 else b""


class _Names:
    """Fragment names in order of first appearance, and their IDs per point (-1: no name)."""

    def __init__(self, path):
        self.path = path
        self.names: list[str] = []
        self._index: dict[bytes, int] = {b"": -1}

    def ids(self, names: np.ndarray, line: int, point_row: np.ndarray) -> np.ndarray:
        uniq, first, inverse = np.unique(names.astype("S") if len(names) else np.zeros(0, "S1"),
                                         return_index=True, return_inverse=True)
        code = np.empty(len(uniq), dtype=np.int32)
        for u in np.argsort(first, kind="stable").tolist():  # new names numbered as they first appear
            key = bytes(uniq[u])
            if key not in self._index:
                try:
                    self.names.append(key.decode("utf-8"))
                except UnicodeDecodeError:
                    raise ReadError(self.path, "a name is not UTF-8 text: save the file as UTF-8",
                                    line=line + int(point_row[first[u]]), column=6) from None
                self._index[key] = len(self.names) - 1
            code[u] = self._index[key]
        return code[inverse.reshape(-1)]


def _check_order(path, frames: np.ndarray, line: int, previous) -> None:
    """Frame numbers whole and within range, and rows sorted by frame (one frame's rows together)."""
    check_frame_values(path, frames, line)
    before = -np.inf if previous is None else previous
    down = np.flatnonzero(np.diff(frames, prepend=before) < 0)
    if len(down):
        raise ReadError(path, "frame numbers must be whole and rows sorted by frame", line=line + int(down[0]),
                        column=1)


def _merge_runs(frames: np.ndarray, counts: np.ndarray):
    """Frame numbers and offsets with the runs split between two chunks joined again."""
    new = np.ones(len(frames), dtype=bool)
    new[1:] = frames[1:] != frames[:-1]
    run = np.cumsum(new) - 1
    merged = np.bincount(run, weights=counts, minlength=int(new.sum())).astype(np.int64)
    offsets = np.zeros(len(merged) + 1, dtype=np.int64)
    np.cumsum(merged, out=offsets[1:])
    return frames[new], offsets


def _fps(path, facts, first, last, warnings_out) -> float:
    if "fps" in facts:
        try:
            fps = float(facts["fps"])
        except ValueError:
            raise ReadError(path, f"fps={facts['fps']!r} is not a number", line=1) from None
        if not (np.isfinite(fps) and fps > 0):
            raise ReadError(path, f"fps={facts['fps']!r} must be positive", line=1)
        return fps
    # No comment: from the first and last rows' frame and time.
    try:
        (f0, t0), (f1, t1) = (first[0], float(first[1])), (last[0], float(last[1]))
    except (TypeError, ValueError):
        f0 = f1 = t0 = t1 = 0.0
    if f1 > f0 and t1 > t0 and np.isfinite(t1 - t0):
        fps = (f1 - f0) / (t1 - t0)
        if np.isfinite(fps) and fps > 0:
            warnings_out.append(f"no '# fps=' comment: frame rate {fps:.3f} from the frame and time columns")
            return round(fps, 3) or fps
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

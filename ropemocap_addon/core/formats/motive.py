"""OptiTrack Motive "wide" CSV exports (format versions 1.2x and Motive 3.x): read and write.

Layout (each line a CSV row)::

    Format Version,1.23,Take Name,...,Export Frame Rate,120.000000,...,Length Units,Millimeters,...
    <blank>
    ,Type,Marker,Marker,Marker,...            (1.21/1.22: the 2nd cell is empty, rows known by position)
    ,Name,Unlabeled 1036,Unlabeled 1036,...
    ,ID,1A2A8F984BAAD11EE,...
    [,Parent,...]                             (1.24+)
    ,,Position,Position,Position,...
    Frame,Time (Seconds),X,Y,Z,...            ([TimeCode] may follow Time)
    0,0.000000,2659.741943,-830.793884,...   (empty cell = missing sample)

A column is identified by (Type, Name, ID): two columns may share a Name.
"Marker" columns are points (labelled markers and "Unlabeled NNNN" fragments,
names kept exactly as written). "Rigid Body Marker" / "Bone Marker" columns are
points only with ``include_asset_markers``. Rigid Body / Bone pose columns and
quality columns ("Marker Quality", "Mean Marker Error") are skipped.
Motive is right-handed, Y-up; coordinates stay in the file's unit.

An export with no point columns at all (Motive's default export with no
assets selected, e.g. test_default.csv: header rows and Frame/Time only) is
not an error: it reads as a session with the file's frames and no points,
and a warning that says so and what to do.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..session import ReadError, Session
from .cells import CHUNK_BYTES
from .text import build_session, decode_line, note_partial_samples, open_capture, read_line, split_line
from .wide import WideLayout, read_wide_block

FORMAT = "motive-csv"

#: Motive's words for the length unit -> Session units.
UNIT_WORDS = {"meters": "m", "millimeters": "mm", "centimeters": "cm"}
WORD_FOR_UNIT = {"m": "Meters", "mm": "Millimeters", "cm": "Centimeters"}

#: Format versions whose wide layout we know; others are read with a warning.
KNOWN_VERSIONS = {"1.2", "1.21", "1.22", "1.23", "1.24", "1.25"}
WRITABLE_VERSIONS = {"1.21", "1.22", "1.23"}

POINT_TYPES = {"marker"}
ASSET_MARKER_TYPES = {"rigid body marker", "bone marker"}
ASSET_POSE_TYPES = {"rigid body", "bone", "skeleton"}

#: Header rows before the Frame row that are at most this many lines long in practice.
MAX_HEADER_LINES = 40


def is_motive_wide(first_line: str) -> bool:
    return first_line.lstrip("\ufeff").startswith("Format Version,")


def _header_pairs(cells: list[str]) -> dict[str, str]:
    """'Format Version,1.23,Take Name,test,...' -> {"Format Version": "1.23", ...}."""
    return {cells[i].strip(): cells[i + 1].strip() for i in range(0, len(cells) - 1, 2) if cells[i].strip()}


def _read_header(stream, path, warnings_out):
    """-> (facts dict, label rows dict name -> cells, frame row cells, first data line number)."""
    raw = read_line(stream, path, 1)
    first = decode_line(raw, path, 1, warnings_out)
    facts = _header_pairs(split_line(first, path, 1))
    lineno = 1
    rows: list[tuple[int, list[str]]] = []
    while True:
        raw = read_line(stream, path, lineno + 1)
        lineno += 1
        if not raw:
            raise ReadError(path, "the header has no 'Frame,Time' row: the file is not a complete Motive CSV "
                                  "export; re-export it from Motive", line=lineno)
        if lineno > MAX_HEADER_LINES:
            raise ReadError(path, f"no 'Frame,Time' row in the first {MAX_HEADER_LINES} lines: not a Motive "
                                  "CSV export", line=lineno)
        text = decode_line(raw, path, lineno, warnings_out)
        if not text.strip():
            continue
        cells = split_line(text, path, lineno)
        if cells and cells[0].strip().lower() == "frame":
            return facts, rows, cells, lineno + 1
        rows.append((lineno, cells))


def _label_rows(rows, path, warnings_out) -> dict[str, list[str]]:
    """Give each header row its meaning: by the label in the 2nd cell, else by position."""
    named: dict[str, list[str]] = {}
    unlabeled = []
    for lineno, cells in rows:
        label = cells[1].strip().lower() if len(cells) > 1 else ""
        if label in ("type", "name", "id", "parent"):
            named[label] = cells
        else:
            unlabeled.append((lineno, cells))
    if unlabeled:
        # The row right before "Frame" says what each column holds (Position, Rotation, ...).
        named["kind"] = unlabeled.pop()[1]
    if unlabeled and not named.keys() & {"type", "name", "id"}:
        for key, (_lineno, cells) in zip(("type", "name", "id", "parent"), unlabeled, strict=False):
            named[key] = cells
        unlabeled = unlabeled[4:]
    if unlabeled:
        warnings_out.append(f"ignored {len(unlabeled)} header row(s) of unknown meaning "
                            f"(line {unlabeled[0][0]})")
    if not rows:
        named.setdefault("kind", [])
    if "name" not in named and rows:
        raise ReadError(path, "the header has no Name row: not a Motive CSV export, or an edited one",
                        line=rows[0][0])
    return named


def _select_columns(named, frame_row, include_asset_markers, warnings_out):
    """-> (x_columns (P,) int64 file columns of each point's X, names, types, ids)."""
    n = len(frame_row)

    def row(key):
        cells = [c.strip() for c in named.get(key, [])]
        return cells + [""] * (n - len(cells))

    types, names, ids, kinds = row("type"), row("name"), row("id"), row("kind")
    axes = [c.strip().upper() for c in frame_row]
    wanted = set(POINT_TYPES)
    if include_asset_markers:
        wanted |= ASSET_MARKER_TYPES
    x_cols, out_names, out_types, out_ids = [], [], [], []
    skipped_types: set[str] = set()
    c = 1
    while c < n - 2:
        key = (types[c], names[c], ids[c])
        if (kinds[c].lower() == "position" and axes[c:c + 3] == ["X", "Y", "Z"]
                and (types[c + 1], names[c + 1], ids[c + 1]) == key
                and (types[c + 2], names[c + 2], ids[c + 2]) == key):
            t = types[c].lower()
            if t in wanted:
                x_cols.append(c)
                out_names.append(names[c])
                out_types.append(types[c])
                out_ids.append(ids[c])
            elif t not in ASSET_POSE_TYPES and t not in ASSET_MARKER_TYPES:
                skipped_types.add(types[c] or "(no type)")
            c += 3
        else:
            c += 1
    if skipped_types:
        warnings_out.append("skipped position columns of unknown type: " + ", ".join(sorted(skipped_types)))
    return np.asarray(x_cols, dtype=np.int64), out_names, out_types, out_ids


def read_motive_csv(path, include_asset_markers: bool = False, chunk_bytes: int = CHUNK_BYTES) -> Session:
    """Read a wide Motive CSV export (format 1.2x / Motive 3.x).

    Returns a Session with points (N, 3) float32 in the file's length unit,
    Motive's axes (Y up), one fragment per point column (names as written),
    frame numbers from the Frame column and fps = Export Frame Rate.
    Raises ReadError for anything it cannot read exactly.
    """
    path = Path(path)
    warnings_out: list[str] = []
    with open_capture(path) as stream:
        facts, rows, frame_row, data_line = _read_header(stream, path, warnings_out)
        version = facts.get("Format Version", "")
        if version not in KNOWN_VERSIONS:
            warnings_out.append(f"unknown Motive format version {version!r}: read it as 1.23; check the result")
        unit_word = facts.get("Length Units", "")
        if not unit_word:
            units = "m"
            warnings_out.append("the header gives no Length Units: assumed Meters (Motive's default)")
        elif unit_word.lower() in UNIT_WORDS:
            units = UNIT_WORDS[unit_word.lower()]
        else:
            raise ReadError(path, f"unknown Length Units {unit_word!r} (expected Meters, Centimeters or "
                                  "Millimeters): re-export with one of those", line=1)
        fps = _rate(facts, path)
        named = _label_rows(rows, path, warnings_out)
        x_cols, names, types, ids = _select_columns(named, frame_row, include_asset_markers, warnings_out)
        text_cols = tuple(c for c, label in enumerate(frame_row) if "timecode" in label.strip().lower())
        layout = WideLayout(x_cols=x_cols, n_cols=len(frame_row), frame_col=0, text_cols=text_cols)
        points, offsets, frames, frag_ids, partial = read_wide_block(stream, path, data_line, layout, units,
                                                                     chunk_bytes)
    note_partial_samples(warnings_out, partial)
    total = facts.get("Total Exported Frames", "")
    if total.isdigit() and int(total) != len(frames):
        warnings_out.append(f"the header says {total} exported frames but the file has {len(frames)} rows")
    if not len(x_cols):
        warnings_out.append(f"the file has no marker columns (exported with no markers selected): the session "
                            f"has {len(frames)} frames and no points; re-export from Motive with markers enabled")
    metadata = {k: v for k, v in facts.items()}
    if len(set(names)) < len(names):
        warnings_out.append("some point columns share a Name (told apart by Type/ID): their fragments "
                            "are separate but show the same name")
    return build_session(path, points=points, offsets=offsets, frame_numbers=frames, fps=fps, units=units,
                         up_axis="Y", fragment_ids=frag_ids, fragment_names=names, source=str(path), format=FORMAT,
                         format_version=version, metadata=metadata, warnings=warnings_out)


def _rate(facts, path) -> float:
    for key in ("Export Frame Rate", "Capture Frame Rate"):
        text = facts.get(key, "")
        if text:
            try:
                fps = float(text)
            except ValueError:
                raise ReadError(path, f"{key} {text!r} is not a number: fix the header", line=1) from None
            if not (np.isfinite(fps) and fps > 0):
                raise ReadError(path, f"{key} {text!r} must be a positive number: fix the header", line=1)
            return fps
    raise ReadError(path, "the header gives no Export Frame Rate: not a complete Motive export", line=1)


# --- writer ---------------------------------------------------------------------------------------


def write_motive_csv(session: Session, path, format_version: str = "1.23", take_name: str | None = None,
                     frames_per_block: int = 2000) -> None:
    """Write `session` as a wide Motive CSV export (Type "Marker" for every column).

    One X/Y/Z column triple per fragment name (plus "Unnamed k" columns for
    points without one), coordinates in the session's unit with 6 decimals,
    empty cells for missing samples, Time = frame number / fps. Raises
    ValueError when a frame has two points with the same fragment ID.
    """
    if format_version not in WRITABLE_VERSIONS:
        raise ValueError(f"can write Motive format versions {sorted(WRITABLE_VERSIONS)}, not {format_version!r}")
    col_of_point, names = session.point_columns()
    n_frag = len(names)
    frame_of_point = session.point_frame_index
    # Points sorted by (frame, column); two points in one cell cannot be written.
    key = frame_of_point * max(n_frag, 1) + col_of_point
    order = np.argsort(key, kind="stable")
    key_sorted = key[order]
    if len(key_sorted) > 1 and np.any(np.diff(key_sorted) == 0):
        raise ValueError("a frame has two points with the same fragment ID: cannot write them as columns")
    points = session.points[order].astype(np.float64)
    cols = col_of_point[order]

    n_frames = session.n_frames
    label = format_version == "1.23"
    header = io.StringIO()
    w = csv.writer(header, lineterminator="\n")
    fps = float(session.fps)
    first = int(session.frame_numbers[0]) if n_frames else 0
    w.writerow(["Format Version", format_version, "Take Name", take_name or Path(path).stem, "Take Notes", "",
                "Capture Frame Rate", f"{fps:.6f}", "Export Frame Rate", f"{fps:.6f}",
                "Capture Start Time", "", "Capture Start Frame", str(first),
                "Total Frames in Take", str(n_frames), "Total Exported Frames", str(n_frames),
                "Rotation Type", "Quaternion", "Length Units", WORD_FOR_UNIT[session.units],
                "Coordinate Space", "Global"])
    header.write("\n")
    triple = [x for name in names for x in (name, name, name)]
    ids = [x for i in range(n_frag) for x in (str(i + 1),) * 3]
    w.writerow(["", "Type" if label else ""] + ["Marker"] * (3 * n_frag))
    w.writerow(["", "Name" if label else ""] + triple)
    w.writerow(["", "ID" if label else ""] + ids)
    w.writerow(["", ""] + ["Position"] * (3 * n_frag))
    w.writerow(["Frame", "Time (Seconds)"] + ["X", "Y", "Z"] * n_frag)

    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write(header.getvalue())
        offsets = session.offsets
        for start in range(0, n_frames, frames_per_block):
            stop = min(start + frames_per_block, n_frames)
            a, b = int(offsets[start]), int(offsets[stop])
            out.write(_format_rows(session.frame_numbers[start:stop], fps, session.counts[start:stop],
                                   cols[a:b], points[a:b], 3 * n_frag))


def _format_rows(frame_numbers, fps, counts, cols, points, n_data_cols) -> str:
    """Rows of the data block for a run of frames, formatted by one C-level '%' call.

    The format string is built from a few distinct pieces (",,,,%.6f" for a value
    after a gap of empty cells, ",,,\\n" for a row end) chosen per value by numpy,
    so Python does no per-cell work beyond a table look-up.
    """
    n_rows = len(frame_numbers)
    k3 = 3 * counts                                      # (R,) values per row
    dcol = (3 * cols[:, None] + np.arange(3)).reshape(-1)  # data column of each value
    row_of_value = np.repeat(np.arange(n_rows), k3)
    prev = np.empty_like(dcol)
    if len(dcol):
        prev[0] = -1
        prev[1:] = dcol[:-1]
    row_start = np.zeros(n_rows + 1, dtype=np.int64)
    np.cumsum(k3, out=row_start[1:])
    first_in_row = row_start[:-1][counts > 0]
    prev[first_in_row] = -1
    gaps = dcol - prev                                   # >= 1: commas before the value
    last_d = np.full(n_rows, -1, dtype=np.int64)
    nonempty = counts > 0
    last_d[nonempty] = dcol[row_start[1:][nonempty] - 1]
    end_gaps = n_data_cols - 1 - last_d                  # commas after the last value

    # Codes: 0 = row start "%d,%.6f"; g in 1..D = value after g commas; D+1+g = row end after g commas.
    n_tokens = int(k3.sum()) + 2 * n_rows
    code_start = row_start[:-1] + 2 * np.arange(n_rows)
    codes = np.empty(n_tokens, dtype=np.int64)
    is_value = np.ones(n_tokens, dtype=bool)
    is_value[code_start] = False
    is_value[code_start + k3 + 1] = False
    codes[code_start] = 0
    codes[code_start + k3 + 1] = n_data_cols + 1 + end_gaps
    codes[is_value] = gaps
    uniq, inverse = np.unique(codes, return_inverse=True)
    pieces = []
    for u in uniq.tolist():
        if u == 0:
            pieces.append("%d,%.6f")
        elif u <= n_data_cols:
            pieces.append("," * u + "%.6f")
        else:
            pieces.append("," * (u - n_data_cols - 1) + "\n")
    fmt = "".join(map(pieces.__getitem__, inverse.reshape(-1).tolist()))

    # Arguments: per row frame, time, then its values.
    arg_start = row_start[:-1] + 2 * np.arange(n_rows)
    args = np.empty(int(k3.sum()) + 2 * n_rows, dtype=np.float64)
    is_arg_value = np.ones(len(args), dtype=bool)
    is_arg_value[arg_start] = False
    is_arg_value[arg_start + 1] = False
    args[arg_start] = frame_numbers
    args[arg_start + 1] = frame_numbers / fps
    args[is_arg_value] = points.reshape(-1)
    del row_of_value
    return fmt % tuple(args.tolist())

"""Qualisys Track Manager (QTM) 3D TSV export: read only.

Layout (tab-separated; key lines first, then one row per frame)::

    NO_OF_FRAMES    340
    NO_OF_CAMERAS   8
    NO_OF_MARKERS   3
    FREQUENCY       200
    NO_OF_ANALOG    0
    ANALOG_FREQUENCY    0
    DESCRIPTION     --
    TIME_STAMP      2019-05-16, 10:12:33.123    1234.567
    DATA_INCLUDED   3D
    MARKER_NAMES    L_IAS   L_IPS   R_IPS
    TRAJECTORY_TYPES    Measured    Measured    Gap-filled   (QTM 2.x and later)
    Frame   Time    L_IAS X L_IAS Y L_IAS Z ...               (only when exported "with header")
    1       0.00000 -220.123 306.425 846.336 ...

Without the Frame/Time columns a row is just X Y Z per marker and frames are
numbered from 1. Coordinates are millimetres, Z up (QTM's default). A
missing sample is written as 0 0 0 (older QTM), NaN, or empty cells.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..session import ReadError, Session
from .text import build_session, decode_line, note_partial_samples, open_capture, read_line
from .wide import WideLayout, read_wide_block

FORMAT = "qualisys-tsv"
MAX_HEADER_LINES = 100


def read_qualisys_tsv(path) -> Session:
    """Read a QTM 3D TSV export (see module doc)."""
    path = Path(path)
    warnings_out: list[str] = []
    with open_capture(path) as stream:
        facts: dict[str, list[str]] = {}
        column_header = None
        lineno = 0
        while True:
            pos = stream.tell()
            raw = read_line(stream, path, lineno + 1)
            lineno += 1
            if not raw:
                break
            text = decode_line(raw, path, lineno, warnings_out)
            cells = text.split("\t")
            key = cells[0].strip()
            if key[:1].isdigit() or (key[:1] in ("-", "+", ".") and key[1:2].isdigit()):
                stream.seek(pos)  # the first data row
                lineno -= 1
                break
            if key.lower() == "frame":
                column_header = cells
                break
            if key:
                facts[key.upper()] = [c.strip() for c in cells[1:]]
            if lineno > MAX_HEADER_LINES:
                raise ReadError(path, f"no data after {MAX_HEADER_LINES} header lines", line=lineno)
        data_line = lineno + 1
        included = (facts.get("DATA_INCLUDED") or ["3D"])[0].upper()
        if included != "3D":
            raise ReadError(path, f"DATA_INCLUDED is {included!r}: ropemocap reads 3D marker exports only "
                                  "(export 3D data from QTM)", line=1)
        names = [n for n in facts.get("MARKER_NAMES", [])]
        while names and not names[-1]:
            names.pop()
        if not names:
            raise ReadError(path, "no MARKER_NAMES line: not a QTM 3D TSV export")
        fps = _number(path, facts, "FREQUENCY")
        declared = facts.get("NO_OF_MARKERS", [""])[0]
        if declared.isdigit() and int(declared) != len(names):
            warnings_out.append(f"NO_OF_MARKERS says {declared} but MARKER_NAMES lists {len(names)}")
        has_frame = column_header is not None
        if not has_frame:
            has_frame = _first_row_has_frame_columns(stream, len(names), path, data_line)
        offset = 2 if has_frame else 0
        x_cols = offset + 3 * np.arange(len(names), dtype=np.int64)
        layout = WideLayout(x_cols=x_cols, n_cols=offset + 3 * len(names), frame_col=0 if has_frame else None,
                            first_frame=1, delimiter=b"\t", ragged=True, zero_is_missing=True,
                            nan_is_missing=True)
        points, offsets, frames, ids, partial = read_wide_block(stream, path, data_line, layout, "mm")
    n_declared = facts.get("NO_OF_FRAMES", [""])[0]
    if n_declared.isdigit() and int(n_declared) != len(frames):
        warnings_out.append(f"NO_OF_FRAMES says {n_declared} but the file has {len(frames)} rows")
    note_partial_samples(warnings_out, partial)
    metadata = {k: "\t".join(v) for k, v in facts.items() if k not in ("MARKER_NAMES", "TRAJECTORY_TYPES")}
    return build_session(path, points=points, offsets=offsets, frame_numbers=frames, fps=fps, units="mm",
                         up_axis="Z", fragment_ids=ids, fragment_names=names, source=str(path), format=FORMAT,
                         format_version=(facts.get("FILE_VERSION") or [""])[0], metadata=metadata,
                         warnings=warnings_out)


def _number(path, facts, key) -> float:
    text = (facts.get(key) or [""])[0]
    try:
        value = float(text)
    except ValueError:
        raise ReadError(path, f"{key} {text!r} is not a number: not a complete QTM export") from None
    if not (np.isfinite(value) and value > 0):
        raise ReadError(path, f"{key} {text!r} must be positive")
    return value


def _first_row_has_frame_columns(stream, n_markers: int, path, lineno: int) -> bool:
    """Peek at the first data row: 3M+2 cells (frame, time, ...) or 3M."""
    pos = stream.tell()
    row = read_line(stream, path, lineno).rstrip(b"\r\n")
    stream.seek(pos)
    cells = row.split(b"\t")
    while cells and not cells[-1].strip():
        cells.pop()
    return len(cells) >= 3 * n_markers + 2

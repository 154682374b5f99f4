"""TRC (OpenSim / Motion Analysis marker trajectories): read and write.

Layout (tab-separated)::

    PathFileType<TAB>4<TAB>(X/Y/Z)<TAB>take.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    120.00    120.00      250        3           mm     120.00        1                   250
    Frame#    Time        M1        <TAB><TAB>  M2 ...             <- names on each X column
                          X1  Y1  Z1            X2  Y2  Z2 ...
    <blank line>                                                   <- (optional)
    1         0.000000    12.5 ...                                 <- empty or NaN = missing

OpenSim's convention is Y up. Our writer writes every name's triple (empty
cells where a sample is missing), 6 decimals.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..session import ReadError, Session
from .text import build_session, decode_line, note_partial_samples, open_capture, read_line
from .wide import WideLayout, read_wide_block

FORMAT = "trc"
UNIT_WORDS = {"mm": "mm", "cm": "cm", "m": "m", "millimeters": "mm", "meters": "m", "centimeters": "cm"}


def read_trc(path) -> Session:
    """Read a TRC file (see module doc)."""
    path = Path(path)
    warnings_out: list[str] = []
    with open_capture(path) as stream:
        lines = []
        for lineno in range(1, 6):
            raw = read_line(stream, path, lineno)
            if not raw:
                raise ReadError(path, "the TRC header is incomplete (needs 5 lines): the file is truncated",
                                line=lineno)
            lines.append(decode_line(raw, path, lineno, warnings_out).split("\t"))
        keys = [k.strip() for k in lines[1]]
        values = [v.strip() for v in lines[2]]
        facts = dict(zip(keys, values, strict=False))
        try:
            fps = float(facts.get("DataRate") or facts.get("CameraRate") or "nan")
        except ValueError:
            fps = float("nan")
        if not (np.isfinite(fps) and fps > 0):
            raise ReadError(path, f"DataRate {facts.get('DataRate')!r} is not a positive number", line=3)
        word = facts.get("Units", "").lower()
        if word not in UNIT_WORDS:
            raise ReadError(path, f"unknown Units {facts.get('Units')!r}: ropemocap reads mm, cm or m", line=3)
        units = UNIT_WORDS[word]
        names_row, axes_row = lines[3], lines[4]
        if not names_row or names_row[0].strip().lower() not in ("frame#", "frame"):
            raise ReadError(path, "line 4 must start with 'Frame#'", line=4, column=1)
        n_cols = max(len(names_row), len(axes_row))
        axes = [a.strip().upper() for a in axes_row] + [""] * (n_cols - len(axes_row))
        names = names_row + [""] * (n_cols - len(names_row))
        x_cols, frag_names = [], []
        c = 2
        while c + 2 < n_cols:
            if axes[c][:1] == "X" and axes[c + 1][:1] == "Y" and axes[c + 2][:1] == "Z":
                x_cols.append(c)
                frag_names.append(names[c].strip() or f"Marker {len(x_cols)}")
                c += 3
            else:
                c += 1
        _check_marker_count(path, keys, facts.get("NumMarkers"), len(x_cols))
        n_cols = max(n_cols, 2 + 3 * len(x_cols))
        first_line = 6
        # An optional blank line separates header and data.
        pos = stream.tell()
        peek = read_line(stream, path, 6)
        if peek.strip():
            stream.seek(pos)
        else:
            first_line = 7
        layout = WideLayout(x_cols=np.asarray(x_cols, dtype=np.int64), n_cols=n_cols, frame_col=0,
                            delimiter=b"\t", ragged=True, nan_is_missing=True)
        points, offsets, frames, ids, partial = read_wide_block(stream, path, first_line, layout, units)
    declared = facts.get("NumFrames", "")
    if declared.isdigit() and int(declared) != len(frames):
        warnings_out.append(f"the header says {declared} frames but the file has {len(frames)} rows")
    note_partial_samples(warnings_out, partial)
    return build_session(path, points=points, offsets=offsets, frame_numbers=frames, fps=fps, units=units,
                         up_axis="Y", fragment_ids=ids, fragment_names=frag_names, source=str(path), format=FORMAT,
                         format_version=lines[0][1].strip() if len(lines[0]) > 1 else "", metadata=facts,
                         warnings=warnings_out)


def _check_marker_count(path, keys: list[str], declared: str | None, n_triples: int) -> None:
    """NumMarkers must be a whole number >= 1 that agrees with the X/Y/Z column triples: when they
    differ, the header or the column rows were cut or edited and either could be the wrong one."""
    if declared is None:
        return  # a header without the key: the column rows are all there is to go by
    column = keys.index("NumMarkers") + 1
    if not declared.isdigit() or int(declared) < 1:
        raise ReadError(path, f"NumMarkers {declared!r} is not a number of markers (a whole number, 1 or more): "
                              "the header is damaged; fix it or re-export", line=3, column=column)
    if int(declared) != n_triples:
        raise ReadError(path, f"NumMarkers says {declared} markers but lines 4-5 name {n_triples} X/Y/Z column "
                              "triples: the header was cut or edited; fix NumMarkers or re-export", line=3,
                        column=column)


def write_trc(session: Session, path, file_name: str | None = None) -> None:
    """Write `session` as TRC: one marker per fragment name (plus "Unnamed k"), 6 decimals,
    empty cells for missing samples, the session's units and frame numbers. The header names
    the file `file_name` (default: `path`'s name)."""
    col_of_point, names = session.point_columns()
    n = len(names)
    frame_of_point = session.point_frame_index
    flat = frame_of_point * max(n, 1) + col_of_point
    if len(np.unique(flat)) != len(flat):
        raise ValueError("a frame has two points with the same fragment ID: cannot write them as markers")
    f = session.n_frames
    first = int(session.frame_numbers[0]) if f else 1
    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write(f"PathFileType\t4\t(X/Y/Z)\t{file_name or Path(path).name}\n")
        out.write("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\t"
                  "OrigNumFrames\n")
        out.write(f"{session.fps:.6f}\t{session.fps:.6f}\t{f}\t{n}\t{session.units}\t{session.fps:.6f}\t"
                  f"{first}\t{f}\n")
        out.write("Frame#\tTime\t" + "\t".join(f"{name}\t\t" for name in names) + "\n")
        out.write("\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(n)) + "\n")
        out.write("\n")
        block = 2000
        for a in range(0, f, block):
            b = min(a + block, f)
            lo, hi = int(session.offsets[a]), int(session.offsets[b])
            cells = np.full((b - a, 3 * n), "", dtype=object)
            rows = frame_of_point[lo:hi] - a
            cols = col_of_point[lo:hi]
            pts = session.points[lo:hi].astype(np.float64)
            for k in range(3):
                cells[rows, 3 * cols + k] = [f"{v:.6f}" for v in pts[:, k].tolist()]
            frames = session.frame_numbers[a:b].tolist()
            out.write("".join(f"{fr}\t{fr / session.fps:.6f}\t" + "\t".join(row) + "\n"
                              for fr, row in zip(frames, cells.tolist(), strict=True)))

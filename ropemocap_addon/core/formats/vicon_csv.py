"""Vicon Nexus CSV export, "Trajectories" section: read only.

Layout (sections such as "Devices" may come before or after, each ending at a
blank line)::

    Trajectories
    100                                    <- frame rate (Hz)
    ,,Subject:Marker1,,,Subject:Marker2,,,  <- names, on each triple's X column
    Frame,Sub Frame,X,Y,Z,X,Y,Z
    ,,mm,mm,mm,mm,mm,mm                    <- units
    1,0,44.1628,-276.862,675.697,...       <- empty cells = gap

Names are kept as written (Nexus prefixes the subject). Z is up.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..session import ReadError, Session
from .text import build_session, decode_line, note_partial_samples, open_capture, read_line, split_line
from .wide import WideLayout, read_wide_block

FORMAT = "vicon-csv"
UNIT_WORDS = {"mm": "mm", "cm": "cm", "m": "m"}
#: A file with more header lines than this before its Trajectories section is not one we know.
MAX_SEEK_LINES = 2_000_000


def read_vicon_csv(path) -> Session:
    """Read the Trajectories section of a Vicon Nexus CSV (see module doc)."""
    path = Path(path)
    warnings_out: list[str] = []
    with open_capture(path) as stream:
        lineno = 0
        while True:  # find the section
            raw = read_line(stream, path, lineno + 1)
            lineno += 1
            if not raw:
                raise ReadError(path, "no 'Trajectories' section: export the trajectories from Nexus "
                                      "(File > Export > CSV, Trajectories ticked)")
            if decode_line(raw, path, lineno, warnings_out).split(",")[0].strip().lower() == "trajectories":
                break
            if lineno > MAX_SEEK_LINES:
                raise ReadError(path, "no 'Trajectories' section found", line=lineno)
        header = []
        for _ in range(4):
            raw = read_line(stream, path, lineno + 1)
            lineno += 1
            if not raw:
                raise ReadError(path, "the Trajectories section ends inside its header: the file is truncated",
                                line=lineno)
            header.append((lineno, split_line(decode_line(raw, path, lineno, warnings_out), path, lineno)))
        (rate_line, rate_row), (_, name_row), (axis_line, axis_row), (unit_line, unit_row) = header
        try:
            fps = float(rate_row[0])
        except (ValueError, IndexError):
            raise ReadError(path, "the line after 'Trajectories' must hold the frame rate",
                            line=rate_line, column=1) from None
        if not (np.isfinite(fps) and fps > 0):
            raise ReadError(path, f"frame rate {rate_row[0]!r} must be positive", line=rate_line, column=1)
        if not axis_row or axis_row[0].strip().lower() != "frame":
            raise ReadError(path, "expected the 'Frame,Sub Frame,X,Y,Z,...' row", line=axis_line, column=1)
        n_cols = len(axis_row)
        axes = [c.strip().upper() for c in axis_row]
        names = name_row + [""] * (n_cols - len(name_row))
        x_cols, frag_names = [], []
        c = 2
        while c + 2 < n_cols:
            if axes[c:c + 3] == ["X", "Y", "Z"]:
                x_cols.append(c)
                frag_names.append(names[c].strip() or f"Trajectory {len(x_cols)}")
                c += 3
            else:
                c += 1
        unit_words = {u.strip().lower() for k, u in enumerate(unit_row) if k in set(x_cols)}
        unit_words.discard("")
        if len(unit_words) > 1:
            raise ReadError(path, f"trajectories in different units {sorted(unit_words)}: export them in one unit",
                            line=unit_line)
        word = unit_words.pop() if unit_words else "mm"
        if word not in UNIT_WORDS:
            raise ReadError(path, f"unknown unit {word!r}: ropemocap reads mm, cm or m", line=unit_line)
        units = UNIT_WORDS[word]
        layout = WideLayout(x_cols=np.asarray(x_cols, dtype=np.int64), n_cols=n_cols, frame_col=0,
                            ragged=True, stop_at_blank_line=True)
        points, offsets, frames, ids, partial = read_wide_block(stream, path, unit_line + 1, layout, units)
    note_partial_samples(warnings_out, partial)
    return build_session(path, points=points, offsets=offsets, frame_numbers=frames, fps=fps, units=units,
                         up_axis="Z", fragment_ids=ids, fragment_names=frag_names, source=str(path), format=FORMAT,
                         format_version="", metadata={}, warnings=warnings_out)

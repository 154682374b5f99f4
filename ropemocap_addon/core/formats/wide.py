"""Reading the data block of a "wide" export: one row per frame, X/Y/Z column
triples per trajectory, empty cells for missing samples (Motive, Vicon,
Qualisys, TRC all share this shape once their headers are read)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..session import ReadError
from .cells import CHUNK_BYTES, iter_cell_chunks
from .text import PointCollector, check_frame_numbers, check_values


@dataclass
class WideLayout:
    """Where the numbers are. Column indices are 0-based file columns."""

    #: (P,) int64: the X column of each point triple (Y, Z follow it).
    x_cols: np.ndarray
    #: Total number of cells per row in the header.
    n_cols: int
    #: Column of the frame number, or None to number rows first_frame, first_frame+1, ...
    frame_col: int | None = 0
    first_frame: int = 0
    delimiter: bytes = b","
    #: Rows may have fewer cells than n_cols (missing trailing cells are empty).
    ragged: bool = False
    #: A blank line ends the block (Vicon sections) instead of being an error.
    stop_at_blank_line: bool = False
    #: A triple of exact zeros is a missing sample (Qualisys, some TRC writers).
    zero_is_missing: bool = False
    #: NaN cells are missing samples rather than an error (Qualisys, TRC).
    nan_is_missing: bool = False
    #: Columns holding text that is never converted (Motive's TimeCode).
    text_cols: tuple = ()


def read_wide_block(stream, path, first_line: int, layout: WideLayout, units: str,
                    chunk_bytes: int = CHUNK_BYTES):
    """-> (points (N, 3) float32, offsets (F+1,), frame_numbers (F,), ids (N,) int32 slot of each
    point's triple, partial) where `partial` counts samples with only some of X, Y, Z."""
    n_cols = layout.n_cols
    x_cols = np.asarray(layout.x_cols, dtype=np.int64)
    slot_of_col = np.full(n_cols + 1, -1, dtype=np.int64)
    slot_of_col[x_cols] = np.arange(len(x_cols))
    is_point_col = np.zeros(n_cols + 1, dtype=bool)
    for k in range(3):
        is_point_col[x_cols + k] = True
    collector = PointCollector()
    partial = 0
    rows_so_far = 0
    for chunk in iter_cell_chunks(stream, path, first_line, n_cols, layout.delimiter, chunk_bytes,
                                  ragged=layout.ragged, stop_at_blank_line=layout.stop_at_blank_line,
                                  text_cols=layout.text_cols):
        partial += _collect_chunk(chunk, path, units, slot_of_col, is_point_col, collector, layout, rows_so_far)
        rows_so_far += chunk.n_rows
    points, offsets, frames, ids = collector.build()
    check_frame_numbers(path, frames.astype(np.float64), first_line)
    if ids is None:
        ids = np.zeros(0, np.int32)
    return points, offsets, frames, ids, partial


def _collect_chunk(chunk, path, units, slot_of_col, is_point_col, collector, layout: WideLayout,
                   rows_so_far: int) -> int:
    """Turn one chunk's cells into points; returns the number of partial samples."""
    rows, cols, values = chunk.rows, chunk.cols, chunk.values
    if layout.frame_col is None:
        frames = np.arange(chunk.n_rows, dtype=np.int64) + layout.first_frame + rows_so_far
    else:
        frame_cells = np.flatnonzero(cols == layout.frame_col)
        if len(frame_cells) != chunk.n_rows:
            have = np.zeros(chunk.n_rows, dtype=bool)
            have[rows[frame_cells]] = True
            r = int(np.flatnonzero(~have)[0])
            raise ReadError(path, "the frame number cell is empty: every row needs its frame number; fix or "
                                  "re-export", line=chunk.first_line + r, column=layout.frame_col + 1)
        frames = values[frame_cells]
        check_frame_numbers(path, frames, chunk.first_line)
        frames = frames.astype(np.int64)
    # Point cells: an X cell followed by its Y and Z in the next two columns of the same row.
    sel = np.flatnonzero(is_point_col[cols])
    rows_s, cols_s, vals_s = rows[sel], cols[sel], values[sel]
    xi = np.flatnonzero(slot_of_col[cols_s] >= 0)
    xi = xi[xi + 2 < len(sel)]
    ok = ((rows_s[xi + 1] == rows_s[xi]) & (rows_s[xi + 2] == rows_s[xi])
          & (cols_s[xi + 1] == cols_s[xi] + 1) & (cols_s[xi + 2] == cols_s[xi] + 2))
    xi = xi[ok]
    partial = len(sel) - 3 * len(xi)
    coords = np.stack([vals_s[xi], vals_s[xi + 1], vals_s[xi + 2]], axis=1)
    keep = None
    if layout.nan_is_missing:
        keep = ~np.any(np.isnan(coords), axis=1)
    if layout.zero_is_missing:
        nonzero = np.any(coords != 0, axis=1)
        keep = nonzero if keep is None else keep & nonzero
    if keep is not None and not np.all(keep):
        xi, coords = xi[keep], coords[keep]
    point_rows = rows_s[xi]
    check_values(path, coords, units, line_of=lambda i: chunk.first_line + int(point_rows[i // 3]),
                 column_of=lambda i: int(cols_s[xi[i // 3]]) + 1 + i % 3)
    counts = np.bincount(point_rows, minlength=chunk.n_rows)
    collector.add(coords.astype(np.float32), slot_of_col[cols_s[xi]].astype(np.int32), counts, frames)
    return partial

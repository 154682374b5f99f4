"""A fast, lean parser for the numeric block of a delimited text capture file.

Motive, Vicon, Qualisys and TRC exports are all the same shape once their
header is read: one row per frame, one cell per coordinate, a delimiter
between cells and an *empty* cell where a sample is missing. A ten-minute
Motive take with a thousand fragment columns has ~200 million cells of which
~95 % are empty, so the parser works per byte with numpy and only ever
converts the non-empty cells:

1. read the block in chunks of whole lines (``chunk_bytes``, default 1 MB);
2. find delimiters and line ends with vectorised byte comparisons;
3. the start of every non-empty cell is a non-delimiter byte after a
   delimiter; its column is its cell index minus the index of its row's first
   cell (a cumulative count of delimiters);
4. every delimiter becomes a space and ``np.fromstring(..., sep=" ")`` turns
   the non-empty cells into float64 in one C loop (empty cells produce no
   token, so the k-th number is the k-th non-empty cell).

When any of this does not add up (a cell that is not one number, a row with
the wrong number of cells) the chunk is re-read slowly, line by line, to name
the exact line and column in the :class:`ReadError`.

Memory per chunk is about 10x ``chunk_bytes``; nothing is kept from a chunk
but the caller's reduction of its cells.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ..session import ReadError

#: Default bytes per chunk: big enough that numpy's per-call cost vanishes,
#: small enough that the per-chunk temporaries (~10x) stay near 10 MB and the C
#: library can reuse their memory (measured: 1 MB chunks peak at ~1.9x the point
#: data on a 10-minute take, 8 MB chunks at ~4.7x, for the same time).
CHUNK_BYTES = 1 << 20


@dataclass
class CellChunk:
    """The non-empty cells of a run of consecutive data rows.

    Shapes: R = rows in the chunk, K = non-empty cells in the chunk.
    """

    #: (K,) int64 row index within the chunk (0..R-1), row-major order.
    rows: np.ndarray
    #: (K,) int64 column index (0-based) of each cell.
    cols: np.ndarray
    #: (K,) float64 value of each cell (may be NaN/inf if the file says so).
    values: np.ndarray
    #: Number of rows R in the chunk (rows with no non-empty cell count too).
    n_rows: int
    #: 1-based file line number of the chunk's row 0.
    first_line: int


def _delimiter_table(delimiter: bytes) -> bytes:
    """bytes.translate table: delimiter, quotes and whitespace -> space.

    Quotes become spaces so that a quoted number ("1.5") still parses.
    """
    source = delimiter + b'\n\t"'
    return bytes.maketrans(source, b" " * len(source))


def iter_cell_chunks(stream, path, first_line: int, n_cols: int, delimiter: bytes = b",",
                     chunk_bytes: int = CHUNK_BYTES, ragged: bool = False,
                     stop_at_blank_line: bool = False, text_cols=()) -> Iterator[CellChunk]:
    """Parse data rows from binary `stream` (positioned at the first data row).

    `first_line` is the 1-based line number of that row, for messages.
    Every row must have exactly `n_cols` cells; with `ragged` a row may have
    fewer (missing trailing cells are empty) and extra *empty* trailing cells
    are allowed either way. Blank lines at the end of the file are ignored;
    with `stop_at_blank_line` a blank line ends the block (Vicon sections),
    otherwise a blank line before more data is an error. Cells in `text_cols`
    (e.g. Motive's TimeCode "00:00:00:10") are skipped, never converted.
    """
    skip = np.zeros(n_cols + 1, dtype=bool)
    skip[[c for c in text_cols if 0 <= c < n_cols]] = True
    delim_byte = delimiter[0]
    table = _delimiter_table(delimiter)
    carry = b""
    line = first_line
    eof = False
    while not eof:
        block = stream.read(chunk_bytes)
        if not block:
            eof = True
            buf = carry
        else:
            buf = carry + block
            cut = buf.rfind(b"\n")
            if cut < 0:
                carry = buf
                continue
            carry = buf[cut + 1:]
            buf = buf[: cut + 1]
        if not buf:
            break
        if b"\r" in buf:
            buf = buf.replace(b"\r", b"")
        truncated = False
        if eof and not buf.endswith(b"\n"):
            truncated = True
            buf += b"\n"
        # Blank lines: the end of the block (or of the file), never data.
        blank = buf.find(b"\n\n")
        starts_blank = buf.startswith(b"\n")
        if starts_blank or blank >= 0:
            cut_at = 0 if starts_blank else blank + 1
            rest = buf[cut_at:]
            if stop_at_blank_line:
                buf, eof = buf[:cut_at], True
            elif rest.strip() or not _rest_is_blank(stream, carry, eof):
                bad_line = line + buf[:cut_at].count(b"\n")
                raise ReadError(path, "blank line in the middle of the data rows: the file was edited or "
                                      "joined from two exports; remove the blank line or re-export", line=bad_line)
            else:
                buf, eof = buf[:cut_at], True
            truncated = False
            if not buf:
                break
        chunk = _parse_chunk(buf, path, line, n_cols, delim_byte, table, ragged, truncated,
                             skip if text_cols else None)
        line += chunk.n_rows
        yield chunk


def _rest_is_blank(stream, carry: bytes, eof: bool) -> bool:
    """True when nothing but whitespace is left (in `carry` and the unread stream)."""
    if carry.strip():
        return False
    while not eof:
        block = stream.read(CHUNK_BYTES)
        if not block:
            break
        if block.strip():
            return False
    return True


def _parse_chunk(buf: bytes, path, first_line: int, n_cols: int, delim_byte: int, table: bytes,
                 ragged: bool, truncated: bool, skip=None) -> CellChunk:
    """Cells of `buf` (whole lines, each ending in b"\\n", no b"\\r")."""
    b = np.frombuffer(buf, dtype=np.uint8)
    is_nl = b == 10
    is_delim = is_nl | (b == delim_byte)
    # Non-empty cell starts: a non-delimiter whose previous byte is a delimiter.
    prev_delim = np.empty_like(is_delim)
    prev_delim[0] = True
    prev_delim[1:] = is_delim[:-1]
    starts = np.flatnonzero(~is_delim & prev_delim)
    del prev_delim
    newlines = np.flatnonzero(is_nl)
    del is_nl
    n_rows = len(newlines)
    delims = is_delim.view(np.uint8)
    # Cells per row = delimiters in the line, its newline included (segment sums:
    # one pass, much cheaper than a cumulative sum over every byte).
    line_starts = np.empty(n_rows, dtype=np.int64)
    line_starts[0] = 0
    line_starts[1:] = newlines[:-1] + 1
    counts = np.add.reduceat(delims, line_starts, dtype=np.int32).astype(np.int64)  # (R,)
    row_first = np.zeros(n_rows, dtype=np.int64)                        # (R,) index of each row's first cell
    np.cumsum(counts[:-1], out=row_first[1:])
    # Cell index of each non-empty start = delimiters before it.
    cell_index = np.empty(len(starts), dtype=np.int64)
    if len(starts):
        cell_index[0] = int(delims[: starts[0]].sum())
        # uint16 sums are 3x cheaper; safe when no two starts are 65535 bytes apart
        # (a segment cannot hold more delimiters than bytes).
        narrow = len(starts) < 2 or int(np.diff(starts).max()) < 65535
        gaps = np.add.reduceat(delims, starts, dtype=np.uint16 if narrow else np.int64)
        np.cumsum(gaps[:-1], out=cell_index[1:])
        cell_index[1:] += cell_index[0]
    del is_delim, delims
    rows = np.searchsorted(newlines, starts)
    cols = cell_index - row_first[rows]

    # Row shape: exactly n_cols cells, or fewer when ragged; extra cells only if empty.
    too_few = counts < n_cols if not ragged else np.zeros(n_rows, dtype=bool)
    too_many_cells = cols >= n_cols
    if np.any(too_few) or np.any(too_many_cells):
        bad_rows = np.flatnonzero(too_few)
        if np.any(too_many_cells):
            bad_rows = np.union1d(bad_rows, rows[too_many_cells])
        r = int(bad_rows[0])
        got = int(counts[r])
        lineno = first_line + r
        if truncated and r == n_rows - 1:
            raise ReadError(path, f"the file ends in the middle of a row ({got} of {n_cols} cells): the export "
                                  "was cut off; re-export it, or delete the last line", line=lineno)
        raise ReadError(path, f"row has {got} cells but the header has {n_cols}: the file is damaged or was "
                              "edited; re-export it", line=lineno)

    text = buf.translate(table)
    if skip is not None:
        is_skip = skip[np.minimum(cols, n_cols)]
        if np.any(is_skip):
            text = _blank_cells(buf, text, starts[is_skip], delim_byte)
            keep = ~is_skip
            starts, rows, cols = starts[keep], rows[keep], cols[keep]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            values = np.fromstring(text, dtype=np.float64, sep=" ")
        except ValueError:
            values = None
    if values is None or caught or len(values) != len(starts):
        values, keep = _slow_values(buf, path, first_line, rows, cols, starts, delim_byte)
        rows, cols = rows[keep], cols[keep]
    return CellChunk(rows=rows.astype(np.int64, copy=False), cols=cols, values=values,
                     n_rows=n_rows, first_line=first_line)


def _blank_cells(buf: bytes, text: bytes, cell_starts, delim_byte: int) -> bytes:
    """`text` with the cells starting at `cell_starts` replaced by spaces."""
    delim = bytes([delim_byte])
    marks = np.zeros(len(buf) + 1, dtype=np.int8)
    for s in cell_starts.tolist():
        e = buf.find(delim, s)
        n = buf.find(b"\n", s)
        e = n if e < 0 or (0 <= n < e) else e
        marks[s] += 1
        marks[e] -= 1
    mask = np.cumsum(marks[:-1], dtype=np.int8).astype(bool)
    arr = np.frombuffer(text, dtype=np.uint8).copy()
    arr[mask] = 32
    return arr.tobytes()


def _slow_values(buf: bytes, path, first_line: int, rows, cols, starts, delim_byte: int):
    """Convert each non-empty cell one at a time; name the first bad one.

    Cells holding only quotes or spaces count as empty. Returns (values, keep)
    where keep masks the cells that held a number.
    """
    values = np.empty(len(starts), dtype=np.float64)
    keep = np.ones(len(starts), dtype=bool)
    delims = {delim_byte, 10}
    for i, s in enumerate(starts.tolist()):
        e = s
        while buf[e] not in delims:
            e += 1
        cell = buf[s:e].strip().strip(b'"').strip()
        if not cell:
            keep[i] = False
            continue
        try:
            values[i] = float(cell)
        except ValueError:
            shown = cell[:40].decode("utf-8", "replace")
            raise ReadError(path, f"cell {shown!r} is not a number: fix or re-export the file",
                            line=first_line + int(rows[i]), column=int(cols[i]) + 1) from None
    return values[keep], keep

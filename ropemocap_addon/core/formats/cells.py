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
but the caller's reduction of its cells. A line longer than ``MAX_LINE_BYTES``
is refused as soon as it is seen, so a file without line ends cannot make a
reader hold it all.

A file cut off by a crash or a full disk ends in a line without its line end.
Where that line has fewer cells than the row before it, or its last value has
fewer digits than the same column of the row before it (exporters write every
row to the same precision: a Z of 1050.07 cut after "10"), it is refused
rather than read as a different number.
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

#: The longest line any reader accepts. A real export's row is at most a few
#: hundred kB (10,000 fragment columns of ~12 bytes each is 360 kB); a longer
#: "line" is a file without line ends (binary data, a wrong export), refused
#: before it is held in memory.
MAX_LINE_BYTES = 1 << 20


def line_too_long(path, lineno: int) -> ReadError:
    """The ReadError for a line beyond MAX_LINE_BYTES (shared by the header readers)."""
    return ReadError(path, f"the line is longer than {MAX_LINE_BYTES // (1 << 20)} MB: no capture export has "
                           "lines that long (are the line ends missing, or is it not a text export?); "
                           "re-export it", line=lineno)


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
    #: The cells of `text_cols` (never converted): (T,) row, column, and the
    #: [start, end) byte span of each in `buf`, the chunk's bytes. Empty when
    #: the parser was given no text columns.
    text_rows: np.ndarray = None
    text_cols: np.ndarray = None
    text_start: np.ndarray = None
    text_end: np.ndarray = None
    buf: bytes = b""

    def text(self, k: int) -> bytes:
        """The raw bytes of text cell k."""
        return self.buf[int(self.text_start[k]):int(self.text_end[k])]


def _delimiter_table(delimiter: bytes) -> bytes:
    """bytes.translate table: delimiter, quotes and whitespace -> space.

    Quotes become spaces so that a quoted number ("1.5") still parses.
    """
    source = delimiter + b'\n\t"'
    return bytes.maketrans(source, b" " * len(source))


def iter_line_chunks(stream, path, first_line: int, chunk_bytes: int = CHUNK_BYTES,
                     stop_at_blank_line: bool = False, delimiter: bytes = b","):
    """Whole lines of binary `stream` in chunks of about `chunk_bytes`: yields
    ``(buf, first_line, truncated)`` where `buf` ends in b"\\n" and holds no b"\\r",
    and `truncated` says the file's last line had no line end (one was added;
    such a line comes alone in its chunk). A line cut inside its last value
    (see the module doc) is a ReadError.

    Blank lines at the end of the file are ignored; with `stop_at_blank_line` a
    blank line ends the block (Vicon sections), otherwise a blank line before
    more data is an error. A line longer than MAX_LINE_BYTES is an error.
    """
    carry = b""
    line = first_line
    eof = False
    previous = b""  # the last whole line seen, to judge a final line without its line end
    while not eof:
        block = stream.read(chunk_bytes)
        if not block:
            eof = True
            buf = carry
        else:
            buf = carry + block
            cut = buf.rfind(b"\n")
            if cut < 0:
                if len(buf) > MAX_LINE_BYTES:
                    raise line_too_long(path, line)
                carry = buf
                continue
            carry = buf[cut + 1:]
            buf = buf[: cut + 1]
            # Only the first line (it holds the carry) can outgrow a block of chunk_bytes.
            long_line = buf.find(b"\n", 0, MAX_LINE_BYTES + 1) < 0
            if long_line or (chunk_bytes > MAX_LINE_BYTES and _longest_line(buf) > MAX_LINE_BYTES):
                raise line_too_long(path, line + (0 if long_line else _first_line_longer(buf)))
        if len(carry) > MAX_LINE_BYTES:
            raise line_too_long(path, line + buf.count(b"\n"))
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
        if truncated:
            _check_cut_last_line(previous, buf[:-1], delimiter, path, line)
        else:
            previous = buf[buf.rfind(b"\n", 0, len(buf) - 1) + 1:-1]
        yield buf, line, truncated
        line += buf.count(b"\n")


def _line_lengths(buf: bytes) -> np.ndarray:
    """Bytes of each line of `buf` (line end included)."""
    return np.diff(np.flatnonzero(np.frombuffer(buf, dtype=np.uint8) == 10), prepend=-1)


def _longest_line(buf: bytes) -> int:
    return int(_line_lengths(buf).max(initial=0)) - 1


def _first_line_longer(buf: bytes) -> int:
    """Index within `buf` of its first line longer than MAX_LINE_BYTES."""
    return int(np.flatnonzero(_line_lengths(buf) - 1 > MAX_LINE_BYTES)[0])


def _digits(cell: bytes) -> int:
    """How precisely a cell is written: its digits when it is a number, else its length."""
    cell = cell.strip().strip(b'"')
    digits = sum(ch in b"0123456789" for ch in cell)
    return digits if digits else len(cell)


def _check_cut_last_line(previous: bytes, last: bytes, delimiter: bytes, path, lineno: int) -> None:
    """ReadError when the final line (no line end) looks cut off against the whole line before it."""
    if not previous:
        return  # nothing to compare with (a one-row file)
    cells, before = last.split(delimiter), previous.split(delimiter)
    if len(cells) < len(before):
        raise ReadError(path, f"the file ends in the middle of a row ({len(cells)} of {len(before)} cells, no line "
                              "end): the export was cut off; re-export it, or delete the last line", line=lineno)
    filled = [c for c in range(len(cells)) if cells[c].strip()]
    if not filled:
        return
    c = filled[-1]
    if c < len(before) and before[c].strip() and _digits(cells[c]) < _digits(before[c]):
        shown, whole = cells[c].strip()[:20].decode("utf-8", "replace"), before[c].strip()[:20].decode("utf-8",
                                                                                                      "replace")
        raise ReadError(path, f"the file ends in the middle of a value ({shown!r} with no line end, where the row "
                              f"before has {whole!r}): the export was cut off; re-export it, or delete the last "
                              "line (if the line is whole, end it with a line break)", line=lineno,
                        column=c + 1)


def iter_cell_chunks(stream, path, first_line: int, n_cols: int, delimiter: bytes = b",",
                     chunk_bytes: int = CHUNK_BYTES, ragged: bool = False,
                     stop_at_blank_line: bool = False, text_cols=(), min_cols: int = 1) -> Iterator[CellChunk]:
    """Parse data rows from binary `stream` (positioned at the first data row).

    `first_line` is the 1-based line number of that row, for messages.
    Every row must have exactly `n_cols` cells; with `ragged` a row may have
    fewer (missing trailing cells are empty) but at least `min_cols`, and extra
    *empty* trailing cells are allowed either way. Blank lines and line ends:
    see :func:`iter_line_chunks`. Cells in `text_cols` (e.g. Motive's TimeCode
    "00:00:00:10") are never converted; their spans come with the chunk.
    """
    for buf, line, truncated in iter_line_chunks(stream, path, first_line, chunk_bytes, stop_at_blank_line,
                                                 delimiter):
        yield parse_chunk(buf, path, line, n_cols, delimiter, ragged, truncated, text_cols, min_cols)


def parse_chunk(buf: bytes, path, first_line: int, n_cols: int, delimiter: bytes = b",", ragged: bool = False,
                truncated: bool = False, text_cols=(), min_cols: int = 1) -> CellChunk:
    """The cells of `buf` (whole lines, each ending in b"\\n", no b"\\r"), as iter_cell_chunks parses them."""
    skip = None
    if text_cols:
        skip = np.zeros(n_cols + 1, dtype=bool)
        skip[[c for c in text_cols if 0 <= c < n_cols]] = True
    return _parse_chunk(buf, path, first_line, n_cols, delimiter[0], _delimiter_table(delimiter), ragged,
                        truncated, skip, min_cols)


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
                 ragged: bool, truncated: bool, skip=None, min_cols: int = 1) -> CellChunk:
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
    delim_at = np.flatnonzero(is_delim) if skip is not None else None  # where text cells end
    del is_delim, delims
    rows = np.searchsorted(newlines, starts)
    cols = cell_index - row_first[rows]

    # Row shape: exactly n_cols cells, or fewer when ragged; extra cells only if empty.
    too_few = counts < (n_cols if not ragged else min_cols)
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
    spans = {}
    if skip is not None:
        is_skip = skip[np.minimum(cols, n_cols)]
        t_start = starts[is_skip]
        # each text cell ends at the first delimiter (or line end) after its start
        t_end = delim_at[np.searchsorted(delim_at, t_start)]
        spans = dict(text_rows=rows[is_skip], text_cols=cols[is_skip], text_start=t_start, text_end=t_end, buf=buf)
        if np.any(is_skip):
            text = _blank_cells(text, t_start, t_end)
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
                     n_rows=n_rows, first_line=first_line, **spans)


def _blank_cells(text: bytes, starts: np.ndarray, ends: np.ndarray) -> bytes:
    """`text` with the byte spans [starts, ends) replaced by spaces (one vectorised pass)."""
    marks = np.zeros(len(text) + 1, dtype=np.int8)
    marks[starts] = 1  # starts are distinct, ends are distinct, and no start is an end (a delimiter)
    marks[ends] = -1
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

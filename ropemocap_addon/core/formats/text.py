"""Shared helpers for the text readers: decoding header lines, checking values,
and turning per-chunk cells into one Session without a second full copy."""

from __future__ import annotations

import csv

import numpy as np

from ..session import UNIT_TO_METRES, ReadError, Session
from .cells import MAX_LINE_BYTES, line_too_long

#: After unit conversion, a coordinate farther than this from the origin (metres)
#: is not a capture volume but a corrupt file (or the wrong unit).
ABSURD_METRES = 1.0e6

#: Frame numbers are read as float64, which holds whole numbers exactly below 2^53 (a frame
#: a second for 285 million years); from there on a number may not be what the file says.
MAX_FRAME_NUMBER = 2 ** 53


def read_line(stream, path, lineno: int) -> bytes:
    """One line of binary `stream` (b"" at its end), refused when longer than MAX_LINE_BYTES
    so that a header without line ends is never read whole."""
    raw = stream.readline(MAX_LINE_BYTES + 1)
    if len(raw) > MAX_LINE_BYTES and not raw.endswith(b"\n"):
        raise line_too_long(path, lineno)
    return raw


def open_capture(path):
    """`path` opened for binary reading (the caller closes it); ReadError when it cannot be opened."""
    try:
        return open(path, "rb")
    except OSError as exc:
        raise ReadError(path, f"cannot open the file: {exc.strerror}") from None


def read_capture_bytes(path) -> bytes:
    """The whole file at `path`; ReadError when it cannot be opened."""
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ReadError(path, f"cannot open the file: {exc.strerror}") from None


def note_partial_samples(warnings_out: list, partial: int) -> None:
    """Warn that `partial` samples (from read_wide_block) had only some of X, Y, Z."""
    if partial:
        warnings_out.append(f"{partial} sample(s) had only some of X, Y, Z: treated as missing")


def build_session(path, **fields) -> Session:
    """Session(**fields) for the file at `path`; its ValueError (arrays that do
    not fit together) becomes a ReadError naming the file."""
    try:
        return Session(**fields)
    except ValueError as exc:
        raise ReadError(path, f"inconsistent data: {exc}") from None


def decode_line(raw: bytes, path, lineno: int, warnings_out: list | None = None) -> str:
    """One header line as text (no line end). UTF-8, else Latin-1 with a warning
    (a take name typed on a Windows machine); binary garbage is a ReadError."""
    raw = raw.rstrip(b"\r\n")
    if b"\x00" in raw:
        raise ReadError(path, "the file holds binary data (NUL bytes) where text was expected: it is not a "
                              "CSV/TSV/TRC export; check that you picked the right file", line=lineno)
    try:
        return raw.decode("utf-8-sig" if lineno == 1 else "utf-8")
    except UnicodeDecodeError as exc:
        if warnings_out is None:
            raise ReadError(path, f"byte 0x{raw[exc.start]:02x} is not UTF-8 text: save the file as UTF-8",
                            line=lineno, column=None) from None
        warnings_out.append(f"line {lineno} is not UTF-8; read it as Latin-1 (names may show wrong accents)")
        return raw.decode("latin-1")


def is_number(text: str) -> bool:
    """Whether `text` is what float() reads (used to point an error at the cell that is not)."""
    try:
        float(text)
    except ValueError:
        return False
    return True


def split_line(text: str, path, lineno: int, delimiter: str = ",") -> list[str]:
    """Cells of header line `lineno` of `path`, honouring CSV quotes (which Motive uses unevenly).

    A carriage return inside the line (a broken line end) is a ReadError."""
    try:
        return next(csv.reader([text], delimiter=delimiter), [])
    except csv.Error as exc:
        raise ReadError(path, f"the line cannot be split into cells ({exc}): the file's line ends are broken; "
                              "re-export it", line=lineno) from None


def check_values(path, values: np.ndarray, units: str, line_of, column_of):
    """Raise ReadError at the first non-finite or absurd coordinate.

    `values` is any float array of coordinates in `units`; `line_of(i)` and
    `column_of(i)` give the file line/column of flat element i.
    """
    flat = values.reshape(-1)
    if flat.size == 0:
        return
    limit = ABSURD_METRES / UNIT_TO_METRES[units]
    bad = ~(np.abs(flat) <= limit)  # NaN compares False, so it is caught too
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        v = flat[i]
        if not np.isfinite(v):
            what = f"value {v} is not a finite number"
        else:
            what = f"coordinate {v:g} {units} is farther than {ABSURD_METRES:g} m from the origin"
        raise ReadError(path, f"{what}: the file is corrupt or its length unit is wrong; fix or re-export it",
                        line=line_of(i), column=column_of(i))


class PointCollector:
    """Accumulates per-chunk points straight into growing output arrays.

    The arrays grow by half their size with ``ndarray.resize`` (``realloc``: for
    large blocks the C library moves pages instead of copying, so the old and
    new buffers never both count), and are trimmed to size at the end. Peak
    memory is about the final points + IDs + one chunk's temporaries, not the
    twice-as-much of collecting pieces and concatenating them.
    """

    def __init__(self):
        self._points = np.zeros((0, 3), dtype=np.float32)
        self._ids = np.zeros(0, dtype=np.int32)
        self._n = 0
        self._has_ids = False
        self.counts: list[np.ndarray] = []
        self.frames: list[np.ndarray] = []

    def _reserve(self, extra: int):
        need = self._n + extra
        if need <= len(self._points):
            return
        cap = max(need, len(self._points) + len(self._points) // 2, 4096)
        self._points.resize((cap, 3), refcheck=False)
        self._ids.resize(cap, refcheck=False)

    def add(self, points: np.ndarray, ids: np.ndarray | None, counts: np.ndarray, frames: np.ndarray):
        """points (n, 3) sorted by row; ids (n,) int32 or None; counts (R,); frames (R,) int64."""
        n = len(points)
        self._reserve(n)
        self._points[self._n:self._n + n] = points
        if ids is not None:
            self._ids[self._n:self._n + n] = ids
            self._has_ids = True
        self._n += n
        self.counts.append(np.asarray(counts, dtype=np.int64))
        self.frames.append(np.asarray(frames, dtype=np.int64))

    def build(self):
        """-> points (N, 3) float32, offsets (F+1,) int64, frame_numbers (F,), ids (N,) int32 or None."""
        points, ids = self._points, self._ids
        self._points = self._ids = None
        points.resize((self._n, 3), refcheck=False)
        ids.resize(self._n, refcheck=False)
        counts = np.concatenate(self.counts) if self.counts else np.zeros(0, np.int64)
        frames = np.concatenate(self.frames) if self.frames else np.zeros(0, np.int64)
        offsets = np.zeros(len(counts) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        return points, offsets, frames, ids if self._has_ids else None


def check_frame_numbers(path, frames: np.ndarray, first_line: int):
    """Frame numbers must be whole and strictly increasing (1 line per frame)."""
    if frames.size == 0:
        return
    check_frame_values(path, frames, first_line)
    steps = np.diff(frames)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise ReadError(path, f"frame {int(frames[i])} follows frame {int(frames[i - 1])}: frame numbers must "
                              "increase; the file was edited or joined from two exports", line=first_line + i,
                        column=1)


def check_frame_values(path, frames: np.ndarray, first_line: int):
    """Frame numbers (float64, one a line from `first_line`) must be whole and within 2^53."""
    huge = np.isfinite(frames) & (np.abs(frames) >= MAX_FRAME_NUMBER)  # NaN and inf: "not whole" below
    if np.any(huge):
        i = int(np.flatnonzero(huge)[0])
        raise ReadError(path, f"frame number {frames[i]:g} is 2^53 = {MAX_FRAME_NUMBER} or more, more than any "
                              "capture counts and more than can be read exactly: the file is damaged; fix or "
                              "re-export it", line=first_line + i, column=1)
    if not np.all(np.isfinite(frames)) or np.any(frames != np.round(frames)):
        i = int(np.flatnonzero(~np.isfinite(frames) | (frames != np.round(frames)))[0])
        raise ReadError(path, f"frame number {frames[i]!r} is not a whole number: fix or re-export the file",
                        line=first_line + i, column=1)

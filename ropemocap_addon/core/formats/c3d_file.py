"""C3D files, read and written through the `c3d` package (bundled as a wheel in Blender).

What the package gives and how we use it:

* ``Reader.point_rate`` is POINT:RATE (the header's rate when absent) -> fps.
* ``Reader.first_frame`` is TRIAL:ACTUAL_START_FIELD when present, else the
  header's first frame; frames run contiguously from there (``last_frame``
  comes from TRIAL:ACTUAL_END_FIELD / POINT:LONG_FRAMES / POINT:FRAMES).
* Point labels come from POINT:LABELS (and LABELS2.. for more than 255), padded
  with spaces -> stripped; they become fragment names, one per point column.
* POINT:UNITS ("mm", "cm", "m", space padded) -> Session units.
* ``read_frames`` yields (frame, (P, 5) x/y/z/residual/cameras, analog); a
  sample is missing when its residual is negative (the package also marks NaN
  coordinates that way) or its coordinates are all exactly zero (what several
  exporters write for a gap).
* Up axis: POINT:Y_SCREEN (the axis drawn upwards) when present, else "Z".

The writer stores the session as labelled trajectories (one C3D point per
fragment name, plus "Unnamed k" for points without one), float32 data, the
session's rate and unit; C3D frames are contiguous and start at 1 or later,
so a missing frame number becomes an empty frame and a take whose first
frame is below 1 is shifted to start at 1 (the shift is in the returned
writer's frame numbers, see :func:`write_c3d`).
"""

from __future__ import annotations

import shutil
import struct
import warnings
from pathlib import Path

import numpy as np

from ..session import UNIT_TO_METRES, ReadError, Session
from .text import ABSURD_METRES, PointCollector, build_session, open_capture

FORMAT = "c3d"
UNIT_WORDS = {"mm": "mm", "cm": "cm", "m": "m", "millimeters": "mm", "meters": "m", "centimeters": "cm"}


def _import_c3d(path):
    try:
        import c3d
    except ImportError:
        raise ReadError(path, "reading C3D needs the 'c3d' package (bundled with the Blender extension; "
                              "outside Blender: pip install c3d)") from None
    return c3d


def _labels(reader, n_points: int) -> list[str]:
    labels: list[str] = []
    for key in ["POINT:LABELS"] + [f"POINT:LABELS{i}" for i in range(2, 10)]:
        param = reader.get(key)
        if param is None:
            if key != "POINT:LABELS":
                break
            continue
        try:
            labels += [str(s).strip() for s in param.string_array]
        except Exception:  # a malformed label array: fall back to numbered names
            break
    labels = labels[:n_points]
    labels += [""] * (n_points - len(labels))
    return [name or f"Point {i + 1}" for i, name in enumerate(labels)]


#: More frames than this in one C3D is a damaged header (a day at 500 fps is 43 million).
MAX_C3D_FRAMES = 50_000_000
#: Frames read from the package per batch before they join the output arrays (a few MB).
FRAMES_PER_BATCH = 2048


def _damaged(path, exc: Exception, where: str) -> ReadError:
    """A plain ReadError for an exception the c3d package raised on a damaged file (its own
    messages name its internals: "unpack requires a buffer", UnboundLocalError, ...)."""
    if isinstance(exc, AssertionError):
        # the package's consistency checks: "inconsistent point count! 69 header != 51 POINT:USED"
        what = str(exc).split("!")[0].replace("inconsistent", "").strip() or "their counts"
        return ReadError(path, f"the file is damaged: its header and its parameters disagree on the {what}; "
                               "re-export it")
    if isinstance(exc, (struct.error, EOFError)) or "read length" in str(exc):
        return ReadError(path, f"the file is damaged or truncated: its {where} runs past the end of the file; "
                               "re-export it")
    return ReadError(path, f"the file is damaged: its {where} holds impossible values; re-export it")


def read_c3d(path, include_unlabeled: bool = True) -> Session:
    """Read a C3D file's 3D points (analog channels are ignored).

    Points (N, 3) float32 in the file's POINT:UNITS, the file's axes; one
    fragment per C3D point label. ``include_unlabeled=False`` drops points whose
    label starts with "*" (Vicon's unlabelled trajectories). Frames go into the
    output arrays a batch at a time (about the point data's own size in memory).
    """
    path = Path(path)
    c3d = _import_c3d(path)
    warnings_out: list[str] = []
    with open_capture(path) as handle, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = c3d.Reader(handle)
            fps = float(reader.point_rate)
            n_used = int(reader.point_used)
            first, last = _first_frame(reader), int(reader.last_frame)
            word = 4 if reader.point_scale < 0 else 2
            frame_bytes = word * (4 * n_used + int(reader.analog_used) * int(reader.analog_per_frame))
            data_start = (int(reader.header.data_block) - 1) * 512
            param_end = int(reader.header.parameter_block) - 1 + _parameter_blocks(handle, reader)
            units_param = reader.get("POINT:UNITS")
            unit_text = units_param.string_value.strip().lower() if units_param is not None else ""
            screen = reader.get_screen_axis()
            names = _labels(reader, n_used)
        except MemoryError:
            raise
        except Exception as exc:
            raise _damaged(path, exc, "header or parameter section") from None
        _check_layout(path, fps, first, last, frame_bytes, data_start, param_end)
        n_expected = last - first + 1
        if not unit_text:
            units = "mm"
            warnings_out.append("the file has no POINT:UNITS: assumed millimetres (the C3D default)")
        elif unit_text in UNIT_WORDS:
            units = UNIT_WORDS[unit_text]
        else:
            raise ReadError(path, f"unknown POINT:UNITS {unit_text!r}: ropemocap reads mm, cm or m")
        up_axis = "Z"
        if screen is not None:
            letter = screen[1].strip().upper()[-1:]
            if letter in ("X", "Y", "Z"):
                up_axis = letter
        keep_col = np.ones(n_used, dtype=bool)
        if not include_unlabeled:
            keep_col = np.array([not n.startswith("*") for n in names], dtype=bool)
        collector = PointCollector()
        batch: list = []
        n_read = 0
        try:
            for _frame_no, pts, _analog in reader.read_frames(copy=False):
                if n_read == n_expected:
                    break  # the package's own count can be one more (see _first_frame)
                valid = (pts[:, 3] >= 0) & np.any(pts[:, :3] != 0, axis=1) & keep_col
                cols = np.flatnonzero(valid)
                batch.append((first + n_read, pts[cols, :3].astype(np.float32), cols.astype(np.int32)))
                n_read += 1
                if len(batch) == FRAMES_PER_BATCH:
                    _add_batch(collector, batch, path, units, names)
        except (MemoryError, ReadError):
            raise
        except Exception:
            raise ReadError(path, f"the file is damaged: its point data cannot be read near frame "
                                  f"{first + n_read}; re-export it") from None
        _add_batch(collector, batch, path, units, names)
    if n_read != n_expected:
        raise ReadError(path, f"the header says {n_expected} frames but the data holds {n_read}: the "
                              "file is truncated; re-export it")
    for w in caught:
        text = str(w.message).split("\n")[0].strip()
        if text and "incomplete reading" not in text and "No analog data" not in text:
            warnings_out.append(f"c3d: {text}")
    points, offsets, frame_numbers, ids = collector.build()
    if ids is None:
        ids = np.zeros(0, np.int32)
    metadata = {"x_screen": screen[0] if screen else "", "y_screen": screen[1] if screen else ""}
    return build_session(path, points=points, offsets=offsets, frame_numbers=frame_numbers, fps=fps, units=units,
                         up_axis=up_axis, fragment_ids=ids, fragment_names=names, source=str(path), format=FORMAT,
                         format_version="", metadata=metadata, warnings=warnings_out)


def _first_frame(reader) -> int:
    """The first frame number. TRIAL:ACTUAL_START_FIELD holds it as two 16-bit words, low word
    first (the package multiplies the high word by 65535, one frame short for every 65536)."""
    param = reader.get("TRIAL:ACTUAL_START_FIELD")
    if param is None:
        return int(reader.header.first_frame)
    words = param.uint16_array
    return int(words[0]) + int(words[1]) * 65536


def _parameter_blocks(handle, reader) -> int:
    """The parameter section's length in 512-byte blocks (byte 3 of its first block)."""
    here = handle.tell()
    handle.seek((int(reader.header.parameter_block) - 1) * 512 + 2)
    count = handle.read(1)
    handle.seek(here)
    return count[0] if count else 0


def _check_layout(path, fps, first, last, frame_bytes, data_start, param_end) -> None:
    """A header that cannot describe this file is refused before any frame is read."""
    if not (np.isfinite(fps) and fps > 0):
        raise ReadError(path, f"the C3D point rate is {fps!r}: the file's POINT:RATE is broken")
    if last < first:
        raise ReadError(path, f"the file is damaged: its first frame ({first}) comes after its last ({last}); "
                              "re-export it")
    n_expected = last - first + 1
    if n_expected > MAX_C3D_FRAMES:
        raise ReadError(path, f"the C3D header gives an impossible frame range ({n_expected} frames)")
    if param_end * 512 > data_start:
        raise ReadError(path, f"the file is damaged: its parameter section claims to run to block {param_end}, "
                              f"past the start of its point data (block {data_start // 512 + 1}); re-export it")
    # The data section must hold every frame the header announces: checked up front,
    # so a damaged header fails at once instead of after a long read.
    file_size = Path(path).stat().st_size
    if frame_bytes <= 0 or data_start + n_expected * frame_bytes > file_size:
        held = max(file_size - data_start, 0) // frame_bytes if frame_bytes > 0 else 0
        raise ReadError(path, f"the header says {n_expected} frames but the data holds {held}: the file is "
                              "truncated or its header damaged; re-export it")


def _add_batch(collector, batch: list, path, units: str, names: list[str]) -> None:
    """Check a batch of (frame number, points, columns), move it into `collector`, empty the batch
    (checked here, so that the check's temporaries are a batch's, not the take's)."""
    if not batch:
        return
    frames = np.fromiter((f for f, _, _ in batch), dtype=np.int64, count=len(batch))
    counts = np.fromiter((len(c) for _, _, c in batch), dtype=np.int64, count=len(batch))
    points = np.concatenate([p for _, p, _ in batch])
    ids = np.concatenate([c for _, _, c in batch])
    _check_c3d_values(path, points, units, np.repeat(frames, counts), ids, names)
    collector.add(points, ids, counts, frames)
    batch.clear()


def _check_c3d_values(path, points, units, point_frames, ids, names):
    """ReadError naming the frame and point label of the first non-finite or absurd coordinate."""
    limit = ABSURD_METRES / UNIT_TO_METRES[units]
    bad = np.flatnonzero(~np.all(np.abs(points) <= limit, axis=1))
    if len(bad):
        k = int(bad[0])
        raise ReadError(path, f"frame {int(point_frames[k])}, point {names[int(ids[k])]!r}: coordinates "
                              f"{points[k].tolist()} {units} are not finite or farther than {ABSURD_METRES:g} m "
                              "from the origin: the file is corrupt or its unit is wrong")


#: A C3D parameter dimension is one byte: labels go 255 at a time into LABELS, LABELS2, ...
LABELS_PER_PARAM = 255


def _set_point_labels(writer, names: list[str]):
    """POINT:LABELS (+LABELS2, LABELS3.. beyond 255 names, the C3D convention) and matching
    DESCRIPTIONS, which the c3d package would otherwise write as one too-large parameter."""
    group = writer.point_group
    for k in range(0, len(names), LABELS_PER_PARAM):
        part = names[k:k + LABELS_PER_PARAM]
        suffix = "" if k == 0 else str(k // LABELS_PER_PARAM + 1)
        width = max(len(n) for n in part)
        group.add_str("LABELS" + suffix, "Point labels.", "".join(n.ljust(width) for n in part), width, len(part))
        group.add_str("DESCRIPTIONS" + suffix, "Point descriptions.", " " * len(part), 1, len(part))


#: The c3d package stores a long take's frame count as float32 (POINT:LONG_FRAMES), exact up to 2^24
#: frames (a day at 194 fps); a longer C3D would not say its own length right.
MAX_C3D_WRITE_FRAMES = 2 ** 24
#: A C3D stores every frame between the first and the last frame number, and the package writes
#: about 25,000 frames a second: the frames the numbering skips may at most match the take's own
#: frames (beyond this slack), or a damaged frame number would mean hours and gigabytes of empty frames.
SKIPPED_FRAMES_SLACK = 10_000
#: TRIAL:ACTUAL_START_FIELD / ACTUAL_END_FIELD hold a frame number in two 16-bit words.
MAX_C3D_FRAME_NUMBER = 2 ** 32 - 1
#: Bytes a C3D file spends on one point of one frame (x, y, z, residual as float32).
C3D_POINT_BYTES = 16


def write_c3d(session: Session, path) -> None:
    """Write `session` as a C3D file of labelled trajectories (float32, POINT:UNITS = session units).

    One C3D point per fragment name (and "Unnamed k" for points without one);
    frames are contiguous from the first frame number (at least 1: a take
    starting below 1 is shifted to start at 1). More than 255 names go into
    POINT:LABELS2, LABELS3, ... Frames are made one at a time as the package
    writes them (memory: the session plus one frame, however many frames the
    file holds). Raises ValueError when a frame has two points with the same
    fragment ID, or when the frame numbers would need more frames than a C3D
    holds (a jump in the numbering: every frame in between is stored).
    """
    import c3d

    col_of_point, names = session.point_columns()
    n_cols = len(names)
    if n_cols > 65535:
        raise ValueError(f"{n_cols} trajectories: C3D stores at most 65535 points per frame")
    if names and max(len(n) for n in names) > 120:
        raise ValueError("a trajectory name is longer than 120 characters: C3D labels cannot hold it")
    if n_cols == 0 or session.n_frames == 0:
        raise ValueError("nothing to write: a C3D file needs at least one frame and one trajectory")
    frames = session.frame_numbers
    shift = 1 - int(frames[0]) if frames[0] < 1 else 0
    first = int(frames[0]) + shift
    n_out = int(frames[-1] - frames[0]) + 1
    _check_frame_span(session, n_out, n_cols, first, path)
    row_of_frame = frames - frames[0]
    flat = row_of_frame[session.point_frame_index] * n_cols + col_of_point
    if len(np.unique(flat)) != len(flat):
        raise ValueError("a frame has two points with the same fragment ID: cannot write them as trajectories")
    writer = c3d.Writer(point_rate=float(session.fps), point_units=session.units.ljust(4))
    _set_point_labels(writer, names)
    writer.set_start_frame(_start_for_package(first))
    up = session.up_axis
    writer.set_screen_axis("+X" if up != "X" else "+Y", f"+{up}")
    # The package keeps the frames it is given in a list and only iterates it when writing;
    # a lazy sequence in its place makes each frame when it is written (c3d 0.6, the bundled wheel).
    writer._frames = _LazyFrames(session, col_of_point, row_of_frame, n_out, n_cols)
    with open(path, "wb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the package warns that there are no analog channels
        writer.write(handle)


def _check_frame_span(session: Session, n_out: int, n_cols: int, first: int, path) -> None:
    """ValueError, with the size it would need, when the frame numbers span more than a C3D holds."""
    size = n_out * n_cols * C3D_POINT_BYTES
    where = ""
    if session.n_frames > 1:
        k = int(np.argmax(np.diff(session.frame_numbers)))
        where = (f"; the numbering jumps from frame {int(session.frame_numbers[k])} to "
                 f"{int(session.frame_numbers[k + 1])}")
    span = (f"frame numbers {int(session.frame_numbers[0])}..{int(session.frame_numbers[-1])} need {n_out} C3D frames "
            f"(C3D stores every frame in between: {size / 1e9:.1f} GB for {n_cols} trajectories){where}")
    instead = "write .csv or .trc instead (they keep only the frames that exist)"
    if n_out > MAX_C3D_WRITE_FRAMES:
        raise ValueError(f"{span}, more than the {MAX_C3D_WRITE_FRAMES} frames a C3D file can count: the take's "
                         f"frame numbers are probably damaged; {instead}")
    skipped = n_out - session.n_frames
    if skipped > max(session.n_frames, SKIPPED_FRAMES_SLACK):
        raise ValueError(f"{span}: {skipped} of them empty, more than the take's own {session.n_frames} frames; "
                         f"the numbering is probably damaged; {instead}")
    if max(first + n_out - 1, _start_for_package(first)) > MAX_C3D_FRAME_NUMBER:
        raise ValueError(f"the last frame number {first + n_out - 1} is beyond what C3D stores "
                         f"({MAX_C3D_FRAME_NUMBER}): write .csv or .trc instead")
    free = _free_bytes(Path(path).resolve().parent)
    if free is not None and size > free:
        raise ValueError(f"{span}; the disk has {free / 1e9:.1f} GB free: free some space or {instead}")


def _free_bytes(folder: Path):
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _start_for_package(first: int) -> int:
    """The start frame to hand the package so that the file stores `first`: its writer reads the
    start back through the same one-short decoding as its reader (low + high * 65535) and stores
    that, so give it the x whose decoding is `first` (x - (x >> 16) == first)."""
    x = first
    while x - (x >> 16) != first:
        x = first + (x >> 16)
    return x


class _LazyFrames:
    """The C3D frames of a session, made on demand: (M, 5) float32 x, y, z, residual (0 = seen,
    -1 = missing), cameras; and no analog. One buffer is reused (the writer copies each frame out)."""

    def __init__(self, session: Session, col_of_point, row_of_frame, n_out: int, n_cols: int):
        self.session, self.cols, self.rows = session, col_of_point, row_of_frame
        self.n_out, self.n_cols = n_out, n_cols
        self.analog = np.zeros((0, 0), dtype=np.float32)

    def __len__(self) -> int:
        return self.n_out

    def __bool__(self) -> bool:
        return self.n_out > 0

    def __getitem__(self, k: int):
        j = int(np.searchsorted(self.rows, k))
        return self._frame(np.zeros((self.n_cols, 5), np.float32), j if j < len(self.rows) and self.rows[j] == k
                           else None), self.analog

    def __iter__(self):
        buf = np.zeros((self.n_cols, 5), np.float32)
        j = 0
        for k in range(self.n_out):
            present = j < len(self.rows) and self.rows[j] == k
            yield self._frame(buf, j if present else None), self.analog
            j += present

    def _frame(self, buf: np.ndarray, j):
        buf[:] = 0.0
        buf[:, 3] = -1.0
        if j is not None:
            lo, hi = int(self.session.offsets[j]), int(self.session.offsets[j + 1])
            cols = self.cols[lo:hi]
            buf[cols, :3] = self.session.points[lo:hi]
            buf[cols, 3] = 0.0
        return buf

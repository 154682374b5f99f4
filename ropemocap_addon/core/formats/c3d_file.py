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

import warnings
from pathlib import Path

import numpy as np

from ..session import UNIT_TO_METRES, ReadError, Session
from .text import ABSURD_METRES, build_session, open_capture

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


def read_c3d(path, include_unlabeled: bool = True) -> Session:
    """Read a C3D file's 3D points (analog channels are ignored).

    Points (N, 3) float32 in the file's POINT:UNITS, the file's axes; one
    fragment per C3D point label. ``include_unlabeled=False`` drops points whose
    label starts with "*" (Vicon's unlabelled trajectories).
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
            first = int(reader.first_frame)
            n_expected = int(reader.frame_count)
        except Exception as exc:
            raise ReadError(path, f"not a valid C3D file ({type(exc).__name__}: {exc}); check that the "
                                  "file is complete") from None
        if not (np.isfinite(fps) and fps > 0):
            raise ReadError(path, f"the C3D point rate is {fps!r}: the file's POINT:RATE is broken")
        if n_expected < 0 or n_expected > 50_000_000:
            raise ReadError(path, f"the C3D header gives an impossible frame range ({n_expected} frames)")
        # The data section must hold every frame the header announces: checked up front,
        # so a damaged header fails at once instead of after a long read.
        try:
            word = 4 if reader.point_scale < 0 else 2
            frame_bytes = word * (4 * n_used + int(reader.analog_used) * int(reader.analog_per_frame))
            data_start = (int(reader.header.data_block) - 1) * 512
        except Exception as exc:
            raise ReadError(path, f"not a valid C3D file: its point/analog parameters are broken "
                                  f"({type(exc).__name__}: {exc})") from None
        file_size = path.stat().st_size
        if frame_bytes <= 0 or data_start + n_expected * frame_bytes > file_size:
            held = max(file_size - data_start, 0) // frame_bytes if frame_bytes > 0 else 0
            raise ReadError(path, f"the header says {n_expected} frames but the data holds {held}: the file is "
                                  "truncated or its header damaged; re-export it")
        units_param = reader.get("POINT:UNITS")
        unit_text = units_param.string_value.strip().lower() if units_param is not None else ""
        if not unit_text:
            units = "mm"
            warnings_out.append("the file has no POINT:UNITS: assumed millimetres (the C3D default)")
        elif unit_text in UNIT_WORDS:
            units = UNIT_WORDS[unit_text]
        else:
            raise ReadError(path, f"unknown POINT:UNITS {unit_text!r}: ropemocap reads mm, cm or m")
        screen = reader.get_screen_axis()
        up_axis = "Z"
        if screen is not None:
            letter = screen[1].strip().upper()[-1:]
            if letter in ("X", "Y", "Z"):
                up_axis = letter
        names = _labels(reader, n_used)
        keep_col = np.ones(n_used, dtype=bool)
        if not include_unlabeled:
            keep_col = np.array([not n.startswith("*") for n in names], dtype=bool)
        frame_list, pts_list, col_list, counts = [], [], [], []
        try:
            for frame_no, pts, _analog in reader.read_frames(copy=False):
                valid = (pts[:, 3] >= 0) & np.any(pts[:, :3] != 0, axis=1) & keep_col
                cols = np.flatnonzero(valid)
                frame_list.append(int(frame_no))
                pts_list.append(pts[cols, :3].astype(np.float32))
                col_list.append(cols.astype(np.int32))
                counts.append(len(cols))
        except Exception as exc:
            raise ReadError(path, f"the C3D data section is damaged near frame {len(frame_list) + first} "
                                  f"({type(exc).__name__}: {exc})") from None
    if len(frame_list) != n_expected:
        raise ReadError(path, f"the header says {n_expected} frames but the data holds {len(frame_list)}: the "
                              "file is truncated; re-export it")
    for w in caught:
        text = str(w.message).split("\n")[0].strip()
        if text and "incomplete reading" not in text and "No analog data" not in text:
            warnings_out.append(f"c3d: {text}")
    points = np.concatenate(pts_list) if pts_list else np.zeros((0, 3), np.float32)
    ids = np.concatenate(col_list) if col_list else np.zeros(0, np.int32)
    offsets = np.zeros(len(counts) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    frame_of_point = np.repeat(np.arange(len(counts)), counts)
    _check_c3d_values(path, points, units, np.asarray(frame_list), frame_of_point, ids, names)
    metadata = {"x_screen": screen[0] if screen else "", "y_screen": screen[1] if screen else ""}
    return build_session(path, points=points, offsets=offsets,
                         frame_numbers=np.asarray(frame_list, dtype=np.int64), fps=fps, units=units, up_axis=up_axis,
                         fragment_ids=ids, fragment_names=names, source=str(path), format=FORMAT, format_version="",
                         metadata=metadata, warnings=warnings_out)


def _check_c3d_values(path, points, units, frames, frame_of_point, ids, names):
    """ReadError naming the frame and point label of the first non-finite or absurd coordinate."""
    limit = ABSURD_METRES / UNIT_TO_METRES[units]
    bad = np.flatnonzero(~np.all(np.abs(points) <= limit, axis=1))
    if len(bad):
        k = int(bad[0])
        raise ReadError(path, f"frame {int(frames[frame_of_point[k]])}, point {names[int(ids[k])]!r}: coordinates "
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


def write_c3d(session: Session, path) -> None:
    """Write `session` as a C3D file of labelled trajectories (float32, POINT:UNITS = session units).

    One C3D point per fragment name (and "Unnamed k" for points without one);
    frames are contiguous from the first frame number (at least 1: a take
    starting below 1 is shifted to start at 1). More than 255 names go into
    POINT:LABELS2, LABELS3, ... Raises ValueError when a frame has two points
    with the same fragment ID.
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
    row_of_frame = frames - frames[0]
    frame_of_point = session.point_frame_index
    flat = row_of_frame[frame_of_point] * n_cols + col_of_point
    if len(np.unique(flat)) != len(flat):
        raise ValueError("a frame has two points with the same fragment ID: cannot write them as trajectories")
    dense = np.zeros((n_out, n_cols, 5), dtype=np.float32)
    dense[:, :, 3] = -1.0  # residual -1 = no sample
    dense.reshape(-1, 5)[flat, :3] = session.points
    dense.reshape(-1, 5)[flat, 3] = 0.0
    writer = c3d.Writer(point_rate=float(session.fps), point_units=session.units.ljust(4))
    _set_point_labels(writer, names)
    writer.set_start_frame(first)
    up = session.up_axis
    writer.set_screen_axis("+X" if up != "X" else "+Y", f"+{up}")
    empty_analog = np.zeros((0, 0), dtype=np.float32)
    writer.add_frames([(dense[k], empty_analog) for k in range(n_out)])
    with open(path, "wb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the package warns that there are no analog channels
        writer.write(handle)

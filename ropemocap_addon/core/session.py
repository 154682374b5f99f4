"""The one data model that flows from reader to tracker to Blender.

A capture session is a sequence of frames; each frame is an *unordered* set of
3D points (thesis 3.2: ``f^i = [p_1^i, ..., p_q^i]``). We keep every point of
the take in one ragged array instead of a list of per-frame arrays, so that
whole-take operations (unit conversion, bounds, writing) are single numpy
calls and a ten-minute take costs one allocation, not 72,000.

Coordinates stay in the file's own length unit and axes inside the core.
Conversion to metres or to Blender's Z-up happens only at the named
boundaries in :mod:`ropemocap_addon.core.units`.

Why float32 for points: an hour-long 120 fps take with 60 points a frame is
26 million points; float32 keeps that at 311 MB (float64 would double it) and
Blender stores keyframes as float32 anyway. float32 resolves 0.25 µm at 4 m
in millimetres, about 400 times finer than an optical system's noise, so no
measurable accuracy is lost; values written back out are the stored float32
values, printed with at least 6 decimals.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Length units we understand, and the factor that turns one of them into metres.
UNIT_TO_METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001}

#: Axis that points up in the file's coordinates.
UP_AXES = ("X", "Y", "Z")


class ReadError(Exception):
    """A capture file could not be read. Raised by every reader, never anything else.

    The message names the file, the line (1-based) and column where known, and
    what to do about it, so the CLI and the Blender operator can show it as it is.
    """

    def __init__(self, path, message, line=None, column=None):
        self.path = str(path)
        self.line = line
        self.column = column
        self.reason = message
        where = self.path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column}"
        super().__init__(f"{where}: {message}")


@dataclass
class Session:
    """All points of one take, frame by frame.

    Shapes: N = total number of points in the take, F = number of frames.
    """

    #: (N, 3) float32. Every point of every frame, frame by frame, in the file's
    #: own length unit and axes. A missing sample is simply absent (never NaN).
    points: np.ndarray
    #: (F + 1,) int64. Frame k's points are ``points[offsets[k]:offsets[k + 1]]``;
    #: ``offsets[0] == 0`` and ``offsets[-1] == N``. Non-decreasing.
    offsets: np.ndarray
    #: (F,) int64. The frame numbers as written in the file (need not start at 0
    #: or be contiguous, but strictly increasing).
    frame_numbers: np.ndarray
    #: Export frame rate in frames per second (the rate the frames are spaced at).
    fps: float
    #: The file's length unit: one of ``UNIT_TO_METRES``'s keys.
    units: str = "m"
    #: Which file axis points up ("Y" for Motive, "Z" for Vicon/C3D usually).
    up_axis: str = "Y"
    #: (N,) int32 or None. Per point, an index into ``fragment_names``: the ID the
    #: capture software gave that sample (Motive "Unlabeled 1036", a C3D label).
    #: -1 where the point has none. None when the format has no IDs at all.
    #: A fragment is *not* a marker's identity: one physical marker appears under
    #: many fragment IDs over a take.
    fragment_ids: np.ndarray | None = None
    #: The fragment names, indexed by ``fragment_ids``.
    fragment_names: list[str] = field(default_factory=list)
    #: Where the session came from, for messages ("" when made in memory).
    source: str = ""
    #: Detected format, e.g. "motive-csv", "c3d", "long-csv".
    format: str = ""
    #: The format's version as the file states it, e.g. "1.23" ("" when none).
    format_version: str = ""
    #: Take name and other header facts worth keeping (strings only).
    metadata: dict = field(default_factory=dict)
    #: Non-fatal problems found while reading (unknown version, skipped columns).
    warnings: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.points = np.ascontiguousarray(self.points, dtype=np.float32).reshape(-1, 3)
        self.offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        self.frame_numbers = np.ascontiguousarray(self.frame_numbers, dtype=np.int64)
        if self.fragment_ids is not None:
            self.fragment_ids = np.ascontiguousarray(self.fragment_ids, dtype=np.int32)
        self.validate()

    # --- invariants -------------------------------------------------------------

    def validate(self):
        """Raise ValueError when the arrays do not describe one consistent take."""
        n = len(self.points)
        f = len(self.frame_numbers)
        if self.offsets.shape != (f + 1,):
            raise ValueError(f"offsets must have shape ({f + 1},), got {self.offsets.shape}")
        if self.offsets[0] != 0 or self.offsets[-1] != n:
            raise ValueError("offsets must start at 0 and end at the number of points")
        if f > 1 and np.any(np.diff(self.offsets) < 0):
            raise ValueError("offsets must be non-decreasing")
        if f > 1 and np.any(np.diff(self.frame_numbers) <= 0):
            raise ValueError("frame numbers must be strictly increasing")
        if self.units not in UNIT_TO_METRES:
            raise ValueError(f"unknown length unit {self.units!r}")
        if self.up_axis not in UP_AXES:
            raise ValueError(f"unknown up axis {self.up_axis!r}")
        if not (self.fps > 0 and np.isfinite(self.fps)):
            raise ValueError(f"frame rate must be positive, got {self.fps!r}")
        if self.fragment_ids is not None:
            if self.fragment_ids.shape != (n,):
                raise ValueError("fragment_ids must have one entry per point")
            if n and (self.fragment_ids.max() >= len(self.fragment_names) or self.fragment_ids.min() < -1):
                raise ValueError("fragment_ids must index fragment_names or be -1")
        if n and not np.all(np.isfinite(self.points)):
            raise ValueError("points must be finite (leave a missing sample out instead)")

    # --- convenience ------------------------------------------------------------

    @property
    def n_frames(self) -> int:
        return len(self.frame_numbers)

    @property
    def n_points(self) -> int:
        return len(self.points)

    @property
    def counts(self) -> np.ndarray:
        """(F,) int64: how many points each frame has."""
        return np.diff(self.offsets)

    @property
    def metres_per_unit(self) -> float:
        return UNIT_TO_METRES[self.units]

    @property
    def up_index(self) -> int:
        return UP_AXES.index(self.up_axis)

    @property
    def point_frame_index(self) -> np.ndarray:
        """(N,) int64: per point, the index (0..F-1) of its frame."""
        return np.repeat(np.arange(self.n_frames, dtype=np.int64), self.counts)

    def frame_index(self, frame_number: int) -> int:
        """Index (0..F-1) of a file frame number; KeyError when the take has no such frame."""
        k = int(np.searchsorted(self.frame_numbers, frame_number))
        if k >= self.n_frames or self.frame_numbers[k] != frame_number:
            raise KeyError(frame_number)
        return k

    def frame_points(self, k: int) -> np.ndarray:
        """(q, 3) float32 view of frame index k's points."""
        return self.points[self.offsets[k] : self.offsets[k + 1]]

    def frame_fragment_names(self, k: int) -> list[str | None]:
        """Per point of frame index k, its fragment name or None."""
        if self.fragment_ids is None:
            return [None] * int(self.counts[k])
        ids = self.fragment_ids[self.offsets[k] : self.offsets[k + 1]]
        return [self.fragment_names[i] if i >= 0 else None for i in ids]

    @property
    def times(self) -> np.ndarray:
        """(F,) float64 seconds from frame 0, derived from frame numbers and fps
        (never from a file's rounded Time column)."""
        return (self.frame_numbers - self.frame_numbers[0]) / self.fps if self.n_frames else np.zeros(0)

    @classmethod
    def from_frames(cls, frames, frame_numbers=None, fps=120.0, names=None, **kw) -> Session:
        """Build a session from a list of (q_k, 3) arrays, optionally with a list of
        per-frame lists of fragment names (None for a point without one)."""
        counts = [len(f) for f in frames]
        offsets = np.zeros(len(frames) + 1, dtype=np.int64)
        np.cumsum(counts, out=offsets[1:])
        points = (np.concatenate([np.asarray(f, dtype=np.float32).reshape(-1, 3) for f in frames]) if frames
                  else np.zeros((0, 3), np.float32))
        if frame_numbers is None:
            frame_numbers = np.arange(len(frames))
        frag_ids = None
        frag_names: list[str] = []
        if names is not None:
            index: dict[str, int] = {}
            ids = []
            for per_frame in names:
                for name in per_frame:
                    if name is None:
                        ids.append(-1)
                    else:
                        ids.append(index.setdefault(name, len(index)))
            frag_ids = np.asarray(ids, dtype=np.int32)
            frag_names = list(index)
        return cls(points=points, offsets=offsets, frame_numbers=np.asarray(frame_numbers), fps=fps,
                   fragment_ids=frag_ids, fragment_names=frag_names, **kw)

    @classmethod
    def from_dense(cls, dense, names=None, frame_numbers=None, fps=120.0, **kw) -> Session:
        """Build a session from labelled trajectories.

        `dense` is (F, M, 3), NaN where trajectory m has no sample at frame k;
        `names` gives the M trajectory names (they become fragment names).
        """
        dense = np.asarray(dense)
        n_frames, n_traj = dense.shape[:2]
        present = np.all(np.isfinite(dense), axis=2)  # (F, M)
        offsets = np.zeros(n_frames + 1, dtype=np.int64)
        np.cumsum(present.sum(axis=1), out=offsets[1:])
        points = dense[present]
        frag_ids = None
        frag_names: list[str] = []
        if names is not None:
            frag_names = [str(n) for n in names]
            frag_ids = np.broadcast_to(np.arange(n_traj, dtype=np.int32), (n_frames, n_traj))[present]
        if frame_numbers is None:
            frame_numbers = np.arange(n_frames)
        return cls(points=points, offsets=offsets, frame_numbers=np.asarray(frame_numbers), fps=fps,
                   fragment_ids=frag_ids, fragment_names=frag_names, **kw)

    def to_dense(self):
        """(F, M, 3) float32 with NaN for missing samples, and the M column names.

        Column m is fragment m (so a named trajectory becomes one column). Points
        without a fragment ID get their own columns, "Unnamed 1", "Unnamed 2", ...,
        by their order within the frame. Raises ValueError when one frame has two
        points with the same fragment ID (that cannot be written as columns).
        """
        ids, names = self.point_columns()
        n_cols = len(names)
        flat = self.point_frame_index * n_cols + ids
        if len(np.unique(flat)) != len(flat):
            raise ValueError("a frame has two points with the same fragment ID")
        dense = np.full((self.n_frames, n_cols, 3), np.nan, dtype=np.float32)
        dense.reshape(-1, 3)[flat] = self.points
        return dense, names

    def point_columns(self):
        """-> (column (N,) int64 of each point, the M column names), as to_dense and the writers lay them out.

        Column m < len(fragment_names) is fragment m; points without a fragment
        ID go to columns "Unnamed 1", "Unnamed 2", ... by their order within the
        frame (the first such point of every frame in "Unnamed 1").
        """
        names = list(self.fragment_names)
        n_named = len(names)
        if self.fragment_ids is None:
            ids = np.full(self.n_points, -1, dtype=np.int64)
        else:
            ids = self.fragment_ids.astype(np.int64)
        unnamed = ids < 0
        if np.any(unnamed):
            # rank of each unnamed point among the unnamed points of its frame
            frames_u = self.point_frame_index[unnamed]
            first = np.searchsorted(frames_u, frames_u, side="left")
            rank = np.arange(len(frames_u)) - first
            ids = ids.copy()
            ids[unnamed] = n_named + rank
            names += [f"Unnamed {i + 1}" for i in range(int(rank.max()) + 1)]
        return ids, names

    def summary(self) -> dict:
        """Facts for `info` and reports (plain Python types)."""
        counts = self.counts
        return {
            "source": self.source,
            "format": self.format,
            "format_version": self.format_version,
            "fps": float(self.fps),
            "frames": int(self.n_frames),
            "first_frame": int(self.frame_numbers[0]) if self.n_frames else None,
            "last_frame": int(self.frame_numbers[-1]) if self.n_frames else None,
            "units": self.units,
            "up_axis": self.up_axis,
            "points": int(self.n_points),
            "points_per_frame_min": int(counts.min()) if self.n_frames else 0,
            "points_per_frame_median": float(np.median(counts)) if self.n_frames else 0.0,
            "points_per_frame_max": int(counts.max()) if self.n_frames else 0,
            "fragments": (len(np.unique(self.fragment_ids[self.fragment_ids >= 0]))
                          if self.fragment_ids is not None else None),
            "warnings": list(self.warnings),
        }

"""What goes into the tracker and what comes out: the contract shared by the
CLI (`track`), the Blender layer and the benchmarks.

Lengths in TrackParams are metres (converted from the file's units inside the
tracker); positions in TrackResult are in the file's own units and axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: rope_status values
OBSERVED = 0  # the trace took a real input point at this frame
INVENTED = 1  # no input point: the position is the tracker's estimate (thesis: temporary marker)


@dataclass
class RopeSelection:
    """How the animator names the rope markers at the init frame."""

    #: "ids" (fragment names present at the init frame), "box" (axis-aligned box
    #: in file coordinates) or "auto" (find the rope automatically).
    kind: str
    #: Fragment names, with kind == "ids", e.g. ["Unlabeled 1036", ...].
    names: list[str] = field(default_factory=list)
    #: (2, 3) float: box corners (any order) in file units, with kind == "box".
    box: np.ndarray | None = None
    #: Indices into session.points of frame init's points, with kind == "points"
    #: (what the Blender layer passes after a lasso selection). Optional.
    point_indices: np.ndarray | None = None


@dataclass
class TrackParams:
    """Tracker settings. None means "choose from rope physics and capture rate"."""

    method: str = "default"  # "default" or "thesis"
    online: bool = False  # causal (forward only, as the thesis); default is offline
    gamma_m: float | None = None  # γ, search radius in metres
    max_temp_markers: int | None = None  # init phase: drop a trace with more temporary markers
    init_window: int | None = None  # frames followed after the init frame to learn rest spacing


@dataclass
class TrackResult:
    """Everything the tracker found. F = frames, R = rope traces, N = input points."""

    #: (F,) int64, the session's frame numbers.
    frame_numbers: np.ndarray
    #: (F, R, 3) float32, each trace's position per frame in file units/axes,
    #: observed or invented. Trace 0..R-1 in rope order (trace 0 = higher end at init;
    #: ends within 2 cm of one height: the one with the larger first horizontal coordinate).
    rope: np.ndarray
    #: (F, R) uint8, OBSERVED or INVENTED.
    rope_status: np.ndarray
    #: (F, R) int64, index into session.points of the observed point; -1 when invented.
    rope_point_index: np.ndarray
    #: (N,) int32, per input point: the rope trace it belongs to, or -1.
    point_trace: np.ndarray
    #: (N,) int32, per input point not taken by the rope: its character trajectory
    #: id (0..C-1, stable, ordered by first appearance), -1 for noise; -2 for rope points.
    point_track: np.ndarray
    #: (R - 1,) float64, rest spacing l_j between consecutive traces, in file units.
    rest_spacing: np.ndarray
    #: frame number the tracker was initialised at.
    init_frame: int
    #: The parameters actually used (defaults resolved), in metres / frames.
    params: dict = field(default_factory=dict)
    #: Seconds spent per stage ("init", "rope", "character", ...).
    timings: dict = field(default_factory=dict)
    #: Non-fatal notes (e.g. auto-detection confidence).
    notes: list[str] = field(default_factory=list)

    @property
    def n_traces(self) -> int:
        return self.rope.shape[1]

"""Tracker settings with every default resolved from rope physics and the capture rate.

All lengths here are metres (TrackParams' convention); :meth:`Resolved.units`
converts one to the session's own length unit, because the tracker compares
distances between stored float32 points in file units (converting 26 million
points to metres would double the memory for nothing).

Physical assumptions behind the defaults (a jump rope is the hard case):

* ``ROPE_ACCEL_MAX`` 200 m/s²: a jump rope's middle turns at ~12 m/s on a
  ~0.7 m radius (v²/r ≈ 200 m/s²). A constant-velocity prediction is off by
  ½·a·Δt² per frame: 7 mm at 120 fps, 28 mm at 60 fps.
* ``ROPE_SPEED_MAX`` 20 m/s: the fastest a rope marker moves; a capture
  software fragment that jumps further in one frame is split.
* ``MARKER_NOISE`` 0.03 m: the floor of γ (reconstruction noise, a marker's
  tape width, the centroid shift of two merged markers, calibration drift).
* ``SPACING_TOL`` 0.015 m and ``ROPE_STRETCH`` 5 %: the chord between two
  markers is never longer than the rope between them (its rest spacing, measured
  straight at idle) by more than the rope's stretch plus a marker's width; it may
  get shorter (bends).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .api import TrackParams

ROPE_ACCEL_MAX = 200.0  # m/s²
ROPE_SPEED_MAX = 20.0  # m/s
MARKER_NOISE = 0.03  # m
SPACING_TOL = 0.015  # m
ROPE_STRETCH = 0.05  # fraction of rest spacing
CHARACTER_ACCEL_MAX = 60.0  # m/s², a hand or foot
CHARACTER_GAP_SECONDS = 0.25  # fragments of a character marker are joined across gaps up to this
NOISE_SECONDS = 0.1  # a trajectory shorter than this ...
NOISE_DISTANCE = 0.25  # m ... and this far from every other point is noise


@dataclass
class Resolved:
    """TrackParams with no None left (metres, frames), plus derived tolerances."""

    method: str
    online: bool
    gamma_m: float  # γ: search radius around a prediction
    max_temp_markers: int  # init: a trace with more temporary markers in the window is dropped
    init_window: int  # frames (the init frame included) followed to learn the rest spacing
    stretch: float  # allowed relative stretch of a rope segment
    spacing_tol_m: float  # absolute slack on every rest-spacing test
    jump_m: float  # a fragment moving further than this in one frame is split
    gamma_growth: float  # γ grows by this fraction per frame of a gap (default method)
    gamma_max_m: float  # ... up to this
    char_gap_frames: int  # character fragments are joined across gaps up to this many frames
    char_accel_m: float  # m/s², for the character join radius
    noise_frames: int  # trajectories shorter than this (frames) ...
    noise_distance_m: float  # ... and this far from everything are noise
    fps: float
    metres_per_unit: float

    def units(self, metres: float) -> float:
        """A length in metres -> the session's unit."""
        return metres / self.metres_per_unit

    def as_dict(self) -> dict:
        return asdict(self)


def resolve(params: TrackParams, fps: float, metres_per_unit: float, frames_after_init: int) -> Resolved:
    """Fill every None of `params` from physics and `fps`.

    `frames_after_init` = frames from the init frame (included) to the end of the take.
    """
    if params.method not in ("default", "thesis"):
        from .errors import TrackError

        raise TrackError(f"unknown tracking method {params.method!r}: use 'default' or 'thesis'")
    # A rate and a radius that no rope capture has are refused here, before anything is sized by
    # them (windows of round(0.25 * fps) frames, a rope simulated with 480 / fps substeps a frame,
    # neighbour searches within γ): 1e-6 fps would otherwise run for days, γ = 1e300 overflow.
    # Below 1 fps a rope marker (ROPE_SPEED_MAX) can move 20 m between two frames, across any capture
    # volume (capture_volume_m); no optical system records faster than 100 kHz; a search radius wider
    # than the capture volume matches every point.
    import math

    from .errors import TrackError

    min_fps, max_fps, capture_volume_m = 1.0, 100_000.0, 20.0
    what = "check the file's frame rate (Export Frame Rate, DataRate, POINT:RATE)"
    if not (math.isfinite(fps) and fps >= min_fps):
        raise TrackError(f"frame rate {fps:g} fps is below {min_fps:g} fps: between two frames a rope marker could "
                         f"move {ROPE_SPEED_MAX / fps:g} m, farther than any capture volume; {what}")
    if fps > max_fps:
        raise TrackError(f"frame rate {fps:g} fps is above {max_fps:g} fps, faster than any optical capture "
                         f"system records; {what}")
    if params.gamma_m is not None and not (math.isfinite(params.gamma_m) and 0 < params.gamma_m <= capture_volume_m):
        raise TrackError(f"--gamma must be a positive length in metres up to {capture_volume_m:g} (a capture "
                         f"volume; a wider search radius matches every point), got {params.gamma_m:g}")
    dt = 1.0 / fps
    # γ: noise floor plus the constant-velocity error over two frames (one missed sample).
    gamma = params.gamma_m if params.gamma_m is not None else MARKER_NOISE + 0.5 * ROPE_ACCEL_MAX * (2 * dt) ** 2
    if not 0 < gamma <= capture_volume_m:
        raise TrackError(f"at {fps:g} fps the search radius γ would have to be {gamma:.0f} m (a rope marker "
                         f"accelerating at {ROPE_ACCEL_MAX:g} m/s² strays that far from its predicted position over "
                         f"two frames), wider than a capture volume ({capture_volume_m:g} m): the frame rate is "
                         "probably wrong; if it is right, give the radius yourself (--gamma)")
    # A quarter of a second of an idle rope is plenty to average the rest spacing.
    window = params.init_window if params.init_window is not None else max(3, round(0.25 * fps))
    window = max(1, min(int(window), int(frames_after_init)))
    max_temp = params.max_temp_markers if params.max_temp_markers is not None else window // 3
    if max_temp < 0:
        from .errors import TrackError

        raise TrackError(f"--max-temp-markers must be 0 or more, got {max_temp}")
    return Resolved(
        method=params.method,
        online=bool(params.online),
        gamma_m=float(gamma),
        max_temp_markers=int(max_temp),
        init_window=int(window),
        stretch=ROPE_STRETCH,
        spacing_tol_m=SPACING_TOL,
        jump_m=ROPE_SPEED_MAX * dt + MARKER_NOISE,
        gamma_growth=0.5,
        gamma_max_m=0.5,
        char_gap_frames=max(1, round(CHARACTER_GAP_SECONDS * fps)),
        char_accel_m=CHARACTER_ACCEL_MAX,
        noise_frames=max(2, round(NOISE_SECONDS * fps)),
        noise_distance_m=NOISE_DISTANCE,
        fps=float(fps),
        metres_per_unit=float(metres_per_unit),
    )

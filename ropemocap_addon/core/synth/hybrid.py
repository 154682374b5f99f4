"""The real-data hybrid: a simulated rope held by the real hand of a Vicon capture.

The body markers are the 51 real markers of ezc3d's ``Vicon.c3d`` (100 Hz,
580 frames, millimetres, Z up; MIT licence, pyomeca/ezc3d), read at generation
time with the ``c3d`` package from the copy the tests use (tests/data/ezc3d/).
The capture starts mid-motion, so the first frame is held for ``HOLD_S``
seconds in front of it: the idle stretch where the rope lies still on the
floor beside the resting hand. The rope's end is held just beyond the index
knuckle marker (``Daphnee:INDEX``), in the direction from the wrist marker.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .. import units as unit_conv
from ..errors import CommandError
from .rope import RopeParams, settle_shape
from .scenarios import Scene

#: the real capture kept with the tests (tests/data/README.md), relative to the repository root
DEFAULT_VICON = Path(__file__).resolve().parents[3] / "tests" / "data" / "ezc3d" / "Vicon.c3d"
#: environment variable naming another copy of Vicon.c3d
VICON_ENV = "ROPEMOCAP_VICON_C3D"
HAND_MARKER = "Daphnee:INDEX"
WRIST_MARKER = "Daphnee:WRIST"
#: the grip is this far beyond the hand marker (m)
GRIP_BEYOND_M = 0.04
HOLD_S = 0.6
#: radius of the occluder sphere around each real marker (m)
OCCLUDER_RADIUS_M = 0.04


def vicon_path(path=None) -> Path:
    """The Vicon.c3d to read: `path`, else $ROPEMOCAP_VICON_C3D, else tests/data/ezc3d/Vicon.c3d."""
    return Path(path or os.environ.get(VICON_ENV) or DEFAULT_VICON)


def read_vicon_markers(path=None):
    """(F, M, 3) float64 marker positions in metres, Motive axes (Y up), NaN where missing;
    the M labels; the file's frame rate."""
    p = vicon_path(path)
    if not p.is_file():
        raise CommandError(f"the hybrid scenario needs Vicon.c3d (ezc3d's test file), not found at {p}: "
                           f"set {VICON_ENV}=/path/to/Vicon.c3d")
    try:
        import c3d
    except ImportError:
        raise CommandError("the hybrid scenario needs the 'c3d' package (bundled as a wheel with the "
                           "extension; in a plain Python: pip install c3d)") from None
    with open(p, "rb") as handle:
        reader = c3d.Reader(handle)
        labels = [label.strip() for label in reader.point_labels]
        rate = float(reader.point_rate)
        unit = reader.get("POINT:UNITS").string_value.strip() or "mm"
        frames = [pts for _, pts, _ in reader.read_frames()]
    data = np.array(frames, dtype=np.float64)  # (F, M, 5): x, y, z, residual, cameras
    xyz = data[..., :3].copy()
    xyz[data[..., 3] < 0] = np.nan           # c3d marks a missing sample with a negative residual
    z_up_m = unit_conv.file_to_blender(xyz, unit, "Z")         # metres, Z up (no axis change)
    y_up_m = unit_conv.blender_to_file(z_up_m, "m", "Y")       # metres, Motive's Y up
    return y_up_m, labels, rate


def _fill_gaps(path):
    """(F, 3) with NaN samples linearly interpolated (ends held)."""
    out = path.copy()
    ok = np.all(np.isfinite(path), axis=1)
    if not ok.any():
        raise CommandError("the hybrid's hand marker has no samples at all")
    idx = np.arange(len(path))
    for k in range(3):
        out[:, k] = np.interp(idx, idx[ok], path[ok, k])
    return out


def vicon_hybrid_scene(seconds=None, path=None):
    """(Scene, fps) of the hybrid. `seconds` trims the take (None: the whole file)."""
    markers, labels, fps = read_vicon_markers(path)
    for needed in (HAND_MARKER, WRIST_MARKER):
        if needed not in labels:
            raise CommandError(f"{vicon_path(path)} has no marker {needed!r}; this is not ezc3d's Vicon.c3d")
    hold = int(round(HOLD_S * fps))
    markers = np.concatenate([np.repeat(markers[:1], hold, axis=0), markers])
    if seconds is not None:
        markers = markers[: max(int(round(seconds * fps)), hold + 1)]
    hand = _fill_gaps(markers[:, labels.index(HAND_MARKER)])
    wrist = _fill_gaps(markers[:, labels.index(WRIST_MARKER)])
    along = hand - wrist
    grip = hand + GRIP_BEYOND_M * along / np.linalg.norm(along, axis=1, keepdims=True)

    rope = RopeParams(length_m=1.5, n_markers=10, bend_compliance=1.5, drag_per_s=0.25)
    # lay the rope on the floor pointing away from the body (torso centre -> hand, horizontally)
    body = [k for k, name in enumerate(labels) if name.startswith("Daphnee:")]
    centre = np.nanmean(markers[0, body], axis=0)
    away = grip[0] - centre
    away[1] = 0.0
    initial = settle_shape(rope, grip[0], away)

    centres = np.where(np.isfinite(markers), markers, 1e6)
    radii = np.full(markers.shape[1], OCCLUDER_RADIUS_M)
    scene = Scene(rope=rope, pins={0: grip}, initial=initial, skeleton=None, character=markers,
                  character_names=labels, occluder_centres=centres, occluder_radii=radii, colliders=None,
                  idle_end=hold - 1,
                  holders={"end0": f"{HAND_MARKER} (+{GRIP_BEYOND_M * 100:.0f} cm)", "end1": "free"},
                  notes=f"real markers of Vicon.c3d with a simulated rope; frames 0-{hold - 1} hold the "
                        f"file's first frame, frame {hold} onwards are its frames 1..",
                  extra={"source_file": "ezc3d/Vicon.c3d (pyomeca/ezc3d, MIT licence)", "held_frames": hold})
    return scene, fps

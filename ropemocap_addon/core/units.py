"""The only place that converts lengths and axes.

Inside the core every coordinate is in the file's own unit and axes; these
functions are the named boundaries where that changes (to metres for
thresholds and physics, to Blender's right-handed Z-up for the scene).
"""

from __future__ import annotations

import numpy as np

from .session import UNIT_TO_METRES

#: Rotation taking a right-handed Y-up frame (Motive, OpenSim TRC) to a
#: right-handed Z-up one (Blender): (x, y, z) -> (x, -z, y).
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def metres_per(units: str) -> float:
    """How many metres one of `units` is ("mm" -> 0.001)."""
    return UNIT_TO_METRES[units]


def to_metres(values, units: str):
    """Lengths in `units` -> metres (array or scalar, float64)."""
    return np.asarray(values, dtype=np.float64) * UNIT_TO_METRES[units]


def from_metres(values, units: str):
    """Metres -> lengths in `units` (array or scalar, float64)."""
    return np.asarray(values, dtype=np.float64) / UNIT_TO_METRES[units]


def axis_matrix_to_z_up(up_axis: str) -> np.ndarray:
    """(3, 3) rotation taking the file's axes (right-handed, `up_axis` up) to Z-up."""
    if up_axis == "Z":
        return np.eye(3)
    if up_axis == "Y":
        return Y_UP_TO_Z_UP.copy()
    if up_axis == "X":
        # X-up -> Z-up: (x, y, z) -> (y, z, x), a cyclic permutation (a rotation).
        return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    raise ValueError(f"unknown up axis {up_axis!r}")


def file_to_blender(points, units: str, up_axis: str, scale: float | None = None):
    """(..., 3) points in file units/axes -> Blender metres, Z-up (float64).

    `scale` overrides the unit factor (the import option "unit scale").
    """
    factor = UNIT_TO_METRES[units] if scale is None else scale
    return (np.asarray(points, dtype=np.float64) @ axis_matrix_to_z_up(up_axis).T) * factor


def blender_to_file(points, units: str, up_axis: str, scale: float | None = None):
    """Inverse of :func:`file_to_blender`."""
    factor = UNIT_TO_METRES[units] if scale is None else scale
    return (np.asarray(points, dtype=np.float64) / factor) @ axis_matrix_to_z_up(up_axis)

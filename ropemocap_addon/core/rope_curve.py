"""The rope's shape between its markers: a smooth curve through every trace point.

The rope is a cubic Bezier spline whose knots are the trace points (so it
interpolates them exactly). At knot k the two handles lie on one line, the
tangent ``t_k = normalize(normalize(P_k - P_{k-1}) + normalize(P_{k+1} - P_k))``
(the bisector of the two chords, so the curve turns smoothly through a marker
instead of kinking there). The handle lengths of the segment k -> k+1 make it
the Bezier of a **circular arc of the rest length over the chord**: a rope
marked every s metres whose markers are c < s apart must bend between them,
and the arc of length s over chord c has half-angle phi with
``sin(phi) / phi = c / s``; its Bezier handles are ``h = c / (3 cos^2(phi / 2))``.
A straight segment (c >= s) gets the uniform handles h = c / 3.

Why this shape (measured on the sample sessions' true marker paths, see
tests/core/test_rope_curve.py): fixing the handle length by the length alone
(an exact solve per segment) keeps every segment's length but folds the curve
into cusps where the tangents disagree with the bend; plain Catmull-Rom is
smooth but cuts every bend short (down to 40 % of the rest length). The arc
rule keeps 95 % of the segments within a few per cent of the rest length and
turns a quarter as sharply per centimetre; only where the rope folds back
between two markers (their chord a fraction of the spacing) is it shorter.

The same formulas build the Geometry Nodes tree that evaluates the rope live
in Blender (blender/rope_nodes.py): :func:`knot_handles` is written against a
small set of operations (`ops`), given here for numpy (:data:`NUMPY`) and
there for node sockets, so the picture Blender draws is this function.

Points are (..., 3) arrays in any length unit (metres in Blender); a
segment's rest length in the same unit, 0 or less for "as long as its chord"
(the rope's ends past the last markers are drawn straight).
"""

from __future__ import annotations

import numpy as np

#: phi = sqrt(6 y) (1 + a y + b y^2 + c y^3) with y = 1 - sin(phi)/phi: the inverse of sinc,
#: least-squares fitted on phi in (0, 120 deg] (error under 0.01 deg)
INVERSE_SINC = (0.15176838, 0.04229856, 0.06355028)
#: the largest half-angle used (120 deg, y = 1 - sinc(2 pi / 3)): a fold tighter than that is left short
#: rather than drawn as a loop whose handles run far past the markers
MAX_SAG = 1.0 - np.sin(2.0 * np.pi / 3.0) / (2.0 * np.pi / 3.0)
#: rest lengths are never taken below this (a zero-length segment must not divide by zero), metres
TINY = 1e-9


class NumpyOps:
    """The operations :func:`knot_handles` needs, on numpy arrays: vectors (..., 3), scalars (...)."""

    @staticmethod
    def length(v):
        return np.linalg.norm(v, axis=-1)

    @staticmethod
    def normalize(v):
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > TINY)

    @staticmethod
    def scale(v, x):
        return v * np.asarray(x)[..., None]

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    sqrt = staticmethod(np.sqrt)
    cos = staticmethod(np.cos)


NUMPY = NumpyOps()


def handle_length(chord, rest, ops=NUMPY):
    """Handle length of a segment: the Bezier of a circular arc of length `rest` over `chord`."""
    rest = ops.maximum(ops.maximum(rest, chord), TINY)  # rest <= chord: straight, h = chord / 3
    sag = ops.minimum(1.0 - chord / rest, MAX_SAG)  # y = 1 - sin(phi) / phi
    a, b, c = INVERSE_SINC
    half_angle = ops.sqrt(sag * 6.0) * (((sag * c + b) * sag + a) * sag + 1.0)
    cos_quarter = ops.cos(half_angle * 0.5)
    return chord / (cos_quarter * cos_quarter * 3.0)


def knot_handles(before, here, after, rest_before, rest_after, ops=NUMPY):
    """(left, right) Bezier handles at the knot `here` between `before` and `after`.

    At the first knot pass `before = here` (and rest_before 0), at the last
    `after = here`: the tangent is then the one chord there is.
    """
    chord_in, chord_out = here - before, after - here
    tangent = ops.normalize(ops.normalize(chord_in) + ops.normalize(chord_out))
    left = here - ops.scale(tangent, handle_length(ops.length(chord_in), rest_before, ops))
    right = here + ops.scale(tangent, handle_length(ops.length(chord_out), rest_after, ops))
    return left, right


def controls(points, rest):
    """Bezier handles of the rope through `points`.

    points: (..., N, 3) knots in rope order; rest: (N-1,) or (..., N-1) rest
    length of each segment (<= 0: its chord). Returns (left, right), each
    (..., N, 3): the handle before and after every knot.
    """
    points = np.asarray(points, dtype=np.float64)
    rest = np.broadcast_to(np.asarray(rest, dtype=np.float64), points.shape[:-2] + (points.shape[-2] - 1,))
    before = np.concatenate([points[..., :1, :], points[..., :-1, :]], axis=-2)
    after = np.concatenate([points[..., 1:, :], points[..., -1:, :]], axis=-2)
    zero = np.zeros(rest.shape[:-1] + (1,))
    return knot_handles(before, points, after, np.concatenate([zero, rest], -1), np.concatenate([rest, zero], -1))


def evaluate(points, rest, resolution: int):
    """(..., (N-1) * resolution + 1, 3) points of the curve, `resolution` steps per segment, evenly
    spaced in the Bezier parameter (as Blender evaluates a Bezier spline of that resolution)."""
    points = np.asarray(points, dtype=np.float64)
    left, right = controls(points, rest)
    p0, p1 = points[..., :-1, None, :], right[..., :-1, None, :]
    p2, p3 = left[..., 1:, None, :], points[..., 1:, None, :]
    w = (np.arange(resolution) / resolution)[:, None]
    inner = ((1 - w) ** 3 * p0 + 3 * (1 - w) ** 2 * w * p1 + 3 * (1 - w) * w * w * p2 + w ** 3 * p3)
    inner = inner.reshape(points.shape[:-2] + (-1, 3))
    return np.concatenate([inner, points[..., -1:, :]], axis=-2)


def polyline_length(polyline):
    """(...) length of (..., P, 3) polylines."""
    return np.linalg.norm(np.diff(polyline, axis=-2), axis=-1).sum(axis=-1)


def segment_lengths(points, rest, resolution: int = 64):
    """(..., N-1) arc length of each segment of the curve (measured on `resolution` steps)."""
    curve = evaluate(points, rest, resolution)
    steps = np.linalg.norm(np.diff(curve, axis=-2), axis=-1)
    return steps.reshape(steps.shape[:-1] + (-1, resolution)).sum(axis=-1)


def resample(polyline, step):
    """(Q, 3) points every `step` along one (P, 3) polyline (its first point first)."""
    polyline = np.asarray(polyline, dtype=np.float64)
    along = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))]
    at = np.arange(0.0, along[-1] + 1e-12, step)
    return np.stack([np.interp(at, along, polyline[:, k]) for k in range(3)], axis=1)


def turning_angles(polyline, step=0.01):
    """(Q,) degrees the direction turns between consecutive `step`-long pieces of one polyline."""
    piece = NUMPY.normalize(np.diff(resample(polyline, step), axis=0))
    cos = np.clip((piece[1:] * piece[:-1]).sum(axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(cos))


def extension_tip(end, neighbour, length):
    """(..., 3) the rope's end `length` past its end marker, straight on along the end segment."""
    end = np.asarray(end, dtype=np.float64)
    return end + NUMPY.scale(NUMPY.normalize(end - np.asarray(neighbour, dtype=np.float64)), length)

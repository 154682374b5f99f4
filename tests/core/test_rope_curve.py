"""core.rope_curve: the smooth curve through the rope's markers, on shapes whose answer is known and on
the sample sessions' true marker paths (the ground truth of the simulated rope)."""

from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core import rope_curve as rc

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"


def circle_markers(n=8, radius=0.3, spacing=0.2):
    """(n, 3) markers `spacing` apart along a circle of `radius` (metres), and their angles."""
    angle = np.arange(n) * spacing / radius
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), np.zeros(n)], axis=1), angle


def test_passes_through_every_marker():
    pts = np.random.default_rng(0).normal(size=(9, 3))
    curve = rc.evaluate(pts, np.full(8, 1.0), resolution=10)
    np.testing.assert_allclose(curve[::10], pts, atol=1e-12)


def test_a_rope_lying_on_a_circle_is_drawn_as_that_circle():
    pts, _ = circle_markers()
    curve = rc.evaluate(pts, np.full(7, 0.2), resolution=50)
    radius = np.linalg.norm(curve[:, :2], axis=1)
    interior = slice(50, -50)  # the end segments have one neighbour only: their tangent is the chord
    assert np.abs(radius[interior] - 0.3).max() < 2e-4
    lengths = rc.segment_lengths(pts, np.full(7, 0.2))
    assert np.abs(lengths[1:-1] / 0.2 - 1).max() < 0.002  # the rest length, to 0.2 %
    turns = rc.turning_angles(curve[interior], 0.01)
    assert turns.max() < 2.5  # a 30 cm circle turns 1.9 deg per cm; the polyline kinks 38 deg at each marker


def test_a_straight_rope_stays_straight_with_uniform_handles():
    pts = np.stack([np.linspace(0, 1, 6), np.zeros(6), np.zeros(6)], axis=1)
    left, right = rc.controls(pts, np.full(5, 0.2))
    np.testing.assert_allclose(right[:-1, 0] - pts[:-1, 0], 0.2 / 3)
    np.testing.assert_allclose(rc.evaluate(pts, np.full(5, 0.2), 8)[:, 1:], 0.0, atol=1e-12)
    assert rc.handle_length(np.array(0.2), np.array(0.0)) == pytest.approx(0.2 / 3)  # rest 0: as its chord


def test_a_tightly_bent_rope_keeps_its_length():
    # markers 20 cm apart along a 10 cm circle: each segment turns 115 deg, its chord is 84 % of the spacing
    pts, _ = circle_markers(n=6, radius=0.1)
    lengths = rc.segment_lengths(pts, np.full(5, 0.2))
    assert np.abs(lengths[1:-1] / 0.2 - 1).max() < 0.01
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert chords.max() < 0.85 * 0.2  # (what a curve hugging the chords would give)


def test_extension_tip_carries_on_straight():
    tip = rc.extension_tip([[1.0, 0.0, 0.0]], [[0.8, 0.0, 0.0]], 0.1)
    np.testing.assert_allclose(tip, [[1.1, 0.0, 0.0]])


def test_the_same_formula_runs_on_any_ops():
    """knot_handles only uses its `ops` and arithmetic: a recording ops sees every operation (what the
    Geometry Nodes tree is built from)."""
    used = set()

    class Recording(rc.NumpyOps):
        def __getattribute__(self, name):
            used.add(name)
            return super().__getattribute__(name)

    pts = np.random.default_rng(1).normal(size=(3, 3))
    left, right = rc.knot_handles(pts[0], pts[1], pts[2], np.array(1.0), np.array(1.0), Recording())
    expected_left, expected_right = rc.knot_handles(pts[0], pts[1], pts[2], np.array(1.0), np.array(1.0))
    np.testing.assert_allclose(left, expected_left)
    np.testing.assert_allclose(right, expected_right)
    assert used <= {"length", "normalize", "scale", "maximum", "minimum", "sqrt", "cos"}


@pytest.mark.parametrize("scenario", ["jump_rope", "floor_drag"])
def test_on_the_true_rope_lengths_kept_and_no_kinks(scenario):
    """The true marker paths of a simulated take (every 10th frame): most segments keep the rest length
    within 5 %, and the curve turns far less per centimetre than the polyline kinks at a marker."""
    from ropemocap_addon.core.synth import Truth

    truth = Truth.load(SAMPLES / f"{scenario}.truth.npz")
    pts = truth.rope[::10] / 1000.0  # mm -> m
    rest = truth.rest_spacing_m
    ratio = rc.segment_lengths(pts, rest) / rest
    assert np.mean(np.abs(ratio - 1) < 0.05) > 0.9
    assert ratio.max() < 1.1  # never much longer than the rope
    curve = rc.evaluate(pts, rest, 40)
    turn = np.array([rc.turning_angles(c, 0.01).max() for c in curve])  # worst 1 cm step per frame
    chord = rc.NUMPY.normalize(np.diff(pts, axis=1))
    kink = np.degrees(np.arccos(np.clip((chord[:, 1:] * chord[:, :-1]).sum(-1), -1, 1))).max(axis=1)
    assert np.median(turn) < np.median(kink) / 4

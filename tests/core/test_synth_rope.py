"""The rope simulator: inextensible, on the floor not through it, stable at whip speeds."""

import numpy as np
import pytest

from ropemocap_addon.core.synth.rope import (
    GRAVITY_M_S2,
    RopeParams,
    _solve_tridiagonal,
    catmull_rom,
    polyline_shape,
    settle_shape,
    simulate,
)

FPS = 120.0


def _flick_path(seconds=4.0, speed_scale=1.0):
    """A hand that rests 1 s, flicks fast circles (~8 m/s), then stops smoothly and rests."""
    t = np.arange(int(seconds * FPS)) / FPS
    w = 2 * np.pi * 3.0 * speed_scale
    on = np.clip((t - 1.0) / 0.2, 0, 1) * np.clip((3.0 - t) / 0.3, 0, 1)
    phase = np.cumsum(w * on) / FPS
    amp = 0.45 * on
    hand = np.stack([0.4 + amp * np.sin(phase), 1.3 + amp * (1 - np.cos(phase)), 0 * t], 1)
    return t, hand


@pytest.fixture(scope="module")
def flick_run():
    params = RopeParams(length_m=2.5, n_markers=14, bend_compliance=0.8)
    t, hand = _flick_path()
    init = settle_shape(params, hand[0], [1, 0, 0])
    return params, hand, simulate(params, FPS, {0: hand}, init)


def test_tridiagonal_solver_matches_dense_solve():
    rng = np.random.default_rng(1)
    n = 40
    diag = 2.0 + rng.random(n)
    off = rng.uniform(-0.9, 0.9, n - 1)
    rhs = rng.normal(size=n)
    dense = np.diag(diag) + np.diag(off, 1) + np.diag(off, -1)
    got = np.array(_solve_tridiagonal(diag.tolist(), off.tolist(), rhs.tolist()))
    np.testing.assert_allclose(got, np.linalg.solve(dense, rhs), rtol=1e-10, atol=1e-12)


def test_polyline_shape_spaces_particles_one_segment_apart():
    params = RopeParams(length_m=2.0, n_markers=10)
    pts = polyline_shape(params, [[0, 1, 0], [0, 0, 0], [3, 0, 0]])
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    # straight legs: exact; the corner particle step is a chord (shorter), at most one
    assert np.sum(np.abs(steps - params.segment_m) > 1e-9) <= 1
    np.testing.assert_allclose(pts[0], [0, 1, 0])
    assert pts[-1][0] == pytest.approx(2.0 - 1.0)  # 1 m down, then 1 m along x


def test_catmull_rom_passes_through_the_samples():
    samples = np.array([[0, 0, 0], [1, 2, 0], [3, 1, 1], [4, 4, 2]], float)
    np.testing.assert_allclose(catmull_rom(samples, np.arange(4.0)), samples, atol=1e-12)


def test_rope_stays_inextensible_at_every_frame(flick_run):
    params, _, run = flick_run
    seg = np.linalg.norm(np.diff(run.particles, axis=1), axis=2)
    assert np.abs(seg / params.segment_m - 1).max() < 0.01


def test_no_particle_below_the_floor(flick_run):
    params, _, run = flick_run
    assert run.particles[..., 1].min() > params.floor_y - 0.001


def test_pinned_end_follows_the_hand(flick_run):
    _, hand, run = flick_run
    np.testing.assert_allclose(run.particles[:, 0], hand, atol=1e-9)


def test_whip_speeds_are_stable_and_energy_bounded(flick_run):
    params, hand, run = flick_run
    x = run.particles
    assert np.all(np.isfinite(x))
    v = np.linalg.norm(np.diff(x, axis=0), axis=2) * FPS
    hand_speed = np.linalg.norm(np.diff(hand, axis=0), axis=1).max() * FPS
    assert hand_speed > 6.0  # this really is a fast flick
    assert v.max() < 15 * hand_speed  # a whip tip outruns the hand, but not without bound
    m = params.mass_kg / params.n_particles
    kinetic = 0.5 * m * (v**2).sum(axis=1)
    peak = kinetic[int(1.2 * FPS):int(3.0 * FPS)].max()
    # after the hand stops (3 s), the energy only decays: no solver blow-up
    late = kinetic[int(3.8 * FPS):]
    assert late.max() < 0.25 * peak
    potential = m * GRAVITY_M_S2 * x[..., 1].sum(axis=1)
    assert np.all(potential[int(3.8 * FPS):] < potential.max())


def test_rope_settles_at_rest_before_frame_zero():
    params = RopeParams(length_m=2.5, n_markers=14, bend_compliance=1.5, drag_per_s=0.25)
    hand = np.tile([0.5, 1.3, 0.2], (60, 1))
    run = simulate(params, FPS, {0: hand}, settle_shape(params, hand[0], [1, 0, 0]))
    speed = np.linalg.norm(np.diff(run.markers, axis=0), axis=2) * FPS
    assert speed.max() < 0.003  # m/s
    # hanging straight down from the hand, the rest lying on the floor
    assert run.particles[0, :, 1].min() == pytest.approx(params.floor_y + params.radius_m, abs=1e-3)


def test_two_held_ends_keep_the_rope_inextensible():
    params = RopeParams(length_m=2.8, n_markers=14, bend_compliance=0.02)
    t = np.arange(240) / FPS
    phase = 2 * np.pi * 1.5 * t
    left = np.stack([0.4 + 0 * t, 1.3 + 0.3 * np.cos(phase), 0.3 * np.sin(phase)], 1)  # starts at 1.6 m: a V
    right = left * [-1, 1, 1]
    run = simulate(params, FPS, {0: left, -1: right}, settle_shape(params, left[0], [0, 0, -1], end=right[0]))
    seg = np.linalg.norm(np.diff(run.particles, axis=1), axis=2)
    assert np.abs(seg / params.segment_m - 1).max() < 0.01
    np.testing.assert_allclose(run.particles[:, -1], right, atol=1e-9)

"""The rope-physics gap filler on motions whose answer is known."""

import numpy as np
import pytest

from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED
from ropemocap_addon.core.tracker.offline import fillers, rope_dynamics
from ropemocap_addon.core.tracker.offline import gap_repair as gr
from ropemocap_addon.core.tracker.offline.rope_dynamics import RopeDynamics
from ropemocap_addon.core.tracker.state import RopeArrays

FPS = 120.0
MM = 0.001


def _gap(j, a, b):
    kk = np.arange(a + 1, b)
    n = len(kk)
    return kk, np.full(n, j), np.full(n, a), np.full(n, b)


def _spinning_rope(f=240, r=7, spacing=150.0, turns_per_s=1.5):
    """(F, R, 3) a straight, taut rope turning about its first marker in a vertical plane (a
    skipping rope's arm): markers on a line, spacing apart, the line at angle ωt."""
    t = np.arange(f) / FPS
    ang = 2 * np.pi * turns_per_s * t
    radial = np.stack((np.cos(ang), np.sin(ang), np.zeros(f)), axis=1)  # (F, 3) in X-Y, Y up
    return np.arange(r)[None, :, None] * spacing * radial[:, None, :] + np.array([0.0, 1500.0, 0.0])


def test_gravity_points_down_the_files_up_axis_in_file_units_per_frame_squared():
    dyn = RopeDynamics.for_capture(120.0, MM, 1)
    np.testing.assert_allclose(dyn.gravity, [0.0, -9806.65 / 120.0 ** 2, 0.0])
    z_up_m = RopeDynamics.for_capture(100.0, 1.0, 2)
    np.testing.assert_allclose(z_up_m.gravity, [0.0, 0.0, -9.80665 / 100.0 ** 2])
    assert dyn.substeps(480.0) == 4 and z_up_m.substeps(480.0) == 5


def test_a_taut_rope_turning_round_is_filled_nearer_its_line_than_a_spline_cutting_the_corner():
    pos = _spinning_rope()
    rest = np.full(pos.shape[1] - 1, 150.0)
    kk, jj, a, b = _gap(3, 100, 131)  # 30 frames: most of a half turn
    dyn = RopeDynamics.for_capture(FPS, MM, 1)
    est = rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, jj + 1, rest, dyn, 480.0)[0]
    err = np.linalg.norm(est - pos[kk, 3], axis=1)
    obs = np.ones(pos.shape[:2], bool)
    obs[kk, 3] = False
    spline_err = np.linalg.norm(fillers.spline(pos, obs, kk, jj, a, b) - pos[kk, 3], axis=1)
    assert err.max() < 0.5 * spline_err.max()  # the chain lags a little behind its pins, the cubic cuts the arc



def test_a_rope_hanging_still_from_a_hand_keeps_its_free_tip_below_the_hand():
    f, r, spacing = 60, 5, 100.0
    pos = np.zeros((f, r, 3))
    pos[:, :, 1] = 2000.0 - spacing * np.arange(r)[None]  # straight down from marker 0
    rest = np.full(r - 1, spacing)
    kk, jj, a, b = _gap(r - 1, 10, 50)  # the free tip hidden for 39 frames
    dyn = RopeDynamics.for_capture(FPS, MM, 1)
    est = rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, np.full(len(kk), -1), rest, dyn, 960.0)[0]
    np.testing.assert_allclose(est, pos[kk, r - 1], atol=0.05)  # the solver's residual stretch


def test_a_rope_falling_freely_falls_with_its_neighbours():
    f, r, spacing = 80, 5, 100.0
    dyn = RopeDynamics.for_capture(FPS, MM, 1)
    t = np.arange(f, dtype=np.float64)
    drop = 0.5 * dyn.gravity[1] * t ** 2  # file units, frames
    pos = np.zeros((f, r, 3))
    pos[:, :, 0] = spacing * np.arange(r)[None] + 3.0 * t[:, None]  # drifting sideways as it falls
    pos[:, :, 1] = 3000.0 + drop[:, None]
    rest = np.full(r - 1, spacing)
    kk, jj, a, b = _gap(2, 20, 61)
    est = rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, jj + 1, rest, dyn, 480.0)[0]
    err = np.linalg.norm(est - pos[kk, 2], axis=1)
    fallen = abs(drop[60] - drop[20])
    assert fallen > 1000.0 and err.max() < 0.002 * fallen  # symplectic Euler's O(h) lag only
    lin = fillers.linear(pos, kk, jj, a, b)
    assert np.linalg.norm(lin - pos[kk, 2], axis=1).max() > 50.0 * err.max()


def test_gaps_too_long_to_simulate_are_left_to_the_other_fillers():
    pos = _spinning_rope(f=400)
    rest = np.full(pos.shape[1] - 1, 150.0)
    kk, jj, a, b = _gap(3, 20, 20 + rope_dynamics.MAX_FRAMES + 2)
    dyn = RopeDynamics.for_capture(FPS, MM, 1)
    assert np.isnan(rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, jj + 1, rest, dyn, 480.0)).all()


def test_gap_repair_with_dynamics_fills_a_turning_rope_and_without_it_never_weighs_the_physics():
    pos = _spinning_rope(f=900).astype(np.float32)
    f, r, _ = pos.shape
    rest = np.full(r - 1, 150.0)
    missing = np.zeros((f, r), bool)
    missing[400:430, 3] = True

    def repaired(dynamics):
        arr = RopeArrays(f, r, 1)
        arr.pos[:] = pos
        arr.status[:] = np.where(missing, INVENTED, OBSERVED)
        arr.pos[missing] = 0.0
        weights = gr.repair_gaps(arr, rest, dynamics=dynamics)
        return arr.pos[400:430, 3], weights

    with_dyn, _ = repaired(RopeDynamics.for_capture(FPS, MM, 1))
    assert np.linalg.norm(with_dyn - pos[400:430, 3], axis=1).max() < 2.0
    _, weights = repaired(None)
    physics = gr.PHYSICS
    assert (weights[:, physics] == 0).all()


@pytest.mark.parametrize("span", [1, 3])
def test_chain_shape_passes_through_the_markers(span):
    rng = np.random.default_rng(span)
    markers = rng.normal(size=(4, span + 1, 3)) * 100.0
    shape = rope_dynamics.chain_shape(markers)
    assert shape.shape == (4, span * rope_dynamics.SUB_PARTICLES + 1, 3)
    np.testing.assert_allclose(shape[:, ::rope_dynamics.SUB_PARTICLES], markers, atol=1e-9)


def test_a_free_tip_lying_on_the_floor_stays_on_it():
    f, r, spacing = 60, 4, 100.0
    pos = np.zeros((f, r, 3))
    pos[:, :, 0] = spacing * np.arange(r)[None]  # straight along X on the floor (height 0, Y up)
    rest = np.full(r - 1, spacing)
    kk, jj, a, b = _gap(r - 1, 10, 50)
    no_right = np.full(len(kk), -1)
    on_floor = RopeDynamics.for_capture(FPS, MM, 1, floor=0.0)
    est = rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, no_right, rest, on_floor, 480.0)[0]
    np.testing.assert_allclose(est, pos[kk, r - 1], atol=0.05)
    no_floor = RopeDynamics.for_capture(FPS, MM, 1)
    falls = rope_dynamics.fill(pos, kk, jj, a, b, jj - 1, no_right, rest, no_floor, 480.0)[0]
    assert falls[:, 1].min() < -0.5 * spacing  # through the floor it would swing down


def test_on_a_simulated_skipping_rope_the_physics_candidates_cut_the_long_gap_error():
    """Gap repair on the jump_rope sample's true rope (plus 0.5 mm jitter) with 30-frame holes:
    with the physics candidates the error is clearly lower than with the kinematic fillers alone."""
    import json
    from pathlib import Path

    z = np.load(Path(__file__).resolve().parents[2] / "sample_sessions" / "jump_rope.truth.npz")
    facts = json.loads(str(z["facts"]))
    rng = np.random.default_rng(3)
    true = z["rope"]
    noisy = (true + rng.normal(0.0, 0.5, true.shape)).astype(np.float32)
    f, r, _ = true.shape
    missing = np.zeros((f, r), bool)
    for start in range(200, f - 60, 97):  # one 30-frame hole every ~0.8 s, on inner markers in turn
        missing[start:start + 30, 1 + (start // 97) % (r - 2)] = True
    rest = z["rest_spacing_m"] * 1000.0

    def error(dynamics):
        arr = RopeArrays(f, r, 1)
        arr.pos[:] = np.where(missing[..., None], np.nan, noisy)
        arr.status[:] = np.where(missing, INVENTED, OBSERVED)
        gr.repair_gaps(arr, rest, dynamics=dynamics)
        return np.linalg.norm(arr.pos[missing] - true[missing], axis=1).mean()

    up = "XYZ".index(facts["up_axis"])
    with_physics = error(RopeDynamics.for_capture(facts["fps"], MM, up, float(noisy[..., up].min())))
    kinematic = error(None)
    assert with_physics < 0.6 * kinematic, (with_physics, kinematic)  # measured 13.4 vs 30.3 mm


def test_samples_whose_physics_weight_is_nil_are_not_simulated(monkeypatch):
    pos = _spinning_rope(f=300)
    f, r, _ = pos.shape
    obs = np.ones((f, r), bool)
    kk, jj, a, b = _gap(3, 100, 131)
    obs[kk, 3] = False
    left, right = gr._nearest_observed_along_rope(obs)
    rest = np.full(r - 1, 150.0)
    dyn = RopeDynamics.for_capture(FPS, MM, 1)
    simulated = []
    real_fill = rope_dynamics.fill
    monkeypatch.setattr(rope_dynamics, "fill", lambda *args: simulated.append(len(args[1])) or real_fill(*args))
    wanted = np.arange(len(kk)) < 10
    cand = gr.candidates(pos, obs, left, right, rest, kk, jj, a, b, dynamics=dyn, physics_wanted=wanted)
    assert simulated == [10]
    physics = gr.PHYSICS
    np.testing.assert_array_equal(cand[physics][:, ~wanted], np.broadcast_to(cand[gr.FALLBACK][~wanted],
                                                                              (2, len(kk) - 10, 3)))
    assert not np.allclose(cand[physics[0]][wanted], cand[gr.FALLBACK][wanted])

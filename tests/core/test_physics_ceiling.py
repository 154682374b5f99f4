"""The physics-ceiling benchmark's machinery: resuming the generator's simulation, the markers-only state,
and the checks that keep it honest (it must re-run the very take a session was made from)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ropemocap_addon.core import cli
from ropemocap_addon.core.bench import accuracy, physics_ceiling
from ropemocap_addon.core.errors import CommandError
from ropemocap_addon.core.synth import generate
from ropemocap_addon.core.synth.generate import simulate_scene
from ropemocap_addon.core.synth.rope import RopeParams, resume


@pytest.fixture(scope="module")
def swing():
    """A short ribbon swing (1 s idle, then motion), simulated once for the module."""
    scene, run, fps = simulate_scene("ribbon_swing", seed=3, fps=120.0, seconds=2.5)
    return scene, run, fps


def _refill_errors_mm(scene, run, fps, marker: int, start: int, stop: int) -> dict:
    hidden = scene.rope.marker_particles[[marker]]
    estimates = physics_ceiling.refill(scene, run, fps, hidden, start, stop)
    truth = run.particles[start:stop][:, hidden]
    return {level: float(np.linalg.norm(est - truth, axis=2).mean() * 1000.0) for level, est in estimates.items()}


def test_the_exact_state_reproduces_the_generators_own_run(swing):
    """Resumed from the solver's own state with every other marker on its true path, the hidden
    marker follows its true path (what is left is the held markers' motion between frames)."""
    scene, run, fps = swing
    start = scene.idle_end + 40
    errors = _refill_errors_mm(scene, run, fps, marker=7, start=start, stop=start + 30)
    assert errors["exact state"] < 2.0
    # and it is the state that does it: the same run from the markers alone is far off
    assert errors["markers, forward"] > 5 * errors["exact state"]


def test_resume_depends_on_the_velocity_it_is_given(swing):
    """A resumed run started at rest instead of with the solver's velocity goes elsewhere: the
    velocities are really used (the exact-state level is not the truth handed back)."""
    scene, run, fps = swing
    params = scene.rope
    a = scene.idle_end + 40
    frames = np.arange(a, a + 31)
    hidden = int(params.marker_particles[7])
    held = {i: run.particles[frames, i] for i in params.marker_particles if i != hidden}
    held.update({(k if k >= 0 else params.n_particles + k): np.asarray(p)[frames] for k, p in scene.pins.items()})
    colliders = (scene.colliders[0][frames], scene.colliders[1])
    moving = resume(params, fps, held, run.particles[a], run.velocities[a], run.substeps[frames], colliders)
    at_rest = resume(params, fps, held, run.particles[a], np.zeros_like(run.velocities[a]), run.substeps[frames],
                     colliders)
    truth = run.particles[frames, hidden]
    err_moving = np.linalg.norm(moving[:, hidden] - truth, axis=1).mean()
    err_rest = np.linalg.norm(at_rest[:, hidden] - truth, axis=1).mean()
    assert err_rest > 10 * err_moving


def test_the_markers_only_state_of_a_straight_rope_in_uniform_motion_is_exact():
    """Markers on a straight line moving at a constant velocity: the interpolated particles lie on the
    line, one segment apart, and every particle has the markers' velocity."""
    params = RopeParams(length_m=1.4, n_markers=7, particles_per_marker=4)
    fps = 120.0
    velocity = np.array([0.3, -0.2, 1.1])  # m/s
    along = np.array([1.0, 0.0, 0.0])
    marker_x = (np.arange(7) + 0.5) * params.marker_spacing_m
    markers = np.array([marker_x[:, None] * along + velocity * (f / fps) for f in range(5)])  # (5, 7, 3)
    x, v = physics_ceiling.markers_only_state(params, markers, 4, fps)
    expected_x = (np.arange(params.n_particles) * params.segment_m)[:, None] * along + velocity * (4 / fps)
    np.testing.assert_allclose(x, expected_x, atol=1e-9)
    np.testing.assert_allclose(v, np.broadcast_to(velocity, v.shape), atol=1e-9)


def test_a_session_the_generator_no_longer_reproduces_is_refused():
    _, truth = generate("whip", seed=1, fps=120.0, seconds=1.6)
    physics_ceiling.resimulate(truth)  # the very take: accepted
    moved = dataclasses.replace(truth, rope=truth.rope + 1.0)  # 1 mm off everywhere
    with pytest.raises(CommandError, match="does not reproduce"):
        physics_ceiling.resimulate(moved)


def test_a_case_the_accuracy_benchmark_never_places_is_refused(capsys):
    assert cli.main(["bench", "ceiling", "--case", "5x30"]) != 0
    assert "--case 5x30" in capsys.readouterr().err


@pytest.mark.skipif(not (accuracy.SAMPLE_DIR / "whip.truth.npz").exists(), reason="sample session whip missing")
def test_the_ceiling_runs_on_the_benchmarks_own_gaps(tmp_path, capsys):
    assert cli.main(["bench", "ceiling", "whip", "--case", "1x10", "--gaps-per-case", "2", "--out",
                     str(tmp_path)]) == 0
    text = (tmp_path / "ceiling.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| whip |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "2"  # two marker-gaps, as bench accuracy places them
    exact, markers_forward = float(cells[2]), float(cells[4])
    assert exact < markers_forward


def test_the_estimates_come_in_the_order_the_hidden_markers_are_given(swing):
    """A reversed rope lists its markers' particles in descending order: each estimate column is the
    particle asked for in that place."""
    scene, run, fps = swing
    start = scene.idle_end + 40
    ascending = scene.rope.marker_particles[[6, 7]]
    up = physics_ceiling.refill(scene, run, fps, ascending, start, start + 10)
    down = physics_ceiling.refill(scene, run, fps, ascending[::-1], start, start + 10)
    for level in physics_ceiling.LEVELS[:2]:
        np.testing.assert_allclose(down[level], up[level][:, ::-1])
        truth = run.particles[start:start + 10][:, ascending[::-1]]
        assert np.linalg.norm(down[level] - truth, axis=2).mean() < 0.005

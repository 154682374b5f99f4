"""Each scenario: at rest and clear of the body at the idle frames, held by the hands, physically sane."""

import numpy as np
import pytest

from ropemocap_addon.core.synth import simulate_scene
from ropemocap_addon.core.synth.scenarios import GRIP_OFFSETS, HANDLE_OFFSETS, IDLE_S, JUMP_RATE_HZ
from ropemocap_addon.core.synth.skeleton import MARKERS

SCENARIOS = ["jump_rope", "ribbon_swing", "hook_pickup", "whip", "floor_drag"]


@pytest.fixture(scope="module", params=SCENARIOS)
def take(request):
    seconds = 6.0 if request.param in ("jump_rope", "hook_pickup") else 3.0
    scene, run, fps = simulate_scene(request.param, seed=0, seconds=seconds)
    return request.param, scene, run, fps


def test_rope_is_at_rest_at_the_idle_frames(take):
    _, scene, run, fps = take
    assert (scene.idle_end + 1) / fps >= 0.5
    idle = run.markers[: scene.idle_end + 1]
    speed = np.linalg.norm(np.diff(idle, axis=0), axis=2) * fps
    assert speed.max() < 0.003  # m/s


def test_rope_is_clear_of_the_body_at_the_idle_frame(take):
    _, scene, run, _ = take
    k = scene.idle_end // 2
    d = np.linalg.norm(run.markers[k][:, None] - scene.character[k][None], axis=2)
    assert d.min() > 0.07  # m: well beyond any merge or contact distance


def test_inextensible_and_above_the_floor_at_every_frame(take):
    _, scene, run, _ = take
    seg = np.linalg.norm(np.diff(run.particles, axis=1), axis=2)
    assert np.abs(seg / scene.rope.segment_m - 1).max() < 0.01
    assert run.particles[..., 1].min() > -0.001
    assert np.all(np.isfinite(run.particles))


def test_held_rope_ends_stay_a_few_cm_from_the_hand_marker(take):
    name, scene, run, fps = take
    names = scene.character_names
    held = {"jump_rope": [(0, "Left"), (-1, "Right")]}.get(name, [(0, "Right")])
    after = int(3.0 * fps) if name == "hook_pickup" else 0  # the hook holds the rope until 2.8 s
    for end, side in held:
        fin = scene.character[after:, names.index(side[0] + "FIN")]
        d = np.linalg.norm(run.particles[after:, end] - fin, axis=1)
        offsets = HANDLE_OFFSETS if "handle" in scene.holders["end0"] else GRIP_OFFSETS
        marker_offset = dict((m[0], m[2]) for m in MARKERS)[side[0] + "FIN"]
        expected = np.linalg.norm(np.subtract(offsets[side + "Hand"], marker_offset))
        np.testing.assert_allclose(d, expected, atol=1e-6)  # rigid in the hand
        assert 0.03 <= expected <= 0.05 or "handle" in scene.holders["end0"]


def test_body_markers_move_rigidly_with_their_joints(take):
    _, scene, _, _ = take
    names = scene.character_names
    joint_of = {m[0]: m[1] for m in MARKERS}
    for a, b in (("LWRA", "LWRB"), ("LASI", "RPSI"), ("LFHD", "RBHD"), ("LHEE", "LANK")):
        assert joint_of[a] == joint_of[b] or a == "LASI" or a == "LHEE"
        d = np.linalg.norm(scene.character[:, names.index(a)] - scene.character[:, names.index(b)], axis=1)
        assert d.max() - d.min() < 1e-9
    assert scene.character[..., 1].min() > 0.0  # feet never under the floor


def test_jump_rope_goes_over_the_head_and_under_the_feet():
    scene, run, fps = simulate_scene("jump_rope", seed=0, seconds=6.0)
    names = scene.character_names
    late = slice(int(3.5 * fps), None)
    head_top = scene.character[late, names.index("LFHD"), 1].max()
    mid = run.markers[late, 7]
    assert mid[:, 1].max() > head_top + 0.2
    assert mid[:, 1].min() < 0.05
    # it turns about the axis through the hands, forwards (from +Y towards +Z), at the hands' rate
    hands = 0.5 * (run.particles[late, 0] + run.particles[late, -1])
    angle = np.unwrap(np.arctan2(mid[:, 2] - hands[:, 2], mid[:, 1] - hands[:, 1]))
    turns = (angle[-1] - angle[0]) / (2 * np.pi)
    assert turns == pytest.approx(JUMP_RATE_HZ * (len(mid) - 1) / fps, rel=0.1)


def test_hook_holds_the_rope_still_until_the_hand_takes_it():
    scene, run, fps = simulate_scene("hook_pickup", seed=0, seconds=4.0)
    grab = int((IDLE_S + 1.8) * fps)
    top = run.particles[:grab, 0]
    assert np.ptp(top, axis=0).max() < 1e-12
    assert np.ptp(run.particles[grab + 60:, 0], axis=0).max() > 0.1  # then it moves with the hand

"""core.rigid: the point fixed in a moving frame that follows a path, and which frame a marker rides."""

import numpy as np
import pytest

from ropemocap_addon.core import rigid


def turning_frames(t, speed, centre):
    """(T, 4, 4) frames spinning about z at `speed` rad/frame and tumbling about x, around `centre`."""
    a, b = speed * t, 0.3 * np.sin(0.05 * t)
    rz = np.array([[np.cos(a), -np.sin(a), 0 * a], [np.sin(a), np.cos(a), 0 * a], [0 * a, 0 * a, 1 + 0 * a]])
    rx = np.array([[1 + 0 * b, 0 * b, 0 * b], [0 * b, np.cos(b), -np.sin(b)], [0 * b, np.sin(b), np.cos(b)]])
    m = np.tile(np.eye(4), (len(t), 1, 1))
    m[:, :3, :3] = np.einsum("ijt,jkt->tik", rz, rx)
    m[:, :3, 3] = np.asarray(centre) + np.stack([0.1 * t / len(t), 0 * t, 0 * t], axis=1)
    return m


def test_fixed_point_recovers_the_offset_despite_noise():
    t = np.arange(400.0)
    frames = turning_frames(t, 0.07, [1.0, 2.0, 0.5])
    offset = np.array([0.02, -0.09, 0.12])
    rng = np.random.default_rng(0)
    path = rigid.to_world(frames, offset) + rng.normal(0, 0.003, (len(t), 3))
    found, distance = rigid.fixed_point(frames, path)
    np.testing.assert_allclose(found, offset, atol=1e-3)
    assert np.median(distance) == pytest.approx(0.003 * np.sqrt(2), rel=0.3)  # the noise, not a bias


def test_markers_named_after_the_bone_they_ride():
    t = np.arange(300.0)
    hand, arm = turning_frames(t, 0.05, [0, 0, 1]), turning_frames(t, -0.03, [0.5, 0, 1])
    bones = np.stack([hand, arm], axis=1)  # (T, 2, 4, 4)
    on_hand = [rigid.to_world(hand, [0.03, 0, 0]), rigid.to_world(hand, [0, 0.04, 0.01])]
    on_arm = [rigid.to_world(arm, [0.05, 0.05, 0])]
    drifting = on_arm[0] + np.stack([0.002 * t, 0 * t, 0 * t], axis=1)  # slides 60 cm: rides nothing
    markers = np.stack(on_hand + on_arm + [drifting], axis=1)
    markers[40:80, 0] = np.nan  # a gap
    residuals = rigid.rider_residuals(bones, markers)
    assert residuals.shape == (4, 2)
    names, fit, best = rigid.rider_names(["LeftHand", "LeftForeArm"], residuals, max_residual=0.02)
    assert names[2] == "LeftForeArm" and names[3] is None
    assert sorted(names[:2]) == ["LeftHand", "LeftHand.001"]
    assert fit[:3].max() < 1e-9 and fit[3] > 0.02
    assert best[:3].tolist() == [0, 0, 1]


def test_a_tie_between_bones_that_never_bend_goes_to_the_nearer_segment():
    t = np.arange(200.0)
    hips = turning_frames(t, 0.02, [0, 0, 1])
    spine = hips.copy()
    spine[:, :3, 3] += hips[:, :3, 1] * 0.2  # the spine starts at the hips' tail and never bends
    bones = np.stack([hips, spine], axis=1)
    on_spine = rigid.to_world(spine, [0.1, 0.15, 0.0])  # 10 cm beside the spine's segment, 35 cm up the hips'
    residuals = rigid.rider_residuals(bones, on_spine[:, None])
    assert residuals.max() < 1e-9  # both fit exactly
    distances = rigid.segment_distances(bones, [0.2, 0.3], on_spine[:, None])
    names, _fit, _best = rigid.rider_names(["Hips", "Spine"], residuals, 0.02, distances=distances)
    assert names == ["Spine"]

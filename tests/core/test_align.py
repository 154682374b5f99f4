"""core.align: offset search, residual, resampling and hand holds on hand-made paths."""

from __future__ import annotations

import numpy as np
import pytest

from ropemocap_addon.core import align


def smooth_paths(n_frames, n_paths, seed, amplitude=300.0):
    """(F, M, 3) smooth, distinct random paths (sums of sines), millimetres."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None, None]
    out = np.zeros((n_frames, n_paths, 3))
    for _ in range(4):
        freq = rng.uniform(0.005, 0.05, size=(1, n_paths, 3))
        phase = rng.uniform(0, 2 * np.pi, size=(1, n_paths, 3))
        out += amplitude * rng.uniform(0.2, 1.0, size=(1, n_paths, 3)) * np.sin(2 * np.pi * freq * t + phase)
    return out + rng.uniform(-1000, 1000, size=(1, n_paths, 3))


def test_pick_joints_finds_ends_and_skips_leaves():
    names = ["Hips", "LeftUpLeg", "LeftFoot", "LeftToe_End", "RightHand", "Spine", "l_wrist", "Head"]
    assert align.pick_joints(names) == [2, 4, 6]
    assert align.pick_joints(names, align.HAND_WORDS) == [4, 6]


def test_resample_linear_path_exactly():
    # a path linear in time stays on the same line at the new rate
    t = np.arange(31) / 60.0  # 31 samples at 60 fps = 0.5 s
    path = np.stack([t, 2 * t, -t], axis=1)[:, None, :] * 1000.0  # (S, 1, 3)
    out = align.resample_paths(path, 60.0, 120.0)
    assert out.shape == (61, 1, 3)
    t_out = np.arange(61) / 120.0
    np.testing.assert_allclose(out[:, 0, 0], t_out * 1000.0, atol=1e-9)
    np.testing.assert_allclose(out[:, 0, 1], 2 * t_out * 1000.0, atol=1e-9)
    down = align.resample_paths(path, 60.0, 30.0)
    np.testing.assert_allclose(down[:, 0, :], path[::2, 0, :], atol=1e-9)
    assert align.resample_paths(path, 60.0, 60.0).shape == path.shape


def test_key_time_map():
    scale, shift = align.key_time_map(60.0, 120.0, first_frame=1, offset=7)
    assert scale == 2.0 and shift == 8.0


@pytest.mark.parametrize("trim", [0, 13, -9])
def test_offset_found_to_the_frame(trim):
    markers = smooth_paths(400, 12, seed=1)
    # joints 0..2 sit 25 mm from markers 3, 7 and 10 (a marker on the skin)
    chosen = [3, 7, 10]
    joints_full = markers[:, chosen, :] + np.array([25.0, 0.0, 0.0])
    if trim >= 0:  # the skeleton export started `trim` frames into the capture
        joints = joints_full[trim:]
    else:  # the skeleton starts before the capture: prepend invented frames
        joints = np.concatenate([joints_full[:1].repeat(-trim, axis=0) + 500.0, joints_full])
    # gaps in the markers do not matter
    markers = markers.copy()
    markers[50:80, 7] = np.nan
    result = align.find_offset(joints, markers)
    assert result.offset == trim
    assert list(result.matches) == chosen
    assert result.residual == pytest.approx(25.0, abs=1e-6)
    np.testing.assert_allclose(result.joint_spread, 0.0, atol=1e-6)
    assert result.margin > 2.0


def test_fft_costs_match_a_direct_loop():
    rng = np.random.default_rng(5)
    markers = smooth_paths(60, 5, seed=2)
    markers[rng.random(markers.shape[:2]) < 0.2] = np.nan
    joints = smooth_paths(40, 2, seed=3)
    result = align.find_offset(joints, markers, min_overlap=0.5, coverage=0.5)
    for d, cost in zip(result.offsets_tried, result.costs, strict=True):
        per_joint = []
        s = np.arange(40)
        s = s[(s + d >= 0) & (s + d < 60)]
        for j in range(2):
            best = np.inf
            for m in range(5):
                seg = markers[s + d, m]
                ok = np.all(np.isfinite(seg), axis=1)
                if ok.sum() < 0.5 * len(s) - 1e-9:
                    continue
                best = min(best, np.mean(np.sum((seg[ok] - joints[s[ok], j]) ** 2, axis=1)))
            per_joint.append(best)
        expected = np.sqrt(np.mean(per_joint))
        if np.isfinite(expected):
            assert cost == pytest.approx(expected, rel=1e-7)
        else:
            assert not np.isfinite(cost)



def test_float32_markers_and_chunks_give_the_same_alignment(monkeypatch):
    """A long take's markers come as float32 (Blender's own precision) and go a few markers at a time:
    the same offset, matches and costs as one float64 pass, and the caller's array is left as it was."""
    markers = smooth_paths(300, 11, seed=6) / 1000.0  # metres, as the Blender layer passes them
    joints = markers[17:, [2, 5, 9]] + np.array([0.02, 0.0, 0.01])
    markers[40:90, 5] = np.nan
    reference = align.find_offset(joints, markers)
    small = markers.astype(np.float32)
    before = small.copy()
    monkeypatch.setattr(align, "MAX_SPECTRUM_VALUES", 3 * 513)  # 3 markers per spectrum (n_fft 1024)
    result = align.find_offset(joints, small)
    np.testing.assert_array_equal(small, before)
    assert result.offset == reference.offset == 17
    assert list(result.matches) == list(reference.matches) == [2, 5, 9]
    assert result.residual == pytest.approx(reference.residual, abs=1e-6)
    finite = np.isfinite(reference.costs)
    np.testing.assert_array_equal(np.isfinite(result.costs), finite)
    np.testing.assert_allclose(result.costs[finite], reference.costs[finite], rtol=1e-5, atol=1e-6)
    assert result.margin == pytest.approx(reference.margin, rel=1e-3)
    assert align.body_size(small) == pytest.approx(align.body_size(markers), rel=1e-6)

def test_manual_override_keeps_the_offset():
    markers = smooth_paths(200, 6, seed=4)
    joints = markers[20:, [1, 4]]
    result = align.find_offset(joints, markers, offsets=[15])
    assert result.offset == 15
    assert result.residual > 1.0  # a wrong offset shows in the residual
    assert align.find_offset(joints, markers).residual == pytest.approx(0.0, abs=1e-6)


def test_resampled_skeleton_aligns_on_capture_grid():
    # capture at 120 fps, skeleton exported at 60 fps starting 10 capture frames in
    markers = smooth_paths(481, 8, seed=6)
    joints_60 = markers[10::2, [2, 5]]
    joints_120 = align.resample_paths(joints_60, 60.0, 120.0)
    result = align.find_offset(joints_120, markers)
    assert result.offset == 10
    # what is left is linear interpolation's error at the in-between 120 fps frames
    m = markers[10:10 + len(joints_120), [2, 5]]
    error = np.linalg.norm((m[:-2:2] + m[2::2]) / 2 - m[1:-1:2], axis=2)  # (odd frames, J)
    expected = error.sum(axis=0) / len(joints_120)
    assert result.residual == pytest.approx(expected.mean(), rel=1e-9)


def test_no_overlap_is_a_clear_error():
    with pytest.raises(ValueError, match="overlap|no frames"):
        align.evaluate_offset(np.zeros((5, 1, 3)), np.zeros((5, 1, 3)), 10, [0])
    with pytest.raises(ValueError, match="nothing to align"):
        align.find_offset(np.zeros((0, 1, 3)), np.zeros((5, 1, 3)))


def test_hand_holds():
    frames = 100
    hands = smooth_paths(frames, 2, seed=7)
    ends = np.stack([hands[:, 1] + [0.0, 20.0, 0.0], hands[:, 0] + 400.0], axis=1)  # (F, 2, 3)
    ends[:30, 0] += 500.0  # end 0 is held by hand 1 for 70 % of the take
    ends[:, 1, :][::3] = hands[::3, 0] + [10.0, 0, 0]  # end 1 near hand 0 only a third of the time
    holds = align.find_hand_holds(ends, hands, radius=50.0, min_fraction=0.6)
    assert len(holds) == 1
    hold = holds[0]
    assert (hold.rope_end, hold.hand) == (0, 1)
    assert hold.fraction == pytest.approx(0.7)
    assert not hold.near[:30].any() and hold.near[30:].all()
    assert hold.mean_distance == pytest.approx(20.0)
    np.testing.assert_allclose(hold.mean_offset, [0.0, 20.0, 0.0], atol=1e-9)


def test_skin_marker_offset_does_not_pull_the_offset():
    # slow motion, markers 30 mm off the joints along the direction of travel: the least mean
    # squared distance is pulled off by 2 * o . v * d; the constant-distance stage is not
    n = 600
    t = np.arange(n)
    joint_paths = np.stack([300 * np.sin(2 * np.pi * t / 900), 50 * np.cos(2 * np.pi * t / 700), 0 * t], axis=1)
    joints_full = np.stack([joint_paths, joint_paths * [1, -1, 1] + [500, 0, 0]], axis=1)  # (F, 2, 3)
    markers = np.concatenate([joints_full + [30.0, 0.0, 0.0], smooth_paths(n, 4, seed=9)], axis=1)
    joints = joints_full[40:]
    coarse = align.find_offset(joints, markers, refine_window=0)
    result = align.find_offset(joints, markers)
    assert coarse.offset != 40  # the first stage alone is wrong here ...
    assert result.offset == 40  # ... the second finds it to the frame
    assert list(result.matches) == [0, 1]
    np.testing.assert_allclose(result.joint_residuals, 30.0, atol=1e-6)
    assert align.distance_spread(joints, markers, 40, [0, 1]) == pytest.approx(0.0, abs=1e-6)


def test_standing_still_is_ambiguous():
    rng = np.random.default_rng(2)
    markers = np.repeat(rng.uniform(-500, 500, (1, 5, 3)), 200, axis=0) + rng.normal(0, 0.5, (200, 5, 3))
    joints = markers[30:, [1, 3]] + 20.0
    assert align.find_offset(joints, markers).margin < 1.2  # every offset fits as well: say so
    moving = smooth_paths(200, 5, seed=2)
    assert align.find_offset(moving[30:, [1, 3]] + rng.normal(0, 0.5, (170, 2, 3)), moving).margin > 3.0


def test_clean_runs():
    m = np.zeros(40, dtype=bool)
    m[5:20] = True
    m[11:13] = False  # a 2-frame flicker inside a hold: filled
    m[30:32] = True  # a 2-frame brush past the hand: dropped
    out = align.clean_runs(m, 4)
    expected = np.zeros(40, dtype=bool)
    expected[5:20] = True
    np.testing.assert_array_equal(out, expected)
    lead = np.r_[np.zeros(2, bool), np.ones(10, bool)]
    np.testing.assert_array_equal(align.clean_runs(lead, 4), lead)  # a short start before the hold stays free
    np.testing.assert_array_equal(align.clean_runs(m, 1), m)


def body_and_markers(n_frames=300, seed=3):
    """A hand-made 'body': 8 joints (metres) moving together, markers 3 cm off each joint, plus
    2 stray markers 1.5 m away (as a character set may hold). Returns joints (F, 8, 3) m, markers (F, 10, 3) m."""
    rng = np.random.default_rng(seed)
    rest = rng.uniform(-0.5, 0.5, size=(8, 3)) * [0.5, 1.8, 0.3]  # a body ~1.8 m tall, 0.5 m wide
    path = smooth_paths(n_frames, 1, seed, amplitude=400.0)[:, 0] / 1000.0  # (F, 3) m
    joints = path[:, None, :] + rest[None]
    markers = np.concatenate([joints + [0.03, 0.0, 0.0], path[:, None, :] + [[1.5, 0, 0], [-1.5, 0.1, 0.6]]],
                             axis=1)
    markers[40:90, 2] = np.nan  # a marker hidden for a while
    return joints, markers


@pytest.mark.parametrize("unit, per_unit", [("m", 1.0), ("cm", 0.01), ("mm", 0.001), ("in", 0.0254)])
def test_guess_unit_scale_from_the_body(unit, per_unit):
    joints, markers = body_and_markers()
    in_file_unit = joints / per_unit  # what the skeleton file holds
    ends = in_file_unit[:, :3]
    name, scale, ratio = align.guess_unit_scale(in_file_unit, markers, end_paths=ends)
    assert (name, scale) == (unit, per_unit)
    assert 0.5 < ratio < 2.0
    # the time offset between skeleton and capture does not matter
    assert align.guess_unit_scale(in_file_unit[37:], markers, end_paths=ends[37:])[0] == unit


def test_guess_unit_scale_residual_tells_cm_from_inch():
    # sizes alone are 2.54x apart for cm and inch; a marker set with strays skews the size test,
    # but only the right scale puts every end joint 3 cm from its marker
    joints, markers = body_and_markers()
    strays = np.repeat(markers[:, 8:], 4, axis=1) + np.linspace(0, 0.3, 8)[None, :, None]
    crowded = np.concatenate([markers, strays], axis=1)
    assert align.guess_unit_scale(joints / 0.01, crowded, end_paths=joints[:, :3] / 0.01)[0] == "cm"
    with pytest.raises(ValueError, match="too few"):
        align.guess_unit_scale(joints[:, :2], markers)


def test_hold_radius_is_reach_plus_end_segment():
    ends = np.zeros((5, 2, 3))
    neighbours = np.zeros((5, 2, 3))
    neighbours[:, 0, 0] = [0.2, 0.2, 0.2, np.nan, 0.25]  # end 0: segment 0.2 m (median)
    neighbours[:, 1] = np.nan  # end 1: never known
    radius = align.hold_radius(ends, neighbours)
    assert radius[0] == pytest.approx(align.HAND_REACH_M + 0.2)
    assert np.isnan(radius[1])


def test_hand_holds_with_a_radius_per_end():
    n = 100
    hands = np.zeros((n, 1, 3))
    ends = np.zeros((n, 2, 3))
    ends[:, 0, 0] = 0.2  # 20 cm from the hand all the time
    ends[:, 1, 0] = np.linspace(0.1, 3.0, n)  # drifts away: near the hand only at the start
    holds = align.find_hand_holds(ends, hands, radius=[0.25, 0.25])
    assert [(h.rope_end, h.hand, h.radius) for h in holds] == [(0, 0, 0.25)]
    assert align.find_hand_holds(ends, hands, radius=[0.1, np.nan]) == []  # NaN radius: never held
    assert [h.rope_end for h in align.find_hand_holds(ends, hands, radius=[0.1, 3.5])] == [1]

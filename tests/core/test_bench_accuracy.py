"""The accuracy benchmark's machinery on hand-made cases whose right answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from ropemocap_addon.core.bench import accuracy, baselines, gaps, labelling
from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED

# --- error and the failure rule ---------------------------------------------------------


def _record(errors, method="m"):
    length = 0 if errors is None else len(errors)
    return accuracy.GapRecord(session="s", method=method, n_markers=1, length=length, marker=0, first_marker=0,
                              start_frame=0,
                              errors_mm=errors, lost=accuracy.is_lost(errors))


def test_a_trace_offset_by_7_mm_has_mean_and_p95_7_mm():
    rng = np.random.default_rng(3)
    true = rng.normal(size=(30, 3)) * 100.0  # mm
    direction = rng.normal(size=(30, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    err = accuracy.gap_errors_mm(true + 7.0 * direction, true, mm_per_unit=1.0)
    s = accuracy.summarise([_record(err)])
    assert s["mean_mm"] == pytest.approx(7.0, abs=1e-9)
    assert s["p95_mm"] == pytest.approx(7.0, abs=1e-9)
    assert s["lost_pct"] == 0.0


def test_units_are_converted_to_mm():
    true = np.zeros((5, 3))
    err = accuracy.gap_errors_mm(true + [0.0, 0.007, 0.0], true, mm_per_unit=1000.0)  # metres
    np.testing.assert_allclose(err, 7.0)


def test_a_trace_0_6_m_off_is_lost_and_left_out_of_the_mean():
    true = np.zeros((20, 3))
    far = true.copy()
    far[10] += [600.0, 0.0, 0.0]  # one frame 0.6 m off is enough
    near = true + [0.0, 0.0, 7.0]
    far_err = accuracy.gap_errors_mm(far, true, 1.0)
    assert accuracy.is_lost(far_err)
    assert not accuracy.is_lost(accuracy.gap_errors_mm(true + [0, 499.0, 0], true, 1.0))
    assert accuracy.is_lost(None)  # no trace for the marker
    s = accuracy.summarise([_record(far_err), _record(accuracy.gap_errors_mm(near, true, 1.0)), _record(None)])
    assert s["lost_pct"] == pytest.approx(200.0 / 3)
    assert s["mean_mm"] == pytest.approx(7.0)


# --- baselines ---------------------------------------------------------------------------------


def _gapped(traj, start, stop):
    traj = np.array(traj, dtype=np.float64)
    traj[start:stop] = np.nan
    return traj


def test_linear_fill_is_exact_on_a_straight_constant_velocity_marker():
    t = np.arange(100.0)[:, None]
    traj = np.array([10.0, -5.0, 3.0]) + t * np.array([2.5, 0.3, -1.1])
    gapped = _gapped(traj, 40, 70)
    gapped[38] = np.nan  # a natural dropout next to the gap: the fill uses the nearest sample
    np.testing.assert_allclose(baselines.linear_fill(gapped, 40, 70), traj[40:70], atol=1e-9)


def test_spline_fill_reproduces_a_cubic_and_linear_does_not():
    t = np.arange(80.0)
    traj = np.stack([0.001 * (t - 30) ** 3, 0.5 * t ** 2, np.sin(0 * t) + 4.0], axis=1)
    gapped = _gapped(traj, 30, 50)
    np.testing.assert_allclose(baselines.spline_fill(gapped, 30, 50), traj[30:50], atol=1e-6)
    assert np.abs(baselines.linear_fill(gapped, 30, 50) - traj[30:50]).max() > 1.0


def test_pattern_fill_is_exact_when_the_marker_moves_rigidly_with_its_neighbours():
    rng = np.random.default_rng(0)
    motion = np.cumsum(rng.normal(scale=20.0, size=(120, 3)), axis=0)  # wild shared motion
    left = motion + [-100.0, 0.0, 0.0]
    right = motion + [100.0, 5.0, 0.0]
    marker = motion + [0.0, 30.0, -7.0]
    gapped = _gapped(marker, 50, 90)
    left_missing = left.copy()
    left_missing[20:23] = np.nan  # a donor's own dropout outside the gap does not matter
    fill = baselines.pattern_fill(gapped, 50, 90, [left_missing, right], [0.5, 0.5])
    np.testing.assert_allclose(fill, marker[50:90], atol=1e-6)
    # a single donor is enough for a rigid translation, and linear is far off on this motion
    np.testing.assert_allclose(baselines.pattern_fill(gapped, 50, 90, [right], [1.0]), marker[50:90], atol=1e-6)
    assert np.abs(baselines.linear_fill(gapped, 50, 90) - marker[50:90]).max() > 10.0
    # a donor without samples on one side of the gap is not used (no extrapolation)
    left_cut = left.copy()
    left_cut[45:] = np.nan
    np.testing.assert_allclose(baselines.pattern_fill(gapped, 50, 90, [left_cut, right], [0.9, 0.1]),
                               marker[50:90], atol=1e-6)


def test_pattern_fill_follows_the_weighted_neighbours_plus_a_drifting_offset():
    rng = np.random.default_rng(1)
    a = np.cumsum(rng.normal(size=(60, 3)), axis=0)
    b = np.cumsum(rng.normal(size=(60, 3)), axis=0)
    drift = np.linspace(0, 1, 60)[:, None] * [3.0, -2.0, 1.0]
    marker = 0.75 * a + 0.25 * b + drift  # the offset to the donors changes linearly in time
    fill = baselines.pattern_fill(_gapped(marker, 20, 40), 20, 40, [a, b], [0.75, 0.25])
    np.testing.assert_allclose(fill, marker[20:40], atol=1e-9)


def test_neighbour_donors_and_their_weights():
    assert baselines.neighbour_donors(4, 3, 10, 4) == ([3, 7], [0.75, 0.25])
    assert baselines.neighbour_donors(4, 3, 10, 6) == ([3, 7], [0.25, 0.75])
    assert baselines.neighbour_donors(0, 2, 10, 1) == ([2], [1.0])  # block at the rope's end
    assert baselines.neighbour_donors(8, 2, 10, 8) == ([7], [1.0])


def test_a_fill_without_samples_on_one_side_says_so():
    traj = _gapped(np.zeros((20, 3)), 10, 20)
    with pytest.raises(baselines.FillError):
        baselines.linear_fill(traj, 10, 20)


# --- gap placement and holding back ------------------------------------------------------------


def test_valid_starts_need_the_whole_block_seen_through_the_gap_and_its_context():
    observed = np.ones((50, 4), dtype=bool)
    observed[20, 2] = False
    v = gaps.valid_starts(observed, n_markers=2, length=5, context=1, first_index=10)
    assert v.shape == (50, 3)
    assert not v[:10].any()  # nothing before the first allowed frame
    # block 1 (markers 1, 2) and block 2 (2, 3) must avoid frame 20 with one frame of context
    for block in (1, 2):
        # gap s..s+4 plus context s-1 and s+5 contains frame 20 for s = 15..21
        bad = [s for s in range(10, 45) if not v[s, block]]
        assert bad == list(range(15, 22))
    assert v[10:45, 0].all()  # block 0 (markers 0, 1) does not include marker 2
    assert not v[45:].any()  # gap + context would run past the last frame (49)


def test_plan_runs_keeps_gaps_two_seconds_apart_and_on_seen_markers():
    rng = np.random.default_rng(0)
    observed = rng.random((1500, 10)) > 0.02
    fps = 100.0
    cases = [(1, 10), (2, 40), (3, 100)]
    runs = gaps.plan_runs(observed, fps, 100, cases, per_case=4, rng=np.random.default_rng(5))
    placed = [g for run in runs for g in run]
    assert sorted((g.n_markers, g.length) for g in placed) == sorted(c for c in cases for _ in range(4))
    for run in runs:
        run = sorted(run, key=lambda g: g.start)
        for a, b in zip(run, run[1:], strict=False):
            assert b.start - a.stop >= 200
    assert len(set(placed)) == len(placed)  # no gap drawn twice
    for g in placed:
        assert g.start >= 100
        assert observed[g.start - 2:g.stop + 2, g.first_marker:g.first_marker + g.n_markers].all()


def _two_marker_session():
    """40 frames, two rope markers (fragment 0 and 1, one fragment each) and one body marker (fragment 2)."""
    frames, names = [], []
    for k in range(40):
        frames.append([[k, 0, 0], [k, 10, 0], [0, 0, 50 + k]])
        names.append(["Unlabeled 1000", "Unlabeled 1001", "Unlabeled 1002"])
    session = Session.from_frames(frames, names=names, fps=100.0, units="mm")
    kind = np.tile([0, 0, 1], 40).astype(np.int8)
    marker = np.tile([0, 1, 0], 40).astype(np.int32)
    return session, kind, marker


def test_hold_back_removes_exactly_the_gap_and_renames_the_fragment_after_it():
    session, kind, marker = _two_marker_session()
    table = gaps.rope_point_table(session.point_frame_index, kind, marker, np.zeros(len(kind), bool),
                                  session.n_frames, 2)
    gapped, keep = gaps.hold_back(session, table, [gaps.Gap(first_marker=1, n_markers=1, start=10, length=5)])
    assert gapped.n_points == session.n_points - 5
    assert list(gapped.counts[9:16]) == [3, 2, 2, 2, 2, 2, 3]
    np.testing.assert_array_equal(gapped.points, session.points[keep])
    removed = np.flatnonzero(~keep)
    np.testing.assert_array_equal(marker[removed], 1)
    np.testing.assert_array_equal(session.point_frame_index[removed], np.arange(10, 15))
    # marker 1 is a new fragment after the gap; the others keep their names
    names_by_frame = [gapped.frame_fragment_names(k) for k in (9, 15, 39)]
    assert names_by_frame[0] == ["Unlabeled 1000", "Unlabeled 1001", "Unlabeled 1002"]
    assert names_by_frame[1] == ["Unlabeled 1000", "Unlabeled 1003", "Unlabeled 1002"]
    assert names_by_frame[2][1] == "Unlabeled 1003"
    assert session.frame_fragment_names(15)[1] == "Unlabeled 1001"  # the original is untouched


# --- labelling --------------------------------------------------------------------------------------


def _labelled_run(swap_frames):
    """Three rope markers seen at every one of 60 frames, one ghost per frame; traces 0,1,2 follow
    markers 0,1,2 except that traces 0 and 1 exchange markers for `swap_frames` frames from frame 20."""
    n_frames, n_rope = 60, 3
    truth_rope = np.zeros((n_frames, n_rope, 3))
    truth_rope[:, :, 0] = np.arange(n_rope) * 100.0
    truth_rope[:, :, 1] = np.arange(n_frames)[:, None]
    frames = [np.vstack([truth_rope[k], [[0.0, 0.0, 900.0]]]) for k in range(n_frames)]
    session = Session.from_frames(frames, fps=100.0, units="mm")
    point_kind = np.tile([0, 0, 0, 2], n_frames).astype(np.int8)
    point_marker = np.tile([0, 1, 2, -1], n_frames).astype(np.int32)
    owner = np.tile([0, 1, 2, -1], (n_frames, 1))
    owner[20:20 + swap_frames, 0], owner[20:20 + swap_frames, 1] = 1, 0
    point_trace = owner.reshape(-1).astype(np.int32)
    rope_point_index = np.zeros((n_frames, n_rope), np.int64)
    for k in range(n_frames):
        for p in range(3):
            rope_point_index[k, owner[k, p]] = 4 * k + p
    rope = session.points[rope_point_index].astype(np.float32)
    status = np.full((n_frames, n_rope), OBSERVED, np.uint8)
    return dict(rope=rope, rope_status=status, rope_point_index=rope_point_index, point_trace=point_trace,
                point_frame=session.point_frame_index, point_kind=point_kind, point_marker=point_marker,
                truth_rope=truth_rope)


def test_a_hand_made_swap_gives_the_known_scores():
    case = _labelled_run(swap_frames=12)
    s = labelling.labelling_scores(first_frame=0, metres_per_unit=0.001, **case)
    assert s.swaps == 2  # traces 0 and 1 each follow the other's marker for 12 frames
    assert s.right_trace_pct == pytest.approx(100.0 * (180 - 24) / 180)
    assert s.false_rope_pct == 0.0
    assert s.all_within_pct == pytest.approx(100.0 * 48 / 60)  # markers 0, 1 are 10 cm off in the swap
    assert s.unmatched_markers == 0
    assert s.trace_marker == (0, 1, 2)  # majority survives the swap


def test_a_swap_of_five_frames_or_less_is_not_counted():
    s = labelling.labelling_scores(first_frame=0, metres_per_unit=0.001, **_labelled_run(swap_frames=5))
    assert s.swaps == 0
    assert s.right_trace_pct == pytest.approx(100.0 * (180 - 10) / 180)


def test_a_trace_on_a_ghost_is_false_rope_and_an_invented_frame_does_not_break_a_run():
    case = _labelled_run(swap_frames=0)
    case["point_trace"] = case["point_trace"].copy()
    ghost = 4 * 30 + 3
    case["point_trace"][ghost] = 2  # trace 2 took the ghost at frame 30 ...
    case["point_trace"][4 * 30 + 2] = -1
    case["rope_point_index"][30, 2] = ghost
    s = labelling.labelling_scores(first_frame=0, metres_per_unit=0.001, **case)
    assert s.false_rope_pct == pytest.approx(100.0 / 180)
    assert s.right_trace_pct == pytest.approx(100.0 * 179 / 180)
    assert s.swaps == 0  # one frame only
    ids = np.array([0, 0, 7, 7, 7, 0])
    assert labelling.swap_runs(ids, np.array([0, 1, 2, 5, 8, 9]), own=0) == 1  # frames 2..8 span 7 frames
    assert labelling.swap_runs(ids, np.array([0, 1, 2, 3, 4, 5]), own=0) == 0
    assert INVENTED != OBSERVED


def test_traces_are_matched_to_markers_by_majority():
    point_trace = np.array([0, 0, 0, 1, 1, 2, 2, 2, -1])
    point_kind = np.array([0, 0, 0, 0, 1, 0, 0, 0, 0])
    point_marker = np.array([1, 1, 0, 1, 5, 0, 0, 2, 2])
    trace_marker, marker_trace = labelling.match_traces(point_trace, point_kind, point_marker, 4, 3)
    np.testing.assert_array_equal(trace_marker, [1, 1, 0, -1])
    np.testing.assert_array_equal(marker_trace, [2, 0, -1])  # trace 0 has more votes for marker 1 than trace 1


def test_plan_runs_never_draws_the_same_gap_twice():
    observed = np.zeros((400, 1), dtype=bool)
    observed[:20] = True  # a 10-frame gap with 2 frames of context fits at starts 2..8 only
    runs = gaps.plan_runs(observed, 100.0, 0, [(1, 10)], per_case=10, rng=np.random.default_rng(0))
    starts = sorted(g.start for run in runs for g in run)
    assert starts == list(range(2, 9))  # all seven possible gaps, each once, then the planner stops


def test_causal_neighbour_fill_follows_the_neighbours_from_the_past_only():
    """Exact for a marker moving rigidly with its neighbours, like pattern fill; but what comes after a
    frame never changes its fill there: the samples after the gap and the donors' future are not read."""
    t = np.arange(120, dtype=np.float64)[:, None]
    right = np.hstack([50 * np.sin(t / 9.0), 3 * t, np.cos(t / 5.0)])  # (F, 3) a donor
    left = right + [0.0, -200.0, 0.0]
    marker = right + [0.0, -100.0, 0.0]
    gapped = _gapped(marker, 50, 90)
    fill = baselines.neighbour_fill(gapped, 50, 90, [left, right], [0.5, 0.5])
    np.testing.assert_allclose(fill, marker[50:90], atol=1e-9)
    # the future changed (the marker after the gap, the donors from frame 70 on): frames 50..69 stay the same
    later = gapped.copy()
    later[90:] += 500.0
    left_later, right_later = left.copy(), right.copy()
    left_later[70:] += 300.0
    right_later[70:] = np.nan  # a donor hidden from 70 on is held at its last sample
    again = baselines.neighbour_fill(later, 50, 90, [left_later, right_later], [0.5, 0.5])
    np.testing.assert_allclose(again[:20], fill[:20], atol=1e-9)
    assert np.abs(again[20:] - fill[20:]).max() > 100.0
    # no donor: the last sample is held; no sample before the gap: nothing to fill from
    np.testing.assert_allclose(baselines.neighbour_fill(gapped, 50, 90, [], []), np.repeat(marker[49:50], 40, axis=0))
    with pytest.raises(baselines.FillError):
        baselines.neighbour_fill(_gapped(marker, 0, 30), 0, 30, [left], [1.0])

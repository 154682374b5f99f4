"""The default method on small hand-made takes whose right answer is known.

The fixture is a rope of R markers, 0.1 m apart along a gentle arc, turning
rigidly (so the true spacing never changes) and drifting, plus character
points on a body 1.5 m away; single samples are deleted to make gaps.
"""

import numpy as np
import pytest

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker import Cancelled, RopeSelection, TrackError, TrackParams, track
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED
from ropemocap_addon.core.tracker.chain import chain_order
from ropemocap_addon.core.tracker.online.frame_geometry import FrameGeometry

SPACING = 0.1


def rope_take(n_frames=200, n_rope=10, n_char=12, fps=120.0, turn_hz=0.5, seed=0):
    """-> dense (F, M, 3) metres: columns 0..R-1 the rope (top end first), then character points.
    Still for 0.3 s, then turning at turn_hz about the vertical and drifting."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    s = np.arange(n_rope) * SPACING
    # hanging arc in the x-y plane: chord spacing exact under rigid motion
    ang = np.linspace(-0.3, 0.3, n_rope - 1)
    seg = np.stack([np.sin(ang), -np.cos(ang), np.zeros_like(ang)], 1) * SPACING
    shape = np.vstack([[0, 0, 0], np.cumsum(seg, axis=0)])
    assert len(shape) == len(s)
    moving = np.maximum(t - 0.3, 0.0)  # still for the first 0.3 s (the init window)
    theta = 2 * np.pi * turn_hz * moving
    c, si = np.cos(theta), np.sin(theta)
    rot = np.zeros((n_frames, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 2, 0], rot[:, 2, 2], rot[:, 1, 1] = c, si, -si, c, 1
    centre = np.stack([0.3 * moving, 1.5 + 0.05 * np.sin(3 * moving), np.zeros_like(t)], 1)
    rope = np.einsum("fij,rj->fri", rot, shape) + centre[:, None]
    body = np.array([1.5, 1.0, 0.0]) + rng.normal(0, 0.25, (n_char, 3))
    char = body[None] + 0.05 * np.sin(2 * np.pi * t[:, None, None] + rng.uniform(0, 6, (1, n_char, 1)))
    return np.concatenate([rope, char], axis=1)


def session_of(dense, ids=True):
    names = [f"m{i}" for i in range(dense.shape[1])] if ids else None
    return Session.from_dense(dense, names=names, fps=120.0, units="m", up_axis="Y")


def truth_marker(session, dense):
    """(N,) column index of every point (the session keeps column order within a frame)."""
    present = np.all(np.isfinite(dense), axis=2)
    return np.broadcast_to(np.arange(dense.shape[1]), present.shape)[present]


def rope_names(n_rope=10):
    return [f"m{i}" for i in range(n_rope)]


def check_labels(session, dense, result, n_rope=10):
    """Every observed rope sample is the right marker; returns (F, R) bool truth visibility."""
    col = truth_marker(session, dense)
    obs = result.rope_status == OBSERVED
    got = col[result.rope_point_index[obs]]
    want = np.broadcast_to(np.arange(n_rope), obs.shape)[obs]
    np.testing.assert_array_equal(got, want)
    return np.all(np.isfinite(dense[:, :n_rope]), axis=2)


@pytest.mark.parametrize("ids", [True, False])
def test_forward_and_backward_from_a_middle_init_frame(ids):
    dense = rope_take()
    s = session_of(dense, ids)
    sel = RopeSelection(kind="ids", names=rope_names()) if ids else RopeSelection(
        kind="points", point_indices=np.arange(s.offsets[100], s.offsets[100] + 10))
    r = track(s, sel, 100)
    vis = check_labels(s, dense, r)
    # every sample of every frame, before and after the init frame, is observed (nothing is missing)
    assert vis.all() and (r.rope_status == OBSERVED).all()
    assert r.n_traces == 10
    np.testing.assert_allclose(r.rest_spacing, SPACING, atol=1e-4)
    # no character point is rope; every character point has a trajectory (12 of them, one each)
    assert np.all(r.point_track[truth_marker(s, dense) >= 10] >= 0)
    assert r.point_track.max() + 1 == 12


def test_assignment_is_one_to_one():
    dense = rope_take()
    # two markers merge into one point for 10 frames (marker 5 drawn onto marker 4's position)
    dense[60:70, 5] = np.nan
    dense[60:70, 4] = 0.5 * (rope_take()[60:70, 4] + rope_take()[60:70, 5])
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    pidx = r.rope_point_index
    for k in range(s.n_frames):
        taken = pidx[k][pidx[k] >= 0]
        assert len(np.unique(taken)) == len(taken)
    # point_trace agrees with rope_point_index and no point is both rope and character
    rows = np.flatnonzero(r.point_trace >= 0)
    assert len(rows) == np.count_nonzero(pidx >= 0)
    assert np.all(r.point_track[rows] == -2)
    assert np.all(r.point_track[r.point_trace < 0] >= -1)
    assert np.all(r.rope_status[60:70, 5] == INVENTED)


def test_gap_bridged_from_both_sides_beats_online():
    true = rope_take(turn_hz=1.0)
    dense = true.copy()
    dense[80:110, 0] = np.nan  # the top end marker vanishes for 30 frames (0.25 s)
    s = session_of(dense)
    sel = RopeSelection(kind="ids", names=rope_names())
    off = track(s, sel, 0)
    on = track(s, sel, 0, TrackParams(online=True))
    check_labels(s, dense, off)
    assert np.all(off.rope_status[80:110, 0] == INVENTED)
    assert np.all(off.rope_status[110:, 0] == OBSERVED)
    err_off = np.linalg.norm(off.rope[80:110, 0] - true[80:110, 0], axis=1)
    err_on = np.linalg.norm(on.rope[80:110, 0] - true[80:110, 0], axis=1)
    # the rope turns 1 rev/s: 30 frames is a quarter turn. Both-ends repair stays within 2 cm
    # and is better than the causal estimate.
    assert err_off.max() < 0.02
    assert err_off.mean() < err_on.mean()


def test_reacquires_three_neighbours_that_vanish_for_20_frames():
    true = rope_take(turn_hz=1.0)
    dense = true.copy()
    dense[100:120, 4:7] = np.nan
    s = session_of(dense)
    for params in (TrackParams(), TrackParams(online=True)):
        r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, params)
        check_labels(s, dense, r)
        assert np.all(r.rope_status[100:120, 4:7] == INVENTED)
        # re-acquired on the very frame they come back
        assert np.all(r.rope_status[120:, 4:7] == OBSERVED)
        err = np.linalg.norm(r.rope[100:120, 4:7] - true[100:120, 4:7], axis=2)
        assert err.max() < 0.03


def test_ghosts_near_the_rope_are_rejected():
    true = rope_take()
    rng = np.random.default_rng(3)
    ghosts = np.full((true.shape[0], 2, 3), np.nan)
    # ghost 1: while marker 3 is missing, a reflection 4 cm from it along the rope towards marker 4:
    # inside γ (5.8 cm) of the prediction, but 14 cm from marker 2 (rest 10 cm, reach 12 cm)
    dense = np.concatenate([true, ghosts], axis=1)
    dense[50:60, 3] = np.nan
    along = true[50:60, 4] - true[50:60, 3]
    dense[50:60, 10 + 12] = true[50:60, 3] + 0.4 * along
    # ghost 2: a 5-frame reflection 4 cm from marker 7 while marker 7 is visible
    dense[120:125, 10 + 13] = true[120:125, 7] + rng.normal(0, 0.01, 3) + np.array([0.04, 0, 0])
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    check_labels(s, dense, r)
    col = truth_marker(s, dense)
    assert not np.any(r.point_trace[col >= 22] >= 0)
    assert np.all(r.rope_status[60:, 3] == OBSERVED)


def test_rope_end_next_to_a_hand_marker_is_not_taken():
    true = rope_take()
    dense = true.copy()
    # a "hand" marker 4 cm from the bottom end marker 9 all along; marker 9 vanishes for 15 frames
    hand = true[:, 9] + np.array([0.04, 0.0, 0.0])
    dense = np.concatenate([dense, hand[:, None]], axis=1)
    dense[90:105, 9] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    check_labels(s, dense, r)
    assert np.all(r.rope_status[90:105, 9] == INVENTED)
    assert np.all(r.rope_status[105:, 9] == OBSERVED)


def test_ordering_along_a_coiled_rope():
    # a helix: 3 turns of radius 0.3 m, 0.25 m between turns, markers 0.1 m apart along it
    n = 50
    arc = np.arange(n) * SPACING
    per_turn = np.sqrt((2 * np.pi * 0.3) ** 2 + 0.25 ** 2)
    ph = 2 * np.pi * arc / per_turn
    helix = np.stack([0.3 * np.cos(ph), 2.0 - 0.25 * arc / per_turn, 0.3 * np.sin(ph)], 1)
    perm = np.random.default_rng(1).permutation(n)
    order = chain_order(helix[perm])
    assert list(perm[order]) in (list(range(n)), list(range(n))[::-1])
    # through track(): a still coil selected by a box; trace 0 is the top end
    dense = np.repeat(helix[perm][None], 40, axis=0)
    s = session_of(dense)
    r = track(s, RopeSelection(kind="box", box=np.array([[-1, 0, -1], [1, 3, 1]])), 0)
    col = truth_marker(s, dense)
    assert list(perm[col[r.rope_point_index[0]]]) == list(range(n))


def test_selection_errors_are_clear():
    s = session_of(rope_take(n_frames=40))
    with pytest.raises(TrackError, match="unknown marker name 'nope'"):
        track(s, RopeSelection(kind="ids", names=["m0", "nope"]), 0)
    with pytest.raises(TrackError, match="holds no point"):
        track(s, RopeSelection(kind="box", box=np.array([[9, 9, 9], [10, 10, 10]])), 0)
    with pytest.raises(TrackError, match="init frame 500 is not in the take"):
        track(s, RopeSelection(kind="ids", names=rope_names()), 500)
    with pytest.raises(TrackError, match="at least 3"):
        track(s, RopeSelection(kind="ids", names=["m0", "m1"]), 0)


def test_progress_false_cancels():
    s = session_of(rope_take(n_frames=40))
    seen = []

    def progress(f):
        seen.append(f)
        return len(seen) < 2

    with pytest.raises(Cancelled):
        track(s, RopeSelection(kind="ids", names=rope_names()), 0, progress=progress)
    assert seen[0] == 0.0


def test_auto_detection_finds_the_hanging_rope_and_refuses_clutter():
    dense = rope_take(n_frames=60, turn_hz=0.0)
    s = session_of(dense)
    r = track(s, RopeSelection(kind="auto"), 0)
    col = truth_marker(s, dense)
    assert list(col[r.rope_point_index[0]]) == list(range(10))
    assert any("confidence" in n for n in r.notes)
    # only the character's random markers: no evenly spaced smooth chain -> refuse
    s2 = session_of(dense[:, 10:])
    with pytest.raises(TrackError, match="automatic detection"):
        track(s2, RopeSelection(kind="auto"), 0)


def test_trace_comes_back_after_riding_a_short_ghost():
    # Marker 5 vanishes at frame 118; at 120 a ghost appears 5 mm from where it was going, and the
    # marker itself comes back at 121 (a new fragment) while the trace still rides the ghost. The
    # ghost lasts 3 frames: the true fragment, seen beside it, must not be gated out afterwards.
    dense = rope_take()
    ghost = np.full((len(dense), 1, 3), np.nan)
    ghost[120:123, 0] = dense[120:123, 5] + np.array([0.005, 0.0, 0.0])
    dense[118:121, 5] = np.nan
    dense = np.concatenate([dense, ghost], axis=1)
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 20)
    col = truth_marker(s, dense)
    obs5 = r.rope_status[:, 5] == OBSERVED
    assert obs5[123:].all()
    np.testing.assert_array_equal(col[r.rope_point_index[123:, 5]], 5)
    wrong = obs5 & (col[np.maximum(r.rope_point_index[:, 5], 0)] != 5)
    assert wrong.sum() <= 3  # at most the ghost's own frames


def test_equally_high_ends_take_the_larger_x_as_trace_zero():
    from ropemocap_addon.core.tracker.chain import orient_high_end_first

    pts = np.array([[-1.0, 1.00, 0.0], [0.0, 0.5, 0.0], [1.0, 1.01, 0.0]])
    order = np.arange(3)
    # within the 2 cm tie: the end with the larger X (index 2) first, whichever way the order came in
    np.testing.assert_array_equal(orient_high_end_first(order, pts, 1, tie=0.02), [2, 1, 0])
    np.testing.assert_array_equal(orient_high_end_first(order[::-1], pts, 1, tie=0.02), [2, 1, 0])
    # beyond it: the higher end first
    high = pts.copy()
    high[0, 1] = 1.05
    np.testing.assert_array_equal(orient_high_end_first(order[::-1], high, 1, tie=0.02), [0, 1, 2])
    # Z up: the first horizontal axis is still X
    z_up = pts[:, [0, 2, 1]]
    np.testing.assert_array_equal(orient_high_end_first(order, z_up, 2, tie=0.02), [2, 1, 0])


def test_rope_end_switches_back_from_a_hand_that_reappeared_first():
    # Marker 9 (the bottom end) and a hand marker rigidly 5 cm beside it are both hidden from frame 90;
    # the hand comes back first (frame 96, where the end was heading: the trace takes it), the end at
    # 100. The hand keeps the spacing to marker 8 nearly as well as the end, so the end's place in the
    # rope's shape (its last sight carried with markers 6-8) and the spacing decide; the hand's
    # samples are then undone (offline) and the end is observed from its return on.
    true = rope_take(turn_hz=0.25)
    hand = true[:, 9] + np.array([0.0, 0.0, 0.05])
    dense = np.concatenate([true.copy(), hand[:, None]], axis=1)
    dense[90:100, 9] = np.nan
    dense[90:96, -1] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    col = truth_marker(s, dense)
    obs9 = r.rope_status[:, 9] == OBSERVED
    assert obs9[100:].all()
    np.testing.assert_array_equal(col[r.rope_point_index[100:, 9]], 9)
    hand_col = dense.shape[1] - 1
    assert not np.any(r.point_trace[col == hand_col] >= 0)  # no hand sample left on the rope


# --- re-acquisition of several adjacent traces at once (the one-to-one matching) ---------------------


def test_reappearing_neighbours_each_get_their_own_point():
    """Cost pattern of a real re-acquisition (whip, markers 0-2 held back, 3-5 occluded: rows traces 3, 4, 5,
    columns the points of markers 3, 4, 5; cost = distance/radius + spacing error, inf = gated out).
    Trace 4's prediction is nearer marker 3's point than its own: cheapest-pair-first hands marker 3 to
    trace 4 and leaves trace 3 (and marker 4) without -- the wrongly labelled sample at the gap's edge."""
    from ropemocap_addon.core.tracker.assign import best_assign, greedy_assign

    inf = np.inf
    cost = np.array([[0.35, inf, inf],
                     [0.21, 0.47, inf],
                     [inf, inf, 0.52]])
    np.testing.assert_array_equal(greedy_assign(cost), [-1, 0, 2])  # the failure being fixed
    np.testing.assert_array_equal(best_assign(cost), [0, 1, 2])
    # two traces, one point each can take: still the cheaper one; nothing allowed -> none
    np.testing.assert_array_equal(best_assign(np.array([[0.3, inf], [0.2, inf]])), [-1, 0])
    np.testing.assert_array_equal(best_assign(np.full((2, 3), inf)), [-1, -1])


def test_best_assign_serves_the_most_traces():
    """Against brute force over every one-to-one assignment of small random gated cost matrices: as many
    rows served as possible; the greedy answer when that serves as many, else the cheapest of those."""
    import itertools

    from ropemocap_addon.core.tracker.assign import best_assign, greedy_assign

    rng = np.random.default_rng(7)
    for _ in range(300):
        a, c = int(rng.integers(1, 5)), int(rng.integers(1, 5))
        cost = rng.random((a, c)) * 3.0
        cost[rng.random((a, c)) < 0.5] = np.inf
        got = best_assign(cost)
        used = got[got >= 0]
        assert len(np.unique(used)) == len(used)
        assert all(np.isfinite(cost[i, got[i]]) for i in range(a) if got[i] >= 0)
        best = None
        for choice in itertools.product(*[[-1] + np.flatnonzero(np.isfinite(cost[i])).tolist() for i in range(a)]):
            cols = [x for x in choice if x >= 0]
            if len(cols) != len(set(cols)):
                continue
            key = (-len(cols), sum(cost[i, x] for i, x in enumerate(choice) if x >= 0))
            best = key if best is None or key[0] < best[0] or (key[0] == best[0] and key[1] < best[1]) else best
        assert -best[0] == len(used)
        greedy = greedy_assign(cost)
        if np.count_nonzero(greedy >= 0) == len(used):
            np.testing.assert_array_equal(got, greedy)
        else:
            assert sum(cost[i, got[i]] for i in range(a) if got[i] >= 0) == pytest.approx(best[1])


def test_a_trace_far_from_its_anchor_does_not_take_the_marker_next_to_it():
    """Online, a whip-like end: a rope swinging at up to 7 m/s loses its end markers 6-9 at frame 61;
    marker 7 is seen once, at 101; 6 is back at 105, 7 at 107, 9 at 109, 8 at 112. By then the end's
    predictions are off by more than a spacing and the search radii are large: at 105 the radius gates
    let trace 7 take marker 6's point, one spacing from the riding trace 5 (the anchor), and the end's
    identities would shift by one (7 <- 6, 8 <- 7, 9 <- 8). A point within one spacing's reach of the
    anchor is the next marker's while that marker's trace (6) gets nothing: every trace takes its own
    marker, and each is on it from frame 112."""
    from test_tracker_fragments import moving_rope_take

    true = moving_rope_take(speed=7.0)
    dense = true.copy()
    for j, back in ((6, 105), (7, 107), (8, 112), (9, 109)):
        dense[61:back, j] = np.nan
    dense[101, 7] = true[101, 7]
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(online=True))
    check_labels(s, dense, r)
    assert np.all(r.rope_status[112:, 6:] == OBSERVED)


def test_the_end_markers_back_together_are_not_taken_one_along():
    """Online, a rope swinging at up to 2 m/s loses its end markers 6-9 from frame 107 (marker 5 with them
    until 150); marker 7 is seen once, at frame 140; markers 6 and 7 come back at 200, 8 and 9 at 205.
    Every prediction of the end is off by more than a spacing by then, and the search radii are large:
    of the traces claiming together, the one whose prediction is the nearer its point (trace 7, seen
    later) anchors the others, so trace 8 may not take marker 9's point (one marker along, a point
    within one spacing of the anchor as marker 8 would be) while trace 9 waits. Every trace takes its
    own marker back, on the frame it comes back."""
    from test_tracker_fragments import moving_rope_take

    true = moving_rope_take(speed=2.0)
    dense = true.copy()
    dense[107:150, 5] = np.nan
    dense[107:200, 6:8] = np.nan
    dense[140, 7] = true[140, 7]
    dense[107:205, 8:10] = np.nan
    s = session_of(dense, ids=False)
    sel = RopeSelection(kind="points", point_indices=np.arange(s.offsets[0], s.offsets[0] + 10))
    r = track(s, sel, 0, TrackParams(online=True))
    vis = check_labels(s, dense, r)
    np.testing.assert_array_equal(r.rope_status == OBSERVED, vis)


def test_two_traces_claiming_together_keep_the_spacing_between_them():
    """Online, a rope swinging at up to 3 m/s is hidden whole (its bottom half from frame 109 to 160, its
    top half from 122 to 145) but for markers 1 and 8, seen for two frames at 134. Nothing rides, so
    each claim is gated only by its search radius, and trace 7's (lost the longer) passes marker 8's
    point: taken together with trace 1's claim of marker 1, the two would be further apart than the six
    spacings of rope between traces 1 and 7. That claim is dropped and marker 8 goes to trace 8."""
    from test_tracker_fragments import moving_rope_take

    true = moving_rope_take(speed=3.0)
    dense = true.copy()
    dense[109:160, 5:10] = np.nan
    dense[122:145, 0:5] = np.nan
    dense[134:136, [1, 8]] = true[134:136, [1, 8]]
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(online=True))
    check_labels(s, dense, r)
    assert np.all(r.rope_status[134:136, [1, 8]] == OBSERVED)


def test_a_point_goes_to_the_trace_seen_more_recently_that_predicts_it_nearer():
    """Online, a rope swinging at up to 7 m/s loses its end markers 5-9 at frame 40; marker 8 is seen
    once, at 94, and is back for good at 100 (5 at 101, 6 and 9 at 107, 7 at 109). At 100 the rope end
    (trace 9, lost for 60 frames) has the largest search radius, so by distance over radius its claim
    of marker 8's point is the cheaper; trace 8, seen six frames before, has a radius several times
    smaller and predicts the point nearer: the surer trace takes it, and trace 9 its own marker later."""
    from test_tracker_fragments import moving_rope_take

    true = moving_rope_take(speed=7.0)
    dense = true.copy()
    for j, back in ((5, 101), (6, 107), (7, 109), (8, 100), (9, 107)):
        dense[40:back, j] = np.nan
    dense[94, 8] = true[94, 8]
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(online=True))
    vis = check_labels(s, dense, r)
    np.testing.assert_array_equal(r.rope_status == OBSERVED, vis)


# --- the online rules no take of this file shows ------------------------------------------------------
# Five rules of the online matching (a free neighbour's marker, a neighbour's fresh prediction, a waiting
# trace between riding or claiming neighbours, a long-lost trace pulled between its neighbours): with any
# one of them off, none of 2,100 hand-made takes of this file's fixtures (occlusions, flickers, swings up
# to 7 m/s) whose labels were all right got a wrong one, nor did the six sample sessions (issue 15, item 5).
# Off, each makes a table worse (random takes or the external sessions, docs/tracker.md "Default online"),
# so each stays; the takes that show it are not ours to copy here, so they are pinned on the step itself:
# a DefaultPass with only the fields that step reads.


def _bare_pass(points, n_traces=10):
    """A DefaultPass with only what its assignment step reads: points (N, 3) m, 0.1 m rest spacing."""
    from types import SimpleNamespace

    from ropemocap_addon.core.tracker.online.tracking import DefaultPass

    pas = DefaultPass.__new__(DefaultPass)
    pas.points = np.asarray(points, dtype=np.float32)
    pas.arc = np.arange(n_traces) * SPACING
    pas.res = SimpleNamespace(stretch=0.1)
    pas.tol = 0.01
    pas.gamma = 0.03
    return pas


def _assign(pas, free, riding, cidx, cost, pred, geom=None):
    """pas._assign on the frame's geometry geom (None: riding neighbours far off, equal radii, so that only
    the steal and pair rules apply) with the free traces' predictions pred (Fr, 3)."""
    from dataclasses import replace

    if geom is None:
        geom = _anchor_geom(free, riding, np.full((len(riding), 3), 100.0))
    return pas._assign(free, riding, cidx, cost, replace(geom, pred=np.asarray(pred, np.float64)[None]))


def _anchor_geom(free, riding, riding_pos, pred=None):
    """The frame's FrameGeometry that _assign reads: each free trace's nearest riding neighbour on each
    side (riding_pos (Rr, 3) at the frame), predictions pred (Fr, 3), search radii of a gap of a few frames."""
    at = np.searchsorted(riding, free)
    has_l, has_r = at > 0, at < len(riding)
    li, ri = np.clip(at - 1, 0, len(riding) - 1), np.clip(at, 0, len(riding) - 1)
    pl, pr = riding_pos[li][None], riding_pos[ri][None]
    pred = np.zeros((len(free), 3)) if pred is None else pred
    return FrameGeometry(pred=np.asarray(pred, dtype=np.float64)[None], radius=np.full((1, len(free)), 0.09),
                         pl=pl, pr=pr, has_l=has_l, has_r=has_r,
                         adj_l=has_l & (riding[li] == free - 1), adj_r=has_r & (riding[ri] == free + 1),
                         dl=np.where(has_l, (free - riding[li]) * SPACING, 1.0),
                         dr=np.where(has_r, (riding[ri] - free) * SPACING, 1.0), lk=np.zeros(len(free), np.int64))


def test_a_trace_does_not_take_its_free_neighbours_marker():
    """Traces 4 and 5 free; the one point back sits on trace 5's prediction (5 mm) and 0.1 m from trace
    4's; trace 5's gates refuse it (say its radius is still small), trace 4's pass it. Taking it would
    put marker 5 on trace 4 -- then marker 4 on trace 3 ... an identity shift along the rope."""
    pas = _bare_pass([[0.105, 0.0, 0.0]])
    pred = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    got = _assign(pas, np.array([4, 5]), np.array([3, 6]), np.array([0]), np.array([[0.3], [np.inf]]), pred)
    np.testing.assert_array_equal(got, [-1, -1])
    # the same point nearer trace 4's own prediction: taken
    pas = _bare_pass([[0.02, 0.0, 0.0]])
    got = _assign(pas, np.array([4, 5]), np.array([3, 6]), np.array([0]), np.array([[0.3], [np.inf]]), pred)
    np.testing.assert_array_equal(got, [0, -1])


def test_a_trace_does_not_take_the_marker_its_neighbour_predicts_to_serve_both():
    """A hanging rope's tip (hook pick-up): traces 8 and 9 free. The tip's point back sits 5 mm from trace
    9's prediction and 60 mm from trace 8's; marker 8's point is 22 mm from trace 9's prediction and out of
    trace 8's gates. Serving both traces would swap them (8 <- the tip, 9 <- marker 8): trace 9, seen at
    the frame before, takes its own point and trace 8 waits. When trace 9 was missing a while, or its
    prediction is not on the point (further than γ), which is which is not known that well, and both
    are served."""
    free, riding = np.array([8, 9]), np.array([7])
    geom = _anchor_geom(free, riding, np.array([[0.7, 0.0, 0.0]]))
    geom.radius = np.array([[0.09, 0.03]])  # trace 9 seen at the frame before: its radius is γ
    pas = _bare_pass([[0.905, 0.0, 0.0], [0.9, 0.022, 0.0]])
    pred = np.array([[0.86, -0.04, 0.0], [0.9, 0.0, 0.0]])
    cost = np.array([[1.0, np.inf], [0.3, 0.5]])
    got = _assign(pas, free, riding, np.arange(2), cost, pred, geom)
    np.testing.assert_array_equal(got, [-1, 0])
    # trace 9 missing for a while: a prediction that lands on a point may do so by chance
    geom.radius = np.array([[0.09, 0.06]])
    got = _assign(pas, free, riding, np.arange(2), cost, pred, geom)
    np.testing.assert_array_equal(got, [0, 1])
    geom.radius = np.array([[0.09, 0.03]])
    pas = _bare_pass([[0.97, 0.0, 0.0], [0.9, 0.022, 0.0]])  # the tip's point 70 mm from trace 9's prediction
    pred = np.array([[0.97, -0.2, 0.0], [0.9, 0.0, 0.0]])
    got = _assign(pas, free, riding, np.arange(2), cost, pred, geom)
    np.testing.assert_array_equal(got, [0, 1])


def test_a_point_between_the_riding_neighbours_of_a_waiting_trace_is_left_to_it():
    """Trace 6 free (markers 5 and 7 ride, 0.1 m either side), its gates refusing the point that comes
    back between them (a flickering marker leaves it no velocity to predict by); trace 0, lost a while
    with a larger radius, would take it. That point is marker 6: it is left alone. Trace 0 takes it
    when its radius is the smaller, or when the point is out of reach of marker 7."""
    free, riding = np.array([0, 6]), np.array([5, 7])

    def geom(radius_0):
        return FrameGeometry(has_l=np.array([False, True]), has_r=np.array([True, True]),
                             adj_l=np.array([False, True]), adj_r=np.array([False, True]),
                             dl=np.array([1.0, SPACING]), dr=np.array([0.5, SPACING]),
                             pl=np.array([[[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]]]),
                             pr=np.array([[[0.5, 0.0, 0.0], [0.7, 0.0, 0.0]]]),
                             radius=np.array([[radius_0, 0.25]]), pred=np.zeros((1, 2, 3)), lk=np.zeros(2, np.int64))

    cost = np.array([[0.4], [np.inf]])
    pred = np.array([[0.6, 0.2, 0.0], [0.6, -0.1, 0.0]])
    pas = _bare_pass([[0.6, 0.03, 0.0]])
    np.testing.assert_array_equal(_assign(pas, free, riding, np.array([0]), cost, pred, geom(0.5)), [-1, -1])
    np.testing.assert_array_equal(_assign(pas, free, riding, np.array([0]), cost, pred, geom(0.2)), [0, -1])
    pas = _bare_pass([[0.55, 0.1, 0.0]])  # 0.18 m from marker 7: beyond its reach
    np.testing.assert_array_equal(_assign(pas, free, riding, np.array([0]), cost, pred, geom(0.5)), [0, -1])


def test_a_neighbour_claiming_in_the_same_frame_counts_as_riding_for_the_waiting_trace():
    """As above, but marker 7 comes back in the same frame (trace 7 claims it) instead of riding: the
    point between marker 5 and trace 7's new point is still left to trace 6."""
    free, riding = np.array([0, 6, 7]), np.array([5])
    geom = FrameGeometry(has_l=np.array([False, True, True]), has_r=np.array([True, False, False]),
                         adj_l=np.array([False, True, False]), adj_r=np.array([False, False, False]),
                         dl=np.array([1.0, SPACING, 2 * SPACING]), dr=np.array([0.5, 1.0, 1.0]),
                         pl=np.array([[[0.5, 0.0, 0.0]] * 3]), pr=np.array([[[0.5, 0.0, 0.0]] * 3]),
                         radius=np.array([[0.5, 0.25, 0.1]]), pred=np.zeros((1, 3, 3)), lk=np.zeros(3, np.int64))
    pas = _bare_pass([[0.6, 0.03, 0.0], [0.7, 0.0, 0.0]])
    cost = np.array([[0.4, np.inf], [np.inf, np.inf], [np.inf, 0.1]])
    pred = np.array([[0.6, 0.2, 0.0], [0.6, -0.1, 0.0], [0.7, 0.01, 0.0]])
    np.testing.assert_array_equal(_assign(pas, free, riding, np.arange(2), cost, pred, geom), [-1, -1, 1])


def test_a_long_lost_trace_is_predicted_beside_its_neighbours():
    """Trace 1 last seen at frame 2, when its neighbours 0 and 2 were themselves invented 0.8 m off where
    they really were. Carried by their displacement since then, trace 1's prediction at frame 39 is 0.8 m
    from its marker, beyond any search radius: it would never be found again. Pulled within reach of
    the neighbours riding now, it lies within a spacing of the marker."""
    from types import SimpleNamespace

    from ropemocap_addon.core.tracker.online.tracking import DefaultPass
    from ropemocap_addon.core.tracker.state import RopeArrays

    n_frames = 40
    arrays = RopeArrays(n_frames, 3, 1)
    arrays.pos[2] = [[0.0, 0.8, 0.0], [0.1, 0.0, 0.0], [0.2, 0.8, 0.0]]  # the neighbours' estimates, 0.8 m up
    arrays.status[2] = [INVENTED, OBSERVED, INVENTED]
    pas = DefaultPass.__new__(DefaultPass)
    pas.a, pas.n_frames = arrays, n_frames
    pas.arc = np.arange(3) * SPACING
    pas.last_obs = np.array([39, 2, 39])
    pas.pull_back_frames = 12  # 0.1 s at 120 Hz: trace 1 has been missing 37 frames
    pas.res = SimpleNamespace(stretch=0.1, gamma_growth=0.5)
    pas.gamma, pas.gamma_max, pas.tol = 0.03, 0.5, 0.01
    riding_now = np.array([[[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]])  # (1 frame, 2 riding, 3)
    geom = pas._predict_rows(np.array([39]), np.array([1]), np.array([0, 2]), riding_now)
    pred = geom.pred[0, 0]
    reach = SPACING * 1.1 + 1e-9
    assert np.linalg.norm(pred - riding_now[0, 0]) <= reach
    assert np.linalg.norm(pred - riding_now[0, 1]) <= reach
    marker = np.array([0.1, 0.0, 0.0])
    assert np.linalg.norm(pred - marker) < SPACING < geom.radius[0, 0]

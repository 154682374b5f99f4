"""The tracker against the physical sample generator's ground truth (core.synth)."""

import numpy as np
import pytest

synth = pytest.importorskip("ropemocap_addon.core.synth")

pytestmark = pytest.mark.slow  # two 5 s physical simulations (about 1 s CPU each) and six tracker runs

from ropemocap_addon.core.bench.track_bench import rope_label_masks  # noqa: E402
from ropemocap_addon.core.tracker import RopeSelection, TrackParams, track  # noqa: E402


def score(session, truth, result):
    """(observed samples on the right trace, recall of visible rope samples, mean invented error mm).

    When both rope ends are at the same height at the idle frame (a jump rope held by two hands),
    which end is trace 0 is a tie; the result is then scored in its better orientation.
    """
    f, r = result.rope_status.shape
    obs = result.rope_status == 0
    pi = np.maximum(result.rope_point_index, 0)
    rope_pts = truth.point_kind == 0
    visible = np.zeros((f, r), dtype=bool)
    visible[session.point_frame_index[rope_pts], truth.point_marker[rope_pts]] = True
    k0 = session.frame_index(truth.idle_frame)
    up = session.up_index
    tie = abs(truth.rope[k0, 0, up] - truth.rope[k0, -1, up]) * session.metres_per_unit < 0.01
    best = None
    for marker_of_trace in ([np.arange(r)] + ([np.arange(r)[::-1]] if tie else [])):
        right = obs & (truth.point_kind[pi] == 0) & (truth.point_marker[pi] == marker_of_trace[None])
        err = np.linalg.norm(result.rope - truth.rope[:, marker_of_trace], axis=2) * session.metres_per_unit * 1e3
        s = (right.sum() / max(1, obs.sum()), right.sum() / visible.sum(), float(err[~obs].mean()) if (~obs).any()
             else 0.0)
        best = s if best is None or s[0] > best[0] else best
    return best


@pytest.fixture(scope="module")
def jump_rope():
    return synth.generate("jump_rope", seed=0, seconds=5.0)


def test_jump_rope_default_labels_the_rope(jump_rope):
    session, truth = jump_rope
    r = track(session, RopeSelection(kind="ids", names=truth.rope_names_at_idle), truth.idle_frame)
    right, recall, inv_err = score(session, truth, r)
    assert r.n_traces == len(truth.rope_names_at_idle)
    assert right >= 0.99
    assert recall >= 0.97
    assert inv_err < 100.0  # mm, over a spinning rope's gaps
    np.testing.assert_allclose(r.rest_spacing * session.metres_per_unit, truth.rest_spacing_m, rtol=0.05)


def test_default_beats_the_thesis_method(jump_rope):
    session, truth = jump_rope
    sel = RopeSelection(kind="ids", names=truth.rope_names_at_idle)
    default = score(session, truth, track(session, sel, truth.idle_frame))
    thesis = score(session, truth, track(session, sel, truth.idle_frame, TrackParams(method="thesis")))
    assert default[0] > thesis[0] and default[1] > thesis[1]


def test_hook_pickup_online_and_offline():
    session, truth = synth.generate("hook_pickup", seed=0, seconds=5.0)
    sel = RopeSelection(kind="ids", names=truth.rope_names_at_idle)
    off = score(session, truth, track(session, sel, truth.idle_frame))
    on = score(session, truth, track(session, sel, truth.idle_frame, TrackParams(online=True)))
    assert off[0] >= 0.995 and off[1] >= 0.99
    assert on[0] >= 0.99
    assert off[2] < 60.0
    # the take's rope points not taken by the rope are linked into few character trajectories
    r = track(session, sel, truth.idle_frame)
    body = truth.point_kind == 1
    assert np.all(r.point_trace[body] < 0)
    n_tracks = r.point_track.max() + 1
    assert n_tracks <= 2 * truth.character.shape[1]


# --- the physical scenarios' hard moments (scored with the tracker's own trace order, no tie leeway) ----


def labelling(session, truth, result):
    """Per trace j = true rope marker j: (observed samples on the right trace, recall of visible rope
    samples, share of taken points that are not rope, longest run of frames a marker is seen but its
    trace invented)."""
    obs, right, visible = rope_label_masks(session, truth, result)
    r = obs.shape[1]
    rope_pts = truth.point_kind == 0
    taken = result.point_trace >= 0
    false_rope = np.count_nonzero(taken & ~rope_pts) / max(1, np.count_nonzero(taken))
    longest = 0
    for j in range(r):
        run = 0
        for missed in (visible[:, j] & ~obs[:, j]).tolist():
            run = run + 1 if missed else 0
            longest = max(longest, run)
    return right.sum() / max(1, obs.sum()), right.sum() / visible.sum(), false_rope, longest


def _track_scenario(name, seed, seconds):
    session, truth = synth.generate(name, seed=seed, seconds=seconds)
    result = track(session, RopeSelection(kind="ids", names=truth.rope_names_at_idle), truth.idle_frame)
    assert result.n_traces == len(truth.rope_names_at_idle)
    return labelling(session, truth, result)


def test_ribbon_swing_hand_beside_the_rope_end_is_not_rope():
    # The sample session: the hand's markers reappear with the rope end after each occlusion at the
    # handle; before the end swap / revert fixes 2.6 ‰ of the rope's points were hand markers and the
    # end stayed invented for 139 frames while seen.
    right, recall, false_rope, longest = _track_scenario("ribbon_swing", 0, 14.0)
    assert right >= 0.999
    assert recall >= 0.998
    assert false_rope <= 0.002
    assert longest <= 15


def test_whip_end_rides_no_hand():
    # seed 2: the whip's end took a hand marker for 200 frames (false rope 0.31 %) before the fixes
    right, recall, false_rope, longest = _track_scenario("whip", 2, 12.0)
    assert right >= 0.998
    assert recall >= 0.995
    assert false_rope <= 0.002
    assert longest <= 15


def test_jump_rope_trace_reacquired_after_a_ghost():
    # seed 1: a trace took a ghost next to its marker; its true fragment, seen together with the
    # ghost, was then gated out for the rest of the take (a 1081-frame gap while seen, recall 0.91)
    right, recall, false_rope, longest = _track_scenario("jump_rope", 1, 12.0)
    assert right >= 0.999
    assert recall >= 0.995
    assert false_rope <= 0.002
    assert longest <= 30


def test_equally_high_ends_trace_zero_rule():
    # jump rope at idle: both handles at one height; trace 0 must be the end with the larger X (the
    # documented tie rule), which is also the generator's marker 0 here
    session, truth = synth.generate("jump_rope", seed=0, seconds=2.0)
    k0 = session.frame_index(truth.idle_frame)
    assert abs(truth.rope[k0, 0, 1] - truth.rope[k0, -1, 1]) * session.metres_per_unit < 0.02
    assert truth.rope[k0, 0, 0] > truth.rope[k0, -1, 0]
    result = track(session, RopeSelection(kind="ids", names=truth.rope_names_at_idle), truth.idle_frame)
    err0 = np.linalg.norm(result.rope[k0, 0] - truth.rope[k0, 0]) * session.metres_per_unit
    assert err0 < 0.01

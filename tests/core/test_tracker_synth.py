"""The tracker against the physical sample generator's ground truth (core.synth)."""

import numpy as np
import pytest

synth = pytest.importorskip("ropemocap_addon.core.synth")

pytestmark = pytest.mark.slow  # two 5 s physical simulations (about 1 s CPU each) and six tracker runs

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

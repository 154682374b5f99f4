"""core.linking: un-labelled points joined frame to frame into short trajectories (hand-made cases)."""

from __future__ import annotations

import numpy as np

from ropemocap_addon.core.linking import link_points, with_linked_fragments
from ropemocap_addon.core.session import Session


def session_of(frames, fps=100.0, **kw):
    return Session.from_frames([np.asarray(f, dtype=float) for f in frames], fps=fps, units="m", up_axis="Z", **kw)


def trajectories(session, ids):
    """{id: [(frame index, point)]}."""
    out = {}
    for k in range(session.n_frames):
        lo, hi = session.offsets[k], session.offsets[k + 1]
        for i in range(lo, hi):
            out.setdefault(int(ids[i]), []).append((k, session.points[i].tolist()))
    return out


def test_still_points_in_shuffled_order_keep_their_ids():
    a, b = [0.0, 0.0, 1.0], [1.0, 0.0, 1.0]
    s = session_of([[a, b], [b, a], [a, b], [b, a]])
    traj = trajectories(s, link_points(s))
    assert len(traj) == 2
    for samples in traj.values():
        assert len({tuple(p) for _k, p in samples}) == 1  # each trajectory is one point, all four frames


def test_crossing_markers_are_not_swapped():
    # two markers on parallel lines 4 mm apart, moving 10 mm a frame towards and past each other
    frames = [[[0.01 * k, 0.0, 0.0], [1.0 - 0.01 * k, 0.004, 0.0]] for k in range(100)]
    s = session_of(frames)
    traj = trajectories(s, link_points(s))
    assert len(traj) == 2
    for samples in traj.values():
        ys = {round(p[1], 6) for _k, p in samples}
        assert len(ys) == 1 and len(samples) == 100  # never jumps to the other line


def test_jump_and_gap_start_new_trajectories():
    frames = [[[0, 0, 0]], [[0.001, 0, 0]], [[0.5, 0, 0]], [], [[0.5, 0, 0]]]
    s = session_of(frames)
    ids = link_points(s, max_step=0.05)
    assert ids.tolist() == [0, 0, 1, 2]  # a 0.5 m jump breaks; an empty frame breaks too


def test_mixed_session_keeps_names_and_adds_new_ones():
    frames = [[[0, 0, 0], [1, 1, 1]], [[0, 0, 0.001], [1, 1, 1.001]]]
    names = [["Track 1", None], ["Track 1", None]]
    s = session_of(frames, names=names)
    linked = with_linked_fragments(s)
    assert linked.fragment_names[0] == "Track 1"
    assert linked.fragment_names[1] == "Track 1'"  # "Track 1" taken: a new, distinct name
    assert linked.fragment_ids.tolist() == [0, 1, 0, 1]
    assert with_linked_fragments(linked) is linked  # already fully labelled: unchanged

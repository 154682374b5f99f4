"""The default offline method (fragments labelled the surest first) and the init that keeps every selected
marker, on hand-made takes whose right answer is known (the fixture of test_tracker_default)."""

import numpy as np
import pytest
from test_tracker_default import SPACING, check_labels, rope_names, rope_take, session_of

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker import RopeSelection, TrackParams, track
from ropemocap_addon.core.tracker.api import OBSERVED
from ropemocap_addon.core.tracker.offline.fragment_labelling import FragmentLabeller
from ropemocap_addon.core.tracker.params import resolve
from ropemocap_addon.core.tracker.tracklets import build


def moving_rope_take(n_frames=240, n_rope=10, fps=120.0, speed=1.5):
    """(F, R + 12, 3) a rope swinging from frame 0 on (no still stretch): its markers move at up to
    `speed` m/s around a pivot above trace 0; character points 1.5 m away."""
    t = np.arange(n_frames) / fps
    s = np.arange(n_rope) * SPACING
    length = s[-1]
    omega = speed / max(length, 1e-9)
    amp = 0.6  # radians
    ang = amp * np.sin(omega / amp * t)  # a pendulum-like swing, fastest at the bottom
    rope = np.zeros((n_frames, n_rope, 3))
    rope[:, :, 0] = np.sin(ang)[:, None] * s[None]
    rope[:, :, 1] = 2.0 - np.cos(ang)[:, None] * s[None]
    rng = np.random.default_rng(1)
    char = np.broadcast_to(np.array([1.5, 1.0, 0.0]) + rng.normal(0, 0.25, (12, 3)), (n_frames, 12, 3))
    return np.concatenate([rope, char], axis=1)


@pytest.mark.parametrize("online", [False, True])
def test_a_marker_hidden_in_most_of_the_init_window_is_kept(online):
    """Marker 6 is seen at the init frame and then hidden for 0.2 s (most of the 30-frame init window): the
    thesis's init would drop it; here it stays a trace, invented while hidden and observed once it is back."""
    dense = rope_take()
    dense[1:25, 6] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(online=online))
    assert r.n_traces == 10
    check_labels(s, dense, r)
    assert np.all(r.rope_status[30:, 6] == OBSERVED)
    thesis = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(method="thesis"))
    assert thesis.n_traces == 9  # the thesis's init, kept as written, drops it


def test_a_rope_already_moving_at_the_init_frame_keeps_every_marker_in_its_order():
    """Init at frame 60 of a rope swinging at up to 1.5 m/s: every selected marker is a trace, in rope
    order from the pivot down, each on its own marker for the whole take."""
    dense = moving_rope_take()
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 60)
    assert r.n_traces == 10
    check_labels(s, dense, r)
    assert np.mean(r.rope_status == OBSERVED) > 0.99


def test_a_hanging_rope_with_a_marker_missing_around_init_is_not_reordered():
    """A straight, still rope whose marker 4 is hidden in the frames after the init frame: the order is the
    chain's at the init frame, and nothing later 'corrects' it."""
    dense = rope_take(turn_hz=0.0)
    dense[1:40, 4] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    np.testing.assert_allclose(r.rest_spacing, SPACING, rtol=0.06)
    check_labels(s, dense, r)


def test_a_motionless_body_marker_beside_a_swinging_rope_is_not_taken():
    """While marker 8 is hidden for 60 frames, a still body marker sits where marker 8 was when it
    vanished, and the rope swings away from it: the rope's prediction of trace 8 (between 7 and 9, which
    move on) leaves it, so it never becomes rope; marker 8 is taken again when it is back."""
    dense = moving_rope_take()
    k = 100
    body = np.full((dense.shape[0], 1, 3), np.nan)
    body[k:k + 60, 0] = dense[k, 8]
    dense = np.concatenate([dense, body], axis=1)
    dense[k:k + 60, 8] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 60)
    col = np.broadcast_to(np.arange(dense.shape[1]), dense.shape[:2])[np.all(np.isfinite(dense), axis=2)]
    assert not np.any(r.point_trace[col == dense.shape[1] - 1] >= 0)
    check_labels(s, dense, r)
    assert np.all(r.rope_status[k + 60:, 8] == OBSERVED)


def test_a_ghost_inside_a_gap_off_the_rope_is_not_taken():
    """A 10-frame reflection 12 cm from hidden marker 5, off the rope's line: out of the ellipsoid the rope
    allows between markers 4 and 6, so not rope."""
    dense = rope_take(turn_hz=1.0)
    ghost = np.full((dense.shape[0], 1, 3), np.nan)
    dense[100:110, 5] = np.nan
    ghost[100:110, 0] = rope_take(turn_hz=1.0)[100:110, 5] + np.array([0.0, 0.0, 0.12])
    dense = np.concatenate([dense, ghost], axis=1)
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    col = np.broadcast_to(np.arange(dense.shape[1]), dense.shape[:2])[np.all(np.isfinite(dense), axis=2)]
    assert not np.any(r.point_trace[col == dense.shape[1] - 1] >= 0)
    check_labels(s, dense, r)


def _labeller(dense, init_frame=0):
    s = session_of(dense)
    res = resolve(TrackParams(), s.fps, s.metres_per_unit, s.n_frames - init_frame)
    tl = build(s, res.units(res.jump_m))
    o = int(s.offsets[init_frame])
    init_points = o + np.arange(10)
    return s, tl, FragmentLabeller(s.points, s.offsets, tl, init_points, np.full(9, SPACING), res)


def test_a_fragment_cheaper_than_the_one_in_its_way_takes_its_place():
    """Trace 3's gap (frames 60-79) is first given, by hand, to a fragment of a point 6 cm off the rope; the
    true marker's fragment over those frames fits the rope's prediction far better and takes its place,
    and the displaced one is never rope again."""
    true = rope_take(turn_hz=1.0)
    dense = true.copy()
    dense[60:80, 3] = np.nan
    impostor = np.full((true.shape[0], 2, 3), np.nan)
    impostor[60:80, 0] = true[60:80, 3] + np.array([0.0, 0.0, 0.06])
    impostor[60:80, 1] = true[60:80, 3]  # marker 3 itself, as a fragment of its own
    dense = np.concatenate([dense, impostor], axis=1)
    s, tl, lab = _labeller(dense)
    frame_of = np.repeat(np.arange(s.n_frames), np.diff(s.offsets))
    col = np.broadcast_to(np.arange(dense.shape[1]), dense.shape[:2])[np.all(np.isfinite(dense), axis=2)]
    fake = int(tl.point_tracklet[np.flatnonzero((col == 22) & (frame_of == 60))[0]])
    real = int(tl.point_tracklet[np.flatnonzero((col == 23) & (frame_of == 60))[0]])
    seeds = lab.seed_selection()
    lab.take(fake, 3)  # the wrong one first
    for j, t in enumerate(seeds.tolist()):
        lab.propose(t, j)
    lab.propose(fake, 3)
    lab.run_queue()
    assert lab.label[real] == 3
    assert lab.label[fake] == -1


def test_the_offline_labelling_reports_progress_and_can_be_cancelled():
    """The labelling reports its share of the rope stage (0 .. 0.7) while it runs, and a False from the
    callback there cancels the track (Esc in Blender), as the frame-by-frame passes did."""
    from ropemocap_addon.core.tracker import Cancelled

    dense = rope_take(n_frames=400, turn_hz=1.0)
    for k in range(20, 400, 10):  # a gap every 10 frames: many fragments to label
        dense[k, k % 10] = np.nan
    s = session_of(dense)
    seen = []

    def progress(fraction):
        seen.append(fraction)
        return not (0.0 < fraction < 0.7)

    with pytest.raises(Cancelled):
        track(s, RopeSelection(kind="ids", names=rope_names()), 0, progress=progress)
    assert 0.0 < seen[-1] < 0.7


def folded_rope_take(n_frames=240, fps=120.0):
    """(F, 9 + 4, 3) a rope of 9 markers folded at marker 4 at first (its two arms 10° apart, so markers of
    the two arms are closer than neighbours), unfolding from 0.25 s to 1.25 s until it is straight; four
    still character points 1.5 m away. Marker 0 is the higher end."""
    t = np.arange(n_frames) / fps
    ease = np.clip((t - 0.25) / 1.0, 0.0, 1.0)
    ease = ease * ease * (3.0 - 2.0 * ease)
    a1 = np.radians(20.0)
    a2 = np.radians(30.0 + 170.0 * ease)  # (F,) the second arm's angle from the vertical
    rope = np.zeros((n_frames, 9, 3))
    for i in range(4):
        r = (4 - i) * SPACING
        rope[:, i, 0], rope[:, i, 1] = r * np.sin(a1), r * np.cos(a1)
    for i in range(5, 9):
        r = (i - 4) * SPACING
        rope[:, i, 0], rope[:, i, 1] = r * np.sin(a2), r * np.cos(a2)
    rope[:, :, 1] += 1.0
    char = np.broadcast_to(np.array([1.5, 1.0, 0.0]) + np.arange(4)[:, None] * np.array([0.0, 0.2, 0.0]),
                           (n_frames, 4, 3))
    return np.concatenate([rope, char], axis=1)


def test_a_rope_folded_at_the_init_frame_is_ordered_by_how_its_markers_move():
    """At the init frame the rope is folded in two, so the shortest path through its markers zigzags from
    one arm to the other; marker 2 is hidden just after it, so no frame shows all of them stretched out.
    Neighbours on the rope never get farther apart than their spacing while the arms swing apart: the
    order is read from that, and every trace keeps its own marker with the right spacing."""
    from ropemocap_addon.core.tracker.chain import chain_order

    dense = folded_rope_take()
    at_init = chain_order(dense[0, :9])
    assert not (np.array_equal(at_init, np.arange(9)) or np.array_equal(at_init, np.arange(9)[::-1]))
    dense[1:60, 2] = np.nan
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names(9)), 0)
    assert r.n_traces == 9
    check_labels(s, dense, r, n_rope=9)
    np.testing.assert_allclose(r.rest_spacing, SPACING, rtol=0.06)
    assert any("motion" in n for n in r.notes)


def test_a_rope_hidden_whole_while_it_swings_is_picked_up_again():
    """Every rope marker vanishes for a third of a second mid-swing (the capture gives no IDs, so each
    comes back as a new fragment, farther than its own motion can tell): the rope is picked up again as
    a chain when it is back, each trace on its own marker."""
    dense = moving_rope_take(n_frames=360, speed=1.5)
    dense[150:190, :10] = np.nan
    s = session_of(dense, ids=False)
    r = track(s, RopeSelection(kind="points", point_indices=np.arange(10)), 0)
    check_labels(s, dense, r)
    assert np.mean(r.rope_status[190:] == OBSERVED) > 0.98


def test_the_order_shown_before_tracking_is_the_trackers():
    """selection_order (what the Blender panel lists before Track Rope) reads the folded rope's order from
    its markers' motion, as track() does."""
    from ropemocap_addon.core.tracker.pipeline import selection_order

    dense = folded_rope_take()
    dense[1:60, 2] = np.nan
    s = session_of(dense)
    shuffled = np.array([5, 0, 8, 3, 1, 7, 2, 6, 4])  # the points of frame 0, in the user's pick order
    order = selection_order(s, int(s.offsets[0]) + shuffled, 0)
    np.testing.assert_array_equal(shuffled[order], np.arange(9))


def _labeller_of(session, names):
    """A FragmentLabeller grown from the selection of `names` at frame 0, with the rope's true spacing."""
    res = resolve(TrackParams(), session.fps, session.metres_per_unit, session.n_frames)
    tl = build(session, res.units(res.jump_m))
    init_points = np.array([int(session.offsets[0]) + i for i in range(len(names))])
    lab = FragmentLabeller(session.points, session.offsets, tl, init_points, np.full(len(names) - 1, SPACING), res)
    lab.run()
    return lab, tl


def test_a_fragment_is_its_traces_marker_by_own_motion_only_where_no_other_point_is_as_near():
    """Marker 3 skips frame 98 (its fragment ends at 97, a new one starts at 99): 2 frames on, its own
    velocity puts it within noise + ½·a_max·2² of where it is, and nothing else is that near, so the new
    fragment is trace 3's marker whatever the order says. A ghost beside it at frame 99 takes that away."""
    from ropemocap_addon.core.tracker.offline.order_evidence import own_motion_marker

    dense = rope_take()
    dense[98, 3] = np.nan
    s = session_of(dense)
    lab, tl = _labeller_of(s, rope_names())
    after = int(tl.point_tracklet[int(s.offsets[99]) + 3])
    assert tl.first[after] == 99
    lab.release(after)  # as if the labelling had refused it
    assert own_motion_marker(lab, after, 3)
    assert not own_motion_marker(lab, after, 5)  # trace 5's own motion puts it elsewhere

    ghost = dense.copy()
    ghost[99:, -1] = dense[99:, 3] + np.array([0.01, 0.0, 0.0])  # a character column moved beside marker 3
    s2 = session_of(ghost)
    lab2, tl2 = _labeller_of(s2, rope_names())
    after2 = int(tl2.point_tracklet[int(s2.offsets[99]) + 3])
    if lab2.label[after2] >= 0:
        lab2.release(after2)
    assert not own_motion_marker(lab2, after2, 3)


def test_a_wrong_init_order_is_read_again_from_the_markers_the_labelling_refused():
    """Tuning take 47 of `synth random`: the rope lies in folds at the init frame and the selected fragments
    end before it stretches out, so their chords give a wrong order (9 10 0 1 2 8 7 3 6 4 5). The
    labelling refuses the markers' returns that would show it wrong; the ones each trace's own motion
    vouches for show the rope's chords, the order is read again, and the labelling in the new order
    explains more of the take. Without the re-reading (REORDER_ROUNDS = 0) the order and the tracking are
    worse."""
    from ropemocap_addon.core.bench import accuracy
    from ropemocap_addon.core.bench.generalise_scores import score_take
    from ropemocap_addon.core.synth.random_take import generate_random
    from ropemocap_addon.core.tracker import methods

    session, truth = generate_random(47)

    def run():
        r = accuracy.track_on_truth(session, truth, {"method": "default", "online": False})
        sc = score_take(r, truth.rope, truth.rope_seen, truth.point_kind, truth.point_marker, 0,
                        session.metres_per_unit)
        seeds = r.rope_point_index[truth.idle_index]
        markers = truth.point_marker[seeds]
        true_neighbours = int(np.sum(np.abs(np.diff(markers)) == 1))
        return r, sc.covered / sc.pairs, true_neighbours

    r, cover, neighbours = run()
    old = methods.REORDER_ROUNDS
    methods.REORDER_ROUNDS = 0
    try:
        r0, cover0, neighbours0 = run()
    finally:
        methods.REORDER_ROUNDS = old
    assert any("read again" in n for n in r.notes)
    assert not any("read again" in n for n in r0.notes)
    assert neighbours > neighbours0
    assert cover > cover0 + 0.1


def test_a_rope_in_its_right_order_is_not_read_again():
    """A turning rope whose selection's chords already give the order: nothing refused says otherwise."""
    dense = rope_take()
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    check_labels(s, dense, r)
    assert not any("read again" in n for n in r.notes)


def _folded_take(share=None, hidden_s=(0.375, 0.4), fps=120.0):
    """rope_take (2 s) with marker 5 folded back onto marker 4 through the init window (1 cm beside it, or at
    `share` of the way from 4 to its place), pulled out to its place over 0.33-0.5 s, and hidden over
    `hidden_s` (a new fragment after): the fragments the init reads show 4-5 no longer than it is then."""
    n = int(round(2 * fps))
    dense = rope_take(n_frames=n, fps=fps)
    if share is None:
        folded = dense[:, 4] + np.array([0.01, 0.0, 0.0])
    else:
        folded = dense[:, 4] + share * (dense[:, 5] - dense[:, 4])
    w = np.clip((np.arange(n) / fps - 0.33) / 0.17, 0.0, 1.0)[:, None]
    dense[:, 5] = (1.0 - w) * folded + w * dense[:, 5]
    dense[int(round(hidden_s[0] * fps)):int(round(hidden_s[1] * fps)), 5] = np.nan
    return dense


@pytest.mark.parametrize("online", [False, True])
def test_a_spacing_seen_only_bent_at_init_does_not_lose_the_marker(online):
    """No taping puts two markers closer than SURELY_BENT of the spacing: the 4-5 chord the init saw is a
    bend, the median spacing stands for it, and marker 5 is followed once the rope pulls out."""
    dense = _folded_take()
    s = session_of(dense)
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0, TrackParams(online=online))
    check_labels(s, dense, r)
    assert any("seen only bent" in n for n in r.notes)
    assert np.mean(r.rope_status[60:, 5] == OBSERVED) > 0.95
    assert r.rest_spacing[4] == pytest.approx(SPACING, rel=0.1)


def test_a_spacing_the_refused_markers_show_longer_is_read_again():
    """Marker 5 at 70 % of its spacing from marker 4 through the init window (a bend the taping could not
    tell), then pulled out; hidden one frame, so its next fragment is its trace's by its own motion. That
    fragment breaks the 4-5 reach the init chord gives and is refused; its chords show the spacing longer,
    the take is labelled again with it, and marker 5 is followed."""
    dense = _folded_take(share=0.7, hidden_s=(0.375, 0.38), fps=240.0)  # one frame hidden, at 240 Hz
    s = Session.from_dense(dense, names=[f"m{i}" for i in range(dense.shape[1])], fps=240.0, units="m",
                           up_axis="Y")
    r = track(s, RopeSelection(kind="ids", names=rope_names()), 0)
    check_labels(s, dense, r)
    assert not any("seen only bent" in n for n in r.notes)
    assert any("rest spacing read again" in n for n in r.notes)
    assert np.mean(r.rope_status[60:, 5] == OBSERVED) > 0.95
    assert r.rest_spacing[4] == pytest.approx(SPACING, rel=0.1)

"""The rigid fill of a rope end from the hand that holds it, and its use in gap repair."""

import numpy as np

from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED
from ropemocap_addon.core.tracker.offline import gap_repair as gr
from ropemocap_addon.core.tracker.offline import hand_fill
from ropemocap_addon.core.tracker.offline.hand_fill import CharacterPoints
from ropemocap_addon.core.tracker.state import RopeArrays

FPS = 120.0
#: a hand's markers (wrist A, wrist B, finger) in the hand's frame, mm; the rope end 5 cm beyond
HAND = np.array([[0.0, 0.0, 30.0], [0.0, 0.0, -30.0], [35.0, -80.0, 0.0]])
GRIP = np.array([-5.0, -130.0, 10.0])


def _rotation(angle, axis):
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    out = np.tile(np.eye(3), (len(angle), 1, 1))
    out[:, i, i], out[:, i, j], out[:, j, i], out[:, j, j] = c, -s, s, c
    return out


def _turning_hand(f=600):
    """(F, 3, 3) hand markers and (F, 3) the rope end it holds: the hand circles and turns (a
    skipping rope's handle), so the end does not move with any one marker's translation."""
    t = np.arange(f) / FPS
    rot = _rotation(2 * np.pi * 1.2 * t, 2) @ _rotation(0.6 * np.sin(2 * np.pi * 0.5 * t), 0)
    centre = np.stack((300 * np.cos(2 * np.pi * 1.2 * t), 1200 + 300 * np.sin(2 * np.pi * 1.2 * t),
                       50 * t), axis=1)
    markers = centre[:, None] + np.einsum("fij,mj->fmi", rot, HAND)
    end = centre + np.einsum("fij,j->fi", rot, GRIP)
    return markers, end


def _session_points(frames_of_points):
    """A list (per frame) of (points (n, 3), track ids (n,)) -> CharacterPoints (reach 350 mm)."""
    pts = np.concatenate([p for p, _ in frames_of_points]).astype(np.float32)
    ids = np.concatenate([i for _, i in frames_of_points]).astype(np.int32)
    offsets = np.concatenate(([0], np.cumsum([len(i) for _, i in frames_of_points]))).astype(np.int64)
    return CharacterPoints(pts, offsets, ids, 350.0)


def _gap(j, a, b):
    kk = np.arange(a + 1, b)
    return kk, np.full(len(kk), j), np.full(len(kk), a), np.full(len(kk), b)


def test_a_rope_end_in_a_turning_hand_is_carried_exactly_where_one_marker_would_lose_it():
    markers, end = _turning_hand()
    f = len(end)
    # the rope: its end held, a second marker somewhere (unused here); character ids 0, 1, 2
    pos = np.stack((end, end + [0.0, -150.0, 0.0]), axis=1)
    character = _session_points([(markers[k], np.arange(3)) for k in range(f)])
    kk, jj, a, b = _gap(0, 200, 251)
    est = hand_fill.fill(pos, kk, jj, a, b, character)
    np.testing.assert_allclose(est, end[kk], atol=1e-3)
    # pattern fill from the nearest marker alone (translation only) is far off
    w = ((kk - a) / (b - a))[:, None]
    one = markers[kk, 2] + (1 - w) * (end[a] - markers[a, 2]) + w * (end[b] - markers[b, 2])
    assert np.linalg.norm(one - end[kk], axis=1).mean() > 30.0


def test_the_rigid_triangle_is_chosen_among_markers_that_are_not_on_the_hand():
    markers, end = _turning_hand()
    f = len(end)
    rng = np.random.default_rng(3)
    # two forearm-like markers near the hand that wobble on their own, nearer the rope end than the hand
    wobble = end[:, None] + np.array([[40.0, 0.0, 0.0], [0.0, 40.0, 0.0]])[None] + rng.normal(0, 15.0, (f, 2, 3))
    frames = [(np.concatenate((wobble[k], markers[k])), np.array([7, 8, 0, 1, 2])) for k in range(f)]
    pos = np.stack((end, end + [0.0, -150.0, 0.0]), axis=1)
    kk, jj, a, b = _gap(0, 300, 341)
    est = hand_fill.fill(pos, kk, jj, a, b, _session_points(frames))
    np.testing.assert_allclose(est, end[kk], atol=1e-3)


def test_no_hand_within_reach_or_none_that_is_rigid_gives_no_estimate():
    markers, end = _turning_hand()
    f = len(end)
    pos = np.stack((end, end + [0.0, -150.0, 0.0]), axis=1)
    kk, jj, a, b = _gap(0, 200, 251)
    far = _session_points([(markers[k] + [0.0, 0.0, 2000.0], np.arange(3)) for k in range(f)])
    assert np.isnan(hand_fill.fill(pos, kk, jj, a, b, far)).all()
    rng = np.random.default_rng(0)
    loose = end[:, None] + rng.normal(0, 60.0, (f, 3, 3))  # three markers near the end, not a rigid body
    assert np.isnan(hand_fill.fill(pos, kk, jj, a, b, _session_points([(loose[k], np.arange(3))
                                                                        for k in range(f)]))).all()
    # a hand seen at a and b but lost for a frame inside the gap: not used
    gapped = [(markers[k], np.arange(3)) if k != 220 else (markers[k][:2], np.arange(2)) for k in range(f)]
    assert np.isnan(hand_fill.fill(pos, kk, jj, a, b, _session_points(gapped))).all()


def test_gap_repair_fills_a_held_rope_end_from_the_hand_and_only_the_ends_get_the_hand():
    markers, end = _turning_hand(f=1800)
    f, r = len(end), 6
    # the rest of the rope follows the held end 4 frames later per marker (a wave running down it;
    # the physics does not matter here), so no marker moves as the end does
    pos = np.stack([np.roll(end, 4 * i, axis=0) + [0.0, -150.0 * i, 0.0] for i in range(r)], axis=1)
    pos = pos.astype(np.float32)
    rest = np.full(r - 1, 1000.0)  # slack: the rest-spacing projection never moves a sample here
    character = _session_points([(markers[k], np.arange(3)) for k in range(f)])
    missing = np.zeros((f, r), bool)
    for start in range(300, 1500, 200):
        missing[start:start + 40, 0] = True  # the held end, hidden for 40 frames at a time
        missing[start + 100:start + 140, 3] = True

    def repaired(with_hand):
        arr = RopeArrays(f, r, 1)
        arr.pos[:] = pos
        arr.status[:] = np.where(missing, INVENTED, OBSERVED)
        arr.pos[missing] = 0.0
        weights = gr.repair_gaps(arr, rest, character=character if with_hand else None)
        return np.linalg.norm(arr.pos[missing[:, 0], 0] - end[missing[:, 0]], axis=1), weights

    err_hand, weights = repaired(True)
    err_without, weights_without = repaired(False)
    assert err_hand.max() < 1.0
    assert err_without.mean() > 10 * max(err_hand.mean(), 0.1)
    n_buckets = len(gr.BUCKET_EDGES) + 1
    bucket = gr.bucket_of(np.array([40]))[0]
    assert weights[0 * n_buckets + bucket, gr.HAND] > 0.5
    assert weights[3 * n_buckets + bucket, gr.HAND] == 0.0  # not a rope end: never run there
    assert (weights_without[:, gr.HAND] == 0).all()


def test_the_first_pass_of_a_hidden_end_block_comes_from_the_hand():
    markers, end = _turning_hand()
    f, r = len(end), 5
    pos = np.stack([end + [0.0, -150.0 * i, 0.0] for i in range(r)], axis=1)
    character = _session_points([(markers[k], np.arange(3)) for k in range(f)])
    kk, jj, a, b = _gap(0, 200, 241)
    est = pos.copy()
    est[kk, 0] = 0.0
    gr.held_end_first_pass(est, kk, jj, a, b, character)
    np.testing.assert_allclose(est[kk, 0], end[kk], atol=1e-3)
    short = _gap(0, 200, 200 + gr.HAND_MIN_MISSING)  # too short: left to the cubic fillers
    est[short[0], 0] = 0.0
    gr.held_end_first_pass(est, *short, character)
    assert (est[short[0], 0] == 0.0).all()
    gr.held_end_first_pass(est, kk, jj, a, b, None)  # no character: nothing to do


def test_gaps_of_many_lengths_give_the_same_estimates_in_small_batches(monkeypatch):
    markers, end = _turning_hand(f=1500)
    pos = np.stack((end, end + [0.0, -150.0, 0.0]), axis=1)
    character = _session_points([(markers[k], np.arange(3)) for k in range(len(end))])
    rng = np.random.default_rng(5)
    parts = [_gap(0, s, min(s + int(rng.integers(2, 300)), len(end) - 1)) for s in rng.integers(0, 1200, 60)]
    kk, jj, a, b = (np.concatenate(x) for x in zip(*parts, strict=True))
    whole = hand_fill.fill(pos, kk, jj, a, b, character)
    monkeypatch.setattr(hand_fill, "BATCH_FRAMES", 600)  # a batch of one or two gaps
    np.testing.assert_array_equal(hand_fill.fill(pos, kk, jj, a, b, character), whole)
    np.testing.assert_allclose(whole, end[kk], atol=1e-3)


def test_a_point_carried_with_a_turning_chain_keeps_its_place_about_either_origin():
    from ropemocap_addon.core.tracker.geometry import carry_with_frame

    markers, end = _turning_hand(f=50)
    for about_centroid in (False, True):
        carried, ok = carry_with_frame(markers[:1], markers, end[:1], about_centroid)
        assert ok.all()
        np.testing.assert_allclose(carried, end, atol=1e-9)
    straight = np.array([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
    assert not carry_with_frame(straight, markers[:1], end[:1])[1].any()

"""Corruption statistics and the truth that comes with a synthetic session."""

import numpy as np
import pytest

from ropemocap_addon.core.synth import Corruption, generate, simulate_scene
from ropemocap_addon.core.synth.corruption import CHARACTER, GHOST, ROPE
from ropemocap_addon.core.synth.generate import package

SECONDS = 4.0


@pytest.fixture(scope="module")
def whip_scene():
    return simulate_scene("whip", seed=0, seconds=SECONDS)


@pytest.fixture(scope="module")
def default_take(whip_scene):
    scene, run, fps = whip_scene
    return package("whip", scene, run, fps, 0, "mm", Corruption())


def _only(**kw):
    """Corruption with every effect off except the ones given."""
    base = dict(jitter_m=0.0, dropout_fraction=0.0, occlusion=False, ghost_rate_per_s=0.0, merge_m=0.0,
                approach_m=0.0)
    base.update(kw)
    return Corruption(**base)


def _frame_of(session):
    return session.point_frame_index


def test_jitter_std_matches_the_parameter(whip_scene):
    scene, run, fps = whip_scene
    session, truth = package("whip", scene, run, fps, 3, "mm", _only(jitter_m=0.0007))
    f = _frame_of(session)
    rope = truth.point_kind == ROPE
    err = session.points[rope] - truth.rope[f[rope], truth.point_marker[rope]]
    assert err.std() == pytest.approx(0.7, rel=0.05)  # mm
    body = truth.point_kind == CHARACTER
    err_b = session.points[body] - truth.character[f[body], truth.point_marker[body]]
    assert err_b.std() == pytest.approx(0.7, rel=0.05)


def test_dropout_fraction_near_the_parameter(whip_scene):
    scene, run, fps = whip_scene
    session, truth = package("whip", scene, run, fps, 5, "mm", _only(dropout_fraction=0.03, dropout_mean_frames=5))
    n_frames, n_body = truth.character.shape[:2]
    written = np.sum(truth.point_kind == CHARACTER)
    missing = 1 - written / (n_frames * n_body)
    assert missing == pytest.approx(0.03, rel=0.25)


def test_ghosts_are_short_lived_and_near_the_body(whip_scene):
    scene, run, fps = whip_scene
    c = _only(ghost_rate_per_s=5.0, ghost_max_frames=6)
    session, truth = package("whip", scene, run, fps, 1, "mm", c)
    ghost = truth.point_kind == GHOST
    assert ghost.sum() > 20
    assert np.all(truth.point_marker[ghost] == -1)
    ids = session.fragment_ids[ghost]
    lengths = np.bincount(ids)[np.unique(ids)]
    assert lengths.max() <= 6
    f = _frame_of(session)[ghost]
    d = np.linalg.norm(session.points[ghost][:, None, :] - truth.character[f], axis=2).min(axis=1)
    assert d.max() <= 80.0 + 1e-3 and d.min() >= 20.0 - 1e-3  # mm, as placed


def test_merges_only_where_true_markers_are_closer_than_the_threshold(default_take):
    session, truth = default_take
    merge_mm = truth.corruption["merge_m"] * 1000
    f = _frame_of(session)
    merged = np.nonzero(truth.point_merged)[0]
    assert len(merged) > 0, "the whip folds and brushes the wrist: some merges are expected"
    everything = np.concatenate([truth.rope, truth.character], axis=1)
    for i in merged:
        pts = everything[f[i]]
        d = np.linalg.norm(pts - session.points[i], axis=1)
        close = np.sort(d)[:2]
        # two true markers within half the merge distance (+ jitter) of the written midpoint
        assert close[1] < merge_mm / 2 + 3.0
        assert truth.point_kind[i] == ROPE
    # and conversely: two rope/body markers written separately were never closer than the threshold
    n_rope = truth.rope.shape[1]
    single = ~truth.point_merged & (truth.point_kind != GHOST)
    col = np.where(truth.point_kind == ROPE, truth.point_marker, n_rope + truth.point_marker)
    for k in range(truth.n_frames):
        a, b = session.offsets[k], session.offsets[k + 1]
        here = col[a:b][single[a:b]]
        rope_here = here[here < n_rope]
        if len(rope_here) == 0:
            continue
        d = np.linalg.norm(everything[k, rope_here][:, None] - everything[k, here][None], axis=2)
        d[rope_here[:, None] == here[None]] = np.inf
        assert d.min() >= merge_mm


def test_every_written_rope_point_is_within_jitter_of_its_marker(default_take):
    session, truth = default_take
    sigma = truth.corruption["jitter_m"] * 1000
    f = _frame_of(session)
    rope = (truth.point_kind == ROPE) & ~truth.point_merged
    err = np.linalg.norm(session.points[rope] - truth.rope[f[rope], truth.point_marker[rope]], axis=1)
    assert err.max() < 6 * sigma
    m = (truth.point_kind == ROPE) & truth.point_merged
    err_m = np.linalg.norm(session.points[m] - truth.rope[f[m], truth.point_marker[m]], axis=1)
    assert err_m.max() < truth.corruption["merge_m"] * 1000 / 2 + 6 * sigma


def test_fragments_are_unbroken_runs_of_one_source(default_take):
    session, truth = default_take
    f = _frame_of(session)
    ids = session.fragment_ids
    for frag in np.unique(ids):
        sel = ids == frag
        frames = f[sel]
        assert np.all(np.diff(frames) == 1), "a fragment never spans a gap"
        assert len(set(zip(truth.point_kind[sel & ~truth.point_merged],
                           truth.point_marker[sel & ~truth.point_merged], strict=True))) <= 1


def test_fragment_ids_change_at_every_gap(default_take):
    session, truth = default_take
    f = _frame_of(session)
    n_rope = truth.rope.shape[1]
    key = np.where(truth.point_kind == ROPE, truth.point_marker, n_rope + truth.point_marker)
    single = ~truth.point_merged & (truth.point_kind != GHOST)
    checked = 0
    for m in np.unique(key[single]):
        sel = np.nonzero(single & (key == m))[0]
        frames, names = f[sel], session.fragment_ids[sel]
        gap = np.diff(frames) > 1
        checked += gap.sum()
        assert np.all(names[1:][gap] != names[:-1][gap])
    assert checked > 0


def test_names_are_unlabeled_fragments_numbered_in_order_of_appearance(default_take):
    session, truth = default_take
    numbers = np.array([int(n.split()[-1]) for n in session.fragment_names])
    assert all(n.startswith("Unlabeled ") for n in session.fragment_names)
    assert numbers.min() == truth.corruption["first_id"]
    first_frame = np.full(len(numbers), 10**9)
    np.minimum.at(first_frame, session.fragment_ids, _frame_of(session))
    assert np.all(np.diff(first_frame[np.argsort(numbers)]) >= 0)
    # within a frame, points come in fragment-number order (the wide CSV's column order)
    for k in (0, 100, 400):
        ids = session.fragment_ids[session.offsets[k]:session.offsets[k + 1]]
        assert np.all(np.diff(numbers[ids]) > 0)


def test_rope_names_at_idle_are_the_rope_markers_in_rope_order(default_take):
    session, truth = default_take
    k = truth.idle_index
    names = session.frame_fragment_names(k)
    pts = session.frame_points(k)
    assert len(truth.rope_names_at_idle) == truth.rope.shape[1]
    for j, name in enumerate(truth.rope_names_at_idle):
        p = pts[names.index(name)]
        assert np.linalg.norm(p - truth.rope[k, j]) < 5.0  # mm
    # rope marker 0 is the higher end at the idle frame
    assert truth.rope[k, 0, 1] > truth.rope[k, -1, 1]


def test_same_seed_same_take_other_seed_other_corruption():
    a_s, a_t = generate("hook_pickup", seed=4, seconds=2.0)
    b_s, b_t = generate("hook_pickup", seed=4, seconds=2.0)
    np.testing.assert_array_equal(a_s.points, b_s.points)
    np.testing.assert_array_equal(a_s.fragment_ids, b_s.fragment_ids)
    assert a_s.fragment_names == b_s.fragment_names
    np.testing.assert_array_equal(a_t.rope, b_t.rope)
    c_s, _ = generate("hook_pickup", seed=5, seconds=2.0)
    assert c_s.n_points != a_s.n_points or not np.array_equal(c_s.points, a_s.points)


def test_no_corruption_writes_every_marker_exactly(whip_scene):
    scene, run, fps = whip_scene
    session, truth = package("whip", scene, run, fps, 0, "m", Corruption.none())
    n_frames = truth.n_frames
    assert np.all(session.counts == truth.rope.shape[1] + truth.character.shape[1])
    assert len(session.fragment_names) == truth.rope.shape[1] + truth.character.shape[1]
    f = _frame_of(session)
    rope = truth.point_kind == ROPE
    np.testing.assert_allclose(session.points[rope], truth.rope[f[rope], truth.point_marker[rope]], atol=1e-6)
    assert n_frames == int(SECONDS * 120)


def test_truth_round_trips_through_npz(default_take, tmp_path):
    from ropemocap_addon.core.synth import Truth

    _, truth = default_take
    truth.save(tmp_path / "t.truth.npz")
    back = Truth.load(tmp_path / "t.truth.npz")
    np.testing.assert_array_equal(back.rope, truth.rope)
    np.testing.assert_array_equal(back.point_kind, truth.point_kind)
    assert back.rope_names_at_idle == truth.rope_names_at_idle
    assert back.idle_frame == truth.idle_frame
    assert back.corruption == truth.corruption
    np.testing.assert_allclose(back.skeleton.world()[1], truth.skeleton.world()[1], atol=1e-5)


def test_approach_hysteresis_on_a_hand_made_case():
    from ropemocap_addon.core.synth.corruption import _hysteresis

    # distance (cm) of one marker to its neighbour over 9 frames; threshold 1.5, release beyond 3
    d = np.array([5, 1, 2, 1, 2.5, 4, 1, 1, 5.0])[:, None]
    state = _hysteresis(d < 1.5, ~(d < 3.0))
    assert state[:, 0].tolist() == [False, True, True, True, True, False, True, True, False]

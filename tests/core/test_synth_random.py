"""`synth random`: randomized takes drawn from a seed (core/synth/random_take.py)."""

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.synth import Corruption, Truth
from ropemocap_addon.core.synth import random_take as rt
from ropemocap_addon.core.synth.corruption import ROPE
from ropemocap_addon.core.synth.random_motions import JUMP_MIN_LENGTH_M, MOTIONS
from ropemocap_addon.core.synth.truth import rope_seen_table

DRAWN = range(20)


def _cheapest(wanted, seeds=range(200)):
    """The seed among `seeds` whose plan satisfies `wanted` with the fewest frames x markers (fast to generate)."""
    return min((p.n_frames * p.rope.n_markers, s) for s in seeds if wanted(p := rt.draw_plan(s)))[1]


@pytest.fixture(scope="module")
def hidden_take():
    """A cheap take with markers hidden around its init frame: (plan, session, truth)."""
    seed = _cheapest(lambda p: len(p.hidden_near_init) > 0 and not p.init_moving)
    return (rt.draw_plan(seed), *rt.generate_random(seed))


def test_a_seed_draws_the_same_plan_and_take_every_time():
    assert rt.draw_plan(7) == rt.draw_plan(7)
    assert rt.draw_plan(7) != rt.draw_plan(8)
    seed = _cheapest(lambda p: True)
    (s1, t1), (s2, t2) = rt.generate_random(seed), rt.generate_random(seed)
    assert np.array_equal(s1.points, s2.points) and np.array_equal(s1.offsets, s2.offsets)
    assert s1.fragment_names == s2.fragment_names
    assert np.array_equal(t1.rope, t2.rope) and np.array_equal(t1.point_marker, t2.point_marker)
    assert t1.rope_names_at_idle == t2.rope_names_at_idle and t1.idle_frame == t2.idle_frame


@pytest.mark.parametrize("seed", DRAWN)
def test_drawn_parameters_stay_in_their_ranges(seed):
    p = rt.draw_plan(seed)
    rope = p.rope
    assert rt.ROPE_LENGTH_M[0] <= rope.length_m <= rt.ROPE_LENGTH_M[1]
    assert rt.MARKERS[0] <= rope.n_markers <= rt.MARKERS[1]
    clear = rt.HELD_END_CLEAR_M
    taped = rope.length_m - clear * len(p.hands)  # held ends carry no tape
    spacing = taped / rope.n_markers
    assert spacing >= rt.MIN_MEAN_SPACING_M - 1e-12
    even = clear + (np.arange(rope.n_markers) + 0.5) * spacing
    arcs = np.asarray(rope.marker_arcs_m)
    assert np.abs(arcs - even).max() <= rt.TAPING_IRREGULARITY * spacing + 1e-12
    assert np.all(np.diff(arcs) > 0) and arcs[0] > clear
    assert arcs[-1] < rope.length_m - (clear if len(p.hands) == 2 else 0)
    assert rope.particles_per_marker % 2 == 0
    assert 60 <= p.fps <= 360 and p.units in ("m", "cm", "mm")
    assert rt.SECONDS[0] <= p.seconds <= rt.SECONDS[1]
    motion = MOTIONS[p.kind]
    assert len(p.hands) in motion.hand_counts and set(p.hands) <= {"Left", "Right"}
    assert rope.length_m >= motion.min_length_m
    assert rt.IDLE_S[0] <= p.idle_s <= rt.IDLE_S[1]
    if p.init_moving:
        assert p.idle_s < p.init_s < p.seconds - 1.0
    else:
        assert 0 < p.init_s < p.idle_s
    most = round(rt.HIDDEN_NEAR_INIT_S * p.fps)
    for j, before, after in p.hidden_near_init:
        assert 0 <= j < rope.n_markers
        assert 0 <= before <= most and 0 <= after <= most
        assert before + after > 0
    c = p.corruption
    assert 0.0002 <= c.jitter_m <= 0.0015 and 0.0005 <= c.dropout_fraction <= 0.02
    assert 0.05 <= c.ghost_rate_per_s <= 3.0 and 2 <= c.ghost_max_frames <= 12
    assert c.occlusion and 2 <= c.min_cameras <= 3 and 6 <= c.n_cameras <= 12
    assert 0.005 <= c.merge_m <= 0.02 and 0.01 <= c.approach_m <= 0.03


def test_the_draws_cover_every_kind_and_harder_captures_than_the_defaults():
    plans = [rt.draw_plan(s) for s in range(60)]
    assert {p.kind for p in plans} == set(MOTIONS)
    assert {p.units for p in plans} == {"m", "cm", "mm"}
    assert any(p.init_moving for p in plans) and any(p.hidden_near_init for p in plans)
    assert any(len(p.hands) == 2 for p in plans) and any(len(p.hands) == 1 for p in plans)
    default = Corruption()
    assert any(p.corruption.dropout_fraction > 4 * default.dropout_fraction for p in plans)
    assert any(p.corruption.ghost_rate_per_s > 4 * default.ghost_rate_per_s for p in plans)
    assert all(p.rope.length_m >= JUMP_MIN_LENGTH_M for p in plans if p.kind == "jump")


def test_written_rope_points_are_the_true_positions_within_jitter(hidden_take):
    plan, session, truth = hidden_take
    f = session.point_frame_index
    rope = (truth.point_kind == ROPE) & ~truth.point_merged
    err = np.linalg.norm(session.points[rope] - truth.rope[f[rope], truth.point_marker[rope]], axis=1)
    jitter = plan.corruption.jitter_m / session.metres_per_unit  # file units
    assert err.max() < 6 * jitter
    assert truth.units == plan.units and session.units == plan.units and session.fps == plan.fps


def test_the_init_frame_names_are_the_rope_markers_seen_there_in_rope_order(hidden_take):
    _plan, session, truth = hidden_take
    k = truth.idle_index
    a, b = session.offsets[k], session.offsets[k + 1]
    names = [session.fragment_names[i] for i in session.fragment_ids[a:b]]
    by_marker = {int(m): n for n, kind, m in zip(names, truth.point_kind[a:b], truth.point_marker[a:b], strict=True)
                 if kind == ROPE}
    assert truth.rope_names_at_idle == [by_marker[j] for j in range(truth.rope.shape[1])]
    assert truth.rope_seen[k].all()
    assert np.array_equal(truth.rope_seen, rope_seen_table(session.point_frame_index, truth.point_kind,
                                                           truth.point_marker, session.n_frames, truth.rope.shape[1]))
    # rope order: marker 0 is the end higher at the init frame
    assert truth.rope[k, 0, 1] >= truth.rope[k, -1, 1]


def test_markers_drawn_hidden_around_the_init_frame_are_hidden_there_but_seen_at_it(hidden_take):
    plan, _session, truth = hidden_take
    k, n = truth.idle_index, truth.rope.shape[1]
    for j, before, after in plan.hidden_near_init:
        col = n - 1 - j if truth.metadata["rope_reversed"] else j  # plan indices are the simulation's order
        assert truth.rope_seen[k, col]
        assert not truth.rope_seen[max(k - before, 0):k, col].any()
        assert not truth.rope_seen[k + 1:k + 1 + after, col].any()


def test_uneven_taping_gives_the_true_rest_spacing(hidden_take):
    plan, session, truth = hidden_take
    spacing = np.diff(plan.rope.marker_arcs_m)
    if truth.metadata["rope_reversed"]:
        spacing = spacing[::-1]
    assert np.allclose(truth.rest_spacing_m, spacing)
    # a chord is never longer than its arc (the rope is inextensible to 0.4 %)
    chords = np.linalg.norm(np.diff(truth.rope, axis=1), axis=2) * session.metres_per_unit  # (F, R - 1) m
    assert np.all(chords <= spacing * 1.01)
    assert truth.metadata["random_take"]["kind"] == plan.kind


def test_synth_random_cli_writes_the_take_and_refuses_the_drawn_settings(tmp_path, capsys):
    seed = _cheapest(lambda p: p.init_moving)
    out = tmp_path / "r.csv"
    assert main(["synth", "random", str(out), "--seed", str(seed)]) == 0
    assert "random (" in capsys.readouterr().out
    session = formats.read(out)
    truth = Truth.load(tmp_path / "r.truth.npz")
    assert session.n_points == len(truth.point_kind) and truth.rope_seen is not None
    assert truth.scenario == "random" and truth.seed == seed
    assert truth.idle_index > truth.idle_end_index  # this seed's init frame is while the rope moves
    assert (tmp_path / "r.bvh").is_file()
    assert main(["synth", "random", str(out), "--fps", "120"]) != 0
    assert "--fps" in capsys.readouterr().err


def test_two_hands_are_never_drawn_farther_apart_than_the_rope_reaches():
    # seed 57 drew a lift with its hands 0.69 m apart on a 0.53 m rope: its scene could not be built
    plans = [rt.draw_plan(s) for s in range(300)]
    apart = [p for p in plans if len(p.hands) == 2 and "apart_m" in p.motion]
    assert len(apart) > 20
    assert all(p.motion["apart_m"] <= 0.8 * p.rope.length_m + 1e-12 for p in apart)
    rt.build_scene(rt.draw_plan(57))  # raised "the rope is shorter than the distance between the hands"

"""The fragment labeller judges the pairings one labelled fragment bears on together (one rope prediction over
all their frames, the obstacles in their way let go once per group, the nearest labelled traces
found by bit arithmetic). Judged together or one by one, every pairing must come out the same."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ropemocap_addon.core.bench.kinematic_take import make_take
from ropemocap_addon.core.tracker import RopeSelection, TrackParams, track
from ropemocap_addon.core.tracker.offline import fragment_labelling as fl


def _track_take(seconds=6.0, seed=1, n_character=30):
    session, truth = make_take(seconds=seconds, fps=120.0, n_character=n_character, seed=seed)
    return track(session, RopeSelection(kind="ids", names=truth.rope_names_at_idle),
                 int(session.frame_numbers[truth.idle_frame]), TrackParams(method="default", online=False))


def test_pairings_judged_together_are_judged_as_one_by_one(monkeypatch):
    """At every batch the labelling weighs, on a take with ghosts, occlusions and body markers beside the
    rope: the batch's costs and obstacles equal each pairing's judged alone from scratch, the displacing
    costs of a group equal each pairing's own, and the reach refusals recorded are the same."""
    consider_all = fl.FragmentLabeller._consider_all
    seen = {"pairs": 0, "costed": 0, "obstacles": 0, "displacing": 0}

    def checked(self, pairs):
        refused = set(self.reach_refused)
        together = self.evaluate_many(pairs)
        refused_together = set(self.reach_refused)
        self.reach_refused = refused
        keep, self._keep_evidence = self._keep_evidence, False
        try:
            alone = [self.evaluate_many([p])[0] for p in pairs]
        finally:
            self._keep_evidence = keep
        assert together == alone
        assert self.reach_refused == refused_together
        groups: dict = {}
        for p, (c, obstacles) in zip(pairs, together, strict=True):
            seen["pairs"] += 1
            seen["costed"] += c is not None
            if c is None and 0 < len(obstacles) <= fl.MAX_DISPLACED:
                seen["obstacles"] += 1
                groups.setdefault(tuple(sorted(obstacles)), []).append(p)
        for obstacles, group in groups.items():
            if self.seed[list(obstacles)].any():
                continue
            seen["displacing"] += len(group)
            assert self.displacing_costs(obstacles, group) == [self.displacing_cost(t, j, obstacles) for t, j in group]
        return consider_all(self, pairs)

    monkeypatch.setattr(fl.FragmentLabeller, "_consider_all", checked)
    _track_take(seconds=15.0, seed=0, n_character=48)
    # the take exercised every outcome
    assert seen["costed"] > 50 and seen["obstacles"] > 20 and seen["displacing"] > 10, seen
    assert seen["pairs"] > seen["costed"] + seen["obstacles"]  # and pairings refused outright


def test_the_nearest_labelled_traces_by_bits_are_those_of_the_held_matrix(monkeypatch):
    """Wherever the labelling asks which labelled traces are nearest beside one, the answer from the held
    bits equals the one searched over the (frames, traces) matrix of what is held."""
    sides = fl.FragmentLabeller._sides
    asked = [0]

    def checked(self, j, frames):
        got = sides(self, j, frames)
        want = fl._sides_of_held(self.occ[frames] >= 0, j)
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)
        asked[0] += len(frames)
        return got

    monkeypatch.setattr(fl.FragmentLabeller, "_sides", checked)
    _track_take(seconds=4.0, seed=2)
    assert asked[0] > 1000  # frames asked about


@pytest.mark.parametrize("n_traces", [3, 24, fl.MAX_BIT_TRACES])
def test_sides_by_bits_on_random_holdings(n_traces):
    rng = np.random.default_rng(n_traces)
    held = rng.random((200, n_traces)) < 0.4
    bits = (held.astype(np.int64) << np.arange(n_traces, dtype=np.int64)).sum(axis=1)
    for j in range(n_traces):
        below = bits & ((np.int64(1) << j) - 1)
        l1 = fl._highest_bit(below)
        want = fl._sides_of_held(held, j)
        np.testing.assert_array_equal(l1, want[0])
        np.testing.assert_array_equal(fl._lowest_bit(bits & ~((np.int64(1) << (j + 1)) - 1)), want[2])


@given(st.lists(st.integers(min_value=0, max_value=2 ** fl.MAX_BIT_TRACES - 1), min_size=1, max_size=20))
def test_highest_and_lowest_bit(words):
    a = np.array(words, dtype=np.int64)
    assert fl._highest_bit(a).tolist() == [w.bit_length() - 1 for w in words]
    assert fl._lowest_bit(a).tolist() == [(w & -w).bit_length() - 1 for w in words]


@settings(max_examples=200)
@given(st.lists(st.floats(min_value=0.0, max_value=1e6, allow_nan=False), min_size=1, max_size=60))
def test_median_is_numpys(values):
    a = np.array(values)
    assert fl._median(a) == np.median(a)


def test_a_rope_of_more_traces_than_bits_is_labelled_as_one_of_fewer(monkeypatch):
    """Past MAX_BIT_TRACES the labeller keeps to the matrix search; same result either way."""
    first = _track_take(seconds=3.0, seed=3)
    monkeypatch.setattr(fl, "MAX_BIT_TRACES", 0)
    second = _track_take(seconds=3.0, seed=3)
    np.testing.assert_array_equal(first.point_trace, second.point_trace)
    np.testing.assert_array_equal(first.rope, second.rope)

"""Thesis eq. 3.1-3.6, each on hand-made numbers worked out in the comments."""

from types import SimpleNamespace

import numpy as np
import pytest

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackParams
from ropemocap_addon.core.tracker.params import resolve
from ropemocap_addon.core.tracker.state import RopeArrays
from ropemocap_addon.core.tracker.thesis.tracking import (
    ThesisTracker,
    beta_from_arc,
    closest_within,
    eq_3_1_predict,
    eq_3_2_velocity,
    eq_3_3_neighbour_velocity,
    eq_3_4_direction,
    eq_3_5_structure,
    eq_3_6_blend,
)


def test_eq_3_2_velocity_is_the_backward_difference():
    # m^{i-2} = (0,0,0) at t=0, m^{i-1} = (1,2,0) at t=0.5:
    # v = ((0-1)/(0-0.5), (0-2)/(0-0.5), 0) = (2, 4, 0)
    v = eq_3_2_velocity([0, 0, 0], [1, 2, 0], 0.0, 0.5)
    np.testing.assert_allclose(v, [2.0, 4.0, 0.0])


def test_eq_3_1_prediction():
    # V = m^{i-1} + v·Δt = (1,2,0) + (2,4,0)·0.5 = (2,4,0)
    np.testing.assert_allclose(eq_3_1_predict([1, 2, 0], [2, 4, 0], 0.5), [2.0, 4.0, 0.0])


def test_beta_weights_the_nearer_neighbour_more():
    # neighbour below 1 m away, above 3 m away: β = 3 / (1 + 3) = 0.75 for the one below
    assert beta_from_arc(1.0, 3.0) == pytest.approx(0.75)


def test_eq_3_3_neighbour_velocity():
    # ṽ = 0.75·(4,0,0) + 0.25·(0,8,0) = (3, 2, 0)
    np.testing.assert_allclose(eq_3_3_neighbour_velocity([4, 0, 0], [0, 8, 0], 0.75), [3.0, 2.0, 0.0])


def test_eq_3_4_direction_from_three_neighbours():
    # ((m1-m2) + (m2-m3))/2 = ((1,1,0) + (0,1,0))/2 = (0.5,1,0); |.| = √1.25 -> (0.4472, 0.8944, 0)
    d = eq_3_4_direction([1, 2, 0], [0, 1, 0], [0, 0, 0])
    np.testing.assert_allclose(d, [0.5 / np.sqrt(1.25), 1.0 / np.sqrt(1.25), 0.0])
    # two neighbours only (a rope end): Norm[m1 - m2] = (3,4,0)/5
    np.testing.assert_allclose(eq_3_4_direction([3, 4, 0], [0, 0, 0]), [0.6, 0.8, 0.0])
    assert eq_3_4_direction([1, 1, 1], [1, 1, 1]) is None


def test_eq_3_5_structure():
    # N = m_j1 + l·d̂ = (1,2,0) + 2·(0.6,0.8,0) = (2.2, 3.6, 0)
    np.testing.assert_allclose(eq_3_5_structure([1, 2, 0], 2.0, [0.6, 0.8, 0.0]), [2.2, 3.6, 0.0])


def test_eq_3_6_blend():
    # α = 1/3: F = (1/3)·(3,0,0) + (2/3)·(0,3,0) = (1, 2, 0)
    np.testing.assert_allclose(eq_3_6_blend([3, 0, 0], [0, 3, 0], 3), [1.0, 2.0, 0.0])
    # one temporary marker: α = 1, F = Ṽ
    np.testing.assert_allclose(eq_3_6_blend([3, 0, 0], [0, 3, 0], 1), [3.0, 0.0, 0.0])


def test_closest_within_gamma():
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.3, 0, 0]])
    assert closest_within(np.array([0.25, 0, 0]), pts, 0.1) == 2
    assert closest_within(np.array([0.5, 0, 0]), pts, 0.1) == -1


def _tracker(frame_i_points, gamma=0.1):
    """4 traces (rest spacing 1 m), frames 0 = i-2, 1 = i-1, 2 = i, 1 s apart, metres."""
    frames = [np.zeros((0, 3)), np.zeros((0, 3)), np.asarray(frame_i_points, dtype=float)]
    session = Session.from_frames(frames, fps=1.0, units="m")
    res = resolve(TrackParams(method="thesis", gamma_m=gamma), 1.0, 1.0, 3)
    init = SimpleNamespace(rest_spacing=np.ones(3), init_points=np.arange(4))
    arrays = RopeArrays(3, 4, session.n_points)
    # traces 0..2 observed moving +1 m/s in x; trace 3 a temporary marker at (0.5, 0, 0) at i-1
    arrays.pos[0, :3] = [[-1, 3, 0], [-1, 2, 0], [-1, 1, 0]]
    arrays.pos[1, :3] = [[0, 3, 0], [0, 2, 0], [0, 1, 0]]
    arrays.status[:2, :3] = OBSERVED
    arrays.pos[0, 3] = [-1, 0, 0]
    arrays.status[0, 3] = OBSERVED
    arrays.pos[1, 3] = [0.5, 0, 0]
    arrays.status[1, 3] = INVENTED
    return ThesisTracker(session, init, res, arrays), arrays


def test_thesis_step_blends_v_tilde_and_n_on_the_second_temporary_marker():
    # Frame i has the three upper markers moved by +1 in x and nothing near trace 3.
    # Pass 1: V for traces 0..2 = m^{i-1} + v·1 = (1,3,0), (1,2,0), (1,1,0): all matched.
    # Pass 2, trace 3 (on its 2nd consecutive temporary marker, c = 2 > threshold 1):
    #   Ṽ: only real-velocity neighbour is trace 2 (below), ṽ = (1,0,0), Ṽ = (0.5,0,0) + (1,0,0) = (1.5,0,0)
    #   N: j1, j2, j3 = 2, 1, 0 at frame i: d̂ = Norm[((1,1,0)-(1,2,0)) + ((1,2,0)-(1,3,0))]/2 = (0,-1,0)
    #      N = (1,1,0) + 1·(0,-1,0) = (1,0,0)
    #   F = ½·(1.5,0,0) + ½·(1,0,0) = (1.25, 0, 0); no point within γ = 0.1 -> temporary marker there.
    tracker, arrays = _tracker([[1, 3, 0], [1, 2, 0], [1, 1, 0], [5, 5, 5]])
    temp_run = np.array([0, 0, 0, 1])
    tracker.step(2, temp_run)
    np.testing.assert_allclose(arrays.pos[2, :3], [[1, 3, 0], [1, 2, 0], [1, 1, 0]])
    assert list(arrays.status[2]) == [OBSERVED, OBSERVED, OBSERVED, INVENTED]
    np.testing.assert_allclose(arrays.pos[2, 3], [1.25, 0.0, 0.0], atol=1e-6)
    assert list(temp_run) == [0, 0, 0, 2]


def test_thesis_step_finds_the_marker_near_f():
    # Same as above with a point at (1.3, 0, 0): 0.05 from F = (1.25, 0, 0), within γ = 0.1 -> taken.
    tracker, arrays = _tracker([[1, 3, 0], [1, 2, 0], [1, 1, 0], [1.3, 0, 0]])
    temp_run = np.array([0, 0, 0, 1])
    tracker.step(2, temp_run)
    assert arrays.status[2, 3] == OBSERVED
    assert arrays.pidx[2, 3] == 3
    assert temp_run[3] == 0


def test_thesis_first_missing_frame_uses_v_tilde_only():
    # Trace 3 observed at i-2 (-1,0,0) and i-1 (0,0,0); at frame i no point near V = (1,0,0).
    # c = 1: F = Ṽ = m^{i-1} + ṽ = (0,0,0) + v_2 = (1,0,0) (N is not used at the first temporary).
    tracker, arrays = _tracker([[1, 3, 0], [1, 2, 0], [1, 1, 0]])
    arrays.pos[1, 3] = [0, 0, 0]
    arrays.status[1, 3] = OBSERVED
    temp_run = np.zeros(4, dtype=np.int64)
    tracker.step(2, temp_run)
    np.testing.assert_allclose(arrays.pos[2, 3], [1.0, 0.0, 0.0], atol=1e-6)
    assert arrays.status[2, 3] == INVENTED and temp_run[3] == 1

"""The session model: construction, invariants, dense <-> ragged, summary."""

from __future__ import annotations

import numpy as np
import pytest

from ropemocap_addon.core.session import ReadError, Session


def small():
    return Session.from_frames([np.array([[0, 0, 0], [1, 1, 1]]), np.zeros((0, 3)), np.array([[2, 2, 2]])],
                               frame_numbers=[10, 11, 13], fps=100.0, names=[["a", None], [], ["a"]], units="mm")


def test_from_frames_layout():
    s = small()
    assert s.points.dtype == np.float32 and s.points.shape == (3, 3)
    assert list(s.offsets) == [0, 2, 2, 3] and list(s.counts) == [2, 0, 1]
    assert list(s.point_frame_index) == [0, 0, 2]
    assert s.fragment_names == ["a"] and list(s.fragment_ids) == [0, -1, 0]
    assert s.frame_fragment_names(0) == ["a", None] and s.frame_fragment_names(1) == []
    np.testing.assert_allclose(s.times, [0.0, 0.01, 0.03])
    assert s.frame_index(13) == 2 and s.metres_per_unit == 0.001 and s.up_index == 1
    with pytest.raises(KeyError):
        s.frame_index(12)


def test_dense_round_trip_and_unnamed_columns():
    s = small()
    dense, names = s.to_dense()
    assert names == ["a", "Unnamed 1"] and dense.shape == (3, 2, 3)
    assert np.isnan(dense[1]).all() and np.isnan(dense[2, 1]).all()
    np.testing.assert_array_equal(dense[0, 1], [1, 1, 1])
    back = Session.from_dense(dense, names=names, frame_numbers=s.frame_numbers, fps=s.fps)
    np.testing.assert_array_equal(back.counts, s.counts)
    np.testing.assert_array_equal(back.points, s.points)


def test_to_dense_refuses_two_points_with_one_id_in_a_frame():
    s = Session.from_frames([np.eye(3)[:2]], names=[["a", "a"]])
    with pytest.raises(ValueError, match="same fragment ID"):
        s.to_dense()


@pytest.mark.parametrize("change, message", [
    (dict(offsets=[0, 1]), "offsets must have shape"),
    (dict(offsets=[0, 2, 1, 3]), "non-decreasing"),
    (dict(offsets=[1, 2, 2, 3]), "start at 0"),
    (dict(frame_numbers=[10, 10, 13]), "strictly increasing"),
    (dict(units="in"), "unknown length unit"),
    (dict(up_axis="W"), "unknown up axis"),
    (dict(fps=0.0), "frame rate must be positive"),
    (dict(fragment_ids=[0, 5, 0]), "must index fragment_names"),
    (dict(fragment_ids=[0, 0]), "one entry per point"),
    (dict(points=[[0, 0, 0], [np.nan, 1, 1], [2, 2, 2]]), "finite"),
])
def test_validate_rejects_inconsistent_sessions(change, message):
    s = small()
    fields = dict(points=s.points, offsets=s.offsets, frame_numbers=s.frame_numbers, fps=s.fps, units=s.units,
                  fragment_ids=s.fragment_ids, fragment_names=s.fragment_names)
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        Session(**fields)


def test_summary_counts():
    info = small().summary()
    assert info["frames"] == 3 and info["first_frame"] == 10 and info["last_frame"] == 13
    assert (info["points_per_frame_min"], info["points_per_frame_median"], info["points_per_frame_max"]) == (0, 1, 2)
    assert info["fragments"] == 1 and info["points"] == 3


def test_empty_session_summary():
    s = Session.from_frames([], fps=120.0)
    assert s.n_frames == 0 and s.summary()["first_frame"] is None and len(s.times) == 0


def test_read_error_message_names_file_line_column():
    err = ReadError("take.csv", "bad cell", line=3, column=7)
    assert str(err) == "take.csv, line 3, column 7: bad cell" and err.reason == "bad cell"
    assert str(ReadError("take.csv", "empty")) == "take.csv: empty"

"""C3D through the c3d package: real files against their raw headers, and round trips."""

from __future__ import annotations

import csv
import struct
import warnings

import numpy as np
import pytest
from test_formats_helpers import assert_same_points

from ropemocap_addon.core import formats
from ropemocap_addon.core.session import ReadError, Session


def raw_header(path):
    """C3D header block parsed with struct (independent of the c3d package):
    number of points, first frame, last frame, frame rate."""
    block = path.read_bytes()[:512]
    assert block[1] == 0x50
    n_points, _analog, first, last = struct.unpack("<HHHH", block[2:10])
    rate = struct.unpack("<f", block[20:24])[0]
    return n_points, first, last, rate


def vicon_csv_counts(path):
    """Per frame, how many trajectories have an X value in the Vicon CSV (csv module only)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    start = next(i for i, r in enumerate(rows) if r and r[0] == "Frame") + 2
    x_cols = [c for c, v in enumerate(rows[start - 2]) if v == "X"]
    return [sum(1 for c in x_cols if c < len(r) and r[c] != "") for r in rows[start:] if r and r[0]]


def test_vicon_c3d_matches_header_and_the_same_trials_csv(shared_data):
    path = shared_data / "ezc3d" / "Vicon.c3d"
    n_points, first, last, rate = raw_header(path)
    s = formats.read(path)
    assert s.format == "c3d"
    assert (n_points, first, last, rate) == (51, 1, 580, 100.0)
    assert s.n_frames == last - first + 1 and s.frame_numbers[0] == first and s.fps == rate
    assert len(s.fragment_names) == n_points
    assert s.units == "mm" and s.up_axis == "Z"  # POINT:Y_SCREEN = +Z
    assert s.counts.min() == 48 and s.counts.max() == 51
    # The Nexus CSV of the same trial has a gap exactly where the C3D sample is invalid.
    assert list(s.counts) == vicon_csv_counts(shared_data / "pyomeca" / "markers.csv")
    vicon_csv = formats.read(shared_data / "pyomeca" / "markers.csv")
    # CSV has ~6 significant digits; same points to that precision.
    assert_same_points(s, vicon_csv, atol=1e-3, rtol=1e-5)


def test_qualisys_c3d_frames_numbered_from_705(shared_data):
    path = shared_data / "ezc3d" / "Qualisys.c3d"
    n_points, first, last, rate = raw_header(path)
    s = formats.read(path)
    assert (n_points, first, last, rate) == (55, 705, 1044, 200.0)
    assert s.n_frames == 340 and s.frame_numbers[0] == 705 and s.frame_numbers[-1] == 1044
    assert s.fps == 200.0 and s.units == "mm" and len(s.fragment_names) == 55
    assert set(s.counts) == {55}
    assert "L_IAS" in s.fragment_names


def test_c3d_read_agrees_with_the_package_loop(shared_data):
    import c3d

    for name in ("Qualisys.c3d", "Vicon.c3d"):
        path = shared_data / "ezc3d" / name
        s = formats.read(path)
        with open(path, "rb") as f:
            frames = [(n, pts) for n, pts, _ in c3d.Reader(f).read_frames()]
        assert list(s.frame_numbers) == [n for n, _ in frames]
        # The package marks an invalid sample with residual -1.
        assert list(s.counts) == [int(np.sum(pts[:, 3] >= 0)) for _, pts in frames]
        first = frames[0][1]
        np.testing.assert_array_equal(s.frame_points(0), first[first[:, 3] >= 0, :3])


@pytest.mark.parametrize("units", ["mm", "m", "cm"])
def test_c3d_round_trip(tmp_path, units):
    rng = np.random.default_rng(1)
    frames = [rng.normal(size=(3, 3)) * 100, rng.normal(size=(2, 3)) * 100, np.zeros((0, 3))]
    s = Session.from_frames(frames, frame_numbers=[7, 8, 9], fps=250.0, units=units, up_axis="Z",
                            names=[["a", "b", "c"], ["c", "a"], []])
    path = tmp_path / "rt.c3d"
    formats.write(s, path)
    r = formats.read(path)
    assert r.fps == 250.0 and r.units == units and r.up_axis == "Z"
    assert_same_points(r, s, atol=0, rtol=0)  # float32 stored exactly


def test_c3d_frames_below_one_are_shifted(tmp_path):
    s = Session.from_frames([np.ones((1, 3)), np.ones((1, 3)) * 2], frame_numbers=[0, 1], names=[["a"], ["a"]])
    formats.write(s, tmp_path / "z.c3d")
    r = formats.read(tmp_path / "z.c3d")
    assert list(r.frame_numbers) == [1, 2]
    np.testing.assert_array_equal(r.points, s.points)


def test_truncated_c3d_is_a_read_error(shared_data, tmp_path):
    data = (shared_data / "ezc3d" / "Vicon.c3d").read_bytes()
    path = tmp_path / "cut.c3d"
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ReadError, match="truncated"):
        formats.read(path)


def test_c3d_with_more_than_255_trajectories_uses_labels2(tmp_path):
    import c3d

    rng = np.random.default_rng(5)
    n = 300
    dense = rng.normal(size=(4, n, 3)) * 1000
    dense[1, 7] = np.nan  # one gap
    names = [f"Unlabeled {1000 + i}" for i in range(n)]
    s = Session.from_dense(dense, names=names, frame_numbers=[1, 2, 3, 4], fps=120.0, units="mm", up_axis="Y")
    path = tmp_path / "wide.c3d"
    formats.write(s, path)
    with open(path, "rb") as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found in file."
        reader = c3d.Reader(f)
        assert reader.point_used == n
        assert [x.strip() for x in reader.get("POINT:LABELS2").string_array] == names[255:]
    r = formats.read(path)
    assert r.fragment_names == names and r.up_axis == "Y"
    assert_same_points(r, s, atol=0, rtol=0)

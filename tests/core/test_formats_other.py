"""Vicon Nexus CSV, Qualisys TSV, TRC, long CSV and legacy Motive CSV."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from test_formats_helpers import assert_same_points

from ropemocap_addon.core import formats
from ropemocap_addon.core.formats.detect import detect_format
from ropemocap_addon.core.session import ReadError, Session


def test_vicon_nexus_csv_matches_its_header(shared_data):
    path = shared_data / "pyomeca" / "markers.csv"
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][0] == "Trajectories"
    rate = float(rows[1][0])
    names = [n for n in rows[2] if n]
    data = [r for r in rows[5:] if r and r[0]]
    s = formats.read(path)
    assert s.format == "vicon-csv" and s.fps == rate == 100.0
    assert s.units == "mm" == rows[4][2] and s.up_axis == "Z"
    assert s.n_frames == len(data) == 580 and list(s.frame_numbers) == [int(r[0]) for r in data]
    assert s.fragment_names == names and len(names) == 51
    first = np.array([float(v) for v in data[0][2:2 + 3 * 51]]).reshape(51, 3)
    np.testing.assert_allclose(s.frame_points(0), first.astype(np.float32))


QTM = (
    "NO_OF_FRAMES\t4\nNO_OF_CAMERAS\t8\nNO_OF_MARKERS\t3\nFREQUENCY\t200\nNO_OF_ANALOG\t0\n"
    "ANALOG_FREQUENCY\t0\nDESCRIPTION\t--\nTIME_STAMP\t2019-05-16, 10:12:33.123\t1234.567\n"
    "DATA_INCLUDED\t3D\nMARKER_NAMES\tL_IAS\tL_IPS\tR_IPS\n"
    "TRAJECTORY_TYPES\tMeasured\tMeasured\tMeasured\n"
)
QTM_ROWS = [
    [-220.123, 306.425, 846.336, -398.173, 237.069, 872.857, 1.0, 2.0, 3.0],
    [-220.223, 306.525, 846.436, 0.0, 0.0, 0.0, 1.1, 2.1, 3.1],  # L_IPS missing (zeros)
    [-220.323, 306.625, 846.536, -398.373, 237.269, 873.057, float("nan"), float("nan"), float("nan")],
    [-220.423, 306.725, 846.636, -398.473, 237.369, 873.157, 1.3, 2.3, 3.3],
]


@pytest.mark.parametrize("with_frame_columns", [True, False])
def test_qualisys_tsv(tmp_path, with_frame_columns):
    lines = [QTM]
    if with_frame_columns:
        lines.append("Frame\tTime\t" + "\t".join(f"{n} {a}" for n in ("L_IAS", "L_IPS", "R_IPS") for a in "XYZ")
                     + "\n")
    for k, row in enumerate(QTM_ROWS):
        cells = ["NaN" if np.isnan(v) else f"{v:.3f}" for v in row]
        prefix = f"{k + 1}\t{k * 0.005:.5f}\t" if with_frame_columns else ""
        lines.append(prefix + "\t".join(cells) + "\n")
    path = tmp_path / "take.tsv"
    path.write_text("".join(lines))
    s = formats.read(path)
    assert s.format == "qualisys-tsv" and s.fps == 200.0 and s.units == "mm" and s.up_axis == "Z"
    assert list(s.frame_numbers) == [1, 2, 3, 4]
    assert list(s.counts) == [3, 2, 2, 3]
    assert s.fragment_names == ["L_IAS", "L_IPS", "R_IPS"]
    assert s.frame_fragment_names(1) == ["L_IAS", "R_IPS"]
    assert s.frame_fragment_names(2) == ["L_IAS", "L_IPS"]
    np.testing.assert_allclose(s.frame_points(3), np.array(QTM_ROWS[3]).reshape(3, 3), rtol=1e-6)
    assert s.warnings == []


def test_trc_round_trip_and_layout(tmp_path, shared_data):
    s = formats.read(shared_data / "pyomeca" / "markers.csv")
    path = tmp_path / "m.trc"
    formats.write(s, path)
    lines = path.read_text().split("\n")
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    header = dict(zip(lines[1].split("\t"), lines[2].split("\t"), strict=True))
    assert float(header["DataRate"]) == 100.0 and header["NumFrames"] == "580" and header["NumMarkers"] == "51"
    assert header["Units"] == "mm"
    r = formats.read(path)
    assert r.format == "trc" and r.fps == 100.0 and r.units == "mm"
    assert_same_points(r, s, atol=5e-4, rtol=1e-6)


def test_trc_hand_made_with_nan_and_short_rows(tmp_path):
    text = ("PathFileType\t4\t(X/Y/Z)\tx.trc\n"
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
            "60\t60\t3\t2\tm\t60\t1\t3\n"
            "Frame#\tTime\tA\t\t\tB\t\t\n"
            "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
            "\n"
            "1\t0\t0.1\t0.2\t0.3\t1\t2\t3\n"
            "2\t0.0167\tNaN\tNaN\tNaN\t1.5\t2.5\t3.5\n"
            "3\t0.0333\t0.4\t0.5\t0.6\n")
    path = tmp_path / "x.trc"
    path.write_text(text)
    s = formats.read(path)
    assert s.fps == 60.0 and s.units == "m" and s.up_axis == "Y"
    assert list(s.counts) == [2, 1, 1] and s.frame_fragment_names(1) == ["B"] and s.frame_fragment_names(2) == ["A"]


def test_long_csv_round_trip_with_empty_frames_and_unnamed_points(tmp_path):
    s = Session.from_frames([np.array([[1, 2, 3], [4, 5, 6]]), np.zeros((0, 3)), np.array([[7, 8, 9]])],
                            frame_numbers=[3, 4, 6], fps=90.0, units="cm", up_axis="Z",
                            names=[["a, quoted \"x\"", None], [], ["a, quoted \"x\""]])
    path = tmp_path / "l.csv"
    formats.write(s, path, csv_layout="long")
    assert detect_format(path) == "long-csv"
    r = formats.read(path)
    assert r.fps == 90.0 and r.units == "cm" and r.up_axis == "Z"
    np.testing.assert_array_equal(r.frame_numbers, [3, 4, 6])
    np.testing.assert_array_equal(r.counts, [2, 0, 1])
    np.testing.assert_allclose(r.points, s.points)
    assert r.frame_fragment_names(0) == ['a, quoted "x"', None]


def test_long_csv_without_comments_estimates_fps_and_warns(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("frame,time,x,y,z\n0,0.0,1,2,3\n0,0.0,4,5,6\n10,0.1,7,8,9\n")
    s = formats.read(path)
    assert s.fps == 100.0 and s.units == "m" and s.fragment_ids is None
    assert list(s.counts) == [2, 1] and len(s.warnings) == 2


LEGACY_11 = """comment,Exported by Arena
righthanded
info,version,1.1
info,framecount,3
info,rigidbodycount,1
rigidbody,Wand,1,3,0,0,0
frame,0,0.000000,1,1,0.1,0.2,0.3,0,0,0,1,0,0,0,2,1.0,1.1,1.2,11,,2.0,2.1,2.2,12,M2
frame,1,0.008333,0,3,1.0,1.1,1.3,11,,#,#,#,12,M2,3.0,3.1,3.2,13,
frame,2,0.016667,0,0
"""


def test_legacy_motive_11(tmp_path):
    path = tmp_path / "old.csv"
    path.write_text(LEGACY_11)
    s = formats.read(path)
    assert s.format == "motive-legacy-csv" and s.format_version == "1.1"
    assert s.units == "m" and s.up_axis == "Y" and s.fps == 120.0
    assert list(s.frame_numbers) == [0, 1, 2] and list(s.counts) == [2, 2, 0]
    assert s.frame_fragment_names(0) == ["11", "M2"] and s.frame_fragment_names(1) == ["11", "13"]
    np.testing.assert_allclose(s.frame_points(1), [[1.0, 1.1, 1.3], [3.0, 3.1, 3.2]])
    assert any("frame rate" in w for w in s.warnings)


def test_legacy_motive_10_four_fields_per_marker(tmp_path):
    path = tmp_path / "old10.csv"
    path.write_text("info,version,1.0\ninfo,framecount,2\n"
                    "frame,0,0.00,0,2,1,2,3,5,4,5,6,6\nframe,1,0.01,0,1,1,2,3.5,5\n")
    s = formats.read(path)
    assert s.fps == 100.0 and list(s.counts) == [2, 1] and s.frame_fragment_names(0) == ["5", "6"]


def test_legacy_motive_row_announcing_more_markers_than_it_has(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("info,version,1.1\nframe,0,0.0,0,2,1,2,3,5,a\n")
    with pytest.raises(ReadError, match="line 2.*announces 2 markers"):
        formats.read(path)

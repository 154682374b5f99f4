"""Motive wide CSV: real exports checked against their own headers, hand-made layouts, round trips."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from test_formats_helpers import assert_same_points

from ropemocap_addon.core import formats
from ropemocap_addon.core.formats.motive import read_motive_csv, write_motive_csv
from ropemocap_addon.core.session import Session

MARKERS_ENABLED = "optitrack-motive-file-converter/test_markers_enabled.csv"
DEFAULT_EXPORT = "optitrack-motive-file-converter/test_default.csv"
HMV = "hmv-s16/sample_optitrack_take.csv"


def independent_parse(path, types=("Marker",)):
    """Parse a Motive export with the csv module only: header facts, per-frame present
    samples of the point columns of `types`, in file order."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    first = rows[0]
    facts = dict(zip(first[0::2], first[1::2], strict=False))
    frame_row = next(i for i, r in enumerate(rows) if r and r[0] == "Frame")
    type_row = rows[frame_row - 4] if rows[frame_row - 4][1] in ("Type", "") else None
    name_row = rows[frame_row - 3]
    triples = [c for c in range(2, len(rows[frame_row]) - 2)
               if rows[frame_row][c] == "X" and rows[frame_row - 1][c] == "Position"
               and type_row[c] in types]
    frames, samples = [], []
    for r in rows[frame_row + 1:]:
        frames.append(int(r[0]))
        samples.append([(name_row[c], float(r[c]), float(r[c + 1]), float(r[c + 2])) for c in triples if r[c] != ""])
    return facts, frames, samples


def test_motive_123_markers_enabled_matches_its_header(shared_data):
    path = shared_data / MARKERS_ENABLED
    facts, frames, samples = independent_parse(path)
    s = formats.read(path)
    assert s.format == "motive-csv" and s.format_version == facts["Format Version"] == "1.23"
    assert s.n_frames == int(facts["Total Exported Frames"]) == len(frames) == 1353
    assert s.fps == float(facts["Export Frame Rate"]) == 360.0
    assert facts["Length Units"] == "Millimeters" and s.units == "mm"
    assert s.up_axis == "Y"
    assert list(s.frame_numbers) == frames
    assert list(s.counts) == [len(x) for x in samples]
    assert s.counts.min() == 15 and s.counts.max() == 18  # the data README's 15-18 per frame
    assert len(set(s.fragment_names)) == 18 and all(n.startswith("Unlabeled 10") for n in s.fragment_names)
    expected = np.array([xyz[1:] for frame in samples for xyz in frame], dtype=np.float32)
    np.testing.assert_array_equal(s.points, expected)
    names = [xyz[0] for frame in samples for xyz in frame]
    assert [s.fragment_names[i] for i in s.fragment_ids] == names
    assert s.warnings == []


def test_motive_121_unlabelled_header_rows_and_asset_columns(shared_data):
    path = shared_data / HMV
    facts, frames, samples = independent_parse(path)
    s = formats.read(path)
    assert s.format_version == "1.21" and s.fps == 120.0 and s.units == "m"
    assert s.n_frames == int(facts["Total Exported Frames"]) == 250
    assert list(s.counts) == [len(x) for x in samples]
    # 9 Marker columns of which 3 are empty in every frame (the data README).
    assert len(s.fragment_names) == 9 and set(s.counts) == {6}
    assert "Unlabeled:108" in s.fragment_names and "Rigid Body 1:Marker1" in s.fragment_names
    with_assets = formats.read(path, include_asset_markers=True)
    _, _, samples_all = independent_parse(path, types=("Marker", "Rigid Body Marker"))
    assert list(with_assets.counts) == [len(x) for x in samples_all]
    assert {"Rigid Body 1_1", "Rigid Body 1_2", "Rigid Body 1_3"} <= set(with_assets.fragment_names)


def test_header_only_export_is_an_empty_session_with_a_clear_warning(shared_data):
    path = shared_data / DEFAULT_EXPORT
    facts, frames, _ = independent_parse(path)
    s = formats.read(path)
    assert s.n_points == 0 and s.n_frames == len(frames) == int(facts["Total Exported Frames"]) == 1353
    assert s.fps == 360.0 and s.units == "mm"
    assert any("no marker columns" in w and "1353 frames" in w for w in s.warnings)


def test_small_chunks_give_the_same_session(shared_data):
    path = shared_data / MARKERS_ENABLED
    whole = read_motive_csv(path)
    chunked = read_motive_csv(path, chunk_bytes=1500)  # ~ one row per chunk
    np.testing.assert_array_equal(whole.points, chunked.points)
    np.testing.assert_array_equal(whole.offsets, chunked.offsets)
    np.testing.assert_array_equal(whole.fragment_ids, chunked.fragment_ids)


HAND_124 = (
    "Format Version,1.24,Take Name,hand,Capture Frame Rate,240.000000,Export Frame Rate,120.000000,"
    "Capture Start Time,2024-01-02 03.04.05.678 PM,Total Frames in Take,3,Total Exported Frames,3,"
    "Rotation Type,Quaternion,Length Units,Centimeters,Coordinate Space,Global\r\n"
    "\r\n"
    ",Type,Marker,Marker,Marker,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,Rigid Body,"
    "Rigid Body,Marker,Marker,Marker,Marker\r\n"
    ',Name,"Same",Same,Same,Same,Same,Same,Same,Same,Same,Same,Same,Same,Same,Same,Same\r\n'
    ',ID,1,1,1,"A","A","A","A","A","A","A","A",2,2,2,2\r\n'
    ",Parent,,,,,,,,,,,,,,,\r\n"
    ",,Position,Position,Position,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,"
    "Mean Marker Error,Position,Position,Position,Marker Quality\r\n"
    "Frame,Time (Seconds),TimeCode,X,Y,Z,X,Y,Z,W,X,Y,Z,,X,Y,Z,\r\n"
)


def test_hand_made_124_parent_row_timecode_rigid_body_and_shared_names(tmp_path):
    # Columns shifted by one TimeCode column: header rows above have one cell less, as
    # Motive pads them; here we pad the label rows so the layout lines up exactly.
    text = HAND_124.replace(",Type,", ",Type,,").replace(",Name,", ",Name,,").replace(",ID,", ",ID,,")
    text = text.replace(",Parent,", ",Parent,,").replace("\r\n,,Position", "\r\n,,,Position")
    body = ("10,0.083333,00:00:00:10,1.5,2.5,3.5,0,0,0,1,9,9,9,0.1,4,5,6,1\r\n"
            "11,0.091667,00:00:00:11,,,,0,0,0,1,9,9,9,0.1,7,8,9,1\r\n"
            "13,0.108333,00:00:00:13,1.25,-2,3e1,0,0,0,1,9,9,9,0.1,,,,\r\n")
    path = tmp_path / "hand.csv"
    path.write_text(text + body, newline="")
    s = formats.read(path)
    assert s.format_version == "1.24" and s.fps == 120.0 and s.units == "cm"
    assert list(s.frame_numbers) == [10, 11, 13]
    assert list(s.counts) == [2, 1, 1]
    # Two Marker columns both named "Same" (IDs 1 and 2) stay two fragments; rigid body skipped.
    assert s.fragment_names == ["Same", "Same"]
    assert list(s.fragment_ids) == [0, 1, 1, 0]
    np.testing.assert_allclose(s.points, [[1.5, 2.5, 3.5], [4, 5, 6], [7, 8, 9], [1.25, -2, 30]])
    np.testing.assert_allclose(s.times, [0, 1 / 120, 3 / 120])
    assert not any("unknown Motive format" in w for w in s.warnings)


def test_125_without_blank_line_and_colon_ids(tmp_path):
    path = tmp_path / "v125.csv"
    path.write_text("Format Version,1.25,Take Name,x,Export Frame Rate,120.000000,Length Units,Millimeters\n"
                    ",Type,Marker,Marker,Marker,Bone,Bone,Bone\n"
                    ",Name,Unlabeled 1000,Unlabeled 1000,Unlabeled 1000,900:Ab,900:Ab,900:Ab\n"
                    ",ID,9F:D842698FB0A611F0,9F:D842698FB0A611F0,9F:D842698FB0A611F0,1,1,1\n"
                    ",Parent,,,,,,\n,,Position,Position,Position,Position,Position,Position\n"
                    "Frame,Time (Seconds),X,Y,Z,X,Y,Z\n"
                    "100,0.833333,496.063,516.091,2854.694,1,2,3\n101,0.841667,496.231,516.068,2854.556,1,2,3\n")
    s = formats.read(path)
    assert s.fragment_names == ["Unlabeled 1000"] and list(s.frame_numbers) == [100, 101]
    np.testing.assert_allclose(s.frame_points(1), [[496.231, 516.068, 2854.556]], rtol=1e-7)
    assert s.warnings == []


def test_unknown_version_is_read_with_a_warning(tmp_path):
    path = tmp_path / "v9.csv"
    path.write_text("Format Version,9.99,Export Frame Rate,100,Length Units,Meters\n\n"
                    ",Type,Marker,Marker,Marker\n,Name,M,M,M\n,ID,1,1,1\n,,Position,Position,Position\n"
                    "Frame,Time,X,Y,Z\n0,0,1,2,3\n")
    s = formats.read(path)
    assert s.n_points == 1 and any("9.99" in w for w in s.warnings)


def make_session(seed=0, n_frames=40, units="mm", first=5):
    rng = np.random.default_rng(seed)
    frames, names = [], []
    for k in range(n_frames):
        present = [j for j in range(7) if rng.random() > 0.3]
        frames.append(rng.normal(scale=800, size=(len(present), 3)))
        names.append([f"Unlabeled {1000 + j + 10 * (k // 15)}" for j in present])
    return Session.from_frames(frames, frame_numbers=np.arange(first, first + n_frames), fps=120.0, names=names,
                               units=units)


@pytest.mark.parametrize("version", ["1.21", "1.23"])
def test_write_read_round_trip(tmp_path, version):
    s = make_session()
    path = tmp_path / "rt.csv"
    write_motive_csv(s, path, format_version=version)
    r = formats.read(path)
    assert r.format_version == version and r.units == "mm" and r.fps == 120.0
    # Same frames and named samples; coordinates to the file's 6 decimals (or float32, if coarser).
    assert_same_points(r, s)


def test_writer_empty_cells_and_header_layout(tmp_path):
    s = Session.from_frames([np.array([[1.0, 2.0, 3.0]]), np.zeros((0, 3)), np.array([[4.0, 5.0, 6.0]])],
                            frame_numbers=[0, 1, 2], fps=100.0, names=[["Unlabeled 7"], [], ["Marker1"]],
                            units="m")
    path = tmp_path / "w.csv"
    formats.write(s, path)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("Format Version,1.23,")
    assert "Export Frame Rate,100.000000" in lines[0] and "Length Units,Meters" in lines[0]
    assert lines[1] == ""
    assert lines[2] == ",Type,Marker,Marker,Marker,Marker,Marker,Marker"
    assert lines[3] == ",Name,Unlabeled 7,Unlabeled 7,Unlabeled 7,Marker1,Marker1,Marker1"
    assert lines[5] == ",,Position,Position,Position,Position,Position,Position"
    assert lines[6] == "Frame,Time (Seconds),X,Y,Z,X,Y,Z"
    assert lines[7] == "0,0.000000,1.000000,2.000000,3.000000,,,"
    assert lines[8] == "1,0.010000,,,,,,"
    assert lines[9] == "2,0.020000,,,,4.000000,5.000000,6.000000"


def test_points_without_ids_become_unnamed_columns(tmp_path):
    s = Session.from_frames([np.eye(3), np.ones((1, 3))], fps=50.0)
    path = tmp_path / "n.csv"
    write_motive_csv(s, path)
    r = formats.read(path)
    assert r.fragment_names == ["Unnamed 1", "Unnamed 2", "Unnamed 3"]
    np.testing.assert_allclose(r.points, s.points)


def test_two_points_with_one_id_in_a_frame_cannot_be_written(tmp_path):
    s = Session.from_frames([np.eye(3)[:2]], names=[["A", "A"]])
    with pytest.raises(ValueError, match="same fragment ID"):
        write_motive_csv(s, tmp_path / "x.csv")


def test_real_file_round_trip(shared_data, tmp_path):
    s = formats.read(shared_data / MARKERS_ENABLED)
    path = tmp_path / "again.csv"
    formats.write(s, path)
    r = formats.read(path)
    np.testing.assert_array_equal(r.points, s.points)  # the file's 6 decimals survive float32 exactly
    np.testing.assert_array_equal(r.offsets, s.offsets)
    assert r.fragment_names == s.fragment_names


def test_bench_read_take_and_command(tmp_path):
    import re
    import subprocess
    import sys
    from pathlib import Path

    from ropemocap_addon.core.bench.read_bench import make_take

    take = make_take(minutes=0.5, fps=120.0, n_markers=20, fragment_seconds=3.0, seed=2)
    assert take.n_frames == 3600 and 19 < take.counts.mean() <= 20
    assert len(take.fragment_names) > 20 * 5  # IDs fragment: ~10 per marker in 30 s
    root = Path(__file__).resolve().parents[2]
    run = subprocess.run([sys.executable, "-m", "ropemocap_addon", "bench", "read", "--minutes", "0.05",
                          "--no-pandas", "--dir", str(tmp_path)], capture_output=True, text=True, cwd=root,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    written = int(re.search(r"(\d+) points \(", run.stdout).group(1))
    read_back = int(re.search(r"read (\d+) points in 360 frames", run.stdout).group(1))
    assert written == read_back > 0 and "MB/s" in run.stdout and "peak RSS" in run.stdout

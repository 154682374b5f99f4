"""`info` and `convert` through the real command line (subprocess)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from ropemocap_addon.core import formats

ROOT = Path(__file__).resolve().parents[2]
MARKERS_ENABLED = "optitrack-motive-file-converter/test_markers_enabled.csv"


def cli(*args):
    return subprocess.run([sys.executable, "-m", "ropemocap_addon", *map(str, args)], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)


def test_info_json_matches_the_files_header(shared_data):
    path = shared_data / MARKERS_ENABLED
    with open(path, newline="") as f:
        first = next(csv.reader(f))
    facts = dict(zip(first[0::2], first[1::2], strict=False))
    run = cli("info", path, "--json")
    assert run.returncode == 0, run.stderr
    info = json.loads(run.stdout)
    assert info["format"] == "motive-csv" and info["format_version"] == facts["Format Version"]
    assert info["fps"] == float(facts["Export Frame Rate"])
    assert info["frames"] == int(facts["Total Exported Frames"])
    assert (info["first_frame"], info["last_frame"]) == (0, 1352)
    assert info["units"] == "mm" and info["up_axis"] == "Y"
    assert (info["points_per_frame_min"], info["points_per_frame_max"]) == (15, 18)
    assert info["fragments"] == 18 and info["take_name"] == facts["Take Name"]


def test_info_text(shared_data):
    run = cli("info", shared_data / "ezc3d" / "Qualisys.c3d")
    assert run.returncode == 0, run.stderr
    assert "format:      c3d" in run.stdout and "frame rate:  200 fps" in run.stdout
    assert "frames:      340 (numbered 705..1044)" in run.stdout
    assert "per frame min 55, median 55, max 55" in run.stdout


def test_info_on_a_header_only_export_warns(shared_data):
    run = cli("info", shared_data / "optitrack-motive-file-converter" / "test_default.csv")
    assert run.returncode == 0 and "warning:" in run.stdout and "no marker columns" in run.stdout


def test_convert_to_every_format_and_back(shared_data, tmp_path):
    src = shared_data / MARKERS_ENABLED
    original = formats.read(src)
    for name, extra in [("out.c3d", []), ("out.trc", []), ("out.csv", []), ("long.csv", ["--long"])]:
        out = tmp_path / name
        run = cli("convert", src, out, *extra)
        assert run.returncode == 0, run.stderr
        assert "wrote" in run.stdout
        back = formats.read(out)
        assert back.n_frames == original.n_frames and back.fps == original.fps and back.units == "mm"
        np.testing.assert_array_equal(back.counts, original.counts)
        np.testing.assert_allclose(back.points, original.points, atol=5e-4)


def test_convert_rotates_a_z_up_input_for_motive_csv(shared_data, tmp_path):
    out = tmp_path / "v.csv"
    run = cli("convert", shared_data / "ezc3d" / "Vicon.c3d", out)
    assert run.returncode == 0 and "rotated to Y-up" in run.stderr
    a, b = formats.read(shared_data / "ezc3d" / "Vicon.c3d"), formats.read(out)
    # Z-up (x, y, z) -> Y-up (x, z, -y): the same points, Y now up.
    np.testing.assert_allclose(b.points, np.stack([a.points[:, 0], a.points[:, 2], -a.points[:, 1]], 1), atol=5e-4)


def test_errors_are_one_line_and_non_zero(tmp_path, shared_data):
    run = cli("info", tmp_path / "nope.csv")
    assert run.returncode != 0 and run.stdout == ""
    assert len(run.stderr.strip().splitlines()) == 1 and "nope.csv" in run.stderr and "Traceback" not in run.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("Format Version,1.23,Export Frame Rate,100,Length Units,Meters\n\n,Type,Marker,Marker,Marker\n"
                   ",Name,A,A,A\n,ID,1,1,1\n,,Position,Position,Position\nFrame,Time,X,Y,Z\n0,0,1,zz,3\n")
    run = cli("convert", bad, tmp_path / "o.c3d")
    assert run.returncode != 0 and "line 8, column 4" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    run = cli("convert", shared_data / MARKERS_ENABLED, tmp_path / "o.xyz")
    assert run.returncode == 2 and "extension" in run.stderr
    existing = tmp_path / "exists.trc"
    existing.write_text("x")
    run = cli("convert", shared_data / MARKERS_ENABLED, existing)
    assert run.returncode == 2 and "--force" in run.stderr

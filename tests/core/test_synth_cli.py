"""`python -m ropemocap_addon synth ...` and the bundled sample_sessions/."""

from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.synth import Truth

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"


def test_synth_writes_capture_truth_and_bvh(tmp_path, capsys):
    out = tmp_path / "w.csv"
    assert main(["synth", "whip", str(out), "--seconds", "2", "--seed", "3"]) == 0
    line = capsys.readouterr().out.strip()
    truth = Truth.load(tmp_path / "w.truth.npz")
    assert (tmp_path / "w.bvh").read_text().startswith("HIERARCHY")
    session = formats.read(out)
    assert session.format == "motive-csv" and session.format_version == "1.23"
    assert session.n_frames == 240 and session.units == "mm" and session.up_axis == "Y"
    assert f"idle frame {truth.idle_frame}" in line and truth.rope_names_at_idle[0] in line
    k = session.frame_index(truth.idle_frame)
    names = session.frame_fragment_names(k)
    for j, name in enumerate(truth.rope_names_at_idle):
        p = session.frame_points(k)[names.index(name)]
        assert np.linalg.norm(p - truth.rope[k, j]) < 5.0  # mm
    # the file holds the same points in the same order as the truth's per-point arrays
    assert session.n_points == len(truth.point_kind)


def test_synth_long_csv_and_units(tmp_path):
    out = tmp_path / "h.csv"
    assert main(["synth", "hook_pickup", str(out), "--seconds", "1.5", "--long", "--units", "m",
                 "--no-corruption"]) == 0
    session = formats.read(out)
    truth = Truth.load(tmp_path / "h.truth.npz")
    assert session.format == "long-csv" and truth.units == "m"
    assert np.all(session.counts == 14 + 39)
    assert truth.rope[..., 1].max() < 3.0  # metres


def test_synth_rejects_bad_requests(tmp_path, capsys):
    assert main(["synth", "whip", str(tmp_path / "x.txt")]) != 0
    assert "must end in .csv" in capsys.readouterr().err
    assert main(["synth", "whip", str(tmp_path / "x.csv"), "--seconds", "0.5"]) != 0
    assert "at least 1.5 s" in capsys.readouterr().err
    assert main(["synth", "whip", str(tmp_path / "nofolder" / "x.csv")]) != 0


def _readme_rows():
    rows = {}
    for line in (SAMPLES / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and (SAMPLES / f"{cells[0]}.truth.npz").is_file():
            rows[cells[0]] = cells
    return rows


def test_sample_sessions_exist_with_a_readme_row_each():
    assert (SAMPLES / "jump_rope.csv").is_file(), "the demo command uses sample_sessions/jump_rope.csv"
    rows = _readme_rows()
    assert set(rows) >= {"jump_rope", "ribbon_swing", "hook_pickup", "whip", "floor_drag"}
    for name, cells in rows.items():
        truth = Truth.load(SAMPLES / f"{name}.truth.npz")
        assert cells[1] == f"{truth.fps:g}" and int(cells[2]) == truth.n_frames and cells[3] == truth.units
        assert int(cells[4]) == truth.idle_frame
        assert [c.strip(" `") for c in cells[5].split(",")] == truth.rope_names_at_idle
        assert (SAMPLES / f"{name}.csv").stat().st_size < 6e6
        assert (SAMPLES / f"{name}.bvh").is_file() == (name != "vicon_hybrid")


@pytest.mark.slow
def test_sample_jump_rope_csv_matches_its_truth():
    session = formats.read(SAMPLES / "jump_rope.csv")
    truth = Truth.load(SAMPLES / "jump_rope.truth.npz")
    assert session.n_points == len(truth.point_kind)
    f = session.point_frame_index
    rope = (truth.point_kind == 0) & ~truth.point_merged
    err = np.linalg.norm(session.points[rope] - truth.rope[f[rope], truth.point_marker[rope]], axis=1)
    assert err.max() < 6 * truth.corruption["jitter_m"] * 1000

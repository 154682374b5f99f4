"""The `track` command's fixed contract: arguments, the three files, one-line errors."""

import json

import numpy as np
import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.bench.kinematic_take import make_take
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.commands.track import read_track_outputs


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    session, truth = make_take(seconds=2.0, seed=4)
    path = tmp_path_factory.mktemp("take") / "take.csv"
    formats.write(session, path)
    return path, formats.read(path), truth


def run_track(path, out, *extra):
    return main(["track", str(path), "--out", str(out), *extra])


def test_writes_the_three_files(take, tmp_path):
    path, session, truth = take
    out = tmp_path / "out"
    rc = run_track(path, out, "--init-frame", str(truth.idle_frame), "--select-ids", *truth.rope_names_at_idle)
    assert rc == 0
    lines = (out / "rope_traces.csv").read_text().splitlines()
    assert lines[0] == "frame,trace,x,y,z,status"
    rows = [ln.split(",") for ln in lines[1:]]
    n_traces = len(truth.rope_names_at_idle)
    assert len(rows) == session.n_frames * n_traces
    frames = np.array([int(r[0]) for r in rows]).reshape(session.n_frames, n_traces)
    traces = np.array([int(r[1]) for r in rows]).reshape(session.n_frames, n_traces)
    np.testing.assert_array_equal(frames[:, 0], session.frame_numbers)
    np.testing.assert_array_equal(traces[0], np.arange(n_traces))
    status = np.array([r[5] for r in rows])
    assert set(status) <= {"observed", "invented"}
    assert all(len(r[2].split(".")[1]) >= 6 for r in rows[:50])
    # observed rows are input points of that frame, unchanged
    xyz = np.array([[float(v) for v in r[2:5]] for r in rows], dtype=np.float32)
    for i in np.flatnonzero(status == "observed")[::37]:
        k = session.frame_index(int(rows[i][0]))
        pts = session.frame_points(k)
        assert np.any(np.all(pts == xyz[i], axis=1))
    char = (out / "character.csv").read_text().splitlines()
    assert char[0] == "frame,track,x,y,z"
    n_obs = int(np.count_nonzero(status == "observed"))
    assert len(char) - 1 == session.n_points - n_obs
    report = json.loads((out / "report.json").read_text())
    assert report["frames"] == session.n_frames and report["traces"] == n_traces
    assert report["observed"] == n_obs and report["invented"] == len(rows) - n_obs
    assert len(report["longest_gap_per_trace"]) == n_traces
    assert report["parameters"]["method"] == "default" and "rope" in report["timings"]
    # reading the folder back gives the same labels
    back = read_track_outputs(out, session)
    assert int(np.count_nonzero(back.point_trace >= 0)) == n_obs


def test_thesis_online_options(take, tmp_path):
    path, session, truth = take
    out = tmp_path / "t"
    rc = run_track(path, out, "--init-frame", str(truth.idle_frame), "--select-auto", "--method", "thesis",
                   "--online", "--gamma", "0.05", "--max-temp-markers", "3")
    assert rc == 0
    report = json.loads((out / "report.json").read_text())
    assert report["parameters"]["method"] == "thesis"
    assert report["parameters"]["gamma_m"] == 0.05 and report["parameters"]["max_temp_markers"] == 3
    assert any("confidence" in n for n in report["notes"])


@pytest.mark.parametrize("args, message", [
    (["--init-frame", "99999", "--select-auto"], "init frame 99999 is not in the take"),
    (["--init-frame", "30", "--select-ids", "Unlabeled 1"], "unknown marker name"),
    (["--init-frame", "30", "--select-box", "9e6", "9e6", "9e6", "9e6", "9e6", "9e6"], "holds no point"),
    (["--init-frame", "30", "--select-auto", "--gamma", "-1"], "--gamma must be a positive"),
])
def test_bad_arguments_one_line_nothing_written(take, tmp_path, capsys, args, message):
    path, _, _ = take
    out = tmp_path / "bad"
    rc = run_track(path, out, *args)
    err = capsys.readouterr().err
    assert rc != 0
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def test_too_few_markers(take, tmp_path, capsys):
    path, _, truth = take
    rc = run_track(path, tmp_path / "few", "--init-frame", str(truth.idle_frame), "--select-ids",
                   *truth.rope_names_at_idle[:2])
    err = capsys.readouterr().err
    assert rc != 0 and "at least 3" in err and not (tmp_path / "few").exists()


def test_selection_options_are_exclusive_and_required(take, tmp_path, capsys):
    path, _, _ = take
    with pytest.raises(SystemExit):
        run_track(path, tmp_path / "x", "--init-frame", "0")
    with pytest.raises(SystemExit):
        run_track(path, tmp_path / "x", "--init-frame", "0", "--select-auto", "--select-ids", "a")

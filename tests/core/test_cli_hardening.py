"""The reproducers of issue 19: each is one line on stderr naming the file and what to do, a non-zero
exit, nothing written (and never a hang, a traceback or a numpy warning)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ropemocap_addon.core import formats
from ropemocap_addon.core.bench.kinematic_take import make_take
from ropemocap_addon.core.cli import EXIT_BROKEN_PIPE, main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    session, truth = make_take(seconds=2.0, seed=4)
    path = tmp_path_factory.mktemp("take") / "take.csv"
    formats.write(session, path)
    return path, truth


def one_line_error(capsys, rc, *words):
    err = capsys.readouterr().err
    assert rc != 0, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err and "Warning" not in err, err
    for word in words:
        assert word in err, err
    return err


def with_rate(path: Path, rate: str, folder: Path) -> Path:
    """The take with its Export Frame Rate rewritten as `rate` (as a damaged header would say it)."""
    out = folder / f"rate_{rate}.csv"
    out.write_text(path.read_text().replace("Export Frame Rate,120.000000", f"Export Frame Rate,{rate}", 1))
    return out


@pytest.mark.parametrize("rate, words", [
    ("1e-30", ["below 1 fps", "2e+31 m"]), ("1e-20", ["below 1 fps"]), ("1e-06", ["2e+07 m"]),
    ("0.001", ["below 1 fps"]), ("0.1", ["200 m"]), ("2", ["would have to be 100 m", "--gamma"]),
    ("1e9", ["above 100000 fps"]),
])
def test_absurd_frame_rates_are_refused_up_front(take, tmp_path, capsys, rate, words):
    path, truth = take
    bad = with_rate(path, rate, tmp_path)
    t = time.perf_counter()
    rc = main(["track", str(bad), "--out", str(tmp_path / "out"), "--init-frame", str(truth.idle_frame),
               "--select-auto"])
    assert time.perf_counter() - t < 30  # refused before any tracking (the hang was 300 s and more)
    one_line_error(capsys, rc, str(bad), *words)
    assert not (tmp_path / "out").exists() and [p.name for p in tmp_path.iterdir()] == [bad.name]


@pytest.mark.parametrize("args, words", [
    (["--gamma", "1e300"], ["--gamma must be a positive length", "up to 20", "1e+300"]),
    (["--gamma", "nan"], ["--gamma must be a positive length"]),
])
def test_absurd_search_radius(take, tmp_path, capsys, args, words):
    path, truth = take
    rc = main(["track", str(path), "--out", str(tmp_path / "out"), "--init-frame", str(truth.idle_frame),
               "--select-auto", *args])
    one_line_error(capsys, rc, *words)
    assert list(tmp_path.iterdir()) == []


def test_an_out_that_names_no_folder(take, tmp_path, capsys, monkeypatch):
    path, truth = take
    monkeypatch.chdir(tmp_path)
    for out in ("", ".", ".."):
        rc = main(["track", str(path), "--out", out, "--init-frame", str(truth.idle_frame), "--select-auto"])
        one_line_error(capsys, rc, "names no folder")
    assert list(tmp_path.iterdir()) == []


def test_duplicated_select_ids(take, tmp_path, capsys):
    path, truth = take
    names = list(truth.rope_names_at_idle)
    rc = main(["track", str(path), "--out", str(tmp_path / "o"), "--init-frame", str(truth.idle_frame),
               "--select-ids", *names, names[1]])
    one_line_error(capsys, rc, f"--select-ids names {names[1]!r} more than once")
    assert list(tmp_path.iterdir()) == []


def test_a_box_around_the_whole_body_is_not_a_rope(take, tmp_path, capsys):
    path, truth = take
    big = ["-1000000", "-1000000", "-1000000", "1000000", "1000000", "1000000"]
    rc = main(["track", str(path), "--out", str(tmp_path / "o"), "--init-frame", str(truth.idle_frame),
               "--select-box", *big])
    one_line_error(capsys, rc, "more than a rope has markers (at most 40")
    assert list(tmp_path.iterdir()) == []


def with_last_frame(path: Path, frame: str, out: Path) -> tuple[Path, int]:
    """The take with its last row's frame number replaced by `frame`; -> (file, that row's line)."""
    lines = path.read_text().splitlines(keepends=True)
    lines[-1] = f"{frame}," + lines[-1].split(",", 1)[1]
    out.write_text("".join(lines))
    return out, len(lines)


def test_convert_to_c3d_refuses_a_jump_to_frame_1e8(take, tmp_path, capsys):
    jump, _ = with_last_frame(take[0], "100000000", tmp_path / "jump.csv")
    rc = main(["convert", str(jump), str(tmp_path / "jump.c3d")])
    one_line_error(capsys, rc, "jump.c3d", "GB", "jumps from frame")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["jump.csv"]


def test_a_frame_number_from_2_63_on(take, tmp_path, capsys):
    big, line = with_last_frame(take[0], "9223372036854775808", tmp_path / "big.csv")
    rc = main(["info", str(big)])
    one_line_error(capsys, rc, f"line {line}, column 1", "2^53")
    assert "-9223372036854775808" not in capsys.readouterr().out


def test_a_reader_closing_the_pipe_ends_the_run_quietly(take):
    path, _ = take
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c",
                             "import sys, time; sys.stdin.read(); from ropemocap_addon.core.cli import main; "
                             "sys.exit(main(sys.argv[1:]))", "info", "--json", str(path)],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    proc.stdout.close()  # `| head` that has already gone: every write meets a closed pipe
    _, err = proc.communicate(b"", timeout=120)
    assert proc.returncode == EXIT_BROKEN_PIPE and err == b"", err.decode()

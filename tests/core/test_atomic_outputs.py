"""Outputs are all or nothing: whatever moment a run dies, the old output or the new one is there, whole."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest

from ropemocap_addon.core import atomic, formats
from ropemocap_addon.core.bench.read_bench import make_take
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.commands.track import OUTPUT_FILES, write_track_outputs
from ropemocap_addon.core.errors import CommandError
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

DEAD_PID = 2**22 + 12345  # above Linux's pid_max default: no process has it


def hidden(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


# --- atomic_file / atomic_folder ----------------------------------------------------------------------

def test_atomic_file_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic.atomic_file(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert target.read_text() == "old" and hidden(tmp_path) == []
    with atomic.atomic_file(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new" and hidden(tmp_path) == []


def test_atomic_folder_replaces_an_existing_folder_in_one_step(tmp_path):
    target = tmp_path / "res"
    for text in ("one", "two"):
        with atomic.atomic_folder(target) as tmp:
            (tmp / "a.txt").write_text(text)
    assert (target / "a.txt").read_text() == "two" and hidden(tmp_path) == []
    with pytest.raises(KeyboardInterrupt), atomic.atomic_folder(target) as tmp:
        (tmp / "a.txt").write_text("three")
        raise KeyboardInterrupt
    assert (target / "a.txt").read_text() == "two" and hidden(tmp_path) == []


def test_without_an_exchange_a_run_killed_between_two_renames_is_put_back(tmp_path, monkeypatch):
    monkeypatch.setattr(atomic, "_exchange", lambda a, b: False)  # e.g. macOS, Windows
    target = tmp_path / "res"
    with atomic.atomic_folder(target) as tmp:
        (tmp / "a.txt").write_text("new")
    assert (target / "a.txt").read_text() == "new" and hidden(tmp_path) == []
    # what a kill between "target -> .old" and ".res -> target" leaves: no target, the old set hidden
    os.rename(target, tmp_path / f".res.old.{DEAD_PID}.0123abcd")
    (tmp_path / f".res.res.{DEAD_PID}.4567cdef").mkdir()
    assert not target.exists()
    atomic.clean_leftovers(target)
    assert (target / "a.txt").read_text() == "new" and hidden(tmp_path) == []


def test_leftovers_of_dead_runs_go_and_those_of_live_runs_stay(tmp_path):
    target = tmp_path / "res"
    mine = tmp_path / f".res.res.{os.getpid()}.89abcdef"
    dead = [tmp_path / f".res.res.{DEAD_PID}.01234567", tmp_path / f".res.{DEAD_PID}.01234567.tmp",
            tmp_path / ".res.k2j3h4g5"]  # the last: a killed run of the version before (tempfile.mkdtemp)
    for p in (mine, dead[0], dead[2]):
        p.mkdir()
    dead[1].write_text("partial")
    (dead[2] / "report.json").write_text("{}")
    other = tmp_path / ".resume.txt"
    other.write_text("not ours")
    settings = tmp_path / ".res.settings"  # 8 letters like a mkdtemp name, but not ours: kept
    settings.mkdir()
    (settings / "user.cfg").write_text("keep")
    removed = atomic.clean_leftovers(target, legacy_files=OUTPUT_FILES)
    assert sorted(removed) == sorted(dead)
    assert mine.exists() and other.exists() and (settings / "user.cfg").exists()


# --- the track folder ---------------------------------------------------------------------------------

def fake_result(session, r: int, seed: int, tag: str) -> TrackResult:
    """A TrackResult of the right shapes for `session` (the writer only needs shapes and values)."""
    rng = np.random.default_rng(seed)
    f, n = session.n_frames, session.n_points
    status = np.where(rng.random((f, r)) < 0.9, OBSERVED, INVENTED).astype(np.uint8)
    index = np.full((f, r), -1, dtype=np.int64)
    point_trace = np.full(n, -1, dtype=np.int32)
    counts = session.counts
    for j in range(r):  # trace j observes the j-th point of its frames (when the frame has one)
        ok = (status[:, j] == OBSERVED) & (counts > j)
        status[~ok & (status[:, j] == OBSERVED), j] = INVENTED
        index[ok, j] = session.offsets[:-1][ok] + j
        point_trace[index[ok, j]] = j
    rope = rng.normal(scale=500.0, size=(f, r, 3)).astype(np.float32)
    track = np.where(point_trace < 0, rng.integers(-1, 40, n), -2).astype(np.int32)
    return TrackResult(frame_numbers=session.frame_numbers.copy(), rope=rope, rope_status=status,
                       rope_point_index=index, point_trace=point_trace, point_track=track,
                       rest_spacing=np.full(r - 1, 150.0), init_frame=int(session.frame_numbers[0]),
                       params={"method": "default"}, timings={"rope": 1.0}, notes=[tag])


def snapshot(folder):
    """The three files' content; report.json without its timings (they differ run to run)."""
    report = json.loads((folder / "report.json").read_text())
    report.pop("timings")
    return (folder / "rope_traces.csv").read_bytes(), (folder / "character.csv").read_bytes(), report


@pytest.fixture(scope="module")
def long_take():
    session = make_take(0.5, 120.0, 50, 36.0, seed=3)  # 3,600 frames, 180,000 points: ~0.4 s to write
    return session, fake_result(session, 12, 1, "set A"), fake_result(session, 12, 2, "set B")


@pytest.mark.skipif(not hasattr(os, "fork"), reason="the kill test forks a writer (POSIX)")
def test_a_track_write_killed_at_50_random_moments_leaves_the_old_or_the_new_set_whole(long_take, tmp_path):
    session, a, b = long_take
    refs = {}
    for name, result in (("A", a), ("B", b)):
        refs[name] = snapshot(write_track_outputs(result, session, tmp_path / f"ref_{name}"))
    out = tmp_path / "work" / "res"
    seconds = 0.0
    # how long one whole write takes here, timed as the kills see it: in a forked writer, from the fork to
    # its end (a forked writer runs slower than this process, on pages it copies as it writes; the slowest
    # of three: a shared machine)
    for result in (a, b, a):
        t = time.perf_counter()
        pid = os.fork()
        if pid == 0:
            try:
                write_track_outputs(result, session, out)
            finally:
                os._exit(0)
        os.waitpid(pid, 0)
        seconds = max(seconds, time.perf_counter() - t)
    rng = np.random.default_rng(19)
    seen = {"A": 0, "B": 0}
    for i in range(50):
        result = b if i % 2 == 0 else a  # each run replaces the other set (if it gets that far)
        pid = os.fork()
        if pid == 0:  # the writer: dies by SIGKILL somewhere in its write, or finishes
            try:
                write_track_outputs(result, session, out)
            finally:
                os._exit(0)
        time.sleep(rng.uniform(0.0, 1.5 * seconds))  # a third of the kills come after the swap
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        now = snapshot(out)
        which = [name for name, ref in refs.items() if ref == now]
        assert which, f"kill {i}: the folder is neither the old set nor the new set"
        seen[which[0]] += 1
    write_track_outputs(a, session, out)  # the next run removes what the killed runs left
    assert hidden(out.parent) == [] and sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    assert seen["A"] and seen["B"], seen  # the kills fell both before and after the swap
    print(f"50 kills of a {seconds:.2f} s write: the folder held set A {seen['A']} times, set B {seen['B']} times")


def test_track_refuses_a_folder_of_other_files_and_an_empty_out(long_take, tmp_path, capsys):
    session, a, _ = long_take
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(CommandError, match=r"holds files 'track' did not write \(notes.txt\)"):
        write_track_outputs(a, session, out)
    assert (out / "notes.txt").read_text() == "keep me"
    for bad in ("", ".", ".."):
        with pytest.raises(CommandError, match="names no folder"):
            write_track_outputs(a, session, bad)


# --- convert --force -------------------------------------------------------------------------------------

@pytest.mark.skipif(not hasattr(os, "fork"), reason="forks a writer (POSIX)")
def test_convert_force_killed_mid_write_keeps_the_old_target(tmp_path):
    session = make_take(0.5, 120.0, 60, 36.0, seed=5)
    source = tmp_path / "take.csv"
    formats.write(session, source)
    target = tmp_path / "take.trc"
    target.write_text("the old target\n")
    t = time.perf_counter()
    assert main(["convert", str(source), str(tmp_path / "timing.trc")]) == 0
    seconds = time.perf_counter() - t
    whole = (tmp_path / "timing.trc").read_bytes()
    rng = np.random.default_rng(7)
    for _ in range(6):
        pid = os.fork()
        if pid == 0:
            try:
                os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
                main(["convert", str(source), str(target), "--force"])
            finally:
                os._exit(0)
        time.sleep(rng.uniform(0.0, 0.9 * seconds))
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        content = target.read_bytes()
        assert content in (b"the old target\n", whole.replace(b"timing.trc", b"take.trc"))
    assert main(["convert", str(source), str(target), "--force"]) == 0
    assert hidden(tmp_path) == []

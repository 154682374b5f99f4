"""`build DIR` on Dask distributed (blender/batch_dask.py): a LocalCluster for --jobs N, an existing
scheduler for --scheduler; a broken take reported, a worker killed mid-take survived by one retry (and
a take whose workers die twice reported), Ctrl+C cancelling what has not started.

The takes are short synthetic jump ropes (core.synth, 1.5 s at 120 Hz: about 2 s each to build).
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
    pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="needs dask distributed"),
]

REPO = Path(__file__).resolve().parents[2]
GOOD = ("t1", "t2", "t3")


@pytest.fixture(scope="module")
def takes(tmp_path_factory) -> Path:
    """A folder of three short takes and one file that is not a capture."""
    from ropemocap_addon.core import formats
    from ropemocap_addon.core.synth import generate

    folder = tmp_path_factory.mktemp("takes")
    for seed, name in enumerate(GOOD, start=1):
        session, _truth = generate("jump_rope", seed=seed, seconds=1.5, units="mm")
        formats.write(session, folder / f"{name}.csv")
    (folder / "broken.csv").write_text("Format Version,1.23\nthis is not a capture\n")
    return folder


def build_argv(takes: Path, out: Path, *extra) -> list[str]:
    return [sys.executable, "-m", "ropemocap_addon", "build", str(takes), "--out", str(out), "--select-auto",
            *map(str, extra)]


def env() -> dict:
    e = {k: v for k, v in os.environ.items() if k != "ROPEMOCAP_PROGRESS"}
    e["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in [e.get("PYTHONPATH")] if p])
    return e


def read_summary(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {row["take"]: row for row in csv.DictReader(fh)}


def assert_blend(path: Path):
    """A whole .blend: Blender opens it and finds the take's rope in it."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(path))
    try:
        assert any(ob.get("ropemocap_role") == "rope_curve" for ob in bpy.data.objects), path
    finally:
        bpy.ops.wm.read_homefile(use_empty=True)


def take_children(take_names) -> dict[str, list]:
    """The running `build` processes of these takes (a worker's child each), by take."""
    import psutil

    found: dict[str, list] = {}
    for proc in psutil.process_iter(["cmdline"]):
        cmd = proc.info["cmdline"] or []
        if "build" in cmd and "--summary-json" in cmd and "-c" not in cmd:
            stem = Path(cmd[cmd.index("build") + 1]).stem
            if stem in take_names:
                found.setdefault(stem, []).append(proc)
    return found


@pytest.mark.parametrize("dask", [True, False], ids=["local-cluster", "no-dask"])
def test_local_cluster_builds_the_good_takes_and_reports_the_broken_one(takes, tmp_path, dask):
    out = tmp_path / "out"
    proc = subprocess.run(build_argv(takes, out, "--jobs", 2, *([] if dask else ["--no-dask"])), cwd=REPO,
                          capture_output=True, text=True, timeout=240, env=env())
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert ("on a local cluster of 2 worker processes" in proc.stdout) == dask
    rows = read_summary(out)
    assert set(rows) == {*GOOD, "broken"}
    for name in GOOD:
        assert rows[name]["status"] == "ok", rows[name]
        assert int(rows[name]["frames"]) == 180 and int(rows[name]["traces"]) >= 2
        assert rows[name]["attempts"] == "1" and rows[name]["workers"].startswith("tcp://") == dask
        assert_blend(out / f"{name}.blend")
    assert rows["broken"]["status"].startswith("failed: ") and "broken.csv" in rows["broken"]["status"]
    assert sorted(p.name for p in out.glob("*.blend")) == [f"{n}.blend" for n in GOOD]
    assert "1 of 4 takes failed" in proc.stderr and "Traceback" not in proc.stderr
    assert not list(out.glob(".ropemocap-attempts-*"))  # the run's ledger is gone


def test_a_worker_killed_mid_take(takes, tmp_path):
    """t1's worker is SIGKILLed while t1 builds: retried on another worker, built. t2's workers are
    killed on both attempts: reported, not tried a third time. The others go on."""
    out = tmp_path / "out"
    client = subprocess.Popen(build_argv(takes, out, "--jobs", 2), cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env())
    kills = {"t1": 1, "t2": 2}
    killed: dict[str, list[int]] = {"t1": [], "t2": []}
    victims = []  # the take processes whose worker was killed
    deadline = time.monotonic() + 180
    while client.poll() is None and any(len(killed[t]) < n for t, n in kills.items()):
        assert time.monotonic() < deadline, "the takes to kill never ran"
        for stem, procs in take_children(set(kills)).items():
            for child in procs:
                if len(killed[stem]) >= kills[stem] or child.pid in killed[stem]:
                    continue
                if time.time() - child.create_time() < 0.5:  # in the middle of the take, not at its start
                    continue
                worker = child.parent()
                os.kill(worker.pid, signal.SIGKILL)
                killed[stem].append(child.pid)
                victims.append(child)
        # (no waiting here: while this loop waited for one victim, a short retried take could run to its
        # end before it was seen, and the kill the test needs never came)
        time.sleep(0.05)
    children_died = []
    for child in victims:
        try:
            child.wait(timeout=10)  # the take's process dies with its worker
            children_died.append(child.pid)
        except Exception:  # noqa: BLE001 - counted below
            pass
    stdout, stderr = client.communicate(timeout=240)
    assert [len(killed[t]) for t in ("t1", "t2")] == [1, 2], stdout + stderr
    assert len(children_died) == 3  # no take process outlived its worker
    assert client.returncode == 1, stdout + stderr
    rows = read_summary(out)
    assert rows["t1"]["status"] == "ok" and rows["t1"]["attempts"] == "2", rows["t1"]
    first, second = rows["t1"]["workers"].split("; ")
    assert first.endswith(" (died)") and second.startswith("tcp://") and first[:-len(" (died)")] != second
    assert_blend(out / "t1.blend")
    assert rows["t2"]["status"].startswith("failed: the worker building it died 2 times"), rows["t2"]
    assert rows["t3"]["status"] == "ok" and rows["broken"]["status"].startswith("failed: ")
    assert_blend(out / "t3.blend")
    assert not (out / "t2.blend").exists() and not list(out.glob("*.blend@"))
    assert "attempt 2" in stdout  # the retry is said as it happens too


def test_ctrl_c_cancels_what_has_not_started(takes, tmp_path):
    out = tmp_path / "out"
    client = subprocess.Popen(build_argv(takes, out, "--jobs", 1), cwd=REPO, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env(), start_new_session=True)
    deadline = time.monotonic() + 120
    while not take_children({"broken", *GOOD}):  # the first take is building
        assert client.poll() is None and time.monotonic() < deadline, client.communicate()
        time.sleep(0.05)
    time.sleep(0.5)
    os.killpg(client.pid, signal.SIGINT)  # as a terminal's Ctrl+C: the whole process group
    stdout, stderr = client.communicate(timeout=120)
    assert client.returncode == 130, stdout + stderr
    assert "Traceback" not in stderr and "interrupted" in stderr
    rows = read_summary(out)
    assert set(rows) == {*GOOD, "broken"}
    cancelled = [t for t, r in rows.items() if r["status"] == "cancelled"]
    assert len(cancelled) >= 2  # one worker: at most two takes started (the broken one ends fast)
    for name in cancelled:
        assert rows[name]["attempts"] == "0" and not (out / f"{name}.blend").exists()
    for blend in out.glob("*.blend"):
        assert_blend(blend)  # only whole .blend files
    assert not list(out.glob("*.blend@"))


def test_an_existing_scheduler_and_worker_from_the_dask_command_line(takes, tmp_path):
    dask = Path(sys.executable).with_name("dask")
    sched_file = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--no-dashboard", "--scheduler-file", str(sched_file)],
                                      cwd=tmp_path, env=env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() or not sched_file.read_text().strip():
            assert procs[0].poll() is None and time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard", "--name", "farm-1"], cwd=tmp_path, env=env(),
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        folder = tmp_path / "two"
        folder.mkdir()
        for name in ("t1", "t2"):
            (folder / f"{name}.csv").write_bytes((takes / f"{name}.csv").read_bytes())
        out = tmp_path / "out"
        proc = subprocess.run(build_argv(folder, out, "--scheduler", address), cwd=REPO, capture_output=True,
                              text=True, timeout=240, env=env())
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert f"on {address}" in proc.stdout
        rows = read_summary(out)
        assert {r["status"] for r in rows.values()} == {"ok"} and set(rows) == {"t1", "t2"}
        assert len({r["workers"] for r in rows.values()}) == 1  # the one worker built both
        assert rows["t1"]["workers"].startswith("tcp://127.0.0.1:") and rows["t1"]["workers"] != address
        for name in ("t1", "t2"):
            assert_blend(out / f"{name}.blend")
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_scheduler_that_is_not_there(takes, tmp_path):
    proc = subprocess.run(build_argv(takes, tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9"), cwd=REPO,
                          capture_output=True, text=True, timeout=120, env=env())
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "tcp://127.0.0.1:9: cannot connect" in proc.stderr and "dask scheduler" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not list((tmp_path / "out").glob(".ropemocap-attempts-*"))  # nothing left behind


def test_the_add_on_in_blender_needs_no_dask_nor_tqdm():
    """Registered in Blender (the panel, the operators) with dask, distributed and tqdm made unimportable."""
    code = ("import sys\n"
            "for name in ('dask', 'distributed', 'tqdm'):\n"
            "    sys.modules[name] = None\n"
            "import bpy, ropemocap_addon\n"
            "ropemocap_addon.register()\n"
            "from ropemocap_addon.core import progress\n"
            "assert not progress.bar(total=3, unit='take').shown\n"
            "ropemocap_addon.unregister()\n"
            "print('registered')\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120,
                          env={**env(), "ROPEMOCAP_PROGRESS": "1"})
    assert proc.returncode == 0 and "registered" in proc.stdout, proc.stderr


def on_a_terminal(argv) -> tuple[int, str]:
    """Run argv with a pseudo-terminal as stdin/stdout/stderr (80 x 24 by default); (exit code, all it drew)."""
    import pty

    leader, follower = pty.openpty()
    proc = subprocess.Popen(argv, cwd=REPO, stdin=follower, stdout=follower, stderr=follower, env=env())
    os.close(follower)
    drawn = b""
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:  # the terminal closed: the command ended
            break
        if not chunk:
            break
        drawn += chunk
    os.close(leader)
    return proc.wait(timeout=60), drawn.decode(errors="replace")


def test_progress_bars_on_a_terminal(takes, tmp_path):
    folder = tmp_path / "one"
    folder.mkdir()
    (folder / "t1.csv").write_bytes((takes / "t1.csv").read_bytes())
    (folder / "broken.csv").write_bytes((takes / "broken.csv").read_bytes())
    code, drawn = on_a_terminal(build_argv(folder, tmp_path / "out", "--jobs", 1))
    assert code == 1, drawn
    assert "build:" in drawn and "take/s" in drawn and "failed=1" in drawn and "\r" in drawn  # the client's bar
    assert "t1: ok" in drawn and "1 of 2 takes failed" in drawn
    code, drawn = on_a_terminal([sys.executable, "-m", "ropemocap_addon", "build", str(folder / "t1.csv"),
                                 "--out", str(tmp_path / "t1.blend"), "--select-auto"])
    assert code == 0, drawn
    assert "build t1.csv: track:" in drawn and "%|" in drawn  # one take: the tracker's progress

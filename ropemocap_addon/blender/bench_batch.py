"""`bench batch`: a folder of takes built three ways, in takes per minute and the overhead per take.

    python -m ropemocap_addon bench batch [--takes 12] [--seconds 1.5] [--keep DIR]

The takes are synthetic jump ropes (core.synth, seeds 1..N) built with `build DIR --select-auto`:

- ``--jobs 2 --no-dask``: the thread pool, two child processes of the client at a time;
- ``--jobs 1``: a Dask LocalCluster of one worker process;
- ``--jobs 2``: a Dask LocalCluster of two worker processes.

Each run is the whole command (cluster start and stop included), timed from outside. The overhead
per take is the time a slot (a worker, or a thread-pool job) spends not running a take's own
process: (wall x slots - sum of the takes' process times) / takes. The scheduler's own share of it
is measured apart: a no-op task's round trip (submit -> result, one at a time) on a LocalCluster of
two workers, and that cluster's start and stop. It prints what it measured; it asserts nothing.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..core import progress

CONFIGS = (
    ("--jobs 2 (no Dask)", 2, ["--jobs", "2", "--no-dask"]),
    ("1 local worker", 1, ["--jobs", "1"]),
    ("2 local workers", 2, ["--jobs", "2"]),
)


def add_arguments(parser):
    parser.add_argument("--takes", type=int, default=12, help="takes in the folder (default 12)")
    parser.add_argument("--seconds", type=float, default=1.5, help="each take's length in seconds (default 1.5)")
    parser.add_argument("--keep", metavar="DIR", help="build in DIR and keep it (default: a temporary folder)")


def make_takes(folder: Path, n: int, seconds: float) -> list[Path]:
    from ..core import formats
    from ..core.synth import generate

    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in range(1, n + 1):
        session, _truth = generate("jump_rope", seed=seed, seconds=seconds, units="mm")
        path = folder / f"take_{seed:03d}.csv"
        formats.write(session, path)
        paths.append(path)
    return paths


def _noop(i):
    return i


def scheduler_overhead(n: int) -> tuple[float, float]:
    """(seconds to start and stop a LocalCluster of 2 workers, mean seconds of a no-op task's round trip)."""
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        started = time.perf_counter() - t0
        client.submit(_noop, -1, pure=False).result()  # the first task pays the workers' imports
        t1 = time.perf_counter()
        for i in range(n):
            client.submit(_noop, i, pure=False).result()
        roundtrip = (time.perf_counter() - t1) / n
        t2 = time.perf_counter()
    return started + (time.perf_counter() - t2), roundtrip


def run(args) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.keep) if args.keep else Path(tmp)
        takes = make_takes(root / "takes", args.takes, args.seconds)
        env = dict(os.environ)
        package_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = os.pathsep.join([package_root] + [p for p in [env.get("PYTHONPATH")] if p])
        print(f"bench batch: {len(takes)} synthetic takes of {args.seconds:g} s at 120 Hz, "
              f"{os.cpu_count()} CPUs (load average {os.getloadavg()[0]:.1f} at the start), "
              f"Python {sys.version.split()[0]}")
        rows = []
        with progress.bar(total=len(CONFIGS), desc="bench batch", unit="run") as bar:
            for name, slots, flags in CONFIGS:
                out = root / ("out_" + name.split(" (")[0].replace(" ", "_").replace("--", ""))
                t0 = time.perf_counter()
                proc = subprocess.run([sys.executable, "-m", "ropemocap_addon", "build", str(root / "takes"),
                                       "--out", str(out), "--select-auto", *flags],
                                      capture_output=True, text=True, env=env)
                wall = time.perf_counter() - t0
                with open(out / "summary.csv", newline="") as fh:
                    summary = list(csv.DictReader(fh))
                ok = sum(r["status"] == "ok" for r in summary)
                busy = sum(float(r["seconds"] or 0) for r in summary)
                rows.append((name, wall, ok, busy, (wall * slots - busy) / len(takes), proc.returncode))
                bar.update(1)
        start_stop, roundtrip = scheduler_overhead(len(takes))
    print(f"{'run':<20} {'wall s':>7} {'built':>6} {'takes/min':>9} {'take s (mean)':>13} {'overhead/take s':>15}")
    for name, wall, ok, busy, overhead, code in rows:
        print(f"{name:<20} {wall:7.1f} {ok:>3}/{len(takes):<2} {60 * len(takes) / wall:9.1f} "
              f"{busy / len(takes):13.2f} {overhead:15.2f}" + (f"  (exit {code})" if code else ""))
    print(f"Dask LocalCluster of 2 workers: start + stop {start_stop:.2f} s; a no-op task's round trip "
          f"{roundtrip * 1000:.1f} ms (the scheduler's own overhead per take)")
    print("take s: a take's build process, start to exit (its bpy import, import, track, save); "
          "overhead: (wall x slots - sum of take s) / takes")
    return 0

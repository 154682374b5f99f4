"""`bench read`: wide Motive CSV reader throughput and memory, against pandas.read_csv.

Generates (once per run, into a temporary folder or ``--dir``) a Motive 1.23
CSV of a random-walk take: ``--markers`` points per frame at ``--fps`` for
``--minutes``, each marker's trajectory broken into fragments with new
"Unlabeled NNNN" IDs (mean fragment life ``--fragment-seconds``), as Motive
does when it loses and re-finds a marker. Then, each in a fresh subprocess so
one reader's memory never counts against another:

* ours: ``formats.read`` time and peak resident memory above the baseline
  (VmHWM - VmRSS before reading, from /proc/self/status; ``ru_maxrss`` would
  inherit the parent's peak), plus numpy's peak allocation (``tracemalloc``,
  separate run);
* pandas: ``pandas.read_csv`` of the same data block (header rows skipped,
  all columns as float64), time and peak memory.

It prints the numbers and never asserts a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

#: Child script: read `path` with one reader and print JSON measurements.
CHILD = r"""
import json, sys, time
reader, path = sys.argv[1], sys.argv[2]
import numpy as np
if reader == "pandas":
    import pandas as pd
    def run():
        return pd.read_csv(path, skiprows=7, header=None, dtype=np.float64)
else:
    from ropemocap_addon.core import formats
    def run():
        return formats.read(path)
def status_kb(key):
    # VmRSS = resident now, VmHWM = resident high-water mark of this process image
    # (unlike ru_maxrss it does not inherit the parent's peak across fork+exec).
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    return 0
base = status_kb("VmRSS")
result = {}
if reader == "ours-tracemalloc":
    import tracemalloc
    tracemalloc.start()
    s = run()
    result["tracemalloc_peak"] = tracemalloc.get_traced_memory()[1]
else:
    t, c = time.perf_counter(), time.process_time()
    s = run()
    result["seconds"] = time.perf_counter() - t
    result["cpu_seconds"] = time.process_time() - c
peak = status_kb("VmHWM")
result["rss_peak_above_baseline"] = (peak - base) * 1024
if reader != "pandas":
    result["points"] = int(s.n_points); result["frames"] = int(s.n_frames)
    result["fragments"] = len(s.fragment_names)
print(json.dumps(result))
"""


def add_arguments(parser):
    parser.add_argument("--minutes", type=float, default=10.0, help="take length in minutes (default 10)")
    parser.add_argument("--fps", type=float, default=120.0, help="frame rate (default 120)")
    parser.add_argument("--markers", type=int, default=60, help="markers per frame (default 60)")
    parser.add_argument("--fragment-seconds", type=float, default=36.0,
                        help="mean life of one fragment ID in seconds (default 36: ~1000 IDs in 10 min)")
    parser.add_argument("--dir", default=None, help="folder for the generated CSV (default: a temporary one, "
                                                    "deleted afterwards)")
    parser.add_argument("--no-pandas", action="store_true", help="skip the pandas comparison")
    parser.add_argument("--seed", type=int, default=0)


def make_take(minutes: float, fps: float, n_markers: int, fragment_seconds: float, seed: int = 0):
    """A random-walk take with fragmenting IDs, as a Session (millimetres, Y up).

    Each marker walks with 2 mm steps inside a 4 m room; at random frames
    (probability 1/(fragment_seconds*fps) per frame) it is lost for 2 frames and
    comes back under a new ID; 0.5 % of samples drop out at random (an occluded
    camera view) without changing the ID. IDs are numbered in order of first
    appearance, from 1000, like Motive's "Unlabeled 1036".
    """
    from ..session import Session

    rng = np.random.default_rng(seed)
    n_frames = int(round(minutes * 60 * fps))
    start = rng.uniform(-1500, 1500, size=(1, n_markers, 3)).astype(np.float32)
    steps = rng.normal(scale=2.0, size=(n_frames, n_markers, 3)).astype(np.float32)
    walk = np.cumsum(steps, axis=0, out=steps)
    walk += start
    del start
    breaks = rng.random((n_frames, n_markers)) < 1.0 / (fragment_seconds * fps)
    breaks[0] = False
    present = rng.random((n_frames, n_markers)) >= 0.005
    lost = breaks.copy()
    lost[1:] |= breaks[:-1]  # two frames lost at each break
    present &= ~lost
    segment = np.cumsum(breaks, axis=0)  # (F, M) segment number per marker
    # Unique (marker, segment) -> fragment number, ordered by first frame.
    key = segment.astype(np.int64) * n_markers + np.arange(n_markers)
    flat_key = key[present]
    uniq, first_index = np.unique(flat_key, return_index=True)
    order = np.argsort(first_index, kind="stable")
    rank = np.empty(len(uniq), dtype=np.int64)
    rank[order] = np.arange(len(uniq))
    frag = rank[np.searchsorted(uniq, flat_key)]
    offsets = np.zeros(n_frames + 1, dtype=np.int64)
    np.cumsum(present.sum(axis=1), out=offsets[1:])
    names = [f"Unlabeled {1000 + i}" for i in range(len(uniq))]
    return Session(points=walk[present], offsets=offsets, frame_numbers=np.arange(n_frames), fps=fps,
                   units="mm", up_axis="Y", fragment_ids=frag.astype(np.int32), fragment_names=names,
                   format="motive-csv", format_version="1.23")


def _measure(reader: str, path: Path) -> dict:
    root = Path(__file__).resolve().parents[3]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(root) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-c", CHILD, reader, str(path)], capture_output=True, text=True,
                          env=env, check=False)
    if proc.returncode != 0:
        return {"error": (proc.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def run(args) -> int:
    import time

    from ..formats.motive import write_motive_csv

    tmp = None
    if args.dir:
        folder = Path(args.dir)
        folder.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="ropemocap-bench-read-")
        folder = Path(tmp.name)
    try:
        path = folder / f"bench_{args.minutes:g}min_{args.fps:g}fps_{args.markers}m.csv"
        t = time.perf_counter()
        session = make_take(args.minutes, args.fps, args.markers, args.fragment_seconds, args.seed)
        write_motive_csv(session, path)
        gen_s = time.perf_counter() - t
        size = path.stat().st_size
        point_bytes = session.n_points * 3 * 4
        print(f"file: {path.name}: {size / 1e6:.1f} MB, {session.n_frames} frames at {args.fps:g} fps, "
              f"{session.n_points} points ({session.n_points / max(session.n_frames, 1):.1f}/frame), "
              f"{len(session.fragment_names)} fragment columns; generated and written in {gen_s:.1f} s")
        print(f"float32 point data: {point_bytes / 1e6:.1f} MB (memory target: <= 3x = "
              f"{3 * point_bytes / 1e6:.0f} MB)")
        del session
        ours = _measure("ours", path)
        traced = _measure("ours-tracemalloc", path)
        if "error" in ours:
            print(f"ours: FAILED: {ours['error']}")
            return 1
        print(f"ours:   {ours['seconds']:.2f} s ({ours['cpu_seconds']:.2f} s CPU), "
              f"{size / 1e6 / ours['seconds']:.0f} MB/s, "
              f"peak RSS above baseline {ours['rss_peak_above_baseline'] / 1e6:.0f} MB "
              f"({ours['rss_peak_above_baseline'] / point_bytes:.2f}x point data), "
              f"peak numpy/Python allocation {traced.get('tracemalloc_peak', float('nan')) / 1e6:.0f} MB "
              f"({traced.get('tracemalloc_peak', float('nan')) / point_bytes:.2f}x point data); "
              f"read {ours['points']} points in {ours['frames']} frames")
        if not args.no_pandas:
            pd_result = _measure("pandas", path)
            if "error" in pd_result:
                print(f"pandas: not measured: {pd_result['error']}")
            else:
                print(f"pandas: {pd_result['seconds']:.2f} s ({pd_result['cpu_seconds']:.2f} s CPU), "
                      f"{size / 1e6 / pd_result['seconds']:.0f} MB/s, "
                      f"peak RSS above baseline {pd_result['rss_peak_above_baseline'] / 1e6:.0f} MB")
                print(f"ratio ours/pandas read time: {ours['seconds'] / pd_result['seconds']:.2f} wall, "
                      f"{ours['cpu_seconds'] / pd_result['cpu_seconds']:.2f} CPU (target <= 1.5; CPU time is "
                      "the steadier measure on a shared machine)")
        return 0
    finally:
        if tmp is not None:
            tmp.cleanup()

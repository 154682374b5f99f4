"""`bench read`: reader throughput and memory, against pandas.read_csv.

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

``--formats`` adds the same take in other layouts, each read by its own reader
and reported as peak memory against the float32 point data (the target is at
most 3x plus a fixed overhead): ``long`` (frame,time,x,y,z,name rows), and,
written with one trajectory per marker as labelled systems export them, ``trc``,
``c3d``, ``vicon`` (Nexus CSV), ``qualisys`` (QTM TSV) and ``legacy`` (Motive
1.1 row-typed CSV). ``--long-minutes`` gives the long CSV its own length (the
issue's pair: ``--minutes 60 --formats long --long-minutes 30``).
:func:`write_every_format` is also the fuzz benchmark's seed maker.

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
    parser.add_argument("--formats", nargs="*", default=[], choices=OTHER_FORMATS, metavar="FORMAT",
                        help=f"also measure these readers on the same take: {', '.join(OTHER_FORMATS)}")
    parser.add_argument("--long-minutes", type=float, default=None,
                        help="length of the long-CSV take in minutes (default: --minutes)")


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


#: Layouts `--formats` can add (the wide Motive CSV is always measured).
OTHER_FORMATS = ("long", "trc", "c3d", "vicon", "qualisys", "legacy")
#: Extension of each layout's file.
EXTENSION = {"motive": ".csv", "long": ".csv", "trc": ".trc", "c3d": ".c3d", "vicon": ".csv", "qualisys": ".tsv",
             "legacy": ".csv"}


def labelled(session):
    """The same points as trajectories "M001".."Mnnn" by their place in the frame (the first point of
    every frame in M001, ...): the labelled shape Vicon, Qualisys, TRC and C3D exports have."""
    from ..session import Session

    frame = session.point_frame_index
    slot = np.arange(session.n_points, dtype=np.int64) - session.offsets[frame]
    n_slots = int(slot.max()) + 1 if len(slot) else 0
    return Session(points=session.points, offsets=session.offsets.copy(), frame_numbers=session.frame_numbers.copy(),
                   fps=session.fps, units=session.units, up_axis=session.up_axis, fragment_ids=slot.astype(np.int32),
                   fragment_names=[f"M{i + 1:03d}" for i in range(n_slots)])


def write_every_format(session, folder: Path, formats_wanted=("motive",) + OTHER_FORMATS, stem="take") -> dict:
    """Write `session` in each layout of `formats_wanted` into `folder`: {layout: path}.
    The wide layouts beyond Motive's get the labelled take (see :func:`labelled`)."""
    from .. import formats as fmt

    paths = {}
    marked = None
    for name in formats_wanted:
        path = Path(folder) / f"{stem}_{name}{EXTENSION[name]}"
        if name in ("motive", "long"):
            fmt.write(session, path, csv_layout="long" if name == "long" else "motive")
        else:
            marked = marked if marked is not None else labelled(session)
            if name in ("trc", "c3d"):
                fmt.write(marked, path)
            else:
                _TEXT_WRITERS[name](marked, path)
        paths[name] = path
    return paths


def _dense_lines(session, first_cells, delimiter: str, block: int = 2000):
    """Rows of a labelled take's X/Y/Z triples, empty cells where a sample is missing, after
    `first_cells(frame numbers) -> list of str prefixes` (e.g. "12,0,")."""
    n = len(session.fragment_names)
    for a in range(0, session.n_frames, block):
        b = min(a + block, session.n_frames)
        lo, hi = int(session.offsets[a]), int(session.offsets[b])
        cells = np.full((b - a, 3 * n), "", dtype=object)
        rows = session.point_frame_index[lo:hi] - a
        cols = session.fragment_ids[lo:hi].astype(np.int64)
        for k in range(3):
            cells[rows, 3 * cols + k] = np.char.mod("%.6f", session.points[lo:hi, k].astype(np.float64)).tolist()
        prefixes = first_cells(session.frame_numbers[a:b])
        yield "".join(p + delimiter.join(row) + "\n" for p, row in zip(prefixes, cells.tolist(), strict=True))


def _write_vicon(session, path):
    """Vicon Nexus CSV, Trajectories section (millimetres as the take is, Z up is not enforced)."""
    names = session.fragment_names
    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write("Trajectories\n" + f"{session.fps:g}\n")
        out.write(",," + ",".join(f"Sub:{n},," for n in names) + "\n")
        out.write("Frame,Sub Frame," + ",".join("X,Y,Z" for _ in names) + "\n")
        out.write(",," + ",".join(f"{session.units},{session.units},{session.units}" for _ in names) + "\n")
        for text in _dense_lines(session, lambda fr: [f"{f},0," for f in fr.tolist()], ","):
            out.write(text)


def _write_qualisys(session, path):
    """QTM 3D TSV with Frame/Time columns (QTM writes millimetres: the take's unit must be mm)."""
    names = session.fragment_names
    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write(f"NO_OF_FRAMES\t{session.n_frames}\nNO_OF_CAMERAS\t8\nNO_OF_MARKERS\t{len(names)}\n"
                  f"FREQUENCY\t{session.fps:g}\nNO_OF_ANALOG\t0\nANALOG_FREQUENCY\t0\nDESCRIPTION\t--\n"
                  "DATA_INCLUDED\t3D\nMARKER_NAMES\t" + "\t".join(names) + "\n")
        out.write("Frame\tTime\t" + "\t".join(f"{n} {a}" for n in names for a in "XYZ") + "\n")
        fps = session.fps
        for text in _dense_lines(session, lambda fr: [f"{f}\t{f / fps:.5f}\t" for f in fr.tolist()], "\t"):
            out.write(text)


def _write_legacy(session, path):
    """Motive 1.1 row-typed CSV: frame,index,time,0 rigid bodies,M,[x,y,z,id,name] x M (metres)."""
    scale = session.metres_per_unit
    names = session.fragment_names
    with open(path, "w", encoding="utf-8", newline="") as out:
        out.write("comment,ropemocap bench\nrighthanded\ninfo,version,1.1\n"
                  f"info,framecount,{session.n_frames}\ninfo,rigidbodycount,0\n")
        for k in range(session.n_frames):
            lo, hi = int(session.offsets[k]), int(session.offsets[k + 1])
            pts = (session.points[lo:hi].astype(np.float64) * scale).tolist()
            ids = session.fragment_ids[lo:hi].tolist()
            fr = int(session.frame_numbers[k])
            out.write(f"frame,{fr},{fr / session.fps:.6f},0,{hi - lo}," + "".join(
                f"{x:.6f},{y:.6f},{z:.6f},{i},{names[i]}," for (x, y, z), i in zip(pts, ids, strict=True)) + "\n")


_TEXT_WRITERS = {"vicon": _write_vicon, "qualisys": _write_qualisys, "legacy": _write_legacy}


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

        def session_for(name, minutes, args):
            """The take `name` is measured on: the same as above, or the long CSV's own length."""
            if name == "long" and minutes != args.minutes:
                return make_take(minutes, args.fps, args.markers, args.fragment_seconds, args.seed)
            return make_take(args.minutes, args.fps, args.markers, args.fragment_seconds, args.seed)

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
        long_minutes = args.long_minutes if args.long_minutes is not None else args.minutes
        for name in args.formats:
            _report_format(name, args, folder, session_for(name, long_minutes, args))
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


def _report_format(name: str, args, folder: Path, session) -> None:
    """Write `session` as `name`, read it in a fresh process, print its peak memory against the point data."""
    import time

    t = time.perf_counter()
    path = write_every_format(session, folder, (name,), stem=f"bench_{args.minutes:g}min")[name]
    gen_s = time.perf_counter() - t
    point_bytes = session.n_points * 3 * 4
    del session
    got = _measure("ours", path)
    traced = _measure("ours-tracemalloc", path)
    size = path.stat().st_size
    if "error" in got:
        print(f"{name}: FAILED: {got['error']}")
        return
    rss, peak = got["rss_peak_above_baseline"], traced.get("tracemalloc_peak", float("nan"))
    print(f"{name:8s} {path.name}: {size / 1e6:.1f} MB (written in {gen_s:.1f} s), {got['frames']} frames, "
          f"{got['points']} points ({point_bytes / 1e6:.1f} MB float32): read in {got['seconds']:.2f} s, peak RSS "
          f"above baseline {rss / 1e6:.0f} MB ({rss / point_bytes:.2f}x point data), peak allocation "
          f"{peak / 1e6:.0f} MB ({peak / point_bytes:.2f}x)")

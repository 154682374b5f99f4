"""`bench track`: tracker speed, accuracy against ground truth, CPD comparison, peak memory.

    python -m ropemocap_addon bench track                    # 10-minute take, 1-hour memory run
    python -m ropemocap_addon bench track --seconds 60 --memory-seconds 0

On a kinematic jump-rope take (core/bench/kinematic_take.py: 14 rope markers among
~60 points per frame, 120 fps, Motive-like fragment IDs, occlusions and ghosts):

* frames/s of the default method (offline and online) and of the thesis method,
  wall-clock and CPU time of this one process (the machine may be shared);
* how right they are: observed rope samples on the right trace, recall of the
  visible rope samples, mean error of invented samples;
* frame-to-frame deformable CPD (pycpd.DeformableRegistration, a dev dependency)
  on the same rope points over a short slice, as frames/s and the ratio;
* peak memory of `track` on a 1-hour take (the 10-minute take six times, every
  other copy backwards in time so the rope never jumps)
  in a fresh subprocess: VmHWM − VmRSS before tracking, against the take's own
  float32 point data.

It prints numbers; it never asserts a time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from .kinematic_take import make_take


def add_arguments(parser):
    parser.add_argument("--seconds", type=float, default=600.0, help="length of the speed take (default 600 s)")
    parser.add_argument("--fps", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cpd-frames", type=int, default=60, help="frames of the CPD comparison slice")
    parser.add_argument("--memory-seconds", type=float, default=3600.0,
                        help="length of the memory take (0 skips it; default one hour)")
    parser.add_argument("--skip-thesis", action="store_true", help="do not time the thesis method")


def rope_label_masks(session, truth, result):
    """(F, R) bool masks (observed, right, visible) with trace j = true rope marker j: the trace took
    a point, the point it took is rope marker j, and marker j was written at that frame."""
    f, r = result.rope_status.shape
    obs = result.rope_status == 0
    pi = np.maximum(result.rope_point_index, 0)
    right = obs & (truth.point_kind[pi] == 0) & (truth.point_marker[pi] == np.arange(r)[None])
    rope_pts = truth.point_kind == 0
    visible = np.zeros((f, r), dtype=bool)
    visible[session.point_frame_index[rope_pts], truth.point_marker[rope_pts]] = True
    return obs, right, visible


def accuracy(session, truth, result) -> dict:
    """Observed samples on the right trace, recall of visible rope samples, invented error (mm)."""
    obs, right, visible = rope_label_masks(session, truth, result)
    rope_pts = truth.point_kind == 0
    err_mm = np.linalg.norm(result.rope - truth.rope, axis=2) * session.metres_per_unit * 1000.0
    return {
        "observed_right": float(right.sum() / max(1, obs.sum())),
        "recall": float(right.sum() / max(1, visible.sum())),
        "invented_error_mm": float(err_mm[~obs].mean()) if (~obs).any() else 0.0,
        "non_rope_taken": int(np.count_nonzero((result.point_trace >= 0) & ~rope_pts)),
    }


def timed_track(session, truth, method: str, online: bool):
    from .. import progress
    from ..tracker import RopeSelection, TrackParams, track

    sel = RopeSelection(kind="ids", names=truth.rope_names_at_idle)
    label = f"track {method}{' --online' if online else ''}"
    with progress.bar(desc=label) as shown:  # a bar on a terminal only; its cost is in the times, as a user's
        w0, c0 = time.perf_counter(), time.process_time()
        result = track(session, sel, int(session.frame_numbers[truth.idle_frame]),
                       TrackParams(method=method, online=online), progress=shown.fraction)
        return result, time.perf_counter() - w0, time.process_time() - c0


def cpd_fps(truth, n_frames: int, start: int) -> float | None:
    """Frames/s of frame-to-frame deformable CPD on the true rope points (None without pycpd)."""
    try:
        from pycpd import DeformableRegistration
    except ImportError:
        return None
    rope = truth.rope.astype(np.float64)
    t = time.process_time()
    done = 0
    for k in range(start, min(start + n_frames, len(rope) - 1)):
        reg = DeformableRegistration(X=rope[k + 1], Y=rope[k], alpha=2.0, beta=2.0)
        reg.register()
        done += 1
    el = time.process_time() - t
    return done / el if done and el > 0 else None


def run(args) -> int:
    np.set_printoptions(precision=4)
    print(f"bench track: kinematic jump-rope take, {args.seconds:g} s at {args.fps:g} fps, seed {args.seed}")
    t = time.perf_counter()
    session, truth = make_take(seconds=args.seconds, fps=args.fps, n_character=48, seed=args.seed)
    print(f"  generated {session.n_frames} frames, {session.n_points} points "
          f"({session.n_points / session.n_frames:.1f} per frame, {len(truth.rope_names_at_idle)} rope markers, "
          f"{len(session.fragment_names)} fragment IDs) in {time.perf_counter() - t:.1f} s")
    runs = [("default", False), ("default", True)] + ([] if args.skip_thesis else [("thesis", False)])
    fps_default = None
    for method, online in runs:
        result, wall, cpu = timed_track(session, truth, method, online)
        acc = accuracy(session, truth, result)
        name = method + (" --online" if online else "")
        stages = ", ".join(f"{k} {v:.2f}" for k, v in result.timings.items() if k != "total")
        print(f"  {name:17s} {session.n_frames / wall:9.0f} frames/s wall, {session.n_frames / cpu:9.0f} frames/s "
              f"CPU ({wall:.2f} s wall, {cpu:.2f} s CPU; {stages})")
        print(f"  {'':17s} observed on the right trace {acc['observed_right']:.4%}, recall {acc['recall']:.4%}, "
              f"invented error {acc['invented_error_mm']:.1f} mm, non-rope points taken {acc['non_rope_taken']}")
        if method == "default" and not online:
            fps_default = session.n_frames / cpu
    cpd = cpd_fps(truth, args.cpd_frames, truth.idle_frame + int(args.fps)) if args.cpd_frames > 0 else None
    if args.cpd_frames <= 0:
        print("  CPD: skipped (--cpd-frames 0)")
    elif cpd is None:
        print("  CPD: pycpd is not installed (dev dependency): skipped")
    else:
        print(f"  pycpd DeformableRegistration frame to frame on the {len(truth.rope_names_at_idle)} rope points: "
              f"{cpd:.1f} frames/s CPU over {args.cpd_frames} frames; "
              f"the default method is {fps_default / cpd:.0f}x faster")
    del session, truth, result
    if args.memory_seconds > 0:
        memory_run(args)
    return 0


def memory_run(args):
    """Peak memory of track() on a long take, in fresh subprocesses (generation never counts)."""
    with tempfile.TemporaryDirectory(prefix="ropemocap-bench-track-") as tmp:
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([p for p in sys.path if p]))
        gen = subprocess.run([sys.executable, "-c", _GENERATE, tmp, str(args.memory_seconds), str(args.fps),
                              str(args.seed)], capture_output=True, text=True, env=env)
        if gen.returncode != 0:
            print(f"  memory: generating the long take failed: {gen.stderr.strip().splitlines()[-1:]}")
            return
        res = subprocess.run([sys.executable, "-c", _MEASURE, tmp], capture_output=True, text=True, env=env)
        if res.returncode != 0:
            print(f"  memory: the tracking subprocess failed: {res.stderr.strip().splitlines()[-1:]}")
            return
        m = json.loads(res.stdout.strip().splitlines()[-1])
        print(f"  memory, {m['frames']} frames ({m['frames'] / args.fps / 3600:.2f} h), {m['points']} points: "
              f"point data {m['points_bytes'] / 1e6:.0f} MB float32; track() peak above the loaded session "
              f"{m['peak_above'] / 1e6:.0f} MB = {m['peak_above'] / m['points_bytes']:.2f}x the point data "
              f"(whole process {m['peak_total'] / 1e6:.0f} MB; numpy allocations traced by tracemalloc "
              f"{m['traced_peak'] / m['points_bytes']:.2f}x; high-water reset "
              f"{'worked' if m['reset_ok'] else 'FAILED: the peak includes loading'}); {m['seconds']:.1f} s wall")


#: subprocess 1: a long take = the 10-minute kinematic take tiled forwards and backwards, saved as .npy
_GENERATE = r"""
import sys, json, numpy as np
from ropemocap_addon.core.bench.kinematic_take import make_take
out, seconds, fps, seed = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
piece = min(seconds, 600.0)
s, tr = make_take(seconds=piece, fps=fps, n_character=48, seed=seed)
reps = int(np.ceil(seconds / piece))
n, f, nf = s.n_points, s.n_frames, len(s.fragment_names)
# every other copy runs backwards in time, so the take stays continuous (no teleport at the seams)
counts = np.diff(s.offsets)
rev = np.arange(f)[::-1]
rev_off = np.concatenate([[0], np.cumsum(counts[rev])])
src = np.repeat(s.offsets[rev] - rev_off[:-1], counts[rev]) + np.arange(n)
pts = [s.points, s.points[src]]
fids = [s.fragment_ids, s.fragment_ids[src]]
offs = [s.offsets[1:], rev_off[1:]]
np.save(out + "/points.npy", np.concatenate([pts[i % 2] for i in range(reps)]))
np.save(out + "/offsets.npy", np.concatenate([[0]] + [offs[i % 2] + i * n for i in range(reps)]))
np.save(out + "/fids.npy", np.concatenate([fids[i % 2] + i * nf for i in range(reps)]).astype(np.int32))
json.dump({"fps": fps, "names_count": nf * reps, "rope": tr.rope_names_at_idle, "idle": int(tr.idle_frame),
           "units": s.units}, open(out + "/meta.json", "w"))
"""

#: subprocess 2: load, note the resident size, track, read the high-water mark
_MEASURE = r"""
import sys, json, time, numpy as np
from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker import track, RopeSelection
def status_kb(key):
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    return 0
d = sys.argv[1]
meta = json.load(open(d + "/meta.json"))
offsets = np.load(d + "/offsets.npy")
s = Session(points=np.load(d + "/points.npy"), offsets=offsets, frame_numbers=np.arange(len(offsets) - 1),
            fps=meta["fps"], units=meta["units"], up_axis="Y", fragment_ids=np.load(d + "/fids.npy"),
            fragment_names=[f"Unlabeled {1000 + i}" for i in range(meta["names_count"])])
import gc; gc.collect()
# VmHWM is this process's high-water mark; reset it so loading does not count (Linux >= 4.0)
try:
    open("/proc/self/clear_refs", "w").write("5")
except OSError:
    pass
base = status_kb("VmRSS")
hwm_after_reset = status_kb("VmHWM")
import tracemalloc
tracemalloc.start()
t = time.perf_counter()
r = track(s, RopeSelection(kind="ids", names=meta["rope"]), meta["idle"])
el = time.perf_counter() - t
traced = tracemalloc.get_traced_memory()[1]
peak = status_kb("VmHWM")
print(json.dumps({"frames": int(s.n_frames), "points": int(s.n_points), "points_bytes": int(s.points.nbytes),
                  "peak_above": peak - base, "peak_total": peak, "seconds": el, "traced_peak": traced,
                  "reset_ok": hwm_after_reset <= base * 1.05}))
"""

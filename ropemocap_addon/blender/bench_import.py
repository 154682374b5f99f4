"""`bench import`: how fast a long take becomes animated empties, against keyframe_insert.

Builds a take in memory (a random walk of `--markers` markers at `--fps` for
`--minutes`, each marker's ID breaking into a new fragment every
`--fragment-seconds` on average and short occlusions in between, as Motive's
"Unlabeled NNNN" fragments do), then measures on this machine:

* seconds to import the whole take with the add-on (bulk `foreach_set` keys),
  with one empty per fragment and with reused empties (marker_slots);
* seconds to build a slice of the same data (`--slice-seconds`) with the add-on
  (best of 3) and with `keyframe_insert` per frame and channel (what a naive
  script does), and their ratio, in wall and in this process's CPU seconds;
* the saved .blend's size;
* playback rate: frames/s of `scene.frame_set` over `--play-frames` frames, for
  each mode and for what the import does by default (Marker Empties: Automatic);
* the peak memory of ``build`` (import, track, rope, character, save) of a
  synthesized `--build-minutes` jump-rope take, in a child process, without and
  with its solved skeleton recombined (``--skeleton``: the take's BVH aligned,
  the rope ends held by its hands, the character markers named after its bones;
  ``--no-build-skeleton`` skips it).

Beside each number it prints what issue 17 measured before it was worked on
(TODAY), on this kind of machine. It prints numbers and asserts nothing. bpy is
imported inside run() only.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: issue 17's measurements (2026-12-17) before it was worked on: a 10-minute 120 Hz take (the build with
#: its skeleton measured on the same day, before the skeleton's import went a stretch at a time)
TODAY = {"one empty per fragment": "5.5 frames/s", "reused empties": "1,675 frames/s",
         "build": "3.0 GB peak", "build with its skeleton": "3.57 GB peak"}


def add_arguments(parser):
    parser.add_argument("--minutes", type=float, default=10.0, help="take length in minutes (default 10)")
    parser.add_argument("--fps", type=float, default=120.0, help="capture rate (default 120)")
    parser.add_argument("--markers", type=int, default=60, help="markers in view per frame (default 60)")
    parser.add_argument("--fragment-seconds", type=float, default=5.0,
                        help="mean length of one fragment ID before it breaks, seconds (default 5)")
    parser.add_argument("--slice-seconds", type=float, default=20.0,
                        help="length of the slice timed against keyframe_insert, seconds (default 20)")
    parser.add_argument("--play-frames", type=int, default=120, help="frames stepped to time playback (default 120)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-save", action="store_true", help="skip saving the .blend (size not measured)")
    parser.add_argument("--build-minutes", type=float, default=10.0,
                        help="length of the jump-rope take whose `build` memory is measured (0: skip; default 10)")
    parser.add_argument("--build-skeleton", action=argparse.BooleanOptionalAction, default=True,
                        help="also measure `build` with the take's solved skeleton recombined (default: yes)")


def make_take(minutes=10.0, fps=120.0, markers=60, fragment_seconds=5.0, seed=0):
    """A fragmenting take as a Session: (F frames of ~`markers` points in mm, Y-up, Motive-style names).

    Each marker random-walks (1 mm steps) around its own spot in a 4 m room;
    its ID breaks (a new fragment) on average every `fragment_seconds`, each
    break followed by a short occlusion, as a capture system's fragments do.
    """
    from ..core.session import Session

    rng = np.random.default_rng(seed)
    n_frames = int(round(minutes * 60 * fps))
    home = rng.uniform([-2000, 0, -2000], [2000, 2000, 2000], size=(1, markers, 3))
    walk = np.cumsum(rng.normal(0.0, 1.0, size=(n_frames, markers, 3)).astype(np.float32), axis=0)
    dense = (home + walk).astype(np.float32)  # (F, M, 3) mm
    # A break (new fragment ID) every `fragment_seconds` on average; after a break the marker
    # is occluded for 0-9 frames (uniform), as when a hand passes in front of it.
    breaks = rng.random((n_frames, markers)) < 1.0 / (fragment_seconds * fps)
    breaks[0] = True
    visible = np.ones((n_frames, markers), dtype=bool)
    ks, ms = np.nonzero(breaks[1:])
    gaps = rng.integers(0, 10, size=len(ks))
    for k, m, g in zip(ks + 1, ms, gaps, strict=True):
        visible[k:k + g, m] = False
    per_marker = np.cumsum(breaks, axis=0)  # (F, M) fragments begun so far
    first_id = np.r_[0, np.cumsum(per_marker[-1])[:-1]]  # (M,)
    frag = per_marker - 1 + first_id[None, :]
    counts = visible.sum(axis=1)
    offsets = np.zeros(n_frames + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    ids = frag[visible].astype(np.int64)
    used, ids = np.unique(ids, return_inverse=True)
    names = [f"Unlabeled {1000 + i}" for i in range(len(used))]
    return Session(points=dense[visible], offsets=offsets, frame_numbers=np.arange(n_frames), fps=fps, units="mm",
                   up_axis="Y", fragment_ids=ids.astype(np.int32), fragment_names=names, format="synthetic",
                   metadata={"take": "bench"})


def slice_take(session, n_frames):
    """The session's first `n_frames` frames (same points, same IDs)."""
    from ..core.session import Session

    end = int(session.offsets[n_frames])
    return Session(points=session.points[:end], offsets=session.offsets[:n_frames + 1],
                   frame_numbers=session.frame_numbers[:n_frames], fps=session.fps, units=session.units,
                   up_axis=session.up_axis, fragment_ids=session.fragment_ids[:end],
                   fragment_names=session.fragment_names, metadata=dict(session.metadata))


def keyframe_insert_take(context, session, name):
    """The naive way: one empty per fragment, keyframe_insert for every frame (location + visibility)."""
    import bpy

    from ..core import units
    from . import empties

    coll = bpy.data.collections.new(name)
    context.scene.collection.children.link(coll)
    located = units.file_to_blender(session.points, session.units, session.up_axis)
    frame_of = session.point_frame_index
    for frag, idx in empties.group_by_trajectory(session.fragment_ids, frame_of):
        ob = bpy.data.objects.new(session.fragment_names[frag], None)
        coll.objects.link(ob)
        ks = frame_of[idx]
        for k, p in zip(ks, located[idx], strict=True):
            ob.location = p
            ob.keyframe_insert("location", frame=int(k) + 1)
        # visibility at the transitions, as the add-on does
        frames, hidden = empties.visibility_keys(ks, np.arange(session.n_frames) + 1)
        for f, h in zip(frames, hidden, strict=True):
            ob.hide_viewport = bool(h)
            ob.keyframe_insert("hide_viewport", frame=int(f))
            ob.hide_render = bool(h)
            ob.keyframe_insert("hide_render", frame=int(f))
    return coll


def run(args):
    import bpy

    from . import import_session

    cpu = {}

    def clock(fn):
        # wall seconds returned; this process's CPU seconds kept in cpu["last"] (the machine may be shared)
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        cpu["last"] = time.process_time() - c0
        return out, time.perf_counter() - t0

    if not hasattr(bpy.types.Scene, "ropemocap"):
        from . import registration
        registration.register()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"bench import: Blender {bpy.app.version_string}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"load average {load:.1f} at start (times: wall s, with this process's CPU s in brackets)")
    session, t_make = clock(lambda: make_take(args.minutes, args.fps, args.markers, args.fragment_seconds,
                                              args.seed))
    n_frag = len(session.fragment_names)
    print(f"take: {args.minutes:g} min at {args.fps:g} fps = {session.n_frames} frames, {session.n_points} points "
          f"({session.n_points / session.n_frames:.1f}/frame), {n_frag} fragments (made in {t_make:.1f} s)")

    # --- the slice, both ways -------------------------------------------------------------------
    n_slice = min(session.n_frames, int(round(args.slice_seconds * args.fps)))
    part = slice_take(session, n_slice)
    # the bulk import of the slice is short: best of 3 (the machine may be shared)
    runs = []
    for _ in range(3):
        bpy.ops.wm.read_homefile(use_empty=True)
        _, t = clock(lambda: import_session.build_take(bpy.context, part, "slice bulk", reuse_empties=False))
        runs.append((t, cpu["last"]))
    t_bulk_slice, c_bulk_slice = min(runs)
    bpy.ops.wm.read_homefile(use_empty=True)
    _, t_insert_slice = clock(lambda: keyframe_insert_take(bpy.context, part, "slice insert"))
    c_insert_slice = cpu["last"]
    keys_slice = part.n_points * 3
    print(f"slice: {n_slice} frames, {part.n_points} points, {len(np.unique(part.fragment_ids))} empties")
    print(f"  add-on bulk keys : {t_bulk_slice:8.3f} s [{c_bulk_slice:.3f}]  "
          f"({keys_slice / t_bulk_slice:,.0f} location keys/s)")
    print(f"  keyframe_insert  : {t_insert_slice:8.3f} s [{c_insert_slice:.3f}]  "
          f"({keys_slice / t_insert_slice:,.0f} location keys/s)")
    print(f"  ratio            : {t_insert_slice / t_bulk_slice:8.1f} x faster "
          f"[{c_insert_slice / c_bulk_slice:.1f} x in CPU time] (target >= 50 x)")

    # --- the whole take, one empty per fragment and with reused empties ------------------------
    default_reuse = n_frag > import_session.AUTO_REUSE_FRAGMENTS
    playback = {}
    for reuse in (False, True):
        label = "reused empties" if reuse else "one empty per fragment"
        bpy.ops.wm.read_homefile(use_empty=True)
        take, t_full = clock(lambda reuse=reuse: import_session.build_take(bpy.context, session, "bench",
                                                                         reuse_empties=reuse))
        n_obs = len(take.objects)
        print(f"full take, {label}: {t_full:.2f} s [{cpu['last']:.2f}] for {n_obs} empties, "
              f"{session.n_points * 3:,} location keys (target <= 15 s)")
        scene = bpy.context.scene
        n_play = min(args.play_frames, session.n_frames)
        start = scene.frame_start + session.n_frames // 3
        _, t_first = clock(lambda scene=scene, start=start: scene.frame_set(start))
        print(f"  first evaluation after import (depsgraph build): {t_first:.2f} s [{cpu['last']:.2f}]")
        _, t_play = clock(lambda scene=scene, start=start, n_play=n_play:
                          [scene.frame_set(start + i) for i in range(1, n_play + 1)])
        playback[reuse] = n_play / t_play
        print(f"  playback: {n_play / t_play:.1f} frames/s [{n_play / max(cpu['last'], 1e-9):.1f} per CPU s] of "
              f"scene.frame_set over {n_play} frames (take fps {args.fps:g}; before issue 17: {TODAY[label]})")
        if not args.no_save:
            with tempfile.TemporaryDirectory() as tmp:
                path = os.path.join(tmp, "bench_import.blend")
                _, t_save = clock(lambda path=path: bpy.ops.wm.save_as_mainfile(filepath=path, compress=False))
                size = os.path.getsize(path)
                _, t_zsave = clock(lambda path=path: bpy.ops.wm.save_as_mainfile(filepath=path + ".z",
                                                                                 compress=True))
                zsize = os.path.getsize(path + ".z")
                _, t_load = clock(lambda path=path: bpy.ops.wm.open_mainfile(filepath=path))
                print(f"  .blend: {size / 1e6:.0f} MB uncompressed (saved in {t_save:.1f} s, "
                      f"opened in {t_load:.1f} s); {zsize / 1e6:.0f} MB compressed (saved in {t_zsave:.1f} s)")
    print(f"keyframe_insert for the whole take at the slice's per-key rate: about "
          f"{t_insert_slice / keys_slice * session.n_points * 3 / 60:.0f} min")
    print(f"import default (Marker Empties: Automatic, reuse above {import_session.AUTO_REUSE_FRAGMENTS} fragments): "
          f"{'reused empties' if default_reuse else 'one empty per fragment'} for these {n_frag} fragments, "
          f"playback {playback[default_reuse]:.1f} frames/s (target >= 24)")
    bpy.ops.wm.read_homefile(use_empty=True)  # free the big scene before the process exits
    if args.build_minutes > 0:
        for skeleton in (False, True) if args.build_skeleton else (False,):
            peak, seconds = build_peak(args.build_minutes, args.fps, skeleton)
            label = "build with its skeleton" if skeleton else "build"
            print(f"build of a {args.build_minutes:g}-minute jump-rope take{' with its skeleton' if skeleton else ''}: "
                  f"peak {peak / 1e9:.2f} GB resident in {seconds:.0f} s (target < 1.5 GB; before issue 17: "
                  f"{TODAY[label]})")
    return 0


def build_peak(minutes, fps, skeleton: bool):
    """(peak resident bytes, seconds) of `build` of a synthesized jump-rope take in a child process.

    The take is made once and kept in ~/.cache/ropemocap/bench (synthesis of ten minutes takes about two).
    """
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ropemocap" / "bench"
    cache.mkdir(parents=True, exist_ok=True)
    take = cache / f"jump_rope_{minutes:g}min_{fps:g}fps.csv"
    package = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(package.parent)] + [os.environ.get("PYTHONPATH", "")]))
    if not take.exists():
        subprocess.run([sys.executable, "-m", package.name, "synth", "jump_rope", str(take), "--seconds",
                        str(minutes * 60), "--fps", str(fps)], check=True, env=env, capture_output=True)
    # the child reports its own peak (VmHWM): a forked child's getrusage maxrss would count this process's
    run_build = ("import runpy, sys\n"
                 "try:\n"
                 f"    sys.argv = ['{package.name}'] + sys.argv[1:]\n"
                 f"    runpy.run_module('{package.name}', run_name='__main__')\n"
                 "finally:\n"
                 "    print('peak', [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0],"
                 " file=sys.stderr)\n")
    with tempfile.TemporaryDirectory() as tmp:
        command = [sys.executable, "-c", run_build, "build", str(take), "--select-auto", "--init-frame", "60",
                   "--out", str(Path(tmp) / "take.blend")]
        if skeleton:
            command += ["--skeleton", str(take.with_suffix(".bvh"))]
        started = time.perf_counter()
        proc = subprocess.run(command, env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - started
    peaks = [line.split()[1] for line in proc.stderr.splitlines() if line.startswith("peak ")]
    if proc.returncode != 0 or not peaks:
        raise RuntimeError(f"build of {take} failed (exit code {proc.returncode}): {proc.stderr[-500:]}")
    return int(peaks[-1]) * 1024, seconds  # VmHWM is in kB

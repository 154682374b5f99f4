"""`build`: the whole scene from a capture file, headless; or a folder of takes in parallel.

    python -m ropemocap_addon build take.csv --out out/take.blend --select-auto \\
        [--skeleton solved.bvh] [--preview out/take_preview]
    python -m ropemocap_addon build --jobs 2 takes/ --out out/ --select-auto [--preview out/previews]
    blender --background --python tools/blender_build.py -- take.csv --out out/take.blend --select-auto

One take: import the capture as animated empties, track the rope, build the
rope curve and the character set, import and align the solved skeleton
(optional; attach the rope ends to its hands), save the .blend, render preview
PNGs and a contact sheet (optional). Each step is the function the add-on's
operators call (import_session.load, track_ops.finish, recombine.recombine_take,
render.preview), so the CLI and the panel cannot drift apart.

A folder: every capture file in it (.csv, .c3d, .tsv, .trc) is built in its own
process (bpy holds one scene per process), ``--jobs`` at a time; a take's
skeleton is ``<take>.bvh`` or ``<take>.fbx`` beside it when there is one. One
bad take is reported and the others go on. A summary table (take, frames,
traces, invented %, residual, time, status) is printed and written to
``OUT_DIR/summary.csv``; the exit code is 0 when every take was built, 1 otherwise.
The takes are scheduled by Dask distributed (batch_dask.py: ``--jobs N`` a local cluster,
``--scheduler`` a farm's; docs/batch.md), or with ``--no-dask`` by a thread pool here.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..core import progress
from ..core.commands import track
from ..core.errors import CommandError

TAKE_EXTENSIONS = (".csv", ".c3d", ".tsv", ".trc")  # as import_session.FILE_EXTENSIONS (no bpy here)
SUMMARY_FIELDS = ("take", "frames", "traces", "invented_percent", "residual_mm", "seconds", "status", "blend", "sheet",
                  "attempts", "workers")
#: the package's root folder (ropemocap_addon/) and the folder holding it
PACKAGE_DIR = Path(__file__).resolve().parents[1]


# --- arguments ---------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("session", metavar="SESSION",
                        help="a capture file (.csv, .c3d, .tsv, .trc), or a folder of them (then --out is a folder)")
    parser.add_argument("--out", required=True, metavar="OUT",
                        help="the .blend to write (a folder when SESSION is a folder)")
    parser.add_argument("--skeleton", metavar="SOLVED", help="a solved skeleton (.bvh or .fbx) to align and add; "
                        "for a folder, <take>.bvh / <take>.fbx beside each take are used")
    parser.add_argument("--skeleton-start", type=float, metavar="FRAME",
                        help="capture frame number where the skeleton file's frame 0 lies (BVH: its first frame; "
                             "FBX: time 0); default: found by matching its wrists/hands/feet to the character markers")
    parser.add_argument("--skeleton-scale", type=float, metavar="M",
                        help="metres per skeleton unit (default: a BVH's unit is guessed from its body's size and "
                             "fit against the character markers; an FBX's is the one it states)")
    parser.add_argument("--skeleton-up", choices=("Y", "Z"), default="Y",
                        help="the skeleton file's up axis (default Y, the BVH/FBX convention)")
    parser.add_argument("--no-attach", action="store_true",
                        help="do not attach rope ends that stay near a hand to the hand bone")
    parser.add_argument("--hand-radius", type=float, metavar="M",
                        help="a rope end within this distance (metres) of a hand for most of the take is "
                             "attached to it (default: from the rope, a hand's reach of 12 cm plus the length "
                             "of the rope's end segment)")
    parser.add_argument("--preview", metavar="DIR", help="render preview PNGs and a contact sheet into DIR")
    parser.add_argument("--preview-frames", type=int, default=6, metavar="N",
                        help="how many frames the preview shows, spread over the take (default 6)")
    parser.add_argument("--preview-at", type=int, nargs="+", metavar="FRAME",
                        help="render these capture frame numbers instead (as in the file)")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="folder: takes built at once, by a local Dask cluster of N worker processes (default 1)")
    parser.add_argument("--timeout", type=float, metavar="S", help="folder: give up on a take after S seconds")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="folder: build the takes as tasks on this Dask scheduler's workers (docs/batch.md); "
                             "without it, --jobs N runs them on a local Dask cluster of N worker processes")
    parser.add_argument("--no-dask", action="store_true",
                        help="folder: --jobs N child processes of this one, without Dask (as where Dask is not "
                             "installed, e.g. inside a Blender binary)")
    parser.add_argument("--summary-json", metavar="FILE", help=argparse.SUPPRESS)  # a batch child's report
    track.add_selection_arguments(parser)
    for action in parser._actions:  # build: the init frame may be left out (then: the take's first frame)
        if action.dest == "init_frame":
            action.required = False
            action.help = (action.help or "") + " (default: the take's first frame)"
    track.add_tracker_arguments(parser.add_argument_group("tracker"))


def selection_from_args(args, session):
    """(RopeSelection, init frame number) from the selection arguments, as `track` reads them."""
    if getattr(args, "init_frame", None) is None:
        args = argparse.Namespace(**{**vars(args), "init_frame": int(session.frame_numbers[0])})
    return track.selection_from_args(args, session)



# --- one take ------------------------------------------------------------------------------


@dataclass
class TakeSummary:
    take: str
    frames: int = 0
    traces: int = 0
    invented_percent: float | None = None
    residual_mm: float | None = None
    seconds: float = 0.0
    status: str = "failed"
    blend: str = ""
    sheet: str = ""
    notes: str = ""
    attempts: int = 1  #: how many times a worker started it (2: its first worker died; batch_dask)
    workers: str = ""  #: the Dask workers that ran it, "(died)" after one that was lost mid-take


class BuildFailed(Exception):
    """A take could not be built; the message says why and what to do."""


class BuildError(CommandError):
    """`build` failed for a reason in the data, not the arguments: exit code 1."""

    exit_code = 1


_registered_here = False  # True once this process registered the add-on for `build`


def _ensure_registered():
    global _registered_here
    import bpy

    if not hasattr(bpy.types.Scene, "ropemocap"):
        from . import registration

        registration.register()
        _registered_here = True


def _release_registration():
    """Unregister what _ensure_registered registered. Blender 4.2's module
    segfaults at interpreter exit while Python classes are still registered,
    which would turn exit code 0 or 1 into -11; unregistering first avoids it."""
    global _registered_here
    if _registered_here:
        from . import registration

        registration.unregister()
        _registered_here = False


def build_take(session_path, out_blend, args, report=None) -> TakeSummary:
    """Build one take's scene (see the module docstring) and save it; returns its summary.

    `args`: the parsed `build` arguments (selection, skeleton, preview).
    Raises BuildFailed with the reason when a step fails.
    """
    import bpy

    from . import import_session, recombine, render, session_store, track_ops

    started = time.perf_counter()
    report = report or _print_report
    session_path = Path(session_path)
    summary = TakeSummary(take=session_path.stem)
    bpy.ops.wm.read_homefile(use_empty=True)
    _ensure_registered()
    context = bpy.context
    try:
        take = import_session.load(context, str(session_path), report=report)
    except import_session.ImportFailed as exc:
        raise BuildFailed(str(exc)) from None
    session, options = session_store.load(take)
    try:
        selection, init_frame = selection_from_args(args, session)
        params = track.params_from_args(args)
    except (CommandError, ValueError, LookupError) as exc:
        raise BuildFailed(f"rope selection: {exc}") from None
    job = track_ops.TrackJob(take, session, options, selection, int(init_frame), params)
    with progress.bar(desc=f"build {session_path.name}: track") as bar:  # on a terminal only
        job_progress = job.progress
        job.progress = lambda fraction: bar.fraction(fraction) and job_progress(fraction)
        job.run()
    if job.error or job.result is None:
        raise BuildFailed(job.error or "tracking gave no result")
    line = track_ops.finish(context, job)
    report({'INFO'}, line)
    result = job.result
    props = context.scene.ropemocap
    summary.frames = int(len(result.frame_numbers))
    summary.traces = int(result.n_traces)
    summary.invented_percent = round(float(props.invented_percent), 2)

    skeleton = Path(args.skeleton) if args.skeleton else None
    if skeleton is not None:
        rope_paths = _rope_end_paths(session, result, options)
        try:
            # the character paths made inside recombine_take, held by it alone (let go after naming)
            alignment, attachments = recombine.recombine_take(
                context, take, skeleton, start_frame=args.skeleton_start, scale=args.skeleton_scale,
                up_axis=args.skeleton_up, attach=not args.no_attach, hand_radius_m=args.hand_radius,
                character_markers=functools.partial(_character_markers, take, session, result, options),
                rope_paths=rope_paths, stored=(session, options), report=report)
        except recombine.SkeletonError as exc:
            raise BuildFailed(str(exc)) from None
        summary.residual_mm = round(alignment.residual_m * 1000.0, 2)
        summary.notes = "; ".join([alignment.message()] + [f"{a.rope_end} -> {a.bone}" for a in attachments])

    out_blend = Path(out_blend).resolve()
    out_blend.parent.mkdir(parents=True, exist_ok=True)
    context.scene.frame_current = context.scene.frame_start  # (no frame_set: nothing needs evaluating to save)
    # The tracking's arrays live in the take now (stored result, empties): let them go before saving, as
    # bpy.ops evaluates the view layer first (a copy of every action: 240 MB for a ten-minute take).
    first_frame_number = int(session.frame_numbers[0])
    job.progress = job_progress  # (the lambda above: a reference cycle through the job)
    del job, result, session
    _release_memory()
    bpy.ops.wm.save_as_mainfile(filepath=str(out_blend), check_existing=False)
    summary.blend = str(out_blend)
    if args.preview:
        if getattr(args, "preview_at", None):
            frames = [int(options["start_frame"]) + f - first_frame_number for f in args.preview_at]
        else:
            frames = render.pick_frames(context.scene.frame_start, context.scene.frame_end, args.preview_frames)
        try:
            _paths, sheet = render.preview(context, args.preview, frames, prefix=session_path.stem)
        except (RuntimeError, OSError, ValueError) as exc:
            raise BuildFailed(f"the preview could not be rendered: {exc}") from None
        summary.sheet = str(sheet)
    summary.seconds = round(time.perf_counter() - started, 2)
    summary.status = "ok"
    return summary


def _release_memory():
    """Collect Python's garbage and give the C heap's free pages back to the system."""
    import gc

    from .long_bvh import give_back_freed_memory

    gc.collect()
    give_back_freed_memory()


def _print_report(level, message):
    kind = next(iter(level)) if level else "INFO"
    print(f"{kind.lower()}: {message}", flush=True)


#: frames of the character set made at once by :func:`_character_markers`
CHARACTER_STRETCH = 4096


def _character_markers(take, session, result, options):
    """(G, C, 3) float32 character paths on the take's grid in Blender metres (NaN where absent, and on
    missing frame numbers), and their empties' names.

    Made a stretch of frames at a time (export.character_dense of each stretch): over a whole
    ten-minute take, character_dense's index arrays (~50 bytes a point) come to 180 MB at once beside
    the 240 MB it returns, and converting its (F, C, 3) to Blender's axes made another copy.
    """
    from ..core.commands.export import character_dense
    from . import build_character
    from .import_session import to_blender

    n_traj = character_dense(session, result, frames=(0, 0)).shape[1]  # (and its check of the tracking)
    rows = session.frame_numbers - session.frame_numbers[0]  # (F,) row of each frame on the grid
    out = np.full((int(rows[-1]) + 1, n_traj, 3), np.nan, dtype=np.float32)
    for k0 in range(0, session.n_frames, CHARACTER_STRETCH):
        k1 = min(k0 + CHARACTER_STRETCH, session.n_frames)
        out[rows[k0:k1]] = to_blender(character_dense(session, result, frames=(k0, k1)), options)
    names = [build_character.character_name(take.name, c) for c in range(n_traj)]
    return out, names


def _rope_end_paths(session, result, options):
    """(G, 2, 3) the first and last rope trace on the take's grid in Blender metres."""
    from . import recombine
    from .import_session import to_blender

    ends = result.rope[:, [0, -1]] if result.n_traces >= 2 else result.rope
    return recombine.on_grid(session.frame_numbers, to_blender(ends, options))


# --- a folder of takes -----------------------------------------------------------------------


def find_takes(folder: Path) -> list[Path]:
    """The capture files directly in `folder`, sorted by name."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in TAKE_EXTENSIONS
                  and not p.name.startswith("."))


def _child_argv(args, take: Path, out_dir: Path) -> list[str]:
    """`build` arguments for one take of a folder: the folder's options with this take's paths."""
    parser = argparse.ArgumentParser(add_help=False)
    add_arguments(parser)
    per_take = {"session", "out", "skeleton", "preview", "jobs", "timeout", "summary_json", "scheduler", "no_dask"}
    argv = [str(take), "--out", str(out_dir / f"{take.stem}.blend"),
            "--summary-json", str(out_dir / f"{take.stem}.summary.json")]
    skeleton = next((take.with_suffix(ext) for ext in (".bvh", ".fbx") if take.with_suffix(ext).is_file()), None)
    if skeleton is not None:
        argv += ["--skeleton", str(skeleton)]
    if args.preview:
        argv += ["--preview", str(Path(args.preview).resolve() / take.stem)]
    for action in parser._actions:  # the selection and skeleton options, whoever defined them
        if action.dest in per_take or not action.option_strings or action.dest == "help":
            continue
        value = getattr(args, action.dest, None)
        if value is None or value is False or value == action.default:
            continue
        flag = action.option_strings[-1]
        if value is True:
            argv.append(flag)
        elif isinstance(value, list | tuple):
            argv += [flag] + [str(v) for v in value]
        else:
            argv += [flag, str(value)]
    return argv


def child_command(argv: list[str], blender: str | None = None) -> list[str]:
    """The command that builds one take in a fresh process.

    With Python's bpy module: this Python, ``-m ropemocap_addon build``. Inside
    a Blender binary (sys.executable is Blender's Python, which has no bpy), or
    given `blender` (a binary's path): that Blender in background mode, running the same CLI.
    """
    if blender is None:
        import bpy

        blender = bpy.app.binary_path
        if not blender or Path(sys.executable).resolve() == Path(blender).resolve():
            return [sys.executable, "-m", PACKAGE_DIR.name, "build", *argv]
    code = (f"import sys, importlib; sys.path.insert(0, {str(PACKAGE_DIR.parent)!r}); "
            f"cli = importlib.import_module({PACKAGE_DIR.name!r} + '.core.cli'); "
            "sys.exit(cli.main(['build'] + sys.argv[sys.argv.index('--') + 1:]))"
            )
    return [blender, "--background", "--factory-startup", "--python-expr", code, "--", *argv]


def _run_child(take: Path, command: list[str], out_dir: Path, timeout) -> TakeSummary:
    started = time.perf_counter()
    summary_path = out_dir / f"{take.stem}.summary.json"
    summary_path.unlink(missing_ok=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(PACKAGE_DIR.parent)] + [p for p in [env.get("PYTHONPATH")] if p])
    log_path = out_dir / f"{take.stem}.log"
    try:
        proc = subprocess.run(command, capture_output=True, text=True, env=env, timeout=timeout)
        log_path.write_text(proc.stdout + proc.stderr, encoding="utf-8")
        code, stderr = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired as exc:
        out = exc.stdout or b""
        log_path.write_bytes(out if isinstance(out, bytes) else out.encode())
        return TakeSummary(take=take.stem, seconds=round(time.perf_counter() - started, 2),
                           status=f"failed: gave up after {timeout:g} s")
    if summary_path.is_file():
        data = json.loads(summary_path.read_text(encoding="utf-8"))
        summary = TakeSummary(**data)
    else:
        summary = TakeSummary(take=take.stem)
    summary.seconds = round(time.perf_counter() - started, 2)
    if summary.status.startswith("failed: "):
        summary.status += f" (log: {log_path.name})"
    elif code != 0 or summary.status != "ok":
        lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
        reason = next((ln for ln in reversed(lines) if ln.startswith("ropemocap")), lines[-1] if lines else "")
        reason = reason.split(": ", 1)[1] if reason.startswith("ropemocap build: ") else reason
        summary.status = f"failed: {reason or f'exit code {code}'} (log: {log_path.name})"
    return summary


def build_folder(args) -> list[TakeSummary]:
    folder = Path(args.session)
    out_dir = Path(args.out).resolve()
    takes = find_takes(folder)
    if not takes:
        raise CommandError(f"{folder}: no capture files (.csv, .c3d, .tsv, .trc) in this folder")
    if args.jobs < 1:
        raise CommandError("--jobs must be at least 1")
    if args.skeleton:
        raise CommandError("--skeleton names one file; for a folder, put each take's skeleton beside it "
                           "as <take>.bvh or <take>.fbx")
    stems = [t.stem for t in takes]
    twins = sorted({s for s in stems if stems.count(s) > 1})
    if twins:
        raise CommandError(f"{folder}: two takes would both be saved as {twins[0]}.blend "
                           f"({', '.join(t.name for t in takes if t.stem == twins[0])}): rename one")
    out_dir.mkdir(parents=True, exist_ok=True)
    from . import batch_dask  # (no bpy, no dask until it connects)

    if args.scheduler or (not args.no_dask and batch_dask.available()):
        summaries = batch_dask.build_folder(args, [t.resolve() for t in takes], out_dir)
        print(format_table(summaries))
        print(f"summary: {out_dir / 'summary.csv'}")
        return summaries
    print(f"building {len(takes)} takes from {folder}, {args.jobs} at a time", flush=True)
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        # child_command imports bpy: it must run here, in the main thread (bpy imported first from a
        # worker thread crashes the interpreter at exit).
        futures = [pool.submit(_run_child, take.resolve(), child_command(_child_argv(args, take.resolve(), out_dir)),
                               out_dir, args.timeout) for take in takes]
        summaries = []
        for future in futures:
            summary = future.result()
            print(f"  {summary.take}: {summary.status} ({summary.seconds:.1f} s)", flush=True)
            summaries.append(summary)
    write_summary_csv(summaries, out_dir / "summary.csv")
    print(format_table(summaries))
    print(f"summary: {out_dir / 'summary.csv'}")
    return summaries


def _cell(value, digits=1):
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def format_table(summaries) -> str:
    """The summary as an aligned text table (one row per take)."""
    head = ["take", "frames", "traces", "invented %", "residual mm", "time s", "status"]
    rows = [[s.take, _cell(s.frames), _cell(s.traces), _cell(s.invented_percent), _cell(s.residual_mm),
             _cell(s.seconds), s.status] for s in summaries]
    widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head) - 1)]
    lines = []
    for r in [head] + rows:
        cells = [c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths, strict=False))]
        lines.append("  ".join(cells + [r[-1]]))
    return "\n".join(lines)


def write_summary_csv(summaries, path: Path) -> Path:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(SUMMARY_FIELDS)
        for s in summaries:
            row = asdict(s)
            writer.writerow(["" if row[f] is None else row[f] for f in SUMMARY_FIELDS])
    return path


# --- the command ---------------------------------------------------------------------------


def run(args) -> int:
    source = Path(args.session)
    if args.scheduler and args.no_dask:
        raise CommandError("--scheduler and --no-dask: give one (--scheduler runs the takes on Dask)")
    if source.is_dir():
        summaries = build_folder(args)
        failed = [s for s in summaries if s.status != "ok"]
        if failed:
            print(f"{len(failed)} of {len(summaries)} takes failed:", file=sys.stderr)
            for s in failed:
                print(f"  {s.take}: {s.status}", file=sys.stderr)
            return 1
        return 0
    if not source.is_file():
        raise CommandError(f"{source}: no such capture file or folder")
    if args.scheduler:
        raise CommandError("--scheduler builds a folder of takes on a cluster; for one take, leave it out")
    if Path(args.out).suffix.lower() != ".blend":
        raise CommandError(f"--out {args.out}: a single take is saved as a .blend file (give OUT.blend)")
    try:
        summary = build_take(source, args.out, args)
    except BuildFailed as exc:
        if args.summary_json:
            failed = TakeSummary(take=source.stem, status=f"failed: {exc}")
            Path(args.summary_json).write_text(json.dumps(asdict(failed)), encoding="utf-8")
        _release_registration()
        raise BuildError(str(exc)) from None
    if args.summary_json:
        Path(args.summary_json).write_text(json.dumps(asdict(summary)), encoding="utf-8")
    print(f"{summary.blend}: {summary.frames} frames, {summary.traces} rope traces, "
          f"{summary.invented_percent}% invented"
          + (f", skeleton residual {summary.residual_mm} mm" if summary.residual_mm is not None else "")
          + (f"; preview {summary.sheet}" if summary.sheet else "") + f" ({summary.seconds:.1f} s)")
    _release_registration()
    return 0


"""`bench ceiling [SESSIONS ...] [--out DIR]`: how well the sample sessions' own physics refills a gap.

Issue 4 asks for a 4 mm mean error on one marker held back 30 frames, and 10 mm
on three. This benchmark measures what is possible at all on the synthetic
sessions, whatever the tracker: it re-runs the very simulation that made a
session (same scenario, seed, rope, solver, body colliders) over the benchmark's
own gaps, with more knowledge than a capture carries, and scores the hidden
markers against the truth as ``bench accuracy`` does.

Every level holds every marker outside the gap (and the hands) on its true,
noise-free path, never occluded; what changes is what the refill knows of the
hidden stretch when the gap opens at frame a (the last seen frame):

- ``exact state``: the solver's own positions and velocities of every particle at
  a. Only the hands' and seen markers' motion between frames (Catmull-Rom through
  the frame samples, not their true sub-frame path) is not the truth's.
- ``true shape``: the true position of every particle at a-2, a-1, a, as if the
  whole rope were covered in markers; velocities by the second-order backward
  difference.
- ``markers, forward`` / ``markers, both ends``: what a capture does carry, the
  markers (noise-free) at a-2 .. a, the rope between them a Catmull-Rom curve
  through them; run forward from a, or also backward from b (the first seen frame
  after the gap) and blended linearly over the gap, as the tracker's physics
  filler does (tracker/offline/rope_dynamics.py).
- ``captured markers, both ends``: the same, from the capture's own samples of
  the markers at a-2 .. a and b .. b+2 (with its jitter; a marker the capture
  does not see alone there is taken from the truth).
- ``assimilated, forward`` / ``assimilated, both ends``: about the best a tracker
  with a perfect rope model and perfect markers could hope for. The simulation
  starts from the markers alone one second before a and runs to a with every
  marker (the hidden ones too) held on its true path, so the rope between the
  markers takes on what the markers' motion implies; from there on over the gap;
  and the same backward from one second after b, blended as above. (Backward runs
  are the weaker: friction and contact do not run backwards in time.)

Compare with ``docs/accuracy/accuracy.md``: the same gaps (the gap plan of
``bench accuracy`` with the same --seed), there filled from the noisy capture.

Shapes: F frames, P particles, R rope markers, T frames of one refill.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .. import units as unit_conv
from ..errors import CommandError
from . import accuracy, gaps

#: what the refill knows at the gap's start, in the order of the table's columns
LEVELS = ("exact state", "true shape", "markers, forward", "markers, both ends", "captured markers, both ends",
          "assimilated, forward", "assimilated, both ends")
#: how long before the gap (and after it) the assimilated level runs with every marker held (s)
ASSIMILATE_S = 1.0
#: the cases of issue 4's two error targets: (markers held, gap frames)
DEFAULT_CASES = ((1, 30), (3, 30))
#: the re-run must reproduce the session's rope to this (m); anything more means the generator changed
REPRODUCE_M = 1e-6


def resimulate(truth):
    """(Scene, RopeRun) of the take a synthetic session was made from, checked against its truth."""
    from ..synth.generate import simulate_scene

    # the hybrid's length is its source file's; a skeleton take's is the session's
    seconds = None if truth.scenario == "vicon_hybrid" else len(truth.frame_numbers) / truth.fps
    scene, run, _ = simulate_scene(truth.scenario, seed=truth.seed, fps=truth.fps, seconds=seconds)
    markers = run.markers[:, ::-1] if truth.metadata.get("rope_reversed") else run.markers
    expected = unit_conv.to_metres(truth.rope, truth.units)
    if markers.shape != expected.shape or np.nanmax(np.abs(markers - expected)) > REPRODUCE_M:
        raise CommandError(f"{truth.scenario}: re-running the generator does not reproduce the session's rope "
                           "(the generator changed since the session was made): regenerate the sample sessions "
                           "with tools/make_sample_sessions.py")
    return scene, run


def markers_only_state(params, markers: np.ndarray, f: int, fps: float):
    """(P, 3) positions and (P, 3) velocities at frame f from the markers (F, R, 3) at f-2 .. f alone.

    The rope between markers is a Catmull-Rom curve through them (in marker index),
    continued straight beyond the end markers.
    """
    from ..synth.rope import catmull_rom

    first = params.marker_particles[0]
    u = (np.arange(params.n_particles) - first) / params.particles_per_marker  # fractional marker index
    shapes = []
    for g in (max(f - 2, 0), max(f - 1, 0), f):  # (at the take's first frame the velocity is 0)
        m = markers[g]
        # two phantom markers straight on beyond each end, so the end spans and the stretches beyond
        # the end markers continue the last spacing instead of bending towards a clamped end
        ext = np.concatenate([m[0] + np.outer([2, 1], m[0] - m[1]), m, m[-1] + np.outer([1, 2], m[-1] - m[-2])])
        shapes.append(catmull_rom(ext, u + 2))
    return shapes[2], backward_velocity(shapes, fps)


def backward_velocity(shapes, fps: float) -> np.ndarray:
    """Second-order backward difference of positions at three consecutive frames (oldest first)."""
    return (3 * shapes[2] - 4 * shapes[1] + shapes[0]) * (fps / 2)


def refill(scene, run, fps: float, hidden_particles, start: int, stop: int, captured=None) -> dict:
    """Each level's (n, h, 3) estimate of the hidden particles (h, in the order given) over frames
    start .. stop-1 (metres).

    start/stop: the gap's first hidden frame and the frame just after it (a = start - 1,
    b = stop); every other marker particle and the scene's held particles follow the truth.
    captured: (F, R, 3) the capture's marker samples in simulation order (metres), NaN where unseen.
    """
    from ..synth.rope import resume

    params = scene.rope
    n_p = params.n_particles
    hidden = set(int(i) for i in hidden_particles)
    a, b = start - 1, stop
    forward = np.arange(a, b + 1)
    backward = forward[::-1]
    pin_paths = {(k if k >= 0 else n_p + k): np.asarray(path) for k, path in scene.pins.items()}
    pinned = set(pin_paths)
    all_markers = {int(i) for i in params.marker_particles}

    def simulate_over(frames, x0, v0, held_ids, final_velocity=False):
        """resume() over the consecutive frames (ascending: forward in time; descending: backward)."""
        paths = {i: path[frames] for i, path in pin_paths.items()}
        for i in held_ids:
            paths.setdefault(i, run.particles[frames, i])
        colliders = None if scene.colliders is None else (scene.colliders[0][frames], scene.colliders[1])
        # the substeps of the truth's own step between the same two frames
        substeps = np.concatenate([[0], run.substeps[np.maximum(frames[1:], frames[:-1])]])
        return resume(params, fps, paths, x0, v0, substeps, colliders, reverse=bool(frames[-1] < frames[0]),
                      final_velocity=final_velocity)

    seen_ids = sorted(pinned | (all_markers - hidden))

    def run_forward(x0, v0):
        return simulate_over(forward, x0, v0, seen_ids)[1:-1]

    def run_backward(x0, v0_reversed):
        return simulate_over(backward, x0, v0_reversed, seen_ids)[1:-1][::-1]

    idx = np.array([int(i) for i in hidden_particles])  # the caller's order (a reversed rope's is descending)
    truth_p = run.particles
    out = {}
    out["exact state"] = run_forward(truth_p[a], run.velocities[a])[:, idx]
    out["true shape"] = run_forward(truth_p[a], backward_velocity(truth_p[a - 2:a + 1], fps))[:, idx]
    n_frames = len(truth_p)
    w = ((np.arange(start, stop) - a) / (b - a))[:, None, None]

    def from_markers(markers):
        x0, v0 = markers_only_state(params, markers, a, fps)
        ahead = run_forward(x0, v0)[:, idx]
        xb, vb = markers_only_state(params, markers[::-1], n_frames - 1 - b, fps)
        behind = run_backward(xb, vb)[:, idx]
        return ahead, (1 - w) * ahead + w * behind

    true_markers = truth_p[:, params.marker_particles]
    out["markers, forward"], out["markers, both ends"] = from_markers(true_markers)
    if captured is not None:
        seen = np.where(np.isnan(captured), true_markers, captured)
        out["captured markers, both ends"] = from_markers(seen)[1]

    window = int(round(ASSIMILATE_S * fps))
    every_marker = sorted(pinned | all_markers)
    w0 = max(a - window, 2)
    before = np.arange(w0, a + 1)
    xa, va = simulate_over(before, *markers_only_state(params, true_markers, w0, fps), every_marker, True)
    w1 = max(min(b + window, n_frames - 1), b)
    after = np.arange(w1, b - 1, -1)
    xb, vb = simulate_over(after, *markers_only_state(params, true_markers[::-1], n_frames - 1 - w1, fps),
                           every_marker, True)
    ahead = run_forward(xa[-1], va)[:, idx]
    behind = run_backward(xb[-1], vb)[:, idx]
    out["assimilated, forward"] = ahead
    out["assimilated, both ends"] = (1 - w) * ahead + w * behind
    return out


def run_session(name: str, session, truth, cases, per_case: int, seed: int = 0, log=print) -> list[dict]:
    """Rows (session, level, markers held, gap frames, marker-gaps, mean mm, lost) on the benchmark's gaps."""
    scene, run = resimulate(truth)
    params = scene.rope
    n_rope = truth.rope.shape[1]
    reversed_rope = bool(truth.metadata.get("rope_reversed"))
    particle_of = params.marker_particles[::-1] if reversed_rope else params.marker_particles
    alone = gaps.rope_point_table(session.point_frame_index, truth.point_kind, truth.point_marker,
                                  truth.point_merged, session.n_frames, n_rope, alone=True)
    # the very gap plan of `bench accuracy` (same cases, same order, same seed), then only the asked cases
    all_cases = [(k, n) for k in accuracy.MARKERS_HELD for n in accuracy.GAP_LENGTHS]
    rng = np.random.default_rng(seed)
    planned = gaps.plan_runs(alone >= 0, session.fps, int(truth.idle_end_index) + 1, all_cases, per_case, rng,
                             accuracy.SEPARATION_S, accuracy.CONTEXT_FRAMES)
    # the capture's own samples of each marker (oracle labels, as the baselines get), simulation order, metres
    table = gaps.rope_point_table(session.point_frame_index, truth.point_kind, truth.point_marker,
                                  truth.point_merged, session.n_frames, n_rope, alone=False)
    captured = np.where((table >= 0)[..., None], session.points[np.maximum(table, 0)].astype(np.float64), np.nan)
    captured = unit_conv.to_metres(captured, session.units)
    if reversed_rope:
        captured = captured[:, ::-1]
    wanted = {tuple(c) for c in cases}
    chosen = [g for r in planned for g in r if (g.n_markers, g.length) in wanted]
    errors = {(lv, g.n_markers, g.length): [] for g in chosen for lv in LEVELS}
    t0 = time.perf_counter()
    for g in chosen:
        hidden = particle_of[list(g.markers)]
        estimates = refill(scene, run, session.fps, hidden, g.start, g.stop, captured)
        true_p = run.particles[g.start:g.stop][:, hidden]
        for level, est in estimates.items():
            per_marker = np.linalg.norm(est - true_p, axis=2) * 1000.0  # (n, h) mm
            errors[(level, g.n_markers, g.length)].extend(per_marker.T)
    log(f"  {name}: {len(chosen)} gaps refilled at {len(LEVELS)} levels in {time.perf_counter() - t0:.1f} s")
    rows = []
    for (level, k, n), marker_gaps in errors.items():
        lost = [bool(accuracy.is_lost(e)) for e in marker_gaps]
        kept = [e for e, lo in zip(marker_gaps, lost, strict=True) if not lo]
        rows.append({"session": name, "level": level, "markers": k, "frames": n, "count": len(marker_gaps),
                     "mean_mm": float(np.mean(np.concatenate(kept))) if kept else float("nan"),
                     "lost": sum(lost)})
    return rows


def markdown(rows, cases, command: str) -> str:
    lines = ["# Physics ceiling: the sample sessions' own simulation refilling the benchmark's gaps", "",
             f"Made by `{command}`. Mean error over the held-back frames in mm (lost marker-gaps, more "
             "than 0.5 m off, left out and counted). Every marker outside the gap follows its true path; the "
             "columns say what the refill knows of the hidden stretch when the gap opens "
             "(core/bench/physics_ceiling.py). The default tracker's errors on the same gaps, from the noisy "
             "capture, are in accuracy.md.", ""]
    for k, n in cases:
        lines += [f"## {k} marker(s) held back {n} frames", "",
                  "| session | marker-gaps | " + " | ".join(LEVELS) + " |",
                  "|---|---|" + "---|" * len(LEVELS)]
        for name in sorted({r["session"] for r in rows}):
            cells = {r["level"]: r for r in rows if r["session"] == name and r["markers"] == k and r["frames"] == n}
            if not cells:
                continue
            count = next(iter(cells.values()))["count"]
            text = [f"{cells[lv]['mean_mm']:.1f}" + (f" ({cells[lv]['lost']} lost)" if cells[lv]["lost"] else "")
                    for lv in LEVELS]
            lines.append(f"| {name} | {count} | " + " | ".join(text) + " |")
        lines.append("")
    return "\n".join(lines)


def _parse_case(text: str):
    try:
        k, n = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise CommandError(f"--case {text!r}: write markers x frames, e.g. 1x30") from None
    if k < 1 or n < 1:
        raise CommandError(f"--case {text!r}: markers and frames must be 1 or more")
    return k, n


def add_arguments(parser):
    parser.add_argument("sessions", nargs="*", metavar="SESSION",
                        help="synthetic sessions with a .truth.npz beside them, or sample names (default: every "
                             "sample session made by the generator)")
    parser.add_argument("--case", action="append", metavar="KxN", default=None,
                        help="markers held x gap frames, repeatable (default: 1x30 and 3x30, issue 4's targets)")
    parser.add_argument("--gaps-per-case", type=int, default=accuracy.DEFAULT_GAPS_PER_CASE, metavar="G",
                        help=f"as in bench accuracy (default {accuracy.DEFAULT_GAPS_PER_CASE})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the gap placement, as in bench accuracy")
    parser.add_argument("--out", metavar="DIR", default=None, help="also write DIR/ceiling.md")


def run(args) -> int:
    cases = [_parse_case(c) for c in args.case] if args.case else list(DEFAULT_CASES)
    unknown = [c for c in cases if c[0] not in accuracy.MARKERS_HELD or c[1] not in accuracy.GAP_LENGTHS]
    if unknown:
        raise CommandError(f"--case {unknown[0][0]}x{unknown[0][1]}: bench accuracy places gaps of "
                           f"{'/'.join(map(str, accuracy.MARKERS_HELD))} markers x "
                           f"{'/'.join(map(str, accuracy.GAP_LENGTHS))} frames only")
    rows = []
    for path in accuracy.find_sessions(args.sessions):
        name = path.name.split(".")[0]
        session, truth = accuracy.load_sample(path)
        if truth.scenario == "vicon_hybrid" and not _hybrid_source_available():
            print(f"{name}: skipped (its body is the real capture Vicon.c3d, not found to re-run it)")
            continue
        print(f"{name}: re-running the generator", flush=True)
        rows += run_session(name, session, truth, cases, args.gaps_per_case, seed=args.seed)
    command = "python -m ropemocap_addon bench ceiling" + "".join(f" --case {k}x{n}" for k, n in cases) + (
        f" --seed {args.seed}" if args.seed else "") + "".join(f" {s}" for s in (args.sessions or []))
    text = markdown(rows, cases, command)
    print()
    print(text)
    if args.out:
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            (out / "ceiling.md").write_text(text)
        except OSError as exc:
            raise CommandError(f"{out}: cannot write ceiling.md ({exc.strerror})") from exc
        print(f"wrote {out / 'ceiling.md'}")
    return 0


def _hybrid_source_available() -> bool:
    from ..synth.hybrid import vicon_path

    return vicon_path().is_file()

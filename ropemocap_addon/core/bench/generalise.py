"""`bench generalise [--seeds A-B] [--jobs N] [--json OUT] [--csv OUT] [-- TRACK ARGS]`: the tracker on
random takes it was never tuned on.

Each seed's take (core/synth/random_take.py: rope, frame rate, units, motion,
init frame and corruption all drawn from the seed) is generated in memory,
tracked exactly as the `track` command does (the rope's fragment names at the
init frame, TrackParams from the track arguments after `--`), and scored
(bench/generalise_scores.py). Then the accuracy benchmark's gap protocol
(bench/accuracy.run_gaps): 1 marker x 30 frames, 1 x 60 and 3 adjacent x 30
held back where they were seen, repaired by the same tracker, against linear,
cubic spline and pattern fill given the true labels.

The default seeds 10000-10099 are the held-out set; 0-199 is the tuning split
(`--seeds 0-199`). Held-out takes are measured, never debugged one by one.
The table gives pooled numbers (over all samples) and the worst decile (mean of
the worst 10 % of sessions). Scored frames: the whole take offline, from the
init frame on with --online (a causal tracker does not see the frames before).
It prints what it measured and never asserts a time.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
from dataclasses import dataclass, field

from ..errors import CommandError
from . import accuracy, report
from .generalise_scores import TakeScores, pooled, score_take, worst_decile

HELD_OUT_SEEDS = (10000, 10099)
TUNING_SEEDS = (0, 199)
#: (markers held back, gap frames): the gap cases of the table
GAP_CASES = ((1, 30), (1, 60), (3, 30))
#: gaps per session and case (each placed where its markers were seen)
DEFAULT_GAPS_PER_CASE = 2


@dataclass
class SeedResult:
    """One seed's take, scores and gap records (what a worker process sends back)."""

    seed: int
    kind: str
    fps: float
    units: str
    markers: int
    frames: int
    scores: TakeScores
    #: accuracy.GapRecord per method and held-back marker-gap
    records: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    #: seconds spent generating, tracking, and on the gap runs
    seconds: dict = field(default_factory=dict)
    #: what the seed drew (Truth.metadata["random_take"]) and the rope's measured speeds (m/s)
    facts: dict = field(default_factory=dict)
    #: why the tracker failed on the untouched take, or None
    error: str | None = None
    #: --auto-detect: what `--select-auto --init-frame auto` picked and the tracking from it (auto_detect_seed)
    auto: dict | None = None

    @property
    def failed(self) -> bool:
        return self.error is not None


def parse_seeds(text: str) -> list[int]:
    """'A-B' (inclusive), 'N', or a comma-separated list of those -> seeds in order, each once."""
    seeds: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise CommandError(f"--seeds: {part!r} is not N or A-B (whole numbers, A <= B)") from None
        if a < 0 or b < a:
            raise CommandError(f"--seeds: {part!r} is not N or A-B (whole numbers, 0 <= A <= B)")
        seeds += [s for s in range(a, b + 1) if s not in seeds]
    return seeds


def tracker_kwargs(track_args: list[str]) -> tuple[dict, str]:
    """TrackParams keyword arguments from `track`'s tracker options, and a label for them."""
    from ..commands.track import add_tracker_arguments, params_from_args

    parser = argparse.ArgumentParser(prog="bench generalise ... --", add_help=False)
    add_tracker_arguments(parser)
    args, unknown = parser.parse_known_args(track_args)
    if unknown:
        raise CommandError(f"not a tracker option after '--': {' '.join(unknown)} "
                           "(--method, --online, --gamma, --max-temp-markers)")
    kwargs = dataclasses.asdict(params_from_args(args))
    label = f"{kwargs['method']} {'online' if kwargs['online'] else 'offline'}"
    extras = [f"{k}={v}" for k, v in kwargs.items() if k not in ("method", "online") and v is not None]
    return kwargs, label + (f" ({', '.join(extras)})" if extras else "")


def run_seed(seed: int, kwargs: dict, label: str, per_case: int, auto: bool = False) -> SeedResult:
    """Generate, track, score and gap-test one seed's take (what one worker does); with `auto`, also
    auto-detect the rope and track from that (auto_detect_seed)."""
    from ..synth.random_take import generate_random

    t0 = time.perf_counter()
    session, truth = generate_random(seed)
    t1 = time.perf_counter()
    facts = truth.metadata["random_take"]
    notes, error = [], None
    try:
        result = accuracy.track_on_truth(session, truth, kwargs)
    except Exception as exc:  # scored, not debugged: a failure scores nothing covered and every marker lost
        result, error = None, f"{type(exc).__name__}: {exc}"
    t2 = time.perf_counter()
    first = truth.idle_index if kwargs["online"] else 0
    scores = score_take(result, truth.rope, truth.rope_seen, truth.point_kind, truth.point_marker, first,
                        session.metres_per_unit)
    records, _runs = accuracy.run_gaps(f"seed {seed}", session, truth, GAP_CASES, per_case, {label: kwargs},
                                       seed=seed, notes=notes, log=lambda _s: None)
    t3 = time.perf_counter()
    seconds = {"generate": t1 - t0, "track": t2 - t1, "gaps": t3 - t2}
    found = None
    if auto:
        found = auto_detect_seed(session, truth, kwargs, first)
        seconds["auto"] = time.perf_counter() - t3
    return SeedResult(seed=seed, kind=facts["kind"], fps=float(session.fps), units=session.units,
                      markers=truth.rope.shape[1], frames=session.n_frames, scores=scores, records=records,
                      notes=notes, seconds=seconds,
                      facts={**facts, "rope_speed_m_s": truth.metadata["rope_speed_m_s"]}, error=error, auto=found)


def auto_detect_seed(session, truth, kwargs: dict, first: int) -> dict:
    """`--select-auto --init-frame auto` on one take -> {refused (its message or None), frame, picked (points),
    right (rope markers among them), seen (rope markers seen at that frame), scores (TakeScores of the tracking
    from that selection, or None)}. Precision = right / picked, recall = right / seen."""
    from ..tracker import RopeSelection, TrackParams, track
    from ..tracker.selection import auto_init_frame

    try:
        frame_no, _note, points = auto_init_frame(session, TrackParams(**kwargs))
    except CommandError as exc:
        return {"refused": str(exc), "frame": None, "picked": 0, "right": 0, "seen": 0, "scores": None}
    k = session.frame_index(frame_no)
    o0, o1 = int(session.offsets[k]), int(session.offsets[k + 1])
    seen = len(set(truth.point_marker[o0:o1][truth.point_kind[o0:o1] == 0].tolist()))
    right = len(set(truth.point_marker[points][truth.point_kind[points] == 0].tolist()))
    try:
        result = track(session, RopeSelection(kind="points", point_indices=points), frame_no, TrackParams(**kwargs))
    except Exception:  # scored, not debugged: nothing covered
        result = None
    scores = score_take(result, truth.rope, truth.rope_seen, truth.point_kind, truth.point_marker, first,
                        session.metres_per_unit)
    return {"refused": None, "frame": int(frame_no), "picked": int(len(points)), "right": right, "seen": seen,
            "scores": dataclasses.asdict(scores)}


def run_all(seeds, kwargs: dict, label: str, per_case: int, jobs: int, auto: bool = False) -> list[SeedResult]:
    """run_seed over `seeds`, `jobs` processes at a time; results in seed order. A progress bar on a terminal
    (core/progress.py)."""
    from .. import progress

    with progress.bar(total=len(seeds), desc="bench generalise", unit="take") as shown:
        if jobs <= 1:
            results = []
            for s in seeds:
                results.append(run_seed(s, kwargs, label, per_case, auto))
                shown.update(1)
            return results
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # one take per task: takes are independent, and the simulation and the tracker are single-threaded numpy
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = {pool.submit(run_seed, s, kwargs, label, per_case, auto): s for s in seeds}
            done = {}
            for fut in as_completed(futures):
                done[futures[fut]] = fut.result()
                shown.update(1, failed=sum(r.failed for r in done.values()))
        return [done[s] for s in seeds]


# --- the table ---------------------------------------------------------------------------------------------


def _pct(x: float, digits: int = 2) -> str:
    return "–" if not math.isfinite(x) else f"{100.0 * x:.{digits}f} %"


def _mm(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.1f}"


def table(results: list[SeedResult], label: str) -> list[str]:
    """The one markdown table: pooled and worst decile of every score, then the gap errors."""
    scores = [r.scores for r in results]
    total = pooled(scores)
    lines = ["| metric | pooled | worst decile |", "|---|---|---|"]
    for name, text, higher_is_worse in (("id_acc", "id_acc", False), ("false_rope", "false rope", True),
                                        ("cover5", "cover5", False),
                                        ("cubic_cover5", "cubic_cover5 (oracle: the floor for cover5)", False)):
        lines.append(f"| {text} | {_pct(getattr(total, name))} | "
                     f"{_pct(worst_decile([getattr(s, name) for s in scores], higher_is_worse))} |")
    most = max((s.lost for s in scores), default=0)
    lines.append(f"| markers lost | {total.lost} of {total.markers} (max {most} in one session, "
                 f"{sum(s.lost > 0 for s in scores)} sessions) | "
                 f"{worst_decile([s.lost for s in scores], True):.1f} per session |")
    methods = [label] + list(accuracy.BASELINES)
    for k, n in GAP_CASES:
        for m in methods:
            recs = [g for r in results for g in r.records if g.method == m and (g.n_markers, g.length) == (k, n)]
            per_session = [accuracy.summarise([g for g in r.records if g.method == m
                                               and (g.n_markers, g.length) == (k, n)]) for r in results]
            worst = worst_decile([s["mean_mm"] for s in per_session if s["gaps"]], higher_is_worse=True)
            lines.append(f"| gap {k} x {n} fr, mm (×{len(recs)}): {m} | {report.cell(accuracy.summarise(recs))} | "
                         f"{_mm(worst)} |")
        lines += edge_rows(results, label, k, n)
    if any(r.auto is not None for r in results):
        lines += auto_rows(results)
    return lines


#: a tracker's trace is right at a gap's edge when it is within this (mm) of the true marker there
EDGE_RIGHT_MM = 20.0


def edge_rows(results: list[SeedResult], label: str, k: int, n: int) -> list[str]:
    """Two rows for one gap case: the tracker's mean error on the gaps where its trace is right at both edges
    (within EDGE_RIGHT_MM the frame before and after: the gap is a filling question) and on the others (its
    trace was, or went, on another point: a labelling one), each beside pattern fill on the same gaps."""
    ours, pattern = {}, {}
    for r in results:
        for g in r.records:
            if (g.n_markers, g.length) != (k, n):
                continue
            key = (r.seed, g.marker, g.start_frame)
            if g.method == label:
                ours[key] = g
            elif g.method == "pattern":
                pattern[key] = g
    right = {key for key, g in ours.items() if g.edge_mm is not None and max(g.edge_mm) <= EDGE_RIGHT_MM}
    rows = []
    for name, keys in (("right at both edges", right), ("wrong at an edge, or no trace", set(ours) - right)):
        mine = accuracy.summarise([ours[key] for key in keys])
        theirs = accuracy.summarise([pattern[key] for key in keys if key in pattern])
        rows.append(f"| gap {k} x {n}: {label} where its trace is {name} (×{len(keys)}) | {report.cell(mine)} | "
                    f"pattern there: {report.cell(theirs)} |")
    return rows


def auto_rows(results: list[SeedResult]) -> list[str]:
    """--auto-detect's rows of the table: how often auto-detect gave a selection, its precision and recall
    against the rope markers seen at the frame it chose, and the tracking from it against the true selection."""
    runs = [r for r in results if r.auto is not None]
    took = [r for r in runs if r.auto["refused"] is None]
    picked, right, seen = (sum(r.auto[k] for r in took) for k in ("picked", "right", "seen"))
    per_prec = [r.auto["right"] / r.auto["picked"] if r.auto["picked"] else 0.0 for r in took]
    per_rec = [r.auto["right"] / r.auto["seen"] if r.auto["seen"] else 0.0 for r in took]
    good = sum(p >= 0.99 and q >= 0.95 for p, q in zip(per_prec, per_rec, strict=True))
    auto_scores = [TakeScores(**r.auto["scores"]) if r.auto["scores"] else None for r in runs]
    # a refusal tracks nothing: its cover5 counts as 0 (pairs of the take, nothing covered)
    cover = [s if s is not None else dataclasses.replace(r.scores, covered=0, observed=0, right=0, false=0)
             for s, r in zip(auto_scores, runs, strict=True)]
    loss = [r.scores.cover5 - c.cover5 for r, c in zip(runs, cover, strict=True)]
    within = sum(x <= 0.01 for x in loss)
    nan = float("nan")
    return [
        f"| auto-detect: a selection given (not refused) | {len(took)} of {len(runs)} takes | – |",
        f"| auto-detect: precision (rope markers / picked) | {_pct(right / picked if picked else nan)} | "
        f"{_pct(worst_decile(per_prec))} |",
        f"| auto-detect: recall (of rope markers seen at its frame) | {_pct(right / seen if seen else nan)} | "
        f"{_pct(worst_decile(per_rec))} |",
        f"| auto-detect: precision ≥ 99 % and recall ≥ 95 % | {good} of {len(runs)} takes | – |",
        f"| auto-detect: cover5 tracking from its selection (refused: 0) | {_pct(pooled(cover).cover5)} | "
        f"{_pct(worst_decile([c.cover5 for c in cover]))} |",
        f"| auto-detect: cover5 lost against the true selection (points) | "
        f"{100 * float(sum(loss)) / max(len(loss), 1):.2f} mean, within 1 point on {within} of {len(runs)} | "
        f"{100 * worst_decile(loss, True):.2f} |",
    ]


def write_csv(results: list[SeedResult], path) -> None:
    """One row per session: seed, kind, fps, markers, id_acc, false rope, cover5, lost (and the oracle)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["seed", "kind", "fps", "markers", "id_acc", "false_rope", "cover5", "lost", "cubic_cover5",
                    "failed"])
        for r in results:
            s = r.scores
            w.writerow([r.seed, r.kind, f"{r.fps:g}", r.markers, f"{s.id_acc:.5f}", f"{s.false_rope:.5f}",
                        f"{s.cover5:.5f}", s.lost, f"{s.cubic_cover5:.5f}", int(r.failed)])


def write_json(results: list[SeedResult], lines: list[str], meta: dict, path) -> None:
    per_session = [{"seed": r.seed, "kind": r.kind, "fps": r.fps, "units": r.units, "markers": r.markers,
                    "frames": r.frames, "error": r.error, "seconds": r.seconds, "notes": r.notes, "take": r.facts,
                    "auto": r.auto,
                    **dataclasses.asdict(r.scores),
                    **{k: getattr(r.scores, k) for k in ("id_acc", "false_rope", "cover5", "cubic_cover5")}}
                   for r in results]
    with open(path, "w") as f:
        json.dump({**meta, "table": lines, "sessions": per_session}, f, indent=1)


# --- command ------------------------------------------------------------------------------------------------


def add_arguments(parser):
    parser.add_argument("--seeds", default=f"{HELD_OUT_SEEDS[0]}-{HELD_OUT_SEEDS[1]}", metavar="A-B",
                        help=f"random takes to run (default the held-out set {HELD_OUT_SEEDS[0]}-{HELD_OUT_SEEDS[1]}; "
                             f"the tuning split is {TUNING_SEEDS[0]}-{TUNING_SEEDS[1]})")
    parser.add_argument("--jobs", type=int, default=2, metavar="N",
                        help="takes run in parallel processes (default 2; 1 runs everything in this process)")
    parser.add_argument("--gaps-per-case", type=int, default=DEFAULT_GAPS_PER_CASE, metavar="G",
                        help=f"held-back gaps per session for each gap case (default {DEFAULT_GAPS_PER_CASE})")
    parser.add_argument("--json", metavar="OUT", help="also write the table and every session's scores as JSON")
    parser.add_argument("--csv", metavar="OUT", help="also write one line per session as CSV")
    parser.add_argument("--auto-detect", action="store_true",
                        help="also auto-detect the rope (--select-auto --init-frame auto) and track from that "
                             "selection: rows of its precision, recall and cover5 against the true selection")
    parser.add_argument("track_args", nargs="*", metavar="-- TRACK ARGS",
                        help="tracker options as `track` takes them, after `--` (e.g. -- --online --method thesis)")


def run(args) -> int:
    seeds = parse_seeds(args.seeds)
    if args.gaps_per_case < 1:
        raise CommandError("--gaps-per-case must be 1 or more")
    kwargs, label = tracker_kwargs(list(args.track_args))
    t0 = time.perf_counter()
    results = run_all(seeds, kwargs, label, args.gaps_per_case, max(1, min(int(args.jobs), len(seeds))),
                      bool(getattr(args, "auto_detect", False)))
    wall = time.perf_counter() - t0
    lines = table(results, label)
    failed = [r.seed for r in results if r.failed]
    work = sum(sum(r.seconds.values()) for r in results)
    print(f"bench generalise: seeds {args.seeds} ({len(results)} random takes, {len(failed)} failed), tracker "
          f"{label}; frames scored: {'from the init frame' if kwargs['online'] else 'all'}")
    print()
    print("\n".join(lines))
    print()
    for r in results:
        if r.failed:
            print(f"  seed {r.seed} ({r.kind}): the tracker failed: {r.error}")
    n_notes = sum(len(r.notes) for r in results)
    if n_notes:
        print(f"  {n_notes} note(s) from the gap runs (gaps that could not be placed, failed runs): see --json")
    wrote = []
    if args.csv:
        write_csv(results, args.csv)
        wrote.append(args.csv)
    if args.json:
        meta = {"seeds": args.seeds, "tracker": label, "track_kwargs": kwargs, "wall_seconds": wall,
                "failed_seeds": failed}
        write_json(results, lines, meta, args.json)
        wrote.append(args.json)
    if wrote:
        print(f"wrote {', '.join(wrote)}")
    print(f"wall time {wall:.0f} s for {len(results)} takes with {args.jobs} job(s) "
          f"({work / max(len(results), 1):.1f} s of work per take: generate, track, gap runs)")
    return 0

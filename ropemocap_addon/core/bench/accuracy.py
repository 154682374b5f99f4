"""`bench accuracy [SESSIONS ...] [--out DIR] [--quick]`: gap-repair error and labelling against ground truth.

The thesis's Fig. 4.4 protocol, with the baselines commercial tools offer:

1. On a sample session with ground truth, hold back n consecutive frames of k
   adjacent rope markers (k = 1, 2, 3; n = 10 .. 100 frames) at random start
   frames during the motion (after the idle stretch, where the marker is really
   seen throughout the gap and two frames either side). The samples are removed
   from the session (a fragment spanning the gap is renamed after it, as a
   passive system would); several gaps at least 2 s apart share one tracker run.
2. Every method fills the same gaps. Baselines (linear, cubic spline, pattern
   fill from the block's two rope neighbours) get the oracle labelled marker
   trajectories, as commercial gap filling runs on labelled data; the trackers
   (thesis online, default online and offline) label the un-indexed session
   themselves, and their traces are matched to true markers by majority.
3. Error = distance from the method's position to the marker's true (noise-free)
   position at every held-back frame, in mm. A marker-gap where the method is
   ever more than 0.5 m off (or has no trace for the marker) is *lost* (the
   thesis's failure rule); mean and 95th percentile are over the frames of the
   marker-gaps that are not lost, lost % is over marker-gaps.
4. Labelling scores of the three tracker variants on the untouched sessions.

Writes DIR/accuracy.md (tables, targets), DIR/accuracy.png (error against gap
length, one line per method, pooled over sessions), DIR/accuracy_sessions.png
(the same per session), with --csv also DIR/accuracy_gaps.csv (every
marker-gap), and prints the tables. It never asserts a time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CommandError
from ..session import ReadError, Session
from . import baselines, gaps, labelling, report

#: gap lengths in frames and block sizes of the thesis's Fig. 4.4 protocol
GAP_LENGTHS = (10, 20, 30, 40, 60, 80, 100)
MARKERS_HELD = (1, 2, 3)
QUICK_GAP_LENGTHS = (10, 30)
QUICK_MARKERS_HELD = (1, 3)
#: the thesis's failure rule: an invented marker more than this far from the actual one is lost (m)
LOST_M = 0.5
#: gaps per session for every (markers held, gap length) in a full run
DEFAULT_GAPS_PER_CASE = 8
#: gaps sharing a tracker run are at least this far apart (s)
SEPARATION_S = 2.0
#: frames either side of a gap where the held-back markers must be seen (so the gap is exactly n long)
CONTEXT_FRAMES = 2

BASELINES = ("linear", "spline", "pattern", "causal neighbour")
#: tracker variants: name -> TrackParams keyword arguments
TRACKERS = {
    "thesis online": {"method": "thesis", "online": True},
    "default online": {"method": "default", "online": True},
    "default offline": {"method": "default", "online": False},
}
METHODS = BASELINES + tuple(TRACKERS)
#: the method the targets are about ("our default")
OURS = "default offline"

REPO_ROOT = Path(__file__).resolve().parents[3]
SAMPLE_DIR = REPO_ROOT / "sample_sessions"
DEFAULT_OUT = REPO_ROOT / "docs" / "accuracy"


@dataclass
class GapRecord:
    """One held-back marker over one gap, filled by one method."""

    session: str
    method: str
    #: markers held back together (k) and gap length in frames (n)
    n_markers: int
    length: int
    marker: int
    #: first rope marker of the held-back block (marker is one of first_marker .. first_marker + n_markers - 1)
    first_marker: int
    #: file frame number of the first held-back frame
    start_frame: int
    #: (n,) float64 error per held-back frame in mm; None when the method gave no position
    errors_mm: np.ndarray | None
    lost: bool
    #: trackers only: error (mm) of the marker's trace at the frame just before and just after the
    #: gap, where the marker is seen; a large one means the trace was already (or still) on the wrong
    #: point, i.e. a labelling failure rather than a gap-repair one. None for the baselines.
    edge_mm: tuple[float, float] | None = None


@dataclass
class SessionResult:
    name: str
    fps: float
    records: list = field(default_factory=list)
    #: tracker variant -> LabellingScores (None when that tracker failed)
    labelling: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    runs: int = 0


# --- scoring -------------------------------------------------------------------


def gap_errors_mm(estimate, true_positions: np.ndarray, mm_per_unit: float) -> np.ndarray | None:
    """(n,) mm distance between an (n, 3) estimate and the true (n, 3) positions (same unit)."""
    if estimate is None:
        return None
    diff = np.asarray(estimate, dtype=np.float64) - np.asarray(true_positions, dtype=np.float64)
    return np.linalg.norm(diff, axis=1) * mm_per_unit


def is_lost(errors_mm: np.ndarray | None, lost_mm: float = LOST_M * 1000.0) -> bool:
    """Lost: no estimate, a missing position, or more than `lost_mm` off at any frame."""
    return errors_mm is None or not bool(np.all(errors_mm <= lost_mm))


def summarise(records) -> dict:
    """mean and 95th percentile (mm) over the frames of the marker-gaps not lost; lost % of marker-gaps."""
    records = list(records)
    kept = [r.errors_mm for r in records if not r.lost]
    frames = np.concatenate(kept) if kept else np.zeros(0)
    return {
        "gaps": len(records),
        "lost_pct": 100.0 * sum(r.lost for r in records) / len(records) if records else float("nan"),
        "mean_mm": float(frames.mean()) if len(frames) else float("nan"),
        "p95_mm": float(np.percentile(frames, 95)) if len(frames) else float("nan"),
    }


# --- sessions --------------------------------------------------------------------


def truth_path(session_path: Path) -> Path:
    """`take.csv` -> `take.truth.npz` beside it."""
    return session_path.with_name(session_path.name.split(".")[0] + ".truth.npz")


def find_sessions(names) -> list[Path]:
    """Session files to run: the given paths (or sample names), else every sample with a truth file."""
    if not names:
        found = sorted(p for p in SAMPLE_DIR.glob("*.csv") if truth_path(p).exists())
        if not found:
            raise CommandError(f"no sample sessions with a .truth.npz in {SAMPLE_DIR}: "
                               "make them with tools/make_sample_sessions.py or name a session")
        return found
    paths = []
    for name in names:
        p = Path(name)
        if not p.exists() and (SAMPLE_DIR / f"{name}.csv").exists():
            p = SAMPLE_DIR / f"{name}.csv"
        if not p.exists():
            raise CommandError(f"{name}: no such session file (nor a sample session of that name in {SAMPLE_DIR})")
        if not truth_path(p).exists():
            raise CommandError(f"{p}: no ground truth beside it ({truth_path(p).name}); "
                               "the accuracy benchmark needs a synthetic session with its truth file")
        paths.append(p)
    return paths


def load_sample(path: Path):
    """(Session, Truth) of a session file and its truth file, checked to belong together."""
    from .. import formats
    from ..synth import Truth

    session = formats.read(path)
    try:
        truth = Truth.load(truth_path(path))
    except (OSError, ValueError, KeyError) as exc:
        raise CommandError(f"{truth_path(path)}: cannot read the ground truth ({exc})") from exc
    if len(truth.point_kind) != session.n_points or not np.array_equal(truth.frame_numbers, session.frame_numbers):
        raise CommandError(f"{truth_path(path)}: does not match {path.name} ({len(truth.point_kind)} truth points, "
                           f"{session.n_points} in the session): regenerate both together")
    return session, truth


# --- one session -------------------------------------------------------------------


def track_on_truth(session: Session, truth, kwargs: dict):
    """The tracker run as the `track` command runs it: the rope's names at the init frame, TrackParams(**kwargs)."""
    from ..tracker import RopeSelection, TrackParams, track

    selection = RopeSelection(kind="ids", names=list(truth.rope_names_at_idle))
    return track(session, selection, int(truth.idle_frame), TrackParams(**kwargs))


def first_gap_index(truth) -> int:
    """Gaps start after the idle stretch and after the init frame (a random take's init frame may be later)."""
    return max(int(truth.idle_end_index), truth.idle_index) + 1


def _baseline_fill(method: str, dense: np.ndarray, gap: gaps.Gap, j: int) -> np.ndarray | None:
    """(n, 3) baseline estimate of marker j over the gap from the oracle labelled dense (F, R, 3)."""
    traj = dense[:, j]
    try:
        if method == "linear":
            return baselines.linear_fill(traj, gap.start, gap.stop)
        if method == "spline":
            return baselines.spline_fill(traj, gap.start, gap.stop)
        donors, weights = baselines.neighbour_donors(gap.first_marker, gap.n_markers, dense.shape[1], j)
        fill = baselines.pattern_fill if method == "pattern" else baselines.neighbour_fill
        return fill(traj, gap.start, gap.stop, [dense[:, d] for d in donors], weights)
    except baselines.FillError:
        return None


def run_session(name: str, session: Session, truth, lengths, markers_held, per_case: int, seed: int = 0,
                log=print) -> SessionResult:
    """Hold back gaps in `session`, fill them with every method, score; then score labelling."""
    result = SessionResult(name=name, fps=float(session.fps))
    cases = [(k, n) for k in markers_held for n in lengths]
    result.records, result.runs = run_gaps(name, session, truth, cases, per_case, TRACKERS, seed, result.notes, log)

    log(f"  {name}: labelling on the untouched session")
    frame_of = session.point_frame_index
    for m, kwargs in TRACKERS.items():
        try:
            res = track_on_truth(session, truth, kwargs)
        except Exception as exc:
            result.notes.append(f"{name}: {m} failed on the untouched session: {type(exc).__name__}: {exc}")
            result.labelling[m] = None
            continue
        result.labelling[m] = labelling.labelling_scores(
            res.rope, res.rope_status, res.rope_point_index, res.point_trace, frame_of, truth.point_kind,
            truth.point_marker, truth.rope, truth.idle_index, session.metres_per_unit)
    return result


def run_gaps(name: str, session: Session, truth, cases, per_case: int, trackers: dict, seed: int = 0,
             notes: list | None = None, log=print) -> tuple[list[GapRecord], int]:
    """Hold back `per_case` gaps of every (k markers, n frames) case in `session` and fill them with the
    baselines and every tracker of `trackers` (name -> TrackParams keyword arguments).

    Returns (one GapRecord per method and held-back marker-gap, tracker runs); what went wrong is
    appended to `notes`.
    """
    notes = [] if notes is None else notes
    methods = BASELINES + tuple(trackers)
    records: list[GapRecord] = []
    mm = session.metres_per_unit * 1000.0
    n_rope = truth.rope.shape[1]
    frame_of = session.point_frame_index
    alone = gaps.rope_point_table(frame_of, truth.point_kind, truth.point_marker, truth.point_merged,
                                  session.n_frames, n_rope, alone=True)
    rng = np.random.default_rng(seed)
    runs = gaps.plan_runs(alone >= 0, session.fps, first_gap_index(truth), cases, per_case, rng, SEPARATION_S,
                          CONTEXT_FRAMES)
    placed = {c: 0 for c in cases}
    for run in runs:
        for g in run:
            placed[(g.n_markers, g.length)] += 1
    short = [f"{k} x {n} ({c})" for (k, n), c in placed.items() if c < per_case]
    if short:
        notes.append(f"{name}: fewer than {per_case} gaps could be placed for markers x frames (placed): "
                     + ", ".join(short))

    for i, run in enumerate(runs):
        log(f"  {name}: run {i + 1}/{len(runs)}, {len(run)} gaps")
        gapped, keep = gaps.hold_back(session, alone, run)
        kind, marker = truth.point_kind[keep], truth.point_marker[keep]
        merged = truth.point_merged[keep]
        # oracle labelling for the baselines: every remaining rope sample under its true marker
        table = gaps.rope_point_table(gapped.point_frame_index, kind, marker, merged, gapped.n_frames, n_rope,
                                      alone=False)
        dense = np.where((table >= 0)[..., None], gapped.points[np.maximum(table, 0)].astype(np.float64), np.nan)
        estimates = {m: {} for m in methods}
        edges = {}  # (tracker, gap, marker) -> errors at the frames around the gap
        for g in run:
            for j in g.markers:
                for m in BASELINES:
                    estimates[m][(g, j)] = _baseline_fill(m, dense, g, j)
        for m, kwargs in trackers.items():
            try:
                res = track_on_truth(gapped, truth, kwargs)
            except Exception as exc:  # the tracker is scored, not debugged, here: a crash loses the run's gaps
                notes.append(f"{name}: {m} failed on run {i + 1}: {type(exc).__name__}: {exc}")
                for g in run:
                    for j in g.markers:
                        estimates[m][(g, j)] = None
                continue
            _, marker_trace = labelling.match_traces(res.point_trace, kind, marker, res.n_traces, n_rope)
            for g in run:
                for j in g.markers:
                    r = marker_trace[j]
                    estimates[m][(g, j)] = None if r < 0 else res.rope[g.start:g.stop, r]
                    if r >= 0:
                        around = [g.start - 1, g.stop]
                        e = gap_errors_mm(res.rope[around, r], truth.rope[around, j], mm)
                        edges[(m, g, j)] = (float(e[0]), float(e[1]))
        for m in methods:
            for (g, j), est in estimates[m].items():
                err = gap_errors_mm(est, truth.rope[g.start:g.stop, j], mm)
                records.append(GapRecord(
                    session=name, method=m, n_markers=g.n_markers, length=g.length, marker=j,
                    first_marker=g.first_marker,
                    start_frame=int(session.frame_numbers[g.start]), errors_mm=err, lost=is_lost(err),
                    edge_mm=edges.get((m, g, j))))
    return records, len(runs)


def _run_path(path: Path, lengths, markers_held, per_case: int, seed: int) -> SessionResult | str:
    """run_session on a session file (what one worker process does); the message of a file that
    cannot be read, as a string (an exception with custom arguments does not cross processes)."""
    name = path.name.split(".")[0]
    print(f"{name}: reading {path}", flush=True)
    try:
        session, truth = load_sample(path)
    except (ReadError, CommandError) as exc:
        return str(exc)
    return run_session(name, session, truth, lengths, markers_held, per_case, seed=seed,
                       log=lambda s: print(s, flush=True))


# --- command ---------------------------------------------------------------------------


def add_arguments(parser):
    parser.add_argument("sessions", nargs="*", metavar="SESSION",
                        help="session files with a .truth.npz beside them, or sample names "
                             "(default: every sample session with ground truth)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help=f"folder for accuracy.md/.png (default {DEFAULT_OUT.relative_to(REPO_ROOT)}; "
                             "with --quick: ./accuracy-quick)")
    parser.add_argument("--quick", action="store_true",
                        help=f"a much smaller run (gaps of {'/'.join(map(str, QUICK_GAP_LENGTHS))} frames, "
                             f"{'/'.join(map(str, QUICK_MARKERS_HELD))} markers, one gap each) for tests and CI")
    parser.add_argument("--gaps-per-case", type=int, default=None, metavar="G",
                        help=f"gaps per session for every (markers held, gap length) (default {DEFAULT_GAPS_PER_CASE}; "
                             "--quick 1)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the gap placement (default 0)")
    parser.add_argument("--jobs", type=int, default=2, metavar="N",
                        help="sessions run in parallel processes (default 2; 1 runs everything in this process)")
    parser.add_argument("--csv", action="store_true",
                        help="also write DIR/accuracy_gaps.csv: every marker-gap and method with its error")


def run(args) -> int:
    quick = bool(getattr(args, "quick", False))
    lengths = QUICK_GAP_LENGTHS if quick else GAP_LENGTHS
    markers_held = QUICK_MARKERS_HELD if quick else MARKERS_HELD
    per_case = args.gaps_per_case if args.gaps_per_case is not None else (1 if quick else DEFAULT_GAPS_PER_CASE)
    if per_case < 1:
        raise CommandError("--gaps-per-case must be 1 or more")
    out = Path(args.out) if args.out else (Path("accuracy-quick") if quick else DEFAULT_OUT)
    paths = find_sessions(args.sessions)
    t0 = time.perf_counter()
    jobs = max(1, min(int(args.jobs), len(paths)))
    work = [(p, lengths, markers_held, per_case, args.seed) for p in paths]
    from .. import progress

    with progress.bar(total=len(work), desc="bench accuracy", unit="session") as shown:  # on a terminal only
        if jobs == 1:
            results = []
            for w in work:
                results.append(_run_path(*w))
                shown.update(1)
        else:
            # one session per process: sessions are independent and a tracker run is single-threaded numpy
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=jobs) as pool:
                results = []
                for r in pool.map(_run_path, *zip(*work, strict=True)):
                    results.append(r)
                    shown.update(1)
    seconds = time.perf_counter() - t0
    failed = [r for r in results if isinstance(r, str)]
    if failed:
        raise CommandError("; ".join(failed))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CommandError(f"{out}: cannot create the output folder ({exc.strerror})") from exc
    command = "python -m ropemocap_addon bench accuracy" + (" --quick" if quick else "") + (
        f" --gaps-per-case {per_case}" if args.gaps_per_case is not None else "") + (
        f" --seed {args.seed}" if args.seed else "") + "".join(f" {p}" for p in (args.sessions or []))
    text = report.markdown(results, METHODS, lengths, markers_held, OURS, command, per_case)
    (out / "accuracy.md").write_text(text)
    written = [out / "accuracy.md", out / "accuracy.png", out / "accuracy_sessions.png"]
    if args.csv:
        report.write_gap_csv(results, out / "accuracy_gaps.csv")
        written.append(out / "accuracy_gaps.csv")
    report.plot(results, out / "accuracy.png", METHODS, lengths, markers_held, per_session=False)
    report.plot(results, out / "accuracy_sessions.png", METHODS, lengths, markers_held, per_session=True)
    print()
    print(text)
    print(f"wrote {', '.join(map(str, written))} ({seconds:.0f} s of benchmark)")
    return 0

"""Tables, target checks and plots of the accuracy benchmark (see :mod:`.accuracy`).

Input everywhere: a list of ``accuracy.SessionResult`` (per session, its
``GapRecord`` list and labelling scores). Errors are in mm.
"""

from __future__ import annotations

import csv
import math

import numpy as np

#: targets of issue 4 (benchmark, not tests)
TARGET_SINGLE_MM = 4.0  # 1 marker held back 30 frames, offline, 120 Hz
TARGET_TRIPLE_MM = 10.0  # 3 adjacent markers, 30 frames
TARGET_GAP_FRAMES = 30
TARGET_FPS = 120.0
TARGET_RIGHT_PCT = 99.5
TARGET_FALSE_PCT = 0.2


def _summary(records):
    from .accuracy import summarise

    return summarise(records)


def _select(results, method=None, n_markers=None, length=None, session=None):
    return [r for res in results if session is None or res.name == session for r in res.records
            if (method is None or r.method == method) and (n_markers is None or r.n_markers == n_markers)
            and (length is None or r.length == length)]


def gap_key(r) -> tuple:
    """What identifies one held-back marker-gap across methods."""
    return (r.start_frame, r.length, r.n_markers, r.first_marker, r.marker)


def _fmt(x: float, digits: int = 1) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def cell(summary: dict) -> str:
    """'mean / p95 (lost %)' in mm, or '–' when no gap was measured."""
    if not summary["gaps"]:
        return "–"
    text = f"{_fmt(summary['mean_mm'])} / {_fmt(summary['p95_mm'])}"
    if summary["lost_pct"] > 0:
        text += f" ({summary['lost_pct']:.0f} % lost)" if summary["lost_pct"] >= 1 else " (<1 % lost)"
    return text


def method_table(results, methods, lengths, n_markers, session=None) -> list[str]:
    """Markdown rows: one per method, one column per gap length; cells from :func:`cell`."""
    counts = [len(_select(results, methods[0], n_markers, n, session)) for n in lengths]
    lines = ["| method | " + " | ".join(f"{n} fr (×{c})" for n, c in zip(lengths, counts, strict=True)) + " |",
             "|---|" + "---|" * len(lengths)]
    for m in methods:
        cells = [cell(_summary(_select(results, m, n_markers, n, session))) for n in lengths]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return lines


def labelling_table(results) -> list[str]:
    lines = ["| session | tracker | observed rope samples on the right trace | ... on no trace | false rope | "
             "frames with every marker within 5 cm | identity swaps > 5 frames | unmatched markers | "
             "true marker of trace 0, 1, ... |",
             "|---|---|---|---|---|---|---|---|---|"]
    for res in results:
        for m, s in res.labelling.items():
            if s is None:
                lines.append(f"| {res.name} | {m} | failed | | | | | | |")
                continue
            order = list(s.trace_marker)
            n = len(order)
            if order == list(range(n)) or order == list(range(n))[::-1]:
                order_text = "rope order" + (" (reversed)" if n > 1 and order[0] > order[-1] else "")
            else:
                order_text = " ".join("–" if m < 0 else str(m) for m in order)
            lines.append(f"| {res.name} | {m} | {s.right_trace_pct:.2f} % | {s.unclaimed_pct:.2f} % | "
                         f"{s.false_rope_pct:.3f} % | "
                         f"{s.all_within_pct:.1f} % | {s.swaps} | {s.unmatched_markers} | {order_text} |")
    return lines


#: a trace further than this from its marker next to a gap is on the wrong point there (mm)
EDGE_OFF_MM = 50.0


def diagnosis_table(results, trackers) -> list[str]:
    """Per session and tracker: how often the trace was already wrong next to the gap (labelling, not
    gap repair), and the error over the marker-gaps where it was right on both sides."""
    lines = ["| session | tracker | marker-gaps | trace > 5 cm off just before the gap | ... just after | "
             "mean / p95 error, all | mean / p95 error, right on both sides | pattern fill on those same gaps |",
             "|---|---|---|---|---|---|---|---|"]
    for res in results:
        for m in trackers:
            recs = [r for r in res.records if r.method == m]
            if not recs:
                continue
            off_before = sum(r.edge_mm is None or not r.edge_mm[0] <= EDGE_OFF_MM for r in recs)
            off_after = sum(r.edge_mm is None or not r.edge_mm[1] <= EDGE_OFF_MM for r in recs)
            clean = [r for r in recs if r.edge_mm is not None and r.edge_mm[0] <= EDGE_OFF_MM
                     and r.edge_mm[1] <= EDGE_OFF_MM]
            n = len(recs)
            keys = {gap_key(r) for r in clean}
            donor = [r for r in res.records if r.method == "pattern" and gap_key(r) in keys]
            lines.append(f"| {res.name} | {m} | {len(recs)} | {100.0 * off_before / n:.0f} % | "
                         f"{100.0 * off_after / n:.0f} % | {cell(_summary(recs))} | "
                         f"{cell(_summary(clean))} (×{len(clean)}) | {cell(_summary(donor))} |")
    return lines


def _beats(ours: dict, other: dict) -> bool:
    """Ours loses no more gaps and has the lower mean error (or the other has nothing left to measure)."""
    if not ours["gaps"] or not other["gaps"]:
        return True
    if ours["lost_pct"] > other["lost_pct"]:
        return False
    if not math.isfinite(ours["mean_mm"]):
        return not math.isfinite(other["mean_mm"])
    return not math.isfinite(other["mean_mm"]) or ours["mean_mm"] < other["mean_mm"]


def check_targets(results, ours, methods, lengths, markers_held) -> list[tuple[str, str, list[str]]]:
    """[(target, verdict 'met' / 'MISSED' / 'not measured', [details])] for issue 4's targets."""
    out = []
    others = [m for m in methods if m != ours and "default" not in m]
    total, lost_to = 0, {}  # (session, k) -> {baseline: [gap lengths where ours lost]}
    for res in results:
        for k in markers_held:
            for n in lengths:
                mine = _summary(_select(results, ours, k, n, res.name))
                if not mine["gaps"]:
                    continue
                for m in others:
                    theirs = _summary(_select(results, m, k, n, res.name))
                    if not theirs["gaps"]:
                        continue
                    total += 1
                    if not _beats(mine, theirs):
                        lost_to.setdefault((res.name, k), {}).setdefault(m, []).append(n)
    n_fails = sum(len(v) for per in lost_to.values() for v in per.values())
    details = [f"{total - n_fails} of {total} comparisons (session x block size x gap length x baseline) won"]
    for (name, k), per in lost_to.items():
        details.append(f"{name}, {k} marker{'s' if k > 1 else ''}: beaten by "
                       + "; ".join(f"{m} at {', '.join(map(str, ns))} fr" for m, ns in per.items()))
    out.append((f"{ours} beats every baseline ({', '.join(others)}) at every gap length, every session, "
                "every block size (lower mean, no more lost)",
                "not measured" if not total else ("met" if not n_fails else "MISSED"), details))
    for k, limit in ((1, TARGET_SINGLE_MM), (3, TARGET_TRIPLE_MM)):
        details, verdicts = [], []
        for res in results:
            if abs(res.fps - TARGET_FPS) > 1e-6:
                continue
            s = _summary(_select(results, ours, k, TARGET_GAP_FRAMES, res.name))
            if not s["gaps"]:
                continue
            ok = s["lost_pct"] == 0 and math.isfinite(s["mean_mm"]) and s["mean_mm"] <= limit
            verdicts.append(ok)
            details.append(f"{res.name}: {cell(s)}" + ("" if ok else "  <- missed"))
        out.append((f"mean error ≤ {limit:g} mm, {k} marker(s) held back {TARGET_GAP_FRAMES} frames, {ours}, "
                    f"{TARGET_FPS:g} Hz sessions (no gap lost)",
                    "not measured" if not verdicts else ("met" if all(verdicts) else "MISSED"), details))
    for label, attr, limit, better in (
            (f"≥ {TARGET_RIGHT_PCT} % of observed rope samples on the right trace", "right_trace_pct",
             TARGET_RIGHT_PCT, "ge"),
            (f"false rope ≤ {TARGET_FALSE_PCT} %", "false_rope_pct", TARGET_FALSE_PCT, "le")):
        details, verdicts = [], []
        for res in results:
            s = res.labelling.get(ours)
            if s is None:
                details.append(f"{res.name}: tracker failed  <- missed")
                verdicts.append(False)
                continue
            v = getattr(s, attr)
            ok = v >= limit if better == "ge" else v <= limit
            verdicts.append(ok)
            details.append(f"{res.name}: {v:.3f} %" + ("" if ok else "  <- missed"))
        out.append((f"{label} ({ours})", "not measured" if not verdicts else ("met" if all(verdicts) else "MISSED"),
                    details))
    return out


def markdown(results, methods, lengths, markers_held, ours, command, per_case) -> str:
    """The whole report: protocol, targets, pooled and per-session tables, labelling, notes."""
    n_gaps = sum(len({gap_key(r) for r in res.records}) for res in results)
    runs = sum(res.runs for res in results)
    lines = [
        "# Accuracy benchmark: gap repair and labelling against ground truth",
        "",
        f"Made by `{command}` on {len(results)} sample session(s) "
        f"({', '.join(f'{r.name} {r.fps:g} Hz' for r in results)}): {n_gaps} held-back marker-gaps "
        f"(up to {per_case} gaps per session and case), {runs} tracker runs per tracker variant.",
        "",
        "Protocol (the thesis's Fig. 4.4): n consecutive frames of k adjacent rope markers are removed from the "
        "un-indexed session at random moments of the motion (after the idle stretch, where the marker is really "
        "seen throughout the gap); gaps sharing one tracker run are ≥ 2 s apart. Baselines fill the gap on the "
        "oracle-labelled true marker trajectory (as commercial gap filling runs on labelled data); the trackers "
        "label the session themselves and their traces are matched to true markers by majority. Error = distance "
        "to the true (noise-free) marker position at every held-back frame. A marker-gap more than 0.5 m off at "
        "any frame (or with no trace for the marker) is lost; mean / p95 are over the frames of the marker-gaps "
        "not lost.",
        "",
        "Caveat: on gaps of 24 frames or more the default offline tracker may fill by simulating the rope "
        "(a position-based chain under gravity above the floor, core/tracker/offline/rope_dynamics.py); the sample "
        "sessions' rope is simulated too (XPBD, other particle count, bending, drag and friction). A filler of "
        "the same model family as the data has an edge here that a real rope may not give it; it gets weight "
        "only where the take's own observed samples say it predicts them (the gap repair's self-validation), "
        "and no parameter of it is taken from the generator.",
        "",
        "What the sessions' own simulation can refill at all, knowing more than a capture carries (the limit "
        "behind the millimetre targets): `python -m ropemocap_addon bench ceiling` (docs/accuracy/ceiling.md).",
        "",
        "Cells: mean / 95th percentile error in mm (lost % when any); column heads give the gap length in frames "
        "and the number of marker-gaps behind each cell.",
        "",
        "![error against gap length](accuracy.png)",
        "",
        "## Targets",
        "",
    ]
    for target, verdict, details in check_targets(results, ours, methods, lengths, markers_held):
        lines.append(f"- **{verdict}**: {target}")
        lines += [f"  - {d}" for d in details]
    lines += ["", "## All sessions pooled", ""]
    for k in markers_held:
        lines += [f"### {k} marker{'s' if k > 1 else ''} held back", ""]
        lines += method_table(results, methods, lengths, k) + [""]
    lines += ["## Labelling on the untouched sessions", "",
              "From the init (idle) frame to the end; traces matched to true markers by majority. A swap is a run "
              "of more than 5 frames where a trace follows another marker (a two-trace exchange counts two).", ""]
    lines += labelling_table(results) + [""]
    trackers = [m for m in methods if any(r.edge_mm is not None for res in results for r in res.records
                                          if r.method == m)]
    if trackers:
        lines += ["## Where the trackers' gap errors come from", "",
                  "A trace more than 5 cm from its marker at the frame just before (or after) a held-back gap was "
                  "already (or is still) on the wrong point: that error is labelling, not gap repair. The last "
                  "column keeps only the marker-gaps where the trace is right on both sides (marker-gaps with no "
                  "trace at all count as off).", ""]
        lines += diagnosis_table(results, trackers) + [""]
    lines += ["## Per session", "", "![per session](accuracy_sessions.png)", ""]
    for res in results:
        for k in markers_held:
            lines += [f"### {res.name} ({res.fps:g} Hz), {k} marker{'s' if k > 1 else ''} held back", ""]
            lines += method_table(results, methods, lengths, k, res.name) + [""]
    notes = [n for res in results for n in res.notes]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


def write_gap_csv(results, path) -> None:
    """One row per marker-gap and method: where it was, its mean / max error (mm), and for the trackers
    the error at the frames just before and after the gap (mm)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["session", "method", "markers_held", "gap_frames", "first_marker", "marker", "start_frame",
                    "mean_mm", "max_mm", "lost", "before_mm", "after_mm"])
        for res in results:
            for r in res.records:
                e = r.errors_mm
                ok = e is not None and np.all(np.isfinite(e))
                edge = [f"{x:.3f}" for x in r.edge_mm] if r.edge_mm is not None else ["", ""]
                w.writerow([r.session, r.method, r.n_markers, r.length, r.first_marker, r.marker, r.start_frame,
                            f"{e.mean():.3f}" if ok else "", f"{e.max():.3f}" if ok else "", int(r.lost), *edge])


def plot(results, path, methods, lengths, markers_held, per_session: bool = False) -> None:
    """PNG of mean error (log mm) against gap length, one line per method, one panel per block size.

    Pooled over sessions (plus a row of lost %), or one row per session.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [(res.name, res.name) for res in results] if per_session else [("all sessions", None)]
    n_rows = len(rows) if per_session else 2
    fig, axes = plt.subplots(n_rows, len(markers_held), figsize=(4.2 * len(markers_held), 3.0 * n_rows + 0.6),
                             squeeze=False, sharex=True)
    styles = {"linear": ("tab:gray", ":"), "spline": ("tab:brown", ":"), "pattern": ("tab:olive", "--"),
              "causal neighbour": ("tab:green", ":"),
              "thesis online": ("tab:blue", "-."), "default online": ("tab:orange", "-"),
              "default offline": ("tab:red", "-")}
    for col, k in enumerate(markers_held):
        for row, (label, session) in enumerate(rows if per_session else rows * 2):
            ax = axes[row, col]
            lost_row = not per_session and row == 1
            for m in methods:
                sums = [_summary(_select(results, m, k, n, session)) for n in lengths]
                y = [s["lost_pct"] if lost_row else s["mean_mm"] for s in sums]
                color, ls = styles.get(m, (None, "-"))
                ax.plot(lengths, y, ls, marker="o", ms=3, color=color, label=m, lw=2 if "default" in m else 1.3)
            if lost_row:
                ax.set_ylabel("lost marker-gaps (%)")
                ax.set_ylim(-2, 102)
            else:
                ax.set_yscale("log")
                ax.set_ylabel("mean error (mm)")
                ax.set_title(f"{label}: {k} marker{'s' if k > 1 else ''} held back", fontsize=10)
            ax.grid(True, which="both", alpha=0.3)
            if row == n_rows - 1:
                ax.set_xlabel("gap length (frames)")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(methods), fontsize=9, frameon=False)
    fig.suptitle("Gap repair error as the gap size varies (thesis Fig. 4.4 protocol, with baselines)", fontsize=11)
    legend_h = 0.45 / fig.get_figheight()  # inches -> figure fraction, so the legend never covers a panel
    fig.tight_layout(rect=(0, legend_h, 1, 1 - 0.5 / fig.get_figheight()))
    fig.savefig(path, dpi=80 if per_session else 110)  # the per-session grid is tall: keep the file small
    plt.close(fig)

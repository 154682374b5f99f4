"""`bench generalise`: its scores on hand-made tiny takes, its arguments, and one tiny run through the CLI."""

import numpy as np
import pytest

from ropemocap_addon.core.bench import generalise
from ropemocap_addon.core.bench.generalise_scores import (
    TakeScores,
    pooled,
    score_take,
    spline_oracle,
    worst_decile,
)
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.errors import CommandError
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

# A tiny take in metres: 6 frames, rope markers 0 and 1 (moving along x, 10 cm apart) and one body
# marker 1 m away. Every frame writes three points in this order: rope 0, rope 1, body 0.
F = 6
ROPE_TRUE = np.stack([np.stack([np.arange(F) * 0.01, np.zeros(F), np.zeros(F)], 1),
                      np.stack([np.arange(F) * 0.01 + 0.1, np.zeros(F), np.zeros(F)], 1)], axis=1)  # (F, 2, 3)
BODY = np.array([0.0, 1.0, 0.0])
POINTS = np.concatenate([[ROPE_TRUE[f, 0], ROPE_TRUE[f, 1], BODY] for f in range(F)])  # (3F, 3)
KIND = np.tile([0, 0, 1], F).astype(np.int8)
MARKER = np.tile([0, 1, 0], F).astype(np.int32)
SEEN = np.ones((F, 2), dtype=bool)


def _result(point_of):
    """A TrackResult whose trace r takes the point index point_of[f][r] (-1: invented at the true position)."""
    pidx = np.array(point_of, dtype=np.int64)  # (F, T)
    n_traces = pidx.shape[1]
    rope = np.where((pidx >= 0)[..., None], POINTS[np.maximum(pidx, 0)], ROPE_TRUE[:, :n_traces]).astype(np.float32)
    point_trace = np.full(len(POINTS), -1, np.int32)
    for f in range(F):
        for r in range(n_traces):
            if pidx[f, r] >= 0:
                point_trace[pidx[f, r]] = r
    return TrackResult(frame_numbers=np.arange(F), rope=rope,
                       rope_status=np.where(pidx >= 0, OBSERVED, INVENTED).astype(np.uint8), rope_point_index=pidx,
                       point_trace=point_trace, point_track=np.where(point_trace >= 0, -2, -1).astype(np.int32),
                       rest_spacing=np.array([0.1]), init_frame=0)


def _score(result, first=0):
    return score_take(result, ROPE_TRUE, SEEN, KIND, MARKER, first, metres_per_unit=1.0)


PERFECT = [[3 * f, 3 * f + 1] for f in range(F)]


def test_a_perfect_result_scores_full_identity_and_coverage():
    s = _score(_result(PERFECT))
    assert (s.id_acc, s.false_rope, s.cover5, s.cubic_cover5, s.lost) == (1.0, 0.0, 1.0, 1.0, 0)
    assert s.observed == 2 * F and s.pairs == 2 * F


def test_a_trace_swapped_onto_a_body_marker_lowers_id_acc_and_raises_false_rope():
    swapped = [row[:] for row in PERFECT]
    for f in (4, 5):
        swapped[f][1] = 3 * f + 2  # trace 1 rides the body marker, 1 m off marker 1
    s = _score(_result(swapped))
    assert s.id_acc == pytest.approx(10 / 12) and s.false_rope == pytest.approx(2 / 12)
    assert s.cover5 == pytest.approx(10 / 12) and s.lost == 0


def test_a_trace_swapped_onto_the_other_rope_marker_is_wrong_identity_but_not_false_rope():
    crossed = [row[:] for row in PERFECT]
    crossed[5] = [3 * 5 + 1, 3 * 5]  # the two traces exchange their points in the last frame
    s = _score(_result(crossed))
    assert s.id_acc == pytest.approx(10 / 12) and s.false_rope == 0.0
    assert s.cover5 == pytest.approx(10 / 12)


def test_a_dropped_marker_counts_as_lost_and_uncovered():
    s = _score(_result([[3 * f] for f in range(F)]))  # one trace, on marker 0 only
    assert s.lost == 1 and s.markers == 2
    assert s.id_acc == 1.0 and s.cover5 == pytest.approx(0.5)


def test_a_failed_tracker_covers_nothing_and_loses_every_marker():
    s = _score(None)
    assert (s.id_acc, s.cover5, s.lost) == (0.0, 0.0, 2)
    assert s.cubic_cover5 == 1.0


def test_invented_samples_count_for_coverage_not_identity():
    gapped = [row[:] for row in PERFECT]
    gapped[2][0] = gapped[3][0] = -1  # trace 0 invents marker 0's true position at frames 2-3
    s = _score(_result(gapped))
    assert s.observed == 10 and s.id_acc == 1.0 and s.cover5 == 1.0


def test_scoring_from_the_init_frame_skips_earlier_frames():
    late = [row[:] for row in PERFECT]
    late[0] = [3 * 0 + 2, 3 * 0 + 1]  # wrong at frame 0 only
    assert _score(_result(late), first=1).id_acc == 1.0
    assert _score(_result(late), first=0).id_acc < 1.0


def test_the_spline_oracle_fills_a_hidden_stretch_and_holds_at_the_ends():
    t = np.arange(20, dtype=np.float64)
    truth = np.stack([t * 0.01, 0.002 * t**2, np.zeros(20)], axis=1)[:, None, :]  # (20, 1, 3) a parabola
    seen = np.ones((20, 1), dtype=bool)
    seen[8:14] = False
    seen[:2] = seen[-1:] = False
    est = spline_oracle(truth, seen)
    assert np.allclose(est[2:19], truth[2:19])  # a cubic spline is exact on a parabola
    assert np.allclose(est[:2, 0], truth[2, 0]) and np.allclose(est[19, 0], truth[18, 0])
    assert np.isnan(spline_oracle(truth, np.zeros((20, 1), bool))).all()


def test_pooling_sums_counts_and_the_worst_decile_is_the_worst_tenth():
    a = TakeScores(observed=10, right=10, false=0, pairs=10, covered=10, oracle_covered=10, markers=2, lost=0)
    b = TakeScores(observed=30, right=15, false=3, pairs=30, covered=0, oracle_covered=30, markers=2, lost=2)
    total = pooled([a, b])
    assert total.id_acc == pytest.approx(25 / 40) and total.lost == 2 and total.cover5 == pytest.approx(10 / 40)
    values = list(np.linspace(0.0, 1.0, 20))
    assert worst_decile(values) == pytest.approx(np.mean(values[:2]))
    assert worst_decile(values, higher_is_worse=True) == pytest.approx(np.mean(values[-2:]))
    assert worst_decile([0.3]) == 0.3 and np.isnan(worst_decile([]))


def test_seeds_and_tracker_arguments_parse_as_documented():
    assert generalise.parse_seeds("0-3") == [0, 1, 2, 3]
    assert generalise.parse_seeds("5,7-8,5") == [5, 7, 8]
    for bad in ("3-1", "x", "-2"):
        with pytest.raises(CommandError):
            generalise.parse_seeds(bad)
    kwargs, label = generalise.tracker_kwargs(["--online", "--method", "thesis"])
    assert kwargs["online"] and kwargs["method"] == "thesis" and label == "thesis online"
    assert generalise.tracker_kwargs([])[1] == "default offline"
    with pytest.raises(CommandError):
        generalise.tracker_kwargs(["--select-auto"])


def test_bench_generalise_runs_two_seeds_through_the_cli_and_prints_one_table(tmp_path, capsys):
    out_csv = tmp_path / "g.csv"
    assert main(["bench", "generalise", "--seeds", "0-1", "--jobs", "1", "--gaps-per-case", "1",
                 "--csv", str(out_csv), "--json", str(tmp_path / "g.json")]) == 0
    text = capsys.readouterr().out
    for row in ("| id_acc |", "| false rope |", "| cover5 |", "| cubic_cover5", "| markers lost |",
                "gap 1 x 30 fr", "gap 1 x 60 fr", "gap 3 x 30 fr", ": linear |", ": spline |", ": pattern |",
                ": default offline |", "wall time"):
        assert row in text, row
    assert text.count("| metric | pooled | worst decile |") == 1
    lines = out_csv.read_text().splitlines()
    assert lines[0].startswith("seed,kind,fps,markers,id_acc,false_rope,cover5,lost") and len(lines) == 3
    assert [line.split(",")[0] for line in lines[1:]] == ["0", "1"]


def test_the_gap_rows_split_where_the_trace_is_right_at_both_edges_from_the_rest():
    """A gap whose trace is within 20 mm of the marker the frame before and after is a filling question; one
    where it is not (or no trace) a labelling one: the table gives each its own row, with pattern fill on the
    same gaps beside it."""
    from ropemocap_addon.core.bench.accuracy import GapRecord

    def rec(method, marker, error_mm, edge=None, lost=False):
        return GapRecord(session="seed 3", method=method, n_markers=1, length=30, marker=marker, first_marker=marker,
                         start_frame=100 + marker, errors_mm=None if lost else np.full(30, error_mm), lost=lost,
                         edge_mm=edge)

    records = [rec("default offline", 0, 5.0, (1.0, 2.0)), rec("pattern", 0, 8.0),
               rec("default offline", 1, 7.0, (3.0, 19.0)), rec("pattern", 1, 10.0),
               rec("default offline", 2, 300.0, (2.0, 140.0)), rec("pattern", 2, 30.0),
               rec("default offline", 3, 0.0, None, lost=True), rec("pattern", 3, 50.0)]
    result = generalise.SeedResult(seed=3, kind="swing", fps=120.0, units="mm", markers=4, frames=400,
                                   scores=None, records=records)
    right, wrong = generalise.edge_rows([result], "default offline", 1, 30)
    assert "right at both edges (×2)" in right and "| 6.0 / " in right and "pattern there: 9.0 / " in right
    assert "wrong at an edge, or no trace (×2)" in wrong and "| 300.0 / " in wrong and "(50 % lost)" in wrong
    assert "pattern there: 40.0 / " in wrong

"""bench generalise --auto-detect: its rows are made from what auto-detect picked (generalise.auto_rows), and
the default table is unchanged without it."""

from ropemocap_addon.core.bench import generalise
from ropemocap_addon.core.bench.generalise_scores import TakeScores


def _result(seed, auto, covered_true=90, covered_auto=80):
    true = TakeScores(observed=100, right=100, false=0, pairs=100, covered=covered_true, oracle_covered=95,
                      markers=10, lost=0)
    if auto is not None and auto.get("refused") is None:
        auto = {**auto, "scores": {**true.__dict__, "covered": covered_auto}}
    return generalise.SeedResult(seed=seed, kind="swing", fps=120.0, units="m", markers=10, frames=100,
                                 scores=true, auto=auto)


def test_auto_rows_count_refusals_precision_recall_and_cover5_loss():
    results = [
        _result(0, {"refused": None, "frame": 5, "picked": 10, "right": 10, "seen": 10}, covered_auto=90),
        _result(1, {"refused": None, "frame": 7, "picked": 10, "right": 8, "seen": 9}, covered_auto=70),
        _result(2, {"refused": "automatic detection found no rope", "frame": None, "picked": 0, "right": 0,
                    "seen": 0, "scores": None}),
    ]
    rows = dict(line.split(" | ")[:2] for line in generalise.auto_rows(results))
    assert rows["| auto-detect: a selection given (not refused)"] == "2 of 3 takes"
    assert rows["| auto-detect: precision (rope markers / picked)"] == "90.00 %"  # 18 of 20
    assert rows["| auto-detect: recall (of rope markers seen at its frame)"] == "94.74 %"  # 18 of 19
    assert rows["| auto-detect: precision ≥ 99 % and recall ≥ 95 %"] == "1 of 3 takes"
    # cover5 from the auto selection: 90, 70 and a refusal's 0 of 100 pairs each
    assert rows["| auto-detect: cover5 tracking from its selection (refused: 0)"] == "53.33 %"
    # lost against the true selection's 90 %: 0, 20 and 90 points; within 1 point on one take
    assert rows["| auto-detect: cover5 lost against the true selection (points)"].startswith("36.67 mean, within 1 "
                                                                                            "point on 1 of 3")


def test_table_has_no_auto_rows_without_auto_detect():
    results = [_result(0, None), _result(1, None)]
    lines = generalise.table(results, "default offline")
    assert not any("auto-detect" in line for line in lines)
    with_auto = generalise.table(results[:1] + [_result(2, {"refused": None, "frame": 1, "picked": 3, "right": 3,
                                                            "seen": 3})], "default offline")
    assert with_auto[:len(lines)] == lines and sum("auto-detect" in line for line in with_auto) == 6

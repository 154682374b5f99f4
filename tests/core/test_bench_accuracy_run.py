"""The accuracy benchmark end to end: a stand-in tracker with a known error, and `bench accuracy --quick`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropemocap_addon.core import cli
from ropemocap_addon.core.bench import accuracy, report
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

SAMPLE = accuracy.SAMPLE_DIR / "vicon_hybrid.csv"
needs_sample = pytest.mark.skipif(not (SAMPLE.exists() and accuracy.truth_path(SAMPLE).exists()),
                                  reason="sample session vicon_hybrid not generated")

OFFSET_MM = np.array([0.0, 7.0, 0.0])
_ORIGINAL = {}


def _original_index():
    """(frame index, float32 xyz bytes) -> point index in the untouched sample session."""
    if not _ORIGINAL:
        session, _ = accuracy.load_sample(SAMPLE)
        for i, (f, p) in enumerate(zip(session.point_frame_index, session.points, strict=True)):
            _ORIGINAL[(int(f), p.tobytes())] = i
    return _ORIGINAL


def _offset_tracker(session, truth, kwargs):
    """A tracker that puts every rope point on its marker's trace (found through the truth of the
    untouched sample: each point is looked up by frame and exact coordinates) and reports the true
    positions 7 mm off, observed or not; traces in reverse rope order, as a real tracker may."""
    n_rope = truth.rope.shape[1]
    frame_of = session.point_frame_index
    original = _original_index()
    idx_in_sample = np.array([original[(int(f), p.tobytes())] for f, p in zip(frame_of, session.points,
                                                                                strict=True)])
    kind, marker = truth.point_kind[idx_in_sample], truth.point_marker[idx_in_sample]
    is_rope = kind == 0
    trace_of_marker = np.arange(n_rope)[::-1]
    point_trace = np.where(is_rope, trace_of_marker[np.where(is_rope, marker, 0)], -1).astype(np.int32)
    pidx = np.full((session.n_frames, n_rope), -1, np.int64)
    idx = np.flatnonzero(is_rope)
    pidx[frame_of[idx], point_trace[idx]] = idx
    rope = (truth.rope[:, ::-1] + OFFSET_MM).astype(np.float32)
    return TrackResult(frame_numbers=session.frame_numbers.copy(), rope=rope,
                       rope_status=np.where(pidx >= 0, OBSERVED, INVENTED).astype(np.uint8),
                       rope_point_index=pidx, point_trace=point_trace,
                       point_track=np.where(is_rope, -2, -1).astype(np.int32),
                       rest_spacing=np.zeros(n_rope - 1), init_frame=int(truth.idle_frame))


@needs_sample
def test_a_tracker_7_mm_off_scores_7_mm_on_every_gap(monkeypatch):
    monkeypatch.setattr(accuracy, "track_on_truth", _offset_tracker)
    session, truth = accuracy.load_sample(SAMPLE)
    res = accuracy.run_session("vicon_hybrid", session, truth, lengths=(10, 40), markers_held=(1, 3), per_case=2,
                               log=lambda s: None)
    assert res.runs >= 1
    for m in accuracy.TRACKERS:
        recs = [r for r in res.records if r.method == m]
        assert len(recs) == 2 * (1 + 3) * 2  # per_case gaps of each case, one record per held-back marker
        np.testing.assert_allclose(np.concatenate([r.errors_mm for r in recs]), 7.0, atol=1e-3)
        assert not any(r.lost for r in recs)
        np.testing.assert_allclose([r.edge_mm for r in recs], 7.0, atol=1e-3)  # right on both sides
        s = res.labelling[m]
        assert s.right_trace_pct > 99.9 and s.false_rope_pct == 0.0 and s.swaps == 0
        assert s.all_within_pct == 100.0
        assert s.trace_marker == tuple(range(truth.rope.shape[1]))[::-1]
    # the baselines filled the very same gaps
    keys = {m: sorted(report.gap_key(r) for r in res.records if r.method == m) for m in accuracy.METHODS}
    assert len(set(keys["linear"])) == len(keys["linear"])  # every marker-gap once
    assert all(k == keys["linear"] for k in keys.values())
    assert all(r.edge_mm is None for r in res.records if r.method in accuracy.BASELINES)


@needs_sample
@pytest.mark.slow
def test_quick_benchmark_runs_end_to_end_and_writes_the_table_and_plot(tmp_path, capsys):
    out = tmp_path / "acc"
    assert cli.main(["bench", "accuracy", str(SAMPLE), "--quick", "--csv", "--out", str(out)]) == 0
    text = (out / "accuracy.md").read_text()
    for method in accuracy.METHODS:
        assert f"| {method} |" in text
    assert "## Targets" in text and "vicon_hybrid" in text
    for png in ("accuracy.png", "accuracy_sessions.png"):
        assert Path(out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (out / "accuracy_gaps.csv").read_text().splitlines()
    assert rows[0].startswith("session,method,markers_held,gap_frames")
    assert len(rows) > 1 + len(accuracy.METHODS)
    assert "| default offline |" in capsys.readouterr().out  # the table is printed too


def test_a_session_without_truth_is_a_clear_error(tmp_path, capsys):
    lonely = tmp_path / "take.csv"
    lonely.write_text("not a capture\n")
    assert cli.main(["bench", "accuracy", str(lonely), "--out", str(tmp_path / "o")]) != 0
    err = capsys.readouterr().err
    assert "take.truth.npz" in err and "Traceback" not in err

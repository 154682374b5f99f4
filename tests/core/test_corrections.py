"""core.corrections: absolute, idempotent fixes applied to a tracked take; their JSON; `track --corrections`."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from ropemocap_addon.core import corrections as cx
from ropemocap_addon.core import formats
from ropemocap_addon.core.bench.kinematic_take import make_take
from ropemocap_addon.core.cli import main
from ropemocap_addon.core.commands.track import read_track_outputs
from ropemocap_addon.core.tracker import INVENTED, OBSERVED, RopeSelection, track


def _tracked(fragment_ids=True):
    session, truth = make_take(seconds=2.0, seed=4, fragment_ids=fragment_ids)
    if fragment_ids:
        sel = RopeSelection(kind="ids", names=truth.rope_names_at_idle)
    else:
        k0 = session.frame_index(truth.idle_frame)
        lo, hi = session.offsets[k0], session.offsets[k0 + 1]
        rope_here = lo + np.flatnonzero(truth.point_kind[lo:hi] == 0)
        sel = RopeSelection(kind="points", point_indices=rope_here)
    return session, truth, track(session, sel, truth.idle_frame)


@pytest.fixture(scope="module")
def tracked():
    return _tracked(True)


@pytest.fixture(scope="module")
def tracked_no_ids():
    return _tracked(False)


def swapped(result, a, b, k):
    """`result` with traces a and b exchanged from frame index k on (what a tracker's swap looks like)."""
    out = replace(result, rope=result.rope.copy(), rope_status=result.rope_status.copy(),
                  rope_point_index=result.rope_point_index.copy(), point_trace=result.point_trace.copy())
    for arr in (out.rope, out.rope_status, out.rope_point_index):
        arr[k:, [a, b]] = arr[k:, [b, a]]
    for src, dst in ((a, b), (b, a)):
        p = result.rope_point_index[k:, src]
        out.point_trace[p[p >= 0]] = dst
    return out


def swap_frame(result, a, b):
    """A frame index after the init frame where traces a and b are both observed."""
    both = (result.rope_status[:, a] == OBSERVED) & (result.rope_status[:, b] == OBSERVED)
    ks = np.flatnonzero(both)
    return int(ks[len(ks) // 2])


def marker_of(truth, result):
    """(F, R) the true marker of each observed sample (-1 invented)."""
    p = result.rope_point_index
    return np.where(p >= 0, truth.point_marker[np.maximum(p, 0)], -1)


@pytest.mark.parametrize("fixture", ["tracked", "tracked_no_ids"])
def test_swap_statements_restore_a_swapped_result(fixture, request):
    session, truth, result = request.getfixturevalue(fixture)
    a, b = 3, 4
    k = swap_frame(result, a, b)
    bad = swapped(result, a, b, k)
    assert (marker_of(truth, bad)[k:, a] != marker_of(truth, result)[k:, a]).any()
    end = len(result.frame_numbers) - 1
    fixes = cx.swap(session, bad, a, b, k, end)
    assert all(isinstance(c, cx.Assign) for c in fixes)
    if session.fragment_ids is None:
        assert all(c.xyz is not None and c.frame_from == c.frame_to for c in fixes)
    fixed = cx.apply(session, bad, fixes)
    np.testing.assert_array_equal(fixed.rope_point_index[k:], result.rope_point_index[k:])
    np.testing.assert_array_equal(fixed.point_trace, result.point_trace)
    obs = fixed.rope_status == OBSERVED
    np.testing.assert_array_equal(fixed.rope[obs], result.rope[obs])
    # the input is never changed
    assert (bad.rope_point_index[k:, a] == result.rope_point_index[k:, b]).all()


def test_statements_are_absolute_and_idempotent(tracked):
    session, _truth, result = tracked
    a, b = 3, 4
    k = swap_frame(result, a, b)
    fixes = cx.swap(session, swapped(result, a, b, k), a, b, k, len(result.frame_numbers) - 1)
    # a re-track that got it right already: the same statements change no label
    again = cx.apply(session, result, fixes)
    np.testing.assert_array_equal(again.rope_point_index, result.rope_point_index)
    np.testing.assert_array_equal(again.point_trace, result.point_trace)
    np.testing.assert_array_equal(again.point_track, result.point_track)
    twice = cx.apply(session, again, fixes)
    np.testing.assert_array_equal(twice.rope_point_index, again.rope_point_index)


def test_swap_within_a_run_only_when_both_seen(tracked):
    session, _truth, result = tracked
    a, b = 3, 4
    k = swap_frame(result, a, b)
    end = cx.both_observed_run_end(result, a, b, k)
    assert end >= k
    both = (result.rope_status[k:end + 1, [a, b]] == OBSERVED).all()
    assert both and (end == len(result.frame_numbers) - 1
                     or not (result.rope_status[end + 1, [a, b]] == OBSERVED).all())
    ks = np.flatnonzero(result.rope_status[:, a] == INVENTED)
    if len(ks):
        assert cx.both_observed_run_end(result, a, b, int(ks[0])) == int(ks[0]) - 1


def test_not_observed_repairs_the_gap_and_sends_the_point_to_noise(tracked):
    session, truth, result = tracked
    j = 5
    ks = np.flatnonzero(result.rope_status[:, j] == OBSERVED)
    k0 = int(ks[len(ks) // 2])
    lo, hi = k0, k0 + 5
    assert (result.rope_status[lo:hi + 1, j] == OBSERVED).all()
    gone = result.rope_point_index[lo:hi + 1, j].copy()
    c = cx.NotObserved(j, int(session.frame_numbers[lo]), int(session.frame_numbers[hi]))
    fixed = cx.apply(session, result, [c])
    assert (fixed.rope_status[lo:hi + 1, j] == INVENTED).all()
    assert (fixed.point_trace[gone] == -1).all() and (fixed.point_track[gone] == -1).all()
    err = np.linalg.norm(fixed.rope[lo:hi + 1, j] - truth.rope[lo:hi + 1, j], axis=1)
    assert err.max() < 15.0  # mm: repaired from both sides, not left where the removed point was
    # other traces are untouched
    others = [i for i in range(result.n_traces) if i != j]
    np.testing.assert_array_equal(fixed.rope[:, others], result.rope[:, others])


def test_unassign_gives_the_fragment_to_the_character_and_assign_takes_it_back(tracked):
    session, _truth, result = tracked
    j = 2
    k = int(np.flatnonzero(result.rope_status[:, j] == OBSERVED)[-10])
    p = int(result.rope_point_index[k, j])
    frame, fragment, _xyz = cx.point_identity(session, p)
    off = cx.apply(session, result, [cx.Unassign(frame, frame, fragment)])
    assert off.point_trace[p] == -1 and off.point_track[p] >= 0
    assert off.point_track[p] > result.point_track.max()  # a trajectory of its own, numbered after the tracker's
    assert off.rope_status[k, j] == INVENTED
    back = cx.apply(session, off, [cx.Assign(j, frame, frame, fragment)])
    assert back.rope_point_index[k, j] == p and back.point_trace[p] == j and back.point_track[p] == -2


def test_assign_takes_the_point_from_the_trace_that_had_it(tracked):
    session, _truth, result = tracked
    k = swap_frame(result, 1, 2)
    p = int(result.rope_point_index[k, 2])
    frame, fragment, _ = cx.point_identity(session, p)
    fixed = cx.apply(session, result, [cx.Assign(1, frame, frame, fragment)])
    assert fixed.rope_point_index[k, 1] == p and fixed.rope_status[k, 2] == INVENTED
    old = int(result.rope_point_index[k, 1])
    assert fixed.point_trace[old] == -1 and fixed.point_track[old] >= 0  # trace 1's old point: character


def test_json_round_trip(tracked, tmp_path):
    session, _truth, result = tracked
    fixes = [cx.Assign(2, 10, 40, "Unlabeled 7"), cx.Assign(0, 12, 12, None, (1.25, -3.5, 1500.0)),
             cx.Unassign(50, 60, "Unlabeled 9"), cx.NotObserved(4, 70, 75)]
    path = tmp_path / "fixes.json"
    cx.save(path, fixes, traces=result.n_traces, take="take")
    assert cx.load(path) == fixes
    got, facts = cx.loads(path.read_text())
    assert got == fixes and facts == {"traces": result.n_traces, "take": "take"}


@pytest.mark.parametrize(("text", "says"), [
    ("{", "invalid JSON at line 1"),
    ('{"format": "something else"}', "not a corrections file"),
    ('{"format": "ropemocap-corrections", "version": 9, "corrections": []}', "version 9"),
    ('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "merge"}]}',
     "correction 1: unknown op 'merge'"),
    ('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "not_observed", "trace": 1, '
     '"from": 9, "to": 3}]}', "'to' (3) is before 'from' (9)"),
    ('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "assign", "trace": 1, '
     '"from": 3, "to": 4}]}', "either 'fragment'"),
    ('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "assign", "trace": "x", '
     '"from": 3, "to": 4, "fragment": "a"}]}', "'trace' must be a whole number"),
    ('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "unassign", '
     '"from": 3, "to": 4, "xyz": [1, 2, 3]}]}', "'from' and 'to' must be equal"),
])
def test_bad_files_are_refused_with_the_file_and_what_to_do(tmp_path, text, says):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(cx.CorrectionError) as exc:
        cx.load(path)
    assert str(path) in str(exc.value) and says in str(exc.value)


def test_statements_that_do_not_fit_the_take_are_refused(tracked):
    session, _truth, result = tracked
    first, last = int(session.frame_numbers[0]), int(session.frame_numbers[-1])
    for c, says in ((cx.Assign(99, first, first, session.fragment_names[0]), "tracked with 14 traces"),
                    (cx.NotObserved(1, last + 10, last + 20), "no frame of the take"),
                    (cx.Assign(1, first, last, "No Such Marker"), "no fragment named 'No Such Marker'"),
                    (cx.Assign(1, first, first, None, (1e6, 1e6, 1e6)), "no point of frame")):
        with pytest.raises(cx.CorrectionError, match=says):
            cx.apply(session, result, [c], source="fixes.json")


def test_track_command_applies_a_corrections_file(tmp_path):
    session, truth = make_take(seconds=2.0, seed=4)
    path = tmp_path / "take.csv"
    formats.write(session, path)
    session = formats.read(path)
    args = ["--init-frame", str(truth.idle_frame), "--select-ids", *truth.rope_names_at_idle]
    assert main(["track", str(path), "--out", str(tmp_path / "plain"), *args]) == 0
    plain = read_track_outputs(tmp_path / "plain", session)
    j = 6
    k = int(np.flatnonzero(plain.rope_status[:, j] == OBSERVED)[40])
    c = cx.NotObserved(j, int(session.frame_numbers[k]), int(session.frame_numbers[k + 3]))
    fixes = tmp_path / "fixes.json"
    cx.save(fixes, [c], traces=plain.n_traces)
    assert main(["track", str(path), "--out", str(tmp_path / "fixed"), *args, "--corrections", str(fixes)]) == 0
    fixed = read_track_outputs(tmp_path / "fixed", session)
    assert (fixed.rope_status[k:k + 4, j] == INVENTED).all()
    expected = cx.apply(session, plain, [c])
    np.testing.assert_array_equal(fixed.rope_status, expected.rope_status)
    np.testing.assert_array_equal(fixed.point_trace, expected.point_trace)
    report = json.loads((tmp_path / "fixed" / "report.json").read_text())
    assert "corrections: 1 applied" in report["notes"]


def test_track_command_refuses_a_bad_corrections_file_in_one_line(tmp_path, capsys):
    session, truth = make_take(seconds=1.0, seed=4)
    path = tmp_path / "take.csv"
    formats.write(session, path)
    bad = tmp_path / "fixes.json"
    bad.write_text("[1, 2]")
    rc = main(["track", str(path), "--out", str(tmp_path / "o"), "--init-frame", str(truth.idle_frame),
               "--select-ids", *truth.rope_names_at_idle, "--corrections", str(bad)])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and "\n" not in err and str(bad) in err and "not a corrections file" in err
    assert not (tmp_path / "o").exists()


def test_retrack_from_a_frame_keeps_the_earlier_frames_and_the_trace_order(tracked):
    session, truth, result = tracked
    all_seen = np.flatnonzero((result.rope_status == OBSERVED).all(axis=1))
    k = int(all_seen[all_seen > session.frame_index(truth.idle_frame) + 40][0])
    again = cx.retrack_from(session, result, k)
    np.testing.assert_array_equal(again.rope_point_index[:k], result.rope_point_index[:k])
    np.testing.assert_array_equal(again.rope[:k], result.rope[:k])
    np.testing.assert_array_equal(again.rope_point_index[k], result.rope_point_index[k])
    # the new frames follow the same markers (the true marker of each trace agrees with the first run's)
    before, after = marker_of(truth, result)[k:], marker_of(truth, again)[k:]
    both = (before >= 0) & (after >= 0)
    assert np.mean(before[both] == after[both]) > 0.99
    o = session.offsets[k]
    rope_pts = np.flatnonzero(again.point_trace[o:] >= 0) + o
    assert (again.point_track[rope_pts] == -2).all()
    k_unseen = np.flatnonzero(~(result.rope_status == OBSERVED).all(axis=1))
    if len(k_unseen):
        with pytest.raises(cx.CorrectionError, match="go to a frame where all are seen"):
            cx.retrack_from(session, result, int(k_unseen[0]))


def test_retrack_starts_from_the_corrected_traces(tracked):
    session, truth, result = tracked
    a, b = 3, 4
    k = swap_frame(result, a, b)
    bad = swapped(result, a, b, k - 5)  # the tracker's swap, five frames before the re-track frame
    fixes = cx.swap(session, bad, a, b, k - 5, len(result.frame_numbers) - 1)
    fixed = cx.apply(session, bad, fixes)
    all_seen = np.flatnonzero((fixed.rope_status == OBSERVED).all(axis=1))
    k = int(all_seen[all_seen >= k][0])
    again = cx.retrack_from(session, bad, k, start=fixed)
    np.testing.assert_array_equal(again.rope_point_index[:k], bad.rope_point_index[:k])  # the base's frames
    before, after = marker_of(truth, result)[k:], marker_of(truth, again)[k:]
    both = (before >= 0) & (after >= 0)
    assert np.mean(before[both] == after[both]) > 0.99  # from k on, the traces follow the corrected markers

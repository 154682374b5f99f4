"""The correction operators on a take with a known rope (tests/blender/rope_scene.py): a swap made in the
stored result is fixed by swap_traces at the swap frame (and undone by undo), a fragment taken off the rope
and given back, samples declared not observed and repaired, re-tracking from a frame, and the corrections'
round trips through save/reload and through `track --corrections` on the command line."""

from __future__ import annotations

import importlib.util
from dataclasses import replace

import numpy as np
import pytest
from rope_scene import GAP, N_FRAMES, N_ROPE
from tracked_scene import to_blender, track_rope_scene

from ropemocap_addon.core import corrections as cx
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import result_store, session_store, tags

SWAP = (2, 3, 90)  # traces 2 and 3 (0-based) swapped from file frame 90 on (scene frame 91)


@pytest.fixture
def tracked(clean_scene):
    take, session, rope = track_rope_scene(clean_scene)
    return clean_scene, take, session, rope


def traces(take):
    return sorted((ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take),
                  key=lambda ob: ob["ropemocap_trace"])


def positions(scene, take, file_frames):
    """(len(frames), R, 3) the trace empties' evaluated positions at those file frames."""
    out = []
    for k in file_frames:
        scene.frame_set(k + 1)
        out.append([ob.matrix_world.translation[:] for ob in traces(take)])
    return np.array(out)


def make_swap(take, session):
    """The stored tracker result with traces a and b exchanged from frame k on, shown in the scene."""
    a, b, k = SWAP
    raw = result_store.load_result(take, session)
    rope, status, pidx = raw.rope.copy(), raw.rope_status.copy(), raw.rope_point_index.copy()
    for arr in (rope, status, pidx):
        arr[k:, [a, b]] = arr[k:, [b, a]]
    result_store.save_result(take, replace(raw, rope=rope, rope_status=status, rope_point_index=pidx))
    assert bpy.ops.ropemocap.clear_corrections() == {"FINISHED"}  # rebuilds from the stored result


FRAMES = [60, 90, 100, 130, 149, 150, 170, 199]


def test_swap_traces_at_the_swap_frame_restores_the_truth_and_undo_restores_the_swap(tracked):
    scene, take, session, rope = tracked
    a, b, k = SWAP
    truth = to_blender(rope)[FRAMES]
    assert positions(scene, take, FRAMES) == pytest.approx(truth, abs=1e-5)
    make_swap(take, session)
    bad = positions(scene, take, FRAMES)
    after = [i for i, f in enumerate(FRAMES) if f >= k]
    assert bad[after][:, [a, b]] == pytest.approx(truth[after][:, [b, a]], abs=1e-5)
    scene.frame_set(k + 1)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob in (traces(take)[a], traces(take)[b]))
    bpy.ops.ed.undo_push(message="before swap")
    assert bpy.ops.ropemocap.swap_traces('EXEC_DEFAULT', True) == {"FINISHED"}
    assert positions(scene, take, FRAMES) == pytest.approx(truth, abs=1e-5)
    fixes = result_store.load_corrections(take)
    assert len(fixes) >= 2 and all(isinstance(c, cx.Assign) for c in fixes)
    # frames 90-149 are one run of fragments, 150-199 another (the rope's fragment ids change at 150)
    assert {(c.trace, c.frame_from, c.frame_to) for c in fixes} >= {(a, 90, 149), (b, 90, 149)}
    bpy.ops.ed.undo()
    take = bpy.context.scene.ropemocap.take
    assert result_store.load_corrections(take) == []
    assert positions(bpy.context.scene, take, FRAMES) == pytest.approx(bad, abs=1e-5)


def test_swap_by_trace_numbers_to_a_given_frame(tracked):
    scene, take, session, rope = tracked
    a, b, k = SWAP
    make_swap(take, session)
    scene.frame_set(k + 1)
    assert bpy.ops.ropemocap.swap_traces(trace_a=a + 1, trace_b=b + 1, frame_end=150) == {"FINISHED"}
    got = positions(scene, take, [100, 149, 170])
    truth = to_blender(rope)[[100, 149, 170]]
    assert got[:2] == pytest.approx(truth[:2], abs=1e-5)
    assert got[2][[a, b]] == pytest.approx(truth[2][[b, a]], abs=1e-5)  # past the given last frame: still swapped


def test_swap_refusals_change_nothing(tracked):
    scene, take, _session, _rope = tracked
    scene.frame_set(121)  # trace 5 is occluded at file frames 120-125
    with pytest.raises(RuntimeError, match="no real marker"):
        bpy.ops.ropemocap.swap_traces(trace_a=GAP[0] + 1, trace_b=1)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(False)
    with pytest.raises(RuntimeError, match="0 rope trace empties selected"):
        bpy.ops.ropemocap.swap_traces()
    with pytest.raises(RuntimeError, match="trace 12 does not exist"):
        bpy.ops.ropemocap.swap_traces(trace_a=12, trace_b=1)
    assert result_store.load_corrections(take) == []


def test_delete_samples_repairs_the_gap(tracked):
    scene, take, session, rope = tracked
    j = 4
    assert bpy.ops.ropemocap.delete_samples(trace=j + 1, frame_start=71, frame_end=76) == {"FINISHED"}
    result, raw, fixes = result_store.corrected(take, session)
    assert fixes == [cx.NotObserved(j, 70, 75)]
    assert (result.rope_status[70:76, j] == INVENTED).all() and (raw.rope_status[70:76, j] == OBSERVED).all()
    got = positions(scene, take, [72])[0, j]
    assert np.linalg.norm(got - to_blender(rope)[72, j]) < 0.01  # repaired from both sides, within 1 cm
    ob = traces(take)[j]
    scene.frame_set(73)
    assert ob["ropemocap_invented"] == 1
    assert scene.ropemocap.results[j].longest_gap == 6


def test_a_fragment_off_the_rope_and_back(tracked):
    scene, take, session, rope = tracked
    j = 6
    name = f"Unlabeled {1000 + j}"
    scene.frame_set(101)
    assert bpy.ops.ropemocap.assign_fragment(action="UNASSIGN", fragment=name) == {"FINISHED"}
    result, _raw, _fixes = result_store.corrected(take, session)
    assert (result.rope_status[100:150, j] == INVENTED).all() and (result.rope_status[150:, j] == OBSERVED).all()
    chars = [ob for ob in bpy.data.objects if tags.role_of(ob) == "character_marker" and tags.take_of(ob) == take]
    # the two walkers, the still floor point and the fragment let go
    assert len(chars) == scene.ropemocap.character_count == 4
    # back onto the trace, chosen as the active object, the marker chosen as its character empty
    new = max(chars, key=lambda ob: ob["ropemocap_trajectory"])
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob in (new, traces(take)[j]))
    bpy.context.view_layer.objects.active = traces(take)[j]
    assert bpy.ops.ropemocap.assign_fragment(action="ASSIGN") == {"FINISHED"}
    result, _raw, _fixes = result_store.corrected(take, session)
    assert (result.rope_status[:, j] == OBSERVED).all()
    assert positions(scene, take, [120])[0] == pytest.approx(to_blender(rope)[120], abs=0.02)


def test_retrack_from_frame_keeps_the_corrections(tracked):
    scene, take, session, rope = tracked
    bpy.ops.ropemocap.delete_samples(trace=2, frame_start=31, frame_end=33)
    scene.frame_set(101)
    assert bpy.ops.ropemocap.retrack_from_frame() == {"FINISHED"}
    result, raw, fixes = result_store.corrected(take, session)
    assert fixes == [cx.NotObserved(1, 30, 32)] and (result.rope_status[30:33, 1] == INVENTED).all()
    assert (raw.rope_status[30:33, 1] == OBSERVED).all()  # the stored tracker result holds no correction
    assert positions(scene, take, [60, 110, 170]) == pytest.approx(to_blender(rope)[[60, 110, 170]], abs=1e-5)
    scene.frame_set(122)  # trace 6 is not seen here: nothing to start from
    with pytest.raises(RuntimeError, match="go to a frame where all are seen"):
        bpy.ops.ropemocap.retrack_from_frame()


def test_corrections_survive_save_reload_and_a_new_track(tracked, tmp_path):
    scene, take, session, _rope = tracked
    bpy.ops.ropemocap.delete_samples(trace=3, frame_start=41, frame_end=45)
    before = positions(scene, take, [42, 43])
    path = tmp_path / "fixed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    take = scene.ropemocap.take
    assert result_store.load_corrections(take) == [cx.NotObserved(2, 40, 44)]
    assert positions(scene, take, [42, 43]) == pytest.approx(before, abs=1e-6)
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}  # a re-track keeps and applies them
    result, _raw, _fixes = result_store.corrected(take, session_store.load(take)[0])
    assert (result.rope_status[40:45, 2] == INVENTED).all()


def test_exported_corrections_give_the_same_rope_on_the_command_line(tracked, tmp_path):
    from ropemocap_addon.core import formats
    from ropemocap_addon.core.cli import main
    from ropemocap_addon.core.commands.track import read_track_outputs

    scene, take, session, _rope = tracked
    bpy.ops.ropemocap.delete_samples(trace=3, frame_start=41, frame_end=45)
    scene.frame_set(101)
    bpy.ops.ropemocap.assign_fragment(action="UNASSIGN", fragment="Unlabeled 1006")
    fixes = tmp_path / "fixes.json"
    assert bpy.ops.ropemocap.export_corrections(filepath=str(fixes)) == {"FINISHED"}
    capture = tmp_path / "take.csv"
    formats.write(session, capture)
    names = [f"Unlabeled {1000 + j}" for j in range(N_ROPE)]
    assert main(["track", str(capture), "--out", str(tmp_path / "out"), "--init-frame", "10",
                 "--select-ids", *names, "--corrections", str(fixes)]) == 0
    cli = read_track_outputs(tmp_path / "out", formats.read(capture))
    blender, _raw, _fixes = result_store.corrected(take, session)
    np.testing.assert_array_equal(cli.rope_status, blender.rope_status)
    assert (cli.rope_status[40:45, 2] == INVENTED).all() and (cli.rope_status[100:150, 6] == INVENTED).all()
    # and read back into Blender (after clearing): the same corrections
    assert bpy.ops.ropemocap.clear_corrections() == {"FINISHED"}
    assert bpy.ops.ropemocap.import_corrections(filepath=str(fixes)) == {"FINISHED"}
    assert result_store.load_corrections(take) == cx.load(fixes)


def test_a_bad_corrections_file_is_refused(tracked, tmp_path):
    _scene, take, _session, _rope = tracked
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "ropemocap-corrections", "version": 1, "corrections": [{"op": "assign", '
                   '"trace": 1, "from": 5, "to": 9, "fragment": "Nobody"}]}')
    with pytest.raises(RuntimeError, match="no fragment named 'Nobody'"):
        bpy.ops.ropemocap.import_corrections(filepath=str(bad))
    assert result_store.load_corrections(take) == []


def test_gap_view_spans_and_worst_gaps(tracked):
    from ropemocap_addon.blender import gap_view

    scene, take, _session, _rope = tracked
    bpy.ops.ropemocap.delete_samples(trace=2, frame_start=51, frame_end=53)
    spans = {ob["ropemocap_trace"]: gap_view.spans_of(ob).tolist() for ob in traces(take)}
    assert spans[GAP[0]] == [[1, 121, 0], [121, 127, 1], [127, N_FRAMES + 1, 0]]
    assert spans[1] == [[1, 51, 0], [51, 54, 2], [54, N_FRAMES + 1, 0]]  # corrected
    assert spans[0] == [[1, N_FRAMES + 1, 0]]
    worst = gap_view.worst_gaps(take)
    assert worst[0] == (traces(take)[GAP[0]].name, 121, 6)
    rects = gap_view.bar_rectangles(traces(take), lambda f: f * 2.0, 10.0, 4.0, 1.0)
    assert set(rects) == {0, 1, 2} and len(rects[1]) == 6 and len(rects[2]) == 6
    assert rects[2][:, 0].min() == 102.0 and rects[2][:, 0].max() == 108.0  # frames 51-53 -> x 102..108
    assert rects[2][:, 1].min() == 15.0  # trace 1's bar: 10 + 1 * (4 + 1)
    assert gap_view.bar_geometry(600, 8) == (18.0, 4.0, 1.0)
    bottom, bar, gap = gap_view.bar_geometry(80, 8)  # a low region: thinner bars under its top 36 px
    assert bottom == 18.0 and 2.0 <= bar < 4.0 and bottom + 8 * (bar + gap) <= 80 - 36
    assert gap_view.bar_geometry(38, 8) is None  # the default Timeline's height: no room, nothing drawn
    assert bpy.ops.ropemocap.go_to_gap(frame=121, trace=worst[0][0]) == {"FINISHED"}
    assert scene.frame_current == 121 and bpy.context.view_layer.objects.active == traces(take)[GAP[0]]


def test_operators_are_undoable_and_in_the_object_menu():
    from ropemocap_addon.blender import correction_ops

    ops = [c for c in correction_ops.classes if issubclass(c, bpy.types.Operator)]
    assert len(ops) == 7
    for cls in ops:
        assert cls.bl_idname.startswith("ropemocap.") and cls.__doc__
        assert "REGISTER" in cls.bl_options
        if cls is not correction_ops.ROPEMOCAP_OT_export_corrections:  # writes a file, changes no data
            assert "UNDO" in cls.bl_options, cls.__name__
    assert correction_ops.menu_func in bpy.types.VIEW3D_MT_object._dyn_ui_initialize()


def test_corrections_that_no_longer_fit_are_kept_and_can_be_cleared(tracked):
    scene, take, session, _rope = tracked
    result_store.save_corrections(take, [cx.NotObserved(20, 10, 12)])  # a trace this run does not have
    with pytest.raises(RuntimeError, match="tracked with 8 traces.*Clear Corrections forgets them"):
        bpy.ops.ropemocap.delete_samples(trace=1)
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}  # built without them, a warning, and they are kept
    assert result_store.load_corrections(take) == [cx.NotObserved(20, 10, 12)]
    assert bpy.ops.ropemocap.clear_corrections() == {"FINISHED"}
    assert result_store.load_corrections(take) == []
    assert bpy.ops.ropemocap.delete_samples(trace=1) == {"FINISHED"}


SAMPLE = __import__("pathlib").Path(__file__).resolve().parents[2] / "sample_sessions" / "jump_rope.csv"


@pytest.mark.slow
@pytest.mark.skipif(not SAMPLE.exists(), reason="sample_sessions/jump_rope.csv not generated yet")
def test_a_swap_on_the_jump_rope_sample_is_fixed_against_its_ground_truth(clean_scene):
    """The sample's truth says which rope marker every point is: after a swap of two traces made in the stored
    result, Swap Traces at the swap frame gives each trace its true marker again, on every frame; undo brings
    the swap back."""
    from ropemocap_addon.core.synth import Truth

    truth = Truth.load(SAMPLE.with_suffix(".truth.npz"))
    assert bpy.ops.ropemocap.import_session(filepath=str(SAMPLE)) == {"FINISHED"}
    take = clean_scene.ropemocap.take
    first = int(truth.frame_numbers[0])
    clean_scene.frame_set(1 + truth.idle_frame - first)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in set(truth.rope_names_at_idle))
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    session = session_store.load(take)[0]

    def true_markers(result):
        p = result.rope_point_index
        return np.where(p >= 0, truth.point_marker[np.maximum(p, 0)], -1)

    def right(result):
        """Share of observed samples on their trace's true marker (trace j's marker: the one it has at idle)."""
        m = true_markers(result)
        own = m[truth.idle_index]
        seen = m >= 0
        return float(np.mean(m[seen] == np.broadcast_to(own, m.shape)[seen]))

    tracked = result_store.load_result(take, session)
    assert right(tracked) > 0.99
    a, b = 6, 7
    both = (tracked.rope_status[:, a] == OBSERVED) & (tracked.rope_status[:, b] == OBSERVED)
    k = int(np.flatnonzero(both[truth.idle_index + 240:])[0]) + truth.idle_index + 240
    make = replace(tracked, rope=tracked.rope.copy(), rope_status=tracked.rope_status.copy(),
                   rope_point_index=tracked.rope_point_index.copy())
    for arr in (make.rope, make.rope_status, make.rope_point_index):
        arr[k:, [a, b]] = arr[k:, [b, a]]
    result_store.save_result(take, make)
    assert bpy.ops.ropemocap.clear_corrections() == {"FINISHED"}
    assert right(result_store.corrected(take, session)[0]) < right(tracked) - 0.05
    clean_scene.frame_set(1 + int(session.frame_numbers[k]) - first)
    bpy.ops.ed.undo_push(message="before swap")
    assert bpy.ops.ropemocap.swap_traces('EXEC_DEFAULT', True, trace_a=a + 1, trace_b=b + 1) == {"FINISHED"}
    fixed = result_store.corrected(bpy.context.scene.ropemocap.take, session)[0]
    end = cx.both_observed_run_end(make, a, b, k)
    np.testing.assert_array_equal(true_markers(fixed)[k:end + 1, [a, b]], true_markers(tracked)[k:end + 1, [a, b]])
    assert (true_markers(fixed)[k:end + 1, a] == true_markers(tracked)[truth.idle_index, a]).mean() > 0.99
    bpy.ops.ed.undo()
    take = bpy.context.scene.ropemocap.take
    assert result_store.load_corrections(take) == []
    assert right(result_store.corrected(take, session)[0]) < right(tracked) - 0.05

"""The whole flow in a headless scene: import, set the rope markers, Track Rope, results, undo, save/reload.

The capture (tests/blender/rope_scene.py) has a known rope: the rope's hooked knots
(and so the curve through them) must equal the true marker positions on observed frames
(converted by hand: mm, Y-up -> (x, -z, y) / 1000 m), and the invented marks must be exactly
where rope marker 5 is occluded (file frames 120-125 = scene frames 121-126).
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from evaluated import evaluated_vertices, hooked_knots, nearest_distance
from rope_scene import GAP, N_FRAMES, N_ROPE, make_session

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys, import_session, session_store, tags, track_ops

INIT_SCENE_FRAME = 11
GAP_SCENE_FRAMES = [k + 1 for k in GAP[1]]


def mm_y_up_to_blender(p):
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1) * 0.001


@pytest.fixture
def scene_with_take(clean_scene):
    session, rope, names = make_session()
    take = import_session.build_take(bpy.context, session, "Rope Scene")
    clean_scene.frame_set(INIT_SCENE_FRAME)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in names)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    return clean_scene, take, session, rope


def rope_traces(take):
    return sorted((ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take),
                  key=lambda ob: ob["ropemocap_trace"])


def rope_curve(take):
    (curve,) = [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_curve" and tags.take_of(ob) == take]
    return curve


def test_track_builds_rope_on_the_true_positions(scene_with_take):
    scene, take, _session, rope = scene_with_take
    scene.ropemocap.rope_radius = 0.0  # a line: the evaluated tube's vertices are the curve points
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    traces = rope_traces(take)
    assert len(traces) == N_ROPE
    curve = rope_curve(take)
    truth = mm_y_up_to_blender(rope)
    for k in (0, 10, 80, 119, 122, 160, N_FRAMES - 1):
        scene.frame_set(k + 1)
        pts = hooked_knots(curve)[1:-1]  # [end A, traces, end B]
        assert nearest_distance(evaluated_vertices(curve), pts).max() < 1e-3  # the tube passes through them
        if k in GAP[1]:
            observed = [j for j in range(N_ROPE) if j != GAP[0]]
            assert pts[observed] == pytest.approx(truth[k, observed], abs=1e-5)
            assert np.linalg.norm(pts[GAP[0]] - truth[k, GAP[0]]) < 0.02  # invented: close, not exact
        else:
            assert pts == pytest.approx(truth[k], abs=1e-5)
        for j, ob in enumerate(traces):
            assert ob["ropemocap_invented"] == int(j == GAP[0] and k in GAP[1]), (k, j)
    props = scene.ropemocap
    assert len(props.results) == N_ROPE
    assert props.results[GAP[0]].invented_percent == pytest.approx(100.0 * len(GAP[1]) / N_FRAMES)
    assert props.results[GAP[0]].longest_gap == len(GAP[1])
    assert sum(r.invented_percent for r in props.results) == pytest.approx(100.0 * len(GAP[1]) / N_FRAMES)
    assert props.longest_gap == len(GAP[1])
    # the two walkers and the still floor point are not rope: character empties
    chars = [ob for ob in bpy.data.objects if tags.role_of(ob) == "character_marker"]
    assert len(chars) == props.character_count >= 2
    assert all(ob.name.startswith("Rope Scene Character ") for ob in chars)


def test_marks_match_the_trackers_status(scene_with_take):
    scene, take, session, _rope = scene_with_take
    from ropemocap_addon.core.tracker import track

    job = track_ops.prepare(bpy.context)
    direct = track(session, job.selection, job.init_frame_number, job.params)
    bpy.ops.ropemocap.track_rope()
    for j, ob in enumerate(rope_traces(take)):
        f, v = anim_keys.read_keys(anim_keys.find_fcurve(ob, '["ropemocap_invented"]'))
        marks = np.zeros(N_FRAMES, dtype=int)
        for a, b, val in zip(f, np.r_[f[1:], N_FRAMES + 1], v, strict=True):
            marks[int(a) - 1:int(b) - 1] = int(val)
        assert marks.tolist() == (direct.rope_status[:, j] == 1).astype(int).tolist(), j


def test_jump_to_gap_and_select_invented(scene_with_take):
    scene, take, _session, _rope = scene_with_take
    bpy.ops.ropemocap.track_rope()
    scene.frame_set(1)
    assert bpy.ops.ropemocap.jump_to_gap() == {"FINISHED"}
    assert scene.frame_current == GAP_SCENE_FRAMES[0]
    assert bpy.ops.ropemocap.jump_to_gap() == {"CANCELLED"}  # no later gap
    assert bpy.ops.ropemocap.jump_to_gap(previous=True) == {"CANCELLED"}
    bpy.ops.ropemocap.select_invented()
    traces = rope_traces(take)
    fc = anim_keys.find_fcurve(traces[GAP[0]], "location", 0)
    sel = np.zeros(len(fc.keyframe_points), dtype=bool)
    fc.keyframe_points.foreach_get("select_control_point", sel)
    frames, _ = anim_keys.read_keys(fc)
    assert frames[sel].astype(int).tolist() == GAP_SCENE_FRAMES
    assert traces[GAP[0]].select_get() and not traces[0].select_get()


def test_auto_detect_then_track(scene_with_take):
    scene, take, _session, _rope = scene_with_take
    scene.frame_set(INIT_SCENE_FRAME)
    scene.ropemocap.rope_markers.clear()
    assert bpy.ops.ropemocap.auto_detect_rope() == {"FINISHED"}
    # the detector's find is shown as the picked markers, selected, in order along the rope
    assert [m.name for m in scene.ropemocap.rope_markers] == [f"Unlabeled {1000 + j}" for j in range(N_ROPE)]
    assert sorted(ob.get("ropemocap_fragment") for ob in bpy.context.selected_objects) == \
        [f"Unlabeled {1000 + j}" for j in range(N_ROPE)]
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    assert len(rope_traces(take)) == N_ROPE


def test_rerun_replaces_only_its_objects_and_keeps_user_objects(scene_with_take):
    scene, take, _session, _rope = scene_with_take
    user = bpy.data.objects.new("User Prop", None)
    scene.collection.objects.link(user)
    bpy.ops.ropemocap.track_rope()
    names = sorted(ob.name for ob in bpy.data.objects)
    scene.ropemocap.rope_length = 2.0
    bpy.ops.ropemocap.track_rope()
    assert sorted(ob.name for ob in bpy.data.objects) == names
    assert rope_curve(take)["ropemocap_rope_length"] == pytest.approx(2.0)
    assert "User Prop" in bpy.data.objects and len(take.objects) == len(set(take.objects))


def test_errors_leave_the_scene_unchanged(scene_with_take):
    scene, _take, _session, _rope = scene_with_take
    scene.ropemocap.rope_markers.clear()
    before = sorted(ob.name for ob in bpy.data.objects)
    with pytest.raises(RuntimeError, match="at least 3"):
        bpy.ops.ropemocap.track_rope()
    scene.ropemocap.selection_mode = "AUTO"
    scene.ropemocap.init_frame = 9999
    with pytest.raises(RuntimeError, match="not a frame of the take"):
        bpy.ops.ropemocap.track_rope()
    assert sorted(ob.name for ob in bpy.data.objects) == before


def test_auto_detect_refusal_is_an_error_and_changes_nothing(clean_scene):
    from ropemocap_addon.core.session import Session

    # two points a frame: no rope to find; the detector refuses and says why
    session = Session.from_frames([np.array([[0.0, 1.0, 0.0], [0.5, 1.0, 0.0]])] * 40, fps=120.0,
                                  names=[["a", "b"]] * 40, units="m", up_axis="Y")
    import_session.build_take(bpy.context, session, "Two Points")
    clean_scene.frame_set(5)
    with pytest.raises(RuntimeError, match="automatic detection"):
        bpy.ops.ropemocap.auto_detect_rope()
    assert len(clean_scene.ropemocap.rope_markers) == 0 and clean_scene.ropemocap.selection_mode == "SELECTED"


def test_cancel_changes_nothing(scene_with_take):
    scene, take, _session, _rope = scene_with_take
    job = track_ops.prepare(bpy.context)
    job.cancel = True  # as Esc does in the modal run: the next progress() call returns False
    job.run()
    assert job.cancelled and job.result is None
    assert rope_traces(take) == []


def test_undo_after_track_restores_the_scene(scene_with_take):
    scene, take, _session, _rope = scene_with_take
    before = sorted(ob.name for ob in bpy.data.objects)
    bpy.ops.ed.undo_push(message="before Track Rope")
    # ('EXEC_DEFAULT', True): run with an undo push, as Blender does after an operator from the UI
    # (a plain bpy.ops call from a script pushes no undo step of its own).
    assert bpy.ops.ropemocap.track_rope('EXEC_DEFAULT', True) == {"FINISHED"}
    assert sorted(ob.name for ob in bpy.data.objects) != before  # rope and character in, raw markers out
    bpy.ops.ed.undo()
    assert sorted(ob.name for ob in bpy.data.objects) == before
    assert len(bpy.context.scene.ropemocap.results) == 0


def _snapshot():
    """Everything the add-on made, as plain values: objects, their keys, the scene settings."""
    out = {}
    for ob in bpy.data.objects:
        keys = {}
        for fc in anim_keys.fcurves_of(ob):
            f, v = anim_keys.read_keys(fc)
            keys[(fc.data_path, fc.array_index)] = (f.tolist(), v.tolist())
        out[ob.name] = (tags.role_of(ob), getattr(tags.take_of(ob), "name", None), keys,
                        [m.object.name for m in ob.modifiers if m.type == 'HOOK'])
    props = bpy.context.scene.ropemocap
    out["props"] = (props.take.name, [m.name for m in props.rope_markers], props.init_frame,
                    [(r.name, round(r.invented_percent, 6), r.longest_gap) for r in props.results])
    return out


def test_save_reload_keeps_everything(scene_with_take, tmp_path):
    scene, take, session, _rope = scene_with_take
    bpy.ops.ropemocap.track_rope()
    snap = _snapshot()
    path = tmp_path / "tracked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert _snapshot() == snap
    stored, options = session_store.load(bpy.context.scene.ropemocap.take)
    assert np.array_equal(stored.points, session.points) and np.array_equal(stored.offsets, session.offsets)
    assert np.array_equal(stored.fragment_ids, session.fragment_ids)
    assert stored.fragment_names == session.fragment_names and stored.fps == session.fps
    assert options["units"] == "mm" and options["up_axis"] == "Y"
    # and the reloaded take can be tracked again without the source file
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}


SAMPLE = __import__("pathlib").Path(__file__).resolve().parents[2] / "sample_sessions" / "jump_rope.csv"


@pytest.mark.slow
@pytest.mark.skipif(not SAMPLE.exists(), reason="sample_sessions/jump_rope.csv not generated yet")
def test_sample_session_end_to_end_against_ground_truth(clean_scene):
    """jump_rope: pick the truth's rope fragments at its idle frame, track, and compare with the true rope."""
    from ropemocap_addon.core.synth import Truth

    truth = Truth.load(SAMPLE.with_suffix(".truth.npz"))
    assert bpy.ops.ropemocap.import_session(filepath=str(SAMPLE)) == {"FINISHED"}
    take = clean_scene.ropemocap.take
    first = int(truth.frame_numbers[0])
    clean_scene.frame_set(1 + truth.idle_frame - first)
    wanted = set(truth.rope_names_at_idle)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in wanted)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    # the order drawn along the rope is the truth's rope order; which end is first is decided by
    # height, and a jump rope's two held ends can be level within a millimetre: either direction
    stored = [m.name for m in clean_scene.ropemocap.rope_markers]
    assert stored in (list(truth.rope_names_at_idle), list(truth.rope_names_at_idle)[::-1])
    clean_scene.ropemocap.rope_radius = 0.0
    from ropemocap_addon.core.tracker import track

    job = track_ops.prepare(bpy.context)
    direct = track(job.session, job.selection, job.init_frame_number, job.params)
    assert job.init_frame_number == truth.idle_frame
    # ... and the tracker's traces run along the same chain (it picks the first end from the init
    # window's average height, so on level ends it may start from the other one)
    k0 = job.session.frame_index(truth.idle_frame)
    lo, hi = job.session.offsets[k0], job.session.offsets[k0 + 1]
    here = {job.session.fragment_names[i]: job.session.points[lo + n] for n, i in
            enumerate(job.session.fragment_ids[lo:hi])}
    chain_mm = np.array([here[n] for n in stored])
    gap = min(np.abs(direct.rope[k0] - chain_mm).max(), np.abs(direct.rope[k0] - chain_mm[::-1]).max())
    assert gap < 5.0  # mm
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    # after tracking, the list is in the tracker's trace order: trace j starts on marker j
    listed = [m.name for m in clean_scene.ropemocap.rope_markers]
    assert listed in (stored, stored[::-1])
    assert direct.rope[k0] == pytest.approx(np.array([here[n] for n in listed]), abs=5.0)
    curve, traces = rope_curve(take), rope_traces(take)
    assert len(traces) == direct.n_traces == len(truth.rope_names_at_idle)
    expected = mm_y_up_to_blender(direct.rope)  # the file is in mm, Y up (sample_sessions/README.md)
    for k in range(0, truth.n_frames, 97):
        clean_scene.frame_set(1 + int(truth.frame_numbers[k]) - first)
        assert hooked_knots(curve)[1:-1] == pytest.approx(expected[k], abs=1e-5), k
        assert [ob["ropemocap_invented"] for ob in traces] == (direct.rope_status[k] == 1).astype(int).tolist()
    # at the idle frame every trace is on its true rope marker (within the capture noise, ~1 mm)
    clean_scene.frame_set(1 + truth.idle_frame - first)
    truth_at_idle = mm_y_up_to_blender(truth.rope[truth.idle_index])
    assert hooked_knots(curve)[1:-1] == pytest.approx(truth_at_idle, abs=0.005)


def test_after_tracking_the_raw_take_is_hidden_and_a_stage_frames_it(scene_with_take):
    """The raw empties would draw every marker a second time over the traces and the character set, and
    weigh as much again: Track Rope removes them, Show Raw Markers builds them again from the stored session."""
    scene, take, _session, rope = scene_with_take

    def raw():
        return {ob["ropemocap_lane"]: (ob.name, tuple(round(v, 6) for v in ob.matrix_world.translation),
                                       ob.hide_viewport)
                for ob in take.objects if tags.role_of(ob) == "marker"}

    scene.frame_set(70)
    before = raw()
    assert before
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    assert raw() == {} and not any(tags.role_of(a) == "marker" for a in bpy.data.actions)
    assert all(ob.visible_get() for ob in rope_traces(take) if not ob.hide_viewport)
    assert bpy.ops.ropemocap.show_raw_markers(show=True) == {"FINISHED"}  # the panel's toggle
    scene.frame_set(70)
    assert raw() == before  # the same empties, in the same slots, at the same places
    assert bpy.ops.ropemocap.show_raw_markers(show=False) == {"FINISHED"} and raw() == {}
    # a camera and a light framing the take, the camera the scene's
    stage = {ob.type: ob for ob in bpy.data.objects if tags.role_of(ob) == "stage" and tags.take_of(ob) == take}
    assert set(stage) == {"CAMERA", "LIGHT"} and scene.camera == stage["CAMERA"]
    from bpy_extras.object_utils import world_to_camera_view

    scene.frame_set(60)
    for point in mm_y_up_to_blender(rope[59]):  # the rope is inside the picture
        x, y, _z = world_to_camera_view(scene, stage["CAMERA"], __import__("mathutils").Vector(point))
        assert 0.0 < x < 1.0 and 0.0 < y < 1.0


def test_a_long_takes_rope_traces_are_baked_and_select_invented_gives_their_keys_back(scene_with_take, monkeypatch):
    """Above empties.BAKE_ABOVE_FRAMES frames (here lowered to this take's length) the traces hold baked
    samples, not keys (a ten-minute take's keys and their evaluated copy are 440 MB): the rope is where
    it was, and Select Invented Frames turns the traces it selects on back into keys, LINEAR, selected
    on the invented frames."""
    from ropemocap_addon.blender import empties

    scene, take, _session, _rope = scene_with_take
    bpy.ops.ropemocap.track_rope()
    keyed = [anim_keys.read_keys(anim_keys.find_fcurve(ob, "location", 1)) for ob in rope_traces(take)]
    monkeypatch.setattr(empties, "BAKE_ABOVE_FRAMES", N_FRAMES - 1)
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    traces = rope_traces(take)
    for ob, (frames, values) in zip(traces, keyed, strict=True):
        fc = anim_keys.find_fcurve(ob, "location", 1)
        assert len(fc.keyframe_points) == 0 and len(fc.sampled_points) == len(frames)
        baked_frames, baked_values = anim_keys.read_keys(fc)
        np.testing.assert_array_equal(baked_frames, frames)
        np.testing.assert_allclose(baked_values, values, atol=1e-6)
    assert bpy.ops.ropemocap.select_invented() == {"FINISHED"}
    fc = anim_keys.find_fcurve(traces[GAP[0]], "location", 0)
    assert len(fc.keyframe_points) == N_FRAMES and len(fc.sampled_points) == 0
    assert {k.interpolation for k in fc.keyframe_points} == {"LINEAR"}
    sel = np.zeros(len(fc.keyframe_points), dtype=bool)
    fc.keyframe_points.foreach_get("select_control_point", sel)
    frames, _ = anim_keys.read_keys(fc)
    assert frames[sel].astype(int).tolist() == GAP_SCENE_FRAMES
    scene.frame_set(GAP_SCENE_FRAMES[0])  # the keys play what the keys before baking played
    i = int(np.flatnonzero(keyed[GAP[0]][0] == GAP_SCENE_FRAMES[0])[0])
    assert traces[GAP[0]].location[1] == pytest.approx(float(keyed[GAP[0]][1][i]), abs=1e-6)

"""blender.build_rope / build_character from a hand-made TrackResult whose answer is known.

The rope: 4 traces, 12 frames, positions in cm Y-up written down here; trace 2 invented
on frames 3-5 and trace 0 on frame 10. The curve's evaluated points must sit on the
traces (converted by hand: (x, y, z) cm -> (x, -z, y) / 100 m), every frame.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from evaluated import evaluated_vertices

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys, build_character, build_rope, import_session, tags

F, R = 12, 4
OPTIONS = {"units": "cm", "up_axis": "Y", "scale": 0.01, "start_frame": 1}


def cm_y_up_to_blender(p):
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1) * 0.01


def hand_result(n_points=0, point_track=None):
    k = np.arange(F, dtype=np.float64)[:, None]
    j = np.arange(R, dtype=np.float64)[None, :]
    rope = np.stack([10.0 * j + k, 150.0 - 20.0 * j + 0 * k, 3.0 * k * j], axis=2)  # (F, R, 3) cm
    status = np.full((F, R), OBSERVED, dtype=np.uint8)
    status[3:6, 2] = INVENTED
    status[10, 0] = INVENTED
    return TrackResult(frame_numbers=np.arange(100, 100 + F), rope=rope.astype(np.float32), rope_status=status,
                       rope_point_index=np.where(status == INVENTED, -1, 0).astype(np.int64),
                       point_trace=np.full(n_points, -1, np.int32),
                       point_track=np.asarray(point_track if point_track is not None else [], np.int32),
                       rest_spacing=np.full(R - 1, 22.36), init_frame=100)


def new_take(name="Take"):
    take = bpy.data.collections.new(name)
    tags.tag(take, "take")
    bpy.context.scene.collection.children.link(take)
    return take


def rope_objects(take):
    traces = sorted((ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take),
                    key=lambda ob: ob["ropemocap_trace"])
    curve = [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_curve" and tags.take_of(ob) == take]
    return traces, curve


def test_rope_curve_follows_the_traces_and_marks_invented(clean_scene):
    take = new_take()
    result = hand_result()
    coll = build_rope.build(bpy.context, take, result, OPTIONS, radius=0.0)
    assert coll.name == "Take Rope"
    traces, curves = rope_objects(take)
    assert [ob.name for ob in traces] == [f"Take Rope {j:02d}" for j in range(1, R + 1)]
    assert len(curves) == 1 and len(curves[0].modifiers) == R
    curve = curves[0]
    # no per-frame curve keys: the curve object and its data are not animated
    assert curve.animation_data is None and curve.data.animation_data is None
    expected = cm_y_up_to_blender(result.rope)  # (F, R, 3)
    for k in (0, 4, 7, 11):
        clean_scene.frame_set(1 + k)
        assert evaluated_vertices(curve) == pytest.approx(expected[k], abs=1e-5)
        for j, ob in enumerate(traces):
            invented = result.rope_status[k, j] == INVENTED
            assert ob["ropemocap_invented"] == int(invented), (k, j)
            colour = build_rope.INVENTED_COLOUR if invented else build_rope.OBSERVED_COLOUR
            assert tuple(ob.color) == pytest.approx(colour, abs=1e-6)
    # status keys only at the transitions
    f, v = anim_keys.read_keys(anim_keys.find_fcurve(traces[2], '["ropemocap_invented"]'))
    assert f.tolist() == [1, 4, 7] and v.tolist() == [0, 1, 0]


def test_rope_bevel_and_smooth_options(clean_scene):
    take = new_take()
    build_rope.build(bpy.context, take, hand_result(), OPTIONS, radius=0.01, resolution=6, smooth=True)
    _traces, (curve,) = rope_objects(take)
    assert curve.data.bevel_depth == pytest.approx(0.01)
    assert curve.data.splines[0].type == 'NURBS' and curve.data.splines[0].resolution_u == 6
    clean_scene.frame_set(1)
    pts = evaluated_vertices(curve)
    ends = cm_y_up_to_blender(hand_result().rope[0, [0, -1]])
    # a tube of radius 1 cm around the rope: every vertex within the rope's box grown by the radius
    lo, hi = cm_y_up_to_blender(hand_result().rope[0]).min(0), cm_y_up_to_blender(hand_result().rope[0]).max(0)
    assert np.all(pts >= lo - 0.0101) and np.all(pts <= hi + 0.0101)
    assert len(pts) > 4 * 6  # a tube, not a line
    assert np.linalg.norm(ends[0] - ends[1]) > 0


def test_character_empties_named_and_hidden_where_absent(clean_scene):
    # 3 frames x 3 points: trajectory 0 on frames 0 and 2, trajectory 1 on frame 1, one noise point, one rope point
    frames = [np.array([[0, 0, 0], [1, 1, 1], [9, 9, 9]]), np.array([[5, 5, 5], [2, 2, 2]]),
              np.array([[0, 10, 0]])]
    session = Session.from_frames(frames, frame_numbers=[100, 101, 102], fps=120.0, units="cm", up_axis="Y")
    track = [0, -1, -2, 1, -2, 0]
    result = hand_result(n_points=session.n_points, point_track=track)
    take = new_take()
    coll, n, noise = build_character.build(bpy.context, take, session, result, OPTIONS)
    assert (coll.name, n, noise) == ("Take Character", 2, 1)
    obs = {ob["ropemocap_trajectory"]: ob for ob in coll.objects}
    assert obs[0].name == "Take Character 001" and obs[1].name == "Take Character 002"
    expected = {0: {0: [0, 0, 0], 2: [0, 10, 0]}, 1: {1: [5, 5, 5]}}
    for k in range(3):
        clean_scene.frame_set(1 + k)
        for c, ob in obs.items():
            assert ob.hide_viewport == (k not in expected[c])
            if k in expected[c]:
                assert tuple(ob.location) == pytest.approx(tuple(cm_y_up_to_blender(expected[c][k])), abs=1e-6)


def test_rerun_replaces_only_own_objects(clean_scene):
    take, other = new_take("Take"), new_take("Other")
    user = bpy.data.objects.new("My Camera Target", None)
    clean_scene.collection.objects.link(user)
    user["ropemocap_role"] = "rope_trace"  # same role string, but no take pointer: still the user's
    build_rope.build(bpy.context, other, hand_result(), OPTIONS)
    build_rope.build(bpy.context, take, hand_result(), OPTIONS)
    first = {ob.name for ob in rope_objects(take)[0]}
    build_rope.build(bpy.context, take, hand_result(), OPTIONS)
    traces, curves = rope_objects(take)
    assert {ob.name for ob in traces} == first  # replaced, not duplicated as ".001"
    assert len(curves) == 1
    assert len(rope_objects(other)[0]) == R and len(rope_objects(other)[1]) == 1
    assert "My Camera Target" in bpy.data.objects
    assert [c.name for c in bpy.data.collections if tags.role_of(c) == "rope"].count("Take Rope") == 1


def test_to_blender_matches_hand_conversion():
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, 0.25]])
    assert import_session.to_blender(p, OPTIONS) == pytest.approx(cm_y_up_to_blender(p))

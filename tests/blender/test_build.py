"""blender.build_rope / build_character from hand-made TrackResults whose answer is known.

The rope: 4 traces, 12 frames, positions in cm Y-up written down here; trace 2 invented
on frames 3-5 and trace 0 on frame 10. The rope's hooked knots must sit on the traces
(converted by hand: (x, y, z) cm -> (x, -z, y) / 100 m), every frame, and the tube drawn
through them must be the curve core.rope_curve computes. A rope lying on a circle shows
the shape: smooth (small turns per centimetre), its length kept.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from evaluated import evaluated_vertices, hooked_knots, nearest_distance

from ropemocap_addon.core.session import Session
from ropemocap_addon.core.tracker.api import INVENTED, OBSERVED, TrackResult

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys, build_character, build_rope, import_session, palette, rope_ends, tags
    from ropemocap_addon.core import rope_curve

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


def circle_result(n_frames=3, n_traces=8, radius=0.3, spacing=0.2):
    """Markers `spacing` apart on a circle (metres, Z up, at z = 1 m), drifting along x by 5 cm a frame."""
    angle = np.arange(n_traces) * spacing / radius
    rope = np.zeros((n_frames, n_traces, 3), np.float32)
    rope[..., 0] = radius * np.cos(angle) + 0.05 * np.arange(n_frames)[:, None]
    rope[..., 1] = radius * np.sin(angle)
    rope[..., 2] = 1.0
    status = np.full((n_frames, n_traces), OBSERVED, dtype=np.uint8)
    return TrackResult(frame_numbers=np.arange(n_frames), rope=rope, rope_status=status,
                       rope_point_index=np.zeros((n_frames, n_traces), np.int64), point_trace=np.zeros(0, np.int32),
                       point_track=np.zeros(0, np.int32), rest_spacing=np.full(n_traces - 1, spacing), init_frame=0)


METRES = {"units": "m", "up_axis": "Z", "scale": 1.0, "start_frame": 1}


def centre_line(scene, rope, frame):
    """The rope tube's evaluated points at `frame` with no thickness (Radius 0: every ring is one point)."""
    scene.ropemocap.rope_radius = 0.0
    scene.frame_set(frame)
    return evaluated_vertices(rope)


def test_rope_follows_the_traces_and_marks_invented(clean_scene):
    take = new_take()
    result = hand_result()
    coll = build_rope.build(bpy.context, take, result, OPTIONS, radius=0.0)
    assert coll.name == "Take Rope"
    traces, curves = rope_objects(take)
    assert [ob.name for ob in traces] == [f"Take Rope {j:02d}" for j in range(1, R + 1)]
    (rope,) = curves
    hooks = [m.object.name for m in rope.modifiers if m.type == 'HOOK']
    assert hooks == ["Take Rope End A"] + [ob.name for ob in traces] + ["Take Rope End B"]
    # nothing keyed per frame on the rope: it follows its hooks
    assert rope.animation_data is None and rope.data.animation_data is None
    expected = cm_y_up_to_blender(result.rope)  # (F, R, 3)
    for k in (0, 4, 7, 11):
        clean_scene.frame_set(1 + k)
        assert hooked_knots(rope)[1:-1] == pytest.approx(expected[k], abs=1e-5)
        # the tube passes within 1 mm of every trace point (its rings at the knots: on them)
        assert nearest_distance(centre_line(clean_scene, rope, 1 + k), expected[k]).max() < 1e-3
        for j, ob in enumerate(traces):
            invented = result.rope_status[k, j] == INVENTED
            assert ob["ropemocap_invented"] == int(invented), (k, j)
            colour = build_rope.INVENTED_COLOUR if invented else build_rope.OBSERVED_COLOUR
            assert tuple(ob.color) == pytest.approx(colour, abs=1e-6)
    # status keys only at the transitions
    f, v = anim_keys.read_keys(anim_keys.find_fcurve(traces[2], '["ropemocap_invented"]'))
    assert f.tolist() == [1, 4, 7] and v.tolist() == [0, 1, 0]


def test_the_tube_is_the_core_curve_through_the_knots(clean_scene):
    take = new_take()
    build_rope.build(bpy.context, take, circle_result(), METRES, resolution=20)
    _traces, (rope,) = rope_objects(take)
    clean_scene.ropemocap.curve_resolution = 20
    pts = centre_line(clean_scene, rope, 2)
    knots = hooked_knots(rope)
    expected = rope_curve.evaluate(knots, np.r_[0.0, np.full(7, 0.2), 0.0], 20)  # the ends: as long as chords
    assert nearest_distance(pts, expected).max() < 1e-5  # every point Blender draws is on the core's curve
    assert nearest_distance(expected, pts).max() < 1e-5  # and the whole curve is drawn


def test_the_rope_is_smooth_and_keeps_its_length(clean_scene):
    take = new_take()
    result = circle_result()
    build_rope.build(bpy.context, take, result, METRES)
    _traces, (rope,) = rope_objects(take)
    clean_scene.ropemocap.curve_resolution = 40  # 5 mm steps on 20 cm segments
    clean_scene.frame_set(2)
    curve = rope_curve.evaluate(hooked_knots(rope), np.r_[0.0, np.full(7, 0.2), 0.0], 40)
    assert nearest_distance(centre_line(clean_scene, rope, 2), curve).max() < 1e-5
    # (the first and last trace segments turn into the straight ends: the circle lies between)
    between_markers = curve[80:-80]
    assert rope_curve.turning_angles(between_markers, 0.01).max() < 2.5  # deg per cm; the polyline: 38 at a marker
    lengths = rope_curve.segment_lengths(hooked_knots(rope), np.r_[0.0, np.full(7, 0.2), 0.0])
    assert lengths[1:-1] == pytest.approx(0.2, rel=0.02)  # rest length between neighbouring traces
    # the whole rope: the markers' length plus half a spacing past each end marker (the default)
    assert rope_curve.polyline_length(curve) == pytest.approx(7 * 0.2 + 0.2, rel=0.01)
    assert rope[rope_ends.PROP_LENGTH] == pytest.approx(1.6)


def test_rope_ends_carry_on_along_the_rope_to_its_length(clean_scene):
    take = new_take()
    result = circle_result()
    build_rope.build(bpy.context, take, result, METRES, length_m=2.0)
    _traces, (rope,) = rope_objects(take)
    ends = rope_ends.end_objects(take)
    assert [ob.name for ob in ends] == ["Take Rope End A", "Take Rope End B"]
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def where(ob):
        return np.array(ob.evaluated_get(depsgraph).matrix_world.translation)

    for frame in (1, 3):
        clean_scene.frame_set(frame)
        pts = result.rope[frame - 1].astype(np.float64)
        for end, (last, before) in zip(ends, ((pts[0], pts[1]), (pts[-1], pts[-2])), strict=True):
            # (2.0 - 1.4) / 2 = 30 cm past the end marker, straight on along the last segment
            assert where(end) == pytest.approx(rope_curve.extension_tip(last, before, 0.3), abs=1e-5)
    rope[rope_ends.PROP_LENGTH] = 1.5  # a user types another length: the ends follow
    rope.update_tag()
    clean_scene.frame_set(1)
    assert np.linalg.norm(where(ends[0]) - result.rope[0, 0]) == pytest.approx(0.05, abs=1e-5)


def test_panel_resolution_and_radius_act_on_the_built_rope(clean_scene):
    take = new_take()
    build_rope.build(bpy.context, take, circle_result(), METRES)
    _traces, (rope,) = rope_objects(take)
    clean_scene.frame_set(1)
    clean_scene.ropemocap.curve_resolution = 4
    coarse = len(evaluated_vertices(rope))
    clean_scene.ropemocap.curve_resolution = 16
    assert len(evaluated_vertices(rope)) > coarse
    for radius in (0.005, 0.02):
        clean_scene.ropemocap.rope_radius = radius
        knots = hooked_knots(rope)[1:-1]
        # the tube's surface is `radius` from the curve (the marker balls twice that)
        distances = nearest_distance(evaluated_vertices(rope), knots)
        assert distances.min() == pytest.approx(radius, rel=0.02)


def test_invented_stretch_coloured_on_the_rope_and_its_marker_ball(clean_scene):
    take = new_take()
    build_rope.build(bpy.context, take, hand_result(), OPTIONS, radius=0.01)
    _traces, (rope,) = rope_objects(take)
    seen, invented = palette.material("rope"), palette.material("invented")
    # Solid mode shows a material's viewport colour, Material Preview and renders its node colour
    assert tuple(invented.diffuse_color) == pytest.approx(palette.COLOURS["invented"])
    assert tuple(seen.diffuse_color) == pytest.approx(palette.COLOURS["rope"])

    def faces_by_material(frame):
        clean_scene.frame_set(frame)
        ev = rope.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = ev.to_mesh()
        index = np.zeros(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("material_index", index)
        centres = np.zeros(3 * len(mesh.polygons))
        mesh.polygons.foreach_get("center", centres)
        names = [m.name if m else None for m in mesh.materials]
        out = {name: centres.reshape(-1, 3)[index == i] for i, name in enumerate(names)}
        ev.to_mesh_clear()
        return out

    def nearest_trace(points, k):
        traces = cm_y_up_to_blender(hand_result().rope[k])  # (R, 3)
        return np.argmin(np.linalg.norm(points[:, None] - traces[None], axis=2), axis=1)

    at = faces_by_material(5)  # trace 2 is invented on frames 3-5 (scene frames 4-6)
    assert len(at.get(invented.name, [])) and len(at[seen.name])
    assert set(nearest_trace(at[invented.name], 4)) == {2}  # red: the stretch around trace 2 only
    assert 2 not in set(nearest_trace(at[seen.name], 4))
    assert len(faces_by_material(2).get(invented.name, [])) == 0  # all seen on frame 1
    at = faces_by_material(11)  # trace 0 invented on frame 10: red at that end of the rope
    assert set(nearest_trace(at[invented.name], 10)) == {0}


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
    meshes = len(bpy.data.meshes)
    build_rope.build(bpy.context, take, hand_result(), OPTIONS)
    traces, curves = rope_objects(take)
    assert {ob.name for ob in traces} == first  # replaced, not duplicated as ".001"
    assert len(curves) == 1 and len(bpy.data.meshes) == meshes
    assert len(rope_ends.end_objects(take)) == 2
    assert len(rope_objects(other)[0]) == R and len(rope_objects(other)[1]) == 1
    assert "My Camera Target" in bpy.data.objects
    assert [c.name for c in bpy.data.collections if tags.role_of(c) == "rope"].count("Take Rope") == 1


def test_to_blender_matches_hand_conversion():
    p = np.array([[1.0, 2.0, 3.0], [-4.0, 5.5, 0.25]])
    assert import_session.to_blender(p, OPTIONS) == pytest.approx(cm_y_up_to_blender(p))

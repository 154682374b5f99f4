"""Picking the rope markers without a window: programmatic selection and the lasso's geometry.

The lasso is tested through `bpy_extras.view3d_utils.location_3d_to_region_2d` with a
hand-made region and view (a perspective camera 4 m in front of the rope, looking
along +Y); the pixel positions it must give are worked out by hand below.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from rope_scene import N_ROPE, make_session

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy
    from bpy_extras.view3d_utils import location_3d_to_region_2d
    from mathutils import Euler, Matrix, Vector

    from ropemocap_addon.blender import import_session, tags

INIT_SCENE_FRAME = 11  # file frame 10: the rope hangs still


@pytest.fixture
def take(clean_scene):
    session, _rope, _names = make_session()
    return import_session.build_take(bpy.context, session, "Rope Scene")


def marker(take, fragment):
    return next(ob for ob in take.objects if ob.get("ropemocap_fragment") == fragment)


def select_only(objects):
    for ob in bpy.context.view_layer.objects:
        ob.select_set(False)
    for ob in objects:
        ob.select_set(True)


def rope_fragments(first=1000):
    return [f"Unlabeled {first + j}" for j in range(N_ROPE)]


def test_set_from_selection_stores_names_frame_and_order(take, clean_scene):
    clean_scene.frame_set(INIT_SCENE_FRAME)
    shuffled = [marker(take, n) for n in np.random.default_rng(1).permutation(rope_fragments())]
    user = bpy.data.objects.new("not a marker", None)
    clean_scene.collection.objects.link(user)
    select_only(shuffled + [user])
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    props = clean_scene.ropemocap
    assert props.init_frame == INIT_SCENE_FRAME
    # in order along the rope from the higher end: Unlabeled 1000 hangs at the top
    assert [m.name for m in props.rope_markers] == rope_fragments()
    assert [round(m.height, 4) for m in props.rope_markers] == [round(1.4 - 0.1 * j, 4) for j in range(N_ROPE)]


def test_absent_markers_are_left_out_with_a_warning(take, clean_scene):
    # scene frame 122 = file frame 121: rope marker 5 is occluded there
    clean_scene.frame_set(122)
    obs = [marker(take, n) for n in rope_fragments()]
    assert obs[5].hide_viewport  # the empty of an absent marker is hidden
    select_only(obs)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    names = [m.name for m in clean_scene.ropemocap.rope_markers]
    assert names == [n for j, n in enumerate(rope_fragments()) if j != 5]


def test_too_few_markers_is_an_error_and_keeps_the_old_selection(take, clean_scene):
    clean_scene.frame_set(INIT_SCENE_FRAME)
    select_only([marker(take, n) for n in rope_fragments()])
    bpy.ops.ropemocap.set_rope_markers()
    select_only([marker(take, n) for n in rope_fragments()[:2]])
    clean_scene.frame_set(20)
    with pytest.raises(RuntimeError, match="at least 3"):
        bpy.ops.ropemocap.set_rope_markers()
    props = clean_scene.ropemocap
    assert len(props.rope_markers) == N_ROPE and props.init_frame == INIT_SCENE_FRAME


def test_outside_the_take_is_an_error(take, clean_scene):
    clean_scene.frame_set(500)
    select_only([marker(take, n) for n in rope_fragments()])
    with pytest.raises(RuntimeError, match="not a frame of the take"):
        bpy.ops.ropemocap.set_rope_markers()


def test_reused_empties_pick_the_fragment_shown_at_the_frame(clean_scene):
    session, _rope, _names = make_session()
    take = import_session.build_take(bpy.context, session, "Packed", reuse_empties=True)
    clean_scene.frame_set(181)  # file frame 180: the rope markers carry their second IDs, 2000-2007
    rope = [ob for ob in take.objects if not ob.hide_viewport and abs(ob.matrix_world.translation.x) < 0.5
            and ob.matrix_world.translation.z > 0.5 and abs(ob.matrix_world.translation.y) < 0.01]
    assert len(rope) == N_ROPE
    select_only(rope)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    assert [m.name for m in clean_scene.ropemocap.rope_markers] == rope_fragments(2000)
    # and Select Rope Markers finds the same empties again
    select_only([])
    assert bpy.ops.ropemocap.select_rope_markers() == {"FINISHED"}
    assert sorted(ob.name for ob in bpy.context.selected_objects) == sorted(ob.name for ob in rope)


# --- the lasso's geometry ---------------------------------------------------------------------------

class HandRegion:
    width, height = 800, 600


class HandView:
    """A RegionView3D stand-in: only what location_3d_to_region_2d reads (perspective_matrix)."""

    def __init__(self, eye, fov_deg=50.0, near=0.1, far=100.0):
        cam = Matrix.Translation(Vector(eye)) @ Euler((math.pi / 2, 0.0, 0.0)).to_matrix().to_4x4()
        f = 1.0 / math.tan(math.radians(fov_deg) / 2)
        aspect = HandRegion.width / HandRegion.height
        proj = Matrix(((f / aspect, 0, 0, 0), (0, f, 0, 0),
                       (0, 0, (far + near) / (near - far), 2 * far * near / (near - far)), (0, 0, -1, 0)))
        self.perspective_matrix = proj @ cam.inverted()


def inside(polygon, x, y):
    """Even-odd rule: is (x, y) inside the closed polygon [(x0, y0), ...]?"""
    hit = False
    for (x0, y0), (x1, y1) in zip(polygon, polygon[1:] + polygon[:1], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            hit = not hit
    return hit


def test_lasso_geometry_selects_exactly_the_rope(take, clean_scene):
    clean_scene.frame_set(INIT_SCENE_FRAME)
    region, view = HandRegion(), HandView(eye=(0.0, -4.0, 1.0))
    # by hand: f = 1/tan(25 deg) = 2.1445, a point (x, 0, z) lands at
    # (400 + 400 * f / (4/3) * x / 4, 300 + 300 * f * (z - 1) / 4) = (400 + 160.8 x, 300 + 160.8 (z - 1))
    top = marker(take, "Unlabeled 1000")
    xy = location_3d_to_region_2d(region, view, top.matrix_world.translation)
    assert (xy.x, xy.y) == pytest.approx((400.0, 300.0 + 160.84 * 0.4), abs=0.05)
    lasso = [(375, 380), (425, 380), (430, 300), (420, 240), (380, 240)]  # drawn around the hanging rope
    visible = [ob for ob in take.objects if not ob.hide_viewport]
    chosen = []
    for ob in visible:
        p = location_3d_to_region_2d(region, view, ob.matrix_world.translation)
        if p is not None and inside(lasso, p.x, p.y):
            chosen.append(ob)
    assert sorted(ob["ropemocap_fragment"] for ob in chosen) == rope_fragments()
    select_only(chosen)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    assert len(clean_scene.ropemocap.rope_markers) == N_ROPE
    assert all(tags.role_of(ob) == "marker" for ob in chosen)

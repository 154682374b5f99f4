"""A re-track replaces only what the add-on made and keeps what the user attached to it (issue 18): a user's
copy of a trace empty, a user's child of a trace, a constraint targeting a trace, a user's modifier on the
rope object and a user's object in "<take> Rope" each survive Track Rope again, and a save and reload after."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from rope_scene import N_ROPE
from tracked_scene import TAKE, track_rope_scene

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys, made, tags

@pytest.fixture
def tracked(clean_scene):
    take, _session, _rope = track_rope_scene(clean_scene)
    return clean_scene, take


def trace(j):
    return bpy.data.objects[f"{TAKE} Rope {j + 1:02d}"]


def traces(take):
    return sorted((ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_trace" and tags.take_of(ob) == take),
                  key=lambda ob: ob["ropemocap_trace"])


def rope_object():
    return bpy.data.objects[f"{TAKE} Rope Curve"]


def retrack_and_reload(tmp_path, check):
    """Track Rope again, check; save, reload, check again."""
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    check()
    path = tmp_path / "rerun.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=str(path))
    check()


def test_a_users_copy_of_a_trace_empty(tracked, tmp_path):
    scene, take = tracked
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob == trace(2))
    bpy.context.view_layer.objects.active = trace(2)
    assert bpy.ops.object.duplicate() == {"FINISHED"}  # Shift+D: the copy carries the add-on's tags
    (copy,) = [ob for ob in bpy.context.selected_objects]
    copy.name = "My Trace Copy"
    keys = len(anim_keys.find_fcurve(copy, "location", 0).keyframe_points)

    def check():
        ob = bpy.data.objects.get("My Trace Copy")
        assert ob is not None
        assert anim_keys.find_fcurve(ob, "location", 0) is not None
        assert len(anim_keys.find_fcurve(ob, "location", 0).keyframe_points) == keys
        take = bpy.context.scene.ropemocap.take
        assert len(traces(take)) == N_ROPE and ob not in traces(take)  # the user's now, not a trace
        assert len(bpy.context.scene.ropemocap.results) == N_ROPE

    retrack_and_reload(tmp_path, check)


def test_a_users_children_of_a_trace(tracked, tmp_path):
    scene, take = tracked
    child = bpy.data.objects.new("My Child", None)
    scene.collection.objects.link(child)
    child.parent = trace(3)
    child.location = (0.0, 0.0, 0.1)

    def check():
        ob = bpy.data.objects["My Child"]
        assert ob.parent == trace(3) and tags.role_of(ob.parent) == "rope_trace"
        bpy.context.scene.frame_set(100)
        assert np.allclose(np.array(ob.matrix_world.translation),
                           np.array(trace(3).matrix_world.translation) + [0.0, 0.0, 0.1], atol=1e-5)

    retrack_and_reload(tmp_path, check)


def test_constraints_targeting_a_trace(tracked, tmp_path):
    scene, take = tracked
    follower = bpy.data.objects.new("My Follower", None)
    scene.collection.objects.link(follower)
    con = follower.constraints.new('COPY_LOCATION')
    con.target = trace(5)

    def check():
        ob = bpy.data.objects["My Follower"]
        assert ob.constraints[0].target == trace(5)
        bpy.context.scene.frame_set(150)
        assert np.allclose(ob.matrix_world.translation, trace(5).matrix_world.translation, atol=1e-6)

    retrack_and_reload(tmp_path, check)


def test_a_users_modifier_on_the_rope_object(tracked, tmp_path):
    scene, take = tracked
    mod = rope_object().modifiers.new("My Weld", 'WELD')
    mod.merge_threshold = 0.0001
    n_ours = len(rope_object().modifiers) - 1

    def check():
        mods = rope_object().modifiers
        assert "My Weld" in mods and mods["My Weld"].merge_threshold == pytest.approx(0.0001)
        assert mods.find("My Weld") == len(mods) - 1 == n_ours  # after the hooks and the tube, as it was
        hooks = [m for m in mods if m.type == 'HOOK']
        assert [m.object for m in hooks[1:-1]] == traces(bpy.context.scene.ropemocap.take)

    retrack_and_reload(tmp_path, check)


def test_a_users_modifier_stays_when_the_trace_count_changes(tracked, tmp_path):
    scene, take = tracked
    rope_object().modifiers.new("My Weld", 'WELD')
    child = bpy.data.objects.new("My Child", None)
    scene.collection.objects.link(child)
    child.parent = trace(1)
    props = scene.ropemocap
    props.rope_markers.remove(len(props.rope_markers) - 1)  # the rope's lowest marker left out: 7 traces

    def check():
        take = bpy.context.scene.ropemocap.take
        mods = rope_object().modifiers
        assert len(traces(take)) == N_ROPE - 1 and f"{TAKE} Rope {N_ROPE:02d}" not in bpy.data.objects
        assert [m.type for m in mods] == ['HOOK'] * (N_ROPE + 1) + ['NODES', 'WELD']
        assert bpy.data.objects["My Child"].parent == trace(1)

    retrack_and_reload(tmp_path, check)


def test_a_users_object_in_the_rope_collection(tracked, tmp_path):
    scene, take = tracked
    coll = bpy.data.collections[f"{TAKE} Rope"]
    mine = bpy.data.objects.new("My Prop", None)
    coll.objects.link(mine)

    def check():
        ob = bpy.data.objects.get("My Prop")
        assert ob is not None and ob.users_collection == (bpy.data.collections[f"{TAKE} Rope"],)
        assert len(bpy.data.collections[f"{TAKE} Rope"].children) == 0

    retrack_and_reload(tmp_path, check)


def test_a_users_child_of_a_character_empty(tracked, tmp_path):
    scene, take = tracked
    char = next(ob for ob in bpy.data.objects if tags.role_of(ob) == "character_marker")
    name = char.name
    child = bpy.data.objects.new("My Hand Prop", None)
    scene.collection.objects.link(child)
    child.parent = char

    def check():
        assert bpy.data.objects["My Hand Prop"].parent == bpy.data.objects[name]

    retrack_and_reload(tmp_path, check)


def test_a_file_without_the_registry_is_updated_in_place(tracked):
    scene, take = tracked
    names = sorted(ob.name for ob in bpy.data.objects)
    for coll in bpy.data.collections:
        if made.REGISTRY in coll:
            del coll[made.REGISTRY]  # as a .blend saved before the registry existed
    child = bpy.data.objects.new("My Child", None)
    scene.collection.objects.link(child)
    child.parent = trace(0)
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    assert sorted(ob.name for ob in bpy.data.objects) == sorted([*names, "My Child"])
    assert child.parent == trace(0)


def test_character_names_the_user_gave_stay_and_bone_names_go(tracked):
    scene, take = tracked
    chars = sorted((ob for ob in bpy.data.objects if tags.role_of(ob) == "character_marker"),
                   key=lambda ob: ob["ropemocap_trajectory"])
    chars[0].name = "My Marker"  # the user's name
    chars[1].name = "LeftHand"  # what name_markers gives after a skeleton fit, with the bone it fitted
    chars[1]["ropemocap_bone"], chars[1]["ropemocap_residual_m"] = "LeftHand", 0.004
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    assert "My Marker" in bpy.data.objects
    ob = bpy.data.objects[f"{TAKE} Character {int(chars[1]['ropemocap_trajectory']) + 1:03d}"]
    assert "LeftHand" not in bpy.data.objects and "ropemocap_bone" not in ob and "ropemocap_residual_m" not in ob

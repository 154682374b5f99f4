"""blender.anim_keys: one way to make F-curves and bulk keys on 4.2 (legacy), 4.4+ (slots) and 5.0."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import anim_keys


def _empty(scene, name="e"):
    ob = bpy.data.objects.new(name, None)
    scene.collection.objects.link(ob)
    return ob


def test_bulk_keys_evaluate_to_the_values(clean_scene):
    ob = _empty(clean_scene)
    frames = np.array([1, 2, 5, 9])
    values = np.array([[0.0, 1.0, 2.0], [0.5, 1.5, 2.5], [3.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
    curves = anim_keys.key_vector(ob, "location", frames, values, group="Object Transforms")
    assert [fc.array_index for fc in curves] == [0, 1, 2]
    for f, v in zip(frames, values, strict=True):
        clean_scene.frame_set(int(f))
        assert tuple(ob.location) == pytest.approx(tuple(v), abs=1e-6)
    # LINEAR between keys: frame 3 is one third of the way from frame 2 to frame 5.
    clean_scene.frame_set(3)
    assert tuple(ob.location) == pytest.approx(tuple(values[1] + (values[2] - values[1]) / 3), abs=1e-5)
    # exactly our three curves: no stray key left from making the action (anim_keys._bootstrap_object_action)
    assert sorted((fc.data_path, fc.array_index) for fc in anim_keys.fcurves_of(ob)) == [("location", i)
                                                                                          for i in range(3)]
    assert anim_keys.read_keys(anim_keys.find_fcurve(ob, "location", 0))[0].tolist() == frames.tolist()
    assert ob.animation_data.action.name == "eAction"
    found = anim_keys.find_fcurve(ob, "location", 1)
    f_read, v_read = anim_keys.read_keys(found)
    assert f_read.tolist() == frames.tolist()
    assert v_read == pytest.approx(values[:, 1])
    if anim_keys.HAS_SLOTS:
        assert ob.animation_data.action_slot is not None
        assert not hasattr(ob.animation_data.action, "fcurves") or bpy.app.version < (5, 0, 0)


def test_constant_keys_and_append(clean_scene):
    ob = _empty(clean_scene)
    fc = anim_keys.key_property(ob, "hide_viewport", [1, 4], [1, 0], interpolation="CONSTANT")
    anim_keys.set_keys(fc, [8], [1], interpolation="CONSTANT")
    assert [k.interpolation for k in fc.keyframe_points] == ["CONSTANT"] * 3
    seen = []
    for f in range(1, 10):
        clean_scene.frame_set(f)
        seen.append(ob.hide_viewport)
    assert seen == [True, True, True, False, False, False, False, True, True]


def test_mismatched_lengths_raise(clean_scene):
    ob = _empty(clean_scene)
    fc = anim_keys.new_fcurve(ob, "location", 0)
    with pytest.raises(ValueError):
        anim_keys.set_keys(fc, [1, 2], [0.0])


def test_two_objects_get_separate_actions(clean_scene):
    a, b = _empty(clean_scene, "a"), _empty(clean_scene, "b")
    anim_keys.key_property(a, "location", [1, 2], [0, 1], index=2)
    anim_keys.key_property(b, "location", [1, 2], [5, 6], index=2)
    clean_scene.frame_set(2)
    assert (a.location.z, b.location.z) == (1.0, 6.0)
    assert a.animation_data.action != b.animation_data.action

"""blender.pose_sampling.evaluating_only: only what is sampled gets evaluated, even what the scene's
settings point at (the panel's trace results), and every setting is as it was afterwards."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]


def test_evaluating_only_leaves_out_what_the_settings_point_at(clean_scene):
    import bpy

    from ropemocap_addon.blender import anim_keys, pose_sampling

    scene = clean_scene
    coll = bpy.data.collections.new("Traces")
    scene.collection.children.link(coll)
    trace = bpy.data.objects.new("Trace", None)
    coll.objects.link(trace)
    anim_keys.key_vector(trace, "location", np.arange(1, 101), np.random.default_rng(0).normal(size=(100, 3)))
    action = trace.animation_data.action
    scene.ropemocap.results.clear()
    scene.ropemocap.results.add().trace_object = trace

    def evaluated_actions():
        bpy.context.view_layer.update()
        return {i.original for i in bpy.context.view_layer.depsgraph.ids if isinstance(i, bpy.types.Action)}

    assert action in evaluated_actions()
    with pytest.raises(RuntimeError), pose_sampling.evaluating_only(scene, []):
        assert scene.ropemocap.results[0].trace_object is None
        assert action not in evaluated_actions()  # neither through its collection nor through the setting
        raise RuntimeError("a failure inside still puts everything back")
    assert scene.ropemocap.results[0].trace_object == trace
    assert not bpy.context.view_layer.layer_collection.children["Traces"].exclude
    with pose_sampling.evaluating_only(scene, [trace]):
        assert scene.ropemocap.results[0].trace_object == trace and action in evaluated_actions()
    pose_sampling.release_evaluation(scene)
    assert scene.ropemocap.results[0].trace_object == trace

"""Auto-detect Rope in a headless scene: at a frame where the rope swings, it moves the scene to the frame
`--init-frame auto` picks (the rope still, every marker seen), says which and why, and stores the rope there;
where the rope hangs still it stays; a refusal changes nothing."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = [
    pytest.mark.blender,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs bpy"),
]

if importlib.util.find_spec("bpy") is not None:
    import bpy

    from ropemocap_addon.blender import import_session

_spec = importlib.util.spec_from_file_location(
    "init_frame_auto_takes", Path(__file__).resolve().parents[1] / "core" / "test_init_frame_auto.py")
takes = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(takes)


@pytest.fixture
def swinging_take(clean_scene):
    session, rope, body = takes.swinging_rope_and_rigid_body()
    take = import_session.build_take(bpy.context, session, "Swing")
    return clean_scene, take, session, rope


def test_at_a_swinging_frame_it_moves_to_the_still_frame_and_says_why(swinging_take):
    scene, _take, session, rope = swinging_take
    swing = int(2.0 * takes.FPS) + 1  # scene frame of capture frame 240: mid-swing
    scene.frame_set(swing)
    assert bpy.ops.ropemocap.auto_detect_rope() == {"FINISHED"}
    props = scene.ropemocap
    # the rope hangs still for the first IDLE_S seconds only: the frame chosen is there, and the scene is on it
    assert props.init_frame == scene.frame_current
    assert scene.frame_current < swing and (scene.frame_current - 1) / takes.FPS < takes.IDLE_S
    assert sorted(m.name for m in props.rope_markers) == sorted(rope)
    assert sorted(ob.get("ropemocap_fragment") for ob in bpy.context.selected_objects) == sorted(rope)


def test_at_a_still_frame_it_stays(swinging_take):
    scene, _take, _session, rope = swinging_take
    scene.frame_set(30)  # capture frame 29: the rope hangs still through the init window
    assert bpy.ops.ropemocap.auto_detect_rope() == {"FINISHED"}
    assert scene.frame_current == 30 and scene.ropemocap.init_frame == 30
    assert sorted(m.name for m in scene.ropemocap.rope_markers) == sorted(rope)


def test_no_rope_anywhere_is_refused_and_the_frame_kept(clean_scene):
    import numpy as np

    from ropemocap_addon.core.session import Session

    # a rigid cluster turning and travelling: no rope at any frame
    n = 240
    t = np.arange(n) / 120.0
    shape = np.random.default_rng(1).uniform(-0.15, 0.15, (8, 3))
    c, s = np.cos(1.5 * t), np.sin(1.5 * t)
    frames = [np.stack([c[k] * shape[:, 0] + s[k] * shape[:, 2], shape[:, 1] + 1.0,
                        -s[k] * shape[:, 0] + c[k] * shape[:, 2] + 0.3 * t[k]], 1) for k in range(n)]
    session = Session.from_frames(frames, fps=120.0, names=[[f"b{i}" for i in range(8)]] * n, units="m",
                                  up_axis="Y")
    import_session.build_take(bpy.context, session, "Prop")
    clean_scene.frame_set(100)
    with pytest.raises(RuntimeError, match="automatic detection"):
        bpy.ops.ropemocap.auto_detect_rope()
    assert clean_scene.frame_current == 100 and len(clean_scene.ropemocap.rope_markers) == 0

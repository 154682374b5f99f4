"""The Rope Scene take (rope_scene.py) imported, its rope markers picked at scene frame 11 and tracked, for
the tests of what comes after Track Rope (corrections, re-runs)."""

from __future__ import annotations

import numpy as np
from rope_scene import make_session

TAKE = "Rope Scene"
INIT_SCENE_FRAME = 11


def track_rope_scene(scene):
    """Import, pick and track the Rope Scene take in `scene`; returns (take, session, true rope (F, 8, 3) mm)."""
    import bpy

    from ropemocap_addon.blender import import_session

    session, rope, names = make_session()
    take = import_session.build_take(bpy.context, session, TAKE)
    scene.frame_set(INIT_SCENE_FRAME)
    for ob in bpy.context.view_layer.objects:
        ob.select_set(ob.get("ropemocap_fragment") in names)
    assert bpy.ops.ropemocap.set_rope_markers() == {"FINISHED"}
    assert bpy.ops.ropemocap.track_rope() == {"FINISHED"}
    return take, session, rope


def to_blender(p):
    """Rope Scene coordinates (mm, Y up) -> Blender metres, Z up: (x, -z, y) / 1000."""
    p = np.asarray(p, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1) * 0.001

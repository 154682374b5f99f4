"""What Blender actually shows, for assertions: evaluated geometry after modifiers (hooks, the rope's
Geometry Nodes tube)."""

from __future__ import annotations

import numpy as np


def evaluated_vertices(ob) -> np.ndarray:
    """(V, 3) vertex positions of `ob` in its local space as the depsgraph evaluates it."""
    import bpy

    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    pts = np.array([v.co[:] for v in mesh.vertices]).reshape(-1, 3)
    ev.to_mesh_clear()
    return pts


def hooked_knots(rope) -> np.ndarray:
    """(K, 3) the rope object's knots [end A, traces..., end B] where its hooks put them (the Geometry
    Nodes tube switched off while reading them)."""
    tube = rope.modifiers["Rope"]
    tube.show_viewport = False
    try:
        pts = evaluated_vertices(rope)
    finally:
        tube.show_viewport = True
    return pts[:sum(1 for m in rope.modifiers if m.type == 'HOOK')]


def nearest_distance(points, targets) -> np.ndarray:
    """(T,) distance from each of `targets` (T, 3) to the nearest of `points` (P, 3)."""
    points, targets = np.asarray(points).reshape(-1, 3), np.asarray(targets).reshape(-1, 3)
    return np.sqrt(((targets[:, None, :] - points[None, :, :]) ** 2).sum(axis=2).min(axis=1))

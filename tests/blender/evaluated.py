"""What Blender actually shows, for assertions: evaluated geometry after modifiers (hooks)."""

from __future__ import annotations

import numpy as np


def evaluated_vertices(ob) -> np.ndarray:
    """(V, 3) vertex positions of `ob` in its local space as the depsgraph evaluates it (a curve's
    hooked points, resolved to a mesh)."""
    import bpy

    ev = ob.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = ev.to_mesh()
    pts = np.array([v.co[:] for v in mesh.vertices])
    ev.to_mesh_clear()
    return pts

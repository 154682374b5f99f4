"""Collection "<take> Stage": a camera and a light that frame the take, for previews and renders.

The camera is orthographic, looking from the front right a little above
(render.CAMERA_DIRECTION), fitted to everything the take's rope and
character pass through over the whole take; it becomes the scene's camera
when the scene has none. The light is a sun from the same side, high up (Workbench
previews light themselves; EEVEE and Cycles use it).
"""

from __future__ import annotations

import math

import bpy
import numpy as np

from . import render, tags

ROLES = ("stage",)
#: at most this many points of the take are fitted (every k-th frame of a long take)
MAX_POINTS = 20000


def build(context, take, points) -> bpy.types.Collection:
    """Replace the take's camera and light with ones framing `points` ((P, 3) Blender metres)."""
    tags.remove_owned(ROLES, take)
    scene = context.scene
    coll = bpy.data.collections.new(f"{take.name} Stage")
    tags.tag(coll, "stage", take)
    scene.collection.children.link(coll)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) > MAX_POINTS:
        points = points[:: int(math.ceil(len(points) / MAX_POINTS))]
    if not len(points):
        points = np.zeros((1, 3))
    camera = render.framing_camera(scene, (), points=points, name=f"{take.name} Camera", collection=coll,
                                   role="stage", take=take)
    if scene.camera is None:
        scene.camera = camera
    light_data = bpy.data.lights.new(f"{take.name} Light", 'SUN')
    light_data.energy = 3.0
    tags.tag(light_data, "stage", take)
    light = bpy.data.objects.new(f"{take.name} Light", light_data)
    tags.tag(light, "stage", take)
    light.rotation_euler = (math.radians(50.0), 0.0, math.radians(40.0))  # from the front right, high
    light.location = camera.location
    coll.objects.link(light)
    return coll

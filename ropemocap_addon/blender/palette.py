"""One colour scheme for everything the add-on draws: the rope, the character, the raw take.

The same colours are used by the materials (what Solid mode's Material colour,
Material Preview and a render show), the object colours of the empties (what
Solid mode shows with its Object colour, and the invented/observed keys of the
rope traces) and the preview renders' stand-ins (render.py), so a rope is the
same orange in the viewport, in a render and in a contact sheet.
"""

from __future__ import annotations

import bpy

from . import tags

#: RGBA, linear (Blender colour properties are scene-linear)
COLOURS = {
    "rope": (1.0, 0.45, 0.05, 1.0),  # a seen rope marker and the rope around it: orange
    "invented": (0.9, 0.04, 0.04, 1.0),  # a rope marker the tracker invented, and the rope near it: red
    "character": (0.1, 0.45, 0.9, 1.0),  # the character's skeleton: blue
    "character_marker": (0.02, 0.1, 0.35, 1.0),  # the character's markers: dark blue (seen on the bones)
    "raw": (0.25, 0.25, 0.25, 1.0),  # the raw imported take: grey
}

#: material name per colour key (materials are shared by every take of the file)
MATERIAL_NAMES = {"rope": "Rope Mocap Rope", "invented": "Rope Mocap Invented", "character": "Rope Mocap Character",
                  "character_marker": "Rope Mocap Character Marker", "raw": "Rope Mocap Raw"}


def material(key: str):
    """The add-on's material for colour `key` (made when missing): Principled base colour and the
    viewport display colour both set to the scheme's colour, a little rough like a rope."""
    name = MATERIAL_NAMES[key]
    mat = bpy.data.materials.get(name)
    if mat is not None and tags.role_of(mat) == "material":
        return mat
    mat = bpy.data.materials.new(name)
    tags.tag(mat, "material")
    colour = COLOURS[key]
    mat.diffuse_color = colour  # Solid mode (Material colour) and Workbench renders
    mat.roughness = 0.7
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True  # 5.0 materials always have nodes (and deprecate the switch); 4.2 needs it
    bsdf = next((n for n in mat.node_tree.nodes if n.type == 'BSDF_PRINCIPLED'), None) if mat.node_tree else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = colour
        bsdf.inputs["Roughness"].default_value = 0.7
    return mat

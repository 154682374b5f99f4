"""ropemocap: capture a character handling a rope in un-indexed optical mocap.

This file is both the Blender extension's entry point and the package that
`python -m ropemocap_addon` runs. It must not import bpy at module level, so
the bpy-free core and the CLI work in plain Python; Blender calls
register()/unregister(), which load the Blender layer.
"""


def register():
    from .blender import registration

    registration.register()


def unregister():
    from .blender import registration

    registration.unregister()

"""Register and unregister everything the add-on adds to Blender, in one place.

Each module in MODULES has a ``classes`` tuple (registered in order) and may
have ``register_extra()`` / ``unregister_extra()`` for menus, scene
properties and draw handlers (run after its classes are registered, and
before they are unregistered). To add a module, append it here.
"""

from __future__ import annotations

import importlib

#: Blender-layer modules, relative to this package, in registration order
#: (properties first: operators and panels use scene.ropemocap).
MODULES = [
    "properties",
    "import_session",
    "raw_take",
    "track_ops",
    "autodetect_ops",
    "correction_ops",
    "gap_view",
    "panel",
    "export_ops",
    "recombine_ops",
    "overlay",
]

_registered: list = []


def _modules():
    return [importlib.import_module(f".{name}", __package__) for name in MODULES]


def register():
    import bpy

    for module in _modules():
        for cls in module.classes:
            bpy.utils.register_class(cls)
        if hasattr(module, "register_extra"):
            module.register_extra()
        _registered.append(module)


def unregister():
    import bpy

    while _registered:
        module = _registered.pop()
        if hasattr(module, "unregister_extra"):
            module.unregister_extra()
        for cls in reversed(module.classes):
            bpy.utils.unregister_class(cls)

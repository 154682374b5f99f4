"""Showing and hiding a take's raw imported markers once it is tracked.

After tracking, the rope traces and the character set show every point of the
take again, sorted; drawing the raw empties as well would draw each marker
twice. They are hidden the way a user would hide them: the take collection's
eye in the Outliner (``LayerCollection.hide_viewport`` of the view layer), so
the same eye, or the panel's Raw Markers toggle that shows it, brings them
back. The raw empties' own keyed visibility (absent frames) is untouched.
"""

from __future__ import annotations


def layer_collection(view_layer, collection):
    """The view layer's LayerCollection of `collection` (searched through the tree), or None."""
    stack = [view_layer.layer_collection]
    while stack:
        layer = stack.pop()
        if layer.collection == collection:
            return layer
        stack.extend(layer.children)
    return None


def set_visible(view_layer, take, visible: bool) -> bool:
    """Show or hide the take's raw markers in `view_layer`; False when the take is not in it."""
    layer = layer_collection(view_layer, take)
    if layer is None:
        return False
    layer.hide_viewport = not visible
    return True


def is_visible(view_layer, take) -> bool:
    layer = layer_collection(view_layer, take)
    return layer is not None and not layer.hide_viewport

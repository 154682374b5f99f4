"""Which objects the add-on made, for which take: custom properties on every ID it creates.

``ropemocap_role`` says what a datablock is ("take", "marker", "session",
"rope", "rope_trace", "rope_curve", "character", ...); ``ropemocap_take``
points at the take's Collection (an ID pointer, so it survives renaming the
take and save/reload). A re-run removes exactly the IDs with its roles and
that take; anything the user made has no tag and is never touched.
"""

from __future__ import annotations

import bpy

ROLE = "ropemocap_role"
TAKE = "ropemocap_take"


def tag(id_block, role: str, take_collection=None):
    """Mark `id_block` as made by the add-on in `role` for `take_collection`."""
    id_block[ROLE] = role
    if take_collection is not None:
        id_block[TAKE] = take_collection


def role_of(id_block) -> str | None:
    value = id_block.get(ROLE)
    return value if isinstance(value, str) else None


def take_of(id_block):
    """The take Collection `id_block` belongs to, or None."""
    value = id_block.get(TAKE)
    return value if isinstance(value, bpy.types.Collection) else None


def is_take(collection) -> bool:
    return collection is not None and role_of(collection) == "take"


def owned(collection_of_ids, roles, take_collection):
    """The IDs in `collection_of_ids` (e.g. bpy.data.objects) with one of `roles` for `take_collection`."""
    roles = set(roles)
    return [idb for idb in collection_of_ids
            if role_of(idb) in roles and take_of(idb) == take_collection]


def remove_owned(roles, take_collection):
    """Delete every object (and its curve, mesh, camera or light), action and collection the add-on made
    in `roles` for the take.

    Returns how many objects were removed. User data is untouched: only IDs
    carrying both tags are candidates.
    """
    objects = owned(bpy.data.objects, roles, take_collection)
    n = len(objects)
    for ob in objects:
        bpy.data.objects.remove(ob, do_unlink=True)
    for datablocks in (bpy.data.curves, bpy.data.meshes, bpy.data.cameras, bpy.data.lights, bpy.data.actions):
        for idb in owned(datablocks, roles, take_collection):
            datablocks.remove(idb)
    for coll in owned(bpy.data.collections, roles, take_collection):
        bpy.data.collections.remove(coll)
    return n

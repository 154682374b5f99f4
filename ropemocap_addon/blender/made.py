"""Which of the tagged objects a build made, so that a re-run updates those and leaves the user's alone.

A copy of an add-on object (Shift+D) copies its custom properties, and with them the tags (tags.py) that
say "the add-on made this for that take". Tags alone cannot tell the original from the copy, so each build
also keeps a registry on the collection it fills ("<take> Rope", "<take> Character"): an IDProperty group
``ropemocap_made`` of {key: Object} pointers ("trace 3", "end A", "curve", "trajectory 12"). Object
pointers survive save/reload and renaming, and a copy of an object is never in it. A re-run updates the
registered objects in place (their names, parents, children, constraints, modifiers the user added and
collections stay), and any tagged object of its roles that is not registered is the user's: its tags are
removed, so no later run deletes it.

A file made before the registry existed has none: the first tagged object per key (the one with the
expected name first) is then taken as the add-on's.
"""

from __future__ import annotations

import bpy

from . import tags

REGISTRY = "ropemocap_made"


def registry(collection) -> dict:
    """{key: Object} of the objects the add-on made in `collection` (missing or deleted ones left out)."""
    group = collection.get(REGISTRY) if collection is not None else None
    if group is None:
        return {}
    return {key: ob for key, ob in group.items() if isinstance(ob, bpy.types.Object)}


def has_registry(collection) -> bool:
    return collection is not None and collection.get(REGISTRY) is not None


def remember(collection, entries: dict) -> None:
    """Make `collection`'s registry `entries` ({key: Object}), editing the group key by key."""
    if collection.get(REGISTRY) is None:
        collection[REGISTRY] = {}
    group = collection[REGISTRY]
    for key in [k for k in group.keys() if k not in entries]:
        del group[key]
    for key, ob in entries.items():
        if group.get(key) != ob:
            group[key] = ob


def untag(id_block) -> None:
    """The add-on's tags off `id_block`: from now on it is the user's."""
    for key in (tags.ROLE, tags.TAKE):
        if key in id_block:
            del id_block[key]


def adopt_strays(take, roles, keep) -> list:
    """Untag every object of `roles` for `take` that is not in `keep` (a user's copy), with its action when no
    kept object uses that action; returns them."""
    keep = set(keep)
    kept_actions = {ob.animation_data.action for ob in keep
                    if ob.animation_data is not None and ob.animation_data.action is not None}
    strays = [ob for ob in tags.owned(bpy.data.objects, roles, take) if ob not in keep]
    for ob in strays:
        untag(ob)
        action = ob.animation_data.action if ob.animation_data is not None else None
        if action is not None and action not in kept_actions and tags.role_of(action) is not None:
            untag(action)
    return strays


def remove(objects) -> None:
    """Delete objects the add-on made (with their actions when nothing else uses them)."""
    from .empties import release_action

    for ob in objects:
        release_action(ob)
        data = ob.data
        bpy.data.objects.remove(ob, do_unlink=True)
        if isinstance(data, bpy.types.Mesh) and data.users == 0:
            bpy.data.meshes.remove(data)

"""Collection "<take> Character": one animated empty per character trajectory.

The tracker labels every input point that is not rope with a stable
character trajectory id (``TrackResult.point_track``: 0..C-1 by first
appearance, -1 noise, -2 rope). Trajectory c becomes the empty
"<take> Character 001" (c = 0), hidden on frames where it has no point.
Noise points are left out (their count is reported): they are the
reflections and ghost markers an animator does not want in the scene.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core.session import Session
from ..core.tracker.api import TrackResult
from . import empties, made, tags, timeline
from .import_session import to_blender

ROLES = ("character", "character_marker")
#: the properties name_markers.py leaves on an empty it named after a bone
NAMED_AFTER_BONE, BONE_RESIDUAL = "ropemocap_bone", "ropemocap_residual_m"


def character_name(take_name: str, c: int) -> str:
    return f"{take_name} Character {c + 1:03d}"


def build(context, take, session: Session, result: TrackResult, options: dict, *, display_size=0.015):
    """Make or update the take's character objects; returns (collection, trajectory count, noise point count).

    As for the rope (build_rope.build, made.py): the empty the last run made for trajectory c is updated in
    place (name, parent, children, constraints kept), a user's copy is left alone, the collection keeps the
    user's objects, and only the empties of trajectories the new result no longer has are deleted."""
    coll = next(iter(tags.owned(bpy.data.collections, ["character"], take)), None)
    if coll is None:
        coll = bpy.data.collections.new(f"{take.name} Character")
        tags.tag(coll, "character", take)
        context.scene.collection.children.link(coll)
    old = made.registry(coll) if made.has_registry(coll) else _legacy_registry(take)
    made.adopt_strays(take, ["character_marker"], old.values())
    frames = timeline.scene_frames(session.frame_numbers, options["start_frame"])
    track = np.asarray(result.point_track)
    frame_of_point = session.point_frame_index
    located = to_blender(session.points, options).astype(np.float32)
    groups = empties.group_by_trajectory(track, frame_of_point)
    bake = empties.should_bake(session.n_frames)
    entries = {}
    for c, idx in groups:
        ob = old.pop(f"trajectory {c}", None)
        if ob is None:
            ob = empties.animated_empty(character_name(take.name, c), coll, frame_of_point[idx], located[idx], frames,
                                        display_type="PLAIN_AXES", size=display_size, role="character_marker",
                                        take_collection=take, bake=bake)
        else:
            empties.animate(ob, frame_of_point[idx], located[idx], frames, role="character_marker",
                            take_collection=take, bake=bake)
            if NAMED_AFTER_BONE in ob:  # named after a bone by the last recombine: that fit was for other points
                ob.name = character_name(take.name, c)
                for prop in (NAMED_AFTER_BONE, BONE_RESIDUAL):
                    if prop in ob:
                        del ob[prop]
        ob["ropemocap_trajectory"] = c
        entries[f"trajectory {c}"] = ob
    made.remove(list(old.values()))
    made.remember(coll, entries)
    return coll, len(groups), int(np.count_nonzero(track == -1))


def _legacy_registry(take) -> dict:
    """A file from before the registry: the first character empty per trajectory (expected name first)."""
    objs = sorted(tags.owned(bpy.data.objects, ["character_marker"], take), key=lambda ob: ob.name)
    objs.sort(key=lambda ob: ob.name != character_name(take.name, int(ob.get("ropemocap_trajectory", -1))))
    out = {}
    for ob in objs:
        if "ropemocap_trajectory" in ob:
            out.setdefault(f"trajectory {int(ob['ropemocap_trajectory'])}", ob)
    return out


def exists(take) -> bool:
    """Whether the take has character empties of an earlier build."""
    return any(True for _ in tags.owned(bpy.data.collections, ["character"], take))


def remove(take) -> int:
    """Delete the take's character objects (the panel's Character Empties switched off)."""
    return tags.remove_owned(ROLES, take)

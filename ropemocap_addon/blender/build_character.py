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
from . import empties, tags, timeline
from .import_session import to_blender

ROLES = ("character", "character_marker")


def character_name(take_name: str, c: int) -> str:
    return f"{take_name} Character {c + 1:03d}"


def build(context, take, session: Session, result: TrackResult, options: dict, *, display_size=0.015):
    """Replace the take's character objects; returns (collection, trajectory count, noise point count)."""
    tags.remove_owned(ROLES, take)
    coll = bpy.data.collections.new(f"{take.name} Character")
    tags.tag(coll, "character", take)
    context.scene.collection.children.link(coll)
    frames = timeline.scene_frames(session.frame_numbers, options["start_frame"])
    track = np.asarray(result.point_track)
    frame_of_point = session.point_frame_index
    located = to_blender(session.points, options).astype(np.float32)
    groups = empties.group_by_trajectory(track, frame_of_point)
    for c, idx in groups:
        ob = empties.animated_empty(character_name(take.name, c), coll, frame_of_point[idx], located[idx], frames,
                                    display_type="PLAIN_AXES", size=display_size, role="character_marker",
                                    take_collection=take, bake=empties.should_bake(session.n_frames))
        ob["ropemocap_trajectory"] = c
    return coll, len(groups), int(np.count_nonzero(track == -1))


def remove(take) -> int:
    """Delete the take's character objects (the panel's Character Empties switched off)."""
    return tags.remove_owned(ROLES, take)

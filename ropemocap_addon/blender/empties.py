"""Animated empties from trajectories: one object per trajectory, keyed in bulk.

Shared by the import (one empty per fragment), the rope build (one per trace)
and the character build (one per trajectory). An empty is visible only on
the frames where its trajectory has a sample: ``hide_viewport`` and
``hide_render`` are keyed with CONSTANT interpolation at the transitions
only, so an absent marker is never left standing at its last place.
"""

from __future__ import annotations

import bpy
import numpy as np

from . import anim_keys, made, tags

#: takes longer than this many frames (about 3 minutes at 120 Hz) keep their marker empties' motion as
#: baked samples, not keys (anim_keys.bake: a fifth of the memory, twice over, for the same playback)
BAKE_ABOVE_FRAMES = 20000


def should_bake(n_frames: int) -> bool:
    return int(n_frames) > BAKE_ABOVE_FRAMES


def group_by_trajectory(trajectory_ids, frame_index):
    """Split points by trajectory.

    `trajectory_ids`, `frame_index`: (N,) ints per point (id < 0 = none).
    Returns a list of (id, point_indices) with point_indices sorted by frame and
    one point per frame (a trajectory's second point in one frame is dropped),
    ordered by id.
    """
    trajectory_ids = np.asarray(trajectory_ids, dtype=np.int64)
    frame_index = np.asarray(frame_index, dtype=np.int64)
    valid = np.flatnonzero(trajectory_ids >= 0)
    # one stable sort on a combined key (id major, frame minor) is much faster than lexsort
    span = int(frame_index.max()) + 1 if len(frame_index) else 1
    key = trajectory_ids[valid] * span + frame_index[valid]
    order_in_valid = np.argsort(key, kind="stable")
    order = valid[order_in_valid]
    key = key[order_in_valid]
    keep = np.r_[True, key[1:] != key[:-1]] if len(key) else np.zeros(0, bool)
    order = order[keep]
    ids = trajectory_ids[order]
    starts = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]]) if len(ids) else np.zeros(0, np.int64)
    ends = np.r_[starts[1:], len(ids)]
    return [(int(ids[s]), order[s:e]) for s, e in zip(starts, ends, strict=True)]


def visibility_keys(frame_index, scene_frames):
    """Keys that hide an empty wherever its trajectory has no sample.

    `frame_index`: (K,) sorted unique take frame indices where it has one;
    `scene_frames`: (F,) scene frame of each take frame.
    Returns (frames, hidden): (J,) scene frames and 0/1 values for CONSTANT keys
    at each transition (shown at a run's first frame, hidden at the frame after
    its last), plus a hidden key at the take's first frame when the first run
    starts later.
    """
    frame_index = np.asarray(frame_index, dtype=np.int64)
    scene_frames = np.asarray(scene_frames, dtype=np.int64)
    if len(frame_index) == 0:
        return np.array([scene_frames[0] if len(scene_frames) else 0]), np.array([1])
    breaks = np.flatnonzero(np.diff(frame_index) > 1)
    run_starts = np.r_[frame_index[0], frame_index[breaks + 1]]
    run_ends = np.r_[frame_index[breaks], frame_index[-1]]
    n_frames = len(scene_frames)
    after = np.where(run_ends + 1 < n_frames, scene_frames[np.minimum(run_ends + 1, n_frames - 1)],
                     scene_frames[run_ends] + 1)
    frames = np.empty(2 * len(run_starts), dtype=np.int64)
    hidden = np.empty(2 * len(run_starts), dtype=np.int64)
    frames[0::2] = scene_frames[run_starts]
    hidden[0::2] = 0
    frames[1::2] = after
    hidden[1::2] = 1
    if run_starts[0] > 0:
        frames = np.r_[scene_frames[0], frames]
        hidden = np.r_[1, hidden]
    return frames, hidden


def animated_empty(name, collection, frame_index, locations, scene_frames, *, display_type="SPHERE",
                   size=0.02, role="marker", take_collection=None, current_frame=None, bake=False):
    """A new empty in `collection` following `locations` and hidden where absent.

    `frame_index`: (K,) sorted unique take frame indices; `locations`: (K, 3)
    Blender metres, Z-up; `scene_frames`: (F,) scene frame per take frame.
    Location keys are LINEAR (in-between frames of a sub-frame render are
    interpolated, not snapped). `current_frame` (scene frame): the empty's
    un-animated visibility and location are set to that frame's, so the scene
    is right before the next frame change re-evaluates the animation. `bake`:
    the location keys become baked samples over the empty's frames (long takes,
    see BAKE_ABOVE_FRAMES).
    """
    ob = bpy.data.objects.new(name, None)
    ob.empty_display_type = display_type
    ob.empty_display_size = size
    tags.tag(ob, role, take_collection)
    collection.objects.link(ob)
    return animate(ob, frame_index, locations, scene_frames, role=role, take_collection=take_collection,
                   current_frame=current_frame, bake=bake)


def animate(ob, frame_index, locations, scene_frames, *, role="marker", take_collection=None, current_frame=None,
            bake=False):
    """Key `ob` (an empty, new or made by an earlier run) to follow `locations` as :func:`animated_empty`
    describes. The action an earlier run made for it is emptied and keyed again (one that something else
    uses too, a user's copy of the object, is let go: :func:`release_action`). Emptied, not replaced:
    removing the action and making a new one crashes Blender 4.2 at the scene evaluation after the next
    undo step. Everything else about the
    object (its name, parent, children, constraints, collections) is left as it is."""
    adt = ob.animation_data
    action = adt.action if adt is not None else None
    if action is not None and action.users == 1 and tags.role_of(action) is not None:
        curves = anim_keys.fcurves_of(ob)
        for fc in list(curves):
            curves.remove(fc)
    else:
        release_action(ob)
    name = ob.name
    frames = np.asarray(scene_frames)[frame_index]
    f_vis, hidden = visibility_keys(frame_index, scene_frames)
    if len(frames):
        now = frames[0] if current_frame is None else current_frame
        at = max(0, int(np.searchsorted(frames, now, side="right")) - 1)
        ob.location = tuple(float(v) for v in locations[at])
        ob.hide_viewport = ob.hide_render = bool(hidden[max(0, int(np.searchsorted(f_vis, now, side="right")) - 1)])
    location = anim_keys.key_vector(ob, "location", frames, locations, interpolation="LINEAR",
                                    group="Object Transforms", action_name=f"{name}Action")
    if bake and len(frames):
        anim_keys.bake(location, frames[0], frames[-1])
    for path in ("hide_viewport", "hide_render"):
        anim_keys.key_property(ob, path, f_vis, hidden, interpolation="CONSTANT", group="Visibility")
    action = ob.animation_data.action
    tags.tag(action, role, take_collection)
    return ob


def release_action(ob) -> None:
    """Unassign `ob`'s action; delete it when nothing else uses it and the add-on made it, otherwise (a
    user's copy of the object shares it) leave it to the user, untagged."""
    adt = ob.animation_data
    action = adt.action if adt is not None else None
    if action is None:
        return
    adt.action = None
    if action.users == 0 and tags.role_of(action) is not None:
        bpy.data.actions.remove(action)
    elif tags.role_of(action) is not None:
        made.untag(action)

"""Rope ends in the hands: which end a hand holds, and the rope's end following that hand bone.

An end counts as held when its end trace stays within a radius of a hand bone
for most of the take (:func:`find_rope_holds`, core.align.find_hand_holds).
The rope's end object (rope_ends.py: where the rope carries on past its end
marker) then follows the hand: an empty "<end> Hold" is parented to the hand
bone at one **constant** offset, found from the take as the point fixed in
the hand that best follows where the rope's end was (core.rigid.fixed_point:
the mean of its path seen from the hand), and the end object gets a Copy
Location constraint "Hold" onto it, its influence keyed 1 while held and 0
elsewhere (CONSTANT keys at the changes only). The trace empties keep their
tracked keys: the rope runs from the last marker into the fist.

Held frames are the frames within the radius, with holds and releases shorter
than `min_run` frames ignored (a flicker of the distance is not a release).
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Matrix, Vector

from ..core import align, rigid
from . import anim_keys, tags
from .pose_sampling import evaluating_only, object_paths, sample_bone_heads

HOLD = "Hold"  # the constraint's name on a held rope end
#: at most this many held frames are sampled to find the hand's offset (a mean: more changes nothing)
MAX_SAMPLES = 600


@dataclass
class Attachment:
    rope_end: str  #: the name of the object that follows the hand (the rope's end)
    bone: str  #: the hand bone it follows
    fraction: float  #: share of the take the end was within the radius of the hand
    mean_distance_m: float


def hand_bones(armature) -> list[str]:
    names = [b.name for b in armature.data.bones]
    return [names[i] for i in align.pick_joints(names, align.HAND_WORDS)]


def find_rope_holds(context, armature, rope_ends, frames, *, radius_m: float | None = None,
                    min_fraction: float = 0.6, rope_paths=None, neighbours=None):
    """Which rope end objects stay within a radius of a hand bone for most of the take.

    rope_ends: objects (usually the first and last rope trace); frames: scene
    frames to compare at; rope_paths: optional (len(frames), E, 3) known
    positions (otherwise sampled from the objects). radius_m: metres, or
    None: per end from the rope (:func:`ropemocap_addon.core.align.hold_radius`
    with `neighbours`, the trace next to each end; without them, a hand's
    reach plus 20 cm). Returns a list of (rope end object, bone name, HandHold).
    """
    hands = hand_bones(armature)
    if not hands or not rope_ends:
        return []
    scene = context.scene
    hand_paths = sample_bone_heads(scene, armature, hands, frames)
    if rope_paths is None:
        rope_paths = object_paths(scene, rope_ends, frames)
    if radius_m is None and neighbours:
        radius_m = align.hold_radius(rope_paths, object_paths(scene, neighbours, frames))
    elif radius_m is None:
        radius_m = align.HAND_REACH_M + 0.2
    holds = align.find_hand_holds(rope_paths, hand_paths, radius=radius_m, min_fraction=min_fraction)
    return [(rope_ends[h.rope_end], hands[h.hand], h) for h in holds]


def hold_end(context, end, armature, bone_name, frames, held=None, take=None):
    """Make `end` follow `bone_name` (at one constant offset) on the held frames.

    frames: (G,) scene frames; held: (G,) bool (None: all). Returns (the hold
    empty, (S,) metres between where the end was and the hand's point at the
    sampled held frames).
    """
    frames = np.asarray(frames)
    held = np.ones(len(frames), dtype=bool) if held is None else np.asarray(held, dtype=bool)
    release(end)  # measure where the end is by itself, not an old hold
    sampled = frames[held][np.unique(np.linspace(0, held.sum() - 1, min(MAX_SAMPLES, int(held.sum()))).round()
                                     .astype(np.int64))]
    scene = context.scene
    frame_before = scene.frame_current
    pb = armature.pose.bones[bone_name]
    tail = Matrix.Translation((0.0, pb.bone.length, 0.0))
    spaces, where = [], []
    with evaluating_only(scene, [end, armature]):
        for frame in sampled:
            scene.frame_set(int(frame))
            # bone-parented children sit at the bone's tail: child world = arm @ pose @ T(0, length, 0) @ local
            spaces.append(np.array(armature.matrix_world @ pb.matrix @ tail))
            where.append(np.array(end.matrix_world.translation))
        scene.frame_set(frame_before)
    offset, distances = rigid.fixed_point(np.array(spaces), np.array(where))
    hold = bpy.data.objects.new(f"{end.name} {HOLD}", None)
    hold.empty_display_type = 'SPHERE'
    hold.empty_display_size = 0.015
    tags.tag(hold, "rope_hold", take)
    for coll in end.users_collection:
        coll.objects.link(hold)
    hold.parent = armature
    hold.parent_type = 'BONE'
    hold.parent_bone = bone_name
    hold.matrix_parent_inverse = Matrix.Identity(4)
    hold.location = Vector(offset)  # constant: no keys
    con = end.constraints.new('COPY_LOCATION')
    con.name = HOLD
    con.target = hold
    if not held.all():
        change = np.r_[True, held[1:] != held[:-1]]
        fc = anim_keys.new_fcurve(end, f'constraints["{HOLD}"].influence', 0, group="Rope Mocap")
        anim_keys.set_keys(fc, frames[change], held[change].astype(np.float32), interpolation="CONSTANT")
    return hold, distances


def release(end) -> None:
    """Remove a hold from a rope end (its constraint and influence keys)."""
    for con in [c for c in end.constraints if c.name == HOLD]:
        end.constraints.remove(con)
    fc = anim_keys.find_fcurve(end, f'constraints["{HOLD}"].influence', 0)
    if fc is not None:
        fc.keyframe_points.clear()


def attach_rope_ends(context, armature, rope_ends, frames, *, radius_m: float | None = None,
                     min_fraction: float = 0.6, min_run: int = 30, rope_paths=None, neighbours=None, report=None,
                     take=None, held_objects=None) -> list[Attachment]:
    """Make every rope end held by a hand (see :func:`find_rope_holds`) follow that hand, while held.

    rope_ends: the objects whose paths say whether a hand holds them (the end
    traces); held_objects: what follows the hand, one per rope end (the rope's
    end objects; default: `rope_ends` themselves).
    """
    held_objects = list(held_objects) if held_objects is not None else list(rope_ends)
    attached = []
    for rope_end, bone, hold in find_rope_holds(context, armature, rope_ends, frames, radius_m=radius_m,
                                                min_fraction=min_fraction, rope_paths=rope_paths,
                                                neighbours=neighbours):
        held = align.clean_runs(hold.near, min_run)
        if not held.any():  # only brief holds, each shorter than min_run
            continue
        end = held_objects[list(rope_ends).index(rope_end)]
        _hold, distances = hold_end(context, end, armature, bone, frames, held=held, take=take)
        attached.append(Attachment(end.name, bone, hold.fraction, hold.mean_distance))
        if report is not None:
            report({'INFO'}, f"{end.name} follows {bone} ({rope_end.name} within {hold.radius * 100:.0f} cm of it "
                             f"for {hold.fraction:.0%} of the take; the hand's point is "
                             f"{np.mean(distances) * 1000:.0f} mm from the rope's straight end on average)")
    if not attached and report is not None:
        within = "its hold radius" if radius_m is None else f"{radius_m * 100:g} cm"
        report({'WARNING'}, f"no rope end stays within {within} of a hand for {min_fraction:.0%} "
                            "of the take: nothing attached")
    return attached


def remove_holds(take) -> None:
    """Delete the take's hold empties and release its rope ends (and, from older files, its traces)."""
    for ob in [ob for ob in bpy.data.objects if tags.role_of(ob) == "rope_hold" and tags.take_of(ob) == take]:
        bpy.data.objects.remove(ob)
    for ob in bpy.data.objects:
        if tags.role_of(ob) in ("rope_end", "rope_trace") and tags.take_of(ob) == take:
            release(ob)

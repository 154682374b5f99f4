"""Character markers named after the bone they ride: "LeftWrist", "LeftWrist.001", ...

Once a solved skeleton is aligned with the take, each character trajectory
(build_character: "<take> Character 001" ...) is compared with every bone: a
skin marker rides one bone rigidly, so seen from that bone its path stays at
one point (core.rigid.rider_residuals: the RMS distance from the best fixed
point). A trajectory whose best bone fits within MAX_RESIDUAL_M is renamed
after it (several on one bone: "Bone", "Bone.001", ... from the best fit on)
and carries ``ropemocap_bone`` and ``ropemocap_residual_m``; the others keep
their number. Bones that never bend against each other in the take fit
equally: the one whose segment the marker sits nearest is taken. Running it
again starts from the numbers.
"""

from __future__ import annotations

import numpy as np

from ..core import rigid
from . import build_character, tags
from .pose_sampling import sample_bone_world_matrices

#: a marker rides a bone when its path stays this close to one point in the bone's space (metres):
#: skin slides over a real bone by a centimetre or so
MAX_RESIDUAL_M = 0.02
#: frames compared per trajectory (spread over its own frames): the fit is a mean, a few dozen decide it
FRAMES_PER_MARKER = 40
#: a trajectory seen on fewer frames than this keeps its number (a handful of frames fits any bone)
MIN_FRAMES = 12
#: frames whose presence is read at once (a ten-minute take's whole (G, C, 3) NaN mask is 60 MB)
SEEN_BLOCK = 4096
PROP_BONE = "ropemocap_bone"
PROP_RESIDUAL = "ropemocap_residual_m"


def character_objects(take) -> dict:
    """{trajectory id: character marker empty} of a take."""
    import bpy

    return {int(ob["ropemocap_trajectory"]): ob for ob in bpy.data.objects
            if tags.role_of(ob) == "character_marker" and tags.take_of(ob) == take and "ropemocap_trajectory" in ob}


def name_after_bones(context, take, armature, markers, frames, max_residual_m: float = MAX_RESIDUAL_M):
    """Rename the take's character empties after the bones they ride; returns {empty name: residual m}
    of those named.

    markers: (G, C, 3) trajectory c's path (Blender metres, NaN where absent)
    at the scene frames `frames` (G,), the armature already aligned.
    """
    markers = np.asarray(markers)  # float32 or float64, not copied (a long take's are hundreds of MB)
    frames = np.asarray(frames)
    seen = np.empty(markers.shape[:2], dtype=bool)  # (G, C), a block of frames at a time: no (G, C, 3) mask
    for lo in range(0, len(markers), SEEN_BLOCK):
        seen[lo:lo + SEEN_BLOCK] = np.isfinite(markers[lo:lo + SEEN_BLOCK]).all(axis=2)
    picks = []  # per trajectory: up to FRAMES_PER_MARKER of its frames, spread over them
    for c in range(markers.shape[1]):
        where = np.flatnonzero(seen[:, c])
        picks.append(where[np.unique(np.linspace(0, len(where) - 1, min(FRAMES_PER_MARKER, len(where)))
                                     .round().astype(np.int64))] if len(where) >= MIN_FRAMES else where[:0])
    union = np.unique(np.concatenate(picks)) if picks else np.zeros(0, np.int64)
    bones = [pb.name for pb in armature.pose.bones]
    lengths = [pb.bone.length for pb in armature.pose.bones]
    matrices = sample_bone_world_matrices(context.scene, armature, frames[union])  # (U, B, 4, 4)
    residuals = np.full((markers.shape[1], len(bones)), np.inf)
    distances = np.full_like(residuals, np.inf)
    for c, pick in enumerate(picks):
        if len(pick):
            rows = np.searchsorted(union, pick)
            residuals[c] = rigid.rider_residuals(matrices[rows], markers[pick, c:c + 1])[0]
            distances[c] = rigid.segment_distances(matrices[rows], lengths, markers[pick, c:c + 1])[0]
    names, fit, best = rigid.rider_names(bones, residuals, max_residual_m, distances=distances)
    objects = character_objects(take)
    for c, ob in objects.items():  # back to the numbers first, so a second run names from scratch
        ob.name = build_character.character_name(take.name, c)
        for prop in (PROP_BONE, PROP_RESIDUAL):
            if prop in ob:
                del ob[prop]
    named = {}
    for c in sorted(objects, key=lambda c: fit[c] if c < len(fit) else np.inf):
        if c >= len(names) or names[c] is None:
            continue
        ob = objects[c]
        ob.name = names[c]
        ob[PROP_BONE] = bones[int(best[c])]
        ob[PROP_RESIDUAL] = float(fit[c])
        named[ob.name] = float(fit[c])
    return named

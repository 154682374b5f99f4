"""Which empty shows which fragment: one empty per fragment, or empties reused over time.

A capture system breaks one physical marker into many fragment IDs ("Unlabeled
1036", then "Unlabeled 1207" after an occlusion...), so a ten-minute take can
have thousands of fragments but only ~60 at any moment. Blender's cost per
object (the first evaluation and every frame of playback) grows with the
object count, so the import can *reuse* an empty ("slot") for fragments that
never overlap in time, with at least one hidden frame between them so the
viewport never shows one empty jumping from one marker to another.

Each marker empty carries ``ropemocap_lane`` (its slot number); the stored
session keeps the slot of every fragment, so the fragment an empty shows at a
frame is always known (the lasso selection needs exactly that). With one empty
per fragment the slot of fragment i is simply i.
"""

from __future__ import annotations

import heapq

import numpy as np

from . import tags


def fragment_spans(fragment_ids, frame_index, n_fragments):
    """(T,) first and (T,) last frame index of every fragment; -1 for a fragment with no sample."""
    ids = np.asarray(fragment_ids, dtype=np.int64)
    frames = np.asarray(frame_index, dtype=np.int64)
    ok = ids >= 0
    first = np.full(n_fragments, np.iinfo(np.int64).max, dtype=np.int64)
    last = np.full(n_fragments, -1, dtype=np.int64)
    np.minimum.at(first, ids[ok], frames[ok])
    np.maximum.at(last, ids[ok], frames[ok])
    first[last < 0] = -1
    return first, last


def pack(first, last, min_gap: int = 1):
    """(T,) int32 slot per fragment so that fragments sharing a slot never overlap in time.

    `first`, `last`: (T,) frame index spans (-1 = no sample, gets slot -1).
    Two fragments share a slot only with at least `min_gap` frames between
    them. Greedy by start frame, reusing the slot free for longest: optimal in
    the number of slots for interval graphs (it equals the most fragments
    alive at once, when min_gap is 0).
    """
    first = np.asarray(first, dtype=np.int64)
    last = np.asarray(last, dtype=np.int64)
    lanes = np.full(len(first), -1, dtype=np.int32)
    free: list[tuple[int, int]] = []  # (first frame index the slot may take again, slot)
    n_slots = 0
    for i in np.flatnonzero(last >= 0)[np.argsort(first[last >= 0], kind="stable")]:
        if free and free[0][0] <= first[i]:
            _, slot = heapq.heappop(free)
        else:
            slot = n_slots
            n_slots += 1
        lanes[i] = slot
        heapq.heappush(free, (int(last[i]) + 1 + min_gap, slot))
    return lanes


def objects_by_lane(take) -> dict:
    """{slot: marker empty} for a take."""
    return {int(ob["ropemocap_lane"]): ob for ob in take.objects
            if tags.role_of(ob) == "marker" and "ropemocap_lane" in ob}


def fragment_at(session, lanes, k: int) -> dict:
    """{slot: fragment id} of the fragments present at frame index k."""
    lo, hi = int(session.offsets[k]), int(session.offsets[k + 1])
    return {int(lanes[i]): int(i) for i in session.fragment_ids[lo:hi] if i >= 0}


def empties_showing(take, session, lanes, names, k: int):
    """The marker empties showing the fragments `names` at frame index k (None where absent), in order."""
    by_lane = objects_by_lane(take)
    index = {n: i for i, n in enumerate(session.fragment_names)}
    here = set(fragment_at(session, lanes, k).values())
    out = []
    for n in names:
        i = index.get(n)
        out.append(by_lane.get(int(lanes[i])) if i is not None and i in here else None)
    return out

"""Link un-labelled points into short trajectories, frame to frame.

Some formats give every frame's points with no ID at all (a "long" CSV of
frame, x, y, z). Blender needs one object per trajectory, so before import
we join each point to the point of the previous frame it most plausibly
continues: a *mutual* nearest neighbour of its predicted position (constant
velocity from the last two samples) within `max_step`. Anything ambiguous
starts a new trajectory: short, certain pieces are what a fragmenting
capture system gives too, and the tracker does the real identity work.

Pure numpy; no bpy.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .session import Session

#: Fastest marker speed we link across one frame when no max_step is given
#: (a jump-rope tip reaches about 10 m/s; faster points simply start new pieces).
DEFAULT_MAX_SPEED_M_S = 12.0


def default_max_step(session: Session) -> float:
    """Largest distance (file units) a point may move between two frames and stay linked."""
    return DEFAULT_MAX_SPEED_M_S / session.fps / session.metres_per_unit


def link_points(session: Session, max_step: float | None = None) -> np.ndarray:
    """(N,) int32 trajectory id per point of `session` (0..T-1, by first appearance).

    `max_step`: file units; a point farther than this from its predicted
    position starts a new trajectory. Two points of one frame never share an id.
    """
    if max_step is None:
        max_step = default_max_step(session)
    n = session.n_points
    ids = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return ids.astype(np.int32)
    pts = session.points.astype(np.float64)
    offsets = session.offsets
    next_id = 0
    prev_idx = np.zeros(0, dtype=np.int64)  # indices into points of the previous frame
    prev_vel = np.zeros((0, 3))
    limit2 = float(max_step) ** 2
    for k in range(session.n_frames):
        lo, hi = int(offsets[k]), int(offsets[k + 1])
        cur = pts[lo:hi]
        q = hi - lo
        cur_ids = np.full(q, -1, dtype=np.int64)
        cur_vel = np.zeros((q, 3))
        if q and len(prev_idx):
            predicted = pts[prev_idx] + prev_vel  # (P, 3)
            d2 = ((predicted[:, None, :] - cur[None, :, :]) ** 2).sum(axis=2)  # (P, q)
            best_cur = d2.argmin(axis=1)  # per previous point
            best_prev = d2.argmin(axis=0)  # per current point
            p_rows = np.arange(len(prev_idx))
            mutual = best_prev[best_cur] == p_rows
            close = d2[p_rows, best_cur] <= limit2
            take = mutual & close
            src = p_rows[take]
            dst = best_cur[take]
            cur_ids[dst] = ids[prev_idx[src]]
            cur_vel[dst] = cur[dst] - pts[prev_idx[src]]
        new = cur_ids < 0
        count = int(new.sum())
        cur_ids[new] = np.arange(next_id, next_id + count)
        next_id += count
        ids[lo:hi] = cur_ids
        prev_idx = np.arange(lo, hi)
        prev_vel = cur_vel
    return ids.astype(np.int32)


def with_linked_fragments(session: Session, max_step: float | None = None, prefix: str = "Track") -> Session:
    """A copy of `session` whose fragment IDs are the linked trajectories, named "<prefix> 1", ...

    Sessions that already carry IDs are returned unchanged, except points
    without an ID (-1), which are linked among themselves and get new names.
    """
    if session.fragment_ids is not None and not np.any(session.fragment_ids < 0):
        return session
    if session.fragment_ids is None:
        ids = link_points(session, max_step)
        names = [f"{prefix} {i + 1}" for i in range(int(ids.max()) + 1 if len(ids) else 0)]
        return dataclasses.replace(session, fragment_ids=ids, fragment_names=names,
                                   warnings=list(session.warnings))
    # Mixed: link only the points that have no ID, as a session of their own.
    unnamed = session.fragment_ids < 0
    frame_of = session.point_frame_index
    counts = np.bincount(frame_of[unnamed], minlength=session.n_frames)
    offsets = np.zeros(session.n_frames + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
    sub = Session(points=session.points[unnamed], offsets=offsets, frame_numbers=session.frame_numbers,
                  fps=session.fps, units=session.units, up_axis=session.up_axis)
    sub_ids = link_points(sub, max_step)
    taken = set(session.fragment_names)
    names = list(session.fragment_names)
    base = len(names)
    extra = []
    for i in range(int(sub_ids.max()) + 1):
        name = f"{prefix} {i + 1}"
        while name in taken:
            name += "'"
        extra.append(name)
    ids = session.fragment_ids.copy()
    ids[unnamed] = sub_ids + base
    return dataclasses.replace(session, fragment_ids=ids, fragment_names=names + extra,
                               warnings=list(session.warnings))

"""A small hand-made capture with a known rope, for the Blender tests (no bpy here).

8 rope markers 100 mm apart hang from a fixed point at 1.5 m (Motive style:
millimetres, Y up); still for the first 60 frames, then the rope swings as a
rigid pendulum in the x-y plane. Rope marker 5 is occluded on frames
120-125 (so the tracker must invent it there). Every rope marker's fragment
ID changes at frame 150 (capture systems fragment IDs), two character markers
walk along z 1 m away, and one still noise point sits on the floor.
"""

from __future__ import annotations

import numpy as np

from ropemocap_addon.core.session import Session

N_ROPE = 8
SPACING_MM = 100.0
TOP_MM = np.array([0.0, 1500.0, 0.0])
N_FRAMES = 200
FPS = 120.0
GAP = (5, range(120, 126))  # (rope marker, frames where it is occluded)


def rope_positions():
    """(F, 8, 3) mm, Y-up: the rope's true marker positions; marker 0 is the top one."""
    t = np.arange(N_FRAMES) / FPS
    angle = np.where(np.arange(N_FRAMES) < 60, 0.0, 0.35 * np.sin(2.5 * (t - 60 / FPS)))
    down = np.stack([np.sin(angle), -np.cos(angle), np.zeros_like(angle)], axis=1)  # (F, 3)
    dist = SPACING_MM * (np.arange(N_ROPE) + 1)
    return TOP_MM[None, None, :] + down[:, None, :] * dist[None, :, None]


def character_positions():
    t = np.arange(N_FRAMES) / FPS
    a = np.stack([np.full_like(t, 1000.0), np.full_like(t, 1000.0), -300 + 200 * t], axis=1)
    b = np.stack([np.full_like(t, -900.0), 900 + 50 * np.sin(3 * t), 400 * np.cos(t)], axis=1)
    return np.stack([a, b], axis=1)  # (F, 2, 3)


def make_session():
    """(session, rope truth (F, 8, 3) mm, names of the rope fragments at frame 0)."""
    rope = rope_positions()
    char = character_positions()
    frames, names = [], []
    for k in range(N_FRAMES):
        pts, nm = [], []
        for j in range(N_ROPE):
            if j == GAP[0] and k in GAP[1]:
                continue
            pts.append(rope[k, j])
            nm.append(f"Unlabeled {1000 + j}" if k < 150 else f"Unlabeled {2000 + j}")
        for c in range(2):
            pts.append(char[k, c])
            nm.append(f"Unlabeled {3000 + c}")
        pts.append([300.0, 0.0, 700.0])
        nm.append("Unlabeled 4000")
        order = np.random.default_rng(k).permutation(len(pts))  # un-indexed: any order per frame
        frames.append(np.array(pts)[order])
        names.append([nm[i] for i in order])
    session = Session.from_frames(frames, frame_numbers=np.arange(N_FRAMES), fps=FPS, names=names, units="mm",
                                  up_axis="Y", source="rope_scene", metadata={"take": "Rope Scene"})
    return session, rope, [f"Unlabeled {1000 + j}" for j in range(N_ROPE)]

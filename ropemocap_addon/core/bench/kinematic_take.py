"""A cheap kinematic jump-rope take with ground truth, for the tracker's tests and benchmark.

Not physics (that is core.synth): a rope of R markers whose shape turns rigidly
about the axis between the two handles (so the marker spacing is exact at any
speed), idle for the first `idle_seconds`, then spinning up to `turns_per_second`.
The character is `n_character` markers around a body that bobs up and down and
swings its limbs; the two hand markers sit next to the rope's end markers.
Each marker is occluded now and then (gaps of `gap_frames` frames at
`gaps_per_second`), and every visible run gets its own fragment ID, as
Motive's "Unlabeled NNNN" do. Ghost points (short-lived reflections) appear
near the rope. Coordinates are Y-up, in `units`.

It is fast enough for a one-hour 120 fps take (432,000 frames) in a few seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..session import UNIT_TO_METRES, Session


@dataclass
class KinematicTruth:
    """Ground truth. F frames, R rope markers, N points of the session."""

    rope: np.ndarray  # (F, R, 3) float32 true rope marker positions, file units
    point_kind: np.ndarray  # (N,) int8: 0 rope, 1 character, 2 ghost
    point_marker: np.ndarray  # (N,) int32: rope/character marker index, -1 for ghosts
    idle_frame: int  # a frame number where the rope hangs still
    rope_names_at_idle: list  # fragment names of the rope markers at idle_frame, rope order (top end first)
    rest_spacing_m: float


def make_take(seconds: float = 5.0, fps: float = 120.0, n_rope: int = 14, n_character: int = 44,
              spacing_m: float = 0.15, gaps_per_second: float = 0.25, gap_frames: tuple = (2, 25),
              ghosts_per_second: float = 2.0, idle_seconds: float = 0.5, turns_per_second: float = 2.0,
              seed: int = 0, units: str = "mm", fragment_ids: bool = True):
    """-> (Session, KinematicTruth). ~n_rope + n_character + a few ghosts points per frame."""
    rng = np.random.default_rng(seed)
    n_frames = int(round(seconds * fps))
    t = np.arange(n_frames) / fps
    scale = 1.0 / UNIT_TO_METRES[units]
    # --- rope: equal chords in the (x, r) plane (x along the handle axis, r away from it),
    # directions turning from +phi0 to -phi0 so the ends sit on the axis 2*half apart.
    half = 0.35
    n_seg = n_rope - 1
    frac = (np.arange(n_seg) + 0.5) / n_seg
    lo_phi, hi_phi = 0.0, np.pi / 2
    for _ in range(60):  # bisection on phi0 so that the x extent is 2*half
        phi0 = 0.5 * (lo_phi + hi_phi)
        extent = spacing_m * np.cos(phi0 * (1 - 2 * frac)).sum()
        lo_phi, hi_phi = (phi0, hi_phi) if extent > 2 * half else (lo_phi, phi0)
    phi = phi0 * (1 - 2 * frac)
    x = np.concatenate(([0.0], np.cumsum(spacing_m * np.cos(phi)))) - half
    r = np.concatenate(([0.0], np.cumsum(spacing_m * np.sin(phi))))
    tilt = 0.03 * (1 - np.linspace(0, 1, n_rope))  # handle 0 is 3 cm higher: trace 0 is rope marker 0
    idle = t < idle_seconds
    spin = np.clip((t - idle_seconds) / 1.0, 0, 1)  # one second to spin up
    omega = 2 * np.pi * turns_per_second
    theta = -np.pi / 2 + np.cumsum(omega * spin) / fps  # -π/2 = hanging straight down
    theta[idle] = -np.pi / 2
    bob = 0.05 * np.sin(2 * np.pi * 2 * t) * (~idle)
    centre = np.stack([0.2 * np.sin(0.3 * t), 1.4 + bob, 0.1 * np.cos(0.2 * t)], 1)
    rope = np.empty((n_frames, n_rope, 3), dtype=np.float64)
    rope[:, :, 0] = centre[:, None, 0] + x[None, :]
    rope[:, :, 1] = centre[:, None, 1] + r[None, :] * np.sin(theta)[:, None] + tilt[None, :]
    rope[:, :, 2] = centre[:, None, 2] + r[None, :] * np.cos(theta)[:, None]
    # slight idle sway so "still" is realistic
    rope += rng.normal(0, 0.0008, rope.shape)
    # --- character: a body behind the rope, bobbing; two hand markers next to the rope ends
    body = centre + np.array([0.0, 0.0, -0.05])
    offs = rng.normal(0, 1, (n_character, 3)) * np.array([0.18, 0.45, 0.12]) + np.array([0, 0.0, 0])
    phase = rng.uniform(0, 2 * np.pi, n_character)
    amp = rng.uniform(0.0, 0.08, n_character)
    swing = np.sin(2 * np.pi * 1.0 * t[:, None, None] + phase[None, :, None]) * (~idle)[:, None, None]
    char = body[:, None, :] + offs[None] + amp[None, :, None] * swing
    char[:, 0] = rope[:, 0] + np.array([-0.05, 0.02, 0.0])  # hands next to the handles
    char[:, 1] = rope[:, -1] + np.array([0.05, 0.02, 0.0])
    markers = np.concatenate([rope, char], axis=1)  # (F, M, 3)
    m_total = markers.shape[1]
    visible = np.ones((n_frames, m_total), dtype=bool)
    n_gaps = rng.poisson(gaps_per_second * seconds * m_total)
    g_m = rng.integers(0, m_total, n_gaps)
    g_s = rng.integers(0, n_frames, n_gaps)
    g_l = rng.integers(gap_frames[0], gap_frames[1] + 1, n_gaps)
    idle_frames = int(idle_seconds * fps)
    for m, a, ln in zip(g_m, g_s, g_l, strict=True):
        if a < idle_frames + 5:
            continue  # keep the idle phase clean so the init has the whole rope
        visible[a:a + ln, m] = False
    # ghosts: short reflections near the rope
    n_ghost_cols = 4
    ghosts = np.full((n_frames, n_ghost_cols, 3), np.nan)
    n_g = rng.poisson(ghosts_per_second * seconds)
    for _ in range(n_g):
        a = int(rng.integers(idle_frames + 5, max(idle_frames + 6, n_frames)))
        ln = int(rng.integers(1, 6))
        c = int(rng.integers(0, n_ghost_cols))
        j = int(rng.integers(0, n_rope))
        ghosts[a:a + ln, c] = rope[a:a + ln, j] + rng.normal(0, 0.06, 3)
    gvis = np.isfinite(ghosts[:, :, 0])
    all_pos = np.concatenate([markers, np.nan_to_num(ghosts)], axis=1)
    all_vis = np.concatenate([visible, gvis], axis=1)
    kind_col = np.concatenate([np.zeros(n_rope), np.ones(n_character), np.full(n_ghost_cols, 2)]).astype(np.int8)
    marker_col = np.concatenate([np.arange(n_rope), np.arange(n_character), np.full(n_ghost_cols, -1)]).astype(np.int32)
    # shuffle column order per take so rope markers are not first in every frame
    perm = rng.permutation(all_pos.shape[1])
    all_pos, all_vis, kind_col, marker_col = all_pos[:, perm], all_vis[:, perm], kind_col[perm], marker_col[perm]
    points = (all_pos[all_vis] * scale).astype(np.float32)
    offsets = np.zeros(n_frames + 1, dtype=np.int64)
    np.cumsum(all_vis.sum(axis=1), out=offsets[1:])
    ncol = all_pos.shape[1]
    col = np.broadcast_to(np.arange(ncol), all_vis.shape)[all_vis]
    fids = None
    names: list[str] = []
    if fragment_ids:
        prev = np.vstack([np.zeros((1, ncol), bool), all_vis[:-1]])
        starts = all_vis & ~prev
        run = (np.cumsum(starts.T.ravel()).reshape(ncol, n_frames).T - 1)
        fids = run[all_vis].astype(np.int32)
        names = [f"Unlabeled {1000 + i}" for i in range(int(starts.sum()))]
    session = Session(points=points, offsets=offsets, frame_numbers=np.arange(n_frames), fps=fps, units=units,
                      up_axis="Y", fragment_ids=fids, fragment_names=names, source="kinematic_take")
    idle_frame = idle_frames // 2
    names_idle = []
    if fragment_ids:
        rope_cols = [int(np.flatnonzero((kind_col == 0) & (marker_col == j))[0]) for j in range(n_rope)]
        for c in rope_cols:
            names_idle.append(names[int(run[idle_frame, c])])
    truth = KinematicTruth(rope=(rope * scale).astype(np.float32), point_kind=kind_col[col],
                           point_marker=marker_col[col], idle_frame=idle_frame, rope_names_at_idle=names_idle,
                           rest_spacing_m=spacing_m)
    return session, truth

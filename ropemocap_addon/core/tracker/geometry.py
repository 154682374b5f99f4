"""Small geometric helpers shared by the tracking stages."""

from __future__ import annotations

import numpy as np


def chain_frame(p: np.ndarray):
    """(n, 3, 3) points A, B, C along a chain -> (n, 3, 3) orthonormal frames (rows e1, e2, e3):
    e1 along B->A, e2 the bend (C->B without its e1 part), e3 = e1 × e2. None when a chain is straight
    or has coincident points (no bend to fix the roll)."""
    u = p[:, 0] - p[:, 1]
    w = p[:, 1] - p[:, 2]
    nu = np.linalg.norm(u, axis=1)
    if np.any(nu == 0):
        return None
    e1 = u / nu[:, None]
    w = w - (w * e1).sum(axis=1)[:, None] * e1
    nw = np.linalg.norm(w, axis=1)
    if np.any(nw < 1e-3 * nu):
        return None
    e2 = w / nw[:, None]
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=1)


def chain_frames_masked(p: np.ndarray):
    """Like :func:`chain_frame` for many chains at once -> ((n, 3, 3) frames, (n,) bool usable)."""
    u = p[:, 0] - p[:, 1]
    w = p[:, 1] - p[:, 2]
    nu = np.linalg.norm(u, axis=1)
    ok = nu > 0
    e1 = u / np.where(ok, nu, 1.0)[:, None]
    w = w - (w * e1).sum(axis=1)[:, None] * e1
    nw = np.linalg.norm(w, axis=1)
    ok &= nw >= 1e-3 * nu
    e2 = w / np.where(nw > 0, nw, 1.0)[:, None]
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=1), ok

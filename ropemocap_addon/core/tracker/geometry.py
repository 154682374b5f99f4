"""Small geometric helpers shared by the tracking stages."""

from __future__ import annotations

import numpy as np


def chain_frames_masked(p: np.ndarray):
    """(n, 3, 3) points A, B, C along chains -> ((n, 3, 3) orthonormal frames (rows e1, e2, e3), (n,)
    bool usable): e1 along B->A, e2 the bend (C->B without its e1 part), e3 = e1 × e2. A chain that
    is straight or has coincident points has no bend to fix the roll: not usable."""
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


def carry_with_frame(then: np.ndarray, now: np.ndarray, point: np.ndarray, about_centroid: bool = False):
    """A point carried rigidly with a chain of three markers: its coordinates in the chain's frame
    (:func:`chain_frames_masked`) where the chain was, put back where it is.

    then (n or 1, 3, 3) the chains where the point was, now (n, 3, 3) where they are, point (n or 1, 3).
    The origin is each chain's first marker (about_centroid: the three's centroid, for a triangle of
    markers none of which is nearer the point than the others). Returns ((n, 3) positions, (n,) bool:
    both frames are defined, i.e. neither chain is straight).
    """
    m_then, ok_then = chain_frames_masked(then)
    m_now, ok_now = chain_frames_masked(now)
    o_then = then.mean(axis=1) if about_centroid else then[:, 0]
    o_now = now.mean(axis=1) if about_centroid else now[:, 0]
    rel = np.broadcast_to(np.einsum("nij,nj->ni", m_then, point - o_then), (len(now), 3))
    return o_now + np.einsum("nij,ni->nj", m_now, rel), ok_then & ok_now

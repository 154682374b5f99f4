"""Small time-curve helpers for procedural motion (seconds in, arrays out)."""

from __future__ import annotations

import numpy as np


def smoothstep(t, t0: float, t1: float) -> np.ndarray:
    """0 before t0, 1 after t1, C1-smooth in between ((F,) float64)."""
    u = np.clip((np.asarray(t, dtype=np.float64) - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def blend(a, b, w) -> np.ndarray:
    """(1 - w) a + w b with w (F,) broadcast over trailing axes."""
    w = np.asarray(w, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    while w.ndim < max(a.ndim, b.ndim):
        w = w[..., None]
    return a + (b - a) * w


def hermite_keys(t, key_times, key_values) -> np.ndarray:
    """C1 curve through keyframes (Catmull-Rom tangents on non-uniform times).

    `t` (F,) seconds, `key_times` (n,) increasing, `key_values` (n, D). Held
    constant before the first and after the last key. Returns (F, D).
    """
    t = np.asarray(t, dtype=np.float64)
    kt = np.asarray(key_times, dtype=np.float64)
    kv = np.asarray(key_values, dtype=np.float64).reshape(len(kt), -1)
    n = len(kt)
    tangents = np.zeros_like(kv)
    if n > 2:
        tangents[1:-1] = (kv[2:] - kv[:-2]) / (kt[2:] - kt[:-2])[:, None]
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, n - 2)
    h = kt[i + 1] - kt[i]
    u = np.clip((t - kt[i]) / h, 0.0, 1.0)[:, None]
    h = h[:, None]
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * kv[i] + h10 * h * tangents[i] + h01 * kv[i + 1] + h11 * h * tangents[i + 1]


def body_to_world(local, root_xz, yaw) -> np.ndarray:
    """Body-frame points (F, 3) (x left, y up, z forward; origin on the floor under the
    Hips) to world (F, 3), with the body at `root_xz` (F, 2) turned by `yaw` (F,)."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.asarray(local, dtype=np.float64)
    x = c * local[:, 0] + s * local[:, 2]
    z = -s * local[:, 0] + c * local[:, 2]
    return np.stack([x + root_xz[:, 0], local[:, 1], z + root_xz[:, 1]], axis=1)


def phase_from_rate(t, rate_hz) -> np.ndarray:
    """Phase (radians, (F,)) of an oscillation whose rate (Hz, (F,) or scalar) varies in time."""
    t = np.asarray(t, dtype=np.float64)
    rate = np.broadcast_to(np.asarray(rate_hz, dtype=np.float64), t.shape)
    dt = np.diff(t, prepend=t[:1])
    return 2 * np.pi * np.cumsum(rate * dt)

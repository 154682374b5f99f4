"""Helpers shared by the format tests."""

from __future__ import annotations

import numpy as np


def by_name(session):
    """{(frame number, fragment name): point} for a session whose names are unique per frame."""
    out = {}
    names = session.fragment_names
    for k, frame in enumerate(session.frame_numbers.tolist()):
        lo, hi = session.offsets[k], session.offsets[k + 1]
        for i in range(lo, hi):
            out[(frame, names[session.fragment_ids[i]])] = session.points[i]
    return out


def assert_same_points(a, b, atol=5e-7, rtol=1e-7):
    """Same frames, same named samples, same coordinates (within the writers' 6 decimals)."""
    np.testing.assert_array_equal(a.frame_numbers, b.frame_numbers)
    np.testing.assert_array_equal(a.counts, b.counts)
    pa, pb = by_name(a), by_name(b)
    assert pa.keys() == pb.keys()
    keys = sorted(pa)
    np.testing.assert_allclose(np.array([pa[k] for k in keys]), np.array([pb[k] for k in keys]), atol=atol,
                               rtol=rtol)

"""Thesis 3.4, generalised: follow the chosen markers through the init window,
drop unreliable traces, order the rest along the rope, record the rest spacing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .assign import greedy_assign
from .chain import chain_order, orient_high_end_first
from .errors import TrackError

MIN_MARKERS = 3


@dataclass
class InitResult:
    """What initialisation hands to the tracking methods. R = kept traces, W = window frames."""

    #: (R,) int64 indices into session.points of each trace's point at the init frame, rope order.
    init_points: np.ndarray
    #: (W, R) int64 window assignment (frame init+w), -1 = temporary marker; rope order.
    window_points: np.ndarray
    #: (W, R, 3) float64 trace positions in the window (temporary markers at the average position).
    window_positions: np.ndarray
    #: (R, 3) float64 average position of each trace over the window (file units).
    average: np.ndarray
    #: (R-1,) float64 rest spacing l_j between trace j and j+1 (file units).
    rest_spacing: np.ndarray
    notes: list = field(default_factory=list)


def follow_average(session, init_points: np.ndarray, k0: int, window: int, gamma: float):
    """Follow markers through frames k0 .. k0+window-1 by their average position (thesis 3.4).

    In each frame a trace takes the unassigned point closest to its running
    average position if it is within `gamma` (file units); otherwise it gets a
    temporary marker at that average (which leaves the average unchanged).
    Returns ((W, R) point indices with -1 for temporary, (W, R, 3) positions).
    Choice: assignment is one-to-one (greedy by distance), the thesis does not say.
    """
    r = len(init_points)
    pts0 = session.points[init_points].astype(np.float64)
    sums = pts0.copy()
    n = np.ones(r)
    idx = np.full((window, r), -1, dtype=np.int64)
    pos = np.empty((window, r, 3))
    idx[0] = init_points
    pos[0] = pts0
    for w in range(1, window):
        k = k0 + w
        avg = sums / n[:, None]
        o0 = int(session.offsets[k])
        pts = session.frame_points(k).astype(np.float64)
        if len(pts):
            d = np.sqrt(((avg[:, None, :] - pts[None, :, :]) ** 2).sum(axis=2))
            got = greedy_assign(np.where(d <= gamma, d, np.inf))
        else:
            got = np.full(r, -1)
        ok = got >= 0
        idx[w, ok] = o0 + got[ok]
        pos[w] = avg
        pos[w, ok] = pts[got[ok]]
        sums[ok] += pts[got[ok]]
        n[ok] += 1
    return idx, pos


def initialise(session, init_points: np.ndarray, k0: int, res) -> InitResult:
    """Run the init phase for the points chosen at frame index `k0` (res: params.Resolved)."""
    frame_no = int(session.frame_numbers[k0])
    init_points = np.asarray(init_points, dtype=np.int64)
    gamma = res.units(res.gamma_m)
    idx, pos = follow_average(session, init_points, k0, res.init_window, gamma)
    temps = (idx < 0).sum(axis=0)
    keep = temps <= res.max_temp_markers
    notes = []
    if not np.all(keep):
        notes.append(f"init: dropped {int((~keep).sum())} of {len(keep)} selected markers with more than "
                     f"{res.max_temp_markers} temporary markers in the {res.init_window}-frame init window")
    if keep.sum() < MIN_MARKERS:
        raise TrackError(
            f"only {int(keep.sum())} of the {len(keep)} selected markers can be followed through the "
            f"{res.init_window} frames after init frame {frame_no} (a rope needs at least {MIN_MARKERS}): "
            f"pick a frame where the rope hangs still, or raise --max-temp-markers / --gamma")
    idx, pos, init_points = idx[:, keep], pos[:, keep], init_points[keep]
    average = pos.mean(axis=0)
    order = orient_high_end_first(chain_order(average), average, session.up_index)
    idx, pos, init_points, average = idx[:, order], pos[:, order], init_points[order], average[order]
    both = (idx[:, :-1] >= 0) & (idx[:, 1:] >= 0)
    seg = np.sqrt(((pos[:, 1:] - pos[:, :-1]) ** 2).sum(axis=2))
    with np.errstate(invalid="ignore", divide="ignore"):
        rest = np.where(both.any(axis=0), (seg * both).sum(axis=0) / both.sum(axis=0),
                        np.sqrt(((average[1:] - average[:-1]) ** 2).sum(axis=1)))
    return InitResult(init_points, idx, pos, average, rest, notes)

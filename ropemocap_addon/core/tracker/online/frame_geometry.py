"""What the online default method (:mod:`.tracking`) knows about its free traces at some frames of a block.

A *free* trace rides no tracklet at these frames (its marker is hidden, or it let go of a wrong one); the
*riding* traces around it are seen. Fr = free traces (in rope order, ascending trace index), n = frames
(block rows: row i is frame k + step·i of the pass). Positions are in the file's units and axes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass
class FrameGeometry:
    """The free traces' predictions and their nearest riding neighbours, from
    :meth:`.tracking.DefaultPass._predict_rows`; read by the gates, the one-to-one assignment and the
    invented positions."""

    #: (n, Fr, 3) float64, each free trace's predicted position (motion blended with the rope's structure;
    #: thesis eq. 3.6), pulled within reach of both riding neighbours after a long gap.
    pred: np.ndarray
    #: (n, Fr) float64, search radius around `pred`, file units: γ·(1 + growth·(gap − 1)), at most gamma_max.
    radius: np.ndarray
    #: (n, Fr, 3) float64, position of the nearest riding trace below (lower trace index), at each frame;
    #: meaningless where has_l is False (a clipped neighbour's position, or zeros when nothing rides).
    pl: np.ndarray
    #: (n, Fr, 3) float64, the same for the nearest riding trace above; meaningless where has_r is False.
    pr: np.ndarray
    #: (Fr,) bool, some trace below rides (pl is a real neighbour).
    has_l: np.ndarray
    #: (Fr,) bool, some trace above rides (pr is a real neighbour).
    has_r: np.ndarray
    #: (Fr,) bool, the riding neighbour below is the adjacent trace j − 1 (its rest spacing applies directly).
    adj_l: np.ndarray
    #: (Fr,) bool, the riding neighbour above is the adjacent trace j + 1.
    adj_r: np.ndarray
    #: (Fr,) float64, rope length (arc of rest spacings, file units) from the neighbour below to the trace;
    #: 1.0 where has_l is False.
    dl: np.ndarray
    #: (Fr,) float64, the same from the trace to the neighbour above; 1.0 where has_r is False.
    dr: np.ndarray
    #: (Fr,) int64, each free trace's last observed frame (where its prediction starts from).
    lk: np.ndarray

    def at_rows(self, rows: slice) -> FrameGeometry:
        """The same geometry at the frames `rows` only (views of the per-frame arrays, the rest shared)."""
        return replace(self, pred=self.pred[rows], radius=self.radius[rows], pl=self.pl[rows], pr=self.pr[rows])

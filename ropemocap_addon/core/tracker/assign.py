"""One-to-one assignment of traces to candidate points (greedy by cost)."""

from __future__ import annotations

import numpy as np


def greedy_assign(cost: np.ndarray) -> np.ndarray:
    """(A, C) cost, +inf where a pair is not allowed -> (A,) int64 column per row, -1 for none.

    Repeatedly takes the cheapest remaining pair whose row and column are both
    still free, so no column goes to two rows. Greedy-by-distance is what an
    animator would do by eye and, with gated candidates a few per trace, is
    almost always the optimal (Hungarian) answer; it is O(P log P) in the
    number P of allowed pairs.
    """
    n_rows = cost.shape[0]
    out = np.full(n_rows, -1, dtype=np.int64)
    if n_rows == 0 or cost.shape[1] == 0:
        return out
    if n_rows == 1:
        c = int(np.argmin(cost[0]))
        if np.isfinite(cost[0, c]):
            out[0] = c
        return out
    rows, cols = np.nonzero(np.isfinite(cost))
    if len(rows) == 0:
        return out
    by_cost = np.argsort(cost[rows, cols], kind="stable")
    used_cols = set()
    left = n_rows
    for r, c in zip(rows[by_cost].tolist(), cols[by_cost].tolist(), strict=True):
        if out[r] >= 0 or c in used_cols:
            continue
        out[r] = c
        used_cols.add(c)
        left -= 1
        if left == 0:
            break
    return out

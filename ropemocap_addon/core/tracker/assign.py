"""One-to-one assignment of traces to candidate points.

:func:`greedy_assign` takes the cheapest pairs first; :func:`best_assign` is that
answer unless a one-to-one assignment could give more traces a point, and then
the one giving the most traces a point at least total cost.
"""

from __future__ import annotations

import numpy as np

#: cost of leaving a trace without a point in :func:`best_assign`: far above any gated cost (those are
#: distance/radius ≤ 1 plus a spacing error of a few units), so the most traces possible get a point
UNMATCHED_COST = 1.0e3
#: stands for a forbidden pair inside the Hungarian method (finite so that the potentials stay finite)
FORBIDDEN_COST = 1.0e9


def greedy_assign(cost: np.ndarray) -> np.ndarray:
    """(A, C) cost, +inf where a pair is not allowed -> (A,) int64 column per row, -1 for none.

    Repeatedly takes the cheapest remaining pair whose row and column are both
    still free, so no column goes to two rows. O(P log P) in the number P of
    allowed pairs.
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


def best_assign(cost: np.ndarray) -> np.ndarray:
    """(A, C) cost, +inf where a pair is not allowed -> (A,) int64 column per row, -1 for none.

    The cheapest-pair-first answer (:func:`greedy_assign`) unless it leaves rows without a column that
    a one-to-one assignment could have served: then the assignment with the most rows served and, of
    those, the least total cost. Greedy fails that way when the cheapest pair takes the only point
    another row could have: traces j and j+1 both free, j+1's prediction nearer to j's point than j's
    own is, j's point nowhere else within j's gates -- greedy gives j's point to j+1 and leaves j (and
    j+1's own point) without; here each gets its own. When greedy serves as many rows as possible its
    answer is kept: of two assignments serving the same rows, the one whose best pair is the most
    certain is the safer (a lower sum can come from swapping two neighbours' points).
    Exact (Hungarian method with one "no point" column per row) on the rows and columns that have some
    allowed pair; O(n³) with n of those, a handful at a re-acquisition.
    """
    out = greedy_assign(cost)
    if cost.shape[0] < 2 or cost.shape[1] == 0:
        return out
    allowed = np.isfinite(cost)
    rows = np.flatnonzero(allowed.any(axis=1))
    cols = np.flatnonzero(allowed[rows].any(axis=0))
    served = int(np.count_nonzero(out >= 0))
    if served == min(len(rows), len(cols)):  # nobody could have been served more
        return out
    sub = cost[np.ix_(rows, cols)]
    n, m = sub.shape
    full = np.full((n, m + n), FORBIDDEN_COST)
    full[:, :m] = np.where(np.isfinite(sub), sub, FORBIDDEN_COST)
    full[np.arange(n), m + np.arange(n)] = UNMATCHED_COST
    col_of_row = _hungarian(full)
    took = col_of_row < m
    if int(np.count_nonzero(took)) <= served:
        return out
    best = np.full(cost.shape[0], -1, dtype=np.int64)
    best[rows[took]] = cols[col_of_row[took]]
    return best


def _hungarian(a: np.ndarray) -> np.ndarray:
    """(n, m) finite cost, n ≤ m -> (n,) distinct column per row of least total cost (shortest
    augmenting paths with potentials, O(n²·m))."""
    n, m = a.shape
    u = np.zeros(n + 1)
    v = np.zeros(m + 1)
    p = np.zeros(m + 1, dtype=np.int64)  # p[j]: row (1-based) on column j (1-based), 0 = none
    way = np.zeros(m + 1, dtype=np.int64)
    for i in range(1, n + 1):
        p[0] = i
        j0 = 0
        minv = np.full(m + 1, np.inf)
        used = np.zeros(m + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = p[j0]
            cur = a[i0 - 1] - u[i0] - v[1:]  # (m,) reduced costs from row i0
            free = ~used[1:]
            better = free & (cur < minv[1:])
            minv[1:][better] = cur[better]
            way[1:][better] = j0
            cand = np.where(free, minv[1:], np.inf)
            j1 = int(np.argmin(cand)) + 1
            delta = cand[j1 - 1]
            u[p[used]] += delta
            v[used] -= delta
            minv[1:][free] -= delta
            j0 = j1
            if p[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            p[j0] = p[j1]
            j0 = j1
    col_of_row = np.full(n, -1, dtype=np.int64)
    assigned = np.flatnonzero(p[1:]) + 1
    col_of_row[p[assigned] - 1] = assigned - 1
    return col_of_row

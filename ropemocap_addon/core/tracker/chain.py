"""Order rope markers along the rope: the shortest open path through them.

The thesis sorts the traces by height, which is only right for a hanging rope.
We order them by the rope's chain instead: the longest path of the minimum
spanning tree (the rope's "backbone"), the markers off that path inserted
where they lengthen the path least, then 2-opt moves until no reversal
shortens it. That is the shortest Hamiltonian path for any rope shape whose
marker spacing along the rope is smaller than the distance between different
parts of the rope (a coil with loops further apart than the spacing).
"""

from __future__ import annotations

import numpy as np


def pairwise_distances(points: np.ndarray) -> np.ndarray:
    """(R, 3) -> (R, R) float64 Euclidean distances."""
    p = np.asarray(points, dtype=np.float64)
    return np.sqrt(((p[:, None, :] - p[None, :, :]) ** 2).sum(axis=2))


def minimum_spanning_tree(dist: np.ndarray) -> list[tuple[int, int]]:
    """Prim's algorithm on a dense (R, R) distance matrix -> R-1 edges (i, j)."""
    n = len(dist)
    if n < 2:
        return []
    in_tree = np.zeros(n, dtype=bool)
    in_tree[0] = True
    best = dist[0].copy()
    parent = np.zeros(n, dtype=np.int64)
    edges = []
    for _ in range(n - 1):
        cand = np.where(in_tree, np.inf, best)
        j = int(np.argmin(cand))
        edges.append((int(parent[j]), j))
        in_tree[j] = True
        closer = dist[j] < best
        best = np.where(closer, dist[j], best)
        parent = np.where(closer, j, parent)
    return edges


def _farthest(adj: list[list[tuple[int, float]]], start: int) -> tuple[int, list[int]]:
    """Farthest node from `start` in a weighted tree, and the path to it."""
    n = len(adj)
    dist = np.full(n, -1.0)
    prev = np.full(n, -1, dtype=np.int64)
    dist[start] = 0.0
    stack = [start]
    while stack:
        u = stack.pop()
        for v, w in adj[u]:
            if dist[v] < 0:
                dist[v] = dist[u] + w
                prev[v] = u
                stack.append(v)
    end = int(np.argmax(dist))
    path = [end]
    while prev[path[-1]] >= 0:
        path.append(int(prev[path[-1]]))
    return end, path[::-1]


def tree_longest_path(n: int, edges: list[tuple[int, int]], dist: np.ndarray) -> list[int]:
    """Nodes of the longest (weighted) path of a tree, from one end to the other."""
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for i, j in edges:
        adj[i].append((j, dist[i, j]))
        adj[j].append((i, dist[i, j]))
    a, _ = _farthest(adj, 0)
    _, path = _farthest(adj, a)
    return path


def path_length(order, dist: np.ndarray) -> float:
    order = np.asarray(order)
    return float(dist[order[:-1], order[1:]].sum())


def chain_order(points: np.ndarray) -> np.ndarray:
    """(R, 3) points -> (R,) int64 permutation listing them along the rope (either end first)."""
    return chain_order_from_distances(pairwise_distances(points))


def chain_order_from_distances(dist: np.ndarray) -> np.ndarray:
    """(R, R) symmetric distances -> (R,) int64 the open path through all R with (nearly) the least total
    distance between consecutive ones (either end first)."""
    n = len(dist)
    if n <= 2:
        return np.arange(n, dtype=np.int64)
    path = tree_longest_path(n, minimum_spanning_tree(dist), dist)
    on_path = np.zeros(n, dtype=bool)
    on_path[path] = True
    # Cheapest insertion of the off-path markers (nearest to the path first).
    rest = [int(i) for i in np.argsort(dist[:, path].min(axis=1)) if not on_path[i]]
    for i in rest:
        p = np.asarray(path)
        inner = dist[p[:-1], i] + dist[i, p[1:]] - dist[p[:-1], p[1:]]  # between p[k] and p[k+1]
        costs = np.concatenate(([dist[i, p[0]]], inner, [dist[p[-1], i]]))
        k = int(np.argmin(costs))
        path.insert(k, i)
    return two_opt(np.asarray(path, dtype=np.int64), dist)


def two_opt(order: np.ndarray, dist: np.ndarray, max_rounds: int = 50) -> np.ndarray:
    """Reverse sub-paths of an open path while that shortens it (includes moving an end)."""
    order = order.copy()
    n = len(order)
    for _ in range(max_rounds):
        improved = False
        for a in range(0, n - 1):
            for b in range(a + 1, n):
                # reverse order[a..b]; edges (a-1, a) and (b, b+1) change
                before = (dist[order[a - 1], order[a]] if a > 0 else 0.0) + (
                    dist[order[b], order[b + 1]] if b < n - 1 else 0.0)
                after = (dist[order[a - 1], order[b]] if a > 0 else 0.0) + (
                    dist[order[a], order[b + 1]] if b < n - 1 else 0.0)
                if after < before - 1e-12:
                    order[a:b + 1] = order[a:b + 1][::-1]
                    improved = True
        if not improved:
            break
    return order


def orient_high_end_first(order: np.ndarray, points: np.ndarray, up_index: int, tie: float = 0.0) -> np.ndarray:
    """Reverse `order` unless its first end is the higher one (on the up axis) of points (R, 3).

    When the two ends' heights differ by at most `tie` (file units; a jump rope held in two hands,
    a rope laid out on the floor), height cannot tell them apart and a secondary rule makes the
    choice deterministic: trace 0 is the end with the LARGER coordinate along the first horizontal
    file axis (X, or Y when X is up). With tie = 0 an exact tie keeps `order` as it is.
    """
    if len(order) < 2:
        return order
    first, last = points[order[0]], points[order[-1]]
    dh = float(last[up_index] - first[up_index])
    if tie > 0 and abs(dh) <= tie:
        h = first_horizontal_axis(up_index)
        return order[::-1].copy() if last[h] > first[h] else order
    if dh > 0:
        return order[::-1].copy()
    return order


#: ends whose heights differ by less than this (m) are "equally high" for the trace-0 rule
END_TIE_M = 0.02


def first_horizontal_axis(up_index: int) -> int:
    """The lowest-numbered file axis that is not the up axis (X for Y-up and Z-up files)."""
    return 1 if up_index == 0 else 0

"""Lasso polygons around some 2D points that keep other points out. Plain Python (Blender's and ours).

All coordinates are window pixels, (x, y) tuples, y down. Used by blender_scenario.py
(inside Blender 4.3's Python) and tested on its own by test_lasso_geometry.py.

Two ways to enclose the `inner` points and not the `outer` ones:
- `buffered_hull`: one convex polygon clearing every inner point by `margin`; right
  when the rope's hull holds no body point (the rope is off to one side).
- `capsule_lassos`: the union of discs around the inner points and capsules along
  their minimum spanning tree (capsules that would pass near an outer point are
  left out), rasterised and traced back into polygons, one per connected piece;
  for a rope that curls around the body in every axis view. Several polygons mean
  several lassos, which Blender's ctrl + right-drag adds together.
"""

from __future__ import annotations

import math

Point = tuple[float, float]


def convex_hull(pts: list[Point]) -> list[Point]:
    """Andrew's monotone chain: the hull's vertices in order (no repeated first point)."""
    pts = sorted(set(pts))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def buffered_hull(pts: list[Point], margin: float, sides: int = 16) -> list[Point]:
    """Hull of discs of radius `margin` (as `sides`-gons) around pts."""
    ring = [(x + margin * math.cos(2 * math.pi * k / sides), y + margin * math.sin(2 * math.pi * k / sides))
            for x, y in pts for k in range(sides)]
    return convex_hull(ring)


def inside(poly: list[Point], p: Point) -> bool:
    """Even-odd rule, as Blender's lasso test does."""
    x, y = p
    hit = False
    for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            hit = not hit
    return hit


def area(poly: list[Point]) -> float:
    """Unsigned area (shoelace), px²."""
    return abs(sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1], strict=True))) / 2


def segment_distance(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy or 1.0)))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def distance_to_polygon(poly: list[Point], p: Point) -> float:
    return min(segment_distance(p, a, b) for a, b in zip(poly, poly[1:] + poly[:1], strict=True))


def clearance(polys: list[list[Point]], inner: list[Point], outer: list[Point]) -> float:
    """How safely polys split the points, in px: the smallest margin of any point on its right side.

    Negative when an inner point is outside every polygon or an outer point inside one.
    """
    worst = math.inf
    for p in inner:
        best = max(((1 if inside(q, p) else -1) * distance_to_polygon(q, p) for q in polys), default=-math.inf)
        worst = min(worst, best)
    for p in outer:
        for q in polys:
            worst = min(worst, (-1 if inside(q, p) else 1) * distance_to_polygon(q, p))
    return worst


def spanning_tree(pts: list[Point]) -> list[tuple[int, int]]:
    """Edges (i, j) of the Euclidean minimum spanning tree (Prim, O(n²); n is a few dozen)."""
    n = len(pts)
    if n < 2:
        return []
    dist = [math.inf] * n
    parent = [-1] * n
    done = [False] * n
    dist[0] = 0.0
    edges = []
    for _ in range(n):
        i = min((k for k in range(n) if not done[k]), key=lambda k: dist[k])
        done[i] = True
        if parent[i] >= 0:
            edges.append((parent[i], i))
        for k in range(n):
            if not done[k]:
                d = math.dist(pts[i], pts[k])
                if d < dist[k]:
                    dist[k], parent[k] = d, i
    return edges


#: 8-neighbour steps, clockwise on screen (y down): E, SE, S, SW, W, NW, N, NE.
STEPS = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]
STEP_INDEX = {s: i for i, s in enumerate(STEPS)}


def trace_outline(cells: set[tuple[int, int]], start: tuple[int, int]) -> list[tuple[int, int]]:
    """Moore-neighbour tracing of the outer boundary of the 8-connected piece holding `start`.

    `start` must be the piece's first cell in (y, x) order, so its west neighbour is empty.
    Returns boundary cells in order (clockwise on screen), without repeating the first.
    """
    contour = [start]
    p, back = start, 4  # we "entered" start from the west
    for _ in range(4 * len(cells) + 8):
        for turn in range(1, 9):
            d = (back + turn) % 8
            q = (p[0] + STEPS[d][0], p[1] + STEPS[d][1])
            if q in cells:
                break
        else:
            return contour  # a single cell
        prev = (back + turn - 1) % 8  # the empty neighbour checked just before q
        b = (p[0] + STEPS[prev][0] - q[0], p[1] + STEPS[prev][1] - q[1])
        if p == start and len(contour) > 1 and q == contour[1]:
            break  # Jacob's stopping criterion: leaving start the same way again
        back = STEP_INDEX[b]
        p = q
        contour.append(q)
    if contour[-1] == start:
        contour.pop()
    return contour


def capsule_lassos(inner: list[Point], outer: list[Point], margin: float = 14.0, cell: float = 3.0,
                   use_tree: bool = True) -> list[list[Point]]:
    """Polygons (one per connected piece) covering discs around inner points and capsules along their tree.

    A disc's radius shrinks to keep clear of the nearest outer point (at most `margin`);
    a tree edge is kept only when its capsule stays that clear of every outer point.
    Returns [] when some inner point is too close to an outer one (under 2 cells).
    """
    guard = 2 * cell
    radii = []
    for p in inner:
        nearest = min((math.dist(p, q) for q in outer), default=math.inf)
        r = min(margin, nearest / 2 - cell)
        if r < guard:
            return []
        radii.append(r)
    shapes = [(p, p, r) for p, r in zip(inner, radii, strict=True)]
    if use_tree:
        for i, j in spanning_tree(inner):
            r = min(radii[i], radii[j])
            if all(segment_distance(q, inner[i], inner[j]) > r + guard for q in outer):
                shapes.append((inner[i], inner[j], r))
    x0 = min(p[0] for p in inner) - margin - 2 * cell
    y0 = min(p[1] for p in inner) - margin - 2 * cell
    cells = set()
    for a, b, r in shapes:  # rasterise each shape over its own bounding box only
        for gy in range(int((min(a[1], b[1]) - r - y0) // cell), int((max(a[1], b[1]) + r - y0) // cell) + 1):
            for gx in range(int((min(a[0], b[0]) - r - x0) // cell), int((max(a[0], b[0]) + r - x0) // cell) + 1):
                c = (x0 + (gx + 0.5) * cell, y0 + (gy + 0.5) * cell)
                if segment_distance(c, a, b) <= r:
                    cells.add((gx, gy))
    polys = []
    left = set(cells)
    while left:
        start = min(left, key=lambda c: (c[1], c[0]))
        piece = _flood(left, start)
        left -= piece
        outline = trace_outline(piece, start)
        outline_xy = [(x0 + (gx + 0.5) * cell, y0 + (gy + 0.5) * cell) for gx, gy in outline]
        polys.append(simplify(outline_xy, 0.5 * cell))  # the staircase of cells, straightened
    return polys


def simplify(poly: list[Point], tolerance: float) -> list[Point]:
    """Douglas-Peucker on a closed polygon: drop vertices within `tolerance` px of the simplified outline."""
    if len(poly) <= 4:
        return list(poly)
    far = max(range(len(poly)), key=lambda i: math.dist(poly[0], poly[i]))
    return _dp(poly[:far + 1], tolerance)[:-1] + _dp(poly[far:] + poly[:1], tolerance)[:-1]


def _dp(line, tolerance):
    if len(line) <= 2:
        return list(line)
    i, d = max(((k, segment_distance(line[k], line[0], line[-1])) for k in range(1, len(line) - 1)),
               key=lambda kd: kd[1])
    if d <= tolerance:
        return [line[0], line[-1]]
    return _dp(line[:i + 1], tolerance)[:-1] + _dp(line[i:], tolerance)


def _flood(cells, start):
    piece, todo = {start}, [start]
    while todo:
        x, y = todo.pop()
        for dx, dy in STEPS:
            q = (x + dx, y + dy)
            if q in cells and q not in piece:
                piece.add(q)
                todo.append(q)
    return piece


def plan(inner: list[Point], outer: list[Point], margin: float = 14.0) -> tuple[str, list[list[Point]], float]:
    """The simplest lasso set that splits inner from outer: ("hull" | "capsules" | "discs", polygons, clearance)."""
    hull = [buffered_hull(inner, margin)]
    c = clearance(hull, inner, outer)
    if c >= 6:
        return "hull", hull, c
    best = ("hull", hull, c)
    # Smaller discs last: they split a ring of rope around a body point into separate pieces.
    for method, tree, m in (("capsules", True, margin), ("discs", False, margin),
                            ("discs", False, 0.6 * margin), ("discs", False, 0.4 * margin)):
        polys = capsule_lassos(inner, outer, m, use_tree=tree)
        if polys:
            c2 = clearance(polys, inner, outer)
            if c2 >= 2:
                return method, polys, c2
            if c2 > best[2]:
                best = (method, polys, c2)
    return best

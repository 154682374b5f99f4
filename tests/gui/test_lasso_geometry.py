"""The lasso planner on hand-made layouts whose right answer is known (plain Python, no Blender)."""

from __future__ import annotations

import math

import lasso_geometry as lg


def test_trace_outline_of_a_square_walks_its_eight_border_cells():
    cells = {(x, y) for x in range(3) for y in range(3)}
    outline = lg.trace_outline(cells, (0, 0))
    assert outline == [(0, 0), (1, 0), (2, 0), (2, 1), (2, 2), (1, 2), (0, 2), (0, 1)]


def test_trace_outline_of_one_cell_and_of_an_l():
    assert lg.trace_outline({(5, 5)}, (5, 5)) == [(5, 5)]
    ell = {(0, 0), (0, 1), (0, 2), (1, 2), (2, 2)}
    outline = lg.trace_outline(ell, (0, 0))
    assert set(outline) == ell and outline[0] == (0, 0)


def test_spanning_tree_of_collinear_points_links_neighbours():
    pts = [(0, 0), (30, 0), (10, 0), (20, 0)]
    edges = {tuple(sorted(e)) for e in lg.spanning_tree(pts)}
    assert edges == {(0, 2), (2, 3), (1, 3)}


def test_rope_off_to_one_side_needs_one_hull():
    rope = [(100 + 20 * i, 100 + 5 * i) for i in range(10)]
    body = [(100 + 10 * i, 300) for i in range(10)]
    method, polys, clear = lg.plan(rope, body)
    assert method == "hull" and len(polys) == 1
    assert all(lg.inside(polys[0], p) for p in rope)
    assert not any(lg.inside(polys[0], p) for p in body)
    assert clear >= 6


def test_rope_around_the_body_gets_a_concave_lasso():
    """A U of rope around a body column: the hull would hold the body, the capsules must not."""
    rope = [(300 + 100 * math.cos(a), 300 + 100 * math.sin(a))
            for a in [math.pi * k / 11 for k in range(12)]]  # lower half circle (y down)
    body = [(300, 300 + 12 * k) for k in range(-5, 6)]  # a column through the U's middle
    hull = lg.buffered_hull(rope, 14)
    assert any(lg.inside(hull, p) for p in body)  # the reason the hull is not enough
    method, polys, clear = lg.plan(rope, body)
    assert method in ("capsules", "discs")
    assert clear >= 2
    for p in rope:
        assert any(lg.inside(q, p) for q in polys)
    for p in body:
        assert not any(lg.inside(q, p) for q in polys)


def test_closed_ring_around_a_point_falls_back_to_separate_discs():
    """Capsules along a closed ring would trace an outline holding the point in its middle."""
    ring = [(200 + 60 * math.cos(a), 200 + 60 * math.sin(a)) for a in [2 * math.pi * k / 16 for k in range(16)]]
    centre = [(200.0, 200.0)]
    method, polys, clear = lg.plan(ring, centre)
    assert clear >= 2, (method, clear)
    assert not any(lg.inside(q, centre[0]) for q in polys)
    assert all(any(lg.inside(q, p) for q in polys) for p in ring)


def test_points_too_close_to_split_give_no_capsules():
    assert lg.capsule_lassos([(0.0, 0.0), (50.0, 0.0)], [(3.0, 0.0)]) == []


def test_simplify_keeps_corners_and_drops_collinear_points():
    square = [(0, 0), (5, 0), (10, 0), (10, 5), (10, 10), (5, 10), (0, 10), (0, 5)]
    assert sorted(lg.simplify(square, 0.5)) == [(0, 0), (0, 10), (10, 0), (10, 10)]


def test_area_of_a_rectangle():
    assert lg.area([(0, 0), (4, 0), (4, 3), (0, 3)]) == 12

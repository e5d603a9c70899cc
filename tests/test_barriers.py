"""Barriers are open sets: a segment is dropped iff some point of it is strictly inside.

Touching the boundary (running along an edge of the paper's wedge, passing through its
apex (0, 60)) keeps the segment; a node strictly inside a barrier has no edges.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import wedge

from windgraph import (
    Circle,
    DiskControl,
    Grid,
    HalfPlanes,
    Polygon,
    Problem,
    TimeCost,
    UniformWind,
    WindgraphError,
    build_graph,
)
from windgraph.model.barriers import any_contains, any_segment_hits

#: Random segments closer than this (relative) to a barrier's boundary are left out of
#: comparisons with shapely: there "touching" depends on rounding.
NEAR_BOUNDARY = 1e-7

#: The open wedge as an exact shapely triangle reaching past the top of the domain:
#: its sides are x2 = 8 x1 + 60 and x2 = -8 x1 + 60.
WEDGE_TRIANGLE = shapely.Polygon([(0.0, 60.0), (10.0, 140.0), (-10.0, 140.0)])


def _hits(barrier, segments):
    s = np.asarray(segments, dtype=float)
    return barrier.segment_hits(s[:, 0], s[:, 1])


def _shapely_hits(poly, p, q):
    lines = shapely.linestrings(np.stack([p, q], axis=1))
    return shapely.relate_pattern(lines, poly, "T********")


# --- the paper's wedge --------------------------------------------------------------------
def test_wedge_contains_is_strict():
    w = wedge()
    pts = [[0, 70], [0, 60], [5, 100], [-5, 100], [0, 59], [1, 68], [1, 68.001], [50, 0]]
    np.testing.assert_array_equal(w.contains(np.array(pts, float)),
                                  [True, False, False, False, False, False, True, False])


@pytest.mark.parametrize(
    ("segment", "hit"),
    [
        (((-10, 80), (10, 80)), True),  # crosses both sides
        (((-10, 80), (0, 80)), True),  # enters and ends inside
        (((0, 60), (5, 100)), False),  # along the right side, from the apex
        (((1, 68), (2, 76)), False),  # along the right side
        (((-2, 76), (-1, 68)), False),  # along the left side
        (((-4, 60), (4, 60)), False),  # horizontal through the apex
        (((-1, 59), (1, 61)), False),  # oblique through the apex, below both sides
        (((0, 50), (0, 60)), False),  # ends at the apex
        (((0, 60), (0, 64)), True),  # from the apex into the interior
        (((1, 68), (1, 70)), True),  # from the right side into the interior
        (((1, 68), (2, 60)), False),  # leaves the right side outward
        (((-10, 0), (10, 0)), False),  # far below
        (((5, 100), (20, 100)), False),  # outside, starting on the side
        (((0, 80), (0, 80)), True),  # a point strictly inside
        (((0, 60), (0, 60)), False),  # the apex itself
    ],
)
def test_wedge_segments(segment, hit):
    assert _hits(wedge(), [segment]).tolist() == [hit]
    # the same answer with the segment reversed, and from shapely's exact predicate
    assert _hits(wedge(), [segment[::-1]]).tolist() == [hit]
    if segment[0] != segment[1]:
        assert bool(shapely.relate_pattern(shapely.LineString(segment), WEDGE_TRIANGLE,
                                           "T********")) == hit


def test_halfplanes_against_shapely_on_random_segments():
    rng = np.random.default_rng(17)
    bounds = np.array([[-10.0, 10.0], [-10.0, 10.0]])
    n_hit = 0
    for _ in range(40):
        k = int(rng.integers(1, 5))
        a = rng.normal(size=(k, 2))
        b = a @ rng.uniform(-3, 3, 2) - rng.uniform(0, 3, k)  # a point strictly inside
        hp = HalfPlanes.create(a, b)
        poly = hp.as_polygon(bounds)
        p = rng.uniform(-10, 10, (300, 2))
        q = rng.uniform(-10, 10, (300, 2))
        lines = shapely.linestrings(np.stack([p, q], axis=1))
        clear = shapely.distance(lines, poly.boundary) > NEAR_BOUNDARY * 20
        got = hp.segment_hits(p, q)
        want = _shapely_hits(poly, p, q)
        np.testing.assert_array_equal(got[clear], want[clear])
        np.testing.assert_array_equal(hp.contains(p), shapely.contains_xy(poly, p[:, 0],
                                                                          p[:, 1]))
        n_hit += int(got.sum())
    assert 1000 < n_hit < 11000  # both outcomes are well represented


def test_halfplanes_rejects():
    with pytest.raises(WindgraphError, match="non-zero"):
        HalfPlanes.create([[0.0, 0.0], [1.0, 0.0]], [0.0, 0.0])
    with pytest.raises(WindgraphError, match="match"):
        HalfPlanes.create([[1.0, 0.0]], [0.0, 1.0])
    with pytest.raises(WindgraphError, match="finite"):
        HalfPlanes.create([[1.0, np.nan]], [0.0])
    with pytest.raises(WindgraphError, match="shape"):
        HalfPlanes.create(np.zeros((0, 2)), [])


# --- circle -------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("segment", "hit"),
    [
        (((-2, 1), (2, 1)), False),  # tangent
        (((-2, 0.5), (2, 0.5)), True),  # chord
        (((2, 0), (1, 0)), False),  # ends on the circle
        (((2, 0), (0.999, 0)), True),  # ends just inside
        (((0.6, 0.8), (2, 2)), False),  # leaves from the circle outward
        (((0.2, 0.1), (0.3, 0.2)), True),  # entirely inside
        (((-2, -2), (-1.5, -1)), False),
    ],
)
def test_circle_segments(segment, hit):
    c = Circle((0.0, 0.0), 1.0)
    assert _hits(c, [segment]).tolist() == [hit]
    assert _hits(c, [segment[::-1]]).tolist() == [hit]


def test_circle_contains_and_random_segments_against_exact_distance():
    rng = np.random.default_rng(23)
    c = Circle((1.0, -2.0), 3.0)
    np.testing.assert_array_equal(c.contains(np.array([[1, -2], [4, -2], [1, 1.0], [3, -1]])),
                                  [True, False, False, True])
    p = rng.uniform(-6, 8, (4000, 2))
    q = p + rng.normal(scale=3.0, size=p.shape)
    dist = shapely.distance(shapely.Point(c.center), shapely.linestrings(np.stack([p, q], 1)))
    clear = np.abs(dist - c.radius) > NEAR_BOUNDARY * c.radius
    np.testing.assert_array_equal(c.segment_hits(p, q)[clear], (dist < c.radius)[clear])


def test_circle_rejects():
    with pytest.raises(WindgraphError, match="radius"):
        Circle((0.0, 0.0), 0.0)
    with pytest.raises(WindgraphError, match="radius"):
        Circle((0.0, 0.0), -1.0)
    with pytest.raises(WindgraphError, match="center"):
        Circle((0.0, np.inf), 1.0)


# --- polygon (need not be convex) ----------------------------------------------------------
#: A U: the notch is the open strip 1 < x < 2, y > 1.
U_SHAPE = [(0, 0), (3, 0), (3, 3), (2, 3), (2, 1), (1, 1), (1, 3), (0, 3)]


@pytest.mark.parametrize(
    ("segment", "hit"),
    [
        (((1, 2), (2, 2)), False),  # across the notch, wall to wall
        (((0.5, 2), (2.5, 2)), True),  # through both arms
        (((0, 0), (3, 0)), False),  # along the bottom edge
        (((1, 1), (2, 1)), False),  # along the bottom of the notch
        (((1.5, 4), (1.5, 1)), False),  # down into the notch, to its floor
        (((1.5, 4), (1.5, 0.5)), True),  # through the floor
        (((1.5, 2), (1, 1)), False),  # to a reflex vertex from the notch
        (((1.5, 2), (0.5, 0)), True),  # past the reflex vertex into the arm
        (((-1, 4), (4, -1)), True),  # diagonal through the body
        (((-1, -1), (4, -1)), False),
    ],
)
def test_nonconvex_polygon_segments(segment, hit):
    poly = Polygon.create(U_SHAPE)
    assert _hits(poly, [segment]).tolist() == [hit]
    assert _hits(poly, [segment[::-1]]).tolist() == [hit]


def test_nonconvex_polygon_contains():
    poly = Polygon.create(U_SHAPE)
    np.testing.assert_array_equal(
        poly.contains(np.array([[0.5, 0.5], [1.5, 2.0], [1.5, 0.5], [1.0, 2.0], [2.5, 2.9]])),
        [True, False, True, False, True],
    )


def test_convex_polygon_agrees_with_halfplanes_on_random_segments():
    # two independent implementations of the same open square (-1, 2) x (0.5, 3)
    sq = Polygon.create([(-1, 0.5), (2, 0.5), (2, 3), (-1, 3)])
    hp = HalfPlanes.create([[1, 0], [-1, 0], [0, 1], [0, -1]], [-1, -2, 0.5, -3])
    rng = np.random.default_rng(29)
    p = rng.uniform(-3, 4, (5000, 2))
    q = rng.uniform(-3, 4, (5000, 2))
    np.testing.assert_array_equal(sq.segment_hits(p, q), hp.segment_hits(p, q))
    np.testing.assert_array_equal(sq.contains(p), hp.contains(p))


def test_polygon_touching_is_kept_despite_rounded_grid_coordinates():
    # On the grid [0, 1]^2 with spacing 0.1, node k1 = 3 sits at 3 * 0.1 = 0.30000000000000004.
    # A segment between grid nodes along the square's edge x1 = 0.3 only touches it; the
    # module promises that rounding of grid coordinates never flips touching into crossing
    # (HalfPlanes honours it with BOUNDARY_TOL).
    g = Grid.from_bounds([[0.0, 1.0], [0.0, 1.0]], (11, 11))
    p, q = g.coordinates([33]), g.coordinates([37])  # (0.3, 0.0) -> (0.3, 0.4)
    square = [(0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.3, 0.7)]
    hp = HalfPlanes.create([[1, 0], [-1, 0], [0, 1], [0, -1]], [0.3, -0.7, 0.3, -0.7])
    assert not hp.segment_hits(p, q)[0]
    assert not Polygon.create(square).segment_hits(p, q)[0]
    corner = g.coordinates([36])  # (0.3, 0.3) up to rounding: on the boundary
    assert not hp.contains(corner)
    assert not Polygon.create(square).contains(corner)


def test_polygon_and_halfplanes_square_give_the_same_graph():
    g = Grid.from_bounds([[0.0, 1.0], [0.0, 1.0]], (11, 11))
    hp = HalfPlanes.create([[1, 0], [-1, 0], [0, 1], [0, -1]], [0.3, -0.7, 0.3, -0.7])
    sq = Polygon.create([(0.3, 0.3), (0.7, 0.3), (0.7, 0.7), (0.3, 0.7)])
    mats = [
        build_graph(Problem(g, 0.15, UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost(),
                            (b,))).forward()
        for b in (hp, sq)
    ]
    # the corner node (0.3, 0.3) keeps its edges to the outside and along the square's sides
    assert sorted(mats[0][[36]].indices.tolist()) == [24, 25, 26, 35, 37, 46, 47]
    assert (mats[0] != mats[1]).nnz == 0


@pytest.mark.parametrize(
    ("vertices", "words"),
    [
        ([(0, 0), (1, 1), (2, 2)], "degenerate|simple"),  # collinear: zero area
        ([(0, 0), (2, 2), (2, 0), (0, 2)], "simple"),  # bow tie
        ([(0, 0), (1, 0)], "V >= 3"),
        ([(0, 0), (1, 0), (np.nan, 1)], "finite"),
    ],
)
def test_polygon_rejects(vertices, words):
    with pytest.raises(WindgraphError, match=words):
        Polygon.create(vertices)


def test_create_does_not_freeze_caller_arrays():
    a = np.array([[-8.0, 1.0], [8.0, 1.0]])
    b = np.array([60.0, 60.0])
    v = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    HalfPlanes.create(a, b)
    Polygon.create(v)
    assert a.flags.writeable and b.flags.writeable and v.flags.writeable


def test_any_helpers_combine_barriers():
    bars = (Circle((0.0, 0.0), 1.0), wedge())
    pts = np.array([[0.0, 0.0], [0.0, 70.0], [0.0, 30.0]])
    np.testing.assert_array_equal(any_contains(bars, pts), [True, True, False])
    np.testing.assert_array_equal(
        any_segment_hits(bars, np.array([[-5.0, 0.0], [-5.0, 80.0], [-5.0, 30.0]]),
                         np.array([[5.0, 0.0], [5.0, 80.0], [5.0, 30.0]])),
        [True, True, False],
    )
    np.testing.assert_array_equal(any_contains((), pts), [False, False, False])


# --- barriers in the graph ---------------------------------------------------------------
def _graph_with(grid, radius, barriers):
    problem = Problem(grid, radius, UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost(),
                      tuple(barriers))
    return build_graph(problem).forward().toarray(), problem


def _candidate_pairs(grid, radius):
    xy = grid.coordinates()
    dist = np.linalg.norm(xy[:, None] - xy[None, :], axis=-1)
    return np.nonzero((dist > 0) & (dist <= radius * (1 + 1e-9)))


def test_graph_around_the_wedge_apex():
    # the paper's s = 1, r = 5 mesh near the apex (0, 60); coordinates are exact integers
    grid = Grid.from_bounds([[-5.0, 5.0], [55.0, 65.0]], (11, 11))
    W, _ = _graph_with(grid, 5.0, [wedge()])
    node = grid.nearest_node
    has = lambda a, b: W[node(a), node(b)] > 0  # noqa: E731 (zero-cost edges need wind)
    assert has((-1, 59), (1, 61)) and has((1, 61), (-1, 59))  # through the apex
    assert has((-2, 60), (2, 60)) and has((0, 60), (0, 55))
    assert has((-3, 60), (0, 60)) and has((0, 60), (4, 63))  # from the apex, outside
    assert not has((0, 60), (0, 61)) and not has((-1, 61), (1, 61))
    # every candidate pair: an edge iff shapely says the segment misses the open wedge
    i, j = _candidate_pairs(grid, 5.0)
    xy = grid.coordinates()
    blocked = _shapely_hits(WEDGE_TRIANGLE, xy[i], xy[j])
    np.testing.assert_array_equal(W[i, j] > 0, ~blocked)
    # nodes strictly inside have neither out- nor in-edges; the others have some
    inside = wedge().contains(xy)
    # x2 > 8 |x1| + 60 with x2 <= 65: only (0, 61), ..., (0, 65)
    assert sorted(map(tuple, xy[inside].astype(int).tolist())) == [(0, k) for k in
                                                                   range(61, 66)]
    assert np.all(W[inside].sum(axis=1) == 0) and np.all(W[:, inside].sum(axis=0) == 0)
    assert np.all(W[~inside].sum(axis=1) > 0)


def test_graph_along_the_wedge_side_on_an_anisotropic_grid():
    # s = (1, 8) puts consecutive nodes of the side x2 = 8 x1 + 60 at distance sqrt(65)
    grid = Grid.from_bounds([[-5.0, 5.0], [60.0, 100.0]], (11, 6))
    np.testing.assert_array_equal(grid.spacing, [1.0, 8.0])
    r = 8.1
    W, _ = _graph_with(grid, r, [wedge()])
    node = grid.nearest_node
    for a, b in [((0, 60), (1, 68)), ((1, 68), (2, 76)), ((-1, 68), (0, 60)),
                 ((-4, 92), (-3, 84)), ((4, 92), (5, 100))]:
        assert W[node(a), node(b)] > 0 and W[node(b), node(a)] > 0, (a, b)
    # (0, 68) is strictly inside: isolated
    k = node((0, 68))
    assert W[k].sum() == 0 and W[:, k].sum() == 0
    i, j = _candidate_pairs(grid, r)
    xy = grid.coordinates()
    np.testing.assert_array_equal(W[i, j] > 0, ~_shapely_hits(WEDGE_TRIANGLE, xy[i], xy[j]))


def test_graph_with_circle_and_nonconvex_polygon():
    grid = Grid.from_bounds([[-1.0, 7.0], [-1.0, 5.0]], (9, 7))  # integer coordinates
    circle = Circle((5.0, 2.0), 1.0)
    u = Polygon.create(U_SHAPE)
    W, _ = _graph_with(grid, 2.3, [circle, u])
    i, j = _candidate_pairs(grid, 2.3)
    xy = grid.coordinates()
    lines = shapely.linestrings(np.stack([xy[i], xy[j]], 1))
    blocked = (shapely.distance(shapely.Point(circle.center), lines) < circle.radius) | \
        _shapely_hits(shapely.Polygon(U_SHAPE), xy[i], xy[j])
    np.testing.assert_array_equal(W[i, j] > 0, ~blocked)
    node = grid.nearest_node
    assert W[node((1, 2)), node((2, 2))] > 0  # across the notch
    assert W[node((4, 1)), node((6, 1))] > 0  # tangent to the circle
    assert W[node((4, 2)), node((6, 2))] == 0  # through the circle's centre
    assert W[node((5, 2))].sum() == 0  # the centre node is inside


def test_barriers_built_from_plain_lists_are_the_array_built_ones():
    """``HalfPlanes(a=[[-8, 1], [8, 1]], b=[60, 60])`` (the class's own docstring) and
    ``Polygon([[...], ...])`` kept the lists, and the graph build raised AttributeError
    ('list' object has no attribute 'T' / 'min')."""
    grid = Grid.from_bounds([[-100.0, 100.0], [-100.0, 100.0]], (26, 26))
    wedge_lists = HalfPlanes(a=[[-8, 1], [8, 1]], b=[60, 60])
    wall_lists = Polygon([[-1, -80], [1, -80], [1, 80], [-1, 80]])
    wedge_arrays = HalfPlanes.create(np.array([[-8.0, 1.0], [8.0, 1.0]]), np.array([60.0, 60.0]))
    wall_arrays = Polygon.create(np.array([[-1.0, -80.0], [1.0, -80.0], [1.0, 80.0],
                                           [-1.0, 80.0]]))
    for listed, arrays in ((wedge_lists, wedge_arrays), (wall_lists, wall_arrays)):
        graphs = [build_graph(Problem(grid, 12.0, UniformWind((1.0, 0.0)), DiskControl(5.0),
                                      TimeCost(), barriers=(b,))) for b in (listed, arrays)]
        assert graphs[0].n_blocked > 0
        assert (graphs[0].matrix != graphs[1].matrix).nnz == 0
    assert not wedge_lists.a.flags.writeable and wall_lists.vertices.dtype == np.float64
    with pytest.raises(WindgraphError, match=r"vertices must have shape \(V, 2\)"):
        Polygon([[0, 0], [1, 1]])
    with pytest.raises(WindgraphError, match="a must be numbers"):
        HalfPlanes(a="x", b=[1.0])
    with pytest.raises(WindgraphError, match="a must be numbers, got booleans"):
        HalfPlanes([[True, False]], [0.0])
    square = [[0, 0], [1, 0], [1, 1], [0, 1]]
    assert Polygon(square, None).holes == ()  # None: no holes (it raised a bare TypeError)

"""The mesh (paper eq. 5-9): node numbering, coordinates, nearest node, the r-disc stencil."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from windgraph import Grid, OutsideDomainError, WindgraphError

#: Coordinates are lower + k * s: one rounding of a product and a sum.
COORD_ATOL = 1e-12


# --- numbering and coordinates (eq. 5-7, with the lower bound) -------------------------
def test_spacing_lower_and_mesh_size():
    g = Grid.from_bounds([[-1.0, 3.0], [10.0, 12.0]], (3, 5))
    np.testing.assert_array_equal(g.spacing, [2.0, 0.5])
    np.testing.assert_array_equal(g.lower, [-1.0, 10.0])
    assert g.mesh_size == 2.0
    assert g.n_nodes == 15
    np.testing.assert_array_equal(g.axes[0], [-1.0, 1.0, 3.0])
    np.testing.assert_array_equal(g.axes[1], [10.0, 10.5, 11.0, 11.5, 12.0])


def test_node_numbering_k1_major():
    # i = k1 * N2 + k2, coordinates (x1_min + k1 s1, x2_min + k2 s2): the paper's eq. 6
    # without its dropped lower bound.
    g = Grid.from_bounds([[-1.0, 3.0], [10.0, 12.0]], (3, 5))
    np.testing.assert_array_equal(g.indices([0, 4, 5, 7, 14]), [[0, 0], [0, 4], [1, 0], [1, 2],
                                                                 [2, 4]])
    np.testing.assert_allclose(g.coordinates([0, 4, 5, 7, 14]),
                               [[-1, 10], [-1, 12], [1, 10], [1, 11], [3, 12]], atol=COORD_ATOL)
    all_xy = g.coordinates()
    assert all_xy.shape == (15, 2)
    np.testing.assert_allclose(all_xy[7], [1.0, 11.0], atol=COORD_ATOL)
    # leading shapes are kept
    assert g.coordinates(np.arange(6).reshape(2, 3)).shape == (2, 3, 2)
    assert g.indices(np.arange(6).reshape(3, 2)).shape == (3, 2, 2)


def test_paper_grid_corner_nodes():
    # [-100, 100]^2 at s = 1 (201 x 201): node 0 is (-100, -100), node 200 is (-100, 100),
    # node 201 is (-99, -100), the last node is (100, 100).
    g = Grid.from_bounds([[-100.0, 100.0], [-100.0, 100.0]], (201, 201))
    np.testing.assert_allclose(g.coordinates([0, 200, 201, 40400]),
                               [[-100, -100], [-100, 100], [-99, -100], [100, 100]],
                               atol=COORD_ATOL)
    # the paper's UAV start (-100, -10) is node 90, target (90, 50) is node 38340
    np.testing.assert_array_equal(g.nearest_node([[-100.0, -10.0], [90.0, 50.0]]), [90, 38340])


def test_from_spacing():
    g = Grid.from_spacing([[-100.0, 100.0], [-100.0, 100.0]], 4.0)
    assert g.shape == (51, 51)
    np.testing.assert_array_equal(g.spacing, [4.0, 4.0])
    g = Grid.from_spacing([[0.0, 3.0], [0.0, 1.0]], 0.5)
    assert g.shape == (7, 3)


@pytest.mark.parametrize(
    ("bounds", "shape", "words"),
    [
        ([[0.0, 1.0], [0.0, 1.0]], (1, 3), "N_k >= 2"),
        ([[0.0, 1.0], [0.0, 1.0]], (3, 0), "N_k >= 2"),
        ([[0.0, 1.0], [0.0, 1.0]], (2.0, 3.0), "integers"),
        ([[0.0, 1.0], [0.0, 1.0]], (2, 3, 4), "integers"),
        ([[1.0, 1.0], [0.0, 1.0]], (3, 3), "empty"),
        ([[2.0, 1.0], [0.0, 1.0]], (3, 3), "empty"),
        ([[0.0, np.inf], [0.0, 1.0]], (3, 3), "finite"),
        ([[0.0, np.nan], [0.0, 1.0]], (3, 3), "finite"),
        ([0.0, 1.0, 0.0, 1.0], (3, 3), "shape"),
    ],
)
def test_from_bounds_rejects(bounds, shape, words):
    with pytest.raises(WindgraphError, match=words):
        Grid.from_bounds(bounds, shape)


def test_bounds_read_only_but_caller_array_untouched():
    # The grid must neither alias nor freeze the caller's array (inputs are not mutated).
    b = np.array([[0.0, 1.0], [0.0, 2.0]])
    g = Grid.from_bounds(b, (3, 3))
    with pytest.raises(ValueError):
        g.bounds[0, 0] = 3.0
    assert b.flags.writeable, "Grid.from_bounds made the caller's bounds array read-only"
    b[0, 0] = -5.0
    assert g.bounds[0, 0] == 0.0, "the grid aliases the caller's bounds array"


# --- nearest node (eq. 8-9) ---------------------------------------------------------------
def test_nearest_node_rounds_half_to_even():
    # spacing 1 on [0, 4]: fractional indices .5 go to the even neighbour (numpy.rint)
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    x = np.array([0.5, 1.5, 2.5, 3.5, 0.49, 0.51, 2.4999, 2.5001])
    k = g.nearest_node(np.stack([x, np.zeros_like(x)], -1)) // 5
    np.testing.assert_array_equal(k, [0, 2, 2, 4, 0, 1, 2, 3])
    k2 = g.nearest_node(np.stack([np.zeros_like(x), x], -1)) % 5
    np.testing.assert_array_equal(k2, [0, 2, 2, 4, 0, 1, 2, 3])


def test_nearest_node_with_lower_bound_and_anisotropic_spacing():
    # s = (2, 0.5) with lower bound (-1, 10): the index is rint((x - lower) / s)
    g = Grid.from_bounds([[-1.0, 3.0], [10.0, 12.0]], (3, 5))
    pts = [[0.0, 10.25], [0.0001, 10.25], [2.0, 10.75], [-1.0, 11.7], [3.0, 11.76]]
    # (0, 10.25): fractional (0.5, 0.5) -> (0, 0); (2, 10.75): (1.5, 1.5) -> (2, 2)
    np.testing.assert_array_equal(g.nearest_node(pts), [0, 5, 12, 3, 14])


def test_nearest_node_accepts_leading_shape_and_does_not_mutate():
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 2.0]], (5, 3))
    p = np.array([[[0.1, 0.1], [3.9, 1.9]], [[2.2, 0.9], [1.0, 1.0]]])
    before = p.copy()
    out = g.nearest_node(p)
    assert out.shape == (2, 2)
    np.testing.assert_array_equal(out, [[0, 14], [7, 4]])
    np.testing.assert_array_equal(p, before)


@pytest.mark.parametrize(
    "point",
    [[-0.001, 0.0], [4.001, 1.0], [1.0, -0.01], [1.0, 2.5], [np.nan, 1.0], [np.inf, 0.0],
     [-np.inf, 0.0]],
)
def test_nearest_node_outside_domain_raises(point):
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 2.0]], (5, 3))
    with pytest.raises(OutsideDomainError):
        g.nearest_node([[1.0, 1.0], point])
    assert issubclass(OutsideDomainError, ValueError)


def test_the_outside_domain_message_shows_every_digit():
    # %g printed 4.000001 as 4, a position that looks inside the domain [0, 4]
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 2.0]], (5, 3))
    with pytest.raises(OutsideDomainError, match=r"^position \(4\.000001, 1\.0\) is outside"):
        g.nearest_node([4.000001, 1.0])


def test_nearest_node_on_the_boundary_within_tolerance():
    # a position a rounding error outside the closed domain is on its boundary
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 2.0]], (5, 3))
    eps = 1e-12
    np.testing.assert_array_equal(
        g.nearest_node([[4.0 + eps, 2.0 + eps], [-eps, -eps], [4.0, 0.0]]), [14, 0, 12]
    )
    assert g.contains([[4.0 + eps, 1.0]]).all()
    assert not g.contains([[4.0 + 1e-6, 1.0]]).any()


@given(
    n1=st.integers(2, 30),
    n2=st.integers(2, 30),
    x0=st.floats(-1e3, 1e3),
    y0=st.floats(-1e3, 1e3),
    w=st.floats(0.1, 1e3),
    h=st.floats(0.1, 1e3),
    data=st.data(),
)
def test_coordinates_nearest_node_round_trip(n1, n2, x0, y0, w, h, data):
    g = Grid.from_bounds([[x0, x0 + w], [y0, y0 + h]], (n1, n2))
    nodes = np.arange(g.n_nodes)
    xy = g.coordinates(nodes)
    np.testing.assert_array_equal(g.nearest_node(xy), nodes)
    np.testing.assert_array_equal(g.indices(nodes)[:, 0] * n2 + g.indices(nodes)[:, 1], nodes)
    # any offset strictly inside the node's cell (|frac| < 0.45 per axis) keeps the node
    i = data.draw(st.integers(0, g.n_nodes - 1))
    f = np.array([data.draw(st.floats(-0.45, 0.45)), data.draw(st.floats(-0.45, 0.45))])
    p = np.clip(xy[i] + f * g.spacing, g.bounds[:, 0], g.bounds[:, 1])
    assert int(g.nearest_node(p)) == i


# --- the adjacency stencil ----------------------------------------------------------------
def _brute_force_offsets(grid: Grid, radius: float) -> set[tuple[int, int]]:
    """Offsets realised by node pairs at distance <= r (1e-9 relative), all pairs."""
    xy = grid.coordinates()
    k = grid.indices(np.arange(grid.n_nodes))
    dist = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
    i, j = np.nonzero((dist <= radius * (1 + 1e-9)) & (dist > 0))
    return {tuple(int(v) for v in o) for o in (k[j] - k[i])}


def test_paper_eight_neighbourhood():
    # s = 4, r = 4 sqrt(2): exactly the 8 neighbours, sorted by dk1 then dk2
    g = Grid.from_bounds([[-100.0, 100.0], [-100.0, 100.0]], (51, 51))
    st_ = g.stencil(4.0 * np.sqrt(2.0))
    np.testing.assert_array_equal(
        st_, [[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1]]
    )
    # 4 sqrt(2) rounded the other way is still the 8-neighbourhood (RADIUS_RTOL)
    assert len(g.stencil(4.0 * np.sqrt(2.0) * (1 - 1e-12))) == 8
    # and a radius clearly below it is the 4-neighbourhood
    assert len(g.stencil(5.0)) == 4


@pytest.mark.parametrize(
    ("n", "radius", "count"),
    # the paper's four parameter sets on [-100, 100]^2: lattice points of a disk of
    # squared radius (r/s)^2 = 2, 5, 16, 25 minus the origin (Gauss circle problem)
    [(51, 4.0 * np.sqrt(2.0), 8), (101, 2.0 * np.sqrt(5.0), 20), (151, 16.0 / 3.0, 48),
     (201, 5.0, 80)],
)
def test_paper_stencil_sizes(n, radius, count):
    g = Grid.from_bounds([[-100.0, 100.0], [-100.0, 100.0]], (n, n))
    offsets = g.stencil(radius)
    assert len(offsets) == count
    rr = round((radius / g.mesh_size) ** 2)
    expected = sorted((a, b) for a in range(-5, 6) for b in range(-5, 6)
                      if 0 < a * a + b * b <= rr)
    assert [tuple(o) for o in offsets.tolist()] == expected


def test_stencil_anisotropic():
    # s = (1, 2), r = 2.5: (dk1 * 1)^2 + (dk2 * 2)^2 <= 6.25
    g = Grid.from_bounds([[0.0, 10.0], [0.0, 20.0]], (11, 11))
    np.testing.assert_array_equal(
        g.stencil(2.5),
        [[-2, 0], [-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 1], [1, -1], [1, 0], [1, 1], [2, 0]],
    )
    # r exactly the larger spacing: (0, +-1) and |dk1| <= 2
    np.testing.assert_array_equal(g.stencil(2.0), [[-2, 0], [-1, 0], [0, -1], [0, 1], [1, 0],
                                                   [2, 0]])


def test_stencil_clipped_to_small_grid():
    g = Grid.from_bounds([[0.0, 2.0], [0.0, 2.0]], (3, 3))
    assert len(g.stencil(100.0)) == 24  # every other node of a 3x3 grid
    assert len(g.stencil(0.99)) == 0


def test_stencil_matches_brute_force_on_random_grids():
    rng = np.random.default_rng(20240501)
    for _ in range(30):
        n1, n2 = (int(v) for v in rng.integers(2, 9, 2))
        ext = rng.uniform(0.5, 10.0, 2)
        g = Grid.from_bounds([[0.0, ext[0]], [1.0, 1.0 + ext[1]]], (n1, n2))
        r = float(rng.uniform(0.5, 3.5) * g.spacing.min())
        got = {tuple(o) for o in g.stencil(r).tolist()}
        assert got == _brute_force_offsets(g, r)


def test_extent_is_the_larger_side():
    assert Grid.from_bounds([[0.0, 4.0], [-1.0, 9.0]], (5, 6)).extent == 10.0
    assert Grid.from_spacing([[-120, 120], [0, 60]], 10.0).extent == 240.0


@pytest.mark.parametrize("nodes", [-1, 20, 1.7, "3", True, float("nan"), 1e30, [0, 20]])
def test_coordinates_refuse_what_is_not_a_node_number(nodes):
    """-1 gave [-1, 3] and 20 gave [5, 0] on this 5 x 4 grid (points outside the domain),
    1.7 and True were read as nodes 1, '3' as node 3, 1e30 wrapped."""
    g = Grid.from_bounds([[0.0, 4.0], [0.0, 3.0]], (5, 4))
    with pytest.raises(WindgraphError, match="nodes must be"):
        g.coordinates(nodes)
    with pytest.raises(WindgraphError, match="nodes must be"):
        g.indices(nodes)
    assert g.coordinates([0, 19, 5.0]).tolist() == [[0.0, 0.0], [4.0, 3.0], [1.0, 1.0]]

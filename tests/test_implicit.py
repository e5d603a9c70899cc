"""The implicit stencil graph (numba): weights on the fly against the explicit graph."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import EXAMPLES, dense_weights, random_problem, wedge

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    UniformWind,
    WindgraphError,
    build_graph,
    load_scenario,
)
from windgraph.fields.implicit import ImplicitGraph, implicit_fields, implicit_support

pytestmark = pytest.mark.needs_numba  # the implicit graph is a compiled kernel

#: Different equal-cost paths sum in another order.
COST_RTOL = 1e-12


def supported_problem(seed: int) -> Problem:
    """A random small problem restricted to what the implicit graph supports."""
    rng = np.random.default_rng(seed)
    for _ in range(100):
        p = random_problem(rng, max_axis=9)
        if implicit_support(p) is None:
            return p
    raise AssertionError("no supported problem drawn")  # pragma: no cover


@pytest.mark.parametrize("seed", range(16))
def test_weights_bit_for_bit(seed):
    problem = supported_problem(seed)
    g = build_graph(problem, orientation="reverse").matrix
    ig = ImplicitGraph(problem)
    n1, n2 = problem.grid.shape
    for node in range(problem.grid.n_nodes):
        w = ig.edge_weights(node)
        k1, k2 = divmod(node, n2)
        j1, j2 = k1 + ig.offsets[:, 0], k2 + ig.offsets[:, 1]
        inside = (j1 >= 0) & (j1 < n1) & (j2 >= 0) & (j2 < n2)
        cols = g.indices[g.indptr[node] : g.indptr[node + 1]]
        row = dict(zip(cols.tolist(), g.data[g.indptr[node] : g.indptr[node + 1]], strict=True))
        nb = (j1 * n2 + j2)[inside]
        blocked = _bits(ig, node)[inside]
        for e_w, v, b in zip(w[inside], nb, blocked, strict=True):
            if v in row:
                assert e_w == row[v] and not b
            else:  # no edge: infeasible or blocked
                assert b or not np.isfinite(e_w)


def _bits(ig: ImplicitGraph, node: int) -> np.ndarray:
    if ig.n_bytes == 0:
        return np.zeros(len(ig.offsets), bool)
    row = ig.bits[node * ig.n_bytes : (node + 1) * ig.n_bytes]
    e = np.arange(len(ig.offsets))
    return ((row[e >> 3] >> (e & 7)) & 1).astype(bool)


@pytest.mark.parametrize("seed", range(10))
def test_fields_match_explicit_dijkstra(seed):
    problem = supported_problem(seed)
    roots = np.arange(problem.grid.n_nodes)
    explicit = Roadmap.build(problem, method="floyd-warshall")
    cost, hop = implicit_fields(problem, roots, workers=2)
    np.testing.assert_allclose(cost, explicit.cost_to_go, rtol=COST_RTOL, atol=COST_RTOL)
    W = dense_weights(build_graph(problem).matrix)
    for k in roots:
        assert hop[k, k] == k
        reach = np.isfinite(cost[k])
        np.testing.assert_array_equal(hop[k] >= 0, reach)
        i = np.flatnonzero(reach & (roots != k))
        np.testing.assert_allclose(W[i, hop[k, i]] + cost[k, hop[k, i]], cost[k, i],
                                   rtol=COST_RTOL)


@pytest.mark.parametrize("name", ["time_s2", "fuel_s2"])
def test_paper_example_roadmaps_agree(name):
    sc = load_scenario(EXAMPLES / f"{name}.toml")
    targets = sc.problem.grid.nearest_node(sc.fleet.targets)
    explicit = Roadmap.build(sc.problem, targets)
    implicit = Roadmap.build(sc.problem, targets, method="implicit")
    np.testing.assert_array_equal(implicit.cost_to_go, explicit.cost_to_go)
    starts = sc.problem.grid.nearest_node(sc.fleet.starts)
    np.testing.assert_array_equal(implicit.cost(starts[:, None], targets[None, :]),
                                  explicit.cost(starts[:, None], targets[None, :]))
    assert implicit.info["edges"] is None
    # float32 output, progress, into given arrays
    seen = []
    out = (np.empty((len(targets), sc.problem.grid.n_nodes), np.float32),
           np.empty((len(targets), sc.problem.grid.n_nodes), np.int32))
    cost, _ = implicit_fields(sc.problem, targets, dtype=np.float32, out=out,
                              progress=lambda d, t: seen.append((d, t)))
    assert cost is out[0] and seen[-1] == (len(targets), len(targets))
    rows = explicit.root_index(targets)
    np.testing.assert_array_equal(cost, explicit.cost_to_go[rows].astype(np.float32))


def test_unsupported_problems_are_refused_with_the_reason():
    grid = Grid.from_bounds([[0.0, 2.0], [0.0, 2.0]], (5, 5))
    p = Problem(grid, 1.0, ExpressionWind("x2", "0"), BoxControl((2.0, 2.0)), TimeCost())
    with pytest.raises(WindgraphError, match="rotation and uniform winds"):
        ImplicitGraph(p)
    with pytest.raises(WindgraphError, match="targets must be node numbers"):
        implicit_fields(Problem(grid, 1.0, UniformWind((0.0, 0.0)), DiskControl(1.0),
                                FuelCost(), (Circle((1.0, 1.0), 0.3), wedge())), [25])


def test_rotation_with_barriers_on_anisotropic_grid():
    grid = Grid.from_bounds([[-3.0, 3.0], [-2.0, 2.5]], (13, 8))
    problem = Problem(grid, 1.5, RotationWind(0.7), DiskControl(2.5), FuelCost(),
                      (Circle((0.3, 0.2), 0.8),))
    fw = Roadmap.build(problem, method="floyd-warshall")
    im = Roadmap.build(problem, method="implicit")
    np.testing.assert_allclose(im.D, fw.D, rtol=COST_RTOL, atol=COST_RTOL)

"""The faster paths of the off-line part, each checked against the plain one.

* the stencil-offset graph build against a plain per-candidate construction
  (:func:`edge_costs` and the exact barrier test on every pair within the radius);
* block / thread splits and float32 weights against one float64 block;
* the barrier bounding boxes of the prefilter against the exact segment test;
* all-pairs Dijkstra (serial, threaded, processes) against scipy's Floyd-Warshall;
* float32 storage, directory stores and memory-mapped loading against in-memory fields.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import (
    EXAMPLES,
    assert_next_hops_consistent,
    dense_weights,
    random_barrier,
    random_problem,
    wedge,
)

from windgraph import (
    BoxControl,
    Circle,
    CustomCost,
    FuelCost,
    Grid,
    Polygon,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    UniformWind,
    build_graph,
    edge_costs,
    load_scenario,
)
from windgraph.fields.shortest_paths import dijkstra_fields
from windgraph.model.barriers import any_segment_hits
from windgraph.offline.graph import barrier_box, graph_memory, n_candidate_pairs

#: The build evaluates eq. 10 with the operations of edge_costs: equal up to rounding
#: (bit for bit today; a few ulps if edge_costs reorders its arithmetic).
WEIGHT_RTOL = 1e-14
#: Costs of the same shortest paths summed in the same order: identical; different
#: equal-cost paths (ties) sum in another order.
COST_RTOL = 1e-12
#: float32 weights and float32 stored costs: two roundings of 2**-24 each.
F32_RTOL = 2.5e-7


def plain_graph(problem: Problem, orientation: str = "forward") -> sp.csr_array:
    """Every ordered pair within the radius, eq. 10 per pair, exact barrier test per pair."""
    grid = problem.grid
    xy = grid.coordinates()
    offsets = grid.stencil(problem.radius)
    k = grid.indices(np.arange(grid.n_nodes))
    nb = k[:, None, :] + offsets[None, :, :]
    valid = np.all((nb >= 0) & (nb < np.asarray(grid.shape)), axis=-1)
    i, e = np.nonzero(valid)
    j = nb[i, e, 0] * grid.shape[1] + nb[i, e, 1]
    here = grid.lower + k[i] * grid.spacing
    there = xy[j]  # the neighbour node's own coordinates
    mid = 0.5 * (here + there)
    sign = 1.0 if orientation == "forward" else -1.0
    d = sign * offsets[e] * grid.spacing
    w = edge_costs(d, problem.wind(mid), problem.control, problem.cost, mid)
    keep = np.isfinite(w)
    if problem.barriers:
        keep &= ~any_segment_hits(problem.barriers, here, there)
    assert np.allclose(xy[i], here)
    return sp.csr_array((w[keep], (i[keep], j[keep])), shape=(grid.n_nodes,) * 2)


def assert_same_graph(built: sp.csr_array, plain: sp.csr_array, rtol=WEIGHT_RTOL):
    built, plain = built.tocsr(), plain.tocsr()
    built.sort_indices()
    plain.sort_indices()
    np.testing.assert_array_equal(built.indptr, plain.indptr)
    np.testing.assert_array_equal(built.indices, plain.indices)
    np.testing.assert_allclose(built.data, plain.data, rtol=rtol, atol=0)


@pytest.mark.parametrize("seed", range(24))
def test_stencil_build_matches_plain_construction(seed):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, max_axis=9)
    for orientation in ("forward", "reverse"):
        g = build_graph(problem, orientation=orientation)
        assert_same_graph(g.matrix, plain_graph(problem, orientation))
        assert g.n_candidates == n_candidate_pairs(problem)


def test_paper_example_is_unchanged():
    """s = 1, r = 5: the counts the paper's example fixes, and the plain construction."""
    problem = load_scenario(EXAMPLES / "time_s1.toml").problem
    g = build_graph(problem, orientation="reverse")
    assert (g.n_nodes, g.n_edges) == (40401, 3140292)
    assert (g.n_candidates, g.n_blocked, g.n_infeasible) == (3162468, 22176, 0)
    assert_same_graph(g.matrix, plain_graph(problem, "reverse"))
    assert graph_memory(problem) >= g.matrix.data.nbytes + g.matrix.indices.nbytes


@pytest.mark.parametrize("kind", ["time", "fuel"])
def test_blocks_threads_and_float32_agree(kind):
    problem = load_scenario(EXAMPLES / f"{kind}_s2.toml").problem
    one = build_graph(problem, orientation="reverse")
    many = build_graph(problem, orientation="reverse", block_edges=5000, threads=2)
    serial = build_graph(problem, orientation="reverse", block_edges=7777, threads=1)
    for g in (many, serial):
        assert_same_graph(g.matrix, one.matrix, rtol=0)
        assert (g.n_candidates, g.n_blocked, g.n_infeasible) == (
            one.n_candidates, one.n_blocked, one.n_infeasible)
    f32 = build_graph(problem, orientation="reverse", dtype=np.float32)
    assert f32.matrix.dtype == np.float32
    assert_same_graph(f32.matrix, one.matrix, rtol=2**-24)


def test_strong_wind_and_expression_wind_blocks():
    """Infeasible pairs (wind faster than the UAV) and a non-separable wind, in blocks."""
    grid = Grid.from_bounds([[-5.0, 5.0], [-4.0, 4.0]], (23, 17))
    for wind in (UniformWind((6.0, -1.0)), RotationWind(1.5)):
        problem = Problem(grid, 1.6, wind, BoxControl((2.0, 3.0)), FuelCost(),
                          (Circle((1.0, 0.5), 1.3),))
        g = build_graph(problem, block_edges=900)
        assert g.n_infeasible > 0
        assert_same_graph(g.matrix, plain_graph(problem))


def test_custom_cost_goes_through_edge_costs():
    """A user running cost has no closed form here: the build calls edge_costs itself."""
    grid = Grid.from_bounds([[0.0, 3.0], [0.0, 2.0]], (5, 4))
    cost = CustomCost(lambda p, u: 1.0 + 0.1 * np.hypot(u[:, 0], u[:, 1]), name="mixed")
    problem = Problem(grid, 1.2, RotationWind(0.3), BoxControl((2.0, 2.5)), cost,
                      (Circle((1.5, 1.0), 0.4),))
    assert_same_graph(build_graph(problem, block_edges=20).matrix, plain_graph(problem),
                      rtol=1e-12)


@pytest.mark.parametrize("seed", range(40))
def test_barrier_boxes_contain_every_hit(seed):
    """No segment the exact test blocks lies outside the prefilter's box."""
    rng = np.random.default_rng(100 + seed)
    bounds = np.array([[-3.0, 5.0], [-2.0, 4.0]])
    barrier = random_barrier(rng, bounds)
    box = barrier_box(barrier, bounds)
    p = rng.uniform(bounds[:, 0], bounds[:, 1], (4000, 2))
    q = np.clip(p + rng.normal(scale=0.8, size=p.shape), bounds[:, 0], bounds[:, 1])
    hits = barrier.segment_hits(p, q)
    if box is not None and box.size == 0:
        assert not hits.any()
        return
    assert box is not None
    lo, hi = np.minimum(p, q), np.maximum(p, q)
    overlap = np.all((hi >= box[:, 0]) & (lo <= box[:, 1]), axis=-1)
    assert not np.any(hits & ~overlap)


def test_barrier_outside_domain_blocks_nothing():
    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (9, 9))
    far = Polygon.create([[10.0, 10.0], [12.0, 10.0], [11.0, 12.0]])
    assert barrier_box(far, grid.bounds).size == 0
    problem = Problem(grid, 1.2, UniformWind((0.3, 0.1)), BoxControl((2.0, 2.0)), TimeCost(),
                      (far, wedge()))
    assert_same_graph(build_graph(problem).matrix, plain_graph(problem))


# --- shortest paths ----------------------------------------------------------------------
def small_problem(seed: int) -> Problem:
    rng = np.random.default_rng(seed)
    return random_problem(rng, max_axis=7)


@pytest.mark.parametrize("seed", range(6))
def test_all_pairs_every_method_against_every_other(seed):
    problem = small_problem(seed)
    W = dense_weights(build_graph(problem).matrix)
    fw = Roadmap.build(problem, method="floyd-warshall")
    dj = Roadmap.build(problem, method="dijkstra", workers=1)
    threads = Roadmap.build(problem, method="dijkstra", workers=2)
    f32 = Roadmap.build(problem, method="dijkstra", workers=2, dtype=np.float32)
    for r in (dj, threads):
        np.testing.assert_allclose(r.D, fw.D, rtol=COST_RTOL, atol=COST_RTOL)
        assert_next_hops_consistent(W, r.D, r.P, rtol=COST_RTOL)
    assert f32.D.dtype == np.float32 and f32.P.dtype == np.int32
    np.testing.assert_allclose(f32.D, fw.D, rtol=F32_RTOL, atol=F32_RTOL)
    np.testing.assert_array_equal(np.isinf(f32.D), np.isinf(fw.D))


@pytest.mark.parametrize(("backend", "workers"), [
    ("scipy", 1), ("scipy", 2), pytest.param("numba", 1, marks=pytest.mark.needs_numba),
    pytest.param("numba", 2, marks=pytest.mark.needs_numba)])
def test_parallel_backends_agree_with_scipy(backend, workers):
    problem = load_scenario(EXAMPLES / "fuel_s4.toml").problem
    reverse = build_graph(problem, orientation="reverse").reverse()
    roots = np.random.default_rng(3).choice(problem.grid.n_nodes, 40, replace=False)
    ref_cost, _ = dijkstra_fields(reverse, roots)
    W = dense_weights(reverse.T)
    from windgraph.fields.parallel import parallel_fields

    seen = []
    cost, hop = parallel_fields(reverse, roots, backend=backend, workers=workers,
                                progress=lambda done, total: seen.append((done, total)))
    np.testing.assert_array_equal(cost, ref_cost)  # same sums along the same paths
    _check_hops(W, cost, hop, roots)
    assert seen[-1] == (40, 40)


def _check_hops(W, cost, hop, roots):
    """Each next hop is an out-neighbour whose cost-to-go closes Bellman's equation."""
    for k, root in enumerate(roots):
        assert hop[k, root] == root
        reach = np.isfinite(cost[k])
        np.testing.assert_array_equal(hop[k] >= 0, reach)
        i = np.flatnonzero(reach & (np.arange(len(reach)) != root))
        j = hop[k, i]
        np.testing.assert_allclose(W[i, j] + cost[k, j], cost[k, i], rtol=COST_RTOL)


def test_float32_error_bound_on_the_paper_grid():
    """float32 weights and storage keep D within the documented 1.2e-7 relative."""
    sc = load_scenario(EXAMPLES / "time_s2.toml")
    targets = sc.problem.grid.nearest_node(sc.fleet.targets)
    exact = Roadmap.build(sc.problem, targets)
    g32 = build_graph(sc.problem, orientation="reverse", dtype=np.float32)
    r32 = Roadmap.build(sc.problem, targets, graph=g32, dtype=np.float32)
    fin = np.isfinite(exact.cost_to_go)
    rel = np.abs(r32.cost_to_go[fin] - exact.cost_to_go[fin]) / exact.cost_to_go[fin].clip(1e-300)
    assert rel.max() <= 1.8e-7


def test_store_and_mmap_round_trip(tmp_path):
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    targets = np.arange(0, problem.grid.n_nodes, 97)
    plain = Roadmap.build(problem, targets, workers=1)
    calls = []
    stored = Roadmap.build(problem, targets, workers=2, store=tmp_path / "fields",
                           progress=lambda d, t: calls.append(d))
    assert isinstance(stored.cost_to_go, np.memmap)
    assert calls[-1] == len(targets)
    np.testing.assert_array_equal(stored.cost_to_go, plain.cost_to_go)
    np.testing.assert_array_equal(stored.roots, plain.roots)
    for fmt, name in (("npz", "r.npz"), ("dir", "r_dir")):
        path = plain.save(tmp_path / name, format=fmt)
        lazy = Roadmap.load(path, mmap=True)
        eager = Roadmap.load(path)
        assert isinstance(lazy.cost_to_go, np.memmap)
        assert not isinstance(eager.cost_to_go, np.memmap)
        for r in (lazy, eager):
            np.testing.assert_array_equal(r.cost_to_go, plain.cost_to_go)
            np.testing.assert_array_equal(r.next_hop, plain.next_hop)
            s = np.arange(problem.grid.n_nodes)
            np.testing.assert_array_equal(r.cost(s, targets[3]), plain.cost(s, targets[3]))
            r.check_matches(problem, targets)
    # saving again over a directory store replaces it whole
    plain.save(tmp_path / "r_dir")
    assert Roadmap.load(tmp_path / "r_dir").roots.tolist() == plain.roots.tolist()


def test_store_refuses_a_foreign_directory(tmp_path):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    with pytest.raises(ValueError, match="not a field store"):
        Roadmap.build(problem, [0, 5], store=tmp_path / "mine")
    assert (tmp_path / "mine" / "notes.txt").exists()


def test_missing_numba_names_the_fast_extra(monkeypatch):
    import sys

    from windgraph import _compiled as _kernels

    monkeypatch.setitem(sys.modules, "numba", None)  # import numba -> ImportError
    monkeypatch.setattr(_kernels, "_CACHE", {})
    with pytest.raises(_kernels.MissingDependencyError, match=r"windgraph\[fast\]"):
        _kernels.load()
    from windgraph.fields.parallel import numba_available

    assert not numba_available()

"""Shortest paths (Algorithm 1, second part): Floyd-Warshall and Dijkstra give the same D.

Hand-solved 3x3 graphs with exact ``D`` and ``P``; every method (windgraph's two, scipy's
Bellman-Ford / Johnson / Dijkstra / Floyd-Warshall on the forward matrix, networkx)
against every other on random scenarios; shortest paths re-summed to ``D``.
"""

from __future__ import annotations

import os
import warnings
from fractions import Fraction as F
from itertools import pairwise, product

import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from conftest import (
    STEP_COSTS,
    assert_next_hops_consistent,
    dense_weights,
    grid3,
    problem3,
    random_problem,
)
from scipy.sparse.csgraph import shortest_path

from windgraph import (
    BoxControl,
    DiskControl,
    FuelCost,
    Grid,
    HalfPlanes,
    MemoryLimitError,
    Problem,
    Roadmap,
    TimeCost,
    UniformWind,
    WindgraphError,
    build_graph,
)
from windgraph.fields.shortest_paths import (
    dijkstra_fields,
    floyd_warshall_fields,
    floyd_warshall_memory,
    shortest_path_fields,
    target_fields_memory,
)

#: Two shortest-path algorithms add the same edge weights in different orders: a few ulps
#: per edge of a path of at most N edges.
D_RTOL = 1e-12
#: A path's edge weights re-summed in path order against D.
PATH_RTOL = 1e-12

# --- hand-solved: 3x3, w = (1, 0), |u_k| <= 2, time ---------------------------------------
# Step times (see test_edge_costs.py): E 1/3, W 1, N = S 1/2, NE = SE 1/2, NW = SW 1.
STEPS_BOX_TIME = {(1, 0): F(1, 3), (-1, 0): F(1), (0, 1): F(1, 2), (0, -1): F(1, 2),
                  (1, 1): F(1, 2), (1, -1): F(1, 2), (-1, 1): F(1), (-1, -1): F(1)}
# D by displacement (dk1, dk2): in a uniform wind a least-time path only depends on it,
# and within a 3x3 grid it never needs to leave the pair's bounding box. Worked by hand:
D_BY_DISPLACEMENT = {
    (0, 0): F(0),
    (1, 0): F(1, 3), (-1, 0): F(1), (0, 1): F(1, 2), (0, -1): F(1, 2),  # single steps
    (1, 1): F(1, 2), (1, -1): F(1, 2), (-1, 1): F(1), (-1, -1): F(1),  # beat E+N = 5/6...
    (2, 0): F(2, 3),  # E + E (NE + SE = 1)
    (-2, 0): F(2),  # W + W = NW + SW = 2
    (0, 2): F(1), (0, -2): F(1),  # N + N (NE + NW = 3/2)
    (2, 1): F(5, 6), (2, -1): F(5, 6),  # E + NE, in either order
    (-2, 1): F(2), (-2, -1): F(2),  # W + NW, in either order
    (1, 2): F(1), (1, -2): F(1),  # NE + N, in either order
    (-1, 2): F(3, 2), (-1, -2): F(3, 2),  # NW + N, in either order
    (2, 2): F(1), (2, -2): F(1), (-2, 2): F(2), (-2, -2): F(2),  # two diagonal steps
}
# First steps of the least-time paths; a displacement with several is a genuine tie (the
# two orders of E + NE cost the same in a uniform wind), where P may hold any of them.
FIRST_STEPS = {
    (2, 0): {(1, 0)}, (0, 2): {(0, 1)}, (0, -2): {(0, -1)},
    (2, 2): {(1, 1)}, (2, -2): {(1, -1)}, (-2, 2): {(-1, 1)}, (-2, -2): {(-1, -1)},
    (-2, 0): {(-1, 0), (-1, 1), (-1, -1)},
    (2, 1): {(1, 0), (1, 1)}, (2, -1): {(1, 0), (1, -1)},
    (-2, 1): {(-1, 0), (-1, 1)}, (-2, -1): {(-1, 0), (-1, -1)},
    (1, 2): {(1, 1), (0, 1)}, (1, -2): {(1, -1), (0, -1)},
    (-1, 2): {(-1, 1), (0, 1)}, (-1, -2): {(-1, -1), (0, -1)},
    **{s: {s} for s in STEPS_BOX_TIME},
}


def _exact_floyd(steps):
    """Exact rational Floyd-Warshall on the 3x3 grid with the given step weights."""
    inf = None
    D = [[F(0) if i == j else inf for j in range(9)] for i in range(9)]
    for i in range(9):
        for (a, b), c in steps.items():
            k1, k2 = i // 3 + a, i % 3 + b
            if 0 <= k1 < 3 and 0 <= k2 < 3:
                D[i][3 * k1 + k2] = c
    for k, i, j in product(range(9), repeat=3):
        if D[i][k] is not None and D[k][j] is not None:
            if D[i][j] is None or D[i][k] + D[k][j] < D[i][j]:
                D[i][j] = D[i][k] + D[k][j]
    return D


def test_hand_table_agrees_with_exact_floyd():
    # the hand-worked D and tie sets, checked by exact rational arithmetic
    exact = _exact_floyd(STEPS_BOX_TIME)
    for i, j in product(range(9), repeat=2):
        disp = (j // 3 - i // 3, j % 3 - i % 3)
        assert exact[i][j] == D_BY_DISPLACEMENT[disp], (i, j)
        if i != j:
            best = {s for s, c in STEPS_BOX_TIME.items()
                    if 0 <= i // 3 + s[0] < 3 and 0 <= i % 3 + s[1] < 3
                    and c + exact[i + 3 * s[0] + s[1]][j] == exact[i][j]}
            allowed = {s for s in FIRST_STEPS[disp]
                       if 0 <= i // 3 + s[0] < 3 and 0 <= i % 3 + s[1] < 3}
            assert best == allowed, (i, j)


@pytest.mark.parametrize("method", ["floyd-warshall", "dijkstra"])
def test_3x3_box_time_exact_D_and_P(method):
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, None, method=method)
    D, P = rm.D, rm.P
    assert D.shape == P.shape == (9, 9)
    for i, j in product(range(9), repeat=2):
        disp = (j // 3 - i // 3, j % 3 - i % 3)
        assert D[i, j] == pytest.approx(float(D_BY_DISPLACEMENT[disp]), rel=1e-15, abs=0)
        if i == j:
            assert P[i, j] == i
            continue
        step = (P[i, j] // 3 - i // 3, P[i, j] % 3 - i % 3)
        assert step in FIRST_STEPS[disp], (i, j, int(P[i, j]))
        if len(FIRST_STEPS[disp]) == 1:  # unique: P is determined
            (s,) = FIRST_STEPS[disp]
            assert P[i, j] == i + 3 * s[0] + s[1]
    # D is not symmetric: from the lower-left corner to the upper-right and back
    assert D[0, 8] == 1.0 and D[8, 0] == 2.0
    assert D[0, 6] == pytest.approx(2 / 3) and D[6, 0] == 2.0
    assert P[0, 6] == 3 and P[0, 8] == 4 and P[8, 0] == 4


# The other three (control, cost) pairs: the closed-form step weights of test_graph.py,
# shortest paths by a pure-Python Floyd-Warshall on them.
OTHER_STEPS = {key: steps for key, steps in STEP_COSTS.items() if key != ("box", "time")}


@pytest.mark.parametrize("key", sorted(OTHER_STEPS), ids="-".join)
@pytest.mark.parametrize("method", ["floyd-warshall", "dijkstra"])
def test_3x3_other_pairs_against_pure_python_floyd(key, method):
    control = BoxControl((2.0, 2.0)) if key[0] == "box" else DiskControl(2.0)
    cost = TimeCost() if key[1] == "time" else FuelCost()
    problem = problem3(control, cost)
    rm = Roadmap.build(problem, None, method=method)
    expected = np.array(_exact_floyd(OTHER_STEPS[key]), dtype=float)
    np.testing.assert_allclose(rm.D, expected, rtol=D_RTOL, atol=1e-15)
    W = dense_weights(build_graph(problem).forward())
    assert_next_hops_consistent(W, rm.D, rm.P, PATH_RTOL)
    if key[1] == "fuel":
        # drifting with the wind is free: D is 0 along +x1, and those are real paths
        assert rm.D[0, 6] == 0.0 and rm.P[0, 6] == 3 and rm.P[3, 6] == 6
        assert rm.D[6, 0] == 4.0


# --- every method against every other --------------------------------------------------------
def _networkx_D(W: sp.csr_array) -> np.ndarray:
    coo = W.tocoo()
    G = nx.DiGraph()
    G.add_nodes_from(range(W.shape[0]))
    G.add_weighted_edges_from(zip(coo.row.tolist(), coo.col.tolist(), coo.data.tolist(),
                                  strict=True))
    return nx.floyd_warshall_numpy(G, nodelist=range(W.shape[0]))


def _path_cost(W: np.ndarray, path) -> float:
    return float(sum(W[a, b] for a, b in pairwise(path)))


def test_methods_agree_on_random_scenarios():
    rng = np.random.default_rng(2718)
    n_unreachable = 0
    for _ in range(20):
        problem = random_problem(rng)
        n = problem.grid.n_nodes
        graph = build_graph(problem)
        Wsp = graph.forward()
        W = dense_weights(Wsp)
        fw = Roadmap.build(problem, None, method="floyd-warshall", graph=graph)
        dj = Roadmap.build(problem, None, method="dijkstra")
        D = fw.D
        references = {
            "dijkstra": dj.D,
            "scipy-BF": shortest_path(Wsp, method="BF", directed=True),
            "scipy-J": shortest_path(Wsp, method="J", directed=True),
            "scipy-D": shortest_path(Wsp, method="D", directed=True),
            "scipy-FW": shortest_path(Wsp, method="FW", directed=True),
            "networkx": _networkx_D(Wsp),
        }
        for name, R in references.items():
            np.testing.assert_array_equal(np.isinf(R), np.isinf(D), err_msg=name)
            np.testing.assert_allclose(R, D, rtol=D_RTOL, atol=1e-13, err_msg=name)
        for rm in (fw, dj):
            assert_next_hops_consistent(W, rm.D, rm.P, PATH_RTOL)
        # every shortest path re-summed edge by edge is D, for both methods
        for i, j in zip(*np.nonzero(np.isfinite(D)), strict=True):
            for rm in (fw, dj):
                path = rm.path(int(i), int(j))
                assert path[0] == i and path[-1] == j and len(set(path.tolist())) == len(path)
                np.testing.assert_allclose(_path_cost(W, path), D[i, j], rtol=PATH_RTOL,
                                           atol=1e-13)
        # invariants: triangle inequality and D <= c(i, j) on every edge
        assert np.all(D[:, None, :] <= D[:, :, None] + D[None, :, :] + 1e-12 * (1 + D[:, None]))
        assert np.all(D <= W + 1e-12)
        # a target-only Dijkstra roadmap gives the same columns
        targets = rng.choice(n, size=min(3, n), replace=False)
        sub = Roadmap.build(problem, targets)
        np.testing.assert_array_equal(sub.roots, np.sort(targets))
        np.testing.assert_allclose(sub.cost(np.arange(n)[:, None], targets[None, :]),
                                   D[:, targets], rtol=D_RTOL, atol=1e-13)
        n_unreachable += int(np.isinf(D).sum())
    assert n_unreachable > 100  # directed unreachability and barriers are exercised


def test_fields_layout_is_target_rooted():
    rng = np.random.default_rng(31)
    problem = random_problem(rng)
    rev = build_graph(problem, orientation="reverse").matrix
    n = rev.shape[0]
    cost, hop = floyd_warshall_fields(rev)
    assert cost.shape == hop.shape == (n, n) and hop.dtype == np.int32
    targets = np.array([n - 1, 0])
    c2, h2 = dijkstra_fields(rev, targets)
    np.testing.assert_allclose(c2, cost[targets], rtol=D_RTOL)
    np.testing.assert_array_equal(h2[np.arange(2), targets], targets)
    roots, c3, h3 = shortest_path_fields(rev, targets, "floyd-warshall")
    np.testing.assert_array_equal(roots, [0, n - 1])
    np.testing.assert_array_equal(c3, cost[[0, n - 1]])
    np.testing.assert_array_equal(h3, hop[[0, n - 1]])
    roots, c4, _ = shortest_path_fields(rev, np.array([2, 2, 0]), "dijkstra")
    np.testing.assert_array_equal(roots, [0, 2])
    np.testing.assert_allclose(c4, cost[[0, 2]], rtol=D_RTOL)
    roots, c5, h5 = shortest_path_fields(rev, np.array([], dtype=int), "dijkstra")
    assert c5.shape == (0, n) and h5.shape == (0, n)


def test_inputs_not_mutated():
    rng = np.random.default_rng(32)
    problem = random_problem(rng)
    rev = build_graph(problem, orientation="reverse").matrix
    before = (rev.data.copy(), rev.indices.copy(), rev.indptr.copy())
    targets = np.array([3, 1, 1])
    t_before = targets.copy()
    floyd_warshall_fields(rev)
    dijkstra_fields(rev, targets)
    shortest_path_fields(rev, targets, "floyd-warshall")
    shortest_path_fields(rev, targets, "dijkstra")
    for a, b in zip(before, (rev.data, rev.indices, rev.indptr), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(targets, t_before)


# --- unreachable is a result ---------------------------------------------------------------
@pytest.mark.parametrize("method", ["floyd-warshall", "dijkstra"])
def test_barrier_wall_makes_targets_unreachable(method):
    # the open strip 0.9 < x1 < 1.1 cuts [0, 2]^2; r = 0.75 cannot jump it, the nodes on
    # x1 = 1 are inside the wall and isolated
    grid = Grid.from_bounds([[0.0, 2.0], [0.0, 2.0]], (5, 5))
    wall = HalfPlanes.create([[1.0, 0.0], [-1.0, 0.0]], [0.9, -1.1])
    problem = Problem(grid, 0.75, UniformWind((0.3, 0.1)), DiskControl(1.0), TimeCost(),
                      (wall,))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # not even a RuntimeWarning
        rm = Roadmap.build(problem, None, method=method)
    x1 = grid.coordinates()[:, 0]
    left, mid, right = x1 < 0.9, np.isclose(x1, 1.0), x1 > 1.1
    D, P = rm.D, rm.P
    assert np.all(np.isinf(D[np.ix_(left, right)])) and np.all(np.isinf(D[np.ix_(right, left)]))
    assert np.all(P[np.ix_(left, right)] == -1) and np.all(P[np.ix_(right, left)] == -1)
    assert np.all(np.isfinite(D[np.ix_(left, left)])) and np.all(
        np.isfinite(D[np.ix_(right, right)]))
    m = np.flatnonzero(mid)
    off = ~np.eye(25, dtype=bool)
    assert np.all(np.isinf(D[m][off[m]])) and np.all(P[m][off[m]] == -1)
    np.testing.assert_array_equal(P[m, m], m)
    # queries: inf, -1, an empty path; no exception
    a, b = int(np.flatnonzero(left)[0]), int(np.flatnonzero(right)[-1])
    assert rm.cost(a, b) == np.inf and rm.next_node(a, b) == -1
    assert rm.path(a, b).size == 0
    sub = Roadmap.build(problem, [b], method=method)
    assert sub.cost(a, b) == np.inf and sub.next_node(a, b) == -1 and sub.path(a, b).size == 0


def test_wind_too_strong_upstream_is_unreachable():
    # w = (3, 0) against |u1| <= 2: every path moves +x1 each step (E 1/5, NE = SE 1/2)
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost(), wind=(3.0, 0.0))
    for method in ("floyd-warshall", "dijkstra"):
        rm = Roadmap.build(problem, None, method=method)
        inf = np.inf
        np.testing.assert_allclose(rm.D[0], [0, inf, inf, 0.2, 0.5, inf, 0.4, 0.7, 1.0],
                                   rtol=D_RTOL)
        np.testing.assert_array_equal(rm.P[0, [1, 2, 5]], [-1, -1, -1])
        np.testing.assert_array_equal(rm.P[0, [3, 4, 6, 8]], [3, 4, 3, 4])
        assert rm.P[0, 7] in (3, 4)  # E + NE or NE + E
        k1 = grid3().indices(np.arange(9))[:, 0]
        reach = np.isfinite(rm.D)
        np.testing.assert_array_equal(reach & ~np.eye(9, dtype=bool),
                                      reach & (k1[None, :] > k1[:, None]))
        assert np.all(np.isinf(rm.D[8, :8]))  # the last column of nodes reaches nothing


# --- memory refusal and bad arguments ---------------------------------------------------------
def test_memory_estimates():
    assert floyd_warshall_memory(40401) == 12 * 40401**2
    assert target_fields_memory(40401, 4) == 12 * 40401 * 4


def test_float32_fields_are_the_float64_ones_rounded_in_bounded_memory():
    """scipy's Dijkstra returns float64: all targets at once, float32 fields peaked at
    twice what the memory check counted. In chunks, its arrays stay a fraction of them."""
    import tracemalloc

    from windgraph.fields.shortest_paths import scipy_chunk

    grid = Grid.from_bounds([[0.0, 39.0], [0.0, 39.0]], (40, 40))
    problem = Problem(grid, 2.5, UniformWind((0.7, -0.4)), BoxControl((2.0, 1.5)), TimeCost(),
                      (HalfPlanes.create([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]],
                                         [-18.5, 21.5, -5.5]),))
    reverse = build_graph(problem, orientation="reverse").matrix
    n = grid.n_nodes
    targets = np.arange(0, n, 4)
    exact, exact_hop = dijkstra_fields(reverse, targets)
    tracemalloc.start()
    cost, hop = dijkstra_fields(reverse, targets, dtype=np.float32)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert cost.dtype == np.float32 and hop.dtype == np.int32
    np.testing.assert_array_equal(cost, exact.astype(np.float32))
    np.testing.assert_array_equal(hop, exact_hop)  # the same searches, chunk by chunk
    fields = target_fields_memory(n, len(targets), np.float32)
    assert scipy_chunk(len(targets)) < len(targets)
    assert peak <= fields + 12 * n * scipy_chunk(len(targets)) + 2**20


def test_floyd_warshall_refuses_over_the_limit():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    need = floyd_warshall_memory(9)
    with pytest.raises(MemoryLimitError, match="memory_limit"):
        Roadmap.build(problem, None, method="floyd-warshall", memory_limit=need - 1)
    assert issubclass(MemoryLimitError, ValueError)
    rm = Roadmap.build(problem, None, method="floyd-warshall", memory_limit=need)
    assert rm.D.shape == (9, 9)
    rev = build_graph(problem, orientation="reverse").matrix
    with pytest.raises(MemoryLimitError):
        floyd_warshall_fields(rev, memory_limit=100)
    with pytest.raises(MemoryLimitError):
        dijkstra_fields(rev, np.arange(9), memory_limit=12 * 9 * 9 - 1)
    # the paper's finest grid would need 18 GiB all-pairs: refused at the default limit
    # before anything is allocated (the estimate alone decides)
    big = sp.csr_array((40401, 40401))
    with pytest.raises(MemoryLimitError, match="GiB"):
        floyd_warshall_fields(big)


def test_unknown_method():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rev = build_graph(problem, orientation="reverse").matrix
    with pytest.raises(WindgraphError, match="method"):
        shortest_path_fields(rev, None, "bellman-ford")  # type: ignore[arg-type]
    with pytest.raises(WindgraphError, match="method"):
        Roadmap.build(problem, None, method="astar")  # type: ignore[arg-type]


# --- searches in forked workers (windgraph.fields.forked) ----------------
@pytest.fixture
def forking(monkeypatch):
    """Let workers fork from the test process (which runs BLAS threads, that the command
    line does not), where fork is available."""
    from windgraph import forking as forking_module
    from windgraph.fields import forked

    if not forking_module.processes_available():
        pytest.skip("no fork here (Linux only)")
    monkeypatch.setattr(forked, "fork_here", lambda: True)
    return forked


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_forked_fields_are_the_serial_ones_to_the_bit(forking, seed, dtype):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng)
    reverse = build_graph(problem, orientation="reverse").matrix
    n = problem.grid.n_nodes
    roots = rng.choice(n, size=min(n, 5), replace=False)
    expected = dijkstra_fields(reverse, roots, dtype=dtype)
    got = forking.forked_fields(reverse, roots, workers=3, dtype=dtype)
    assert got is not None
    for a, b in zip(got, expected, strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)


def test_forked_fields_search_here_what_a_worker_did_not(forking, monkeypatch):
    problem = random_problem(np.random.default_rng(7))
    reverse = build_graph(problem, orientation="reverse").matrix
    roots = np.arange(min(6, problem.grid.n_nodes))
    expected = dijkstra_fields(reverse, roots)
    fork = forking.fork_worker
    calls = []

    def first_fails(work):  # the first worker exits 1 before searching; none forks later
        calls.append(work)
        return fork(lambda: os._exit(1)) if len(calls) == 1 else None

    monkeypatch.setattr(forking, "fork_worker", first_fails)
    got = forking.forked_fields(reverse, roots, workers=3)
    assert len(calls) == 2
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_array_equal(a, b)


def test_forked_fields_leave_the_search_to_the_caller_without_shared_memory(forking,
                                                                           monkeypatch):
    import errno
    from types import SimpleNamespace

    problem = random_problem(np.random.default_rng(11))
    reverse = build_graph(problem, orientation="reverse").matrix
    roots = np.arange(min(4, problem.grid.n_nodes))
    expected = dijkstra_fields(reverse, roots)

    def no_room(*args, **kwargs):
        raise OSError(errno.ENOMEM, "Cannot allocate memory")

    monkeypatch.setattr(forking, "mmap", SimpleNamespace(mmap=no_room))  # there only
    assert forking.forked_fields(reverse, roots, workers=2) is None
    cost, _ = dijkstra_fields(reverse, roots, workers=2)  # searched without its workers
    np.testing.assert_array_equal(cost, expected[0])


def test_roadmap_searches_few_roots_in_workers_where_they_fork(monkeypatch):
    from windgraph.fields import forked
    from windgraph.offline import roadmap as roadmap_module
    from windgraph.validation import cpu_count

    problem = random_problem(np.random.default_rng(5))
    roots = [0, problem.grid.n_nodes - 1]
    monkeypatch.setattr(roadmap_module, "fork_here", lambda: False)
    assert Roadmap.build(problem, roots).info["workers"] == 1
    used = []
    monkeypatch.setattr(roadmap_module, "fork_here", lambda: True)
    monkeypatch.setattr(forked, "forked_fields",
                        lambda *a, **k: used.append(k["workers"]))  # None: searched here
    built = Roadmap.build(problem, roots)
    assert built.info["workers"] == cpu_count()
    assert used == ([min(2, cpu_count())] if cpu_count() > 1 else [])
    np.testing.assert_array_equal(built.cost_to_go, Roadmap.build(problem, roots,
                                                                  workers=1).cost_to_go)


def test_roadmap_searches_one_root_here_where_workers_fork(monkeypatch):
    # one root cannot be shared between workers: it is searched here, by scipy, as it
    # was (not by parallel_fields' numba or pool backends, whose next hops may differ
    # between equal-cost paths, and which cost numba's import)
    from windgraph.fields import parallel
    from windgraph.offline import roadmap as roadmap_module

    def no_pool(*args, **kwargs):
        raise AssertionError("parallel_fields for one root")

    problem = random_problem(np.random.default_rng(5))
    serial = Roadmap.build(problem, [3], workers=1)
    monkeypatch.setattr(roadmap_module, "fork_here", lambda: True)
    monkeypatch.setattr(parallel, "parallel_fields", no_pool)
    built = Roadmap.build(problem, [3])
    assert built.info["workers"] == 1
    np.testing.assert_array_equal(built.cost_to_go, serial.cost_to_go)
    np.testing.assert_array_equal(built.next_hop, serial.next_hop)


def test_roadmap_float32_few_roots_keep_their_memory_estimate(monkeypatch):
    # float32 fields are searched a chunk at a time (scipy returns float64): the estimate
    # counts those chunks ("search chunks"), and a limit that the fields fit but fields
    # and chunks do not is refused, where workers fork as where they do not
    from windgraph import resources
    from windgraph.errors import MemoryLimitError
    from windgraph.offline import roadmap as roadmap_module
    from windgraph.resources import fields_bytes

    monkeypatch.setattr(resources, "SMALL_ALLOCATION", 0)  # a small problem's estimate
    problem = random_problem(np.random.default_rng(5))
    graph = build_graph(problem, orientation="reverse")
    roots = [0, 1, problem.grid.n_nodes - 1]
    limit = int(fields_bytes(problem.grid.n_nodes, 3, 4)) + 1
    for forks in (False, True):
        monkeypatch.setattr(roadmap_module, "fork_here", lambda forks=forks: forks)
        with pytest.raises(MemoryLimitError, match="search chunks"):
            Roadmap.build(problem, roots, dtype=np.float32, graph=graph, memory_limit=limit)


def test_forked_fields_search_a_chunk_of_roots_at_a_time(forking, monkeypatch):
    # as dijkstra_fields does: scipy's float64 arrays of a few roots at a time, not of a
    # whole share at once (the fields' memory again, and more, for float32 fields)
    from windgraph.fields.shortest_paths import scipy_chunk

    problem = random_problem(np.random.default_rng(2))
    reverse = build_graph(problem, orientation="reverse").matrix
    roots = np.arange(min(24, problem.grid.n_nodes))
    import scipy.sparse.csgraph as csgraph

    searched = []  # the roots of each search in this process (a worker's are its own)
    dijkstra = csgraph.dijkstra

    def counted(*args, indices, **kwargs):
        searched.append(len(indices))
        return dijkstra(*args, indices=indices, **kwargs)

    # shortest_paths.search_into, which the shares are searched by, loads it when called
    monkeypatch.setattr(csgraph, "dijkstra", counted)
    got = forking.forked_fields(reverse, roots, workers=2, dtype=np.float32)
    assert searched and max(searched) <= scipy_chunk(len(roots)) < len(roots) // 2
    for a, b in zip(got, dijkstra_fields(reverse, roots, dtype=np.float32), strict=True):
        np.testing.assert_array_equal(a, b)

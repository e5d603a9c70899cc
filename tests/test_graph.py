"""The directed r-disc graph with eq. 10 weights (Section 3.2, Algorithm 1 first part)."""

from __future__ import annotations

import os

import numpy as np
import pytest
import shapely
from conftest import EXAMPLES, STEP_COSTS, grid3, problem3, random_problem, wedge

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    FuelCost,
    Grid,
    Problem,
    TimeCost,
    UniformWind,
    WindgraphError,
    build_graph,
    edge_costs,
    load_scenario,
)

#: Edge weights from the hand-written closed forms: rounding only.
WEIGHT_RTOL = 1e-12
#: A brute-force graph computes d and the midpoint from node coordinates, build_graph
#: from index offsets: the same numbers up to a few ulps.
NAIVE_RTOL = 1e-11
#: float32 weights: one rounding to single precision.
FLOAT32_RTOL = 2**-23

CONTROLS = {"box": BoxControl((2.0, 2.0)), "disk": DiskControl(2.0)}
COSTS = {"time": TimeCost(), "fuel": FuelCost()}


def expected_3x3(steps: dict) -> np.ndarray:
    """Dense expected weights, nan where there is no edge."""
    W = np.full((9, 9), np.nan)
    for i in range(9):
        for (a, b), c in steps.items():
            k1, k2 = i // 3 + a, i % 3 + b
            if 0 <= k1 < 3 and 0 <= k2 < 3:
                W[i, 3 * k1 + k2] = c
    return W


def dense(matrix) -> np.ndarray:
    """Sparse weights to dense with nan for missing edges (explicit zeros stay 0)."""
    coo = matrix.tocoo()
    out = np.full(matrix.shape, np.nan)
    out[coo.row, coo.col] = coo.data
    return out


@pytest.mark.parametrize("key", sorted(STEP_COSTS), ids="-".join)
def test_3x3_weights_hand_solved(key):
    problem = problem3(CONTROLS[key[0]], COSTS[key[1]])
    graph = build_graph(problem)
    np.testing.assert_allclose(dense(graph.forward()), expected_3x3(STEP_COSTS[key]),
                               rtol=WEIGHT_RTOL, atol=1e-15)
    # corners have 3 neighbours, edge midpoints 5, the centre 8: 4*3 + 4*5 + 8 = 40
    assert graph.n_edges == 40 and graph.n_candidates == 40
    assert graph.n_blocked == 0 and graph.n_infeasible == 0
    assert graph.n_nodes == 9


@pytest.mark.parametrize("key", sorted(STEP_COSTS), ids="-".join)
def test_3x3_is_directed(key):
    W = dense(build_graph(problem3(CONTROLS[key[0]], COSTS[key[1]])).forward())
    # with the wind, against the wind: c(i, j) != c(j, i)
    for i, j in [(0, 3), (3, 6), (4, 7), (1, 5), (4, 8), (0, 4)]:
        assert W[i, j] < W[j, i], (i, j)
    # across the wind the two directions cost the same (the wind is along x1)
    np.testing.assert_allclose(W[0, 1], W[1, 0], rtol=WEIGHT_RTOL)


@pytest.mark.parametrize("orientation", ["forward", "reverse"])
def test_zero_fuel_drift_edges_are_stored(orientation):
    # c((1, 0)) = 0 (a free drift): an explicit zero, still an edge, in both orientations
    graph = build_graph(problem3(CONTROLS["box"], FuelCost()), orientation=orientation)
    for m in (graph.forward(), graph.reverse(), graph.matrix):
        assert m.nnz == 40
        assert np.count_nonzero(m.data == 0.0) == 6  # the six +x1 steps
    fwd = graph.forward()
    assert fwd[0, 3] == 0.0 and 3 in fwd[[0]].indices


def test_reverse_is_the_transpose():
    rng = np.random.default_rng(101)
    for _ in range(10):
        problem = random_problem(rng)
        fwd = build_graph(problem, orientation="forward")
        rev = build_graph(problem, orientation="reverse")
        assert fwd.orientation == "forward" and rev.orientation == "reverse"
        a, b = fwd.forward().tocoo(), rev.forward().tocoo()
        # same edges; weights equal up to the rounding of the midpoint, which the reverse
        # build reaches from the other end of the segment
        np.testing.assert_array_equal(np.isnan(dense(fwd.forward())),
                                      np.isnan(dense(rev.forward())))
        np.testing.assert_allclose(dense(fwd.forward()), dense(rev.forward()),
                                   rtol=NAIVE_RTOL, atol=1e-14)
        np.testing.assert_array_equal(dense(fwd.reverse()), dense(fwd.forward()).T)
        np.testing.assert_array_equal(dense(rev.reverse()), dense(rev.matrix))
        assert a.nnz == b.nnz
        assert (fwd.n_candidates, fwd.n_blocked, fwd.n_infeasible) == (
            rev.n_candidates, rev.n_blocked, rev.n_infeasible)


def test_blocks_and_float32_give_the_same_graph():
    rng = np.random.default_rng(102)
    for _ in range(8):
        problem = random_problem(rng)
        ref = build_graph(problem)
        for block in (1, 7, 64):
            g = build_graph(problem, block_edges=block)
            np.testing.assert_array_equal(dense(g.forward()), dense(ref.forward()))
            assert g.n_candidates == ref.n_candidates
            assert g.n_blocked == ref.n_blocked and g.n_infeasible == ref.n_infeasible
        g32 = build_graph(problem, dtype=np.float32)
        assert g32.forward().dtype == np.float32
        np.testing.assert_allclose(dense(g32.forward()), dense(ref.forward()),
                                   rtol=FLOAT32_RTOL)
        # csr indices sorted and unique per row
        m = ref.forward()
        for i in range(m.shape[0]):
            row = m.indices[m.indptr[i]:m.indptr[i + 1]]
            assert np.all(np.diff(row) > 0)


def _naive_graph(problem: Problem) -> tuple[np.ndarray, int, int, int]:
    """All pairs of nodes, O(N^2): distance, shapely barrier test, eq. 10 per pair."""
    grid = problem.grid
    xy = grid.coordinates()
    dist = np.linalg.norm(xy[:, None] - xy[None, :], axis=-1)
    i, j = np.nonzero((dist > 0) & (dist <= problem.radius * (1 + 1e-9)))
    p, q = xy[i], xy[j]
    lines = shapely.linestrings(np.stack([p, q], 1))
    blocked = np.zeros(len(i), dtype=bool)
    for b in problem.barriers:
        if isinstance(b, Circle):
            blocked |= shapely.distance(shapely.Point(b.center), lines) < b.radius
        else:
            blocked |= shapely.relate_pattern(lines, b.as_polygon(grid.bounds), "T********")
    mid = 0.5 * (p + q)
    c = edge_costs(q - p, problem.wind(mid), problem.control, problem.cost, mid)
    keep = np.isfinite(c) & ~blocked
    W = np.full((grid.n_nodes, grid.n_nodes), np.nan)
    W[i[keep], j[keep]] = c[keep]
    return W, len(i), int(np.count_nonzero(blocked & np.isfinite(c))), int(
        np.count_nonzero(~np.isfinite(c)))


def test_against_naive_all_pairs_construction():
    rng = np.random.default_rng(103)
    n_blocked = n_infeasible = 0
    for _ in range(25):
        problem = random_problem(rng, max_axis=9)
        graph = build_graph(problem)
        W, cand, blocked, infeasible = _naive_graph(problem)
        got = dense(graph.forward())
        np.testing.assert_array_equal(np.isnan(got), np.isnan(W))
        np.testing.assert_allclose(got, W, rtol=NAIVE_RTOL, atol=1e-14)
        assert graph.n_candidates == cand
        assert graph.n_blocked == blocked and graph.n_infeasible == infeasible
        n_blocked += blocked
        n_infeasible += infeasible
    assert n_blocked > 50 and n_infeasible > 50  # the random set exercises both


def test_anisotropic_grid_weights():
    # s = (0.5, 2), r = 2.1: the stencil holds (dk1, 0) for |dk1| <= 4 and (0, +-1), ...
    grid = Grid.from_bounds([[0.0, 2.0], [0.0, 4.0]], (5, 3))
    problem = Problem(grid, 2.1, UniformWind((0.5, 0.0)), DiskControl(1.5), TimeCost())
    W = dense(build_graph(problem).forward())
    node = grid.nearest_node
    # along x1 with the wind: ground speed 0.5 + 1.5 = 2; against it 1
    np.testing.assert_allclose(W[node((0, 0)), node((2, 0))], 2.0 / 2.0, rtol=WEIGHT_RTOL)
    np.testing.assert_allclose(W[node((2, 0)), node((0, 0))], 2.0 / 1.0, rtol=WEIGHT_RTOL)
    # across: g = sqrt(V^2 - |w|^2) = sqrt(2)
    np.testing.assert_allclose(W[node((1, 0)), node((1, 2))], 2.0 / np.sqrt(2.0),
                               rtol=WEIGHT_RTOL)
    # (0.5, 2) has length sqrt(4.25) ~ 2.06 <= 2.1: an edge; (1, 2) ~ 2.24 is not
    assert np.isfinite(W[node((0, 0)), node((0.5, 2))])
    assert np.isnan(W[node((0, 0)), node((1, 2))])


def test_wind_too_strong_leaves_only_downwind_edges():
    # w = (3, 0) beats |u1| <= 2: no step may go against x1 or hold x1 still
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost(), wind=(3.0, 0.0))
    graph = build_graph(problem)
    W = dense(graph.forward())
    k1 = grid3().indices(np.arange(9))[:, 0]
    i, j = np.nonzero(~np.isnan(W))
    assert np.all(k1[j] == k1[i] + 1)
    # E: 6, NE: 4, SE: 4; E costs 1/5, NE and SE max(1/5, 1/2) = 1/2
    assert graph.n_edges == 14 and graph.n_infeasible == 26
    np.testing.assert_allclose(W[0, 3], 0.2, rtol=WEIGHT_RTOL)
    np.testing.assert_allclose(W[0, 4], 0.5, rtol=WEIGHT_RTOL)


def test_paper_eight_neighbourhood_graph():
    # s = 4, r = 4 sqrt(2), the wedge: every node has its in-domain 8 neighbours, less those
    # whose segment enters the open wedge; the rotating wind (|w_k| <= 8 < 10) never forbids.
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    grid = problem.grid
    graph = build_graph(problem)
    assert graph.n_nodes == 2601
    assert graph.n_candidates == 20200  # 2 * (2 * 50 * 51) + 2 * (2 * 50 * 50)
    assert graph.n_infeasible == 0
    W = graph.forward()
    deg = np.diff(W.indptr)
    k = grid.indices(np.arange(grid.n_nodes))
    interior = np.all((k > 0) & (k < 50), axis=1)
    xy = grid.coordinates()
    offsets = grid.stencil(problem.radius)
    assert len(offsets) == 8
    triangle = shapely.Polygon([(0.0, 60.0), (10.0, 140.0), (-10.0, 140.0)])
    expected_deg = np.zeros(grid.n_nodes, dtype=int)
    for o in offsets:
        nb = k + o
        ok = np.all((nb >= 0) & (nb <= 50), axis=1)
        src = np.flatnonzero(ok)
        dst = nb[ok, 0] * 51 + nb[ok, 1]
        lines = shapely.linestrings(np.stack([xy[src], xy[dst]], 1))
        free = ~shapely.relate_pattern(lines, triangle, "T********")
        np.add.at(expected_deg, src[free], 1)
        # and exactly those edges exist
        np.testing.assert_array_equal(np.asarray(W[src, dst]).ravel() > 0, free)
    np.testing.assert_array_equal(deg, expected_deg)
    far = interior & ~np.asarray(shapely.dwithin(shapely.points(xy), triangle, 4.1))
    assert np.all(deg[far] == 8)
    inside = wedge().contains(xy)
    assert inside.sum() == 14  # x1 = 0: x2 = 64..100 (10), x1 = +-4: x2 = 96, 100 (4)
    assert np.all(deg[inside] == 0) and W[:, np.flatnonzero(inside)].nnz == 0
    assert graph.n_blocked == 164 and graph.n_edges == 20036


def test_problem_rejects_radius_below_spacing():
    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    for r in (0.5, 0.0, -1.0, np.inf, np.nan):
        with pytest.raises(WindgraphError, match="radius"):
            Problem(grid, r, UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost())


def test_problem_rejects_a_radius_that_splits_the_graph_into_lines():
    """Spacings 5 and 4, r = 4.5: edges along x2 only, no two columns joined."""
    grid = Grid.from_bounds([[0.0, 10.0], [0.0, 8.0]], (3, 3))
    with pytest.raises(WindgraphError,
                       match=r"spacing 5 along x1.*at least the largest spacing, 5"):
        Problem(grid, 4.5, UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost())
    assert Problem(grid, 5.0, UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost()).radius == 5


# --- the graph built by a forked worker (windgraph.offline.background) -------------------
def _same_graph(a, b) -> None:
    """Two graphs identical to the bit: CSR arrays, counts, orientation."""
    assert a.orientation == b.orientation
    assert (a.n_candidates, a.n_blocked, a.n_infeasible) == (
        b.n_candidates, b.n_blocked, b.n_infeasible)
    for name in ("data", "indices", "indptr"):
        x, y = getattr(a.matrix, name), getattr(b.matrix, name)
        assert x.dtype == y.dtype and np.array_equal(x, y), name


@pytest.fixture
def forking(monkeypatch):
    """Let workers fork from the test process (which runs BLAS threads, that the command
    line does not: see windgraph.cli._one_blas_thread), where fork is available."""
    from windgraph import forking as forking_module
    from windgraph.offline import background

    if not forking_module.processes_available():
        pytest.skip("no fork here (Linux only)")
    monkeypatch.setattr(background, "fork_here", lambda: True)
    return background


@pytest.mark.parametrize("seed", range(6))
def test_background_graph_is_build_graph_to_the_bit(forking, seed):
    # random problems: barriers, infeasible edges (winds up to 6 against controls from
    # 1.5), both orientations and float types
    problem = random_problem(np.random.default_rng(seed))
    orientation = ("forward", "reverse")[seed % 2]
    dtype = (np.float64, np.float32)[seed // 3]
    pending = forking.BackgroundGraph.start(problem, orientation=orientation, dtype=dtype)
    assert pending is not None
    with pending:
        graph = pending.result()
    _same_graph(graph, build_graph(problem, orientation=orientation, dtype=dtype))
    assert graph.belongs_to(problem) and graph.seconds > 0


def test_background_graph_of_the_paper_with_its_barrier(forking):
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    with forking.BackgroundGraph.start(problem) as pending:
        graph = pending.result()
    expected = build_graph(problem, orientation="reverse")
    assert expected.n_blocked > 0  # the wedge cuts edges
    _same_graph(graph, expected)


def test_background_graph_built_here_when_the_worker_fails(forking, monkeypatch):
    problem = random_problem(np.random.default_rng(3))

    def fails(*args):
        raise MemoryError("the worker ran out of memory")

    monkeypatch.setattr(forking, "_work", fails)  # the forked worker raises, exits 1
    with forking.BackgroundGraph.start(problem) as pending:
        graph = pending.result()
    _same_graph(graph, build_graph(problem, orientation="reverse"))


def test_background_graph_cancelled_leaves_no_worker(forking, monkeypatch):
    import time

    monkeypatch.setattr(forking, "_work", lambda *args: time.sleep(60))
    pending = forking.BackgroundGraph.start(random_problem(np.random.default_rng(1)))
    pid = pending._pid
    with pending:
        pass  # left without result(): the worker is killed and reaped
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)
    with pytest.raises(WindgraphError, match="collected or cancelled"):
        pending.result()


def test_background_graph_checks_its_arguments_before_forking(forking, monkeypatch):
    from windgraph.errors import MemoryLimitError

    def no_fork(work):
        raise AssertionError("forked")

    monkeypatch.setattr(forking, "fork_worker", no_fork)
    problem = random_problem(np.random.default_rng(2))
    with pytest.raises(WindgraphError, match="orientation must be"):
        forking.BackgroundGraph.start(problem, orientation="sideways")
    paper = load_scenario(EXAMPLES / "time_s1.toml").problem  # 3.1 million edges
    with pytest.raises(MemoryLimitError, match="memory limit"):
        forking.BackgroundGraph.start(paper, memory_limit=2**22)


def test_no_background_graph_where_workers_cannot_fork(monkeypatch):
    from windgraph.offline import background

    monkeypatch.setattr(background, "fork_here", lambda: False)
    assert background.BackgroundGraph.start(random_problem(np.random.default_rng(0))) is None


def test_background_graph_frees_a_failed_workers_memory_before_building(forking,
                                                                        monkeypatch):
    # a worker killed for memory leaves its pages in the shared mapping: they go before
    # the graph is built again here (else the build here needs the memory twice)
    problem = random_problem(np.random.default_rng(4))
    built = []

    def fills_then_dies(problem, orientation, dtype, block_edges, sizes, buffer):
        buffer[:] = b"\x01" * len(buffer)
        os._exit(137)

    def build_here(*args, **kwargs):
        built.append(pending._buffer.closed)
        return build_graph(*args, **kwargs)

    monkeypatch.setattr(forking, "_work", fills_then_dies)
    monkeypatch.setattr(forking, "build_graph", build_here)
    with forking.BackgroundGraph.start(problem) as pending:
        graph = pending.result()
    assert built == [True]
    _same_graph(graph, build_graph(problem, orientation="reverse"))


def test_no_background_graph_without_room_for_its_shared_arrays(forking, monkeypatch):
    import mmap

    def no_room(*args):
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(mmap, "mmap", no_room)
    assert forking.BackgroundGraph.start(random_problem(np.random.default_rng(0))) is None

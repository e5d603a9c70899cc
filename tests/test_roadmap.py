"""The roadmap: build, query (cost, next hop, path), save and load; the paper's example."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import (
    EXAMPLES,
    assert_next_hops_consistent,
    dense_weights,
    problem3,
    random_problem,
)

from windgraph import (
    BoxControl,
    CustomCost,
    MemoryLimitError,
    Roadmap,
    RoadmapMismatchError,
    RotationWind,
    TimeCost,
    WindgraphError,
    build_graph,
    load_scenario,
)
from windgraph.model.problem import Problem

#: Two shortest-path methods, or a path re-summed: a few ulps per edge.
D_RTOL = 1e-12


@pytest.fixture(scope="module")
def paper_time_s1():
    """The paper's Section 4.1 time-optimal example at s = 1, r = 5, to its 4 targets."""
    scenario = load_scenario(EXAMPLES / "time_s1.toml")
    grid = scenario.problem.grid
    fleet = scenario.require_fleet()
    starts, targets = grid.nearest_node(fleet.starts), grid.nearest_node(fleet.targets)
    return scenario, starts, targets, Roadmap.build(scenario.problem, targets)


def test_paper_example_time_s1(paper_time_s1):
    _, starts, targets, rm = paper_time_s1
    assert rm.info["nodes"] == 40401
    assert rm.info["edges"] == 3140292
    np.testing.assert_array_equal(starts, [90, 110, 4110, 4130])
    np.testing.assert_array_equal(targets, [38340, 38315, 28170, 30170])
    costs = rm.cost(starts[:, None], targets[None, :])
    assert costs.shape == (4, 4)
    np.testing.assert_array_equal(np.round(costs[0], 4), [13.2968, 13.6629, 14.6176, 15.6916])
    assert np.all(np.isfinite(costs))
    assert rm.method == "dijkstra" and not rm.is_all_pairs
    np.testing.assert_array_equal(rm.roots, np.sort(targets))


def test_paper_example_paths_resum(paper_time_s1):
    scenario, starts, targets, rm = paper_time_s1
    W = build_graph(scenario.problem).forward()
    for s, t in zip(starts, targets, strict=True):
        path = rm.path(int(s), int(t))
        assert path[0] == s and path[-1] == t
        total = float(np.sum(W[path[:-1], path[1:]]))
        np.testing.assert_allclose(total, rm.cost(s, t), rtol=D_RTOL)
        # the path never enters the wedge
        assert not scenario.problem.blocked(scenario.problem.grid.coordinates(path)).any()


# --- queries ----------------------------------------------------------------------------------
def test_target_roadmap_matches_all_pairs():
    rng = np.random.default_rng(41)
    for _ in range(6):
        problem = random_problem(rng)
        n = problem.grid.n_nodes
        full = Roadmap.build(problem, None, method="floyd-warshall")
        targets = rng.choice(n, size=min(4, n), replace=False)
        for method in ("dijkstra", "floyd-warshall"):
            sub = Roadmap.build(problem, targets, method=method)
            assert not sub.is_all_pairs or n <= 4
            src = np.arange(n)[:, None]
            np.testing.assert_allclose(sub.cost(src, targets[None, :]), full.D[:, targets],
                                       rtol=D_RTOL, atol=1e-13)
            hop = sub.next_node(src, targets[None, :])
            assert hop.shape == (n, len(targets))
            np.testing.assert_array_equal(hop == -1, np.isinf(full.D[:, targets]))
        W = dense_weights(build_graph(problem).forward())
        assert_next_hops_consistent(W, full.D, full.P, D_RTOL)


def test_query_shapes_and_path_edge_cases():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, None, method="floyd-warshall")
    assert rm.is_all_pairs and rm.n_nodes == 9
    assert rm.cost(0, 8).shape == () and rm.cost(0, 8) == 1.0
    assert rm.cost([0, 1, 2], 8).shape == (3,)
    assert rm.cost(np.arange(9)[:, None], np.arange(9)[None, :]).shape == (9, 9)
    np.testing.assert_array_equal(rm.cost(np.arange(9)[:, None], np.arange(9)[None, :]), rm.D)
    np.testing.assert_array_equal(rm.next_node(np.arange(9)[:, None], np.arange(9)[None, :]),
                                  rm.P)
    np.testing.assert_array_equal(rm.path(4, 4), [4])
    np.testing.assert_array_equal(rm.path(0, 8), [0, 4, 8])
    np.testing.assert_array_equal(rm.path(8, 0), [8, 4, 0])
    np.testing.assert_array_equal(rm.path(0, 6), [0, 3, 6])
    assert rm.D.dtype == np.float64 and rm.P.dtype == np.int32


def test_root_index_refuses_a_node_that_is_not_a_root():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, [8, 2])
    np.testing.assert_array_equal(rm.roots, [2, 8])
    np.testing.assert_array_equal(rm.root_index([8, 2, 8]), [1, 0, 1])
    for bad in (5, 0):
        with pytest.raises(WindgraphError, match="not a root"):
            rm.cost(0, bad)
        with pytest.raises(WindgraphError, match="not a root"):
            rm.next_node(0, bad)
    for bad in (9, -1):  # not even a node: refused too, naming it
        with pytest.raises(WindgraphError) as info:
            rm.cost(0, bad)
        assert str(bad) in str(info.value)
    with pytest.raises(WindgraphError, match="not a root"):
        rm.path(0, 5)
    with pytest.raises(WindgraphError, match="all-pairs"):
        _ = rm.D
    with pytest.raises(WindgraphError, match="all-pairs"):
        _ = rm.P


@pytest.mark.parametrize("targets", [None, [8, 2]], ids=["all-pairs", "targets"])
def test_out_of_range_nodes_are_rejected(targets):
    # node numbers outside 0..N-1 are bad input (a WindgraphError naming them), never a
    # silently wrapped index (-1 would read node N-1) nor a bare IndexError
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, targets, method="floyd-warshall")
    for source in (-1, 9):
        with pytest.raises(WindgraphError):
            rm.cost(source, 8)
        with pytest.raises(WindgraphError):
            rm.next_node(source, 8)
    if targets is None:
        for target in (-1, 9):
            with pytest.raises(WindgraphError):
                rm.cost(0, target)


def test_roadmap_without_roots_refuses_queries():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, [])
    assert rm.cost_to_go.shape == (0, 9) and rm.next_hop.shape == (0, 9)
    with pytest.raises(WindgraphError, match="not a root"):
        rm.cost(0, 3)


def test_build_with_a_given_graph_and_info():
    rng = np.random.default_rng(43)
    problem = random_problem(rng)
    ref = Roadmap.build(problem, [0, 1])
    for orientation in ("forward", "reverse"):
        g = build_graph(problem, orientation=orientation)
        rm = Roadmap.build(problem, [0, 1], graph=g)
        np.testing.assert_array_equal(rm.cost_to_go, ref.cost_to_go)
        np.testing.assert_array_equal(rm.next_hop, ref.next_hop)
    for key in ("nodes", "edges", "blocked_pairs", "infeasible_pairs", "seconds_graph",
                "seconds_shortest_paths"):
        assert key in ref.info
    assert ref.info["nodes"] == problem.grid.n_nodes
    assert ref.info["edges"] == build_graph(problem).n_edges


def test_build_does_not_mutate_targets():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    targets = np.array([8, 2, 8])
    Roadmap.build(problem, targets)
    Roadmap.build(problem, targets, method="floyd-warshall")
    np.testing.assert_array_equal(targets, [8, 2, 8])


def test_memory_limit_through_build():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    with pytest.raises(MemoryLimitError):
        Roadmap.build(problem, None, method="floyd-warshall", memory_limit=100)
    with pytest.raises(MemoryLimitError):
        Roadmap.build(problem, [0, 1], memory_limit=12 * 9 * 2 - 1)
    Roadmap.build(problem, [0, 1], memory_limit=12 * 9 * 2)


# --- files ------------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["dijkstra", "floyd-warshall"])
def test_save_load_round_trip(tmp_path, method):
    rng = np.random.default_rng(44)
    problem = random_problem(rng)
    targets = None if method == "floyd-warshall" else [0, problem.grid.n_nodes - 1]
    rm = Roadmap.build(problem, targets, method=method)
    path = rm.save(tmp_path / "sub" / "roadmap.npz")
    assert path.exists()
    assert sorted(p.name for p in path.parent.iterdir()) == ["roadmap.npz"]  # no temp file
    back = Roadmap.load(path)
    np.testing.assert_array_equal(back.roots, rm.roots)
    np.testing.assert_array_equal(back.cost_to_go, rm.cost_to_go)
    np.testing.assert_array_equal(back.next_hop, rm.next_hop)
    assert back.cost_to_go.dtype == rm.cost_to_go.dtype
    assert back.next_hop.dtype == rm.next_hop.dtype
    assert back.method == method and back.fingerprint == rm.fingerprint != ""
    assert back.info == json.loads(json.dumps(rm.info))
    np.testing.assert_array_equal(back.grid.bounds, rm.grid.bounds)
    assert back.grid.shape == rm.grid.shape
    back.check_matches(problem, targets)
    t = rm.roots
    np.testing.assert_array_equal(back.cost(np.arange(rm.n_nodes)[:, None], t[None, :]),
                                  rm.cost(np.arange(rm.n_nodes)[:, None], t[None, :]))
    # saving again over the same file replaces it
    rm.save(path)
    np.testing.assert_array_equal(Roadmap.load(path).cost_to_go, rm.cost_to_go)


def test_load_errors(tmp_path):
    with pytest.raises(WindgraphError, match="cannot read"):
        Roadmap.load(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip file")
    with pytest.raises(WindgraphError, match="cannot read"):
        Roadmap.load(junk)
    partial = tmp_path / "partial.npz"
    np.savez(partial, roots=np.arange(3))
    with pytest.raises(WindgraphError, match="cannot read"):
        Roadmap.load(partial)
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    good = Roadmap.build(problem, [0]).save(tmp_path / "good.npz")
    with np.load(good) as z:
        arrays = dict(z)
    meta = json.loads(str(arrays["meta"]))
    meta["version"] = 999
    arrays["meta"] = np.array(json.dumps(meta))
    future = tmp_path / "future.npz"
    np.savez(future, **arrays)
    with pytest.raises(WindgraphError, match="version"):
        Roadmap.load(future)


def test_check_matches(tmp_path):
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, [0, 4])
    rm.check_matches(problem)
    rm.check_matches(problem, [4])
    same = problem3(BoxControl((2.0, 2.0)), TimeCost())
    assert same.fingerprint == problem.fingerprint
    rm.check_matches(same, [0, 4])
    with pytest.raises(WindgraphError, match="not a root"):
        rm.check_matches(problem, [1])
    other = problem3(BoxControl((2.0, 2.0)), TimeCost(), wind=(1.0, 0.1))
    assert other.fingerprint != problem.fingerprint
    with pytest.raises(RoadmapMismatchError):
        rm.check_matches(other)
    rotated = Problem(problem.grid, problem.radius, RotationWind(0.1), problem.control,
                      problem.cost)
    with pytest.raises(RoadmapMismatchError):
        rm.check_matches(rotated)
    # a problem with a user cost has no fingerprint: a roadmap can never be matched to it
    custom = Problem(problem.grid, problem.radius, problem.wind, problem.control,
                     CustomCost(lambda p, u: np.ones(u.shape[:-1])))
    assert custom.fingerprint == ""
    with pytest.raises(RoadmapMismatchError):
        Roadmap.build(custom, [0]).check_matches(custom)


def test_fractional_target_nodes_are_refused():
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    with pytest.raises(WindgraphError, match="integer node numbers"):
        Roadmap.build(problem, [1.5])
    # whole numbers given as floats are node numbers
    assert Roadmap.build(problem, np.array([3.0, 5.0])).roots.tolist() == [3, 5]


def test_positions_given_as_target_nodes_are_refused():
    """``targets=[[50.0, 0.0]]`` (a position) was read as the nodes 50 and 0."""
    problem = load_scenario(EXAMPLES / "time_s4.toml").problem
    with pytest.raises(WindgraphError, match=r"shape \(1, 2\) \(positions\? use "
                                             r"grid\.nearest_node\)"):
        Roadmap.build(problem, [[50.0, 0.0]])

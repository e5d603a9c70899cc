"""Scale benchmarks of the off-line part (issue 5): one JSON record per workload.

Every record: ``workload``, ``size``, ``nodes``, ``edges``, ``seconds`` (per phase),
``peak_rss_mib`` (of the workload's own process), ``comparators`` (each with its seconds
and ``ratio`` = comparator seconds / windgraph seconds, measured in the same run) and
``notes``. ``workloads(quick)`` runs them; ``--quick`` shrinks the slow ones and skips
the slowest comparator (scipy Floyd-Warshall at s=2, about ten minutes), saying so.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import Phases, isolated, peak_rss_mib

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _load(name):
    from windgraph import load_scenario

    return load_scenario(EXAMPLES / f"{name}.toml")


def _fine_problem(n: int):
    """The paper's time example on an n x n grid with r = 5 s."""
    from windgraph import Grid, Problem

    sc = _load("time_s1")
    p = sc.problem
    grid = Grid.from_bounds(p.grid.bounds, (n, n))
    return Problem(grid, 5 * grid.mesh_size, p.wind, p.control, p.cost, p.barriers), sc.fleet


def _record(workload, size, nodes, edges, phases, comparators=None, notes=""):
    return {"workload": workload, "size": size, "nodes": int(nodes),
            "edges": None if edges is None else int(edges), "seconds": phases.seconds,
            "seconds_total": phases.total, "comparators": comparators or {}, "notes": notes}


# --- workloads (each runs in its own process) --------------------------------------------
def paper_s1() -> dict:
    """The paper's s = 1, r = 5 time example: load, graph, four target fields."""
    from windgraph import Roadmap, build_graph

    ph = Phases()
    with ph("load"):
        sc = _load("time_s1")
        targets = sc.problem.grid.nearest_node(sc.fleet.targets)
    with ph("graph"):
        g = build_graph(sc.problem, orientation="reverse")
    with ph("shortest_paths"):
        Roadmap.build(sc.problem, targets, graph=g)
    return _record("paper_s1_four_targets", "201x201, r=5", g.n_nodes, g.n_edges, ph,
                   notes="load + graph + 4 target fields (scipy Dijkstra, serial)")


def all_pairs(name: str, with_fw: bool) -> dict:
    """All-pairs D and P: windgraph (parallel Dijkstra, float32 D) vs scipy Floyd-Warshall."""
    from scipy.sparse.csgraph import floyd_warshall

    from windgraph import Roadmap, build_graph

    ph = Phases()
    sc = _load(name)
    with ph("graph"):
        g = build_graph(sc.problem, orientation="reverse")
    with ph("shortest_paths"):
        r = Roadmap.build(sc.problem, None, graph=g, dtype=np.float32, workers=None)
    windgraph_peak = peak_rss_mib()  # before the comparator allocates its N x N arrays
    comparators = {}
    notes = f"windgraph: Dijkstra from every node on all cores, D float32 ({r.D.nbytes >> 20} " \
            f"MiB) + P int32"
    if with_fw:
        t0 = time.perf_counter()
        D, _ = floyd_warshall(g.matrix, directed=True, return_predecessors=True)
        fw = time.perf_counter() - t0
        fin = np.isfinite(D)
        err = float(np.max(np.abs(D[fin] - r.cost_to_go[fin]) / np.maximum(D[fin], 1e-300)))
        if not np.array_equal(np.isinf(D), np.isinf(r.cost_to_go)):
            err = float("inf")  # reachability differs: would be a bug
        comparators["scipy_floyd_warshall"] = {
            "seconds": round(fw, 3), "ratio": round(fw / ph.seconds["shortest_paths"], 2),
            "max_rel_diff_D": err}
        del D
    else:
        comparators["scipy_floyd_warshall"] = {
            "seconds": None, "ratio": None,
            "skipped": "--quick: scipy Floyd-Warshall at this size takes about 10 minutes"}
    rec = _record(f"all_pairs_{name.split('_')[1]}", name, g.n_nodes, g.n_edges, ph,
                  comparators, notes)
    rec["peak_rss_mib_windgraph"] = windgraph_peak  # peak_rss_mib includes the comparator
    return rec


def networkx_s1(n_targets: int) -> dict:
    """Target fields on the s = 1 graph: windgraph vs networkx Dijkstra."""
    import networkx as nx

    from windgraph import Roadmap, build_graph

    ph = Phases()
    sc = _load("time_s1")
    targets = sc.problem.grid.nearest_node(sc.fleet.targets)[:n_targets]
    with ph("graph"):
        g = build_graph(sc.problem, orientation="reverse")
    with ph("shortest_paths"):
        r = Roadmap.build(sc.problem, targets, graph=g)
    t0 = time.perf_counter()
    G = nx.from_scipy_sparse_array(g.matrix, create_using=nx.DiGraph)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    worst = 0.0
    for t in targets:
        dist = nx.single_source_dijkstra_path_length(G, int(t))
        nodes = np.fromiter(dist.keys(), int)
        vals = np.fromiter(dist.values(), float)
        mine = r.cost_to_go[r.root_index([t])[0], nodes]
        worst = max(worst, float(np.max(np.abs(mine - vals))))
    t_nx = time.perf_counter() - t0
    comparators = {
        "networkx_dijkstra": {
            "seconds": round(t_nx, 3), "ratio": round(t_nx / ph.seconds["shortest_paths"], 2),
            "graph_conversion_seconds": round(t_build, 3), "max_abs_diff": worst},
        "networkx_dijkstra_with_conversion": {
            "seconds": round(t_nx + t_build, 3),
            "ratio": round((t_nx + t_build) / ph.total, 2)},
    }
    return _record(f"networkx_s1_{n_targets}_targets", "201x201, r=5", g.n_nodes, g.n_edges,
                   ph, comparators, "windgraph: build_graph + scipy Dijkstra")


def fine_explicit(n: int) -> dict:
    """n x n grid, r = 5 s: explicit float32 graph + four target fields (numba threads)."""
    from windgraph import Roadmap, build_graph

    ph = Phases()
    problem, fleet = _fine_problem(n)
    targets = problem.grid.nearest_node(fleet.targets)
    with ph("graph"):
        g = build_graph(problem, orientation="reverse", dtype=np.float32)
    with ph("shortest_paths"):
        Roadmap.build(problem, targets, graph=g, dtype=np.float32, workers=None)
    return _record(f"grid_{n}_explicit", f"{n}x{n}, r=5s", g.n_nodes, g.n_edges, ph,
                   notes="float32 CSR graph; 4 target fields on all cores (numba threads)")


def fine_implicit(n: int, n_targets: int) -> dict:
    """n x n grid, r = 5 s: implicit graph (no stored edges), target fields on all cores."""
    from windgraph import Roadmap
    from windgraph.offline.graph import n_candidate_pairs

    ph = Phases()
    problem, fleet = _fine_problem(n)
    targets = problem.grid.nearest_node(fleet.targets)[:n_targets]
    with ph("fields"):
        r = Roadmap.build(problem, targets, method="implicit", dtype=np.float32,
                          workers=None)
    ph.seconds["of_which_barrier_bits"] = round(r.info["seconds_graph"], 4)
    return _record(f"grid_{n}_implicit_{n_targets}_targets", f"{n}x{n}, r=5s",
                   problem.grid.n_nodes, n_candidate_pairs(problem), ph,
                   notes="edges = candidate pairs, never stored; O(N) memory per target")


def many_targets(n_targets: int) -> dict:
    """Many cost-to-go fields on the s = 1 grid, all cores, into a memory-mapped store."""
    import tempfile

    from scipy.sparse.csgraph import dijkstra

    from windgraph import Roadmap, build_graph

    ph = Phases()
    sc = _load("time_s1")
    n = sc.problem.grid.n_nodes
    targets = np.random.default_rng(0).choice(n, n_targets, replace=False)
    with ph("graph"):
        g = build_graph(sc.problem, orientation="reverse")
    with tempfile.TemporaryDirectory() as tmp:
        with ph("shortest_paths"):
            r = Roadmap.build(sc.problem, targets, graph=g, dtype=np.float32, workers=None,
                              store=Path(tmp) / "fields")
        with ph("mmap_load_and_query"):
            lazy = Roadmap.load(Path(tmp) / "fields", mmap=True)
            lazy.cost(np.arange(0, n, 7), targets[0])
        size = r.cost_to_go.nbytes + r.next_hop.nbytes
        del r, lazy
    sample = targets[: max(1, n_targets // 20)]
    t0 = time.perf_counter()
    dijkstra(g.matrix, indices=sample)
    serial = (time.perf_counter() - t0) * n_targets / len(sample)
    comparators = {"scipy_dijkstra_serial_extrapolated": {
        "seconds": round(serial, 3), "ratio": round(serial / ph.seconds["shortest_paths"], 2),
        "note": f"measured on {len(sample)} targets, scaled to {n_targets}"}}
    return _record(f"many_targets_{n_targets}", "201x201, r=5", n, g.n_edges, ph, comparators,
                   f"float32 costs + int32 hops in a field store ({size >> 20} MiB), "
                   "memory-mapped")


def workloads(quick: bool) -> list[dict]:
    """Run every scale workload, each in a fresh process; return their records."""
    plan = [
        (paper_s1, ()),
        (all_pairs, ("time_s4", True)),
        (networkx_s1, (1 if quick else 4,)),
        (fine_explicit, (1001,)),
        (fine_implicit, (1001, 4)),
        (fine_implicit, (2001, 1 if quick else 4)),
        (many_targets, (100 if quick else 1000,)),
    ]
    if not quick:
        plan.append((all_pairs, ("time_s2", True)))
    records = []
    for fn, args in plan:
        rec = isolated(fn, *args)
        rec.setdefault("peak_rss_mib", peak_rss_mib())
        records.append(rec)
    if quick:
        records.append({"workload": "all_pairs_s2", "size": "time_s2", "nodes": 10201,
                        "skipped": "--quick: run without --quick (windgraph about 20 s on 2 "
                                   "cores; scipy Floyd-Warshall about 10 minutes)"})
    return records

"""Refined flights against the true optimum: ``python bench/refined_flights.py [SCEN ...]``.

For each scenario (default: the paper's eight examples, ``examples/{time,fuel}_s*.toml``)
it runs what ``windgraph simulate SCEN --refine --json`` runs, and for every UAV compares
the realised cost with the true optimum of the pair it flies
(:func:`windgraph.optimal_path`). It also checks that the refined assignment minimises
the summed optimal costs (over every permutation, from the optima of all pairs), and
prints one JSON line per scenario with the per-UAV numbers, the barrier depth and domain
excursion against the simulation's tolerances, and the wall times. Not a test: the
numbers are for the record (README, issue 8).
"""

from __future__ import annotations

import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

from windgraph import load_scenario, optimal_path
from windgraph.planner import fly, plan_fleet

REPO = Path(__file__).resolve().parents[1]
DEFAULT = [REPO / "examples" / f"{p}_s{s}.toml" for p in ("time", "fuel")
           for s in ("4", "2", "4-3", "1")]


def check(path: Path, optima_cache: dict) -> dict:
    scenario = load_scenario(path)
    fleet = scenario.require_fleet()
    problem = scenario.problem
    grid = problem.grid
    t0 = time.perf_counter()
    plan = plan_fleet(scenario, refine=True)
    t1 = time.perf_counter()
    result = fly(plan)
    t2 = time.perf_counter()
    key = json.dumps(scenario.raw.get("wind")) + json.dumps(scenario.raw.get("cost"))
    opt = np.empty(plan.cost_matrix.shape)
    for i, k in itertools.product(*map(range, opt.shape)):
        pair = (key, i, k)
        if pair not in optima_cache:
            optima_cache[pair] = optimal_path(problem, fleet.starts[i], fleet.targets[k]).cost
        opt[i, k] = optima_cache[pair]
    a = plan.assignment
    assert a is not None and plan.refined is not None
    m, t = opt.shape
    best = min(itertools.permutations(range(t), m),
               key=lambda ks: sum(opt[i, k] for i, k in enumerate(ks)))
    uavs = []
    for f, refined in zip(result.flights, plan.refined, strict=True):
        o = float(opt[f.uav, f.target_index])
        uavs.append({
            "uav": f.uav, "target_index": f.target_index, "arrived": f.arrived,
            "realised_cost": f.realised_cost, "estimated_cost": f.estimated_cost,
            "graph_cost": float(refined.graph_cost), "optimal_cost": o,
            "realised_vs_optimal": float(f.realised_cost / o - 1.0),
            "refine_status": refined.status.value,
            "refine_reason": None if refined.reason is None else refined.reason.value,
            "barrier_depth": f.barrier_depth, "domain_excursion": f.domain_excursion,
        })
    return {
        "scenario": str(path.relative_to(REPO) if path.is_relative_to(REPO) else path),
        "all_arrived": result.all_arrived,
        "max_realised_vs_optimal": max(abs(u["realised_vs_optimal"]) for u in uavs),
        "assignment": [int(k) for k in a.targets],
        "assignment_minimises_optimal_sum": bool(
            sum(opt[i, k] for i, k in enumerate(a.targets))
            <= sum(opt[i, k] for i, k in enumerate(best)) * (1 + 1e-9)),
        "barrier_tolerance": float(0.05 * grid.mesh_size),
        "domain_tolerance": float(0.5 * grid.mesh_size),
        "max_barrier_depth": float(max(u["barrier_depth"] for u in uavs)),
        "max_domain_excursion": float(max(u["domain_excursion"] for u in uavs)),
        "seconds_plan_with_refinement": t1 - t0, "seconds_flight": t2 - t1,
        "uavs": uavs,
    }


def main(argv: list[str]) -> int:
    paths = [Path(a).resolve() for a in argv] or DEFAULT
    cache: dict = {}
    for path in paths:
        print(json.dumps(check(path, cache), default=float), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

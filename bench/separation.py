"""Fleet separation benchmarks: planners against each other and against a reactive layer.

Workloads (every one flown at dt = 0.001 and checked on the flown trajectories, each
UAV recorded at every step (the compiled engine keeps every other sample of a flight
longer than 20,000 steps) and held at its target after arrival; the closest approach
between samples is the exact closed form for straight motion between them):

* ``swaps``: 8 and 24 UAVs on a circle of radius 40 swapping to the antipodal points
  (``assignment = "fixed"``), uniform and rotation winds, box and disk controls
  (``examples/separation/swap*.toml``, separation 6, s = 1, r = 3). The 8-UAV swaps are
  planned by prioritised planning and by priority-based search (PBS), the 24-UAV swaps
  by prioritised planning; every swap is also flown with the ORCA baseline.
* ``time_example``: the paper's time example with ``separation = 10``
  (``examples/separation/time_s1.toml``), all three approaches.
* ``random``: 50 UAVs between random points of a 1,001 x 1,001 grid ([0, 1000]^2,
  s = 1, r = 3, rotation wind, implicit roadmap, float32 fields), separation 10,
  Hungarian assignment; prioritised planning, flown; and 200 UAVs on the same grid,
  deconfliction only (its speed).

Reported per run: ``deconflict_seconds`` (the planner alone; the roadmap is built
before), ``planned_min_separation``, ``flown_min_separation``, ``all_arrived``,
``added_cost_percent`` (summed planned cost over the sum of the roadmap's unconstrained
optima, minus one) and ``flown_cost_percent`` (the same with the flown costs).
Run: ``python bench/separation.py [--quick]`` (``--quick``: the 8-UAV swaps and the
time example only); ``python bench/separation.py --figure docs/figures/separation_swap.png``
draws the resolved 8-UAV swap (uniform wind, box control) and its flown trajectories.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from _measure import machine, peak_rss_mib

from windgraph.fleet import SeparationError
from windgraph.fleet.flown import flown_separation
from windgraph.fleet.reactive import fly_reactive
from windgraph.io.scenario import load_scenario, scenario_from_dict
from windgraph.offline.roadmap import Roadmap
from windgraph.planner import fly, plan_fleet, scenario_roadmap

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "separation"


def _planned(plan, roadmap_seconds: float) -> dict:
    sep = plan.separated
    return {
        "roadmap_seconds": round(roadmap_seconds, 3),
        "deconflict_seconds": round(sep.seconds, 3),
        "searches": sep.searches,
        "resolved_conflicts": len(sep.resolved_conflicts),
        "planned_min_separation": round(sep.planned.fleet, 4),
        "added_cost_percent": round(100 * sep.added_fraction, 3),
        "delayed_uavs": sum(s.departure_delay > 0 for s in sep.schedules),
        "holds": sum(len(s.holds) for s in sep.schedules),
    }


def _flown(plan) -> dict:
    t0 = time.perf_counter()
    result = fly(plan)
    seconds = time.perf_counter() - t0
    flown = flown_separation(result)
    base = plan.separated.unconstrained_total
    realised = sum(f.realised_cost for f in result.flights)
    return {
        "all_arrived": result.all_arrived,
        "flown_min_separation": round(flown.fleet, 4),
        "separation_kept": flown.keeps(plan.separated.separation),
        "flown_cost_percent": round(100 * (realised / base - 1), 3),
        "flight_seconds": round(seconds, 2),
    }


def _reactive(scenario, roadmap, plan) -> dict:
    fleet = scenario.require_fleet()
    targets = fleet.targets[plan.assignment.targets]
    horizon = 4.0 * max(s.arrive[-1] for s in plan.separated.schedules)
    r = fly_reactive(scenario.problem, roadmap, fleet.starts, targets, fleet.separation,
                     max_time=horizon)
    sep = r.separation()
    base = plan.separated.unconstrained_total
    return {
        "all_arrived": bool(r.arrived.all()),
        "arrived": int(r.arrived.sum()),
        "flown_min_separation": round(sep.fleet, 4),
        "separation_kept": sep.keeps(fleet.separation),
        # ORCA knows nothing of barriers: how far it pushed a UAV into one (or out of the
        # domain), length units
        "max_barrier_or_domain_violation": round(float(r.violation.max()), 4),
        "flown_cost_percent": (round(100 * (float(r.cost.sum()) / base - 1), 3)
                               if r.arrived.all() else None),
        "flight_seconds": round(r.seconds, 2),
    }


def scenario_run(path: Path, methods: tuple[str, ...], reactive: bool = True) -> dict:
    scenario = load_scenario(path)
    t0 = time.perf_counter()
    roadmap = scenario_roadmap(scenario)
    roadmap_seconds = time.perf_counter() - t0
    record: dict = {"scenario": str(path.relative_to(EXAMPLES.parents[1])),
                    "uavs": scenario.require_fleet().n_uavs,
                    "separation": scenario.require_fleet().separation}
    plan = None
    for method in methods:
        t0 = time.perf_counter()
        try:
            found = plan_fleet(scenario, roadmap=roadmap, deconfliction=method)
        except SeparationError as exc:  # a measured outcome: this planner found none
            record[method] = {"failed": str(exc),
                              "deconflict_seconds": round(time.perf_counter() - t0, 3)}
            continue
        plan = plan or found
        record[method] = {**_planned(found, roadmap_seconds), **_flown(found)}
    if reactive and plan is not None:
        record["orca"] = _reactive(scenario, roadmap, plan)
    return record


def _random_points(n: int, spacing: float, rng) -> np.ndarray:
    pts: list[np.ndarray] = []
    while len(pts) < n:
        p = rng.uniform(50.0, 950.0, size=2).round()
        if all(np.hypot(*(p - q)) >= spacing for q in pts):
            pts.append(p)
    return np.asarray(pts)


def random_run(n: int, separation: float, fly_it: bool, seed: int = 7) -> dict:
    rng = np.random.default_rng(seed)
    pts = _random_points(2 * n, 3 * separation, rng)
    raw = {"domain": {"bounds": [[0.0, 1000.0], [0.0, 1000.0]]},
           "grid": {"nodes": [1001, 1001], "radius": 3.0},
           "wind": {"kind": "rotation", "omega": 0.004},
           "control": {"kind": "box", "umax": [10.0, 10.0]}, "cost": {"kind": "time"},
           "fleet": {"starts": pts[:n].tolist(), "targets": pts[n:].tolist(),
                     "assignment": "hungarian", "separation": separation},
           "simulation": {"dt": 0.001}}
    scenario = scenario_from_dict(raw)
    grid = scenario.problem.grid
    t0 = time.perf_counter()
    roadmap = Roadmap.build(scenario.problem, grid.nearest_node(pts[n:]), method="implicit",
                            dtype=np.float32)
    roadmap_seconds = time.perf_counter() - t0
    plan = plan_fleet(scenario, roadmap=roadmap)
    record = {"scenario": f"random {n} UAVs, 1001 x 1001 grid", "uavs": n,
              "separation": separation, "prioritized": _planned(plan, roadmap_seconds)}
    if fly_it:
        record["prioritized"].update(_flown(plan))
    return record


def figure(path: str) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenario = load_scenario(EXAMPLES / "swap8_uniform_box.toml")
    plan = plan_fleet(scenario)
    result = fly(plan)
    flown = flown_separation(result)
    fig, axes = plt.subplots(1, 2, figsize=(12.0, 6.0))
    plan.separated.plot(ax=axes[0])
    colors = plt.get_cmap("tab10")
    for k, f in enumerate(result.flights):
        p = f.trajectory.positions
        axes[1].plot(p[:, 0], p[:, 1], color=colors(k), lw=1.2)
        axes[1].plot(*p[0], "o", color=colors(k), ms=5)
    (a, b) = np.unravel_index(np.argmin(flown.pair_distance), flown.pair_distance.shape)
    x, y = flown.pair_position[a, b]
    axes[1].add_patch(plt.Circle((x, y), flown.fleet / 2, fill=False, color="k", ls="--"))
    axes[1].set_aspect("equal")
    axes[1].set_title(f"flown at dt = {result.dt:g}: min separation {flown.fleet:.3f} "
                      f"(UAVs {a}, {b}; required {plan.separated.separation:g})")
    fig.suptitle("Antipodal swap, uniform wind (2, 1), box control |u_k| <= 10: planned "
                 "(left; dotted: unconstrained routes) and flown (right)")
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.96))
    fig.savefig(path, dpi=110)
    return {"figure": path, "flown_min_separation": flown.fleet,
            "added_cost_percent": 100 * plan.separated.added_fraction}


def main(argv: list[str]) -> None:
    if "--figure" in argv:
        print(json.dumps(figure(argv[argv.index("--figure") + 1])))
        return
    quick = "--quick" in argv
    out: dict = {"machine": machine(), "swaps": [], "time_example": None, "random": []}
    for n in (8,) if quick else (8, 24):
        for wind in ("uniform", "rotation"):
            for control in ("box", "disk"):
                methods = ("prioritized", "pbs") if n == 8 else ("prioritized",)
                out["swaps"].append(scenario_run(EXAMPLES / f"swap{n}_{wind}_{control}.toml",
                                                 methods))
                print(json.dumps(out["swaps"][-1]), file=sys.stderr, flush=True)
    out["time_example"] = scenario_run(EXAMPLES / "time_s1.toml", ("prioritized", "pbs"))
    print(json.dumps(out["time_example"]), file=sys.stderr, flush=True)
    if not quick:
        out["random"].append(random_run(50, 10.0, fly_it=True))
        print(json.dumps(out["random"][-1]), file=sys.stderr, flush=True)
        out["random"].append(random_run(200, 10.0, fly_it=False))
    out["peak_rss_mib"] = peak_rss_mib()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])

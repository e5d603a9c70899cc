"""On-line benchmarks: the guidance call (eq. 11) and whole closed-loop flights.

Workloads (the paper's time example, s = 1, r = 5, 40,401 nodes, four target fields):

* ``guidance_call``: one :class:`~windgraph.online.guidance.FleetGuidance` call for fleets of 4 and
  1,000 UAVs (numpy, vectorised over the fleet): microseconds per call and per UAV.
* ``paper_flight``: the paper's four UAVs flown to arrival at dt = 0.001, time and fuel
  examples, with the compiled engine and with the plain-Python binding of the same loop
  (``engine="numpy"``).
* ``fleet_flight``: 1,000 UAVs from random free positions to the four targets, to arrival
  (the plain-Python binding flies 20 of them: it advances one UAV at a time).

Each record gives the on-line seconds only (the roadmap is built before timing).
"""

from __future__ import annotations

import time

import numpy as np
from _measure import Phases, peak_rss_mib

from windgraph.online.guidance import FleetGuidance
from windgraph.online.simulation import simulate
from windgraph.paper.data import paper_scenario
from windgraph.planner import fly, plan_fleet


def _best_of(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _random_fleet(problem, n: int, rng) -> np.ndarray:
    b = problem.grid.bounds
    pts = rng.uniform(b[:, 0] + 1, b[:, 1] - 1, size=(4 * n, 2))
    pts = pts[~problem.blocked(pts)]
    return pts[:n]


def guidance_call(quick: bool) -> list[dict]:
    scenario = paper_scenario("time", "s1")
    plan = plan_fleet(scenario)
    targets = scenario.require_fleet().targets
    rng = np.random.default_rng(0)
    out = []
    for m in (4, 1000):
        starts = _random_fleet(scenario.problem, m, rng)
        guide = FleetGuidance(scenario.problem, plan.roadmap, targets[np.arange(m) % 4])
        calls = 200 if quick else 2000
        seconds = _best_of(lambda g=guide, s=starts, c=calls: [g(s) for _ in range(c)], 3) / calls
        out.append({"workload": "guidance_call", "size": f"{m} UAVs", "nodes": 40401,
                    "uavs": m, "seconds": {"call": round(seconds, 7)},
                    "us_per_uav_per_step": round(1e6 * seconds / m, 3),
                    "peak_rss_mib": peak_rss_mib()})
    return out


def paper_flight(quick: bool) -> list[dict]:
    out = []
    for problem in ("time", "fuel"):
        scenario = paper_scenario(problem, "s1")
        plan = plan_fleet(scenario)
        fly(plan, engine="numba", max_time=0.01)  # compile outside the timing
        engines = ["numba"] + ([] if quick and problem == "fuel" else ["numpy"])
        seconds = {}
        for engine in engines:
            phases = Phases()
            with phases(engine):
                result = fly(plan, engine=engine)
            seconds[engine] = phases.seconds[engine]
            flight_time = max(f.time for f in result.flights)
        out.append({
            "workload": "paper_flight", "size": f"{problem}, s=1, r=5, 4 UAVs, dt=0.001",
            "nodes": 40401, "steps": round(flight_time / 1e-3),
            "seconds": seconds,
            "us_per_step": {k: round(1e6 * v / (flight_time / 1e-3), 2)
                            for k, v in seconds.items()},
            "ratio_numpy_to_numba": (round(seconds["numpy"] / seconds["numba"], 1)
                                     if "numpy" in seconds else None),
            "all_arrived": result.all_arrived, "peak_rss_mib": peak_rss_mib(),
        })
    return out


def fleet_flight(quick: bool) -> list[dict]:
    scenario = paper_scenario("time", "s1")
    plan = plan_fleet(scenario)
    m = 200 if quick else 1000
    rng = np.random.default_rng(1)
    starts = _random_fleet(scenario.problem, m, rng)
    targets = scenario.require_fleet().targets[np.arange(m) % 4]
    seconds = {}
    uav_steps = {}
    # the plain-Python binding ("numpy") advances one UAV at a time (~50 us per UAV-step):
    # it flies the first NUMPY_UAVS of the fleet only, and the figure compared is per UAV-step
    for engine in ("numba",) if quick else ("numba", "numpy"):
        n = m if engine == "numba" else NUMPY_UAVS
        t0 = time.perf_counter()
        result = simulate(scenario.problem, plan.roadmap, starts[:n], targets[:n],
                          engine=engine)
        seconds[engine] = round(time.perf_counter() - t0, 3)
        uav_steps[engine] = sum(round(f.time / 1e-3) for f in result.flights)
        if engine == "numba":
            steps = round(max(f.time for f in result.flights) / 1e-3)
            arrived = sum(f.arrived for f in result.flights)
    return [{
        "workload": "fleet_flight", "size": f"{m} UAVs, s=1, r=5, dt=0.001", "nodes": 40401,
        "uavs": m, "steps": steps, "seconds": seconds,
        "numpy_uavs": None if quick else NUMPY_UAVS,
        "us_per_uav_per_step": {k: round(1e6 * v / uav_steps[k], 4) for k, v in seconds.items()},
        "arrived": arrived, "peak_rss_mib": peak_rss_mib(),
    }]


#: UAVs of the fleet workload flown by the plain-Python binding.
NUMPY_UAVS = 20


def workloads(quick: bool) -> list[dict]:
    return [*guidance_call(quick), *paper_flight(quick), *fleet_flight(quick)]


if __name__ == "__main__":
    import json
    import sys

    for record in workloads("--quick" in sys.argv):
        print(json.dumps(record))

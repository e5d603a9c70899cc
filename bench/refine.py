"""Refinement benchmark (issue 8): accuracy against true optima, and speed.

Workloads:

* ``examples``: ``examples/{time,fuel}_s{4,2,4-3,1}.toml``: the roadmap (as ``plan_fleet``
  builds it), then :func:`~windgraph.refine.refine_pairs` on all 16 (UAV, target) pairs
  and the least-sum assignment on the refined costs; compared with
  :func:`~windgraph.optimal.optimal_path` for all 16 pairs (the reproduction's
  "optimal" column): the error of every assigned pair, and whether the assignment on the
  refined costs is the one on the optimal costs.
* ``speed_s1``: the s = 1 fleets (time and fuel): ``refine_pairs`` + assignment, wall
  and CPU seconds (the machine is shared: CPU seconds are the process's own and its
  worker processes'), the first call (which builds CasADi's NLPs), the second and, for
  IPOPT, a third one (``seconds_wall``, ``seconds_cpu``: nothing left to build; see
  :mod:`windgraph.refine.pool`): with every core (the default, ``workers=None``) and
  with one, for the IPOPT (CasADi) and the SLSQP solvers, with and without the
  screening; per pair.
* ``fine_grid``: for comparison, the graph alone at s = 1, r = 8 s (build time and the
  estimates' error against the optimum).
* ``random_uniform``: random uniform-wind scenarios (seeds ``0 .. N - 1``; N = 200, 60
  with ``--quick``): a wind of up to 1.3 times the UAV's speed in any direction, a disk
  or a box control, time or fuel, one to three random star-shaped polygons, random ends
  outside them, a grid of spacing 4, 5 or 10 and radius 1.5 or 2.5 spacings; each pair
  refined (:func:`~windgraph.refine.refine_path`) and compared with the
  visibility-graph optimum (exact here): the largest error, the cases above 0.1 %, the
  pairs the roadmap cannot join that the refinement flies, and the largest barrier or
  domain violation. A second set (seeds from 1000; 150, 40 with ``--quick``) adds a
  random circle to 70 % of the scenarios: the errors are then against the optimum round
  the circumscribed polygons (an upper bound), and no refined cost may fall below the
  one round the inscribed polygons (a lower bound).
* ``custom``: scenarios with provable optima: uniform wind + disk control + a
  non-convex polygon + a circle (visibility-graph oracle, circle bracketed by inscribed
  and circumscribed polygons), time and fuel; fuel with three barriers; the rotation
  written as an expression wind and as a Python callable (closed-form least time); a
  tailwind oscillating along the route (closed-form least time), with the default
  ``resolve_segments`` and with the levels stopped at ``max_segments``.
* ``circle_local_optima``: two random circle cases (uniform wind, disk control) where the
  chain converged above a clear path round the circles' circumscribed 256-gons (0.31 %
  and 0.16 %; 0.33 % for the first before the solved chains' dust legs were dropped,
  :func:`~windgraph.refine.solver._without_dust`): a leg touching a circle was locked by
  its tangent line's rows. With the disk rows
  (:func:`~windgraph.refine.constraints.passing_legs`) 0.005 % and 0.026 % at the time
  of writing; printed against the bracket.
* ``rotation_as_grid``: the s = 4 fleets (time and fuel) with the rotation given as a
  41 x 41 grid (bilinear, so exactly the rotation; IPOPT needs it expanded about each
  chain, :func:`~windgraph.refine.solver.level_solvers`) and as itself, on one worker:
  the assignment on the refined costs, its errors against the optima, the time.

Run: ``PYTHONPATH=src python bench/refine.py [--quick]`` (``--quick``: s = 4 and s = 1
only). Prints one JSON document.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import json
import resource
import sys
import time

import numpy as np

from windgraph import (
    BoxControl,
    CallableWind,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    Polygon,
    Problem,
    TimeCost,
    UniformWind,
    WindgraphError,
)
from windgraph.io.scenario import load_scenario, scenario_from_dict
from windgraph.model.gridded import GridWind
from windgraph.offline.roadmap import Roadmap
from windgraph.optimal import optimal_path, path_violation, time_optimal_rotating
from windgraph.optimal.visibility import circle_bracket, visibility_optimum
from windgraph.paper.data import PARAMETER_SETS, paper_scenario_dict
from windgraph.planner import plan_fleet
from windgraph.refine import RefineOptions, refine_pairs, refine_path

EXAMPLES = ("s4", "s2", "s4-3", "s1")


def _least_sum(costs: np.ndarray) -> tuple[int, ...]:
    m, t = costs.shape
    return min(itertools.permutations(range(t), m),
               key=lambda p: float(sum(costs[i, p[i]] for i in range(m))))


def _optima(kind: str) -> tuple[np.ndarray, dict]:
    scenario = load_scenario(f"examples/{kind}_s4.toml")
    fleet = scenario.require_fleet()
    m, t = len(fleet.starts), len(fleet.targets)
    out = np.zeros((m, t))
    methods = {}
    t0 = time.perf_counter()
    for i in range(m):
        for k in range(t):
            sol = optimal_path(scenario.problem, fleet.starts[i], fleet.targets[k])
            out[i, k] = sol.cost
            methods[f"{i},{k}"] = sol.method
    return out, {"seconds": round(time.perf_counter() - t0, 2), "methods": methods}


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its finished children (the refinement's worker
    processes, :mod:`windgraph.refine.pool`)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
        resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _timed(fn):
    t0, c0 = time.perf_counter(), _cpu_seconds()
    out = fn()
    return out, round(time.perf_counter() - t0, 3), round(_cpu_seconds() - c0, 3)


def _example(kind: str, label: str, optimum: np.ndarray, options: RefineOptions) -> dict:
    scenario = load_scenario(f"examples/{kind}_{label}.toml")
    fleet = scenario.require_fleet()
    plan = plan_fleet(scenario)
    problem = scenario.problem

    def run():
        pairs = refine_pairs(problem, plan.roadmap, fleet.starts, fleet.targets,
                             options=options)
        return pairs, _least_sum(pairs.cost_matrix)

    (pairs, chosen), wall, cpu = _timed(run)
    best = _least_sum(optimum)
    errors = [100 * (pairs.cost_matrix[i, k] / optimum[i, k] - 1) for i, k in enumerate(chosen)]
    below = [[i, k] for i in range(optimum.shape[0]) for k in range(optimum.shape[1])
             if pairs.cost_matrix[i, k] < optimum[i, k] * (1 - 1e-3)]
    return {
        "example": f"{kind}_{label}",
        "assignment_refined": list(chosen),
        "assignment_optimal": list(best),
        "assignment_graph": [int(k) for k in plan.assignment.targets],
        "same_assignment": list(chosen) == list(best),
        # the refined assignment's summed optimal cost against the least: equal also when
        # two assignments tie in the optimum (time s = 4: the starts are symmetric)
        "optimal_sum_of_refined_assignment": round(
            float(sum(optimum[i, k] for i, k in enumerate(chosen))), 6),
        "optimal_sum": round(float(sum(optimum[i, k] for i, k in enumerate(best))), 6),
        "assignment_optimal_within_1e-6": bool(
            sum(optimum[i, k] for i, k in enumerate(chosen))
            <= sum(optimum[i, k] for i, k in enumerate(best)) * (1 + 1e-6)),
        "assigned_refined_cost": [round(float(pairs.cost_matrix[i, k]), 5)
                                  for i, k in enumerate(chosen)],
        "assigned_optimal_cost": [round(float(optimum[i, k]), 5) for i, k in enumerate(chosen)],
        "assigned_graph_cost": [round(float(pairs.graph_cost_matrix[i, k]), 5)
                                for i, k in enumerate(chosen)],
        "assigned_error_pct": [round(e, 4) for e in errors],
        "max_assigned_error_pct": round(max(abs(e) for e in errors), 4),
        "statuses": sorted({p.status.value for p in pairs.paths.values()}),
        "pairs_below_optimal_path": below,
        "refine_seconds_wall": wall,
        "refine_seconds_cpu": cpu,
    }


def _speed(kind: str, method: str, screen: bool, workers: int | None = 1) -> dict:
    scenario = load_scenario(f"examples/{kind}_s1.toml")
    fleet = scenario.require_fleet()
    plan = plan_fleet(scenario)
    options = RefineOptions(method=method)

    def run():
        pairs = refine_pairs(scenario.problem, plan.roadmap, fleet.starts, fleet.targets,
                             options=options, screen=screen, workers=workers)
        return _least_sum(pairs.cost_matrix)

    (_, first_wall, _) = _timed(run)  # cold: CasADi builds its NLPs once per problem and size
    # the second call builds, before its workers fork, the NLPs the first call's workers
    # built for themselves; from the third on, nothing is built
    (_, second_wall, second_cpu) = _timed(run)
    _, wall, cpu = _timed(run) if method == "casadi" else (None, second_wall, second_cpu)
    n = len(fleet.starts) * len(fleet.targets)
    return {"problem": kind, "method": method, "screen": screen, "pairs": n,
            "workers": "all" if workers is None else workers,
            "first_call_seconds_wall": first_wall,
            "second_call_seconds_wall": second_wall,
            "seconds_wall": wall, "seconds_cpu": cpu,
            "ms_per_pair_wall": round(1000 * wall / n, 1),
            "ms_per_pair_cpu": round(1000 * cpu / n, 1)}


def _fine_grid(kind: str, optimum: np.ndarray) -> dict:
    raw = paper_scenario_dict(kind, PARAMETER_SETS[-1])
    raw["grid"]["radius"] = 8.0
    scenario = scenario_from_dict(raw)
    plan, wall, cpu = _timed(lambda: plan_fleet(scenario))
    chosen = [int(k) for k in plan.assignment.targets]
    errors = [100 * (plan.cost_matrix[i, k] / optimum[i, k] - 1) for i, k in enumerate(chosen)]
    return {"problem": kind, "s": 1.0, "r": 8.0, "build_seconds_wall": wall,
            "build_seconds_cpu": cpu, "assignment": chosen,
            "assigned_error_pct": [round(e, 3) for e in errors]}


U_SHAPE = [[-20, -25], [10, -25], [10, 15], [0, 15], [0, -15], [-20, -15]]


def _oracle(cost, barriers, start, target, name: str) -> dict:
    grid = Grid.from_spacing([[-50, 50], [-50, 50]], 5.0)
    problem = Problem(grid, 14.5, UniformWind((3.0, -1.5)), DiskControl(8.0), cost, barriers)
    low = [b if not isinstance(b, Circle) else circle_bracket(b)[0] for b in barriers]
    high = [b if not isinstance(b, Circle) else circle_bracket(b)[1] for b in barriers]
    lo = visibility_optimum(dataclasses.replace(problem, barriers=tuple(low)), start, target)
    hi = visibility_optimum(dataclasses.replace(problem, barriers=tuple(high)), start, target)
    roadmap = Roadmap.build(problem, grid.nearest_node(np.asarray([target])))
    refined, wall, _ = _timed(lambda: refine_path(problem, roadmap, start, target))
    return {"scenario": name, "cost": cost.kind, "graph_cost": round(refined.graph_cost, 5),
            "refined_cost": round(refined.cost, 6), "oracle_low": round(lo.cost, 6),
            "oracle_high": round(hi.cost, 6),
            "error_pct_vs_high": round(100 * (refined.cost / hi.cost - 1), 4),
            "status": refined.status.value, "seconds_wall": wall}


def _rotation_as(wind, name: str) -> dict:
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21))
    problem = Problem(grid, 15.0, wind, BoxControl((10.0, 10.0)), TimeCost())
    start, target = np.array([-100.0, -10.0]), np.array([50.0, -80.0])
    best = time_optimal_rotating(start, target, 0.08, problem.control).cost
    roadmap = Roadmap.build(problem, grid.nearest_node(target[None]))
    refined, wall, _ = _timed(lambda: refine_path(problem, roadmap, start, target))
    return {"scenario": f"rotation as {name} wind (closed-form least time)",
            "refined_cost": round(refined.cost, 6), "optimal_cost": round(best, 6),
            "graph_cost": round(refined.graph_cost, 5),
            "error_pct": round(100 * (refined.cost / best - 1), 4),
            "method": refined.method[:60], "seconds_wall": wall}


def _oscillating_tailwind() -> dict:
    """Time in the tailwind ``3 + 5 cos(2 pi x1 / 22.5)`` along a 180-long route (8
    periods), box control 10: ``dx1/dt <= w1 + 10`` on any path and the straight line
    attains it, so the least time is ``180 / sqrt(13^2 - 5^2) = 15``. The legs resolve the
    wind only beyond ``max_segments`` (``RefineOptions.resolve_segments``)."""
    grid = Grid.from_bounds([[0, 200], [0, 100]], (41, 21))
    problem = Problem(grid, 12.0, ExpressionWind("3 + 5*cos(2*pi*x1/22.5)", "0"),
                      BoxControl((10.0, 10.0)), TimeCost())
    start, target, best = np.array([10.0, 50.0]), np.array([190.0, 50.0]), 15.0
    roadmap = Roadmap.build(problem, grid.nearest_node(target[None]))
    out = {"scenario": "oscillating tailwind (expression wind, closed-form least time 15)",
           "optimal_cost": best}
    for label, options in (("", RefineOptions()),
                           ("_at_max_segments", RefineOptions(resolve_segments=64))):
        refined, wall, _ = _timed(lambda o=options: refine_path(problem, roadmap, start,
                                                                target, options=o))
        out |= {f"refined_cost{label}": round(refined.cost, 6),
                f"error_pct{label}": round(100 * (refined.cost / best - 1), 4),
                f"segments{label}": refined.segments, f"status{label}": refined.status.value,
                f"seconds_wall{label}": wall}
    out["graph_cost"] = round(refined.graph_cost, 5)
    return out


def _rotation_as_grid(kind: str, optimum: np.ndarray) -> dict:
    """The s = 4 fleet with its rotation given as a 41 x 41 grid (bilinear: exactly the
    rotation), refined as the rotation itself is, against the rotation's optima."""
    scenario = load_scenario(f"examples/{kind}_s4.toml")
    axis = np.linspace(-100.0, 100.0, 41)
    grid_wind = GridWind.create(axis, axis, 0.08 * np.broadcast_to(axis, (41, 41)),
                                -0.08 * np.broadcast_to(axis[:, None], (41, 41)))
    fleet = scenario.require_fleet()
    out: dict = {"problem": kind, "s": 4.0, "wind": "the rotation as a 41 x 41 grid"}
    for name, wind in (("rotation", scenario.problem.wind), ("grid", grid_wind)):
        problem = dataclasses.replace(scenario.problem, wind=wind)
        roadmap = plan_fleet(dataclasses.replace(scenario, problem=problem)).roadmap
        pairs, wall, _ = _timed(lambda problem=problem, roadmap=roadmap: refine_pairs(
            problem, roadmap, fleet.starts, fleet.targets, workers=1))
        chosen = _least_sum(pairs.cost_matrix)
        out[name] = {
            "assignment": list(chosen),
            # the summed optimal cost of the assignment made on the refined costs against
            # the least: equal also where two assignments tie (time: symmetric starts)
            "assignment_optimal_within_1e-6": bool(
                sum(optimum[i, k] for i, k in enumerate(chosen))
                <= sum(optimum[i, k] for i, k in enumerate(_least_sum(optimum)))
                * (1 + 1e-6)),
            "assigned_error_pct": [round(100 * (pairs.cost_matrix[i, k] / optimum[i, k] - 1),
                                         4) for i, k in enumerate(chosen)],
            "statuses": sorted({p.status.value for p in pairs.paths.values()}),
            "method": pairs.paths[(0, chosen[0])].method.split(")")[0] + ")",
            "refine_seconds_wall_one_worker": wall}
    return out


def _random_uniform(cases: int, circles: bool = False) -> dict:
    errors, above, joined, truly_unreachable, seconds = [], [], 0, 0, []
    worst_violation, below_lower_bound = 0.0, []
    for case in range(1000 * circles, 1000 * circles + cases):
        rng = np.random.default_rng(case)
        spacing = float(rng.choice([4.0, 5.0, 10.0]))
        grid = Grid.from_spacing([[-50, 50], [-50, 50]], spacing)
        speed = 8.0
        gust, heading = rng.uniform(0, 1.3) * speed, rng.uniform(0, 2 * np.pi)
        control = (DiskControl(speed) if rng.random() < 0.5
                   else BoxControl((speed, rng.uniform(0.3, 1) * speed)))
        cost = TimeCost() if rng.random() < 0.5 else FuelCost()
        barriers = []
        for _ in range(rng.integers(1, 4)):
            center, k = rng.uniform(-30, 30, 2), rng.integers(3, 8)
            angle, radius = np.sort(rng.uniform(0, 2 * np.pi, k)), rng.uniform(3, 15, k)
            ring = center + np.c_[radius * np.cos(angle), radius * np.sin(angle)]
            try:
                barriers.append(Polygon.create(ring))
            except WindgraphError:  # a repeated angle: no simple polygon
                continue
        if circles and rng.random() < 0.7:
            barriers.append(Circle(tuple(rng.uniform(-30, 30, 2)), float(rng.uniform(3, 12))))
        problem = Problem(grid, float(rng.choice([1.5, 2.5])) * spacing,
                          UniformWind((gust * np.cos(heading), gust * np.sin(heading))),
                          control, cost, tuple(barriers))
        ends: list[np.ndarray] = []
        while len(ends) < 2:
            p = rng.uniform(-48, 48, 2)
            if not problem.blocked(p):
                ends.append(p)
        start, target = ends
        roadmap = Roadmap.build(problem, grid.nearest_node(target[None]))
        refined, wall, _ = _timed(functools.partial(refine_path, problem, roadmap, start,
                                                    target))
        seconds.append(wall)
        # circles bracketed: inscribed polygons (a lower bound), circumscribed (upper)
        low, optimum = (visibility_optimum(dataclasses.replace(problem, barriers=tuple(
            b if not isinstance(b, Circle) else circle_bracket(b)[side] for b in barriers)),
            start, target).cost for side in (0, 1))
        if refined.cost < low * (1 - 1e-9):
            below_lower_bound.append(case)
        worst_violation = max(worst_violation, float(path_violation(
            refined.positions, grid.bounds, problem.barriers)))
        if not np.isfinite(optimum):
            truly_unreachable += 1
            continue
        if not np.isfinite(refined.graph_cost) and np.isfinite(refined.cost):
            joined += 1
        error = 100 * (refined.cost / optimum - 1)
        errors.append(error)
        if not error <= 0.1:
            above.append({"case": case, "error_pct": round(error, 4),
                          "status": refined.status.value})
    return {"cases": cases, "circles": circles, "with_a_path": len(errors),
            "without_any": truly_unreachable, "below_lower_bound": below_lower_bound,
            "max_error_pct": round(max(errors), 5),
            "median_error_pct": round(float(np.median(errors)), 6),
            "above_0.1_pct": above, "roadmap_cannot_join_but_refined": joined,
            "max_violation": worst_violation,
            "seconds_per_pair_median": round(float(np.median(seconds)), 3),
            "seconds_per_pair_max": round(max(seconds), 3)}


#: Two random circle cases (an adversarial probe's) where the chain converges, its levels
#: agreeing, clearly above a clear path round the circumscribed 256-gons: a local optimum
#: its convergence test does not see. (cost, control, wind, circles, start, target).
CIRCLE_LOCAL_OPTIMA = [
    ("fuel", DiskControl(10.0), (5.744879213512813, -9.349356053267634),
     [((48.759897808999526, 88.84065838606382), 8.162089567162846),
      ((70.72929461731522, 23.041731237177494), 23.041731237177494),
      ((58.016706410579964, 77.2905756564684), 11.09837598692428)],
     (23.518951138421752, 94.39948991237769), (77.95398455434103, 71.5108639652022)),
    ("time", DiskControl(10.0), (-8.364555233904992, -4.530698705854932),
     [((29.667850336035137, 18.075809803143386), 16.450618496072885),
      ((17.363513854204413, 27.61243404172302), 20.78179399194348)],
     (55.1204754915506, 7.091636753953445), (7.512979225452298, 63.53820935630572)),
]


def _circle_local_optima() -> list[dict]:
    """:data:`CIRCLE_LOCAL_OPTIMA` on a 21 x 21 grid of [0, 100]^2, r = 7.5: the refined
    cost against the optimum's bracket (round the inscribed and circumscribed 256-gons)."""
    out = []
    for kind, control, wind, circles, start, target in CIRCLE_LOCAL_OPTIMA:
        cost = FuelCost() if kind == "fuel" else TimeCost()
        barriers = tuple(Circle(c, r) for c, r in circles)
        grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (21, 21))
        problem = Problem(grid, 7.5, UniformWind(wind), control, cost, barriers)
        roadmap = Roadmap.build(problem, grid.nearest_node(np.asarray([target])))
        refined, wall, _ = _timed(functools.partial(refine_path, problem, roadmap, start,
                                                    target))
        lo, hi = (visibility_optimum(dataclasses.replace(problem, barriers=tuple(
            circle_bracket(b)[side] for b in barriers)), start, target).cost for side in (0, 1))
        out.append({"cost": kind, "circles": len(circles), "refined_cost": round(refined.cost, 6),
                    "converged": refined.converged, "levels": [list(v) for v in refined.levels],
                    "oracle_low": round(lo, 6), "oracle_high": round(hi, 6),
                    "error_pct_vs_high": round(100 * (refined.cost / hi - 1), 4),
                    "seconds_wall": wall})
    return out


def main() -> None:
    quick = "--quick" in sys.argv
    labels = ("s4", "s1") if quick else EXAMPLES
    record: dict = {"workload": "issue 8 refinement", "options": dataclasses.asdict(
        RefineOptions())}
    optima = {}
    for kind in ("time", "fuel"):
        optima[kind], info = _optima(kind)
        record[f"optimal_path_{kind}"] = {"matrix": np.round(optima[kind], 5).tolist(),
                                          "seconds": info["seconds"]}
    record["examples"] = [_example(kind, label, optima[kind], RefineOptions())
                          for kind in ("time", "fuel") for label in labels]
    record["speed_s1"] = [_speed(kind, "casadi", True, None) for kind in ("time", "fuel")]
    record["speed_s1"] += [_speed(kind, method, screen) for kind in ("time", "fuel")
                           for method in ("casadi", "chain") for screen in (True, False)]
    record["fine_grid"] = [_fine_grid(kind, optima[kind]) for kind in ("time", "fuel")]
    second = Polygon.create([[-45, 20], [-30, 20], [-30, 28], [-45, 28]])
    record["custom"] = [
        _oracle(TimeCost(), (Polygon.create(U_SHAPE), Circle((25.0, 5.0), 9.0)),
                (-40.0, -35.0), (42.0, 22.0), "uniform wind, disk, U polygon + circle"),
        _oracle(FuelCost(), (Polygon.create(U_SHAPE), Circle((25.0, 5.0), 9.0)),
                (-40.0, -35.0), (42.0, 22.0), "uniform wind, disk, U polygon + circle"),
        _oracle(FuelCost(), (Polygon.create(U_SHAPE), Circle((-30.0, -10.0), 8.0), second),
                (-40.0, -35.0), (42.0, 22.0), "fuel, three barriers"),
        _rotation_as(ExpressionWind("0.08*x2", "-0.08*x1"), "expression"),
        _rotation_as(CallableWind(lambda p: 0.08 * np.stack([p[..., 1], -p[..., 0]], -1),
                                  name="rotation"), "callable"),
        _oscillating_tailwind(),
    ]
    record["rotation_as_grid"] = [_rotation_as_grid(kind, optima[kind])
                                  for kind in ("time", "fuel")]
    record["random_uniform"] = [_random_uniform(60 if quick else 200),
                                _random_uniform(40 if quick else 150, circles=True)]
    record["circle_local_optima"] = _circle_local_optima()
    print(json.dumps(record, indent=1))


if __name__ == "__main__":
    main()

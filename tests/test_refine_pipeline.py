"""The refinement in the pipeline: plan_fleet(refine=True), fly, the CLI's --refine."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import tomllib

import numpy as np
import pytest
from conftest import EXAMPLES

from windgraph import WindgraphError, optimal_path, scenario_from_dict
from windgraph.cli import main
from windgraph.io.scenario import ScenarioError
from windgraph.model.edge_costs import solve_segments
from windgraph.planner import fly, plan_fleet
from windgraph.refine import RefinedPath, RefineOptions, RefineStatus, refine_pairs

#: A flight along a refined trajectory against its refined estimate (eq. 10 legs with
#: the midpoint wind): each waypoint switch happens within one step of the waypoint
#: (a fraction of a step's cost per leg), and on a leg the feedback meets the true wind
#: where the estimate used the midpoint's (O(h^2) relative). Relative.
FLIGHT_RTOL = 2e-3
#: The same in a uniform wind, where eq. 10 is exact on every leg: switches only.
UNIFORM_STEPS = 3

#: Small options: the pipeline is under test here, not the refinement's resolution.
FAST = {"initial_segments": 4, "max_segments": 16}

SCENARIO = {
    "domain": {"bounds": [[0.0, 20.0], [0.0, 20.0]]},
    "grid": {"nodes": [11, 11], "radius": 4.5},
    "wind": {"kind": "uniform", "velocity": [0.8, -0.3]},
    "control": {"kind": "disk", "speed": 3.0},
    "cost": {"kind": "time"},
    "barrier": [{"kind": "circle", "center": [10.0, 10.0], "radius": 3.0}],
    "fleet": {"starts": [[1.0, 9.0], [3.0, 18.0]], "targets": [[19.0, 11.0], [17.0, 2.0]],
              "assignment": "permutations"},
    "refine": FAST,
}


def scenario(**changes):
    raw = copy.deepcopy(SCENARIO)
    raw.update(changes)
    return scenario_from_dict(raw)


@pytest.fixture(scope="module")
def plans():
    sc = scenario()
    return plan_fleet(sc), plan_fleet(sc, refine=True)


def test_refined_plan_assigns_on_refined_costs(plans):
    plain, refined = plans
    fleet = refined.scenario.require_fleet()
    np.testing.assert_array_equal(refined.graph_costs, plain.cost_matrix)
    assert refined.cost_matrix.shape == plain.cost_matrix.shape
    # refining never makes a pair worse than its graph path (eq. 10 on the node path)
    assert np.all(refined.cost_matrix <= plain.cost_matrix * (1 + 1e-9))
    a = refined.assignment
    best = min(itertools.permutations(range(2)),
               key=lambda ks: sum(refined.cost_matrix[i, k] for i, k in enumerate(ks)))
    assert list(a.targets) == list(best)
    assert refined.refined is not None and refined.references is not None
    for i, (k, path) in enumerate(zip(a.targets, refined.refined, strict=True)):
        assert isinstance(path, RefinedPath)
        assert a.costs[i] == path.cost == refined.cost_matrix[i, k]
        np.testing.assert_array_equal(path.positions[0], fleet.starts[i])
        np.testing.assert_array_equal(path.positions[-1], fleet.targets[k])
        np.testing.assert_array_equal(refined.references[i].waypoints, path.positions)
        assert path.times.shape == (len(path.positions),)
        assert path.controls.shape == (len(path.positions) - 1, 2)


def test_flying_a_refined_plan_realises_its_estimates(plans):
    _, refined = plans
    result = fly(refined, dt=1e-3)
    assert result.all_arrived
    for f, path in zip(result.flights, refined.refined, strict=True):
        assert f.estimated_cost == path.cost
        np.testing.assert_allclose(f.realised_cost, path.cost, rtol=FLIGHT_RTOL)
        assert f.barrier_depth <= 0.05 * refined.scenario.problem.grid.mesh_size


@pytest.mark.needs_casadi  # to 0.01 %: IPOPT's solve (SLSQP alone stops short)
def test_a_fuel_pair_of_the_paper_flies_at_its_optimum():
    """UAV 3 -> target 3 of ``examples/fuel_s4.toml`` (rotating wind, box control, fuel):
    the refined path is a free drift along a streamline with short powered bursts. Flown
    with the scenario's dt, its waypoint switches split inside the step, it realises the
    true optimum (:func:`optimal_path`) within 0.01 % (issue 8 asks 0.1 % of every pair
    of the fleet). Holding a burst's control to the step's end instead overshoots into
    the drift and costs the correction: +0.05 % on this pair, up to +0.24 % in the
    paper's fleets."""
    raw = tomllib.loads((EXAMPLES / "fuel_s4.toml").read_text())
    raw["fleet"] = {"starts": [[60.0, 0.0]], "targets": [[70.0, 20.0]]}
    sc = scenario_from_dict(raw)
    plan = plan_fleet(sc, refine=True)
    optimum = optimal_path(sc.problem, np.array([60.0, 0.0]), np.array([70.0, 20.0])).cost
    f = fly(plan).flights[0]
    assert f.arrived
    assert abs(f.realised_cost / optimum - 1.0) <= 1e-4
    assert abs(f.realised_cost / plan.refined[0].cost - 1.0) <= 1e-4


def test_a_uav_the_roadmap_cannot_take_anywhere_is_planned_and_flown_when_refined():
    """A wind (8.44) faster than the UAV (8) on a coarse stencil: the roadmap joins UAV 0
    to no target (a plain plan refuses the fleet), while both flights are possible. The
    refined plan assigns on the refined costs (the least sum, brute force over the two
    assignments), UAV 0's record has no graph cost, and both arrive at their estimates
    (within the waypoint switches' few steps)."""
    raw = {
        "domain": {"bounds": [[-50.0, 50.0], [-50.0, 50.0]]},
        "grid": {"nodes": [11, 11], "radius": 15.0},
        "wind": {"kind": "uniform", "velocity": [-4.7, 7.0]},
        "control": {"kind": "disk", "speed": 8.0},
        "cost": {"kind": "fuel"},
        "barrier": [{"kind": "polygon", "vertices": [[-35.0, 16.9], [-24.3, 12.0],
                                                     [-18.5, -0.3], [-17.0, 6.7],
                                                     [-15.5, 12.3]]}],
        "fleet": {"starts": [[-28.6, -44.2], [0.0, -40.0]],
                  "targets": [[-15.1, -3.0], [-30.0, 40.0]]},
        "simulation": {"dt": 1e-3},
    }
    sc = scenario_from_dict(raw)
    with pytest.raises(WindgraphError, match="UAV"):
        plan_fleet(sc)
    plan = plan_fleet(sc, refine=True)
    costs = plan.cost_matrix
    assert np.all(np.isfinite(costs)) and np.isinf(plan.graph_cost_matrix[0]).all()
    best = min(((0, 1), (1, 0)), key=lambda p: costs[0, p[0]] + costs[1, p[1]])
    assert tuple(int(k) for k in plan.assignment.targets) == best
    assert plan.refine_record(0)["graph_cost"] == np.inf
    # the JSON record writes null with its reason (it had none)
    from windgraph.io.strict_json import json_safe

    record = json_safe(plan.plan_dict())["assignment"][0]
    assert record["graph_cost"] is None and record["null_reasons"]["graph_cost"] == "inf"
    result = fly(plan)
    assert result.all_arrived
    for f, path in zip(result.flights, plan.refined, strict=True):
        np.testing.assert_allclose(f.realised_cost, path.cost, rtol=FLIGHT_RTOL)
        assert f.barrier_depth == 0.0


def test_a_fallback_path_is_flown_as_its_polyline():
    """A hand-built FALLBACK RefinedPath (the graph's node path) in a uniform wind: eq. 10
    is exact on each straight leg, so the flight costs the legs' sum up to a few steps."""
    sc = scenario(barrier=[])
    plan = plan_fleet(sc)
    problem, roadmap = sc.problem, plan.roadmap
    fleet = sc.require_fleet()
    paths = []
    for i, k in enumerate(plan.assignment.targets):
        nodes = roadmap.path(int(plan.start_nodes[i]), int(plan.target_nodes[k]))
        x = np.vstack([fleet.starts[i], problem.grid.coordinates(nodes[1:-1]),
                       fleet.targets[k]])
        sol = solve_segments(np.diff(x, axis=0), problem.wind(x[:-1]), problem.control,
                             problem.cost)
        paths.append(RefinedPath(np.concatenate([[0.0], np.cumsum(sol.duration)]), x,
                                 sol.control, float(sol.cost.sum()),
                                 float(plan.cost_matrix[i, k]), RefineStatus.FALLBACK))
    plan = dataclasses.replace(plan, references=tuple(p.reference() for p in paths),
                               refined=tuple(paths))
    dt = 1e-3
    result = fly(plan, dt=dt)
    for f, path in zip(result.flights, paths, strict=True):
        assert f.arrived
        assert abs(f.realised_cost - path.cost) <= UNIFORM_STEPS * dt * (len(path.times) - 1)


@pytest.mark.parametrize("method", ["fixed", "bottleneck"])
def test_other_assignments_fly_fully_refined_pairs(method):
    """The screening leaves coarse the pairs no assignment near the least sum uses: a
    fixed or bottleneck assignment was made on, and flew, coarse screening chains."""
    sc = scenario(fleet={**SCENARIO["fleet"], "assignment": method})
    plan = plan_fleet(sc, refine=True)
    alone = refine_pairs(sc.problem, plan.roadmap, sc.fleet.starts, sc.fleet.targets,
                         options=sc.refine_options(), screen=False)
    for i, k in enumerate(plan.assignment.targets):
        path = plan.refined[i]
        assert path.segments > FAST["initial_segments"] or path.converged
        assert path.cost == alone.paths[(i, int(k))].cost
    if method == "fixed":
        assert plan.assignment.targets.tolist() == [0, 1]


def test_a_refined_drift_longer_than_the_default_time_limit_is_flown_to_its_end():
    """Fuel in a weak rotation: the refined path drifts 715 time units for 5.56 of fuel;
    the default limit, 20 domain diagonals at top airspeed (565.7), stopped it short."""
    box = [[-5.63, 12.32], [14.86, 12.32], [14.86, 17.32], [-5.63, 17.32]]
    sc = scenario_from_dict({
        "domain": {"bounds": [[-100.0, 100.0], [-100.0, 100.0]]},
        "grid": {"nodes": [21, 21], "radius": 15.0},
        "wind": {"kind": "rotation", "omega": -0.006},
        "control": {"kind": "disk", "speed": 10.0}, "cost": {"kind": "fuel"},
        "barrier": [{"kind": "polygon", "vertices": box}],
        "fleet": {"starts": [[16.05, 68.59]], "targets": [[60.12, -46.49]]},
        "simulation": {"dt": 0.05}})
    plan = plan_fleet(sc, refine=True)
    (path,) = plan.refined
    assert path.times[-1] > 600.0
    (flight,) = fly(plan).flights
    assert flight.arrived
    assert flight.realised_cost == pytest.approx(path.cost, rel=FLIGHT_RTOL)


def test_a_roadmap_of_another_problem_is_refused(plans):
    """plan_fleet(roadmap=...) and the refinement took one built for another wind and
    reported its costs as the graph's."""
    from windgraph import Roadmap, RoadmapMismatchError
    from windgraph.refine import refine_path

    other = scenario(wind={"kind": "uniform", "velocity": [-1.5, 0.0]})
    sc = plans[1].scenario
    roadmap = Roadmap.build(other.problem, other.problem.grid.nearest_node(other.fleet.targets))
    for call in (lambda: plan_fleet(sc, roadmap=roadmap),
                 lambda: plan_fleet(sc, roadmap=roadmap, refine=True),
                 lambda: refine_path(sc.problem, roadmap, sc.fleet.starts[0],
                                     sc.fleet.targets[0]),
                 lambda: refine_pairs(sc.problem, roadmap, sc.fleet.starts, sc.fleet.targets)):
        with pytest.raises(RoadmapMismatchError, match="different problem"):
            call()
    # its own roadmap, given back: accepted
    assert plan_fleet(sc, roadmap=plans[1].roadmap).cost_matrix.shape == (2, 2)


def test_refine_pairs_names_the_end_inside_a_barrier(plans):
    sc = plans[1].scenario
    with pytest.raises(WindgraphError, match=r"starts\[1\] \(10.0, 10.0\) is inside a barrier"):
        refine_pairs(sc.problem, plans[1].roadmap, [[1.0, 9.0], [10.0, 10.0]],
                     sc.fleet.targets)
    with pytest.raises(WindgraphError, match="screen must be True or False, got 'no'"):
        refine_pairs(sc.problem, plans[1].roadmap, sc.fleet.starts, sc.fleet.targets,
                     screen="no")


def test_plain_plan_is_unchanged(plans):
    plain, _ = plans
    assert plain.references is None and plain.refined is None
    assert plain.graph_cost_matrix is None
    record = plain.plan_dict()
    assert set(record["assignment"][0]) == {"uav", "start", "target_index", "target",
                                            "estimated_cost"}


def test_refine_options_need_refine():
    with pytest.raises(WindgraphError, match="refine=True"):
        plan_fleet(scenario(), refine_options=RefineOptions())


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"refine": "yes"}, "refine must be True or False, got 'yes'"),
    ({"assign_targets": 1}, "assign_targets must be True or False, got 1"),
    ({"roadmap": "roadmap.npz"}, "roadmap must be a Roadmap, got str"),
])
def test_plan_fleet_arguments_of_the_wrong_kind(kwargs, message):
    # ("yes" and 1 were taken as true; a path string failed with AttributeError)
    with pytest.raises(WindgraphError, match=message):
        plan_fleet(scenario(), **kwargs)
    with pytest.raises(WindgraphError, match="scenario must be a Scenario, got dict"):
        plan_fleet({"fleet": {}})


@pytest.mark.parametrize(("table", "match"), [({"max_segments": 1}, "refine: refine option"),
                                              ({"nonsense": 1}, "unknown"),
                                              (3, "table")])
def test_bad_refine_table_is_a_scenario_error(table, match):
    with pytest.raises(ScenarioError, match=match):
        scenario(refine=table)


def write(tmp_path, raw):
    lines = []
    for key, table in raw.items():
        if key == "barrier":
            for b in table:
                lines.append("[[barrier]]")
                lines += [f"{k} = {json.dumps(v)}" for k, v in b.items()]
            continue
        lines.append(f"[{key}]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in table.items()]
    path = tmp_path / "scenario.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_refine_flag(tmp_path, capsys, plans):
    path = write(tmp_path, SCENARIO)
    _, refined = plans
    code, out, _ = run(["plan", path, "--json"], capsys)
    assert code == 0
    plain_rows = json.loads(out)["assignment"]
    code, out, _ = run(["plan", path, "--json", "--refine"], capsys)
    assert code == 0
    rows = json.loads(out)["assignment"]
    for i, row in enumerate(rows):
        assert set(row) == set(plain_rows[i]) | {"graph_cost", "refine_status", "refine_reason",
                                                 "refine_converged", "refine_stopped",
                                                 "refine_lower_bound"}
        assert row["refine_stopped"] is None
        path_i = refined.refined[i]
        assert row["refine_converged"] is path_i.converged is True
        assert row["estimated_cost"] == path_i.cost
        assert row["graph_cost"] == path_i.graph_cost
        assert row["refine_status"] == path_i.status.value
        assert 0 < row["refine_lower_bound"] == path_i.lower_bound <= path_i.cost * (1 + 1e-12)
    code, out, _ = run(["simulate", path, "--json"], capsys)
    plain_sim = json.loads(out)
    code, out, _ = run(["simulate", path, "--json", "--refine"], capsys)
    assert code == 0
    sim = json.loads(out)
    for row, plain_row in zip(sim["uavs"], plain_sim["uavs"], strict=True):
        assert set(row) == set(plain_row) | {"graph_cost", "refine_status", "refine_reason",
                                             "refine_converged", "refine_stopped",
                                             "refine_lower_bound"}
        assert row["arrived"]
        np.testing.assert_allclose(row["realised_cost"], row["estimated_cost"],
                                   rtol=FLIGHT_RTOL)
    code, out, _ = run(["simulate", path, "--refine"], capsys)
    assert code == 0 and "refinement" in out and "graph cost" in out
    code, out, _ = run(["plan", path, "--refine"], capsys)  # the table, graph cost beside
    assert code == 0 and "on refined costs" in out and rows[0]["refine_status"] in out
    # and the certified gap, from the uniform wind's bound (windgraph.refine.bounds)
    gaps = [100 * (row["estimated_cost"] / row["refine_lower_bound"] - 1) for row in rows]
    assert f"at most {max(gaps[0], 0.0):.2g} % above the optimum" in out
    assert "not converged" not in out
    # a turning wind and an rtol no doubling meets: every chain stops at max_segments
    # still gaining, and both the records and the table say so
    (tmp_path / "stopped").mkdir()
    stopped = write(tmp_path / "stopped", dict(
        SCENARIO, wind={"kind": "rotation", "omega": 0.05}, refine=dict(FAST, rtol=1e-12)))
    code, out, _ = run(["plan", stopped, "--json", "--refine"], capsys)
    assert code == 0
    assert [row["refine_converged"] for row in json.loads(out)["assignment"]] == [False] * 2
    code, out, _ = run(["plan", stopped, "--refine"], capsys)
    assert code == 0 and out.count("not converged") == 2

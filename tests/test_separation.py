"""Fleet separation: the closed-form closest approach, the space-time planners, the
scenario keys and the plan/CLI outputs.

Tolerances, each for one quantity:
* ``DIST_TOL`` closed-form vs brute-force distances (the brute force samples 20,001
  points per segment, so its own error is below ``|dv| T / 2e4``);
* separations are asserted ``>= D`` exactly (the planner keeps ``D + margin``).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from windgraph.cli import main
from windgraph.errors import AssignmentError, ScenarioError, WindgraphError
from windgraph.fleet import (
    SeparationError,
    common_samples,
    deconflict,
    deconfliction,
    pair_closest_approach,
    sampled_separation_report,
    segment_closest_approach,
    separation_report,
)
from windgraph.fleet.spacetime import Reservations
from windgraph.io.scenario import scenario_from_dict
from windgraph.online.assignment import assign
from windgraph.planner import plan_fleet, scenario_roadmap

DIST_TOL = 1e-3
RNG_SEED = 20261215

finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


# --- the closed form -----------------------------------------------------------------
@given(finite, finite, finite, finite, st.floats(0, 20))
def test_segment_closest_approach_matches_brute_force(x, y, vx, vy, T):
    d, t = segment_closest_approach([x, y], [vx, vy], T)
    s = np.linspace(0.0, T, 20_001)
    brute = np.hypot(x + vx * s, y + vy * s)
    assert d <= brute.min() + 1e-9  # never larger than any sample
    assert d >= brute.min() - (np.hypot(vx, vy) * T / 2e4 + 1e-9)
    assert 0.0 <= t <= T
    assert np.hypot(x + vx * t, y + vy * t) == pytest.approx(d, abs=1e-9)


def test_segment_closest_approach_hand_solved():
    # head-on at relative speed 2 from 10 apart, offset 3 sideways: 3 at t = 5
    d, t = segment_closest_approach([-10.0, 3.0], [2.0, 0.0], 100.0)
    assert (d, t) == (pytest.approx(3.0), pytest.approx(5.0))
    # the same pass cut short at t = 2: still 6 away along x
    d, t = segment_closest_approach([-10.0, 3.0], [2.0, 0.0], 2.0)
    assert (d, t) == (pytest.approx(np.hypot(6.0, 3.0)), pytest.approx(2.0))
    # no relative motion: the initial distance
    d, t = segment_closest_approach([3.0, 4.0], [0.0, 0.0], 5.0)
    assert (d, t) == (pytest.approx(5.0), 0.0)


def _random_trajectory(rng, k, t_end):
    times = np.sort(np.concatenate([[0.0], rng.uniform(0, t_end, k - 1)]))
    return times, rng.uniform(-10, 10, (k, 2))


def _brute_pair(ta, pa, tb, pb, t_end):
    s = np.linspace(0.0, t_end, 200_001)
    a = np.column_stack([np.interp(s, ta, pa[:, 0]), np.interp(s, ta, pa[:, 1])])
    b = np.column_stack([np.interp(s, tb, pb[:, 0]), np.interp(s, tb, pb[:, 1])])
    return np.hypot(*(a - b).T).min()


def test_pair_closest_approach_matches_sampling_and_holds_at_the_end():
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(20):
        ta, pa = _random_trajectory(rng, 6, 5.0)
        tb, pb = _random_trajectory(rng, 4, 8.0)  # a ends at <= 5 and then holds
        d, _, xa, xb = pair_closest_approach(ta, pa, tb, pb)
        assert d == pytest.approx(_brute_pair(ta, pa, tb, pb, 9.0), abs=DIST_TOL)
        assert np.hypot(*(xa - xb)) == pytest.approx(d, abs=1e-9)


def test_sampled_report_equals_the_exact_report():
    rng = np.random.default_rng(RNG_SEED + 1)
    trajs = [_random_trajectory(rng, 5, 4.0) for _ in range(5)]
    exact = separation_report(trajs)
    times, positions = common_samples(trajs)
    sampled = sampled_separation_report(times, positions, chunk=3)
    np.testing.assert_allclose(sampled.pair_distance, exact.pair_distance, atol=1e-9)
    np.testing.assert_allclose(sampled.per_uav, exact.pair_distance.min(axis=1), atol=1e-9)
    assert sampled.fleet == pytest.approx(exact.fleet, abs=1e-9)


def test_reservation_intervals_and_motions_are_the_closed_form():
    res = Reservations(cell_size=2.0)
    # a UAV crossing x = 0..10 along x2 = 0 at speed 1, then holding at (10, 0)
    res.add(0, np.array([0.0, 10.0]), np.array([[0.0, 0.0], [10.0, 0.0]]))
    x = np.array([5.0, 3.0])
    idx = res.near(x, 5.0)
    iv = res.unsafe_intervals(x, 5.0, idx)  # |(t - 5, -3)| < 5  <=>  1 < t < 9
    np.testing.assert_allclose(iv, [[1.0, 9.0]])
    # a UAV standing at the target (10, 0) from t = 10 on: unsafe for ever near it
    iv = res.unsafe_intervals(np.array([10.0, 1.0]), 2.0, res.near(np.array([10.0, 1.0]), 2.0))
    assert iv[-1, 1] == np.inf
    # a motion flying down x1 = 5 from x2 = 3 at speed 1, leaving at t = 0: relative
    # position (5 - t, 3 - t), closest sqrt 2 at t = 4; leaving at t = 20: 5 from the hold
    vel = np.array([[0.0, -1.0], [0.0, -1.0]])
    depart, duration = np.array([0.0, 20.0]), np.array([6.0, 6.0])
    near = res.near(x, 10.0)
    assert res.motion_conflicts(x, vel, depart, duration, 1.5, near).tolist() == [True, False]
    assert res.motion_conflicts(x, vel, depart, duration, 1.4, near).tolist() == [False, False]


# --- scenarios -----------------------------------------------------------------------
def _scenario(starts, targets, separation=None, assignment="fixed", barriers=(),
              bounds=((-10.0, 10.0), (-10.0, 10.0)), nodes=(21, 21), radius=1.5,
              cost="time"):
    fleet = {"starts": [list(map(float, s)) for s in starts],
             "targets": [list(map(float, t)) for t in targets], "assignment": assignment}
    if separation is not None:
        fleet["separation"] = separation
    raw = {"domain": {"bounds": [list(b) for b in bounds]},
           "grid": {"nodes": list(nodes), "radius": radius},
           "wind": {"kind": "uniform", "velocity": [1.0, 0.5]},
           "control": {"kind": "box", "umax": [5.0, 5.0]}, "cost": {"kind": cost},
           "fleet": fleet, "simulation": {"dt": 0.001}}
    if barriers:
        raw["barrier"] = list(barriers)
    return scenario_from_dict(raw)


PLUS = [(8, 0), (0, 8), (-8, 0), (0, -8)]
ANTIPODES = [(-8, 0), (0, -8), (8, 0), (0, 8)]


@pytest.fixture(scope="module")
def swap():
    return _scenario(PLUS, ANTIPODES, separation=3.0)


def test_scenario_reads_separation_and_fixed(swap):
    assert swap.fleet.separation == 3.0
    assert swap.fleet.assignment == "fixed"
    assert _scenario(PLUS, ANTIPODES).fleet.separation is None


@pytest.mark.parametrize("value", [0.0, -1.0, "3", True])
def test_scenario_rejects_a_bad_separation(value):
    with pytest.raises(ScenarioError, match=r"fleet\.separation"):
        _scenario(PLUS, ANTIPODES, separation=value)


def test_scenario_rejects_starts_or_targets_closer_than_the_separation():
    with pytest.raises(ScenarioError, match=r"fleet.starts\[1\].*closer than fleet.separation"):
        _scenario([(0, 0), (2, 0)], [(5, 5), (-5, -5)], separation=3.0)
    with pytest.raises(ScenarioError, match=r"fleet.targets\[1\].*closer than"):
        _scenario([(0, 0), (5, 0)], [(5, 5), (5, 6)], separation=3.0)


def test_fixed_assignment_needs_as_many_targets_as_uavs():
    with pytest.raises(ScenarioError, match=r"fleet\.targets: assignment 'fixed'"):
        _scenario(PLUS[:2], ANTIPODES[:3])
    a = assign(np.array([[1.0, 0.5], [0.2, 3.0]]), "fixed")
    assert a.targets.tolist() == [0, 1] and a.costs.tolist() == [1.0, 3.0]
    with pytest.raises(AssignmentError, match=r"UAV\(s\) \[1\] cannot reach"):
        assign(np.array([[1.0, 0.5], [0.2, np.inf]]), "fixed")


# --- planning ------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["prioritized", "pbs"])
def test_swap_plans_are_separated_and_close_to_optimal(swap, method):
    plan = plan_fleet(swap, deconfliction=method)
    sep = plan.separated
    assert sep is not None and sep.method == method
    assert len(sep.resolved_conflicts) > 0  # the unconstrained plan collides at the centre
    # re-checked independently: exact closest approach of the planned trajectories
    report = separation_report([s.trajectory() for s in sep.schedules])
    assert report.fleet >= 3.0
    for s in sep.schedules:
        assert s.cost >= s.unconstrained_cost - 1e-9
        assert s.arrive[-1] == pytest.approx(s.cost)  # time objective: the arrival
        assert s.added_cost == pytest.approx(s.hold_cost + s.detour_cost)
        np.testing.assert_array_equal(s.waypoints[0], swap.fleet.starts[s.uav])
        np.testing.assert_array_equal(s.waypoints[-1], swap.fleet.targets[s.uav])
    assert sep.added_fraction < 0.5


def test_unconstrained_paths_are_taken_when_nothing_conflicts():
    sc = _scenario([(-8, -8), (8, 8)], [(-8, 8), (8, -8)], separation=2.0)
    plan = plan_fleet(sc)
    assert plan.separated.resolved_conflicts == () and plan.separated.searches == 0
    for i, s in enumerate(plan.separated.schedules):
        path = plan.roadmap.path(int(plan.start_nodes[i]), int(plan.target_nodes[i]))
        np.testing.assert_array_equal(s.nodes, path)
        assert s.departure_delay == 0.0 and s.holds == ()
        assert s.cost == pytest.approx(s.unconstrained_cost, rel=1e-12)


@pytest.mark.parametrize("cost", ["time", "fuel"])
@pytest.mark.parametrize(("starts", "targets"), [
    ([(-8.3, -7.8), (8.2, 8.4)], [(-7.6, 8.3), (7.7, -8.2)]),
    ([(-7.7, -8.2), (8.2, 7.6)], [(-8.3, 7.7), (7.7, -8.4)]),
])
def test_a_fleet_clear_of_itself_flies_its_routes_at_no_added_cost(cost, starts, targets):
    """Ends off the nodes, no conflict. The unconstrained cost was the node-to-node D
    (added costs of -0.018 in time, -0.22 in fuel: separation "saved" fuel), and a start
    nearer than its node hovered to keep the node timeline (0.18 of fuel for nothing)."""
    sc = _scenario(starts, targets, separation=2.0, cost=cost)
    plan = plan_fleet(sc)
    assert plan.separated.searches == 0
    d = plan.roadmap.cost(plan.start_nodes, plan.target_nodes)
    costs = [s.cost for s in plan.separated.schedules]
    assert costs != pytest.approx(d, rel=1e-6)  # the exact ends differ from the nodes
    for i, s in enumerate(plan.separated.schedules):
        np.testing.assert_array_equal(
            s.nodes, plan.roadmap.path(int(plan.start_nodes[i]), int(plan.target_nodes[i])))
        assert s.holds == () and s.departure_delay == 0.0 and s.hold_cost == 0.0
        assert s.unconstrained_cost == s.cost and s.added_cost == 0.0
        np.testing.assert_array_equal(s.depart[1:-1], s.arrive[1:-1])
    assert plan.separated.planned.keeps(2.0)


def test_no_separation_leaves_the_plan_as_it_was(swap):
    plain = _scenario(PLUS, ANTIPODES)
    plan = plan_fleet(plain)
    assert plan.separated is None
    record = plan.plan_dict()
    assert set(record) == {"objective", "method", "total_cost", "makespan", "assignment"}
    assert set(record["assignment"][0]) == {"uav", "start", "target_index", "target",
                                            "estimated_cost"}


def test_an_impossible_swap_names_the_uavs_and_where():
    # a corridor one node wide: two UAVs cannot pass each other 3 apart
    corridor = [{"kind": "halfplanes", "a": [[0.0, 1.0]], "b": [2.5]},
                {"kind": "halfplanes", "a": [[0.0, -1.0]], "b": [-1.5]}]
    sc = _scenario([(2, 2), (18, 2)], [(18, 2), (2, 2)], separation=3.0, barriers=corridor,
                   bounds=((0.0, 20.0), (0.0, 4.0)), nodes=(21, 5))
    pattern = r"UAV \d cannot keep clear of UAV\(s\) \[\d\]"
    with pytest.raises(SeparationError, match=pattern) as exc:
        plan_fleet(sc)
    assert exc.value.conflicts and set(exc.value.conflicts[0].uavs) == {0, 1}
    assert "near (" in str(exc.value)


def test_deconflict_validates_its_arguments(swap):
    roadmap = scenario_roadmap(swap)
    s, t = swap.fleet.starts, swap.fleet.targets
    with pytest.raises(WindgraphError, match="separation must be"):
        deconflict(swap.problem, roadmap, s, t, 0.0)
    with pytest.raises(WindgraphError, match="method must be one of"):
        deconflict(swap.problem, roadmap, s, t, 1.0, method="orca")  # type: ignore[arg-type]
    with pytest.raises(WindgraphError, match=r"starts\[0\].*closer than the separation"):
        deconflict(swap.problem, roadmap, s, t, 20.0)
    with pytest.raises(WindgraphError, match="max_expansions must be an integer >= 1"):
        deconflict(swap.problem, roadmap, s, t, 1.0, max_expansions=0)
    with pytest.raises(WindgraphError, match="horizon must be a finite number > 0"):
        deconflict(swap.problem, roadmap, s, t, 1.0, horizon=-1.0)
    with pytest.raises(WindgraphError, match="weight must be a finite number >= 1"):
        deconflict(swap.problem, roadmap, s, t, 1.0, weight=0.5)
    with pytest.raises(WindgraphError, match=r"targets must have the shape of starts"):
        deconflict(swap.problem, roadmap, s, t[:2], 1.0)


# --- command line --------------------------------------------------------------------
def _write(tmp_path, scenario_text):
    path = tmp_path / "sc.toml"
    path.write_text(scenario_text)
    return path


SWAP_TOML = """
[domain]
bounds = [[-10.0, 10.0], [-10.0, 10.0]]
[grid]
nodes = [21, 21]
radius = 1.5
[wind]
kind = "uniform"
velocity = [1.0, 0.5]
[control]
kind = "box"
umax = [5.0, 5.0]
[cost]
kind = "time"
[fleet]
starts = [[8.0, 0.0], [0.0, 8.0], [-8.0, 0.0], [0.0, -8.0]]
targets = [[-8.0, 0.0], [0.0, -8.0], [8.0, 0.0], [0.0, 8.0]]
assignment = "fixed"
separation = SEP
"""


def test_cli_plan_json_reports_delays_holds_and_added_cost(tmp_path, capsys):
    path = _write(tmp_path, SWAP_TOML.replace("SEP", "3.0"))
    assert main(["plan", str(path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    sep = record["separation"]
    assert sep["separation"] == 3.0 and sep["planned_min_separation"] >= 3.0
    assert sep["resolved_conflicts"] and {"uavs", "position", "time"} <= set(
        sep["resolved_conflicts"][0])
    for row in record["assignment"]:
        assert {"departure_delay", "holds", "cost", "unconstrained_cost", "added_cost",
                "hold_cost", "detour_cost"} <= set(row)
    assert sep["total_cost"] == pytest.approx(sum(r["cost"] for r in record["assignment"]))


def test_cli_rejects_close_starts_with_one_line(tmp_path, capsys):
    path = _write(tmp_path, SWAP_TOML.replace("SEP", "20.0"))
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("windgraph: error: fleet.starts[") and "closer than" in err
    assert err.count("\n") == 1


# --- flown -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def flown_swap(swap):
    from windgraph.planner import fly

    plan = plan_fleet(swap)
    return plan, fly(plan)


def test_flown_swap_keeps_the_separation_pairwise(flown_swap):
    plan, result = flown_swap
    assert result.dt == 0.001 and result.all_arrived
    # independently of the module under test: every pair on a dense common time grid
    t_end = max(f.time for f in result.flights)
    times = np.linspace(0.0, t_end + 1.0, 40_001)
    positions = result.sample(times)  # (n, M, 2), each held at its target after arrival
    for a in range(4):
        for b in range(a + 1, 4):
            gap = np.hypot(*(positions[:, a] - positions[:, b]).T)
            assert gap.min() >= 3.0, (a, b, gap.min())
    from windgraph.fleet.flown import flown_separation

    flown = flown_separation(result)
    dense = min(np.hypot(*(positions[:, a] - positions[:, b]).T).min()
                for a in range(4) for b in range(a + 1, 4))
    assert 3.0 <= flown.fleet <= dense + 1e-9  # the exact minimum is below any sample's
    # flown as planned: arrival times within a few steps of the schedule
    for f, s in zip(result.flights, plan.separated.schedules, strict=True):
        assert f.time == pytest.approx(s.arrive[-1], abs=0.01)


def test_cli_simulate_json_adds_min_separation_and_common_time_csv(tmp_path, capsys):
    path = _write(tmp_path, SWAP_TOML.replace("SEP", "3.0"))
    csv = tmp_path / "t.csv"
    assert main(["simulate", str(path), "--json", "--trajectories", str(csv)]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["separation_kept"] and record["min_separation"] >= 3.0
    assert min(u["min_separation"] for u in record["uavs"]) == pytest.approx(
        record["min_separation"])
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    times = [table[table[:, 0] == k, 1] for k in range(4)]
    for t in times[1:]:
        np.testing.assert_array_equal(t, times[0])  # every UAV at the same times
    # each UAV's estimate is its separated schedule's cost (it was the unconstrained one)
    assert main(["plan", str(path), "--json"]) == 0
    planned = json.loads(capsys.readouterr().out)["assignment"]
    for flown, row in zip(record["uavs"], planned, strict=True):
        assert flown["estimated_cost"] == row["cost"]
        assert flown["unconstrained_cost"] == row["unconstrained_cost"]
    assert any(r["cost"] > r["unconstrained_cost"] for r in planned)


def test_cli_plan_text_lists_holds_and_totals(tmp_path, capsys):
    path = _write(tmp_path, SWAP_TOML.replace("SEP", "3.0"))
    assert main(["plan", str(path)]) == 0
    out = capsys.readouterr().out
    assert "separation 3 (prioritized" in out and "conflict(s) of the unconstrained plan" in out
    assert out.count("\n") >= 7 and "planned min separation" in out


def test_cli_reports_an_impossible_separation_on_one_line(tmp_path, capsys):
    corridor = """
[domain]
bounds = [[0.0, 20.0], [0.0, 4.0]]
[grid]
nodes = [21, 5]
radius = 1.5
[wind]
kind = "uniform"
velocity = [0.5, 0.0]
[control]
kind = "disk"
speed = 5.0
[cost]
kind = "time"
[[barrier]]
kind = "halfplanes"
a = [[0.0, 1.0]]
b = [2.5]
[[barrier]]
kind = "halfplanes"
a = [[0.0, -1.0]]
b = [-1.5]
[fleet]
starts = [[2.0, 2.0], [18.0, 2.0]]
targets = [[18.0, 2.0], [2.0, 2.0]]
assignment = "fixed"
separation = 3.0
"""
    path = _write(tmp_path, corridor)
    assert main(["simulate", str(path), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("windgraph: error: no separated plan within the limits")
    assert "UAVs 0 and 1 come within" in captured.err and captured.err.count("\n") == 1


def test_separation_examples_load_and_swap_antipodes():
    from conftest import EXAMPLES

    from windgraph.io.scenario import load_scenario

    files = sorted((EXAMPLES / "separation").glob("*.toml"))
    assert len(files) == 9
    for path in files:
        sc = load_scenario(path)
        assert sc.fleet.separation is not None
        if path.name.startswith("swap"):
            assert sc.fleet.assignment == "fixed"
            np.testing.assert_array_equal(sc.fleet.targets, -sc.fleet.starts)


def test_cli_plot_writes_the_resolved_conflicts(tmp_path, capsys):
    path = _write(tmp_path, SWAP_TOML.replace("SEP", "3.0"))
    out = tmp_path / "plan.png"
    assert main(["plot", str(path), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "resolved conflicts" in capsys.readouterr().out
    plain = _write(tmp_path, SWAP_TOML.replace("separation = SEP", ""))
    assert main(["plot", str(plain), "--out", str(out)]) == 0
    assert main(["plot", str(plain), "--out", str(tmp_path / "x.svg")]) == 2


def test_plan_plot_marks_every_resolved_conflict(swap):
    import matplotlib

    matplotlib.use("Agg")
    plan = plan_fleet(swap)
    ax = plan.plot()
    crosses = [ln for ln in ax.lines if ln.get_marker() == "x"]
    assert len(crosses) == len(plan.separated.resolved_conflicts) > 0


def test_refined_plans_refuse_a_separation(swap):
    with pytest.raises(WindgraphError, match=r"fleet\.separation: refined trajectories"):
        plan_fleet(swap, refine=True)



# --- hovering, exact ends, spare targets ------------------------------------------------
def _fuel(scenario):
    from dataclasses import replace

    from windgraph.model.costs import FuelCost

    return replace(scenario, problem=replace(scenario.problem, cost=FuelCost()))


def test_a_departure_delay_is_planned_only_where_the_exact_start_can_hover():
    """UAV 4 starts in a narrow jet (wind (3.42, 1.19) against a 2 x 1.5 box) 0.45 from a
    calm node. The search waited at the node's hoverability: the plan delayed UAV 4 by
    0.66 at a start where it cannot hold, and its flight stopped at t = 0."""
    from windgraph.planner import fly

    raw = {"domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
           "grid": {"nodes": [21, 21], "radius": 2.5},
           "wind": {"kind": "expression",
                    "w1": "1.423 + 2.0*exp(-((x1+4.45)**2 + (x2+2)**2)/0.02)",
                    "w2": "1.193 + 0*x1"},
           "control": {"kind": "box", "umax": [2.0, 1.5]}, "cost": {"kind": "time"},
           "fleet": {"starts": [[-9.0, 6.0], [-1.0, 0.0], [2.0, -4.0], [9.0, -8.0],
                                [-4.45, -2.0]],
                     "targets": [[-7.0, 9.0], [-6.0, 3.0], [-7.0, -9.0], [5.0, -5.0],
                                 [1.0, -2.0]],
                     "assignment": "fixed", "separation": 3.0},
           "simulation": {"dt": 0.01}}
    sc = scenario_from_dict(raw)
    problem = sc.problem
    assert not problem.control.contains(-problem.wind(sc.fleet.starts[4:5]))[0]
    plan = plan_fleet(sc)
    for schedule, start in zip(plan.separated.schedules, sc.fleet.starts, strict=True):
        if schedule.departure_delay > 0:
            assert problem.control.contains(-problem.wind(start[None]))[0], schedule.uav
    assert plan.separated.schedules[4].departure_delay == 0.0
    result = fly(plan)
    assert result.all_arrived
    from windgraph.fleet.flown import flown_separation

    assert flown_separation(result).keeps(3.0)


def test_a_target_where_the_uav_cannot_hover_is_flagged(tmp_path, capsys):
    """A separated plan keeps an arrived UAV at its target (the others keep clear of it);
    in a jet of 3 against an air speed of 2 it cannot hover there, only land. The plan
    said nothing of it; it now flags the UAV (the plan itself still stands)."""
    raw = {"domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
           "grid": {"nodes": [41, 41], "radius": 2.5},
           "wind": {"kind": "expression", "w1": "3.0*exp(-(x2/2.5)**2)", "w2": "0*x1"},
           "control": {"kind": "disk", "speed": 2.0}, "cost": {"kind": "time"},
           "fleet": {"starts": [[-8.0, 0.0], [0.0, -8.0]], "targets": [[0.0, 0.0], [0.0, 8.0]],
                     "assignment": "fixed", "separation": 2.0}}
    plan = plan_fleet(scenario_from_dict(raw))
    assert [s.can_hover_at_target for s in plan.separated.schedules] == [False, True]
    rows = plan.plan_dict()["assignment"]
    assert [r["can_hover_at_target"] for r in rows] == [False, True]
    one = dict(raw, fleet=dict(raw["fleet"], starts=[[-8.0, 0.0]], targets=[[0.0, 0.0]]))
    assert not plan_fleet(scenario_from_dict(one)).separated.schedules[0].can_hover_at_target


def test_a_fuel_departure_delay_costs_the_hover_it_is_flown_as():
    """The flight holds a departure delay with u = -w: for fuel it burns |w| per time
    unit, as the search costed it. The schedule had called it free ("on the ground")."""
    from windgraph.planner import fly

    sc = _fuel(_scenario([(-7, 8), (0, -2), (4, -3)], [(2, 6), (5, -6), (8, 4)],
                         separation=3.0))
    plan = plan_fleet(sc)
    delayed = [s for s in plan.separated.schedules if s.departure_delay > 0.05]
    assert delayed
    hover = float(np.hypot(1.0, 0.5))  # fuel per time unit of u = -w in the wind (1, 0.5)
    for s in delayed:
        assert not s.holds
        assert s.hold_cost == pytest.approx(hover * s.departure_delay, rel=1e-12)
    result = fly(plan)
    for flight, s in zip(result.flights, plan.separated.schedules, strict=True):
        assert flight.arrived
        assert flight.estimated_cost == s.cost
        assert flight.realised_cost == pytest.approx(s.cost, rel=2e-3)


def test_a_start_and_target_on_one_node_keep_their_leg():
    """Both ends round to the node (0, 0): the schedule had one waypoint, the target, so
    its trajectory put the UAV at the target from t = 0 and the separation check missed
    the leg it flies."""
    sc = _scenario([(0.45, 0.45), (-6.0, 5.0)], [(-0.45, -0.45), (6.0, 5.0)], separation=1.2)
    plan = plan_fleet(sc)
    s0 = plan.separated.schedules[0]
    assert s0.waypoints[0].tolist() == [0.45, 0.45]
    assert s0.waypoints[-1].tolist() == [-0.45, -0.45]
    times, positions = s0.trajectory()
    assert times[-1] == s0.arrive[-1]
    assert positions[0].tolist() == [0.45, 0.45] and s0.arrive[-1] > 0 and s0.cost > 0


def test_rounding_at_the_separation_is_not_a_conflict():
    """Starts exactly D apart: the flown minimum came out 1 - 3e-13 against D = 1, which
    `simulate` called VIOLATED (exit 1)."""
    from windgraph.fleet import SeparationReport

    def report(d):
        return SeparationReport(np.array([[np.inf, d], [d, np.inf]]), np.zeros((2, 2)),
                                np.zeros((2, 2, 2)))

    assert report(1.0 - 3e-13).keeps(1.0) and not report(1.0 - 3e-13).conflicts(1.0)
    assert not report(1.0 - 1e-6).keeps(1.0) and len(report(1.0 - 1e-6).conflicts(1.0)) == 1


def test_spare_targets_are_spacing_checked_only_when_assigned():
    """Two UAVs, four targets, two of the spare ones 0.1 apart: reading the scenario
    refused it, although two UAVs can never be sent to both. Assigned, they are refused
    by their indices in the scenario."""
    far = _scenario([(-8, 0), (-8, 4)], [(8, 0), (8, 4), (-9, -9.5), (8, 4.1)],
                    separation=1.0, assignment="hungarian")
    plan = plan_fleet(far)
    assert plan.separated is not None and not {1, 3} <= set(plan.assignment.targets.tolist())
    near = _scenario([(-8, 0), (-8, 4)], [(9, 9), (-6, 0), (9, -9), (-6, 0.1)],
                     separation=1.0, assignment="hungarian")
    with pytest.raises(WindgraphError, match=r"fleet\.targets\[3\] \[-6\.0, 0\.1\] is 0\.1 from "
                                             r"fleet\.targets\[1\] \[-6\.0, 0\.0\]"):
        plan_fleet(near)



def test_a_fuel_plan_in_a_varying_wind_is_flown_on_its_schedule():
    """Eq. 10 re-optimised each leg's duration in flight: in this sine wind a planned
    arrival of 61.7 came at 46.0 and the fleet came within 0.62 of each other (D = 3).
    The schedule's times now steer each leg (the plan's straight leg at its pace)."""
    from windgraph.fleet.flown import flown_separation
    from windgraph.planner import fly

    sc = scenario_from_dict({
        "domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
        "grid": {"nodes": [21, 21], "radius": 2.5},
        "wind": {"kind": "expression", "w1": "1.5*sin(x2/3)", "w2": "1.2*cos(x1/4)"},
        "control": {"kind": "box", "umax": [2.0, 1.5]}, "cost": {"kind": "fuel"},
        "fleet": {"starts": [[-4.0, -6.0], [6.0, 6.0], [0.0, -7.0], [6.0, 0.0], [-7.0, -7.0]],
                  "targets": [[-2.0, 4.0], [-9.0, -1.0], [0.0, 9.0], [-5.0, 6.0], [5.0, 1.0]],
                  "assignment": "bottleneck", "separation": 3.0},
        "simulation": {"dt": 0.01}})
    plan = plan_fleet(sc)
    result = fly(plan)
    assert result.all_arrived
    assert flown_separation(result).keeps(3.0)
    # within 10 % of the schedule (UAV 0 is 6 % late: its control cannot fly every leg's
    # straight line at the planned pace in this wind, and flies those legs by eq. 10)
    late = [abs(f.time / s.arrive[-1] - 1.0) for f, s in zip(
        result.flights, plan.separated.schedules, strict=True)]
    assert max(late) <= 0.1 and sorted(late)[2] <= 1e-3


# --- the reactive baseline ---------------------------------------------------------------
def test_orca_velocity_keeps_the_preferred_one_when_nothing_is_near():
    from windgraph.fleet.reactive import orca_velocity

    v = orca_velocity(np.zeros(2), np.zeros(2), np.array([3.0, 4.0]), np.zeros((0, 2)),
                      np.zeros((0, 2)), np.zeros(0, dtype=bool), 1.0, 2.0, 0.01,
                      np.zeros(2), 10.0)
    np.testing.assert_allclose(v, [3.0, 4.0])
    # a preferred velocity beyond the speed disk is cut to its edge
    v = orca_velocity(np.zeros(2), np.zeros(2), np.array([30.0, 40.0]), np.zeros((0, 2)),
                      np.zeros((0, 2)), np.zeros(0, dtype=bool), 1.0, 2.0, 0.01,
                      np.zeros(2), 10.0)
    np.testing.assert_allclose(v, [6.0, 8.0])


def test_orca_head_on_pair_turns_aside_and_shares_the_avoidance():
    from windgraph.fleet.reactive import orca_velocity

    # A at the origin heading +x at 1, B 4 ahead heading -x at 1: they would meet at t = 2
    args = (np.array([[4.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([True]), 1.0, 3.0,
            0.01, np.zeros(2), 5.0)
    va = orca_velocity(np.zeros(2), np.array([1.0, 0.0]), np.array([1.0, 0.0]), *args)
    assert abs(va[1]) > 1e-3 and np.hypot(*va) <= 5.0 + 1e-9  # aside, within the disk
    # B, mirrored, turns the other way; together they pass at least 1 apart within 3 s
    vb = orca_velocity(np.array([4.0, 0.0]), np.array([-1.0, 0.0]), np.array([-1.0, 0.0]),
                       np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([True]), 1.0,
                       3.0, 0.01, np.zeros(2), 5.0)
    d, _ = segment_closest_approach(np.array([4.0, 0.0]), vb - va, 3.0)
    assert d >= 1.0 - 1e-6


def test_reactive_flight_of_a_head_on_pair_arrives_and_keeps_apart():
    from windgraph.fleet.reactive import fly_reactive

    pair = _scenario([(8, 0), (-8, 0)], [(-8, 0), (8, 0)], separation=3.0)
    roadmap = scenario_roadmap(pair)
    flight = fly_reactive(pair.problem, roadmap, pair.fleet.starts, pair.fleet.targets, 3.0,
                          max_time=60.0)
    assert flight.arrived.all()
    assert flight.separation().fleet >= 3.0 * (1 - 1e-3)  # ORCA keeps D to its numerics
    grid = pair.problem.grid
    optimum = roadmap.cost(grid.nearest_node(pair.fleet.starts),
                           grid.nearest_node(pair.fleet.targets))
    assert np.all(flight.cost > optimum)  # the way around costs time
    np.testing.assert_array_equal(flight.violation, 0.0)  # no barrier, in the domain


def test_reactive_flight_reports_the_barrier_orca_pushed_a_uav_into():
    # a head-on pair in a corridor of half-width 2 with separation 3: ORCA, which knows
    # nothing of barriers, makes room by pushing one UAV 3 off the axis, 1 into the wall
    from windgraph.fleet.reactive import fly_reactive

    walls = [{"kind": "halfplanes", "a": [[0.0, 1.0]], "b": [2.0]},
             {"kind": "halfplanes", "a": [[0.0, -1.0]], "b": [2.0]}]
    pair = _scenario([(8, 0), (-8, 0)], [(-8, 0), (8, 0)], separation=3.0, barriers=walls,
                     nodes=(41, 41))
    flight = fly_reactive(pair.problem, scenario_roadmap(pair), pair.fleet.starts,
                          pair.fleet.targets, 3.0, max_time=60.0)
    pushed = int(np.argmax(flight.violation))
    assert flight.violation[1 - pushed] == 0.0
    off_axis = float(np.abs(flight.positions[pushed, :, 1]).max())
    assert off_axis == pytest.approx(3.0, abs=0.05)
    assert flight.violation[pushed] == pytest.approx(off_axis - 2.0, abs=1e-3)


@pytest.mark.parametrize("method", ["prioritized", "pbs"])
def test_starts_exactly_the_separation_apart_closing_in_fail_cleanly(method):
    """Two UAVs swapping ends exactly D = 16 apart: the second UAV's start node has no safe
    interval at all (the first closes in from t = 0 and holds there), and the search
    indexed the empty interval list (IndexError, a traceback from `windgraph plan`)."""
    sc = _scenario([(-8, 0), (8, 0)], [(8, 0), (-8, 0)], separation=16.0)
    with pytest.raises(SeparationError, match=r"no separated plan within the limits "
                                              r"\(separation 16.*UAV \d cannot keep clear"):
        plan_fleet(sc, deconfliction=method)


def test_the_exact_ends_never_cut_a_leg_through_a_barrier():
    """The exact start replaced the route's first node: its leg start -> second node cut
    through a small zone beside the start (the roadmap's own edges go around it), and the
    flight stopped in it (`entered a barrier`) while `plan` reported the route as fine.
    The start's node is kept where the cut would cross a barrier."""
    from windgraph.fleet.flown import flown_separation
    from windgraph.model.barriers import any_segment_hits
    from windgraph.planner import fly

    box = {"kind": "polygon", "vertices": [[0.3, -0.2], [0.7, -0.2], [0.7, 0.2], [0.3, 0.2]]}
    sc = _scenario([(0.45, 0.45), (-8, 8)], [(4, -3), (-8, -8)], separation=2.0,
                   barriers=[box])
    plan = plan_fleet(sc)
    for s in plan.separated.schedules:
        w = s.waypoints
        assert not any_segment_hits(sc.problem.barriers, w[:-1], w[1:]).any(), s.uav
        assert np.array_equal(w[0], sc.fleet.starts[s.uav])
        assert np.array_equal(w[-1], sc.fleet.targets[s.uav])
        assert s.cost >= s.unconstrained_cost - 1e-9 and s.hold_cost >= 0.0
    first = plan.separated.schedules[0]
    np.testing.assert_array_equal(first.waypoints[1], [0.0, 0.0])  # its start's node
    result = fly(plan, dt=0.01)
    assert [f.reason for f in result.flights] == ["arrived", "arrived"]
    assert max(f.barrier_depth for f in result.flights) == 0.0
    assert flown_separation(result).keeps(2.0)


def test_exact_ends_that_lose_the_separation_are_planned_again_with_a_wider_margin(
        monkeypatch):
    """Off-node starts and targets (a random fleet of four in a formula wind): at the
    first margin (and at twice it) the legs to the exact ends lose the separation;
    planned again with four times the margin, the schedule keeps it and so does the
    flight."""
    raw = {"domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
           "grid": {"nodes": [21, 21], "radius": 2.5},
           "wind": {"kind": "expression", "w1": "0.5*sin(x2/3)", "w2": "0.3*cos(x1/4)"},
           "control": {"kind": "disk", "speed": 2.0}, "cost": {"kind": "time"},
           "fleet": {"starts": [[5.14, -1.54], [4.22, 3.8], [7.78, -6.93], [4.12, 7.69]],
                     "targets": [[8.42, -8.74], [6.55, 8.66], [8.23, -6.32], [8.51, 7.02]],
                     "assignment": "fixed", "separation": 1.499}}
    scenario = scenario_from_dict(raw)
    with monkeypatch.context() as patch:
        patch.setattr(deconfliction, "MARGIN_FACTORS", (1.0,))
        with pytest.raises(SeparationError, match="after placing the exact starts"):
            plan_fleet(scenario)
    plan = plan_fleet(scenario)
    separated = plan.separated
    assert separated.planning_separation == pytest.approx(1.499 * 1.4)
    assert separated.planned.fleet >= 1.499
    from windgraph.fleet.flown import flown_separation
    from windgraph.planner import fly

    result = fly(plan, dt=0.01)
    assert result.all_arrived
    assert flown_separation(result).keeps(1.499)


@pytest.mark.parametrize("ends", ["starts", "targets"])
def test_two_ends_nearest_one_node_are_refused_as_such(ends):
    """Two starts (targets) 0.4 apart, on a grid of spacing 1, share their nearest node:
    the search on nodes saw them 0 apart and could find no plan, and the error said the
    unconstrained routes "come within 0 near (-8, 0) at t = 0"."""
    near = [(-8.0, 0.0), (-8.0, 0.4)]
    far = [(8.0, 0.0), (8.0, 2.0)]
    starts, targets = (near, far) if ends == "starts" else (far, near)
    scenario = _scenario(starts, targets, separation=0.3)
    with pytest.raises(SeparationError, match=re.escape(
            f"{ends}[0] [-8.0, 0.0] and {ends}[1] [-8.0, 0.4] are nearest the same grid "
            "node [-8.0, 0.0]: the separated plan is searched on the grid's nodes, where "
            "they would be 0 apart (they are 0.4 apart: a grid spacing below 0.282843 gives "
            "each its own node)")):
        plan_fleet(scenario)
    finer = _scenario(starts, targets, separation=0.3, nodes=(81, 81), radius=0.6)
    plan = plan_fleet(finer)
    assert plan.separated.planned.fleet >= 0.3

"""Closed-loop flight: the paper's examples, the two engines, integrals and end reasons.

The paper's examples are flown with the default ``"waypoint"`` law at the paper's
``dt = 0.001`` (compiled engine); the numpy engine is compared with the compiled one on
short flights (coarse grids, ``dt = 0.01``: numpy costs ~300 us per step).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from conftest import ENGINES

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    HalfPlanes,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    UniformWind,
    WindgraphError,
)
from windgraph.online import simulation
from windgraph.online.guidance import GuidanceStatus
from windgraph.online.reference import Reference
from windgraph.online.simulation import (
    ARRIVED,
    ENTERED_BARRIER,
    REASONS,
    STALL_CELLS,
    STALL_RTOL,
    STALLED,
    TIME_LIMIT,
    simulate,
)
from windgraph.online.stops import StopReason
from windgraph.paper.data import paper_scenario
from windgraph.planner import fly, plan_fleet

#: Realised time against the roadmap's estimate, paper time example, waypoint law.
#: The estimate sums chord times with the wind at each chord's midpoint; the flight
#: meets the true wind and switches waypoints up to s/2 early, an O(s) difference.
#: Measured: at most 0.72% at s = 2 and 0.23% at s = 1; allowed: about 3x that.
TIME_RTOL = {"s2": 0.02, "s1": 0.005}
#: Realised fuel above the estimate, paper fuel example at s = 1: waypoint mode flies
#: the graph's own edges, so it may not cost more than the plan (measured: never more).
FUEL_S1_OVER = 0.015
#: Realised fuel below the estimate at s = 1: a drift leg of the plan is a chain of
#: chords priced with the midpoint wind; the flight drifts on the true (rotating) wind
#: and pays less. Measured: 6.6% below on UAV 2, which drifts once around the origin
#: (path length ~372); the other three within 1.8%.
FUEL_S1_UNDER = 0.10
#: numpy and compiled engines: the same algorithm in a different order of operations;
#: rounding differences only (a few ulps per step over <= 2,000 steps), relative.
PARITY_RTOL = 1e-6
#: Positions and intrusion depths compared across engines (length units, |x| <= 100).
PARITY_ATOL = 1e-6
#: Integrals re-summed from a trajectory recorded at every step: rounding only.
RESUM_RTOL = 1e-9


# --- the paper's examples ---------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    """Plans and flights of the paper's examples, built once (s=1 graph ~0.5 s each)."""
    plans, flights = {}, {}

    def plan(problem, tag):
        if (problem, tag) not in plans:
            plans[problem, tag] = plan_fleet(paper_scenario(problem, tag),
                                             assignment="permutations")
        return plans[problem, tag]

    def flown(problem, tag, **options):
        key = (problem, tag, tuple(sorted(options.items())))
        if key not in flights:
            flights[key] = fly(plan(problem, tag), **options)
        return flights[key]

    return plan, flown


@pytest.mark.parametrize("tag", ["s2", "s1"])
def test_paper_time_every_uav_arrives_near_its_estimate(paper, tag):
    plan, flown = paper
    p = plan("time", tag)
    result = flown("time", tag)
    assert result.dt == 1e-3 and result.objective == "time"
    assert result.all_arrived, [f.reason for f in result.flights]
    np.testing.assert_array_equal([f.target_index for f in result.flights], p.assignment.targets)
    np.testing.assert_array_equal([f.estimated_cost for f in result.flights],
                                  p.assignment.costs)
    for f in result.flights:
        assert f.reason == ARRIVED
        assert f.realised_cost == f.time
        assert abs(f.realised_cost / f.estimated_cost - 1) <= TIME_RTOL[tag], f
        assert 0.0 <= f.max_intrusion <= 0.05 * p.roadmap.grid.mesh_size


def test_paper_fuel_s1_every_uav_arrives_near_its_estimate(paper):
    _, flown = paper
    result = flown("fuel", "s1")
    assert result.objective == "fuel"
    assert result.all_arrived, [f.reason for f in result.flights]
    for f in result.flights:
        assert f.realised_cost == f.fuel
        ratio = f.realised_cost / f.estimated_cost
        assert 1 - FUEL_S1_UNDER <= ratio <= 1 + FUEL_S1_OVER, f


def test_paper_trajectories_are_consistent(paper):
    _, flown = paper
    p = paper[0]("time", "s1")
    starts = p.scenario.require_fleet().starts
    for f in flown("time", "s1").flights:
        check_trajectory(f, starts[f.uav])


def check_trajectory(f, start):
    tr = f.trajectory
    k = len(tr.times)
    assert tr.positions.shape == (k, 2) and tr.controls.shape == (k, 2)
    assert tr.times[0] == 0.0
    np.testing.assert_array_equal(tr.positions[0], start)
    assert np.all(np.diff(tr.times) > 0)
    if f.arrived:
        np.testing.assert_allclose(tr.times[-1], f.time, rtol=1e-12)
        np.testing.assert_array_equal(tr.positions[-1], f.final_position)


def test_nearest_mode_entering_the_wedge_is_reported(paper):
    """The literal eq. 11 law cuts corners at the wedge; an intrusion beyond the
    boundary tolerance ends the flight there, reported, never ignored."""
    p = paper[0]("time", "s1")
    tol = 1e-3  # a tiny boundary tolerance (s = 1)
    result = fly(p, mode="nearest", boundary_tolerance=tol)
    wedge = p.scenario.problem.barriers[0]
    entered = [f for f in result.flights if f.reason == ENTERED_BARRIER]
    assert entered, "expected the nearest law to graze the wedge at s=1"
    for f in result.flights:
        assert f.max_intrusion >= 0.0
        if f.max_intrusion > tol:
            assert not f.arrived and f.reason == ENTERED_BARRIER
        else:
            assert f.arrived
    for f in entered:
        # it stopped at the first step deeper than tol: inside, by at most one step more
        x = f.final_position
        depth = np.min((wedge.a @ x - wedge.b) / np.hypot(*wedge.a.T))
        assert tol < depth <= tol + 30.0 * result.dt  # ground speed <= ~30 in this wind
        np.testing.assert_allclose(f.max_intrusion, depth, rtol=1e-9)
        assert p.scenario.problem.blocked(x[None])[0]


# --- numpy and compiled engines ---------------------------------------------------------
GRID = Grid.from_bounds([[-10.0, 10.0], [-10.0, 10.0]], (21, 21))  # s = 1
STARTS = np.array([[-9.0, -8.0], [-8.0, 9.0], [9.0, -9.0], [4.0, 6.0], [-6.0, -2.0]])
TARGETS = np.array([[7.0, 8.0], [8.5, -6.2], [-8.0, 6.0], [4.0, 6.0], [6.0, -1.0]])

CASES = {
    "disk-uniform-time": (Problem(GRID, 2.3, UniformWind((0.8, -0.4)), DiskControl(3.0),
                                  TimeCost()), "waypoint"),
    "box-rotation-circle-time": (Problem(GRID, 2.3, RotationWind(0.08), BoxControl((3.0, 3.0)),
                                         TimeCost(), (Circle((0.5, 0.5), 3.5),)), "waypoint"),
    "box-rotation-circle-nearest": (Problem(GRID, 2.3, RotationWind(0.08),
                                            BoxControl((3.0, 3.0)), TimeCost(),
                                            (Circle((0.5, 0.5), 3.5),)), "nearest"),
    "box-rotation-wedge-fuel": (Problem(GRID, 2.3, RotationWind(0.1), BoxControl((3.0, 3.0)),
                                        FuelCost(), (HalfPlanes.create(
                                            [[-8.0, 1.0], [8.0, 1.0]], [6.0, 6.0]),)),
                                "waypoint"),
    # two of these UAVs stall by the circle (the nearest node flips back and forth) until
    # the time limit: the engines must agree on that too
    "disk-circle-fuel-nearest": (Problem(GRID, 2.3, UniformWind((0.5, 0.5)), DiskControl(2.5),
                                         FuelCost(), (Circle((0.0, 0.0), 2.5),)), "nearest"),
}
#: Flight-time limit per case (the default for a fuel objective is 20 x the domain's
#: diagonal over the airspeed: 226 time units, too long for the numpy engine).
MAX_TIME = {"disk-circle-fuel-nearest": 15.0}


def compare_engines(a, b):
    assert a.dt == b.dt and a.objective == b.objective
    assert len(a.flights) == len(b.flights)
    for fa, fb in zip(a.flights, b.flights, strict=True):
        assert (fa.arrived, fa.reason) == (fb.arrived, fb.reason), fa.uav
        for name in ("time", "fuel", "path_length", "realised_cost"):
            np.testing.assert_allclose(getattr(fa, name), getattr(fb, name), rtol=PARITY_RTOL,
                                       atol=PARITY_ATOL, err_msg=f"UAV {fa.uav}: {name}")
        assert fa.estimated_cost == fb.estimated_cost
        np.testing.assert_allclose(fa.final_position, fb.final_position, atol=PARITY_ATOL)
        ta, tb = fa.trajectory, fb.trajectory
        assert len(ta.times) == len(tb.times), f"UAV {fa.uav}: number of samples"
        np.testing.assert_allclose(ta.times, tb.times, rtol=PARITY_RTOL, atol=PARITY_ATOL)
        np.testing.assert_allclose(ta.positions, tb.positions, atol=PARITY_ATOL)
        np.testing.assert_allclose(ta.controls, tb.controls, atol=PARITY_ATOL)
    for fa, fb in zip(a.flights, b.flights, strict=True):  # last: see test_circle_depth_*
        for name in ("barrier_depth", "domain_excursion"):
            np.testing.assert_allclose(getattr(fa, name), getattr(fb, name), atol=PARITY_ATOL,
                                       err_msg=f"UAV {fa.uav}: {name}")


@pytest.mark.needs_numba
@pytest.mark.parametrize("case", CASES)
def test_engines_agree(case):
    problem, mode = CASES[case]
    roadmap = Roadmap.build(problem, GRID.nearest_node(TARGETS))
    runs = [simulate(problem, roadmap, STARTS, TARGETS, dt=1e-2, mode=mode, engine=engine,
                     max_time=MAX_TIME.get(case)) for engine in ("numpy", "numba")]
    compare_engines(*runs)
    reasons = {f.reason for f in runs[0].flights}
    assert ARRIVED in reasons
    for f in runs[0].flights:
        check_trajectory(f, STARTS[f.uav])
        assert f.max_intrusion >= 0.0


@pytest.mark.parametrize("engine", ENGINES)
def test_circle_depth_is_the_exact_distance_to_the_circle(engine):
    """Intrusion into a Circle is ``radius - |x - center|``, not the depth in a polygon
    approximation of it (which differs by up to ~1e-4 r and splits the engines)."""
    problem, mode = CASES["box-rotation-circle-nearest"]
    circle = problem.barriers[0]
    roadmap = Roadmap.build(problem, GRID.nearest_node(TARGETS))
    result = simulate(problem, roadmap, STARTS, TARGETS, dt=1e-2, mode=mode, engine=engine)
    (f,) = [f for f in result.flights if f.reason == ENTERED_BARRIER]
    # the flight ended at its first step deeper than the tolerance: its deepest point
    depth = circle.radius - np.hypot(*(f.final_position - circle.center))
    assert depth > 0.05 * GRID.mesh_size
    np.testing.assert_allclose(f.max_intrusion, depth, rtol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("dt", [0.37, 0.6, 0.7])
def test_a_step_across_a_thin_wall_is_an_intrusion(engine, dt):
    """Steps of 3.7 to 7 length units across a wall 2 wide: both ends of the crossing
    step lie outside it. Intrusion was checked at the ends only, and the flight arrived
    with max_intrusion 0 through the wall."""
    wall = HalfPlanes(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),
                      np.array([-1.0, -1.0, -80.0, -80.0]))  # |x1| < 1, |x2| < 80
    grid = Grid.from_bounds([[-100.0, 100.0], [-100.0, 100.0]], (41, 41))  # s = 5
    problem = Problem(grid, 7.5, UniformWind((0.0, 0.0)), DiskControl(10.0), TimeCost(),
                      barriers=(wall,))
    roadmap = Roadmap.build(problem, grid.nearest_node(np.array([[50.0, 0.0]])))
    straight = Reference.polyline([[-50.0, 0.0], [50.0, 0.0]])
    (f,) = simulate(problem, roadmap, [[-50.0, 0.0]], [[50.0, 0.0]], dt=dt,
                    references=[straight], engine=engine).flights
    assert not f.arrived and f.reason == ENTERED_BARRIER
    assert f.max_intrusion > 0.05 * grid.mesh_size
    assert abs(f.final_position[0]) > 1.0  # the step's end is outside: its chord is not
    # the roadmap's guidance goes round the wall, its corner cuts within the tolerance
    (g,) = simulate(problem, roadmap, [[-50.0, 0.0]], [[50.0, 0.0]], dt=0.1,
                    engine=engine).flights
    assert g.arrived and 0.0 < g.max_intrusion <= 0.05 * grid.mesh_size


def test_a_flight_that_stalls_ends_as_stalled_not_at_the_time_limit():
    """Fuel near a stagnation point of a sine wind: eq. 10 prices the leg to the aim node
    at a midpoint wind of almost nothing (a long, nearly free drift) while the wind at the
    UAV pushes back: the feedback's fixed point is a hover, u = -w. The flight burnt fuel
    hovering to the time limit (400 time units, 280 fuel against an estimate of 63). (An
    expression wind: the plain-Python binding of the one loop; the compiled one is the
    same code.)"""
    from windgraph.io.scenario import scenario_from_dict

    sc = scenario_from_dict({
        "domain": {"bounds": [[-100.0, 100.0], [-100.0, 100.0]]},
        "grid": {"nodes": [38, 38], "radius": 12.5},
        "wind": {"kind": "expression", "w1": "4.22*sin(x2/24.6)", "w2": "6.29*cos(x1/31.3)"},
        "control": {"kind": "box", "umax": [10.0, 10.0]}, "cost": {"kind": "fuel"},
        "fleet": {"starts": [[37.48, 17.25]], "targets": [[-98.68, -63.43]]}})
    plan = plan_fleet(sc)
    engine = "numpy"
    (f,) = fly(plan, dt=0.02, engine=engine, max_time=300.0).flights
    assert not f.arrived and f.stop == StopReason.STALLED and f.reason == STALLED
    window = STALL_CELLS * sc.problem.grid.mesh_size / sc.problem.control.max_speed
    assert f.time < 250.0 and window < 10.0
    held = f.trajectory.positions[f.trajectory.times >= f.time - window]
    assert np.ptp(held, axis=0).max() <= STALL_RTOL * sc.problem.grid.mesh_size
    (g,) = fly(plan, dt=0.02, engine=engine, max_time=150.0, stall_time=np.inf).flights
    assert g.reason == TIME_LIMIT and g.time == 150.0
    with pytest.raises(WindgraphError, match="stall_time must be a number > 0"):
        fly(plan, dt=0.02, engine=engine, stall_time=0.0)


@pytest.mark.needs_numba
def test_honest_slow_flights_are_not_stalls():
    """A headwind 0.004 below the airspeed (ground speed 0.004) and a fuel drift 0.05 from
    a rotation's centre (0.004) are slow, not stalled; a first stall rule (0.01 s per 20
    cells at top speed) ended both."""
    grid = Grid.from_bounds([[0.0, 10.0], [0.0, 10.0]], (11, 11))
    head = Problem(grid, 1.5, UniformWind((-9.996, 0.0)), DiskControl(10.0), TimeCost())
    rm = Roadmap.build(head, grid.nearest_node(np.array([[9.0, 5.0]])))
    (f,) = simulate(head, rm, [[1.0, 5.0]], [[9.0, 5.0]], dt=0.01, engine="numba",
                    max_time=2500.0).flights
    assert f.arrived and f.time == pytest.approx(2000.0, rel=1e-3)
    small = Grid.from_bounds([[-1.0, 1.0], [-1.0, 1.0]], (201, 201))  # s = 0.01
    drift = Problem(small, 0.015, RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost())
    rm = Roadmap.build(drift, small.nearest_node(np.array([[0.0, -0.05]])))
    (g,) = simulate(drift, rm, [[0.05, 0.0]], [[0.0, -0.05]], dt=0.01,
                    engine="numba").flights
    assert g.arrived and g.time > 19.0


@pytest.mark.needs_numba
def test_engines_agree_on_the_paper_time_example(paper):
    p = paper[0]("time", "s2")
    runs = [fly(p, dt=1e-2, engine=engine) for engine in ("numpy", "numba")]
    compare_engines(*runs)
    assert runs[0].all_arrived


@pytest.mark.needs_numba
def test_auto_engine_is_compiled_when_supported():
    problem, _ = CASES["disk-uniform-time"]
    roadmap = Roadmap.build(problem, GRID.nearest_node(TARGETS))
    a = simulate(problem, roadmap, STARTS, TARGETS, dt=1e-2, engine="auto")
    b = simulate(problem, roadmap, STARTS, TARGETS, dt=1e-2, engine="numba")
    for fa, fb in zip(a.flights, b.flights, strict=True):
        assert fa.time == fb.time and fa.fuel == fb.fuel


def test_unsupported_problem_numba_refused_auto_falls_back():
    wind = ExpressionWind("0.5 + 0*x1", "0.1*sin(x1)")
    problem = Problem(GRID, 2.3, wind, DiskControl(3.0), TimeCost())
    targets, starts = TARGETS[:2], STARTS[:2]
    roadmap = Roadmap.build(problem, GRID.nearest_node(targets))
    with pytest.raises(WindgraphError, match="numpy"):
        simulate(problem, roadmap, starts, targets, dt=1e-2, engine="numba")
    auto = simulate(problem, roadmap, starts, targets, dt=1e-2, engine="auto")
    ref = simulate(problem, roadmap, starts, targets, dt=1e-2, engine="numpy")
    assert auto.all_arrived
    for fa, fb in zip(auto.flights, ref.flights, strict=True):
        assert fa.time == fb.time


# --- integrals ------------------------------------------------------------------------
UNIFORM = Problem(Grid.from_bounds([[0.0, 10.0], [0.0, 10.0]], (41, 41)), 0.6,
                  UniformWind((1.0, 0.5)), DiskControl(3.0), TimeCost())
LINE = np.array([[[1.0, 1.0]], [[9.0, 1.0]]])  # along the x1 axis, on nodes


@pytest.fixture(scope="module")
def uniform_roadmap():
    return Roadmap.build(UNIFORM, UNIFORM.grid.nearest_node(LINE[1]))


@pytest.mark.parametrize("engine", ENGINES)
def test_fuel_of_a_constant_control_is_speed_times_time(uniform_roadmap, engine):
    """Disk control, time cost, uniform wind: |u*| = 3 throughout, so fuel = 3 t."""
    f = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-2, engine=engine).flights[0]
    assert f.arrived
    np.testing.assert_allclose(np.hypot(*f.trajectory.controls.T), 3.0, rtol=1e-12)
    np.testing.assert_allclose(f.fuel, 3.0 * f.time, rtol=1e-12)
    # straight along x1 at ground speed 1 + sqrt(3^2 - 0.5^2)
    np.testing.assert_allclose(f.time, 8.0 / (1.0 + np.sqrt(8.75)), rtol=1e-4)


@pytest.mark.parametrize("engine", ENGINES)
def test_fuel_and_length_resum_from_the_trajectory(engine):
    """Recorded at every step: fuel = sum |u_k| dt_k and length = sum |p_k+1 - p_k|."""
    problem, _ = CASES["box-rotation-circle-time"]
    roadmap = Roadmap.build(problem, GRID.nearest_node(TARGETS))
    dt = 1e-2
    result = simulate(problem, roadmap, STARTS, TARGETS, dt=dt, record_interval=dt,
                      engine=engine)
    for f in result.flights:
        if not f.arrived or f.time == 0:
            continue
        tr = f.trajectory
        steps = np.diff(tr.times)
        assert np.all(steps <= dt * (1 + 1e-9))
        fuel = np.sum(np.hypot(*tr.controls[:-1].T) * steps)
        length = np.sum(np.hypot(*np.diff(tr.positions, axis=0).T))
        np.testing.assert_allclose(f.fuel, fuel, rtol=RESUM_RTOL)
        np.testing.assert_allclose(f.path_length, length, rtol=RESUM_RTOL)
        assert np.all(problem.control.contains(tr.controls))


# --- how flights end --------------------------------------------------------------------
@pytest.mark.parametrize("engine", ENGINES)
def test_time_limit_is_reported(uniform_roadmap, engine):
    result = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-2, max_time=0.5,
                      engine=engine)
    f = result.flights[0]
    assert not f.arrived
    assert f.reason == TIME_LIMIT
    np.testing.assert_allclose(f.time, 0.5, rtol=1e-12)
    speed = 1.0 + np.sqrt(8.75)
    np.testing.assert_allclose(f.final_position, [1.0 + 0.5 * speed, 1.0], rtol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
def test_trajectory_ends_where_the_flight_ended(uniform_roadmap, engine):
    """Also at the time limit: the thinned record keeps the final sample (for plots and
    exports), not only the last multiple of the record interval."""
    result = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-3, max_time=0.505,
                      engine=engine)
    f = result.flights[0]
    assert f.reason == TIME_LIMIT
    np.testing.assert_allclose(f.trajectory.times[-1], f.time, rtol=1e-12)
    np.testing.assert_array_equal(f.trajectory.positions[-1], f.final_position)


@pytest.mark.parametrize("engine", ENGINES)
def test_a_full_record_keeps_every_other_sample(uniform_roadmap, engine, monkeypatch):
    """A record capped at 16 samples halves its rate each time it fills: what it keeps
    are samples of the uncapped record (every 2^k-th, at the same times and values), and
    the final one."""
    full = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-3,
                    record_interval=1e-3, engine=engine).flights[0].trajectory
    monkeypatch.setattr(simulation, "MAX_RECORDS", 16)
    kept = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-3,
                    record_interval=1e-3, engine=engine).flights[0].trajectory
    assert 8 <= len(kept.times) <= 16 < len(full.times)
    stride = round((kept.times[1] - kept.times[0]) / 1e-3)
    assert stride >= 2 and stride & (stride - 1) == 0  # halved at least once
    rows = np.arange(len(kept.times) - 1) * stride
    np.testing.assert_array_equal(kept.times[:-1], full.times[rows])
    np.testing.assert_array_equal(kept.positions[:-1], full.positions[rows])
    np.testing.assert_array_equal(kept.times[-1], full.times[-1])
    np.testing.assert_array_equal(kept.positions[-1], full.positions[-1])
    # controls[j]: the control that reached sample j + 1 (the last one repeated)
    np.testing.assert_array_equal(kept.controls[:-2], full.controls[rows[1:] - 1])
    np.testing.assert_array_equal(kept.controls[-2:], full.controls[-2:])


@pytest.mark.parametrize("engine", ENGINES)
def test_start_on_target_arrives_at_time_zero(uniform_roadmap, engine):
    starts = np.array([[9.0, 1.0], [1.0, 1.0]])
    targets = np.array([[9.0, 1.0], [9.0, 1.0]])
    on, flying = simulate(UNIFORM, uniform_roadmap, starts, targets, dt=1e-2,
                          engine=engine).flights
    assert on.arrived and on.reason == ARRIVED
    assert on.time == 0.0 and on.fuel == 0.0 and on.path_length == 0.0
    assert on.realised_cost == 0.0 and on.estimated_cost == 0.0 and on.max_intrusion == 0.0
    np.testing.assert_array_equal(on.final_position, [9.0, 1.0])
    assert len(on.trajectory.times) == 1
    assert flying.arrived and flying.time > 0


@pytest.mark.parametrize("engine", ENGINES)
def test_no_intrusion_in_an_open_domain(uniform_roadmap, engine):
    f = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-2,
                 engine=engine).flights[0]
    assert f.max_intrusion == 0.0
    assert "max_intrusion" in f.to_dict()


@pytest.mark.parametrize("engine", ENGINES)
def test_start_outside_the_domain_is_an_input_error(uniform_roadmap, engine):
    # as for a scenario file and Grid.nearest_node: a position outside is bad input
    start = np.array([[-2.0 * UNIFORM.grid.mesh_size, 1.0]])
    with pytest.raises(WindgraphError, match=r"starts\[0\] .* is outside the domain"):
        simulate(UNIFORM, uniform_roadmap, start, LINE[1], dt=1e-2, engine=engine,
                 estimated_costs=[1.0])


@pytest.mark.parametrize(("starts", "fragment"), [
    ([[0.0, 0.0, 0.0]], "starts must have shape (..., 2)"),
    ([[np.nan, 0.0]], "starts must be finite"),
])
def test_malformed_starts_name_the_argument(uniform_roadmap, starts, fragment):
    with pytest.raises(WindgraphError, match=re.escape(fragment)):
        simulate(UNIFORM, uniform_roadmap, starts, LINE[1], dt=1e-2)


def test_unknown_engine_is_named_first(uniform_roadmap):
    with pytest.raises(WindgraphError, match="engine must be one of auto, numpy, numba"):
        simulate(UNIFORM, uniform_roadmap, [[500.0, 0.0]], LINE[1], engine="gpu")


def test_result_records(uniform_roadmap):
    result = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=1e-2,
                      target_indices=[7], estimated_costs=[2.5])
    d = result.to_dict()
    assert d["dt"] == 1e-2 and d["objective"] == "time"
    (u,) = d["uavs"]
    assert u["target_index"] == 7 and u["estimated_cost"] == 2.5
    assert set(u) >= {"uav", "target_index", "arrived", "reason", "time", "fuel",
                      "path_length", "realised_cost", "estimated_cost", "final_position",
                      "max_intrusion"}


# --- bad input --------------------------------------------------------------------------
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"dt": 0.0}, "dt"),
    ({"dt": float("nan")}, "dt"),
    ({"arrival_tolerance": -1.0}, "arrival_tolerance"),
    ({"boundary_tolerance": -1.0}, "boundary_tolerance"),
    ({"engine": "cuda"}, "auto, numpy, numba"),
    ({"mode": "direct"}, "waypoint, nearest"),
    # each of these was a raw numpy/Python error, or accepted and misread
    ({"record_interval": float("nan")}, "record_interval must be a finite number > 0"),
    ({"record_interval": float("inf")}, "record_interval must be a finite number > 0"),
    ({"record_interval": "0.1"}, "record_interval must be a finite number > 0"),
    ({"estimated_costs": [1.0, 2.0]}, r"estimated_costs must have shape \(1,\)"),
    ({"target_indices": [0.7]}, r"target_indices must be integers >= 0 of shape \(1,\)"),
    ({"target_indices": [0, 1]}, r"target_indices must be integers >= 0 of shape \(1,\)"),
    # nan became the reported estimate; True was read as target 1
    ({"estimated_costs": [float("nan")]}, r"estimated_costs must be costs >= 0"),
    ({"estimated_costs": [-1.0]}, r"estimated_costs must be costs >= 0"),
    ({"estimated_costs": [True]}, r"estimated_costs must be numbers, got booleans"),
    ({"target_indices": [True]}, r"target_indices must be numbers, got booleans"),
    ({"split_steps": "no"}, "split_steps must be True or False"),
    ({"arrival_tolerance": "0.1"}, "arrival_tolerance must be a finite number"),
    # a tolerance beyond the mesh size ended every flight at once, "arrived" at cost 0
    ({"arrival_tolerance": 1e3}, "arrival_tolerance must be at most 2 mesh sizes"),
    # a step longer than the flight reported a time past max_time; 1e300 overflowed
    ({"dt": 10.0, "max_time": 1.0}, r"dt \(10\) must not exceed max_time, 1$"),
    ({"dt": 1e300}, r"dt \(1e\+300\) must not exceed the default time limit \(max_time\)"),
])
def test_bad_arguments_name_the_argument(uniform_roadmap, kwargs, match):
    with pytest.raises(WindgraphError, match=match):
        simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], **kwargs)


def test_a_subnormal_step_flies_to_its_time_limit(uniform_roadmap):
    """dt = 5e-324 made the record stride inf, and round(inf) raised OverflowError."""
    (f,) = simulate(UNIFORM, uniform_roadmap, LINE[0], LINE[1], dt=5e-324,
                    max_time=1e-320).flights
    assert not f.arrived and f.reason == TIME_LIMIT


def test_targets_must_match_starts(uniform_roadmap):
    with pytest.raises(WindgraphError, match="targets"):
        simulate(UNIFORM, uniform_roadmap, [[1.0, 1.0], [2.0, 2.0]], LINE[1])


# --- the domain's edge ---------------------------------------------------------------------
#: A fuel drift along the edge of [-10, 10]^2 in a rotation (omega = 0.3, s = 1, r = 3):
#: the flown path bulges 0.0914 past the edge (measured, both engines, dt = 0.01); the
#: default domain tolerance is 0.5 s, the barrier tolerance 0.05 s.
EDGE_BULGE = 0.0914
EDGE_ATOL = 1e-3


@pytest.fixture(scope="module")
def edge_case():
    grid = Grid.from_bounds([[-10.0, 10.0], [-10.0, 10.0]], (21, 21))
    problem = Problem(grid, 3.0, RotationWind(0.3), BoxControl((5.0, 5.0)), FuelCost())
    start, target = np.array([[10.0, -8.0]]), np.array([[10.0, 8.0]])
    return problem, Roadmap.build(problem, grid.nearest_node(target)), start, target


@pytest.mark.parametrize("engine", ENGINES)
def test_a_route_along_the_edge_may_bulge_past_it(edge_case, engine):
    problem, roadmap, start, target = edge_case
    f = simulate(problem, roadmap, start, target, dt=1e-2, engine=engine).flights[0]
    assert f.arrived  # 0.09 past the edge: within the default 0.5 s
    assert f.domain_excursion == pytest.approx(EDGE_BULGE, abs=EDGE_ATOL)  # but reported
    assert f.barrier_depth == 0.0


@pytest.mark.parametrize("engine", ENGINES)
def test_straying_past_the_domain_tolerance_ends_the_flight(edge_case, engine):
    problem, roadmap, start, target = edge_case
    f = simulate(problem, roadmap, start, target, dt=1e-2, engine=engine,
                 domain_tolerance=0.05).flights[0]
    assert not f.arrived
    assert f.reason == REASONS[GuidanceStatus.OUTSIDE]
    assert 0.05 < f.max_intrusion <= 0.05 + 0.01  # ended on the first step past it


# --- the one loop against the vectorised engine it replaced ----------------------------
@pytest.mark.parametrize("case", CASES)
def test_one_loop_equals_the_vectorised_reference(case):
    """The plain-Python binding of the loop and the numpy engine windgraph had before
    (tests/reference_engine.py, every UAV advanced together) give the same flights, bit
    for bit: the same operations on the same numbers, once per UAV instead of per fleet."""
    from reference_engine import fly_vectorised

    problem, mode = CASES[case]
    roadmap = Roadmap.build(problem, GRID.nearest_node(TARGETS))
    max_time = MAX_TIME.get(case, 30.0)
    ref = fly_vectorised(problem, roadmap, STARTS, TARGETS, dt=1e-2, mode=mode,
                         max_time=max_time)
    one = simulate(problem, roadmap, STARTS, TARGETS, dt=1e-2, mode=mode, engine="numpy",
                   max_time=max_time)
    assert [int(f.stop) for f in one.flights] == ref["stop"].tolist()
    for name, attr in (("time", "time"), ("fuel", "fuel"), ("length", "path_length"),
                       ("deepest", "barrier_depth"), ("farthest", "domain_excursion")):
        np.testing.assert_array_equal([getattr(f, attr) for f in one.flights], ref[name],
                                      err_msg=name)
    np.testing.assert_array_equal([f.final_position for f in one.flights], ref["final"])


@pytest.mark.parametrize("engine", ENGINES)
def test_max_time_a_multiple_of_dt_is_not_overrun_by_rounding(engine):
    """1.11 / 0.01 is 111.00000000000001 in floating point: the ceiling of that ratio
    flew a 112th step, past the limit, and a UAV arriving at t = 1.115 was reported as
    arrived although max_time was 1.11."""
    problem = Problem(Grid.from_bounds([[0.0, 10.0], [0.0, 10.0]], (11, 11)), 1.5,
                      UniformWind((0.0, 0.0)), DiskControl(1.0), TimeCost())
    target = np.array([[1.115, 0.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(target))
    (f,) = simulate(problem, roadmap, [[0.0, 0.0]], target, dt=0.01, max_time=1.11,
                    engine=engine).flights
    assert not f.arrived and f.reason == TIME_LIMIT
    np.testing.assert_allclose(f.time, 1.11, rtol=1e-12)
    np.testing.assert_allclose(f.final_position, [1.11, 0.0], rtol=1e-12)
    (g,) = simulate(problem, roadmap, [[0.0, 0.0]], target, dt=0.01, max_time=1.12,
                    engine=engine).flights
    assert g.arrived
    np.testing.assert_allclose(g.time, 1.115, rtol=1e-9)

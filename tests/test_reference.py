"""Flight references: hand-solved legs, holds, engine parity, barrier corners, sampling."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import ENGINES

from windgraph import (
    DiskControl,
    FuelCost,
    Grid,
    HalfPlanes,
    Problem,
    Roadmap,
    TimeCost,
    UniformWind,
    WindgraphError,
)
from windgraph.model.edge_costs import solve_segments
from windgraph.online.reference import Reference
from windgraph.online.simulation import simulate
from windgraph.online.stops import StopReason

#: Arrival time of a flight along straight legs against the sum of the closed-form leg
#: times: each waypoint is passed up to one step early or late (the switch happens on
#: the step whose chord passes it), so a few steps in all.
LEG_STEPS = 3
#: The compiled and plain-Python bindings run the same operations: agreement (absolute).
PARITY = 1e-9

GRID = Grid.from_bounds([[0.0, 10.0], [0.0, 10.0]], (21, 21))  # s = 0.5
WIND = np.array([0.6, -0.3])
SPEED = 2.0
TIME = Problem(GRID, 1.2, UniformWind(tuple(WIND)), DiskControl(SPEED), TimeCost())
FUEL = Problem(GRID, 1.2, UniformWind(tuple(WIND)), DiskControl(SPEED), FuelCost())
ROUTE = np.array([[1.0, 1.0], [6.3, 2.1], [8.0, 8.5], [2.2, 7.7]])


def roadmap(problem, targets):
    return Roadmap.build(problem, problem.grid.nearest_node(np.asarray(targets)))


def leg_time(d: np.ndarray) -> float:
    """Time-optimal duration of a straight leg ``d`` in the uniform wind, disk control:
    the ground speed along ``e = d/|d|`` is ``w.e + sqrt(V^2 - |w|^2 + (w.e)^2)``."""
    length = float(np.hypot(*d))
    we = float(WIND @ d) / length
    return length / (we + np.sqrt(SPEED**2 - WIND @ WIND + we**2))


@pytest.mark.parametrize(("engine", "dt"), [
    pytest.param("numba", 1e-3, marks=pytest.mark.needs_numba), ("numpy", 1e-2)])
def test_arrival_time_is_the_sum_of_closed_form_leg_times(engine, dt):
    rm = roadmap(TIME, ROUTE[-1:])
    f = simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], dt=dt, engine=engine,
                 references=[Reference(ROUTE)]).flights[0]
    expected = sum(leg_time(b - a) for a, b in itertools.pairwise(ROUTE))
    assert f.arrived and f.stop is StopReason.ARRIVED
    assert abs(f.time - expected) <= LEG_STEPS * dt
    assert f.realised_cost == f.time


@pytest.mark.parametrize("problem", [TIME, FUEL], ids=["time", "fuel"])
def test_a_departure_hold_delays_arrival_by_its_length(problem):
    dt = 1e-3
    rm = roadmap(problem, ROUTE[-1:])
    runs = [simulate(problem, rm, ROUTE[:1], ROUTE[-1:], dt=dt,
                     references=[Reference.polyline(ROUTE, departure=delay)]).flights[0]
            for delay in (0.0, 5.0)]
    assert all(f.arrived for f in runs)
    assert abs(runs[1].time - runs[0].time - 5.0) <= dt
    # holding in a uniform wind costs |w| per time unit of fuel, and the route is the same
    np.testing.assert_allclose(runs[1].fuel - runs[0].fuel, 5.0 * np.hypot(*WIND), atol=2 * dt)
    np.testing.assert_allclose(runs[1].path_length, runs[0].path_length, rtol=1e-9)
    # the fleet samples at common times: the held UAV is at its start until it departs
    late = simulate(problem, rm, ROUTE[:1], ROUTE[-1:], dt=dt, record_interval=dt,
                    references=[Reference.polyline(ROUTE, departure=5.0)])
    at = late.sample([0.0, 2.5, 4.99])
    np.testing.assert_allclose(at[:, 0], np.repeat(ROUTE[:1], 3, axis=0), atol=1e-12)


def test_a_hold_at_an_intermediate_waypoint():
    dt = 1e-3
    rm = roadmap(TIME, ROUTE[-1:])
    free = simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], dt=dt, record_interval=dt,
                    references=[Reference(ROUTE)]).flights[0]
    t_b = leg_time(ROUTE[1] - ROUTE[0])  # reaches waypoint 1 then; may leave at 10
    hold = np.array([-np.inf, 10.0, -np.inf, -np.inf])
    held = simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], dt=dt, record_interval=dt,
                    references=[Reference(ROUTE, hold)]).flights[0]
    assert held.arrived
    assert abs(held.time - free.time - (10.0 - t_b)) <= 2 * LEG_STEPS * dt
    during = held.position_at(np.linspace(t_b + 2 * dt, 10.0 - dt, 7))
    np.testing.assert_allclose(during, np.repeat(ROUTE[1:2], 7, axis=0), atol=2 * dt * 3.0)
    assert np.ptp(during, axis=0).max() == 0.0  # u = -w: the hold does not move at all


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("problem", [TIME, FUEL], ids=["time", "fuel"])
def test_split_steps_fly_each_leg_exactly(problem, engine):
    """With ``split_steps`` a waypoint switch happens where the chord passes the waypoint,
    not at the step's end: in a uniform wind eq. 10 is exact on each straight leg, so the
    flight's time and cost are the closed-form legs' sums up to the arrival tolerance
    (a waypoint, or the target, counts as reached up to ``tol`` before it), whatever dt;
    without it, the switches cost several times that at this dt."""
    dt = 1e-2
    rm = roadmap(problem, ROUTE[-1:])
    d = np.diff(ROUTE, axis=0)
    legs = solve_segments(d, problem.wind(ROUTE[:-1]), problem.control, problem.cost)
    tol = 1e-3 * GRID.mesh_size  # simulate's default arrival tolerance
    slack = len(ROUTE) * tol / np.min(np.hypot(*d.T) / legs.duration)  # time units
    rate = 1.0 if problem is TIME else SPEED  # running cost per time unit, at most
    f = simulate(problem, rm, ROUTE[:1], ROUTE[-1:], dt=dt, engine=engine,
                 references=[Reference(ROUTE)], split_steps=True).flights[0]
    assert f.arrived
    assert abs(f.time - legs.duration.sum()) <= slack
    assert abs(f.realised_cost - legs.cost.sum()) <= rate * slack
    # without the split each switch is late by up to a step
    g = simulate(problem, rm, ROUTE[:1], ROUTE[-1:], dt=dt, engine=engine,
                 references=[Reference(ROUTE)]).flights[0]
    assert abs(g.time - legs.duration.sum()) <= LEG_STEPS * dt


@pytest.mark.needs_numba
@pytest.mark.parametrize("split_steps", [False, True], ids=["switch-at-step", "split"])
@pytest.mark.parametrize("problem", [TIME, FUEL], ids=["time", "fuel"])
def test_engines_agree_on_references(problem, split_steps):
    starts = np.array([ROUTE[0], [9.0, 1.0], [5.0, 5.0]])
    targets = np.array([ROUTE[-1], [1.0, 9.0], [9.5, 9.0]])
    refs = [Reference(ROUTE, [2.0, -np.inf, 3.5, -np.inf]), None,
            Reference.polyline([[5.0, 5.0], [9.5, 5.0], [9.5, 9.0]], departure=1.0)]
    rm = roadmap(problem, targets)
    a, b = (simulate(problem, rm, starts, targets, dt=1e-2, engine=engine, references=refs,
                     split_steps=split_steps)
            for engine in ("numpy", "numba"))
    for fa, fb in zip(a.flights, b.flights, strict=True):
        assert fa.stop == fb.stop and fa.arrived
        for name in ("time", "fuel", "path_length", "realised_cost"):
            assert abs(getattr(fa, name) - getattr(fb, name)) <= PARITY, name
        np.testing.assert_allclose(fa.trajectory.positions, fb.trajectory.positions,
                                   rtol=0, atol=PARITY)
    # the UAV without a reference flies exactly as in a fleet without references
    plain = simulate(problem, rm, starts, targets, dt=1e-2, engine="numba")
    assert plain.flights[1].time == b.flights[1].time
    assert plain.flights[1].fuel == b.flights[1].fuel


@pytest.mark.parametrize(("engine", "dt"), [
    pytest.param("numba", 1e-3, marks=pytest.mark.needs_numba), ("numpy", 1e-2)])
def test_a_reference_round_a_barrier_corner_stays_out(engine, dt):
    """Legs that touch the corners of a square barrier (an open set) stay outside it."""
    square = HalfPlanes.create([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]],
                               [3.0, -7.0, 3.0, -7.0])  # 3 < x1, x2 < 7
    problem = Problem(GRID, 1.2, UniformWind((0.6, -0.3)), DiskControl(SPEED), TimeCost(),
                      (square,))
    route = np.array([[1.0, 5.0], [3.0, 3.0], [7.0, 3.0], [9.0, 5.0]])  # under the square
    rm = roadmap(problem, route[-1:])
    f = simulate(problem, rm, route[:1], route[-1:], dt=dt, engine=engine,
                 references=[Reference(route)]).flights[0]
    assert f.arrived
    assert f.barrier_depth <= 1e-9
    expected = sum(leg_time(b - a) for a, b in itertools.pairwise(route))
    assert abs(f.time - expected) <= LEG_STEPS * dt


@pytest.mark.parametrize("engine", ENGINES)
def test_a_hold_the_wind_does_not_allow_is_reported(engine):
    strong = Problem(GRID, 1.2, UniformWind((2.5, 0.0)), DiskControl(SPEED), TimeCost())
    rm = roadmap(strong, [[9.0, 5.0]])
    f = simulate(strong, rm, [[1.0, 5.0]], [[9.0, 5.0]], dt=1e-2, engine=engine,
                 references=[Reference.polyline([[1.0, 5.0], [9.0, 5.0]], departure=1.0)]
                 ).flights[0]
    assert not f.arrived and f.stop is StopReason.HOLD_NOT_ADMISSIBLE
    assert f.time == 0.0 and "hold" in f.reason


def test_sample_shapes_and_ends():
    starts = np.array([[1.0, 1.0], [9.0, 9.0]])
    targets = np.array([[8.0, 2.0], [2.0, 8.0]])
    result = simulate(TIME, roadmap(TIME, targets), starts, targets, dt=1e-3)
    times = np.array([0.0, 1.0, 1e6])
    at = result.sample(times)
    assert at.shape == (3, 2, 2)
    np.testing.assert_array_equal(at[0], starts)
    np.testing.assert_allclose(at[-1], targets, atol=1e-3 * GRID.mesh_size)
    assert result.end_time == max(f.time for f in result.flights)


def test_bad_references_are_refused():
    rm = roadmap(TIME, ROUTE[-1:])
    with pytest.raises(WindgraphError, match="last waypoint"):
        simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], references=[Reference(ROUTE[:-1])])
    with pytest.raises(WindgraphError, match="one Reference"):
        simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], references=[])
    with pytest.raises(WindgraphError, match="hold_until"):
        Reference(ROUTE, [0.0, 1.0])
    with pytest.raises(WindgraphError, match="waypoints"):
        Reference(np.zeros((3, 3)))


def test_stop_reasons_are_one_enum_with_prose():
    from windgraph._compiled.pack import EndCode
    from windgraph.online.guidance import GuidanceStatus

    assert EndCode is StopReason
    for status in (GuidanceStatus.UNREACHABLE, GuidanceStatus.NO_CONTROL, GuidanceStatus.OUTSIDE):
        assert StopReason[status.name] == int(status)
    assert all(isinstance(r.prose, str) and r.prose for r in StopReason)
    assert [int(r) for r in StopReason] == list(range(len(StopReason)))


@pytest.mark.parametrize("engine", ENGINES)
def test_repeated_waypoints_and_holds_at_the_same_point(engine):
    """A route that holds twice at one point (waypoints A, A, B with two holds) and a
    duplicated waypoint without a hold: the UAV neither stalls nor moves while held."""
    dt = 1e-2
    a, b = ROUTE[0], ROUTE[1]
    rm = roadmap(TIME, [b])
    ref = Reference(np.array([a, a, a, b]), [1.0, 2.0, -np.inf, -np.inf])
    f = simulate(TIME, rm, [a], [b], dt=dt, engine=engine, references=[ref]).flights[0]
    assert f.arrived
    assert abs(f.time - (2.0 + leg_time(b - a))) <= LEG_STEPS * dt


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("problem", [TIME, FUEL], ids=["time", "fuel"])
def test_a_timed_reference_reaches_each_waypoint_on_time(problem, engine):
    """``arrive_at`` slower than eq. 10's pace: each waypoint is reached at its time, on
    the straight leg (the plan's motion); a time the control set cannot make (sooner than
    the top speed allows) is flown at eq. 10's pace instead."""
    dt = 1e-2
    fastest = np.cumsum([0.0, *(leg_time(b - a) for a, b in itertools.pairwise(ROUTE))])
    due = 2.0 * fastest  # every leg at half its fastest pace
    ref = Reference(ROUTE, None, np.concatenate([[-np.inf], due[1:]]))
    rm = roadmap(problem, ROUTE[-1:])
    f = simulate(problem, rm, ROUTE[:1], ROUTE[-1:], dt=dt, engine=engine, references=[ref],
                 record_interval=dt).flights[0]
    assert f.arrived and abs(f.time - due[-1]) <= LEG_STEPS * dt
    for k in range(1, len(ROUTE) - 1):  # at each waypoint at its time
        np.testing.assert_allclose(f.position_at([due[k]])[0], ROUTE[k], atol=0.02)
    # between waypoints it keeps to the straight leg at the leg's pace
    mid = 0.5 * (due[1] + due[2])
    np.testing.assert_allclose(f.position_at([mid])[0], 0.5 * (ROUTE[1] + ROUTE[2]), atol=0.02)
    # too soon: flown as fast as eq. 10 flies it, the reference's time missed
    rushed = Reference(ROUTE, None, np.concatenate([[-np.inf], 0.5 * fastest[1:]]))
    g = simulate(TIME, roadmap(TIME, ROUTE[-1:]), ROUTE[:1], ROUTE[-1:], dt=dt, engine=engine,
                 references=[rushed]).flights[0]
    assert g.arrived and abs(g.time - fastest[-1]) <= LEG_STEPS * dt
    with pytest.raises(WindgraphError, match=r"arrive_at must have shape \(4,\)"):
        Reference(ROUTE, None, [1.0, 2.0])


def test_timed_reference_times_are_checked_and_round_trip():
    """``to_dict()`` writes a missing time as None, which Reference refused; strings raised
    raw numpy errors and booleans were taken as times."""
    ref = Reference(ROUTE, [0.5, None, None, None], [None, 3.0, 6.0, 9.0])
    assert Reference(**ref.to_dict()).to_dict() == ref.to_dict()
    assert ref.hold_until[1] == -np.inf and ref.arrive_at[0] == -np.inf
    for bad, match in (("soon", "arrive_at must be numbers"),
                       ([True, False, True, False], "arrive_at must be numbers, got booleans"),
                       ([1.0, np.inf, 2.0, 3.0], "arrive_at must be finite")):
        with pytest.raises(WindgraphError, match=match):
            Reference(ROUTE, None, bad)


def test_the_default_time_limit_covers_the_last_planned_arrival():
    """A timed reference due at 300 was cut at the default limit (100 + holds)."""
    rm = roadmap(TIME, ROUTE[-1:])
    due = np.array([-np.inf, 100.0, 200.0, 300.0])
    f = simulate(TIME, rm, ROUTE[:1], ROUTE[-1:], dt=0.05, references=[
        Reference(ROUTE, None, due)]).flights[0]
    assert f.arrived and abs(f.time - 300.0) <= 0.2

"""Certified lower bounds (windgraph.refine.bounds): hand-solved values, the inequality on
flights the bound must never exceed, and what the refinement does with them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from windgraph import (
    BoxControl,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    Problem,
    RotationWind,
    TimeCost,
    UniformWind,
)
from windgraph.model.barriers import Circle, HalfPlanes, Polygon
from windgraph.model.wind import RigidMotion
from windgraph.offline.roadmap import Roadmap
from windgraph.refine import RefineStatus, api, bounds, refine_path
from windgraph.refine.bounds import lower_bound, reaches_bound, rotation_center, route_bound
from windgraph.refine.chain import chain_cost

GRID = Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21))


def _problem(wind, control, cost) -> Problem:
    return Problem(GRID, 15.0, wind, control, cost)


def _bound(problem, start, target) -> float:
    return lower_bound(problem, np.asarray(start, dtype=float), np.asarray(target, dtype=float))


def test_uniform_wind_bounds_by_hand():
    # wind 1 along x, airspeed 2: 3 downwind takes 3 / (2 + 1) = 1, upwind 3 / (2 - 1) = 3
    time = _problem(UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    assert _bound(time, [0, 0], [3, 0]) == pytest.approx(1.0)
    assert _bound(time, [0, 0], [-3, 0]) == pytest.approx(3.0)
    assert _bound(time, [1, 2], [1, 2]) == 0.0
    # fuel: downwind is a free drift; 3 across needs dt >= sqrt(3) (|(-dt, 3)| <= 2 dt),
    # and |d - w dt| is least there: sqrt(3 + 9)
    fuel = _problem(UniformWind((1.0, 0.0)), DiskControl(2.0), FuelCost())
    assert _bound(fuel, [0, 0], [3, 0]) == pytest.approx(0.0, abs=1e-12)
    assert _bound(fuel, [0, 0], [0, 3]) == pytest.approx(math.sqrt(12.0))
    # a wind of 3 against an airspeed of 2: upwind is unreachable, by any path
    strong = _problem(UniformWind((3.0, 0.0)), DiskControl(2.0), FuelCost())
    assert _bound(strong, [0, 0], [-3, 0]) == math.inf


def test_rotation_fuel_bounds_by_hand():
    fuel = _problem(RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost())
    assert _bound(fuel, [100, 0], [-80, 20]) == pytest.approx(100 - math.hypot(80, 20))
    assert _bound(fuel, [60, 0], [0, 30]) == pytest.approx(30.0)
    assert _bound(fuel, [0, 30], [60, 0]) == pytest.approx(30.0)


@dataclass(frozen=True)
class _Spin:
    """``omega (x2, -x1) + drift``, ``omega`` of either sign: a rotation about
    ``(drift_2, -drift_1) / omega``."""

    omega: float
    drift: tuple[float, float]

    def __call__(self, points):
        p = np.asarray(points, dtype=float)
        return self.omega * np.stack([p[..., 1], -p[..., 0]], axis=-1) + self.drift

    def rigid_motion(self) -> RigidMotion:
        return RigidMotion(self.omega, np.asarray(self.drift))


def test_a_rotation_with_a_drift_turns_about_where_the_wind_vanishes():
    wind = _Spin(0.08, (0.8, -1.6))
    center = rotation_center(0.08, np.asarray(wind.drift))
    np.testing.assert_allclose(center, [-20.0, -10.0])
    np.testing.assert_allclose(wind(center), [0.0, 0.0], atol=1e-15)
    problem = _problem(wind, DiskControl(5.0), FuelCost())
    assert _bound(problem, [-20, 30], [10, -10]) == pytest.approx(abs(30.0 - 40.0))


def test_no_bound_where_none_is_known():
    # a formula wind (even the rotation written as one) is not a rigid motion it knows of;
    # time in the rotation has its bound only through a root search, not used here
    formula = _problem(ExpressionWind("0.08*x2", "-0.08*x1"), DiskControl(5.0), FuelCost())
    assert _bound(formula, [0, 0], [50, 10]) == 0.0
    time = _problem(RotationWind(0.08), DiskControl(5.0), TimeCost())
    assert _bound(time, [0, 0], [50, 10]) == 0.0


def test_reaches_bound_only_a_positive_finite_bound():
    assert reaches_bound(10.001, 10.0, 2e-4) and reaches_bound(10.0, 10.0, 0.0)
    assert not reaches_bound(10.003, 10.0, 2e-4)
    assert not reaches_bound(0.0, 0.0, 2e-4)
    assert not reaches_bound(math.inf, math.inf, 2e-4)


@settings(max_examples=40, deadline=None)
@given(wind=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
       points=st.lists(st.tuples(st.floats(-90, 90), st.floats(-90, 90)), min_size=2,
                       max_size=6),
       fuel=st.booleans(), disk=st.booleans())
def test_no_polyline_in_a_uniform_wind_costs_less_than_the_bound(wind, points, fuel, disk):
    # a uniform wind prices every leg exactly: Jensen's inequality on the convex,
    # positively homogeneous eq. 10 cost, with equality for the straight leg
    control = DiskControl(5.0) if disk else BoxControl((4.0, 3.0))
    problem = _problem(UniformWind(wind), control, FuelCost() if fuel else TimeCost())
    path = np.asarray(points)
    bound = lower_bound(problem, path[0], path[-1])
    cost = chain_cost(path, problem.wind, problem.control, problem.cost)
    assert bound <= cost * (1 + 1e-12) + 1e-12
    straight = chain_cost(path[[0, -1]], problem.wind, problem.control, problem.cost)
    assert bound == pytest.approx(straight, rel=1e-12, abs=1e-12)


@settings(max_examples=40, deadline=None)
@given(points=st.lists(st.tuples(st.floats(-90, 90), st.floats(-90, 90)), min_size=2,
                       max_size=12),
       disk=st.booleans())
def test_no_chain_in_a_rotation_costs_less_than_the_bound(points, disk):
    # eq. 10 with the midpoint wind, leg by leg (the module's docstring): the chains the
    # refinement optimises obey the bound, not only the flights
    control = DiskControl(12.0) if disk else BoxControl((10.0, 10.0))
    problem = _problem(_Spin(0.08, (0.4, -0.8)), control, FuelCost())
    path = np.asarray(points)
    bound = lower_bound(problem, path[0], path[-1])
    cost = chain_cost(path, problem.wind, problem.control, problem.cost)
    assert bound <= cost * (1 + 1e-12) + 1e-12


@settings(max_examples=25, deadline=None)
@given(start=st.tuples(st.floats(-80, 80), st.floats(-80, 80)),
       controls=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 5)),
                         min_size=1, max_size=5),
       disk=st.booleans())
def test_no_flight_in_a_rotation_beats_the_bound(start, controls, disk):
    # any piecewise-constant control flown in the rotation (solve_ivp): the fuel spent is
    # at least the bound between where it starts and where it ends
    wind = _Spin(0.08, (0.4, 0.0))
    speed = 6.0
    control = DiskControl(speed) if disk else BoxControl((speed / 2**0.5,) * 2)
    p = np.asarray(start, dtype=float)
    fuel = 0.0
    for a, b, dt in controls:
        u = np.array([a, b]) * (speed / max(math.hypot(a, b), 1.0) if disk
                                else speed / 2**0.5)
        flight = solve_ivp(lambda _t, y, u=u: wind(y) + u, (0.0, dt), p, rtol=1e-11,
                           atol=1e-11)
        p = flight.y[:, -1]
        fuel += math.hypot(*u) * dt
    assert 0 <= _bound(_problem(wind, control, FuelCost()), start, p) <= fuel + 1e-8


@pytest.mark.needs_casadi
def test_the_seeds_stop_at_the_bound(monkeypatch):
    # fuel in the rotation, no barrier: the graph path's seed reaches | |T| - |I| | at the
    # first level, and the drift seeds are then not solved; their results would not be
    # better (the refinement without the bound ends within rtol of it)
    problem = _problem(RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost())
    start, target = np.array([60.0, 0.0]), np.array([-60.0, 20.0])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(target[None]))
    solves = []
    optimise = api.optimise_chain

    def counted(*args, **kwargs):
        solves.append(args[2])
        return optimise(*args, **kwargs)

    monkeypatch.setattr(api, "optimise_chain", counted)
    bounded = refine_path(problem, roadmap, start, target)
    with_bound = len(solves)
    solves.clear()
    monkeypatch.setattr(api, "lower_bound", lambda *_: 0.0)
    monkeypatch.setattr(api, "route_bound", lambda *_: 0.0)
    unbounded = refine_path(problem, roadmap, start, target)
    bound = abs(math.hypot(*target) - math.hypot(*start))
    assert bounded.lower_bound == pytest.approx(bound) and unbounded.lower_bound == 0.0
    assert bounded.status is unbounded.status is RefineStatus.REFINED
    assert with_bound < len(solves)
    assert bounded.cost == pytest.approx(bound, rel=2e-4)
    assert bounded.cost <= unbounded.cost * (1 + 2e-4)


WEDGE = HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [60.0, 60.0])  # the paper's, apex (0, 60)


def _route(problem, start, target) -> float:
    return route_bound(problem, np.asarray(start, dtype=float), np.asarray(target, dtype=float))


def test_the_route_bound_dives_beneath_the_wedge_by_hand():
    # the paper's fuel fleet, UAV 2 -> target 3: with the wind (clockwise) round under the
    # apex, (80 - 60) + (|(70, 20)| - 60); against it dearer (35.1); the free plane's
    # bound is | |(70, 20)| - 80 | = 7.2, the optimum 40.55 (bench/refine.py)
    problem = Problem(GRID, 15.0, RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost(),
                      (WEDGE,))
    beneath = 20.0 + math.hypot(70, 20) - 60.0
    # (less the slack by which the barriers shrink, at the wedge's sharp apex 1.6e-5)
    assert beneath * (1 - 1e-5) <= _route(problem, [80, 0], [70, 20]) <= beneath
    assert _bound(problem, [80, 0], [70, 20]) == pytest.approx(80 - math.hypot(70, 20))
    # a pair the wind carries round without passing the wedge keeps the free bound
    assert _route(problem, [60, 0], [-60, 20]) == pytest.approx(math.hypot(60, 20) - 60)
    # without a barrier the way with the wind is free: the free plane's bound
    free = _problem(RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost())
    assert _route(free, [80, 0], [70, 20]) == pytest.approx(80 - math.hypot(70, 20))
    # time, and other winds, get the free plane's bound
    time = Problem(GRID, 15.0, RotationWind(0.08), BoxControl((10.0, 10.0)), TimeCost(),
                   (WEDGE,))
    assert _route(time, [80, 0], [70, 20]) == 0.0


def test_the_route_bound_against_the_wind_by_hand():
    # a wall from the centre down to the edge, x in (-2, 2), y < 2: the clockwise wind
    # cannot carry the UAV round, nor can it pass the centre; anticlockwise by D at radii
    # down to rho costs at least || (2 (R - rho), rho D U / (U - omega rho)) || (the module)
    from scipy.optimize import minimize_scalar

    wall = HalfPlanes.create([[1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]], [-2.0, -2.0, -2.0])
    problem = Problem(GRID, 15.0, RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost(),
                      (wall,))
    radius, turn, speed = math.hypot(50, 10), math.atan2(50, 10) - math.atan2(10, 50), 200**0.5

    def against(rho):
        return math.hypot(2 * (radius - rho), rho * turn * speed / (speed - 0.08 * rho))

    least = minimize_scalar(against, bounds=(0, radius), method="bounded",
                            options={"xatol": 1e-12}).fun
    bound = _route(problem, [50, 10], [10, 50])
    assert least * (1 - 1e-2) <= bound <= least  # the partition of rho, taken at its worst
    assert _bound(problem, [50, 10], [10, 50]) == pytest.approx(0.0, abs=1e-12)
    # the other way round is with the wind: free (the same wall, the wind anticlockwise)
    backwards = Problem(GRID, 15.0, RotationWind(-0.08), BoxControl((10.0, 10.0)),
                        FuelCost(), (wall,))
    assert _route(backwards, [50, 10], [10, 50]) == pytest.approx(0.0, abs=1e-6)
    assert _route(backwards, [10, 50], [50, 10]) == pytest.approx(bound, rel=1e-12)


def test_the_route_bound_of_a_pair_no_path_joins_is_inf():
    # a strip through the centre along the x axis, across the whole domain: from above it
    # to below it, every way round crosses a blocked ray and the centre is inside it
    strip = HalfPlanes.create([[0.0, 1.0], [0.0, -1.0]], [-2.0, -2.0])
    problem = Problem(GRID, 15.0, RotationWind(0.08), DiskControl(12.0), FuelCost(), (strip,))
    assert _route(problem, [0, 50], [0, -50]) == math.inf
    assert _route(problem, [0, 50], [30, 60]) < math.inf


def test_barriers_sharing_an_edge_leave_it_free():
    # two open rectangles side by side: their shared edge x = 50 is in neither, and a UAV
    # flies up it with u = (0.08 x2, 0) (ground speed 4) for int 0.08 |x2| dx2 / 4 = 2;
    # the union's interior would block it (an adversarial review: a bound of 96.5)
    left = Polygon.create([(-10, -5), (50, -5), (50, 5), (-10, 5)])
    right = Polygon.create([(50, -5), (100, -5), (100, 5), (50, 5)])
    problem = Problem(GRID, 15.0, RotationWind(-0.08), BoxControl((10.0, 10.0)), FuelCost(),
                      (left, right))
    assert 0.0 <= _route(problem, [50, -10], [50, 10]) <= 2.0


def test_many_vertices_get_the_free_plane_bound():
    # cutting the rays through a star of more than ROUTE_MAX_VERTICES vertices would take
    # seconds: the route bound is then the free plane's (still a bound)
    k = bounds.ROUTE_MAX_VERTICES + 2
    angle = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    radius = 20.0 + 10.0 * (np.arange(k) % 2)
    star = Polygon.create(np.stack([radius * np.cos(angle), 40 + radius * np.sin(angle)], 1))
    problem = Problem(GRID, 15.0, RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost(),
                      (star,))
    assert _route(problem, [80, 0], [70, 20]) == _bound(problem, [80, 0], [70, 20])
    assert bounds._ray_fan(problem) is None


def _hugging(kind: str, samples, angle: float, where) -> tuple:
    """A barrier that the sampled flight (N, 2) just misses: a circle about ``where``, a
    half-plane facing ``angle``, or a wedge of two."""
    n1 = np.array([math.cos(angle), math.sin(angle)])
    if kind == "circle":
        distance = float(np.min(np.hypot(*(samples - where).T)))
        return (Circle(tuple(where), 0.98 * distance),) if distance > 1.0 else ()
    if kind == "halfplane":
        return (HalfPlanes.create([n1], [float(np.max(samples @ n1)) + 0.1]),)
    n2 = np.array([math.cos(angle + 2.0), math.sin(angle + 2.0)])
    b1 = float(np.median(samples @ n1))
    beyond = samples[samples @ n1 > b1]
    b2 = float(np.max((beyond if len(beyond) else samples) @ n2)) + 0.1
    return (HalfPlanes.create([n1, n2], [b1, b2]),)


@settings(max_examples=60, deadline=None)
@given(start=st.tuples(st.floats(-80, 80), st.floats(-80, 80)),
       controls=st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 4)),
                         min_size=1, max_size=5),
       omega=st.sampled_from([0.08, -0.08, 0.03]), disk=st.booleans(),
       kind=st.sampled_from(["circle", "halfplane", "wedge"]),
       angle=st.floats(0, 2 * math.pi), where=st.tuples(st.floats(-90, 90), st.floats(-90, 90)))
def test_no_flight_round_the_barriers_beats_the_route_bound(start, controls, omega, disk,
                                                            kind, angle, where):
    # piecewise-constant controls flown in the rotation (solve_ivp), and a barrier that
    # just misses the flight: the fuel spent is at least the route bound (the centre
    # (0, -5) or (0, -13.3), the barrier anywhere, also across the way with the wind)
    wind = _Spin(omega, (0.4, 0.0))
    speed = 6.0
    control = DiskControl(speed) if disk else BoxControl((speed / 2**0.5,) * 2)
    p = np.asarray(start, dtype=float)
    fuel, samples = 0.0, [p[None]]
    for a, b, dt in controls:
        u = np.array([a, b]) * (speed / max(math.hypot(a, b), 1.0) if disk
                                else speed / 2**0.5)
        flight = solve_ivp(lambda _t, y, u=u: wind(y) + u, (0.0, dt), p, rtol=1e-11,
                           atol=1e-11, t_eval=np.linspace(0.0, dt, 400))
        samples.append(flight.y.T)
        p = flight.y[:, -1]
        fuel += math.hypot(*u) * dt
    path = np.concatenate(samples)
    grid = Grid.from_bounds([[-150, 150], [-150, 150]], (11, 11))
    if np.max(np.abs(path)) >= 150:  # left the domain: no route bound holds
        return
    barriers = _hugging(kind, path, angle, np.asarray(where, dtype=float))
    problem = Problem(grid, 45.0, wind, control, FuelCost(), barriers)
    assert not np.any(problem.blocked(path))
    bound = _route(problem, start, p)
    assert _bound(problem, start, p) <= bound + 1e-12
    assert bound <= fuel * (1 + 1e-9) + 1e-8

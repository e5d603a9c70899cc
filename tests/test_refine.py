"""Refinement (windgraph.refine): the elastic chain against closed forms and oracles.

Tolerances: the issue's 0.1 % for every comparison with a true optimum; gradients to
1e-6 relative; clearance to the dense check of :func:`windgraph.optimal.path_violation`.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
import shapely
from conftest import EXAMPLES
from hypothesis import given, settings
from hypothesis import strategies as st

from windgraph import (
    BoxControl,
    CallableWind,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    HalfPlanes,
    Polygon,
    Problem,
    RotationWind,
    TimeCost,
    UniformWind,
)
from windgraph.errors import WindgraphError
from windgraph.model.barriers import any_segment_hits
from windgraph.model.edge_costs import edge_costs
from windgraph.model.gridded import GridWind
from windgraph.model.wind import defined_on
from windgraph.offline.roadmap import Roadmap
from windgraph.optimal import FEASIBILITY_RTOL, path_violation, time_optimal_rotating
from windgraph.optimal.visibility import circle_bracket, visibility_optimum
from windgraph.refine import (
    RefinedPath,
    RefineOptions,
    RefineReason,
    RefineStatus,
    SeedKind,
    api,
    refine_pairs,
    refine_path,
    solver,
)
from windgraph.refine.chain import chain_cost, chain_objective, wind_jacobian
from windgraph.refine.constraints import convex_pieces, outside_pieces, passing_legs
from windgraph.refine.nlp import ChainNLP, DiskRows, SideRows

OPTIMUM_RTOL = 1e-3  # the issue's 0.1 %
GRADIENT_RTOL = 1e-6
#: The refinement backends, CasADi (the "refine" extra) skipped cleanly without it.
METHODS = ["chain", pytest.param("casadi", marks=pytest.mark.needs_casadi)]


def _roadmap(problem: Problem, target) -> Roadmap:
    return Roadmap.build(problem, problem.grid.nearest_node(np.asarray([target])))


def _clear(problem: Problem, path: RefinedPath) -> bool:
    extent = float(np.max(np.diff(problem.grid.bounds, axis=1)))
    return path_violation(path.positions, problem.grid.bounds,
                          problem.barriers) <= FEASIBILITY_RTOL * extent


# --- the uniform-wind oracle: a U-shaped polygon and a circle ------------------------------
U_SHAPE = [[-20, -25], [10, -25], [10, 15], [0, 15], [0, -15], [-20, -15]]  # non-convex
CIRCLE = Circle((25.0, 5.0), 9.0)
START, TARGET = np.array([-40.0, -35.0]), np.array([42.0, 22.0])


def _oracle_problem(cost, spacing: float = 5.0) -> Problem:
    grid = Grid.from_spacing([[-50, 50], [-50, 50]], spacing)
    return Problem(grid, 2.9 * spacing, UniformWind((3.0, -1.5)), DiskControl(8.0), cost,
                   (Polygon.create(U_SHAPE), CIRCLE))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("cost", [TimeCost(), FuelCost()], ids=["time", "fuel"])
def test_uniform_wind_matches_the_visibility_graph(cost, method):
    problem = _oracle_problem(cost)
    inner, outer = circle_bracket(CIRCLE)
    polygon = problem.barriers[0]
    low = visibility_optimum(dataclasses.replace(problem, barriers=(polygon, inner)),
                             START, TARGET).cost
    high = visibility_optimum(dataclasses.replace(problem, barriers=(polygon, outer)),
                              START, TARGET).cost
    refined = refine_path(problem, _roadmap(problem, TARGET), START, TARGET,
                          options=RefineOptions(method=method))
    assert refined.status is RefineStatus.REFINED
    assert low * (1 - OPTIMUM_RTOL) <= refined.cost <= high * (1 + OPTIMUM_RTOL)
    assert refined.cost <= refined.seed_cost
    assert _clear(problem, refined)
    # the record is consistent: ends exact, times from 0, one control per leg
    np.testing.assert_array_equal(refined.positions[0], START)
    np.testing.assert_array_equal(refined.positions[-1], TARGET)
    assert refined.times[0] == 0 and np.all(np.diff(refined.times) >= 0)
    assert refined.controls.shape == (len(refined.positions) - 1, 2)
    assert np.all(problem.control.contains(refined.controls))


@pytest.mark.parametrize("method", METHODS)
def test_fuel_where_the_control_set_binds_matches_the_visibility_graph(method):
    # the flight from the start round the polygon's corner needs the box's full 7 across:
    # its legs are neither drifts nor of free duration, where the IPOPT NLP's first
    # (|a| + |c|) costing overstates ||v|| (it ended 0.59 % above the optimum)
    grid = Grid.from_spacing([[-50, 50], [-50, 50]], 10.0)
    polygon = Polygon.create([[12.4, -11.3], [11.9, -7.3], [7.7, -12.8], [0.5, -8.2],
                              [2.2, -20.1], [-5.8, -21.6], [19.5, -22.6]])
    problem = Problem(grid, 25.0, UniformWind((2.2, 1.0)), BoxControl((8.0, 7.0)),
                      FuelCost(), (polygon,))
    start, target = np.array([20.4, -29.6]), np.array([11.5, -2.9])
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method=method))
    optimum = visibility_optimum(problem, start, target).cost
    assert refined.status is RefineStatus.REFINED
    assert optimum <= refined.cost <= optimum * (1 + 1e-5)
    assert np.max(np.abs(refined.controls[:, 1])) == pytest.approx(7.0)  # the box binds
    assert _clear(problem, refined)


@pytest.mark.needs_casadi
def test_fuel_legs_between_drifts_and_the_box_are_costed_exactly_too():
    # in this formula wind the optimum rides the box on legs that |a| + |c| priced
    # right at the first solve's chain (a = 0 there) and wrong nearer the optimum: the
    # exact costing of only the first solve's wrong legs stopped 0.36 % above the SLSQP
    # refinement (whose smoothed objective is the norm everywhere)
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (41, 41))
    problem = Problem(grid, 7.5, ExpressionWind("0.061*x2 + 2*sin(x1/30)", "-0.061*x1"),
                      BoxControl((10.0, 10.0)), FuelCost())
    start, target = np.array([-69.5, -18.4]), np.array([-56.3, -45.2])
    roadmap = _roadmap(problem, target)
    ipopt, slsqp = (refine_path(problem, roadmap, start, target,
                                options=RefineOptions(method=method))
                    for method in ("casadi", "chain"))
    assert ipopt.status is RefineStatus.REFINED and slsqp.status is RefineStatus.REFINED
    assert ipopt.cost <= slsqp.cost * (1 + 1e-4)


@pytest.mark.parametrize("method", METHODS)
def test_the_other_side_of_a_barrier_when_the_graph_goes_the_wrong_way(method):
    # a narrow box flown across the stencil's few headings: the lattice prices the route
    # below the polygon dearer than the one above, and the chain keeps its seed's side
    # (it ended 23 % above the optimum); the visibility graph's seed goes below
    grid = Grid.from_bounds([[-50, 50], [-50, 50]], (26, 26))
    barriers = (Polygon.create([[1.0, 30.7], [-1.6, 21.7], [0.1, 22.5], [0.5, 24.1]]),
                Polygon.create([[16.6, 13.2], [12.7, 16.8], [4.5, 10.1], [2.9, 7.9],
                                [-4.7, 10.7], [2.8, 0.3], [12.2, -5.0]]))
    problem = Problem(grid, 10.0, UniformWind((4.4, -1.9)), BoxControl((8.0, 3.0)),
                      TimeCost(), barriers)
    start, target = np.array([-37.2, 16.9]), np.array([31.8, -2.7])
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method=method))
    optimum = visibility_optimum(problem, start, target)
    assert refined.status is RefineStatus.REFINED and refined.seed is SeedKind.VISIBILITY
    assert refined.graph_cost > 1.2 * optimum.cost
    assert optimum.cost <= refined.cost <= optimum.cost * (1 + 1e-4)
    assert np.all(refined.positions[:, 1] < 17.0)  # below the polygon, as the optimum
    assert _clear(problem, refined)


@pytest.mark.parametrize("method", METHODS)
def test_a_pair_the_roadmap_cannot_join_is_refined_from_the_visibility_graph(method):
    # the wind (8.44) outruns the UAV (8): its headings form a cone of +-71 degrees about
    # the wind's, and the coarse stencil has none north of 90 degrees inside it, so the
    # roadmap joins nothing northwards; the straight flight there is possible
    grid = Grid.from_bounds([[-50, 50], [-50, 50]], (11, 11))
    barrier = Polygon.create([[-35.0, 16.9], [-24.3, 12.0], [-18.5, -0.3], [-17.0, 6.7],
                              [-15.5, 12.3]])
    problem = Problem(grid, 15.0, UniformWind((-4.7, 7.0)), DiskControl(8.0), FuelCost(),
                      (barrier,))
    start, target = np.array([-28.6, -44.2]), np.array([-15.1, -3.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method=method))
    optimum = visibility_optimum(problem, start, target).cost
    assert math.isinf(refined.graph_cost) and refined.seed is SeedKind.VISIBILITY
    assert refined.status in (RefineStatus.REFINED, RefineStatus.FALLBACK)
    assert refined.flyable and refined.cost == pytest.approx(optimum, rel=1e-9)
    assert _clear(problem, refined)


def test_in_still_air_the_chain_tightens_round_a_circle():
    # no wind and no Jacobian: no streamline to bow round (the curvature was taken as
    # infinite, every leg's row inflated to the cap: 0.29 % above the optimum)
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (51, 51))
    circle = Circle((50.0, 50.0), 20.0)
    problem = Problem(grid, 5.0, UniformWind((0.0, 0.0)), DiskControl(5.0), TimeCost(),
                      (circle,))
    start, target = np.array([10.0, 50.0]), np.array([90.0, 50.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    low, high = (visibility_optimum(dataclasses.replace(problem, barriers=(polygon,)),
                                    start, target).cost for polygon in circle_bracket(circle))
    assert refined.status is RefineStatus.REFINED
    assert low <= refined.cost <= high * (1 + 2e-4)


def test_the_visibility_graph_bends_at_the_corners_of_holes():
    # a frame with an L-shaped hole: the path inside the hole bends at the hole's corner
    frame = Polygon.create([[10, 10], [90, 10], [90, 90], [10, 90]],
                           ([[20, 20], [80, 20], [80, 80], [60, 80], [60, 40], [20, 40]],))
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (51, 51))
    problem = Problem(grid, 5.0, UniformWind((6.0, 5.0)), DiskControl(5.0), TimeCost(),
                      (frame,))
    start, target = np.array([25.0, 30.0]), np.array([70.0, 75.0])
    optimum = visibility_optimum(problem, start, target)
    np.testing.assert_array_equal(optimum.positions, [start, [60.0, 40.0], target])
    legs = np.diff(optimum.positions, axis=0)
    assert optimum.cost == pytest.approx(float(np.sum(edge_costs(
        legs, np.broadcast_to([6.0, 5.0], legs.shape), problem.control, problem.cost))))
    # the lattice cannot head inside the wind's cone here; the refinement flies it
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.cost == pytest.approx(optimum.cost, rel=1e-4) and _clear(problem, refined)
    assert visibility_optimum(problem, start, start).cost == 0.0


def test_an_end_on_a_barriers_side_leaves_it_when_the_roadmap_cannot_join_the_pair():
    square = Polygon.create([[40, 40], [60, 40], [60, 60], [40, 60]])
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((8.0, 0.0)), DiskControl(5.0), TimeCost(),
                      (square,))
    for start, target in (([60.0, 50.0], [90.0, 70.0]), ([10.0, 20.0], [40.0, 40.0])):
        refined = refine_path(problem, _roadmap(problem, target), start, target)
        assert math.isinf(refined.graph_cost)
        assert refined.cost == pytest.approx(
            visibility_optimum(problem, start, target).cost, rel=1e-6)


def test_half_planes_that_bound_no_open_set_are_no_barrier():
    # {x2 > 50} and {x2 < 50}: empty (their clipped shape is a line, which broke the
    # refinement's convex pieces with an AttributeError)
    empty = HalfPlanes.create([[0.0, 1.0], [0.0, -1.0]], [50.0, -50.0])
    assert empty.as_polygon(np.array([[0.0, 100.0], [0.0, 100.0]])).is_empty
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (21, 21))
    problem = Problem(grid, 7.5, UniformWind((1.0, 0.0)), DiskControl(5.0), TimeCost(),
                      (empty,))
    start, target = np.array([10.0, 10.0]), np.array([90.0, 90.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    straight = chain_cost(np.stack([start, target]), problem.wind, problem.control,
                          problem.cost)
    assert refined.cost == pytest.approx(straight, rel=1e-6)


def test_a_densified_polygon_is_refined_as_its_outline():
    # a GeoJSON zone's edges come densified (here 1,600 vertices on a square's sides):
    # one convex piece, not 1,600 triangles (whose NLP took minutes to build), and the
    # optimum of the square
    square = [[30, 30], [70, 30], [70, 70], [30, 70]]
    dense = np.asarray(shapely.segmentize(shapely.Polygon(square), 0.1).exterior.coords)[:-1]
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (51, 51))
    problem = Problem(grid, 5.0, UniformWind((2.0, 1.0)), DiskControl(5.0), TimeCost(),
                      (Polygon.create(dense),))
    assert len(dense) == 1600 and len(convex_pieces(problem)) == 1
    start, target = np.array([10.0, 45.0]), np.array([90.0, 57.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    optimum = visibility_optimum(dataclasses.replace(
        problem, barriers=(Polygon.create(square),)), start, target).cost
    assert optimum <= refined.cost <= optimum * (1 + 1e-5) and _clear(problem, refined)


def test_visibility_oracle_is_the_straight_line_without_barriers():
    problem = dataclasses.replace(_oracle_problem(TimeCost()), barriers=())
    path = visibility_optimum(problem, START, TARGET)
    assert len(path.positions) == 2
    direct = chain_cost(np.stack([START, TARGET]), problem.wind, problem.control,
                        problem.cost)
    assert path.cost == pytest.approx(direct, rel=1e-12)


# --- closed forms in the rotating wind -----------------------------------------------------
def _rotation_problem(wind, cost=None, control=None, nodes=21, barriers=()) -> Problem:
    cost = TimeCost() if cost is None else cost
    control = BoxControl((10.0, 10.0)) if control is None else control
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (nodes, nodes))
    return Problem(grid, 1.5 * 200 / (nodes - 1), wind, control, cost, barriers)


ROT = RotationWind(0.08)
ROT_AS_EXPRESSION = ExpressionWind("0.08*x2", "-0.08*x1")
ROT_AS_CALLABLE = CallableWind(lambda p: 0.08 * np.stack([p[..., 1], -p[..., 0]], axis=-1),
                               name="rotation")


@pytest.mark.parametrize("wind", [ROT, ROT_AS_EXPRESSION, ROT_AS_CALLABLE],
                         ids=["rotation", "expression", "callable"])
@pytest.mark.parametrize("control", [BoxControl((10.0, 10.0)), DiskControl(12.0)],
                         ids=["box", "disk"])
def test_time_in_the_rotating_wind_matches_the_closed_form(wind, control):
    problem = _rotation_problem(wind, control=control)
    start, target = np.array([-100.0, -10.0]), np.array([50.0, -80.0])
    best = time_optimal_rotating(start, target, 0.08, control).cost
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.status is RefineStatus.REFINED
    assert refined.cost == pytest.approx(best, rel=OPTIMUM_RTOL)
    assert refined.cost < refined.graph_cost


_AXIS = np.linspace(-100.0, 100.0, 21)
#: The rotation sampled on a 21 x 21 grid: bilinear between nodes, a linear field is exact.
ROT_AS_GRID = GridWind.create(_AXIS, _AXIS, 0.08 * np.broadcast_to(_AXIS, (21, 21)),
                              -0.08 * np.broadcast_to(_AXIS[:, None], (21, 21)))


def test_the_rotation_as_a_grid_is_the_rotation():
    points = np.random.default_rng(3).uniform(-100, 100, (50, 2))
    np.testing.assert_allclose(ROT_AS_GRID(points), ROT(points), rtol=1e-12, atol=1e-12)


@pytest.mark.needs_casadi  # the default method; the SLSQP chain alone is within 1 %
@pytest.mark.parametrize("wind", [ROT, ROT_AS_CALLABLE, ROT_AS_GRID],
                         ids=["rotation", "callable", "grid"])
def test_fuel_in_the_rotating_wind_drifts_to_the_radius_bound(wind):
    # no barrier: the least fuel is | |T| - |I| | (optimal.fuel_optimal_rotating). A wind
    # CasADi cannot express is expanded in IPOPT's NLP about the chain; SLSQP, which
    # refined such winds alone, met its iteration limit here and fell back to the graph
    problem = _rotation_problem(wind, cost=FuelCost())
    start, target = np.array([60.0, 0.0]), np.array([-60.0, 20.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    bound = abs(np.hypot(*target) - np.hypot(*start))
    assert refined.status is RefineStatus.REFINED
    assert refined.cost == pytest.approx(bound, rel=OPTIMUM_RTOL)
    assert ("expanded" in refined.method) is (wind is not ROT)


@pytest.mark.needs_casadi
@pytest.mark.parametrize("uav", [1, 2])
def test_a_modelled_wind_refines_as_the_same_wind_written_for_casadi(uav):
    # the fixed point of the expanded NLPs is the true problem's: the paper's fuel
    # pairs (s = 4, round the wedge) in the rotation as a grid and as CasADi's own
    # expression refine to the same cost (SLSQP alone fell back on 4 of the 16 pairs)
    from windgraph.io.scenario import load_scenario

    scenario = load_scenario(EXAMPLES / "fuel_s4.toml")
    fleet = scenario.require_fleet()
    start, target = fleet.starts[uav], fleet.targets[uav]
    costs = []
    for wind in (ROT, ROT_AS_GRID):
        problem = dataclasses.replace(scenario.problem, wind=wind)
        refined = refine_path(problem, _roadmap(problem, target), start, target)
        assert refined.status is RefineStatus.REFINED
        costs.append(refined.cost)
    assert costs[1] == pytest.approx(costs[0], rel=1e-4)


def test_the_winds_second_derivatives_match_the_closed_form():
    # w = (3 sin(x2 / 40) + 0.03 x2, 2 cos(x1 / 50) - 0.03 x1): the only second
    # derivatives are d2w_0/dx2^2 = -3 sin(x2 / 40) / 1600, d2w_1/dx1^2 = -2 cos(x1 / 50)
    # / 2500; columns H_000, H_001, H_011, H_100, H_101, H_111
    wind = CallableWind(lambda p: np.stack([3 * np.sin(p[..., 1] / 40) + 0.03 * p[..., 1],
                                            2 * np.cos(p[..., 0] / 50) - 0.03 * p[..., 0]],
                                           axis=-1))
    points = np.random.default_rng(5).uniform(-90, 90, (20, 2))
    h = solver._wind_hessian(_rotation_problem(wind), points, 200.0)
    expected = np.zeros((20, 6))
    expected[:, 2] = -3 * np.sin(points[:, 1] / 40) / 1600
    expected[:, 3] = -2 * np.cos(points[:, 0] / 50) / 2500
    np.testing.assert_allclose(h, expected, atol=1e-3 * 3 / 1600)  # step 2: O(h^2)
    np.testing.assert_array_equal(solver._wind_hessian(_rotation_problem(ROT), points,
                                                       200.0), 0.0)


def test_the_wind_models_prediction_is_the_chain_cost_where_the_model_is_exact():
    # the expansion about a chain prices that chain exactly in any wind, and any chain
    # exactly in a linear one (the rotation as a Python function)
    sine = CallableWind(lambda p: np.stack([3 * np.sin(p[..., 1] / 40),
                                            2 * np.cos(p[..., 0] / 50)], axis=-1))
    x = np.column_stack([np.linspace(-80, 70, 9), 30 * np.sin(np.linspace(0, 3, 9))])
    moved = x + np.random.default_rng(2).normal(0, 3, x.shape)
    for wind, chains in ((sine, [x]), (ROT_AS_CALLABLE, [x, moved])):
        problem = _rotation_problem(wind, cost=FuelCost())
        model = solver._wind_model(problem, x, 200.0)
        for chain in chains:
            assert solver._model_chain_cost(problem, chain, model) == pytest.approx(
                chain_cost(chain, wind, problem.control, problem.cost), rel=1e-9)


@pytest.mark.needs_casadi
@pytest.mark.parametrize("last_iterate", ["start", "solution"])
def test_ipopt_redoes_a_first_level_slsqp_fails_and_leads_the_finer_ones(monkeypatch,
                                                                         last_iterate):
    # time in a wind CasADi cannot express goes to SLSQP first; where it meets its
    # iteration limit at the first level (kept the graph path before: 17.79 against
    # 14.74 in a bilinear sine wind), the expanded IPOPT redoes that level from SLSQP's
    # last iterate, where it is clear and cheaper, and leads the finer levels. SLSQP
    # here says it ran out of iterations, its last iterate the start or its solution
    starts, iterates = [], []
    slsqp = solver._slsqp_solve

    def out_of_iterations(nlp, fun, z0, box, cons, rows, disks, options):
        starts.append(nlp.vertices(z0))
        z = z0 if last_iterate == "start" else slsqp(nlp, fun, z0, box, cons, rows, disks,
                                                        options)[0]
        iterates.append(nlp.vertices(np.clip(z, *np.transpose(box))))
        return z, RefineReason.ITERATION_LIMIT, options.max_iterations

    def redo_start(*args):
        chosen = original(*args)
        redone.append(chosen)
        return chosen

    original, redone = solver._redo_start, []
    monkeypatch.setattr(solver, "_slsqp_solve", out_of_iterations)
    monkeypatch.setattr(solver, "_redo_start", redo_start)
    problem = _rotation_problem(ROT_AS_CALLABLE)
    start, target = np.array([-100.0, -10.0]), np.array([50.0, -80.0])
    best = time_optimal_rotating(start, target, 0.08, problem.control).cost
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.status is RefineStatus.REFINED
    assert refined.cost == pytest.approx(best, rel=OPTIMUM_RTOL)
    # SLSQP tried the first level of each seed only: IPOPT solved every finer one
    assert {len(x) - 1 for x in starts} == {refined.levels[0][0]}
    assert len(refined.levels) > 1
    assert "(IPOPT (CasADi), the wind expanded about the chain)" in refined.method
    # the iterate where it is cheaper than the level's start (and clear), else the start
    assert len(redone) == len(starts)
    for x, s, i in zip(redone, starts, iterates, strict=True):
        cheaper = chain_cost(i, problem.wind, problem.control, problem.cost) < chain_cost(
            s, problem.wind, problem.control, problem.cost)
        assert cheaper is (last_iterate == "solution")
        np.testing.assert_allclose(x, i if cheaper else s, rtol=0.0, atol=1e-9)
    # refine_pairs screens at the first level and resumes: the resumed chain goes on with
    # the solver of its last level (it went back to SLSQP, and stopped at 16 legs)
    starts.clear()
    ends = np.array([target, [20.0, 60.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(ends))
    pairs = refine_pairs(problem, roadmap, np.array([start, [-60.0, 70.0]]), ends, workers=1)
    assert pairs.paths[(0, 0)].cost == pytest.approx(best, rel=OPTIMUM_RTOL)
    resumed = [p for p in pairs.paths.values() if len(p.levels) > 1]  # the others: screened
    assert pairs.paths[(0, 0)] in resumed
    for path in pairs.paths.values():
        assert path.status is RefineStatus.REFINED
        assert path.solvers == ("casadi",) * len(path.levels)
    assert {len(x) - 1 for x in starts} == {refined.levels[0][0]}


def test_the_order_of_the_level_solvers():
    rotation, callable_ = _rotation_problem(ROT), _rotation_problem(ROT_AS_CALLABLE)
    fuel = dataclasses.replace(callable_, cost=FuelCost())
    assert solver.level_solvers(rotation, "casadi") == ("casadi", "slsqp")
    assert solver.level_solvers(fuel, "casadi") == ("casadi", "slsqp")
    # time in a wind CasADi cannot express: IPOPT redoes a failed first level only
    assert solver.level_solvers(callable_, "casadi") == ("slsqp", "casadi")
    assert solver.level_solvers(callable_, "casadi", after="slsqp") == ("slsqp",)
    assert solver.level_solvers(callable_, "casadi", after="casadi") == (
        "casadi", "slsqp")
    assert solver.level_solvers(fuel, "casadi", after="slsqp") == ("casadi", "slsqp")
    assert solver.level_solvers(fuel, "slsqp") == ("slsqp",)
    # beyond max_segments (legs that do not resolve the wind) IPOPT leads, SLSQP's dense
    # steps being too slow there; without CasADi there are no such levels (segment_cap)
    assert solver.level_solvers(callable_, "casadi", after="slsqp", beyond=True) == (
        "casadi",)
    assert solver.level_solvers(rotation, "casadi", beyond=True) == ("casadi",)
    assert solver.level_solvers(callable_, "slsqp", beyond=True) == ("slsqp",)


def test_converges_as_the_resolution_grows():
    problem = _rotation_problem(ROT)
    start, target = np.array([-80.0, -10.0]), np.array([40.0, -70.0])
    best = time_optimal_rotating(start, target, 0.08, problem.control).cost
    roadmap = _roadmap(problem, target)
    errors = []
    for legs in (4, 8, 16, 32):
        options = RefineOptions(method="chain", initial_segments=legs, max_segments=legs)
        errors.append(refine_path(problem, roadmap, start, target, options=options).cost
                      / best - 1)
    assert all(e > -1e-9 for e in errors)  # the chain converges from above here
    assert all(b < a for a, b in itertools.pairwise(errors))
    assert errors[-1] < OPTIMUM_RTOL


# --- the no-crossing constraints -----------------------------------------------------------
WEDGE = HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [60.0, 60.0])


@pytest.mark.parametrize("method", METHODS)
def test_wraps_the_wedge_apex_like_the_via_point_optimum(method):
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    start, target = np.array([-100.0, 10.0]), np.array([90.0, 50.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method=method, max_segments=32))
    # optimal.optimal_path: two closed-form legs via the apex (0, 60) (certified there)
    via = (time_optimal_rotating(start, [0.0, 60.0], 0.08, problem.control).cost
           + time_optimal_rotating([0.0, 60.0], target, 0.08, problem.control).cost)
    assert refined.cost == pytest.approx(via, rel=OPTIMUM_RTOL)
    assert _clear(problem, refined)


@pytest.mark.parametrize("method", METHODS)
@settings(max_examples=12)
@given(seed=st.integers(0, 10_000), fuel=st.booleans(), disk=st.booleans())
def test_never_crosses_a_barrier_nor_worse_than_the_graph(method, seed, fuel, disk):
    rng = np.random.default_rng(seed)
    center = rng.uniform(-20, 20, 2)
    barriers = (Circle(tuple(center), float(rng.uniform(5, 15))),
                Polygon.create(rng.uniform(-5, 5, 2) + rng.uniform(-3, 3, (4, 2))
                               + np.array([[-30, 25], [-10, 25], [-10, 40], [-30, 40]])))
    grid = Grid.from_bounds([[-50, 50], [-50, 50]], (11, 11))
    wind = UniformWind(tuple(rng.uniform(-3, 3, 2))) if seed % 2 else RotationWind(0.05)
    control = DiskControl(8.0) if disk else BoxControl((6.0, 6.0))
    problem = Problem(grid, 15.0, wind, control, FuelCost() if fuel else TimeCost(), barriers)
    ends = rng.uniform(-45, 45, (40, 2))
    free = ends[~problem.blocked(ends)]
    start, target = free[0], free[-1]
    roadmap = _roadmap(problem, target)
    refined = refine_path(problem, roadmap, start, target,
                          options=RefineOptions(method=method, max_segments=16))
    if refined.status is RefineStatus.UNREACHABLE:
        return
    if refined.reason is RefineReason.SEED_INFEASIBLE:  # no node the ends can see
        assert not refined.flyable
        return
    assert _clear(problem, refined)
    assert refined.cost <= refined.seed_cost * (1 + 1e-12)
    # a certified bound (windgraph.refine.bounds), which eq. 10 chains obey, in the uniform
    # wind and for fuel in the rotation
    assert 0 <= refined.lower_bound <= refined.cost * (1 + 1e-12)
    assert (refined.lower_bound > 0) is (seed % 2 == 1 or fuel)
    assert refined.positions[0].tolist() == start.tolist()
    assert refined.positions[-1].tolist() == target.tolist()


@pytest.mark.needs_casadi
@pytest.mark.parametrize("control", [DiskControl(8.0), BoxControl((8.0, 8.0))])
def test_fuel_in_no_wind_is_the_shortest_path_round_a_circle(control):
    # fuel in a calm is the path's length; IPOPT's fuel NLP took each leg's parts in the
    # wind's frame, which shrank to nothing there: every leg cost 0 and the chain stayed
    # the visibility seed's 16-gon, 90.4889 (0.29 % above the optimum) at 16 and 32 legs
    grid = Grid.from_bounds([[0, 100], [0, 100]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((0.0, 0.0)), control, FuelCost(),
                      (Circle((50.0, 50.0), 20.0),))
    start, target = np.array([10.0, 50.0]), np.array([90.0, 50.0])
    best = 2 * math.sqrt(40.0**2 - 20.0**2) + 20.0 * math.pi / 3  # tangents and the arc
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method="casadi"))
    assert refined.status is RefineStatus.REFINED
    assert best <= refined.cost <= best * (1 + OPTIMUM_RTOL)
    assert _clear(problem, refined)


def _round_a_disk(start, target, center, radius) -> float:
    """Length of the shortest path from ``start`` to ``target`` round the disk (both
    ends outside it, the segment between them through it): the two tangents and the arc
    between their touching points, on the shorter side."""
    p, q = np.subtract(start, center), np.subtract(target, center)
    dp, dq = math.hypot(*p), math.hypot(*q)
    between = math.acos(float(np.dot(p, q)) / (dp * dq))  # < pi: the shorter side
    arc = between - math.acos(radius / dp) - math.acos(radius / dq)
    assert arc > 0  # else the straight segment misses the disk
    return math.sqrt(dp**2 - radius**2) + math.sqrt(dq**2 - radius**2) + radius * arc


@pytest.mark.needs_casadi
def test_a_leg_that_touches_a_circle_can_turn_about_the_point_it_touches():
    # ends placed off the circle's symmetry: both rows of a touching leg against the one
    # tangent line there held its ends on that line, so it could neither turn nor slide
    # round, and the chain stalled 0.03 % above the tangents and arc (0.16 % and 0.31 %
    # on two random cases of bench/refine.py); the leg's line is kept off the disk instead
    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (21, 21))
    circle = Circle((50.0, 50.0), 15.0)
    problem = Problem(grid, 7.5, UniformWind((0.0, 0.0)), DiskControl(10.0), TimeCost(),
                      (circle,))
    start, target = np.array([20.0, 45.0]), np.array([80.0, 52.0])
    best = _round_a_disk(start, target, circle.center, circle.radius) / 10.0
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method="casadi"))
    assert refined.status is RefineStatus.REFINED and _clear(problem, refined)
    assert best <= refined.cost <= best * (1 + 1e-4)


def test_the_legs_passing_a_disk_side_on_and_the_side_they_keep_it_on():
    x = np.array([[-10.0, 5.0], [10.0, 5.0], [20.0, 20.0], [15.0, 10.0], [15.0, 10.0],
                  [-15.0, 0.0]])
    passing, side = passing_legs(np.zeros(2), x)
    # leg 0 passes above the centre heading +x; leg 1 leads away from it (nearest point:
    # its start), leg 2 towards it (nearest: its end); leg 3 has no length; leg 4 passes
    # above it again, heading -x (t = 0.55 along it)
    assert passing.tolist() == [True, False, False, False, True]
    assert side[[0, 4]].tolist() == [-1.0, 1.0]  # the centre on the right, then left
    assert passing_legs(np.zeros(2), x[1::-1])[1].tolist() == [1.0]  # reversed: left
    # a leg through the centre passes it (and keeps the side a rounding error gives)
    assert passing_legs(np.zeros(2), np.array([[-1.0, 0.0], [1.0, 0.0]]))[0].tolist() == [True]


# --- fallbacks and errors ------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_falls_back_at_the_iteration_limit(method):
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    start, target = np.array([-100.0, 10.0]), np.array([90.0, 50.0])
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method=method, max_iterations=1))
    assert refined.status is RefineStatus.FALLBACK
    assert refined.reason is RefineReason.ITERATION_LIMIT
    assert refined.cost == pytest.approx(refined.seed_cost, rel=1e-12)
    assert "iteration_limit" in refined.method
    assert _clear(problem, refined)


def test_a_failed_relinearisation_keeps_the_levels_first_solve(monkeypatch):
    """Every solve after a re-linearisation of the no-crossing rows fails: each level
    keeps its first solve's chain (clear, and here as good), instead of failing the level
    (which fell back to the graph path, or redid an IPOPT level with SLSQP: 10 s for one
    64-leg pair wrapping a circle)."""
    problem = _oracle_problem(TimeCost())
    state = {"first": True, "failed": 0}
    real_level, real_solve = solver._solve_level, solver._slsqp_solve

    def level(*args, **kwargs):
        state["first"] = True
        return real_level(*args, **kwargs)

    def flaky(*args, **kwargs):
        z, reason, nit = real_solve(*args, **kwargs)
        if state["first"]:
            state["first"] = False
            return z, reason, nit
        state["failed"] += 1
        return z, RefineReason.SOLVER_FAILED, nit

    monkeypatch.setattr(solver, "_solve_level", level)
    monkeypatch.setattr(solver, "_slsqp_solve", flaky)
    refined = refine_path(problem, _roadmap(problem, TARGET), START, TARGET,
                          options=RefineOptions(method="chain"))
    assert state["failed"] > 0
    assert refined.status is RefineStatus.REFINED and refined.levels
    inner, outer = circle_bracket(CIRCLE)
    low, high = (visibility_optimum(dataclasses.replace(problem, barriers=(
        problem.barriers[0], circle)), START, TARGET).cost for circle in (inner, outer))
    assert low * (1 - OPTIMUM_RTOL) <= refined.cost <= high * (1 + OPTIMUM_RTOL)
    assert _clear(problem, refined)


def test_a_finer_level_that_fails_keeps_the_coarser_one(monkeypatch):
    """The NLP of the second level fails: the path is the first level's chain (split as
    the second level started), refined but not converged, and says why it stopped (it
    fell back to the graph path, three times dearer on a formula wind near a stagnation
    point)."""
    problem = _oracle_problem(TimeCost())
    real_level = solver._solve_level

    def level(problem, pieces, x, options, *args, **kwargs):
        out = real_level(problem, pieces, x, options, *args, **kwargs)
        if len(x) - 1 > options.initial_segments:
            return (x, math.inf, solver._Outcome.FAILED, RefineReason.ITERATION_LIMIT, 7)
        return out

    monkeypatch.setattr(solver, "_solve_level", level)
    options = RefineOptions(method="chain", initial_segments=8, max_segments=32)
    refined = refine_path(problem, _roadmap(problem, TARGET), START, TARGET, options=options)
    assert refined.status is RefineStatus.REFINED and refined.reason is None
    assert refined.stopped is RefineReason.ITERATION_LIMIT and not refined.converged
    assert [n for n, _ in refined.levels] == [8]
    # the 8-leg chain split in two (uniform wind: the same cost)
    assert refined.segments == 16 and len(refined.positions) == 17
    assert refined.cost == pytest.approx(refined.levels[0][1], rel=1e-9)
    assert refined.cost < refined.seed_cost
    assert "16 legs did not converge (iteration_limit)" in refined.method
    assert refined.to_dict()["stopped"] == "iteration_limit"
    assert _clear(problem, refined)


@pytest.mark.needs_casadi
def test_a_failed_ipopt_solve_is_solved_again_with_bounded_durations(monkeypatch):
    """Near a stagnation point the midpoint rule prices a drift as free however long it
    lasts, and a 32-leg fuel NLP let 8 durations wander to 3,000 times the others' until
    the iteration limit. A failed solve is solved again with every duration at most
    DURATION_CAP_FACTOR times the chain's: here every unbounded solve is made to fail,
    and the bounded ones refine the pair."""
    problem = _fuel_rotation_problem()
    start, target = _on_circle(80.0, 1.2), _on_circle(40.0, -1.0)
    calls = []
    real_solve = solver._casadi_solve

    def solve(problem, pieces, x, nlp, z0, lower, upper, *args):
        bounded = bool(np.all(np.isfinite(upper[-nlp.legs:])))
        calls.append((bounded, upper[-nlp.legs:].copy(), float(np.sum(z0[-nlp.legs:]))))
        if not bounded:
            return z0, RefineReason.ITERATION_LIMIT, 5
        return real_solve(problem, pieces, x, nlp, z0, lower, upper, *args)

    monkeypatch.setattr(solver, "_casadi_solve", solve)
    refined = refine_path(problem, _roadmap(problem, target), start, target,
                          options=RefineOptions(method="casadi"))
    assert refined.status is RefineStatus.REFINED and refined.stopped is None
    assert calls and calls[0][0] is False
    # every failed (unbounded) solve is followed by its bounded retry
    for (bounded, _, _), (next_bounded, upper, total) in itertools.pairwise(calls):
        if not bounded:
            assert next_bounded
            np.testing.assert_allclose(upper, solver.DURATION_CAP_FACTOR * total,
                                       rtol=1e-12)
    assert refined.cost < refined.seed_cost
    assert _clear(problem, refined)


def test_respread_gives_bunched_vertices_to_the_longest_legs():
    """Vertices parked on one point (legs of zero length) go to the longest legs: the
    count, the ends and every other vertex are kept (one just off a barrier's corner
    too), no leg is left near zero, and the chain stays clear."""
    problem = dataclasses.replace(_oracle_problem(FuelCost()),
                                  barriers=(Polygon.create(U_SHAPE),))
    corner = np.array([10.0, 15.0])  # a corner of the U (its top right)
    outside = corner + np.array([0.5, 0.5])
    x = np.array([[-40.0, 30.0], [-40.0, 30.0], [-20.0, 30.0], [-20.0, 30.0 + 1e-9],
                  [-20.0, 30.0], [0.0, 30.0], outside, outside + np.array([0.0, 1e-9]),
                  [20.0, 0.0], [42.0, 22.0]])
    out = solver.respread(problem, x)
    assert out.shape == x.shape
    np.testing.assert_array_equal(out[[0, -1]], x[[0, -1]])
    lengths = np.hypot(*np.diff(out, axis=0).T)
    assert lengths.min() > solver.BUNCHED_RTOL * lengths.mean()
    # the distinct vertices are all still there, the corner's included
    for v in (x[2], x[5], outside, x[8]):
        assert np.min(np.hypot(*(out - v).T)) < 1e-8
    assert not np.any(any_segment_hits(problem.barriers, out[:-1], out[1:]))
    # the dropped ones went to the longest legs: each added vertex halves a leg
    added = [v for v in out if np.min(np.hypot(*(x - v).T)) > 1e-6]
    assert len(added) == 4
    # a chain with no bunched leg is returned as it is
    np.testing.assert_array_equal(solver.respread(problem, out), out)


def test_respread_handles_a_bunch_on_the_target_as_one_on_the_start():
    problem = dataclasses.replace(_oracle_problem(FuelCost()), barriers=())
    a, b = np.array([-40.0, 0.0]), np.array([40.0, 0.0])
    for x in (np.array([a, [-20, 0], [0, 0], [20, 0], b, b]),
              np.array([a, [-20, 0], [0, 0], b, b, b]), np.array([a, b, b])):
        for chain in (x, x[::-1]):
            out = solver.respread(problem, chain)
            assert out.shape == chain.shape
            np.testing.assert_array_equal(out[[0, -1]], chain[[0, -1]])
            lengths = np.hypot(*np.diff(out, axis=0).T)
            assert lengths.min() > solver.BUNCHED_RTOL * lengths.mean()


def test_a_solved_chain_with_a_dust_leg_is_costed_without_it():
    """In a wind stronger than the UAV (11 against 10), a leg of 1e-9 pointing upwind has
    no admissible control, so the chain costs inf; with the leg dropped (its vertex given
    to the longest leg, which the uniform wind prices the same halved) it costs what the
    chain without it does. A chain with no leg to drop is given back as it is."""
    grid = Grid.from_bounds([[0, 100], [0, 100]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((11.0, 0.0)), DiskControl(10.0), FuelCost())
    clean = np.array([[10.0, 20.0], [40.0, 50.0], [70.0, 60.0]])
    dusty = np.insert(clean, 2, clean[1] - [1e-9, 0.0], axis=0)
    assert math.isinf(chain_cost(dusty, problem.wind, problem.control, problem.cost))
    out, value = solver._without_dust(problem, dusty, math.inf)
    assert out.shape == dusty.shape
    expected = chain_cost(clean, problem.wind, problem.control, problem.cost)
    assert math.isfinite(expected) and value == pytest.approx(expected, rel=1e-12)
    assert value == chain_cost(out, problem.wind, problem.control, problem.cost)
    upwind = np.array([[70.0, 50.0], [40.0, 50.0], [10.0, 50.0]])  # no leg to drop
    same, value = solver._without_dust(problem, upwind, math.inf)
    assert same is upwind and math.isinf(value)


def test_a_target_at_the_start_is_reached_without_an_nlp(capfd):
    # the chain had only zero-length legs: CasADi's NaN warnings on stderr, a failed
    # solve, and a fallback record for a flight of nothing
    problem = _oracle_problem(FuelCost())
    refined = refine_path(problem, _roadmap(problem, START), START, START)
    assert refined.status is RefineStatus.REFINED and refined.cost == 0.0
    np.testing.assert_array_equal(refined.positions, [START])
    assert capfd.readouterr().err == ""


def test_unreachable_pair():
    grid = Grid.from_bounds([[0, 100], [0, 100]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((12.0, 0.0)), DiskControl(5.0), TimeCost())
    start, target = np.array([90.0, 50.0]), np.array([10.0, 50.0])  # upwind: impossible
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.status is RefineStatus.UNREACHABLE and math.isinf(refined.cost)
    assert refined.to_dict()["cost"] is None
    # and provably so: no path flies 5 against a wind of 12 (windgraph.refine.bounds)
    assert refined.lower_bound == math.inf and refined.to_dict()["lower_bound"] is None


@pytest.mark.parametrize(("start", "target", "best"), [
    ((45.0, 88.0), (50.0, 97.0), 9.0 / 7.0), ((42.0, 91.0), (48.0, 97.0), 6.0 / 7.0)])
def test_a_target_upwind_of_its_node_is_reached_from_the_visibility_seed(start, target,
                                                                           best):
    # the wind's x2 component (4.6) beats the control's (2.4): no path descends, so the
    # target's node (50, 100) above the target cannot reach it, nor can the start's node
    # it joins directly; the straight line (dx2 / (4.6 + 2.4)) flies it. The graph path
    # kept cost inf: `simulate --refine` said "UAV(s) [0] cannot reach any target"
    grid = Grid.from_bounds([[0, 100], [0, 100]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((6.0, 4.6)), BoxControl((8.0, 2.4)),
                      TimeCost())
    start, target = np.array(start), np.array(target)
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert visibility_optimum(problem, start, target).cost == pytest.approx(best, rel=1e-12)
    assert refined.status is RefineStatus.REFINED
    assert refined.cost == pytest.approx(best, rel=OPTIMUM_RTOL)
    assert refined.graph_cost == pytest.approx(10.0 / 7.0)
    assert refined.positions[-1].tolist() == target.tolist()


@pytest.mark.parametrize(("kwargs", "name"), [
    ({"method": "newton"}, "method"),
    ({"initial_segments": 1}, "initial_segments"),
    ({"max_segments": 8, "initial_segments": 16}, "max_segments"),
    ({"rtol": 0.0}, "rtol"),
    ({"rtol": float("nan")}, "rtol"),
    ({"max_iterations": -1}, "max_iterations"),
    ({"max_iterations": 2.5}, "max_iterations"),
    ({"drift_seeds": "yes"}, "drift_seeds: must be true or false, or left out"),
    # sizes that would build an NLP or a drift family no machine holds (found by fuzzing
    # the scenario's [refine] table): refused, with the limit
    ({"max_segments": 10**6}, "max_segments: must be an integer from 2 to 4096"),
    ({"initial_segments": 2**40, "max_segments": 2**41}, "initial_segments"),
    ({"max_iterations": 2**63}, "max_iterations: must be an integer from 0 to 100000"),
    ({"drift_samples": 10**5}, "drift_samples: must be an integer from 2 to 1024"),
    ({"resolve_segments": 32}, r"resolve_segments: must be an integer from "
                               r"max_segments \(64\) to 4096, or left out"),
    ({"resolve_segments": 8192}, "resolve_segments"),
    ({"resolve_segments": True}, "resolve_segments"),
    ({"resolve_segments": 128.0}, "resolve_segments"),
    ({"collocation_nodes": 80}, None),  # no such option (it never did anything)
])
def test_bad_options_name_the_option(kwargs, name):
    if name is None:
        with pytest.raises(TypeError):
            RefineOptions(**kwargs)
        with pytest.raises(WindgraphError, match="refine option collocation_nodes: unknown"):
            RefineOptions.from_dict(kwargs)
        return
    with pytest.raises(WindgraphError, match=f"refine option {name}"):
        RefineOptions(**kwargs)


def test_options_from_a_mapping():
    assert RefineOptions.from_dict({"max_segments": 64}).max_segments == 64
    assert RefineOptions.from_dict({"resolve_segments": 256}).resolve_cap == 256
    with pytest.raises(WindgraphError, match="refine option segments: unknown"):
        RefineOptions.from_dict({"segments": 3})


def test_bad_ends_are_errors():
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    roadmap = _roadmap(problem, [90.0, 50.0])
    with pytest.raises(WindgraphError, match=r"start .* inside a barrier"):
        refine_path(problem, roadmap, [0.0, 90.0], [90.0, 50.0])
    with pytest.raises(WindgraphError, match="outside the domain"):
        refine_path(problem, roadmap, [0.0, 190.0], [90.0, 50.0])
    with pytest.raises(WindgraphError, match="not a root"):
        refine_path(problem, roadmap, [0.0, 0.0], [-90.0, 50.0])


@pytest.mark.parametrize(("call", "message"), [
    (lambda p, r: refine_path(p, r, "ab", [90.0, 50.0]), "start must be an array of numbers"),
    (lambda p, r: refine_path(p, r, [np.nan, 0.0], [90.0, 50.0]), "start must be finite"),
    (lambda p, r: refine_path(p, r, [0.0, 0.0, 0.0], [90.0, 50.0]),
     r"start must have shape \(\.\.\., 2\), got \(3,\)"),
    (lambda p, r: refine_path(p, None, [0.0, 0.0], [90.0, 50.0]),
     "roadmap must be a Roadmap, got NoneType"),
    (lambda p, r: refine_path(r, p, [0.0, 0.0], [90.0, 50.0]),
     "problem must be a Problem, got Roadmap"),
    (lambda p, r: refine_pairs(p, r, [[0.0, 0.0]], [[90.0, 50.0]], options="fast"),
     "options must be a RefineOptions, got str"),
    (lambda p, r: refine_pairs(None, r, [[0.0, 0.0]], [[90.0, 50.0]]),
     "problem must be a Problem, got NoneType"),
])
def test_arguments_of_the_wrong_kind_get_a_one_line_error(call, message):
    # (were AttributeError, TypeError or a bare numpy ValueError)
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    with pytest.raises(WindgraphError, match=message):
        call(problem, _roadmap(problem, [90.0, 50.0]))


# --- pairs, records ------------------------------------------------------------------------
def test_refine_pairs_screening_keeps_the_assignment():
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    starts = np.array([[-100.0, -10.0], [-100.0, 10.0], [-80.0, -10.0]])
    targets = np.array([[90.0, 50.0], [40.0, -70.0], [50.0, -80.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(targets))
    screened = refine_pairs(problem, roadmap, starts, targets)
    full = refine_pairs(problem, roadmap, starts, targets, screen=False)
    from scipy.optimize import linear_sum_assignment

    assert screened.cost_matrix.shape == (3, 3) == screened.graph_cost_matrix.shape
    rows_s, cols_s = linear_sum_assignment(screened.cost_matrix)
    _, cols_f = linear_sum_assignment(full.cost_matrix)
    assert cols_s.tolist() == cols_f.tolist()
    # the pairs of the assignment were refined to the full resolution
    for i, k in zip(rows_s, cols_s, strict=True):
        assert screened.cost_matrix[i, k] == pytest.approx(full.cost_matrix[i, k], rel=1e-6)
    assert np.all(screened.cost_matrix <= screened.graph_cost_matrix * 1.02)
    json.dumps(screened.to_dict())
    with pytest.raises(WindgraphError, match="pairs"):
        refine_pairs(problem, roadmap, starts, targets, pairs=[(5, 0)])
    with pytest.raises(WindgraphError, match=r"^targets must have shape \(n, 2\)"):
        refine_pairs(problem, roadmap, starts, targets[0])
    for bad in [("a", 0)], [(0.5, 1)], [(True, 0)], [(0, 1, 2)], [3]:
        with pytest.raises(WindgraphError, match=r"pairs: .* two integers"):
            refine_pairs(problem, roadmap, starts, targets, pairs=bad)


def _recorded_rounds(monkeypatch) -> list[list[tuple[int, int]]]:
    """The (UAV, target) pairs of each round of refine_pairs (each PairPool.map call),
    appended as they run."""
    from windgraph.refine import pool

    rounds: list[list[tuple[int, int]]] = []
    refine = pool.PairPool.map

    def recorded(self, tasks):
        rounds.append([(task.uav, task.target) for task in tasks])
        return refine(self, tasks)

    monkeypatch.setattr(pool.PairPool, "map", recorded)
    return rounds


@pytest.mark.needs_casadi
def test_refine_pairs_assigns_on_fully_refined_pairs(monkeypatch):
    """The paper's fuel fleet at s = 1 with the free plane's bounds only (the route
    bounds keep all but the diagonal out: see the next test): the first screened set,
    once refined, no longer holds the best assignment (the coarse estimate of UAV 1 ->
    target 3 was too low); the pairs of the new best must be refined in full too, not
    left coarse. They are the graph's assignment, refined in full in the same round (two
    rounds in all)."""
    from scipy.optimize import linear_sum_assignment

    from windgraph.io.scenario import load_scenario
    from windgraph.planner import plan_fleet

    monkeypatch.setattr(api, "route_bound", api.lower_bound)
    scenario = load_scenario(EXAMPLES / "fuel_s1.toml")
    roadmap = plan_fleet(scenario, assign_targets=False).roadmap
    starts, targets = scenario.fleet.starts, scenario.fleet.targets
    rounds = _recorded_rounds(monkeypatch)
    pairs = refine_pairs(scenario.problem, roadmap, starts, targets)
    assert len(rounds) == 2 and {(i, i) for i in range(4)} <= set(rounds[1])
    rows, cols = linear_sum_assignment(pairs.cost_matrix)
    assert cols.tolist() == [0, 1, 2, 3]  # the optimum's assignment (reproduction)
    for i, k in zip(rows, cols, strict=True):
        assert (i, k) not in pairs.coarse
        assert pairs.paths[(i, k)].segments > RefineOptions().initial_segments
    # left at the screening's level, or stopped where its cost ruled it out: UAV 1 ->
    # target 3, 40.2 at 16 legs, 53.2 at 32
    assert pairs.coarse and all(pairs.paths[p].segments <= RefineOptions().initial_segments
                                or pairs.paths[p].stopped is RefineReason.RULED_OUT
                                for p in pairs.coarse)
    assert pairs.paths[(0, 2)].stopped is RefineReason.RULED_OUT
    assert pairs.paths[(0, 2)].segments == 32 and pairs.cost_matrix[0, 2] > 52
    assert pairs.to_dict()["coarse_pairs"] == [list(p) for p in sorted(pairs.coarse)]
    # UAV 3 -> target 3: the optimum is 12.8011 (bench/refine.py), the coarse level 12.8021
    assert pairs.cost_matrix[2, 2] == pytest.approx(12.8011, rel=1e-4)
    # six pairs the radius bound keeps out of every assignment near the bounds' sum over
    # the graph's assignment (the diagonal's, 65.40) are never refined: their entries are
    # their bounds | |T| - |I| |
    bounded = {(0, 1), (0, 3), (1, 3), (2, 0), (3, 0), (3, 2)}
    assert pairs.bounded == bounded
    assert not pairs.bounded & set(pairs.paths) and not pairs.bounded & pairs.coarse
    assert len(rounds[0]) == 10 and not pairs.bounded & set(rounds[0])
    for i, k in pairs.bounded:
        radii = np.hypot(*targets[k]), np.hypot(*starts[i])
        assert pairs.cost_matrix[i, k] == pytest.approx(abs(radii[0] - radii[1]), rel=1e-12)
    assert pairs.to_dict()["bounded_pairs"] == [list(p) for p in sorted(bounded)]


@pytest.mark.needs_casadi
def test_the_route_bounds_keep_the_wedge_pairs_out_of_the_screening(monkeypatch):
    """The paper's fuel fleet at s = 1: the route bounds (refine.bounds.route_bound: a pair
    that must dive beneath the wedge's apex, or turn against the wind) keep every pair
    but the diagonal out of the assignments near the bounds' sum over the graph's
    assignment: the diagonal is screened and refined in full, the other 12 pairs are
    entered at their bounds, and the assignment is the optimum's."""
    from scipy.optimize import linear_sum_assignment

    from windgraph.io.scenario import load_scenario
    from windgraph.planner import plan_fleet
    from windgraph.refine.bounds import route_bound

    scenario = load_scenario(EXAMPLES / "fuel_s1.toml")
    roadmap = plan_fleet(scenario, assign_targets=False).roadmap
    starts, targets = scenario.fleet.starts, scenario.fleet.targets
    rounds = _recorded_rounds(monkeypatch)
    pairs = refine_pairs(scenario.problem, roadmap, starts, targets)
    diagonal = [(i, i) for i in range(4)]
    assert rounds == [diagonal, diagonal]
    assert linear_sum_assignment(pairs.cost_matrix)[1].tolist() == [0, 1, 2, 3]
    assert pairs.bounded == {(i, k) for i in range(4) for k in range(4) if i != k}
    assert not pairs.coarse and set(pairs.paths) == set(diagonal)
    for i, k in pairs.bounded:
        assert pairs.cost_matrix[i, k] == route_bound(scenario.problem, starts[i], targets[k])
    # UAV 2 -> target 3 beneath the apex (0, 60): (80 - 60) + (|(70, 20)| - 60), not the
    # free plane's 7.2; its optimum is 40.55, UAV 1 -> target 3's 60.55 (bench/refine.py)
    assert pairs.cost_matrix[1, 2] == pytest.approx(20 + math.hypot(70, 20) - 60, rel=1e-5)
    assert 80 - math.hypot(70, 20) + 20 < pairs.cost_matrix[0, 2] <= 60.55
    assert pairs.cost_matrix[2, 2] == pytest.approx(12.8011, rel=1e-4)


@pytest.mark.needs_casadi
def test_a_pair_whose_coarse_chain_costs_more_than_its_full_one_is_refined():
    """A second review's case: round the wedge and a square in the rotation, UAV 3 ->
    target 3 costs 40.80 at 16 legs and 39.16 at 64 (39.09 at 512), a fall of 4 % where
    the screening's margin is 0.5 %. Left coarse, it kept the pair out of the optimal
    assignment (0.56 % dearer, against refining every pair: screen=False). The pairs
    refined in full fell by up to 0.67 %, so a coarse pair may fall by twice that: this
    one is refined in full, and the assignment is the optimal one."""
    from scipy.optimize import linear_sum_assignment

    square = Polygon.create([[-40, 30], [-10, 30], [-10, 70], [-40, 70]])
    problem = _rotation_problem(ROT, cost=FuelCost(), barriers=(WEDGE, square))
    starts = np.array([[-58.0, -6.7], [-20.2, 85.8], [-36.5, 74.0]])
    targets = np.array([[-90.1, -69.5], [19.4, -15.9], [-53.7, 54.6], [60.2, -13.4]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(targets))
    pairs = refine_pairs(problem, roadmap, starts, targets,
                         options=RefineOptions(resolve_segments=64))
    assert linear_sum_assignment(pairs.cost_matrix)[1].tolist() == [1, 3, 2]
    fell = pairs.paths[(2, 2)]
    assert (2, 2) not in pairs.coarse and fell.segments == 64
    assert fell.cost < 0.97 * fell.levels[0][1]


@pytest.mark.needs_casadi
def test_a_deferred_pair_an_assignment_near_the_best_uses_is_refined(monkeypatch):
    # the estimate only decides which pairs wait: with every pair put off, refine_pairs
    # must still screen and refine those that the assignment near the best uses, and find
    # it
    problem = _rotation_problem(ROT, cost=FuelCost(), barriers=(WEDGE,))
    starts = np.array([[60.0, 0.0], [-70.0, -30.0], [0.0, -55.0]])
    targets = np.array([[-60.0, 20.0], [80.0, -20.0], [30.0, -80.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(targets))
    honest = refine_pairs(problem, roadmap, starts, targets)
    monkeypatch.setattr(api, "_deferred_pairs", lambda floors, chosen, graph: {
        (i, k): api.lower_bound(problem, starts[i], targets[k]) for i, k in chosen})

    rounds = _recorded_rounds(monkeypatch)
    misled = refine_pairs(problem, roadmap, starts, targets)
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(honest.cost_matrix)
    assert linear_sum_assignment(misled.cost_matrix)[1].tolist() == cols.tolist()
    for i, k in zip(rows, cols, strict=True):
        assert (i, k) in misled.paths and (i, k) not in misled.bounded
        assert misled.cost_matrix[i, k] == pytest.approx(honest.cost_matrix[i, k], rel=1e-9)
    assert rounds[0] == []  # every pair was put off
    for i, k in misled.bounded:  # and those never refined are entered at their bounds
        assert misled.cost_matrix[i, k] <= honest.cost_matrix[i, k] * (1 + 1e-12)


def _two_pair_fleet():
    """Two UAVs and two targets round the wedge in the rotation: (problem, roadmap,
    starts (2, 2), targets (2, 2))."""
    problem = _rotation_problem(ROT, barriers=(WEDGE,))
    starts = np.array([[-100.0, -10.0], [-100.0, 10.0]])
    targets = np.array([[90.0, 50.0], [40.0, -70.0]])
    return problem, Roadmap.build(problem, problem.grid.nearest_node(targets)), starts, targets


def test_refine_pairs_in_worker_processes_is_the_same_to_the_bit():
    # (where worker processes are not available both run here: the same trivially)
    problem, roadmap, starts, targets = _two_pair_fleet()
    here = refine_pairs(problem, roadmap, starts, targets, workers=1)
    pooled = refine_pairs(problem, roadmap, starts, targets, workers=2)
    assert np.array_equal(here.cost_matrix, pooled.cost_matrix)
    assert here.coarse == pooled.coarse
    for pair, path in here.paths.items():
        assert np.array_equal(path.positions, pooled.paths[pair].positions)
        assert path.levels == pooled.paths[pair].levels
    for bad in (0, -1, 1.5, "2"):
        with pytest.raises(WindgraphError, match="workers"):
            refine_pairs(problem, roadmap, starts, targets, workers=bad)


@pytest.mark.needs_casadi
def test_worker_processes_inherit_the_solvers_of_every_level():
    # built here before the workers fork, so that a later call builds none in them (the
    # workers' own builds die with them): the first level, and every size (legs and
    # barrier pieces) the workers of earlier calls built
    from windgraph.refine import collocation, pool
    from windgraph.refine.pool import processes_available

    problem, roadmap, starts, targets = _two_pair_fleet()
    first = refine_pairs(problem, roadmap, starts, targets, workers=2)
    used = {legs for path in first.paths.values() for legs, _ in path.levels}
    assert RefineOptions().initial_segments in used and len(used) > 1
    built = set(collocation._SOLVERS.get(problem, {}))
    forked = processes_available()
    if forked:  # the first level only: the workers built the others, and said so
        assert {key[0] for key in built} == {RefineOptions().initial_segments}
        assert pool._SIZES[problem] > built
    again = refine_pairs(problem, roadmap, starts, targets, workers=2)
    solvers = dict(collocation._SOLVERS[problem])
    assert {key[0] for key in solvers} >= used  # built here before the second call forked
    if forked:
        assert set(solvers) == pool._SIZES[problem]
    third = refine_pairs(problem, roadmap, starts, targets, workers=2)
    assert collocation._SOLVERS[problem] == solvers  # the very same solver objects
    if forked:  # and the third call's workers built none of their own
        assert pool._SIZES[problem] == set(solvers)
    assert np.array_equal(first.cost_matrix, again.cost_matrix)
    assert np.array_equal(first.cost_matrix, third.cost_matrix)


@pytest.mark.needs_casadi
def test_workers_inherit_the_ipopt_solvers_that_redo_failed_slsqp_levels(monkeypatch):
    # time in a wind CasADi cannot express: IPOPT solvers only where SLSQP fails, so none
    # is built before the first fork; the sizes the workers built are built here before
    # the next one
    from windgraph.refine import collocation, pool
    from windgraph.refine.pool import processes_available

    def out_of_iterations(nlp, fun, z0, box, cons, rows, disks, options):
        return z0, RefineReason.ITERATION_LIMIT, options.max_iterations

    monkeypatch.setattr(solver, "_slsqp_solve", out_of_iterations)
    problem = _rotation_problem(ROT_AS_CALLABLE)
    ends = np.array([[50.0, -80.0], [20.0, 60.0]])
    starts = np.array([[-100.0, -10.0], [-60.0, 70.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(ends))
    first = refine_pairs(problem, roadmap, starts, ends, workers=2)
    assert all(p.status is RefineStatus.REFINED for p in first.paths.values())
    if not processes_available():
        return
    assert not collocation._SOLVERS.get(problem)  # SLSQP leads: nothing built beforehand
    reported = set(pool._SIZES[problem])
    assert reported
    again = refine_pairs(problem, roadmap, starts, ends, workers=2)
    assert set(collocation._SOLVERS[problem]) >= reported  # built here before the fork
    solvers = dict(collocation._SOLVERS[problem])
    third = refine_pairs(problem, roadmap, starts, ends, workers=2)
    assert pool._SIZES[problem] == set(solvers)  # the third call's workers built none
    assert np.array_equal(first.cost_matrix, again.cost_matrix)
    assert np.array_equal(first.cost_matrix, third.cost_matrix)


def test_a_callable_wind_given_on_its_domain_only_is_refined_from_the_edge():
    # scipy's RegularGridInterpolator raises outside its grid: its ValueError came out of
    # refine_path, as the gradients' differences and the flights ask for the wind a little
    # beyond the edge the start lies on. Now a WindgraphError says so, and domain= works
    from scipy.interpolate import RegularGridInterpolator

    g = np.linspace(0.0, 100.0, 21)
    g1, g2 = np.meshgrid(g, g, indexing="ij")
    w1 = RegularGridInterpolator((g, g), 3 * np.sin(g2 / 15))
    w2 = RegularGridInterpolator((g, g), 2 * np.cos(g1 / 20))

    def interp(p):
        q = p.reshape(-1, 2)
        return np.stack([w1(q), w2(q)], axis=-1).reshape(p.shape)

    grid = Grid.from_spacing([[0.0, 100.0], [0.0, 100.0]], 10.0)
    start, target = np.array([0.0, 50.0]), np.array([100.0, 50.0])
    bare = Problem(grid, 15.0, CallableWind(interp, name="interp"), BoxControl((5.0, 5.0)),
                   TimeCost(), [])
    with pytest.raises(WindgraphError, match="wind function 'interp' raised ValueError"):
        refine_path(bare, _roadmap(bare, target), start, target)
    boxed = dataclasses.replace(bare, wind=CallableWind(interp, name="interp",
                                                        domain=grid.bounds))
    path = refine_path(boxed, _roadmap(boxed, target), start, target)
    assert path.status is RefineStatus.REFINED and _clear(boxed, path)
    # SLSQP met its iteration limit at the first level in this bilinear wind on some
    # machines (the last digits of its linear algebra), and the pair kept the graph path
    # (17.79); the expanded IPOPT redoes a failed first level and leads the next: 14.74
    assert path.cost < 0.85 * path.graph_cost

    # a uniform wind given on the domain only refines as the uniform wind does
    def data(p):
        if np.any(p < 0.0) or np.any(p > 100.0):
            raise ValueError("outside the data")
        return np.broadcast_to(np.array([3.0, -1.0]), p.shape).copy()

    target = np.array([100.0, 30.0])
    for cost in (TimeCost(), FuelCost()):
        given = Problem(grid, 15.0, CallableWind(data, domain=grid.bounds),
                        BoxControl((5.0, 5.0)), cost, [])
        uniform = dataclasses.replace(given, wind=UniformWind((3.0, -1.0)))
        got = refine_path(given, _roadmap(given, target), start, target)
        want = refine_path(uniform, _roadmap(uniform, target), start, target)
        assert got.status is want.status is RefineStatus.REFINED
        assert got.cost == pytest.approx(want.cost, rel=1e-9)
    assert want.cost == pytest.approx(12.649110640673516, rel=1e-12)  # fuel: 4 sqrt(10)


def test_a_domain_on_a_wind_defined_everywhere_changes_no_gradient_nor_refinement():
    # the domain clips the probes of the gradient's differences: at the edge they are
    # one-sided (clipped central differences halved the derivative there). SLSQP, which
    # refines callable winds, is sensitive to the last digits of the gradient near its
    # iteration limit (a pair along the bottom edge: 13.57 or 13.87 by the rounding, from
    # (0, 0) to (100, 60): 15.56 or 15.10), so the pair compared runs edge to edge across
    def f(p):
        return np.stack([3 * np.sin(p[..., 1] / 15), 2 * np.cos(p[..., 0] / 20)], axis=-1)

    grid = Grid.from_spacing([[0.0, 100.0], [0.0, 100.0]], 10.0)
    free, boxed = CallableWind(f), CallableWind(f, domain=grid.bounds)
    edge = np.array([[50.0, 0.0], [0.0, 100.0], [100.0, 37.0], [42.0, 61.0]])
    exact = np.zeros((4, 2, 2))
    exact[:, 0, 1] = 0.2 * np.cos(edge[:, 1] / 15)
    exact[:, 1, 0] = -0.1 * np.sin(edge[:, 0] / 20)
    for wind in (free, boxed):
        np.testing.assert_allclose(wind_jacobian(wind, edge, 100.0), exact, atol=1e-6)
    start, target = np.array([50.0, 0.0]), np.array([50.0, 100.0])
    costs = []
    for wind in (free, boxed):
        problem = Problem(grid, 15.0, wind, BoxControl((5.0, 5.0)), TimeCost(), [])
        path = refine_path(problem, _roadmap(problem, target), start, target,
                           options=RefineOptions(initial_segments=8, max_segments=32))
        assert path.status is RefineStatus.REFINED
        costs.append(path.cost)
    assert costs[1] == pytest.approx(costs[0], rel=1e-6)


def test_a_gridded_wind_s_gradient_at_its_grid_s_edge_is_not_halved():
    # beyond its grid a GridWind takes the edge's values, so a central difference there
    # read half the derivative; its defined_box() (the grid) makes them one-sided, as for
    # a CallableWind with a domain. The rotation as a grid (bilinear: exactly linear)
    np.testing.assert_array_equal(defined_on(ROT_AS_GRID), ROT_AS_GRID.bounds)
    corners = np.array([[-100.0, -100.0], [100.0, 100.0], [-100.0, 37.0], [13.0, 100.0],
                        [42.0, -61.0]])
    exact = wind_jacobian(ROT, corners, 200.0)
    np.testing.assert_allclose(exact[0], [[0.0, 0.08], [-0.08, 0.0]])
    np.testing.assert_allclose(wind_jacobian(ROT_AS_GRID, corners, 200.0), exact, atol=1e-9)
    # beyond a grid smaller than the domain the wind is its edge's along that axis: the
    # derivative along it is zero there (not the edge's one-sided one)
    small = GridWind.create(_AXIS / 2, _AXIS / 2, 0.08 * np.broadcast_to(_AXIS / 2, (21, 21)),
                            -0.08 * np.broadcast_to(_AXIS[:, None] / 2, (21, 21)))
    beyond = np.array([[80.0, 10.0], [10.0, -80.0], [70.0, 70.0], [-20.0, 30.0]])
    want = np.array([[[0.0, 0.08], [0.0, 0.0]], [[0.0, 0.0], [-0.08, 0.0]],
                     [[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.08], [-0.08, 0.0]]])
    np.testing.assert_allclose(wind_jacobian(small, beyond, 200.0), want, atol=1e-9)


def test_a_wind_s_defined_box_is_asked_of_its_class_and_checked():
    # a wind answering defined_box() with something that is not a box gets a one-line
    # error naming it; an attribute called domain (or one forwarded by a wrapper) is not
    # a box a wind is defined on
    class Boxed:
        def __init__(self, box):
            self.box = box

        def __call__(self, p):
            return ROT(p)

        def defined_box(self):
            return self.box

    class WithDomain:
        domain = "atmosphere"

        def __call__(self, p):
            return ROT(p)

    assert defined_on(WithDomain()) is None
    assert defined_on(Boxed(None)) is None
    np.testing.assert_array_equal(defined_on(Boxed([[0, 1], [2, 3]])), [[0.0, 1.0], [2.0, 3.0]])
    for bad in ("atmosphere", (-100, 100, -100, 100), [[-100, -100], [100, 100]],
                [[0.0, np.nan], [0.0, 1.0]]):
        with pytest.raises(WindgraphError, match=r"Boxed\.defined_box\(\): domain must be"):
            defined_on(Boxed(bad))


@pytest.mark.needs_casadi
def test_a_first_level_beyond_max_segments_is_built_before_the_workers_fork_too():
    # the first level doubles until it has the seed's legs, past max_segments here: the
    # size the workers built was reported but never built before a later fork
    from windgraph.refine import collocation, pool
    from windgraph.refine.pool import processes_available

    problem = _rotation_problem(ROT, barriers=(WEDGE, Circle((-40.0, -40.0), 15.0),
                                              Circle((40.0, -20.0), 15.0)))
    starts = np.array([[-100.0, -10.0], [-90.0, -90.0]])
    targets = np.array([[90.0, 50.0], [60.0, -60.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(targets))
    options = RefineOptions(initial_segments=2, max_segments=4)
    first = refine_pairs(problem, roadmap, starts, targets, options=options, workers=2)
    assert max(legs for path in first.paths.values() for legs, _ in path.levels) > 4
    again = refine_pairs(problem, roadmap, starts, targets, options=options, workers=2)
    if processes_available():
        assert pool._SIZES[problem] == set(collocation._SOLVERS[problem])
    assert np.array_equal(first.cost_matrix, again.cost_matrix)


@pytest.mark.needs_casadi
def test_a_formula_whose_constant_part_overflows_is_refined_as_numpy_evaluates_it():
    # "9**9**9" is inf in numpy; on CasADi symbols it raised OverflowError (found by the
    # fuzzer with --refine): now it is the same wind, refined the same
    plain = _rotation_problem(ROT_AS_EXPRESSION)
    odd = _rotation_problem(ExpressionWind("minimum(9**9**9, 0.08*x2) + minimum(1e300**2, 0)",
                                           "-0.08*x1"))
    start, target = np.array([-80.0, -10.0]), np.array([60.0, 50.0])
    a = refine_path(plain, _roadmap(plain, target), start, target,
                    options=RefineOptions(method="casadi"))
    b = refine_path(odd, _roadmap(odd, target), start, target,
                    options=RefineOptions(method="casadi"))
    assert a.status is b.status is RefineStatus.REFINED
    assert "IPOPT" in b.method
    assert b.cost == pytest.approx(a.cost, rel=1e-9)


def test_reference_and_record():
    problem = _oracle_problem(TimeCost())
    refined = refine_path(problem, _roadmap(problem, TARGET), START, TARGET)
    reference = refined.reference()
    np.testing.assert_array_equal(reference.waypoints, refined.positions)
    assert reference.hold_until is None
    record = json.loads(json.dumps(refined.to_dict()))
    assert record["status"] == "refined" and record["reason"] is None
    assert record["cost"] == pytest.approx(refined.cost)
    assert len(record["controls"]) == len(record["positions"]) - 1


# --- gradients -----------------------------------------------------------------------------
@pytest.mark.parametrize("wind", [ROT, UniformWind((3.0, -2.0)),
                                  ExpressionWind("2*sin(x2/20)", "1.5*cos(x1/15)")],
                         ids=["rotation", "uniform", "expression"])
@pytest.mark.parametrize("control", [BoxControl((10.0, 10.0)), DiskControl(12.0)],
                         ids=["box", "disk"])
@pytest.mark.parametrize("cost", [TimeCost(), FuelCost()], ids=["time", "fuel"])
def test_analytic_gradients_match_differences(wind, control, cost):
    rng = np.random.default_rng(3)
    start, target = np.array([-50.0, -20.0]), np.array([60.0, 40.0])
    x = np.linspace(start, target, 9)
    x[1:-1] += rng.normal(0, 5, (7, 2))

    def central(f, z, h=1e-6):
        return np.array([(f(z + h * e) - f(z - h * e)) / (2 * h) for e in np.eye(len(z))])

    z = x[1:-1].ravel()
    value, grad = chain_objective(z, start, target, wind, control, cost, 200.0)
    numeric = central(lambda v: chain_objective(v, start, target, wind, control, cost,
                                                200.0)[0], z)
    np.testing.assert_allclose(grad, numeric, atol=GRADIENT_RTOL * (1 + abs(value)))
    problem = Problem(Grid.from_bounds([[-100, 100], [-100, 100]], (11, 11)), 30.0, wind,
                      control, cost)
    nlp = ChainNLP(problem, start, target, 8, 200.0, np.zeros(2), 2.0, 0.1, max_leg=40.0)
    zz = nlp.pack(x, rng.uniform(1, 3, 8))
    rows = SideRows(np.array([1, 3, 7]), np.array([0, 3, 7]), rng.normal(size=(3, 2)),
                    rng.normal(size=3), rng.uniform(0, 0.01, 3))
    disks = DiskRows(np.array([0, 3, 7]), rng.uniform(-50, 50, (3, 2)), rng.uniform(1, 9, 3),
                     rng.uniform(0, 0.01, 3), np.array([1.0, -1.0, 1.0]))
    for f, jac in ((lambda v: nlp.objective(v)[0], lambda v: nlp.objective(v)[1]),
                   (nlp.control_rows, nlp.control_jacobian),
                   (nlp.leg_rows, nlp.leg_jacobian),
                   (lambda v: nlp.side_rows(v, rows), lambda v: nlp.side_jacobian(v, rows)),
                   (lambda v: nlp.disk_rows(v, disks), lambda v: nlp.disk_jacobian(v, disks))):
        numeric = central(f, zz)
        analytic = jac(zz)
        np.testing.assert_allclose(analytic, numeric.T if numeric.ndim == 2 else numeric,
                                   atol=1e-6 * (1 + np.abs(numeric).max()))


def _refine_in_daemon(queue):
    problem, roadmap, starts, targets = _two_pair_fleet()
    queue.put(refine_pairs(problem, roadmap, starts, targets).cost_matrix.tolist())


def test_refine_pairs_inside_a_daemonic_worker_runs_in_turn():
    # a multiprocessing.Pool worker is daemonic and may not start processes of its own
    import multiprocessing

    ctx = multiprocessing.get_context()
    queue = ctx.Queue()
    child = ctx.Process(target=_refine_in_daemon, args=(queue,), daemon=True)
    child.start()
    costs = queue.get(timeout=120)
    child.join(timeout=30)
    assert child.exitcode == 0
    problem, roadmap, starts, targets = _two_pair_fleet()
    assert costs == refine_pairs(problem, roadmap, starts, targets, workers=1).cost_matrix.tolist()


def test_a_user_control_set_without_the_fast_path_questions_falls_back_cleanly():
    class DelegatingBox:  # a user's set: everything a roadmap needs, not axis/radial limits
        def __init__(self):
            self._box = BoxControl((8.0, 8.0))

        def __getattr__(self, name):
            if name in ("axis_limits", "radial_limit"):
                raise AttributeError(name)
            return getattr(self._box, name)

    grid = Grid.from_spacing([[-50, 50], [-50, 50]], 5.0)
    problem = Problem(grid, 14.5, RotationWind(0.05), DelegatingBox(), TimeCost())
    target = np.array([42.0, 22.0])
    from windgraph.refine.collocation import casadi_available

    for method in ["chain", *(["casadi"] if casadi_available() else [])]:
        path = refine_path(problem, _roadmap(problem, target), [-40.0, -35.0], target,
                           options=RefineOptions(method=method))
        assert path.status is RefineStatus.FALLBACK
        assert path.reason is RefineReason.UNSUPPORTED


def test_an_error_raised_by_a_refinement_in_a_worker_is_raised_here():
    import os

    parent = os.getpid()

    def wind(p):  # fails in the worker processes only (a file a worker cannot read, say)
        if os.getpid() != parent:
            raise FileNotFoundError("the wind's file is missing")
        return np.stack([0.08 * p[..., 1], -0.08 * p[..., 0]], axis=-1)

    grid = Grid.from_spacing([[-100, 100], [-100, 100]], 10.0)
    problem = Problem(grid, 15.0, CallableWind(wind), BoxControl((10.0, 10.0)), TimeCost())
    starts = np.array([[-80.0, -10.0], [-80.0, 10.0]])
    targets = np.array([[70.0, 40.0], [40.0, -70.0]])
    roadmap = Roadmap.build(problem, grid.nearest_node(targets))
    from windgraph.refine.pool import processes_available

    if processes_available():  # (elsewhere the pairs run here, where the wind works)
        with pytest.raises(WindgraphError, match="'callable' raised FileNotFoundError: "
                                                 "the wind's file is missing"):
            refine_pairs(problem, roadmap, starts, targets, workers=2)


def test_refining_from_several_threads_at_once_neither_hangs_nor_crashes():
    # a fork while another thread is inside IPOPT would copy its held lock into the
    # workers; two threads sharing the built solvers would corrupt memory
    import threading

    problem, roadmap, starts, targets = _two_pair_fleet()
    expected = refine_pairs(problem, roadmap, starts, targets, workers=1).cost_matrix
    results: list = []

    def run(workers):
        results.append(refine_pairs(problem, roadmap, starts, targets,
                                    workers=workers).cost_matrix)

    for _ in range(3):
        threads = [threading.Thread(target=run, args=(w,), daemon=True) for w in (2, 1)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(timeout=120)
            assert not thread.is_alive()
    assert len(results) == 6 and all(np.array_equal(r, expected) for r in results)


# --- the next level's start: legs halved along their flights -------------------------------
def _fuel_rotation_problem(barriers=()) -> Problem:
    grid = Grid.from_spacing([[-120, 120], [-120, 120]], 10.0)
    return Problem(grid, 25.0, RotationWind(0.08), BoxControl((10.0, 10.0)), FuelCost(),
                   tuple(barriers))


def _on_circle(radius: float, angles) -> np.ndarray:
    angles = np.asarray(angles, dtype=float)
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def test_split_along_flow_halves_a_drift_chord_at_its_arc_midpoint():
    # w = 0.08 (x2, -x1) turns clockwise: a chord between two points of one circle, taken
    # clockwise, has the midpoint wind's direction, so the midpoint rule prices it as a
    # free drift. Halved at its midpoint, both halves must be powered; halved on the
    # circle (the flight's path), both stay free.
    problem = _fuel_rotation_problem()
    radius = 80.0
    x = _on_circle(radius, [1.2, 0.2, -0.9])  # two chords of 1 and 1.1 rad, clockwise
    wind, control, cost = problem.wind, problem.control, problem.cost
    assert chain_cost(x, wind, control, cost) == pytest.approx(0.0, abs=1e-9)
    assert chain_cost(solver.split(x), wind, control, cost) > 1.0
    halved = solver.split_along_flow(problem, x)
    np.testing.assert_array_equal(halved[::2], x)
    np.testing.assert_allclose(halved[1::2], _on_circle(radius, [0.7, -0.35]), atol=1e-6)
    assert chain_cost(halved, wind, control, cost) == pytest.approx(0.0, abs=1e-6)
    # a time cost keeps the midpoints (full airspeed on every leg: second-order gains)
    timed = dataclasses.replace(problem, cost=TimeCost())
    np.testing.assert_array_equal(solver.split_along_flow(timed, x), solver.split(x))


def test_split_along_flow_takes_the_first_crossing_of_a_drift_that_turns_on():
    # a chord of 3 rad passes near the centre, where the wind is weak: the midpoint rule
    # gives it 9 times the arc's duration, and its flight turns about 7 times round the
    # circle within the span searched, crossing the bisector at both of its ends
    problem = _fuel_rotation_problem()
    radius = 80.0
    x = _on_circle(radius, [1.6, -1.4])
    halved = solver.split_along_flow(problem, x)
    np.testing.assert_allclose(halved[1], _on_circle(radius, 0.1), atol=1e-6)
    assert chain_cost(halved, problem.wind, problem.control, problem.cost) == pytest.approx(
        0.0, abs=1e-6)


def test_split_along_flow_does_not_follow_a_flight_of_thousands_of_turns(monkeypatch):
    # a chord through the rotation's centre: its midpoint wind is nearly calm and along
    # it, so eq. 10 gives it a drift of 40,000 time units (3,200 radians of the
    # rotation); its flight is not integrated (that took minutes) and the leg is split at
    # its midpoint, while the drift chord beside it is still split on its flight's path
    problem = _fuel_rotation_problem()
    followed = []
    real = solver._bisector_crossings

    def spy(problem, a, *args):
        followed.append(a.copy())
        return real(problem, a, *args)

    monkeypatch.setattr(solver, "_bisector_crossings", spy)
    x = np.vstack([_on_circle(80.0, [1.2, 0.2]), [[-10.0, 0.01]], [[10.0, 0.01]]])
    halved = solver.split_along_flow(problem, x)
    assert len(followed) == 1 and not any(np.allclose(p, [-10.0, 0.01]) for p in followed[0])
    np.testing.assert_array_equal(halved[5], 0.5 * (x[2] + x[3]))  # the long leg: midpoint
    np.testing.assert_allclose(halved[1], _on_circle(80.0, 0.7), atol=1e-6)  # the arc


def test_split_along_flow_gives_up_a_flight_too_long_to_follow(monkeypatch):
    # a near calm whose gradient vanishes at the leg's midpoint: the turn test passes, and
    # eq. 10 gives the leg a drift of 2e5; following its flight took 105 s. The flights are
    # given up after FLOW_SPLIT_MAX_EVALUATIONS evaluations: the midpoint split
    grid = Grid.from_spacing([[-120, 120], [-120, 120]], 10.0)
    wind = ExpressionWind("1e-4 + 1e-3*x2**3", "-1e-3*x1**3")
    problem = Problem(grid, 25.0, wind, BoxControl((10.0, 10.0)), FuelCost(), ())
    x = np.array([[-10.0, 0.0], [10.0, 0.0]])
    monkeypatch.setattr(solver, "FLOW_SPLIT_MAX_EVALUATIONS", 2_000)
    np.testing.assert_array_equal(solver.split_along_flow(problem, x), solver.split(x))


def test_split_along_flow_is_the_midpoint_split_in_a_uniform_wind():
    # straight flights: they cross the bisector at the chord's midpoint, no cheaper
    problem = dataclasses.replace(_fuel_rotation_problem(), wind=UniformWind((3.0, -1.5)))
    x = np.array([[-50.0, -40.0], [10.0, -35.0], [30.0, 20.0], [-5.0, 60.0]])
    np.testing.assert_array_equal(solver.split_along_flow(problem, x), solver.split(x))


def test_split_along_flow_keeps_the_midpoint_where_the_flight_meets_a_barrier():
    radius = 80.0
    arc_midpoint = _on_circle(radius, 0.7)
    # a disk round the arc's midpoint, clear of the chord (whose sagitta is 9.4 here)
    problem = _fuel_rotation_problem([Circle(tuple(arc_midpoint), 3.0)])
    x = _on_circle(radius, [1.2, 0.2])
    assert not np.any(problem.barriers[0].segment_hits(x[:1], x[1:]))
    np.testing.assert_array_equal(solver.split_along_flow(problem, x), solver.split(x))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-110, 110), st.floats(-110, 110)), min_size=2,
                max_size=9),
       st.sampled_from([TimeCost(), FuelCost()]))
def test_split_along_flow_never_costs_more_than_the_midpoint_split(points, cost):
    # where it moves a new vertex it is because both halves cost less there, and the
    # halves stay in the domain: the next level starts no dearer than from split()
    problem = dataclasses.replace(_fuel_rotation_problem(), cost=cost)
    x = np.asarray(points, dtype=float)
    halved = solver.split_along_flow(problem, x)
    np.testing.assert_array_equal(halved[::2], x)
    assert np.all(problem.grid.contains(halved))
    by_leg = [chain_cost(halved[2 * k: 2 * k + 3], problem.wind, problem.control, cost)
              for k in range(len(x) - 1)]
    at_midpoints = [chain_cost(solver.split(x)[2 * k: 2 * k + 3], problem.wind,
                               problem.control, cost) for k in range(len(x) - 1)]
    for ours, theirs in zip(by_leg, at_midpoints, strict=True):
        assert ours <= theirs or (math.isinf(ours) and math.isinf(theirs))


@pytest.mark.needs_casadi
def test_paper_fuel_levels_start_where_the_coarser_one_ended():
    # UAV 3 to its target in the paper's fuel example: a 16-leg chain of long drifts.
    # Halved at the legs' midpoints it cost 64.9 against 12.80, and the 32-leg NLP ended
    # at 13.72, 7 % above the coarser level (the 64-leg one came back to 12.801)
    from windgraph.io.scenario import load_scenario
    from windgraph.optimal import optimal_path

    scenario = load_scenario(EXAMPLES / "fuel_s1.toml")
    problem, fleet = scenario.problem, scenario.require_fleet()
    start, target = fleet.starts[2], fleet.targets[2]
    roadmap = _roadmap(problem, target)
    refined = refine_path(problem, roadmap, start, target, options=RefineOptions())
    assert refined.status is RefineStatus.REFINED
    costs = [cost for _, cost in refined.levels]
    assert all(finer <= coarser * (1 + 1e-9) for coarser, finer in itertools.pairwise(costs))
    assert refined.cost <= optimal_path(problem, start, target).cost * (1 + 1e-4)
    # its last doubling gained less than rtol; stopped at 32 legs with an rtol no doubling
    # meets, or at its first level, it says that it did not converge
    assert refined.converged and refined.to_dict()["converged"] is True
    for options in (RefineOptions(max_segments=32, rtol=1e-12),
                    RefineOptions(max_segments=16)):
        stopped = refine_path(problem, roadmap, start, target, options=options)
        assert stopped.status is RefineStatus.REFINED and not stopped.converged


@pytest.mark.needs_casadi
def test_a_ceiling_stops_the_levels_at_the_first_that_costs_more():
    # refine_pairs' rounds in full give each pair the cost above which no assignment near
    # the best uses it: the refinement, going on from the screening's chain, stops there
    problem = _rotation_problem(ROT, cost=FuelCost(), barriers=(WEDGE,))
    start, target = np.array([60.0, 0.0]), np.array([-60.0, 20.0])
    roadmap = _roadmap(problem, target)
    coarse = refine_path(problem, roadmap, start, target,
                         options=RefineOptions(max_segments=16), _screening=True)
    assert coarse.status is RefineStatus.REFINED and len(coarse.levels) == 1
    fine = RefineOptions(rtol=1e-12)  # every level to max_segments (64 legs)
    full = refine_path(problem, roadmap, start, target, options=fine, _resume=coarse)
    assert [legs for legs, _ in full.levels] == [16, 32, 64]
    capped = refine_path(problem, roadmap, start, target, options=fine, _resume=coarse,
                         _ceiling=0.5 * coarse.cost)
    assert capped.levels == full.levels[:2] and not capped.converged
    loose = refine_path(problem, roadmap, start, target, options=fine, _resume=coarse,
                        _ceiling=2.0 * coarse.cost)
    assert loose.levels == full.levels and loose.cost == full.cost


@pytest.mark.needs_casadi
def test_a_pair_whose_graph_path_is_under_its_ceiling_is_not_ruled_out():
    # found by an adversarial review: stopped at 32 legs at 117.7, this pair's chain was
    # entered above its graph path (89.6, a fallback), which kept it out of the optimal
    # assignment (4.9 % dearer in all); the ceiling applies only where the seed is dearer
    problem = Problem(Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21)),
                      10 * math.sqrt(2), RotationWind(0.05), BoxControl((10.0, 10.0)),
                      FuelCost(), (WEDGE, Circle((0.0, -20.0), 25.0), Polygon.create(
                          [[-40.0, 30.0], [-10.0, 30.0], [-10.0, 70.0], [-40.0, 70.0]])))
    start, target = np.array([-57.1, -71.9]), np.array([66.9, 59.1])
    roadmap = _roadmap(problem, target)
    coarse = refine_path(problem, roadmap, start, target,
                         options=RefineOptions(max_segments=16), _screening=True)
    ceiling = 100.0
    assert coarse.seed_cost < ceiling
    refined = refine_path(problem, roadmap, start, target, _resume=coarse, _ceiling=ceiling)
    assert refined.stopped is not RefineReason.RULED_OUT
    assert refined.cost <= refined.seed_cost < ceiling


# --- the domain's edges: a drift along one must not bow out of the domain -----------------
def test_edges_at_risk_where_a_drift_bows_out_of_the_domain():
    problem = _fuel_rotation_problem()
    problem = dataclasses.replace(problem, grid=Grid.from_spacing([[-100, 100], [-100, 100]],
                                                                  10.0))
    extent = 200.0
    # a chord of the circle of radius 110 along the bottom edge, taken clockwise (with
    # the flow): a free drift by its midpoint wind, whose arc reaches y = -110
    half = math.sqrt(110.0**2 - 100.0**2)
    along_edge = np.array([[half, -100.0], [-half, -100.0]])
    (bottom,) = solver._edges_at_risk(problem, along_edge, extent, 1.0)
    np.testing.assert_array_equal(bottom.vertices,
                                  outside_pieces(problem.grid.bounds)[2].vertices)
    # a chord of the circle of radius 90 below the top edge: its arc bows up to y = 90
    high = math.sqrt(90.0**2 - 40.0**2)
    assert solver._edges_at_risk(problem, np.array([[-40.0, high], [40.0, high]]), extent,
                                 1.0) == []


@pytest.mark.needs_casadi  # fuel in this wind: SLSQP alone meets its iteration limit
def test_refined_fuel_flight_along_the_domain_edge_stays_in_the_domain():
    # a turning wind whose free drift circles leave the domain: the chain laid a 103-long
    # leg along the bottom edge, priced as a free drift by its midpoint wind, while the
    # drift bowed 17 out of the domain: 2 % below the converged cost at 64 legs, and the
    # refined flight left the domain by 0.97
    from windgraph.io.scenario import scenario_from_dict
    from windgraph.planner import fly, plan_fleet

    raw = {"domain": {"bounds": [[-100, 100], [-100, 100]]},
           "grid": {"nodes": [21, 21], "radius": 25.0},
           "wind": {"kind": "expression", "w1": "0.06*x2 + 2", "w2": "-0.06*x1"},
           "control": {"kind": "disk", "speed": 10.0}, "cost": {"kind": "fuel"},
           "barrier": [{"kind": "polygon", "vertices": [
               [-49.851, 13.508], [-55.268, 9.86], [-46.356, 2.933], [-43.593, -2.439],
               [-41.822, 1.634], [-39.928, 6.308]]}],
           "fleet": {"starts": [[6.535, 84.491]], "targets": [[-32.11, 77.638]]},
           "simulation": {"dt": 0.01}}
    plan = plan_fleet(scenario_from_dict(raw), refine=True)
    (path,) = plan.refined
    assert path.status is RefineStatus.REFINED
    problem = plan.scenario.problem
    assert solver._edges_at_risk(problem, path.positions, 200.0, 1.0) == []
    (uav,) = fly(plan).to_dict()["uavs"]
    assert uav["arrived"] and uav["domain_excursion"] <= 1e-3
    assert uav["realised_cost"] == pytest.approx(path.cost, rel=1e-3)


def _rotation_flight(omega: float, a, u, duration: float) -> np.ndarray:
    """Closed form of ``p' = omega (x2, -x1) + u`` from ``a`` after ``duration``."""
    from scipy.linalg import expm

    spin = np.array([[0.0, omega], [-omega, 0.0]])
    turn = expm(spin * duration)
    return turn @ a + np.linalg.solve(spin, (turn - np.eye(2)) @ u)


def test_leg_flight_misses_match_the_rotations_closed_form():
    # the drift chord of 1 rad on the circle of radius 80 (clockwise, as the wind turns):
    # eq. 10 gives it T = 2 tan(1/2) / omega, so its flight turns 2 tan(1/2) = 1.0926 rad
    # and overshoots the chord's end by 2 R sin(0.0926 / 2) = 7.40; the powered legs'
    # flights are the rotation's closed form
    problem = _fuel_rotation_problem()
    x = np.vstack([_on_circle(80.0, [1.2, 0.2]), [[0.0, -60.0]], [[-70.0, -70.0]]])
    misses = solver.leg_flight_misses(problem, x)
    overshoot = 2 * math.tan(0.5) - 1.0
    assert misses[0] == pytest.approx(2 * 80.0 * math.sin(overshoot / 2), rel=1e-6)
    mid = 0.5 * (x[:-1] + x[1:])
    from windgraph.model.edge_costs import solve_segments

    legs = solve_segments(np.diff(x, axis=0), problem.wind(mid), problem.control,
                          problem.cost, mid)
    for k in (1, 2):
        end = _rotation_flight(0.08, x[k], legs.control[k], legs.duration[k])
        assert misses[k] == pytest.approx(np.hypot(*(end - x[k + 1])), rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(solver.leg_flight_misses(problem, x, np.array([2, 0])),
                               misses[[2, 0]], rtol=1e-6)
    # the drift chord alone: its chord is no drift (examined), the miss over its length
    chord = np.hypot(*(x[1] - x[0]))
    assert solver.flight_miss_ratio(problem, x[:2]) == pytest.approx(
        2 * 80.0 * math.sin(overshoot / 2) / chord, rel=1e-6)
    np.testing.assert_allclose(solver.leg_gradients(problem, x), 0.08, rtol=1e-12)


def test_a_chain_on_a_tailwinds_crests_is_examined_and_misses():
    # w = (5 cos(2 pi x1 / 10), 0), time: a chain of legs 10 long whose midpoints sit on
    # the crests is priced at 170 / 15 = 11.33, while flying along x1 at full airspeed takes
    # 170 / sqrt(10^2 - 5^2) = 19.63. The gradient vanishes at the legs' ends and
    # midpoints (not at their quarter points), and each leg's flight falls short of its end
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21))
    wind = ExpressionWind(f"5*cos({2 * np.pi / 10}*x1)", "0")
    problem = Problem(grid, 15.0, wind, DiskControl(10.0), TimeCost(), ())
    x = np.stack([np.arange(-85.0, 86.0, 10.0), np.zeros(18)], axis=-1)
    assert chain_cost(x, wind, problem.control, problem.cost) == pytest.approx(170 / 15)
    assert chain_cost(solver.subdivide(x, 17 * 64), wind, problem.control,
                      problem.cost) == pytest.approx(170 / math.sqrt(75), rel=1e-3)
    np.testing.assert_allclose(solver.leg_gradients(problem, x), 5 * 2 * np.pi / 10)
    assert solver.flight_miss_ratio(problem, x) > solver.FLIGHT_MISS_RTOL
    # the same legs in a uniform wind: priced exactly, nothing examined
    still = dataclasses.replace(problem, wind=UniformWind((5.0, 0.0)))
    assert solver.flight_miss_ratio(still, x) == 0.0


def test_leg_flight_misses_in_a_uniform_wind_and_on_legs_that_cannot_be_flown():
    grid = Grid.from_spacing([[-100, 100], [-100, 100]], 10.0)
    uniform = Problem(grid, 25.0, UniformWind((20.0, 0.0)), BoxControl((10.0, 10.0)),
                      FuelCost(), ())
    x = np.array([[-50.0, 0.0], [50.0, 10.0], [90.0, 20.0], [0.0, 20.0]])
    misses = solver.leg_flight_misses(uniform, x)
    # a uniform wind flies each leg as priced, but the last leg runs against a wind twice
    # the airspeed: no control flies it
    np.testing.assert_allclose(misses[:2], 0.0, atol=1e-6)
    assert misses[2] == np.inf
    assert solver.flight_miss_ratio(uniform, x[:3]) == 0.0  # priced exactly: not examined
    # a chord through the rotation's centre, priced at its nearly calm midpoint as a
    # drift of thousands of radians, is not flown: it is mispriced
    rotation = _fuel_rotation_problem()
    through = np.array([[-10.0, 0.01], [10.0, 0.01]])
    assert solver.leg_flight_misses(rotation, through)[0] == np.inf
    assert solver.flight_miss_ratio(rotation, through) == np.inf
    assert solver.flight_miss_ratio(rotation, through[:1]) == 0.0
    # a repeated vertex (a leg of no length) is not examined
    assert solver.flight_miss_ratio(uniform, x[[0, 1, 1]]) == 0.0


@pytest.mark.needs_casadi
def test_a_refined_path_whose_legs_fly_elsewhere_is_bounded_or_falls_back(monkeypatch):
    """The rotation's fuel path drifts on chords whose flights miss their ends by a few
    hundredths of a leg (trusted). Were that over FLIGHT_MISS_RTOL, the estimate would
    not be what flying it costs: the pair is optimised again with every leg's turn by
    the wind's gradient bounded (here still at the closed-form optimum), and falls back
    to the graph path, saying why, when that does not fly as priced either."""
    problem = _rotation_problem(ROT, cost=FuelCost())
    start, target = np.array([60.0, 0.0]), np.array([-60.0, 20.0])
    roadmap = _roadmap(problem, target)
    bound = abs(np.hypot(*target) - np.hypot(*start))  # as in the drift test above
    refined = refine_path(problem, roadmap, start, target)
    assert refined.status is RefineStatus.REFINED and "bounded" not in refined.method
    ratio = solver.flight_miss_ratio(problem, refined.positions)
    assert 0.0 < ratio < solver.FLIGHT_MISS_RTOL
    monkeypatch.setattr(solver, "FLIGHT_MISS_RTOL", 0.5 * ratio)
    capped = refine_path(problem, roadmap, start, target)
    assert capped.status is RefineStatus.REFINED
    assert f"bounded by {solver.LEG_TURN_CAP:g} rad" in capped.method
    assert solver.flight_miss_ratio(problem, capped.positions) <= 0.5 * ratio
    assert capped.cost == pytest.approx(bound, rel=OPTIMUM_RTOL)
    gradient = solver.leg_gradients(problem, capped.positions)  # the rotation's 0.08
    durations = np.diff(capped.times)
    assert np.all(gradient * durations <= 2 * solver.LEG_TURN_CAP)
    monkeypatch.setattr(solver, "FLIGHT_MISS_RTOL", -1.0)  # no chain flies as priced
    kept = refine_path(problem, roadmap, start, target)
    assert kept.status is RefineStatus.FALLBACK and kept.reason is RefineReason.MISPRICED
    assert kept.cost == kept.seed_cost == pytest.approx(kept.graph_cost)
    assert "misses its end by" in kept.method
    assert kept.to_dict()["reason"] == "mispriced"


@pytest.mark.needs_casadi
def test_a_chain_below_its_certified_bound_is_optimised_again_or_falls_back(monkeypatch):
    """An adversarial review's case: fuel in an anticlockwise rotation round a square. The
    chain's long chords pass under the square's corner nearer the centre than their ends,
    and eq. 10 prices their ends' radii only: 23.10, below the route bound 24.08 (which no
    trajectory beats), and flown it cut through the corner by 0.40. Below its bound it is
    optimised again with every leg's turn bounded: 24.19, flown 24.19 round the corner;
    and where even that is below, the pair falls back to the graph path, saying why."""
    from windgraph.refine.bounds import route_bound

    square = Polygon.create([(-53.745, -57.0), (-29.892, -57.0), (-29.892, -16.456),
                             (-53.745, -16.456)])
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21))
    problem = Problem(grid, 15.0, RotationWind(-0.048787), BoxControl((10.0, 10.0)),
                      FuelCost(), (square,))
    start, target = np.array([-3.35, 39.21]), np.array([45.34, 27.61])
    roadmap = _roadmap(problem, target)
    bound = route_bound(problem, start, target)
    assert 24.0 < bound < 24.2 and bound > api.lower_bound(problem, start, target) + 10
    refined = refine_path(problem, roadmap, start, target)
    assert refined.status is RefineStatus.REFINED
    assert bound <= refined.cost <= bound * 1.01
    assert "below the pair's certified lower bound" in refined.method
    assert refined.lower_bound == pytest.approx(bound)
    # without the bound, the mispriced chain is kept
    monkeypatch.setattr(api, "route_bound", api.lower_bound)
    unbounded = refine_path(problem, roadmap, start, target)
    assert unbounded.status is RefineStatus.REFINED and unbounded.cost < 0.97 * bound
    # and were the bounded chain still below (the bound raised), it falls back
    monkeypatch.setattr(api, "route_bound", lambda *_: 1.05 * bound)
    kept = refine_path(problem, roadmap, start, target)
    assert kept.status is RefineStatus.FALLBACK and kept.reason is RefineReason.MISPRICED
    assert "below the pair's certified lower bound" in kept.method
    assert kept.cost == kept.seed_cost  # the graph path with the exact ends


@pytest.mark.needs_casadi
def test_the_screenings_coarse_chains_are_not_checked_for_mispricing(monkeypatch):
    # with any miss too much, the pairs refined in full fall back (but those no leg of
    # which the wind turns enough to be flown), while the screening's coarse chains (not
    # flown) are not checked: the coarse pass keeps them, and a pair left coarse stays
    # refined
    problem = _rotation_problem(ROT, cost=FuelCost(), barriers=(WEDGE,))
    starts = np.array([[-100.0, -10.0], [60.0, 0.0]])
    targets = np.array([[90.0, 50.0], [-60.0, 20.0]])
    roadmap = Roadmap.build(problem, problem.grid.nearest_node(targets))
    monkeypatch.setattr(solver, "FLIGHT_MISS_RTOL", 0.0)
    checked = []
    real = solver.flight_miss_ratio

    def spy(problem, x):
        checked.append(len(x) - 1)
        return real(problem, x)

    monkeypatch.setattr("windgraph.refine.api.flight_miss_ratio", spy)
    capped_from_seeds = []
    real_grow = api._grow

    def grow(*args):
        capped_from_seeds.append(args[9])  # turn_cap
        return real_grow(*args)

    monkeypatch.setattr(api, "_grow", grow)
    pairs = refine_pairs(problem, roadmap, starts, targets, workers=1)
    assert checked and min(checked) > RefineOptions().initial_segments
    # a pair that fails goes back to its seeds under the bound, not to its screening
    # chain (a pair refined alone found 9.88 where that fell back at 64.9)
    assert solver.LEG_TURN_CAP in capped_from_seeds
    for pair, path in pairs.paths.items():
        if pair in pairs.coarse:
            assert path.status is RefineStatus.REFINED
        elif path.status is RefineStatus.REFINED:
            assert real(problem, path.positions) == 0.0
        else:
            assert path.reason is RefineReason.MISPRICED
    assert any(path.reason is RefineReason.MISPRICED for path in pairs.paths.values())


def test_a_mispriced_refinement_of_the_visibility_path_keeps_it_only_if_it_flies(
        monkeypatch):
    # the pair of test_a_pair_the_roadmap_cannot_join_is_refined_from_the_visibility_graph
    # with the flight check made to reject the refined chain (and, second, the
    # visibility graph's path too): the path kept, or none
    grid = Grid.from_bounds([[-50, 50], [-50, 50]], (11, 11))
    problem = Problem(grid, 15.0, UniformWind((-4.7, 7.0)), DiskControl(8.0), FuelCost(), ())
    start, target = np.array([-28.6, -44.2]), np.array([-15.1, -3.0])
    roadmap = _roadmap(problem, target)

    def refined_chains_only(problem, x):
        return 1.0 if len(x) - 1 >= RefineOptions().initial_segments else 0.0

    monkeypatch.setattr("windgraph.refine.api.flight_miss_ratio", refined_chains_only)
    kept = refine_path(problem, roadmap, start, target)
    assert math.isinf(kept.graph_cost) and kept.seed is SeedKind.VISIBILITY
    assert kept.status is RefineStatus.FALLBACK and kept.reason is RefineReason.MISPRICED
    assert kept.cost == kept.seed_cost and kept.segments == 0
    monkeypatch.setattr("windgraph.refine.api.flight_miss_ratio", lambda problem, x: 1.0)
    none = refine_path(problem, roadmap, start, target)
    assert none.status is RefineStatus.UNREACHABLE and math.isinf(none.cost)
    assert "misses its end by 1 of the leg" in none.method


def test_a_wind_undefined_outside_the_domain_is_refined_from_its_edge():
    # a start on the domain's edge and a wind that is NaN just outside it: the flight
    # check's gradient probes stay inside (they made the refinement raise)
    grid = Grid.from_bounds([[-100, 100], [-100, 100]], (21, 21))
    start, target = np.array([100.0, 0.0]), np.array([-80.0, 20.0])
    wind = ExpressionWind("0.5*sqrt(100 - x1)", "0.05*x1")
    problem = Problem(grid, 15.0, wind, DiskControl(10.0), TimeCost(), ())
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.status is RefineStatus.REFINED
    assert math.isfinite(refined.cost) and refined.cost < refined.graph_cost
    assert np.all(np.isfinite(solver.leg_gradients(problem, refined.positions)))


@pytest.mark.parametrize("backend", ["slsqp", pytest.param("casadi",
                                                        marks=pytest.mark.needs_casadi)])
def test_the_turn_bound_never_falls_below_the_least_duration(monkeypatch, backend):
    # a start with one leg of 2e14 (and the mean duration with it) gave every leg an upper
    # bound of 2.5e-14 (scaled), below the lower one, and IPOPT raised "ill-posed problem"
    problem = _fuel_rotation_problem()
    x = solver.subdivide(np.array([[60.0, 0.0], [-60.0, 20.0]]), 16)
    monkeypatch.setattr(solver, "leg_gradients",
                        lambda problem, x: np.full(len(x) - 1, 1e30))
    extent, center = problem.grid.extent, problem.grid.bounds.mean(axis=1)
    out = solver._solve_level(problem, [], x, RefineOptions(), extent, center, backend,
                              solver.LEG_TURN_CAP)
    assert out[2] in (solver._Outcome.OK, solver._Outcome.FAILED)


# --- legs that do not resolve the wind ------------------------------------------------------
def test_the_resolution_cap_defaults_and_triggers():
    options = RefineOptions()
    assert options.resolve_cap == 8 * options.max_segments == 512
    assert RefineOptions(max_segments=1024).resolve_cap == 4096  # the limit
    assert RefineOptions(resolve_segments=64).resolve_cap == 64  # off
    cap = solver.segment_cap
    # the doubling to max_segments changed the cost by 12 %: the legs do not resolve it
    assert cap([(16, 10.0), (32, 12.8), (64, 14.4)], options) == 512
    # and stays so beyond it while the levels gain rtol
    assert cap([(16, 10.0), (32, 12.8), (64, 14.4), (128, 14.86), (256, 14.97)],
               options) == 512
    # converging (0.1 % at 64 legs), or a large change before max_segments only
    assert cap([(16, 10.0), (32, 12.8), (64, 12.81)], options) == 64
    assert cap([(16, 10.0), (32, 12.8)], options) == 64
    # a first level above max_segments (a seed with many legs) is no doubling
    assert cap([(128, 10.0)], options) == 64
    # SLSQP alone (no CasADi) stops at max_segments
    assert cap([(16, 10.0), (32, 12.8), (64, 14.4)], options, "slsqp") == 64
    # rounding on a chain of free drifts (fuel) is no change: below the floor
    drifts = [(16, 1.1e-14), (32, 1.3e-14), (64, 2.2e-14)]
    assert cap(drifts, options) == 512 and cap(drifts, options, floor=2e-4) == 64
    assert cap([(16, 10.0), (32, 12.8), (64, 14.4)], options, floor=2e-4) == 512
    assert solver.self_converged(np.inf, [(64, 14.4)], options)  # one level at the cap
    assert not solver.self_converged(12.8, [(16, 10.0), (32, 12.8), (64, 14.4)], options)
    assert solver.self_converged(14.4, [(32, 12.8), (64, 14.4), (128, 14.4001)], options)


def _oscillating_tailwind() -> tuple[Problem, np.ndarray, np.ndarray, float]:
    """Time in a tailwind ``3 + 5 cos(2 pi x1 / 22.5)`` along the route (8 periods):
    ``dx1/dt <= w1(x1) + 10`` for any path, and the straight line attains it, so the
    least time is ``int dx1 / (13 + 5 cos(k x1)) = 180 / sqrt(13^2 - 5^2) = 15``."""
    grid = Grid.from_bounds([[0, 200], [0, 100]], (41, 21))
    wind = ExpressionWind("3 + 5*cos(2*pi*x1/22.5)", "0")
    problem = Problem(grid, 12.0, wind, BoxControl((10.0, 10.0)), TimeCost())
    return problem, np.array([10.0, 50.0]), np.array([190.0, 50.0]), 15.0


@pytest.mark.needs_casadi
def test_levels_go_on_where_the_legs_do_not_resolve_the_wind():
    problem, start, target, best = _oscillating_tailwind()
    roadmap = _roadmap(problem, target)
    # the roadmap's 12-long edges sample the crests: its estimate is 4 % low
    assert roadmap.cost(problem.grid.nearest_node(start),
                        problem.grid.nearest_node(target)) < 0.96 * best
    refined = refine_path(problem, roadmap, start, target)
    assert refined.status is RefineStatus.REFINED and refined.seed is SeedKind.GRAPH
    legs = [n for n, _ in refined.levels]
    assert legs[-1] == refined.segments == 512 and legs == [16 * 2**k for k in range(6)]
    # coarse chains place their midpoints on the crests: the levels rise to the optimum
    costs = [c for _, c in refined.levels]
    assert costs[0] < 0.7 * best and np.all(np.diff(costs) > 0)
    assert abs(refined.cost / best - 1) < OPTIMUM_RTOL
    assert not refined.converged  # the last doubling still gained 0.17 %
    # more than the graph path's estimate, less than that path with its legs cut as
    # finely (so no fallback: the two compared at one resolution)
    assert refined.cost > refined.seed_cost
    # without the extra levels the estimate stops 4 % low, at 64 legs
    capped = refine_path(problem, roadmap, start, target,
                         options=RefineOptions(resolve_segments=64))
    assert capped.segments == 64 and capped.cost < 0.97 * best


@pytest.mark.needs_casadi
def test_refine_pairs_goes_on_only_for_the_pairs_an_assignment_uses():
    problem, start, target, best = _oscillating_tailwind()
    near = np.array([55.0, 50.0])  # 6 periods from the target: 135 / 12 = 11.25
    pairs = refine_pairs(problem, _roadmap(problem, target), [start, near], [target])
    far, close = pairs.paths[(0, 0)], pairs.paths[(1, 0)]
    assert close.segments == 512 and abs(close.cost / 11.25 - 1) < OPTIMUM_RTOL
    # the other UAV is dearer at 32 legs already (its ceiling: refined no further; 4 % low
    # at 64)
    assert far.segments == 32 and far.stopped is RefineReason.RULED_OUT
    assert close.cost < far.cost < best and (0, 0) in pairs.coarse
    assert np.argmin(pairs.cost_matrix[:, 0]) == 1


@pytest.mark.needs_casadi
def test_free_drifts_do_not_call_for_more_legs():
    # fuel along the tailwind: the wind carries the UAV to the target for free, and the
    # levels' costs are rounding (1e-14): no doubling changes them by anything
    problem, start, target, _ = _oscillating_tailwind()
    problem = dataclasses.replace(problem, cost=FuelCost())
    refined = refine_path(problem, _roadmap(problem, target), start, target)
    assert refined.segments <= 64 and all(n <= 64 for n, _ in refined.levels)
    assert refined.cost < 1e-9


def test_a_wind_not_finite_between_the_nodes_is_named():
    """A callable wind that is nan on a strip between the nodes passes the roadmap's
    check (nodes and edge midpoints); the refinement raised numpy's LinAlgError."""
    from windgraph import CallableWind, DiskControl, Grid, Polygon, Problem, Roadmap, TimeCost
    from windgraph.refine import refine_path

    def wind(p):
        out = np.broadcast_to(np.array([4.0, -2.0]), p.shape).copy()
        out[np.abs(p[..., 0] - 33.3) < 0.2] = np.nan
        return out

    grid = Grid.from_bounds([[0.0, 100.0], [0.0, 100.0]], (21, 21))
    box = Polygon.create([[40, 20], [60, 20], [60, 80], [40, 80]])
    problem = Problem(grid, 7.5, CallableWind(wind), DiskControl(10.0), TimeCost(), (box,))
    roadmap = Roadmap.build(problem, [int(grid.nearest_node(np.array([90.0, 50.0])))])
    with pytest.raises(WindgraphError, match=r"the wind is not finite near \(33\.\d+"):
        refine_path(problem, roadmap, [10, 50], [90, 50])


def test_option_types_and_the_not_better_message():
    """numpy float scalars are numbers like numpy integers; screen='no' was taken as true;
    a fallback said "costs 7.59907 > 7.59907" (they differ in later digits)."""
    from windgraph.refine import RefineOptions
    from windgraph.refine.api import _digits_apart

    options = RefineOptions(rtol=np.float32(1e-3))
    assert type(options.rtol) is float and options.rtol == pytest.approx(1e-3)
    with pytest.raises(WindgraphError, match="rtol"):
        RefineOptions(rtol=np.bool_(True))
    assert _digits_apart(7.599071234, 7.599074321) == 7
    assert f"{7.599071234:.7g} > {7.599074321:.7g}" == "7.599071 > 7.599074"
    assert _digits_apart(3.0, 4.0) == 6 and _digits_apart(1.0, 1.0 + 2**-52) == 17

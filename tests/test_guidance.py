"""The eq. 11 guidance law: ground track, straight flights in uniform wind, status codes.

In a uniform wind with no barrier everything has a closed form: the commanded ground
velocity ``w + u*`` points at the aim point, and along a grid-stencil direction the
time-optimal path is the straight segment, flown at the ground speed of
:func:`windgraph.model.edge_costs.solve_segments` on the whole segment.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ENGINES

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    FuelCost,
    Grid,
    HalfPlanes,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    UniformWind,
    WindgraphError,
    solve_segments,
)
from windgraph.online.guidance import FleetGuidance, GuidanceStatus, guidance_velocity
from windgraph.online.simulation import REASONS, simulate

#: Direction of the ground track against the direction to the aim point: |sin| of the
#: angle between them, rounding only (u* = d/dt - w, then w + u* re-assembled).
ANGLE_ATOL = 1e-9
#: Flight position off the straight line (length units): a straight flight in a uniform
#: wind with a constant control is exact up to rounding (positions of magnitude ~10).
LATERAL_ATOL = 1e-9
#: Roadmap estimate of a straight path (a sum of collinear edges) against the closed
#: form on the whole segment: rounding of a sum of <= 32 terms.
ESTIMATE_RTOL = 1e-12

WIND = (1.0, 0.5)
BOUNDS = [[0.0, 10.0], [0.0, 10.0]]
GRID = Grid.from_bounds(BOUNDS, (41, 41))  # s = 0.25
RADIUS = 0.6  # stencil up to (2, 1) s: directions (1,0), (1,1), (2,1), (1,2) and mirrors

CONTROLS = {"disk": DiskControl(3.0), "box": BoxControl((3.0, 3.0))}
COSTS = {"time": TimeCost(), "fuel": FuelCost()}


def uniform_problem(control, cost, barriers=()) -> Problem:
    return Problem(GRID, RADIUS, UniformWind(WIND), control, cost, tuple(barriers))


def sin_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return np.abs(cross) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


@pytest.fixture(scope="module")
def roadmaps():
    """Roadmaps of the uniform-wind problems toward three targets (one off the grid)."""
    targets = np.array([[8.0, 2.0], [1.0, 9.0], [5.1, 4.9]])
    out = {}
    for cname, control in CONTROLS.items():
        for kname, cost in COSTS.items():
            problem = uniform_problem(control, cost)
            out[cname, kname] = problem, Roadmap.build(problem, GRID.nearest_node(targets))
    return targets, out


# --- the ground track ---------------------------------------------------------------------
@pytest.mark.parametrize("control", CONTROLS)
@pytest.mark.parametrize("cost", COSTS)
@pytest.mark.parametrize("mode", ["nearest", "waypoint"])
def test_ground_track_points_at_the_aim(roadmaps, control, cost, mode):
    targets, maps = roadmaps
    problem, roadmap = maps[control, cost]
    rng = np.random.default_rng(3)
    m = 600
    p = rng.uniform(0.0, 10.0, (m, 2))
    tgt = targets[rng.integers(0, len(targets), m)]
    guide = FleetGuidance(problem, roadmap, tgt, mode=mode)
    cmd = guide(p)
    final = np.hypot(*(tgt - p).T) <= GRID.mesh_size
    np.testing.assert_array_equal(cmd.status, np.where(final, 1, 0))
    ground = np.asarray(WIND) + cmd.velocity
    to_aim = cmd.aim - p
    assert np.all(sin_angle(ground, to_aim) <= ANGLE_ATOL)
    assert np.all((ground * to_aim).sum(axis=1) > 0), "flying away from the aim point"
    assert np.all(problem.control.contains(cmd.velocity))
    # the aim: the target on final approach, else the roadmap's next hop P[a, b]
    np.testing.assert_array_equal(cmd.aim[final], tgt[final])
    np.testing.assert_array_equal(cmd.waypoint[final], -1)
    a = GRID.nearest_node(p)
    np.testing.assert_array_equal(cmd.node, a)
    hop = roadmap.next_node(a, GRID.nearest_node(tgt))
    np.testing.assert_array_equal(cmd.waypoint[~final], hop[~final])
    np.testing.assert_allclose(cmd.aim[~final], GRID.coordinates(hop[~final]), rtol=0, atol=0)
    if cost == "time":  # time-optimal: full thrust (on the control set's boundary)
        if control == "disk":
            np.testing.assert_allclose(np.hypot(*cmd.velocity.T), 3.0, rtol=1e-12)
        else:
            np.testing.assert_allclose(np.abs(cmd.velocity).max(axis=1), 3.0, rtol=1e-12)


def test_ground_speed_is_the_closed_form(roadmaps):
    """Time cost: |w + u*| is the ground speed of eq. 10 on the segment p -> aim."""
    targets, maps = roadmaps
    problem, roadmap = maps["disk", "time"]
    rng = np.random.default_rng(4)
    p = rng.uniform(0.0, 10.0, (200, 2))
    tgt = targets[rng.integers(0, len(targets), 200)]
    cmd = FleetGuidance(problem, roadmap, tgt, mode="nearest")(p)
    d = cmd.aim - p
    sol = solve_segments(d, np.broadcast_to(WIND, d.shape), problem.control, problem.cost)
    np.testing.assert_allclose(np.hypot(*(WIND + cmd.velocity).T),
                               np.hypot(*d.T) / sol.duration, rtol=1e-12)


# --- straight flights -------------------------------------------------------------------
# (start, target) on grid nodes, along stencil directions (1,0), (-1,-1), (2,-1), (1,2),
# (0,-1): the target is reached by collinear edges.
LINES = np.array([
    [[1.0, 1.0], [9.0, 1.0]],
    [[9.0, 9.0], [1.0, 1.0]],
    [[2.0, 8.0], [9.0, 4.5]],
    [[1.0, 0.5], [4.5, 7.5]],
    [[8.0, 9.5], [8.0, 0.5]],
])


@pytest.fixture(scope="module")
def straight():
    problem = uniform_problem(DiskControl(3.0), TimeCost())
    roadmap = Roadmap.build(problem, GRID.nearest_node(LINES[:, 1]))
    return problem, roadmap


@pytest.mark.parametrize(("engine", "dt"), [
    pytest.param("numba", 1e-3, marks=pytest.mark.needs_numba), ("numpy", 1e-2)])
def test_straight_flight_time_is_the_closed_form(straight, engine, dt):
    problem, roadmap = straight
    starts, targets = LINES[:, 0], LINES[:, 1]
    sol = solve_segments(targets - starts, np.broadcast_to(WIND, starts.shape),
                         problem.control, problem.cost)
    tol = 1e-3 * GRID.mesh_size  # the default arrival tolerance
    result = simulate(problem, roadmap, starts, targets, dt=dt, engine=engine)
    ground_speed = np.hypot(*(targets - starts).T) / sol.duration
    #: The flight ends once within ``tol`` of the target (interpolated along the last
    #: step), so it may stop up to tol short: tol / ground speed early; plus rounding.
    time_atol = tol / ground_speed + 1e-9
    for f in result.flights:
        i = f.uav
        assert f.arrived, f.reason
        np.testing.assert_allclose(f.estimated_cost, sol.cost[i], rtol=ESTIMATE_RTOL)
        assert abs(f.time - sol.duration[i]) <= time_atol[i]
        assert f.realised_cost == f.time
        assert np.hypot(*(f.final_position - targets[i])) <= tol * (1 + 1e-9)
        # the straight line: no lateral excursion, and the length is |T - I| (less <= tol)
        d = targets[i] - starts[i]
        normal = np.array([-d[1], d[0]]) / np.hypot(*d)
        lateral = np.abs((f.trajectory.positions - starts[i]) @ normal)
        assert lateral.max() <= LATERAL_ATOL
        assert abs(f.path_length - np.hypot(*d)) <= tol + 1e-9


def test_straight_flight_fuel_is_the_closed_form():
    """Fuel cost in a uniform wind: the realised fuel is min_t ||(T - I) - w t||.

    Fuel-optimal paths in a uniform wind are not unique (any path whose air-relative legs
    are parallel costs the same), so only the cost is checked, not the line.
    """
    problem = uniform_problem(DiskControl(3.0), FuelCost())
    starts, targets = LINES[:, 0], LINES[:, 1]
    roadmap = Roadmap.build(problem, GRID.nearest_node(targets))
    sol = solve_segments(targets - starts, np.broadcast_to(WIND, starts.shape),
                         problem.control, problem.cost)
    result = simulate(problem, roadmap, starts, targets)
    tol = 1e-3 * GRID.mesh_size
    speed_ratio = np.hypot(*sol.control.T) / np.hypot(*(WIND + sol.control).T)
    for f in result.flights:
        i = f.uav
        assert f.arrived, f.reason
        np.testing.assert_allclose(f.estimated_cost, sol.cost[i], rtol=ESTIMATE_RTOL)
        #: stopping up to tol short saves at most tol * |u| / |w + u| of fuel; rounding.
        assert abs(f.realised_cost - sol.cost[i]) <= 2 * tol * speed_ratio[i] + 1e-9
        assert f.realised_cost == f.fuel


# --- status codes ---------------------------------------------------------------------
WALL = HalfPlanes.create([[1.0, 0.0], [-1.0, 0.0]], [4.0, -6.0])  # the strip 4 < x1 < 6


@pytest.fixture(scope="module")
def walled():
    """Targets right of a wall that spans the domain: unreachable from its left."""
    grid = Grid.from_bounds(BOUNDS, (11, 11))
    problem = Problem(grid, 1.5, UniformWind((0.5, 0.0)), DiskControl(2.0), TimeCost(), (WALL,))
    targets = np.array([[8.0, 5.0], [2.0, 2.0]])
    return problem, Roadmap.build(problem, grid.nearest_node(targets))


def test_unreachable_status(walled):
    problem, roadmap = walled
    p = np.array([[2.0, 5.0], [2.3, 8.6], [7.0, 7.0]])
    cmd = FleetGuidance(problem, roadmap, [[8.0, 5.0]] * 3)(p)
    np.testing.assert_array_equal(cmd.status, [GuidanceStatus.UNREACHABLE] * 2
                                  + [GuidanceStatus.EN_ROUTE])
    assert np.all(np.isnan(cmd.velocity[:2]))
    assert np.all(np.isfinite(cmd.velocity[2]))


@pytest.mark.parametrize("engine", ENGINES)
def test_unreachable_target_ends_the_flight_at_once(walled, engine):
    problem, roadmap = walled
    starts = [[2.0, 5.0], [7.0, 7.0], [1.2, 8.9]]
    targets = [[8.0, 5.0], [8.0, 5.0], [8.0, 5.0]]
    result = simulate(problem, roadmap, starts, targets, engine=engine)
    stuck, free, stuck2 = result.flights
    for f in (stuck, stuck2):
        assert not f.arrived
        assert f.reason == REASONS[GuidanceStatus.UNREACHABLE]
        assert f.time == 0.0 and f.fuel == 0.0 and f.path_length == 0.0
        assert np.isinf(f.estimated_cost)
    assert free.arrived  # the others fly on
    # the whole simulation took as many steps as the reachable UAV needed, no more
    assert result.steps <= np.ceil(free.time / result.dt) + 1


@pytest.mark.parametrize("engine", ENGINES)
def test_unreachable_alone_takes_no_steps(walled, engine):
    problem, roadmap = walled
    result = simulate(problem, roadmap, [[2.0, 5.0]], [[8.0, 5.0]], engine=engine,
                      max_time=1e6)
    assert result.steps == 0
    assert not result.all_arrived


def test_outside_status(roadmaps):
    targets, maps = roadmaps
    problem, roadmap = maps["disk", "time"]
    s = GRID.mesh_size
    p = np.array([[-0.6 * s, 5.0], [5.0, 10.0 + 0.6 * s], [-0.4 * s, 5.0], [10.0 + 0.4 * s, 3.0]])
    cmd = FleetGuidance(problem, roadmap, [targets[0]] * 4)(p)
    outside = GuidanceStatus.OUTSIDE
    np.testing.assert_array_equal(cmd.status == outside, [True, True, False, False])
    assert np.all(np.isnan(cmd.velocity[:2]))
    assert np.all(np.isfinite(cmd.velocity[2:]))  # within half a spacing: in a node's cell


def test_final_approach_within_s(roadmaps):
    targets, maps = roadmaps
    problem, roadmap = maps["box", "time"]
    target = targets[2]  # (5.1, 4.9), not a node
    s = GRID.mesh_size
    angles = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    inside = target + 0.999 * s * ring
    beyond = target + 1.001 * s * ring
    cmd = FleetGuidance(problem, roadmap, [target] * 24)(np.vstack([inside, beyond]))
    np.testing.assert_array_equal(cmd.status[:12], GuidanceStatus.FINAL_APPROACH)
    np.testing.assert_array_equal(cmd.status[12:], GuidanceStatus.EN_ROUTE)
    np.testing.assert_array_equal(cmd.aim[:12], np.tile(target, (12, 1)))
    np.testing.assert_array_equal(cmd.waypoint[:12], -1)
    assert np.all(sin_angle(WIND + cmd.velocity[:12], target - inside) <= ANGLE_ATOL)
    # a custom final radius
    wide = FleetGuidance(problem, roadmap, [target] * 12, final_radius=1.5 * s)(beyond)
    np.testing.assert_array_equal(wide.status, GuidanceStatus.FINAL_APPROACH)


@pytest.mark.parametrize("engine", ENGINES)
def test_no_control_against_a_strong_wind(engine):
    grid = Grid.from_bounds(BOUNDS, (11, 11))
    problem = Problem(grid, 1.5, UniformWind((5.0, 0.0)), DiskControl(1.0), TimeCost())
    roadmap = Roadmap.build(problem, grid.nearest_node([[5.0, 5.0]]))
    # downwind of the target, within s: the final approach is straight into the wind
    p = np.array([[5.3, 5.0], [4.7, 5.0]])
    cmd = FleetGuidance(problem, roadmap, [[5.0, 5.0]] * 2)(p)
    np.testing.assert_array_equal(cmd.status, [GuidanceStatus.NO_CONTROL,
                                               GuidanceStatus.FINAL_APPROACH])
    assert np.all(np.isnan(cmd.velocity[0]))
    f = simulate(problem, roadmap, p[:1], [[5.0, 5.0]], engine=engine).flights[0]
    assert not f.arrived and f.reason == REASONS[GuidanceStatus.NO_CONTROL]


def test_unknown_mode_lists_the_valid_ones(roadmaps):
    targets, maps = roadmaps
    problem, roadmap = maps["disk", "time"]
    with pytest.raises(WindgraphError, match="waypoint, nearest") as info:
        FleetGuidance(problem, roadmap, targets[:1], mode="cheapest")
    assert "cheapest" in str(info.value)


# --- the waypoint hold ------------------------------------------------------------------
def test_waypoint_is_held_until_its_cell_is_reached(roadmaps):
    targets, maps = roadmaps
    problem, roadmap = maps["disk", "time"]
    target = targets[0]  # (8, 2)
    start = np.array([[2.0, 2.0]])
    guide = FleetGuidance(problem, roadmap, target[None], mode="waypoint")
    first = guide(start)
    held = first.waypoint.copy()
    k = GRID.indices(held[0])
    # move one third of the way to the waypoint: still held, in "nearest" mode replanned
    p = start + (GRID.coordinates(held[0]) - start) / 3.0
    cmd = guide(p, held)
    np.testing.assert_array_equal(cmd.waypoint, held)
    np.testing.assert_array_equal(cmd.aim[0], GRID.lower + k * GRID.spacing)
    # in the waypoint's cell: it moves on to the waypoint's own next hop
    near = GRID.coordinates(held[0]) - [0.1 * GRID.mesh_size, 0.0]
    cmd = guide(near[None], held)
    assert cmd.node[0] == held[0]
    assert cmd.waypoint[0] == roadmap.next_node(held, GRID.nearest_node(target[None]))[0]


# --- one call for the fleet = one call per UAV -------------------------------------------
def test_vectorised_equals_per_uav_calls():
    grid = Grid.from_bounds([[-10.0, 10.0], [-10.0, 10.0]], (21, 21))
    problem = Problem(grid, 2.3, RotationWind(0.08), BoxControl((3.0, 3.0)), TimeCost(),
                      (Circle((1.0, -1.0), 3.2),
                       HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [6.0, 6.0])))
    goals = np.array([[8.0, 8.0], [-9.0, 7.0], [7.0, -8.0], [-7.0, -7.0]])
    roadmap = Roadmap.build(problem, grid.nearest_node(goals))
    rng = np.random.default_rng(11)
    m = 1000
    p = rng.uniform(-10.6, 10.6, (m, 2))  # some OUTSIDE, some inside the barriers
    tgt = goals[rng.integers(0, 4, m)] + rng.uniform(-0.3, 0.3, (m, 2))
    waypoints = np.where(rng.random(m) < 0.3, -1, rng.integers(0, grid.n_nodes, m))
    for mode in ("waypoint", "nearest"):
        fleet = FleetGuidance(problem, roadmap, tgt, mode=mode)(p, waypoints)
        assert len(set(fleet.status.tolist())) >= 3  # the sample exercises several branches
        for i in range(m):
            one = FleetGuidance(problem, roadmap, tgt[i:i + 1], mode=mode)(
                p[i:i + 1], waypoints[i:i + 1])
            assert one.status[0] == fleet.status[i]
            assert one.node[0] == fleet.node[i]
            assert one.waypoint[0] == fleet.waypoint[i]
            np.testing.assert_allclose(one.aim[0], fleet.aim[i], rtol=1e-15, atol=0)
            np.testing.assert_allclose(one.velocity[0], fleet.velocity[i], rtol=1e-12,
                                       atol=1e-12, equal_nan=True)


def test_guidance_velocity_is_the_nearest_law(roadmaps):
    targets, maps = roadmaps
    problem, roadmap = maps["box", "fuel"]
    rng = np.random.default_rng(5)
    p = rng.uniform(0.0, 10.0, (50, 2))
    tgt = targets[rng.integers(0, 3, 50)]
    a = guidance_velocity(problem, roadmap, p, tgt)
    b = FleetGuidance(problem, roadmap, tgt, mode="nearest")(p)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    np.testing.assert_array_equal(a.status, b.status)


def test_bad_positions_are_a_windgraph_error_naming_them():
    """A nan position indexed the next-hop table at -2**63 (IndexError); a single point
    of shape (2,) raised numpy's AxisError; more positions than targets an IndexError."""
    from windgraph import DiskControl, Grid, Problem, Roadmap, TimeCost, UniformWind
    from windgraph.errors import WindgraphError

    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    guide = FleetGuidance(problem, Roadmap.build(problem, [20]), [[4.0, 0.0]])
    for bad in ([[np.nan, 0.0]], [0.0, 0.0], [[0.0, 0.0], [1.0, 1.0]], "ab"):
        with pytest.raises(WindgraphError, match="positions"):
            guide(bad)
    far = guide([[np.inf, 0.0]])  # outside: a status, not an error
    assert far.status[0] == GuidanceStatus.OUTSIDE and np.isnan(far.velocity).all()
    np.testing.assert_allclose(guide([[0.0, 0.0]]).velocity, [[2.0, 0.0]])


def test_a_final_radius_that_is_not_a_positive_number_is_refused():
    """final_radius = -1 acted as 1 (the check squares it: a UAV 3.9 from its target at 4
    flew its final approach); a string raised a bare ValueError."""
    from windgraph import DiskControl, Grid, Problem, Roadmap, TimeCost, UniformWind
    from windgraph.errors import WindgraphError

    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    roadmap = Roadmap.build(problem, [20])
    for bad in (-1.0, 0.0, "a", np.nan, True):
        with pytest.raises(WindgraphError, match=r"^final_radius must be a finite number > 0"):
            FleetGuidance(problem, roadmap, [[4.0, 0.0]], final_radius=bad)
    guide = FleetGuidance(problem, roadmap, [[4.0, 0.0]], final_radius=0.5)
    assert guide([[3.9, 0.0]]).status[0] == GuidanceStatus.FINAL_APPROACH
    assert guide([[3.0, 0.0]]).status[0] != GuidanceStatus.FINAL_APPROACH


def test_a_uav_on_its_target_holds_there_where_the_control_can():
    """On its target a UAV has no leg to fly: eq. 10 of a zero-length leg has no finite
    solution, and the command was NO_CONTROL ("wind too strong") with a nan velocity in
    a wind of 1 against an airspeed of 2. It holds, u = -w; where the wind is stronger
    than the UAV (3 against 2) it cannot, and NO_CONTROL stands."""
    from windgraph import DiskControl, Grid, Problem, Roadmap, TimeCost, UniformWind

    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    for wind, status in ((1.0, GuidanceStatus.FINAL_APPROACH), (3.0, GuidanceStatus.NO_CONTROL)):
        problem = Problem(grid, 1.5, UniformWind((wind, 0.5)), DiskControl(2.0), TimeCost())
        guide = FleetGuidance(problem, Roadmap.build(problem, [20]), [[4.0, 0.0]] * 2)
        command = guide(np.array([[4.0, 0.0], [3.5, 0.0]]))
        assert command.status[0] == status
        if status is GuidanceStatus.FINAL_APPROACH:
            np.testing.assert_array_equal(command.velocity[0], [-wind, -0.5])
        else:
            assert np.isnan(command.velocity[0]).all()
        assert command.status[1] == GuidanceStatus.FINAL_APPROACH  # 0.5 away: flies on

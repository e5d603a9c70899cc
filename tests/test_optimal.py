"""Tests of :mod:`windgraph.optimal`: the true optimal costs the graph method is compared with.

Known answers (zero wind: the box gauge distance and |T - I| / V; uniform wind: the
straight line of eq. 10; fuel: | |T| - |I| |), limits (omega -> 0), invariants (triangle
inequality, mirror symmetry), independent re-implementations (quadrature of the support
function, RK4 integration of the returned controls, a brute-force shooting optimiser for
the disk), and the barrier case (feasible, not below the unconstrained optimum, equal to
a gate lower bound). Each compared quantity has its own named tolerance.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import minimize

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    HalfPlanes,
    Problem,
    RotationWind,
    TimeCost,
    UniformWind,
    solve_segments,
)
from windgraph.errors import OutsideDomainError, WindgraphError
from windgraph.optimal import (
    ClosedForm,
    Method,
    MethodKind,
    OptimalPath,
    Passing,
    Seed,
    Side,
    collocate,
    fuel_optimal_rotating,
    gate_lower_bound,
    optimal_path,
    path_violation,
    rotated_box_support,
    straight_line_optimal,
    time_optimal_rotating,
)

# --- named tolerances ------------------------------------------------------------------------
#: Closed forms against exact arithmetic (gauge distance, | |T| - |I| |, eq. 10): they
#: are computed by root finding to ~1e-14, so only rounding is left.
EXACT_RTOL = 1e-10
#: Endpoint of a closed-form time-optimal trajectory, relative to |T - I|. The extremal
#: control is integrated exactly and its switching times polished by Gauss-Newton on
#: the endpoint; what is left is the root's precision in t (1e-13 seen).
ENDPOINT_RTOL = 1e-9
#: scipy.integrate.quad of the rotated box support (its own accuracy, ~1e-10).
QUAD_RTOL = 1e-8
#: RK4 (8 steps per sample interval) of p' = w + u with the returned, piecewise-constant
#: box controls: the RK4 error is ~(omega h)^5, far below this.
RK4_BOX_ATOL = 1e-6
#: The fuel trajectory's controls turn with the UAV; holding each sample's value over
#: its interval (4001 samples, dt <= 0.02) turns the thrust late by up to omega dt, which
#: moves the endpoint by about |dr| omega dt / 2 <= 20 * 0.2 * 0.02 / 2 = 0.04.
HOLD_FUEL_ATOL = 5e-2
#: Mirror symmetry (x2 -> -x2, omega -> -omega) and triangle inequality: rounding and the
#: root finder's tolerance.
INVARIANT_RTOL = 1e-9
#: omega -> 0: the one-sided slope d t / d omega at omega = 0 (which exists: the least
#: time is Lipschitz in omega) measured at 1e-7 and at 1e-9 agrees to this, relative.
SLOPE_RTOL = 1e-3
#: Brute-force shooting with 24 piecewise-constant headings loses ~(omega h)^2 / 24 of
#: the time (the optimal heading turns continuously); relative.
SHOOTING_RTOL = 1e-3
#: The exact-flow transcription (piecewise-constant controls, 41 nodes) against the
#: closed form: it flies an admissible control, so it is never below, and its
#: discretisation of a bang-bang control costs O(h^2); relative.
TRANSCRIPTION_RTOL = 2e-3
#: Trapezoidal collocation (31 nodes) is not an admissible flight: within O(h^2) either
#: side of the optimum; relative.
TRAPEZOIDAL_RTOL = 5e-3
#: A transcription may be below the gate lower bound only by rounding: relative.
LOWER_BOUND_RTOL = 1e-9
#: The via-apex path against the gate bound: both minimise the same two closed-form legs
#: (Brent on the gate to 1e-10 of its length); relative.
GATE_RTOL = 1e-7

BOX = BoxControl((10.0, 10.0))
DISK = DiskControl(10.0)
BOUNDS = np.array([[-100.0, 100.0], [-100.0, 100.0]])
GRID = Grid.from_spacing(BOUNDS, 4.0)
WEDGE = HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [60.0, 60.0])
OMEGA = 0.08


def paper_problem(cost=None, barriers=(WEDGE,), wind=None, control=BOX) -> Problem:
    return Problem(GRID, 4 * np.sqrt(2), wind or RotationWind(OMEGA), control,
                   cost or TimeCost(), barriers)


def rk4_hold(path: OptimalPath, omega: float, substeps: int = 8) -> np.ndarray:
    """Integrate p' = omega (x2, -x1) + u, u held at each sample over its interval."""
    p = path.positions[0].astype(float).copy()
    for k in range(len(path.times) - 1):
        h = (path.times[k + 1] - path.times[k]) / substeps
        u = path.controls[k]

        def f(x, u=u):
            return omega * np.array([x[1], -x[0]]) + u

        for _ in range(substeps):
            k1 = f(p)
            k2 = f(p + 0.5 * h * k1)
            k3 = f(p + 0.5 * h * k2)
            k4 = f(p + h * k3)
            p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p


# --- the support function kernel -------------------------------------------------------------
@pytest.mark.parametrize(
    ("phi", "t", "omega", "umax"),
    [(0.3, 13.0, 0.08, (10.0, 7.0)), (-2.0, 40.0, -0.3, (10.0, 7.0)),
     (1.0, 5.0, 1e-9, (3.0, 8.0)), (np.pi / 2, 3.0, 0.2, (10.0, 10.0)),
     (2.5, 100.0, 1.0, (4.0, 9.0)), (0.7, 7.0, 0.0, (10.0, 5.0))],
)
def test_rotated_box_support_matches_quadrature(phi, t, omega, umax):
    def integrand(tau):
        psi = phi - omega * tau
        return umax[0] * abs(np.cos(psi)) + umax[1] * abs(np.sin(psi))

    kinks = []  # where phi - omega tau crosses a multiple of pi/2: split quad there
    if omega != 0.0:
        k = np.arange(-200, 201)
        kinks = sorted(x for x in (phi - k * np.pi / 2) / omega if 0.0 < x < t)
    edges = [0.0, *kinks, t]
    expected = sum(quad(integrand, a, b, epsabs=0, epsrel=1e-13)[0]
                   for a, b in itertools.pairwise(edges))
    got = float(rotated_box_support(np.array(phi), t, omega, umax))
    assert got == pytest.approx(expected, rel=QUAD_RTOL)


def test_rotated_box_support_is_vectorised():
    phi = np.linspace(-np.pi, np.pi, 7)
    t = np.linspace(0.0, 20.0, 7)
    got = rotated_box_support(phi, t, OMEGA, (10.0, 10.0))
    one = [float(rotated_box_support(np.array(p), s, OMEGA, (10.0, 10.0))) for p, s in
           zip(phi, t, strict=True)]
    np.testing.assert_allclose(got, one, rtol=EXACT_RTOL)
    assert got[0] == 0.0  # t = 0


def test_scalar_and_vectorised_support_agree():
    """The inner search's plain-float kernel against the array kernel (same formula)."""
    from windgraph.optimal.closed_forms import _box_support_scalar

    rng = np.random.default_rng(7)
    phi = np.concatenate([rng.uniform(-7, 7, 200), np.pi / 2 * np.arange(-8, 9)])
    t = rng.uniform(0, 50, len(phi))
    for omega in (0.0, OMEGA, -0.7, 1e-11):
        arrays = rotated_box_support(phi, t, omega, (10.0, 3.0))
        floats = [_box_support_scalar(p, s, omega, 10.0, 3.0) for p, s in
                  zip(phi, t, strict=True)]
        np.testing.assert_allclose(floats, arrays, rtol=EXACT_RTOL)


# --- time-optimal, known answers -------------------------------------------------------------
@pytest.mark.parametrize(("start", "target"), [((-80, -10), (40, -70)), ((3, 4), (-5, 1)),
                                               ((0, 0), (0, 50))])
def test_zero_wind_box_is_the_gauge_distance(start, target):
    d = np.subtract(target, start)
    umax = np.array([10.0, 4.0])
    path = time_optimal_rotating(start, target, 0.0, BoxControl(tuple(umax)))
    assert path.cost == pytest.approx(np.max(np.abs(d) / umax), rel=EXACT_RTOL)
    np.testing.assert_allclose(path.positions[-1], target, atol=ENDPOINT_RTOL * np.hypot(*d))


def test_zero_wind_disk_is_distance_over_speed():
    path = time_optimal_rotating((-80, -10), (40, -70), 0.0, DiskControl(7.0))
    assert path.cost == pytest.approx(np.hypot(120, 60) / 7.0, rel=EXACT_RTOL)


@pytest.mark.parametrize("control", [BOX, DISK, BoxControl((10.0, 3.0))])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_omega_to_zero_is_continuous(control, sign):
    start, target = np.array([-80.0, -10.0]), np.array([40.0, -70.0])
    still = time_optimal_rotating(start, target, 0.0, control).cost
    inner = min(getattr(control, "umax", (control.max_speed,)))
    slopes = []
    for omega in sign * np.array([1e-3, 1e-5, 1e-7, 1e-9]):
        moving = time_optimal_rotating(start, target, omega, control).cost
        # the target turns by omega t: at most (|T| + |I|) |omega| t further, at speed >= inner
        bound = (np.hypot(*start) + np.hypot(*target)) * abs(omega) * still / inner
        assert abs(moving - still) <= bound
        slopes.append((moving - still) / omega)
    assert slopes[-1] == pytest.approx(slopes[-2], rel=SLOPE_RTOL)  # linear: O(omega)


@pytest.mark.parametrize("control", [BOX, DISK, BoxControl((4.0, 12.0))])
@pytest.mark.parametrize("omega", [OMEGA, -0.3, 1.0])
def test_time_optimal_endpoint_and_controls(control, omega):
    start, target = np.array([-100.0, -10.0]), np.array([90.0, 50.0])
    path = time_optimal_rotating(start, target, omega, control)
    scale = np.hypot(*(target - start))
    np.testing.assert_allclose(path.positions[0], start, atol=ENDPOINT_RTOL * scale)
    np.testing.assert_allclose(path.positions[-1], target, atol=ENDPOINT_RTOL * scale)
    assert np.all(control.contains(path.controls))
    assert path.times[0] == 0.0 and path.times[-1] == pytest.approx(path.cost, rel=EXACT_RTOL)
    assert np.all(np.diff(path.times) >= 0)
    assert path.feasible and path.method.startswith("closed form")


def test_box_controls_integrate_to_the_target():
    """RK4 of the returned bang-bang controls (constant between samples) hits the target."""
    start, target = np.array([-80.0, 10.0]), np.array([50.0, -80.0])
    path = time_optimal_rotating(start, target, OMEGA, BOX)
    assert np.all(np.isin(np.abs(path.controls), [10.0]))  # bang-bang
    np.testing.assert_allclose(rk4_hold(path, OMEGA), target, atol=RK4_BOX_ATOL)


def test_disk_closed_form_is_the_first_contact():
    start, target, speed = np.array([-30.0, 10.0]), np.array([40.0, -20.0]), 10.0
    t = time_optimal_rotating(start, target, OMEGA, DiskControl(speed)).cost

    def gap(s):
        c, n = np.cos(OMEGA * s), np.sin(OMEGA * s)
        y = np.array([c * target[0] - n * target[1], n * target[0] + c * target[1]])
        return np.hypot(*(y - start)) - speed * s

    assert abs(gap(t)) <= EXACT_RTOL * np.hypot(*target)
    assert np.all([gap(s) > 0 for s in np.linspace(0.0, t * (1 - 1e-6), 200)])


def test_disk_against_brute_force_shooting():
    """An independent optimiser: 24 headings at full speed, RK4, SLSQP on the end point."""
    start, target, speed = np.array([-30.0, 10.0]), np.array([40.0, -20.0]), 10.0
    n, sub = 24, 4

    def endpoint(z):
        headings, tf = z[:-1], z[-1]
        h = tf / (n * sub)
        p = start.copy()
        for a in headings:
            u = speed * np.array([np.cos(a), np.sin(a)])

            def f(x, u=u):
                return OMEGA * np.array([x[1], -x[0]]) + u

            for _ in range(sub):
                k1 = f(p)
                k2 = f(p + 0.5 * h * k1)
                k3 = f(p + 0.5 * h * k2)
                k4 = f(p + h * k3)
                p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return p

    d = target - start
    z0 = np.append(np.full(n, np.arctan2(d[1], d[0])), np.hypot(*d) / speed)
    res = minimize(lambda z: z[-1], z0, method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda z: endpoint(z) - target}],
                   options={"maxiter": 300, "ftol": 1e-12})
    assert res.success
    closed = time_optimal_rotating(start, target, OMEGA, DiskControl(speed)).cost
    assert res.x[-1] >= closed * (1 - 1e-6)  # nothing flies faster than the optimum
    assert res.x[-1] == pytest.approx(closed, rel=SHOOTING_RTOL)


def test_box_against_the_exact_flow_transcription():
    """Transcription flies admissible controls: never below, and close to, the optimum."""
    start, target = np.array([-80.0, -10.0]), np.array([40.0, -70.0])
    closed = time_optimal_rotating(start, target, OMEGA, BOX)
    problem = paper_problem(barriers=())
    numeric = collocate(problem, start, target, closed.positions, closed.cost, nodes=41)
    assert numeric is not None and numeric.method.startswith("direct transcription")
    assert numeric.cost >= closed.cost * (1 - LOWER_BOUND_RTOL)
    assert numeric.cost == pytest.approx(closed.cost, rel=TRANSCRIPTION_RTOL)
    np.testing.assert_allclose(rk4_hold(numeric, OMEGA), target, atol=RK4_BOX_ATOL)


def test_general_wind_goes_to_trapezoidal_collocation():
    wind = ExpressionWind("0.08*x2", "-0.08*x1")  # the rotation, but not as a RotationWind
    problem = paper_problem(barriers=(), wind=wind)
    path = optimal_path(problem, (-80, -10), (40, -70), nodes=31)
    closed = time_optimal_rotating((-80, -10), (40, -70), OMEGA, BOX).cost
    assert path.method.startswith("direct collocation (N=31 trapezoidal")
    assert path.cost == pytest.approx(closed, rel=TRAPEZOIDAL_RTOL)


@settings(max_examples=25, deadline=None)
@given(
    points=st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=3,
                    max_size=3),
    omega=st.floats(-0.5, 0.5),
    umax=st.tuples(st.floats(5, 15), st.floats(5, 15)),
)
def test_time_invariants(points, omega, umax):
    start, middle, target = (np.array(p) for p in points)
    control = BoxControl(umax)
    direct = time_optimal_rotating(start, target, omega, control)
    # a steady wind: flying A -> B then B -> C is admissible, so never faster
    via = (time_optimal_rotating(start, middle, omega, control).cost
           + time_optimal_rotating(middle, target, omega, control).cost)
    assert direct.cost <= via * (1 + INVARIANT_RTOL) + 1e-12
    # the mirror x2 -> -x2 maps the box to itself and the rotation to its reverse
    m = np.array([1.0, -1.0])
    mirrored = time_optimal_rotating(start * m, target * m, -omega, control).cost
    assert mirrored == pytest.approx(direct.cost, rel=INVARIANT_RTOL, abs=1e-12)
    scale = max(np.hypot(*(target - start)), 1e-300)
    assert np.hypot(*(direct.positions[-1] - target)) <= ENDPOINT_RTOL * scale + 1e-12


#: A strong rotation in which the target enters the reachable set (t ~ 12.26), leaves it
#: (t ~ 20.3) and enters again (t ~ 24.21): the first root is the least time. The gap
#: search once bracketed all three crossings with a secant step and returned the last.
STRONG = dict(start=np.array([-66.07710832476548, -77.92322940168967]),
              middle=np.array([71.70553657505562, -41.2701715285938]),
              target=np.array([0.8612456517059996, -77.24114407912347]),
              omega=0.3698464871457464,
              umax=(5.2553935974577275, 6.327882754536689))


def _brute_gap(t, start, target, omega, umax, angles=4096):
    """``max_phi n . (R(omega t) T - I) - h_t(n)`` over a grid of angles: a lower bound of
    the gap, so a positive value proves the target unreachable at ``t``."""
    phi = np.linspace(-np.pi, np.pi, angles, endpoint=False)
    c, s = np.cos(omega * t), np.sin(omega * t)
    d = np.array([c * target[0] - s * target[1], s * target[0] + c * target[1]]) - start
    return float(np.max(np.cos(phi) * d[0] + np.sin(phi) * d[1]
                        - rotated_box_support(phi, t, omega, umax)))


def test_strong_rotation_least_time_is_the_first_entry():
    start, middle, target = STRONG["start"], STRONG["middle"], STRONG["target"]
    omega, control = STRONG["omega"], BoxControl(STRONG["umax"])
    direct = time_optimal_rotating(start, target, omega, control)
    legs = (time_optimal_rotating(start, middle, omega, control).cost,
            time_optimal_rotating(middle, target, omega, control).cost)
    assert legs == pytest.approx((10.09808859504082, 2.3287247936659816), rel=1e-9)
    assert direct.cost == pytest.approx(12.264009397796, rel=1e-9)  # was 24.2134 (last entry)
    assert direct.cost <= sum(legs)
    # brute force: unreachable at every time of a fine grid before it (a positive
    # grid-of-angles gap is a proof), reachable just after it
    before = np.linspace(0.0, direct.cost * (1 - 1e-4), 300)
    assert min(_brute_gap(t, start, target, omega, STRONG["umax"]) for t in before) > 0.0
    assert _brute_gap(direct.cost * (1 + 1e-4), start, target, omega, STRONG["umax"],
                      angles=65536) < 0.0
    assert np.hypot(*(direct.positions[-1] - target)) <= ENDPOINT_RTOL * np.hypot(
        *(target - start))


def test_triangle_inequality_in_strong_rotations_brute_force():
    rng = np.random.default_rng(20261215)
    for _ in range(12):
        start, middle, target = rng.uniform(-100, 100, (3, 2))
        omega = rng.choice([-1.0, 1.0]) * rng.uniform(0.25, 0.5)
        control = BoxControl(tuple(rng.uniform(5, 15, 2)))
        direct = time_optimal_rotating(start, target, omega, control).cost
        via = (time_optimal_rotating(start, middle, omega, control).cost
               + time_optimal_rotating(middle, target, omega, control).cost)
        assert direct <= via * (1 + INVARIANT_RTOL)
        # and no earlier entry: the grid-of-angles gap is positive before the least time
        before = np.linspace(0.0, direct * (1 - 1e-3), 60)
        assert all(_brute_gap(t, start, target, omega, control.axis_limits()) > 0.0
                   for t in before)


@pytest.mark.parametrize("control", [BoxControl((5.0, 5.0)), DiskControl(5.0)])
@pytest.mark.parametrize("offset", [0.0, 1.3773056638790265e-222, 5e-324, 1e-14])
def test_trips_too_short_to_resolve_cost_no_time(control, offset):
    # a target within the gap's tolerance (1e-13 of |I| + |T|) of the start is reached at
    # t = 0; the extremal's pieces were once empty there (IndexError in _fly_pieces)
    start, target = np.array([1.0, 0.0]), np.array([1.0, offset])
    path = time_optimal_rotating(start, target, 0.5, control)
    assert path.cost == 0.0
    assert path.feasible
    np.testing.assert_array_equal(path.positions[-1], start)
    assert np.hypot(*(path.positions[-1] - target)) <= 1e-13


# --- uniform wind ----------------------------------------------------------------------------
@pytest.mark.parametrize("cost", [TimeCost(), FuelCost()])
@pytest.mark.parametrize("control", [BOX, DISK])
def test_uniform_wind_is_the_straight_line(cost, control):
    start, target, wind = np.array([-50.0, 20.0]), np.array([60.0, -30.0]), np.array([3.0, 1.5])
    path = straight_line_optimal(start, target, wind, control, cost)
    seg = solve_segments((target - start)[None], wind[None], control, cost)
    assert path.cost == pytest.approx(float(seg.cost[0]), rel=EXACT_RTOL)
    np.testing.assert_allclose(path.positions[-1], target, atol=1e-12 * 100)
    assert np.all(control.contains(path.controls))
    problem = paper_problem(cost=cost, barriers=(), wind=UniformWind(tuple(wind)),
                            control=control)
    assert optimal_path(problem, start, target).cost == pytest.approx(path.cost,
                                                                      rel=EXACT_RTOL)


def test_zero_uniform_wind_agrees_with_zero_rotation():
    start, target = (-80.0, -10.0), (40.0, -70.0)
    line = straight_line_optimal(start, target, (0.0, 0.0), BOX, TimeCost()).cost
    assert line == pytest.approx(time_optimal_rotating(start, target, 0.0, BOX).cost,
                                 rel=EXACT_RTOL)


def test_uniform_wind_too_strong_is_unreachable():
    path = straight_line_optimal((0, 0), (-50, 0), (20.0, 0.0), BOX, TimeCost())
    assert path.cost == np.inf and not path.feasible


# --- fuel ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("start", "target"),
    [((100, 0), (-80, 20)), ((80, 0), (-60, 20)), ((60, 0), (70, 20)), ((40, 0), (50, 30)),
     ((50, 0), (50, 0.0001)), ((0, 0), (30, 40))],
)
@pytest.mark.parametrize("omega", [OMEGA, -0.2])
def test_fuel_closed_form(start, target, omega):
    path = fuel_optimal_rotating(start, target, omega, BOX, samples=4001)
    expected = abs(np.hypot(*target) - np.hypot(*start))
    assert path.cost == pytest.approx(expected, rel=EXACT_RTOL, abs=1e-12)
    assert np.all(BOX.contains(path.controls))
    # the fuel actually burnt: |u| held over each interval (the radial rate is)
    burnt = np.sum(np.hypot(*path.controls[:-1].T) * np.diff(path.times))
    assert burnt == pytest.approx(expected, rel=EXACT_RTOL, abs=1e-9)
    np.testing.assert_allclose(path.positions[-1], target, atol=1e-9)
    # flown, the controls reach the target (a zero-order hold of turning controls)
    np.testing.assert_allclose(rk4_hold(path, omega, substeps=1), target, atol=HOLD_FUEL_ATOL)
    # the radius is monotone between |I| and |T|: the lower bound d|p|/dt <= |u| is tight
    radius = np.hypot(*path.positions.T)
    direction = np.sign(np.hypot(*target) - np.hypot(*start))
    assert np.all(np.diff(radius) * direction >= -1e-9)


def test_fuel_turns_with_the_wind():
    """Clockwise for omega > 0: from bearing 0 to bearing pi/2 takes 3/4 of a turn."""
    path = fuel_optimal_rotating((50, 0), (0, 60), OMEGA, BOX)
    assert path.final_time == pytest.approx(1.5 * np.pi / OMEGA, rel=EXACT_RTOL)
    assert path.positions[1][1] < 0  # moving down first
    back = fuel_optimal_rotating((50, 0), (0, 60), -OMEGA, BOX)
    assert back.final_time == pytest.approx(0.5 * np.pi / OMEGA, rel=EXACT_RTOL)


def test_fuel_with_no_wind_is_the_distance():
    path = fuel_optimal_rotating((10, 0), (40, 40), 0.0, DISK)
    assert path.cost == pytest.approx(50.0, rel=EXACT_RTOL)


def test_fuel_needs_a_turn_when_the_radius_change_is_fast():
    """Same bearing, radius 10 -> 90: no time to thrust unless the wind turns it round."""
    path = fuel_optimal_rotating((10, 0), (90, 0), OMEGA, BOX)
    assert path.final_time == pytest.approx(2 * np.pi / OMEGA, rel=EXACT_RTOL)
    assert path.cost == pytest.approx(80.0, rel=EXACT_RTOL)


# --- barriers and the domain -----------------------------------------------------------------
def test_path_violation_hand_cases():
    apex_touch = np.array([[-10.0, 60.0], [10.0, 60.0]])  # along the line through the apex
    assert path_violation(apex_touch, BOUNDS, (WEDGE,)) == 0.0
    through = np.array([[-10.0, 80.0], [10.0, 80.0]])  # depth at (0, 80): 20 / |(8, 1)|
    assert path_violation(through, BOUNDS, (WEDGE,)) == pytest.approx(20 / np.hypot(8, 1),
                                                                      rel=1e-2)
    outside = np.array([[0.0, 0.0], [103.0, 0.0]])
    assert path_violation(outside, BOUNDS) == pytest.approx(3.0)


def test_clear_closed_forms_are_returned_as_they_are():
    problem = paper_problem()
    path = optimal_path(problem, (-80, -10), (40, -70))
    assert path.method == "closed form: rotating-frame support function (box, bang-bang)"
    assert path.cost == pytest.approx(time_optimal_rotating((-80, -10), (40, -70), OMEGA,
                                                            BOX).cost, rel=EXACT_RTOL)


@pytest.mark.parametrize(("start", "target"), [((-100, -10), (90, 50)), ((-80, 10), (90, 25))])
def test_paper_wedge_time_optimum_is_certified(start, target):
    problem = paper_problem()
    free = time_optimal_rotating(start, target, OMEGA, BOX)
    assert path_violation(free.positions, BOUNDS, (WEDGE,)) > 1.0  # it crosses the wedge
    path = optimal_path(problem, start, target)
    assert path.feasible and path.method.startswith("closed form via the point (0, 60)")
    how = path.found_by  # the same outcome as data
    assert how.kind is MethodKind.VIA_POINT and how.via_barrier == 0
    assert how.closed_form is ClosedForm.ROTATING_BOX
    np.testing.assert_allclose(how.via_point, (0.0, 60.0), atol=1e-6)
    assert path_violation(path.positions, BOUNDS, (WEDGE,)) == 0.0
    assert path.cost >= free.cost
    np.testing.assert_allclose(path.positions[-1], target, atol=ENDPOINT_RTOL * 200)
    # every feasible path crosses x1 = 0 below the apex (the wedge closes the top):
    lower, point = gate_lower_bound(problem, start, target, [[0, -100], [0, 60]], samples=17)
    assert path.cost == pytest.approx(lower, rel=GATE_RTOL)
    np.testing.assert_allclose(point, [0.0, 60.0], atol=1e-6)


def test_transcription_round_the_wedge_is_feasible_and_not_below_the_bound():
    start, target = np.array([-100.0, 10.0]), np.array([90.0, 25.0])
    problem = paper_problem()
    line = start + np.linspace(0, 1, 2001)[:, None] * (target - start)  # passes below apex
    numeric = collocate(problem, start, target, line, 15.0, nodes=31)
    assert numeric is not None
    assert path_violation(numeric.positions, BOUNDS, (WEDGE,)) <= 1e-7 * 200
    lower, _ = gate_lower_bound(problem, start, target, [[0, -100], [0, 60]], samples=17)
    assert numeric.cost >= lower * (1 - LOWER_BOUND_RTOL)


def test_fuel_dodges_the_wedge_at_no_extra_fuel():
    """(60, 0) -> (70, 20) passes the wedge's apex radius: hold 60 there, then climb."""
    problem = paper_problem(cost=FuelCost())
    free = fuel_optimal_rotating((60, 0), (70, 20), OMEGA, BOX)
    assert path_violation(free.positions, BOUNDS, (WEDGE,)) > 0  # the linear profile
    path = optimal_path(problem, (60, 0), (70, 20))
    assert path.feasible and path.method.startswith("closed form: radial thrust, radius")
    assert path.cost == pytest.approx(np.hypot(70, 20) - 60, rel=EXACT_RTOL)
    assert path_violation(path.positions, BOUNDS, (WEDGE,)) == 0.0


def test_fuel_round_a_blocking_circle_by_dynamic_programming():
    """The circle covers radii 55..75 at the bottom: the radius must dip below 55 or climb
    above 75 on the way from 60 to 70, so at least 20 of fuel; the programme keeps a
    clearance, so a little more."""
    problem = paper_problem(cost=FuelCost(), barriers=(Circle((0.0, -65.0), 10.0),))
    path = optimal_path(problem, (60, 0), (70, 0))
    assert path.feasible and "dynamic programming" in path.method
    assert path.found_by.kind is MethodKind.RADIAL_PROFILE and path.found_by.size == 1440
    assert 20.0 - 1e-9 <= path.cost <= 22.5
    assert path_violation(path.positions, BOUNDS, problem.barriers) <= 1e-7 * 200
    np.testing.assert_allclose(path.positions[-1], (70, 0), atol=1e-9)
    assert np.all(BOX.contains(path.controls))


def test_uniform_wind_round_the_wedge_is_the_corner_path():
    problem = paper_problem(wind=UniformWind((3.0, 0.0)))
    start, target = (-50.0, 90.0), (50.0, 90.0)
    path = optimal_path(problem, start, target)
    by_hand = (straight_line_optimal(start, (0, 60), (3, 0), BOX, TimeCost()).cost
               + straight_line_optimal((0, 60), target, (3, 0), BOX, TimeCost()).cost)
    assert path.cost == pytest.approx(by_hand, rel=EXACT_RTOL)


# --- validation ------------------------------------------------------------------------------
def test_validation_names_the_argument():
    problem = paper_problem()
    with pytest.raises(OutsideDomainError, match="start"):
        optimal_path(problem, (-120, 0), (0, 0))
    with pytest.raises(WindgraphError, match=r"target .* inside a barrier"):
        optimal_path(problem, (0, 0), (0, 90))
    with pytest.raises(WindgraphError, match="numeric"):
        optimal_path(problem, (0, 0), (10, 0), numeric="never")  # type: ignore[arg-type]
    with pytest.raises(WindgraphError, match="window"):
        fuel_optimal_rotating((10, 0), (20, 0), OMEGA, BOX, window=(0.5, 0.2))
    with pytest.raises(WindgraphError, match="start"):
        time_optimal_rotating((0, 0, 0), (1, 1), OMEGA, BOX)
    with pytest.raises(TypeError, match="control"):
        time_optimal_rotating((0, 0), (1, 1), OMEGA, object())  # type: ignore[arg-type]


def test_inputs_are_not_mutated_and_start_equal_target_is_free():
    start, target = np.array([-80.0, -10.0]), np.array([40.0, -70.0])
    keep = start.copy(), target.copy()
    optimal_path(paper_problem(), start, target)
    np.testing.assert_array_equal(start, keep[0])
    np.testing.assert_array_equal(target, keep[1])
    assert time_optimal_rotating(start, start, OMEGA, BOX).cost == 0.0


def test_plot_returns_the_line():
    import matplotlib
    matplotlib.use("Agg")
    path = time_optimal_rotating((-80, -10), (40, -70), OMEGA, BOX, samples=11)
    line = path.plot()
    assert len(line.get_xdata()) == len(path.positions)


def test_methods_render_the_prose_of_their_fields():
    """The words are rendered from the data (hand-written expected texts)."""
    cases = [
        (Method(MethodKind.CLOSED_FORM, closed_form=ClosedForm.START_IS_TARGET),
         "closed form: start is the target"),
        (Method(MethodKind.CLOSED_FORM, closed_form=ClosedForm.RADIAL_THRUST,
                window=(0.25, 0.5)),
         "closed form: radial thrust, radius changing over [0.25, 0.5] of t_f"),
        (Method(MethodKind.CLOSED_FORM, closed_form=ClosedForm.ROTATING_DISK, lower_bound=True),
         "closed form: rotating-frame support function (disk) (crosses a barrier or leaves "
         "the domain; no numerical path stays clear: a lower bound)"),
        (Method(MethodKind.VIA_POINT, closed_form=ClosedForm.STRAIGHT_UNIFORM,
                via_point=(1.5, -2.0), via_barrier=3),
         "closed form via the point (1.5, -2) of barrier 3: two legs (straight line (eq. 10, "
         "uniform wind))"),
        (Method(MethodKind.RADIAL_PROFILE, size=1440, radii=1603, margin=0.125, angle=3.5),
         "radial thrust, radius profile by dynamic programming round the barriers (1440 "
         "steps, 1603 radii, 0.125 clear, turning 3.5 rad)"),
        (Method(MethodKind.EXACT_FLOW, size=60),
         "direct transcription, exact flow (M=60 piecewise-constant controls, SLSQP)"),
        (Method(MethodKind.COLLOCATION, size=31, seed=Seed.INITIAL_GUESS,
                homotopy=(Passing(0, Side.LEFT), Passing(2, Side.RIGHT))),
         "direct collocation (N=31 trapezoidal, SLSQP; seed: initial guess; homotopy: left "
         "of barrier 0, right of barrier 2)"),
        (Method(MethodKind.EXACT_FLOW, size=8, seed=Seed.STRAIGHT_LINE, homotopy=()),
         "direct transcription, exact flow (M=8 piecewise-constant controls, SLSQP; seed: "
         "straight line; homotopy: clear of every barrier)"),
        (Method(MethodKind.NOT_FOUND), "numerical transcription found no path that stays clear"),
    ]
    for method, text in cases:
        assert method.describe() == text

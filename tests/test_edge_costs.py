"""Eq. 10: closed forms for time and fuel with box and disk controls, the numeric path.

    min L(m, u) dt   s.t.   d = (w + u) dt,   u in Omega_u,   dt >= 0.
"""

from __future__ import annotations

import numpy as np
import pytest

from windgraph import (
    BoxControl,
    CustomCost,
    DiskControl,
    FuelCost,
    TimeCost,
    edge_costs,
    solve_segments,
)
from windgraph.errors import WindgraphError

#: Closed forms evaluated two ways (library vs the formulas written here): rounding only.
CLOSED_RTOL = 1e-12
#: d = (w + u) dt re-assembled from the returned control and duration: rounding only.
KINEMATIC_RTOL = 1e-12
#: ``control.contains`` admits 1e-9 relative slack, so a brute-force sample may beat the
#: exact optimum by about that much.
CONTAINS_SLACK = 1e-8
#: Brute force over a geometric grid of durations of ratio <= 1 + 3.5e-4: how close its
#: best sample must come to the exact optimum (relative, plus the same absolute amount).
BRUTE_RTOL = 2e-3
#: Bounded Brent search of the numeric (CustomCost) path against the closed forms.
NUMERIC_RTOL = 1e-7

SQ3, SQ5, SQ7 = np.sqrt(3.0), np.sqrt(5.0), np.sqrt(7.0)
T_NW = (SQ7 + 1.0) / 3.0  # = 2 / (sqrt 7 - 1): shortest duration of (-1, 1) in the disk

BOX = BoxControl((2.0, 2.0))
DISK = DiskControl(2.0)

# Hand-solved eq. 10 in the wind w = (1, 0) for the eight unit steps of the grid.
# Box |u_k| <= 2: ground speed along +x is 3, along -x is 1, along +-y is 2; the time of a
# step is max_k |d_k| / (2 + sign(d_k) w_k). Disk ||u|| <= 2: the ground speed along the
# unit direction n is g = n.w + sqrt(4 - |w|^2 + (n.w)^2) and the time is |d| / g.
# Fuel: ||d - w t|| minimised over the admissible durations t; the free minimiser is
# t = d.w / |w|^2 (1 for the +x steps), clipped to the admissible interval.
# columns: control, cost, d, expected cost, expected duration
HAND = [
    (BOX, "time", (1, 0), 1 / 3, 1 / 3),
    (BOX, "time", (-1, 0), 1.0, 1.0),
    (BOX, "time", (0, 1), 0.5, 0.5),
    (BOX, "time", (0, -1), 0.5, 0.5),
    (BOX, "time", (1, 1), 0.5, 0.5),  # max(1/3, 1/2)
    (BOX, "time", (1, -1), 0.5, 0.5),
    (BOX, "time", (-1, 1), 1.0, 1.0),  # max(1, 1/2)
    (BOX, "time", (-1, -1), 1.0, 1.0),
    (DISK, "time", (1, 0), 1 / 3, 1 / 3),  # g = 1 + 2
    (DISK, "time", (-1, 0), 1.0, 1.0),  # g = -1 + 2
    (DISK, "time", (0, 1), 1 / SQ3, 1 / SQ3),  # g = sqrt(3)
    (DISK, "time", (1, 1), 2 / (1 + SQ7), 2 / (1 + SQ7)),  # g = (1 + sqrt 7) / sqrt 2
    (DISK, "time", (-1, -1), 2 / (SQ7 - 1), 2 / (SQ7 - 1)),  # g = (sqrt 7 - 1) / sqrt 2
    (BOX, "fuel", (1, 0), 0.0, 1.0),  # a free drift: t = 1 in [1/3, inf), u = 0
    (BOX, "fuel", (-1, 0), 2.0, 1.0),  # t in [1, inf), free t = -1 -> 1: ||(-2, 0)||
    (BOX, "fuel", (0, 1), SQ5 / 2, 0.5),  # t in [1/2, inf), free t = 0 -> 1/2
    (BOX, "fuel", (1, 1), 1.0, 1.0),  # t in [1/2, inf), free t = 1: ||(0, 1)||
    (BOX, "fuel", (-1, 1), SQ5, 1.0),  # t in [1, inf), free -1 -> 1: ||(-2, 1)||
    (DISK, "fuel", (1, 0), 0.0, 1.0),
    (DISK, "fuel", (-1, 0), 2.0, 1.0),
    (DISK, "fuel", (0, -1), 2 / SQ3, 1 / SQ3),  # t = 1/sqrt 3: ||(-1/sqrt 3, -1)||
    (DISK, "fuel", (1, -1), 1.0, 1.0),  # t >= 2/(1+sqrt 7) ~ 0.55, free t = 1
    (DISK, "fuel", (-1, 1), np.hypot(1 + T_NW, 1.0), T_NW),  # clipped to t_min
]


def _cost(name):
    return TimeCost() if name == "time" else FuelCost()


@pytest.mark.parametrize(("control", "cost", "d", "value", "duration"), HAND)
def test_hand_solved_unit_steps(control, cost, d, value, duration):
    sol = solve_segments(np.array([d], float), np.array([[1.0, 0.0]]), control, _cost(cost))
    np.testing.assert_allclose(sol.cost, [value], rtol=CLOSED_RTOL, atol=1e-15)
    np.testing.assert_allclose(sol.duration, [duration], rtol=CLOSED_RTOL)
    assert control.contains(sol.control).all()
    np.testing.assert_allclose((sol.control + np.array([1.0, 0.0])) * sol.duration[:, None], [d],
                               rtol=KINEMATIC_RTOL, atol=1e-15)


def test_zero_fuel_drift_is_exactly_zero():
    # d parallel to w and u = 0 admissible: drift for free, dt = |d| / |w|
    w = np.array([[1.5, -0.5], [0.0, 3.0]])
    d = 2.0 * w
    for control in (BoxControl((1.0, 1.0)), DiskControl(0.5)):
        sol = solve_segments(d, w, control, FuelCost())
        np.testing.assert_array_equal(sol.cost, [0.0, 0.0])
        np.testing.assert_allclose(sol.duration, [2.0, 2.0], rtol=CLOSED_RTOL)
        np.testing.assert_allclose(sol.control, 0.0, atol=1e-15)


def test_fuel_without_wind_is_distance():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(20, 2))
    w = np.zeros_like(d)
    for control in (BoxControl((1.0, 3.0)), DiskControl(2.0)):
        np.testing.assert_allclose(edge_costs(d, w, control, FuelCost()),
                                   np.linalg.norm(d, axis=-1), rtol=CLOSED_RTOL)


def test_time_with_disk_matches_navigation_formula():
    # Ground speed along n in a wind w with airspeed V: g = n.w + sqrt(V^2 - |w|^2 + (n.w)^2)
    # (positive root); infeasible where the square root is imaginary or g <= 0.
    rng = np.random.default_rng(11)
    V = 3.0
    d = rng.normal(size=(400, 2)) * rng.uniform(0.1, 5.0, (400, 1))
    w = rng.normal(size=(400, 2)) * rng.uniform(0.0, 2.0, (400, 1)) * V
    n = d / np.linalg.norm(d, axis=-1, keepdims=True)
    nw = np.einsum("ek,ek->e", n, w)
    disc = V**2 - np.einsum("ek,ek->e", w, w) + nw**2
    with np.errstate(invalid="ignore"):
        g = nw + np.sqrt(disc)
    ok = (disc >= 0) & (g > 0)
    expected = np.where(ok, np.linalg.norm(d, axis=-1) / np.where(ok, g, 1.0), np.inf)
    got = edge_costs(d, w, DiskControl(V), TimeCost())
    assert 50 < np.count_nonzero(np.isinf(expected)) < 350  # both regimes are exercised
    np.testing.assert_array_equal(np.isinf(got), np.isinf(expected))
    np.testing.assert_allclose(got[ok], expected[ok], rtol=CLOSED_RTOL)


def test_time_with_box_matches_axis_formula():
    # With the wind inside the box along every axis that does not move (|w_k| <= a_k) and
    # a_k + sign(d_k) w_k > 0 on the others, dt = max_k |d_k| / (a_k + sign(d_k) w_k),
    # provided that the slowest axis can also keep up (the interval of rates is not empty).
    rng = np.random.default_rng(12)
    a = np.array([2.0, 3.0])
    d = rng.normal(size=(400, 2))
    w = rng.uniform(-0.9, 0.9, (400, 2)) * a  # inside the box: hovering is admissible
    expected = np.max(np.abs(d) / (a + np.sign(d) * w), axis=-1)
    np.testing.assert_allclose(edge_costs(d, w, BoxControl(tuple(a)), TimeCost()), expected,
                               rtol=CLOSED_RTOL)


@pytest.mark.parametrize(
    ("control", "d", "w", "time"),
    [
        (BoxControl((10.0, 10.0)), (-1.0, 0.0), (20.0, 0.0), np.inf),  # upwind, too strong
        (BoxControl((10.0, 10.0)), (0.0, 1.0), (20.0, 0.0), np.inf),  # cannot hold x1
        (BoxControl((10.0, 10.0)), (1.0, 1.0), (20.0, 0.0), 0.1),  # the single rate tau = 10
        (BoxControl((10.0, 10.0)), (1.0, 1.01), (20.0, 0.0), np.inf),  # just misses it
        (BoxControl((10.0, 10.0)), (0.0, 1.0), (10.0, 0.0), 0.1),  # wind on the box's edge
        (DiskControl(10.0), (-1.0, 0.0), (20.0, 0.0), np.inf),
        (DiskControl(10.0), (0.0, 1.0), (10.0, 0.0), np.inf),  # |w| = V, d perpendicular
        (DiskControl(10.0), (-1.0, 0.0), (10.0, 0.0), np.inf),  # |w| = V, straight upwind
        (DiskControl(10.0), (1.0, 0.0), (10.0, 0.0), 0.05),  # g = 20
        (DiskControl(10.0), (3.0, 4.0), (20.0, 0.0), np.inf),  # outside the cone
    ],
)
def test_feasibility_boundaries(control, d, w, time):
    d_, w_ = np.array([d]), np.array([w])
    t = solve_segments(d_, w_, control, TimeCost())
    f = solve_segments(d_, w_, control, FuelCost())
    np.testing.assert_allclose(t.cost, [time], rtol=CLOSED_RTOL)
    if np.isinf(time):
        for sol in (t, f):
            assert not sol.feasible[0]
            assert sol.cost[0] == np.inf and sol.duration[0] == np.inf
            assert np.isnan(sol.control).all()
    else:
        assert f.feasible[0] and control.contains(f.control).all()


def _random_segments(rng, n, vmax):
    d = rng.normal(size=(n, 2))
    d *= rng.uniform(0.5, 5.0, (n, 1)) / np.linalg.norm(d, axis=-1, keepdims=True)
    w = rng.normal(size=(n, 2))
    w *= rng.uniform(0.3, 1.6 * vmax, (n, 1)) / np.linalg.norm(w, axis=-1, keepdims=True)
    return d, w


def _brute_force(d, w, control, running_cost, m=20001):
    """Best sampled cost over a geometric grid of durations; inf where none admissible.

    Admissibility is decided by ``control.contains`` on ``u = d / dt - w`` alone,
    independently of the closed-form rate intervals. Every feasible duration satisfies
    ``dt >= |d| / (|w| + max ||u||)``; the grid runs from there to well past the free
    fuel minimiser ``d.w / |w|^2 <= |d| / |w|``.
    """
    nd = np.linalg.norm(d, axis=-1)
    nw = np.linalg.norm(w, axis=-1)
    t_lo = nd / (nw + control.max_speed) * (1 - 1e-12)
    t_hi = np.maximum(1e3 * t_lo, 4.0 * nd / nw)
    frac = np.linspace(0.0, 1.0, m)
    dt = t_lo[:, None] * (t_hi / t_lo)[:, None] ** frac  # (E, m)
    u = d[:, None, :] / dt[..., None] - w[:, None, :]
    ok = control.contains(u)
    c = running_cost(np.zeros_like(u), u) * dt
    return np.where(ok, c, np.inf).min(axis=1)


@pytest.mark.parametrize("control", [BoxControl((3.0, 1.5)), DiskControl(2.5)],
                         ids=["box", "disk"])
@pytest.mark.parametrize(
    "cost",
    [TimeCost(), FuelCost(),
     CustomCost(lambda p, u: 1.0 + np.einsum("...k,...k->...", u, u), name="time+energy")],
    ids=["time", "fuel", "custom"],
)
def test_closed_forms_against_brute_force(control, cost):
    rng = np.random.default_rng(2024)
    d, w = _random_segments(rng, 150, control.max_speed)
    mid = np.zeros_like(d)
    sol = solve_segments(d, w, control, cost, mid)
    brute = _brute_force(d, w, control, cost)
    feasible = sol.feasible
    assert 10 < np.count_nonzero(~feasible) < 140  # both regimes are exercised
    # infeasible: no sampled duration is admissible either
    assert np.all(np.isinf(brute[~feasible]))
    # feasible: the returned control is admissible and flies d in dt ...
    assert np.all(control.contains(sol.control[feasible]))
    np.testing.assert_allclose((w + sol.control)[feasible] * sol.duration[feasible, None],
                               d[feasible], rtol=KINEMATIC_RTOL, atol=1e-12)
    np.testing.assert_allclose(sol.cost[feasible],
                               cost(mid, sol.control)[feasible] * sol.duration[feasible],
                               rtol=CLOSED_RTOL, atol=1e-15)
    # ... no sampled admissible duration does better ...
    slack = CONTAINS_SLACK if not isinstance(cost, CustomCost) else NUMERIC_RTOL
    sampled = np.isfinite(brute)
    assert np.all(sol.cost[sampled] <= brute[sampled] * (1 + slack) + slack)
    # ... and the sampling gets close to it
    both = feasible & sampled
    assert np.count_nonzero(both) > 10
    np.testing.assert_allclose(brute[both], sol.cost[both], rtol=BRUTE_RTOL, atol=BRUTE_RTOL)


@pytest.mark.parametrize("control", [BoxControl((3.0, 1.5)), DiskControl(2.5)],
                         ids=["box", "disk"])
def test_time_optimum_is_sharp(control):
    # a duration 0.1% shorter than the optimum needs an inadmissible control (a tighter
    # step would drown in the 1e-9 slack of ``contains`` where the ground speed along the
    # binding axis is tiny, e.g. a crosswind within 2e-4 of the bound)
    rng = np.random.default_rng(5)
    d, w = _random_segments(rng, 200, control.max_speed)
    sol = solve_segments(d, w, control, TimeCost())
    f = sol.feasible
    faster = d[f] / (sol.duration[f, None] * (1 - 1e-3)) - w[f]
    assert not np.any(control.contains(faster))


@pytest.mark.parametrize("control", [BoxControl((3.0, 1.5)), DiskControl(2.5)],
                         ids=["box", "disk"])
def test_numeric_path_matches_closed_forms(control):
    # CustomCost runs windgraph's numeric (bounded Brent) solver per edge
    rng = np.random.default_rng(99)
    d, w = _random_segments(rng, 120, control.max_speed)
    mid = rng.uniform(-10.0, 10.0, d.shape)
    one = CustomCost(lambda p, u: np.ones(u.shape[:-1]), name="one")
    speed = CustomCost(lambda p, u: np.hypot(u[..., 0], u[..., 1]), name="airspeed")
    for numeric, exact in ((one, TimeCost()), (speed, FuelCost())):
        got = solve_segments(d, w, control, numeric, mid)
        want = solve_segments(d, w, control, exact)
        np.testing.assert_array_equal(got.feasible, want.feasible)
        f = want.feasible
        np.testing.assert_allclose(got.cost[f], want.cost[f], rtol=NUMERIC_RTOL,
                                   atol=NUMERIC_RTOL)
        assert np.all(control.contains(got.control[f]))


def test_custom_cost_uses_the_midpoint():
    # L(m, u) = 1 + m1^2 does not depend on u: the fastest flight is best, scaled by L(m)
    rng = np.random.default_rng(8)
    control = DiskControl(3.0)
    d, w = _random_segments(rng, 50, control.max_speed)
    mid = rng.uniform(-2.0, 2.0, d.shape)
    custom = CustomCost(lambda p, u: 1.0 + p[..., 0] ** 2)
    got = edge_costs(d, w, control, custom, mid)
    time = edge_costs(d, w, control, TimeCost())
    f = np.isfinite(time)
    np.testing.assert_allclose(got[f], (1.0 + mid[f, 0] ** 2) * time[f], rtol=NUMERIC_RTOL)
    assert np.all(np.isinf(got[~f]))
    with pytest.raises(WindgraphError, match=r"^midpoints must be given"):
        edge_costs(d, w, control, custom)  # a custom cost needs the midpoints


def test_vectorised_equals_one_by_one_and_inputs_untouched():
    rng = np.random.default_rng(21)
    control = BoxControl((2.0, 2.5))
    d, w = _random_segments(rng, 40, control.max_speed)
    d0, w0 = d.copy(), w.copy()
    for cost in (TimeCost(), FuelCost()):
        batch = solve_segments(d, w, control, cost)
        for e in range(len(d)):
            one = solve_segments(d[e:e + 1], w[e:e + 1], control, cost)
            np.testing.assert_array_equal(one.cost, batch.cost[e:e + 1])
            np.testing.assert_array_equal(one.duration, batch.duration[e:e + 1])
        np.testing.assert_array_equal(edge_costs(d, w, control, cost), batch.cost)
    np.testing.assert_array_equal(d, d0)
    np.testing.assert_array_equal(w, w0)


def test_costs_are_directed():
    # reversing a segment in wind changes its cost; without wind it does not
    rng = np.random.default_rng(4)
    d = rng.normal(size=(30, 2))
    w = np.tile([1.0, 0.5], (30, 1))
    for control in (BoxControl((2.0, 2.0)), DiskControl(2.0)):
        for cost in (TimeCost(), FuelCost()):
            there = edge_costs(d, w, control, cost)
            back = edge_costs(-d, w, control, cost)
            assert np.all(there != back)
            calm = np.zeros_like(w)
            np.testing.assert_allclose(edge_costs(d, calm, control, cost),
                                       edge_costs(-d, calm, control, cost), rtol=CLOSED_RTOL)

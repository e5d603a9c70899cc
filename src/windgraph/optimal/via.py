"""Via paths: two closed-form legs meeting on a barrier's boundary, and the gate lower
bound that certifies them."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from ..errors import WindgraphError
from ..model.barriers import Barrier, Circle
from ..model.costs import TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..validation import as_point
from .checks import FEASIBILITY_RTOL, _extent, path_violation
from .closed_forms import (
    ClosedFormWind,
    WindFamily,
    _least_time,
    _unit,
    closed_form_wind,
    straight_line_optimal,
    time_optimal_rotating,
)
from .result import Method, MethodKind, OptimalPath

#: Points of a barrier's boundary tried as via points (plus its corners).
VIA_SAMPLES = 32
#: Samples of each leg of a via path (its chords must be short for the clearance check).
VIA_LEG_SAMPLES = 1001


def _has_legs(problem: Problem) -> bool:
    """Whether the least cost between two free points has a closed form for ``problem``."""
    wind = closed_form_wind(problem.wind)
    return wind is not None and (
        wind.family is WindFamily.UNIFORM or isinstance(problem.cost, TimeCost))


def _legs_wind(problem: Problem) -> ClosedFormWind:
    wind = closed_form_wind(problem.wind)
    if wind is None or not _has_legs(problem):
        raise TypeError("closed-form legs need a rotation wind with a TimeCost or a uniform wind")
    return wind


def _leg_cost(problem: Problem, start, target) -> float:
    """Least cost between two points ignoring barriers and domain (closed form)."""
    wind = _legs_wind(problem)
    if wind.family is WindFamily.ROTATION:
        return _least_time(start, target, wind.omega, problem.control)
    if not np.any(target != start):
        return 0.0
    seg = solve_segments_unchecked((target - start)[None, :], wind.drift[None, :],
                         problem.control, problem.cost)
    return float(seg.cost[0])


def _leg(problem: Problem, start, target, samples: int) -> OptimalPath:
    wind = _legs_wind(problem)
    if wind.family is WindFamily.ROTATION:
        return time_optimal_rotating(start, target, wind.omega, problem.control,
                                     samples=samples)
    return straight_line_optimal(start, target, wind.drift, problem.control,
                                 problem.cost, samples=samples)


def _boundary(barrier: Barrier, bounds) -> tuple[Callable[[NDArray], NDArray], float,
                                                 NDArray[np.float64]]:
    """The barrier's boundary inside the domain as ``point(s)`` of the arc length ``s``.

    Returns the map (shape (S,) -> (S, 2)), the perimeter and the arc lengths of the
    corners (vertices of a polygonal barrier clipped to the domain; none for a circle).
    A circle's points sit a relative ``1e-12`` outside it, so that they are not inside.
    """
    if isinstance(barrier, Circle):
        c = np.asarray(barrier.center, dtype=float)
        r = barrier.radius * (1 + 1e-12)
        return (lambda s: c + r * _unit(np.asarray(s) / r)), 2 * np.pi * r, np.zeros(0)
    box = shapely.box(*bounds[:, 0], *bounds[:, 1])
    poly = barrier.as_polygon(bounds).intersection(box)
    if poly.is_empty or not isinstance(poly, shapely.Polygon):
        poly = shapely.Polygon()
    ring = poly.exterior
    corners = np.asarray(ring.coords)[:-1] if not poly.is_empty else np.zeros((0, 2))
    along = np.array([ring.project(shapely.Point(v)) for v in corners])

    def point(s):
        return shapely.get_coordinates(shapely.line_interpolate_point(ring, np.asarray(s)))

    return point, float(ring.length), along


def _via_path(problem: Problem, start, target, index: int) -> OptimalPath | None:
    """Best path made of two closed-form legs meeting on the boundary of barrier ``index``.

    The meeting point is the best of the barrier's corners and :data:`VIA_SAMPLES` points
    of its boundary whose two legs stay clear, refined along the boundary (bounded
    Brent, a path that does not stay clear counting as ``inf``). When the constrained
    optimum touches the barrier at one point only (the paper's wedge: at its apex), this
    is that optimum. Cost: two closed forms per point tried, about 40 ms each.
    """
    bounds, barriers = problem.grid.bounds, problem.barriers
    tol = FEASIBILITY_RTOL * _extent(bounds)
    point, perimeter, corners = _boundary(barriers[index], bounds)
    if perimeter == 0.0:
        return None
    along = np.concatenate([corners, np.linspace(0.0, perimeter, VIA_SAMPLES, endpoint=False)])
    points = point(along)
    ok = ~problem.blocked(points) & problem.grid.contains(points)
    along = np.unique(along[ok])
    cache: dict[float, tuple[float, OptimalPath | None]] = {}

    def attempt(s: float) -> float:
        s = float(np.mod(s, perimeter))
        if s not in cache:
            v = point(np.array([s]))[0]
            path = None
            if not problem.blocked(v) and problem.grid.contains(v):
                first = _leg(problem, start, v, VIA_LEG_SAMPLES)
                second = _leg(problem, v, target, VIA_LEG_SAMPLES)
                both = np.concatenate([first.positions, second.positions[1:]])
                # a leg that enters the barrier right at v can do so between two samples:
                # probe a hair along each leg's velocity at v (first-order clearance)
                wind_v = problem.wind(v[None, :])[0]
                probes = np.stack([v - _step_along(wind_v + first.controls[-1], tol),
                                   v + _step_along(wind_v + second.controls[0], tol)])
                if (np.isfinite(first.cost + second.cost)
                        and not problem.blocked(probes).any()
                        and path_violation(both, bounds, barriers) <= tol):
                    path = OptimalPath(
                        first.cost + second.cost,
                        np.concatenate([first.times, first.times[-1] + second.times[1:]]),
                        both, np.concatenate([first.controls[:-1], second.controls]),
                        Method(MethodKind.VIA_POINT, closed_form=first.found_by.closed_form,
                               via_point=(float(v[0]), float(v[1])), via_barrier=index))
            cache[s] = (path.cost if path is not None else np.inf, path)
        return cache[s][0]

    costs = np.array([attempt(x) for x in along])
    if not np.any(np.isfinite(costs)):
        return None
    k = int(np.argmin(costs))
    s0 = float(along[k])
    step = 1e-4 * perimeter
    if min(attempt(s0 - step), attempt(s0 + step)) < costs[k]:
        lo = along[k - 1] if k > 0 else along[-1] - perimeter
        hi = along[k + 1] if k + 1 < len(along) else along[0] + perimeter
        minimize_scalar(attempt, bounds=(lo, hi), method="bounded",
                        options={"xatol": 1e-7 * perimeter, "maxiter": 40})
    return min((path for _, path in cache.values() if path is not None),
               key=lambda path: path.cost)


def _step_along(velocity: NDArray[np.float64], tol: float) -> NDArray[np.float64]:
    """A displacement of length ``10 tol`` along ``velocity`` (zero for a zero velocity)."""
    norm = float(np.hypot(*velocity))
    return velocity * (10 * tol / norm) if norm > 0 else np.zeros(2)


def gate_lower_bound(
    problem: Problem,
    start: ArrayLike,
    target: ArrayLike,
    gate: ArrayLike,
    *,
    samples: int = 65,
) -> tuple[float, NDArray[np.float64]]:
    """Least cost of a path through the segment ``gate``, barriers and domain ignored.

    ``min over v in gate of c(I, v) + c(v, T)``, each term a closed form. Every path that
    crosses the gate costs at least this; so when the gate separates start from target
    in the free space (with the barriers and the domain's edge), it is a **lower bound**
    of the constrained optimum, and a path that attains it is optimal.

    Parameters
    ----------
    problem : Problem
        Rotation wind with a TimeCost, or a uniform wind.
    start, target : array_like, shape (2,)
    gate : array_like, shape (2, 2)
        The gate's end points (length units).
    samples : int
        Points of the gate scanned before a bounded Brent refinement.

    Returns
    -------
    cost : float
    point : ndarray, shape (2,)
        Where the least path crosses the gate.
    """
    start = as_point(start, "start")
    target = as_point(target, "target")
    g = np.asarray(gate, dtype=float)
    if g.shape != (2, 2) or not np.all(np.isfinite(g)):
        raise WindgraphError(f"gate must be two finite points, shape (2, 2), got {g.shape}")
    if not _has_legs(problem):
        raise TypeError("gate_lower_bound needs a RotationWind with a TimeCost or a UniformWind")

    def total(lam: float) -> float:
        v = g[0] + lam * (g[1] - g[0])
        return _leg_cost(problem, start, v) + _leg_cost(problem, v, target)

    lams = np.linspace(0.0, 1.0, samples)
    costs = np.array([total(x) for x in lams])
    k = int(np.argmin(costs))
    res = minimize_scalar(total, bounds=(lams[max(k - 1, 0)], lams[min(k + 1, samples - 1)]),
                          method="bounded", options={"xatol": 1e-10})
    lam = float(res.x) if res.fun < costs[k] else float(lams[k])
    return min(float(res.fun), float(costs[k])), g[0] + lam * (g[1] - g[0])


"""Certified lower bounds on a pair's optimal cost, where the wind gives one in closed form.

The refinement finds local optima of a discretised problem; a lower bound on the
continuous optimum says how far from the best any trajectory could still be. Barriers
and the domain's edges only take trajectories away, so the optimum of the free plane
bounds the optimum with them. Two winds (a :class:`~windgraph.model.wind.RigidMotion`)
have that optimum in closed form (:mod:`windgraph.optimal.closed_forms`):

* **Uniform wind**, time or fuel: the straight leg with eq. 10's constant control
  (:func:`~windgraph.optimal.closed_forms.straight_line_optimal`: the cost of a
  displacement is convex and positively homogeneous, so no path does better; ``inf``
  where the wind makes the end unreachable).
* **Rotation** about ``c`` (``omega != 0``; a drift moves ``c`` to where the wind
  vanishes), fuel: ``| |p1 - c| - |p0 - c| |``
  (:func:`~windgraph.optimal.closed_forms.fuel_optimal_rotating`: the wind is tangent to
  the circles about ``c``, so only the control moves the UAV across them,
  ``|d|p - c| / dt| <= ||u||``), evaluated as ``|(p1 - p0) . (p0 + p1 - 2 c)| /
  (|p0 - c| + |p1 - c|)``: the difference of the two radii loses every digit where the
  centre is far (a slow rotation with a drift: the wind nearly uniform); no bound where
  the centre is too far to represent.

The refinement's eq. 10 chains obey these bounds too, leg by leg: in a uniform wind a
leg is priced exactly; in the rotation a leg's midpoint wind is perpendicular to
``m - c`` at its midpoint ``m``, and ``| |p1 - c| - |p0 - c| | = |d . (m - c)| /
((|p0 - c| + |p1 - c|) / 2) <= |d . e_m| = |v . e_m| <= ||v||``, ``v = d - w(m) dt`` the
leg's air path. So a chain never costs less than its pair's bound, and one that reaches
it is optimal to within what is left.

Any other wind, cost or control set gets the trivial bound 0 (time in the rotation too:
its free-plane optimum, :func:`~windgraph.optimal.closed_forms.time_optimal_rotating`,
is a root search of some 30 ms a pair with a box, and a time pair rarely has more than
one seed: the drift seeds are for fuel).

**With the barriers** (:func:`route_bound`, fuel in the rotation): in polar coordinates
``(rho, theta)`` about ``c``, ``rho' = u . e_rho`` and ``theta' = (u . e_theta) / rho -
omega`` (the wind turns the UAV clockwise for ``omega > 0``). A trajectory that avoids
``c`` has a continuous angle, which goes from the start's to the target's the short or
the long way round (plus whole turns), and reaches every angle in between for a first
time, in order, at a radius that the ray from ``c`` at that angle has free (outside the
barriers, inside the domain). So:

* its radial fuel ``int |u . e_rho| dt`` is at least the least total variation of a
  radius that starts at ``|p0 - c|``, meets each such ray's free radii in turn and ends
  at ``|p1 - c|`` (a dynamic programme over the rays of a fixed fan of directions; at
  least ``|p0 - c| + |p1 - c| - 2 rho_min`` too, ``rho_min`` its least radius);
* turning a net ``Delta > 0`` against the wind (anticlockwise for ``omega > 0``) needs
  ``int (u . e_theta) / rho dt = Delta + |omega| T``; with ``||u|| <= U`` (the control
  set's largest speed) and ``rho >= rho_min``, ``T >= Delta / (U / rho_min - |omega|)``
  and the tangential fuel is at least ``rho_min Delta U / (U - |omega| rho_min)`` (none
  is possible where ``|omega| rho_min >= U``); with the wind, time is free and the
  tangential fuel may be 0;
* ``int ||u|| dt >= || (int |u_rho| dt, int |u_theta| dt) ||`` (Minkowski), minimised
  over ``rho_min`` (on a partition, each piece taken at its worst end);
* a trajectory through ``c`` costs at least ``|p0 - c| + |p1 - c|``.

The least over the two ways round and through ``c`` is a bound on the optimum with the
barriers (:data:`ROUTE_RAYS` directions; more only tighten it). The rays are cut from
the domain less the barriers, each shrunk on its own (:data:`ROUTE_SLACK_RTOL`: two
barriers that share an edge leave it free, as neither open set holds it); more than
:data:`ROUTE_MAX_VERTICES` polygon vertices give the free plane's bound. It holds for trajectories,
not leg by leg for eq. 10 chains: a chain's long chord can pass a barrier's corner nearer
``c`` than both its ends, and eq. 10 prices only the ends' radii (a refined chain more
than 0.1 % below it is mispriced, and optimised again: ``api.BOUND_MISPRICE_RTOL``). On
the paper's wedge
it is what keeps the pairs that must dive beneath the wedge's apex out of the assignment:
UAV 2 to target 3 of the fuel fleet, ``(80, 0)`` to ``(70, 20)``, is at least 32.8 (its
optimum 40.5: with the wind round under the apex, ``(80 - 60) + (72.8 - 60)``; against
it, 35.1), where the free plane's bound says 7.2.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from ..model.barriers import Circle
from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import FuelCost, TimeCost
from ..model.problem import Problem
from ..model.wind import rigid_motion_of
from ..optimal.closed_forms import straight_line_optimal

#: :func:`route_bound`: the fan of ray directions about the centre.
ROUTE_RAYS = 720
#: :func:`route_bound`: pieces of the partition of the least radius.
ROUTE_RADIUS_PIECES = 256
#: :func:`route_bound`: the barriers shrink by this fraction of the coordinates' size
#: (:func:`_slack`) before the rays are cut, each ray's free radii widen by as much, and
#: the bound is lowered by twice as much: the free radii a superset, whatever the rounding
#: and the barriers' own tolerance (``BOUNDARY_TOL``, 1e-9 of the numbers involved).
ROUTE_SLACK_RTOL = 4e-9
#: :func:`route_bound` gives the free plane's bound where the barriers' polygons (but the
#: circles') have more vertices than this in all: cutting the rays takes seconds there
#: (a star of 1,000 vertices, 0.8 s; 2,000, 12 s before only the rays that meet a barrier
#: were cut).
ROUTE_MAX_VERTICES = 512
#: :func:`route_bound` gives no more than the free plane's bound where the centre is more
#: than this many extents from the domain's centre (the radii's differences lose digits).
ROUTE_MAX_CENTER_EXTENTS = 10.0


def rotation_center(omega: float, drift: NDArray[np.float64]) -> NDArray[np.float64]:
    """Where ``w = omega (x2, -x1) + drift`` vanishes, shape (2,); ``omega != 0``."""
    return np.array([drift[1], -drift[0]], dtype=float) / omega


def lower_bound(problem: Problem, start: NDArray[np.float64],
                target: NDArray[np.float64]) -> float:
    """A lower bound on the least cost from ``start`` to ``target`` (see the module).

    Parameters
    ----------
    problem : Problem
    start, target : ndarray, shape (2,)
        Length units.

    Returns
    -------
    float
        Cost units (time or fuel); 0 where no bound is known, ``inf`` where the pair is
        provably unreachable.
    """
    motion = rigid_motion_of(problem.wind)
    cost, control = problem.cost, problem.control
    if (motion is None or not isinstance(cost, TimeCost | FuelCost)
            or (axis_limits_of(control) is None and radial_limit_of(control) is None)):
        return 0.0
    drift = np.asarray(motion.drift, dtype=float)
    if motion.omega == 0.0:
        return straight_line_optimal(start, target, drift, control, cost, samples=2).cost
    if not isinstance(cost, FuelCost):
        return 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        center = rotation_center(motion.omega, drift)
        radii = float(np.hypot(*(start - center)) + np.hypot(*(target - center)))
        if not (np.all(np.isfinite(center)) and np.isfinite(radii)):
            return 0.0
        across = abs(float(np.dot(target - start, start + target - 2.0 * center)))
    return across / radii if radii > 0.0 else 0.0


def reaches_bound(cost: float, bound: float, rtol: float) -> bool:
    """Whether ``cost`` is within ``rtol`` above a positive, finite ``bound``: no path can
    cost less by more than that fraction."""
    return 0.0 < bound < np.inf and cost <= bound * (1.0 + rtol)


def route_bound(problem: Problem, start: NDArray[np.float64],
                target: NDArray[np.float64]) -> float:
    """A lower bound on the least cost from ``start`` to ``target`` with the barriers and
    the domain's edges (fuel in a rotation, see the module); elsewhere
    :func:`lower_bound`. Never below :func:`lower_bound`.

    Parameters
    ----------
    problem : Problem
    start, target : ndarray, shape (2,)
        Length units, free points of the domain.

    Returns
    -------
    float
        Cost units; ``inf`` where the pair is provably unreachable.
    """
    free = lower_bound(problem, start, target)
    motion = rigid_motion_of(problem.wind)
    if (motion is None or motion.omega == 0.0 or not isinstance(problem.cost, FuelCost)
            or not math.isfinite(free)):
        return free
    fan = _ray_fan(problem)
    if fan is None:
        return free
    return max(free, _swept_bound(fan, start, target))


@dataclass(frozen=True)
class _RayFan:
    """The free radii of :data:`ROUTE_RAYS` rays from the rotation's centre.

    Attributes
    ----------
    center : ndarray, shape (2,)
        Length units.
    angles : ndarray, shape (ROUTE_RAYS,)
        Ray ``j``'s angle, ``2 pi j / ROUTE_RAYS`` (rad, anticlockwise from the x1 axis).
    first : ndarray, shape (ROUTE_RAYS + 1,)
        Ray ``j`` is free on the closed intervals ``[low[i], high[i]]`` of the ``i`` in
        ``first[j] <= i < first[j + 1]``; a ray with none is blocked throughout.
    low, high : ndarray, shape (F,)
        Length units, sorted by ray.
    omega : float
        The rotation's rate (rad per time unit; the wind turns clockwise for ``omega > 0``).
    speed : float
        The control set's largest speed (length per time unit).
    through_center : bool
        Whether a trajectory can pass the centre.
    slack : float
        By how much the barriers shrank and the free radii widened (length units).
    """

    center: NDArray[np.float64]
    angles: NDArray[np.float64]
    first: NDArray[np.intp]
    low: NDArray[np.float64]
    high: NDArray[np.float64]
    omega: float
    speed: float
    through_center: bool
    slack: float


_FANS: weakref.WeakKeyDictionary[Problem, _RayFan | None] = weakref.WeakKeyDictionary()


def _ray_fan(problem: Problem) -> _RayFan | None:
    """The problem's :class:`_RayFan` (once per problem), or ``None`` where the centre is
    too far or the control set has no largest speed."""
    if problem in _FANS:
        return _FANS[problem]
    fan = None
    motion = rigid_motion_of(problem.wind)
    control = problem.control  # a box or a disk, as for lower_bound
    speed = (control.max_speed if axis_limits_of(control) is not None
             or radial_limit_of(control) is not None else None)
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    assert motion is not None
    with np.errstate(over="ignore", invalid="ignore"):
        center = rotation_center(motion.omega, np.asarray(motion.drift, dtype=float))
    middle = bounds.mean(axis=1)
    if (speed is not None and np.all(np.isfinite(center))
            and np.hypot(*(center - middle)) <= ROUTE_MAX_CENTER_EXTENTS * extent):
        shapes = [barrier.as_polygon(bounds) for barrier in problem.barriers]
        corners = [shapely.get_coordinates(shape) for shape in shapes]
        if sum(len(c) for c, barrier in zip(corners, problem.barriers, strict=True)
               if not isinstance(barrier, Circle)) > ROUTE_MAX_VERTICES:
            _FANS[problem] = None
            return None
        slack = _slack(bounds, extent, corners)
        # each shrunk on its own: two barriers that share an edge leave it free (neither
        # open set holds it), which their union's interior would not
        blocked = shapely.union_all([shape.buffer(-slack, join_style="mitre")
                                     for shape in shapes])
        box = shapely.box(bounds[0, 0], bounds[1, 0], bounds[0, 1], bounds[1, 1])
        reach = float(np.max(np.hypot(*(np.array(box.exterior.coords) - center).T))) + extent
        angles = 2.0 * np.pi * np.arange(ROUTE_RAYS) / ROUTE_RAYS
        ends = center + reach * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        rays = shapely.intersection(shapely.linestrings(
            np.stack([np.broadcast_to(center, ends.shape), ends], axis=1)), box)
        if not blocked.is_empty:  # cut only the rays that meet a barrier
            shapely.prepare(blocked)
            hit = shapely.intersects(rays, blocked)
            rays[hit] = shapely.difference(rays[hit], blocked)
        parts, ray = shapely.get_parts(rays, return_index=True)
        keep = np.isin(shapely.get_type_id(parts), (0, 1)) & ~shapely.is_empty(parts)
        # (segments, and points: touches)
        parts, ray = parts[keep], ray[keep]
        coords, part = shapely.get_coordinates(parts, return_index=True)
        radii = np.hypot(*(coords - center).T)
        firsts = np.searchsorted(part, np.arange(len(parts)))  # each part's first point
        order = np.argsort(ray, kind="stable")
        low = np.minimum.reduceat(radii, firsts) if len(parts) else np.zeros(0)
        high = np.maximum.reduceat(radii, firsts) if len(parts) else np.zeros(0)
        first = np.searchsorted(ray[order], np.arange(ROUTE_RAYS + 1))
        point = shapely.Point(center)
        fan = _RayFan(center, angles, first, low[order] - slack, high[order] + slack,
                      float(motion.omega), speed,
                      bool(box.covers(point) and not blocked.contains(point)), slack)
    _FANS[problem] = fan
    return fan


def _slack(bounds: NDArray[np.float64], extent: float,
           corners: list[NDArray[np.float64]]) -> float:
    """:data:`ROUTE_SLACK_RTOL` of the largest coordinate of the domain (``bounds`` (2,
    2)) and of the barriers' polygons (``corners``, each (V, 2)), plus the ``extent``."""
    size = max([float(np.max(np.abs(bounds)))]
               + [float(np.max(np.abs(c))) for c in corners if len(c)])
    return ROUTE_SLACK_RTOL * (1.0 + size + extent)


def _swept_bound(fan: _RayFan, start: NDArray[np.float64], target: NDArray[np.float64]
                 ) -> float:
    """The least of the bounds of the two ways round the centre and through it (see the
    module)."""
    r0 = float(np.hypot(*(start - fan.center)))
    r1 = float(np.hypot(*(target - fan.center)))
    slack = fan.slack
    if min(r0, r1) <= slack:  # an end at the centre: no angle to sweep
        return 0.0
    theta0 = math.atan2(*(start - fan.center)[::-1])
    theta1 = math.atan2(*(target - fan.center)[::-1])
    anticlockwise = (theta1 - theta0) % (2.0 * np.pi)
    upwind = 1.0 if fan.omega > 0 else -1.0  # anticlockwise against a clockwise wind
    best = r0 + r1 if fan.through_center else math.inf
    for sign, sweep in ((1.0, anticlockwise), (-1.0, 2.0 * np.pi - anticlockwise)):
        radial = _radial_variation(fan, theta0, sign, sweep, r0, r1)
        if sign == upwind and sweep > 0.0 and math.isfinite(radial):
            radial = _against_the_wind(fan, sweep, radial, r0, r1)
        best = min(best, radial)
    return max(best - 2.0 * slack, 0.0)


def _radial_variation(fan: _RayFan, theta0: float, sign: float, sweep: float, r0: float,
                      r1: float) -> float:
    """The least total variation of a radius from ``r0`` to ``r1`` that meets, in turn,
    the free radii of every ray of the fan strictly within ``sweep`` radians of
    ``theta0`` (anticlockwise for ``sign`` +1); ``inf`` where a ray is blocked. Rays
    free on all of ``[min(r0, r1), max(r0, r1)]`` are left out (fewer rays only lower
    it). The least is attained on the intervals' ends and ``r0``, ``r1`` (a linear
    programme's vertex), a dynamic programme over those candidates."""
    ahead = (sign * (fan.angles - theta0)) % (2.0 * np.pi)
    inside = np.flatnonzero((ahead > 0.0) & (ahead < sweep))
    if np.any(fan.first[inside + 1] == fan.first[inside]):  # a ray blocked throughout
        return math.inf
    lo, hi = min(r0, r1), max(r0, r1)
    covered = np.zeros(ROUTE_RAYS, dtype=bool)
    of_interval = np.repeat(np.arange(ROUTE_RAYS), np.diff(fan.first))  # each one's ray
    covered[of_interval[(fan.low <= lo) & (fan.high >= hi)]] = True
    rays = inside[~covered[inside]]
    if len(rays) == 0:
        return hi - lo
    rays = rays[np.argsort(ahead[rays])]
    starts, stops = fan.first[rays], fan.first[rays + 1]
    chosen = np.concatenate([np.arange(a, b) for a, b in zip(starts, stops, strict=True)])
    candidates = np.unique(np.concatenate([[r0, r1], fan.low[chosen], fan.high[chosen]]))
    value = np.where(candidates == r0, 0.0, np.inf)
    for a, b in zip(starts, stops, strict=True):
        value = _moved(value, candidates)
        free = np.zeros(len(candidates), dtype=bool)
        for low, high in zip(fan.low[a:b], fan.high[a:b], strict=True):
            free |= (candidates >= low) & (candidates <= high)
        value = np.where(free, value, np.inf)
        if not np.any(np.isfinite(value)):
            return math.inf
    return float(_moved(value, candidates)[candidates == r1][0])


def _moved(value: NDArray[np.float64], at: NDArray[np.float64]) -> NDArray[np.float64]:
    """``min_j value[j] + |at[i] - at[j]|`` for each ``i`` (``at`` sorted ascending)."""
    below = at + np.minimum.accumulate(value - at)
    above = np.minimum.accumulate((value + at)[::-1])[::-1] - at
    return np.minimum(below, above)


def _against_the_wind(fan: _RayFan, sweep: float, radial: float, r0: float,
                      r1: float) -> float:
    """The bound of a way round against the wind by ``sweep`` radians whose radial fuel
    is at least ``radial``: least over the least radius ``rho_min`` (see the module)."""
    edges = np.linspace(0.0, min(r0, r1), ROUTE_RADIUS_PIECES + 1)
    low, high = edges[:-1], edges[1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        spare = fan.speed - abs(fan.omega) * low
        tangential = np.where(spare > 0.0, low * sweep * fan.speed / spare, np.inf)
    across = np.maximum(radial, r0 + r1 - 2.0 * high)
    return float(np.min(np.hypot(across, tangential)))

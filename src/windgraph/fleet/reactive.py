"""The reactive baseline: ORCA (optimal reciprocal collision avoidance) layered on eq. 11.

Van den Berg, Guy, Lin and Manocha, "Reciprocal n-body collision avoidance" (ISRR 2009),
as in the RVO2 library: every control update each UAV takes the roadmap guidance's
velocity as its *preferred* ground velocity ``w(p) + u*`` and replaces it by the closest
velocity that satisfies one half-plane per neighbour (its share of avoiding a collision
within ``time_horizon``) and its control set (a disk of air speed around the wind; a box
control is used through its inscribed disk). The velocity is found by RVO2's incremental
2-D linear program; when the half-planes leave no admissible velocity, by its 3-D
program, which minimises the largest violation. A UAV that has arrived holds at its
target and is avoided by the others alone (it takes no share).

Nothing is planned: the separation is whatever the reactive layer achieves in flight.
This module is the baseline the planners of :mod:`windgraph.fleet.deconfliction` are
measured against (``bench/separation.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import TimeCost
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..online.guidance import FleetGuidance
from ..optimal.checks import path_violation
from ..validation import as_points
from .separation import SeparationReport, sampled_separation_report

_EPS = 1e-9


def _det(a, b) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _lp1(points, dirs, k, radius, opt, direction_opt):
    """1-D program on line ``k`` (RVO2's linearProgram1); returns the point or None."""
    p, d = points[k], dirs[k]
    dot = float(p @ d)
    disc = dot * dot + radius * radius - float(p @ p)
    if disc < 0.0:
        return None
    root = np.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(k):
        denom = _det(d, dirs[i])
        numer = _det(dirs[i], p - points[i])
        if abs(denom) <= _EPS:
            if numer < 0.0:
                return None
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        t = t_right if float(opt @ d) > 0 else t_left
    else:
        t = min(max(float(d @ (opt - p)), t_left), t_right)
    return p + t * d


def _lp2(points, dirs, radius, opt, direction_opt=False):
    """2-D program (RVO2's linearProgram2): closest to ``opt`` in the disk and half-planes.

    Returns ``(index of the first line that failed or len(lines), result)``.
    """
    if direction_opt:
        result = opt * radius
    elif float(opt @ opt) > radius * radius:
        result = opt / np.sqrt(float(opt @ opt)) * radius
    else:
        result = opt.copy()
    for k in range(len(points)):
        if _det(dirs[k], points[k] - result) > 0.0:  # result violates line k
            found = _lp1(points, dirs, k, radius, opt, direction_opt)
            if found is None:
                return k, result
            result = found
    return len(points), result


def _lp3(points, dirs, n_static, begin, radius, result):
    """3-D program (RVO2's linearProgram3): least violation when the 2-D one fails."""
    distance = 0.0
    for i in range(begin, len(points)):
        if _det(dirs[i], points[i] - result) > distance:
            proj_p, proj_d = list(points[:n_static]), list(dirs[:n_static])
            for j in range(n_static, i):
                det = _det(dirs[i], dirs[j])
                if abs(det) <= _EPS:
                    if float(dirs[i] @ dirs[j]) > 0.0:
                        continue
                    point = 0.5 * (points[i] + points[j])
                else:
                    point = points[i] + (_det(dirs[j], points[i] - points[j]) / det) * dirs[i]
                d = dirs[j] - dirs[i]
                proj_p.append(point)
                proj_d.append(d / np.sqrt(float(d @ d)))
            temp = result
            opt = np.array([-dirs[i][1], dirs[i][0]])
            fail, found = _lp2(np.asarray(proj_p).reshape(-1, 2),
                               np.asarray(proj_d).reshape(-1, 2), radius, opt, True)
            result = found if fail == len(proj_p) else temp
            distance = _det(dirs[i], points[i] - result)
    return result


def orca_velocity(position, velocity, preferred, others_p, others_v, reciprocal, radius,
                  time_horizon, dt, centre, speed):
    """The new ground velocity (2,) of one UAV among its neighbours.

    Parameters
    ----------
    position, velocity, preferred : ndarray, shape (2,)
        The UAV's position, current and preferred ground velocity.
    others_p, others_v : ndarray, shape (N, 2)
        Neighbours' positions and ground velocities.
    reciprocal : ndarray of bool, shape (N,)
        Whether each neighbour takes half the avoidance (an arrived UAV does not).
    radius : float
        Combined radius: the separation (length units).
    time_horizon, dt : float
        ORCA's horizon and the control update interval (time units).
    centre, speed : ndarray (2,), float
        Admissible ground velocities: the disk ``|v - centre| <= speed``.
    """
    pts, dirs = [], []
    inv_t = 1.0 / time_horizon
    for p_b, v_b, share in zip(others_p, others_v, reciprocal, strict=True):
        rel_p = p_b - position
        rel_v = velocity - v_b
        dist2 = float(rel_p @ rel_p)
        r2 = radius * radius
        if dist2 > r2:
            w = rel_v - inv_t * rel_p
            w2 = float(w @ w)
            dot1 = float(w @ rel_p)
            if dot1 < 0.0 and dot1 * dot1 > r2 * w2:  # the cut-off circle
                wl = np.sqrt(w2)
                unit = w / wl
                direction = np.array([unit[1], -unit[0]])
                u = (radius * inv_t - wl) * unit
            else:  # a leg of the cone
                leg = np.sqrt(dist2 - r2)
                if _det(rel_p, w) > 0.0:
                    direction = np.array([rel_p[0] * leg - rel_p[1] * radius,
                                          rel_p[0] * radius + rel_p[1] * leg]) / dist2
                else:
                    direction = -np.array([rel_p[0] * leg + rel_p[1] * radius,
                                           -rel_p[0] * radius + rel_p[1] * leg]) / dist2
                u = float(rel_v @ direction) * direction - rel_v
        else:  # already closer than the separation: get out within one update
            w = rel_v - rel_p / dt
            wl = np.sqrt(float(w @ w))
            unit = w / wl if wl > 0 else np.array([1.0, 0.0])
            direction = np.array([unit[1], -unit[0]])
            u = (radius / dt - wl) * unit
        pts.append(velocity + (0.5 if share else 1.0) * u - centre)
        dirs.append(direction)
    points = np.asarray(pts, dtype=float).reshape(-1, 2)
    directions = np.asarray(dirs, dtype=float).reshape(-1, 2)
    opt = preferred - centre
    fail, result = _lp2(points, directions, speed, opt)
    if fail < len(points):
        result = _lp3(points, directions, 0, fail, speed, result)
    return result + centre


@dataclass(frozen=True)
class ReactiveFlight:
    """A fleet flown with ORCA on top of the roadmap guidance.

    Attributes
    ----------
    times : ndarray, shape (K,)
        Recorded times (every control update), time units.
    positions : ndarray, shape (M, K, 2)
    arrived : ndarray of bool, shape (M,)
    arrival_time : ndarray, shape (M,)
        ``inf`` for a UAV that did not arrive.
    cost : ndarray, shape (M,)
        The objective flown (time: the arrival time; fuel: ``sum ||u|| dt``).
    seconds : float
        Wall time of the flight.
    violation : ndarray, shape (M,)
        Length units: how far each UAV's recorded path went out of the domain or into a
        barrier (:func:`~windgraph.optimal.path_violation`; 0 for a clear one). ORCA
        knows nothing of barriers: avoiding a neighbour can push a UAV into one.
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    arrived: NDArray[np.bool_]
    arrival_time: NDArray[np.float64]
    cost: NDArray[np.float64]
    seconds: float
    violation: NDArray[np.float64]

    def separation(self) -> SeparationReport:
        return sampled_separation_report(self.times, self.positions)


def fly_reactive(
    problem: Problem,
    roadmap: Roadmap,
    starts: ArrayLike,
    targets: ArrayLike,
    separation: float,
    *,
    dt: float = 1e-3,
    update: float = 0.01,
    time_horizon: float = 2.0,
    max_time: float = 100.0,
    arrival_tolerance: float | None = None,
) -> ReactiveFlight:
    """Fly ``starts -> targets`` under eq. 11 with ORCA avoidance (see the module docstring).

    The control is updated every ``update`` and held for the ``dt`` steps between
    (midpoint rule, as :func:`~windgraph.online.simulation.simulate`); neighbours within
    ``separation + 2 * time_horizon * top speed`` are considered.
    """
    import time as _time

    t_wall = _time.perf_counter()
    p = as_points(starts, "starts").reshape(-1, 2).copy()
    tgt = as_points(targets, "targets").reshape(-1, 2)
    m = len(p)
    guide = FleetGuidance(problem, roadmap, tgt)
    control = problem.control
    radius, umax = radial_limit_of(control), axis_limits_of(control)
    if radius is not None:  # a disk
        speed = float(radius)
    elif umax is not None:  # a box
        speed = float(min(umax))
    else:
        speed = float(control.max_speed) / np.sqrt(2.0)
    tol = 1e-3 * roadmap.grid.mesh_size if arrival_tolerance is None else arrival_tolerance
    reach = separation + 2.0 * time_horizon * (speed + float(np.abs(problem.wind(p)).max()))
    arrived = np.hypot(*(tgt - p).T) <= tol
    arrival = np.where(arrived, 0.0, np.inf)
    fuel = np.zeros(m)
    v = np.zeros((m, 2))
    times, record = [0.0], [p.copy()]
    substeps = max(1, round(update / dt))
    waypoints = None
    t = 0.0
    while t < max_time and not arrived.all():
        cmd = guide(p, waypoints)
        waypoints = cmd.waypoint
        wind = problem.wind(p)
        preferred = np.where(np.isfinite(cmd.velocity), wind + cmd.velocity, 0.0)
        preferred[arrived] = 0.0
        new_v = preferred.copy()
        for a in np.flatnonzero(~arrived):
            near = np.flatnonzero((np.hypot(*(p - p[a]).T) < reach) & (np.arange(m) != a))
            if len(near):
                new_v[a] = orca_velocity(p[a], v[a], preferred[a], p[near], v[near],
                                         ~arrived[near], separation, time_horizon, update,
                                         wind[a], speed)
        u = new_v - wind
        u[arrived] = -wind[arrived]
        v = new_v
        for _ in range(substeps):
            active = ~arrived
            half = p + (0.5 * dt) * (problem.wind(p) + u)
            chord = dt * (problem.wind(half) + u)
            chord[~active] = 0.0
            rel = tgt - p
            c2 = (chord * chord).sum(axis=1)
            lam = np.clip((rel * chord).sum(axis=1) / np.where(c2 > 0, c2, 1.0), 0.0, 1.0)
            miss = rel - lam[:, None] * chord
            hit = active & ((miss * miss).sum(axis=1) <= tol * tol)
            frac = np.where(hit, lam, 1.0) * active
            fuel += np.hypot(u[:, 0], u[:, 1]) * frac * dt
            p = p + frac[:, None] * chord
            arrival[hit] = t + lam[hit] * dt
            arrived |= hit
            p[hit] = tgt[hit]
            t += dt
        times.append(t)
        record.append(p.copy())
    cost = arrival.copy() if isinstance(problem.cost, TimeCost) else np.where(
        arrived, fuel, np.inf)
    paths = np.stack(record, axis=1)
    violation = np.array([path_violation(path, problem.grid.bounds, problem.barriers)
                          for path in paths])
    return ReactiveFlight(np.asarray(times), paths, arrived, arrival, cost,
                          _time.perf_counter() - t_wall, violation)

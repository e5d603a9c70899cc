"""Least fuel in a rotation round barriers: radial thrust, moved in time or with its
radius profile found by dynamic programming in (time, radius)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..model.controls import ControlSet
from ..model.problem import Problem
from .closed_forms import _inner_radius, _unit, fuel_optimal_rotating
from .result import Method, MethodKind, OptimalPath

#: Time steps and radii of the radial-thrust dynamic programme (fuel round barriers).
RADIAL_STEPS = 1440
RADIAL_RADII = 1601


def _clearance(problem: Problem, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """A lower bound of each point's distance to the nearest barrier (<= 0 inside), (...)."""
    flat = points.reshape(-1, 2)
    out = np.full(len(flat), np.inf)
    for barrier in problem.barriers:
        out = np.minimum(out, barrier.clearance(flat))
    return out.reshape(points.shape[:-1])


def _radial_profile(problem: Problem, start, target, omega: float, laps: int,
                    margin: float, steps: int = RADIAL_STEPS) -> OptimalPath | None:
    """Least-fuel radial-thrust flight round the barriers, by dynamic programming.

    The wind carries the UAV round (``laps`` extra turns); at each of ``steps`` time
    steps the radius may change by at most the radial speed times the step, and the
    point must lie in the domain and ``margin`` clear of every barrier. The fuel of a
    radial-thrust flight is the total variation of the radius, so the least over the
    radius grid is a shortest path in (step, radius): ``O(steps x radii x window)``.
    """
    bounds = problem.grid.bounds
    r0, r1 = float(np.hypot(*start)), float(np.hypot(*target))
    if r0 == 0.0 or r1 == 0.0:
        return None
    th0 = float(np.arctan2(start[1], start[0]))
    th1 = float(np.arctan2(target[1], target[0]))
    angle = float(np.mod(np.sign(omega) * (th0 - th1), 2 * np.pi)) + 2 * np.pi * laps
    if angle == 0.0:
        return None
    t_f = angle / abs(omega)
    dt = t_f / steps
    reach = _inner_radius(problem.control) * dt
    times = np.arange(steps + 1) * dt
    bearing = th0 - omega * times
    r_max = float(np.max(np.hypot(*np.abs(bounds).T)))
    radii = np.union1d(np.linspace(0.0, r_max, RADIAL_RADII), [r0, r1])
    points = radii[None, :, None] * _unit(bearing)[:, None, :]  # (steps + 1, R, 2)
    free = problem.grid.contains(points) & (_clearance(problem, points) > margin)
    j0, j1 = int(np.searchsorted(radii, r0)), int(np.searchsorted(radii, r1))
    if not (free[0, j0] and free[-1, j1]):
        free[0, j0] = free[-1, j1] = True  # the ends are outside the barriers: allowed
    cost = np.full(len(radii), np.inf)
    cost[j0] = 0.0
    back = np.zeros((steps + 1, len(radii)), dtype=np.intp)
    window = int(np.ceil(reach / (r_max / (RADIAL_RADII - 1)))) + 1  # +1: the end radii
    index = np.arange(len(radii))
    for i in range(1, steps + 1):  # the DP sweep: each step needs the one before
        best = np.full(len(radii), np.inf)
        arg = index.copy()
        for k in range(-window, window + 1):
            src = index - k
            valid = (src >= 0) & (src < len(radii))
            src = np.clip(src, 0, len(radii) - 1)
            jump = np.abs(radii - radii[src])
            cand = np.where(valid & (jump <= reach * (1 + 1e-12)), cost[src] + jump, np.inf)
            better = cand < best
            best[better], arg[better] = cand[better], src[better]
        cost = np.where(free[i], best, np.inf)
        back[i] = arg
    if not np.isfinite(cost[j1]):
        return None
    path = np.empty(steps + 1, dtype=np.intp)
    path[-1] = j1
    for i in range(steps, 0, -1):  # backtrack
        path[i - 1] = back[i, path[i]]
    rho = radii[path]
    sub = 4  # samples per step for the clearance check
    fine_t = np.linspace(0.0, t_f, steps * sub + 1)
    fine_rho = np.interp(fine_t, times, rho)
    fine_bearing = th0 - omega * fine_t
    positions = fine_rho[:, None] * _unit(fine_bearing)
    positions[0], positions[-1] = start, target
    rate = np.repeat(np.diff(rho) / dt, sub)
    controls = np.append(rate, rate[-1])[:, None] * _unit(fine_bearing)
    fuel = float(np.sum(np.abs(np.diff(rho))))
    return OptimalPath(fuel, fine_t, positions, controls,
                       Method(MethodKind.RADIAL_PROFILE, size=steps, radii=len(radii),
                              margin=margin, angle=angle))


def _radial_profiles(problem: Problem, start, target, omega: float,
                     clear: Callable[[OptimalPath], bool]) -> list[OptimalPath]:
    """Radial-thrust flights round the barriers (:func:`_radial_profile`) that stay clear.

    ``omega`` is the rate of ``problem``'s wind, a rigid rotation about the origin.

    A step of the programme moves at most ``arc``; its points keep 0, then half of that,
    then twice that clear of the barriers (what lies between them is checked), for the
    least angle and for one more turn.
    """
    if omega == 0.0:
        return []
    bounds = problem.grid.bounds
    lap = 2 * np.pi / abs(omega)
    arc = (np.max(np.hypot(*np.abs(bounds).T)) * abs(omega)
           + _inner_radius(problem.control)) * lap / RADIAL_STEPS
    out = []
    for laps in (0, 1):
        for margin in (0.0, arc / 2, 2 * arc):
            profile = _radial_profile(problem, start, target, omega, laps, margin)
            if profile is not None and clear(profile):
                out.append(profile)
                break
    return out


def _fuel_variants(start, target, omega: float, control: ControlSet):
    """Radius windows and extra turns to try, in order, for a fuel path that stays clear."""
    r0, r1 = float(np.hypot(*start)), float(np.hypot(*target))
    t_f = fuel_optimal_rotating(start, target, omega, control, samples=2).final_time
    short = min(1.0, abs(r1 - r0) / (_inner_radius(control) * t_f)) if t_f > 0 else 1.0
    lengths = sorted({1.0, 0.5, 0.25, short}, reverse=True)
    for laps in (0, 1):
        for length in lengths:
            for a in np.linspace(0.0, 1.0 - length, max(2, round(16 * (1 - length)) + 1)):
                yield {"window": (float(a), float(min(a + length, 1.0))), "extra_laps": laps}


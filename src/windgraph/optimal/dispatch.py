"""The dispatcher :func:`optimal_path`: closed forms where their path stays clear, then
radial profiles or via paths, then numerical transcriptions from seeds."""

from __future__ import annotations

from dataclasses import replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.costs import FuelCost, TimeCost
from ..model.problem import Problem
from ..validation import (
    as_point,
    as_points,
    at_least,
    check_choice,
    check_type,
)
from .checks import FEASIBILITY_RTOL, _extent, path_violation
from .closed_forms import (
    WindFamily,
    _box_or_disk,
    closed_form_wind,
    fuel_optimal_rotating,
    straight_line_optimal,
    time_optimal_rotating,
)
from .radial import _fuel_variants, _radial_profiles
from .result import Method, MethodKind, OptimalPath, Seed, _unreachable
from .seeds import _detours, _eq10_timed, _homotopy, _uniform_in_time
from .transcription import DEFAULT_NODES, collocate
from .via import _has_legs, _via_path

#: Samples used to check that a closed-form path stays clear (its chords are what is
#: tested, so they must be short: 4001 samples of a 2 pi arc of radius 100 sag 2e-4).
CHECK_SAMPLES = 4001


def optimal_path(
    problem: Problem,
    start: ArrayLike,
    target: ArrayLike,
    *,
    initial_guess: ArrayLike | None = None,
    nodes: int = DEFAULT_NODES,
    numeric: Literal["fallback", "always"] = "fallback",
) -> OptimalPath:
    """The optimal path of ``problem`` from ``start`` to ``target``, barriers and domain included.

    1. The closed form of the wind (rotation: :func:`time_optimal_rotating` /
       :func:`fuel_optimal_rotating`; uniform: :func:`straight_line_optimal`), if its
       path stays clear (:func:`path_violation`, tolerance :data:`FEASIBILITY_RTOL`).
    2. Fuel in a rotation: the same least fuel with the radius change moved in time
       (early, late, or a window between) or with an extra turn, if that stays clear;
       else a radial-thrust flight round the barriers by dynamic programming
       (:func:`_radial_profile`).
    3. Time (or a uniform wind): two closed-form legs meeting on the boundary of a
       barrier the closed form crosses (:func:`_via_path`), if both legs stay clear.
    4. If nothing above stays clear (or ``numeric="always"``): :func:`collocate` from
       seeds: the paths of steps 2-3 if any, else the closed-form path, the straight
       line and their average, each led round the barriers it crosses on either side;
       and ``initial_guess``. The least cost among the paths that stay clear is
       returned. If none does, the closed form, with ``feasible=False`` (a lower bound).

    Parameters
    ----------
    problem : Problem
        Wind :class:`RotationWind` or :class:`UniformWind` for the closed forms (another
        wind goes to collocation from ``initial_guess`` and the straight line); cost
        :class:`TimeCost` or :class:`FuelCost`; control box or disk.
    start, target : array_like, shape (2,)
        Inside the domain and outside every barrier.
    initial_guess : array_like, shape (K, 2), optional
        A path from start to target (for example the graph's): one more seed.
    nodes : int
        Nodes of the numerical transcription.
    numeric : {"fallback", "always"}
        Run the transcription only when no closed form stays clear, or always (to check
        a via path, or to improve on it where the optimum slides along a barrier).

    Returns
    -------
    OptimalPath
        ``method`` names what produced ``cost``; a numerical one adds its seed and the
        side of each nearby barrier it passes.

    Raises
    ------
    OutsideDomainError
        If ``start`` or ``target`` is outside the domain.
    WindgraphError
        If ``start`` or ``target`` is inside a barrier, or an argument is malformed.

    Examples
    --------
    In a uniform wind the straight line is optimal (closed form):

    >>> from windgraph import DiskControl, Grid, Problem, TimeCost, UniformWind, optimal_path
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> path = optimal_path(problem, (0.0, 0.0), (4.0, 0.0))
    >>> path.cost, path.found_by.kind.name
    (1.3333333333333333, 'CLOSED_FORM')
    >>> path.method
    'closed form: straight line (eq. 10, uniform wind)'
    """
    check_type(problem, Problem, "problem")
    start = as_point(start, "start")
    target = as_point(target, "target")
    problem.check_free(start, "start")
    problem.check_free(target, "target")
    if not isinstance(problem.cost, TimeCost | FuelCost):
        raise TypeError(f"problem.cost must be a TimeCost or a FuelCost, got "
                        f"{type(problem.cost).__name__}")
    at_least(nodes, 3, "nodes")
    check_choice(numeric, ("fallback", "always"), "numeric")
    guess = None if initial_guess is None else as_points(initial_guess, "initial_guess")
    bounds, barriers = problem.grid.bounds, problem.barriers
    tol = FEASIBILITY_RTOL * _extent(bounds)

    def clear(path: OptimalPath) -> bool:
        return bool(np.isfinite(path.cost)) and path_violation(
            path.positions, bounds, barriers) <= tol

    wind = closed_form_wind(problem.wind)
    closed: OptimalPath | None = None
    found: list[OptimalPath] = []  # paths that stay clear
    if wind is not None and wind.family is WindFamily.ROTATION:
        _box_or_disk(problem.control)
        if isinstance(problem.cost, TimeCost):
            closed = time_optimal_rotating(start, target, wind.omega, problem.control,
                                           samples=CHECK_SAMPLES)
            if clear(closed):
                return closed
        else:
            for kwargs in _fuel_variants(start, target, wind.omega, problem.control):
                path = fuel_optimal_rotating(start, target, wind.omega, problem.control,
                                             samples=CHECK_SAMPLES, **kwargs)
                closed = closed or path
                if clear(path):
                    return path
            found += _radial_profiles(problem, start, target, wind.omega, clear)
    elif wind is not None:
        closed = straight_line_optimal(start, target, wind.drift, problem.control,
                                       problem.cost, samples=CHECK_SAMPLES)
        if not np.isfinite(closed.cost) or clear(closed):
            return closed
    if closed is not None and _has_legs(problem):
        p = closed.positions
        for index, barrier in enumerate(barriers):
            if barrier.segment_hits(p[:-1], p[1:]).any():
                via = _via_path(problem, start, target, index)
                if via is not None:
                    found.append(via)
    if found and numeric == "fallback":
        return min(found, key=lambda path: path.cost)
    seeds: list[tuple[Seed, NDArray, float]] = []  # (origin, uniform-in-time path, duration)
    for path in found:
        origin = (Seed.VIA_PATH if path.found_by.kind is MethodKind.VIA_POINT
                  else Seed.RADIAL_PROFILE)
        seeds.append((origin, _uniform_in_time(path.times, path.positions, CHECK_SAMPLES),
                      path.final_time))
    if not found:
        line = start + np.linspace(0.0, 1.0, CHECK_SAMPLES)[:, None] * (target - start)
        bases = [(Seed.STRAIGHT_LINE, line)]
        if closed is not None:
            curve = _uniform_in_time(closed.times, closed.positions, CHECK_SAMPLES)
            bases = [(Seed.CLOSED_FORM_PATH, curve), *bases, (Seed.AVERAGE,
                                                             0.5 * (curve + line))]
        for origin, base in bases:
            for seed in _detours(base, problem):
                seeds.append((origin, *_eq10_timed(seed, problem, CHECK_SAMPLES)))
    if guess is not None:
        seeds.append((Seed.INITIAL_GUESS, *_eq10_timed(guess, problem, CHECK_SAMPLES)))
    for origin, seed, duration in seeds:
        if closed is not None and isinstance(problem.cost, FuelCost):
            duration = max(duration, closed.final_time)
        result = collocate(problem, start, target, seed, duration, nodes=nodes)
        if result is not None:
            how = replace(result.found_by, seed=origin,
                          homotopy=_homotopy(result.positions, problem))
            found.append(replace(result, found_by=how))
    if found:
        return min(found, key=lambda path: path.cost)
    if closed is None:
        return _unreachable(start, Method(MethodKind.NOT_FOUND))
    return replace(closed, feasible=False,
                   found_by=replace(closed.found_by, lower_bound=True))


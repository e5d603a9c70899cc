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
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import FuelCost, TimeCost
from ..model.problem import Problem
from ..model.wind import rigid_motion_of
from ..optimal.closed_forms import straight_line_optimal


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

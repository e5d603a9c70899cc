"""Eq. 10: the minimal cost of flying the straight segment between two points.

For a displacement ``d = v_j - v_i`` and the wind ``w = f((v_i + v_j) / 2)`` at its
midpoint, eq. 10 of the paper asks for

    min  L(m, u) * dt   s.t.   d = (w + u) * dt,   u in Omega_u,   dt >= 0.

With the rate ``tau = 1 / dt`` the control is ``u = d * tau - w`` and the constraint
``u in Omega_u`` is an interval ``[tau_lo, tau_hi]`` of rates (see
:mod:`windgraph.model.controls`). On it:

* time (``L = 1``): the cost is ``dt``, least at the largest rate: ``dt* = 1 / tau_hi``;
* fuel (``L = ||u||``): the cost is ``||u|| dt = ||d - w t||`` with ``t = dt`` in
  ``[1 / tau_hi, 1 / tau_lo]``, a convex function of ``t`` minimised at
  ``t = clip(d.w / |w|^2, ...)``;
* a custom ``L``: a bounded scalar search over the rate interval, per edge (scipy).

Where the interval is empty (the wind is too strong for that direction) no admissible
``dt`` exists and the cost is ``inf``: the directed edge does not exist. The same solver
serves the off-line edge weights and the on-line guidance law (eq. 11).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..validation import as_vectors
from .controls import ControlSet
from .costs import CustomCost, FuelCost, RunningCost, TimeCost

#: Arrays of 2-vectors, shape (E, 2): displacements, winds, midpoints.
Vectors = NDArray[np.float64]


@dataclass(frozen=True)
class SegmentSolution:
    """Minimiser of eq. 10 for E segments.

    Attributes
    ----------
    cost : ndarray, shape (E,)
        Minimal cost ``L * dt``; ``inf`` where no admissible control exists.
    duration : ndarray, shape (E,)
        Optimal ``dt`` (time units); ``inf`` where infeasible.
    control : ndarray, shape (E, 2)
        Optimal air-relative velocity ``u = d / dt - w``; ``nan`` where infeasible.
    """

    cost: NDArray[np.float64]
    duration: NDArray[np.float64]
    control: NDArray[np.float64]

    @property
    def feasible(self) -> NDArray[np.bool_]:
        return np.isfinite(self.cost)


def optimal_duration(d: Vectors, w: Vectors, control: ControlSet, cost: RunningCost,
                     midpoints: Vectors | None = None) -> NDArray[np.float64]:
    """Optimal ``dt`` of eq. 10 for each segment, ``inf`` where infeasible.

    Parameters
    ----------
    d : ndarray, shape (E, 2)
        Displacements ``v_j - v_i`` (length units), non-zero.
    w : ndarray, shape (E, 2)
        Wind at the segment midpoints (length per time unit).
    control : ControlSet
    cost : TimeCost, FuelCost or CustomCost
    midpoints : ndarray, shape (E, 2), optional
        Segment midpoints; needed only by a :class:`CustomCost`.

    Returns
    -------
    ndarray, shape (E,)
    """
    if isinstance(cost, TimeCost | FuelCost):
        return optimal_duration_xy(d[..., 0], d[..., 1], w[..., 0], w[..., 1], control, cost)
    tau_lo, tau_hi = control.rate_interval(d, w)
    feasible = tau_hi >= tau_lo
    if isinstance(cost, CustomCost):
        if midpoints is None:
            raise TypeError("a CustomCost needs the segment midpoints")
        dt = np.full(tau_hi.shape, np.inf)
        dt[feasible] = _numeric_duration(
            d[feasible], w[feasible], midpoints[feasible], tau_lo[feasible],
            tau_hi[feasible], cost,
        )
        return dt
    raise TypeError(f"unknown running cost {cost!r}")  # pragma: no cover


def optimal_duration_xy(d0, d1, w0, w1, control: ControlSet, cost: TimeCost | FuelCost):
    """:func:`optimal_duration` for the closed forms, components given apart.

    ``d0, d1, w0, w1`` broadcast against each other (see
    :meth:`~windgraph.model.controls.ControlSet.rate_interval_xy`); so does the result.
    """
    tau_lo, tau_hi = control.rate_interval_xy(d0, d1, w0, w1)
    feasible = tau_hi >= tau_lo
    with np.errstate(divide="ignore"):
        t_min = 1.0 / tau_hi  # shortest admissible duration (-0 where infeasible)
    if isinstance(cost, TimeCost):
        return np.where(feasible, t_min, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_max = 1.0 / tau_lo  # longest (inf when hovering is admissible)
        ww = w0 * w0 + w1 * w1
        t_free = (d0 * w0 + d1 * w1) / ww  # argmin_t ||d - w t||
    t_free = np.where(ww > 0.0, t_free, 0.0)
    return np.where(feasible, np.minimum(np.maximum(t_free, t_min), t_max), np.inf)


def edge_costs_xy(d0, d1, w0, w1, control: ControlSet, cost: TimeCost | FuelCost):
    """Eq. 10 closed-form costs with components given apart (they broadcast).

    The graph builder's form: a constant displacement per stencil offset and the wind
    as broadcastable components. ``inf`` where no admissible control exists.
    """
    return _closed_form_cost_xy(d0, d1, w0, w1,
                                optimal_duration_xy(d0, d1, w0, w1, control, cost), cost)


def _closed_form_cost_xy(d0, d1, w0, w1, dt, cost: TimeCost | FuelCost):
    """``L * dt`` at the duration ``dt`` (``inf`` where infeasible), components apart."""
    if isinstance(cost, TimeCost):
        return dt
    t = np.where(np.isfinite(dt), dt, 0.0)
    # ||u|| dt = ||d - w dt||, exact also for a zero-fuel drift (dt finite).
    return np.where(np.isfinite(dt), np.hypot(d0 - w0 * t, d1 - w1 * t), np.inf)


def _numeric_duration(d, w, m, tau_lo, tau_hi, cost: CustomCost):
    """Bounded Brent search of ``L(m, d tau - w) / tau`` over each rate interval."""
    from scipy.optimize import minimize_scalar  # only custom costs need scipy.optimize

    def edge_cost(tau, k):
        u = d[k] * tau - w[k]
        return float(cost(m[k][None, :], u[None, :])[0]) / tau

    out = np.empty(len(d))
    for k in range(len(d)):
        hi = tau_hi[k]
        lo = max(tau_lo[k], hi * 1e-9)
        candidates = [(edge_cost(hi, k), hi), (edge_cost(lo, k), lo)]
        if hi > lo:
            res = minimize_scalar(
                edge_cost, bounds=(lo, hi), args=(k,), method="bounded",
                options={"xatol": 1e-12 * hi},
            )
            candidates.append((float(res.fun), float(res.x)))
        out[k] = 1.0 / min(candidates)[1]
    return out


def _durations(d, w, control: ControlSet, cost: RunningCost, midpoints):
    """``d`` and ``w`` as float arrays and :func:`optimal_duration` of them."""
    d = np.asarray(d, dtype=float)
    w = np.asarray(w, dtype=float)
    return d, w, optimal_duration(d, w, control, cost, midpoints)


def _checked(d, w, control, cost, midpoints):
    """The public functions' arguments, checked (shapes and types only: no pass over the
    values), as float arrays; for a CustomCost ``d``, ``w`` and ``midpoints`` broadcast to
    one shape (its per-edge search indexes them alike)."""
    d = as_vectors(d, "d")
    w = as_vectors(w, "w")
    try:
        shape = np.broadcast_shapes(d.shape, w.shape)
    except ValueError:
        raise WindgraphError(f"w must have the shape of d {d.shape}, got {w.shape}") from None
    if not hasattr(control, "rate_interval_xy"):
        raise WindgraphError(f"control must be a windgraph control set, got "
                             f"{type(control).__name__}")
    if not isinstance(cost, TimeCost | FuelCost | CustomCost):
        raise WindgraphError(f"cost must be a TimeCost, FuelCost or CustomCost, got "
                             f"{type(cost).__name__}")
    if not isinstance(cost, CustomCost):
        return d, w, None if midpoints is None else as_vectors(midpoints, "midpoints")
    if midpoints is None:
        raise WindgraphError("midpoints must be given with a CustomCost (it depends on the "
                             "position)")
    m = as_vectors(midpoints, "midpoints")
    try:
        shape = np.broadcast_shapes(shape, m.shape)
    except ValueError:
        raise WindgraphError(f"midpoints must have the shape of d {d.shape}, got "
                             f"{m.shape}") from None
    return (np.broadcast_to(d, shape), np.broadcast_to(w, shape), np.broadcast_to(m, shape))


def solve_segments(d: Vectors, w: Vectors, control: ControlSet, cost: RunningCost,
                   midpoints: Vectors | None = None) -> SegmentSolution:
    """Solve eq. 10 for E segments: cost, optimal duration and optimal control.

    Arguments as for :func:`optimal_duration`.

    Examples
    --------
    Three length units downwind (wind 1, disk of airspeed 2): the least fuel is a drift.

    >>> from windgraph import DiskControl, FuelCost, solve_segments
    >>> s = solve_segments(np.array([[3.0, 0.0]]), np.array([[1.0, 0.0]]), DiskControl(2.0),
    ...                    FuelCost())
    >>> s.cost, s.duration, s.control
    (array([0.]), array([3.]), array([[0., 0.]]))

    Raises
    ------
    WindgraphError
        If ``d``, ``w`` or ``midpoints`` is not an array of shape (..., 2), ``d`` and
        ``w`` do not broadcast, a CustomCost has no midpoints, or ``control`` or ``cost``
        is not one.
    """
    d, w, midpoints = _checked(d, w, control, cost, midpoints)
    return solve_segments_unchecked(d, w, control, cost, midpoints)


def solve_segments_unchecked(d: Vectors, w: Vectors, control: ControlSet,
                             cost: RunningCost,
                             midpoints: Vectors | None = None) -> SegmentSolution:
    """:func:`solve_segments` without the checks of its arguments (internal callers)."""
    d, w, dt = _durations(d, w, control, cost, midpoints)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = d / dt[..., None] - w  # -w where infeasible (dt = inf): masked below
    u[~np.isfinite(dt)] = np.nan
    return SegmentSolution(cost=_cost_of(d, w, dt, u, cost, midpoints), duration=dt, control=u)


def edge_costs(d: Vectors, w: Vectors, control: ControlSet, cost: RunningCost,
               midpoints: Vectors | None = None) -> NDArray[np.float64]:
    """Eq. 10 edge weights, shape (E,): ``min L * dt``, ``inf`` where no edge exists.

    Same arguments as :func:`optimal_duration`; skips the controls (graph building).

    Examples
    --------
    Least time over 3 length units with and against a wind of 1, airspeed 2:

    >>> from windgraph import DiskControl, TimeCost, edge_costs
    >>> edge_costs(np.array([[3.0, 0.0], [-3.0, 0.0]]), np.array([[1.0, 0.0], [1.0, 0.0]]),
    ...            DiskControl(2.0), TimeCost())
    array([1., 3.])

    Raises
    ------
    WindgraphError
        As :func:`solve_segments`.
    """
    d, w, midpoints = _checked(d, w, control, cost, midpoints)
    d, w, dt = _durations(d, w, control, cost, midpoints)
    if isinstance(cost, CustomCost):
        with np.errstate(divide="ignore", invalid="ignore"):
            u = d / dt[..., None] - w
        return _cost_of(d, w, dt, u, cost, midpoints)
    return _cost_of(d, w, dt, None, cost, midpoints)


def _cost_of(d, w, dt, u, cost, midpoints):
    if isinstance(cost, TimeCost | FuelCost):
        return _closed_form_cost_xy(d[..., 0], d[..., 1], w[..., 0], w[..., 1], dt, cost)
    feasible = np.isfinite(dt)
    out = np.full(dt.shape, np.inf)
    out[feasible] = cost(midpoints[feasible], u[feasible]) * dt[feasible]
    return out

"""The elastic chain: a polyline of free waypoints costed by eq. 10 (midpoint wind).

A chain of ``K`` vertices ``x_0 .. x_{K-1}`` (start and target fixed) costs

    C(x) = sum_k c(x_{k+1} - x_k, w((x_k + x_{k+1}) / 2))

where ``c(d, w)`` is eq. 10's closed form (:func:`windgraph.model.edge_costs.solve_segments`):
the least time or fuel of flying the displacement ``d`` with a constant control against
the constant wind ``w``. In a steady wind ``c`` is positively homogeneous and convex in
``d`` (a Finsler-type metric; for fuel, the partial minimum over the duration of the
jointly convex ``||d - w t||`` on the convex cone ``d - w t in t Omega_u``), so the
cost of a trajectory is ``int F(p, p') ds`` with ``F(p, v) = c(v, w(p))``, and the chain's
cost is its midpoint-rule quadrature: for a fixed smooth path, ``O(h^2)`` from the
continuous cost, so minimising over chains of ``K`` vertices converges to the
continuous optimum as the segments (length ``h``) shrink.

This module holds the array kernels: the costs and their analytic gradients
(:func:`segment_costs_and_gradients`), the wind's Jacobian (:func:`wind_jacobian`),
and the chain's objective and gradient over its interior vertices (:func:`chain_objective`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..model.controls import ControlSet, axis_limits_of, radial_limit_of
from ..model.costs import FuelCost, RunningCost, TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.wind import WindField, defined_on, rigid_motion_of

#: Relative step of the central differences of a wind without analytic derivatives.
WIND_FD_RTOL = 1e-6
#: Cost given to a chain with an infeasible segment (no admissible control), so that a
#: line search backs off; a finite stand-in for ``inf``.
INFEASIBLE_COST = 1e12


def wind_jacobian(wind: WindField, points: NDArray[np.float64], scale: float
                  ) -> NDArray[np.float64]:
    """``dw_i / dx_j`` at each point, shape (E, 2, 2) (per time unit).

    Analytic for a wind that is a rigid motion (``WindField.rigid_motion()``:
    ``[[0, omega], [-omega, 0]]``, the drift adding nothing); central differences of the
    wind's public ``__call__`` otherwise, with step ``WIND_FD_RTOL * scale``: within the
    box a wind is defined on (:func:`~windgraph.model.wind.defined_on`), one-sided at its
    edges, and zero along an axis beyond them (the wind is its edge's there).

    Parameters
    ----------
    wind : WindField
    points : ndarray, shape (E, 2)
        Length units.
    scale : float
        The domain's extent (length units), which sets the difference step.
    """
    e = len(points)
    motion = rigid_motion_of(wind)
    if motion is not None:
        omega = float(motion.omega)
        jac = np.array([[0.0, omega], [-omega, 0.0]]) + 0.0  # + 0.0: no signed zeros
        return np.broadcast_to(jac, (e, 2, 2)).copy()
    h = WIND_FD_RTOL * scale
    box = defined_on(wind)
    if box is not None:  # differences within the box: one-sided at its edges (a probe
        # beyond them would read the edge's value and halve the derivative)
        q = np.clip(points, box[:, 0], box[:, 1])
        hi, lo = np.minimum(q + h, box[:, 1]), np.maximum(q - h, box[:, 0])  # (E, 2)
        probe = np.repeat(q[:, None, :], 4, axis=1)  # (E, 4, 2)
        probe[:, 0, 0], probe[:, 1, 0] = hi[:, 0], lo[:, 0]
        probe[:, 2, 1], probe[:, 3, 1] = hi[:, 1], lo[:, 1]
        span = hi - lo
    else:
        offsets = np.array([[h, 0.0], [-h, 0.0], [0.0, h], [0.0, -h]])
        probe = points[:, None, :] + offsets[None, :, :]  # (E, 4, 2)
        span = np.full((e, 2), 2 * h)
    w = wind(probe.reshape(-1, 2)).reshape(e, 4, 2)
    jac = np.empty((e, 2, 2))
    jac[:, :, 0] = (w[:, 0] - w[:, 1]) / span[:, 0:1]
    jac[:, :, 1] = (w[:, 2] - w[:, 3]) / span[:, 1:2]
    if box is not None:  # beyond the box the wind is its edge's along that axis
        beyond = (points < box[:, 0]) | (points > box[:, 1])  # (E, 2): column j of each
        jac = np.where(beyond[:, None, :], 0.0, jac)
    return jac


def _active_normal(control: ControlSet, u: NDArray[np.float64]) -> NDArray[np.float64]:
    """An outward normal of ``Omega_u`` at boundary controls ``u`` (E, 2), shape (E, 2).

    Box: the axis whose bound binds (the larger ``|u_k| / umax_k``; at a corner either
    one, a subgradient); disk: ``u / |u|``.
    """
    if radial_limit_of(control) is not None:
        norm = np.hypot(u[:, 0], u[:, 1])
        return u / np.where(norm > 0, norm, 1.0)[:, None]
    umax = axis_limits_of(control)
    if umax is not None:
        ratio = np.abs(u) / umax
        axis = np.argmax(ratio, axis=1)
        n = np.zeros_like(u)
        rows = np.arange(len(u))
        n[rows, axis] = np.sign(u[rows, axis])
        return n
    raise TypeError(f"no analytic eq. 10 gradient for the control set {control!r}")


def _duration_gradients(d, w, dt, normal):
    """Gradients of a boundary duration ``T(d, w)`` (where ``d / T - w`` is on ``dOmega_u``).

    Differentiating ``n . (d / T - w) = h_U(n)`` with the face normal ``n`` fixed
    (Danskin): ``dT = T (n . dd - T n . dw) / (n . d)``. Shapes (E, 2), (E, 2).
    """
    nd = np.einsum("ij,ij->i", normal, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(nd != 0, dt / nd, 0.0)
    grad_d = scale[:, None] * normal
    grad_w = -(scale * dt)[:, None] * normal
    return grad_d, grad_w


def segment_costs_and_gradients(
    d: NDArray[np.float64],
    w: NDArray[np.float64],
    control: ControlSet,
    cost: RunningCost,
    *,
    gradients: bool = True,
):
    """Eq. 10 costs of E segments and their gradients in ``d`` and ``w``.

    Parameters
    ----------
    d : ndarray, shape (E, 2)
        Displacements (length units), non-zero.
    w : ndarray, shape (E, 2)
        Wind at the segment midpoints (length per time unit).
    control : BoxControl or DiskControl
    cost : TimeCost or FuelCost
    gradients : bool
        ``False`` skips the gradients (returned as ``None``).

    Returns
    -------
    solution : SegmentSolution
        From :func:`windgraph.model.edge_costs.solve_segments`: cost (E,) (``inf`` where
        infeasible), duration (E,), control (E, 2).
    grad_d, grad_w : ndarray, shape (E, 2), or None
        ``dc / dd`` and ``dc / dw``; 0 on infeasible segments. Time: the cost is the
        shortest duration ``T``, on the boundary of the control set. Fuel:
        ``c = ||d - w t*||`` with ``t*`` the clipped free drift time; where ``t*`` is
        interior the envelope theorem gives ``(e, -t* e)`` with ``e = u / |u|``; where it
        is clipped to a bound ``T`` the bound's own gradient adds
        ``-(e . w) dT``. At an exact drift (``u = 0``) ``e = 0`` (a subgradient).
    """
    if not isinstance(cost, TimeCost | FuelCost):
        raise TypeError(f"no closed-form eq. 10 gradient for the cost {cost!r}")
    sol = solve_segments_unchecked(d, w, control, cost)
    if not gradients:
        return sol, None, None
    ok = np.isfinite(sol.cost)
    dt = np.where(ok, sol.duration, 0.0)
    u = np.where(ok[:, None], sol.control, 0.0)
    grad_d = np.zeros_like(d)
    grad_w = np.zeros_like(d)
    if isinstance(cost, TimeCost):
        gd, gw = _duration_gradients(d, w, dt, _active_normal(control, u))
        grad_d[ok], grad_w[ok] = gd[ok], gw[ok]
        return sol, grad_d, grad_w
    speed = np.hypot(u[:, 0], u[:, 1])
    e = np.where((speed > 0)[:, None], u / np.where(speed > 0, speed, 1.0)[:, None], 0.0)
    grad_d[:] = e
    grad_w[:] = -dt[:, None] * e
    # Is the duration clipped to a bound of the rate interval (u on dOmega_u)?
    ww = np.einsum("ij,ij->i", w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_free = np.where(ww > 0, np.einsum("ij,ij->i", d, w) / ww, 0.0)
    clipped = ok & (np.abs(t_free - dt) > 1e-12 * np.maximum(dt, 1e-300)) & (speed > 0)
    if np.any(clipped):
        gd_t, gw_t = _duration_gradients(d, w, dt, _active_normal(control, u))
        ew = np.einsum("ij,ij->i", e, w)
        grad_d[clipped] -= ew[clipped, None] * gd_t[clipped]
        grad_w[clipped] -= ew[clipped, None] * gw_t[clipped]
    grad_d[~ok] = 0.0
    grad_w[~ok] = 0.0
    return sol, grad_d, grad_w


def chain_cost(vertices: NDArray[np.float64], wind: WindField, control: ControlSet,
               cost: RunningCost) -> float:
    """Eq. 10 cost of the polyline through ``vertices`` (K, 2): a float, ``inf`` if a leg
    has no admissible control. Zero-length legs cost 0."""
    d = np.diff(vertices, axis=0)
    keep = np.any(d != 0, axis=1)
    if not np.any(keep):
        return 0.0
    mid = 0.5 * (vertices[:-1] + vertices[1:])[keep]
    sol = solve_segments_unchecked(d[keep], wind(mid), control, cost, mid)
    return float(np.sum(sol.cost))


def chain_objective(
    interior: NDArray[np.float64],
    start: NDArray[np.float64],
    target: NDArray[np.float64],
    wind: WindField,
    control: ControlSet,
    cost: RunningCost,
    scale: float,
) -> tuple[float, NDArray[np.float64]]:
    """Chain cost and its gradient over the interior vertices.

    Parameters
    ----------
    interior : ndarray, shape (2 (K - 2),)
        Flattened interior vertices ``x_1 .. x_{K-2}`` (length units).
    start, target : ndarray, shape (2,)
        The fixed ends.
    wind, control, cost
        Of the problem (closed-form costs only).
    scale : float
        Domain extent (length units), for the wind's difference step.

    Returns
    -------
    value : float
        ``C(x)``; :data:`INFEASIBLE_COST` if a segment has no admissible control.
    gradient : ndarray, shape (2 (K - 2),)
        ``dC / dx`` by the chain rule through ``d_k = x_{k+1} - x_k`` and the midpoint
        wind ``w(m_k)``, ``dm_k / dx_k = dm_k / dx_{k+1} = I / 2``.
    """
    x = np.concatenate([start[None, :], interior.reshape(-1, 2), target[None, :]])
    d = np.diff(x, axis=0)
    mid = 0.5 * (x[:-1] + x[1:])
    # A zero-length leg has cost 0 and no direction; nudging it keeps eq. 10 defined.
    tiny = np.all(d == 0, axis=1)
    if np.any(tiny):
        d = d.copy()
        d[tiny, 0] = 1e-12 * scale
    w = wind(mid)
    sol, gd, gw = segment_costs_and_gradients(d, w, control, cost)
    if not np.all(np.isfinite(sol.cost)):
        return INFEASIBLE_COST, np.zeros_like(interior)
    jac = wind_jacobian(wind, mid, scale)
    gm = 0.5 * np.einsum("eij,ei->ej", jac, gw)  # dC/dm_k / 2, per vertex of the leg
    gx = np.zeros_like(x)
    gx[:-1] += gm - gd
    gx[1:] += gm + gd
    return float(np.sum(sol.cost)), gx[1:-1].ravel()

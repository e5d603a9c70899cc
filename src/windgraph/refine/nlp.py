"""The chain as a smooth NLP: waypoints and leg durations, eq. 10's constraints explicit.

The eq. 10 cost of a leg, ``c(d, w) = min_T L T`` subject to ``d - w T in T Omega_u``, is
convex in ``d`` but has kinks (the box's corners, where time-optimal controls sit, and
the zero of ``||u||`` for a free drift), which stall a quasi-Newton method on the
reduced cost. Keeping each leg's duration ``T_k`` as an unknown removes them: with
``v_k = d_k - w(m_k) T_k`` (the air-relative displacement, ``u_k T_k``), the chain is

    minimise   sum_k T_k                          (time)
               sum_k sqrt(|v_k|^2 + eps^2) - eps  (fuel; eps smooths the free drift)
    subject to umax_j T_k -+ v_kj >= 0            (box, 4 rows per leg)
               V^2 T_k^2 - |v_k|^2 >= 0           (disk, 1 row per leg)
               no-crossing rows, domain bounds

whose minimum over ``T`` for fixed waypoints is eq. 10's closed form (the solution's
durations are eq. 10's minimisers, and the chain's cost is recomputed with
:func:`~windgraph.model.edge_costs.solve_segments`). Every function is smooth, with
analytic first derivatives through ``d_k = x_{k+1} - x_k``, ``m_k = (x_k + x_{k+1}) / 2``
and the wind's Jacobian (:func:`~windgraph.refine.chain.wind_jacobian`).

Unknowns are scaled: ``z = ((x_1 .. x_{K-2}) - centre) / extent`` then ``T / t_scale``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import TimeCost
from ..model.problem import Problem
from .chain import wind_jacobian


@dataclass(frozen=True)
class SideRows:
    """No-crossing rows ``n . x_j >= h + bow |d_k|^2`` (see :mod:`~windgraph.refine.constraints`).

    Attributes
    ----------
    vertex : ndarray of intp, shape (R,)
        Vertex ``j`` of the chain (1 .. n - 1: free vertices only).
    leg : ndarray of intp, shape (R,)
        The leg ``k`` (``j - 1`` or ``j``) whose separating line the row keeps.
    normals : ndarray, shape (R, 2)
    offsets : ndarray, shape (R,)
        Support values ``h`` (length units).
    bow : ndarray, shape (R,)
        ``kappa / 8`` (per length unit), ``kappa`` the curvature of the wind's streamline
        at the leg: ``bow |d_k|^2`` is the sagitta of the streamline arc through the leg's
        ends, by which the piece is inflated, so that a drift between the two waypoints
        (which the midpoint rule prices like the chord) stays clear too.
    """

    vertex: NDArray[np.intp]
    leg: NDArray[np.intp]
    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    bow: NDArray[np.float64]


@dataclass(frozen=True)
class DiskRows:
    """Rows keeping legs that pass a disk side-on clear of it by their lines' distance
    from its centre (see :func:`~windgraph.refine.constraints.passing_legs`):
    ``side (d_k x (c - x_k)) >= (r + bow |d_k|^2) |d_k|``.

    Attributes
    ----------
    leg : ndarray of intp, shape (R,)
        The leg ``k``.
    center : ndarray, shape (R, 2)
        The disk's centre (length units).
    radius : ndarray, shape (R,)
        Its radius with the clearance the rows keep (length units).
    bow : ndarray, shape (R,)
        As :class:`SideRows`' (per length unit).
    side : ndarray, shape (R,)
        ``+1`` where the leg keeps the centre on its left, ``-1`` on its right.
    """

    leg: NDArray[np.intp]
    center: NDArray[np.float64]
    radius: NDArray[np.float64]
    bow: NDArray[np.float64]
    side: NDArray[np.float64]


def streamline_bow(wind_at: NDArray[np.float64], jacobian: NDArray[np.float64],
                   legs: NDArray[np.float64]) -> NDArray[np.float64]:
    """``kappa / 8`` per leg, capped so that the sagitta is at most half the leg, (n,).

    ``kappa = |w x (J w)| / |w|^3`` is the curvature of the streamline through the leg's
    midpoint (``w`` (n, 2) the wind there, ``J`` (n, 2, 2) its Jacobian, ``legs`` (n, 2)
    the displacements). Where the wind vanishes it is taken as infinite (a stagnation
    point: the streamlines nearby can turn as sharply as they like: the cap) unless the
    Jacobian vanishes too (a calm: no drift to bow, ``kappa = 0``; the cap there kept a
    chain in still air from tightening round a barrier, +1.2 %).
    """
    accel = np.einsum("eij,ej->ei", jacobian, wind_at)
    cross = np.abs(wind_at[:, 0] * accel[:, 1] - wind_at[:, 1] * accel[:, 0])
    speed = np.hypot(wind_at[:, 0], wind_at[:, 1])
    length = np.hypot(legs[:, 0], legs[:, 1])
    calm = ~np.any(jacobian != 0, axis=(1, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(speed > 0, cross / speed**3, np.where(calm, 0.0, np.inf))
        cap = np.where(length > 0, 4.0 / length, 0.0)
    return np.minimum(kappa, cap) / 8.0


class ChainNLP:
    """Objective and control-set rows of a chain with ``n`` legs (fixed ends).

    Parameters
    ----------
    problem : Problem
        Time or fuel cost; box or disk control.
    start, target : ndarray, shape (2,)
    legs : int
        ``n``; the chain has ``n - 1`` free vertices.
    extent : float
        Length scale (the domain's extent).
    center : ndarray, shape (2,)
        Offset of the scaled vertices.
    t_scale : float
        Time scale of the durations.
    eps : float
        Fuel smoothing (length units); unused for time.
    max_leg : float
        Longest leg allowed (length units): the rows ``max_leg^2 - |d_k|^2 >= 0`` keep
        the midpoint rule's error bounded, so that the optimiser cannot exploit it with
        a few long legs (a long chord of a drift costs nothing at its midpoint wind).
    """

    def __init__(self, problem: Problem, start, target, legs: int, extent: float,
                 center: NDArray[np.float64], t_scale: float, eps: float,
                 max_leg: float = np.inf) -> None:
        self.problem = problem
        self.start = np.asarray(start, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.legs = legs
        self.n_vertex_vars = 2 * (legs - 1)
        self.n_vars = self.n_vertex_vars + legs
        self.extent = extent
        self.center = center
        self.t_scale = t_scale
        self.eps = eps
        self.max_leg = max_leg
        self.is_time = isinstance(problem.cost, TimeCost)
        umax, speed = axis_limits_of(problem.control), radial_limit_of(problem.control)
        if umax is not None:  # a box
            self.rows_per_leg = 4
            self.umax = np.asarray(umax, dtype=float)
        elif speed is not None:  # a disk
            self.rows_per_leg = 1
            self.speed = float(speed)
        else:  # pragma: no cover - the caller checks
            raise TypeError(f"no NLP for the control set {problem.control!r}")
        self._key: bytes | None = None

    # --- packing --------------------------------------------------------------------
    def pack(self, x: NDArray[np.float64], durations: NDArray[np.float64]) -> NDArray:
        """Unknowns ``z`` (n_vars,) of the chain ``x`` (n + 1, 2) and durations (n,)."""
        return np.concatenate([((x[1:-1] - self.center) / self.extent).ravel(),
                               durations / self.t_scale])

    def vertices(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """The chain (n + 1, 2), ends included, from ``z``."""
        inner = self.center + self.extent * z[: self.n_vertex_vars].reshape(-1, 2)
        return np.concatenate([self.start[None], inner, self.target[None]])

    def durations(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.t_scale * z[self.n_vertex_vars:]

    # --- evaluation -----------------------------------------------------------------
    def _evaluate(self, z: NDArray[np.float64]) -> None:
        key = z.tobytes()
        if key == self._key:
            return
        x = self.vertices(z)
        t = self.durations(z)
        d = np.diff(x, axis=0)
        m = 0.5 * (x[:-1] + x[1:])
        w = self.problem.wind(m)
        self._x, self._t, self._d, self._w = x, t, d, w
        self._jac_w = wind_jacobian(self.problem.wind, m, self.extent)  # (n, 2, 2)
        self._v = d - w * t[:, None]
        self._key = key

    def _spread(self, g_d: NDArray, g_m: NDArray) -> NDArray:
        """Vertex gradient (2 (n - 1),) in scaled units from per-leg ``dF/dd`` and
        ``dF/dm`` (n, 2); arrays (R, n, 2) give (R, 2 (n - 1)) row by row."""
        g = np.zeros((*g_d.shape[:-2], self.legs + 1, 2))
        g[..., :-1, :] += 0.5 * g_m - g_d
        g[..., 1:, :] += 0.5 * g_m + g_d
        return self.extent * g[..., 1:-1, :].reshape((*g_d.shape[:-2], -1))

    def objective(self, z: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        """Objective and its gradient in ``z``."""
        self._evaluate(z)
        grad = np.zeros(self.n_vars)
        if self.is_time:
            grad[self.n_vertex_vars:] = self.t_scale
            return float(np.sum(self._t)), grad
        v = self._v
        root = np.sqrt(np.einsum("ij,ij->i", v, v) + self.eps**2)
        g_v = v / root[:, None]
        g_m = -self._t[:, None] * np.einsum("eij,ei->ej", self._jac_w, g_v)
        grad[: self.n_vertex_vars] = self._spread(g_v, g_m)
        grad[self.n_vertex_vars:] = -self.t_scale * np.einsum("ij,ij->i", g_v, self._w)
        return float(np.sum(root - self.eps)), grad

    def control_rows(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """The control-set rows (>= 0 when admissible), shape (rows_per_leg * n,)."""
        self._evaluate(z)
        v, t = self._v, self._t
        if self.rows_per_leg == 4:
            ut = self.umax[None, :] * t[:, None]  # (n, 2)
            rows = np.stack([ut - v, ut + v], axis=1)  # (n, 2, 2): sign, axis
            return (rows / self.extent).ravel()
        return (self.speed**2 * t**2 - np.einsum("ij,ij->i", v, v)) / self.extent**2

    def side_rows(self, z: NDArray[np.float64], rows: SideRows) -> NDArray[np.float64]:
        """No-crossing rows ``(n . x_j - h - bow |d_k|^2) / extent`` (>= 0), shape (R,)."""
        self._evaluate(z)
        x, d = self._x, self._d
        reach = np.einsum("ij,ij->i", rows.normals, x[rows.vertex]) - rows.offsets
        dk = d[rows.leg]
        return (reach - rows.bow * np.einsum("ij,ij->i", dk, dk)) / self.extent

    def side_jacobian(self, z: NDArray[np.float64], rows: SideRows) -> NDArray[np.float64]:
        """``d side_rows / dz``, shape (R, n_vars)."""
        self._evaluate(z)
        r = len(rows.offsets)
        g = np.zeros((r, self.legs + 1, 2))
        idx = np.arange(r)
        g[idx, rows.vertex] += rows.normals
        dk = self._d[rows.leg]
        g[idx, rows.leg + 1] -= 2.0 * rows.bow[:, None] * dk
        g[idx, rows.leg] += 2.0 * rows.bow[:, None] * dk
        out = np.zeros((r, self.n_vars))
        out[:, : self.n_vertex_vars] = g[:, 1:-1].reshape(r, -1)  # (extent * g) / extent
        return out

    def disk_rows(self, z: NDArray[np.float64], rows: DiskRows) -> NDArray[np.float64]:
        """``(side (d_k x (c - x_k)) - (r + bow |d_k|^2) |d_k|) / extent^2`` (>= 0 when
        the leg's line misses the disk), shape (R,)."""
        self._evaluate(z)
        p, d = self._x[rows.leg], self._d[rows.leg]
        to_c = rows.center - p
        turn = d[:, 0] * to_c[:, 1] - d[:, 1] * to_c[:, 0]
        length = np.hypot(d[:, 0], d[:, 1])
        return (rows.side * turn - (rows.radius + rows.bow * length**2) * length
                ) / self.extent**2

    def disk_jacobian(self, z: NDArray[np.float64], rows: DiskRows) -> NDArray[np.float64]:
        """``d disk_rows / dz``, shape (R, n_vars)."""
        self._evaluate(z)
        p, d = self._x[rows.leg], self._d[rows.leg]
        to_c = rows.center - p
        length = np.hypot(d[:, 0], d[:, 1])
        # d/dd of side (d x (c - p)) and of (r + bow |d|^2) |d|; d/dp of the first at d
        g_turn = rows.side[:, None] * np.stack([to_c[:, 1], -to_c[:, 0]], axis=-1)
        g_grow = ((rows.radius + 3.0 * rows.bow * length**2)
                  / np.where(length > 0, length, 1.0))[:, None] * d
        g_p = rows.side[:, None] * np.stack([d[:, 1], -d[:, 0]], axis=-1)
        r = len(rows.leg)
        idx = np.arange(r)
        g = np.zeros((r, self.legs + 1, 2))
        g[idx, rows.leg] += g_p - g_turn + g_grow
        g[idx, rows.leg + 1] += g_turn - g_grow
        out = np.zeros((r, self.n_vars))
        out[:, : self.n_vertex_vars] = g[:, 1:-1].reshape(r, -1) / self.extent
        return out

    def leg_rows(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(max_leg^2 - |d_k|^2) / extent^2`` (>= 0 when short enough), shape (n,)."""
        self._evaluate(z)
        d = self._d
        return (self.max_leg**2 - np.einsum("ij,ij->i", d, d)) / self.extent**2

    def leg_jacobian(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """``d leg_rows / dz``, shape (n, n_vars)."""
        self._evaluate(z)
        n = self.legs
        legs = np.arange(n)
        full_d = np.zeros((n, n, 2))
        full_d[legs, legs, :] = -2.0 * self._d
        out = np.zeros((n, self.n_vars))
        out[:, : self.n_vertex_vars] = self._spread(full_d, np.zeros_like(full_d))
        return out / self.extent**2

    def control_jacobian(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """``d control_rows / dz``, shape (rows_per_leg * n, n_vars)."""
        self._evaluate(z)
        n = self.legs
        v, t, w, jac_w = self._v, self._t, self._w, self._jac_w
        legs = np.arange(n)
        if self.rows_per_leg == 4:
            # row (k, s, j) = umax_j T_k - s v_kj with s = +1, -1:
            # d/dd = -s e_j, d/dm = s T_k J[j, :], d/dT = umax_j + s w_kj
            sign = np.array([1.0, -1.0])
            r = 4
            g_d4 = np.zeros((n, 2, 2, 2))  # (leg, sign, axis, component)
            g_m4 = np.zeros((n, 2, 2, 2))
            for s_idx, s in enumerate(sign):
                for j in (0, 1):
                    g_d4[:, s_idx, j, j] = -s
                    g_m4[:, s_idx, j, :] = s * t[:, None] * jac_w[:, j, :]
            g_t = self.umax[None, None, :] + sign[None, :, None] * w[:, None, :]  # (n, 2, 2)
            g_d = g_d4.reshape(n, r, 2)
            g_m = g_m4.reshape(n, r, 2)
            g_t = g_t.reshape(n, r)
            scale = 1.0 / self.extent
        else:
            r = 1
            g_d = (-2.0 * v)[:, None, :]
            g_m = (2.0 * t[:, None] * np.einsum("eij,ei->ej", jac_w, v))[:, None, :]
            g_t = (2.0 * self.speed**2 * t + 2.0 * np.einsum("ij,ij->i", v, w))[:, None]
            scale = 1.0 / self.extent**2
        out = np.zeros((n * r, self.n_vars))
        # per-leg contributions spread over the leg's two vertices
        full_d = np.zeros((n, r, n, 2))
        full_m = np.zeros((n, r, n, 2))
        full_d[legs, :, legs, :] = g_d
        full_m[legs, :, legs, :] = g_m
        out[:, : self.n_vertex_vars] = self._spread(full_d, full_m).reshape(n * r, -1)
        rows = np.arange(n * r)
        out[rows, self.n_vertex_vars + np.repeat(legs, r)] = self.t_scale * g_t.ravel()
        return out * scale

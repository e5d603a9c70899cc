"""Numerical transcriptions of eq. 13 / 14 with barriers and the domain (SLSQP).

:func:`collocate` solves one homotopy class; it works on any :class:`Transcription`:
:class:`_ExactFlow` for a wind that is a rigid motion (rotation or uniform; its
``rigid_motion()``), :class:`_Trapezoidal` otherwise.
"""

from __future__ import annotations

from typing import Any, Protocol, cast

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from ..errors import WindgraphError
from ..model.barriers import Barrier, Circle, HalfPlanes
from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import TimeCost
from ..model.problem import Problem
from ..model.wind import WindField, rigid_motion_of
from ..validation import as_point, as_points, at_least, positive_number
from .checks import FEASIBILITY_RTOL, _extent, path_violation
from .closed_forms import _arc_factor, _rotate
from .result import Method, MethodKind, Objective, OptimalPath

#: Default number of nodes of the numerical transcription.
DEFAULT_NODES = 61


#: Clearance (fraction of the domain's extent) that collocation keeps from barriers.
COLLOCATION_MARGIN = 1e-6


#: Largest terminal miss / dynamics defect (fraction of the domain's extent) of an
#: accepted numerical transcription.
DEFECT_RTOL = 1e-7


#: Transcription rows whose guess is farther than this fraction of the domain's extent
#: from binding are left out of the first solve (SLSQP's cost grows with the rows).
PRUNE_RTOL = 0.15


def _convex_pieces(barrier: Barrier, bounds, pad: float) -> list[HalfPlanes] | Circle:
    """The barrier as convex pieces for the transcription: half-plane sets, or a circle."""
    if isinstance(barrier, HalfPlanes | Circle):
        return barrier if isinstance(barrier, Circle) else [barrier]
    poly = barrier.as_polygon(bounds)
    pieces = [poly] if poly.equals(poly.convex_hull) else list(
        shapely.constrained_delaunay_triangles(poly).geoms)
    out = []
    for piece in pieces:
        ring = np.asarray(shapely.orient_polygons(piece).exterior.coords)[:-1]
        edge = np.roll(ring, -1, axis=0) - ring
        a = np.stack([-edge[:, 1], edge[:, 0]], axis=-1)  # inward normals (CCW ring)
        # pieces of a triangulation grow by pad, so that their shared edges stay covered
        b = np.einsum("ij,ij->i", a, ring) - pad * np.hypot(a[:, 0], a[:, 1])
        out.append(HalfPlanes.create(a, b))
    return out


def _side_rows(hp: HalfPlanes, path: NDArray[np.float64]):
    """Homotopy of a path round a convex barrier, as rows "point q satisfies a_k . x <= b_k".

    ``path`` (Q + 2, 2) holds the start, the Q constrained points and the target. Each
    point keeps the side it is on until the path leaves it, then takes the side of
    largest margin; at a change of side the point before the change must satisfy both
    sides, so that the segment between them stays outside (a half-plane is convex).

    Returns
    -------
    points, sides : ndarray of intp, shape (R,)
        Index ``q`` in ``0 .. Q-1`` of the constrained point and the side ``k``.
    """
    norms = np.hypot(hp.a[:, 0], hp.a[:, 1])
    margin = (hp.b - path @ hp.a.T) / norms  # (Q + 2, K), >= 0 on the outer side of k
    sides = np.empty(len(path), dtype=np.intp)
    current = int(np.argmax(margin[0]))
    for q in range(len(path)):  # a scan along the path: each side depends on the last
        if margin[q, current] < 0.0:
            current = int(np.argmax(margin[q]))
        sides[q] = current
    change = np.flatnonzero(sides[1:] != sides[:-1])
    before = np.where(change >= 1, change, change + 1)
    side = np.where(change >= 1, sides[change + 1], sides[change])
    keep = (before >= 1) & (before <= len(path) - 2)
    points = np.concatenate([np.arange(1, len(path) - 1), before[keep]]) - 1
    return points, np.concatenate([sides[1:-1], side[keep]])


class Transcription(Protocol):
    """What :func:`collocate` asks of a transcription of eq. 13 / 14 into an NLP in ``z``.

    ``z`` is scaled: positions by ``length``, controls by ``speed``, the final time by
    ``time``. Implemented by :class:`_ExactFlow` (piecewise-constant controls flown
    exactly in a rigid-motion wind) and :class:`_Trapezoidal` (trapezoidal collocation,
    any wind).
    """

    #: Unknowns.
    nz: int
    #: Length scale of the positions in ``z`` (length units).
    length: float
    #: Fractions of the duration at which the constrained points lie, shape (Q,).
    fractions: NDArray[np.float64]

    def seed(self, x: NDArray[np.float64], tf: float) -> NDArray[np.float64]:
        """``z`` (nz,) flying the nodes ``x`` uniformly in time over ``tf``."""
        ...

    def control_columns(self) -> NDArray[np.intp]:
        """Columns of ``z`` holding the controls, shape (C, 2)."""
        ...

    def position_columns(self) -> NDArray[np.intp]:
        """Columns of ``z`` holding positions (kept in the domain by bounds); may be empty
        (the domain then enters as linear rows on the constrained points)."""
        ...

    def with_controls(self, z: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``z`` with its controls replaced by ``u`` (C, 2), unscaled."""
        ...

    def points(self, z: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The constrained points (Q, 2) and their Jacobian (Q, 2, nz)."""
        ...

    def equalities(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Equality constraints (terminal miss or defects), scaled by ``length``."""
        ...

    def equalities_jacobian(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Their Jacobian, shape (rows, nz)."""
        ...

    def objective_value(self, z: NDArray[np.float64]) -> float:
        """The (smoothed, scaled) objective."""
        ...

    def objective_gradient(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """Its gradient, shape (nz,)."""
        ...

    def sag(self, tf: float, ground_speed: float) -> float:
        """Bound on how far the path bows away from the chord between constrained points."""
        ...

    def result(self, z: NDArray[np.float64]):
        """Times (K,), positions (K, 2), controls (K, 2) and the unsmoothed cost of ``z``."""
        ...

    def method(self) -> Method:
        """The :class:`~windgraph.optimal.result.Method` of its results."""
        ...


class _ExactFlow:
    """Transcription with M piecewise-constant controls, flown exactly in an affine wind.

    In the wind ``w = omega J p + c`` (rotation: ``c = 0``; uniform: ``omega = 0``) the
    position at time ``tau`` is ``R(-omega tau) I + c tau + sum_j A_j(tau) u_j`` with
    ``A_j(tau) = int_{t_j}^{min(tau, t_{j+1})} R(omega (s - tau)) ds`` in closed form: linear
    in the controls for a fixed final time. Unknowns ``z = (u / speed, t_f / time)``;
    no dynamics constraint but the terminal one, and every result is an admissible flight.
    """

    def __init__(self, start, target, omega: float, drift, m: int, objective: Objective,
                 length: float, speed: float, time: float) -> None:
        self.start, self.target = start, target
        self.omega, self.drift, self.m = omega, np.asarray(drift, dtype=float), m
        self.objective = objective
        self.length, self.speed, self.time = length, speed, time
        self.smoothing = 1e-3 * speed
        self.nz = 2 * m + 1
        #: constrained points: the node times and the interval midpoints, as fractions
        self.fractions = np.arange(1, 2 * m) / (2 * m)
        self._cache: tuple[bytes, Any] | None = None

    def unpack(self, z):
        return z[:-1].reshape(-1, 2) * self.speed, z[-1] * self.time

    def _matrices(self, tf: float, fractions):
        """``p0`` (Q, 2) and ``A`` (Q, 2, M, 2) of the positions at ``fractions * tf``."""
        h = tf / self.m
        tau = fractions * tf
        tj = np.arange(self.m) * h
        ell = np.clip(tau[:, None] - tj[None, :], 0.0, h)
        factor = ell * _arc_factor(self.omega, ell)
        angle = self.omega * (tj[None, :] + 0.5 * ell - tau[:, None])
        c, s = factor * np.cos(angle), factor * np.sin(angle)
        a = np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=1)
        p0 = _rotate(self.start, -self.omega * tau) + self.drift * tau[:, None]
        return p0, a

    def positions(self, z, fractions):
        u, tf = self.unpack(z)
        p0, a = self._matrices(tf, fractions)
        return p0 + np.einsum("qimj,mj->qi", a, u)

    def _flow(self, z):
        """Positions (Q + 1, 2) at the constrained points and the end, and d/dz."""
        key = z.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        fractions = np.append(self.fractions, 1.0)
        u, tf = self.unpack(z)
        p0, a = self._matrices(tf, fractions)
        p = p0 + np.einsum("qimj,mj->qi", a, u)
        jac = np.empty((len(fractions), 2, self.nz))
        jac[:, :, :-1] = a.reshape(len(fractions), 2, -1) * self.speed
        dt = 1e-6 * tf  # the final time enters nonlinearly: central difference
        zp, zm = z.copy(), z.copy()
        zp[-1] += dt / self.time
        zm[-1] -= dt / self.time
        jac[:, :, -1] = (self.positions(zp, fractions) - self.positions(zm, fractions)) / (
            2 * dt) * self.time
        self._cache = (key, (p, jac))
        return p, jac

    def points(self, z):
        p, jac = self._flow(z)
        return p[:-1], jac[:-1]

    def equalities(self, z):
        p, _ = self._flow(z)
        return (p[-1] - self.target) / self.length

    def equalities_jacobian(self, z):
        _, jac = self._flow(z)
        return jac[-1] / self.length

    def control_columns(self) -> NDArray[np.intp]:
        return np.arange(2 * self.m).reshape(-1, 2)

    def objective_value(self, z) -> float:
        if self.objective == "time":
            return float(z[-1])
        u, tf = self.unpack(z)
        speed = np.sqrt(np.einsum("ij,ij->i", u, u) + self.smoothing**2)
        return float(tf / self.m * speed.sum() / self.length)

    def objective_gradient(self, z):
        g = np.zeros_like(z)
        if self.objective == "time":
            g[-1] = 1.0
            return g
        u, tf = self.unpack(z)
        speed = np.sqrt(np.einsum("ij,ij->i", u, u) + self.smoothing**2)
        g[:-1] = (tf / self.m * u / speed[:, None] * self.speed / self.length).ravel()
        g[-1] = float(speed.sum()) / self.m * self.time / self.length
        return g

    def seed(self, x, tf: float):
        """``z`` flying the nodes ``x`` (M + 1, 2), uniform in time over ``tf``, exactly."""
        h = tf / self.m
        t = np.arange(self.m + 1) * h
        y = _rotate(x - self.drift * t[:, None], self.omega * t)  # co-moving coordinates
        mid = t[:-1] + 0.5 * h
        u = _rotate(np.diff(y, axis=0), -self.omega * mid) / (h * _arc_factor(self.omega, h))
        return np.append((u / self.speed).ravel(), tf / self.time)

    def sag(self, tf: float, ground_speed: float) -> float:
        """Bound on how far the path bows away from the chord between constrained points."""
        step = tf / (2 * self.m)
        return abs(self.omega) * ground_speed * step**2 / 8

    def result(self, z, samples_per_interval: int = 8):
        """Times (K,), positions (K, 2), controls (K, 2), cost: the flight ``z`` describes."""
        u, tf = self.unpack(z)
        fractions = np.linspace(0.0, 1.0, samples_per_interval * self.m + 1)
        positions = self.positions(z, fractions)
        positions[0] = self.start
        index = np.minimum((fractions * self.m).astype(np.intp), self.m - 1)
        cost = tf if self.objective == "time" else tf / self.m * float(np.hypot(*u.T).sum())
        return fractions * tf, positions, u[index], float(cost)

    def with_controls(self, z, u):
        return np.append((u / self.speed).ravel(), z[-1])

    def position_columns(self) -> NDArray[np.intp]:
        return np.zeros(0, dtype=np.intp)  # positions are integrated, not unknowns

    def method(self) -> Method:
        return Method(MethodKind.EXACT_FLOW, size=self.m)


class _Trapezoidal:
    """Trapezoidal collocation for a general wind: N nodes, positions and controls unknown.

    Unknowns ``z = (x_1 .. x_{N-2} / length, u_0 .. u_{N-1} / speed, t_f / time)``; the
    ends are fixed. Equalities: the defects ``x_{k+1} - x_k - h/2 (f_k + f_{k+1})``; the
    wind's Jacobian is exact for a rotation or uniform wind, central differences otherwise.
    """

    def __init__(self, start, target, wind: WindField, n: int, objective: Objective,
                 length: float, speed: float, time: float) -> None:
        self.start, self.target, self.wind, self.n = start, target, wind, n
        self.objective = objective
        self.length, self.speed, self.time = length, speed, time
        self.smoothing = 1e-3 * speed
        self.nz = 2 * (n - 2) + 2 * n + 1
        self.weights = np.full(n, 1.0 / (n - 1))
        self.weights[[0, -1]] *= 0.5
        #: constrained points: the inner nodes, as fractions of the duration
        self.fractions = np.linspace(0, 1, n)[1:-1]

    def unpack(self, z):
        n, ls = self.n, self.length
        x = np.concatenate([self.start[None], z[: 2 * (n - 2)].reshape(-1, 2) * ls,
                            self.target[None]])
        u = z[2 * (n - 2): -1].reshape(-1, 2) * self.speed
        return x, u, z[-1] * self.time

    def _wind(self, x):
        motion = rigid_motion_of(self.wind)
        if motion is not None and motion.omega == 0.0:
            return self.wind(x), np.zeros((len(x), 2, 2))
        if motion is not None:
            jac = motion.omega * np.array([[0.0, 1.0], [-1.0, 0.0]])
            return self.wind(x), np.broadcast_to(jac, (len(x), 2, 2))
        step = 1e-6 * self.length
        jac = np.empty((len(x), 2, 2))
        for j in range(2):  # central differences, one axis at a time
            e = np.zeros(2)
            e[j] = step
            jac[:, :, j] = (self.wind(x + e) - self.wind(x - e)) / (2 * step)
        return self.wind(x), jac

    def points(self, z):
        x, _, _ = self.unpack(z)
        q = self.n - 2
        jac = np.zeros((q, 2, self.nz))
        idx = np.arange(q)
        for j in range(2):
            jac[idx, j, 2 * idx + j] = self.length
        return x[1:-1], jac

    def equalities(self, z):
        x, u, tf = self.unpack(z)
        f = self._wind(x)[0] + u
        h = tf / (self.n - 1)
        return ((x[1:] - x[:-1] - 0.5 * h * (f[:-1] + f[1:])) / self.length).ravel()

    def equalities_jacobian(self, z):
        n, ls, us = self.n, self.length, self.speed
        x, u, tf = self.unpack(z)
        w, jw = self._wind(x)
        f = w + u
        h = tf / (n - 1)
        jac = np.zeros((n - 1, 2, self.nz))
        seg = np.arange(n - 1)
        for node, sign in ((seg, -1.0), (seg + 1, 1.0)):
            inner = (node >= 1) & (node <= n - 2)
            block = sign * np.eye(2) - 0.5 * h * jw[node]  # d defect_k / d x_node
            for j in range(2):
                jac[seg[inner], :, 2 * (node[inner] - 1) + j] = block[inner, :, j]
                jac[seg, j, 2 * (n - 2) + 2 * node + j] = -0.5 * h * us / ls
        jac[:, :, -1] = -0.5 / (n - 1) * (f[:-1] + f[1:]) * self.time / ls
        return jac.reshape(2 * (n - 1), self.nz)

    def control_columns(self) -> NDArray[np.intp]:
        return 2 * (self.n - 2) + np.arange(2 * self.n).reshape(-1, 2)

    def objective_value(self, z) -> float:
        if self.objective == "time":
            return float(z[-1])
        _, u, tf = self.unpack(z)
        speed = np.sqrt(np.einsum("ij,ij->i", u, u) + self.smoothing**2)
        return float(tf * self.weights @ speed / self.length)

    def objective_gradient(self, z):
        g = np.zeros_like(z)
        if self.objective == "time":
            g[-1] = 1.0
            return g
        _, u, tf = self.unpack(z)
        speed = np.sqrt(np.einsum("ij,ij->i", u, u) + self.smoothing**2)
        g[2 * (self.n - 2): -1] = (
            (tf * self.weights / speed)[:, None] * u * self.speed / self.length).ravel()
        g[-1] = float(self.weights @ speed) * self.time / self.length
        return g

    def seed(self, x, tf: float):
        h = tf / (self.n - 1)
        w = self._wind(x)[0]
        seg = (x[1:] - x[:-1]) / h - 0.5 * (w[1:] + w[:-1])
        u = np.concatenate([seg[:1], 0.5 * (seg[1:] + seg[:-1]), seg[-1:]])
        return np.concatenate([(x[1:-1] / self.length).ravel(), (u / self.speed).ravel(),
                               [tf / self.time]])

    def sag(self, tf: float, ground_speed: float) -> float:
        return 0.0  # the path is the polyline through the nodes

    def result(self, z):
        x, u, tf = self.unpack(z)
        cost = tf if self.objective == "time" else float(tf * self.weights @ np.hypot(*u.T))
        return np.linspace(0.0, tf, self.n), x, u, float(cost)

    def with_controls(self, z, u):
        z = z.copy()
        z[2 * (self.n - 2): -1] = (u / self.speed).ravel()
        return z

    def position_columns(self) -> NDArray[np.intp]:
        return np.arange(2 * (self.n - 2))

    def method(self) -> Method:
        return Method(MethodKind.COLLOCATION, size=self.n)


def collocate(
    problem: Problem,
    start: ArrayLike,
    target: ArrayLike,
    guess: ArrayLike,
    final_time: float,
    *,
    nodes: int = DEFAULT_NODES,
    max_iter: int = 200,
) -> OptimalPath | None:
    """The constrained optimum in the homotopy class of one initial guess (SLSQP).

    For a rotation or uniform wind the controls are piecewise constant on ``nodes - 1``
    intervals and the flight is integrated exactly (:class:`_ExactFlow`): the cost is
    that of an admissible flight, an upper bound of the optimum. For another wind,
    trapezoidal collocation on ``nodes`` nodes (:class:`_Trapezoidal`). Constraints on
    the constrained points (node times and midpoints; collocation: the nodes): the
    domain, and per barrier the side of each point that the guess fixes
    (:func:`_side_rows`; a circle: ``|x - c| >= R``), with a clearance of
    :data:`COLLOCATION_MARGIN` plus the bow of the path between points; the control set
    (bounds for a box, ``|u|^2 <= V^2`` for a disk). Rows whose guess is farther than
    :data:`PRUNE_RTOL` of the domain's extent from their bound are left out, and put
    back (one more solve) if the result then violates one. The fuel objective smooths
    ``||u||`` by ``1e-3`` of the largest speed; the returned cost is unsmoothed.

    Parameters
    ----------
    problem : Problem
        Its wind, control, cost (TimeCost or FuelCost), barriers and domain.
    start, target : array_like, shape (2,)
    guess : array_like, shape (K, 2)
        Initial path from ``start`` to ``target``, sampled uniformly in time; a dense
        one (K >> nodes) fixes the homotopy (the side of each point) best.
    final_time : float
        Duration of the guess (time units), ``> 0``.
    nodes : int
    max_iter : int
        SLSQP iterations per solve.

    Returns
    -------
    OptimalPath or None
        ``None`` if the result misses the target by more than :data:`DEFECT_RTOL` or
        leaves the domain or enters a barrier by more than :data:`FEASIBILITY_RTOL` (both
        relative to the domain's extent), on a dense sampling.

    Notes
    -----
    Cost: dense SLSQP, ``O(n_z^2 (n_z + rows))`` per iteration with ``n_z = 2 nodes``
    (exact flow) or ``4 nodes`` (trapezoidal): about a second for 61 nodes.
    """
    start = as_point(start, "start")
    target = as_point(target, "target")
    path = as_points(guess, "guess")
    if path.ndim != 2 or len(path) < 2:
        raise WindgraphError(f"guess must have shape (K, 2) with K >= 2, got {path.shape}")
    at_least(nodes, 3, "nodes")
    positive_number(final_time, "final_time")
    n = nodes
    objective: Objective = "time" if isinstance(problem.cost, TimeCost) else "fuel"
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    control = problem.control
    vmax = control.max_speed
    wind = problem.wind
    scales = (extent / 2, vmax, final_time)
    tr: Transcription
    motion = rigid_motion_of(wind)
    if motion is not None:
        tr = _ExactFlow(start, target, motion.omega, motion.drift, n - 1, objective, *scales)
    else:
        tr = _Trapezoidal(start, target, wind, n, objective, *scales)

    def at(fractions):  # the guess at fractions of its duration, shape (F, 2)
        s = np.linspace(0.0, 1.0, len(path))
        return np.stack([np.interp(fractions, s, path[:, k]) for k in range(2)], axis=-1)

    x0 = at(np.linspace(0.0, 1.0, n))
    x0[0], x0[-1] = start, target
    z0 = tr.seed(x0, final_time)
    cols = tr.control_columns()
    z0 = tr.with_controls(z0, control.project(z0[cols] * vmax))
    lo = np.full(tr.nz, -np.inf)
    hi = np.full(tr.nz, np.inf)
    lo[-1], hi[-1] = 0.2, 5.0  # the final time, relative to the guess's
    axis_limits = axis_limits_of(control)
    if axis_limits is not None:
        umax = axis_limits / vmax
        lo[cols], hi[cols] = -umax, umax
    inner = tr.position_columns()
    if len(inner):  # the domain as bounds of the position unknowns
        lo[inner] = np.tile(bounds[:, 0], len(inner) // 2) / tr.length
        hi[inner] = np.tile(bounds[:, 1], len(inner) // 2) / tr.length
    z0 = np.clip(z0, lo, hi)

    ground = float(np.max(np.hypot(*wind(x0).T))) + vmax
    margin = COLLOCATION_MARGIN * extent + 2.0 * tr.sag(5.0 * final_time, ground)
    seed_points = np.concatenate([start[None], at(tr.fractions), target[None]])
    rows = _linear_rows(problem, seed_points, margin, with_domain=not len(inner))
    circles = []
    for barrier in problem.barriers:
        if isinstance(barrier, Circle):
            step = float(np.max(np.hypot(*np.diff(seed_points, axis=0).T)))
            circles.append((np.asarray(barrier.center, dtype=float),
                            barrier.radius + margin + 2 * step**2 / (8 * barrier.radius)))
    disk = radial_limit_of(control) is not None  # |u| <= vmax, scaled: |z[cols]| <= 1
    z = z0
    for prune in (True, False):
        keep = rows[3] <= PRUNE_RTOL * extent if prune else np.ones(len(rows[0]), dtype=bool)
        row_q, row_a, row_b = rows[0][keep], rows[1][keep], rows[2][keep]

        def inequalities(z, row_q=row_q, row_a=row_a, row_b=row_b):
            p, _ = tr.points(z)
            out = [(row_b - np.einsum("rk,rk->r", row_a, p[row_q])) / tr.length]
            for c, r in circles:
                d = p - c
                out.append((np.einsum("qk,qk->q", d, d) - r * r) / (r * tr.length))
            if disk:
                u = z[cols]
                out.append(1.0 - np.einsum("ij,ij->i", u, u))
            return np.concatenate(out)

        def inequalities_jacobian(z, row_q=row_q, row_a=row_a):
            p, jac = tr.points(z)
            out = [-np.einsum("rk,rkz->rz", row_a, jac[row_q]) / tr.length]
            for c, r in circles:
                out.append(2 * np.einsum("qk,qkz->qz", p - c, jac) / (r * tr.length))
            if disk:
                dj = np.zeros((len(cols), tr.nz))
                dj[np.arange(len(cols))[:, None], cols] = -2 * z[cols]
                out.append(dj)
            return np.concatenate(out)

        constraints = [{"type": "eq", "fun": tr.equalities, "jac": tr.equalities_jacobian}]
        if len(row_q) or circles or disk:
            constraints.append({"type": "ineq", "fun": inequalities,
                                "jac": inequalities_jacobian})
        res = minimize(tr.objective_value, z, jac=tr.objective_gradient, method="SLSQP",
                       bounds=list(zip(lo, hi, strict=True)), constraints=constraints,
                       options={"maxiter": max_iter, "ftol": 1e-12})
        z = tr.with_controls(res.x, control.project(res.x[cols] * vmax))
        times, positions, controls, cost = tr.result(z)
        miss = float(np.max(np.abs(tr.equalities(z)))) * tr.length
        violation = path_violation(positions, bounds, problem.barriers)
        if miss <= DEFECT_RTOL * extent and violation <= FEASIBILITY_RTOL * extent:
            return OptimalPath(cost, times, positions, controls, tr.method())
        if np.all(keep):
            break
    return None


def _linear_rows(problem: Problem, path: NDArray[np.float64], margin: float, *,
                 with_domain: bool):
    """Linear constraints ``b - a . x_q >= 0`` on the constrained points of a transcription.

    ``path`` (Q + 2, 2) is the guess at the start, the Q points and the target. Rows:
    the domain (if ``with_domain``), then each convex piece of each polygonal barrier
    with the sides of :func:`_side_rows`, all ``margin`` clear.

    Returns
    -------
    q : ndarray of intp, shape (R,)
    a : ndarray, shape (R, 2)
        Unit normals.
    b : ndarray, shape (R,)
    slack : ndarray, shape (R,)
        ``b - a . x_q`` for the guess, to leave out rows far from binding.
    """
    bounds = problem.grid.bounds
    points = path[1:-1]
    q_all = np.arange(len(points))
    rq, ra, rb = [], [], []
    if with_domain:
        for k in range(2):
            e = np.eye(2)[k]
            rq += [q_all, q_all]
            ra += [np.tile(-e, (len(q_all), 1)), np.tile(e, (len(q_all), 1))]
            rb += [np.full(len(q_all), -bounds[k, 0] - margin),
                   np.full(len(q_all), bounds[k, 1] - margin)]
    for barrier in problem.barriers:
        if isinstance(barrier, Circle):
            continue
        # not a Circle (skipped above), so the pieces are half-plane sets
        pieces = cast(list[HalfPlanes],
                      _convex_pieces(barrier, bounds, pad=COLLOCATION_MARGIN * _extent(bounds)))
        for hp in pieces:
            q, side = _side_rows(hp, path)
            norms = np.hypot(hp.a[side, 0], hp.a[side, 1])
            rq.append(q)
            ra.append(hp.a[side] / norms[:, None])
            rb.append(hp.b[side] / norms - margin)
    if not rq:
        return np.zeros(0, dtype=np.intp), np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    q, a, b = np.concatenate(rq), np.concatenate(ra), np.concatenate(rb)
    return q, a, b, b - np.einsum("rk,rk->r", a, points[q])


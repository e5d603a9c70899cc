"""True optimal costs and paths: the paper's "analytical solutions" (Section 4, blue boxes).

The graph method estimates the least cost of eq. 4; this module computes the value it
converges to, so the two can be compared, for any start, target and rotation rate:

time_optimal_rotating   least time in the rigid rotation ``w = omega (x2, -x1)``, no barrier
fuel_optimal_rotating   least fuel (free final time) in the same wind, no barrier
straight_line_optimal   least time or fuel in a uniform wind: the straight line (eq. 10)
optimal_path            the constrained optimum of a :class:`~windgraph.model.problem.Problem`:
                        a closed form where its path stays clear, else the methods below
gate_lower_bound        a lower bound of the constrained optimum (paths through a gate)
collocate               numerical transcription of eq. 13 / 14 with barriers and domain
path_violation          how far a sampled path leaves the domain or enters a barrier
rotated_box_support     support function of the rotating-frame reachable set (box)

Method
------
**Rotating frame.** With ``J = [[0, 1], [-1, 0]]`` the wind is ``w = omega J p``, and
``exp(omega J t) = R(-omega t)`` where ``R(a)`` is the counter-clockwise rotation by ``a``
(so the wind turns the plane clockwise for ``omega > 0``). In the co-rotating coordinates
``y = R(omega t) p`` the dynamics ``p' = w + u`` become ``y' = R(omega t) u``: the wind is
gone and the control is rotated. The set reachable at time ``t`` is the convex set
``I + int_0^t R(omega tau) Omega_u dtau`` with support function
``h_t(n) = int_0^t h_U(R(-omega tau) n) dtau``; the target sits at ``y_T(t) = R(omega t) T``.

**Least time** is the first root of the gap
``g(t) = max_{|n|=1} [n . (y_T(t) - I) - h_t(n)]`` (positive while the target is outside
the reachable set). For the box, ``h_U(m) = umax_1 |m_1| + umax_2 |m_2|`` and ``h_t`` is
integrated exactly piece by piece between the angles where a component of
``R(-omega tau) n`` changes sign (:func:`rotated_box_support`); the inner maximum is a
1-D search over the angle of ``n``. For the disk, ``h_t(n) = V t`` and
``g(t) = |R(omega t) T - I| - V t``. ``g`` is Lipschitz with constant
``|omega| |T| + max |u|``, so steps ``g / L`` never pass a root; a secant overshoot then
brackets the first root for Brent's method. The optimal control is the extremal one,
``u(tau) = argmax_{u in Omega_u} u . R(-omega tau) n*`` (bang-bang for the box), which
drives ``y`` to the point of the reachable set with outward normal ``n*``: the target.

**Least fuel** with free final time is ``| |T| - |I| |`` for ``omega != 0``: the wind is
tangential, so ``d|p|/dt = u . p / |p| <= |u|`` bounds the fuel below, and thrusting only
radially while the wind carries the UAV round to the target's bearing attains it (the
bound is discontinuous at ``omega = 0``, where the least fuel is ``|T - I|``).

**Barriers and the domain.** A closed-form path is used only when it stays inside the
domain and out of every barrier (checked on a dense sampling with
:func:`path_violation`). Otherwise:

* fuel in a rotation: the radius change is moved in time (held at one end radius while
  passing a barrier costs no fuel); failing that, a radial-thrust flight whose radius
  profile goes round the barriers, found by dynamic programming in (time, radius) (its
  fuel is the total variation of the radius; an upper bound within about twice its
  clearance margin);
* time (or a uniform wind): two closed-form legs meeting on the boundary of the barrier
  that the closed form crosses (its corners and boundary points tried, then refined).
  A steady wind makes the cost of a leg independent of when it starts, so when the
  constrained optimum touches the barrier at one point this is exact. It can be
  certified: a path that crosses a segment ``G`` costs at least
  ``min_{v in G} c(I, v) + c(v, T)`` (:func:`gate_lower_bound`), a lower bound of the
  optimum when ``G`` separates start from target (for the paper's wedge, which touches
  the domain's top edge: the segment from its apex down to the bottom edge);
* failing both (or on request): a numerical transcription (:func:`collocate`; SLSQP),
  started from seeds in several homotopy classes (the closed-form path led round each
  barrier it crosses on either side, the straight line, their average, the caller's
  guess); the best result that stays clear is kept.

``OptimalPath.method`` says which of these produced the number.

Conventions are those of :mod:`windgraph` (units, open barriers, ``inf`` for
unreachable).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, cast, overload

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize, minimize_scalar

from ..errors import OutsideDomainError, WindgraphError
from ..model.barriers import Barrier, Circle, HalfPlanes, any_segment_hits
from ..model.controls import BoxControl, ControlSet, DiskControl
from ..model.costs import FuelCost, RunningCost, TimeCost
from ..model.edge_costs import solve_segments
from ..model.problem import Problem
from ..model.wind import RotationWind, UniformWind, WindField
from ..validation import as_points

#: Default number of trajectory samples returned by the closed forms.
DEFAULT_SAMPLES = 401
#: Samples used to check that a closed-form path stays clear (its chords are what is
#: tested, so they must be short: 4001 samples of a 2 pi arc of radius 100 sag 2e-4).
CHECK_SAMPLES = 4001
#: Default number of nodes of the numerical transcription.
DEFAULT_NODES = 61
#: Angles of the grid on which the inner maximum over the unit normal starts.
_ANGLE_GRID = 720
#: A path is feasible when it leaves the domain or enters a barrier by at most this
#: fraction of the domain's extent (the collocation keeps ``COLLOCATION_MARGIN`` clear).
FEASIBILITY_RTOL = 1e-7
#: Clearance (fraction of the domain's extent) that collocation keeps from barriers.
COLLOCATION_MARGIN = 1e-6
#: Largest terminal miss / dynamics defect (fraction of the domain's extent) of an
#: accepted numerical transcription.
DEFECT_RTOL = 1e-7
#: Relative width (of the domain's extent) of the detours that seed the homotopy classes.
DETOUR_RTOL = 0.02
#: Transcription rows whose guess is farther than this fraction of the domain's extent
#: from binding are left out of the first solve (SLSQP's cost grows with the rows).
PRUNE_RTOL = 0.15
#: Points of a barrier's boundary tried as via points (plus its corners).
VIA_SAMPLES = 32
#: Time steps and radii of the radial-thrust dynamic programme (fuel round barriers).
RADIAL_STEPS = 1440
RADIAL_RADII = 1601
#: Samples of each leg of a via path (its chords must be short for the clearance check).
VIA_LEG_SAMPLES = 1001

Objective = Literal["time", "fuel"]


@dataclass(frozen=True, eq=False)
class OptimalPath:
    """An optimal (or best found) path from a start to a target.

    Attributes
    ----------
    cost : float
        Optimal value of the objective: time units for time, length units for fuel;
        ``inf`` where the target is unreachable.
    times : ndarray, shape (K,)
        Time stamps, from 0 to the final time (time units).
    positions : ndarray, shape (K, 2)
        Trajectory ``p(t)`` (length units).
    controls : ndarray, shape (K, 2)
        Air-relative velocity ``u(t)`` (length per time unit); on a sample the value on
        the interval that starts there (for a control that turns continuously, its value
        at that time), the last row repeating the one before.
    method : str
        Which method produced it: ``"closed form: ..."``, ``"closed form via the point
        ..."``, ``"radial thrust, radius profile by dynamic programming ..."``,
        ``"direct transcription ..."`` or ``"direct collocation ..."``.
    feasible : bool
        Whether the path respects the barriers and the domain within
        :data:`FEASIBILITY_RTOL` (closed forms without a problem: ``True``). A path that
        is not feasible is the best available lower bound, not an admissible flight.
    """

    cost: float
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    controls: NDArray[np.float64]
    method: str
    feasible: bool = True

    @property
    def final_time(self) -> float:
        """Duration of the flight (time units); ``inf`` if unreachable."""
        return float(self.times[-1]) if np.isfinite(self.cost) else float("inf")

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw the path on ``ax`` (a new figure's axes if ``None``); return the line."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        kwargs.setdefault("color", "tab:blue")
        (line,) = ax.plot(self.positions[:, 0], self.positions[:, 1], **kwargs)
        return line


# --- small array kernels --------------------------------------------------------------
def _rotate(v: ArrayLike, angle: ArrayLike) -> NDArray[np.float64]:
    """``R(angle) v``, counter-clockwise: ``v`` of shape (..., 2), ``angle`` broadcast to (...)."""
    v = np.asarray(v, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _unit(angle: ArrayLike) -> NDArray[np.float64]:
    """Unit vectors ``(cos a, sin a)``, shape ``angle.shape + (2,)``."""
    a = np.asarray(angle, dtype=float)
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _piece_bounds(phi: NDArray[np.float64], t: NDArray[np.float64], omega: float,
                  n_kinks: int) -> NDArray[np.float64]:
    """Times splitting ``[0, t]`` where a component of ``R(-omega tau) n(phi)`` changes sign.

    Parameters
    ----------
    phi : ndarray, shape (...)
        Angles of the normals ``n = (cos phi, sin phi)`` (radians).
    t : ndarray, broadcastable to ``phi``
        Horizons (time units), ``>= 0``.
    omega : float
        Rotation rate (radians per time unit).
    n_kinks : int
        At least the number of sign changes in ``[0, max t]``.

    Returns
    -------
    ndarray, shape (..., n_kinks + 2)
        Non-decreasing times ``0, tau_1, ..., t`` (the ``tau_j`` clipped to ``t``).
    """
    t = np.broadcast_to(np.asarray(t, dtype=float), phi.shape)
    if omega == 0.0:
        kinks = np.broadcast_to(t[..., None], (*phi.shape, n_kinks))
    else:
        # The angle phi - omega tau meets a multiple of pi/2 first after turning by delta.
        delta = np.mod(np.sign(omega) * phi, np.pi / 2)
        with np.errstate(over="ignore"):  # a tiny omega: the kinks are beyond t (inf)
            kinks = (delta[..., None] + (np.pi / 2) * np.arange(n_kinks)) / abs(omega)
    zero = np.zeros((*phi.shape, 1))
    return np.concatenate([zero, np.minimum(kinks, t[..., None]), t[..., None]], axis=-1)


def _n_kinks(omega: float, t_max: float) -> int:
    return int(abs(omega) * t_max / (np.pi / 2)) + 2


@overload
def _arc_factor(omega: float, length: float) -> np.float64: ...
@overload
def _arc_factor(omega: float, length: NDArray[np.float64]) -> NDArray[np.float64]: ...
def _arc_factor(
    omega: float, length: float | NDArray[np.float64]
) -> np.float64 | NDArray[np.float64]:
    """``int_a^b R(omega s) ds = length * factor * R(omega (a + b) / 2)``: the factor."""
    return np.sinc(omega * length / (2 * np.pi))


def rotated_box_support(
    phi: ArrayLike, t: ArrayLike, omega: float, umax: ArrayLike
) -> NDArray[np.float64]:
    """Support function ``h_t(n)`` of the set reachable from 0 in the rotating frame, box.

    ``h_t(n) = int_0^t umax_1 |cos(phi - omega tau)| + umax_2 |sin(phi - omega tau)| dtau``
    for ``n = (cos phi, sin phi)``, in closed form: on each piece between sign changes
    the integrand is a sinusoid, integrated exactly (and stably as ``omega -> 0``).

    Parameters
    ----------
    phi : array_like, shape (...)
        Normal angles (radians).
    t : array_like, broadcastable to ``phi``
        Horizons (time units), ``>= 0``.
    omega : float
        Rotation rate (radians per time unit), any sign.
    umax : array_like, shape (2,)
        Box half-widths (length per time unit).

    Returns
    -------
    ndarray, shape (...)
        ``h_t(n)`` in length units.
    """
    phi = np.asarray(phi, dtype=float)
    t = np.asarray(t, dtype=float)
    a, b = np.asarray(umax, dtype=float)
    bounds = _piece_bounds(phi, t, omega, _n_kinks(omega, float(np.max(t, initial=0.0))))
    length = np.diff(bounds, axis=-1)
    psi = phi[..., None] - omega * 0.5 * (bounds[..., 1:] + bounds[..., :-1])
    g = a * np.abs(np.cos(psi)) + b * np.abs(np.sin(psi))
    return np.sum(length * _arc_factor(omega, length) * g, axis=-1)


def _box_support_scalar(phi: float, t: float, omega: float, a: float, b: float) -> float:
    """:func:`rotated_box_support` for one angle, in plain floats (the inner 1-D search
    calls it thousands of times; numpy's per-call overhead would dominate)."""
    if omega == 0.0 or t == 0.0:
        return t * (a * abs(math.cos(phi)) + b * abs(math.sin(phi)))
    quarter = math.pi / 2
    rate = abs(omega)
    first = math.fmod(math.copysign(1.0, omega) * phi, quarter)
    if first < 0.0:
        first += quarter
    total, lo, j = 0.0, 0.0, 0
    while lo < t:
        hi = min((first + j * quarter) / rate, t) if first + j * quarter > 0.0 else 0.0
        j += 1
        if hi <= lo:
            continue
        length = hi - lo
        half = 0.5 * omega * length
        factor = math.sin(half) / half if half != 0.0 else 1.0
        psi = phi - omega * 0.5 * (lo + hi)
        total += length * factor * (a * abs(math.cos(psi)) + b * abs(math.sin(psi)))
        lo = hi
    return total


def _box_pieces(phi: float, t: float, omega: float, umax: NDArray[np.float64]):
    """The bang-bang extremal of the box for the normal angle ``phi`` on ``[0, t]``.

    Returns
    -------
    bounds : ndarray, shape (P + 1,)
        Switching times, from 0 to ``t``: ``u`` is constant between them.
    u : ndarray, shape (P, 2)
        ``umax * sign(R(-omega tau) n)`` on each piece (length per time unit).
    """
    grid = _piece_bounds(np.array(phi), np.array(t), omega, _n_kinks(omega, t))
    grid = np.unique(grid)
    if len(grid) < 2:
        grid = np.array([0.0, t])
    mid = 0.5 * (grid[1:] + grid[:-1])
    return grid, umax * np.sign(_unit(phi - omega * mid))


def _fly_pieces(bounds: NDArray[np.float64], u: NDArray[np.float64],
                times: NDArray[np.float64], start: NDArray[np.float64], omega: float):
    """Positions (K, 2) and controls (K, 2) at ``times`` (K,) of a piecewise-constant
    control (``u[i]`` on ``[bounds[i], bounds[i+1]]``), integrated exactly."""
    grid = np.union1d(times, bounds)
    length = np.diff(grid)
    mid = 0.5 * (grid[1:] + grid[:-1])
    piece = np.clip(np.searchsorted(bounds, mid) - 1, 0, len(u) - 1)
    dy = (length * _arc_factor(omega, length))[:, None] * _rotate(u[piece], omega * mid)
    y = start + np.concatenate([np.zeros((1, 2)), np.cumsum(dy, axis=0)])
    at = np.searchsorted(grid, times)
    controls = u[np.clip(np.searchsorted(bounds, times, side="right") - 1, 0, len(u) - 1)]
    return _rotate(y[at], -omega * times), controls


def _box_endpoint(phi: float, t: float, start, omega: float, umax) -> NDArray[np.float64]:
    """Rotating-frame endpoint ``y(t)`` of the box extremal with normal angle ``phi``."""
    bounds, u = _box_pieces(phi, t, omega, umax)
    pos, _ = _fly_pieces(bounds, u, np.array([0.0, t]), start, omega)
    return _rotate(pos[-1], omega * t)


def _polish_switches(bounds: NDArray[np.float64], u: NDArray[np.float64], start, target,
                     omega: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Move the switching times so that the bang-bang control ends on the target.

    Each component of ``u`` keeps its own sign at ``tau = 0`` and its own switching times
    (a component that never switches gets one at ``t``, free to move in). Gauss-Newton on
    ``y(t) = R(omega t) T`` with ``dy / ds = R(omega s) e_k (u_k before - u_k after)`` is
    well conditioned even where the normal angle is not (``omega t`` below rounding, when
    a switching time ``~ angle / omega`` cannot be represented through the angle).
    Returns the new ``bounds`` (P' + 1,) and ``u`` (P', 2).
    """
    t = float(bounds[-1])
    goal = _rotate(target, omega * t) - start
    umax = np.abs(u[0])
    sign0 = np.sign(u[0])
    switches = []
    for k in range(2):
        flips = bounds[1:-1][u[1:, k] != u[:-1, k]]
        switches.append(flips if len(flips) else np.array([t]))

    def pieces(sw):
        grid = np.unique(np.concatenate([[0.0, t], *sw]))
        mid = 0.5 * (grid[1:] + grid[:-1])
        parity = [np.searchsorted(np.sort(sw[k]), mid) % 2 for k in range(2)]
        return grid, np.stack([sign0[k] * umax[k] * (1 - 2 * parity[k]) for k in range(2)],
                              axis=-1)

    for _ in range(8):
        grid, v = pieces(switches)
        length = np.diff(grid)
        mid = 0.5 * (grid[1:] + grid[:-1])
        residual = np.sum((length * _arc_factor(omega, length))[:, None]
                          * _rotate(v, omega * mid), axis=0) - goal
        if np.hypot(*residual) <= 1e-14 * (np.hypot(*goal) + 1.0):
            break
        columns = []
        for k in range(2):
            order = np.argsort(np.argsort(switches[k]))  # index of each switch in time
            jump = np.zeros((len(switches[k]), 2))
            jump[:, k] = 2 * sign0[k] * umax[k] * (1 - 2 * (order % 2))
            columns.append(_rotate(jump, omega * switches[k]))
        jac = np.concatenate(columns).T  # (2, S)
        step = np.linalg.lstsq(jac, -residual, rcond=None)[0]
        n0 = len(switches[0])
        switches = [np.clip(switches[0] + step[:n0], 0.0, t),
                    np.clip(switches[1] + step[n0:], 0.0, t)]
    return pieces(switches)


# --- validation -------------------------------------------------------------------------
def _point(value: ArrayLike, name: str) -> NDArray[np.float64]:
    p = as_points(value, name)
    if p.shape != (2,):
        raise WindgraphError(f"{name} must have shape (2,), got {p.shape}")
    return p


def _omega(omega: float) -> float:
    if not np.isfinite(omega):
        raise WindgraphError(f"omega must be a finite number, got {omega!r}")
    return float(omega)


def _box_or_disk(control: ControlSet) -> None:
    if not isinstance(control, BoxControl | DiskControl):
        raise TypeError(
            f"control must be a BoxControl or a DiskControl, got {type(control).__name__}"
        )


def _inner_radius(control: ControlSet) -> float:
    """Radius of the largest disk centred at 0 inside the control set."""
    if isinstance(control, BoxControl):
        return float(min(control.umax))
    return float(control.max_speed)


# --- time-optimal, rotating wind ---------------------------------------------------------
def _first_root(gap: Callable[[float], float], t_hi: float, lipschitz: float,
                gap_tol: float) -> float:
    """First ``t`` in ``[0, t_hi]`` with ``gap(t) <= 0``, for a ``lipschitz``-Lipschitz gap.

    Steps of ``gap / lipschitz`` cannot pass a root; a secant step overshooting by 25 %
    brackets it for Brent's method. Returns ``inf`` if there is no root up to ``t_hi``.
    """
    t, g = 0.0, gap(0.0)
    xtol = 1e-14 * max(1.0, t_hi)
    for _ in range(100_000):
        if g <= gap_tol:
            return t
        t_safe = min(t + g / lipschitz, t_hi)
        g_safe = gap(t_safe)
        if g_safe <= 0.0:
            return brentq(gap, t, t_safe, xtol=xtol, rtol=4 * np.finfo(float).eps)
        slope = (g - g_safe) / (t_safe - t)
        if slope > 0.0:
            t_try = min(t_safe + 1.25 * g_safe / slope, t_hi)
            if t_try > t_safe and gap(t_try) <= 0.0:
                return brentq(gap, t_safe, t_try, xtol=xtol, rtol=4 * np.finfo(float).eps)
        if t_safe >= t_hi:
            return float("inf")
        t, g = t_safe, g_safe
    return float("inf")  # pragma: no cover - a gap that creeps to zero forever


def _box_gap(t: float, start, target, omega: float, umax) -> tuple[float, float]:
    """``max_phi [n . (y_T(t) - I) - h_t(n)]`` and its maximising angle, for the box."""
    d = _rotate(target, omega * t) - start
    phis = np.linspace(-np.pi, np.pi, _ANGLE_GRID, endpoint=False)
    values = np.cos(phis) * d[0] + np.sin(phis) * d[1] - rotated_box_support(phis, t, omega, umax)
    step = 2 * np.pi / _ANGLE_GRID
    # refine the best local maximum of the grid, and the next ones if they are close
    # (within the grid's error, ~step^2 |d|): their basins may hold the true maximum
    is_peak = (values >= np.roll(values, 1)) & (values >= np.roll(values, -1))
    peaks = np.flatnonzero(is_peak)
    peaks = peaks[np.argsort(values[peaks])[::-1][:3]]
    close = values[peaks] >= values[peaks[0]] - step**2 * (np.hypot(*d) + 1.0)
    peaks = peaks[close]

    d0, d1, a, b = float(d[0]), float(d[1]), float(umax[0]), float(umax[1])

    def value(phi: float) -> float:
        return math.cos(phi) * d0 + math.sin(phi) * d1 - _box_support_scalar(phi, t, omega, a, b)

    def refine(center: float, half: float) -> tuple[float, float]:
        # search the offset from `center`: bounded Brent's tolerance has a term
        # sqrt(eps) |x|, which would limit the angle to ~5e-8 rad if x were the angle
        res = minimize_scalar(lambda x: -value(center + x), bounds=(-half, half),
                              method="bounded", options={"xatol": 1e-14})
        return -float(res.fun), center + float(res.x)

    best_value, best_phi = -np.inf, 0.0
    for k in peaks:
        found, phi = refine(float(phis[k]), step)
        if abs(omega) * t < 1e-3:
            # near omega = 0 the maximum sits in a kink of h_t smoothed over omega t:
            # a second, narrow pass resolves it (the gap is linear in the angle there)
            found, phi = max((found, phi), refine(phi, max(1e3 * abs(omega) * t, 1e-9)))
        if found < values[k]:
            found, phi = float(values[k]), float(phis[k])
        if found > best_value:
            best_value, best_phi = found, phi
    return best_value, best_phi


def _polish_normal(phi: float, t: float, start, target, omega: float, umax) -> float:
    """Move ``phi`` so that the box extremal ends exactly on the target.

    The endpoint of the extremal with normal angle ``phi`` runs counter-clockwise along
    the reachable set's boundary as ``phi`` grows; the target is where its tangential
    offset changes sign.
    """
    y_target = _rotate(target, omega * t)

    def offset(a: float) -> float:
        tangent = np.array([-np.sin(a), np.cos(a)])
        return float(tangent @ (_box_endpoint(a, t, start, omega, umax) - y_target))

    f0 = offset(phi)
    if f0 == 0.0:
        return phi
    width = 1e-9
    while width < np.pi / 2:
        lo, hi = phi - width, phi + width
        f_lo, f_hi = offset(lo), offset(hi)
        if f_lo <= 0.0 <= f0:
            return brentq(offset, lo, phi, xtol=1e-16, rtol=4 * np.finfo(float).eps)
        if f0 <= 0.0 <= f_hi:
            return brentq(offset, phi, hi, xtol=1e-16, rtol=4 * np.finfo(float).eps)
        width *= 8
    return phi  # pragma: no cover - the target is on the boundary, so a bracket exists


def _least_time(start: NDArray[np.float64], target: NDArray[np.float64], omega: float,
                control: ControlSet) -> float:
    """The first root of the gap (time units): the least time, without the trajectory."""
    if not np.any(target != start):
        return 0.0
    if isinstance(control, BoxControl):
        umax = np.asarray(control.umax, dtype=float)
        if omega == 0.0:
            return float(np.max(np.abs(target - start) / umax))

        def gap(t: float) -> float:
            return _box_gap(t, start, target, omega, umax)[0]
    else:
        speed = float(control.max_speed)

        def gap(t: float) -> float:
            return float(np.hypot(*(_rotate(target, omega * t) - start))) - speed * t

    scale = float(np.hypot(*target)) + float(np.hypot(*start))
    lipschitz = abs(omega) * float(np.hypot(*target)) + control.max_speed
    t_hi = scale / _inner_radius(control) + 1.0  # a disk of radius rho t is reachable
    return _first_root(gap, t_hi, lipschitz, gap_tol=1e-13 * scale)


def time_optimal_rotating(
    start: ArrayLike,
    target: ArrayLike,
    omega: float,
    control: ControlSet,
    *,
    samples: int = DEFAULT_SAMPLES,
) -> OptimalPath:
    """Least time from ``start`` to ``target`` in the wind ``w = omega (x2, -x1)``, no barrier.

    Parameters
    ----------
    start, target : array_like, shape (2,)
        ``I`` and ``T`` (length units).
    omega : float
        Rotation rate (radians per time unit); clockwise for ``omega > 0``; 0 is no wind.
    control : BoxControl or DiskControl
    samples : int
        Number ``K`` of trajectory samples (uniform in time, plus the box's switching
        times, at which a control component flips).

    Returns
    -------
    OptimalPath
        ``cost`` is the least time; the trajectory is the extremal one (bang-bang for the
        box), integrated exactly, and ends on the target (to about 1e-9 of the distance).

    Notes
    -----
    Cost: about 30 evaluations of the gap, each a 720-angle grid and three bounded Brent
    searches; a few tens of milliseconds. See the module docstring for the method.
    """
    start = _point(start, "start")
    target = _point(target, "target")
    omega = _omega(omega)
    _box_or_disk(control)
    if samples < 2:
        raise WindgraphError(f"samples must be >= 2, got {samples!r}")
    if not np.any(target != start):
        return OptimalPath(0.0, np.zeros(1), start[None, :].copy(), np.zeros((1, 2)),
                           "closed form: start is the target")
    if isinstance(control, BoxControl) and omega == 0.0:
        umax = np.asarray(control.umax, dtype=float)
        return _straight(start, target, float(np.max(np.abs(target - start) / umax)),
                         samples, "closed form: box gauge distance (no wind)")
    t_star = _least_time(start, target, omega, control)
    if not np.isfinite(t_star):  # pragma: no cover - impossible for a set containing 0
        return _unreachable(start, "closed form: no root of the gap")
    times = np.linspace(0.0, t_star, samples)
    if isinstance(control, BoxControl):
        umax = np.asarray(control.umax, dtype=float)
        _, phi = _box_gap(t_star, start, target, omega, umax)
        phi = _polish_normal(phi, t_star, start, target, omega, umax)
        bounds, u = _box_pieces(phi, t_star, omega, umax)
        bounds, u = _polish_switches(bounds, u, start, target, omega)
        times = np.union1d(times, bounds)
        positions, controls = _fly_pieces(bounds, u, times, start, omega)
        method = "closed form: rotating-frame support function (box, bang-bang)"
    else:
        speed = float(control.max_speed)
        d = _rotate(target, omega * t_star) - start
        n = d / np.hypot(*d)
        positions = _rotate(start + speed * times[:, None] * n, -omega * times)
        controls = speed * _rotate(n, -omega * times)
        method = "closed form: rotating-frame support function (disk)"
    return OptimalPath(float(t_star), times, positions, controls, method)


def _straight(start, target, duration: float, samples: int, method: str,
              cost: float | None = None) -> OptimalPath:
    times = np.linspace(0.0, duration, samples)
    frac = times / duration if duration > 0 else np.zeros(samples)
    positions = start + frac[:, None] * (target - start)
    u = (target - start) / duration if duration > 0 else np.zeros(2)
    controls = np.broadcast_to(u, (samples, 2)).copy()
    return OptimalPath(float(duration if cost is None else cost), times, positions, controls,
                       method)


def _unreachable(start, method: str) -> OptimalPath:
    return OptimalPath(float("inf"), np.zeros(1), start[None, :].copy(), np.full((1, 2), np.nan),
                       method, feasible=False)


# --- fuel-optimal, rotating wind ----------------------------------------------------------
def fuel_optimal_rotating(
    start: ArrayLike,
    target: ArrayLike,
    omega: float,
    control: ControlSet,
    *,
    window: tuple[float, float] = (0.0, 1.0),
    extra_laps: int = 0,
    samples: int = DEFAULT_SAMPLES,
) -> OptimalPath:
    """Least fuel ``int ||u|| dt``, free final time, in the wind ``w = omega (x2, -x1)``.

    The UAV thrusts only radially while the wind carries it round (clockwise for
    ``omega > 0``) to the target's bearing: the fuel is exactly ``| |T| - |I| |``, the
    lower bound (see the module docstring). The radius changes at a constant rate during
    ``window`` (fractions of the flight) and is held at ``|I|`` before and ``|T|`` after,
    which is how :func:`optimal_path` dodges barriers at no extra fuel.

    Parameters
    ----------
    start, target : array_like, shape (2,)
        ``I`` and ``T`` (length units).
    omega : float
        Rotation rate (radians per time unit). For ``omega = 0`` the least fuel is
        ``|T - I|`` (the straight line, flown as fast as admissible).
    control : BoxControl or DiskControl
    window : (float, float)
        ``0 <= a < b <= 1``: the radius changes during ``[a t_f, b t_f]``.
    extra_laps : int
        Full turns added to the least angle (each adds ``2 pi / |omega|`` to the time).
    samples : int
        Number of uniform time samples (the window's ends are added).

    Returns
    -------
    OptimalPath
        ``cost = | |T| - |I| |`` (length units). The angle swept is the least one in
        ``[0, 2 pi)`` that leaves time to change the radius at the largest radial speed
        the control set allows in every direction (more turns if needed).
    """
    start = _point(start, "start")
    target = _point(target, "target")
    omega = _omega(omega)
    _box_or_disk(control)
    a, b = (float(v) for v in window)
    if not 0.0 <= a < b <= 1.0:
        raise WindgraphError(f"window must satisfy 0 <= a < b <= 1, got {window!r}")
    if extra_laps < 0:
        raise WindgraphError(f"extra_laps must be >= 0, got {extra_laps!r}")
    if samples < 2:
        raise WindgraphError(f"samples must be >= 2, got {samples!r}")
    if omega == 0.0:
        seg = solve_segments((target - start)[None, :], np.zeros((1, 2)), control, TimeCost())
        duration = float(seg.duration[0]) if np.any(target != start) else 0.0
        return _straight(start, target, duration, samples,
                         "closed form: straight line (no wind)",
                         cost=float(np.hypot(*(target - start))))
    r0, r1 = float(np.hypot(*start)), float(np.hypot(*target))
    dr = r1 - r0
    rate = _inner_radius(control)
    t_radial = abs(dr) / (rate * (b - a))  # least time the window must last
    turn = abs(omega)
    th0 = float(np.arctan2(start[1], start[0]))
    th1 = float(np.arctan2(target[1], target[0]))
    if r0 == 0.0 or r1 == 0.0:
        angle = turn * t_radial  # the bearing at the origin is free
        if r0 == 0.0:
            th0 = th1 + np.sign(omega) * angle
    else:
        angle = float(np.mod(np.sign(omega) * (th0 - th1), 2 * np.pi))
        if angle > 2 * np.pi - 1e-12:
            angle = 0.0
        laps = max(0, int(np.ceil((turn * t_radial - angle) / (2 * np.pi) - 1e-12)))
        angle += 2 * np.pi * laps
    angle += 2 * np.pi * extra_laps
    t_f = angle / turn
    if t_f == 0.0:
        return OptimalPath(0.0, np.zeros(1), start[None, :].copy(), np.zeros((1, 2)),
                           "closed form: start is the target")
    t_a, t_b = a * t_f, b * t_f
    times = np.union1d(np.linspace(0.0, t_f, samples), [t_a, t_b])
    radius = r0 + dr * np.clip((times - t_a) / (t_b - t_a), 0.0, 1.0)
    bearing = th0 - omega * times
    positions = radius[:, None] * _unit(bearing)
    positions[-1] = target
    radial_speed = np.where((times >= t_a) & (times < t_b), dr / (t_b - t_a), 0.0)
    radial_speed[-1] = radial_speed[-2]
    controls = radial_speed[:, None] * _unit(bearing)
    where = "" if (a, b) == (0.0, 1.0) else f", radius changing over [{a:.3g}, {b:.3g}] of t_f"
    return OptimalPath(abs(dr), times, positions, controls, f"closed form: radial thrust{where}")


def _clearance(problem: Problem, points: NDArray[np.float64]) -> NDArray[np.float64]:
    """A lower bound of each point's distance to the nearest barrier (<= 0 inside), (...)."""
    flat = points.reshape(-1, 2)
    out = np.full(len(flat), np.inf)
    for barrier in problem.barriers:
        if isinstance(barrier, HalfPlanes):
            norms = np.hypot(barrier.a[:, 0], barrier.a[:, 1])
            signed = np.min((flat @ barrier.a.T - barrier.b) / norms, axis=-1)
            # inside: the depth; outside: min_k of the signed margins, at most the distance
            out = np.minimum(out, -signed)
        elif isinstance(barrier, Circle):
            out = np.minimum(out, np.hypot(*(flat - np.asarray(barrier.center)).T)
                             - barrier.radius)
        else:
            poly = barrier.as_polygon(problem.grid.bounds)
            d = shapely.distance(poly.boundary, shapely.points(flat))
            out = np.minimum(out, np.where(barrier.contains(flat), -d, d))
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
                       f"radial thrust, radius profile by dynamic programming round the "
                       f"barriers ({steps} steps, {len(radii)} radii, {margin:.3g} clear, "
                       f"turning {angle:.4g} rad)")


# --- uniform wind ---------------------------------------------------------------------------
def straight_line_optimal(
    start: ArrayLike,
    target: ArrayLike,
    wind: ArrayLike,
    control: ControlSet,
    cost: RunningCost,
    *,
    samples: int = DEFAULT_SAMPLES,
) -> OptimalPath:
    """Least time or fuel in a uniform wind: the straight line with eq. 10's constant control.

    For a uniform wind and a convex control set the straight line is optimal: the average
    of an admissible control is admissible, and ``int ||u|| dt >= ||int u dt||``, so the
    constant control that flies the segment (eq. 10, solved exactly by
    :func:`~windgraph.model.edge_costs.solve_segments`) is optimal for either objective.

    Parameters
    ----------
    start, target : array_like, shape (2,)
    wind : array_like, shape (2,)
        The uniform wind velocity (length per time unit).
    control : ControlSet
    cost : TimeCost or FuelCost
    samples : int

    Returns
    -------
    OptimalPath
        ``cost = inf`` (and ``feasible = False``) if the wind is too strong to fly the
        segment: no control can then reach the target at all.
    """
    start = _point(start, "start")
    target = _point(target, "target")
    w = _point(wind, "wind")
    if not isinstance(cost, TimeCost | FuelCost):
        raise TypeError(f"cost must be a TimeCost or a FuelCost, got {type(cost).__name__}")
    d = target - start
    if not np.any(d):
        return OptimalPath(0.0, np.zeros(1), start[None, :].copy(), np.zeros((1, 2)),
                           "closed form: start is the target")
    seg = solve_segments(d[None, :], w[None, :], control, cost)
    if not seg.feasible[0]:
        return _unreachable(start, "closed form: straight line infeasible (wind too strong)")
    path = _straight(start, target, float(seg.duration[0]), samples,
                     "closed form: straight line (eq. 10, uniform wind)", cost=float(seg.cost[0]))
    return replace(path, controls=np.broadcast_to(seg.control[0], path.controls.shape).copy())


# --- feasibility ------------------------------------------------------------------------------
def _depth(barrier: Barrier, points: NDArray[np.float64], bounds) -> NDArray[np.float64]:
    """How far each point (M, 2) is inside the barrier (length units; <= 0 outside)."""
    if isinstance(barrier, HalfPlanes):
        norms = np.hypot(barrier.a[:, 0], barrier.a[:, 1])
        return np.min((points @ barrier.a.T - barrier.b) / norms, axis=-1)
    if isinstance(barrier, Circle):
        return barrier.radius - np.hypot(*(points - np.asarray(barrier.center)).T)
    inside = barrier.contains(points)
    out = np.zeros(len(points))
    if np.any(inside):
        boundary = barrier.as_polygon(bounds).boundary
        out[inside] = shapely.distance(boundary, shapely.points(points[inside]))
    return out


def path_violation(
    positions: ArrayLike, bounds: ArrayLike, barriers: tuple[Barrier, ...] = ()
) -> float:
    """Largest excursion of a sampled path out of the domain or into a barrier.

    Parameters
    ----------
    positions : array_like, shape (K, 2)
        The path's samples; the polyline through them is what is tested.
    bounds : array_like, shape (2, 2)
        The domain ``[[x1_min, x1_max], [x2_min, x2_max]]``.
    barriers : tuple of barriers

    Returns
    -------
    float
        Length units, ``>= 0``: the larger of the distance outside the domain and the
        depth inside a barrier (on a segment that meets a barrier, the depth of 33 points
        along it), 0 for a path that stays clear.
    """
    p = np.asarray(positions, dtype=float)
    b = np.asarray(bounds, dtype=float)
    worst = float(np.max(np.maximum(b[:, 0] - p, p - b[:, 1]), initial=0.0))
    if len(p) >= 2 and barriers:
        hits = any_segment_hits(barriers, p[:-1], p[1:])
        lam = np.linspace(0.0, 1.0, 33)[:, None, None]
        dense = ((1 - lam) * p[:-1][hits] + lam * p[1:][hits]).reshape(-1, 2)
        points = np.concatenate([p, dense])
        for barrier in barriers:
            worst = max(worst, float(np.max(_depth(barrier, points, b), initial=0.0)))
    return max(worst, 0.0)


def _extent(bounds) -> float:
    b = np.asarray(bounds, dtype=float)
    return float(np.max(b[:, 1] - b[:, 0]))


# --- the numerical optimum -----------------------------------------------------------------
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

    def describe(self) -> str:
        return f"direct transcription, exact flow (M={self.m} piecewise-constant controls, SLSQP"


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

    def unpack(self, z):
        n, ls = self.n, self.length
        x = np.concatenate([self.start[None], z[: 2 * (n - 2)].reshape(-1, 2) * ls,
                            self.target[None]])
        u = z[2 * (n - 2): -1].reshape(-1, 2) * self.speed
        return x, u, z[-1] * self.time

    def _wind(self, x):
        motion = self.wind.rigid_motion()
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

    def describe(self) -> str:
        return f"direct collocation (N={self.n} trapezoidal, SLSQP"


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
    start = _point(start, "start")
    target = _point(target, "target")
    path = as_points(guess, "guess")
    if path.ndim != 2 or len(path) < 2:
        raise WindgraphError(f"guess must have shape (K, 2) with K >= 2, got {path.shape}")
    if nodes < 3:
        raise WindgraphError(f"nodes must be >= 3, got {nodes!r}")
    if not (np.isfinite(final_time) and final_time > 0):
        raise WindgraphError(f"final_time must be a finite number > 0, got {final_time!r}")
    n = nodes
    objective: Objective = "time" if isinstance(problem.cost, TimeCost) else "fuel"
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    control = problem.control
    vmax = control.max_speed
    wind = problem.wind
    scales = (extent / 2, vmax, final_time)
    tr: _ExactFlow | _Trapezoidal
    motion = wind.rigid_motion()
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
    axis_limits = control.axis_limits()
    if axis_limits is not None:
        umax = axis_limits / vmax
        lo[cols], hi[cols] = -umax, umax
    if isinstance(tr, _Trapezoidal):
        inner = np.arange(2 * (n - 2))
        lo[inner] = np.tile(bounds[:, 0], n - 2) / tr.length
        hi[inner] = np.tile(bounds[:, 1], n - 2) / tr.length
    z0 = np.clip(z0, lo, hi)

    ground = float(np.max(np.hypot(*wind(x0).T))) + vmax
    margin = COLLOCATION_MARGIN * extent + 2.0 * tr.sag(5.0 * final_time, ground)
    fractions = tr.fractions if isinstance(tr, _ExactFlow) else np.linspace(0, 1, n)[1:-1]
    seed_points = np.concatenate([start[None], at(fractions), target[None]])
    rows = _linear_rows(problem, seed_points, margin, with_domain=isinstance(tr, _ExactFlow))
    circles = []
    for barrier in problem.barriers:
        if isinstance(barrier, Circle):
            step = float(np.max(np.hypot(*np.diff(seed_points, axis=0).T)))
            circles.append((np.asarray(barrier.center, dtype=float),
                            barrier.radius + margin + 2 * step**2 / (8 * barrier.radius)))
    disk = control.radial_limit() is not None  # |u| <= vmax, scaled: |z[cols]| <= 1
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
            return OptimalPath(cost, times, positions, controls, tr.describe() + ")")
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


# --- homotopy classes --------------------------------------------------------------------------
def _detours(path: NDArray[np.float64], problem: Problem) -> list[NDArray[np.float64]]:
    """Seeds of the homotopy classes: ``path`` led round each barrier it crosses, both ways.

    Each crossed barrier, grown by :data:`DETOUR_RTOL` of the domain's extent, is walked
    round along its boundary from where the path enters it to where it last leaves it,
    once each way. Walks that leave the domain are dropped (unless every one does);
    a path that crosses nothing is its own seed.
    """
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    seeds = [path]
    for barrier in problem.barriers:
        grown = barrier.as_polygon(bounds).buffer(DETOUR_RTOL * extent, quad_segs=8)
        ring = grown.exterior
        new: list[NDArray[np.float64]] = []
        for p in seeds:
            inside = shapely.contains_xy(grown, p[:, 0], p[:, 1])
            hits = barrier.segment_hits(p[:-1], p[1:])
            if not hits.any():
                new.append(p)
                continue
            i_in = int(np.flatnonzero(hits)[0])
            while i_in > 0 and inside[i_in]:
                i_in -= 1
            i_out = int(np.flatnonzero(hits)[-1]) + 1
            while i_out < len(p) - 1 and inside[i_out]:
                i_out += 1
            s_in = ring.project(shapely.Point(p[i_in]))
            s_out = ring.project(shapely.Point(p[i_out]))
            walks = []
            for direction in (1.0, -1.0):
                span = np.mod(direction * (s_out - s_in), ring.length)
                dist = np.mod(s_in + direction * np.linspace(0.0, span, 64), ring.length)
                walks.append(shapely.get_coordinates(shapely.line_interpolate_point(ring, dist)))
            inside_domain = [w for w in walks if path_violation(w, bounds) == 0.0]
            for walk in inside_domain or walks:
                new.append(np.concatenate([p[: i_in + 1], walk, p[i_out:]]))
        seeds = new
    return seeds


def _homotopy_label(positions: NDArray[np.float64], problem: Problem) -> str:
    """Which side of each nearby barrier the path passes, seen along the flight."""
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    line = shapely.LineString(positions)
    words = []
    for index, barrier in enumerate(problem.barriers):
        poly = barrier.as_polygon(bounds).intersection(shapely.box(*bounds[:, 0], *bounds[:, 1]))
        if poly.is_empty or line.distance(poly) > 2 * DETOUR_RTOL * extent:
            continue
        rep = np.asarray(poly.representative_point().coords[0])
        k = int(np.argmin(np.hypot(*(positions - rep).T)))
        k = min(k, len(positions) - 2)
        tangent = positions[k + 1] - positions[k]
        offset = rep - positions[k]
        side = "right" if tangent[0] * offset[1] - tangent[1] * offset[0] > 0 else "left"
        words.append(f"{side} of barrier {index}")
    return ", ".join(words) or "clear of every barrier"


def _uniform_in_time(times: NDArray[np.float64], positions: NDArray[np.float64],
                     samples: int) -> NDArray[np.float64]:
    """Positions (samples, 2) at uniform times of a sampled path."""
    t = np.linspace(0.0, float(times[-1]), samples)
    return np.stack([np.interp(t, times, positions[:, k]) for k in range(2)], axis=-1)


def _eq10_timed(path: NDArray[np.float64], problem: Problem, samples: int):
    """A polyline timed by eq. 10 on each segment: (samples, 2) uniform in time, duration."""
    keep = np.concatenate([[True], np.any(np.diff(path, axis=0) != 0, axis=1)])
    p = path[keep]
    d = np.diff(p, axis=0)
    mid = 0.5 * (p[1:] + p[:-1])
    dt = solve_segments(d, problem.wind(mid), problem.control, problem.cost, mid).duration
    if not np.all(np.isfinite(dt)):
        dt = np.hypot(d[:, 0], d[:, 1]) / problem.control.max_speed
    t = np.concatenate([[0.0], np.cumsum(dt)])
    x = _uniform_in_time(t, p, samples)
    return np.clip(x, problem.grid.bounds[:, 0], problem.grid.bounds[:, 1]), float(t[-1])


# --- closed-form legs and via points -------------------------------------------------------
def _has_legs(problem: Problem) -> bool:
    """Whether the least cost between two free points has a closed form for ``problem``."""
    return isinstance(problem.wind, UniformWind) or (
        isinstance(problem.wind, RotationWind) and isinstance(problem.cost, TimeCost))


def _leg_cost(problem: Problem, start, target) -> float:
    """Least cost between two points ignoring barriers and domain (closed form)."""
    if isinstance(problem.wind, RotationWind):
        return _least_time(start, target, problem.wind.omega, problem.control)
    if not np.any(target != start):
        return 0.0
    wind = cast(UniformWind, problem.wind)  # the other kind _has_legs admits
    seg = solve_segments((target - start)[None, :], np.asarray(wind.velocity)[None, :],
                         problem.control, problem.cost)
    return float(seg.cost[0])


def _leg(problem: Problem, start, target, samples: int) -> OptimalPath:
    if isinstance(problem.wind, RotationWind):
        return time_optimal_rotating(start, target, problem.wind.omega, problem.control,
                                     samples=samples)
    wind = cast(UniformWind, problem.wind)  # the other kind _has_legs admits
    return straight_line_optimal(start, target, wind.velocity, problem.control,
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
                    kind = first.method.removeprefix("closed form: ")
                    path = OptimalPath(
                        first.cost + second.cost,
                        np.concatenate([first.times, first.times[-1] + second.times[1:]]),
                        both, np.concatenate([first.controls[:-1], second.controls]),
                        f"closed form via the point ({v[0]:.6g}, {v[1]:.6g}) of barrier "
                        f"{index}: two legs ({kind})")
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
    start = _point(start, "start")
    target = _point(target, "target")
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


# --- the dispatcher -------------------------------------------------------------------------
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
    """
    start = _point(start, "start")
    target = _point(target, "target")
    for name, point in (("start", start), ("target", target)):
        if not problem.grid.contains(point):
            raise OutsideDomainError(
                f"{name} ({point[0]:g}, {point[1]:g}) is outside the domain "
                f"{problem.grid.bounds.tolist()}")
        if problem.blocked(point):
            raise WindgraphError(f"{name} ({point[0]:g}, {point[1]:g}) is inside a barrier")
    if not isinstance(problem.cost, TimeCost | FuelCost):
        raise TypeError(f"problem.cost must be a TimeCost or a FuelCost, got "
                        f"{type(problem.cost).__name__}")
    if nodes < 3:
        raise WindgraphError(f"nodes must be >= 3, got {nodes!r}")
    if numeric not in ("fallback", "always"):
        raise WindgraphError(f"numeric must be one of 'fallback', 'always', got {numeric!r}")
    guess = None if initial_guess is None else as_points(initial_guess, "initial_guess")
    bounds, barriers = problem.grid.bounds, problem.barriers
    tol = FEASIBILITY_RTOL * _extent(bounds)

    def clear(path: OptimalPath) -> bool:
        return bool(np.isfinite(path.cost)) and path_violation(
            path.positions, bounds, barriers) <= tol

    wind = problem.wind
    closed: OptimalPath | None = None
    found: list[OptimalPath] = []  # paths that stay clear
    if isinstance(wind, RotationWind):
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
            found += _radial_profiles(problem, start, target, clear)
    elif isinstance(wind, UniformWind):
        closed = straight_line_optimal(start, target, wind.velocity, problem.control,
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
    seeds: list[tuple[str, NDArray, float]] = []  # (name, uniform-in-time path, duration)
    for path in found:
        name = "via path" if path.method.startswith("closed form via") else "radial profile"
        seeds.append((name, _uniform_in_time(path.times, path.positions, CHECK_SAMPLES),
                      path.final_time))
    if not found:
        line = start + np.linspace(0.0, 1.0, CHECK_SAMPLES)[:, None] * (target - start)
        bases = [("straight line", line)]
        if closed is not None:
            curve = _uniform_in_time(closed.times, closed.positions, CHECK_SAMPLES)
            bases = [("closed-form path", curve), *bases, ("average of the two",
                                                          0.5 * (curve + line))]
        for name, base in bases:
            for seed in _detours(base, problem):
                seeds.append((name, *_eq10_timed(seed, problem, CHECK_SAMPLES)))
    if guess is not None:
        seeds.append(("initial guess", *_eq10_timed(guess, problem, CHECK_SAMPLES)))
    for name, seed, duration in seeds:
        if closed is not None and isinstance(problem.cost, FuelCost):
            duration = max(duration, closed.final_time)
        result = collocate(problem, start, target, seed, duration, nodes=nodes)
        if result is not None:
            label = _homotopy_label(result.positions, problem)
            found.append(replace(result, method=f"{result.method[:-1]}; seed: {name}; "
                                                f"homotopy: {label})"))
    if found:
        return min(found, key=lambda path: path.cost)
    if closed is None:
        return _unreachable(start, "numerical transcription found no path that stays clear")
    return replace(closed, feasible=False,
                   method=f"{closed.method} (crosses a barrier or leaves the domain; no "
                          "numerical path stays clear: a lower bound)")


def _radial_profiles(problem: Problem, start, target,
                     clear: Callable[[OptimalPath], bool]) -> list[OptimalPath]:
    """Radial-thrust flights round the barriers (:func:`_radial_profile`) that stay clear.

    A step of the programme moves at most ``arc``; its points keep 0, then half of that,
    then twice that clear of the barriers (what lies between them is checked), for the
    least angle and for one more turn.
    """
    omega = cast(RotationWind, problem.wind).omega  # the caller's case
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


__all__ = [
    "OptimalPath",
    "collocate",
    "fuel_optimal_rotating",
    "gate_lower_bound",
    "optimal_path",
    "path_violation",
    "rotated_box_support",
    "straight_line_optimal",
    "time_optimal_rotating",
]

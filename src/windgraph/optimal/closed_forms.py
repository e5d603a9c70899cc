"""Closed forms: least time and fuel in the rigid rotation (the rotating frame), and in a
uniform wind (the straight line).

See :mod:`windgraph.optimal` for the method. Every function returns an
:class:`~windgraph.optimal.result.OptimalPath` whose ``found_by`` names the closed form.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from enum import Enum
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize_scalar

from ..errors import WindgraphError
from ..model.controls import ControlSet, axis_limits_of, radial_limit_of
from ..model.costs import FuelCost, RunningCost, TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.wind import WindField, rigid_motion_of
from ..validation import as_point, at_least
from .result import ClosedForm, OptimalPath, _at_start, _straight, _unreachable, closed_form

#: Default number of trajectory samples returned by the closed forms.
DEFAULT_SAMPLES = 401


#: Angles of the grid on which the inner maximum over the unit normal starts.
_ANGLE_GRID = 720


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


class WindFamily(Enum):
    """The winds with closed forms here."""

    #: ``w = omega (x2, -x1)``, ``omega != 0``: :func:`time_optimal_rotating`,
    #: :func:`fuel_optimal_rotating`.
    ROTATION = "rotation about the origin"
    #: ``w = drift`` everywhere (zero included): :func:`straight_line_optimal`.
    UNIFORM = "uniform"


@dataclass(frozen=True)
class ClosedFormWind:
    """A wind with closed forms: its family, rotation rate and drift (see
    :class:`~windgraph.model.wind.RigidMotion`)."""

    family: WindFamily
    omega: float
    drift: NDArray[np.float64]


def closed_form_wind(wind: WindField) -> ClosedFormWind | None:
    """Which closed forms apply to ``wind`` (from its ``rigid_motion()``); ``None``: none."""
    motion = rigid_motion_of(wind)
    if motion is None:
        return None
    if motion.omega == 0.0:
        return ClosedFormWind(WindFamily.UNIFORM, 0.0, motion.drift)
    if not np.any(motion.drift):
        return ClosedFormWind(WindFamily.ROTATION, motion.omega, motion.drift)
    return None  # a rotation plus a drift: no closed form here


def _omega(omega: float) -> float:
    if not np.isfinite(omega):
        raise WindgraphError(f"omega must be a finite number, got {omega!r}")
    return float(omega)


def _box_or_disk(control: ControlSet) -> None:
    """Refuse a control set that is neither a box nor a disk (the closed forms' two cases)."""
    if axis_limits_of(control) is None and radial_limit_of(control) is None:
        raise TypeError(
            f"control must be a box or a disk control set (BoxControl, DiskControl), got "
            f"{type(control).__name__}"
        )


def _inner_radius(control: ControlSet) -> float:
    """Radius of the largest disk centred at 0 inside the control set (a box or a disk)."""
    umax = axis_limits_of(control)
    return float(min(umax)) if umax is not None else float(control.max_speed)


def _first_root(gap: Callable[[float], float], t_hi: float, lipschitz: float,
                gap_tol: float) -> float:
    """First ``t`` in ``[0, t_hi]`` with ``gap(t) <= 0``, for a gap falling at most at the
    rate ``lipschitz``.

    Steps of ``gap / lipschitz`` cannot pass a root: they are what proves a root first. A
    secant step overshooting by 25 % may bracket a root sooner, and Brent's method finds
    *a* root ``r`` of that bracket, not necessarily the first: the gap can cross zero
    several times (in a strong rotation the target enters the reachable set, leaves it as
    it turns away and enters again), and the bracket may hold all three crossings. So
    ``r`` is only an upper bound: the safe steps go on from the bracket's left end and
    return ``r`` once they reach it (to ``1e-14 t_hi``) without a root, or bracket the
    earlier one. Returns ``inf`` if there is no root up to ``t_hi``.
    """
    t, g = 0.0, gap(0.0)
    xtol = 1e-14 * max(1.0, t_hi)
    rtol = 4 * np.finfo(float).eps
    root = float("inf")  # the least root found so far: the first root is at most this
    for _ in range(100_000):
        if g <= gap_tol:
            # within the gap's tolerance: Brent's root if it is the same crossing
            return root if root - t <= 1e-9 * max(1.0, t) else t
        t_safe = t + g / lipschitz
        if t_safe >= root - xtol:  # no root in [t, root - xtol]
            return root
        t_safe = min(t_safe, t_hi)
        g_safe = gap(t_safe)
        if g_safe <= 0.0:  # the root is t_safe itself, to rounding: no root before it
            return brentq(gap, t, t_safe, xtol=xtol, rtol=rtol)
        slope = (g - g_safe) / (t_safe - t)
        if slope > 0.0:
            t_try = min(t_safe + 1.25 * g_safe / slope, t_hi)
            if t_safe < t_try < root and gap(t_try) <= 0.0:
                root = brentq(gap, t_safe, t_try, xtol=xtol, rtol=rtol)
        if t_safe >= t_hi:
            return root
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
    umax = axis_limits_of(control)
    if umax is not None:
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
    Cost: about 40 to 60 evaluations of the gap (most of them proving that no earlier
    root exists), each a 720-angle grid and three bounded Brent searches; a few tens of
    milliseconds. See the module docstring for the method.
    """
    start = as_point(start, "start")
    target = as_point(target, "target")
    omega = _omega(omega)
    _box_or_disk(control)
    at_least(samples, 2, "samples")
    if not np.any(target != start):
        return _at_start(start)
    umax = axis_limits_of(control)
    if umax is not None and omega == 0.0:
        return _straight(start, target, float(np.max(np.abs(target - start) / umax)),
                         samples, closed_form(ClosedForm.BOX_GAUGE))
    t_star = _least_time(start, target, omega, control)
    if not np.isfinite(t_star):  # pragma: no cover - impossible for a set containing 0
        return _unreachable(start, closed_form(ClosedForm.NO_GAP_ROOT))
    if t_star == 0.0:
        # the target is within the gap's tolerance (1e-13 of |I| + |T|) of the start: a
        # trip too short to resolve (a subnormal or tiny length) costs no time
        return _at_start(start)
    times = np.linspace(0.0, t_star, samples)
    if umax is not None:
        _, phi = _box_gap(t_star, start, target, omega, umax)
        phi = _polish_normal(phi, t_star, start, target, omega, umax)
        bounds, u = _box_pieces(phi, t_star, omega, umax)
        bounds, u = _polish_switches(bounds, u, start, target, omega)
        times = np.union1d(times, bounds)
        positions, controls = _fly_pieces(bounds, u, times, start, omega)
        form = ClosedForm.ROTATING_BOX
    else:
        speed = float(control.max_speed)
        d = _rotate(target, omega * t_star) - start
        n = d / np.hypot(*d)
        positions = _rotate(start + speed * times[:, None] * n, -omega * times)
        controls = speed * _rotate(n, -omega * times)
        form = ClosedForm.ROTATING_DISK
    return OptimalPath(float(t_star), times, positions, controls, closed_form(form))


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
    start = as_point(start, "start")
    target = as_point(target, "target")
    omega = _omega(omega)
    _box_or_disk(control)
    a, b = (float(v) for v in window)
    if not 0.0 <= a < b <= 1.0:
        raise WindgraphError(f"window must satisfy 0 <= a < b <= 1, got {window!r}")
    at_least(extra_laps, 0, "extra_laps")
    at_least(samples, 2, "samples")
    if omega == 0.0:
        seg = solve_segments_unchecked((target - start)[None, :], np.zeros((1, 2)), control,
                                       TimeCost())
        duration = float(seg.duration[0]) if np.any(target != start) else 0.0
        return _straight(start, target, duration, samples,
                         closed_form(ClosedForm.STRAIGHT_NO_WIND),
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
        return _at_start(start)
    t_a, t_b = a * t_f, b * t_f
    times = np.union1d(np.linspace(0.0, t_f, samples), [t_a, t_b])
    radius = r0 + dr * np.clip((times - t_a) / (t_b - t_a), 0.0, 1.0)
    bearing = th0 - omega * times
    positions = radius[:, None] * _unit(bearing)
    positions[-1] = target
    radial_speed = np.where((times >= t_a) & (times < t_b), dr / (t_b - t_a), 0.0)
    radial_speed[-1] = radial_speed[-2]
    controls = radial_speed[:, None] * _unit(bearing)
    where = None if (a, b) == (0.0, 1.0) else (a, b)
    return OptimalPath(abs(dr), times, positions, controls,
                       closed_form(ClosedForm.RADIAL_THRUST, where))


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
    start = as_point(start, "start")
    target = as_point(target, "target")
    w = as_point(wind, "wind")
    if not isinstance(cost, TimeCost | FuelCost):
        raise TypeError(f"cost must be a TimeCost or a FuelCost, got {type(cost).__name__}")
    d = target - start
    if not np.any(d):
        return _at_start(start)
    seg = solve_segments_unchecked(d[None, :], w[None, :], control, cost)
    if not seg.feasible[0]:
        return _unreachable(start, closed_form(ClosedForm.STRAIGHT_INFEASIBLE))
    path = _straight(start, target, float(seg.duration[0]), samples,
                     closed_form(ClosedForm.STRAIGHT_UNIFORM), cost=float(seg.cost[0]))
    return replace(path, controls=np.broadcast_to(seg.control[0], path.controls.shape).copy())


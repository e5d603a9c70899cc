"""Control sets ``Omega_u`` (paper eq. 1): the air-relative velocities a UAV can command.

Each control set answers one question, the only one eq. 10 needs: for a displacement
``d`` flown in time ``dt`` against the wind ``w``, the control is ``u = d * tau - w`` with
``tau = 1 / dt``; for which rates ``tau >= 0`` is ``u`` admissible? For a convex control
set the answer is an interval ``[tau_lo, tau_hi]`` (possibly empty), computed in closed
form and vectorised over any number of edges by :meth:`rate_interval`.

A control set also answers what the compiled kernels and the optimiser ask of it (the
:class:`ControlSet` protocol): ``kernel_params()`` (its compiled form, see
:mod:`windgraph._compiled.pack`), ``project(u)`` (the nearest admissible control),
``axis_limits()`` (per-axis bounds, a box) and ``radial_limit()`` (a bound on ``||u||``,
a disk).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .._compiled.pack import ControlCode, KernelParams
from ..errors import WindgraphError
from ..validation import as_floats, freeze_floats


class ControlSet(Protocol):
    """Protocol of a convex, compact control set containing the origin."""

    def rate_interval(
        self, d: NDArray[np.float64], w: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Admissible rates ``tau = 1/dt``: ``{tau >= 0 : d * tau - w in Omega_u}``.

        Parameters
        ----------
        d : ndarray, shape (E, 2)
            Displacements (length units), non-zero.
        w : ndarray, shape (E, 2)
            Wind velocities (length units per time unit).

        Returns
        -------
        tau_lo, tau_hi : ndarray, shape (E,)
            Interval bounds, ``0 <= tau_lo``; the interval is empty where
            ``tau_hi < tau_lo`` (written ``tau_lo = inf, tau_hi = -inf``).
        """
        ...

    def rate_interval_xy(self, d0, d1, w0, w1) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`rate_interval` with the components of ``d`` and ``w`` given apart.

        The four arguments broadcast against each other (scalars allowed). Work that
        depends on one axis only is done on that axis' own shape: the graph builder passes
        a constant ``d`` and, for a separable wind, ``w0`` and ``w1`` as a row and a column.
        """
        ...

    def contains(self, u: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether controls ``u`` (shape (..., 2)) are admissible (tolerance 1e-9)."""
        ...

    def support(self, direction: NDArray[np.float64]) -> NDArray[np.float64]:
        """Support function ``max_{u in Omega_u} u . n`` for directions of shape (..., 2)."""
        ...

    @property
    def max_speed(self) -> float:
        """``max ||u||_2`` over the set."""
        ...

    def to_dict(self) -> dict:
        """A JSON-ready description: the scenario-file ``[control]`` table of this set."""
        ...

    def kernel_params(self) -> KernelParams | None:
        """The compiled form (a :class:`~windgraph._compiled.pack.ControlCode` and
        ``(umax1, umax2, speed)``), or ``None``."""
        ...

    def project(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """The nearest admissible controls to ``u`` (shape (M, 2)), same shape."""
        ...

    def axis_limits(self) -> NDArray[np.float64] | None:
        """``umax`` (2,) if the set is exactly ``{|u_k| <= umax_k}``, else ``None``."""
        ...

    def radial_limit(self) -> float | None:
        """``V`` if the set is exactly ``{||u||_2 <= V}``, else ``None``."""
        ...


def axis_limits_of(control: object) -> NDArray[np.float64] | None:
    """``control.axis_limits()``: ``umax`` (2,) of a box; ``None`` otherwise, also for a
    user set that does not answer it (the protocol's optional fast-path questions)."""
    ask = getattr(control, "axis_limits", None)
    return ask() if callable(ask) else None


def radial_limit_of(control: object) -> float | None:
    """``control.radial_limit()``: ``V`` of a disk; ``None`` otherwise, also for a user
    set that does not answer it."""
    ask = getattr(control, "radial_limit", None)
    return ask() if callable(ask) else None


def _speeds(value, name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """A control bound as floats of ``shape`` in ``[MIN_MAGNITUDE, MAX_MAGNITUDE]``."""
    from ..resources import MAX_MAGNITUDE, MIN_MAGNITUDE

    what = "two numbers" if shape else "a number"
    u = as_floats(value, name, f"{what} > 0")
    if u.shape != shape or not np.all(np.isfinite(u)) or not np.all(u > 0):
        raise WindgraphError(f"{name} must be {what}, finite and > 0, got {value!r}")
    if np.any(u < MIN_MAGNITUDE) or np.any(u > MAX_MAGNITUDE):
        raise WindgraphError(f"{name} must lie in [{MIN_MAGNITUDE:g}, {MAX_MAGNITUDE:g}], "
                             f"got {value!r}")
    return u


def _finish(lo: NDArray[np.float64], hi: NDArray[np.float64]):
    """Clip to ``tau >= 0`` and write empty intervals as ``(inf, -inf)``.

    An interval with a NaN bound (from a non-finite wind) is empty, and so is one whose
    lower bound is ``+inf`` (no finite rate, so no finite duration, flies it).
    """
    lo = np.maximum(lo, 0.0) + 0.0  # + 0.0: never -0.0 (1 / lo is then +inf, not -inf)
    empty = ~(hi >= lo) | ~(hi > 0.0) | (lo == np.inf)
    return np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)


def _box_axis(dk: NDArray[np.float64], wk: NDArray[np.float64], uk: float):
    """Rates ``tau`` with ``|dk tau - wk| <= uk`` on one axis: ``(lo, hi)``, broadcast.

    Exact at the boundaries: ``dk = +-0`` is decided by comparing ``|wk|`` with ``uk``
    (no division, so the sign of the zero cannot matter); elsewhere the two bounds are
    ``(wk -+ uk) / dk``, ordered by the sign of ``dk``. A non-finite ``wk`` gives an
    empty interval ``(inf, -inf)``. The numba twin is
    :func:`windgraph._compiled.kernels._box_axis`.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = np.true_divide(np.subtract(wk, uk), dk)
        b = np.true_divide(np.add(wk, uk), dk)
    lo = np.where(dk > 0.0, a, b)
    hi = np.where(dk > 0.0, b, a)
    on_axis = dk == 0.0
    if np.any(on_axis):
        inside = np.abs(wk) <= uk
        lo = np.where(on_axis, np.where(inside, -np.inf, np.inf), lo)
        hi = np.where(on_axis, np.where(inside, np.inf, -np.inf), hi)
    bad = ~np.isfinite(wk)
    if np.any(bad):
        lo = np.where(bad, np.inf, lo)
        hi = np.where(bad, -np.inf, hi)
    return lo, hi


@dataclass(frozen=True)
class BoxControl:
    """``Omega_u = {u : |u_k| <= umax_k}`` (the paper's Section 4 uses ``umax = (10, 10)``)."""

    umax: tuple[float, float]

    def __post_init__(self) -> None:
        freeze_floats(self, "umax", _speeds(self.umax, "umax", (2,)))

    def rate_interval(self, d, w):
        d = np.asarray(d, dtype=float)
        w = np.asarray(w, dtype=float)
        return self.rate_interval_xy(d[..., 0], d[..., 1], w[..., 0], w[..., 1])

    def rate_interval_xy(self, d0, d1, w0, w1):
        # Per axis |d_k tau - w_k| <= umax_k  <=>  w_k - umax_k <= d_k tau <= w_k + umax_k.
        # d_k = 0 (of either sign) is decided exactly, without dividing: every tau is
        # admissible when |w_k| <= umax_k (the wind exactly at the bound included), none
        # otherwise. A non-finite wind admits no control.
        bounds = []
        for dk, wk, uk in ((d0, w0, float(self.umax[0])), (d1, w1, float(self.umax[1]))):
            bounds.append(_box_axis(np.asarray(dk, dtype=float), np.asarray(wk, dtype=float),
                                    uk))
        (lo0, hi0), (lo1, hi1) = bounds
        return _finish(np.maximum(lo0, lo1), np.minimum(hi0, hi1))

    def contains(self, u):
        u = np.asarray(u, dtype=float)
        umax = np.asarray(self.umax)
        return np.all(np.abs(u) <= umax * (1 + 1e-9), axis=-1)

    def support(self, direction):
        n = np.asarray(direction, dtype=float)
        return np.abs(n) @ np.asarray(self.umax, dtype=float)

    @property
    def max_speed(self) -> float:
        return float(np.hypot(*self.umax))

    def to_dict(self) -> dict:
        return {"kind": "box", "umax": list(self.umax)}

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(ControlCode.BOX, (*np.asarray(self.umax, dtype=float), 0.0))

    def project(self, u):
        umax = np.asarray(self.umax, dtype=float)
        return np.clip(u, -umax, umax)

    def axis_limits(self) -> NDArray[np.float64]:
        return np.asarray(self.umax, dtype=float)

    def radial_limit(self) -> None:
        return None


@dataclass(frozen=True)
class DiskControl:
    """``Omega_u = {u : ||u||_2 <= speed}``: a maximum airspeed in any direction."""

    speed: float

    def __post_init__(self) -> None:
        freeze_floats(self, "speed", _speeds(self.speed, "speed", ()))

    def rate_interval(self, d, w):
        d = np.asarray(d, dtype=float)
        w = np.asarray(w, dtype=float)
        return self.rate_interval_xy(d[..., 0], d[..., 1], w[..., 0], w[..., 1])

    def rate_interval_xy(self, d0, d1, w0, w1):
        # ||d tau - w||^2 <= V^2  <=>  a tau^2 - 2 b tau + c <= 0
        a = d0 * d0 + d1 * d1
        b = (d0 * w0 + d1 * w1) + 0.0  # + 0.0: a -0.0 becomes +0.0 (same roots either way)
        c = (w0 * w0 + w1 * w1) - self.speed**2
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            root = np.sqrt(np.maximum(disc, 0.0))
        ok = disc >= 0.0  # False for a NaN (non-finite wind): no control
        # Stable roots: q = b + sign(b) root; tau = q / a and c / q.
        q = b + np.copysign(root, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = q / a
            r2 = np.where(q != 0.0, c / q, 0.0)
        lo = np.where(ok, np.minimum(r1, r2), np.inf)
        hi = np.where(ok, np.maximum(r1, r2), -np.inf)
        return _finish(lo, hi)

    def contains(self, u):
        u = np.asarray(u, dtype=float)
        return np.hypot(u[..., 0], u[..., 1]) <= self.speed * (1 + 1e-9)

    def support(self, direction):
        n = np.asarray(direction, dtype=float)
        return self.speed * np.hypot(n[..., 0], n[..., 1])

    @property
    def max_speed(self) -> float:
        return float(self.speed)

    def to_dict(self) -> dict:
        return {"kind": "disk", "speed": self.speed}

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(ControlCode.DISK, (0.0, 0.0, float(self.speed)))

    def project(self, u):
        speed = np.hypot(u[:, 0], u[:, 1])
        return u * np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))[:, None]

    def axis_limits(self) -> None:
        return None

    def radial_limit(self) -> float:
        return self.max_speed

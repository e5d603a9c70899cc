"""Control sets ``Omega_u`` (paper eq. 1): the air-relative velocities a UAV can command.

Each control set answers one question, the only one eq. 10 needs: for a displacement
``d`` flown in time ``dt`` against the wind ``w``, the control is ``u = d * tau - w`` with
``tau = 1 / dt``; for which rates ``tau >= 0`` is ``u`` admissible? For a convex control
set the answer is an interval ``[tau_lo, tau_hi]`` (possibly empty), computed in closed
form and vectorised over any number of edges by :meth:`rate_interval`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import WindgraphError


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


def _finish(lo: NDArray[np.float64], hi: NDArray[np.float64]):
    """Clip to ``tau >= 0`` and write empty intervals as ``(inf, -inf)``."""
    lo = np.maximum(lo, 0.0)
    empty = (hi < lo) | (hi <= 0.0)
    return np.where(empty, np.inf, lo), np.where(empty, -np.inf, hi)


@dataclass(frozen=True)
class BoxControl:
    """``Omega_u = {u : |u_k| <= umax_k}`` (the paper's Section 4 uses ``umax = (10, 10)``)."""

    umax: tuple[float, float]

    def __post_init__(self) -> None:
        u = np.asarray(self.umax, dtype=float)
        if u.shape != (2,) or not np.all(np.isfinite(u)) or not np.all(u > 0):
            raise WindgraphError(f"umax must be two finite numbers > 0, got {self.umax!r}")

    def rate_interval(self, d, w):
        # Per axis |d_k tau - w_k| <= umax_k  <=>  tau between (w_k -+ umax_k) / d_k.
        # For d_k = 0 the divisions give -inf/+inf (admissible for every tau), both +inf
        # or both -inf (never admissible); 0/0 (|w_k| = umax_k exactly) is admissible.
        d = np.asarray(d, dtype=float)
        w = np.asarray(w, dtype=float)
        umax = np.asarray(self.umax, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (w - umax) / d
            b = (w + umax) / d
        if not np.all(d):
            a[np.isnan(a)] = -np.inf
            b[np.isnan(b)] = np.inf
        lo = np.minimum(a, b).max(axis=-1)
        hi = np.maximum(a, b).min(axis=-1)
        return _finish(lo, hi)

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


@dataclass(frozen=True)
class DiskControl:
    """``Omega_u = {u : ||u||_2 <= speed}``: a maximum airspeed in any direction."""

    speed: float

    def __post_init__(self) -> None:
        if not np.isfinite(self.speed) or not self.speed > 0:
            raise WindgraphError(f"speed must be a finite number > 0, got {self.speed!r}")

    def rate_interval(self, d, w):
        d = np.asarray(d, dtype=float)
        w = np.asarray(w, dtype=float)
        # ||d tau - w||^2 <= V^2  <=>  a tau^2 - 2 b tau + c <= 0
        a = np.einsum("...k,...k->...", d, d)
        b = np.einsum("...k,...k->...", d, w)
        c = np.einsum("...k,...k->...", w, w) - self.speed**2
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            root = np.sqrt(np.maximum(disc, 0.0))
        # Stable roots: q = b + sign(b) root; tau = q / a and c / q.
        lo = np.full(a.shape, np.inf)
        hi = np.full(a.shape, -np.inf)
        ok = disc >= 0.0
        q = b + np.copysign(root, b)
        with np.errstate(divide="ignore", invalid="ignore"):
            r1 = q / a
            r2 = np.where(q != 0.0, c / q, 0.0)
        lo[ok] = np.minimum(r1, r2)[ok]
        hi[ok] = np.maximum(r1, r2)[ok]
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


def as_array2(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """Check that ``value`` is an array of shape (..., 2) of finite floats."""
    a = np.asarray(value, dtype=float)
    if a.shape[-1:] != (2,):
        raise WindgraphError(f"{name} must have shape (..., 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WindgraphError(f"{name} must be finite")
    return a

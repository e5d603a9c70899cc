"""Continuous separation of piecewise-linear trajectories (closed form, no sampling error).

Between two consecutive breakpoints both UAVs move at constant velocity, so their
relative position is ``r(t) = r0 + dv t`` on ``[0, T]`` and the closest approach is the
minimum of a convex quadratic::

    t* = clip(-(r0 . dv) / |dv|^2, 0, T)        (t* = 0 when dv = 0)
    d_min = |r0 + dv t*|

A trajectory is given by breakpoint ``times`` (K,) and ``positions`` (K, 2); it is
linear between breakpoints, **held at its last position after its last time** (an
arrived UAV holds at its target) and at its first position before its first time.
Two trajectories are compared on the union of their breakpoints, so the minimum is
exact for piecewise-linear motion (a sampled flight is piecewise linear between its
samples).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError


def segment_closest_approach(
    r0: ArrayLike, dv: ArrayLike, duration: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closest approach of two constant-velocity motions over ``[0, duration]``.

    Parameters
    ----------
    r0 : array_like, shape (..., 2)
        Relative position (UAV b minus UAV a) at the start of the segment (length units).
    dv : array_like, shape (..., 2)
        Relative velocity (length per time unit), constant over the segment.
    duration : array_like, shape (...)
        Segment duration ``T >= 0`` (time units); ``inf`` allowed (then ``dv`` should be 0
        or the approach is taken at the unconstrained ``t*``).

    Returns
    -------
    distance : ndarray, shape (...)
        ``min_{0 <= t <= T} |r0 + dv t|``.
    time : ndarray, shape (...)
        The ``t*`` where it is reached (from the segment's start).
    """
    r0 = np.asarray(r0, dtype=float)
    dv = np.asarray(dv, dtype=float)
    T = np.asarray(duration, dtype=float)
    vv = (dv * dv).sum(axis=-1)
    rv = (r0 * dv).sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_free = np.where(vv > 0.0, -rv / np.where(vv > 0.0, vv, 1.0), 0.0)
    t_star = np.clip(t_free, 0.0, T)
    gap = r0 + dv * t_star[..., None]
    return np.hypot(gap[..., 0], gap[..., 1]), t_star


def positions_at(times: NDArray[np.float64], positions: NDArray[np.float64],
                 t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Positions (Q, 2) of a piecewise-linear trajectory at times ``t`` (Q,), held at both ends."""
    return np.column_stack([np.interp(t, times, positions[:, 0]),
                            np.interp(t, times, positions[:, 1])])


def _as_trajectory(times: ArrayLike, positions: ArrayLike, k: int):
    t = np.asarray(times, dtype=float).reshape(-1)
    p = np.asarray(positions, dtype=float).reshape(-1, 2)
    if len(t) != len(p) or len(t) == 0:
        raise WindgraphError(f"trajectory {k}: need as many times as positions (>= 1), "
                             f"got {len(t)} and {len(p)}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise WindgraphError(f"trajectory {k}: times and positions must be finite")
    if np.any(np.diff(t) < 0):
        raise WindgraphError(f"trajectory {k}: times must be non-decreasing")
    return t, p


def pair_closest_approach(
    times_a: NDArray[np.float64], positions_a: NDArray[np.float64],
    times_b: NDArray[np.float64], positions_b: NDArray[np.float64],
) -> tuple[float, float, NDArray[np.float64], NDArray[np.float64]]:
    """Exact closest approach of two piecewise-linear trajectories (held at both ends).

    Returns ``(distance, time, position_a, position_b)`` at the closest approach.
    """
    grid = np.union1d(times_a, times_b)
    pa = positions_at(times_a, positions_a, grid)
    pb = positions_at(times_b, positions_b, grid)
    if len(grid) == 1:
        d = float(np.hypot(*(pb[0] - pa[0])))
        return d, float(grid[0]), pa[0], pb[0]
    dt = np.diff(grid)
    r0 = (pb - pa)[:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        dv = np.where(dt[:, None] > 0, ((pb - pa)[1:] - r0) / dt[:, None], 0.0)
    dist, t_star = segment_closest_approach(r0, dv, dt)
    k = int(np.argmin(dist))
    t = float(grid[k] + t_star[k])
    return (float(dist[k]), t, positions_at(times_a, positions_a, np.array([t]))[0],
            positions_at(times_b, positions_b, np.array([t]))[0])


@dataclass(frozen=True)
class Conflict:
    """Two UAVs closer than the separation: who, when and where (their midpoint)."""

    uavs: tuple[int, int]
    distance: float
    time: float
    position: NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        return {"uavs": list(self.uavs), "distance": self.distance, "time": self.time,
                "position": self.position.tolist()}

    def describe(self, coords: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None
                 = None) -> str:
        """One line; ``coords`` maps the position to the caller's coordinates (K, 2)."""
        if coords is None:
            x, y = (f"{c:.4g}" for c in self.position)
        else:  # lon/lat: 8 digits, about a metre
            x, y = (f"{c:.8g}" for c in np.asarray(coords(self.position[None]))[0])
        return (f"UAVs {self.uavs[0]} and {self.uavs[1]} come within {self.distance:.4g} "
                f"near ({x}, {y}) at t = {self.time:.4g}")


#: Closer than ``(1 - SEPARATION_RTOL) x`` the separation is a conflict: plans leave
#: exactly at the moments where the distance reaches it (a start exactly the separation
#: from another), and a recomputed closest approach rounds either way.
SEPARATION_RTOL = 1e-9


@dataclass(frozen=True)
class SeparationReport:
    """Pairwise closest approaches of a fleet's trajectories.

    Attributes
    ----------
    pair_distance : ndarray, shape (M, M)
        Closest approach of each pair (length units); ``inf`` on the diagonal.
    pair_time : ndarray, shape (M, M)
        When it happens (time units).
    pair_position : ndarray, shape (M, M, 2)
        Midpoint of the two UAVs at that moment (length units).
    """

    pair_distance: NDArray[np.float64]
    pair_time: NDArray[np.float64]
    pair_position: NDArray[np.float64]

    @property
    def per_uav(self) -> NDArray[np.float64]:
        """Smallest distance (M,) from each UAV to any other (``inf`` for a lone UAV)."""
        if len(self.pair_distance) == 0:
            return np.zeros(0)
        return self.pair_distance.min(axis=1)

    @property
    def fleet(self) -> float:
        """Smallest distance between any two UAVs (``inf`` for fewer than two)."""
        return float(self.pair_distance.min()) if self.pair_distance.size else float("inf")

    def keeps(self, separation: float) -> bool:
        """Whether no two UAVs come closer than ``separation`` (to its rounding,
        :data:`SEPARATION_RTOL`)."""
        return self.fleet >= separation * (1.0 - SEPARATION_RTOL)

    def conflicts(self, separation: float) -> tuple[Conflict, ...]:
        """Every pair closer than ``separation`` (beyond its rounding,
        :data:`SEPARATION_RTOL`), closest first."""
        i, j = np.nonzero(np.triu(self.pair_distance < separation * (1.0 - SEPARATION_RTOL), 1))
        order = np.argsort(self.pair_distance[i, j], kind="stable")
        return tuple(Conflict((int(i[k]), int(j[k])), float(self.pair_distance[i[k], j[k]]),
                              float(self.pair_time[i[k], j[k]]), self.pair_position[i[k], j[k]])
                     for k in order)

    def to_dict(self) -> dict[str, Any]:
        return {"min_separation": _finite_or_none(self.fleet),
                "per_uav": [_finite_or_none(x) for x in self.per_uav]}


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def separation_report(
    trajectories: Sequence[tuple[ArrayLike, ArrayLike]],
) -> SeparationReport:
    """Exact pairwise closest approaches of piecewise-linear trajectories.

    Parameters
    ----------
    trajectories : sequence of (times (K_i,), positions (K_i, 2))
        One per UAV; each held at its last position after its last time.

    Notes
    -----
    ``O(M^2 (K_a + K_b))``. For flights sampled at common times use
    :func:`sampled_separation_report`, which is vectorised over the pairs.
    """
    tr = [_as_trajectory(t, p, k) for k, (t, p) in enumerate(trajectories)]
    m = len(tr)
    dist = np.full((m, m), np.inf)
    when = np.zeros((m, m))
    where = np.zeros((m, m, 2))
    for a in range(m):
        for b in range(a + 1, m):
            d, t, pa, pb = pair_closest_approach(*tr[a], *tr[b])
            dist[a, b] = dist[b, a] = d
            when[a, b] = when[b, a] = t
            where[a, b] = where[b, a] = 0.5 * (pa + pb)
    return SeparationReport(dist, when, where)


def sampled_separation_report(
    times: ArrayLike, positions: ArrayLike, *, chunk: int = 2048
) -> SeparationReport:
    """Exact pairwise closest approaches of a fleet sampled at common times.

    Parameters
    ----------
    times : array_like, shape (K,)
        Common sample times, increasing (time units).
    positions : array_like, shape (M, K, 2)
        Every UAV's position at every sample, linear between samples (length units).
    chunk : int
        Samples handled at once (memory ``~ M^2 chunk`` floats).
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    p = np.asarray(positions, dtype=float)
    if p.ndim != 3 or p.shape[1:] != (len(t), 2):
        raise WindgraphError(f"positions must have shape (M, {len(t)}, 2), got {p.shape}")
    m = p.shape[0]
    dist = np.full((m, m), np.inf)
    when = np.zeros((m, m))
    where = np.zeros((m, m, 2))
    if m < 2:
        return SeparationReport(dist, when, where)
    ia, ib = np.triu_indices(m, 1)
    best = np.full(len(ia), np.inf)
    best_t = np.zeros(len(ia))
    best_mid = np.zeros((len(ia), 2))
    if len(t) == 1:
        gap = p[ib, 0] - p[ia, 0]
        best = np.hypot(gap[:, 0], gap[:, 1])
        best_t[:] = t[0]
        best_mid = 0.5 * (p[ia, 0] + p[ib, 0])
    for s in range(0, max(len(t) - 1, 0), chunk):
        e = min(s + chunk, len(t) - 1)
        rel = p[ib, s:e + 1] - p[ia, s:e + 1]  # (P, n+1, 2)
        dt = np.diff(t[s:e + 1])
        r0 = rel[:, :-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            dv = np.where(dt[None, :, None] > 0, (rel[:, 1:] - r0) / dt[None, :, None], 0.0)
        d, ts = segment_closest_approach(r0, dv, np.broadcast_to(dt, r0.shape[:2]))
        k = np.argmin(d, axis=1)
        dk = d[np.arange(len(ia)), k]
        better = dk < best
        if better.any():
            rows = np.flatnonzero(better)
            kk = k[rows]
            tk = ts[rows, kk]
            frac = np.where(dt[kk] > 0, tk / np.where(dt[kk] > 0, dt[kk], 1.0), 0.0)
            a0, a1 = p[ia[rows], s + kk], p[ia[rows], s + kk + 1]
            b0, b1 = p[ib[rows], s + kk], p[ib[rows], s + kk + 1]
            best[rows] = dk[rows]
            best_t[rows] = t[s + kk] + tk
            best_mid[rows] = 0.5 * ((a0 + (a1 - a0) * frac[:, None])
                                    + (b0 + (b1 - b0) * frac[:, None]))
    dist[ia, ib] = dist[ib, ia] = best
    when[ia, ib] = when[ib, ia] = best_t
    where[ia, ib] = where[ib, ia] = best_mid
    return SeparationReport(dist, when, where)


def common_samples(
    trajectories: Sequence[tuple[ArrayLike, ArrayLike]], interval: float | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Sample every trajectory at the same times, each held at its ends.

    Parameters
    ----------
    trajectories : sequence of (times (K_i,), positions (K_i, 2))
    interval : float, optional
        Sample spacing (time units); default: the union of all breakpoints (exact).

    Returns
    -------
    times : ndarray, shape (K,)
    positions : ndarray, shape (M, K, 2)
    """
    tr = [_as_trajectory(t, p, k) for k, (t, p) in enumerate(trajectories)]
    if not tr:
        return np.zeros(0), np.zeros((0, 0, 2))
    end = max(float(t[-1]) for t, _ in tr)
    if interval is None:
        times = np.unique(np.concatenate([t for t, _ in tr]))
    else:
        if not (np.isfinite(interval) and interval > 0):
            raise WindgraphError(f"interval must be a finite number > 0, got {interval!r}")
        n = int(np.ceil(end / interval - 1e-9))
        times = np.minimum(np.arange(n + 1) * interval, end)
        times = np.unique(np.concatenate([[0.0], times, [end]]))
    return times, np.stack([positions_at(t, p, times) for t, p in tr])

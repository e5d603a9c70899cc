"""Space-time search on the roadmap with safe intervals (SIPP) for one UAV.

The UAV moves on the roadmap's graph (grid nodes, r-disc edges weighted by eq. 10).
Other UAVs' trajectories are *reservations*: piecewise-linear segments in space-time,
each UAV held at its target after it arrives. A node is **safe** at time ``t`` when
every reserved UAV is at least the separation away; its safe times form disjoint
*safe intervals*, computed in closed form (a quadratic inequality per reserved
segment). The search state is ``(node, safe interval)`` with its earliest arrival time
(Phillips and Likhachev's SIPP), so waiting is never discretised into the state.

Motions:

* **fly an edge** ``v -> u`` in its eq. 10 optimal duration ``dt*`` (what the flight
  engine's waypoint legs fly, so the plan is what is flown). Eq. 10's control set admits
  every duration in ``[t_min, t_max] = [1 / tau_hi, 1 / tau_lo]``; flying an edge slower
  than ``dt*`` is planned as ``dt*`` plus a hold at its end, which reaches the same node
  at the same time.
* **hold** at a node, only where the wind lets the UAV hover: ``-w(v)`` in ``Omega_u``,
  which is exactly ``t_max = inf`` for every edge out of ``v`` (``tau_lo = 0``). The
  departure delay is such a hold at the start (the flight engine holds it with
  ``u = -w``, so it is no more allowed where the wind forbids hovering).

Every candidate motion is checked against the reserved segments with the closed-form
closest approach of two constant-velocity motions
(:func:`~windgraph.fleet.separation.segment_closest_approach`), so separation holds
between nodes, not only at them. Departure times from a node are SIPP's: at once, or
timed to arrive as a later safe interval of the neighbour opens (plus a few time quanta
in case the edge is still blocked then), or a few quanta later, always within the
node's own safe interval. The heuristic is the roadmap's
cost-to-go ``D[v, target]``, exact for the unconstrained problem and admissible for
holds (they only add), so without reservations the search walks the optimal path.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..model.barriers import any_segment_hits
from ..model.costs import TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from .separation import segment_closest_approach

#: Waits tried at a node before leaving, in units of the search's time quantum.
WAIT_STEPS = np.array([0, 1, 2, 4, 8, 16], dtype=float)
#: Departures tried around the opening of a neighbour's later safe interval (quanta).
OPENING_STEPS = np.array([0, 1, 2, 4, 8], dtype=float)


class Reservations:
    """Space-time segments of UAVs already planned (the obstacles of the next search).

    A trajectory of breakpoints ``times`` (K,), ``positions`` (K, 2) is stored as K - 1
    constant-velocity segments plus a hold at its last position from its last time on.
    """

    def __init__(self, cell_size: float = 10.0) -> None:
        self.cell_size = float(cell_size)
        self._parts: list[tuple[NDArray, ...]] = []
        self._dirty = True
        self.t0 = self.t1 = np.zeros(0)
        self.p0 = self.v = self.lo = self.hi = np.zeros((0, 2))
        self.owner = np.zeros(0, dtype=np.intp)

    def add(self, uav: int, times: NDArray[np.float64], positions: NDArray[np.float64]) -> None:
        """Reserve a trajectory (times (K,), positions (K, 2)), held at its end forever."""
        t = np.asarray(times, dtype=float)
        p = np.asarray(positions, dtype=float)
        dt = np.diff(t)
        keep = dt > 0
        t0 = np.concatenate([t[:-1][keep], t[-1:]])
        t1 = np.concatenate([t[1:][keep], [np.inf]])
        p0 = np.vstack([p[:-1][keep], p[-1:]])
        p1 = np.vstack([p[1:][keep], p[-1:]])
        with np.errstate(divide="ignore", invalid="ignore"):
            v = np.where(np.isfinite(t1 - t0)[:, None], (p1 - p0) / (t1 - t0)[:, None], 0.0)
        self._parts.append((t0, t1, p0, v, np.minimum(p0, p1), np.maximum(p0, p1),
                            np.full(len(t0), uav, dtype=np.intp)))
        self._dirty = True

    def _pack(self) -> None:
        if self._dirty and self._parts:
            cols = list(zip(*self._parts, strict=True))
            self.t0, self.t1, self.p0, self.v, self.lo, self.hi = (
                np.concatenate(c) for c in cols[:6])
            self.owner = np.concatenate(cols[6])
            # a spatial hash: segments sorted by the cell of their box's centre
            centre = 0.5 * (self.lo + self.hi)
            self._half = float((0.5 * (self.hi - self.lo)).max())
            self._cell = max(self.cell_size, 2.0 * self._half, 1e-9)
            cells = np.floor(centre / self._cell).astype(np.int64)
            self._origin = cells.min(axis=0)
            cells -= self._origin
            self._ncol = int(cells[:, 1].max()) + 1
            keys = cells[:, 0] * self._ncol + cells[:, 1]
            self._order = np.argsort(keys, kind="stable")
            self._keys = keys[self._order]
        self._dirty = False

    def __len__(self) -> int:
        self._pack()
        return len(self.t0)

    def near(self, center: NDArray[np.float64], reach: float, t_from: float = 0.0,
             t_to: float = np.inf):
        """Segments whose box comes within ``reach`` of ``center`` during ``[t_from, t_to]``."""
        self._pack()
        if len(self.t0) == 0:
            return np.zeros(0, dtype=np.intp)
        c0, c1 = center
        span = reach + self._half
        k_lo = np.floor((np.asarray(center) - span) / self._cell).astype(np.int64) - self._origin
        k_hi = np.floor((np.asarray(center) + span) / self._cell).astype(np.int64) - self._origin
        k_lo = np.maximum(k_lo, 0)
        k_hi[1] = min(k_hi[1], self._ncol - 1)
        if k_hi[0] < k_lo[0] or k_hi[1] < k_lo[1]:
            return np.zeros(0, dtype=np.intp)
        rows = np.arange(k_lo[0], k_hi[0] + 1)
        first = np.searchsorted(self._keys, rows * self._ncol + k_lo[1], side="left")
        last = np.searchsorted(self._keys, rows * self._ncol + k_hi[1], side="right")
        if not np.any(last > first):
            return np.zeros(0, dtype=np.intp)
        cand = self._order[np.concatenate([np.arange(a, b) for a, b in zip(first, last,
                                                                           strict=True)])]
        ok = ((self.lo[cand, 0] - reach <= c0) & (self.hi[cand, 0] + reach >= c0)
              & (self.lo[cand, 1] - reach <= c1) & (self.hi[cand, 1] + reach >= c1)
              & (self.t1[cand] >= t_from) & (self.t0[cand] <= t_to))
        return cand[ok]

    def unsafe_intervals(self, x: NDArray[np.float64], separation: float,
                         idx: NDArray[np.intp]) -> NDArray[np.float64]:
        """Merged open time intervals (U, 2) when a reserved UAV is nearer than ``separation``."""
        if len(idx) == 0:
            return np.zeros((0, 2))
        t0, t1, p0, v = self.t0[idx], self.t1[idx], self.p0[idx], self.v[idx]
        rel = p0 - x
        a = (v * v).sum(axis=1)
        b = (v * rel).sum(axis=1)
        c = (rel * rel).sum(axis=1) - separation**2
        disc = b * b - a * c
        moving = a > 0
        with np.errstate(divide="ignore", invalid="ignore"):
            root = np.sqrt(np.maximum(disc, 0.0))
            lo = np.where(moving, (-b - root) / np.where(moving, a, 1.0), -np.inf)
            hi = np.where(moving, (-b + root) / np.where(moving, a, 1.0), np.inf)
        hit = np.where(moving, disc > 0, c < 0)
        start = np.maximum(t0 + lo, t0)
        end = np.minimum(t0 + hi, t1)
        hit &= end > start
        if not hit.any():
            return np.zeros((0, 2))
        order = np.argsort(start[hit], kind="stable")
        st_, en = start[hit][order], end[hit][order]
        reach = np.maximum.accumulate(en)
        new = np.ones(len(st_), dtype=bool)
        new[1:] = st_[1:] > reach[:-1]  # a gap before this one: a new merged interval
        group = np.cumsum(new) - 1
        merged_end = np.full(group[-1] + 1, -np.inf)
        np.maximum.at(merged_end, group, en)
        return np.column_stack([st_[new], merged_end])

    def motion_conflicts(self, x0: NDArray[np.float64], vel: NDArray[np.float64],
                         t_dep: NDArray[np.float64], duration: NDArray[np.float64],
                         separation: float, idx: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Whether motions ``x0 + vel_k (t - t_k)``, ``t in [t_k, t_k + duration_k]``, conflict.

        ``x0`` (2,), ``vel`` (P, 2), ``t_dep`` (P,), ``duration`` (P,); returns (P,):
        some reserved segment among ``idx`` comes closer than ``separation`` (closed-form
        closest approach over the time both exist).
        """
        out = np.zeros(len(t_dep), dtype=bool)
        if len(idx) == 0 or len(t_dep) == 0:
            return out
        t0, t1, p0, v = self.t0[idx], self.t1[idx], self.p0[idx], self.v[idx]
        td = t_dep[:, None]  # (P, 1)
        s = np.maximum(td, t0)
        e = np.minimum(td + duration[:, None], t1)
        overlap = e >= s  # (P, S)
        if not overlap.any():
            return out
        k, j = np.nonzero(overlap)
        sk = s[k, j]
        seg_pos = p0[j] + v[j] * (sk - t0[j])[:, None]
        own_pos = x0 + vel[k] * (sk - t_dep[k])[:, None]
        dist, _ = segment_closest_approach(seg_pos - own_pos, v[j] - vel[k], e[k, j] - sk)
        np.logical_or.at(out, k, dist < separation)
        return out


@dataclass(frozen=True)
class SpaceTimePath:
    """A UAV's route through space-time: node k reached at ``arrive[k]``, left at ``depart[k]``.

    Attributes
    ----------
    nodes : ndarray of intp, shape (K,)
    arrive, depart : ndarray, shape (K,)
        Time units from the fleet's t = 0; ``depart[-1] == arrive[-1]`` (it then holds at
        its target for ever).
    expansions : int
        Search states expanded (0 when the unconstrained path was taken as is).
    """

    nodes: NDArray[np.intp]
    arrive: NDArray[np.float64]
    depart: NDArray[np.float64]
    expansions: int


class EdgeTable:
    """The roadmap's out-edges of a node, computed on demand (eq. 10) and cached.

    Works for any roadmap, implicit ones included: nothing but the grid, the problem and
    the target's cost-to-go field is read.
    """

    def __init__(self, problem: Problem, roadmap: Roadmap) -> None:
        self.problem = problem
        self.grid = roadmap.grid
        self.stencil = self.grid.stencil(problem.radius)
        self._cache: dict[int, tuple[NDArray, NDArray, NDArray, NDArray]] = {}
        self._hover: dict[int, bool] = {}

    def out_edges(self, node: int):
        """``(neighbours (E,), durations (E,), costs (E,), velocities (E, 2))`` of ``node``."""
        hit = self._cache.get(node)
        if hit is not None:
            return hit
        grid = self.grid
        k = np.asarray(divmod(node, grid.shape[1]), dtype=np.intp)
        nk = k + self.stencil
        ok = ((nk >= 0) & (nk < np.asarray(grid.shape))).all(axis=1)
        nk = nk[ok]
        x = grid.lower + k * grid.spacing
        y = grid.lower + nk * grid.spacing
        d = y - x
        mid = 0.5 * (x + y)
        sol = solve_segments_unchecked(d, self.problem.wind(mid), self.problem.control,
                             self.problem.cost, mid)
        feasible = np.isfinite(sol.cost)
        if self.problem.barriers:
            feasible &= ~any_segment_hits(self.problem.barriers, np.broadcast_to(x, y.shape), y)
        nbrs = (nk[:, 0] * grid.shape[1] + nk[:, 1])[feasible]
        dur = sol.duration[feasible]
        out = (nbrs, dur, sol.cost[feasible], d[feasible] / dur[:, None])
        self._cache[node] = out
        return out

    def can_hover(self, node: int) -> bool:
        """Whether a UAV can hold position at ``node``: ``-w(v)`` is an admissible control."""
        hit = self._hover.get(node)
        if hit is None:
            x = self.grid.coordinates(np.asarray([node]))
            hit = bool(self.problem.control.contains(-self.problem.wind(x))[0])
            self._hover[node] = hit
        return hit

    def hold_cost_rate(self, node: int) -> float:
        """Objective per time unit of holding at ``node`` (``L(v, -w(v))``)."""
        x = self.grid.coordinates(np.asarray([node]))
        return float(self.problem.cost(x, -self.problem.wind(x))[0])


def _safe_intervals(unsafe: NDArray[np.float64]) -> NDArray[np.float64]:
    """Complement (I, 2) in ``[0, inf)`` of merged open unsafe intervals (U, 2)."""
    if len(unsafe) == 0:
        return np.array([[0.0, np.inf]])
    starts = np.concatenate([[0.0], unsafe[:, 1]])
    ends = np.concatenate([unsafe[:, 0], [np.inf]])
    keep = ends > starts
    if unsafe[0, 0] <= 0.0:
        keep[0] = False
    return np.column_stack([starts[keep], ends[keep]])


def _pad_intervals(intervals: list[NDArray[np.float64]]):
    """Safe intervals of E nodes as padded arrays ``(E, I)`` of starts and ends (``inf`` pads)."""
    width = max(len(iv) for iv in intervals)
    starts = np.full((len(intervals), width), np.inf)
    ends = np.full((len(intervals), width), np.inf)
    for e, iv in enumerate(intervals):
        starts[e, :len(iv)] = iv[:, 0]
        ends[e, :len(iv)] = iv[:, 1]
    return starts, ends


def _departures(arrival: float, latest: float, hi: float, dur: NDArray[np.float64],
                opens: NDArray[np.float64], quantum: float,
                may_wait: bool) -> NDArray[np.float64]:
    """Departure times (E, C) worth trying toward each neighbour; ``nan`` pads.

    SIPP's candidates: leave at once; and, for each later safe interval of the
    neighbour (``opens`` (E, I - 1): when they open, ``inf`` pads), leave so as to
    arrive when it opens (plus a few quanta, in case the edge itself is still blocked
    then), and a few quanta after arriving; the last safe moment to leave too.
    """
    n = len(dur)
    if not may_wait:
        return np.full((n, 1), arrival)
    waits = np.broadcast_to(arrival + quantum * WAIT_STEPS, (n, len(WAIT_STEPS)))
    timed = (opens[:, :, None] - dur[:, None, None]
             + quantum * OPENING_STEPS[None, None, :]).reshape(n, -1)
    last = np.full((n, 1), hi - 1e-9 if hi < np.inf else np.nan)
    out = np.concatenate([waits, timed, last], axis=1)
    out[~((out >= arrival) & (out <= latest))] = np.nan
    return out


def plan_in_spacetime(
    edges: EdgeTable,
    cost_to_go: NDArray[np.floating],
    start: int,
    target: int,
    reservations: Reservations,
    separation: float,
    *,
    quantum: float,
    horizon: float,
    max_expansions: int,
    weight: float = 1.0,
    start_may_wait: bool | None = None,
    start_hold_rate: float | None = None,
) -> SpaceTimePath | None:
    """SIPP from ``start`` (at t = 0) to ``target``, holding there for ever; ``None`` if none.

    Parameters
    ----------
    edges : EdgeTable
    cost_to_go : ndarray, shape (N,)
        The roadmap's field toward ``target`` (the heuristic; ``inf`` prunes a node).
    start, target : int
        Node numbers.
    reservations : Reservations
        Trajectories of the UAVs planned before this one.
    separation : float
        Least distance to every reserved UAV (length units).
    quantum : float
        Spacing of the departure times tried from a node (time units).
    horizon : float
        Latest arrival time considered.
    max_expansions : int
        Give up after this many expansions.
    weight : float
        Heuristic weight ``>= 1`` (weighted A*): the cost found is within ``weight``
        times the best in the search space; larger is faster.
    start_may_wait, start_hold_rate : optional
        Whether the UAV may hover at its exact start before departing, and what that
        costs per time unit (it starts there, off the node when the start is not a
        node); default the start node's (:meth:`EdgeTable.can_hover`,
        :meth:`EdgeTable.hold_cost_rate`).
    """
    grid = edges.grid
    lower0, lower1 = (float(c) for c in grid.lower)
    step0, step1 = (float(c) for c in grid.spacing)
    n2 = int(grid.shape[1])

    def coords(node: int) -> NDArray[np.float64]:
        k1, k2 = divmod(node, n2)
        return np.array([lower0 + k1 * step0, lower1 + k2 * step1])
    time_objective = isinstance(edges.problem.cost, TimeCost)
    max_len = float(np.hypot(*(edges.stencil * grid.spacing).T).max())
    interval_cache: dict[int, NDArray[np.float64]] = {}

    def intervals(node: int, pool=None) -> NDArray[np.float64]:
        """Safe intervals of ``node``; ``pool``: (indices, low corners, high corners) of a
        superset of the segments near it."""
        iv = interval_cache.get(node)
        if iv is None:
            x = coords(node)
            if pool is None:
                idx = reservations.near(x, separation)
            else:
                near_idx, lo, hi = pool
                idx = near_idx[((lo - separation <= x) & (hi + separation >= x)).all(axis=1)]
            iv = _safe_intervals(reservations.unsafe_intervals(x, separation, idx))
            interval_cache[node] = iv
        return iv

    iv0 = intervals(start)
    # no safe interval at all (another UAV exactly the separation away at t = 0 closes in
    # on the start and holds near it) or none open at t = 0: it cannot leave from there
    if len(iv0) == 0 or not (iv0[0, 0] <= 0.0 < iv0[0, 1]):
        return None
    counter = itertools.count()
    # state: (node, interval index); value: (arrival time, cost, parent key, departure at parent)
    best: dict[tuple[int, int], tuple[float, float, tuple[int, int] | None, float]] = {}
    best[(start, 0)] = (0.0, 0.0, None, 0.0)
    # The UAV cannot settle at its target before the target's last (unbounded) safe
    # interval opens: for the time objective, f = max(g + h, opening) stays admissible.
    opening = float(intervals(target)[-1, 0]) if time_objective else 0.0
    heap = [(max(weight * float(cost_to_go[start]), opening), float(cost_to_go[start]), -0.0,
             next(counter), start, 0)]
    closed: set[tuple[int, int]] = set()
    expansions = 0
    goal = None
    while heap:
        _, _, _, _, v, iid = heapq.heappop(heap)
        key = (v, iid)
        if key in closed:
            continue
        closed.add(key)
        arrival, g_cost, _, _ = best[key]
        hi = intervals(v)[iid, 1]
        if v == target and hi == np.inf:
            goal = key
            break
        expansions += 1
        if expansions > max_expansions:
            break
        nbrs, dur, ecost, vel = edges.out_edges(v)
        h = cost_to_go[nbrs]
        usable = np.isfinite(h)
        nbrs, dur, ecost, vel, h = nbrs[usable], dur[usable], ecost[usable], vel[usable], h[usable]
        if len(nbrs) == 0:
            continue
        x = coords(v)
        # the departure delay too: the flight holds it at the exact start
        departing = best[key][2] is None
        may_wait = (start_may_wait if departing and start_may_wait is not None
                    else edges.can_hover(v))
        latest = min(hi, horizon) if may_wait else arrival
        pool = reservations.near(x, max_len + separation)
        idx = pool[reservations.t1[pool] >= arrival] if len(pool) else pool
        box = (pool, reservations.lo[pool], reservations.hi[pool])
        starts, ends = _pad_intervals([intervals(u, box) for u in nbrs.tolist()])
        t_dep = _departures(arrival, latest, hi, dur, starts[:, 1:], quantum,
                            may_wait and len(idx) > 0)
        e_try, c_try = np.nonzero(np.isfinite(t_dep))
        dep = t_dep[e_try, c_try]
        free = ~reservations.motion_conflicts(x, vel[e_try], dep, dur[e_try], separation, idx)
        e_try, dep = e_try[free], dep[free]
        arr = dep + dur[e_try]
        which = (starts[e_try] - 1e-9 <= arr[:, None]).sum(axis=1) - 1  # interval of arrival
        valid = (which >= 0) & (arr <= horizon)
        valid[valid] &= arr[valid] < ends[e_try[valid], which[valid]]
        e_try, dep, arr, which = e_try[valid], dep[valid], arr[valid], which[valid]
        order = np.lexsort((dep, which, e_try))  # earliest departure per (edge, interval)
        e_try, dep, arr, which = e_try[order], dep[order], arr[order], which[order]
        first = np.ones(len(e_try), dtype=bool)
        first[1:] = (e_try[1:] != e_try[:-1]) | (which[1:] != which[:-1])
        hold_rate = (0.0 if not may_wait or time_objective else start_hold_rate
                     if departing and start_hold_rate is not None else edges.hold_cost_rate(v))
        for e, w, d_e, a_u in zip(e_try[first].tolist(), which[first].tolist(),
                                  dep[first].tolist(), arr[first].tolist(), strict=True):
            u = int(nbrs[e])
            nkey = (u, w)
            if nkey in closed:
                continue
            c = a_u if time_objective else g_cost + float(ecost[e]) + hold_rate * (d_e - arrival)
            old = best.get(nkey)
            if old is None or (c, a_u) < (old[1], old[0]):
                best[nkey] = (a_u, c, key, d_e)
                # ties on f go to the UAV nearer its target, then to the later arrival
                heapq.heappush(heap, (max(c + weight * float(h[e]), opening),
                                      float(h[e]), -a_u, next(counter), u, w))
    if goal is None:
        return None
    nodes, arrive, depart = [], [], []
    back: tuple[int, int] | None = goal
    dep_next = best[goal][0]
    while back is not None:
        a, _, parent, dep_here = best[back]
        nodes.append(back[0])
        arrive.append(a)
        depart.append(dep_next)
        dep_next = dep_here
        back = parent
    return SpaceTimePath(np.asarray(nodes[::-1], dtype=np.intp), np.asarray(arrive[::-1]),
                         np.asarray(depart[::-1]), expansions)

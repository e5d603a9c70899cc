"""Closed-loop flight of the whole fleet: ``p' = w(p) + u*(p)`` (paper Section 4).

Integration scheme
------------------
The guidance law is a digital controller: every ``dt`` it measures the positions and
commands ``u*`` (eq. 11), held constant over the step (zero-order hold). The paper's
``dt = 0.001`` is the default. Between updates the position follows the wind with the
held control, integrated by the explicit midpoint rule (RK2)::

    p_half = p + dt/2 * (w(p) + u)
    p_next = p + dt * (w(p_half) + u)

The control is piecewise constant by construction and switches whenever the nearest node
changes, so a higher-order scheme over the switch gains nothing; within a step the only
smooth part is the wind, for which RK2's local error ``O(dt^3 |grad w|^2 |w|)`` is
negligible (``~1e-12`` per step for the paper's wind). Fuel is integrated exactly for the
held control (``||u|| dt`` per step).

Arrival is detected on each step's chord: a UAV has arrived when the chord passes within
``arrival_tolerance`` of its target, and the arrival time, fuel and length are
interpolated to the closest point, so they are not rounded up to a whole step.

A UAV stops, reported with its reason, when it arrives, when the roadmap has no path,
when no admissible control exists, when it enters a barrier by more than
``boundary_tolerance`` or strays past the domain's edge by more than ``domain_tolerance``,
or at the time limit. The deepest intrusion into a barrier or past the domain's edge is
reported for every flight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..model.costs import FuelCost, TimeCost
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..validation import as_points
from .guidance import _UNREACHABLE, FleetGuidance, GuidanceMode, GuidanceStatus

Engine = Literal["auto", "numpy", "numba"]

#: Reasons a flight ended.
ARRIVED = "arrived"
REASONS = {
    GuidanceStatus.UNREACHABLE: "target unreachable from the nearest node (no path in the roadmap)",
    GuidanceStatus.NO_CONTROL: "no admissible control toward the next node (wind too strong)",
    GuidanceStatus.OUTSIDE: "left the domain",
}
ENTERED_BARRIER = "entered a barrier"
TIME_LIMIT = "time limit reached before arrival"


@dataclass(frozen=True)
class Trajectory:
    """A thinned flight record: ``times`` (K,), ``positions`` (K, 2), ``controls`` (K, 2)."""

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    controls: NDArray[np.float64]


@dataclass(frozen=True)
class Flight:
    """The outcome of one UAV's flight.

    ``time`` in time units; ``fuel`` (the integral of ``||u|| dt``) and ``path_length``
    in length units; ``barrier_depth`` the deepest the UAV went into a barrier and
    ``domain_excursion`` the farthest it went past the domain's edge (length units, 0 if
    never; :attr:`max_intrusion` is the larger); ``realised_cost`` is the scenario's
    objective along the flight (time or fuel); ``estimated_cost`` the roadmap's ``D``
    entry it was assigned on.
    """

    uav: int
    target_index: int
    target: NDArray[np.float64]
    arrived: bool
    reason: str
    time: float
    fuel: float
    path_length: float
    realised_cost: float
    estimated_cost: float
    final_position: NDArray[np.float64]
    barrier_depth: float
    domain_excursion: float
    trajectory: Trajectory = field(repr=False)

    @property
    def max_intrusion(self) -> float:
        """The larger of :attr:`barrier_depth` and :attr:`domain_excursion`."""
        return max(self.barrier_depth, self.domain_excursion)

    def to_dict(self) -> dict[str, Any]:
        return {
            "uav": self.uav,
            "target_index": self.target_index,
            "arrived": self.arrived,
            "reason": self.reason,
            "time": self.time,
            "fuel": self.fuel,
            "path_length": self.path_length,
            "realised_cost": self.realised_cost,
            "estimated_cost": self.estimated_cost,
            "final_position": self.final_position.tolist(),
            "barrier_depth": self.barrier_depth,
            "domain_excursion": self.domain_excursion,
            "max_intrusion": self.max_intrusion,
        }


@dataclass(frozen=True)
class SimulationResult:
    """All flights of one simulation; ``.plot(ax)`` draws them."""

    dt: float
    objective: str
    flights: tuple[Flight, ...]
    steps: int

    @property
    def all_arrived(self) -> bool:
        return all(f.arrived for f in self.flights)

    def to_dict(self) -> dict[str, Any]:
        return {"dt": self.dt, "objective": self.objective,
                "uavs": [f.to_dict() for f in self.flights]}

    def plot(self, ax=None, **kwargs):
        """Draw every trajectory on ``ax`` (new axes if None); returns the line handles."""
        from ..paper.figures import plot_flights

        return plot_flights(self, ax=ax, **kwargs)


def simulate(
    problem: Problem,
    roadmap: Roadmap,
    starts: ArrayLike,
    targets: ArrayLike,
    *,
    dt: float = 1e-3,
    mode: GuidanceMode = "waypoint",
    arrival_tolerance: float | None = None,
    boundary_tolerance: float | None = None,
    domain_tolerance: float | None = None,
    max_time: float | None = None,
    estimated_costs: ArrayLike | None = None,
    target_indices: ArrayLike | None = None,
    record_interval: float | None = None,
    engine: Engine = "auto",
) -> SimulationResult:
    """Fly every UAV from ``starts`` to ``targets`` under the eq. 11 guidance law.

    Parameters
    ----------
    problem : Problem
    roadmap : Roadmap
        Roots must include every target's nearest node.
    starts, targets : array_like, shape (M, 2)
        Start and (assigned) target position of each UAV.
    dt : float
        Control and integration step (time units).
    mode : {"waypoint", "nearest"}
        Guidance law (see :mod:`windgraph.online.guidance`).
    arrival_tolerance : float, optional
        Arrival distance (length units); default ``1e-3 * s``.
    boundary_tolerance : float, optional
        Depth (length units) by which a UAV may graze a barrier before its flight ends
        there; default ``0.05 * s``. Planned paths may touch a barrier's boundary
        (barriers are open sets), and a feedback law flying such a path through the wind
        strays by a small fraction of the mesh size.
    domain_tolerance : float, optional
        Distance (length units) a UAV may stray past the domain's edge before its flight
        ends; default ``0.5 * s``, the reach of the boundary nodes' own cells (the
        guidance works there, see :data:`GuidanceStatus.OUTSIDE`). The domain is the
        meshed task area, not an obstacle: a route along its edge through an outward
        wind bulges past it by a few hundredths of ``s``. The deepest intrusion into a
        barrier and past the edge are reported for every flight
        (:attr:`Flight.barrier_depth`, :attr:`Flight.domain_excursion`), whatever the
        tolerances.
    max_time : float, optional
        Flight-time limit; default ``20 * max(estimated_costs)`` for a time objective,
        else ``20 *`` the domain's diagonal over the largest airspeed, and never less
        than 100 time units.
    estimated_costs : array_like, shape (M,), optional
        Reported beside the realised costs; default the roadmap's estimates.
    target_indices : array_like of int, shape (M,), optional
        Index of each target in the fleet's list (reported); default ``0..M-1``.
    record_interval : float, optional
        Time between recorded trajectory samples; default ``max(dt, 0.01)``. A compiled
        flight longer than :data:`MAX_RECORDS` samples keeps every other one, repeatedly.
    engine : {"auto", "numpy", "numba"}
        ``"numba"`` runs the compiled kernel (the ``fast`` extra): the same algorithm,
        about 100x faster for a small fleet, for rotation/uniform winds, box/disk
        controls, time/fuel costs and half-plane/circle barriers. ``"auto"`` uses it
        when numba is installed and the problem is of those kinds, else numpy.

    Returns
    -------
    SimulationResult
    """
    if engine not in ENGINES:
        raise WindgraphError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    p = as_points(starts, "starts").reshape(-1, 2).copy()
    tgt = as_points(targets, "targets").reshape(-1, 2)
    m = len(p)
    if tgt.shape != p.shape:
        raise WindgraphError(f"targets must have the shape of starts {p.shape}, got {tgt.shape}")
    if not (np.isfinite(dt) and dt > 0):
        raise WindgraphError(f"dt must be a finite number > 0, got {dt!r}")
    grid = roadmap.grid
    for name, points in (("starts", p), ("targets", tgt)):
        outside = ~grid.contains(points)
        if outside.any():
            first = int(np.flatnonzero(outside)[0])
            raise WindgraphError(f"{name}[{first}] {points[first].tolist()} is outside the domain "
                                 f"{grid.bounds.tolist()}")
    guide = FleetGuidance(problem, roadmap, tgt, mode=mode)
    if estimated_costs is None:
        estimated_costs = roadmap.cost(grid.nearest_node(p), guide.target_nodes)
    est = np.asarray(estimated_costs, dtype=float).reshape(m)
    idx = np.arange(m) if target_indices is None else np.asarray(target_indices, dtype=int)
    tol = 1e-3 * grid.mesh_size if arrival_tolerance is None else float(arrival_tolerance)
    if not (np.isfinite(tol) and tol > 0):
        raise WindgraphError(f"arrival_tolerance must be > 0, got {arrival_tolerance!r}")
    depth_tol = 0.05 * grid.mesh_size if boundary_tolerance is None else float(boundary_tolerance)
    if not (np.isfinite(depth_tol) and depth_tol >= 0):
        raise WindgraphError(f"boundary_tolerance must be >= 0, got {boundary_tolerance!r}")
    edge_tol = 0.5 * grid.mesh_size if domain_tolerance is None else float(domain_tolerance)
    if not (np.isfinite(edge_tol) and edge_tol >= 0):
        raise WindgraphError(f"domain_tolerance must be >= 0, got {domain_tolerance!r}")
    if max_time is None:
        finite = est[np.isfinite(est)]
        if isinstance(problem.cost, TimeCost) and len(finite):
            max_time = max(100.0, 20.0 * float(finite.max()))
        else:
            span = float(np.hypot(*(grid.bounds[:, 1] - grid.bounds[:, 0])))
            max_time = max(100.0, 20.0 * span / problem.control.max_speed)
    max_steps = int(np.ceil(max_time / dt))
    every = max(1, round((record_interval or max(dt, 0.01)) / dt))
    lo_box, hi_box = grid.bounds[:, 0], grid.bounds[:, 1]
    boxes = np.asarray([b.as_polygon(grid.bounds).bounds for b in problem.barriers],
                       dtype=float).reshape(-1, 4)
    deepest = np.zeros(m)  # into a barrier
    farthest = np.zeros(m)  # past the domain's edge

    if engine != "numpy":
        packed = _pack_for_kernel(problem)
        if packed is None and engine == "numba":
            raise WindgraphError(
                "engine 'numba' supports rotation/uniform winds, box/disk controls, time/fuel "
                "costs and half-plane/circle barriers only; use engine='numpy'")
        kernel = _load_kernel(required=engine == "numba") if packed is not None else None
        if kernel is not None:
            return _simulate_compiled(kernel, packed, problem, guide, p, tgt, est, idx, dt,
                                      tol, depth_tol, edge_tol, max_steps, every)

    wind = problem.wind
    custom = not isinstance(problem.cost, TimeCost | FuelCost)
    active = np.ones(m, dtype=bool)
    arrived = np.zeros(m, dtype=bool)
    reason = [""] * m
    t_end = np.zeros(m)
    fuel = np.zeros(m)
    length = np.zeros(m)
    realised_custom = np.zeros(m)
    rec_t = [[0.0] for _ in range(m)]
    rec_p = [[p[i].copy()] for i in range(m)]
    rec_u: list[list[NDArray[np.float64]]] = [[] for _ in range(m)]

    at_target = np.hypot(*(tgt - p).T) <= tol  # a UAV that starts on its target
    arrived |= at_target
    active &= ~at_target
    for i in np.flatnonzero(at_target):
        reason[i] = ARRIVED

    waypoints = None
    step = 0
    while step < max_steps and active.any():
        cmd = guide(p, waypoints)
        waypoints = cmd.waypoint
        bad = active & (cmd.status >= _UNREACHABLE)
        if bad.any():
            for i in np.flatnonzero(bad):
                reason[i] = REASONS[GuidanceStatus(cmd.status[i])]
                t_end[i] = step * dt
            active &= ~bad
            if not active.any():
                break
        u = cmd.velocity
        u[~active] = 0.0
        half = p + (0.5 * dt) * (wind(p) + u)
        chord = dt * (wind(half) + u)
        chord[~active] = 0.0
        # closest approach of the step's chord to the target: arrival inside the step
        rel = tgt - p
        c2 = (chord * chord).sum(axis=1)
        lam = np.clip((rel * chord).sum(axis=1) / np.where(c2 > 0, c2, 1.0), 0.0, 1.0)
        miss = rel - lam[:, None] * chord
        hit = active & ((miss * miss).sum(axis=1) <= tol * tol)
        frac = np.where(hit, lam, 1.0) * active
        fuel += np.hypot(u[:, 0], u[:, 1]) * (frac * dt)
        length += np.hypot(chord[:, 0], chord[:, 1]) * frac
        if custom:
            realised_custom += problem.cost(p, u) * (frac * dt)
        p = p + frac[:, None] * chord
        step += 1
        moved = active & ~hit
        excursion = np.maximum(lo_box - p, p - hi_box).max(axis=1)
        depth = _barrier_depth(problem.barriers, boxes, p) if len(boxes) else excursion * 0.0
        np.maximum(deepest, depth, out=deepest)
        np.maximum(farthest, excursion, out=farthest)
        left = moved & (excursion > edge_tol)
        crashed = moved & (depth > depth_tol)
        ended = hit | left | crashed
        if ended.any():
            for i in np.flatnonzero(ended):
                arrived[i] = hit[i]
                reason[i] = ARRIVED if hit[i] else (
                    ENTERED_BARRIER if crashed[i] else REASONS[GuidanceStatus.OUTSIDE])
                t_end[i] = (step - 1 + lam[i]) * dt if hit[i] else step * dt
        if step % every == 0 or ended.any():
            for i in np.flatnonzero(active & (ended | (step % every == 0))):
                rec_t[i].append(t_end[i] if ended[i] else step * dt)
                rec_p[i].append(p[i].copy())
                rec_u[i].append(u[i].copy())
        active &= ~ended
    for i in np.flatnonzero(active):
        reason[i] = TIME_LIMIT
        t_end[i] = step * dt
        if rec_t[i][-1] < t_end[i]:  # the trajectory ends where the flight ended
            rec_t[i].append(t_end[i])
            rec_p[i].append(p[i].copy())
            rec_u[i].append(u[i].copy())

    trajectories = [
        Trajectory(np.asarray(rec_t[k]), np.asarray(rec_p[k]),
                   np.array([*rec_u[k], rec_u[k][-1] if rec_u[k] else np.zeros(2)]))
        for k in range(m)
    ]
    flights = _flights(problem, tgt, est, idx, arrived, reason, t_end, fuel, length,
                       realised_custom, p, deepest, farthest, trajectories)
    return SimulationResult(dt=dt, objective=problem.cost.kind, flights=flights, steps=step)


#: Engines of :func:`simulate`.
ENGINES: tuple[str, ...] = ("auto", "numpy", "numba")
#: Trajectory samples a compiled flight keeps per UAV (then it thins them by half).
MAX_RECORDS = 20_000

_END_REASONS = {
    0: ARRIVED, 1: TIME_LIMIT, 2: REASONS[GuidanceStatus.UNREACHABLE],
    3: REASONS[GuidanceStatus.NO_CONTROL], 4: REASONS[GuidanceStatus.OUTSIDE],
    5: REASONS[GuidanceStatus.OUTSIDE], 6: ENTERED_BARRIER,
}


def _load_kernel(required: bool):
    try:
        from .._compiled import flight as _flight_kernel
    except ImportError:
        if required:
            raise ImportError("engine 'numba' needs numba; install the 'fast' extra: "
                              "pip install 'windgraph[fast]'") from None
        return None
    return _flight_kernel


def _pack_for_kernel(problem: Problem) -> dict[str, Any] | None:
    """The problem as plain arrays for the compiled kernel, or None if unsupported."""
    from .._compiled.pack import pack_flight

    return pack_flight(problem)


def _simulate_compiled(kernel, packed, problem, guide, p, tgt, est, idx, dt, tol, depth_tol,
                       edge_tol, max_steps, every) -> SimulationResult:
    grid = guide.roadmap.grid
    m = len(p)
    cap = int(min(max_steps // every + 3, MAX_RECORDS))
    records = np.zeros((m, cap, 5))
    code, t_end, fuel, length, deepest, farthest, final, count = kernel.fly(
        p, tgt, guide._rows.astype(np.int64), guide.roadmap.next_hop,
        grid.lower.astype(float), grid.spacing.astype(float), grid.shape[1],
        float(grid.shape[0] - 1), float(grid.shape[1] - 1),
        packed["wind_kind"], packed["wind_params"], packed["control"], packed["umax0"],
        packed["umax1"], packed["speed"], packed["cost"], packed["hp_a"], packed["hp_b"],
        packed["hp_n"], packed["circles"], guide.mode == "waypoint", guide._hold2,
        guide._switch2, guide.final_radius, dt, tol, depth_tol, edge_tol, max_steps, every,
        records,
    )
    trajectories = []
    for i in range(m):
        rec = records[i, : count[i]]
        controls = rec[1:, 3:5] if len(rec) > 1 else np.zeros((0, 2))
        controls = np.vstack([controls, controls[-1:] if len(controls) else np.zeros((1, 2))])
        trajectories.append(Trajectory(rec[:, 0].copy(), rec[:, 1:3].copy(), controls))
    flights = _flights(problem, tgt, est, idx, code == 0,
                       [_END_REASONS[int(c)] for c in code], t_end, fuel, length, None,
                       final, deepest, farthest, trajectories)
    steps = int(np.ceil(t_end.max() / dt)) if m else 0
    return SimulationResult(dt=dt, objective=problem.cost.kind, flights=flights, steps=steps)


def _flights(problem, tgt, est, idx, arrived, reasons, t_end, fuel, length, custom, final,
             deepest, farthest, trajectories) -> tuple[Flight, ...]:
    """The per-UAV records of either engine; ``custom`` is the integral of a custom ``L``."""
    if isinstance(problem.cost, TimeCost):
        realised = t_end
    elif isinstance(problem.cost, FuelCost):
        realised = fuel
    else:
        realised = custom
    return tuple(
        Flight(
            uav=k, target_index=int(idx[k]), target=tgt[k], arrived=bool(arrived[k]),
            reason=reasons[k], time=float(t_end[k]), fuel=float(fuel[k]),
            path_length=float(length[k]), realised_cost=float(realised[k]),
            estimated_cost=float(est[k]), final_position=final[k].copy(),
            barrier_depth=float(deepest[k]), domain_excursion=float(farthest[k]),
            trajectory=trajectories[k],
        )
        for k in range(len(tgt))
    )


def _barrier_depth(barriers, boxes, p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Depth (M,) of each position inside the barriers (distance to their boundary), 0 outside.

    Only positions inside a barrier's bounding box (``boxes`` (B, 4)) are tested.
    """
    depth = np.zeros(len(p))
    near = ((p[:, None, 0] > boxes[:, 0]) & (p[:, None, 0] < boxes[:, 2])
            & (p[:, None, 1] > boxes[:, 1]) & (p[:, None, 1] < boxes[:, 3]))
    if not near.any():
        return depth
    for b, barrier in enumerate(barriers):
        i = np.flatnonzero(near[:, b])
        if len(i):
            depth[i] = np.maximum(depth[i], barrier.depth(p[i]))
    return depth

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

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..model.costs import FuelCost, TimeCost
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..options import DEFAULT_MEMORY_LIMIT, MAX_ARRIVAL_MESHES
from ..resources import check_memory, flight_steps
from ..validation import (
    as_floats,
    as_points,
    brief,
    check_type,
    positive_number,
    refuse_booleans,
)
from .closed_loop import FleetArrays, Outcome, ProblemPhysics, Stepping, fly_python
from .guidance import FleetGuidance, GuidanceMode, GuidanceStatus
from .reference import Reference, pack_references
from .stops import StopReason

if TYPE_CHECKING:  # pragma: no cover
    from .._compiled.pack import FlightProblem

Engine = Literal["auto", "numpy", "numba"]

#: The prose of the reasons a flight ended (rendered from :class:`StopReason`).
ARRIVED = StopReason.ARRIVED.prose
REASONS = {
    GuidanceStatus.UNREACHABLE: StopReason.UNREACHABLE.prose,
    GuidanceStatus.NO_CONTROL: StopReason.NO_CONTROL.prose,
    GuidanceStatus.OUTSIDE: StopReason.OUTSIDE.prose,
}
ENTERED_BARRIER = StopReason.ENTERED_BARRIER.prose
TIME_LIMIT = StopReason.TIME_LIMIT.prose
STALLED = StopReason.STALLED.prose

#: The default stall window: the time to cross this many cells at the top airspeed.
STALL_CELLS = 20
#: Moving less than this fraction of the mesh size over the window is a stall: the
#: feedback's fixed point is a hover to rounding, while an honest slow flight (a drift
#: near a rotation's centre, a headwind just below the airspeed) moves far more.
STALL_RTOL = 1e-6


def _tolerance(value, name: str, default: float, positive: bool = False,
               finite: bool = True) -> float:
    """``default`` for ``None``, else a float ``>= 0`` (``> 0`` if ``positive``), finite
    unless ``finite`` is False (``inf``: never); a 0-d array is its value."""
    if value is None:
        return default
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    bound = "> 0" if positive else ">= 0"
    number = not isinstance(value, bool | np.bool_) and isinstance(
        value, int | float | np.integer | np.floating)
    x = float(value) if number else np.nan
    if not np.isnan(x) and (np.isfinite(x) or not finite) and (x > 0 if positive else x >= 0):
        return x
    if not finite:
        raise WindgraphError(f"{name} must be a number {bound} (inf: never), got {value!r}")
    if not number:
        raise WindgraphError(f"{name} must be a finite number, got {value!r}")
    raise WindgraphError(f"{name} must be {bound}, got {value!r}")


@dataclass(frozen=True)
class Trajectory:
    """A thinned flight record: ``times`` (K,), ``positions`` (K, 2), ``controls`` (K, 2)."""

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    controls: NDArray[np.float64]


@dataclass(frozen=True)
class Flight:
    """The outcome of one UAV's flight.

    ``time`` in time units (from the fleet's ``t = 0``, departure delay and holds
    included); ``fuel`` (the integral of ``||u|| dt``) and ``path_length``
    in length units; ``barrier_depth`` the deepest the UAV went into a barrier and
    ``domain_excursion`` the farthest it went past the domain's edge (length units, 0 if
    never; :attr:`max_intrusion` is the larger); ``realised_cost`` is the scenario's
    objective along the flight (time or fuel); ``estimated_cost`` the estimate it was
    assigned on (the roadmap's ``D`` entry, or a refined path's cost); ``stop`` why the
    flight ended (:attr:`reason` is its prose).
    """

    uav: int
    target_index: int
    target: NDArray[np.float64]
    arrived: bool
    stop: StopReason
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
    def reason(self) -> str:
        """Why the flight ended, in words (rendered from :attr:`stop`)."""
        return self.stop.prose

    @property
    def max_intrusion(self) -> float:
        """The larger of :attr:`barrier_depth` and :attr:`domain_excursion`."""
        return max(self.barrier_depth, self.domain_excursion)

    def position_at(self, times: ArrayLike) -> NDArray[np.float64]:
        """Position (n, 2) at ``times`` (n,): linear between the recorded samples; the
        start before the first sample, the final position after the flight ended (an
        arrived UAV holds at its target)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        traj = self.trajectory
        return np.stack([np.interp(t, traj.times, traj.positions[:, a]) for a in range(2)],
                        axis=-1)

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

    @property
    def end_time(self) -> float:
        """When the last flight ended (time units; 0 for an empty fleet)."""
        return max((f.time for f in self.flights), default=0.0)

    def sample(self, times: ArrayLike) -> NDArray[np.float64]:
        """Positions of the whole fleet at common ``times`` (n,): shape (n, M, 2).

        Linear between each flight's recorded samples (every ``record_interval``; pass
        ``record_interval=dt`` to :func:`simulate` for every step). A UAV is at its start
        before it departs and stays at its final position after its flight ended.
        """
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise WindgraphError("times must be finite numbers")
        out = np.empty((len(t), len(self.flights), 2))
        for k, f in enumerate(self.flights):
            out[:, k] = f.position_at(t)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"dt": self.dt, "objective": self.objective,
                "uavs": [f.to_dict() for f in self.flights]}

    def plot(self, ax=None, **kwargs):
        """Draw every trajectory on ``ax`` (new axes if None); returns the line handles."""
        from ..paper.figures import plot_flights

        return plot_flights(self, ax=ax, **kwargs)


def default_max_time(problem: Problem, estimated_costs: NDArray[np.float64]) -> float:
    """:func:`simulate`'s time limit when none is given, before planned holds: time
    units, at least 100; for a time objective 20 times the largest finite estimate
    (``estimated_costs`` (M,)), else 20 times the domain's diagonal at top airspeed."""
    finite = estimated_costs[np.isfinite(estimated_costs)]
    if isinstance(problem.cost, TimeCost) and len(finite):
        return max(100.0, 20.0 * float(finite.max()))
    span = float(np.hypot(*(problem.grid.bounds[:, 1] - problem.grid.bounds[:, 0])))
    return max(100.0, 20.0 * span / problem.control.max_speed)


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
    references: Sequence[Reference | None] | None = None,
    split_steps: bool = False,
    stall_time: float | None = None,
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
        Arrival distance (length units), at most :data:`~windgraph.options.MAX_ARRIVAL_MESHES`
        mesh sizes ``s``; default ``1e-3 * s``.
    boundary_tolerance : float, optional
        Depth (length units) by which a UAV may graze a barrier before its flight ends
        there (measured at each step's end and, where the step's chord meets a barrier,
        along the chord); default ``0.05 * s``. Planned paths may touch a barrier's boundary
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
        The closed loop is written once (:mod:`windgraph.online.closed_loop`) and bound
        twice. ``"numba"`` runs it compiled (the ``fast`` extra), about 100x faster, for
        rotation/uniform winds, box/disk controls, time/fuel costs and
        half-plane/circle barriers; ``"numpy"`` runs it as plain Python on the
        problem's own objects (any kind). ``"auto"`` compiles when numba is installed
        and the problem is of those kinds.
    references : sequence of Reference or None, shape (M,), optional
        A route per UAV to follow instead of the roadmap's next hops
        (:class:`~windgraph.online.reference.Reference`: waypoints, holds, departure
        delay); ``None`` for the fleet or for a UAV is the roadmap guidance. The last
        waypoint must be the UAV's target. The default time limit is extended by the
        latest hold.
    split_steps : bool
        A step whose chord passes a reference waypoint is split there: the rest of the
        step is flown with eq. 10 toward the next waypoint, instead of holding the old
        control to the step's end (which costs ``O(dt)`` per switch where the control
        jumps, e.g. a fuel path's powered burst ending in a free drift). Default
        ``False`` (the switch on the step's end); refined flights use ``True``.
    stall_time : float, optional
        A UAV that moves less than :data:`STALL_RTOL` of the mesh size in this time
        (while not holding a reference's waypoint) has stalled, and its flight ends there
        (:attr:`StopReason.STALLED`) rather than at the time limit. It happens where eq.
        10's midpoint wind prices the leg to the aim point as a drift the wind at the UAV
        cancels (fuel, near a stagnation point of the wind): the feedback's fixed point is
        a hover. Default: the time to cross :data:`STALL_CELLS` cells at the top airspeed;
        ``inf`` never stops a flight for it.

    Returns
    -------
    SimulationResult
    """
    check_type(problem, Problem, "problem")
    check_type(roadmap, Roadmap, "roadmap")
    if engine not in ENGINES:
        raise WindgraphError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    p = as_points(starts, "starts").reshape(-1, 2).copy()
    tgt = as_points(targets, "targets").reshape(-1, 2)
    m = len(p)
    if tgt.shape != p.shape:
        raise WindgraphError(f"targets must have the shape of starts {p.shape}, got {tgt.shape}")
    dt = positive_number(dt, "dt")
    if max_time is not None:
        max_time = positive_number(max_time, "max_time")
    problem.require_finite_wind()
    grid = roadmap.grid
    for name, points in (("starts", p), ("targets", tgt)):
        outside = ~grid.contains(points)
        if outside.any():
            first = int(np.flatnonzero(outside)[0])
            raise WindgraphError(f"{name}[{first}] {points[first].tolist()} is outside the domain "
                                 f"{grid.bounds.tolist()}")
    ref_points, ref_count, ref_hold, ref_arrive = pack_references(references, m)
    for j in np.flatnonzero(ref_count):
        end = ref_points[j, ref_count[j] - 1]
        if not np.allclose(end, tgt[j], rtol=0.0, atol=1e-9 * (1.0 + np.abs(tgt[j]).max())):
            raise WindgraphError(f"references[{j}]: the last waypoint {end.tolist()} must be "
                                 f"the target {tgt[j].tolist()}")
    guide = FleetGuidance(problem, roadmap, tgt, mode=mode)
    roadmap.check_rows(guide.rows)  # what the flight loop reads, checked first
    if estimated_costs is None:
        estimated_costs = roadmap.cost(grid.nearest_node(p), guide.target_nodes)
    refuse_booleans(estimated_costs, "estimated_costs")
    est = as_floats(estimated_costs, "estimated_costs")
    if est.size != m:
        raise WindgraphError(f"estimated_costs must have shape ({m},), got {est.shape}")
    if not np.all(est >= 0):  # inf (unreachable) is a cost; nan and negatives are not
        raise WindgraphError(f"estimated_costs must be costs >= 0 (inf where unreachable), "
                             f"got {brief(estimated_costs)}")
    est = est.reshape(m)
    if target_indices is None:
        idx = np.arange(m)
    else:
        refuse_booleans(target_indices, "target_indices")
        given = as_floats(target_indices, "target_indices", "integers").reshape(-1)
        if given.shape != (m,) or not np.all((given >= 0) & (given < 2.0**62)
                                             & (np.mod(given, 1) == 0)):
            raise WindgraphError(f"target_indices must be integers >= 0 of shape ({m},), got "
                                 f"{brief(target_indices)}")
        idx = given.astype(np.intp)
    if not (isinstance(split_steps, bool | np.bool_) or (
            isinstance(split_steps, int | np.integer) and split_steps in (0, 1))):
        raise WindgraphError(f"split_steps must be True or False, got {split_steps!r}")
    tol = _tolerance(arrival_tolerance, "arrival_tolerance", 1e-3 * grid.mesh_size, True)
    if tol > MAX_ARRIVAL_MESHES * grid.mesh_size:
        raise WindgraphError(
            f"arrival_tolerance must be at most {MAX_ARRIVAL_MESHES:g} mesh sizes "
            f"({MAX_ARRIVAL_MESHES * grid.mesh_size:.6g}; the paper stops a UAV within s = "
            f"{grid.mesh_size:.6g} of its target), got {tol:.6g}: flights would count as "
            "arrived that far from their targets")
    depth_tol = _tolerance(boundary_tolerance, "boundary_tolerance", 0.05 * grid.mesh_size)
    edge_tol = _tolerance(domain_tolerance, "domain_tolerance", 0.5 * grid.mesh_size)
    if record_interval is not None:
        record_interval = positive_number(record_interval, "record_interval")
    stall_time = _tolerance(stall_time, "stall_time",
                            STALL_CELLS * grid.mesh_size / problem.control.max_speed,
                            positive=True, finite=False)
    given_max_time = max_time is not None
    if max_time is None:
        max_time = default_max_time(problem, est)
        planned = np.concatenate([ref_hold[np.isfinite(ref_hold)],
                                  ref_arrive[np.isfinite(ref_arrive)]])
        if len(planned):  # the time limit counts from the last hold's end or planned arrival
            max_time += max(0.0, float(planned.max()))
    if dt > max_time:
        limit = "max_time" if given_max_time else "the default time limit (max_time)"
        raise WindgraphError(f"dt ({dt:g}) must not exceed {limit}, {max_time:g}")
    max_steps = flight_steps(max_time, dt)  # refused beyond MAX_FLIGHT_STEPS
    # (a ratio beyond the flight's steps records its ends only; never an inf to round)
    every = max(1, round(min((record_interval or max(dt, 0.01)) / dt, max_steps + 1.0)))

    fly: Any = fly_python
    phys: Any = None
    if engine != "numpy":
        packed = _pack_for_kernel(problem)
        if packed is None and engine == "numba":
            raise WindgraphError(
                "engine 'numba' supports rotation/uniform winds, box/disk controls, time/fuel "
                "costs and half-plane/circle barriers only; use engine='numpy'")
        kernel = _load_kernel(required=engine == "numba") if packed is not None else None
        if kernel is not None:
            fly, phys = kernel.fly, packed
    if phys is None:
        phys = ProblemPhysics(problem)

    road = guide.pack()
    # C-ordered arrays only: numba compiles the loop again (some 50 s) for every other
    # layout of an argument (targets taken with a stride, for one)
    fleet = FleetArrays(*(np.ascontiguousarray(a) for a in (
        p, tgt, guide.rows.astype(np.int64), ref_points, ref_count, ref_hold, ref_arrive)))
    stall_steps = 0 if not np.isfinite(stall_time) else int(min(np.ceil(stall_time / dt),
                                                               max_steps + 1.0))
    stepping = Stepping(float(dt), tol, depth_tol, edge_tol, max_steps, every,
                        road.lo0 + road.top0 * road.s0, road.lo1 + road.top1 * road.s1,
                        not isinstance(problem.cost, TimeCost | FuelCost), bool(split_steps),
                        max(stall_steps, 1) if stall_steps else 0,
                        STALL_RTOL * grid.mesh_size,
                        max(dt, grid.mesh_size / problem.control.max_speed))
    cap = int(min(max_steps // every + 3, MAX_RECORDS))
    check_memory(40.0 * m * cap, DEFAULT_MEMORY_LIMIT, f"the flight records of {m} UAVs",
                 "fly fewer UAVs at once or record less often (record_interval)")
    out = Outcome.allocate(m, cap)
    fly(phys, road, fleet, stepping, out)

    trajectories = []
    for i in range(m):
        rec = out.records[i, : out.n_records[i]]
        controls = rec[1:, 3:5] if len(rec) > 1 else np.zeros((0, 2))
        controls = np.vstack([controls, controls[-1:] if len(controls) else np.zeros((1, 2))])
        trajectories.append(Trajectory(rec[:, 0].copy(), rec[:, 1:3].copy(), controls))
    if isinstance(problem.cost, TimeCost):
        realised = out.t_end
    elif isinstance(problem.cost, FuelCost):
        realised = out.fuel
    else:
        realised = out.custom
    flights = tuple(
        Flight(
            uav=k, target_index=int(idx[k]), target=tgt[k],
            arrived=bool(out.code[k] == StopReason.ARRIVED), stop=StopReason(int(out.code[k])),
            time=float(out.t_end[k]), fuel=float(out.fuel[k]),
            path_length=float(out.length[k]), realised_cost=float(realised[k]),
            estimated_cost=float(est[k]), final_position=out.final[k].copy(),
            barrier_depth=float(out.deepest[k]), domain_excursion=float(out.farthest[k]),
            trajectory=trajectories[k],
        )
        for k in range(m)
    )
    n_steps = int(np.ceil(out.t_end.max() / dt)) if m else 0
    return SimulationResult(dt=dt, objective=problem.cost.kind, flights=flights, steps=n_steps)


#: Engines of :func:`simulate`.
ENGINES: tuple[str, ...] = ("auto", "numpy", "numba")
#: Trajectory samples a flight keeps per UAV (then it thins them by half).
MAX_RECORDS = 20_000


def _load_kernel(required: bool):
    try:
        from .._compiled import load

        load()  # the kernels the flight inlines, their stale disk caches removed first
        from .._compiled import flight as _flight_kernel
    except ImportError:
        if required:
            raise ImportError("engine 'numba' needs numba; install the 'fast' extra: "
                              "pip install 'windgraph[fast]'") from None
        return None
    return _flight_kernel


def _pack_for_kernel(problem: Problem) -> FlightProblem | None:
    """The problem for the compiled physics (:func:`~windgraph._compiled.pack.pack_flight`),
    or None if unsupported."""
    from .._compiled.pack import pack_flight

    return pack_flight(problem)

"""Deconfliction: make a fleet's plans mutually separated, each close to its own optimum.

Two planners over the same space-time search (:mod:`windgraph.fleet.spacetime`):

``"prioritized"``
    Prioritised planning: UAVs are planned one at a time, in priority order, each by
    SIPP on the roadmap against the trajectories of those before it (held at their
    targets for ever). A UAV whose unconstrained roadmap path already keeps the
    separation takes it as is, without a search. When a UAV finds no plan it moves to
    the front of the order and planning restarts (at most ``max_restarts`` times).
``"pbs"``
    Priority-based search (Ma et al., AAAI 2019), the conflict-based search (CBS) whose
    constraints are pairwise priorities: a depth-first search over priority orders that,
    at each node, takes the first conflict ``(a, b)`` of its plans and branches on
    ``a`` before ``b`` / ``b`` before ``a``, replanning the lower UAV and those below it.

Both plan with ``separation + margin`` (the margin absorbs the flight's tracking error
and is shrunk to fit starts and targets that are closer than that) and the result is
checked again with the exact continuous closest approach at ``separation`` before it is
returned: a plan that does not keep the separation is never returned as separated; a
:class:`SeparationError` names the UAVs that conflict and where. The search plans on the
grid's nodes; where the legs to the exact starts and targets lose the separation, it
is planned again with twice, then four times the margin (:data:`MARGIN_FACTORS`) before
that error (of 80 random off-node fleets, 6 had been refused at the first margin and 1
still is).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..model.barriers import any_segment_hits
from ..model.costs import TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..options import DECONFLICT_METHODS, DeconflictMethod
from ..validation import (
    as_points,
    check_choice,
    check_count,
    check_type,
    closest_pair,
    positive_number,
)
from .separation import (
    SEPARATION_RTOL,
    Conflict,
    SeparationReport,
    pair_closest_approach,
    separation_report,
)
from .spacetime import EdgeTable, Reservations, SpaceTimePath, plan_in_spacetime

#: Holds shorter than this (time units) are rounding, not holds.
HOLD_EPS = 1e-9
#: The margins tried in turn, as multiples of ``margin``, while the exact ends lose the
#: separation (each capped where the start or target nodes are closer).
MARGIN_FACTORS = (1.0, 2.0, 4.0)


class SeparationError(WindgraphError):
    """No separated plan exists within the limits; ``conflicts`` say who and where."""

    def __init__(self, message: str, conflicts: Sequence[Conflict] = ()) -> None:
        #: the conflicts named in the message: who, when and where
        self.conflicts = tuple(conflicts)
        super().__init__(message)


@dataclass(frozen=True)
class Hold:
    """A UAV waits at waypoint ``waypoint`` (position (2,)) from ``start`` until ``end``."""

    waypoint: int
    position: NDArray[np.float64]
    start: float
    end: float

    def to_dict(self) -> dict[str, Any]:
        return {"waypoint": self.waypoint, "position": self.position.tolist(),
                "from": self.start, "until": self.end}


def _rounded(x: float, scale: float) -> float:
    """``x``, or 0 where it is only the rounding of sums of the size of ``scale``."""
    return 0.0 if abs(x) <= 1e-9 * max(1.0, abs(scale)) else float(x)


@dataclass(frozen=True)
class UAVSchedule:
    """One UAV's separated plan: its waypoints and when it reaches and leaves each.

    Attributes
    ----------
    uav : int
    nodes : ndarray of intp, shape (K,)
        Roadmap nodes of the route.
    waypoints : ndarray, shape (K, 2)
        Their positions; ``waypoints[0]`` is the start and ``waypoints[-1]`` the target
        (exact positions, not nodes).
    arrive, depart : ndarray, shape (K,)
        Time (from the fleet's t = 0) the UAV reaches / leaves each waypoint;
        ``depart[0]`` is the departure delay; after ``arrive[-1]`` it holds at its target.
    cost : float
        The scenario's objective along this schedule (time: the arrival time, delays
        included; fuel: legs plus the fuel of holding in the air).
    unconstrained_cost : float
        The cost of the same UAV's unconstrained roadmap route (the optimum ``D[start,
        target]`` between the ends' nodes) flown as ``cost`` is: from the exact start to
        the exact target, legs of eq. 10, no wait. ``added_cost`` compares like with
        like (``D`` itself, node to node, could exceed a separated plan's cost).
    hold_cost : float
        Part of ``cost`` spent waiting (departure delay and holds).
    can_hover_at_target : bool
        Whether the UAV's control can cancel the wind at its target. The plan keeps an
        arrived UAV there (the others keep clear of it): where it cannot hover it must
        land there, or it drifts off and the separation after its arrival is not kept.
    """

    uav: int
    nodes: NDArray[np.intp]
    waypoints: NDArray[np.float64]
    arrive: NDArray[np.float64]
    depart: NDArray[np.float64]
    cost: float
    unconstrained_cost: float
    hold_cost: float
    can_hover_at_target: bool = True

    @property
    def departure_delay(self) -> float:
        return float(self.depart[0])

    @property
    def holds(self) -> tuple[Hold, ...]:
        """Waits at waypoints after departure (the departure delay excluded)."""
        k = np.flatnonzero(self.depart[1:-1] - self.arrive[1:-1] > HOLD_EPS) + 1
        return tuple(Hold(int(i), self.waypoints[i], float(self.arrive[i]),
                          float(self.depart[i])) for i in k)

    @property
    def added_cost(self) -> float:
        """``cost - unconstrained_cost``: what separation costs this UAV (rounding to 0)."""
        return _rounded(self.cost - self.unconstrained_cost, self.cost)

    @property
    def detour_cost(self) -> float:
        """Added cost not spent waiting: flying a longer route than the optimum."""
        return _rounded(self.cost - self.unconstrained_cost - self.hold_cost, self.cost)

    def trajectory(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Planned breakpoints ``times`` (2K,), ``positions`` (2K, 2), piecewise linear."""
        times = np.column_stack([self.arrive, self.depart]).ravel()
        positions = np.repeat(self.waypoints, 2, axis=0)
        times[0] = 0.0  # waiting at the start from t = 0
        return times, positions

    def reference(self) -> Any:
        """The flight reference (:class:`windgraph.online.reference.Reference`).

        ``hold_until`` is the planned departure at the start and at every planned hold,
        ``-inf`` elsewhere: a UAV that reaches a waypoint a little early or late flies on,
        so it never needs to hover where the plan does not.
        """
        from ..online.reference import Reference  # the flight engine's (CONTRACTS.md 1)

        hold = np.full(len(self.waypoints), -np.inf)
        hold[0] = self.depart[0]
        for h in self.holds:
            hold[h.waypoint] = h.end
        arrive = self.arrive.copy()  # timed: each leg flown to its planned arrival
        arrive[0] = -np.inf
        return Reference(self.waypoints.copy(), hold, arrive)

    def to_dict(self) -> dict[str, Any]:
        return {
            "uav": self.uav,
            "departure_delay": self.departure_delay,
            "holds": [h.to_dict() for h in self.holds],
            "waypoints": len(self.waypoints),
            "arrival_time": float(self.arrive[-1]),
            "cost": self.cost,
            "unconstrained_cost": self.unconstrained_cost,
            "added_cost": self.added_cost,
            "hold_cost": self.hold_cost,
            "detour_cost": self.detour_cost,
            "can_hover_at_target": self.can_hover_at_target,
        }


@dataclass(frozen=True)
class SeparatedPlan:
    """The deconflicted fleet: one :class:`UAVSchedule` per UAV, mutually separated.

    Attributes
    ----------
    separation : float
        Required least distance between any two UAVs (length units).
    planning_separation : float
        The distance the search kept (``separation`` plus the margin).
    method : str
    schedules : tuple of UAVSchedule
    resolved_conflicts : tuple of Conflict
        Conflicts of the unconstrained plan (every UAV on its optimal path, no delay)
        that the deconfliction resolved.
    planned : SeparationReport
        Closest approaches of the planned trajectories (exact, continuous).
    seconds : float
        Wall time of the deconfliction.
    searches : int
        Space-time searches run (UAVs whose optimal path had to change, with restarts).
    unconstrained_routes : tuple of ndarray, shape (K_i, 2)
        Each UAV's unconstrained roadmap route (node positions), for comparison.
    """

    separation: float
    planning_separation: float
    method: str
    schedules: tuple[UAVSchedule, ...]
    resolved_conflicts: tuple[Conflict, ...]
    planned: SeparationReport = field(repr=False)
    seconds: float
    searches: int
    unconstrained_routes: tuple[NDArray[np.float64], ...] = field(default=(), repr=False)

    @property
    def total_cost(self) -> float:
        return float(sum(s.cost for s in self.schedules))

    @property
    def unconstrained_total(self) -> float:
        return float(sum(s.unconstrained_cost for s in self.schedules))

    @property
    def added_fraction(self) -> float:
        """Summed cost over the sum of unconstrained optima, minus one."""
        base = self.unconstrained_total
        return float(self.total_cost / base - 1.0) if base > 0 else 0.0

    def references(self) -> list[Any]:
        return [s.reference() for s in self.schedules]

    def to_dict(self) -> dict[str, Any]:
        return {
            "separation": self.separation,
            "planning_separation": self.planning_separation,
            "method": self.method,
            "planned_min_separation": (self.planned.fleet if np.isfinite(self.planned.fleet)
                                       else None),
            "total_cost": self.total_cost,
            "unconstrained_total_cost": self.unconstrained_total,
            "added_cost_fraction": self.added_fraction,
            "resolved_conflicts": [c.to_dict() for c in self.resolved_conflicts],
            "seconds": self.seconds,
            "searches": self.searches,
            "uavs": [s.to_dict() for s in self.schedules],
        }

    def plot(self, ax=None, **kwargs):
        """Draw the routes, holds and resolved conflicts on ``ax``; returns the axes."""
        from .plotting import plot_separated_plan

        return plot_separated_plan(self, ax=ax, **kwargs)


# --- the pieces shared by both planners ---------------------------------------------
@dataclass
class _Context:
    problem: Problem
    roadmap: Roadmap
    edges: EdgeTable
    starts: NDArray[np.float64]
    targets: NDArray[np.float64]
    start_nodes: NDArray[np.intp]
    target_nodes: NDArray[np.intp]
    rows: NDArray[np.intp]
    separation: float
    quantum: float
    horizon: float
    max_expansions: int
    weight: float = 1.3
    required: float = 0.0
    searches: int = 0
    #: (M,) whether each UAV can hover at its exact start (a departure delay is a hover)
    start_hover: NDArray[np.bool_] | None = None
    #: (M,) the objective per time unit of hovering at each exact start
    start_hold_rate: NDArray[np.float64] | None = None
    #: the positions of messages in the caller's coordinates (see :func:`deconflict`)
    coords: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None

    def field(self, i: int) -> NDArray[np.floating]:
        return np.asarray(self.roadmap.cost_to_go[self.rows[i]])


def _leg_durations(problem: Problem, waypoints: NDArray[np.float64]):
    """Eq. 10 optimal durations and costs (K-1,) of the legs between waypoints (K, 2)."""
    if len(waypoints) < 2:
        return np.zeros(0), np.zeros(0)
    d = np.diff(waypoints, axis=0)
    mid = 0.5 * (waypoints[1:] + waypoints[:-1])
    moving = np.hypot(d[:, 0], d[:, 1]) > 0
    dur = np.zeros(len(d))
    cost = np.zeros(len(d))
    if moving.any():
        sol = solve_segments_unchecked(d[moving], problem.wind(mid[moving]), problem.control,
                             problem.cost, mid[moving])
        dur[moving] = sol.duration
        cost[moving] = sol.cost
    return dur, cost


def _unconstrained_path(ctx: _Context, i: int) -> SpaceTimePath | None:
    nodes = ctx.roadmap.path(int(ctx.start_nodes[i]), int(ctx.target_nodes[i]))
    if len(nodes) == 0:
        return None
    dur, _ = _leg_durations(ctx.problem, ctx.roadmap.grid.coordinates(nodes))
    arrive = np.concatenate([[0.0], np.cumsum(dur)])
    return SpaceTimePath(nodes, arrive, arrive.copy(), 0)


def _node_trajectory(ctx: _Context, path: SpaceTimePath):
    pos = ctx.roadmap.grid.coordinates(path.nodes)
    times = np.column_stack([path.arrive, path.depart]).ravel()
    return times, np.repeat(pos, 2, axis=0)


def _keeps_clear(traj, others: Sequence[tuple[NDArray, NDArray]], separation: float) -> bool:
    t, p = traj
    lo, hi = p.min(axis=0) - separation, p.max(axis=0) + separation
    for tb, pb in others:
        if np.any(pb.max(axis=0) < lo) or np.any(pb.min(axis=0) > hi):
            continue
        if pair_closest_approach(t, p, tb, pb)[0] < separation * (1 - SEPARATION_RTOL):
            return False
    return True


def _plan_one(ctx: _Context, i: int, higher: Sequence[int],
              trajs: dict[int, tuple[NDArray, NDArray]]) -> SpaceTimePath | None:
    """UAV ``i``'s path keeping clear of the (already planned) UAVs ``higher``."""
    free = _unconstrained_path(ctx, i)
    if free is None:
        return None
    others = [trajs[j] for j in higher]
    if _keeps_clear(_node_trajectory(ctx, free), others, ctx.separation):
        return free
    res = Reservations(cell_size=ctx.separation + ctx.problem.radius)
    for j in higher:
        res.add(j, *trajs[j])
    ctx.searches += 1
    return plan_in_spacetime(
        ctx.edges, ctx.field(i), int(ctx.start_nodes[i]), int(ctx.target_nodes[i]), res,
        ctx.separation, quantum=ctx.quantum, horizon=ctx.horizon,
        max_expansions=ctx.max_expansions, weight=ctx.weight,
        start_may_wait=None if ctx.start_hover is None else bool(ctx.start_hover[i]),
        start_hold_rate=(None if ctx.start_hold_rate is None
                         else float(ctx.start_hold_rate[i])))


def _prioritized(ctx: _Context, order: list[int], max_restarts: int):
    failed_last = None
    for _attempt in range(max_restarts + 1):
        trajs: dict[int, tuple[NDArray, NDArray]] = {}
        paths: dict[int, SpaceTimePath] = {}
        failed = None
        for rank, i in enumerate(order):
            path = _plan_one(ctx, i, order[:rank], trajs)
            if path is None:
                failed = (i, order[:rank])
                break
            paths[i] = path
            trajs[i] = _node_trajectory(ctx, path)
        if failed is None:
            return paths, None
        failed_last = failed
        if order[0] == failed[0]:
            break
        order = [failed[0]] + [j for j in order if j != failed[0]]
    return None, failed_last


def _pbs(ctx: _Context, order: list[int], max_nodes: int):
    m = len(order)
    root_paths = {}
    for i in order:
        p = _unconstrained_path(ctx, i)
        if p is None:
            return None, (i, [])
        root_paths[i] = p
    # a node: (priority pairs (hi, lo), paths)
    stack: list[tuple[frozenset, dict[int, SpaceTimePath]]] = [(frozenset(), root_paths)]
    last_fail = None
    nodes = 0

    def linked(prio: frozenset, i: int, upward: bool) -> set[int]:
        """UAVs above ``i`` in the priority order (``upward``) or below it."""
        out: set[int] = set()
        todo = [i]
        while todo:
            x = todo.pop()
            for hi, lo in prio:
                near, far = (lo, hi) if upward else (hi, lo)
                if near == x and far not in out:
                    out.add(far)
                    todo.append(far)
        return out

    def ancestors(prio: frozenset, i: int) -> set[int]:
        return linked(prio, i, upward=True)

    def descendants(prio: frozenset, i: int) -> set[int]:
        return linked(prio, i, upward=False)

    while stack and nodes < max_nodes:
        prio, paths = stack.pop()
        nodes += 1
        trajs = {i: _node_trajectory(ctx, paths[i]) for i in range(m)}
        conflict = _first_conflict(trajs, ctx.separation)
        if conflict is None:
            return paths, None
        a, b = conflict
        if last_fail is None:
            last_fail = (b, [a])
        children = []
        for hi, lo in ((a, b), (b, a)):
            if lo in ancestors(prio, hi) or hi == lo:
                continue
            new_prio = prio | {(hi, lo)}
            new_paths = dict(paths)
            new_trajs = dict(trajs)
            todo = [lo, *sorted(descendants(new_prio, lo) - {lo})]
            ok = True
            # replan in an order consistent with the priorities (ancestors first)
            todo.sort(key=lambda x: len(ancestors(new_prio, x)))
            for x in todo:
                up = sorted(ancestors(new_prio, x))
                if _keeps_clear(new_trajs[x], [new_trajs[j] for j in up], ctx.separation):
                    continue
                p = _plan_one(ctx, x, up, new_trajs)
                if p is None:
                    ok = False
                    last_fail = (x, up)
                    break
                new_paths[x] = p
                new_trajs[x] = _node_trajectory(ctx, p)
            if ok:
                total = sum(float(new_paths[i].arrive[-1]) for i in range(m))
                children.append((total, new_prio, new_paths))
        children.sort(key=lambda c: -c[0])  # best pushed last, explored first
        stack.extend((c[1], c[2]) for c in children)
    return None, last_fail


def _first_conflict(trajs: dict[int, tuple[NDArray, NDArray]], separation: float):
    keys = sorted(trajs)
    best = None
    for ai, a in enumerate(keys):
        for b in keys[ai + 1:]:
            if not _keeps_clear(trajs[a], [trajs[b]], separation):
                t = pair_closest_approach(*trajs[a], *trajs[b])[1]
                if best is None or t < best[0]:
                    best = (t, a, b)
    return None if best is None else (best[1], best[2])


def _exact_ends(ctx: _Context, i: int, nodes: NDArray[np.intp], depart: NDArray[np.float64]
                ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
    """UAV ``i``'s route ``nodes`` (K,) flown from its exact start to its exact target:
    the nodes, planned departures and waypoints (K', 2) (a route of one node, start and
    target sharing it, keeps its one leg start -> target).

    The exact start replaces the first node and the exact target the last, unless the
    leg that makes (start -> second node, or last but one node -> target) crosses a
    barrier: that end's node is then kept (the start's left at the planned departure),
    so the route stays on the roadmap's clear edges (cut, it flew into a no-fly zone
    and was exported through it)."""
    if len(nodes) == 1:
        nodes = np.repeat(nodes, 2)
        depart = np.repeat(depart, 2)
    barriers = ctx.problem.barriers
    for end in (0, -1):
        waypoints = ctx.roadmap.grid.coordinates(nodes).astype(float)
        waypoints[0] = ctx.starts[i]
        waypoints[-1] = ctx.targets[i]
        leg = waypoints[:2] if end == 0 else waypoints[-2:]
        if barriers and any_segment_hits(barriers, leg[:1], leg[1:])[0]:
            k = 0 if end == 0 else len(nodes) - 1
            nodes = np.insert(nodes, k, nodes[k])
            depart = np.insert(depart, k, depart[k])
    waypoints = ctx.roadmap.grid.coordinates(nodes).astype(float)
    waypoints[0] = ctx.starts[i]
    waypoints[-1] = ctx.targets[i]
    return nodes, depart, waypoints


def _waits(path: SpaceTimePath) -> bool:
    """Whether ``path`` waits anywhere (a departure delay or a hold)."""
    return bool(np.any(path.depart > path.arrive))


def _schedule(ctx: _Context, i: int, path: SpaceTimePath, free: SpaceTimePath | None,
              sync: bool = True) -> UAVSchedule:
    """The flyable schedule: exact start/target, legs of eq. 10 duration, holds absolute.

    With ``sync``, a waypoint reached before the planned (node) timeline leaves at its
    planned time, as the search checked it against the others; without, it leaves on
    arrival (for a UAV on its unconstrained route, whose plan has no wait: the exact
    start nearer than its node made it hover for nothing). Its ``unconstrained_cost`` is
    that of ``free``, the unconstrained route, costed the same way with no wait."""
    problem = ctx.problem
    nodes, waypoints, arrive, depart, cost, hold_cost = _timed(ctx, i, path, sync)
    base = math.inf if free is None else _timed(ctx, i, free, False)[4]
    hover = bool(problem.control.contains(-problem.wind(waypoints[-1:]))[0])
    return UAVSchedule(i, nodes, waypoints, arrive, depart, cost, base, hold_cost, hover)


def _timed(ctx: _Context, i: int, path: SpaceTimePath, sync: bool):
    """``path`` flown from UAV ``i``'s exact start to its exact target (see
    :func:`_schedule`): nodes (K,), waypoints (K, 2), arrive and depart (K,), cost and
    the part of it spent waiting."""
    problem = ctx.problem
    nodes, planned_depart, waypoints = _exact_ends(ctx, i, path.nodes, path.depart)
    dur, leg_cost = _leg_durations(problem, waypoints)
    arrive = np.zeros(len(waypoints))
    depart = np.zeros(len(waypoints))
    depart[0] = planned_depart[0]
    for k in range(1, len(waypoints)):
        arrive[k] = depart[k - 1] + dur[k - 1]
        depart[k] = (max(arrive[k], planned_depart[k]) if sync and k < len(waypoints) - 1
                     else arrive[k])
    wait = depart - arrive
    wait[0] = depart[0]
    if isinstance(problem.cost, TimeCost):
        cost = float(arrive[-1])
        hold_cost = float(wait.sum())
    else:  # every wait is a hover, the departure delay too (the flight holds u = -w)
        rate = problem.cost(waypoints, -problem.wind(waypoints))
        hold_cost = float((rate * wait).sum())
        cost = float(leg_cost.sum()) + hold_cost
    return nodes, waypoints, arrive, depart, cost, hold_cost


def _describe_failure(ctx: _Context, failed, unconstrained: SeparationReport) -> SeparationError:
    i, higher = failed
    conflicts = [c for c in unconstrained.conflicts(ctx.required) if i in c.uavs]
    if higher:
        conflicts = [c for c in conflicts if set(c.uavs) & set(higher)] or conflicts
    where = "; ".join(c.describe(ctx.coords) for c in conflicts[:3])
    msg = (f"no separated plan within the limits (separation {ctx.required:g}, planned with "
           f"{ctx.separation:g}; horizon {ctx.horizon:g}, {ctx.max_expansions} expansions per "
           f"search): UAV {i} cannot keep clear of UAV(s) {sorted(higher) if higher else '[]'}")
    if where:
        msg += f"; unconstrained, {where}"
    return SeparationError(msg, conflicts)


def _check_own_nodes(grid, nodes: NDArray[np.intp], points: NDArray[np.float64], name: str,
                     coords: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None
                     ) -> None:
    """Raise unless each of ``points`` (M, 2) has a nearest node ``nodes`` (M,) of its own:
    the search plans on the grid's nodes, where two UAVs on one node are 0 apart (no
    plan could be found, and the error said they "come within 0")."""
    _, first, inverse = np.unique(nodes, return_index=True, return_inverse=True)
    shared = np.flatnonzero(first[inverse] != np.arange(len(nodes)))
    if shared.size == 0:
        return
    b = int(shared[0])
    a = int(first[inverse[b]])
    shown = points if coords is None else np.asarray(coords(points))
    node = grid.coordinates(nodes[[a]])
    node_shown = node if coords is None else np.asarray(coords(node))
    gap = float(np.hypot(*(points[a] - points[b])))
    raise SeparationError(
        f"{name}[{a}] {shown[a].tolist()} and {name}[{b}] {shown[b].tolist()} are nearest "
        f"the same grid node {node_shown[0].tolist()}: the separated plan is searched on the "
        f"grid's nodes, where they would be 0 apart (they are {gap:.6g} apart: a grid "
        f"spacing below {gap / math.sqrt(2.0):.6g} gives each its own node)")


def check_start_spacing(points: NDArray[np.float64], separation: float, name: str,
                        coords: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None
                        = None) -> None:
    """Raise unless every two of ``points`` (M, 2) are at least ``separation`` apart
    (``coords``: as in :func:`deconflict`)."""
    pair = closest_pair(points)
    if pair is not None and pair[2] < separation:
        a, b, gap = pair
        shown = points if coords is None else np.asarray(coords(points))
        raise WindgraphError(
            f"{name}[{a}] {shown[a].tolist()} and {name}[{b}] {shown[b].tolist()} are "
            f"{gap:.6g} apart, closer than the separation {separation:g}")


def deconflict(
    problem: Problem,
    roadmap: Roadmap,
    starts: ArrayLike,
    targets: ArrayLike,
    separation: float,
    *,
    method: DeconflictMethod = "prioritized",
    margin: float | None = None,
    max_expansions: int = 20_000,
    max_restarts: int | None = None,
    horizon: float | None = None,
    weight: float = 1.3,
    coords: Callable[[NDArray[np.float64]], NDArray[np.float64]] | None = None,
) -> SeparatedPlan:
    """Separated plans for UAVs flying ``starts[i] -> targets[i]`` on ``roadmap``.

    Parameters
    ----------
    problem : Problem
    roadmap : Roadmap
        Fields rooted at every target's node (as :func:`~windgraph.planner.plan_fleet`
        builds them); implicit roadmaps work too.
    starts, targets : array_like, shape (M, 2)
        Each UAV's start and (assigned) target (length units).
    separation : float
        Least distance between any two UAVs at any time (length units), > 0.
    method : {"prioritized", "pbs"}
        See the module docstring.
    margin : float, optional
        Added to ``separation`` while planning (default ``0.1 * separation``), shrunk to
        fit starts or targets closer than that.
    max_expansions : int
        Expansions per space-time search.
    max_restarts : int, optional
        Prioritised planning restarts (default M); for "pbs", the search-tree nodes / 8.
    horizon : float, optional
        Latest arrival time considered (default ``3 x`` the longest unconstrained flight
        plus 20 separations at full speed).
    weight : float
        Heuristic weight of each space-time search (weighted A*, ``>= 1``): each UAV's
        plan costs at most ``weight`` times its best among the others' reservations;
        larger is faster.
    coords : callable, optional
        Maps positions (K, 2) of the problem's frame to the caller's coordinates (a
        geographic scenario's lon/lat) for the positions that error messages name.

    Raises
    ------
    SeparationError
        When no separated plan is found within the limits; names the UAVs and where.
    WindgraphError
        For bad arguments, or starts or targets closer than ``separation``.

    Notes
    -----
    A UAV waits for its departure delay hovering at its exact start (the flight holds
    ``u = -w`` there), so it is delayed only where the wind lets it hover, and for fuel
    the delay costs the hover's fuel. An arrived UAV is kept at its target; where the wind
    there is stronger than its control, :attr:`UAVSchedule.can_hover_at_target` says so
    (it must land there).
    """
    check_type(problem, Problem, "problem")
    check_type(roadmap, Roadmap, "roadmap")
    check_choice(method, DECONFLICT_METHODS, "method")
    separation = positive_number(separation, "separation")
    max_expansions = check_count(max_expansions, "max_expansions")
    if max_restarts is not None:
        max_restarts = check_count(max_restarts, "max_restarts", minimum=0)
    if horizon is not None:
        horizon = positive_number(horizon, "horizon")
    if not (np.isfinite(weight) and weight >= 1):
        raise WindgraphError(f"weight must be a finite number >= 1, got {weight!r}")
    t_start = time.perf_counter()
    s = as_points(starts, "starts").reshape(-1, 2)
    g = as_points(targets, "targets").reshape(-1, 2)
    if s.shape != g.shape:
        raise WindgraphError(f"targets must have the shape of starts {s.shape}, got {g.shape}")
    check_start_spacing(s, separation, "starts", coords)
    check_start_spacing(g, separation, "targets", coords)
    m = len(s)
    hover_wind = -problem.wind(s)
    grid = roadmap.grid
    start_nodes = grid.nearest_node(s)
    target_nodes = grid.nearest_node(g)
    rows = roadmap.root_index(target_nodes)
    _check_own_nodes(grid, start_nodes, s, "starts", coords)
    _check_own_nodes(grid, target_nodes, g, "targets", coords)
    margin = 0.1 * separation if margin is None else float(margin)
    if not (np.isfinite(margin) and margin >= 0):
        raise WindgraphError(f"margin must be a finite number >= 0, got {margin!r}")
    room = np.inf  # the most the search can keep: the least gap of the start (target) nodes
    for pts in (grid.coordinates(start_nodes), grid.coordinates(target_nodes)):
        if m > 1:
            gap = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
            np.fill_diagonal(gap, np.inf)
            room = min(room, float(gap.min()) * (1 - 1e-9))
    # the margins tried in turn while the exact ends lose the separation
    plan_seps = list(dict.fromkeys(max(min(separation + f * margin, room), separation)
                                   for f in MARGIN_FACTORS))
    plan_sep = plan_seps[0]
    ctx = _Context(problem, roadmap, EdgeTable(problem, roadmap), s, g, start_nodes,
                   target_nodes, rows, plan_sep, quantum=0.0, horizon=0.0,
                   max_expansions=int(max_expansions), weight=float(weight),
                   required=float(separation),
                   start_hover=np.asarray(problem.control.contains(hover_wind), dtype=bool),
                   start_hold_rate=np.asarray(problem.cost(s, hover_wind), dtype=float),
                   coords=coords)
    free = [_unconstrained_path(ctx, i) for i in range(m)]
    unreachable = [i for i, p in enumerate(free) if p is None]
    if unreachable:
        raise SeparationError(f"UAV(s) {unreachable} cannot reach their targets on the roadmap")
    speed = problem.control.max_speed
    longest = max((float(p.arrive[-1]) for p in free if p is not None), default=0.0)
    free_trajs = [_node_trajectory(ctx, p) for p in free if p is not None]
    unconstrained = separation_report(free_trajs)
    # longest flights first: they have the fewest ways around the others
    order = sorted(range(m), key=lambda i: -float(free[i].arrive[-1]))  # type: ignore[union-attr]
    lost: SeparationError | None = None
    for plan_sep in plan_seps:
        ctx.separation = plan_sep
        ctx.quantum = plan_sep / (4.0 * speed)
        ctx.horizon = ((3.0 * longest + 20.0 * plan_sep / speed) if horizon is None
                       else float(horizon))
        found = _separated_schedules(ctx, method, order, free, max_restarts, unconstrained)
        if isinstance(found, SeparationError):  # no plan at this margin
            if lost is not None:
                raise lost  # the exact ends' loss at a smaller margin says more
            raise found
        schedules, planned = found
        still = planned.conflicts(separation)
        if not still:
            break
        lost = SeparationError(
            "the planned trajectories do not keep the separation after placing the exact "
            f"starts and targets: {'; '.join(c.describe(coords) for c in still[:3])} (the "
            "search plans on the grid's nodes: starts and targets on nodes, or a finer "
            "grid, leave less to the exact legs)", still)
    else:
        assert lost is not None
        raise lost
    routes = tuple(grid.coordinates(p.nodes) for p in free if p is not None)
    return SeparatedPlan(separation, plan_sep, method, schedules,
                         unconstrained.conflicts(separation), planned,
                         time.perf_counter() - t_start, ctx.searches, routes)


def _separated_schedules(ctx: _Context, method: DeconflictMethod, order: list[int],
                         free: list, max_restarts: int | None, unconstrained
                         ) -> tuple[tuple[UAVSchedule, ...], SeparationReport] | SeparationError:
    """The space-time search at ``ctx.separation`` and the schedules of its node paths
    from the exact starts to the exact targets, with their separation report; or the
    search's failure."""
    m = len(order)
    if method == "prioritized":
        paths, failed = _prioritized(ctx, order, m if max_restarts is None else max_restarts)
    else:
        paths, failed = _pbs(ctx, order, 8 * (m if max_restarts is None else max_restarts) + 8)
    if paths is None:
        return _describe_failure(ctx, failed, unconstrained)
    # a UAV left on its unconstrained route need not keep its node timeline's waits
    # (none were planned); should that lose the separation, every UAV keeps them
    unsynced = [not _waits(paths[i]) and (route := free[i]) is not None
                and np.array_equal(paths[i].nodes, route.nodes) for i in range(m)]
    schedules = tuple(_schedule(ctx, i, paths[i], free[i], sync=not unsynced[i])
                      for i in range(m))
    planned = separation_report([sch.trajectory() for sch in schedules])
    if any(unsynced) and planned.conflicts(ctx.required):
        schedules = tuple(_schedule(ctx, i, paths[i], free[i]) for i in range(m))
        planned = separation_report([sch.trajectory() for sch in schedules])
    return schedules, planned

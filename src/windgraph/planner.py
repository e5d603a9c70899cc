"""The whole pipeline for a scenario: roadmap -> cost matrix -> assignment -> flight.

This is what the command line runs, and the shortest way to use windgraph from Python::

    scenario = windgraph.load_scenario("examples/time_s1.toml")
    plan = windgraph.plan_fleet(scenario)            # off-line part + assignment
    result = windgraph.fly(plan)                     # closed-loop simulation

With ``plan_fleet(scenario, refine=True)`` a refinement stage (:mod:`windgraph.refine`)
sits between the roadmap and the flight: every (UAV, target) pair the assignment could
use is refined from the graph's route to a near-optimal trajectory, the targets are
assigned on the refined costs, and :func:`fly` follows each UAV's refined trajectory
(as a :class:`~windgraph.online.reference.Reference`) instead of the roadmap's next hops.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import AssignmentError, WindgraphError
from .fields.shortest_paths import DEFAULT_MEMORY_LIMIT, Method
from .io.scenario import Scenario
from .model.problem import AssignmentMethod
from .offline.graph import Graph
from .offline.roadmap import Roadmap
from .online.assignment import Assignment, assign
from .options import DeconflictMethod
from .validation import check_flag, check_type, closest_pair

if TYPE_CHECKING:  # the flight, refinement and separation stages are imported when they run
    from .fleet.deconfliction import SeparatedPlan
    from .online.reference import Reference
    from .online.simulation import SimulationResult
    from .refine import RefinedPath, RefineOptions


@dataclass(frozen=True, eq=False)
class FleetPlan:
    """The off-line product and the assignment for one scenario.

    Attributes
    ----------
    scenario : Scenario
    roadmap : Roadmap
    start_nodes : ndarray of intp, shape (M,)
    target_nodes : ndarray of intp, shape (T,)
    cost_matrix : ndarray, shape (M, T)
        The costs the assignment was made on: ``D[start_node_i, target_node_k]``, or the
        refined costs of a refined plan; ``inf`` where unreachable.
    assignment : Assignment or None
        ``None`` when the plan was made for costs only.
    references : tuple of Reference or None, shape (M,), optional
        A route per UAV (its assigned target's) for :func:`fly` to follow instead of the
        roadmap's next hops; ``None`` (for the fleet or a UAV): the roadmap guidance.
    graph_cost_matrix : ndarray, shape (M, T), optional
        A refined plan's roadmap costs ``D[start_node_i, target_node_k]`` (``None``
        otherwise: they are :attr:`cost_matrix`).
    refined : tuple of RefinedPath, shape (M,), optional
        A refined plan's trajectory of each UAV to its assigned target
        (:class:`windgraph.refine.RefinedPath`: times, positions, controls, cost, status).
    separated : SeparatedPlan or None
        The deconflicted schedules when the scenario sets ``[fleet] separation``;
        ``None`` otherwise (every UAV planned as if alone).
    """

    scenario: Scenario
    roadmap: Roadmap
    start_nodes: NDArray[np.intp]
    target_nodes: NDArray[np.intp]
    cost_matrix: NDArray[np.float64]
    assignment: Assignment | None
    references: tuple[Reference | None, ...] | None = None
    graph_cost_matrix: NDArray[np.float64] | None = None
    refined: tuple[RefinedPath, ...] | None = None

    @property
    def graph_costs(self) -> NDArray[np.float64]:
        """The roadmap's cost matrix ``D[start_node_i, target_node_k]``, shape (M, T)."""
        return self.cost_matrix if self.graph_cost_matrix is None else self.graph_cost_matrix
    separated: SeparatedPlan | None = None

    def costs_dict(self) -> dict[str, Any]:
        """The ``windgraph costs --json`` record (``inf`` for an unreachable pair: the
        strict JSON writes ``null`` with its reason, :func:`windgraph.io.strict_json.json_safe`)."""
        edges = self.roadmap.info.get("edges")  # None: an implicit graph stores none
        return {
            "nodes": int(self.roadmap.info.get("nodes", self.roadmap.n_nodes)),
            "edges": None if edges is None else int(edges),
            "start_nodes": self.start_nodes.tolist(),
            "target_nodes": self.target_nodes.tolist(),
            "costs": np.asarray(self.cost_matrix, dtype=float).tolist(),
        }

    def plan_dict(self) -> dict[str, Any]:
        """The ``windgraph plan --json`` record."""
        a = self._require_assignment()
        fleet = self.scenario.require_fleet()
        to = self.scenario.to_scenario_coords
        record: dict[str, Any] = {
            "objective": a.objective,
            "method": a.method,
            "total_cost": a.total_cost,
            "makespan": a.makespan,
            "assignment": [
                {
                    "uav": i,
                    "start": to(fleet.starts[i]).tolist(),
                    "target_index": int(k),
                    "target": to(fleet.targets[k]).tolist(),
                    "estimated_cost": float(a.costs[i]),
                    **self.refine_record(i),
                }
                for i, k in enumerate(a.targets)
            ],
        }
        if self.separated is not None:
            sep = self.separated.to_dict()
            for row, schedule in zip(record["assignment"], sep.pop("uavs"), strict=True):
                row.update({k: v for k, v in schedule.items() if k != "uav"})
                row["estimated_cost"] = schedule["cost"]  # as simulate reports it
                for hold in row["holds"]:
                    hold["position"] = to(hold["position"]).tolist()
            for conflict in sep["resolved_conflicts"]:
                conflict["position"] = to(conflict["position"]).tolist()
            record["separation"] = sep
        if self.scenario.frame is not None:
            record["frame"] = self.scenario.frame.to_dict()
        return record

    def refine_record(self, uav: int) -> dict[str, Any]:
        """What a refined plan adds to UAV ``uav``'s JSON record (nothing for a plain one):
        ``graph_cost`` (the roadmap's estimate of the same pair; ``inf`` where the roadmap
        has no path, the pair refined from the visibility graph's: the strict JSON writes
        ``null`` with its reason), ``refine_status`` and
        ``refine_reason`` (:class:`windgraph.refine.RefineStatus`/``RefineReason`` values),
        ``refine_converged`` (:attr:`windgraph.refine.RefinedPath.converged`),
        ``refine_stopped`` (:attr:`windgraph.refine.RefinedPath.stopped`) and
        ``refine_lower_bound`` (:attr:`windgraph.refine.RefinedPath.lower_bound`: no
        path costs less; ``inf``, written ``null``, where the pair is provably
        unreachable)."""
        if self.refined is None:
            return {}
        path = self.refined[uav]
        return {"graph_cost": float(path.graph_cost),
                "refine_status": path.status.value,
                "refine_reason": None if path.reason is None else path.reason.value,
                "refine_converged": bool(path.converged),
                "refine_stopped": None if path.stopped is None else path.stopped.value,
                "refine_lower_bound": float(path.lower_bound)}

    def plot(self, ax=None, **kwargs):
        """Draw the plan on ``ax`` (new axes if None); returns the axes.

        A separated plan draws its routes, holds and the conflicts it resolved
        (:meth:`SeparatedPlan.plot`); otherwise each UAV's route to its target (its
        reference's waypoints, or its roadmap path).
        """
        fleet = self.scenario.require_fleet()
        bounds = self.scenario.problem.grid.bounds
        barriers = self.scenario.problem.barriers
        if self.separated is not None:
            return self.separated.plot(ax=ax, barriers=barriers, bounds=bounds, **kwargs)
        from .fleet.plotting import plot_routes

        a = self._require_assignment()
        refs = self.references or (None,) * len(a.targets)
        grid = self.roadmap.grid
        routes = [np.asarray(ref.waypoints) if ref is not None else grid.coordinates(
            self.roadmap.path(int(self.start_nodes[i]), int(self.target_nodes[k])))
            for i, (k, ref) in enumerate(zip(a.targets, refs, strict=True))]
        return plot_routes(routes, fleet.starts, fleet.targets[a.targets], ax=ax,
                           barriers=barriers, bounds=bounds, **kwargs)

    def _require_assignment(self) -> Assignment:
        if self.assignment is None:
            raise WindgraphError("this plan has no assignment (made with assign=False)")
        return self.assignment


def scenario_roadmap(
    scenario: Scenario,
    *,
    method: Method = "dijkstra",
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
    path: str | os.PathLike | None = None,
    notify: Callable[[str], None] | None = None,
    graph: Graph | None = None,
) -> Roadmap:
    """The roadmap of a scenario's targets, reusing the file at ``path`` when it matches.

    With ``path``: a roadmap saved there for the same problem whose roots include every
    target node is loaded; otherwise a new one is built and saved there (atomically),
    and ``notify`` (if given) is told why. ``graph``: the scenario problem's graph, when
    already built (as for :meth:`Roadmap.build`).
    """
    check_type(scenario, Scenario, "scenario")
    problem = scenario.problem
    fleet = scenario.require_fleet()
    target_nodes = problem.grid.nearest_node(fleet.targets)
    roots = None if method == "floyd-warshall" else target_nodes
    if path is not None and (Path(path).exists() or Path(path).is_symlink()):
        if not _is_windgraph_roadmap(path):
            raise WindgraphError(
                f"--roadmap {os.fspath(path)!r} exists and is not a windgraph roadmap; "
                "refusing to overwrite it (choose another path)")
        try:
            roadmap = Roadmap.load(path, mmap=True)  # fields checked, then read lazily
            roadmap.check_matches(problem, target_nodes)
            return roadmap
        except WindgraphError as exc:  # a mismatch, or a damaged windgraph roadmap
            if notify:
                notify(f"not reusing roadmap {os.fspath(path)!r} ({exc}); rebuilding it")
    roadmap = Roadmap.build(problem, roots, method=method, memory_limit=memory_limit,
                            graph=graph)
    if path is not None:
        roadmap.save(path)
    return roadmap


def _is_windgraph_roadmap(path: str | os.PathLike) -> bool:
    """A roadmap file or store windgraph wrote (possibly damaged), or an empty file."""
    from .fields.store import looks_like_store
    from .io.files import is_output_of_kind

    p = Path(path)
    if p.is_dir():
        return looks_like_store(p)
    return p.is_file() and is_output_of_kind(p, "roadmap-npz")


def _blocked_nodes_hint(scenario: Scenario, start_nodes: NDArray[np.intp],
                        target_nodes: NDArray[np.intp]) -> str:
    """Why UAVs reach no target when their ends' nearest nodes lie inside a barrier (an
    end that touches a zone, or lies within half a mesh of it: barriers are open sets, so
    the end is allowed, but the roadmap starts from the node, eq. 8-9); "" otherwise."""
    problem = scenario.problem
    if not problem.barriers:
        return ""
    from .model.barriers import any_contains

    grid = problem.grid
    notes = []
    for name, nodes in (("UAV", start_nodes), ("target", target_nodes)):
        inside = np.flatnonzero(any_contains(problem.barriers, grid.coordinates(nodes)))
        if len(inside):
            notes.append(f"{name}(s) {[int(i) for i in inside]}")
    if not notes:
        return ""
    return ("; the nearest grid node of " + " and of ".join(notes) + " lies inside a barrier "
            "(an end on a zone's edge or within half a mesh of it): move it off the zone, "
            "use a finer grid, or plan with --refine, which joins the exact ends")


def plan_fleet(
    scenario: Scenario,
    *,
    method: Method = "dijkstra",
    assignment: AssignmentMethod | None = None,
    roadmap: Roadmap | None = None,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
    assign_targets: bool = True,
    refine: bool = False,
    refine_options: RefineOptions | None = None,
    deconfliction: DeconflictMethod = "prioritized",
) -> FleetPlan:
    """Run the off-line part for a scenario and assign its targets.

    Parameters
    ----------
    scenario : Scenario
        Must have a ``[fleet]``.
    method : {"dijkstra", "floyd-warshall"}
        Shortest-path method, when ``roadmap`` is not given.
    assignment : {"permutations", "hungarian", "bottleneck"}, optional
        Default: the scenario's ``fleet.assignment``.
    roadmap : Roadmap, optional
        A roadmap already built for this scenario (see :func:`scenario_roadmap`).
    assign_targets : bool
        ``False`` stops after the cost matrix (``windgraph costs``).
    refine : bool
        Refine every (UAV, target) pair with a finite roadmap cost
        (:func:`windgraph.refine.refine_pairs`), assign on the refined costs, and keep
        each UAV's refined trajectory (:attr:`FleetPlan.refined`) and its flight
        reference (:attr:`FleetPlan.references`). The assignment's costs (``estimated
        cost``) are then the refined estimates; :attr:`FleetPlan.graph_costs` keeps the
        roadmap's.
    refine_options : RefineOptions, optional
        Settings of the refinement; default the scenario's ``[refine]`` table
        (:meth:`Scenario.refine_options`).

    deconfliction : {"prioritized", "pbs"}
        How a scenario with ``[fleet] separation`` is deconflicted (see
        :func:`windgraph.fleet.deconflict`); ignored without one.

    Raises
    ------
    SeparationError
        When the scenario sets a separation that no plan found keeps; it names the UAVs
        that conflict and where.

    Examples
    --------
    Two UAVs on a 5 x 5 grid in a tail wind of 1 with airspeed 2: along the wind the
    ground speed is 3, so 4 length units take 4/3.

    >>> from windgraph import (DiskControl, Fleet, Grid, Problem, Scenario, TimeCost,
    ...                        UniformWind, plan_fleet)
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> fleet = Fleet(starts=np.array([[0.0, 0.0], [0.0, 4.0]]),
    ...               targets=np.array([[4.0, 0.0], [4.0, 4.0]]))
    >>> plan = plan_fleet(Scenario(problem, fleet))
    >>> plan.cost_matrix.round(4)
    array([[1.3333, 2.1943],
           [2.1943, 1.3333]])
    >>> plan.assignment.targets
    array([0, 1])
    """
    check_type(scenario, Scenario, "scenario")
    if roadmap is not None:
        check_type(roadmap, Roadmap, "roadmap")
    check_flag(assign_targets, "assign_targets")
    check_flag(refine, "refine")
    fleet = scenario.require_fleet()
    grid = scenario.problem.grid
    given = roadmap is not None
    if roadmap is None:
        roadmap = scenario_roadmap(scenario, method=method, memory_limit=memory_limit)
    from .resources import check_memory, check_memory_limit

    check_memory(  # the M x T cost matrix and the assignment's working copies
        32.0 * len(fleet.starts) * len(fleet.targets), check_memory_limit(memory_limit),
        f"the cost matrix of {len(fleet.starts)} UAVs x {len(fleet.targets)} targets",
        "plan for fewer UAVs or targets")
    start_nodes = grid.nearest_node(fleet.starts)
    target_nodes = grid.nearest_node(fleet.targets)
    if given:  # one built for another wind (say) gave that wind's costs, silently
        roadmap.check_matches(scenario.problem, target_nodes, unverifiable_ok=True)
    cost_matrix = roadmap.cost(start_nodes[:, None], target_nodes[None, :])
    if not refine:
        if refine_options is not None:
            raise WindgraphError("refine_options needs refine=True")
        chosen = None
        separated = None
        if assign_targets:
            try:
                chosen = assign(cost_matrix, assignment or fleet.assignment)
            except AssignmentError as exc:
                raise AssignmentError(str(exc) + _blocked_nodes_hint(
                    scenario, start_nodes, target_nodes), exc.unserved) from None
            if fleet.separation is not None:
                from .fleet.deconfliction import deconflict

                coords = None if scenario.frame is None else scenario.to_scenario_coords
                _check_assigned_spacing(scenario, chosen.targets)
                separated = deconflict(scenario.problem, roadmap, fleet.starts,
                                       fleet.targets[chosen.targets], fleet.separation,
                                       method=deconfliction, coords=coords)
        references = None if separated is None else tuple(separated.references())
        return FleetPlan(scenario, roadmap, start_nodes, target_nodes, cost_matrix, chosen,
                         references=references, separated=separated)
    if fleet.separation is not None:
        raise WindgraphError(
            "fleet.separation: refined trajectories are not deconflicted; a separated "
            "plan follows the roadmap's space-time routes (plan without refine)")
    from .refine import refine_pairs

    method_name = assignment or fleet.assignment
    # the screening keeps coarse the pairs no assignment near the least SUM uses: right
    # for the sum methods only (a fixed or bottleneck assignment flew 16-leg screening
    # chains, 0.9 % off, into a barrier); "fixed" needs only its own pairs, in full
    least_sum = not assign_targets or method_name in ("permutations", "hungarian")
    pairs = refine_pairs(scenario.problem, roadmap, fleet.starts, fleet.targets,
                         pairs=([(i, i) for i in range(len(fleet.starts))]
                                if assign_targets and method_name == "fixed"
                                and len(fleet.targets) >= len(fleet.starts) else None),
                         options=refine_options or scenario.refine_options(),
                         screen=least_sum)
    if not assign_targets:
        return FleetPlan(scenario, roadmap, start_nodes, target_nodes, pairs.cost_matrix, None,
                         graph_cost_matrix=cost_matrix)
    chosen = assign(pairs.cost_matrix, method_name)
    paths = tuple(pairs.paths[(i, int(k))] for i, k in enumerate(chosen.targets))
    # a path that could not be made clear (its graph path's exact ends cross a barrier) is
    # not followed: that UAV flies the roadmap's guidance, which handles such corners
    references = tuple(path.reference() if path.flyable else None for path in paths)
    return FleetPlan(scenario, roadmap, start_nodes, target_nodes, pairs.cost_matrix, chosen,
                     references=references, graph_cost_matrix=cost_matrix, refined=paths)


def _check_assigned_spacing(scenario: Scenario, chosen: NDArray[np.intp]) -> None:
    """Refuse assigned targets closer than ``[fleet] separation`` (spare targets are not
    checked when the scenario is read), naming them as the scenario writes them."""
    fleet = scenario.require_fleet()
    separation = fleet.separation
    if separation is None or len(fleet.targets) == len(fleet.starts):
        return  # every target is used: checked when the scenario was read
    pair = closest_pair(fleet.targets[chosen])
    if pair is not None and pair[2] < separation:
        a, b, gap = (int(chosen[pair[0]]), int(chosen[pair[1]]), pair[2])
        a, b = min(a, b), max(a, b)
        shown = [[float(f"{c:.10g}") for c in point]  # as written, not round-tripped
                 for point in scenario.to_scenario_coords(fleet.targets[[a, b]])]
        raise WindgraphError(
            f"fleet.targets[{b}] {shown[1]} is {gap:.6g} from fleet.targets[{a}] "
            f"{shown[0]}, closer than fleet.separation = {separation:g}, and the assignment "
            "sends a UAV to each: a separated plan cannot keep both (move one, or leave one "
            "of them out)")


def flight_record(plan: FleetPlan, result: SimulationResult) -> dict[str, Any]:
    """``result.to_dict()`` with every position in the scenario's coordinates (the
    ``windgraph simulate --json`` record), and the frame for a scenario in a CRS."""
    record = result.to_dict()
    scenario = plan.scenario
    if scenario.frame is not None:
        for uav in record["uavs"]:
            uav["final_position"] = scenario.to_scenario_coords(uav["final_position"]).tolist()
        record["frame"] = scenario.frame.to_dict()
    return record


def fly(plan: FleetPlan, **options: Any) -> SimulationResult:
    """Simulate the planned fleet.

    Keyword options as :func:`~windgraph.online.simulation.simulate`.

    The scenario's ``[simulation]`` settings are the defaults; the plan's
    :attr:`~FleetPlan.references` (if any) are followed unless ``references`` is given.
    A separated plan's references are recorded at every step. A refined plan's flights
    split a step at each waypoint they pass (``split_steps=True``, unless given).

    Examples
    --------
    >>> from windgraph import (DiskControl, Fleet, Grid, Problem, Scenario, TimeCost,
    ...                        UniformWind, fly, plan_fleet)
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> fleet = Fleet(starts=np.array([[0.0, 0.0]]), targets=np.array([[4.0, 0.0]]))
    >>> result = fly(plan_fleet(Scenario(problem, fleet)), dt=0.01, engine="numpy")
    >>> result.all_arrived, round(result.flights[0].time, 3)
    (True, 1.333)
    """
    from .online.simulation import simulate

    check_type(plan, FleetPlan, "plan")
    a = plan._require_assignment()
    fleet = plan.scenario.require_fleet()
    settings = plan.scenario.simulation
    options.setdefault("dt", settings.dt)
    options.setdefault("arrival_tolerance", settings.arrival_tolerance)
    options.setdefault("max_time", settings.max_time)
    if plan.references is not None:
        options.setdefault("references", plan.references)
    if plan.refined is not None:  # refined paths switch waypoints inside a step
        options.setdefault("split_steps", True)
        longest = max((float(p.times[-1]) for p in plan.refined
                       if p.flyable and math.isfinite(p.cost)), default=0.0)
        if options["max_time"] is None and longest > 0:  # a fuel path may drift longer than
            from .online.simulation import default_max_time  # the default allows (674.7
            # against 565.7 in the probe): three times its duration, at least
            options["max_time"] = max(3.0 * longest, default_max_time(
                plan.scenario.problem, np.asarray(a.costs, dtype=float)))
    if plan.separated is not None:
        options.setdefault("record_interval", options["dt"])
        if options["max_time"] is None:  # holds included: the last planned arrival, with room
            options["max_time"] = max(100.0, 3.0 * max(
                s.arrive[-1] for s in plan.separated.schedules))
    # a separated UAV's estimate is its schedule's cost (delays, holds and detours in)
    estimated = a.costs if plan.separated is None else np.array(
        [s.cost for s in plan.separated.schedules])
    return simulate(
        plan.scenario.problem,
        plan.roadmap,
        fleet.starts,
        fleet.targets[a.targets],
        estimated_costs=estimated,
        target_indices=a.targets,
        **options,
    )

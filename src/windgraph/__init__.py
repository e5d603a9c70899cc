"""windgraph: graph-based path planning for multi-UAV fleets in steady wind.

Implements *Quick Path Planning Based on Shortest Path Algorithm for Multi-UAV System in
Windy Condition*: an off-line part (mesh, directed r-disc graph with eq. 10 edge costs,
shortest paths) and an on-line part (nearest nodes, target assignment, the eq. 11
feedback velocity, closed-loop flight).

Conventions (fixed once; every module refers to them)
-----------------------------------------------------
Nodes
    Node ``i`` of an ``N1 x N2`` grid has indices ``k1 = i // N2``, ``k2 = i % N2`` and
    coordinates ``(x1_min + k1 s1, x2_min + k2 s2)`` (eq. 5-7, with the lower bound that
    the paper's eq. 6 and 8 drop). Nearest node: ``numpy.rint`` of each fractional index.
Edges
    Directed: ``c(i, j)`` is the eq. 10 cost of flying ``v_i -> v_j``; ``c(i, j) != c(j, i)``
    in wind. A pair farther apart than ``r``, whose segment meets a barrier, or that no
    admissible control can fly has no edge. Zero-cost edges (a free drift) are edges.
Shortest paths
    ``D[i, j]`` least cost from ``i`` to ``j`` (``inf`` if unreachable), ``D[i, i] = 0``.
    ``P[i, j]`` the first node after ``i`` on a shortest path to ``j``; ``P[i, i] = i``;
    ``-1`` where unreachable. A roadmap stores them target-rooted:
    ``cost_to_go[k, i] = D[i, roots[k]]``, ``next_hop[k, i] = P[i, roots[k]]``.
Barriers
    Open sets. A segment is blocked iff some point of it is strictly inside a barrier;
    touching the boundary is allowed (the paper writes its wedge with ``>=``; a slip).
Units
    Positions in length units (m in the paper), time in time units (s), velocities in
    length per time; fuel is the integral of ``||u||_2``, in length units.
Separation
    Trajectories are piecewise linear in time between breakpoints, a UAV held at its
    last position after its last time (an arrived UAV holds at its target); the closest
    approach of two of them is exact (the closed form for constant velocities).
Errors
    Bad input raises a subclass of :class:`~windgraph.errors.WindgraphError`
    (a ``ValueError``) naming the field. Unreachable is a result (``inf``, ``-1``,
    ``arrived=False``), not an exception.

Main entry points
-----------------
load_scenario        read and validate a TOML scenario
plan_fleet           off-line part + cost matrix + target assignment for a scenario
fly                  closed-loop simulation of a plan (eq. 11 guidance)
Roadmap.build        the off-line part alone (graph + shortest paths), any targets
build_graph          the directed graph (scipy sparse CSR)
solve_segments       eq. 10 for arrays of segments (cost, duration, control)
assign               target assignment (permutations, Hungarian, bottleneck)
FleetGuidance        the guidance law, vectorised over a fleet
simulate             fly any starts to any targets on a roadmap (or along references)
Reference            a route of waypoints with holds for one UAV to follow
optimal_path         the true optimum of a start-target pair (closed forms, certificates)
deconflict           separated plans for a fleet: no two UAVs closer than a distance
separation_report    exact continuous closest approaches of a fleet's trajectories

See docs/numerics.md for the methods and docs/scenario.md for the file format.
"""

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: Where each public name lives: imported on first use (PEP 562), so that
#: ``import windgraph`` (and the command line's start-up) loads no more than it needs.
_EXPORTS: dict[str, str] = {
    "Assignment": ".online.assignment",
    "AssignmentError": ".errors",
    "BoxControl": ".model.controls",
    "CallableWind": ".model.wind",
    "Circle": ".model.barriers",
    "CustomCost": ".model.costs",
    "DiskControl": ".model.controls",
    "ExpressionWind": ".model.wind",
    "Fleet": ".model.problem",
    "FleetGuidance": ".online.guidance",
    "FleetPlan": ".planner",
    "Flight": ".online.simulation",
    "FuelCost": ".model.costs",
    "Graph": ".offline.graph",
    "Grid": ".model.grid",
    "GuidanceStatus": ".online.guidance",
    "HalfPlanes": ".model.barriers",
    "MemoryLimitError": ".errors",
    "OptimalPath": ".optimal",
    "OutsideDomainError": ".errors",
    "Polygon": ".model.barriers",
    "Problem": ".model.problem",
    "Reference": ".online.reference",
    "Roadmap": ".offline.roadmap",
    "RoadmapMismatchError": ".errors",
    "RotationWind": ".model.wind",
    "Scenario": ".io.scenario",
    "ScenarioError": ".errors",
    "SeparatedPlan": ".fleet",
    "SeparationError": ".fleet",
    "StopReason": ".online.stops",
    "SimulationResult": ".online.simulation",
    "TimeCost": ".model.costs",
    "UniformWind": ".model.wind",
    "WindgraphError": ".errors",
    "assign": ".online.assignment",
    "build_graph": ".offline.graph",
    "deconflict": ".fleet",
    "edge_costs": ".model.edge_costs",
    "fly": ".planner",
    "load_scenario": ".io.scenario",
    "optimal_path": ".optimal",
    "plan_fleet": ".planner",
    "scenario_from_dict": ".io.scenario",
    "scenario_roadmap": ".planner",
    "separation_report": ".fleet",
    "simulate": ".online.simulation",
    "solve_segments": ".model.edge_costs",
}

if TYPE_CHECKING:  # pragma: no cover - what the lazy names are, for type checkers
    from .errors import (
        AssignmentError,
        MemoryLimitError,
        OutsideDomainError,
        RoadmapMismatchError,
        ScenarioError,
        WindgraphError,
    )
    from .fleet import SeparatedPlan, SeparationError, deconflict, separation_report
    from .io.scenario import Scenario, load_scenario, scenario_from_dict
    from .model.barriers import Circle, HalfPlanes, Polygon
    from .model.controls import BoxControl, DiskControl
    from .model.costs import CustomCost, FuelCost, TimeCost
    from .model.edge_costs import edge_costs, solve_segments
    from .model.grid import Grid
    from .model.problem import Fleet, Problem
    from .model.wind import CallableWind, ExpressionWind, RotationWind, UniformWind
    from .offline.graph import Graph, build_graph
    from .offline.roadmap import Roadmap
    from .online.assignment import Assignment, assign
    from .online.guidance import FleetGuidance, GuidanceStatus
    from .online.reference import Reference
    from .online.simulation import Flight, SimulationResult, simulate
    from .online.stops import StopReason
    from .optimal import OptimalPath, optimal_path
    from .planner import FleetPlan, fly, plan_fleet, scenario_roadmap


#: Subpackages and modules reachable as attributes (``windgraph.optimal``) without import.
_SUBMODULES = ("fields", "fleet", "io", "model", "offline", "online", "optimal", "paper", "planner",
               "validation", "options", "errors", "cli")


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None and name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    if module is None:
        raise AttributeError(f"module 'windgraph' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # the next access is a plain lookup
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = [
    "Assignment",
    "AssignmentError",
    "BoxControl",
    "CallableWind",
    "Circle",
    "CustomCost",
    "DiskControl",
    "ExpressionWind",
    "Fleet",
    "FleetGuidance",
    "FleetPlan",
    "Flight",
    "FuelCost",
    "Graph",
    "Grid",
    "GuidanceStatus",
    "HalfPlanes",
    "MemoryLimitError",
    "OptimalPath",
    "OutsideDomainError",
    "Polygon",
    "Problem",
    "Reference",
    "Roadmap",
    "RoadmapMismatchError",
    "RotationWind",
    "Scenario",
    "ScenarioError",
    "SeparatedPlan",
    "SeparationError",
    "SimulationResult",
    "StopReason",
    "TimeCost",
    "UniformWind",
    "WindgraphError",
    "assign",
    "build_graph",
    "deconflict",
    "edge_costs",
    "fly",
    "load_scenario",
    "optimal_path",
    "plan_fleet",
    "scenario_from_dict",
    "scenario_roadmap",
    "separation_report",
    "simulate",
    "solve_segments",
]

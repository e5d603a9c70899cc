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
Errors
    Bad input raises a subclass of :class:`~windgraph.errors.WindgraphError`
    (a ``ValueError``) naming the field. Unreachable is a result (``inf``, ``-1``,
    ``arrived=False``), not an exception.

Main entry points
-----------------
load_scenario        read and validate a TOML scenario
Roadmap.build        the off-line part (graph + shortest paths)
build_graph          the directed graph alone (scipy sparse)
solve_segments       eq. 10 for arrays of segments (cost, duration, control)
"""

from .barriers import Circle, HalfPlanes, Polygon
from .controls import BoxControl, DiskControl
from .costs import CustomCost, FuelCost, TimeCost
from .edge_costs import edge_costs, solve_segments
from .errors import (
    AssignmentError,
    MemoryLimitError,
    OutsideDomainError,
    RoadmapMismatchError,
    ScenarioError,
    WindgraphError,
)
from .graph import Graph, build_graph
from .grid import Grid
from .problem import Fleet, Problem
from .roadmap import Roadmap
from .scenario import Scenario, load_scenario, scenario_from_dict
from .wind import CallableWind, ExpressionWind, RotationWind, UniformWind

__version__ = "0.1.0"

__all__ = [
    "AssignmentError",
    "BoxControl",
    "CallableWind",
    "Circle",
    "CustomCost",
    "DiskControl",
    "ExpressionWind",
    "Fleet",
    "FuelCost",
    "Graph",
    "Grid",
    "HalfPlanes",
    "MemoryLimitError",
    "OutsideDomainError",
    "Polygon",
    "Problem",
    "Roadmap",
    "RoadmapMismatchError",
    "RotationWind",
    "Scenario",
    "ScenarioError",
    "TimeCost",
    "UniformWind",
    "WindgraphError",
    "build_graph",
    "edge_costs",
    "load_scenario",
    "scenario_from_dict",
    "solve_segments",
]

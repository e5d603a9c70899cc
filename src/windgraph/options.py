"""The options of the public API and the command line, each written once.

Every string option is a ``Literal`` type with the tuple of its values (what an unknown
value is refused with, see :func:`windgraph.validation.check_choice`). This module
imports nothing, so the command line can build its parser (and answer ``--help``)
without loading numpy or scipy.
"""

from __future__ import annotations

from typing import Literal

#: Shortest-path methods of :meth:`windgraph.Roadmap.build` (``--method``).
ShortestPathMethod = Literal["dijkstra", "floyd-warshall", "implicit"]
SHORTEST_PATH_METHODS: tuple[str, ...] = ("dijkstra", "floyd-warshall", "implicit")

#: Target-assignment rules (``[fleet] assignment``, ``--assignment``).
AssignmentMethod = Literal["permutations", "hungarian", "bottleneck", "fixed"]
ASSIGNMENT_METHODS: tuple[str, ...] = ("permutations", "hungarian", "bottleneck", "fixed")

#: Deconfliction methods of :func:`windgraph.deconflict` (``plan_fleet(deconfliction=)``).
DeconflictMethod = Literal["prioritized", "pbs"]
DECONFLICT_METHODS: tuple[str, ...] = ("prioritized", "pbs")

#: Guidance laws of :class:`windgraph.FleetGuidance` (``--mode``).
GuidanceMode = Literal["waypoint", "nearest"]
GUIDANCE_MODES: tuple[str, ...] = ("waypoint", "nearest")

#: Backends of :func:`windgraph.fields.parallel.parallel_fields`.
Backend = Literal["auto", "numba", "scipy"]
BACKENDS: tuple[str, ...] = ("auto", "numba", "scipy")

#: Default ceiling of the memory a shortest-path computation may allocate (bytes).
DEFAULT_MEMORY_LIMIT = 4 * 2**30

#: The largest arrival tolerance, in mesh sizes ``s``: the paper stops a UAV within ``s``
#: of its target; a tolerance of many cells would end flights far from their targets
#: (a scenario's ``arrival_tolerance`` set to its written spacing is a little above the
#: mesh size when the bounds do not divide evenly).
MAX_ARRIVAL_MESHES = 2.0

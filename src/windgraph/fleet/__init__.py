"""Fleet separation: plans in which no two UAVs come closer than a safe distance.

* :mod:`~windgraph.fleet.separation`: exact continuous closest approach of
  piecewise-linear trajectories (planned or flown), per UAV and for the fleet.
* :mod:`~windgraph.fleet.spacetime`: space-time search on the roadmap with safe
  intervals (SIPP) for one UAV among reserved trajectories.
* :mod:`~windgraph.fleet.deconfliction`: prioritised planning and priority-based search
  over that search; :func:`deconflict` returns a :class:`SeparatedPlan`.
* :mod:`~windgraph.fleet.flown`: the separation of a simulated fleet (per UAV and for the
  fleet) and its trajectories sampled at common times.
* :mod:`~windgraph.fleet.reactive`: the baseline, ORCA in flight on top of eq. 11.
* :mod:`~windgraph.fleet.plotting`: a separated plan's routes, holds and resolved
  conflicts.
"""

from .deconfliction import (
    DECONFLICT_METHODS,
    Hold,
    SeparatedPlan,
    SeparationError,
    UAVSchedule,
    deconflict,
)
from .separation import (
    Conflict,
    SeparationReport,
    common_samples,
    pair_closest_approach,
    sampled_separation_report,
    segment_closest_approach,
    separation_report,
)

__all__ = [
    "DECONFLICT_METHODS", "Conflict", "Hold", "SeparatedPlan", "SeparationError",
    "SeparationReport", "UAVSchedule", "common_samples", "deconflict",
    "pair_closest_approach", "sampled_separation_report", "segment_closest_approach",
    "separation_report",
]

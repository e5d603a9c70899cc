"""Fleet separation: plans in which no two UAVs come closer than a safe distance.

* :mod:`~windgraph.fleet.separation`: exact continuous closest approach of
  piecewise-linear trajectories (planned or flown), per UAV and for the fleet.
* :mod:`~windgraph.fleet.spacetime`: space-time search on the roadmap with safe
  intervals (SIPP) for one UAV among reserved trajectories.
* :mod:`~windgraph.fleet.deconfliction`: prioritised planning and priority-based search
  over that search; :func:`deconflict` returns a :class:`SeparatedPlan`.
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

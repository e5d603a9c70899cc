"""Refinement: from the graph's route to the continuous optimum (issue 8).

refine_path     refine one (start, target) pair into a :class:`RefinedPath`
refine_pairs    refine (UAV, target) pairs; the refined cost matrix for the assignment
RefineOptions   settings (method, chain resolution, tolerances, iteration limits)
RefinedPath     times, positions, controls, cost, graph cost, status and reason
RefineStatus    REFINED, FALLBACK (graph path kept) or UNREACHABLE
RefineReason    why a fallback happened
SeedKind        which starting chain the path grew from

The graph answers the global question (which way round each barrier, which target for
which UAV) and is poor at the local one: its lattice has few directions. The refinement
takes the graph's path as a seed and optimises it as a continuous trajectory:

* an **elastic chain** of free waypoints whose legs are costed by eq. 10's closed form
  with the midpoint wind (:mod:`~windgraph.refine.chain`), the midpoint-rule quadrature of
  the trajectory's cost, which converges to the continuous optimum as the legs shrink;
* as an NLP in the waypoints and the legs' durations (:mod:`~windgraph.refine.nlp`;
  equivalently a direct collocation of ``p' = w(p) + u`` with the implicit midpoint
  rule and free final time), smooth where the reduced eq. 10 cost has kinks;
* minimised coarse to fine (legs doubled per level, :mod:`~windgraph.refine.solver`)
  by IPOPT through CasADi (:mod:`~windgraph.refine.collocation`, the ``refine`` extra)
  or by scipy's SLSQP with analytic gradients, the domain as bounds and no-crossing rows
  that keep each leg beyond a supporting line of each convex barrier piece
  (:mod:`~windgraph.refine.constraints`): the seed's homotopy class is kept;
* for fuel, also from drift-with-the-wind seeds (:mod:`~windgraph.refine.seeds`);
* the seeds in turn, until one reaches the pair's certified lower bound where the wind
  gives one in closed form (:mod:`~windgraph.refine.bounds`; the bound with the
  barriers, which also keeps pairs out of the screening, is reported as
  :attr:`RefinedPath.lower_bound`).

The result is checked on a dense sampling (:func:`windgraph.optimal.path_violation`);
a refinement that fails or costs more than the graph path falls back to it, saying why.
See ``docs/numerics.md``, section "Refinement".
"""

from .api import refine_pairs, refine_path
from .types import (
    REFINE_METHODS,
    RefinedPairs,
    RefinedPath,
    RefineMethod,
    RefineOptions,
    RefineReason,
    RefineStatus,
    SeedKind,
)

__all__ = [
    "REFINE_METHODS",
    "RefineMethod",
    "RefineOptions",
    "RefineReason",
    "RefineStatus",
    "RefinedPairs",
    "RefinedPath",
    "SeedKind",
    "refine_pairs",
    "refine_path",
]

"""refine_path and refine_pairs: the refinement stage between the roadmap and the flight."""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Iterable
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import FuelCost, TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..optimal import FEASIBILITY_RTOL, path_violation
from ..validation import (
    as_point,
    as_point_list,
    check_count,
    check_flag,
    check_type,
)
from . import solver
from .bounds import lower_bound, reaches_bound, route_bound
from .chain import chain_cost
from .constraints import convex_pieces
from .pool import PairPool, PairTask
from .seeds import (
    SIMPLIFY_RTOL,
    connected_seed,
    drift_seeds,
    graph_seed,
    simplify,
    visibility_seed,
)
from .solver import (
    ChainResult,
    _clear,
    flight_miss_ratio,
    levels_converged,
    optimise_chain,
    self_converged,
    subdivide,
)
from .types import (
    RefinedPairs,
    RefinedPath,
    RefineOptions,
    RefineReason,
    RefineStatus,
    SeedKind,
)

#: Seeds whose chain costs more than this fraction above the cheapest seed's are dropped.
SEED_RTOL = 0.05
#: Screening of refine_pairs: a pair is refined to the full resolution when some
#: assignment using it costs (on the coarse refined costs) within this fraction of the best.
SCREEN_RTOL = 0.005
#: A refined chain more than this fraction below its pair's certified lower bound
#: (:func:`~windgraph.refine.bounds.route_bound`, which holds for trajectories, not for
#: eq. 10's legs) is mispriced: long chords priced by their midpoint winds. Such a chain is
#: optimised again with every leg's turn bounded (:data:`~windgraph.refine.solver.LEG_TURN_CAP`),
#: and falls back if it is still below (the same 0.1 % the refinement's accuracy aims at).
BOUND_MISPRICE_RTOL = 1e-3
#: Screening: a pair refined but not in full may fall, refined in full, by this many
#: times the largest fraction by which the pairs refined in full fell from their first
#: level (:func:`_hopes`), never below its route bound.
COARSE_DROP_FACTOR = 2.0
#: Screening needs one assignment solve per pair; above this many pairs it is skipped.
SCREEN_MAX_PAIRS = 400


def _unsupported(problem: Problem) -> str | None:
    """Why the chain NLP cannot refine ``problem`` (its cost or control set), or ``None``."""
    if not isinstance(problem.cost, TimeCost | FuelCost):
        return "refinement needs a time or fuel cost"
    if axis_limits_of(problem.control) is None and radial_limit_of(problem.control) is None:
        return "refinement needs a box or disk control"
    return None


def _trajectory(problem: Problem, x: NDArray[np.float64]):
    """Times (K,), controls (K - 1, 2) and total cost of the polyline ``x`` (K, 2).

    Zero-length legs are dropped first (they cost nothing and have no control).
    """
    keep = np.ones(len(x), dtype=bool)
    keep[1:] = np.any(np.diff(x, axis=0) != 0, axis=1)
    keep[-1] = True
    if len(x) > 1 and np.all(x[-1] == x[-2]):
        keep[-2] = False
    x = x[keep]
    if len(x) < 2:
        return x, np.zeros(1), np.zeros((0, 2)), 0.0
    d = np.diff(x, axis=0)
    mid = 0.5 * (x[:-1] + x[1:])
    sol = solve_segments_unchecked(d, problem.wind(mid), problem.control, problem.cost, mid)
    times = np.concatenate([[0.0], np.cumsum(sol.duration)])
    return x, times, sol.control, float(np.sum(sol.cost))


def _path(problem: Problem, x, *, graph_cost: float, seed_cost: float,
          status: RefineStatus, reason: RefineReason | None, seed: SeedKind | None,
          segments: int, method: str, t0: float,
          levels: tuple[tuple[int, float], ...] = (), converged: bool = False,
          stopped: RefineReason | None = None, solvers: tuple[str, ...] = (),
          bound: float | None = None) -> RefinedPath:
    """The path ``x`` as a :class:`RefinedPath`; ``bound``: the route bound of its ends,
    when known already."""
    x, times, controls, cost = _trajectory(problem, x)
    if bound is None:
        bound = route_bound(problem, x[0], x[-1])
    # never above the path's own cost: in a wind as fast as the UAV, an end on the edge
    # of the reachable cone is reachable or not by a rounding (and a chain's long chord
    # can pass a barrier's corner nearer a rotation's centre than the route bound allows)
    bound = min(bound, cost)
    return RefinedPath(times=times, positions=x, controls=controls, cost=cost,
                       graph_cost=graph_cost, status=status, reason=reason,
                       seed_cost=seed_cost, seed=seed, segments=segments, method=method,
                       seconds=time.perf_counter() - t0, levels=levels, converged=converged,
                       stopped=stopped, solvers=solvers, lower_bound=bound)


def _grow(problem: Problem, pieces, seed: NDArray[np.float64], kind: SeedKind, start,
          target, options: RefineOptions, backend: str, extent: float,
          turn_cap: float | None = None, ceiling: float = math.inf
          ) -> tuple[SeedKind, ChainResult] | RefineReason:
    """Optimise the seeds coarse to fine: ``seed`` (of ``kind``: the graph path's), (fuel)
    the drift paths' and, where it costs as little, the visibility graph's.

    Every seed within :data:`SEED_RTOL` of the cheapest gets the coarsest level, in that
    order, until one reaches the pair's certified lower bound (within ``options.rtol``,
    :mod:`~windgraph.refine.bounds`: no other seed can do better); the best result goes
    on to the finer ones. Returns the seed's kind and the chain, or the reason of the
    first failure when every seed's NLP failed. ``turn_cap``, ``ceiling``: as for
    :func:`~windgraph.refine.solver.optimise_chain`.
    """
    def coarse(path: NDArray[np.float64]) -> NDArray[np.float64]:
        # few enough legs for the coarsest level (the tolerance doubles until they fit)
        tol = SIMPLIFY_RTOL * extent
        out = simplify(problem, path, tol)
        for _ in range(8):
            if len(out) - 1 <= options.initial_segments:
                break
            tol *= 2.0
            out = simplify(problem, path, tol)
        return out

    seeds: list[tuple[SeedKind, NDArray[np.float64]]] = [(kind, coarse(seed))]
    use_drift = (isinstance(problem.cost, FuelCost) if options.drift_seeds is None
                 else options.drift_seeds)
    if use_drift:
        seeds += [(SeedKind.DRIFT, coarse(path))
                  for path in drift_seeds(problem, start, target, options.drift_samples)]
    if len(seeds) > 1:  # only distinct seeds near the cheapest are worth an NLP
        seeds = _distinct(seeds)
        costs = [chain_cost(chain, problem.wind, problem.control, problem.cost)
                 for _, chain in seeds]
        cheapest = min(costs)
        seeds = [seed_ for seed_, c in zip(seeds, costs, strict=True)
                 if c <= cheapest * (1.0 + SEED_RTOL)]
    if problem.barriers and kind is not SeedKind.VISIBILITY:  # the other side of a
        corners = visibility_seed(problem, start, target)  # barrier (see visibility_seed)
        if corners is not None:
            # costed, as the others are here, as the chains their first NLPs start from
            # (a long leg's midpoint wind says little of the wind along it)
            def start_cost(chain: NDArray[np.float64]) -> float:
                return chain_cost(subdivide(chain, options.initial_segments), problem.wind,
                                  problem.control, problem.cost)

            if start_cost(corners) <= min(start_cost(chain) for _, chain in seeds) * (
                    1.0 + SEED_RTOL):
                seeds = _distinct([*seeds, (SeedKind.VISIBILITY, corners)])
    results: list[tuple[SeedKind, ChainResult]] = []
    failures: list[RefineReason] = []
    bound = lower_bound(problem, start, target)
    for kind, chain in seeds:  # the coarsest level of every seed (until one is optimal)
        result = optimise_chain(problem, pieces, chain, options, backend,
                                max_levels=1 if len(seeds) > 1 else None, turn_cap=turn_cap,
                                ceiling=ceiling)
        if result.reason is not None:
            failures.append(result.reason)
        else:
            results.append((kind, result))
            if reaches_bound(result.cost, bound, options.rtol):
                break
    if not results:
        return failures[0]
    kind, best = min(results, key=lambda item: item[1].cost)
    if len(seeds) > 1 and not self_converged(np.inf, best.levels, options,
                                             backend):  # the best seed, coarse to fine
        best = optimise_chain(problem, pieces, best.vertices, options, backend, resume=best,
                              turn_cap=turn_cap, ceiling=ceiling)
    return kind, best


def _distinct(seeds: list[tuple[SeedKind, NDArray[np.float64]]]
              ) -> list[tuple[SeedKind, NDArray[np.float64]]]:
    """The seeds without repeats: two chains with the same vertices give the same NLP
    (the first one's kind is kept)."""
    out: list[tuple[SeedKind, NDArray[np.float64]]] = []
    for kind, chain in seeds:
        if not any(other.shape == chain.shape and np.array_equal(other, chain)
                   for _, other in out):
            out.append((kind, chain))
    return out


def _backend(options: RefineOptions) -> str:
    """The NLP solver: ``"casadi"`` (IPOPT) or ``"slsqp"``."""
    if options.method == "casadi":
        return "casadi"
    if options.method == "auto":
        from .collocation import casadi_available

        return "casadi" if casadi_available() else "slsqp"
    return "slsqp"


def refine_path(
    problem: Problem,
    roadmap: Roadmap,
    start: ArrayLike,
    target: ArrayLike,
    *,
    options: RefineOptions | None = None,
    _resume: RefinedPath | None = None,
    _screening: bool = False,
    _ceiling: float = math.inf,
) -> RefinedPath:
    """Refine the graph's path from ``start`` to ``target`` into a near-optimal trajectory.

    The roadmap's node path (start's nearest node to the target's node, with the exact
    ends) seeds an elastic chain of eq. 10 legs that is optimised coarse to fine, in the
    seed's homotopy class, never entering a barrier nor leaving the domain (see
    :mod:`windgraph.refine`). For fuel, drift-with-the-wind paths are tried as seeds too,
    and, where barriers are, the visibility graph's path round their corners when it costs
    as little (the other side of a barrier than the graph's route). If the optimisation
    fails, or its path is not clear on the dense check of
    :func:`~windgraph.optimal.path_violation`, or it costs more than the graph path, the
    graph path is returned with ``status = FALLBACK`` and the reason. A pair the roadmap
    cannot join is refined from the visibility graph's path (``graph_cost`` inf), or is
    ``UNREACHABLE`` when there is none or its refinement fails.

    Parameters
    ----------
    problem : Problem
        Time or fuel cost, box or disk control, any wind and barriers.
    roadmap : Roadmap
        Built for ``problem``; must hold the field rooted at the target's nearest node.
    start, target : array_like, shape (2,)
        Length units, in the domain and outside every barrier.
    options : RefineOptions, optional

    Returns
    -------
    RefinedPath

    Raises
    ------
    OutsideDomainError, WindgraphError
        For an end outside the domain or inside a barrier, a target node that is not a
        root of the roadmap, or bad options.
    """
    t0 = time.perf_counter()
    check_type(problem, Problem, "problem")
    check_type(roadmap, Roadmap, "roadmap")
    options = RefineOptions() if options is None else options
    check_type(options, RefineOptions, "options")
    roadmap.check_matches(problem, unverifiable_ok=True)  # else another problem's costs
    start = as_point(start, "start")
    target = as_point(target, "target")
    problem.check_free(start, "start")
    problem.check_free(target, "target")
    grid = problem.grid
    start_node = int(grid.nearest_node(start))
    target_node = int(grid.nearest_node(target))
    graph_cost = float(roadmap.cost(start_node, target_node))
    if np.array_equal(start, target):  # nothing to fly (and no leg for an NLP)
        return RefinedPath(np.zeros(1), start[None].copy(), np.zeros((0, 2)), 0.0,
                           graph_cost, RefineStatus.REFINED, seed=SeedKind.GRAPH,
                           method="the start is the target: nothing to fly",
                           seconds=time.perf_counter() - t0, converged=True)
    if not math.isfinite(graph_cost):
        return _without_graph_path(problem, start, target, options, t0, _resume,
                                   _screening, _ceiling)
    seed = graph_seed(roadmap, start, target, start_node, target_node)
    seed_cost = chain_cost(seed, problem.wind, problem.control, problem.cost)

    def fallback(reason: RefineReason, why: str) -> RefinedPath:
        return _path(problem, seed, graph_cost=graph_cost, seed_cost=seed_cost,
                     status=RefineStatus.FALLBACK, reason=reason, seed=None, segments=0,
                     method=f"graph path kept: {why}", t0=t0)

    if not (math.isfinite(seed_cost) and _clear(problem, seed)):
        # an exact end's leg to its nearest node crosses a barrier: join the ends to nodes
        # they can see instead
        joined = connected_seed(problem, roadmap, start, target, target_node)
        if joined is not None:
            seed = joined
            seed_cost = chain_cost(seed, problem.wind, problem.control, problem.cost)
    if not (math.isfinite(seed_cost) and _clear(problem, seed)):
        # no graph path joins the exact ends (in a wind near the UAV's speed, a target
        # just upwind of its node cannot be reached from it, nor from the nodes the graph
        # path passes): refined from the visibility graph's path, as a pair the roadmap
        # cannot join is, when there is one
        why = ("the graph path with the exact ends crosses a barrier or has a leg no "
               "admissible control can fly")
        refined_ = _without_graph_path(problem, start, target, options, t0, _resume,
                                       _screening, _ceiling, graph_cost=graph_cost, why=why)
        if refined_.status is not RefineStatus.UNREACHABLE:
            return refined_
        return fallback(RefineReason.SEED_INFEASIBLE, why)
    unsupported = _unsupported(problem)
    if unsupported is not None:
        return fallback(RefineReason.UNSUPPORTED, unsupported)
    refined = _refine_seed(problem, seed, SeedKind.GRAPH, start, target, options,
                           graph_cost, seed_cost, t0, _resume, _screening, _ceiling)
    if isinstance(refined, RefinedPath):
        return refined
    return fallback(*refined)


def _refine_seed(problem: Problem, seed: NDArray[np.float64], kind: SeedKind,
                 start: NDArray[np.float64], target: NDArray[np.float64],
                 options: RefineOptions, graph_cost: float, seed_cost: float, t0: float,
                 resume: RefinedPath | None = None, screening: bool = False,
                 ceiling: float = math.inf) -> RefinedPath | tuple[RefineReason, str]:
    """The refinement of the clear chain ``seed`` (of ``kind``, costing ``seed_cost``;
    :func:`_grow` adds the other seeds), or why it failed: ``(reason, prose)``.

    ``screening``: the coarse pass of :func:`refine_pairs`, whose chains are not flown
    (a coarse chain's long drifts are often mispriced, and the finer levels mend them),
    so its legs' flights are not checked (:attr:`RefineReason.MISPRICED`). ``ceiling``:
    the levels stop at the first that costs more (no assignment near the best uses the
    pair then, :func:`refine_pairs`), and that chain is neither flown (a mispriced chain
    costs more still) nor compared with the graph path: it is returned with ``stopped``
    :attr:`RefineReason.RULED_OUT`. Only where the seed costs more too: else the graph
    path, a fallback, could be under the ceiling."""
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    pieces = convex_pieces(problem)
    backend = _backend(options)
    if not seed_cost > ceiling:  # its graph path (a fallback) is no dearer: never ruled out
        ceiling = math.inf

    def optimise(turn_cap: float | None) -> tuple[SeedKind, ChainResult] | RefineReason:
        if (turn_cap is None and resume is not None
                and resume.status is RefineStatus.REFINED and resume.seed):
            # go on from a coarser refinement of this pair (refine_pairs' screening)
            prior = ChainResult(resume.positions, resume.cost, None, resume.levels, 0,
                                solvers=resume.solvers)
            return resume.seed, optimise_chain(problem, pieces, prior.vertices, options,
                                               backend, resume=prior, ceiling=ceiling)
        # with a turn cap, from every seed again (the screening's coarse chain, unbounded,
        # is a poor start: a pair refined alone found 9.88 where it fell back at 64.9)
        return _grow(problem, pieces, seed, kind, start, target, options, backend, extent,
                     turn_cap, ceiling if turn_cap is None else math.inf)

    grown = optimise(None)
    mispriced = None
    bound = route_bound(problem, start, target)
    if (not isinstance(grown, RefineReason) and grown[1].reason is None and not screening
            and grown[1].cost <= ceiling):
        first = grown[1].vertices
        ratio = flight_miss_ratio(problem, first)
        if ratio > solver.FLIGHT_MISS_RTOL or _below(grown[1].cost, bound):
            # see solver.LEG_TURN_CAP (a chain below the pair's certified bound is
            # mispriced: no trajectory costs that little)
            mispriced = (ratio, grown[1].cost)
            grown = optimise(solver.LEG_TURN_CAP)
    if isinstance(grown, RefineReason):
        return grown, f"the chain's NLP solve did not converge ({grown.value})"
    kind, best = grown
    if best.reason is not None:
        return best.reason, f"the chain's NLP solve did not converge ({best.reason.value})"
    from .collocation import symbolic_wind

    names = {"slsqp": "SLSQP", "casadi": "IPOPT (CasADi)" if symbolic_wind(problem.wind)
             else "IPOPT (CasADi), the wind expanded about the chain"}
    # the solvers of the levels, in the order first used
    used = dict.fromkeys(best.solvers or solver.level_solvers(problem, backend)[:1])
    solver_name = ", then ".join(names[name] for name in used)
    method = (f"elastic chain of eq. 10 legs ({solver_name}), {len(best.vertices) - 1} legs, "
              f"seed: {kind.value}; levels (legs, cost): "
              + ", ".join(f"({n}, {c:.6g})" for n, c in best.levels))
    if best.stopped is not None:
        method += (f"; the NLP at {len(best.vertices) - 1} legs did not converge "
                   f"({best.stopped.value}): the path is the last level's chain split "
                   "(the cheapest of its splits)")
    # the levels cut short by the ceiling (refine_pairs)
    ruled_out = (best.cost > ceiling and best.stopped is None
                 and not levels_converged(best.levels, options))
    if ruled_out:
        method += (f"; stopped at {len(best.vertices) - 1} legs: at this cost no assignment "
                   "near the best uses the pair")
    if mispriced is not None:
        why = (f"a leg's own flight missed its end by {mispriced[0]:.3g} of the leg"
               if mispriced[0] > solver.FLIGHT_MISS_RTOL else
               f"below the pair's certified lower bound {bound:.6g}")
        method += (f"; every leg's turn by the wind's gradient bounded by "
                   f"{solver.LEG_TURN_CAP:g} rad (unbounded, {why}, at an estimate of "
                   f"{mispriced[1]:.6g})")
    x = best.vertices
    violation = path_violation(x, bounds, problem.barriers)
    if violation > FEASIBILITY_RTOL * extent:
        return (RefineReason.CONSTRAINT_VIOLATION,
                f"the refined path leaves the domain or enters a barrier by {violation:.3g}")
    miss = 0.0 if screening or mispriced is None else flight_miss_ratio(problem, x)
    if miss > solver.FLIGHT_MISS_RTOL:
        return (RefineReason.MISPRICED,
                f"a leg's own flight misses its end by {miss:.3g} of the leg: eq. 10's "
                "midpoint wind misprices the refined path in this wind")
    if mispriced is not None and _below(best.cost, bound):
        return (RefineReason.MISPRICED,
                f"the refined path's estimate {best.cost:.6g} is below the pair's certified "
                f"lower bound {bound:.6g}: eq. 10's midpoint wind misprices it in this wind")
    refined = _path(problem, x, graph_cost=graph_cost, seed_cost=seed_cost,
                    status=RefineStatus.REFINED, reason=None, seed=kind,
                    segments=len(x) - 1, method=method, t0=t0, levels=best.levels,
                    converged=(best.stopped is None and not ruled_out
                               and levels_converged(best.levels, options)),
                    stopped=RefineReason.RULED_OUT if ruled_out else best.stopped,
                    solvers=best.solvers, bound=bound)
    if not refined.cost <= seed_cost and not ruled_out:
        # compared at one resolution: the seed's legs cut as the refined chain's are (a
        # seed's long legs priced by their midpoint winds can look cheaper than it flies:
        # in a tailwind oscillating along the route, 14.36 against 15.00 cut into 512)
        at_resolution = chain_cost(subdivide(seed, refined.segments), problem.wind,
                                   problem.control, problem.cost)
        if not refined.cost <= at_resolution:
            digits = _digits_apart(refined.cost, seed_cost)
            cut = ("" if at_resolution == seed_cost else
                   f", {at_resolution:.{digits}g} with its legs cut into {refined.segments}")
            return (RefineReason.NOT_BETTER,
                    f"the refined path costs {refined.cost:.{digits}g} > "
                    f"{seed_cost:.{digits}g}{cut}")
    return refined


def _below(cost: float, bound: float) -> bool:
    """Whether a chain's ``cost`` is more than :data:`BOUND_MISPRICE_RTOL` below the pair's
    certified ``bound`` (:func:`~windgraph.refine.bounds.route_bound`): then it is
    mispriced, as no trajectory costs that little."""
    return cost < bound * (1.0 - BOUND_MISPRICE_RTOL)


def _digits_apart(a: float, b: float) -> int:
    """Significant digits (at least 6) that print ``a`` and ``b`` apart (17 at most):
    "costs 7.59907 > 7.59907" said nothing."""
    for digits in range(6, 17):
        if f"{a:.{digits}g}" != f"{b:.{digits}g}":
            return digits
    return 17


def _without_graph_path(problem: Problem, start: NDArray[np.float64],
                        target: NDArray[np.float64], options: RefineOptions, t0: float,
                        resume: RefinedPath | None = None, screening: bool = False,
                        ceiling: float = math.inf, *, graph_cost: float = math.inf,
                        why: str = "the roadmap has no path for this pair"
                        ) -> RefinedPath:
    """A pair the roadmap cannot join: refined from the visibility seed when one exists
    (the lattice's few directions can miss a route the wind allows: a wind faster than
    the UAV leaves a cone of headings, which a coarse stencil may not reach), going on
    from ``resume`` (a coarser refinement of it) when given; else
    :attr:`RefineStatus.UNREACHABLE`. Also a pair whose graph path (``graph_cost``,
    finite) cannot be joined to its exact ends (``why`` says so)."""
    seed = visibility_seed(problem, start, target) if _unsupported(problem) is None else None
    if seed is not None:
        seed_cost = chain_cost(seed, problem.wind, problem.control, problem.cost)
        refined = _refine_seed(problem, seed, SeedKind.VISIBILITY, start, target, options,
                               graph_cost, seed_cost, t0, resume, screening, ceiling)
        if isinstance(refined, RefinedPath):
            return refined
        reason, prose = refined
        if reason is RefineReason.NOT_BETTER or (  # the seed is clear and flyable: kept
                reason is RefineReason.MISPRICED
                and flight_miss_ratio(problem, seed) <= solver.FLIGHT_MISS_RTOL):
            return _path(problem, seed, graph_cost=graph_cost, seed_cost=seed_cost,
                         status=RefineStatus.FALLBACK, reason=reason,
                         seed=SeedKind.VISIBILITY, segments=0,
                         method=f"{why}; visibility graph's path kept: {prose}", t0=t0)
        why += f", and the refinement of the visibility graph's path failed: {prose}"
    return RefinedPath(np.zeros(1), start[None].copy(), np.zeros((0, 2)), math.inf,
                       graph_cost, RefineStatus.UNREACHABLE, method=why,
                       seconds=time.perf_counter() - t0,
                       lower_bound=route_bound(problem, start, target))


def refine_pairs(
    problem: Problem,
    roadmap: Roadmap,
    starts: ArrayLike,
    targets: ArrayLike,
    *,
    pairs: Iterable[tuple[int, int]] | None = None,
    options: RefineOptions | None = None,
    screen: bool = True,
    workers: int | None = None,
) -> RefinedPairs:
    """Refine (UAV, target) pairs and return the refined cost matrix.

    With ``screen`` (default), every pair is first refined at the coarsest level only
    (``initial_segments`` legs); then the pairs that some assignment within
    :data:`SCREEN_RTOL` of the best (by the summed coarse costs) uses are refined to the
    full resolution, and this repeats until every pair that such an assignment uses (on the
    costs as refined so far) is refined in full: the assignment is always made on fully
    refined pairs (a pair refined in full stops at the first level whose cost keeps it
    out of every such assignment, and goes on should it come back into one). The coarse
    level is mostly within a few 0.1 % of the finest; as it may fall further, a pair not
    yet refined in full stands in, there, at the least it may reach (:func:`_hopes`), so a
    pair left coarse is not in an assignment near the best; its entry is its coarse refined cost
    (its :attr:`RefinedPath.segments` says so). Where the pairs have certified lower
    bounds (:func:`~windgraph.refine.bounds.route_bound`), those that the bounds keep out
    of every assignment near the bounds' sum over the graph's assignment are screened only
    if an assignment near the best uses them once the others are
    (:attr:`RefinedPairs.bounded` names those never refined). The first round in full
    also refines the pairs (not put off) of the assignments within :data:`SCREEN_RTOL` of
    the best on the graph's costs (where a coarse chain is priced low, the assignment
    often ends there: one round instead of two). Screening needs one assignment solve per
    pair and is skipped above :data:`SCREEN_MAX_PAIRS` pairs. With it, a chain whose legs
    do not resolve the wind (see ``RefineOptions.resolve_segments``) goes on beyond
    ``max_segments`` legs only where such an assignment still uses it once every pair is
    refined in full, or where its cost fell at its last doubling (the levels beyond cost
    seconds a pair in fuel).

    Parameters
    ----------
    problem : Problem
    roadmap : Roadmap
        Must hold the fields rooted at every target's nearest node.
    starts : array_like, shape (M, 2)
    targets : array_like, shape (T, 2)
    pairs : iterable of (int, int), optional
        ``(i, k)``: UAV ``i`` to target ``k``; default every pair (the assignment may use
        any of them; a pair the roadmap cannot join is refined from the visibility seed,
        see :func:`refine_path`).
    options : RefineOptions, optional
    screen : bool
        Refine only the pairs the assignment could use to the full resolution.
    workers : int, optional
        Processes to refine the pairs in (:mod:`windgraph.refine.pool`); ``None`` (the
        default) for every CPU this process may run on, 1 to refine them here in turn.
        The result is the same to the bit for any number.

    Returns
    -------
    RefinedPairs
        ``cost_matrix[i, k]`` is the refined cost (``inf`` where unreachable or left out);
        assigning on it finds the assignment that is optimal for the refined costs.
    """
    t0 = time.perf_counter()
    check_type(problem, Problem, "problem")
    check_type(roadmap, Roadmap, "roadmap")
    options = RefineOptions() if options is None else options
    check_type(options, RefineOptions, "options")
    if workers is not None:
        workers = check_count(workers, "workers")
    check_flag(screen, "screen")
    roadmap.check_matches(problem, unverifiable_ok=True)
    s = as_point_list(starts, "starts")
    t = as_point_list(targets, "targets")
    grid = problem.grid
    graph = np.asarray(roadmap.cost(grid.nearest_node(s)[:, None],
                                    grid.nearest_node(t)[None, :]), dtype=float)
    if pairs is None:
        chosen = [(i, k) for i in range(len(s)) for k in range(len(t))]
    else:
        chosen = []
        for pair in pairs:
            try:
                if any(isinstance(v, bool) for v in pair):
                    raise TypeError
                i, k = (operator.index(v) for v in pair)
            except (TypeError, ValueError):
                raise WindgraphError(f"pairs: {pair!r} is not a (UAV, target) pair of two "
                                     "integers") from None
            if not (0 <= i < len(s) and 0 <= k < len(t)):
                raise WindgraphError(f"pairs: ({i}, {k}) is not a (UAV, target) pair of "
                                     f"{len(s)} UAVs and {len(t)} targets")
            chosen.append((i, k))
    for name, points, used in (("starts", s, {i for i, _ in chosen}),
                               ("targets", t, {k for _, k in chosen})):
        for j in sorted(used):  # named by their row (refine_path says "start")
            problem.check_free(points[j], f"{name}[{j}]")
    costs = np.full(graph.shape, np.inf)
    paths: dict[tuple[int, int], RefinedPath] = {}
    screened = screen and 1 < len(chosen) <= SCREEN_MAX_PAIRS and (
        options.max_segments > options.initial_segments)
    first = (replace(options, max_segments=options.initial_segments) if screened
             else options)
    # in full: to max_segments legs, and beyond (resolve_segments) only for the pairs that
    # an assignment near the best still uses then
    full = replace(options, resolve_segments=options.max_segments) if screened else options
    done: set[tuple[int, int]] = set()  # pairs refined in full
    resolved: set[tuple[int, int]] = set()  # and those gone on beyond max_segments

    def run(tasks: list[PairTask]) -> None:
        for task, path in zip(tasks, pool.map(tasks), strict=True):
            paths[(task.uav, task.target)] = path
            costs[task.uav, task.target] = path.cost

    graph_only = _only(graph, chosen)
    graph_least = _least_sum(graph_only)
    # the pairs' route bounds (refine.bounds), for the deferral and the rounds in full
    floors = np.full(graph.shape, np.inf)
    if screened:
        for i, k in chosen:
            floors[i, k] = route_bound(problem, s[i], t[k])
    deferred = (_deferred_pairs(floors, chosen, graph_only)
                if screened and math.isfinite(graph_least) else {})
    with PairPool(problem, roadmap, s, t, workers, options) as pool:
        run([PairTask(i, k, first, screening=screened)  # one NLP per pair
             for i, k in chosen if (i, k) not in deferred])
        for (i, k), bound in deferred.items():  # their bounds stand in for their costs
            costs[i, k] = bound
        # and those an assignment near the best still uses are screened after all (each
        # screening can raise the best)
        while later := [p for p in _plausible_pairs(costs, chosen)
                        if p in deferred and p not in paths]:
            run([PairTask(i, k, first, screening=True) for i, k in later])
        if screened:
            # refining a pair changes its cost, and with it the assignments near the best:
            # repeat until every pair such an assignment uses is refined in full, and
            # beyond max_segments where its legs do not resolve the wind; so is a pair no
            # such assignment uses whose cost fell at its last doubling (it may fall on
            # into one). One whose cost rose is left: chains whose legs do not resolve the
            # wind price it too low and rise as they do (the paper's fuel s = 4/3 fleet:
            # UAV 1 to target 3, 37.8, 51.7 and 53.1 at 16 to 64 legs, 52.8 at 512 in 30 s)
            # the first round in full also takes the pairs of the assignments near the
            # best on the graph's costs: where a coarse chain is priced low (a drift leg
            # its midpoint wind misjudges), the assignment often ends there, and would
            # take a round of its own (the paper's fuel s = 1 fleet: UAV 1 to target 3,
            # 40.2 at 16 legs, 52.7 in full, sent the diagonal to a third round)
            likely = (_plausible_pairs(graph_only, chosen) if math.isfinite(graph_least)
                      else [])
            tried: set[tuple[int, int]] = set()  # given a refinement in full
            while plausible := _plausible_pairs(
                    hopes := _hopes(costs, floors, paths, done, tried), chosen):
                if todo := [p for p in plausible if p not in done]:
                    # a pair stops at the first level whose cost rules it out (the others
                    # as they are); it goes on should an assignment near the best use it
                    ceilings = dict(zip(todo, _ceilings(hopes, todo), strict=True))
                    # (not a pair put off: its bound keeps it out of them)
                    todo += [p for p in likely if p not in done and p not in todo and (
                        p not in deferred or p in paths) and (
                        p not in paths or paths[p].status is not RefineStatus.UNREACHABLE)]
                    likely = []
                    # (a deferred pair its bound no longer rules out: from its seeds)
                    run([PairTask(i, k, full, paths.get((i, k)),
                                  ceiling=ceilings.get((i, k), math.inf)) for i, k in todo])
                    tried.update(todo)
                    done.update(p for p in todo
                                if paths[p].stopped is not RefineReason.RULED_OUT)
                elif todo := [p for p in sorted(done - resolved)
                              if _resolves_further(paths[p], options, problem)
                              and (p in plausible or _fell(paths[p]))]:
                    run([PairTask(i, k, options, paths[(i, k)]) for i, k in todo])
                    resolved.update(todo)
                else:
                    break
    coarse = frozenset(pair for pair in chosen if pair not in done and pair in paths
                       and paths[pair].status is not RefineStatus.UNREACHABLE
                       ) if screened else frozenset()
    bounded = frozenset(pair for pair in deferred if pair not in paths)
    return RefinedPairs(costs, graph, paths, time.perf_counter() - t0, coarse, bounded)


def _hopes(costs: NDArray[np.float64], floors: NDArray[np.float64],
           paths: dict[tuple[int, int], RefinedPath], done: set[tuple[int, int]],
           tried: set[tuple[int, int]]) -> NDArray[np.float64]:
    """``costs`` (M, T) with each pair screened but not yet refined in full (not in
    ``tried``) at the least its full refinement may reach: it may fall
    :data:`COARSE_DROP_FACTOR` times as much, from its first level, as the pairs refined in
    full (``done``) fell from theirs, never below its route bound (``floors`` (M, T)). A
    pair stopped by its ceiling is tried: as it is (so every pair is hoped for once at
    most, and the rounds end). A coarse chain can cost more than the finer ones:
    40.80 at 16 legs, 39.09 at 512, round a wedge and a square in the rotation (others of
    that fleet fell by up to 0.67 %), which kept the pair out of the optimal assignment
    (0.56 % dearer) where its coarse cost stood in for it."""
    falls = [1.0 - paths[p].cost / paths[p].levels[0][1] for p in done
             if paths[p].levels and paths[p].levels[0][1] > 0.0]
    drop = min(COARSE_DROP_FACTOR * max([0.0, *falls]), 1.0)
    hopes = costs.copy()
    if drop == 0.0:
        return hopes
    for pair, path in paths.items():
        if pair in tried or path.status is RefineStatus.UNREACHABLE:
            continue
        hopes[pair] = min(costs[pair], max(floors[pair], costs[pair] * (1.0 - drop)))
    return hopes


def _deferred_pairs(floors: NDArray[np.float64], chosen: list[tuple[int, int]],
                    graph: NDArray[np.float64]) -> dict[tuple[int, int], float]:
    """The pairs of ``chosen`` that :func:`refine_pairs` screens only if need be, with their
    bounds: those whose certified lower bounds (``floors`` (M, T),
    :func:`~windgraph.refine.bounds.route_bound`, with the other pairs' bounds) put every
    assignment using them more than
    :data:`SCREEN_RTOL` above the
    bounds' sum over the graph's assignment (least sum of ``graph`` (M, T), which must
    have one: the graph answers which target for which UAV well, and where its pairs meet
    no barrier their bounds are their costs). That sum is an estimate, not a bound: the
    pairs are only put off, and screened after all where an assignment near the best
    uses them once the others are screened (their bounds standing in for their costs)."""
    rows, cols = _assigned(_padded(graph))
    estimate = float(np.sum(floors[rows, cols]))
    if not 0 < estimate < math.inf:
        return {}
    near = set(_plausible_pairs(floors, chosen, least=estimate))
    return {pair: float(floors[pair]) for pair in chosen
            if pair not in near and 0 < floors[pair] < math.inf}


def _resolves_further(path: RefinedPath, options: RefineOptions, problem: Problem) -> bool:
    """Whether the refined ``path``, stopped at ``max_segments`` legs, goes on with
    ``options`` because its legs do not resolve the wind (:func:`solver.segment_cap`)."""
    if path.status is not RefineStatus.REFINED or path.stopped is not None or len(
            path.levels) < 2:
        return False
    return not self_converged(path.levels[-2][1], path.levels, options, _backend(options),
                              solver.resolve_floor(problem))


def _fell(path: RefinedPath) -> bool:
    """Whether the last doubling of ``path``'s legs lowered its cost."""
    return len(path.levels) > 1 and path.levels[-1][1] < path.levels[-2][1]


def prepare_solvers(problem: Problem, options: RefineOptions,
                    sizes: Iterable[tuple[int, int, int]] = ()) -> None:
    """Build the IPOPT solvers that ``options`` starts every pair with (its first level,
    with the problem's barrier pieces) and those of ``sizes`` (``(legs, pieces,
    max_iterations)``, as :func:`~windgraph.refine.collocation.built_sizes` gives them)
    that ``options`` may use, where IPOPT solves the levels (see
    :func:`~windgraph.refine.collocation.build_solvers`). Where IPOPT only redoes a level
    SLSQP fails (time in a wind CasADi cannot express), only those of ``sizes``: the ones
    a worker needed before."""
    order = solver.level_solvers(problem, _backend(options))
    if "casadi" not in order or _unsupported(problem) is not None:
        return
    from .collocation import build_solvers

    def level(legs: int) -> bool:  # initial_segments 2^k (the first level doubles until
        # it has the seed's legs, which may be more than max_segments)
        ratio, rest = divmod(legs, options.initial_segments)
        return rest == 0 and ratio > 0 and ratio & (ratio - 1) == 0

    first = [(options.initial_segments, len(convex_pieces(problem)))] if (
        order[0] == "casadi") else []
    later = sorted((legs, pieces) for legs, pieces, iterations in sizes
                   if level(legs) and iterations == options.max_iterations)
    build_solvers(problem, [*first, *later], options.max_iterations)


def _only(matrix: NDArray[np.float64], pairs: list[tuple[int, int]]) -> NDArray[np.float64]:
    """``matrix`` (M, T) with ``inf`` outside ``pairs``."""
    out = np.full(matrix.shape, np.inf)
    for i, k in pairs:
        out[i, k] = matrix[i, k]
    return out


def _padded(costs: NDArray[np.float64]) -> NDArray[np.float64]:
    """``costs`` (M, T) with ``inf`` replaced by a cost above any assignment's sum."""
    big = 1e3 * (1.0 + float(np.max(costs[np.isfinite(costs)], initial=1.0))) * max(
        costs.shape)
    return np.where(np.isfinite(costs), costs, big)


def _assigned(matrix: NDArray[np.float64]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The least-sum assignment of the finite ``matrix`` (M, T): rows, columns."""
    from scipy.optimize import linear_sum_assignment

    if matrix.shape[0] == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    return linear_sum_assignment(matrix)


def _least_sum(costs: NDArray[np.float64]) -> float:
    """The least summed cost of an assignment of ``costs`` (M, T); ``inf`` where every
    assignment uses an absent (``inf``) entry."""
    rows, cols = _assigned(_padded(costs))
    return float(np.sum(costs[rows, cols]))


def _best_sum(matrix: NDArray[np.float64]) -> float:
    """The least summed cost of an assignment of the finite ``matrix`` (M, T)."""
    rows, cols = _assigned(matrix)
    return float(matrix[rows, cols].sum())


def _rest_sums(finite: NDArray[np.float64], pairs: list[tuple[int, int]]) -> list[float]:
    """For each pair ``(i, k)``, the least summed cost of the other UAVs and targets:
    ``finite`` (M, T) (:func:`_padded`) without row ``i`` and column ``k``."""
    return [_best_sum(np.delete(np.delete(finite, i, axis=0), k, axis=1)) for i, k in pairs]


def _ceilings(costs: NDArray[np.float64], pairs: list[tuple[int, int]]) -> list[float]:
    """For each pair, the cost above which no assignment within :data:`SCREEN_RTOL` of the
    least (``costs`` (M, T), the others' costs as they are) uses it."""
    finite = _padded(costs)
    top = _best_sum(finite) * (1.0 + SCREEN_RTOL)
    return [top - rest for rest in _rest_sums(finite, pairs)]


def _plausible_pairs(costs: NDArray[np.float64], chosen: list[tuple[int, int]],
                     least: float | None = None) -> list[tuple[int, int]]:
    """Pairs used by some assignment whose summed cost is within :data:`SCREEN_RTOL` of
    the least (``costs`` (M, T), ``inf`` where absent; one UAV per target), or of
    ``least`` when given."""
    finite = _padded(costs)
    top = (_best_sum(finite) if least is None else least) * (1.0 + SCREEN_RTOL)
    present = [(i, k) for i, k in chosen if np.isfinite(costs[i, k])]
    return [(i, k) for (i, k), rest in zip(present, _rest_sums(finite, present), strict=True)
            if costs[i, k] + rest <= top]

"""refine_path and refine_pairs: the refinement stage between the roadmap and the flight."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import OutsideDomainError, WindgraphError
from ..model.controls import BoxControl, DiskControl
from ..model.costs import FuelCost, TimeCost
from ..model.edge_costs import solve_segments
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..optimal import FEASIBILITY_RTOL, path_violation
from ..validation import as_points
from .chain import chain_cost
from .constraints import convex_pieces
from .seeds import SIMPLIFY_RTOL, drift_seeds, graph_seed, simplify
from .solver import ChainResult, _clear, optimise_chain
from .types import (
    RefinedPairs,
    RefinedPath,
    RefineOptions,
    RefineReason,
    RefineStatus,
    SeedKind,
)


def _point(value: ArrayLike, name: str) -> NDArray[np.float64]:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise WindgraphError(f"{name} must be two finite numbers, got {value!r}")
    return p


def _check_end(problem: Problem, point: NDArray[np.float64], name: str) -> None:
    if not problem.grid.contains(point):
        raise OutsideDomainError(f"{name} ({point[0]:g}, {point[1]:g}) is outside the domain "
                                 f"{problem.grid.bounds.tolist()}")
    if problem.blocked(point):
        raise WindgraphError(f"{name} ({point[0]:g}, {point[1]:g}) is inside a barrier")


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
    sol = solve_segments(d, problem.wind(mid), problem.control, problem.cost, mid)
    times = np.concatenate([[0.0], np.cumsum(sol.duration)])
    return x, times, sol.control, float(np.sum(sol.cost))


def _path(problem: Problem, x, *, graph_cost: float, seed_cost: float,
          status: RefineStatus, reason: RefineReason | None, seed: SeedKind | None,
          segments: int, method: str, t0: float) -> RefinedPath:
    x, times, controls, cost = _trajectory(problem, x)
    return RefinedPath(times=times, positions=x, controls=controls, cost=cost,
                       graph_cost=graph_cost, status=status, reason=reason,
                       seed_cost=seed_cost, seed=seed, segments=segments, method=method,
                       seconds=time.perf_counter() - t0)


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
) -> RefinedPath:
    """Refine the graph's path from ``start`` to ``target`` into a near-optimal trajectory.

    The roadmap's node path (start's nearest node to the target's node, with the exact
    ends) seeds an elastic chain of eq. 10 legs that is optimised coarse to fine, in the
    seed's homotopy class, never entering a barrier nor leaving the domain (see
    :mod:`windgraph.refine`). For fuel, drift-with-the-wind paths are tried as seeds too.
    If the optimisation fails, or its path is not clear on the dense check of
    :func:`~windgraph.optimal.path_violation`, or it costs more than the graph path, the
    graph path is returned with ``status = FALLBACK`` and the reason.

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
    options = RefineOptions() if options is None else options
    if not isinstance(options, RefineOptions):
        raise WindgraphError(f"options must be a RefineOptions, got {type(options).__name__}")
    start = _point(start, "start")
    target = _point(target, "target")
    _check_end(problem, start, "start")
    _check_end(problem, target, "target")
    grid = problem.grid
    start_node = int(grid.nearest_node(start))
    target_node = int(grid.nearest_node(target))
    graph_cost = float(roadmap.cost(start_node, target_node))
    if not math.isfinite(graph_cost):
        return RefinedPath(np.zeros(1), start[None].copy(), np.zeros((0, 2)), math.inf,
                           graph_cost, RefineStatus.UNREACHABLE,
                           method="the roadmap has no path for this pair",
                           seconds=time.perf_counter() - t0)
    seed = graph_seed(roadmap, start, target, start_node, target_node)
    seed_cost = chain_cost(seed, problem.wind, problem.control, problem.cost)

    def fallback(reason: RefineReason, why: str) -> RefinedPath:
        return _path(problem, seed, graph_cost=graph_cost, seed_cost=seed_cost,
                     status=RefineStatus.FALLBACK, reason=reason, seed=None, segments=0,
                     method=f"graph path kept: {why}", t0=t0)

    if not (math.isfinite(seed_cost) and _clear(problem, seed)):
        return fallback(RefineReason.SEED_INFEASIBLE,
                        "the graph path with the exact ends crosses a barrier or has a leg "
                        "no admissible control can fly")
    if not isinstance(problem.cost, TimeCost | FuelCost):
        return fallback(RefineReason.UNSUPPORTED, "refinement needs a time or fuel cost")
    if not isinstance(problem.control, BoxControl | DiskControl):
        return fallback(RefineReason.UNSUPPORTED, "refinement needs a box or disk control")
    bounds = grid.bounds
    extent = float(np.max(bounds[:, 1] - bounds[:, 0]))
    pieces = convex_pieces(problem)
    seeds: list[tuple[SeedKind, NDArray[np.float64]]] = [
        (SeedKind.GRAPH, simplify(problem, seed, SIMPLIFY_RTOL * extent))]
    use_drift = (isinstance(problem.cost, FuelCost) if options.drift_seeds is None
                 else options.drift_seeds)
    if use_drift:
        seeds += [(SeedKind.DRIFT, simplify(problem, path, SIMPLIFY_RTOL * extent))
                  for path in drift_seeds(problem, start, target, options.drift_samples)]
    backend = _backend(options)
    results: list[tuple[SeedKind, ChainResult]] = []
    failures: list[RefineReason] = []
    for kind, chain in seeds:
        result = optimise_chain(problem, pieces, chain, options, backend)
        if result.reason is not None:
            failures.append(result.reason)
        else:
            results.append((kind, result))
    if not results:
        return fallback(failures[0], "the chain's NLP solve did not converge "
                                     f"({failures[0].value})")
    kind, best = min(results, key=lambda item: item[1].cost)
    solver = "IPOPT (CasADi)" if backend == "casadi" else "SLSQP"
    method = (f"elastic chain of eq. 10 legs ({solver}), {len(best.vertices) - 1} legs, seed: "
              f"{kind.value}; levels (legs, cost): "
              + ", ".join(f"({n}, {c:.6g})" for n, c in best.levels))
    x = best.vertices
    violation = path_violation(x, bounds, problem.barriers)
    if violation > FEASIBILITY_RTOL * extent:
        return fallback(RefineReason.CONSTRAINT_VIOLATION,
                        f"the refined path leaves the domain or enters a barrier by "
                        f"{violation:.3g}")
    refined = _path(problem, x, graph_cost=graph_cost, seed_cost=seed_cost,
                    status=RefineStatus.REFINED, reason=None, seed=kind,
                    segments=len(x) - 1, method=method, t0=t0)
    if not refined.cost <= seed_cost:
        return fallback(RefineReason.NOT_BETTER,
                        f"the refined path costs {refined.cost:.6g} > {seed_cost:.6g}")
    return refined


def refine_pairs(
    problem: Problem,
    roadmap: Roadmap,
    starts: ArrayLike,
    targets: ArrayLike,
    *,
    pairs: Iterable[tuple[int, int]] | None = None,
    options: RefineOptions | None = None,
) -> RefinedPairs:
    """Refine (UAV, target) pairs and return the refined cost matrix.

    Parameters
    ----------
    problem : Problem
    roadmap : Roadmap
        Must hold the fields rooted at every target's nearest node.
    starts : array_like, shape (M, 2)
    targets : array_like, shape (T, 2)
    pairs : iterable of (int, int), optional
        ``(i, k)``: UAV ``i`` to target ``k``; default every pair whose graph cost is
        finite (the assignment may use any of them).
    options : RefineOptions, optional

    Returns
    -------
    RefinedPairs
        ``cost_matrix[i, k]`` is the refined cost (``inf`` where unreachable or left out);
        assigning on it finds the assignment that is optimal for the refined costs.
    """
    t0 = time.perf_counter()
    s = as_points(starts, "starts")
    t = as_points(targets, "targets")
    grid = problem.grid
    graph = np.asarray(roadmap.cost(grid.nearest_node(s)[:, None],
                                    grid.nearest_node(t)[None, :]), dtype=float)
    if pairs is None:
        chosen = [(int(i), int(k)) for i, k in zip(*np.nonzero(np.isfinite(graph)),
                                                   strict=True)]
    else:
        chosen = []
        for pair in pairs:
            i, k = (int(v) for v in pair)
            if not (0 <= i < len(s) and 0 <= k < len(t)):
                raise WindgraphError(f"pairs: ({i}, {k}) is not a (UAV, target) pair of "
                                     f"{len(s)} UAVs and {len(t)} targets")
            chosen.append((i, k))
    costs = np.full(graph.shape, np.inf)
    paths: dict[tuple[int, int], RefinedPath] = {}
    for i, k in chosen:  # one NLP per pair
        path = refine_path(problem, roadmap, s[i], t[k], options=options)
        paths[(i, k)] = path
        costs[i, k] = path.cost
    return RefinedPairs(costs, graph, paths, time.perf_counter() - t0)

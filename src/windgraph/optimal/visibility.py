"""Exact optima in a uniform wind round polygonal barriers: the visibility graph.

In a uniform wind ``w`` the eq. 10 cost of a straight leg depends only on its
displacement: ``c(d) = min L dt`` s.t. ``d - w dt in dt Omega_u``, a convex, positively
homogeneous (possibly asymmetric, possibly infinite) function of ``d`` for the time and
the fuel costs alike. A straight leg is then optimal between any two points it joins
(:func:`~windgraph.optimal.straight_line_optimal`), and the least-cost path round open
polygonal barriers inside a convex domain is a polyline that bends only at barrier
vertices: the shortest path, with eq. 10 weights, on the directed visibility graph of
the start, the target and the vertices (the same argument as for the Euclidean case, for
any norm-like convex homogeneous cost). This module builds that graph (shapely for the
geometry, the barriers' own ``segment_hits`` for "the open leg misses every barrier",
:func:`scipy.sparse.csgraph.dijkstra` for the search); it is the test oracle of
:mod:`windgraph.refine`.

A circle is not polygonal: :func:`circle_bracket` gives the polygons inscribed in it
(a path clear of the circle is clear of them: a lower bound) and circumscribed about it
(clear of them, clear of the circle: an upper bound).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_array
from scipy.sparse.csgraph import dijkstra

from ..errors import WindgraphError
from ..model.barriers import Barrier, Circle, HalfPlanes, Polygon, any_segment_hits
from ..model.edge_costs import edge_costs
from ..model.problem import Problem
from ..model.wind import rigid_motion_of


@dataclass(frozen=True)
class VisibilityPath:
    """Least-cost path on the visibility graph.

    Attributes
    ----------
    cost : float
        Time or fuel units; ``inf`` if no path.
    positions : ndarray, shape (K, 2)
        Start, the barrier vertices it bends at, target (length units).
    """

    cost: float
    positions: NDArray[np.float64]


def _vertices(barrier: Barrier, bounds) -> NDArray[np.float64]:
    if isinstance(barrier, Polygon):  # the holes' corners too (a path may bend there)
        return np.concatenate([np.asarray(ring, dtype=float)
                               for ring in (barrier.vertices, *barrier.holes)])
    if isinstance(barrier, HalfPlanes):
        poly = barrier.as_polygon(bounds)
        return (np.zeros((0, 2)) if poly.is_empty
                else np.asarray(poly.exterior.coords)[:-1])
    raise WindgraphError(f"visibility graph: barrier {barrier.to_dict()['kind']!r} is not "
                         "polygonal (see circle_bracket)")


def visibility_optimum(problem: Problem, start: ArrayLike, target: ArrayLike
                       ) -> VisibilityPath:
    """The exact least-cost path of a uniform-wind problem with polygonal barriers.

    Parameters
    ----------
    problem : Problem
        :class:`~windgraph.model.wind.UniformWind`, time or fuel cost, any control set,
        polygon or half-plane barriers (their vertices inside the domain count).
    start, target : array_like, shape (2,)

    Returns
    -------
    VisibilityPath
    """
    motion = rigid_motion_of(problem.wind)
    if motion is None or motion.omega != 0.0:
        raise WindgraphError("visibility graph: needs a uniform wind")
    return visibility_path(problem, start, target)


def visibility_path(problem: Problem, start: ArrayLike, target: ArrayLike, *,
                    max_piece: float = np.inf, corners: ArrayLike | None = None,
                    corner_costs: NDArray[np.float64] | None = None) -> VisibilityPath:
    """The least-cost polyline from ``start`` to ``target`` that bends only at barrier
    vertices (or at ``corners`` (C, 2), when given; those outside the domain are
    dropped), each straight leg clear of the open barriers and costed by eq. 10 in equal
    pieces of at most ``max_piece`` (length units), each with the wind at its midpoint.
    ``corner_costs``: :func:`corner_leg_costs` of those corners (inside the domain), when
    already known (they serve every pair of a fleet).

    In a uniform wind one piece is exact and so is the path (:func:`visibility_optimum`).
    In another wind it is an estimate whose worth is its route: which side of each
    barrier the optimum passes (the refinement's seed of that homotopy class).
    Without ``corners``, barriers must be polygonal (polygons, half-plane sets; see
    :func:`circle_bracket`); the domain must be convex (a grid's box is).

    Returns
    -------
    VisibilityPath
        ``cost`` inf (and the start alone) when no clear, flyable polyline exists; 0 (and
        the start alone) when the target is the start.
    """
    bounds = problem.grid.bounds
    start = np.asarray(start, dtype=float)
    target = np.asarray(target, dtype=float)
    if np.array_equal(start, target):
        return VisibilityPath(0.0, start[None].copy())
    if corners is None:
        corners = np.concatenate([np.zeros((0, 2)), *(_vertices(barrier, bounds)
                                                      for barrier in problem.barriers)])
    corners = np.asarray(corners, dtype=float).reshape(-1, 2)
    corners = corners[problem.grid.contains(corners)]
    points = np.concatenate([start[None], target[None], corners])
    n = len(points)
    costs = np.full((n, n), np.inf)  # costs[a, b]: the leg from point a to point b
    costs[2:, 2:] = (corner_leg_costs(problem, corners, max_piece) if corner_costs is None
                     else corner_costs)
    a, b = np.nonzero(~np.eye(n, dtype=bool) & ((np.arange(n) < 2)[:, None]
                                                | (np.arange(n) < 2)[None, :]))
    costs[a, b] = _clear_leg_costs(problem, points[a], points[b], max_piece)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    cost = costs[i, j]
    ok = np.isfinite(cost)
    # explicit zeros are edges (a free drift along the wind); nudge them to stay stored
    weights = np.maximum(cost[ok], np.finfo(float).tiny)
    graph = coo_array((weights, (i[ok], j[ok])), shape=(n, n)).tocsr()
    dist, pred = dijkstra(graph, directed=True, indices=0, return_predecessors=True)
    if not np.isfinite(dist[1]):
        return VisibilityPath(float("inf"), start[None].copy())
    order = [1]
    while order[-1] != 0:
        order.append(int(pred[order[-1]]))
    return VisibilityPath(float(dist[1]), points[order[::-1]])


def corner_leg_costs(problem: Problem, corners: NDArray[np.float64], max_piece: float
                     ) -> NDArray[np.float64]:
    """The legs between ``corners`` (C, 2) as :func:`visibility_path` costs them: (C, C),
    ``[a, b]`` the leg from corner ``a`` to ``b``, inf on the diagonal and where the leg
    crosses a barrier or cannot be flown."""
    c = len(corners)
    out = np.full((c, c), np.inf)
    a, b = np.nonzero(~np.eye(c, dtype=bool))
    out[a, b] = _clear_leg_costs(problem, corners[a], corners[b], max_piece)
    return out


def _clear_leg_costs(problem: Problem, p: NDArray[np.float64], q: NDArray[np.float64],
                     max_piece: float) -> NDArray[np.float64]:
    """:func:`_leg_costs` of the legs ``p[e] -> q[e]`` that miss every barrier, inf for
    the others; shape (E,)."""
    clear = ~any_segment_hits(problem.barriers, p, q) if problem.barriers else np.ones(
        len(p), dtype=bool)
    cost = np.full(len(p), np.inf)
    cost[clear] = _leg_costs(problem, p[clear], q[clear], max_piece)
    return cost


def _leg_costs(problem: Problem, p: NDArray[np.float64], q: NDArray[np.float64],
               max_piece: float) -> NDArray[np.float64]:
    """Eq. 10 cost of each leg ``p[e] -> q[e]`` (E, 2) in equal pieces of at most
    ``max_piece``, each with its midpoint wind; shape (E,), inf where a piece is not
    flyable."""
    d = q - p
    length = np.hypot(d[:, 0], d[:, 1])
    pieces = np.ones(len(d), dtype=np.intp) if not np.isfinite(max_piece) else np.maximum(
        np.ceil(length / max_piece).astype(np.intp), 1)
    leg = np.repeat(np.arange(len(d)), pieces)
    first = np.concatenate([[0], np.cumsum(pieces)[:-1]])
    k = np.arange(len(leg)) - first[leg]  # the piece's place along its leg
    step = d[leg] / pieces[leg][:, None]
    mid = p[leg] + (k + 0.5)[:, None] * step
    each = edge_costs(step, problem.wind(mid), problem.control, problem.cost, mid)
    return np.add.reduceat(each, first) if len(leg) else np.zeros(0)


def circle_bracket(circle: Circle, sides: int = 256) -> tuple[Polygon, Polygon]:
    """Polygons inscribed in and circumscribed about ``circle`` (``sides`` vertices).

    Replacing the circle by the inscribed polygon can only lower the optimum (a lower
    bound); by the circumscribed one, only raise it (an upper bound).
    """
    angle = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    c = np.asarray(circle.center, dtype=float)
    inner = Polygon.create(c + circle.radius * ring)
    outer = Polygon.create(c + circle.radius / np.cos(np.pi / sides) * ring)
    return inner, outer

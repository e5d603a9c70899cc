"""Starting chains: the graph's node path, and drift-with-the-wind paths (fuel).

* :func:`graph_seed`: the roadmap's node path from the start's nearest node to the
  target's node, with the exact start and target added (the path the graph flies), and
  :func:`simplify`, which keeps only the nodes needed to stay within a tolerance of it
  and clear of the barriers (Douglas-Peucker with a barrier test), so that the coarsest
  chain has few legs that each follow the graph's route.
* :func:`drift_seeds`: in a wind, the cheapest fuel paths drift: a zero control costs no
  fuel. The streamline of the wind from the start (forward in time) and into the target
  (backward in time) are sampled (scipy's ``solve_ivp``); every pair of samples joined
  by one straight leg is a candidate path, costed by the eq. 10 chain, and the best few
  that stay clear seed the chain. The lattice of the graph cannot price such drifts (a
  drift is free only along the wind's exact direction), which is why the graph's fuel
  route can be far from the optimum's.
* :func:`visibility_seed`: the least-cost polyline bending only at barrier corners
  (:func:`~windgraph.optimal.visibility.visibility_path`, legs costed in pieces with
  their midpoint winds). The chain keeps its seed's side of every barrier, and where the
  lattice misprices one route (an anisotropic control set flown across the stencil's
  directions, say) the graph can go round a barrier the other way than the optimum:
  this seed offers the other side. In a uniform wind it is the optimum itself.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from ..model.barriers import Circle, HalfPlanes, Polygon, any_segment_hits
from ..model.edge_costs import edge_costs
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..optimal.visibility import circle_bracket, corner_leg_costs, visibility_path
from .chain import chain_cost
from .constraints import outline

#: Tolerance of :func:`simplify`, as a fraction of the domain's extent.
SIMPLIFY_RTOL = 0.01
#: Drift seeds kept (the cheapest clear candidates, on distinct streamline samples).
DRIFT_SEEDS_KEPT = 2
#: Horizon of a streamline, in multiples of the domain's extent over the mean wind speed.
DRIFT_HORIZON = 4.0
#: :func:`visibility_seed`: legs are costed in pieces of at most this fraction of the
#: domain's extent.
VISIBILITY_PIECE_RTOL = 1.0 / 16.0
#: :func:`visibility_seed`: the barriers grow by this fraction of the domain's extent.
VISIBILITY_CLEARANCE_RTOL = 1e-5
#: :func:`visibility_seed`: sides of the polygon that stands in for a circle.
VISIBILITY_CIRCLE_SIDES = 16
#: :func:`visibility_seed`: above this many corners (all barriers together) there is no
#: visibility seed (the graph has ``corners ** 2`` legs, each tested against every
#: barrier).
VISIBILITY_MAX_CORNERS = 200


def graph_seed(roadmap: Roadmap, start: NDArray[np.float64], target: NDArray[np.float64],
               start_node: int, target_node: int) -> NDArray[np.float64]:
    """The graph path with the exact ends, shape (K, 2); consecutive repeats dropped."""
    nodes = roadmap.path(start_node, target_node)
    x = np.concatenate([start[None], roadmap.grid.coordinates(nodes), target[None]])
    keep = np.ones(len(x), dtype=bool)
    keep[1:] = np.any(np.diff(x, axis=0) != 0, axis=1)
    keep[-1] = True
    x = x[keep]
    if len(x) >= 2 and np.all(x[-1] == x[-2]):
        x = x[:-1]
    if len(x) == 1:
        x = np.concatenate([x, x])
    return x


def _clear_legs(problem: Problem, a: NDArray[np.float64], b: NDArray[np.float64]
                ) -> NDArray[np.bool_]:
    """Whether each leg ``a[i] -> b[i]`` (shape (L, 2) each) misses every barrier."""
    if not problem.barriers:
        return np.ones(len(a), dtype=bool)
    return ~any_segment_hits(problem.barriers, a, b)


def _leg_costs(problem: Problem, a: NDArray[np.float64], b: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """Eq. 10 cost of each leg ``a[i] -> b[i]`` (midpoint wind), shape (L,); 0 if a = b."""
    mid = 0.5 * (a + b)
    return edge_costs(b - a, problem.wind(mid), problem.control, problem.cost, mid)


def _nodes_near(problem: Problem, grid, point: NDArray[np.float64]
                ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Nodes within the adjacent radius of ``point`` and outside every barrier: their
    numbers (V,) and coordinates (V, 2)."""
    k0 = grid.indices(grid.nearest_node(point))
    k = np.concatenate([k0[None], k0 + grid.stencil(problem.radius)])
    k = k[np.all((k >= 0) & (k < np.asarray(grid.shape)), axis=1)]
    nodes = k[:, 0] * grid.shape[1] + k[:, 1]
    v = grid.coordinates(nodes)
    keep = (np.hypot(*(v - point).T) <= problem.radius) & ~problem.blocked(v)
    return nodes[keep], v[keep]


def connected_seed(problem: Problem, roadmap: Roadmap, start: NDArray[np.float64],
                   target: NDArray[np.float64], target_node: int
                   ) -> NDArray[np.float64] | None:
    """The graph path whose exact ends join the roadmap at nodes they can see; (K, 2).

    :func:`graph_seed` joins the exact start to its nearest node and the target's node to
    the exact target; next to a barrier either leg can cross it. Here the start joins the
    node ``v`` within the adjacent radius that minimises ``c(start, v) + D[v, target
    node]`` over clear, flyable legs; the path then reaches the target either from one of
    its own nodes ``u`` or, past the target's node, through one more node ``u'`` near the
    target, whichever minimises the cost to ``u`` (or ``u'``) plus ``c(u, target)``, over
    clear, flyable legs (``c``: eq. 10 with the midpoint wind). ``None`` when no such
    connection exists.
    """
    grid = roadmap.grid
    nodes, v = _nodes_near(problem, grid, start)
    ends = np.broadcast_to(start, v.shape)
    entry = _leg_costs(problem, ends, v) + roadmap.cost(nodes, target_node)
    entry[~_clear_legs(problem, ends, v)] = np.inf
    if not len(entry) or not np.isfinite(entry.min()):
        return None
    first = int(nodes[int(np.argmin(entry))])
    path = roadmap.path(first, target_node)
    x = grid.coordinates(path)
    along = float(roadmap.cost(first, target_node)) - roadmap.cost(path, target_node)
    ends = np.broadcast_to(target, x.shape)
    leave = along + _leg_costs(problem, x, ends)
    leave[~_clear_legs(problem, x, ends)] = np.inf
    # one more node past the target's node, for a target round a barrier's corner
    _, u = _nodes_near(problem, grid, target)
    last = np.broadcast_to(x[-1], u.shape)
    ends = np.broadcast_to(target, u.shape)
    detour = along[-1] + _leg_costs(problem, last, u) + _leg_costs(problem, u, ends)
    detour[~(_clear_legs(problem, last, u) & _clear_legs(problem, u, ends))] = np.inf
    costs = np.concatenate([leave, detour])
    if not len(costs) or not np.isfinite(costs.min()):
        return None
    best = int(np.argmin(costs))
    route = x[:best + 1] if best < len(x) else np.concatenate([x, u[best - len(x)][None]])
    out = np.concatenate([start[None], route, target[None]])
    keep = np.ones(len(out), dtype=bool)
    keep[1:] = np.any(np.diff(out, axis=0) != 0, axis=1)
    out = out[keep]
    return out if len(out) >= 2 else np.concatenate([out, out])


def simplify(problem: Problem, x: NDArray[np.float64], tol: float) -> NDArray[np.float64]:
    """Vertices of ``x`` (K, 2) kept so that each kept chord is within ``tol`` (length
    units) of the polyline it replaces and clear of the barriers; shape (K', 2)."""
    keep = np.zeros(len(x), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(x) - 1)]
    barriers = problem.barriers
    while stack:  # Douglas-Peucker: each split depends on the chord before
        i, j = stack.pop()
        if j - i < 2:
            continue
        p, q = x[i], x[j]
        d = q - p
        inner = x[i + 1:j]
        length = float(np.hypot(*d))
        if length > 0:
            dist = np.abs(d[0] * (inner[:, 1] - p[1]) - d[1] * (inner[:, 0] - p[0])) / length
        else:
            dist = np.hypot(*(inner - p).T)
        # the barrier test only where the distance would keep the chord
        if dist.max() > tol or (bool(barriers) and bool(
                any_segment_hits(barriers, p[None], q[None])[0])):
            k = i + 1 + int(np.argmax(dist))
            keep[k] = True
            stack += [(i, k), (k, j)]
    return x[keep]


@lru_cache(maxsize=128)
def _streamline_cached(problem: Problem, point: tuple[float, float], horizon: float,
                       samples: int, direction: float) -> NDArray[np.float64]:
    out = _streamline(problem, np.asarray(point), horizon, samples, direction)
    out.setflags(write=False)
    return out


def _streamline(problem: Problem, point: NDArray[np.float64], horizon: float,
                samples: int, direction: float) -> NDArray[np.float64]:
    """Samples (S, 2) of the wind's streamline from ``point`` (``direction = -1``: back in
    time), cut where it leaves the domain or a leg between samples meets a barrier."""
    wind = problem.wind

    def rhs(_t, y):
        return direction * wind(y[None, :])[0]

    times = np.linspace(0.0, horizon, samples)
    scale = float(np.max(np.abs(problem.grid.bounds))) or 1.0
    sol = solve_ivp(rhs, (0.0, horizon), point, t_eval=times, rtol=1e-7, atol=1e-9 * scale)
    y = sol.y.T.copy()
    if len(y) == 0:
        return point[None, :]
    inside = problem.grid.contains(y)
    cut = len(y) if inside.all() else int(np.argmin(inside))
    y = y[:max(cut, 1)]
    if problem.barriers and len(y) > 1:
        hits = any_segment_hits(problem.barriers, y[:-1], y[1:])
        if hits.any():
            y = y[:int(np.argmax(hits)) + 1]
    y[0] = point
    return y


def drift_seeds(problem: Problem, start: NDArray[np.float64], target: NDArray[np.float64],
                samples: int, kept: int = DRIFT_SEEDS_KEPT) -> list[NDArray[np.float64]]:
    """The cheapest clear "drift, one leg, drift" paths, each of shape (K, 2).

    The start's streamline ``a_0 = start, a_1, ...`` and the target's backward one
    ``b_0 = target, b_1, ...`` (``samples`` points each over a horizon of
    :data:`DRIFT_HORIZON` extents over the mean wind speed) give the candidates
    ``a_0 .. a_i, b_j .. b_0``; a candidate's cost is the eq. 10 cost of its drift legs
    (cumulative sums) plus that of the joining leg (all ``samples ** 2`` at once).
    """
    extent = problem.grid.extent
    probe = problem.grid.coordinates()[:: max(1, problem.grid.n_nodes // 400)]
    speed = float(np.mean(np.hypot(*problem.wind(probe).T)))
    if not speed > 0:
        return []
    horizon = DRIFT_HORIZON * extent / speed
    # a start (target) serves every target (start) of a fleet: its streamline is cached
    a = _streamline_cached(problem, (float(start[0]), float(start[1])), horizon, samples, 1.0)
    b = _streamline_cached(problem, (float(target[0]), float(target[1])), horizon, samples,
                           -1.0)
    wind, control, cost = problem.wind, problem.control, problem.cost

    def cumulative(y, forward: bool):
        if len(y) < 2:
            return np.zeros(1)
        p, q = (y[:-1], y[1:]) if forward else (y[1:], y[:-1])
        c = edge_costs(q - p, wind(0.5 * (p + q)), control, cost, 0.5 * (p + q))
        return np.concatenate([[0.0], np.cumsum(c)])

    ca, cb = cumulative(a, True), cumulative(b, False)
    pa = np.repeat(a, len(b), axis=0)
    pb = np.tile(b, (len(a), 1))
    d = pb - pa
    moving = np.any(d != 0, axis=1)
    join = np.zeros(len(d))
    mid = 0.5 * (pa + pb)
    join[moving] = edge_costs(d[moving], wind(mid[moving]), control, cost, mid[moving])
    total = (ca[:, None] + cb[None, :]).ravel() + join
    order = np.argsort(total)
    out: list[NDArray[np.float64]] = []
    used_a: set[int] = set()
    for flat in order[: 64 * kept]:  # the cheapest first; a few barrier tests
        if not np.isfinite(total[flat]) or len(out) >= kept:
            break
        i, j = divmod(int(flat), len(b))
        if i in used_a:
            continue
        if problem.barriers and moving[flat] and any_segment_hits(
                problem.barriers, pa[flat][None], pb[flat][None])[0]:
            continue
        path = np.concatenate([a[: i + 1], b[: j + 1][::-1]])  # a copy
        keep = np.ones(len(path), dtype=bool)
        keep[1:] = np.any(np.diff(path, axis=0) != 0, axis=1)
        path = path[keep]
        if len(path) < 2 or not np.isfinite(chain_cost(path, wind, control, cost)):
            continue
        used_a.add(i)
        out.append(path)
    return out


def visibility_seed(problem: Problem, start: NDArray[np.float64], target: NDArray[np.float64]
                    ) -> NDArray[np.float64] | None:
    """The visibility graph's path from ``start`` to ``target``, shape (K, 2), or ``None``
    (no clear, flyable polyline; a barrier that is not a polygon, half-plane set or
    circle; more than :data:`VISIBILITY_MAX_CORNERS` corners).

    The path bends at the corners of the barriers grown by
    :data:`VISIBILITY_CLEARANCE_RTOL` of the domain's extent (mitred), strictly outside
    them (the chain must start clear), and its legs miss the barriers themselves (so that
    an end on a barrier's side can leave it); a circle grows from the polygon of
    :data:`VISIBILITY_CIRCLE_SIDES` sides circumscribed about it. The legs between
    corners serve every pair of a fleet: they are found once per problem.
    """
    graph = _corner_graph(problem)
    if graph is None:
        return None
    corners, costs = graph
    extent = problem.grid.extent
    path = visibility_path(problem, start, target, max_piece=VISIBILITY_PIECE_RTOL * extent,
                           corners=corners, corner_costs=costs)
    return path.positions if np.isfinite(path.cost) else None


@lru_cache(maxsize=16)
def _corner_graph(problem: Problem
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """:func:`visibility_seed`'s corners inside the domain (C, 2) and the costs of the legs
    between them (C, C) (:func:`~windgraph.optimal.visibility.corner_leg_costs`), both
    read-only; ``None`` where there is no visibility seed."""
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    rings = [np.zeros((0, 2))]
    for barrier in problem.barriers:
        if isinstance(barrier, Circle):
            barrier = circle_bracket(barrier, VISIBILITY_CIRCLE_SIDES)[1]
        elif not isinstance(barrier, Polygon | HalfPlanes):
            return None
        shape = outline(barrier, bounds).buffer(VISIBILITY_CLEARANCE_RTOL * extent,
                                                join_style="mitre")
        for part in getattr(shape, "geoms", [shape]):
            if not part.is_empty:
                rings += [np.asarray(ring.coords)[:-1]
                          for ring in (part.exterior, *part.interiors)]
    corners = np.concatenate(rings)
    if len(corners) > VISIBILITY_MAX_CORNERS:
        return None
    corners = corners[problem.grid.contains(corners)]
    costs = corner_leg_costs(problem, corners, VISIBILITY_PIECE_RTOL * extent)
    corners.setflags(write=False)
    costs.setflags(write=False)
    return corners, costs

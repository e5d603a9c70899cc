"""Shortest paths on the **implicit** stencil graph: edge costs computed on the fly.

The explicit graph stores every edge (12 bytes each in float64, 8 in float32); a
2001 x 2001 grid with ``r = 5 s`` has about 320 million of them. On a regular grid every
edge is a stencil offset ``o`` applied to a node, so a compiled Dijkstra can evaluate the
eq. 10 weight of ``v -> u`` when it relaxes it, and never store the graph: memory is
O(N) per target (float64 costs, int32 next hops, an int32 indexed heap), plus one bit
per (node, offset) for barriers, set only where a barrier blocks the segment.

Supported: every wind, control set and running cost with a compiled form (their
``kernel_params()``, see :mod:`windgraph._compiled.pack`: rotation and uniform winds, box
and disk controls, time and fuel costs); any barriers. The weights are those of
:func:`windgraph.offline.graph.build_graph` bit for bit, so the costs equal the explicit graph's
(next hops may differ only between equal-cost paths). Needs numba (the ``fast`` extra).

A gridded wind is read from its table on the mesh's half-spacing lattice, where every
edge midpoint lies (``WindField.on_lattice``; about ``4 N`` points, 64 N bytes), as the
explicit graph reads it.

Cost: ``O(K (E + N log N))`` time for K targets; each worker thread holds O(N).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import _compiled as _kernels
from .._compiled.pack import WindCode, pack_model, unsupported
from ..errors import WindgraphError
from ..model.problem import Problem
from ..offline.graph import _Plan
from ..validation import check_fields_out, node_numbers, worker_count

Progress = Callable[[int, int], None]


def implicit_support(problem: Problem) -> str | None:
    """``None`` when :func:`implicit_fields` supports ``problem``, else the reason why not."""
    return unsupported(problem, "the implicit graph")


def blocked_bits(problem: Problem) -> tuple[NDArray[np.uint8], int]:
    """Bit ``e`` of row ``i``: the segment from node ``i`` to ``i + offset[e]`` meets a barrier.

    Returns
    -------
    bits : ndarray of uint8, shape (N * n_bytes,)
    n_bytes : int
        Bytes per node, ``ceil(K / 8)``; 0 (and an empty array) without barriers.
    """
    grid = problem.grid
    n1, n2 = grid.shape
    offsets = grid.stencil(problem.radius)
    plan = _Plan.create(problem, offsets, -1.0, tabulate_wind=False)  # barriers only
    if not plan.barrier_boxes:
        return np.zeros(0, np.uint8), 0
    n_bytes = (len(offsets) + 7) // 8
    bits = np.zeros((n1, n2, n_bytes), np.uint8)
    for e, (o1, o2) in enumerate(offsets):
        k1 = np.arange(max(0, -o1), min(n1, n1 - o1))
        k2 = np.arange(max(0, -o2), min(n2, n2 - o2))
        here1 = grid.lower[0] + k1 * grid.spacing[0]
        here2 = grid.lower[1] + k2 * grid.spacing[1]
        there1 = grid.lower[0] + (k1 + o1) * grid.spacing[0]  # node coordinates, exactly
        there2 = grid.lower[1] + (k2 + o2) * grid.spacing[1]
        canonical = (int(o1), int(o2)) > (0, 0)  # test each pair in one orientation
        for barrier, box in plan.barrier_boxes:
            if canonical:
                i1, i2, hit = _hits(barrier, box, here1, here2, there1, there2)
            else:
                i1, i2, hit = _hits(barrier, box, there1, there2, here1, here2)
            if hit is None:
                continue
            sub = bits[k1[i1][:, None], k2[i2][None, :], e >> 3]
            bits[k1[i1][:, None], k2[i2][None, :], e >> 3] = sub | (hit.astype(np.uint8)
                                                                     << np.uint8(e & 7))
    return bits.reshape(-1), n_bytes


def _hits(barrier, box, here1, here2, there1, there2):
    if box is None:
        i1, i2 = np.arange(len(here1)), np.arange(len(here2))
    else:
        i1 = np.flatnonzero((np.maximum(here1, there1) >= box[0, 0])
                            & (np.minimum(here1, there1) <= box[0, 1]))
        i2 = np.flatnonzero((np.maximum(here2, there2) >= box[1, 0])
                            & (np.minimum(here2, there2) <= box[1, 1]))
    if len(i1) == 0 or len(i2) == 0:
        return i1, i2, None
    g1, g2 = np.meshgrid(i1, i2, indexing="ij")
    p = np.stack([here1[g1], here2[g2]], axis=-1).reshape(-1, 2)
    q = np.stack([there1[g1], there2[g2]], axis=-1).reshape(-1, 2)
    return i1, i2, barrier.segment_hits(p, q).reshape(g1.shape)


class ImplicitGraph:
    """The stencil graph of ``problem`` without stored edges, ready for compiled searches.

    Parameters
    ----------
    problem : Problem
        Must be supported (:func:`implicit_support`); raises :class:`WindgraphError`
        otherwise, and :class:`~windgraph._compiled.MissingDependencyError` without numba.
    """

    def __init__(self, problem: Problem) -> None:
        model = pack_model(problem)
        if model is None:
            raise WindgraphError(str(implicit_support(problem)))
        self._k = _kernels.load()
        grid = problem.grid
        self.problem = problem
        self.shape = grid.shape
        self.offsets = grid.stencil(problem.radius).astype(np.int64)
        self.steps = self.offsets * grid.spacing
        # reversed edges, tail -> head; the integer offsets are negated before the product,
        # so a zero component is +0.0 exactly as in the forward build (graph._Plan)
        self.disp = (-self.offsets) * grid.spacing
        self.lower = np.ascontiguousarray(grid.lower, dtype=float)
        self.spacing = np.ascontiguousarray(grid.spacing, dtype=float)
        self.wind_kind = model.wind_kind
        self.wind_params = model.wind_params
        n1, n2 = grid.shape
        half = 0.5 * grid.spacing
        table = problem.wind.on_lattice(grid.lower, half, (2 * n1 - 1, 2 * n2 - 1))
        if table is not None:  # every edge midpoint is a lattice point: one lookup each
            self.wind_kind = int(WindCode.LATTICE)
            self.wind_params = np.concatenate([
                [2.0 * n1 - 1, 2.0 * n2 - 1, *grid.lower, *half],
                np.ascontiguousarray(table, dtype=float).ravel()])
        self.control = model.control
        self.umax = (model.umax0, model.umax1)
        self.speed = model.speed
        self.cost = model.cost
        self.bits, self.n_bytes = blocked_bits(problem)

    @property
    def n_nodes(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def memory_per_target(self) -> int:
        """Bytes one search holds: float64 cost, int32 hop, int32 heap and position."""
        return 20 * self.n_nodes

    def search(self, root: int, dist: NDArray[np.float64] | None = None,
               hop: NDArray[np.int32] | None = None):
        """One target: ``(cost_to_go (N,) float64, next_hop (N,) int32)``."""
        n = self.n_nodes
        dist = np.empty(n, np.float64) if dist is None else dist
        hop = np.empty(n, np.int32) if hop is None else hop
        self._k.implicit_dijkstra(
            self.shape[0], self.shape[1], self.offsets, self.steps, self.disp, self.lower,
            self.spacing, self.wind_kind, self.wind_params, self.control, self.umax[0],
            self.umax[1], self.speed, self.cost, self.bits, self.n_bytes, int(root), dist, hop,
        )
        return dist, hop

    def edge_weights(self, node: int) -> NDArray[np.float64]:
        """Weights of the reversed edges at ``node`` per stencil entry (testing aid), (K,)."""
        k1, k2 = divmod(int(node), self.shape[1])
        out = np.empty(len(self.offsets))
        self._k.stencil_costs(k1, k2, self.lower, self.spacing, self.offsets, self.disp,
                              self.wind_kind, self.wind_params, self.control, self.umax[0],
                              self.umax[1], self.speed, self.cost, out)
        return out


def implicit_fields(
    problem: Problem | ImplicitGraph,
    targets: ArrayLike,
    *,
    dtype: type = np.float64,
    workers: int | None = None,
    progress: Progress | None = None,
    out: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray, NDArray[np.int32]]:
    """Cost-to-go and next-hop fields toward each target on the implicit graph.

    Parameters
    ----------
    problem : Problem or ImplicitGraph
    targets : array_like of int, shape (K,)
        Root nodes, in the order of the output rows.
    dtype : numpy float type
        Of the returned costs (searches run in float64; float32 storage rounds each cost
        to a relative ``2**-24``).
    workers : int, optional
        Threads searching concurrently (the kernel releases the GIL); default: the CPU
        count, at most K. Each holds O(N) working memory.
    progress : callable ``progress(done, total)``, optional
        Called after each target.
    out : (cost, hop) arrays of shape (K, N), optional
        Where to write (for example memory-mapped store arrays).

    Returns
    -------
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    graph = problem if isinstance(problem, ImplicitGraph) else ImplicitGraph(problem)
    n = graph.n_nodes
    roots = node_numbers(targets, n, "targets").reshape(-1)
    cost: NDArray[np.floating]
    hop: NDArray[np.int32]
    if out is None:
        cost = np.empty((len(roots), n), dtype=dtype)
        hop = np.empty((len(roots), n), dtype=np.int32)
    else:
        check_fields_out(out, len(roots), n)
        cost, hop = out
    if len(roots) == 0:
        return cost, hop
    workers = worker_count(workers, len(roots))
    direct = cost.dtype == np.float64

    def one(k: int) -> int:
        dist, _ = graph.search(int(roots[k]), dist=cost[k] if direct else None, hop=hop[k])
        if not direct:
            cost[k] = dist
        return k

    _run(one, len(roots), workers, progress)
    return cost, hop


def _run(fn: Callable[[int], int], n_tasks: int, workers: int, progress: Progress | None):
    """Run ``fn(k)`` for every ``k`` on ``workers`` threads, reporting progress in order."""
    if workers == 1:
        for k in range(n_tasks):
            fn(k)
            if progress is not None:
                progress(k + 1, n_tasks)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for done, _ in enumerate(pool.map(fn, range(n_tasks)), start=1):
            if progress is not None:
                progress(done, n_tasks)

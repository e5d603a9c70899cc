"""Shortest paths on the directed graph (Algorithm 1, second part).

Both methods return the **target-rooted** layout that :class:`~windgraph.offline.roadmap.Roadmap`
stores, for K root (target) nodes of an N-node graph:

* ``cost_to_go[k, i]``: the least cost of a path from node ``i`` to root ``k``
  (``inf`` where ``i`` cannot reach it). For all pairs (K = N, root ``k`` = node ``k``)
  this is ``D.T``, with ``D`` the paper's updated adjacency matrix.
* ``next_hop[k, i]``: the first node after ``i`` on such a path; ``next_hop[k, root] = root``
  and ``-1`` where unreachable. For all pairs this is ``P.T``, with ``P[i, j]`` the
  paper's path matrix.

Methods (both exact, identical results up to ties between equal-cost paths):

``"dijkstra"`` (default)
    Dijkstra from each target on the **reversed** graph: O(K (E + N log N)) time and
    O(K N) memory. The paper's finest grid (40,401 nodes) with 4 targets needs a few MB.
``"floyd-warshall"``
    The paper's choice: all pairs, O(N^3) time and O(N^2) memory (12 bytes per pair and
    a float64 working copy). Refused, with :class:`~windgraph.errors.MemoryLimitError`,
    when its estimate exceeds ``memory_limit``.
``"implicit"``
    Dijkstra from each target on the implicit stencil graph (edge costs computed on the
    fly, :mod:`windgraph.fields.implicit`): O(N) memory per target and no stored graph; needs
    numba (the ``fast`` extra). Handled by :meth:`Roadmap.build`, which has the problem.

All pairs by ``"dijkstra"`` (``targets=None``) is N searches, ``O(N (E + N log N))``:
for the paper's grids far faster than Floyd-Warshall's ``O(N^3)`` (E is about 80 N at
``r = 5 s``), and with ``dtype=np.float32`` it stores 8 bytes per pair. With
``workers > 1`` the searches run on several cores (:mod:`windgraph.fields.parallel`); the
costs are the same bit for bit, next hops may differ between equal-cost paths.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import MemoryLimitError, WindgraphError
from ..options import DEFAULT_MEMORY_LIMIT, SHORTEST_PATH_METHODS, ShortestPathMethod
from ..validation import check_choice, worker_count

if TYPE_CHECKING:
    import scipy.sparse as sp

    from .parallel import Backend

Method = ShortestPathMethod
METHODS = SHORTEST_PATH_METHODS
Progress = Callable[[int, int], None]


#: scipy.sparse.csgraph's "no predecessor" (its ``NULL_IDX``), written -1 here.
_SCIPY_NO_PREDECESSOR = -9999


def floyd_warshall_memory(n_nodes: int) -> int:
    """Bytes Floyd-Warshall allocates for ``n_nodes``: float64 D + int32 P, N^2 each."""
    return 12 * n_nodes * n_nodes


def target_fields_memory(n_nodes: int, n_targets: int, dtype: type = np.float64) -> int:
    """Bytes of the cost-to-go fields: ``dtype`` cost + int32 next hop per (target, node)."""
    return (np.dtype(dtype).itemsize + 4) * n_nodes * n_targets


#: :func:`dijkstra_fields` in a float type other than float64 runs scipy's Dijkstra on at
#: most this fraction of the targets at once (its float64 distances and int32
#: predecessors, 12 bytes a node and target, then stay within 1.5 / this of float32 fields).
SCIPY_CHUNK_FRACTION = 8


def scipy_chunk(n_targets: int) -> int:
    """Targets per scipy Dijkstra call of :func:`dijkstra_fields` (float32 fields)."""
    return max(1, -(-n_targets // SCIPY_CHUNK_FRACTION))


#: Below this many roots, a search on several cores runs in forked workers
#: (:func:`~windgraph.fields.forked.forked_fields`) where they can fork, not in a pool
#: (numba's threads cost its import, 0.3 s; a process pool its start-up and a copy of
#: the graph); and ``Roadmap.build(workers=None)`` searches here where they cannot.
PARALLEL_MIN_ROOTS = 32


def _check_memory(needed: int, limit: int, what: str) -> None:
    if needed > limit:
        raise MemoryLimitError(
            f"{what} needs about {needed / 2**30:.2f} GiB, more than the memory limit of "
            f"{limit / 2**30:.2f} GiB; raise memory_limit (CLI: --memory-limit GIB) or use "
            f"method='dijkstra' with only the target nodes"
        )


def _to_next_hop(predecessors: NDArray[np.int32], roots: NDArray[np.intp]) -> NDArray[np.int32]:
    """scipy predecessors on the reversed graph -> next hops (in place, int32)."""
    hop = predecessors.astype(np.int32, copy=False)
    hop[hop == _SCIPY_NO_PREDECESSOR] = -1
    hop[np.arange(len(roots)), roots] = roots
    return hop


def search_into(reverse: sp.csr_array, roots: NDArray[np.intp], cost: NDArray[np.floating],
                hop: NDArray[np.int32], rows: NDArray[np.intp]) -> None:
    """Write the fields of ``roots[rows]`` into rows ``rows`` of ``cost`` and ``hop``
    (K, N), by scipy's Dijkstra :func:`scipy_chunk` roots at a time: scipy returns
    float64 distances and int32 predecessors, so that its arrays stay a fraction
    (:data:`SCIPY_CHUNK_FRACTION`) of the fields (all at once, float32 fields peaked at
    twice the memory they were checked for)."""
    from scipy.sparse.csgraph import dijkstra

    step = scipy_chunk(len(roots))
    for a in range(0, len(rows), step):
        part = rows[a:a + step]
        dist, pred = dijkstra(reverse, directed=True, indices=roots[part],
                              return_predecessors=True)
        cost[part] = dist
        hop[part] = _to_next_hop(np.atleast_2d(pred), roots[part])


def dijkstra_fields(
    reverse: sp.csr_array,
    targets: NDArray[np.intp],
    *,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
    dtype: type = np.float64,
    workers: int | None = 1,
    progress: Progress | None = None,
    out: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray[np.floating], NDArray[np.int32]]:
    """Cost-to-go and next hop of every node toward each target.

    Parameters
    ----------
    reverse : csr_array, shape (N, N)
        Reversed graph: ``reverse[j, i] = c(i, j)``.
    targets : ndarray of int, shape (K,)
        Root nodes.
    memory_limit : int
        Bytes the fields may take (not checked when ``out`` is given).
    dtype : numpy float type
        Of the costs (float32: relative rounding ``2**-24``, half the memory).
    workers : int, optional
        Cores to use; ``None`` for all. With 1 (the default) scipy's Dijkstra runs here.
    progress : callable ``progress(done, total)``, optional
        Called as targets complete.
    out : (cost, hop) arrays of shape (K, N), optional
        Where to write (for example memory-mapped, :mod:`windgraph.fields.store`).

    Returns
    -------
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    targets = np.asarray(targets, dtype=np.intp)
    n = reverse.shape[0]
    if out is None:
        _check_memory(target_fields_memory(n, len(targets), dtype), memory_limit,
                      f"cost-to-go fields for {len(targets)} targets")
    if len(targets) == 0:
        return np.zeros((0, n), dtype=dtype), np.zeros((0, n), dtype=np.int32)
    if workers != 1 and progress is None and out is None and len(targets) < (
            PARALLEL_MIN_ROOTS):
        from .forked import forked_fields

        forked = forked_fields(reverse, targets, workers=worker_count(workers, len(targets)),
                               dtype=dtype)
        if forked is not None:
            return forked
    if workers == 1 and progress is None and out is None:
        from scipy.sparse.csgraph import dijkstra

        if np.dtype(dtype) == np.float64:  # scipy's own arrays are the result
            dist, pred = dijkstra(reverse, directed=True, indices=targets,
                                  return_predecessors=True)
            return np.atleast_2d(dist), _to_next_hop(np.atleast_2d(pred), targets)
        cost = np.empty((len(targets), n), dtype=dtype)
        hop = np.empty((len(targets), n), dtype=np.int32)
        search_into(reverse, targets, cost, hop, np.arange(len(targets)))
        return cost, hop
    from .parallel import parallel_fields

    backend: Backend = "scipy" if workers == 1 else "auto"
    return parallel_fields(reverse, targets, out=out, dtype=dtype, workers=workers,
                           backend=backend, progress=progress)


def floyd_warshall_fields(
    reverse: sp.csr_array, *, memory_limit: int = DEFAULT_MEMORY_LIMIT
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """All-pairs shortest paths (the paper's Floyd-Warshall) in the target-rooted layout.

    Running Floyd-Warshall on the reversed graph gives ``D.T`` and ``P.T`` directly:
    the predecessor of ``i`` on the reversed path from ``j`` is the first node after
    ``i`` on the forward path to ``j``.

    Returns
    -------
    cost_to_go : ndarray, shape (N, N)
        ``cost_to_go[j, i] = D[i, j]``.
    next_hop : ndarray of int32, shape (N, N)
        ``next_hop[j, i] = P[i, j]``.
    """
    n = reverse.shape[0]
    _check_memory(floyd_warshall_memory(n), memory_limit, f"Floyd-Warshall on {n} nodes")
    from scipy.sparse.csgraph import floyd_warshall

    dist, pred = floyd_warshall(reverse, directed=True, return_predecessors=True)
    return dist, _to_next_hop(pred, np.arange(n))


def shortest_path_fields(
    reverse: sp.csr_array,
    targets: NDArray[np.intp] | None,
    method: Method = "dijkstra",
    *,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
    dtype: type = np.float64,
    workers: int | None = 1,
    progress: Progress | None = None,
    out: tuple[NDArray, NDArray] | None = None,
) -> tuple[NDArray[np.intp], NDArray[np.floating], NDArray[np.int32]]:
    """Dispatch on ``method``; ``targets=None`` means every node (all pairs).

    ``dtype``, ``workers``, ``progress`` and ``out`` apply to ``"dijkstra"``
    (see :func:`dijkstra_fields`); Floyd-Warshall runs in float64 and its result is cast.

    Returns
    -------
    roots : ndarray of int, shape (K,)
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    check_choice(method, METHODS, "method")
    if method == "implicit":
        raise WindgraphError("method 'implicit' needs the problem: use Roadmap.build or "
                             "windgraph.fields.implicit.implicit_fields")
    n = reverse.shape[0]
    cost: NDArray[np.floating]
    hop: NDArray[np.int32]
    if method == "floyd-warshall":
        cost, hop = floyd_warshall_fields(reverse, memory_limit=memory_limit)
        roots = np.arange(n)
        if targets is not None:
            roots = np.unique(np.asarray(targets, dtype=np.intp))
            cost, hop = cost[roots], hop[roots]
        cost = cost.astype(dtype, copy=False)
        if out is not None:
            out[0][...] = cost
            out[1][...] = hop
            cost, hop = out
        return roots, cost, hop
    roots = np.arange(n) if targets is None else np.unique(np.asarray(targets, np.intp))
    cost, hop = dijkstra_fields(reverse, roots, memory_limit=memory_limit, dtype=dtype,
                                workers=workers, progress=progress, out=out)
    return roots, cost, hop

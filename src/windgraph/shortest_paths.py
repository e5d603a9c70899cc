"""Shortest paths on the directed graph (Algorithm 1, second part).

Both methods return the **target-rooted** layout that :class:`~windgraph.roadmap.Roadmap`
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
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import dijkstra, floyd_warshall

from .errors import MemoryLimitError, WindgraphError

Method = Literal["dijkstra", "floyd-warshall"]
METHODS: tuple[str, ...] = ("dijkstra", "floyd-warshall")

#: Default ceiling of the memory a shortest-path computation may allocate (bytes).
DEFAULT_MEMORY_LIMIT = 4 * 2**30

_SCIPY_NO_PREDECESSOR = -9999


def floyd_warshall_memory(n_nodes: int) -> int:
    """Bytes Floyd-Warshall allocates for ``n_nodes``: float64 D + int32 P, N^2 each."""
    return 12 * n_nodes * n_nodes


def target_fields_memory(n_nodes: int, n_targets: int) -> int:
    """Bytes of the cost-to-go fields: float64 cost + int32 next hop per (target, node)."""
    return 12 * n_nodes * n_targets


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


def dijkstra_fields(
    reverse: sp.csr_array,
    targets: NDArray[np.intp],
    *,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """Cost-to-go and next hop of every node toward each target.

    Parameters
    ----------
    reverse : csr_array, shape (N, N)
        Reversed graph: ``reverse[j, i] = c(i, j)``.
    targets : ndarray of int, shape (K,)
        Root nodes.

    Returns
    -------
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    targets = np.asarray(targets, dtype=np.intp)
    n = reverse.shape[0]
    _check_memory(target_fields_memory(n, len(targets)), memory_limit,
                  f"cost-to-go fields for {len(targets)} targets")
    if len(targets) == 0:
        return np.zeros((0, n)), np.zeros((0, n), dtype=np.int32)
    dist, pred = dijkstra(reverse, directed=True, indices=targets, return_predecessors=True)
    return np.atleast_2d(dist), _to_next_hop(np.atleast_2d(pred), targets)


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
    dist, pred = floyd_warshall(reverse, directed=True, return_predecessors=True)
    return dist, _to_next_hop(pred, np.arange(n))


def shortest_path_fields(
    reverse: sp.csr_array,
    targets: NDArray[np.intp] | None,
    method: Method = "dijkstra",
    *,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.int32]]:
    """Dispatch on ``method``; ``targets=None`` means every node (all pairs).

    Returns
    -------
    roots : ndarray of int, shape (K,)
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    n = reverse.shape[0]
    if method == "floyd-warshall":
        cost, hop = floyd_warshall_fields(reverse, memory_limit=memory_limit)
        roots = np.arange(n)
        if targets is not None:
            roots = np.unique(np.asarray(targets, dtype=np.intp))
            cost, hop = cost[roots], hop[roots]
        return roots, cost, hop
    if method == "dijkstra":
        roots = np.arange(n) if targets is None else np.unique(np.asarray(targets, np.intp))
        cost, hop = dijkstra_fields(reverse, roots, memory_limit=memory_limit)
        return roots, cost, hop
    raise WindgraphError(f"method must be one of {', '.join(METHODS)}, got {method!r}")

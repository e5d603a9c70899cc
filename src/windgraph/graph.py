"""The directed r-disc graph of the paper's Section 3.2 (Algorithm 1, first part).

Two nodes ``i != j`` are joined when ``||v_i - v_j|| <= r`` (relative tolerance
:data:`~windgraph.grid.RADIUS_RTOL`) and the segment between them does not meet a barrier;
the edge ``i -> j`` is weighted by the eq. 10 cost ``c(i, j)`` and exists only where an
admissible control exists. Wind makes ``c(i, j) != c(j, i)``: the graph is directed.

On a regular grid the neighbourhood of every node is the same stencil of index offsets
(:meth:`Grid.stencil`), so the graph is built in vectorised passes over blocks of nodes
times the whole stencil: no Python loop per node or per edge. The result is a
:class:`scipy.sparse.csr_array` whose entry ``[i, j]`` is ``c(i, j)`` (``forward``
orientation) or ``c(j, i)`` (``reverse`` orientation, used to grow cost-to-go fields from
targets). Explicit zeros are edges (a zero-fuel drift), as in :mod:`scipy.sparse.csgraph`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .barriers import any_segment_hits
from .edge_costs import edge_costs
from .problem import Problem

Orientation = Literal["forward", "reverse"]

#: Edges (candidate node pairs) handled per vectorised block; bounds peak memory.
DEFAULT_BLOCK_EDGES = 1 << 21


@dataclass(frozen=True, eq=False)
class Graph:
    """A built graph and what it took.

    Attributes
    ----------
    matrix : scipy.sparse.csr_array, shape (N, N)
        Edge weights; ``matrix[i, j]`` is ``c(i, j)`` when ``orientation == "forward"``
        and ``c(j, i)`` when ``"reverse"``. Missing entries are missing edges.
    orientation : {"forward", "reverse"}
    n_candidates : int
        Ordered node pairs within the radius.
    n_blocked : int
        Pairs dropped because their segment meets a barrier.
    n_infeasible : int
        Pairs dropped because no admissible control flies them (wind too strong).
    """

    matrix: sp.csr_array
    orientation: Orientation
    n_candidates: int
    n_blocked: int
    n_infeasible: int

    @property
    def n_nodes(self) -> int:
        return self.matrix.shape[0]

    @property
    def n_edges(self) -> int:
        return int(self.matrix.nnz)

    def forward(self) -> sp.csr_array:
        """Weights with ``[i, j] = c(i, j)``."""
        return self.matrix if self.orientation == "forward" else self.matrix.T.tocsr()

    def reverse(self) -> sp.csr_array:
        """Weights with ``[j, i] = c(i, j)`` (the transpose)."""
        return self.matrix if self.orientation == "reverse" else self.matrix.T.tocsr()


def build_graph(
    problem: Problem,
    *,
    orientation: Orientation = "forward",
    dtype: type = np.float64,
    block_edges: int = DEFAULT_BLOCK_EDGES,
) -> Graph:
    """Build the directed r-disc graph with eq. 10 weights.

    Parameters
    ----------
    problem : Problem
    orientation : {"forward", "reverse"}
        ``"reverse"`` builds the transpose directly (rows are edge heads), which is what
        target-rooted shortest paths need; it costs the same as ``"forward"``.
    dtype : numpy float type
        Weight type; ``np.float32`` halves the memory at a relative error of about
        ``6e-8`` per edge weight.
    block_edges : int
        Candidate pairs per vectorised block (peak memory is a few dozen bytes each).

    Returns
    -------
    Graph
    """
    grid = problem.grid
    n1, n2 = grid.shape
    offsets = grid.stencil(problem.radius)  # (K, 2), symmetric, sorted
    sign = 1.0 if orientation == "forward" else -1.0
    # displacement tail -> head for each stencil entry (row node + e is the neighbour)
    d_offsets = sign * offsets * grid.spacing  # (K, 2)
    flat_offsets = offsets[:, 0] * n2 + offsets[:, 1]
    rows_per_block = max(1, block_edges // (n2 * len(offsets)))

    indptr = np.zeros(grid.n_nodes + 1, dtype=np.int64)
    indices_parts: list[NDArray[np.int32]] = []
    data_parts: list[NDArray] = []
    n_candidates = n_blocked = n_infeasible = 0
    k2 = np.arange(n2)
    for k1_start in range(0, n1, rows_per_block):
        k1 = np.arange(k1_start, min(n1, k1_start + rows_per_block))
        kk1 = np.repeat(k1, n2)[:, None]  # (n, 1)
        kk2 = np.tile(k2, len(k1))[:, None]
        nb1 = kk1 + offsets[None, :, 0]  # (n, K)
        nb2 = kk2 + offsets[None, :, 1]
        valid = (nb1 >= 0) & (nb1 < n1) & (nb2 >= 0) & (nb2 < n2)
        rows = kk1 * n2 + kk2  # (n, 1)
        cols = rows + flat_offsets[None, :]
        r_idx, e_idx = np.nonzero(valid)
        here = grid.lower + np.stack([kk1[r_idx, 0], kk2[r_idx, 0]], -1) * grid.spacing
        there = here + offsets[e_idx] * grid.spacing
        d = d_offsets[e_idx]
        mid = 0.5 * (here + there)
        weights = edge_costs(d, problem.wind(mid), problem.control, problem.cost, mid)
        keep = np.isfinite(weights)
        n_candidates += len(weights)
        n_infeasible += int(np.count_nonzero(~keep))
        if problem.barriers:
            blocked = any_segment_hits(problem.barriers, here, there)
            n_blocked += int(np.count_nonzero(blocked & keep))
            keep &= ~blocked
        counts = np.zeros(valid.shape, dtype=np.int64)
        counts[r_idx[keep], e_idx[keep]] = 1
        row_nodes = rows[:, 0]
        indptr[row_nodes + 1] = counts.sum(axis=1)
        indices_parts.append(cols[r_idx[keep], e_idx[keep]].astype(np.int32))
        data_parts.append(weights[keep].astype(dtype))
    np.cumsum(indptr, out=indptr)
    indices = np.concatenate(indices_parts) if indices_parts else np.zeros(0, np.int32)
    data = np.concatenate(data_parts) if data_parts else np.zeros(0, dtype)
    index_dtype = np.int32 if len(data) < np.iinfo(np.int32).max else np.int64
    matrix = sp.csr_array(
        (data, indices.astype(index_dtype, copy=False), indptr.astype(index_dtype)),
        shape=(grid.n_nodes, grid.n_nodes),
    )
    matrix.has_sorted_indices = True
    return Graph(
        matrix=matrix,
        orientation=orientation,
        n_candidates=n_candidates,
        n_blocked=n_blocked,
        n_infeasible=n_infeasible,
    )

"""The directed r-disc graph of the paper's Section 3.2 (Algorithm 1, first part).

Two nodes ``i != j`` are joined when ``||v_i - v_j|| <= r`` (relative tolerance
:data:`~windgraph.model.grid.RADIUS_RTOL`) and the segment between them does not meet a barrier;
the edge ``i -> j`` is weighted by the eq. 10 cost ``c(i, j)`` and exists only where an
admissible control exists. Wind makes ``c(i, j) != c(j, i)``: the graph is directed.

On a regular grid the neighbourhood of every node is the same stencil of index offsets
(:meth:`Grid.stencil`), so the graph is built by a loop over **stencil offsets** (and
blocks of grid rows), each pass vectorised over a rectangle of nodes: no Python loop per
node or per edge. For one offset ``o`` the displacement ``d = o * s`` is a constant and
the midpoints form a shifted grid, so

* a wind that is separable by axis (its ``separable_by_axis``: a rotation or a uniform
  wind) is evaluated on two lines of midpoints, and the
  box control's rate interval (one factor per axis) on those lines, then combined by an
  outer max/min; other winds are evaluated on the rectangle of midpoints;
* the closed forms of eq. 10 (time and fuel, box and disk controls) are evaluated by
  :func:`~windgraph.model.edge_costs.edge_costs_xy`, the component form of
  :func:`~windgraph.model.edge_costs.edge_costs` (one implementation), on those broadcast
  shapes (any control set, through its ``rate_interval_xy``); any other running cost
  goes through
  :func:`~windgraph.model.edge_costs.edge_costs` itself;
* the exact barrier test runs only on the nodes whose segment's bounding box meets the
  barrier's bounding box (clipped to the domain), a sub-rectangle per offset.

The result is a :class:`scipy.sparse.csr_array` whose entry ``[i, j]`` is ``c(i, j)``
(``forward`` orientation) or ``c(j, i)`` (``reverse`` orientation, used to grow cost-to-go
fields from targets). Explicit zeros are edges (a zero-fuel drift), as in
:mod:`scipy.sparse.csgraph`. Peak memory is the final CSR arrays (allocated once, at the
number of candidate pairs, then shrunk in place) plus about 30 bytes per candidate pair
of one block (``block_edges``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, cast

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..model.barriers import Barrier
from ..model.costs import FuelCost, TimeCost
from ..model.edge_costs import edge_costs, edge_costs_xy
from ..model.problem import Problem
from ..options import DEFAULT_MEMORY_LIMIT
from ..resources import check_memory, check_memory_limit, graph_build_bytes
from ..validation import check_count, check_float_dtype, check_type

if TYPE_CHECKING:
    import scipy.sparse as sp

Orientation = Literal["forward", "reverse"]

#: Candidate node pairs handled per vectorised block; bounds the working memory.
DEFAULT_BLOCK_EDGES = 1 << 22

#: Padding of a barrier's bounding box, relative to the domain's extent, so that the
#: prefilter never drops a segment the exact test would block.
BOX_PAD_RTOL = 1e-6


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
    problem : Problem or None
        The problem it was built for (:meth:`belongs_to` compares it).
    seconds : float
        Wall time its build took.
    """

    matrix: sp.csr_array
    orientation: Orientation
    n_candidates: int
    n_blocked: int
    n_infeasible: int
    problem: Problem | None = field(default=None, repr=False)
    seconds: float = field(default=0.0, repr=False, compare=False)

    @property
    def n_nodes(self) -> int:
        return self.matrix.shape[0]

    def belongs_to(self, problem: Problem) -> bool:
        """Whether this graph was built for ``problem`` (the same object, or the same
        fingerprint when both have one)."""
        mine = self.problem
        if mine is None:
            return False
        if mine is problem:
            return True
        return bool(mine.fingerprint) and mine.fingerprint == problem.fingerprint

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
    threads: int | None = None,
    memory_limit: int = DEFAULT_MEMORY_LIMIT,
) -> Graph:
    """Build the directed r-disc graph with eq. 10 weights.

    Cost: ``O(E)`` time; memory the final graph (``E`` weights of ``dtype`` and ``E``
    int32 column indices, ``N + 1`` row pointers) plus the working set of one block per
    thread.

    Parameters
    ----------
    problem : Problem
    orientation : {"forward", "reverse"}
        ``"reverse"`` builds the transpose directly (rows are edge heads), which is what
        target-rooted shortest paths need; it costs the same as ``"forward"``.
    dtype : numpy float type
        Weight type. ``np.float32`` halves the weights' memory; each weight is rounded to
        the nearest float32 (relative error at most ``2**-24 ~ 6e-8``). Since all
        weights are non-negative, a path's cost then has a relative error of at most
        ``2**-24`` as well, and the shortest-path costs ``D`` computed on it (summed in
        float64) differ from the float64 ones by at most about ``1.2e-7 * D`` (the
        optimum may switch between near-tied paths, each within that bound).
    block_edges : int
        Candidate pairs per vectorised block (working memory about 30 bytes each).
    threads : int, optional
        Blocks built concurrently (numpy releases the GIL in its array loops). Default:
        up to 2 when the graph has several blocks, else 1.

    memory_limit : int
        Bytes the build may allocate (estimated from the sizes before anything is
        allocated, :func:`windgraph.resources.graph_build_bytes`); above it the build is
        refused with :class:`~windgraph.errors.MemoryLimitError` naming the alternatives.

    Returns
    -------
    Graph

    Examples
    --------
    >>> from windgraph import DiskControl, Grid, Problem, TimeCost, UniformWind, build_graph
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> graph = build_graph(problem)  # 8-neighbourhood (r = 1.5, spacing 1)
    >>> graph.n_nodes, graph.n_edges
    (25, 144)
    >>> float(graph.matrix[0, 5]), float(graph.matrix[5, 0])  # with and against the wind
    (0.3333333333333333, 1.0)
    """
    t0 = time.perf_counter()
    dtype, block_edges, threads = _checked(problem, orientation, dtype, block_edges, threads,
                                           memory_limit)
    sizes = _Sizes.of(problem)
    data, indices, indptr, counts = _fill(problem, orientation, dtype, block_edges, threads,
                                          sizes)
    return _assemble(problem, orientation, data, indices, indptr, sizes, counts,
                     time.perf_counter() - t0)


def _checked(problem: Problem, orientation: str, dtype: type, block_edges: int,
             threads: int | None, memory_limit: int) -> tuple[type, int, int | None]:
    """:func:`build_graph`'s arguments checked (dtype, block_edges, threads), and its
    memory estimate against ``memory_limit``."""
    check_type(problem, Problem, "problem")
    if orientation not in ("forward", "reverse"):
        raise WindgraphError(f"orientation must be 'forward' or 'reverse', got {orientation!r}")
    dtype = check_float_dtype(dtype)
    block_edges = check_count(block_edges, "block_edges")
    if threads is not None:
        threads = check_count(threads, "threads")
    memory_limit = check_memory_limit(memory_limit)
    grid = problem.grid
    check_memory(
        graph_build_bytes(grid.spacing, grid.shape, problem.radius, np.dtype(dtype).itemsize,
                          block_edges, threads or 2),
        memory_limit, f"the graph of {grid.n_nodes} nodes (radius {problem.radius:g})",
        "use method='implicit' (CLI: --method implicit; no stored graph), fewer nodes or a "
        "smaller radius")
    problem.require_finite_wind()
    return dtype, block_edges, threads


@dataclass(frozen=True)
class _Sizes:
    """The CSR arrays' sizes, known before the build: ``n_candidates`` (ordered node
    pairs within the radius: the most edges there can be) and the column index type."""

    n_candidates: int
    index_dtype: type

    @classmethod
    def of(cls, problem: Problem) -> _Sizes:
        n_candidates = n_candidate_pairs(problem)
        small = max(n_candidates, problem.grid.n_nodes) < np.iinfo(np.int32).max
        return cls(n_candidates, np.int32 if small else np.int64)


@dataclass(frozen=True)
class _Counts:
    nnz: int
    n_blocked: int
    n_infeasible: int


def _fill(problem: Problem, orientation: str, dtype: type, block_edges: int,
          threads: int | None, sizes: _Sizes,
          out: tuple[NDArray, NDArray, NDArray] | None = None
          ) -> tuple[NDArray, NDArray, NDArray, _Counts]:
    """The CSR arrays ``(data, indices, indptr)`` of the graph and its counts.

    ``out``: arrays to write them into (``data`` and ``indices`` of ``n_candidates``
    entries, of which the first ``nnz`` are written, and ``indptr`` of ``N + 1``); by
    default they are allocated, and the first two shrunk to ``nnz``.
    """
    grid = problem.grid
    n1, n2 = grid.shape
    offsets = grid.stencil(problem.radius)  # (K, 2), symmetric, sorted
    n_off = len(offsets)
    sign = 1.0 if orientation == "forward" else -1.0
    flat_offsets = (offsets[:, 0] * n2 + offsets[:, 1]).astype(np.int64)
    n_candidates, index_dtype = sizes.n_candidates, sizes.index_dtype
    rows_per_block = max(1, block_edges // max(1, n2 * n_off))
    blocks = [(a, min(n1, a + rows_per_block)) for a in range(0, n1, rows_per_block)]
    plan = _Plan.create(problem, offsets, sign)

    indptr = np.zeros(grid.n_nodes + 1, dtype=np.int64)
    col_base: NDArray[np.signedinteger] = flat_offsets.astype(index_dtype)

    def build(block: tuple[int, int]) -> _Block:
        return _build_block(plan, block, n2, col_base, dtype)

    if len(blocks) == 1 and out is None:  # the common small case: the block's arrays
        part = build(blocks[0])  # are the graph's
        data, indices = part.data, part.indices
        indptr[1:] = part.counts
        nnz, n_blocked, n_infeasible = len(data), part.n_blocked, part.n_infeasible
    else:
        # allocated once at the candidate count (or given), filled block by block, shrunk
        # at the end (unless given)
        if out is None:
            data = np.empty(n_candidates, dtype=dtype)
            indices = np.empty(n_candidates, dtype=index_dtype)
        else:
            data, indices = out[0], out[1]
        nnz = n_blocked = n_infeasible = 0
        if threads is None:
            threads = 2
        for (k1a, k1b), part in zip(blocks, _ordered_map(build, blocks, threads), strict=True):
            m = len(part.data)
            data[nnz : nnz + m] = part.data
            indices[nnz : nnz + m] = part.indices
            indptr[k1a * n2 + 1 : k1b * n2 + 1] = part.counts
            nnz += m
            n_blocked += part.n_blocked
            n_infeasible += part.n_infeasible
    np.cumsum(indptr, out=indptr)
    if out is not None:
        out[2][:] = indptr
        return out[0], out[1], out[2], _Counts(nnz, n_blocked, n_infeasible)
    if nnz < len(data):  # shrink in place (frees the tail; no copy in practice)
        data.resize(nnz, refcheck=False)
        indices.resize(nnz, refcheck=False)
    return data, indices, indptr.astype(index_dtype, copy=False), _Counts(
        nnz, n_blocked, n_infeasible)


def _assemble(problem: Problem, orientation: Orientation, data: NDArray,
              indices: NDArray, indptr: NDArray, sizes: _Sizes, counts: _Counts,
              seconds: float) -> Graph:
    """The :class:`Graph` of the CSR arrays :func:`_fill` made (``data`` and ``indices``
    may be longer than ``counts.nnz``: the first ``nnz`` entries are the graph's)."""
    import scipy.sparse as sp  # here, not at the top: the CLI loads it while a worker
    # process builds the graph (windgraph.offline.background)

    n = problem.grid.n_nodes
    matrix = sp.csr_array((data[: counts.nnz], indices[: counts.nnz], indptr),
                          shape=(n, n))
    matrix.has_sorted_indices = True
    return Graph(
        matrix=matrix,
        orientation=orientation,
        n_candidates=sizes.n_candidates,
        n_blocked=counts.n_blocked,
        n_infeasible=counts.n_infeasible,
        problem=problem,
        seconds=seconds,
    )


# --- the plan: what every block needs ----------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Plan:
    """Per-problem constants of the build: stencil, displacements, barrier boxes."""

    problem: Problem
    offsets: NDArray[np.intp]  # (K, 2)
    steps: NDArray[np.float64]  # (K, 2) o * s: neighbour minus row node
    displacements: NDArray[np.float64]  # (K, 2) tail -> head
    separable_wind: bool
    closed_form: bool
    barrier_boxes: tuple[tuple[Barrier, NDArray[np.float64] | None], ...]
    #: the wind on the mesh's half-spacing lattice (2 N1 - 1, 2 N2 - 1, 2), where every
    #: edge midpoint lies, when the wind tabulates itself (``WindField.on_lattice``)
    midpoint_wind: NDArray[np.float64] | None = None

    @classmethod
    def create(cls, problem: Problem, offsets: NDArray[np.intp], sign: float,
               tabulate_wind: bool = True) -> _Plan:
        grid = problem.grid
        boxes = []
        for barrier in problem.barriers:
            box = barrier_box(barrier, grid.bounds)
            if box is not None and box.size == 0:
                continue  # the barrier does not meet the domain: it blocks nothing
            boxes.append((barrier, box))
        separable = problem.wind.separable_by_axis
        table = None
        if tabulate_wind and not separable:
            n1, n2 = grid.shape
            table = problem.wind.on_lattice(grid.lower, 0.5 * grid.spacing,
                                            (2 * n1 - 1, 2 * n2 - 1))
        return cls(
            problem=problem,
            offsets=offsets,
            steps=offsets * grid.spacing,
            # integer offsets negated before the product: a zero component is +0.0 in
            # both orientations, so an edge's displacement is bit-identical in both builds
            displacements=(int(sign) * offsets) * grid.spacing,
            separable_wind=separable,
            closed_form=problem.cost.closed_form,
            barrier_boxes=tuple(boxes),
            midpoint_wind=table,
        )


def barrier_box(barrier: Barrier, bounds: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Closed bounding box ``[[x1_lo, x1_hi], [x2_lo, x2_hi]]`` of a barrier in the domain.

    Every point of the barrier inside the domain lies in the box (padded by
    :data:`BOX_PAD_RTOL` of the domain's extent). Returns an empty array when the
    barrier does not meet the domain, and ``None`` when no box is known (an unknown
    barrier type: the exact test then runs on every segment).
    """
    b = np.asarray(bounds, dtype=float)
    pad = BOX_PAD_RTOL * float(np.max(b[:, 1] - b[:, 0]))
    box = barrier.bounding_box(b, pad)
    if box is None or box.size == 0:
        return box
    box = box + np.array([-pad, pad])
    lo = np.maximum(box[:, 0], b[:, 0] - pad)
    hi = np.minimum(box[:, 1], b[:, 1] + pad)
    if np.any(lo > hi):
        return np.zeros((0, 2))
    return np.stack([lo, hi], axis=-1)


# --- one block of grid rows --------------------------------------------------------------
@dataclass(frozen=True)
class _Block:
    counts: NDArray[np.int64]  # (rows * N2,) edges per row node
    data: NDArray
    indices: NDArray
    n_blocked: int
    n_infeasible: int


def _build_block(plan: _Plan, block: tuple[int, int], n2: int, col_base, dtype) -> _Block:
    """Weights of every stencil entry of the row nodes with ``k1`` in ``[k1a, k1b)``."""
    grid = plan.problem.grid
    n1 = grid.shape[0]
    k1a, k1b = block
    n_rows = k1b - k1a
    n_off = len(plan.offsets)
    weights = np.full((n_rows, n2, n_off), np.inf)  # row-major: node, then offset
    n_blocked = n_infeasible = 0
    for e, (o1, o2) in enumerate(plan.offsets):
        a1, b1 = max(k1a, -o1), min(k1b, n1 - o1)  # row nodes whose neighbour exists
        a2, b2 = max(0, -o2), min(n2, n2 - o2)
        if a1 >= b1 or a2 >= b2:
            continue
        k1 = np.arange(a1, b1)
        k2 = np.arange(a2, b2)
        here1 = grid.lower[0] + k1 * grid.spacing[0]
        here2 = grid.lower[1] + k2 * grid.spacing[1]
        # the neighbour's coordinates by the node formula (not here + step), so that the
        # midpoint 0.5 * (x_i + x_j) of a pair is the same float in both orientations
        there1 = grid.lower[0] + (k1 + o1) * grid.spacing[0]
        there2 = grid.lower[1] + (k2 + o2) * grid.spacing[1]
        w = _offset_weights(plan, plan.displacements[e], here1, here2, there1, there2)
        infeasible = ~np.isfinite(w)
        n_infeasible += int(np.count_nonzero(infeasible))
        # each unordered pair is tested for barriers in one orientation (lower node first)
        ends = ((here1, here2, there1, there2) if (int(o1), int(o2)) > (0, 0)
                else (there1, there2, here1, here2))
        for barrier, box in plan.barrier_boxes:
            n_blocked += _block_barrier(barrier, box, w, infeasible, *ends)
        weights[a1 - k1a : b1 - k1a, a2:b2, e] = w
    by_node = weights.reshape(n_rows * n2, n_off)
    keep = np.isfinite(by_node)
    counts = np.count_nonzero(keep, axis=1)
    data = by_node[keep].astype(dtype, copy=False)
    nodes = np.arange(k1a * n2, k1b * n2, dtype=col_base.dtype)
    cols = nodes[:, None] + col_base[None, :]
    return _Block(counts, data, cols[keep], n_blocked, n_infeasible)


def _block_barrier(barrier, box, w, infeasible, here1, here2, there1, there2) -> int:
    """Set to ``inf`` the weights of the segments that meet ``barrier``; count them."""
    if box is None:
        s1 = np.ones(len(here1), dtype=bool)
        s2 = np.ones(len(here2), dtype=bool)
    else:
        s1 = (np.maximum(here1, there1) >= box[0, 0]) & (np.minimum(here1, there1) <= box[0, 1])
        s2 = (np.maximum(here2, there2) >= box[1, 0]) & (np.minimum(here2, there2) <= box[1, 1])
    i1 = np.flatnonzero(s1)
    i2 = np.flatnonzero(s2)
    if len(i1) == 0 or len(i2) == 0:
        return 0
    g1, g2 = np.meshgrid(i1, i2, indexing="ij")
    p = np.stack([here1[g1], here2[g2]], axis=-1).reshape(-1, 2)
    q = np.stack([there1[g1], there2[g2]], axis=-1).reshape(-1, 2)
    hit = barrier.segment_hits(p, q).reshape(g1.shape)
    sub = np.ix_(i1, i2)
    newly = hit & ~infeasible[sub]
    w[sub] = np.where(hit, np.inf, w[sub])
    infeasible[sub] |= hit
    return int(np.count_nonzero(newly))


def _offset_weights(plan: _Plan, d, here1, here2, there1, there2) -> NDArray[np.float64]:
    """Eq. 10 weights, shape (len(here1), len(here2)), for one stencil offset."""
    problem = plan.problem
    mid1 = 0.5 * (here1 + there1)
    mid2 = 0.5 * (here2 + there2)
    if plan.separable_wind:
        # w1 depends on x2 only and w2 on x1 only (or on nothing)
        line2 = np.stack([np.zeros_like(mid2), mid2], axis=-1)
        line1 = np.stack([mid1, np.zeros_like(mid1)], axis=-1)
        w0 = problem.wind(line2)[:, 0][None, :]
        w1 = problem.wind(line1)[:, 1][:, None]
    elif plan.midpoint_wind is not None:
        # the midpoints' lattice indices 2 k + o, looked up in the wind's table
        half = 0.5 * problem.grid.spacing
        m1 = np.rint((mid1 - problem.grid.lower[0]) / half[0]).astype(np.intp)
        m2 = np.rint((mid2 - problem.grid.lower[1]) / half[1]).astype(np.intp)
        wind = plan.midpoint_wind[m1[:, None], m2[None, :]]
        w0, w1 = wind[..., 0], wind[..., 1]
    else:
        mids = np.empty((len(mid1), len(mid2), 2))
        mids[..., 0] = mid1[:, None]
        mids[..., 1] = mid2[None, :]
        wind = problem.wind(mids.reshape(-1, 2)).reshape(mids.shape)
        w0, w1 = wind[..., 0], wind[..., 1]
    shape = (len(mid1), len(mid2))
    if plan.closed_form:
        # closed_form holds only for a TimeCost or FuelCost (see _Plan.create)
        cost = cast("TimeCost | FuelCost", problem.cost)
        out = edge_costs_xy(float(d[0]), float(d[1]), w0, w1, problem.control, cost)
        return np.broadcast_to(out, shape).copy() if out.shape != shape else out
    mids = np.empty((*shape, 2))
    mids[..., 0] = mid1[:, None]
    mids[..., 1] = mid2[None, :]
    winds = np.stack(np.broadcast_arrays(w0, w1), axis=-1).reshape(-1, 2)
    dd = np.broadcast_to(d, winds.shape)
    out = edge_costs(dd, winds, problem.control, problem.cost, mids.reshape(-1, 2))
    return out.reshape(shape)


# --- helpers -----------------------------------------------------------------------------
def _ordered_map(fn: Callable, items: list, threads: int) -> Iterator:
    """``map(fn, items)`` in order, at most ``2 * threads`` results held at once."""
    if threads <= 1 or len(items) <= 1:
        yield from map(fn, items)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=threads) as pool:
        pending = []
        window = 2 * threads
        for item in items:
            pending.append(pool.submit(fn, item))
            if len(pending) >= window:
                yield pending.pop(0).result()
        for fut in pending:
            yield fut.result()


def n_candidate_pairs(problem: Problem) -> int:
    """Ordered node pairs within the radius (the edges of a graph without barriers)."""
    n1, n2 = problem.grid.shape
    o = problem.grid.stencil(problem.radius)
    return int(((n1 - np.abs(o[:, 0])) * (n2 - np.abs(o[:, 1]))).sum())


def graph_memory(problem: Problem, dtype: type = np.float64) -> int:
    """Upper bound of the bytes of the built graph's CSR arrays."""
    sizes = _Sizes.of(problem)
    ib = np.dtype(sizes.index_dtype).itemsize
    return sizes.n_candidates * (np.dtype(dtype).itemsize + ib) + (problem.grid.n_nodes + 1) * ib


__all__ = ["Graph", "Orientation", "barrier_box", "build_graph",
           "graph_memory", "n_candidate_pairs"]

"""The graph built in a forked worker process while this process goes on.

A fresh ``windgraph costs`` (or ``plan``, ``simulate``) process spends about as long
importing scipy's shortest paths (:mod:`scipy.sparse.csgraph`, 0.15 to 0.25 s) as it
spends building the paper's s = 1 graph (3.1 million edges). Importing is Python work
that holds the GIL, so a thread gains nothing (measured: the build and the import each
slowed down by as much as they overlapped); a forked process does: it builds the graph
straight into shared memory (:class:`mmap.mmap`, sized beforehand for every candidate
pair) while this process imports, and this process then wraps the arrays as the CSR
matrix, without a copy. The graph is the one :func:`~windgraph.offline.graph.build_graph`
builds, to the bit: the same code fills the same arrays.

The worker is forked only where that is safe (:func:`windgraph.forking.fork_here`: Linux,
no other thread in this process, no address-space limit); elsewhere
:meth:`BackgroundGraph.start` returns ``None`` and the caller builds the graph itself.
If the worker fails (killed, out of memory, an error), :meth:`BackgroundGraph.result`
builds the graph here, which raises whatever the build raises.
"""

from __future__ import annotations

import mmap
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..forking import fork_here, fork_worker, join_worker, stop_worker
from ..model.problem import Problem
from ..options import DEFAULT_MEMORY_LIMIT
from .graph import (
    DEFAULT_BLOCK_EDGES,
    Graph,
    Orientation,
    _assemble,
    _checked,
    _Counts,
    _fill,
    _Sizes,
    build_graph,
)

#: The shared buffer's header: a flag, ``nnz``, ``n_blocked``, ``n_infeasible`` (int64)
#: and the build's seconds (float64), in the first :data:`_HEADER_BYTES`.
_HEADER_BYTES = 64
#: The flag the worker sets once every array is written.
_DONE = 1


class BackgroundGraph:
    """A graph being built by a forked worker process; a context manager.

    Start one with :meth:`start`, collect the graph with :meth:`result`; leaving the
    ``with`` block without it stops the worker (:meth:`cancel`).

    Examples
    --------
    >>> from windgraph import DiskControl, Grid, Problem, TimeCost, UniformWind, build_graph
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> pending = BackgroundGraph.start(problem)  # None where no worker can fork
    >>> graph = pending.result() if pending is not None else build_graph(
    ...     problem, orientation="reverse")
    >>> graph.n_edges, graph.orientation
    (144, 'reverse')
    """

    def __init__(self, problem: Problem, orientation: Orientation, dtype: type,
                 memory_limit: int, sizes: _Sizes, buffer: mmap.mmap, pid: int) -> None:
        self._problem = problem
        self._orientation = orientation
        self._dtype = dtype
        self._memory_limit = memory_limit
        self._sizes = sizes
        self._buffer = buffer
        self._pid: int | None = pid

    @classmethod
    def start(cls, problem: Problem, *, orientation: Orientation = "reverse",
              dtype: type = np.float64, memory_limit: int = DEFAULT_MEMORY_LIMIT
              ) -> BackgroundGraph | None:
        """Fork a worker that builds ``build_graph(problem, orientation=orientation,
        dtype=dtype)``; ``None`` where no worker can fork safely
        (:func:`windgraph.forking.fork_here`) or its shared memory cannot be had.

        The arguments are checked here, before the fork, as :func:`build_graph` checks
        them (a bad one raises here). The worker dies with this process.
        """
        dtype, block_edges, _ = _checked(problem, orientation, dtype, DEFAULT_BLOCK_EDGES,
                                         None, memory_limit)
        if not fork_here():
            return None
        sizes = _Sizes.of(problem)
        try:
            buffer = mmap.mmap(-1, _layout(problem, sizes, dtype)[-1])  # shared, anonymous
        except OSError:  # no room for it (ENOMEM): built by the caller, which says so
            return None
        pid = fork_worker(lambda: _work(problem, orientation, dtype, block_edges, sizes,
                                        buffer))
        if pid is None:  # no process to be had: built by the caller
            buffer.close()
            return None
        return cls(problem, orientation, dtype, memory_limit, sizes, buffer, pid)

    def result(self) -> Graph:
        """The graph, once the worker has built it (or, if it failed, as built here)."""
        if self._pid is None:
            raise WindgraphError("BackgroundGraph.result: the graph was collected or "
                                 "cancelled already")
        pid, self._pid = self._pid, None
        header = np.frombuffer(self._buffer, dtype=np.int64, count=4)
        if not join_worker(pid) or header[0] != _DONE:
            # the pages the failed worker wrote (one killed for memory: most of the
            # graph) are freed before the graph is built again here
            del header
            self._buffer.close()
            return build_graph(self._problem, orientation=self._orientation,
                               dtype=self._dtype, memory_limit=self._memory_limit)
        data, indices, indptr = _arrays(self._problem, self._sizes, self._dtype,
                                        self._buffer)
        counts = _Counts(int(header[1]), int(header[2]), int(header[3]))
        seconds = float(np.frombuffer(self._buffer, dtype=np.float64, count=1, offset=32)[0])
        return _assemble(self._problem, self._orientation, data, indices, indptr,
                         self._sizes, counts, seconds)

    def cancel(self) -> None:
        """Stop the worker, if it still runs (the graph is then not built)."""
        if self._pid is not None:
            pid, self._pid = self._pid, None
            stop_worker(pid)

    def __enter__(self) -> BackgroundGraph:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.cancel()


def _layout(problem: Problem, sizes: _Sizes, dtype: type) -> tuple[int, int, int, int]:
    """Byte offsets of ``data``, ``indices`` and ``indptr`` in the shared buffer, and its
    size (each array 8-byte aligned)."""
    def aligned(n: int) -> int:
        return -(-n // 8) * 8

    index_size = np.dtype(sizes.index_dtype).itemsize
    data_at = _HEADER_BYTES
    indices_at = data_at + aligned(sizes.n_candidates * np.dtype(dtype).itemsize)
    indptr_at = indices_at + aligned(sizes.n_candidates * index_size)
    end = indptr_at + aligned((problem.grid.n_nodes + 1) * index_size)
    return data_at, indices_at, indptr_at, end


def _arrays(problem: Problem, sizes: _Sizes, dtype: type, buffer: mmap.mmap
            ) -> tuple[NDArray, NDArray, NDArray]:
    """``data``, ``indices`` (``n_candidates`` each) and ``indptr`` (N + 1): views of the
    shared buffer."""
    data_at, indices_at, indptr_at, _ = _layout(problem, sizes, dtype)
    n = sizes.n_candidates
    return (np.frombuffer(buffer, dtype=dtype, count=n, offset=data_at),
            np.frombuffer(buffer, dtype=sizes.index_dtype, count=n, offset=indices_at),
            np.frombuffer(buffer, dtype=sizes.index_dtype, count=problem.grid.n_nodes + 1,
                          offset=indptr_at))


def _work(problem: Problem, orientation: Orientation, dtype: type, block_edges: int,
          sizes: _Sizes, buffer: mmap.mmap) -> None:  # pragma: no cover - in the worker
    """The worker's build: fill the shared arrays, then the header (the flag last)."""
    t0 = time.perf_counter()
    out = _arrays(problem, sizes, dtype, buffer)
    *_, counts = _fill(problem, orientation, dtype, block_edges, None, sizes, out)
    np.frombuffer(buffer, dtype=np.float64, count=1, offset=32)[0] = time.perf_counter() - t0
    header = np.frombuffer(buffer, dtype=np.int64, count=4)
    header[1:] = (counts.nnz, counts.n_blocked, counts.n_infeasible)
    header[0] = _DONE


__all__ = ["BackgroundGraph"]

"""Target fields of a few roots searched in forked workers, which inherit the graph.

Where a process pool (:mod:`windgraph.fields.parallel`) would cost more than it saves,
for the few targets of a fleet, its start-up and the copy of the graph into shared
memory: one worker per core is forked (Linux, from a process with no other thread:
:func:`windgraph.forking.fork_here`), inherits the graph without a copy, and writes its
share of the fields into one shared anonymous mapping while this process searches its
own share (the paper's s = 1 graph, 4 targets on 2 cores: 123 to 82 ms). scipy's
Dijkstra searches each root on its own, so the fields are those of one call, to the bit.
"""

from __future__ import annotations

import functools
import mmap

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..forking import fork_here, fork_worker, join_worker, stop_worker
from .shortest_paths import search_into


def forked_fields(reverse: sp.csr_array, roots: NDArray[np.intp], *, workers: int,
                  dtype: type = np.float64
                  ) -> tuple[NDArray[np.floating], NDArray[np.int32]] | None:
    """Cost-to-go and next hop toward each root (as
    :func:`~windgraph.fields.shortest_paths.dijkstra_fields` gives them, bit for bit):
    the roots shared between this process and ``workers - 1`` forked ones; ``None``
    where workers cannot fork here (:func:`windgraph.forking.fork_here`) or the shared
    mapping cannot be had.

    The fields are views of one shared anonymous mapping, shape (K, N) each; a worker
    that fails has its share searched here.
    """
    n_roots, n = len(roots), reverse.shape[0]
    shares = [share for share in np.array_split(np.arange(n_roots), min(workers, n_roots))
              if len(share)]
    if len(shares) < 2 or not fork_here():
        return None
    item = np.dtype(dtype).itemsize
    try:
        buffer = mmap.mmap(-1, max(1, n_roots * n * (item + 4)))  # shared, anonymous
    except OSError:  # no room for it (ENOMEM): searched by the caller
        return None
    size = n_roots * n
    cost: NDArray[np.floating] = np.frombuffer(buffer, dtype=dtype, count=size).reshape(
        n_roots, n)
    hop: NDArray[np.int32] = np.frombuffer(buffer, dtype=np.int32, count=size,
                                           offset=size * item).reshape(n_roots, n)

    def search(share: NDArray[np.intp]) -> None:  # in chunks, as dijkstra_fields does
        search_into(reverse, roots, cost, hop, share)

    working: dict[int, NDArray[np.intp]] = {}  # worker pid -> its share
    left: list[NDArray[np.intp]] = []  # shares no worker searched
    try:
        for share in shares[1:]:
            pid = fork_worker(functools.partial(search, share))
            if pid is None:
                left.append(share)
            else:
                working[pid] = share
        search(shares[0])
        for pid in list(working):
            if not join_worker(pid):
                left.append(working[pid])
            del working[pid]
        for share in left:
            search(share)
    finally:
        for pid in working:  # interrupted: the workers go too
            stop_worker(pid)
    return cost, hop


__all__ = ["forked_fields"]

"""Cost-to-go fields for many targets on all cores (explicit graph).

The fields of different targets are independent Dijkstra searches on the same reversed
graph. Two backends share it between workers without copying it per target:

``"numba"`` (default when numba is installed)
    Threads running the compiled :func:`~windgraph._compiled.kernels.csr_dijkstra`, which
    releases the GIL; the graph is shared by reference.
``"scipy"``
    :func:`scipy.sparse.csgraph.dijkstra` in worker processes (it holds the GIL). The CSR
    arrays are copied once into shared memory (:mod:`multiprocessing.shared_memory`) and
    every worker maps them; each task is a chunk of targets whose rows come back as
    ``dtype`` costs and int32 next hops.

For a few targets, :mod:`windgraph.fields.forked` is the lighter form of the second.

Both give the same costs as :func:`windgraph.fields.shortest_paths.dijkstra_fields` (bit for
bit in float64: the same sums along the same paths; next hops may differ between
equal-cost paths). Results are written into ``out`` arrays, which may be memory-mapped
(:mod:`windgraph.fields.store`), so 1,000 fields need not fit in memory at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from multiprocessing import shared_memory

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.sparse.csgraph import dijkstra

from ..options import BACKENDS, Backend
from ..validation import check_choice, check_fields_out, node_numbers, worker_count
from .shortest_paths import _to_next_hop

Progress = Callable[[int, int], None]

def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:  # pragma: no cover - depends on the environment
        return False
    return True


def parallel_fields(
    reverse: sp.csr_array,
    roots: ArrayLike,
    *,
    out: tuple[NDArray, NDArray] | None = None,
    dtype: type = np.float64,
    workers: int | None = None,
    backend: Backend = "auto",
    progress: Progress | None = None,
    chunk: int | None = None,
) -> tuple[NDArray, NDArray[np.int32]]:
    """Cost-to-go and next hop of every node toward each root, on ``workers`` cores.

    Parameters
    ----------
    reverse : csr_array, shape (N, N)
        Reversed graph, ``reverse[j, i] = c(i, j)``.
    roots : array_like of int, shape (K,)
        Root (target) nodes, in the order of the output rows.
    out : (cost, hop) arrays of shape (K, N), optional
        Where to write (``hop`` int32); for example a :class:`~windgraph.fields.store.FieldStore`.
    dtype : numpy float type
        Of the costs when ``out`` is not given (float32: relative rounding ``2**-24``).
    workers : int, optional
        Threads or processes; default the CPU count.
    backend : {"auto", "numba", "scipy"}
    progress : callable ``progress(done, total)``, optional
        Called in the calling thread as targets complete (``done`` counts targets).
    chunk : int, optional
        Targets per task of the ``"scipy"`` backend.

    Returns
    -------
    cost_to_go : ndarray, shape (K, N)
    next_hop : ndarray of int32, shape (K, N)
    """
    check_choice(backend, BACKENDS, "backend")
    n = reverse.shape[0]
    roots = node_numbers(roots, n, "roots").reshape(-1)
    if out is None:
        out = (np.empty((len(roots), n), dtype=dtype), np.empty((len(roots), n), np.int32))
    check_fields_out(out, len(roots), n)
    cost, hop = out
    if len(roots) == 0:
        return cost, hop
    workers = worker_count(workers, len(roots))
    if backend == "auto":
        backend = "numba" if numba_available() else "scipy"
    if backend == "numba":
        _numba_fields(reverse, roots, cost, hop, workers, progress)
    else:
        _scipy_fields(reverse, roots, cost, hop, workers, progress, chunk)
    return cost, hop


# --- numba threads -----------------------------------------------------------------------
def _numba_fields(reverse, roots, cost, hop, workers, progress) -> None:
    from .. import _compiled as _kernels

    k = _kernels.load()
    indptr, indices, data = reverse.indptr, reverse.indices, reverse.data
    direct = cost.dtype == np.float64

    def one(i: int) -> None:
        dist = cost[i] if direct else np.empty(reverse.shape[0])
        k.csr_dijkstra(indptr, indices, data, int(roots[i]), dist, hop[i])
        if not direct:
            cost[i] = dist

    done = 0
    for _ in _threaded(one, range(len(roots)), workers):
        done += 1
        if progress is not None:
            progress(done, len(roots))


def _threaded(fn, items, workers) -> Iterator:
    if workers == 1:
        yield from map(fn, items)
        return
    with ThreadPoolExecutor(max_workers=workers) as pool:
        yield from pool.map(fn, items)


# --- scipy in processes, graph in shared memory ------------------------------------------
_WORKER: dict = {}


def _share(arrays: dict[str, NDArray]) -> tuple[list, dict]:
    blocks, spec = [], {}
    for name, a in arrays.items():
        shm = shared_memory.SharedMemory(create=True, size=max(1, a.nbytes))
        view = np.ndarray(a.shape, a.dtype, buffer=shm.buf)
        view[...] = a
        blocks.append(shm)
        spec[name] = (shm.name, a.shape, a.dtype.str)
    return blocks, spec


def _worker_init(spec: dict, shape: tuple[int, int]) -> None:
    arrays = {}
    for name, (shm_name, a_shape, a_dtype) in spec.items():
        shm = shared_memory.SharedMemory(name=shm_name)
        _WORKER.setdefault("shm", []).append(shm)
        arrays[name] = np.ndarray(a_shape, np.dtype(a_dtype), buffer=shm.buf)
    _WORKER["graph"] = sp.csr_matrix(
        (arrays["data"], arrays["indices"], arrays["indptr"]), shape=shape, copy=False
    )


def _worker_task(start: int, roots: NDArray[np.int64], dtype: str):
    dist, pred = dijkstra(_WORKER["graph"], directed=True, indices=roots,
                          return_predecessors=True)
    dist = np.atleast_2d(dist)
    pred = _to_next_hop(np.atleast_2d(pred), roots)
    return start, dist.astype(np.dtype(dtype), copy=False), pred


def _scipy_fields(reverse, roots, cost, hop, workers, progress, chunk) -> None:
    n_roots = len(roots)
    if chunk is None:
        chunk = max(1, min(32, -(-n_roots // (4 * workers))))
    starts = range(0, n_roots, chunk)
    done = 0
    for s, dist, pred in _scipy_chunks(reverse, roots, starts, chunk, cost.dtype.str, workers):
        cost[s : s + len(dist)] = dist
        hop[s : s + len(dist)] = pred
        done += len(dist)
        if progress is not None:
            progress(done, n_roots)


def _scipy_chunks(reverse, roots, starts, chunk, dtype: str, workers: int) -> Iterator:
    """``(start, cost rows, next-hop rows)`` of each chunk of roots, as they complete."""
    if workers == 1:
        _WORKER["graph"] = reverse.astype(np.float64, copy=False)
        try:
            for s in starts:
                yield _worker_task(s, roots[s : s + chunk], dtype)
        finally:
            _WORKER.pop("graph", None)
        return
    data = np.asarray(reverse.data, dtype=np.float64)  # scipy searches in float64
    blocks, spec = _share({"data": data, "indices": reverse.indices, "indptr": reverse.indptr})
    try:
        with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init,
                                 initargs=(spec, reverse.shape)) as pool:
            futures = [pool.submit(_worker_task, s, roots[s : s + chunk], dtype) for s in starts]
            for fut in _as_completed(futures):
                yield fut.result()
    finally:
        for shm in blocks:
            shm.close()
            shm.unlink()


def _as_completed(futures):
    from concurrent.futures import as_completed

    return as_completed(futures)

"""Cost-to-go fields on a Dask cluster, written into one memory-mapped field store.

When the targets (or the grid) outgrow one machine, the per-target fields are
independent tasks. :func:`dask_roadmap` splits the roots into chunks, runs each chunk as
one ``dask.distributed`` task, and every task writes its rows straight into the shared
field store (:mod:`windgraph.fields.store`): one ``.npy`` per array, one row per target, so
tasks never write the same bytes. The store must be on a file system every worker sees
(always true for the default local cluster).

The graph travels once per worker: the reversed CSR is scattered (broadcast) for
``method="dijkstra"``; for ``method="implicit"`` only the (small) problem is sent and each
worker computes edge costs on the fly (numba must be installed on the workers).

Needs the ``distributed`` extra (``pip install 'windgraph[distributed]'``).
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike

from .._compiled import MissingDependencyError
from ..errors import WindgraphError
from ..model.problem import Problem
from ..offline.graph import Graph, build_graph
from ..offline.roadmap import Roadmap
from ..validation import at_least, check_choice, check_float_dtype, cpu_count, node_numbers
from .store import FieldStore

if TYPE_CHECKING:
    from .implicit import ImplicitGraph

DistributedMethod = Literal["dijkstra", "implicit"]


def _require_distributed():
    try:
        import distributed
    except ImportError:  # pragma: no cover - depends on the environment
        raise MissingDependencyError(
            "Dask runs need dask.distributed, which is not installed; install the "
            "'distributed' extra: pip install 'windgraph[distributed]'"
        ) from None
    return distributed


_WORKER_GRAPHS: dict[str, ImplicitGraph] = {}


def _chunk_task(payload, method: DistributedMethod, path: str, start: int, roots,
                token: str) -> tuple[int, int]:
    """Worker side: fields of ``roots`` into rows ``start:`` of the store at ``path``."""
    fields = FieldStore.open(path, mode="r+", require_complete=False)
    rows = slice(start, start + len(roots))
    out = (fields.cost_to_go[rows], fields.next_hop[rows])
    if method == "implicit":
        from .implicit import ImplicitGraph, implicit_fields

        if token not in _WORKER_GRAPHS:  # one per run and worker process
            _WORKER_GRAPHS.clear()
            _WORKER_GRAPHS[token] = ImplicitGraph(payload)
        implicit_fields(_WORKER_GRAPHS[token], roots, out=out, workers=1)
    else:
        from .parallel import parallel_fields

        parallel_fields(payload, roots, out=out, workers=1)
    for a in (fields.cost_to_go, fields.next_hop):
        if isinstance(a, np.memmap):  # always, for a store opened "r+"
            a.flush()
    return start, len(roots)


def dask_roadmap(
    problem: Problem,
    targets: ArrayLike | None,
    store: str | os.PathLike,
    *,
    method: DistributedMethod = "dijkstra",
    scheduler: str | None = None,
    client=None,
    n_workers: int | None = None,
    chunk: int = 16,
    dtype: type = np.float32,
    graph: Graph | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Roadmap:
    """Cost-to-go fields toward ``targets`` on Dask, into a field store at ``store``.

    Parameters
    ----------
    problem : Problem
    targets : array_like of int, shape (K,), or None
        Root nodes (sorted and made unique, as in :meth:`Roadmap.build`); ``None`` for
        all pairs.
    store : path
        Directory of the field store (replaced); shared by every worker.
    method : {"dijkstra", "implicit"}
        Explicit graph (built here, scattered once per worker) or implicit graph.
    scheduler : str, optional
        Address of a running scheduler (``"tcp://host:8786"``); default a local cluster
        of ``n_workers`` single-threaded worker processes, closed afterwards.
    client : distributed.Client, optional
        An existing client (takes precedence over ``scheduler``).
    chunk : int
        Targets per task.
    dtype : numpy float type
        Of the stored costs.
    progress : callable ``progress(done, total)``, optional
        Called here as chunks complete (``done`` counts targets).

    Returns
    -------
    Roadmap
        Memory-mapping the store.
    """
    distributed = _require_distributed()
    check_choice(method, ("dijkstra", "implicit"), "method")
    at_least(chunk, 1, "chunk")
    n = problem.grid.n_nodes
    roots = np.arange(n) if targets is None else np.unique(node_numbers(targets, n, "targets"))
    dtype = check_float_dtype(dtype)  # here, not on a worker once the cluster is up
    fields = FieldStore.create(store, roots, n, dtype=dtype)
    try:
        return _fill_store(problem, fields, roots, method, graph, client, scheduler,
                           n_workers, chunk, progress, distributed)
    except BaseException:  # a worker's error, an unreachable scheduler, Ctrl-C: no
        fields.abort()     # half-written store is left beside the output
        raise


def _fill_store(problem, fields, roots, method, graph, client, scheduler, n_workers, chunk,
                progress, distributed) -> Roadmap:
    """:func:`dask_roadmap`'s work once the store is created: its rows, then finalized."""
    n = problem.grid.n_nodes
    dtype = fields.cost_to_go.dtype
    path = os.fspath(fields.path)
    info: dict = {"nodes": n, "dtype": np.dtype(dtype).name, "backend": "dask"}
    if method == "dijkstra":
        if graph is None:
            graph = build_graph(problem, orientation="reverse")
        payload = graph.reverse()
        info.update(edges=graph.n_edges, blocked_pairs=graph.n_blocked,
                    infeasible_pairs=graph.n_infeasible)
    else:
        from .implicit import ImplicitGraph

        ImplicitGraph(problem)  # refuse an unsupported problem here, not on a worker
        payload = problem
        info.update(edges=None)

    own = None
    if client is None:
        if scheduler is not None:
            try:
                client = own = distributed.Client(scheduler)
            except OSError as exc:  # unreachable, refused, timed out
                raise WindgraphError(f"scheduler {scheduler!r}: {exc}") from None
        else:
            workers = n_workers or cpu_count()
            cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1,
                                               processes=True, dashboard_address=None)
            client = own = distributed.Client(cluster)
    try:
        payload_ref = client.scatter(payload, broadcast=True)
        token = uuid.uuid4().hex
        futures = [
            client.submit(_chunk_task, payload_ref, method, path, s, roots[s : s + chunk],
                          token, pure=False)
            for s in range(0, len(roots), chunk)
        ]
        done = 0
        for fut in distributed.as_completed(futures):
            _, m = fut.result()
            done += m
            if progress is not None:
                progress(done, len(roots))
    finally:
        if own is not None:
            cluster = getattr(own, "cluster", None)
            own.close()
            if cluster is not None and scheduler is None:
                cluster.close()
    roadmap = Roadmap(problem.grid, roots, fields.cost_to_go, fields.next_hop, method,
                      problem.fingerprint, info)
    return Roadmap.load(fields.finalize(roadmap._meta()), mmap=True)

"""The roadmap: the off-line part's product, and the only thing the on-line part reads.

A :class:`Roadmap` stores, for K root nodes (the targets, or every node), the cost-to-go
field and the next-hop field of every node (see :mod:`windgraph.fields.shortest_paths` for the
layout), whichever method built it. It answers vectorised queries for arrays of node
pairs (:meth:`Roadmap.cost`, :meth:`Roadmap.next_node`), reconstructs paths, and is saved
to / loaded from an ``.npz`` file (or a directory field store, :mod:`windgraph.fields.store`),
written atomically. With ``Roadmap.load(path, mmap=True)`` the fields are memory-mapped,
not read: a roadmap of 1,000 targets (or all pairs) costs no memory until it is queried.

Scale (see :meth:`Roadmap.build`): ``workers`` runs the searches on several cores,
``dtype=np.float32`` halves the cost fields (relative rounding ``2**-24``), ``store``
writes the fields straight into a memory-mapped directory, and ``method="implicit"``
never stores the graph.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import RoadmapMismatchError, WindgraphError
from ..fields.shortest_paths import (
    DEFAULT_MEMORY_LIMIT,
    METHODS,
    Method,
    Progress,
    shortest_path_fields,
)
from ..fields.store import FieldStore, is_store, npz_memmap
from ..io.files import atomic_write
from ..model.grid import Grid
from ..model.problem import Problem
from ..validation import check_choice, cpu_count, node_numbers
from .graph import Graph, build_graph

#: Below this many roots, ``workers=None`` runs the searches serially (no start-up cost).
PARALLEL_MIN_ROOTS = 32

ROADMAP_FILE_VERSION = 1


@dataclass(frozen=True, eq=False)
class Roadmap:
    """Cost-to-go and next-hop fields toward K root nodes of a grid graph.

    Attributes
    ----------
    grid : Grid
    roots : ndarray of intp, shape (K,)
        Root (target) node numbers, sorted and unique.
    cost_to_go : ndarray, shape (K, N)
        ``cost_to_go[k, i]``: least cost from node ``i`` to ``roots[k]``; ``inf`` if none.
    next_hop : ndarray of int32, shape (K, N)
        First node after ``i`` on that path; ``roots[k]`` at the root, ``-1`` if none.
    method : str
        Shortest-path method that built it.
    fingerprint : str
        :attr:`Problem.fingerprint` of the problem it was built for.
    info : dict
        Graph size and build timings (``nodes``, ``edges``, ``seconds_graph``, ...).
    """

    grid: Grid
    roots: NDArray[np.intp]
    cost_to_go: NDArray[np.floating]
    next_hop: NDArray[np.int32]
    method: str
    fingerprint: str = ""
    info: dict = field(default_factory=dict)

    # --- construction -----------------------------------------------------------------
    @classmethod
    def build(
        cls,
        problem: Problem,
        targets: ArrayLike | None = None,
        *,
        method: Method = "dijkstra",
        memory_limit: int = DEFAULT_MEMORY_LIMIT,
        graph: Graph | None = None,
        dtype: type = np.float64,
        workers: int | None = None,
        progress: Progress | None = None,
        store: str | os.PathLike | None = None,
    ) -> Roadmap:
        """Run the off-line part: build the graph, then shortest paths to ``targets``.

        Parameters
        ----------
        problem : Problem
        targets : array_like of int, shape (K,), optional
            Root node numbers; ``None`` for all pairs (every node a root).
        method : {"dijkstra", "floyd-warshall", "implicit"}
            See :mod:`windgraph.fields.shortest_paths`. ``"implicit"`` builds no graph (numba).
        memory_limit : int
            Bytes the shortest-path step may allocate before it refuses (the fields in
            memory; a ``store`` is on disk and not limited).
        graph : Graph, optional
            A graph already built for ``problem`` (any orientation).
        dtype : numpy float type
            Of the stored costs; ``np.float32`` halves them (relative error ``2**-24``).
        workers : int, optional
            Cores for the searches; default all of them when there are at least
            :data:`PARALLEL_MIN_ROOTS` roots, else 1.
        progress : callable ``progress(done, total)``, optional
            Called as target fields complete (``total`` = number of roots).
        store : path, optional
            Write the fields into a directory field store there (replacing it) and return
            a roadmap that memory-maps it.

        Examples
        --------
        >>> from windgraph import DiskControl, Grid, Problem, Roadmap, TimeCost, UniformWind
        >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
        >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
        >>> roadmap = Roadmap.build(problem, [20])  # the field toward node 20, at (4, 0)
        >>> float(roadmap.cost(0, 20))  # from (0, 0): 4 length units at ground speed 3
        1.3333333333333333
        >>> roadmap.path(0, 20)  # node k1 * 5 + k2 sits at (k1, k2)
        array([ 0,  5, 10, 15, 20])
        """
        check_choice(method, METHODS, "method")
        n = problem.grid.n_nodes
        roots = (np.arange(n) if targets is None
                 else np.unique(node_numbers(targets, n, "targets")))
        if workers is None:
            workers = 1 if len(roots) < PARALLEL_MIN_ROOTS else cpu_count()
        fields = None
        if store is not None:
            fields = FieldStore.create(store, roots, n, dtype=dtype)
        out = None if fields is None else fields.out
        t0 = time.perf_counter()
        info: dict = {}
        if method == "implicit":
            from ..fields.implicit import ImplicitGraph, implicit_fields

            implicit = ImplicitGraph(problem)
            t1 = time.perf_counter()
            cost, hop = implicit_fields(implicit, roots, dtype=dtype, workers=workers,
                                        progress=progress, out=out)
            info.update(nodes=n, edges=None)
        else:
            if graph is None:
                graph = build_graph(problem, orientation="reverse")
            t1 = time.perf_counter()
            roots, cost, hop = shortest_path_fields(
                graph.reverse(), None if targets is None else roots, method,
                memory_limit=memory_limit, dtype=dtype, workers=workers, progress=progress,
                out=out,
            )
            info.update(nodes=graph.n_nodes, edges=graph.n_edges,
                        blocked_pairs=graph.n_blocked, infeasible_pairs=graph.n_infeasible)
        t2 = time.perf_counter()
        info.update(seconds_graph=t1 - t0, seconds_shortest_paths=t2 - t1,
                    dtype=np.dtype(dtype).name, workers=workers)
        roadmap = cls(problem.grid, roots, cost, hop, method, problem.fingerprint, info)
        if fields is not None:
            fields.finalize(roadmap._meta())
            return cls.load(fields.path, mmap=True)
        return roadmap

    # --- queries ----------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.grid.n_nodes

    @property
    def is_all_pairs(self) -> bool:
        return len(self.roots) == self.n_nodes

    def _nodes(self, nodes: ArrayLike, what: str) -> NDArray[np.intp]:
        """Node numbers as intp, checked to lie in ``0..N-1`` (never wrapped)."""
        return node_numbers(nodes, self.n_nodes, what)

    def root_index(self, targets: ArrayLike) -> NDArray[np.intp]:
        """Row of each target node in the fields; error if a node is not a root."""
        if self.is_all_pairs:
            return self._nodes(targets, "targets")
        t = np.asarray(targets).astype(np.intp)
        if len(self.roots) == 0:
            if t.size:
                raise WindgraphError(f"node {int(t.flat[0])} is not a root of this roadmap "
                                     "(it has no roots); build it with that target")
            return t
        k = np.searchsorted(self.roots, t)
        k = np.minimum(k, len(self.roots) - 1)
        bad = self.roots[k] != t
        if np.any(bad):
            raise WindgraphError(
                f"node {int(t[bad].flat[0])} is not a root of this roadmap (roots: "
                f"{self.roots[:8].tolist()}{'...' if len(self.roots) > 8 else ''}); "
                "build it with that target"
            )
        return k

    def cost(self, sources: ArrayLike, targets: ArrayLike) -> NDArray[np.float64]:
        """Estimated least cost ``D[source, target]`` for broadcastable node arrays."""
        s, t = np.broadcast_arrays(self._nodes(sources, "sources"), np.asarray(targets))
        return np.asarray(self.cost_to_go[self.root_index(t), s], dtype=np.float64)

    def next_node(self, sources: ArrayLike, targets: ArrayLike) -> NDArray[np.int32]:
        """``P[source, target]``: the next node toward ``target``; ``-1`` if unreachable."""
        s, t = np.broadcast_arrays(self._nodes(sources, "sources"), np.asarray(targets))
        return np.asarray(self.next_hop[self.root_index(t), s])

    def path(self, source: int, target: int) -> NDArray[np.intp]:
        """Node sequence of a shortest path ``source -> target`` (empty if unreachable)."""
        k = int(self.root_index(np.asarray([target]))[0])
        source = int(self._nodes(source, "source"))
        hops = self.next_hop[k]
        if hops[source] < 0:
            return np.zeros(0, dtype=np.intp)
        out = [int(source)]
        while out[-1] != target:
            out.append(int(hops[out[-1]]))
            if len(out) > self.n_nodes:  # pragma: no cover - would mean a corrupt field
                raise WindgraphError("next-hop field has a cycle")
        return np.asarray(out, dtype=np.intp)

    @property
    def D(self) -> NDArray[np.floating]:
        """The paper's all-pairs cost matrix ``D[i, j]`` (all-pairs roadmaps only)."""
        self._require_all_pairs("D")
        return self.cost_to_go.T

    @property
    def P(self) -> NDArray[np.int32]:
        """The paper's path matrix ``P[i, j]`` (all-pairs roadmaps only)."""
        self._require_all_pairs("P")
        return self.next_hop.T

    def _require_all_pairs(self, what: str) -> None:
        if not self.is_all_pairs:
            raise WindgraphError(
                f"{what} needs an all-pairs roadmap; this one has {len(self.roots)} roots"
            )

    # --- files ------------------------------------------------------------------------
    def _meta(self) -> dict:
        return {
            "version": ROADMAP_FILE_VERSION,
            "grid": self.grid.to_dict(),
            "method": self.method,
            "fingerprint": self.fingerprint,
            "info": self.info,
        }

    def save(self, path: str | os.PathLike, *, format: str | None = None) -> Path:
        """Write to ``path`` atomically: the file (or directory) is whole or absent.

        Parameters
        ----------
        path : path
        format : {"npz", "dir"}, optional
            ``"npz"``: one uncompressed ``.npz`` file (memory-mappable by
            :meth:`load`); ``"dir"``: a directory field store (:mod:`windgraph.fields.store`).
            Default: ``"dir"`` when ``path`` is an existing field store, else ``"npz"``.
        """
        path = Path(path)
        if format is None:
            format = "dir" if is_store(path) else "npz"
        if format not in ("npz", "dir"):
            raise WindgraphError(f"format must be 'npz' or 'dir', got {format!r}")
        if format == "dir":
            tmp = Path(tempfile.mkdtemp(dir=path.parent if path.parent.exists() else None,
                                        prefix=f".{path.name}."))
            try:
                fields = FieldStore.create(tmp / "store", self.roots, self.n_nodes,
                                           dtype=self.cost_to_go.dtype)
                fields.cost_to_go[...] = self.cost_to_go
                fields.next_hop[...] = self.next_hop
                fields.finalize(self._meta())
                del fields
                _replace_dir(tmp / "store", path)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            return path
        arrays = {
            "roots": self.roots,
            "cost_to_go": np.asarray(self.cost_to_go),
            "next_hop": np.asarray(self.next_hop),
            "meta": np.array(json.dumps(self._meta())),
        }
        # numpy's stubs let **arrays fill savez's bool allow_pickle: a stub limitation
        atomic_write(path, lambda f: np.savez(f, **arrays))  # type: ignore[arg-type]
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, *, mmap: bool = False) -> Roadmap:
        """Read a roadmap written by :meth:`save` (an ``.npz`` file or a field store).

        With ``mmap=True`` the cost and next-hop fields are memory-mapped read-only
        (nothing is read until queried); otherwise they are read into memory.
        """
        try:
            if is_store(path):
                fields = FieldStore.open(path, mode="r")
                meta = fields.meta
                roots, cost, hop = fields.roots, fields.cost_to_go, fields.next_hop
                if not mmap:
                    cost, hop = np.array(cost), np.array(hop)
            else:
                with np.load(path, allow_pickle=False) as z:
                    meta = json.loads(str(z["meta"]))
                    roots = z["roots"]
                    if not mmap:
                        cost, hop = z["cost_to_go"], z["next_hop"]
                if mmap:
                    cost = npz_memmap(path, "cost_to_go")
                    hop = npz_memmap(path, "next_hop")
        except (OSError, KeyError, ValueError) as exc:
            raise WindgraphError(f"cannot read roadmap {os.fspath(path)!r}: {exc}") from None
        if meta.get("version") != ROADMAP_FILE_VERSION:
            raise WindgraphError(f"roadmap {os.fspath(path)!r} has an unsupported version")
        grid = Grid.from_bounds(meta["grid"]["bounds"], tuple(meta["grid"]["shape"]))
        return cls(grid, roots.astype(np.intp), cost, hop, meta["method"],
                   meta["fingerprint"], meta["info"])

    def check_matches(self, problem: Problem, targets: ArrayLike | None = None) -> None:
        """Raise :class:`RoadmapMismatchError` unless built for ``problem`` and ``targets``."""
        if not self.fingerprint or self.fingerprint != problem.fingerprint:
            raise RoadmapMismatchError(
                "the roadmap was built for a different problem (grid, radius, wind, control, "
                "cost or barriers differ)"
            )
        if targets is not None:
            self.root_index(np.asarray(targets))


def _replace_dir(src: Path, dst: Path) -> None:
    """Move directory ``src`` to ``dst``, replacing ``dst`` (a file or a store)."""
    dst = Path(dst)
    if dst.exists():
        old = dst.with_name(f".{dst.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(dst, old)
        os.replace(src, dst)
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)
    else:
        os.replace(src, dst)

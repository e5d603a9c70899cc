"""The roadmap: the off-line part's product, and the only thing the on-line part reads.

A :class:`Roadmap` stores, for K root nodes (the targets, or every node), the cost-to-go
field and the next-hop field of every node (see :mod:`windgraph.shortest_paths` for the
layout), whichever method built it. It answers vectorised queries for arrays of node
pairs (:meth:`Roadmap.cost`, :meth:`Roadmap.next_node`), reconstructs paths, and is saved
to / loaded from an ``.npz`` file, written atomically.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import RoadmapMismatchError, WindgraphError
from .graph import Graph, build_graph
from .grid import Grid
from .problem import Problem
from .shortest_paths import DEFAULT_MEMORY_LIMIT, METHODS, Method, shortest_path_fields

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
    ) -> Roadmap:
        """Run the off-line part: build the graph, then shortest paths to ``targets``.

        Parameters
        ----------
        problem : Problem
        targets : array_like of int, shape (K,), optional
            Root node numbers; ``None`` for all pairs (every node a root).
        method : {"dijkstra", "floyd-warshall"}
        memory_limit : int
            Bytes the shortest-path step may allocate before it refuses.
        graph : Graph, optional
            A graph already built for ``problem`` (any orientation).
        """
        if method not in METHODS:
            raise WindgraphError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        t0 = time.perf_counter()
        if graph is None:
            graph = build_graph(problem, orientation="reverse")
        t1 = time.perf_counter()
        roots, cost, hop = shortest_path_fields(
            graph.reverse(), None if targets is None else np.asarray(targets), method,
            memory_limit=memory_limit,
        )
        t2 = time.perf_counter()
        info = {
            "nodes": graph.n_nodes,
            "edges": graph.n_edges,
            "blocked_pairs": graph.n_blocked,
            "infeasible_pairs": graph.n_infeasible,
            "seconds_graph": t1 - t0,
            "seconds_shortest_paths": t2 - t1,
        }
        return cls(problem.grid, roots, cost, hop, method, problem.fingerprint, info)

    # --- queries ----------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.grid.n_nodes

    @property
    def is_all_pairs(self) -> bool:
        return len(self.roots) == self.n_nodes

    def root_index(self, targets: ArrayLike) -> NDArray[np.intp]:
        """Row of each target node in the fields; error if a node is not a root."""
        t = np.asarray(targets, dtype=np.intp)
        if self.is_all_pairs:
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
        s, t = np.broadcast_arrays(np.asarray(sources, np.intp), np.asarray(targets, np.intp))
        return np.asarray(self.cost_to_go[self.root_index(t), s], dtype=np.float64)

    def next_node(self, sources: ArrayLike, targets: ArrayLike) -> NDArray[np.int32]:
        """``P[source, target]``: the next node toward ``target``; ``-1`` if unreachable."""
        s, t = np.broadcast_arrays(np.asarray(sources, np.intp), np.asarray(targets, np.intp))
        return self.next_hop[self.root_index(t), s]

    def path(self, source: int, target: int) -> NDArray[np.intp]:
        """Node sequence of a shortest path ``source -> target`` (empty if unreachable)."""
        k = int(self.root_index(np.asarray([target]))[0])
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
    def save(self, path: str | os.PathLike) -> Path:
        """Write to ``path`` (``.npz``) atomically: the file is whole or absent."""
        path = Path(path)
        meta = {
            "version": ROADMAP_FILE_VERSION,
            "grid": self.grid.to_dict(),
            "method": self.method,
            "fingerprint": self.fingerprint,
            "info": self.info,
        }
        arrays = {
            "roots": self.roots,
            "cost_to_go": self.cost_to_go,
            "next_hop": self.next_hop,
            "meta": np.array(json.dumps(meta)),
        }
        atomic_write(path, lambda f: np.savez(f, **arrays))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, *, mmap: bool = False) -> Roadmap:
        """Read a roadmap written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                roots, cost, hop = z["roots"], z["cost_to_go"], z["next_hop"]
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


def atomic_write(path: Path, write) -> None:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it over it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise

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
import time
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.lib import format as npy_format
from numpy.typing import ArrayLike, NDArray

from ..errors import RoadmapMismatchError, WindgraphError
from ..fields.shortest_paths import (
    DEFAULT_MEMORY_LIMIT,
    METHODS,
    PARALLEL_MIN_ROOTS,
    Method,
    Progress,
    scipy_chunk,
    shortest_path_fields,
)
from ..fields.store import (
    MAX_META_BYTES,
    FieldStore,
    check_field_headers,
    looks_like_store,
    npz_memmap,
    parse_npy_header,
)
from ..forking import fork_here
from ..io.files import NPZ_OUTPUT_MEMBERS, atomic_write
from ..model.grid import Grid
from ..model.problem import Problem
from ..resources import (
    check_disk,
    check_memory,
    check_memory_limit,
    fields_bytes,
    stencil_counts,
)
from ..validation import (
    as_node_indices,
    check_count,
    check_float_dtype,
    check_type,
    cpu_count,
)
from .graph import Graph, build_graph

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

    def __post_init__(self) -> None:
        """The layout every query and kernel relies on (shapes and types; values are
        checked by :meth:`load` and, for the rows a flight uses, by :meth:`check_rows`)."""
        if not isinstance(self.grid, Grid):
            raise WindgraphError(f"grid must be a Grid, got {type(self.grid).__name__}")
        n = self.grid.n_nodes
        roots, cost, hop = self.roots, self.cost_to_go, self.next_hop
        if not all(isinstance(a, np.ndarray) for a in (roots, cost, hop)):
            raise WindgraphError("roots, cost_to_go and next_hop must be numpy arrays")
        k = roots.shape[0] if roots.ndim == 1 else -1
        if roots.dtype.kind not in "iu" or k < 0 or k > n:
            raise WindgraphError(f"roots must be at most {n} integer node numbers, shape (K,)")
        if cost.shape != (k, n) or cost.dtype.type not in (np.float32, np.float64):
            raise WindgraphError(f"cost_to_go must be float32/float64 of shape ({k}, {n}), got "
                                 f"{cost.dtype} {cost.shape}")
        if hop.shape != (k, n) or hop.dtype != np.int32:
            raise WindgraphError(f"next_hop must be int32 of shape ({k}, {n}), got "
                                 f"{hop.dtype} {hop.shape}")

    def check_rows(self, rows: ArrayLike) -> None:
        """Raise unless the next hops of field rows ``rows`` are node numbers or -1.

        What a compiled flight reads, checked before it reads it (O(rows x N)).
        """
        n = self.n_nodes
        for r in np.unique(np.asarray(rows, dtype=np.intp)):
            h = np.asarray(self.next_hop[r])
            if not np.all((h >= -1) & (h < n)):
                raise WindgraphError(f"roadmap field {int(r)} has next hops outside [-1, {n})")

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
            A graph already built for ``problem`` (any orientation); ``info``'s
            ``seconds_graph`` is then the seconds its build took.
        dtype : numpy float type
            Of the stored costs; ``np.float32`` halves them (relative error ``2**-24``).
        workers : int, optional
            Cores for the searches; default all of them when there are at least
            :data:`~windgraph.fields.shortest_paths.PARALLEL_MIN_ROOTS` roots or, for
            ``"dijkstra"`` of two or more roots into float64 fields in memory without
            ``progress``, where workers can fork here
            (:func:`~windgraph.fields.forked.forked_fields`); else 1.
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
        check_type(problem, Problem, "problem")
        if not isinstance(method, str) or method not in METHODS:
            raise WindgraphError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
        n = problem.grid.n_nodes
        dtype = check_float_dtype(dtype)
        memory_limit = check_memory_limit(memory_limit)
        if workers is not None:
            workers = check_count(workers, "workers")
        if progress is not None and not callable(progress):
            raise WindgraphError(f"progress must be callable, got {type(progress).__name__}")
        if graph is not None:
            if not isinstance(graph, Graph):
                raise WindgraphError(f"graph must be a Graph, got {type(graph).__name__}")
            if graph.n_nodes != n or not graph.belongs_to(problem):
                raise WindgraphError("graph was not built for this problem (build it with "
                                     "build_graph(problem) or leave graph out)")
            if method == "implicit":
                raise WindgraphError("method 'implicit' builds no graph; leave graph out")
        if targets is not None:
            if isinstance(targets, str | bytes):
                raise WindgraphError("targets must be integer node numbers")
            try:
                given = np.asarray(targets)
            except (TypeError, ValueError):
                raise WindgraphError("targets must be integer node numbers") from None
            if given.ndim > 1:
                raise WindgraphError(
                    f"targets must be node numbers, shape (K,), got shape {given.shape} "
                    "(positions? use grid.nearest_node)")
            if given.dtype.kind == "f" and given.size and np.all(np.isfinite(given)) and not \
                    np.all(np.mod(given, 1) == 0):
                raise WindgraphError(
                    f"targets must be integer node numbers, got {given.ravel()[:4].tolist()}"
                    " (positions? use grid.nearest_node)")
            roots = np.unique(as_node_indices(targets, "targets", n).reshape(-1))
        n_roots = n if targets is None else len(roots)
        if workers is None:
            # few roots: searched in forked workers where they are cheap (forked_fields:
            # scipy's Dijkstra into memory, with no progress to report), else here; one
            # root is never shared (several workers would search it in a thread pool);
            # float32 fields are searched here a chunk at a time, as estimated ("search
            # chunks" in _check_build_resources)
            forked = (method == "dijkstra" and store is None and progress is None
                      and n_roots >= 2 and np.dtype(dtype) == np.float64 and fork_here())
            workers = cpu_count() if n_roots >= PARALLEL_MIN_ROOTS or forked else 1
        _check_build_resources(problem, method, n_roots, dtype, workers, memory_limit,
                               store, graph)
        if targets is None:  # all pairs: every node a root, allocated once estimated
            roots = np.arange(n)
        fields = None
        if store is not None:
            fields = FieldStore.create(store, roots, n, dtype=dtype)
        try:
            return cls._build(problem, targets, roots, method, memory_limit, graph, dtype,
                              workers, progress, fields)
        except BaseException:
            if fields is not None:
                fields.abort()
            raise

    @classmethod
    def _build(cls, problem, targets, roots, method, memory_limit, graph, dtype, workers,
               progress, fields) -> Roadmap:
        n = problem.grid.n_nodes
        out = None if fields is None else fields.out
        t0 = time.perf_counter()
        info: dict = {}
        if method == "implicit":
            from ..fields.implicit import ImplicitGraph, implicit_fields

            problem.require_finite_wind()
            implicit = ImplicitGraph(problem)
            t1 = time.perf_counter()
            cost, hop = implicit_fields(implicit, roots, dtype=dtype, workers=workers,
                                        progress=progress, out=out)
            info.update(nodes=n, edges=None)
        else:
            if graph is None:
                graph = build_graph(problem, orientation="reverse", memory_limit=memory_limit)
            t1 = time.perf_counter()
            t0 = t1 - graph.seconds  # the seconds its build took (here, or a given one's)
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
            final = fields.finalize(roadmap._meta())
            return cls.load(final, mmap=True)
        return roadmap

    # --- queries ----------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.grid.n_nodes

    @property
    def is_all_pairs(self) -> bool:
        return len(self.roots) == self.n_nodes

    def _nodes(self, nodes: ArrayLike, what: str) -> NDArray[np.intp]:
        """Node numbers as intp, checked to lie in ``0..N-1`` (never wrapped or truncated)."""
        return as_node_indices(nodes, what, self.n_nodes)

    def root_index(self, targets: ArrayLike) -> NDArray[np.intp]:
        """Row of each target node in the fields; error if a node is not a root."""
        t = self._nodes(targets, "targets")
        if self.is_all_pairs:
            return t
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
        s, t = _broadcast(self._nodes(sources, "sources"), self._nodes(targets, "targets"))
        return np.asarray(self.cost_to_go[self.root_index(t), s], dtype=np.float64)

    def next_node(self, sources: ArrayLike, targets: ArrayLike) -> NDArray[np.int32]:
        """``P[source, target]``: the next node toward ``target``; ``-1`` if unreachable."""
        s, t = _broadcast(self._nodes(sources, "sources"), self._nodes(targets, "targets"))
        return np.asarray(self.next_hop[self.root_index(t), s])

    def path(self, source: int, target: int) -> NDArray[np.intp]:
        """Node sequence of a shortest path ``source -> target`` (empty if unreachable)."""
        target_ = self._nodes(target, "target")
        source_ = self._nodes(source, "source")
        if target_.ndim or source_.ndim:
            raise WindgraphError("path takes one source and one target node")
        k = int(self.root_index(target_.reshape(1))[0])
        target, source = int(target_), int(source_)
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

        An existing ``path`` is replaced only when it is a windgraph roadmap (an ``.npz``
        roadmap file, or a field store); anything else is refused, never overwritten.

        Parameters
        ----------
        path : path
        format : {"npz", "dir"}, optional
            ``"npz"``: one uncompressed ``.npz`` file (memory-mappable by
            :meth:`load`); ``"dir"``: a directory field store (:mod:`windgraph.fields.store`),
            built beside the old one and swapped in when complete.
            Default: ``"dir"`` when ``path`` is an existing field store, else ``"npz"``.
        """
        path = Path(path)
        if format is None:
            format = "dir" if looks_like_store(path) else "npz"
        if format not in ("npz", "dir"):
            raise WindgraphError(f"format must be 'npz' or 'dir', got {format!r}")
        if format == "dir":
            fields = FieldStore.create(path, self.roots, self.n_nodes,
                                       dtype=self.cost_to_go.dtype)
            try:
                fields.cost_to_go[...] = self.cost_to_go
                fields.next_hop[...] = self.next_hop
                return fields.finalize(self._meta())
            except BaseException:
                fields.abort()
                raise
        arrays = {
            "roots": self.roots,
            "cost_to_go": np.asarray(self.cost_to_go),
            "next_hop": np.asarray(self.next_hop),
            "meta": np.array(json.dumps(self._meta(), allow_nan=False)),
        }
        check_disk(sum(a.nbytes for a in arrays.values()), path, f"roadmap {os.fspath(path)!r}")
        # numpy's stubs let **arrays fill savez's bool allow_pickle: a stub limitation
        atomic_write(path, lambda f: np.savez(f, **arrays),  # type: ignore[arg-type]
                     kind="roadmap-npz")
        return path

    @classmethod
    def load(cls, path: str | os.PathLike, *, mmap: bool = False,
             memory_limit: int = DEFAULT_MEMORY_LIMIT) -> Roadmap:
        """Read a roadmap written by :meth:`save` (an ``.npz`` file or a field store).

        With ``mmap=True`` the cost and next-hop fields are memory-mapped read-only;
        otherwise they are read into memory (refused above ``memory_limit`` bytes).

        The file is untrusted input: sizes come from the zip directory and the ``.npy``
        headers and are checked against each other, the file's length and the limit
        before anything is read; the metadata must describe a valid grid; the fields must
        have the layout of that grid (``(K, N)``, float costs, int32 hops) and valid
        values (checked row block by row block, in bounded memory: costs ``>= 0`` or
        ``inf`` and 0 at the roots, hops in ``[-1, N)`` with ``-1`` exactly where the
        cost is ``inf``). Anything else raises :class:`WindgraphError`; no kernel ever
        sees an unchecked field.
        """
        where = os.fspath(path)
        memory_limit = check_memory_limit(memory_limit)
        try:
            if Path(path).is_dir():
                if not looks_like_store(path):
                    raise WindgraphError(f"{where!r} is a directory but not a field store")
                fields = FieldStore.open(path, mode="r")
                meta = fields.meta
                roots, cost, hop = fields.roots, fields.cost_to_go, fields.next_hop
                if not mmap:
                    check_memory(cost.nbytes + hop.nbytes, memory_limit,
                                 f"reading roadmap {where!r}", "load it with mmap=True")
                    cost, hop = np.array(cost), np.array(hop)
            else:
                meta, roots, cost, hop = _read_npz(path, mmap, memory_limit)
            grid, method, fingerprint, info = _check_meta(meta, where)
            _check_fields(grid, roots, cost, hop, where)
        except WindgraphError as exc:
            text = str(exc).replace(f"roadmap {where!r}: ", "").replace(repr(where), "it")
            raise WindgraphError(f"cannot read roadmap {where!r}: {text}") from None
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile,
                NotImplementedError, RuntimeError, zlib.error) as exc:
            raise WindgraphError(f"cannot read roadmap {where!r}: "
                                 f"{type(exc).__name__}: {exc}") from None
        return cls(grid, roots.astype(np.intp), cost, hop, method, fingerprint, info)

    def check_matches(self, problem: Problem, targets: ArrayLike | None = None, *,
                      unverifiable_ok: bool = False) -> None:
        """Raise :class:`RoadmapMismatchError` unless built for ``problem`` and ``targets``.

        A problem with a Python callable (wind or cost) has no fingerprint: it cannot be
        told apart from another, and is refused unless ``unverifiable_ok`` (a roadmap the
        caller built for it, as :func:`~windgraph.plan_fleet` and the refinement take).
        """
        if unverifiable_ok and not problem.fingerprint:
            if targets is not None:
                self.root_index(np.asarray(targets))
            return
        if not self.fingerprint or self.fingerprint != problem.fingerprint:
            raise RoadmapMismatchError(
                "the roadmap was built for a different problem (grid, radius, wind, control, "
                "cost or barriers differ)"
            )
        if targets is not None:
            self.root_index(np.asarray(targets))


def _broadcast(a: NDArray[np.intp], b: NDArray[np.intp]):
    try:
        return np.broadcast_arrays(a, b)
    except ValueError:
        raise WindgraphError(f"sources of shape {a.shape} and targets of shape {b.shape} do "
                             "not broadcast") from None


def _check_build_resources(problem: Problem, method: str, n_roots: int, dtype: type,
                           workers: int, memory_limit: int, store, graph) -> None:
    """Refuse a build whose estimated memory (or disk, for a store) exceeds the limits.

    Graph (explicit methods, unless given), the fields in memory (unless a store holds
    them, then on disk), the per-worker working set of the implicit searches, and
    Floyd-Warshall's N x N matrices.
    """
    grid = problem.grid
    n = grid.n_nodes
    item = np.dtype(dtype).itemsize
    fields = fields_bytes(n, n_roots, item)
    parts: dict[str, float] = {}
    if store is None:
        parts["fields"] = fields
        if method == "dijkstra" and item != 8 and workers == 1:  # scipy's float64 chunks
            parts["search chunks"] = 12.0 * n * scipy_chunk(n_roots)
    else:
        check_disk(fields, store, f"the field store of {n_roots} targets x {n} nodes")
    if method == "implicit":
        n_off, _ = stencil_counts(grid.spacing, grid.shape, problem.radius)
        parts["searches"] = 20.0 * n * max(1, min(workers, n_roots))
        parts["barrier bits"] = float(n) * ((n_off + 7) // 8) if problem.barriers else 0.0
        alternative = ("use fewer nodes or targets, or write the fields to a store "
                       "(CLI: roadmap --format dir)")
    else:
        if graph is None:
            n_off, pairs = stencil_counts(grid.spacing, grid.shape, problem.radius)
            parts["graph"] = pairs * 12.0 + (n + 1) * 12.0
        if method == "floyd-warshall":
            parts["floyd-warshall"] = 12.0 * n * n
        alternative = ("use method='implicit' (CLI: --method implicit; no stored graph), "
                       "fewer nodes or targets, or a store (CLI: roadmap --format dir)")
    total = sum(parts.values())
    detail = ", ".join(f"{k} {v / 2**30:.3g} GiB" for k, v in parts.items() if v)
    check_memory(total, memory_limit,
                 f"the roadmap of {n_roots} targets on {n} nodes ({method}: {detail})",
                 alternative)


def _read_npz(path, mmap: bool, memory_limit: int):
    """The members of a roadmap ``.npz``, every size checked before it is read."""
    where = os.fspath(path)
    with zipfile.ZipFile(path) as zf:
        infos = {i.filename: i for i in zf.infolist()}
        if set(infos) != NPZ_MEMBERS:
            raise WindgraphError(f"{where!r} is not a windgraph roadmap (members: "
                                 f"{sorted(infos)[:6]})")
        meta_info = infos["meta.npy"]
        if meta_info.file_size > 4 * MAX_META_BYTES + 1024:
            raise WindgraphError(f"{where!r}: metadata of {meta_info.file_size} bytes is too "
                                 "large for a windgraph roadmap")
        headers = {}
        for name in NPZ_MEMBERS:
            with zf.open(name) as f:
                h = parse_npy_header(f, f"{where}:{name}")
                consumed = f.tell() if f.seekable() else None
            if consumed is not None and consumed + h.nbytes != infos[name].file_size:
                raise WindgraphError(f"member {name} declares {h.nbytes} bytes of data, the "
                                     f"archive holds {infos[name].file_size - consumed}")
            headers[name] = h
        meta_h = headers["meta.npy"]
        if meta_h.shape != () or meta_h.dtype.kind != "U":
            raise WindgraphError("meta must be a text scalar")
        check_field_headers(headers["roots.npy"], headers["cost_to_go.npy"],
                            headers["next_hop.npy"], where)
        big = headers["cost_to_go.npy"].nbytes + headers["next_hop.npy"].nbytes
        check_memory(headers["roots.npy"].nbytes + (0 if mmap else big), memory_limit,
                     f"reading roadmap {where!r}", "load it with mmap=True")
        meta_text = str(_read_member(zf, "meta.npy"))
        roots = _read_member(zf, "roots.npy")
        if not mmap:
            cost = _read_member(zf, "cost_to_go.npy")
            hop = _read_member(zf, "next_hop.npy")
    if mmap:
        cost = npz_memmap(path, "cost_to_go")
        hop = npz_memmap(path, "next_hop")
    try:
        meta = json.loads(meta_text)
    except (ValueError, RecursionError):
        raise WindgraphError("its metadata is not valid JSON") from None
    return meta, roots, cost, hop


def _read_member(zf: zipfile.ZipFile, name: str) -> np.ndarray:
    with zf.open(name) as f:
        return npy_format.read_array(f, allow_pickle=False, max_header_size=10_000)


def _check_meta(meta, where: str):
    """Grid, method, fingerprint and info of a roadmap's metadata, each validated."""
    if not isinstance(meta, dict):
        raise WindgraphError(f"roadmap {where!r}: metadata is not a JSON object")
    if meta.get("version") != ROADMAP_FILE_VERSION:
        raise WindgraphError(f"roadmap {where!r} has an unsupported version")
    g = meta.get("grid")
    if not isinstance(g, dict) or not isinstance(g.get("shape"), list) or \
            not isinstance(g.get("bounds"), list):
        raise WindgraphError(f"roadmap {where!r}: metadata has no valid grid")
    try:
        grid = Grid.from_bounds(g["bounds"], tuple(g["shape"]))
    except (WindgraphError, TypeError, ValueError) as exc:
        raise WindgraphError(f"roadmap {where!r}: invalid grid in the metadata ({exc})") from None
    method, fingerprint, info = meta.get("method"), meta.get("fingerprint"), meta.get("info")
    if method not in METHODS:
        raise WindgraphError(f"roadmap {where!r}: unknown method {str(method)[:40]!r}")
    if not isinstance(fingerprint, str) or len(fingerprint) > 128:
        raise WindgraphError(f"roadmap {where!r}: invalid fingerprint")
    if not isinstance(info, dict):
        raise WindgraphError(f"roadmap {where!r}: invalid info")
    return grid, method, fingerprint, info


#: Entries per block when checking a roadmap's field values (bounded memory).
_CHECK_ENTRIES = 1 << 22


def _check_fields(grid: Grid, roots, cost, hop, where: str) -> None:
    """The fields have the grid's layout and values a roadmap can hold (see :meth:`load`)."""
    n = grid.n_nodes
    k = len(roots)
    if cost.shape != (k, n) or hop.shape != (k, n):
        raise WindgraphError(f"roadmap {where!r}: fields of shape {cost.shape} do not match "
                             f"its {k} roots x {n} nodes")
    if k > n or (k and (roots[0] < 0 or roots[-1] >= n or np.any(np.diff(roots) <= 0))):
        raise WindgraphError(f"roadmap {where!r}: roots must be sorted unique node numbers in "
                             f"[0, {n})")
    rows = max(1, _CHECK_ENTRIES // max(1, n))
    for a in range(0, k, rows):
        b = min(k, a + rows)
        c = np.asarray(cost[a:b])
        h = np.asarray(hop[a:b])
        if not np.all(c >= 0):  # False for NaN as for negatives
            raise WindgraphError(f"roadmap {where!r}: costs must be >= 0 or inf (found nan or "
                                 "a negative cost)")
        if not np.all((h >= -1) & (h < n)):
            raise WindgraphError(f"roadmap {where!r}: next hops must be node numbers in "
                                 f"[-1, {n})")
        if not np.array_equal(h >= 0, np.isfinite(c)):
            raise WindgraphError(f"roadmap {where!r}: next hops and costs disagree on which "
                                 "nodes reach a root")
        r = np.asarray(roots[a:b], dtype=np.intp)
        at = np.arange(b - a)
        if not (np.all(c[at, r] == 0) and np.all(h[at, r] == r)):
            raise WindgraphError(f"roadmap {where!r}: a root's own cost must be 0 and its next "
                                 "hop itself")


#: Members of a roadmap ``.npz`` file.
NPZ_MEMBERS = frozenset(NPZ_OUTPUT_MEMBERS["roadmap-npz"])

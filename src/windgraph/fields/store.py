"""On-disk field stores that can be memory-mapped: the roadmap's large-scale format.

A **field store** is a directory::

    roadmap/
        meta.json          grid, method, fingerprint, info, dtype; written last
        roots.npy          (K,) int64, sorted root (target) nodes
        cost_to_go.npy     (K, N) float32 or float64
        next_hop.npy       (K, N) int32

Each ``.npy`` is a plain numpy array file, so ``numpy.load(..., mmap_mode="r")`` maps it
without reading it: an on-line step touches only the rows (targets) and columns (nodes)
it asks for. Row ``k`` is a contiguous chunk (one target's field), so independent workers
(threads, processes, Dask tasks on a shared file system) write disjoint rows of the same
files concurrently. ``meta.json`` appears only when every row is written
(:meth:`FieldStore.finalize`), so a half-written store is never taken for a whole one.

An uncompressed ``.npz`` roadmap (what :meth:`Roadmap.save` writes by default) can be
memory-mapped too: :func:`npz_memmap` maps a member in place.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.lib import format as npy_format
from numpy.typing import DTypeLike, NDArray

from ..errors import WindgraphError

STORE_VERSION = 1
_FILES = ("roots.npy", "cost_to_go.npy", "next_hop.npy")

#: How a store or ``.npz`` member is mapped: read-only, read-write, or copy-on-write.
MapMode = Literal["r", "r+", "c"]


@dataclass(eq=False)
class FieldStore:
    """A directory of memory-mapped fields (see the module docstring).

    Attributes
    ----------
    path : Path
    roots : ndarray of int64, shape (K,)
    cost_to_go : ndarray (memory-mapped), shape (K, N)
    next_hop : ndarray of int32 (memory-mapped), shape (K, N)
    meta : dict
        Contents of ``meta.json`` (empty until finalized).
    """

    path: Path
    roots: NDArray[np.int64]
    cost_to_go: NDArray[np.floating]
    next_hop: NDArray[np.int32]
    meta: dict

    @classmethod
    def create(cls, path: str | os.PathLike, roots, n_nodes: int, *,
               dtype: DTypeLike = np.float32) -> FieldStore:
        """Create (replacing any store at ``path``) a store of K = len(roots) empty rows."""
        path = Path(path)
        if path.exists():
            if not path.is_dir() or (any(path.iterdir()) and not (path / "roots.npy").exists()):
                raise WindgraphError(f"store path {os.fspath(path)!r} exists and is not a "
                                     "field store; choose another path")
            shutil.rmtree(path)
        path.mkdir(parents=True)
        r = np.asarray(roots, dtype=np.int64).reshape(-1)
        np.save(path / "roots.npy", r)
        shape = (len(r), int(n_nodes))
        cost = npy_format.open_memmap(path / "cost_to_go.npy", mode="w+", dtype=dtype,
                                      shape=shape)
        hop = npy_format.open_memmap(path / "next_hop.npy", mode="w+", dtype=np.int32,
                                     shape=shape)
        return cls(path, r, cost, hop, {})

    @classmethod
    def open(cls, path: str | os.PathLike, *, mode: MapMode = "r",
             require_complete: bool = True) -> FieldStore:
        """Open an existing store; ``mode`` ``"r"`` or ``"r+"`` (workers writing rows)."""
        path = Path(path)
        meta_path = path / "meta.json"
        meta: dict = {}
        if meta_path.exists():
            meta = json.loads(meta_path.read_text())
        elif require_complete:
            raise WindgraphError(f"{os.fspath(path)!r} is not a complete field store "
                                 "(no meta.json)")
        try:
            roots = np.load(path / "roots.npy")
            cost = np.load(path / "cost_to_go.npy", mmap_mode=mode)
            hop = np.load(path / "next_hop.npy", mmap_mode=mode)
        except (OSError, ValueError) as exc:
            raise WindgraphError(f"cannot read field store {os.fspath(path)!r}: {exc}") from None
        return cls(path, roots, cost, hop, meta)

    @property
    def out(self) -> tuple[NDArray, NDArray]:
        """``(cost_to_go, next_hop)``, the arrays to write fields into."""
        return self.cost_to_go, self.next_hop

    def finalize(self, meta: dict) -> None:
        """Flush every row to disk, then write ``meta.json`` (atomically)."""
        for a in (self.cost_to_go, self.next_hop):
            if isinstance(a, np.memmap):
                a.flush()
        meta = {"store_version": STORE_VERSION, **meta}
        tmp = self.path / ".meta.json.tmp"
        tmp.write_text(json.dumps(meta))
        os.replace(tmp, self.path / "meta.json")
        self.meta = meta


def is_store(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a field store directory."""
    p = Path(path)
    return p.is_dir() and (p / "roots.npy").exists()


def npz_memmap(path: str | os.PathLike, name: str, mode: MapMode = "r") -> np.ndarray:
    """Memory-map member ``name`` (without ``.npy``) of an uncompressed ``.npz`` file.

    Raises
    ------
    WindgraphError
        If the member is compressed or missing (then load it normally).
    """
    path = os.fspath(path)
    with zipfile.ZipFile(path) as zf:
        try:
            info = zf.getinfo(f"{name}.npy")
        except KeyError:
            raise WindgraphError(f"{path!r} has no member {name!r}") from None
        if info.compress_type != zipfile.ZIP_STORED:
            raise WindgraphError(f"member {name!r} of {path!r} is compressed; cannot map it")
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        local = f.read(30)
        if local[:4] != b"PK\x03\x04":
            raise WindgraphError(f"{path!r} is not a valid zip file")
        name_len = int.from_bytes(local[26:28], "little")
        extra_len = int.from_bytes(local[28:30], "little")
        start = info.header_offset + 30 + name_len + extra_len
        f.seek(start)
        version = npy_format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = npy_format.read_array_header_1_0(f)
        else:
            shape, fortran, dtype = npy_format.read_array_header_2_0(f)
        data_offset = f.tell()
    order: Literal["C", "F"] = "F" if fortran else "C"
    if int(np.prod(shape)) == 0:
        return np.zeros(shape, dtype=dtype, order=order)
    return np.memmap(path, dtype=dtype, mode=mode, offset=data_offset, shape=shape, order=order)

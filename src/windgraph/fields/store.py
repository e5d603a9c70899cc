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
import tempfile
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
#: Every name a windgraph store directory may hold (a complete or an unfinished one).
STORE_NAMES = frozenset((*_FILES, "meta.json", ".meta.json.tmp"))
#: Largest ``meta.json`` read (bytes): metadata is small; a bigger one is not ours.
MAX_META_BYTES = 1 << 20

#: How a store or ``.npz`` member is mapped: read-only, read-write, or copy-on-write.
MapMode = Literal["r", "r+", "c"]


@dataclass(eq=False)
class FieldStore:
    """A directory of memory-mapped fields (see the module docstring).

    A new store is written in a hidden directory beside its final path and moved there
    by :meth:`finalize` (replacing the old store only then), so an interrupted build
    leaves the old store whole; :meth:`abort` removes the unfinished one.

    Attributes
    ----------
    path : Path
        Where the store is now (the hidden directory until finalized).
    roots : ndarray of int64, shape (K,)
    cost_to_go : ndarray (memory-mapped), shape (K, N)
    next_hop : ndarray of int32 (memory-mapped), shape (K, N)
    meta : dict
        Contents of ``meta.json`` (empty until finalized).
    final_path : Path or None
        Where :meth:`finalize` moves a new store (None for an opened one).
    """

    path: Path
    roots: NDArray[np.int64]
    cost_to_go: NDArray[np.floating]
    next_hop: NDArray[np.int32]
    meta: dict
    final_path: Path | None = None

    @classmethod
    def create(cls, path: str | os.PathLike, roots, n_nodes: int, *,
               dtype: DTypeLike = np.float32) -> FieldStore:
        """Start a store of K = len(roots) empty rows, to replace any store at ``path``.

        ``path`` must be absent, an empty directory or a windgraph field store
        (:func:`check_store_target`); anything else is refused before anything is written.
        """
        final = Path(path)
        check_store_target(final)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=final.parent, prefix=f".{final.name}.new-"))
        try:
            # a new folder's usual permissions (0o777 less the umask), not mkdtemp's 0o700
            from ..io.files import umask

            os.chmod(tmp, 0o777 & ~umask())
            r = np.asarray(roots, dtype=np.int64).reshape(-1)
            np.save(tmp / "roots.npy", r)
            shape = (len(r), int(n_nodes))
            cost = npy_format.open_memmap(tmp / "cost_to_go.npy", mode="w+", dtype=dtype,
                                          shape=shape)
            hop = npy_format.open_memmap(tmp / "next_hop.npy", mode="w+", dtype=np.int32,
                                         shape=shape)
        except BaseException:
            _remove_store_dir(tmp)
            raise
        return cls(tmp, r, cost, hop, {}, final)

    @classmethod
    def open(cls, path: str | os.PathLike, *, mode: MapMode = "r",
             require_complete: bool = True) -> FieldStore:
        """Open an existing store; ``mode`` ``"r"`` or ``"r+"`` (workers writing rows).

        Untrusted input: ``meta.json`` is size-bounded and must be a JSON object; each
        ``.npy`` header is read and checked (1-d int roots, 2-d float costs, int32 hops,
        shapes that agree, sizes that match the files) before anything is mapped.
        """
        path = Path(path)
        meta_path = path / "meta.json"
        meta: dict = {}
        if meta_path.exists():
            meta = read_meta_json(meta_path)
        elif require_complete:
            raise WindgraphError(f"{os.fspath(path)!r} is not a complete field store "
                                 "(no meta.json)")
        try:
            roots_header = read_npy_header(path / "roots.npy")
            cost_header = read_npy_header(path / "cost_to_go.npy")
            hop_header = read_npy_header(path / "next_hop.npy")
            check_field_headers(roots_header, cost_header, hop_header, os.fspath(path))
            roots = np.load(path / "roots.npy", allow_pickle=False)
            cost = np.load(path / "cost_to_go.npy", mmap_mode=mode, allow_pickle=False)
            hop = np.load(path / "next_hop.npy", mmap_mode=mode, allow_pickle=False)
        except (OSError, ValueError, EOFError) as exc:
            if isinstance(exc, WindgraphError):
                raise
            raise WindgraphError(f"cannot read field store {os.fspath(path)!r}: {exc}") from None
        return cls(path, roots, cost, hop, meta)

    @property
    def out(self) -> tuple[NDArray, NDArray]:
        """``(cost_to_go, next_hop)``, the arrays to write fields into."""
        return self.cost_to_go, self.next_hop

    def finalize(self, meta: dict) -> Path:
        """Flush every row, write ``meta.json`` (atomically), move the store into place.

        Returns the store's final path (also :attr:`path` from now on).
        """
        for a in (self.cost_to_go, self.next_hop):
            if isinstance(a, np.memmap):
                a.flush()
        meta = {"store_version": STORE_VERSION, **meta}
        tmp = self.path / ".meta.json.tmp"
        tmp.write_text(json.dumps(meta, allow_nan=False))
        os.replace(tmp, self.path / "meta.json")
        self.meta = meta
        if self.final_path is not None:
            _swap_into_place(self.path, self.final_path)
            self.path, self.final_path = self.final_path, None
        return self.path

    def abort(self) -> None:
        """Remove an unfinished new store (nothing else is touched)."""
        if self.final_path is not None:
            self.cost_to_go = np.zeros((0, 0))  # drop the maps
            self.next_hop = np.zeros((0, 0), np.int32)
            _remove_store_dir(self.path)


def is_store(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a complete windgraph field store directory.

    It must hold ``meta.json`` naming a ``store_version`` and the three field files,
    and nothing but the names a store holds (:data:`STORE_NAMES`).
    """
    names = _directory_names(path)
    if names is None or not names <= STORE_NAMES or not {"meta.json", *_FILES} <= names:
        return False
    try:
        return "store_version" in read_meta_json(Path(path) / "meta.json")
    except WindgraphError:
        return False


def looks_like_store(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a directory holding only store files (complete or not)."""
    names = _directory_names(path)
    return names is not None and names <= STORE_NAMES and "roots.npy" in names


def _directory_names(path: str | os.PathLike) -> set[str] | None:
    """The entries of directory ``path``; ``None`` if it is not a readable real directory."""
    p = Path(path)
    try:
        if not p.is_dir() or p.is_symlink():
            return None
        return {e.name for e in p.iterdir()}
    except OSError:
        return None


def check_store_target(path: Path) -> None:
    """Refuse a store path that holds something windgraph did not write.

    Allowed: an absent path, an empty directory, a directory of store files only, or a
    windgraph roadmap ``.npz`` file (a store may replace it).
    """
    from ..io.files import is_output_of_kind

    if not (path.exists() or path.is_symlink()):
        return
    if path.is_dir() and not path.is_symlink():
        try:
            empty = not any(path.iterdir())
        except OSError as exc:
            raise WindgraphError(f"store path {os.fspath(path)!r}: {exc}") from None
        if empty or _is_finished_store(path):
            return
    elif path.is_file() and is_output_of_kind(path, "roadmap-npz"):
        return
    raise WindgraphError(f"store path {os.fspath(path)!r} exists and is not a field store "
                         "windgraph wrote; refusing to replace it (choose another path)")


def _is_finished_store(path: Path) -> bool:
    """Whether ``path`` holds a store windgraph finished: store files only, with the
    ``meta.json`` that :meth:`FieldStore.finalize` writes last (a user's folder holding
    a ``roots.npy`` is not one)."""
    if not looks_like_store(path):
        return False
    try:
        meta = read_meta_json(path / "meta.json")
    except WindgraphError:
        return False
    return "store_version" in meta


def _remove_store_dir(path: Path) -> None:
    """Delete the store files in ``path``, then the directory if it is empty.

    Never a recursive delete: a file windgraph does not know stays, and so does its
    directory.
    """
    for name in STORE_NAMES:
        try:
            (path / name).unlink()
        except FileNotFoundError:
            pass
        except OSError:  # pragma: no cover - permissions: leave it
            pass
    try:
        path.rmdir()
    except OSError:
        pass


def _swap_into_place(new: Path, dst: Path) -> None:
    """Move store ``new`` to ``dst``, replacing a store (or roadmap file) there.

    The old one is renamed aside first and removed only after the new one is in place;
    if the second rename fails, the old one is put back.
    """
    if not (dst.exists() or dst.is_symlink()):
        os.replace(new, dst)
        return
    check_store_target(dst)  # again: it may have changed during the build
    old = Path(tempfile.mkdtemp(dir=dst.parent, prefix=f".{dst.name}.old-"))
    old.rmdir()
    os.replace(dst, old)
    try:
        os.replace(new, dst)
    except BaseException:
        os.replace(old, dst)
        raise
    if old.is_dir():
        _remove_store_dir(old)
    else:
        old.unlink(missing_ok=True)


# --- untrusted headers ----------------------------------------------------------------
def read_meta_json(path: Path) -> dict:
    """A store's ``meta.json``: at most :data:`MAX_META_BYTES`, a JSON object."""
    try:
        with open(path, "rb") as f:
            blob = f.read(MAX_META_BYTES + 1)
    except OSError as exc:
        raise WindgraphError(f"cannot read {os.fspath(path)!r}: {exc.strerror or exc}") from None
    if len(blob) > MAX_META_BYTES:
        raise WindgraphError(f"{os.fspath(path)!r} is larger than {MAX_META_BYTES} bytes: not "
                             "a windgraph store's metadata")
    try:
        meta = json.loads(blob.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise WindgraphError(f"{os.fspath(path)!r} is not valid JSON") from None
    if not isinstance(meta, dict):
        raise WindgraphError(f"{os.fspath(path)!r} is not a JSON object")
    return meta


@dataclass(frozen=True)
class NpyHeader:
    """What an ``.npy`` header declares: shape, dtype, order, and where the data starts."""

    shape: tuple[int, ...]
    dtype: np.dtype
    fortran: bool
    data_offset: int
    nbytes: int


def parse_npy_header(f, what: str) -> NpyHeader:
    """Read an ``.npy`` header from the file object ``f`` (positioned at its start)."""
    try:
        version = npy_format.read_magic(f)
        if version == (1, 0):
            shape, fortran, dtype = npy_format.read_array_header_1_0(f, max_header_size=10_000)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = npy_format.read_array_header_2_0(f, max_header_size=10_000)
        else:
            raise ValueError(f"unsupported npy version {version}")
    except (ValueError, EOFError, OSError, SyntaxError, TypeError, RecursionError) as exc:
        raise WindgraphError(f"{what}: not a readable .npy array ({exc})") from None
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise WindgraphError(f"{what}: dtype {dtype} is not a plain number type")
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize if shape else dtype.itemsize
    return NpyHeader(tuple(int(k) for k in shape), dtype, bool(fortran), -1, int(nbytes))


def read_npy_header(path: Path) -> NpyHeader:
    """The header of the ``.npy`` file at ``path``; its size must match the declared data."""
    with open(path, "rb") as f:
        h = parse_npy_header(f, os.fspath(path))
        offset = f.tell()
        f.seek(0, os.SEEK_END)
        size = f.tell()
    if size - offset != h.nbytes:
        raise WindgraphError(f"{os.fspath(path)!r}: the header declares {h.nbytes} bytes of "
                             f"data, the file holds {size - offset} (truncated or corrupt)")
    return NpyHeader(h.shape, h.dtype, h.fortran, offset, h.nbytes)


def check_field_headers(roots: NpyHeader, cost: NpyHeader, hop: NpyHeader, where: str) -> None:
    """The three fields' headers agree with the roadmap layout: roots (K,) integers, costs
    (K, N) float32/float64, hops (K, N) int32, C order."""
    if len(roots.shape) != 1 or roots.dtype.kind not in "iu":
        raise WindgraphError(f"roadmap {where!r}: roots must be a 1-d integer array, got "
                             f"{roots.dtype} of shape {roots.shape}")
    if len(cost.shape) != 2 or cost.dtype.type not in (np.float32, np.float64):
        raise WindgraphError(f"roadmap {where!r}: cost_to_go must be a 2-d float32/float64 "
                             f"array, got {cost.dtype} of shape {cost.shape}")
    if hop.dtype.newbyteorder("=") != np.dtype(np.int32) or hop.shape != cost.shape:
        raise WindgraphError(f"roadmap {where!r}: next_hop must be int32 of the costs' shape "
                             f"{cost.shape}, got {hop.dtype} of shape {hop.shape}")
    if cost.shape[0] != roots.shape[0]:
        raise WindgraphError(f"roadmap {where!r}: {roots.shape[0]} roots but {cost.shape[0]} "
                             "cost rows")
    if cost.fortran or hop.fortran:
        raise WindgraphError(f"roadmap {where!r}: fields must be stored in C order")


def npz_memmap(path: str | os.PathLike, name: str, mode: MapMode = "r") -> np.ndarray:
    """Memory-map member ``name`` (without ``.npy``) of an uncompressed ``.npz`` file.

    The member's header and size are checked against the zip directory and the file's
    length before mapping (untrusted input).

    Raises
    ------
    WindgraphError
        If the member is compressed, missing, or its header disagrees with its size.
    """
    path = os.fspath(path)
    try:
        with zipfile.ZipFile(path) as zf:
            try:
                info = zf.getinfo(f"{name}.npy")
            except KeyError:
                raise WindgraphError(f"{path!r} has no member {name!r}") from None
            if info.compress_type != zipfile.ZIP_STORED:
                raise WindgraphError(f"member {name!r} of {path!r} is compressed; cannot map it")
        with open(path, "rb") as f:
            file_size = os.fstat(f.fileno()).st_size
            f.seek(info.header_offset)
            local = f.read(30)
            if local[:4] != b"PK\x03\x04":
                raise WindgraphError(f"{path!r} is not a valid zip file")
            name_len = int.from_bytes(local[26:28], "little")
            extra_len = int.from_bytes(local[28:30], "little")
            start = info.header_offset + 30 + name_len + extra_len
            f.seek(start)
            header = parse_npy_header(f, f"{path}:{name}.npy")
            data_offset = f.tell()
    except (OSError, zipfile.BadZipFile, EOFError, ValueError) as exc:
        if isinstance(exc, WindgraphError):
            raise
        raise WindgraphError(f"cannot read {path!r}: {exc}") from None
    if (data_offset - start + header.nbytes != info.file_size
            or data_offset + header.nbytes > file_size):
        raise WindgraphError(f"member {name!r} of {path!r}: its header declares "
                             f"{header.nbytes} bytes of data, the archive holds "
                             f"{info.file_size - (data_offset - start)} (corrupt)")
    order: Literal["C", "F"] = "F" if header.fortran else "C"
    if header.nbytes == 0:
        return np.zeros(header.shape, dtype=header.dtype, order=order)
    return np.memmap(path, dtype=header.dtype, mode=mode, offset=data_offset,
                     shape=header.shape, order=order)

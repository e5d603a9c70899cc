"""Writing files so that nothing is ever left half-written, nor overwritten by mistake.

Every output of windgraph (roadmaps, trajectories, tables, figures, reports) goes through
:func:`atomic_write`: the content is written to a temporary file beside the target and
renamed over it only once complete, so a crash or an error leaves either the old file or
none, never a truncated one; the temporary file is removed on every exit path the
process controls (errors, ``KeyboardInterrupt``, ``SystemExit``).

With ``kind`` given, an existing file at the target is replaced only when it is a
windgraph output of that kind (:func:`is_output_of_kind`, recognised from its first
bytes) or empty; anything else (a scenario, a user's data) is refused with a
:class:`~windgraph.errors.WindgraphError`, so ``plan s.toml --roadmap s.toml`` cannot
destroy the scenario.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO, Literal

from ..errors import WindgraphError

#: Kinds of output that :func:`is_output_of_kind` recognises.
OutputKind = Literal["roadmap-npz", "trajectories-csv", "trajectories-npz"]
#: Header line of a trajectories CSV file.
TRAJECTORY_CSV_HEADER = b"uav,t,x1,x2,u1,u2"
#: First member of each windgraph ``.npz`` output (``numpy.savez`` writes members in order).
_FIRST_MEMBER = {"roadmap-npz": b"roots.npy", "trajectories-npz": b"uav.npy"}


def _zip_first_member(head: bytes) -> bytes | None:
    """The file name in a zip file's first local header, or None if not a zip."""
    if len(head) < 30 or head[:4] != b"PK\x03\x04":
        return None
    n = int.from_bytes(head[26:28], "little")
    return head[30 : 30 + n]


def is_output_of_kind(path: str | os.PathLike, kind: OutputKind) -> bool:
    """Whether the file at ``path`` is a windgraph output of ``kind`` (or empty).

    Read from its first 512 bytes only: a roadmap ``.npz`` is a zip whose first member is
    ``roots.npy``, a trajectories ``.npz`` one whose first member is ``uav.npy``, a
    trajectories CSV starts with its header line. A truncated windgraph file is still
    recognised (its start is intact), so it can be rebuilt over.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError:
        return False
    if not head:
        return True  # an empty file holds nothing to lose
    if kind == "trajectories-csv":
        return head.startswith(TRAJECTORY_CSV_HEADER + b"\n")
    return _zip_first_member(head) == _FIRST_MEMBER[kind]


def check_overwrite(path: str | os.PathLike, kind: OutputKind) -> None:
    """Refuse to write over ``path`` unless it is absent or a windgraph output of ``kind``."""
    p = Path(path)
    if not (p.exists() or p.is_symlink()):
        return
    if p.is_dir():
        raise WindgraphError(f"output {os.fspath(path)!r} is a directory; choose a file path")
    if not p.is_file() or not is_output_of_kind(p, kind):
        raise WindgraphError(
            f"output {os.fspath(path)!r} exists and is not a windgraph {kind.replace('-', ' ')}"
            " file; refusing to overwrite it (choose another path or remove it yourself)")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], object], *,
                 kind: OutputKind | None = None) -> Path:
    """Call ``write(file)`` on a temporary file beside ``path``, then rename it over it.

    The file gets the usual permissions of a new file (``0o666`` less the umask), not
    the private ones of a temporary file. Parent folders are created. With ``kind``, an
    existing file is replaced only if it is a windgraph output of that kind
    (:func:`check_overwrite`), checked before and again just before the rename.
    """
    path = Path(path)
    if kind is not None:
        check_overwrite(path, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o666 & ~_umask())
        if kind is not None:
            check_overwrite(path, kind)  # the file may have appeared meanwhile
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path

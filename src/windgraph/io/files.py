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

import contextlib
import functools
import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import BinaryIO, Literal

from ..errors import WindgraphError

#: Kinds of output that :func:`is_output_of_kind` recognises.
OutputKind = Literal["roadmap-npz", "trajectories-csv", "trajectories-npz", "figure-png"]
#: Header line of a trajectories CSV file, and those of its positions in longitude and
#: latitude (a geographic scenario's, :func:`windgraph.io.export.write_trajectories`).
TRAJECTORY_CSV_HEADER = b"uav,t,x1,x2,u1,u2"
TRAJECTORY_CSV_HEADERS = (TRAJECTORY_CSV_HEADER, b"uav,t,lon,lat,u1,u2")
#: Members of each windgraph ``.npz`` output, the first one first (``numpy.savez`` writes
#: them in order).
NPZ_OUTPUT_MEMBERS = {
    "roadmap-npz": ("roots.npy", "cost_to_go.npy", "next_hop.npy", "meta.npy"),
    "trajectories-npz": ("uav.npy", "t.npy", "position.npy", "control.npy", "summary.npy"),
}
#: The PNG text chunk windgraph's figures carry (``savefig(metadata=FIGURE_METADATA)``),
#: before the image data, so that a figure windgraph wrote is recognised from its start.
FIGURE_METADATA = {"Software": "windgraph"}
_FIGURE_MARK = b"tEXtSoftware\x00windgraph"
#: The manifest of a folder of windgraph outputs: the name and SHA-256 of each file
#: windgraph wrote there (see :func:`check_output_folder`).
OUTPUT_MANIFEST = ".windgraph-outputs.json"


def _zip_first_member(head: bytes) -> bytes | None:
    """The file name in a zip file's first local header, or None if not a zip."""
    if len(head) < 30 or head[:4] != b"PK\x03\x04":
        return None
    n = int.from_bytes(head[26:28], "little")
    return head[30 : 30 + n]


def is_output_of_kind(path: str | os.PathLike, kind: OutputKind) -> bool:
    """Whether the file at ``path`` is a windgraph output of ``kind`` (or empty).

    A roadmap or trajectories ``.npz`` is a zip of exactly the members windgraph writes
    (:data:`NPZ_OUTPUT_MEMBERS`; a user's ``savez(roots=..., my_data=...)`` is not one); a
    zip whose directory cannot be read (a truncated file) counts when its first member
    is windgraph's first, so that it can be rebuilt over. A trajectories CSV starts with
    its header line, a figure carries windgraph's PNG text chunk.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(512)
    except OSError:
        return False
    if not head:
        return True  # an empty file holds nothing to lose
    if kind == "trajectories-csv":
        return any(head.startswith(header + b"\n") for header in TRAJECTORY_CSV_HEADERS)
    if kind == "figure-png":
        return head.startswith(b"\x89PNG\r\n\x1a\n") and _FIGURE_MARK in head
    members = NPZ_OUTPUT_MEMBERS[kind]
    if _zip_first_member(head) != members[0].encode():
        return False
    try:
        with zipfile.ZipFile(path) as zf:
            return sorted(zf.namelist()) == sorted(members)
    except (zipfile.BadZipFile, OSError, ValueError):
        return True  # truncated: its start is windgraph's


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


def umask() -> int:
    """This process's umask (read without changing it for long)."""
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
    tmp = _temporary_beside(path, write)
    try:
        if kind is not None:
            check_overwrite(path, kind)  # the file may have appeared meanwhile
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _temporary_beside(path: Path, write: Callable[[BinaryIO], object]) -> str:
    """A complete temporary file beside ``path`` holding what ``write(file)`` wrote, with
    a new file's usual permissions (parent folders created); removed again if writing
    fails."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o666 & ~umask())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return tmp


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _read_manifest(directory: Path, manifest: str, option: str) -> dict[str, str]:
    path = directory / manifest
    if not path.exists():
        return {}
    try:
        files = json.loads(path.read_text(encoding="utf-8"))["files"]
        return {str(k): str(v) for k, v in files.items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        raise WindgraphError(f"{option}: {os.fspath(path)!r} is not a windgraph output "
                             "manifest; choose another folder") from None


def check_output_folder(directory: str | os.PathLike, names: list[str], *, option: str,
                        manifest: str = OUTPUT_MANIFEST) -> Path:
    """Refuse, before anything is written, a folder where writing ``names`` would replace
    a file windgraph did not write there, or one changed since it wrote it.

    A folder of outputs keeps a manifest (``manifest``: each file's name and SHA-256, as
    :func:`write_into_folder` records them); a file of the same name that is not in the
    manifest, or whose content differs from what was recorded, is the user's.
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise WindgraphError(f"{option} {os.fspath(d)!r}: exists and is not a folder")
    if not d.exists():
        return d
    recorded = _read_manifest(d, manifest, option)
    for name in names:
        target = d / name
        if not (target.exists() or target.is_symlink()):
            continue
        if name not in recorded or not _is_recorded_file(target, recorded[name]):
            raise WindgraphError(f"{option}: {os.fspath(target)!r} exists and was not written "
                                 "by windgraph (or was changed since); it is not overwritten "
                                 "(choose another folder or remove it yourself)")
    return d


def write_into_folder(directory: str | os.PathLike, name: str, data: bytes, *, option: str,
                      manifest: str = OUTPUT_MANIFEST) -> Path:
    """Write ``data`` to ``directory / name`` atomically and record it in the manifest: a
    set of one file (:func:`write_set_into_folder`).

    The file is checked first (:func:`check_output_folder`), so a file that appeared or
    changed since the folder was checked is not replaced either.
    """
    (path,) = write_set_into_folder(directory, {name: data}, option=option,
                                    manifest=manifest)
    return path


def write_set_into_folder(directory: str | os.PathLike, contents: Mapping[str, bytes], *,
                          option: str, manifest: str = OUTPUT_MANIFEST,
                          retire: Callable[[str], bool] | None = None) -> list[Path]:
    """Write the files ``contents`` (name -> bytes) into ``directory`` as one set.

    The folder is checked first (:func:`check_output_folder`). Every file, and the new
    manifest, is then written whole to a temporary file beside its target; only when all
    are complete are they renamed over their targets (the manifest last). A failure while
    writing (a full disk, say) removes the temporary files and leaves the folder as it
    was, never a mix of this set's files and an earlier one's.

    ``retire(name)``: true for the names of this kind of set (for example every UAV's
    plan file). A file an earlier set recorded that this one does not write, and for which
    it is true, is removed if it is unchanged since (it is windgraph's own, and stale: the
    plan of a UAV the fleet no longer has); one changed since is the user's, kept, and no
    longer recorded. Returns the paths written.
    """
    d = check_output_folder(directory, list(contents), option=option, manifest=manifest)
    recorded = _read_manifest(d, manifest, option) if d.exists() else {}
    stale = [name for name in recorded if name not in contents and retire is not None
             and retire(name)]
    own_stale = [name for name in stale if _is_recorded_file(d / name, recorded[name])]
    record = {name: digest for name, digest in recorded.items() if name not in stale}
    record.update({name: _sha256(data) for name, data in contents.items()})
    blob = (json.dumps({"generator": "windgraph", "files": dict(sorted(record.items()))},
                       indent=2) + "\n").encode()
    pending: list[tuple[str, Path]] = []  # (temporary file, its target)
    created = [p for p in (d, *d.parents) if not p.exists()]  # folders this makes
    try:
        for name, data in [*contents.items(), (manifest, blob)]:
            try:
                pending.append((_temporary_beside(d / name, functools.partial(
                    _write_bytes, data=data)), d / name))
            except OSError as exc:
                for tmp, _ in pending:
                    Path(tmp).unlink(missing_ok=True)
                for folder in created:  # innermost first; only if still empty
                    with contextlib.suppress(OSError):
                        folder.rmdir()
                raise WindgraphError(
                    f"{option}: writing {name!r} into {os.fspath(d)!r} failed "
                    f"({exc.strerror or exc}); "
                    + ("nothing was written" if created else
                       "nothing in the folder was changed")) from None
        check_output_folder(d, list(contents), option=option, manifest=manifest)  # again:
        # files may have appeared meanwhile. Ctrl-C or SIGTERM between two renames left
        # a mix of both sets under the old manifest (and every later run refused the
        # folder as the user's): they are held back until the set and its manifest are
        # in and the stale plans gone, then raised
        with signals_deferred():
            for tmp, target in pending:
                os.replace(tmp, target)
            for name in own_stale:
                if _is_recorded_file(d / name, recorded[name]):  # still unchanged
                    (d / name).unlink()
    finally:
        for tmp, _ in pending:
            Path(tmp).unlink(missing_ok=True)
    return [d / name for name in contents]


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back while the block runs; one that came meanwhile is
    raised again (to the handler it would have met) as the block ends.

    The handlers are swapped for one that only records the signal (a signal mask would
    not do: the kernel hands a process's signal to any thread that does not block it,
    BLAS's among them). Outside the main thread, where handlers cannot be set, the block
    runs unprotected.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: object) -> None:
        caught.append(signum)

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(sig)
        if handler is not None:  # None: set outside Python, cannot be put back
            previous[sig] = signal.signal(sig, hold)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for signum in dict.fromkeys(caught):
            signal.raise_signal(signum)


def _write_bytes(file: BinaryIO, data: bytes) -> None:
    file.write(data)


def _is_recorded_file(path: Path, digest: str) -> bool:
    """Whether ``path`` is a plain file whose content has the SHA-256 ``digest``."""
    return (path.is_file() and not path.is_symlink()
            and _sha256(path.read_bytes()) == digest)

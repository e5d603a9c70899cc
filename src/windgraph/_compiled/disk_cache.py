"""numba's on-disk cache of windgraph's kernels: stale indexes that numba cannot read.

numba keeps a compiled kernel in an index file (``<function>-<line>.pyXY.nbi``) and data
files (``....nbc``) beside its source, in ``__pycache__`` (or under
``NUMBA_CACHE_DIR``). The index holds the kernel's argument types pickled by reference,
and numba unpickles it *before* it checks that the index belongs to the current source:
once a newer windgraph renames or moves a class that a cached signature names (the
compiled loop's argument tuples, for one), every first call of that kernel fails with
``AttributeError: Can't get attribute ...``. pip leaves these files behind on an upgrade
(they are not in the package's record).

:func:`discard_unreadable` removes, for windgraph's own source files only, the indexes of
the running numba version that no longer unpickle, and their data files; numba then
compiles afresh and writes a new cache. An index of another numba version is left alone
(numba ignores it itself), and so is every file that is not windgraph's.
"""

from __future__ import annotations

import pickle
from pathlib import Path

#: Folders already checked in this process (a check reads every index once).
_CHECKED: set[Path] = set()


def _cache_folders(package: Path) -> list[Path]:
    """Where numba may keep the cache of windgraph's sources: ``__pycache__`` beside each
    source folder, and numba's own place for it under ``NUMBA_CACHE_DIR`` or the user's
    cache folder (used when the source folder is not writable)."""
    sources = sorted({p.parent for p in package.rglob("*.py")})
    folders = [d / "__pycache__" for d in sources]
    try:  # numba's naming of a source folder's cache elsewhere (hashed absolute path)
        from numba.core import config
        from numba.core.caching import UserProvidedCacheLocator
        from numba.misc.appdirs import AppDirs

        cache_dir = getattr(config, "CACHE_DIR", "")  # NUMBA_CACHE_DIR, or ""
        roots = [Path(cache_dir)] if cache_dir else []
        roots.append(Path(AppDirs(appname="numba", appauthor=False).user_cache_dir))
        folders += [root / UserProvidedCacheLocator.get_suitable_cache_subpath(str(d / "_.py"))
                    for root in roots for d in sources]
    except Exception:  # another numba layout: the in-tree caches only
        pass
    return [f for f in folders if f.is_dir()]


def _readable(index: Path, version: str) -> bool:
    """Whether numba of ``version`` can load the index file ``index``."""
    try:
        with open(index, "rb") as f:
            if pickle.load(f) != version:
                return True  # another numba's index: numba skips it unread
            pickle.loads(f.read())
    except OSError:
        return True  # gone or unreadable to us: numba will not get further either
    except Exception:  # whatever unpickling raises (a renamed class, ...)
        return False
    return True


def discard_unreadable(package: Path | None = None) -> list[Path]:
    """Remove the unreadable numba indexes of windgraph's sources and their data files.

    Parameters
    ----------
    package : Path, optional
        The package folder (default: this windgraph's).

    Returns
    -------
    list of Path
        The files removed (none in the common case).
    """
    import numba

    package = Path(__file__).resolve().parents[1] if package is None else Path(package)
    removed: list[Path] = []
    for folder in _cache_folders(package):
        if folder in _CHECKED:
            continue
        _CHECKED.add(folder)
        for index in folder.glob("*.nbi"):
            if _readable(index, numba.__version__):
                continue
            stem = index.name[: -len(".nbi")]  # <function>-<line>.pyXY
            for stale in [index, *folder.glob(f"{stem}.*.nbc")]:
                try:
                    stale.unlink()
                    removed.append(stale)
                except OSError:  # pragma: no cover - a read-only cache: numba reports it
                    pass
    return removed

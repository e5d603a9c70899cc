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

import glob
import os
import pickle
import re
from pathlib import Path

#: Packages already checked in this process (a check reads every index once).
_CHECKED: set[Path] = set()


#: numba's name of a cached function's index: ``<module>.<qualified name>-<line>.pyXY.nbi``.
_INDEX = re.compile(r"(?P<module>\w+)\.(?P<function>[\w.<>]+)-(?P<line>\d+)\.py\d+\.nbi")


def _cache_folders(package: Path) -> list[tuple[Path, Path]]:
    """``(cache folder, source folder)`` where numba may keep the cache of windgraph's
    sources: ``__pycache__`` beside each source folder, and numba's own place for it under
    ``NUMBA_CACHE_DIR`` or the user's cache folder (used when the source folder is not
    writable), which numba names after the source folder's absolute path as imported
    (symbolic links not resolved), as here."""
    sources = sorted({p.parent for p in package.rglob("*.py")})
    folders = [(d / "__pycache__", d) for d in sources]
    try:  # numba's naming of a source folder's cache elsewhere (hashed absolute path)
        from numba.core import config
        from numba.core.caching import UserProvidedCacheLocator
        from numba.misc.appdirs import AppDirs

        cache_dir = getattr(config, "CACHE_DIR", "")  # NUMBA_CACHE_DIR, or ""
        roots = [Path(cache_dir)] if cache_dir else []
        roots.append(Path(AppDirs(appname="numba", appauthor=False).user_cache_dir))
        folders += [(root / UserProvidedCacheLocator.get_suitable_cache_subpath(
            str(d / "_.py")), d) for root in roots for d in sources]
    except Exception:  # another numba layout: the in-tree caches only
        pass
    return [(f, d) for f, d in folders if f.is_dir()]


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

    Only files named as numba names them are considered: an index
    ``<module>.<function>-<line>.pyXY.nbi`` whose ``<module>.py`` is in the source folder
    the cache belongs to, and its data files ``<same stem>.<n>.nbc``.

    Parameters
    ----------
    package : Path, optional
        The package folder (default: this windgraph's, as imported).

    Returns
    -------
    list of Path
        The files removed (none in the common case).
    """
    import numba

    if package is None:
        package = Path(os.path.abspath(__file__)).parents[1]
    package = Path(os.path.abspath(package))
    if package in _CHECKED:
        return []
    _CHECKED.add(package)
    removed: list[Path] = []
    for folder, source in _cache_folders(package):
        for index in folder.glob("*.nbi"):
            named = _INDEX.fullmatch(index.name)
            if named is None or not (source / f"{named['module']}.py").is_file():
                continue  # not numba's index of one of these sources
            if _readable(index, numba.__version__):
                continue
            stem = index.name[: -len(".nbi")]  # <module>.<function>-<line>.pyXY
            data = [p for p in folder.glob(f"{glob.escape(stem)}.*.nbc")
                    if re.fullmatch(re.escape(stem) + r"\.\d+\.nbc", p.name)]
            for stale in [index, *data]:
                try:
                    stale.unlink()
                    removed.append(stale)
                except OSError:  # pragma: no cover - a read-only cache: numba reports it
                    pass
    return removed

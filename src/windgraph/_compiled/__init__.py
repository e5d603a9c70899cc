"""Compiled (numba) Dijkstra kernels: on a CSR graph, and on the implicit stencil graph.

Imported only through :func:`load`, which raises :class:`MissingDependencyError` naming
the ``fast`` extra when numba is not installed. Every kernel works on one root at a time
and allocates O(N): the tentative costs (float64), the next hops (int32) and an indexed
binary heap (two int32 arrays).

The implicit kernel computes each edge weight when it relaxes the edge, with the same
floating-point operations, in the same order, as
:func:`windgraph.model.edge_costs.edge_costs_xy` (time/fuel cost, box/disk control,
rotation/uniform wind), so its costs equal the explicit graph's bit for bit.

Modules: :mod:`.pack` (the one packer of a problem into kernel arguments and the kind and
end codes; pure Python, importable without numba), :mod:`.kernels` (heap, Dijkstra, scalar
eq. 10, ``wind_at``), :mod:`.flight` (the compiled closed-loop flight), :mod:`.disk_cache`
(stale on-disk caches removed before numba trips on them).
"""

from __future__ import annotations

from types import ModuleType

_CACHE: dict[str, ModuleType] = {}


class MissingDependencyError(ImportError):
    """An optional dependency (an extra of windgraph) is not installed."""


def load() -> ModuleType:
    """The compiled kernels module; compiles on first use (cached on disk by numba)."""
    if "k" not in _CACHE:
        try:
            import numba  # noqa: F401
        except ImportError:  # pragma: no cover - depends on the environment
            raise MissingDependencyError(
                "this method needs numba, which is not installed; install the 'fast' extra: "
                "pip install 'windgraph[fast]'"
            ) from None
        from . import kernels as _numba_kernels
        from .disk_cache import discard_unreadable

        discard_unreadable()  # before numba reads an index a newer windgraph made stale
        _CACHE["k"] = _numba_kernels
    return _CACHE["k"]

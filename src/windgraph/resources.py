"""Resource estimates made before any large allocation, and the numeric ranges windgraph accepts.

Every entry point that allocates in proportion to the problem's size (the graph build,
the shortest-path fields of every method, field stores on disk, flights) first computes
what it will need from the sizes alone (nothing is allocated to find out) and refuses
with :class:`~windgraph.errors.MemoryLimitError`, naming the cheaper alternative, when
that exceeds the caller's memory limit (the CLI's ``--memory-limit``). The estimates are
upper bounds of the arrays windgraph allocates itself, within a small factor.

Numeric ranges (:data:`MAX_MAGNITUDE`, :data:`MAX_NODES`, :data:`MAX_FLIGHT_STEPS`) keep
every float product of eq. 10 finite and every count inside the integer types that hold
it (node numbers are int32).
"""

from __future__ import annotations

import math
import os
import shutil
from pathlib import Path

import numpy as np

from .errors import MemoryLimitError, WindgraphError

#: Largest magnitude of a coordinate, a wind or control speed, a barrier's coefficients.
#: Eq. 10 multiplies up to four such numbers (``(d . w)^2`` in the disk control), so
#: ``1e75`` keeps every product below ``1e300``, far from overflow.
MAX_MAGNITUDE = 1e75
#: Smallest grid spacing and control bound: the reciprocal of :data:`MAX_MAGNITUDE`,
#: so that no product or quotient of eq. 10 underflows to a subnormal.
MIN_MAGNITUDE = 1.0 / MAX_MAGNITUDE
#: Finest spacing relative to the coordinates' magnitude: node coordinates
#: ``x_min + k s`` stay distinct and ordered (float64 resolves ``2**-52`` relative).
MIN_RELATIVE_SPACING = 2.0**-32
#: Most nodes of a grid: node numbers and next hops are int32.
MAX_NODES = 2**31 - 1
#: Most integration steps of one flight (``max_time / dt``).
MAX_FLIGHT_STEPS = 10**9
#: Largest memory limit accepted (bytes): one exbibyte.
MAX_MEMORY_LIMIT = 2**60
#: Estimates below this many bytes are never refused, whatever the limit.
SMALL_ALLOCATION = 2**20
#: Working bytes per candidate pair of one graph-build block (weights, masks, columns).
BUILD_BYTES_PER_PAIR = 30


def check_memory(needed: float, limit: int, what: str, alternative: str) -> None:
    """Refuse (``MemoryLimitError``) when ``needed`` bytes exceed ``limit``.

    The message gives both sizes, how to raise the limit and ``alternative``, the
    cheaper way to the same result. Estimates under :data:`SMALL_ALLOCATION` pass.
    """
    if needed > max(int(limit), SMALL_ALLOCATION):
        raise MemoryLimitError(
            f"{what} needs about {_gib(needed)}, more than the memory limit of "
            f"{_gib(limit)}; raise memory_limit (CLI: --memory-limit GIB) or "
            f"{alternative}"
        )


def check_memory_limit(limit: object, name: str = "memory_limit") -> int:
    """``limit`` as a positive int of bytes, at most :data:`MAX_MEMORY_LIMIT`."""
    if isinstance(limit, bool) or not isinstance(limit, int | float | np.integer | np.floating):
        raise WindgraphError(f"{name} must be a number of bytes, got {type(limit).__name__}")
    value = float(limit)
    if not (math.isfinite(value) and value > 0):
        raise WindgraphError(f"{name} must be a finite number of bytes > 0, got {limit!r}")
    if value > MAX_MEMORY_LIMIT:
        raise WindgraphError(f"{name} must be at most {MAX_MEMORY_LIMIT / 2**30:g} GiB, got "
                             f"{value / 2**30:g} GiB")
    return int(value)


def check_disk(needed: float, path: str | os.PathLike, what: str) -> None:
    """Refuse when the file system holding ``path`` has less than ``needed`` bytes free."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        free = shutil.disk_usage(p).free
    except OSError:  # pragma: no cover - an exotic file system: let the write report it
        return
    if needed > free:
        raise MemoryLimitError(f"{what} needs about {_gib(needed)} of disk at "
                               f"{os.fspath(path)!r}, only {_gib(free)} free")


def _gib(n: float) -> str:
    return f"{n / 2**30:.3g} GiB"


# --- the stencil and the graph, from the sizes alone ---------------------------------------
def stencil_counts(spacing, shape: tuple[int, int], radius: float,
                   rtol: float = 1e-9) -> tuple[float, float]:
    """``(K, E)``: stencil offsets and candidate pairs of an r-disc grid graph, as floats.

    Computed along the shorter axis (at most ``sqrt(MAX_NODES)`` values), never building
    the stencil: ``K`` is the offsets ``(dk1, dk2) != 0`` with ``hypot(dk1 s1, dk2 s2) <=
    r (1 + rtol)`` and ``|dk_k| < N_k``; ``E = sum over offsets of (N1 - |dk1|)(N2 - |dk2|)``.
    Exact while below ``2**53``; the same test as :meth:`Grid.stencil` up to the last
    ulp of the square root (an estimate).
    """
    s = np.asarray(spacing, dtype=float)
    n = np.asarray(shape, dtype=float)
    reach = radius * (1 + rtol)
    small = int(np.argmin(n))  # iterate over the axis with fewer nodes
    big = 1 - small
    m_small = min(int(np.floor(reach / s[small])), int(n[small]) - 1)
    c = np.arange(0, m_small + 1, dtype=float)
    with np.errstate(invalid="ignore"):
        rest = np.sqrt(np.maximum(reach * reach - (c * s[small]) ** 2, 0.0))
    kmax = np.minimum(np.floor(rest / s[big]), n[big] - 1)
    # per |c|: 2 kmax + 1 offsets; pairs (n_small - c) * sum_{|k|<=kmax} (n_big - |k|)
    weight = np.where(c == 0, 1.0, 2.0)
    n_offsets = float(np.sum(weight * (2 * kmax + 1))) - 1.0
    along = (2 * kmax + 1) * n[big] - kmax * (kmax + 1)
    pairs = float(np.sum(weight * (n[small] - c) * along)) - n[0] * n[1]
    return n_offsets, pairs


def graph_build_bytes(spacing, shape: tuple[int, int], radius: float, itemsize: int = 8,
                      block_edges: int = 1 << 22, threads: int = 2) -> float:
    """Peak bytes of :func:`~windgraph.offline.graph.build_graph` (an upper bound).

    The CSR arrays at the candidate count (weights of ``itemsize`` bytes, column indices,
    two row-pointer arrays) plus the working set of the blocks in flight (one grid row at
    least, :data:`BUILD_BYTES_PER_PAIR` bytes per slot) plus the stencil itself.
    """
    n_off, pairs = stencil_counts(spacing, shape, radius)
    n_nodes = float(shape[0]) * float(shape[1])
    index = 4 if max(pairs, n_nodes) < 2**31 - 1 else 8
    csr = pairs * (itemsize + index) + (n_nodes + 1) * (8 + index)
    row_slots = float(shape[1]) * n_off
    block = min(max(float(block_edges), row_slots), n_nodes * n_off)
    return csr + block * BUILD_BYTES_PER_PAIR * max(1, threads) + 48 * n_off


def fields_bytes(n_nodes: int, n_roots: int, itemsize: int = 8) -> float:
    """Bytes of K cost-to-go (``itemsize``) and next-hop (int32) fields over N nodes."""
    return float(n_nodes) * float(n_roots) * (itemsize + 4)


def flight_steps(max_time: float, dt: float, what: str = "the flight") -> int:
    """``ceil(max_time / dt)``, refused above :data:`MAX_FLIGHT_STEPS` (naming the fix).

    A ratio within rounding of a whole number is that number: ``1.11 / 0.01`` is
    ``111.00000000000001``, and its ceiling would fly a step past the time limit."""
    steps = max_time / dt
    if not math.isfinite(steps) or steps > MAX_FLIGHT_STEPS:
        raise WindgraphError(
            f"{what}: max_time {max_time:g} / dt {dt:g} = {steps:.3g} integration steps, "
            f"more than {MAX_FLIGHT_STEPS:.0e}; raise dt or lower max_time "
            f"(scenario [simulation] dt, max_time; CLI --dt)"
        )
    nearest = round(steps)
    if nearest >= 1 and abs(steps - nearest) <= 1e-9 * steps:
        return int(nearest)
    return math.ceil(steps)


__all__ = ["MAX_FLIGHT_STEPS", "MAX_MAGNITUDE", "MAX_MEMORY_LIMIT", "MAX_NODES",
           "MIN_MAGNITUDE", "MIN_RELATIVE_SPACING", "check_disk", "check_memory",
           "check_memory_limit", "fields_bytes", "flight_steps", "graph_build_bytes",
           "stencil_counts"]

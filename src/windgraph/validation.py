"""The one validation layer of the Python API, as scipy.sparse.csgraph's ``_validation``.

Scenario files are validated in :mod:`windgraph.io.scenario`; this module serves the
public functions, so that a call with a wrongly shaped or non-finite array, an unknown
option, a number out of range or a node number outside the grid raises a
:class:`~windgraph.errors.WindgraphError` naming the argument, not a numpy error from deep
inside a kernel. Every entry point uses these checks; inner kernels trust their inputs.
It also fixes the default worker count once (:func:`cpu_count`, :func:`worker_count`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import WindgraphError


def as_floats(value: Any, name: str, expected: str = "numbers") -> NDArray[np.float64]:
    """A float copy of ``value``, or a WindgraphError ``"{name} must be {expected}, got ..."``.

    Never a bare numpy error; strings and booleans are not numbers; the value shown in
    the message is :func:`brief` of it.
    """
    if not isinstance(value, str | bytes | bool | np.bool_):
        try:
            return np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            pass
    raise WindgraphError(f"{name} must be {expected}, got {brief(value)}") from None


def refuse_booleans(value: Any, name: str) -> None:
    """Raise ``"{name} must be numbers, got booleans"`` for an array_like of booleans
    (:func:`as_floats` reads them as 0 and 1); a ragged value is left to it."""
    try:
        booleans = np.asarray(value).dtype.kind == "b"
    except (TypeError, ValueError):
        return
    if booleans:
        raise WindgraphError(f"{name} must be numbers, got booleans")


def brief(value: object) -> str:
    """``repr(value)`` on one line, at most 120 characters (for an error message)."""
    shown = " ".join(repr(value).split())
    return shown if len(shown) <= 120 else shown[:117] + "..."


def point_text(point: Any) -> str:
    """``(x1, x2)`` with every digit of each float (``(10.000001, 2.0)``): a position just
    outside a bound is not shown as on it, as ``%g`` would."""
    return f"({float(point[0])!r}, {float(point[1])!r})"


def freeze_floats(instance: object, name: str, values: NDArray[np.float64]) -> None:
    """Store checked ``values`` in the frozen dataclass field ``name`` of ``instance``: a
    float for shape (), else a tuple of floats (hashable, JSON-ready)."""
    stored = float(values) if values.ndim == 0 else tuple(float(v) for v in values)
    object.__setattr__(instance, name, stored)


def as_points(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as a float array of shape (..., 2) of finite numbers, or an error naming it."""
    if isinstance(value, str | bytes):
        raise WindgraphError(f"{name} must be an array of numbers of shape (..., 2)")
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise WindgraphError(f"{name} must be an array of numbers of shape (..., 2)") from None
    if a.shape[-1:] != (2,):
        raise WindgraphError(f"{name} must have shape (..., 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WindgraphError(f"{name} must be finite")
    return a


def as_vectors(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as a float array of shape (..., 2) (no copy where it is one), or an error
    naming it. Only the shape and the dtype are checked (booleans, strings and objects
    are refused), not finiteness: for the public doors of hot kernels."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):  # ragged
        raise WindgraphError(f"{name} must be an array of numbers of shape (..., 2)") from None
    if a.dtype.kind not in "iuf":
        raise WindgraphError(f"{name} must be an array of numbers of shape (..., 2), got "
                             f"{a.dtype} values")
    if a.shape[-1:] != (2,):
        raise WindgraphError(f"{name} must have shape (..., 2), got {a.shape}")
    return a.astype(float, copy=False)


def as_point(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as one finite point, a float array of shape (2,), or an error naming it."""
    p = as_points(value, name)
    if p.shape != (2,):
        raise WindgraphError(f"{name} must have shape (2,), got {p.shape}")
    return p


def as_point_list(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as finite points, a float array of shape (n, 2), or an error naming it."""
    p = as_points(value, name)
    if p.ndim != 2:
        raise WindgraphError(f"{name} must have shape (n, 2), got {p.shape}")
    return p


def check_type(value: object, expected: type, name: str) -> None:
    """Refuse ``value`` unless it is an ``expected`` (``"{name} must be a X, got Y"``)."""
    if not isinstance(value, expected):
        raise WindgraphError(f"{name} must be a {expected.__name__}, got "
                             f"{type(value).__name__}")


def check_choice(value: object, choices: Iterable[str], name: str) -> None:
    """Refuse ``value`` unless it is one of ``choices``, listing them."""
    options = tuple(choices)
    if not isinstance(value, str) or value not in options:  # an array never compares
        raise WindgraphError(f"{name} must be one of {', '.join(options)}, got {value!r}")


def positive_number(value: float, name: str) -> float:
    """``value`` as a float if it is a finite number ``> 0``, else an error naming it (a
    bool, a string or an array is refused)."""
    if isinstance(value, bool | np.bool_) or not isinstance(
            value, int | float | np.integer | np.floating) or not (
            np.isfinite(x := float(value)) and x > 0):
        raise WindgraphError(f"{name} must be a finite number > 0, got {value!r}")
    return x


def check_flag(value: object, name: str) -> bool:
    """``value`` if it is ``True`` or ``False`` (numpy's too), else an error naming it (a
    string such as ``"no"`` is not read as true)."""
    if not isinstance(value, bool | np.bool_):
        raise WindgraphError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def at_least(value: int, minimum: int, name: str) -> int:
    """``value`` if it is ``>= minimum``, else an error naming it."""
    if not value >= minimum:
        raise WindgraphError(f"{name} must be >= {minimum}, got {value!r}")
    return value


def node_numbers(nodes: ArrayLike, n_nodes: int, name: str) -> NDArray[np.intp]:
    """Node numbers as intp, checked to be whole numbers in ``0..n_nodes-1`` (never wrapped).

    Whole numbers given as floats are accepted; anything else (fractions, positions,
    non-finite values) is refused with a hint.
    """
    i = np.asarray(nodes)
    if i.size and not np.issubdtype(i.dtype, np.integer):
        whole = np.issubdtype(i.dtype, np.number) and bool(np.all(np.isfinite(i))) and bool(
            np.all(np.mod(i, 1) == 0))
        if not whole:
            raise WindgraphError(f"{name} must be integer node numbers, got "
                                 f"{i.ravel()[:4].tolist()} (positions? use grid.nearest_node)")
    outside = (i < 0) | (i >= n_nodes)  # before the cast, which would wrap 1e30 or 2**64-1
    if np.any(outside):
        v = i[outside].flat[0]
        raise WindgraphError(f"{name} must be node numbers in [0, {n_nodes}), got "
                             f"{int(v) if np.issubdtype(i.dtype, np.integer) else f'{v:g}'}")
    return i.astype(np.intp)


def cpu_count() -> int:
    """CPUs this process may run on (its affinity where the platform tells), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1  # pragma: no cover - platforms without affinity


def worker_count(workers: int | None, n_tasks: int) -> int:
    """``workers`` (default :func:`cpu_count`), at least 1 and at most ``n_tasks``."""
    if workers is None:
        workers = cpu_count()
    return max(1, min(int(workers), max(1, n_tasks)))


def check_fields_out(out: tuple[NDArray, NDArray], n_roots: int, n_nodes: int) -> None:
    """``out`` must be (cost, int32 hop) arrays of shape (n_roots, n_nodes)."""
    cost, hop = out
    if cost.shape != (n_roots, n_nodes) or hop.shape != cost.shape or hop.dtype != np.int32:
        raise WindgraphError(
            f"out must be (cost, int32 hop) arrays of shape ({n_roots}, {n_nodes})")


def check_count(value: object, name: str, *, minimum: int = 1) -> int:
    """``value`` as an ``int >= minimum`` (a bool, float or string is refused)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise WindgraphError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise WindgraphError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


#: Float types of stored costs and graph weights.
FLOAT_DTYPES = (np.float32, np.float64)


def check_float_dtype(dtype: object, name: str = "dtype") -> type:
    """``dtype`` as ``np.float32`` or ``np.float64`` (anything else is refused: an integer
    type would truncate costs)."""
    try:
        dt = np.dtype(dtype)  # type: ignore[call-overload]
    except TypeError:
        raise WindgraphError(f"{name} must be float32 or float64, got {dtype!r}") from None
    if dtype is None or dt.type not in FLOAT_DTYPES:
        raise WindgraphError(f"{name} must be float32 or float64, got {dtype!r}")
    return dt.type


def as_node_indices(value: ArrayLike, name: str, n_nodes: int) -> NDArray[np.intp]:
    """Node numbers as an intp array, each an integer in ``[0, n_nodes)``.

    Integers and integral floats are accepted; a fraction (``120.5``), a bool, a string,
    ``nan`` or a number out of range is refused naming ``name`` (never truncated or
    wrapped).
    """
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise WindgraphError(f"{name} must be integer node numbers") from None
    if a.dtype.kind == "O":
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise WindgraphError(f"{name} must be integer node numbers") from None
    if a.dtype.kind not in "iuf" or a.dtype.kind == "b":
        raise WindgraphError(f"{name} must be integer node numbers, got {a.dtype} values")
    if a.dtype.kind == "f":
        if a.size and not (np.all(np.isfinite(a)) and np.all(np.mod(a, 1) == 0)):
            bad = a[~(np.isfinite(a) & (np.mod(np.where(np.isfinite(a), a, 0), 1) == 0))]
            raise WindgraphError(f"{name} must be integer node numbers, got "
                                 f"{bad.ravel()[:1].tolist()[0]!r}")
    if a.size:
        low, high = a.min(), a.max()
        if low < 0 or high >= n_nodes:
            first = a[(a < 0) | (a >= n_nodes)].ravel()[0]
            raise WindgraphError(f"{name} must be node numbers in [0, {n_nodes}), got "
                                 f"{first.item()!r}")
    return a.astype(np.intp)


def closest_pair(points: NDArray[np.float64]) -> tuple[int, int, float] | None:
    """The two closest of ``points`` (K, 2): indices ``a < b`` and their distance.

    ``None`` for fewer than two points. O(K^2) memory: for fleets, not point clouds.
    """
    if len(points) < 2:
        return None
    gap = np.hypot(*(points[:, None, :] - points[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(gap, np.inf)
    a, b = sorted(int(k) for k in np.unravel_index(int(np.argmin(gap)), gap.shape))
    return a, b, float(gap[a, b])

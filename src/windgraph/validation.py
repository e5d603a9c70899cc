"""Shared checks for array arguments of the public functions.

Scenario files are validated in :mod:`windgraph.io.scenario`; this module serves the Python
API, so that a function called with a wrongly shaped or non-finite array raises a
:class:`~windgraph.errors.WindgraphError` naming the argument, not a numpy error from deep
inside a kernel.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import WindgraphError


def as_points(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as a float array of shape (..., 2) of finite numbers, or an error naming it."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise WindgraphError(f"{name} must be an array of numbers of shape (..., 2)") from None
    if a.shape[-1:] != (2,):
        raise WindgraphError(f"{name} must have shape (..., 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WindgraphError(f"{name} must be finite")
    return a


def as_point(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """``value`` as one finite point, a float array of shape (2,), or an error naming it."""
    p = as_points(value, name)
    if p.shape != (2,):
        raise WindgraphError(f"{name} must have shape (2,), got {p.shape}")
    return p

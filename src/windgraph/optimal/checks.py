"""Path checks: how far a sampled path leaves the domain or enters a barrier."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..model.barriers import Barrier, any_segment_hits

#: A path is feasible when it leaves the domain or enters a barrier by at most this
#: fraction of the domain's extent (the collocation keeps ``COLLOCATION_MARGIN`` clear).
FEASIBILITY_RTOL = 1e-7


def path_violation(
    positions: ArrayLike, bounds: ArrayLike, barriers: tuple[Barrier, ...] = ()
) -> float:
    """Largest excursion of a sampled path out of the domain or into a barrier.

    Parameters
    ----------
    positions : array_like, shape (K, 2)
        The path's samples; the polyline through them is what is tested.
    bounds : array_like, shape (2, 2)
        The domain ``[[x1_min, x1_max], [x2_min, x2_max]]``.
    barriers : tuple of barriers

    Returns
    -------
    float
        Length units, ``>= 0``: the larger of the distance outside the domain and the
        depth inside a barrier (on a segment that meets a barrier, the depth of 33 points
        along it), 0 for a path that stays clear.
    """
    p = np.asarray(positions, dtype=float)
    b = np.asarray(bounds, dtype=float)
    worst = float(np.max(np.maximum(b[:, 0] - p, p - b[:, 1]), initial=0.0))
    if len(p) >= 2 and barriers:
        hits = any_segment_hits(barriers, p[:-1], p[1:])
        lam = np.linspace(0.0, 1.0, 33)[:, None, None]
        dense = ((1 - lam) * p[:-1][hits] + lam * p[1:][hits]).reshape(-1, 2)
        points = np.concatenate([p, dense])
        for barrier in barriers:
            worst = max(worst, float(np.max(barrier.depth(points), initial=0.0)))
    return max(worst, 0.0)


def _extent(bounds) -> float:
    b = np.asarray(bounds, dtype=float)
    return float(np.max(b[:, 1] - b[:, 0]))


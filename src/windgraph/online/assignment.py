"""Target assignment over estimated costs (paper Section 3.3 and Algorithm 2).

Given the estimated cost matrix ``C[i, k] = D[node(I_i), node(T_k)]`` of shape (M, T),
``M <= T``, choose a distinct target for every UAV:

``"permutations"``
    The paper's Algorithm 2: every injective map UAV -> target, the exact minimum of the
    summed cost. ``T! / (T - M)!`` candidates; refused above :data:`MAX_PERMUTATIONS`.
``"hungarian"``
    :func:`scipy.optimize.linear_sum_assignment`: the same minimum in O(T^3), any size.
``"bottleneck"``
    Minimise the largest cost (the mission's makespan, when cost is time), ties broken by
    the smallest sum: a threshold search with maximum bipartite matchings, then a
    Hungarian solve restricted to the optimal threshold. Exact.

``"fixed"``
    UAV ``i`` goes to target ``i`` (needs as many targets as UAVs); the classic
    benchmarks where the pairing is part of the problem (a swap, a formation).

Unreachable pairs (``inf``) are never assigned. When no assignment serves every UAV an
:class:`~windgraph.errors.AssignmentError` names the UAVs that cannot be served.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import AssignmentError, WindgraphError
from ..model.problem import ASSIGNMENT_METHODS, AssignmentMethod
from ..validation import check_choice

#: Largest number of candidate assignments ``T! / (T - M)!`` that "permutations" enumerates:
#: 3,265,920 = 9 x 9!. It admits every fleet of up to 9 targets (9 UAVs on 9 targets is
#: 9! = 362,880 candidates) and 8 UAVs on 10 targets (1,814,400), not 9 on 10 (3,628,800).
MAX_PERMUTATIONS = 9 * 362_880


@dataclass(frozen=True)
class Assignment:
    """A UAV -> target assignment.

    Attributes
    ----------
    targets : ndarray of intp, shape (M,)
        ``targets[i]`` is the index (into the fleet's target list) given to UAV ``i``.
    costs : ndarray, shape (M,)
        Estimated cost of each UAV's assignment.
    method : str
    objective : {"sum", "bottleneck"}
    """

    targets: NDArray[np.intp]
    costs: NDArray[np.float64]
    method: str
    objective: Literal["sum", "bottleneck"]

    @property
    def total_cost(self) -> float:
        return float(self.costs.sum())

    @property
    def makespan(self) -> float:
        return float(self.costs.max()) if len(self.costs) else 0.0


def _validate(costs: ArrayLike) -> NDArray[np.float64]:
    try:
        c = np.asarray(costs, dtype=float)
    except (TypeError, ValueError):
        raise WindgraphError("costs must be a matrix of numbers of shape (M, T)") from None
    if c.ndim != 2:
        raise WindgraphError(f"costs must be a matrix of shape (M, T), got shape {c.shape}")
    m, t = c.shape
    if m > t:
        raise AssignmentError(f"{m} UAVs but only {t} targets: each UAV needs its own target")
    if np.any(np.isnan(c)) or np.any(c < 0):
        raise WindgraphError("costs must be non-negative numbers or inf (unreachable)")
    limit = np.finfo(float).max / (m + 2)  # no sum of M costs, nor a difference, overflows
    if np.any(np.isfinite(c) & (c > limit)):
        largest = float(c[np.isfinite(c)].max())
        raise WindgraphError(f"costs must be inf (unreachable) or below {limit:.3g}, so that "
                             f"sums of {m} of them stay finite; got {largest:.3g}")
    return c


def unserved_uavs(reachable: NDArray[np.bool_]) -> tuple[int, ...]:
    """UAVs left without a target by a maximum matching on the reachable pairs (M, T)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import maximum_bipartite_matching

    match = maximum_bipartite_matching(sp.csr_array(reachable.astype(np.int8)), perm_type="column")
    return tuple(int(i) for i in np.flatnonzero(match < 0))


def _raise_unserved(c: NDArray[np.float64]) -> None:
    """Raise unless some assignment reaches a target for every UAV.

    The UAVs named are those a maximum matching of the reachable pairs leaves out: as
    many as cannot be served, every UAV that reaches no target among them.
    """
    reachable = np.isfinite(c)
    unserved = unserved_uavs(reachable)
    if not unserved:
        return
    stranded = [int(i) for i in np.flatnonzero(~reachable.any(axis=1))]
    competing = [i for i in unserved if i not in stranded]
    parts = []
    if stranded:
        parts.append(f"UAV(s) {stranded} cannot reach any target")
    if competing:
        parts.append(f"UAV(s) {competing} are left without a reachable target (they compete "
                     "with others for the same few targets)")
    raise AssignmentError("no assignment serves every UAV: " + "; ".join(parts),
                          unserved=unserved)


def assign_permutations(costs: ArrayLike) -> Assignment:
    """Exact minimum-sum assignment by enumerating every injective map (Algorithm 2)."""
    c = _validate(costs)
    m, t = c.shape
    count = math.perm(t, m)
    if count > MAX_PERMUTATIONS:
        raise WindgraphError(
            f"assignment 'permutations' would enumerate {count:,} candidates for {m} UAVs and "
            f"{t} targets (limit {MAX_PERMUTATIONS:,}); use 'hungarian', which is exact at any size"
        )
    _raise_unserved(c)
    if m == 0:
        return Assignment(np.zeros(0, np.intp), np.zeros(0), "permutations", "sum")
    perms = np.array(list(itertools.permutations(range(t), m)), dtype=np.intp).reshape(-1, m)
    totals = c[np.arange(m), perms].sum(axis=1)
    best = perms[int(np.argmin(totals))]
    return Assignment(best, c[np.arange(m), best], "permutations", "sum")


def assign_hungarian(costs: ArrayLike) -> Assignment:
    """Exact minimum-sum assignment (scipy's ``linear_sum_assignment``), M <= T."""
    from scipy.optimize import linear_sum_assignment  # loaded only by the methods using it

    c = _validate(costs)
    _raise_unserved(c)
    rows, cols = linear_sum_assignment(c)
    order = np.argsort(rows)
    targets = cols[order].astype(np.intp)
    return Assignment(targets, c[np.arange(len(targets)), targets], "hungarian", "sum")


def assign_bottleneck(costs: ArrayLike) -> Assignment:
    """Minimise the largest assigned cost; among those, the smallest sum. Exact."""
    from scipy.optimize import linear_sum_assignment

    c = _validate(costs)
    m, _ = c.shape
    _raise_unserved(c)
    if m == 0:
        return Assignment(np.zeros(0, np.intp), np.zeros(0), "bottleneck", "bottleneck")
    levels = np.unique(c[np.isfinite(c)])
    lo, hi = 0, len(levels) - 1  # the full finite set admits a matching (checked above)
    while lo < hi:
        mid = (lo + hi) // 2
        if not unserved_uavs(c <= levels[mid]):
            hi = mid
        else:
            lo = mid + 1
    threshold = levels[lo]
    restricted = np.where(c <= threshold, c, np.inf)
    rows, cols = linear_sum_assignment(restricted)
    targets = cols[np.argsort(rows)].astype(np.intp)
    return Assignment(targets, c[np.arange(m), targets], "bottleneck", "bottleneck")


def assign_fixed(costs: ArrayLike) -> Assignment:
    """UAV ``i`` to target ``i``: needs a square cost matrix, every diagonal entry finite."""
    c = _validate(costs)
    m, t = c.shape
    if m != t:
        raise AssignmentError(f"assignment 'fixed' sends UAV i to target i: needs as many "
                              f"targets as UAVs, got {t} targets for {m} UAVs")
    diag = np.diagonal(c).copy()
    stranded = tuple(int(i) for i in np.flatnonzero(~np.isfinite(diag)))
    if stranded:
        raise AssignmentError(f"assignment 'fixed': UAV(s) {list(stranded)} cannot reach "
                              "their own target", unserved=stranded)
    return Assignment(np.arange(m, dtype=np.intp), diag, "fixed", "sum")


_METHODS = {
    "fixed": assign_fixed,
    "permutations": assign_permutations,
    "hungarian": assign_hungarian,
    "bottleneck": assign_bottleneck,
}


def assign(costs: ArrayLike, method: AssignmentMethod = "hungarian") -> Assignment:
    """Assign targets by ``method`` (see the module docstring).

    Parameters
    ----------
    costs : array_like, shape (M, T)
        Estimated costs, ``inf`` where a UAV cannot reach a target.
    method : {"permutations", "hungarian", "bottleneck", "fixed"}

    Examples
    --------
    >>> from windgraph import assign
    >>> a = assign([[3.0, 1.0], [2.0, 5.0]], "hungarian")
    >>> a.targets, a.costs, a.total_cost
    (array([1, 0]), array([1., 2.]), 3.0)
    """
    check_choice(method, ASSIGNMENT_METHODS, "assignment")
    return _METHODS[method](costs)

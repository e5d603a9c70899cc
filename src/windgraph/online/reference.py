"""Flight references: a route of waypoints (with optional holds) for a UAV to follow.

A UAV given a :class:`Reference` ignores the roadmap's next hops. It aims at waypoint
``k`` and flies toward it by eq. 10 (from the current position to the waypoint, with the
wind at their midpoint, recomputed every step: the same law as the roadmap guidance's
``"waypoint"`` mode flies between nodes). Waypoint ``k`` is *reached* when a step's chord
passes within the arrival tolerance of it; the UAV then aims at ``k + 1``, unless it may
not leave ``k`` yet (``hold_until[k]`` later than the time it reached it): it then holds
its position with ``u = -w(p)`` until ``hold_until[k]``. With
``simulate(..., split_steps=True)`` the step that passes waypoint ``k`` is split there and
its rest flown toward ``k + 1``. A hold that the control set cannot fly (``-w(p)`` not
admissible) ends the flight with
:attr:`~windgraph.online.stops.StopReason.HOLD_NOT_ADMISSIBLE`. The last waypoint is the
target: reaching it is the arrival (its ``hold_until`` is not used; an arrived UAV stays at
its target).

A reference may also be *timed* (``arrive_at``, a separated plan's schedule): the leg to
waypoint ``k`` is then flown on the plan's motion, the straight line from waypoint
``k - 1`` (left at its hold's end or its arrival time) to waypoint ``k`` at the pace that
reaches it at ``arrive_at[k]``. Each step aims at where that motion has the UAV a look-ahead
later (a cell's flight time at top speed) with eq. 10's motion over that time (the control
``u = (q - p) / tau - w(m)``), wherever that control is admissible, and by eq. 10 toward
the waypoint where it is not (late, or too early for the control set); see
:func:`~windgraph.online.closed_loop.reference_control`. Eq. 10 alone re-optimises each
leg's duration from wherever the UAV is: for fuel in a varying wind that drifts from the
plan's timing (a planned arrival of 61.7 flown in 46.0), and a separated plan is only
separated on its schedule.

Both engines of :func:`~windgraph.online.simulation.simulate` follow references.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..validation import as_floats, refuse_booleans


@dataclass(frozen=True, eq=False)
class Reference:
    """A route for one UAV to follow instead of the roadmap's next hops.

    Attributes
    ----------
    waypoints : ndarray, shape (K, 2)
        Length units. ``waypoints[0]`` is (near) the start, ``waypoints[-1]`` the target.
    hold_until : ndarray, shape (K,), or None
        Time units from the fleet's ``t = 0``: the UAV may not leave waypoint ``k`` before
        ``hold_until[k]`` (it holds position there). ``hold_until[0]`` is the departure
        delay. ``None``: no holds.
    arrive_at : ndarray, shape (K,), or None
        Time units from the fleet's ``t = 0``: when the UAV should reach each waypoint
        (``-inf``: no time); see the module docstring. ``None``: untimed.
    """

    waypoints: NDArray[np.float64]
    hold_until: NDArray[np.float64] | None = None
    arrive_at: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        w = np.array(self.waypoints, dtype=float)  # a copy, frozen below
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 1:
            raise WindgraphError(f"waypoints must have shape (K, 2) with K >= 1, got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise WindgraphError("waypoints must be finite numbers")
        w.flags.writeable = False
        object.__setattr__(self, "waypoints", w)
        for name in ("hold_until", "arrive_at"):  # times per waypoint, -inf for none
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, list | tuple):  # to_dict's None: no time
                value = [-np.inf if v is None else v for v in value]
            refuse_booleans(value, name)
            t = as_floats(value, name)
            if t.shape != (len(w),):
                raise WindgraphError(f"{name} must have shape ({len(w)},) like the "
                                     f"waypoints, got {t.shape}")
            if np.any(np.isnan(t)) or np.any(t == np.inf):
                raise WindgraphError(f"{name} must be finite numbers (or -inf for none)")
            t.flags.writeable = False
            object.__setattr__(self, name, t)

    @classmethod
    def polyline(cls, waypoints: ArrayLike, departure: float = 0.0) -> Reference:
        """Waypoints with no hold but an optional departure delay (time units)."""
        w = np.asarray(waypoints, dtype=float)
        if departure == 0.0:
            return cls(w)
        hold = np.full(len(w), -np.inf)
        hold[0] = departure
        return cls(w, hold)

    @property
    def departure(self) -> float:
        """The departure delay ``hold_until[0]`` (0 without holds)."""
        return 0.0 if self.hold_until is None else max(0.0, float(self.hold_until[0]))

    def to_dict(self) -> dict:
        def times(values):
            return None if values is None else [
                None if not np.isfinite(v) else float(v) for v in values]

        return {"waypoints": self.waypoints.tolist(), "hold_until": times(self.hold_until),
                "arrive_at": times(self.arrive_at)}


def pack_references(references: Sequence[Reference | None] | None, m: int):
    """References of M UAVs as arrays: points (M, K, 2), counts (M,), holds (M, K),
    arrival times (M, K) (``-inf``: none).

    ``None`` (for the fleet or a UAV) is the roadmap guidance: count 0.
    """
    if references is None:
        return (np.zeros((m, 1, 2)), np.zeros(m, dtype=np.int64), np.full((m, 1), -np.inf),
                np.full((m, 1), -np.inf))
    refs = list(references)
    if len(refs) != m:
        raise WindgraphError(f"references must hold one Reference (or None) per UAV ({m}), "
                             f"got {len(refs)}")
    for i, r in enumerate(refs):
        if r is not None and not isinstance(r, Reference):
            raise WindgraphError(f"references[{i}] must be a Reference or None, got "
                                 f"{type(r).__name__}")
    k = max([len(r.waypoints) for r in refs if r is not None], default=1)
    points = np.zeros((m, k, 2))
    holds = np.full((m, k), -np.inf)
    arrivals = np.full((m, k), -np.inf)
    counts = np.zeros(m, dtype=np.int64)
    for i, r in enumerate(refs):
        if r is None:
            continue
        n = len(r.waypoints)
        points[i, :n] = r.waypoints
        counts[i] = n
        if r.hold_until is not None:
            holds[i, :n] = r.hold_until
        if r.arrive_at is not None:
            arrivals[i, :n] = r.arrive_at
    return points, counts, holds, arrivals

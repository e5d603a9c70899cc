"""Why a flight ended: one enum, and the prose rendered from it.

The codes are shared by both bindings of the closed loop
(:mod:`windgraph.online.closed_loop`, also as ``windgraph._compiled.pack.EndCode``); the
guidance's own failures have the same numbers in
:class:`~windgraph.online.guidance.GuidanceStatus`, which takes them from here. This
module imports nothing of windgraph (the kernels' packer reads it).
"""

from __future__ import annotations

from enum import IntEnum


class StopReason(IntEnum):
    """The reason a UAV's flight ended (:attr:`Flight.stop <windgraph.Flight>`)."""

    ARRIVED = 0  #: the step's chord passed within the arrival tolerance of the target
    TIME_LIMIT = 1  #: still flying at the time limit
    UNREACHABLE = 2  #: no roadmap path from the nearest node (or its cell's corners)
    NO_CONTROL = 3  #: no admissible control toward the aim point (wind too strong)
    OUTSIDE = 4  #: the guidance found the UAV outside the domain
    LEFT_DOMAIN = 5  #: strayed past the domain's edge by more than the domain tolerance
    ENTERED_BARRIER = 6  #: deeper inside a barrier than the boundary tolerance
    HOLD_NOT_ADMISSIBLE = 7  #: a reference's hold the wind does not allow (``-w`` not in the set)
    STALLED = 8  #: no ground progress over the stall window (see ``simulate``'s ``stall_time``)

    @property
    def prose(self) -> str:
        """The sentence a report prints (``Flight.reason``, JSON ``"reason"``)."""
        return _PROSE[self]


_PROSE = {
    StopReason.ARRIVED: "arrived",
    StopReason.TIME_LIMIT: "time limit reached before arrival",
    StopReason.UNREACHABLE: "target unreachable from the nearest node (no path in the roadmap)",
    StopReason.NO_CONTROL: "no admissible control toward the next node (wind too strong)",
    StopReason.OUTSIDE: "left the domain",
    StopReason.LEFT_DOMAIN: "left the domain",
    StopReason.ENTERED_BARRIER: "entered a barrier",
    StopReason.HOLD_NOT_ADMISSIBLE: "cannot hold position at a waypoint (wind stronger than "
                                    "the control set)",
    StopReason.STALLED: "stalled: no progress (the eq. 10 leg toward the aim point, priced at "
                        "its midpoint wind, is a drift the wind at the UAV cancels)",
}

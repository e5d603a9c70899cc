"""On-line guidance: the feedback velocity of eq. 11, for a whole fleet in one call.

For a UAV at position ``p`` bound for target position ``T`` (target node ``b``):

1. ``a`` = nearest node of ``p`` (eq. 8-9);
2. the aim point is node ``P[a, b]``, the next hop of the roadmap;
3. ``u*`` solves eq. 10 from ``p`` to the aim point with the wind at their midpoint, by
   the same closed forms as the off-line edge costs
   (:func:`~windgraph.model.edge_costs.solve_segments`).

The paper stops guiding once ``||p - T|| <= s`` (the mesh size), which leaves the UAV up
to ``s`` short of its target. windgraph instead flies that **last stretch straight to the
target**: within ``s`` of ``T`` the aim point is ``T`` itself. The final approach is a
single eq. 10 segment of length at most ``s``, which is exactly the kind of segment the
graph's edges are made of, so it adds no error of a new kind.

Two laws, chosen by ``mode``:

``"nearest"``
    The paper's eq. 11 literally: a stateless feedback ``u*(p)``; the aim point is
    recomputed from the nearest node at every call. The aim jumps forward each time the
    nearest node changes, before the previous aim is reached, so the realised path cuts
    between the graph's nodes; for the fuel objective, whose cheap edges are aligned with
    the wind, those cuts cost markedly more fuel than the estimate.
``"waypoint"`` (default)
    The same law with the temporary target held (the paper's word, "temporary target")
    until the UAV's nearest node is that target, or until it no longer lies closer to the
    goal than the nearest node does. The UAV then flies the graph's own edges, and its
    realised cost tracks the estimate ``D``.

Near a barrier a UAV can sit in the cell of a node that is inside the barrier (such a
node has no edges). It then aims at the nearest corner of its grid cell that has a path
to the target, and resumes once back in a free node's cell.

Every array is over the fleet: positions (M, 2) in, velocities (M, 2) out. UAVs that
cannot be guided get a status code (never an exception) and a ``nan`` velocity.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import WindgraphError
from ..model.barriers import any_segment_hits
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..offline.roadmap import Roadmap
from ..options import GUIDANCE_MODES, GuidanceMode
from ..validation import as_vectors, check_choice, positive_number
from .stops import StopReason


class GuidanceStatus(IntEnum):
    """Why a UAV got (or did not get) a velocity."""

    EN_ROUTE = 0  #: heading for the next node of its shortest path
    FINAL_APPROACH = 1  #: within ``s`` of the target, heading straight for it
    #: no path from its nearest node (or its cell's corners) to the target
    UNREACHABLE = int(StopReason.UNREACHABLE)
    #: no admissible control flies toward the aim point (wind too strong)
    NO_CONTROL = int(StopReason.NO_CONTROL)
    #: the UAV is outside the domain by more than half a grid spacing
    OUTSIDE = int(StopReason.OUTSIDE)


# plain ints for the hot path (an IntEnum in numpy expressions is slow)
_UNREACHABLE, _NO_CONTROL, _OUTSIDE = map(int, (
    GuidanceStatus.UNREACHABLE, GuidanceStatus.NO_CONTROL, GuidanceStatus.OUTSIDE))

# corners of a grid cell, as index offsets from its lower-left node
_CORNERS = np.array([[0, 0], [0, 1], [1, 0], [1, 1]], dtype=np.intp)


@dataclass(frozen=True)
class GuidanceCommand:
    """One guidance step for M UAVs.

    Attributes
    ----------
    velocity : ndarray, shape (M, 2)
        Commanded air-relative velocity ``u*``; ``nan`` where ``status >= UNREACHABLE``.
    aim : ndarray, shape (M, 2)
        Point each UAV is heading for (a node, or the target itself).
    waypoint : ndarray of intp, shape (M,)
        Node each UAV is heading for (``-1`` on final approach or when unreachable); pass
        it back to the next call in ``"waypoint"`` mode.
    node : ndarray of intp, shape (M,)
        Nearest node ``a`` of each UAV.
    status : ndarray of int8, shape (M,)
        :class:`GuidanceStatus` codes.
    """

    velocity: NDArray[np.float64]
    aim: NDArray[np.float64]
    waypoint: NDArray[np.intp]
    node: NDArray[np.intp]
    status: NDArray[np.int8]


class FleetGuidance:
    """Guidance law bound to a roadmap, a problem and the fleet's assigned targets.

    Parameters
    ----------
    problem : Problem
        Supplies the wind, control set and running cost (as off-line).
    roadmap : Roadmap
        Must have every target node among its roots.
    targets : array_like, shape (M, 2)
        Target position of each UAV (length units).
    mode : {"waypoint", "nearest"}
        See the module docstring.
    final_radius : float, optional
        Distance within which a UAV flies straight to its target, > 0; default the mesh
        size.

    Examples
    --------
    >>> from windgraph import (DiskControl, FleetGuidance, Grid, Problem, Roadmap, TimeCost,
    ...                        UniformWind)
    >>> grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    >>> problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    >>> guide = FleetGuidance(problem, Roadmap.build(problem, [20]), [[4.0, 0.0]])
    >>> command = guide(np.array([[0.0, 0.0]]))  # one UAV at (0, 0)
    >>> command.velocity, command.waypoint  # full airspeed toward node 5, at (1, 0)
    (array([[2., 0.]]), array([5]))
    """

    def __init__(
        self,
        problem: Problem,
        roadmap: Roadmap,
        targets: ArrayLike,
        mode: GuidanceMode = "waypoint",
        final_radius: float | None = None,
    ) -> None:
        check_choice(mode, GUIDANCE_MODES, "mode")
        grid = roadmap.grid
        self.problem = problem
        self.roadmap = roadmap
        self.mode = mode
        self.targets = np.asarray(targets, dtype=float).reshape(-1, 2)
        self.target_nodes = grid.nearest_node(self.targets)
        self._rows = roadmap.root_index(self.target_nodes)
        self.final_radius = (grid.mesh_size if final_radius is None
                             else positive_number(final_radius, "final_radius"))
        self._lower = grid.lower
        self._spacing = grid.spacing
        self._n2 = grid.shape[1]
        self._top = np.asarray(grid.shape) - 1
        self._tol = 0.5  # index units: OUTSIDE = beyond every node's cell
        # a held waypoint is dropped (re-planned) once farther than r + s, in index units
        self._hold2 = ((problem.radius + grid.mesh_size) / grid.spacing.min()) ** 2
        #: distance to a held waypoint (length units) below which a UAV may switch even
        #: if the next leg touches a barrier (so it can round a corner it cannot see past)
        self.switch_radius = 0.02 * grid.mesh_size
        self._switch2 = (self.switch_radius / grid.spacing.max()) ** 2

    @property
    def rows(self) -> NDArray[np.intp]:
        """Row of each UAV's target node in the roadmap's fields, shape (M,)."""
        return self._rows

    def pack(self):
        """This law's data for the scalar closed loop
        (:class:`windgraph.online.closed_loop.Guide`)."""
        from .closed_loop import Guide

        # always C-ordered and read-only (a roadmap read from a file or a field store is
        # read-only): numba compiles the loop again, some 50 s, for another kind of array
        next_hop = np.ascontiguousarray(self.roadmap.next_hop).view()
        next_hop.flags.writeable = False
        return Guide(next_hop, float(self._lower[0]), float(self._lower[1]),
                     float(self._spacing[0]), float(self._spacing[1]), int(self._n2),
                     float(self._top[0]), float(self._top[1]), self.mode == "waypoint",
                     float(self._hold2), float(self._switch2), float(self.final_radius))

    def __call__(
        self, positions: ArrayLike, waypoints: NDArray[np.intp] | None = None
    ) -> GuidanceCommand:
        """Velocity command of every UAV at ``positions`` (shape (M, 2)).

        ``waypoints`` (shape (M,)) is the previous command's ``waypoint`` (``"waypoint"``
        mode; ignored in ``"nearest"`` mode, and ``None`` on the first call).
        """
        p = as_vectors(positions, "positions")
        if p.shape != self.targets.shape:
            raise WindgraphError(f"positions must have shape {self.targets.shape} (one per "
                                 f"target), got {p.shape}")
        if np.isnan(p).any():  # (an infinite position is a UAV OUTSIDE: a status)
            raise WindgraphError("positions must be numbers, got nan")
        frac = (p - self._lower) / self._spacing
        outside = ((frac < -self._tol) | (frac > self._top + self._tol)).any(axis=1)
        k = np.clip(np.rint(frac), 0, self._top).astype(np.intp)
        node = k[:, 0] * self._n2 + k[:, 1]
        rows = self._rows
        hop = self.roadmap.next_hop[rows, node]
        if self.mode == "waypoint" and waypoints is not None:
            w1, w2 = np.divmod(np.maximum(waypoints, 0), self._n2)
            reach2 = (frac[:, 0] - w1) ** 2 + (frac[:, 1] - w2) ** 2  # in index units
            keep = (waypoints >= 0) & (waypoints != node) & (reach2 <= self._hold2)
            if self.problem.barriers:
                keep |= self._blocked_switch(p, frac, waypoints, hop, keep, reach2)
            hop = np.where(keep, waypoints, hop)
        gap = self.targets - p
        final = gap[:, 0] ** 2 + gap[:, 1] ** 2 <= self.final_radius**2
        lost = (hop < 0) & ~final
        if lost.any():
            hop[lost] = self._corner_fallback(frac[lost], rows[lost])
            lost = (hop < 0) & ~final
        k1, k2 = np.divmod(np.maximum(hop, 0), self._n2)
        aim = np.empty_like(p)
        aim[:, 0] = self._lower[0] + k1 * self._spacing[0]
        aim[:, 1] = self._lower[1] + k2 * self._spacing[1]
        aim[final] = self.targets[final]
        mid = 0.5 * (p + aim)
        sol = solve_segments_unchecked(aim - p, self.problem.wind(mid), self.problem.control,
                             self.problem.cost, mid)
        status = final.astype(np.int8)  # EN_ROUTE = 0, FINAL_APPROACH = 1
        status[~np.isfinite(sol.cost)] = _NO_CONTROL
        u = sol.control
        on_target = final & np.all(gap == 0.0, axis=1)
        if on_target.any():  # no leg to fly: hold there (u = -w) where the control can
            hold = -np.asarray(self.problem.wind(p[on_target]), dtype=float)
            can = np.asarray(self.problem.control.contains(hold), dtype=bool)
            u[on_target] = np.where(can[:, None], hold, np.nan)
            status[on_target] = np.where(can, int(GuidanceStatus.FINAL_APPROACH), _NO_CONTROL)
        status[lost] = _UNREACHABLE
        status[outside] = _OUTSIDE
        u[status >= _UNREACHABLE] = np.nan
        waypoint = np.where(final, -1, hop).astype(np.intp)
        return GuidanceCommand(u, aim, waypoint, node, status)

    def _blocked_switch(self, p, frac, waypoints, hop, keep, reach2):
        """UAVs that must hold their waypoint because the next leg would cut a barrier.

        A UAV switches waypoints when it enters the waypoint's cell, up to ``s/2`` before
        reaching it. Around a barrier's corner that shortcut can cut through the barrier;
        the waypoint is then held until the UAV is within ``switch_radius`` of it.
        """
        switching = (waypoints >= 0) & ~keep & (hop >= 0) & (hop != waypoints)
        switching &= reach2 > self._switch2
        out = np.zeros(len(p), dtype=bool)
        if switching.any():
            i = np.flatnonzero(switching)
            k1, k2 = np.divmod(hop[i], self._n2)
            nxt = self._lower + np.stack([k1, k2], axis=1) * self._spacing
            out[i] = any_segment_hits(self.problem.barriers, p[i], nxt)
        return out

    def _corner_fallback(self, frac: NDArray[np.float64], rows: NDArray[np.intp]):
        """Nearest corner of each UAV's grid cell that has a path to its target, or -1."""
        base = np.clip(np.floor(frac), 0, self._top - 1).astype(np.intp)  # (L, 2)
        corners = base[:, None, :] + _CORNERS[None, :, :]  # (L, 4, 2)
        nodes = corners[..., 0] * self._n2 + corners[..., 1]
        reachable = self.roadmap.next_hop[rows[:, None], nodes] >= 0
        dist = np.linalg.norm((corners - frac[:, None, :]) * self._spacing, axis=-1)
        dist[~reachable] = np.inf
        best = np.argmin(dist, axis=1)
        chosen = nodes[np.arange(len(nodes)), best]
        return np.where(np.isfinite(dist.min(axis=1)), chosen, -1)


def guidance_velocity(
    problem: Problem,
    roadmap: Roadmap,
    positions: ArrayLike,
    targets: ArrayLike,
    mode: GuidanceMode = "nearest",
) -> GuidanceCommand:
    """Stateless one-shot eq. 11: ``u*`` for positions (M, 2) bound for targets (M, 2)."""
    return FleetGuidance(problem, roadmap, targets, mode=mode)(positions)

"""The planning problem: what the off-line part needs (:class:`Problem`) and the fleet.

A :class:`Problem` fixes everything that determines the graph and its edge weights: the
grid (eq. 5), the adjacent radius ``r``, the wind field (eq. 2), the control set, the
running cost and the barriers. A :class:`Fleet` adds the on-line data: UAV start
positions, target positions and the assignment rule. A scenario file holds both (see
:mod:`windgraph.io.scenario`).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..options import ASSIGNMENT_METHODS, AssignmentMethod
from ..validation import positive_number
from .barriers import Barrier, any_contains
from .controls import ControlSet
from .costs import RunningCost
from .grid import Grid
from .wind import WindField

__all__ = ["ASSIGNMENT_METHODS", "GRAPH_FORMAT", "AssignmentMethod", "Fleet", "Problem"]

#: Version of the graph definition; bump it when edge weights change meaning, so that
#: roadmaps saved by an older windgraph are not reused.
GRAPH_FORMAT = 1


@dataclass(frozen=True, eq=False)
class Problem:
    """The off-line problem (paper Section 3.1-3.2).

    Everything that determines the graph and its edge weights; :attr:`fingerprint`
    identifies it, and a saved roadmap is reused only for the problem it was built for.

    Attributes
    ----------
    grid : Grid
    radius : float
        Adjacent radius ``r`` (length units): nodes closer than ``r`` are joined.
    wind : WindField
    control : ControlSet
    cost : TimeCost, FuelCost or CustomCost
    barriers : tuple of barriers (open sets)
    """

    grid: Grid
    radius: float
    wind: WindField
    control: ControlSet
    cost: RunningCost
    barriers: tuple[Barrier, ...] = ()

    def __post_init__(self) -> None:
        positive_number(self.radius, "radius")
        if len(self.grid.stencil(self.radius)) == 0:
            raise WindgraphError(
                f"radius {self.radius:g} is smaller than the grid spacing "
                f"{self.grid.spacing.min():g}: no two nodes are adjacent, the graph has no edges"
            )

    def to_dict(self) -> dict:
        """A JSON-able description (used to fingerprint saved roadmaps)."""
        return {
            "format": GRAPH_FORMAT,
            "grid": self.grid.to_dict(),
            "radius": float(self.radius),
            "wind": self.wind.to_dict(),
            "control": self.control.to_dict(),
            "cost": self.cost.to_dict(),
            "barriers": [b.to_dict() for b in self.barriers],
        }

    @property
    def fingerprint(self) -> str:
        """SHA-256 of :meth:`to_dict`; empty for problems with user callables."""
        d = self.to_dict()
        if d["wind"]["kind"] == "callable" or d["cost"]["kind"] == "custom":
            return ""
        blob = json.dumps(d, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()

    def blocked(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether positions (..., 2) are strictly inside a barrier."""
        return any_contains(self.barriers, positions)


@dataclass(frozen=True, eq=False)
class Fleet:
    """UAVs and their candidate targets.

    Attributes
    ----------
    starts : ndarray, shape (M, 2)
        Initial positions ``I_i`` (length units).
    targets : ndarray, shape (T, 2)
        Target positions, ``T >= M``.
    assignment : {"permutations", "hungarian", "bottleneck"}
    """

    starts: NDArray[np.float64]
    targets: NDArray[np.float64]
    assignment: AssignmentMethod = "permutations"
    arrival_tolerance: float | None = field(default=None)

    @property
    def n_uavs(self) -> int:
        return len(self.starts)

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
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import OutsideDomainError, WindgraphError
from ..options import ASSIGNMENT_METHODS, AssignmentMethod
from ..resources import MAX_MAGNITUDE
from ..validation import as_point_list, point_text
from .barriers import Barrier, any_contains
from .controls import ControlSet
from .costs import RunningCost
from .grid import Grid
from .wind import WindField, check_wind_finite

__all__ = ["ASSIGNMENT_METHODS", "GRAPH_FORMAT", "AssignmentMethod", "Fleet", "Problem"]

def _require_type(value, cls, name: str) -> None:
    if not isinstance(value, cls):
        raise WindgraphError(f"{name} must be a {cls.__name__}, got {type(value).__name__}")


#: Version of the graph definition; bump it when edge weights change meaning, so that
#: roadmaps saved by an older windgraph are not reused.
GRAPH_FORMAT = 2  # 2: eq. 10 exact at its boundaries (signed zeros, wind at the bound)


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
        _require_type(self.grid, Grid, "grid")
        for name, proto in (("wind", "__call__"), ("control", "rate_interval"),
                            ("cost", "__call__")):
            if not hasattr(getattr(self, name), proto):
                raise WindgraphError(f"{name} must be a windgraph {name} object, got "
                                     f"{type(getattr(self, name)).__name__}")
        if not isinstance(self.barriers, tuple | list):
            raise WindgraphError(f"barriers must be a tuple of barriers, got "
                                 f"{type(self.barriers).__name__}")
        object.__setattr__(self, "barriers", tuple(self.barriers))
        for i, b in enumerate(self.barriers):
            if not hasattr(b, "segment_hits"):
                raise WindgraphError(f"barriers[{i}] must be a barrier, got {type(b).__name__}")
        if (isinstance(self.radius, bool)
                or not isinstance(self.radius, int | float | np.integer | np.floating)):
            raise WindgraphError(f"radius must be a number, got {type(self.radius).__name__}")
        try:  # a Python int beyond float64 (10**400) or int64 (2**70: np.isfinite fails)
            radius = float(self.radius)
        except OverflowError:
            radius = math.inf
        if not math.isfinite(radius) or not radius > 0:
            raise WindgraphError(f"radius must be a finite number > 0, got {self.radius!r}")
        if radius > MAX_MAGNITUDE:
            raise WindgraphError(f"radius must be at most {MAX_MAGNITUDE:g}, got {self.radius!r}")
        why = self.grid.radius_error(radius)
        if why is not None:
            raise WindgraphError(f"radius {why}")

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

    def require_finite_wind(self) -> None:
        """Check once that the wind is finite over the domain (see :func:`check_wind_finite`).

        The result is remembered: the first call evaluates the wind on the half-spacing
        lattice of the grid, later calls return at once.
        """
        if not self.__dict__.get("_wind_checked", False):
            check_wind_finite(self.wind, self.grid)
            object.__setattr__(self, "_wind_checked", True)

    def blocked(self, positions: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether positions (..., 2) are strictly inside a barrier."""
        return any_contains(self.barriers, positions)

    def check_free(self, point: NDArray[np.float64], name: str) -> None:
        """Raise unless ``point`` (2,), an end called ``name``, is in the domain
        (:class:`OutsideDomainError`) and outside every barrier."""
        if not self.grid.contains(point):
            raise OutsideDomainError(f"{name} {point_text(point)} is outside the domain "
                                     f"{self.grid.bounds.tolist()}")
        if self.blocked(point):
            raise WindgraphError(f"{name} {point_text(point)} is inside a barrier")


@dataclass(frozen=True, eq=False)
class Fleet:
    """UAVs and their candidate targets.

    Attributes
    ----------
    starts : ndarray, shape (M, 2)
        Initial positions ``I_i`` (length units).
    targets : ndarray, shape (T, 2)
        Target positions, ``T >= M``.
    assignment : {"permutations", "hungarian", "bottleneck", "fixed"}
        ``"fixed"``: UAV ``i`` goes to target ``i``.
    separation : float or None
        Least distance between any two UAVs at any time (length units); ``None``: no
        separation constraint (each UAV planned as if alone).
    """

    starts: NDArray[np.float64]
    targets: NDArray[np.float64]
    assignment: AssignmentMethod = "permutations"
    arrival_tolerance: float | None = field(default=None)
    separation: float | None = None

    def __post_init__(self) -> None:
        # array_likes (lists from Python) as float arrays, so that the planner and the
        # compiled flight get what they index; a wrong shape is an error naming the field
        for name in ("starts", "targets"):
            object.__setattr__(self, name, as_point_list(getattr(self, name), f"fleet {name}"))

    @property
    def n_uavs(self) -> int:
        return len(self.starts)

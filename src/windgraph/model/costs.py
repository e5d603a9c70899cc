"""Running costs ``L(p, u)`` of the objective (paper eq. 4).

* :class:`TimeCost`: ``L = 1``, the time-optimal problem (eq. 13);
* :class:`FuelCost`: ``L = ||u||_2``, the fuel-optimal problem (eq. 14);
* :class:`CustomCost`: any vectorised ``L(p, u)`` given through the Python API; its
  edge costs are found numerically (see :mod:`windgraph.model.edge_costs`).

``kernel_params()`` gives a cost's compiled form (:mod:`windgraph._compiled.pack`) or
``None``; ``closed_form`` says whether eq. 10 has a closed form for it (the same costs).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from .._compiled.pack import CostCode, KernelParams


class _ClosedFormCost:
    """What the closed-form costs share: eq. 10 in closed form, compiled by its ``code``."""

    closed_form = True
    code: ClassVar[CostCode]
    kind: str

    def to_dict(self) -> dict:
        return {"kind": self.kind}

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(self.code)


@dataclass(frozen=True)
class TimeCost(_ClosedFormCost):
    """``L(p, u) = 1``: the cost of a flight is its duration."""

    kind: Literal["time"] = "time"
    code: ClassVar[CostCode] = CostCode.TIME

    def __call__(self, p: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.ones(np.shape(u)[:-1])


@dataclass(frozen=True)
class FuelCost(_ClosedFormCost):
    """``L(p, u) = ||u||_2``: the cost of a flight is the integral of the airspeed."""

    kind: Literal["fuel"] = "fuel"
    code: ClassVar[CostCode] = CostCode.FUEL

    def __call__(self, p: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        u = np.asarray(u, dtype=float)
        return np.hypot(u[..., 0], u[..., 1])


@dataclass(frozen=True)
class CustomCost:
    """A user running cost ``L(p, u)``, vectorised: ``p, u`` of shape (E, 2) -> (E,).

    ``L`` must be non-negative. Its eq. 10 minimum over the admissible durations is found
    numerically per edge (bounded Brent search, which assumes the cost of an edge is
    unimodal in the rate ``1/dt``), so it is much slower than the closed forms.
    """

    function: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
    name: str = "custom"
    kind: Literal["custom"] = "custom"

    def __call__(self, p: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(self.function(p, u), dtype=float)

    def to_dict(self) -> dict:
        return {"kind": "custom", "name": self.name}

    closed_form = False

    def kernel_params(self) -> None:
        return None  # found numerically, in numpy


RunningCost = TimeCost | FuelCost | CustomCost

"""The one packer of a problem into the compiled kernels' arguments, and their codes.

The compiled kernels (:mod:`windgraph._compiled.kernels`, :mod:`windgraph._compiled.flight`)
take plain numbers and arrays. This module is the only place that turns the model's
objects into them, and it never asks what type an object is: every wind, control set,
running cost and barrier answers ``kernel_params()``, a :class:`KernelParams` (its kind
code and its parameters as one flat float64 array) or ``None`` when it has no compiled
form (an expression or callable wind, a custom cost, a polygon barrier). The kernels
select the evaluation branch by the code.

Codes and layouts (each defined once, here):

* :class:`WindCode`: ``UNIFORM`` params ``(w1, w2)``; ``ROTATION`` params
  ``(omega, -omega)``; ``GRID`` (bilinear, :class:`~windgraph.model.gridded.GridWind`)
  params ``(n1, n2, uniform1, uniform2, x1 axis (n1), x2 axis (n2), (u, v) of each node,
  row-major)`` (``uniform_k`` 1 for an evenly spaced axis, else 0; the two components of
  a node side by side, one cache line for both): a
  header of its sizes followed by the data in the same flat array, so the kernels keep
  one signature ``wind_at(kind, params, x1, x2)``. ``LATTICE``: a wind tabulated at the
  mesh's half-spacing lattice (``WindField.on_lattice``), for the implicit graph's
  edge midpoints only, params ``(l1, l2, lower1, lower2, half1, half2, (u, v) of each
  lattice point)``: the value at the nearest lattice point, one lookup.
* :class:`ControlCode`: params always ``(umax1, umax2, speed)``; ``BOX`` sets the first
  two (speed 0), ``DISK`` the last (umax 0).
* :class:`CostCode`: ``TIME``, ``FUEL`` (no params).
* :class:`BarrierCode`: ``HALFPLANES`` params ``(a (K, 2) row by row, b (K,))``;
  ``CIRCLE`` params ``(c1, c2, radius)``.
* :class:`EndCode`: how a flight ended (:class:`windgraph.online.stops.StopReason`).

Adding a compiled wind kind: give the class a ``kernel_params()`` with a new
:class:`WindCode` member and add its branch to ``kernels.wind_at``; nothing here changes.
This module imports neither numba nor the model (it works on protocols), so the numpy
paths may use it freely.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..online.stops import StopReason

if TYPE_CHECKING:  # pragma: no cover
    from ..model.problem import Problem


class WindCode(IntEnum):
    """Wind kinds the kernels evaluate (``kernels.wind_at``)."""

    UNIFORM = 0
    ROTATION = 1
    GRID = 2
    LATTICE = 3


#: Control sets the kernels' scalar eq. 10 handles (``kernels.segment_duration``).
ControlCode = IntEnum("ControlCode", {"BOX": 0, "DISK": 1})
#: Running costs with a closed-form eq. 10 (``kernels.segment_duration``).
CostCode = IntEnum("CostCode", {"TIME": 0, "FUEL": 1})
#: Barriers the compiled flight tests exactly (``flight._segment_blocked``).
BarrierCode = IntEnum("BarrierCode", {"HALFPLANES": 0, "CIRCLE": 1})


#: How a flight ended: the one enum of stop reasons, shared by both bindings of the loop.
EndCode = StopReason


@dataclass(frozen=True, eq=False)
class KernelParams:
    """What a model object hands the kernels: its kind ``code`` and flat float64 ``params``."""

    code: int
    params: NDArray[np.float64]

    @classmethod
    def of(cls, code: int, params: ArrayLike = ()) -> KernelParams:
        """``params`` as a contiguous float64 array (a copy)."""
        return cls(int(code), np.array(params, dtype=np.float64).reshape(-1))


class Compilable(Protocol):
    """A model object that may have a compiled form."""

    def kernel_params(self) -> KernelParams | None:
        """Its kind code and parameters, or ``None`` if the kernels cannot evaluate it."""
        ...


class KernelModel(NamedTuple):
    """Wind, control set and running cost as the kernels take them.

    Attributes
    ----------
    wind_kind : int
        A :class:`WindCode`.
    wind_params : ndarray of float64, shape (P,)
    control : int
        A :class:`ControlCode`.
    umax0, umax1, speed : float
        The control set's parameters (see the module docstring).
    cost : int
        A :class:`CostCode`.
    """

    wind_kind: int
    wind_params: NDArray[np.float64]
    control: int
    umax0: float
    umax1: float
    speed: float
    cost: int


class KernelBarriers(NamedTuple):
    """Barriers as the compiled flight takes them.

    Attributes
    ----------
    hp_a : ndarray, shape (H, K, 2)
        Normals of each half-plane set, zero-padded to the largest ``K``.
    hp_b : ndarray, shape (H, K)
        Offsets, zero-padded.
    hp_n : ndarray of int64, shape (H,)
        Half-planes of each set.
    circles : ndarray, shape (C, 3)
        Centre and radius of each circle.
    """

    hp_a: NDArray[np.float64]
    hp_b: NDArray[np.float64]
    hp_n: NDArray[np.int64]
    circles: NDArray[np.float64]


class FlightProblem(NamedTuple):
    """What the compiled flight takes of a problem (``phys`` of ``flight.fly``)."""

    model: KernelModel
    barriers: KernelBarriers


def unsupported(problem: Problem, engine: str = "the compiled kernels") -> str | None:
    """Why ``engine`` cannot evaluate ``problem``'s wind, control or cost; ``None`` if it can.

    Barriers are not asked: the implicit graph tests them in numpy; the compiled flight
    asks :func:`pack_barriers`.
    """
    for what, obj, codes in (("winds", problem.wind, WindCode),
                             ("controls", problem.control, ControlCode),
                             ("costs", problem.cost, CostCode)):
        if obj.kernel_params() is None:
            names = sorted(code.name.lower() for code in codes)
            kinds = " and ".join([", ".join(names[:-1]), names[-1]] if len(names) > 1 else names)
            return f"{engine} supports {kinds} {what}, not {type(obj).__name__}"
    return None


def pack_model(problem: Problem) -> KernelModel | None:
    """``problem``'s wind, control set and cost for the kernels; ``None`` if one has no form."""
    wind = problem.wind.kernel_params()
    control = problem.control.kernel_params()
    cost = problem.cost.kernel_params()
    if wind is None or control is None or cost is None:
        return None
    umax0, umax1, speed = (float(v) for v in control.params)
    return KernelModel(wind_kind=wind.code, wind_params=wind.params, control=control.code,
                       umax0=umax0, umax1=umax1, speed=speed, cost=cost.code)


def pack_barriers(barriers: tuple[Compilable, ...]) -> KernelBarriers | None:
    """The barriers for the compiled flight; ``None`` if one of them has no compiled form."""
    packed = [b.kernel_params() for b in barriers]
    if any(p is None for p in packed):
        return None
    halfplanes = [p.params for p in packed if p is not None and p.code == BarrierCode.HALFPLANES]
    circles = [p.params for p in packed if p is not None and p.code == BarrierCode.CIRCLE]
    sizes = [len(params) // 3 for params in halfplanes]
    kmax = max(sizes, default=1)
    hp_a = np.zeros((len(halfplanes), kmax, 2))
    hp_b = np.zeros((len(halfplanes), kmax))
    for j, (params, k) in enumerate(zip(halfplanes, sizes, strict=True)):
        hp_a[j, :k] = params[: 2 * k].reshape(k, 2)
        hp_b[j, :k] = params[2 * k:]
    return KernelBarriers(hp_a=hp_a, hp_b=hp_b, hp_n=np.array(sizes, dtype=np.int64),
                          circles=np.array(circles, dtype=float).reshape(-1, 3))


def pack_flight(problem: Problem) -> FlightProblem | None:
    """The problem for the compiled flight; ``None`` if a part has no compiled form."""
    model = pack_model(problem)
    barriers = pack_barriers(problem.barriers)
    if model is None or barriers is None:
        return None
    return FlightProblem(model, barriers)


__all__ = ["BarrierCode", "Compilable", "ControlCode", "CostCode", "EndCode", "FlightProblem",
           "KernelBarriers", "KernelModel", "KernelParams", "WindCode", "pack_barriers",
           "pack_flight", "pack_model", "unsupported"]

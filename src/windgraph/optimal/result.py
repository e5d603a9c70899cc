"""What :mod:`windgraph.optimal` returns: :class:`OptimalPath` and how it was found, as data.

An :class:`OptimalPath` carries a :class:`Method`: the kind of method
(:class:`MethodKind`), which closed form (:class:`ClosedForm`), the via point and its
barrier, the transcription's size and seed (:class:`Seed`), the homotopy class
(:class:`Passing`), and whether a closed form is returned as a lower bound. Code branches
on these fields; :attr:`OptimalPath.method` renders them as prose for people.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

Objective = Literal["time", "fuel"]


class MethodKind(Enum):
    """Which family of methods produced an :class:`OptimalPath`."""

    #: A closed form (:class:`ClosedForm` says which).
    CLOSED_FORM = "closed form"
    #: Two closed-form legs meeting at a point of a barrier's boundary.
    VIA_POINT = "closed form via a point"
    #: A radial-thrust flight whose radius profile goes round the barriers (fuel DP).
    RADIAL_PROFILE = "radial thrust, radius profile by dynamic programming"
    #: Direct transcription with piecewise-constant controls, flown exactly.
    EXACT_FLOW = "direct transcription, exact flow"
    #: Trapezoidal direct collocation.
    COLLOCATION = "direct collocation"
    #: No method found a path that stays clear (and there is no closed form).
    NOT_FOUND = "numerical transcription found no path that stays clear"


class ClosedForm(Enum):
    """The closed forms, by what they say (the text is the rendered prose)."""

    START_IS_TARGET = "start is the target"
    BOX_GAUGE = "box gauge distance (no wind)"
    NO_GAP_ROOT = "no root of the gap"
    ROTATING_BOX = "rotating-frame support function (box, bang-bang)"
    ROTATING_DISK = "rotating-frame support function (disk)"
    STRAIGHT_NO_WIND = "straight line (no wind)"
    RADIAL_THRUST = "radial thrust"
    STRAIGHT_INFEASIBLE = "straight line infeasible (wind too strong)"
    STRAIGHT_UNIFORM = "straight line (eq. 10, uniform wind)"


class Seed(Enum):
    """Where a numerical transcription's initial guess came from."""

    VIA_PATH = "via path"
    RADIAL_PROFILE = "radial profile"
    CLOSED_FORM_PATH = "closed-form path"
    STRAIGHT_LINE = "straight line"
    AVERAGE = "average of the two"
    INITIAL_GUESS = "initial guess"


class Side(Enum):
    """Side of a barrier a path passes, seen along the flight."""

    LEFT = "left"
    RIGHT = "right"


@dataclass(frozen=True)
class Passing:
    """A path passes barrier number ``barrier`` on its ``side``."""

    barrier: int
    side: Side


@dataclass(frozen=True)
class Method:
    """How an :class:`OptimalPath` was found; :meth:`describe` renders it.

    Attributes
    ----------
    kind : MethodKind
    closed_form : ClosedForm, optional
        ``CLOSED_FORM``: which one; ``VIA_POINT``: that of the legs.
    window : (float, float), optional
        ``RADIAL_THRUST``: the fractions of the flight over which the radius changes,
        when not the whole flight.
    via_point : (float, float), optional
        ``VIA_POINT``: where the legs meet (length units).
    via_barrier : int, optional
        ``VIA_POINT``: index of the barrier whose boundary holds the via point.
    size : int, optional
        ``EXACT_FLOW``: control intervals M; ``COLLOCATION``: nodes N;
        ``RADIAL_PROFILE``: time steps.
    radii : int, optional
        ``RADIAL_PROFILE``: radii of the programme's grid.
    margin : float, optional
        ``RADIAL_PROFILE``: clearance kept from the barriers (length units).
    angle : float, optional
        ``RADIAL_PROFILE``: angle the wind turns the UAV through (radians).
    seed : Seed, optional
        ``EXACT_FLOW`` / ``COLLOCATION`` run by :func:`~windgraph.optimal.optimal_path`.
    homotopy : tuple of Passing, optional
        With ``seed``: the side of each nearby barrier the result passes (empty: clear of
        every barrier).
    lower_bound : bool
        A closed form that crosses a barrier or leaves the domain, returned because no
        numerical path stays clear: a lower bound of the optimum, not a flight.
    """

    kind: MethodKind
    closed_form: ClosedForm | None = None
    window: tuple[float, float] | None = None
    via_point: tuple[float, float] | None = None
    via_barrier: int | None = None
    size: int | None = None
    radii: int | None = None
    margin: float | None = None
    angle: float | None = None
    seed: Seed | None = None
    homotopy: tuple[Passing, ...] | None = None
    lower_bound: bool = False

    def describe(self) -> str:
        """The method in words (what reports and logs print)."""
        kind = self.kind
        if kind is MethodKind.CLOSED_FORM:
            text = f"closed form: {self._closed_form_text()}"
            if self.lower_bound:
                text += (" (crosses a barrier or leaves the domain; no numerical path stays "
                         "clear: a lower bound)")
            return text
        if kind is MethodKind.VIA_POINT:
            x, y = self.via_point or (float("nan"), float("nan"))
            return (f"closed form via the point ({x:.6g}, {y:.6g}) of barrier "
                    f"{self.via_barrier}: two legs ({self._closed_form_text()})")
        if kind is MethodKind.RADIAL_PROFILE:
            return (f"{kind.value} round the barriers ({self.size} steps, {self.radii} radii, "
                    f"{self.margin:.3g} clear, turning {self.angle:.4g} rad)")
        if kind is MethodKind.NOT_FOUND:
            return kind.value
        scheme = (f"M={self.size} piecewise-constant controls" if kind is MethodKind.EXACT_FLOW
                  else f"N={self.size} trapezoidal")
        tail = ""
        if self.seed is not None:
            tail = f"; seed: {self.seed.value}; homotopy: {_homotopy_text(self.homotopy or ())}"
        return f"{kind.value} ({scheme}, SLSQP{tail})"

    def _closed_form_text(self) -> str:
        text = self.closed_form.value if self.closed_form is not None else ""
        if self.window is not None:
            a, b = self.window
            text += f", radius changing over [{a:.3g}, {b:.3g}] of t_f"
        return text


def _homotopy_text(passing: tuple[Passing, ...]) -> str:
    words = [f"{p.side.value} of barrier {p.barrier}" for p in passing]
    return ", ".join(words) or "clear of every barrier"


def closed_form(form: ClosedForm, window: tuple[float, float] | None = None) -> Method:
    """The :class:`Method` of a closed form."""
    return Method(MethodKind.CLOSED_FORM, closed_form=form, window=window)


@dataclass(frozen=True, eq=False)
class OptimalPath:
    """An optimal (or best found) path from a start to a target.

    Attributes
    ----------
    cost : float
        Optimal value of the objective: time units for time, length units for fuel;
        ``inf`` where the target is unreachable.
    times : ndarray, shape (K,)
        Time stamps, from 0 to the final time (time units).
    positions : ndarray, shape (K, 2)
        Trajectory ``p(t)`` (length units).
    controls : ndarray, shape (K, 2)
        Air-relative velocity ``u(t)`` (length per time unit); on a sample the value on
        the interval that starts there (for a control that turns continuously, its value
        at that time), the last row repeating the one before.
    found_by : Method
        Which method produced it, as data (:attr:`method` renders it).
    feasible : bool
        Whether the path respects the barriers and the domain within
        :data:`~windgraph.optimal.checks.FEASIBILITY_RTOL` (closed forms without a
        problem: ``True``). A path that is not feasible is the best available lower
        bound, not an admissible flight.
    """

    cost: float
    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    controls: NDArray[np.float64]
    found_by: Method
    feasible: bool = True

    @property
    def method(self) -> str:
        """Which method produced it, in words: ``"closed form: ..."``, ``"closed form via
        the point ..."``, ``"radial thrust, radius profile by dynamic programming ..."``,
        ``"direct transcription ..."`` or ``"direct collocation ..."``."""
        return self.found_by.describe()

    @property
    def final_time(self) -> float:
        """Duration of the flight (time units); ``inf`` if unreachable."""
        return float(self.times[-1]) if np.isfinite(self.cost) else float("inf")

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw the path on ``ax`` (a new figure's axes if ``None``); return the line."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots()
        kwargs.setdefault("color", "tab:blue")
        (line,) = ax.plot(self.positions[:, 0], self.positions[:, 1], **kwargs)
        return line


def _straight(start, target, duration: float, samples: int, found_by: Method,
              cost: float | None = None) -> OptimalPath:
    times = np.linspace(0.0, duration, samples)
    frac = times / duration if duration > 0 else np.zeros(samples)
    positions = start + frac[:, None] * (target - start)
    u = (target - start) / duration if duration > 0 else np.zeros(2)
    controls = np.broadcast_to(u, (samples, 2)).copy()
    return OptimalPath(float(duration if cost is None else cost), times, positions, controls,
                       found_by)


def _unreachable(start, found_by: Method) -> OptimalPath:
    return OptimalPath(float("inf"), np.zeros(1), start[None, :].copy(), np.full((1, 2), np.nan),
                       found_by, feasible=False)


def _at_start(start) -> OptimalPath:
    """The path of a start that is its target: cost 0, one sample."""
    return OptimalPath(0.0, np.zeros(1), start[None, :].copy(), np.zeros((1, 2)),
                       closed_form(ClosedForm.START_IS_TARGET))

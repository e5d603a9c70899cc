"""Options and results of the refinement (see :mod:`windgraph.refine`)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError

if TYPE_CHECKING:  # the flight helper's module; imported lazily by RefinedPath.reference
    from ..online.reference import Reference

RefineMethod = Literal["auto", "chain", "casadi"]
REFINE_METHODS: tuple[str, ...] = ("auto", "chain", "casadi")


class RefineStatus(enum.Enum):
    """What a :class:`RefinedPath` holds."""

    #: The optimised trajectory (cheaper than the graph path, clear of barriers).
    REFINED = "refined"
    #: The seed polyline kept (the graph path; for a pair the roadmap cannot join, the
    #: visibility graph's path: :attr:`RefinedPath.seed`); :attr:`RefinedPath.reason`
    #: says why.
    FALLBACK = "fallback"
    #: No path for the pair (``cost = inf``): the roadmap has none, and neither has the
    #: visibility graph or its refinement failed.
    UNREACHABLE = "unreachable"


class RefineReason(enum.Enum):
    """Why a refinement fell back to the graph path."""

    #: The NLP solver stopped at its iteration limit (``RefineOptions.max_iterations``).
    ITERATION_LIMIT = "iteration_limit"
    #: The NLP solver reported a failure other than the iteration limit.
    SOLVER_FAILED = "solver_failed"
    #: The optimised path enters a barrier or leaves the domain on the dense check.
    CONSTRAINT_VIOLATION = "constraint_violation"
    #: The optimised path costs more than the graph path (eq. 10 chain of the seed), as
    #: it is and with its legs cut as the optimised chain's are (the two compared at one
    #: resolution: a long leg priced by its midpoint wind can look cheaper than it flies).
    NOT_BETTER = "not_better"
    #: The problem is outside what the method handles (a custom cost or control set);
    #: the message in ``RefinedPath.method`` says which.
    UNSUPPORTED = "unsupported"
    #: The seed itself (the graph path with the exact start and target) crosses a barrier
    #: or has a leg no admissible control can fly.
    SEED_INFEASIBLE = "seed_infeasible"
    #: The optimised path's estimate is not what flying it costs: a leg's own flight (its
    #: eq. 10 control held for its duration, in the real wind) misses the leg's end by
    #: more than ``windgraph.refine.solver.FLIGHT_MISS_RTOL`` of its length. Eq. 10
    #: prices a leg by the wind at its midpoint, and in a strongly varying wind (near a
    #: saddle of a formula wind) the NLP can find long drifts that the wind along them
    #: does not fly. Such a chain is first optimised again with every leg's turn by the
    #: wind's gradient bounded (``solver.LEG_TURN_CAP``); this is the reason when that
    #: chain misses too.
    MISPRICED = "mispriced"
    #: (``RefinedPath.stopped`` only) :func:`~windgraph.refine.refine_pairs` stopped the
    #: levels at the first whose cost keeps the pair out of every assignment near the
    #: best: the path is that level's chain, neither flown nor compared with the graph
    #: path, and the refinement goes on from it should such an assignment use the pair.
    RULED_OUT = "ruled_out"


class SeedKind(enum.Enum):
    """Where the refined path's starting chain came from."""

    #: The roadmap's node path (start's node to target's node) plus the exact ends.
    GRAPH = "graph"
    #: A free drift with the wind from the start, one straight leg, and a drift into the
    #: target (the best of a family of such paths; fuel).
    DRIFT = "drift"
    #: The least-cost polyline bending only at barrier corners (the visibility graph).
    VISIBILITY = "visibility"


#: Most legs of a chain (``initial_segments``, ``max_segments``): an NLP of about
#: 7 x 4096 unknowns, some seconds to build and to solve.
MAX_SEGMENTS_LIMIT = 4096
#: Most iterations of one NLP solve.
MAX_ITERATIONS_LIMIT = 100_000
#: Most points on a drift streamline: the drift family has ``drift_samples ** 2``
#: members, costed at once (1024: a million).
MAX_DRIFT_SAMPLES = 1024


@dataclass(frozen=True)
class RefineOptions:
    """Settings of :func:`~windgraph.refine.refine_path`.

    Attributes
    ----------
    method : {"auto", "chain", "casadi"}
        The solver of the chain's NLP (the same transcription either way: waypoints and
        leg durations, eq. 10's constraints explicit; see :mod:`windgraph.refine.nlp`).
        ``"chain"``: scipy's SLSQP (dense quasi-Newton; no extra dependency).
        ``"casadi"``: IPOPT through CasADi (sparse, exact second derivatives; the
        ``refine`` extra), about 5-10x faster; a level IPOPT fails is redone by SLSQP.
        A wind CasADi cannot express (gridded data, a Python callable) is expanded to
        second order about the chain for fuel; for time, SLSQP solves it and the
        expanded NLPs redo a first level SLSQP fails
        (:func:`~windgraph.refine.solver.level_solvers`).
        ``"auto"`` (default): ``"casadi"`` when CasADi is installed, else ``"chain"``.
    initial_segments : int
        Legs of the first (coarsest) chain, from 2 to :data:`MAX_SEGMENTS_LIMIT`.
    max_segments : int
        Most legs of the finest chain; each level doubles the legs. From
        ``initial_segments`` to :data:`MAX_SEGMENTS_LIMIT`. A chain whose legs do not
        resolve the wind may go further, up to ``resolve_segments``.
    resolve_segments : int or None
        Most legs of a chain whose legs do not resolve the wind: where the doubling to
        ``max_segments`` legs (or more) still changed the cost by more than
        :data:`~windgraph.refine.solver.RESOLVE_RTOL`, the levels go on doubling while
        they gain ``rtol``, up to this many legs, with IPOPT (``method`` ``"casadi"``,
        or ``"auto"`` with CasADi installed; SLSQP's dense steps grow as the legs cubed,
        and ``"chain"`` stops at ``max_segments``; eq. 10 prices a leg by its midpoint
        wind, and a chain whose legs are long against the wind's own length places its
        midpoints where the wind helps most: in a tailwind oscillating along the route,
        a third below the true cost at 16 legs, 4 % at 64, 0.06 % at 512). ``None``
        (default): 8 times ``max_segments``, at most :data:`MAX_SEGMENTS_LIMIT`;
        ``max_segments`` turns it off. From ``max_segments`` to
        :data:`MAX_SEGMENTS_LIMIT`.
    rtol : float
        Stop refining when one doubling of the legs lowers the cost by less than this
        fraction (the chain's error is ``O(h^2)``, so the next doubling would gain about a
        third as much). In ``(0, 1)``.
    max_iterations : int
        Iteration limit of each NLP solve, from 0 to :data:`MAX_ITERATIONS_LIMIT`. A solve
        that hits it makes the refinement fall back (:attr:`RefineReason.ITERATION_LIMIT`).
    drift_seeds : bool or None
        Also start from drift-with-the-wind paths (:attr:`SeedKind.DRIFT`); ``None``
        (default) does so for fuel costs, where the graph's lattice prices a drift badly.
    drift_samples : int
        Points on each drift streamline (the drift family has ``drift_samples ** 2``
        members), from 2 to :data:`MAX_DRIFT_SAMPLES`.
    """

    method: RefineMethod = "auto"
    initial_segments: int = 16
    max_segments: int = 64
    resolve_segments: int | None = None
    rtol: float = 2e-4
    max_iterations: int = 500
    drift_seeds: bool | None = None
    drift_samples: int = 64

    def __post_init__(self) -> None:
        def bad(name: str, why: str, value: Any) -> WindgraphError:
            return WindgraphError(f"refine option {name}: {why}, got {value!r}")

        if self.method not in REFINE_METHODS:
            raise bad("method", f"must be one of {', '.join(REFINE_METHODS)}", self.method)
        for name, low, high in (("initial_segments", 2, MAX_SEGMENTS_LIMIT),
                                ("max_segments", 2, MAX_SEGMENTS_LIMIT),
                                ("max_iterations", 0, MAX_ITERATIONS_LIMIT),
                                ("drift_samples", 2, MAX_DRIFT_SAMPLES)):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, int | np.integer)
                    or not low <= value <= high):
                raise bad(name, f"must be an integer from {low} to {high}", value)
        if self.max_segments < self.initial_segments:
            raise bad("max_segments", f"must be >= initial_segments ({self.initial_segments})",
                      self.max_segments)
        resolve = self.resolve_segments
        if resolve is not None and (
                isinstance(resolve, bool) or not isinstance(resolve, int | np.integer)
                or not self.max_segments <= resolve <= MAX_SEGMENTS_LIMIT):
            raise bad("resolve_segments", f"must be an integer from max_segments "
                      f"({self.max_segments}) to {MAX_SEGMENTS_LIMIT}, or left out (None: "
                      "8 x max_segments)", resolve)
        rtol = self.rtol
        if isinstance(rtol, bool | np.bool_) or not isinstance(
                rtol, int | float | np.integer | np.floating) or not (
                math.isfinite(rtol) and 0.0 < rtol < 1.0):
            raise bad("rtol", "must be a number in (0, 1)", rtol)
        object.__setattr__(self, "rtol", float(rtol))  # a numpy scalar, as a float
        if self.drift_seeds is not None and not isinstance(self.drift_seeds, bool):
            raise bad("drift_seeds", "must be true or false, or left out (None: for fuel "
                      "costs only)", self.drift_seeds)

    @property
    def resolve_cap(self) -> int:
        """The legs a chain that does not resolve the wind may reach (``resolve_segments``,
        its default filled in)."""
        if self.resolve_segments is not None:
            return int(self.resolve_segments)
        return max(self.max_segments, min(8 * self.max_segments, MAX_SEGMENTS_LIMIT))

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> RefineOptions:
        """Options from a mapping (e.g. a scenario's ``[refine]`` table); unknown keys are
        an error naming them."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(raw) - known)
        if unknown:
            raise WindgraphError(f"refine option {unknown[0]}: unknown; known options: "
                                 f"{', '.join(sorted(known))}")
        return cls(**raw)


@dataclass(frozen=True, eq=False)
class RefinedPath:
    """A refined trajectory for one (start, target) pair.

    Attributes
    ----------
    times : ndarray, shape (K,)
        Time units from departure; ``times[0] = 0``, ``times[-1]`` the flight's duration.
    positions : ndarray, shape (K, 2)
        Length units; ``positions[0]`` is the start and ``positions[-1]`` the target,
        exactly. The trajectory is the polyline through them.
    controls : ndarray, shape (K - 1, 2)
        Air-relative velocity on each leg (length per time unit): eq. 10's optimal
        control with the wind at the leg's midpoint.
    cost : float
        The refined estimate: eq. 10 summed over the legs (time units for time, length
        units for fuel); ``inf`` if unreachable.
    graph_cost : float
        The roadmap's estimate ``D[start_node, target_node]`` for the same pair.
    status : RefineStatus
    reason : RefineReason or None
        Why a fallback happened (``None`` when refined or unreachable).
    seed_cost : float
        Eq. 10 chain cost of the graph path with the exact ends (what a fallback costs).
        A refined path costs no more, or no more than the same path with its legs cut
        as the refined chain's are (:attr:`RefineReason.NOT_BETTER`).
    seed : SeedKind or None
        Which seed the refined path grew from (``None`` for a fallback).
    segments : int
        Legs of the finest chain optimised (0 for a fallback).
    method : str
        A human-readable account of what produced the path.
    seconds : float
        Wall time of the refinement (s).
    levels : tuple of (int, float)
        ``(legs, cost)`` after each coarse-to-fine level (empty for a fallback).
    converged : bool
        Whether the last doubling of the legs changed the cost by less than
        ``RefineOptions.rtol``. ``False`` where the refinement stopped at
        ``max_segments`` (or ``resolve_segments``) legs still gaining (a chain in a
        strongly varying wind converges slowly: its estimate is then as good as that
        level's; raise ``max_segments`` or ``resolve_segments``),
        for a chain left at its first level (``refine_pairs``' screening) and for a
        fallback or an unreachable pair.
    stopped : RefineReason or None
        Why a refined path stopped short of converging: the NLP of the next level
        (twice the legs) failed, and the path is the last level's chain split in two
        (the cheapest of the failed NLP's start and the plain splits; its ``segments``
        legs), costed by eq. 10 (a coarse chain in a strongly varying wind prices its
        long legs by their midpoint winds; the split is nearer what a flight costs).
        ``None`` otherwise.
    solvers : tuple of str
        The solver of each of ``levels`` (``"casadi"``: IPOPT, ``"slsqp"``; see
        :func:`~windgraph.refine.solver.level_solvers`), for going on from this path.
    lower_bound : float
        A certified lower bound on the pair's optimal cost: its optimum without barriers
        (they only raise it) where that has a closed form, the straight leg's cost in a
        uniform wind and, for fuel in a rotation, the change of radius with what the
        barriers add by the ways round the centre they leave
        (:func:`~windgraph.refine.bounds.route_bound`), never above :attr:`cost`; 0 where
        none is known, ``inf`` where the pair is provably unreachable. Where it is
        positive, ``cost / lower_bound - 1`` bounds how far the refined estimate is above
        the optimum.
    """

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    controls: NDArray[np.float64]
    cost: float
    graph_cost: float
    status: RefineStatus
    reason: RefineReason | None = None
    seed_cost: float = math.inf
    seed: SeedKind | None = None
    segments: int = 0
    method: str = ""
    seconds: float = 0.0
    levels: tuple[tuple[int, float], ...] = ()
    converged: bool = False
    stopped: RefineReason | None = None
    solvers: tuple[str, ...] = ()
    lower_bound: float = 0.0

    @property
    def duration(self) -> float:
        """Flight time (time units); ``inf`` if unreachable."""
        return float(self.times[-1]) if math.isfinite(self.cost) else math.inf

    @property
    def flyable(self) -> bool:
        """Whether the path can be followed as a flight reference: finite cost and clear
        (not a graph path kept although its exact ends cross a barrier)."""
        return math.isfinite(self.cost) and self.reason is not RefineReason.SEED_INFEASIBLE

    def reference(self) -> Reference:
        """The path as a flight reference: waypoints = :attr:`positions`, no holds."""
        from ..online.reference import Reference  # the flight helper's module

        return Reference(waypoints=self.positions, hold_until=None)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe record (``inf`` costs as ``None``)."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "status": self.status.value,
            "reason": None if self.reason is None else self.reason.value,
            "cost": num(self.cost),
            "graph_cost": num(self.graph_cost),
            "seed_cost": num(self.seed_cost),
            "seed": None if self.seed is None else self.seed.value,
            "segments": int(self.segments),
            "method": self.method,
            "seconds": float(self.seconds),
            "levels": [[int(n), float(c)] for n, c in self.levels],
            "converged": bool(self.converged),
            "stopped": None if self.stopped is None else self.stopped.value,
            "lower_bound": num(self.lower_bound),
            "times": self.times.tolist(),
            "positions": self.positions.tolist(),
            "controls": self.controls.tolist(),
        }


@dataclass(frozen=True, eq=False)
class RefinedPairs:
    """Refined costs of (UAV, target) pairs (:func:`~windgraph.refine.refine_pairs`).

    Attributes
    ----------
    cost_matrix : ndarray, shape (M, T)
        Refined cost of UAV ``i`` to target ``k``; ``inf`` where unreachable or not
        refined (a pair left out of ``pairs``); for a pair of :attr:`bounded`, its
        certified lower bound.
    graph_cost_matrix : ndarray, shape (M, T)
        The roadmap's ``D[start_node_i, target_node_k]``.
    paths : dict
        ``(i, k) -> RefinedPath`` for every refined pair.
    seconds : float
        Wall time of all the refinements (s).
    coarse : frozenset of (int, int)
        Pairs whose entry is the screening's coarse estimate (refined at the coarsest
        level only, because no assignment near the best uses them), or that of a
        refinement in full stopped at the first level whose cost ruled the pair out;
        every other pair is refined in full or unreachable, or bounded.
    bounded : frozenset of (int, int)
        Pairs never refined: their certified lower bounds
        (:func:`~windgraph.refine.bounds.route_bound`) keep every assignment using them
        above the best by more than the screening's margin. Their entry is that bound,
        and they have no path.
    """

    cost_matrix: NDArray[np.float64]
    graph_cost_matrix: NDArray[np.float64]
    paths: dict[tuple[int, int], RefinedPath] = field(default_factory=dict)
    seconds: float = 0.0
    coarse: frozenset[tuple[int, int]] = frozenset()
    bounded: frozenset[tuple[int, int]] = frozenset()

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe: the matrices (``inf`` as ``None``) and the paths by ``"i,k"``."""

        def mat(a: NDArray[np.float64]) -> list:
            return [[float(x) if math.isfinite(x) else None for x in row] for row in a]

        return {"cost_matrix": mat(self.cost_matrix),
                "graph_cost_matrix": mat(self.graph_cost_matrix),
                "paths": {f"{i},{k}": p.to_dict() for (i, k), p in sorted(self.paths.items())},
                "coarse_pairs": [[i, k] for i, k in sorted(self.coarse)],
                "bounded_pairs": [[i, k] for i, k in sorted(self.bounded)],
                "seconds": float(self.seconds)}

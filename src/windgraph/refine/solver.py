"""Coarse-to-fine minimisation of the elastic chain under the no-crossing rows.

Level ``l`` optimises a chain of ``n_l = n_0 2^l`` legs: IPOPT on the NLP of
:mod:`windgraph.refine.collocation`, or SLSQP (scipy) with the analytic gradient of
:func:`~windgraph.refine.chain.chain_objective` (:func:`level_solvers` says which, in
which order), on the interior vertices scaled by the domain's extent, the domain as
bounds and the linear no-crossing rows of :mod:`windgraph.refine.constraints` (re-chosen
after each solve until the cost stops falling). The next level starts from the solution
with every leg split at its midpoint. Refining stops when a doubling gains less than
``rtol`` or at ``max_segments`` legs; a chain whose doubling to ``max_segments`` legs
still changed its cost by more than :data:`RESOLVE_RTOL` (its legs do not resolve the
wind) goes on to ``resolve_segments`` legs.
"""

from __future__ import annotations

import enum
import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

try:  # small dense NLPs run ~20x slower when BLAS spreads them over busy cores
    from threadpoolctl import ThreadpoolController
except ImportError:  # pragma: no cover - optional
    ThreadpoolController = None

from ..errors import WindgraphError
from ..model.barriers import any_segment_hits
from ..model.costs import TimeCost
from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from ..validation import point_text
from .chain import INFEASIBLE_COST, WIND_FD_RTOL, chain_cost, wind_jacobian
from .constraints import ConvexPiece, outside_pieces, passing_legs, separating_normals
from .nlp import ChainNLP, DiskRows, SideRows, streamline_bow
from .types import RefineOptions, RefineReason

#: Legs farther than this fraction of the domain's extent from a barrier piece get no
#: row for it (SLSQP's work grows with the rows); a solve that then crosses the piece is
#: redone with every row.
PRUNE_RTOL = 0.1
#: Re-linearisations of the no-crossing rows per level, at most.
MAX_RELINEARISATIONS = 3
#: A re-linearisation that lowers the cost by less than this fraction ends the level.
RELINEARISE_RTOL = 1e-5
#: A row whose margin at the solution exceeds this fraction of the extent did not bind;
#: when none binds, the level needs no re-linearisation.
ACTIVE_RTOL = 1e-6
#: SLSQP statuses that mean "converged as far as the precision allows" (0: success;
#: 8: positive directional derivative in the line search, at the optimum's noise floor).
_CONVERGED = (0, 8)
#: A leg whose drift bowed this many times its sagitta would leave the domain gets rows
#: against the edge (:func:`_edges_at_risk`; the solve can lengthen the leg). A solution
#: whose drifts leave it at 1 sagitta is solved again with rows against every edge.
EDGE_RISK_FACTOR = 1.5
#: Longest leg of a level, in multiples of the chain's mean leg at the level's start.
MAX_LEG_FACTOR = 3.0
#: Clearance (fraction of the extent) the IPOPT rows keep from the barriers: IPOPT meets
#: its constraints only to a tolerance, and a leg must not dip into an open barrier.
IPOPT_CLEARANCE_RTOL = 1e-8
#: Legs passing a disk side-on closer than this fraction of the extent get the disk's
#: row (see :func:`~windgraph.refine.constraints.passing_legs`); the others keep the
#: tangent line's rows.
DISK_ROW_RTOL = 1e-2
#: IPOPT on a wind CasADi cannot express (:func:`_wind_model_solves`): at most this many
#: NLPs per solve, each with the wind expanded about the last one's chain ...
MAX_WIND_MODEL_SOLVES = 20
#: ... until a step lowers the chain's cost by less than this fraction ...
WIND_MODEL_RTOL = 1e-7
#: ... or moves no vertex farther than this fraction of the extent.
WIND_MODEL_STEP_RTOL = 1e-7
#: The first trust region's half-width, in the level's longest legs.
WIND_MODEL_RADIUS_LEGS = 1.0
#: Step of the wind's second differences (:func:`_wind_hessian`), a fraction of the extent.
WIND_HESSIAN_RTOL = 1e-2
#: SLSQP's tolerance on the (scaled, O(1)) objective.
SLSQP_FTOL = 1e-10
#: Fuel smoothing ``eps`` of :class:`ChainNLP`, as a fraction of the cost per leg.
FUEL_SMOOTHING_RTOL = 1e-2
#: Least leg duration, as a fraction of the mean duration (keeps ``T > 0``).
MIN_DURATION_RTOL = 1e-9
_ITERATION_LIMIT = 9
#: A level whose IPOPT solve fails is solved again with every leg's duration at most this
#: many times the whole chain's duration at the level's start. In a near calm the
#: midpoint rule prices a leg's drift as nearly free however long it lasts, and the
#: durations of such legs wander off along that flat direction (to 3,000 times the
#: others' on a formula wind near a stagnation point, until the iteration limit). Only a
#: failed solve gets the bound: on the paper's fuel fleet it changes the paths IPOPT
#: finds and costs more iterations.
DURATION_CAP_FACTOR = 3.0
#: :func:`respread`: a leg shorter than this fraction of the chain's mean leg is bunched.
BUNCHED_RTOL = 1e-3
#: :func:`split_along_flow` follows a leg's flight for this many times its duration.
FLOW_SPLIT_SPAN = 1.5
#: :func:`split_along_flow` follows a leg's flight only where the wind's gradient turns it
#: by at most this many radians over the leg's duration (``||J|| T``), and splits any
#: other leg at its midpoint. A chord through a rotation's centre, priced at its midpoint
#: wind (nearly calm), lasted 120,000 radians of the rotation, and integrating its
#: flight took 220 s (one paper fuel pair, refined without the screening); a chord of 3
#: rad passing near the centre, whose flight must be followed, lasts 27.
FLOW_SPLIT_MAX_TURN = 100.0
#: :func:`split_along_flow` gives up following the flights (every leg is then split at
#: its midpoint) after this many evaluations of their right-hand side: the turn test
#: above reads the wind's gradient at a leg's midpoint only, and a near calm whose
#: gradient vanishes there (``w = (1e-4 + 1e-3 x2^3, -1e-3 x1^3)``) gave a leg a
#: duration of 2e5 whose flight took 105 s to integrate.
FLOW_SPLIT_MAX_EVALUATIONS = 20_000
#: Samples of each flight in which :func:`split_along_flow` looks for its first crossing.
FLOW_SPLIT_SAMPLES = 64


#: :func:`flight_miss_ratio` examines a leg when tracking its chord costs more than this
#: fraction above eq. 10's price of it (at least the chain's mean leg's): the chord cut
#: into :data:`CHORD_CHECK_PIECES` pieces, each priced by its own midpoint wind. The legs
#: of a time chain across a cross wind that varies along them (tracked up to 18 % above
#: their prices, the chain flown 1.8 % above its estimate) are not examined; a drift
#: along a curved streamline (its chord is no drift) and a leg whose midpoint sits on a
#: tailwind's crest (its chord costs 73 % more) are.
CHORD_EXCESS_RTOL = 0.25
#: Pieces of a leg's chord in :func:`flight_miss_ratio`.
CHORD_CHECK_PIECES = 16
#: A refined chain is trusted only where each examined leg's own flight (its eq. 10
#: control held for its duration, :func:`leg_flight_misses`) ends within this fraction
#: of the leg's length (at least the chain's mean leg) of the leg's end. The paper's
#: refined fuel paths miss by at most 0.035 of a leg; the chains that a formula wind's
#: saddle lets the NLP misprice (long drifts whose midpoint wind carries them where the
#: wind along them does not: 64 legs at 11.4 whose flight never arrived) miss by 3 to 5
#: legs.
FLIGHT_MISS_RTOL = 0.25
#: A chain that fails the flight check is optimised again with every leg's duration
#: bounded so that the wind's gradient turns it by at most this many radians
#: (``||J|| T``, the gradient of :func:`leg_gradients` at the level's start): the
#: midpoint rule's error is then about ``turn^2 / 12`` of the leg. Only such chains: the
#: paper's fuel paths hold coarse drift chords that the bound would forbid.
LEG_TURN_CAP = 0.5


class _FlightTooLong(Exception):
    """Raised inside :func:`_fly_legs`'s integration to stop it."""


def _fly_legs(problem: Problem, a: NDArray[np.float64], duration: NDArray[np.float64],
              control: NDArray[np.float64], span: float):
    """The flights ``p' = w(p) + u_k`` from ``a_k`` (``a``, ``control`` (n, 2),
    ``duration`` (n,) > 0), all at once, each in its own time ``s = t / T_k`` over
    ``[0, span]`` (:func:`scipy.integrate.solve_ivp`, dense output); ``None`` when the
    integration fails or needs more than :data:`FLOW_SPLIT_MAX_EVALUATIONS` evaluations.
    The wind is asked inside the domain only (a flight that leaves it is flown on in the
    wind of the nearest point of the domain)."""
    from scipy.integrate import solve_ivp

    n = len(a)
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    evaluations = [0]

    def velocity(_s: float, z: NDArray[np.float64]) -> NDArray[np.float64]:
        evaluations[0] += 1
        if evaluations[0] > FLOW_SPLIT_MAX_EVALUATIONS:
            raise _FlightTooLong
        p = np.clip(z.reshape(n, 2), bounds[:, 0], bounds[:, 1])
        return (duration[:, None] * (problem.wind(p) + control)).ravel()

    with np.errstate(all="ignore"):
        try:
            flight = solve_ivp(velocity, (0.0, span), a.ravel(), rtol=1e-9,
                               atol=1e-9 * extent, dense_output=True)
        except _FlightTooLong:
            return None
    return flight.sol if flight.success else None


def leg_flight_misses(problem: Problem, x: NDArray[np.float64],
                      legs: NDArray[np.intp] | None = None) -> NDArray[np.float64]:
    """How far each of the ``legs`` (default all) of the chain ``x`` (n + 1, 2) ends its
    own flight from its end, shape (len(legs),), length units.

    Eq. 10 prices leg ``k`` as a constant ground velocity with the wind at its midpoint:
    control ``u_k`` for a duration ``T_k``. Flown in the real wind, ``p' = w(p) + u_k``
    from ``x_k`` for ``T_k`` (:func:`scipy.integrate.solve_ivp`, all legs at once) ends
    near ``x_{k+1}`` when the wind varies little along the leg, and elsewhere when it
    does not. A leg no admissible control can fly, one the wind's gradient turns by more
    than :data:`FLOW_SPLIT_MAX_TURN` radians over its duration, or flights too long to
    integrate (:data:`FLOW_SPLIT_MAX_EVALUATIONS`) get ``inf``.
    """
    k = np.arange(len(x) - 1) if legs is None else np.asarray(legs, dtype=np.intp)
    a, b = x[:-1][k], x[1:][k]
    mid = 0.5 * (a + b)
    leg = solve_segments_unchecked(b - a, problem.wind(mid), problem.control, problem.cost, mid)
    misses = np.full(len(k), np.inf)
    flyable = np.isfinite(leg.duration) & np.all(np.isfinite(leg.control), axis=1)
    duration = np.where(flyable, leg.duration, 0.0)
    fly = np.flatnonzero(flyable & (_gradients_between(problem, a, b) * duration
                                    <= FLOW_SPLIT_MAX_TURN))
    if len(fly):
        flight = _fly_legs(problem, a[fly], duration[fly], leg.control[fly], 1.0)
        if flight is not None:
            end = flight(1.0).reshape(len(fly), 2)
            misses[fly] = np.hypot(*(end - b[fly]).T)
    return misses


def leg_gradients(problem: Problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The largest of the wind's gradient norms ``||J||_2`` at each leg's ends, quarter
    points and midpoint, shape (n,) for the chain ``x`` (n + 1, 2) (per time unit); the
    difference probes are kept inside the domain (a wind may be undefined outside it)."""
    return _gradients_between(problem, x[:-1], x[1:])


def _gradients_between(problem: Problem, a: NDArray[np.float64], b: NDArray[np.float64]
                       ) -> NDArray[np.float64]:
    """:func:`leg_gradients` of the legs ``a_k b_k`` (``a``, ``b`` (n, 2)), shape (n,)."""
    extent = problem.grid.extent
    inset = 2 * WIND_FD_RTOL * extent
    lo, hi = problem.grid.bounds[:, 0] + inset, problem.grid.bounds[:, 1] - inset
    samples = [np.clip(a + f * (b - a), lo, hi) for f in (0.0, 0.25, 0.5, 0.75, 1.0)]
    norms = []
    for p in samples:
        jac = wind_jacobian(problem.wind, p, extent)
        bad = ~np.all(np.isfinite(jac), axis=(1, 2))
        if bad.any():  # (an SVD of nan raised numpy's LinAlgError)
            raise WindgraphError(
                f"the wind is not finite near {point_text(p[int(np.flatnonzero(bad)[0])])}, "
                "between the grid's nodes (the roadmap checks it at the nodes and at the "
                "edges' midpoints only)")
        norms.append(np.linalg.norm(jac, ord=2, axis=(1, 2)))
    return np.max(norms, axis=0)


def flight_miss_ratio(problem: Problem, x: NDArray[np.float64]) -> float:
    """How far the chain ``x`` (K, 2) is from flying as eq. 10 prices it: the largest
    :func:`leg_flight_misses` of its examined legs over the leg's length (at least the
    chain's mean leg); 0 when no leg is examined.

    A leg is examined when tracking its chord costs more than :data:`CHORD_EXCESS_RTOL`
    above its price (the chord in :data:`CHORD_CHECK_PIECES` pieces, each at its own
    midpoint wind): a guidance that aims along the chord flies it at about that cost,
    while a leg whose chord costs more is flown as eq. 10 prices it only if its own
    flight (a drift, say) takes it to its end.
    """
    if len(x) < 2:
        return 0.0
    d = np.diff(x, axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    wind, control, cost = problem.wind, problem.control, problem.cost
    mid = 0.5 * (x[:-1] + x[1:])
    price = solve_segments_unchecked(d, wind(mid), control, cost, mid).cost
    m = CHORD_CHECK_PIECES
    frac = (np.arange(m) + 0.5) / m
    piece_mid = (x[:-1, None, :] + frac[None, :, None] * d[:, None, :]).reshape(-1, 2)
    piece = np.repeat(d / m, m, axis=0)
    chord = solve_segments_unchecked(piece, wind(piece_mid), control, cost, piece_mid).cost
    tracked = chord.reshape(-1, m).sum(axis=1)
    scale = np.maximum(price, float(np.mean(price)))
    with np.errstate(invalid="ignore"):
        examine = (lengths > 0) & ~(tracked - price <= CHORD_EXCESS_RTOL * scale)
    legs = np.flatnonzero(examine)
    if len(legs) == 0:
        return 0.0
    reach = np.maximum(lengths[legs], float(np.mean(lengths)))
    return float(np.max(leg_flight_misses(problem, x, legs) / reach))


class _Outcome(enum.Enum):
    OK = 0
    FAILED = 1


@dataclass(frozen=True)
class ChainResult:
    """The best chain found.

    Attributes
    ----------
    vertices : ndarray, shape (K, 2)
        Length units, start and target included.
    cost : float
        Eq. 10 chain cost.
    reason : RefineReason or None
        Set when a solve failed (the chain is then the seed's).
    levels : list of (int, float)
        ``(legs, cost)`` after each level.
    iterations : int
        NLP iterations, all solves together.
    stopped : RefineReason or None
        Set when a finer level's solve failed after a coarser one succeeded: the chain
        is then the coarser level's (the last of ``levels``) split in two (the cheapest
        split), and ``cost`` is that split chain's.
    solvers : tuple of str
        The solver (``"casadi"``, ``"slsqp"``; :func:`level_solvers`) of each of
        ``levels``: the chain goes on with the solver of its last level.
    """

    vertices: NDArray[np.float64]
    cost: float
    reason: RefineReason | None
    levels: tuple[tuple[int, float], ...]
    iterations: int
    stopped: RefineReason | None = None
    solvers: tuple[str, ...] = ()


def subdivide(x: NDArray[np.float64], legs: int) -> NDArray[np.float64]:
    """The polyline ``x`` (K, 2) with its legs split evenly into ``max(legs, K - 1)`` legs.

    Each leg gets pieces in proportion to its length (at least one; largest remainders
    first, so the total is exact: the NLP of a given size is built once), so the new
    vertices lie on the old legs (a chain clear of the barriers stays clear). Shape
    (K', 2).
    """
    d = np.diff(x, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    total = float(length.sum())
    n = len(d)
    pieces = np.ones(n, dtype=int)
    if legs > n and total > 0:
        share = (legs - n) * length / total  # the legs beyond one per coarse leg
        pieces += np.floor(share).astype(int)
        rest = legs - int(pieces.sum())
        pieces[np.argsort(-(share - np.floor(share)))[:rest]] += 1
    out = [x[:1]]
    for k in range(n):  # a short loop over the coarse legs
        lam = np.arange(1, pieces[k])[:, None] / pieces[k]
        out.append(x[k] + lam * d[k])
        out.append(x[k + 1: k + 2])  # the old vertex itself, not a rounded copy
    return np.concatenate(out)


def _gained_less_than_rtol(previous: float, value: float, options: RefineOptions) -> bool:
    """Whether a doubling of the legs that went from ``previous`` to ``value`` changed the
    cost by less than ``rtol``."""
    return bool(abs(previous - value) < options.rtol * value)


#: A doubling to ``max_segments`` legs or more that changes the chain's cost by more than
#: this fraction says that its legs do not resolve the wind (a converging chain's last
#: doublings change it by 1e-4 or less: the paper's examples at most 4e-4, but for pairs
#: whose coarse drift legs were mispriced): the levels then go on up to
#: ``RefineOptions.resolve_segments`` legs (see :func:`segment_cap`).
RESOLVE_RTOL = 0.01


#: Changes of a level's cost below this fraction of the cost of flying the domain's extent
#: are rounding, not resolution (a fuel chain of free drifts costs 1e-14 at every level):
#: see :func:`resolve_floor`.
RESOLVE_FLOOR_RTOL = 1e-6


def resolve_floor(problem: Problem) -> float:
    """The ``floor`` of :func:`segment_cap` for ``problem``: :data:`RESOLVE_FLOOR_RTOL` of
    the cost of flying the domain's extent at the control set's top speed in calm air
    (time units for time, length units for fuel)."""
    extent = problem.grid.extent
    scale = extent / problem.control.max_speed if isinstance(problem.cost, TimeCost) else extent
    return RESOLVE_FLOOR_RTOL * scale


def segment_cap(levels: tuple[tuple[int, float], ...] | list[tuple[int, float]],
                options: RefineOptions, backend: str = "casadi", floor: float = 0.0) -> int:
    """The most legs a chain with the ``(legs, cost)`` levels so far may reach:
    ``max_segments``, or ``options.resolve_cap`` once a doubling to ``max_segments`` legs
    or more has changed the cost by more than :data:`RESOLVE_RTOL`, where IPOPT is the
    ``backend`` (it leads the levels beyond ``max_segments``, :func:`level_solvers`;
    SLSQP's dense quasi-Newton steps grow as the legs cubed: a time chain in a
    Python-function wind, SLSQP's, ran past 5 minutes beyond 64 legs, where IPOPT took
    7.5 s to 512). Changes below ``floor`` do not count (:func:`resolve_floor`)."""
    if backend != "casadi":
        return options.max_segments
    for (_, coarser), (legs, finer) in itertools.pairwise(levels):
        if legs >= options.max_segments and abs(finer - coarser) > RESOLVE_RTOL * max(
                finer, floor):
            return options.resolve_cap
    return options.max_segments


def self_converged(previous: float,
                   levels: tuple[tuple[int, float], ...] | list[tuple[int, float]],
                   options: RefineOptions, backend: str = "casadi", floor: float = 0.0
                   ) -> bool:
    """Whether refining stops after the ``(legs, cost)`` levels (at least one), the last
    of which went from ``previous`` (``inf`` for none) to its cost: the doubling gained
    less than ``rtol``, or the next would exceed :func:`segment_cap`."""
    legs, value = levels[-1]
    return (_gained_less_than_rtol(previous, value, options)
            or 2 * legs > segment_cap(levels, options, backend, floor))


def levels_converged(levels: tuple[tuple[int, float], ...], options: RefineOptions) -> bool:
    """Whether the last of the ``(legs, cost)`` levels gained less than ``rtol`` on the one
    before (see :attr:`~windgraph.refine.RefinedPath.converged`); ``False`` for one level."""
    if len(levels) < 2:
        return False
    (_, coarser), (_, finer) = levels[-2:]
    return _gained_less_than_rtol(coarser, finer, options)


def split(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The polyline ``x`` (K, 2) with every leg split at its midpoint, shape (2K - 1, 2)."""
    out = np.empty((2 * len(x) - 1, 2))
    out[::2] = x
    out[1::2] = 0.5 * (x[:-1] + x[1:])
    return out


def respread(problem: Problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The chain ``x`` (K, 2) with the same number of legs, its near-zero legs (shorter
    than :data:`BUNCHED_RTOL` of the mean) given to its longest: each interior vertex
    on the last vertex kept before it (or, at the end, on the target) is dropped where
    the leg that replaces it stays clear, and the longest legs are halved at their
    midpoints, one vertex each, until the count is back.

    An NLP can park several vertices on one point (their legs cost nothing there): a fuel
    chain past a sine wind's stagnation point left 5 of its 64 vertices on one point and
    spread the rest over legs up to 30 long, whose midpoint winds say nothing of the
    diverging flow there. Splitting every leg in two keeps the bunch; this gives the next
    level its vertices where they are useful.
    """
    if len(x) < 3:
        return x
    lengths = np.hypot(*np.diff(x, axis=0).T)
    tol = BUNCHED_RTOL * float(np.mean(lengths))
    if not np.any(lengths < tol):
        return x
    kept = [0]
    for j in range(1, len(x) - 1):
        if (math.hypot(*(x[j] - x[kept[-1]])) < tol
                and _clear(problem, np.stack([x[kept[-1]], x[j + 1]]))):
            continue  # on the last kept vertex
        kept.append(j)
    # a bunch on the target: the kept interior vertices on it go too
    while (len(kept) > 1 and math.hypot(*(x[-1] - x[kept[-1]])) < tol
           and _clear(problem, np.stack([x[kept[-2]], x[-1]]))):
        kept.pop()
    out = x[[*kept, len(x) - 1]]
    for _ in range(len(x) - len(out)):  # the longest leg halved, one at a time
        k = int(np.argmax(np.hypot(*np.diff(out, axis=0).T)))
        out = np.insert(out, k + 1, 0.5 * (out[k] + out[k + 1]), axis=0)
    return out


def _next_start(problem: Problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The next level's start from the chain ``x``: respread, then split along the flows."""
    return split_along_flow(problem, respread(problem, x))


def split_along_flow(problem: Problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """The chain ``x`` (K, 2) with every leg split in two, shape (2K - 1, 2): the new
    vertex of a leg is where its own flight crosses the leg's perpendicular bisector, when
    that makes the two halves cheaper, else the leg's midpoint (:func:`split`).

    A leg of the chain is flown (eq. 10) for a duration ``T`` under a constant control
    ``u``; its flight ``p' = w(p) + u`` from the leg's first end, for up to
    :data:`FLOW_SPLIT_SPAN` times ``T``, is integrated
    (:func:`scipy.integrate.solve_ivp`) and the crossing found
    (:func:`scipy.optimize.elementwise.find_root`). Why: the midpoint rule prices a leg
    by the wind at its midpoint, so a long drift (fuel: ``u = 0``) whose chord has the
    midpoint wind's direction costs nothing, while its two halves, split at the chord's
    midpoint, leave the streamline and must be powered: on the paper's fuel example that
    made the next level start from 5 times the cost it had reached, and the finer NLP
    ended 7 % above it. On the flight's own path both halves stay (near) drifts. A
    flight point is used only where both halves stay in the domain and miss every
    barrier.

    A time cost keeps the chord's midpoints: every leg flies at full airspeed, so halving
    it there changes its time at second order only, and moving vertices off the chord
    for such gains perturbed the next level's start in a varying wind (one of 40 random
    scenarios: its 64-leg NLP failed and the pair fell back to its seed, 4 % dearer).
    """
    chord = split(x)
    if isinstance(problem.cost, TimeCost):
        return chord
    a, b = x[:-1], x[1:]
    wind, control, cost = problem.wind, problem.control, problem.cost
    mid = 0.5 * (a + b)
    leg = solve_segments_unchecked(b - a, wind(mid), control, cost, mid)
    extent = problem.grid.extent
    turn = np.linalg.norm(wind_jacobian(wind, mid, extent), ord=2, axis=(1, 2))
    flown = (np.isfinite(leg.duration) & (leg.duration > 0)
             & np.all(np.isfinite(leg.control), axis=1)
             & (turn * leg.duration <= FLOW_SPLIT_MAX_TURN))
    if not np.any(flown):
        return chord
    ks, y = _bisector_crossings(problem, a[flown], b[flown], leg.duration[flown],
                                leg.control[flown])
    ks = np.flatnonzero(flown)[ks]
    if len(ks) == 0:
        return chord

    def halves(m: NDArray[np.float64]) -> NDArray[np.float64]:
        first, second = 0.5 * (a[ks] + m), 0.5 * (m + b[ks])
        return (solve_segments_unchecked(m - a[ks], wind(first), control, cost, first).cost
                + solve_segments_unchecked(b[ks] - m, wind(second), control, cost, second).cost)

    better = halves(y) < halves(chord[2 * ks + 1])
    if problem.barriers:
        better &= ~(any_segment_hits(problem.barriers, a[ks], y)
                    | any_segment_hits(problem.barriers, y, b[ks]))
    chord[2 * ks[better] + 1] = y[better]
    return chord


def _bisector_crossings(problem: Problem, a: NDArray[np.float64], b: NDArray[np.float64],
                        duration: NDArray[np.float64], control: NDArray[np.float64]
                        ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    """Where the flights ``p' = w(p) + u_k`` from ``a_k`` cross the perpendicular bisector
    of ``a_k b_k`` (``a``, ``b``, ``control`` (n, 2), ``duration`` (n,) > 0).

    Returns the legs ``k`` (m,) whose flight crosses it within :data:`FLOW_SPLIT_SPAN`
    times its duration at a point of the domain, and those points (m, 2).
    """
    from scipy.optimize.elementwise import find_root

    mid, along = 0.5 * (a + b), b - a
    none = np.zeros(0, dtype=np.intp), np.zeros((0, 2))
    sol = _fly_legs(problem, a, duration, control, FLOW_SPLIT_SPAN)
    if sol is None:
        return none
    with np.errstate(all="ignore"):
        def at(s: NDArray[np.float64], k: NDArray[np.intp]) -> NDArray[np.float64]:
            # the flights of legs k (m,) at their times s (m,), shape (m, 2)
            z = sol(s)  # (2n, m): every flight at every time
            cols = np.arange(len(k))
            return np.stack([z[2 * k, cols], z[2 * k + 1, cols]], axis=-1)

        def past_bisector(s: NDArray[np.float64], k: NDArray[Any]) -> NDArray[np.float64]:
            ki = np.ravel(k).astype(np.intp)
            p = at(np.ravel(s), ki)
            return np.sum((p - mid[ki]) * along[ki], axis=-1).reshape(np.shape(s))

        # the first crossing: a flight can turn past the bisector and back (a chord
        # across a rotation's centre is a drift of half a turn, its duration twice that)
        times = np.linspace(0.0, FLOW_SPLIT_SPAN, FLOW_SPLIT_SAMPLES)
        z = sol(times).reshape(len(a), 2, -1)  # (n, 2, S)
        side = np.einsum("nds,nd->ns", z - mid[:, :, None], along)  # (n, S)
        up = (side[:, :-1] < 0) & (side[:, 1:] >= 0)
        ks = np.flatnonzero(np.any(up, axis=1))
        if len(ks) == 0:
            return none
        first = np.argmax(up[ks], axis=1)
        root = find_root(past_bisector, (times[first], times[first + 1]), args=(ks,))
        y = at(root.x, ks)
    ok = root.success & np.all(np.isfinite(y), axis=1) & problem.grid.contains(y)
    return ks[ok], y[ok]


def _clear(problem: Problem, x: NDArray[np.float64]) -> bool:
    """Whether the chain stays in the domain and its legs miss every barrier."""
    if not np.all(problem.grid.contains(x)):
        return False
    return not problem.barriers or not np.any(any_segment_hits(problem.barriers, x[:-1], x[1:]))


def _disk_rows(pieces: list[ConvexPiece], x: NDArray[np.float64],
               margins: NDArray[np.float64], bow: NDArray[np.float64], extent: float
               ) -> tuple[NDArray[np.intp], DiskRows]:
    """The disk rows of the chain ``x`` (K, 2): one for each leg passing a circle piece
    side-on within :data:`DISK_ROW_RTOL` of the extent (``margins`` (P, K - 1) as
    :func:`separating_normals` gives them, ``bow`` (K - 1,) the legs' streamline bows),
    and the index in ``pieces`` of each row's circle (R,)."""
    piece_idx, legs, sides = [], [], []
    for i, piece in enumerate(pieces):
        if piece.center is None:
            continue
        passing, side = passing_legs(piece.center, x)
        near = np.flatnonzero(passing & (margins[i] < DISK_ROW_RTOL * extent))
        piece_idx.append(np.full(len(near), i, dtype=np.intp))
        legs.append(near)
        sides.append(side[near])
    index = np.concatenate(piece_idx) if piece_idx else np.zeros(0, np.intp)
    leg = np.concatenate(legs) if legs else np.zeros(0, np.intp)
    centers = [pieces[i].center for i in index]
    return index, DiskRows(leg, np.reshape(centers, (len(index), 2)),
                           np.array([pieces[i].radius for i in index], dtype=float),
                           bow[leg], np.concatenate(sides) if sides else np.zeros(0))


def _rows(problem: Problem, pieces: list[ConvexPiece], x: NDArray[np.float64],
          prune: float, extent: float, disk_rows: bool = True
          ) -> tuple[SideRows | None, DiskRows | None]:
    """No-crossing rows at the chain ``x`` for the (leg, piece) pairs nearer than
    ``prune``: one per free end of each leg (see :class:`SideRows`), but, with
    ``disk_rows``, a disk row for each leg passing a circle side-on near it
    (:func:`_disk_rows`)."""
    if not pieces:
        return None, None
    normals, offsets, margins = separating_normals(pieces, x)
    near = margins < prune
    d = np.diff(x, axis=0)
    mid = 0.5 * (x[:-1] + x[1:])
    bow = streamline_bow(problem.wind(mid), wind_jacobian(problem.wind, mid, extent), d)
    disks = None
    if disk_rows:
        disk_piece, disks = _disk_rows(pieces, x, margins, bow, extent)
        near[disk_piece, disks.leg] = False
        if len(disks.leg) == 0:
            disks = None
    piece_idx, leg_idx = np.nonzero(near)
    if len(leg_idx) == 0:
        return None, disks
    out = []
    for end in (0, 1):  # each leg's first and second vertex
        vert = leg_idx + end
        free = (vert >= 1) & (vert <= len(x) - 2)
        out.append((vert[free], leg_idx[free], normals[piece_idx[free], leg_idx[free]],
                    offsets[piece_idx[free], leg_idx[free]]))
    vertex = np.concatenate([o[0] for o in out])
    if len(vertex) == 0:
        return None, disks
    leg = np.concatenate([o[1] for o in out])
    return SideRows(vertex, leg, np.concatenate([o[2] for o in out]),
                    np.concatenate([o[3] for o in out]), bow[leg]), disks


def _solve_level(problem: Problem, pieces: list[ConvexPiece], x: NDArray[np.float64],
                 options: RefineOptions, extent: float, center: NDArray[np.float64],
                 backend: str, turn_cap: float | None = None, redo: bool = False):
    """Optimise the chain ``x`` at a fixed number of legs (:class:`ChainNLP`, SLSQP).

    Returns ``(x, cost, outcome, reason, iterations)``; the cost is the eq. 10 chain cost.
    A solve after a re-linearisation that fails ends the level with the chain of the
    solve before (it is clear and no dearer); only a failed first solve fails the level.
    ``redo``: the level redoes one another solver failed (SLSQP then keeps the tangent
    lines' rows where legs pass circles, see :func:`_rows`).
    """
    start, target = x[0], x[-1]
    wind, control, cost = problem.wind, problem.control, problem.cost
    bounds = problem.grid.bounds
    legs = len(x) - 1
    value = chain_cost(x, wind, control, cost)
    iterations = 0
    for relinearised in range(MAX_RELINEARISATIONS):  # 0 for the level's first solve
        durations = _durations(problem, x)
        t_scale = float(np.mean(durations))
        length = float(np.sum(np.hypot(*np.diff(x, axis=0).T)))
        nlp = ChainNLP(problem, start, target, legs, extent, center, t_scale,
                       eps=FUEL_SMOOTHING_RTOL * max(value, 1e-12 * extent) / legs,
                       max_leg=MAX_LEG_FACTOR * length / legs)
        z0 = nlp.pack(x, durations)
        f_scale = max(nlp.objective(z0)[0], 1e-12 * extent)
        lower = np.concatenate([np.tile((bounds[:, 0] - center) / extent, legs - 1),
                                np.full(legs, MIN_DURATION_RTOL)])
        upper = np.concatenate([np.tile((bounds[:, 1] - center) / extent, legs - 1),
                                np.full(legs, np.inf)])
        if turn_cap is not None:  # see LEG_TURN_CAP; never below the least duration (a
            # start with one leg of 2e14, and t_scale with it, gave bounds of 2.5e-14)
            with np.errstate(divide="ignore"):
                upper[-legs:] = np.maximum(turn_cap / (leg_gradients(problem, x) * t_scale),
                                           lower[-legs:])
        box = list(zip(lower, upper, strict=True))
        cons: list[dict] = [{"type": "ineq", "fun": nlp.control_rows,
                             "jac": nlp.control_jacobian},
                            {"type": "ineq", "fun": nlp.leg_rows, "jac": nlp.leg_jacobian}]

        def fun(z, nlp=nlp, f_scale=f_scale):
            f, g = nlp.objective(z)
            return f / f_scale, g / f_scale

        accepted = False
        rows: SideRows | None = None
        # the domain's edges where a leg's drift could bow out of it (see _edges_at_risk)
        level_pieces = pieces + _edges_at_risk(problem, x, extent)
        for attempt in range(2):  # pruned rows first; every row if that crosses
            if attempt == 1:
                level_pieces = pieces + outside_pieces(bounds)
            if backend == "casadi":
                prune = PRUNE_RTOL * extent if attempt == 0 else np.inf
                solved = _casadi_solve(problem, level_pieces, x, nlp, z0, lower, upper,
                                       options, extent, center, prune)
                if solved[1] is not None:
                    # durations adrift? (see DURATION_CAP_FACTOR)
                    capped = upper.copy()
                    capped[-legs:] = np.minimum(capped[-legs:], DURATION_CAP_FACTOR
                                                * float(np.sum(z0[-legs:])))
                    iterations += solved[2]
                    solved = _casadi_solve(problem, level_pieces, x, nlp, z0, lower, capped,
                                           options, extent, center, prune)
                break_after = not pieces  # every barrier row is in; retrying cannot help
            else:
                # redoing a level IPOPT failed, SLSQP keeps the tangent lines' rows: with
                # the disk rows it ran 255 to 483 iterations at 64 legs (84 s on the
                # first circle_local_optima case of bench/refine.py, against 11 s), for
                # 0.008 % of cost
                rows, disks = _rows(problem, level_pieces, x,
                                    PRUNE_RTOL * extent if attempt == 0 else np.inf, extent,
                                    disk_rows=not redo)
                solved = _slsqp_solve(nlp, fun, z0, box, cons, rows, disks, options)
                break_after = rows is None and disks is None
            z, status, nit = solved
            iterations += nit
            if status is not None:
                if relinearised:  # the level's first solve stands: stop re-linearising
                    return x, value, _Outcome.OK, None, iterations
                return (_redo_start(problem, nlp, x, value, z, lower, upper, backend, status),
                        value, _Outcome.FAILED, status, iterations)
            candidate = nlp.vertices(np.clip(z, lower, upper))
            new_value = chain_cost(candidate, wind, control, cost)
            if not new_value < INFEASIBLE_COST:
                candidate, new_value = _without_dust(problem, candidate, new_value)
            bows_out = attempt == 0 and bool(_edges_at_risk(problem, candidate, extent, 1.0))
            if _clear(problem, candidate) and new_value < INFEASIBLE_COST and not bows_out:
                accepted = True
                break
            if break_after and not bows_out:
                break
        if not accepted or new_value > value:
            break
        gain = value - new_value
        x, value = candidate, new_value
        if gain <= RELINEARISE_RTOL * value or not level_pieces:
            break
        if np.min(separating_normals(level_pieces, x)[2]) > ACTIVE_RTOL * extent:
            break
    return x, value, _Outcome.OK, None, iterations


def _without_dust(problem: Problem, x: NDArray[np.float64], value: float
                  ) -> tuple[NDArray[np.float64], float]:
    """The solved chain ``x`` (K, 2), whose eq. 10 cost ``value`` is ``inf``, respread
    (:func:`respread`) where that makes it flyable, and its cost; else ``x`` and ``value``.

    An NLP can collapse a leg to a near-zero length (1e-9 to 1e-6 of a leg), its duration
    at the least. In a wind stronger than the UAV, the NLP's rows then hold to their
    tolerance for a leg pointing upwind, which eq. 10 cannot fly at any length, and the
    whole chain costs ``inf``. Such legs carry nothing of the path: dropped, the chain is
    the one the NLP meant. Rejecting it left a fuel chain in a wind of 1.1 times the
    UAV's speed at 0.33 % above its optimum (``CIRCLE_LOCAL_OPTIMA`` of
    ``bench/refine.py``), every finer level's solution costing ``inf``.
    """
    spread = respread(problem, x)
    if spread is x:
        return x, value
    spread_value = chain_cost(spread, problem.wind, problem.control, problem.cost)
    return (spread, spread_value) if spread_value < INFEASIBLE_COST else (x, value)


def _redo_start(problem: Problem, nlp: ChainNLP, x: NDArray[np.float64], value: float, z,
                lower, upper, backend: str, status: RefineReason) -> NDArray[np.float64]:
    """Where the solver that redoes a failed level starts: the last iterate of an SLSQP
    solve that met its iteration limit, where it is clear and cheaper than the level's
    start ``x`` (of cost ``value``); else ``x``. On the rough gridded data of
    ``examples/mission`` SLSQP's last iterates lay within 1 % of IPOPT's optima, a start
    from which IPOPT takes fewer NLPs than from ``x``."""
    if backend != "slsqp" or status is not RefineReason.ITERATION_LIMIT:
        return x
    iterate = nlp.vertices(np.clip(z, lower, upper))
    cheaper = chain_cost(iterate, problem.wind, problem.control, problem.cost) < value
    return iterate if cheaper and _clear(problem, iterate) else x


def _edges_at_risk(problem: Problem, x: NDArray[np.float64], extent: float,
                   factor: float = EDGE_RISK_FACTOR) -> list[ConvexPiece]:
    """The strips beyond the domain's edges (left, right, bottom, top:
    :func:`~windgraph.refine.constraints.outside_pieces`) that the drift of some leg of
    the chain ``x`` (K, 2) could reach: the point ``factor`` sagittas ``bow |d|^2``
    (:func:`~windgraph.refine.nlp.streamline_bow`) from the leg's midpoint, toward the
    convex side of its streamline, lies beyond the edge.

    The vertices are kept in the domain by bounds; a leg whose drift could leave it gets
    the barriers' rows against that edge's strip, inflated by the sagitta. A leg along
    the edge that its midpoint wind priced as a free drift, while the drift bowed out of
    the domain (17 at the middle of a 103-long leg), made a fuel chain in a turning wind 2 %
    cheaper at 64 legs than the cost it converges to, and its flight left the domain by
    0.97. Only the strips at risk get rows: all four made every NLP 2 to 2.5 times slower,
    and a test by distance alone (a leg nearer the edge than its sagitta) flagged every
    leg from a start on the edge: twice the solves on the paper's fuel fleet.
    """
    bounds = problem.grid.bounds
    d = np.diff(x, axis=0)
    mid = 0.5 * (x[:-1] + x[1:])
    wind = problem.wind(mid)
    jacobian = wind_jacobian(problem.wind, mid, extent)
    sag = streamline_bow(wind, jacobian, d) * np.einsum("ij,ij->i", d, d)  # (n,)
    # the drift bows to the convex side of its streamline, away from the centre of
    # curvature: -(J w) across w; where that is undefined (a calm, a stagnation point)
    # both ways
    accel = np.einsum("eij,ej->ei", jacobian, wind)
    speed = np.hypot(wind[:, 0], wind[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        along = wind / speed[:, None]
        across = accel - np.einsum("ei,ei->e", accel, along)[:, None] * along
        bulge = -across / np.hypot(across[:, 0], across[:, 1])[:, None]
    sure = np.all(np.isfinite(bulge), axis=1)
    reach = factor * sag[:, None] + ACTIVE_RTOL * extent
    out = mid + np.where(sure[:, None], reach * bulge, 0.0)  # (n, 2): the bulge's tip
    spread = np.where(sure, 0.0, reach[:, 0])[:, None]  # undefined: a disk of that radius
    risk = [np.any(out[:, 0] - spread[:, 0] < bounds[0, 0]),
            np.any(out[:, 0] + spread[:, 0] > bounds[0, 1]),
            np.any(out[:, 1] - spread[:, 0] < bounds[1, 0]),
            np.any(out[:, 1] + spread[:, 0] > bounds[1, 1])]
    strips = outside_pieces(bounds)  # left, right, bottom, top: as risk
    return [strip for strip, r in zip(strips, risk, strict=True) if r]


def _slsqp_solve(nlp: ChainNLP, fun, z0, box, cons, rows: SideRows | None,
                 disks: DiskRows | None, options: RefineOptions):
    """One SLSQP solve; returns ``(z, failure reason or None, iterations)``."""
    side = list(cons)
    if rows is not None:
        side.append({"type": "ineq", "fun": lambda z: nlp.side_rows(z, rows),
                     "jac": lambda z: nlp.side_jacobian(z, rows)})
    if disks is not None:
        side.append({"type": "ineq", "fun": lambda z: nlp.disk_rows(z, disks),
                     "jac": lambda z: nlp.disk_jacobian(z, disks)})
    res = minimize(fun, z0, jac=True, method="SLSQP", bounds=box, constraints=side,
                   options={"maxiter": options.max_iterations, "ftol": SLSQP_FTOL})
    if res.status not in _CONVERGED:
        reason = (RefineReason.ITERATION_LIMIT if res.status == _ITERATION_LIMIT
                  else RefineReason.SOLVER_FAILED)
        return res.x, reason, int(res.nit)
    return res.x, None, int(res.nit)


def _casadi_solve(problem: Problem, pieces: list[ConvexPiece], x, nlp: ChainNLP, z0,
                  lower, upper, options: RefineOptions, extent: float, center, prune: float):
    """One IPOPT solve (:mod:`windgraph.refine.collocation`) from the chain ``x`` (packed
    in ``z0``); rows of pieces farther than ``prune`` from a leg are neutralised (zero
    normal, negative offset). A wind CasADi cannot express is expanded to second order
    about the chain and the solve repeated within a trust region
    (:func:`_wind_model_solves`). Returns ``(z, failure reason or None, iterations)``."""
    from .collocation import symbolic_wind

    if not symbolic_wind(problem.wind):
        return _wind_model_solves(problem, pieces, x, nlp, z0, lower, upper, options,
                                  extent, center, prune)
    out = _ipopt(problem, pieces, x, nlp, z0, lower, upper, options, extent, center, prune)
    return out.z, _failure(out), out.iterations


def _failure(out) -> RefineReason | None:
    """The reason an IPOPT solve (a ``CasadiSolve``) failed, or ``None``."""
    if out.iteration_limit:
        return RefineReason.ITERATION_LIMIT
    return None if out.converged else RefineReason.SOLVER_FAILED


def _ipopt(problem: Problem, pieces: list[ConvexPiece], x, nlp: ChainNLP, z0, lower, upper,
           options: RefineOptions, extent: float, center, prune: float, model=None):
    """One IPOPT solve with the rows taken at the chain ``x`` and, for a wind that is not
    symbolic, the wind model ``model`` (:func:`_wind_model`; default, about ``x``); a
    ``CasadiSolve``."""
    from .collocation import DISK_ROW_COLUMNS, disk_count, solve_casadi, symbolic_wind

    params = {"start": x[0], "target": x[-1], "center": center, "extent": extent,
              "t_scale": nlp.t_scale, "eps": nlp.eps, "max_leg": nlp.max_leg}
    if not symbolic_wind(problem.wind):
        params["wind"] = _wind_model(problem, x, extent) if model is None else model
    disks = [i for i, piece in enumerate(pieces) if piece.center is not None]
    assert len(disks) == disk_count(problem)  # the NLP has rows for every circle
    if pieces:
        normals, offsets, margins = separating_normals(pieces, x)  # (P, n, 2), (P, n)
        far = margins >= prune
        d = np.diff(x, axis=0)
        mid = 0.5 * (x[:-1] + x[1:])
        leg_bow = streamline_bow(problem.wind(mid), wind_jacobian(problem.wind, mid, extent),
                                 d)
        # legs passing a disk side-on: its disk row, not the tangent line's two; the
        # other (disk, leg) rows are off (all columns 0)
        disk_piece, rows = _disk_rows(pieces, x, margins, leg_bow, extent)
        disk_rows = np.zeros((len(DISK_ROW_COLUMNS), len(disks), len(d)))
        disk_rows[:, np.searchsorted(disks, disk_piece), rows.leg] = np.stack(
            [rows.center[:, 0], rows.center[:, 1],
             rows.radius + IPOPT_CLEARANCE_RTOL * extent, rows.bow, rows.side,
             np.ones(len(rows.leg))])
        far[disk_piece, rows.leg] = True
        normals[far] = 0.0
        offsets = np.where(far, -extent, offsets + IPOPT_CLEARANCE_RTOL * extent)
        bow = np.where(far, 0.0, leg_bow[None, :])  # (P, n)
        params["disks"] = disk_rows.reshape(len(DISK_ROW_COLUMNS), -1)
        # per piece: the row of each interior vertex for its earlier, then its later leg
        row_n = np.stack([normals[:, :-1], normals[:, 1:]], axis=1).reshape(-1, 2)
        row_h = np.stack([offsets[:, :-1], offsets[:, 1:]], axis=1).ravel()
        row_b = np.stack([bow[:, :-1], bow[:, 1:]], axis=1).ravel()
    else:
        row_n, row_h, row_b = np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    params.update(normals=row_n, offsets=row_h, bows=row_b)
    return solve_casadi(problem, nlp.legs, len(pieces), z0, params, lower, upper,
                        options.max_iterations)


def _wind_model(problem: Problem, x: NDArray[np.float64], extent: float
                ) -> NDArray[np.float64]:
    """The wind's second-order expansion about the midpoints of the chain ``x`` (K, 2):
    shape (K - 1, 14), columns as ``collocation.WIND_MODEL_COLUMNS``."""
    mid = 0.5 * (x[:-1] + x[1:])
    jacobian = wind_jacobian(problem.wind, mid, extent)
    return np.column_stack([problem.wind(mid), jacobian.reshape(len(mid), 4), mid,
                            _wind_hessian(problem, mid, extent)])


def _model_chain_cost(problem: Problem, x: NDArray[np.float64], model: NDArray[np.float64]
                      ) -> float:
    """Eq. 10 cost of the chain ``x`` (K, 2) in the wind model ``model`` (K - 1, 14) of
    :func:`_wind_model` (each leg in its own expansion): what the NLP predicts."""
    from .collocation import expanded_wind

    mid = 0.5 * (x[:-1] + x[1:])
    wind = np.column_stack(expanded_wind(model.T, mid[:, 0], mid[:, 1]))
    d = np.diff(x, axis=0)
    keep = np.any(d != 0, axis=1)
    if not np.any(keep):
        return 0.0
    sol = solve_segments_unchecked(d[keep], wind[keep], problem.control, problem.cost, mid[keep])
    return float(np.sum(sol.cost))


def _wind_hessian(problem: Problem, points: NDArray[np.float64], extent: float
                  ) -> NDArray[np.float64]:
    """``H[i, j, k] = d2w_i / dx_j dx_k`` at ``points`` (E, 2), as (E, 6): ``H_000, H_001,
    H_011, H_100, H_101, H_111`` (collocation.WIND_MODEL_COLUMNS); central differences of
    :func:`~windgraph.refine.chain.wind_jacobian` (step ``WIND_HESSIAN_RTOL`` extents),
    symmetrised; zero for a rigid motion."""
    h = WIND_HESSIAN_RTOL * extent
    shifts = np.array([[h, 0.0], [0.0, h]])
    dj = [(wind_jacobian(problem.wind, points + e, extent)
           - wind_jacobian(problem.wind, points - e, extent)) / (2.0 * h) for e in shifts]
    # dj[k][:, i, j] = d(J_ij) / dx_k
    mixed = [0.5 * (dj[1][:, i, 0] + dj[0][:, i, 1]) for i in (0, 1)]
    return np.column_stack([dj[0][:, 0, 0], mixed[0], dj[1][:, 0, 1],
                            dj[0][:, 1, 0], mixed[1], dj[1][:, 1, 1]])


def _wind_model_solves(problem: Problem, pieces: list[ConvexPiece], x, nlp: ChainNLP, z0,
                       lower, upper, options: RefineOptions, extent: float, center,
                       prune: float):
    """IPOPT on a wind CasADi cannot express: a sequence of NLPs, each with the wind
    expanded to second order about the last accepted chain (its value, gradient and
    second derivatives at each leg's midpoint) and its vertices kept within a trust region
    (a box of half-width ``radius``, in extents) around it. The rows stay those of the
    level's start ``x``, as for a symbolic wind (:func:`_solve_level` re-takes them): rows
    re-taken at each accepted chain, their bows and clearance included, made that chain
    infeasible for its own next NLP, and every later step 2 % dearer until the region
    collapsed (10 wasted NLPs a level round a polygon).

    A solution is accepted when its eq. 10 chain cost, in the true wind, is lower and it
    is clear. The region quarters after a rejected or failed solve, and after an accepted
    one that gained less than a quarter of what the model predicted
    (:func:`_model_chain_cost`); it doubles after one that gained more than three
    quarters of it with a step reaching half the region or more. It stops when a step
    gains less than
    :data:`WIND_MODEL_RTOL` of the cost (or a solve ends clear and within that fraction
    of the chain's cost without lowering it: the chain is stationary), moves no vertex
    farther than :data:`WIND_MODEL_STEP_RTOL` extents, or after
    :data:`MAX_WIND_MODEL_SOLVES`. At its fixed point the wind and its gradient are the
    true ones at every midpoint; in a strongly non-linear wind the cap can end the level
    before it (the chain is then the last accepted one: clear, and cheaper than the
    start). Returns ``(z, failure reason or None, iterations)``: a failure only when no
    solve converged.
    """
    n_free = 2 * (nlp.legs - 1)
    wind, control, cost = problem.wind, problem.control, problem.cost
    z, chain, value = z0, x, chain_cost(x, wind, control, cost)
    radius = WIND_MODEL_RADIUS_LEGS * float(np.max(np.hypot(*np.diff(x, axis=0).T))) / extent
    iterations, converged, reason = 0, False, None
    for _ in range(MAX_WIND_MODEL_SOLVES):
        lo, up = lower.copy(), upper.copy()
        lo[:n_free] = np.maximum(lower[:n_free], z[:n_free] - radius)
        up[:n_free] = np.minimum(upper[:n_free], z[:n_free] + radius)
        model = _wind_model(problem, chain, extent)
        out = _ipopt(problem, pieces, x, nlp, z, lo, up, options, extent, center, prune,
                     model=model)
        iterations += out.iterations
        candidate = nlp.vertices(np.clip(out.z, lower, upper))
        new_value = chain_cost(candidate, wind, control, cost)
        if not out.converged:
            reason = reason or _failure(out)
        else:
            converged = True
        gain = value - new_value
        if out.converged and gain > 0 and _clear(problem, candidate):
            step = float(np.max(np.abs(out.z[:n_free] - z[:n_free]), initial=0.0))
            predicted = value - _model_chain_cost(problem, candidate, model)
            z, chain, value = np.clip(out.z, lower, upper), candidate, new_value
            if gain <= WIND_MODEL_RTOL * value or step <= WIND_MODEL_STEP_RTOL:
                break
            if gain < 0.25 * predicted:  # the model overpromised: a smaller region
                radius *= 0.25
            elif gain > 0.75 * predicted and step >= 0.5 * radius:
                radius *= 2.0
        elif out.converged and 0 <= -gain <= WIND_MODEL_RTOL * value:
            break  # the model's optimum is (nearly) this chain: stationary
        else:
            radius *= 0.25
            if radius <= WIND_MODEL_STEP_RTOL:
                break
    if not converged:
        return z0, reason or RefineReason.SOLVER_FAILED, iterations
    return z, None, iterations


def _durations(problem: Problem, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. 10 durations of the chain's legs (n,); a leg with none gets its length over
    the largest airspeed (an infeasible start the NLP repairs)."""
    d = np.diff(x, axis=0)
    mid = 0.5 * (x[:-1] + x[1:])
    sol = solve_segments_unchecked(d, problem.wind(mid), problem.control, problem.cost, mid)
    fallback = np.hypot(d[:, 0], d[:, 1]) / problem.control.max_speed
    return np.where(np.isfinite(sol.duration), sol.duration, fallback)


def optimise_chain(problem: Problem, pieces: list[ConvexPiece], seed: NDArray[np.float64],
                   options: RefineOptions, backend: str = "slsqp", *,
                   resume: ChainResult | None = None,
                   max_levels: int | None = None,
                   turn_cap: float | None = None,
                   ceiling: float = math.inf) -> ChainResult:
    """Coarse-to-fine chain optimisation from the polyline ``seed`` (K, 2).

    ``seed`` must stay clear (see :func:`_clear`); its ends are kept exactly. BLAS runs
    on one thread meanwhile (``threadpoolctl``, when installed).

    ``resume``: a result of this function (for the same seed) to go on from, at twice its
    legs; ``max_levels``: stop after that many levels (``None``: as the options say);
    ``turn_cap``: bound every leg's duration so that the wind's gradient turns it by at
    most that many radians (see :data:`LEG_TURN_CAP`); ``ceiling``: stop after the first
    level that costs more.
    """
    controller = _blas_controller()
    if controller is None:  # pragma: no cover - optional
        return _optimise_chain(problem, pieces, seed, options, backend, resume, max_levels,
                               turn_cap, ceiling)
    with controller.limit(limits=1, user_api="blas"):
        return _optimise_chain(problem, pieces, seed, options, backend, resume, max_levels,
                               turn_cap, ceiling)


def level_solvers(problem: Problem, backend: str, after: str | None = None,
                  beyond: bool = False) -> tuple[str, ...]:
    """The solvers that optimise a level, in turn until one succeeds: ``backend``'s
    (``"casadi"``: IPOPT, then SLSQP; ``"slsqp"``: SLSQP alone).

    A wind CasADi cannot express (gridded data, a Python function) enters the IPOPT NLP
    expanded to second order about the chain (:func:`_wind_model_solves`), which then
    takes several NLPs a level. For fuel that is worth it: SLSQP alone meets its
    iteration limit on fuel chains in such winds (the paper's fuel fleet at s = 4 in its
    rotation given as a grid: 4 of the 16 pairs fell back to the graph path, and the
    assignment cost 5 % more than the optimal one; expanded, every pair is refined, the
    assigned ones within 0.009 % of the optimum). For time SLSQP refines most of them (the
    same fleet's time pairs within 0.003 %), and the expanded NLPs were far slower where
    they redid its failed finer levels on rough data with many barrier pieces
    (``examples/mission``, 51 pieces: 6 levels, 88 NLPs, 165 s, for 0.02 % on one UAV's
    cost): a failed finer level keeps the level before. They redo a failed first level
    only (``after`` is ``None``: no level before), whose failure would keep the graph
    path, and lead the levels after one they solved (``after="casadi"``, the solver of the
    level before): in a bilinear sine wind (a Python function
    interpolating gridded data) SLSQP met its iteration limit at every level, and the
    pair kept the graph path, 17.79 against 14.74 so (on ``examples/mission``: 6
    first levels redone, 138 s instead of 51 s, the flown total 0.2 % lower). IPOPT
    alone solves the levels beyond ``max_segments`` (``beyond``: a chain whose legs do
    not resolve the wind, :func:`segment_cap`), where SLSQP's dense steps are too slow: a
    level IPOPT fails there ends the chain at the level before, split.
    """
    if backend != "casadi":
        return ("slsqp",)
    from .collocation import symbolic_wind

    if beyond:  # not SLSQP: at 128 to 512 legs it ran for minutes where IPOPT failed
        return ("casadi",)
    if symbolic_wind(problem.wind) or not isinstance(problem.cost, TimeCost):
        return ("casadi", "slsqp")
    if after is None:
        return ("slsqp", "casadi")
    return ("casadi", "slsqp") if after == "casadi" else ("slsqp",)


def prepare_process(problem: Problem) -> None:
    """Load, once per process, what the chain optimisations of ``problem`` load on first
    use: threadpoolctl's view of the BLAS libraries (:func:`_blas_controller`) and, for a
    cost other than time, scipy's root finder (:func:`split_along_flow`). The pool of
    :mod:`~windgraph.refine.pool` calls it before its workers fork, so that they inherit
    both instead of each loading them on every call (about 40 ms each)."""
    _blas_controller()
    if not isinstance(problem.cost, TimeCost):
        import scipy.optimize.elementwise  # noqa: F401


@functools.cache
def _blas_controller():
    """threadpoolctl's view of the loaded BLAS libraries, found once per process (a fresh
    ``threadpool_limits`` scans the process's libraries on every call); ``None`` without
    threadpoolctl."""
    return None if ThreadpoolController is None else ThreadpoolController()


def _optimise_chain(problem: Problem, pieces: list[ConvexPiece], seed: NDArray[np.float64],
                    options: RefineOptions, backend: str, resume: ChainResult | None,
                    max_levels: int | None, turn_cap: float | None = None,
                    ceiling: float = math.inf) -> ChainResult:
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    center = bounds.mean(axis=1)
    floor = resolve_floor(problem)
    if resume is None:
        legs = options.initial_segments
        while legs < len(seed) - 1:  # sizes n_0 2^l only: one NLP build per size
            legs *= 2
        x = subdivide(seed, legs)
        levels: list[tuple[int, float]] = []
        iterations = 0
        previous = np.inf
        solved: NDArray[np.float64] | None = None  # the last level's chain
    else:
        levels = list(resume.levels)
        iterations = resume.iterations
        if 2 * (len(resume.vertices) - 1) > segment_cap(levels, options, backend, floor):
            return resume
        x, previous = _next_start(problem, resume.vertices), resume.cost
        solved = resume.vertices
    limit = np.inf if max_levels is None else max_levels + len(levels)
    solvers = [] if resume is None else list(resume.solvers)  # of each level
    while True:
        x_level = x
        # the next redoes a level the one before failed, from its start or, where it is
        # better, the failed solve's last iterate (_redo_start)
        for turn, level_backend in enumerate(level_solvers(
                problem, backend, solvers[-1] if solvers else None,
                beyond=bool(levels) and (len(x) - 1 > options.max_segments))):
            x, value, outcome, reason, nit = _solve_level(problem, pieces, x, options,
                                                          extent, center, level_backend,
                                                          turn_cap, redo=turn > 0)
            iterations += nit
            if outcome is not _Outcome.FAILED:
                break
        if outcome is _Outcome.FAILED:
            if solved is not None:
                # a finer level failed: the chain stops at the coarser level, split, and
                # costed at the finer resolution. The split's cost is the honest one: a
                # coarse chain in a strongly varying wind prices long legs by their
                # midpoint winds (a sine wind's 32-leg fuel chain: 4.53, split 20.2,
                # flown 21.0). Which split is cheapest there depends on the chain: the
                # cheapest of the failed level's start and the plain splits (the split
                # along the flights only where respread changed the chain: else it is
                # the start); one dearer than the seed makes the pair fall back.
                splits = [x_level, split(solved)]
                if respread(problem, solved) is not solved:
                    splits.append(split_along_flow(problem, solved))
                costs = [chain_cost(c, problem.wind, problem.control, problem.cost)
                         for c in splits]
                best = int(np.argmin(costs))
                return ChainResult(splits[best], costs[best], None, tuple(levels),
                                   iterations, reason, tuple(solvers))
            return ChainResult(seed, chain_cost(seed, problem.wind, problem.control,
                                                problem.cost), reason, tuple(levels),
                               iterations)
        legs = len(x) - 1
        levels.append((legs, value))
        solved = x
        solvers.append(level_backend)
        if self_converged(previous, levels, options, backend, floor) or len(
                levels) >= limit or value > ceiling:
            break
        previous = value
        x = _next_start(problem, x)
    return ChainResult(x, value, None, tuple(levels), iterations, None, tuple(solvers))

"""The chain's NLP solved by IPOPT through CasADi (``RefineOptions(method="casadi")``).

The NLP of :mod:`windgraph.refine.nlp` is a direct collocation of ``p' = w(p) + u``
with a piecewise-constant control, the implicit midpoint rule and free step lengths
(free final time): ``p_{k+1} - p_k = T_k (w((p_k + p_{k+1}) / 2) + u_k)``, ``u_k in
Omega_u``, with ``u_k T_k = v_k`` eliminated. CasADi builds it symbolically (exact
sparse first and second derivatives) and IPOPT solves it; the solver is built once per
problem and number of legs, with the ends and the no-crossing rows as parameters (a row
of a far piece gets a zero normal and a negative offset: it never binds).

Fuel: a leg's cost ``||v_k||`` is written in the wind's frame, ``v = a w^ + c w^_perp``.
The first solve costs it as ``|a| + |c|`` (non-negative split parts: smooth, linear, and
exact where the duration is free, ``a = 0``, the drift time, or the leg is a pure drift,
``c = 0``: the legs of fuel-optimal paths). Where the control set binds, neither is zero
and ``|a| + |c|`` overstates the cost, which bends the optimum (1.3 % on a uniform-wind
case). When the first solution has such legs (:data:`EXACT_GAP_RTOL`), a second solve
from it costs every leg but the drifts exactly, ``sqrt(a^2 + c^2)`` (a parameter per leg
selects the form; the norm is smooth away from ``v = 0``, which the drifts,
:data:`DRIFT_RTOL`, keep away from). Costing only the legs that were wrong at the first
solution is not enough: legs priced right there can bind nearer the optimum (0.36 % short
on a formula wind).

A leg passing a circle side-on near it is kept clear by its line's distance from the
centre (a row per circle and leg, :data:`DISK_ROW_COLUMNS`; see
:func:`~windgraph.refine.constraints.passing_legs`) instead of the tangent line's two
rows, which would lock it where it touches.

The wind is the NLP's own where CasADi can express it: a rigid motion
(``WindField.rigid_motion()``: the uniform and the rotation winds) or a formula the wind
evaluates on other number types (``evaluate_with(functions, x1, x2)``, as
:class:`~windgraph.model.wind.ExpressionWind` does, here on CasADi symbols). Another wind
(gridded data, a Python function) enters it expanded to second order about a chain, leg
by leg (:data:`WIND_MODEL_COLUMNS`): the caller solves a sequence of such NLPs, each about
the last one's chain, within a trust region (``solver._wind_model_solves``); at its fixed
point the wind and its gradient are the true ones at every midpoint, so the optimality
conditions are the true problem's.
Needs the ``refine`` extra (``pip install windgraph[refine]``).
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..model.barriers import Circle
from ..model.controls import axis_limits_of, radial_limit_of
from ..model.costs import TimeCost
from ..model.problem import Problem
from ..model.wind import WindField, formula_of, rigid_motion_of

#: IPOPT return statuses that count as converged.
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: IPOPT's convergence tolerance (on the scaled NLP).
IPOPT_TOL = 1e-8
#: Fuel: a leg whose ``|a| + |c|`` exceeds ``||v||`` by more than this fraction of the
#: chain's cost calls for the second solve (see the module docstring).
EXACT_GAP_RTOL = 1e-6
#: Fuel: in a uniform wind slower than this fraction of the domain's extent per unit
#: time, a leg's parts are taken along the axes instead of the wind's frame (which has no
#: direction there).
CALM_RTOL = 1e-8
#: Fuel: in the second solve, legs whose ``||v||`` is below this fraction of the mean
#: leg's keep the ``|a| + |c|`` costing (drifts: the norm is not smooth at 0).
DRIFT_RTOL = 1e-3
#: Fuel, exactly costed legs: ``sqrt(a^2 + c^2 + delta^2) - delta`` with this ``delta``
#: (parts scaled by the domain's extent), which keeps the norm differentiable should a
#: leg's parts both vanish.
EXACT_SMOOTHING = 1e-9
#: A wind CasADi cannot express (a gridded wind, a Python function) enters the NLP
#: as its second-order model about a point of each leg: ``w_i(m) = w0_i + J_ij dm_j +
#: H_ijk dm_j dm_k / 2``, ``dm = m - m0``, ``J[i, j] = dw_i / dx_j``, ``H[i, j, k] =
#: d2w_i / dx_j dx_k``; the columns of ``params["wind"]`` (legs, 14) of
#: :func:`solve_casadi`.
WIND_MODEL_COLUMNS = ("w0_x", "w0_y", "J_00", "J_01", "J_10", "J_11", "m0_x", "m0_y",
                      "H_000", "H_001", "H_011", "H_100", "H_101", "H_111")

#: The columns of ``params["disks"]`` of :func:`solve_casadi` (each (disks * legs,),
#: ordered disk by disk, leg by leg): a disk's centre and radius (length units, the
#: radius with the clearance the rows keep), the leg's streamline bow (as
#: :class:`~windgraph.refine.nlp.SideRows`' ``bow``), the side the leg keeps the centre
#: on (+1: left), and whether the row is on (1: the leg passes the disk side-on, see
#: :func:`~windgraph.refine.constraints.passing_legs`; 0: it never binds).
DISK_ROW_COLUMNS = ("center_x", "center_y", "radius", "bow", "side", "on")

_SOLVERS: weakref.WeakKeyDictionary[Problem, dict[tuple[int, int, int], Any]] = (
    weakref.WeakKeyDictionary())
#: The solvers with the disk rows, by the same keys: built where a solve has a leg
#: passing a circle (the rows, even turned off, make each IPOPT iteration about twice
#: as dear and change its path, so a solve without such a leg uses the solver without).
_DISK_SOLVERS: weakref.WeakKeyDictionary[Problem, dict[tuple[int, int, int], Any]] = (
    weakref.WeakKeyDictionary())


def disk_count(problem: Problem) -> int:
    """The problem's circle barriers: each has a disk row per leg in the chain NLP."""
    return sum(isinstance(barrier, Circle) for barrier in problem.barriers)


def casadi_available() -> bool:
    """Whether CasADi (the ``refine`` extra) can be imported."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _import_casadi():
    try:
        import casadi
    except ImportError:
        raise WindgraphError("refine option method: 'casadi' needs CasADi; install the "
                             "refine extra (pip install 'windgraph[refine]')") from None
    return casadi


def casadi_wind(wind: WindField, m):
    """The wind at the CasADi points ``m`` (an (E, 2) symbol), as (E, 2); or ``None``."""
    ca = _import_casadi()
    motion = rigid_motion_of(wind)
    if motion is not None:  # w = omega (x2, -x1) + drift, with no zero terms (so the
        # uniform and the rotation winds build the very expressions they always did)
        omega = float(motion.omega)
        drift = np.asarray(motion.drift, dtype=float)
        if omega == 0.0:
            return ca.repmat(ca.DM(drift).T, m.shape[0], 1)
        spin = ca.horzcat(omega * m[:, 1], -omega * m[:, 0])
        return spin if not np.any(drift) else spin + ca.repmat(ca.DM(drift).T, m.shape[0], 1)
    evaluate_with = formula_of(wind)
    if evaluate_with is not None:
        functions = {
            "sin": ca.sin, "cos": ca.cos, "tan": ca.tan, "arcsin": ca.asin, "arccos": ca.acos,
            "arctan": ca.atan, "arctan2": ca.atan2, "sinh": ca.sinh, "cosh": ca.cosh,
            "tanh": ca.tanh, "exp": ca.exp, "log": ca.log, "log10": ca.log10,
            "sqrt": ca.sqrt, "abs": ca.fabs, "hypot": lambda a, b: ca.sqrt(a * a + b * b),
            "minimum": ca.fmin, "maximum": ca.fmax, "sign": ca.sign, "floor": ca.floor,
            "ceil": ca.ceil,
        }  # fmt: skip
        cols = []
        for value in evaluate_with(functions, m[:, 0], m[:, 1]):
            cols.append(value if not isinstance(value, float) else
                        ca.DM.ones(m.shape[0], 1) * value)
        return ca.horzcat(*cols)
    return None


def expanded_wind(columns, x1, x2):
    """The wind model of :data:`WIND_MODEL_COLUMNS` at the points ``(x1, x2)``: ``(w_1,
    w_2)``, each of the points' shape. ``columns`` holds the 14 columns, each a point's
    (per leg); plain arithmetic, so numpy arrays and CasADi symbols alike."""
    w0x, w0y, j00, j01, j10, j11, m0x, m0y, h000, h001, h011, h100, h101, h111 = columns
    dx, dy = x1 - m0x, x2 - m0y
    return (w0x + j00 * dx + j01 * dy + 0.5 * (h000 * dx * dx + h011 * dy * dy)
            + h001 * dx * dy,
            w0y + j10 * dx + j11 * dy + 0.5 * (h100 * dx * dx + h111 * dy * dy)
            + h101 * dx * dy)


def symbolic_wind(wind: WindField) -> bool:
    """Whether the chain NLP has ``wind`` itself (:func:`casadi_wind`); else it has the
    wind's second-order expansion about a chain (:data:`WIND_MODEL_COLUMNS`)."""
    return rigid_motion_of(wind) is not None or formula_of(wind) is not None


def _calm(problem: Problem) -> bool:
    """Whether the wind is uniform and slower than :data:`CALM_RTOL` of the domain's
    extent per unit time (a wind that has no direction for the fuel NLP's frame)."""
    motion = rigid_motion_of(problem.wind)
    return (motion is not None and motion.omega == 0.0
            and float(np.hypot(*np.asarray(motion.drift, dtype=float)))
            <= CALM_RTOL * problem.grid.extent)


def _build(problem: Problem, legs: int, n_pieces: int, max_iterations: int,
           disks: bool = False):
    """The IPOPT solver of the chain NLP with ``legs`` legs and ``n_pieces`` pieces, and
    with ``disks`` the disk rows of the problem's circles."""
    ca = _import_casadi()
    n_inner = legs - 1
    z = ca.SX.sym("z", 2 * n_inner + legs)
    # parameters: start, target (2 each), centre (2), extent, t_scale, eps, max_leg, the
    # rows' normals (n_inner * 2 * P, 2), offsets and bows (n_inner * 2 * P each), the
    # disk rows' columns (DISK_ROW_COLUMNS, each disks * legs), then for a wind CasADi
    # cannot express its expansion (legs, 14), and for fuel which legs are costed
    # exactly (legs)
    n_rows = n_inner * 2 * n_pieces
    n_disks = disk_count(problem) if disks else 0
    n_disk_rows = n_disks * legs
    fuel = not isinstance(problem.cost, TimeCost)
    modelled = not symbolic_wind(problem.wind)
    n_model = len(WIND_MODEL_COLUMNS) * legs if modelled else 0
    disks_at = 10 + 4 * n_rows
    model_at = disks_at + len(DISK_ROW_COLUMNS) * n_disk_rows
    par = ca.SX.sym("p", model_at + n_model + (legs if fuel else 0))
    start, target, center = par[0:2].T, par[2:4].T, par[4:6].T
    extent, t_scale, eps, max_leg = par[6], par[7], par[8], par[9]
    inner = ca.reshape(z[: 2 * n_inner], 2, n_inner).T * extent + ca.repmat(center, n_inner, 1)
    x = ca.vertcat(start, inner, target)  # (legs + 1, 2)
    t = z[2 * n_inner:] * t_scale
    d = x[1:, :] - x[:-1, :]
    m = 0.5 * (x[1:, :] + x[:-1, :])
    if modelled:  # each leg about its own point m0
        columns = [par[model_at + k * legs: model_at + (k + 1) * legs]
                   for k in range(len(WIND_MODEL_COLUMNS))]
        w = ca.horzcat(*expanded_wind(columns, m[:, 0], m[:, 1]))
    else:
        w = casadi_wind(problem.wind, m)
    v = d - w * ca.repmat(t, 1, 2)
    split = []
    along = cross = None
    if not fuel:
        f = ca.sum1(t)
        z_all = z
    else:
        # fuel: ||v|| in the wind's frame, v = a w^ + c w^_perp, a = a+ - a-, c = c+ - c-
        # (non-negative unknowns), costed as |a| + |c| or, where the leg's parameter
        # says so, exactly (see the module docstring)
        if _calm(problem):
            # no wind: the parts along the axes (the wind's frame below shrinks to nothing
            # there: a = c = 0 costed every leg 0, and IPOPT stopped wherever it began; a
            # fuel path round a circle in no wind kept its seed, 0.29 % above the optimum)
            along, cross = v[:, 0] / extent, -v[:, 1] / extent
        else:
            speed = ca.sqrt(ca.sum2(w * w) + (1e-12 * extent) ** 2)
            along = (v[:, 0] * w[:, 0] + v[:, 1] * w[:, 1]) / speed / extent
            cross = (v[:, 0] * w[:, 1] - v[:, 1] * w[:, 0]) / speed / extent
        parts = ca.SX.sym("s", 4 * legs)
        ap, am = parts[0:legs], parts[legs:2 * legs]
        cp, cm = parts[2 * legs:3 * legs], parts[3 * legs:4 * legs]
        exact = par[model_at + n_model:]
        norm = ca.sqrt((ap + am) ** 2 + (cp + cm) ** 2 + EXACT_SMOOTHING**2) - EXACT_SMOOTHING
        f = ca.sum1((1 - exact) * (ap + am + cp + cm) + exact * norm)
        split = [along - ap + am, cross - cp + cm]
        z_all = ca.vertcat(z, parts)
        del eps
    umax = axis_limits_of(problem.control)
    if umax is not None:  # a box
        ut = ca.horzcat(float(umax[0]) * t, float(umax[1]) * t)
        g_control = ca.vec(ca.horzcat(ut - v, ut + v)) / extent
    else:  # a disk (refine_path admits box and disk only)
        speed = cast(float, radial_limit_of(problem.control))
        g_control = (speed**2 * t * t - ca.sum2(v * v)) / extent**2
    g_legs = (max_leg**2 - ca.sum2(d * d)) / extent**2  # legs no longer than max_leg
    g = [g_control, g_legs, *split]
    if n_rows:
        normals = ca.reshape(par[10: 10 + 2 * n_rows], 2, n_rows).T
        offsets = par[10 + 2 * n_rows: 10 + 3 * n_rows]
        bows = par[10 + 3 * n_rows: 10 + 4 * n_rows]
        vert = ca.repmat(inner, 2 * n_pieces, 1)  # rows ordered (piece, copy, vertex)
        dd = ca.sum2(d * d)  # (legs, 1)
        leg_sq = ca.repmat(ca.vertcat(dd[0:n_inner], dd[1:legs]), n_pieces, 1)
        g.append((ca.sum2(normals * vert) - offsets - bows * leg_sq) / extent)
    if n_disk_rows:  # legs passing a disk side-on: kept off it by their lines' distance
        cx, cy, radius, bow, side, on = (
            par[disks_at + k * n_disk_rows: disks_at + (k + 1) * n_disk_rows]
            for k in range(len(DISK_ROW_COLUMNS)))
        p0, dk = ca.repmat(x[:-1, :], n_disks, 1), ca.repmat(d, n_disks, 1)  # (disk, leg)
        dk_sq = ca.sum2(dk * dk)
        turn = dk[:, 0] * (cy - p0[:, 1]) - dk[:, 1] * (cx - p0[:, 0])  # d x (c - p)
        reach = side * turn - (radius + bow * dk_sq) * ca.sqrt(dk_sq + (1e-12 * extent) ** 2)
        g.append(on * reach / extent**2 + (1 - on) / extent)  # off: 1 / extent >= 0
    # an unbounded-above row of a far piece: normal 0, offset -1 -> 1 / extent >= 0
    nlp = {"x": z_all, "p": par, "f": f, "g": ca.vertcat(*g)}
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": IPOPT_TOL, "ipopt.max_iter": int(max_iterations),
            "ipopt.bound_relax_factor": 0.0, "ipopt.mu_strategy": "adaptive",
            "ipopt.constr_viol_tol": 1e-10}
    n_split = 2 * legs if split else 0
    n_control = g_control.shape[0] + legs  # the control set's rows and the legs' rows
    parts_at = (ca.Function("parts_at", [z, par], [ca.vertcat(along, cross)]) if split
                else None)
    return (ca.nlpsol("refine_chain", "ipopt", nlp, opts), n_control, n_split,
            n_rows + n_disk_rows, parts_at)


def build_solvers(problem: Problem, sizes: Iterable[tuple[int, int]],
                  max_iterations: int, disks: bool = False) -> None:
    """Build (once per problem) the solvers of the chain NLP for each ``(legs, pieces)``
    of ``sizes`` (the chain's legs and the convex pieces with rows); with ``disks``,
    those with the disk rows (:data:`_DISK_SOLVERS`).

    :func:`solve_casadi` builds what it needs when first asked; building beforehand lets
    worker processes forked afterwards inherit the solvers instead of each building its
    own on every :func:`~windgraph.refine.refine_pairs` call (30 to 90 ms a solver).
    """
    per_problem = (_DISK_SOLVERS if disks else _SOLVERS).setdefault(problem, {})
    for legs, n_pieces in sizes:
        key = (legs, n_pieces, max_iterations)
        if key not in per_problem:
            per_problem[key] = _build(problem, legs, n_pieces, max_iterations, disks)


def built_sizes(problem: Problem) -> frozenset[tuple[int, int, int]]:
    """``(legs, pieces, max_iterations)`` of every solver this process holds for
    ``problem`` (built here, or inherited from the process that forked this one)."""
    return frozenset(_SOLVERS.get(problem, ()))


@dataclass(frozen=True)
class CasadiSolve:
    """One IPOPT solve: the scaled unknowns, whether it converged, IPOPT's status."""

    z: NDArray[np.float64]
    converged: bool
    iteration_limit: bool
    iterations: int
    status: str


def solve_casadi(problem: Problem, legs: int, n_pieces: int, z0: NDArray[np.float64],
                 params: dict[str, Any], lower: NDArray[np.float64],
                 upper: NDArray[np.float64], max_iterations: int) -> CasadiSolve:
    """Solve the chain NLP with IPOPT from ``z0``.

    ``params`` holds ``start``, ``target``, ``center`` (2,), ``extent``, ``t_scale``,
    ``eps``, ``max_leg`` and ``normals`` (R, 2), ``offsets`` (R,), ``bows`` (R,) of the
    no-crossing rows (:class:`~windgraph.refine.nlp.SideRows`), ordered as
    (copy 0 of vertex 1 .. n - 1, piece 0), ..., the copies being each vertex's earlier
    and later leg; for a problem with circles, ``disks`` (6, circles * legs): the disk
    rows' columns (:data:`DISK_ROW_COLUMNS`; none on: the solver without them); and,
    for a wind that is not :func:`symbolic_wind`, ``wind`` (legs, 14): its second-order
    expansion about a point of each leg (:data:`WIND_MODEL_COLUMNS`).
    """
    disks = np.asarray(params.get("disks", np.zeros((len(DISK_ROW_COLUMNS), 0))),
                       dtype=float)
    with_disks = bool(disks.size and np.any(disks[DISK_ROW_COLUMNS.index("on")]))
    if not with_disks:
        disks = disks[:, :0]
    build_solvers(problem, ((legs, n_pieces),), max_iterations, disks=with_disks)
    solver, n_control, n_split, n_rows, parts_at = (_DISK_SOLVERS if with_disks else _SOLVERS
                                                    )[problem][(legs, n_pieces, max_iterations)]
    model = [] if symbolic_wind(problem.wind) else [np.asarray(params["wind"]).T.ravel()]
    p = np.concatenate([params["start"], params["target"], params["center"],
                        [params["extent"], params["t_scale"], params["eps"],
                         params["max_leg"]],
                        params["normals"].ravel(), params["offsets"], params["bows"],
                        disks.ravel(), *model])
    lbg = np.concatenate([np.zeros(n_control), np.zeros(n_split), np.zeros(n_rows)])
    ubg = np.concatenate([np.full(n_control, np.inf), np.zeros(n_split),
                          np.full(n_rows, np.inf)])
    if parts_at is None:  # time
        out = solver(x0=z0, p=p, lbx=lower, ubx=upper, lbg=lbg, ubg=ubg)
        return _outcome(solver, np.asarray(out["x"]).ravel(), 0)
    # fuel: the split parts start at |a|, |c|; every leg is costed |a| + |c| first
    p = np.concatenate([p, np.zeros(legs)])
    a, c = _parts(parts_at, z0, p)
    z0 = np.concatenate([z0, np.maximum(a, 0), np.maximum(-a, 0), np.maximum(c, 0),
                         np.maximum(-c, 0)])
    lower = np.concatenate([lower, np.zeros(4 * legs)])
    upper = np.concatenate([upper, np.full(4 * legs, np.inf)])
    out = solver(x0=z0, p=p, lbx=lower, ubx=upper, lbg=lbg, ubg=ubg)
    first = _outcome(solver, np.asarray(out["x"]).ravel()[: -4 * legs], 0)
    if not first.converged:
        return first
    a, c = _parts(parts_at, first.z, p)
    norm = np.hypot(a, c)
    gap = np.abs(a) + np.abs(c) - norm  # what |a| + |c| overstates, per leg
    if not np.any(gap > EXACT_GAP_RTOL * float(np.sum(norm))):
        return first
    # every leg but the (near) drifts costed exactly, from the first solution
    p[-legs:] = norm > DRIFT_RTOL * float(np.mean(norm))
    out = solver(x0=out["x"], p=p, lbx=lower, ubx=upper, lbg=lbg, ubg=ubg)
    second = _outcome(solver, np.asarray(out["x"]).ravel()[: -4 * legs], first.iterations)
    return second if second.converged else replace(first, iterations=second.iterations)


def _parts(parts_at, z: NDArray[np.float64], p: NDArray[np.float64]
           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The fuel NLP's ``a``, ``c`` (legs,) each: ``v`` along and across the wind (scaled)."""
    ac = np.asarray(parts_at(z, p)).ravel()
    return ac[: len(ac) // 2], ac[len(ac) // 2:]


def _outcome(solver, z: NDArray[np.float64], iterations: int) -> CasadiSolve:
    """The solve ``solver`` just made, ending at ``z`` (the unknowns without the fuel
    parts), after ``iterations`` of earlier solves."""
    stats = solver.stats()
    status = str(stats.get("return_status", ""))
    return CasadiSolve(z, status in _CONVERGED, status == "Maximum_Iterations_Exceeded",
                       iterations + int(stats.get("iter_count", 0)), status)

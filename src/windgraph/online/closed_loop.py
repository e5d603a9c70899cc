"""The closed loop, written once: one guidance step and one integration step per ``dt``.

The loop's functions below call a few scalar *physics* functions (``phys_wind``, eq. 10's
``phys_duration``, ``phys_depth``, ``phys_blocked``, ``phys_hover_ok``, ``phys_running``,
``phys_has_barriers``) by global name. They are bound twice:

* plain Python (:data:`fly_python`, this module's own functions): physics that call the
  :class:`~windgraph.model.problem.Problem`'s own objects, so any wind, control set, cost
  or barrier the library accepts flies the algorithm;
* compiled (:mod:`windgraph._compiled.flight`, through :func:`bind`): copies of the same
  functions compiled by numba, with physics read from a problem packed into arrays
  (built-in wind, control, cost and barrier kinds).

The algorithm (see :mod:`windgraph.online.simulation` for the integration scheme and
:mod:`windgraph.online.guidance` for the law) is, for each UAV and each step:

1. aim point: the roadmap guidance's (nearest node, next hop, waypoint hold,
   barrier-aware switch, cell-corner fallback, straight final approach), or, for a UAV
   given a :class:`~windgraph.online.reference.Reference`, its current waypoint;
2. control: eq. 10 from the position to the aim point with the wind at their midpoint
   (or ``u = -w(p)`` while holding at a reference waypoint);
3. RK2 step with the control held; arrival on the step's chord (interpolated);
   waypoint switches of a reference on the chord too; intrusion checks.

Every argument is one of a few packed structures (:class:`Guide`, :class:`FleetArrays`,
:class:`Stepping`, :class:`Outcome`) plus the physics data, so the two bindings and
their callers share one signature.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .stops import StopReason

# plain ints for the loop (numba reads module globals as constants)
(_ARRIVED, _TIME_LIMIT, _UNREACHABLE, _NO_CONTROL, _OUTSIDE, _LEFT_DOMAIN, _BARRIER,
 _HOLD_NOT_ADMISSIBLE, _STALLED) = map(int, (
    StopReason.ARRIVED, StopReason.TIME_LIMIT, StopReason.UNREACHABLE, StopReason.NO_CONTROL,
    StopReason.OUTSIDE, StopReason.LEFT_DOMAIN, StopReason.ENTERED_BARRIER,
    StopReason.HOLD_NOT_ADMISSIBLE, StopReason.STALLED))

#: columns of a trajectory record: t, x1, x2, u1, u2
RECORD_WIDTH = 5


class Guide(NamedTuple):
    """The roadmap guidance's data (see :class:`~windgraph.online.guidance.FleetGuidance`).

    ``next_hop`` (R, N) int; ``lower``/``spacing`` per axis (length units); ``n2`` nodes
    on axis 2; ``top0``/``top1`` the last node index per axis (float); ``hold2`` and
    ``switch2`` squared radii in index units; ``final_radius`` in length units.
    """

    next_hop: NDArray[Any]
    lo0: float
    lo1: float
    s0: float
    s1: float
    n2: int
    top0: float
    top1: float
    waypoint_mode: bool
    hold2: float
    switch2: float
    final_radius: float


class FleetArrays(NamedTuple):
    """The fleet's M UAVs, their targets and their reference paths."""

    #: (M, 2) start positions, length units
    starts: NDArray[np.float64]
    #: (M, 2) target positions, length units
    targets: NDArray[np.float64]
    #: (M,) roadmap row of each target's field
    rows: NDArray[np.int64]
    #: (M, K, 2) reference waypoints, length units
    ref_points: NDArray[np.float64]
    #: (M,) waypoints in use per UAV (0: roadmap guidance)
    ref_count: NDArray[np.int64]
    #: (M, K) hold-until time at each waypoint, time units (``-inf``: none)
    ref_hold: NDArray[np.float64]
    #: (M, K) when to reach each waypoint, time units (``-inf``: untimed, eq. 10's pace)
    ref_arrive: NDArray[np.float64]


class Stepping(NamedTuple):
    """Step ``dt``; tolerances (length units): arrival ``tol``, barrier ``depth_tol``,
    domain ``edge_tol``; ``max_steps``; a record every ``every`` steps; domain box
    ``hi0``, ``hi1``; ``custom``: integrate the physics' running cost (a custom cost);
    ``split``: a step whose chord passes a reference waypoint is split there, the rest of
    the step flown with the control toward the next waypoint (see :func:`fly_one`);
    ``stall_steps``: a UAV not holding a reference's waypoint that moves less than
    ``stall_dist`` (length units) in that many steps has stalled (0: never); ``track``:
    the look-ahead (time units) of a timed reference (:func:`reference_control`)."""

    dt: float
    tol: float
    depth_tol: float
    edge_tol: float
    max_steps: int
    every: int
    hi0: float
    hi1: float
    custom: bool
    split: bool = False
    stall_steps: int = 0
    stall_dist: float = 0.0
    track: float = 0.0


class Outcome(NamedTuple):
    """Per-UAV results, filled by the loop: ``code`` (M,) :class:`StopReason`; ``t_end``,
    ``fuel``, ``length``, ``custom`` (the integral of the physics' running cost),
    ``deepest``, ``farthest`` (M,); ``final`` (M, 2); ``n_records`` (M,) records kept in
    ``records`` (M, R, 5)."""

    code: NDArray[np.int64]
    t_end: NDArray[np.float64]
    fuel: NDArray[np.float64]
    length: NDArray[np.float64]
    custom: NDArray[np.float64]
    deepest: NDArray[np.float64]
    farthest: NDArray[np.float64]
    final: NDArray[np.float64]
    n_records: NDArray[np.int64]
    records: NDArray[np.float64]

    @classmethod
    def allocate(cls, m: int, cap: int) -> Outcome:
        return cls(np.full(m, _TIME_LIMIT, dtype=np.int64), np.zeros(m), np.zeros(m),
                   np.zeros(m), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros((m, 2)),
                   np.zeros(m, dtype=np.int64), np.zeros((m, cap, RECORD_WIDTH)))


#: Names of the loop's functions, in the order they are bound (callees first).
LOOP_FUNCTIONS = ("corner", "roadmap_aim", "outside_domain", "control_toward",
                  "reference_control", "chord_of", "closest", "record", "settle", "passed",
                  "chord_depth", "fly_one", "fly")
#: Names of the physics functions a binding supplies (see :func:`bind`).
PHYSICS_FUNCTIONS = ("phys_wind", "phys_duration", "phys_depth", "phys_blocked",
                     "phys_hover_ok", "phys_running", "phys_has_barriers")


def corner(next_hop, row, f0, f1, top0, top1, n2, s0, s1):
    """Nearest corner of the UAV's grid cell with a path to the target, or -1."""
    b0 = min(max(math.floor(f0), 0.0), top0 - 1.0)
    b1 = min(max(math.floor(f1), 0.0), top1 - 1.0)
    best = -1
    best_d = np.inf
    for c0 in range(2):
        for c1 in range(2):
            k0 = int(b0) + c0
            k1 = int(b1) + c1
            node = k0 * n2 + k1
            if next_hop[row, node] >= 0:
                d = math.hypot((k0 - f0) * s0, (k1 - f1) * s1)
                if d < best_d:
                    best_d = d
                    best = node
    return best

def roadmap_aim(phys, g, row, p0, p1, t0, t1, wp, first, barriers):
    """Aim point of the roadmap guidance: (a0, a1, waypoint, code or -1)."""
    f0 = (p0 - g.lo0) / g.s0
    f1 = (p1 - g.lo1) / g.s1
    outside = f0 < -0.5 or f0 > g.top0 + 0.5 or f1 < -0.5 or f1 > g.top1 + 0.5
    k0 = min(max(np.rint(f0), 0.0), g.top0)
    k1 = min(max(np.rint(f1), 0.0), g.top1)
    node = int(k0) * g.n2 + int(k1)
    hop = g.next_hop[row, node]
    if g.waypoint_mode and not first:
        w_0 = (wp if wp > 0 else 0) // g.n2
        w_1 = (wp if wp > 0 else 0) % g.n2
        reach2 = (f0 - w_0) ** 2 + (f1 - w_1) ** 2
        keep = wp >= 0 and wp != node and reach2 <= g.hold2
        if (barriers and not keep and wp >= 0 and hop >= 0 and hop != wp
                and reach2 > g.switch2):
            keep = phys_blocked(phys, p0, p1, g.lo0 + (hop // g.n2) * g.s0,
                           g.lo1 + (hop % g.n2) * g.s1)
        if keep:
            hop = wp
    is_final = (t0 - p0) ** 2 + (t1 - p1) ** 2 <= g.final_radius * g.final_radius
    lost = hop < 0 and not is_final
    if lost:
        hop = corner(g.next_hop, row, f0, f1, g.top0, g.top1, g.n2, g.s0, g.s1)
        lost = hop < 0
    h = hop if hop > 0 else 0
    a0 = g.lo0 + (h // g.n2) * g.s0
    a1 = g.lo1 + (h % g.n2) * g.s1
    if is_final:
        a0, a1 = t0, t1
    code = -1
    if lost:
        code = _UNREACHABLE
    if outside:
        code = _OUTSIDE
    return a0, a1, (-1 if is_final else hop), code

def outside_domain(g, p0, p1):
    f0 = (p0 - g.lo0) / g.s0
    f1 = (p1 - g.lo1) / g.s1
    return f0 < -0.5 or f0 > g.top0 + 0.5 or f1 < -0.5 or f1 > g.top1 + 0.5

def control_toward(phys, p0, p1, a0, a1):
    """Eq. 10 control from (p0, p1) to the aim (a0, a1), midpoint wind; nan if none."""
    d0, d1 = a0 - p0, a1 - p1
    m0, m1 = 0.5 * (p0 + a0), 0.5 * (p1 + a1)
    wm0, wm1 = phys_wind(phys, m0, m1)
    dur = phys_duration(phys, d0, d1, wm0, wm1, m0, m1)
    if not math.isfinite(dur):
        return np.nan, np.nan
    return d0 / dur - wm0, d1 / dur - wm1

def reference_control(phys, fleet, i, k, p0, p1, a0, a1, t, dt, horizon):
    """The control toward reference waypoint ``k`` at ``(a0, a1)`` at time ``t``; nan if
    none.

    For a timed waypoint (``ref_arrive``) with more than a step left: toward the point
    where the plan has the UAV ``horizon`` later, on the straight leg from waypoint
    ``k - 1`` (left at its planned departure: its hold's end or its arrival time, and
    not before t = 0) at the leg's planned pace, in the time to it (eq. 10's motion with
    the duration fixed), where that control is admissible. Else, and for an untimed
    waypoint, eq. 10's control toward the waypoint."""
    due = fleet.ref_arrive[i, k]
    if due - t > dt:
        aim = min(t + horizon, due)
        q0, q1 = a0, a1
        if k > 0:
            # (the flight starts at t = 0: no leg is left before)
            left_at = max(fleet.ref_arrive[i, k - 1], fleet.ref_hold[i, k - 1], 0.0)
            if left_at < due:  # the planned position on the leg at ``aim``
                f = min(max((aim - left_at) / (due - left_at), 0.0), 1.0)
                b0, b1 = fleet.ref_points[i, k - 1, 0], fleet.ref_points[i, k - 1, 1]
                q0, q1 = b0 + f * (a0 - b0), b1 + f * (a1 - b1)
        m0, m1 = 0.5 * (p0 + q0), 0.5 * (p1 + q1)
        wm0, wm1 = phys_wind(phys, m0, m1)
        v0, v1 = (q0 - p0) / (aim - t) - wm0, (q1 - p1) / (aim - t) - wm1
        if phys_hover_ok(phys, -v0, -v1):  # v admissible
            return v0, v1
    return control_toward(phys, p0, p1, a0, a1)


def chord_of(phys, p0, p1, u0, u1, dt):
    """RK2 step with the control held: the displacement (c0, c1)."""
    w0, w1 = phys_wind(phys, p0, p1)
    x0 = p0 + (0.5 * dt) * (w0 + u0)
    x1 = p1 + (0.5 * dt) * (w1 + u1)
    w0, w1 = phys_wind(phys, x0, x1)
    return dt * (w0 + u0), dt * (w1 + u1)

def closest(p0, p1, c0, c1, q0, q1):
    """Fraction of the chord closest to q, and the squared miss distance."""
    r0, r1 = q0 - p0, q1 - p1
    c2 = c0 * c0 + c1 * c1
    lam = min(max((r0 * c0 + r1 * c1) / (c2 if c2 > 0.0 else 1.0), 0.0), 1.0)
    m0, m1 = r0 - lam * c0, r1 - lam * c1
    return lam, m0 * m0 + m1 * m1

def record(out, i, n_rec, stride, t, p0, p1, u0, u1):
    """Append a trajectory sample, thinning by half when full: (n_rec, stride)."""
    cap = out.records.shape[1]
    if n_rec == cap:  # full: keep every other sample, halve the rate
        half = (cap + 1) // 2
        for j in range(half):  # element by element: numba compiles a slice copy's
            for c in range(out.records.shape[2]):  # broadcasting checks (seconds)
                out.records[i, j, c] = out.records[i, 2 * j, c]
        n_rec = half
        stride *= 2
    out.records[i, n_rec, 0] = t
    out.records[i, n_rec, 1] = p0
    out.records[i, n_rec, 2] = p1
    out.records[i, n_rec, 3] = u0
    out.records[i, n_rec, 4] = u1
    return n_rec + 1, stride

def settle(fleet, i, k, p0, p1, t, tol2):
    """From reference waypoint ``k``: skip the waypoints the UAV is already at (within
    the tolerance), stopping at one it may not leave before ``t``: (k, holding)."""
    while k < fleet.ref_count[i] - 1 and ((fleet.ref_points[i, k, 0] - p0) ** 2
                                          + (fleet.ref_points[i, k, 1] - p1) ** 2 <= tol2):
        if t < fleet.ref_hold[i, k]:
            return k, True
        k += 1
    return k, False

def passed(fleet, i, k, holding, q0, q1, c0, c1, tol, base, scale, dt):
    """Reference waypoints from ``k`` passed (within the tolerance) by the chord
    ``q + lam c``, at time ``(base + lam * scale) * dt``: (k, holding, lam), ``lam`` the
    chord fraction at the first waypoint left (-1 if none)."""
    first = -1.0
    while not holding and k < fleet.ref_count[i] - 1:
        lam_k, miss_k = closest(q0, q1, c0, c1, fleet.ref_points[i, k, 0],
                                fleet.ref_points[i, k, 1])
        if miss_k > tol * tol:
            break
        if (base + lam_k * scale) * dt < fleet.ref_hold[i, k]:
            holding = True
        else:
            if first < 0.0:
                first = lam_k
            k += 1
    return k, holding, first


#: Fewest and most intervals :func:`chord_depth` cuts a chord into.
CHORD_SAMPLES = 16
MAX_CHORD_SAMPLES = 100_000


def chord_depth(phys, a0, a1, b0, b1, spacing):
    """How deep the chord ``a -> b`` goes into the barriers (0 where it meets none).

    Both ends of a step can lie outside a barrier its chord crosses: where the segment
    meets a barrier's interior, the depth is sampled at points at most ``spacing`` apart
    (at least :data:`CHORD_SAMPLES` intervals). The depth is 1-Lipschitz along the chord,
    so an intrusion deeper than ``1.5 spacing`` is never missed (``spacing`` = the
    boundary tolerance)."""
    if not phys_blocked(phys, a0, a1, b0, b1):
        return 0.0
    n = CHORD_SAMPLES
    length = math.hypot(b0 - a0, b1 - a1)
    if spacing > 0.0 and length > n * spacing:
        n = int(min(math.ceil(length / spacing), MAX_CHORD_SAMPLES))
    deepest = 0.0
    for j in range(1, n):
        f = j / n
        deepest = max(deepest, phys_depth(phys, a0 + f * (b0 - a0), a1 + f * (b1 - a1)))
    return deepest


def fly_one(phys, g, fleet, st, out, i, barriers):
    dt, tol = st.dt, st.tol
    p0, p1 = fleet.starts[i, 0], fleet.starts[i, 1]
    t0, t1 = fleet.targets[i, 0], fleet.targets[i, 1]
    row = fleet.rows[i]
    n_ref = fleet.ref_count[i]
    out.records[i, 0, 0] = 0.0
    out.records[i, 0, 1] = p0
    out.records[i, 0, 2] = p1
    n_rec = 1
    stride = st.every
    wp = -1
    first = True
    step = 0
    u0 = 0.0
    u1 = 0.0
    # reference state: aim at waypoint k; ``holding`` once reached before its hold ends
    k, holding = settle(fleet, i, 0, p0, p1, 0.0, tol * tol)
    fuel = 0.0
    length = 0.0
    custom = 0.0
    deepest = 0.0
    farthest = 0.0
    check_step = 0  # the stall check: where the UAV was ``st.stall_steps`` steps ago
    check0 = p0
    check1 = p1
    dep_before = phys_depth(phys, p0, p1) if barriers else 0.0  # at the step's start
    if (t0 - p0) ** 2 + (t1 - p1) ** 2 <= tol * tol and (n_ref == 0 or k == n_ref - 1):
        out.code[i] = _ARRIVED
        step = st.max_steps  # skip the loop
    while step < st.max_steps:
        # --- guidance ---
        end = -1
        if n_ref == 0:
            a0, a1, wp, end = roadmap_aim(phys, g, row, p0, p1, t0, t1, wp, first,
                                          barriers)
            first = False
            if end < 0:
                u0, u1 = control_toward(phys, p0, p1, a0, a1)
                if not math.isfinite(u0):
                    end = _NO_CONTROL
        else:
            if holding and step * dt >= fleet.ref_hold[i, k]:
                k, holding = settle(fleet, i, k + 1, p0, p1, step * dt, tol * tol)
            if outside_domain(g, p0, p1):
                end = _OUTSIDE
            elif holding:
                w0, w1 = phys_wind(phys, p0, p1)
                if phys_hover_ok(phys, w0, w1):
                    u0, u1 = -w0, -w1
                else:
                    end = _HOLD_NOT_ADMISSIBLE
            else:
                a0, a1 = fleet.ref_points[i, k, 0], fleet.ref_points[i, k, 1]
                if k == n_ref - 1:
                    a0, a1 = t0, t1
                u0, u1 = reference_control(phys, fleet, i, k, p0, p1, a0, a1, step * dt, dt,
                                           st.track)
                if not math.isfinite(u0):
                    end = _NO_CONTROL
        if end >= 0:
            out.code[i] = end
            out.t_end[i] = step * dt
            break
        # --- RK2 with the control held ---
        c0, c1 = chord_of(phys, p0, p1, u0, u1, dt)
        if not (math.isfinite(c0) and math.isfinite(c1)):  # a non-finite wind out there
            out.code[i] = _NO_CONTROL
            out.t_end[i] = step * dt
            break
        lam, miss2 = closest(p0, p1, c0, c1, t0, t1)
        hit = miss2 <= tol * tol and (n_ref == 0 or k == n_ref - 1)
        frac = lam if hit else 1.0
        if st.custom:
            custom += phys_running(phys, p0, p1, u0, u1) * (frac * dt)
        fuel += math.hypot(u0, u1) * (frac * dt)
        length += math.hypot(c0, c1) * frac
        q0 = p0
        q1 = p1
        s0 = p0  # where a split step turns (the step's start when it does not)
        s1 = p1
        p0 += frac * c0
        p1 += frac * c1
        step += 1
        if n_ref > 0 and not hit:  # waypoints passed on this step's chord
            k, holding, first = passed(fleet, i, k, holding, q0, q1, c0, c1, tol,
                                       step - 1, 1.0, dt)
            if st.split and not holding and 0.0 <= first < 1.0:
                # split the step at the first waypoint passed: the rest of it (``rest``
                # time units) is flown from there with eq. 10 toward the new waypoint
                rest = (1.0 - first) * dt
                r0, r1 = q0 + first * c0, q1 + first * c1
                a0, a1 = fleet.ref_points[i, k, 0], fleet.ref_points[i, k, 1]
                if k == n_ref - 1:
                    a0, a1 = t0, t1
                v0, v1 = reference_control(phys, fleet, i, k, r0, r1, a0, a1,
                                           (step - 1 + first) * dt, rest, st.track)
                if math.isfinite(v0):
                    d0, d1 = chord_of(phys, r0, r1, v0, v1, rest)
                    if math.isfinite(d0) and math.isfinite(d1):
                        s0 = r0
                        s1 = r1
                        lam2, miss2 = closest(r0, r1, d0, d1, t0, t1)
                        hit = miss2 <= tol * tol and k == n_ref - 1
                        frac2 = lam2 if hit else 1.0
                        if st.custom:
                            custom += (phys_running(phys, r0, r1, v0, v1) * (frac2 * rest)
                                       - phys_running(phys, q0, q1, u0, u1) * (rest))
                        fuel += (math.hypot(v0, v1) * (frac2 * rest)
                                 - math.hypot(u0, u1) * rest)
                        length += (math.hypot(d0, d1) * frac2
                                   - math.hypot(c0, c1) * (1.0 - first))
                        p0 = r0 + frac2 * d0
                        p1 = r1 + frac2 * d1
                        u0, u1 = v0, v1
                        if hit:
                            lam = first + frac2 * (1.0 - first)
                        else:
                            k, holding, _ = passed(fleet, i, k, holding, r0, r1, d0, d1,
                                                   tol, step - 1 + first, 1.0 - first, dt)
        excursion = max(max(g.lo0 - p0, p0 - st.hi0), max(g.lo1 - p1, p1 - st.hi1))
        dep = phys_depth(phys, p0, p1) if barriers else 0.0
        if barriers and dep <= st.depth_tol:
            # through a barrier between the step's ends? The depth is 1-Lipschitz: along a
            # path of length L between ends of depths d_a, d_b it stays below
            # (d_a + d_b + L) / 2, so only a chord that could pass the tolerance is checked
            path = math.hypot(s0 - q0, s1 - q1) + math.hypot(p0 - s0, p1 - s1)
            if 0.5 * (dep_before + dep + path) > st.depth_tol:
                spacing = st.depth_tol if st.depth_tol > 0.0 else st.tol
                dep = max(dep, chord_depth(phys, s0, s1, p0, p1, spacing))
                if s0 != q0 or s1 != q1:  # a split step: its first part too
                    dep = max(dep, chord_depth(phys, q0, q1, s0, s1, spacing))
        dep_before = dep
        deepest = max(deepest, dep)
        farthest = max(farthest, excursion)
        ended = True
        if hit:
            out.code[i] = _ARRIVED
            out.t_end[i] = (step - 1 + lam) * dt
        elif excursion > st.edge_tol:
            out.code[i] = _LEFT_DOMAIN if dep <= st.depth_tol else _BARRIER
            out.t_end[i] = step * dt
        elif dep > st.depth_tol:
            out.code[i] = _BARRIER
            out.t_end[i] = step * dt
        else:
            ended = False
        if not ended and st.stall_steps > 0:
            if holding:  # a planned hold is no stall: the window starts after it
                check_step, check0, check1 = step, p0, p1
            elif step - check_step >= st.stall_steps:
                if (p0 - check0) ** 2 + (p1 - check1) ** 2 <= st.stall_dist * st.stall_dist:
                    out.code[i] = _STALLED
                    out.t_end[i] = step * dt
                    ended = True
                else:
                    check_step, check0, check1 = step, p0, p1
        if ended or step % stride == 0:
            t_rec = out.t_end[i] if ended else step * dt
            n_rec, stride = record(out, i, n_rec, stride, t_rec, p0, p1, u0, u1)
        if ended:
            break
    if out.code[i] == _TIME_LIMIT:
        out.t_end[i] = step * dt
        if step > 0 and out.records[i, n_rec - 1, 0] < out.t_end[i]:  # end where it ended
            if n_rec == out.records.shape[1]:
                n_rec -= 1
            n_rec, stride = record(out, i, n_rec, stride, out.t_end[i], p0, p1, u0, u1)
    out.fuel[i] = fuel
    out.length[i] = length
    out.custom[i] = custom
    out.deepest[i] = deepest
    out.farthest[i] = farthest
    out.final[i, 0] = p0
    out.final[i, 1] = p1
    out.n_records[i] = n_rec

def fly(phys, g, fleet, st, out):
    """Fly every UAV of ``fleet``; fills ``out`` (see :class:`Outcome`)."""
    barriers = phys_has_barriers(phys)
    for i in range(len(fleet.starts)):
        fly_one(phys, g, fleet, st, out, i, barriers)


def bind(physics: dict[str, Callable], jit: Callable,
         jit_inline: Callable | None = None) -> Callable:
    """The loop ``fly(phys, guide, fleet, stepping, out)`` with other physics, compiled.

    Each loop function of this module is copied with its global names
    :data:`PHYSICS_FUNCTIONS` bound to ``physics`` and the other loop functions to their
    compiled copies, then passed to ``jit`` (``numba.njit``). The copies have this module's
    code and no closure, so numba's on-disk cache keeps them between processes. Physics
    functions take the physics data ``phys`` first: ``phys_wind(phys, x0, x1) -> (w0, w1)``;
    ``phys_duration(phys, d0, d1, w0, w1, m0, m1) -> dt`` (eq. 10's optimal duration of
    the segment ``d`` with wind ``w`` at midpoint ``m``, ``inf`` if infeasible);
    ``phys_depth(phys, x0, x1)`` (into the barriers, 0 outside);
    ``phys_blocked(phys, p0, p1, q0, q1) -> bool``; ``phys_hover_ok(phys, w0, w1) -> bool``
    (``-w`` admissible); ``phys_running(phys, x0, x1, u0, u1)`` (the running cost ``L``);
    ``phys_has_barriers(phys) -> bool``. ``jit_inline`` (default ``jit``) compiles the
    step's small functions (all but ``fly_one`` and ``fly``), e.g. ``njit(inline="always")``
    so that numba inlines them into the loop.

    numba's disk cache of the copies is keyed on this file only: a change of the physics
    they inline (``windgraph._compiled.kernels.wind_at`` learning the grid wind, say)
    must come with a change of this file, or a stale cache flies the old physics.
    """
    missing = sorted(set(PHYSICS_FUNCTIONS) - set(physics))
    if missing:
        raise TypeError(f"bind: physics functions missing: {', '.join(missing)}")
    namespace = dict(globals())
    namespace.update(physics)
    for name in LOOP_FUNCTIONS:
        f = globals()[name]
        copy = types.FunctionType(f.__code__, namespace, f.__name__, f.__defaults__)
        copy.__qualname__ = f.__qualname__
        copy.__doc__ = f.__doc__
        copy.__module__ = f.__module__
        wrap = jit if jit_inline is None or name in ("fly_one", "fly") else jit_inline
        namespace[name] = wrap(copy)
    return namespace["fly"]


# --- the plain-Python binding: physics from the Problem's own objects --------------------
class ProblemPhysics:
    """A :class:`~windgraph.model.problem.Problem` seen one point at a time."""

    def __init__(self, problem) -> None:
        from ..model.costs import FuelCost, TimeCost

        self.problem = problem
        self.closed_form = isinstance(problem.cost, TimeCost | FuelCost)
        self.barriers = tuple(problem.barriers)
        self.boxes = np.asarray([b.as_polygon(problem.grid.bounds).bounds
                                 for b in problem.barriers], dtype=float).reshape(-1, 4)
        # the boxes a segment must meet to meet a barrier (a mesh size of room: a flight
        # may stray past the domain's edge, where the clipped boxes end)
        pad = problem.grid.mesh_size
        self.reach = self.boxes + np.array([-pad, -pad, pad, pad])


def _py_wind(phys: ProblemPhysics, x0, x1):
    w = phys.problem.wind(np.array([[x0, x1]]))
    return float(w[0, 0]), float(w[0, 1])


def _py_duration(phys: ProblemPhysics, d0, d1, w0, w1, m0, m1):
    from ..model.edge_costs import optimal_duration, optimal_duration_xy

    problem = phys.problem
    if phys.closed_form:
        return float(optimal_duration_xy(np.float64(d0), np.float64(d1), np.float64(w0),
                                         np.float64(w1), problem.control, problem.cost))
    return float(optimal_duration(np.array([[d0, d1]]), np.array([[w0, w1]]),
                                  problem.control, problem.cost, np.array([[m0, m1]]))[0])


def _py_depth(phys: ProblemPhysics, x0, x1):
    deepest = 0.0
    b = phys.boxes
    point = None
    for j, barrier in enumerate(phys.barriers):
        if b[j, 0] < x0 < b[j, 2] and b[j, 1] < x1 < b[j, 3]:
            if point is None:
                point = np.array([[x0, x1]])
            deepest = max(deepest, float(barrier.depth(point)[0]))
    return deepest


def _py_blocked(phys: ProblemPhysics, p0, p1, q0, q1):
    from ..model.barriers import any_segment_hits

    r = phys.reach
    near = tuple(barrier for j, barrier in enumerate(phys.barriers)
                 if min(p0, q0) <= r[j, 2] and max(p0, q0) >= r[j, 0]
                 and min(p1, q1) <= r[j, 3] and max(p1, q1) >= r[j, 1])
    return bool(near) and bool(any_segment_hits(near, np.array([[p0, p1]]),
                                                np.array([[q0, q1]]))[0])


def _py_hover_ok(phys: ProblemPhysics, w0, w1):
    return bool(phys.problem.control.contains(np.array([-w0, -w1])))


def _py_running(phys: ProblemPhysics, x0, x1, u0, u1):
    if phys.closed_form:
        return 0.0  # time and fuel are integrated by the loop itself
    return float(phys.problem.cost(np.array([[x0, x1]]), np.array([[u0, u1]]))[0])


def _py_has_barriers(phys: ProblemPhysics):
    return len(phys.barriers) > 0


# This module's own loop functions are the plain-Python binding: their physics names
# refer to these (any problem the library accepts, one point at a time).
phys_wind = _py_wind
phys_duration = _py_duration
phys_depth = _py_depth
phys_blocked = _py_blocked
phys_hover_ok = _py_hover_ok
phys_running = _py_running
phys_has_barriers = _py_has_barriers

#: The closed loop in plain Python, for any problem (physics data: :class:`ProblemPhysics`).
fly_python = fly

"""Compiled (numba) closed-loop flight.

The same algorithm as :func:`windgraph.online.simulation.simulate`.

This module mirrors, step for step and in scalar form, what the numpy implementation
does with arrays: the nearest node, the waypoint hold and barrier-aware switch of
:class:`~windgraph.online.guidance.FleetGuidance`, the corner fallback, the eq. 10 closed forms
(the scalar ``segment_duration`` shared with the implicit-graph Dijkstra), the RK2 step with a
held control, the arrival interpolation and the intrusion checks. It covers the built-in
kinds only (rotation/uniform wind, half-plane/circle barriers); anything else runs in
numpy. The tests fly both on the same problems and compare the results.

Imported only when numba is installed (see :func:`windgraph.online.simulation.simulate`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.barriers import BOUNDARY_TOL
from .kernels import segment_duration, wind_at  # the shared scalar eq. 10, wind
from .pack import EndCode

# end codes of a flight, as plain integers for numba (defined in pack.EndCode)
END_ARRIVED, END_TIME_LIMIT = int(EndCode.ARRIVED), int(EndCode.TIME_LIMIT)
END_UNREACHABLE, END_NO_CONTROL = int(EndCode.UNREACHABLE), int(EndCode.NO_CONTROL)
END_OUTSIDE, END_LEFT_DOMAIN = int(EndCode.OUTSIDE), int(EndCode.LEFT_DOMAIN)
END_BARRIER = int(EndCode.BARRIER)


@njit(cache=True, inline="always")
def _snap(g, x0, x1, a0, a1, b):
    tol = BOUNDARY_TOL * (abs(x0) * abs(a0) + abs(x1) * abs(a1) + abs(b))
    return 0.0 if abs(g) <= tol else g


@njit(cache=True)
def _halfplanes_hit(a, b, n, p0, p1, q0, q1):
    lo = -np.inf
    hi = np.inf
    for k in range(n):
        g0 = _snap(a[k, 0] * p0 + a[k, 1] * p1 - b[k], p0, p1, a[k, 0], a[k, 1], b[k])
        g1 = _snap(a[k, 0] * q0 + a[k, 1] * q1 - b[k], q0, q1, a[k, 0], a[k, 1], b[k])
        if g0 <= 0.0 and g1 <= 0.0:
            return False
        if g0 <= 0.0 < g1:
            lo = max(lo, g0 / (g0 - g1))
        elif g1 <= 0.0 < g0:
            hi = min(hi, g0 / (g0 - g1))
    return lo < hi and lo < 1.0 and hi > 0.0


@njit(cache=True)
def _circle_hit(c, p0, p1, q0, q1):
    dq0, dq1 = q0 - p0, q1 - p1
    len2 = dq0 * dq0 + dq1 * dq1
    t = 0.0
    if len2 > 0.0:
        t = min(max(((c[0] - p0) * dq0 + (c[1] - p1) * dq1) / len2, 0.0), 1.0)
    return math.hypot(p0 + t * dq0 - c[0], p1 + t * dq1 - c[1]) < c[2] * (1.0 - BOUNDARY_TOL)


@njit(cache=True)
def _segment_blocked(hp_a, hp_b, hp_n, circles, p0, p1, q0, q1):
    for j in range(len(hp_n)):
        if _halfplanes_hit(hp_a[j], hp_b[j], hp_n[j], p0, p1, q0, q1):
            return True
    for j in range(len(circles)):
        if _circle_hit(circles[j], p0, p1, q0, q1):
            return True
    return False


@njit(cache=True)
def _depth(hp_a, hp_b, hp_n, circles, x0, x1):
    """Distance from (x0, x1) to the boundary of the barrier it is in (0 if in none)."""
    depth = 0.0
    for j in range(len(hp_n)):
        inside = True
        dmin = np.inf
        for k in range(hp_n[j]):
            a0, a1 = hp_a[j, k, 0], hp_a[j, k, 1]
            g = a0 * x0 + a1 * x1 - hp_b[j, k]
            if g <= 0.0:
                inside = False
                break
            dmin = min(dmin, g / math.hypot(a0, a1))
        if inside:
            depth = max(depth, dmin)
    for j in range(len(circles)):
        r = math.hypot(x0 - circles[j, 0], x1 - circles[j, 1])
        if r < circles[j, 2]:
            depth = max(depth, circles[j, 2] - r)
    return depth


@njit(cache=True)
def _corner(next_hop, row, f0, f1, top0, top1, n2, s0, s1):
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


@njit(cache=True, error_model="numpy")
def fly(starts, targets, rows, next_hop, lower, spacing, n2, top0, top1,
        wind_kind, wind_params, control, umax0, umax1, speed, cost,
        hp_a, hp_b, hp_n, circles, waypoint_mode, hold2, switch2, final_radius,
        dt, tol, depth_tol, edge_tol, max_steps, every, records):
    """Fly M UAVs; see simulation.simulate. ``records`` is (M, R, 5): t, x1, x2, u1, u2.

    Returns per-UAV arrays: end code, end time, fuel, length, deepest barrier depth,
    farthest domain excursion, final position, number of records.
    """
    m = len(starts)
    code = np.full(m, END_TIME_LIMIT, dtype=np.int64)
    t_end = np.zeros(m)
    fuel = np.zeros(m)
    length = np.zeros(m)
    deepest = np.zeros(m)
    farthest = np.zeros(m)
    final = np.zeros((m, 2))
    count = np.zeros(m, dtype=np.int64)
    lo0, lo1 = lower[0], lower[1]
    s0, s1 = spacing[0], spacing[1]
    hi0, hi1 = lo0 + top0 * s0, lo1 + top1 * s1
    has_barriers = len(hp_n) + len(circles) > 0
    cap = records.shape[1]
    for i in range(m):
        p0, p1 = starts[i, 0], starts[i, 1]
        g0, g1 = targets[i, 0], targets[i, 1]
        row = rows[i]
        records[i, 0, 0] = 0.0
        records[i, 0, 1] = p0
        records[i, 0, 2] = p1
        n_rec = 1
        stride = every
        wp = -1
        first = True
        step = 0
        if (g0 - p0) ** 2 + (g1 - p1) ** 2 <= tol * tol:
            code[i] = END_ARRIVED
            step = max_steps  # skip the loop
        while step < max_steps:
            # --- guidance (FleetGuidance.__call__) ---
            f0 = (p0 - lo0) / s0
            f1 = (p1 - lo1) / s1
            outside = f0 < -0.5 or f0 > top0 + 0.5 or f1 < -0.5 or f1 > top1 + 0.5
            k0 = min(max(np.rint(f0), 0.0), top0)
            k1 = min(max(np.rint(f1), 0.0), top1)
            node = int(k0) * n2 + int(k1)
            hop = next_hop[row, node]
            if waypoint_mode and not first:
                w_0 = (wp if wp > 0 else 0) // n2
                w_1 = (wp if wp > 0 else 0) % n2
                reach2 = (f0 - w_0) ** 2 + (f1 - w_1) ** 2
                keep = wp >= 0 and wp != node and reach2 <= hold2
                if (has_barriers and not keep and wp >= 0 and hop >= 0 and hop != wp
                        and reach2 > switch2):
                    keep = _segment_blocked(hp_a, hp_b, hp_n, circles, p0, p1,
                                            lo0 + (hop // n2) * s0, lo1 + (hop % n2) * s1)
                if keep:
                    hop = wp
            first = False
            is_final = (g0 - p0) ** 2 + (g1 - p1) ** 2 <= final_radius * final_radius
            lost = hop < 0 and not is_final
            if lost:
                hop = _corner(next_hop, row, f0, f1, top0, top1, n2, s0, s1)
                lost = hop < 0
            h = hop if hop > 0 else 0
            a0 = lo0 + (h // n2) * s0
            a1 = lo1 + (h % n2) * s1
            if is_final:
                a0, a1 = g0, g1
            wp = -1 if is_final else hop
            d0, d1 = a0 - p0, a1 - p1
            wm0, wm1 = wind_at(wind_kind, wind_params, 0.5 * (p0 + a0), 0.5 * (p1 + a1))
            dur = segment_duration(d0, d1, wm0, wm1, control, umax0, umax1, speed, cost)
            end = -1
            if not math.isfinite(dur):
                end = END_NO_CONTROL
            if lost:
                end = END_UNREACHABLE
            if outside:
                end = END_OUTSIDE
            if end >= 0:
                code[i] = end
                t_end[i] = step * dt
                break
            u0 = d0 / dur - wm0
            u1 = d1 / dur - wm1
            # --- RK2 with the control held ---
            w0, w1 = wind_at(wind_kind, wind_params, p0, p1)
            x0 = p0 + (0.5 * dt) * (w0 + u0)
            x1 = p1 + (0.5 * dt) * (w1 + u1)
            w0, w1 = wind_at(wind_kind, wind_params, x0, x1)
            c0 = dt * (w0 + u0)
            c1 = dt * (w1 + u1)
            r0, r1 = g0 - p0, g1 - p1
            c2 = c0 * c0 + c1 * c1
            lam = min(max((r0 * c0 + r1 * c1) / (c2 if c2 > 0.0 else 1.0), 0.0), 1.0)
            m0, m1 = r0 - lam * c0, r1 - lam * c1
            hit = m0 * m0 + m1 * m1 <= tol * tol
            frac = lam if hit else 1.0
            fuel[i] += math.hypot(u0, u1) * (frac * dt)
            length[i] += math.hypot(c0, c1) * frac
            p0 += frac * c0
            p1 += frac * c1
            step += 1
            excursion = max(max(lo0 - p0, p0 - hi0), max(lo1 - p1, p1 - hi1))
            depth = _depth(hp_a, hp_b, hp_n, circles, p0, p1) if has_barriers else 0.0
            deepest[i] = max(deepest[i], depth)
            farthest[i] = max(farthest[i], excursion)
            ended = True
            if hit:
                code[i] = END_ARRIVED
                t_end[i] = (step - 1 + lam) * dt
            elif excursion > edge_tol:
                code[i] = END_LEFT_DOMAIN if depth <= depth_tol else END_BARRIER
                t_end[i] = step * dt
            elif depth > depth_tol:
                code[i] = END_BARRIER
                t_end[i] = step * dt
            else:
                ended = False
            if ended or step % stride == 0:
                if n_rec == cap:  # full: keep every other sample, halve the rate
                    half = (cap + 1) // 2
                    for j in range(half):
                        records[i, j, :] = records[i, 2 * j, :]
                    n_rec = half
                    stride *= 2
                records[i, n_rec, 0] = t_end[i] if ended else step * dt
                records[i, n_rec, 1] = p0
                records[i, n_rec, 2] = p1
                records[i, n_rec, 3] = u0
                records[i, n_rec, 4] = u1
                n_rec += 1
            if ended:
                break
        if code[i] == END_TIME_LIMIT:
            t_end[i] = step * dt
            if step > 0 and records[i, n_rec - 1, 0] < t_end[i]:  # end where it ended
                if n_rec == cap:
                    n_rec -= 1
                records[i, n_rec, 0] = t_end[i]
                records[i, n_rec, 1] = p0
                records[i, n_rec, 2] = p1
                records[i, n_rec, 3] = u0
                records[i, n_rec, 4] = u1
                n_rec += 1
        final[i, 0] = p0
        final[i, 1] = p1
        count[i] = n_rec
    return code, t_end, fuel, length, deepest, farthest, final, count

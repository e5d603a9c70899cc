"""The compiled (numba) binding of the closed loop.

The loop itself is :mod:`windgraph.online.closed_loop`, written once; this
module supplies the physics it needs as numba functions over a problem packed into
arrays (:class:`windgraph._compiled.pack.FlightProblem`: rotation/uniform/grid wind,
box/disk control, time/fuel cost, half-plane/circle barriers) and compiles it. The scalar eq. 10
(``segment_duration``) and wind are the ones the implicit-graph Dijkstra uses.

numba's on-disk cache of a module is keyed on its own file, not on the kernels it
inlines from :mod:`.kernels` (``wind_at``, ``segment_duration``): a change of their
packed layout must come with a change here (this note records the grid wind's, (u, v)
interleaved).

Imported only when numba is installed (see :func:`windgraph.online.simulation.simulate`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.barriers import BOUNDARY_TOL
from ..online.closed_loop import bind
from .kernels import CONTROL_BOX, COST_FUEL, segment_duration, wind_at

HOVER_RTOL = 1e-9  # = the control sets' ``contains`` tolerance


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


@njit(cache=True, inline="always")
def _wind(phys, x0, x1):
    return wind_at(phys.model.wind_kind, phys.model.wind_params, x0, x1)


@njit(cache=True, error_model="numpy", inline="always")
def _duration(phys, d0, d1, w0, w1, m0, m1):
    m = phys.model
    return segment_duration(d0, d1, w0, w1, m.control, m.umax0, m.umax1, m.speed, m.cost)


@njit(cache=True, inline="always")
def _barrier_depth(phys, x0, x1):
    b = phys.barriers
    return _depth(b.hp_a, b.hp_b, b.hp_n, b.circles, x0, x1)


@njit(cache=True, inline="always")
def _blocked(phys, p0, p1, q0, q1):
    b = phys.barriers
    return _segment_blocked(b.hp_a, b.hp_b, b.hp_n, b.circles, p0, p1, q0, q1)


@njit(cache=True, inline="always")
def _hover_ok(phys, w0, w1):
    m = phys.model
    if m.control == CONTROL_BOX:
        return abs(w0) <= m.umax0 * (1 + HOVER_RTOL) and abs(w1) <= m.umax1 * (1 + HOVER_RTOL)
    return math.hypot(w0, w1) <= m.speed * (1 + HOVER_RTOL)


@njit(cache=True, inline="always")
def _running(phys, x0, x1, u0, u1):
    if phys.model.cost == COST_FUEL:
        return math.hypot(u0, u1)
    return 1.0


@njit(cache=True, inline="always")
def _has_barriers(phys):
    return len(phys.barriers.hp_n) + len(phys.barriers.circles) > 0


#: The closed loop, compiled: ``fly(packed, guide, fleet, stepping, outcome)``. Its
#: functions are inlined into the per-UAV loop: most of the first compile (about 50 s),
#: but without it flights take 30-40 % longer, and along references twice as long
#: (docs/numerics.md, Simulation).
fly = bind({"phys_wind": _wind, "phys_duration": _duration, "phys_depth": _barrier_depth,
            "phys_blocked": _blocked, "phys_hover_ok": _hover_ok, "phys_running": _running,
            "phys_has_barriers": _has_barriers}, jit=njit(cache=True, error_model="numpy"),
           jit_inline=njit(cache=True, error_model="numpy", inline="always"))

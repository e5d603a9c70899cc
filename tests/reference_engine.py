"""The closed loop vectorised over the fleet with numpy: the reference the tests fly the
one loop (:mod:`windgraph.online.closed_loop`) against.

This is the engine windgraph had before the loop was written once: every UAV advanced
together, the guidance by :class:`~windgraph.online.guidance.FleetGuidance` (the
vectorised eq. 11), the integration and the chord tests in array form. It is an
independent statement of the same algorithm (roadmap guidance only, no references) and
is kept here, not in the package.
"""

from __future__ import annotations

import math

import numpy as np

from windgraph.model.barriers import any_segment_hits
from windgraph.model.costs import FuelCost, TimeCost
from windgraph.online.closed_loop import CHORD_SAMPLES, MAX_CHORD_SAMPLES
from windgraph.online.guidance import FleetGuidance, GuidanceStatus
from windgraph.online.simulation import STALL_CELLS, STALL_RTOL
from windgraph.online.stops import StopReason

_UNREACHABLE = int(GuidanceStatus.UNREACHABLE)


def fly_vectorised(problem, roadmap, p, tgt, *, dt, mode="waypoint", max_time,
                   arrival_tolerance=None):
    """Fly starts ``p`` (M, 2) to ``tgt`` (M, 2); returns a dict of per-UAV arrays:
    ``stop`` (StopReason codes), ``time``, ``fuel``, ``length``, ``final`` (M, 2),
    ``deepest``, ``farthest``."""
    grid = roadmap.grid
    p = np.array(p, dtype=float)
    tgt = np.asarray(tgt, dtype=float)
    m = len(p)
    guide = FleetGuidance(problem, roadmap, tgt, mode=mode)
    tol = 1e-3 * grid.mesh_size if arrival_tolerance is None else arrival_tolerance
    depth_tol = 0.05 * grid.mesh_size
    edge_tol = 0.5 * grid.mesh_size
    max_steps = int(np.ceil(max_time / dt))
    stall_steps = max(1, int(min(np.ceil(STALL_CELLS * grid.mesh_size
                                         / problem.control.max_speed / dt), max_steps + 1.0)))
    stall_dist = STALL_RTOL * grid.mesh_size
    check = p.copy()
    depth_before = np.zeros(m)  # each UAV's depth at the step's start
    for barrier in problem.barriers:
        np.maximum(depth_before, barrier.depth(p), out=depth_before)
    top = np.asarray(grid.shape) - 1.0
    lo_box = grid.lower
    hi_box = grid.lower + top * grid.spacing
    wind = problem.wind
    custom = not isinstance(problem.cost, TimeCost | FuelCost)
    active = np.ones(m, dtype=bool)
    code = np.full(m, int(StopReason.TIME_LIMIT))
    t_end = np.zeros(m)
    fuel = np.zeros(m)
    length = np.zeros(m)
    realised_custom = np.zeros(m)
    deepest = np.zeros(m)
    farthest = np.zeros(m)
    at_target = np.hypot(*(tgt - p).T) <= tol
    code[at_target] = int(StopReason.ARRIVED)
    active &= ~at_target
    waypoints = None
    step = 0
    while step < max_steps and active.any():
        cmd = guide(p, waypoints)
        waypoints = cmd.waypoint
        bad = active & (cmd.status >= _UNREACHABLE)
        if bad.any():
            for i in np.flatnonzero(bad):
                code[i] = int(cmd.status[i])  # the StopReason of the same number
                t_end[i] = step * dt
            active &= ~bad
            if not active.any():
                break
        u = cmd.velocity
        u[~active] = 0.0
        half = p + (0.5 * dt) * (wind(p) + u)
        chord = dt * (wind(half) + u)
        chord[~active] = 0.0
        # closest approach of the step's chord to the target: arrival inside the step
        rel = tgt - p
        c2 = (chord * chord).sum(axis=1)
        lam = np.clip((rel * chord).sum(axis=1) / np.where(c2 > 0, c2, 1.0), 0.0, 1.0)
        miss = rel - lam[:, None] * chord
        hit = active & ((miss * miss).sum(axis=1) <= tol * tol)
        frac = np.where(hit, lam, 1.0) * active
        fuel += np.hypot(u[:, 0], u[:, 1]) * (frac * dt)
        length += np.hypot(chord[:, 0], chord[:, 1]) * frac
        if custom:
            realised_custom += problem.cost(p, u) * (frac * dt)
        before = p
        p = p + frac[:, None] * chord
        step += 1
        moved = active & ~hit
        excursion = np.maximum(lo_box - p, p - hi_box).max(axis=1)
        depth = np.zeros(m)
        for barrier in problem.barriers:
            np.maximum(depth, barrier.depth(p), out=depth)
        # a step whose chord meets a barrier, and could pass the tolerance between its
        # ends (the depth is 1-Lipschitz): its depth at the chord's inner samples too
        chord_len = np.array([math.hypot(*(b - a)) for a, b in zip(before, p, strict=True)])
        could = (depth <= depth_tol) & (0.5 * (depth_before + depth + chord_len) > depth_tol)
        crossing = np.flatnonzero(could & any_segment_hits(problem.barriers, before, p)) if (
            problem.barriers and could.any()) else []
        for i in crossing:
            n = CHORD_SAMPLES
            if depth_tol > 0.0 and chord_len[i] > n * depth_tol:
                n = int(min(np.ceil(chord_len[i] / depth_tol), MAX_CHORD_SAMPLES))
            f = np.arange(1, n)[:, None] / n
            inner = before[i] + f * (p[i] - before[i])
            for barrier in problem.barriers:
                depth[i] = max(depth[i], float(barrier.depth(inner).max()))
        depth_before = depth
        np.maximum(deepest, depth, out=deepest)
        np.maximum(farthest, excursion, out=farthest)
        left = moved & (excursion > edge_tol)
        crashed = moved & (depth > depth_tol)
        ended = hit | left | crashed
        if ended.any():
            for i in np.flatnonzero(ended):
                code[i] = int(StopReason.ARRIVED if hit[i] else (
                    StopReason.ENTERED_BARRIER if crashed[i] else StopReason.LEFT_DOMAIN))
                t_end[i] = (step - 1 + lam[i]) * dt if hit[i] else step * dt
        if step % stall_steps == 0:  # moved less than stall_dist in stall_steps steps
            stalled = active & ~ended & (
                (p[:, 0] - check[:, 0]) ** 2 + (p[:, 1] - check[:, 1]) ** 2
                <= stall_dist * stall_dist)
            code[stalled] = int(StopReason.STALLED)
            t_end[stalled] = step * dt
            ended |= stalled
            check = p.copy()
        active &= ~ended
    t_end[active] = step * dt
    return {"stop": code, "time": t_end, "fuel": fuel, "length": length, "final": p,
            "deepest": deepest, "farthest": farthest, "custom": realised_custom}


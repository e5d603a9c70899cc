"""Seeds of the numerical transcription: homotopy classes round the barriers, paths timed
by eq. 10, and the homotopy class of a result."""

from __future__ import annotations

import numpy as np
import shapely
from numpy.typing import NDArray

from ..model.edge_costs import solve_segments_unchecked
from ..model.problem import Problem
from .checks import _extent, path_violation
from .result import Passing, Side

#: Relative width (of the domain's extent) of the detours that seed the homotopy classes.
DETOUR_RTOL = 0.02


def _detours(path: NDArray[np.float64], problem: Problem) -> list[NDArray[np.float64]]:
    """Seeds of the homotopy classes: ``path`` led round each barrier it crosses, both ways.

    Each crossed barrier, grown by :data:`DETOUR_RTOL` of the domain's extent, is walked
    round along its boundary from where the path enters it to where it last leaves it,
    once each way. Walks that leave the domain are dropped (unless every one does);
    a path that crosses nothing is its own seed.
    """
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    seeds = [path]
    for barrier in problem.barriers:
        grown = barrier.as_polygon(bounds).buffer(DETOUR_RTOL * extent, quad_segs=8)
        ring = grown.exterior
        new: list[NDArray[np.float64]] = []
        for p in seeds:
            inside = shapely.contains_xy(grown, p[:, 0], p[:, 1])
            hits = barrier.segment_hits(p[:-1], p[1:])
            if not hits.any():
                new.append(p)
                continue
            i_in = int(np.flatnonzero(hits)[0])
            while i_in > 0 and inside[i_in]:
                i_in -= 1
            i_out = int(np.flatnonzero(hits)[-1]) + 1
            while i_out < len(p) - 1 and inside[i_out]:
                i_out += 1
            s_in = ring.project(shapely.Point(p[i_in]))
            s_out = ring.project(shapely.Point(p[i_out]))
            walks = []
            for direction in (1.0, -1.0):
                span = np.mod(direction * (s_out - s_in), ring.length)
                dist = np.mod(s_in + direction * np.linspace(0.0, span, 64), ring.length)
                walks.append(shapely.get_coordinates(shapely.line_interpolate_point(ring, dist)))
            inside_domain = [w for w in walks if path_violation(w, bounds) == 0.0]
            for walk in inside_domain or walks:
                new.append(np.concatenate([p[: i_in + 1], walk, p[i_out:]]))
        seeds = new
    return seeds


def _homotopy(positions: NDArray[np.float64], problem: Problem) -> tuple[Passing, ...]:
    """Which side of each nearby barrier the path passes, seen along the flight."""
    bounds = problem.grid.bounds
    extent = _extent(bounds)
    line = shapely.LineString(positions)
    passing = []
    for index, barrier in enumerate(problem.barriers):
        poly = barrier.as_polygon(bounds).intersection(shapely.box(*bounds[:, 0], *bounds[:, 1]))
        if poly.is_empty or line.distance(poly) > 2 * DETOUR_RTOL * extent:
            continue
        rep = np.asarray(poly.representative_point().coords[0])
        k = int(np.argmin(np.hypot(*(positions - rep).T)))
        k = min(k, len(positions) - 2)
        tangent = positions[k + 1] - positions[k]
        offset = rep - positions[k]
        side = Side.RIGHT if tangent[0] * offset[1] - tangent[1] * offset[0] > 0 else Side.LEFT
        passing.append(Passing(index, side))
    return tuple(passing)


def _uniform_in_time(times: NDArray[np.float64], positions: NDArray[np.float64],
                     samples: int) -> NDArray[np.float64]:
    """Positions (samples, 2) at uniform times of a sampled path."""
    t = np.linspace(0.0, float(times[-1]), samples)
    return np.stack([np.interp(t, times, positions[:, k]) for k in range(2)], axis=-1)


def _eq10_timed(path: NDArray[np.float64], problem: Problem, samples: int
                ) -> tuple[NDArray[np.float64], float]:
    """A polyline timed by eq. 10 on each segment: (samples, 2) uniform in time, duration."""
    keep = np.concatenate([[True], np.any(np.diff(path, axis=0) != 0, axis=1)])
    p = path[keep]
    d = np.diff(p, axis=0)
    mid = 0.5 * (p[1:] + p[:-1])
    dt = solve_segments_unchecked(d, problem.wind(mid), problem.control, problem.cost, mid).duration
    if not np.all(np.isfinite(dt)):
        dt = np.hypot(d[:, 0], d[:, 1]) / problem.control.max_speed
    t = np.concatenate([[0.0], np.cumsum(dt)])
    x = _uniform_in_time(t, p, samples)
    return np.clip(x, problem.grid.bounds[:, 0], problem.grid.bounds[:, 1]), float(t[-1])


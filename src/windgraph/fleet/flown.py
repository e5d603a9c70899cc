"""Separation of flown trajectories: a simulated fleet sampled at common times.

A flight's recorded samples are joined by straight segments (the motion between two
samples of a ``dt = 0.001`` flight is straight to within the wind's variation over one
record interval), and a UAV that has stopped (arrived, or ended for another reason)
holds at its last position, an arrived one at its target. The closest approach of each
pair is then exact for that piecewise-linear motion
(:func:`~windgraph.fleet.separation.sampled_separation_report`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..online.simulation import SimulationResult
from .separation import SeparationReport, common_samples, sampled_separation_report


def flight_trajectories(result: SimulationResult) -> list[tuple[NDArray, NDArray]]:
    """Each flight's (times (K,), positions (K, 2)), as recorded."""
    return [(f.trajectory.times, f.trajectory.positions) for f in result.flights]


def flown_separation(result: SimulationResult) -> SeparationReport:
    """Pairwise closest approaches of the flown trajectories (stopped UAVs held in place)."""
    times, positions = common_samples(flight_trajectories(result))
    return sampled_separation_report(times, positions)


def common_time_table(result: SimulationResult, interval: float | None = None) -> NDArray:
    """Every UAV at the same times: rows ``uav, t, x1, x2, u1, u2``, shape (M K, 6).

    Parameters
    ----------
    result : SimulationResult
    interval : float, optional
        Sample spacing (time units); default the union of all recorded times. A UAV is
        held at its last position after its flight ended, with zero control; controls
        are the ones held from the last recorded sample on.
    """
    tr = flight_trajectories(result)
    times, positions = common_samples(tr, interval)
    blocks = []
    for k, f in enumerate(result.flights):
        t_rec = f.trajectory.times
        u_rec = f.trajectory.controls[:len(t_rec)]
        j = np.clip(np.searchsorted(t_rec, times, side="right"), 1, len(t_rec)) - 1
        u = u_rec[j].copy()
        u[times > t_rec[-1]] = 0.0
        blocks.append(np.column_stack([np.full(len(times), k), times, positions[k], u]))
    return np.vstack(blocks) if blocks else np.zeros((0, 6))

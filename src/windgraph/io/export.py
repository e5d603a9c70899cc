"""Writing results to files, always atomically (a file is whole or absent)."""

from __future__ import annotations

import io
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WindgraphError
from ..online.simulation import SimulationResult
from .files import OutputKind, atomic_write, check_overwrite
from .strict_json import json_dumps

TRAJECTORY_FORMATS = (".csv", ".npz")
_KINDS: dict[str, OutputKind] = {".csv": "trajectories-csv", ".npz": "trajectories-npz"}


def trajectory_table(result: SimulationResult,
                     to_coords: Callable[[np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """All recorded samples as one array of shape (K, 6): ``uav, t, x1, x2, u1, u2``.

    ``to_coords`` maps the positions (K, 2) into the scenario's coordinates (for a
    geographic scenario, longitude and latitude); controls stay in m/s of the frame.
    """
    blocks = []
    for f in result.flights:
        tr = f.trajectory
        n = len(tr.times)
        pos = tr.positions if to_coords is None else to_coords(tr.positions)
        blocks.append(np.column_stack([np.full(n, f.uav), tr.times, pos, tr.controls[:n]]))
    return np.vstack(blocks) if blocks else np.zeros((0, 6))


def check_trajectory_path(path: str | os.PathLike) -> Path:
    """The path as a :class:`Path`, if its extension names a trajectory format."""
    if not os.fspath(path):
        raise WindgraphError("trajectories file: the path is empty")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TRAJECTORY_FORMATS:
        raise WindgraphError(
            f"trajectories file {os.fspath(path)!r}: unknown extension {suffix or '(none)'!r} "
            f"(expected one of {', '.join(TRAJECTORY_FORMATS)})"
        )
    check_overwrite(path, _KINDS[suffix])
    return path


def write_trajectories(result: SimulationResult, path: str | os.PathLike,
                       to_coords: Callable[[np.ndarray], np.ndarray] | None = None,
                       position_names: tuple[str, str] = ("x1", "x2"), *,
                       common_times: bool = False) -> Path:
    """Write every UAV's trajectory to ``path``: CSV (``uav,t,x1,x2,u1,u2``) or ``.npz``.

    The format follows the extension; the file is written whole or not at all.
    ``to_coords`` and ``position_names`` (the CSV header's, e.g. ``("lon", "lat")``) give
    the positions in the scenario's coordinates. With ``common_times`` every UAV is
    sampled at the same times (the union of all recorded times; a UAV whose flight ended
    holds its last position), as a separated fleet's record is written
    (:func:`windgraph.fleet.flown.common_time_table`).
    """
    path = check_trajectory_path(path)
    suffix = path.suffix.lower()
    if common_times:
        from ..fleet.flown import common_time_table

        table = common_time_table(result)
        if to_coords is not None and len(table):
            table[:, 2:4] = to_coords(table[:, 2:4])
    else:
        table = trajectory_table(result, to_coords)
    if suffix == ".csv":
        buf = io.StringIO()
        buf.write(f"uav,t,{position_names[0]},{position_names[1]},u1,u2\n")
        np.savetxt(buf, table, fmt=["%d", "%.6f", "%.9g", "%.9g", "%.9g", "%.9g"], delimiter=",")
        data = buf.getvalue().encode()
        atomic_write(path, lambda f: f.write(data), kind="trajectories-csv")
    else:
        arrays: dict[str, Any] = {"uav": table[:, 0].astype(np.int32), "t": table[:, 1],
                                  "position": table[:, 2:4], "control": table[:, 4:6],
                                  "summary": np.array(json_dumps(result.to_dict()))}
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays), kind="trajectories-npz")
    return path

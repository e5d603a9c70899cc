"""Writing results to files, always atomically (a file is whole or absent)."""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WindgraphError
from ..online.simulation import SimulationResult
from .files import atomic_write

TRAJECTORY_FORMATS = (".csv", ".npz")


def trajectory_table(result: SimulationResult) -> np.ndarray:
    """All recorded samples as one array of shape (K, 6): ``uav, t, x1, x2, u1, u2``."""
    blocks = []
    for f in result.flights:
        tr = f.trajectory
        n = len(tr.times)
        blocks.append(np.column_stack([np.full(n, f.uav), tr.times, tr.positions,
                                       tr.controls[:n]]))
    return np.vstack(blocks) if blocks else np.zeros((0, 6))


def check_trajectory_path(path: str | os.PathLike) -> Path:
    """The path as a :class:`Path`, if its extension names a trajectory format."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TRAJECTORY_FORMATS:
        raise WindgraphError(
            f"trajectories file {os.fspath(path)!r}: unknown extension {suffix or '(none)'!r} "
            f"(expected one of {', '.join(TRAJECTORY_FORMATS)})"
        )
    return path


def write_trajectories(result: SimulationResult, path: str | os.PathLike) -> Path:
    """Write every UAV's trajectory to ``path``: CSV (``uav,t,x1,x2,u1,u2``) or ``.npz``.

    The format follows the extension; the file is written whole or not at all.
    """
    path = check_trajectory_path(path)
    suffix = path.suffix.lower()
    table = trajectory_table(result)
    if suffix == ".csv":
        buf = io.StringIO()
        buf.write("uav,t,x1,x2,u1,u2\n")
        np.savetxt(buf, table, fmt=["%d", "%.6f", "%.9g", "%.9g", "%.9g", "%.9g"], delimiter=",")
        data = buf.getvalue().encode()
        atomic_write(path, lambda f: f.write(data))
    else:
        arrays: dict[str, Any] = {"uav": table[:, 0].astype(np.int32), "t": table[:, 1],
                                  "position": table[:, 2:4], "control": table[:, 4:6],
                                  "summary": np.array(json.dumps(result.to_dict()))}
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))
    return path


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically."""
    data = text.encode("utf-8")
    atomic_write(Path(path), lambda f: f.write(data))
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write JSON atomically (inf/nan written as null)."""
    return write_text(path, json.dumps(_clean(obj), indent=2) + "\n")


def _clean(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj

"""Writing results to files, always atomically (a file is whole or absent)."""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import WindgraphError
from ..online.simulation import SimulationResult
from .files import OutputKind, atomic_write, check_overwrite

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


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write a text file atomically."""
    data = text.encode("utf-8")
    atomic_write(Path(path), lambda f: f.write(data))
    return Path(path)


def json_text(obj: Any) -> str:
    """Strict JSON of ``obj``, indented (inf/nan written as null), with a final newline."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n"


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write JSON atomically (inf/nan written as null)."""
    return write_text(path, json_text(obj))


def json_safe(record: Any) -> Any:
    """``record`` with every non-finite float replaced by ``None``, the reason recorded.

    Each dict that held such a value gains ``"null_reasons": {key: "inf" | "-inf" |
    "nan"}`` (for a list, one reason per item, comma-separated, empty for the finite
    ones), so a reader knows why a number is missing. numpy scalars become Python
    numbers. The result passes ``json.dumps(..., allow_nan=False)``.
    """
    def walk(obj: Any) -> tuple[Any, str | None]:
        if isinstance(obj, np.generic):
            obj = obj.item()
        if isinstance(obj, float):
            if np.isfinite(obj):
                return obj, None
            return None, "nan" if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
        if isinstance(obj, dict):
            out: dict[str, Any] = {}
            reasons: dict[str, str] = dict(obj.get("null_reasons") or {})
            for k, v in obj.items():
                if k == "null_reasons":
                    continue
                value, why = walk(v)
                out[k] = value
                if why is not None:
                    reasons[str(k)] = why
            if reasons:
                out["null_reasons"] = reasons
            return out, None
        if isinstance(obj, list | tuple):
            items, whys = [], []
            for v in obj:
                value, why = walk(v)
                items.append(value)
                whys.append(why)
            if any(w is not None for w in whys):
                return items, ",".join("" if w is None else w for w in whys)
            return items, None
        return obj, None

    return walk(record)[0]


def json_dumps(record: Any, **kwargs: Any) -> str:
    """Strictly valid JSON (no ``NaN``/``Infinity`` tokens): :func:`json_safe`, then
    ``json.dumps(..., allow_nan=False)``."""
    return json.dumps(json_safe(record), allow_nan=False, **kwargs)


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

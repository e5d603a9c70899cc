"""Write scenario dictionaries as TOML (the subset scenarios use), for CLI tests and the fuzzer."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {v!r} as TOML")


def to_toml(scenario: Mapping[str, Any]) -> str:
    """TOML text of a scenario mapping: top-level tables, ``[[barrier]]`` arrays of tables."""
    lines: list[str] = []
    for key, table in scenario.items():
        if isinstance(table, list) and table and all(isinstance(t, Mapping) for t in table):
            for t in table:
                lines.append(f"[[{key}]]")
                lines += [f"{json.dumps(str(k))} = {_value(v)}" for k, v in t.items()]
        elif isinstance(table, Mapping):
            lines.append(f"[{json.dumps(str(key))}]")
            lines += [f"{json.dumps(str(k))} = {_value(v)}" for k, v in table.items()]
        else:
            lines.insert(0, f"{json.dumps(str(key))} = {_value(table)}")
    return "\n".join(lines) + "\n"


def small_scenario(**sections: Any) -> dict[str, Any]:
    """A valid 11 x 11 scenario on [0, 20]^2 (time cost, box control, uniform wind),
    with any section replaced by the keyword of its name."""
    base: dict[str, Any] = {
        "domain": {"bounds": [[0.0, 20.0], [0.0, 20.0]]},
        "grid": {"nodes": [11, 11], "radius": 3.0},
        "wind": {"kind": "uniform", "velocity": [1.0, 0.5]},
        "control": {"kind": "box", "umax": [5.0, 5.0]},
        "cost": {"kind": "time"},
        "fleet": {"starts": [[0.0, 0.0]], "targets": [[0.0, 20.0]]},
        "simulation": {"dt": 0.01, "max_time": 50.0},
    }
    base.update(sections)
    return {k: v for k, v in base.items() if v is not None}

"""Strict JSON of records: no ``NaN``/``Infinity`` tokens, and the reason of every null.

Used by the command line's ``--json`` records and by ``windgraph reproduce``'s JSON files.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def json_text(obj: Any) -> str:
    """Strict JSON of ``obj``, indented, with a final newline (:func:`json_dumps`: inf
    and nan written as null, the reason in ``null_reasons``)."""
    return json_dumps(obj, indent=2) + "\n"


def json_safe(record: Any) -> Any:
    """``record`` with every non-finite float replaced by ``None``, the reason recorded.

    Each dict that held such a value gains ``"null_reasons": {key: "inf" | "-inf" |
    "nan"}`` (for a list of numbers, one reason per item, comma-separated, empty for the
    finite ones; for a list holding lists, such as a matrix, a list of its items'
    reasons: ``[",inf", ""]``), so a reader knows why a number is missing. numpy scalars
    become Python numbers. The result passes ``json.dumps(..., allow_nan=False)``.
    """
    def walk(obj: Any) -> tuple[Any, Any]:
        if isinstance(obj, np.generic):
            obj = obj.item()
        if isinstance(obj, float):
            if np.isfinite(obj):
                return obj, None
            return None, "nan" if np.isnan(obj) else ("inf" if obj > 0 else "-inf")
        if isinstance(obj, dict):
            out: dict[str, Any] = {}
            reasons: dict[str, Any] = dict(obj.get("null_reasons") or {})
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
                if any(isinstance(v, list | tuple) for v in items):  # a row's reasons
                    return items, ["" if w is None else w for w in whys]  # hold commas
                return items, ",".join("" if w is None else w for w in whys)
            return items, None
        return obj, None

    return walk(record)[0]


def json_dumps(record: Any, **kwargs: Any) -> str:
    """Strictly valid JSON (no ``NaN``/``Infinity`` tokens): :func:`json_safe`, then
    ``json.dumps(..., allow_nan=False)``."""
    return json.dumps(json_safe(record), allow_nan=False, **kwargs)

"""The paper's Section 4: its two examples, four parameter sets, and its reported numbers.

:func:`paper_scenario` builds the scenario of the time-optimal (4.1) or fuel-optimal
(4.2) example at one parameter set; the files in ``examples/`` are the same scenarios in
TOML. The ``PAPER_*`` tables are the values *printed in the paper* (Tables 1 and 2), kept
only to be shown beside windgraph's own results; nothing is computed from them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Literal

from ..io.scenario import Scenario, scenario_from_dict

ProblemName = Literal["time", "fuel"]
PROBLEMS: tuple[ProblemName, ...] = ("time", "fuel")


@dataclass(frozen=True)
class ParameterSet:
    """Mesh size ``s`` and adjacent radius ``r`` of one column of Tables 1-2."""

    label: str  #: as the paper writes it, e.g. "s=4, r=4√2"
    tag: str  #: file-name tag, e.g. "s4"
    s: float
    r: float

    @property
    def nodes(self) -> int:
        """Nodes per axis of the paper's 200 x 200 area."""
        return round(200.0 / self.s) + 1


PARAMETER_SETS: tuple[ParameterSet, ...] = (
    ParameterSet("s=4, r=4√2", "s4", 4.0, 4.0 * math.sqrt(2.0)),
    ParameterSet("s=2, r=2√5", "s2", 2.0, 2.0 * math.sqrt(5.0)),
    ParameterSet("s=4/3, r=16/3", "s4-3", 4.0 / 3.0, 16.0 / 3.0),
    ParameterSet("s=1, r=5", "s1", 1.0, 5.0),
)

STARTS: dict[ProblemName, list[list[float]]] = {
    "time": [[-100.0, -10.0], [-100.0, 10.0], [-80.0, -10.0], [-80.0, 10.0]],
    "fuel": [[100.0, 0.0], [80.0, 0.0], [60.0, 0.0], [40.0, 0.0]],
}
TARGETS: dict[ProblemName, list[list[float]]] = {
    "time": [[90.0, 50.0], [90.0, 25.0], [40.0, -70.0], [50.0, -80.0]],
    "fuel": [[-80.0, 20.0], [-60.0, 20.0], [70.0, 20.0], [50.0, 30.0]],
}
OMEGA = 0.08  #: eq. 12
UMAX = 10.0  #: the box control set |u_k| <= 10
WEDGE = {"a": [[-8.0, 1.0], [8.0, 1.0]], "b": [60.0, 60.0]}  #: x2 > 8|x1| + 60

#: The paper's Table 1 (time) and Table 2 (fuel): for each parameter set (by tag), the
#: target assigned to each UAV (index into TARGETS) and the estimated cost it printed.
PAPER_ASSIGNMENT: dict[ProblemName, dict[str, list[int]]] = {
    "time": {"s4": [3, 0, 2, 1], "s2": [0, 1, 2, 3], "s4-3": [0, 1, 2, 3], "s1": [0, 1, 2, 3]},
    "fuel": {"s4": [1, 0, 2, 3], "s2": [0, 1, 2, 3], "s4-3": [0, 1, 2, 3], "s1": [0, 1, 2, 3]},
}
PAPER_COST: dict[ProblemName, dict[str, list[float]]] = {
    "time": {
        "s4": [17.71, 13.39, 14.94, 12.39],
        "s2": [13.58, 13.45, 13.65, 14.59],
        "s4-3": [13.37, 13.24, 13.23, 14.04],
        "s1": [13.27, 13.14, 13.00, 13.82],
    },
    "fuel": {
        "s4": [60.75, 53.52, 41.62, 46.73],
        "s2": [26.55, 24.37, 41.22, 26.03],
        "s4-3": [19.24, 18.67, 15.01, 19.21],
        "s1": [17.56, 16.76, 14.03, 18.32],
    },
}


def paper_scenario_dict(problem: ProblemName, params: ParameterSet) -> dict[str, Any]:
    """The scenario mapping (as parsed from TOML) of one example and parameter set."""
    if problem not in PROBLEMS:
        raise ValueError(f"problem must be one of {', '.join(PROBLEMS)}, got {problem!r}")
    n = params.nodes
    return copy.deepcopy({
        "domain": {"bounds": [[-100.0, 100.0], [-100.0, 100.0]]},
        "grid": {"nodes": [n, n], "radius": params.r},
        "wind": {"kind": "rotation", "omega": OMEGA},
        "control": {"kind": "box", "umax": [UMAX, UMAX]},
        "cost": {"kind": problem},
        "barrier": [{"kind": "halfplanes", **WEDGE}],
        "fleet": {"starts": STARTS[problem], "targets": TARGETS[problem],
                  "assignment": "permutations"},
        "simulation": {"dt": 0.001},
    })  # a fresh mapping: callers may edit it


def paper_scenario(problem: ProblemName, params: ParameterSet | str) -> Scenario:
    """Scenario of the paper's example ``problem`` at a parameter set (object or tag)."""
    if isinstance(params, str):
        by_tag = {p.tag: p for p in PARAMETER_SETS}
        if params not in by_tag:
            raise ValueError(f"unknown parameter set {params!r} (expected one of "
                             f"{', '.join(by_tag)})")
        params = by_tag[params]
    return scenario_from_dict(paper_scenario_dict(problem, params),
                              source=f"paper:{problem}:{params.tag}")

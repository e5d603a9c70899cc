"""The clean-outcome fuzzer, run long: how many inputs it tried, and what it found.

Usage::

    python bench/fuzz.py [--examples N] [--seed S]      (or: make fuzz)

Workload: ``N`` random scenarios through random commands (``costs``, ``plan``,
``simulate``, ``roadmap``) in-process, ``N`` random formula pairs, and ``N`` random
mutations of a valid roadmap file loaded directly and reused through ``--roadmap``
(strategies in ``tests/fuzz_harness.py``). Every run must end with a result or exactly
one ``windgraph: error:`` line and exit 2, in bounded memory. Prints one JSON object:
inputs tried per target, outcomes (results, clean errors), and every violation found
(input and what went wrong), then exits 1 if anything was found.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from fuzz_harness import (  # noqa: E402
    check_roadmap_bytes,
    check_scenario,
    command_lines,
    formulas,
    mutated_bytes,
    reference_roadmap,
    scenarios,
)
from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=500, help="inputs per target")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed (reproducible)")
    args = parser.parse_args()
    found: list[dict] = []
    tried: collections.Counter = collections.Counter()
    outcomes: collections.Counter = collections.Counter()
    cfg = settings(max_examples=args.examples, deadline=None, database=None,
                   phases=[Phase.generate], derandomize=False,
                   suppress_health_check=list(HealthCheck))
    t0 = time.perf_counter()

    @seed(args.seed)
    @cfg
    @given(scenario=scenarios(), command=command_lines())
    def fuzz_scenarios(scenario, command):
        tried["scenarios"] += 1
        problem, outcome = check_scenario(scenario, *command)
        outcomes[f"{command[0]} exit {outcome.code}"] += 1
        if problem is not None:
            found.append({"target": "scenario", "command": command, "scenario": repr(scenario),
                          "problem": problem})

    @seed(args.seed)
    @cfg
    @given(w1=formulas, w2=formulas)
    def fuzz_formulas(w1, w2):
        import numpy as np

        from windgraph import ExpressionWind, WindgraphError

        tried["formulas"] += 1
        try:
            wind = ExpressionWind(w1, w2)
        except WindgraphError:
            outcomes["formula refused"] += 1
            return
        except Exception as exc:
            found.append({"target": "formula", "w1": w1, "w2": w2,
                          "problem": f"{type(exc).__name__}: {exc}"[:300]})
            return
        outcomes["formula accepted"] += 1
        p = np.array([[0.5, -2.0], [3.0, 7.0]])
        before = p.copy()
        out = wind(p)
        if out.shape != p.shape or out.dtype != np.float64 or not np.array_equal(p, before):
            found.append({"target": "formula", "w1": w1, "w2": w2,
                          "problem": "wrote into the positions or wrong output"})

    with tempfile.TemporaryDirectory() as tmp:
        scenario_path, original = reference_roadmap(Path(tmp))

        @seed(args.seed)
        @cfg
        @given(data=st.data())
        def fuzz_roadmaps(data):
            tried["roadmap files"] += 1
            blob = data.draw(mutated_bytes(original))
            problem = check_roadmap_bytes(scenario_path, blob)
            outcomes["roadmap file ok" if problem is None else "roadmap file violation"] += 1
            if problem is not None:
                found.append({"target": "roadmap bytes", "size": len(blob),
                              "head": blob[:64].hex(), "problem": problem})

        for fn in (fuzz_formulas, fuzz_roadmaps, fuzz_scenarios):
            fn()
    print(json.dumps({
        "workload": f"{args.examples} inputs per target (scenarios through the CLI, formula "
                    "pairs, mutated roadmap files)",
        "inputs_tried": dict(tried), "total_inputs": sum(tried.values()),
        "outcomes": dict(sorted(outcomes.items())),
        "violations": len(found),
        "violation_kinds": dict(collections.Counter(
            f"{f['target']}: {f['problem'][:70]}" for f in found).most_common(30)),
        "found": found[:50],
        "seconds": round(time.perf_counter() - t0, 1),
    }, indent=1))
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())

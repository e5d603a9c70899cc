"""Command-line start-up: whole-process wall time of ``windgraph`` commands.

``python bench/startup.py [--baseline SRC] [--repeat N]`` prints one JSON record.

Workloads, each a fresh ``python -m windgraph.cli`` process (so the imports are paid
every time, as a user pays them):

* ``help``: ``windgraph --help`` (argument parsing only);
* ``costs``: ``windgraph costs examples/time_s1.toml --json`` (the paper's s = 1 time
  example: 40,401 nodes, 3.1 million edges, four target fields);
* ``import``: ``import windgraph.cli``, as ``python -X importtime`` reports it (the
  cumulative microseconds of the ``windgraph.cli`` import, start-up work excluded);
* ``python``: ``python -c pass``, the interpreter's own start-up, for reference.

With ``--baseline SRC`` the same workloads run with ``PYTHONPATH=SRC`` too (another
checkout's ``src``), interleaved run by run with this checkout's so that both see the
same machine load, and the speed-ups are reported: the ratio of the medians, and the
median of the run-by-run ratios (``speedup_paired_median``: each baseline run against
the current run beside it, which cancels the drift of a shared machine's speed over the
minutes a record takes). Times are the median and the minimum of ``--repeat`` runs, in
seconds (every run's in ``walls_s``): wall time, and the CPU time (user + system) of the
process and its workers (a command builds its graph in a forked worker while it imports
scipy, ``windgraph.offline.background``: its CPU time exceeds its wall time), with
bytecode caches (written by a warm-up run into a temporary directory, not into the
checkouts). No test asserts a time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "examples" / "time_s1.toml"


def _commands(scenario: Path) -> dict[str, list[str]]:
    cli = [sys.executable, "-m", "windgraph.cli"]
    return {
        "python": [sys.executable, "-c", "pass"],
        "help": [*cli, "--help"],
        "costs": [*cli, "costs", str(scenario), "--json"],
    }


#: Bytecode caches of the timed runs (kept out of the checkouts), as an installed
#: windgraph has them: the warm-up run writes them, the timed runs read them.
_PYCACHE = tempfile.mkdtemp(prefix="windgraph-startup-pycache-")


def _env(src: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    return {**env, "PYTHONPATH": str(src), "PYTHONPYCACHEPREFIX": _PYCACHE}


def _run(command: list[str], src: Path) -> tuple[float, float]:
    """Wall seconds and CPU seconds (user + system) of one run of ``command``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(command, env=_env(src), cwd=REPO, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _import_us(src: Path) -> int:
    """Cumulative microseconds of ``import windgraph.cli`` (``-X importtime``)."""
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", "import windgraph.cli"],
                          env=_env(src), cwd=REPO, check=True, capture_output=True, text=True)
    for line in done.stderr.splitlines():
        match = re.match(r"import time:\s*\d+\s*\|\s*(\d+)\s*\|\s*windgraph\.cli$", line)
        if match:
            return int(match.group(1))
    raise RuntimeError("windgraph.cli not found in the -X importtime output")


def _summary(values: list[float]) -> dict[str, float]:
    return {"median_s": round(statistics.median(values), 4), "min_s": round(min(values), 4)}


def measure(sources: dict[str, Path], repeat: int, scenario: Path = SCENARIO) -> dict:
    """Median and minimum wall times per source and workload (interleaved runs)."""
    commands = _commands(scenario)
    walls: dict[str, dict[str, list[float]]] = {s: {w: [] for w in commands} for s in sources}
    cpus: dict[str, dict[str, list[float]]] = {s: {w: [] for w in commands} for s in sources}
    imports: dict[str, list[int]] = {s: [] for s in sources}
    for src in sources.values():  # warm the page cache and the bytecode caches
        for command in commands.values():
            _run(command, src)
    for _ in range(repeat):
        for name, src in sources.items():
            for workload, command in commands.items():
                wall, cpu = _run(command, src)
                walls[name][workload].append(wall)
                cpus[name][workload].append(cpu)
            imports[name].append(_import_us(src))
    out: dict = {}
    for name in sources:
        record = {w: {**_summary(v), "cpu_median_s": round(statistics.median(cpus[name][w]), 4),
                      "cpu_min_s": round(min(cpus[name][w]), 4),
                      "walls_s": [round(t, 4) for t in v]}
                  for w, v in walls[name].items()}
        record["import"] = {"median_us": int(statistics.median(imports[name])),
                            "min_us": min(imports[name])}
        out[name] = record
    return out


def record(baseline: Path | None, repeat: int, scenario: Path = SCENARIO) -> dict:
    sources = {"current": REPO / "src"}
    if baseline is not None:
        sources["baseline"] = baseline
    result: dict = {"workload": "startup", "repeat": repeat, "scenario": str(scenario),
                    "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                                "processor": platform.processor() or platform.machine()}}
    result.update(measure(sources, repeat, scenario))
    if baseline is not None:
        result["speedup_median"] = {
            w: round(result["baseline"][w]["median_s"] / result["current"][w]["median_s"], 2)
            for w in ("help", "costs")
        }
        result["speedup_cpu_median"] = {
            w: round(result["baseline"][w]["cpu_median_s"] / result["current"][w]["cpu_median_s"],
                     2)
            for w in ("help", "costs")
        }
        # run by run: each baseline run against the current run next to it, which cancels
        # the drift of a shared machine's speed over the minutes a record takes
        result["speedup_paired_median"] = {
            w: round(statistics.median(b / c for b, c in zip(
                result["baseline"][w]["walls_s"], result["current"][w]["walls_s"],
                strict=True)), 2)
            for w in ("help", "costs")
        }
        result["speedup_import"] = round(
            result["baseline"]["import"]["median_us"] / result["current"]["import"]["median_us"], 2)
    return result


def workloads(quick: bool) -> list[dict]:
    """For ``bench/run.py``: this checkout only."""
    return [record(None, 3 if quick else 10)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="another checkout's src directory")
    parser.add_argument("--repeat", type=int, default=15, help="runs per workload")
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    args = parser.parse_args(argv)
    try:
        print(json.dumps(record(args.baseline, args.repeat, args.scenario)))
    finally:
        shutil.rmtree(_PYCACHE, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

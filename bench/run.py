"""Run the benchmark suite: ``python bench/run.py [--quick] [--out FILE]``.

Prints one JSON record per workload (one line each). Every module of ``bench/`` that
exposes ``workloads(quick: bool) -> list[dict]`` is included: ``scale`` (the off-line
part at scale), ``online`` (the on-line guidance call) and ``geo`` (gridded wind, mission
export) when present. Each record says
the machine it was measured on. No test asserts a time.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

MODULES = ("scale", "online", "startup", "geo")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, under two minutes")
    parser.add_argument("--out", type=Path, help="also write the records (JSON lines) here")
    parser.add_argument("--only", nargs="*", choices=MODULES, help="run only these modules")
    args = parser.parse_args(argv)
    from _measure import machine

    host = machine()
    lines = []
    t0 = time.perf_counter()
    for name in args.only or MODULES:
        if not (HERE / f"{name}.py").exists():
            continue
        module = importlib.import_module(name)
        for record in module.workloads(args.quick):
            record = {"module": name, **record, "machine": host, "quick": args.quick}
            line = json.dumps(record)
            print(line, flush=True)
            lines.append(line)
    print(json.dumps({"suite_seconds": round(time.perf_counter() - t0, 1),
                      "quick": args.quick}), flush=True)
    if args.out:
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Command-line start-up: each command imports only what it needs (no time is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import EXAMPLES

PROBE = """
import contextlib, io, json, sys
from windgraph.cli import main
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main(sys.argv[1:])
print(json.dumps(sorted(sys.modules)))
"""


def loaded_modules(*argv: str) -> set[str]:
    """Modules loaded by ``windgraph ARGV`` in a fresh interpreter."""
    done = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True,
                          text=True, check=True, timeout=300)
    return set(json.loads(done.stdout.splitlines()[-1]))


def test_help_loads_neither_numpy_nor_scipy():
    loaded = loaded_modules("--help")
    assert not {m.split(".")[0] for m in loaded} & {"numpy", "scipy", "shapely", "matplotlib"}
    assert {m for m in loaded if m.startswith("windgraph")} == {
        "windgraph", "windgraph.cli", "windgraph.errors", "windgraph.options"}


def test_costs_loads_no_optimiser_plotting_or_compiled_code():
    loaded = loaded_modules("costs", str(EXAMPLES / "time_s4.toml"), "--json")
    unused = ("scipy.optimize", "matplotlib", "numba", "windgraph.optimal", "windgraph.paper",
              "windgraph.refine", "windgraph._compiled.kernels")
    assert not [m for m in loaded if m.startswith(unused)]
    assert "scipy.sparse.csgraph" in loaded  # what it does use

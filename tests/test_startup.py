"""Command-line start-up: each command imports only what it needs (no time is asserted)."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import EXAMPLES, REPO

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


def _env(**extra: str) -> dict[str, str]:
    """This environment without the variables that choose BLAS threads, plus ``extra``."""
    import os

    from windgraph.cli import BLAS_THREAD_VARIABLES

    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    return {**env, **extra}


BLAS_PROBE = """
import os
from windgraph.cli import _one_blas_thread
_one_blas_thread()
print(os.environ.get("OPENBLAS_NUM_THREADS"))
"""


def test_cli_runs_blas_on_one_thread_unless_the_user_chose():
    def chosen(**extra: str) -> str:
        done = subprocess.run([sys.executable, "-c", BLAS_PROBE], env=_env(**extra),
                              capture_output=True, text=True, check=True, timeout=120)
        return done.stdout.strip()

    assert chosen() == "1"
    assert chosen(OMP_NUM_THREADS="3") == "None"  # the user's choice is kept
    assert chosen(OPENBLAS_NUM_THREADS="4") == "4"


RUN_PROBE = """
import contextlib, gc, io, json, sys
from windgraph import cli
sys.argv = ["windgraph", *sys.argv[1:]]
out = io.StringIO()
with contextlib.redirect_stdout(out):
    after_main = (cli.main(sys.argv[1:]), gc.get_freeze_count())
    after_run = (cli.run(), gc.get_freeze_count())
print(json.dumps([after_main, after_run, out.getvalue()]))
"""


def test_the_program_freezes_its_objects_before_exit_and_main_does_not():
    import tomllib

    def probe(*argv: str) -> list:
        done = subprocess.run([sys.executable, "-c", RUN_PROBE, *argv], capture_output=True,
                              text=True, check=True, timeout=300)
        return json.loads(done.stdout.splitlines()[-1])

    (main_code, main_frozen), (run_code, run_frozen), out = probe(
        "costs", str(EXAMPLES / "time_s4.toml"), "--json")
    assert (main_code, run_code) == (0, 0)
    assert main_frozen == 0 < run_frozen  # main leaves a calling program's collector alone
    first, second = out[: len(out) // 2], out[len(out) // 2 :]
    assert first == second and json.loads(first)  # the same record, twice
    (main_code, _), (run_code, _), _ = probe("costs", "no-such-file.toml")
    assert main_code == run_code == 2  # the exit status is main's
    with open(REPO / "pyproject.toml", "rb") as project:
        assert tomllib.load(project)["project"]["scripts"] == {"windgraph": "windgraph.cli:run"}


FORK_PROBE = """
import sys
from windgraph.cli import _one_blas_thread, _graph_while_loading
_one_blas_thread()
from windgraph import build_graph, load_scenario
scenario = load_scenario(sys.argv[1])
graph = _graph_while_loading(scenario, "dijkstra", 2**33)
if graph is None:
    print("built here")
else:
    expected = build_graph(scenario.problem, orientation="reverse").matrix
    same = all((getattr(graph.matrix, a) == getattr(expected, a)).all()
               for a in ("data", "indices", "indptr"))
    print("forked", same)
"""


def test_cli_builds_the_graph_in_a_worker_while_it_imports_scipy():
    import platform

    def probe(**extra: str) -> str:
        done = subprocess.run([sys.executable, "-c", FORK_PROBE,
                               str(EXAMPLES / "time_s4.toml")], env=_env(**extra),
                              capture_output=True, text=True, check=True, timeout=300)
        return done.stdout.strip()

    # a process with BLAS threads does not fork (they may hold locks), and builds here
    assert probe(OPENBLAS_NUM_THREADS="2") == "built here"
    assert probe() == ("forked True" if platform.system() == "Linux" else "built here")


def test_cli_outputs_are_the_same_with_and_without_workers():
    # forked graph build and searches (the default), against neither (BLAS threads)
    for command in ("costs", "plan", "simulate"):
        outputs = []
        for extra in ({}, {"OPENBLAS_NUM_THREADS": "2"}):
            done = subprocess.run([sys.executable, "-m", "windgraph.cli", command,
                                   str(EXAMPLES / "fuel_s4.toml"), "--json"],
                                  env=_env(**extra), capture_output=True, text=True,
                                  check=True, timeout=300)
            outputs.append(done.stdout)
        assert outputs[0] == outputs[1], command
        assert json.loads(outputs[0])  # a record, not an empty output


def _many_targets_scenario(tmp_path, k: int = 100):
    """time_s4's grid and wind with one UAV and ``k`` targets on distinct nodes."""
    text = (EXAMPLES / "time_s4.toml").read_text()
    fleet = text.index("[fleet]")
    targets = [[-96.0 + 8.0 * (i % 25), -96.0 + 8.0 * (i // 25)] for i in range(k)]
    path = tmp_path / "many.toml"
    path.write_text(text[:fleet] + f"[fleet]\nstarts = [[100.0, 0.0]]\ntargets = {targets}\n"
                    'assignment = "hungarian"\n')
    return path


def test_cli_memory_limit_counts_the_graph_a_worker_builds(tmp_path):
    # Roadmap.build counts a given graph as built: the graph from the forked worker must
    # not leave the roadmap's estimate (fields and graph together) unchecked
    from windgraph import load_scenario
    from windgraph.resources import fields_bytes, stencil_counts

    path = _many_targets_scenario(tmp_path)
    problem = load_scenario(path).problem
    grid = problem.grid
    _, pairs = stencil_counts(grid.spacing, grid.shape, problem.radius)
    fields, graph = fields_bytes(grid.n_nodes, 100), pairs * 12.0 + (grid.n_nodes + 1) * 12.0
    limit = float(fields + graph / 2) / 2**30  # the fields fit, fields and graph do not
    for extra in ({}, {"OPENBLAS_NUM_THREADS": "2"}):  # forking, and not
        done = subprocess.run([sys.executable, "-m", "windgraph.cli", "costs", str(path),
                               "--json", "--memory-limit", repr(limit)], env=_env(**extra),
                              capture_output=True, text=True, timeout=300)
        assert (done.returncode, done.stdout) == (2, ""), extra
        assert "the roadmap of 100 targets" in done.stderr and "graph" in done.stderr, extra


RLIMIT_PROBE = """
from windgraph.forking import fork_here, processes_available
print(fork_here(), processes_available())
"""


def test_no_worker_forks_under_an_address_space_limit():
    # `ulimit -v`: the background graph's shared mapping, made before scipy is imported,
    # could leave OpenBLAS's initialisation too little room, where it spins forever
    import platform
    import resource

    if platform.system() != "Linux":
        import pytest

        pytest.skip("workers fork on Linux only")

    def probe(limit: int | None) -> str:
        def preexec() -> None:
            if limit is not None:
                resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

        done = subprocess.run([sys.executable, "-c", RLIMIT_PROBE], env=_env(),
                              capture_output=True, text=True, check=True, timeout=120,
                              preexec_fn=preexec)
        return done.stdout.strip()

    assert probe(None) == "True True"
    assert probe(2**42) == "False True"  # 4 TiB: the limit itself, not its size, counts


ORDER_PROBE = """
import contextlib, io, sys
from windgraph.offline import roadmap
build, seen = roadmap.build_graph, []
def spy(*args, **kwargs):
    seen.append("scipy.sparse.csgraph" in sys.modules)
    return build(*args, **kwargs)
roadmap.build_graph = spy
from windgraph.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(sys.argv[1:])
print(code, seen)
"""


def test_cli_loads_scipy_before_the_graph_under_an_address_space_limit(tmp_path):
    # as before scipy was imported where used: OpenBLAS (which scipy's shortest paths
    # load) retries its initial mmap forever where a large graph left it too little room
    import platform
    import resource

    if platform.system() != "Linux":
        import pytest

        pytest.skip("RLIMIT_AS is Linux's here")

    def limited() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (2**42, 2**42))

    for command in ("costs", "roadmap"):
        extra = ["--json"] if command == "costs" else ["--out", str(tmp_path / "r.npz"),
                                                         "--quiet"]
        done = subprocess.run([sys.executable, "-c", ORDER_PROBE, command,
                               str(EXAMPLES / "time_s4.toml"), *extra], env=_env(),
                              capture_output=True, text=True, timeout=300,
                              preexec_fn=limited)
        assert done.stdout.strip() == "0 [True]", (command, done.stderr[-2000:])

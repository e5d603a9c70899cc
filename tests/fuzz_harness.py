"""The clean-outcome fuzzer: random scenarios, formulas and roadmap bytes through the CLI.

The contract (issue 12): every run of ``windgraph`` ends either with a result (exit 0, or
1 for a simulation in which some UAV did not arrive; ``--json`` output strictly valid) or
with exactly one ``windgraph: error: ...`` line on stderr, nothing on stdout, exit 2. No
traceback, no other exception, nothing written where it should not be, and bounded
time and memory: every run passes a small ``--memory-limit`` and simulation settings
whose valid combinations are a few thousand steps, so a run that respects its estimates
is quick.

Used by ``tests/test_fuzz.py`` (a few dozen inputs, seconds) and ``bench/fuzz.py`` (a
longer run that counts what it tried and found).
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import random
import tempfile
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st
from scenario_toml import small_scenario, to_toml

from windgraph import Roadmap, WindgraphError, scenario_from_dict
from windgraph.cli import main

#: ``--memory-limit`` of every fuzzed run, GiB: a few MB of fields and graph.
FUZZ_MEMORY_GIB = 0.005
#: Python-tracked allocations a run may peak at (bytes): the limit plus a margin for
#: what the estimates do not count (scenario parsing, small temporaries).
FUZZ_PEAK_BYTES = 96 * 2**20

# --- values ---------------------------------------------------------------------------
NASTY_FLOATS = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 5.0, 20.0, 1e-300, 5e-324, 1e-12, 1e12,
                1e17, 1e154, 1e308, -1e308, math.inf, -math.inf, math.nan, 2.0**53]
NASTY_INTS = [0, 1, 2, 3, -1, -(2**63), 2**31, 2**40, 10**6, 11, 100000]
NASTY_STRINGS = ["", "x", "rotation", "uniform", "expression", "box", "disk", "time",
                 "fuel", "polygon", "circle", "halfplanes", "hungarian", "bottleneck",
                 "\x00", "é" * 3, "9" * 400]

scalars = st.one_of(
    st.sampled_from(NASTY_FLOATS), st.sampled_from(NASTY_INTS), st.sampled_from(NASTY_STRINGS),
    st.booleans(), st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(["kind", "x", "a"]), inner,
                                                 max_size=2)), max_leaves=8)

# --- formulas -------------------------------------------------------------------------
FUNCTIONS = ["sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh",
             "tanh", "exp", "log", "log10", "sqrt", "abs", "hypot", "minimum", "maximum",
             "sign", "floor", "ceil"]
JUNK = ["__import__('os')", "x1.real", "().__class__", "open('f')", "x3", "[x1][0]", "'a'",
        "True", "1j", "x1 if x2 else 0", "lambda: 1", "x1 < x2", "x1 // 2", "(x1 := 3)",
        "sin(x1, out=x2)", "sin", "x1 @ x2", "{}", "...", "x1; x2", "x1\n+x2"]
atoms = st.one_of(st.sampled_from(["x1", "x2", "pi", "e", "0", "1", "2.5", "1e309", "1e-320",
                                   "9**9**9", "(-8)", "0.0"]),
                  st.floats(allow_nan=False, allow_infinity=False).map(repr),
                  st.sampled_from(JUNK))


def _combine(inner):
    return st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**", "%"]), inner).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"),
        st.tuples(st.sampled_from(["-", "+"]), inner).map(lambda t: f"{t[0]}{t[1]}"),
        st.tuples(st.sampled_from(FUNCTIONS), st.lists(inner, min_size=0, max_size=3)).map(
            lambda t: f"{t[0]}({', '.join(t[1])})"),
    )


formulas = st.one_of(st.recursive(atoms, _combine, max_leaves=12),
                     st.integers(1, 3000).map(lambda n: "+".join(["x1"] * n)),
                     st.integers(1, 400).map(lambda n: "(" * n + "x1" + ")" * n),
                     st.text(max_size=40))

# --- scenarios --------------------------------------------------------------------------
#: Simulation settings: valid combinations fly at most a few thousand steps.
DTS = [0.01, 0.05, 0.2, 1e-300, 0.0, -1.0, math.nan, math.inf, "x"]
MAX_TIMES = [5.0, 20.0, 1e30, -1.0, math.nan, math.inf, 0.0]

KEY_PATHS = [
    ("domain", "bounds"), ("grid", "nodes"), ("grid", "radius"), ("wind", "kind"),
    ("wind", "velocity"), ("wind", "omega"), ("wind", "w1"), ("wind", "w2"),
    ("control", "kind"), ("control", "umax"), ("control", "speed"), ("cost", "kind"),
    ("fleet", "starts"), ("fleet", "targets"), ("fleet", "assignment"),
]

SECTION_VARIANTS = {
    "wind": [{"kind": "rotation", "omega": 0.08}, {"kind": "uniform", "velocity": [5.0, 0.0]},
             {"kind": "expression", "w1": "2*sin(x2/5)", "w2": "cos(x1/7)"}],
    "control": [{"kind": "disk", "speed": 5.0}, {"kind": "box", "umax": [5.0, 5.0]},
                {"kind": "box", "umax": [1.0, 1.0]}],
    "cost": [{"kind": "fuel"}, {"kind": "time"}],
    "grid": [{"nodes": [2, 2], "radius": 30.0}, {"nodes": [21, 21], "radius": 1.5},
             {"nodes": [5, 40], "radius": 6.0}],
    "barrier": [[{"kind": "circle", "center": [10.0, 10.0], "radius": 3.0}],
                [{"kind": "halfplanes", "a": [[-8.0, 1.0], [8.0, 1.0]], "b": [-70.0, 90.0]}],
                [{"kind": "polygon", "vertices": [[8.0, 8.0], [12.0, 8.0], [10.0, 12.0]]}]],
}


@st.composite
def scenarios(draw) -> dict[str, Any]:
    """A small valid scenario with a few random mutations (values, kinds, keys)."""
    sc = small_scenario()
    for section, variants in SECTION_VARIANTS.items():
        if draw(st.booleans()):
            sc[section] = draw(st.sampled_from(variants))
    for _ in range(draw(st.integers(0, 3))):
        what = draw(st.integers(0, 6))
        if what == 0:  # a value replaced by anything
            section, key = draw(st.sampled_from(KEY_PATHS))
            if isinstance(sc.get(section), dict):
                sc[section] = {**sc[section], key: draw(values)}
        elif what == 1:  # a formula wind
            sc["wind"] = {"kind": "expression", "w1": draw(formulas), "w2": draw(formulas)}
        elif what == 2:  # a key removed or an unknown one added
            section = draw(st.sampled_from(sorted(sc)))
            if draw(st.booleans()):
                del sc[section]
            elif isinstance(sc[section], dict):
                sc[section] = {**sc[section], draw(st.sampled_from(["bogus", "kind"])):
                               draw(values)}
        elif what == 3:  # extreme numbers where numbers meet integers
            sc["grid"] = {"nodes": [draw(st.sampled_from(NASTY_INTS)),
                                    draw(st.sampled_from(NASTY_INTS))],
                          "radius": draw(st.sampled_from(NASTY_FLOATS))}
        elif what == 4:
            b = draw(st.sampled_from(NASTY_FLOATS))
            sc["domain"] = {"bounds": [[b, b + draw(st.sampled_from([2.0, 20.0, 1e-300]))],
                                       [0.0, 20.0]]}
        elif what == 5:
            sc["simulation"] = {"dt": draw(st.sampled_from(DTS)),
                                "max_time": draw(st.sampled_from(MAX_TIMES))}
        else:  # the refinement's options (used with --refine)
            sc["refine"] = {draw(st.sampled_from(REFINE_KEYS)): draw(
                st.one_of(values, st.sampled_from(NASTY_INTS)))}
    return sc


#: Keys of a scenario's [refine] table (RefineOptions' fields, and one that is not).
REFINE_KEYS = ["method", "initial_segments", "max_segments", "rtol", "max_iterations",
               "drift_seeds", "drift_samples", "bogus"]


COMMANDS = ["costs", "plan", "simulate", "roadmap"]


@st.composite
def command_lines(draw) -> tuple[str, list[str]]:
    """A command and its options (the scenario path and output paths are added later)."""
    command = draw(st.sampled_from(COMMANDS))
    opts: list[str] = []
    if command != "roadmap":
        opts.append("--json")
        opts += ["--method", draw(st.sampled_from(["dijkstra", "floyd-warshall", "implicit"]))]
    if command in ("plan", "simulate") and draw(st.booleans()):
        opts.append("--refine")  # the refinement's own paths (CasADi formulas, NLPs)
    if command == "simulate":
        if draw(st.booleans()):
            opts += ["--dt", str(draw(st.sampled_from(DTS)))]
        opts += ["--mode", draw(st.sampled_from(["waypoint", "nearest"]))]
    if command == "roadmap":
        opts += ["--targets", draw(st.sampled_from(["fleet", "all"])),
                 "--format", draw(st.sampled_from(["npz", "dir"])), "--quiet"]
    return command, opts


# --- the contract -----------------------------------------------------------------------
@dataclass
class Outcome:
    """What one fuzzed run did."""

    code: int
    stdout: str
    stderr: str
    peak_bytes: int
    exception: BaseException | None = field(default=None)


def run_cli(argv: list[str]) -> Outcome:
    """Run ``windgraph argv`` in-process; any exception escaping ``main`` is recorded."""
    out, err = io.StringIO(), io.StringIO()
    tracemalloc.start()
    exception = None
    code = -1
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 2
    except Exception as exc:
        exception = exc
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return Outcome(code, out.getvalue(), err.getvalue(), peak, exception)


def contract_violation(o: Outcome, command: str) -> str | None:
    """``None`` when the outcome is clean, else what is wrong."""
    if o.exception is not None:
        return f"exception escaped: {type(o.exception).__name__}: {o.exception}"[:300]
    if o.peak_bytes > FUZZ_PEAK_BYTES:
        return f"peak memory {o.peak_bytes / 2**20:.0f} MiB"
    if "Traceback" in o.stderr:
        return "traceback on stderr"
    if o.code == 2:
        lines = o.stderr.splitlines()
        errors = [ln for ln in lines if ln.startswith("windgraph: error: ")]
        if len(errors) != 1 or lines[-1] != errors[0] or o.stdout:
            return f"exit 2 without exactly one final error line: {o.stderr[-300:]!r}"
        return None
    if o.code not in (0, 1) or (o.code == 1 and command != "simulate"):
        return f"exit status {o.code}"
    if "windgraph: error" in o.stderr:
        return "an error line with a success status"
    if command != "roadmap":
        try:
            json.loads(o.stdout, parse_constant=_refuse_constant)
        except ValueError as exc:
            return f"invalid JSON output: {exc}"
    return None


def _refuse_constant(name: str):
    raise ValueError(f"non-standard JSON token {name}")


def check_scenario(scenario: dict, command: str, opts: list[str]) -> tuple[str | None, Outcome]:
    """Run one fuzzed command on a scenario in a fresh folder; (violation, outcome)."""
    with tempfile.TemporaryDirectory(prefix="windgraph-fuzz-") as tmp:
        d = Path(tmp)
        path = d / "scenario.toml"
        try:
            text = to_toml(scenario)
        except TypeError:
            return None, Outcome(2, "", "", 0)
        path.write_text(text, encoding="utf-8")
        argv = [command, str(path), *opts, "--memory-limit", str(FUZZ_MEMORY_GIB)]
        if command == "roadmap":
            argv += ["--out", str(d / "out")]
        outcome = run_cli(argv)
        problem = contract_violation(outcome, command)
        if problem is None and path.read_text(encoding="utf-8") != text:
            problem = "the scenario file was changed"
        leftovers = [p.name for p in d.iterdir() if p.name.startswith(".")]
        if problem is None and leftovers:
            problem = f"temporary files left: {leftovers}"
        return problem, outcome


# --- roadmap bytes ----------------------------------------------------------------------
def reference_roadmap(directory: Path) -> tuple[Path, bytes]:
    """A small valid scenario file and the bytes of its roadmap."""
    sc = small_scenario()
    scenario = directory / "ref.toml"
    scenario.write_text(to_toml(sc))
    s = scenario_from_dict(sc)
    rm = Roadmap.build(s.problem, s.problem.grid.nearest_node(s.fleet.targets))
    rm_path = directory / "ref.npz"
    rm.save(rm_path)
    return scenario, rm_path.read_bytes()


@st.composite
def mutated_bytes(draw, original: bytes) -> bytes:
    """``original`` truncated, with bytes flipped, inserted or spliced."""
    data = bytearray(original)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.integers(0, 3))
        if op == 0 and data:
            data = data[: draw(st.integers(0, len(data)))]
        elif op == 1 and data:
            i = draw(st.integers(0, len(data) - 1))
            data[i] = draw(st.integers(0, 255))
        elif op == 2:
            i = draw(st.integers(0, len(data)))
            data[i:i] = draw(st.binary(max_size=16))
        elif data:  # overwrite a run with a number-like pattern (shape headers, sizes)
            i = draw(st.integers(0, len(data) - 1))
            data[i : i + 8] = draw(st.sampled_from([b"\xff" * 8, b"\0" * 8,
                                                    b"(99999999", b"'<f8'", b"True"]))
    return bytes(data)


def check_roadmap_bytes(scenario: Path, blob: bytes) -> str | None:
    """Load ``blob`` as a roadmap (a result or a WindgraphError) and reuse it via the CLI."""
    with tempfile.TemporaryDirectory(prefix="windgraph-fuzz-") as tmp:
        path = Path(tmp) / "rm.npz"
        path.write_bytes(blob)
        try:
            rm = Roadmap.load(path, mmap=random.random() < 0.5)
            if rm.n_nodes:
                np.asarray(rm.cost_to_go[:, :1])
        except WindgraphError:
            pass
        except Exception as exc:
            return f"Roadmap.load raised {type(exc).__name__}: {exc}"[:300]
        outcome = run_cli(["costs", str(scenario), "--json", "--roadmap", str(path),
                           "--memory-limit", str(FUZZ_MEMORY_GIB)])
        problem = contract_violation(outcome, "costs")
        if problem is None and outcome.code == 2 and path.read_bytes() != blob:
            problem = "a refused roadmap file was changed"
        if problem is None and outcome.code == 0:
            try:
                Roadmap.load(path)
            except WindgraphError as exc:
                problem = f"the rebuilt roadmap does not load: {exc}"
        return problem

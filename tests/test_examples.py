"""The ``Examples`` sections of the docstrings run, as doctests, and say what they print.

Every module of the package is searched (those that need an optional extra are skipped
when it is not installed); the main public functions must have an example.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest
from conftest import OPTIONAL_EXTRAS, has_module

import windgraph

#: Modules importable only with an optional extra: module -> the module it needs.
NEEDS = {
    "windgraph._compiled.kernels": "numba",
    "windgraph._compiled.flight": "numba",
}
MODULES = sorted(m.name for m in pkgutil.walk_packages(windgraph.__path__, "windgraph."))

#: The main public functions: each has an Examples section.
DOCUMENTED = ("load_scenario", "plan_fleet", "fly", "Roadmap.build", "build_graph",
              "solve_segments", "edge_costs", "assign", "FleetGuidance", "optimal_path")


def test_every_module_imports_without_the_optional_extras_it_does_not_need():
    extras = {module for module, _ in OPTIONAL_EXTRAS.values()}
    for name in MODULES:
        if name in NEEDS and not has_module(NEEDS[name]):
            continue
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:  # pragma: no cover - the failure being tested
            pytest.fail(f"importing {name} needs {exc.name}"
                        + (" (an optional extra)" if exc.name in extras else ""))


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    if name in NEEDS and not has_module(NEEDS[name]):
        pytest.skip(f"{name} needs {NEEDS[name]}")
    module = importlib.import_module(name)
    tests = [t for t in doctest.DocTestFinder(exclude_empty=True).find(module) if t.examples]
    if not tests:
        return  # nothing to run in this module
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    for test in tests:
        runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


def test_the_main_public_functions_have_examples():
    for dotted in DOCUMENTED:
        obj = windgraph
        for part in dotted.split("."):
            obj = getattr(obj, part)
        assert "Examples\n" in (obj.__doc__ or ""), f"{dotted} has no Examples section"

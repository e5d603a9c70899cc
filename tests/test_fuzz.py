"""The clean-outcome fuzzer, in the suite: a few dozen random inputs (seconds).

See ``tests/fuzz_harness.py`` for the contract; ``make fuzz`` (``bench/fuzz.py``) runs the
same strategies far longer and prints what it tried and found.
"""

from __future__ import annotations

import pytest
from fuzz_harness import (
    check_roadmap_bytes,
    check_scenario,
    command_lines,
    formulas,
    mutated_bytes,
    reference_roadmap,
    scenarios,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from windgraph import ExpressionWind, WindgraphError

#: Examples per property in the suite (the longer run is bench/fuzz.py).
SUITE_EXAMPLES = 25
FUZZ = settings(max_examples=SUITE_EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@FUZZ
@given(scenario=scenarios(), command=command_lines())
def test_random_scenarios_end_cleanly(scenario, command):
    problem, _ = check_scenario(scenario, *command)
    assert problem is None, problem


@FUZZ
@given(w1=formulas, w2=formulas)
def test_random_formulas_build_or_raise_windgraph_errors(w1, w2):
    try:
        wind = ExpressionWind(w1, w2)
    except WindgraphError:
        return
    import numpy as np

    p = np.array([[0.5, -2.0], [3.0, 7.0]])
    before = p.copy()
    out = wind(p)
    assert out.shape == p.shape and out.dtype == np.float64
    np.testing.assert_array_equal(p, before)  # the positions are never written


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return reference_roadmap(tmp_path_factory.mktemp("fuzz"))


@FUZZ
@given(data=st.data())
def test_random_roadmap_bytes_load_or_are_refused(reference, data):
    scenario, original = reference
    blob = data.draw(mutated_bytes(original))
    problem = check_roadmap_bytes(scenario, blob)
    assert problem is None, problem

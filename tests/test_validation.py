"""The shared validation layer (windgraph.validation)."""

from __future__ import annotations

import numpy as np
import pytest

from windgraph.errors import WindgraphError
from windgraph.validation import (
    as_point,
    as_point_list,
    at_least,
    check_choice,
    check_fields_out,
    cpu_count,
    node_numbers,
    positive_number,
    worker_count,
)


def test_node_numbers_are_whole_and_in_range_never_wrapped():
    np.testing.assert_array_equal(node_numbers([3, 0, 8], 9, "targets"), [3, 0, 8])
    np.testing.assert_array_equal(node_numbers(np.array([2.0, 5.0]), 9, "t"), [2, 5])
    assert node_numbers(np.zeros(0), 9, "t").dtype == np.intp
    for bad, match in (([1.5], "targets must be integer node numbers"),
                       ([np.nan], "integer node numbers"), ([-1], r"in \[0, 9\), got -1"),
                       ([2, 9], "got 9")):
        with pytest.raises(WindgraphError, match=match):
            node_numbers(bad, 9, "targets")


def test_numbers_and_choices_name_the_argument():
    assert positive_number(0.5, "dt") == 0.5
    for bad in (0.0, -1.0, float("inf"), float("nan")):
        with pytest.raises(WindgraphError, match="dt must be a finite number > 0"):
            positive_number(bad, "dt")
    assert at_least(3, 3, "nodes") == 3
    with pytest.raises(WindgraphError, match="nodes must be >= 3, got 2"):
        at_least(2, 3, "nodes")
    check_choice("b", ("a", "b"), "mode")
    with pytest.raises(WindgraphError, match="mode must be one of a, b, got 'c'"):
        check_choice("c", ("a", "b"), "mode")
    with pytest.raises(WindgraphError, match=r"shape \(2,\)"):
        as_point([[1.0, 2.0]], "start")


def test_worker_count_is_between_one_and_the_tasks():
    assert worker_count(None, 1000) == min(cpu_count(), 1000) >= 1
    assert worker_count(8, 3) == 3 and worker_count(0, 5) == 1 and worker_count(4, 0) == 1


def test_fields_out_must_match_the_roots_and_nodes():
    check_fields_out((np.zeros((2, 5)), np.zeros((2, 5), np.int32)), 2, 5)
    for out in ((np.zeros((2, 5)), np.zeros((2, 5), np.int64)),
                (np.zeros((3, 5)), np.zeros((3, 5), np.int32))):
        with pytest.raises(WindgraphError, match="out must be"):
            check_fields_out(out, 2, 5)


def test_a_fleet_takes_lists_and_names_a_bad_field():
    # lists from Python (fly raised "only integer scalar arrays ..." deep in the flight)
    from windgraph import (
        DiskControl,
        Fleet,
        Grid,
        Problem,
        Scenario,
        TimeCost,
        UniformWind,
        fly,
        plan_fleet,
    )

    grid = Grid.from_bounds([[0.0, 4.0], [0.0, 4.0]], (5, 5))
    problem = Problem(grid, 1.5, UniformWind((1.0, 0.0)), DiskControl(2.0), TimeCost())
    fleet = Fleet(starts=[[0.0, 0.0], [0.0, 4.0]], targets=[[4.0, 0.0], [4.0, 4.0]])
    assert fleet.starts.dtype == np.float64 and fleet.targets.shape == (2, 2)
    flights = fly(plan_fleet(Scenario(problem, fleet))).to_dict()["uavs"]
    # with the wind at 1 and the airspeed 2, the 4 east take 4 / 3
    assert [u["realised_cost"] for u in flights] == pytest.approx([4 / 3, 4 / 3], rel=1e-3)
    for bad, words in (([[0.0, 0.0, 0.0]], "shape"), ("ab", "array of numbers"),
                       ([[0.0, float("nan")]], "finite"), ([0.0, 1.0], r"shape \(n, 2\)")):
        with pytest.raises(WindgraphError, match=f"fleet starts must .*{words}"):
            Fleet(starts=bad, targets=[[1.0, 1.0]])


def test_as_point_list_is_n_by_2_or_an_error_naming_the_field():
    np.testing.assert_array_equal(as_point_list([[1, 2], [3, 4]], "starts"),
                                  [[1.0, 2.0], [3.0, 4.0]])
    assert as_point_list(np.zeros((0, 2)), "starts").shape == (0, 2)
    for bad, words in (([1.0, 2.0], r"shape \(n, 2\), got \(2,\)"),
                       (np.zeros((2, 2, 2)), r"shape \(n, 2\), got \(2, 2, 2\)"),
                       ([[1.0, 2.0, 3.0]], r"shape \(\.\.\., 2\)")):
        with pytest.raises(WindgraphError, match=f"^targets must have {words}"):
            as_point_list(bad, "targets")

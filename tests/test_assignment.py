"""Target assignment: every method against brute force over all injective maps.

Brute force enumerates every injective map UAV -> target (``itertools.permutations``),
keeps those with only finite costs, and takes the least sum (``permutations``,
``hungarian``) or the least largest cost and then the least sum among those
(``bottleneck``). Cost matrices are random (a seeded generator) or drawn by hypothesis
from a few values (many ties, many ``inf``), square and rectangular (``M < T``).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from windgraph import AssignmentError, WindgraphError
from windgraph.online.assignment import (
    MAX_PERMUTATIONS,
    Assignment,
    assign,
    assign_bottleneck,
    assign_hungarian,
    assign_permutations,
)

METHODS = ("permutations", "hungarian", "bottleneck")
SUM_METHODS = ("permutations", "hungarian")
INF = np.inf

#: Sums of at most 6 costs taken in different orders: a few ulps.
SUM_RTOL = 1e-12


def brute_force(c: np.ndarray):
    """(least sum, (least max, least sum at that max)) over all finite injective maps.

    ``None`` where no injective map has only finite costs.
    """
    m, t = c.shape
    rows = np.arange(m)
    best_sum, best_bottleneck = None, None
    for perm in itertools.permutations(range(t), m):
        costs = c[rows, list(perm)]
        if not np.all(np.isfinite(costs)):
            continue
        total, top = float(costs.sum()), float(costs.max()) if m else 0.0
        if best_sum is None or total < best_sum:
            best_sum = total
        if best_bottleneck is None or (top, total) < best_bottleneck:
            best_bottleneck = (top, total)
    return best_sum, best_bottleneck


def max_served(reachable: np.ndarray) -> int:
    """Largest number of UAVs that get distinct reachable targets (brute force)."""
    m, t = reachable.shape
    for k in range(m, -1, -1):
        for uavs in itertools.combinations(range(m), k):
            for perm in itertools.permutations(range(t), k):
                if all(reachable[u, p] for u, p in zip(uavs, perm, strict=True)):
                    return k
    return 0  # pragma: no cover


def random_costs(rng: np.random.Generator, p_inf: float) -> np.ndarray:
    m = int(rng.integers(1, 6))
    t = int(rng.integers(m, 7))
    c = rng.uniform(0.5, 20.0, (m, t))
    c[rng.random((m, t)) < p_inf] = INF
    return c


def check_valid(a: Assignment, c: np.ndarray, method: str) -> None:
    """An injective map onto finite entries, with ``costs`` read off the matrix."""
    m, t = c.shape
    assert a.method == method
    assert a.targets.shape == (m,) and a.costs.shape == (m,)
    assert len(set(a.targets.tolist())) == m, "two UAVs share a target"
    assert np.all((a.targets >= 0) & (a.targets < t))
    np.testing.assert_array_equal(a.costs, c[np.arange(m), a.targets])
    assert np.all(np.isfinite(a.costs)), "an unreachable pair was assigned"


# --- against brute force ---------------------------------------------------------------
def check_against_brute_force(c, *, exact: bool) -> None:
    """Every method's assignment against the brute-force optimum of ``c``.

    ``exact``: compare sums with ``==`` (small integer costs), else within SUM_RTOL.
    """
    best_sum, best_bottleneck = brute_force(c)
    for method in METHODS:
        if best_sum is None:
            with pytest.raises(AssignmentError):
                assign(c, method)
            continue
        a = assign(c, method)
        check_valid(a, c, method)
        if method in SUM_METHODS:
            assert a.objective == "sum"
            if exact:
                assert a.total_cost == best_sum
            else:
                np.testing.assert_allclose(a.total_cost, best_sum, rtol=SUM_RTOL)
        else:
            assert a.objective == "bottleneck"
            assert a.makespan == best_bottleneck[0]  # one of the entries: exact
            if exact:
                assert a.total_cost == best_bottleneck[1]
            else:
                np.testing.assert_allclose(a.total_cost, best_bottleneck[1], rtol=SUM_RTOL)


@pytest.mark.parametrize("seed", range(60))
def test_random_matrices_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    c = random_costs(rng, p_inf=[0.0, 0.25, 0.5][seed % 3])
    original = c.copy()
    check_against_brute_force(c, exact=False)
    np.testing.assert_array_equal(c, original)  # the input is never mutated


@given(arrays(np.float64, st.tuples(st.integers(1, 4), st.integers(0, 2)).map(
    lambda mt: (mt[0], mt[0] + mt[1])), elements=st.sampled_from([1.0, 2.0, 3.0, INF])))
def test_ties_and_inf_against_brute_force(c):
    """Few distinct values: many ties in the sum and in the bottleneck's tie-break."""
    check_against_brute_force(c, exact=True)  # small integers: exact


def test_hand_solved_square():
    c = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])
    # sums: (1,0,2) = 1+2+2 = 5 is the least; (0,1,2) = 4+0+2 = 6
    for method in SUM_METHODS:
        a = assign(c, method)
        np.testing.assert_array_equal(a.targets, [1, 0, 2])
        assert a.total_cost == 5.0 and a.makespan == 2.0


def test_bottleneck_trades_sum_for_makespan():
    # least sum: UAV 0 -> 0, UAV 1 -> 1, sum 1 + 10 = 11, makespan 10;
    # least makespan: UAV 0 -> 1, UAV 1 -> 0, costs 6 and 6: sum 12, makespan 6.
    c = np.array([[1.0, 6.0], [6.0, 10.0]])
    np.testing.assert_array_equal(assign(c, "hungarian").targets, [0, 1])
    b = assign(c, "bottleneck")
    np.testing.assert_array_equal(b.targets, [1, 0])
    assert b.makespan == 6.0 and b.total_cost == 12.0


def test_bottleneck_breaks_ties_by_the_sum():
    # Every map has makespan 9 (UAV 1 must take a 9); among them the least sum is
    # UAV 0 -> 2 (1), UAV 1 -> 0 (9), UAV 2 -> 1 (2): 12.
    c = np.array([[5.0, 4.0, 1.0], [9.0, 9.0, 9.0], [3.0, 2.0, 8.0]])
    b = assign(c, "bottleneck")
    assert b.makespan == 9.0
    assert b.total_cost == 12.0
    np.testing.assert_array_equal(b.targets[[0, 2]], [2, 1])


def test_rectangular_leaves_extra_targets_free():
    c = np.array([[7.0, 1.0, 5.0, 2.0], [7.0, 3.0, 6.0, 1.5]])
    for method in METHODS:
        a = assign(c, method)
        np.testing.assert_array_equal(a.targets, [1, 3])  # targets 0 and 2 stay free


def test_inf_is_never_assigned_even_when_it_would_look_cheap():
    # Treating inf as "large" is not enough: the only finite map is the anti-diagonal.
    c = np.array([[0.0, 100.0], [1.0, INF]])
    for method in METHODS:
        a = assign(c, method)
        np.testing.assert_array_equal(a.targets, [1, 0])
        assert a.total_cost == 101.0


def test_method_functions_match_dispatch():
    rng = np.random.default_rng(7)
    c = rng.uniform(1.0, 5.0, (4, 6))
    for fn, method in ((assign_permutations, "permutations"), (assign_hungarian, "hungarian"),
                       (assign_bottleneck, "bottleneck")):
        np.testing.assert_array_equal(fn(c).targets, assign(c, method).targets)


@pytest.mark.parametrize("method", METHODS)
def test_empty_fleet(method):
    """No UAVs: every method returns the empty assignment (hungarian and bottleneck do)."""
    a = assign(np.zeros((0, 3)), method)
    assert a.targets.shape == (0,) and a.total_cost == 0.0 and a.makespan == 0.0


# --- unserved UAVs -------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_uav_that_reaches_no_target_is_named(method):
    c = np.array([[1.0, 2.0, 3.0], [INF, INF, INF], [2.0, 1.0, 4.0]])
    with pytest.raises(AssignmentError, match=r"\[1\]") as info:
        assign(c, method)
    assert info.value.unserved == (1,)


@pytest.mark.parametrize("method", METHODS)
def test_hall_violation_names_a_competing_uav(method):
    """UAVs 0 and 1 can only reach target 0: one of them cannot be served."""
    c = np.array([[1.0, INF, INF], [2.0, INF, INF], [3.0, 4.0, 5.0]])
    with pytest.raises(AssignmentError) as info:
        assign(c, method)
    unserved = info.value.unserved
    assert len(unserved) == 1 and unserved[0] in (0, 1)
    assert f"[{unserved[0]}]" in str(info.value)


@pytest.mark.parametrize("method", METHODS)
def test_named_uavs_are_all_that_cannot_be_served(method):
    """UAV 0 reaches nothing AND UAVs 1, 2 compete for target 0: two UAVs are unserved.

    Dropping only the named UAVs must leave a fleet that can be assigned; naming UAV 0
    alone does not (UAVs 1 and 2 still share one reachable target).
    """
    c = np.array([[INF, INF, INF], [2.0, INF, INF], [3.0, INF, INF]])
    with pytest.raises(AssignmentError) as info:
        assign(c, method)
    unserved = info.value.unserved
    assert len(unserved) == 2 and 0 in unserved
    rest = [i for i in range(3) if i not in unserved]
    assign(c[rest], method)  # the others can be served


@pytest.mark.parametrize("seed", range(40))
def test_unserved_count_is_what_a_maximum_matching_leaves(seed):
    rng = np.random.default_rng(1000 + seed)
    c = random_costs(rng, p_inf=0.6)
    served = max_served(np.isfinite(c))
    m = len(c)
    if served == m:
        assign(c, "hungarian")
        return
    for method in METHODS:
        with pytest.raises(AssignmentError) as info:
            assign(c, method)
        unserved = info.value.unserved
        assert len(unserved) == m - served, (c, unserved)
        for i in unserved:
            assert str(i) in str(info.value)
        rest = [i for i in range(m) if i not in unserved]
        assign(c[rest], method)


@pytest.mark.parametrize("method", METHODS)
def test_more_uavs_than_targets(method):
    with pytest.raises(AssignmentError, match="3 UAVs but only 2 targets"):
        assign(np.ones((3, 2)), method)


# --- bad input ---------------------------------------------------------------------------
def test_permutations_refuses_too_many_candidates():
    # 8 UAVs on 12 targets: 12! / 4! = 19,958,400 candidates
    with pytest.raises(WindgraphError, match="19,958,400") as info:
        assign(np.ones((8, 12)), "permutations")
    assert "hungarian" in str(info.value)
    assert f"{MAX_PERMUTATIONS:,}" in str(info.value)
    # hungarian does the same instance exactly
    assert assign(np.ones((8, 12)), "hungarian").total_cost == 8.0


def test_permutations_refuses_ten_uavs():
    with pytest.raises(WindgraphError, match="permutations"):
        assign(np.ones((10, 10)), "permutations")


def test_unknown_method_lists_the_valid_ones():
    with pytest.raises(WindgraphError, match="greedy") as info:
        assign(np.ones((2, 2)), "greedy")
    for method in METHODS:
        assert method in str(info.value)


@pytest.mark.parametrize("bad", [np.ones(3), np.ones((1, 2, 2)), [[1.0, -1.0]],
                                 [[1.0, np.nan]]])
def test_malformed_costs(bad):
    with pytest.raises(WindgraphError):
        assign(bad, "hungarian")


def test_an_end_whose_node_lies_in_a_zone_is_named_as_the_cause():
    """A start on a zone's edge is allowed (barriers are open), but its nearest node lies
    inside the zone, so the roadmap reaches no target from it: the error says so. A UAV
    that reaches nothing for another reason gets no such note."""
    from windgraph.io.scenario import scenario_from_dict
    from windgraph.planner import plan_fleet

    def scenario(start, wind=(0.0, 0.0)):
        return scenario_from_dict({
            "domain": {"bounds": [[0.0, 100.0], [0.0, 100.0]]},
            "grid": {"spacing": 4.0, "radius": 6.0},
            "wind": {"kind": "uniform", "velocity": list(wind)},
            "control": {"kind": "disk", "speed": 10.0}, "cost": {"kind": "time"},
            "barrier": [{"kind": "polygon",
                         "vertices": [[11.0, 20.0], [30.0, 20.0], [30.0, 80.0], [11.0, 80.0]]}],
            "fleet": {"starts": [list(start)], "targets": [[90.0, 50.0]]}})

    with pytest.raises(AssignmentError, match=r"cannot reach any target; the nearest grid "
                                              r"node of UAV\(s\) \[0\] lies inside a barrier"):
        plan_fleet(scenario((11.0, 50.0)))  # on the edge x1 = 11; its node (12, 52) inside
    assert plan_fleet(scenario((10.0, 50.0))).assignment.targets.tolist() == [0]
    with pytest.raises(AssignmentError) as info:  # a headwind faster than the UAV
        plan_fleet(scenario((10.0, 50.0), wind=(-12.0, 0.0)))
    assert "cannot reach any target" in str(info.value) and "inside" not in str(info.value)


@pytest.mark.parametrize("method", ["permutations", "hungarian", "bottleneck"])
def test_costs_whose_sums_overflow_are_refused(method):
    """Sums of 1e300 and 1e308 overflow to inf: "permutations" picked an assignment
    through inf entries, and scipy raised "cost matrix is infeasible"."""
    inf = np.inf
    with pytest.raises(WindgraphError, match=r"below 3\.6e\+307"):
        assign([[inf, 1e300, 1e308], [1e308, inf, inf], [inf, 1e300, inf]], method)
    a = assign([[inf, 1e300, 1e100], [1e100, inf, inf], [inf, 1e300, inf]], method)
    assert a.targets.tolist() == [2, 0, 1]

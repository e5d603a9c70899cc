"""Scenario files: the examples load, and every bad input is a one-line ScenarioError
whose message starts with the key path."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from conftest import BASE_SCENARIO, EXAMPLES

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    HalfPlanes,
    Polygon,
    RotationWind,
    ScenarioError,
    TimeCost,
    UniformWind,
    load_scenario,
    scenario_from_dict,
)

BASE_TOML = """\
[domain]
bounds = [[-10.0, 10.0], [-10.0, 10.0]]

[grid]
nodes = [11, 11]
radius = 2.9

[wind]
kind = "rotation"
omega = 0.08

[control]
kind = "box"
umax = [10.0, 10.0]

[cost]
kind = "time"

[[barrier]]
kind = "halfplanes"
a = [[-8.0, 1.0], [8.0, 1.0]]
b = [6.0, 6.0]

[fleet]
starts = [[-10.0, -1.0], [-8.0, 1.0]]
targets = [[9.0, 5.0], [4.0, -7.0]]
assignment = "permutations"
"""


# --- what loads --------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "n", "radius"),
    [("s4", 51, 4 * math.sqrt(2)), ("s2", 101, 2 * math.sqrt(5)), ("s4-3", 151, 16 / 3),
     ("s1", 201, 5.0)],
)
@pytest.mark.parametrize("cost", ["time", "fuel"])
def test_paper_examples_load(name, n, radius, cost):
    sc = load_scenario(EXAMPLES / f"{cost}_{name}.toml")
    p = sc.problem
    assert p.grid.shape == (n, n)
    np.testing.assert_array_equal(p.grid.bounds, [[-100, 100], [-100, 100]])
    assert p.radius == pytest.approx(radius, rel=1e-15)
    assert p.radius / p.grid.mesh_size == pytest.approx(radius * (n - 1) / 200, rel=1e-12)
    assert p.wind == RotationWind(0.08)
    assert p.control == BoxControl((10.0, 10.0))
    assert isinstance(p.cost, TimeCost if cost == "time" else FuelCost)
    (wedge,) = p.barriers
    assert isinstance(wedge, HalfPlanes)
    np.testing.assert_array_equal(wedge.a, [[-8, 1], [8, 1]])
    np.testing.assert_array_equal(wedge.b, [60, 60])
    assert sc.fleet is not None and sc.fleet.n_uavs == 4 and len(sc.fleet.targets) == 4
    assert sc.simulation.dt == 0.001
    assert sc.source.endswith(f"{cost}_{name}.toml")


def test_base_scenario_builds(base_scenario, tmp_path):
    sc = scenario_from_dict(base_scenario)
    assert sc.problem.grid.shape == (11, 11) and sc.problem.radius == 2.9
    assert sc.fleet is not None and sc.fleet.assignment == "permutations"
    np.testing.assert_array_equal(sc.fleet.starts, [[-10, -1], [-8, 1]])
    f = tmp_path / "base.toml"
    f.write_text(BASE_TOML)
    from_file = load_scenario(f)
    assert from_file.problem.fingerprint == sc.problem.fingerprint
    assert from_file.source == str(f)


def test_optional_sections_and_other_kinds(base_scenario):
    raw = base_scenario
    del raw["fleet"]
    del raw["barrier"]
    raw["wind"] = {"kind": "expression", "w1": "2*sin(x2/20)", "w2": "1.5*cos(x1/15)"}
    raw["control"] = {"kind": "disk", "speed": 7.5}
    raw["cost"] = {"kind": "fuel"}
    raw["simulation"] = {"dt": 0.01, "max_time": 50.0}
    sc = scenario_from_dict(raw)
    assert sc.fleet is None and sc.problem.barriers == ()
    with pytest.raises(ScenarioError, match=r"^fleet"):
        sc.require_fleet()
    assert isinstance(sc.problem.wind, ExpressionWind)
    p = np.array([[3.0, -4.0]])
    np.testing.assert_allclose(sc.problem.wind(p), [[2 * np.sin(-0.2), 1.5 * np.cos(0.2)]],
                               rtol=1e-14)
    assert sc.problem.control == DiskControl(7.5)
    assert isinstance(sc.problem.cost, FuelCost)
    assert sc.simulation.dt == 0.01 and sc.simulation.max_time == 50.0
    raw["wind"] = {"kind": "uniform", "velocity": [3, -2]}  # integers are numbers
    assert scenario_from_dict(raw).problem.wind == UniformWind((3.0, -2.0))
    raw["barrier"] = {"kind": "circle", "center": [0.0, 0.0], "radius": 2.0}  # one table
    (c,) = scenario_from_dict(raw).problem.barriers
    assert isinstance(c, Circle) and c.radius == 2.0
    raw["barrier"] = [{"kind": "polygon", "vertices": [[0, 0], [4, 0], [4, 4], [2, 1],
                                                       [0, 4]]}]
    (poly,) = scenario_from_dict(raw).problem.barriers
    assert isinstance(poly, Polygon)


# --- bad input: each case breaks the base scenario, and names the key --------------------
def _set(path, value):
    def mutate(raw):
        node = raw
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return mutate


def _del(path):
    def mutate(raw):
        node = raw
        for k in path[:-1]:
            node = node[k]
        del node[path[-1]]
    return mutate


def _barrier(table):
    return _set(("barrier",), [table])


BAD = [
    # missing and unknown keys
    ("missing section", _del(("domain",)), "domain"),
    ("missing cost", _del(("cost",)), "cost"),
    ("missing key", _del(("grid", "radius")), "grid.radius"),
    ("missing bounds", _del(("domain", "bounds")), "domain.bounds"),
    ("missing fleet targets", _del(("fleet", "targets")), "fleet.targets"),
    ("missing omega", _del(("wind", "omega")), "wind.omega"),
    ("unknown section", _set(("extra",), {}), "extra"),
    ("unknown grid key", _set(("grid", "spacing"), 1.0), "grid.spacing"),
    ("key of another kind", _set(("wind", "velocity"), [1.0, 2.0]), "wind.velocity"),
    ("unknown control key", _set(("control", "speed"), 3.0), "control.speed"),
    ("unknown fleet key", _set(("fleet", "uavs"), 3), "fleet.uavs"),
    # wrong types
    ("bounds a string", _set(("domain", "bounds"), "big"), "domain.bounds"),
    ("section not a table", _set(("domain",), 5), "domain"),
    ("bounds wrong shape", _set(("domain", "bounds"), [[0.0, 1.0]]), "domain.bounds"),
    ("bounds entry a string", _set(("domain", "bounds"), [[0.0, "1"], [0.0, 1.0]]),
     "domain.bounds[0][1]"),
    ("nodes floats", _set(("grid", "nodes"), [11.0, 11]), "grid.nodes"),
    ("nodes one entry", _set(("grid", "nodes"), [11]), "grid.nodes"),
    ("nodes a bool", _set(("grid", "nodes"), [True, 11]), "grid.nodes"),
    ("nodes an int", _set(("grid", "nodes"), 11), "grid.nodes"),
    ("radius a string", _set(("grid", "radius"), "2.9"), "grid.radius"),
    ("radius a bool", _set(("grid", "radius"), True), "grid.radius"),
    ("omega a list", _set(("wind", "omega"), [0.08]), "wind.omega"),
    ("velocity 3 entries", lambda r: r.update(wind={"kind": "uniform",
                                                    "velocity": [1.0, 2.0, 3.0]}),
     "wind.velocity"),
    ("umax a number", _set(("control", "umax"), 10.0), "control.umax"),
    ("starts not pairs", _set(("fleet", "starts"), [[1.0, 2.0, 3.0]]), "fleet.starts[0]"),
    ("starts empty", _set(("fleet", "starts"), []), "fleet.starts"),
    ("barrier not tables", _set(("barrier",), 5), "barrier"),
    ("barrier entry not a table", _set(("barrier",), [5]), "barrier[0]"),
    ("expression not a string", lambda r: r.update(wind={"kind": "expression", "w1": 3.0,
                                                         "w2": "x1"}), "wind.w1"),
    # grid sizes and radius
    ("N_k < 2", _set(("grid", "nodes"), [1, 11]), "grid.nodes"),
    ("N_k = 0", _set(("grid", "nodes"), [11, 0]), "grid.nodes"),
    ("radius zero", _set(("grid", "radius"), 0.0), "grid.radius"),
    ("radius negative", _set(("grid", "radius"), -1.0), "grid.radius"),
    ("radius below spacing", _set(("grid", "radius"), 1.5), "grid.radius"),
    # between the two spacings (5 and 4: spacing 4 on [0, 10] rounds to 3 nodes): no edge
    # joined two columns, every cost was null, exit 0
    ("radius between the spacings", lambda r: r.update(
        domain={"bounds": [[0.0, 10.0], [0.0, 8.0]]}, grid={"spacing": 4.0, "radius": 4.5},
        fleet={"starts": [[0.0, 0.0]], "targets": [[10.0, 0.0]]}, barrier=[]),
     r"grid.radius: 4.5 is smaller than the grid spacing 5 along x1"),
    # numbers beyond what the model takes: its error is re-raised under the scenario key
    ("nodes more than int32", _set(("grid", "nodes"), [100000, 100000]), "grid.nodes"),
    ("radius beyond 1e75", _set(("grid", "radius"), 1e300), "grid.radius"),
    ("bounds beyond 1e75", _set(("domain", "bounds"), [[-1e300, 1e300], [-10.0, 10.0]]),
     "domain.bounds"),
    ("nodes too fine for the offset", _set(("domain", "bounds"), [[1e15, 1e15 + 100.0],
                                                                  [-10.0, 10.0]]),
     "grid.nodes"),
    ("spacing too fine for the offset", lambda r: r.update(
        domain={"bounds": [[1e15, 1e15 + 100.0], [-10.0, 10.0]]},
        grid={"spacing": 10.0, "radius": 15.0}), "grid.spacing"),
    ("speed below 1e-75", lambda r: r.update(control={"kind": "disk", "speed": 1e-300}),
     "control.speed"),
    ("umax below 1e-75", _set(("control", "umax"), [1e-300, 10.0]), "control.umax"),
    ("circle radius beyond 1e75", _barrier({"kind": "circle", "center": [0.0, 0.0],
                                            "radius": 1e300}), "barrier[0].radius"),
    ("circle center beyond 1e75", _barrier({"kind": "circle", "center": [1e300, 0.0],
                                            "radius": 1.0}), "barrier[0].center"),
    # domain
    ("empty domain", _set(("domain", "bounds"), [[0.0, 0.0], [-10.0, 10.0]]), "domain.bounds"),
    ("reversed domain", _set(("domain", "bounds"), [[10.0, -10.0], [-10.0, 10.0]]),
     "domain.bounds"),
    # fleet positions
    ("start outside", _set(("fleet", "starts"), [[-10.0, -1.0], [11.0, 0.0]]),
     "fleet.starts[1]"),
    ("target outside", _set(("fleet", "targets"), [[0.0, -10.5], [4.0, -7.0]]),
     "fleet.targets[0]"),
    ("start in barrier", _set(("fleet", "starts"), [[0.0, 8.0], [-8.0, 1.0]]),
     "fleet.starts[0]"),
    ("target in barrier", _set(("fleet", "targets"), [[9.0, 5.0], [0.25, 9.0]]),
     "fleet.targets[1]"),
    ("fewer targets than UAVs", _set(("fleet", "targets"), [[9.0, 5.0]]), "fleet.targets"),
    ("unknown assignment", _set(("fleet", "assignment"), "greedy"), "fleet.assignment"),
    # non-finite numbers
    ("omega inf", _set(("wind", "omega"), math.inf), "wind.omega"),
    ("omega nan", _set(("wind", "omega"), math.nan), "wind.omega"),
    ("radius inf", _set(("grid", "radius"), math.inf), "grid.radius"),
    ("bounds inf", _set(("domain", "bounds"), [[-math.inf, 10.0], [-10.0, 10.0]]),
     "domain.bounds"),
    ("umax nan", _set(("control", "umax"), [10.0, math.nan]), "control.umax"),
    ("start nan", _set(("fleet", "starts"), [[math.nan, 0.0], [-8.0, 1.0]]), "fleet.starts"),
    ("barrier b inf", _barrier({"kind": "halfplanes", "a": [[1.0, 0.0]], "b": [math.inf]}),
     "barrier[0].b"),
    ("velocity nan", lambda r: r.update(wind={"kind": "uniform", "velocity": [math.nan, 0.0]}),
     "wind.velocity"),
    ("simulation dt inf", _set(("simulation",), {"dt": math.inf}), "simulation.dt"),
    # barriers
    ("collinear polygon", _barrier({"kind": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}),
     "barrier[0].vertices"),
    ("bow-tie polygon", _barrier({"kind": "polygon",
                                  "vertices": [[0, 0], [2, 2], [2, 0], [0, 2]]}),
     "barrier[0].vertices"),
    ("two-vertex polygon", _barrier({"kind": "polygon", "vertices": [[0, 0], [1, 1]]}),
     "barrier[0].vertices"),
    ("circle radius zero", _barrier({"kind": "circle", "center": [0.0, 0.0], "radius": 0.0}),
     "barrier[0].radius"),
    ("circle without center", _barrier({"kind": "circle", "radius": 1.0}), "barrier[0].center"),
    ("halfplanes b length", _barrier({"kind": "halfplanes", "a": [[1.0, 0.0], [0.0, 1.0]],
                                      "b": [1.0]}), "barrier[0].b"),
    ("halfplanes zero normal", _barrier({"kind": "halfplanes", "a": [[0.0, 0.0]],
                                         "b": [1.0]}), "barrier[0]"),
    # control bounds
    ("umax zero", _set(("control", "umax"), [0.0, 10.0]), "control.umax"),
    ("umax negative", _set(("control", "umax"), [10.0, -1.0]), "control.umax"),
    ("speed zero", lambda r: r.update(control={"kind": "disk", "speed": 0.0}), "control.speed"),
    ("speed negative", lambda r: r.update(control={"kind": "disk", "speed": -3.0}),
     "control.speed"),
    # expressions
    ("expression syntax", lambda r: r.update(wind={"kind": "expression", "w1": "sin(x1",
                                                   "w2": "0"}), "wind.w1"),
    ("expression unknown name", lambda r: r.update(wind={"kind": "expression", "w1": "x1",
                                                         "w2": "foo(x1)"}), "wind.w2"),
    ("expression import", lambda r: r.update(wind={
        "kind": "expression", "w1": "__import__('os').system('echo x')", "w2": "0"}),
     "wind.w1"),
    ("expression attribute", lambda r: r.update(wind={"kind": "expression", "w1": "x1.real",
                                                      "w2": "0"}), "wind.w1"),
    ("expression dunder", lambda r: r.update(wind={"kind": "expression", "w1": "0",
                                                   "w2": "().__class__"}), "wind.w2"),
    ("expression missing w2", lambda r: r.update(wind={"kind": "expression", "w1": "x1"}),
     "wind.w2"),
    # kinds
    ("unknown wind kind", _set(("wind", "kind"), "storm"), "wind.kind"),
    ("missing wind kind", _del(("wind", "kind")), "wind.kind"),
    ("unknown control kind", _set(("control", "kind"), "ellipse"), "control.kind"),
    ("unknown cost kind", _set(("cost", "kind"), "energy"), "cost.kind"),
    ("unknown barrier kind", _barrier({"kind": "cone"}), "barrier[0].kind"),
    ("kind not a string", _set(("cost", "kind"), ["time"]), "cost.kind"),
    # simulation
    ("simulation dt zero", _set(("simulation",), {"dt": 0.0}), "simulation.dt"),
    ("simulation unknown", _set(("simulation",), {"steps": 10}), "simulation.steps"),
]


@pytest.mark.parametrize(("mutate", "key"), [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_bad_input_names_the_key(base_scenario, mutate, key):
    mutate(base_scenario)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(base_scenario)
    err = info.value
    msg = str(err)
    assert msg.startswith(key), f"{msg!r} does not start with {key!r}"
    assert "\n" not in msg  # a one-line error
    assert len(msg) > len(key) + 5  # and it says what was expected
    assert isinstance(err, ValueError)


def test_radius_below_spacing_says_there_are_no_edges(base_scenario):
    base_scenario["grid"]["radius"] = 1.5
    with pytest.raises(ScenarioError, match=r"no two nodes|no edges"):
        scenario_from_dict(base_scenario)


def test_bad_input_does_not_mutate_the_mapping(base_scenario):
    before = copy.deepcopy(base_scenario)
    scenario_from_dict(base_scenario)
    assert base_scenario == before
    base_scenario["grid"]["radius"] = -1.0
    broken = copy.deepcopy(base_scenario)
    with pytest.raises(ScenarioError):
        scenario_from_dict(base_scenario)
    assert base_scenario == broken
    assert BASE_SCENARIO["grid"]["radius"] == 2.9


# --- TOML files ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("old", "new", "key"),
    [
        ("omega = 0.08", "omega = inf", "wind.omega"),
        ("omega = 0.08", "omega = nan", "wind.omega"),
        ("omega = 0.08", "omega = -inf", "wind.omega"),
        ("radius = 2.9", "radius = nan", "grid.radius"),
        ("umax = [10.0, 10.0]", "umax = [10.0, +inf]", "control.umax"),
        ("b = [6.0, 6.0]", "b = [6.0, nan]", "barrier[0].b"),
        ("nodes = [11, 11]", 'nodes = ["11", 11]', "grid.nodes"),
        ("radius = 2.9", "radius = 1979-05-27", "grid.radius"),
        ('kind = "time"', 'kind = "Time"', "cost.kind"),
        ('assignment = "permutations"', 'assignment = "random"', "fleet.assignment"),
    ],
)
def test_bad_toml_values(tmp_path, old, new, key):
    assert old in BASE_TOML
    f = tmp_path / "bad.toml"
    f.write_text(BASE_TOML.replace(old, new, 1))
    with pytest.raises(ScenarioError) as info:
        load_scenario(f)
    assert str(info.value).startswith(key)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "text",
    [
        BASE_TOML.replace("omega = 0.08", "omega = "),  # missing value
        BASE_TOML + "\n[grid]\nnodes = [3, 3]\n",  # a table defined twice
        BASE_TOML.replace("[domain]", "[domain"),
        "not toml at all = = =",
    ],
)
def test_invalid_toml(tmp_path, text):
    f = tmp_path / "broken.toml"
    f.write_text(text)
    with pytest.raises(ScenarioError, match="invalid TOML") as info:
        load_scenario(f)
    assert str(f) in str(info.value)
    assert "\n" not in str(info.value)


def test_unreadable_files(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match="cannot read") as info:
        load_scenario(missing)
    assert str(missing) in str(info.value)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)  # a directory
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00 not utf-8 \x80")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(binary)


def test_toml_with_barrier_kinds_and_expression(tmp_path):
    text = BASE_TOML.replace(
        '[[barrier]]\nkind = "halfplanes"\na = [[-8.0, 1.0], [8.0, 1.0]]\nb = [6.0, 6.0]\n',
        '[[barrier]]\nkind = "circle"\ncenter = [5.0, 5.0]\nradius = 1.5\n\n'
        '[[barrier]]\nkind = "polygon"\nvertices = [[-6, -6], [-2, -6], [-2, -2], [-4, -4], '
        '[-6, -2]]\n',
    ).replace('kind = "rotation"\nomega = 0.08', 'kind = "expression"\nw1 = "2*sin(x2/20)"\n'
              'w2 = "1.5*cos(x1/15)"')
    f = tmp_path / "kinds.toml"
    f.write_text(text)
    sc = load_scenario(f)
    circle, poly = sc.problem.barriers
    assert isinstance(circle, Circle) and isinstance(poly, Polygon)
    assert poly.contains(np.array([[-5.0, -5.0]]))[0] and not poly.contains(
        np.array([[-4.0, -3.0]]))[0]  # the notch of the non-convex polygon
    x = np.array([[1.0, 2.0], [-3.0, 7.0]])
    np.testing.assert_allclose(sc.problem.wind(x)[:, 0], 2 * np.sin(x[:, 1] / 20), rtol=1e-14)
    np.testing.assert_allclose(sc.problem.wind(x)[:, 1], 1.5 * np.cos(x[:, 0] / 15),
                               rtol=1e-14)


@pytest.mark.parametrize("barrier", [
    # each 1 from the domain's edge x1 = 10
    {"kind": "polygon", "vertices": [[11.0, 0.0], [13.0, -1.0], [13.0, 1.0]]},
    {"kind": "circle", "center": [15.0, 0.0], "radius": 4.0},
    {"kind": "halfplanes", "a": [[1.0, 0.0]], "b": [11.0]},  # x1 > 11
])
def test_a_barrier_wholly_outside_the_domain_is_refused(barrier):
    raw = copy.deepcopy(BASE_SCENARIO)
    raw["barrier"].append(barrier)
    with pytest.raises(ScenarioError) as info:
        scenario_from_dict(raw)
    assert str(info.value) == ("barrier[1]: the zone lies wholly outside the domain "
                               "[[-10.0, 10.0], [-10.0, 10.0]]")
    # within [mission] clearance of the domain it blocks the grown zone there: kept
    raw["mission"] = {"altitude": 50.0, "clearance": 0.75}
    with pytest.raises(ScenarioError, match=r"^barrier\[1\]: the zone lies wholly outside"):
        scenario_from_dict(raw)
    raw["mission"]["clearance"] = 1.25
    assert len(scenario_from_dict(raw).problem.barriers) == 2


def test_a_half_plane_far_from_the_domain_is_refused_and_one_on_its_edge_kept():
    """x1 > 1000 in a [-10, 10] domain blocks nothing: refused (it was accepted, its
    clipped polygon being empty); x1 >= 10, on the domain's edge, is kept."""
    raw = copy.deepcopy(BASE_SCENARIO)
    raw["barrier"].append({"kind": "halfplanes", "a": [[1.0, 0.0]], "b": [1000.0]})
    with pytest.raises(ScenarioError, match=r"^barrier\[1\]: the zone lies wholly outside"):
        scenario_from_dict(raw)
    raw["barrier"][-1]["b"] = [10.0]
    assert len(scenario_from_dict(raw).problem.barriers) == 2


def test_beyond_the_paper_example_plans_and_flies():
    """examples/beyond/corridor.toml: polygon + circle, expression wind, disk, fuel."""
    from windgraph.planner import fly, plan_fleet

    scenario = load_scenario(EXAMPLES / "beyond" / "corridor.toml")
    plan = plan_fleet(scenario)
    assert plan.assignment is not None and plan.assignment.objective == "bottleneck"
    assert np.all(np.isfinite(plan.assignment.costs))
    # the target inside the U is reachable only through its opening at the top
    inside = 3
    assert inside in plan.assignment.targets.tolist()
    result = fly(plan)
    assert result.all_arrived
    for f in result.flights:
        # waypoint guidance tracks the estimate; 3 % covers the midpoint-wind model error
        # of eq. 10 in this strongly varying wind (measured at most 1 %)
        assert f.realised_cost == pytest.approx(f.estimated_cost, rel=0.03)
        assert f.barrier_depth < 0.05 * scenario.problem.grid.mesh_size

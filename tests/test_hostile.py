"""Hostile and degenerate input (issue 12): every example of the issue, as a test.

Each one now ends in a right answer or in one clean error line; none loses data, none
allocates without an estimate first, none reaches a kernel unchecked.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES, grid3, problem3
from scenario_toml import small_scenario, to_toml

from windgraph import (
    BoxControl,
    Circle,
    CustomCost,
    DiskControl,
    ExpressionWind,
    Grid,
    HalfPlanes,
    MemoryLimitError,
    Polygon,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    UniformWind,
    WindgraphError,
    assign,
    build_graph,
    edge_costs,
    plan_fleet,
    scenario_from_dict,
    simulate,
    solve_segments,
)
from windgraph.cli import main
from windgraph.model.controls import _box_axis
from windgraph.model.costs import FuelCost

S4 = EXAMPLES / "time_s4.toml"
#: The wind-at-the-bound example: the x1 component of the control exactly cancels the
#: wind, the x2 component flies 20 at 5 per time unit.
BOUND_TIME = 4.0
#: The path's edge costs (0.4 or 0.8 each) summed: a few ulps.
SUM_RTOL = 1e-14


def run(argv, capsys):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, out, err, *fragments):
    assert code == 2, (code, out, err)
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("windgraph: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, err)


def write(tmp_path, scenario, name="s.toml") -> Path:
    path = tmp_path / name
    path.write_text(to_toml(scenario))
    return path


# --- wrong answers, silently ----------------------------------------------------------------
def bound_scenario(control=None):
    return small_scenario(wind={"kind": "uniform", "velocity": [5.0, 0.0]},
                          control=control or {"kind": "box", "umax": [5.0, 5.0]})


@pytest.mark.parametrize("method", [
    "dijkstra", "floyd-warshall", pytest.param("implicit", marks=pytest.mark.needs_numba)])
def test_wind_equal_to_the_bound_is_reachable_by_every_method(method):
    plan = plan_fleet(scenario_from_dict(bound_scenario()), method=method)
    assert plan.cost_matrix[0, 0] == pytest.approx(BOUND_TIME, rel=SUM_RTOL)


def test_signed_zero_directions_give_the_same_cost():
    c = BoxControl((5.0, 5.0))
    d = np.array([[0.0, 2.0], [-0.0, 2.0], [2.0, 0.0], [2.0, -0.0]])
    w = np.array([[5.0, 0.0], [5.0, 0.0], [0.0, -5.0], [0.0, -5.0]])
    for cost in (TimeCost(), FuelCost()):
        out = edge_costs(d, w, c, cost)
        assert out[0] == out[1] and out[2] == out[3]
    np.testing.assert_array_equal(edge_costs(d, w, c, TimeCost()), [0.4, 0.4, 0.4, 0.4])


@pytest.mark.parametrize("wk", [-5.0, 5.0, 4.999, -5.001, 5.001])
@pytest.mark.parametrize("dk", [0.0, -0.0])
def test_box_axis_on_an_axis_is_decided_exactly(dk, wk):
    lo, hi = _box_axis(np.asarray(dk), np.asarray(wk), 5.0)
    if abs(wk) <= 5.0:  # every rate admissible, the bound included
        assert (lo, hi) == (-np.inf, np.inf)
    else:
        assert (lo, hi) == (np.inf, -np.inf)


@pytest.mark.parametrize("control", [{"kind": "box", "umax": [5.0, 5.0]},
                                     {"kind": "disk", "speed": 5.0}])
@pytest.mark.parametrize("velocity", [[5.0, 0.0], [0.0, -5.0], [-5.0, 0.0], [0.0, 0.0],
                                      [5.0, 5.0]])
def test_forward_and_reverse_graphs_are_identical(control, velocity):
    sc = scenario_from_dict(small_scenario(wind={"kind": "uniform", "velocity": velocity},
                                           control=control))
    f = build_graph(sc.problem)
    r = build_graph(sc.problem, orientation="reverse")
    a, b = f.forward(), r.forward()
    a.sort_indices()
    b.sort_indices()
    np.testing.assert_array_equal(a.indptr, b.indptr)
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.data, b.data)  # bit for bit


@pytest.mark.needs_numba
def test_forward_reverse_and_numba_agree_on_the_bound_example():
    from windgraph.fields.implicit import ImplicitGraph

    sc = scenario_from_dict(bound_scenario())
    rev = build_graph(sc.problem, orientation="reverse").reverse().toarray()
    implicit = ImplicitGraph(sc.problem)
    rev[rev == 0] = np.inf  # no zero-cost edges in this time problem
    for node in range(sc.problem.grid.n_nodes):
        k1, k2 = divmod(node, 11)
        w = implicit.edge_weights(node)
        for e, (o1, o2) in enumerate(implicit.offsets):
            j1, j2 = k1 + o1, k2 + o2
            if 0 <= j1 < 11 and 0 <= j2 < 11:
                assert w[e] == rev[node, j1 * 11 + j2]


@pytest.mark.parametrize("formula", ["x1/0", "1e309", "log(x1 - 10)", "(-8)**(1/3)",
                                     "sqrt(x2 - 19)", "1e80"])
def test_non_finite_wind_in_the_domain_is_refused(tmp_path, capsys, formula):
    path = write(tmp_path, small_scenario(wind={"kind": "expression", "w1": formula,
                                                "w2": "0"}))
    for command in ("costs", "plan", "simulate"):
        assert_one_line_error(*run([command, path, "--json"], capsys), "wind")


def test_non_finite_wind_outside_the_domain_ends_the_flight_with_a_reason(capsys, tmp_path):
    # finite on the domain [0, 20]^2, nan beyond x1 < -0.5: a flight along the x1 = 0 edge
    # pushed outward by the wind stops with its reason, and the JSON is strict
    path = write(tmp_path, small_scenario(
        wind={"kind": "expression", "w1": "-4 + 0*sqrt(x1 + 0.5)", "w2": "0"},
        control={"kind": "box", "umax": [5.0, 5.0]}))
    code, out, err = run(["simulate", path, "--json", "--dt", "0.01"], capsys)
    assert code in (0, 1), err
    record = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert record["uavs"][0]["reason"]


def test_simulate_json_is_strict_when_costs_are_infinite(capsys, tmp_path):
    # a target nobody can reach: estimated cost inf becomes null with its reason
    path = write(tmp_path, small_scenario(wind={"kind": "uniform", "velocity": [0.0, -6.0]},
                                          fleet={"starts": [[0.0, 0.0]],
                                                 "targets": [[0.0, 20.0]]}))
    code, out, err = run(["simulate", path, "--json"], capsys)
    if code == 2:  # the assignment refuses an unreachable pair: one clean line
        assert_one_line_error(code, out, err)
        return
    record = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert record["uavs"][0]["estimated_cost"] is None
    assert record["uavs"][0]["null_reasons"]["estimated_cost"] == "inf"


def test_costs_json_gives_the_reason_of_every_null(capsys, tmp_path):
    # a wind of 6 against a control of 5 along x2: no target upwind is reachable. costs
    # --json wrote null for those pairs without a reason (converted before the strict pass)
    path = write(tmp_path, small_scenario(wind={"kind": "uniform", "velocity": [0.0, -6.0]},
                                          fleet={"starts": [[0.0, 10.0], [10.0, 10.0]],
                                                 "targets": [[0.0, 20.0], [10.0, 0.0]]}))
    code, out, err = run(["costs", path, "--json"], capsys)
    assert code == 0, err
    record = json.loads(out, parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert [[c is None for c in row] for row in record["costs"]] == [[True, False],
                                                                     [True, False]]
    assert record["null_reasons"] == {"costs": ["inf,", "inf,"]}


def test_json_safe_records_reasons():
    from windgraph.io.strict_json import json_dumps

    text = json_dumps({"a": float("inf"), "b": [1.0, float("nan")], "c": {"d": -np.inf}})
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": {"d": None,
                                "null_reasons": {"d": "-inf"}},
                                "null_reasons": {"a": "inf", "b": ",nan"}}
    # a matrix: one reason string per row (a flat string could not tell the rows apart)
    text = json_dumps({"m": [[1.0, np.inf], [2.0, 3.0], [np.nan, -np.inf]]})
    assert json.loads(text) == {"m": [[1.0, None], [2.0, 3.0], [None, None]],
                                "null_reasons": {"m": [",inf", "", "nan,-inf"]}}


def test_a_formula_cannot_write_into_the_positions():
    with pytest.raises(WindgraphError, match="exactly 1 argument"):
        ExpressionWind("0*sin(x1, x2)", "0")
    w = ExpressionWind("sin(x1) + x2", "x1 * x2")
    p = np.array([[1.0, 2.0], [3.0, 4.0]])
    before = p.copy()
    w(p)
    np.testing.assert_array_equal(p, before)


def test_far_offsets_with_a_fine_spacing_are_refused(tmp_path, capsys):
    path = write(tmp_path, small_scenario(domain={"bounds": [[1e17, 1e17 + 20],
                                                             [1e17, 1e17 + 20]]},
                                          fleet=None))
    assert_one_line_error(*run(["roadmap", path, "--out", tmp_path / "r.npz", "--targets",
                                "all"], capsys), "too fine")


# --- lost data ----------------------------------------------------------------------------
def test_plan_never_replaces_the_scenario_with_a_roadmap(tmp_path, capsys):
    victim = write(tmp_path, small_scenario(), "victim.toml")
    before = victim.read_bytes()
    assert_one_line_error(*run(["plan", victim, "--roadmap", victim], capsys),
                          "not a windgraph roadmap")
    assert victim.read_bytes() == before


def test_roadmap_dir_never_deletes_a_users_folder(tmp_path, capsys):
    folder = tmp_path / "D"
    (folder / "sub").mkdir(parents=True)
    np.save(folder / "roots.npy", np.arange(3))
    (folder / "notes.txt").write_text("mine")
    (folder / "sub" / "data.csv").write_text("1,2\n")
    path = write(tmp_path, small_scenario())
    assert_one_line_error(*run(["roadmap", path, "--format", "dir", "--out", folder], capsys),
                          "not a field store")
    assert sorted(p.name for p in folder.rglob("*")) == ["data.csv", "notes.txt",
                                                          "roots.npy", "sub"]


def test_an_interrupted_store_rebuild_keeps_the_old_store(tmp_path):
    problem = scenario_from_dict(small_scenario()).problem
    store = tmp_path / "store"
    old = Roadmap.build(problem, [0, 5, 7], store=store)
    before = np.array(old.cost_to_go)

    def interrupt(done, total):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Roadmap.build(problem, [1, 2, 3], store=store, progress=interrupt, workers=1)
    again = Roadmap.load(store)
    np.testing.assert_array_equal(again.cost_to_go, before)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store"]  # no temporary left
    # a rebuild that completes replaces it whole
    new = Roadmap.build(problem, [1, 2, 3], store=store)
    np.testing.assert_array_equal(new.roots, [1, 2, 3])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store"]


def test_scenario_files_are_read_within_their_size_limit(tmp_path, capsys):
    """Only regular files were size-checked: `costs /dev/zero` read until memory ran
    out, then blamed the problem's size."""
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (16 * 2**20 + 1))
    for path in (big, "/dev/zero"):
        assert_one_line_error(*run(["costs", path], capsys), "larger than 16 MiB")
    crlf = tmp_path / "crlf.toml"  # read as bytes now: CRLF line ends still parse
    crlf.write_bytes(to_toml(small_scenario()).replace("\n", "\r\n").encode())
    code, out, _ = run(["costs", crlf, "--json"], capsys)
    assert code == 0 and json.loads(out)["nodes"] == 121


def test_outputs_get_a_new_file_s_usual_permissions(tmp_path):
    """Stores were private (mkdtemp's 0o700) whatever the umask; files got 0o666 less it."""
    rm = Roadmap.build(problem3(BoxControl((2.0, 2.0)), TimeCost()), [0])
    old = os.umask(0o022)
    try:
        rm.save(tmp_path / "store", format="dir")
        rm.save(tmp_path / "r.npz")
    finally:
        os.umask(old)
    assert (tmp_path / "store").stat().st_mode & 0o777 == 0o755
    assert {p.stat().st_mode & 0o777 for p in (tmp_path / "store").iterdir()} == {0o644}
    assert (tmp_path / "r.npz").stat().st_mode & 0o777 == 0o644


def test_sigterm_mid_build_leaves_no_unfinished_store(tmp_path, capsys, monkeypatch):
    """SIGTERM killed the process where it stood: a hidden half-built store (149 MB in
    the probe) stayed beside the output. It now unwinds as Ctrl-C does: exit 143."""
    import signal

    from windgraph.fields import store as store_module

    def terminate_midway(self, meta):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("SIGTERM did not interrupt")  # pragma: no cover

    monkeypatch.setattr(store_module.FieldStore, "finalize", terminate_midway)
    path = write(tmp_path, small_scenario())
    before = signal.getsignal(signal.SIGTERM)
    code, _out, err = run(["roadmap", path, "--out", tmp_path / "store", "--format", "dir",
                          "--quiet"], capsys)
    assert (code, err) == (143, "windgraph: terminated\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]
    assert signal.getsignal(signal.SIGTERM) == before  # restored


def test_save_refuses_to_overwrite_foreign_files(tmp_path):
    rm = Roadmap.build(problem3(BoxControl((2.0, 2.0)), TimeCost()), [0])
    foreign = tmp_path / "data.npz"
    np.savez(foreign, x=np.arange(3))
    with pytest.raises(WindgraphError, match="not a windgraph roadmap"):
        rm.save(foreign)
    with pytest.raises(WindgraphError, match="not a field store"):
        rm.save(foreign, format="dir")
    assert np.load(foreign)["x"].tolist() == [0, 1, 2]
    # a user's npz whose first member is a roadmap's, and a user's folder holding only a
    # roots.npy, were both taken for windgraph's and replaced (CLI: --roadmap rebuilt over
    # it after saying it was not a roadmap)
    lookalike = tmp_path / "results.npz"
    np.savez(lookalike, roots=np.arange(3), my_data=np.ones(4))
    folder = tmp_path / "mydata"
    folder.mkdir()
    np.save(folder / "roots.npy", np.arange(5))
    with pytest.raises(WindgraphError, match="not a windgraph roadmap"):
        rm.save(lookalike)
    with pytest.raises(WindgraphError, match="not a field store"):
        rm.save(folder, format="dir")
    assert sorted(np.load(lookalike)) == ["my_data", "roots"]
    assert np.load(folder / "roots.npy").tolist() == [0, 1, 2, 3, 4]
    mine = tmp_path / "mine.npz"
    rm.save(mine)
    rm.save(mine)  # its own output: replaced
    truncated = tmp_path / "truncated.npz"  # a windgraph file cut short: rebuilt over
    truncated.write_bytes(mine.read_bytes()[:300])
    rm.save(truncated)
    assert Roadmap.load(truncated).roots.tolist() == [0]
    store = tmp_path / "store"
    rm.save(store, format="dir")
    rm.save(store, format="dir")  # its own store: replaced
    rm.save(mine, format="dir")  # a store may replace a roadmap file
    assert Roadmap.load(mine).roots.tolist() == [0]


# --- memory and size ------------------------------------------------------------------------
@pytest.mark.parametrize(("nodes", "radius", "methods", "fragment"), [
    ([100000, 100000], 3.0, ("dijkstra", "floyd-warshall", "implicit"), "int32"),
    ([20000, 20000], 3.0, ("dijkstra", "floyd-warshall", "implicit"), "memory limit"),
    # the implicit graph stores no edges: these two fit in 1 GiB that way (a result)
    ([3, 100000], 10.0, ("dijkstra", "floyd-warshall"), "memory limit"),
    ([201, 201], 1e6, ("dijkstra", "floyd-warshall"), "memory limit"),
])
def test_large_problems_are_refused_before_allocating(tmp_path, capsys, nodes, radius,
                                                      methods, fragment):
    path = write(tmp_path, small_scenario(grid={"nodes": nodes, "radius": radius}))
    for method in methods:
        assert_one_line_error(*run(["costs", path, "--method", method, "--memory-limit", "1"],
                                   capsys), fragment)


def test_the_memory_error_names_the_alternative(tmp_path, capsys):
    path = write(tmp_path, small_scenario(grid={"nodes": [4001, 4001], "radius": 0.05}))
    code, out, err = run(["costs", path, "--memory-limit", "1"], capsys)
    assert_one_line_error(code, out, err, "--method implicit")


def test_implicit_honours_the_memory_limit(tmp_path, capsys):
    path = write(tmp_path, small_scenario(grid={"nodes": [40001, 40001], "radius": 0.001},
                                          fleet={"starts": [[0.0, 0.0]],
                                                 "targets": [[1.0, 1.0]]}))
    assert_one_line_error(*run(["costs", path, "--method", "implicit", "--memory-limit",
                                "2"], capsys), "memory limit")


@pytest.mark.parametrize(("change", "fragment"), [
    ({"simulation": {"max_time": 1e30, "dt": 0.01}}, "integration steps"),
    ({"control": {"kind": "box", "umax": [1e-300, 1e-300]}}, "umax"),
    ({"domain": {"bounds": [[0.0, 1e154], [0.0, 1e154]]}}, "bounds"),
    ({"domain": {"bounds": [[0.0, 1e-310], [0.0, 1e-310]]}}, "too fine"),
    ({"barrier": [{"kind": "polygon",
                   "vertices": [[1e308, 0.0], [0.0, 1e308], [-1e308, 0.0]]}]}, "vertices"),
    ({"grid": {"nodes": [2**40, 2**40], "radius": 3.0}}, "nodes"),
    ({"wind": {"kind": "expression", "w1": "+".join(["x1"] * 6000), "w2": "0"}}, "too long"),
    ({"wind": {"kind": "expression", "w1": "+".join(["1"] * 2600), "w2": "0"}}, "terms"),
    ({"wind": {"kind": "expression", "w1": "-" * 9000 + "x1", "w2": "0"}}, "w1"),
])
def test_numbers_that_meet_integers_are_range_checked(tmp_path, capsys, change, fragment):
    path = write(tmp_path, small_scenario(**change))
    assert_one_line_error(*run(["simulate", path], capsys), fragment)


def test_tiny_dt_is_refused(capsys):
    assert_one_line_error(*run(["simulate", S4, "--dt", "1e-300"], capsys), "steps")


def test_huge_memory_limit_is_refused(capsys):
    assert_one_line_error(*run(["costs", S4, "--memory-limit", "1e300"], capsys),
                          "memory-limit")


def test_a_thousand_term_sum_evaluates():
    w = ExpressionWind("+".join(["x1"] * 1000), "0")
    np.testing.assert_allclose(w(np.array([[0.5, 0.0]]))[0, 0], 500.0, rtol=1e-12)


# --- roadmap files --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    sc = scenario_from_dict(small_scenario())
    rm = Roadmap.build(sc.problem, sc.problem.grid.nearest_node(sc.fleet.targets))
    path = tmp_path_factory.mktemp("rm") / "good.npz"
    rm.save(path)
    return sc, rm, path


def _npz(path, **arrays):
    with zipfile.ZipFile(path, "w") as zf:
        for name, a in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
            zf.writestr(f"{name}.npy", buf.getvalue())


def _members(rm, **changes):
    arrays = {"roots": rm.roots, "cost_to_go": np.asarray(rm.cost_to_go),
              "next_hop": np.asarray(rm.next_hop), "meta": np.array(json.dumps(rm._meta()))}
    arrays.update(changes)
    return arrays


def hostile_files(rm, good: Path):
    n = rm.n_nodes
    raw = good.read_bytes()
    yield "empty", b""
    yield "truncated", raw[: len(raw) // 2]
    yield "garbage tail", raw[:-30] + b"\0" * 30
    cases = {
        "wrong shape": _members(rm, next_hop=np.zeros((1, n - 1), np.int32)),
        "wrong dtype": _members(rm, next_hop=np.asarray(rm.next_hop, np.int64)),
        "int costs": _members(rm, cost_to_go=np.zeros((1, n), np.int64)),
        "out of range": _members(rm, next_hop=np.full((1, n), n + 5, np.int32)),
        "negative hop": _members(rm, next_hop=np.full((1, n), -7, np.int32)),
        "nan costs": _members(rm, cost_to_go=np.full((1, n), np.nan)),
        "negative costs": _members(rm, cost_to_go=-np.asarray(rm.cost_to_go) - 1),
        "roots out of range": _members(rm, roots=np.array([n + 3])),
        "missing member": {k: v for k, v in _members(rm).items() if k != "next_hop"},
        "meta not json": _members(rm, meta=np.array("{not json")),
        "meta bad grid": _members(rm, meta=np.array(json.dumps(
            {**rm._meta(), "grid": {"bounds": [[0, 1], [0, 1]], "shape": [1e9, "x"]}}))),
        "meta nested": _members(rm, meta=np.array("[" * 100000 + "]" * 100000)),
        "object dtype": None,
    }
    for name, members in cases.items():
        buf = io.BytesIO()
        if members is None:  # a pickled object array: never unpickled
            with zipfile.ZipFile(buf, "w") as zf:
                inner = io.BytesIO()
                np.lib.format.write_array(inner, np.array([object()], dtype=object),
                                          allow_pickle=True)
                for m in ("roots", "cost_to_go", "next_hop", "meta"):
                    zf.writestr(f"{m}.npy", inner.getvalue())
        else:
            _npz(buf, **members)
        yield name, buf.getvalue()


def test_hostile_roadmap_files_are_refused(saved, tmp_path):
    _sc, rm, good = saved
    for name, blob in hostile_files(rm, good):
        path = tmp_path / f"{name}.npz"
        path.write_bytes(blob)
        for mmap in (False, True):
            with pytest.raises(WindgraphError, match="cannot read roadmap"):
                Roadmap.load(path, mmap=mmap)


def test_hostile_roadmaps_through_the_cli_are_rebuilt_or_refused(saved, tmp_path, capsys):
    sc, rm, good = saved
    scenario = write(tmp_path, small_scenario())
    for name, blob in hostile_files(rm, good):
        path = tmp_path / f"{name}.npz"
        path.write_bytes(blob)
        code, out, err = run(["costs", scenario, "--json", "--roadmap", path], capsys)
        if code == 0:  # recognised as a (damaged) windgraph roadmap: rebuilt over
            assert "not reusing roadmap" in err
            Roadmap.load(path).check_matches(sc.problem)
        else:
            assert_one_line_error(code, out, err, "not a windgraph roadmap")
            assert path.read_bytes() == blob


def test_an_inflating_member_is_refused_from_its_header(saved, tmp_path):
    _, rm, _ = saved
    n = rm.n_nodes
    k = 50_000_000 // (12 * n)  # about 50 MB of zeros, a few hundred kB compressed
    path = tmp_path / "bomb.npz"
    members = _members(rm, roots=np.arange(k) % n, cost_to_go=np.zeros((k, n)),
                       next_hop=np.zeros((k, n), np.int32))
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, a in members.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
            zf.writestr(f"{name}.npy", buf.getvalue())
    assert path.stat().st_size < 2_000_000
    with pytest.raises(WindgraphError, match="memory limit"):
        Roadmap.load(path, memory_limit=10_000_000)
    with pytest.raises(WindgraphError, match="compressed"):
        Roadmap.load(path, mmap=True)


def test_a_store_with_a_bad_field_is_refused(saved, tmp_path):
    _, rm, _ = saved
    store = tmp_path / "store"
    rm.save(store, format="dir")
    np.save(store / "next_hop.npy", np.zeros((1, 5), np.int32))
    with pytest.raises(WindgraphError, match="cannot read roadmap"):
        Roadmap.load(store, mmap=True)


# --- tracebacks -----------------------------------------------------------------------------
def test_closed_stderr_and_stdout(tmp_path):
    bad = write(tmp_path, small_scenario(grid={"nodes": [1, 11], "radius": 3.0}))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    for redirect in ("2>&-", ">&-", ">&- 2>&-"):
        proc = subprocess.run(f"'{sys.executable}' -m windgraph.cli costs '{bad}' {redirect}",
                              shell=True, capture_output=True, text=True, env=env, timeout=120)
        assert proc.returncode == 2, (redirect, proc.stderr)
        assert "Traceback" not in proc.stderr
    # a good command whose output cannot be written: an error, not a traceback
    proc = subprocess.run(f"'{sys.executable}' -m windgraph.cli costs '{S4}' >&-", shell=True,
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.startswith("windgraph: error:")


# --- Python API -----------------------------------------------------------------------------
def test_roadmap_build_argument_checks():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    other = problem3(BoxControl((3.0, 3.0)), TimeCost())
    with pytest.raises(WindgraphError, match="dtype"):
        Roadmap.build(problem, [0], dtype=np.int32)
    with pytest.raises(WindgraphError, match="workers"):
        Roadmap.build(problem, [0], workers=0)
    with pytest.raises(WindgraphError, match="graph"):
        Roadmap.build(problem, [0], graph=build_graph(other))
    Roadmap.build(problem, [0], graph=build_graph(problem))  # its own graph: fine
    rm = Roadmap.build(problem, [0, 8])
    with pytest.raises(WindgraphError, match="integer"):
        rm.cost(0, 120.5)
    with pytest.raises(WindgraphError, match="integer"):
        rm.cost(0.5, 8)
    assert rm.cost(0, 8.0) == rm.cost(0, 8)


def bad_calls():
    """(label, callable) pairs: each must raise WindgraphError, never a bare numpy error."""
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, [0, 8])
    grid = grid3()
    values = [None, "x", b"x", object(), [1, "a"], {"a": 1}, np.nan, np.inf, -1, 0, 1.5,
              True, [[1, 2], [3]], 1e300, -1e300, complex(1, 1), np.array(["a"]), ()]
    calls = []
    for v in values:
        calls += [
            ("Grid.from_bounds bounds", lambda v=v: Grid.from_bounds(v, (3, 3))),
            ("Grid.from_bounds shape", lambda v=v: Grid.from_bounds([[0, 1], [0, 1]], v)),
            ("Grid.from_spacing", lambda v=v: Grid.from_spacing([[0, 1], [0, 1]], v)),
            ("BoxControl", lambda v=v: BoxControl(v)),
            ("DiskControl", lambda v=v: DiskControl(v)),
            ("Problem radius", lambda v=v: Problem(grid, v, UniformWind((1, 0)),
                                                    BoxControl((2, 2)), TimeCost())),
            ("Problem grid", lambda v=v: Problem(v, 1.0, UniformWind((1, 0)),
                                                  BoxControl((2, 2)), TimeCost())),
            ("Roadmap.build targets", lambda v=v: Roadmap.build(problem, v)),
            ("Roadmap.build method", lambda v=v: Roadmap.build(problem, [0], method=v)),
            ("Roadmap.build dtype", lambda v=v: Roadmap.build(problem, [0], dtype=v)),
            ("Roadmap.build workers", lambda v=v: Roadmap.build(problem, [0], workers=v)),
            ("Roadmap.build memory_limit",
             lambda v=v: Roadmap.build(problem, [0], memory_limit=v)),
            ("Roadmap.build graph", lambda v=v: Roadmap.build(problem, [0], graph=v)),
            ("Roadmap.build problem", lambda v=v: Roadmap.build(v, [0])),
            ("rm.cost source", lambda v=v: rm.cost(v, 0)),
            ("rm.cost target", lambda v=v: rm.cost(0, v)),
            ("rm.next_node", lambda v=v: rm.next_node(v, 8)),
            ("rm.path", lambda v=v: rm.path(v, 8)),
            ("rm.root_index", lambda v=v: rm.root_index(v)),
            ("build_graph", lambda v=v: build_graph(v)),
            ("build_graph block_edges", lambda v=v: build_graph(problem, block_edges=v)),
            ("simulate starts", lambda v=v: simulate(problem, rm, v, [[2, 2]])),
            ("simulate dt", lambda v=v: simulate(problem, rm, [[0, 0]], [[2, 2]], dt=v)),
            ("simulate max_time",
             lambda v=v: simulate(problem, rm, [[0, 0]], [[2, 2]], max_time=v)),
            ("ExpressionWind", lambda v=v: ExpressionWind(v, "0")),
            ("grid.nearest_node", lambda v=v: grid.nearest_node(v)),
            ("UniformWind", lambda v=v: UniformWind(v)),
            ("RotationWind", lambda v=v: RotationWind(v)),
            ("assign costs", lambda v=v: assign(v)),
            ("assign method", lambda v=v: assign([[1.0]], v)),
            ("Circle", lambda v=v: Circle(v, 1.0)),
            ("Circle radius", lambda v=v: Circle((0.0, 0.0), v)),
            ("Polygon", lambda v=v: Polygon.create(v)),
            ("HalfPlanes", lambda v=v: HalfPlanes.create(v, [1.0])),
            ("Polygon holes", lambda v=v: Polygon.create([[0, 0], [3, 0], [0, 3]], v)),
            ("edge_costs d", lambda v=v: edge_costs(v, [[1.0, 0.0]], DiskControl(2.0),
                                                    TimeCost())),
            ("edge_costs w", lambda v=v: edge_costs([[1.0, 0.0]], v, DiskControl(2.0),
                                                    TimeCost())),
            ("edge_costs control", lambda v=v: edge_costs([[1.0, 0.0]], [[0.0, 0.0]], v,
                                                          TimeCost())),
            ("edge_costs cost", lambda v=v: edge_costs([[1.0, 0.0]], [[0.0, 0.0]],
                                                       DiskControl(2.0), v)),
            ("solve_segments d", lambda v=v: solve_segments(v, [[0.0, 0.0]], DiskControl(2.0),
                                                            FuelCost())),
            ("solve_segments w", lambda v=v: solve_segments([[1.0, 0.0]], v, DiskControl(2.0),
                                                            FuelCost())),
            ("solve_segments midpoints", lambda v=v: solve_segments(
                [[1.0, 0.0]], [[0.0, 0.0]], DiskControl(2.0), _CUSTOM, v)),
        ]
    return calls


_CUSTOM = CustomCost(lambda p, u: 1.0 + 0.0 * p[..., 0])


def test_eq10_and_model_entry_points_name_the_argument():
    # each was a TypeError, IndexError or ValueError from numpy, or a silent misreading
    tri = [[0, 0], [3, 0], [0, 3]]
    d, box, time = np.array([[1.0, 0.0]]), DiskControl(2.0), TimeCost()
    calls = {
        r"^holes must be a sequence of rings": lambda: Polygon.create(tri, np.nan),
        r"^w must have shape \(\.\.\., 2\), got \(\)": lambda: edge_costs(d, np.nan, box, time),
        r"^w must have shape \(\.\.\., 2\), got \(3,\)":  # used two of the three
            lambda: edge_costs(d, [1.0, 2.0, 3.0], box, time),
        r"^d must have shape \(\.\.\., 2\), got \(3,\)":
            lambda: solve_segments([1, 2, 3], d, box, time),
        r"^w must have the shape of d \(2, 2\), got \(3, 2\)":
            lambda: solve_segments(np.ones((2, 2)), np.ones((3, 2)), box, time),
        r"^d must be an array of numbers": lambda: edge_costs([[True, False]], d, box, time),
        r"^midpoints must be given with a CustomCost": lambda: edge_costs(d, d, box, _CUSTOM),
        r"^radius must be a finite number > 0, got 1000": lambda: Problem(
            grid3(), 10**400, UniformWind((0.5, 0.0)), box, time),
    }
    for message, call in calls.items():
        with pytest.raises(WindgraphError, match=message):
            call()
    # a Python int beyond int64 is the float it equals (np.isfinite refused it)
    big = Problem(grid3(), 2**70, UniformWind((0.5, 0.0)), box, time)
    assert big.fingerprint == Problem(grid3(), float(2**70), UniformWind((0.5, 0.0)), box,
                                      time).fingerprint
    # a wind that broadcasts against the displacements is still read as before
    np.testing.assert_array_equal(edge_costs(np.ones((3, 2)), [0.5, 0.0], box, time),
                                  edge_costs(np.ones((3, 2)), np.tile([0.5, 0.0], (3, 1)),
                                             box, time))


#: Calls with these values are valid for these entries (they return a result).
def test_wrong_typed_api_calls_raise_windgraph_errors():
    failures = []
    n_raised = 0
    for label, call in bad_calls():
        try:
            with np.errstate(all="ignore"):
                call()
        except WindgraphError:
            n_raised += 1
        except Exception as exc:
            failures.append(f"{label}: {type(exc).__name__}: {exc}"[:160])
    assert not failures, "\n".join(failures)
    assert n_raised > 300


# --- eq. 10 at its boundaries: numpy and the numba twin agree on every edge case -----------
EDGE_D = [(0.0, 2.0), (-0.0, 2.0), (0.0, -2.0), (-0.0, -2.0), (2.0, 0.0), (2.0, -0.0),
          (-2.0, 0.0), (1.5, -1.5), (1e-300, 2.0)]
EDGE_W = [(5.0, 0.0), (-5.0, 0.0), (0.0, 5.0), (0.0, -5.0), (5.0, 5.0), (-5.0, 5.0),
          (0.0, 0.0), (-0.0, -0.0), (4.999, 0.0), (5.001, 0.0), (np.inf, 0.0),
          (np.nan, 0.0), (0.0, -np.inf)]


@pytest.mark.parametrize("control", [BoxControl((5.0, 5.0)), DiskControl(5.0)])
@pytest.mark.parametrize("cost", [TimeCost(), FuelCost()])
@pytest.mark.needs_numba
def test_numpy_and_numba_agree_on_every_boundary_case(control, cost):
    from windgraph import _compiled
    from windgraph.model.edge_costs import edge_costs_xy

    k = _compiled.load()
    box = isinstance(control, BoxControl)
    code = k.CONTROL_BOX if box else k.CONTROL_DISK
    umax = control.umax if box else (0.0, 0.0)
    speed = 0.0 if box else control.speed
    cost_code = k.COST_TIME if isinstance(cost, TimeCost) else k.COST_FUEL
    for d in EDGE_D:
        for w in EDGE_W:
            with np.errstate(all="ignore"):
                mine = float(edge_costs_xy(np.float64(d[0]), np.float64(d[1]),
                                           np.float64(w[0]), np.float64(w[1]), control, cost))
            theirs = k._edge_cost(d[0], d[1], w[0], w[1], code, umax[0], umax[1], speed,
                                  cost_code)
            assert mine == theirs or (np.isnan(mine) and np.isnan(theirs)), (d, w, mine,
                                                                             theirs)
            assert not np.isnan(mine)  # infeasible is inf, never nan
            if not np.all(np.isfinite(w)):
                assert mine == np.inf  # a non-finite wind admits no control
            # the sign of a zero never matters
            flipped = tuple(-0.0 if x == 0 else x for x in d)
            with np.errstate(all="ignore"):
                again = float(edge_costs_xy(np.float64(flipped[0]), np.float64(flipped[1]),
                                            np.float64(w[0]), np.float64(w[1]), control, cost))
            assert again == mine, (d, w)


def test_a_hand_made_roadmap_is_checked_before_a_kernel_reads_it():
    problem = problem3(BoxControl((2.0, 2.0)), TimeCost())
    rm = Roadmap.build(problem, [8])
    with pytest.raises(WindgraphError, match="next_hop"):
        Roadmap(rm.grid, rm.roots, rm.cost_to_go, rm.next_hop[:, :5], "dijkstra")
    with pytest.raises(WindgraphError, match="next_hop"):
        Roadmap(rm.grid, rm.roots, rm.cost_to_go, rm.next_hop.astype(np.int64), "dijkstra")
    bad = rm.next_hop.copy()
    bad[0, 3] = 10**6
    forged = Roadmap(rm.grid, rm.roots, rm.cost_to_go, bad, "dijkstra")
    for engine in ("numpy", "numba"):
        with pytest.raises(WindgraphError, match="next hops"):
            simulate(problem, forged, [[0.0, 1.0]], [[2.0, 2.0]], engine=engine)


@pytest.mark.parametrize("seed", range(20))
def test_stencil_counts_match_the_stencil(seed):
    from windgraph.offline.graph import n_candidate_pairs
    from windgraph.resources import graph_build_bytes, stencil_counts

    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(2, 30)), int(rng.integers(2, 30)))
    grid = Grid.from_bounds([[0.0, rng.uniform(1, 50)], [0.0, rng.uniform(1, 50)]], shape)
    radius = float(rng.uniform(grid.spacing.max(), 3 * grid.spacing.max() + 1))
    problem = Problem(grid, radius, UniformWind((0.0, 0.0)), BoxControl((1.0, 1.0)),
                      TimeCost())
    k, e = stencil_counts(grid.spacing, grid.shape, radius)
    assert k == len(grid.stencil(radius))
    assert e == n_candidate_pairs(problem)
    g = build_graph(problem)
    assert graph_build_bytes(grid.spacing, grid.shape, radius) >= (
        g.matrix.data.nbytes + g.matrix.indices.nbytes + g.matrix.indptr.nbytes)


def test_all_pairs_roots_are_not_allocated_before_the_estimate():
    # 4e8 roots would be 3.2 GB of node numbers: refused from the sizes alone
    import tracemalloc

    grid = Grid.from_bounds([[0.0, 20.0], [0.0, 20.0]], (20000, 20000))
    problem = Problem(grid, 0.002, UniformWind((1.0, 0.0)), BoxControl((5.0, 5.0)),
                      TimeCost())
    tracemalloc.start()
    try:
        for method in ("dijkstra", "floyd-warshall", "implicit"):
            with pytest.raises(MemoryLimitError):
                Roadmap.build(problem, None, method=method, memory_limit=2**30)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 64 * 2**20


def test_a_huge_fleet_is_refused_before_its_cost_matrix(tmp_path, capsys):
    pts = [[float(i % 20), float(i // 20)] for i in range(400)]
    path = write(tmp_path, small_scenario(fleet={"starts": pts, "targets": pts,
                                                 "assignment": "hungarian"}))
    assert_one_line_error(*run(["plan", path, "--memory-limit", "0.001"], capsys),
                          "cost matrix")


def test_reproduce_json_files_give_the_reason_of_every_null():
    from windgraph.io.strict_json import json_text

    text = json_text([{"cost": float("inf"), "name": None}, {"cost": 1.5}])
    assert text.endswith("}\n]\n")
    assert json.loads(text) == [{"cost": None, "name": None, "null_reasons": {"cost": "inf"}},
                                {"cost": 1.5}]


def test_public_entry_points_name_an_argument_of_the_wrong_kind():
    # each was an AttributeError deep inside ('NoneType' object has no attribute ...)
    import windgraph
    from windgraph.planner import scenario_roadmap

    scenario = scenario_from_dict(small_scenario())
    plan = plan_fleet(scenario)
    problem, roadmap, fleet = scenario.problem, plan.roadmap, scenario.require_fleet()
    calls = {
        "plan must be a FleetPlan, got Scenario": lambda: windgraph.fly(scenario),
        "roadmap must be a Roadmap, got Problem":
            lambda: simulate(problem, problem, fleet.starts, fleet.targets),
        "problem must be a Problem, got Roadmap":
            lambda: simulate(roadmap, roadmap, fleet.starts, fleet.targets),
        "problem must be a Problem, got NoneType":
            lambda: windgraph.optimal_path(None, fleet.starts[0], fleet.targets[0]),
        "roadmap must be a Roadmap, got str":
            lambda: windgraph.deconflict(problem, "roadmap", fleet.starts, fleet.targets, 1.0),
        "scenario must be a Scenario, got Problem": lambda: scenario_roadmap(problem),
        "problem must be a Problem, got Scenario": lambda: build_graph(scenario),
    }
    for message, call in calls.items():
        with pytest.raises(WindgraphError, match=message):
            call()

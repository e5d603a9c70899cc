"""The ``windgraph`` command line: costs, plan, simulate, saved roadmaps, bad input.

Commands run in-process through :func:`windgraph.cli.main` (output captured), a few
through the installed console script. The s = 1 roadmap is built once for the module
and reused through ``--roadmap``, as a user would.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES

import windgraph.io.export
from windgraph import Roadmap, load_scenario
from windgraph.cli import main
from windgraph.planner import scenario_roadmap

S1 = EXAMPLES / "time_s1.toml"
S2 = EXAMPLES / "time_s2.toml"
S4 = EXAMPLES / "time_s4.toml"
SCRIPT = Path(sys.executable).with_name("windgraph")

#: Floyd-Warshall against Dijkstra: the same sums in a different order, a few ulps.
METHOD_RTOL = 1e-12
#: Trajectory CSV columns are written with %.9g (positions, controls): relative rounding.
CSV_RTOL = 1e-8


def run(argv, capsys):
    """``(exit status, stdout, stderr)`` of ``windgraph argv`` run in-process."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse usage errors exit through SystemExit
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, out, err, *fragments):
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("windgraph: error: "), err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, err)


def no_build(*args, **kwargs):
    raise AssertionError("the roadmap was rebuilt instead of reused")


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """The s = 4 scenario on a 21 x 21 grid (s = 10, r = 10 sqrt(2)): 441 nodes, so that
    Floyd-Warshall's N^3 takes milliseconds (6 s a run on the 2601 nodes of s = 4)."""
    text = S4.read_text()
    text = text.replace("nodes = [51, 51]", "nodes = [21, 21]").replace(
        "radius = 5.656854249492381", "radius = 14.142135623730951")
    assert "[21, 21]" in text and "14.1421" in text
    path = tmp_path_factory.mktemp("coarse") / "time_s10.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def s1(tmp_path_factory):
    """``costs time_s1.toml --json --roadmap FILE`` run once: output, file, its mtime."""
    path = tmp_path_factory.mktemp("roadmap") / "time_s1.npz"
    assert not path.exists()
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["costs", str(S1), "--json", "--roadmap", str(path)])
    return {"code": code, "out": out.getvalue(), "err": err.getvalue(), "path": path,
            "mtime": path.stat().st_mtime_ns}


# --- costs ----------------------------------------------------------------------------
def test_costs_time_s1_json(s1):
    assert s1["code"] == 0 and s1["err"] == ""
    record = json.loads(s1["out"])
    assert record["nodes"] == 40401
    assert record["edges"] == 3140292
    assert record["start_nodes"] == [90, 110, 4110, 4130]
    assert record["target_nodes"] == [38340, 38315, 28170, 30170]
    assert np.round(record["costs"][0], 4).tolist() == [13.2968, 13.6629, 14.6176, 15.6916]
    assert np.shape(record["costs"]) == (4, 4)
    assert s1["path"].exists()  # --roadmap FILE created


def test_costs_reuses_the_saved_roadmap(s1, capsys, monkeypatch):
    monkeypatch.setattr(Roadmap, "build", no_build)
    code, out, err = run(["costs", S1, "--json", "--roadmap", s1["path"]], capsys)
    assert code == 0 and err == ""
    assert json.loads(out) == json.loads(s1["out"])
    assert s1["path"].stat().st_mtime_ns == s1["mtime"]  # not rewritten


def test_costs_table(s1, capsys, monkeypatch):
    monkeypatch.setattr(Roadmap, "build", no_build)
    code, out, _ = run(["costs", S1, "--roadmap", s1["path"]], capsys)
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("40401 nodes, 3140292 edges")
    assert len(lines) == 2 + 4  # title, header, one row per start
    assert "13.2968" in lines[2] and "15.6916" in lines[2]


# --- plan -----------------------------------------------------------------------------
def test_plan_time_s1_json(s1, capsys, monkeypatch):
    monkeypatch.setattr(Roadmap, "build", no_build)
    code, out, err = run(["plan", S1, "--json", "--roadmap", s1["path"]], capsys)
    assert code == 0 and err == ""
    record = json.loads(out)
    assert record["objective"] == "sum" and record["method"] == "permutations"
    assert round(record["total_cost"], 3) == 53.373
    fleet = load_scenario(S1).require_fleet()
    rows = record["assignment"]
    assert [r["uav"] for r in rows] == [0, 1, 2, 3]
    assert [r["target_index"] for r in rows] == [0, 1, 2, 3]  # the identity
    for r in rows:
        assert r["start"] == fleet.starts[r["uav"]].tolist()
        assert r["target"] == fleet.targets[r["target_index"]].tolist()
    costs = [r["estimated_cost"] for r in rows]
    assert round(costs[0], 4) == 13.2968
    np.testing.assert_allclose(sum(costs), record["total_cost"], rtol=1e-12)
    assert record["makespan"] == max(costs)


@pytest.mark.parametrize("method", ["hungarian", "bottleneck"])
def test_plan_other_assignments(s1, capsys, monkeypatch, method):
    monkeypatch.setattr(Roadmap, "build", no_build)
    _, out, _ = run(["plan", S1, "--json", "--roadmap", s1["path"]], capsys)
    perm = json.loads(out)
    code, out, _ = run(["plan", S1, "--json", "--roadmap", s1["path"], "--assignment", method],
                       capsys)
    assert code == 0
    record = json.loads(out)
    assert record["method"] == method
    if method == "hungarian":
        np.testing.assert_allclose(record["total_cost"], perm["total_cost"], rtol=1e-12)
    else:
        assert record["objective"] == "bottleneck"
        assert record["makespan"] <= perm["makespan"]


def test_plan_table(s1, capsys, monkeypatch):
    monkeypatch.setattr(Roadmap, "build", no_build)
    code, out, _ = run(["plan", S1, "--roadmap", s1["path"]], capsys)
    assert code == 0
    assert "permutations" in out.splitlines()[0]
    assert out.splitlines()[-1].startswith("total 53.3730")


# --- simulate -------------------------------------------------------------------------
UAV_KEYS = {"uav", "target_index", "arrived", "time", "fuel", "path_length", "realised_cost",
            "estimated_cost", "final_position"}


def test_simulate_json_and_csv_trajectories(s1, capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(Roadmap, "build", no_build)
    csv = tmp_path / "paths.csv"
    code, out, err = run(["simulate", S1, "--json", "--roadmap", s1["path"],
                          "--trajectories", csv], capsys)
    assert code == 0 and err == ""
    record = json.loads(out)
    assert record["dt"] == 0.001 and record["objective"] == "time"
    assert record["mode"] == "waypoint"
    uavs = record["uavs"]
    assert [u["uav"] for u in uavs] == [0, 1, 2, 3]
    for u in uavs:
        assert set(u) >= UAV_KEYS
        assert u["arrived"] is True
        assert u["realised_cost"] == u["time"]
    assert round(uavs[0]["estimated_cost"], 4) == 13.2968
    # the CSV: header, then per UAV its samples from the start to the final position
    lines = csv.read_text().splitlines()
    assert lines[0] == "uav,t,x1,x2,u1,u2"
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape[1] == 6
    starts = load_scenario(S1).require_fleet().starts
    for u in uavs:
        rows = table[table[:, 0] == u["uav"]]
        assert rows[0, 1] == 0.0
        np.testing.assert_allclose(rows[0, 2:4], starts[u["uav"]], rtol=CSV_RTOL)
        np.testing.assert_allclose(rows[-1, 2:4], u["final_position"], rtol=CSV_RTOL)
        np.testing.assert_allclose(rows[-1, 1], u["time"], atol=5e-7)  # written as %.6f
        assert np.all(np.diff(rows[:, 1]) > 0)
    assert list(tmp_path.iterdir()) == [csv]  # no temporary file left beside it


def test_simulate_npz_trajectories(capsys, tmp_path):
    path = tmp_path / "paths.npz"
    code, out, _ = run(["simulate", S4, "--json", "--dt", "0.01", "--trajectories", path],
                       capsys)
    assert code == 0
    record = json.loads(out)
    assert record["dt"] == 0.01
    with np.load(path) as z:
        assert set(z.files) == {"uav", "t", "position", "control", "summary"}
        n = len(z["t"])
        assert z["uav"].shape == (n,) and z["position"].shape == (n, 2)
        assert z["control"].shape == (n, 2)
        assert sorted(set(z["uav"].tolist())) == [0, 1, 2, 3]
        summary = json.loads(str(z["summary"]))
    record.pop("mode")
    assert summary == record


def test_simulate_table_and_exit_status_when_a_uav_does_not_arrive(capsys, tmp_path):
    text = S4.read_text().replace("dt = 0.001", "dt = 0.01\nmax_time = 1.0")
    assert "max_time" in text
    scenario = tmp_path / "short.toml"
    scenario.write_text(text)
    code, out, _ = run(["simulate", scenario], capsys)
    assert code == 1  # ran fine, but not every UAV arrived
    assert "NO" in out and "time limit" in out
    code, out, _ = run(["simulate", scenario, "--json"], capsys)
    assert code == 1
    assert not any(u["arrived"] for u in json.loads(out)["uavs"])


# --- methods and saved roadmaps ---------------------------------------------------------
def test_floyd_warshall_equals_dijkstra(capsys, coarse):
    code, out, _ = run(["costs", coarse, "--json"], capsys)
    assert code == 0
    dijkstra = json.loads(out)
    code, out, _ = run(["costs", coarse, "--json", "--method", "floyd-warshall"], capsys)
    assert code == 0
    fw = json.loads(out)
    for key in ("nodes", "edges", "start_nodes", "target_nodes"):
        assert fw[key] == dijkstra[key]
    assert dijkstra["nodes"] == 441
    np.testing.assert_allclose(fw["costs"], dijkstra["costs"], rtol=METHOD_RTOL)


def test_roadmap_file_created_then_reused(capsys, monkeypatch, tmp_path):
    path = tmp_path / "s4.npz"
    code, first, err = run(["plan", S4, "--json", "--roadmap", path], capsys)
    assert code == 0 and err == "" and path.exists()
    mtime = path.stat().st_mtime_ns
    monkeypatch.setattr(Roadmap, "build", no_build)
    code, second, err = run(["plan", S4, "--json", "--roadmap", path], capsys)
    assert code == 0 and err == ""
    assert second == first
    assert path.stat().st_mtime_ns == mtime
    code, _, _ = run(["simulate", S4, "--json", "--dt", "0.01", "--roadmap", path], capsys)
    assert code == 0 and path.stat().st_mtime_ns == mtime


def test_mismatching_roadmap_is_rebuilt_with_a_note(capsys, tmp_path):
    path = tmp_path / "roadmap.npz"
    scenario_roadmap(load_scenario(S4), path=path)  # a roadmap of another problem
    code, out, err = run(["costs", S2, "--json", "--roadmap", path], capsys)
    assert code == 0
    assert "not reusing roadmap" in err and str(path) in err and "rebuild" in err
    assert len(err.splitlines()) == 1
    _, reference, _ = run(["costs", S2, "--json"], capsys)
    assert json.loads(out) == json.loads(reference)
    Roadmap.load(path).check_matches(load_scenario(S2).problem)  # now the s=2 roadmap


def test_roadmap_without_the_targets_is_rebuilt(capsys, tmp_path):
    scenario = load_scenario(S4)
    grid = scenario.problem.grid
    one = grid.nearest_node(scenario.require_fleet().targets[:1])
    path = tmp_path / "one-root.npz"
    Roadmap.build(scenario.problem, one).save(path)
    code, _, err = run(["costs", S4, "--json", "--roadmap", path], capsys)
    assert code == 0 and "not reusing roadmap" in err
    assert len(Roadmap.load(path).roots) == 4


def test_unreadable_roadmap_is_rebuilt(capsys, tmp_path):
    # a windgraph roadmap cut short (an interrupted copy): recognised, rebuilt over
    path = tmp_path / "cut.npz"
    assert run(["costs", S4, "--json", "--roadmap", path], capsys)[0] == 0
    path.write_bytes(path.read_bytes()[:4000])
    code, out, err = run(["costs", S4, "--json", "--roadmap", path], capsys)
    assert code == 0 and "not reusing roadmap" in err
    assert json.loads(out)["nodes"] == 2601
    Roadmap.load(path).check_matches(load_scenario(S4).problem)


def test_a_file_that_is_not_a_roadmap_is_never_overwritten(capsys, tmp_path):
    path = tmp_path / "garbage.npz"
    path.write_bytes(b"not a roadmap")
    assert_one_line_error(*run(["costs", S4, "--json", "--roadmap", path], capsys),
                          "not a windgraph roadmap")
    assert path.read_bytes() == b"not a roadmap"


# --- bad input ----------------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "fragment"), [
    (["costs", S4, "--bogus"], "--bogus"),
    (["frobnicate", S4], "frobnicate"),
    ([], "command"),
    (["plan", S4, "--assignment", "greedy"], "greedy"),
    (["costs", S4, "--method", "bellman-ford"], "bellman-ford"),
    (["simulate", S4, "--dt", "-1"], "-1"),
    (["simulate", S4, "--dt", "abc"], "abc"),
    (["simulate", S4, "--mode", "direct"], "direct"),
    (["simulate", S4, "--trajectories", ""], "trajectories file: the path is empty"),
])
def test_bad_options(capsys, argv, fragment):
    assert_one_line_error(*run(argv, capsys), fragment)


@pytest.mark.parametrize("command", ["costs", "plan", "simulate"])
def test_missing_file(capsys, tmp_path, command):
    missing = tmp_path / "missing.toml"
    assert_one_line_error(*run([command, missing], capsys), "missing.toml")


@pytest.mark.parametrize(("old", "new", "key"), [
    ('kind = "rotation"', 'kind = "rotation"\nspeed = 3.0', "wind.speed"),
    ("radius = ", "radius = -1.0  # ", "grid.radius"),
    ('kind = "time"', 'kind = "distance"', "cost.kind"),
    ("[fleet]", "[fleet]\nleader = 1", "fleet.leader"),
    ('assignment = "permutations"', 'assignment = "greedy"', "fleet.assignment"),
    ("[[barrier]]", "[[barrier]\n", ""),  # not TOML
    # every flight "arrived" at once, at cost 0 (s = 4); a step past the time limit
    ("[simulation]", "[simulation]\narrival_tolerance = 1000.0", "simulation.arrival_tolerance"),
    ("dt = 0.001", "dt = 2.0\nmax_time = 0.5", "simulation.dt"),
])
@pytest.mark.parametrize("command", ["costs", "plan", "simulate"])
def test_bad_scenario(capsys, tmp_path, command, old, new, key):
    text = S4.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    assert_one_line_error(*run([command, path], capsys), key)


# --- trajectory files: whole or absent ------------------------------------------------
def test_unknown_trajectories_extension(capsys, tmp_path):
    target = tmp_path / "paths.txt"
    code, out, err = run(["simulate", S4, "--dt", "0.01", "--trajectories", target], capsys)
    assert_one_line_error(code, out, err, ".txt", ".csv", ".npz")
    assert list(tmp_path.iterdir()) == []


def test_failing_npz_write_leaves_no_file(capsys, tmp_path, monkeypatch):
    def full_disk(f, **arrays):
        f.write(b"PK\x03\x04 a partial archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(windgraph.io.export.np, "savez_compressed", full_disk)
    target = tmp_path / "paths.npz"
    code, out, err = run(["simulate", S4, "--dt", "0.01", "--trajectories", target], capsys)
    assert_one_line_error(code, out, err, "No space left on device")
    assert list(tmp_path.iterdir()) == []  # neither the file nor a temporary one


class _FailingRename:
    """``os`` for the atomic writer, whose final rename fails."""

    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def replace(src, dst):
        raise OSError(18, "Invalid cross-device link")


def test_failing_csv_write_keeps_the_old_file(capsys, tmp_path, monkeypatch):
    target = tmp_path / "paths.csv"
    target.write_text("uav,t,x1,x2,u1,u2\nold contents\n")  # an earlier windgraph output
    writer_globals = windgraph.io.export.atomic_write.__globals__
    monkeypatch.setitem(writer_globals, "os", _FailingRename())
    code, out, err = run(["simulate", S4, "--dt", "0.01", "--trajectories", target], capsys)
    assert_one_line_error(code, out, err, "cross-device")
    assert target.read_text() == "uav,t,x1,x2,u1,u2\nold contents\n"  # the old file, whole
    assert list(tmp_path.iterdir()) == [target]  # and no temporary file


# --- the console script -------------------------------------------------------------------
def script(*args, cwd=None):
    exe = str(SCRIPT) if SCRIPT.exists() else shutil.which("windgraph")
    assert exe, "the windgraph console script is not installed"
    return subprocess.run([exe, *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


def test_console_script_costs(capsys):
    proc = script("costs", S4, "--json")
    assert proc.returncode == 0, proc.stderr
    _, out, _ = run(["costs", S4, "--json"], capsys)
    assert json.loads(proc.stdout) == json.loads(out)


def test_console_script_bad_input(tmp_path):
    proc = script("plan", tmp_path / "missing.toml")
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "missing.toml")
    proc = script("simulate", S4, "--no-such-option")
    assert_one_line_error(proc.returncode, proc.stdout, proc.stderr, "--no-such-option")


# --- windgraph roadmap ----------------------------------------------------------------
def test_roadmap_command_saves_what_plan_then_reuses(capsys, monkeypatch, tmp_path):
    out = tmp_path / "fleet.npz"
    code, stdout, _ = run(["roadmap", str(S4), "--out", str(out), "--quiet"], capsys)
    assert code == 0 and out.exists() and "4 target fields over 2601 nodes" in stdout
    direct = json.loads(run(["plan", str(S4), "--json"], capsys)[1])
    monkeypatch.setattr(Roadmap, "build", no_build)  # the saved roadmap must serve
    reused = json.loads(run(["plan", str(S4), "--json", "--roadmap", str(out)], capsys)[1])
    assert reused == direct


def test_roadmap_command_many_targets_into_a_store(capsys, tmp_path):
    rng = np.random.default_rng(11)
    positions = rng.uniform(-99.0, 99.0, size=(30, 2))
    problem = load_scenario(S4).problem
    positions = positions[~problem.blocked(positions)]
    np.savetxt(tmp_path / "targets.csv", positions, delimiter=",")
    store = tmp_path / "store"
    code, _, err = run(["roadmap", str(S4), "--targets", str(tmp_path / "targets.csv"),
                        "--out", str(store), "--format", "dir", "--dtype", "float32"], capsys)
    assert code == 0
    assert "target fields:" in err  # the progress display
    nodes = np.unique(problem.grid.nearest_node(positions))
    saved = Roadmap.load(store, mmap=True)
    assert isinstance(saved.cost_to_go, np.memmap)  # read lazily
    reference = Roadmap.build(problem, nodes)
    np.testing.assert_array_equal(saved.roots, reference.roots)
    # float32 storage: relative rounding of 2**-24 on each stored cost
    np.testing.assert_allclose(saved.cost_to_go, reference.cost_to_go, rtol=2**-23)


def test_roadmap_command_all_pairs_is_floyd_warshall(capsys, tmp_path, coarse):
    out = tmp_path / "all.npz"
    assert run(["roadmap", str(coarse), "--targets", "all", "--out", str(out), "--quiet"],
               capsys)[0] == 0
    problem = load_scenario(coarse).problem
    fw = Roadmap.build(problem, None, method="floyd-warshall")
    np.testing.assert_allclose(Roadmap.load(out).D, fw.D, rtol=METHOD_RTOL)


@pytest.mark.parametrize(
    ("targets", "fragment"),
    [("targets.txt", "expected 'fleet', 'all', or a .csv or .npy"),
     ("bad.csv", "expected finite positions of shape (K, 2)"),
     # empty: the same one line for both (numpy's warning on the CSV not shown; the .npy
     # wrote a roadmap of no target fields)
     ("empty.csv", "empty.csv': holds no positions"),
     ("empty.npy", "empty.npy': holds no positions"),
     # 1e-6 beyond the bound: named with every digit (%g printed it as on the bound)
     ("outside.csv", "outside.csv': row 1 (100.000001, 0.0) is outside the domain"),
     # strictly inside the wedge, as fleet targets are refused
     ("blocked.csv", "blocked.csv': row 0 (0.0, 80.0) is inside a barrier (barrier 0)")],
)
def test_roadmap_command_bad_targets(capsys, recwarn, tmp_path, targets, fragment):
    (tmp_path / "bad.csv").write_text("1,2,3\n4,5,6\n")
    (tmp_path / "empty.csv").write_text("")
    np.save(tmp_path / "empty.npy", np.zeros((0, 2)))
    (tmp_path / "outside.csv").write_text("0,0\n100.000001,0\n")
    (tmp_path / "blocked.csv").write_text("0,80\n")
    code, out, err = run(["roadmap", str(S4), "--targets", str(tmp_path / targets),
                          "--out", str(tmp_path / "x.npz")], capsys)
    assert_one_line_error(code, out, err, fragment)
    assert "--targets" in err
    assert not [w for w in recwarn if issubclass(w.category, UserWarning)]  # on stderr
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("method", [
    "floyd-warshall", pytest.param("implicit", marks=pytest.mark.needs_numba)])
def test_every_method_gives_the_same_costs(capsys, coarse, method):
    reference = json.loads(run(["costs", str(coarse), "--json"], capsys)[1])
    code, out, _ = run(["costs", str(coarse), "--json", "--method", method], capsys)
    assert code == 0
    record = json.loads(out)
    np.testing.assert_allclose(record["costs"], reference["costs"], rtol=METHOD_RTOL)
    # the implicit graph computes its edges on the fly and stores none
    assert record["edges"] == (None if method == "implicit" else reference["edges"])
    code, table, _ = run(["costs", str(coarse), "--method", method], capsys)
    assert code == 0 and "441 nodes" in table

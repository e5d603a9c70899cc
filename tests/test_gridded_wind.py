"""Gridded wind: bilinear interpolation, file reading (NetCDF, npz), errors, the compiled
kernels (implicit graph, compiled flight) and the consistency with the analytic wind."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import EXAMPLES
from test_simulation import compare_engines

from windgraph import (
    BoxControl,
    CallableWind,
    Circle,
    DiskControl,
    FuelCost,
    Grid,
    Problem,
    Roadmap,
    RotationWind,
    ScenarioError,
    TimeCost,
    WindgraphError,
    load_scenario,
    simulate,
)
from windgraph._compiled.pack import WindCode
from windgraph.cli import main
from windgraph.model.gridded import GridWind

xr = pytest.importorskip("xarray")  # the 'geo' extra

#: Bilinear interpolation of a linear field: exact but for rounding.
LINEAR_ATOL = 1e-12
#: Compiled bilinear against scipy's: the same form in another order of operations.
KERNEL_RTOL = 1e-12
#: The issue's bound: a grid of the rotation wind gives the analytic costs within 0.1 %.
GRID_COST_RTOL = 1e-3
#: Implicit against explicit graph in a grid wind: wind values differ in the last ulps.
IMPLICIT_RTOL = 1e-11


def rotation_dataset(spacing: float = 0.5, extent: float = 100.0, omega: float = 0.08,
                     **attrs) -> xr.Dataset:
    """The paper's rotation wind w = omega (x2, -x1) sampled on a metric grid (y, x)."""
    x = np.arange(-extent, extent + spacing / 2, spacing)
    X, Y = np.meshgrid(x, x)  # (y, x), as NetCDF files are laid out
    return xr.Dataset({"u": (("y", "x"), omega * Y, dict(attrs)),
                       "v": (("y", "x"), -omega * X, dict(attrs))},
                      coords={"x": ("x", x, {"units": "m"}), "y": ("y", x, {"units": "m"})})


def grid_scenario_file(tmp_path: Path, example: str, wind_table: str, name="scenario.toml"
                       ) -> Path:
    """``examples/<example>.toml`` with its [wind] table replaced, written to tmp_path."""
    text = (EXAMPLES / f"{example}.toml").read_text()
    head, rest = text.split("[wind]", 1)
    tail = rest[rest.index("[control]"):]
    path = tmp_path / name
    path.write_text(f"{head}[wind]\n{wind_table}\n\n{tail}")
    return path


def costs_json(path, capsys) -> dict:
    assert main(["costs", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


# --- interpolation ----------------------------------------------------------------------
def bilinear_by_hand(x1, x2, u, p):
    """The textbook bilinear form in the cell of p (p inside the grid)."""
    i = min(np.searchsorted(x1, p[0], side="right") - 1, len(x1) - 2)
    j = min(np.searchsorted(x2, p[1], side="right") - 1, len(x2) - 2)
    s = (p[0] - x1[i]) / (x1[i + 1] - x1[i])
    t = (p[1] - x2[j]) / (x2[j + 1] - x2[j])
    return ((1 - s) * (1 - t) * u[i, j] + (1 - s) * t * u[i, j + 1]
            + s * (1 - t) * u[i + 1, j] + s * t * u[i + 1, j + 1])


def random_grid_wind(rng, uniform: bool = False) -> GridWind:
    if uniform:  # evenly spaced axes: the kernels' direct cell lookup
        x1 = np.linspace(-3.0, rng.uniform(0.0, 9.0), int(rng.integers(2, 30)))
        x2 = np.linspace(-2.0, rng.uniform(0.0, 9.0), int(rng.integers(2, 30)))
    else:
        x1 = np.cumsum(rng.uniform(0.2, 2.0, int(rng.integers(2, 9)))) - 3.0
        x2 = np.cumsum(rng.uniform(0.2, 2.0, int(rng.integers(2, 9)))) - 2.0
    return GridWind.create(x1, x2, rng.normal(size=(len(x1), len(x2))),
                           rng.normal(size=(len(x1), len(x2))))


@pytest.mark.parametrize("uniform", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_bilinear_against_the_textbook_form(seed, uniform):
    rng = np.random.default_rng(seed)
    w = random_grid_wind(rng, uniform)
    assert not uniform or w._uniform == (True, True)
    pts = np.stack([rng.uniform(w.x1[0], w.x1[-1], 50), rng.uniform(w.x2[0], w.x2[-1], 50)], 1)
    for evaluate in (w, w.interpolate_scipy):
        got = evaluate(pts)
        for p, g in zip(pts, got, strict=True):
            np.testing.assert_allclose(g, [bilinear_by_hand(w.x1, w.x2, w.u, p),
                                           bilinear_by_hand(w.x1, w.x2, w.v, p)], atol=1e-12)
        # nodes are reproduced; outside, the value at the nearest edge point
        k1, k2 = len(w.x1) - 1, 0
        np.testing.assert_allclose(evaluate(np.array([w.x1[k1], w.x2[k2]])),
                                   [w.u[k1, k2], w.v[k1, k2]], rtol=1e-14, atol=1e-15)
        far = np.array([w.x1[-1] + 5.0, w.x2[0] - 5.0])
        np.testing.assert_array_equal(evaluate(far), [w.u[-1, 0], w.v[-1, 0]])


def test_linear_field_is_reproduced_exactly():
    ds = rotation_dataset(spacing=2.5, extent=10.0)
    w = GridWind.create(ds.x.values, ds.y.values, ds.u.values.T, ds.v.values.T)
    pts = np.random.default_rng(1).uniform(-10, 10, (200, 2))
    np.testing.assert_allclose(w(pts), RotationWind(0.08)(pts), atol=LINEAR_ATOL)
    assert w(pts.reshape(10, 20, 2)).shape == (10, 20, 2)


@pytest.mark.parametrize("uniform", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_compiled_bilinear_matches_scipy(seed, uniform):
    pytest.importorskip("numba")  # the 'fast' extra
    from windgraph._compiled import load

    k = load()
    rng = np.random.default_rng(seed)
    w = random_grid_wind(rng, uniform)
    pts = np.stack([rng.uniform(w.x1[0] - 1, w.x1[-1] + 1, 300),
                    rng.uniform(w.x2[0] - 1, w.x2[-1] + 1, 300)], 1)
    pts[:3] = [[w.x1[0], w.x2[0]], [w.x1[-1], w.x2[-1]], [w.x1[1], w.x2[-1]]]  # on nodes
    out = np.empty_like(pts)
    packed = w.kernel_params()
    assert packed.code == WindCode.GRID
    k.wind_many(packed.code, packed.params, pts, out)
    np.testing.assert_allclose(out, w.interpolate_scipy(pts), rtol=KERNEL_RTOL, atol=1e-14)
    np.testing.assert_array_equal(w(pts), out)  # with numba, the call is the kernel


def test_grid_wind_validation():
    with pytest.raises(WindgraphError, match="strictly increasing"):
        GridWind.create([0.0, 2.0, 1.0], [0.0, 1.0], np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(WindgraphError, match=r"u must have shape \(2, 2\)"):
        GridWind.create([0.0, 1.0], [0.0, 1.0], np.zeros((3, 2)), np.zeros((2, 2)))
    w = GridWind.create([0.0, 1.0, 2.0], [0.0, 1.0], [[0, 0], [np.nan, 0], [0, 0]],
                        np.zeros((3, 2)))
    assert w.covers([[0.0, 2.0], [0.0, 1.0]]) and not w.covers([[-0.1, 2.0], [0.0, 1.0]])
    np.testing.assert_array_equal(w.nan_inside([[0.0, 2.0], [0.0, 1.0]]), [1.0, 0.0])
    np.testing.assert_array_equal(w.nan_inside([[0.0, 0.5], [0.0, 1.0]]), [1.0, 0.0])
    w = GridWind.create([0.0, 1.0, 2.0, 3.0], [0.0, 1.0], [[0, 0], [np.nan, 0], [0, 0], [0, 0]],
                        np.zeros((4, 2)))
    assert w.nan_inside([[2.5, 3.0], [0.0, 1.0]]) is None  # the NaN node is not used there
    assert not np.isnan(w([[2.5, 0.5]])).any() and np.isnan(w([[1.5, 0.5]])).any()


# --- the compiled engines with a gridded wind ---------------------------------------------
def swirl_grid_wind() -> GridWind:
    """A non-linear field, so that interpolation matters: bilinear between its nodes."""
    x = np.linspace(-10.5, 10.5, 29)
    X1, X2 = np.meshgrid(x, x, indexing="ij")
    u = 0.8 * np.sin(X2 / 3.0) + 0.3
    v = 0.6 * np.cos(X1 / 4.0) * X2 / 8.0
    return GridWind.create(x, x, u, v)


GRID = Grid.from_bounds([[-10.0, 10.0], [-10.0, 10.0]], (21, 21))


@pytest.mark.parametrize("control,cost", [(BoxControl((3.0, 2.5)), TimeCost()),
                                          (DiskControl(2.5), FuelCost())])
def test_implicit_graph_with_grid_wind_matches_explicit(control, cost):
    pytest.importorskip("numba")  # the 'fast' extra
    problem = Problem(GRID, 2.3, swirl_grid_wind(), control, cost, (Circle((0.5, 0.5), 3.0),))
    targets = GRID.nearest_node([[7.0, 8.0], [-8.0, 6.0]])
    explicit = Roadmap.build(problem, targets)
    implicit = Roadmap.build(problem, targets, method="implicit")
    # both read the wind's table on the half-spacing lattice: the same weights, bit for bit
    np.testing.assert_array_equal(implicit.cost_to_go, explicit.cost_to_go)
    from windgraph.fields.implicit import ImplicitGraph

    assert ImplicitGraph(problem).wind_kind == WindCode.LATTICE
    # and both equal evaluating the wind at every midpoint, to rounding
    per_point = Roadmap.build(Problem(GRID, 2.3, CallableWind(problem.wind), control, cost,
                                      problem.barriers), targets)
    np.testing.assert_allclose(implicit.cost_to_go, per_point.cost_to_go, rtol=IMPLICIT_RTOL)


def test_compiled_flight_with_grid_wind_matches_numpy():
    pytest.importorskip("numba")  # the 'fast' extra
    problem = Problem(GRID, 2.3, swirl_grid_wind(), BoxControl((3.0, 3.0)), TimeCost(),
                      (Circle((0.5, 0.5), 3.0),))
    starts = np.array([[-9.0, -8.0], [-8.0, 9.0], [9.0, -9.0]])
    targets = np.array([[7.0, 8.0], [8.5, -6.2], [-8.0, 6.0]])
    roadmap = Roadmap.build(problem, GRID.nearest_node(targets))
    runs = [simulate(problem, roadmap, starts, targets, dt=1e-2, engine=e)
            for e in ("numpy", "numba")]
    compare_engines(*runs)
    assert all(f.arrived for f in runs[0].flights)


# --- files ----------------------------------------------------------------------------------
@pytest.mark.parametrize("example", ["time_s2", "time_s1"])
def test_rotation_wind_on_a_netcdf_grid_gives_the_analytic_costs(example, tmp_path, capsys):
    rotation_dataset(spacing=0.5, units="m s-1").to_netcdf(tmp_path / "rotation.nc")
    path = grid_scenario_file(tmp_path, example, 'kind = "grid"\nfile = "rotation.nc"')
    gridded = costs_json(path, capsys)
    analytic = costs_json(EXAMPLES / f"{example}.toml", capsys)
    assert gridded["edges"] == analytic["edges"]
    assert gridded["start_nodes"] == analytic["start_nodes"]
    np.testing.assert_allclose(gridded["costs"], analytic["costs"], rtol=GRID_COST_RTOL)


def test_npz_file_time_selection_units_and_variable_names(tmp_path, capsys):
    # an npz in knots, and a NetCDF with three times in km/h, variables u10/v10
    ds = rotation_dataset(spacing=2.0)
    kt = 1852.0 / 3600.0
    np.savez(tmp_path / "w.npz", x=ds.x.values, y=ds.y.values, u=ds.u.values / kt,
             v=ds.v.values / kt, units=np.array("knots"))
    times = np.array(["2026-12-15T11:00", "2026-12-15T12:00", "2026-12-15T13:00"],
                     dtype="datetime64[ns]")
    kmh = 1000.0 / 3600.0
    scale = np.array([3.0, 1.0, 2.0])[:, None, None]  # only 12:00 is the paper's wind
    timed = xr.Dataset(
        {"u10": (("time", "y", "x"), scale * ds.u.values[None] / kmh, {"units": "km/h"}),
         "v10": (("time", "y", "x"), scale * ds.v.values[None] / kmh, {"units": "km/h"})},
        coords={"time": times, "x": ds.x, "y": ds.y})
    timed.to_netcdf(tmp_path / "timed.nc")
    analytic = costs_json(EXAMPLES / "time_s4.toml", capsys)["costs"]
    for table in ('kind = "grid"\nfile = "w.npz"',
                  'kind = "grid"\nfile = "timed.nc"\nu = "u10"\nv = "v10"\n'
                  'time = "2026-12-15T12:10"'):
        path = grid_scenario_file(tmp_path, "time_s4", table)
        np.testing.assert_allclose(costs_json(path, capsys)["costs"], analytic, rtol=1e-9)
    sc = load_scenario(path)
    assert sc.problem.wind.to_dict()["time"] == "2026-12-15T12:00:00"
    # a UTC offset is converted to UTC: 17:20 at +05:00 is 12:20 UTC, nearest 12:00
    text = path.read_text()
    path.write_text(text.replace("2026-12-15T12:10", "2026-12-15T17:20+05:00"))
    assert load_scenario(path).problem.wind.to_dict()["time"] == "2026-12-15T12:00:00"
    # up to one time step (1 h) beyond the file's times: its first or last time
    for asked, used in (("2026-12-15T10:00", "11:00"), ("2026-12-15T13:59Z", "13:00")):
        path.write_text(text.replace("2026-12-15T12:10", asked))
        assert load_scenario(path).problem.wind.to_dict()["time"] == f"2026-12-15T{used}:00"
    for asked in ("2026-12-15T09:59", "2026-12-15T14:01", "2031-07-01T00:00"):
        path.write_text(text.replace("2026-12-15T12:10", asked))
        with pytest.raises(ScenarioError) as exc:
            load_scenario(path)
        assert str(exc.value) == (f"wind.time: {asked!r} is outside the times of 'u10' "
                                  "(2026-12-15T11:00:00 to 2026-12-15T13:00:00) by more than "
                                  "its time step (3600 s)")
    # times running backwards: the same choices (every time was refused)
    timed.isel(time=[2, 1, 0]).to_netcdf(tmp_path / "timed.nc")
    for asked, used in (("2026-12-15T12:10", "12:00"), ("2026-12-15T13:59Z", "13:00")):
        path.write_text(text.replace("2026-12-15T12:10", asked))
        assert load_scenario(path).problem.wind.to_dict()["time"] == f"2026-12-15T{used}:00"
    # a file of one time stands for the hour either side of it
    timed.isel(time=[1]).to_netcdf(tmp_path / "timed.nc")
    for asked in ("2026-12-15T11:00", "2026-12-15T12:59:59"):
        path.write_text(text.replace("2026-12-15T12:10", asked))
        assert load_scenario(path).problem.wind.to_dict()["time"] == "2026-12-15T12:00:00"
    path.write_text(text.replace("2026-12-15T12:10", "2026-12-15T13:00:01"))
    with pytest.raises(ScenarioError, match=r"^wind.time: '2026-12-15T13:00:01' is outside the "
                                            r"times of 'u10' \(2026-12-15T12:00:00\) by more "
                                            r"than the window of a file of one time \(3600 s\)$"):
        load_scenario(path)
    # no time ("", NaT) is a parse error, not the file's first time
    for asked in ("", "NaT", "now"):
        path.write_text(text.replace('"2026-12-15T12:10"', f'"{asked}"'))
        with pytest.raises(ScenarioError, match=r"^wind.time: cannot read"):
            load_scenario(path)
    # an axis with a missing or a repeated time is refused, naming it
    bad = timed.copy()
    bad["time"] = np.array(["2026-12-15T11:00", "NaT", "2026-12-15T13:00"],
                           dtype="datetime64[ns]")
    bad.to_netcdf(tmp_path / "timed.nc")
    path.write_text(text.replace("2026-12-15T12:10", "2026-12-15T11:05"))
    with pytest.raises(ScenarioError, match=r"has a missing time \(NaT\) at index 1$"):
        load_scenario(path)
    bad["time"] = np.array(["2026-12-15T12:00", "2026-12-15T12:00", "2026-12-15T13:00"],
                           dtype="datetime64[ns]")
    bad.to_netcdf(tmp_path / "timed.nc")
    with pytest.raises(ScenarioError, match=r"repeats 2026-12-15T12:00:00$"):
        load_scenario(path)
    # a file time with a fraction of a second is shown with it
    one = timed.isel(time=[1])
    one["time"] = one.time + np.timedelta64(500, "ms")
    one.to_netcdf(tmp_path / "timed.nc")
    path.write_text(text.replace("2026-12-15T12:10", "2026-12-15T14:00"))
    with pytest.raises(ScenarioError, match=r"\(2026-12-15T12:00:00\.500\)"):
        load_scenario(path)


def test_decreasing_coordinates_are_reversed(tmp_path):
    ds = rotation_dataset(spacing=5.0).isel(y=slice(None, None, -1))
    ds.to_netcdf(tmp_path / "flipped.nc")
    path = grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "flipped.nc"')
    w = load_scenario(path).problem.wind
    pts = np.random.default_rng(3).uniform(-100, 100, (50, 2))
    np.testing.assert_allclose(w(pts), RotationWind(0.08)(pts), atol=1e-12)


def write_bad(tmp_path, mutate) -> Path:
    ds = rotation_dataset(spacing=5.0)
    ds = mutate(ds)
    ds.to_netcdf(tmp_path / "bad.nc")
    return grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "bad.nc"')


def with_nan(ds):
    u = ds.u.values.copy()
    u[20, 20] = np.nan
    return ds.assign(u=(("y", "x"), u))


def with_inf(ds):
    v = ds.v.values.copy()
    v[20, 20] = np.inf
    return ds.assign(v=(("y", "x"), v))


@pytest.mark.parametrize("mutate,fragment", [
    (with_nan, "wind.file: the wind is not finite (NaN or inf) at the node [0.0, 0.0], "
               "which the wind inside the domain is interpolated from"),
    (with_inf, "wind.file: the wind is not finite (NaN or inf) at the node [0.0, 0.0]"),
    (lambda ds: ds.isel(x=slice(0, 1)), "wind.u: coordinate 'x' of 'u' has 1 value(s); a "
                                        "wind grid needs at least 2 along each axis"),
    (lambda ds: ds.isel(x=slice(2, None)), "does not cover the domain"),
    (lambda ds: ds.rename(u="eastward"), "wind.u: no variable 'u' in the wind file "
                                         "(variables: eastward, v)"),
    (lambda ds: ds.assign_coords(x=np.r_[ds.x.values[:5][::-1], ds.x.values[5:]]),
     "wind.u: coordinate 'x' of 'u' is not strictly monotonic"),
    (lambda ds: ds.assign(u=ds.u.assign_attrs(units="furlongs per fortnight")),
     "wind.u: variable 'u' has units 'furlongs per fortnight'"),
    (lambda ds: ds.assign(u=ds.u.expand_dims(time=2)), "wind.time: variable 'u' has 2 times"),
    (lambda ds: ds.rename(x="east", y="north"), "expected x and y (metres) or longitude"),
])
def test_bad_wind_files_are_refused_naming_the_key(tmp_path, mutate, fragment):
    path = write_bad(tmp_path, mutate)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(path)
    assert fragment in str(exc.value)


def test_missing_file_is_found_relative_to_the_scenario(tmp_path, monkeypatch):
    sub = tmp_path / "sub"
    sub.mkdir()
    rotation_dataset(spacing=5.0).to_netcdf(sub / "w.nc")
    path = grid_scenario_file(sub, "time_s4", 'kind = "grid"\nfile = "w.nc"')
    monkeypatch.chdir(tmp_path)  # the data file is not in the working directory
    assert isinstance(load_scenario(path).problem.wind, GridWind)
    (sub / "w.nc").unlink()
    with pytest.raises(ScenarioError, match=r"wind.file: cannot read wind data file .*w.nc.*"
                                            "no such file"):
        load_scenario(path)


def test_fingerprint_follows_the_data(tmp_path):
    rotation_dataset(spacing=5.0).to_netcdf(tmp_path / "a.nc")
    rotation_dataset(spacing=5.0, omega=0.09).to_netcdf(tmp_path / "b.nc")
    fa = load_scenario(grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "a.nc"',
                                          "a.toml")).problem.fingerprint
    fb = load_scenario(grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "b.nc"',
                                          "b.toml")).problem.fingerprint
    assert fa and fb and fa != fb


def test_graph_reads_a_grid_wind_from_its_midpoint_lattice():
    """The graph builder takes a grid wind at the edges' midpoints from the wind's table
    on the half-spacing lattice; the weights equal evaluating each midpoint."""
    from windgraph import build_graph

    wind = swirl_grid_wind()
    grid = Grid.from_bounds([[-10.0, 10.0], [-9.0, 9.5]], (17, 23))  # anisotropic
    lattice = wind.on_lattice(grid.lower, 0.5 * grid.spacing, (33, 45))
    np.testing.assert_array_equal(lattice[2 * 3 + 1, 2 * 5], wind(
        grid.lower + np.array([3.5, 5.0]) * grid.spacing))
    for cost in (TimeCost(), FuelCost()):
        tabled = Problem(grid, 2.6, wind, DiskControl(2.5), cost, (Circle((0.5, 0.5), 3.0),))
        per_point = Problem(grid, 2.6, CallableWind(wind), DiskControl(2.5), cost,
                            (Circle((0.5, 0.5), 3.0),))
        assert per_point.wind.on_lattice(grid.lower, grid.spacing, (2, 2)) is None
        a, b = build_graph(tabled).matrix, build_graph(per_point).matrix
        np.testing.assert_array_equal(a.indptr, b.indptr)
        np.testing.assert_array_equal(a.indices, b.indices)
        np.testing.assert_allclose(a.data, b.data, rtol=1e-12, atol=1e-15)


def test_a_npz_component_that_is_not_2d_is_named(tmp_path):
    """A .npz wind whose components have a time axis (3-D) is refused naming those arrays,
    not as a file without variables."""
    ds = rotation_dataset(spacing=5.0)
    np.savez(tmp_path / "w.npz", x=ds.x.values, y=ds.y.values, u=ds.u.values[None],
             v=ds.v.values[None])
    path = grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "w.npz"')
    shape = (1, *ds.u.shape)
    with pytest.raises(ScenarioError, match=re.escape(
            f"wind.u: no variable 'u' in the wind file (variables: none); a .npz file's "
            f"components are 2-D arrays (len(y), len(x)), and it has u {shape}, v {shape}")):
        load_scenario(path)


# --- hostile files (probe C) --------------------------------------------------------------
MISSION = EXAMPLES / "mission" / "mission.toml"


def mission_with_wind(tmp_path: Path, ds, name: str = "w.nc", wind_extra: str = "") -> Path:
    """examples/mission/mission.toml (geographic, zones.geojson) with its wind file
    replaced by ``ds`` (written to ``name``; a Dataset, or a callable writing the file)."""
    if callable(ds):
        ds(tmp_path / name)
    else:
        ds.to_netcdf(tmp_path / name)
    (tmp_path / "zones.geojson").write_text(
        (EXAMPLES / "mission" / "zones.geojson").read_text())
    text = MISSION.read_text()
    head, rest = text.split("[wind]", 1)
    tail = rest[rest.index("[control]"):]
    path = tmp_path / "mission.toml"
    path.write_text(f'{head}[wind]\nkind = "grid"\nfile = "{name}"\n{wind_extra}\n{tail}')
    return path


def lonlat_dataset(u=1.0, v=0.0, n=61, **attrs) -> xr.Dataset:
    """A uniform wind on a 0.01 degree longitude/latitude grid around the mission area."""
    lon = np.round(9.20 + 0.01 * np.arange(n), 6)
    lat = np.round(47.40 + 0.01 * np.arange(n), 6)
    shape = (n, n)
    return xr.Dataset({"u": (("latitude", "longitude"), np.full(shape, u), dict(attrs)),
                       "v": (("latitude", "longitude"), np.full(shape, v), dict(attrs))},
                      coords={"latitude": lat, "longitude": lon})


def test_a_dimension_without_coordinate_values_is_refused(tmp_path):
    """A file whose latitude/longitude dimensions have no coordinate variables used to be
    read with node numbers 0, 1, 2... as degrees (a wind from another place, exit 0)."""
    ds = lonlat_dataset().drop_vars(["latitude", "longitude"])
    path = mission_with_wind(tmp_path, ds)
    with pytest.raises(ScenarioError, match=re.escape(
            "wind.u: dimension 'longitude' of 'u' has no coordinate variable")):
        load_scenario(path)


def test_non_numeric_components_and_coordinates_are_refused(tmp_path):
    """A component of strings raised a bare ValueError (a traceback from the CLI); a
    coordinate of dates was read as nanoseconds."""
    ds = rotation_dataset(spacing=5.0)
    bad = ds.assign(u=(("y", "x"), np.full(ds.u.shape, "calm")))
    bad.to_netcdf(tmp_path / "s.nc")
    path = grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "s.nc"')
    with pytest.raises(ScenarioError, match=r"wind\.u: variable 'u' is not numeric"):
        load_scenario(path)
    dates = ds.assign_coords(x=np.datetime64("2026-01-01", "ns")
                             + ds.x.values.astype("timedelta64[s]"))
    dates.to_netcdf(tmp_path / "d.nc")
    path = grid_scenario_file(tmp_path, "time_s4", 'kind = "grid"\nfile = "d.nc"')
    with pytest.raises(ScenarioError, match=r"wind\.u: coordinate 'x' of 'u' is not numeric"):
        load_scenario(path)


def test_netcdf_default_fill_is_a_missing_value(tmp_path):
    """Values never written hold netCDF's default fill (9.97e36 for floats); without a
    _FillValue attribute xarray leaves them as numbers, and the wind was 9.9e36 m/s over
    the domain (costs all 'unreach.', exit 0). They are missing: the file is refused."""
    netCDF4 = pytest.importorskip("netCDF4")

    def write(path, rows_written):
        ds = lonlat_dataset(u=4.0, v=-1.0)
        with netCDF4.Dataset(path, "w") as nc:
            for d in ("latitude", "longitude"):
                nc.createDimension(d, ds.sizes[d])
                nc.createVariable(d, "f8", (d,))[:] = ds[d].values
            for name in ("u", "v"):
                var = nc.createVariable(name, "f4", ("latitude", "longitude"))
                var.units = "m s-1"
                var[:rows_written, :] = ds[name].values[:rows_written]

    path = mission_with_wind(tmp_path, lambda p: write(p, 61))
    wind = load_scenario(path).problem.wind
    assert np.all(np.abs(wind.u) < 10) and np.all(np.abs(wind.v) < 10)
    path = mission_with_wind(tmp_path, lambda p: write(p, 20))  # latitude 47.40 to 47.59
    with pytest.raises(ScenarioError, match=r"wind\.file: the wind interpolated at .* is not "
                                            "finite"):
        load_scenario(path)


@pytest.mark.parametrize("packed", [False, True])
def test_values_outside_the_valid_range_are_missing(tmp_path, packed):
    """CF's valid_min / valid_max / valid_range mark the values outside them missing;
    xarray ignores them, and a -9999 sentinel was read as a 9999 m/s wind (plan exit 0)."""
    ds = lonlat_dataset(u=4.0, v=-1.0)
    u = ds.u.values.copy()
    u[25, 27] = -9999.0  # (47.65 N, 9.47 E), the domain's centre
    ds = ds.assign(u=(("latitude", "longitude"), u, {"units": "m s-1"}))
    if packed:  # int16, 0.01 m/s; valid_range in packed units
        u[25, 27] = -300.0  # packs to -30000, outside the valid range
        ds = ds.assign(u=(("latitude", "longitude"), u, {
            "units": "m s-1", "valid_range": np.array([-20000, 20000], dtype="i2")}))
        ds.u.encoding.update(dtype="i2", scale_factor=0.01, _FillValue=np.int16(-32767))
    else:
        ds.u.attrs.update(valid_min=-200.0, valid_max=200.0)
    path = mission_with_wind(tmp_path, ds)
    with pytest.raises(ScenarioError, match=r"wind\.file: the wind interpolated at .* is not "
                                            "finite"):
        load_scenario(path)
    u[25, 27] = 150.0  # within the range: kept
    ds = ds.assign(u=(("latitude", "longitude"), u, ds.u.attrs))
    if packed:
        ds.u.encoding.update(dtype="i2", scale_factor=0.01, _FillValue=np.int16(-32767))
    path = mission_with_wind(tmp_path, ds)
    assert load_scenario(path).problem.wind.u.max() > 100.0


@pytest.mark.parametrize(("attrs", "message"), [
    ({"valid_range": "abc"}, r"has valid_range \['abc'\]; expected two numbers"),
    ({"valid_min": "low"}, r"has valid_min \['low'\]; expected one number"),
    ({"valid_max": np.array([1.0, 2.0])}, r"has valid_max \[1.0, 2.0\]; expected one number"),
    ({"valid_range": np.array([1.0])}, r"has valid_range \[1.0\]; expected two numbers")])
def test_a_valid_range_that_is_not_numbers_is_refused_by_name(tmp_path, attrs, message):
    """A string valid_range or valid_min raised numpy's ValueError (a traceback)."""
    ds = lonlat_dataset(u=4.0, v=-1.0)
    ds.u.attrs.update(attrs)
    with pytest.raises(ScenarioError, match=r"^wind\.u: variable 'u' " + message):
        load_scenario(mission_with_wind(tmp_path, ds))


@pytest.mark.parametrize("content,suffix", [(b"", ".nc"), (b"CDF\x01 truncated", ".nc"),
                                            (b"2-d x", ".npz")])
def test_unreadable_wind_files_give_a_one_line_error(tmp_path, capsys, content, suffix):
    """An empty or corrupt NetCDF gave xarray's message with two links on lines of their
    own; a .npz with a 2-D coordinate printed the whole array over many lines."""
    name = "w" + suffix
    if content == b"2-d x":
        ds = rotation_dataset(spacing=5.0)
        X, _ = np.meshgrid(ds.x.values, ds.y.values)
        np.savez(tmp_path / name, x=X, y=ds.y.values, u=ds.u.values, v=ds.v.values)
    else:
        (tmp_path / name).write_bytes(content)
    path = grid_scenario_file(tmp_path, "time_s4", f'kind = "grid"\nfile = "{name}"')
    assert main(["costs", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("windgraph: error: wind.file: ") and err.count("\n") == 1, err
    assert "Traceback" not in err


def test_an_era5_valid_time_dimension_is_the_time_axis(tmp_path):
    """ERA5 files from the Climate Data Store (since 2024) name their time dimension
    valid_time: with [wind] time such a file was refused as having 'no time dimension'."""
    one, two = lonlat_dataset(u=1.0), lonlat_dataset(u=5.0)
    ds = xr.concat([one, two], dim="valid_time").assign_coords(valid_time=np.array(
        ["2026-12-15T11:00", "2026-12-15T12:00"], dtype="datetime64[ns]"))
    ds = ds.rename(u="u10", v="v10")
    path = mission_with_wind(tmp_path, ds, wind_extra='u = "u10"\nv = "v10"\n'
                                                      'time = "2026-12-15T11:50"')
    wind = load_scenario(path).problem.wind
    assert wind.source["time"] == "2026-12-15T12:00:00"
    speed = np.hypot(wind.u, wind.v)
    np.testing.assert_allclose(speed, 5.0, rtol=1e-9)
    path = mission_with_wind(tmp_path, ds, wind_extra='u = "u10"\nv = "v10"')
    with pytest.raises(ScenarioError, match=r"wind\.time: variable 'u10' has 2 times"):
        load_scenario(path)


def test_a_global_file_on_0_to_360_longitudes_covers_a_domain_across_greenwich(tmp_path):
    """Global models (GFS...) give longitudes 0 .. 360: a domain west of Greenwich, or
    across it, was refused as not covered. The wind is the one the same data on -180 ..
    180 gives, the cell across the file's seam (359 to 360) included."""
    lon360 = np.arange(0.0, 360.0, 1.0)
    lat = np.arange(40.0, 61.0, 1.0)
    LAT, LON = np.meshgrid(lat, lon360, indexing="ij")
    u = 5.0 * np.cos(np.deg2rad(LON)) + 0.1 * LAT
    v = 3.0 * np.sin(np.deg2rad(LON))

    def dataset(lon, order):
        return xr.Dataset({"u": (("latitude", "longitude"), u[:, order], {"units": "m/s"}),
                           "v": (("latitude", "longitude"), v[:, order], {"units": "m/s"})},
                          coords={"latitude": lat, "longitude": lon})

    lon180 = np.where(lon360 >= 180.0, lon360 - 360.0, lon360)
    order = np.argsort(lon180)
    winds = []
    for name, ds in (("w360.nc", dataset(lon360, slice(None))),
                     ("w180.nc", dataset(lon180[order], order))):
        ds.to_netcdf(tmp_path / name)
        (tmp_path / f"{name}.toml").write_text(f"""
[domain]
crs = "EPSG:4326"
bounds = [[-0.6, 0.4], [51.2, 51.8]]
[grid]
nodes = [21, 21]
radius = 8000.0
[wind]
kind = "grid"
file = "{name}"
[control]
kind = "disk"
speed = 15.0
[cost]
kind = "time"
""")
        winds.append(load_scenario(tmp_path / f"{name}.toml").problem.wind)
    points = np.array([[0.0, 0.0], [-20000.0, 15000.0], [25000.0, -30000.0]])
    np.testing.assert_allclose(winds[0](points), winds[1](points), rtol=0, atol=1e-12)
    # west of Greenwich the east component is 5 cos(lon) + 0.1 lat: about 10.1 m/s
    assert 9.5 < float(np.hypot(*winds[0](points[:1])[0])) < 11.5
    # a file that does not go round, and does not reach the domain, is still refused
    dataset(lon360[10:40], slice(10, 40)).to_netcdf(tmp_path / "w360.nc")
    with pytest.raises(ScenarioError, match=r"does not cover the domain: no data at"):
        load_scenario(tmp_path / "w360.nc.toml")


def test_a_scalar_time_coordinate_is_the_files_one_time(tmp_path):
    """A file whose one time is a scalar coordinate (no time dimension) was refused with
    [wind] time set, as having "no time dimension"; it is a file of one time."""
    ds = lonlat_dataset(u=4.0).assign_coords(time=np.datetime64("2026-12-15T12:00", "ns"))
    assert "time" not in ds.u.dims
    path = mission_with_wind(tmp_path, ds, wind_extra='time = "2026-12-15T12:30"')
    wind = load_scenario(path).problem.wind
    assert wind.source["time"] == "2026-12-15T12:00:00"
    assert np.allclose(np.hypot(wind.u, wind.v), 4.0)
    path = mission_with_wind(tmp_path, ds, wind_extra='time = "2026-12-15T14:00"')
    with pytest.raises(ScenarioError, match=r"^wind\.time: '2026-12-15T14:00' is outside the "
                                            r"times of 'u' \(2026-12-15T12:00:00\) by more "
                                            r"than the window of a file of one time"):
        load_scenario(path)

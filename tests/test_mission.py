"""Mission export: waypoint thinning (against brute force), the QGroundControl plans and
GeoJSON of examples/mission read back with independent readers (jsonschema, pymavlink,
shapely, pyproj), overwrite protection, and bad inputs through the command line."""

from __future__ import annotations

import itertools
import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import EXAMPLES

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    FuelCost,
    Grid,
    Problem,
    RotationWind,
    TimeCost,
    UniformWind,
    load_scenario,
)
from windgraph.cli import main
from windgraph.errors import WindgraphError
from windgraph.io.mission import THINNING_RTOL, leg_costs, path_cost, thin_path
from windgraph.model.barriers import any_segment_hits

pyproj = pytest.importorskip("pyproj")  # the 'geo' extra
xr = pytest.importorskip("xarray")
jsonschema = pytest.importorskip("jsonschema")

MISSION = EXAMPLES / "mission"
#: Exported coordinates are rounded to 1e-9 degree.
DEGREE_ATOL = 2e-9
#: A leg may touch a zone (barriers are open sets) but not enter it deeper than this (m).
CLEARANCE_TOL = 0.01


# --- thinning ---------------------------------------------------------------------------------
def small_problem(wind, cost, barriers=()):
    grid = Grid.from_bounds([[-10.0, 10.0], [-10.0, 10.0]], (21, 21))
    return Problem(grid, 2.3, wind, DiskControl(3.0), cost, tuple(barriers))


def brute_force_thinning(problem, pts, rtol):
    """Fewest points (then least cost) by enumerating every subset."""
    n = len(pts)
    budget = path_cost(problem, pts) * (1 + rtol)
    for size in range(2, n + 1):
        best = None
        for inner in itertools.combinations(range(1, n - 1), size - 2):
            idx = [0, *inner, n - 1]
            sub = pts[idx]
            if problem.barriers and any_segment_hits(problem.barriers, sub[:-1], sub[1:]).any():
                continue
            c = path_cost(problem, sub)
            if c <= budget * (1 + 1e-12) and (best is None or c < best[0]):
                best = (c, idx)
        if best is not None:
            return best
    raise AssertionError("the whole polyline always qualifies")  # pragma: no cover


def test_collinear_points_in_a_uniform_wind_thin_to_the_two_ends():
    p = small_problem(UniformWind((1.0, 0.5)), TimeCost())
    pts = np.stack([np.linspace(-8, 8, 9), np.linspace(-4, 4, 9)], axis=1)
    np.testing.assert_array_equal(thin_path(p, pts), [0, 8])
    # leg costs of a straight line add up: split or whole, the same eq. 10 pieces
    np.testing.assert_allclose(path_cost(p, pts), path_cost(p, pts[[0, 8]]), rtol=1e-12)


def test_a_barrier_keeps_the_detour_point():
    p = small_problem(UniformWind((0.0, 0.0)), TimeCost(), (Circle((0.0, 0.0), 2.0),))
    pts = np.array([[-8.0, 0.0], [-4.0, 3.0], [0.0, 3.0], [4.0, 3.0], [8.0, 0.0]])
    idx = thin_path(p, pts)
    assert len(idx) == 3 and idx[0] == 0 and idx[-1] == 4
    sub = pts[idx]
    assert not any_segment_hits(p.barriers, sub[:-1], sub[1:]).any()


@pytest.mark.parametrize("seed", range(12))
def test_thinning_is_the_fewest_points_by_brute_force(seed):
    rng = np.random.default_rng(seed)
    wind = RotationWind(float(rng.uniform(-0.1, 0.1)))
    cost = TimeCost() if seed % 2 else FuelCost()
    barriers = (Circle(tuple(rng.uniform(-2, 2, 2)), float(rng.uniform(1, 3))),)
    p = small_problem(wind, cost, barriers)
    n = int(rng.integers(3, 8))
    # a random walk around the circle's side, points outside it
    t = np.linspace(0, np.pi, n)
    pts = np.stack([-8 * np.cos(t), 5 + 3 * np.sin(t)], 1) + rng.normal(0, 0.5, (n, 2))
    rtol = float(rng.choice([THINNING_RTOL, 0.0, 0.05]))
    idx = thin_path(p, pts, rtol)
    cost_bf, idx_bf = brute_force_thinning(p, pts, rtol)
    assert len(idx) == len(idx_bf)
    np.testing.assert_allclose(path_cost(p, pts[idx]), cost_bf, rtol=1e-12)


def test_leg_costs_split_long_legs_into_mesh_size_pieces():
    p = small_problem(RotationWind(0.08), TimeCost())
    a, b = np.array([[-9.0, -9.0]]), np.array([[9.0, 8.0]])
    n = int(np.ceil(np.hypot(18, 17) / p.grid.mesh_size))
    pts = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
    np.testing.assert_allclose(leg_costs(p, a, b), leg_costs(p, pts[:-1], pts[1:]).sum(),
                               rtol=1e-12)
    assert leg_costs(Problem(p.grid, 2.3, UniformWind((5.0, 0.0)), BoxControl((1.0, 1.0)),
                             TimeCost()), b, a)[0] == np.inf  # against a wind it cannot beat


# --- the end-to-end example ------------------------------------------------------------------
#: The QGroundControl plan format as its developer guide documents it ("Plan File Format":
#: top-level keys, the mission object, SimpleItem, the geofence and rally points).
QGC_PLAN_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["fileType", "version", "groundStation", "mission"],
    "properties": {
        "fileType": {"const": "Plan"},
        "version": {"const": 1},
        "groundStation": {"type": "string"},
        "mission": {
            "type": "object",
            "required": ["version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                         "items", "plannedHomePosition"],
            "properties": {
                "version": {"const": 2},
                "firmwareType": {"type": "integer"},
                "vehicleType": {"type": "integer"},
                "globalPlanAltitudeMode": {"type": "integer"},
                "cruiseSpeed": {"type": "number", "exclusiveMinimum": 0},
                "hoverSpeed": {"type": "number", "exclusiveMinimum": 0},
                "plannedHomePosition": {"$ref": "#/$defs/latlonalt"},
                "items": {"type": "array", "minItems": 1, "items": {
                    "type": "object",
                    "required": ["type", "autoContinue", "command", "doJumpId", "frame",
                                 "params"],
                    "properties": {
                        "type": {"const": "SimpleItem"},
                        "autoContinue": {"type": "boolean"},
                        "command": {"type": "integer"},
                        "doJumpId": {"type": "integer", "minimum": 1},
                        "frame": {"type": "integer"},
                        "params": {"type": "array", "minItems": 7, "maxItems": 7,
                                   "items": {"type": ["number", "null"]}},
                    }}},
            },
        },
        "geoFence": {
            "type": "object", "required": ["version", "polygons", "circles"],
            "properties": {
                "version": {"const": 2},
                "polygons": {"type": "array", "items": {
                    "type": "object", "required": ["version", "inclusion", "polygon"],
                    "properties": {"inclusion": {"type": "boolean"},
                                   "polygon": {"type": "array", "minItems": 3,
                                               "items": {"$ref": "#/$defs/latlon"}}}}},
                "circles": {"type": "array"},
            },
        },
        "rallyPoints": {
            "type": "object", "required": ["version", "points"],
            "properties": {"version": {"const": 2},
                           "points": {"type": "array", "items": {"$ref": "#/$defs/latlonalt"}}},
        },
    },
    "$defs": {
        "latlon": {"type": "array", "prefixItems": [
            {"type": "number", "minimum": -90, "maximum": 90},
            {"type": "number", "minimum": -180, "maximum": 180}], "minItems": 2, "maxItems": 2},
        "latlonalt": {"type": "array", "prefixItems": [
            {"type": "number", "minimum": -90, "maximum": 90},
            {"type": "number", "minimum": -180, "maximum": 180},
            {"type": "number"}], "minItems": 3, "maxItems": 3},
    },
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``windgraph simulate examples/mission/mission.toml --export out/ --json``, once."""
    import contextlib
    import io

    folder = tmp_path_factory.mktemp("mission")
    out = folder / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        code = main(["simulate", str(MISSION / "mission.toml"), "--export", str(out),
                     "--json", "--trajectories", str(folder / "flights.csv")])
    return code, json.loads(buf.getvalue()), out


def metric_frame(scenario):
    """The frame rebuilt here from its PROJ string with pyproj, not windgraph's."""
    crs = pyproj.CRS.from_proj4(scenario.frame.projection)
    return pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def test_example_mission_flies_and_writes_exactly_the_mission_files(exported):
    code, record, out = exported
    assert code == 0 and all(u["arrived"] for u in record["uavs"])
    assert sorted(p.name for p in out.iterdir()) == [
        ".windgraph-export.json", "map.png", "paths.geojson", "uav-0.plan", "uav-1.plan",
        "uav-2.plan", "uav-3.plan"]
    assert (out / "map.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    manifest = json.loads((out / ".windgraph-export.json").read_text())
    assert set(manifest["files"]) == {"map.png", "paths.geojson", "uav-0.plan", "uav-1.plan",
                                      "uav-2.plan", "uav-3.plan"}


def test_flight_outputs_are_in_longitude_latitude(exported):
    _, record, out = exported
    sc = load_scenario(MISSION / "mission.toml")
    assert record["frame"]["crs"] == "EPSG:4326"
    assert record["frame"]["projection"].startswith("+proj=aeqd")
    targets = np.array(sc.raw["fleet"]["targets"])
    for uav in record["uavs"]:  # arrived: the final position is the target, in degrees
        np.testing.assert_allclose(uav["final_position"], targets[uav["target_index"]],
                                   atol=1e-6)
    table = np.loadtxt(out.parent / "flights.csv", delimiter=",", skiprows=1)
    assert (out.parent / "flights.csv").read_text().startswith("uav,t,lon,lat,u1,u2\n")
    starts = np.array(sc.raw["fleet"]["starts"])
    for i in range(len(starts)):
        first = table[table[:, 0] == i][0]
        np.testing.assert_allclose(first[2:4], starts[i], atol=1e-7)


def test_plans_are_valid_qgroundcontrol_plans_and_read_back_with_pymavlink(exported, tmp_path):
    pytest.importorskip("pymavlink")  # in the 'test' extra
    from pymavlink import mavutil, mavwp

    _, record, out = exported
    sc = load_scenario(MISSION / "mission.toml")
    for uav in record["uavs"]:
        plan = json.loads((out / f"uav-{uav['uav']}.plan").read_text())
        jsonschema.validate(plan, QGC_PLAN_SCHEMA)
        mission = plan["mission"]
        assert mission["cruiseSpeed"] == sc.problem.control.max_speed
        # every item through pymavlink's mission loader: MISSION_ITEM messages saved as a
        # QGC WPL 110 file and loaded back
        loader = mavwp.MAVWPLoader()
        for k, item in enumerate(mission["items"]):
            p = [np.nan if v is None else v for v in item["params"]]
            loader.add(mavutil.mavlink.MAVLink_mission_item_message(
                0, 0, k, item["frame"], item["command"], 0, int(item["autoContinue"]), *p))
        loader.save(str(tmp_path / "m.waypoints"))
        again = mavwp.MAVWPLoader()
        assert again.load(str(tmp_path / "m.waypoints")) == len(mission["items"])
        for k in range(again.count()):
            w = again.wp(k)
            assert w.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT
            assert w.frame == mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
            assert w.z == pytest.approx(sc.mission.altitude)
            np.testing.assert_allclose([w.x, w.y], mission["items"][k]["params"][4:6],
                                       atol=1e-6)  # the text format's 6 decimals


def test_every_leg_starts_at_the_start_ends_at_the_target_and_clears_the_zones(exported):
    _, record, out = exported
    sc = load_scenario(MISSION / "mission.toml")
    starts = np.array(sc.raw["fleet"]["starts"])
    targets = np.array(sc.raw["fleet"]["targets"])
    forward = metric_frame(sc)
    zones_doc = json.loads((MISSION / "zones.geojson").read_text())
    zones = []
    for f in zones_doc["features"]:
        ring = shapely.segmentize(shapely.from_geojson(json.dumps(f["geometry"])), 1e-5)
        xy = np.stack(forward.transform(*np.asarray(ring.exterior.coords).T), axis=1)
        zones.append(shapely.Polygon(xy).buffer(-CLEARANCE_TOL))
    assert len(zones) == 2
    for uav in record["uavs"]:
        i, k = uav["uav"], uav["target_index"]
        plan = json.loads((out / f"uav-{i}.plan").read_text())
        latlon = np.array([item["params"][4:6] for item in plan["mission"]["items"]])
        lonlat = latlon[:, ::-1]
        np.testing.assert_allclose(lonlat[0], starts[i], atol=DEGREE_ATOL)
        np.testing.assert_allclose(lonlat[-1], targets[k], atol=DEGREE_ATOL)
        np.testing.assert_allclose(plan["mission"]["plannedHomePosition"][:2], latlon[0],
                                   atol=DEGREE_ATOL)
        xy = np.stack(forward.transform(lonlat[:, 0], lonlat[:, 1]), axis=1)
        for a, b in itertools.pairwise(xy):
            leg = shapely.LineString([a, b])
            for zone in zones:
                assert not leg.intersects(zone), (i, a, b)
        # the geofence holds both zones as exclusion polygons, vertex for vertex
        fence = plan["geoFence"]["polygons"]
        assert [p["inclusion"] for p in fence] == [False, False]
        for poly, f in zip(fence, zones_doc["features"], strict=True):
            ring = np.array(f["geometry"]["coordinates"][0][:-1])
            got = np.array(poly["polygon"])[:, ::-1]
            assert len(got) == len(ring)
            assert max(np.min(np.abs(got[:, None] - ring[None]).max(-1), axis=1)) < 1e-7


def test_geojson_paths_match_the_plans_and_keep_the_cost_bound(exported):
    _, record, out = exported
    doc = json.loads((out / "paths.geojson").read_text())
    assert doc["type"] == "FeatureCollection" and len(doc["features"]) == 4
    for feature in doc["features"]:
        line = shapely.from_geojson(json.dumps(feature["geometry"]))
        assert isinstance(line, shapely.LineString)
        props = feature["properties"]
        plan = json.loads((out / f"uav-{props['uav']}.plan").read_text())
        latlon = np.array([item["params"][4:6] for item in plan["mission"]["items"]])
        np.testing.assert_allclose(np.asarray(line.coords), latlon[:, ::-1], atol=0)
        assert props["cost"] <= props["planned_cost"] * (1 + THINNING_RTOL) + 1e-9
        assert props["waypoints"] == len(latlon) >= 2
        np.testing.assert_allclose(props["target"], line.coords[-1], atol=DEGREE_ATOL)
        uav = record["uavs"][props["uav"]]
        assert props["realised_cost"] == uav["realised_cost"]


# --- overwrite protection and bad input ------------------------------------------------------
def mission_copy(tmp_path: Path) -> Path:
    for name in ("mission.toml", "wind.nc", "zones.geojson"):
        shutil.copy(MISSION / name, tmp_path / name)
    return tmp_path / "mission.toml"


def run(argv, capsys):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_export_never_overwrites_a_file_windgraph_did_not_write(tmp_path, capsys):
    path = mission_copy(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "uav-2.plan").write_text("my own plan\n")
    code, stdout, err = run(["plan", path, "--export", out], capsys)
    assert code == 2 and stdout == "" and "uav-2.plan' exists and was not written" in err
    assert sorted(p.name for p in out.iterdir()) == ["uav-2.plan"]
    assert (out / "uav-2.plan").read_text() == "my own plan\n"
    (out / "uav-2.plan").unlink()
    assert run(["plan", path, "--export", out], capsys)[0] == 0
    assert run(["plan", path, "--export", out], capsys)[0] == 0  # its own files: rewritten
    (out / "paths.geojson").write_text("{}")  # changed since windgraph wrote it
    code, _, err = run(["plan", path, "--export", out], capsys)
    assert code == 2 and "paths.geojson' exists and was not written by windgraph (or was " \
                         "changed since)" in err


def test_export_needs_a_crs_and_an_altitude(tmp_path, capsys):
    code, _, err = run(["plan", EXAMPLES / "time_s4.toml", "--export", tmp_path / "o"], capsys)
    assert code == 2 and err.startswith("windgraph: error: mission.altitude: --export needs")
    assert not (tmp_path / "o").exists()


def _nan_wind(folder: Path) -> None:
    ds = xr.load_dataset(folder / "wind.nc")
    u = ds.u10.values.copy()
    u[1, 12, 20] = np.nan  # 12:00, inside the domain
    ds["u10"] = (ds.u10.dims, u, ds.u10.attrs)
    ds.to_netcdf(folder / "wind.nc")


def _edit(folder: Path, old: str, new: str) -> None:
    p = folder / "mission.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new))


BAD_INPUTS = {
    "missing data file": (lambda d: (d / "wind.nc").unlink(),
                          "wind.file: cannot read wind data file"),
    "NaN in the wind": (_nan_wind, "wind.file: the wind interpolated at ["),
    "grid not covering the domain": (
        lambda d: _edit(d, "bounds = [[9.440, 9.500]", "bounds = [[9.440, 9.520]"),
        "wind.file: the wind grid (longitude 9.43 to 9.51, latitude 47.63 to 47.68) does not "
        "cover the domain"),
    "unknown CRS": (lambda d: _edit(d, 'crs = "EPSG:4326"', 'crs = "EPSG:999999"'),
                    "domain.crs: unknown CRS 'EPSG:999999'"),
    "GeoJSON that is not polygons": (
        lambda d: (d / "zones.geojson").write_text(json.dumps(
            {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {},
             "geometry": {"type": "LineString", "coordinates": [[9.45, 47.65],
                                                                [9.46, 47.66]]}}]})),
        "barrier[0].file: feature 0 is a LineString"),
    "a no-fly zone containing a start": (
        lambda d: _edit(d, "starts = [[9.4430, 47.6450]", "starts = [[9.4600, 47.6550]"),
        "fleet.starts[0]: [9.46, 47.655] is inside a barrier"),
}


@pytest.mark.parametrize("case", BAD_INPUTS)
def test_bad_inputs_are_one_line_errors_and_nothing_is_written(case, tmp_path, capsys):
    path = mission_copy(tmp_path)
    mutate, fragment = BAD_INPUTS[case]
    mutate(tmp_path)
    out = tmp_path / "out"
    code, stdout, err = run(["simulate", path, "--export", out], capsys)
    assert code == 2 and stdout == ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("windgraph: error: "), err
    assert fragment in lines[0], (fragment, err)
    assert not out.exists()


def test_a_plans_reference_route_is_what_gets_thinned_and_exported():
    """A plan with a Reference per UAV (a refined route) exports that route, thinned."""
    import dataclasses

    from windgraph import plan_fleet
    from windgraph.io.mission import mission_paths
    from windgraph.online.reference import Reference

    sc = load_scenario(MISSION / "mission.toml")
    plan = plan_fleet(sc)
    fleet = sc.fleet
    # UAV 0 flies south of both zones: a dog-leg through a point 300 m further south
    k0 = int(plan.assignment.targets[0])
    via = 0.5 * (fleet.starts[0] + fleet.targets[k0]) + np.array([0.0, -300.0])
    route = np.vstack([fleet.starts[0], via, fleet.targets[k0]])
    refs = (Reference(route),) + (None,) * (len(fleet.starts) - 1)
    paths = mission_paths(dataclasses.replace(plan, references=refs))
    np.testing.assert_allclose(paths[0].planned, route)
    # the straight leg clears the zones and costs less than the dog-leg: thinned away
    np.testing.assert_allclose(paths[0].waypoints, route[[0, 2]])
    assert paths[0].cost <= paths[0].planned_cost
    default = mission_paths(plan)
    np.testing.assert_allclose(paths[1].waypoints, default[1].waypoints)


def test_flying_the_exported_waypoints_keeps_clear_of_the_real_zones():
    """The exported legs flown by the guidance (as References, in the gridded wind) arrive,
    never enter the zones as given (the plan kept [mission] clearance from them), and
    cost what the thinned path's legs promise."""
    import dataclasses

    from windgraph import plan_fleet, simulate
    from windgraph.io.mission import mission_paths
    from windgraph.online.reference import Reference

    sc = load_scenario(MISSION / "mission.toml")
    assert sc.mission.clearance == 25.0 and len(sc.no_fly_zones) == 2
    plan = plan_fleet(sc)
    paths = mission_paths(plan)
    real = dataclasses.replace(sc.problem, barriers=sc.no_fly_zones)
    a = plan.assignment
    result = simulate(real, plan.roadmap, sc.fleet.starts, sc.fleet.targets[a.targets],
                      dt=0.1, references=[Reference(p.waypoints) for p in paths])
    zones = shapely.union_all([z.as_polygon(real.grid.bounds) for z in sc.no_fly_zones])
    for flight, path in zip(result.flights, paths, strict=True):
        assert flight.arrived and flight.barrier_depth == 0.0
        gap = shapely.distance(shapely.points(flight.trajectory.positions), zones).min()
        assert gap > 0.5 * sc.mission.clearance, (flight.uav, gap)
        # the guidance's tracking in a varying wind: within 1 % of the legs' eq. 10 cost
        np.testing.assert_allclose(flight.realised_cost, path.cost, rtol=0.01)
    # the planning barriers are the zones grown by the clearance
    for zone, grown in zip(sc.no_fly_zones, sc.problem.barriers, strict=True):
        outline = shapely.Polygon(zone.vertices)
        gaps = shapely.distance(shapely.points(grown.vertices), outline.boundary)
        np.testing.assert_allclose(gaps, sc.mission.clearance, rtol=1e-6)
        assert shapely.Polygon(grown.vertices).contains(outline)


# --- a separated plan's export -----------------------------------------------------------------
#: Four UAVs swapping places through the centre of a 2 km box in a light wind: without
#: separation all four cross the centre at once.
SWAP_TOML = """
[domain]
crs = "EPSG:4326"
bounds = [[9.44, 9.47], [47.64, 47.66]]
[grid]
spacing = 50.0
radius = 120.0
[wind]
kind = "uniform"
velocity = [2.0, 1.0]
[control]
kind = "disk"
speed = 12.0
[cost]
kind = "time"
[fleet]
starts =  [[9.445, 47.65], [9.465, 47.65], [9.455, 47.6435], [9.455, 47.6565]]
targets = [[9.465, 47.65], [9.445, 47.65], [9.455, 47.6565], [9.455, 47.6435]]
assignment = "fixed"
separation = 150.0
[mission]
altitude = 60.0
"""


def _flown_as_exported(plan_file, to_metric):
    """The trajectory an autopilot flies from a plan file: from t = 0 at the first
    waypoint, each waypoint's hold (param 1), then the next leg at the ground speed of the
    DO_CHANGE_SPEED item before it; breakpoints ``times`` (2K,), ``positions`` (2K, 2)."""
    items = json.loads(plan_file.read_text())["mission"]["items"]
    points, holds, speeds = [], [], []
    for item in items:
        if item["command"] == 16:
            points.append(item["params"][5:3:-1])  # lon, lat
            holds.append(item["params"][0])
        else:
            assert item["command"] == 178 and item["frame"] == 2
            assert item["params"][0] == 1 and item["params"][2] == -1  # ground speed
            speeds.append(item["params"][1])
    xy = to_metric(np.asarray(points, dtype=float))
    assert len(speeds) == len(xy) - 1
    times, positions, t = [], [], 0.0
    for k, p in enumerate(xy):
        if k:
            t += np.hypot(*(p - xy[k - 1])) / speeds[k - 1]
        times += [t, t + holds[k]]
        positions += [p, p]
        t += holds[k]
    return np.asarray(times), np.asarray(positions)


def test_a_separated_plan_is_exported_with_its_detours_and_timing(tmp_path):
    """Flown as the exported files say (waypoints, holds, leg ground speeds), the fleet
    keeps the separation: the files reproduce each UAV's schedule. Before, the detours
    were thinned away, all four flew straight through the centre (closest approach 0 m)."""
    from windgraph.fleet import separation_report
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    path = tmp_path / "swap.toml"
    path.write_text(SWAP_TOML)
    sc = load_scenario(path)
    plan = plan_fleet(sc)
    assert plan.separated is not None
    out = tmp_path / "out"
    export_mission(plan, out)
    flown = []
    for schedule in plan.separated.schedules:
        times, positions = _flown_as_exported(out / f"uav-{schedule.uav}.plan",
                                              sc.frame.to_metric)
        flown.append((times, positions))
        want_t, want_p = schedule.trajectory()
        keep = np.ones(len(want_p), dtype=bool)  # a repeated waypoint is one
        keep[2::2] = np.any(want_p[2::2] != want_p[1:-1:2], axis=1)
        keep[1::2] = [*keep[2::2].tolist(), True]
        np.testing.assert_allclose(positions, want_p[keep], atol=1e-3)  # 1e-9 degree
        np.testing.assert_allclose(times, want_t[keep], atol=0.05)
    report = separation_report(flown)
    straight = separation_report([(np.array([0.0, 1.0]), np.vstack([a, b])) for a, b in zip(
        sc.fleet.starts, sc.fleet.targets, strict=True)])
    assert straight.fleet < 1.0  # the swap's straight lines all meet in the centre
    assert report.fleet >= sc.fleet.separation - 1.0, report.fleet
    record = json.loads((out / "paths.geojson").read_text())
    for feature, schedule in zip(record["features"], plan.separated.schedules, strict=True):
        assert feature["properties"]["waypoints"] == len(
            _flown_as_exported(out / f"uav-{schedule.uav}.plan", sc.frame.to_metric)[0]) // 2


def test_a_separated_plan_reports_its_positions_in_lon_lat(tmp_path, capsys):
    """Holds, resolved conflicts and the spacing error name positions in the scenario's
    coordinates; they were in the metric frame (holds at [-1853.5, 473.2])."""
    path = tmp_path / "swap.toml"
    path.write_text(SWAP_TOML)
    assert main(["plan", str(path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    positions = [c["position"] for c in record["separation"]["resolved_conflicts"]]
    positions += [h["position"] for row in record["assignment"] for h in row["holds"]]
    assert positions
    for lon, lat in positions:
        assert 9.44 <= lon <= 9.47 and 47.64 <= lat <= 47.66
    path.write_text(SWAP_TOML.replace("separation = 150.0", "separation = 2000.0"))
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err
    assert "fleet.starts[3]: [9.455, 47.6565] is 1042.42 from fleet.starts[0] [9.445, 47.65]" in err


def test_the_acceptance_radius_keeps_the_corner_cuts_out_of_the_zones(tmp_path):
    """Near no-fly zones the acceptance radius is at most the clearance (a cut corner
    strays from the path by at most the radius); the mission example's mesh size is 50 m
    against a 25 m clearance."""
    from windgraph.io.mission import ACCEPTANCE_FLOOR, acceptance_radius

    sc = load_scenario(MISSION / "mission.toml")
    assert sc.problem.grid.mesh_size > sc.mission.clearance == 25.0
    assert acceptance_radius(sc) == 25.0
    text = (MISSION / "mission.toml").read_text().replace("clearance = 25.0",
                                                          "clearance = 0.0")
    assert text != (MISSION / "mission.toml").read_text()
    shutil.copytree(MISSION, tmp_path / "m")
    (tmp_path / "m" / "mission.toml").write_text(text)
    assert acceptance_radius(load_scenario(tmp_path / "m" / "mission.toml")) == ACCEPTANCE_FLOOR
    # a clearance under the floor does not make the radius one an autopilot cannot reach
    (tmp_path / "m" / "mission.toml").write_text(text.replace("clearance = 0.0",
                                                              "clearance = 0.01"))
    assert acceptance_radius(load_scenario(tmp_path / "m" / "mission.toml")) == ACCEPTANCE_FLOOR
    tiny = {"domain": {"bounds": [[0.0, 5.0], [0.0, 5.0]]}, "grid": {"spacing": 0.5,
            "radius": 1.2}, "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
            "control": {"kind": "disk", "speed": 2.0}, "cost": {"kind": "time"}}
    from windgraph.io.scenario import scenario_from_dict

    assert acceptance_radius(scenario_from_dict(tiny)) == ACCEPTANCE_FLOOR  # mesh 0.5 m
    swap = tmp_path / "swap.toml"
    swap.write_text(SWAP_TOML)  # no zones: the mesh size
    assert acceptance_radius(load_scenario(swap)) == pytest.approx(
        load_scenario(swap).problem.grid.mesh_size)


def test_a_route_with_holds_but_no_schedule_is_refused():
    """A hand-made Reference with a hold cannot be exported (nothing times the hold); one
    without holds is thinned as a refined route is."""
    import dataclasses

    from windgraph import plan_fleet
    from windgraph.io.mission import mission_paths
    from windgraph.online.reference import Reference

    sc = load_scenario(MISSION / "mission.toml")
    plan = plan_fleet(sc)
    k0 = int(plan.assignment.targets[0])
    route = np.vstack([sc.fleet.starts[0], sc.fleet.targets[k0]])
    held = (Reference.polyline(route, departure=5.0),) + (None,) * (len(sc.fleet.starts) - 1)
    with pytest.raises(WindgraphError, match=r"uav 0: its route has holds"):
        mission_paths(dataclasses.replace(plan, references=held))
    free = (Reference.polyline(route),) + (None,) * (len(sc.fleet.starts) - 1)
    assert len(mission_paths(dataclasses.replace(plan, references=free))[0].waypoints) == 2


@pytest.mark.parametrize("holes", [
    [[(2, 2), (4, 2), (4, 4), (2, 4)]],
    [[(2, 2), (4, 2), (4, 4), (2, 4)], [(6, 5), (8, 5), (7, 8)]],
    [[(2, 1), (4, 1), (4, 3), (2, 3)], [(2.5, 5), (3.5, 5), (3.5, 8), (2.5, 8)]],  # stacked
])
def test_a_zone_with_holes_is_cut_into_pieces_without_holes_that_cover_it(holes):
    from windgraph.io.mission import hole_free_parts

    zone = shapely.Polygon([(0, 0), (10, 0), (10, 10), (0, 10)], holes)
    pieces = hole_free_parts(zone)
    assert len(pieces) > 1 and all(not p.interiors for p in pieces)
    union = shapely.union_all(pieces)
    assert union.symmetric_difference(zone).area < 1e-9
    assert sum(p.area for p in pieces) == pytest.approx(zone.area)  # no overlaps
    for hole in holes:  # a point inside a hole is in no piece
        inside = shapely.Polygon(hole).representative_point()
        assert not any(p.intersects(inside) for p in pieces)


def test_the_geofence_of_a_zone_with_a_hole_leaves_the_hole_open(tmp_path):
    """A UAV flying inside a zone's hole: the exported exclusion fences cover the zone and
    not the hole, so no waypoint is inside a fence (before, the fence was the outer ring:
    the start and the target were both inside it)."""
    outer = [[9.445, 47.642], [9.495, 47.642], [9.495, 47.668], [9.445, 47.668],
             [9.445, 47.642]]
    hole = [[9.455, 47.648], [9.485, 47.648], [9.485, 47.662], [9.455, 47.662],
            [9.455, 47.648]]
    (tmp_path / "z.geojson").write_text(json.dumps({
        "type": "FeatureCollection", "features": [{
            "type": "Feature", "properties": {},
            "geometry": {"type": "Polygon", "coordinates": [outer, hole]}}]}))
    (tmp_path / "s.toml").write_text(SWAP_TOML.split("[fleet]")[0].replace(
        "bounds = [[9.44, 9.47], [47.64, 47.66]]", "bounds = [[9.44, 9.50], [47.64, 47.67]]")
        + '[[barrier]]\nkind = "geojson"\nfile = "z.geojson"\n'
        + "[fleet]\nstarts = [[9.46, 47.655]]\ntargets = [[9.48, 47.655]]\n"
        + "[mission]\naltitude = 50.0\n")
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    out = tmp_path / "out"
    export_mission(plan_fleet(load_scenario(tmp_path / "s.toml")), out)
    plan = json.loads((out / "uav-0.plan").read_text())
    fences = [shapely.Polygon([(lo, la) for la, lo in p["polygon"]])
              for p in plan["geoFence"]["polygons"]]
    zone = shapely.Polygon(outer, [hole])
    assert shapely.union_all(fences).symmetric_difference(zone).area < 1e-6 * zone.area
    for item in plan["mission"]["items"]:
        point = shapely.Point(item["params"][5], item["params"][4])
        assert not any(f.contains(point) for f in fences)


def test_a_polygon_zones_fence_follows_the_edges_the_planner_blocks(tmp_path):
    """A ``polygon`` barrier's edges are straight in the metric frame (the planner's); the
    fence is read as straight in lat/lon. Over a 700 km edge the two differ by kilometres:
    the fence follows the metric edge (densified), not the lat/lon chord. In calm air the
    map draws no arrows, without a warning."""
    (tmp_path / "s.toml").write_text("""
[domain]
crs = "EPSG:4326"
bounds = [[1.0, 10.0], [44.0, 47.0]]
[grid]
spacing = 25000.0
radius = 60000.0
[wind]
kind = "uniform"
velocity = [0.0, 0.0]
[control]
kind = "disk"
speed = 50.0
[cost]
kind = "time"
[[barrier]]
kind = "polygon"
vertices = [[2.0, 45.0], [9.0, 45.0], [9.0, 46.0], [2.0, 46.0]]
[fleet]
starts = [[1.5, 44.5]]
targets = [[9.5, 44.5]]
[mission]
altitude = 100.0
""")
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    sc = load_scenario(tmp_path / "s.toml")
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the map of calm air warned (matplotlib's 0 / 0)
        export_mission(plan_fleet(sc), out)
    (fence,) = json.loads((out / "uav-0.plan").read_text())["geoFence"]["polygons"]
    outline = shapely.Polygon([(lo, la) for la, lo in fence["polygon"]]).exterior
    south = sc.frame.to_metric(np.array([[2.0, 45.0], [9.0, 45.0]]))
    on_edge = sc.frame.to_lonlat(0.5 * (south[0] + south[1]))  # the planner's edge
    assert outline.distance(shapely.Point(on_edge)) < 1e-6  # degrees: about 0.1 m
    chord = shapely.Point(5.5, 45.0)  # the lat/lon chord's midpoint, 0.1 deg off
    assert outline.distance(chord) > 0.05


def test_a_zone_that_only_touches_the_domains_edge_exports_no_fence(tmp_path):
    """A half-plane whose line is the domain's edge (UTM: metric, so half-planes are
    allowed) clips to a line, which blocks nothing: the export has no fence for it (it
    raised AttributeError, a traceback)."""
    utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    x0, y0 = utm.transform(9.455, 47.65)
    x1 = x0 + 1000.0
    (tmp_path / "s.toml").write_text(SWAP_TOML.split("[fleet]")[0].replace(
        'crs = "EPSG:4326"', 'crs = "EPSG:32632"').replace(
        "bounds = [[9.44, 9.47], [47.64, 47.66]]",
        f"bounds = [[{x0 - 1000.0}, {x1}], [{y0 - 800.0}, {y0 + 800.0}]]")
        + f'[[barrier]]\nkind = "halfplanes"\na = [[1.0, 0.0]]\nb = [{x1}]\n'
        + f"[fleet]\nstarts = [[{x0 - 500.0}, {y0}]]\ntargets = [[{x0 + 500.0}, {y0}]]\n"
        + "[mission]\naltitude = 50.0\n")
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    out = tmp_path / "out"
    export_mission(plan_fleet(load_scenario(tmp_path / "s.toml")), out)
    plan = json.loads((out / "uav-0.plan").read_text())
    assert plan["geoFence"]["polygons"] == []


#: Two UAVs 40 m apart at least; UAV 0 starts 13 m north-east of its node, beside a
#: 8 m x 8 m zone that its route's first roadmap edge (node -> south-east) passes.
ZONE_BESIDE_START_TOML = """
[domain]
crs = "EPSG:4326"
bounds = [[9.46799977533342, 9.472000224666582], [47.64865253323751, 47.65134746676249]]
[grid]
spacing = 20.0
radius = 52.0
[wind]
kind = "uniform"
velocity = [0.0, 0.0]
[control]
kind = "disk"
speed = 15.0
[cost]
kind = "time"
[[barrier]]
kind = "polygon"
vertices = [[9.469946511334161, 47.6498742006063], [9.470052995007414, 47.649874200606526],
            [9.470052995080204, 47.64994615372342], [9.46994651126069, 47.6499461537232]]
[fleet]
starts = [[9.469986442681376, 47.649991124432475], [9.468801794566431, 47.65062970204431]]
targets = [[9.470931482752928, 47.64973029060102], [9.46880182748081, 47.64919063970659]]
assignment = "fixed"
separation = 40
[mission]
altitude = 50.0
"""


def test_a_separated_plans_exported_legs_clear_the_zones_beside_its_ends(tmp_path):
    """The separated route flew from the exact start straight to its second node, cutting
    the corner through a zone beside the start: the exported mission's first leg crossed
    its own exclusion fence (8 m inside), exit 0. Every exported leg now clears the
    fences."""
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    (tmp_path / "s.toml").write_text(ZONE_BESIDE_START_TOML)
    sc = load_scenario(tmp_path / "s.toml")
    plan = plan_fleet(sc)
    assert plan.separated is not None
    out = tmp_path / "out"
    export_mission(plan, out)
    for uav in range(2):
        mission = json.loads((out / f"uav-{uav}.plan").read_text())
        points = [item["params"][5:3:-1] for item in mission["mission"]["items"]
                  if item["command"] == 16]
        (fence,) = mission["geoFence"]["polygons"]
        zone = shapely.Polygon([(lo, la) for la, lo in fence["polygon"]])
        assert not shapely.LineString(points).crosses(zone), uav
        assert shapely.LineString(points).intersection(zone).length < 1e-9, uav
        np.testing.assert_allclose(points[0], sc.to_scenario_coords(sc.fleet.starts[uav]),
                                   atol=DEGREE_ATOL)


def test_a_separated_route_through_a_zone_is_refused_not_exported():
    """A schedule whose leg crosses a barrier (a start whose own node lies across a zone)
    is an error naming the UAV and the leg, as a thinned path's is."""
    from types import SimpleNamespace

    from windgraph.io.mission import _timed_path
    from windgraph.model.barriers import Polygon as Zone

    wall = Zone([[0.1, -0.5], [0.2, -0.5], [0.2, 0.5], [0.1, 0.5]])
    p = small_problem(UniformWind((0.0, 0.0)), TimeCost(), (wall,))
    schedule = SimpleNamespace(waypoints=np.array([[0.35, 0.0], [0.0, 0.0], [0.0, 2.0]]),
                               arrive=np.array([0.0, 0.2, 1.0]),
                               depart=np.array([0.0, 0.2, 1.0]), cost=1.0)
    with pytest.raises(WindgraphError, match=r"uav 3: leg 0 of the separated plan's route "
                                             r"crosses a barrier"):
        _timed_path(p, 3, 0, schedule)
    schedule.waypoints = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, -2.0]])  # clear of it
    path = _timed_path(p, 3, 0, schedule)
    np.testing.assert_allclose(path.ground_speed, [5.0, 2.5])


def test_a_uav_that_starts_at_its_target_is_a_valid_geojson_line(tmp_path):
    """A separated UAV whose start is its target has one waypoint: its LineString had one
    position, which RFC 7946 (and shapely) refuse; it is now that position twice."""
    from windgraph.io.mission import export_mission
    from windgraph.planner import plan_fleet

    text = SWAP_TOML.replace("[9.455, 47.6565]]\ntargets", "[9.4551, 47.6590]]\ntargets")
    text = text.replace("[9.455, 47.6435]]\nassignment", "[9.4551, 47.6590]]\nassignment")
    (tmp_path / "s.toml").write_text(text)
    sc = load_scenario(tmp_path / "s.toml")
    assert np.array_equal(sc.fleet.starts[3], sc.fleet.targets[3])
    out = tmp_path / "out"
    export_mission(plan_fleet(sc), out)
    record = json.loads((out / "paths.geojson").read_text())
    feature = record["features"][3]
    assert feature["properties"]["waypoints"] == 1
    assert feature["properties"]["ground_speeds"] == []
    line = shapely.geometry.shape(feature["geometry"])
    assert line.length == 0.0
    np.testing.assert_allclose(line.coords[0], [9.4551, 47.659], atol=DEGREE_ATOL)

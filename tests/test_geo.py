"""Geographic scenarios: the local metric frame, longitude/latitude wind grids, GeoJSON
no-fly zones, and the projected problem against the metric one."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import EXAMPLES
from test_gridded_wind import costs_json

from windgraph import ScenarioError, load_scenario, scenario_from_dict
from windgraph.cli import main
from windgraph.io.geo import GeoFrame
from windgraph.model.barriers import Polygon

pyproj = pytest.importorskip("pyproj")  # the 'geo' extra
xr = pytest.importorskip("xarray")

#: The issue's bound: the projected problem's costs equal the metric problem's (they do
#: to 1.5e-5: the projected domain is a few millimetres larger).
PROJECTED_COST_RTOL = 5e-3
#: Longitude/latitude given back after the round trip through the frame (degrees).
DEGREE_ATOL = 1e-9
#: Zurich main station: a real place for the projected problem.
ZURICH = (8.5402, 47.3782)


def aeqd(center):
    """An azimuthal equidistant projection centred on ``center`` (lon, lat), made here."""
    lon0, lat0 = center
    crs = pyproj.CRS.from_proj4(f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +ellps=WGS84 "
                                "+units=m")
    return (pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True),
            pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True))


def lonlat_of(inverse, xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=float)
    lon, lat = inverse.transform(xy[..., 0], xy[..., 1])
    return np.stack([lon, lat], axis=-1)


def test_frame_round_trip_and_metric_bounds():
    frame = GeoFrame.create("EPSG:4326", [[8.50, 8.58], [47.36, 47.40]])
    assert frame.geographic and frame.center == pytest.approx((8.54, 47.38))
    assert "+proj=aeqd" in frame.projection and frame.to_dict()["crs"] == "EPSG:4326"
    pts = np.array([[8.51, 47.37], [8.57, 47.39], [8.54, 47.38]])
    xy = frame.to_metric(pts)
    np.testing.assert_allclose(xy[2], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(frame.to_scenario(xy), pts, atol=DEGREE_ATOL)
    # distances from the centre are exact in an azimuthal equidistant projection
    geod = pyproj.Geod(ellps="WGS84")
    _, _, dist = geod.inv(np.full(2, 8.54), np.full(2, 47.38), pts[:2, 0], pts[:2, 1])
    np.testing.assert_allclose(np.hypot(xy[:2, 0], xy[:2, 1]), dist, rtol=1e-9)
    b = frame.metric_bounds([[8.50, 8.58], [47.36, 47.40]])
    corners = frame.to_metric([[8.50, 47.36], [8.58, 47.40], [8.50, 47.40], [8.58, 47.36]])
    assert np.all(b[:, 0] <= corners.min(0) + 1e-6) and np.all(b[:, 1] >= corners.max(0) - 1e-6)
    east, north = frame.unit_vectors(pts)
    np.testing.assert_allclose(np.einsum("ij,ij->i", east, north), 0.0, atol=1e-4)


@pytest.mark.parametrize("crs, fragment", [
    ("EPSG:999999", "domain.crs: unknown CRS 'EPSG:999999'"),
    ("not a crs", "domain.crs: unknown CRS 'not a crs'"),
])
def test_unknown_crs_is_refused(crs, fragment, base_scenario):
    base_scenario["domain"]["crs"] = crs
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(base_scenario)
    assert str(exc.value).startswith(fragment)


@pytest.mark.parametrize("crs", ["EPSG:3857", "EPSG:3395"])
def test_a_mercator_crs_is_refused_where_its_metres_are_not_ground_metres(crs, base_scenario):
    """Mercator's scale factor is 1/cos(latitude) (sqrt(1 - e^2 sin^2) / cos on the
    ellipsoid): 2 at 60 N. A 2 km box there is refused, naming the factor."""
    x, y = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(10.0, 60.0)
    base_scenario["domain"] = {"crs": crs, "bounds": [[x - 1e3, x + 1e3], [y - 1e3, y + 1e3]]}
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(base_scenario)
    msg = str(exc.value)
    assert msg.startswith(f"domain.crs: CRS {crs!r} scales lengths by ") and "UTM" in msg
    factor = float(msg.split("scales lengths by ")[1].split()[0])
    lat = np.deg2rad(60.0)
    e2 = 0.0 if crs == "EPSG:3857" else 0.00669437999014  # WGS 84
    assert factor == pytest.approx(np.sqrt(1 - e2 * np.sin(lat) ** 2) / np.cos(lat), rel=1e-3)
    assert "\n" not in msg
    # at the equator the same CRS is ground metres (scale 1): accepted
    x, y = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True).transform(10.0, 0.0)
    base_scenario["domain"]["bounds"] = [[x - 1e3, x + 1e3], [y - 1e3, y + 1e3]]
    base_scenario["grid"] = {"spacing": 100.0, "radius": 250.0}
    base_scenario["wind"] = {"kind": "uniform", "velocity": [1.0, 0.0]}
    base_scenario.pop("fleet")
    base_scenario.pop("barrier")
    assert not scenario_from_dict(base_scenario).frame.geographic


def test_a_geocentric_crs_and_a_domain_outside_the_crs_are_refused(base_scenario):
    base_scenario["domain"]["crs"] = "EPSG:4978"
    with pytest.raises(ScenarioError, match=r"^domain.crs: CRS 'EPSG:4978' is a geocentric CRS; "
                                            r"windgraph needs a geographic CRS"):
        scenario_from_dict(base_scenario)
    base_scenario["domain"] = {"crs": "EPSG:32632", "bounds": [[1e8, 1e8 + 1e3], [0.0, 1e3]]}
    with pytest.raises(ScenarioError, match=r"^domain.crs: the domain \[\[100000000.0, "
                                            r"100001000.0\], \[0.0, 1000.0\]\] is outside where "
                                            r"CRS 'EPSG:32632' is defined"):
        scenario_from_dict(base_scenario)


def test_geographic_bounds_must_be_degrees(base_scenario):
    base_scenario["domain"] = {"crs": "EPSG:4326", "bounds": [[100.0, 300.0], [0.0, 10.0]]}
    with pytest.raises(ScenarioError, match=r"domain.crs: bounds .* are not \[\[lon_min"):
        scenario_from_dict(base_scenario)


def test_a_geographic_domain_too_large_for_the_local_projection_is_refused(base_scenario):
    """The azimuthal equidistant frame stretches lengths across the radial direction by
    c / sin(c) (c the angular distance from the centre; sphere): 1.0206 at 20 degrees along
    the equator, more than 1 %; 18 x 18 degrees (corners 12.7 degrees away, 1.0083) pass."""
    base_scenario["domain"] = {"crs": "EPSG:4326", "bounds": [[-20.0, 20.0], [-0.5, 0.5]]}
    base_scenario["grid"] = {"nodes": [5, 5], "radius": 2.0e6}
    base_scenario["wind"] = {"kind": "uniform", "velocity": [1.0, 0.0]}
    base_scenario.pop("fleet")
    base_scenario.pop("barrier")
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(base_scenario)
    msg = str(exc.value)
    assert msg.startswith("domain.bounds: [[-20.0, 20.0], [-0.5, 0.5]] is too large for the "
                          "local projection: it scales lengths by ") and "1500 km" in msg
    c = np.deg2rad(20.0)
    factor = float(msg.split("scales lengths by ")[1].split()[0])
    assert factor == pytest.approx(c / np.sin(c), rel=2e-3)
    base_scenario["domain"]["bounds"] = [[-9.0, 9.0], [-9.0, 9.0]]
    assert scenario_from_dict(base_scenario).frame.geographic


def test_halfplanes_are_refused_in_longitude_latitude(base_scenario):
    base_scenario["domain"] = {"crs": "EPSG:4326", "bounds": [[8.53, 8.55], [47.37, 47.39]]}
    base_scenario["grid"] = {"spacing": 50.0, "radius": 120.0}
    base_scenario["wind"] = {"kind": "uniform", "velocity": [1.0, 0.0]}
    base_scenario.pop("fleet")
    with pytest.raises(ScenarioError, match=r"barrier\[0\].kind: half-planes are not defined"):
        scenario_from_dict(base_scenario)


# --- the projected problem against the metric one ------------------------------------------
def geographic_time_s2(tmp_path: Path) -> Path:
    """examples/time_s2.toml around Zurich: bounds, starts, targets and the wedge as
    longitude/latitude, the rotation wind as a longitude/latitude NetCDF grid."""
    metric = load_scenario(EXAMPLES / "time_s2.toml")
    forward, inverse = aeqd(ZURICH)
    # a hair wider than the metric domain: its edge nodes stay inside; the radius grows
    # with the spacing (2.00004 instead of 2), so that the stencil stays the same
    half = 100.0005
    lon = lonlat_of(inverse, [[-half, 0.0], [half, 0.0]])[:, 0]
    lat = lonlat_of(inverse, [[0.0, -half], [0.0, half]])[:, 1]
    # the wind: w = omega (y, -x) in the frame, as (east, north) on a lon/lat grid
    glon = np.linspace(lon[0] - 0.0005, lon[1] + 0.0005, 161)
    glat = np.linspace(lat[0] - 0.0005, lat[1] + 0.0005, 121)
    LON, LAT = np.meshgrid(glon, glat)  # (lat, lon)
    x, y = forward.transform(LON, LAT)
    omega = metric.problem.wind.omega
    xr.Dataset({"u": (("latitude", "longitude"), omega * y, {"units": "m/s"}),
                "v": (("latitude", "longitude"), -omega * x, {"units": "m/s"})},
               coords={"longitude": glon, "latitude": glat}).to_netcdf(tmp_path / "w.nc")
    # the paper's wedge passes exactly through grid nodes, which touch it (allowed); a
    # projection error of a micrometre would put them strictly inside. Shrunk by 1 cm,
    # those nodes and the segments along its sides stay outside, as in the metric problem
    triangle = shapely.Polygon([[0.0, 60.0], [6.0, 108.0], [-6.0, 108.0]])
    inner = triangle.buffer(-0.01, join_style="mitre")
    wedge = lonlat_of(inverse, np.asarray(inner.exterior.coords)[:-1])
    starts = lonlat_of(inverse, metric.fleet.starts)
    targets = lonlat_of(inverse, metric.fleet.targets)

    def arr(a):
        return json.dumps(np.asarray(a).tolist())

    text = f"""
[domain]
crs = "EPSG:4326"
bounds = {arr([lon, lat])}
[grid]
nodes = [101, 101]
radius = {metric.problem.radius * 1.0001!r}
[wind]
kind = "grid"
file = "w.nc"
[control]
kind = "box"
umax = [10.0, 10.0]
[cost]
kind = "time"
[[barrier]]
kind = "polygon"
vertices = {arr(wedge)}
[fleet]
starts = {arr(starts)}
targets = {arr(targets)}
"""
    path = tmp_path / "zurich.toml"
    path.write_text(text)
    return path


def test_projected_problem_gives_the_metric_costs(tmp_path, capsys):
    path = geographic_time_s2(tmp_path)
    projected = costs_json(path, capsys)
    metric = costs_json(EXAMPLES / "time_s2.toml", capsys)
    assert projected["start_nodes"] == metric["start_nodes"]
    assert projected["edges"] == metric["edges"]  # the same graph, a few mm larger
    np.testing.assert_allclose(projected["costs"], metric["costs"], rtol=PROJECTED_COST_RTOL)
    # outputs come back in longitude/latitude, and the frame is named
    assert main(["plan", str(path), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    sc = load_scenario(path)
    assert record["frame"]["projection"] == sc.frame.projection
    written = np.array(sc.raw["fleet"]["starts"])
    got = np.array([row["start"] for row in record["assignment"]])
    np.testing.assert_allclose(got, written, atol=DEGREE_ATOL)


# --- GeoJSON no-fly zones ------------------------------------------------------------------
SQUARE = [[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0], [0.0, 0.0]]
HOLE = [[3.0, 3.0], [7.0, 3.0], [7.0, 7.0], [3.0, 7.0], [3.0, 3.0]]


def zones_scenario(tmp_path, features, base) -> dict:
    (tmp_path / "z.geojson").write_text(json.dumps(
        {"type": "FeatureCollection", "features": [
            {"type": "Feature", "properties": {}, "geometry": g} for g in features]}))
    base["domain"]["bounds"] = [[-5.0, 25.0], [-5.0, 15.0]]
    base["grid"]["radius"] = 4.0  # spacings 3 and 2
    base["barrier"] = [{"kind": "geojson", "file": "z.geojson"}]
    base["fleet"] = {"starts": [[-4.0, -4.0]], "targets": [[24.0, 14.0]]}
    return base


def test_polygons_with_holes_and_multipolygons(tmp_path, base_scenario):
    features = [{"type": "Polygon", "coordinates": [SQUARE, HOLE]},
                {"type": "MultiPolygon", "coordinates": [
                    [[[12, 0], [14, 0], [14, 2], [12, 0]]],
                    [[[16, 0], [18, 0], [18, 2], [16, 0]]]]}]
    sc = scenario_from_dict(zones_scenario(tmp_path, features, base_scenario),
                            base_dir=tmp_path)
    barriers = sc.problem.barriers
    assert len(barriers) == 3 and all(isinstance(b, Polygon) for b in barriers)
    assert len(barriers[0].holes) == 1 and barriers[0].to_dict()["holes"]
    inside_hole, in_ring = np.array([5.0, 5.0]), np.array([1.0, 5.0])
    assert not sc.problem.blocked(inside_hole) and sc.problem.blocked(in_ring)
    hits = barriers[0].segment_hits(np.array([[4.0, 4.0], [4.0, 4.0]]),
                                    np.array([[6.0, 6.0], [9.0, 9.0]]))
    assert hits.tolist() == [False, True]  # inside the hole; through the ring
    assert sc.problem.blocked(np.array([13.5, 0.5])) and sc.problem.blocked([17.5, 0.5])


@pytest.mark.parametrize("geometry, fragment", [
    ({"type": "LineString", "coordinates": [[0, 0], [1, 1]]}, "feature 0 is a LineString"),
    ({"type": "Point", "coordinates": [0, 0]}, "feature 0 is a Point"),
    ({"type": "Polygon", "coordinates": [[[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]},
     "feature 0: vertices do not form a simple polygon"),
])
def test_geojson_that_is_not_polygons_is_refused(tmp_path, base_scenario, geometry, fragment):
    raw = zones_scenario(tmp_path, [geometry], base_scenario)
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(raw, base_dir=tmp_path)
    assert str(exc.value).startswith("barrier[0].file: ") and fragment in str(exc.value)


def test_a_zone_containing_a_start_is_refused(tmp_path, base_scenario):
    raw = zones_scenario(tmp_path, [{"type": "Polygon", "coordinates": [SQUARE]}],
                         base_scenario)
    raw["fleet"]["starts"] = [[1.0, 1.0]]
    with pytest.raises(ScenarioError, match=r"fleet.starts\[0\]: \[1.0, 1.0\] is inside a "
                                            r"barrier \(barrier 0\)"):
        scenario_from_dict(raw, base_dir=tmp_path)


def test_geographic_zone_edges_follow_rfc7946_straight_lines(tmp_path):
    """A long zone edge is straight in longitude/latitude: the barrier follows it
    (densified), so its midpoint is on the barrier's boundary in the frame."""
    frame = GeoFrame.create("EPSG:4326", [[8.0, 9.0], [47.0, 48.0]])
    ring = [[8.1, 47.1], [8.9, 47.1], [8.9, 47.9], [8.1, 47.9], [8.1, 47.1]]
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    from windgraph.io.geojson import read_zones

    (zone,) = read_zones(tmp_path / "z.geojson", frame, np.array([[8.0, 9.0], [47.0, 48.0]]),
                         "barrier[0].file")
    mid = frame.to_metric([8.5, 47.1])  # on the southern edge, in lon/lat
    shape = shapely.Polygon(zone.vertices)
    assert shape.boundary.distance(shapely.Point(mid)) < 1.0  # metres, on a 60 km edge


def test_a_geojson_file_none_of_whose_zones_meets_the_domain_is_refused(tmp_path):
    """[latitude, longitude] vertices put a Zurich zone at 8 N, 47 E: refused. A file
    of zones of which some lie elsewhere (a region's zones) is fine: those are skipped."""
    lon, lat = ZURICH
    ring = [[lon - 0.002, lat - 0.001], [lon + 0.002, lat - 0.001], [lon + 0.002, lat + 0.001],
            [lon - 0.002, lat - 0.001]]
    swapped = [[b, a] for a, b in ring]
    bounds = [[lon - 0.01, lon + 0.01], [lat - 0.01, lat + 0.01]]
    raw = {"domain": {"crs": "EPSG:4326", "bounds": bounds},
           "grid": {"spacing": 50.0, "radius": 120.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 12.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "Polygon",
                                                    "coordinates": [swapped]}))
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(raw, base_dir=tmp_path)
    assert str(exc.value) == (f"barrier[0].file: no zone of 'z.geojson' meets the domain "
                              f"{bounds} (longitude/latitude swapped?)")
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "MultiPolygon",
                                                    "coordinates": [[swapped], [ring]]}))
    sc = scenario_from_dict(raw, base_dir=tmp_path)
    (zone,) = sc.problem.barriers  # the far one is skipped: it cannot block the domain
    assert sc.problem.blocked(sc.frame.to_metric([lon + 0.001, lat - 0.0005]))
    assert len(zone.vertices) > len(ring)  # densified along its lon/lat edges


def test_a_geojson_zone_across_the_antimeridian_is_refused(tmp_path):
    """179.5 E to 179.5 W drawn as one ring: straight in longitude/latitude (RFC 7946) its
    edges run the long way round, and the zone became its complement. Refused; the same
    zone split at 180 (RFC 7946, section 3.1.9) is read, its part in the domain kept."""
    across = [[179.5, -0.5], [-179.5, -0.5], [-179.5, 0.5], [179.5, 0.5], [179.5, -0.5]]
    raw = {"domain": {"crs": "EPSG:4326", "bounds": [[178.0, 180.0], [-1.0, 1.0]]},
           "grid": {"nodes": [11, 11], "radius": 25000.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 12.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [across]}))
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(raw, base_dir=tmp_path)
    assert str(exc.value) == ("barrier[0].file: feature 0: the zone crosses the antimeridian "
                              "(from [179.5, -0.5] to [-179.5, -0.5]), which is not "
                              "supported: split it at +-180 degrees (RFC 7946, section 3.1.9)")
    east = [[179.5, -0.5], [180.0, -0.5], [180.0, 0.5], [179.5, 0.5], [179.5, -0.5]]
    west = [[-180.0, -0.5], [-179.5, -0.5], [-179.5, 0.5], [-180.0, 0.5], [-180.0, -0.5]]
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "MultiPolygon",
                                                    "coordinates": [[east], [west]]}))
    sc = scenario_from_dict(raw, base_dir=tmp_path)
    assert sc.problem.blocked(sc.frame.to_metric([179.75, 0.0]))
    assert not sc.problem.blocked(sc.frame.to_metric([179.0, 0.0]))


def test_a_domain_across_the_antimeridian_is_refused(base_scenario):
    base_scenario["domain"] = {"crs": "EPSG:4326", "bounds": [[179.0, -179.0], [-1.0, 1.0]]}
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(base_scenario)
    assert str(exc.value) == ("domain.bounds: longitude 179 to -179: min > max (swapped?); "
                              "read as a domain across the antimeridian, it is not supported "
                              "either")
    base_scenario["domain"]["bounds"] = [[179.0, 181.0], [-1.0, 1.0]]
    with pytest.raises(ScenarioError, match=r"^domain.crs: bounds .*; a domain across the "
                                            r"antimeridian is not supported$"):
        scenario_from_dict(base_scenario)


def utm_zones_scenario(tmp_path, doc) -> dict:
    """A 1 km x 0.8 km UTM 32N (EPSG:32632) scenario around Zurich with the GeoJSON
    ``doc`` as its no-fly zones."""
    (tmp_path / "z.geojson").write_text(json.dumps(doc))
    x0, y0 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632",
                                         always_xy=True).transform(*ZURICH)
    return {
        "domain": {"crs": "EPSG:32632", "bounds": [[x0 - 500, x0 + 500], [y0 - 400, y0 + 400]]},
        "grid": {"spacing": 50.0, "radius": 120.0},
        "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
        "control": {"kind": "disk", "speed": 12.0},
        "cost": {"kind": "time"},
        "barrier": [{"kind": "geojson", "file": "z.geojson"}],
    }


def test_geojson_zones_are_wgs84_longitude_latitude_in_a_projected_scenario(tmp_path):
    """RFC 7946: a GeoJSON file is WGS 84 longitude/latitude whatever the scenario's CRS;
    in a UTM scenario its zone lies where pyproj puts those degrees in UTM metres."""
    lon, lat = ZURICH
    ring = [[lon - 0.002, lat - 0.001], [lon + 0.002, lat - 0.001], [lon + 0.002, lat + 0.001],
            [lon - 0.002, lat + 0.001], [lon - 0.002, lat - 0.001]]
    raw = utm_zones_scenario(tmp_path, {"type": "Polygon", "coordinates": [ring]})
    (zone,) = scenario_from_dict(raw, base_dir=tmp_path).problem.barriers
    utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    expected = shapely.Polygon(np.stack(utm.transform(*np.array(ring).T), axis=-1))
    got = shapely.Polygon(zone.vertices)
    assert got.area == pytest.approx(expected.area, rel=1e-6)  # about 300 m x 220 m
    # its edges are straight in degrees, so bow by a millimetre from the UTM chords
    assert got.symmetric_difference(expected).area < 1e-4 * expected.area
    # a legacy 'crs' member naming WGS 84 is fine; one naming another CRS is refused
    doc = {"type": "Polygon", "coordinates": [ring],
           "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:OGC:1.3:CRS84"}}}
    assert len(scenario_from_dict(utm_zones_scenario(tmp_path, doc),
                                  base_dir=tmp_path).problem.barriers) == 1
    doc["crs"]["properties"]["name"] = "urn:ogc:def:crs:EPSG::32633"
    with pytest.raises(ScenarioError, match=r"^barrier\[0\].file: the file's 'crs' member names "
                                            r"'urn:ogc:def:crs:EPSG::32633', neither WGS 84 "
                                            r"longitude/latitude \(RFC 7946\) nor the "
                                            r"scenario's EPSG:32632"):
        scenario_from_dict(utm_zones_scenario(tmp_path, doc), base_dir=tmp_path)
    # a legacy member naming the scenario's own CRS: the positions are its metres
    utm_ring = np.stack(utm.transform(*np.array(ring).T), axis=-1).tolist()
    doc = {"type": "Polygon", "coordinates": [utm_ring],
           "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32632"}}}
    (own,) = scenario_from_dict(utm_zones_scenario(tmp_path, doc),
                                base_dir=tmp_path).problem.barriers
    assert shapely.Polygon(own.vertices).symmetric_difference(expected).area < 1e-9 * (
        expected.area)
    # UTM metres in the file are not degrees
    metres = np.stack(utm.transform(*np.array(ring).T), axis=-1).tolist()
    raw = utm_zones_scenario(tmp_path, {"type": "Polygon", "coordinates": [metres]})
    with pytest.raises(ScenarioError, match=r"^barrier\[0\].file: feature 0: position \[.*\] is "
                                            r"not \[longitude, latitude\] in degrees"):
        scenario_from_dict(raw, base_dir=tmp_path)


# --- the map's data, and a projected (UTM) scenario ----------------------------------------
def test_mission_map_shows_the_files_wind_in_east_north_components():
    from windgraph.io.mission import MissionMap

    sc = load_scenario(EXAMPLES / "mission" / "mission.toml")
    m = MissionMap.compute(sc, ())
    assert m.geographic
    lon, lat = m.lattice[..., 0], m.lattice[..., 1]
    b = np.array(sc.raw["domain"]["bounds"])
    assert lon.min() >= b[0, 0] - 1e-3 and lat.max() <= b[1, 1] + 1e-3
    # the file's own components at those places, interpolated by xarray
    ds = xr.load_dataset(EXAMPLES / "mission" / "wind.nc").sel(time="2026-12-15T12:00")
    where = {"longitude": xr.DataArray(lon.ravel()), "latitude": xr.DataArray(lat.ravel())}
    u = ds.u10.interp(where).values.reshape(lon.shape)
    v = ds.v10.interp(where).values.reshape(lon.shape)
    # resampled at half the data spacing, bilinear of bilinear: a few cm/s at most
    np.testing.assert_allclose(m.wind[..., 0], u, atol=0.05)
    np.testing.assert_allclose(m.wind[..., 1], v, atol=0.05)
    assert len(m.zones) == 2 and len(m.margins) == 2 and m.starts.shape == (4, 2)


def test_a_projected_crs_is_used_as_it_is_and_exports_latitude_longitude(tmp_path, capsys):
    utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    x0, y0 = utm.transform(*ZURICH)
    raw = {
        "domain": {"crs": "EPSG:32632", "bounds": [[x0 - 500, x0 + 500], [y0 - 400, y0 + 400]]},
        "grid": {"spacing": 50.0, "radius": 120.0},
        "wind": {"kind": "uniform", "velocity": [3.0, -1.0]},
        "control": {"kind": "disk", "speed": 12.0},
        "cost": {"kind": "time"},
        "barrier": [{"kind": "circle", "center": [x0, y0], "radius": 150.0}],
        "fleet": {"starts": [[x0 - 450, y0]], "targets": [[x0 + 450, y0 + 10]]},
        "mission": {"altitude": 60.0},
    }
    sc = scenario_from_dict(raw)
    assert not sc.frame.geographic and sc.frame.projection == "EPSG:32632"
    np.testing.assert_array_equal(sc.fleet.starts, raw["fleet"]["starts"])  # as they are
    path = tmp_path / "utm.toml"
    path.write_text("\n".join(
        f"[{k}]\n" + "\n".join(f"{kk} = {json.dumps(vv)}" for kk, vv in v.items())
        for k, v in raw.items() if k != "barrier")
        + '\n[[barrier]]\nkind = "circle"\n'
        f"center = {json.dumps(raw['barrier'][0]['center'])}\nradius = 150.0\n")
    assert main(["plan", str(path), "--export", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    plan = json.loads((tmp_path / "out" / "uav-0.plan").read_text())
    back = pyproj.Transformer.from_crs("EPSG:32632", "EPSG:4326", always_xy=True)
    lon, lat = back.transform(x0 - 450, y0)
    np.testing.assert_allclose(plan["mission"]["items"][0]["params"][4:6], [lat, lon],
                               atol=1e-9)
    (circle,) = plan["geoFence"]["circles"]
    assert circle["circle"]["radius"] == 150.0 and circle["inclusion"] is False
    np.testing.assert_allclose(circle["circle"]["center"], ZURICH[::-1], atol=1e-9)


def test_barriers_grown_by_the_clearance(base_scenario):
    from windgraph import Circle, HalfPlanes

    wedge = HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [60.0, 60.0])
    g = wedge.grown(2.0)
    n = np.array([-8.0, 1.0]) / np.hypot(8.0, 1.0)
    on_side = np.array([0.0, 60.0]) + 7.5 * np.array([n[1], -n[0]])  # on the left side
    assert g.contains(on_side - 1.9 * n) and not g.contains(on_side - 2.1 * n)
    assert Circle((1.0, 2.0), 3.0).grown(0.5).radius == 3.5
    base_scenario["mission"] = {"altitude": 50.0, "clearance": 1.5}
    sc = scenario_from_dict(base_scenario)
    assert sc.problem.barriers[0].b.tolist() == pytest.approx(
        (np.array([6.0, 6.0]) - 1.5 * np.hypot(8.0, 1.0)).tolist())
    assert sc.no_fly_zones[0].b.tolist() == [6.0, 6.0]
    base_scenario["mission"]["clearance"] = -1.0
    with pytest.raises(ScenarioError, match=r"mission\.clearance: must be >= 0"):
        scenario_from_dict(base_scenario)


def test_a_scenario_without_a_crs_reads_a_geojson_crs_member_as_it_did(tmp_path):
    """Without a CRS a GeoJSON file's positions are used as they are, whatever its legacy
    ``crs`` member says (it was refused once lon/lat checks came in)."""
    doc = {"type": "Polygon", "coordinates": [[[-2, -2], [2, -2], [2, 2], [-2, 2], [-2, -2]]],
           "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::32632"}}}
    (tmp_path / "z.geojson").write_text(json.dumps(doc))
    raw = {"domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
           "grid": {"nodes": [11, 11], "radius": 3.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 1.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    (zone,) = scenario_from_dict(raw, base_dir=tmp_path).problem.barriers
    assert shapely.Polygon(zone.vertices).area == pytest.approx(16.0)


def test_a_polar_ring_along_the_pole_is_not_an_antimeridian_crossing(tmp_path):
    """Antarctica's outline runs along the south pole from (180, -90) to (-180, -90): that
    step is the bottom edge of its polygon in longitude/latitude, not a crossing; a file
    holding it and a zone in the domain is read."""
    coast = [[float(x), -65.0] for x in range(-180, 181, 30)]  # west to east
    antarctica = [*coast, [180.0, -90.0], [-180.0, -90.0], coast[0]]
    lon, lat = ZURICH
    local = [[lon - 0.001, lat - 0.001], [lon + 0.001, lat - 0.001],
             [lon + 0.001, lat + 0.001], [lon - 0.001, lat + 0.001], [lon - 0.001, lat - 0.001]]
    doc = {"type": "MultiPolygon", "coordinates": [[antarctica], [local]]}
    (tmp_path / "z.geojson").write_text(json.dumps(doc))
    raw = {"domain": {"crs": "EPSG:4326",
                      "bounds": [[lon - 0.01, lon + 0.01], [lat - 0.005, lat + 0.005]]},
           "grid": {"spacing": 100.0, "radius": 250.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 12.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    sc = scenario_from_dict(raw, base_dir=tmp_path)
    assert sc.problem.blocked(sc.frame.to_metric([lon, lat]))
    assert not sc.problem.blocked(sc.frame.to_metric([lon + 0.005, lat]))


@pytest.mark.parametrize("bounds,ring", [
    # across the antimeridian from the domain, 600 m away
    ([[-179.99, -179.9], [60.0, 60.05]],
     [[179.995, 60.01], [179.999, 60.01], [179.999, 60.04], [179.995, 60.04]]),
    # across the north pole, 1.7 km away
    ([[0.0, 10.0], [89.8, 89.99]],
     [[175.0, 89.995], [179.0, 89.995], [179.0, 89.998], [175.0, 89.998]]),
    # 4990 m south of an equatorial domain (a degree of latitude is 110.6 km there)
    ([[10.0, 10.01], [0.0, 0.01]],
     [[10.0, -0.0452], [10.01, -0.0452], [10.01, -0.0460], [10.0, -0.0460]]),
])
def test_a_zone_near_the_domain_is_never_skipped(tmp_path, bounds, ring):
    """A GeoJSON zone within [mission] clearance of the domain blocks what the same ring
    as a polygon barrier blocks (never skipped as far: across the antimeridian, across a
    pole, or where a degree of latitude is shortest)."""
    (tmp_path / "z.geojson").write_text(json.dumps(
        {"type": "Polygon", "coordinates": [[*ring, ring[0]]]}))
    span = max(b[1] - b[0] for b in bounds)
    raw = {"domain": {"crs": "EPSG:4326", "bounds": bounds},
           "grid": {"nodes": [21, 21], "radius": 3000.0 * span / 0.01},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 12.0}, "cost": {"kind": "time"},
           "mission": {"altitude": 50.0, "clearance": 5000.0},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    gj = scenario_from_dict(raw, base_dir=tmp_path)
    raw["barrier"] = [{"kind": "polygon", "vertices": ring}]
    poly = scenario_from_dict(raw, base_dir=tmp_path)
    nodes = gj.problem.grid.coordinates()
    blocked = gj.problem.blocked(nodes)
    assert blocked.any()
    np.testing.assert_array_equal(blocked, poly.problem.blocked(nodes))


def test_a_crs_member_naming_the_scenarios_geographic_crs_is_still_checked(tmp_path):
    """A file in the scenario's own geographic CRS (EPSG:4269) is still degrees: a ring
    across the antimeridian is refused as in EPSG:4326 (it blocked the wrong half)."""
    doc = {"type": "Polygon",
           "coordinates": [[[179.0, 60.0], [-179.0, 60.0], [-179.0, 60.5], [179.0, 60.5],
                            [179.0, 60.0]]],
           "crs": {"type": "name", "properties": {"name": "EPSG:4269"}}}
    (tmp_path / "z.geojson").write_text(json.dumps(doc))
    raw = {"domain": {"crs": "EPSG:4269", "bounds": [[178.5, 179.9], [60.0, 60.5]]},
           "grid": {"nodes": [11, 11], "radius": 20000.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 12.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    with pytest.raises(ScenarioError, match="crosses the antimeridian"):
        scenario_from_dict(raw, base_dir=tmp_path)


def test_east_and_north_at_a_pole_are_the_limits_along_the_meridian():
    """At lat = +-90 the directions are those just off the pole along the point's
    meridian: finite unit vectors, east perpendicular to north (they were 0 / 0, NaN with
    RuntimeWarnings, for a domain touching a pole)."""
    from windgraph.io.geo import GeoFrame

    frame = GeoFrame.create("EPSG:4326", [[0.0, 10.0], [89.8, 90.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        east, north = frame.unit_vectors(np.array([[5.0, 90.0], [5.0, 89.99999]]))
    np.testing.assert_allclose(np.linalg.norm(east, axis=-1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(north, axis=-1), 1.0)
    assert abs(float(east[0] @ north[0])) < 1e-6
    np.testing.assert_allclose(east[0], east[1], atol=1e-4)
    np.testing.assert_allclose(north[0], north[1], atol=1e-4)
    south = GeoFrame.create("EPSG:4326", [[0.0, 10.0], [-90.0, -89.8]])
    east, north = south.unit_vectors(np.array([[5.0, -90.0]]))
    assert np.all(np.isfinite(east)) and np.all(np.isfinite(north))


def test_a_crs_member_of_another_form_is_refused_saying_so(tmp_path):
    """A 'link' crs member (no properties.name) is refused saying it names no CRS (the
    message said it named None)."""
    lon, lat = ZURICH
    ring = [[lon - 0.002, lat - 0.001], [lon + 0.002, lat - 0.001], [lon + 0.002, lat + 0.001],
            [lon - 0.002, lat - 0.001]]
    doc = {"type": "Polygon", "coordinates": [ring],
           "crs": {"type": "link", "properties": {"href": "http://example.com/crs"}}}
    with pytest.raises(ScenarioError, match=r"the file's 'crs' member names no CRS \(a 'name' "
                                            r"member with properties.name is expected\), "
                                            r"neither WGS 84"):
        scenario_from_dict(utm_zones_scenario(tmp_path, doc), base_dir=tmp_path)


def test_a_zone_reaching_a_pole_near_the_domain_is_kept_where_it_can_block(tmp_path):
    """Antarctica's outline (along the south pole) off whose coast the domain lies: its
    pole vertices meet in one point of the metric frame, so the whole zone cannot be
    projected (it was refused as not a simple polygon); its part near the domain is the
    barrier, and it blocks the shore side only."""
    lons = np.linspace(180.0, -180.0, 361)
    coast = [[float(x), -70.0 + 0.5 * np.sin(np.deg2rad(3 * x))] for x in lons]
    ring = [*coast, [-180.0, -90.0], [180.0, -90.0], coast[0]]
    (tmp_path / "z.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [ring]}))
    raw = {"domain": {"crs": "EPSG:4326", "bounds": [[166.0, 167.0], [-69.9, -69.4]]},
           "grid": {"spacing": 2000.0, "radius": 5000.0},
           "wind": {"kind": "uniform", "velocity": [0.0, 0.0]},
           "control": {"kind": "disk", "speed": 15.0}, "cost": {"kind": "time"},
           "barrier": [{"kind": "geojson", "file": "z.geojson"}]}
    sc = scenario_from_dict(raw, base_dir=tmp_path)
    shore = -70.0 + 0.5 * np.sin(np.deg2rad(3 * 166.5))  # -69.675
    assert sc.problem.blocked(sc.frame.to_metric([166.5, shore - 0.1]))
    assert not sc.problem.blocked(sc.frame.to_metric([166.5, shore + 0.1]))


def test_a_targets_file_is_read_in_the_scenario_s_coordinates(tmp_path, capsys):
    """roadmap --targets FILE of a geographic scenario took its longitudes and latitudes
    for metres of the local frame: every row was refused as outside, or snapped wrong."""
    scenario = load_scenario(EXAMPLES / "mission" / "mission.toml")
    lonlat = scenario.to_scenario_coords(scenario.fleet.targets)
    (tmp_path / "t.csv").write_text("".join(f"{float(x)!r},{float(y)!r}\n" for x, y in lonlat))
    out = tmp_path / "r.npz"
    assert main(["roadmap", str(EXAMPLES / "mission" / "mission.toml"), "--targets",
                 str(tmp_path / "t.csv"), "--out", str(out), "--quiet"]) == 0
    from windgraph import Roadmap

    expected = np.unique(scenario.problem.grid.nearest_node(scenario.fleet.targets))
    np.testing.assert_array_equal(Roadmap.load(out).roots, expected)
    (tmp_path / "far.csv").write_text("9.6,47.65\n")
    assert main(["roadmap", str(EXAMPLES / "mission" / "mission.toml"), "--targets",
                 str(tmp_path / "far.csv"), "--out", str(tmp_path / "f.npz")]) == 2
    err = capsys.readouterr().err
    assert "row 0 (9.6, 47.65) is outside the domain [[9.44, 9.5], [47.64, 47.67]]" in err


def ed50_scenario(tmp_path, zone_center_wgs84, half=0.0003) -> dict:
    """A 4.5 km geographic scenario in ED50 (EPSG:4230) with one square GeoJSON zone
    (WGS 84, as RFC 7946 says) of +-``half`` degrees around ``zone_center_wgs84``."""
    lon, lat = zone_center_wgs84
    ring = [[lon - half, lat - half], [lon + half, lat - half], [lon + half, lat + half],
            [lon - half, lat + half], [lon - half, lat - half]]
    (tmp_path / "z.geojson").write_text(json.dumps(
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon",
                                                           "coordinates": [ring]}}))
    return {"domain": {"crs": "EPSG:4230", "bounds": [[9.44, 9.50], [47.63, 47.67]]},
            "grid": {"nodes": [31, 31], "radius": 400.0},
            "wind": {"kind": "uniform", "velocity": [1.0, 0.0]},
            "control": {"kind": "disk", "speed": 15.0}, "cost": {"kind": "time"},
            "barrier": [{"kind": "geojson", "file": "z.geojson"}],
            "fleet": {"starts": [[9.445, 47.635]], "targets": [[9.495, 47.665]]}}


def test_a_geographic_crs_on_another_datum_takes_geojson_and_exports_in_wgs84(tmp_path):
    """In an ED50 scenario the GeoJSON zones (WGS 84) were read as ED50 positions and the
    exported positions (QGroundControl: WGS 84) were ED50 numbers: both about 110 m off
    here, exit 0. The zone must be where it is, relative to the scenario's positions."""
    here = (9.47, 47.65)  # WGS 84
    ed50 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:4230", always_xy=True)
    q = np.array(ed50.transform(*here))  # the same place in ED50 numbers
    assert np.hypot(*((q - here) * [75_000, 111_000])) > 80  # ED50 is ~100 m off here
    sc = scenario_from_dict(ed50_scenario(tmp_path, here), base_dir=tmp_path)
    frame = sc.frame
    assert sc.problem.blocked(frame.to_metric(q))  # the zone covers the place
    np.testing.assert_allclose(frame.to_lonlat(frame.to_metric(q)), here, atol=2e-5)
    np.testing.assert_allclose(frame.to_scenario(frame.to_metric(q)), q, atol=DEGREE_ATOL)
    np.testing.assert_allclose(frame.from_lonlat(here), frame.to_metric(q), atol=2.0)
    raw = ed50_scenario(tmp_path, here)
    raw["fleet"]["starts"] = [q.tolist()]
    with pytest.raises(ScenarioError, match=r"fleet\.starts\[0\]: .* is inside a barrier"):
        scenario_from_dict(raw, base_dir=tmp_path)


def test_a_geographic_crs_not_in_degrees_from_greenwich_is_refused(tmp_path):
    """EPSG:4807 (NTF Paris) is in grads from the Paris meridian: positions written in
    degrees were read as grads, the domain put 530 km from where it was written (exit 0)."""
    raw = ed50_scenario(tmp_path, (9.47, 47.65))
    raw["domain"]["crs"] = "EPSG:4807"
    with pytest.raises(ScenarioError, match=re.escape(
            "domain.crs: geographic CRS 'EPSG:4807' has axis units ['grad']; windgraph's "
            "longitude/latitude are degrees from Greenwich")):
        scenario_from_dict(raw, base_dir=tmp_path)


@pytest.mark.parametrize(("units", "refused"), [
    ("degrees_east", False), ("degree_E", False), ("degrees", False),
    ("degrees_west", True), ("radians", True)])
def test_a_longitude_coordinate_in_other_units_is_refused(tmp_path, units, refused):
    """CF names a longitude's units degrees_east (or degree_E, ...): one in degrees_west or
    radians was read as degrees east, the wind put on the other side of the meridian or
    at a 57th of its place."""
    path = geographic_time_s2(tmp_path)
    with xr.open_dataset(tmp_path / "w.nc") as ds:
        ds = ds.load()
    ds["longitude"].attrs["units"] = units
    ds["latitude"].attrs["units"] = "degrees_north"
    ds.to_netcdf(tmp_path / "w2.nc")
    (tmp_path / "w2.nc").replace(tmp_path / "w.nc")
    if refused:
        with pytest.raises(ScenarioError, match=rf"coordinate 'longitude' has units "
                                                rf"'{units}'; expected one of"):
            load_scenario(path)
    else:
        scenario = load_scenario(path)
        (tmp_path / "plain").mkdir()
        plain = load_scenario(geographic_time_s2(tmp_path / "plain"))
        points = np.array([[0.0, 0.0], [50.0, -30.0]])
        np.testing.assert_array_equal(scenario.problem.wind(points),
                                      plain.problem.wind(points))


def test_a_longitude_latitude_wind_in_a_projected_scenario_is_refused_by_name(tmp_path):
    """A projected scenario has a CRS: the error said to set one."""
    utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    x0, y0 = utm.transform(*ZURICH)
    lon = np.linspace(ZURICH[0] - 0.05, ZURICH[0] + 0.05, 11)
    lat = np.linspace(ZURICH[1] - 0.05, ZURICH[1] + 0.05, 11)
    xr.Dataset({"u": (("latitude", "longitude"), np.ones((11, 11)), {"units": "m/s"}),
                "v": (("latitude", "longitude"), np.zeros((11, 11)), {"units": "m/s"})},
               coords={"longitude": lon, "latitude": lat}).to_netcdf(tmp_path / "w.nc")
    (tmp_path / "s.toml").write_text(f"""
[domain]
crs = "EPSG:32632"
bounds = [[{x0 - 500}, {x0 + 500}], [{y0 - 400}, {y0 + 400}]]
[grid]
spacing = 50.0
radius = 120.0
[wind]
kind = "grid"
file = "w.nc"
[control]
kind = "disk"
speed = 12.0
[cost]
kind = "time"
""")
    with pytest.raises(ScenarioError, match=r"^wind.file: the wind grid is in longitude/"
                                            r"latitude but the scenario's CRS 'EPSG:32632' "
                                            r"is projected"):
        load_scenario(tmp_path / "s.toml")

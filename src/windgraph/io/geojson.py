"""No-fly zones from GeoJSON (``[[barrier]] kind = "geojson"``).

Every ``Polygon`` and ``MultiPolygon`` feature of the file (a FeatureCollection, a
single Feature, or a bare geometry) becomes one open barrier per polygon, holes
included. In a scenario with a CRS (geographic or projected) the file's positions are
WGS 84 longitude and latitude, as RFC 7946 says they always are, and are transformed
into the scenario's frame (:meth:`~windgraph.io.geo.GeoFrame.from_lonlat`); a legacy
``crs`` member naming the scenario's own CRS means the positions are in it, one naming
another CRS is refused. In a scenario without one they are used as they are. An edge of
a GeoJSON polygon is straight in longitude/latitude (RFC 7946, section 3.1.1); it is
densified there before the vertices are projected into the metric frame, so the barrier
follows it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import shapely
from numpy.typing import NDArray

from ..errors import ScenarioError, WindgraphError
from ..model.barriers import Polygon, polygon_parts
from .geo import GeoFrame
from .optional import require

#: Geometry types that make no-fly zones.
ZONE_TYPES = ("Polygon", "MultiPolygon")
#: Zones farther than ``[mission] clearance`` plus this many degrees from a domain in
#: degrees are skipped (they cannot block it); and the fewest metres in a degree of
#: latitude (at the equator), so the margin in degrees is never short.
NEAR_PAD_DEGREES = 0.5
METRES_PER_DEGREE_MIN = 110_574.0
#: Densify polygon edges in scenario coordinates to this fraction of the domain's extent.
DENSIFY_FRACTION = 1e-3


def _geometries(doc, key: str) -> list[tuple[int, dict]]:
    if not isinstance(doc, dict) or "type" not in doc:
        raise ScenarioError(key, "not a GeoJSON object (no 'type')")
    kind = doc["type"]
    if kind == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list):
            raise ScenarioError(key, "a FeatureCollection needs a list of 'features'")
        out = []
        for i, f in enumerate(features):
            geom = f.get("geometry") if isinstance(f, dict) else None
            if not isinstance(geom, dict):
                raise ScenarioError(key, f"feature {i} has no geometry")
            out.append((i, geom))
        return out
    if kind == "Feature":
        geom = doc.get("geometry")
        if not isinstance(geom, dict):
            raise ScenarioError(key, "the feature has no geometry")
        return [(0, geom)]
    return [(0, doc)]


def _positions_in_scenario_crs(doc, frame: GeoFrame, key: str) -> bool:
    """Whether the file's positions are in the scenario's CRS rather than WGS 84
    longitude/latitude: a legacy (pre-RFC 7946) ``crs`` member naming the scenario's CRS
    says so; one naming WGS 84 lon/lat, or none, says lon/lat; any other is refused."""
    member = doc.get("crs") if isinstance(doc, dict) else None
    if member is None:
        return False
    props = member.get("properties") if isinstance(member, dict) else None
    name = props.get("name") if isinstance(props, dict) else None
    pyproj = require("pyproj", "a GeoJSON 'crs' member")
    try:
        named = pyproj.CRS.from_user_input(name) if isinstance(name, str) else None
    except pyproj.exceptions.CRSError:
        named = None
    if named is not None and named.equals("OGC:CRS84", ignore_axis_order=True):
        return False
    if named is not None and named.equals(frame.crs, ignore_axis_order=True):
        return True
    names = (f"names {name!r}" if isinstance(name, str) else
             "names no CRS (a 'name' member with properties.name is expected)")
    raise ScenarioError(key, f"the file's 'crs' member {names}, neither WGS 84 "
                             f"longitude/latitude (RFC 7946) nor the scenario's {frame.crs}: "
                             "reproject the file (e.g. ogr2ogr -t_srs EPSG:4326)")


def _check_lonlat(ring: NDArray[np.float64], key: str, feature: int) -> None:
    """Refuse a ring (V, 2) whose positions are not longitude/latitude in degrees, or
    that crosses the antimeridian (a longitude step of more than 180 degrees)."""
    bad = (np.abs(ring[:, 0]) > 180.0) | (np.abs(ring[:, 1]) > 90.0)
    if bad.any():
        raise ScenarioError(key, f"feature {feature}: position {ring[bad][0].tolist()} is not "
                                 "[longitude, latitude] in degrees (GeoJSON is WGS 84 "
                                 "longitude/latitude, RFC 7946, whatever the scenario's CRS)")
    # a step of more than 180 degrees of longitude crosses the antimeridian, unless it
    # runs along a pole (one point: Antarctica's outline goes from (180, -90) to
    # (-180, -90), the bottom edge of its polygon in longitude/latitude)
    head, tail = ring[:-1], ring[1:]
    at_pole = (np.abs(head[:, 1]) == 90.0) & (tail[:, 1] == head[:, 1])
    jumps = np.flatnonzero((np.abs(tail[:, 0] - head[:, 0]) > 180.0) & ~at_pole)
    if jumps.size:
        a, b = ring[jumps[0]], ring[jumps[0] + 1]
        raise ScenarioError(key, f"feature {feature}: the zone crosses the antimeridian "
                                 f"(from {a.tolist()} to {b.tolist()}), which is not "
                                 "supported: split it at +-180 degrees (RFC 7946, "
                                 "section 3.1.9)")


def read_zones(path: Path, frame: GeoFrame | None, bounds: NDArray[np.float64],
               key: str, margin: float = 0.0) -> list[Polygon]:
    """The no-fly zones of a GeoJSON file as barriers in the metric frame.

    Parameters
    ----------
    path : Path
        The GeoJSON file.
    frame : GeoFrame or None
        The scenario's frame (positions are then WGS 84 longitude/latitude); ``None`` for
        a scenario without a CRS (positions used as they are).
    bounds : ndarray, shape (2, 2)
        The domain in scenario coordinates (sets the densification step).
    key : str
        The scenario key for error messages (``barrier[0].file``).
    margin : float
        Metres (``[mission] clearance``): a zone that stays farther than this (and more,
        :func:`_near_region`) from the domain cannot block it and is skipped before it is
        densified and projected (a file of the world's zones is read fast).

    Returns
    -------
    list of Polygon
        Empty when every zone of the file was skipped so.
    """
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(key, f"cannot read GeoJSON file {os.fspath(path)!r}: "
                                 "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(key, f"cannot read GeoJSON file {os.fspath(path)!r}: "
                                 f"{exc}") from None
    # with a CRS, positions are WGS 84 lon/lat (or, a legacy crs member says, its own)
    lonlat = frame is not None and not _positions_in_scenario_crs(doc, frame, key)
    # in degrees: lon/lat, or the scenario's own geographic CRS
    degrees = lonlat or (frame is not None and frame.geographic)
    box = np.asarray(bounds, dtype=float)
    if lonlat and frame is not None and not frame.geographic:  # the extent in degrees
        corners = frame.to_lonlat(np.stack(np.meshgrid(*box), axis=-1).reshape(-1, 2))
        box = np.stack([corners.min(axis=0), corners.max(axis=0)], axis=-1)
    step = DENSIFY_FRACTION * float(np.max(box[:, 1] - box[:, 0]))
    near = _near_region(_domain_box(frame, bounds, degrees), margin, degrees)
    zones: list[Polygon] = []
    far = 0
    for i, geom in _geometries(doc, key):
        kind = geom.get("type")
        if kind not in ZONE_TYPES:
            raise ScenarioError(key, f"feature {i} is a {kind}; a no-fly zone must be a "
                                     f"Polygon or MultiPolygon")
        try:
            shape = shapely.from_geojson(json.dumps(geom))
        except shapely.errors.GEOSException as exc:
            raise ScenarioError(key, f"feature {i}: invalid {kind}: {exc}") from None
        parts = list(shape.geoms) if isinstance(shape, shapely.MultiPolygon) else [shape]
        for part in parts:
            if not part.is_valid:  # checked before densifying, which may mend it
                raise ScenarioError(key, f"feature {i}: vertices do not form a simple polygon "
                                         f"({shapely.is_valid_reason(part)})")
            if degrees:
                for ring in (part.exterior, *part.interiors):
                    _check_lonlat(np.asarray(ring.coords)[:, :2], key, i)
            if not part.intersects(near):
                far += 1
                continue

            def barrier(piece) -> Polygon:
                dense = shapely.segmentize(piece, step)
                rings = [np.asarray(dense.exterior.coords)[:-1, :2]]
                rings += [np.asarray(h.coords)[:-1, :2] for h in dense.interiors]
                if frame is not None:
                    rings = [frame.from_lonlat(r) if lonlat else frame.to_metric(r)
                             for r in rings]
                return Polygon.create(rings[0], tuple(rings[1:]))

            try:
                zones.append(barrier(part))
            except WindgraphError as exc:
                if frame is None:  # no projection to blame: the file's own polygon
                    raise ScenarioError(key, f"feature {i}: {exc}") from None
                # a zone too large for the frame (one reaching a pole, whose vertices there
                # meet in one point; a continent in a UTM zone's CRS) is kept where it can
                # block the domain: its part in the near region
                try:
                    zones.extend(barrier(p) for p in polygon_parts(part.intersection(near)))
                except WindgraphError:
                    raise ScenarioError(key, f"feature {i}: {exc}") from None
    if not zones and not far:
        raise ScenarioError(key, f"{os.fspath(path)!r} has no Polygon or MultiPolygon feature")
    return zones


def _domain_box(frame: GeoFrame | None, bounds: NDArray[np.float64], degrees: bool
                ) -> NDArray[np.float64]:
    """The box (2, 2) holding the metric domain (the projected bounding box of the
    scenario's ``bounds``) in the file's coordinates: degrees when ``degrees`` (its edges
    sampled), else the scenario's."""
    b = np.asarray(bounds, dtype=float)
    if not degrees or frame is None:
        return b
    metric = frame.metric_bounds(b) if frame.geographic else b
    t = np.linspace(0.0, 1.0, 9)[:, None]
    lo, hi = metric[:, 0], metric[:, 1]
    edges = np.concatenate([lo + t * (hi - lo) * [1, 0], lo + t * (hi - lo) * [0, 1],
                            hi - t * (hi - lo) * [1, 0], hi - t * (hi - lo) * [0, 1]])
    ll = frame.to_lonlat(edges)
    if frame.geographic:
        ll = np.concatenate([ll, np.stack(np.meshgrid(*b), axis=-1).reshape(-1, 2)])
    return np.stack([ll.min(axis=0), ll.max(axis=0)], axis=-1)


def _near_region(box: NDArray[np.float64], margin: float, degrees: bool):
    """Where a zone must reach to block the domain: the box (2, 2) grown by ``margin``
    metres and more, as a shapely geometry; a zone that does not meet it is skipped.

    In degrees the growth is generous: :data:`NEAR_PAD_DEGREES` of latitude beyond the
    margin (at :data:`METRES_PER_DEGREE_MIN`), the same in longitude over the cosine of
    the box's poleward latitude, every longitude once it comes within a degree of a
    pole, and the box repeated 360 degrees east and west (a zone across the
    antimeridian from the domain). Elsewhere, the margin plus 1 % of the box's extent.
    """
    if not degrees:
        pad = float(margin) + 0.01 * float(np.max(box[:, 1] - box[:, 0]))
        return shapely.box(box[0, 0] - pad, box[1, 0] - pad, box[0, 1] + pad,
                           box[1, 1] + pad)
    pad_lat = float(margin) / METRES_PER_DEGREE_MIN + NEAR_PAD_DEGREES
    south, north = box[1, 0] - pad_lat, box[1, 1] + pad_lat
    poleward = max(abs(south), abs(north))
    if poleward >= 89.0:
        west, east = -180.0, 180.0
    else:
        pad_lon = pad_lat / np.cos(np.deg2rad(poleward))
        west, east = box[0, 0] - pad_lon, box[0, 1] + pad_lon
    return shapely.union_all([shapely.box(west + shift, south, east + shift, north)
                              for shift in (-360.0, 0.0, 360.0)])

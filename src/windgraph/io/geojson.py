"""No-fly zones from GeoJSON (``[[barrier]] kind = "geojson"``).

Every ``Polygon`` and ``MultiPolygon`` feature of the file (a FeatureCollection, a single
Feature, or a bare geometry) becomes one open barrier per polygon, holes included. In a
scenario with a CRS (geographic or projected) the file's positions are WGS 84 longitude
and latitude, as RFC 7946 says they always are, and are transformed into the scenario's
frame (:meth:`~windgraph.io.geo.GeoFrame.from_lonlat`); a legacy ``crs`` member naming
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
from ..model.barriers import Polygon
from .geo import GeoFrame
from .optional import require

#: Geometry types that make no-fly zones.
ZONE_TYPES = ("Polygon", "MultiPolygon")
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


def _check_crs_member(doc, key: str) -> None:
    """Refuse a legacy (pre-RFC 7946) ``crs`` member naming anything but WGS 84 lon/lat."""
    member = doc.get("crs") if isinstance(doc, dict) else None
    if member is None:
        return
    props = member.get("properties") if isinstance(member, dict) else None
    name = props.get("name") if isinstance(props, dict) else None
    pyproj = require("pyproj", "a GeoJSON 'crs' member")
    try:
        ok = isinstance(name, str) and pyproj.CRS.from_user_input(name).equals(
            "OGC:CRS84", ignore_axis_order=True)
    except pyproj.exceptions.CRSError:
        ok = False
    if not ok:
        raise ScenarioError(key, f"the file's 'crs' member names {name!r}; GeoJSON zones "
                                 "must be WGS 84 longitude/latitude (RFC 7946): reproject "
                                 "the file (e.g. ogr2ogr -t_srs EPSG:4326)")


def _check_lonlat(ring: NDArray[np.float64], key: str, feature: int) -> None:
    """Refuse a ring (V, 2) whose positions are not longitude/latitude in degrees, or
    that crosses the antimeridian (a longitude step of more than 180 degrees)."""
    bad = (np.abs(ring[:, 0]) > 180.0) | (np.abs(ring[:, 1]) > 90.0)
    if bad.any():
        raise ScenarioError(key, f"feature {feature}: position {ring[bad][0].tolist()} is not "
                                 "[longitude, latitude] in degrees (GeoJSON is WGS 84 "
                                 "longitude/latitude, RFC 7946, whatever the scenario's CRS)")
    jumps = np.flatnonzero(np.abs(np.diff(ring[:, 0])) > 180.0)
    if jumps.size:
        a, b = ring[jumps[0]], ring[jumps[0] + 1]
        raise ScenarioError(key, f"feature {feature}: the zone crosses the antimeridian "
                                 f"(from {a.tolist()} to {b.tolist()}), which is not "
                                 "supported: split it at +-180 degrees (RFC 7946, "
                                 "section 3.1.9)")


def read_zones(path: Path, frame: GeoFrame | None, bounds: NDArray[np.float64],
               key: str) -> list[Polygon]:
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
    """
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ScenarioError(key, f"cannot read GeoJSON file {os.fspath(path)!r}: "
                                 "no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ScenarioError(key, f"cannot read GeoJSON file {os.fspath(path)!r}: "
                                 f"{exc}") from None
    _check_crs_member(doc, key)
    box = np.asarray(bounds, dtype=float)
    if frame is not None and not frame.geographic:  # the domain's extent in degrees
        corners = frame.to_lonlat(np.stack(np.meshgrid(*box), axis=-1).reshape(-1, 2))
        box = np.stack([corners.min(axis=0), corners.max(axis=0)], axis=-1)
    step = DENSIFY_FRACTION * float(np.max(box[:, 1] - box[:, 0]))
    zones: list[Polygon] = []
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
            if frame is not None:
                for ring in (part.exterior, *part.interiors):
                    _check_lonlat(np.asarray(ring.coords)[:, :2], key, i)
            dense = shapely.segmentize(part, step)
            rings = [np.asarray(dense.exterior.coords)[:-1, :2]]
            rings += [np.asarray(h.coords)[:-1, :2] for h in dense.interiors]
            if frame is not None:
                rings = [frame.from_lonlat(r) for r in rings]
            try:
                zones.append(Polygon.create(rings[0], tuple(rings[1:])))
            except WindgraphError as exc:
                raise ScenarioError(key, f"feature {i}: {exc}") from None
    if not zones:
        raise ScenarioError(key, f"{os.fspath(path)!r} has no Polygon or MultiPolygon feature")
    return zones

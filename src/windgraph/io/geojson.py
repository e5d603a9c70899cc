"""No-fly zones from GeoJSON (``[[barrier]] kind = "geojson"``).

Every ``Polygon`` and ``MultiPolygon`` feature of the file (a FeatureCollection, a single
Feature, or a bare geometry) becomes one open barrier per polygon, holes included. The
file's positions are in the scenario's CRS (RFC 7946 GeoJSON is longitude/latitude, so a
geographic scenario reads standard files as they are). An edge of a GeoJSON polygon is
straight in those coordinates (RFC 7946, section 3.1.1); it is densified there before the
vertices are projected into the metric frame, so the barrier follows it.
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


def read_zones(path: Path, frame: GeoFrame | None, bounds: NDArray[np.float64],
               key: str) -> list[Polygon]:
    """The no-fly zones of a GeoJSON file as barriers in the metric frame.

    Parameters
    ----------
    path : Path
        The GeoJSON file.
    frame : GeoFrame or None
        The scenario's frame; ``None`` for a metric scenario (positions used as they are).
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
    step = DENSIFY_FRACTION * float(np.max(bounds[:, 1] - bounds[:, 0]))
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
            dense = shapely.segmentize(part, step)
            rings = [np.asarray(dense.exterior.coords)[:-1, :2]]
            rings += [np.asarray(h.coords)[:-1, :2] for h in dense.interiors]
            if frame is not None:
                rings = [frame.to_metric(r) for r in rings]
            try:
                zones.append(Polygon.create(rings[0], tuple(rings[1:])))
            except WindgraphError as exc:
                raise ScenarioError(key, f"feature {i}: {exc}") from None
    if not zones:
        raise ScenarioError(key, f"{os.fspath(path)!r} has no Polygon or MultiPolygon feature")
    return zones

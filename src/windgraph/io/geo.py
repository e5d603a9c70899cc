"""Geographic coordinates: the local metric frame a geographic scenario is solved in.

A scenario with ``[domain] crs = "EPSG:4326"`` (any geographic CRS pyproj knows) gives its
positions as ``[longitude, latitude]`` in degrees. windgraph solves it in a local metric
projection, an **azimuthal equidistant** projection (``+proj=aeqd``, WGS 84 ellipsoid)
centred on the middle of the domain's bounds: distances from the centre are exact and the
scale error over a domain of a few tens of kilometres is below 1e-5. It grows as the
square of the distance from the centre (``c / sin c - 1`` across the radial direction,
``c`` the angular distance): a domain where it exceeds :data:`MAX_SCALE_ERROR` anywhere
(farther than about 1500 km from its centre) is refused. The domain is the projected
bounding box of the bounds (:meth:`GeoFrame.metric_bounds`). Every position
windgraph writes is given back in the scenario's coordinates (:meth:`GeoFrame.to_scenario`).

A *projected* CRS in metres (a UTM zone, ``EPSG:32632``...) is used as it is: its
coordinates are already metric, :class:`GeoFrame` is then the identity. Its metres must be
ground metres over the domain: a CRS whose point scale factor (pyproj's ``get_factors``,
Tissot's largest and smallest scale) differs from 1 by more than :data:`MAX_SCALE_ERROR`
at the domain's corners, edge midpoints or centre is refused (Web Mercator ``EPSG:3857``
scales lengths by 2 at 60 N); so is a CRS that is neither geographic nor projected (a
geocentric one such as ``EPSG:4978``).

pyproj is imported lazily (the ``geo`` extra).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ScenarioError, WindgraphError
from .optional import require

#: Largest relative scale error of the metric frame anywhere in the domain (1 %).
MAX_SCALE_ERROR = 0.01


def _pyproj():
    return require("pyproj", "geographic coordinates ([domain] crs)")


def is_geographic(crs: str) -> bool:
    """Whether ``crs`` names a geographic CRS (``False`` for an unknown one)."""
    pyproj = _pyproj()
    try:
        return bool(pyproj.CRS.from_user_input(crs).is_geographic)
    except pyproj.exceptions.CRSError:
        return False


def _transformed(transformer: Any, positions: ArrayLike) -> NDArray[np.float64]:
    """``positions`` (..., 2) through a pyproj ``Transformer`` (``None``: a copy), (..., 2)."""
    p = np.asarray(positions, dtype=float)
    if transformer is None:
        return p.copy()
    a, b = transformer.transform(p[..., 0], p[..., 1])
    return np.stack([np.asarray(a, float), np.asarray(b, float)], axis=-1)


def _outline(box: NDArray[np.float64]) -> NDArray[np.float64]:
    """The corners, edge midpoints and centre of ``box`` (2, 2), (9, 2)."""
    x, y = np.meshgrid(np.linspace(box[0, 0], box[0, 1], 3),
                       np.linspace(box[1, 0], box[1, 1], 3))
    return np.stack([x.ravel(), y.ravel()], axis=-1)


def _worst_scale(projection: Any, lonlat: NDArray[np.float64]) -> tuple[float, int]:
    """The point scale factor of ``projection`` farthest from 1 over the points ``lonlat``
    (P, 2), and the index of its point (a non-finite factor counts as the farthest).

    The factors are Tissot's semi-axes (pyproj's ``Proj.get_factors``): the largest and
    the smallest scale in any direction at each point.
    """
    f = _pyproj().Proj(projection).get_factors(lonlat[:, 0], lonlat[:, 1])
    k = np.stack([np.asarray(f.tissot_semimajor, float), np.asarray(f.tissot_semiminor, float)])
    err = np.where(np.isfinite(k), np.abs(k - 1.0), np.inf)
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    return float(k[worst]), int(worst[1])


def _is_wgs84(source: Any) -> bool:
    """Whether the geographic CRS ``source`` is on the WGS 84 datum (its ensemble)."""
    datum = source.datum
    return datum is not None and "World Geodetic System 1984" in datum.name


@dataclass(frozen=True, eq=False)
class GeoFrame:
    """The map between a scenario's coordinates and the metric frame it is solved in.

    Attributes
    ----------
    crs : str
        The scenario's CRS as written (``"EPSG:4326"``).
    projection : str
        The metric CRS the problem is solved in, as a PROJ string (or the scenario CRS).
    geographic : bool
        Whether scenario positions are (longitude, latitude) in degrees.
    center : tuple of float
        ``(lon, lat)`` of the projection's centre (geographic CRS only).
    """

    crs: str
    projection: str
    geographic: bool
    center: tuple[float, float] = (0.0, 0.0)
    _forward: Any = field(default=None, repr=False)
    _inverse: Any = field(default=None, repr=False)
    #: metric frame <-> WGS 84 lon/lat, where the scenario's datum is another (else None)
    _to_wgs84: Any = field(default=None, repr=False)
    _from_wgs84: Any = field(default=None, repr=False)

    @classmethod
    def create(cls, crs: str, bounds: ArrayLike) -> GeoFrame:
        """The frame of a scenario in ``crs`` whose domain is ``bounds`` (2, 2) in it.

        Raises
        ------
        WindgraphError
            Unknown CRS, a CRS neither geographic nor projected, a projected CRS not in
            metres or whose scale factor over the domain is off 1 by more than
            :data:`MAX_SCALE_ERROR`, or geographic bounds outside [-180, 180] x [-90, 90].
        """
        pyproj = _pyproj()
        try:
            source = pyproj.CRS.from_user_input(crs)
        except pyproj.exceptions.CRSError as exc:
            raise WindgraphError(f"unknown CRS {crs!r} ({exc})") from None
        b = np.asarray(bounds, dtype=float)
        if source.is_geographic:
            if not (np.all(np.abs(b[0]) <= 180.0) and np.all(np.abs(b[1]) <= 90.0)):
                across = ("; a domain across the antimeridian is not supported"
                          if np.any(np.abs(b[0]) > 180.0) else "")
                raise WindgraphError(
                    f"bounds {b.tolist()} are not [[lon_min, lon_max], [lat_min, lat_max]] "
                    "in degrees (longitude within [-180, 180], latitude within [-90, 90])"
                    f"{across}")
            # positions are degrees from Greenwich (GeoJSON zones and mission files are
            # WGS 84 degrees): a CRS in grads or with another prime meridian would read
            # them as something else
            angle_units = sorted({ax.unit_name for ax in source.axis_info[:2]})
            meridian = source.prime_meridian
            if angle_units != ["degree"] or meridian is None or meridian.longitude != 0.0:
                what = (f"axis units {angle_units}" if angle_units != ["degree"] else
                        f"the prime meridian {meridian.name if meridian else None!r}")
                raise WindgraphError(
                    f"geographic CRS {crs!r} has {what}; windgraph's longitude/latitude are "
                    "degrees from Greenwich (use EPSG:4326 or the CRS's degree variant)")
            lon0, lat0 = float(b[0].mean()), float(b[1].mean())
            datum, aoi, to_wgs84, from_wgs84 = "+ellps=WGS84", None, None, None
            if not _is_wgs84(source):  # another datum (ED50, NAD27...): the frame is on
                # WGS 84's (GeoJSON zones and missions are WGS 84), and PROJ shifts between
                # them; with +ellps=WGS84 alone it takes the frame's datum as unknown and
                # shifts nothing (zones ~110 m off in ED50)
                aoi = pyproj.aoi.AreaOfInterest(float(b[0].min()), float(b[1].min()),
                                                float(b[0].max()), float(b[1].max()))
                lon0, lat0 = (float(c) for c in pyproj.Transformer.from_crs(
                    source, "EPSG:4326", always_xy=True, area_of_interest=aoi
                ).transform(lon0, lat0))
                datum = "+datum=WGS84"
            proj = (f"+proj=aeqd +lat_0={lat0:.10g} +lon_0={lon0:.10g} +x_0=0 +y_0=0 "
                    f"{datum} +units=m +no_defs")
            target = pyproj.CRS.from_proj4(proj)
            fwd = pyproj.Transformer.from_crs(source, target, always_xy=True,
                                              area_of_interest=aoi)
            inv = pyproj.Transformer.from_crs(target, source, always_xy=True,
                                              area_of_interest=aoi)
            if aoi is not None:
                to_wgs84 = pyproj.Transformer.from_crs(target, "EPSG:4326", always_xy=True)
                from_wgs84 = pyproj.Transformer.from_crs("EPSG:4326", target, always_xy=True)
            frame = cls(crs, proj, True, (lon0, lat0), fwd, inv, to_wgs84, from_wgs84)
            # the grid covers the projected bounding box: its corners are the farthest
            lonlat = np.concatenate([_outline(b), frame.to_scenario(_outline(
                frame.metric_bounds(b)))])
            k, i = _worst_scale(proj, lonlat)
            if not abs(k - 1.0) <= MAX_SCALE_ERROR:
                where = ("" if i < 9 else "the projected domain's corner ") + str(
                    np.round(lonlat[i], 4).tolist())
                raise ScenarioError(
                    "domain.bounds", f"{b.tolist()} is too large for the local projection: "
                    f"it scales lengths by {k:.5g} at {where}, more "
                    f"than {100 * MAX_SCALE_ERROR:g} % off; a geographic domain must lie "
                    "within about 1500 km of its centre (split the mission)")
            return frame
        if not source.is_projected:
            kind = source.type_name.lower().replace("crs", "CRS")
            raise WindgraphError(
                f"CRS {crs!r} is a {kind}; windgraph needs a geographic CRS (degrees, e.g. "
                "EPSG:4326) or a projected one in metres (e.g. a UTM zone)")
        units = {ax.unit_name for ax in source.axis_info}
        if not units <= {"metre", "meter"}:
            raise WindgraphError(
                f"CRS {crs!r} has axis units {sorted(units)}; windgraph needs a geographic "
                "CRS (degrees) or a projected one in metres")
        try:
            to_geodetic = pyproj.Transformer.from_crs(source, source.geodetic_crs,
                                                      always_xy=True)
            lonlat = _transformed(to_geodetic, _outline(b))
            k, i = _worst_scale(source, lonlat)
        except (pyproj.exceptions.CRSError, pyproj.exceptions.ProjError) as exc:
            raise WindgraphError(f"cannot compute the scale of CRS {crs!r} over the domain "
                                 f"({exc})") from None
        if not np.all(np.isfinite(lonlat)):
            raise WindgraphError(f"the domain {b.tolist()} is outside where CRS {crs!r} is "
                                 "defined (no longitude/latitude at its corners)")
        if not abs(k - 1.0) <= MAX_SCALE_ERROR:
            where = np.round(lonlat[i], 4).tolist()
            raise WindgraphError(
                f"CRS {crs!r} scales lengths by {k:.5g} at {where} (lon, lat) in the domain, "
                f"more than {100 * MAX_SCALE_ERROR:g} % off ground metres; use the UTM zone "
                "of the domain or EPSG:4326 (longitude/latitude)")
        return cls(crs, crs, False)

    # --- transforms ---------------------------------------------------------------------
    def to_metric(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Scenario coordinates (..., 2) to the metric frame (..., 2), metres."""
        return _transformed(self._forward if self.geographic else None, positions)

    def to_scenario(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Metric positions (..., 2) back to the scenario's coordinates (..., 2)."""
        return _transformed(self._inverse if self.geographic else None, positions)

    def to_lonlat(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Metric positions (..., 2) to WGS 84 (longitude, latitude) in degrees."""
        if self.geographic:
            if self._to_wgs84 is not None:  # another datum than WGS 84
                return _transformed(self._to_wgs84, positions)
            return self.to_scenario(positions)
        to_wgs84 = _pyproj().Transformer.from_crs(self.crs, "EPSG:4326", always_xy=True)
        return _transformed(to_wgs84, positions)

    def from_lonlat(self, lonlat: ArrayLike) -> NDArray[np.float64]:
        """WGS 84 (longitude, latitude) in degrees (..., 2) to the metric frame (..., 2);
        the inverse of :meth:`to_lonlat` (GeoJSON positions, RFC 7946)."""
        if self.geographic:
            if self._from_wgs84 is not None:  # another datum than WGS 84
                return _transformed(self._from_wgs84, lonlat)
            return self.to_metric(lonlat)
        from_wgs84 = _pyproj().Transformer.from_crs("EPSG:4326", self.crs, always_xy=True)
        return _transformed(from_wgs84, lonlat)

    def metric_bounds(self, bounds: ArrayLike) -> NDArray[np.float64]:
        """The metric bounding box (2, 2) of the scenario-coordinate box ``bounds`` (2, 2),
        its edges densified (pyproj's ``transform_bounds``)."""
        b = np.asarray(bounds, dtype=float)
        if not self.geographic:
            return b.copy()
        x0, y0, x1, y1 = self._forward.transform_bounds(b[0, 0], b[1, 0], b[0, 1], b[1, 1],
                                                        densify_pts=101)
        return np.array([[x0, x1], [y0, y1]], dtype=float)

    def unit_vectors(self, lonlat: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Metric directions of local east and north at geographic points (..., 2).

        Returns ``(east, north)``, each of shape (..., 2), unit vectors in the metric
        frame (finite differences of the projection over 1e-6 degrees, taken 1e-5 degrees
        off a pole, where east is the limit along the point's meridian); used to turn
        (eastward, northward) wind components into the frame's (x1, x2) components.
        """
        q = np.array(lonlat, dtype=float)
        eps = 1e-6
        # at a pole east is the limit along its meridian: the differences are taken just
        # off it (a step past 90 degrees, or along a parallel of zero length, is undefined)
        q[..., 1] = np.clip(q[..., 1], -90.0 + 10 * eps, 90.0 - 10 * eps)
        here = self.to_metric(q)
        east = self.to_metric(q + np.array([eps, 0.0])) - here
        north = self.to_metric(q + np.array([0.0, eps])) - here
        east /= np.linalg.norm(east, axis=-1, keepdims=True)
        north /= np.linalg.norm(north, axis=-1, keepdims=True)
        return east, north

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"crs": self.crs, "projection": self.projection}
        if self.geographic:
            d["center"] = list(self.center)
        return d

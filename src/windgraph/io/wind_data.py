"""Reading gridded wind data (``[wind] kind = "grid"``): NetCDF through xarray, or ``.npz``.

A file holds two wind components on a grid of nodes: variables named by the scenario
(``u``/``v`` by default; ``u10``/``v10`` in ERA5-like files) over either

* ``x`` and ``y`` in metres (the scenario's metric frame), or
* ``longitude`` and ``latitude`` (or ``lon``/``lat``) in degrees; the scenario must then
  be geographic (``[domain] crs``), and the components are eastward and northward.

A ``time`` dimension picks the time nearest to ``[wind] time`` (ISO 8601; one with a UTC
offset is converted to UTC, one without is the file's, CF files are UTC), which must lie
within the file's times (in either order) or beyond them by at most the file's step there
(a file of one time: within :data:`SINGLE_TIME_WINDOW` of it); any other extra dimension
must have length 1. Coordinates may run either way (a decreasing latitude is reversed)
but must be strictly monotonic. A ``units`` attribute on a component must be one of
:data:`SPEED_UNITS` (knots and km/h are converted to m/s); on ``x``/``y``, metres or
kilometres. A ``.npz`` file holds arrays ``x``, ``y`` (or ``longitude``, ``latitude``) and
the components with shape ``(len(y), len(x))``, the NetCDF order, and optionally a string
``units`` for both components.

Geographic data are resampled once onto a regular metric grid over the domain, at half
the data's resolution or finer (bilinear in longitude/latitude, then each vector turned from
east/north into the frame's axes), so that every engine, compiled or not, interpolates one
regular metric grid.
"""

from __future__ import annotations

import datetime
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ScenarioError
from ..model.gridded import GridWind
from .geo import GeoFrame
from .optional import require

#: Accepted ``units`` of a wind component, and the factor to m/s.
SPEED_UNITS: dict[str, float] = {
    **dict.fromkeys(("m/s", "m s-1", "m s^-1", "m s**-1", "m.s-1", "ms-1", "m/sec",
                     "meter/second", "metre/second", "meters/second", "metres/second",
                     "meter second-1", "metre second-1", "meters per second",
                     "metres per second"), 1.0),
    **dict.fromkeys(("knots", "knot", "kt", "kts", "kn"), 1852.0 / 3600.0),
    **dict.fromkeys(("km/h", "km h-1", "km.h-1", "kmh", "kph", "km/hr", "kilometers per hour",
                     "kilometres per hour"), 1000.0 / 3600.0),
}
#: Accepted ``units`` of metric coordinates, and the factor to metres.
LENGTH_UNITS: dict[str, float] = {
    **dict.fromkeys(("m", "metre", "meter", "metres", "meters"), 1.0),
    **dict.fromkeys(("km", "kilometre", "kilometer", "kilometres", "kilometers"), 1000.0),
}
#: The units a longitude (latitude) coordinate may have (CF, section 4.1, and plain
#: degrees): others (``degrees_west``, ``radians``) would be read as degrees east (north).
LONGITUDE_UNITS: dict[str, float] = dict.fromkeys(
    ("degrees_east", "degree_east", "degrees_e", "degree_e", "degreese", "degreee",
     "degrees", "degree"), 1.0)
LATITUDE_UNITS: dict[str, float] = dict.fromkeys(
    ("degrees_north", "degree_north", "degrees_n", "degree_n", "degreesn", "degreen",
     "degrees", "degree"), 1.0)
METRIC_AXES = ("x", "y")
GEOGRAPHIC_AXES = (("longitude", "latitude"), ("lon", "lat"))
#: Most nodes per axis of a resampled geographic grid.
MAX_RESAMPLED_NODES = 2001


def _xarray():
    return require("xarray", "gridded wind ([wind] kind = \"grid\")")


#: Dataset attribute naming the arrays of a ``.npz`` file that are not 2-D components.
_NPZ_OTHERS = "windgraph_npz_other_arrays"


def _one_line(exc: BaseException, limit: int = 300) -> str:
    """A library's error message on one line (xarray's name links on lines of their own,
    numpy's print arrays over many), at most ``limit`` characters."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def open_wind_dataset(path: Path, key: str):
    """The file as an :class:`xarray.Dataset` (NetCDF, or ``.npz`` arrays)."""
    xr = _xarray()
    if not path.is_file():
        raise ScenarioError(key, f"cannot read wind data file {os.fspath(path)!r}: "
                                 "no such file")
    if path.suffix.lower() == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise ScenarioError(key, f"cannot read {os.fspath(path)!r}: "
                                     f"{_one_line(exc)}") from None
        axes = next((a for a in (METRIC_AXES, *GEOGRAPHIC_AXES) if set(a) <= set(arrays)),
                    None)
        if axes is None:
            raise ScenarioError(key, f"{os.fspath(path)!r} has arrays {sorted(arrays)}; "
                                     "expected x, y (metres) or longitude, latitude")
        xa, ya = axes
        coords = {xa: np.asarray(arrays.pop(xa)), ya: np.asarray(arrays.pop(ya))}
        for name, axis in coords.items():
            if axis.ndim != 1:
                raise ScenarioError(key, f"{os.fspath(path)!r}: array {name!r} has shape "
                                         f"{axis.shape}; a coordinate is a 1-D array")
        units = arrays.pop("units", None)
        attrs = {} if units is None else {"units": str(units)}
        data = {}
        others = []  # arrays that cannot be components, named should one be asked for
        for name, arr in arrays.items():
            arr = np.asarray(arr)
            if arr.ndim == 2:
                data[name] = ((ya, xa), arr, attrs)
            else:
                others.append(f"{name} {arr.shape}")
        try:
            ds = xr.Dataset(data, coords={k: (k, v) for k, v in coords.items()})
            if others:
                ds.attrs[_NPZ_OTHERS] = ", ".join(others)
            return ds
        except ValueError as exc:
            raise ScenarioError(key, f"{os.fspath(path)!r}: {_one_line(exc)}") from None
    try:
        return xr.open_dataset(path)
    except (OSError, ValueError) as exc:
        raise ScenarioError(key, f"cannot read wind data file {os.fspath(path)!r}: "
                                 f"{_one_line(exc)}") from None


def _axes_of(var, key: str, name: str) -> tuple[str, str, bool]:
    dims = set(var.dims)
    if set(METRIC_AXES) <= dims:
        return "x", "y", False
    for lon, lat in GEOGRAPHIC_AXES:
        if {lon, lat} <= dims:
            return lon, lat, True
    raise ScenarioError(key, f"variable {name!r} has dimensions {list(var.dims)}; expected "
                             "x and y (metres) or longitude and latitude (degrees)")


#: A file of one time stands for this long either side of it (weather analyses are
#: hourly); a ``[wind] time`` farther away is refused.
SINGLE_TIME_WINDOW = np.timedelta64(1, "h")


#: Names of a time dimension: CF's ``time``, and ``valid_time`` of ERA5 files from the
#: Copernicus Climate Data Store (since 2024).
TIME_DIMS = ("time", "valid_time")


def _select_time(var, time: str | None, key: str, name: str):
    tdim = next((d for d in TIME_DIMS if d in var.dims), None)
    scalar = next((c for c in TIME_DIMS if c in var.coords and var[c].ndim == 0), None)
    if tdim is None and scalar is not None:  # one time, as a scalar coordinate
        var, tdim = var.expand_dims(scalar), scalar
    if tdim is None:
        if time is not None:
            raise ScenarioError(f"{key}.time", f"variable {name!r} has no time dimension")
        return var, None
    times = var[tdim].values
    if time is None:
        if len(times) != 1:
            raise ScenarioError(f"{key}.time", f"variable {name!r} has {len(times)} times "
                                               f"({times[0]} to {times[-1]}); choose one")
        return var.isel({tdim: 0}), times[0]
    wanted = _parse_time(time, f"{key}.time")
    if not np.issubdtype(times.dtype, np.datetime64):
        raise ScenarioError(f"{key}.time", f"the time axis of {name!r} is not a date "
                                           f"({times.dtype})")
    # within the file's times (in either order), or beyond the first or last by at most
    # the step there; a file of one time stands for SINGLE_TIME_WINDOW either side of it
    missing = np.flatnonzero(np.isnat(times))
    if missing.size:
        raise ScenarioError(f"{key}.time", f"the time axis of {name!r} has a missing time "
                                           f"(NaT) at index {int(missing[0])}")
    ordered = np.sort(times)
    repeated = np.flatnonzero(np.diff(ordered) == np.timedelta64(0))
    if repeated.size:
        raise ScenarioError(f"{key}.time", f"the time axis of {name!r} repeats "
                                           f"{_iso(ordered[repeated[0]])}")
    before = ordered[1] - ordered[0] if len(times) > 1 else SINGLE_TIME_WINDOW
    after = ordered[-1] - ordered[-2] if len(times) > 1 else before
    if wanted < ordered[0] - before or wanted > ordered[-1] + after:
        span = (_iso(ordered[0]) if len(times) == 1 else
                f"{_iso(ordered[0])} to {_iso(ordered[-1])}")
        step = before if wanted < ordered[0] else after
        what = "its time step" if len(times) > 1 else "the window of a file of one time"
        raise ScenarioError(f"{key}.time", f"{time!r} is outside the times of {name!r} "
                                           f"({span}) by more than {what} "
                                           f"({step / np.timedelta64(1, 's'):g} s)")
    k = int(np.argmin(np.abs(times - wanted)))
    return var.isel({tdim: k}), times[k]


def _iso(t) -> str:
    """A file time in ISO 8601, to the second, or finer where it has a fraction."""
    return str(np.datetime_as_string(t, unit="s" if t == t.astype("datetime64[s]")
                                     else "auto"))


def _parse_time(time: str, key: str) -> np.datetime64:
    """An ISO 8601 date and time; one with a UTC offset (``+05:00``, ``Z``) in UTC."""
    try:
        when = datetime.datetime.fromisoformat(time)
    except ValueError:
        if re.fullmatch(r"\d{4}(-\d{2})?", time.strip()):  # a year or a month, "2026-12"
            return np.datetime64(time.strip())
        raise ScenarioError(key, f"cannot read {time!r} as a date and time "
                                 "(ISO 8601, e.g. 2026-12-15T12:00)") from None
    if when.tzinfo is not None:
        when = when.astimezone(datetime.UTC).replace(tzinfo=None)
    return np.datetime64(when)


def _factor(attrs: Mapping, table: dict[str, float], key: str, what: str) -> float:
    units = attrs.get("units")
    if units is None:
        return 1.0
    factor = table.get(str(units).strip().lower())
    if factor is None:
        raise ScenarioError(key, f"{what} has units {units!r}; expected one of "
                                 f"{', '.join(sorted(set(table)))}")
    return factor


#: netCDF's default fill values (netcdf.h ``NC_FILL_*``), by the stored type: a value never
#: written holds it, and with no ``_FillValue`` attribute it marks a missing value (NUG);
#: xarray leaves it as a number (9.97e36 m/s). Bytes have no default fill check.
NC_DEFAULT_FILL = {"i2": -32767, "u2": 65535, "i4": -2147483647, "u4": 4294967295,
                   "i8": -9223372036854775806, "u8": 18446744073709551614,
                   "f4": 9.969209968386869e36, "f8": 9.969209968386869e36}


def _masked(var, name: str, var_key: str):
    """The component as float64 with every missing value NaN: xarray masks
    ``_FillValue`` and ``missing_value``; this adds CF's ``valid_min``, ``valid_max`` and
    ``valid_range`` (in packed units where they have the packed type) and, without a
    ``_FillValue``, netCDF's default fill of the stored type."""
    values = var.astype(float)
    enc = var.encoding
    stored = np.dtype(enc.get("dtype", var.dtype))
    scale, offset = float(enc.get("scale_factor", 1.0)), float(enc.get("add_offset", 0.0))
    packed = "scale_factor" in enc or "add_offset" in enc

    attrs = var.attrs

    def unpacked(attr: str, size: int) -> NDArray[np.float64]:
        b = np.ravel(attrs[attr])
        if b.dtype.kind not in "iuf" or b.size != size or not np.all(np.isfinite(b)):
            raise ScenarioError(var_key, f"variable {name!r} has {attr} {b.tolist()}; "
                                         f"expected {'one number' if size == 1 else 'two numbers'}")
        # CF: valid_* of the packed type are packed values; of the unpacked type, unpacked
        return b * scale + offset if packed and b.dtype.kind in "iu" else b.astype(float)

    lo, hi = -np.inf, np.inf
    if "valid_range" in attrs:
        r = unpacked("valid_range", 2)
        lo, hi = float(min(r)), float(max(r))
    if "valid_min" in attrs:
        lo = float(unpacked("valid_min", 1)[0])
    if "valid_max" in attrs:
        hi = float(unpacked("valid_max", 1)[0])
    if ("source" in enc and "_FillValue" not in enc and "missing_value" not in enc
            and stored.str[1:] in NC_DEFAULT_FILL):
        fill = np.asarray(NC_DEFAULT_FILL[stored.str[1:]], dtype=stored).astype(float)
        values = values.where(values != fill * scale + offset)
    if lo > -np.inf or hi < np.inf:
        values = values.where((values >= lo) & (values <= hi) | values.isnull())
    return values


def _component(ds, name: str, time: str | None, key: str, var_key: str):
    if name not in ds.data_vars:
        others = ds.attrs.get(_NPZ_OTHERS)
        hint = ("" if others is None else f"; a .npz file's components are 2-D arrays "
                f"(len(y), len(x)), and it has {others} (a time axis needs NetCDF)")
        raise ScenarioError(var_key, f"no variable {name!r} in the wind file (variables: "
                                     f"{', '.join(sorted(map(str, ds.data_vars))) or 'none'})"
                                     f"{hint}")
    var = ds[name]
    xa, ya, geographic = _axes_of(var, var_key, name)
    var, when = _select_time(var, time, key, name)
    extra = [d for d in var.dims if d not in (xa, ya)]
    for d in extra:
        if var.sizes[d] != 1:
            raise ScenarioError(var_key, f"variable {name!r} has an extra dimension {d!r} of "
                                         f"length {var.sizes[d]}; only {xa}, {ya} and time "
                                         "may vary")
    var = var.isel({d: 0 for d in extra})
    for axis_name in (xa, ya):
        # a dimension without a coordinate variable has no positions: xarray would number
        # its nodes 0, 1, 2... and those numbers would be taken for degrees or metres
        if axis_name not in var.coords:
            raise ScenarioError(var_key, f"dimension {axis_name!r} of {name!r} has no "
                                         f"coordinate variable (no {axis_name} values in "
                                         "the file)")
        if var[axis_name].dtype.kind not in "iuf":
            raise ScenarioError(var_key, f"coordinate {axis_name!r} of {name!r} is not "
                                         f"numeric ({var[axis_name].dtype})")
    if var.dtype.kind not in "iuf":
        raise ScenarioError(var_key, f"variable {name!r} is not numeric ({var.dtype})")
    factor = _factor(var.attrs, SPEED_UNITS, var_key, f"variable {name!r}")
    x = np.asarray(var[xa].values, dtype=float)
    y = np.asarray(var[ya].values, dtype=float)
    values = _masked(var, name, var_key).transpose(xa, ya).values * factor  # (nx, ny)
    if not geographic:
        x = x * _factor(var[xa].attrs, LENGTH_UNITS, var_key, "coordinate x")
        y = y * _factor(var[ya].attrs, LENGTH_UNITS, var_key, "coordinate y")
    else:  # degrees east and north, or refused
        _factor(var[xa].attrs, LONGITUDE_UNITS, var_key, f"coordinate {xa!r}")
        _factor(var[ya].attrs, LATITUDE_UNITS, var_key, f"coordinate {ya!r}")
    for axis_name, axis in ((xa, x), (ya, y)):
        steps = np.diff(axis)
        if len(axis) < 2:
            raise ScenarioError(var_key, f"coordinate {axis_name!r} of {name!r} has "
                                         f"{len(axis)} value(s); a wind grid needs at least "
                                         "2 along each axis")
        if not (np.all(steps > 0) or np.all(steps < 0)):
            raise ScenarioError(var_key, f"coordinate {axis_name!r} of {name!r} is not strictly "
                                         "monotonic (each step must have the same sign)")
    if x[1] < x[0]:
        x, values = x[::-1], values[::-1]
    if y[1] < y[0]:
        y, values = y[::-1], values[:, ::-1]
    return x, y, values, geographic, when


def read_grid_wind(
    table: Mapping[str, Any],
    base_dir: Path,
    frame: GeoFrame | None,
    domain: NDArray[np.float64],
    key: str = "wind",
) -> GridWind:
    """The gridded wind of a validated ``[wind]`` table, checked over the metric ``domain``.

    Parameters
    ----------
    table : mapping
        ``kind = "grid"``, ``file``, optional ``u``, ``v``, ``time``.
    base_dir : Path
        The scenario file's folder; ``file`` is relative to it.
    frame : GeoFrame or None
        The scenario's frame (geographic data need a geographic one).
    domain : ndarray, shape (2, 2)
        The metric domain the wind must cover without NaN.
    """
    path = base_dir / str(table["file"])
    u_name, v_name = str(table.get("u", "u")), str(table.get("v", "v"))
    time = table.get("time")
    ds = open_wind_dataset(path, f"{key}.file")
    try:
        x, y, u, geo_u, when = _component(ds, u_name, time, key, f"{key}.u")
        x2, y2, v, geo_v, _ = _component(ds, v_name, time, key, f"{key}.v")
    finally:
        ds.close()
    if geo_u != geo_v or not (np.array_equal(x, x2) and np.array_equal(y, y2)):
        raise ScenarioError(f"{key}.v", f"{u_name!r} and {v_name!r} are not on the same grid")
    source: dict[str, Any] = {"file": str(table["file"]), "u": u_name, "v": v_name}
    if when is not None:
        source["time"] = str(np.datetime_as_string(when, unit="s")
                             if np.issubdtype(np.asarray(when).dtype, np.datetime64) else when)
    if geo_u:
        if frame is None:
            raise ScenarioError(f"{key}.file", "the wind grid is in longitude/latitude but the "
                                               "scenario is not geographic (set [domain] crs)")
        if not frame.geographic:
            raise ScenarioError(f"{key}.file", "the wind grid is in longitude/latitude but the "
                                               f"scenario's CRS {frame.crs!r} is projected: "
                                               "give x and y in its units, or a geographic "
                                               "[domain] crs")
        return _resample_geographic(x, y, u, v, frame, domain, source, key)
    if frame is not None and frame.geographic:
        raise ScenarioError(f"{key}.file", "the wind grid is in metres (x, y) but the scenario "
                                           "is geographic: give longitude and latitude")
    wind = GridWind.create(x, y, u, v, source)
    _check_over_domain(wind, domain, key, frame)
    return wind


def _check_over_domain(wind: GridWind, domain, key: str, frame: GeoFrame | None) -> None:
    if not wind.covers(domain):
        raise ScenarioError(f"{key}.file", f"the wind grid {wind.bounds.tolist()} does not "
                                           f"cover the domain {np.asarray(domain).tolist()}")
    bad = wind.nan_inside(domain)
    if bad is not None:
        where = bad if frame is None else frame.to_scenario(bad)
        raise ScenarioError(f"{key}.file", f"the wind is not finite (NaN or inf) at the node "
                                           f"{where.tolist()}, which the wind inside the "
                                           "domain is interpolated from")


def _longitudes_of(lon: NDArray[np.float64], values: NDArray[np.float64],
                   query: NDArray[np.float64]
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The data's longitudes (nlon,) ascending, its values (nlon, nlat, 2) and the
    longitudes ``query`` (...) of the domain (within [-180, 180]) as the data has them.

    A query outside ``[lon[0], lon[-1]]`` is the same meridian 360 degrees on (a global
    model's 0 .. 360 file, and a domain west of Greenwich); a grid that goes all the way
    round (its last step returns to its first longitude) gets its first column again
    after its last, so that the cell across its seam interpolates too. A query inside is
    used as it is.
    """
    step = float(lon[-1] - lon[-2])
    if abs(lon[-1] + step - (lon[0] + 360.0)) <= 1e-6 * step:  # all the way round
        lon = np.append(lon, lon[0] + 360.0)
        values = np.concatenate([values, values[:1]], axis=0)
    inside = (query >= lon[0]) & (query <= lon[-1])
    return lon, values, np.where(inside, query, lon[0] + np.mod(query - lon[0], 360.0))


def _resample_geographic(lon, lat, u_east, v_north, frame: GeoFrame, domain, source, key):
    """Resample east/north components on a lon/lat grid onto a regular metric grid."""
    from scipy.interpolate import RegularGridInterpolator

    b = np.asarray(domain, dtype=float)
    # the data's resolution in metres near the centre
    lat0 = np.deg2rad(frame.center[1])
    data_step = min(np.min(np.diff(lat)) * 111_320.0,
                    np.min(np.diff(lon)) * 111_320.0 * max(np.cos(lat0), 1e-6))
    # half the data's spacing keeps its cell edges (kinks of the bilinear form) within
    # half a cell; at least 256 cells across the domain for coarse (weather model) data
    step = min(0.5 * data_step, float((b[:, 1] - b[:, 0]).max()) / 256)
    n = np.clip(np.ceil((b[:, 1] - b[:, 0]) / step).astype(int) + 1, 2, MAX_RESAMPLED_NODES)
    x1 = np.linspace(b[0, 0], b[0, 1], n[0])
    x2 = np.linspace(b[1, 0], b[1, 1], n[1])
    nodes = np.stack(np.meshgrid(x1, x2, indexing="ij"), axis=-1)  # (n1, n2, 2)
    geo = frame.to_scenario(nodes)
    values = np.stack([u_east, v_north], axis=-1)  # (nlon, nlat, 2)
    lon, values, looked_up = _longitudes_of(lon, values, geo[..., 0])
    outside = ((looked_up < lon[0]) | (looked_up > lon[-1])
               | (geo[..., 1] < lat[0]) | (geo[..., 1] > lat[-1]))
    if outside.any():
        q = geo[outside][0]
        raise ScenarioError(f"{key}.file", f"the wind grid (longitude {lon[0]:g} to "
                                           f"{lon[-1]:g}, latitude {lat[0]:g} to {lat[-1]:g}) "
                                           f"does not cover the domain: no data at "
                                           f"{q.tolist()}")
    interp = RegularGridInterpolator((lon, lat), values, method="linear")
    en = interp(np.stack([looked_up, geo[..., 1]], axis=-1).reshape(-1, 2)).reshape(
        *geo.shape[:-1], 2)
    bad = ~np.all(np.isfinite(en), axis=-1)
    if bad.any():
        raise ScenarioError(f"{key}.file", f"the wind interpolated at {geo[bad][0].tolist()} "
                                           "(inside the domain) is not finite: the file has "
                                           "NaN or inf there")
    east, north = frame.unit_vectors(geo)
    w = en[..., :1] * east + en[..., 1:] * north
    source = {**source, "resampled": [int(n[0]), int(n[1])]}
    return GridWind.create(x1, x2, w[..., 0], w[..., 1], source)

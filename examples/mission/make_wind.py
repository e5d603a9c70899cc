"""Generate examples/mission/wind.nc: a made-up but realistic surface wind field.

A south-westerly of about 7 m/s over the mission area (around 47.655 N, 9.47 E), backing
and strengthening towards the north-east, with a gentle eddy downstream of the higher
ground in the west; three hourly times (11:00, 12:00, 13:00 UTC on 2026-12-15), the
westerly component growing with time. Components ``u10`` (eastward) and ``v10``
(northward) in m s-1 on a 0.002 degree longitude/latitude grid (about 150 m x 220 m),
written the way a weather model's output is: latitude decreasing, dimensions
(time, latitude, longitude).

Run from anywhere: ``python examples/mission/make_wind.py`` (needs the ``geo`` extra).
"""

from pathlib import Path

import numpy as np
import xarray as xr

HERE = Path(__file__).resolve().parent
LON0, LAT0 = 9.47, 47.655


def wind(lon, lat, hour):
    """(u, v) in m/s at longitude/latitude (degrees) and hour (UTC)."""
    x = (lon - LON0) * 75_000.0  # metres east of the centre (cos 47.655 deg * 111.3 km)
    y = (lat - LAT0) * 111_200.0  # metres north
    ramp = 1.0 + 0.05 * (hour - 12)
    u = ramp * (5.0 + 1.2 * np.tanh(y / 1500.0)) + 0.6 * np.sin(x / 900.0)
    v = 4.0 + 1.0 * np.tanh(x / 1800.0) - 0.4 * np.cos(y / 700.0)
    # an eddy of 1.5 km radius centred 1 km west and 0.5 km south of the centre
    dx, dy = x + 1000.0, y + 500.0
    swirl = 2.5 * np.exp(-(dx**2 + dy**2) / 1500.0**2)
    return u - swirl * dy / 1500.0, v + swirl * dx / 1500.0


def main() -> Path:
    lon = np.round(np.arange(9.430, 9.5101, 0.002), 6)
    lat = np.round(np.arange(47.680, 47.6299, -0.002), 6)  # decreasing, as in ERA5
    times = np.array(["2026-12-15T11:00", "2026-12-15T12:00", "2026-12-15T13:00"],
                     dtype="datetime64[ns]")
    glon, glat = np.meshgrid(lon, lat)  # (lat, lon)
    u = np.stack([wind(glon, glat, h)[0] for h in (11, 12, 13)])
    v = np.stack([wind(glon, glat, h)[1] for h in (11, 12, 13)])
    ds = xr.Dataset(
        {"u10": (("time", "latitude", "longitude"), u.astype(np.float32),
                 {"units": "m s-1", "long_name": "10 metre U wind component"}),
         "v10": (("time", "latitude", "longitude"), v.astype(np.float32),
                 {"units": "m s-1", "long_name": "10 metre V wind component"})},
        coords={"time": times,
                "latitude": ("latitude", lat, {"units": "degrees_north"}),
                "longitude": ("longitude", lon, {"units": "degrees_east"})},
        attrs={"title": "windgraph example: made-up surface wind over the mission area"},
    )
    out = HERE / "wind.nc"
    ds.to_netcdf(out)
    return out


if __name__ == "__main__":
    print(main())

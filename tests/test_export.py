"""Trajectory files: CSV and npz hold exactly the flights' recorded trajectories."""

from __future__ import annotations

import json

import numpy as np
import pytest

from windgraph import (
    Circle,
    DiskControl,
    Grid,
    Problem,
    Roadmap,
    RotationWind,
    TimeCost,
    WindgraphError,
)
from windgraph.io.export import trajectory_table, write_trajectories
from windgraph.online.simulation import simulate

#: CSV positions and controls are written with %.9g: half a unit in the 9th digit.
CSV_RTOL = 1e-8
#: CSV times are written with %.6f.
CSV_T_ATOL = 5e-7


@pytest.fixture(scope="module")
def result():
    grid = Grid.from_bounds([[-5.0, 5.0], [-5.0, 5.0]], (21, 21))
    problem = Problem(grid, 1.2, RotationWind(0.1), DiskControl(2.0), TimeCost(),
                      (Circle((0.0, 0.0), 1.5),))
    starts = np.array([[-4.0, -4.0], [3.0, 3.0], [4.5, -4.0]])
    targets = np.array([[4.0, 3.5], [3.0, 3.0], [-4.0, 4.0]])
    roadmap = Roadmap.build(problem, grid.nearest_node(targets))
    res = simulate(problem, roadmap, starts, targets, dt=1e-3, record_interval=0.05)
    assert res.all_arrived
    assert sorted(len(f.trajectory.times) > 1 for f in res.flights) == [False, True, True]
    return res


def per_uav(uav, t, x, u):
    return {int(k): (t[uav == k], x[uav == k], u[uav == k]) for k in np.unique(uav)}


def test_table_layout(result):
    table = trajectory_table(result)
    n = sum(len(f.trajectory.times) for f in result.flights)
    assert table.shape == (n, 6)
    for f in result.flights:
        rows = table[table[:, 0] == f.uav]
        tr = f.trajectory
        np.testing.assert_array_equal(rows[:, 1], tr.times)
        np.testing.assert_array_equal(rows[:, 2:4], tr.positions)
        np.testing.assert_array_equal(rows[:, 4:6], tr.controls)


def test_csv_round_trip(result, tmp_path):
    path = write_trajectories(result, tmp_path / "paths.csv")
    assert path == tmp_path / "paths.csv"
    assert path.read_text().splitlines()[0] == "uav,t,x1,x2,u1,u2"
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    flights = per_uav(table[:, 0].astype(int), table[:, 1], table[:, 2:4], table[:, 4:6])
    assert sorted(flights) == [f.uav for f in result.flights]
    for f in result.flights:
        t, x, u = flights[f.uav]
        tr = f.trajectory
        np.testing.assert_allclose(t, tr.times, rtol=0, atol=CSV_T_ATOL)
        np.testing.assert_allclose(x, tr.positions, rtol=CSV_RTOL, atol=0)
        np.testing.assert_allclose(u, tr.controls, rtol=CSV_RTOL, atol=0)
    assert list(tmp_path.iterdir()) == [path]


def test_npz_round_trip(result, tmp_path):
    path = write_trajectories(result, tmp_path / "paths.npz")
    with np.load(path) as z:
        assert z["uav"].dtype == np.int32
        flights = per_uav(z["uav"], z["t"], z["position"], z["control"])
        summary = json.loads(str(z["summary"]))
    for f in result.flights:
        t, x, u = flights[f.uav]
        tr = f.trajectory
        np.testing.assert_array_equal(t, tr.times)
        np.testing.assert_array_equal(x, tr.positions)
        np.testing.assert_array_equal(u, tr.controls)
    assert summary == json.loads(json.dumps(result.to_dict()))
    assert list(tmp_path.iterdir()) == [path]


def test_extension_is_case_insensitive(result, tmp_path):
    path = write_trajectories(result, tmp_path / "PATHS.CSV")
    assert path.read_text().startswith("uav,t,x1,x2,u1,u2\n")


@pytest.mark.parametrize("name", ["paths.txt", "paths", "paths.csv.gz"])
def test_unknown_extension_writes_nothing(result, tmp_path, name):
    with pytest.raises(WindgraphError, match=r"\.csv, \.npz"):
        write_trajectories(result, tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_the_file(result, tmp_path):
    path = tmp_path / "paths.csv"
    path.write_text("uav,t,x1,x2,u1,u2\nstale\n")  # an earlier windgraph output
    write_trajectories(result, path)
    text = path.read_text()
    assert text.startswith("uav,t,x1,x2,u1,u2\n") and "stale" not in text


def test_a_geographic_trajectories_file_is_rewritten_and_a_users_csv_is_not(result, tmp_path):
    """A geographic scenario's CSV (header ``uav,t,lon,lat,...``) is windgraph's own: the
    next run replaces it; a CSV of the user's with other columns is refused."""
    path = tmp_path / "flights.csv"
    lonlat = ("lon", "lat")
    write_trajectories(result, path, lambda p: p + 1.0, lonlat)
    first = path.read_text()
    assert first.startswith("uav,t,lon,lat,u1,u2\n")
    write_trajectories(result, path, lambda p: p + 2.0, lonlat)  # refused before the fix
    second = path.read_text()
    table = trajectory_table(result)
    np.testing.assert_allclose(np.loadtxt(path, delimiter=",", skiprows=1)[:, 2:4],
                               table[:, 2:4] + 2.0, rtol=1e-8)
    assert second != first
    users = tmp_path / "mine.csv"
    users.write_text("uav,t,lon,lat,speed\n0,0,1,2,3\n")
    with pytest.raises(WindgraphError, match="not a windgraph trajectories csv"):
        write_trajectories(result, users, lambda p: p, lonlat)
    assert users.read_text() == "uav,t,lon,lat,speed\n0,0,1,2,3\n"

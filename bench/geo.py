"""Real-mission inputs (issue 10): gridded wind at scale, and the mission export.

``python bench/geo.py [--quick]`` prints one JSON record per workload (also run by
``bench/run.py``). Workloads:

* ``grid_wind_1000_s1``: the paper's s = 1, r = 5 time example (40,401 nodes, 3.1 M
  edges) with its rotation wind given as a 1001 x 1001 NetCDF grid (spacing 0.2) of the
  rotation plus a spatially varying part: reading and validating the file, interpolating
  the wind at every edge midpoint (inside the graph build, and alone), the target fields;
  beside it the same problem with the analytic wind in the same run. ``share_of_offline``
  is the fraction of the gridded run's off-line time (read + graph + fields) spent
  reading the file and interpolating (the graph phase's excess over the analytic wind's).
  Times are CPU seconds of the workload's process (the machine may be shared); kernel
  compilation (numba, once per installation thanks to its disk cache) is apart.
* ``grid_wind_1000_implicit``: the same with the implicit (numba) graph, whose kernel
  interpolates the grid itself.
* ``mission_export``: examples/mission: load (lon/lat grid resampled, GeoJSON zones),
  plan, thinning and file contents.

No test asserts a time.
"""

from __future__ import annotations

import contextlib
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import Phases, isolated, machine

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _write_grid(folder: Path, n: int) -> Path:
    """A NetCDF wind on an n x n grid over [-100, 100]^2: the paper's rotation plus a
    gentle spatial variation (so the data are not exactly linear)."""
    import xarray as xr

    x = np.linspace(-100.0, 100.0, n)
    X, Y = np.meshgrid(x, x)  # (y, x)
    u = 0.08 * Y + 0.3 * np.sin(X / 17.0)
    v = -0.08 * X + 0.3 * np.cos(Y / 23.0)
    path = folder / "wind.nc"
    xr.Dataset({"u": (("y", "x"), u.astype(np.float32), {"units": "m s-1"}),
                "v": (("y", "x"), v.astype(np.float32), {"units": "m s-1"})},
               coords={"x": x, "y": x}).to_netcdf(path)
    return path


def _scenario(folder: Path, example: str) -> Path:
    text = (EXAMPLES / f"{example}.toml").read_text()
    head, rest = text.split("[wind]", 1)
    path = folder / "grid.toml"
    path.write_text(f'{head}[wind]\nkind = "grid"\nfile = "wind.nc"\n\n'
                    f'{rest[rest.index("[control]"):]}')
    return path


class CpuPhases(Phases):
    """:class:`Phases` in CPU seconds of this process (``time.process_time``): on a shared
    machine the wall clock also counts other processes' work."""

    @contextlib.contextmanager
    def __call__(self, name: str):
        t0 = time.process_time()
        try:
            yield
        finally:
            self.seconds[name] = round(self.seconds.get(name, 0.0) + time.process_time() - t0,
                                       4)


def grid_wind(n: int, method: str) -> dict:
    from windgraph import Roadmap, build_graph, load_scenario
    from windgraph.model.gridded import GridWind

    ph = CpuPhases()
    with ph("compile_kernels"):  # numba's first call (from its disk cache after one run)
        GridWind.create([0.0, 1.0], [0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 2)))(
            np.zeros((1, 2)))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        with ph("write_netcdf"):
            data = _write_grid(folder, n)
        size_mib = data.stat().st_size / 2**20
        with ph("read_and_validate"):
            sc = load_scenario(_scenario(folder, "time_s1"))
        targets = sc.problem.grid.nearest_node(sc.fleet.targets)
        g = None
        if method == "explicit":
            with ph("graph"):
                g = build_graph(sc.problem, orientation="reverse")
            with ph("shortest_paths"):
                Roadmap.build(sc.problem, targets, graph=g)
            # the interpolation alone, at every edge midpoint of the graph
            p = sc.problem
            offsets = p.grid.stencil(p.radius)
            nodes = p.grid.coordinates()
            mids = (nodes[:, None, :] + 0.5 * offsets[None, :, :] * p.grid.spacing).reshape(-1, 2)
            with ph("interpolate_all_midpoints"):
                p.wind(mids)
            n_mid = len(mids)
        else:
            Roadmap.build(sc.problem, targets[:1], method="implicit")  # compile, warm
            with ph("implicit_fields"):
                Roadmap.build(sc.problem, targets, method="implicit")
            n_mid = None
        analytic = CpuPhases()
        with analytic("load"):
            ref = load_scenario(EXAMPLES / "time_s1.toml")
        if method == "explicit":
            with analytic("graph"):
                gr = build_graph(ref.problem, orientation="reverse")
            with analytic("shortest_paths"):
                Roadmap.build(ref.problem, targets, graph=gr)
        else:
            Roadmap.build(ref.problem, targets[:1], method="implicit")
            with analytic("implicit_fields"):
                Roadmap.build(ref.problem, targets, method="implicit")
    s, a = ph.seconds, analytic.seconds
    offline = s["read_and_validate"] + s.get("graph", 0) + s.get("shortest_paths", 0) + \
        s.get("implicit_fields", 0)
    search = "graph" if method == "explicit" else "implicit_fields"
    # what the grid adds: reading + validating, and the interpolation inside the graph
    # build or the search (the same work with the analytic wind, subtracted)
    added = s["read_and_validate"] + max(s[search] - a[search], 0.0)
    return {
        "workload": f"grid_wind_{n - 1}_{'s1' if method == 'explicit' else 'implicit'}",
        "size": f"{n}x{n} wind grid ({size_mib:.1f} MiB NetCDF), 201x201 nodes, r=5",
        "nodes": int(sc.problem.grid.n_nodes),
        "edges": None if g is None else int(g.n_edges),
        "midpoints": n_mid,
        "cpu_seconds": s,
        "offline_cpu_seconds_gridded": round(offline, 4),
        "offline_cpu_seconds_analytic": analytic.total,
        "share_of_offline": round(added / offline, 3),
        "analytic_cpu_seconds": a,
        "notes": "CPU seconds of the workload's process. share_of_offline = (read + validate "
                 "+ the extra time of the " + search + " phase over the analytic wind's) / "
                 "gridded off-line time (read + " + search +
                 (" + shortest paths)" if method == "explicit" else ")")
                 + ("; interpolate_all_midpoints: the wind alone at every stencil midpoint "
                    "(3 % more points than the graph's)" if method == "explicit" else
                    "; the numba kernel interpolates the grid at each edge it relaxes"),
    }


def mission_export() -> dict:
    from windgraph import load_scenario, plan_fleet
    from windgraph.io.mission import (
        MissionMap,
        _figure_bytes,
        mission_paths,
        paths_geojson,
        qgc_plan,
    )

    ph = Phases()
    with ph("load"):
        sc = load_scenario(EXAMPLES / "mission" / "mission.toml")
    with ph("plan"):
        plan = plan_fleet(sc)
    with ph("thin"):
        paths = mission_paths(plan)
    with ph("plans_and_geojson"):
        for p in paths:
            json.dumps(qgc_plan(sc, p))
        json.dumps(paths_geojson(sc, paths))
    with ph("map"):
        _figure_bytes(MissionMap.compute(sc, paths))
    return {"workload": "mission_export", "size": "examples/mission, 4 UAVs",
            "nodes": int(sc.problem.grid.n_nodes), "seconds": ph.seconds,
            "seconds_total": ph.total,
            "waypoints": [len(p.waypoints) for p in paths],
            "planned_points": [len(p.planned) for p in paths],
            "thinned_over_planned_cost": [round(p.cost / p.planned_cost, 5) for p in paths]}


def workloads(quick: bool) -> list[dict]:
    n = 501 if quick else 1001
    return [isolated(grid_wind, n, "explicit"), isolated(grid_wind, n, "implicit"),
            isolated(mission_export)]


if __name__ == "__main__":
    quick = "--quick" in sys.argv[1:]
    host = machine()
    for record in workloads(quick):
        print(json.dumps({"module": "geo", **record, "machine": host, "quick": quick}),
              flush=True)

"""Scenario files (TOML): one file describes a whole problem. The validation layer.

Every check on user input happens here, once; the kernels trust what they are given.
Every error is a :class:`~windgraph.errors.ScenarioError` whose message starts with the
key path (``grid.radius: must be > 0, got -1``). The format (see ``docs/scenario.md``)::

    [domain]   bounds = [[x1_min, x1_max], [x2_min, x2_max]]   crs = "EPSG:4326" (optional)
    [grid]     nodes = [N1, N2] | spacing = s     radius = r
    [wind]     kind = "rotation" (omega) | "uniform" (velocity) | "expression" (w1, w2)
               | "grid" (file, u, v, time)
    [control]  kind = "box" (umax = [u1, u2]) | "disk" (speed)
    [cost]     kind = "time" | "fuel"
    [[barrier]] kind = "halfplanes" (a, b) | "polygon" (vertices) | "circle" (center, radius)
               | "geojson" (file)
    [fleet]    starts, targets, assignment = "permutations" | "hungarian" | "bottleneck"
               | "fixed", separation = D      (optional; > 0)
    [simulation]  dt, arrival_tolerance, max_time     (all optional)
    [refine]   options of the refinement stage (windgraph.refine.RefineOptions; optional)
    [mission]  altitude, clearance                    (for --export)

Files named in a scenario (wind data, GeoJSON) are found relative to the scenario file's
folder. With ``[domain] crs`` every position is in that CRS ([longitude, latitude] for a
geographic one) and the problem is solved in a local metric frame
(:class:`~windgraph.io.geo.GeoFrame`); lengths (``radius``, ``spacing``, a circle's
radius) are then in metres.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from numpy.typing import NDArray

from ..errors import ScenarioError, WindgraphError
from ..model.barriers import Circle, HalfPlanes, Polygon
from ..model.controls import BoxControl, DiskControl
from ..model.costs import FuelCost, TimeCost
from ..model.grid import Grid
from ..model.problem import ASSIGNMENT_METHODS, Fleet, Problem
from ..model.wind import ExpressionWind, RotationWind, UniformWind
from ..options import MAX_ARRIVAL_MESHES
from ..resources import flight_steps
from ..validation import closest_pair
from .geo import GeoFrame, is_geographic


@dataclass(frozen=True)
class SimulationSettings:
    """Closed-loop simulation settings (``[simulation]``).

    Attributes
    ----------
    dt : float
        Integration and control-update step (time units); the paper uses 0.001.
    arrival_tolerance : float or None
        Distance to the target at which a UAV has arrived; ``None`` means
        ``1e-3 * s`` (s the mesh size).
    max_time : float or None
        Give up after this flight time; ``None`` means ``20 x`` the largest estimate.
    """

    dt: float = 1e-3
    arrival_tolerance: float | None = None
    max_time: float | None = None


@dataclass(frozen=True)
class MissionSettings:
    """Autopilot mission settings (``[mission]``), for exported mission files.

    Attributes
    ----------
    altitude : float
        Flight altitude above the home position (metres), of every waypoint.
    clearance : float
        Every barrier is grown by this distance (length units, metres in a geographic
        scenario) for planning, so that paths keep clear of the no-fly zones by it; the
        exported geofences keep the zones' own outlines. 0: paths may touch the zones.
    """

    altitude: float
    clearance: float = 0.0


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario: the off-line problem, the fleet and simulation settings.

    ``frame`` is the map between the scenario's coordinates and the metric frame the
    problem (and the fleet's positions) are in; ``None`` when they are the same.
    """

    problem: Problem
    fleet: Fleet | None
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    source: str = "<mapping>"
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)
    frame: GeoFrame | None = None
    mission: MissionSettings | None = None
    zones: tuple[Any, ...] | None = None

    @property
    def no_fly_zones(self) -> tuple[Any, ...]:
        """The barriers as the scenario gives them (``problem.barriers`` are these grown
        by ``[mission] clearance``)."""
        return self.problem.barriers if self.zones is None else self.zones

    def refine_options(self):
        """The ``[refine]`` table as :class:`windgraph.refine.RefineOptions` (defaults if
        absent); used by ``plan_fleet(..., refine=True)``."""
        from ..refine import RefineOptions

        return RefineOptions.from_dict(dict(self.raw.get("refine", {})))

    def require_fleet(self) -> Fleet:
        if self.fleet is None:
            raise ScenarioError("fleet", "this command needs a [fleet] section")
        return self.fleet

    def to_scenario_coords(self, positions: Any) -> NDArray[np.float64]:
        """Problem-frame positions (..., 2) in the scenario's coordinates (..., 2)."""
        p = np.asarray(positions, dtype=float)
        return p if self.frame is None else self.frame.to_scenario(p)


# --- small typed readers ---------------------------------------------------------------
def _check_keys(table: Any, key: str, required: tuple[str, ...], optional: tuple[str, ...] = ()):
    if not isinstance(table, Mapping):
        raise ScenarioError(key, f"expected a table, got {type(table).__name__}")
    for name in required:
        if name not in table:
            raise ScenarioError(f"{key}.{name}" if key else name, "missing required key")
    unknown = sorted(set(table) - set(required) - set(optional))
    if unknown:
        allowed = ", ".join((*required, *optional))
        raise ScenarioError(
            f"{key}.{unknown[0]}" if key else unknown[0], f"unknown key (allowed: {allowed})"
        )
    return table


def _number(value: Any, key: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(key, f"expected a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(key, f"must be finite, got {value!r}")
    if positive and not x > 0:
        raise ScenarioError(key, f"must be > 0, got {value!r}")
    return x


def _array(value: Any, key: str, shape: tuple[int | None, ...]) -> NDArray[np.float64]:
    """A nested list of numbers of the given shape (None = any length >= 1)."""
    def walk(v, depth, path):
        if depth == len(shape):
            return _number(v, path)
        if not isinstance(v, list):
            raise ScenarioError(path, f"expected a list, got {v!r}")
        want = shape[depth]
        if want is not None and len(v) != want:
            raise ScenarioError(path, f"expected {want} entries, got {len(v)}")
        if want is None and len(v) == 0:
            raise ScenarioError(path, "must not be empty")
        return [walk(x, depth + 1, f"{path}[{i}]") for i, x in enumerate(v)]
    return np.asarray(walk(value, 0, key), dtype=float)


def _kind(table: Mapping, key: str, kinds: tuple[str, ...]) -> str:
    if "kind" not in table:
        raise ScenarioError(f"{key}.kind", f"missing required key (one of {', '.join(kinds)})")
    kind = table["kind"]
    if kind not in kinds:
        raise ScenarioError(f"{key}.kind", f"unknown kind {kind!r} (expected one of "
                                           f"{', '.join(kinds)})")
    return kind


def _wrap_named(keys: Mapping[str, str], key: str, fn, *args):
    """:func:`_wrap` for a constructor of several arguments: an error whose message
    starts with an argument named in ``keys`` is re-raised under that argument's scenario
    key, any other under ``key``."""
    try:
        return fn(*args)
    except ScenarioError:
        raise
    except WindgraphError as exc:
        msg = str(exc)
        named = next((k for a, k in keys.items() if msg.startswith(a + " ")), key)
        raise ScenarioError(named, msg) from None


def _wrap(key: str, fn, *args):
    """Call a core constructor and re-raise its error under the scenario key."""
    try:
        return fn(*args)
    except ScenarioError:
        raise
    except WindgraphError as exc:
        raise ScenarioError(key, str(exc)) from None


# --- sections --------------------------------------------------------------------------
def _domain(raw: Mapping) -> tuple[NDArray[np.float64], GeoFrame | None]:
    """The bounds as written (scenario coordinates) and the frame (None: metric)."""
    domain = _check_keys(raw["domain"], "domain", ("bounds",), ("crs",))
    bounds = _array(domain["bounds"], "domain.bounds", (2, 2))
    if (bounds[0, 1] < bounds[0, 0] and isinstance(domain.get("crs"), str)
            and is_geographic(domain["crs"])):
        raise ScenarioError("domain.bounds", f"longitude {bounds[0, 0]:g} to "
                                             f"{bounds[0, 1]:g}: min > max (swapped?); read "
                                             "as a domain across the antimeridian, it is not "
                                             "supported either")
    if not np.all(bounds[:, 1] > bounds[:, 0]):
        raise ScenarioError("domain.bounds", f"each axis needs min < max (empty domain), got "
                                             f"{bounds.tolist()}")
    if "crs" not in domain:
        return bounds, None
    crs = domain["crs"]
    if not isinstance(crs, str):
        raise ScenarioError("domain.crs", f"expected a CRS name such as \"EPSG:4326\", got "
                                          f"{crs!r}")
    return bounds, _wrap("domain.crs", GeoFrame.create, crs, bounds)


def _grid(raw: Mapping, bounds: NDArray[np.float64]) -> tuple[Grid, float]:
    """The mesh of the metric domain ``bounds``."""
    grid_t = _check_keys(raw["grid"], "grid", ("radius",), ("nodes", "spacing"))
    if "nodes" not in grid_t and "spacing" not in grid_t:
        raise ScenarioError("grid.nodes", "missing required key (or give spacing = s)")
    if "nodes" in grid_t and "spacing" in grid_t:
        raise ScenarioError("grid.spacing", "give either nodes = [N1, N2] or spacing, not both")
    if "spacing" in grid_t:
        spacing = _number(grid_t["spacing"], "grid.spacing", positive=True)
        extent = bounds[:, 1] - bounds[:, 0]
        if np.any(spacing > extent):
            raise ScenarioError("grid.spacing", f"{spacing:g} is larger than the domain "
                                                f"{extent.tolist()}")
        if np.any(extent / spacing > 1e5):
            raise ScenarioError("grid.spacing", f"{spacing:g} gives more than 100,000 nodes "
                                                "on an axis")
        grid = _wrap_named({"bounds": "domain.bounds"}, "grid.spacing", Grid.from_spacing,
                           bounds, spacing)
    else:
        nodes = grid_t["nodes"]
        if (not isinstance(nodes, list) or len(nodes) != 2
                or not all(isinstance(n, int) and not isinstance(n, bool) for n in nodes)):
            raise ScenarioError("grid.nodes", f"expected two integers [N1, N2], got {nodes!r}")
        if min(nodes) < 2:
            raise ScenarioError("grid.nodes", f"need N_k >= 2 on each axis, got {nodes}")
        grid = _wrap_named({"bounds": "domain.bounds"}, "grid.nodes", Grid.from_bounds,
                           bounds, tuple(nodes))
    radius = _number(grid_t["radius"], "grid.radius", positive=True)
    why = grid.radius_error(radius)
    if why is not None:
        raise ScenarioError("grid.radius", why)
    return grid, radius


def _wind(raw: Mapping, base_dir: Path, frame: GeoFrame | None, domain: NDArray[np.float64]):
    t = raw["wind"]
    _check_keys(t, "wind", ("kind",), ("omega", "velocity", "w1", "w2", "file", "u", "v",
                                       "time"))
    kind = _kind(t, "wind", ("rotation", "uniform", "expression", "grid"))
    if kind == "grid":
        _check_keys(t, "wind", ("kind", "file"), ("u", "v", "time"))
        for k in ("file", "u", "v", "time"):
            if k in t and not isinstance(t[k], str):
                raise ScenarioError(f"wind.{k}", f"expected a string, got {t[k]!r}")
        from .wind_data import read_grid_wind

        return read_grid_wind(t, base_dir, frame, domain)
    if kind == "rotation":
        _check_keys(t, "wind", ("kind", "omega"))
        return RotationWind(_number(t["omega"], "wind.omega"))
    if kind == "uniform":
        _check_keys(t, "wind", ("kind", "velocity"))
        return UniformWind(tuple(_array(t["velocity"], "wind.velocity", (2,)).tolist()))
    _check_keys(t, "wind", ("kind", "w1", "w2"))
    for k in ("w1", "w2"):
        if not isinstance(t[k], str):
            raise ScenarioError(f"wind.{k}", f"expected a formula string, got {t[k]!r}")
    try:
        return ExpressionWind(t["w1"], t["w2"])
    except WindgraphError as exc:  # already prefixed with wind.w1 / wind.w2
        msg = str(exc)
        key, _, rest = msg.partition(": ")
        raise ScenarioError(key, rest) from None


def _control(raw: Mapping):
    t = raw["control"]
    _check_keys(t, "control", ("kind",), ("umax", "speed"))
    kind = _kind(t, "control", ("box", "disk"))
    if kind == "box":
        _check_keys(t, "control", ("kind", "umax"))
        umax = _array(t["umax"], "control.umax", (2,))
        if not np.all(umax > 0):
            raise ScenarioError("control.umax", f"each bound must be > 0, got {umax.tolist()}")
        return _wrap("control.umax", BoxControl, tuple(umax.tolist()))
    _check_keys(t, "control", ("kind", "speed"))
    return _wrap("control.speed", DiskControl,
                 _number(t["speed"], "control.speed", positive=True))


def _cost(raw: Mapping):
    t = _check_keys(raw["cost"], "cost", ("kind",))
    kind = _kind(t, "cost", ("time", "fuel"))
    return TimeCost() if kind == "time" else FuelCost()


def _wholly_outside(barrier, domain: NDArray[np.float64], box, margin: float) -> bool:
    """Whether ``barrier`` stays farther than ``margin`` from the metric ``domain`` (2, 2)
    (``box``, its shapely rectangle): clipped to the domain grown by the margin, it is
    empty (a half-plane set far away), or farther than the margin from it."""
    grown = np.asarray(domain, dtype=float) + np.array([-1.0, 1.0]) * (margin + 1.0)
    shape = barrier.as_polygon(grown)
    return bool(shape.is_empty or shapely.distance(shape, box) > margin)


def _barriers(raw: Mapping, base_dir: Path, frame: GeoFrame | None,
              bounds: NDArray[np.float64], domain: NDArray[np.float64],
              margin: float = 0.0) -> tuple:
    """The barriers, in the metric frame, of the scenario-coordinate domain ``bounds``.

    A barrier (for a GeoJSON file, every zone of it) that stays farther than ``margin``
    (the ``[mission] clearance``) from the metric ``domain`` blocks nothing, and is
    refused: its coordinates are most likely wrong (swapped, or in another CRS).
    """
    items = raw.get("barrier", [])
    if isinstance(items, Mapping):
        items = [items]
    if not isinstance(items, list):
        raise ScenarioError("barrier", "expected an array of tables ([[barrier]])")

    def metric(points: NDArray[np.float64]) -> NDArray[np.float64]:
        return points if frame is None else frame.to_metric(points)

    box = shapely.box(domain[0, 0], domain[1, 0], domain[0, 1], domain[1, 1])
    out: list = []
    for i, t in enumerate(items):
        key = f"barrier[{i}]"
        first = len(out)
        _check_keys(t, key, ("kind",), ("a", "b", "vertices", "center", "radius", "file"))
        kind = _kind(t, key, ("halfplanes", "polygon", "circle", "geojson"))
        if kind == "geojson":
            _check_keys(t, key, ("kind", "file"))
            if not isinstance(t["file"], str):
                raise ScenarioError(f"{key}.file", f"expected a file name, got {t['file']!r}")
            from .geojson import read_zones

            out.extend(read_zones(base_dir / t["file"], frame, bounds, f"{key}.file",
                                  margin))
        elif kind == "halfplanes":
            _check_keys(t, key, ("kind", "a", "b"))
            if frame is not None and frame.geographic:
                raise ScenarioError(f"{key}.kind", "half-planes are not defined in "
                                                   "longitude/latitude; use a polygon or "
                                                   "geojson barrier")
            a = _array(t["a"], f"{key}.a", (None, 2))
            b = _array(t["b"], f"{key}.b", (len(a),))
            out.append(_wrap(key, HalfPlanes.create, a, b))
        elif kind == "polygon":
            _check_keys(t, key, ("kind", "vertices"))
            v = _array(t["vertices"], f"{key}.vertices", (None, 2))
            if len(v) < 3:
                raise ScenarioError(f"{key}.vertices", f"need at least 3 vertices, got {len(v)}")
            out.append(_wrap(f"{key}.vertices", Polygon.create, metric(v)))
        else:
            _check_keys(t, key, ("kind", "center", "radius"))
            c = metric(_array(t["center"], f"{key}.center", (2,)))
            r = _number(t["radius"], f"{key}.radius", positive=True)
            out.append(_wrap_named({"center": f"{key}.center"}, f"{key}.radius", Circle,
                                   tuple(c.tolist()), r))
        if all(_wholly_outside(b, domain, box, margin) for b in out[first:]):
            what = (f"no zone of {t['file']!r} meets" if kind == "geojson"
                    else "the zone lies wholly outside")
            hint = ("" if frame is None else " (longitude/latitude swapped?)"
                    if frame.geographic or kind == "geojson"
                    else f" (coordinates not in {frame.crs}?)")
            raise ScenarioError(f"{key}.file" if kind == "geojson" else key,
                                f"{what} the domain {bounds.tolist()}{hint}")
    return tuple(out)


def _fleet(raw: Mapping, problem: Problem, frame: GeoFrame | None) -> Fleet | None:
    if "fleet" not in raw:
        return None
    t = _check_keys(raw["fleet"], "fleet", ("starts", "targets"), ("assignment", "separation"))
    written = {name: _array(t[name], f"fleet.{name}", (None, 2)) for name in ("starts",
                                                                                "targets")}
    if frame is None:
        starts, targets = written["starts"], written["targets"]
    else:
        starts, targets = (frame.to_metric(written[n]) for n in ("starts", "targets"))
    assignment = t.get("assignment", "permutations")
    if assignment not in ASSIGNMENT_METHODS:
        raise ScenarioError("fleet.assignment", f"unknown method {assignment!r} (expected one "
                                                f"of {', '.join(ASSIGNMENT_METHODS)})")
    for name, pts in (("starts", starts), ("targets", targets)):
        inside = problem.grid.contains(pts)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            where = "" if frame is None else " (projected)"
            raise ScenarioError(f"fleet.{name}[{i}]",
                                f"{written[name][i].tolist()} is outside the domain "
                                f"{problem.grid.bounds.tolist()}{where}")
        blocked = problem.blocked(pts)
        if np.any(blocked):
            i = int(np.flatnonzero(blocked)[0])
            j = next(k for k, b in enumerate(problem.barriers) if b.contains(pts[i]))
            grown = ("" if "mission" not in raw or "clearance" not in raw["mission"] else
                     f", grown by mission.clearance = {raw['mission']['clearance']!r}")
            raise ScenarioError(f"fleet.{name}[{i}]", f"{written[name][i].tolist()} is inside "
                                                      f"a barrier (barrier {j}{grown})")
    if len(targets) < len(starts):
        raise ScenarioError("fleet.targets", f"{len(targets)} targets for {len(starts)} UAVs: "
                                             "each UAV needs its own target")
    if assignment == "fixed" and len(targets) != len(starts):
        raise ScenarioError("fleet.targets", f"assignment 'fixed' sends UAV i to target i: "
                                             f"needs as many targets as UAVs, got "
                                             f"{len(targets)} for {len(starts)}")
    separation = None
    if "separation" in t:
        separation = _number(t["separation"], "fleet.separation", positive=True)
        _check_spacing(starts, written["starts"], separation, "starts")
        if len(targets) == len(starts):  # every target is used; spare targets are checked
            # among those the assignment picks (plan_fleet)
            _check_spacing(targets, written["targets"], separation, "targets")
    return Fleet(starts, targets, assignment, separation=separation)


def _check_spacing(points: NDArray[np.float64], written: NDArray[np.float64],
                   separation: float, name: str) -> None:
    """Reject two of ``points`` (K, 2) closer than ``separation`` (no plan could separate
    them), naming them as ``written`` (K, 2) in the scenario."""
    pair = closest_pair(points)
    if pair is not None and pair[2] < separation:
        a, b, gap = pair
        raise ScenarioError(f"fleet.{name}[{b}]", f"{written[b].tolist()} is {gap:.6g} "
                                                  f"from fleet.{name}[{a}] {written[a].tolist()}, "
                                                  f"closer than fleet.separation = {separation:g}")


def _simulation(raw: Mapping, mesh_size: float) -> SimulationSettings:
    if "simulation" not in raw:
        return SimulationSettings()
    t = _check_keys(raw["simulation"], "simulation", (), ("dt", "arrival_tolerance", "max_time"))
    kw = {k: _number(t[k], f"simulation.{k}", positive=True) for k in t}
    if kw.get("arrival_tolerance", 0.0) > MAX_ARRIVAL_MESHES * mesh_size:
        raise ScenarioError("simulation.arrival_tolerance",
                            f"{kw['arrival_tolerance']:.6g} is more than {MAX_ARRIVAL_MESHES:g} "
                            f"mesh sizes ({MAX_ARRIVAL_MESHES * mesh_size:.6g}): flights would "
                            "count as arrived that far from their targets")
    if "max_time" in kw and kw.get("dt", 0.0) > kw["max_time"]:
        raise ScenarioError("simulation.dt", f"{kw['dt']:g} is longer than simulation.max_time "
                                             f"= {kw['max_time']:g}")
    if "max_time" in kw:  # the step count, where the two numbers meet an integer
        try:
            flight_steps(kw["max_time"], kw.get("dt", SimulationSettings.dt), "simulation")
        except WindgraphError as exc:
            raise ScenarioError("simulation.max_time", str(exc).partition(": ")[2]) from None
    return SimulationSettings(**kw)


#: Largest scenario file read (bytes); a scenario is a few kB.
MAX_SCENARIO_BYTES = 16 * 2**20
def _mission(raw: Mapping) -> MissionSettings | None:
    if "mission" not in raw:
        return None
    t = _check_keys(raw["mission"], "mission", ("altitude",), ("clearance",))
    clearance = _number(t.get("clearance", 0.0), "mission.clearance")
    if clearance < 0:
        raise ScenarioError("mission.clearance", f"must be >= 0, got {clearance:g}")
    return MissionSettings(_number(t["altitude"], "mission.altitude", positive=True), clearance)


SECTIONS_REQUIRED = ("domain", "grid", "wind", "control", "cost")
SECTIONS_OPTIONAL = ("barrier", "fleet", "simulation", "refine", "mission")


def _refine(raw: Mapping) -> None:
    """Check the ``[refine]`` table (imports the refinement stage only when it is there)."""
    if "refine" not in raw:
        return
    if not isinstance(raw["refine"], Mapping):
        raise ScenarioError("refine", "must be a table of refinement options")
    from ..refine import RefineOptions

    try:
        RefineOptions.from_dict(dict(raw["refine"]))
    except (WindgraphError, TypeError) as exc:
        raise ScenarioError("refine", str(exc)) from None


def scenario_from_dict(raw: Mapping[str, Any], source: str = "<mapping>", *,
                       base_dir: str | os.PathLike | None = None) -> Scenario:
    """Validate a scenario given as a mapping (the parsed TOML) and build it.

    ``base_dir`` is the folder that files named in the scenario are relative to (the
    scenario file's folder; default: the current directory).
    """
    _check_keys(raw, "", SECTIONS_REQUIRED, SECTIONS_OPTIONAL)
    folder = Path(base_dir) if base_dir is not None else Path.cwd()
    written_bounds, frame = _domain(raw)
    bounds = written_bounds if frame is None else frame.metric_bounds(written_bounds)
    grid, radius = _grid(raw, bounds)
    wind = _wind(raw, folder, frame, grid.bounds)
    control = _control(raw)
    cost = _cost(raw)
    mission = _mission(raw)
    zones = _barriers(raw, folder, frame, written_bounds, grid.bounds,
                      0.0 if mission is None else mission.clearance)
    barriers = zones
    if mission is not None and mission.clearance > 0:
        barriers = tuple(_wrap(f"barrier[{i}]", b.grown, mission.clearance)
                         for i, b in enumerate(zones))
    problem = _wrap("grid.radius", Problem, grid, radius, wind, control, cost, barriers)
    fleet = _fleet(raw, problem, frame)
    _refine(raw)
    return Scenario(problem, fleet, _simulation(raw, problem.grid.mesh_size), source, raw,
                    frame, mission, zones if barriers is not zones else None)


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a TOML scenario file.

    Raises
    ------
    ScenarioError
        For an unreadable file, invalid TOML or any invalid key, naming it.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from windgraph import load_scenario
    >>> folder = tempfile.TemporaryDirectory()
    >>> path = pathlib.Path(folder.name) / "breeze.toml"
    >>> _ = path.write_text('''
    ... [domain]
    ... bounds = [[0.0, 4.0], [0.0, 4.0]]
    ... [grid]
    ... nodes = [5, 5]
    ... radius = 1.5
    ... [wind]
    ... kind = "uniform"
    ... velocity = [1.0, 0.0]
    ... [control]
    ... kind = "disk"
    ... speed = 2.0
    ... [cost]
    ... kind = "time"
    ... [fleet]
    ... starts = [[0.0, 0.0], [0.0, 4.0]]
    ... targets = [[4.0, 0.0], [4.0, 4.0]]
    ... ''')
    >>> scenario = load_scenario(path)
    >>> scenario.problem.grid.n_nodes, scenario.require_fleet().n_uavs
    (25, 2)
    >>> folder.cleanup()
    """
    p = Path(path)
    too_big = ScenarioError("", f"scenario file {os.fspath(path)!r} is larger than "
                                f"{MAX_SCENARIO_BYTES // 2**20} MiB: not a scenario")
    try:
        if p.is_file() and p.stat().st_size > MAX_SCENARIO_BYTES:
            raise too_big
        with open(p, "rb") as f:  # bounded: a device or a pipe has no size to check first
            blob = f.read(MAX_SCENARIO_BYTES + 1)
        if len(blob) > MAX_SCENARIO_BYTES:
            raise too_big
        text = blob.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ScenarioError(
            "", f"cannot read scenario file {os.fspath(path)!r}: {reason}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("", f"{os.fspath(path)}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError("", f"{os.fspath(path)}: invalid TOML: nested too deeply") from None
    return scenario_from_dict(raw, os.fspath(path), base_dir=p.resolve().parent)

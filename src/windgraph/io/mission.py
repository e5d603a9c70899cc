"""Flyable missions from a plan: thinned waypoints, QGroundControl ``.plan`` files, GeoJSON.

``windgraph plan|simulate SCENARIO --export DIR`` writes, for a scenario in a known CRS
(``[domain] crs``) with a ``[mission] altitude``:

* ``uav-<i>.plan`` per UAV: a QGroundControl plan (JSON, ``fileType: "Plan"``, version 1)
  whose mission is a list of ``SimpleItem`` s, each ``MAV_CMD_NAV_WAYPOINT`` (command 16)
  in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (frame 3) with ``params = [hold, acceptance radius,
  pass radius, yaw, latitude, longitude, altitude]`` (the acceptance radius:
  :func:`acceptance_radius`); the first waypoint is the UAV's start
  (also the planned home position), the last its target (also its rally point); the
  no-fly zones are exclusion polygons (and circles) of the geofence; ``cruiseSpeed`` is
  the control set's largest airspeed;
* ``paths.geojson``: an RFC 7946 FeatureCollection with one LineString per UAV
  (longitude, latitude), its costs and target in the properties;
* ``map.png``: the paths over the wind field and the no-fly zones
  (:class:`MissionMap`, the ``plot`` extra).

**Separated plans** (``[fleet] separation``) keep their routes whole (detours included)
and their timing: each waypoint's ``hold`` is the scheduled wait there (the first one's,
the departure delay), and a ``MAV_CMD_DO_CHANGE_SPEED`` item (command 178, frame 2,
``params = [1, ground speed, -1, 0, 0, 0, 0]``) before each leg sets its scheduled
ground speed, so that an autopilot flying the files keeps the schedule the separation
was planned on; ``paths.geojson`` records the holds and speeds too. The speed item
follows the waypoint its leg leaves (run on reaching it, as PX4 runs a mission);
autopilots differ in when they run DO items, and fixed-wing ones ignore holds (see
docs/scenario.md).

**Waypoints.** The planned path is the roadmap's node chain from the start to the target
(``[start, v_a, v_P[a,b], ..., v_b, target]``). It is thinned to the fewest points whose
straight legs clear every barrier and whose cost stays within :data:`THINNING_RTOL` of
the unthinned path's: an exact dynamic programme over the number of legs (cost of a leg
``i -> j``: eq. 10 on pieces of at most one mesh size, with the wind at each piece's
midpoint, as the graph's edges; clearance: the barriers' ``segment_hits``, shapely for
polygons).

**Files.** The files are written as one set (:func:`~windgraph.io.files.write_set_into_folder`):
each whole to a temporary file first, then all renamed into place, so a failure (a full
disk) leaves the folder as it was. A manifest ``.windgraph-export.json`` in ``DIR``
records what windgraph wrote (SHA-256 of each file); an existing file that is not in it,
or was changed since, is never overwritten: the export stops before writing anything.
The plan file of a UAV an earlier export had and this one does not (a smaller fleet) is
removed if unchanged since, so the folder never holds a stale plan.
"""

from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import WindgraphError
from ..model.barriers import Circle, Polygon, any_segment_hits, polygon_parts
from ..model.edge_costs import edge_costs
from ..model.problem import Problem
from .files import check_output_folder, write_set_into_folder
from .geojson import DENSIFY_FRACTION

if TYPE_CHECKING:  # pragma: no cover
    from ..online.simulation import SimulationResult
    from ..planner import FleetPlan
    from .scenario import Scenario

#: Thinned paths keep their cost within this fraction of the unthinned path's.
THINNING_RTOL = 0.005
#: QGroundControl / MAVLink constants of the exported plans.
PLAN_FILE_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
RALLY_VERSION = 2
FENCE_ITEM_VERSION = 1
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
#: ``MAV_CMD_DO_CHANGE_SPEED`` param 1: the speed is a ground speed.
SPEED_TYPE_GROUND = 1
#: The smallest acceptance radius (m) of the waypoints (one an autopilot can reach).
ACCEPTANCE_FLOOR = 1.0
#: Decimals of the exported holds (s) and ground speeds (m/s).
TIME_DIGITS = 3
MAV_AUTOPILOT_GENERIC = 0
MAV_TYPE_GENERIC = 0
ALTITUDE_MODE_RELATIVE = 1
GROUND_STATION = "windgraph"
MANIFEST = ".windgraph-export.json"
#: Tolerance (degrees, about 1 mm) of the simplification of geofence polygons.
FENCE_SIMPLIFY = 1e-8
#: Decimals of the exported latitudes and longitudes.
DEGREE_DIGITS = 9
GEOJSON_NAME = "paths.geojson"
MAP_NAME = "map.png"


def plan_file_name(uav: int) -> str:
    return f"uav-{uav}.plan"


# --- path costs and thinning ----------------------------------------------------------
def leg_costs(problem: Problem, p: NDArray[np.float64], q: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """Cost of flying each straight leg ``p[e] -> q[e]`` (shapes (E, 2)): eq. 10 summed
    over pieces of at most one mesh size, each with the wind at its midpoint. (E,)."""
    p = np.asarray(p, dtype=float).reshape(-1, 2)
    q = np.asarray(q, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return np.zeros(0)
    d = q - p
    length = np.hypot(d[:, 0], d[:, 1])
    pieces = np.maximum(np.ceil(length / problem.grid.mesh_size - 1e-9), 1).astype(np.intp)
    leg = np.repeat(np.arange(len(p)), pieces)
    first = np.cumsum(pieces) - pieces
    k = np.arange(len(leg)) - np.repeat(first, pieces)
    frac = (k + 0.5) / pieces[leg]
    mids = p[leg] + frac[:, None] * d[leg]
    step = d[leg] / pieces[leg][:, None]
    c = edge_costs(step, problem.wind(mids), problem.control, problem.cost, mids)
    return np.add.reduceat(c, first)


def path_cost(problem: Problem, points: NDArray[np.float64]) -> float:
    """Cost of the polyline ``points`` (K, 2), leg by leg (:func:`leg_costs`)."""
    pts = np.asarray(points, dtype=float)
    return float(leg_costs(problem, pts[:-1], pts[1:]).sum())


def thin_path(problem: Problem, points: NDArray[np.float64], rtol: float = THINNING_RTOL
              ) -> NDArray[np.intp]:
    """Indices of the fewest points of ``points`` (K, 2), first and last kept, whose legs
    clear every barrier and cost at most ``(1 + rtol)`` times the whole polyline.

    Among the paths with the fewest points, the cheapest. The polyline's own legs are
    always allowed, so the answer exists (at worst every point).
    """
    pts = np.asarray(points, dtype=float)
    n = len(pts)
    if n <= 2:
        return np.arange(n)
    i, j = np.triu_indices(n, k=1)
    cost = np.full((n, n), np.inf)
    c = leg_costs(problem, pts[i], pts[j])
    if problem.barriers:
        c[any_segment_hits(problem.barriers, pts[i], pts[j])] = np.inf
    cost[i, j] = c
    own = leg_costs(problem, pts[:-1], pts[1:])
    cost[np.arange(n - 1), np.arange(1, n)] = own
    budget = float(own.sum()) * (1.0 + rtol)
    best = np.full(n, np.inf)
    best[0] = 0.0
    parents = []
    for _ in range(n - 1):  # legs used so far + 1
        total = best[:, None] + cost  # (from, to)
        parent = np.argmin(total, axis=0)
        best = total[parent, np.arange(n)]
        parents.append(parent)
        if best[-1] <= budget * (1 + 1e-12):
            break
    chain = [n - 1]
    for parent in reversed(parents):
        chain.append(int(parent[chain[-1]]))
    return np.asarray(chain[::-1], dtype=np.intp)


@dataclass(frozen=True)
class MissionPath:
    """One UAV's exported path.

    Attributes
    ----------
    uav, target_index : int
    waypoints : ndarray, shape (K, 2)
        The thinned path in the metric frame (m); ``[0]`` the start, ``[-1]`` the target.
    planned : ndarray, shape (L, 2)
        The unthinned path (start, the roadmap's nodes, target).
    cost, planned_cost : float
        :func:`path_cost` of each; ``cost <= (1 + THINNING_RTOL) planned_cost``.
    estimated_cost : float
        The roadmap's ``D`` entry the assignment used; for a separated plan, the
        schedule's cost (holds and departure delay included).
    hold : ndarray, shape (K,), or None
        A separated plan's timing (``None`` otherwise): seconds to hold at each waypoint
        once reached; ``hold[0]`` is the departure delay, ``hold[-1]`` 0.
    ground_speed : ndarray, shape (K - 1,), or None
        A separated plan's ground speed on each leg (m/s): its length over the
        schedule's time for it.
    """

    uav: int
    target_index: int
    waypoints: NDArray[np.float64]
    planned: NDArray[np.float64]
    cost: float
    planned_cost: float
    estimated_cost: float
    hold: NDArray[np.float64] | None = None
    ground_speed: NDArray[np.float64] | None = None


def mission_paths(plan: FleetPlan) -> tuple[MissionPath, ...]:
    """The thinned path of every UAV of a :class:`~windgraph.planner.FleetPlan`.

    The planned polyline of a UAV is its :class:`~windgraph.online.reference.Reference`'s
    waypoints when the plan has one (a refined route), else the roadmap's node chain.
    A separated plan's routes (``[fleet] separation``) are kept whole, not thinned, with
    their timing: the separation holds only if every UAV flies its detours, holds and
    leg speeds as scheduled (:func:`_timed_path`).
    """
    a = plan._require_assignment()
    scenario = plan.scenario
    problem = scenario.problem
    fleet = scenario.require_fleet()
    grid = problem.grid
    schedules = (None if plan.separated is None
                 else {s.uav: s for s in plan.separated.schedules})
    out = []
    for i, k in enumerate(a.targets):
        if schedules is not None:
            out.append(_timed_path(problem, i, int(k), schedules[i]))
            continue
        reference = plan.references[i] if plan.references is not None else None
        if reference is not None and reference.hold_until is not None and np.any(
                np.isfinite(reference.hold_until)):
            raise WindgraphError(f"uav {i}: its route has holds, which only a separated "
                                 "plan's schedule times ([fleet] separation); nothing to "
                                 "export")
        if reference is not None:
            route = np.asarray(reference.waypoints, dtype=float)
        else:
            nodes = plan.roadmap.path(int(plan.start_nodes[i]), int(plan.target_nodes[k]))
            if len(nodes) == 0:
                raise WindgraphError(f"uav {i}: no path to its target, nothing to export")
            route = grid.coordinates(nodes)
        planned = np.vstack([fleet.starts[i], route, fleet.targets[k]])
        keep = np.ones(len(planned), dtype=bool)  # drop repeated points (start on a node)
        keep[1:] = np.any(np.diff(planned, axis=0) != 0, axis=1)
        planned = planned[keep]
        idx = thin_path(problem, planned)
        waypoints = planned[idx]
        hits = (any_segment_hits(problem.barriers, waypoints[:-1], waypoints[1:])
                if problem.barriers else np.zeros(len(waypoints) - 1, bool))
        if hits.any():
            leg = int(np.flatnonzero(hits)[0])
            raise WindgraphError(f"uav {i}: leg {leg} of the planned path crosses a barrier "
                                 "(a start or target too close to a no-fly zone?)")
        out.append(MissionPath(i, int(k), waypoints, planned, path_cost(problem, waypoints),
                               path_cost(problem, planned), float(a.costs[i])))
    return tuple(out)


def _timed_path(problem: Problem, uav: int, target_index: int, schedule) -> MissionPath:
    """A separated plan's route (a :class:`~windgraph.fleet.deconfliction.UAVSchedule`)
    as a mission path: every waypoint, the holds (s) and the legs' ground speeds (m/s).

    A waypoint repeated in the schedule (a start on a node) is one, held as long as both.
    """
    from ..fleet.deconfliction import HOLD_EPS

    w = np.asarray(schedule.waypoints, dtype=float)
    keep = np.ones(len(w), dtype=bool)
    keep[1:] = np.any(np.diff(w, axis=0) != 0, axis=1)
    first = np.flatnonzero(keep)
    last = np.append(first[1:] - 1, len(w) - 1)  # the last of each run of one point
    points = w[first]
    reached = np.asarray(schedule.arrive, dtype=float)[first]
    reached[0] = 0.0  # at its start from the fleet's t = 0
    left = np.asarray(schedule.depart, dtype=float)[last]
    hold = left - reached
    hold[-1] = 0.0  # it holds at its target for ever
    hold[hold < HOLD_EPS] = 0.0
    if problem.barriers:  # as a thinned path is checked: never a leg through a zone
        hits = any_segment_hits(problem.barriers, points[:-1], points[1:])
        if hits.any():
            leg = int(np.flatnonzero(hits)[0])
            raise WindgraphError(f"uav {uav}: leg {leg} of the separated plan's route "
                                 "crosses a barrier (a start or target too close to a "
                                 "no-fly zone?)")
    length = np.hypot(*np.diff(points, axis=0).T)
    speed = length / (reached[1:] - left[:-1])
    cost = path_cost(problem, points)
    return MissionPath(uav, target_index, points, points, cost, cost, float(schedule.cost),
                       hold, speed)


# --- file contents ----------------------------------------------------------------------
def _require_frame(scenario):
    if scenario.frame is None:
        raise WindgraphError("domain.crs: --export needs a scenario in a known CRS (e.g. "
                             "\"EPSG:4326\"): mission files are in latitude/longitude")
    return scenario.frame


def _lonlat(scenario, positions) -> NDArray[np.float64]:
    return _require_frame(scenario).to_lonlat(np.asarray(positions, dtype=float))


def _zones_lonlat(scenario) -> tuple[list[list[list[float]]], list[tuple[list[float], float]]]:
    """No-fly zones as WGS 84 rings ([lat, lon] vertices) and circles ((lat, lon), r)."""
    problem = scenario.problem
    b = problem.grid.bounds
    import shapely

    box = shapely.box(b[0, 0], b[1, 0], b[0, 1], b[1, 1])
    step = DENSIFY_FRACTION * float(np.max(b[:, 1] - b[:, 0]))
    polygons: list[list[list[float]]] = []
    circles: list[tuple[list[float], float]] = []
    for barrier in scenario.no_fly_zones:  # their own outlines, not grown by the clearance
        if isinstance(barrier, Circle):
            lon, lat = _lonlat(scenario, barrier.center)
            circles.append(([_deg(lat), _deg(lon)], float(barrier.radius)))
            continue
        shape = barrier.as_polygon(b)
        if not isinstance(barrier, Polygon):
            shape = shape.intersection(box)
        for part in polygon_parts(shape):
            # an autopilot reads a fence's edges as straight in lat/lon: the zone's, straight
            # in the metric frame (a polygon barrier's), are densified there; simplified in
            # lat/lon, a GeoJSON zone's own vertices come back (densified along lat/lon when
            # read), and so do a small zone's (its edges' curvature below FENCE_SIMPLIFY)
            part = shapely.segmentize(part, step)
            ll = shapely.Polygon(
                _lonlat(scenario, np.asarray(part.exterior.coords)),
                [_lonlat(scenario, np.asarray(h.coords)) for h in part.interiors])
            # a fence polygon has no holes: a zone with one is fenced as pieces without
            for piece in hole_free_parts(ll.simplify(FENCE_SIMPLIFY)):
                ring = np.asarray(piece.exterior.coords)
                polygons.append([[_deg(la), _deg(lo)] for lo, la in ring[:-1]])
    return polygons, circles


def hole_free_parts(polygon) -> list:
    """Polygons without holes whose union is the shapely ``polygon`` (a geofence polygon,
    and a filled outline, cannot have a hole).

    Cut along the vertical line through a point inside each hole (shapely's
    ``split``), so no piece keeps a hole; a polygon without holes is returned as is.
    """
    import shapely
    from shapely.ops import split

    if polygon.is_empty:
        return []
    if not polygon.interiors:
        return [polygon]
    _, low, _, high = polygon.bounds
    pad = high - low + 1.0
    cuts = shapely.MultiLineString([
        [(x, low - pad), (x, high + pad)]
        for x in sorted({shapely.Polygon(h).representative_point().x
                         for h in polygon.interiors})])
    out = []
    for piece in split(polygon, cuts).geoms:
        if piece.interiors:  # not expected: every hole is cut
            raise WindgraphError("a no-fly zone with holes could not be cut into a geofence "
                                 "of polygons without holes")
        out.append(piece)
    return out


def acceptance_radius(scenario: Scenario) -> float:
    """The waypoints' acceptance radius (m): the mesh size, but no more than the
    ``[mission] clearance`` where there are no-fly zones.

    An autopilot that counts a waypoint reached within this radius and turns for the next
    one cuts the corner by at most the radius (``R |sin(turn)|``); the planned path keeps
    the clearance from the zones, so the cut stays out of them. It is never below
    :data:`ACCEPTANCE_FLOOR` (an autopilot needs a radius it can reach), so a clearance
    under that (or none: the path may touch a zone) does not keep a cut corner out.
    """
    mesh = float(scenario.problem.grid.mesh_size)
    if not scenario.no_fly_zones:
        return max(mesh, ACCEPTANCE_FLOOR)
    clearance = 0.0 if scenario.mission is None else float(scenario.mission.clearance)
    return max(min(mesh, clearance), ACCEPTANCE_FLOOR)


def _deg(x: float) -> float:
    """Degrees rounded to DEGREE_DIGITS decimals (1e-9 degree is about 0.1 mm)."""
    return round(float(x), DEGREE_DIGITS)


def qgc_plan(scenario: Scenario, path: MissionPath) -> dict[str, Any]:
    """The QGroundControl plan (a JSON-ready dict) of one UAV's path."""
    if scenario.mission is None:
        raise WindgraphError("mission.altitude: --export needs a [mission] section with the "
                             "flight altitude")
    altitude = float(scenario.mission.altitude)
    accept = acceptance_radius(scenario)
    ll = _lonlat(scenario, path.waypoints)
    items: list[dict[str, Any]] = []
    for k, (lon, lat) in enumerate(ll):
        hold = 0.0 if path.hold is None else round(float(path.hold[k]), TIME_DIGITS)
        items.append({
            "AMSLAltAboveTerrain": None,
            "Altitude": altitude,
            "AltitudeMode": ALTITUDE_MODE_RELATIVE,
            "autoContinue": True,
            "command": MAV_CMD_NAV_WAYPOINT,
            "doJumpId": len(items) + 1,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "params": [hold, accept, 0, None, _deg(lat), _deg(lon), altitude],
            "type": "SimpleItem",
        })
        if path.ground_speed is not None and k < len(path.ground_speed):
            # the next leg's scheduled ground speed (a separated plan's timing)
            items.append({
                "autoContinue": True,
                "command": MAV_CMD_DO_CHANGE_SPEED,
                "doJumpId": len(items) + 1,
                "frame": MAV_FRAME_MISSION,
                "params": [SPEED_TYPE_GROUND,
                           round(float(path.ground_speed[k]), TIME_DIGITS), -1, 0, 0, 0, 0],
                "type": "SimpleItem",
            })
    polygons, circles = _zones_lonlat(scenario)
    speed = float(scenario.problem.control.max_speed)
    tlon, tlat = ll[-1]
    return {
        "fileType": "Plan",
        "version": PLAN_FILE_VERSION,
        "groundStation": GROUND_STATION,
        "mission": {
            "version": MISSION_VERSION,
            "firmwareType": MAV_AUTOPILOT_GENERIC,
            "vehicleType": MAV_TYPE_GENERIC,
            "globalPlanAltitudeMode": ALTITUDE_MODE_RELATIVE,
            "cruiseSpeed": speed,
            "hoverSpeed": speed,
            "items": items,
            "plannedHomePosition": [_deg(ll[0][1]), _deg(ll[0][0]), 0],
        },
        "geoFence": {
            "version": GEOFENCE_VERSION,
            "polygons": [{"version": FENCE_ITEM_VERSION, "inclusion": False, "polygon": ring}
                         for ring in polygons],
            "circles": [{"version": FENCE_ITEM_VERSION, "inclusion": False,
                         "circle": {"center": c, "radius": r}} for c, r in circles],
        },
        "rallyPoints": {"version": RALLY_VERSION,
                        "points": [[_deg(tlat), _deg(tlon), altitude]]},
    }


def paths_geojson(scenario: Scenario, paths: tuple[MissionPath, ...],
                  flights: SimulationResult | None = None) -> dict[str, Any]:
    """An RFC 7946 FeatureCollection: a LineString (lon, lat) per UAV, costs in properties.

    ``flights`` (a :class:`~windgraph.online.simulation.SimulationResult`) adds each
    UAV's simulated outcome.
    """
    features = []
    fleet = scenario.require_fleet()
    for path in paths:
        ll = _lonlat(scenario, path.waypoints)
        target = _lonlat(scenario, fleet.targets[path.target_index])
        props: dict[str, Any] = {
            "uav": path.uav,
            "target_index": path.target_index,
            "target": [_deg(target[0]), _deg(target[1])],
            "objective": scenario.problem.cost.kind,
            "cost": path.cost,
            "planned_cost": path.planned_cost,
            "estimated_cost": path.estimated_cost,
            "waypoints": len(path.waypoints),
        }
        if path.hold is not None and path.ground_speed is not None:  # a separated plan's
            props.update(departure_delay=float(path.hold[0]),
                         holds=[float(h) for h in path.hold],
                         ground_speeds=[float(v) for v in path.ground_speed])
        if flights is not None:
            f = flights.flights[path.uav]
            props.update(arrived=bool(f.arrived), realised_cost=float(f.realised_cost))
        line = [[_deg(x), _deg(y)] for x, y in ll]
        if len(line) == 1:  # a UAV that starts at its target: RFC 7946 needs two positions
            line = line * 2
        features.append({"type": "Feature", "properties": props,
                         "geometry": {"type": "LineString", "coordinates": line}})
    return {"type": "FeatureCollection", "features": features}


# --- the map figure ------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class MissionMap:
    """What the mission map shows, in the scenario's coordinates; ``.plot(ax)`` draws it.

    Attributes
    ----------
    lattice : ndarray, shape (Q, Q, 2)
        Positions where the wind is drawn.
    wind : ndarray, shape (Q, Q, 2)
        The wind there (m/s), as (east, north) components for a geographic scenario.
    paths : list of ndarray (K_i, 2)
        Each UAV's waypoints.
    zones : list of ndarray (V, 2)
        The no-fly zones' outlines.
    margins : list of ndarray (V, 2)
        The zones grown by ``[mission] clearance`` (what the planner avoided); empty
        without a clearance.
    starts, targets : ndarray, shape (M, 2)
    labels : list of str
        One per path.
    geographic : bool
    """

    lattice: NDArray[np.float64]
    wind: NDArray[np.float64]
    paths: list[NDArray[np.float64]]
    zones: list[NDArray[np.float64]]
    starts: NDArray[np.float64]
    targets: NDArray[np.float64]
    labels: list[str] = field(default_factory=list)
    geographic: bool = False
    margins: list[NDArray[np.float64]] = field(default_factory=list)

    @classmethod
    def compute(cls, scenario, paths: tuple[MissionPath, ...], quiver: int = 21) -> MissionMap:
        problem = scenario.problem
        b = problem.grid.bounds
        g = np.stack(np.meshgrid(np.linspace(b[0, 0], b[0, 1], quiver),
                                 np.linspace(b[1, 0], b[1, 1], quiver), indexing="xy"), axis=-1)
        w = problem.wind(g)
        to = scenario.to_scenario_coords
        frame = scenario.frame
        geographic = bool(frame is not None and frame.geographic)
        lattice = to(g)
        if geographic:
            east, north = frame.unit_vectors(lattice)
            w = np.stack([np.sum(w * east, -1), np.sum(w * north, -1)], axis=-1)
        def outlines(barriers, filled: bool) -> list[NDArray[np.float64]]:
            """Rings to fill (pieces without holes: a hole is not filled) or to draw."""
            out = []
            for barrier in barriers:
                for part in polygon_parts(barrier.as_polygon(b)):
                    rings = ([piece.exterior for piece in hole_free_parts(part)] if filled
                             else [part.exterior, *part.interiors])
                    out += [to(np.asarray(ring.coords)) for ring in rings]
            return out

        zones = outlines(scenario.no_fly_zones, filled=True)
        margins = [] if scenario.zones is None else outlines(problem.barriers, filled=False)
        fleet = scenario.require_fleet()
        a = {p.uav: p.target_index for p in paths}
        return cls(lattice, w, [to(p.waypoints) for p in paths], zones, to(fleet.starts),
                   to(fleet.targets[[a[i] for i in sorted(a)]]),
                   [f"UAV {p.uav}: {p.cost:.1f} ({len(p.waypoints)} waypoints)" for p in paths],
                   geographic, margins)

    def plot(self, ax=None) -> dict[str, Any]:
        """Draw on ``ax`` (new axes if None); returns the artists."""
        from ..paper.figures import _axes

        ax = _axes(ax)
        out: dict[str, Any] = {}
        q = self.lattice
        speed = np.hypot(self.wind[..., 0], self.wind[..., 1])
        out["wind"] = ax.quiver(q[..., 0], q[..., 1], self.wind[..., 0], self.wind[..., 1],
                                speed, cmap="Blues", angles="uv", width=0.003, zorder=0,
                                # calm air: no arrows to scale to (matplotlib divides by 0)
                                scale=None if np.any(speed > 0) else 1.0)
        out["zones"] = [ax.fill(z[:, 0], z[:, 1], color="0.5", alpha=0.5, lw=0, zorder=1)[0]
                        for z in self.zones]
        out["margins"] = [ax.plot(z[:, 0], z[:, 1], "--", color="0.45", lw=0.8, zorder=1)[0]
                          for z in self.margins]
        out["paths"] = []
        for p, label in zip(self.paths, self.labels, strict=True):
            (line,) = ax.plot(p[:, 0], p[:, 1], "-o", ms=3, lw=1.6, zorder=3, label=label)
            out["paths"].append(line)
        ax.plot(self.starts[:, 0], self.starts[:, 1], "ko", ms=5, zorder=4)
        ax.plot(self.targets[:, 0], self.targets[:, 1], "k*", ms=10, zorder=4)
        ax.set_xlim(q[..., 0].min(), q[..., 0].max())
        ax.set_ylim(q[..., 1].min(), q[..., 1].max())
        if self.geographic:
            ax.set_aspect(1.0 / np.cos(np.deg2rad(float(q[..., 1].mean()))))
            ax.set_xlabel("longitude (deg)")
            ax.set_ylabel("latitude (deg)")
        else:
            ax.set_aspect("equal")
            ax.set_xlabel("$x_1$ (m)")
            ax.set_ylabel("$x_2$ (m)")
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.06), ncol=2, fontsize=7,
                  frameon=False)
        return out


def _figure_bytes(mission_map: MissionMap) -> bytes:
    from ..paper.figures import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 7))
    try:
        mission_map.plot(ax)
        ax.set_title("planned paths over the wind (m/s); dashed: zones + clearance",
                     fontsize=9, loc="right")
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    finally:
        plt.close(fig)
    return buf.getvalue()


# --- writing --------------------------------------------------------------------------------
def check_export_dir(directory: str | os.PathLike, names: list[str]) -> Path:
    """Refuse (before anything is written) a folder where writing ``names`` would
    overwrite a file windgraph did not write, or changed since it wrote it."""
    return check_output_folder(directory, names, option="--export", manifest=MANIFEST)


def export_names(scenario: Scenario) -> list[str]:
    """The files ``--export`` writes for a scenario."""
    n = len(scenario.require_fleet().starts)
    return [*(plan_file_name(i) for i in range(n)), GEOJSON_NAME, MAP_NAME]


def check_export(scenario: Scenario, directory: str | os.PathLike) -> Path:
    """Everything ``--export`` needs, checked before any work is done or file written."""
    if scenario.mission is None:
        raise WindgraphError("mission.altitude: --export needs a [mission] section with the "
                             "flight altitude")
    _require_frame(scenario)
    from ..paper.figures import _pyplot

    _pyplot()  # the map needs matplotlib
    return check_export_dir(directory, export_names(scenario))


def export_mission(plan: FleetPlan, directory: str | os.PathLike,
                   flights: SimulationResult | None = None) -> list[Path]:
    """Write the mission files of a plan into ``directory`` (see the module docstring).

    Returns the paths written. Every content is computed and every existing file checked
    before the first one is written.
    """
    scenario = plan.scenario
    d = check_export(scenario, directory)
    paths = mission_paths(plan)
    contents: dict[str, bytes] = {}
    for path in paths:
        contents[plan_file_name(path.uav)] = (
            json.dumps(qgc_plan(scenario, path), indent=4) + "\n").encode()
    contents[GEOJSON_NAME] = (json.dumps(paths_geojson(scenario, paths, flights), indent=2)
                              + "\n").encode()
    contents[MAP_NAME] = _figure_bytes(MissionMap.compute(scenario, paths))
    return write_set_into_folder(d, contents, option="--export", manifest=MANIFEST,
                                 retire=_is_plan_file_name)


def _is_plan_file_name(name: str) -> bool:
    """Whether ``name`` is that of a UAV's plan file (:func:`plan_file_name`)."""
    return re.fullmatch(r"uav-\d+\.plan", name) is not None

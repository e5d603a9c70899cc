"""The ``windgraph`` command line.

::

    windgraph costs     SCENARIO.toml [--method dijkstra|floyd-warshall] [--json]
    windgraph plan      SCENARIO.toml [--assignment permutations|hungarian|bottleneck|fixed]
                                      [--json] [--refine] [--export DIR]
    windgraph simulate  SCENARIO.toml [--dt 0.001] [--mode waypoint|nearest] [--json]
                                      [--trajectories FILE.csv|FILE.npz] [--refine]
                                      [--export DIR]
    windgraph roadmap   SCENARIO.toml --out FILE [--targets fleet|all|POSITIONS.csv|.npy]
                                      [--format npz|dir] [--dtype float32] [--workers N]
    windgraph plot      SCENARIO.toml --out FILE.png   (routes; a separated plan's holds and
                                      resolved conflicts)
    windgraph reproduce [--out DIR]

``costs``, ``plan`` and ``simulate`` take ``--roadmap FILE`` to reuse (or create) a saved
roadmap, so the off-line part is paid once. ``plan`` and ``simulate`` take ``--refine``:
every (UAV, target) pair is refined from the graph's route toward the true optimum, the
targets are assigned on the refined costs and the UAVs fly their refined trajectories
(JSON records add ``graph_cost``, ``refine_status``, ``refine_reason``,
``refine_converged``, ``refine_stopped`` and ``refine_lower_bound``; ``estimated_cost`` is
then the refined estimate). Errors in the input are reported on one line
with exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__
from .errors import WindgraphError
from .options import ASSIGNMENT_METHODS, DEFAULT_MEMORY_LIMIT, GUIDANCE_MODES
from .options import SHORTEST_PATH_METHODS as METHODS

if TYPE_CHECKING:  # pragma: no cover
    from .io.scenario import Scenario
    from .offline.graph import Graph
    from .planner import FleetPlan

# Each command imports what it needs when it runs (numpy, scipy, shapely, the planner):
# ``windgraph --help`` loads none of them, and no command loads optimal/ or paper/
# unless it uses them.

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2, as for every other input error
        self.exit(EXIT_USAGE, f"windgraph: error: {message}\n")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _gib(text: str) -> float:
    """A memory limit in GiB: a finite number > 0, at most MAX_MEMORY_LIMIT."""
    value = _positive_float(text)
    from .resources import MAX_MEMORY_LIMIT  # light: numpy only when the flag is given

    if value * 2**30 > MAX_MEMORY_LIMIT:
        raise argparse.ArgumentTypeError(
            f"must be at most {MAX_MEMORY_LIMIT / 2**30:g} GiB, got {text!r}")
    return value


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def json_dumps(record: Any) -> str:
    """Strictly valid JSON of a record (see :func:`windgraph.io.strict_json.json_dumps`)."""
    from .io.strict_json import json_dumps as strict

    return strict(record)


def _say(text: str, stream: str = "stdout") -> None:
    """Print to stdout (results) or stderr (messages); a closed stream raises OSError."""
    f = sys.stdout if stream == "stdout" else sys.stderr
    if f is None:  # the descriptor was closed when Python started
        if stream == "stdout":
            raise OSError(9, "standard output is closed")
        return
    if stream == "stdout":
        print(text, file=f)
        return
    try:  # a message that cannot be shown is not a reason to stop
        print(text, file=f, flush=True)
    except (OSError, ValueError):
        pass


def _error(message: str) -> None:
    """The one-line error on stderr; silent when stderr is closed or gone."""
    try:
        if sys.stderr is not None:
            print(f"windgraph: error: {message}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="windgraph",
        description="Path planning for UAV fleets in a steady wind: shortest paths on a "
                    "wind-weighted directed graph (off-line), target assignment and eq. 11 "
                    "guidance (on-line).",
        epilog="Start with: windgraph reproduce (the paper's Section 4), or windgraph plan "
               "examples/time_s1.toml. Scenario format: docs/scenario.md.",
    )
    parser.add_argument("--version", action="version", version=f"windgraph {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def scenario_command(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("scenario", help="scenario file (TOML)")
        p.add_argument("--method", choices=METHODS, default="dijkstra",
                       help="shortest-path method (default: dijkstra to the targets)")
        p.add_argument("--memory-limit", type=_gib, metavar="GIB",
                       default=DEFAULT_MEMORY_LIMIT / 2**30,
                       help="refuse work estimated to need more memory (default: %(default)g)")
        p.add_argument("--roadmap", metavar="FILE",
                       help="reuse this saved roadmap when it matches; else build and save it")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        return p

    scenario_command("costs", "estimated cost from every start to every target")
    refine_help = ("refine every (UAV, target) pair toward the true optimum, assign on the "
                   "refined costs and fly the refined trajectories")
    export_help = ("write per UAV a QGroundControl mission (uav-<i>.plan), the paths as "
                   "GeoJSON (paths.geojson) and a map (map.png) into DIR; needs [domain] crs "
                   "and [mission] altitude")
    p = scenario_command("plan", "assign targets to UAVs")
    p.add_argument("--assignment", choices=ASSIGNMENT_METHODS,
                   help="assignment rule (default: the scenario's fleet.assignment)")
    p.add_argument("--refine", action="store_true", help=refine_help)
    p.add_argument("--export", metavar="DIR", help=export_help)
    p = scenario_command("simulate", "plan, then fly the fleet under the guidance law")
    p.add_argument("--assignment", choices=ASSIGNMENT_METHODS,
                   help="assignment rule (default: the scenario's fleet.assignment)")
    p.add_argument("--refine", action="store_true", help=refine_help)
    p.add_argument("--dt", type=_positive_float, help="time step (default: scenario or 0.001)")
    p.add_argument("--mode", choices=GUIDANCE_MODES, default="waypoint",
                   help="guidance law (default: waypoint; 'nearest' is eq. 11 literally)")
    p.add_argument("--trajectories", metavar="FILE",
                   help="write every trajectory to FILE (.csv: uav,t,x1,x2,u1,u2; or .npz)")
    p.add_argument("--export", metavar="DIR", help=export_help)

    p = scenario_command("plot", "draw the plan: routes, and for a separated fleet its holds "
                                 "and the conflicts it resolved")
    p.add_argument("--out", required=True, metavar="FILE.png", help="image to write (.png)")

    p = sub.add_parser("roadmap", help="build the off-line part once and save it",
                       description="Build a roadmap (target fields) and save it; plan and "
                                   "simulate reuse it with --roadmap.")
    p.add_argument("scenario", help="scenario file (TOML)")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="output: an .npz file, or a directory field store with --format dir")
    p.add_argument("--targets", default="fleet", metavar="WHICH",
                   help="'fleet' (the scenario's targets, default), 'all' (every node: all "
                        "pairs), or a file of target positions in the scenario's coordinates "
                        "(.csv with two columns x1,x2, or .npy of shape (K, 2))")
    p.add_argument("--method", choices=METHODS, default="dijkstra")
    p.add_argument("--format", choices=("npz", "dir"), default="npz",
                   help="npz file, or a directory store written field by field (for many "
                        "targets; memory-mapped when read)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64",
                   help="of the stored costs (float32 halves them, relative error 6e-8)")
    p.add_argument("--workers", type=_workers, metavar="N", help="cores to use (default: all)")
    p.add_argument("--memory-limit", type=_gib, metavar="GIB",
                   default=DEFAULT_MEMORY_LIMIT / 2**30,
                   help="refuse work estimated to need more memory (default: %(default)g)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("reproduce", help="reproduce the paper's Section 4 (tables, figures)",
                       description="Reproduce Section 4: Tables 1-2, Figures 2-3, convergence.")
    p.add_argument("--out", default="paper-results", metavar="DIR",
                   help="output folder (default: %(default)s)")
    p.add_argument("--dt", type=_positive_float, default=1e-3,
                   help="simulation time step (default: %(default)g, as in the paper)")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    return parser


def _scipy_first() -> None:
    """Under an address-space limit (``ulimit -v``), import scipy's shortest paths now,
    before the graph and the fields are allocated, as the commands did before scipy was
    imported where used: OpenBLAS, which they load, retries its initial mmap forever
    where a large graph left it too little room (a hang, where the command ended in an
    out-of-memory error)."""
    from .forking import address_space_limited

    if address_space_limited():
        import scipy.sparse.csgraph  # noqa: F401


def _plan(args: argparse.Namespace, scenario: Scenario, assign_targets: bool) -> FleetPlan:
    _scipy_first()
    memory_limit = int(args.memory_limit * 2**30)
    graph = None
    if args.method != "implicit" and (args.roadmap is None
                                      or not os.path.lexists(args.roadmap)):
        graph = _graph_while_loading(scenario, args.method, memory_limit)
    from .planner import plan_fleet, scenario_roadmap

    def notify(msg: str) -> None:
        _say(f"windgraph: {msg}", "stderr")

    roadmap = scenario_roadmap(scenario, method=args.method, memory_limit=memory_limit,
                               path=args.roadmap, notify=notify, graph=graph)
    return plan_fleet(scenario, roadmap=roadmap, assign_targets=assign_targets,
                      memory_limit=memory_limit,
                      assignment=getattr(args, "assignment", None),
                      refine=getattr(args, "refine", False))


def _graph_while_loading(scenario: Scenario, method: str, memory_limit: int
                         ) -> Graph | None:
    """The scenario's graph, built by a forked worker while this process imports scipy's
    shortest paths (:mod:`windgraph.offline.background`: the two take about as long, and
    a fresh process pays both); ``None`` where no worker can fork, or scipy is loaded
    already, or the roadmap of ``method`` would be refused (the caller then builds the
    graph, or says why not, as it always has)."""
    if "scipy.sparse.csgraph" in sys.modules:
        return None
    import numpy as np

    from .offline.background import BackgroundGraph
    from .offline.roadmap import _check_build_resources

    try:
        # Roadmap.build counts a given graph as built already: its estimate of the
        # roadmap this graph is for (fields and graph together, as scenario_roadmap
        # builds it) is checked here first, so that --memory-limit refuses what it did
        problem = scenario.problem
        targets = problem.grid.nearest_node(scenario.require_fleet().targets)
        n_roots = (problem.grid.n_nodes if method == "floyd-warshall"
                   else len(np.unique(targets)))
        _check_build_resources(problem, method, n_roots, np.float64, 1, memory_limit,
                               None, None)
        pending = BackgroundGraph.start(problem, memory_limit=memory_limit)
    except WindgraphError:  # the build in the caller says why, as it always has
        return None
    if pending is None:
        return None
    with pending:
        import scipy.sparse.csgraph  # noqa: F401 - meanwhile: what the shortest paths

        from . import planner  # noqa: F401 - and the planner need

        return pending.result()


def _fmt(x: float, width: int = 10) -> str:
    return f"{x:{width}.4f}" if math.isfinite(x) else f"{'unreach.':>{width}}"


def _point(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _check_export(args: argparse.Namespace, scenario: Scenario) -> None:
    if args.export:
        from .io.mission import check_export

        check_export(scenario, args.export)  # before the work, not after


def _export(args: argparse.Namespace, plan: FleetPlan, flights=None) -> None:
    if args.export:
        from .io.mission import export_mission

        written = export_mission(plan, args.export, flights)
        _say(f"windgraph: wrote {len(written)} files into {args.export}", "stderr")


def cmd_costs(args: argparse.Namespace) -> int:
    from .io.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    plan = _plan(args, scenario, assign_targets=False)
    if args.json:
        _say(json_dumps(plan.costs_dict()))
        return 0
    fleet = scenario.require_fleet()
    to = scenario.to_scenario_coords
    info = plan.roadmap.info
    edges = info.get("edges")
    edges_text = "implicit (unstored)" if edges is None else str(edges)
    _say(f"{info.get('nodes')} nodes, {edges_text} edges; estimated cost "
          f"({scenario.problem.cost.kind}) from each start (row) to each target (column)")
    header = "".join(f"{_point(t):>16}" for t in to(fleet.targets))
    _say(f"{'start':>18}{header}")
    for i, row in enumerate(plan.cost_matrix):
        _say(f"{_point(to(fleet.starts[i])):>18}" + "".join(f"{_fmt(c, 16)}" for c in row))
    return 0


def cmd_plan(args: argparse.Namespace) -> int:
    from .io.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    _check_export(args, scenario)
    plan = _plan(args, scenario, assign_targets=True)
    record = plan.plan_dict()
    _export(args, plan)
    if args.json:
        _say(json_dumps(record))
        return 0
    refined = plan.refined is not None
    _say(f"assignment: {record['method']} (objective: {record['objective']})"
          + (", on refined costs" if refined else ""))
    if plan.separated is not None:
        _print_separated(record)
        return 0
    _say(f"{'uav':>4} {'start':>18} {'target':>18} {'estimated cost':>15}"
          + (f" {'graph cost':>11} refinement" if refined else ""))
    for row in record["assignment"]:
        _say(f"{row['uav']:>4} {_point(row['start']):>18} {_point(row['target']):>18} "
              f"{row['estimated_cost']:>15.4f}" + (_refine_text(row) if refined else ""))
    _say(f"total {record['total_cost']:.4f}, largest {record['makespan']:.4f}")
    return 0


def _refine_text(row: dict[str, Any]) -> str:
    graph = row["graph_cost"]
    why = (f" ({row['refine_reason']})" if row["refine_reason"] else
           "" if row["refine_converged"] or row["refine_status"] != "refined" else
           f" (not converged: the next level's NLP failed, {row['refine_stopped']})"
           if row["refine_stopped"] else
           " (not converged: raise [refine] max_segments, or resolve_segments)")
    bound, cost = row["refine_lower_bound"], row["estimated_cost"]
    if bound is not None and 0 < bound < math.inf and cost is not None and math.isfinite(cost):
        # certified (windgraph.refine.bounds): no path costs less than the bound
        why += f", at most {max(100 * (cost / bound - 1), 0.0):.2g} % above the optimum"
    return f" {_fmt(graph, 11)} {row['refine_status']}{why}"


def _distance(x: float | None) -> str:
    return "none (a single UAV)" if x is None else f"{x:.4f}"


def _print_separated(record: dict[str, Any]) -> None:
    sep = record["separation"]
    _say(f"separation {sep['separation']:g} ({sep['method']}, planned with "
          f"{sep['planning_separation']:g}); {len(sep['resolved_conflicts'])} conflict(s) of "
          f"the unconstrained plan resolved")
    _say(f"{'uav':>4} {'start':>18} {'target':>18} {'optimum':>9} {'planned':>9} "
          f"{'delay':>8} {'holds':>6} {'hold cost':>9} {'detour':>9}")
    for row in record["assignment"]:
        _say(f"{row['uav']:>4} {_point(row['start']):>18} {_point(row['target']):>18} "
              f"{row['unconstrained_cost']:9.4f} {row['cost']:9.4f} "
              f"{row['departure_delay']:8.3f} {len(row['holds']):>6} {row['hold_cost']:9.4f} "
              f"{row['detour_cost']:9.4f}")
        for h in row["holds"]:
            _say(f"{'':>6}hold at {_point(h['position'])} from t = {h['from']:.3f} "
                  f"until {h['until']:.3f}")
        if not row["can_hover_at_target"]:
            _say(f"{'':>6}note: the wind at its target is stronger than its control: it "
                 "cannot hover there, only land (the others keep clear of it there)")
    _say(f"total {sep['total_cost']:.4f} (unconstrained {sep['unconstrained_total_cost']:.4f}, "
          f"+{100 * sep['added_cost_fraction']:.2f} %), planned min separation "
          f"{_distance(sep['planned_min_separation'])}")


def cmd_simulate(args: argparse.Namespace) -> int:
    from .io.scenario import load_scenario
    from .planner import flight_record, fly

    if args.trajectories is not None:
        from .io.export import check_trajectory_path

        check_trajectory_path(args.trajectories)  # before the flight, not after
    scenario = load_scenario(args.scenario)
    _check_export(args, scenario)
    plan = _plan(args, scenario, assign_targets=True)
    options: dict[str, Any] = {"mode": args.mode}
    if args.dt is not None:
        options["dt"] = args.dt
    result = fly(plan, **options)
    if args.trajectories is not None:
        from .io.export import write_trajectories

        common = plan.separated is not None
        if scenario.frame is None:
            write_trajectories(result, args.trajectories, common_times=common)
        else:
            names = ("lon", "lat") if scenario.frame.geographic else ("x1", "x2")
            write_trajectories(result, args.trajectories, scenario.to_scenario_coords, names,
                               common_times=common)
    _export(args, plan, result)
    record = flight_record(plan, result)
    record["mode"] = args.mode
    for row in record["uavs"]:
        row.update(plan.refine_record(row["uav"]))
    kept = True
    if plan.separated is not None:
        from .fleet.flown import flown_separation

        flown = flown_separation(result)
        separation = plan.separated.separation
        kept = flown.keeps(separation)
        for row, d, schedule in zip(record["uavs"], flown.per_uav,
                                    plan.separated.schedules, strict=True):
            row["min_separation"] = float(d) if math.isfinite(d) else None
            row["unconstrained_cost"] = schedule.unconstrained_cost
        record["min_separation"] = flown.fleet if math.isfinite(flown.fleet) else None
        record["separation"] = separation
        record["separation_kept"] = bool(kept)
    if args.json:
        _say(json_dumps(record))
    else:
        refined = plan.refined is not None
        guidance = "refined trajectories (references)" if refined else args.mode
        _say(f"dt = {result.dt:g}, guidance: {guidance}, objective: {result.objective}")
        _say(f"{'uav':>4} {'target':>16} {'arrived':>8} {'time':>9} {'fuel':>9} "
              f"{'length':>9} {'realised':>9} {'estimated':>9}"
              + (f" {'graph cost':>11} refinement" if refined else ""))
        for f, row in zip(result.flights, record["uavs"], strict=True):
            target = _point(scenario.to_scenario_coords(f.target))
            _say(f"{f.uav:>4} {target:>16} {'yes' if f.arrived else 'NO':>8} "
                  f"{f.time:9.3f} {f.fuel:9.3f} {f.path_length:9.3f} {f.realised_cost:9.4f} "
                  f"{f.estimated_cost:9.4f}" + (_refine_text(row) if refined else "")
                  + ("" if f.arrived else f"  ({f.reason})"))
        if plan.separated is not None:
            _say(f"flown min separation {_distance(record['min_separation'])} (required "
                 f"{record['separation']:g}): {'kept' if kept else 'VIOLATED'}")
    return 0 if result.all_arrived and kept else 1


def cmd_plot(args: argparse.Namespace) -> int:
    from .io.scenario import load_scenario

    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise WindgraphError(f"--out {args.out!r}: expected a .png file")
    from .io.files import check_overwrite

    check_overwrite(out, "figure-png")  # before the work: only a figure windgraph wrote
    scenario = load_scenario(args.scenario)
    plan = _plan(args, scenario, assign_targets=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .io.files import FIGURE_METADATA, atomic_write

    ax = plan.plot()
    atomic_write(out, lambda f: ax.figure.savefig(f, format="png", dpi=110,
                                                  metadata=FIGURE_METADATA),
                 kind="figure-png")
    plt.close(ax.figure)
    if plan.separated is not None:
        _say(f"wrote {args.out}: {len(plan.separated.schedules)} separated routes, "
              f"{len(plan.separated.resolved_conflicts)} resolved conflicts")
    else:
        _say(f"wrote {args.out}: {len(plan.start_nodes)} routes")
    return 0


def _domain_as_written(scenario: Scenario) -> list:
    """The domain's bounds in the scenario's coordinates (its file's, for a CRS)."""
    bounds = scenario.problem.grid.bounds
    if scenario.frame is not None:
        bounds = scenario.raw.get("domain", {}).get("bounds", bounds)
    return [[float(v) for v in row] for row in bounds]


def _target_nodes(args: argparse.Namespace, scenario: Scenario):
    """The root nodes of ``roadmap --targets``: ``None`` (all), the fleet's targets' or
    those of the positions in a file (row ``i`` is its ``i``-th position, from 0)."""
    import warnings

    import numpy as np

    from .validation import point_text

    grid = scenario.problem.grid
    if args.targets == "all":
        return None
    if args.targets == "fleet":
        return grid.nearest_node(scenario.require_fleet().targets)
    path = Path(args.targets)
    suffix = path.suffix.lower()
    if suffix not in (".npy", ".csv"):
        raise WindgraphError(f"--targets {args.targets!r}: expected 'fleet', 'all', or a "
                             ".csv or .npy file of positions")
    limit = int(args.memory_limit * 2**30)
    try:
        if suffix == ".npy":  # untrusted: the header's shape is checked before reading
            from .fields.store import read_npy_header
            from .resources import check_memory

            header = read_npy_header(path)
            if len(header.shape) != 2 or header.shape[1:] != (2,) or \
                    header.dtype.kind not in "iuf":
                raise WindgraphError(f"--targets {args.targets!r}: expected numbers of shape "
                                     f"(K, 2), got {header.dtype} of shape {header.shape}")
            check_memory(header.nbytes, limit, f"--targets {args.targets!r}",
                         "give fewer target positions")
            positions = np.load(path, allow_pickle=False)
        else:
            from .resources import check_memory

            check_memory(8 * path.stat().st_size, limit, f"--targets {args.targets!r}",
                         "give fewer target positions")
            with warnings.catch_warnings():  # an empty file: refused below, in one line
                warnings.simplefilter("ignore", UserWarning)
                positions = np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError as exc:
        if isinstance(exc, WindgraphError):
            raise
        raise WindgraphError(f"--targets {args.targets!r}: cannot read positions: {exc}") from None
    if positions.size == 0:
        raise WindgraphError(f"--targets {args.targets!r}: holds no positions (expected K >= 1 "
                             "rows x1,x2)")
    if positions.ndim != 2 or positions.shape[1] != 2 or not np.all(np.isfinite(positions)):
        raise WindgraphError(f"--targets {args.targets!r}: expected finite positions of shape "
                             f"(K, 2), got shape {positions.shape}")
    written = positions  # in the scenario's coordinates, as its fleet's (lon/lat in a CRS)
    if scenario.frame is not None:
        positions = scenario.frame.to_metric(positions)
    outside = ~grid.contains(positions)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        raise WindgraphError(f"--targets {args.targets!r}: row {i} {point_text(written[i])} "
                             f"is outside the domain {_domain_as_written(scenario)}")
    blocked = scenario.problem.blocked(positions)  # as the scenario's fleet targets are
    if np.any(blocked):
        i = int(np.flatnonzero(blocked)[0])
        j = next(k for k, b in enumerate(scenario.problem.barriers) if b.contains(positions[i]))
        raise WindgraphError(f"--targets {args.targets!r}: row {i} {point_text(written[i])} "
                             f"is inside a barrier (barrier {j})")
    return grid.nearest_node(positions)


class _ProgressBar:
    """``progress(done, total)`` drawn on stderr: a bar on a terminal, else a line per 10 %."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.tty = sys.stderr is not None and sys.stderr.isatty()
        self.shown = -1

    def __call__(self, done: int, total: int) -> None:
        if sys.stderr is None:
            return
        frac = done / total if total else 1.0
        if self.tty:
            bar = "#" * int(30 * frac)
            print(f"\r{self.label} [{bar:<30}] {done}/{total}", end="", file=sys.stderr,
                  flush=True)
            if done >= total:
                print(file=sys.stderr)
        elif int(10 * frac) > self.shown:
            self.shown = int(10 * frac)
            print(f"{self.label}: {done}/{total}", file=sys.stderr, flush=True)


def cmd_roadmap(args: argparse.Namespace) -> int:
    import numpy as np

    from .io.scenario import load_scenario
    from .offline.roadmap import Roadmap

    _scipy_first()
    scenario = load_scenario(args.scenario)
    targets = _target_nodes(args, scenario)
    progress = None if args.quiet else _ProgressBar("target fields")
    store = args.out if args.format == "dir" else None
    if store is None:  # refuse a foreign file before the work, not after it
        from .io.files import check_overwrite

        check_overwrite(args.out, "roadmap-npz")
    roadmap = Roadmap.build(
        scenario.problem, targets, method=args.method,
        memory_limit=int(args.memory_limit * 2**30), dtype=np.dtype(args.dtype).type,
        workers=args.workers, progress=progress, store=store,
    )
    if store is None:
        roadmap.save(args.out, format="npz")
    info = roadmap.info
    edges = info.get("edges")
    _say(f"wrote {args.out}: {len(roadmap.roots)} target fields over {roadmap.n_nodes} nodes "
          f"({'implicit' if edges is None else edges} edges), "
          f"graph {info.get('seconds_graph', 0):.2f} s, "
          f"shortest paths {info.get('seconds_shortest_paths', 0):.2f} s")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .paper.reproduce import reproduce

    def progress(message: str) -> None:
        if not args.quiet and sys.stderr is not None:
            print(message, file=sys.stderr, flush=True)

    summary = reproduce(args.out, dt=args.dt, progress=progress)
    _say(summary)
    return 0


COMMANDS = {"costs": cmd_costs, "plan": cmd_plan, "simulate": cmd_simulate, "plot": cmd_plot,
            "roadmap": cmd_roadmap, "reproduce": cmd_reproduce}


class Terminated(BaseException):
    """SIGTERM, raised where the program is (as Ctrl-C raises KeyboardInterrupt), so
    that unfinished outputs are removed on the way out."""


def _terminate_by_exception() -> Any:
    """Make SIGTERM raise :class:`Terminated` in this process (its default kills it at
    once, leaving a half-built store behind); forked workers keep the default. Returns
    the previous handler, or ``None`` where none can be set (not the main thread)."""
    import signal

    pid = os.getpid()

    def handler(signum, frame):
        if os.getpid() != pid:  # a forked worker: die as it would have
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            return
        raise Terminated

    try:
        return signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread of the main interpreter
        return None


#: Environment variables that choose OpenBLAS's threads (the user's choice is kept).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS")


def _one_blas_thread() -> None:
    """Run OpenBLAS on one thread in this process, unless the user chose otherwise or
    numpy is loaded already (set before numpy loads it).

    windgraph's BLAS work is small (products with an inner dimension of 2, IPOPT's
    linear solves on a few hundred unknowns, which the refinement runs on one thread
    anyway), while OpenBLAS's idle threads spin after it: on two cores that cost a
    ``windgraph costs`` 0.25 s of CPU time, 35 ms of it wall time. A process with no
    other thread can also fork its graph build (:func:`_graph_while_loading`)."""
    if "numpy" not in sys.modules and not any(name in os.environ
                                              for name in BLAS_THREAD_VARIABLES):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"


def main(argv: Sequence[str] | None = None) -> int:
    _one_blas_thread()
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = _terminate_by_exception()
    try:
        return _run(args)
    except Terminated:
        return _stopped("terminated", 143)
    finally:
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


def run() -> int:
    """The ``windgraph`` program (its console script, and ``python -m windgraph.cli``):
    :func:`main` on the command line's arguments, then the process ends.

    Its objects are frozen (:func:`gc.freeze`) before the interpreter's shutdown, whose
    garbage collections would otherwise walk every object the imports made (numpy,
    scipy, the compiled problem) only for the process's exit to free them: 40 to 70 ms
    of a ``windgraph costs`` on the paper's s = 1 scenario, a tenth of its run.
    Everything it wrote is closed and flushed before :func:`main` returns, and exit
    handlers (:mod:`atexit`) run as before. :func:`main` itself leaves the collector
    alone: a program that calls it goes on as it was.
    """
    code = main()
    import gc

    gc.freeze()
    return code


def _run(args: argparse.Namespace) -> int:
    try:
        code = COMMANDS[args.command](args)
        if sys.stdout is not None:
            sys.stdout.flush()  # a write error surfaces here, not at exit
        return code
    except WindgraphError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except BrokenPipeError:  # the reader went away (`windgraph ... | head`): stop quietly
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        _error(f"{where}{exc.strerror or exc}")
        _silence_stdout()
        return EXIT_USAGE
    except ImportError as exc:  # an optional extra is missing
        _error(str(exc))
        return EXIT_USAGE
    except RecursionError:
        _error("the input is nested too deeply to process")
        return EXIT_USAGE
    except MemoryError:
        _error("out of memory; lower the problem's size (fewer nodes, targets or a smaller "
               "radius), use --method implicit, or set a --memory-limit")
        return EXIT_USAGE
    except Exception as exc:  # GEOS (shapely) refusing a geometry: one line, like the rest
        if type(exc).__name__ != "GEOSException":
            raise
        _error(f"geometry error in the barriers: {exc}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        return _stopped("interrupted", 130)


def _stopped(how: str, code: int) -> int:
    """Say ``windgraph: {how}`` on stderr (if it can still be written) and return ``code``."""
    try:
        if sys.stderr is not None:
            print(f"windgraph: {how}", file=sys.stderr)
    except (OSError, ValueError):
        pass
    return code


def _silence_stdout() -> None:
    """After a failed write to stdout, point it at /dev/null so exit's flush is quiet."""
    try:
        if sys.stdout is not None:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(run())

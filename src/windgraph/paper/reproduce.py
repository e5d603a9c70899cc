"""``windgraph reproduce``: the paper's Section 4, end to end.

For both examples (time-optimal 4.1, fuel-optimal 4.2) and the four parameter sets of
Tables 1-2 it builds the roadmap, assigns the targets by enumerating permutations (the
paper's Algorithm 2), flies the fleet under the guidance law, and computes the true
optimal cost of every assigned pair (:mod:`windgraph.optimal`). A convergence study then
answers the paper's question about "the influence of the parameters": the error of the
estimated and simulated costs against the optimum as ``s`` shrinks, for several ``r/s``.

Beside the graph's results, every case is also planned with the refinement stage
(``plan_fleet(..., refine=True)``: every pair refined toward the optimum, the assignment
on the refined costs) and flown along the refined trajectories; the tables, Figures 2-3,
the convergence study (the paper's parameter sets) and the report show both.

Outputs (all written atomically into ``out``): ``tables.md``, ``results.json``,
``figure2.png``, ``figure3.png``, ``convergence.png``, ``report.md``.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..io.files import FIGURE_METADATA, check_output_folder, write_into_folder
from ..io.scenario import scenario_from_dict
from ..io.strict_json import json_text
from ..optimal import optimal_path
from ..planner import fly, plan_fleet
from ..validation import cpu_count
from .data import (
    PAPER_ASSIGNMENT,
    PAPER_COST,
    PARAMETER_SETS,
    PROBLEMS,
    ParameterSet,
    ProblemName,
    paper_scenario,
    paper_scenario_dict,
)
from .figures import PAPER_SERIES

if TYPE_CHECKING:  # imported where the refinement runs
    from ..refine import RefineReason, RefineStatus

#: r/s ratios and mesh sizes of the convergence study.
CONVERGENCE_RATIOS: tuple[tuple[str, float], ...] = (
    ("√2 s", math.sqrt(2.0)), ("√5 s", math.sqrt(5.0)), ("4 s", 4.0), ("8 s", 8.0),
)
CONVERGENCE_SIZES: tuple[float, ...] = (4.0, 2.0, 4.0 / 3.0, 1.0, 0.8)
#: Time step of the convergence study's simulations (the paper's).
CONVERGENCE_DT = 1e-3

Progress = Callable[[str], None]

#: What :func:`reproduce` writes into its folder (the last two with ``convergence``).
OUTPUTS = ("results.json", "tables.md", "figure2.png", "figure3.png", "report.md",
           "convergence.json", "convergence.png")


@dataclass
class CaseResult:
    """One (problem, parameter set): the plan, the flight and their timings."""

    problem: ProblemName
    params: ParameterSet
    nodes: int
    edges: int
    assignment: list[int]
    estimated: list[float]
    simulated: list[float]
    arrived: list[bool]
    reasons: list[str]
    barrier_depth: list[float]
    domain_excursion: list[float]
    paths: list[np.ndarray]
    #: estimated costs of the same pairs without the barrier, and on a domain wider by at
    #: least 20 a side (same s, r and nodes): how much the wedge and the edge explain
    estimated_no_barrier: list[float] = field(default_factory=list)
    estimated_wide_domain: list[float] = field(default_factory=list)
    #: realised costs under the literal eq. 11 (mode "nearest"), and whether they arrived
    simulated_nearest: list[float] = field(default_factory=list)
    arrived_nearest: list[bool] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    #: the refined plan (``plan_fleet(refine=True)``) and its flight along the references
    refined: RefinedCase | None = None


@dataclass
class RefinedCase:
    """A case planned with the refinement stage and flown along the refined paths."""

    assignment: list[int]
    estimated: list[float]
    graph_estimated: list[float]
    simulated: list[float]
    arrived: list[bool]
    reasons: list[str]
    status: list[RefineStatus]
    reason: list[RefineReason | None]
    barrier_depth: list[float]
    domain_excursion: list[float]
    #: the refined trajectories (planned, not flown), per UAV
    paths: list[np.ndarray]


def _run_case(problem: ProblemName, params: ParameterSet, dt: float) -> CaseResult:
    scenario = paper_scenario(problem, params)
    t0 = time.perf_counter()
    plan = plan_fleet(scenario, assignment="permutations")
    t1 = time.perf_counter()
    result = fly(plan, dt=dt, mode="waypoint")
    t2 = time.perf_counter()
    a = plan.assignment
    assert a is not None
    literal = fly(plan, dt=dt, mode="nearest")
    t3 = time.perf_counter()
    refined = _run_refined(scenario, plan, dt)
    t4 = time.perf_counter()
    no_barrier = _pair_estimates(problem, params, a.targets, barrier=False)
    wide = _pair_estimates(problem, params, a.targets, wider=True)
    return CaseResult(
        problem=problem, params=params,
        nodes=int(plan.roadmap.info["nodes"]), edges=int(plan.roadmap.info["edges"]),
        assignment=[int(k) for k in a.targets], estimated=[float(c) for c in a.costs],
        simulated=[f.realised_cost for f in result.flights],
        arrived=[f.arrived for f in result.flights],
        reasons=[f.reason for f in result.flights],
        barrier_depth=[f.barrier_depth for f in result.flights],
        domain_excursion=[f.domain_excursion for f in result.flights],
        paths=[f.trajectory.positions[:: max(1, len(f.trajectory.positions) // 600)]
               for f in result.flights],
        estimated_no_barrier=no_barrier, estimated_wide_domain=wide,
        simulated_nearest=[f.realised_cost for f in literal.flights],
        arrived_nearest=[f.arrived for f in literal.flights],
        seconds={"offline": t1 - t0, "simulation": t2 - t1, "refinement": t4 - t3},
        refined=refined,
    )


def _run_refined(scenario, plan, dt: float) -> RefinedCase:
    """The case with the refinement stage, on the same roadmap, flown along the paths."""
    rplan = plan_fleet(scenario, assignment="permutations", roadmap=plan.roadmap, refine=True)
    result = fly(rplan, dt=dt)
    a = rplan.assignment
    assert a is not None and rplan.refined is not None
    return RefinedCase(
        assignment=[int(k) for k in a.targets], estimated=[float(c) for c in a.costs],
        graph_estimated=[float(p.graph_cost) for p in rplan.refined],
        simulated=[f.realised_cost for f in result.flights],
        arrived=[f.arrived for f in result.flights],
        reasons=[f.reason for f in result.flights],
        status=[p.status for p in rplan.refined],
        reason=[p.reason for p in rplan.refined],
        barrier_depth=[f.barrier_depth for f in result.flights],
        domain_excursion=[f.domain_excursion for f in result.flights],
        paths=[p.positions for p in rplan.refined],
    )


def _pair_estimates(problem: ProblemName, params: ParameterSet, targets, *,
                    barrier: bool = True, wider: bool = False) -> list[float]:
    """Estimated cost of UAV i -> targets[i] on a variant of the paper's scenario.

    ``wider`` grows the domain by at least 20 on every side, by an even number of cells, so
    that the nodes keep their positions and ``rint``'s half-to-even ties (the paper's
    starts sit half-way between nodes at s = 4) round to the same nodes.
    """
    raw = paper_scenario_dict(problem, params)
    if not barrier:
        raw.pop("barrier")
    if wider:
        cells = 2 * math.ceil(10.0 / params.s)
        half = 100.0 + cells * params.s
        n = params.nodes + 2 * cells
        raw["domain"] = {"bounds": [[-half, half], [-half, half]]}
        raw["grid"] = {"nodes": [n, n], "radius": params.r}
    plan = plan_fleet(scenario_from_dict(raw), assign_targets=False)
    m = len(plan.start_nodes)
    return [float(c) for c in plan.cost_matrix[np.arange(m), np.asarray(targets)]]


def _run_optimal(problem: ProblemName, start: int, target: int,
                 guess: np.ndarray | None = None) -> dict[str, Any]:
    scenario = paper_scenario(problem, PARAMETER_SETS[-1])
    fleet = scenario.require_fleet()
    t0 = time.perf_counter()
    sol = optimal_path(scenario.problem, fleet.starts[start], fleet.targets[target],
                       initial_guess=guess)
    return {"problem": problem, "start": start, "target": target, "cost": float(sol.cost),
            "method": sol.method, "feasible": bool(sol.feasible), "positions": sol.positions,
            "seconds": time.perf_counter() - t0}


def _run_convergence(problem: ProblemName, s: float, label: str, ratio: float,
                     optimal: list[float], refine: bool = False) -> dict[str, Any]:
    raw = paper_scenario_dict(problem, PARAMETER_SETS[0])
    n = round(200.0 / s) + 1
    raw["grid"] = {"nodes": [n, n], "radius": ratio * s}
    raw["fleet"]["assignment"] = "hungarian"  # unused: the pairs are fixed below
    scenario = scenario_from_dict(raw, source=f"convergence:{problem}:{s:g}:{label}")
    plan = plan_fleet(scenario, assign_targets=False)
    # fixed pairs (UAV i -> target i, the assignment of the finest parameter sets), so
    # that every grid is scored on the same four flights
    from ..online.assignment import Assignment

    m = len(plan.start_nodes)
    est = plan.cost_matrix[np.arange(m), np.arange(m)]
    fixed = Assignment(np.arange(m), est, "fixed", "sum")
    plan = dataclasses.replace(plan, assignment=fixed)
    sim = fly(plan, dt=CONVERGENCE_DT, mode="waypoint")
    simulated = np.array([f.realised_cost if f.arrived else np.inf for f in sim.flights])
    opt = np.asarray(optimal)
    record = {
        "problem": problem, "s": s, "ratio": label, "r_over_s": ratio, "r": ratio * s,
        "nodes": int(plan.roadmap.info["nodes"]), "edges": int(plan.roadmap.info["edges"]),
        "estimated": est.tolist(), "simulated": simulated.tolist(), "optimal": opt.tolist(),
        "estimated_error": float(np.mean(np.abs(est - opt) / opt)),
        "simulated_error": float(np.mean(np.abs(simulated - opt) / opt)),
    }
    if refine:  # the same fixed pairs, refined and flown along the refined paths
        from ..refine import refine_pairs

        fleet = scenario.require_fleet()
        pairs = refine_pairs(scenario.problem, plan.roadmap, fleet.starts, fleet.targets,
                             pairs=[(i, i) for i in range(m)])
        paths = [pairs.paths[(i, i)] for i in range(m)]
        ref_est = np.array([p.cost for p in paths])
        rplan = dataclasses.replace(plan, references=tuple(p.reference() for p in paths),
                                    assignment=Assignment(np.arange(m), ref_est, "fixed", "sum"))
        rsim = fly(rplan, dt=CONVERGENCE_DT, split_steps=True)
        ref_sim = np.array([f.realised_cost if f.arrived else np.inf for f in rsim.flights])
        record.update({
            "refined_estimated": ref_est.tolist(), "refined_simulated": ref_sim.tolist(),
            "refined_estimated_error": float(np.mean(np.abs(ref_est - opt) / opt)),
            "refined_simulated_error": float(np.mean(np.abs(ref_sim - opt) / opt)),
        })
    return record


def reproduce(
    out: str | os.PathLike = "paper-results",
    *,
    dt: float = 1e-3,
    progress: Progress | None = None,
    workers: int | None = None,
    convergence: bool = True,
) -> str:
    """Run Section 4 and write every output into ``out``; returns a short summary.

    Parameters
    ----------
    out : path
        Output folder (created).
    dt : float
        Simulation step of Tables 1-2 and Figures 2-3 (the paper's 0.001).
    progress : callable(str), optional
        Receives one line per finished step.
    workers : int, optional
        Processes to use (default: the CPU count, at most 4).
    convergence : bool
        Also run the convergence study (``convergence.png``).
    """
    say = progress or (lambda _msg: None)
    out = check_output_folder(out, list(OUTPUTS if convergence else OUTPUTS[:-2]),
                              option="--out")  # before any work, never the user's files
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    workers = workers or min(4, cpu_count())
    cases: dict[tuple[ProblemName, str], CaseResult] = {}
    optima: dict[tuple[ProblemName, int, int], dict[str, Any]] = {}
    conv: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        jobs = {pool.submit(_run_case, prob, ps, dt): (prob, ps.tag)
                for prob in PROBLEMS for ps in PARAMETER_SETS}
        for j, case_fut in enumerate(list(jobs), 1):
            case = case_fut.result()
            cases[jobs[case_fut]] = case
            say(f"[plan {j}/{len(jobs)}] {case.problem}-optimal, {case.params.label}: "
                f"{case.nodes} nodes, {case.edges} edges, off-line "
                f"{case.seconds['offline']:.2f} s, flight {case.seconds['simulation']:.2f} s, "
                f"refinement {case.seconds['refinement']:.2f} s")
        # the true optimum of every pair assigned anywhere, and of UAV i -> target i (the
        # convergence study's pairs); seeded with the finest grid's flown path of the pair
        pairs = sorted({(c.problem, i, k) for c in cases.values()
                        for i, k in enumerate(c.assignment)}
                       | {(c.problem, i, k) for c in cases.values() if c.refined is not None
                          for i, k in enumerate(c.refined.assignment)}
                       | {(prob, i, i) for prob in PROBLEMS for i in range(4)})
        guesses = {}
        for ps in PARAMETER_SETS:  # finest last, so it wins
            for prob in PROBLEMS:
                c = cases[(prob, ps.tag)]
                for i, k in enumerate(c.assignment):
                    if c.arrived[i]:
                        guesses[(prob, i, k)] = c.paths[i]
        opt_jobs = {pool.submit(_run_optimal, *pair, guesses.get(pair)): pair for pair in pairs}
        for j, opt_fut in enumerate(list(opt_jobs), 1):
            sol = opt_fut.result()
            optima[opt_jobs[opt_fut]] = sol
            prob, i, k = opt_jobs[opt_fut]
            say(f"[optimum {j}/{len(opt_jobs)}] {prob}, UAV {i + 1} -> target {k + 1}: "
                f"{sol['cost']:.3f} ({sol['method']}, {sol['seconds']:.1f} s)")
        if convergence:
            conv_jobs = []
            for prob in PROBLEMS:
                ref = [optima[(prob, i, i)]["cost"] for i in range(4)]
                for s in CONVERGENCE_SIZES:
                    for label, ratio in CONVERGENCE_RATIOS:
                        conv_jobs.append(pool.submit(_run_convergence, prob, s, label, ratio, ref))
                for ps in PARAMETER_SETS:
                    conv_jobs.append(pool.submit(_run_convergence, prob, ps.s, PAPER_SERIES,
                                                 ps.r / ps.s, ref, True))
            for j, conv_fut in enumerate(conv_jobs, 1):
                rec = conv_fut.result()
                conv.append(rec)
                say(f"[convergence {j}/{len(conv_jobs)}] {rec['problem']}, s={rec['s']:.3g}, "
                    f"r={rec['ratio']}: estimate off the optimum by "
                    f"{100 * rec['estimated_error']:.2f} %")

    records = _records(cases, optima)
    _write(out, "results.json", json_text(records))
    _write(out, "tables.md", _tables(cases, optima))
    _figures(out, cases, optima)
    if convergence:
        _write(out, "convergence.json", json_text(conv))
        _convergence_figure(out / "convergence.png", conv)
    elapsed = time.perf_counter() - t_start
    _write(out, "report.md", _report(cases, optima, conv, elapsed, dt))
    say(f"done in {elapsed:.1f} s")
    return (f"wrote tables.md, results.json, figure2.png, figure3.png"
            f"{', convergence.png' if convergence else ''}, report.md to {out} "
            f"({elapsed:.1f} s)")


# --- outputs ---------------------------------------------------------------------------
def _records(cases, optima) -> list[dict[str, Any]]:
    rows = []
    for (prob, tag), c in cases.items():
        scenario_fleet = paper_scenario(prob, c.params).require_fleet()
        for i, k in enumerate(c.assignment):
            opt = optima[(prob, i, k)]
            paper_k = PAPER_ASSIGNMENT[prob][tag][i]
            rows.append({
                "problem": prob, "s": c.params.s, "r": c.params.r,
                "parameter_set": c.params.label,
                "uav": i, "start": scenario_fleet.starts[i].tolist(),
                "target": scenario_fleet.targets[k].tolist(), "target_index": k,
                "estimated_cost": c.estimated[i], "simulated_cost": c.simulated[i],
                "arrived": c.arrived[i], "barrier_depth": c.barrier_depth[i],
                "domain_excursion": c.domain_excursion[i],
                "optimal_cost": opt["cost"], "optimal_method": opt["method"],
                "simulated_cost_literal_eq11": c.simulated_nearest[i],
                "arrived_literal_eq11": c.arrived_nearest[i],
                "estimated_cost_without_barrier": c.estimated_no_barrier[i],
                "estimated_cost_wider_domain": c.estimated_wide_domain[i],
                "paper_target": scenario_fleet.targets[paper_k].tolist(),
                "paper_cost": PAPER_COST[prob][tag][i],
                "same_target_as_paper": k == paper_k,
                **_refined_record(c, optima, i),
            })
    return rows


def _refined_record(c: CaseResult, optima, i: int) -> dict[str, Any]:
    """The refined plan's fields of UAV ``i``'s row of results.json."""
    r = c.refined
    if r is None:
        return {}
    k = r.assignment[i]
    reason = r.reason[i]
    return {
        "refined_target_index": k, "refined_estimated_cost": r.estimated[i],
        "refined_graph_cost": r.graph_estimated[i],
        "refined_simulated_cost": r.simulated[i], "refined_arrived": r.arrived[i],
        "refined_optimal_cost": optima[(c.problem, i, k)]["cost"],
        "refine_status": r.status[i].value,
        "refine_reason": None if reason is None else reason.value,
        "refined_barrier_depth": r.barrier_depth[i],
        "refined_domain_excursion": r.domain_excursion[i],
    }


def _pt(p) -> str:
    return f"({p[0]:g}, {p[1]:g})"


def _tables(cases, optima) -> str:
    lines = ["# Tables 1 and 2, reproduced", "",
             "Each cell: the target windgraph assigns (Algorithm 2, all permutations), its "
             "estimated cost `D`, the cost realised in closed-loop simulation (dt = 0.001), "
             "the true optimal cost of that pair, and the paper's assignment and printed "
             "estimate. Bold marks a target that differs from the paper's.", ""]
    tables: tuple[tuple[ProblemName, str], ...] = (
        ("time", "Table 1: time-optimal (cost: flight time)"),
        ("fuel", "Table 2: fuel-optimal (cost: integral of ||u||)"))
    for prob, title in tables:
        fleet = paper_scenario(prob, PARAMETER_SETS[0]).require_fleet()
        lines += [f"## {title}", "",
                  "| UAV | initial position | "
                  + " | ".join(p.label for p in PARAMETER_SETS) + " |",
                  "|---|---|" + "---|" * len(PARAMETER_SETS)]
        for i in range(fleet.n_uavs):
            cells = []
            for ps in PARAMETER_SETS:
                c = cases[(prob, ps.tag)]
                k = c.assignment[i]
                pk = PAPER_ASSIGNMENT[prob][ps.tag][i]
                tgt = _pt(fleet.targets[k])
                tgt = tgt if k == pk else f"**{tgt}**"
                opt = optima[(prob, i, k)]["cost"]
                sim = (f"{c.simulated[i]:.2f}" if c.arrived[i]
                       else f"did not arrive ({c.reasons[i]})")
                paper = f"{_pt(fleet.targets[pk])} {PAPER_COST[prob][ps.tag][i]:.2f}"
                cells.append(f"{tgt}<br>est {c.estimated[i]:.2f} · sim {sim} · opt {opt:.2f}"
                             f"{_refined_cell(c, optima, prob, i, fleet)}<br>paper: {paper}")
            lines.append(f"| {i + 1} | {_pt(fleet.starts[i])} | " + " | ".join(cells) + " |")
        totals = []
        for ps in PARAMETER_SETS:
            c = cases[(prob, ps.tag)]
            refined = ("" if c.refined is None else
                       f"<br>refined: est {sum(c.refined.estimated):.2f} · sim "
                       f"{sum(c.refined.simulated):.2f}")
            totals.append(f"est {sum(c.estimated):.2f} · sim {sum(c.simulated):.2f}"
                          f"{refined}<br>paper {sum(PAPER_COST[prob][ps.tag]):.2f}")
        lines += ["| sum | | " + " | ".join(totals) + " |", ""]
    return "\n".join(lines) + "\n"


def _refined_cell(c: CaseResult, optima, prob: ProblemName, i: int, fleet) -> str:
    """The refined plan's line in a table cell (target shown where it differs)."""
    from ..refine import RefineStatus

    r = c.refined
    if r is None:
        return ""
    k = r.assignment[i]
    tgt = "" if k == c.assignment[i] else f"**{_pt(fleet.targets[k])}** "
    sim = f"{r.simulated[i]:.2f}" if r.arrived[i] else f"did not arrive ({r.reasons[i]})"
    reason = r.reason[i]
    why = "" if reason is None else f": {reason.value}"
    fallback = "" if r.status[i] is RefineStatus.REFINED else f" ({r.status[i].value}{why})"
    return (f"<br>refined: {tgt}est {r.estimated[i]:.2f} · sim {sim} · opt "
            f"{optima[(prob, i, k)]['cost']:.2f}{fallback}")


def _figures(out: Path, cases, optima) -> None:
    from .figures import _pyplot, plot_case_panel, separate_labels

    plt = _pyplot()
    figures: tuple[tuple[ProblemName, str, str], ...] = (
        ("time", "figure2.png", "Figure 2: time-optimal paths"),
        ("fuel", "figure3.png", "Figure 3: fuel-optimal paths"))
    for prob, name, title in figures:
        fig, axes = plt.subplots(2, 2, figsize=(11, 11), constrained_layout=True)
        labels, markers = [], []
        for ax, ps in zip(axes.flat, PARAMETER_SETS, strict=True):
            c = cases[(prob, ps.tag)]
            scenario = paper_scenario(prob, ps)
            fleet = scenario.require_fleet()
            opts = [optima[(prob, i, k)] for i, k in enumerate(c.assignment)]
            refined = c.refined
            handles = plot_case_panel(
                ax, scenario.problem, c.paths, [o["positions"] for o in opts], c.simulated,
                [o["cost"] for o in opts], fleet.starts, fleet.targets[c.assignment],
                f"{ps.label}   (red: simulated, blue: optimal"
                + (", green: refined)" if refined is not None else ")"),
                refined=None if refined is None else refined.paths,
                refined_costs=None if refined is None else refined.simulated,
            )
            labels += handles["labels"]
            markers.append((ax, handles["markers"]))
        fig.suptitle(title, fontsize=13)
        separate_labels(fig, labels, avoid=markers)
        _save_figure(fig, out / name)
        plt.close(fig)


def _convergence_figure(path: Path, records) -> None:
    from .figures import _pyplot, plot_convergence

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2), layout="constrained")
    plot_convergence(records, axes=axes)
    fig.suptitle("Error of the estimated (solid) and simulated (dashed) cost against the "
                 "optimum, mean over the four UAVs (green: refined, paper's (s, r))",
                 fontsize=11)
    _save_figure(fig, path)
    plt.close(fig)


def _write(out: Path, name: str, text: str) -> None:
    write_into_folder(out, name, text.encode("utf-8"), option="--out")


def _save_figure(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130, metadata=FIGURE_METADATA)
    write_into_folder(path.parent, path.name, buf.getvalue(), option="--out")


def _report(cases, optima, conv, elapsed: float, dt: float) -> str:
    from .report import render_report

    return render_report(cases, optima, conv, elapsed, dt)

"""``report.md`` of the reproduction: what matches the paper, what differs, and why.

Every number in the report is computed from the run it describes; the explanatory text
only names causes, and each claim it makes is checked against the run's numbers where
it is printed (e.g. "agrees" is printed only when the values do agree).
"""

from __future__ import annotations

import platform

import numpy as np

from .data import PAPER_ASSIGNMENT, PAPER_COST, PARAMETER_SETS, PROBLEMS
from .figures import PAPER_SERIES

#: Two printed estimates "agree" when they differ by at most this (the paper prints 2 d.p.).
AGREE_ABS = 0.05


def _machine() -> str:
    import os

    return f"{platform.machine()}, {os.cpu_count()} CPU(s), Python {platform.python_version()}"


def render_report(cases, optima, conv, elapsed: float, dt: float) -> str:
    L: list[str] = []
    L += ["# Reproduction of Section 4: report", "",
          f"Run time {elapsed:.1f} s on {_machine()}; simulation step dt = {dt:g} "
          "(the paper's); guidance law: eq. 11 with the temporary target held until "
          "reached (`mode=\"waypoint\"`, see `windgraph.online.guidance`).", ""]

    # --- assignments ----------------------------------------------------------------
    L += ["## Target assignment (Algorithm 2)", "",
          "| problem | parameter set | windgraph's targets | paper's targets | same |",
          "|---|---|---|---|---|"]
    agree_fine = True
    for prob in PROBLEMS:
        for ps in PARAMETER_SETS:
            c = cases[(prob, ps.tag)]
            paper = PAPER_ASSIGNMENT[prob][ps.tag]
            same = c.assignment == paper
            if ps.tag in ("s4-3", "s1"):
                agree_fine &= same
            L.append(f"| {prob} | {ps.label} | {[k + 1 for k in c.assignment]} | "
                     f"{[k + 1 for k in paper]} | {'yes' if same else '**no**'} |")
    L += ["", ("At the two finest parameter sets windgraph's assignments agree with the paper's."
               if agree_fine else
               "**At least one of the two finest parameter sets assigns differently from the "
               "paper** (see the table)."), ""]

    # --- estimated costs vs the paper -------------------------------------------------
    L += ["## Estimated costs against the paper's Tables 1-2", "",
          "Differences are windgraph minus paper, for the paper's own assignment where "
          "windgraph's differs (so that the same flights are compared).", "",
          "| problem | parameter set | max abs. difference | mean abs. difference | "
          f"UAVs within {AGREE_ABS} |", "|---|---|---|---|---|"]
    for prob in PROBLEMS:
        for ps in PARAMETER_SETS:
            c = cases[(prob, ps.tag)]
            ours = np.asarray(c.estimated)
            diff = ours - np.asarray(PAPER_COST[prob][ps.tag])
            same = c.assignment == PAPER_ASSIGNMENT[prob][ps.tag]
            note = "" if same else " (assignments differ: see below)"
            L.append(f"| {prob} | {ps.label} | {np.abs(diff).max():.3f}{note} | "
                     f"{np.abs(diff).mean():.3f} | {int((np.abs(diff) <= AGREE_ABS).sum())}/4 |")
    L += ["", *_estimate_detail(cases), ""]
    L += ["### Where the largest differences come from", "",
          "Each estimate recomputed without the wedge, and on a domain wider by at least 20 "
          "on every side (the same s, r and nodes), for the five largest differences from "
          "the paper:", "",
          "| problem | parameter set | UAV | windgraph | paper | without wedge | wider domain |",
          "|---|---|---|---|---|---|---|"]
    gaps = []
    for (prob, tag), c in cases.items():
        if c.assignment != PAPER_ASSIGNMENT[prob][tag]:
            continue
        for i, e in enumerate(c.estimated):
            gaps.append((abs(e - PAPER_COST[prob][tag][i]), prob, c, i))
    for _, prob, c, i in sorted(gaps, key=lambda g: -g[0])[:5]:
        L.append(f"| {prob} | {c.params.label} | {i + 1} | {c.estimated[i]:.2f} | "
                 f"{PAPER_COST[prob][c.params.tag][i]:.2f} | {c.estimated_no_barrier[i]:.2f} | "
                 f"{c.estimated_wide_domain[i]:.2f} |")
    L.append("")

    # --- optimum -------------------------------------------------------------------
    L += ["## Against the true optimum", "",
          "The paper compares its paths with analytical solutions it does not give. "
          "windgraph computes them (`windgraph.optimal`): the closed forms where their path "
          "clears the barrier and stays in the domain; where it does not, two closed-form "
          "legs through the barrier's corner (proved optimal by a lower bound over the gap "
          "every feasible path must cross), a search over radius profiles for fuel, or a "
          "numerical transcription. The method of each number is listed below. Relative "
          "errors:", "",
          "| problem | parameter set | estimate vs optimum (mean) | simulated vs optimum (mean) "
          "| estimate − optimum (min … max) |", "|---|---|---|---|---|"]
    for prob in PROBLEMS:
        for ps in PARAMETER_SETS:
            c = cases[(prob, ps.tag)]
            opt = np.array([optima[(prob, i, k)]["cost"] for i, k in enumerate(c.assignment)])
            est, sim = np.asarray(c.estimated), np.asarray(c.simulated)
            L.append(f"| {prob} | {ps.label} | {100 * np.mean(np.abs(est - opt) / opt):.2f} % | "
                     f"{100 * np.mean(np.abs(sim - opt) / opt):.2f} % | "
                     f"{(est - opt).min():+.3f} … {(est - opt).max():+.3f} |")
    L += _refined_section(cases, optima)
    L += ["", "Method of each optimum:", ""]
    for (prob, i, k), o in sorted(optima.items()):
        flag = "" if o["feasible"] else " — **not verified feasible**"
        L.append(f"- {prob}, UAV {i + 1} → target {k + 1}: {o['cost']:.3f} ({o['method']}){flag}")
    L.append("")

    # --- simulation ------------------------------------------------------------------
    L += ["## Closed-loop flights", ""]
    n_all = sum(len(c.arrived) for c in cases.values())
    n_arr = sum(sum(c.arrived) for c in cases.values())
    worst = max(abs(s - e) / e for c in cases.values() for s, e in zip(c.simulated, c.estimated,
                                                                         strict=True))
    deepest = max(max(c.barrier_depth) for c in cases.values())
    farthest = max(max(c.domain_excursion) for c in cases.values())
    L += [f"{n_arr} of {n_all} flights arrived. The largest gap between a realised and an "
          f"estimated cost is {100 * worst:.2f} %; the deepest any UAV strayed into the "
          f"wedge is {deepest:.4f} and the farthest past the domain's edge {farthest:.4f} "
          "(length units).", ""]
    for c in cases.values():
        for i, ok in enumerate(c.arrived):
            if not ok:
                L.append(f"- {c.problem}, {c.params.label}, UAV {i + 1}: {c.reasons[i]}")
    L += ["", "The same flights under eq. 11 taken literally (`mode=\"nearest\"`: the "
          "temporary target recomputed at every step), mean relative gap between the realised "
          "and the estimated cost:", "",
          "| problem | parameter set | waypoint hold (default) | literal eq. 11 | "
          "literal eq. 11 arrived |", "|---|---|---|---|---|"]
    for c in cases.values():
        est = np.asarray(c.estimated)
        hold = np.mean(np.abs(np.asarray(c.simulated) - est) / est)
        lit = np.asarray(c.simulated_nearest)
        ok = np.asarray(c.arrived_nearest)
        lit_gap = np.mean(np.abs(lit[ok] - est[ok]) / est[ok]) if ok.any() else np.nan
        L.append(f"| {c.problem} | {c.params.label} | {100 * hold:.2f} % | "
                 f"{100 * lit_gap:.2f} % | {int(ok.sum())}/{len(ok)} |")
    L.append("")

    # --- convergence -------------------------------------------------------------------
    if conv:
        sizes = sorted({r["s"] for r in conv}, reverse=True)
        L += ["## Influence of the parameters (convergence.png)", "",
              "Mean relative error of the estimate against the optimum, for the pairs UAV i → "
              "target i (the finest sets' assignment), by mesh size s and adjacent radius r "
              "(the row 'paper' follows the paper's own four (s, r) pairs):", "",
              "| problem | r | " + " | ".join(f"s={x:.3g}" for x in sizes) + " |",
              "|---|---|" + "---|" * len(sizes)]
        trend = {}
        for prob in PROBLEMS:
            for label in dict.fromkeys(r["ratio"] for r in conv):
                rows = {r["s"]: r for r in conv if r["problem"] == prob and r["ratio"] == label}
                cells = [f"{100 * rows[x]['estimated_error']:.2f} %" if x in rows else ""
                         for x in sizes]
                L.append(f"| {prob} | {label} | " + " | ".join(cells) + " |")
                ordered = [rows[x]["estimated_error"] for x in sizes if x in rows]
                trend[(prob, label)] = ordered[-1] / ordered[0] if ordered[0] > 0 else 1.0
        for prob in PROBLEMS:
            rows = {r["s"]: r for r in conv if r["problem"] == prob
                    and "refined_estimated_error" in r}
            if rows:
                cells = [f"{100 * rows[x]['refined_estimated_error']:.3f} %" if x in rows
                         else "" for x in sizes]
                L.append(f"| {prob} | paper, refined | " + " | ".join(cells) + " |")
        fixed = [v for (p, lab), v in trend.items() if lab != PAPER_SERIES]
        along_paper = [v for (p, lab), v in trend.items() if lab == PAPER_SERIES]
        L += ["", f"From the coarsest to the finest s, the error changes by a factor between "
              f"{min(fixed):.2f} and {max(fixed):.2f} when r/s is held fixed, and by "
              + ", ".join(f"{v:.2f} ({p})" for (p, lab), v in trend.items()
                          if lab == PAPER_SERIES)
              + " along the paper's parameter sets, where r/s grows from √2 to 5. "
              + ("So refining the grid alone does not help: with a fixed r/s the edge "
                 "directions are fixed and the estimate converges to the best path made of "
                 "those directions, not to the optimum; r must grow relative to s, the paper's "
                 "remark that s must be a higher-order infinitesimal than r."
                 if along_paper and max(along_paper) < min(fixed) else
                 "Here the run does not show the expected separation between the two."), ""]

    L += _causes(cases, optima)
    return "\n".join(L) + "\n"


def _refined_section(cases, optima) -> list[str]:
    """The refinement stage against the optimum (each case planned with refine=True)."""
    rows = [c for c in cases.values() if c.refined is not None]
    if not rows:
        return []
    from ..refine import RefineStatus

    out = ["", "### The refined paths against the optimum", "",
           "Each case planned again with the refinement stage (`plan_fleet(..., "
           "refine=True)`, `windgraph simulate SCEN --refine`): every (UAV, target) pair "
           "refined from the graph's route, the targets assigned on the refined costs, and "
           "the UAVs flown along their refined trajectories. Relative errors against the "
           "optimum of the pair each UAV flies:", "",
           "| problem | parameter set | refined estimate vs optimum (mean, max) | "
           "refined flight vs optimum (mean, max) | arrived | fallbacks | graph's estimate "
           "(mean) |", "|---|---|---|---|---|---|---|"]
    worst = 0.0
    for c in rows:
        r = c.refined
        opt = np.array([optima[(c.problem, i, k)]["cost"] for i, k in enumerate(r.assignment)])
        est, sim = np.asarray(r.estimated), np.asarray(r.simulated)
        e_err, s_err = np.abs(est - opt) / opt, np.abs(sim - opt) / opt
        g_opt = np.array([optima[(c.problem, i, k)]["cost"] for i, k in enumerate(c.assignment)])
        g_err = np.abs(np.asarray(c.estimated) - g_opt) / g_opt
        worst = max(worst, float(s_err.max()))
        n_fallback = sum(st is not RefineStatus.REFINED for st in r.status)
        out.append(f"| {c.problem} | {c.params.label} | {100 * e_err.mean():.3f} %, "
                   f"{100 * e_err.max():.3f} % | {100 * s_err.mean():.3f} %, "
                   f"{100 * s_err.max():.3f} % | {sum(r.arrived)}/{len(r.arrived)} | "
                   f"{n_fallback} | {100 * g_err.mean():.2f} % |")
    deepest = max(max(c.refined.barrier_depth) for c in rows)
    farthest = max(max(c.refined.domain_excursion) for c in rows)
    out += ["", f"The largest gap between a refined flight's realised cost and the optimum is "
            f"{100 * worst:.3f} %; the deepest a refined flight went into the wedge is "
            f"{deepest:.2e} and the farthest past the domain's edge {farthest:.2e} (length "
            "units)."]
    return out


def _estimate_detail(cases) -> list[str]:
    out = ["Per UAV (windgraph / paper):", ""]
    for prob in PROBLEMS:
        for ps in PARAMETER_SETS:
            c = cases[(prob, ps.tag)]
            pairs = ", ".join(f"{e:.2f} / {p:.2f}" for e, p in
                              zip(c.estimated, PAPER_COST[prob][ps.tag], strict=True))
            out.append(f"- {prob}, {ps.label}: {pairs}")
    return out


def _causes(cases, optima) -> list[str]:
    """Possible causes of the differences, each tested against this run's numbers."""
    out = ["## Why the numbers differ from the paper's", ""]
    rows = []
    for (prob, tag), c in cases.items():
        if c.assignment != PAPER_ASSIGNMENT[prob][tag]:
            continue
        for i, k in enumerate(c.assignment):
            paper = PAPER_COST[prob][tag][i]
            rows.append((prob, c, i, c.estimated[i], paper, c.estimated_no_barrier[i],
                         c.estimated_wide_domain[i], optima[(prob, i, k)]["cost"]))
    big = [r for r in rows if abs(r[3] - r[4]) > AGREE_ABS]
    wedge = [r for r in big if abs(r[5] - r[4]) <= 0.5 * abs(r[3] - r[4])]
    below_free = [r for r in big if r[4] < r[5] - AGREE_ABS]
    edge = [r for r in big if abs(r[6] - r[4]) <= 0.5 * abs(r[3] - r[4])]
    exact = [r for r in rows if abs(r[3] - r[4]) <= AGREE_ABS]
    out += [
        f"- **Where they agree.** {len(exact)} of {len(rows)} estimates (same assignment) "
        f"agree with the paper's within {AGREE_ABS}; "
        + (", ".join(f"{r[0]} UAV {r[2] + 1} at {r[1].params.label} ({r[3]:.2f})"
                     for r in exact[:6])) + ". Where the paths are the same, the edge "
        "weights are evidently the same: windgraph solves eq. 10 in closed form (with the "
        "rate tau = 1/dt the control set is an interval of tau), and the paper's values "
        "are consistent with that.",
        f"- **The wedge.** Removing the barrier brings {len(wedge)} of the {len(big)} "
        "larger differences to within half of their size"
        + (": " + ", ".join(f"{r[0]} UAV {r[2] + 1} at {r[1].params.label} "
                            f"({r[3]:.2f} → {r[5]:.2f}, paper {r[4]:.2f})" for r in wedge[:4])
           if wedge else "") + ". The paper does not say how it tested crossings; "
        "windgraph drops an edge iff some point of its segment is strictly inside the open "
        "wedge, so a looser test (on nodes or sampled points) would give shorter paths near "
        "the apex."
        + (f" But {len(below_free)} of the paper's values are below windgraph's estimate "
           "even without any barrier ("
           + ", ".join(f"{r[0]} UAV {r[2] + 1} at {r[1].params.label}: paper {r[4]:.2f}, "
                       f"no wedge {r[5]:.2f}, optimum {r[7]:.2f}" for r in below_free[:4])
           + "), which no barrier test explains; their cause is not found."
           if below_free else ""),
        f"- **The domain's edge.** A wider domain (same s, r and nodes) brings {len(edge)} of "
        "them to within half of their size"
        + (" (" + ", ".join(f"{r[0]} UAV {r[2] + 1} at {r[1].params.label}: {r[3]:.2f} → "
                            f"{r[6]:.2f}, paper {r[4]:.2f}" for r in edge[:4]) + ")"
           if edge else "")
        + ", so truncated neighbourhoods at the boundary "
        + ("explain part of the gap." if edge else "are not the cause."),
        "- **Coarse grids.** At s = 4, r = 4√2 every node has the 8 neighbours of the "
        "paper's 'eight neighbourhood search'; the estimate is far from the optimum for any "
        "solver (see the table above), and small differences in edge weights decide the "
        "assignment.",
        "",
        "## Where windgraph departs from the paper on purpose",
        "",
        "- Eq. 6 and eq. 8 drop the lower bounds delta^d; windgraph keeps them (node i is at "
        "`(x1_min + k1 s1, x2_min + k2 s2)`).",
        "- The barrier is called open but written with >=; windgraph treats every barrier as "
        "open (touching its boundary is allowed).",
        "- Guidance: the paper stops within s of the target; windgraph flies the last "
        "stretch straight to it. It also holds the temporary target until reached "
        "(`mode=\"waypoint\"`); the literal eq. 11 (`mode=\"nearest\"`) re-aims at every step "
        "(see the closed-loop table above for what that costs).",
        "- Shortest paths: Dijkstra from the four targets on the reversed graph instead of "
        "Floyd-Warshall (identical costs; Floyd-Warshall at s = 1 would need 13 GB for D).",
    ]
    return out

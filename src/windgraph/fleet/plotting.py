"""Drawing a separated plan: routes, holds and the conflicts that were resolved."""

from __future__ import annotations

from typing import Any

import numpy as np


def plot_routes(routes, starts, targets, ax=None, *, barriers: tuple = (), bounds=None,
                title: str | None = None):
    """Draw UAV routes (each (K_i, 2)) from ``starts`` (M, 2) to ``targets`` (M, 2)."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 6.4))
    _draw_barriers(ax, barriers, bounds)
    colors = plt.get_cmap("tab20" if len(routes) > 10 else "tab10")
    for k, route in enumerate(routes):
        c = colors(k % colors.N)
        if len(route):
            ax.plot(route[:, 0], route[:, 1], "-", color=c, lw=1.6)
        ax.plot(*starts[k], "o", color=c, ms=5)
        ax.plot(*targets[k], "*", color=c, ms=9)
    ax.set_aspect("equal")
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_title(title or f"{len(routes)} UAVs, roadmap routes (no separation asked)")
    return ax


def _draw_barriers(ax, barriers, bounds) -> None:
    if bounds is None or not barriers:
        return
    from shapely.plotting import plot_polygon

    for b in barriers:
        plot_polygon(b.as_polygon(np.asarray(bounds)), ax=ax, add_points=False,
                     color="0.75", alpha=0.6)


def plot_separated_plan(plan: Any, ax=None, *, show_unconstrained: bool = True,
                        barriers: tuple = (), bounds=None, title: str | None = None):
    """Draw a :class:`~windgraph.fleet.deconfliction.SeparatedPlan` on ``ax``.

    Each UAV's separated route is a coloured line from its start (circle) to its target
    (star); its departure delay and holds are hollow circles labelled with their length;
    its unconstrained route is dotted. Every conflict of the unconstrained plan that was
    resolved is a red cross with a dashed circle of diameter ``separation`` (the two UAVs
    were closer than that there). Returns the axes.
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle as CirclePatch

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 6.4))
    _draw_barriers(ax, barriers, bounds)
    colors = plt.get_cmap("tab20" if len(plan.schedules) > 10 else "tab10")
    for k, sch in enumerate(plan.schedules):
        c = colors(k % colors.N)
        if show_unconstrained and k < len(plan.unconstrained_routes):
            route = plan.unconstrained_routes[k]
            ax.plot(route[:, 0], route[:, 1], ":", color=c, lw=1.0, alpha=0.7)
        w = sch.waypoints
        ax.plot(w[:, 0], w[:, 1], "-", color=c, lw=1.6)
        ax.plot(*w[0], "o", color=c, ms=5)
        ax.plot(*w[-1], "*", color=c, ms=9)
        waits = [(w[0], sch.departure_delay)] if sch.departure_delay > 0 else []
        waits += [(h.position, h.end - h.start) for h in sch.holds]
        for pos, length in waits:
            ax.plot(*pos, "o", mfc="none", mec=c, ms=10, mew=1.5)
            ax.annotate(f"{length:.2g}", pos, textcoords="offset points", xytext=(5, 5),
                        fontsize=7, color=c)
    for conflict in plan.resolved_conflicts:
        x, y = conflict.position
        ax.add_patch(CirclePatch((x, y), plan.separation / 2, fill=False, ls="--",
                                 color="red", lw=0.8))
        ax.plot(x, y, "x", color="red", ms=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.set_title(title or f"{len(plan.schedules)} UAVs, separation {plan.separation:g}: "
                          f"{len(plan.resolved_conflicts)} conflicts resolved, "
                          f"+{100 * plan.added_fraction:.1f} % cost")
    return ax

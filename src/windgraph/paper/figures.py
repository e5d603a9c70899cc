"""Figures (matplotlib, the ``plot`` extra). Drawing only: every function takes results
computed elsewhere, draws on the given axes (new ones if ``None``) and returns handles.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import WindgraphError

if TYPE_CHECKING:  # pragma: no cover
    from ..model.problem import Problem
    from ..online.simulation import SimulationResult

#: ``ratio`` label of the convergence series that follows the paper's own (s, r) pairs.
PAPER_SERIES = "paper"

SIMULATED_COLOR = "#d62728"  # red, as the paper's simulated-cost boxes
OPTIMAL_COLOR = "#1f4e9c"  # blue, as the paper's analytical-cost boxes
REFINED_COLOR = "#2ca02c"  # green: the refinement stage's paths and curves


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the environment
        raise ImportError(
            "figures need matplotlib, which is not installed; install the 'plot' extra: "
            "pip install 'windgraph[plot]'"
        ) from None
    return plt


def _axes(ax):
    if ax is None:
        plt = _pyplot()
        _, ax = plt.subplots(figsize=(6, 6))
    return ax


def plot_problem(problem: Problem, ax=None, *, quiver: int = 13) -> dict[str, Any]:
    """Draw the task area, the barriers (grey) and the wind field (quiver).

    Returns a dict of the artists: ``{"barriers": [...], "wind": Quiver}``.
    """
    ax = _axes(ax)
    b = problem.grid.bounds
    handles: dict[str, Any] = {"barriers": []}
    for barrier in problem.barriers:
        shape = barrier.as_polygon(b).intersection(_box(b))
        for poly in getattr(shape, "geoms", [shape]):
            if poly.is_empty:
                continue
            x, y = poly.exterior.xy
            handles["barriers"].append(ax.fill(x, y, color="0.55", alpha=0.6, lw=0, zorder=1)[0])
    g1 = np.linspace(b[0, 0], b[0, 1], quiver)
    g2 = np.linspace(b[1, 0], b[1, 1], quiver)
    x1, x2 = np.meshgrid(g1, g2)
    w = problem.wind(np.stack([x1, x2], axis=-1))
    handles["wind"] = ax.quiver(x1, x2, w[..., 0], w[..., 1], color="0.7", width=0.003,
                                zorder=0, angles="xy")
    ax.set_xlim(b[0])
    ax.set_ylim(b[1])
    ax.set_aspect("equal")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    return handles


def _box(b):
    import shapely

    return shapely.box(b[0, 0], b[1, 0], b[0, 1], b[1, 1])


def plot_flights(result: SimulationResult, ax=None, *, color: str = SIMULATED_COLOR,
                 label_costs: bool = False, **line_kwargs) -> list:
    """Draw each UAV's simulated trajectory; returns the line handles.

    With ``label_costs``, each path gets its realised cost in a box, the boxes kept apart
    and off the start and target markers (:func:`separate_labels`, on the figure as it is
    when this returns).
    """
    ax = _axes(ax)
    lines, labels, markers = [], [], []
    for f in result.flights:
        p = f.trajectory.positions
        (line,) = ax.plot(p[:, 0], p[:, 1], color=color, lw=1.4, zorder=3, **line_kwargs)
        lines.append(line)
        ax.plot(*p[0], "o", color="k", ms=4, zorder=4)
        ax.plot(*f.target, "*", color="k", ms=8, zorder=4)
        markers += [p[0], np.asarray(f.target, dtype=float)]
        if label_costs:
            labels.append(_cost_label(ax, p, f"{f.realised_cost:.2f}", color))
    if labels:
        separate_labels(ax.figure, labels, avoid=[(ax, np.array(markers))])
    return lines


#: Shifts (fractions of the path's length) tried, in turn, for a cost label that would
#: overlap another label or leave the axes (:func:`separate_labels`).
LABEL_SHIFTS = (0.0, 0.07, -0.07, 0.14, -0.14, 0.21, -0.21, 0.28, -0.28, 0.35, -0.35)
#: Distances (points) off the path tried for a cost label, the first preferred.
LABEL_DISTANCES = (11.0, 24.0)
#: Gap kept between two labels' boxes, in pixels at the figure's dpi.
LABEL_GAP_PX = 2.0
#: Half the side of the box a start or target marker keeps free of labels, in pixels.
MARKER_RADIUS_PX = 5.0


def _label_anchor(path: np.ndarray, where: float, side: float,
                  distance: float = LABEL_DISTANCES[0]
                  ) -> tuple[np.ndarray, tuple[float, float]]:
    """The point of ``path`` (K, 2) at fraction ``where`` of its length, and the offset
    ``distance`` points ``side`` (+1 left, -1 right of the direction of travel) off it."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] == 0:
        k = 0
        normal = np.array([0.0, 1.0])
    else:
        k = int(np.searchsorted(arc, where * arc[-1]).clip(1, len(path) - 1))
        tangent = path[k] - path[k - 1]
        tangent = tangent / max(np.hypot(*tangent), 1e-12)
        normal = np.array([-tangent[1], tangent[0]])
    off = distance * side * normal
    return path[k], (float(off[0]), float(off[1]))


def _cost_label(ax, path: np.ndarray, text: str, color: str, where: float = 0.5,
                side: float = 1.0) -> tuple[Any, np.ndarray, float, float]:
    """Write ``text`` in a box beside ``path`` (K, 2), at fraction ``where`` of its length,
    pushed ``side`` (+1 left, -1 right of the direction of travel) off the path.

    Returns the annotation with what :func:`separate_labels` needs to move it."""
    xy, off = _label_anchor(path, where, side)
    label = ax.annotate(text, xy, xytext=off, textcoords="offset points",
                        color=color, fontsize=7.5, ha="center", va="center", zorder=5,
                        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": color,
                              "lw": 0.8, "alpha": 0.9})
    return label, path, where, side


def separate_labels(fig, labels: Sequence[tuple[Any, np.ndarray, float, float]],
                    avoid: Sequence[tuple[Any, np.ndarray]] = ()) -> int:
    """Move cost labels along their paths so that no two overlap; returns how many moved.

    ``labels`` are :func:`_cost_label`'s returns, in order of precedence: each keeps the
    first place, among its preferred one shifted by :data:`LABEL_SHIFTS` along the path,
    on either side and at the :data:`LABEL_DISTANCES` from it, whose box stays inside its
    axes and clear (by :data:`LABEL_GAP_PX`) of the boxes of the labels placed before it
    in the same axes; a label with no such place keeps its preferred one. ``avoid``:
    ``(axes, points (P, 2))`` pairs of markers (data coordinates) that labels must not
    cover either (:data:`MARKER_RADIUS_PX`). Call it once the figure is complete (it runs
    the layout: ``Figure.draw_without_rendering``). On a canvas that has no raster
    renderer to measure the labels with (matplotlib's svg or pdf backends), the labels
    stay where they are and 0 is returned.
    """
    from matplotlib.transforms import Bbox

    renderer_of = getattr(fig.canvas, "get_renderer", None)
    if renderer_of is None:  # a canvas without a raster renderer (svg, pdf): left as is
        return 0
    fig.draw_without_rendering()
    renderer = renderer_of()
    placed: dict[Any, list] = {}
    for ax, points in avoid:
        r = MARKER_RADIUS_PX
        placed.setdefault(ax, []).extend(
            Bbox([[x - r, y - r], [x + r, y + r]])
            for x, y in ax.transData.transform(np.asarray(points, dtype=float)))
    moved = 0
    for label, path, where, side in labels:
        taken = placed.setdefault(label.axes, [])
        frame = label.axes.get_window_extent(renderer)
        chosen = None
        preferred = (0.0, side, LABEL_DISTANCES[0])
        for shift, s, distance in itertools.product(LABEL_SHIFTS, (side, -side),
                                                    LABEL_DISTANCES):
            xy, off = _label_anchor(path, float(np.clip(where + shift, 0.0, 1.0)), s,
                                    distance)
            label.xy = xy
            label.set_position(off)
            box = _label_box(label, renderer)
            inside = (frame.x0 <= box.x0 and box.x1 <= frame.x1
                      and frame.y0 <= box.y0 and box.y1 <= frame.y1)
            if inside and not any(box.overlaps(other) for other in taken):
                chosen = (shift, s, distance)
                break
        if chosen is None:  # nowhere free: the preferred place
            xy, off = _label_anchor(path, where, side)
            label.xy = xy
            label.set_position(off)
        elif chosen != preferred:
            moved += 1
        taken.append(_label_box(label, renderer))
    return moved


def _label_box(label, renderer):
    """The label's box in display pixels, its frame and :data:`LABEL_GAP_PX` included."""
    patch = label.get_bbox_patch()
    if patch is not None:
        label.update_bbox_position_size(renderer)
        box = patch.get_window_extent(renderer)
    else:  # pragma: no cover - every cost label has a frame
        box = label.get_window_extent(renderer)
    return box.padded(LABEL_GAP_PX / 2)


def plot_case_panel(ax, problem: Problem, simulated: Sequence[np.ndarray],
                    optimal: Sequence[np.ndarray | None], simulated_costs: Sequence[float],
                    optimal_costs: Sequence[float], starts: np.ndarray, targets: np.ndarray,
                    title: str, refined: Sequence[np.ndarray] | None = None,
                    refined_costs: Sequence[float] | None = None) -> dict[str, Any]:
    """One panel of Figures 2-3: wind, barrier, simulated (red), optimal (blue) paths, and
    the refined paths (green) when given.

    Parameters
    ----------
    simulated, optimal : sequences of ndarray (K_i, 2)
        Paths per UAV (``None`` for a missing optimal path).
    simulated_costs, optimal_costs : sequences of float
        Written in red and blue boxes beside each path.
    starts, targets : ndarray (M, 2)
    refined : sequence of ndarray (K_i, 2), optional
        The refined trajectory of each UAV (drawn dotted, green; the cost
        ``refined_costs[i]`` written at its end).

    Returns
    -------
    dict
        :func:`plot_problem`'s handles, and ``"simulated"``, ``"optimal"``, ``"refined"``
        (line lists), ``"labels"`` (the cost labels, simulated and optimal first): give
        them to :func:`separate_labels` once the figure is complete, with ``(ax,
        handles["markers"])`` (the starts and targets, (2M, 2)) to avoid.
    """
    handles = plot_problem(problem, ax)
    handles["simulated"], handles["optimal"], handles["refined"] = [], [], []
    labels: list[tuple[Any, np.ndarray, float, float]] = []  # simulated and optimal
    later: list[tuple[Any, np.ndarray, float, float]] = []  # refined: placed after them
    for i, path in enumerate(refined or []):
        (h,) = ax.plot(path[:, 0], path[:, 1], color=REFINED_COLOR, lw=1.2, ls=":", zorder=3)
        handles["refined"].append(h)
        if refined_costs is not None:
            later.append(_cost_label(ax, path, f"{i + 1}: {refined_costs[i]:.2f}",
                                     REFINED_COLOR, where=0.9, side=1.0))
    m = len(simulated)
    for i, path in enumerate(simulated):
        # stagger the labels of neighbouring paths along their length
        where = 0.2 + 0.6 * (i + 0.5) / max(m, 1)
        (h,) = ax.plot(path[:, 0], path[:, 1], color=SIMULATED_COLOR, lw=1.3, zorder=3)
        handles["simulated"].append(h)
        labels.append(_cost_label(ax, path, f"{i + 1}: {simulated_costs[i]:.2f}",
                                  SIMULATED_COLOR, where=where, side=1.0))
        opt = optimal[i]
        if opt is not None:
            (h,) = ax.plot(opt[:, 0], opt[:, 1], color=OPTIMAL_COLOR, lw=1.1, ls="--", zorder=2)
            handles["optimal"].append(h)
            labels.append(_cost_label(ax, opt, f"{i + 1}: {optimal_costs[i]:.2f}",
                                      OPTIMAL_COLOR, where=where, side=-1.0))
        ax.annotate(str(i + 1), starts[i], xytext=(-7, 5), textcoords="offset points",
                    fontsize=8, fontweight="bold", zorder=5)
    ax.plot(starts[:, 0], starts[:, 1], "o", color="k", ms=4, zorder=4)
    ax.plot(targets[:, 0], targets[:, 1], "*", color="k", ms=9, zorder=4)
    ax.set_title(title, fontsize=10)
    handles["labels"] = labels + later
    handles["markers"] = np.concatenate([starts, targets])
    return handles


def plot_convergence(records: Sequence[dict], axes=None) -> dict[str, Any]:
    """Relative error of the estimated and simulated costs against the optimum versus ``s``.

    ``records``: dicts with keys ``problem``, ``s``, ``ratio`` (r/s, as a label; the label
    :data:`PAPER_SERIES` draws the paper's own parameter sets in black), ``r_over_s``,
    ``estimated_error``, ``simulated_error`` (relative, >= 0); optionally
    ``refined_estimated_error`` and ``refined_simulated_error`` (drawn green).
    """
    plt = _pyplot()
    problems = sorted({r["problem"] for r in records}, key=["time", "fuel"].index)
    if axes is None:
        _, axes = plt.subplots(1, len(problems), figsize=(5.2 * len(problems), 4.8),
                               squeeze=False, layout="constrained")
        axes = axes[0]
    if len(axes) != len(problems):
        raise WindgraphError(f"need {len(problems)} axes, got {len(axes)}")
    # by r/s (the paper's series first where its r/s ties with another's, then by label:
    # the set's order changes from process to process with the strings' hashes)
    ratios = sorted({r["ratio"] for r in records},
                    key=lambda lab: (next(x["r_over_s"] for x in records if x["ratio"] == lab),
                                     lab != PAPER_SERIES, lab))
    # the grid series' colours: the cycle without the refinement's green (which would
    # read as a refined curve)
    from matplotlib.colors import same_color

    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color") or ["#1f77b4"]
    colors = [c for c in cycle if not same_color(c, REFINED_COLOR)] or ["#1f77b4"]
    lines = []
    for ax, prob in zip(axes, problems, strict=True):
        for c, ratio in enumerate(ratios):
            rows = sorted((r for r in records if r["problem"] == prob and r["ratio"] == ratio),
                          key=lambda r: -r["s"])
            s = [r["s"] for r in rows]
            color = "k" if ratio == PAPER_SERIES else colors[c % len(colors)]
            name = "paper's (s, r)" if ratio == PAPER_SERIES else f"r = {ratio}"
            lines += ax.plot(s, [100 * r["estimated_error"] for r in rows], "-o", ms=4,
                             color=color, label=f"estimated, {name}")
            lines += ax.plot(s, [100 * r["simulated_error"] for r in rows], "--s", ms=3,
                             color=color, alpha=0.75, label=f"simulated, {name}")
            refined = [r for r in rows if "refined_estimated_error" in r]
            if refined:
                rs = [r["s"] for r in refined]
                lines += ax.plot(rs, [100 * r["refined_estimated_error"] for r in refined],
                                 "-^", ms=4, color=REFINED_COLOR, label=f"refined, {name}")
                lines += ax.plot(rs, [100 * r["refined_simulated_error"] for r in refined],
                                 "--v", ms=3, color=REFINED_COLOR, alpha=0.75,
                                 label=f"refined, simulated, {name}")
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.set_xscale("log")
        ax.set_yscale("log")
        sizes = sorted({r["s"] for r in records})
        ax.set_xticks(sizes)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.3g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        # decades labelled, the ticks between them not (their labels collide)
        ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.invert_xaxis()
        ax.set_xlabel("mesh size $s$")
        ax.set_ylabel("mean relative error vs optimum (%)")
        ax.set_title(f"{prob}-optimal problem", fontsize=10)
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
    # one legend for the panels (they draw the same series), below them: inside, it
    # would cover the curves, which span the whole height
    handles, labels = [], []
    for ax in axes:  # each series once, wherever it is drawn (refined ones may be in one)
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(handle)
                labels.append(label)
    figure = axes[0].figure
    if getattr(figure, "get_layout_engine", lambda: None)() is not None:
        legend = figure.legend(handles, labels, loc="outside lower center",
                               ncol=min(5, len(labels)), fontsize=7.5, frameon=False)
    else:  # without a layout engine, "outside" is not available: below the axes
        legend = axes[0].legend(handles, labels, loc="upper left", fontsize=7,
                                bbox_to_anchor=(0.0, -0.15), ncol=min(5, len(labels)),
                                frameon=False)
    return {"axes": axes, "lines": lines, "legend": legend}

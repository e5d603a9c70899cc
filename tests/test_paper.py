"""The paper's Section 4 scenarios: ``examples/*.toml`` are the same as ``paper_scenario``."""

from __future__ import annotations

import copy
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import EXAMPLES

from windgraph import load_scenario
from windgraph.paper import data as paper
from windgraph.paper.data import (
    PAPER_ASSIGNMENT,
    PAPER_COST,
    PARAMETER_SETS,
    PROBLEMS,
    STARTS,
    TARGETS,
    paper_scenario,
    paper_scenario_dict,
)

NAMES = [(problem, ps.tag) for problem in PROBLEMS for ps in PARAMETER_SETS]


def test_every_example_file_is_a_paper_scenario():
    files = {p.name for p in EXAMPLES.glob("*.toml")}
    assert files == {f"{problem}_{tag}.toml" for problem, tag in NAMES}


@pytest.mark.parametrize(("problem", "tag"), NAMES)
def test_example_file_equals_paper_scenario(problem, tag):
    from_file = load_scenario(EXAMPLES / f"{problem}_{tag}.toml")
    built = paper_scenario(problem, tag)
    assert built.problem.fingerprint  # not a problem with user callables
    assert from_file.problem.fingerprint == built.problem.fingerprint
    a, b = from_file.require_fleet(), built.require_fleet()
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.targets, b.targets)
    assert a.assignment == b.assignment == "permutations"
    assert from_file.simulation == built.simulation
    assert built.simulation.dt == 1e-3


@pytest.mark.parametrize("ps", PARAMETER_SETS, ids=lambda ps: ps.tag)
def test_parameter_sets(ps):
    expected = {"s4": (4.0, 4 * math.sqrt(2), 51), "s2": (2.0, 2 * math.sqrt(5), 101),
                "s4-3": (4 / 3, 16 / 3, 151), "s1": (1.0, 5.0, 201)}[ps.tag]
    s, r, nodes = expected
    assert ps.nodes == nodes
    for problem in PROBLEMS:
        sc = paper_scenario(problem, ps)
        grid = sc.problem.grid
        assert grid.shape == (nodes, nodes)
        np.testing.assert_allclose(grid.spacing, s, rtol=1e-12)
        np.testing.assert_allclose(sc.problem.radius, r, rtol=1e-12)
        assert sc.problem.cost.kind == problem
        assert len(sc.problem.barriers) == 1


def test_fleets_are_the_papers():
    assert STARTS["time"] == [[-100.0, -10.0], [-100.0, 10.0], [-80.0, -10.0], [-80.0, 10.0]]
    assert TARGETS["time"] == [[90.0, 50.0], [90.0, 25.0], [40.0, -70.0], [50.0, -80.0]]
    for problem in PROBLEMS:
        for tag, assignment in PAPER_ASSIGNMENT[problem].items():
            assert sorted(assignment) == [0, 1, 2, 3], (problem, tag)
            assert len(PAPER_COST[problem][tag]) == 4


def test_scenario_dict_is_a_fresh_mapping(monkeypatch):
    """Editing one returned mapping (say, to add a UAV) must not change the next one."""
    # private copies of the module's tables, so that a failure here cannot leak into
    # other tests of the session
    for name in ("STARTS", "TARGETS", "WEDGE"):
        monkeypatch.setattr(paper, name, copy.deepcopy(getattr(paper, name)))
    ps = PARAMETER_SETS[0]
    d = paper_scenario_dict("time", ps)
    d["fleet"]["starts"].append([0.0, -50.0])
    d["fleet"]["starts"][0][0] = -99.0
    d["barrier"][0]["a"][0][0] = 0.0
    again = paper_scenario_dict("time", ps)
    assert again["fleet"]["starts"] == [[-100.0, -10.0], [-100.0, 10.0], [-80.0, -10.0],
                                        [-80.0, 10.0]]
    assert again["barrier"][0]["a"] == [[-8.0, 1.0], [8.0, 1.0]]


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(ValueError, match="s4, s2, s4-3, s1"):
        paper_scenario("time", "s3")
    with pytest.raises(ValueError, match="time, fuel"):
        paper_scenario("distance", "s4")


@pytest.mark.needs_matplotlib
def test_convergence_figure_keeps_green_for_the_refinement_and_one_legend():
    from matplotlib.colors import same_color

    from windgraph.paper.figures import PAPER_SERIES, REFINED_COLOR, _pyplot, plot_convergence

    records = []
    for problem in ("time", "fuel"):
        # five grid series, so that the colour cycle reaches its green (the third colour)
        for ratio, r_over_s in (("√2 s", 1.41), (PAPER_SERIES, 2.0), ("√5 s", 2.24),
                                ("4 s", 4.0), ("8 s", 8.0)):
            for s in (4.0, 2.0, 1.0):
                row = {"problem": problem, "s": s, "ratio": ratio, "r_over_s": r_over_s,
                       "estimated_error": 0.1 / r_over_s, "simulated_error": 0.08 / r_over_s}
                if ratio == PAPER_SERIES:
                    row |= {"refined_estimated_error": 3e-5, "refined_simulated_error": 1e-6}
                records.append(row)
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, layout="constrained")
    out = plot_convergence(records, axes=axes)
    fig.canvas.draw()
    for ax in axes:
        for line in ax.get_lines():
            refined = line.get_label().startswith("refined")
            assert same_color(line.get_color(), REFINED_COLOR) == refined, line.get_label()
        # decades labelled (10 .. 1e-4 here), the minor ticks between them not
        assert all(t.get_text() == "" for t in ax.yaxis.get_minorticklabels())
        assert ax.get_legend() is None  # the one legend is the figure's, below the panels
    labels = [t.get_text() for t in out["legend"].get_texts()]
    assert len(labels) == len(set(labels)) == 2 * 5 + 2
    plt.close(fig)


@pytest.mark.needs_matplotlib
def test_convergence_figure_orders_its_series_alike_in_every_process():
    # the paper's series ties in r/s with the r = sqrt(2) s one (its first set is s = 4,
    # r = 4 sqrt(2)); the series came from a set of strings, whose order follows the
    # strings' hashes, so the colours and the legend changed from run to run
    script = (
        "from windgraph.paper.figures import PAPER_SERIES, _pyplot, plot_convergence\n"
        "rows = [{'problem': 'time', 's': s, 'ratio': lab, 'r_over_s': q,\n"
        "         'estimated_error': 0.1, 'simulated_error': 0.05}\n"
        "        for lab, q in (('√2 s', 1.41), (PAPER_SERIES, 1.41), ('4 s', 4.0))\n"
        "        for s in (4.0, 2.0)]\n"
        "fig, axes = _pyplot().subplots(1, 1, squeeze=False, layout='constrained')\n"
        "out = plot_convergence(rows, axes=axes[0])\n"
        "print([t.get_text() for t in out['legend'].get_texts()])\n")
    orders = set()
    for seed in range(6):
        env = {**os.environ, "PYTHONHASHSEED": str(seed), "MPLBACKEND": "Agg"}
        done = subprocess.run([sys.executable, "-c", script], env=env, check=True,
                              capture_output=True, text=True)
        orders.add(done.stdout.strip())
    assert orders == {str(["estimated, paper's (s, r)", "simulated, paper's (s, r)",
                           "estimated, r = √2 s", "simulated, r = √2 s",
                           "estimated, r = 4 s", "simulated, r = 4 s"])}


@pytest.mark.needs_matplotlib
def test_convergence_legend_lists_series_drawn_in_one_panel_only():
    from windgraph.paper.figures import PAPER_SERIES, _pyplot, plot_convergence

    records = [{"problem": problem, "s": s, "ratio": PAPER_SERIES, "r_over_s": 2.0,
                "estimated_error": 0.1, "simulated_error": 0.05,
                **({"refined_estimated_error": 1e-4, "refined_simulated_error": 1e-5}
                   if problem == "fuel" else {})}
               for problem in ("time", "fuel") for s in (4.0, 2.0)]
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, layout="constrained")
    labels = [t.get_text() for t in plot_convergence(records, axes=axes)["legend"].get_texts()]
    assert labels == ["estimated, paper's (s, r)", "simulated, paper's (s, r)",
                      "refined, paper's (s, r)", "refined, simulated, paper's (s, r)"]
    plt.close(fig)


@pytest.mark.needs_matplotlib
def test_cost_labels_of_coincident_paths_are_moved_apart_inside_the_axes():
    from windgraph.paper.figures import _pyplot, plot_case_panel, separate_labels

    problem = paper_scenario("time", PARAMETER_SETS[0]).problem
    # three UAVs on the same arc, so that every label's preferred place is shared
    theta = np.linspace(0.0, np.pi, 60)
    arc = 60.0 * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    paths = [arc, arc.copy(), arc.copy()]
    starts, targets = arc[[0, 0, 0]], arc[[-1, -1, -1]]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 6), layout="constrained")
    handles = plot_case_panel(ax, problem, paths, paths, [1.0, 2.0, 3.0], [1.0, 2.0, 3.0],
                              starts, targets, "coincident", refined=paths,
                              refined_costs=[1.0, 2.0, 3.0])
    labels = handles["labels"]
    assert len(labels) == 9
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()

    def boxes():
        return [label.get_bbox_patch().get_window_extent(renderer) for label, *_ in labels]

    before = boxes()
    assert any(a.overlaps(b) for i, a in enumerate(before) for b in before[i + 1:])
    moved = separate_labels(fig, labels, avoid=[(ax, handles["markers"])])
    fig.canvas.draw()
    after = boxes()
    marks = ax.transData.transform(handles["markers"])
    assert not any(b.contains(x, y) for b in after for x, y in marks)
    assert moved > 0
    assert not any(a.overlaps(b) for i, a in enumerate(after) for b in after[i + 1:])
    frame = ax.get_window_extent(renderer)
    assert all(frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1
               for b in after)
    # the first label (UAV 1's simulated cost) keeps its preferred place
    assert labels[0][0].get_position() == before_position(labels[0])
    plt.close(fig)


def before_position(label):
    from windgraph.paper.figures import _label_anchor

    _, path, where, side = label
    return _label_anchor(path, where, side)[1]


@pytest.mark.needs_matplotlib
def test_flight_cost_labels_are_kept_apart():
    from windgraph.paper.figures import _pyplot
    from windgraph.planner import fly, plan_fleet

    # the paper's time fleet at s = 4: UAVs 1 and 2 (and 3 and 4) fly side by side
    result = fly(plan_fleet(paper_scenario("time", PARAMETER_SETS[0])), dt=1e-2)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(4, 4))
    result.plot(ax=ax, label_costs=True)
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_bbox_patch().get_window_extent(renderer) for t in ax.texts]
    assert len(boxes) == len(result.flights)
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    plt.close(fig)


@pytest.mark.needs_matplotlib
def test_labels_on_a_canvas_without_a_raster_renderer_stay_put():
    from matplotlib.backends.backend_svg import FigureCanvasSVG
    from matplotlib.figure import Figure

    from windgraph.paper.figures import _cost_label, separate_labels

    fig = Figure()
    FigureCanvasSVG(fig)
    ax = fig.add_subplot()
    path = np.array([[0.0, 0.0], [1.0, 0.0]])
    labels = [_cost_label(ax, path, "1: 1.00", "k"), _cost_label(ax, path, "2: 2.00", "k")]
    assert separate_labels(fig, labels) == 0
    assert labels[0][0].get_position() == labels[1][0].get_position()

"""Shared builders for the windgraph test suite.

Everything random is drawn from a seeded :class:`numpy.random.Generator` so that a
failure reproduces; each test module names its own tolerances.
"""

from __future__ import annotations

import copy
import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from windgraph import (
    BoxControl,
    Circle,
    DiskControl,
    ExpressionWind,
    FuelCost,
    Grid,
    HalfPlanes,
    Polygon,
    Problem,
    RotationWind,
    TimeCost,
    UniformWind,
)

# No example database on disk (tests must leave the checkout as they found it), no
# deadline (the first call of a numpy kernel can be slow on a cold machine), and the same
# examples on every run (derandomize): the suite is a fixed, seeded check, so CI and a
# developer see the same result. `HYPOTHESIS_PROFILE=explore` draws fresh random examples
# (10x as many) to hunt for new counterexamples; `make fuzz` is the long hunt.
settings.register_profile("windgraph", database=None, deadline=None, derandomize=True)
settings.register_profile("explore", database=None, deadline=None,
                          max_examples=10 * settings.default.max_examples)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "windgraph"))

#: Optional extras the tests may need: marker -> (module it needs, extra that installs it).
#: A test marked ``@pytest.mark.needs_numba`` (etc.) is skipped cleanly when its module is
#: not installed, so that ``pip install windgraph[test]`` alone gives a green suite;
#: ``make test`` installs every extra, so nothing is skipped there (python-control's
#: conftest does the same for slycot).
OPTIONAL_EXTRAS = {
    "needs_numba": ("numba", "fast"),
    "needs_dask": ("distributed", "distributed"),
    "needs_matplotlib": ("matplotlib", "plot"),
    "needs_casadi": ("casadi", "refine"),
}


def has_module(name: str) -> bool:
    """Whether ``name`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # pragma: no cover - a broken installation
        return False


#: The simulation engines, the compiled one marked as needing numba.
ENGINES = ("numpy", pytest.param("numba", marks=pytest.mark.needs_numba))


def pytest_collection_modifyitems(config, items):
    missing = {marker: (module, extra) for marker, (module, extra) in OPTIONAL_EXTRAS.items()
               if not has_module(module)}
    for item in items:
        for marker, (module, extra) in missing.items():
            if marker in item.keywords:
                item.add_marker(pytest.mark.skip(
                    reason=f"needs {module} (pip install 'windgraph[{extra}]')"))


REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "examples"

#: The paper's wedge barrier {x2 > 8 x1 + 60, x2 > -8 x1 + 60} (Section 4).
WEDGE_A = [[-8.0, 1.0], [8.0, 1.0]]
WEDGE_B = [60.0, 60.0]


def wedge() -> HalfPlanes:
    return HalfPlanes.create(WEDGE_A, WEDGE_B)


def grid3() -> Grid:
    """The 3x3 grid of spacing 1 on [0, 2]^2: node i sits at (i // 3, i % 3)."""
    return Grid.from_bounds([[0.0, 2.0], [0.0, 2.0]], (3, 3))


SQRT2 = float(np.sqrt(2.0))


def problem3(control, cost, wind=(1.0, 0.0), radius=SQRT2, barriers=()):
    """The 3x3 grid in a uniform wind with the 8-neighbourhood (r = sqrt 2)."""
    return Problem(grid3(), radius, UniformWind(wind), control, cost, tuple(barriers))


def random_polygon(rng: np.random.Generator, center, size) -> Polygon:
    """A random star-shaped (generally non-convex) simple polygon around ``center``."""
    n = int(rng.integers(3, 8))
    # increasing angles kept apart: the star is simple and not degenerate
    angles = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False) + rng.uniform(0, 0.5 / n, n)
    radii = size * rng.uniform(0.3, 1.0, n)
    v = np.asarray(center) + np.stack([radii * np.cos(angles), radii * np.sin(angles)], -1)
    return Polygon.create(v)


def random_barrier(rng: np.random.Generator, bounds: np.ndarray):
    lo, hi = bounds[:, 0], bounds[:, 1]
    ext = hi - lo
    center = lo + rng.uniform(0.2, 0.8, 2) * ext
    kind = rng.integers(3)
    if kind == 0:
        return Circle(tuple(center.tolist()), float(rng.uniform(0.1, 0.3) * ext.min()))
    if kind == 1:
        return random_polygon(rng, center, 0.3 * ext.min())
    # a wedge or strip of 1-3 half-planes through points near the centre
    k = int(rng.integers(1, 4))
    normals = rng.normal(size=(k, 2))
    points = center + rng.normal(scale=0.1, size=(k, 2)) * ext
    return HalfPlanes.create(normals, np.einsum("kj,kj->k", normals, points))


def random_wind(rng: np.random.Generator):
    kind = rng.integers(3)
    if kind == 0:
        return UniformWind(tuple(rng.normal(0.0, 2.5, 2).tolist()))
    if kind == 1:
        return RotationWind(float(rng.uniform(-0.6, 0.6)))
    a, c = rng.uniform(0.5, 4.0, 2)
    b, d = rng.uniform(1.0, 6.0, 2)
    return ExpressionWind(f"{a:.4f}*sin(x2/{b:.4f}) + 0.5", f"{c:.4f}*cos(x1/{d:.4f})*x2/5")


def random_problem(rng: np.random.Generator, max_axis: int = 8) -> Problem:
    """A random small problem: anisotropic grid, any wind kind, control, cost, barriers."""
    n1, n2 = (int(n) for n in rng.integers(2, max_axis + 1, 2))
    x0 = rng.uniform(-6.0, 3.0, 2)
    ext = rng.uniform(2.0, 9.0, 2)
    bounds = np.stack([x0, x0 + ext], -1)
    grid = Grid.from_bounds(bounds, (n1, n2))
    s = grid.spacing
    radius = float(rng.uniform(s.max(), 2.5 * s.max()))  # every axis joined
    control = (
        BoxControl(tuple(rng.uniform(1.5, 5.0, 2).tolist()))
        if rng.integers(2)
        else DiskControl(float(rng.uniform(1.5, 5.0)))
    )
    cost = TimeCost() if rng.integers(2) else FuelCost()
    barriers = tuple(random_barrier(rng, bounds) for _ in range(int(rng.integers(0, 3))))
    return Problem(grid, radius, random_wind(rng), control, cost, barriers)


#: A valid scenario mapping (the parsed TOML); tests copy and break it.
BASE_SCENARIO = {
    "domain": {"bounds": [[-10.0, 10.0], [-10.0, 10.0]]},
    "grid": {"nodes": [11, 11], "radius": 2.9},
    "wind": {"kind": "rotation", "omega": 0.08},
    "control": {"kind": "box", "umax": [10.0, 10.0]},
    "cost": {"kind": "time"},
    "barrier": [{"kind": "halfplanes", "a": [[-8.0, 1.0], [8.0, 1.0]], "b": [6.0, 6.0]}],
    "fleet": {
        "starts": [[-10.0, -1.0], [-8.0, 1.0]],
        "targets": [[9.0, 5.0], [4.0, -7.0]],
        "assignment": "permutations",
    },
}


@pytest.fixture
def base_scenario() -> dict:
    """A deep copy of :data:`BASE_SCENARIO` to mutate."""
    return copy.deepcopy(BASE_SCENARIO)


def dense_weights(matrix) -> np.ndarray:
    """Sparse edge weights to a dense array with ``inf`` for a missing edge (zeros kept)."""
    coo = matrix.tocoo()
    out = np.full(matrix.shape, np.inf)
    out[coo.row, coo.col] = coo.data
    return out


def assert_next_hops_consistent(W: np.ndarray, D: np.ndarray, P: np.ndarray, rtol: float):
    """The conventions of ``P`` and Bellman's equation, for dense ``W`` (inf = no edge).

    ``P[i, i] = i``; ``P[i, j] = -1`` exactly where ``D[i, j] = inf``; otherwise ``P[i, j]``
    is an out-neighbour ``k`` of ``i`` with ``D[i, j] = c(i, k) + D[k, j]``.
    """
    n = len(D)
    idx = np.arange(n)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    np.testing.assert_array_equal(np.diag(P), idx)
    np.testing.assert_array_equal(P == -1, np.isinf(D))
    i, j = np.nonzero(np.isfinite(D) & (idx[:, None] != idx[None, :]))
    k = P[i, j]
    assert np.all(np.isfinite(W[i, k])), "a next hop that is not an out-neighbour"
    np.testing.assert_allclose(W[i, k] + D[k, j], D[i, j], rtol=rtol, atol=rtol)


# --- the hand-solved 3x3 grid ---------------------------------------------------------------
SQ3, SQ5, SQ7 = np.sqrt(3.0), np.sqrt(5.0), np.sqrt(7.0)
T_NW = (SQ7 + 1.0) / 3.0

# Eq. 10 by hand in the wind w = (1, 0), control bound 2 (see test_edge_costs.py for the
# derivations), for the eight unit steps (dk1, dk2) of the 3x3 grid.
#: shared by test_graph.py (edge weights) and test_shortest_paths.py (D and P).
STEP_COSTS = {
    ("box", "time"): {(1, 0): 1 / 3, (-1, 0): 1.0, (0, 1): 0.5, (0, -1): 0.5, (1, 1): 0.5,
                      (1, -1): 0.5, (-1, 1): 1.0, (-1, -1): 1.0},
    ("disk", "time"): {(1, 0): 1 / 3, (-1, 0): 1.0, (0, 1): 1 / SQ3, (0, -1): 1 / SQ3,
                       (1, 1): 2 / (1 + SQ7), (1, -1): 2 / (1 + SQ7), (-1, 1): 2 / (SQ7 - 1),
                       (-1, -1): 2 / (SQ7 - 1)},
    ("box", "fuel"): {(1, 0): 0.0, (-1, 0): 2.0, (0, 1): SQ5 / 2, (0, -1): SQ5 / 2,
                      (1, 1): 1.0, (1, -1): 1.0, (-1, 1): SQ5, (-1, -1): SQ5},
    ("disk", "fuel"): {(1, 0): 0.0, (-1, 0): 2.0, (0, 1): 2 / SQ3, (0, -1): 2 / SQ3,
                       (1, 1): 1.0, (1, -1): 1.0, (-1, 1): np.hypot(1 + T_NW, 1.0),
                       (-1, -1): np.hypot(1 + T_NW, 1.0)},
}

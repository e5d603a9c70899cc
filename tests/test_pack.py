"""The one packer of a problem into kernel arguments (windgraph._compiled.pack)."""

from __future__ import annotations

import numpy as np
import pytest

from windgraph import (
    BoxControl,
    CallableWind,
    Circle,
    CustomCost,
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
from windgraph._compiled.pack import (
    BarrierCode,
    ControlCode,
    CostCode,
    EndCode,
    WindCode,
    pack_barriers,
    pack_flight,
    pack_model,
    unsupported,
)

GRID = Grid.from_bounds([[-2.0, 2.0], [-1.0, 3.0]], (5, 5))


def problem(wind=None, control=None, cost=None, barriers=()) -> Problem:
    return Problem(GRID, 1.5, wind or RotationWind(0.08), control or BoxControl((2.0, 3.0)),
                   cost or TimeCost(), tuple(barriers))


def test_codes_are_distinct_small_integers():
    for enum in (WindCode, ControlCode, CostCode, BarrierCode, EndCode):
        values = [int(m) for m in enum]
        assert values == list(range(len(values)))


def test_model_is_packed_by_what_each_object_answers():
    m = pack_model(problem(UniformWind((1.5, -0.5)), DiskControl(4.0), FuelCost()))
    assert m is not None
    assert (m.wind_kind, m.control, m.cost) == (WindCode.UNIFORM, ControlCode.DISK, CostCode.FUEL)
    assert m.wind_params.tolist() == [1.5, -0.5] and m.wind_params.dtype == np.float64
    assert (m.umax0, m.umax1, m.speed) == (0.0, 0.0, 4.0)
    m = pack_model(problem(RotationWind(0.25), BoxControl((2.0, 3.0)), TimeCost()))
    assert m is not None
    assert (m.wind_kind, m.control, m.cost) == (WindCode.ROTATION, ControlCode.BOX, CostCode.TIME)
    assert m.wind_params.tolist() == [0.25, -0.25]
    assert (m.umax0, m.umax1, m.speed) == (2.0, 3.0, 0.0)


@pytest.mark.parametrize("p, what", [
    (problem(wind=ExpressionWind("x2", "0")), "rotation and uniform winds, not ExpressionWind"),
    (problem(wind=CallableWind(lambda x: 0 * x)), "winds, not CallableWind"),
    (problem(cost=CustomCost(lambda p, u: np.ones(len(u)))), "fuel and time costs, not CustomCost"),
])
def test_objects_without_a_compiled_form_are_refused_with_the_reason(p, what):
    assert pack_model(p) is None and pack_flight(p) is None
    reason = unsupported(p, "the engine")
    assert reason is not None and reason.startswith("the engine supports") and what in reason


def test_barriers_are_packed_exactly_and_polygons_refused():
    wedge = HalfPlanes.create([[-8.0, 1.0], [8.0, 1.0]], [60.0, 60.0])
    tri = HalfPlanes.create([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]], [0.0, 0.0, -1.0])
    disk = Circle((0.5, 1.0), 0.25)
    b = pack_barriers((wedge, disk, tri))
    assert b is not None
    assert b.hp_n.tolist() == [2, 3] and b.hp_a.shape == (2, 3, 2) and b.hp_b.shape == (2, 3)
    np.testing.assert_array_equal(b.hp_a[0, :2], wedge.a)
    np.testing.assert_array_equal(b.hp_b[1], tri.b)
    np.testing.assert_array_equal(b.hp_a[0, 2], [0.0, 0.0])  # padding
    assert b.circles.tolist() == [[0.5, 1.0, 0.25]]
    empty = pack_barriers(())
    assert empty is not None and empty.hp_a.shape == (0, 1, 2) and empty.circles.shape == (0, 3)
    assert pack_barriers((disk, Polygon.create([[0, 0], [1, 0], [0, 1]]))) is None
    flight = pack_flight(problem(barriers=(wedge, disk)))
    assert flight is not None
    assert flight.model.wind_kind == WindCode.ROTATION and flight.barriers.hp_n.tolist() == [2]
    assert flight.barriers.circles.tolist() == [[0.5, 1.0, 0.25]]


def test_compiled_wind_equals_the_numpy_wind_bit_for_bit():
    kernels = pytest.importorskip("windgraph._compiled.kernels")
    rng = np.random.default_rng(7)
    points = rng.uniform(-50, 50, (20, 2))
    for wind in (RotationWind(0.08), RotationWind(-1.5), UniformWind((2.5, -1.25))):
        packed = wind.kernel_params()
        got = np.array([kernels.wind_at(packed.code, packed.params, x0, x1) for x0, x1 in points])
        np.testing.assert_array_equal(got, wind(points))


def test_separable_winds_depend_on_the_other_axis_only():
    rng = np.random.default_rng(3)
    p = rng.uniform(-10, 10, (50, 2))
    for wind in (RotationWind(0.3), UniformWind((1.0, 2.0)), ExpressionWind("x2", "x1 * 0.5")):
        q = p.copy()
        q[:, 0] = rng.uniform(-10, 10, 50)  # move along x1: w1 must not change
        separable = bool(np.array_equal(wind(p)[:, 0], wind(q)[:, 0]))
        assert wind.separable_by_axis <= separable  # declared separable => is separable


def test_rigid_motion_reproduces_the_wind():
    rng = np.random.default_rng(5)
    p = rng.uniform(-10, 10, (30, 2))
    for wind in (RotationWind(0.3), UniformWind((1.0, 2.0))):
        m = wind.rigid_motion()
        expected = m.omega * np.stack([p[:, 1], -p[:, 0]], axis=-1) + m.drift
        np.testing.assert_allclose(wind(p), expected, rtol=0, atol=1e-15)
    assert ExpressionWind("x2", "0").rigid_motion() is None


def test_control_projection_is_admissible_and_fixes_admissible_controls():
    rng = np.random.default_rng(11)
    u = rng.uniform(-10, 10, (100, 2))
    for control in (BoxControl((2.0, 3.0)), DiskControl(4.0)):
        projected = control.project(u)
        assert control.contains(projected).all()
        inside = control.contains(u)
        np.testing.assert_array_equal(projected[inside], u[inside])
    np.testing.assert_array_equal(BoxControl((2.0, 3.0)).axis_limits(), [2.0, 3.0])
    assert BoxControl((2.0, 3.0)).radial_limit() is None
    assert DiskControl(4.0).radial_limit() == 4.0 and DiskControl(4.0).axis_limits() is None


# --- numba's on-disk cache: stale indexes (windgraph._compiled.disk_cache) ----------------
@pytest.mark.needs_numba
def test_unreadable_numba_indexes_are_removed_and_nothing_else(tmp_path):
    import pickle

    import numba

    from windgraph._compiled.disk_cache import discard_unreadable

    source = tmp_path / "pkg" / "online"
    cache = source / "__pycache__"
    cache.mkdir(parents=True)
    (source / "loop.py").write_text("")
    version = pickle.dumps(numba.__version__)
    # an index naming a class that a newer windgraph renamed: numba fails to unpickle it
    renamed = b"cwindgraph.online.closed_loop\nSteppingOfAnOlderRelease\n."
    (cache / "loop.fly-419.py311.nbi").write_bytes(version + renamed)
    (cache / "loop.fly-419.py311.1.nbc").write_bytes(b"data")
    (cache / "loop.fly-419.py311.2.nbc").write_bytes(b"data")
    # a readable index, and one of another numba version (numba skips it unread): kept
    (cache / "loop.step-12.py311.nbi").write_bytes(version + pickle.dumps(("stamp", {})))
    (cache / "loop.step-12.py311.1.nbc").write_bytes(b"data")
    (cache / "loop.old-7.py311.nbi").write_bytes(pickle.dumps("0.1.0") + renamed)
    (cache / "other.pyc").write_bytes(b"not numba's")
    # not numba's files, although unreadable too: other names, or no such source here
    (cache / "notes.nbi").write_bytes(version + renamed)
    (cache / "loop.fly-419.py311.backup.nbc").write_bytes(b"a user's copy")
    (cache / "gone.fly-3.py311.nbi").write_bytes(version + renamed)

    removed = discard_unreadable(tmp_path / "pkg")
    assert sorted(p.name for p in removed) == ["loop.fly-419.py311.1.nbc",
                                               "loop.fly-419.py311.2.nbc",
                                               "loop.fly-419.py311.nbi"]
    assert sorted(p.name for p in cache.iterdir()) == [
        "gone.fly-3.py311.nbi", "loop.fly-419.py311.backup.nbc", "loop.old-7.py311.nbi",
        "loop.step-12.py311.1.nbc", "loop.step-12.py311.nbi", "notes.nbi", "other.pyc"]
    assert discard_unreadable(tmp_path / "pkg") == []  # checked once per process

"""Wind fields (paper eq. 2 and 12) and the safe expression parser."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from windgraph import CallableWind, ExpressionWind, RotationWind, UniformWind, WindgraphError
from windgraph.model.wind import EXPRESSION_FUNCTIONS

#: An expression wind and the same numpy formula: same operations, rounding aside.
EXPR_RTOL = 1e-13


@pytest.fixture
def points() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.uniform(-100.0, 100.0, (4, 5, 2))


def test_uniform_wind_broadcasts_and_returns_a_fresh_array(points):
    w = UniformWind((3.0, -2.0))
    out = w(points)
    assert out.shape == points.shape
    np.testing.assert_array_equal(out[..., 0], 3.0)
    np.testing.assert_array_equal(out[..., 1], -2.0)
    out[0, 0] = 99.0  # writable and not shared with the next call
    np.testing.assert_array_equal(w(points)[0, 0], [3.0, -2.0])


def test_rotation_wind_is_eq_12(points):
    w = RotationWind(0.08)
    np.testing.assert_allclose(w(np.array([10.0, 20.0])), [1.6, -0.8], rtol=1e-15)
    np.testing.assert_allclose(w(np.array([[0.0, 0.0], [-100.0, 0.0]])), [[0, 0], [0, 8.0]],
                               rtol=1e-15)
    out = w(points)
    assert out.shape == points.shape
    # a rigid rotation: w is perpendicular to x, |w| = omega |x|, clockwise for omega > 0
    np.testing.assert_allclose(np.einsum("...k,...k->...", out, points), 0.0, atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1),
                               0.08 * np.linalg.norm(points, axis=-1), rtol=1e-14)
    cross = points[..., 0] * out[..., 1] - points[..., 1] * out[..., 0]
    assert np.all(cross <= 0.0)


def test_expression_wind_matches_numpy_formula(points):
    w = ExpressionWind("2*sin(x2/20)", "1.5*cos(x1/15)")
    out = w(points)
    assert out.shape == points.shape
    np.testing.assert_allclose(out[..., 0], 2 * np.sin(points[..., 1] / 20), rtol=EXPR_RTOL)
    np.testing.assert_allclose(out[..., 1], 1.5 * np.cos(points[..., 0] / 15), rtol=EXPR_RTOL)


def test_expression_wind_operators_constants_and_functions(points):
    w = ExpressionWind("-(x1 - 3) ** 2 / 7 + pi * x2 % 5", "e ** (x1 / 100) * hypot(x1, x2)")
    x1, x2 = points[..., 0], points[..., 1]
    np.testing.assert_allclose(w(points)[..., 0], -((x1 - 3) ** 2) / 7 + np.pi * x2 % 5,
                               rtol=EXPR_RTOL)
    np.testing.assert_allclose(w(points)[..., 1], np.e ** (x1 / 100) * np.hypot(x1, x2),
                               rtol=EXPR_RTOL)
    # a constant formula broadcasts over the points
    c = ExpressionWind("3", "-0.5")(points)
    np.testing.assert_array_equal(c[..., 0], 3.0)
    np.testing.assert_array_equal(c[..., 1], -0.5)


@pytest.mark.parametrize("name", sorted(EXPRESSION_FUNCTIONS))
def test_every_allowed_function_evaluates_like_numpy(name):
    f = EXPRESSION_FUNCTIONS[name]
    p = np.array([[0.3, 0.2], [0.5, -0.4], [-0.1, 0.9]])
    two_args = name in ("arctan2", "hypot", "minimum", "maximum")
    src = f"{name}(x1, x2)" if two_args else f"{name}(x1)"
    w = ExpressionWind(src, "0")
    with np.errstate(all="ignore"):  # log(-0.1), sqrt(-0.1), arccos(...) are nan
        expected = f(p[:, 0], p[:, 1]) if two_args else f(p[:, 0])
        np.testing.assert_allclose(w(p)[:, 0], expected, rtol=EXPR_RTOL)


@pytest.mark.parametrize(
    "source",
    [
        "__import__('os').system('echo x')",
        "x1.real",
        "().__class__",
        "().__class__.__bases__[0].__subclasses__()",
        "open('/etc/passwd')",
        "eval('1')",
        "lambda: 1",
        "x3",
        "sin",  # a function that is not called
        "sin(x1, out=x2)",  # keyword arguments
        "np.sin(x1)",
        "[x1][0]",
        "'abc'",
        "True",
        "1j",
        "x1 if x2 else 0",
        "x1 < x2",
        "x1 // 2",
        "(x1 := 3)",
        "f'{x1}'",
    ],
)
def test_expression_rejects_anything_but_formulas(source):
    with pytest.raises(WindgraphError, match=r"wind\.w1"):
        ExpressionWind(source, "0")
    with pytest.raises(WindgraphError, match=r"wind\.w2"):
        ExpressionWind("0", source)


def test_expression_never_runs_python(tmp_path):
    marker = tmp_path / "ran"
    with pytest.raises(WindgraphError):
        ExpressionWind(f"__import__('os').system('touch {marker}')", "0")
    with pytest.raises(WindgraphError):
        ExpressionWind("sin(x1)", f"__import__('pathlib').Path('{marker}').touch()")
    assert not marker.exists()


@pytest.mark.parametrize("source", ["sin(x1", "x1 +", "", "x1 x2", "2 ** * 3"])
def test_expression_that_does_not_parse(source):
    with pytest.raises(WindgraphError, match=r"wind\.w1"):
        ExpressionWind(source, "0")


def test_expression_that_cannot_evaluate_fails_at_construction():
    with pytest.raises(WindgraphError, match=r"wind\.w2"):
        ExpressionWind("x1", "arctan2(x1)")  # one argument missing
    with pytest.raises(WindgraphError, match=r"wind\.w1"):
        ExpressionWind(3.0, "x1")  # type: ignore[arg-type]


def test_expression_with_huge_integer_power_fails_fast():
    # Integer constants are Python ints: ``9**9**9`` must not run a 370-million-digit
    # big-integer power (a hang) but fail or overflow to inf quickly like numpy floats.
    code = "from windgraph import ExpressionWind\ntry:\n    ExpressionWind('9**9**9', '0')\n" \
           "except ValueError:\n    pass\n"
    try:
        subprocess.run([sys.executable, "-c", code], timeout=6, check=True)
    except subprocess.TimeoutExpired:
        pytest.fail("ExpressionWind('9**9**9', '0') did not return within 6 s")


@pytest.mark.parametrize("w1, w2", [
    ("minimum(9**9**9, x1)", "x2 + 9.0**400"),  # overflow: inf, not OverflowError
    ("x1 + 1/0 * 0", "x2 % 0 + 5 % 0"),  # division by zero: nan or inf
    ("x1 + (-8)**0.5", "(-2.0)**0.5 * x2"),  # negative base, fractional power: nan
    ("-(x1 - 3) ** 2 / 7 + pi * x2 % 5", "e ** (x1 / 100) * hypot(x1, x2)"),
])
def test_formulas_on_other_number_types_give_what_numpy_gives(w1, w2):
    # evaluate_with (the refinement's CasADi path) computes the constant parts as the
    # numpy path does: same inf and nan, no exception
    wind = ExpressionWind(w1, w2)
    points = np.array([[2.0, 3.0], [-7.5, 0.25]])
    expected = wind(points)
    for x1, x2, row in zip(points[:, 0], points[:, 1], expected, strict=True):
        got = np.array(wind.evaluate_with(EXPRESSION_FUNCTIONS, float(x1), float(x2)),
                       dtype=float)
        np.testing.assert_array_equal(got, row)


def test_callable_wind_checks_shape(points):
    w = CallableWind(lambda p: 2 * p, name="double")
    np.testing.assert_array_equal(w(points), 2 * points)
    bad = CallableWind(lambda p: p[..., 0], name="scalar")
    with pytest.raises(WindgraphError, match="scalar"):
        bad(points)


def test_a_callable_wind_defined_on_its_domain_only():
    # scipy's RegularGridInterpolator raises outside its grid by default; windgraph asks
    # for the wind a little beyond the domain's edges (gradients, flights)
    from scipy.interpolate import RegularGridInterpolator

    g = np.linspace(0.0, 10.0, 11)
    interp = RegularGridInterpolator((g, g), np.add.outer(g, 2 * g))  # w1 = x1 + 2 x2

    def f(p):
        return np.stack([interp(p.reshape(-1, 2)), np.zeros(p.size // 2)], -1).reshape(p.shape)

    beyond = np.array([[-1.0, 5.0], [11.0, 5.0], [3.0, 4.0]])
    with pytest.raises(WindgraphError, match=r"wind function 'interp' raised ValueError: .*"
                                             r"x1 in \[-1, 11\].*domain only, give "
                                             r"CallableWind\(\.\.\., domain=bounds\)"):
        CallableWind(f, name="interp")(beyond)
    boxed = CallableWind(f, name="interp", domain=[[0, 10], [0, 10]])
    # outside: the wind of the nearest point of the domain, as GridWind does
    np.testing.assert_allclose(boxed(beyond)[:, 0], [10.0, 20.0, 11.0])
    assert boxed.domain == ((0.0, 10.0), (0.0, 10.0))
    assert boxed.to_dict() == {"kind": "callable", "name": "interp",
                               "domain": [[0.0, 10.0], [0.0, 10.0]]}
    for bad in ([[0, 10]], [[0, 10], [5, 1]], [[0, 10], [1, 1]], [[0, np.inf], [0, 1]],
                "box", [["0", "1"], ["0", "2"]], [[False, True], [0, 1]],
                np.array([[0, 1], [0, 2]]) * 1j, np.zeros((5, 5)), [[0, 1], [0]]):
        with pytest.raises(WindgraphError, match="interp': domain must be") as raised:
            CallableWind(f, name="interp", domain=bad)
        assert "\n" not in str(raised.value)
    with pytest.raises(WindgraphError, match="not callable"):
        CallableWind(3.0)
    with pytest.raises(WindgraphError, match="name must be a string"):
        CallableWind(f, name=None)
    # errors stay one line, and the hint is for a function without a domain
    def fails(p):
        raise RuntimeError("line one\nline two")

    with pytest.raises(WindgraphError, match="raised RuntimeError: line one line two "
                                             r"\(asked at x1 in \[3, 3\]") as raised:
        CallableWind(fails, name="f", domain=[[0, 10], [0, 10]])(beyond[2:])
    assert "domain=bounds" not in str(raised.value)
    with pytest.raises(WindgraphError, match="2 points, none finite"):
        CallableWind(fails, name="f")(np.full((2, 2), np.nan))
    for shape in ((3,), (4, 3), ()):
        with pytest.raises(WindgraphError, match=r"points must have shape \(\.\.\., 2\)"):
            boxed(np.zeros(shape))


def test_to_dict():
    assert UniformWind((1.0, 2.0)).to_dict() == {"kind": "uniform", "velocity": [1.0, 2.0]}
    assert RotationWind(0.08).to_dict() == {"kind": "rotation", "omega": 0.08}
    assert ExpressionWind("x1", "x2").to_dict() == {"kind": "expression", "w1": "x1",
                                                    "w2": "x2"}

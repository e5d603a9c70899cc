"""Steady wind fields ``w = f(x)`` (paper eq. 2).

A wind field is any object with ``__call__(points) -> velocities`` mapping an array of
shape (..., 2) of positions to an array of the same shape of wind velocities (length
units per time unit). Three are built in, matching the scenario file's ``[wind]`` kinds:

* :class:`UniformWind`: ``w = (c1, c2)`` everywhere;
* :class:`RotationWind`: ``w = omega * (x2, -x1)``, the rigid rotation of the paper's
  Section 4 (eq. 12, ``omega = 0.08``), clockwise for ``omega > 0``;
* :class:`ExpressionWind`: two formulas in ``x1`` and ``x2``, parsed safely.

Any Python callable of the same signature can be wrapped in :class:`CallableWind`.

Besides evaluating itself, a wind answers what the fast paths ask of it (the
:class:`WindField` protocol), so that no caller switches on its type:

* ``separable_by_axis``: ``w1`` depends on ``x2`` only and ``w2`` on ``x1`` only (the
  graph builder then evaluates it on two lines of midpoints instead of a rectangle);
* ``kernel_params()``: its compiled form (:mod:`windgraph._compiled.pack`), or ``None``;
* ``rigid_motion()``: ``w = omega (x2, -x1) + drift`` exactly, or ``None`` (the optimiser
  flies such a wind in closed form).

A new wind kind is one class answering these plus its scenario parser
(:mod:`windgraph.io.scenario`); a compiled one also adds its branch to
``windgraph._compiled.kernels.wind_at``.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._compiled.pack import KernelParams, WindCode
from ..errors import WindgraphError


@dataclass(frozen=True)
class RigidMotion:
    """A wind ``w(x) = omega * (x2, -x1) + drift``: a rigid rotation plus a uniform drift.

    ``omega`` in radians per time unit (positive clockwise); ``drift`` shape (2,), length
    units per time unit.
    """

    omega: float
    drift: NDArray[np.float64]


class WindField(Protocol):
    """Protocol of a steady wind field."""

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Wind velocity at ``points`` (shape (..., 2)), same shape as ``points``."""
        ...

    def to_dict(self) -> dict:
        """A JSON-ready description: the scenario-file ``[wind]`` table for built-in kinds."""
        ...

    @property
    def separable_by_axis(self) -> bool:
        """Whether ``w1`` depends on ``x2`` only and ``w2`` on ``x1`` only."""
        ...

    def kernel_params(self) -> KernelParams | None:
        """The compiled form (a :class:`~windgraph._compiled.pack.WindCode`), or ``None``."""
        ...

    def rigid_motion(self) -> RigidMotion | None:
        """This wind as a :class:`RigidMotion` if it is one exactly, else ``None``."""
        ...


@dataclass(frozen=True)
class UniformWind:
    """The same wind ``velocity`` (shape (2,)) everywhere."""

    velocity: tuple[float, float]

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.broadcast_to(np.asarray(self.velocity, dtype=float), np.shape(points)).copy()

    def to_dict(self) -> dict:
        return {"kind": "uniform", "velocity": list(self.velocity)}

    separable_by_axis = True

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(WindCode.UNIFORM, self.velocity)

    def rigid_motion(self) -> RigidMotion:
        return RigidMotion(0.0, np.asarray(self.velocity, dtype=float))


@dataclass(frozen=True)
class RotationWind:
    """Rigid rotation ``w = omega * (x2, -x1)`` (paper eq. 12 with ``omega = 0.08``).

    ``omega`` is the angular rate in radians per time unit; positive is clockwise.
    """

    omega: float

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=float)
        out = np.empty_like(p)
        np.multiply(p[..., 1], self.omega, out=out[..., 0])
        np.multiply(p[..., 0], -self.omega, out=out[..., 1])
        return out

    def to_dict(self) -> dict:
        return {"kind": "rotation", "omega": self.omega}

    separable_by_axis = True

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(WindCode.ROTATION, (self.omega, -self.omega))

    def rigid_motion(self) -> RigidMotion:
        return RigidMotion(self.omega, np.zeros(2))


#: Functions an expression wind may call, by the name it uses.
EXPRESSION_FUNCTIONS: dict[str, Callable[..., Any]] = {
    name: getattr(np, name)
    for name in (
        "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh",
        "tanh", "exp", "log", "log10", "sqrt", "abs", "hypot", "minimum", "maximum",
        "sign", "floor", "ceil",
    )
}  # fmt: skip
#: Constants an expression wind may use.
EXPRESSION_CONSTANTS: dict[str, float] = {"pi": float(np.pi), "e": float(np.e)}
#: Variables of an expression wind.
EXPRESSION_VARIABLES = ("x1", "x2")

_ALLOWED_BINOPS = (ast.Add, ast.Sub, ast.Mult, ast.Div, ast.Pow, ast.Mod)
_ALLOWED_UNARY = (ast.UAdd, ast.USub)


def parse_expression(source: str, *, name: str = "expression") -> ast.Expression:
    """Parse a wind formula and check that it uses only the allowed syntax.

    Allowed: numbers, ``x1``, ``x2``, ``pi``, ``e``, ``+ - * / ** %``, parentheses and
    calls of the functions in :data:`EXPRESSION_FUNCTIONS` with positional arguments.
    Anything else (attribute access, subscripts, keywords, lambdas, strings, other names)
    is rejected, so no arbitrary Python can run.

    Raises
    ------
    WindgraphError
        Naming ``name`` and what is not allowed.
    """
    if not isinstance(source, str):
        raise WindgraphError(f"{name}: expected a formula string, got {type(source).__name__}")
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise WindgraphError(f"{name}: cannot parse {source!r}: {exc.msg}") from None

    def check(node: ast.AST) -> None:
        if isinstance(node, ast.Expression):
            check(node.body)
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise WindgraphError(f"{name}: only numeric constants are allowed, got "
                                     f"{node.value!r}")
        elif isinstance(node, ast.Name):
            allowed = (*EXPRESSION_VARIABLES, *EXPRESSION_CONSTANTS)
            if node.id not in allowed:
                hint = " (it is a function: call it)" if node.id in EXPRESSION_FUNCTIONS else ""
                raise WindgraphError(
                    f"{name}: name {node.id!r} is not allowed{hint}; use x1, x2, pi, e and "
                    f"the functions {', '.join(sorted(EXPRESSION_FUNCTIONS))}"
                )
        elif isinstance(node, ast.BinOp):
            if not isinstance(node.op, _ALLOWED_BINOPS):
                raise WindgraphError(f"{name}: operator {type(node.op).__name__} is not allowed")
            check(node.left)
            check(node.right)
        elif isinstance(node, ast.UnaryOp):
            if not isinstance(node.op, _ALLOWED_UNARY):
                raise WindgraphError(f"{name}: operator {type(node.op).__name__} is not allowed")
            check(node.operand)
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in EXPRESSION_FUNCTIONS:
                what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
                raise WindgraphError(
                    f"{name}: call of {what!r} is not allowed; allowed functions: "
                    f"{', '.join(sorted(EXPRESSION_FUNCTIONS))}"
                )
            if node.keywords:
                raise WindgraphError(f"{name}: keyword arguments are not allowed")
            for arg in node.args:
                check(arg)
        else:
            raise WindgraphError(
                f"{name}: {type(node).__name__} is not allowed in a wind formula "
                f"(only numbers, x1, x2, pi, e, + - * / ** %, and function calls)"
            )

    check(tree)
    # Integer constants become floats, so that a power such as 9**9**9 overflows at once
    # instead of computing a huge Python integer.
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, int):
            node.value = float(node.value)
    return tree


@dataclass(frozen=True)
class ExpressionWind:
    """Wind given by two formulas in ``x1`` and ``x2``, evaluated vectorised with numpy.

    Example: ``ExpressionWind("2*sin(x2/20)", "1.5*cos(x1/15)")``. See
    :func:`parse_expression` for what a formula may contain.
    """

    w1: str
    w2: str
    _code: tuple[Any, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        codes = tuple(
            compile(parse_expression(src, name=f"wind.{key}"), f"<wind.{key}>", "eval")
            for key, src in (("w1", self.w1), ("w2", self.w2))
        )
        object.__setattr__(self, "_code", codes)
        # Evaluate once on a probe so that a formula that fails numerically fails early.
        probe = np.array([[0.5, 0.25], [1.0, -1.0]])
        with np.errstate(all="ignore"):
            self(probe)

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=float)
        env: dict[str, Any] = {"__builtins__": {}}
        env.update(EXPRESSION_FUNCTIONS)
        env.update(EXPRESSION_CONSTANTS)
        env["x1"], env["x2"] = p[..., 0], p[..., 1]
        out = np.empty_like(p)
        for k, code in enumerate(self._code):
            try:
                value = eval(code, env)
            except Exception as exc:  # a formula such as x1 % 0 or arctan2(x1)
                raise WindgraphError(f"wind.w{k + 1}: cannot evaluate: {exc}") from None
            out[..., k] = value
        return out

    def to_dict(self) -> dict:
        return {"kind": "expression", "w1": self.w1, "w2": self.w2}

    separable_by_axis = False

    def kernel_params(self) -> None:
        return None  # evaluated by numpy only

    def rigid_motion(self) -> None:
        return None


@dataclass(frozen=True)
class CallableWind:
    """Wrap a user function ``f(points (..., 2)) -> (..., 2)`` as a wind field."""

    function: Callable[[NDArray[np.float64]], ArrayLike]
    name: str = "callable"

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=float)
        out = np.asarray(self.function(p), dtype=float)
        if out.shape != p.shape:
            raise WindgraphError(
                f"wind function {self.name!r} returned shape {out.shape}, expected {p.shape}"
            )
        return out

    def to_dict(self) -> dict:
        return {"kind": "callable", "name": self.name}

    separable_by_axis = False

    def kernel_params(self) -> None:
        return None  # evaluated by numpy only

    def rigid_motion(self) -> None:
        return None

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
  flies such a wind in closed form; the refinement takes its Jacobian and its CasADi
  form from it).

A wind given by a formula may also offer ``evaluate_with(functions, x1, x2)``, the
formula evaluated on other number types (:class:`ExpressionWind`): the refinement's IPOPT
backend then differentiates it exactly; another wind enters IPOPT expanded about each
chain (:mod:`windgraph.refine.collocation`), or SLSQP, with finite differences. A wind
defined on a box only (beyond it, the wind of the box's nearest point) says so by its
``defined_box()`` (:func:`defined_on`): :class:`CallableWind` with a ``domain``, the grid
of a :class:`~windgraph.model.gridded.GridWind`; the differences then stay within it.

A new wind kind is one class answering these plus its scenario parser
(:mod:`windgraph.io.scenario`); a compiled one also adds its branch to
``windgraph._compiled.kernels.wind_at``.
"""

from __future__ import annotations

import ast
import operator
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._compiled.pack import KernelParams, WindCode
from ..errors import WindgraphError
from ..validation import as_floats, brief, freeze_floats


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

    def on_lattice(self, lower: NDArray[np.float64], step: NDArray[np.float64],
                   shape: tuple[int, int]) -> NDArray[np.float64] | None:
        """The wind at ``lower + (m1, m2) * step`` for every ``(m1, m2)`` below ``shape``,
        shape ``(*shape, 2)``, when the wind is costly per point and can tabulate itself
        (a gridded wind); ``None`` otherwise. The graph builder evaluates a
        non-separable wind at its edges' midpoints through this table: they all lie on
        the half-spacing lattice of the mesh."""
        ...


def rigid_motion_of(wind: object) -> RigidMotion | None:
    """``wind.rigid_motion()``, or ``None`` for a wind that does not answer it."""
    ask = getattr(wind, "rigid_motion", None)
    return ask() if callable(ask) else None


def formula_of(wind: object) -> Callable[..., Any] | None:
    """The wind's ``evaluate_with(functions, x1, x2)`` when its class defines one (the
    formula evaluated on other number types), else ``None``. Only the class is asked: an
    attribute forwarded by a wrapper's ``__getattr__`` would evaluate the wrapped wind's
    formula, not the wrapper's."""
    method = getattr(type(wind), "evaluate_with", None)
    return None if method is None else method.__get__(wind, type(wind))


def _finite_floats(value: Any, name: str, shape: tuple[int, ...]) -> NDArray[np.float64]:
    """A wind parameter as finite floats of ``shape``, or a WindgraphError naming it."""
    v = as_floats(value, name, f"finite numbers of shape {shape}")
    if v.shape != shape or not np.all(np.isfinite(v)):
        raise WindgraphError(f"{name} must be finite numbers of shape {shape}, got {value!r}")
    return v


@dataclass(frozen=True)
class UniformWind:
    """The same wind ``velocity`` (shape (2,)) everywhere."""

    velocity: tuple[float, float]

    def __post_init__(self) -> None:
        freeze_floats(self, "velocity", _finite_floats(self.velocity, "velocity", (2,)))

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.broadcast_to(np.asarray(self.velocity, dtype=float), np.shape(points)).copy()

    def to_dict(self) -> dict:
        return {"kind": "uniform", "velocity": list(self.velocity)}

    separable_by_axis = True

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(WindCode.UNIFORM, self.velocity)

    def rigid_motion(self) -> RigidMotion:
        return RigidMotion(0.0, np.asarray(self.velocity, dtype=float))

    def on_lattice(self, lower, step, shape) -> None:
        return None  # separable: evaluated on lines


@dataclass(frozen=True)
class RotationWind:
    """Rigid rotation ``w = omega * (x2, -x1)`` (paper eq. 12 with ``omega = 0.08``).

    ``omega`` is the angular rate in radians per time unit; positive is clockwise.
    """

    omega: float

    def __post_init__(self) -> None:
        freeze_floats(self, "omega", _finite_floats(self.omega, "omega", ()))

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

    def on_lattice(self, lower, step, shape) -> None:
        return None  # separable: evaluated on lines


#: Functions an expression wind may call, by the name it uses.
EXPRESSION_FUNCTIONS: dict[str, Callable[..., Any]] = {
    name: getattr(np, name)
    for name in (
        "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh",
        "tanh", "exp", "log", "log10", "sqrt", "abs", "hypot", "minimum", "maximum",
        "sign", "floor", "ceil",
    )
}  # fmt: skip
#: Number of arguments of each function (exactly that many, all positional: a numpy
#: ufunc takes a further positional argument as its ``out`` array, which a formula must
#: never reach).
EXPRESSION_ARITY: dict[str, int] = {
    name: 2 if name in ("arctan2", "hypot", "minimum", "maximum") else 1
    for name in EXPRESSION_FUNCTIONS
}
#: Constants an expression wind may use.
EXPRESSION_CONSTANTS: dict[str, float] = {"pi": float(np.pi), "e": float(np.e)}
#: Variables of an expression wind.
EXPRESSION_VARIABLES = ("x1", "x2")
#: Longest formula accepted (characters) and most syntax-tree nodes: a formula is a
#: small thing; these bound the parser's time and memory on hostile input.
MAX_FORMULA_LENGTH = 10_000
MAX_FORMULA_NODES = 5_000

#: Operators of a formula, by the name its compiled program uses.
_BINOPS: dict[type, str] = {ast.Add: "add", ast.Sub: "sub", ast.Mult: "mul", ast.Div: "div",
                            ast.Pow: "pow", ast.Mod: "mod"}
_UNARY: dict[type, str] = {ast.UAdd: "pos", ast.USub: "neg"}
#: The numpy implementation of every operation (ufuncs, called with their inputs only).
_NUMPY_OPS: dict[str, Callable[..., Any]] = {
    "add": np.add, "sub": np.subtract, "mul": np.multiply, "div": np.true_divide,
    "pow": np.power, "mod": np.mod, "pos": np.positive, "neg": np.negative,
    **EXPRESSION_FUNCTIONS,
}


def _ieee(python_op: Callable[..., Any], numpy_op: Callable[..., Any]) -> Callable[..., Any]:
    """``python_op``, except on plain numbers, which get IEEE float64 arithmetic as numpy
    gives it (``9.0 ** 1e9`` is ``inf`` and ``1 / 0`` is ``inf``, not an exception;
    ``(-8) ** 0.5`` is ``nan``, not complex), as a Python float."""
    def op(*args: Any) -> Any:
        if all(isinstance(a, int | float) for a in args):
            with np.errstate(all="ignore"):
                return float(numpy_op(*(np.float64(a) for a in args)))
        return python_op(*args)

    return op


#: Python's operators, for :meth:`ExpressionWind.evaluate_with` on other number types
#: (the constant parts of a formula computed as :data:`_NUMPY_OPS` would).
_PYTHON_OPS: dict[str, Callable[..., Any]] = {
    name: _ieee(python_op, _NUMPY_OPS[name]) for name, python_op in (
        ("add", operator.add), ("sub", operator.sub), ("mul", operator.mul),
        ("div", operator.truediv), ("pow", operator.pow), ("mod", operator.mod),
        ("pos", operator.pos), ("neg", operator.neg))
}


# One instruction of a compiled formula: (kind, payload). Kinds: "const" (a float),
# "var" (0 or 1: x1 or x2), "call" (operation name, number of operands).
_Instruction = tuple[str, Any]


def parse_expression(source: str, *, name: str = "expression") -> ast.Expression:
    """Parse a wind formula and check that it uses only the allowed syntax.

    Allowed: numbers, ``x1``, ``x2``, ``pi``, ``e``, ``+ - * / ** %``, parentheses and
    calls of the functions in :data:`EXPRESSION_FUNCTIONS` with exactly their number of
    positional arguments (:data:`EXPRESSION_ARITY`). Anything else (attribute access,
    subscripts, keywords, lambdas, strings, other names) is rejected, so no arbitrary
    Python can run. The checks walk the tree iteratively: a formula nested deeper than
    Python's recursion limit is checked like any other, and one longer than
    :data:`MAX_FORMULA_LENGTH` characters or :data:`MAX_FORMULA_NODES` nodes is refused.

    Raises
    ------
    WindgraphError
        Naming ``name`` and what is not allowed.
    """
    _compile(source, name)  # the checks
    return ast.parse(source.strip(), mode="eval")


def _compile(source: str, name: str) -> tuple[_Instruction, ...]:
    """Check a formula and translate it to a postfix program (see :func:`_evaluate`)."""
    if not isinstance(source, str):
        raise WindgraphError(f"{name}: expected a formula string, got {type(source).__name__}")
    if len(source) > MAX_FORMULA_LENGTH:
        raise WindgraphError(f"{name}: formula of {len(source)} characters is too long "
                             f"(at most {MAX_FORMULA_LENGTH})")
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise WindgraphError(f"{name}: cannot parse {source[:80]!r}: {exc.msg}") from None
    except (RecursionError, MemoryError, ValueError) as exc:  # too nested; a NUL byte
        raise WindgraphError(f"{name}: cannot parse the formula: "
                             f"{type(exc).__name__}: {exc}") from None
    functions = ", ".join(sorted(EXPRESSION_FUNCTIONS))
    program: list[_Instruction] = []
    # Iterative post-order walk: (node, expanded?) pairs on an explicit stack.
    stack: list[tuple[ast.AST, bool]] = [(tree.body, False)]
    n_nodes = 0
    while stack:
        node, expanded = stack.pop()
        if expanded:
            if isinstance(node, ast.BinOp):
                program.append(("call", (_BINOPS[type(node.op)], 2)))
            elif isinstance(node, ast.UnaryOp):
                program.append(("call", (_UNARY[type(node.op)], 1)))
            else:
                assert isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                program.append(("call", (node.func.id, len(node.args))))
            continue
        n_nodes += 1
        if n_nodes > MAX_FORMULA_NODES:
            raise WindgraphError(f"{name}: formula has more than {MAX_FORMULA_NODES} terms")
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                raise WindgraphError(f"{name}: only numeric constants are allowed, got "
                                     f"{node.value!r}"[:200])
            # Integer constants become floats, so that a power such as 9**9**9 overflows
            # at once instead of computing a huge Python integer.
            try:
                value = float(node.value)
            except OverflowError:  # an integer literal beyond the float range
                value = float("inf")
            program.append(("const", value))
        elif isinstance(node, ast.Name):
            if node.id in EXPRESSION_VARIABLES:
                program.append(("var", EXPRESSION_VARIABLES.index(node.id)))
            elif node.id in EXPRESSION_CONSTANTS:
                program.append(("const", EXPRESSION_CONSTANTS[node.id]))
            else:
                hint = " (it is a function: call it)" if node.id in EXPRESSION_FUNCTIONS else ""
                raise WindgraphError(
                    f"{name}: name {node.id[:40]!r} is not allowed{hint}; use x1, x2, pi, e "
                    f"and the functions {functions}"
                )
        elif isinstance(node, ast.BinOp):
            if type(node.op) not in _BINOPS:
                raise WindgraphError(f"{name}: operator {type(node.op).__name__} is not allowed")
            stack.append((node, True))
            stack.append((node.right, False))  # popped after the left operand
            stack.append((node.left, False))
        elif isinstance(node, ast.UnaryOp):
            if type(node.op) not in _UNARY:
                raise WindgraphError(f"{name}: operator {type(node.op).__name__} is not allowed")
            stack.append((node, True))
            stack.append((node.operand, False))
        elif isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in EXPRESSION_FUNCTIONS:
                what = node.func.id if isinstance(node.func, ast.Name) else (
                    f"a {type(node.func).__name__} expression")
                raise WindgraphError(
                    f"{name}: call of {what[:40]!r} is not allowed; allowed functions: "
                    f"{functions}"
                )
            if node.keywords:
                raise WindgraphError(f"{name}: keyword arguments are not allowed")
            want = EXPRESSION_ARITY[node.func.id]
            if len(node.args) != want:
                raise WindgraphError(
                    f"{name}: {node.func.id} takes exactly {want} argument"
                    f"{'s' if want > 1 else ''}, got {len(node.args)}")
            stack.append((node, True))
            for arg in reversed(node.args):
                stack.append((arg, False))
        else:
            raise WindgraphError(
                f"{name}: {type(node).__name__} is not allowed in a wind formula "
                f"(only numbers, x1, x2, pi, e, + - * / ** %, and function calls)"
            )
    return tuple(program)


def _run(program: tuple[_Instruction, ...], x1: Any, x2: Any,
         ops: Mapping[str, Callable[..., Any]], constant: Callable[[float], Any]) -> Any:
    """Run a postfix program with the operations ``ops`` (by name) on ``x1``, ``x2``."""
    variables = (x1, x2)
    stack: list[Any] = []
    for kind, payload in program:
        if kind == "const":
            stack.append(constant(payload))
        elif kind == "var":
            stack.append(variables[payload])
        else:
            name, n_args = payload
            args = stack[len(stack) - n_args:]
            del stack[len(stack) - n_args:]
            stack.append(ops[name](*args))
    return stack.pop()


def _evaluate(program: tuple[_Instruction, ...], x1: NDArray[np.float64],
              x2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Run a postfix program on float64 arrays; a fresh float64 array of x1's shape.

    Every operation is a numpy ufunc called with its inputs only (never an ``out``), on
    float64 operands, so no input is written and no result is complex (a negative base
    to a fractional power is ``nan``, as for numpy floats, not a Python complex).
    """
    value = np.asarray(_run(program, x1, x2, _NUMPY_OPS, np.float64))
    if value.dtype.kind != "f":
        raise WindgraphError(f"the formula gave values of type {value.dtype}, not real "
                             "numbers")
    return np.broadcast_to(value.astype(np.float64, copy=False), x1.shape)


class _NumpyOnlyWind:
    """What a wind evaluated by numpy only answers: no compiled form, no closed form, not
    separable by axis, no lattice of its own (evaluated at each midpoint)."""

    separable_by_axis = False

    def kernel_params(self) -> None:
        return None

    def rigid_motion(self) -> None:
        return None

    def on_lattice(self, lower, step, shape) -> None:
        return None


@dataclass(frozen=True)
class ExpressionWind(_NumpyOnlyWind):
    """Wind given by two formulas in ``x1`` and ``x2``, evaluated vectorised with numpy.

    Example: ``ExpressionWind("2*sin(x2/20)", "1.5*cos(x1/15)")``. See
    :func:`parse_expression` for what a formula may contain. The formulas are never
    handed to Python's ``eval``: they are checked and translated to a small postfix
    program of numpy ufunc calls (:func:`_evaluate`). A formula may give ``nan`` or
    ``inf`` somewhere (``log(x1)`` for ``x1 < 0``); a problem checks its wind finite over
    its domain before use (:func:`check_wind_finite`).
    """

    w1: str
    w2: str
    _code: tuple[Any, Any] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        codes = tuple(_compile(src, f"wind.{key}") for key, src in (("w1", self.w1),
                                                                    ("w2", self.w2)))
        object.__setattr__(self, "_code", codes)
        # Evaluate once on a probe so that a formula that fails numerically fails early.
        probe = np.array([[0.5, 0.25], [1.0, -1.0]])
        self(probe)

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (2,):
            raise WindgraphError(f"wind points must have shape (..., 2), got {p.shape}")
        x1 = np.array(p[..., 0])  # fresh copies: the caller's array is never exposed
        x2 = np.array(p[..., 1])
        out = np.empty(p.shape, dtype=float)
        for k, program in enumerate(self._code):
            try:
                with np.errstate(all="ignore"):
                    out[..., k] = _evaluate(program, x1, x2)
            except WindgraphError as exc:
                raise WindgraphError(f"wind.w{k + 1}: {exc}") from None
            except (ArithmeticError, TypeError, ValueError) as exc:  # pragma: no cover
                raise WindgraphError(f"wind.w{k + 1}: cannot evaluate: {exc}") from None
        return out

    def evaluate_with(self, functions: Mapping[str, Callable[..., Any]], x1: Any,
                      x2: Any) -> tuple[Any, Any]:
        """Both formulas on other number types (for example CasADi symbols).

        ``functions`` maps every name of :data:`EXPRESSION_FUNCTIONS` to its
        implementation for those types; the operators are Python's. Constants are
        plain floats, and an operation on constants alone is computed as numpy computes
        it (IEEE: an overflow is ``inf``, not an ``OverflowError``). Returns ``(w1, w2)``.
        """
        ops = {**_PYTHON_OPS, **functions}
        w1, w2 = (_run(program, x1, x2, ops, float) for program in self._code)
        return w1, w2

    def to_dict(self) -> dict:
        return {"kind": "expression", "w1": self.w1, "w2": self.w2}


@dataclass(frozen=True)
class CallableWind(_NumpyOnlyWind):
    """Wrap a user function ``f(points (..., 2)) -> (..., 2)`` as a wind field.

    windgraph asks for the wind a little beyond the domain's edges too: the finite
    differences of its gradient (a step of ``1e-6`` of the domain's extent) and the
    flights (a UAV may overshoot an edge). A function defined on the domain only (an
    interpolator of gridded data that raises outside it, as scipy's
    ``RegularGridInterpolator`` does by default) takes ``domain``: a point outside it
    then gets the wind of the nearest point of the domain, as :class:`GridWind` does
    outside its grid. An exception the function raises becomes a
    :class:`~windgraph.errors.WindgraphError` naming the function and the points asked.

    Attributes
    ----------
    function : callable
        ``f(points)`` with ``points`` an ndarray (..., 2) (length units), returning the
        wind (..., 2) (length per time unit).
    name : str
        Named in errors and records.
    domain : ((x1_lo, x1_hi), (x2_lo, x2_hi)), optional
        Where ``function`` is defined (length units); ``None``: everywhere.
    """

    function: Callable[[NDArray[np.float64]], ArrayLike]
    name: str = "callable"
    domain: tuple[tuple[float, float], tuple[float, float]] | None = None

    def __post_init__(self) -> None:
        if not callable(self.function):
            raise WindgraphError(f"wind function {self.name!r}: {brief(self.function)} is "
                                 "not callable")
        if not isinstance(self.name, str):
            raise WindgraphError(f"wind function name must be a string, got "
                                 f"{brief(self.name)}")
        if self.domain is not None:
            box = _domain_box(self.domain, f"wind function {self.name!r}")
            object.__setattr__(self, "domain", tuple(map(tuple, box.tolist())))

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.asarray(points, dtype=float)
        if p.ndim == 0 or p.shape[-1] != 2:
            raise WindgraphError(f"wind function {self.name!r}: points must have shape "
                                 f"(..., 2), got {p.shape}")
        box = self.defined_box()  # validated when built
        if box is not None:
            p = np.clip(p, box[:, 0], box[:, 1])
        try:
            out = np.asarray(self.function(p), dtype=float)
        except Exception as exc:  # the user's code: say whose and where, keep the cause
            raise WindgraphError(self._raised(exc, p)) from exc
        if out.shape != p.shape:
            raise WindgraphError(
                f"wind function {self.name!r} returned shape {out.shape}, expected {p.shape}"
            )
        return out

    def defined_box(self) -> NDArray[np.float64] | None:
        """``domain`` as a box (2, 2), or ``None`` (defined everywhere): see
        :func:`defined_on`."""
        return None if self.domain is None else np.asarray(self.domain, dtype=float)

    def _raised(self, exc: Exception, p: NDArray[np.float64]) -> str:
        """One line on an exception the function raised at the points ``p`` (..., 2)."""
        try:
            text = " ".join(str(exc).split())
        except Exception:  # an exception whose message cannot be rendered
            text = "(no message)"
        text = text if len(text) <= 200 else text[:197] + "..."
        hint = ("" if self.domain is not None else
                "; if it is defined on the domain only, give CallableWind(..., "
                "domain=bounds): windgraph asks for the wind a little beyond the domain's "
                "edges too (gradients, flights)")
        return (f"wind function {self.name!r} raised {type(exc).__name__}: {text} (asked at "
                f"{_points_box(p)}){hint}")

    def to_dict(self) -> dict:
        record: dict[str, Any] = {"kind": "callable", "name": self.name}
        if self.domain is not None:
            record["domain"] = [list(axis) for axis in self.domain]
        return record


def defined_on(wind: object) -> NDArray[np.float64] | None:
    """The box ``[[x1_lo, x1_hi], [x2_lo, x2_hi]]`` (2, 2) a wind is defined on, where its
    class says so by ``defined_box()`` (``CallableWind(domain=...)``, a ``GridWind``'s
    grid: beyond the box, the wind of its nearest point), else ``None`` (defined
    everywhere). Only the class is asked, as in :func:`formula_of`; a box that is not
    finite numbers of shape (2, 2) with lo < hi is a :class:`WindgraphError`."""
    ask = getattr(type(wind), "defined_box", None)
    if ask is None:
        return None
    box = ask(wind)
    return None if box is None else _domain_box(box, f"{type(wind).__name__}.defined_box()")


def _domain_box(domain: object, owner: str) -> NDArray[np.float64]:
    """A wind's box (a CallableWind's ``domain``) as floats (2, 2), or a WindgraphError
    that names ``owner``."""
    try:
        raw = np.asarray(domain)
    except (TypeError, ValueError):  # ragged
        raw = np.zeros(0)
    numbers = raw.dtype.kind in "iuf" and raw.shape == (2, 2) and not any(
        isinstance(v, bool | np.bool_) for v in np.asarray(domain, dtype=object).ravel())
    box = raw.astype(float) if numbers else None
    if box is None or not np.all(np.isfinite(box)) or np.any(box[:, 0] >= box[:, 1]):
        raise WindgraphError(f"{owner}: domain must be [[x1_lo, x1_hi], "
                             f"[x2_lo, x2_hi]], finite numbers with lo < hi; got "
                             f"{brief(domain)}")
    return box


def _points_box(p: NDArray[np.float64]) -> str:
    """``x1 in [a, b], x2 in [c, d]`` of the finite points of ``p`` (..., 2)."""
    flat = p.reshape(-1, 2)
    finite = flat[np.all(np.isfinite(flat), axis=1)]
    if len(finite) == 0:
        return f"{len(flat)} points, none finite" if len(flat) else "no points"
    lo, hi = finite.min(axis=0), finite.max(axis=0)
    return f"x1 in [{lo[0]:.6g}, {hi[0]:.6g}], x2 in [{lo[1]:.6g}, {hi[1]:.6g}]"


#: Lattice points whose wind is evaluated per block by :func:`check_wind_finite`.
_CHECK_BLOCK = 1 << 18


def check_wind_finite(wind: WindField, grid: Any) -> None:
    """Raise unless ``wind`` is finite (and at most ``MAX_MAGNITUDE``) over ``grid``'s domain.

    Evaluated on the lattice of half grid spacings, ``x_min + (j / 2) s`` for
    ``j = 0 .. 2 (N - 1)`` on each axis: every node, and every midpoint of two nodes,
    which is where the graph's edges (eq. 10) read the wind. The lattice is walked in
    blocks of rows, so the check holds O(block) memory whatever the grid.

    Raises
    ------
    WindgraphError
        Naming a point where the wind is not finite (or too large) and the value there.
    """
    from ..resources import MAX_MAGNITUDE

    motion = rigid_motion_of(wind)
    if motion is not None:
        # affine in x: each component's extremes over the box are at its corners, so the
        # four corners decide (no lattice walk, whatever the grid's size)
        b = np.asarray(grid.bounds, dtype=float)
        corners = np.array([[b[0, i], b[1, j]] for i in (0, 1) for j in (0, 1)])
        _check_points(wind, corners.reshape(2, 2, 2), MAX_MAGNITUDE)
        return
    n1, n2 = (2 * k - 1 for k in grid.shape)
    lo = np.asarray(grid.lower, dtype=float)
    half = 0.5 * np.asarray(grid.spacing, dtype=float)
    col = lo[1] + np.arange(n2) * half[1]
    rows_per_block = max(1, _CHECK_BLOCK // n2)
    for a in range(0, n1, rows_per_block):
        row = lo[0] + np.arange(a, min(n1, a + rows_per_block)) * half[0]
        pts = np.empty((len(row), n2, 2))
        pts[..., 0] = row[:, None]
        pts[..., 1] = col[None, :]
        _check_points(wind, pts, MAX_MAGNITUDE)


def _check_points(wind: WindField, pts: NDArray[np.float64], bound: float) -> None:
    """Raise naming the first of ``pts`` (shape (R, C, 2)) where the wind is not finite
    or larger than ``bound``."""
    with np.errstate(all="ignore"):
        w = np.asarray(wind(pts.reshape(-1, 2)), dtype=float).reshape(pts.shape)
        bad = ~(np.abs(w) <= bound).all(axis=-1)  # NaN compares False
    if bad.any():
        i, j = np.argwhere(bad)[0]
        x, v = pts[i, j], w[i, j]
        what = "not finite" if not np.all(np.isfinite(v)) else f"larger than {bound:g}"
        raise WindgraphError(
            f"wind: {what} at ({x[0]:g}, {x[1]:g}) (w = ({v[0]:g}, {v[1]:g})); the wind "
            f"must be finite and at most {bound:g} over the whole domain "
            "(checked at every node and midpoint)")

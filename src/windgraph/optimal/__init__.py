"""True optimal costs and paths: the paper's "analytical solutions" (Section 4, blue boxes).

The graph method estimates the least cost of eq. 4; this module computes the value it
converges to, so the two can be compared, for any start, target and rotation rate:

time_optimal_rotating   least time in the rigid rotation ``w = omega (x2, -x1)``, no barrier
fuel_optimal_rotating   least fuel (free final time) in the same wind, no barrier
straight_line_optimal   least time or fuel in a uniform wind: the straight line (eq. 10)
optimal_path            the constrained optimum of a :class:`~windgraph.model.problem.Problem`:
                        a closed form where its path stays clear, else the methods below
gate_lower_bound        a lower bound of the constrained optimum (paths through a gate)
collocate               numerical transcription of eq. 13 / 14 with barriers and domain
path_violation          how far a sampled path leaves the domain or enters a barrier
rotated_box_support     support function of the rotating-frame reachable set (box)

Method
------
**Rotating frame.** With ``J = [[0, 1], [-1, 0]]`` the wind is ``w = omega J p``, and
``exp(omega J t) = R(-omega t)`` where ``R(a)`` is the counter-clockwise rotation by ``a``
(so the wind turns the plane clockwise for ``omega > 0``). In the co-rotating coordinates
``y = R(omega t) p`` the dynamics ``p' = w + u`` become ``y' = R(omega t) u``: the wind is
gone and the control is rotated. The set reachable at time ``t`` is the convex set
``I + int_0^t R(omega tau) Omega_u dtau`` with support function
``h_t(n) = int_0^t h_U(R(-omega tau) n) dtau``; the target sits at ``y_T(t) = R(omega t) T``.

**Least time** is the first root of the gap
``g(t) = max_{|n|=1} [n . (y_T(t) - I) - h_t(n)]`` (positive while the target is outside
the reachable set). For the box, ``h_U(m) = umax_1 |m_1| + umax_2 |m_2|`` and ``h_t`` is
integrated exactly piece by piece between the angles where a component of
``R(-omega tau) n`` changes sign (:func:`rotated_box_support`); the inner maximum is a
1-D search over the angle of ``n``. For the disk, ``h_t(n) = V t`` and
``g(t) = |R(omega t) T - I| - V t``. ``g`` is Lipschitz with constant
``|omega| |T| + max |u|``, so steps ``g / L`` never pass a root; a secant overshoot then
brackets the first root for Brent's method. The optimal control is the extremal one,
``u(tau) = argmax_{u in Omega_u} u . R(-omega tau) n*`` (bang-bang for the box), which
drives ``y`` to the point of the reachable set with outward normal ``n*``: the target.

**Least fuel** with free final time is ``| |T| - |I| |`` for ``omega != 0``: the wind is
tangential, so ``d|p|/dt = u . p / |p| <= |u|`` bounds the fuel below, and thrusting only
radially while the wind carries the UAV round to the target's bearing attains it (the
bound is discontinuous at ``omega = 0``, where the least fuel is ``|T - I|``).

**Barriers and the domain.** A closed-form path is used only when it stays inside the
domain and out of every barrier (checked on a dense sampling with
:func:`path_violation`). Otherwise:

* fuel in a rotation: the radius change is moved in time (held at one end radius while
  passing a barrier costs no fuel); failing that, a radial-thrust flight whose radius
  profile goes round the barriers, found by dynamic programming in (time, radius) (its
  fuel is the total variation of the radius; an upper bound within about twice its
  clearance margin);
* time (or a uniform wind): two closed-form legs meeting on the boundary of the barrier
  that the closed form crosses (its corners and boundary points tried, then refined).
  A steady wind makes the cost of a leg independent of when it starts, so when the
  constrained optimum touches the barrier at one point this is exact. It can be
  certified: a path that crosses a segment ``G`` costs at least
  ``min_{v in G} c(I, v) + c(v, T)`` (:func:`gate_lower_bound`), a lower bound of the
  optimum when ``G`` separates start from target (for the paper's wedge, which touches
  the domain's top edge: the segment from its apex down to the bottom edge);
* failing both (or on request): a numerical transcription (:func:`collocate`; SLSQP),
  started from seeds in several homotopy classes (the closed-form path led round each
  barrier it crosses on either side, the straight line, their average, the caller's
  guess); the best result that stays clear is kept.

``OptimalPath.found_by`` (a :class:`~windgraph.optimal.result.Method`: kind, closed form,
via point, seed, homotopy class, lower-bound flag) says which of these produced the
number; ``OptimalPath.method`` renders it in words.

Modules
-------
result          :class:`OptimalPath` and :class:`Method` (outcomes as data)
closed_forms    the rotating frame (time, fuel) and the uniform wind (straight line)
radial          fuel round barriers: radial thrust moved in time, radius profiles (DP)
via             two closed-form legs via a barrier's boundary; the gate lower bound
transcription   the :class:`~windgraph.optimal.transcription.Transcription` interface,
                exact flow and trapezoidal collocation, :func:`collocate`
seeds           homotopy-class seeds of the transcription
checks          :func:`path_violation` and the feasibility tolerance
dispatch        :func:`optimal_path`, which tries them in the order above
visibility      a visibility-graph oracle of the least cost in a uniform wind

Conventions are those of :mod:`windgraph` (units, open barriers, ``inf`` for
unreachable).
"""

from .checks import FEASIBILITY_RTOL, path_violation
from .closed_forms import (
    DEFAULT_SAMPLES,
    fuel_optimal_rotating,
    rotated_box_support,
    straight_line_optimal,
    time_optimal_rotating,
)
from .dispatch import CHECK_SAMPLES, optimal_path
from .result import ClosedForm, Method, MethodKind, Objective, OptimalPath, Passing, Seed, Side
from .transcription import DEFAULT_NODES, Transcription, collocate
from .via import gate_lower_bound

__all__ = [
    "CHECK_SAMPLES",
    "DEFAULT_NODES",
    "DEFAULT_SAMPLES",
    "FEASIBILITY_RTOL",
    "ClosedForm",
    "Method",
    "MethodKind",
    "Objective",
    "OptimalPath",
    "Passing",
    "Seed",
    "Side",
    "Transcription",
    "collocate",
    "fuel_optimal_rotating",
    "gate_lower_bound",
    "optimal_path",
    "path_violation",
    "rotated_box_support",
    "straight_line_optimal",
    "time_optimal_rotating",
]

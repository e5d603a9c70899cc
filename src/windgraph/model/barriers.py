"""Barriers ``Omega_b``: open sets the UAVs must not enter (paper eq. 1 and 10).

The paper calls the barrier an open set but writes its Section 4 wedge with ``>=``; we
implement what is meant: every barrier is **open**. A node strictly inside a barrier has
no edges, and the straight segment between two nodes is blocked iff some point of it lies
strictly inside a barrier. A segment that only touches a barrier's boundary (runs along
an edge of the wedge, or through its apex) is kept.

"Strictly" is decided with a tolerance: a point whose signed margin to the boundary is
within ``BOUNDARY_TOL`` (relative to the size of the numbers involved) counts as on the
boundary, so that floating-point rounding of grid coordinates never flips a touching
segment into a crossing one.

Each barrier is a frozen object with two vectorised predicates:

* ``contains(points (..., 2)) -> (...) bool``: strictly inside;
* ``segment_hits(p (E, 2), q (E, 2)) -> (E,) bool``: the closed segment ``[p, q]`` meets
  the open set;
* ``depth(points (..., 2)) -> (...) float``: the distance from a point inside to the
  barrier's boundary (how deep a UAV has strayed in), 0 outside;
* ``clearance(points (M, 2)) -> (M,) float``: a lower bound of the distance to the
  barrier, ``<= 0`` inside;

and ``as_polygon(bounds)``, a shapely polygon of the barrier clipped to a box (for figures
and for exact geometry in the optimal-path module); ``bounding_box(bounds, pad)``, a box
holding its part inside the domain (the graph builder's prefilter); ``kernel_params()``,
its compiled form (:mod:`windgraph._compiled.pack`) or ``None``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Protocol

import numpy as np
import shapely
import shapely.errors
from numpy.typing import ArrayLike, NDArray

from .._compiled.pack import BarrierCode, KernelParams
from ..errors import WindgraphError
from ..validation import as_floats, brief, refuse_booleans

#: Relative tolerance of "strictly inside" (see the module docstring).
BOUNDARY_TOL = 1e-9


class Barrier(Protocol):
    def contains(self, points: NDArray[np.float64]) -> NDArray[np.bool_]: ...

    def segment_hits(self, p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.bool_]: ...

    def depth(self, points: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def clearance(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """A lower bound of each point's (M, 2) distance to the barrier, (M,); ``<= 0``
        inside (minus a depth)."""
        ...

    def as_polygon(self, bounds: NDArray[np.float64]) -> shapely.Polygon: ...

    def to_dict(self) -> dict: ...

    def bounding_box(self, bounds: NDArray[np.float64], pad: float) -> NDArray[np.float64] | None:
        """``[[x1_lo, x1_hi], [x2_lo, x2_hi]]`` holding every point of the barrier inside
        the domain ``bounds`` (2, 2) grown by ``pad``; shape (0, 2) when the barrier does
        not meet it; ``None`` when no box is known."""
        ...

    def kernel_params(self) -> KernelParams | None:
        """The compiled form (a :class:`~windgraph._compiled.pack.BarrierCode`), or ``None``."""
        ...

    def grown(self, margin: float) -> Barrier:
        """A barrier holding every point within ``margin`` (> 0, length units) of this one."""
        ...


def _check_magnitude(value: NDArray[np.float64], name: str) -> None:
    from ..resources import MAX_MAGNITUDE

    if value.size and np.max(np.abs(value)) > MAX_MAGNITUDE:
        raise WindgraphError(f"{name} must lie within +-{MAX_MAGNITUDE:g}")


@dataclass(frozen=True, eq=False)
class HalfPlanes:
    """The open convex set ``{x : a_k . x > b_k for every k}``.

    Parameters
    ----------
    a : ndarray, shape (K, 2)
        Inward normals (need not be unit).
    b : ndarray, shape (K,)
        Offsets.

    The paper's wedge ``x2 > 8 x1 + 60, x2 > -8 x1 + 60`` is
    ``HalfPlanes(a=[[-8, 1], [8, 1]], b=[60, 60])``.
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]

    @classmethod
    def create(cls, a: ArrayLike, b: ArrayLike) -> HalfPlanes:
        return cls(a, b)  # type: ignore[arg-type]  # checked on init

    def __post_init__(self) -> None:
        # any array_likes (the docstring's example), checked and kept as read-only copies
        refuse_booleans(self.a, "a")
        refuse_booleans(self.b, "b")
        a_ = as_floats(self.a, "a")  # copies: the caller's arrays stay writeable
        b_ = as_floats(self.b, "b")
        if a_.ndim != 2 or a_.shape[1] != 2 or len(a_) == 0:
            raise WindgraphError(f"a must have shape (K, 2) with K >= 1, got {a_.shape}")
        if b_.shape != (len(a_),):
            raise WindgraphError(f"b must have shape ({len(a_)},) to match a, got {b_.shape}")
        if not (np.all(np.isfinite(a_)) and np.all(np.isfinite(b_))):
            raise WindgraphError("a and b must be finite")
        _check_magnitude(a_, "a")
        _check_magnitude(b_, "b")
        if np.any(np.hypot(a_[:, 0], a_[:, 1]) == 0):
            raise WindgraphError("every row of a must be a non-zero normal")
        a_.setflags(write=False)
        b_.setflags(write=False)
        object.__setattr__(self, "a", a_)
        object.__setattr__(self, "b", b_)

    def _margins(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed margins ``a_k . x - b_k`` snapped to 0 within tolerance, shape (..., K)."""
        p = np.asarray(points, dtype=float)
        ax = p @ self.a.T
        g = ax - self.b
        tol = BOUNDARY_TOL * (np.abs(p) @ np.abs(self.a).T + np.abs(self.b))
        g[np.abs(g) <= tol] = 0.0
        return g

    def contains(self, points):
        return np.all(self._margins(points) > 0.0, axis=-1)

    def segment_hits(self, p, q):
        # Margins are affine along the segment: g(l) = (1 - l) g0 + l g1, l in [0, 1].
        g0 = self._margins(p)
        g1 = self._margins(q)
        with np.errstate(divide="ignore", invalid="ignore"):
            root = g0 / (g0 - g1)  # where g crosses 0
        lower = np.where((g0 <= 0) & (g1 > 0), root, -np.inf)  # need l > root
        upper = np.where((g0 > 0) & (g1 <= 0), root, np.inf)  # need l < root
        never = (g0 <= 0) & (g1 <= 0)
        lo = lower.max(axis=-1)
        hi = upper.min(axis=-1)
        # {l in [0, 1] : l > lo, l < hi} is non-empty
        return ~never.any(axis=-1) & (lo < hi) & (lo < 1) & (hi > 0)

    def depth(self, points):
        # for a point of a convex set, the distance to the boundary is the least
        # distance to one of its lines
        p = np.asarray(points, dtype=float)
        g = (p @ self.a.T - self.b) / np.hypot(self.a[:, 0], self.a[:, 1])
        return np.maximum(g.min(axis=-1), 0.0)

    def clearance(self, points):
        p = np.asarray(points, dtype=float)
        norms = np.hypot(self.a[:, 0], self.a[:, 1])
        # inside: the depth; outside: min_k of the signed margins, at most the distance
        return -np.min((p @ self.a.T - self.b) / norms, axis=-1)

    def as_polygon(self, bounds):
        box = _box(bounds, pad=1.0)
        big = 1e3 * (1 + np.abs(np.asarray(bounds)).max())
        poly = box
        for ak, bk in zip(self.a, self.b, strict=True):
            n = ak / np.hypot(*ak)
            x0 = n * bk / np.hypot(*ak)  # a point on the line
            t = np.array([-n[1], n[0]])
            half = shapely.Polygon(
                [x0 - big * t, x0 + big * t, x0 + big * t + big * n, x0 - big * t + big * n]
            )
            poly = poly.intersection(half)
        # convex, so a polygon, or (lines that bound no open set: b = -b') a line, a
        # point or nothing, which hold no point of the open barrier
        return poly if isinstance(poly, shapely.Polygon) else shapely.Polygon()

    def to_dict(self) -> dict:
        return {"kind": "halfplanes", "a": self.a.tolist(), "b": self.b.tolist()}

    def bounding_box(self, bounds, pad):
        b = np.asarray(bounds, dtype=float)
        domain = shapely.box(b[0, 0] - pad, b[1, 0] - pad, b[0, 1] + pad, b[1, 1] + pad)
        clipped = self.as_polygon(b).intersection(domain)
        if clipped.is_empty:
            return np.zeros((0, 2))
        x0, y0, x1, y1 = clipped.bounds
        return np.array([[x0, x1], [y0, y1]])

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(BarrierCode.HALFPLANES, np.concatenate([self.a.ravel(), self.b]))

    def grown(self, margin: float) -> HalfPlanes:
        """Each line moved out by ``margin`` (a superset of the margin's neighbourhood:
        corners stay sharp)."""
        return HalfPlanes.create(self.a, self.b - margin * np.hypot(self.a[:, 0], self.a[:, 1]))


@dataclass(frozen=True, eq=False)
class Circle:
    """The open disk ``{x : ||x - center|| < radius}``."""

    center: tuple[float, float]
    radius: float

    def __post_init__(self) -> None:
        c = as_floats(self.center, "center")
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise WindgraphError(f"center must be two finite numbers, got {self.center!r}")
        r = as_floats(self.radius, "radius")
        if r.shape != () or not np.isfinite(r) or not r > 0:
            raise WindgraphError(f"radius must be a finite number > 0, got {self.radius!r}")
        _check_magnitude(c, "center")
        _check_magnitude(r, "radius")

    def _inside_radius(self) -> float:
        return self.radius * (1 - BOUNDARY_TOL)

    def contains(self, points):
        p = np.asarray(points, dtype=float) - np.asarray(self.center)
        return np.hypot(p[..., 0], p[..., 1]) < self._inside_radius()

    def segment_hits(self, p, q):
        c = np.asarray(self.center, dtype=float)
        p = np.asarray(p, dtype=float)
        dq = np.asarray(q, dtype=float) - p
        dc = c - p
        len2 = np.einsum("...k,...k->...", dq, dq)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.clip(np.einsum("...k,...k->...", dc, dq) / len2, 0.0, 1.0)
        t = np.where(len2 > 0, t, 0.0)
        closest = p + t[..., None] * dq - c
        return np.hypot(closest[..., 0], closest[..., 1]) < self._inside_radius()

    def depth(self, points):
        p = np.asarray(points, dtype=float) - np.asarray(self.center)
        return np.maximum(self.radius - np.hypot(p[..., 0], p[..., 1]), 0.0)

    def clearance(self, points):
        p = np.asarray(points, dtype=float)
        return np.hypot(*(p - np.asarray(self.center)).T) - self.radius

    def as_polygon(self, bounds):
        return shapely.Point(self.center).buffer(self.radius, quad_segs=64)

    def to_dict(self) -> dict:
        return {"kind": "circle", "center": list(self.center), "radius": self.radius}

    def bounding_box(self, bounds, pad):
        c = np.asarray(self.center, dtype=float)
        return np.stack([c - self.radius, c + self.radius], axis=-1)

    def kernel_params(self) -> KernelParams:
        return KernelParams.of(BarrierCode.CIRCLE, (*self.center, self.radius))

    def grown(self, margin: float) -> Circle:
        return Circle(self.center, self.radius + margin)


@dataclass(frozen=True, eq=False)
class Polygon:
    """The interior of a simple polygon (convex or not), given by its vertices (V, 2),
    less its holes (each an array (H_k, 2) of vertices; a hole's points are outside)."""

    vertices: NDArray[np.float64]
    holes: tuple[NDArray[np.float64], ...] = ()
    _shape: Any = field(init=False, repr=False)
    _core: Any = field(init=False, repr=False)

    @classmethod
    def create(cls, vertices: ArrayLike, holes: tuple[ArrayLike, ...] = ()) -> Polygon:
        return cls(vertices, holes)  # type: ignore[arg-type]  # checked on init

    def __post_init__(self) -> None:
        # any array_like rings (``Polygon([[0, 0], [1, 0], [0, 1]])``), checked and kept as
        # read-only float copies (the caller's arrays stay writeable)
        holes = () if self.holes is None else self.holes
        if isinstance(holes, np.ndarray) and holes.ndim == 2:
            raise WindgraphError("holes must be a sequence of rings (arrays (H, 2)), got one "
                                 "array of shape " + str(holes.shape))
        if isinstance(holes, str | bytes):
            raise WindgraphError(f"holes must be a sequence of rings (arrays (H, 2)), got "
                                 f"{brief(holes)}")
        try:
            holes = tuple(holes)
        except TypeError:
            raise WindgraphError(f"holes must be a sequence of rings (arrays (H, 2)), got "
                                 f"{brief(holes)}") from None
        rings = []
        for name, ring in (("vertices", self.vertices),
                           *((f"holes[{k}]", h) for k, h in enumerate(holes))):
            v = as_floats(ring, name)
            if v.ndim != 2 or v.shape[1] != 2 or len(v) < 3:
                raise WindgraphError(f"{name} must have shape (V, 2) with V >= 3, got "
                                     f"{v.shape}")
            if not np.all(np.isfinite(v)):
                raise WindgraphError(f"{name} must be finite")
            _check_magnitude(v, name)
            v.setflags(write=False)
            rings.append(v)
        object.__setattr__(self, "vertices", rings[0])
        object.__setattr__(self, "holes", tuple(rings[1:]))
        try:
            poly = shapely.Polygon(self.vertices, holes=list(self.holes) or None)
        except (shapely.errors.GEOSException, ValueError, TypeError) as exc:
            raise WindgraphError(f"vertices do not form a polygon ({exc})") from None
        if not poly.is_valid:
            reason = shapely.is_valid_reason(poly)
            raise WindgraphError(f"vertices do not form a simple polygon ({reason})")
        if not poly.area > 0:
            raise WindgraphError("vertices form a degenerate polygon of zero area")
        # "Strictly inside" is "inside the polygon eroded by the boundary tolerance", the
        # same rule HalfPlanes applies with its snapped margins.
        eps = BOUNDARY_TOL * (1.0 + float(np.abs(self.vertices).max()))
        core = poly.buffer(-eps, join_style="mitre")
        shapely.prepare(poly)
        shapely.prepare(core)
        object.__setattr__(self, "_shape", poly)
        object.__setattr__(self, "_core", core)

    @cached_property
    def _bbox(self) -> NDArray[np.float64]:
        return np.asarray(self._shape.bounds)

    def contains(self, points):
        p = np.asarray(points, dtype=float)
        if self._core.is_empty:
            return np.zeros(p.shape[:-1], dtype=bool)
        return shapely.contains_xy(self._core, p[..., 0], p[..., 1])

    def segment_hits(self, p, q):
        p = np.asarray(p, dtype=float)
        q = np.asarray(q, dtype=float)
        x0, y0, x1, y1 = self._bbox
        lo = np.minimum(p, q)
        hi = np.maximum(p, q)
        near = (hi[:, 0] > x0) & (lo[:, 0] < x1) & (hi[:, 1] > y0) & (lo[:, 1] < y1)
        hits = np.zeros(len(p), dtype=bool)
        idx = np.flatnonzero(near)
        if idx.size and not self._core.is_empty:
            lines = shapely.linestrings(np.stack([p[idx], q[idx]], axis=1))
            # the closed segment meets the interior of the eroded polygon
            hits[idx] = shapely.intersects(lines, self._core) & ~shapely.touches(
                lines, self._core)
        return hits

    def depth(self, points):
        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 2)
        out = np.zeros(len(flat))
        inside = shapely.contains_xy(self._shape, flat[:, 0], flat[:, 1])
        if inside.any():
            out[inside] = shapely.distance(shapely.points(flat[inside]), self._shape.boundary)
        return out.reshape(p.shape[:-1])

    def clearance(self, points):
        p = np.asarray(points, dtype=float)
        d = shapely.distance(self._shape.boundary, shapely.points(p))
        return np.where(self.contains(p), -d, d)

    def as_polygon(self, bounds):
        return self._shape

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"kind": "polygon", "vertices": self.vertices.tolist()}
        if self.holes:
            d["holes"] = [h.tolist() for h in self.holes]
        return d

    def bounding_box(self, bounds, pad):
        v = self.vertices
        return np.stack([v.min(axis=0), v.max(axis=0)], axis=-1)

    def kernel_params(self) -> None:
        return None  # tested by shapely, in numpy

    def grown(self, margin: float) -> Polygon:
        """shapely's buffer (round corners, 4 segments a quarter circle; holes shrink)."""
        shape = self._shape.buffer(margin, quad_segs=4)
        return Polygon.create(np.asarray(shape.exterior.coords)[:-1],
                              tuple(np.asarray(h.coords)[:-1] for h in shape.interiors))


def _box(bounds, pad: float = 0.0) -> shapely.Polygon:
    b = np.asarray(bounds, dtype=float)
    ext = pad * (b[:, 1] - b[:, 0])
    return shapely.box(b[0, 0] - ext[0], b[1, 0] - ext[1], b[0, 1] + ext[0], b[1, 1] + ext[1])


def polygon_parts(shape) -> list[shapely.Polygon]:
    """The polygons of a shapely geometry (a zone clipped to a box): a zone that only
    touches the box's edge clips to a line or a point, which blocks nothing."""
    return [part for part in getattr(shape, "geoms", [shape])
            if part.geom_type == "Polygon" and not part.is_empty]


def any_contains(barriers: tuple[Barrier, ...], points: ArrayLike) -> NDArray[np.bool_]:
    """Whether each point (shape (..., 2)) is strictly inside some barrier."""
    p = np.asarray(points, dtype=float)
    out = np.zeros(p.shape[:-1], dtype=bool)
    for barrier in barriers:
        out |= barrier.contains(p)
    return out


def any_segment_hits(
    barriers: tuple[Barrier, ...], p: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Whether each segment ``[p_e, q_e]`` (shapes (E, 2)) meets some barrier."""
    out = np.zeros(p.shape[:-1], dtype=bool)
    for barrier in barriers:
        out |= barrier.segment_hits(p, q)
    return out

"""No-crossing constraints of the chain: each leg kept clear of each convex barrier piece.

Every barrier is split into convex pieces (a half-plane set clipped to a box round the
domain, a convex polygon, the triangles of a non-convex polygon, a circle). A leg
``[x_k, x_{k+1}]`` misses the open convex piece ``P`` iff some line separates them; the
chain keeps one such line per (leg, piece) pair: the unit normal ``n`` and the support
value ``h_P(n) = max_{y in P} n . y`` give two linear rows

    n . x_k >= h_P(n),    n . x_{k+1} >= h_P(n),

which make the leg miss ``P`` (both ends lie in the closed half-plane beyond ``P``'s
supporting line, a convex set). The normal is chosen at the current chain, among the
piece's outward edge normals, the leg's own normals and (circle) the direction from the
centre to the leg's nearest point, as the one of largest margin: by the separating-axis
theorem a leg that misses a convex polygon is separated by one of these. The rows are
re-chosen after each solve (sequential linearisation); the previous chain satisfies the
new rows, so the cost never rises from one solve to the next. A leg may touch a piece (the
barriers are open), so the margin is 0; the legs then slide along the barrier's sides
and wrap round its corners, which is how the continuous optimum behaves.

The chain keeps the side of each barrier it starts with, hence the seed's homotopy class.

A leg touching a circle between its ends is the exception: its separating line is the
tangent there and no other, and the two rows hold both ends on it, so the leg can neither
turn about the point it touches nor slide round. The chain NLP keeps such a leg
(:func:`passing_legs`) clear by its line's distance from the centre instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray

from ..model.barriers import Circle, HalfPlanes
from ..model.problem import Problem

#: :func:`outline`: polygons with more vertices than this (all rings) are simplified.
OUTLINE_MAX_VERTICES = 64
#: :func:`outline`: the simplification's tolerance (and the growth that covers it), as a
#: fraction of the domain's extent.
OUTLINE_RTOL = 1e-6
#: Relative pad (of the domain's extent) by which the triangles of a non-convex polygon
#: grow, so that a leg cannot slip along a diagonal shared by two of them.
TRIANGLE_PAD_RTOL = 1e-6


@dataclass(frozen=True)
class ConvexPiece:
    """A convex open set: a polygon (``vertices`` (V, 2), counter-clockwise) or a disk.

    Attributes
    ----------
    vertices : ndarray, shape (V, 2), or None
        Length units; ``None`` for a disk.
    center : ndarray, shape (2,), or None
    radius : float
        Disk radius (length units); 0 for a polygon.
    """

    vertices: NDArray[np.float64] | None
    center: NDArray[np.float64] | None = None
    radius: float = 0.0

    @property
    def edge_normals(self) -> NDArray[np.float64]:
        """Outward unit normals of the polygon's edges, shape (V, 2); (0, 2) for a disk."""
        if self.vertices is None:
            return np.zeros((0, 2))
        edge = np.roll(self.vertices, -1, axis=0) - self.vertices
        n = np.stack([edge[:, 1], -edge[:, 0]], axis=-1)  # outward for a CCW ring
        return n / np.hypot(n[:, 0], n[:, 1])[:, None]

    def support(self, normals: NDArray[np.float64]) -> NDArray[np.float64]:
        """``h(n) = max_{y in piece} n . y`` for unit normals (..., 2), shape (...)."""
        if self.vertices is None:
            assert self.center is not None
            return normals @ self.center + self.radius * np.hypot(normals[..., 0],
                                                                  normals[..., 1])
        return np.max(normals @ self.vertices.T, axis=-1)

    def distance(self, p: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Distance from each leg ``[p_e, q_e]`` (E, 2) to the piece, shape (E,)."""
        lines = shapely.linestrings(np.stack([p, q], axis=1))
        if self.vertices is None:
            assert self.center is not None
            return np.maximum(shapely.distance(lines, shapely.Point(self.center))
                              - self.radius, 0.0)
        return shapely.distance(lines, shapely.Polygon(self.vertices))


def convex_pieces(problem: Problem) -> list[ConvexPiece]:
    """The problem's barriers as convex pieces (see the module docstring)."""
    bounds = problem.grid.bounds
    extent = problem.grid.extent
    out: list[ConvexPiece] = []
    for barrier in problem.barriers:
        if isinstance(barrier, Circle):
            out.append(ConvexPiece(None, np.asarray(barrier.center, dtype=float),
                                   float(barrier.radius)))
            continue
        poly = outline(barrier, bounds)
        if poly.is_empty:
            continue
        if isinstance(barrier, HalfPlanes) or poly.equals(poly.convex_hull):
            parts, pad = [poly], 0.0
        else:
            parts = list(shapely.constrained_delaunay_triangles(poly).geoms)
            pad = TRIANGLE_PAD_RTOL * extent
        for part in parts:
            if pad:
                part = part.buffer(pad, join_style="mitre")
            ring = np.asarray(shapely.orient_polygons(part).exterior.coords)[:-1]
            out.append(ConvexPiece(ring.copy()))
    return out


def outside_pieces(bounds: NDArray[np.float64]) -> list[ConvexPiece]:
    """The outside of the domain ``bounds`` (2, 2) as four convex pieces: the strips
    beyond its edges, each as wide as the domain's extent (every leg inside is nearer
    its own edge than the strip's far side)."""
    (lo1, hi1), (lo2, hi2) = np.asarray(bounds, dtype=float)
    e = float(max(hi1 - lo1, hi2 - lo2))
    strips = ([[lo1 - e, lo2 - e], [lo1, lo2 - e], [lo1, hi2 + e], [lo1 - e, hi2 + e]],
              [[hi1, lo2 - e], [hi1 + e, lo2 - e], [hi1 + e, hi2 + e], [hi1, hi2 + e]],
              [[lo1 - e, lo2 - e], [hi1 + e, lo2 - e], [hi1 + e, lo2], [lo1 - e, lo2]],
              [[lo1 - e, hi2], [hi1 + e, hi2], [hi1 + e, hi2 + e], [lo1 - e, hi2 + e]])
    return [ConvexPiece(np.asarray(ring, dtype=float)) for ring in strips]


def outline(barrier, bounds: NDArray[np.float64]) -> shapely.Polygon:
    """The barrier's polygon (clipped to a box round the domain) the chain keeps clear of.

    A polygon of more than :data:`OUTLINE_MAX_VERTICES` vertices (a GeoJSON zone, whose
    edges are densified for the projection, has thousands) is simplified by
    :data:`OUTLINE_RTOL` of the domain's extent and grown by as much (mitred): a
    superset of the barrier with few vertices. Each vertex makes convex pieces, and each
    piece a row per leg: 2,400 pieces of a densified square with a hole made an NLP that
    took minutes to build. The other barriers as they are.
    """
    poly = barrier.as_polygon(bounds)
    if isinstance(barrier, HalfPlanes) or poly.is_empty or (
            len(poly.exterior.coords) + sum(len(h.coords) for h in poly.interiors)
            <= OUTLINE_MAX_VERTICES):
        return poly
    tol = OUTLINE_RTOL * float(np.max(bounds[:, 1] - bounds[:, 0]))
    grown = poly.simplify(tol, preserve_topology=True).buffer(tol, join_style="mitre")
    return grown if isinstance(grown, shapely.Polygon) else poly


def separating_normals(pieces: list[ConvexPiece], x: NDArray[np.float64]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                  NDArray[np.float64]]:
    """For every leg of the chain ``x`` (K, 2) and piece, the best separating line.

    Returns
    -------
    normals : ndarray, shape (P, K - 1, 2)
        Unit normals pointing away from the piece.
    offsets : ndarray, shape (P, K - 1)
        Support values ``h_P(n)`` (length units).
    margins : ndarray, shape (P, K - 1)
        ``min(n . x_k, n . x_{k+1}) - h_P(n)`` at ``x``: ``>= 0`` where the line separates.
    """
    p, q = x[:-1], x[1:]
    legs = q - p
    length = np.hypot(legs[:, 0], legs[:, 1])
    leg_n = np.stack([legs[:, 1], -legs[:, 0]], axis=-1) / np.where(length > 0, length, 1.0
                                                                    )[:, None]
    e = len(p)
    normals = np.zeros((len(pieces), e, 2))
    offsets = np.zeros((len(pieces), e))
    margins = np.zeros((len(pieces), e))
    for i, piece in enumerate(pieces):
        cands = [leg_n, -leg_n]  # (E, 2) each
        if piece.vertices is None:
            assert piece.center is not None
            # the direction from the centre to the leg's nearest point
            dc = piece.center - p
            with np.errstate(divide="ignore", invalid="ignore"):
                t = np.clip(np.einsum("ij,ij->i", dc, legs) / length**2, 0.0, 1.0)
            t = np.where(length > 0, t, 0.0)
            r = p + t[:, None] * legs - piece.center
            rn = np.hypot(r[:, 0], r[:, 1])
            cands.append(r / np.where(rn > 0, rn, 1.0)[:, None])
        else:
            for n in piece.edge_normals:
                cands.append(np.broadcast_to(n, (e, 2)))
        c = np.stack(cands, axis=1)  # (E, C, 2)
        h = piece.support(c)  # (E, C)
        marg = np.minimum(np.einsum("ecj,ej->ec", c, p), np.einsum("ecj,ej->ec", c, q)) - h
        best = np.argmax(marg, axis=1)
        rows = np.arange(e)
        normals[i] = c[rows, best]
        offsets[i] = h[rows, best]
        margins[i] = marg[rows, best]
    return normals, offsets, margins


def passing_legs(center: NDArray[np.float64], x: NDArray[np.float64]
                 ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """The legs of the chain ``x`` (K, 2) that pass a disk's ``center`` (2,) side-on, and
    the side each keeps it on.

    A leg passes side-on when the point of it nearest the centre lies strictly between
    its ends. Its two rows against the disk's tangent line there (see the module
    docstring) hold both ends on that line once the leg touches the disk, which locks
    the leg: it can neither turn about the point where it touches nor slide round the
    disk, and the chain stalls above the optimum (0.16 % and 0.31 % on two cases of
    ``bench/refine.py``). Such a leg is kept clear instead by the distance from the
    centre to the leg's line, ``side * (d x (c - p)) >= r |d|`` (``r`` grown by the
    streamline's bow, as the tangent rows are): exact to first order where the leg
    touches (it may turn about that point) and still conservative (the line misses the
    disk, so the leg does).

    Returns
    -------
    passing : ndarray of bool, shape (K - 1,)
    side : ndarray, shape (K - 1,)
        ``+1`` where the centre lies left of the leg (``d x (c - p) > 0``), else ``-1``.
    """
    p, d = x[:-1], np.diff(x, axis=0)
    dc = np.asarray(center, dtype=float) - p
    length_sq = np.einsum("ij,ij->i", d, d)
    along = np.einsum("ij,ij->i", dc, d)
    cross = d[:, 0] * dc[:, 1] - d[:, 1] * dc[:, 0]
    passing = (length_sq > 0) & (along > 0) & (along < length_sq)
    return passing, np.where(cross > 0, 1.0, -1.0)

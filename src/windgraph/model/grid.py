"""The mesh of the task area (paper eq. 5-9) and the adjacency stencil.

Conventions (see also the package docstring):

* Node ``i`` has grid indices ``k1 = i // N2`` and ``k2 = i % N2`` (eq. 7) and coordinates
  ``(x1_min + k1 * s1, x2_min + k2 * s2)`` with ``s_k = (x_k_max - x_k_min) / (N_k - 1)``.
  The paper's eq. 6 and eq. 8 drop the lower bound ``delta^d``; that is a slip, since
  eq. 5 puts the first node on ``delta^d``. We keep the lower bound everywhere.
* The nearest node of a position rounds each fractional index with :func:`numpy.rint`
  (half to even, eq. 9). A position outside the (closed) domain has no nearest node and
  raises :class:`~windgraph.errors.OutsideDomainError`; it is never clipped.
* Units: positions are in the scenario's length unit (metres in the paper).
"""

from __future__ import annotations

import operator
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import OutsideDomainError, WindgraphError
from ..resources import MAX_MAGNITUDE, MAX_NODES, MIN_MAGNITUDE, MIN_RELATIVE_SPACING
from ..validation import as_floats, node_numbers, point_text

#: Relative tolerance of the adjacency test ``||v_i - v_j|| <= r``, so that for example
#: ``s = 4, r = 4 * sqrt(2)`` is exactly the 8-neighbourhood despite rounding of ``r``.
RADIUS_RTOL = 1e-9
#: Relative tolerance (of the domain's extent) for a position to count as inside it.
DOMAIN_RTOL = 1e-9


@dataclass(frozen=True, eq=False)
class Grid:
    """A regular mesh of the rectangle ``[x1_min, x1_max] x [x2_min, x2_max]``.

    Parameters
    ----------
    bounds : ndarray, shape (2, 2)
        ``[[x1_min, x1_max], [x2_min, x2_max]]`` in length units.
    shape : tuple of int
        ``(N1, N2)``, the number of nodes along each axis, each ``>= 2``.
    """

    bounds: NDArray[np.float64]
    shape: tuple[int, int]

    @classmethod
    def from_bounds(cls, bounds: ArrayLike, shape: tuple[int, int] | ArrayLike) -> Grid:
        """Build and validate a grid; raise :class:`WindgraphError` naming the bad argument."""
        b = as_floats(bounds, "bounds", "an array of numbers")  # a copy: the caller's stays intact
        if b.shape != (2, 2):
            raise WindgraphError(f"bounds must have shape (2, 2), got {b.shape}")
        if not np.all(np.isfinite(b)):
            raise WindgraphError("bounds must be finite numbers")
        if not np.all(b[:, 1] > b[:, 0]):
            raise WindgraphError("bounds must satisfy min < max on each axis (empty domain)")
        if np.max(np.abs(b)) > MAX_MAGNITUDE:
            raise WindgraphError(f"bounds must lie within +-{MAX_MAGNITUDE:g}, got {b.tolist()}")
        given: Any = shape
        try:
            items = [operator.index(k) for k in given]  # ints only: no float, no bool
        except TypeError:
            raise WindgraphError(f"shape must be two integers (N1, N2), got {shape!r}") from None
        if len(items) != 2 or any(isinstance(k, bool | np.bool_) for k in given):
            raise WindgraphError(f"shape must be two integers (N1, N2), got {shape!r}")
        n1, n2 = items
        if min(n1, n2) < 2:
            raise WindgraphError(f"shape must have N_k >= 2 on each axis, got {(n1, n2)}")
        if n1 * n2 > MAX_NODES:  # Python ints: no overflow
            raise WindgraphError(f"shape {(n1, n2)} has {n1 * n2} nodes, more than "
                                 f"{MAX_NODES} (node numbers are int32); use fewer nodes")
        spacing = (b[:, 1] - b[:, 0]) / (np.array([n1, n2], dtype=float) - 1)
        scale = np.max(np.abs(b), axis=1)
        if np.any(spacing < MIN_MAGNITUDE) or np.any(spacing < MIN_RELATIVE_SPACING * scale):
            k = int(np.argmin(spacing / np.maximum(scale, MIN_MAGNITUDE)))
            raise WindgraphError(
                f"grid spacing {spacing[k]:g} on axis {k + 1} is too fine for coordinates of "
                f"magnitude {scale[k]:g}: float64 could not tell the nodes apart (need spacing "
                f">= {MIN_RELATIVE_SPACING:.2g} x the coordinates' magnitude and >= "
                f"{MIN_MAGNITUDE:g}); use fewer nodes or shift the domain toward 0")
        b.setflags(write=False)
        return cls(bounds=b, shape=(int(n1), int(n2)))

    @classmethod
    def from_spacing(cls, bounds: ArrayLike, spacing: float) -> Grid:
        """Grid with spacing as close as possible to ``spacing`` (exact when it divides)."""
        b = as_floats(bounds, "bounds", "an array of numbers")
        if b.shape != (2, 2):
            raise WindgraphError(f"bounds must have shape (2, 2), got {b.shape}")
        try:
            step = float(spacing)
        except (TypeError, ValueError):
            raise WindgraphError(f"spacing must be a number, got {spacing!r}") from None
        if not (np.isfinite(step) and step > 0):
            raise WindgraphError(f"spacing must be a finite number > 0, got {spacing!r}")
        with np.errstate(all="ignore"):
            count = np.rint((b[:, 1] - b[:, 0]) / step) + 1
        if not np.all(np.isfinite(count)) or np.any(count > MAX_NODES):
            raise WindgraphError(f"spacing {step:g} gives more than {MAX_NODES} nodes")
        return cls.from_bounds(b, tuple(int(k) for k in count))

    # --- geometry -------------------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        """``N = N1 * N2``."""
        return self.shape[0] * self.shape[1]

    @cached_property
    def spacing(self) -> NDArray[np.float64]:
        """``(s1, s2)``, the node spacing on each axis, shape (2,)."""
        return (self.bounds[:, 1] - self.bounds[:, 0]) / (np.asarray(self.shape) - 1)

    @property
    def mesh_size(self) -> float:
        """The paper's mesh size ``s = max(s1, s2)``."""
        return float(self.spacing.max())

    @cached_property
    def extent(self) -> float:
        """The domain's larger side, ``max(x1_max - x1_min, x2_max - x2_min)`` (length
        units): the scale of the relative tolerances."""
        return float(np.max(self.bounds[:, 1] - self.bounds[:, 0]))

    @property
    def lower(self) -> NDArray[np.float64]:
        """``(x1_min, x2_min)``, shape (2,)."""
        return self.bounds[:, 0]

    @cached_property
    def axes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Node coordinates along each axis: arrays of shape (N1,) and (N2,)."""
        return tuple(  # type: ignore[return-value]
            self.bounds[k, 0] + np.arange(self.shape[k]) * self.spacing[k] for k in range(2)
        )

    def indices(self, nodes: ArrayLike) -> NDArray[np.intp]:
        """Grid indices ``(k1, k2)`` of node numbers (eq. 7): shape ``nodes.shape + (2,)``.

        Node numbers outside ``0..N-1``, fractions, booleans and strings are refused (-1
        read as the last column of row -1, 20 on a 20-node grid as row 5: points outside
        the domain)."""
        i = node_numbers(nodes, self.n_nodes, "nodes")
        return np.stack(np.divmod(i, self.shape[1]), axis=-1)

    def coordinates(self, nodes: ArrayLike | None = None) -> NDArray[np.float64]:
        """Coordinates of nodes (eq. 6 with its lower bound): shape ``nodes.shape + (2,)``.

        With ``nodes=None``, the coordinates of all nodes, shape (N, 2).
        """
        if nodes is None:
            nodes = np.arange(self.n_nodes)
        return self.lower + self.indices(nodes) * self.spacing

    def contains(self, positions: ArrayLike) -> NDArray[np.bool_]:
        """Whether positions, shape (..., 2), lie in the closed domain (tolerance 1e-9)."""
        p = as_floats(positions, "positions", "an array of numbers")
        tol = DOMAIN_RTOL * (self.bounds[:, 1] - self.bounds[:, 0])
        return np.all((p >= self.bounds[:, 0] - tol) & (p <= self.bounds[:, 1] + tol), axis=-1)

    def nearest_node(self, positions: ArrayLike) -> NDArray[np.intp]:
        """Node number of the mesh point nearest to each position (eq. 8-9).

        Parameters
        ----------
        positions : array_like, shape (..., 2)
            Positions in length units, inside the domain.

        Returns
        -------
        ndarray of intp, shape (...)

        Raises
        ------
        OutsideDomainError
            If any position is outside the domain or not finite.
        """
        p = as_floats(positions, "positions", "an array of numbers")
        if p.shape[-1:] != (2,):
            raise WindgraphError(f"positions must have shape (..., 2), got {p.shape}")
        inside = self.contains(p)
        if not np.all(inside):
            bad = p[~inside].reshape(-1, 2)[0]
            raise OutsideDomainError(
                f"position {point_text(bad)} is outside the domain "
                f"{self.bounds.tolist()} and has no nearest node"
            )
        k = np.rint((p - self.lower) / self.spacing).astype(np.intp)
        np.clip(k, 0, np.asarray(self.shape) - 1, out=k)  # only absorbs the 1e-9 tolerance
        return k[..., 0] * self.shape[1] + k[..., 1]

    def stencil(self, radius: float) -> NDArray[np.intp]:
        """Index offsets ``(dk1, dk2) != (0, 0)`` with ``||(dk1 s1, dk2 s2)|| <= r``.

        The r-disc adjacency is translation invariant on a regular grid, so this one
        stencil describes every node's neighbourhood (clipped at the domain's edges).

        Returns
        -------
        ndarray of intp, shape (K, 2)
            Sorted by ``dk1`` then ``dk2``.
        """
        s1, s2 = self.spacing
        m1 = min(int(np.floor(radius * (1 + RADIUS_RTOL) / s1)), self.shape[0] - 1)
        m2 = min(int(np.floor(radius * (1 + RADIUS_RTOL) / s2)), self.shape[1] - 1)
        k1, k2 = np.meshgrid(np.arange(-m1, m1 + 1), np.arange(-m2, m2 + 1), indexing="ij")
        dist = np.hypot(k1 * s1, k2 * s2)
        keep = (dist <= radius * (1 + RADIUS_RTOL)) & ((k1 != 0) | (k2 != 0))
        return np.stack([k1[keep], k2[keep]], axis=-1).astype(np.intp)

    def radius_error(self, radius: float) -> str | None:
        """Why the adjacent radius ``radius`` cannot make a connected graph on this grid
        (no edge at all, or none across an axis of more than one node: the graph falls
        apart into lines), or ``None``. Compared as :meth:`stencil` compares."""
        s = self.spacing
        reach = np.floor(radius * (1 + RADIUS_RTOL) / s)
        cut = [axis for axis in (0, 1) if self.shape[axis] > 1 and reach[axis] < 1]
        if not cut:
            return None
        if len(cut) == sum(n > 1 for n in self.shape):
            return (f"{radius:g} is smaller than the grid spacing {s.min():g}: no two nodes "
                    "are adjacent, the graph has no edges")
        axis = cut[0] + 1
        return (f"{radius:g} is smaller than the grid spacing {s[axis - 1]:g} along x{axis}: "
                f"no edge joins two nodes apart along x{axis}, the graph falls apart into "
                f"lines; it must be at least the largest spacing, {s.max():g}")

    def __repr__(self) -> str:
        return f"Grid(bounds={self.bounds.tolist()}, shape={self.shape})"

    def to_dict(self) -> dict:
        return {"bounds": self.bounds.tolist(), "shape": list(self.shape)}

"""Gridded wind: a wind field given by its values on a rectilinear grid of nodes.

:class:`GridWind` holds the two wind components ``u`` (along x1) and ``v`` (along x2)
on the nodes of a rectilinear grid (strictly increasing axes ``x1`` (N1,) and ``x2`` (N2,),
in length units) and interpolates them **bilinearly** between nodes
(:func:`scipy.ndimage.map_coordinates` of order 1 at the fractional node indices). A
position outside the grid takes the wind of the nearest point of the grid's rectangle
(the values at its edge), which only a flight that strays past the domain ever asks
for: the scenario layer refuses a grid that does not cover the domain.

The compiled kernels (the implicit graph, the compiled flight engine) evaluate the same
bilinear form (``_compiled.kernels.grid_wind_at``) from :meth:`GridWind.kernel_params`:
the code :attr:`~windgraph._compiled.pack.WindCode.GRID` and one flat float64 array
``[n1, n2, uniform1, uniform2, x1 (n1), x2 (n2), (u, v) of each node (row-major)]``.
With numba installed (the ``fast`` extra), :meth:`GridWind.__call__` runs that compiled
form too: on the millions of edge midpoints of a fine graph it is several times faster
than scipy's compiled but general interpolation, which is the path without numba
(:meth:`GridWind.interpolate_scipy`, the reference the tests hold the kernel to).

Reading files (NetCDF, ``.npz``), units and geographic coordinates are the business of
:mod:`windgraph.io.wind_data`; this module only needs numpy and scipy.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._compiled.pack import KernelParams, WindCode
from ..errors import WindgraphError


@dataclass(frozen=True, eq=False)
class GridWind:
    """A wind field bilinear between the nodes of a rectilinear grid.

    Build it with :meth:`create`, which validates and copies its arrays.

    Attributes
    ----------
    x1 : ndarray, shape (N1,)
        Node coordinates along the first axis (length units), strictly increasing.
    x2 : ndarray, shape (N2,)
        Node coordinates along the second axis, strictly increasing.
    u : ndarray, shape (N1, N2)
        Wind component along x1 at node ``(k1, k2)`` (length per time unit).
    v : ndarray, shape (N1, N2)
        Wind component along x2.
    source : dict
        Where the values came from (file, variables, time...), for :meth:`to_dict`.
    """

    x1: NDArray[np.float64]
    x2: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    source: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def create(cls, x1: ArrayLike, x2: ArrayLike, u: ArrayLike, v: ArrayLike,
               source: dict[str, Any] | None = None) -> GridWind:
        """Validate and build; raise :class:`WindgraphError` naming the bad argument."""
        axes = []
        for name, a in (("x1", x1), ("x2", x2)):
            arr = np.array(a, dtype=float)
            if arr.ndim != 1 or len(arr) < 2:
                raise WindgraphError(f"{name} must be a 1-d axis of at least 2 coordinates, "
                                     f"got shape {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise WindgraphError(f"{name} must be finite coordinates")
            if not np.all(np.diff(arr) > 0):
                k = int(np.flatnonzero(np.diff(arr) <= 0)[0])
                raise WindgraphError(
                    f"{name} coordinates must be strictly increasing (monotonic), but "
                    f"{name}[{k}] = {arr[k]:g} is followed by {arr[k + 1]:g}")
            arr.setflags(write=False)
            axes.append(arr)
        shape = (len(axes[0]), len(axes[1]))
        comps = []
        for name, c in (("u", u), ("v", v)):
            arr = np.array(c, dtype=float)
            if arr.shape != shape:
                raise WindgraphError(f"{name} must have shape {shape} (x1, x2), got {arr.shape}")
            arr.setflags(write=False)
            comps.append(arr)
        return cls(axes[0], axes[1], comps[0], comps[1], dict(source or {}))

    # --- geometry ---------------------------------------------------------------------
    @property
    def bounds(self) -> NDArray[np.float64]:
        """``[[x1_min, x1_max], [x2_min, x2_max]]`` of the grid's nodes, shape (2, 2)."""
        return np.array([[self.x1[0], self.x1[-1]], [self.x2[0], self.x2[-1]]])

    def defined_box(self) -> NDArray[np.float64]:
        """The box the wind is defined on, its grid's :attr:`bounds` (2, 2): beyond it, the
        wind of its nearest point (:func:`~windgraph.model.wind.defined_on`)."""
        return self.bounds

    def covers(self, bounds: ArrayLike, rtol: float = 1e-9) -> bool:
        """Whether the grid's rectangle contains the box ``bounds`` (2, 2)."""
        b = np.asarray(bounds, dtype=float)
        g = self.bounds
        tol = rtol * (1.0 + np.abs(b).max())
        return bool(np.all(g[:, 0] <= b[:, 0] + tol) and np.all(g[:, 1] >= b[:, 1] - tol))

    def nan_inside(self, bounds: ArrayLike) -> NDArray[np.float64] | None:
        """A node position (2,) whose value is NaN and that the interpolation inside
        ``bounds`` uses, or ``None`` if every such value is finite."""
        b = np.asarray(bounds, dtype=float)
        i = _cells_used(self.x1, b[0])
        j = _cells_used(self.x2, b[1])
        block = ~(np.isfinite(self.u[i][:, j]) & np.isfinite(self.v[i][:, j]))
        if not block.any():
            return None
        a, c = np.argwhere(block)[0]
        return np.array([self.x1[i][a], self.x2[j][c]])

    # --- evaluation -------------------------------------------------------------------
    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bilinear wind at ``points`` (shape (..., 2)); same shape as ``points``.

        The compiled kernel when numba is installed, else :meth:`interpolate_scipy`
        (the same bilinear form; they agree to rounding).
        """
        kernel = _wind_many()
        if kernel is None:
            return self.interpolate_scipy(points)
        p = np.asarray(points, dtype=float)
        flat = np.ascontiguousarray(p.reshape(-1, 2))
        out = np.empty_like(flat)
        packed = self.kernel_params()
        kernel(packed.code, packed.params, flat, out)
        return out.reshape(p.shape)

    def interpolate_scipy(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Bilinear wind at ``points`` (shape (..., 2)) with scipy; same shape.

        Each coordinate becomes a fractional node index on its axis (an affine map on an
        evenly spaced axis, else :func:`numpy.interp`: piecewise linear, so exact within
        each cell; clamped to the grid), and
        :func:`scipy.ndimage.map_coordinates` with ``order=1`` interpolates the values
        bilinearly in index space: the bilinear form of the grid, compiled and about 20x
        faster than :class:`scipy.interpolate.RegularGridInterpolator` on millions of
        edge midpoints.
        """
        from scipy.ndimage import map_coordinates

        p = np.asarray(points, dtype=float)
        flat = p.reshape(-1, 2)
        index = np.stack([_fractional_index(flat[:, k], axis, self._uniform[k])
                          for k, axis in enumerate((self.x1, self.x2))])
        out = np.empty_like(flat)
        for k, values in enumerate((self.u, self.v)):
            out[:, k] = map_coordinates(values, index, order=1, mode="nearest",
                                        prefilter=False)
        return out.reshape(p.shape)

    @cached_property
    def _uniform(self) -> tuple[bool, bool]:
        """Whether each axis is evenly spaced (to 1e-9 of its step)."""
        return tuple(bool(np.allclose(np.diff(a), (a[-1] - a[0]) / (len(a) - 1), rtol=1e-9,
                                      atol=0.0)) for a in (self.x1, self.x2))  # type: ignore

    # --- what the fast paths ask of a wind (see windgraph.model.wind) -------------------
    separable_by_axis = False

    def kernel_params(self) -> KernelParams:
        """The compiled form: :attr:`WindCode.GRID` and the packed grid (module doc)."""
        return self._packed

    @cached_property
    def _packed(self) -> KernelParams:
        n1, n2 = self.u.shape
        header = [float(n1), float(n2), *(float(u) for u in self._uniform)]
        return KernelParams.of(WindCode.GRID, np.concatenate(
            [header, self.x1, self.x2, np.stack([self.u, self.v], axis=-1).ravel()]))

    def rigid_motion(self) -> None:
        return None  # the optimiser treats it as any wind

    def on_lattice(self, lower: NDArray[np.float64], step: NDArray[np.float64],
                   shape: tuple[int, int]) -> NDArray[np.float64]:
        """The wind at ``lower + (m1, m2) * step``, shape ``(*shape, 2)``: the graph's
        edge midpoints all lie on the mesh's half-spacing lattice, about 4 N points
        instead of one per edge (K N)."""
        axes = [np.asarray(lower[k], dtype=float) + np.arange(shape[k]) * step[k]
                for k in range(2)]
        points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        return self(points)

    @cached_property
    def digest(self) -> str:
        """SHA-256 of the axes and values (identifies the data in fingerprints)."""
        h = hashlib.sha256()
        for a in (self.x1, self.x2, self.u, self.v):
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        return h.hexdigest()

    def to_dict(self) -> dict:
        return {"kind": "grid", **self.source, "shape": list(self.u.shape),
                "sha256": self.digest}


def _wind_many():
    """The compiled ``wind_many`` kernel, or ``None`` without numba."""
    from .. import _compiled

    try:
        return _compiled.load().wind_many
    except ImportError:  # the 'fast' extra is not installed
        return None


def _fractional_index(x: NDArray[np.float64], axis: NDArray[np.float64], uniform: bool
                      ) -> NDArray[np.float64]:
    """Fractional node index of each coordinate ``x`` (P,) on ``axis`` (N,), in [0, N - 1].

    Evenly spaced: one affine map (a binary search per point costs 30x more on millions
    of points); otherwise :func:`numpy.interp` of the node numbers.
    """
    n = len(axis)
    if uniform:
        out = (x - axis[0]) * ((n - 1) / (axis[-1] - axis[0]))
        return np.clip(out, 0.0, n - 1.0, out=out)
    return np.interp(x, axis, np.arange(n, dtype=float))


def _cells_used(axis: NDArray[np.float64], interval: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices of the nodes whose values bilinear interpolation on ``interval`` uses."""
    # a bound on a node also counts the cell below it (its weight there is 0, but
    # 0 * NaN is NaN in any order of evaluation): conservative
    lo = max(int(np.searchsorted(axis, interval[0], side="left")) - 1, 0)
    hi = min(int(np.searchsorted(axis, interval[1], side="left")), len(axis) - 1)
    return np.arange(lo, max(hi, lo) + 1)

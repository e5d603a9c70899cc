"""numba kernels (imported by :mod:`windgraph._compiled` only when numba is present)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .pack import ControlCode, CostCode, WindCode

# the codes as plain integers (numba freezes module globals into the compiled code)
WIND_UNIFORM, WIND_ROTATION = int(WindCode.UNIFORM), int(WindCode.ROTATION)
WIND_GRID, WIND_LATTICE = int(WindCode.GRID), int(WindCode.LATTICE)
CONTROL_BOX, CONTROL_DISK = int(ControlCode.BOX), int(ControlCode.DISK)
COST_TIME, COST_FUEL = int(CostCode.TIME), int(CostCode.FUEL)


# --- indexed binary heap on (key[node]) ----------------------------------------------
@njit(cache=True, inline="always")
def _place(heap, pos, node, i):
    """Put ``node`` at heap slot ``i``."""
    heap[i] = node
    pos[node] = i


@njit(cache=True, inline="always")
def _sift_up(heap, pos, key, i):
    node = heap[i]
    k = key[node]
    while i > 0:
        parent = (i - 1) >> 1
        pn = heap[parent]
        if key[pn] <= k:
            break
        _place(heap, pos, pn, i)
        i = parent
    _place(heap, pos, node, i)


@njit(cache=True, inline="always")
def _sift_down(heap, pos, key, i, size):
    node = heap[i]
    k = key[node]
    child = 2 * i + 1
    while child < size:
        if child + 1 < size and key[heap[child + 1]] < key[heap[child]]:
            child += 1  # the smaller child
        cn = heap[child]
        if key[cn] >= k:
            break
        _place(heap, pos, cn, i)
        i = child
        child = 2 * i + 1
    _place(heap, pos, node, i)


@njit(cache=True, inline="always")
def _push_or_decrease(heap, pos, key, node, size):
    """Insert ``node`` (pos < 0) or restore order after its key decreased."""
    if pos[node] < 0:
        heap[size] = node
        pos[node] = size
        _sift_up(heap, pos, key, size)
        return size + 1
    _sift_up(heap, pos, key, pos[node])
    return size


@njit(cache=True, inline="always")
def _pop(heap, pos, key, size):
    top = heap[0]
    size -= 1
    if size > 0:
        heap[0] = heap[size]
        pos[heap[0]] = 0
        _sift_down(heap, pos, key, 0, size)
    pos[top] = -2  # settled
    return top, size


@njit(cache=True, inline="always")
def _start(n, root, dist, hop):
    """A search from ``root`` over ``n`` nodes: fields reset, the heap holding the root.

    Returns the heap's position index (-1 unseen, -2 settled), the heap and its size.
    """
    pos = np.full(n, -1, np.int32)
    heap = np.empty(n, np.int32)
    dist[:] = np.inf
    hop[:] = -1
    dist[root] = 0.0
    hop[root] = root
    return pos, heap, _push_or_decrease(heap, pos, dist, root, 0)


# --- Dijkstra on a CSR graph -------------------------------------------------------------
@njit(cache=True, nogil=True)
def csr_dijkstra(indptr, indices, data, root, dist, hop):
    """Shortest paths from ``root`` on CSR ``(indptr, indices, data)``; fills dist, hop.

    On the reversed graph (row = edge head) ``dist[i]`` is the cost-to-go of ``i`` to the
    root and ``hop[i]`` the first node after ``i``: ``hop[root] = root``, ``-1`` where
    unreachable.
    """
    n = len(indptr) - 1
    pos, heap, size = _start(n, root, dist, hop)
    while size > 0:
        u, size = _pop(heap, pos, dist, size)
        du = dist[u]
        for p in range(indptr[u], indptr[u + 1]):
            v = indices[p]
            if pos[v] == -2:
                continue
            nd = du + data[p]
            if nd < dist[v]:
                dist[v] = nd
                hop[v] = u
                size = _push_or_decrease(heap, pos, dist, v, size)


@njit(cache=True, nogil=True)
def csr_dijkstra_many(indptr, indices, data, roots, dist_out, hop_out):
    """:func:`csr_dijkstra` for each root; rows of ``dist_out`` (any float) and hop_out."""
    n = len(indptr) - 1
    dist = np.empty(n, np.float64)
    hop = np.empty(n, np.int32)
    for k in range(len(roots)):
        csr_dijkstra(indptr, indices, data, roots[k], dist, hop)
        for i in range(n):
            dist_out[k, i] = dist[i]
            hop_out[k, i] = hop[i]


# --- eq. 10 for one segment: the scalar form of windgraph.model.edge_costs.edge_costs_xy ---------
@njit(cache=True, inline="always")
def _locate(params, start, n, uniform, x):
    """Cell ``i`` and fraction ``t`` of ``x`` on the axis ``params[start:start + n]``
    (strictly increasing; evenly spaced if ``uniform``), clamped to the axis' ends."""
    first = params[start]
    last = params[start + n - 1]
    if x <= first:
        return 0, 0.0
    if x >= last:
        return n - 2, 1.0
    if uniform:
        lo = min(int((x - first) * ((n - 1) / (last - first))), n - 2)
        if params[start + lo] > x:  # rounding put x one cell too far
            lo -= 1
        elif params[start + lo + 1] <= x and lo < n - 2:
            lo += 1
    else:
        lo = 0
        hi = n - 1  # invariant: axis[lo] <= x < axis[hi]
        while hi - lo > 1:
            mid = (lo + hi) >> 1
            if params[start + mid] <= x:
                lo = mid
            else:
                hi = mid
    a = params[start + lo]
    return lo, (x - a) / (params[start + lo + 1] - a)


@njit(cache=True, inline="always")
def grid_wind_at(params, x0, x1):
    """Bilinear wind of a packed :class:`~windgraph.model.gridded.GridWind` at (x0, x1):
    ``params = [n1, n2, uniform1, uniform2, x1 axis (n1), x2 axis (n2), (u, v) per node]``
    (see :mod:`windgraph._compiled.pack`)."""
    n1 = int(params[0])
    n2 = int(params[1])
    i, s = _locate(params, 4, n1, params[2] != 0.0, x0)
    j, t = _locate(params, 4 + n1, n2, params[3] != 0.0, x1)
    a = 4 + n1 + n2 + 2 * (i * n2 + j)  # node (i, j): u at a, v at a + 1
    b = a + 2 * n2  # node (i + 1, j)
    w00 = (1.0 - s) * (1.0 - t)
    w01 = (1.0 - s) * t
    w10 = s * (1.0 - t)
    w11 = s * t
    u = w00 * params[a] + w01 * params[a + 2] + w10 * params[b] + w11 * params[b + 2]
    v = (w00 * params[a + 1] + w01 * params[a + 3] + w10 * params[b + 1]
         + w11 * params[b + 3])
    return u, v


@njit(cache=True, inline="always")
def lattice_wind_at(params, x0, x1):
    """The tabulated wind at the lattice point nearest (x0, x1):
    ``params = [l1, l2, lower1, lower2, half1, half2, (u, v) per point]``."""
    l1 = int(params[0])
    l2 = int(params[1])
    m1 = min(max(int(np.rint((x0 - params[2]) / params[4])), 0), l1 - 1)
    m2 = min(max(int(np.rint((x1 - params[3]) / params[5])), 0), l2 - 1)
    a = 6 + 2 * (m1 * l2 + m2)
    return params[a], params[a + 1]


@njit(cache=True, inline="always")
def wind_at(kind, params, x0, x1):
    """Wind at (x0, x1) of the wind packed as ``(kind, params)`` (see :mod:`.pack`).

    Rotation: ``(x1 p0, x0 p1)`` with ``p = (omega, -omega)``; uniform: ``p``; grid:
    bilinear (:func:`grid_wind_at`). A new compiled wind kind adds its branch here,
    selected by its :class:`~.pack.WindCode`.
    """
    if kind == WIND_ROTATION:
        return x1 * params[0], x0 * params[1]
    if kind == WIND_GRID:
        return grid_wind_at(params, x0, x1)
    if kind == WIND_LATTICE:
        return lattice_wind_at(params, x0, x1)
    return params[0], params[1]


@njit(cache=True)
def wind_many(kind, params, points, out):
    """:func:`wind_at` at each row of ``points`` (P, 2) into ``out`` (P, 2) (testing aid)."""
    for p in range(points.shape[0]):
        w0, w1 = wind_at(kind, params, points[p, 0], points[p, 1])
        out[p, 0] = w0
        out[p, 1] = w1


@njit(cache=True, inline="always", error_model="numpy")
def _box_axis(dk, wk, uk):
    """Rates ``tau`` with ``|dk tau - wk| <= uk`` (the twin of controls._box_axis)."""
    if not math.isfinite(wk):
        return np.inf, -np.inf
    if dk == 0.0:  # either sign of zero: decided without dividing
        if abs(wk) <= uk:
            return -np.inf, np.inf
        return np.inf, -np.inf
    a = (wk - uk) / dk
    b = (wk + uk) / dk
    if dk > 0.0:
        return a, b
    return b, a


@njit(cache=True, error_model="numpy")
def segment_duration(d0, d1, w0, w1, control, umax0, umax1, speed, cost):
    """Optimal dt of eq. 10 for one segment (``inf`` if infeasible).

    The same floating-point operations, in the same order, as
    :func:`windgraph.model.edge_costs.optimal_duration_xy` and the control sets'
    ``rate_interval_xy``, so compiled and numpy weights agree bit for bit.
    """
    if control == CONTROL_BOX:
        lo0, hi0 = _box_axis(d0, w0, umax0)
        lo1, hi1 = _box_axis(d1, w1, umax1)
        lo = max(lo0, lo1)
        hi = min(hi0, hi1)
    else:
        qa = d0 * d0 + d1 * d1
        qb = (d0 * w0 + d1 * w1) + 0.0
        qc = w0 * w0 + w1 * w1 - speed * speed
        disc = qb * qb - qa * qc
        if disc >= 0.0:
            q = qb + math.copysign(math.sqrt(max(disc, 0.0)), qb)
            r1 = q / qa
            r2 = qc / q if q != 0.0 else 0.0
            lo = min(r1, r2)
            hi = max(r1, r2)
        else:
            lo = np.inf
            hi = -np.inf
    lo = max(lo, 0.0) + 0.0  # never -0.0, as in controls._finish
    if not (hi >= lo) or not (hi > 0.0) or lo == np.inf:
        return np.inf
    t_min = 1.0 / hi
    if cost == COST_TIME:
        return t_min
    t_max = 1.0 / lo
    ww = w0 * w0 + w1 * w1
    t_free = (d0 * w0 + d1 * w1) / ww if ww > 0.0 else 0.0
    return min(max(t_free, t_min), t_max)


@njit(cache=True, inline="always", error_model="numpy")
def _edge_cost(d0, d1, w0, w1, control, umax0, umax1, speed, cost):
    dt = segment_duration(d0, d1, w0, w1, control, umax0, umax1, speed, cost)
    if cost == COST_TIME or dt == np.inf:
        return dt
    return np.hypot(d0 - w0 * dt, d1 - w1 * dt)


@njit(cache=True, nogil=True)
def stencil_costs(k1, k2, lower, spacing, offsets, disp, wind_kind, wind_params,
                  control, umax0, umax1, speed, cost, out):
    """Weights of every stencil entry at row node ``(k1, k2)`` (testing aid); inf if none."""
    here1 = lower[0] + k1 * spacing[0]
    here2 = lower[1] + k2 * spacing[1]
    for e in range(offsets.shape[0]):
        m1 = 0.5 * (here1 + (lower[0] + (k1 + offsets[e, 0]) * spacing[0]))
        m2 = 0.5 * (here2 + (lower[1] + (k2 + offsets[e, 1]) * spacing[1]))
        w0, w1 = wind_at(wind_kind, wind_params, m1, m2)
        out[e] = _edge_cost(disp[e, 0], disp[e, 1], w0, w1, control, umax0, umax1, speed,
                            cost)


# --- Dijkstra on the implicit stencil graph ----------------------------------------------
@njit(cache=True, nogil=True)
def implicit_dijkstra(n1, n2, offsets, steps, disp, lower, spacing, wind_kind, wind_params,
                      control, umax0, umax1, speed, cost, blocked_bits, n_bytes, root,
                      dist, hop):
    """Cost-to-go and next hops toward ``root`` on the stencil graph, weights on the fly.

    ``offsets`` (K, 2) int, ``steps = offsets * spacing`` and ``disp`` (K, 2) the
    displacement tail -> head of the reversed edge (``-steps``); ``blocked_bits``
    (N * n_bytes,) uint8 marks the segments that meet a barrier (row node, offset bit);
    ``n_bytes == 0`` means no barrier.
    """
    n = n1 * n2
    n_off = offsets.shape[0]
    pos, heap, size = _start(n, root, dist, hop)
    lo0 = lower[0]
    lo1 = lower[1]
    s0 = spacing[0]
    s1 = spacing[1]
    while size > 0:
        u, size = _pop(heap, pos, dist, size)
        du = dist[u]
        k1 = u // n2
        k2 = u - k1 * n2
        here1 = lo0 + k1 * s0
        here2 = lo1 + k2 * s1
        for e in range(n_off):
            j1 = k1 + offsets[e, 0]
            j2 = k2 + offsets[e, 1]
            if j1 < 0 or j1 >= n1 or j2 < 0 or j2 >= n2:
                continue
            v = j1 * n2 + j2
            if pos[v] == -2:
                continue
            if n_bytes > 0 and (blocked_bits[u * n_bytes + (e >> 3)] >> (e & 7)) & 1:
                continue
            m1 = 0.5 * (here1 + (lo0 + j1 * s0))  # midpoint of the two nodes' coordinates
            m2 = 0.5 * (here2 + (lo1 + j2 * s1))
            w0, w1 = wind_at(wind_kind, wind_params, m1, m2)
            c = _edge_cost(disp[e, 0], disp[e, 1], w0, w1, control, umax0, umax1, speed,
                           cost)
            if c == np.inf:
                continue
            nd = du + c
            if nd < dist[v]:
                dist[v] = nd
                hop[v] = u
                size = _push_or_decrease(heap, pos, dist, v, size)

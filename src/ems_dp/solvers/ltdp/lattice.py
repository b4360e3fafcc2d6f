"""Shortest path over the moving battery-energy lattice: the min-plus sweep, its storage and the forward
path (the kernels of LT-DP's online solve; edges.py builds the edges, solver.py places the lattice).

Step k's lattice edge im leads from node j to node j + d_off[k] - im and costs cost[k, im] (kg, +inf
where infeasible; cols = (ptr, idx): step k's columns that may be finite are idx[ptr[k]: ptr[k + 1]], a
superset is fine); xn[k] extra edges land between two nodes (fractional column xim[k, x], cost
xcost[k, x]) and their successor's cost-to-go is interpolated. Nodes outside the SOC window
(win_lo/win_hi per step boundary) do not exist. The final state is priced exactly by the terminal cost
(a penalty per node short of the target position y_target), not interpolated. With fuel-free edges in
cost_e (engine states) the sweep has a second layer, engine on / off, and an engine-on edge from the
off state costs `start` (kg) more.

Storage: the cost-to-go of step k exists only for the nodes of the forward cone from the start (the
nodes reachable within the window) and the successors the step before reads, so each row is stored
compactly (row k at flat[ro[k]: ro[k] + rw[k]], node j at index pk[k] + j). When the rows of a trip do
not fit the memory budget, only every M-th row (a checkpoint) is kept; the rows between two
checkpoints are swept again, over the small forward cone of the path's state, when the path gets there.
That re-sweep computes the very same numbers (the same operations on the same inputs), so the path is
the one a full store gives, at a fraction of the memory.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

PAD_EXTRA = 4                # nodes of margin either side of a stored row
# follow_path's value window when none is wanted
NO_WINDOW = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 0)), np.zeros((0, 0)))
COST_TO_GO_BYTES = 16e6      # default memory budget of one lattice's cost-to-go (all layers)


class StepRows(NamedTuple):
    """A lattice's per-step arrays (module doc), as the kernels take them (a tuple numba unpacks)."""

    cost: np.ndarray          # (K, M) float32, kg: engine-on (or only) lattice edges
    cols: tuple               # (ptr, idx): finite columns of cost per step (finite_columns)
    xn: np.ndarray            # (K,) extra edges per step
    xim: np.ndarray           # (K, X) fractional column of each extra edge
    xcost: np.ndarray         # (K, X) kg
    cost_e: np.ndarray        # (K, M) fuel-free edges, or (0, M) with one layer
    cols_e: tuple             # finite columns of cost_e
    im_lo: np.ndarray         # (K,) lowest and highest column any edge of the step uses (edge_span)
    im_hi: np.ndarray
    d_off: np.ndarray         # (K,) node shift of each step
    win_lo: np.ndarray        # (K + 1,) SOC window per step boundary, node positions
    win_hi: np.ndarray

    def after(self, i: int) -> "StepRows":
        """The rows of steps i.. (the rest of the trip from boundary i)."""
        (ptr, idx), (ptr_e, idx_e) = self.cols, self.cols_e
        two = self.cost_e.shape[0] > 0
        return StepRows(self.cost[i:], (ptr[i:], idx), self.xn[i:], self.xim[i:], self.xcost[i:],
                        self.cost_e[i:] if two else self.cost_e, (ptr_e[i:] if two else ptr_e, idx_e),
                        self.im_lo[i:], self.im_hi[i:], self.d_off[i:], self.win_lo[i:], self.win_hi[i:])


class RowLayout(NamedTuple):
    """Where each row of the cost-to-go lives in a flat buffer (row_layout)."""

    ro: np.ndarray            # (K + 1,) row k at flat[ro[k]: ro[k] + rw[k]]
    pk: np.ndarray            # (K + 1,) node j of row k at index pk[k] + j
    rw: np.ndarray            # (K + 1,) row widths
    stored: np.ndarray        # (K + 1,) bool: the row is kept after the sweep
    seg_base: int             # where the rows swept again by follow_path start
    seg_w: int                # their width
    size: int                 # floats per layer in all

    def after(self, i: int) -> "RowLayout":
        """The layout of rows i.., with its own copy of ro (follow_path places re-swept rows in it)."""
        return RowLayout(self.ro[i:].copy(), self.pk[i:], self.rw[i:], self.stored[i:], self.seg_base, self.seg_w,
                         self.size)


def edge_span(cost: np.ndarray, cost_e: np.ndarray, xn: np.ndarray, xim: np.ndarray):
    """Per step, the lowest and highest column an edge reaches (im_lo, im_hi; an extra edge at fractional
    column xim reaches floor(xim) and the column above), im_lo = -1 where the step has no edge."""
    K = cost.shape[0]
    lo = np.empty(K, np.int64)
    hi = np.empty(K, np.int64)
    _edge_span(cost, cost_e, xn, xim, lo, hi)
    return lo, hi


@njit(cache=True, nogil=True)
def _edge_span(cost, cost_e, xn, xim, lo, hi):
    K, n_m = cost.shape
    two = cost_e.shape[0] > 0
    for k in range(K):
        a, b = n_m, -1
        for im in range(n_m):
            if math.isfinite(cost[k, im]) or (two and math.isfinite(cost_e[k, im])):
                a = min(a, im)
                b = im
        for x in range(xn[k] if xim.shape[1] else 0):
            f = int(math.floor(xim[k, x]))
            a = min(a, f)
            b = max(b, f + 1)
        lo[k] = a if b >= 0 else -1
        hi[k] = b


def finite_columns(cost: np.ndarray):
    """(ptr, idx): the columns of each row of cost [K, n_m] that are finite, idx[ptr[k]: ptr[k + 1]] for
    row k (once per route: the sweep then skips the row's infeasible columns without looking at them;
    an edge set to +inf later stays listed, harmlessly)."""
    ptr = np.zeros(cost.shape[0] + 1, np.int64)
    np.cumsum(np.isfinite(cost).sum(axis=1), out=ptr[1:])
    idx = np.empty(int(ptr[-1]), np.int64)
    _list_finite(cost, idx)
    return ptr, idx


@njit(cache=True, nogil=True)
def _list_finite(cost, idx):
    K, n_m = cost.shape
    n = 0
    for k in range(K):
        for im in range(n_m):
            if math.isfinite(cost[k, im]):
                idx[n] = im
                n += 1


# No fastmath anywhere here: +inf marks infeasible edges and nodes, and fastmath would assume it never occurs.
@njit(cache=True, nogil=True)
def cone_from(im_lo, im_hi, d_off, win_lo, win_hi, k_a, k_b, lo0, hi0, cone_lo, cone_hi):
    """Forward cone (cone_lo/hi per step boundary k_a..k_b) of the nodes reachable from lo0..hi0 at step
    k_a through steps k_a..k_b-1, whose edges reach columns im_lo..im_hi (edge_span; a wider span only
    widens the cone). Returns the first step with no edge or an empty cone, or -1."""
    cone_lo[k_a] = lo0
    cone_hi[k_a] = hi0
    for k in range(k_a, k_b):
        if im_lo[k] < 0:
            return k
        lo = max(cone_lo[k] + d_off[k] - im_hi[k], win_lo[k + 1])
        hi = min(cone_hi[k] + d_off[k] - im_lo[k], win_hi[k + 1])
        if lo > hi:
            return k
        cone_lo[k + 1] = lo
        cone_hi[k + 1] = hi
    return -1


@njit(cache=True, nogil=True)
def _scratch():
    """Work arrays of _accumulate: one block of 4 extra edges."""
    return np.empty(4, np.float32), np.empty(4, np.float32), np.empty(4, np.int64)


@njit(cache=True, nogil=True)
def _accumulate(dst, cost, k, nx, xim, xcost, nxt, base0, n, ptr, idx, xph, xc, xb):
    """dst[t] = min(dst[t], min over the step's edges of cost + cost-to-go of the successor) for the n
    nodes from the one whose successor via column im sits at nxt[base0 - im]. Lattice edges (columns
    idx[ptr[k]: ptr[k + 1]]) four per pass over the nodes (one load/store of dst per four edges), then nx
    extra edges four per pass."""
    fin = idx[ptr[k]: ptr[k + 1]]
    m = fin.shape[0]
    q = 0
    while q < m:        # a short last group repeats its last edge (one pass instead of up to three)
        i0 = fin[q]
        i1 = fin[min(q + 1, m - 1)]
        i2 = fin[min(q + 2, m - 1)]
        i3 = fin[min(q + 3, m - 1)]
        c0 = cost[k, i0]
        c1 = cost[k, i1]
        c2 = cost[k, i2]
        c3 = cost[k, i3]
        s0 = nxt[base0 - i0: base0 - i0 + n]
        s1 = nxt[base0 - i1: base0 - i1 + n]
        s2 = nxt[base0 - i2: base0 - i2 + n]
        s3 = nxt[base0 - i3: base0 - i3 + n]
        for t in range(n):
            a = min(c0 + s0[t], c1 + s1[t])
            b = min(c2 + s2[t], c3 + s3[t])
            dst[t] = min(dst[t], min(a, b))
        q += 4
    # extra edges: successor position j + d - xim = (j + d - a) - phi, 0 < phi < 1, interpolated
    one = np.float32(1.0)
    x = 0
    while x < nx:
        g = min(4, nx - x)
        for u in range(4):
            xu = x + min(u, g - 1)      # a short group repeats its last edge (harmless for a min)
            a = int(math.floor(xim[k, xu]))
            xph[u] = np.float32(xim[k, xu] - a)
            xc[u] = np.float32(xcost[k, xu])
            xb[u] = base0 - a
        p0, p1, p2, p3 = xph[0], xph[1], xph[2], xph[3]
        q0, q1, q2, q3 = one - p0, one - p1, one - p2, one - p3
        e0, e1, e2, e3 = xc[0], xc[1], xc[2], xc[3]
        u0 = nxt[xb[0] - 1: xb[0] + n]
        u1 = nxt[xb[1] - 1: xb[1] + n]
        u2 = nxt[xb[2] - 1: xb[2] + n]
        u3 = nxt[xb[3] - 1: xb[3] + n]
        for t in range(n):
            v0 = e0 + q0 * u0[t + 1] + p0 * u0[t]
            v1 = e1 + q1 * u1[t + 1] + p1 * u1[t]
            v2 = e2 + q2 * u2[t + 1] + p2 * u2[t]
            v3 = e3 + q3 * u3[t + 1] + p3 * u3[t]
            dst[t] = min(dst[t], min(min(v0, v1), min(v2, v3)))
        x += 4


@njit(cache=True, nogil=True)
def _terminal(y, y_target, penalty):
    """Terminal cost (kg) of a final state at fractional node position y."""
    if y >= y_target - 1e-9:
        return 0.0
    return penalty * (y_target - y)


@njit(cache=True, nogil=True)
def _last_step(cost, xn, xim, xcost, d, lo_k, n, y_target, penalty, lo_K, hi_K, dst):
    """Cost-to-go of the last step's nodes against the exact terminal cost."""
    k = cost.shape[0] - 1
    n_m = cost.shape[1]
    nx = xn[k] if xn.shape[0] > k else 0
    for t in range(n):
        j = lo_k + t
        best = dst[t]
        for im in range(n_m):
            c = cost[k, im]
            if c < np.inf:
                y = j + d - im
                if lo_K <= y <= hi_K:
                    v = c + _terminal(y, y_target, penalty)
                    if v < best:
                        best = v
        for x in range(nx):
            y = j + d - xim[k, x]
            if lo_K - 1e-9 <= y <= hi_K + 1e-9:
                v = np.float32(xcost[k, x]) + _terminal(y, y_target, penalty)
                if v < best:
                    best = v
        dst[t] = best


@njit(cache=True, nogil=True)
def _reset(row, p, k, c0, cone_lo, cone_hi, d_off, im_lo, im_hi):
    """Set to +inf the part of row k that is ever read (its cone, two nodes either side, and every
    successor position step k - 1 can name if that step is in the cone, from c0 on); a narrow cone then
    costs little whatever the lattice's width."""
    a, b = cone_lo[k] - 2, cone_hi[k] + 3
    if k > c0:      # what step k - 1 reads: j + d_off - im (extra edges: and the node above)
        a = min(a, cone_lo[k - 1] + d_off[k - 1] - im_hi[k - 1] - 1)
        b = max(b, cone_hi[k - 1] + d_off[k - 1] - im_lo[k - 1] + 2)
    for x in range(max(p + a, 0), min(p + b, row.shape[0])):
        row[x] = np.inf


@njit(cache=True, nogil=True)
def sweep_rows(cost, cols, xn, xim, xcost, d_off, im_lo, im_hi, win_lo_K, win_hi_K, y_target, penalty, flat, ro,
               pk, rw, cone_lo, cone_hi, c0, k_lo, k_hi):
    """Backward min-plus sweep of rows k_hi - 1 .. k_lo (row k_hi must hold its values unless it is the
    last boundary K): row k, node j = min over the step's edges of cost + cost-to-go of the successor,
    +inf outside the cone (cone_lo/hi, defined from step c0 <= k_lo on)."""
    K = cost.shape[0]
    ptr, idx = cols
    xph, xc, xb = _scratch()
    for k in range(k_hi - 1, k_lo - 1, -1):
        lo_k = cone_lo[k]
        n = cone_hi[k] - lo_k + 1
        row = flat[ro[k]: ro[k] + rw[k]]
        _reset(row, pk[k], k, c0, cone_lo, cone_hi, d_off, im_lo, im_hi)
        dst = row[pk[k] + lo_k: pk[k] + lo_k + n]
        if k == K - 1:
            _last_step(cost, xn, xim, xcost, d_off[k], lo_k, n, y_target, penalty, win_lo_K, win_hi_K, dst)
        else:
            nxt = flat[ro[k + 1]: ro[k + 1] + rw[k + 1]]
            _accumulate(dst, cost, k, xn[k], xim, xcost, nxt, pk[k + 1] + lo_k + d_off[k], n, ptr, idx, xph, xc, xb)


@njit(cache=True, nogil=True)
def sweep_rows2(cost_h, cols_h, xn, xim, xcost, cost_e, cols_e, d_off, im_lo, im_hi, win_lo_K, win_hi_K, y_target,
                penalty, start, f_on, f_off, ro, pk, rw, cone_lo, cone_hi, c0, k_lo, k_hi, tmp):
    """`sweep_rows` with the engine state as a second layer: cost_h and the extra edges are engine-on
    edges (into f_on's rows, the cost-to-go with the engine running at the start of the step), cost_e the
    fuel-free ones (into f_off's); an engine-on edge from the off state costs `start` (kg) more.
    tmp: scratch of at least one row."""
    K = cost_h.shape[0]
    xph, xc, xb = _scratch()
    st = np.float32(start)
    for k in range(k_hi - 1, k_lo - 1, -1):
        lo_k = cone_lo[k]
        n = cone_hi[k] - lo_k + 1
        p = pk[k]
        ron = f_on[ro[k]: ro[k] + rw[k]]
        roff = f_off[ro[k]: ro[k] + rw[k]]
        _reset(ron, p, k, c0, cone_lo, cone_hi, d_off, im_lo, im_hi)
        _reset(roff, p, k, c0, cone_lo, cone_hi, d_off, im_lo, im_hi)
        a = ron[p + lo_k: p + lo_k + n]         # engine-on edges: into the on state
        b = tmp[:n]                             # fuel-free edges: into the off state
        for t in range(n):
            b[t] = np.inf
        if k == K - 1:
            _last_step(cost_h, xn, xim, xcost, d_off[k], lo_k, n, y_target, penalty, win_lo_K, win_hi_K, a)
            _last_step(cost_e, xn[:0], xim, xcost, d_off[k], lo_k, n, y_target, penalty, win_lo_K, win_hi_K, b)
        else:
            base0 = pk[k + 1] + lo_k + d_off[k]
            s = ro[k + 1]
            _accumulate(a, cost_h, k, xn[k], xim, xcost, f_on[s: s + rw[k + 1]], base0, n, cols_h[0], cols_h[1],
                        xph, xc, xb)
            _accumulate(b, cost_e, k, 0, xim, xcost, f_off[s: s + rw[k + 1]], base0, n, cols_e[0], cols_e[1],
                        xph, xc, xb)
        c = roff[p + lo_k: p + lo_k + n]
        for t in range(n):
            c[t] = min(a[t] + st, b[t])
            a[t] = min(a[t], b[t])


@njit(cache=True, nogil=True)
def _interp_row(row, pos):
    """Row value at fractional index pos (linear; +inf if a neighbour used is +inf)."""
    i = int(math.floor(pos + 1e-9))
    f = pos - i
    if f < 1e-9:
        return row[i]
    a = row[i]
    b = row[i + 1]
    if not (a < np.inf and b < np.inf):
        return np.inf
    return (1.0 - f) * a + f * b


@njit(cache=True, nogil=True)
def _value(c, pos, last, row, p, y_target, penalty, lo_K, hi_K):
    """Edge cost plus the cost-to-go of its fractional successor position (exact terminal at the end)."""
    if last:
        if lo_K - 1e-9 <= pos <= hi_K + 1e-9:
            return c + _terminal(pos, y_target, penalty)
        return np.inf
    return c + _interp_row(row, p + pos)


@njit(cache=True, nogil=True)
def follow_path(rows, lay, f_on, f_off, cone_lo, cone_hi, sub_lo, sub_hi, j0, z0, start, y_target, penalty, tmp,
                path, spread, window):
    """The optimal edges, forward from node position j0 (a node, or between two) against the cost-to-go of
    the last sweep.

    The state leaves the nodes after an extra edge; from there every edge lands between nodes and the
    cost-to-go is interpolated, as in standard DP; the last step meets the exact terminal cost. With
    engine states (cost_e has rows) cost and the extra edges are engine-on edges valued against f_on,
    cost_e the fuel-free ones against f_off, and an engine-on edge after an engine-off step costs `start`
    more; the engine starts off if z0 == 0. Rows not `stored` are swept again, from the next stored row
    back to the current step, over the cone of the current state only (sub_lo/hi), into seg_w-wide rows
    from seg_base (ro is updated; cone_lo/hi: the sweep's cone).
    path_im[k]: the lattice edge taken (or -1), path_x[k]: the extra edge taken (or -1), path_y[k]:
    fractional node position at each step boundary, path_on[k]: 1 engine-on edge, 0 fuel-free, -1 not
    known (one layer), path_v[k]: the cost-to-go at path_y[k] in the state the path is in (kg).
    Value window (for the execution at the measured demand): at each step boundary k < v_base.shape[0],
    the cost-to-go of both layers (one layer: the same) at the nodes v_base[k] + v_off[s] around the path,
    v_base[k] the node at or below the path; +inf outside the computed rows (cone, window, band). A
    re-swept row's cone starts `spread` nodes either side of the path's state (the first rows are as wide
    as the sweep's: see Lattice's spread).
    rows: the lattice's StepRows; lay: its RowLayout (lay.ro is changed: pass a copy); path: (path_im,
    path_x, path_y, path_on, path_v); window: (v_off, v_base, v_on_rows, v_off_rows), or NO_WINDOW.
    One numba kernel of ~110 lines: the step loop carries the state between nodes, the engine layer and
    the re-swept segment from one step to the next.
    Returns the first step with no finite edge, or -1.
    """
    cost, cols, xn, xim, xcost, cost_e, cols_e, im_lo, im_hi, d_off, win_lo, win_hi = rows
    ro, pk, rw, stored, seg_base, seg_w, _ = lay
    path_im, path_x, path_y, path_on, path_v = path
    v_off, v_base, v_on_rows, v_off_rows = window
    K = cost.shape[0]
    two = cost_e.shape[0] > 0
    y = float(j0)
    z = z0
    path_y[0] = y
    n_win = v_base.shape[0]
    for k in range(K):
        if stored[k] and k + 1 < K and not stored[k + 1]:
            kb = k + 1
            while not stored[kb]:
                kb += 1
            for i in range(k + 1, kb):
                ro[i] = seg_base + (i - k - 1) * seg_w
            w = spread if k < n_win else 0
            lo0 = max(int(math.floor(y - 1e-6)) - w, cone_lo[k])
            hi0 = min(int(math.ceil(y + 1e-6)) + w, cone_hi[k])
            cone_from(im_lo, im_hi, d_off, win_lo, win_hi, k, kb, lo0, hi0, sub_lo, sub_hi)
            if two:
                sweep_rows2(cost, cols, xn, xim, xcost, cost_e, cols_e, d_off, im_lo, im_hi, win_lo[K], win_hi[K],
                            y_target, penalty, start, f_on, f_off, ro, pk, rw, sub_lo, sub_hi, k, k + 1, kb, tmp)
            else:
                sweep_rows(cost, cols, xn, xim, xcost, d_off, im_lo, im_hi, win_lo[K], win_hi[K], y_target, penalty,
                           f_on, ro, pk, rw, sub_lo, sub_hi, k, k + 1, kb)
        here = (f_on if (z != 0 or not two) else f_off)[ro[k]: ro[k] + rw[k]]
        path_v[k] = _interp_row(here, pk[k] + y)
        if k < n_win:
            lo_c, hi_c = (cone_lo[k], cone_hi[k]) if stored[k] else (sub_lo[k], sub_hi[k])
            _sample_rows(f_on[ro[k]: ro[k] + rw[k]], f_off[ro[k]: ro[k] + rw[k]], pk[k], lo_c, hi_c, y, v_off,
                         v_base, v_on_rows, v_off_rows, k)
        d = d_off[k]
        last = k == K - 1
        row_on = f_on[ro[k + 1]: ro[k + 1] + rw[k + 1]]
        row_off = f_off[ro[k + 1]: ro[k + 1] + rw[k + 1]]
        p1 = pk[k + 1]
        extra_on = start if (two and z == 0) else 0.0
        best = np.inf
        bi = -1
        bx = -1
        bon = -1
        by = y
        # the finite columns of both layers in ascending order, engine-on first at equal columns (ties
        # go to the first edge found)
        a, a_end = cols[0][k], cols[0][k + 1]
        b, b_end = (cols_e[0][k], cols_e[0][k + 1]) if two else (0, 0)
        while a < a_end or b < b_end:
            if b >= b_end or (a < a_end and cols[1][a] <= cols_e[1][b]):
                im = cols[1][a]
                a += 1
                c = cost[k, im]
                if c < np.inf:
                    pos = y + d - im
                    v = _value(c + extra_on, pos, last, row_on, p1, y_target, penalty, win_lo[K], win_hi[K])
                    if v < best:
                        best, bi, bx, bon, by = v, im, -1, 1 if two else -1, pos
            else:
                im = cols_e[1][b]
                b += 1
                c = cost_e[k, im]
                if c < np.inf:
                    pos = y + d - im
                    v = _value(c, pos, last, row_off, p1, y_target, penalty, win_lo[K], win_hi[K])
                    if v < best:
                        best, bi, bx, bon, by = v, im, -1, 0, pos
        for x in range(xn[k]):
            pos = y + d - xim[k, x]
            v = _value(np.float32(xcost[k, x]) + extra_on, pos, last, row_on, p1, y_target, penalty, win_lo[K],
                       win_hi[K])
            if v < best:
                best, bi, bx, bon, by = v, -1, x, 1 if two else -1, pos
        path_im[k] = bi
        path_x[k] = bx
        path_on[k] = bon
        if two:
            z = bon
        y = by
        path_y[k + 1] = y
        if not best < np.inf:
            return k
    path_v[K] = 0.0
    if n_win > K:       # the terminal cost, exactly
        b = int(math.floor(y + 1e-9))
        v_base[K] = b
        for s in range(v_off.shape[0]):
            j = b + v_off[s]
            v = _terminal(j, y_target, penalty) if win_lo[K] <= j <= win_hi[K] else np.inf
            v_on_rows[K, s] = v
            v_off_rows[K, s] = v
    return -1


@njit(cache=True, nogil=True)
def _sample_rows(row_on, row_off, p, lo_c, hi_c, y, v_off, v_base, v_on_rows, v_off_rows, k):
    """The value window of boundary k: both layers' cost-to-go at the nodes floor(y) + v_off (computed
    nodes lo_c..hi_c only, +inf elsewhere)."""
    b = int(math.floor(y + 1e-9))
    v_base[k] = b
    for s in range(v_off.shape[0]):
        j = b + v_off[s]
        if lo_c <= j <= hi_c:
            v_on_rows[k, s] = row_on[p + j]
            v_off_rows[k, s] = row_off[p + j]
        else:
            v_on_rows[k, s] = np.inf
            v_off_rows[k, s] = np.inf


def row_layout(cone_lo: np.ndarray, cone_hi: np.ndarray, d_off: np.ndarray, im_lo: np.ndarray, im_hi: np.ndarray,
               budget: int):
    """Where each row of the cost-to-go lives in a flat buffer, for a cone, the steps' edge spans and a
    budget (floats per layer).

    Returns a RowLayout: row k at flat[ro[k]: ro[k] + rw[k]], node j at index pk[k] + j; stored[k]: the
    row is kept after the sweep (the others share two rolling rows during the sweep and are swept again
    by follow_path into seg_w-wide rows from seg_base); size: floats in all.
    Row K is never read (the last step meets the exact terminal cost).
    """
    K = d_off.shape[0]
    rlo = cone_lo[:K] - 2
    rhi = cone_hi[:K] + 3
    if K > 1:
        rlo[1:] = np.minimum(rlo[1:], cone_lo[:K - 1] + d_off[:K - 1] - im_hi[:K - 1] - 1)
        rhi[1:] = np.maximum(rhi[1:], cone_hi[:K - 1] + d_off[:K - 1] - im_lo[:K - 1] + 2)
    rw = np.zeros(K + 1, np.int64)
    pk = np.zeros(K + 1, np.int64)
    rw[:K] = rhi - rlo + 2 * PAD_EXTRA
    pk[:K] = PAD_EXTRA - rlo
    total = int(rw.sum())
    seg_w = int(rw.max())
    # every M-th row kept: checkpoints ~ total / M, the rows between two of them ~ M * seg_w
    every = 1 if total <= budget else min(max(K, 1), math.ceil(total / max(budget - 2 * seg_w, seg_w)))
    stored = np.zeros(K + 1, np.bool_)
    stored[::every] = True
    stored[K] = True
    ro = np.zeros(K + 1, np.int64)
    keep = np.flatnonzero(stored[:K])
    ro[keep] = np.concatenate([[0], np.cumsum(rw[keep])[:-1]])
    seg_base = int(rw[keep].sum())
    if every > 1:
        rolling = np.flatnonzero(~stored[:K])
        ro[rolling] = seg_base + (rolling % 2) * seg_w
    size = seg_base + (max(2, every - 1) * seg_w if every > 1 else 0)
    return RowLayout(ro, pk, rw, stored, seg_base, seg_w, size)


class Lattice:
    """One lattice shortest-path problem: sweep() the cost-to-go, then follow() the path forward.

    The arrays are those of the module docstring; j0: start node position (fractional: a state between two
    nodes, valued by interpolation as after an extra edge), z0: engine state before the first step
    (1 on); start: kg per engine start (with cost_e rows); budget_bytes: memory for the stored rows;
    alloc(n, layer): a float32 buffer of at least n values for layer 0 or 1 (reused across solves);
    span: (im_lo, im_hi) from edge_span if known (a superset is fine: edges may since have been dropped);
    cols: (finite_columns(cost), finite_columns(cost_e)) if known (supersets are fine, as for span).
    spread: nodes either side of the start whose cost-to-go is computed too (the cone starts that wide),
    so that the value window (follow_path) holds states the measured SOC may reach off the path; the
    path and its values are the same for any spread (a node's cost-to-go reads only its successors).
    """

    def __init__(self, cost, xn, xim, xcost, cost_e, d_off, win_lo, win_hi, j0, z0=0, start=0.0,
                 budget_bytes=COST_TO_GO_BYTES, alloc=None, span=None, cols=None, spread=0):
        self.cost, self.xn, self.xim, self.xcost, self.cost_e = cost, xn, xim, xcost, cost_e
        self.im_lo, self.im_hi = span if span is not None else edge_span(cost, cost_e, xn, xim)
        self.cols, self.cols_e = cols if cols is not None else (finite_columns(cost), finite_columns(cost_e))
        self.d_off, self.win_lo, self.win_hi = d_off, win_lo, win_hi
        self.y0, self.z0, self.start = float(j0), int(z0), float(start)
        self.j0 = math.floor(self.y0 + 1e-9)             # the node at or below the start, and the one above
        self.j1 = self.j0 if self.y0 - self.j0 < 1e-9 else self.j0 + 1
        self.two = cost_e.shape[0] > 0
        self.spread = int(spread)
        self.budget = int(budget_bytes / (4 * (2 if self.two else 1)))
        self._alloc = alloc or (lambda n, layer: np.empty(n, np.float32))
        K = cost.shape[0]
        self.K = K
        self.cone_lo = np.empty(K + 1, np.int64)
        self.cone_hi = np.empty(K + 1, np.int64)
        self.sub_lo = np.empty(K + 1, np.int64)        # follow_path's cones of the re-swept rows
        self.sub_hi = np.empty(K + 1, np.int64)
        self.layout = None
        self.stored_rows = 0

    def sweep(self, y_target: float, penalty: float):
        """Cost-to-go of every stored row for the target node position y_target (penalty kg per node
        short; +inf: a hard constraint). Returns (cost-to-go at the start, kg; the first step whose
        cone is empty, or -1)."""
        K = self.K
        lo0 = max(self.j0 - self.spread, min(int(self.win_lo[0]), self.j0))
        hi0 = min(self.j1 + self.spread, max(int(self.win_hi[0]), self.j1))
        k_bad = cone_from(self.im_lo, self.im_hi, self.d_off, self.win_lo, self.win_hi, 0, K, lo0, hi0,
                          self.cone_lo, self.cone_hi)
        if k_bad >= 0:
            return np.inf, k_bad
        self.layout = lay = row_layout(self.cone_lo, self.cone_hi, self.d_off, self.im_lo, self.im_hi, self.budget)
        ro, pk, rw, stored, seg_w, size = lay.ro, lay.pk, lay.rw, lay.stored, lay.seg_w, lay.size
        self.stored_rows = int(stored[:K].sum())
        self.f_on = self._alloc(size, 0)
        self.f_off = self._alloc(size, 1) if self.two else self.f_on
        self.tmp = np.empty(seg_w, np.float32)
        lo_K, hi_K = self.win_lo[K], self.win_hi[K]
        if self.two:
            sweep_rows2(self.cost, self.cols, self.xn, self.xim, self.xcost, self.cost_e, self.cols_e, self.d_off,
                        self.im_lo, self.im_hi, lo_K, hi_K, y_target, penalty, self.start, self.f_on, self.f_off, ro,
                        pk, rw, self.cone_lo, self.cone_hi, 0, 0, K, self.tmp)
        else:
            sweep_rows(self.cost, self.cols, self.xn, self.xim, self.xcost, self.d_off, self.im_lo, self.im_hi, lo_K,
                       hi_K, y_target, penalty, self.f_on, ro, pk, rw, self.cone_lo, self.cone_hi, 0, 0, K)
        f = self.f_on if (self.z0 or not self.two) else self.f_off
        return float(_interp_row(f[ro[0]: ro[0] + rw[0]], pk[0] + self.y0)), -1

    def rows(self) -> StepRows:
        """The lattice's per-step arrays (its edge costs as they are now)."""
        return StepRows(self.cost, self.cols, self.xn, self.xim, self.xcost, self.cost_e, self.cols_e, self.im_lo,
                        self.im_hi, self.d_off, self.win_lo, self.win_hi)

    def follow(self, y_target: float, penalty: float, path_im, path_x, path_y, path_on, path_v, window=None) -> int:
        """The path against the last sweep (same target and penalty; see follow_path for the arrays;
        window: (v_off, v_base, v_on_rows, v_off_rows), the value window to fill, or None).
        Returns the first step with no finite edge, or -1."""
        return follow_path(self.rows(), self.layout.after(0), self.f_on, self.f_off, self.cone_lo, self.cone_hi,
                           self.sub_lo, self.sub_hi, self.y0, self.z0, self.start, y_target, penalty, self.tmp,
                           (path_im, path_x, path_y, path_on, path_v), self.spread, window or NO_WINDOW)


def path_losses(path_v: np.ndarray, fuel: np.ndarray, loss: np.ndarray, path_on=None, z0: int = 0,
                start: float = 0.0) -> None:
    """Per step, how much the realised path lost against the cost-to-go (kg): fuel of the step (and its
    engine start, with engine states: path_on given) plus the cost-to-go after it, minus the cost-to-go
    before it (0 for an exact forward pass, and where either is +inf). path_v from follow_path."""
    c = fuel.copy()
    if path_on is not None:
        prev_on = np.concatenate([[z0], path_on[:-1]])
        c = c + np.where((path_on == 1) & (prev_on == 0), start, 0.0)
    before, after = path_v[:-1], path_v[1:]
    ok = np.isfinite(before) & np.isfinite(after)
    loss[:] = np.where(ok, c + np.where(ok, after, 0.0) - np.where(ok, before, 0.0), 0.0)


class NeedsSweep(Exception):
    """A path on a kept cost-to-go that cannot stand without a new sweep (an edge to correct or drop)."""


class LatticeView:
    """Rows i.. of a Lattice swept before, to follow again from node position y0 (fractional: between two
    nodes, valued by interpolation): a replan that reuses the cost-to-go of an earlier solve.

    The cost-to-go of a step depends only on the edges from there on, the target and the lattice's nodes,
    not on where the earlier solve started: on the same lattice, rows i.. of its sweep are the cost-to-go
    of the rest of the trip, and following them from y0 gives the path a sweep of the same rows would.
    Anything that needs the rows swept again (corrected or dropped edges, another target) raises
    NeedsSweep. The view holds the lattice's buffers: valid while nobody else sweeps into them.
    """

    def __init__(self, lattice: Lattice, i: int, y0: float, z0: int):
        self.base, self.i, self.y0, self.z0 = lattice, int(i), float(y0), int(z0)
        self.K = lattice.K - self.i
        self.cone_lo, self.cone_hi = lattice.cone_lo[self.i:], lattice.cone_hi[self.i:]
        self.stored_rows = self.K

    def sweep(self, y_target: float, penalty: float):
        raise NeedsSweep("the kept cost-to-go would have to be swept again")

    def follow(self, y_target: float, penalty: float, path_im, path_x, path_y, path_on, path_v, window=None) -> int:
        """As Lattice.follow, on rows i.. from y0."""
        lat, i = self.base, self.i
        return follow_path(lat.rows().after(i), lat.layout.after(i), lat.f_on, lat.f_off, lat.cone_lo[i:],
                           lat.cone_hi[i:], lat.sub_lo[i:], lat.sub_hi[i:], self.y0, self.z0, lat.start, y_target,
                           penalty, lat.tmp, (path_im, path_x, path_y, path_on, path_v), lat.spread,
                           window or NO_WINDOW)

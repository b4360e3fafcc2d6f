"""LT-DP edges: the battery-energy changes and fuel of every step of a route, evaluated exactly at the
step's own wheel power and speed (paper eq. 30-33, no rounding of P or v).

- the fuel-free (electric) edges are evaluated exactly, one motor evaluation per gear, and the best of
  them sets the step's lattice offset E_shift (eq. 25), so that it lies exactly on the lattice;
- the engine-on edges on the lattice nodes are evaluated exactly too, in the gears that the tables name
  around the step (eq. 35-36: the table's entries at the two neighbouring power and speed rows and dE
  columns), one walk along the nodes per gear;
- the engine at each kink of its fuel map and at full load, where the best split at a given battery
  energy price lies, are extra edges between the nodes; a step keeps only the edges on the lower convex
  hull of its (dE, fuel) points.

Ties: a fuel-free braking edge that leaves more than the most regeneration to the friction brakes costs
`eps` (the solver's FRICTION_TIE_BREAK) per joule not recovered, so that at equal fuel the plan
regenerates. The lattice these edges live on is `lattice.py`'s; the solver (`solver.py`) sweeps it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.vehicle.model import (
    ac_power_for_battery,
    battery_internal_power,
    battery_terminal_power,
    engine_fuel_row,
    engine_torque_max,
    gearbox_input_torque,
    inverter_dc_power,
    motor_nodes,
    nodes_eval,
    nominal_battery,
    regen_max_power,
    shaft_speed,
    split_start,
    split_walk,
)
from ems_dp.vehicle.params import INF

# nodes: a position within NODE_EPS of a node is on it (float round-off of E / de)
NODE_EPS = 1e-9
ALL_GEARS = -1      # an `allow` mask with every bit set: any gear


def lattice_offsets(shift: np.ndarray, e0: float, de: float) -> np.ndarray:
    """Position of the moving lattice at each step boundary (in nodes, before the integer part is taken)
    for a lattice with a node at battery energy e0 (J) at the first boundary: node n of boundary k is at
    (n + floor(q[k])) de + (q[k] - floor(q[k])) de, up to the solver's fixed base. shift: E_shift of each
    step (J); the cumulative form keeps rounding from accumulating."""
    return e0 / de - math.floor(e0 / de) - np.concatenate([[0.0], np.cumsum(shift / de)])


@njit(cache=True, nogil=True)
def _gear_mask(gear, ir, fr, ip, fp, iv, fv, x):
    """Bit mask (bit g-1 for gear g) of the table's gears around air-density rows ir (ir + 1 if fr > 0),
    power rows ip (ip + 1 if fp > 0), speed rows iv (iv + 1 if fv > 0) and the columns next to fractional
    column x."""
    n_m = gear.shape[3]
    ix = int(math.floor(x))
    mask = 0
    for a in range(2 if fr > 0.0 else 1):
        for r in range(2 if fp > 0.0 else 1):
            for q in range(2 if fv > 0.0 else 1):
                for c in range(2):
                    j = ix + c
                    if 0 <= j < n_m:
                        g = gear[ir + a, ip + r, iv + q, j]
                        if g > 0:
                            mask |= 1 << (g - 1)
    return mask


@njit(cache=True, nogil=True)
def table_column(pb, x, dt, de_step, m_min, p, b):
    """Fractional dE column of the tables (built with `nominal_battery`) for internal battery power pb (W)
    of battery b, whose own column is x: the column of the same terminal power, so that the tables name
    the gears of the same electric operating point whatever the state (x itself with the constant
    battery)."""
    if p.bat_model == 0:
        return x
    q = battery_internal_power(battery_terminal_power(pb, b), p, nominal_battery(p))
    return q * dt / de_step - m_min if q < INF else x


def air_density_rows(rho_axis: np.ndarray, rho: np.ndarray):
    """Table rows (ir, fr) around each step's air density rho (kg/m^3) on the falling axis rho_axis: rows ir,
    ir + 1 with weight fr towards ir + 1. Beyond the axis the nearest row (the gears named there; every edge
    is still evaluated at the step's own density)."""
    n = len(rho_axis)
    if n == 1:
        return np.zeros(len(rho), np.int64), np.zeros(len(rho))
    x = np.interp(-np.asarray(rho, float), -rho_axis, np.arange(n, dtype=float))   # (interp clamps)
    ir = np.minimum(np.floor(x).astype(np.int64), n - 2)
    fr = x - ir
    fr[fr < 1e-12] = 0.0
    return ir, fr


@njit(cache=True, nogil=True)
def _hull_prune(k, row, im_end, xn, xim, xcost, xgear, xte, xtm, hx, hc, hid, st):
    """Keep only the engine-on edges (lattice nodes before im_end, and extra edges) on the lower convex
    hull of the step's (dE, fuel) points, the best fuel-free edge (node im_end) ending it.

    Against a cost-to-go that is linear between two hull points no point above the hull is strictly
    better than both; the cost-to-go is close to linear over a step's range of dE, so the points above
    the hull are (almost) never chosen, and dropping them makes the sweep several times cheaper. Keeping
    the points within 10 mg of the hull as well changes fuel by < 0.02 % (UDDS, Vail, WLTC, HWFET).
    hx, hc, hid, st: scratch of length >= n_m + MX.
    """
    n_m = row.shape[0]
    nx = xn[k]
    last = min(im_end, n_m - 1)
    # merge lattice nodes and extras by position (extras sorted first: a handful, insertion sort)
    for i in range(1, nx):
        j = i
        while j > 0 and xim[k, j - 1] > xim[k, j]:
            for arr in (xim, xcost, xte, xtm):
                tmp = arr[k, j - 1]
                arr[k, j - 1] = arr[k, j]
                arr[k, j] = tmp
            tg = xgear[k, j - 1]
            xgear[k, j - 1] = xgear[k, j]
            xgear[k, j] = tg
            j -= 1
    n = 0
    ix = 0
    for im in range(last + 1):
        while ix < nx and xim[k, ix] < im:
            hx[n] = xim[k, ix]
            hc[n] = xcost[k, ix]
            hid[n] = -1 - ix
            n += 1
            ix += 1
        if row[im] < INF:
            hx[n] = im
            hc[n] = row[im]
            hid[n] = im
            n += 1
    while ix < nx:
        hx[n] = xim[k, ix]
        hc[n] = xcost[k, ix]
        hid[n] = -1 - ix
        n += 1
        ix += 1
    if n < 3:
        return
    # monotone chain: st holds indices into the merged points
    m = 0
    for i in range(n):
        while m >= 2:
            a = st[m - 2]
            b = st[m - 1]
            if (hx[b] - hx[a]) * (hc[i] - hc[a]) - (hc[b] - hc[a]) * (hx[i] - hx[a]) <= 0.0:
                m -= 1
            else:
                break
        st[m] = i
        m += 1
    # drop the points off the hull
    h = 0
    nxk = 0
    for i in range(n):
        on = h < m and st[h] == i
        if on:
            h += 1
        j = hid[i]
        if j >= 0:
            if not on and j < im_end:
                row[j] = INF
        elif on:
            x = -1 - j
            xim[k, nxk] = xim[k, x]
            xcost[k, nxk] = xcost[k, x]
            xgear[k, nxk] = xgear[k, x]
            xte[k, nxk] = xte[k, x]
            xtm[k, nxk] = xtm[k, x]
            nxk += 1
    xn[k] = nxk


@njit(cache=True, nogil=True)
def step_edges(power, speed, stopped, rho, irho, frho, ip, fp, iv, fv, gear, allow, m_min, de_step, dt, p, bat, eps,
               cost, cost_e, shift, xn, xim, xcost, xgear, xte, xtm):
    """Edge costs (kg, +inf = none), lattice offsets E_shift (J) and extra edges of every step (see the
    module doc). Node im of step k stands for dE = (m_min + im) * de_step + shift[k]. rho: the step's air
    density (kg/m^3), irho / frho its table rows (air_density_rows). bat[k]: step k's battery (`battery_at`
    as an array row: V, ohm, ohm). allow[k]: bit mask of the gears step k may use (bit g - 1 for gear g;
    ALL_GEARS: any, the tables name the engine-on ones; fewer: exactly those, the tables not asked).

    If cost_e has rows (engine states, see lattice.sweep_rows2), the fuel-free edges go to cost_e and cost
    holds the engine-on edges only, over the whole dE range: with a cost per start, running the engine
    at a dE a fuel-free edge also reaches can pay (it saves the next start).

    One numba kernel of ~200 lines: per step and gear it shares the scratch rows allocated at its top
    (the torque kinks, the engine row, the hybrid points) with the per-node loops; split into calls,
    the inner loops would pass them around at every node of every step."""
    K, n_m = cost.shape
    two = cost_e.shape[0] > 0
    MX = xim.shape[1]
    n_g = p.ratios.shape[0]
    n_t = p.mot_t.shape[0]
    n_e = p.eng_t.shape[0]
    n_kink = p.eng_kinks.shape[0]
    tk = np.empty((n_g, 2 * n_t - 1))
    pk = np.empty((n_g, 2 * n_t - 1))
    tmax_g = np.empty(n_g)
    treq_g = np.empty(n_g)
    lo_g = np.empty(n_g)
    hi_g = np.empty(n_g)
    frow = np.empty((n_g, n_e))
    hyb_g = np.zeros(n_g, np.bool_)
    mrow = np.zeros(n_m, np.int64)
    pac = np.empty(n_m)
    temax_g = np.empty(n_g)
    hi_t = np.empty(n_g)
    tmin_g = np.empty(n_g)
    pmin_g = np.empty(n_g)
    jm_g = np.empty(n_g, np.int64)
    je_g = np.empty(n_g, np.int64)
    hx = np.empty(n_m + MX)
    hc = np.empty(n_m + MX)
    hid = np.empty(n_m + MX, np.int64)
    st = np.empty(n_m + MX, np.int64)
    for k in range(K):
        b = (bat[k, 0], bat[k, 1], bat[k, 2])
        p_ac_lim = ac_power_for_battery(p.p_batt_min, p, b)
        row = cost[k]
        free = cost_e[k] if two else row
        for im in range(n_m):
            row[im] = np.inf
            free[im] = np.inf
        xn[k] = 0
        if stopped[k]:
            shift[k] = 0.0
            free[-m_min] = 0.0
            continue
        P = power[k]
        v = speed[k]
        # fuel-free edges per gear (clutch open), exactly at this step's power and speed
        ref = np.nan
        forced = allow[k] & ((1 << n_g) - 1) != (1 << n_g) - 1
        for g in range(n_g):
            if not (allow[k] >> g) & 1:
                lo_g[g] = np.nan
                hi_g[g] = np.nan
                tmax_g[g] = -1.0
                continue
            ratio = p.ratios[g]
            w = shaft_speed(v, ratio, p.r_wheel)
            t_req = gearbox_input_torque(P / v * p.r_wheel, g, w, p)
            treq_g[g] = t_req
            tmax = motor_nodes(w, p, tk[g], pk[g])
            tmax_g[g] = tmax
            lo = np.nan
            hi = np.nan
            if tmax >= 0.0:
                if t_req >= 0.0:
                    if t_req <= tmax:
                        pb = battery_internal_power(inverter_dc_power(nodes_eval(t_req, tk[g], pk[g]), p.eta_inv), p, b)
                        if pb < INF:
                            lo = pb * dt
                            hi = lo
                else:
                    pb = battery_internal_power(inverter_dc_power(regen_max_power(t_req, tmax, p, b, tk[g], pk[g]),
                                                                  p.eta_inv), p, b)
                    pb0 = battery_internal_power(inverter_dc_power(nodes_eval(0.0, tk[g], pk[g]), p.eta_inv), p, b)
                    if pb < INF and pb0 < INF:
                        lo = pb * dt
                        hi = pb0 * dt
            lo_g[g] = lo
            hi_g[g] = hi
            if lo == lo and (ref != ref or lo < ref):
                ref = lo
        s = 0.0
        im_end = n_m
        if ref == ref:
            s = ref - np.round(ref / de_step) * de_step
            im_end = int(np.round((ref - s) / de_step)) - m_min
            for g in range(n_g):
                if lo_g[g] != lo_g[g]:
                    continue
                n_lo = int(math.ceil((lo_g[g] - s) / de_step - NODE_EPS))
                n_hi = int(math.floor((hi_g[g] - s) / de_step + NODE_EPS))
                for n in range(max(n_lo, m_min), min(n_hi, m_min + n_m - 1) + 1):
                    c = eps * (n * de_step + s - ref)
                    if c < free[n - m_min]:
                        free[n - m_min] = c
        shift[k] = s
        h_end = n_m if two else min(im_end, n_m)      # engine-on edges on nodes before h_end
        # engine-on edges below the best fuel-free one (more discharge and more fuel is dominated), in
        # the table's gears around this step, evaluated exactly: first which gears at which node, then
        # one walk along the nodes per gear
        used = 0
        for im in range(h_end):
            mrow[im] = 0
            pb = ((m_min + im) * de_step + s) / dt
            if pb > p.p_batt_max or pb < p.p_batt_min:
                continue
            if forced:
                mask = allow[k]
            else:
                mask = _gear_mask(gear, irho[k], frho[k], ip[k], fp[k], iv[k], fv[k],
                                  table_column(pb, im + s / de_step, dt, de_step, m_min, p, b))
            if mask != 0:
                mrow[im] = mask
                used |= mask
                pac[im] = ac_power_for_battery(pb, p, b)
        # engine-on gears at this speed: limits, motor branch and engine fuel row
        # (only in the gears the table names for this step and their neighbours: another gear's
        # kinks do not reach the hull)
        named = used
        used |= (used << 1) | (used >> 1)
        used &= allow[k]
        for g in range(n_g):
            hyb_g[g] = False
            if tmax_g[g] < 0.0 or not (used >> g) & 1:
                continue
            w = shaft_speed(v, p.ratios[g], p.r_wheel)
            te_max = engine_torque_max(w, rho[k], p)
            if te_max < 0.0:
                continue
            lo = max(treq_g[g] - te_max, -tmax_g[g])
            hi = min(treq_g[g], tmax_g[g])
            if lo > hi:
                continue
            hyb_g[g] = True
            temax_g[g] = te_max
            hi_t[g] = hi
            engine_fuel_row(w, p, frow[g])
            jm_g[g], tmin_g[g], pmin_g[g] = split_start(lo, hi, tk[g], pk[g])
            je_g[g] = n_e - 2
        for g in range(n_g):
            if not (named >> g) & 1 or not hyb_g[g]:
                continue
            jm = jm_g[g]
            je = je_g[g]
            tkg = tk[g]
            pkg = pk[g]
            frg = frow[g]
            t_req = treq_g[g]
            hi = hi_t[g]
            t_min = tmin_g[g]
            p_min = pmin_g[g]
            for im in range(h_end):
                if not (mrow[im] >> g) & 1:
                    continue
                fr, _, _, jm, je = split_walk(pac[im], t_req, hi, t_min, p_min, tkg, pkg, frg, p.eng_t, jm, je)
                if fr * dt < row[im]:
                    row[im] = fr * dt
        # extra edges: the engine at each kink of its fuel map and at full load, evaluated exactly (the
        # best split at a given battery-energy price lies at one of them, between lattice nodes)
        for g in range(n_g):
            if not hyb_g[g]:
                continue
            te_max = temax_g[g]
            t_req = treq_g[g]
            tkg = tk[g]
            pkg = pk[g]
            fr_g = frow[g]
            jn = tkg.shape[0] - 2   # node segment of tm, walked down as te rises (tm = t_req - te falls)
            for c in range(n_kink + 1):
                if c < n_kink:
                    col = p.eng_kinks[c]
                    te = p.eng_t[col]
                    if te >= te_max:
                        continue
                    f = fr_g[col] * dt
                else:
                    te = te_max
                    j = 0
                    while j < n_e - 2 and p.eng_t[j + 1] < te:
                        j += 1
                    f = (fr_g[j] + (te - p.eng_t[j]) / (p.eng_t[j + 1] - p.eng_t[j]) * (fr_g[j + 1] - fr_g[j])) * dt
                tm = t_req - te
                if tm > tmax_g[g]:
                    continue
                if tm < -tmax_g[g]:
                    break
                while jn > 0 and tkg[jn] > tm:
                    jn -= 1
                p_ac = pkg[jn] + (tm - tkg[jn]) / (tkg[jn + 1] - tkg[jn]) * (pkg[jn + 1] - pkg[jn])
                if p_ac < p_ac_lim:
                    break
                pb = battery_internal_power(inverter_dc_power(p_ac, p.eta_inv), p, b)
                if not pb < INF:
                    continue
                de = pb * dt
                x = (de - s) / de_step - m_min
                if x < 0.0 or x >= min(h_end, n_m - 1):
                    continue   # beyond the table's range, or at/above the best fuel-free edge
                a = int(math.floor(x))
                phi = x - a
                if phi < 1e-6 or phi > 1.0 - 1e-6:
                    j = a if phi < 0.5 else a + 1
                    if f < row[j]:
                        row[j] = f   # on a node: an ordinary edge (realised exactly later)
                    continue
                if xn[k] >= MX:
                    continue
                i = xn[k]
                xim[k, i] = x
                xcost[k, i] = f
                xgear[k, i] = g + 1
                xte[k, i] = te
                xtm[k, i] = tm
                xn[k] = i + 1
        _hull_prune(k, row, h_end, xn, xim, xcost, xgear, xte, xtm, hx, hc, hid, st)


@dataclass
class LatticeEdges:
    """The edges of every step of a route (see `LookupDP.edges`)."""

    cost: np.ndarray     # kg [K, n_m], float32: lattice edge im of step k has dE (m_min + im) de + shift[k]
    cost_e: np.ndarray   # kg [K or 0, n_m]: with engine states, the fuel-free edges (cost: engine-on ones)
    shift: np.ndarray    # J [K]
    xn: np.ndarray       # [K] number of extra (off-lattice) edges
    xim: np.ndarray      # [K, MX] their fractional column index
    xcost: np.ndarray    # kg [K, MX]
    xgear: np.ndarray    # [K, MX]
    xte: np.ndarray      # N m [K, MX]
    xtm: np.ndarray      # N m [K, MX]
    rho: np.ndarray      # kg/m^3, air density of each step (the engine's full load)
    irho: np.ndarray     # table air-density row of each step (and irho + 1 with weight frho)
    frho: np.ndarray
    ip: np.ndarray       # table power row of each step (and ip + 1 with weight fp)
    fp: np.ndarray
    iv: np.ndarray       # table speed row (and iv + 1 with weight fv)
    fv: np.ndarray
    power: np.ndarray    # W planned for (the demand, or its best-effort limit)
    speed: np.ndarray    # m/s planned for
    flags: np.ndarray    # FLAG_* per step
    im_lo: np.ndarray    # lowest column an edge of the step reaches (-1: none), see lattice.edge_span
    im_hi: np.ndarray    # highest
    col_ptr: np.ndarray  # [K + 1] the columns of cost that are finite, see lattice.finite_columns (k0 of a
    col_idx: np.ndarray  # slice: col_ptr[k0:], col_idx whole)
    col_ptr_e: np.ndarray    # the same for cost_e
    col_idx_e: np.ndarray
    bat: np.ndarray      # [K, 3] the battery each step's edges were evaluated with (model.battery_at: V, ohm, ohm)
    allow: np.ndarray    # int64 [K], the gears each step may use (step_edges; ALL_GEARS: any)
    price: np.ndarray    # kg/J [K], added per J of dE to the sweep's costs (the battery over the SOC; else 0)
    xcost_sweep: np.ndarray  # kg [K, MX], the extra edges' costs as the sweep takes them (xcost + price dE)

    owned = False        # whether cost and cost_e are this object's own (a solve corrects them on copies)
    origin = None        # the route's edges these are a slice of (None: they are the route's)
    k0 = 0               # and the step of the route where they start

    def slice(self, k0: int) -> "LatticeEdges":
        """The edges of steps k0.. (views; the lattice is re-anchored by whoever solves them)."""
        s = LatticeEdges(**{f.name: getattr(self, f.name)[k0:] if f.name not in _WHOLE else getattr(self, f.name)
                            for f in dataclasses.fields(self)})
        s.origin, s.k0 = self.origin if self.origin is not None else self, self.k0 + k0
        return s

    def view(self) -> "LatticeEdges":
        """A new object on the same arrays, not owned (a solve that corrects costs copies them first)."""
        s = dataclasses.replace(self)
        s.origin, s.k0 = self.origin if self.origin is not None else self, self.k0
        return s

    @property
    def cols(self):
        """(finite columns of cost, of cost_e) as Lattice takes them."""
        return (self.col_ptr, self.col_idx), (self.col_ptr_e, self.col_idx_e)


_WHOLE = ("col_idx", "col_idx_e")     # LatticeEdges fields a slice keeps whole

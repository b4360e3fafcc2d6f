"""LT-DP's gear sequence under a cost per gear shift and a minimum dwell (solvers/gear_state.py).

The lattice sweep gives each edge the gear of its least fuel (the tables' gear), which is exact while
shifts are free. With a shift cost the gear is a state; carrying it through the lattice would multiply
the sweep by its layers (G x D + 1). Instead LT-DP alternates between the two halves of the problem:
- gears along a path: each step's cost in gear g is the least, over the step's edges held to that gear
  (edges.step_edges with `allow`), of the edge's fuel plus the path's cost-to-go after it (the plan's
  value window, from the path's state); a DP over the gear state (gear_state.gear_sequence) picks the
  sequence with its shifts and dwell;
- the path given the gears: the lattice solved again with every step held to its gear (exact: the
  tables are not asked, each gear's edges are evaluated at the step's own power and speed).
It is a decomposition, not the joint optimum; the standard DP with the gear as a state is the reference
it is measured against (README, Physics).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ems_dp.plan import Plan
from ems_dp.solvers.gear_state import dwell_steps, early_shifts, next_age, shift_allowed, step_gears
from ems_dp.solvers.ltdp.edges import ALL_GEARS
from ems_dp.vehicle.demand import Demand
from ems_dp.vehicle.params import INF, Params

GEAR_BAND = 150e3       # J either side of the path within which the gears are chosen (0.01 SOC of 4 kWh)
SHORTFALL_PENALTY = 100.0   # kg per node the band's end is short of the target



@njit(cache=True, nogil=True)
def _interp(row, x):
    """row at fractional index x (linear; +inf outside it or next to an +inf node)."""
    n = row.shape[0]
    if x < -1e-9 or x > n - 1 + 1e-9:
        return INF
    i = min(max(int(math.floor(x + 1e-9)), 0), n - 1)
    f = x - i
    if f < 1e-9 or i == n - 1:
        return row[i]
    a, b = row[i], row[i + 1]
    if not (a < INF and b < INF):
        return INF
    return (1.0 - f) * a + f * b


@njit(cache=True, nogil=True)
def pack_edges(cost, cost_e, shift, xn, xim, xcost, m_min, de_step, g, out_de, out_c, out_n):
    """Gear g's edges of every step as lists of (dE J, fuel kg): the lattice's finite columns (the lesser of
    an engine-on and a fuel-free edge where both exist) and the extra edges."""
    K, n_m = cost.shape
    two = cost_e.shape[0] > 0
    for k in range(K):
        n = 0
        for im in range(n_m):
            c = cost[k, im]
            if two:
                c = min(c, cost_e[k, im])
            if c < INF:
                out_de[g, k, n] = (m_min + im) * de_step + shift[k]
                out_c[g, k, n] = c
                n += 1
        for u in range(xn[k]):
            out_de[g, k, n] = (m_min + xim[k, u]) * de_step + shift[k]
            out_c[g, k, n] = xcost[k, u]
            n += 1
        out_n[g, k] = n


@njit(cache=True, nogil=True)
def band_gears(e_de, e_c, e_n, stopped, center, e_min, e_max, target, de, B, penalty, shift, d, feas, last_gear,
               out):
    """Gears of the least fuel with each shift's charge under the dwell (gear_state's rules) by a DP over
    the battery energy within +-B nodes of `center` (J per step boundary, de apart) and the gear state:
    gear g's edges of step k are e_de / e_c[g, k, :e_n[g, k]] (pack_edges), a successor between nodes is
    valued by interpolation, the end short of `target` costs `penalty` kg per node. Fills out (gear per
    step, 0 at standstill) from the state at center[0]; returns the least cost (+inf: none)."""
    G, K = e_de.shape[0], stopped.shape[0]
    N = 2 * B + 1
    L = G * d + 1
    none = L - 1
    J = np.empty((K + 1, L, N))
    for j in range(N):
        e = center[K] + (j - B) * de
        v = penalty * max(target - e, 0.0) / de if e_min - 1e-6 <= e <= e_max + 1e-6 else INF
        for s in range(L):
            J[K, s, j] = v
    A = np.empty((G, d, N))
    m1, m2, mn = np.empty(N), np.empty(N), np.empty(N)
    arg = np.empty(N, np.int64)
    for k in range(K - 1, -1, -1):
        J[k] = INF
        lo = 0
        while lo < N and center[k] + (lo - B) * de < e_min - 1e-6:
            lo += 1
        hi = N - 1
        while hi >= 0 and center[k] + (hi - B) * de > e_max + 1e-6:
            hi -= 1
        move = (center[k] - center[k + 1]) / de
        if stopped[k]:
            for s in range(L):
                t = none if s == none else (s // d) * d + next_age(s % d + 1, False, d) - 1
                for j in range(lo, hi + 1):
                    J[k, s, j] = _interp(J[k + 1, t], j + move)
            continue
        A[:] = INF
        for g in range(G):
            for u in range(e_n[g, k]):
                c = e_c[g, k, u]
                off = move - e_de[g, k, u] / de
                for a in range(d):
                    nxt = J[k + 1, g * d + a]
                    acc = A[g, a]
                    for j in range(lo, hi + 1):
                        v = c + _interp(nxt, j + off)
                        if v < acc[j]:
                            acc[j] = v
        for j in range(lo, hi + 1):
            b1, b2, ib, bn = INF, INF, -1, INF
            for g in range(G):
                v = A[g, 0, j]
                if v < b1:
                    b1, b2, ib = v, b1, g
                elif v < b2:
                    b2 = v
                bn = min(bn, A[g, d - 1, j])
            m1[j], m2[j], arg[j], mn[j] = b1, b2, ib, bn
        for s in range(L):
            row = J[k, s]
            if s == none:
                for j in range(lo, hi + 1):
                    row[j] = mn[j]
                continue
            g, age = s // d, s % d + 1
            stay = A[g, next_age(age, False, d) - 1]
            ok = shift_allowed(age, d, feas[k, g])
            for j in range(lo, hi + 1):
                v = stay[j]
                if ok:
                    v = min(v, (m2[j] if arg[j] == g else m1[j]) + shift)
                row[j] = v
    # forward, from the exact start
    s = none if last_gear <= 0 else (last_gear - 1) * d + d - 1
    x = float(B)
    total = J[0, s, B]
    if not total < INF:
        return INF
    for k in range(K):
        move = (center[k] - center[k + 1]) / de
        g_held, age = (-1, d) if s == none else (s // d, s % d + 1)
        if stopped[k]:
            out[k] = 0
            s = none if s == none else g_held * d + next_age(age, False, d) - 1
            x = x + move
            continue
        ok = g_held < 0 or shift_allowed(age, d, feas[k, g_held])
        best, bg, bt, bx = INF, -1, -1, 0.0
        for g in range(G):
            shifted = g_held >= 0 and g != g_held
            if shifted and not ok:
                continue
            t = g * d + next_age(age, shifted, d) - 1
            for u in range(e_n[g, k]):
                xn = x + move - e_de[g, k, u] / de
                v = e_c[g, k, u] + (shift if shifted else 0.0) + _interp(J[k + 1, t], xn)
                if v < best:
                    best, bg, bt, bx = v, g, t, xn
        if bg < 0:
            return INF
        out[k] = bg + 1
        s, x = bt, bx
    return total


def choose_gears(gear_edges: list, plan: Plan, demand: Demand, params: Params, m_min: int, de_step: float,
                 last_gear: int = 0):
    """The gears (per step, 0 at standstill) of band_gears within +-GEAR_BAND of `plan`'s trajectory, each
    gear's edges gear_edges[g] (the route's LatticeEdges held to gear g + 1; the cost per engine start is
    left to the path's own solve); None if no sequence meets every step in the band."""
    p, K, G = params, plan.n_steps, len(gear_edges)
    M = max(e.cost.shape[1] + e.xim.shape[1] for e in gear_edges)
    e_de, e_c = np.zeros((G, K, M)), np.zeros((G, K, M))
    e_n = np.zeros((G, K), np.int64)
    for g, e in enumerate(gear_edges):
        pack_edges(e.cost, e.cost_e, e.shift, e.xn, e.xim, e.xcost, m_min, de_step, g, e_de, e_c, e_n)
    stopped = np.ascontiguousarray(demand.stopped, np.bool_)
    feas = step_gears(demand.power, demand.speed, stopped, demand.air_density, plan.dt, p)
    gears = np.zeros(K, np.int64)
    B = int(round(GEAR_BAND / de_step))
    total = band_gears(e_de, e_c, e_n, stopped, np.ascontiguousarray(plan.soc, float) * p.e_cap, p.e_min, p.e_max,
                       plan.soc_target_used * p.e_cap, de_step, B, SHORTFALL_PENALTY, p.gear_shift,
                       dwell_steps(p, plan.dt), feas, int(last_gear), gears)
    return gears if total < INF else None


def gear_masks(gears: np.ndarray) -> np.ndarray:
    """The `allow` masks (edges.step_edges) that hold each moving step to its gear."""
    g = np.asarray(gears, np.int64)
    return np.where(g > 0, np.left_shift(1, np.maximum(g - 1, 0)), ALL_GEARS).astype(np.int64)


def dwell_kept(plan: Plan, demand: Demand, params: Params, last_gear: int = 0) -> bool:
    """Whether no shift of the plan comes before the dwell allows it (gear_state.early_shifts)."""
    if dwell_steps(params, plan.dt) <= 1:
        return True
    feas = step_gears(demand.power, demand.speed, demand.stopped, demand.air_density, plan.dt, params)
    return not early_shifts(plan.gear, feas, dwell_steps(params, plan.dt), last_gear).any()

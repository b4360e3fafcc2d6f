"""LT-DP path realisation: the gear, torques and fuel of each step of a followed path, at the step's actual
wheel power and speed (paper eq. 26, 39 in exact form), and the energy a path ends above its target spent
in its best engine-on step.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ems_dp.solvers.ltdp.edges import ALL_GEARS, _gear_mask, table_column
from ems_dp.vehicle.model import electric_range, electric_torque, hybrid_point, motor_torque_max, shaft_speed
from ems_dp.vehicle.params import INF, MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL


@njit(cache=True, nogil=True)
def realise_path(power, speed, stopped, rho, irho, frho, ip, fp, iv, fv, gear_tab, allow, m_min, de_step, dt, p, bat,
                 path_de, path_x, path_on, xgear, xte, xtm, xcost, out_gear, out_mode, out_tice, out_tem, out_fuel,
                 cache, cache_i, c0):
    """Exact gear and torques of each planned step: an extra edge as it was evaluated; the fuel-free
    edge if dE is one (and the path did not take an engine-on edge, path_on[k] == 1); else the best of
    the table's candidate gears (then of all gears) evaluated exactly, all among the gears allow[k] lets
    the step use (step_edges). Returns the first step that cannot be realised, or -1.

    cache [n, 8] (power, speed, dE, t_ice, t_em, fuel, gear, air density) and cache_i [n, 3] (edge x,
    path_on, mode), indexed by c0 + k (a replan: the step's index in the route): a step whose power, speed,
    air density and edge are
    the cached ones takes the cached result (the realisation is a function of them), and every step
    realised here is cached. cache_i[:, 0] == -2 marks an empty entry. bat[k]: step k's battery, as the
    edges were evaluated with (the cache holds the constant battery's realisations only)."""
    K = power.shape[0]
    n_t = p.mot_t.shape[0]
    n_c = cache.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    for k in range(K):
        out_gear[k] = 0
        out_mode[k] = MODE_STANDSTILL
        out_tice[k] = 0.0
        out_tem[k] = 0.0
        out_fuel[k] = 0.0
        if stopped[k]:
            continue
        c = c0 + k
        if 0 <= c < n_c and allow[k] == ALL_GEARS and cache_i[c, 0] == path_x[k] and cache_i[c, 1] == path_on[k] \
                and cache[c, 0] == power[k] and cache[c, 1] == speed[k] and cache[c, 2] == path_de[k] \
                and cache[c, 7] == rho[k] and p.bat_model == 0:
            out_tice[k] = cache[c, 3]
            out_tem[k] = cache[c, 4]
            out_fuel[k] = cache[c, 5]
            out_gear[k] = int(cache[c, 6])
            out_mode[k] = cache_i[c, 2]
            continue
        if _realise_step(k, power, speed, rho, irho, frho, ip, fp, iv, fv, gear_tab, allow[k], m_min, de_step, dt, p,
                         (bat[k, 0], bat[k, 1], bat[k, 2]), path_de, path_x, path_on, xgear, xte, xtm, xcost, out_gear,
                         out_mode, out_tice, out_tem, out_fuel, tk, pk):
            return k
        if 0 <= c < n_c and allow[k] == ALL_GEARS:
            cache[c, 0] = power[k]
            cache[c, 1] = speed[k]
            cache[c, 2] = path_de[k]
            cache[c, 3] = out_tice[k]
            cache[c, 4] = out_tem[k]
            cache[c, 5] = out_fuel[k]
            cache[c, 6] = out_gear[k]
            cache[c, 7] = rho[k]
            cache_i[c, 0] = path_x[k]
            cache_i[c, 1] = path_on[k]
            cache_i[c, 2] = out_mode[k]
    return -1


@njit(cache=True, nogil=True)
def _realise_step(k, power, speed, rho, irho, frho, ip, fp, iv, fv, gear_tab, allow, m_min, de_step, dt, p, b, path_de,
                  path_x, path_on, xgear, xte, xtm, xcost, out_gear, out_mode, out_tice, out_tem, out_fuel, tk, pk):
    """Realise step k of the path (see realise_path) with battery b into the out_* arrays; True if it cannot
    be."""
    n_g = p.ratios.shape[0]
    x = path_x[k]
    if x >= 0:
        out_gear[k] = xgear[k, x]
        out_mode[k] = MODE_HYBRID
        out_tice[k] = xte[k, x]
        out_tem[k] = xtm[k, x]
        out_fuel[k] = xcost[k, x]
        return False
    P = power[k]
    v = speed[k]
    de = path_de[k]
    tol = 1e-6 * (1.0 + abs(de))
    best_lo = np.inf
    for g in range(n_g if path_on[k] != 1 else 0):
        if not (allow >> g) & 1:
            continue
        lo, hi, t_req = electric_range(P, v, g, dt, p, b, tk, pk)
        if lo == lo and lo - tol <= de <= hi + tol and lo < best_lo:
            tm = electric_torque(de, t_req, motor_torque_max(shaft_speed(v, p.ratios[g], p.r_wheel), p), dt, p,
                                 b, tk, pk)
            if tm == tm:
                best_lo = lo
                out_gear[k] = g + 1
                out_mode[k] = MODE_ELECTRIC
                out_tem[k] = tm
    if out_gear[k] > 0:
        return False
    if path_on[k] == 0:
        return True
    mask = _gear_mask(gear_tab, irho[k], frho[k], ip[k], fp[k], iv[k], fv[k],
                      table_column(de / dt, de / de_step - m_min, dt, de_step, m_min, p, b)) & allow
    best = np.inf
    for attempt in range(2):
        for g in range(1, n_g + 1):
            if not (allow >> (g - 1)) & 1 or (attempt == 0 and not (mask >> (g - 1)) & 1):
                continue
            f, te, tm, _ = hybrid_point(P, v, g - 1, de, dt, rho[k], p, b, tk, pk)
            if f < best:
                best = f
                out_gear[k] = g
                out_mode[k] = MODE_HYBRID
                out_tice[k] = te
                out_tem[k] = tm
                out_fuel[k] = f
        if best < np.inf:
            break
    return not best < np.inf


@njit(cache=True, nogil=True)
def spend_leftover(power, speed, rho, gear, mode, t_ice, t_em, fuel, energy, leftover, dt, p, bat, engine):
    """Spend the battery energy a path leaves above its final target (the lattice ends on a node, up to
    one energy step above the target) in the engine-on step where it saves the most fuel, the gear kept
    and the SOC window respected. Updates the step's torques and fuel and the energies after it in place;
    returns the energy spent (J, 0 if no step gains). A negative leftover (a path that ends below its target)
    is made up in the engine-on step where it costs the least fuel, the window respected (0 if none can).
    engine[k]: the engine fuel of step k as realised (kg,
    without an engine start's), which the step saves against. bat[k]: step k's battery (`realise_path`)."""
    K = power.shape[0]
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    # lowest energy after each step, so that the window is kept: suffix minimum
    low = np.empty(K + 1)
    high = np.empty(K + 1)
    low[K] = energy[K]
    high[K] = energy[K]
    for k in range(K - 1, -1, -1):
        low[k] = min(energy[k], low[k + 1])
        high[k] = max(energy[k], high[k + 1])
    best = 0.0 if leftover > 0.0 else -INF
    bk = -1
    b_te = 0.0
    b_tm = 0.0
    for k in range(K):
        if mode[k] != MODE_HYBRID or low[k + 1] - leftover < p.e_min or high[k + 1] - leftover > p.e_max:
            continue
        de = energy[k] - energy[k + 1]
        f, te, tm, _ = hybrid_point(power[k], speed[k], gear[k] - 1, de + leftover, dt, rho[k], p,
                                    (bat[k, 0], bat[k, 1], bat[k, 2]), tk, pk)
        if f < INF and engine[k] - f > best:
            best = engine[k] - f
            bk = k
            b_te = te
            b_tm = tm
    if bk < 0:
        return 0.0
    t_ice[bk] = b_te
    t_em[bk] = b_tm
    fuel[bk] -= best           # the step's fuel may hold an engine start's too: change the engine's part
    for j in range(bk + 1, K + 1):
        energy[j] -= leftover
    return leftover

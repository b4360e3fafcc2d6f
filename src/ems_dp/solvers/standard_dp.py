"""Standard DP, the global reference of paper section 3 (eq. 16-21).

State: battery energy on a fixed grid of `energy_step` over the usable SOC window. Controls per step:
gear x motor torque on a `motor_torque_step` grid with the engine taking the rest (hybrid), the engine at
each kink of its fuel map and at full load with the motor taking the rest, the motor alone (electric),
and for braking every regeneration level on the torque grid plus the exact motor / battery limit,
friction brakes taking the rest. As generic DP tools do (ETH dpm, DynaProg), the model is
evaluated at every step for every control at the step's exact speed and power, and the cost-to-go is
interpolated linearly at each state's successor. The optimal control is recovered by a forward pass from
the exact initial energy, re-evaluating every control against the stored cost-to-go.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from ems_dp.errors import InfeasibleError
from ems_dp.plan import STATUS_OK, Plan, PlanStats, Solver
from ems_dp.solvers.gear_state import NO_GEAR, carries_gear, dwell_steps, next_age, shift_allowed, step_gears
from ems_dp.solvers.ltdp.solver import require_soc_window
from ems_dp.vehicle.demand import Demand
from ems_dp.vehicle.metrics import engine_starts, shift_steps
from ems_dp.vehicle.model import (
    BATTERY_LIMIT_TOL,
    ac_power_for_battery,
    battery_at,
    battery_internal_power,
    engine_fuel_rate,
    engine_torque_max,
    gearbox_input_torque,
    hybrid_at_engine_torque,
    invert_p_ac,
    inverter_dc_power,
    motor_nodes,
    nodes_eval,
    shaft_speed,
)
from ems_dp.vehicle.params import INF, MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL, Params


@njit(cache=True, nogil=True)
def terminal_battery(p):
    """A lossless battery (no resistance) at p's voltage: with it a control's dE is its energy at the
    terminals, which the battery of each state then turns into its own internal energy."""
    return (p.v0, 0.0, 0.0)


def max_controls(p: Params, t_step: float) -> int:
    per_gear = 2 * (int(math.ceil(2 * p.mot_tmax / t_step)) + 4) + p.eng_kinks.shape[0] + 1
    return len(p.ratios) * per_gear + 1


@njit(cache=True, nogil=True)
def control_scratch(p, n_ctrl):
    """Work arrays of step_controls: the motor's nodes (tk, pk) and room for n_ctrl controls."""
    n_t = p.mot_t.shape[0]
    return (np.empty(2 * n_t - 1), np.empty(2 * n_t - 1), np.empty(n_ctrl), np.empty(n_ctrl),
            np.empty(n_ctrl, np.int64), np.empty(n_ctrl), np.empty(n_ctrl))


@njit(cache=True, nogil=True)
def _add(n, de, fuel, gear, tice, tem, o_de, o_fuel, o_gear, o_tice, o_tem):
    o_de[n] = de
    o_fuel[n] = fuel
    o_gear[n] = gear
    o_tice[n] = tice
    o_tem[n] = tem
    return n + 1


@njit(cache=True, nogil=True)
def step_controls(P, v, stopped, rho, dt, p, b, t_step, tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem):
    """Enumerate the feasible controls of one step (air density rho kg/m^3) with battery b (`battery_at`):
    battery dE (J), fuel (kg), gear, T_ice, T_em. With the lossless b of `terminal_battery`, dE is the
    energy at the battery's terminals (the state-dependent battery is applied per state)."""
    n = 0
    if stopped:
        return _add(n, 0.0, 0.0, 0, 0.0, 0.0, o_de, o_fuel, o_gear, o_tice, o_tem)
    t_wheel = P / v * p.r_wheel
    p_ac_lim = ac_power_for_battery(p.p_batt_min, p, b)
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        w = shaft_speed(v, ratio, p.r_wheel)
        tmax_m = motor_nodes(w, p, tk, pk)
        if tmax_m < 0.0:
            continue
        t_req = gearbox_input_torque(t_wheel, g, w, p)
        if t_req >= 0.0:
            if t_req <= tmax_m:
                pb = battery_internal_power(inverter_dc_power(nodes_eval(t_req, tk, pk), p.eta_inv), p, b)
                if pb < INF:
                    n = _add(n, pb * dt, 0.0, g + 1, 0.0, t_req, o_de, o_fuel, o_gear, o_tice, o_tem)
        else:
            t_lo = max(t_req, -tmax_m)
            # exact limit (motor torque or battery charge current), then the torque grid up to 0
            t_b = invert_p_ac(p_ac_lim, t_lo, 0.0, tk, pk)
            if t_b == t_b:
                t_first = t_b
            else:
                t_first = t_lo
            pb = battery_internal_power(inverter_dc_power(nodes_eval(t_first, tk, pk), p.eta_inv), p, b)
            if pb < INF:
                n = _add(n, pb * dt, 0.0, g + 1, 0.0, t_first, o_de, o_fuel, o_gear, o_tice, o_tem)
            i = int(math.ceil(t_first / t_step + 1e-9))
            while i * t_step <= 0.0:
                tm = i * t_step
                pb = battery_internal_power(inverter_dc_power(nodes_eval(tm, tk, pk), p.eta_inv), p, b)
                if pb < INF:
                    n = _add(n, pb * dt, 0.0, g + 1, 0.0, tm, o_de, o_fuel, o_gear, o_tice, o_tem)
                i += 1
        tmax_e = engine_torque_max(w, rho, p)
        if tmax_e < 0.0:
            continue
        lo = max(t_req - tmax_e, -tmax_m)
        hi = min(t_req, tmax_m)
        # the engine at each kink of its fuel map and at full load: where the best split lies at a
        # given battery-energy price, and which a torque grid would only approximate
        for c in range(p.eng_kinks.shape[0] + 1):
            te = tmax_e if c == p.eng_kinks.shape[0] else p.eng_t[p.eng_kinks[c]]
            if c < p.eng_kinks.shape[0] and te >= tmax_e:
                continue
            f, de, tm = hybrid_at_engine_torque(t_req, w, te, dt, tmax_e, tmax_m, p, b, tk, pk)
            if f < INF:
                n = _add(n, de, f, g + 1, te, tm, o_de, o_fuel, o_gear, o_tice, o_tem)
        i = int(math.ceil(lo / t_step - 1e-9))
        while i * t_step <= hi + 1e-9:
            tm = i * t_step
            i += 1
            if tm < lo - 1e-9:
                continue
            te = t_req - tm
            if te < 0.0:
                te = 0.0
            pb = battery_internal_power(inverter_dc_power(nodes_eval(tm, tk, pk), p.eta_inv), p, b)
            if pb == INF:
                continue
            f = engine_fuel_rate(te, w, rho, p)
            if f == INF:
                continue
            n = _add(n, pb * dt, f * dt, g + 1, te, tm, o_de, o_fuel, o_gear, o_tice, o_tem)
    return n


@njit(cache=True, nogil=True)
def _interp_grid(J, x, xb):
    """Linear interpolation of J at fractional index x; +inf outside the grid or next to +inf, but for a
    state at or above the feasibility bound xb (fractional index) next to an infeasible node below it:
    there the values above are extrapolated down (`_edge_value`)."""
    n = J.shape[0]
    if x < -1e-9 or x > n - 1 + 1e-9:
        return INF
    j = int(math.floor(x + 1e-9))
    if j >= n - 1:
        return J[n - 1]
    if j < 0:
        j = 0
    w = x - j
    if w <= 1e-9:
        return J[j]
    a = J[j]
    b = J[j + 1]
    if b == INF:
        return INF
    if a == INF:
        return _edge_value(J, j, w) if x >= xb - 1e-9 else INF
    return (1.0 - w) * a + w * b


@njit(cache=True, nogil=True)
def _edge_value(J, j, w):
    """Cost-to-go between node j (infeasible) and node j + 1 at fraction w, for a state known to be
    feasible: J[j + 1] extrapolated linearly from the two nodes above (J[j + 1] alone at the grid's top)."""
    b = J[j + 1]
    if j + 2 < J.shape[0] and J[j + 2] < INF:
        return b + (b - J[j + 2]) * (1.0 - w)
    return b


@njit(cache=True, nogil=True)
def state_batteries(grid, p):
    """The battery (`battery_at`) of every grid state (J): open-circuit voltage (V) and R / V_oc^2 (1/W)
    discharging and charging, as three arrays."""
    n = grid.shape[0]
    bv, brd, brc = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        v, rd, rc = battery_at(grid[i], p)
        bv[i], brd[i], brc[i] = v, rd / (v * v), rc / (v * v)
    return bv, brd, brc


def feasibility_bound(e_target: float, de_min: np.ndarray, e_lo: float, de: float) -> np.ndarray:
    """Fractional grid index, per step boundary, of the least battery energy from which the target e_target
    (J) is reachable: the target, plus the least battery-energy change of every step to the end (de_min, J;
    the step's controls do not depend on the state). Interpolating the cost-to-go next to an infeasible node
    treated every state there as infeasible, which moved the boundary up by one node per step: on a grid
    coarser than a step's energy it emptied the feasible set within a few steps."""
    xb = np.empty(len(de_min) + 1)
    xb[-1] = (e_target - e_lo) / de
    for k in range(len(de_min) - 1, -1, -1):
        xb[k] = max(xb[k + 1] + de_min[k] / de, 0.0)
    return xb


@njit(cache=True, nogil=True)
def control_bounds(power, speed, stopped, rho, dt, p, t_step, de_min, de_max, n_ctrl, de_gear):
    """Per-step least and largest dE over the feasible controls (for the reachable cone), and de_gear[k, g]
    the least of gear g + 1's controls (+inf: none; the gear layers' feasibility bounds). With the battery
    over the state (p.bat_model 1): over the batteries of the curves' points, widened by 0.1 %."""
    tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem = control_scratch(p, n_ctrl)
    b = terminal_battery(p) if p.bat_model else battery_at(0.0, p)
    for k in range(power.shape[0]):
        n = step_controls(power[k], speed[k], stopped[k], rho[k], dt, p, b, t_step, tk, pk, o_de, o_fuel, o_gear,
                          o_tice, o_tem)
        lo = np.inf
        hi = -np.inf
        for g in range(de_gear.shape[1]):
            de_gear[k, g] = INF
        for u in range(n):
            a, c = o_de[u], o_de[u]
            if p.bat_model:
                a, c = INF, -INF
                for i in range(p.bat_v.shape[0]):
                    pb = battery_internal_power(o_de[u] / dt, p, (p.bat_v[i], p.bat_rd[i], p.bat_rc[i]))
                    if pb < INF:
                        a = min(a, pb * dt * (1.0 + (1e-3 if pb < 0.0 else -1e-3)))
                        c = max(c, pb * dt * (1.0 + (1e-3 if pb > 0.0 else -1e-3)))
            lo = min(lo, a)
            hi = max(hi, c)
            if o_gear[u] > 0 and a < de_gear[k, o_gear[u] - 1]:
                de_gear[k, o_gear[u] - 1] = a
        de_min[k] = lo if lo <= hi else np.nan
        de_max[k] = hi if lo <= hi else np.nan


@njit(cache=True, nogil=True)
def layer_bounds(de_gear, stopped, feas, d, x_end, de_step, out):
    """`feasibility_bound` per gear layer (backward_chunk_gears' layers): out[k, s], the fractional grid index
    of the least energy from which the target (x_end, fractional index) is reachable from layer s at step
    boundary k by the moves its gear state allows, each gear's least dE (de_gear, J) per step; +inf where
    none reaches it. A layer held to its gear by the dwell reaches less low than the bound of all gears."""
    K, G = de_gear.shape
    L = out.shape[1]
    none = L - 1
    out[K, :] = x_end
    for k in range(K - 1, -1, -1):
        for s in range(L):
            g_held, age = (-1, d) if s == none else (s // d, s % d + 1)
            if stopped[k]:
                t = none if s == none else g_held * d + next_age(age, False, d) - 1
                out[k, s] = out[k + 1, t]
                continue
            ok = g_held < 0 or shift_allowed(age, d, feas[k, g_held])
            best = INF
            for g in range(G):
                if not de_gear[k, g] < INF:
                    continue
                shifted = g_held >= 0 and g != g_held
                if shifted and not ok:
                    continue
                t = g * d + next_age(age, shifted, d) - 1
                best = min(best, out[k + 1, t] + de_gear[k, g] / de_step)
            out[k, s] = max(best, 0.0)


def reachable_cone(j0: float, s_min: np.ndarray, s_max: np.ndarray, n: int):
    """Grid nodes (lo, hi per step boundary, clipped to 0..n-1) whose cost-to-go the solve needs, from the
    start at fractional node j0, with each step's battery-energy change between s_min and s_max nodes.
    A state between two nodes is valued from both, so the cone widens to the next nodes at every step (with
    changes far below one node, a cone of the cumulated changes alone lost its finite values within a few
    steps: every target "unreachable" at 5 kJ), plus one node of margin."""
    lo = np.empty(len(s_min) + 1)
    hi = np.empty(len(s_min) + 1)
    lo[0], hi[0] = math.floor(j0 + 1e-9), math.ceil(j0 - 1e-9)
    for k in range(len(s_min)):
        lo[k + 1] = max(math.floor(lo[k] - s_max[k] - 1e-9), -1.0)
        hi[k + 1] = min(math.ceil(hi[k] - s_min[k] + 1e-9), float(n))
    return (np.clip(lo - 1, 0, n - 1).astype(np.int64), np.clip(hi + 1, 0, n - 1).astype(np.int64))


@njit(cache=True, nogil=True)
def _accumulate_states(acc, nxt, f, p_dc, scale, lo, hi, c, p_max, p_min, xb):
    """acc[i] = min(acc[i], f + cost-to-go at state i's own successor) for the states lo..hi, a control drawing
    p_dc (W) at the terminals: the internal power 2 p_dc / (1 + sqrt(1 - 4 p_dc c_i)) with c_i = R / V_oc^2
    of state i (as battery_internal_power; +inf beyond the resistance or the power limits), scale = dt /
    de_step."""
    for i in range(lo, hi + 1):
        disc = 1.0 - 4.0 * p_dc * c[i]
        if disc < 0.0:
            continue
        pb = 2.0 * p_dc / (1.0 + math.sqrt(disc))
        if pb > p_max or pb < p_min:
            continue
        v = f + _interp_grid(nxt, i - pb * scale, xb)
        if v < acc[i]:
            acc[i] = v


@njit(cache=True, nogil=True)
def accumulate_control(acc, nxt, f, de_u, dt, de_step, p, lo_k, hi_k, xb1, brd, brc):
    """acc[i] = min(acc[i], f + cost-to-go nxt at state i's successor) for the states lo_k..hi_k of one
    control of fuel f (kg) and battery-energy change de_u (J; with the battery over the state, p.bat_model,
    its energy at the terminals, each state's battery applied: `_accumulate_states`). xb1: the feasibility
    bound of the successor row."""
    N = acc.shape[0]
    if p.bat_model:                 # the battery of each state: its own successor
        p_dc = de_u / dt
        _accumulate_states(acc, nxt, f, p_dc, dt / de_step, lo_k, hi_k, brd if p_dc > 0.0 else brc,
                           p.p_batt_max * (1.0 + BATTERY_LIMIT_TOL), p.p_batt_min * (1.0 + BATTERY_LIMIT_TOL), xb1)
        return
    s = -de_u / de_step             # successor index = i + s
    jf = int(math.floor(s + 1e-9))
    w = s - jf
    if w < 1e-9:
        w = 0.0
    # i + jf >= 0 and i + jf + (w > 0) <= N - 1
    i_lo = max(lo_k, -jf)
    i_hi = min(hi_k, N - 1 - jf - (1 if w > 0.0 else 0))
    if i_hi < i_lo:
        return
    dst = acc[i_lo: i_hi + 1]
    a = nxt[i_lo + jf: i_hi + jf + 1]
    if w == 0.0:
        for t in range(i_hi - i_lo + 1):
            c = f + a[t]
            if c < dst[t]:
                dst[t] = c
    else:
        b = nxt[i_lo + jf + 1: i_hi + jf + 2]
        w0 = 1.0 - w
        x_lo = i_lo + s - xb1           # successor index above the feasibility bound, at t = 0
        for t in range(i_hi - i_lo + 1):
            # +inf neighbours stay +inf (w0, w > 0 so no 0 * inf), but next to the bound
            c = f + w0 * a[t] + w * b[t]
            if c == INF and b[t] < INF and x_lo + t >= -1e-9:
                c = f + _edge_value(nxt, i_lo + t + jf, w)
            if c < dst[t]:
                dst[t] = c


@njit(cache=True, nogil=True)
def backward_chunk(k_hi, k_lo, power, speed, stopped, rho, dt, p, t_step, de_step, J, J_off, start, cone_lo, cone_hi,
                   xb, n_ctrl, tmp, bv, brd, brc):
    """Cost-to-go J[k] for k = k_hi-1 down to k_lo, given J[k_hi] (rows outside the cone are +inf; xb: the
    feasibility bound per step boundary, `feasibility_bound`).

    With engine states (J_off has rows) J is the cost-to-go with the engine running at the start of a
    step and J_off with it off; an engine-on control from the off state costs `start` (kg) more.
    tmp: scratch of one row.
    """
    tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem = control_scratch(p, n_ctrl)
    N = J.shape[1]
    two = J_off.shape[0] > 0
    bc = terminal_battery(p) if p.bat_model else battery_at(0.0, p)
    for k in range(k_hi - 1, k_lo - 1, -1):
        row = J[k]
        for i in range(N):
            row[i] = INF
            tmp[i] = INF
        n = step_controls(power[k], speed[k], stopped[k], rho[k], dt, p, bc, t_step, tk, pk, o_de, o_fuel, o_gear,
                          o_tice, o_tem)
        lo_k = cone_lo[k]
        hi_k = cone_hi[k]
        for u in range(n):
            f = o_fuel[u]
            on = f > 0.0                    # the engine burns fuel exactly when it runs
            nxt = J[k + 1] if (on or not two) else J_off[k + 1]
            acc = row if (on or not two) else tmp
            accumulate_control(acc, nxt, f, o_de[u], dt, de_step, p, lo_k, hi_k, xb[k + 1], brd, brc)
        if two:
            roff = J_off[k]
            for i in range(N):
                roff[i] = min(row[i] + start, tmp[i])
                row[i] = min(row[i], tmp[i])


@njit(cache=True, nogil=True)
def forward_pass(power, speed, stopped, rho, dt, p, t_step, de_step, e_lo, J, J_off, start, z0, e0, xb, n_ctrl,
                 out_gear, out_tice, out_tem, out_fuel, out_e):
    """Optimal controls from the exact initial energy e0 against the stored cost-to-go (engine state
    z0 before the first step, with engine states; see backward_chunk), the battery at each exact state."""
    tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem = control_scratch(p, n_ctrl)
    two = J_off.shape[0] > 0
    z = z0
    e = e0
    out_e[0] = e
    for k in range(power.shape[0]):
        b = battery_at(e, p)
        n = step_controls(power[k], speed[k], stopped[k], rho[k], dt, p, b, t_step, tk, pk, o_de, o_fuel, o_gear,
                          o_tice, o_tem)
        best = INF
        bu = -1
        for u in range(n):
            on = o_fuel[u] > 0.0
            x = (e - o_de[u] - e_lo) / de_step
            row = J[k + 1] if (on or not two) else J_off[k + 1]
            c = o_fuel[u] + (start if (two and on and z == 0) else 0.0) + _interp_grid(row, x, xb[k + 1])
            if c < best:
                best = c
                bu = u
        if bu < 0:
            return k
        out_gear[k] = o_gear[bu]
        out_tice[k] = o_tice[bu]
        out_tem[k] = o_tem[bu]
        out_fuel[k] = o_fuel[bu]
        z = 1 if o_fuel[bu] > 0.0 else 0
        e = e - o_de[bu]
        out_e[k + 1] = e
    return -1


@njit(cache=True, nogil=True)
def backward_chunk_gears(k_hi, k_lo, power, speed, stopped, rho, dt, p, t_step, de_step, J, start, shift, d, feas,
                         cone_lo, cone_hi, xb, n_ctrl, A, m1, m2, arg, mn, brd, brc):
    """`backward_chunk` with the gear as a state (gear_state): J[k, z, s, i] is the cost-to-go of state i with
    engine state z (1: running; one state without a cost per start) and gear layer s = (g - 1) d + age - 1
    (the last layer: no gear engaged yet). A shift costs `shift` kg and is allowed by gear_state's rules
    (feas: step_gears); xb[k, s]: the feasibility bound of each layer (layer_bounds). A: scratch [Z, G, d, N],
    the best from each (engine state, gear, age) after the step; m1, m2, arg, mn: scratch [Z, N]."""
    tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem = control_scratch(p, n_ctrl)
    Z, L = J.shape[1], J.shape[2]
    G = p.ratios.shape[0]
    none = L - 1
    bc = terminal_battery(p) if p.bat_model else battery_at(0.0, p)
    for k in range(k_hi - 1, k_lo - 1, -1):
        lo_k, hi_k = cone_lo[k], cone_hi[k]
        J[k] = INF
        if stopped[k]:      # neutral, nothing drawn, the engine stops: the gear kept, the dwell runs on
            for z in range(Z):
                for s in range(L):
                    t = none if s == none else (s // d) * d + next_age(s % d + 1, False, d) - 1
                    J[k, z, s, lo_k: hi_k + 1] = J[k + 1, 0, t, lo_k: hi_k + 1]
            continue
        A[:, :, :, lo_k: hi_k + 1] = INF
        n = step_controls(power[k], speed[k], stopped[k], rho[k], dt, p, bc, t_step, tk, pk, o_de, o_fuel, o_gear,
                          o_tice, o_tem)
        for u in range(n):
            g1 = o_gear[u] - 1
            z1 = 1 if (Z == 2 and o_fuel[u] > 0.0) else 0
            for a1 in range(d):
                accumulate_control(A[z1, g1, a1], J[k + 1, z1, g1 * d + a1], o_fuel[u], o_de[u], dt, de_step, p,
                                   lo_k, hi_k, xb[k + 1, g1 * d + a1], brd, brc)
        # per engine state after the step: the best and second-best gear just shifted into (age 1), and
        # the best first engagement (age d)
        for z1 in range(Z):
            for i in range(lo_k, hi_k + 1):
                b1, b2, ib, bn = INF, INF, -1, INF
                for g1 in range(G):
                    v = A[z1, g1, 0, i]
                    if v < b1:
                        b1, b2, ib = v, b1, g1
                    elif v < b2:
                        b2 = v
                    bn = min(bn, A[z1, g1, d - 1, i])
                m1[z1, i], m2[z1, i], arg[z1, i], mn[z1, i] = b1, b2, ib, bn
        for z in range(Z):
            for s in range(L):
                row = J[k, z, s]
                if s == none:
                    for z1 in range(Z):
                        add = start if (z1 == 1 and z == 0) else 0.0
                        for i in range(lo_k, hi_k + 1):
                            row[i] = min(row[i], mn[z1, i] + add)
                    continue
                g, age = s // d, s % d + 1
                stay = next_age(age, False, d) - 1
                ok = shift_allowed(age, d, feas[k, g])
                for z1 in range(Z):
                    add = start if (z1 == 1 and z == 0) else 0.0
                    a_stay = A[z1, g, stay]
                    for i in range(lo_k, hi_k + 1):
                        v = a_stay[i] + add
                        if ok:
                            other = m2[z1, i] if arg[z1, i] == g else m1[z1, i]
                            v = min(v, other + shift + add)
                        row[i] = min(row[i], v)


@njit(cache=True, nogil=True)
def forward_pass_gears(power, speed, stopped, rho, dt, p, t_step, de_step, e_lo, J, start, shift, d, feas, z0, s0,
                       e0, xb, n_ctrl, out_gear, out_tice, out_tem, out_fuel, out_e):
    """`forward_pass` against backward_chunk_gears' cost-to-go, from engine state z0 and gear layer s0."""
    tk, pk, o_de, o_fuel, o_gear, o_tice, o_tem = control_scratch(p, n_ctrl)
    Z, L = J.shape[1], J.shape[2]
    none = L - 1
    z, s, e = z0, s0, e0
    out_e[0] = e
    for k in range(power.shape[0]):
        b = battery_at(e, p)
        n = step_controls(power[k], speed[k], stopped[k], rho[k], dt, p, b, t_step, tk, pk, o_de, o_fuel, o_gear,
                          o_tice, o_tem)
        g_held, age = (-1, d) if s == none else (s // d, s % d + 1)
        ok = g_held < 0 or shift_allowed(age, d, feas[k, g_held])
        best, bu, bt = INF, -1, -1
        for u in range(n):
            g1 = o_gear[u] - 1
            shifted = g_held >= 0 and g1 >= 0 and g1 != g_held
            if shifted and not ok:
                continue
            if g1 < 0:
                t = none if s == none else g_held * d + next_age(age, False, d) - 1
            else:
                t = g1 * d + next_age(age, shifted, d) - 1
            z1 = 1 if (Z == 2 and o_fuel[u] > 0.0) else 0
            c = (o_fuel[u] + (start if (z1 == 1 and z == 0) else 0.0) + (shift if shifted else 0.0)
                 + _interp_grid(J[k + 1, z1, t], (e - o_de[u] - e_lo) / de_step, xb[k + 1, t]))
            if c < best:
                best, bu, bt = c, u, t
        if bu < 0:
            return k
        out_gear[k] = o_gear[bu]
        out_tice[k] = o_tice[bu]
        out_tem[k] = o_tem[bu]
        out_fuel[k] = o_fuel[bu]
        z = 1 if (Z == 2 and o_fuel[bu] > 0.0) else 0
        s = bt
        e = e - o_de[bu]
        out_e[k + 1] = e
    return -1


class StandardDP:
    """Reference DP solver (slow, exact model at every step)."""

    def __init__(self, params: Params, energy_step: float = 1000.0, motor_torque_step: float = 1.0):
        self.params = params
        self.energy_step = energy_step
        self.t_step = motor_torque_step

    @classmethod
    def from_config(cls, params, solver_cfg):
        sd = solver_cfg["dp"]
        return cls(params, sd["energy_step"], sd["motor_torque_step"])

    def solve(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int = 0,
              progress=None, engine_on: bool = False, last_gear: int = NO_GEAR) -> Plan:
        """Plan demand's steps from soc_initial to at least soc_final. progress(done, total) gets updates.

        With `transmission.shift_fuel` > 0 or a `min_dwell` of more than a step the gear is a state too
        (gear_state; last_gear: the gear engaged before the first step, its dwell passed), each shift's
        charge in its step: G x D + 1 layers of the cost-to-go per engine state.

        With `engine.start_fuel` > 0 the engine state is a second dimension (engine_on: its state before
        the first step) and each start's fuel is in the step where it happens. The cost-to-go is stored
        in float32 ((K + 1) x N x 4 B per engine state: 1.4 GB for 5905 steps on the 125 J grid).
        """
        t0 = time.perf_counter()
        p, de = self.params, self.energy_step
        require_soc_window(p, soc_initial, soc_final)
        K = demand.n_steps
        if K < 1:
            raise InfeasibleError("nothing to plan: the route has no step left")
        dt = demand.dt
        n_ctrl = max_controls(p, self.t_step)
        power = np.ascontiguousarray(demand.power, dtype=np.float64)
        speed = np.ascontiguousarray(demand.speed, dtype=np.float64)
        stopped = np.ascontiguousarray(demand.stopped)
        rho = np.ascontiguousarray(demand.air_density, dtype=np.float64)
        de_min = np.empty(K)
        de_max = np.empty(K)
        e_lo = p.e_min
        N = int(math.floor((p.e_max - p.e_min) / de + 1e-9)) + 1
        grid = e_lo + de * np.arange(N)
        bv, brd, brc = state_batteries(grid, p)
        de_gear = np.empty((K, len(p.ratios)))
        control_bounds(power, speed, stopped, rho, dt, p, self.t_step, de_min, de_max, n_ctrl, de_gear)
        bad = np.flatnonzero(~np.isfinite(de_min))
        if bad.size:
            k = int(bad[0])
            raise InfeasibleError(f"no feasible control at step {start_step + k} (power "
                                  f"{power[k] / 1e3:.1f} kW at {speed[k] * 3.6:.1f} km/h)")
        e0 = soc_initial * p.e_cap
        cone_lo, cone_hi = reachable_cone((e0 - e_lo) / de, de_min / de, de_max / de, N)
        xb = feasibility_bound(soc_final * p.e_cap, de_min, e_lo, de)
        cum_hi = e0 - np.concatenate([[0.0], np.cumsum(de_min)])
        if carries_gear(p, dt):
            return self._solve_gears(demand, power, speed, stopped, rho, soc_initial, soc_final, start_step,
                                     progress, engine_on, last_gear, N, e_lo, grid, bv, brd, brc, cone_lo, cone_hi,
                                     de_gear, cum_hi, n_ctrl, t0)
        two = p.eng_start > 0.0
        J = np.empty((K + 1, N), np.float32)
        J_off = np.empty((K + 1 if two else 0, N), np.float32)
        tmp = np.empty(N, np.float32)
        J[K] = np.where(grid >= soc_final * p.e_cap - 1e-6, 0.0, INF)
        if two:
            J_off[K] = J[K]
        chunk = max(1, K // 20)
        k = K
        while k > 0:
            k_lo = max(0, k - chunk)
            backward_chunk(k, k_lo, power, speed, stopped, rho, dt, p, self.t_step, de, J, J_off, p.eng_start, cone_lo,
                           cone_hi, xb, n_ctrl, tmp, bv, brd, brc)
            k = k_lo
            if progress:
                progress(K - k, K)
        j0 = (e0 - e_lo) / de
        if not np.isfinite(_interp_grid(J_off[0] if two and not engine_on else J[0], j0, xb[0])):
            # reachable final range: the highest grid node with finite cost is not tracked here;
            # report the cone bound, which LT-DP refines.
            hi_soc = min(p.e_max, cum_hi[-1]) / p.e_cap
            raise InfeasibleError(f"final SOC target {soc_final:.4f} is unreachable from SOC "
                                  f"{soc_initial:.4f} over {K} steps (reachable final SOC at most "
                                  f"~{hi_soc:.4f})", reachable=(p.e_min / p.e_cap, hi_soc))
        gear = np.zeros(K, np.int64)
        t_ice = np.zeros(K)
        t_em = np.zeros(K)
        fuel = np.zeros(K)
        e = np.zeros(K + 1)
        k_fail = forward_pass(power, speed, stopped, rho, dt, p, self.t_step, de, e_lo, J, J_off, p.eng_start,
                              1 if engine_on else 0, e0, xb, n_ctrl, gear, t_ice, t_em, fuel, e)
        if k_fail >= 0:
            raise InfeasibleError(f"standard DP forward pass found no control at step {start_step + k_fail}")
        return self._plan(gear, t_ice, t_em, fuel, e, soc_final, start_step, dt, engine_on, last_gear,
                          PlanStats(nodes=int(N), max_controls=int(n_ctrl)), t0)


    def _solve_gears(self, demand, power, speed, stopped, rho, soc_initial, soc_final, start_step, progress,
                     engine_on, last_gear, N, e_lo, grid, bv, brd, brc, cone_lo, cone_hi, de_gear, cum_hi, n_ctrl,
                     t0):
        """`solve` with the gear as a state (backward_chunk_gears; the feasibility bound per layer)."""
        p, de = self.params, self.energy_step
        K, dt = demand.n_steps, demand.dt
        d = dwell_steps(p, dt)
        G = len(p.ratios)
        Z = 2 if p.eng_start > 0.0 else 1
        L = G * d + 1
        feas = step_gears(power, speed, stopped, rho, dt, p)
        xb = np.empty((K + 1, L))
        layer_bounds(de_gear, stopped, feas, d, (soc_final * p.e_cap - e_lo) / de, de, xb)
        J = np.empty((K + 1, Z, L, N), np.float32)
        J[K] = np.where(grid >= soc_final * p.e_cap - 1e-6, 0.0, INF)
        A = np.empty((Z, G, d, N), np.float32)
        m1, m2, mn = (np.empty((Z, N), np.float32) for _ in range(3))
        arg = np.empty((Z, N), np.int64)
        chunk = max(1, K // 20)
        k = K
        while k > 0:
            k_lo = max(0, k - chunk)
            backward_chunk_gears(k, k_lo, power, speed, stopped, rho, dt, p, self.t_step, de, J, p.eng_start,
                                 p.gear_shift, d, feas, cone_lo, cone_hi, xb, n_ctrl, A, m1, m2, arg, mn, brd, brc)
            k = k_lo
            if progress:
                progress(K - k, K)
        z0 = 1 if (engine_on and Z == 2) else 0
        s0 = L - 1 if last_gear <= 0 else (int(last_gear) - 1) * d + d - 1
        e0 = soc_initial * p.e_cap
        if not np.isfinite(_interp_grid(J[0, z0, s0], (e0 - e_lo) / de, xb[0, s0])):
            hi_soc = min(p.e_max, cum_hi[-1]) / p.e_cap
            raise InfeasibleError(f"final SOC target {soc_final:.4f} is unreachable from SOC "
                                  f"{soc_initial:.4f} over {K} steps (reachable final SOC at most "
                                  f"~{hi_soc:.4f})", reachable=(p.e_min / p.e_cap, hi_soc))
        gear = np.zeros(K, np.int64)
        t_ice, t_em, fuel, e = np.zeros(K), np.zeros(K), np.zeros(K), np.zeros(K + 1)
        k_fail = forward_pass_gears(power, speed, stopped, rho, dt, p, self.t_step, de, e_lo, J, p.eng_start,
                                    p.gear_shift, d, feas, z0, s0, e0, xb, n_ctrl, gear, t_ice, t_em, fuel, e)
        if k_fail >= 0:
            raise InfeasibleError(f"standard DP forward pass found no control at step {start_step + k_fail}")
        return self._plan(gear, t_ice, t_em, fuel, e, soc_final, start_step, dt, engine_on, last_gear,
                          PlanStats(nodes=int(N), max_controls=int(n_ctrl)), t0)

    def _plan(self, gear, t_ice, t_em, fuel, e, soc_final, start_step, dt, engine_on, last_gear, stats, t0) -> Plan:
        """The Plan of a forward pass's controls, each engine start's and gear shift's charge in its step."""
        p = self.params
        mode = np.where(gear == 0, MODE_STANDSTILL, np.where(fuel > 0, MODE_HYBRID, MODE_ELECTRIC))
        fuel = fuel + p.eng_start * engine_starts(mode, engine_on) + p.gear_shift * shift_steps(gear, last_gear)
        plan = Plan(solver=Solver.DP, start_step=start_step, dt=dt, gear=gear, mode=mode, t_ice=t_ice,
                    t_em=t_em, soc=e / p.e_cap, fuel=fuel, flags=np.zeros(len(gear), np.int64),
                    soc_target=soc_final, soc_target_used=soc_final, status=STATUS_OK, stats=stats)
        plan.solve_seconds = time.perf_counter() - t0
        return plan

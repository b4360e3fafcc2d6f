"""Quasi-static (backward) powertrain model of the parallel PHEV, paper section 2, eq. 1-15.

All kernels are numba functions over a `Params` StructRef of floats and arrays (SI units; `params.py`).
Infeasible operating points return +inf (fuel, power) or NaN (torque), never a clamped value.

Corrections of the paper's typesetting, implemented here with the correct physics:
- eq. 1 lost terms: F = mu m g cos(alpha) + (m + J_wheel / r^2) a + 1/2 rho c_w A_f v^2 + m g sin(alpha).
- eq. 7 is omega = v / r_wheel * g_r (the paper prints v * r_wheel * g_r).
- eq. 10 for generating: losses always add to the electric power (P_ac = P_mech + |loss|), so that
  less is recovered than the shaft delivers; the paper's minus sign only holds for a signed loss map.
- eq. 12 is evaluated in the algebraically equal, cancellation-free form 2 V0 P / (V0 + sqrt(...)),
  and holds for discharge too: eq. 13 is its inverse, P_dc = P_batt - (P_batt / V0)^2 R.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ems_dp.vehicle.params import (
    AIR_CONSTANT,
    INF,
    ISA_G0,
    ISA_LAPSE,
    ISA_R,
)
# numba's on-disk cache of a kernel compiled before params.py existed names the type by this module: with the
# name here it loads (and is recompiled where stale) instead of failing to unpickle
from ems_dp.vehicle.params import ParamsType  # noqa: E402,F401


# ---------------------------------------------------------------------------------------------
# Road load and drivetrain kinematics (eq. 1-8)
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def air_density(elevation, p):
    """Air density, kg/m^3, at `elevation` m above sea level.

    ISA troposphere: T = T0 - L h, p = p0 (T / T0)^(g0 / (R L)), rho = p / (R T); or the constant.
    """
    if p.air_model == AIR_CONSTANT:
        return p.air_rho
    h = min(max(elevation, -1000.0), 11000.0)
    t = p.air_t0 - ISA_LAPSE * h
    return p.air_p0 * (t / p.air_t0) ** (ISA_G0 / (ISA_R * ISA_LAPSE)) / (ISA_R * t)


@njit(cache=True, nogil=True)
def road_force(v, a, sin_alpha, rho, p):
    """Wheel force, N, for speed v (m/s), acceleration a (m/s^2), road sin(alpha), air density rho
    (kg/m^3). Eq. 1 corrected."""
    cos_alpha = math.sqrt(max(0.0, 1.0 - sin_alpha * sin_alpha))
    f_roll = p.roll * p.mass * p.gravity * cos_alpha if v > 0.0 else 0.0
    return f_roll + p.mass_eff * a + rho * p.drag_area * v * v + p.mass * p.gravity * sin_alpha


@njit(cache=True, nogil=True)
def request_torque(t_wheel, ratio, eta):
    """Torque at the gearbox input, N m, from the wheel torque (eq. 6): losses against power flow."""
    if t_wheel > 0.0:
        return t_wheel / (eta * ratio)
    return t_wheel * eta / ratio


@njit(cache=True, nogil=True)
def _trans_loss(g, i, f, j, p):
    """Loss torque (N m) of gear index g in the table's torque column j, between its speed rows i and
    i + 1 at fraction f."""
    return p.trans_loss[g, i, j] + f * (p.trans_loss[g, i + 1, j] - p.trans_loss[g, i, j])


@njit(cache=True, nogil=True)
def gearbox_input_torque(t_wheel, g, w, p):
    """Torque at the gearbox input (N m) that gives wheel torque t_wheel (N m) in gear index g (0-based) at
    input speed w (rad/s): losses against the power flow. With a loss table, the input torque T solving
    ratio (T - loss(w, T)) = t_wheel (the loss is piecewise linear in T at a given speed and rises more
    slowly than T, so the solution is unique; beyond the table's torques its end segments extend);
    otherwise the constant efficiency (eq. 6)."""
    ratio = p.ratios[g]
    if p.trans_table == 0:
        return request_torque(t_wheel, ratio, p.eta_trans)
    y = t_wheel / ratio
    tt = p.trans_t
    i, f = _cell(min(max(w, 0.0), p.trans_w[-1]), p.trans_w)
    # output per unit ratio, T - loss(T), on the columns: the segment holding y (or the end one)
    j = 1
    lo_h = tt[0] - _trans_loss(g, i, f, 0, p)
    hi_h = tt[1] - _trans_loss(g, i, f, 1, p)
    while y > hi_h and j < tt.shape[0] - 1:
        j += 1
        lo_h, hi_h = hi_h, tt[j] - _trans_loss(g, i, f, j, p)
    return tt[j - 1] + (y - lo_h) * (tt[j] - tt[j - 1]) / (hi_h - lo_h)


@njit(cache=True, nogil=True)
def gearbox_output_torque(t_in, g, w, p):
    """Wheel torque (N m) from torque t_in (N m) at the gearbox input in gear index g at input speed w
    (rad/s): the inverse of gearbox_input_torque."""
    ratio = p.ratios[g]
    if p.trans_table == 0:
        return t_in * ratio * p.eta_trans if t_in > 0.0 else t_in * ratio / p.eta_trans
    tt = p.trans_t
    i, f = _cell(min(max(w, 0.0), p.trans_w[-1]), p.trans_w)
    j, _ = _cell(min(max(t_in, tt[0]), tt[-1]), tt)
    a, b = _trans_loss(g, i, f, j, p), _trans_loss(g, i, f, j + 1, p)
    loss = a + (b - a) * (t_in - tt[j]) / (tt[j + 1] - tt[j])     # (beyond the table: its end segment)
    return ratio * (t_in - loss)


@njit(cache=True, nogil=True)
def shaft_speed(v, ratio, r_wheel):
    """Motor / coupled engine speed, rad/s (eq. 7 corrected: omega = v / r_wheel * g_r)."""
    return v / r_wheel * ratio


# ---------------------------------------------------------------------------------------------
# Interpolation helpers
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def _cell(x, xs):
    """Index i and fraction f with x = xs[i] + f (xs[i+1]-xs[i]); x must lie in [xs[0], xs[-1]]."""
    n = xs.shape[0]
    i = np.searchsorted(xs, x, side="right") - 1
    if i < 0:
        i = 0
    if i > n - 2:
        i = n - 2
    return i, (x - xs[i]) / (xs[i + 1] - xs[i])


@njit(cache=True, nogil=True)
def _bilinear(z, i, f, j, g):
    """Bilinear interpolation of the map z in cell (i, j) at fractions (f, g) (from _cell)."""
    return (1 - f) * ((1 - g) * z[i, j] + g * z[i, j + 1]) + f * ((1 - g) * z[i + 1, j] + g * z[i + 1, j + 1])


@njit(cache=True, nogil=True)
def interp1(x, xs, ys):
    """Linear interpolation inside [xs[0], xs[-1]]; NaN outside (never extrapolated)."""
    if x < xs[0] or x > xs[-1] or x != x:
        return np.nan
    i, f = _cell(x, xs)
    return ys[i] + f * (ys[i + 1] - ys[i])


# ---------------------------------------------------------------------------------------------
# Engine (eq. 9)
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def full_load_factor(rho, p):
    """Share (0..1] of the map's full load a naturally aspirated engine delivers in air of density rho
    (kg/m^3): rho / rho_ref with derating on (never above the map), else 1."""
    if p.eng_derate == 0 or rho >= p.eng_rho_ref:
        return 1.0
    return max(rho, 0.0) / p.eng_rho_ref


@njit(cache=True, nogil=True)
def engine_torque_max(w, rho, p):
    """Full-load engine torque at speed w (rad/s) in air of density rho (kg/m^3), N m; -1 where the
    coupled engine cannot run."""
    if w < p.eng_wmin - 1e-9 or w > p.eng_wmax + 1e-9:
        return -1.0
    wc = min(max(w, p.eng_w[0]), p.eng_w[-1])
    t = interp1(wc, p.eng_w, p.eng_curve)
    return min(t, p.eng_tmax, p.eng_pmax / w, p.eng_t[-1]) * full_load_factor(rho, p)


@njit(cache=True, nogil=True)
def engine_fuel_row(w, p, out):
    """Fuel rate (kg/s) on the map's torque nodes at speed w, written to `out`."""
    i, f = _cell(min(max(w, p.eng_w[0]), p.eng_w[-1]), p.eng_w)
    for j in range(p.eng_t.shape[0]):
        out[j] = p.eng_f[i, j] + f * (p.eng_f[i + 1, j] - p.eng_f[i, j])


@njit(cache=True, nogil=True)
def engine_fuel_rate(t, w, rho, p):
    """Fuel mass flow, kg/s, at engine torque t (N m) and speed w (rad/s) in air of density rho (kg/m^3);
    +inf if infeasible."""
    tmax = engine_torque_max(w, rho, p)
    if tmax < 0.0 or t < -1e-9 or t > tmax + 1e-9:
        return INF
    return engine_fuel_map(t, w, p)


@njit(cache=True, nogil=True)
def engine_fuel_map(t, w, p):
    """Fuel mass flow, kg/s, of the map at torque t (N m) and speed w (rad/s), both held inside the map;
    the caller has checked the engine's limits."""
    i, f = _cell(min(max(w, p.eng_w[0]), p.eng_w[-1]), p.eng_w)
    j, g = _cell(min(max(t, 0.0), p.eng_t[-1]), p.eng_t)
    return _bilinear(p.eng_f, i, f, j, g)


# ---------------------------------------------------------------------------------------------
# Motor, inverter, battery (eq. 10-15)
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def motor_torque_max(w, p):
    """Motor torque limit (motoring and generating), N m, at speed w >= 0; -1 above top speed."""
    if w > p.mot_wmax + 1e-9 or w < 0.0:
        return -1.0
    t = interp1(min(w, p.mot_w[-1]), p.mot_w, p.mot_curve)
    t = min(t, p.mot_tmax, p.mot_t[-1])
    if w > 0.0:
        t = min(t, p.mot_pmax / w)
    return t


@njit(cache=True, nogil=True)
def motor_loss(t, w, p):
    """Motor + controller loss, W, at torque t and speed w (bilinear; symmetric in torque sign)."""
    i, f = _cell(min(w, p.mot_w[-1]), p.mot_w)
    j, g = _cell(min(abs(t), p.mot_t[-1]), p.mot_t)
    return _bilinear(p.mot_loss, i, f, j, g)


@njit(cache=True, nogil=True)
def inverter_dc_power(p_ac, eta_inv):
    """DC power of the inverter, W (eq. 11)."""
    if p_ac > 0.0:
        return p_ac / eta_inv
    return p_ac * eta_inv


@njit(cache=True, nogil=True)
def inverter_ac_power(p_dc, eta_inv):
    """Inverse of eq. 11: AC power, W, from DC power."""
    if p_dc > 0.0:
        return p_dc * eta_inv
    return p_dc / eta_inv


BATTERY_LIMIT_TOL = 1e-5     # -, relative: what a battery power may exceed its limit by (0.6 W of 60 kW)


@njit(cache=True, nogil=True)
def battery_at(e, p):
    """The battery at internal energy e (J): (open-circuit voltage V, discharge resistance ohm, charge
    resistance ohm), the tuple `b` the battery functions take. Constant (V0, R, R) with `battery.model:
    constant`; with `table`, linear between the cell table's points over the state of energy e / e_cap
    (clamped to 0..1)."""
    if p.bat_model == 0:
        return (p.v0, p.r_batt, p.r_batt)
    n = p.bat_v.shape[0]
    x = min(max(e / p.e_cap, 0.0), 1.0) * (n - 1)
    i = min(int(x), n - 2)
    f = x - i
    return (p.bat_v[i] + f * (p.bat_v[i + 1] - p.bat_v[i]), p.bat_rd[i] + f * (p.bat_rd[i + 1] - p.bat_rd[i]),
            p.bat_rc[i] + f * (p.bat_rc[i + 1] - p.bat_rc[i]))


@njit(cache=True, nogil=True)
def nominal_battery(p):
    """The battery at half its energy: what the lookup tables are built with (the online solve evaluates
    every edge with the battery of its own step)."""
    return battery_at(0.5 * p.e_cap, p)


@njit(cache=True, nogil=True)
def battery_internal_power(p_dc, p, b):
    """Internal (chemical) battery power, W, delivering p_dc at the terminals (eq. 12), for the battery
    b = (V0, R discharging, R charging) of `battery_at`.

    Positive = discharge. +inf if the resistance cannot deliver p_dc or a power limit is exceeded.
    """
    v0 = b[0]
    r = b[1] if p_dc > 0.0 else b[2]
    disc = v0 * v0 - 4.0 * p_dc * r
    if disc < 0.0:
        return INF
    p_batt = 2.0 * v0 * p_dc / (v0 + math.sqrt(disc))
    # the limits to the tolerance of the inversions: a point planned at a limit is realised by invert_p_ac
    # within 1e-6 of its AC power, which the battery's resistance amplifies up to ~2x at its current limit
    if p_batt > p.p_batt_max * (1.0 + BATTERY_LIMIT_TOL) or p_batt < p.p_batt_min * (1.0 + BATTERY_LIMIT_TOL):
        return INF
    return p_batt


@njit(cache=True, nogil=True)
def battery_terminal_power(p_batt, b):
    """Terminal power, W, for internal power p_batt (eq. 13): P_dc = P_batt - (P_batt / V0)^2 R, R the
    discharge or charge resistance of b (`battery_at`) by the sign of p_batt."""
    i = p_batt / b[0]
    return p_batt - i * i * (b[1] if p_batt > 0.0 else b[2])


@njit(cache=True, nogil=True)
def motor_battery_power(t, w, p, b):
    """Internal battery power, W, for motor torque t (N m) at speed w (rad/s) from battery b (`battery_at`);
    +inf if infeasible."""
    tmax = motor_torque_max(w, p)
    if tmax < 0.0 or abs(t) > tmax + 1e-9:
        return INF
    p_ac = t * w + motor_loss(t, w, p)  # eq. 10, losses always added
    return battery_internal_power(inverter_dc_power(p_ac, p.eta_inv), p, b)


@njit(cache=True, nogil=True)
def motor_nodes(w, p, tk, pk):
    """AC power of the motor on its signed torque nodes at speed w.

    At fixed speed the bilinear loss map is piecewise linear in torque with kinks only at the map's
    torque columns, so P_ac(T) = T w + loss(|T|) is exactly represented by its values on the signed
    nodes -t_J..-t_1, 0, t_1..t_J. Writes nodes to tk and powers to pk (length 2 J - 1); returns the
    torque limit at w (-1 if the motor cannot run at w).
    """
    nt = p.mot_t.shape[0]
    tmax = motor_torque_max(w, p)
    i, f = _cell(min(max(w, 0.0), p.mot_w[-1]), p.mot_w)
    for j in range(nt):
        loss = p.mot_loss[i, j] + f * (p.mot_loss[i + 1, j] - p.mot_loss[i, j])
        t = p.mot_t[j]
        tk[nt - 1 + j] = t
        pk[nt - 1 + j] = t * w + loss
        tk[nt - 1 - j] = -t
        pk[nt - 1 - j] = -t * w + loss
    return tmax


@njit(cache=True, nogil=True)
def nodes_eval(t, tk, pk):
    """P_ac(t) from the node representation (t inside the node range)."""
    j, g = _cell(t, tk)
    return pk[j] + g * (pk[j + 1] - pk[j])


@njit(cache=True, nogil=True)
def invert_p_ac(target, t_lo, t_hi, tk, pk):
    """Largest motor torque in [t_lo, t_hi] whose AC power equals `target`, or NaN if none.

    Largest, because at a given battery energy a larger motor torque means a smaller engine torque and
    less fuel; torques on a falling branch (generating at low speed, where losses exceed the shaft
    power) are dominated and reached only when nothing else is.
    """
    if t_lo > t_hi:
        return np.nan
    n = tk.shape[0]
    for k in range(n - 1, 0, -1):
        a = tk[k - 1]
        b = tk[k]
        if b < t_lo or a > t_hi:
            continue
        lo = max(a, t_lo)
        hi = min(b, t_hi)
        slope = (pk[k] - pk[k - 1]) / (b - a)
        p_lo = pk[k - 1] + slope * (lo - a)
        p_hi = pk[k - 1] + slope * (hi - a)
        tol = 1e-6 * (1.0 + abs(target))  # round-trip error of the inverse battery/inverter chain
        if p_lo - tol <= target <= p_hi + tol or p_hi - tol <= target <= p_lo + tol:
            if slope == 0.0:
                return hi
            t = lo + (target - p_lo) / slope
            return min(max(t, lo), hi)
    return np.nan


@njit(cache=True, nogil=True)
def ac_power_for_battery(p_batt, p, b):
    """AC power, W, at the motor terminals that makes battery b (`battery_at`) deliver p_batt internally."""
    return inverter_ac_power(battery_terminal_power(p_batt, b), p.eta_inv)


# ---------------------------------------------------------------------------------------------
# One step's operating points: what every solver, the tables and the plan check evaluate
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def regen_max_power(t_req, tmax, p, b, tk, pk):
    """Lowest AC power, W (most regeneration), for a braking request t_req < 0 at the speed of the
    motor nodes tk/pk, within the motor torque limit tmax and the battery charge limit."""
    t_lo = max(t_req, -tmax)
    # the curve may fall then rise on [t_lo, 0] when losses exceed the shaft power (low speed)
    pmin = nodes_eval(t_lo, tk, pk)
    for k in range(tk.shape[0]):
        if t_lo < tk[k] < 0.0 and pk[k] < pmin:
            pmin = pk[k]
    p0 = nodes_eval(0.0, tk, pk)
    if p0 < pmin:
        pmin = p0
    return max(pmin, ac_power_for_battery(p.p_batt_min, p, b))


@njit(cache=True, nogil=True)
def electric_range(P, v, g, dt, p, b, tk, pk):
    """Fuel-free edges of gear index g (0-based) at wheel power P (W) and speed v > 0 (m/s), clutch open.

    Returns (de_lo, de_hi, t_req): the battery-energy changes (J) reachable without fuel and the request
    torque (N m). Traction: the motor alone, de_lo == de_hi. Braking: from the most regeneration (motor
    and battery limits; friction brakes take the rest) to coasting (motor at 0 N m); every value between
    is reachable by blending friction brakes. NaN if the motor cannot do it in this gear. Fills tk/pk
    with the motor nodes at this gear's speed.
    """
    w = shaft_speed(v, p.ratios[g], p.r_wheel)
    t_req = gearbox_input_torque(P / v * p.r_wheel, g, w, p)
    tmax = motor_nodes(w, p, tk, pk)
    if tmax < 0.0:
        return np.nan, np.nan, t_req
    if t_req >= 0.0:
        if t_req > tmax:
            return np.nan, np.nan, t_req
        pb = battery_internal_power(inverter_dc_power(nodes_eval(t_req, tk, pk), p.eta_inv), p, b)
        if pb == INF:
            return np.nan, np.nan, t_req
        return pb * dt, pb * dt, t_req
    lo = battery_internal_power(inverter_dc_power(regen_max_power(t_req, tmax, p, b, tk, pk), p.eta_inv), p, b)
    hi = battery_internal_power(inverter_dc_power(nodes_eval(0.0, tk, pk), p.eta_inv), p, b)
    if lo == INF or hi == INF:
        return np.nan, np.nan, t_req
    return lo * dt, hi * dt, t_req


@njit(cache=True, nogil=True)
def electric_torque(de, t_req, tmax, dt, p, b, tk, pk):
    """Motor torque (N m) of a fuel-free edge with battery-energy change de (J) for request t_req, motor
    limit tmax and nodes tk/pk at the gear's speed: t_req in traction; in braking the largest torque in
    [max(t_req, -tmax), 0] (the least friction) drawing exactly de. NaN if none."""
    if t_req >= 0.0:
        return t_req
    return invert_p_ac(ac_power_for_battery(de / dt, p, b), max(t_req, -tmax), 0.0, tk, pk)


@njit(cache=True, nogil=True)
def hybrid_split(t_req, w, de, dt, t_ice_max, t_em_max, p, b, tk, pk):
    """Engine-on split at shaft speed w (rad/s) that changes the battery energy by exactly de (J).

    The motor (limit t_em_max, nodes tk/pk at w) draws de / dt from the battery with the largest such
    torque, the engine (0..t_ice_max) takes the rest of the request t_req. Returns (fuel kg, t_ice, t_em);
    fuel is +inf if infeasible.
    """
    pb = de / dt
    if pb > p.p_batt_max or pb < p.p_batt_min:
        return INF, np.nan, np.nan
    lo = max(t_req - t_ice_max, -t_em_max)
    hi = min(t_req, t_em_max)
    if lo > hi:
        return INF, np.nan, np.nan
    tm = invert_p_ac(ac_power_for_battery(pb, p, b), lo, hi, tk, pk)
    if tm != tm:
        return INF, np.nan, np.nan
    te = max(t_req - tm, 0.0)
    if te > t_ice_max + 1e-9:
        return INF, np.nan, np.nan
    return engine_fuel_map(te, w, p) * dt, te, tm


@njit(cache=True, nogil=True)
def hybrid_point(P, v, g, de, dt, rho, p, b, tk, pk):
    """Engine-on operating point in gear index g (0-based) at wheel power P (W), speed v (m/s), realising
    battery-energy change de (J), with the limits at exactly this speed and air density rho (kg/m^3).
    Returns (fuel kg, t_ice, t_em, t_req)."""
    w = shaft_speed(v, p.ratios[g], p.r_wheel)
    t_req = gearbox_input_torque(P / v * p.r_wheel, g, w, p)
    tmax_e = engine_torque_max(w, rho, p)
    tmax_m = motor_nodes(w, p, tk, pk)
    if tmax_e < 0.0 or tmax_m < 0.0:
        return INF, np.nan, np.nan, t_req
    f, te, tm = hybrid_split(t_req, w, de, dt, tmax_e, tmax_m, p, b, tk, pk)
    return f, te, tm, t_req


@njit(cache=True, nogil=True)
def hybrid_at_engine_torque(t_req, w, te, dt, t_ice_max, t_em_max, p, b, tk, pk):
    """Engine-on point with the engine at torque te (0..t_ice_max) and the motor (limit t_em_max, nodes
    tk/pk at w) taking the rest of t_req. Returns (fuel kg, dE J, t_em); fuel +inf if infeasible."""
    if te > t_ice_max + 1e-9 or te < 0.0:
        return INF, np.nan, np.nan
    tm = t_req - te
    if abs(tm) > t_em_max + 1e-9:
        return INF, np.nan, np.nan
    pb = battery_internal_power(inverter_dc_power(nodes_eval(tm, tk, pk), p.eta_inv), p, b)
    if pb == INF:
        return INF, np.nan, np.nan
    return engine_fuel_map(te, w, p) * dt, pb * dt, tm


@njit(cache=True, nogil=True)
def split_start(lo, hi, tk, pk):
    """Start of a walk along the rising branch of P_ac(T) on [lo, hi] (motor nodes tk/pk at one speed):
    returns (segment index, T at the minimum of P_ac, that minimum)."""
    n = tk.shape[0]
    t_min = lo
    p_min = nodes_eval(lo, tk, pk)
    for j in range(n):
        if lo < tk[j] < hi and pk[j] < p_min:
            t_min = tk[j]
            p_min = pk[j]
    p_hi = nodes_eval(hi, tk, pk)
    if p_hi < p_min:
        t_min = hi
        p_min = p_hi
    j = 0
    while j < n - 2 and tk[j + 1] <= t_min:
        j += 1
    return j, t_min, p_min


@njit(cache=True, nogil=True)
def split_walk(p_ac, t_req, hi, t_min, p_min, tk, pk, frow, eng_t, jm, je):
    """Engine-on split drawing AC power p_ac (W) at one speed: the motor torque on the rising branch of
    P_ac(T) between t_min (its minimum p_min, from split_start) and hi, the engine the rest of t_req.

    For targets visited in increasing order the motor segment jm and the engine column je only move one
    way, so a row of targets costs one pass over the nodes. The result equals `hybrid_split` where P_ac
    rises to the right of its minimum (true for a loss convex in torque). Returns (fuel rate kg/s or +inf,
    t_ice, t_em, jm, je).
    """
    tol = 1e-6 * (1.0 + abs(p_ac))
    if p_ac < p_min - tol or not hi >= t_min:
        return INF, np.nan, np.nan, jm, je
    n = tk.shape[0]
    while jm + 1 < n - 1 and tk[jm + 1] < hi and pk[jm + 1] < p_ac - tol:
        jm += 1
    b = min(tk[jm + 1], hi)
    a = max(tk[jm], t_min)
    slope = (pk[jm + 1] - pk[jm]) / (tk[jm + 1] - tk[jm])
    p_a = pk[jm] + slope * (a - tk[jm])
    p_b = pk[jm] + slope * (b - tk[jm])
    if p_ac > p_b + tol:
        return INF, np.nan, np.nan, jm, je
    tm = b if slope <= 0.0 else min(max(a + (p_ac - p_a) / slope, a), b)
    te = max(t_req - tm, 0.0)
    ne = eng_t.shape[0]
    while je > 0 and eng_t[je] > te:
        je -= 1
    while je < ne - 2 and eng_t[je + 1] < te:
        je += 1
    fr = frow[je] + (te - eng_t[je]) / (eng_t[je + 1] - eng_t[je]) * (frow[je + 1] - frow[je])
    return fr, te, tm, jm, je


@njit(cache=True, nogil=True)
def battery_path(speed, stopped, gear, t_em, de_planned, e0, dt, p, out, beyond):
    """Battery energy (J) at every step boundary (out, K + 1) from e0 for motor torques t_em (N m) in gears
    `gear` at the steps' speeds (m/s), each step with the battery of the state it starts from
    (`battery_at`): the exact energies of a plan whose edges were evaluated with other batteries. A step
    whose torque the battery of its own state cannot take keeps its planned change de_planned[k] (J) and is
    marked in beyond[k]; returns how many steps did."""
    out[0] = e0
    bad = 0
    for k in range(speed.shape[0]):
        beyond[k] = False
        g = gear[k]
        if stopped[k] or g < 1:
            out[k + 1] = out[k]
            continue
        w = shaft_speed(speed[k], p.ratios[g - 1], p.r_wheel)
        pb = motor_battery_power(t_em[k], w, p, battery_at(out[k], p))
        if not pb < INF:
            bad += 1
            beyond[k] = True
        out[k + 1] = out[k] - (pb * dt if pb < INF else de_planned[k])
    return bad


@njit(cache=True, nogil=True)
def step_batteries(energy, p, out):
    """out[k] = the battery (`battery_at`: V, ohm, ohm) at energy[k] (J), for k of energy."""
    for k in range(energy.shape[0]):
        v, rd, rc = battery_at(energy[k], p)
        out[k, 0] = v
        out[k, 1] = rd
        out[k, 2] = rc


@njit(cache=True, nogil=True)
def battery_terminal(e, p_batt, p):
    """(terminal voltage V, current A > 0 discharging) of the battery at energy e (J) delivering internal
    power p_batt (W): I = p_batt / V_oc, V = V_oc - I R."""
    v_oc, r_dis, r_chg = battery_at(e, p)
    current = p_batt / v_oc
    return v_oc - current * (r_dis if current > 0.0 else r_chg), current


@njit(cache=True, nogil=True)
def battery_sensitivity(energy, dt, p, out):
    """out[k]: how much more internal energy (J) step k draws for its terminal power per J its start state
    is lower, along the battery energies `energy` (J, K + 1 boundaries): d(dE_k)/dE at the terminal power
    that moves energy[k] to energy[k + 1], dt * d(P_internal)/dc * dc/dE with c = R / V_oc^2 of the current's
    direction (0 with the constant battery)."""
    h = 0.0025 * p.e_cap            # half a cell of the battery's state-of-energy grid
    for k in range(out.shape[0]):
        e = energy[k]
        pc = (e - energy[k + 1]) / dt
        if p.bat_model == 0 or pc == 0.0:
            out[k] = 0.0
            continue
        b = battery_at(e, p)
        c = (b[1] if pc > 0.0 else b[2]) / (b[0] * b[0])
        hi = battery_at(e + h, p)
        lo = battery_at(e - h, p)
        slope = ((hi[1] if pc > 0.0 else hi[2]) / (hi[0] * hi[0]) - (lo[1] if pc > 0.0 else lo[2]) / (lo[0] * lo[0])) \
            / (2.0 * h)
        # P_dc = P - c P^2 at fixed P_dc: dP/dc = P^2 / (1 - 2 c P), held to twice its small-signal value
        # (it grows without bound at the resistance's most power, V^2 / 4R)
        out[k] = -dt * pc * pc / max(1.0 - 2.0 * c * pc, 0.5) * slope

"""Quasi-static (backward) powertrain model of the parallel PHEV, paper section 2, eq. 1-15.

All kernels are numba functions over a `Params` named tuple of floats and arrays (SI units).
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
from typing import NamedTuple

import numpy as np
from numba import njit

from .config import VehicleConfig
from .maps import load_engine_map, load_motor_map

# Operating modes (also the message enum values).
MODE_STANDSTILL = 0   # vehicle stopped, engine off, no traction
MODE_ELECTRIC = 1     # clutch open, engine off (fuel 0), motor drives / regenerates, friction brakes rest
MODE_HYBRID = 2       # clutch closed, engine on, T_ice + T_em = T_request

INF = math.inf


class Params(NamedTuple):
    """Model parameters in SI units, as numba-friendly flat fields."""

    mass: float            # kg
    gravity: float         # m/s^2
    roll: float            # -, rolling-resistance coefficient
    aero: float            # kg/m, 1/2 rho c_w A_f
    mass_eff: float        # kg, m + J_wheel / r^2
    r_wheel: float         # m
    ratios: np.ndarray     # -, overall ratio per gear (gearbox x final drive), index gear-1
    eta_trans: float       # -
    eng_w: np.ndarray      # rad/s
    eng_t: np.ndarray      # N m, starts at 0
    eng_f: np.ndarray      # kg/s [w, t]
    eng_curve: np.ndarray  # N m full-load curve on eng_w
    eng_tmax: float        # N m
    eng_pmax: float        # W
    eng_wmin: float        # rad/s, lowest coupled speed
    eng_wmax: float        # rad/s
    mot_w: np.ndarray      # rad/s, starts at 0
    mot_t: np.ndarray      # N m, starts at 0
    mot_loss: np.ndarray   # W [w, t], symmetric in torque sign
    mot_curve: np.ndarray  # N m limit on mot_w
    mot_tmax: float        # N m
    mot_pmax: float        # W
    mot_wmax: float        # rad/s
    eta_inv: float         # -
    v0: float              # V, open-circuit voltage
    r_batt: float          # ohm
    p_batt_max: float      # W, internal (chemical) power limit, discharge (V0 * I_max)
    p_batt_min: float      # W, internal power limit, charge (negative)
    e_cap: float           # J, nominal battery energy
    e_min: float           # J, usable window low
    e_max: float           # J, usable window high
    lhv: float             # J/kg
    fuel_density: float    # kg/m^3
    co2_el: float          # kg CO2 per J electricity
    co2_fuel: float        # kg CO2 per kg fuel


def build_params(cfg: VehicleConfig) -> Params:
    """Assemble `Params` from a validated vehicle config (loads and scales the maps)."""
    b, body, tr = cfg["battery"], cfg["body"], cfg["transmission"]
    em, mm = load_engine_map(cfg), load_motor_map(cfg)
    r = body["wheel_radius"]
    cap = cfg.battery_capacity
    return Params(
        mass=body["mass"], gravity=body["gravity"], roll=body["rolling_resistance"],
        aero=0.5 * body["air_density"] * body["drag_coefficient"] * body["frontal_area"],
        mass_eff=body["mass"] + body["wheel_inertia"] / r ** 2, r_wheel=r,
        ratios=np.array([g * f for g, f in zip(tr["gear_ratios"], tr["final_drive"])]),
        eta_trans=tr["efficiency"],
        eng_w=em.speed, eng_t=em.torque, eng_f=np.ascontiguousarray(em.fuel_rate), eng_curve=em.max_torque,
        eng_tmax=em.torque_max, eng_pmax=em.power_max, eng_wmin=em.speed_min, eng_wmax=em.speed_max,
        mot_w=mm.speed, mot_t=mm.torque, mot_loss=np.ascontiguousarray(mm.loss), mot_curve=mm.max_torque,
        mot_tmax=mm.torque_max, mot_pmax=mm.power_max, mot_wmax=mm.speed_max,
        eta_inv=cfg["inverter"]["efficiency"], v0=b["open_circuit_voltage"], r_batt=b["internal_resistance"],
        p_batt_max=b["open_circuit_voltage"] * b["current_max_discharge"],
        p_batt_min=-b["open_circuit_voltage"] * b["current_max_charge"],
        e_cap=cap, e_min=b["soc_min"] * cap, e_max=b["soc_max"] * cap,
        lhv=cfg["engine"]["lower_heating_value"], fuel_density=cfg["engine"]["fuel_density"],
        co2_el=cfg["emissions"]["co2_electricity_g_per_mj"] * 1e-3 / 1e6,
        co2_fuel=cfg["emissions"]["co2_per_fuel_mass"],
    )


# ---------------------------------------------------------------------------------------------
# Road load and drivetrain kinematics (eq. 1-8)
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def road_force(v, a, sin_alpha, p):
    """Wheel force, N, for speed v (m/s), acceleration a (m/s^2), road sin(alpha). Eq. 1 corrected."""
    cos_alpha = math.sqrt(max(0.0, 1.0 - sin_alpha * sin_alpha))
    f_roll = p.roll * p.mass * p.gravity * cos_alpha if v > 0.0 else 0.0
    return f_roll + p.mass_eff * a + p.aero * v * v + p.mass * p.gravity * sin_alpha


@njit(cache=True, nogil=True)
def request_torque(t_wheel, ratio, eta):
    """Torque at the gearbox input, N m, from the wheel torque (eq. 6): losses against power flow."""
    if t_wheel > 0.0:
        return t_wheel / (eta * ratio)
    return t_wheel * eta / ratio


@njit(cache=True, nogil=True)
def request_torques(power, speed, gear, ratios, r_wheel, eta):
    """eq. 6 for every step: request torque (N m) in each step's gear (1..G); 0 where gear is 0."""
    out = np.zeros(power.shape[0])
    for k in range(power.shape[0]):
        if gear[k] > 0:
            out[k] = request_torque(power[k] / speed[k] * r_wheel, ratios[gear[k] - 1], eta)
    return out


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
def engine_torque_max(w, p):
    """Full-load engine torque at speed w, N m; -1 where the coupled engine cannot run."""
    if w < p.eng_wmin - 1e-9 or w > p.eng_wmax + 1e-9:
        return -1.0
    wc = min(max(w, p.eng_w[0]), p.eng_w[-1])
    t = interp1(wc, p.eng_w, p.eng_curve)
    return min(t, p.eng_tmax, p.eng_pmax / w, p.eng_t[-1])


@njit(cache=True, nogil=True)
def engine_fuel_row(w, p, out):
    """Fuel rate (kg/s) on the map's torque nodes at speed w, written to `out`."""
    i, f = _cell(min(max(w, p.eng_w[0]), p.eng_w[-1]), p.eng_w)
    for j in range(p.eng_t.shape[0]):
        out[j] = p.eng_f[i, j] + f * (p.eng_f[i + 1, j] - p.eng_f[i, j])


@njit(cache=True, nogil=True)
def engine_fuel_rate(t, w, p):
    """Fuel mass flow, kg/s, at engine torque t (N m) and speed w (rad/s); +inf if infeasible."""
    tmax = engine_torque_max(w, p)
    if tmax < 0.0 or t < -1e-9 or t > tmax + 1e-9:
        return INF
    i, f = _cell(min(max(w, p.eng_w[0]), p.eng_w[-1]), p.eng_w)
    tc = min(max(t, 0.0), p.eng_t[-1])
    j, g = _cell(tc, p.eng_t)
    f00 = p.eng_f[i, j]
    f01 = p.eng_f[i, j + 1]
    f10 = p.eng_f[i + 1, j]
    f11 = p.eng_f[i + 1, j + 1]
    return (1 - f) * ((1 - g) * f00 + g * f01) + f * ((1 - g) * f10 + g * f11)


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
    l00 = p.mot_loss[i, j]
    l01 = p.mot_loss[i, j + 1]
    l10 = p.mot_loss[i + 1, j]
    l11 = p.mot_loss[i + 1, j + 1]
    return (1 - f) * ((1 - g) * l00 + g * l01) + f * ((1 - g) * l10 + g * l11)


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


@njit(cache=True, nogil=True)
def battery_internal_power(p_dc, p):
    """Internal (chemical) battery power, W, delivering p_dc at the terminals (eq. 12).

    Positive = discharge. +inf if the resistance cannot deliver p_dc or a current limit is exceeded.
    """
    disc = p.v0 * p.v0 - 4.0 * p_dc * p.r_batt
    if disc < 0.0:
        return INF
    p_batt = 2.0 * p.v0 * p_dc / (p.v0 + math.sqrt(disc))
    if p_batt > p.p_batt_max + 1e-6 or p_batt < p.p_batt_min - 1e-6:
        return INF
    return p_batt


@njit(cache=True, nogil=True)
def battery_terminal_power(p_batt, r_batt, v0):
    """Terminal power, W, for internal power p_batt (eq. 13): P_dc = P_batt - (P_batt / V0)^2 R."""
    i = p_batt / v0
    return p_batt - i * i * r_batt


@njit(cache=True, nogil=True)
def motor_battery_power(t, w, p):
    """Internal battery power, W, for motor torque t (N m) at speed w (rad/s); +inf if infeasible."""
    tmax = motor_torque_max(w, p)
    if tmax < 0.0 or abs(t) > tmax + 1e-9:
        return INF
    p_ac = t * w + motor_loss(t, w, p)  # eq. 10, losses always added
    return battery_internal_power(inverter_dc_power(p_ac, p.eta_inv), p)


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
def ac_power_for_battery(p_batt, p):
    """AC power, W, at the motor terminals that makes the battery deliver p_batt internally."""
    return inverter_ac_power(battery_terminal_power(p_batt, p.r_batt, p.v0), p.eta_inv)

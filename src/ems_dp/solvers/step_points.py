"""One step's feasible operating points, for the instantaneous strategies (ECMS, A-ECMS, CD-CS).

At the step's wheel power P and mean speed v the kernel lists, in every gear, the fuel-free point (the
motor alone; when braking, the most regeneration the motor and battery allow, friction brakes taking
the rest) and engine-on points on a grid of engine torques (the engine map's columns, each interval cut
into `ENGINE_SUBDIVISIONS`, and the full-load torque), the motor taking the rest of the request. Each
point carries its fuel (kg) and internal battery-energy change dE (J, > 0 discharging) over the step,
from the same model functions the DP solvers use; points beyond a torque, speed or battery limit are
left out, never clamped. The fuel-vs-dE front of these points is what the tables hold per (P, v) cell,
evaluated here exactly at the step's own P and v.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ems_dp.vehicle.model import (
    battery_at,
    electric_range,
    electric_torque,
    engine_fuel_rate,
    engine_torque_max,
    hybrid_at_engine_torque,
    motor_battery_power,
    motor_nodes,
    motor_torque_max,
    shaft_speed,
)
from ems_dp.vehicle.params import INF, MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL, Params

ENGINE_SUBDIVISIONS = 4     # engine torques per interval of the map's torque axis

# torque the motor keeps in reserve where it can (the set-point is for the step's mean demand; within the
# step the driver corrects the speed error and the demand changes): without it, points at the motor's
# limit (a low gear near its top speed) left 1-4 steps of traction unmet on the 2 h drive. The reserve
# holds up to the speed the step ends at, not only at its mean: a gear whose motor reaches its top speed
# within an accelerating step (gear 1 above ~10 m/s) loses its torque there, and the car fell 0.43 m/s
# behind its trace on the 2 h drive under a grade-biased prediction
RESERVE_NM = 10.0          # N m
RESERVE_SHARE = 0.15       # of the limit at the step's speed
# torque the battery must still give the motor in traction, for a decision priced by a cost-to-go or an
# equivalence factor: the driver's correction within a step (a speed error of ~0.1 m/s) needs little. The
# motor's whole reserve asked of the battery (7-8 kW) ran the engine wherever the battery was near its limit:
# in the prediction study a wash on the shorter drives (within 0.2 points a row), the 2 h drive's 5 min
# horizon +5.72 % against +5.42 % with this. The CD-CS rule, which prices nothing, asks the whole reserve
# (full_battery_reserve): its engine then helps near the battery's limit, 1.3 % less fuel on Vail 1903 s
BATTERY_RESERVE_NM = 10.0  # N m


@njit(cache=True, nogil=True)
def points_capacity(p, n_sub):
    """Capacity the point arrays of `step_points` need: per gear one fuel-free point, the engine torque
    grid and full load."""
    return p.ratios.shape[0] * (1 + n_sub * (p.eng_t.shape[0] - 1) + 2)


def max_points(params: Params) -> int:
    return points_capacity(params, ENGINE_SUBDIVISIONS)


@njit(cache=True, nogil=True)
def step_points(P, v, stopped, rho, dt, p, b, n_sub, gear, mode, t_ice, t_em, fuel, de):
    """Fill the arrays with the feasible operating points of one step; returns how many.

    P: W wheel power, v: m/s mean speed, rho: kg/m^3 air density (the engine's full load), dt: s. Arrays of
    length `max_points`. A standstill step has one point (neutral, nothing drawn); a moving step no point if
    the drivetrain cannot meet it.
    """
    if stopped or v <= 0.0:
        gear[0] = 0
        mode[0] = MODE_STANDSTILL
        t_ice[0] = 0.0
        t_em[0] = 0.0
        fuel[0] = 0.0
        de[0] = 0.0
        return 1
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    n = 0
    n_e = p.eng_t.shape[0]
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        lo, _hi, t_req = electric_range(P, v, g, dt, p, b, tk, pk)      # fills tk/pk at this speed
        w = shaft_speed(v, ratio, p.r_wheel)
        tm_max = motor_nodes(w, p, tk, pk)
        if lo == lo:
            tm = electric_torque(lo, t_req, tm_max, dt, p, b, tk, pk)
            if tm == tm:
                gear[n] = g + 1
                mode[n] = MODE_ELECTRIC
                t_ice[n] = 0.0
                t_em[n] = tm
                fuel[n] = 0.0
                de[n] = lo
                n += 1
        if P <= 0.0:
            continue      # braking: the engine stays off
        te_max = engine_torque_max(w, rho, p)
        if te_max < 0.0 or tm_max < 0.0:
            continue
        n_grid = n_sub * (n_e - 1) + 1       # the map's torque axis, each interval cut n_sub times
        for i in range(n_grid + 1):
            if i < n_grid:
                j = min(i // n_sub, n_e - 2)
                te = p.eng_t[j] + (p.eng_t[j + 1] - p.eng_t[j]) * (i - j * n_sub) / n_sub
                if te >= te_max:
                    continue          # above full load: the last point is full load itself
            else:
                te = te_max
            f, d, tm = hybrid_at_engine_torque(t_req, w, te, dt, te_max, tm_max, p, b, tk, pk)
            if f < INF and p.p_batt_min * dt <= d <= p.p_batt_max * dt:
                gear[n] = g + 1
                mode[n] = MODE_HYBRID
                t_ice[n] = te
                t_em[n] = tm
                fuel[n] = f
                de[n] = d
                n += 1
    return n


WINDOW_TOL = 1e-6      # J a point may leave the battery's usable window by and still count as inside it


@njit(cache=True, nogil=True)
def least_outside(de, n, e, e_min, e_max):
    """Index of the point among the first n whose battery energy after the step, e - de[i] (J), lies
    least outside [e_min, e_max]: what a strategy takes when none keeps the window."""
    worst, ib = INF, -1
    for i in range(n):
        e1 = e - de[i]
        out = e_min - e1 if e1 < e_min else e1 - e_max
        if out < worst:
            worst, ib = out, i
    return ib


@njit(cache=True, nogil=True)
def efficient_engine_torque(w, rho, p):
    """Engine torque (N m) of the least brake-specific fuel consumption at shaft speed w (rad/s) on the
    map's torque columns up to full load in air of density rho (kg/m^3); -1 if the engine cannot run at w."""
    te_max = engine_torque_max(w, rho, p)
    if te_max <= 0.0:
        return -1.0
    best, t_best = INF, -1.0
    for j in range(1, p.eng_t.shape[0] + 1):
        te = p.eng_t[j] if j < p.eng_t.shape[0] else te_max
        if te > te_max:
            te = te_max
        bsfc = engine_fuel_rate(te, w, rho, p) / (te * w)
        if bsfc < best:
            best, t_best = bsfc, te
        if te >= te_max:
            break
    return t_best


class StepPoints:
    """Reusable buffers for `step_points` (one per strategy instance)."""

    def __init__(self, params: Params):
        self.params = params
        m = max_points(params)
        self.gear = np.empty(m, np.int64)
        self.mode = np.empty(m, np.int64)
        self.t_ice = np.empty(m)
        self.t_em = np.empty(m)
        self.fuel = np.empty(m)
        self.de = np.empty(m)
        self.n = 0

    def fill(self, power: float, speed: float, stopped: bool, dt: float, air_density: float, energy: float) -> int:
        """The points of a step (see `step_points`; air_density kg/m^3) from battery energy `energy` (J, the
        battery's state, `battery_at`; kept as `self.battery`). A traction demand beyond the drivetrain gets
        the points of the highest power it meets at that speed (best effort, `self.best_effort` True)."""
        self.battery = battery_at(float(energy), self.params)
        args = (float(speed), bool(stopped), float(air_density), float(dt), self.params, self.battery,
                ENGINE_SUBDIVISIONS,
                self.gear, self.mode, self.t_ice, self.t_em, self.fuel, self.de)
        self.n = step_points(float(power), *args)
        self.best_effort = False
        if self.n == 0 and power > 0.0:
            lo, hi = 0.0, float(power)
            for _ in range(20):             # to ~1e-6 of the demand
                mid = 0.5 * (lo + hi)
                if step_points(mid, *args) > 0:
                    lo = mid
                else:
                    hi = mid
            self.n = step_points(lo, *args)
            self.best_effort = True
        return self.n

    def setpoint(self, i: int) -> tuple[int, int, float, float]:
        """(gear, mode, engine torque N m, motor torque N m) of point i."""
        return int(self.gear[i]), int(self.mode[i]), float(self.t_ice[i]), float(self.t_em[i])


@njit(cache=True, nogil=True)
def step_end_speed(power, speed, dt, p):
    """Upper estimate of the speed (m/s) an accelerating step of mean wheel power `power` (W) and mean
    speed `speed` (m/s) ends at: the mean plus half a step at the acceleration the power alone gives
    (road load neglected, so it is an upper bound on level and uphill roads); `speed` when braking."""
    if power <= 0.0 or speed <= 0.0:
        return speed
    return speed + 0.5 * dt * power / (p.mass_eff * speed)


@njit(cache=True, nogil=True)
def torque_reserve(gear, t_em, mode, n, speed, power, dt, p, b, full_battery_reserve, out):
    """out[i]: point i leaves the motor a reserve for the driver's correction within the step (at least
    RESERVE_NM and RESERVE_SHARE of its torque limit, either direction) at the step's mean speed (m/s) and
    at the speed it ends at (step_end_speed of its mean wheel power, W, over dt s), and a hybrid point's
    engine stays below its top speed there. In traction (power > 0) the battery must also give the motor
    BATTERY_RESERVE_NM more at both speeds (full_battery_reserve: the motor's whole reserve): an electric
    point at the battery's current limit fell short of the demand within its step (friction brakes cover a
    braking step's shortfall). b: the battery (`battery_at`)."""
    v_end = step_end_speed(power, speed, dt, p)
    for i in range(n):
        g = gear[i]
        if g < 1:
            out[i] = True
            continue
        ratio = p.ratios[g - 1]
        w = shaft_speed(speed, ratio, p.r_wheel)
        w_end = shaft_speed(v_end, ratio, p.r_wheel)
        tmax = motor_torque_max(w, p)
        reserve = max(RESERVE_NM, RESERVE_SHARE * tmax)
        need = abs(t_em[i]) + reserve
        ok = (tmax >= need and motor_torque_max(w_end, p) >= need
              and (mode[i] != MODE_HYBRID or w_end <= p.eng_wmax))
        if ok and power > 0.0:
            more = t_em[i] + (reserve if full_battery_reserve else BATTERY_RESERVE_NM)
            ok = motor_battery_power(more, w, p, b) < INF and motor_battery_power(more, w_end, p, b) < INF
        out[i] = ok

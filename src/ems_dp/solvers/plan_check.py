"""Re-evaluation of a plan with the exact backward model, step by step, at the demand it was made for.

`check_plan` takes each step's set-point (gear, mode, engine and motor torque) and evaluates it with the
model at the step's actual wheel power and speed: the request torque in that gear, the engine and motor
speeds, every limit, the battery energy change and the fuel. It is what the planner promises (no
infeasible set-point leaves it) and what the tests hold every solver to.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.errors import EmsDpError
from ems_dp.plan import FLAG_BEYOND_DRIVETRAIN, FLAG_SPEED_BEYOND_TABLE, Plan
from ems_dp.solvers.gear_state import dwell_steps, early_shifts, step_gears
from ems_dp.vehicle.demand import Demand
from ems_dp.vehicle.metrics import engine_starts, shift_steps
from ems_dp.vehicle.model import (
    battery_at,
    engine_fuel_rate,
    engine_torque_max,
    gearbox_input_torque,
    motor_battery_power,
    motor_torque_max,
    shaft_speed,
)
from ems_dp.vehicle.params import INF, MODE_HYBRID, MODE_STANDSTILL, Params

# violation bits per step
V_GEAR = 1            # gear outside 1..G for a moving step, or not 0 at standstill
V_ENGINE_SPEED = 2    # engine coupled outside its speed range
V_ENGINE_TORQUE = 4   # engine torque below 0 or above full load (or non-zero with the engine off)
V_MOTOR = 8           # motor above its speed or torque limit, or the battery beyond a power limit
V_BALANCE = 16        # engine + motor torque differs from the request (traction), or exceeds it (braking)
V_MODE = 32           # mode inconsistent with the step (driving at standstill, standstill while moving)
V_ENGINE_ALTITUDE = 64    # engine torque within the map's full load but above the one at the step's air density
V_DWELL = 128         # a gear shift before `transmission.min_dwell` allows it (gear_state)


@njit(cache=True, nogil=True)
def _check_kernel(power, speed, stopped, rho, gear, mode, t_ice, t_em, energy, dt, p, tol, out_de, out_fuel,
                  out_res, out_viol):
    for k in range(power.shape[0]):
        out_de[k] = 0.0
        out_fuel[k] = 0.0
        out_res[k] = 0.0
        out_viol[k] = 0
        if stopped[k]:
            if mode[k] != MODE_STANDSTILL or t_ice[k] != 0.0 or t_em[k] != 0.0:
                out_viol[k] |= V_MODE
            continue
        if mode[k] == MODE_STANDSTILL:
            out_viol[k] |= V_MODE
            continue
        g = gear[k]
        if g < 1 or g > p.ratios.shape[0]:
            out_viol[k] |= V_GEAR
            continue
        ratio = p.ratios[g - 1]
        v = speed[k]
        w = shaft_speed(v, ratio, p.r_wheel)
        t_req = gearbox_input_torque(power[k] / v * p.r_wheel, g - 1, w, p)
        te = t_ice[k]
        tm = t_em[k]
        if mode[k] == MODE_HYBRID:
            tmax_e = engine_torque_max(w, rho[k], p)
            if tmax_e < 0.0:
                out_viol[k] |= V_ENGINE_SPEED
            elif te < -tol or te > engine_torque_max(w, p.eng_rho_ref, p) + tol:
                out_viol[k] |= V_ENGINE_TORQUE
            elif te > tmax_e + tol:
                out_viol[k] |= V_ENGINE_ALTITUDE
            f = engine_fuel_rate(min(max(te, 0.0), max(tmax_e, 0.0)), min(max(w, p.eng_wmin), p.eng_wmax), rho[k],
                                 p)
            out_fuel[k] = f * dt if f < INF else INF
        elif te != 0.0:
            out_viol[k] |= V_ENGINE_TORQUE
        tmax_m = motor_torque_max(w, p)
        if tmax_m < 0.0 or abs(tm) > tmax_m + tol:
            out_viol[k] |= V_MOTOR
        b = battery_at(energy[k], p)    # the battery at the step's planned start state
        pb = motor_battery_power(max(min(tm, tmax_m), -tmax_m), w, p, b) if tmax_m >= 0.0 else INF
        if not pb < INF:
            out_viol[k] |= V_MOTOR
        out_de[k] = pb * dt
        res = te + tm - t_req
        out_res[k] = res
        # traction: the drivetrain delivers the request; braking: friction brakes may take the rest
        if t_req >= 0.0 or mode[k] == MODE_HYBRID:
            if abs(res) > tol:
                out_viol[k] |= V_BALANCE
        elif res < -tol or tm > tol:
            out_viol[k] |= V_BALANCE


VIOLATIONS = {V_GEAR: "gear", V_ENGINE_SPEED: "engine speed", V_ENGINE_TORQUE: "engine torque",
              V_MOTOR: "motor/battery limit", V_BALANCE: "torque balance", V_MODE: "mode",
              V_ENGINE_ALTITUDE: "engine torque above the full load at altitude", V_DWELL: "shift within the dwell"}


@dataclass
class PlanCheck:
    """Exact re-evaluation of a plan's steps (arrays per step, SI)."""

    d_energy: np.ndarray        # J, battery-energy change the set-point really draws (+ = discharge)
    fuel: np.ndarray            # kg, fuel it really burns
    residual: np.ndarray        # N m, engine + motor torque minus the request at the gearbox input
    violations: np.ndarray      # V_* bits
    planned_d_energy: np.ndarray  # J, what the plan predicted per step
    planned_fuel: np.ndarray    # kg

    @property
    def energy_error(self) -> np.ndarray:
        """J per step, exact minus planned battery-energy change."""
        return self.d_energy - self.planned_d_energy

    @property
    def energy_error_total(self) -> float:
        """J over the plan: how far the exact final battery energy is below the predicted one."""
        return float(np.sum(self.energy_error))

    @property
    def n_violations(self) -> int:
        return int(np.count_nonzero(self.violations))

    def count(self, bit: int) -> int:
        """Steps with violation `bit` (V_*)."""
        return int(np.count_nonzero(self.violations & bit))

    def describe_violations(self, limit: int = 5) -> str:
        bad = np.flatnonzero(self.violations)
        parts = []
        for k in bad[:limit]:
            names = [n for b, n in VIOLATIONS.items() if self.violations[k] & b]
            parts.append(f"step {k}: {', '.join(names)}")
        more = f" (+{bad.size - limit} more)" if bad.size > limit else ""
        return "; ".join(parts) + more


def check_plan(params: Params, demand: Demand, plan: Plan, torque_tol: float = 1e-3,
               engine_on: bool = False, last_gear: int = 0) -> PlanCheck:
    """Re-evaluate every step of `plan` (solved for `demand`, starting at its step 0) with the exact model
    (engine_on: the engine's state before the first step, for the fuel of engine starts; last_gear: the
    gear engaged before it, for the charge of gear shifts).

    Steps the plan flags as beyond the drivetrain or the tables are checked at the demand they were
    planned for only for feasibility, not balance (they are best effort by definition).
    """
    if plan.n_steps != demand.n_steps:
        raise EmsDpError(f"plan has {plan.n_steps} steps, the demand {demand.n_steps}")
    n = demand.n_steps
    de = np.empty(n)
    fuel = np.empty(n)
    res = np.empty(n)
    viol = np.empty(n, np.int64)
    _check_kernel(np.ascontiguousarray(demand.power, float), np.ascontiguousarray(demand.speed, float),
                  np.ascontiguousarray(demand.stopped), np.ascontiguousarray(demand.air_density, float),
                  np.ascontiguousarray(plan.gear, np.int64),
                  np.ascontiguousarray(plan.mode, np.int64), np.ascontiguousarray(plan.t_ice, float),
                  np.ascontiguousarray(plan.t_em, float), np.ascontiguousarray(plan.soc[:-1], float) * params.e_cap,
                  demand.dt, params, torque_tol, de, fuel, res, viol)
    fuel += params.eng_start * engine_starts(plan.mode, engine_on)   # each start's fuel, in its step
    fuel += params.gear_shift * shift_steps(plan.gear, last_gear)    # and each shift's
    d = dwell_steps(params, demand.dt)
    if d > 1:
        feas = step_gears(demand.power, demand.speed, demand.stopped, demand.air_density, demand.dt, params)
        viol[early_shifts(plan.gear, feas, d, last_gear)] |= V_DWELL
    best_effort = (plan.flags & (FLAG_BEYOND_DRIVETRAIN | FLAG_SPEED_BEYOND_TABLE)) != 0
    viol[best_effort] &= ~V_BALANCE
    return PlanCheck(d_energy=de, fuel=fuel, residual=res, violations=viol,
                     planned_d_energy=-np.diff(plan.soc) * params.e_cap, planned_fuel=np.asarray(plan.fuel, float))

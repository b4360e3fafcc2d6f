"""Lookup tables of the LT-DP, paper section 3.1 (eq. 22-29), and their on-disk cache.

For every wheel power P (W), vehicle speed v (m/s) and battery-energy change per step dE = m *
energy_step (eq. 24), the table holds the gear of the least-fuel split with the engine on (eq. 22) that
realises exactly that dE. That gear is the discrete, expensive part of the decision (it needs the model
in every gear); the continuous part, the torques and the fuel of a given gear at a given dE (eq. 23, 26),
is one motor inversion and one engine lookup, which the online solve evaluates exactly at the step's own
power and speed for the gears of the neighbouring table entries. The paper stores the fuel and torques
too and corrects them for the rounding of P and v (eq. 37-39); interpolating stored fuel instead costs
about 1 % of a step's fuel at low speed, far more than the 0.03 % the method is judged by. The fuel-free
(electric) edges are not stored either: one motor evaluation per gear, computed exactly online (eq. 25).
Storing and reusing built tables is table_cache.py's job.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.config import SolverConfig
from ems_dp.vehicle.model import (
    ac_power_for_battery,
    air_density,
    electric_range,
    engine_fuel_row,
    engine_torque_max,
    motor_torque_max,
    nominal_battery,
    shaft_speed,
    split_start,
    split_walk,
)
from ems_dp.vehicle.params import AIR_CONSTANT, INF, Params

TABLE_FORMAT = 4
TABLE_ARRAYS = ("gear", "feasible")   # the arrays a Tables holds per cell (saved by table_cache)
AXES = ("power", "speed", "air_density")   # and its axes


@dataclass
class Tables:
    """LT-DP lookup tables. `gear` is indexed [air density, power, speed, m], `feasible` [air density, power,
    speed]."""

    power: np.ndarray      # W, wheel-power axis
    speed: np.ndarray      # m/s, speed axis (index 0 = standstill)
    air_density: np.ndarray  # kg/m^3, falling: the engine's full load at each row (one row: no derating)
    m_min: int             # dE index of the m = 0 column: dE = (m_min + im) * energy_step
    energy_step: float     # J
    dt: float              # s
    gear: np.ndarray       # int8, gear 1..G of the least-fuel engine-on split (0 = none)
    feasible: np.ndarray   # bool: some edge (engine-on or electric) meets the demand
    key: str = ""          # config hash
    build_seconds: float = 0.0

    @property
    def n_m(self) -> int:
        return self.gear.shape[3]

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, a).nbytes for a in TABLE_ARRAYS)

    def describe(self) -> str:
        mb = self.nbytes / 1e6
        rho = (f" x {len(self.air_density)} air density ({self.air_density[0]:.3g}..{self.air_density[-1]:.3g}"
               f" kg/m^3)" if len(self.air_density) > 1 else "")
        return (f"tables {self.gear.shape[1]} power x {self.gear.shape[2]} speed x {self.n_m} dE{rho} "
                f"({self.power[0] / 1e3:g}..{self.power[-1] / 1e3:g} kW, 0..{self.speed[-1] * 3.6:g} km/h, "
                f"dE {self.m_min * self.energy_step / 1e3:g}..{(self.m_min + self.n_m - 1) * self.energy_step / 1e3:g}"
                f" kJ), {mb:.1f} MB, key {self.key[:12]}")


def table_axes(solver: SolverConfig):
    t = solver["tables"]
    n_p = int(round((t["power_max"] - t["power_min"]) / t["power_step"])) + 1
    power = t["power_min"] + t["power_step"] * np.arange(n_p)
    n_v = int(round(t["speed_max_kmh"] / t["speed_step_kmh"])) + 1
    speed = t["speed_step_kmh"] * np.arange(n_v) / 3.6
    return power, speed


def air_density_axis(params: Params, solver: SolverConfig) -> np.ndarray:
    """Air densities (kg/m^3, falling) of the tables' rows: those of 0, step, .. >= elevation_max m where the
    engine's full load falls with altitude, else the one density at which it holds everywhere."""
    if params.eng_derate == 0 or params.air_model == AIR_CONSTANT:
        return np.array([params.eng_rho_ref])
    t = solver["tables"]
    n = int(math.ceil(t["elevation_max"] / t["elevation_step"] - 1e-9)) + 1
    return np.array([air_density(i * t["elevation_step"], params) for i in range(n)])


def energy_axis(params: Params, dt: float, de: float):
    """m range covering the battery's largest charge to largest discharge in one step (+1 margin)."""
    m_min = int(np.floor(params.p_batt_min * dt / de)) - 1
    m_max = int(np.ceil(params.p_batt_max * dt / de)) + 1
    return m_min, m_max - m_min + 1


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------

@njit(cache=True, nogil=True)
def build_cell(P, v, rho, dt, de_step, m_min, p, b, tk, pk, frow, best, gear):
    """Fill one (P, v) cell at air density rho (kg/m^3) with the gear of the least-fuel engine-on edge per m;
    returns whether any edge (engine-on or electric) meets the demand, with battery b (`nominal_battery`).
    best: scratch of length n_m."""
    n_m = gear.shape[0]
    for im in range(n_m):
        best[im] = INF
        gear[im] = 0
    if v <= 0.0:
        return P == 0.0
    feasible = False
    for g in range(p.ratios.shape[0]):
        ratio = p.ratios[g]
        lo_e, _, t_req = electric_range(P, v, g, dt, p, b, tk, pk)   # fills tk/pk at this gear's speed
        if lo_e == lo_e:
            feasible = True
        w = shaft_speed(v, ratio, p.r_wheel)
        te_max = engine_torque_max(w, rho, p)
        tm_max = motor_torque_max(w, p)
        if te_max < 0.0 or tm_max < 0.0:
            continue
        lo = max(t_req - te_max, -tm_max)
        hi = min(t_req, tm_max)
        if lo > hi:
            continue
        engine_fuel_row(w, p, frow)
        jm, t_min, p_min = split_start(lo, hi, tk, pk)
        je = frow.shape[0] - 2
        for im in range(n_m):
            pb = (m_min + im) * de_step / dt
            if pb > p.p_batt_max or pb < p.p_batt_min:
                continue
            fr, _, _, jm, je = split_walk(ac_power_for_battery(pb, p, b), t_req, hi, t_min, p_min, tk, pk, frow,
                                          p.eng_t, jm, je)
            if fr * dt < best[im]:
                best[im] = fr * dt
                gear[im] = g + 1
                feasible = True
    return feasible


@njit(cache=True, nogil=True)
def build_kernel(power, speed, rho, dt, de_step, m_min, p, gear, feasible):
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    frow = np.empty(p.eng_t.shape[0])
    best = np.empty(gear.shape[3])
    b = nominal_battery(p)
    for ir in range(rho.shape[0]):
        for iv in range(speed.shape[0]):
            for ip in range(power.shape[0]):
                feasible[ir, ip, iv] = build_cell(power[ip], speed[iv], rho[ir], dt, de_step, m_min, p, b, tk, pk,
                                                  frow, best, gear[ir, ip, iv])


def build_tables(params: Params, solver: SolverConfig, key: str = "", progress=None) -> Tables:
    """Compute the lookup tables for one vehicle configuration (a few seconds with numba)."""
    t0 = time.perf_counter()
    power, speed = table_axes(solver)
    dt, de = solver["time_step"], solver["energy_step"]
    rho = air_density_axis(params, solver)
    m_min, n_m = energy_axis(params, dt, de)
    n_r, n_p, n_v = len(rho), len(power), len(speed)
    gear = np.empty((n_r, n_p, n_v, n_m), np.int8)
    feasible = np.zeros((n_r, n_p, n_v), np.bool_)
    if progress:
        progress(f"building lookup tables {n_r} x {n_p} x {n_v} x {n_m} ...")
    build_kernel(power, speed, rho, dt, de, m_min, params, gear, feasible)
    tab = Tables(power=power, speed=speed, air_density=rho, m_min=m_min, energy_step=de, dt=dt, gear=gear,
                 feasible=feasible, key=key)
    tab.build_seconds = time.perf_counter() - t0
    return tab

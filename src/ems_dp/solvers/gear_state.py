"""The gear as a state: a cost per gear shift and a minimum dwell time (`transmission.shift_fuel`,
`transmission.min_dwell`), the drivability terms Nuesch, Elbert, Flankl, Onder and Guzzella (Energies
2014) add to the DP of a parallel hybrid.

The state before a step is the last gear engaged (1..G; a stop keeps it; none before the first) and the
steps since the last shift, `age` 1..D (D = dwell_steps; age D means the dwell has passed). The rules,
used alike by the standard DP, LT-DP's gear choice (ltdp/gear_sequence.py), plan_check and the execution at
the measured demand:
- a step in a gear other than the last one engaged is a shift (metrics.is_gear_shift) and costs
  `gear_shift` kg; the first engagement of a trip is none;
- a shift is allowed once the dwell has passed (age >= D), or where the engaged gear has no operating
  point in the step (`gear_feasible`: the demand forces it);
- after a shift age = 1, after any other step (a stop too) min(age + 1, D).

With both terms at 0 (the default and the paper's problem) no solver carries the state.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ems_dp.vehicle.metrics import is_gear_shift
from ems_dp.vehicle.model import (
    electric_range,
    engine_torque_max,
    motor_nodes,
    nominal_battery,
    shaft_speed,
)
from ems_dp.vehicle.params import Params

NO_GEAR = 0      # last gear before the first engagement


def dwell_steps(params: Params, dt: float) -> int:
    """D: steps a gear stays engaged after a shift before the next one is allowed (1: no minimum)."""
    return max(1, int(math.ceil(params.gear_dwell / dt - 1e-9)))


def carries_gear(params: Params, dt: float) -> bool:
    """Whether the solvers carry the gear as a state (a shift costs something or a dwell is required)."""
    return params.gear_shift > 0.0 or dwell_steps(params, dt) > 1


@njit(cache=True, nogil=True)
def next_age(age, shifted, d):
    """Steps since the last shift after a step (see the module doc)."""
    return 1 if shifted else min(age + 1, d)


@njit(cache=True, nogil=True)
def shift_allowed(age, d, held_ok):
    """Whether a step may shift: the dwell has passed, or the engaged gear cannot meet the step."""
    return age >= d or not held_ok


@njit(cache=True, nogil=True)
def gear_feasible(P, v, stopped, rho, g, dt, p, b, tk, pk):
    """Whether gear index g (0-based) has an operating point at wheel power P (W) and speed v (m/s) in air
    of density rho (kg/m^3): the motor alone (with the brakes when braking), or the engine coupled within
    its speed range with the motor taking part of the request. A standstill step has none (neutral)."""
    if stopped or v <= 0.0:
        return False
    lo, _hi, t_req = electric_range(P, v, g, dt, p, b, tk, pk)
    if lo == lo:
        return True
    if P <= 0.0:
        return False
    w = shaft_speed(v, p.ratios[g], p.r_wheel)
    te_max = engine_torque_max(w, rho, p)
    tm_max = motor_nodes(w, p, tk, pk)
    if te_max < 0.0 or tm_max < 0.0:
        return False
    return max(t_req - te_max, -tm_max) <= min(t_req, tm_max)


@njit(cache=True, nogil=True)
def _step_gears(power, speed, stopped, rho, dt, p, out):
    n_t = p.mot_t.shape[0]
    tk = np.empty(2 * n_t - 1)
    pk = np.empty(2 * n_t - 1)
    b = nominal_battery(p)
    for k in range(power.shape[0]):
        for g in range(p.ratios.shape[0]):
            out[k, g] = gear_feasible(power[k], speed[k], stopped[k], rho[k], g, dt, p, b, tk, pk)


def step_gears(power, speed, stopped, rho, dt: float, params: Params) -> np.ndarray:
    """bool [K, G]: gear_feasible of every step and gear (with the tables' battery, `nominal_battery`: the
    rule does not depend on the state)."""
    out = np.zeros((len(power), len(params.ratios)), np.bool_)
    _step_gears(np.ascontiguousarray(power, float), np.ascontiguousarray(speed, float),
                np.ascontiguousarray(stopped, np.bool_), np.ascontiguousarray(rho, float), float(dt), params, out)
    return out


def early_shifts(gear: np.ndarray, feasible: np.ndarray, d: int, last_gear: int = NO_GEAR) -> np.ndarray:
    """bool per step: a shift the dwell does not allow (the rules above; the dwell taken as passed before
    the first step). feasible: step_gears."""
    gear = np.asarray(gear, int)
    out = np.zeros(gear.size, np.bool_)
    last, age = int(last_gear), d
    for k, g in enumerate(gear):
        shifted = is_gear_shift(last, int(g))
        out[k] = shifted and not shift_allowed(age, d, bool(feasible[k, last - 1]))
        age = next_age(age, shifted, d)
        if g > 0:
            last = int(g)
    return out

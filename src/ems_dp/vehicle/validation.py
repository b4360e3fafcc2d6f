"""Validators for data crossing the system boundary (route predictions, battery states, set-points).

Each returns None when the input is acceptable, or a one-line reason that names the offending field.
They are pure functions so that the ROS callbacks, the replay tool and the tests share them.
"""
from __future__ import annotations

import math

import numpy as np

from ems_dp.vehicle.params import MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL, Params
from ems_dp.vehicle.route import MAX_ELEVATION, MAX_SIN_SLOPE, MAX_SPEED

MAX_ROUTE_SAMPLES = 200_000
MAX_TRIP_STEPS = 1_000_000      # the furthest drive step an input may name (11.6 days at 1 s): what per-step
                                # records of a trip may grow to
DEMAND_AHEAD_MAX = 2            # steps a driver demand may be ahead of the clock's step (/clock and the demand
                                # travel on different topics); one far ahead would refuse the later ones


def _bad_index(a: np.ndarray, mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_route(speed, elevation, slope, time_step: float, expected_time_step: float,
                start_time: float, max_speed: float = MAX_SPEED) -> str | None:
    """Route prediction arrays: finite, in range, consistent lengths, time step of the tables.

    max_speed (m/s): the highest speed the planner can plan for (the tables' top speed).
    """
    if not (isinstance(time_step, float) and math.isfinite(time_step)) or time_step <= 0:
        return f"time_step must be finite and > 0, got {time_step}"
    if abs(time_step - expected_time_step) > 1e-9:
        return f"time_step {time_step:g} s differs from the planner's {expected_time_step:g} s"
    if not math.isfinite(start_time):
        return f"start_time must be finite, got {start_time}"
    v = np.asarray(speed, dtype=float)
    n = v.size
    if n < 2:
        return f"speed needs at least 2 samples, got {n}"
    if n > MAX_ROUTE_SAMPLES:
        return f"speed has {n} samples, more than {MAX_ROUTE_SAMPLES}"
    if not np.all(np.isfinite(v)):
        return f"speed[{_bad_index(v, ~np.isfinite(v))}] is not finite"
    if np.any(v < 0):
        i = _bad_index(v, v < 0)
        return f"speed[{i}] = {v[i]:g} m/s is negative"
    if np.any(v > max_speed):
        i = _bad_index(v, v > max_speed)
        return f"speed[{i}] = {v[i]:g} m/s is above the planner's {max_speed:g} m/s ({max_speed * 3.6:g} km/h)"
    e = np.asarray(elevation, dtype=float)
    s = np.asarray(slope, dtype=float)
    if e.size == 0 and s.size == 0:
        return "slope or elevation (or both) must be given"
    for name, arr in (("elevation", e), ("slope", s)):
        if arr.size == 0:
            continue
        if arr.size != n:
            return f"{name} has {arr.size} samples, speed has {n}"
        if not np.all(np.isfinite(arr)):
            return f"{name}[{_bad_index(arr, ~np.isfinite(arr))}] is not finite"
        if name == "slope" and np.any(np.abs(arr) > MAX_SIN_SLOPE):
            i = _bad_index(arr, np.abs(arr) > MAX_SIN_SLOPE)
            return f"slope[{i}] = {arr[i]:g} is outside +-{MAX_SIN_SLOPE:.4f} (sin of a 50 % grade)"
        if name == "elevation" and np.any(np.abs(arr) > MAX_ELEVATION):
            i = _bad_index(arr, np.abs(arr) > MAX_ELEVATION)
            return f"elevation[{i}] = {arr[i]:g} m is implausible"
    return None


def check_soc_window(params: Params, soc_initial, soc_final) -> str | None:
    """A planning request's initial SOC and final-SOC target: finite and inside the usable window."""
    lo, hi = params.e_min / params.e_cap, params.e_max / params.e_cap
    for name, s in (("initial SOC", soc_initial), ("final SOC target", soc_final)):
        if isinstance(s, bool) or not (isinstance(s, (int, float)) and math.isfinite(s)):
            return f"{name} must be a finite number, got {s!r}"
        if not lo - 1e-12 <= s <= hi + 1e-12:
            return f"{name} {s:g} is outside the usable window [{lo:g}, {hi:g}]"
    return None


def check_soc_target(params: Params, soc_target) -> str | None:
    """A final-SOC target set as a parameter: inside the loaded vehicle's usable window (the parameter's
    declared range, 0..1, knows no vehicle)."""
    lo, hi = params.e_min / params.e_cap, params.e_max / params.e_cap
    if not lo - 1e-12 <= soc_target <= hi + 1e-12:
        return f"soc_target {soc_target:g} is outside the vehicle's usable SOC window [{lo:g}, {hi:g}]"
    return None


def check_percentage(soc) -> str | None:
    """A measured SOC (sensor_msgs/BatteryState.percentage, 0..1): a finite number in [0, 1]."""
    if isinstance(soc, bool) or not isinstance(soc, (int, float, np.floating, np.integer)):
        return f"percentage is not a number ({soc!r})"
    soc = float(soc)
    if not math.isfinite(soc):
        return f"percentage is not finite ({soc})"
    if not 0.0 <= soc <= 1.0:
        return f"percentage {soc:g} is outside [0, 1]"
    return None


def check_setpoint(gear: int, mode: int, engine_torque: float, motor_torque: float, params: Params) -> str | None:
    """A set-point the powertrain can physically attempt (limits checked at their maxima)."""
    n_g = len(params.ratios)
    if mode not in (MODE_STANDSTILL, MODE_ELECTRIC, MODE_HYBRID):
        return f"mode {mode} is unknown"
    if not 0 <= gear <= n_g:
        return f"gear {gear} is not in 0..{n_g}"
    if mode != MODE_STANDSTILL and gear == 0:
        return "gear 0 (neutral) with a driving mode"
    for name, t, lim in (("engine_torque", engine_torque, params.eng_tmax),
                         ("motor_torque", motor_torque, params.mot_tmax)):
        if not math.isfinite(t):
            return f"{name} is not finite ({t})"
        if abs(t) > lim * 1.05:
            return f"{name} {t:g} N m exceeds the limit {lim:g} N m"
    if engine_torque < -1e-6:
        return f"engine_torque {engine_torque:g} N m is negative"
    if mode != MODE_HYBRID and engine_torque > 1e-6:
        return f"engine_torque {engine_torque:g} N m with the engine off"
    return None


MAX_WHEEL_POWER = 5e6   # W, plausibility bound of a driver's wheel-power request


AIR_DENSITY_RANGE = (0.05, 2.0)     # kg/m^3 of a measured ambient air density: 0 .. ~20 km up to -60 C at sea level


def check_demand(power, speed, stopped, max_speed: float = MAX_SPEED, air_density: float = 0.0) -> str | None:
    """A driver demand (DriverDemand.msg): finite wheel power (W) within +-MAX_WHEEL_POWER, mean speed
    (m/s) finite in [0, max_speed], a standstill without traction, the air density (kg/m^3) 0 (not
    measured) or within AIR_DENSITY_RANGE."""
    for name, x in (("wheel_power", power), ("speed", speed), ("air_density", air_density)):
        if isinstance(x, bool) or not isinstance(x, (int, float, np.floating, np.integer)) or not math.isfinite(x):
            return f"{name} must be a finite number, got {x!r}"
    if abs(power) > MAX_WHEEL_POWER:
        return f"wheel_power {power:g} W is implausible (beyond +-{MAX_WHEEL_POWER:g} W)"
    if not 0.0 <= speed <= max_speed:
        return f"speed {speed:g} m/s is outside [0, {max_speed:g}]"
    if stopped and power > 1e-6:
        return f"wheel_power {power:g} W at standstill"
    if air_density != 0.0 and not AIR_DENSITY_RANGE[0] <= air_density <= AIR_DENSITY_RANGE[1]:
        return (f"air_density {air_density:g} kg/m^3 is outside [{AIR_DENSITY_RANGE[0]:g}, {AIR_DENSITY_RANGE[1]:g}]"
                f" (0: not measured)")
    return None

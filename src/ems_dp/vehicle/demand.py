"""Per-step power demand of a drive, paper eq. 30-33.

Step k runs from sample k to k+1. Speed, slope and elevation are averaged over the step (eq. 30, 31),
the acceleration is the step's finite difference, the air density is that of the step's mean elevation,
and the wheel power is F_wheel(v_mean, a, slope, rho) * v_mean (eq. 32). A step whose mean speed is
below STANDSTILL_SPEED is a standstill: brakes hold the car, engine off, no traction power.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.vehicle.model import air_density, road_force
from ems_dp.vehicle.params import Params
from ems_dp.vehicle.route import Drive

STANDSTILL_SPEED = 0.5 / 3.6  # m/s (0.5 km/h: below half the default 1 km/h table step)


@dataclass(frozen=True)
class Demand:
    """Per-step demand arrays, length n_steps (SI)."""

    dt: float                # s
    speed: np.ndarray        # m/s, step mean (eq. 30)
    accel: np.ndarray        # m/s^2
    sin_slope: np.ndarray    # -, step mean (eq. 31)
    air_density: np.ndarray  # kg/m^3, at the step's mean elevation
    force: np.ndarray        # N, wheel force (eq. 1)
    power: np.ndarray        # W, wheel power (eq. 32)
    stopped: np.ndarray      # bool, standstill step

    @property
    def n_steps(self) -> int:
        return len(self.speed)

    def slice(self, k0: int, k1: int | None = None) -> "Demand":
        s = slice(k0, k1)
        return Demand(self.dt, self.speed[s], self.accel[s], self.sin_slope[s], self.air_density[s],
                      self.force[s], self.power[s], self.stopped[s])


def step_demand(speed_samples, sin_slope_samples, dt: float, params: Params, elevation_samples=None) -> Demand:
    """Demand for the steps between consecutive samples of speed (m/s), sin(slope) and elevation (m above
    sea level; None: the configured default elevation)."""
    v = np.asarray(speed_samples, float)
    s = np.asarray(sin_slope_samples, float)
    h = np.full(v.shape, params.elevation_default) if elevation_samples is None \
        else np.asarray(elevation_samples, float)
    vm = 0.5 * (v[1:] + v[:-1])
    sm = 0.5 * (s[1:] + s[:-1])
    a = np.diff(v) / dt
    stopped = vm < STANDSTILL_SPEED
    rho, f = np.empty(vm.shape), np.empty(vm.shape)
    _road_load(vm, a, sm, 0.5 * (h[1:] + h[:-1]), params, rho, f)
    pw = np.where(stopped, 0.0, f * vm)
    return Demand(dt=dt, speed=vm, accel=a, sin_slope=sm, air_density=rho, force=f, power=pw, stopped=stopped)


@njit(cache=True, nogil=True)
def _road_load(v, a, sin_slope, elevation, p, rho, force):
    """Air density (kg/m^3) and wheel force (N) of each step, into rho and force."""
    for k in range(v.shape[0]):
        rho[k] = air_density(elevation[k], p)
        force[k] = road_force(v[k], a[k], sin_slope[k], rho[k], p)


def drive_elevation(drive: Drive, params: Params) -> np.ndarray:
    """Elevation above sea level at each sample, m: the drive's own, or relative to the default elevation
    where the drive gives only a grade."""
    return drive.elevation if drive.absolute_elevation else drive.elevation + params.elevation_default


def drive_demand(drive: Drive, params: Params) -> Demand:
    """Demand for every step of a drive."""
    return step_demand(drive.speed, drive.sin_slope, drive.dt, params, drive_elevation(drive, params))

"""Rule-based charge-depleting / charge-sustaining strategy (CD-CS), the industry baseline.

- Charge depleting, while the SOC is above target + soc_band: electric first. The fuel-free point that
  draws the least battery energy (in braking: the most regeneration); the engine only where no
  fuel-free point meets the demand, and then the point with the least fuel (the motor at its limit).
- Charge sustaining, below that: the engine runs when the wheel power exceeds `engine_on_power`, when
  no fuel-free point meets the demand, or while recharging (started when the SOC falls below
  target - soc_band, ended when it is back at the target). It runs at its efficient torque line (the
  least brake-specific consumption at its speed; below the target at least the request, so the battery
  only charges, in a gear where the engine can give it) in the highest gear that keeps it at or above
  `engine_speed_min_rpm`, the motor taking the rest. Braking regenerates.

Among the points it may take, the rule takes one that leaves the motor a torque reserve for the driver's
correction within the step (step_points.torque_reserve, as the planner's per-step decisions do) where one
exists, the battery giving that whole reserve too (the planner's decisions ask less of it: they price the
battery): an electric point at the battery's current limit fell short of the demand within the step (2 of
1000 fallback steps under overload). A controller: one decision per step from the step's demand and the
measured SOC. It is also the simulated powertrain's fallback rule when set-points are missing or invalid.
"""
from __future__ import annotations

import math

import numpy as np

from ems_dp.config import SolverConfig
from ems_dp.solvers.step_points import StepPoints, efficient_engine_torque, torque_reserve
from ems_dp.vehicle.model import shaft_speed
from ems_dp.vehicle.params import MODE_HYBRID, Params

RPM = 2 * math.pi / 60


class ChargeDepletingSustaining:
    """CD-CS controller (see the module doc)."""

    name = "cdcs"

    def __init__(self, params: Params, dt: float, soc_band: float = 0.04, engine_on_power: float = 10e3,
                 engine_speed_min_rpm: float = 1500.0):
        self.params = params
        self.dt = float(dt)
        self.band = float(soc_band)
        self.p_on = float(engine_on_power)
        self.w_min = float(engine_speed_min_rpm) * RPM
        self.points = StepPoints(params)
        self._ok = np.zeros(self.points.gear.shape[0], np.bool_)
        self.reset(0.5, 0.3)

    @classmethod
    def from_config(cls, params: Params, solver: SolverConfig) -> "ChargeDepletingSustaining":
        c = solver["strategies"]["cdcs"]
        return cls(params, solver["time_step"], c["soc_band"], c["engine_on_power"], c["engine_speed_min_rpm"])

    def reset(self, soc_initial: float, soc_target: float) -> None:
        """A new trip (soc_initial is not needed by the rule; kept for the controller interface)."""
        self.soc_target = float(soc_target)
        self.charging = False

    def depleting(self, soc: float) -> bool:
        """Whether the rule is in charge depletion at this SOC."""
        return soc > self.soc_target + self.band

    def decide(self, power: float, speed: float, stopped: bool, soc: float, progress: float = 0.0, *,
               air_density: float):
        """(gear, mode, t_ice N m, t_em N m) for one step, or None if no point meets the demand (air_density:
        kg/m^3, the engine's full load)."""
        pts = self.points
        n = pts.fill(power, speed, stopped, self.dt, air_density, soc * self.params.e_cap)
        if n == 0:
            return None
        fuel, de, mode = pts.fuel[:n], pts.de[:n], pts.mode[:n]
        ok = self._ok[:n]
        if power > 0.0:     # (braking: the friction brakes take what the motor does not)
            torque_reserve(pts.gear, pts.t_em, pts.mode, n, float(speed), float(power), self.dt, self.params,
                           pts.battery, True, ok)
        else:
            ok[:] = True
        electric = _prefer(np.flatnonzero(mode != MODE_HYBRID), ok)      # fuel-free (and the standstill point)
        hybrid = _prefer(np.flatnonzero(mode == MODE_HYBRID), ok)
        ev = int(electric[np.argmin(de[electric])]) if electric.size else -1
        if ev >= 0 and not ok[ev] and hybrid.size and ok[hybrid[0]]:
            ev = -1     # electric only at a limit: the engine helps (in charge depletion, the least fuel)
        if self.depleting(soc):
            self.charging = False
            if ev >= 0:
                return pts.setpoint(ev)
            cand = hybrid if hybrid.size else np.arange(n)
            return pts.setpoint(int(cand[np.lexsort((de[cand], fuel[cand]))[0]]))
        if soc < self.soc_target - self.band:
            self.charging = True
        elif soc >= self.soc_target:
            self.charging = False
        if ev >= 0 and (power <= 0.0 or (power <= self.p_on and not self.charging)):
            return pts.setpoint(ev)
        if hybrid.size == 0:
            return pts.setpoint(ev) if ev >= 0 else None
        return pts.setpoint(self._efficient_point(hybrid, float(speed), soc < self.soc_target, air_density))

    def _efficient_point(self, hybrid: np.ndarray, v: float, sustain: bool, rho: float) -> int:
        """The engine-on point nearest the efficient torque line (sustain: not below the request, and only
        gears where the engine can cover it, if any), in the highest gear at or above the minimum engine
        speed (else the fastest-turning gear available)."""
        pts, p = self.points, self.params
        if sustain:
            covered = hybrid[pts.de[hybrid] <= 0.0]
            if covered.size:
                hybrid = covered
        gears = pts.gear[hybrid]
        speeds = {g: shaft_speed(v, p.ratios[g - 1], p.r_wheel) for g in np.unique(gears)}
        fast = [g for g, w in speeds.items() if w >= self.w_min]
        g = max(fast) if fast else max(speeds, key=speeds.get)
        cand = hybrid[gears == g]
        t_eff = efficient_engine_torque(speeds[g], rho, p)
        if sustain:     # the motor does not discharge: engine torque >= request (t_ice + t_em)
            t_eff = max(t_eff, float(np.max(pts.t_ice[cand] + pts.t_em[cand])))
        return int(cand[np.argmin(np.abs(pts.t_ice[cand] - t_eff))])


def _prefer(idx: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """The points of idx that have ok (a torque reserve), or all of idx if none has."""
    good = idx[ok[idx]]
    return good if good.size else idx

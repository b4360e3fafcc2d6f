"""Equivalent consumption minimisation: constant-factor ECMS (offline, bisected) and adaptive ECMS.

Each step takes the operating point (operating_points.step_points) that minimises
    fuel + s * dE / LHV
(fuel kg, dE J of internal battery energy, > 0 discharging, s the dimensionless equivalence factor),
among the points that keep the battery energy inside its usable window.

- `ECMS`: one constant s for the whole trip, found by bisection on the backward model so that the trip
  ends at the final-SOC target (the best constant-factor ECMS, with perfect knowledge of the trip). It is
  a planner with the same `solve` as LT-DP and returns a Plan.
- `AdaptiveECMS`: a controller; s is adapted from SOC feedback towards a reference falling linearly with
  the distance driven, s = s0 + kp (SOC_ref - SOC) + ki * integral(SOC_ref - SOC) dt: the PI form of
  Onori, Serrao and Rizzoni, "Adaptive equivalent consumption minimization strategy for hybrid electric
  vehicles", ASME DSCC 2010, with the distance-based reference used for plug-in hybrids (e.g. Tulpule,
  Marano and Rizzoni, "Energy management for plug-in hybrid electric vehicles using equivalent
  consumption minimisation strategy", Int. J. Electric and Hybrid Vehicles, 2010). Needs the trip length,
  no speed prediction.
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from ems_dp.config import SolverConfig
from ems_dp.errors import InfeasibleError
from ems_dp.plan import STATUS_OK, STATUS_TARGET_ADJUSTED, Plan, PlanStats, Solver
from ems_dp.solvers.step_points import WINDOW_TOL, ENGINE_SUBDIVISIONS, StepPoints, least_outside, step_points
from ems_dp.vehicle.demand import Demand
from ems_dp.vehicle.model import battery_at
from ems_dp.vehicle.params import INF, Params


@njit(cache=True, nogil=True)
def pick(fuel, de, n, lam, e, e_min, e_max):
    """Index of the point minimising fuel + lam * de (lam kg/J) that keeps e - de inside [e_min, e_max];
    if none does, the one that leaves the window least. -1 if n == 0."""
    best, ib = INF, -1
    for i in range(n):
        e1 = e - de[i]
        if e1 < e_min - WINDOW_TOL or e1 > e_max + WINDOW_TOL:
            continue
        c = fuel[i] + lam * de[i]
        if c < best:
            best, ib = c, i
    if ib >= 0 or n == 0:
        return ib
    return least_outside(de, n, e, e_min, e_max)


@njit(cache=True, nogil=True)
def ecms_pass(power, speed, stopped, rho, dt, p, n_sub, lam, e0, g, md, te, tm, f, d, out_gear, out_mode, out_tice,
              out_tem, out_fuel, energy):
    """Drive the demand steps with lam[k] (kg/J) on the backward model; fills the set-points, fuel per
    step (kg) and the battery energy at each step boundary (J, length K + 1). g..d: the point buffers
    (operating_points.StepPoints). Returns the first step no point meets, or -1."""
    m = out_gear.shape[0]
    energy[0] = e0
    bad = -1
    for k in range(m):
        n = step_points(power[k], speed[k], stopped[k], rho[k], dt, p, battery_at(energy[k], p), n_sub, g, md, te, tm,
                        f, d)
        i = pick(f, d, n, lam[k], energy[k], p.e_min, p.e_max)
        if i < 0:
            if bad < 0:
                bad = k
            out_gear[k], out_mode[k], out_tice[k], out_tem[k], out_fuel[k] = 0, 0, 0.0, 0.0, 0.0
            energy[k + 1] = energy[k]
            continue
        out_gear[k], out_mode[k], out_tice[k], out_tem[k], out_fuel[k] = g[i], md[i], te[i], tm[i], f[i]
        energy[k + 1] = energy[k] - d[i]
    return bad


class ECMS:
    """Constant-factor ECMS as a planner: `solve` bisects the factor so the trip ends at the target."""

    name = "ecms"

    def __init__(self, params: Params, dt: float, factor_min: float = 0.0, factor_max: float = 10.0,
                 soc_tolerance: float = 1e-4):
        self.params = params
        self.dt = float(dt)
        self.factor_min, self.factor_max = float(factor_min), float(factor_max)
        self.soc_tolerance = float(soc_tolerance)
        pts = StepPoints(params)
        self._scratch = (pts.gear, pts.mode, pts.t_ice, pts.t_em, pts.fuel, pts.de)

    @classmethod
    def from_config(cls, params: Params, solver: SolverConfig) -> "ECMS":
        c = solver["strategies"]["ecms"]
        return cls(params, solver["time_step"], c["factor_min"], c["factor_max"], c["soc_tolerance"])

    def warm_up(self, preallocate_steps: int = 0) -> None:
        """Compile the kernels (a 4-step drive)."""
        from ems_dp.vehicle.demand import step_demand
        d = step_demand(np.full(5, 10.0), np.zeros(5), self.dt, self.params)
        mid = 0.5 * (self.params.e_min + self.params.e_max) / self.params.e_cap
        self.solve(d, mid, mid, on_unreachable="nearest")

    def run(self, demand: Demand, soc_initial: float, factor: float, factor_after: float | None = None,
            switch: int = 0):
        """One pass with factor s (from step `switch` on: factor_after): (gear, mode, t_ice, t_em, fuel,
        energy, first unmet step or -1)."""
        K = demand.n_steps
        out = (np.empty(K, np.int64), np.empty(K, np.int64), np.empty(K), np.empty(K), np.empty(K),
               np.empty(K + 1))
        lam = np.full(K, factor / self.params.lhv)
        if factor_after is not None:
            lam[switch:] = factor_after / self.params.lhv
        bad = ecms_pass(np.ascontiguousarray(demand.power, float), np.ascontiguousarray(demand.speed, float),
                        np.ascontiguousarray(demand.stopped), np.ascontiguousarray(demand.air_density, float),
                        self.dt, self.params, ENGINE_SUBDIVISIONS,
                        lam, soc_initial * self.params.e_cap, *self._scratch, *out)
        return (*out, bad)

    def solve(self, demand: Demand, soc_initial: float, soc_final: float, start_step: int = 0,
              on_unreachable: str = "raise", engine_on: bool = False) -> Plan:
        """Plan the demand with the constant factor that ends the trip at soc_final (or just above it).

        The final SOC rises with the factor; bisection brackets the factor [lo, hi] where the trip's end
        crosses the target. The final SOC is a step function of the factor (points switch together), so
        the last bracket is closed by running hi up to a switch step and lo after it, the switch step
        bisected too (the SOC is monotone in it); the plan's factor is hi. If even factor_max ends below
        the target, or factor_min above it, the plan is made with that bound: status target_adjusted
        ("raise": InfeasibleError). engine_on is accepted for the planner's interface; ECMS charges no
        start fuel.
        """
        t0 = time.perf_counter()
        p = self.params
        target = soc_final * p.e_cap
        tol = self.soc_tolerance * p.e_cap
        lo, hi = self.factor_min, self.factor_max
        runs = 0
        r_hi = self.run(demand, soc_initial, hi)
        runs += 1
        status, message = STATUS_OK, ""
        if r_hi[5][-1] < target - tol:
            best = r_hi
            factor = hi
            status = STATUS_TARGET_ADJUSTED
            message = (f"final SOC {soc_final:.4f} unreachable with equivalence factor <= {hi:g}: "
                       f"planned to {r_hi[5][-1] / p.e_cap:.4f}")
        else:
            r_lo = self.run(demand, soc_initial, lo)
            runs += 1
            if r_lo[5][-1] >= target - tol:
                best, factor = r_lo, lo
                if r_lo[5][-1] > target + tol:
                    status = STATUS_TARGET_ADJUSTED
                    message = (f"even factor {lo:g} ends at SOC {r_lo[5][-1] / p.e_cap:.4f}, above the target "
                               f"{soc_final:.4f}")
            else:
                best, factor, done = r_hi, hi, False
                while hi - lo > 1e-4 * (1.0 + hi):
                    mid = 0.5 * (lo + hi)
                    r = self.run(demand, soc_initial, mid)
                    runs += 1
                    if r[5][-1] >= target - tol:
                        best, factor, hi = r, mid, mid
                        if r[5][-1] <= target + tol:
                            done = True
                            break
                    else:
                        lo = mid
                if not done:        # close the step: hi before the switch step, lo after it
                    a, b = 0, demand.n_steps      # switch a (all lo) ends below the target, b (all hi) above
                    while b - a > 1:
                        m = (a + b) // 2
                        r = self.run(demand, soc_initial, hi, lo, m)
                        runs += 1
                        if r[5][-1] >= target - tol:
                            b, best = m, r
                        else:
                            a = m
                        if target - tol <= r[5][-1] <= target + tol:
                            break
        if status != STATUS_OK and on_unreachable == "raise":
            raise InfeasibleError(message)
        gear, mode, t_ice, t_em, fuel, energy, bad = best
        flags = np.zeros(demand.n_steps, np.int64)
        if bad >= 0:
            message = (message + "; " if message else "") + f"step {bad}: no operating point meets the demand"
        plan = Plan(solver=Solver.ECMS, start_step=start_step, dt=self.dt, gear=gear, mode=mode, t_ice=t_ice, t_em=t_em,
                    soc=energy / p.e_cap, fuel=fuel, flags=flags, soc_target=soc_final,
                    soc_target_used=float(energy[-1] / p.e_cap) if status != STATUS_OK else soc_final,
                    status=status, message=message,
                    stats=PlanStats(equivalence_factor=factor, bisection_passes=runs))
        plan.solve_seconds = time.perf_counter() - t0
        return plan


class AdaptiveECMS:
    """A-ECMS controller: one decision per step from the measured SOC and the distance driven."""

    name = "aecms"

    def __init__(self, params: Params, dt: float, factor_initial: float = 2.2, kp: float = 5.0, ki: float = 0.01,
                 factor_min: float = 0.0, factor_max: float = 10.0):
        self.params = params
        self.dt = float(dt)
        self.s0, self.kp, self.ki = float(factor_initial), float(kp), float(ki)
        self.s_min, self.s_max = float(factor_min), float(factor_max)
        self.points = StepPoints(params)
        self.reset(0.5, 0.3)

    @classmethod
    def from_config(cls, params: Params, solver: SolverConfig) -> "AdaptiveECMS":
        c = solver["strategies"]["aecms"]
        return cls(params, solver["time_step"], c["factor_initial"], c["kp"], c["ki"], c["factor_min"],
                   c["factor_max"])

    def reset(self, soc_initial: float, soc_target: float) -> None:
        """A new trip from soc_initial to soc_target."""
        self.soc_initial, self.soc_target = float(soc_initial), float(soc_target)
        self.integral = 0.0
        self.factor = self.s0

    def soc_reference(self, progress: float) -> float:
        """SOC reference at `progress` (distance driven / trip distance, 0..1)."""
        return self.soc_initial - (self.soc_initial - self.soc_target) * min(max(progress, 0.0), 1.0)

    def decide(self, power: float, speed: float, stopped: bool, soc: float, progress: float = 0.0, *,
               air_density: float):
        """(gear, mode, t_ice N m, t_em N m) for one step, or None if no point meets the demand (air_density:
        kg/m^3, the engine's full load)."""
        err = self.soc_reference(progress) - soc
        self.integral += err * self.dt
        s = self.s0 + self.kp * err + self.ki * self.integral
        self.factor = min(max(s, self.s_min), self.s_max)
        pts = self.points
        n = pts.fill(power, speed, stopped, self.dt, air_density, soc * self.params.e_cap)
        p = self.params
        i = pick(pts.fuel, pts.de, n, self.factor / p.lhv, soc * p.e_cap, p.e_min, p.e_max)
        return pts.setpoint(i) if i >= 0 else None

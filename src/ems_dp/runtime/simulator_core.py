"""The simulated powertrain without ROS: forward model, set-point checks and the safe fallback rule.

When a set-point is missing, late or invalid, the step runs on a fallback. Once a valid set-point has
brought the planner's price of battery energy (its equivalence factor), the fallback decides as the
planner's execution does at a constant price (execution.choose: the least fuel + price x dE among the
step's operating points, with the torque reserve), the price corrected towards the SOC the planner's last
plan predicted for the step (its SOC trajectory, where the simulator has the plan; else the SOC that
set-point predicted) (PricedFallback): a planner that restarts, misses a few seconds or does not come back
leaves the car on its own plan's terms, to the plan's final SOC. Before any price, and where the price is
not a number, the rule-based CD-CS strategy (rule_based.ChargeDepletingSustaining, the same rule `ems-dp
compare --strategies cdcs` evaluates): it needs nothing but the step's demand and the SOC, depletes
electric-first down to its target and sustains there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ems_dp.contract import DriverDemand, Event, SetPoint
from ems_dp.runtime.execution import PRICE_MAX, choose
from ems_dp.solvers.rule_based import ChargeDepletingSustaining
from ems_dp.solvers.step_points import StepPoints, torque_reserve
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import (
    N_OUT,
    O_ERR2,
    O_ERRMAX,
    O_EVENTS,
    O_PBATT,
    O_TEM,
    O_TFRIC,
    O_TICE,
    O_W,
    S_DIST,
    DriverGains,
    ForwardModel,
)
from ems_dp.vehicle.metrics import is_gear_shift
from ems_dp.vehicle.params import MODE_HYBRID, MODE_STANDSTILL, Params
from ems_dp.vehicle.route import Drive
from ems_dp.vehicle.validation import check_setpoint

FALLBACK_SOC_TARGET = 0.3     # -, default SOC the fallback rule depletes to, then sustains
# equivalence factor per unit SOC the priced fallback adds below the SOC the last set-point predicted (the
# A-ECMS gain of solver.yaml): over a planner's restart of seconds it holds the plan's state
FALLBACK_PRICE_KP = 5.0


class PricedFallback:
    """The fallback at the planner's last price (see the module doc)."""

    def __init__(self, params: Params, dt: float, price_max: float = PRICE_MAX):
        self.params = params
        self.dt = float(dt)
        self.price_max = float(price_max)
        self.points = StepPoints(params)
        self._ok = np.ones(self.points.gear.size, np.bool_)
        self.factor = float("nan")    # -, the last valid set-point's equivalence factor
        self.soc_ref = float("nan")   # -, the SOC it predicted
        self.plan: tuple[int, np.ndarray] | None = None    # the last plan's first step, SOC per step boundary

    def update(self, sp: SetPoint) -> None:
        """Take the price of a valid set-point (one without a finite price leaves the last one)."""
        f, soc = float(sp.equivalence_factor), float(sp.soc_predicted)
        if math.isfinite(f) and f >= 0.0:
            self.factor = f
            self.soc_ref = soc if math.isfinite(soc) else float("nan")

    def follow(self, start_step: int, soc) -> None:
        """Take the last plan's SOC trajectory: soc[i] (-) at the boundary before step start_step + i
        (checked by the caller: plan_trajectory_error)."""
        self.plan = (int(start_step), np.array(soc, float))     # (one assignment: a node's thread reads it)

    def reference(self, step: int) -> float:
        """The SOC (-) the fallback steers to at the end of `step`: the last plan's there (its final SOC past
        its end), else the last set-point's prediction (NaN if none)."""
        plan = self.plan
        if plan is not None and step >= plan[0]:
            return float(plan[1][min(step - plan[0] + 1, plan[1].size - 1)])
        return self.soc_ref

    @property
    def priced(self) -> bool:
        return math.isfinite(self.factor)

    def decide(self, power: float, speed: float, stopped: bool, soc: float, engine_on: bool, *,
               air_density: float, step: int = -1):
        """(gear, mode, t_ice N m, t_em N m) for step `step` at the price, or None if no point meets the
        demand."""
        p, pts = self.params, self.points
        ref = self.reference(step)
        s = self.factor + (FALLBACK_PRICE_KP * (ref - soc) if math.isfinite(ref) else 0.0)
        s = min(max(s, 0.0), self.price_max)
        e = soc * p.e_cap
        n = pts.fill(power, speed, stopped, self.dt, air_density, e)
        if n == 0:
            return None
        ok = self._ok
        torque_reserve(pts.gear, pts.t_em, pts.mode, n, float(speed), float(power), self.dt, p, pts.battery, False,
                       ok)
        none = np.zeros(1)
        j = choose(pts.fuel, pts.de, pts.mode, n, e, p.e_min, p.e_max, 0.0, none, none, none, bool(engine_on),
                   p.eng_start, s / p.lhv, self.price_max / p.lhv, ok)
        return pts.setpoint(j) if j >= 0 else None


def plan_trajectory_error(start_step: int, soc, n_steps: int) -> str | None:
    """Why a plan's SOC trajectory (soc per step boundary from step start_step) cannot steer the fallback
    of a drive of n_steps steps, or None."""
    soc = np.asarray(soc, float)
    if not 0 <= start_step < n_steps:
        return f"start_step {start_step} is not a step of the drive (0..{n_steps - 1})"
    if soc.ndim != 1 or not 2 <= soc.size <= n_steps - start_step + 1:
        return f"soc has {soc.size} values: a plan from step {start_step} has 2..{n_steps - start_step + 1}"
    if not np.all(np.isfinite(soc)) or soc.min() < 0.0 or soc.max() > 1.0:
        return "soc holds values outside 0..1"
    return None


@dataclass
class StepReport:
    """What happened in one simulated step."""

    step: int                  # index of the step just completed
    fallback: bool
    reason: str                # why the fallback was used ("" if not)
    gear: int
    mode: int
    out: list = field(default_factory=list)


@dataclass(frozen=True)
class PowertrainState:
    """The simulated powertrain after a step (ems_dp_msgs/PowertrainState's fields), SI units."""

    step: int                     # steps driven
    time: float                   # s, drive time at the step boundary
    speed: float                  # m/s
    speed_target: float           # m/s, the trace's speed there
    distance: float               # m
    soc: float                    # -
    fuel_used: float              # kg
    engine_speed: float           # rad/s (0 with the engine off)
    engine_torque: float          # N m
    motor_speed: float            # rad/s
    motor_torque: float           # N m
    friction_brake_torque: float  # N m at the wheels
    battery_power: float          # W, internal, > 0 discharging
    gear: int
    mode: int                     # contract.Mode
    events: int                   # contract.Event flags of the last step
    fallback: bool                # the last step ran on the fallback rule
    fallback_steps: int
    finished: bool


class SimulatorCore:
    """Closed-loop plant: applies set-points (or the fallback) to the forward model step by step."""

    def __init__(self, params: Params, drive: Drive, soc_initial: float, substeps: int = 10,
                 gains: DriverGains | None = None, fallback: ChargeDepletingSustaining | None = None,
                 fallback_soc_target: float = FALLBACK_SOC_TARGET):
        """fallback: the rule for steps without a valid set-point (default CD-CS with default settings,
        depleting to fallback_soc_target)."""
        self.params = params
        self.drive = drive
        self.fallback = fallback or ChargeDepletingSustaining(params, drive.dt)
        self.fallback.reset(soc_initial, fallback_soc_target)
        self.priced = PricedFallback(params, drive.dt)
        self.priced_fallback_steps = 0    # fallback steps decided at the planner's last price
        self.model = ForwardModel(params, drive, soc_initial, substeps, gains)
        self.demand = drive_demand(drive, params)
        self.fallback_steps = 0
        self.invalid_setpoints = 0
        self.missing_setpoints = 0
        self.unmet_traction_steps = 0     # steps the powertrain fell short of the driver's demand
        self.speed_max_error = 0.0        # m/s, largest gap between the vehicle and the trace
        self._err2 = 0.0
        self.gear_shifts = 0              # changes between two gears (not into or out of neutral)
        self._gear = 0
        self.last: StepReport | None = None

    @property
    def speed_rms_error(self) -> float:
        """m/s, RMS gap between the vehicle and the trace over the steps driven (internal steps)."""
        n = self.model.k * self.model.substeps
        return float((self._err2 / n) ** 0.5) if n else 0.0

    def driver_demand(self, step: int | None = None) -> DriverDemand:
        """The driver's request for `step` (default: the next step to run): the trace's wheel power and
        mean speed over the step, what the powertrain must deliver (the PI driver corrects only the gap)."""
        k = self.model.k if step is None else int(step)
        d = self.demand
        return DriverDemand(step=k, power=float(d.power[k]), speed=float(d.speed[k]), stopped=bool(d.stopped[k]),
                            air_density=float(d.air_density[k]))

    @property
    def step(self) -> int:
        """Next step to run (= steps completed)."""
        return self.model.k

    @property
    def done(self) -> bool:
        return self.model.done

    def run_step(self, setpoint: SetPoint | None) -> StepReport:
        """Run the next step with `setpoint` or the fallback rule if it is None or invalid."""
        k = self.model.k
        reason = ""
        if setpoint is None:
            reason = "missing"
            self.missing_setpoints += 1
        else:
            why = check_setpoint(int(setpoint.gear), int(setpoint.mode), float(setpoint.t_ice),
                                 float(setpoint.t_em), self.params)
            if why:
                reason = f"invalid: {why}"
                self.invalid_setpoints += 1
        if reason:
            d = self.demand
            sp = None
            if self.priced.priced:
                sp = self.priced.decide(float(d.power[k]), float(d.speed[k]), bool(d.stopped[k]), self.model.soc,
                                        self.model.engine_on, air_density=float(d.air_density[k]), step=k)
                self.priced_fallback_steps += sp is not None
            if sp is None:
                sp = self.fallback.decide(float(d.power[k]), float(d.speed[k]), bool(d.stopped[k]), self.model.soc,
                                          float(self.model.state[S_DIST]) / max(self.drive.distance, 1e-9),
                                          air_density=float(d.air_density[k]))
            gear, mode, t_ice, t_em = sp if sp is not None else (0, MODE_STANDSTILL, 0.0, 0.0)
            self.fallback_steps += 1
        else:
            self.priced.update(setpoint)
            gear, mode = int(setpoint.gear), int(setpoint.mode)
            t_ice, t_em = float(setpoint.t_ice), float(setpoint.t_em)
        out = self.model.step(gear, mode, t_ice, t_em)
        self.unmet_traction_steps += bool(int(out[O_EVENTS]) & Event.UNMET_TRACTION)
        self.speed_max_error = max(self.speed_max_error, float(out[O_ERRMAX]))
        self._err2 += float(out[O_ERR2])
        if gear > 0:
            self.gear_shifts += is_gear_shift(self._gear, gear)
            self._gear = gear
        self.last = StepReport(step=k, fallback=bool(reason), reason=reason, gear=gear, mode=mode,
                               out=out.tolist())
        return self.last

    def state(self) -> "PowertrainState":
        """Current powertrain state (after the last step), SI units."""
        m = self.model
        k = m.k
        out = self.last.out if self.last else [0.0] * N_OUT
        gear = self.last.gear if self.last else 0
        mode = self.last.mode if self.last else MODE_STANDSTILL
        return PowertrainState(
            step=k, time=float(self.drive.time[min(k, self.drive.n_steps)]), speed=float(m.speed),
            speed_target=float(self.drive.speed[min(k, self.drive.n_steps)]), distance=float(m.state[S_DIST]),
            soc=float(m.soc), fuel_used=float(m.fuel), engine_speed=out[O_W] if mode == MODE_HYBRID else 0.0,
            engine_torque=out[O_TICE], motor_speed=out[O_W], motor_torque=out[O_TEM],
            friction_brake_torque=out[O_TFRIC], battery_power=out[O_PBATT], gear=int(gear), mode=int(mode),
            events=int(out[O_EVENTS]), fallback=bool(self.last.fallback) if self.last else False,
            fallback_steps=self.fallback_steps, finished=bool(m.done))

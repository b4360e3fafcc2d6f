"""The simulated powertrain without ROS: forward model, set-point checks and the safe fallback rule.

When a set-point is missing, late or invalid, the step runs on `fallback_setpoint`, a simple
charge-sustaining rule that needs nothing but the current speed demand and SOC: electric below a power
threshold while the battery has margin, engine on (and charging when the SOC is low) otherwise, the
highest gear that keeps the engine above a comfortable speed, regeneration when braking.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from .contract import SetPoint
from .forward_model import (O_EVENTS, O_PBATT, O_TEM, O_TFRIC, O_TICE, O_W, DriverGains, ForwardModel)
from .model import (MODE_ELECTRIC, MODE_HYBRID, MODE_STANDSTILL, Params, engine_torque_max,
                    motor_torque_max, request_torque, shaft_speed)
from .power_demand import drive_demand
from .route import Drive
from .validation import check_setpoint

FALLBACK_ENGINE_SPEED = 157.0   # rad/s (1500 rpm): lowest engine speed the rule picks a gear for
FALLBACK_EV_POWER = 15e3        # W, electric driving below this wheel power while SOC has margin
FALLBACK_SOC_MARGIN = 0.05      # -, above soc_min
FALLBACK_CHARGE_TORQUE = 20.0   # N m of extra engine torque to recharge when the SOC is low


def fallback_setpoint(params: Params, v_mean: float, power: float, stopped: bool, soc: float):
    """Charge-sustaining rule: (gear, mode, engine torque, motor torque) for one step."""
    if stopped:
        return 0, MODE_STANDSTILL, 0.0, 0.0
    n_g = len(params.ratios)
    gear = 1
    for g in range(n_g, 0, -1):
        w = shaft_speed(v_mean, params.ratios[g - 1], params.r_wheel)
        if w >= FALLBACK_ENGINE_SPEED and motor_torque_max(w, params) >= 0:
            gear = g
            break
    ratio = params.ratios[gear - 1]
    w = shaft_speed(v_mean, ratio, params.r_wheel)
    t_req = request_torque(power / max(v_mean, 0.1) * params.r_wheel, ratio, params.eta_trans)
    soc_low = soc < params.e_min / params.e_cap + FALLBACK_SOC_MARGIN
    tmax_e = engine_torque_max(w, params)
    if power <= 0.0 or tmax_e < 0.0 or (power < FALLBACK_EV_POWER and not soc_low):
        return gear, MODE_ELECTRIC, 0.0, t_req
    t_ice = min(max(t_req + (FALLBACK_CHARGE_TORQUE if soc_low else 0.0), 0.0), tmax_e)
    return gear, MODE_HYBRID, t_ice, t_req - t_ice


@dataclass
class StepReport:
    """What happened in one simulated step."""

    step: int                  # index of the step just completed
    fallback: bool
    reason: str                # why the fallback was used ("" if not)
    gear: int
    mode: int
    out: list = field(default_factory=list)


class SimulatorCore:
    """Closed-loop plant: applies set-points (or the fallback) to the forward model step by step."""

    def __init__(self, params: Params, drive: Drive, soc_initial: float, substeps: int = 10,
                 gains: DriverGains | None = None):
        self.params = params
        self.drive = drive
        self.model = ForwardModel(params, drive, soc_initial, substeps, gains)
        self.demand = drive_demand(drive, params)
        self.fallback_steps = 0
        self.invalid_setpoints = 0
        self.missing_setpoints = 0
        self.last: StepReport | None = None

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
            gear, mode, t_ice, t_em = fallback_setpoint(self.params, float(d.speed[k]), float(d.power[k]),
                                                        bool(d.stopped[k]), self.model.soc)
            self.fallback_steps += 1
        else:
            gear, mode = int(setpoint.gear), int(setpoint.mode)
            t_ice, t_em = float(setpoint.t_ice), float(setpoint.t_em)
        out = self.model.step(gear, mode, t_ice, t_em)
        self.last = StepReport(step=k, fallback=bool(reason), reason=reason, gear=gear, mode=mode,
                               out=out.tolist())
        return self.last

    def state(self) -> dict:
        """Current powertrain state (after the last step), SI units."""
        m = self.model
        k = m.k
        out = self.last.out if self.last else [0.0] * 9
        gear = self.last.gear if self.last else 0
        mode = self.last.mode if self.last else MODE_STANDSTILL
        return {"step": k, "time": float(self.drive.time[min(k, self.drive.n_steps)]), "speed": m.speed,
                "speed_target": float(self.drive.speed[min(k, self.drive.n_steps)]),
                "distance": float(m.state[3]), "soc": m.soc, "fuel_used": m.fuel,
                "engine_speed": out[O_W] if mode == MODE_HYBRID else 0.0, "engine_torque": out[O_TICE],
                "motor_speed": out[O_W], "motor_torque": out[O_TEM], "friction_brake_torque": out[O_TFRIC],
                "battery_power": out[O_PBATT], "gear": gear, "mode": mode, "events": int(out[O_EVENTS]),
                "fallback": bool(self.last.fallback) if self.last else False,
                "fallback_steps": self.fallback_steps, "finished": m.done}

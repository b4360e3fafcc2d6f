"""Forward (causal) vehicle simulation with a PI driver, paper section 4.

The driver compares the vehicle speed with the cycle speed and corrects the torque request with a PI
law. The planned gear and engine torque are applied as they are; the planned motor torque is the
feed-forward and the driver's correction goes to the motor, as in the paper. Regeneration is limited by
the motor and the battery, friction brakes take the rest. The vehicle is integrated with a finer internal
step than the plan (`substeps` per plan step), the road slope is looked up at the vehicle's own
position, and every saturation is counted rather than hidden.

`ForwardModel.step()` advances one plan step and is what the simulated powertrain node calls;
`simulate()` runs a whole plan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .model import (INF, MODE_HYBRID, Params, battery_internal_power, engine_fuel_rate,
                    engine_torque_max, inverter_dc_power, motor_loss, motor_torque_max)
from .route import Drive, distance_profile
from .setpoints import Plan

# event bits per step
EV_CLUTCH_SLIP = 1       # vehicle below the engine's coupled speed: clutch slips at the minimum speed
EV_ENGINE_CLAMPED = 2    # planned engine torque above full load at the actual speed
EV_MOTOR_SATURATED = 4   # motor torque or battery power limit reached
EV_UNMET_TRACTION = 8    # demand above what engine + motor deliver: the vehicle falls behind

# state vector indices
S_SPEED, S_ENERGY, S_FUEL, S_DIST, S_INTEG = range(5)
# per-step output indices
O_TICE, O_TEM, O_TFRIC, O_W, O_PBATT, O_ERR2, O_ERRMAX, O_EVENTS, O_FUELRATE = range(9)
N_OUT = 9


@njit(cache=True, nogil=True)
def _motor_pbatt(t, w, p):
    p_ac = t * w + motor_loss(t, w, p)
    return battery_internal_power(inverter_dc_power(p_ac, p.eta_inv), p)


@njit(cache=True, nogil=True)
def _limit_motor(t, w, p):
    """Motor torque within torque and battery limits (bisection towards 0). Returns (t, saturated)."""
    tmax = motor_torque_max(w, p)
    if tmax < 0.0:
        return 0.0, t != 0.0
    sat = False
    if t > tmax:
        t = tmax
        sat = True
    elif t < -tmax:
        t = -tmax
        sat = True
    if _motor_pbatt(t, w, p) < INF:
        return t, sat
    lo = 0.0
    hi = t
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _motor_pbatt(mid, w, p) < INF:
            lo = mid
        else:
            hi = mid
    return lo, True


@njit(cache=True, nogil=True)
def advance(state, v_cyc0, v_cyc1, gear, mode, t_ice_plan, t_em_plan, dist_axis, slope_axis, dt, n_sub,
            kp, ki, i_lim, p, out):
    """Advance the vehicle by one plan step of dt seconds in n_sub internal steps."""
    h = dt / n_sub
    for i in range(N_OUT):
        out[i] = 0.0
    events = 0
    n_g = p.ratios.shape[0]
    for i in range(n_sub):
        tau = (i + 1.0) / n_sub
        v_cyc = v_cyc0 + (v_cyc1 - v_cyc0) * tau
        v = state[S_SPEED]
        if v_cyc <= 0.0 and v < 0.05:
            # stopped: brakes hold the car, engine off, nothing consumed
            state[S_SPEED] = 0.0
            state[S_INTEG] = 0.0
            out[O_ERRMAX] = max(out[O_ERRMAX], v)
            continue
        g = gear
        if g < 1 or g > n_g:
            g = 1  # creeping on a standstill plan step: motor in first gear
        ratio = p.ratios[g - 1]
        w = v / p.r_wheel * ratio
        # slope at the vehicle's own position
        s = state[S_DIST]
        if s <= dist_axis[0]:
            sin_a = slope_axis[0]
        elif s >= dist_axis[-1]:
            sin_a = slope_axis[-1]
        else:
            j = np.searchsorted(dist_axis, s) - 1
            f = (s - dist_axis[j]) / (dist_axis[j + 1] - dist_axis[j])
            sin_a = slope_axis[j] + f * (slope_axis[j + 1] - slope_axis[j])
        cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
        # PI driver on the speed error, as a wheel-force correction, mapped to the gearbox input
        err = v_cyc - v
        integ = state[S_INTEG] + err * h
        integ = min(max(integ, -i_lim), i_lim)
        f_corr = p.mass_eff * (kp * err + ki * integ)
        t_corr = f_corr * p.r_wheel / ratio
        # engine: as planned, if it can be coupled
        t_ice = 0.0
        w_e = w
        if mode == MODE_HYBRID:
            t_ice = t_ice_plan
            if w_e < p.eng_wmin:
                w_e = p.eng_wmin
                events |= 1
            if w_e > p.eng_wmax:
                t_ice = 0.0
                events |= 2
            else:
                tmax_e = engine_torque_max(w_e, p)
                if t_ice > tmax_e:
                    t_ice = tmax_e
                    events |= 2
        t_total = t_ice + t_em_plan + t_corr      # requested at the gearbox input
        t_em, sat = _limit_motor(t_total - t_ice, w, p)
        if sat:
            events |= 4
        t_gb = t_ice + t_em
        t_fric = 0.0
        if t_total < t_gb and t_total < 0.0:
            # braking beyond regeneration: friction brakes (at the wheel) take the rest
            t_fric = (t_total - t_gb) * ratio / p.eta_trans
        elif t_total > t_gb + 1e-6 and sat:
            events |= 8
        t_wheel = t_gb * ratio * p.eta_trans if t_gb > 0.0 else t_gb * ratio / p.eta_trans
        t_wheel += t_fric
        f_roll = p.roll * p.mass * p.gravity * cos_a if v > 0.0 else 0.0
        f_res = f_roll + p.aero * v * v + p.mass * p.gravity * sin_a
        acc = (t_wheel / p.r_wheel - f_res) / p.mass_eff
        v_new = v + acc * h
        if v_new < 0.0:
            v_new = 0.0
        pb = _motor_pbatt(t_em, w, p)
        if not pb < INF:
            pb = 0.0
        fr = engine_fuel_rate(t_ice, w_e, p) if mode == MODE_HYBRID else 0.0
        if not fr < INF:
            fr = 0.0
        state[S_SPEED] = v_new
        state[S_DIST] += 0.5 * (v + v_new) * h
        state[S_ENERGY] -= pb * h
        state[S_FUEL] += fr * h
        state[S_INTEG] = integ
        e_now = v_cyc - v_new
        out[O_ERR2] += e_now * e_now
        out[O_ERRMAX] = max(out[O_ERRMAX], abs(e_now))
        out[O_TICE] += t_ice / n_sub
        out[O_TEM] += t_em / n_sub
        out[O_TFRIC] += t_fric / n_sub
        out[O_W] += w / n_sub
        out[O_PBATT] += pb / n_sub
        out[O_FUELRATE] += fr / n_sub
    out[O_EVENTS] = events


@dataclass
class DriverGains:
    """PI driver: correction force = m_eff (kp e + ki int e); e in m/s."""

    kp: float = 4.0        # 1/s
    ki: float = 1.0        # 1/s^2
    integral_limit: float = 2.0  # m, anti-windup bound of int e dt


class ForwardModel:
    """Stateful forward vehicle model following a drive (used by `simulate` and the simulator node)."""

    def __init__(self, params: Params, drive: Drive, soc_initial: float, substeps: int = 10,
                 gains: DriverGains | None = None):
        self.params = params
        self.drive = drive
        self.substeps = int(substeps)
        self.gains = gains or DriverGains()
        self.dist_axis = distance_profile(drive.speed, drive.dt)
        # a strictly increasing distance axis for the slope lookup (standstill repeats a distance)
        keep = np.concatenate([[True], np.diff(self.dist_axis) > 1e-9])
        self.slope_axis = np.ascontiguousarray(drive.sin_slope[keep])
        self.dist_axis = np.ascontiguousarray(self.dist_axis[keep])
        self.state = np.zeros(5)
        self.state[S_SPEED] = drive.speed[0]
        self.state[S_ENERGY] = soc_initial * params.e_cap
        self.k = 0
        self._out = np.zeros(N_OUT)

    @property
    def soc(self) -> float:
        return float(self.state[S_ENERGY] / self.params.e_cap)

    @property
    def speed(self) -> float:
        return float(self.state[S_SPEED])

    @property
    def fuel(self) -> float:
        """Fuel used so far, kg."""
        return float(self.state[S_FUEL])

    @property
    def done(self) -> bool:
        return self.k >= self.drive.n_steps

    def step(self, gear: int, mode: int, t_ice: float, t_em: float) -> np.ndarray:
        """Advance one drive step with the given set-point; returns the step's output vector."""
        if self.done:
            raise IndexError("drive finished")
        k = self.k
        g = self.gains
        advance(self.state, float(self.drive.speed[k]), float(self.drive.speed[k + 1]), int(gear), int(mode),
                float(t_ice), float(t_em), self.dist_axis, self.slope_axis, self.drive.dt, self.substeps,
                g.kp, g.ki, g.integral_limit, self.params, self._out)
        self.k += 1
        return self._out.copy()


@dataclass
class SimResult:
    """Forward simulation of a plan over a drive (arrays per step or per step boundary)."""

    time: np.ndarray        # s, step boundaries, length n+1
    speed: np.ndarray       # m/s, vehicle speed at boundaries
    soc: np.ndarray         # -, at boundaries
    fuel: np.ndarray        # kg, cumulative at boundaries
    t_ice: np.ndarray       # N m, step means applied
    t_em: np.ndarray        # N m
    t_fric: np.ndarray      # N m at the wheel (<= 0)
    engine_speed: np.ndarray  # rad/s (shaft speed) step mean
    p_batt: np.ndarray      # W, step mean internal battery power
    gear: np.ndarray
    mode: np.ndarray
    events: np.ndarray      # EV_* bits per step
    speed_rms_error: float  # m/s over all internal steps
    speed_max_error: float  # m/s
    distance: float         # m, driven by the vehicle
    extra: dict = field(default_factory=dict)

    @property
    def soc_final(self) -> float:
        return float(self.soc[-1])

    @property
    def fuel_total(self) -> float:
        return float(self.fuel[-1])


def simulate(params: Params, drive: Drive, plan: Plan, soc_initial: float | None = None, substeps: int = 10,
             gains: DriverGains | None = None) -> SimResult:
    """Forward-simulate `plan` over `drive` (the plan must start at step 0 and cover the drive)."""
    if plan.start_step != 0 or plan.n_steps != drive.n_steps:
        raise ValueError(f"plan covers steps {plan.start_step}..{plan.start_step + plan.n_steps}, "
                         f"drive has 0..{drive.n_steps}")
    soc0 = plan.soc[0] if soc_initial is None else soc_initial
    fm = ForwardModel(params, drive, soc0, substeps, gains)
    n = drive.n_steps
    outs = np.zeros((n, N_OUT))
    speed = np.zeros(n + 1)
    soc = np.zeros(n + 1)
    fuel = np.zeros(n + 1)
    speed[0], soc[0] = fm.speed, fm.soc
    for k in range(n):
        outs[k] = fm.step(plan.gear[k], plan.mode[k], plan.t_ice[k], plan.t_em[k])
        speed[k + 1], soc[k + 1], fuel[k + 1] = fm.speed, fm.soc, fm.fuel
    n_int = n * fm.substeps
    return SimResult(time=drive.time.copy(), speed=speed, soc=soc, fuel=fuel, t_ice=outs[:, O_TICE],
                     t_em=outs[:, O_TEM], t_fric=outs[:, O_TFRIC], engine_speed=outs[:, O_W],
                     p_batt=outs[:, O_PBATT], gear=plan.gear.copy(), mode=plan.mode.copy(),
                     events=outs[:, O_EVENTS].astype(np.int64),
                     speed_rms_error=float(np.sqrt(outs[:, O_ERR2].sum() / n_int)),
                     speed_max_error=float(outs[:, O_ERRMAX].max()), distance=float(fm.state[S_DIST]))

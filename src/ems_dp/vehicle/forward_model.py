"""Forward (causal) vehicle simulation with a PI driver, paper section 4.

The driver compares the vehicle speed with the cycle speed and corrects the torque request with a PI
law. The planned gear and engine torque are applied as they are; the planned motor torque is the
feed-forward and the driver's correction goes to the motor, as in the paper, and the traction the
motor cannot give to the running engine, up to its full load. Friction braking that the
plan leaves to the brakes (the cycle's braking request beyond the planned regeneration) is applied as
feed-forward too; regeneration is limited by the motor and the battery, friction brakes take the rest.
The vehicle is integrated with a finer internal step than the plan (`substeps` per plan step), road
slope and air density are looked up at the vehicle's own position, and every saturation is counted
rather than hidden.

`ForwardModel.step()` advances one plan step and is what the simulated powertrain node calls;
`simulate()` runs a whole plan.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ems_dp.contract import Event
from ems_dp.errors import EmsDpError
from ems_dp.plan import Plan
from ems_dp.vehicle.demand import drive_demand, drive_elevation
from ems_dp.vehicle.metrics import is_gear_shift
from ems_dp.vehicle.model import (
    air_density,
    battery_at,
    battery_internal_power,
    engine_fuel_rate,
    engine_torque_max,
    inverter_dc_power,
    motor_loss,
    motor_torque_max,
    gearbox_input_torque,
    gearbox_output_torque,
    shaft_speed,
)
from ems_dp.vehicle.params import INF, MODE_HYBRID, Params
from ems_dp.vehicle.route import Drive, distance_profile

# event bits per step
# (plain ints for the kernel; defined in contract.Event)
EV_CLUTCH_SLIP = int(Event.CLUTCH_SLIP)
EV_ENGINE_CLAMPED = int(Event.ENGINE_CLAMPED)
EV_MOTOR_SATURATED = int(Event.MOTOR_SATURATED)
EV_UNMET_TRACTION = int(Event.UNMET_TRACTION)

# state vector indices
S_SPEED, S_ENERGY, S_FUEL, S_DIST, S_INTEG = range(5)
# per-step output indices
O_TICE, O_TEM, O_TFRIC, O_W, O_PBATT, O_ERR2, O_ERRMAX, O_EVENTS, O_FUELRATE = range(9)
N_OUT = 9


@njit(cache=True, nogil=True)
def _motor_pbatt(t, w, p, b):
    p_ac = t * w + motor_loss(t, w, p)
    return battery_internal_power(inverter_dc_power(p_ac, p.eta_inv), p, b)


@njit(cache=True, nogil=True)
def _limit_motor(t, w, p, b):
    """Motor torque within torque and battery (b, `battery_at`) limits (bisection towards 0). Returns (t,
    saturated)."""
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
    if _motor_pbatt(t, w, p, b) < INF:
        return t, sat
    lo = 0.0
    hi = t
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _motor_pbatt(mid, w, p, b) < INF:
            lo = mid
        else:
            hi = mid
    return lo, True


@njit(cache=True, nogil=True)
def _on_axis(s, axis, values):
    """values at distance s (linear between the axis points, held beyond its ends)."""
    if s <= axis[0]:
        return values[0]
    if s >= axis[-1]:
        return values[-1]
    j = np.searchsorted(axis, s) - 1
    f = (s - axis[j]) / (axis[j + 1] - axis[j])
    return values[j] + f * (values[j + 1] - values[j])


@njit(cache=True, nogil=True)
def advance(state, v_cyc0, v_cyc1, gear, mode, t_ice_plan, t_em_plan, t_brake_plan, dist_axis, slope_axis,
            rho_axis, rho_engine, dt, n_sub, kp, ki, i_lim, p, out):
    """Advance the vehicle by one plan step of dt seconds in n_sub internal steps.

    rho_engine (kg/m^3): the air density the engine's full load is set from for the step (the step's, as the
    planner has it: within a step it changes by < 0.05 %, the drag takes it at the car's position).

    t_brake_plan (N m, <= 0, at the gearbox input): the friction braking the plan leaves to the brakes,
    applied as feed-forward. Each internal step holds the torques constant; the drag is taken at the
    step's predicted mean speed and the shaft power at its mean speed, so that the battery and fuel
    account for exactly the work done on the vehicle (an Euler step at the start speed would not).
    """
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
        w = shaft_speed(v, ratio, p.r_wheel)
        # road at the vehicle's own position (mid-step)
        s_mid = state[S_DIST] + 0.5 * v * h
        sin_a = _on_axis(s_mid, dist_axis, slope_axis)
        rho = _on_axis(s_mid, dist_axis, rho_axis)
        cos_a = math.sqrt(max(0.0, 1.0 - sin_a * sin_a))
        # PI driver on the speed error now (not against the speed due at the end of the internal step,
        # which would run the car ahead of the cycle by a * h), as a wheel-force correction at the
        # gearbox input
        err = v_cyc0 + (v_cyc1 - v_cyc0) * (i / n_sub) - v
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
                events |= EV_CLUTCH_SLIP
            if w_e > p.eng_wmax:
                t_ice = 0.0
                events |= EV_ENGINE_CLAMPED
            else:
                tmax_e = engine_torque_max(w_e, rho_engine, p)
                if t_ice > tmax_e:
                    t_ice = tmax_e
                    events |= EV_ENGINE_CLAMPED
        # the motor takes the planned torque plus the driver's correction, within its limits; what traction
        # it cannot give the running engine gives, up to its full load (a powertrain controller would);
        # the brakes take the planned friction and any braking the motor cannot
        # the battery at the internal step's start (its open-circuit voltage and resistance over the SOC)
        bat = battery_at(state[S_ENERGY], p)
        t_em, sat = _limit_motor(t_em_plan + t_corr, w, p, bat)
        if sat:
            events |= EV_MOTOR_SATURATED
        rest = t_brake_plan + t_em_plan + t_corr - t_em
        if rest > 0.0 and mode == MODE_HYBRID and w_e <= p.eng_wmax:
            extra = min(rest, max(engine_torque_max(w_e, rho_engine, p) - t_ice, 0.0))
            t_ice += extra
            rest -= extra
        t_gb = t_ice + t_em
        t_fric = 0.0
        t_wheel = gearbox_output_torque(t_gb, g - 1, w, p)
        if rest < 0.0:
            # at the wheel: the braking the request at the input leaves beyond engine + motor
            if p.trans_table == 0:
                t_fric = rest * ratio / p.eta_trans
            else:
                t_fric = gearbox_output_torque(t_gb + rest, g - 1, w, p) - t_wheel
        elif rest > 1e-6 and sat:
            events |= EV_UNMET_TRACTION
        f_wheel = (t_wheel + t_fric) / p.r_wheel
        f_const = (p.roll * p.mass * p.gravity * cos_a if v > 0.0 else 0.0) + p.mass * p.gravity * sin_a
        # drag at the predicted mean speed of the internal step (second order in h)
        v_pred = max(v + (f_wheel - f_const - rho * p.drag_area * v * v) / p.mass_eff * h, 0.0)
        v_m = 0.5 * (v + v_pred)
        acc = (f_wheel - f_const - rho * p.drag_area * v_m * v_m) / p.mass_eff
        v_new = v + acc * h
        if v_new < 0.0:
            v_new = 0.0
        w_mean = shaft_speed(0.5 * (v + v_new), ratio, p.r_wheel)
        pb = _motor_pbatt(t_em, w_mean, p, bat)
        if not pb < INF:
            pb = 0.0
        fr = 0.0
        if mode == MODE_HYBRID:
            w_f = min(max(w_mean, p.eng_wmin), p.eng_wmax)   # a slipping clutch holds the engine speed
            fr = engine_fuel_rate(min(t_ice, engine_torque_max(w_f, rho_engine, p)), w_f, rho_engine, p)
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
        out[O_W] += w_mean / n_sub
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
        # a strictly increasing distance axis for the road lookups (standstill repeats a distance)
        keep = np.concatenate([[True], np.diff(self.dist_axis) > 1e-9])
        self.slope_axis = np.ascontiguousarray(drive.sin_slope[keep])
        elev = drive_elevation(drive, params)[keep]
        self.rho_axis = np.array([air_density(h, params) for h in elev])
        self.dist_axis = np.ascontiguousarray(self.dist_axis[keep])
        self.demand = drive_demand(drive, params)
        self.state = np.zeros(5)
        self.state[S_SPEED] = drive.speed[0]
        self.state[S_ENERGY] = soc_initial * params.e_cap
        self.k = 0
        self.engine_on = False     # whether the engine ran in the last step (a start costs eng_start)
        self.starts = 0
        self.last_gear = 0         # the last gear engaged (a shift costs gear_shift), 0 = none yet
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

    def planned_friction(self, k: int, gear: int, t_ice: float, t_em: float) -> float:
        """Friction braking (N m at the gearbox input, <= 0) that a set-point leaves to the brakes in step
        k: the cycle's braking request beyond the set-point's engine + motor torque."""
        d, p = self.demand, self.params
        if d.stopped[k] or d.power[k] >= 0.0 or not 1 <= gear <= len(p.ratios):
            return 0.0
        t_req = gearbox_input_torque(d.power[k] / d.speed[k] * p.r_wheel, gear - 1,
                                     shaft_speed(d.speed[k], p.ratios[gear - 1], p.r_wheel), p)
        return min(0.0, t_req - t_ice - t_em)

    def step(self, gear: int, mode: int, t_ice: float, t_em: float) -> np.ndarray:
        """Advance one drive step with the given set-point; returns the step's output vector."""
        if self.done:
            raise IndexError("drive finished")
        k = self.k
        g = self.gains
        advance(self.state, float(self.drive.speed[k]), float(self.drive.speed[k + 1]), int(gear), int(mode),
                float(t_ice), float(t_em), self.planned_friction(k, int(gear), float(t_ice), float(t_em)),
                self.dist_axis, self.slope_axis, self.rho_axis, float(self.demand.air_density[k]), self.drive.dt,
                self.substeps,
                g.kp, g.ki, g.integral_limit, self.params, self._out)
        on = int(mode) == MODE_HYBRID
        if on and not self.engine_on:
            self.state[S_FUEL] += self.params.eng_start
            self.starts += 1
        self.engine_on = on
        if is_gear_shift(self.last_gear, int(gear)):
            self.state[S_FUEL] += self.params.gear_shift
        if int(gear) > 0:
            self.last_gear = int(gear)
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
        raise EmsDpError(f"plan covers steps {plan.start_step}..{plan.start_step + plan.n_steps}, "
                         f"drive has 0..{drive.n_steps}")
    soc0 = plan.soc[0] if soc_initial is None else soc_initial
    return drive_with(params, drive, lambda k, fm: (plan.gear[k], plan.mode[k], plan.t_ice[k], plan.t_em[k]),
                      soc0, substeps, gains)


def drive_with(params: Params, drive: Drive, choose, soc_initial: float, substeps: int = 10,
               gains: DriverGains | None = None) -> SimResult:
    """Forward-simulate `drive` with the set-point choose(k, model) -> (gear, mode, t_ice N m, t_em N m)
    gives for each step k, from the model's state then (a plan, or a controller in the loop)."""
    fm = ForwardModel(params, drive, soc_initial, substeps, gains)
    n = drive.n_steps
    outs = np.zeros((n, N_OUT))
    speed = np.zeros(n + 1)
    soc = np.zeros(n + 1)
    fuel = np.zeros(n + 1)
    gear = np.zeros(n, np.int64)
    mode = np.zeros(n, np.int64)
    speed[0], soc[0] = fm.speed, fm.soc
    for k in range(n):
        g, m, t_ice, t_em = choose(k, fm)
        gear[k], mode[k] = g, m
        outs[k] = fm.step(g, m, t_ice, t_em)
        speed[k + 1], soc[k + 1], fuel[k + 1] = fm.speed, fm.soc, fm.fuel
    n_int = n * fm.substeps
    return SimResult(time=drive.time.copy(), speed=speed, soc=soc, fuel=fuel, t_ice=outs[:, O_TICE],
                     t_em=outs[:, O_TEM], t_fric=outs[:, O_TFRIC], engine_speed=outs[:, O_W],
                     p_batt=outs[:, O_PBATT], gear=gear, mode=mode,
                     events=outs[:, O_EVENTS].astype(np.int64),
                     speed_rms_error=float(np.sqrt(outs[:, O_ERR2].sum() / n_int)),
                     speed_max_error=float(outs[:, O_ERRMAX].max()), distance=float(fm.state[S_DIST]))

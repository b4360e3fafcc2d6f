"""Execution at the measured demand: each step's gear and torques decided for what the car needs now.

A plan is made for a predicted demand, and predictions are never right: the speed the navigation system
expected is not the one driven, its stops and accelerations are missing. What a plan is good at is the
slow quantity, the value of battery energy over the rest of the trip. So each step is decided here at
the driver's actual demand of the step (wheel power and speed), against the plan's cost-to-go:

    min over the step's operating points u of  fuel(u) + V(E - dE(u))

with V the least fuel from the step's end to the trip's end (the plan's `ValueWindow`, interpolated
between its samples around the planned trajectory; engine on / off layers with a cost per start) and E
the measured battery energy, plus the kinetic energy the car has beyond what the plan assumed at the
step (`Executor.kinetic_credit`: a car faster than its prediction brakes that energy back before its
destination, which the plan did not count). This is the DP's own Bellman step, taken at the demand actually met and the
state actually reached: with a perfect prediction it gives the optimum (+0.00 .. +0.03 % against the
standard DP on the five shipped cases, where the plan's own set-points, replanned from the measured SOC,
give +0.00 .. +0.07 %), with a wrong one it spends the energy at the demand the car has, at the price
the plan puts on it. The
price of the decision, s = -dV/dE * LHV (an ECMS equivalence factor), goes out with the set-point, so
that a vehicle stack that keeps its own torque split can use it. A plan without a value window (ECMS)
prices energy at its constant factor; past a plan's end the last price is held. Where the prediction
has not matched what was driven (prediction_trust: its fast part not trusted), only the window's slope
at the measured state is used, as a price: the local shape of a plan made for a demand that does not
come (when it planned the engine on, how it rode the next stop) does not hold either, and deciding
against it cost 0.1-0.9 % more than its price alone under navigation-grade predictions (UDDS, HWFET,
WLTC), while with a perfect prediction the shape is worth 0.7 % (HWFET). Every point comes from
operating_points.step_points (the model's limits, never clamped); a demand beyond the drivetrain gets
the points of the most it can do (best effort).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.contract import Decision, DriverDemand, Mode, SetPoint
from ems_dp.plan import Plan
from ems_dp.solvers.gear_state import NO_GEAR, carries_gear, dwell_steps, gear_feasible, next_age, shift_allowed
from ems_dp.solvers.step_points import WINDOW_TOL, StepPoints, least_outside, torque_reserve
from ems_dp.vehicle.metrics import is_gear_shift
from ems_dp.vehicle.params import INF, MODE_HYBRID, Params

PRICE_DE = 5e3             # J, half-width of the difference that reports the price
# the most a decision pays for battery energy (an equivalence factor; plans price it at ~2-3): the plan's
# final-SOC target is a steep penalty, and a state a few joules short of it is not worth an engine start
PRICE_MAX = 10.0
# battery joules a joule of kinetic energy above the plan's is worth (see kinetic_credit): it comes back
# as braking energy (~0.75 through motor, gearbox and battery) or as traction the motor need not supply
# (~1 / 0.8); 1 is the neutral first-order value
KINETIC_CREDIT = 1.0


@dataclass(frozen=True)
class Executed:
    """One step's decision: the set-point (with its price, demand and Decision code) and whether the
    demand was beyond the drivetrain (the set-point then does the most it can)."""

    setpoint: SetPoint
    best_effort: bool


@njit(cache=True, nogil=True)
def _interp(x, offsets, row):
    """Linear between finite samples, extended beyond the outermost finite ones with their end slope;
    +inf if none is finite."""
    n = offsets.shape[0]
    lo = 0
    while lo < n and not row[lo] < INF:
        lo += 1
    hi = n - 1
    while hi >= 0 and not row[hi] < INF:
        hi -= 1
    if lo > hi:
        return INF
    if lo == hi:
        return row[lo]
    if x <= offsets[lo]:
        a, b = lo, lo + 1
    elif x >= offsets[hi]:
        a, b = hi - 1, hi
    else:
        a = np.searchsorted(offsets, x, side="right") - 1
        a = min(max(a, lo), hi - 1)
        b = a + 1
        if not (row[a] < INF and row[b] < INF):      # (finite samples are contiguous)
            return INF
    return row[a] + (row[b] - row[a]) * (x - offsets[a]) / (offsets[b] - offsets[a])


@njit(cache=True, nogil=True)
def value_at(x, offsets, row, cap=INF):
    """Cost-to-go (kg) at offset x (J) from a row's samples row[s] at offsets[s] (see _interp), with its
    slope towards less energy capped at `cap` kg/J: min over y >= x of V(y) + cap (y - x), i.e. energy
    short of what the rest of the trip needs costs at most `cap` (the plan's target is a steep penalty;
    a state a few joules below it is not worth running the engine for)."""
    v = _interp(x, offsets, row)
    if cap < INF:
        for s in range(offsets.shape[0]):
            if offsets[s] > x and row[s] < INF:
                v = min(v, row[s] + cap * (offsets[s] - x))
    return v


@njit(cache=True, nogil=True)
def choose(fuel, de, mode, n, e, e_min, e_max, base, offsets, v_on, v_off, engine_on, start, lam, cap, ok):
    """Index of the point minimising fuel + V(e - de) (against the value row v_on / v_off by the point's
    engine state, its slope capped at `cap` kg/J, plus `start` kg for an engine start) or, with lam >= 0,
    fuel + lam * de (kg/J), among the points that keep e - de inside [e_min, e_max] (J) and have ok[i]
    (a torque reserve; if none has, among all), the one with the least de at equal cost; if none keeps the
    window, the one that leaves it least; -1 if n == 0."""
    best, ib = INF, -1
    any_ok = False
    for i in range(n):
        e1 = e - de[i]
        if ok[i] and e_min - WINDOW_TOL <= e1 <= e_max + WINDOW_TOL:
            any_ok = True
            break
    for i in range(n):
        e1 = e - de[i]
        if e1 < e_min - WINDOW_TOL or e1 > e_max + WINDOW_TOL or (any_ok and not ok[i]):
            continue
        on = mode[i] == MODE_HYBRID
        c = fuel[i] + (start if on and not engine_on else 0.0)
        if lam >= 0.0:
            c += lam * de[i]
        else:
            c += value_at(e1 - base, offsets, v_on if on else v_off, cap)
        # at equal cost the point that uses less battery energy: with energy worth nothing (a surplus no
        # later step can use) every electric point costs 0, and the first, the lowest gear, is the least
        # efficient, at its motor's top speed
        if c < best or (c == best and ib >= 0 and de[i] < de[ib]):
            best, ib = c, i
    if ib >= 0 or n == 0:
        return ib
    return least_outside(de, n, e, e_min, e_max)


@njit(cache=True, nogil=True)
def _path_prices(e, base, offsets, on, off, h, cap, lhv, out):
    """out[i]: the price at the end of step i at energy e[i + 1] (Executor.price, for every step)."""
    for i in range(out.shape[0]):
        k = min(i + 1, base.shape[0] - 1)
        x = e[i + 1] - base[k]
        a = min(value_at(x - h, offsets, on[k], cap), value_at(x - h, offsets, off[k], cap))
        b = min(value_at(x + h, offsets, on[k], cap), value_at(x + h, offsets, off[k], cap))
        out[i] = (a - b) / (2 * h) * lhv if (a < INF and b < INF) else np.nan


def _factor(plan: Plan, default: float = float("nan")) -> float:
    """The constant equivalence factor of a plan without a value window (ECMS), or `default`."""
    f = plan.stats.equivalence_factor
    return float(f) if f is not None else default


class Executor:
    """Decides the set-point of each step at the measured demand from the current plan (see the module
    doc). One per planner; remembers the price of its last decision (held past a plan's end)."""

    def __init__(self, params: Params, dt: float, price_max: float = PRICE_MAX):
        """price_max: the most (an equivalence factor) a decision pays for battery energy; energy short
        of the plan's target beyond that is accepted rather (see value_at)."""
        self.params = params
        self.dt = float(dt)
        self.price_max = float(price_max)
        self._cap = self.price_max / params.lhv
        self.points = StepPoints(params)
        self._ok = np.ones(self.points.gear.size, np.bool_)
        self.last_price = float("nan")
        # the gear as a state (gear_state: a cost per shift, a minimum dwell): the last gear this executor
        # engaged and the steps since it last shifted
        self._gears = carries_gear(params, self.dt)
        self._dwell = dwell_steps(params, self.dt)
        self._fuel = np.empty(self.points.gear.size)
        self._nodes = (np.empty(2 * params.mot_t.size - 1), np.empty(2 * params.mot_t.size - 1))
        self.reset()

    def reset(self) -> None:
        """A new trip."""
        self.last_price = float("nan")
        self.last_gear = NO_GEAR
        self.gear_age = self._dwell

    def _gear_fuel(self, n: int, demand: DriverDemand, rho: float, planned: int) -> np.ndarray:
        """The points' fuel with each shift's charge, +inf for a shift the dwell does not allow (gear_state),
        and the charge of the shift back to the plan's gear for the step (`planned`, 0: none) for a point in
        another gear: the plan's cost-to-go holds no gear, and a car that keeps its gear while the plan's
        shifts pays for each one (a car that never shifted back paid 22 % more on UDDS at 0.2 g a shift)."""
        pts, p, last = self.points, self.params, self.last_gear
        fuel = self._fuel
        fuel[:n] = pts.fuel[:n]
        ok = True
        if last > 0:
            held_ok = gear_feasible(float(demand.power), float(demand.speed), bool(demand.stopped), rho, last - 1,
                                    self.dt, p, pts.battery, *self._nodes)
            ok = shift_allowed(self.gear_age, self._dwell, held_ok)
        for i in range(n):
            g = int(pts.gear[i])
            if is_gear_shift(last, g):
                fuel[i] = fuel[i] + p.gear_shift if ok else INF
            if planned > 0 and g > 0 and g != planned:
                fuel[i] += p.gear_shift
        return fuel

    def _engaged(self, gear: int) -> None:
        """Advance the gear state by the step just decided."""
        if not self._gears:
            return
        shifted = is_gear_shift(self.last_gear, gear)
        self.gear_age = next_age(self.gear_age, shifted, self._dwell)
        if gear > 0:
            self.last_gear = gear

    def warm_up(self) -> None:
        """Compile the kernels."""
        pts = self.points
        n = pts.fill(1e4, 10.0, False, self.dt, self.params.eng_rho_ref, 0.5 * (self.params.e_min + self.params.e_max))
        row = np.zeros(3)
        choose(pts.fuel, pts.de, pts.mode, n, 0.5 * (self.params.e_min + self.params.e_max), self.params.e_min,
               self.params.e_max, 0.0, np.array([-1.0, 0.0, 1.0]), row, row, False, 0.0, -1.0, self._cap, self._ok)
        torque_reserve(pts.gear, pts.t_em, pts.mode, n, 10.0, 1e4, self.dt, self.params, pts.battery, False,
                       self._ok)

    def kinetic_credit(self, plan: Plan, i: int, speed: float) -> float:
        """J of battery energy the car's state is worth beyond its battery at plan step i, at mean speed
        `speed` (m/s): KINETIC_CREDIT times its kinetic energy above the one the plan assumed there. The
        plan's cost-to-go is a function of the battery energy at the plan's own speed; a car that drives
        faster than predicted (a navigation profile that slows down too early, the last segment before
        a stop) has energy the plan did not count, which it must shed before its destination; only the
        share the rest of the plan gives back counts (a trip that ends moving keeps its speed's share).
        A car slower than its plan is not charged: it will not need the plan's speed if the prediction
        was too fast, and charging it cost more fuel than it saved (speed-limit profiles: HWFET +1.9 %).
        0 with a perfect prediction, and outside the plan."""
        if plan.speed is None or not 0 <= i < plan.speed.size:
            return 0.0
        ke_plan = float(plan.speed[i]) ** 2
        ke_end = float(plan.speed[-1]) ** 2
        # the difference held to the plan's end does not come back: with the car's speed in the same
        # ratio to the plan's, the part above the plan's final kinetic energy does
        back = 1.0 - min(ke_end / ke_plan, 1.0) if ke_plan > 0.0 else 1.0
        return KINETIC_CREDIT * 0.5 * self.params.mass_eff * max(speed * speed - ke_plan, 0.0) * back

    def decide(self, plan: Plan, demand: DriverDemand, soc: float, engine_on: bool, plan_id: int = 0,
               route_id: int = 0, trusted: bool = True) -> Executed | None:
        """The set-point for `demand` from battery SOC `soc` (-), the engine running before the step or not
        (its start costs `engine.start_fuel`). trusted: the plan's prediction has matched what was driven
        (prediction_trust): its whole local cost-to-go is used; otherwise only its slope at the measured
        state, the price (a plan made for a demand that does not come has a local shape that does not
        hold either). The measured state is valued with the car's kinetic energy beyond the plan's
        (kinetic_credit). None if the drivetrain has no operating point at all (a standstill always has one)."""
        p = self.params
        i = demand.step - plan.start_step
        inside = 0 <= i < plan.n_steps
        e = soc * p.e_cap
        w = plan.value
        credit = self.kinetic_credit(plan, i, float(demand.speed)) if inside else 0.0
        pts = self.points
        rho = demand.air_density
        if not rho > 0.0:       # not measured: the plan's (its prediction's, the nearest step), else the map's own
            a = plan.air_density
            rho = float(a[min(max(i, 0), a.size - 1)]) if a is not None and a.size else p.eng_rho_ref
        n = pts.fill(demand.power, demand.speed, demand.stopped, self.dt, rho, e)
        if n == 0:
            return None
        ok = self._ok
        torque_reserve(pts.gear, pts.t_em, pts.mode, n, float(demand.speed), float(demand.power), self.dt, p,
                       pts.battery, False, ok)
        if self._gears:
            fuel = self._gear_fuel(n, demand, rho, int(plan.gear[i]) if inside else 0)
        else:
            fuel = pts.fuel
        if inside and w is not None and trusted:
            k = i + 1
            off = w.off if w.off is not None else w.on
            args = (float(w.base[k]) - credit, w.offsets, w.on[k], off[k], bool(engine_on), p.eng_start, -1.0)
            price, code = self.price(plan, i, e + credit), Decision.VALUE
        else:       # a constant price: the window's slope here, the plan's factor, or past the end the last price
            price = self.price(plan, i, e + credit) if inside else self.last_price
            if not price == price:
                price = _factor(plan, 0.0)
            none = np.zeros(1)
            args = (0.0, none, none, none, bool(engine_on), p.eng_start,
                    min(max(price, 0.0), self.price_max) / p.lhv)
            code = Decision.PRICE
        j = choose(fuel, pts.de, pts.mode, n, e, p.e_min, p.e_max, *args, self._cap, ok)
        if fuel is not pts.fuel and (j < 0 or not fuel[j] < INF):    # no point the dwell allows keeps the window
            j = choose(pts.fuel, pts.de, pts.mode, n, e, p.e_min, p.e_max, *args, self._cap, ok)
        if price == price:
            self.last_price = price
        gear, mode, t_ice, t_em = pts.setpoint(j)
        self._engaged(gear)
        planned = float(plan.soc[i + 1]) if inside else float(plan.soc[-1])
        sp = SetPoint(step=demand.step, gear=gear, mode=Mode(mode), t_ice=t_ice, t_em=t_em, soc_predicted=planned,
                      plan_id=plan_id, route_id=route_id, equivalence_factor=price, demand_power=float(demand.power),
                      decision=int(code))
        return Executed(sp, bool(pts.best_effort))

    def price(self, plan: Plan, i: int, e: float) -> float:
        """Equivalence factor (-) of battery energy at the end of plan step i from energy e (J): -dV/dE *
        LHV by a central difference of the value window (the lower of the engine's two states); the
        constant factor of a plan without a window (ECMS); nan where the window holds no value there."""
        w = plan.value
        if w is None:
            return _factor(plan)
        k = min(max(i + 1, 0), w.rows - 1)
        x = e - w.base[k]
        off = w.off if w.off is not None else w.on
        c = self._cap
        a = min(value_at(x - PRICE_DE, w.offsets, w.on[k], c), value_at(x - PRICE_DE, w.offsets, off[k], c))
        b = min(value_at(x + PRICE_DE, w.offsets, w.on[k], c), value_at(x + PRICE_DE, w.offsets, off[k], c))
        if not (math.isfinite(a) and math.isfinite(b)):
            return float("nan")
        return (a - b) / (2 * PRICE_DE) * self.params.lhv

    def path_prices(self, plan: Plan) -> np.ndarray:
        """The price (equivalence factor, -) at the end of each planned step along the plan's trajectory
        (nan where the window holds none); a plan without a window: its constant factor."""
        w = plan.value
        if w is None:
            return np.full(plan.n_steps, _factor(plan))
        off = w.off if w.off is not None else w.on
        out = np.empty(plan.n_steps)
        _path_prices(plan.soc * self.params.e_cap, w.base, w.offsets, w.on, off, PRICE_DE, self._cap,
                     self.params.lhv, out)
        return out

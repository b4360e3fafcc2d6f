"""Execution at the measured demand (execution.py): the plan's value window against the solver, each
decision against a brute-force search over the step's operating points, the closed loop against the
offline plan with a perfect prediction."""
import numpy as np
import pytest
from conftest import ROOT

from ems_dp.contract import Decision, DriverDemand
from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.execution import Executor, value_at
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.step_points import StepPoints
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.params import MODE_HYBRID
from ems_dp.vehicle.route import load_drive
from ems_dp.vehicle.validation import check_setpoint
from ems_dp.vehicle.model import battery_at


@pytest.fixture(scope="module")
def lookup(tables, params, solver_cfg):
    lk = LookupDP.from_config(tables, params, solver_cfg)
    lk.warm_up()
    return lk


@pytest.fixture(scope="module")
def plan_and_drive(lookup, params, vail):
    d = vail.segment(300, 600)
    return lookup.solve(drive_demand(d, params), 0.8, 0.7), d


def test_value_window_is_the_cost_to_go(lookup, params, plan_and_drive):
    """At the plan's own trajectory the window holds the fuel still to come (the realised plan's), and
    off the trajectory the cost-to-go a solve from that state finds (row 0: the solve's start)."""
    plan, d = plan_and_drive
    w = plan.value
    assert w.rows == plan.n_steps + 1 and w.off is None
    remaining = np.concatenate([np.cumsum(plan.fuel[::-1])[::-1], [0.0]])
    e = plan.soc * params.e_cap
    for i in (0, 1, 7, 150, 400, plan.n_steps - 2):
        v = value_at(e[i] - w.base[i], w.offsets, w.on[i])
        assert v == pytest.approx(remaining[i], abs=3e-4), i     # (the lattice vs the exact realisation)
    demand = drive_demand(d, params)
    for de in (-60e3, -15e3, 20e3, 90e3):       # fresh solves from other initial states
        other = lookup.solve(demand, 0.8 + de / params.e_cap, 0.7)
        v = value_at(0.8 * params.e_cap + de - w.base[0], w.offsets, w.on[0])
        assert v == pytest.approx(other.fuel_total, abs=3e-4), de
    # the price is the slope of the cost-to-go: ~2.1..2.6 here, and it falls where energy is plentiful
    ex = Executor(params, d.dt)
    s_here, s_rich = ex.price(plan, 10, e[10]), ex.price(plan, 10, e[10] + 150e3)
    assert 1.5 < s_here < 3.5 and s_rich <= s_here + 1e-6


def _keeps_reserve(params, gear, mode, t_em, speed, power, dt):
    """The motor keeps >= 10 N m and 15 % of its limit beyond |t_em| at the step's mean speed and at the
    speed the step ends at (mean + half a step at the power's acceleration), a running engine stays
    below its top speed there, and in traction the battery gives the motor 10 N m more."""
    from ems_dp.vehicle.model import motor_torque_max, shaft_speed
    if gear < 1:
        return True
    v_end = speed + 0.5 * dt * power / (params.mass_eff * speed) if power > 0 else speed
    ratio = params.ratios[gear - 1]
    tmax = motor_torque_max(shaft_speed(speed, ratio, params.r_wheel), params)
    need = abs(t_em) + max(10.0, 0.15 * tmax)
    engine_ok = mode != MODE_HYBRID or shaft_speed(v_end, ratio, params.r_wheel) <= params.eng_wmax
    ok = tmax >= need and motor_torque_max(shaft_speed(v_end, ratio, params.r_wheel), params) >= need and engine_ok
    if ok and power > 0:    # in traction the battery must give 10 N m more, at both speeds
        from ems_dp.vehicle.model import motor_battery_power
        more = t_em + 10.0
        ok = all(np.isfinite(motor_battery_power(more, shaft_speed(v, ratio, params.r_wheel), params,
                                                 battery_at(0.0, params)))
                 for v in (speed, v_end))
    return ok


def _brute_force(pts, n, e, params, row_on, row_off, base, offsets, engine_on, speed, power, dt):
    """The least fuel + cost-to-go among the points in the SOC window, those that keep the motor's torque
    reserve (_keeps_reserve) first."""
    inside = [i for i in range(n) if params.e_min - 1e-6 <= e - pts.de[i] <= params.e_max + 1e-6]
    ok = [i for i in inside if _keeps_reserve(params, pts.gear[i], pts.mode[i], pts.t_em[i], speed, power, dt)]
    best, ib = np.inf, -1
    for i in (ok or inside):
        e1 = e - pts.de[i]
        on = pts.mode[i] == MODE_HYBRID
        c = pts.fuel[i] + (params.eng_start if on and not engine_on else 0.0)
        # linear interpolation of the finite samples, extended with the end slopes
        fin = np.isfinite(row_on if on else row_off)
        xs, ys = offsets[fin], (row_on if on else row_off)[fin]
        x = e1 - base
        if x < xs[0]:
            v = ys[0] + (ys[1] - ys[0]) / (xs[1] - xs[0]) * (x - xs[0])
        elif x > xs[-1]:
            v = ys[-1] + (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]) * (x - xs[-1])
        else:
            v = np.interp(x, xs, ys)
        if c + v < best - 1e-12:
            best, ib = c + v, i
    return best, ib


def test_each_decision_is_the_best_point_at_the_measured_demand(params, plan_and_drive):
    """Random demands and states: the executor's choice costs (fuel + cost-to-go after it) what a
    brute-force search over the same operating points finds (a torque reserve kept where it can be),
    and is a valid set-point."""
    plan, d = plan_and_drive
    ex = Executor(params, d.dt)
    pts = StepPoints(params)
    rng = np.random.default_rng(3)
    w = plan.value
    checked = 0
    for _ in range(300):
        i = int(rng.integers(0, plan.n_steps - 1))
        speed = float(rng.uniform(1.0, 35.0))
        power = float(rng.uniform(-60e3, 70e3))
        e = float(plan.soc[i] * params.e_cap + rng.uniform(-80e3, 80e3))
        out = ex.decide(plan, DriverDemand(plan.start_step + i, power, speed), e / params.e_cap, bool(i % 2))
        if out is None:
            continue
        sp = out.setpoint
        assert sp.decision == Decision.VALUE
        assert check_setpoint(sp.gear, int(sp.mode), sp.t_ice, sp.t_em, params) is None
        n = pts.fill(power, speed, False, d.dt, float(plan.air_density[i]), e)
        k = i + 1
        base = w.base[k] - ex.kinetic_credit(plan, i, speed)    # the state valued with its kinetic energy
        best, ib = _brute_force(pts, n, e, params, w.on[k], w.on[k], base, w.offsets, bool(i % 2), speed, power, d.dt)
        j = next(j for j in range(n) if (pts.gear[j], pts.mode[j], pts.t_ice[j], pts.t_em[j])
                 == (sp.gear, int(sp.mode), sp.t_ice, sp.t_em))
        got = pts.fuel[j] + np.interp(e - pts.de[j] - base, w.offsets, w.on[k])
        assert got == pytest.approx(best, abs=1e-9) or ib == j
        checked += 1
    assert checked > 250


def test_the_motor_keeps_its_reserve_to_the_end_of_an_accelerating_step(params):
    """The step of the 2 h drive where the car fell 0.43 m/s behind its trace (20.9 kW at a mean 10.64 m/s,
    energy worth nothing): gear 1's motor reaches its top speed (10.9 m/s) before the step ends, so the
    decision takes another gear; among the electric points, which all cost no fuel, the one that uses the
    least battery energy."""
    from ems_dp.runtime.execution import choose
    from ems_dp.solvers.step_points import step_end_speed, torque_reserve
    pts = StepPoints(params)
    power, speed = 20936.0, 10.638
    n = pts.fill(power, speed, False, 1.0, params.eng_rho_ref, 0.5 * params.e_cap)
    v_end = step_end_speed(power, speed, 1.0, params)
    assert v_end > params.mot_wmax * params.r_wheel / params.ratios[0] > speed
    ok = np.ones(n, np.bool_)
    torque_reserve(pts.gear, pts.t_em, pts.mode, n, speed, power, 1.0, params, pts.battery, False, ok)
    electric = [i for i in range(n) if pts.mode[i] != MODE_HYBRID]
    assert not any(ok[i] for i in electric if pts.gear[i] == 1)
    assert all(ok[i] for i in electric if pts.gear[i] in (2, 3))
    none = np.zeros(1)
    e = 0.5 * (params.e_min + params.e_max)
    j = choose(pts.fuel, pts.de, pts.mode, n, e, params.e_min, params.e_max, 0.0, none, none, none, False,
               params.eng_start, 0.0, np.inf, ok)
    assert pts.mode[j] != MODE_HYBRID and pts.de[j] == min(pts.de[i] for i in electric)
    for i in range(n):      # the brute-force rule agrees point by point
        assert ok[i] == _keeps_reserve(params, pts.gear[i], pts.mode[i], pts.t_em[i], speed, power, 1.0), i


def test_a_demand_beyond_the_drivetrain_is_met_as_far_as_it_goes(params, plan_and_drive):
    plan, d = plan_and_drive
    ex = Executor(params, d.dt)
    out = ex.decide(plan, DriverDemand(plan.start_step + 5, 400e3, 20.0), 0.8, False)
    sp = out.setpoint
    assert out.best_effort and sp.mode == MODE_HYBRID
    assert check_setpoint(sp.gear, int(sp.mode), sp.t_ice, sp.t_em, params) is None
    # past the plan's end the last price is held
    late = ex.decide(plan, DriverDemand(plan.start_step + plan.n_steps + 3, 5e3, 10.0), 0.7, False)
    assert late.setpoint.decision == Decision.PRICE and late.setpoint.equivalence_factor == ex.last_price


@pytest.mark.parametrize("cycle, segment, soc", [(None, (1200, 700), (0.6, 0.35)), (None, (0, 1903), (0.9, 0.3)),
                                                 ("udds.csv", (0, None), (0.6, 0.5))])
def test_perfect_prediction_executes_the_plan(lookup, params, vail, solver_cfg, cycle, segment, soc):
    """The true route: deciding each step at its (exact) demand against the plan gives the offline plan's
    fuel within 0.03 % at equal final SOC, lands on the target, and the car follows its driver."""
    from ems_dp.solvers.strategies import soc_corrected_fuel
    from ems_dp.vehicle.route import load_drive
    d = (vail if cycle is None else load_drive(ROOT / "data" / "cycles" / cycle)).segment(*segment)
    plan = lookup.solve(drive_demand(d, params), *soc)
    ref = simulate(params, d, plan)
    r = run_inprocess(lookup, d, soc[0], PlannerSettings(soc_target=soc[1]))
    f = solver_cfg["strategies"]["soc_correction_factor"]
    at_target = soc_corrected_fuel(params, r.fuel_g / 1e3, r.soc_final, soc[1], f)
    assert at_target == pytest.approx(soc_corrected_fuel(params, ref.fuel_total, ref.soc_final, soc[1], f), rel=3e-4)
    assert r.soc_final == pytest.approx(soc[1], abs=1e-3)
    assert r.unmet_traction_steps == 0 and r.speed_max_error_mps < 0.3 and r.fallback_steps == 0
    old = run_inprocess(lookup, d, soc[0], PlannerSettings(soc_target=soc[1], execution="plan"))
    assert old.fuel_g == pytest.approx(ref.fuel_total * 1e3, rel=2e-3)


def test_kinetic_energy_beyond_the_plans_is_credited(params, plan_and_drive, lookup):
    """A car faster than its plan at a step has braking energy the plan did not count: its state is valued
    with that kinetic energy (KINETIC_CREDIT) in battery energy, as far as the rest of the plan gives it
    back (all of it before a final stop, none if the plan ends as fast); at or below the plan's speed, 0."""
    from ems_dp.runtime.execution import KINETIC_CREDIT
    plan, d = plan_and_drive
    ex = Executor(params, d.dt)
    i = 40
    vp, vend = float(plan.speed[i]), float(plan.speed[-1])
    assert ex.kinetic_credit(plan, i, vp) == 0.0
    v = vp + 3.0
    share = 1.0 - min(vend ** 2 / vp ** 2, 1.0)
    want = KINETIC_CREDIT * 0.5 * params.mass_eff * (v * v - vp * vp) * share
    assert ex.kinetic_credit(plan, i, v) == pytest.approx(want, rel=1e-12)
    assert ex.kinetic_credit(plan, i, vp - 3.0) == 0.0 and share > 0.1
    # a plan that ends at a stop gets all of it back
    udds = load_drive(ROOT / "data" / "cycles" / "udds.csv")
    end = int(np.flatnonzero((udds.speed == 0) & (np.arange(udds.speed.size) > 100))[0])    # the first stop
    stop = lookup.solve(drive_demand(udds.segment(0, end), params), 0.6, 0.55)
    j = int(np.argmax(stop.speed))
    assert stop.speed[-1] < 0.5 and ex.kinetic_credit(stop, j, float(stop.speed[j]) + 2.0) == pytest.approx(
        KINETIC_CREDIT * 0.5 * params.mass_eff * ((stop.speed[j] + 2) ** 2 - stop.speed[j] ** 2)
        * (1 - stop.speed[-1] ** 2 / stop.speed[j] ** 2), rel=1e-12)
    # the decision prices the state with it
    e = float(plan.soc[i]) * params.e_cap
    out = ex.decide(plan, DriverDemand(plan.start_step + i, 5e3, v), e / params.e_cap, True, trusted=False)
    assert out.setpoint.equivalence_factor == ex.price(plan, i, e + want)

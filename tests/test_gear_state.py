"""The gear as a state (solvers/gear_state.py): a cost per gear shift and a minimum dwell, LT-DP's gear DP
against brute force, the standard DP with gear layers, LT-DP against it, plan_check, the forward model
and the execution at the measured demand."""
import itertools

import numpy as np
import pytest
from conftest import CYCLES

from ems_dp.config import ConfigError, load_vehicle_config
from ems_dp.contract import DriverDemand
from ems_dp.runtime.execution import Executor
from ems_dp.solvers.gear_state import dwell_steps, early_shifts, step_gears
from ems_dp.solvers.ltdp.gear_sequence import band_gears
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.plan_check import V_DWELL, check_plan
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.metrics import gear_shifts, shift_steps
from ems_dp.vehicle.params import MODE_HYBRID, Params
from ems_dp.vehicle.route import load_drive


def _with(params, shift=0.0, dwell=0.0):
    return Params(**params._values._replace(gear_shift=shift, gear_dwell=dwell)._asdict())


def _brute(e_de, e_c, e_n, stopped, target, de, penalty, shift, d, feas, last):
    """Least total over every (gear, edge) sequence, the rules applied step by step (gear_state's module
    doc), the end short of the target at `penalty` per node."""
    G, K = e_n.shape
    options = [[(0, 0)] if stopped[k] else [(g, u) for g in range(G) for u in range(e_n[g, k])] for k in range(K)]
    best = np.inf
    for combo in itertools.product(*options):
        total, g_last, age, e, ok = 0.0, last, d, 0.0, True
        for k, (g, u) in enumerate(combo):
            if stopped[k]:
                age = min(age + 1, d)
                continue
            gear = g + 1
            shifted = g_last > 0 and gear != g_last
            if shifted and not (age >= d or not feas[k, g_last - 1]):
                ok = False
                break
            total += e_c[g, k, u] + (shift if shifted else 0.0)
            e -= e_de[g, k, u]
            age = 1 if shifted else min(age + 1, d)
            g_last = gear
        if ok:
            best = min(best, total + penalty * max(target - e, 0.0) / de)
    return best


@pytest.mark.parametrize("seed", range(12))
def test_band_gears_is_the_brute_force_optimum(seed):
    """On edges that land on the band's nodes (no interpolation), LT-DP's gear DP is the exact optimum
    over every sequence of gears and edges, shifts, dwell and the end's shortfall included."""
    rng = np.random.default_rng(seed)
    K, G, M, de = 6, 3, 2, 1000.0
    e_n = rng.integers(0, M + 1, (G, K))
    e_de = rng.integers(-2, 3, (G, K, M)).astype(float) * de
    e_c = rng.uniform(0.0, 1.0, (G, K, M))
    stopped = rng.uniform(size=K) < 0.2
    feas = (e_n > 0).T | (rng.uniform(size=(K, G)) < 0.3)
    shift, d, last = float(rng.uniform(0.0, 0.8)), int(rng.integers(1, 4)), int(rng.integers(0, G + 1))
    target = float(rng.integers(-3, 4)) * de
    out = np.zeros(K, np.int64)
    total = band_gears(e_de, e_c, e_n, stopped, np.zeros(K + 1), -1e9, 1e9, target, de, 2 * K + 2, 0.5, shift, d,
                       feas, last, out)
    ref = _brute(e_de, e_c, e_n, stopped, target, de, 0.5, shift, d, feas, last)
    assert total == pytest.approx(ref, abs=1e-12) if np.isfinite(ref) else not np.isfinite(total)
    if np.isfinite(ref):        # its gears keep the rules
        assert np.all(out[stopped] == 0) and np.all(out[~stopped] > 0)
        assert not early_shifts(out, feas, d, last).any()


@pytest.fixture(scope="module")
def udds_demand(params):
    return drive_demand(load_drive(CYCLES / "udds.csv").segment(0, 300), params)


def test_gear_layers_with_free_shifts_give_the_plain_dp(params, udds_demand):
    """The gear-layer DP with a shift charge of 1e-12 kg is the plain DP's problem: the same fuel."""
    plain = StandardDP(params, 1000.0).solve(udds_demand, 0.5, 0.5)
    layered = StandardDP(_with(params, 1e-12), 1000.0).solve(udds_demand, 0.5, 0.5)
    assert layered.fuel_total == pytest.approx(plain.fuel_total, abs=1e-8)


@pytest.mark.parametrize("shift, dwell", [(2e-4, 0.0), (5e-5, 3.0), (0.0, 3.0)])
def test_standard_dp_with_the_gear_as_a_state(params, udds_demand, shift, dwell):
    """The plan's fuel holds each shift's charge, re-evaluates exactly, keeps the dwell, shifts less than
    the plan without the gear state, and is no dearer than that plan charged for its shifts where that
    one is a candidate (no dwell; both on the same grid)."""
    p = _with(params, shift, dwell)
    free = StandardDP(params, 1000.0).solve(udds_demand, 0.5, 0.5)
    plan = StandardDP(p, 1000.0).solve(udds_demand, 0.5, 0.5)
    c = check_plan(p, udds_demand, plan)
    assert c.n_violations == 0, c.describe_violations()
    assert c.fuel.sum() == pytest.approx(plan.fuel_total, abs=1e-9)
    assert plan.soc_final >= 0.5 - 1e-9
    assert gear_shifts(plan.gear) < gear_shifts(free.gear)
    if dwell > 1.0:     # the unconstrained plan shifts within the dwell (the check flags it): no candidate
        assert check_plan(p, udds_demand, free).count(V_DWELL) > 0
    else:
        assert plan.fuel_total <= free.fuel_total + shift * shift_steps(free.gear).sum() + 1e-5


@pytest.mark.long
@pytest.mark.parametrize("shift, dwell", [(2e-4, 0.0), (5e-5, 3.0)])
def test_ltdp_with_the_gear_as_a_state_against_the_standard_dp(params, tables, udds_demand, shift, dwell):
    """LT-DP with the gear as a state (gears by a DP in a band around the path, the path with its gears)
    against the standard DP with the gear as a state, on the DP's 1 kJ grid (README, Physics)."""
    p = _with(params, shift, dwell)
    ref = StandardDP(p, 1000.0).solve(udds_demand, 0.5, 0.5)
    plan = LookupDP(tables, p).solve(udds_demand, 0.5, 0.5)
    c = check_plan(p, udds_demand, plan)
    assert c.n_violations == 0, c.describe_violations()
    assert c.fuel.sum() == pytest.approx(plan.fuel_total, abs=1e-9)
    assert np.max(np.abs(c.d_energy - c.planned_d_energy)) < 1e-6
    assert plan.soc_final >= 0.5 - 1e-9 and plan.stats.gear_rounds >= 1
    assert abs(plan.fuel_total - ref.fuel_total) / ref.fuel_total < 3e-4


def test_forward_model_charges_every_shift(params, tables, udds_demand):
    """Simulated with and without a shift charge, the same set-points burn the charge once per shift."""
    drive = load_drive(CYCLES / "udds.csv").segment(0, 300)
    plan = LookupDP(tables, params).solve(udds_demand, 0.5, 0.5)
    a = simulate(params, drive, plan)
    b = simulate(_with(params, 3e-4), drive, plan)
    n = gear_shifts(plan.gear)
    assert n > 10
    assert b.fuel[-1] - a.fuel[-1] == pytest.approx(3e-4 * n, rel=1e-9)


def test_execution_keeps_the_dwell_and_charges_shifts(params, tables, udds_demand):
    """At the plan's own demand, the executor's gears keep the dwell (every shift after 3 s in its gear
    or forced), and with a shift charge it shifts less than without."""
    counts = {}
    for shift, dwell in ((0.0, 0.0), (2e-4, 3.0)):
        p = _with(params, shift, dwell)
        plan = LookupDP(tables, p).solve(udds_demand, 0.5, 0.5)
        ex = Executor(p, udds_demand.dt)
        gears = np.zeros(plan.n_steps, int)
        for k in range(plan.n_steps):
            d = udds_demand
            dd = DriverDemand(step=k, power=float(d.power[k]), speed=float(d.speed[k]), stopped=bool(d.stopped[k]),
                              air_density=float(d.air_density[k]))
            on = bool(k and plan.mode[k - 1] == MODE_HYBRID)
            gears[k] = ex.decide(plan, dd, float(plan.soc[k]), on).setpoint.gear
        feas = step_gears(udds_demand.power, udds_demand.speed, udds_demand.stopped, udds_demand.air_density,
                          udds_demand.dt, p)
        assert not early_shifts(gears, feas, dwell_steps(p, udds_demand.dt)).any()
        counts[shift] = gear_shifts(gears)
    assert counts[2e-4] < counts[0.0] / 2


def test_shift_fields_are_validated(tmp_path):
    src = (CYCLES.parents[1] / "config" / "vehicle.yaml").read_text()
    for field, bad in (("shift_fuel", "0.5"), ("min_dwell", "-1.0")):
        f = tmp_path / "v.yaml"
        f.write_text(src.replace(f"  {field}: 0.0", f"  {field}: {bad}"))
        with pytest.raises(ConfigError, match=f"transmission.{field}"):
            load_vehicle_config(f)


def test_standard_dp_keeps_a_long_dwell_on_a_coarse_grid(params, vail):
    """A dwell longer than the steps left and a 2 kJ grid (the config sweep's case): a layer held to its gear
    reaches less low than the bound of all gears, and a state the DP valued by extrapolating next to that
    bound found no control a few steps before the end. The bound is the layer's own (layer_bounds)."""
    p = _with(params, 0.0, 5.0)
    demand = drive_demand(vail.segment(0.0, 120.0), p)
    s0 = (p.e_min + 0.3 * (p.e_max - p.e_min)) / p.e_cap
    plan = StandardDP(p, 2000.0).solve(demand, s0, s0 + 0.005)
    c = check_plan(p, demand, plan)
    assert c.n_violations == 0, c.describe_violations()
    assert plan.soc_final >= s0 + 0.005 - 1e-9

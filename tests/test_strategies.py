"""The baseline strategies (ECMS, A-ECMS, CD-CS): their operating points against the exact model, their
final SOC, the bisected ECMS factor, the CD-CS rule, and their place in `ems-dp compare`."""
import json

import numpy as np
import pytest
from conftest import CYCLES

from ems_dp.errors import EmsDpError
from ems_dp.runtime.closed_loop import run_controller
from ems_dp.solvers.step_points import StepPoints
from ems_dp.solvers.strategies import make_strategy, parse_strategies
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.model import engine_torque_max, hybrid_split, motor_nodes, request_torque, shaft_speed
from ems_dp.vehicle.params import MODE_HYBRID
from ems_dp.vehicle.route import load_drive


@pytest.fixture(scope="module")
def udds():
    return load_drive(CYCLES / "udds.csv")


def test_operating_points_are_the_exact_model(params):
    """Every engine-on point is the model's split for its dE (the motor inversion gives its torques and
    fuel back), every point meets the request, none breaks a limit."""
    rng = np.random.default_rng(3)
    pts = StepPoints(params)
    n_t = params.mot_t.shape[0]
    tk, pk = np.empty(2 * n_t - 1), np.empty(2 * n_t - 1)
    checked = 0
    for _ in range(60):
        P, v = rng.uniform(-40e3, 60e3), rng.uniform(2.0, 35.0)
        n = pts.fill(P, v, False, 1.0, params.eng_rho_ref, 0.5 * params.e_cap)
        assert n > 0 and (P > 0 or not pts.best_effort)
        for i in range(n):
            g = pts.gear[i]
            ratio = params.ratios[g - 1]
            w = shaft_speed(v, ratio, params.r_wheel)
            t_req = request_torque(P / v * params.r_wheel, ratio, params.eta_trans)
            assert params.p_batt_min - 1e-6 <= pts.de[i] <= params.p_batt_max + 1e-6
            if pts.mode[i] != MODE_HYBRID:
                assert pts.fuel[i] == 0.0 and pts.t_ice[i] == 0.0
                continue
            assert pts.t_ice[i] + pts.t_em[i] == pytest.approx(t_req, abs=1e-9)
            assert 0.0 <= pts.t_ice[i] <= engine_torque_max(w, params.eng_rho_ref, params) + 1e-9
            tm_max = motor_nodes(w, params, tk, pk)
            te_max = engine_torque_max(w, params.eng_rho_ref, params)
            f, te, tm = hybrid_split(t_req, w, pts.de[i], 1.0, te_max, tm_max, params, pts.battery, tk, pk)
            assert f == pytest.approx(pts.fuel[i], rel=1e-6, abs=1e-12) and te == pytest.approx(pts.t_ice[i], abs=1e-4)
            checked += 1
    assert checked > 1000


def test_ecms_factor_is_bisected_to_the_target(params, solver_cfg, udds):
    """The plan ends at the target (above it by less than one step's largest battery energy), the factor
    is where the final SOC crosses the target, and the plan driven by the forward model lands there too."""
    ec = make_strategy("ecms", params, solver_cfg)
    demand = drive_demand(udds, params)
    plan = ec.solve(demand, 0.6, 0.5)
    s = plan.stats.equivalence_factor
    step = params.p_batt_max * 1.0 / params.e_cap
    assert 0.5 - 1e-4 <= plan.soc_final <= 0.5 + step
    final = lambda factor: ec.run(demand, 0.6, factor)[5][-1] / params.e_cap  # noqa: E731
    assert final(s * 0.98) < 0.5 < final(s * 1.02)
    assert 1.0 < s < 5.0
    sim = simulate(params, udds, plan, 0.6)
    assert sim.soc_final == pytest.approx(0.5, abs=2e-3)


@pytest.mark.parametrize("name, tol", [("aecms", 0.01), ("cdcs", 0.04)])
def test_controllers_land_on_their_target(params, solver_cfg, udds, name, tol):
    """In the loop with the forward model: A-ECMS within 0.01 of the target on UDDS, CD-CS within its
    sustaining band (soc_band 0.04); no step without an operating point."""
    sim, times, unmet = run_controller(params, udds, make_strategy(name, params, solver_cfg), 0.6, 0.5)
    assert not unmet and len(times) == udds.n_steps
    assert sim.soc_final == pytest.approx(0.5, abs=tol)


def test_cdcs_depletes_electric_first(params, solver_cfg):
    """While depleting (SOC above target + band) the engine runs only at steps no fuel-free point meets
    with a torque reserve (WLTC and then hard accelerations to 130 km/h, more than the motor gives);
    sustaining, it holds the SOC in its band."""
    from ems_dp.solvers.step_points import torque_reserve
    from ems_dp.vehicle.route import make_drive
    w = load_drive(CYCLES / "wltc_class3b.csv")
    burst = np.concatenate([np.linspace(0, 36.0, 9), np.full(30, 36.0), np.linspace(36.0, 0, 13), np.zeros(5)])
    v = np.concatenate([np.tile(burst, 4), w.speed])
    d = make_drive(np.arange(v.size, dtype=float), v, sin_slope=np.zeros(v.size), name="bursts + WLTC")
    rule = make_strategy("cdcs", params, solver_cfg)
    sim, _, unmet = run_controller(params, d, rule, 0.9, 0.4)
    demand = drive_demand(d, params)
    pts = StepPoints(params)
    engine_cd = 0
    for k in np.flatnonzero(sim.mode == MODE_HYBRID):
        if sim.soc[k] > 0.4 + rule.band:
            n = pts.fill(demand.power[k], demand.speed[k], demand.stopped[k], 1.0, demand.air_density[k],
                         sim.soc[k] * params.e_cap)
            ok = np.zeros(n, bool)
            torque_reserve(pts.gear, pts.t_em, pts.mode, n, demand.speed[k], demand.power[k], 1.0, params, pts.battery,
                           True, ok)
            assert not np.any((pts.mode[:n] != MODE_HYBRID) & ok), k     # no electric way to drive step k
            engine_cd += 1
    assert engine_cd > 0 and not unmet
    depleted = np.flatnonzero(sim.soc <= 0.4 + rule.band)
    assert depleted.size and np.all(sim.soc[depleted[0]:] >= 0.4 - rule.band - 0.01)
    print(f"\nCD-CS: {engine_cd} engine steps while depleting (demand above the electric limit)")


def test_cdcs_keeps_a_reserve_at_the_battery_limit(params, solver_cfg):
    """Vail from 600 s on the simulator's fallback rule alone: at 699 s and 736 s (39 kW at 25-27 m/s) the
    electric point sat at the battery's current limit (117 N m drew 59.7 of its 60 kW) and the car fell
    short of the demand within the step; with the reserve the engine helps and every step is met."""
    from ems_dp.runtime.simulator_core import SimulatorCore
    d = load_drive(CYCLES / "vail_to_golden_i70.csv").segment(600.0, 140.0)
    sim = SimulatorCore(params, d, 0.9, fallback=make_strategy("cdcs", params, solver_cfg))
    modes = []
    while not sim.done:
        modes.append(sim.run_step(None).mode)
    assert sim.fallback_steps == 140 and sim.unmet_traction_steps == 0
    assert modes[99] == MODE_HYBRID and modes[136] == MODE_HYBRID


def test_strategy_names_are_checked():
    assert parse_strategies("dp, ltdp,cdcs,dp") == ("dp", "ltdp", "cdcs")
    with pytest.raises(EmsDpError, match="unknown strategy rule"):
        parse_strategies("ltdp,rule")


@pytest.mark.long
def test_compare_json_has_every_strategy(capsys):
    from ems_dp.cli import main
    assert main(["compare", "--start", "200", "--duration", "300", "--soc-initial", "0.9", "--soc-final",
                 "0.85", "--strategies", "dp,ltdp,ecms,aecms,cdcs", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["strategies"]) == {"dp", "ltdp", "ecms", "aecms", "cdcs"}
    for name, s in out["strategies"].items():
        for key in ("fuel_g", "soc_final", "battery_kwh_per_100km", "total_energy_mj", "co2_g_per_km", "solve_s",
                    "solve_s_per_step", "fuel_g_at_target_soc", "fuel_at_target_soc_vs_dp_pct"):
            assert np.isfinite(s[key]), (name, key)
    assert out["strategies"]["dp"]["fuel_at_target_soc_vs_dp_pct"] == 0.0
    assert out["dp"]["fuel_g"] == out["strategies"]["dp"]["fuel_g"] and "error_pct" in out   # the paper's keys
    assert main(["compare", "--start", "200", "--duration", "100", "--soc-initial", "0.9", "--soc-final", "0.88",
                 "--strategies", "cdcs", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["strategies"]) == {"cdcs"} and "standard" not in out

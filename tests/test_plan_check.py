"""Plans re-evaluated step by step with the exact backward model, the friction tie-break, and the
forward model's agreement with the plans it executes."""
import numpy as np
import pytest
from conftest import CYCLES

from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.solvers.plan_check import V_BALANCE, V_ENGINE_ALTITUDE, V_ENGINE_SPEED, V_ENGINE_TORQUE, check_plan
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.model import battery_at, electric_range
from ems_dp.vehicle.params import MODE_HYBRID, Params
from ems_dp.vehicle.route import load_drive, make_drive

DRIVES = [("vail_to_golden_i70", 0.0, 1903.0, 0.9, 0.3), ("vail_to_golden_i70", 3800.0, 900.0, 0.5, 0.35),
          ("udds", 0.0, None, 0.6, 0.5), ("hwfet", 0.0, None, 0.9, 0.5), ("wltc_class3b", 0.0, None, 0.9, 0.6)]


@pytest.fixture(scope="module")
def lookup(tables, params):
    return LookupDP(tables, params)


@pytest.mark.parametrize("name, start, duration, soc0, soc1", DRIVES)
def test_every_ltdp_step_is_exact_and_feasible(lookup, params, name, start, duration, soc0, soc1):
    d = load_drive(CYCLES / f"{name}.csv").segment(start, duration)
    dem = drive_demand(d, params)
    plan = lookup.solve(dem, soc0, soc1)
    c = check_plan(params, dem, plan)
    # every set-point within the limits at the step's own speed, torques balance the actual request
    assert c.n_violations == 0, c.describe_violations()
    hybrid_or_traction = (plan.mode == MODE_HYBRID) | ((plan.mode > 0) & (dem.power > 0))
    assert np.abs(c.residual[hybrid_or_traction]).max() < 1e-3
    # the plan's battery energy and fuel are the model's, step by step and over the trip
    assert np.abs(c.energy_error).max() < 1.0                    # J
    assert abs(c.energy_error_total) < 2e3                       # J, the bound; here ~0
    np.testing.assert_allclose(c.fuel, plan.fuel, rtol=1e-9, atol=1e-12)
    assert plan.soc[-1] >= soc1 - 1e-9


def test_plans_keep_the_full_load_at_altitude(lookup, params, solver_cfg):
    """A plan made with the sea-level full load runs the engine above what it delivers at 2500-3400 m on
    half of its engine-on steps (plan_check counts them); the plan made with derating on, none; and the
    forward model holds such a set-point to the derated full load."""
    d = load_drive(CYCLES / "vail_to_golden_i70.csv").segment(0, 600)
    dem = drive_demand(d, params)
    assert dem.air_density.max() < 0.96
    flat = Params(**params._values._replace(eng_derate=0)._asdict())
    flat_plan = LookupDP(build_tables(flat, solver_cfg), flat).solve(dem, 0.9, 0.75)
    c = check_plan(params, dem, flat_plan)
    on = np.count_nonzero(flat_plan.mode == MODE_HYBRID)
    assert c.count(V_ENGINE_ALTITUDE) > 0.3 * on > 0
    assert c.count(V_ENGINE_TORQUE) == 0 and check_plan(flat, dem, flat_plan).n_violations == 0
    plan = lookup.solve(dem, 0.9, 0.75)
    c = check_plan(params, dem, plan)
    assert c.n_violations == 0, c.describe_violations()
    # driven, the sea-level plan's engine is held to the derated full load (N m short of its plan); the
    # derated plan's gets its torque but for the full-load curve's change with speed within a step
    def short(pl):
        on = pl.mode == MODE_HYBRID
        return pl.t_ice[on] - simulate(params, d, pl, 0.9).t_ice[on]
    assert np.count_nonzero(short(flat_plan) > 1.0) > 0.2 * on
    assert short(plan).max() < 0.2


def test_standard_dp_steps_are_exact_too(params, solver_cfg):
    d = load_drive(CYCLES / "vail_to_golden_i70.csv").segment(0, 300)
    dem = drive_demand(d, params)
    plan = StandardDP(params, 500.0, 1.0).solve(dem, 0.9, 0.8)
    c = check_plan(params, dem, plan)
    assert c.n_violations == 0, c.describe_violations()
    assert abs(c.energy_error_total) < 1.0


def test_check_plan_finds_infeasible_setpoints(lookup, params):
    d = load_drive(CYCLES / "vail_to_golden_i70.csv").segment(0, 300)
    dem = drive_demand(d, params)
    plan = lookup.solve(dem, 0.9, 0.8)
    k = int(np.flatnonzero(plan.mode == MODE_HYBRID)[0])
    bad = plan.__class__(**{**plan.__dict__, "gear": plan.gear.copy(), "t_em": plan.t_em.copy()})
    bad.gear[k] = len(params.ratios)          # top gear: engine below its coupled speed at this speed
    bad.t_em[k] += 5.0                        # and the torques no longer add up
    c = check_plan(params, dem, bad)
    assert c.violations[k] & V_BALANCE
    w = dem.speed[k] / params.r_wheel * params.ratios[-1]
    if w < params.eng_wmin:
        assert c.violations[k] & V_ENGINE_SPEED


def _descent(params):
    """A 600 s drive at 60 km/h with 440 s of -6 % grade: far more regeneration than the trip needs."""
    n = 600
    t = np.arange(n + 1.0)
    v = np.full(n + 1, 60 / 3.6)
    v[:20] = np.linspace(0, 60 / 3.6, 20)
    v[-20:] = np.linspace(60 / 3.6, 0, 20)
    grade = np.where((t > 60) & (t < 500), -0.06, 0.0)
    return make_drive(t, v, grade=grade)


def test_slack_target_regenerates_instead_of_friction_braking(lookup, params):
    """With the final-SOC target slack (no fuel needed), the plan still captures every joule the motor
    and battery can take: it ends as high as regenerating at every braking step would."""
    d = _descent(params)
    dem = drive_demand(d, params)
    plan = lookup.solve(dem, 0.5, 0.3)
    assert plan.fuel_total == 0.0
    # the most the battery can end at: electric driving, the most regeneration at every braking step
    n = 2 * params.mot_t.shape[0] - 1
    tk, pk = np.empty(n), np.empty(n)
    e = 0.5 * params.e_cap
    for k in range(dem.n_steps):
        if dem.stopped[k]:
            continue
        des = [electric_range(dem.power[k], dem.speed[k], g, dem.dt, params, battery_at(0.0, params), tk, pk)[0]
               for g in range(len(params.ratios))]
        e = min(e - min(x for x in des if x == x), params.e_max)
    assert plan.soc[-1] * params.e_cap >= e - 1e3          # within one lattice step (1 kJ)
    # the standard DP's tie-break is not held to this (its interpolated cost-to-go decides ties)


def test_forward_model_follows_the_plans(lookup, params):
    """The forward model driving the plan's set-points ends at the planned SOC and fuel."""
    for name, start, duration, soc0, soc1 in DRIVES[:3]:
        d = load_drive(CYCLES / f"{name}.csv").segment(start, duration)
        dem = drive_demand(d, params)
        plan = lookup.solve(dem, soc0, soc1)
        res = simulate(params, d, plan, soc_initial=soc0)
        assert res.soc_final == pytest.approx(soc1, abs=1e-3)
        assert res.fuel_total == pytest.approx(plan.fuel_total, rel=2e-3, abs=1e-4)
        assert res.speed_rms_error < 0.02


@pytest.fixture(scope="module")
def with_start_cost(tmp_path_factory, solver_cfg):
    """Params and LT-DP with a fuel cost of 0.5 g per engine start."""
    import shutil

    import yaml
    from conftest import CONFIG

    from ems_dp.config import load_vehicle_config
    from ems_dp.solvers.ltdp.table_cache import load_or_build
    from ems_dp.vehicle.params import build_params
    d = tmp_path_factory.mktemp("start_cost")
    shutil.copytree(CONFIG / "maps", d / "maps")
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    data["engine"]["start_fuel"] = 0.0005
    (d / "vehicle.yaml").write_text(yaml.safe_dump(data))
    vc = load_vehicle_config(d / "vehicle.yaml")
    p = build_params(vc)
    return p, LookupDP(load_or_build(vc, solver_cfg, p, log=lambda m: None), p)


@pytest.mark.long
def test_engine_start_cost(with_start_cost, lookup, params, solver_cfg):
    """With a cost per start both solvers carry the engine state: the plans start the engine less, match
    each other, and their fuel holds every start, as the forward model burns it."""
    from ems_dp.vehicle.metrics import engine_starts
    p, lt = with_start_cost
    d = load_drive(CYCLES / "udds.csv").segment(0, 600)
    dem = drive_demand(d, p)
    pl = lt.solve(dem, 0.6, 0.55)
    ps = StandardDP.from_config(p, solver_cfg).solve(dem, 0.6, 0.55)
    free = lookup.solve(drive_demand(d, params), 0.6, 0.55)          # starts free: many more of them
    n_l, n_free = engine_starts(pl.mode).sum(), engine_starts(free.mode).sum()
    assert 0 < n_l < n_free / 2
    assert abs(pl.fuel_total - ps.fuel_total) / max(ps.fuel_total, 0.1) < 5e-4
    c = check_plan(p, dem, pl)
    assert c.n_violations == 0 and abs(c.energy_error_total) < 1.0
    assert c.fuel.sum() == pytest.approx(pl.fuel_total, rel=1e-9)            # the starts are in the plan
    res = simulate(p, d, pl, soc_initial=0.6)
    assert res.fuel_total == pytest.approx(pl.fuel_total, rel=2e-3)
    # the start-oblivious plan, driven with starts that cost, burns more
    assert simulate(p, d, free, soc_initial=0.6).fuel_total > res.fuel_total + (n_free - n_l) * 0.0003


def test_tiny_start_cost_changes_nothing(tmp_path, solver_cfg, lookup, params):
    """The two-state solve with a negligible start cost gives the one-state solve's fuel."""
    import shutil

    import yaml
    from conftest import CONFIG

    from ems_dp.config import load_vehicle_config
    from ems_dp.solvers.ltdp.table_cache import load_or_build
    from ems_dp.vehicle.params import build_params
    shutil.copytree(CONFIG / "maps", tmp_path / "maps")
    data = yaml.safe_load((CONFIG / "vehicle.yaml").read_text())
    data["engine"]["start_fuel"] = 1e-9
    (tmp_path / "v.yaml").write_text(yaml.safe_dump(data))
    vc = load_vehicle_config(tmp_path / "v.yaml")
    p = build_params(vc)
    lt = LookupDP(load_or_build(vc, solver_cfg, p, log=lambda m: None), p)
    d = load_drive(CYCLES / "vail_to_golden_i70.csv").segment(0, 600)
    a = lookup.solve(drive_demand(d, params), 0.9, 0.75)
    b = lt.solve(drive_demand(d, p), 0.9, 0.75)
    assert b.fuel_total == pytest.approx(a.fuel_total, rel=2e-4)

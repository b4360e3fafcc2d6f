"""The battery over its SOC (`battery.model: table`): the cell table scaled to the pack, the energy balance at
the terminals in both directions, the state's integration against a fine-step reference in the data's own
(charge) variable, the planners on it, and a damaged table or a temperature outside it refused at load."""
import math

import numpy as np
import pytest
from conftest import ROOT, vehicle_copy

from ems_dp.config import load_solver_config, load_vehicle_config
from ems_dp.errors import ConfigError
from ems_dp.maps import load_battery_curves
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.tables import build_tables
from ems_dp.solvers.plan_check import check_plan
from ems_dp.solvers.standard_dp import StandardDP
from ems_dp.vehicle import model as M
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive

TABLE = ROOT / "config" / "maps" / "battery_saft_6ah_li_ion.csv"


def _config(tmp_path, edit=None, table=TABLE):
    def change(data):
        data["battery"].update(model="table", cell_table=str(table))
        if edit:
            edit(data)
    return load_vehicle_config(vehicle_copy(tmp_path, change))


def _cell(temperature_c=25.0):
    """The table's rows at one of its temperatures, read here apart from the package: soc, ocv, r_dis, r_chg."""
    rows = np.array([[float(x) for x in ln.split(",")] for ln in TABLE.read_text().splitlines()
                     if ln and not ln.startswith("#") and not ln.startswith("temperature")])
    rows = rows[rows[:, 0] == temperature_c]
    return rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]


@pytest.fixture(scope="module")
def params(tmp_path_factory):
    return build_params(_config(tmp_path_factory.mktemp("bat")))


def test_the_cell_is_scaled_to_the_pack(tmp_path, params):
    cfg = _config(tmp_path)
    b = cfg["battery"]
    bc = load_battery_curves(cfg)
    soc, ocv, r_dis, r_chg = _cell()
    # the mean OCV over the charge 0..1 is the pack's nominal voltage: the capacity is the energy empty-to-full
    s = np.linspace(0.0, 1.0, 200001)
    k_v = b["open_circuit_voltage"] / np.trapezoid(np.interp(s, soc, ocv), s)
    k_r = b["internal_resistance"] / np.interp(0.5, soc, r_dis)
    # at each grid point of the state of energy u: the charge s(u) by bisection of the energy integral
    v = np.interp(s, soc, ocv)
    e = np.concatenate([[0.0], np.cumsum(0.5 * np.diff(s) * (v[1:] + v[:-1]))])
    u = np.linspace(0.0, 1.0, len(bc.voltage))
    s_u = np.interp(u * e[-1], e, s)
    assert np.allclose(bc.soc_charge, s_u, atol=1e-6)
    assert np.allclose(bc.voltage, k_v * np.interp(s_u, soc, ocv), rtol=1e-6)
    assert np.allclose(bc.r_discharge, k_r * np.interp(s_u, soc, r_dis), rtol=1e-5)
    assert np.allclose(bc.r_charge, k_r * np.interp(s_u, soc, r_chg), rtol=1e-5)
    # the state the solvers see: battery_at on the grid
    for i in (0, 30, 100, 190, 200):
        assert M.battery_at(u[i] * params.e_cap, params) == pytest.approx(
            (bc.voltage[i], bc.r_discharge[i], bc.r_charge[i]), rel=1e-12)
    # the power limits: the current limits at the lowest OCV of the window
    v_low = float(np.interp(b["soc_min"], u, bc.voltage))
    assert params.p_batt_max == pytest.approx(v_low * b["current_max_discharge"], rel=1e-12)
    assert params.p_batt_min == pytest.approx(-v_low * b["current_max_charge"], rel=1e-12)


def test_the_energy_balance_at_the_terminals_both_ways(params):
    """Chemical power = terminal power + I^2 R, I = chemical power / OCV, R of the direction of the current,
    at random states of the window and random powers."""
    rng = np.random.default_rng(3)
    n = 0
    for _ in range(3000):
        e = rng.uniform(params.e_min, params.e_max)
        b = M.battery_at(e, params)
        p_dc = rng.uniform(-60e3, 45e3)
        pb = M.battery_internal_power(p_dc, params, b)
        if not pb < math.inf:
            continue
        n += 1
        i = pb / b[0]
        r = b[1] if p_dc > 0 else b[2]
        assert pb == pytest.approx(p_dc + i * i * r, rel=1e-10, abs=1e-6)
        assert M.battery_terminal_power(pb, b) == pytest.approx(p_dc, rel=1e-10, abs=1e-6)
        assert abs(i) <= 200.0 * (1 + 1e-5)          # the current limits
    assert n > 2000


def test_a_low_soc_delivers_less_than_the_middle(params):
    """The data's resistance rises ~2.2x from SOC 0.5 to 0.15: 40 kW at the terminals costs more internal
    energy there, and the most the terminals get falls."""
    lo, mid = M.battery_at(0.16 * params.e_cap, params), M.battery_at(0.5 * params.e_cap, params)
    assert lo[1] > 1.8 * mid[1] and lo[0] < mid[0]
    assert M.battery_internal_power(20e3, params, lo) > M.battery_internal_power(20e3, params, mid) * 1.01
    assert M.battery_internal_power(40e3, params, lo) == math.inf       # beyond V^2 / 4R there
    assert M.battery_internal_power(40e3, params, mid) < math.inf


def _fine_reference(params, cfg, p_dc, soc0_charge, seconds, h=1e-3):
    """The charge-based SOC after `seconds` at constant terminal power p_dc (W) from the data itself: the
    cell's OCV and resistance over the charge (not the package's state-of-energy grid), RK4 at h s."""
    soc, ocv, r_dis, r_chg = _cell()
    b = cfg["battery"]
    s = np.linspace(0.0, 1.0, 200001)
    k_v = b["open_circuit_voltage"] / np.trapezoid(np.interp(s, soc, ocv), s)
    k_r = b["internal_resistance"] / np.interp(0.5, soc, r_dis)
    q = params.e_cap / b["open_circuit_voltage"]          # C: energy = q * mean OCV

    def ds(x):
        v = k_v * np.interp(x, soc, ocv)
        r = k_r * np.interp(x, soc, r_dis if p_dc > 0 else r_chg)
        i = (v - math.sqrt(v * v - 4.0 * r * p_dc)) / (2.0 * r)       # V I - R I^2 = p_dc
        return -i / q

    x = soc0_charge
    for _ in range(int(round(seconds / h))):
        a = ds(x)
        bb = ds(x + 0.5 * h * a)
        c = ds(x + 0.5 * h * bb)
        d = ds(x + h * c)
        x += h / 6.0 * (a + 2 * bb + 2 * c + d)
    return x


@pytest.mark.parametrize("p_dc,soc0,seconds", [(25e3, 0.8, 300), (15e3, 0.45, 200), (-30e3, 0.2, 200),
                                               (-20e3, 0.5, 200)])
def test_the_state_integrates_like_the_cell_at_fine_steps(tmp_path, params, p_dc, soc0, seconds):
    """The model's steps in the battery's energy, each with the battery of the state it starts from, against
    the fine-step integration of the charge with the data's own curves (0.2-0.6 of the capacity moved):
    the planners' 1 s steps within 3e-4 of the capacity (the resistance's steep rise below SOC 0.3 is
    taken at each step's start), converging at first order to the data (0.1 s: ten times closer; 0.01 s: the
    state-of-energy grid's own 1e-5)."""
    cfg = _config(tmp_path)
    bc = load_battery_curves(cfg)
    u = np.linspace(0.0, 1.0, len(bc.voltage))
    ref = _fine_reference(params, cfg, p_dc, soc0, float(seconds), h=1e-2)
    assert abs(ref - soc0) > 0.2
    err = []
    for h in (1.0, 0.1, 0.01):
        e = float(np.interp(soc0, bc.soc_charge, u)) * params.e_cap
        for _ in range(int(round(seconds / h))):
            e -= M.battery_internal_power(p_dc, params, M.battery_at(e, params)) * h
        err.append(abs(float(np.interp(e / params.e_cap, u, bc.soc_charge)) - ref))
    assert err[0] < 3e-4 and err[1] < max(0.12 * err[0], 1e-5) and err[2] < 1e-5, err


def _plan_both(params, tmp_path, cycle, seconds, soc0, soc1):
    solver = load_solver_config()
    tables = build_tables(params, solver)
    d = load_drive(ROOT / "data" / "cycles" / cycle).segment(0, seconds)
    dem = drive_demand(d, params)
    lt = LookupDP(tables, params).solve(dem, soc0, soc1)
    return dem, lt, StandardDP.from_config(params, solver).solve(dem, soc0, soc1)


@pytest.mark.long
def test_ltdp_is_exact_on_the_battery_over_the_soc(tmp_path, params):
    """LT-DP on a 5 min window of the mountain drive from a low SOC (where the resistance changes most)
    against the standard DP, which evaluates the battery at every grid state: within 0.03 %, the plan's
    energies those of its torques at its own states (plan_check to nanojoules), 0 violations."""
    dem, lt, dp = _plan_both(params, tmp_path, "vail_to_golden_i70.csv", 300, 0.45, 0.25)
    chk = check_plan(params, dem, lt)
    assert chk.n_violations == 0
    assert float(np.max(np.abs(chk.energy_error))) < 1e-6
    assert lt.soc_final >= 0.25 - 1e-6
    assert lt.stats.battery_passes >= 2
    f_lt, f_dp = float(np.sum(lt.fuel)), float(np.sum(dp.fuel))
    # (the window is mostly electric and burns 2.5 g, where LT-DP is 0.017 g above the reference; the
    # drives' figures are in the README)
    assert f_lt <= f_dp * 1.0003 + 2e-5, (f_lt, f_dp)
    assert check_plan(params, dem, dp).n_violations == 0


@pytest.mark.long
def test_the_passes_settle_on_the_2h_drive_with_every_model_on(tmp_path):
    """The whole 5905 s drive, 0.9 -> 0.3, the battery, gearbox and inverter tables and the altitude derating
    on: each pass after the first searches a trust region around the one before, so the passes settle
    (without it they swung between a high and a low trajectory, ending 0.05 off the target). The plan ends at
    its target, exact at its own states, 0 violations; its fuel within 0.03 % of the standard DP's 3259.15 g
    (125 J grid, 49 min: README, Physics)."""
    def all_on(data):
        data["transmission"]["losses"] = "table"
        data["inverter"].update(included_in_motor_map=False, losses="table")
    params = build_params(_config(tmp_path, all_on))
    tables = build_tables(params, load_solver_config())
    dem = drive_demand(load_drive(ROOT / "data" / "cycles" / "vail_to_golden_i70.csv"), params)
    plan = LookupDP(tables, params).solve(dem, 0.9, 0.3)
    assert plan.status == "ok" and 0.3 - 1e-6 <= plan.soc_final < 0.3005, (plan.status, plan.soc_final)
    assert plan.stats.battery_passes > 4
    chk = check_plan(params, dem, plan)
    assert chk.n_violations == 0 and float(np.max(np.abs(chk.energy_error))) < 1e-6
    assert plan.soc.min() >= params.e_min / params.e_cap - 1e-9
    assert abs(plan.fuel_total / 3.25915 - 1.0) < 3e-4, plan.fuel_total


def test_damaged_tables_and_temperatures_outside_are_refused(tmp_path):
    def temp(t):
        return lambda d: d["battery"].update(temperature=t)
    with pytest.raises(ConfigError, match="battery.temperature"):
        build_params(_config(tmp_path, temp(250.0)))
    text = TABLE.read_text()
    bad = tmp_path / "bad.csv"
    bad.write_text(text.replace("25,0.4,3.518", "25,0.4,3.318"))       # the OCV falls as the SOC rises
    with pytest.raises(ConfigError, match="falls"):
        build_params(_config(tmp_path, table=bad))
    bad.write_text(text.replace("25,0.6,3.616,0.00505", "25,0.6,3.616,-0.00505"))
    with pytest.raises(ConfigError, match="> 0"):
        build_params(_config(tmp_path, table=bad))
    bad.write_text(text.replace("41,0.8,", "41,0.85,"))
    with pytest.raises(ConfigError, match="other SOC points"):
        build_params(_config(tmp_path, table=bad))
    # between the table's temperatures: linear
    p0, p1, pm = (build_params(_config(tmp_path, temp(t))) for t in (298.15, 314.15, 306.15))
    assert np.allclose(pm.bat_rd, 0.5 * (p0.bat_rd + p1.bat_rd), rtol=0.05)
    # the pack's scale holds at 25 C: a cold cell's resistance reaches the pack (the data: ~2.9x at 0 C)
    cold = build_params(_config(tmp_path, temp(273.15)))
    assert cold.bat_rd[100] > 2.5 * p0.bat_rd[100]
    assert p0.bat_rd[100] == pytest.approx(p0.r_batt, rel=0.01)


@pytest.mark.long
def test_the_closed_loop_drives_on_the_battery_over_the_soc(params, monkeypatch):
    """The planner core on the battery over the SOC, under a noisy prediction renewed every 10 s: the car
    drives the trip (no unmet step, the trace held), the trip ends at its target, and no replan fails. (One
    of 59 did: every pass had a braking step planned at the charge limit of its reference's battery, which
    the battery of the state it reached took 4 kJ off the reference with 6e-5 too much; such a step now
    regenerates what its own state takes and the friction brakes the rest.)"""
    from ems_dp.runtime.closed_loop import run_inprocess
    from ems_dp.runtime.planner_core import PlannerSettings
    from ems_dp.vehicle.prediction import PredictionError
    solver = load_solver_config()
    lookup = LookupDP(build_tables(params, solver), params)
    checked = []
    solve = LookupDP.solve

    def checked_solve(self, demand, *args, **kwargs):     # every replan's plan, re-evaluated exactly
        plan = solve(self, demand, *args, **kwargs)
        chk = check_plan(self.params, demand, plan)
        checked.append((chk.n_violations, float(np.max(np.abs(chk.energy_error)))))
        return plan
    monkeypatch.setattr(LookupDP, "solve", checked_solve)
    d = load_drive(ROOT / "data" / "cycles" / "vail_to_golden_i70.csv").segment(0, 600)
    r = run_inprocess(lookup, d, 0.45, PlannerSettings(soc_target=0.25),
                      prediction=PredictionError(noise_std=1.5, update_period=10))
    assert len(checked) > 50 and all(n == 0 and err < 1e-6 for n, err in checked), checked
    assert r.unmet_traction_steps == 0 and r.speed_max_error_mps < 0.2
    assert not r.replans_failed, r.replans_failed
    assert abs(r.soc_final - 0.25) < 0.01

"""Forward model bookkeeping and the Table IV metrics (eq. 41-42 corrected)."""
import numpy as np
import pytest

from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import EV_ENGINE_CLAMPED, ForwardModel, simulate
from ems_dp.vehicle.metrics import consumption, relative_error_pct
from ems_dp.vehicle.params import MODE_HYBRID


@pytest.fixture(scope="module")
def run(vail, params, tables, solver_cfg):
    d = vail.segment(300, 500)
    dem = drive_demand(d, params)
    plan = LookupDP.from_config(tables, params, solver_cfg).solve(dem, 0.85, 0.7)
    return d, plan, simulate(params, d, plan)


def test_tracks_the_cycle(run):
    d, plan, res = run
    assert res.speed_rms_error < 0.1
    assert res.speed_max_error < 1.0
    assert res.distance == pytest.approx(d.distance, rel=0.005)


def test_energy_bookkeeping(run, params):
    d, plan, res = run
    # SOC drop equals the integrated internal battery power; fuel equals the integrated fuel rate
    assert (res.soc[0] - res.soc[-1]) * params.e_cap == pytest.approx(np.sum(res.p_batt) * d.dt, rel=1e-9)
    assert np.all(np.diff(res.fuel) >= 0)
    # engine only burns fuel on hybrid steps
    hyb = plan.mode == MODE_HYBRID
    assert np.all(np.diff(res.fuel)[~hyb] == 0)
    assert np.all(res.t_ice[~hyb] == 0)
    # the closed loop stays close to the plan's prediction
    assert res.soc_final == pytest.approx(plan.soc_final, abs=0.01)
    assert res.fuel_total == pytest.approx(plan.fuel_total, rel=0.02)


def test_saturations_are_reported(vail, params):
    d = vail.segment(300, 20)
    fm = ForwardModel(params, d, 0.8)
    ev = 0
    for _ in range(d.n_steps):
        out = fm.step(5, MODE_HYBRID, 500.0, 0.0)     # absurd engine torque
        ev |= int(out[7])
    assert ev & EV_ENGINE_CLAMPED


def test_metrics_eq41_eq42_corrected(params):
    # 33.1 km, SOC 0.9 -> 0.3 on 4 kWh, 0.83 kg fuel
    m = consumption(params, 33.1e3, 0.9, 0.3, 0.83)
    e_el = 0.6 * 4 * 3.6e6
    assert m.battery_kwh_per_100km == pytest.approx(0.6 * 4 / 33.1 * 100)
    assert m.total_energy_mj == pytest.approx((e_el + 0.83 * 42.6e6) / 1e6)
    assert m.co2_g_per_km == pytest.approx((110 * e_el / 1e6 + 3170 * 0.83) / 33.1)
    assert m.fuel_l_per_100km == pytest.approx(0.83 / 0.749 / 33.1 * 100)
    assert m.fuel_g == pytest.approx(830.0)
    assert relative_error_pct(101.0, 100.0) == pytest.approx(1.0)


def test_drivability_counts():
    """Engine starts: a hybrid step after a non-hybrid one (the first too, from an engine that was off);
    gear shifts: changes between two engaged gears, neutral in between counting as no gear."""
    from ems_dp.vehicle.metrics import drivability, is_gear_shift
    from ems_dp.vehicle.params import MODE_ELECTRIC, MODE_STANDSTILL
    H, E, S = MODE_HYBRID, MODE_ELECTRIC, MODE_STANDSTILL
    mode = [H, H, E, S, H, E, H]
    gear = [1, 2, 2, 0, 2, 3, 0]
    assert drivability(gear, mode) == {"engine_starts": 3, "gear_shifts": 2}      # 1->2, 2->(N)->2 none, 2->3
    assert drivability(gear, mode, engine_on=True)["engine_starts"] == 2
    assert drivability([0, 0], [S, S]) == {"engine_starts": 0, "gear_shifts": 0}
    assert is_gear_shift(2, 1) and not is_gear_shift(0, 1) and not is_gear_shift(2, 0) and not is_gear_shift(3, 3)

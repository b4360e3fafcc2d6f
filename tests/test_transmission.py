"""The gearbox loss table (transmission.losses: table): the inversion the backward model makes, the energy
balance in both directions of power, the table's own values, the constant efficiency as before, and LT-DP
still exact against the reference DP with the table on."""
import numpy as np
import pytest
from conftest import ROOT, vehicle_copy

from ems_dp.app.setup import Setup
from ems_dp.config import load_vehicle_config
from ems_dp.errors import ConfigError
from ems_dp.maps import load_transmission_loss
from ems_dp.vehicle import model as M
from ems_dp.vehicle.params import build_params


def _table_config(tmp_path, edit=None):
    def change(data):
        data["transmission"].update(losses="table",
                                    loss_table=str(ROOT / "config" / "maps" / "transmission_loss_vw.csv"))
        if edit:
            edit(data)
    return vehicle_copy(tmp_path, change)


@pytest.fixture(scope="module")
def table_params(tmp_path_factory):
    return build_params(load_vehicle_config(_table_config(tmp_path_factory.mktemp("tx"))))


def test_energy_balance_and_inversion_in_both_directions(table_params):
    """Input power = output power + loss power, the loss >= 0, whichever way the power flows; the backward
    model's input torque for a wheel torque gives that wheel torque back through the forward model."""
    p = table_params
    rng = np.random.default_rng(3)
    for _ in range(400):
        g = int(rng.integers(0, len(p.ratios)))
        w = float(rng.uniform(0.0, 650.0))
        t_in = float(rng.uniform(-500.0, 500.0))
        t_out = M.gearbox_output_torque(t_in, g, w, p)
        w_out = w / p.ratios[g]
        loss_power = t_in * w - t_out * w_out
        assert loss_power >= -1e-9                                   # (0 at standstill)
        if w > 1.0:
            assert loss_power > 0.0           # motoring the wheel gets less, braking the input does
        assert M.gearbox_input_torque(t_out, g, w, p) == pytest.approx(t_in, abs=1e-9)
    # motoring: the wheel gets less than the input gives; braking: the input gets less than the wheel gives
    w = 300.0
    for g in range(len(p.ratios)):
        r = p.ratios[g]
        assert 0.80 < M.gearbox_output_torque(100.0, g, w, p) / (100.0 * r) < 0.99
        assert 0.80 < M.gearbox_input_torque(-100.0 * r, g, w, p) / -100.0 < 0.99


def test_the_table_is_what_the_model_reads(table_params, tmp_path):
    """At the table's own points the model's loss torque is the table's; the constant efficiency is the
    default and gives eq. 6 exactly."""
    p = table_params
    tl = load_transmission_loss(load_vehicle_config(_table_config(tmp_path)), p.ratios)
    for g, i, j in [(0, 5, 10), (3, 20, 40), (6, 33, 52), (2, 0, 26)]:
        w, t = tl.speed[i], tl.torque[j]
        assert t - M.gearbox_output_torque(t, g, w, p) / p.ratios[g] == pytest.approx(tl.loss[g, i, j], abs=1e-9)
    q = Setup.load().params
    assert q.trans_table == 0
    for t_wheel in (-300.0, 0.0, 250.0):
        assert M.gearbox_input_torque(t_wheel, 2, 200.0, q) == M.request_torque(t_wheel, q.ratios[2], q.eta_trans)


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d["transmission"].__setitem__("loss_table", "/nonexistent/tx.csv"), "cannot read"),
    (lambda d: d["transmission"].__setitem__("final_drive", [4.0] * 7), "regenerate the table"),
    (lambda d: d["transmission"].__setitem__("losses", "guess"), "'transmission.losses' must be one of"),
])
def test_a_wrong_table_is_refused_at_load(tmp_path, edit, needle):
    with pytest.raises(ConfigError, match=needle):
        build_params(load_vehicle_config(_table_config(tmp_path, edit)))


@pytest.mark.parametrize("body, needle", [
    ("\n", "needs a header and at least two rows"),          # (was an IndexError, found by test_fuzz_files)
    (None, "a NaN or infinite value"),
    ("gear", "whole numbers 1..7"),                         # (a gear of 1e300 was cast to an int)
])
def test_a_damaged_table_is_refused_at_load(tmp_path, body, needle):
    src = (ROOT / "config" / "maps" / "transmission_loss_vw.csv").read_text().splitlines()
    head = next(i for i, ln in enumerate(src) if ln and not ln.startswith("#"))
    if body is None:
        src[head + 3] = src[head + 3].rsplit(",", 1)[0] + ",nan"
    elif body == "gear":
        src[head + 1] = "1e300" + src[head + 1][1:]
    else:
        src = [ln for ln in src if ln.startswith("#")] + [body]
    (tmp_path / "tx.csv").write_text("\n".join(src) + "\n")
    with pytest.raises(ConfigError, match=needle):
        build_params(load_vehicle_config(_table_config(tmp_path, lambda d: d["transmission"].__setitem__(
            "loss_table", str(tmp_path / "tx.csv")))))


def _both_tables(data):
    data["inverter"].update(included_in_motor_map=False, losses="table",
                            loss_table=str(ROOT / "config" / "maps" / "inverter_loss_igbt_spwm.csv"))


@pytest.mark.long      # two standard DPs
def test_ltdp_stays_exact_with_the_loss_tables(tmp_path):
    """UDDS and HWFET (their first minutes) with the gearbox table and the inverter table (added to the
    motor map): LT-DP within 0.03 % of the standard DP, no plan_check violation, both at the target."""
    from ems_dp.app.compare import compare
    from ems_dp.solvers.plan_check import check_plan
    from ems_dp.vehicle.demand import drive_demand
    from ems_dp.vehicle.route import load_drive
    setup = Setup.load(vehicle_config=_table_config(tmp_path, _both_tables), cache_dir=tmp_path / "cache")
    assert setup.params.eta_inv == 1.0 and setup.params.trans_table == 1
    # (the first 600 / 400 s: the standard DP is what the test pays for; the whole cycles are in the README
    # physics table, benchmarks/physics_table.py)
    for cycle, dur, s0, s1 in (("udds", 600, 0.6, 0.55), ("hwfet", 400, 0.9, 0.8)):
        d = load_drive(ROOT / "data" / "cycles" / f"{cycle}.csv").segment(0, dur)
        res = compare(setup, d, s0, s1)
        assert abs(res.error_pct["fuel_l_per_100km"]) < 0.03, cycle
        plan = res.ltdp.plan
        assert abs(plan.soc_final - s1) < 1e-3
        chk = check_plan(setup.params, drive_demand(d, setup.params), plan)
        assert chk.n_violations == 0, chk.describe_violations()
        assert np.max(np.abs(chk.residual[np.isfinite(chk.residual)])) < 1e-3          # N m
        assert np.max(np.abs(chk.energy_error)) < 1.0                                  # J per step

"""The second vehicle (config/vehicles/phev_1900_6spd): its own maps, gears and battery go through the same
pipeline: tables cached beside the first vehicle's, LT-DP against the reference, plan_check, a batch with
both vehicles as variants, and a report that says which vehicle it shows."""
import numpy as np
import pytest
import yaml
from conftest import ROOT

from ems_dp.app.batch import load_manifest, read_rows, run_batch
from ems_dp.app.setup import Setup

SECOND = ROOT / "config" / "vehicles" / "phev_1900_6spd" / "vehicle.yaml"
CYCLES = ROOT / "data" / "cycles"


def test_the_second_vehicle_loads_with_its_own_components():
    p = Setup.load(vehicle_config=SECOND).params
    q = Setup.load().params
    assert len(p.ratios) == 6 and len(q.ratios) == 7
    assert p.e_cap == pytest.approx(10 * 3.6e6) and p.eng_tmax == pytest.approx(145.2)
    assert p.mot_tmax == pytest.approx(274.4) and p.mot_w[-1] > q.mot_w[-1]       # 8500 rpm map
    # the motor's fill is non-decreasing in torque on this map too
    assert np.all(np.diff(p.mot_loss, axis=1) >= 0.0)


@pytest.mark.long      # two standard DPs with a 10 kWh lattice, a report
def test_second_vehicle_pipeline(tmp_path):
    from ems_dp.app.compare import compare
    from ems_dp.app.make_report import make_report
    from ems_dp.solvers.plan_check import check_plan
    from ems_dp.vehicle.demand import drive_demand
    from ems_dp.vehicle.route import load_drive
    cache = tmp_path / "cache"
    first, second = Setup.load(cache_dir=cache), Setup.load(vehicle_config=SECOND, cache_dir=cache)
    first.tables()
    second.tables()
    assert len(list(cache.glob("ltdp_*.npz"))) == 2                 # side by side, each under its own key
    d = load_drive(CYCLES / "hwfet.csv").segment(0, 400)    # (the standard DP on a 10 kWh lattice is the cost)
    res = compare(second, d, 0.35, 0.32)
    # relative to max(standard, 100 g), as the compare table (metrics.vs_optimum_pct)
    gap = (res.ltdp.metrics["fuel_g"] - res.dp.metrics["fuel_g"]) / max(res.dp.metrics["fuel_g"], 100.0) * 100
    assert abs(gap) < 0.03 and abs(res.ltdp.plan.soc_final - 0.32) < 1e-3
    chk = check_plan(second.params, drive_demand(d, second.params), res.ltdp.plan)
    assert chk.n_violations == 0, chk.describe_violations()
    rep = make_report(second, d.segment(0, 120), 0.35, 0.34, out_dir=tmp_path / "report")
    assert "phev_1900_6spd" in rep.index.read_text()
    # a batch with both vehicles as variants
    man = tmp_path / "two.yaml"
    man.write_text(yaml.safe_dump({
        "drives": [{"path": str(CYCLES / "udds.csv"), "window_s": 300}], "soc_pairs": [[0.6, 0.58]],
        "variants": [{"name": "first"}, {"name": "second", "vehicle_config": str(SECOND)}],
        "strategies": ["ltdp"]}))
    run_batch(load_manifest(man), tmp_path / "out", scheduler="none", cache_dir=cache)
    rows = read_rows(tmp_path / "out")
    kwh = {r["variant"]: r["battery_kwh"] for r in rows if r["status"] == "ok"}
    assert kwh == {"first": 4.0, "second": 10.0}

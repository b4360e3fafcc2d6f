"""The route source's grade bias, measured by energy (grade_bias.py): exact on a drive whose demand is the
model's, within the deadband for a source with the right road whatever its speed errors, and planned away
in the closed loop."""
import numpy as np
import pytest
from conftest import ROOT

from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.grade_bias import DEADBAND, GradeBias
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.prediction import PredictionError, predict_route
from ems_dp.vehicle.route import load_drive


def _measure(params, d, err, every=10, seed=0):
    """Feed a drive's demands and the source's predictions as the planner gets them; the raw bias
    measured at each prediction after the first 2 km."""
    dem = drive_demand(d, params)
    g = GradeBias(params, d.dt)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(0, d.n_steps - 20, every):
        for j in range(max(k - every, 0), k):
            g.record_demand(j, float(dem.power[j]), float(dem.speed[j]))
        out.append(g.bias(k, deadband=0.0))
        r = predict_route(d, k, err, rng)
        h = r.elevation if r.elevation.size else np.full(r.speed.size, params.elevation_default)
        g.record_route(k, r.speed, r.sin_slope, h)
    return np.array(out)


@pytest.mark.parametrize("bias", [0.01, -0.02])
def test_a_grade_bias_is_measured(params, vail, bias):
    """A source whose grade is `bias` high: the energy balance of the mountain drive finds it to 2e-4."""
    b = _measure(params, vail.segment(0, 800), PredictionError(grade_bias=bias))
    measured = b[b != 0]
    assert measured.size > 40
    assert np.max(np.abs(measured + bias)) < 2e-4       # (grades of 1 and 2 %: sines within 1e-4 of them)


@pytest.mark.parametrize("err", [PredictionError(), PredictionError(noise_std=4.0),
                                 PredictionError(profile="segment_mean", segment_length=1000),
                                 PredictionError(speed_bias=-0.15)])
def test_the_right_road_measures_inside_the_deadband(params, vail, err):
    """Speed errors of every kind leave the road's climb as it is: well inside the deadband."""
    b = _measure(params, vail.segment(0, 800), err)
    assert np.max(np.abs(b)) < DEADBAND / 5


@pytest.mark.long      # two closed loops over the 30 min WLTC
def test_the_closed_loop_plans_the_bias_away(tables, params, solver_cfg):
    """WLTC under a grade 1 % high: the planner measures it, plans on the road as it is and ends at its
    target on the fuel of a perfect prediction (without the correction: +3 % fuel, SOC 0.615)."""
    lk = LookupDP.from_config(tables, params, solver_cfg)
    d = load_drive(ROOT / "data" / "cycles" / "wltc_class3b.csv")
    settings = PlannerSettings(soc_target=0.6)
    perfect = run_inprocess(lk, d, 0.9, settings)
    biased = run_inprocess(lk, d, 0.9, PlannerSettings(soc_target=0.6),
                           prediction=PredictionError(grade_bias=0.01, update_period=10))
    assert biased.soc_final == pytest.approx(0.6, abs=0.002)
    assert biased.fuel_g == pytest.approx(perfect.fuel_g, rel=0.005)
    assert biased.unmet_traction_steps == 0

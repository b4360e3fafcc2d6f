"""The route source's pace bias (speed_bias.py): measured from the distance its predictions promised,
0 for sources that predict the car's pace, and re-timing a paced prediction gives back the drive."""
import numpy as np
import pytest
from conftest import ROOT

from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.runtime.speed_bias import DEADBAND, SpeedBias, retime
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.prediction import PredictionError, predict_route
from ems_dp.vehicle.route import distance_profile, load_drive


def _measure(d, err, every=10, seed=0):
    """Feed a drive's speeds and the source's predictions as the planner gets them; the raw bias at each
    prediction (0 before MIN_DISTANCE)."""
    sb = SpeedBias(d.dt)
    mean = 0.5 * (d.speed[1:] + d.speed[:-1])
    rng = np.random.default_rng(seed)
    out = []
    for k in range(0, d.n_steps - 20, every):
        for j in range(max(k - every, 0), k):
            sb.record_speed(j, float(mean[j]))
        out.append(sb.bias(k, deadband=0.0))
        sb.record_route(k, predict_route(d, k, err, rng).speed)
    return np.array(out)


@pytest.mark.parametrize("bias", [0.15, -0.15])
def test_a_pace_bias_is_measured(vail, bias):
    """A source 15 % fast or slow on the mountain drive: measured to within 0.04 once 4 km are driven, to
    within 0.01 from 10 km on."""
    b = _measure(vail.segment(0, 1200), PredictionError(speed_bias=bias))
    measured = b[b != 0]
    assert measured.size > 50
    assert np.max(np.abs(measured - bias)) < 0.04 and np.max(np.abs(measured[-20:] - bias)) < 0.01


@pytest.mark.parametrize("err", [PredictionError(), PredictionError(noise_std=2.0),
                                 PredictionError(profile="segment_mean", segment_length=200),
                                 PredictionError(grade_bias=0.01)])
def test_sources_at_the_cars_pace_measure_inside_the_deadband(vail, err):
    """The trace itself (exactly 0), AR(1) noise, segment means and a wrong road keep the car's pace."""
    b = _measure(vail.segment(0, 1200), err)
    assert np.max(np.abs(b)) < DEADBAND
    if err == PredictionError():
        assert np.max(np.abs(b)) < 1e-12


def test_retiming_a_paced_prediction_gives_back_the_drive(vail):
    """The prediction of a source 15 % fast, re-timed by its bias: the drive's own speeds, on the same
    distance axis, with the slope and elevation of the same positions."""
    d = vail.segment(300, 900)
    k = 100
    fast = predict_route(d, k, PredictionError(speed_bias=0.15), np.random.default_rng(0))
    v, s, e = retime(fast.speed, fast.sin_slope, fast.elevation, 0.15, d.dt)
    true = d.speed[k:]
    n = min(v.size, true.size) - 2
    assert abs(v.size - true.size) <= 2
    assert np.max(np.abs(v[1:n] - true[1:n])) < 0.35           # m/s (the resampling of a 1 s trace twice)
    assert np.sqrt(np.mean((v[1:n] - true[1:n]) ** 2)) < 0.06
    dist = distance_profile(v, d.dt)
    assert dist[-1] == pytest.approx(distance_profile(fast.speed, d.dt)[-1], rel=2e-3)
    pos = distance_profile(d.speed, d.dt)
    assert np.max(np.abs(e[:n] - np.interp(dist[:n] + pos[k], pos, d.elevation))) < 0.5   # m
    assert v[0] == fast.speed[0]                                # the car's own speed, as measured
    # no bias, or slope and elevation not given: as they are
    same = retime(fast.speed, fast.sin_slope, fast.elevation, 0.0, d.dt)
    assert same[0] is fast.speed or np.array_equal(same[0], fast.speed)
    assert retime(fast.speed, np.empty(0), np.empty(0), 0.15, d.dt)[1].size == 0


@pytest.mark.long      # two closed loops over the 30 min WLTC
def test_the_closed_loop_retimes_a_fast_source(tables, params, solver_cfg):
    """WLTC under a prediction 15 % fast: the planner measures the pace and plans on the re-timed road
    (without: +1.9 % fuel over the optimum, with: +0.35 %)."""
    lk = LookupDP.from_config(tables, params, solver_cfg)
    d = load_drive(ROOT / "data" / "cycles" / "wltc_class3b.csv")
    perfect = run_inprocess(lk, d, 0.9, PlannerSettings(soc_target=0.6))
    fast = run_inprocess(lk, d, 0.9, PlannerSettings(soc_target=0.6),
                         prediction=PredictionError(speed_bias=0.15, update_period=10))
    assert fast.soc_final == pytest.approx(0.6, abs=0.003)
    assert fast.fuel_g == pytest.approx(perfect.fuel_g, rel=0.006)
    assert fast.unmet_traction_steps == 0

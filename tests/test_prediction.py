"""Route predictions with errors (prediction.py) and the closed loop that replans on them."""
import numpy as np
import pytest

from ems_dp.closed_loop import run_inprocess
from ems_dp.planner_core import PlannerSettings
from ems_dp.prediction import PredictionError, ar1_noise, predict_route
from ems_dp.route import distance_profile
from ems_dp.shortest_path import LookupDP


def test_ar1_noise_starts_known_and_grows_to_its_std():
    rng = np.random.default_rng(1)
    e = np.array([ar1_noise(200, 2.0, 0.95, rng) for _ in range(3000)])
    assert np.all(e[:, 0] == 0.0)
    sd = e.std(axis=0)
    assert sd[1] == pytest.approx(2.0 * np.sqrt(1 - 0.95 ** 2), rel=0.08)      # one step ahead
    assert sd[-1] == pytest.approx(2.0, rel=0.08) and np.all(np.diff(sd[1:60]) > -0.05)
    lag1 = np.corrcoef(e[:, 150], e[:, 151])[0, 1]
    assert lag1 == pytest.approx(0.95, abs=0.02)
    assert np.all(ar1_noise(50, 0.0, 0.95, rng) == 0.0)


def test_predicted_route_errors(vail):
    d = vail.segment(200, 600)
    rng = np.random.default_rng(0)
    r = predict_route(d, 100, PredictionError(noise_std=3.0, horizon=120.0), rng, max_speed=44.0)
    assert r.start_step == 100 and r.speed.size == 121 and not r.ends_trip
    assert np.all(r.speed[:2] == d.speed[100:102])           # the step driven now is known
    assert np.all((r.speed >= 0) & (r.speed <= 44.0)) and np.abs(r.speed - d.speed[100:221]).max() > 0.5
    dist = distance_profile(d.speed, d.dt)
    assert r.trip_distance == pytest.approx(dist[-1] - dist[100])
    b = predict_route(d, 0, PredictionError(grade_bias=0.02), rng)
    g_true = d.sin_slope / np.sqrt(1 - d.sin_slope ** 2)
    assert np.allclose(b.sin_slope / np.sqrt(1 - b.sin_slope ** 2), g_true + 0.02) and b.ends_trip
    exact = predict_route(d, 0, PredictionError(), rng)
    assert np.array_equal(exact.speed, d.speed) and np.array_equal(exact.sin_slope, d.sin_slope)


def test_loop_replans_on_predictions_and_lands_on_the_target(tables, params, solver_cfg, vail):
    """Exact predictions every 30 steps change nothing that matters; noisy ones cost fuel, but the
    replans from the measured SOC still land on the target."""
    lookup = LookupDP.from_config(tables, params, solver_cfg)
    d = vail.segment(200, 400)
    st = PlannerSettings(soc_target=0.8)
    once = run_inprocess(lookup, d, 0.9, st)
    exact = run_inprocess(lookup, d, 0.9, st, prediction=PredictionError(update_period=30))
    noisy = run_inprocess(lookup, d, 0.9, st, prediction=PredictionError(noise_std=2.0, update_period=30))
    assert exact["fuel_g"] == pytest.approx(once["fuel_g"], rel=1e-3)
    assert exact["triggers"].get("route", 0) >= 13 - 1
    for r in (once, exact, noisy):
        assert r["soc_final"] == pytest.approx(0.8, abs=0.01) and r["fallback_steps"] == 0
    assert noisy["fuel_g"] > exact["fuel_g"]

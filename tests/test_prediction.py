"""Route predictions with errors (prediction.py) and the closed loop that replans on them."""
import numpy as np
import pytest

from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.prediction import PredictionError, ar1_noise, predict_route
from ems_dp.vehicle.route import distance_profile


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
    """An exact prediction renewed every 30 steps (a custom predictor) changes nothing that matters;
    noisy ones cost fuel, but the replans from the measured SOC still land on the target."""
    lookup = LookupDP.from_config(tables, params, solver_cfg)
    d = vail.segment(200, 400)
    st = PlannerSettings(soc_target=0.8)
    once = run_inprocess(lookup, d, 0.9, st)
    calls = []

    def exact_every_30(k):
        calls.append(k)
        return predict_route(d, k, PredictionError(), None) if k % 30 == 0 else None
    exact = run_inprocess(lookup, d, 0.9, st, predictor=exact_every_30)
    noisy = run_inprocess(lookup, d, 0.9, st, prediction=PredictionError(noise_std=2.0, update_period=30))
    assert calls == list(range(d.n_steps))          # the hook is asked at every step from 0
    assert exact.fuel_g == pytest.approx(once.fuel_g, rel=1e-3)
    assert exact.triggers.get("route", 0) >= 13 - 1
    for r in (once, exact, noisy):
        assert r.soc_final == pytest.approx(0.8, abs=0.01) and r.fallback_steps == 0
        assert r.replans_failed == [] and r.unmet_traction_steps == 0 and r.speed_max_error_mps < 0.3
    assert noisy.fuel_g > exact.fuel_g


def test_navigation_grade_predictions(vail):
    """Segment profiles cover the true remaining distance at the road's slope, start at the car's speed,
    end at the trip's last speed and have no stops; a speed bias covers the same road faster."""
    d = vail.segment(300, 900)
    dist = distance_profile(d.speed, d.dt)
    k = 120
    for profile, length in (("segment_mean", 200.0), ("segment_mean", 1000.0), ("speed_limit", 500.0)):
        r = predict_route(d, k, PredictionError(profile=profile, segment_length=length), None, max_speed=44.4)
        v = r.speed
        covered = np.sum(0.5 * (v[1:] + v[:-1])) * d.dt
        assert covered == pytest.approx(dist[-1] - dist[k], rel=0.01), profile
        assert v[0] == d.speed[k] and v[-1] == pytest.approx(d.speed[-1], abs=1e-9)
        assert np.all(v[1:-1] > 0.5) and np.max(np.abs(np.diff(v[:-1]))) <= 1.0 + 1e-9     # the virtual driver
        pos = dist[k] + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * d.dt)])
        keep = np.concatenate([[True], np.diff(dist) > 1e-9])
        assert np.allclose(r.sin_slope, np.interp(np.minimum(pos, dist[-1]), dist[keep], d.sin_slope[keep]))
        assert r.trip_distance == pytest.approx(dist[-1] - dist[k]) and r.ends_trip
    mean = predict_route(d, 0, PredictionError(profile="segment_mean"), None)
    limit = predict_route(d, 0, PredictionError(profile="speed_limit"), None)
    assert limit.speed.size < mean.speed.size           # the limits are at least the means: there sooner
    fast = predict_route(d, 0, PredictionError(speed_bias=0.25), None)
    assert fast.speed.size - 1 == pytest.approx(d.n_steps / 1.25, abs=1)
    assert np.sum(0.5 * (fast.speed[1:] + fast.speed[:-1])) * d.dt == pytest.approx(dist[-1], rel=0.005)


@pytest.mark.parametrize("field, value", [("noise_std", -1.0), ("profile", "psychic"), ("segment_length", 0.0),
                                          ("speed_bias", -1.0), ("update_period", 0), ("noise_correlation", 1.0)])
def test_prediction_errors_are_checked_naming_the_field(field, value):
    from ems_dp.errors import EmsDpError
    with pytest.raises(EmsDpError, match=field):
        PredictionError(**{field: value})

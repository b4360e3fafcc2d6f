"""How far the planner trusts a prediction (prediction_trust.py): a perfect prediction is planned on
unchanged, a noisy one is shrunk, a smooth one gets the driven fast part back; blending predictions
removes noise that is new at every update and nothing else."""
import numpy as np
import pytest

from ems_dp.runtime.prediction_trust import PredictionTrust, TrustSettings, slow_part
from ems_dp.vehicle.prediction import PredictionError, predict_route


def _drive_through(trust, d, err, every=10, rng=None, until=None):
    """Feed a trip's predictions and driven speeds as the planner gets them; returns the last prediction
    conditioned, with its trust."""
    rng = rng or np.random.default_rng(0)
    until = until or d.n_steps - 200
    mean = 0.5 * (d.speed[1:] + d.speed[:-1])
    out = None
    for k in range(0, until, every):
        for j in range(max(k - every, 0), k):
            trust.record_speed(j, float(mean[j]))
        r = predict_route(d, k, err, rng)
        v = trust.blend(k, r.speed)
        out = (k, r.speed, v, *trust.condition(k, v))
    return out


def test_a_perfect_prediction_is_planned_on_unchanged(vail):
    d = vail.segment(0, 1500)
    t = PredictionTrust(d.dt)
    k, raw, blended, cond, tr = _drive_through(t, d, PredictionError())
    assert tr.alpha == pytest.approx(1.0) and tr.beta == pytest.approx(0.0, abs=1e-6) and tr.evidence > 500
    assert cond is blended and np.array_equal(blended, raw)


def test_noise_is_shrunk_and_a_smooth_profile_gets_the_road_back(vail):
    d = vail.segment(0, 1500)
    # noise whose fast part is large (a short correlation): shrunk, the rest made up from the road
    k, raw, blended, cond, noisy = _drive_through(PredictionTrust(d.dt), d,
                                                  PredictionError(noise_std=3.0, noise_correlation=0.7))
    assert 0.05 < noisy.alpha < 0.9 and noisy.beta > 0.3
    k, raw, blended, cond, nav = _drive_through(PredictionTrust(d.dt), d,
                                                PredictionError(profile="segment_mean", segment_length=500))
    assert nav.beta > 0.8          # (alpha hardly matters: the segment profile has almost no fast part)
    w = 40
    fast_cond = np.std((cond - slow_part(cond, w))[40:-40])
    driven = np.std((d.speed[:k] - slow_part(d.speed[:k], w))[40:-40])
    assert fast_cond == pytest.approx(driven, rel=0.5)           # about as lively as the road has been
    assert np.array_equal(cond[:6], blended[:6])                  # the near future as predicted


def test_blending_removes_fresh_noise_only():
    t = PredictionTrust(1.0, TrustSettings(ensemble_weight=0.15))
    base = 15 + 5 * np.sin(np.arange(800) / 30.0)
    for k in range(0, 300, 10):
        same = t.blend(k, base[k:])
        assert np.array_equal(same, base[k:])
    t = PredictionTrust(1.0, TrustSettings(ensemble_weight=0.15))
    rng = np.random.default_rng(1)
    for k in range(0, 600, 10):
        out = t.blend(k, base[k:] + rng.normal(0, 2.0, base.size - k))
    err = (out - base[590:])[40:150]
    assert np.std(err) < 2.0 * np.sqrt(0.15 / 1.85) * 1.5        # the EWMA's variance factor a / (2 - a)
    # the first predictions of a step are averaged evenly (an average from the first alone would keep
    # most of its noise): after three, each weighs a third beyond the near-future ramp
    t = PredictionTrust(1.0, TrustSettings(ensemble_weight=0.15))
    preds = [base[k:] + rng.normal(0, 2.0, base.size - k) for k in (0, 10, 20)]
    for k, p in zip((0, 10, 20), preds):
        out = t.blend(k, p)
    far = slice(100, 400)      # steps 120.. of the trip, well past every ramp
    mean = (preds[0][20:][far] + preds[1][10:][far] + preds[2][far]) / 3
    assert np.allclose(out[far], mean, atol=1e-12)
    # a new trip starts from nothing
    t.reset()
    assert np.array_equal(t.blend(0, base), base)


def test_the_trip_end_is_kept_as_predicted():
    """A navigation profile conditioned near the trip's end: the replayed fast part fades out before the
    destination, whose stop stays as predicted (planned on, a moving end loses the final braking energy)."""
    from conftest import ROOT

    from ems_dp.vehicle.route import load_drive
    d = load_drive(ROOT / "data" / "cycles" / "udds.csv")
    err = PredictionError(profile="segment_mean", segment_length=1000, update_period=10)
    for ends_trip, keeps in ((True, True), (False, False)):
        trust, rng = PredictionTrust(d.dt), np.random.default_rng(0)
        mean = 0.5 * (d.speed[1:] + d.speed[:-1])
        for k in range(0, d.n_steps - 120, 10):
            for j in range(max(k - 10, 0), k):
                trust.record_speed(j, float(mean[j]))
            r = predict_route(d, k, err, rng)
            cond, tr = trust.condition(k, trust.blend(k, r.speed, ends_trip=ends_trip), ends_trip=ends_trip)
        assert tr.beta > 0.5 and r.speed[-1] == 0.0
        assert np.array_equal(cond[-6:], r.speed[-6:]) == keeps and (cond[-1] == 0.0) == keeps


def test_a_smoothed_prediction_is_recognised_before_the_fast_parts_can_be_compared():
    """In the first ~140 s no prediction's fast part has been compared with what was driven yet: a
    segment-mean prediction, whose fast part is far weaker than the one driven so far, gets the missing
    variance replayed already; the trace itself and a noisy prediction are left as they are."""
    from conftest import ROOT

    from ems_dp.vehicle.route import load_drive
    d = load_drive(ROOT / "data" / "cycles" / "udds.csv")
    for err, smoothed in ((PredictionError(profile="segment_mean", segment_length=1000), True),
                          (PredictionError(), False), (PredictionError(noise_std=2.0), False)):
        k, raw, blended, cond, tr = _drive_through(PredictionTrust(d.dt), d, err, until=101)
        assert tr.evidence < 60                               # before the regression's judgement
        assert (tr.beta > 0.5) == smoothed, err
        assert np.array_equal(cond, blended) != smoothed
    # before slow_window / 2 s of the driven fast part are settled there is nothing to compare with: as
    # predicted
    err = PredictionError(profile="segment_mean", segment_length=1000)
    k, raw, blended, cond, tr = _drive_through(PredictionTrust(d.dt), d, err, until=41)
    assert tr.exact and cond is blended

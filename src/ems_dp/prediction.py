"""Route predictions with errors: what a navigation system would tell the planner about the road ahead.

`predict_route` cuts the rest of a drive from a step on (the whole rest, or a horizon) and adds the
errors of `PredictionError`: AR(1) speed noise (zero over the first step, the one being driven now: the
car knows its speed and the driver's demand; clipped to [0, max_speed]) and a constant grade bias. The
prediction-error study (benchmarks/prediction_error.py, closed_loop.run_inprocess) uses it; the route
provider node uses its `ar1_noise`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .route import MAX_SIN_SLOPE, Drive, distance_profile, sin_from_grade


@dataclass(frozen=True)
class PredictionError:
    """How a prediction is wrong, and how often it is renewed."""

    noise_std: float = 0.0          # m/s, stationary standard deviation of the speed error
    noise_correlation: float = 0.95  # -, AR(1) coefficient per step
    grade_bias: float = 0.0         # -, added to the true grade (rise / run)
    horizon: float = 0.0            # s predicted ahead (0 = to the trip end)
    update_period: int = 60         # steps between predictions
    seed: int = 0


def ar1_noise(n: int, std: float, rho: float, rng: np.random.Generator) -> np.ndarray:
    """n samples of an AR(1) error starting at 0 (now is known): e[i] = rho e[i-1] + w, w ~ N(0,
    std^2 (1 - rho^2)), so its standard deviation grows with the lead time i towards std (m/s)."""
    e = np.zeros(n)
    if std <= 0 or n == 0:
        return e
    s = std * np.sqrt(1.0 - rho ** 2)
    w = rng.normal(0.0, s, n)
    x = 0.0
    for i in range(1, n):
        x = rho * x + w[i]
        e[i] = x
    return e


@dataclass(frozen=True)
class PredictedRoute:
    """A route prediction from `start_step` on (samples; SI)."""

    start_step: int
    speed: np.ndarray        # m/s
    sin_slope: np.ndarray    # -
    elevation: np.ndarray    # m (the true profile, for the air density; empty if the drive has none)
    ends_trip: bool
    trip_distance: float     # m, true distance from the first sample to the trip end


def predict_route(drive: Drive, step: int, err: PredictionError, rng: np.random.Generator,
                  max_speed: float = np.inf) -> PredictedRoute:
    """The prediction made at `step` of `drive` with errors `err` (rng: the noise's state)."""
    n = drive.n_steps + 1
    end = n if err.horizon <= 0 else min(n, step + int(round(err.horizon / drive.dt)) + 1)
    noise = ar1_noise(end - step, err.noise_std, err.noise_correlation, rng)
    v = drive.speed[step:end] + np.concatenate([[0.0], noise[:-1]])
    v = np.clip(v, 0.0, max_speed)
    s = drive.sin_slope[step:end]
    if err.grade_bias:
        g = s / np.sqrt(1.0 - s * s) + err.grade_bias
        s = np.clip(sin_from_grade(g), -MAX_SIN_SLOPE, MAX_SIN_SLOPE)
    dist = distance_profile(drive.speed, drive.dt)
    return PredictedRoute(start_step=step, speed=v, sin_slope=s,
                          elevation=drive.elevation[step:end] if drive.absolute_elevation else np.empty(0),
                          ends_trip=end == n, trip_distance=float(dist[-1] - dist[step]))

"""Route predictions with errors: what a navigation system would tell the planner about the road ahead.

`predict_route` cuts the rest of a drive from a step on (the whole rest, or a horizon) and makes it as
wrong as `PredictionError` says:
- the speed profile (`profile`): the recorded trace itself (`trace`), or what a navigation system
  knows, the road cut into segments of `segment_length` metres (fixed to the road, from the trip's
  start) driven at each segment's mean speed (`segment_mean`: its length over the time the drive spends
  in it, stops included) or at a speed-limit-like speed (`speed_limit`: the segment's top speed rounded
  up to 10 km/h); a virtual driver joins the segments with `accel_limit` and stops at the trip's end.
  No individual stops, no accelerations;
- a relative speed bias (`speed_bias`, +0.15 = 15 % too fast): the same road covered in 1 / (1 + bias)
  of the time;
- AR(1) speed noise (zero over the first step, the one being driven now: the car knows its speed and
  the driver's demand; clipped to [0, max_speed]);
- a constant grade bias.
Slope and elevation are the road's at the predicted position (exact for the trace profile without a
bias), so a navigation-grade prediction knows the road and misses the traffic. The route provider node,
`closed_loop.run_inprocess` and the prediction-error study use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ems_dp.errors import EmsDpError
from ems_dp.vehicle.route import MAX_SIN_SLOPE, Drive, distance_profile, sin_from_grade

PROFILES = ("trace", "segment_mean", "speed_limit")
SPEED_LIMIT_STEP = 10.0 / 3.6     # m/s, speed limits come in steps of 10 km/h


@dataclass(frozen=True)
class PredictionError:
    """How a prediction is wrong, and how often it is renewed."""

    noise_std: float = 0.0          # m/s, stationary standard deviation of the speed error
    noise_correlation: float = 0.95  # -, AR(1) coefficient per step
    grade_bias: float = 0.0         # -, added to the true grade (rise / run)
    horizon: float = 0.0            # s predicted ahead (0 = to the trip end)
    update_period: int = 60         # steps between predictions
    seed: int = 0
    profile: str = "trace"          # trace, segment_mean or speed_limit (see the module doc)
    segment_length: float = 500.0   # m, road segment of the navigation-grade profiles
    speed_bias: float = 0.0         # -, relative: +0.15 predicts 15 % faster than driven
    accel_limit: float = 1.0        # m/s^2, the navigation profiles' virtual driver

    @property
    def renews(self) -> bool:
        """Whether the source sends a new prediction every update_period steps (anything but the whole
        trip without errors, which is sent once)."""
        return bool(self.horizon or self.noise_std or self.grade_bias or self.speed_bias or self.profile != "trace")

    def __post_init__(self):
        checks = (("noise_std", self.noise_std >= 0), ("noise_correlation", 0 <= self.noise_correlation < 1),
                  ("grade_bias", abs(self.grade_bias) < 0.5), ("horizon", self.horizon >= 0),
                  ("update_period", self.update_period >= 1), ("profile", self.profile in PROFILES),
                  ("segment_length", self.segment_length > 0), ("speed_bias", -0.9 < self.speed_bias < 10),
                  ("accel_limit", self.accel_limit > 0))
        for name, ok in checks:
            if not (ok and (not isinstance(getattr(self, name), float) or math.isfinite(getattr(self, name)))):
                raise EmsDpError(f"prediction {name} = {getattr(self, name)!r} is out of range"
                                 + (f" (profiles: {', '.join(PROFILES)})" if name == "profile" else ""))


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


def segment_speeds(drive: Drive, length: float, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The road in segments of `length` m from the drive's start: (segment start distances m, speeds m/s),
    each segment's mean speed (length over the time the drive spends in it) or its speed-limit-like
    speed (top speed rounded up to 10 km/h; at least the mean)."""
    dist = distance_profile(drive.speed, drive.dt)
    total = float(dist[-1])
    edges = np.append(np.arange(0.0, total, length), total)
    keep = np.concatenate([[True], np.diff(dist) > 1e-9])
    # time at each segment boundary: the first time the drive gets there (stops count in the segment)
    t_at = np.interp(edges, dist[keep], drive.time[keep] - drive.time[0])
    seg_len = np.diff(edges)
    mean = seg_len / np.maximum(np.diff(t_at), 1e-9)
    if kind == "segment_mean":
        return edges[:-1], mean
    idx = np.clip(np.searchsorted(dist, edges, side="left"), 0, len(dist) - 1)
    top = np.array([drive.speed[a:max(b, a + 1) + 1].max() for a, b in zip(idx[:-1], idx[1:])])
    limit = np.ceil(top / SPEED_LIMIT_STEP - 1e-9) * SPEED_LIMIT_STEP
    return edges[:-1], np.maximum(limit, mean)


@njit(cache=True, nogil=True)
def virtual_drive(v0, s0, total, v_end, seg_start, seg_speed, accel, dt, max_steps):
    """Speed samples (m/s, every dt s) of a driver that starts at speed v0 at distance s0 (m), holds each
    segment's speed (segments from seg_start on), changes speed at most `accel` m/s^2 (slowing down
    before a slower segment and to v_end at `total` m) and reaches `total` at v_end (0: a stop)."""
    out = np.empty(max_steps + 1)
    out[0] = v0
    v = v0
    s = s0
    n = seg_start.shape[0]
    for k in range(max_steps):
        if s >= total - 1e-6:
            return out[:k + 1]
        j = max(np.searchsorted(seg_start, s, side="right") - 1, 0)
        target = seg_speed[j]
        # the slowest approach any later segment or the stop asks for
        for m in range(j + 1, n):
            gap = seg_start[m] - s
            if gap > target * target / (2.0 * accel) + 1.0:
                break
            target = min(target, math.sqrt(seg_speed[m] ** 2 + 2.0 * accel * gap))
        target = min(target, math.sqrt(v_end * v_end + 2.0 * accel * max(total - s, 0.0)))
        v1 = min(max(target, v - accel * dt), v + accel * dt)
        ds = 0.5 * (v + v1) * dt
        if s + ds >= total or (v1 <= 1e-3 and total - s < 1.0):
            out[k + 1] = v_end
            return out[:k + 2]
        s += ds
        v = v1
        out[k + 1] = v
    return out


def _road_at(drive: Drive, dist_pred: np.ndarray):
    """sin(slope) and elevation of the drive's road at distances dist_pred (m from the drive's start)."""
    dist = distance_profile(drive.speed, drive.dt)
    keep = np.concatenate([[True], np.diff(dist) > 1e-9])
    d = dist[keep]
    return np.interp(dist_pred, d, drive.sin_slope[keep]), np.interp(dist_pred, d, drive.elevation[keep])


def predict_route(drive: Drive, step: int, err: PredictionError, rng: np.random.Generator,
                  max_speed: float = np.inf) -> PredictedRoute:
    """The prediction made at `step` of `drive` with errors `err` (rng: the noise's state)."""
    n = drive.n_steps + 1
    dt = drive.dt
    dist = distance_profile(drive.speed, dt)
    exact_road = err.profile == "trace" and err.speed_bias == 0.0
    if exact_road:
        v = drive.speed[step:].copy()
    elif err.profile == "trace":          # the same road in 1 / (1 + bias) of the time
        t = np.arange(0.0, (n - 1 - step) / (1.0 + err.speed_bias) + 1e-9, dt) * (1.0 + err.speed_bias)
        v = np.interp(t, np.arange(n - step) * dt, drive.speed[step:]) * (1.0 + err.speed_bias)
        v[0] = drive.speed[step]
        if v.size > 1:
            v[-1] = drive.speed[-1]
    else:
        s0, v_seg = segment_speeds(drive, err.segment_length, err.profile)
        v_seg = v_seg * (1.0 + err.speed_bias)
        max_steps = int(4 * (n - step)) + int(dist[-1] / max(err.accel_limit * dt, 1e-3)) + 10
        v = virtual_drive(float(drive.speed[step]), float(dist[step]), float(dist[-1]),
                          float(drive.speed[-1]) * (1.0 + err.speed_bias), s0, v_seg, err.accel_limit, dt, max_steps)
        if v.size < 2:
            v = np.array([drive.speed[step], 0.0])
    m = v.size
    end = m if err.horizon <= 0 else min(m, int(round(err.horizon / dt)) + 1)
    noise = ar1_noise(end, err.noise_std, err.noise_correlation, rng)
    v = np.clip(v[:end] + np.concatenate([[0.0], noise[:-1]]), 0.0, max_speed)
    if exact_road:
        s = drive.sin_slope[step:step + end]
        elev = drive.elevation[step:step + end]
    else:           # the road at the predicted position (the noise-free profile's distance)
        base = v if err.noise_std <= 0 else np.clip(v - np.concatenate([[0.0], noise[:-1]]), 0.0, None)
        pos = dist[step] + np.concatenate([[0.0], np.cumsum(0.5 * (base[1:] + base[:-1]) * dt)])
        s, elev = _road_at(drive, np.minimum(pos, dist[-1]))
    if err.grade_bias:
        g = s / np.sqrt(1.0 - s * s) + err.grade_bias
        s = np.clip(sin_from_grade(g), -MAX_SIN_SLOPE, MAX_SIN_SLOPE)
    return PredictedRoute(start_step=step, speed=v, sin_slope=np.asarray(s, float),
                          elevation=np.asarray(elev, float) if drive.absolute_elevation else np.empty(0),
                          ends_trip=end == m, trip_distance=float(dist[-1] - dist[step]))

"""How far a route source's pace is off: the distance its predictions promised against the distance the
car then drove, and the same road re-timed at the car's pace.

Each prediction promises a distance LEAD s after its first sample (its speeds integrated); the car's
demands give the distance it drove over the same steps. Over the trip so far, the ratio of the two sums
less 1 is the source's pace bias (a source 15 % fast: +0.15). Where it exceeds DEADBAND, after at least
MIN_DISTANCE driven, the planner plans on the same road, the same distance axis, in (1 + bias) times the
time (`retime`): a plan made for a faster pace than the car's expects more air drag, less time at
standstill and less braking energy than the trip holds, and mis-prices the battery for all of it (the
prediction-error study's +-15 % rows: up to +1.9 % fuel, the battery 0.012 above its target on the 2 h
drive). A perfect prediction measures 0; AR(1) noise (its speeds clipped at 0) up to +0.13 and
navigation-grade segment means -0.1 .. +0.07 on the shipped drives, inside the deadband, so those are
planned on unchanged; a speed-limit profile measures +0.1 .. +0.9 (the car drives below its limits and
stops) and is re-timed. Everything is a function of steps before a prediction's first one, so a replay
or the DDS loop measures exactly as in process.
"""
from __future__ import annotations

import numpy as np

LEAD = 120.0            # s after a prediction's first sample at which its promised distance is compared
MIN_DISTANCE = 4000.0   # m driven before the bias is believed (the first few minutes are all transient)
DEADBAND = 0.1          # -, a smaller bias is left alone (noise clipped at standstill, segment-mean starts)
LARGEST = 0.5           # -, a larger one is no pace error: the source does not predict the car's speed at
                        # all (a speed-limit profile in town, +0.6 .. +0.9), and re-timing it by a bias
                        # that drifts as the trip goes on cost fuel (WLTC +0.82 -> +1.12 %)
RESTART = 0.02          # -, a change of the bias applied by more than this makes the earlier predictions
                        # useless to blend with or to judge the new ones by (prediction_trust)
SETTLE = 2              # steps before a prediction's first that are not yet measured (their demand may
                        # arrive after the prediction)


class SpeedBias:
    """Records the speeds driven and the predictions made; measures the source's pace bias."""

    def __init__(self, dt: float):
        self.dt = float(dt)
        self.lead = max(int(round(LEAD / self.dt)), 1)
        self.reset()

    def reset(self) -> None:
        """A new trip."""
        n = 1024
        self.speed = np.full(n, np.nan)       # m/s, mean speed of each step driven
        self.dist = np.zeros(n + 1)           # m, driven before each step (valid up to _done)
        self._done = 0                        # steps whose distance is in `dist`
        self.pending: list[tuple[int, float]] = []   # (first step, distance promised LEAD s on, m)
        self.promised = 0.0                   # m, summed over the predictions compared
        self.driven = 0.0                     # m, what the car drove over the same spans

    def _grow(self, n: int) -> None:
        if n > self.speed.size:
            m = max(n, 2 * self.speed.size)
            s = np.full(m, np.nan)
            s[:self.speed.size] = self.speed
            d = np.zeros(m + 1)
            d[:self.dist.size] = self.dist
            self.speed, self.dist = s, d

    def record_speed(self, step: int, speed: float) -> None:
        """The mean speed (m/s) of drive step `step`, as driven (the driver's demand)."""
        if step < 0:
            return
        self._grow(step + 1)
        self.speed[step] = float(speed)

    def record_route(self, start_step: int, speed: np.ndarray) -> None:
        """A prediction as the source gave it (sample speeds m/s from start_step)."""
        v = np.asarray(speed, float)
        if v.size <= self.lead or start_step < 0:
            return
        self.pending.append((int(start_step), float(np.sum(0.5 * (v[1:self.lead + 1] + v[:self.lead])) * self.dt)))

    def bias(self, before: int, deadband: float = DEADBAND) -> float:
        """The source's pace bias (-, promised over driven distance less 1) from the predictions whose
        LEAD s were driven before step `before` - SETTLE; 0 inside `deadband`, beyond LARGEST or on less
        than MIN_DISTANCE driven."""
        hi = min(before - SETTLE, self.speed.size)
        if hi > self._done:
            v = self.speed[self._done:hi]
            ok = np.isfinite(v)
            n = int(np.argmin(ok)) if not ok.all() else v.size     # up to the first step not recorded
            self.dist[self._done + 1:self._done + n + 1] = self.dist[self._done] + np.cumsum(v[:n]) * self.dt
            self._done += n
        keep = []
        for k0, promised in self.pending:
            if k0 + self.lead <= self._done:
                self.promised += promised
                self.driven += float(self.dist[k0 + self.lead] - self.dist[k0])
            else:
                keep.append((k0, promised))
        self.pending = keep
        if self.dist[self._done] < MIN_DISTANCE or self.driven <= 0.0:
            return 0.0
        b = self.promised / self.driven - 1.0
        return b if deadband < abs(b) <= LARGEST else 0.0


def retime(speed: np.ndarray, sin_slope: np.ndarray, elevation: np.ndarray, bias: float, dt: float,
           max_speed: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A prediction (samples every dt s: speed m/s, sin of the slope, elevation m or empty) of a source
    whose pace is (1 + bias) times the car's, re-timed to the car's: the same road along the same
    distance axis in (1 + bias) times the time, v'(t) = v(t / (1 + bias)) / (1 + bias), with the slope and
    elevation of the same positions. The first sample (the car's own speed) and the last (a stop at the
    destination) stay as given; speeds above max_speed are held there."""
    v = np.asarray(speed, float)
    f = 1.0 + float(bias)
    if v.size < 2 or f <= 0.0 or f == 1.0:
        return v, np.asarray(sin_slope, float), np.asarray(elevation, float)
    # (a slope or elevation array that is empty is not given, and stays so)
    m = max(int(round((v.size - 1) * f)) + 1, 2)
    t_old = np.arange(v.size) * dt
    t_new = np.minimum(np.arange(m) * dt / f, t_old[-1])
    out = np.interp(t_new, t_old, v) / f
    out[0], out[-1] = v[0], v[-1]
    road = [np.asarray(x, float) for x in (sin_slope, elevation)]
    s, e = (np.interp(t_new, t_old, x) if x.size == v.size else x for x in road)   # (empty: not given)
    return np.minimum(out, max_speed), s, e

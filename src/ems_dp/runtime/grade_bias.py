"""How far a route source's road grade is off, measured by energy: the climb the car actually made
against the climb its predictions promised over the same road.

The driver's demand of each step is the wheel power P = F(v, a, slope) v of the road actually driven.
Over a window of steps, what is left of the work done after the inertia and the level-road losses

    m g dh = sum (P - F(v, 0, 0, rho) v) dt - 1/2 m_eff (v_end^2 - v_start^2)

is the elevation the car gained (dh, m); each prediction's slope, integrated along its own distance
axis from its first sample (the car's position when it was made) to where the car got before the next
prediction, gives the gain it promised. Their difference over the distance driven is the source's grade
bias (as a sine). Where it exceeds DEADBAND over at least MIN_DISTANCE of the last WINDOW s, the planner
adds it to the slopes of the predictions it plans on: a plan made for climbs that do not come buys
energy with fuel that the trip never needs (the prediction-error study's grade 1 % high: +2.4 .. +5.2 %,
the battery left 0.08 above its target on the 2 h drive). A source with the right road (a perfect or
a navigation-grade prediction, speed errors of any kind) measures within the deadband and is planned on
unchanged. Everything is a function of steps before a prediction's first one, so a replay or the DDS
loop measures exactly as in process.
"""
from __future__ import annotations

import numpy as np

from ems_dp.vehicle.model import air_density, road_force
from ems_dp.vehicle.params import Params

WINDOW = 600.0          # s of driving measured
MIN_DISTANCE = 2000.0   # m driven in the window before the bias is believed
DEADBAND = 0.003        # -, sin: a smaller bias is measurement error (the window's ends, the road's
                        # sampling), not the source's
SETTLE = 2              # steps before a prediction's first that are not yet measured (their demand may
                        # arrive after the prediction)


class GradeBias:
    """Records the demands driven and the predictions in effect; measures the source's grade bias."""

    def __init__(self, params: Params, dt: float):
        self.params = params
        self.dt = float(dt)
        self.window = max(int(round(WINDOW / self.dt)), 2)
        self.reset()

    def reset(self) -> None:
        """A new trip."""
        n = 1024
        self.power = np.full(n, np.nan)       # W, driver's demand per step
        self.speed = np.full(n, np.nan)       # m/s, its mean speed
        self.routes = []                      # (first step, distance axis m, promised climb m, elevation m)

    def _grow(self, n: int) -> None:
        if n > self.power.size:
            m = max(n, 2 * self.power.size)
            for name in ("power", "speed"):
                a = getattr(self, name)
                b = np.full(m, np.nan)
                b[:a.size] = a
                setattr(self, name, b)

    def record_demand(self, step: int, power: float, speed: float) -> None:
        """The driver's demand of drive step `step` (W at the wheels, mean speed m/s)."""
        if step < 0:
            return
        self._grow(step + 1)
        self.power[step] = float(power)
        self.speed[step] = float(speed)

    def record_route(self, start_step: int, speed: np.ndarray, sin_slope: np.ndarray, elevation: np.ndarray) -> None:
        """A prediction as the source gave it (sample speeds m/s, sin of the slope and elevation above sea
        level, m, from start_step): the climb it promises along its own distance axis."""
        v = np.asarray(speed, float)
        s = np.asarray(sin_slope, float)
        if v.size < 2:
            return
        ds = 0.5 * (v[1:] + v[:-1]) * self.dt
        dist = np.concatenate([[0.0], np.cumsum(ds)])
        h = np.concatenate([[0.0], np.cumsum(0.5 * (s[1:] + s[:-1]) * ds)])
        # earlier predictions of steps from here on are no longer in effect, and one whose successor
        # started before the longest window a later measurement reads is of no more use
        routes = [r for r in self.routes if r[0] < start_step] + [(int(start_step), dist, h,
                                                                    np.asarray(elevation, float))]
        cut = start_step - SETTLE - self.window - 1
        self.routes = [r for i, r in enumerate(routes) if i + 1 == len(routes) or routes[i + 1][0] > cut]

    def bias(self, before: int, deadband: float = DEADBAND) -> float:
        """The source's grade bias (sin, true minus predicted) measured over the steps of the last WINDOW s
        before step `before` - SETTLE; 0 inside `deadband` or on less than MIN_DISTANCE driven."""
        hi = min(before - SETTLE, self.power.size - 1)     # steps lo..hi-1 measured, hi's speed for the end
        lo = max(hi - self.window, 1)
        if hi - lo < 2 or not self.routes:
            return 0.0
        v = self.speed[lo - 1:hi + 1]
        pw = self.power[lo:hi]
        if not (np.isfinite(v).all() and np.isfinite(pw).all()):
            return 0.0
        vk = v[1:-1]
        driven = float(np.sum(vk)) * self.dt
        if driven < MIN_DISTANCE or self.routes[0][0] > lo:     # (steps no recorded prediction covers)
            return 0.0
        p = self.params
        promised = 0.0
        rho = np.empty(vk.size)
        starts = [r[0] for r in self.routes]
        for j, (k0, dist, h, elev) in enumerate(self.routes):
            k1 = starts[j + 1] if j + 1 < len(starts) else hi
            a, b = max(k0, lo), min(k1, hi)
            if b <= a:
                continue
            # the car's distance from the prediction's first sample at each step's middle, a's start, b's end
            s_a = float(np.sum(self.speed[k0:a])) * self.dt
            mid = s_a + (np.cumsum(self.speed[a:b]) - 0.5 * self.speed[a:b]) * self.dt
            s_b = s_a + float(np.sum(self.speed[a:b])) * self.dt
            promised += float(np.interp(s_b, dist, h) - np.interp(s_a, dist, h))
            rho[a - lo:b - lo] = _air_density(np.interp(mid, dist, elev), p)
        v0, v1 = 0.5 * (v[0] + v[1]), 0.5 * (v[-2] + v[-1])
        work = float(np.sum((pw - _level_force(vk, rho, p) * vk) * self.dt)) - 0.5 * p.mass_eff * (v1 * v1 - v0 * v0)
        b = (work / (p.mass * p.gravity) - promised) / driven
        return b if abs(b) > deadband else 0.0


def _air_density(elevation: np.ndarray, p: Params) -> np.ndarray:
    return np.array([air_density(float(h), p) for h in elevation])


def _level_force(v: np.ndarray, rho: np.ndarray, p: Params) -> np.ndarray:
    """N, the road force at speeds v (m/s) and air densities rho on a level road without acceleration
    (rolling and air)."""
    return np.array([road_force(float(x), 0.0, 0.0, float(r), p) for x, r in zip(v, rho)])

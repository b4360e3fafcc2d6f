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
from numba import njit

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
        # cumulative over the measured steps 0..k-1: work beyond the level-road losses (J), distance (m),
        # the climb the predictions in effect promised (m)
        self.work = np.zeros(n + 1)
        self.dist = np.zeros(n + 1)
        self.promised = np.zeros(n + 1)
        self.routes = []                      # (first step, distance axis m, promised climb m, elevation m)
        self._done = 0                        # steps measured
        self._s = 0.0                         # m from the first sample of the prediction in effect at _done

    def _grow(self, n: int) -> None:
        if n > self.power.size:
            m = max(n, 2 * self.power.size)
            for name, fill in (("power", np.nan), ("speed", np.nan), ("work", 0.0), ("dist", 0.0),
                               ("promised", 0.0)):
                a = getattr(self, name)
                b = np.full(m + (name not in ("power", "speed")), fill)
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
        # earlier predictions of steps from here on are no longer in effect
        self.routes = [r for r in self.routes if r[0] < start_step]
        self.routes.append((int(start_step), dist, h, np.asarray(elevation, float)))

    def _measure(self, hi: int) -> None:
        """Measure the steps _done..hi-1 against the predictions in effect at each."""
        rs = self.routes
        while self._done < hi:
            k = self._done
            i = max((j for j, r in enumerate(rs) if r[0] <= k), default=-1)
            if i < 0:
                return                                   # no prediction of this step
            k0, dist, h, h_abs = rs[i]
            if k == k0:
                self._s = 0.0
            k1 = min(rs[i + 1][0] if i + 1 < len(rs) else hi, hi)
            v = self.speed[k:k1]
            if not (np.isfinite(v).all() and np.isfinite(self.power[k:k1]).all()):
                return
            s_end = self._s + np.cumsum(v) * self.dt       # after each step
            mid = s_end - 0.5 * v * self.dt
            work = np.empty(v.size)
            _level_work(v, self.power[k:k1], np.interp(mid, dist, h_abs), self.dt, self.params, work)
            climb = np.diff(np.interp(np.concatenate([[self._s], s_end]), dist, h))
            self.work[k + 1:k1 + 1] = self.work[k] + np.cumsum(work)
            self.dist[k + 1:k1 + 1] = self.dist[k] + np.cumsum(v) * self.dt
            self.promised[k + 1:k1 + 1] = self.promised[k] + np.cumsum(climb)
            self._s = float(s_end[-1])
            self._done = k1
            del rs[:i]                                   # predictions before the one in effect: done

    def bias(self, before: int, deadband: float = DEADBAND) -> float:
        """The source's grade bias (sin, true minus predicted) measured over the steps of the last WINDOW s
        before step `before` - SETTLE; 0 inside `deadband` or on less than MIN_DISTANCE driven."""
        hi = min(before - SETTLE, self.power.size - 1)     # steps lo..hi-1 measured, hi's speed for the end
        self._grow(hi + 2)
        self._measure(hi)
        hi = min(hi, self._done)
        lo = max(hi - self.window, 1)
        if hi - lo < 2 or not np.isfinite(self.speed[hi]):
            return 0.0
        driven = float(self.dist[hi] - self.dist[lo])
        if driven < MIN_DISTANCE:
            return 0.0
        p = self.params
        v0 = 0.5 * (self.speed[lo - 1] + self.speed[lo])
        v1 = 0.5 * (self.speed[hi - 1] + self.speed[hi])
        work = float(self.work[hi] - self.work[lo]) - 0.5 * p.mass_eff * (v1 * v1 - v0 * v0)
        b = (work / (p.mass * p.gravity) - float(self.promised[hi] - self.promised[lo])) / driven
        return b if abs(b) > deadband else 0.0


@njit(cache=True, nogil=True)
def _level_work(v, power, elevation, dt, p, out):
    """out[k], J: step k's demand (power W over dt s) beyond the rolling and air losses of a level road at
    its speed v (m/s) and the air density of its elevation (m)."""
    for k in range(v.shape[0]):
        f0 = road_force(v[k], 0.0, 0.0, air_density(elevation[k], p), p)
        out[k] = (power[k] - f0 * v[k]) * dt

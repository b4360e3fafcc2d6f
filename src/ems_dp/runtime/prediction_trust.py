"""How far the planner trusts a route prediction: the speed's fast part, checked against what was driven.

A plan prices battery energy from the predicted demand, and that price depends on the demand's fast
part (accelerations, stops: where the engine runs efficiently, how much braking energy comes back) as
much as on its slow part (the speed level, the road). Navigation-grade predictions have no fast part
(segment averages), noisy ones have a false one; either way the plan's price is biased and the car pays
for it (a price too high early charges the battery with fuel that a later price of zero wastes).

Two things are done to each prediction before it is planned on. First it is blended with the earlier
predictions of the same steps (aligned by drive step, after the first RAMP[0] s: the n-th prediction of
a step weighs 1/n until that falls to `ensemble_weight`, an exponential average from then on): a source
whose errors are independent from one update to the next (noise) loses most of its noise, one that
agrees with itself (a perfect or a navigation-grade prediction, renewed from the same map) is
unchanged; real news in a prediction takes a few updates to weigh fully.

Then its speed is split into a slow part (a centred moving average over `slow_window` s) and a
fast part, and the planner plans on

    slow + alpha * fast + beta * (the fast part of the speed driven, replayed)

alpha is the regression of the fast part actually driven on the fast part predicted for the same
steps (`lead` s ahead), over the trip so far: 1 for a perfect prediction, var_a / (var_a + var_noise) for
noise (Wiener shrinkage), ~0 where the prediction has no fast part. beta makes up the variance the
prediction leaves unexplained with the fast part of the last `replay` s driven, so that the planned
future is as lively as the road has been. A perfect prediction is planned on unchanged (alpha 1,
beta 0). Until `min_evidence` s of steps have been compared the prediction is trusted as it is, unless
its fast part is far weaker than the one driven so far (SMOOTH_SHARE of its variance): a smoothed
prediction then gets the missing variance replayed from the first slow_window s driven on. The first
RAMP[0] s of a prediction (the car's own state, the near future) are always kept, blending to the
conditioned profile by RAMP[1] s, and so are the last ones of a prediction that ends the trip (the
destination's stop: replaced by a replay or by earlier predictions that reached it at other steps, the
plan would expect to arrive moving and miss the last braking energy; +3 % on HWFET under 1 km segment
means). Everything is a function of the predictions and the speeds driven
before each prediction's first step, so a replay or the DDS loop conditions exactly as in process.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RAMP = (5.0, 30.0)   # s of lead: the prediction as it is before the first, conditioned after the second
TRUSTED = 0.999      # alpha above this and beta below 1 - this: the prediction is used unchanged
# before min_evidence, a prediction whose fast part has less than this share of the variance of the fast
# part driven so far is taken for a smoothed one (segment means, speed limits), and the replay makes up the
# rest: the first ~140 s of a trip are otherwise planned on a profile without stops, whose energy price is
# too high (UDDS under 1 km segment means: 2.79 against 2.38 once judged; +0.75 -> +0.48 % fuel). 0.25
# keeps every perfect and noisy prediction of the study as it is; 0.5 gave the same on UDDS and was worse
# on HWFET (speed limits +0.73 -> +1.12 %)
SMOOTH_SHARE = 0.25


@dataclass(frozen=True)
class TrustSettings:
    """solver.yaml `prediction` (see the module doc)."""

    ensemble_weight: float = 0.15    # -, weight of the newest prediction of a step (1: the newest alone)
    slow_window: float = 40.0        # s, centred moving average that is the slow part
    lead: float = 60.0               # s ahead at which predicted and driven fast parts are compared
    replay: float = 600.0            # s of the driven fast part replayed into the future
    min_evidence: float = 60.0       # s of steps compared before the fast part is judged

    @classmethod
    def from_config(cls, solver) -> "TrustSettings":
        c = solver["prediction"]
        return cls(c["ensemble_weight"], c["slow_window_s"], c["trust_lead_s"], c["replay_s"], c["min_evidence_s"])


def slow_part(v: np.ndarray, width: int) -> np.ndarray:
    """Centred moving average over `width` samples (the ends held)."""
    v = np.asarray(v, float)
    if v.size < 3 or width < 2:
        return v.copy()
    h = width // 2
    pad = np.concatenate([np.full(h, v[0]), v, np.full(h, v[-1])])
    c = np.concatenate([[0.0], np.cumsum(pad)])
    return (c[2 * h + 1:] - c[:-2 * h - 1]) / (2 * h + 1)


@dataclass(frozen=True)
class Trust:
    """What the planner makes of predictions now (see the module doc)."""

    alpha: float          # -, weight of the prediction's own fast part
    beta: float           # -, weight of the replayed driven fast part
    evidence: int         # steps compared so far

    @property
    def exact(self) -> bool:
        """The prediction is planned on as it is (it has matched what was driven, or nothing says not)."""
        return self.alpha > TRUSTED and self.beta < 1.0 - TRUSTED


class PredictionTrust:
    """Keeps the speeds driven and the predictions made; blends and conditions new predictions."""

    def __init__(self, dt: float, settings: TrustSettings | None = None):
        self.dt = float(dt)
        s = self.settings = settings or TrustSettings()
        self.width = max(int(round(s.slow_window / self.dt)), 2)
        self.lead = max(int(round(s.lead / self.dt)), 1)
        self.replay = max(int(round(s.replay / self.dt)), 1)
        self.min_evidence = int(round(s.min_evidence / self.dt))
        self.ramp = (RAMP[0] / self.dt, RAMP[1] / self.dt)
        self.reset()

    def reset(self) -> None:
        """A new trip."""
        n = 1024
        self.driven = np.full(n, np.nan)      # m/s, mean speed of each step driven
        self.pred_fast = np.full(n, np.nan)   # m/s, predicted fast part `lead` ahead of each step
        self.ensemble = np.full(n, np.nan)    # m/s, the blended prediction of each step boundary
        self.count = np.zeros(n)              # predictions blended into each step boundary
        self._sxy = self._sxx = self._syy = 0.0
        self._n = 0
        self._done = 0                        # steps whose comparison is in the sums

    def forget_predictions(self) -> None:
        """The predictions so far no longer describe what the source's new ones do (they are re-timed from
        now on, speed_bias): blending and the fast-part comparison start over; the speeds driven stay."""
        self.pred_fast[:] = np.nan
        self.ensemble[:] = np.nan
        self.count[:] = 0.0
        # the judgement so far stays, weighing as min_evidence steps: the new predictions' own comparisons
        # decide from then on
        keep = min(1.0, max(self.min_evidence, 1) / self._n) if self._n else 1.0
        self._sxy, self._sxx, self._syy = keep * self._sxy, keep * self._sxx, keep * self._syy
        self._n = int(round(keep * self._n))

    def _grow(self, n: int) -> None:
        if n > self.driven.size:
            m = max(n, 2 * self.driven.size)
            for name in ("driven", "pred_fast", "ensemble", "count"):
                a = getattr(self, name)
                b = np.full(m, 0.0 if name == "count" else np.nan)
                b[:a.size] = a
                setattr(self, name, b)

    def record_speed(self, step: int, speed: float) -> None:
        """The mean speed (m/s) of drive step `step`, as driven (the driver's demand)."""
        if step < 0:
            return
        self._grow(step + 1)
        self.driven[step] = float(speed)

    def _ramp(self, n: int, ends_trip: bool) -> np.ndarray:
        """Weight (0..1) of what the planner changes in a prediction of n samples: 0 over the first RAMP[0]
        s (the car's own state), 1 from RAMP[1] s on; and, for a prediction that ends the trip, back to 0
        over the same spans before its last sample (the destination's stop, which earlier predictions
        reach at other steps and the replayed fast part would replace)."""
        lead = np.arange(n, dtype=float)
        span = max(self.ramp[1] - self.ramp[0], 1e-9)
        w = np.clip((lead - self.ramp[0]) / span, 0.0, 1.0)
        if ends_trip:
            w = np.minimum(w, np.clip((n - 1 - lead - self.ramp[0]) / span, 0.0, 1.0))
        return w

    def blend(self, start_step: int, speed: np.ndarray, ends_trip: bool = False) -> np.ndarray:
        """A new prediction's sample speeds (m/s) from start_step, blended with the earlier predictions of
        the same steps (see the module doc; ends_trip: see _ramp); records the result as the prediction
        of those steps."""
        v = np.asarray(speed, float)
        n = v.size
        self._grow(start_step + n + 1)
        old = self.ensemble[start_step:start_step + n]
        count = self.count[start_step:start_step + n].copy()
        have = count > 0                                # (a step with no prediction yet: nan in ensemble)
        # the newest weighs 1 / (predictions of the step so far) until that falls to ensemble_weight: the
        # first predictions of a step are averaged evenly (an exponential average from the first alone
        # keeps 0.85 of its noise after the second and 0.2 after ten)
        a = np.maximum(self.settings.ensemble_weight, 1.0 / (count + 1.0))
        w = np.where(have, self._ramp(n, ends_trip) * (1.0 - a), 0.0)
        out = v + w * (np.where(have, old, v) - v)
        self.ensemble[start_step:start_step + n] = out
        self.count[start_step:start_step + n] = count + 1.0
        self.ensemble[start_step + n:] = np.nan         # beyond the newest prediction's end: not predicted
        self.count[start_step + n:] = 0.0
        self._record(start_step, out)
        return out

    def _record(self, start_step: int, speed: np.ndarray) -> None:
        """A prediction's fast part `lead` ahead, what later steps are compared with (a newer prediction
        overwrites from its own start + `lead` on)."""
        v = np.asarray(speed, float)
        if v.size <= self.lead + 1:
            return
        v = 0.5 * (v[1:] + v[:-1])           # step means, as the speeds driven
        fast = v - slow_part(v, self.width)
        a = start_step + self.lead
        self._grow(a + v.size - self.lead)
        self.pred_fast[a:a + v.size - self.lead] = fast[self.lead:]

    def trust(self, before: int) -> Trust:
        """alpha and beta from the comparisons of the steps whose driven fast part is settled before step
        `before` (their centred average is complete)."""
        h = self.width // 2
        end = min(before - h - 1, self.driven.size - h)
        if end > self._done:
            lo = max(self._done - self.width, 0)
            v = self.driven[lo:end + h]
            if np.isfinite(v).all() and v.size > 0:
                fast = v - slow_part(v, self.width)
                f = fast[self._done - lo:end - lo]
                pf = self.pred_fast[self._done:end]
                m = np.isfinite(pf)
                self._sxy += float(np.sum(f[m] * pf[m]))
                self._sxx += float(np.sum(pf[m] ** 2))
                self._syy += float(np.sum(f[m] ** 2))
                self._n += int(m.sum())
                self._done = end
        if self._n < max(self.min_evidence, 1) or self._syy <= 0.0:
            return Trust(1.0, 0.0, self._n)
        alpha = min(max(self._sxy / max(self._sxx, 1e-3 * self._syy), 0.0), 1.0)
        unexplained = max(self._syy - 2 * alpha * self._sxy + alpha ** 2 * self._sxx, 0.0)
        beta = min(float(np.sqrt(unexplained / self._syy)), 1.0)
        return Trust(alpha, beta, self._n)

    def _smooth_prior(self, start_step: int, v: np.ndarray, tr: Trust) -> Trust:
        """Before the fast parts can be compared (`trust` has too little evidence): `tr` with beta making up
        the variance of the driven fast part that the prediction's own fast part lacks, if that lacks more
        than 1 - SMOOTH_SHARE of it (see SMOOTH_SHARE); `tr` unchanged otherwise, or before slow_window / 2 s
        of the driven fast part are settled. (The replay itself needs slow_window s: until then such a
        prediction is only not trusted, its plan priced, not followed, see execution.)"""
        h = self.width // 2
        end = min(start_step - h - 1, self.driven.size - h)
        if end <= h or v.size <= self.width:
            return tr
        d = self.driven[:end + h]
        if not np.isfinite(d).all():
            return tr
        var_driven = float(np.mean(((d - slow_part(d, self.width))[h:end]) ** 2))
        m = 0.5 * (v[1:] + v[:-1])                  # step means, as the speeds driven
        var_pred = float(np.mean(((m - slow_part(m, self.width))[:self.replay]) ** 2))
        if not var_driven > 0.0 or var_pred >= SMOOTH_SHARE * var_driven:
            return tr
        return Trust(tr.alpha, float(np.sqrt(1.0 - var_pred / var_driven)), tr.evidence)

    def condition(self, start_step: int, speed: np.ndarray, max_speed: float = np.inf,
                  ends_trip: bool = False) -> tuple[np.ndarray, Trust]:
        """The speed samples (m/s) the planner plans on for a prediction from start_step (see the module
        doc), and the trust they were made with. ends_trip: the prediction's last sample is the trip's end,
        kept as predicted (_ramp)."""
        v = np.asarray(speed, float)
        tr = self.trust(start_step)
        if tr.evidence < max(self.min_evidence, 1):
            tr = self._smooth_prior(start_step, v, tr)
        if tr.exact or v.size < 3:
            return v, tr
        slow = slow_part(v, self.width)
        cond = slow + tr.alpha * (v - slow)
        if tr.beta > 0.0:
            end = min(start_step - self.width // 2 - 1, self.driven.size)
            past = self.driven[max(end - self.replay, 0):max(end, 0)]
            past = past[np.isfinite(past)]
            if past.size > self.width:
                fast = (past - slow_part(past, self.width))[self.width // 2: past.size - self.width // 2]
                if fast.size:
                    cond[1:] += tr.beta * np.resize(fast, v.size - 1)
        out = np.clip(v + self._ramp(v.size, ends_trip) * (cond - v), 0.0, max_speed)
        out[0] = v[0]
        return out, tr

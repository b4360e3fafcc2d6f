"""Job: strategies in the closed loop under a prediction error, against the perfect-knowledge optimum.

The car drives the true drive; the planner gets the predictions a PredictionError describes (renewed
every update_period steps) and replans from the measured SOC; controllers decide each step from the
driver's demand and the measured SOC. Every run is `closed_loop.run_inprocess`, so it is what the
lockstep ROS loop does. Fuel is counted with only a shortfall below the target charged
(strategies.shortfall_charged_fuel, the planners' own objective), against the standard DP's plan of the
true drive, forward-simulated. A run where the car fell behind its driver (unmet traction where the
optimum met the trace, or a speed error above FELL_BEHIND_MPS) is marked: its fuel is not a result.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

from ems_dp.app.setup import Setup
from ems_dp.contract import Execution
from ems_dp.errors import EmsDpError
from ems_dp.runtime.closed_loop import run_inprocess
from ems_dp.runtime.planner_core import PlannerSettings
from ems_dp.runtime.prediction_trust import TrustSettings
from ems_dp.solvers.strategies import make_strategy, shortfall_charged_fuel
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import simulate
from ems_dp.vehicle.prediction import PredictionError
from ems_dp.vehicle.route import Drive

# strategy -> (label, how it runs): ltdp decides at the driver's demand against the plan, ltdp-plan executes
# the planned torques (for the record), ecms has its factor bisected on each prediction
STUDY_STRATEGIES = {"ltdp": "LT-DP", "ltdp-plan": "LT-DP, planned torques", "ecms": "ECMS (factor on the prediction)",
                    "aecms": "A-ECMS (no prediction)", "cdcs": "CD-CS (no prediction)"}
FELL_BEHIND_MPS = 0.3      # m/s: a larger gap to the trace means the car did not drive the trip

_KINDS = {"noise": "noise_std", "nav": "segment_length", "limit": "segment_length", "speed-bias": "speed_bias",
          "grade-bias": "grade_bias", "horizon": "horizon"}


def parse_prediction(text: str, update_period: int = 10, seed: int = 0) -> PredictionError:
    """'perfect', 'noise:2' (AR(1) m/s), 'nav:200' (segment means over 200 m), 'limit:500' (speed-limit-like),
    'speed-bias:+0.15', 'grade-bias:-0.01', 'horizon:300' (s), or key=value pairs of PredictionError
    ('profile=segment_mean,segment_length=300'), combined with commas. EmsDpError naming what is wrong."""
    fields: dict = {"update_period": update_period, "seed": seed}
    for part in [p.strip() for p in text.split(",") if p.strip()] or ["perfect"]:
        if part == "perfect":
            continue
        if "=" in part:
            k, v = (x.strip() for x in part.split("=", 1))
            if k not in PredictionError.__dataclass_fields__:
                raise EmsDpError(f"--prediction: unknown field {k!r} (fields: "
                                 f"{', '.join(PredictionError.__dataclass_fields__)})")
            fields[k] = v if k == "profile" else (int(v) if k in ("update_period", "seed") else _number(k, v))
            continue
        kind, _, value = part.partition(":")
        if kind not in _KINDS or not value:
            raise EmsDpError(f"--prediction: {part!r} is none of perfect, noise:M_S, nav:M, limit:M, "
                             f"speed-bias:X, grade-bias:X, horizon:S or key=value")
        fields[_KINDS[kind]] = _number(kind, value)
        if kind in ("nav", "limit"):
            fields["profile"] = "segment_mean" if kind == "nav" else "speed_limit"
    return PredictionError(**fields)


def _number(name: str, value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise EmsDpError(f"--prediction: {name} needs a number, got {value!r}") from None
    if not math.isfinite(x):
        raise EmsDpError(f"--prediction: {name} must be finite, got {value!r}")
    return x


@dataclass(frozen=True)
class StudyRun:
    """One strategy in the closed loop under one prediction."""

    strategy: str
    fuel_g: float                    # as driven
    soc_final: float
    fuel_shortfall_charged_g: float  # with only a final SOC below the target charged
    vs_optimum_pct: float            # that, against the perfect-knowledge optimum
    engine_starts: int
    gear_shifts: int
    unmet_traction_steps: int
    speed_max_error_mps: float
    fell_behind: bool                # the car did not drive the trip: the fuel is no result
    replans: int
    replans_failed: int
    decision_p99_ms: float           # per-step decision (the set-point), ms
    wall_s: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class StudyCase:
    """The strategies on one drive under one prediction, with the optimum they are measured against."""

    drive: str
    soc: tuple
    prediction: PredictionError
    optimum_g: float                 # standard DP of the true drive, forward-simulated, shortfall charged
    optimum_unmet_steps: int
    runs: dict                       # strategy -> StudyRun

    def to_dict(self) -> dict:
        return {"drive": self.drive, "soc": list(self.soc), "prediction": asdict(self.prediction),
                "optimum_g": self.optimum_g, "optimum_unmet_steps": self.optimum_unmet_steps,
                "runs": {k: r.to_dict() for k, r in self.runs.items()}}


def optimum(setup: Setup, drive: Drive, soc_initial: float, soc_final: float) -> tuple[float, int]:
    """The perfect-knowledge standard DP of the drive, forward-simulated: (kg with a shortfall charged,
    steps it left traction unmet)."""
    plan = setup.standard().solve(drive_demand(drive, setup.params), soc_initial, soc_final)
    sim = simulate(setup.params, drive, plan, soc_initial)
    factor = setup.solver["strategies"]["soc_correction_factor"]
    from ems_dp.contract import Event
    unmet = int(sum(bool(e & Event.UNMET_TRACTION) for e in sim.events))
    return shortfall_charged_fuel(setup.params, sim.fuel_total, sim.soc_final, soc_final, factor), unmet


def run_prediction_case(setup: Setup, drive: Drive, soc_initial: float, soc_final: float, err: PredictionError,
                        strategies=tuple(STUDY_STRATEGIES), reference: tuple[float, int] | None = None,
                        lookup=None) -> StudyCase:
    """Every strategy of `strategies` (STUDY_STRATEGIES) in the closed loop on `drive` under `err`.
    reference: optimum(...) if already known (it takes the standard DP's time); lookup: a warm LookupDP."""
    unknown = [s for s in strategies if s not in STUDY_STRATEGIES]
    if unknown:
        raise EmsDpError(f"unknown strategy {', '.join(unknown)}: choose from {', '.join(STUDY_STRATEGIES)}")
    setup.check_soc(soc_initial, soc_final)
    p, solver = setup.params, setup.solver
    ref_kg, ref_unmet = reference if reference is not None else optimum(setup, drive, soc_initial, soc_final)
    factor = solver["strategies"]["soc_correction_factor"]
    lookup = lookup or setup.lookup()
    trust = TrustSettings.from_config(solver)
    runs = {}
    for name in strategies:
        kw, execution = {}, Execution.DEMAND
        if name == "ltdp-plan":
            execution = Execution.PLAN
        elif name == "ecms":
            kw["planner"] = make_strategy(name, p, solver)
        elif name in ("aecms", "cdcs"):
            kw["controller"] = make_strategy(name, p, solver)
        t0 = time.perf_counter()
        r = run_inprocess(lookup, drive, soc_initial, PlannerSettings(soc_target=soc_final, execution=execution),
                          prediction=err, trust=trust, **kw)
        kg = shortfall_charged_fuel(p, r.fuel_g / 1e3, r.soc_final, soc_final, factor)
        behind = r.speed_max_error_mps > FELL_BEHIND_MPS or r.unmet_traction_steps > ref_unmet
        runs[name] = StudyRun(strategy=name, fuel_g=r.fuel_g, soc_final=r.soc_final,
                              fuel_shortfall_charged_g=kg * 1e3, vs_optimum_pct=(kg - ref_kg) / ref_kg * 100.0,
                              engine_starts=int(r.engine_starts), gear_shifts=int(r.gear_shifts),
                              unmet_traction_steps=int(r.unmet_traction_steps),
                              speed_max_error_mps=float(r.speed_max_error_mps), fell_behind=bool(behind),
                              replans=int(r.replans), replans_failed=len(r.replans_failed),
                              decision_p99_ms=float(r.decision_p99_ms), wall_s=time.perf_counter() - t0)
    return StudyCase(drive=drive.name, soc=(soc_initial, soc_final), prediction=err, optimum_g=ref_kg * 1e3,
                     optimum_unmet_steps=ref_unmet, runs=runs)

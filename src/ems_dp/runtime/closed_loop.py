"""The closed loop in one process, without ROS: PlannerCore + SimulatorCore, step by step.

Each step k: the predictions that start at k reach the planner, then the SOC measured at k's start and
the driver's demand for k; the planner decides k's set-point (from the plan installed before k; the
trip's first plan is waited for), the powertrain drives it, and a replan that k triggers is solved at
once and takes effect from k + 1. The result is a deterministic function of the configuration, and the
lockstep DDS loop (the planner waits for a replan before the next step's set-point, and for an
announced prediction before deciding its step) reproduces it exactly. Used by `ems-dp replay
--resimulate`, the prediction-error study and as the reference the DDS loop is compared against.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from ems_dp.contract import RouteUpdate
from ems_dp.errors import EmsDpError
from ems_dp.plan import Band
from ems_dp.runtime.planner_core import PlannerCore, PlannerSettings
from ems_dp.runtime.prediction_trust import TrustSettings
from ems_dp.runtime.simulator_core import SimulatorCore
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.demand import drive_demand
from ems_dp.vehicle.forward_model import S_DIST, drive_with
from ems_dp.vehicle.metrics import consumption
from ems_dp.vehicle.params import MODE_STANDSTILL
from ems_dp.vehicle.prediction import PredictedRoute, PredictionError, predict_route
from ems_dp.vehicle.route import Drive

Predictor = Callable[[int], "PredictedRoute | None"]


@dataclass(frozen=True)
class InProcessResult:
    """One drive of run_inprocess: the consumption figures (vehicle.metrics.consumption), whether the car
    drove the trip, and the planner's loop statistics."""

    soc_final: float                 # -
    fuel_g: float
    fuel_l_per_100km: float
    battery_kwh_per_100km: float
    total_energy_mj: float
    co2_g_per_km: float
    steps: int
    distance_km: float
    fallback_steps: int              # steps the simulator drove on its own rule (no valid set-point)
    unmet_traction_steps: int        # steps the powertrain fell short of the driver's demand
    speed_max_error_mps: float       # largest gap between the car and the trace
    speed_rms_error_mps: float
    engine_starts: int
    gear_shifts: int
    best_effort_steps: int           # decisions for a demand beyond the drivetrain (the most it can do)
    triggers: dict                   # replan trigger -> replans
    replans_failed: list             # "step k (trigger): why" of each replan that raised
    band_searches: int               # replans the band decided
    band_fallbacks: int              # replans where the whole lattice decided after a band miss
    cost_to_go_reused: int           # replans that followed the kept cost-to-go
    decision_p50_ms: float           # per-step decision (the set-point)
    decision_p99_ms: float
    decision_max_ms: float
    replans: int
    solve_p50_ms: float
    solve_p99_ms: float
    solve_max_ms: float

    def to_dict(self) -> dict:
        return asdict(self)


def solve_time_stats(times) -> dict:
    t = np.asarray(list(times), float)
    if t.size == 0:
        return {"replans": 0, "solve_p50_ms": float("nan"), "solve_p99_ms": float("nan"),
                "solve_max_ms": float("nan")}
    return {"replans": int(t.size), "solve_p50_ms": float(np.percentile(t, 50) * 1e3),
            "solve_p99_ms": float(np.percentile(t, 99) * 1e3), "solve_max_ms": float(t.max() * 1e3)}


def error_predictor(drive: Drive, err: PredictionError, max_speed: float = np.inf) -> Predictor:
    """A predictor (see run_inprocess) giving `predict_route(drive, k, err)` at step 0 and, if the errors
    renew (PredictionError.renews), every err.update_period steps, from one random stream seeded err.seed
    (as the route provider node does)."""
    rng = np.random.default_rng(err.seed)

    def predict(k: int) -> PredictedRoute | None:
        if k and (not err.renews or k % err.update_period):
            return None
        return predict_route(drive, k, err, rng, max_speed=max_speed)
    return predict


def run_inprocess(lookup: LookupDP, drive: Drive, soc_initial: float, settings: PlannerSettings | None = None,
                  substeps: int = 10, route_id: int = 1, planner=None, controller=None,
                  prediction: PredictionError | None = None, predictor: Predictor | None = None,
                  trust: TrustSettings | None = None) -> InProcessResult:
    """Drive `drive` in closed loop; returns the consumption figures and the loop statistics.

    planner / controller: another strategy for the PlannerCore (see there). The planner's route comes
    from `predictor(k)`, called at every step k from 0 before the step's inputs: a PredictedRoute
    starting at k (a new prediction) or None (none this step); it must give one at step 0. prediction:
    shorthand for error_predictor(drive, prediction); neither: the true route once. The car always
    drives the true drive. Reports, beside the fuel, what shows whether the car drove the trip:
    `unmet_traction_steps` (steps the powertrain fell short of the driver's demand), `speed_max_error_mps`
    (the largest gap to the trace) and `speed_rms_error_mps`; `failed_replans` lists replans that
    raised (the last plan then stays, as in the planner node).
    """
    params = lookup.params
    core = PlannerCore(lookup, settings, planner=planner, controller=controller, trust=trust)
    sim = SimulatorCore(params, drive, soc_initial, substeps=substeps)
    vmax = float(lookup.tables.speed[-1])
    if predictor is None:
        predictor = error_predictor(drive, prediction or PredictionError(update_period=drive.n_steps + 1), vmax)
    update = prediction.update_period if prediction is not None and prediction.renews else 0

    def give_route(k: int, r: PredictedRoute) -> None:
        if r.start_step != k:
            raise EmsDpError(f"the predictor gave a route starting at step {r.start_step} at step {k}")
        nxt = k + update if update and k + update < drive.n_steps else 0
        why = core.accept_route(RouteUpdate(route_id, k, k * drive.dt, drive.dt, r.speed, r.elevation, r.sin_slope,
                                            r.ends_trip, k * drive.dt, r.trip_distance, next_update_step=nxt))
        if why:
            raise EmsDpError(f"route rejected: {why}")

    times, triggers, failed, bands, decide_s = [], [], [], [], []
    reused = 0

    def replan(k: int) -> None:
        trigger = core.replan_trigger(k)
        if not trigger:
            return
        req = core.begin_replan(k, trigger)
        try:
            plan = core.solve_request(req)
        except EmsDpError as exc:      # as the planner node: the last plan stays
            failed.append(f"step {k} ({trigger}): {exc}")
            return
        core.install(plan, trigger, req.route.stamp)
        sim.priced.follow(plan.start_step, plan.soc)     # (as the simulator node takes ems/plan)
        times.append(plan.solve_seconds)
        triggers.append(trigger)
        bands.append(plan.stats.band or Band.OFF)
        nonlocal reused
        reused += bool(plan.stats.reused_cost_to_go)

    d = sim.demand
    while not sim.done:
        k = sim.step
        r = predictor(k)
        if r is not None:
            give_route(k, r)
        elif k == 0:
            raise EmsDpError("the predictor gave no route at step 0")
        # the SOC as the battery state carries it (sensor_msgs/BatteryState.percentage is a float32)
        core.accept_soc(float(np.float32(sim.model.soc)), k * drive.dt)
        why = core.accept_demand(k, float(d.power[k]), float(d.speed[k]), bool(d.stopped[k]),
                                 float(d.air_density[k]))
        if why:
            raise EmsDpError(f"demand rejected: {why}")
        first = core.plan is None and core.controller is None
        if first:                   # the trip's first plan is waited for
            replan(k)
        t0 = time.perf_counter()
        sp = core.decide(k)
        decide_s.append(time.perf_counter() - t0)
        sim.run_step(sp)
        if not first:               # a replan this step triggers takes effect from the next
            replan(k)
    m = sim.model
    return InProcessResult(
        **consumption(params, drive.distance, soc_initial, m.soc, m.fuel).to_dict(), steps=sim.step,
        fallback_steps=sim.fallback_steps, distance_km=drive.distance / 1e3,
        triggers={t: triggers.count(t) for t in sorted(set(triggers))}, replans_failed=failed,
        band_searches=bands.count(Band.USED), band_fallbacks=bands.count(Band.FALLBACK), cost_to_go_reused=reused,
        unmet_traction_steps=sim.unmet_traction_steps, speed_max_error_mps=sim.speed_max_error,
        speed_rms_error_mps=sim.speed_rms_error, engine_starts=m.starts, gear_shifts=sim.gear_shifts,
        best_effort_steps=core.best_effort_steps, decision_p50_ms=float(np.percentile(decide_s, 50) * 1e3),
        decision_p99_ms=float(np.percentile(decide_s, 99) * 1e3), decision_max_ms=float(np.max(decide_s) * 1e3),
        **solve_time_stats(times))


def run_controller(params, drive: Drive, controller, soc_initial: float, soc_target: float, substeps: int = 10):
    """Drive `drive` with a controller in the loop (aecms, cdcs): each step it decides from the step's
    true demand, the model's SOC and the distance driven so far. Returns (SimResult, per-step decision
    times in s, steps where no operating point met the demand)."""
    demand = drive_demand(drive, params)
    total = max(drive.distance, 1e-9)
    times = []
    unmet = []
    controller.reset(soc_initial, soc_target)

    def choose(k, fm):
        t0 = time.perf_counter()
        sp = controller.decide(float(demand.power[k]), float(demand.speed[k]), bool(demand.stopped[k]), fm.soc,
                               float(fm.state[S_DIST]) / total, air_density=float(demand.air_density[k]))
        times.append(time.perf_counter() - t0)
        if sp is None:
            unmet.append(k)
            return 0, MODE_STANDSTILL, 0.0, 0.0
        return sp

    sim = drive_with(params, drive, choose, soc_initial, substeps)
    return sim, times, unmet

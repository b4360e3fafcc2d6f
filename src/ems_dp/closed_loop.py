"""The closed loop in one process, without ROS: PlannerCore + SimulatorCore, step by step.

Replans are solved synchronously at the step that triggers them, so the result is a deterministic
function of the configuration. Used by `ems-dp replay --resimulate`, and as the reference the DDS loop is
compared against.
"""
from __future__ import annotations

import time

import numpy as np

from .errors import EmsDpError
from .forward_model import S_DIST, drive_with
from .metrics import consumption
from .model import MODE_STANDSTILL
from .power_demand import drive_demand
from .prediction import PredictionError, predict_route
from .planner_core import PlannerCore, PlannerSettings
from .route import Drive
from .shortest_path import LookupDP
from .simulator_core import SimulatorCore


def solve_time_stats(times) -> dict:
    t = np.asarray(list(times), float)
    if t.size == 0:
        return {"replans": 0, "solve_p50_ms": float("nan"), "solve_p99_ms": float("nan"),
                "solve_max_ms": float("nan")}
    return {"replans": int(t.size), "solve_p50_ms": float(np.percentile(t, 50) * 1e3),
            "solve_p99_ms": float(np.percentile(t, 99) * 1e3), "solve_max_ms": float(t.max() * 1e3)}


def run_inprocess(lookup: LookupDP, drive: Drive, soc_initial: float, settings: PlannerSettings | None = None,
                  substeps: int = 10, route_id: int = 1, planner=None, controller=None,
                  prediction: PredictionError | None = None) -> dict:
    """Drive `drive` in closed loop; returns the consumption summary plus loop statistics. planner /
    controller: another strategy for the PlannerCore (see there). prediction: the planner gets a new,
    erroneous route prediction every `prediction.update_period` steps (the car drives the true drive);
    None: the true route once."""
    params = lookup.params
    core = PlannerCore(lookup, settings, planner=planner, controller=controller)
    sim = SimulatorCore(params, drive, soc_initial, substeps=substeps)
    rng = np.random.default_rng(prediction.seed if prediction else 0)

    def give_route(k: int) -> None:
        r = predict_route(drive, k, prediction or PredictionError(), rng, max_speed=float(lookup.tables.speed[-1]))
        why = core.accept_route(route_id, k, k * drive.dt, drive.dt, r.speed, r.elevation, r.sin_slope,
                                r.ends_trip, k * drive.dt, r.trip_distance)
        if why:
            raise ValueError(f"route rejected: {why}")

    give_route(0)
    times = []
    triggers = []
    failed = []
    bands, reused = [], 0
    while not sim.done:
        k = sim.step
        if prediction is not None and k > 0 and k % prediction.update_period == 0:
            give_route(k)
        core.accept_soc(sim.model.soc, k * drive.dt)
        trigger = core.replan_trigger(k)
        if trigger:
            req = core.begin_replan(k, trigger)
            try:
                plan = core.solve_request(req)
            except EmsDpError as exc:      # as the planner node: the last plan stays
                failed.append(f"step {k} ({trigger}): {exc}")
            else:
                core.install(plan, trigger, req.route.stamp)
                times.append(plan.solve_seconds)
                triggers.append(trigger)
                bands.append(str(plan.stats.get("band", "off")))
                reused += bool(plan.stats.get("reused_cost_to_go", False))
        sim.run_step(core.setpoint(k))
    m = sim.model
    out = consumption(params, drive.distance, soc_initial, m.soc, m.fuel)
    out.update({"steps": sim.step, "fallback_steps": sim.fallback_steps, "distance_km": drive.distance / 1e3,
                "triggers": {t: triggers.count(t) for t in sorted(set(triggers))}, "replans_failed": failed,
                "band_searches": bands.count("used"),
                "band_fallbacks": sum(b.startswith("fallback") for b in bands), "cost_to_go_reused": reused})
    out.update(solve_time_stats(times))
    return out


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
                               float(fm.state[S_DIST]) / total)
        times.append(time.perf_counter() - t0)
        if sp is None:
            unmet.append(k)
            return 0, MODE_STANDSTILL, 0.0, 0.0
        return sp

    sim = drive_with(params, drive, choose, soc_initial, substeps)
    return sim, times, unmet

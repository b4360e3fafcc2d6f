"""The closed loop in one process, without ROS: PlannerCore + SimulatorCore, step by step.

Replans are solved synchronously at the step that triggers them, so the result is a deterministic
function of the configuration. Used by `ems-dp replay --resimulate`, and as the reference the DDS loop is
compared against.
"""
from __future__ import annotations

import numpy as np

from .metrics import consumption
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
                  substeps: int = 10, route_id: int = 1) -> dict:
    """Drive `drive` in closed loop; returns the consumption summary plus loop statistics."""
    params = lookup.params
    core = PlannerCore(lookup, settings)
    sim = SimulatorCore(params, drive, soc_initial, substeps=substeps)
    elevation = drive.elevation if drive.absolute_elevation else np.empty(0)
    why = core.accept_route(route_id, 0, 0.0, drive.dt, drive.speed, elevation, drive.sin_slope, True, 0.0)
    if why:
        raise ValueError(f"route rejected: {why}")
    times = []
    triggers = []
    while not sim.done:
        k = sim.step
        core.accept_soc(sim.model.soc, k * drive.dt)
        trigger = core.replan_trigger(k)
        if trigger:
            req = core.begin_replan(k, trigger)
            plan = core.solve_request(req)
            core.install(plan, trigger, req.route.stamp)
            times.append(plan.solve_seconds)
            triggers.append(trigger)
        sim.run_step(core.setpoint(k))
    m = sim.model
    out = consumption(params, drive.distance, soc_initial, m.soc, m.fuel)
    out.update({"steps": sim.step, "fallback_steps": sim.fallback_steps, "distance_km": drive.distance / 1e3,
                "triggers": {t: triggers.count(t) for t in sorted(set(triggers))}})
    out.update(solve_time_stats(times))
    return out

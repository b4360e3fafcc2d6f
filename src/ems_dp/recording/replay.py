"""Recorded drives: read a bag's messages into arrays, summarise it, replay its plans and set-points.

Replay feeds the recorded inputs to a fresh PlannerCore step by step, as the planner got them: the route
predictions from their first step on, the SOC measured at each step, the driver's demand; it re-solves
every recorded plan at its recorded step (the trip's first before that step's set-point, the others
taking effect from the next step) and decides every step again, then compares plans and set-points with
the recorded ones. With the configuration of the recording both are reproduced exactly. A bag without
driver demands (an older recording, or a planner with execution `plan`) is compared against the
planned set-points. No ROS needed.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ems_dp.contract import (
    TOPIC_BATTERY,
    TOPIC_DEMAND,
    TOPIC_PLAN,
    TOPIC_ROUTE,
    TOPIC_SETPOINT,
    TOPIC_STATE,
    Decision,
    Execution,
    RouteUpdate,
    Trigger,
)
from ems_dp.errors import EmsDpError
from ems_dp.recording.bag import read_messages, topic_matches
from ems_dp.runtime.closed_loop import solve_time_stats
from ems_dp.runtime.planner_core import PlannerCore, PlannerSettings
from ems_dp.runtime.prediction_trust import TrustSettings
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.vehicle.route import Drive, make_drive


def _arr(x, dtype=float) -> np.ndarray:
    """A decoded array field as numpy (uint8[] may decode as bytes)."""
    if isinstance(x, (bytes, bytearray)):
        return np.frombuffer(x, np.uint8).astype(dtype)
    return np.asarray(x, dtype=dtype)


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


@dataclass
class Recording:
    routes: list = field(default_factory=list)       # RoutePrediction messages
    plans: list = field(default_factory=list)        # Plan messages
    setpoints: list = field(default_factory=list)    # SetPoint messages
    states: list = field(default_factory=list)       # PowertrainState messages
    battery: list = field(default_factory=list)      # (stamp, percentage)
    demands: list = field(default_factory=list)      # DriverDemand messages
    counts: dict = field(default_factory=dict)       # topic -> messages
    log_times: dict = field(default_factory=dict)    # topic -> [log time ns] in bag order
    damage: dict = field(default_factory=dict)       # what could not be read (bag.read_messages)

    @property
    def damaged(self) -> bool:
        return bool(self.damage.get("truncated") or self.damage.get("damaged_chunks") or self.damage.get("undecodable"))

    def describe_damage(self) -> str:
        """One line on what of the bag could not be read ('' if it was read whole)."""
        d = self.damage
        parts = [f"{d['damaged_chunks']} damaged chunk(s) skipped"] if d.get("damaged_chunks") else []
        parts += [f"{d['undecodable']} message(s) that do not decode dropped"] if d.get("undecodable") else []
        parts += ["it ends inside a record (read up to there)"] if d.get("truncated") else []
        return "; ".join(parts)


def load_recording(bag, topics=None) -> Recording:
    """The messages of a bag (or of its `topics` only, contract names), decoded, in bag order."""
    rec = Recording()
    for topic, m, t_ns in read_messages(bag, topics, rec.damage):
        rec.counts[topic] = rec.counts.get(topic, 0) + 1
        rec.log_times.setdefault(topic, []).append(t_ns)
        if topic_matches(topic, TOPIC_ROUTE):
            rec.routes.append(m)
        elif topic_matches(topic, TOPIC_PLAN):
            rec.plans.append(m)
        elif topic_matches(topic, TOPIC_SETPOINT):
            rec.setpoints.append(m)
        elif topic_matches(topic, TOPIC_STATE):
            rec.states.append(m)
        elif topic_matches(topic, TOPIC_BATTERY):
            rec.battery.append((_t(m.header.stamp), float(m.percentage)))
        elif topic_matches(topic, TOPIC_DEMAND):
            rec.demands.append(m)
    return rec


def _log_times(rec: Recording, relative: str) -> list:
    for name, times in rec.log_times.items():
        if topic_matches(name, relative):
            return times
    return []


# what each closed-loop figure of summarize() is, for people: key -> (label, unit)
SUMMARY_FIELDS = {
    "steps": ("steps driven", ""), "finished": ("drive finished", ""), "distance_km": ("distance", "km"),
    "fuel_g": ("fuel", "g"), "soc_final": ("final SOC", "-"), "fallback_steps": ("steps on the fallback", ""),
    "replans": ("plans", ""), "solve_p50_ms": ("solve time, median", "ms"),
    "solve_p99_ms": ("solve time, 99th percentile", "ms"), "solve_max_ms": ("solve time, largest", "ms"),
    "setpoint_latency_p50_ms": ("battery state to set-point, median", "ms"),
    "setpoint_latency_max_ms": ("battery state to set-point, largest", "ms"),
    "setpoint_latency_during_replans_max_ms": ("battery state to set-point while a replan is solved, largest", "ms"),
    "steps_during_replans": ("steps driven while a replan is solved", ""),
}


def summary_rows(summary: dict) -> list[tuple[str, str, str]]:
    """(label, value, unit) of each figure of a summarize() result that SUMMARY_FIELDS names, in its order."""
    rows = []
    for key, (label, unit) in SUMMARY_FIELDS.items():
        if key in summary:
            v = summary[key]
            rows.append((label, f"{v:.4g}" if isinstance(v, float) else str(v), unit))
    return rows


def summarize(rec: Recording) -> dict:
    """Closed-loop figures of a recorded drive (from the last powertrain state and the plans)."""
    out = {"messages": dict(rec.counts)}
    if rec.damaged:
        out["damage"] = rec.describe_damage()
    if rec.states:
        last = rec.states[-1]
        out.update({"steps": int(last.step), "soc_final": float(last.soc), "fuel_g": float(last.fuel_used) * 1e3,
                    "distance_km": float(last.distance) / 1e3, "fallback_steps": int(last.fallback_steps),
                    "finished": bool(last.finished)})
    triggers = [p.trigger for p in rec.plans]
    out["triggers"] = {t: triggers.count(t) for t in sorted(set(triggers))}
    out.update(solve_time_stats(p.solve_time for p in rec.plans))
    out.update(setpoint_latency(rec))
    return out


def setpoint_latency(rec: Recording) -> dict:
    """Battery state -> set-point response time per step (recorder receive times), overall and while a
    replan was being solved (from the step that triggered it until its plan message arrived)."""
    tb = _log_times(rec, TOPIC_BATTERY)
    ts = _log_times(rec, TOPIC_SETPOINT)
    if not tb or not ts:
        return {}
    batt_t = {}
    for (stamp, _soc), t in zip(rec.battery, tb):
        batt_t.setdefault(int(round(stamp)), t)     # first battery state of each step (drive time = step)
    sp_t = {}
    for m, t in zip(rec.setpoints, ts):
        sp_t.setdefault(int(m.step), t)
    # step 0 waits for the initial plan by design; it is not a replan
    lat = {k: (sp_t[k] - batt_t[k]) * 1e-9 for k in sp_t if k > 0 and k in batt_t and sp_t[k] >= batt_t[k]}
    during = []
    for p, t_plan in zip(rec.plans, _log_times(rec, TOPIC_PLAN)):
        t0 = batt_t.get(int(p.start_step))
        if t0 is None:
            continue
        during += [v for k, v in lat.items() if t0 <= batt_t[k] <= t_plan]
    v = np.array(list(lat.values()))
    d = np.array(during)
    return {"setpoint_latency_p50_ms": float(np.percentile(v, 50) * 1e3) if v.size else float("nan"),
            "setpoint_latency_max_ms": float(v.max() * 1e3) if v.size else float("nan"),
            "setpoint_latency_during_replans_max_ms": float(d.max() * 1e3) if d.size else float("nan"),
            "steps_during_replans": int(d.size)}


def recorded_drive(rec: Recording) -> Drive:
    """The whole drive stitched from the recorded predictions: a Drive with the recorded slope, and the
    recorded elevation where every prediction gave one."""
    if not rec.routes:
        raise EmsDpError("the bag holds no route prediction")
    n = max(int(r.start_step) + len(_arr(r.speed)) for r in rec.routes)
    speed = np.full(n, np.nan)
    slope = np.full(n, np.nan)
    elevation = np.full(n, np.nan)
    for r in rec.routes:        # later predictions overwrite earlier ones where they overlap
        s0 = int(r.start_step)
        v = _arr(r.speed)
        speed[s0:s0 + v.size] = v
        for src, dst in ((_arr(r.slope), slope), (_arr(r.elevation), elevation)):
            if src.size:
                dst[s0:s0 + src.size] = src
    if np.isnan(speed).any() or np.isnan(slope).any():
        raise EmsDpError("the recorded predictions do not cover the drive (or give elevation only)")
    dt = float(rec.routes[0].time_step)
    return make_drive(np.arange(n) * dt, speed, sin_slope=slope,
                      elevation=None if np.isnan(elevation).any() else elevation, name="recorded route")


def route_from_bag(path) -> tuple[Drive, int]:
    """The recorded drive of a bag (see recorded_drive) and the route id of its first prediction."""
    try:
        rec = load_recording(path, topics=[TOPIC_ROUTE])
        return recorded_drive(rec), int(rec.routes[0].route_id)
    except (OSError, ValueError) as exc:
        raise EmsDpError(f"{path}: {exc}") from None


def _accept_route(core: PlannerCore, route) -> None:
    why = core.accept_route(RouteUpdate(
        route.route_id, route.start_step, route.start_time, route.time_step, _arr(route.speed),
        _arr(route.elevation), _arr(route.slope), route.ends_trip, _t(route.header.stamp),
        float(getattr(route, "trip_remaining_distance", 0.0)), int(getattr(route, "next_update_step", 0))))
    if why:
        raise EmsDpError(f"recorded route rejected: {why}")


@dataclass(frozen=True)
class PlanDiff:
    """The largest differences between the recorded plans and their re-solves."""

    gear_mismatch_steps: int = 0         # planned steps whose gear differs, over all plans
    t_ice_max_abs: float = 0.0           # N m
    t_em_max_abs: float = 0.0            # N m
    soc_max_abs: float = 0.0             # -


@dataclass(frozen=True)
class ReplayResult:
    """Every recorded plan re-solved and every step re-decided from the recorded inputs, compared with the
    recording.

    identical: every compared set-point matches (gear, mode and plan id equal, torques within 1e-9 N m).
    """

    plans: int
    setpoints_recorded: int
    setpoints_compared: int
    setpoints_differing: int
    gear_mismatches: int
    engine_torque_max_abs_diff: float    # N m
    motor_torque_max_abs_diff: float     # N m
    plan_diff: PlanDiff
    execution: str                       # how the set-points were re-decided: demand (at the recorded
                                         # driver demands) or plan (the planned ones; a bag without demands)
    identical: bool
    bag_damage: str = ""                 # what of the bag could not be read ('' = read whole)

    def to_dict(self) -> dict:
        """`ems-dp replay --json`."""
        return asdict(self)


def replay(rec: Recording, lookup: LookupDP, progress=None, trust: TrustSettings | None = None) -> ReplayResult:
    """Feed the recording's inputs to a planner core step by step, re-solve every recorded plan where it
    was made and decide every recorded step again; compare both with the recording (see the module doc).
    trust: the solver configuration's `prediction` settings. progress(done, total) after each plan."""
    if not rec.routes or not rec.plans:
        raise EmsDpError("the bag holds no route prediction or no plan to replay")
    execution = Execution.DEMAND if rec.demands and any(int(getattr(m, "decision", 0)) != Decision.PLANNED
                                                        for m in rec.setpoints) else Execution.PLAN
    route_id = int(rec.routes[0].route_id)
    dt = float(rec.routes[0].time_step)
    plans = sorted((p for p in rec.plans if int(p.route_id) == route_id), key=lambda p: int(p.plan_id))
    routes = {}
    for r in rec.routes:
        if int(r.route_id) == route_id:
            routes.setdefault(int(r.start_step), []).append(r)
    soc = {}
    for stamp, pct in rec.battery:
        soc[int(round(stamp / dt))] = pct           # the last state of each step, as the planner took it
    demands = {int(m.step): m for m in rec.demands if int(m.route_id) == route_id}
    recorded = {}
    for m in rec.setpoints:
        recorded.setdefault(int(m.step), m)
    at = {}
    for p in plans:
        at.setdefault(int(p.start_step), []).append(p)
    core = PlannerCore(lookup, PlannerSettings(soc_target=float(plans[0].soc_target), execution=execution),
                       trust=trust)
    # a step beyond every route's end belongs to no plan: a message that says so is no input (a value a
    # damaged bag decoded wrongly)
    end = max(int(r.start_step) + len(_arr(r.speed)) for rs in routes.values() for r in rs)
    recorded = {k: m for k, m in recorded.items() if 0 <= k <= end}
    demands = {k: m for k, m in demands.items() if 0 <= k <= end}
    at = {k: ps for k, ps in at.items() if 0 <= k <= end}
    if not at:
        raise EmsDpError("the bag holds no plan inside its route")
    last = max([*recorded, *at, *demands]) if recorded or demands else max(at)
    new_plans, decided = {}, {}
    plan_diff = asdict(PlanDiff())

    def solve(p) -> None:
        if progress:
            progress(len(new_plans), len(plans))
        k = int(p.start_step)
        core.settings.soc_target = float(p.soc_target)
        if k not in soc:        # (no battery state of that step in the bag: the plan's own start)
            core.accept_soc(float(p.soc_initial), core.soc_stamp if core.soc_stamp is not None else k * dt)
        req = core.begin_replan(k, Trigger(p.trigger) if p.trigger in Trigger._value2member_map_ else Trigger.ROUTE)
        plan = core.solve_request(req)
        core.install(plan, req.trigger, req.route.stamp)
        core.plan_id = int(p.plan_id)
        new_plans[int(p.plan_id)] = plan
        n = min(plan.n_steps, len(_arr(p.gear)))
        plan_diff["gear_mismatch_steps"] += int(np.count_nonzero(plan.gear[:n] != _arr(p.gear, int)[:n]))
        for key, new, old in (("t_ice_max_abs", plan.t_ice, p.engine_torque),
                              ("t_em_max_abs", plan.t_em, p.motor_torque), ("soc_max_abs", plan.soc, p.soc)):
            old = _arr(old)
            m = min(len(new), len(old))
            if m:
                plan_diff[key] = max(plan_diff[key], float(np.max(np.abs(new[:m] - old[:m]))))

    for k in range(0, last + 1):
        for r in routes.get(k, []):
            _accept_route(core, r)
        if k in soc:
            core.accept_soc(soc[k], k * dt)
        d = demands.get(k)
        if d is not None:
            # (bags recorded before the demand carried the air density: not measured)
            core.accept_demand(k, float(d.wheel_power), float(d.speed), bool(d.stopped),
                               float(getattr(d, "air_density", 0.0)))
        todo = at.get(k, [])
        if todo and core.plan is None:          # the trip's first plan, before the step's set-point
            solve(todo[0])
            todo = todo[1:]
        if core.plan is not None and core.route is not None and (k in soc or k in recorded):
            decided[k] = core.decide(k)
        for p in todo:                          # replans made at k: in effect from k + 1
            solve(p)
    if progress:
        progress(len(plans), len(plans))
    compared = differ = 0
    sp_max = {"gear": 0, "engine_torque": 0.0, "motor_torque": 0.0}
    for k, sp in recorded.items():
        new = decided.get(k)
        if new is None or int(sp.plan_id) not in new_plans:
            continue
        compared += 1
        dg = int(new.gear) != int(sp.gear) or int(new.mode) != int(sp.mode)
        dti = abs(new.t_ice - sp.engine_torque)
        dtm = abs(new.t_em - sp.motor_torque)
        sp_max["gear"] += int(dg)
        sp_max["engine_torque"] = max(sp_max["engine_torque"], float(dti))
        sp_max["motor_torque"] = max(sp_max["motor_torque"], float(dtm))
        if dg or dti > 1e-9 or dtm > 1e-9 or int(new.plan_id) != int(sp.plan_id):
            differ += 1
    return ReplayResult(plans=len(rec.plans), setpoints_recorded=len(rec.setpoints), setpoints_compared=compared,
                        setpoints_differing=differ, gear_mismatches=sp_max["gear"],
                        engine_torque_max_abs_diff=sp_max["engine_torque"],
                        motor_torque_max_abs_diff=sp_max["motor_torque"], plan_diff=PlanDiff(**plan_diff),
                        execution=str(execution), identical=differ == 0 and compared > 0,
                        bag_damage=rec.describe_damage())

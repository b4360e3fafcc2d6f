"""The planner's logic without ROS: accept routes, SOC and the driver's demand, decide replans, solve,
decide each step's set-point.

The ROS planner node (and the replay tool) wrap this class. All decisions are functions of the inputs
and the drive step, never of wall-clock time, so a recorded drive replays to the same plans and
set-points. The order of a step: the step's inputs (routes starting there, the SOC measured at its
start, the driver's demand), then its set-point (`decide`, from the plan installed before the step;
the first plan of a trip is waited for), then the replan it triggers (`replan_trigger`), which takes
effect from the next step. A new prediction is blended with the earlier ones when it arrives and
conditioned on what was driven when it is first planned on (prediction_trust).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ems_dp.contract import Decision, DriverDemand, Execution, Mode, RouteUpdate, SetPoint, Trigger
from ems_dp.errors import EmsDpError
from ems_dp.plan import Plan, Solver
from ems_dp.runtime.execution import Executor
from ems_dp.runtime.grade_bias import GradeBias
from ems_dp.runtime.prediction_trust import PredictionTrust, Trust, TrustSettings
from ems_dp.runtime.speed_bias import RESTART, SpeedBias, retime
from ems_dp.solvers.ltdp.edges import lattice_offsets
from ems_dp.solvers.ltdp.solver import LookupDP
from ems_dp.solvers.ltdp.tables import table_axes
from ems_dp.vehicle.demand import Demand, drive_demand, drive_elevation
from ems_dp.vehicle.model import air_density
from ems_dp.vehicle.params import MODE_HYBRID, Params
from ems_dp.vehicle.route import MAX_SIN_SLOPE, make_drive
from ems_dp.vehicle.validation import (
    DEMAND_AHEAD_MAX,
    MAX_TRIP_STEPS,
    check_demand,
    check_percentage,
    check_route,
)

TRIGGER_INITIAL = Trigger.INITIAL
TRIGGER_ROUTE = Trigger.ROUTE
TRIGGER_SOC_DRIFT = Trigger.SOC_DRIFT
TRIGGER_PERIODIC = Trigger.PERIODIC
TRIGGER_PARAMETER = Trigger.PARAMETER


@dataclass
class Route:
    """A validated route prediction (samples from start_step on)."""

    route_id: int
    start_step: int
    start_time: float       # s, clock time of sample start_step
    time_step: float        # s
    speed: np.ndarray       # m/s per sample
    sin_slope: np.ndarray   # - per sample
    ends_trip: bool
    stamp: float            # s, header stamp of the prediction
    trip_distance: float    # m, first sample to the trip end (0 = unknown)
    demand: Demand          # per step between samples (of the speed planned on)
    elevation: np.ndarray | None = None   # m per sample (None: the configured default)
    raw_speed: np.ndarray | None = None   # m/s as received (speed: blended, then conditioned)
    next_update_step: int = 0   # drive step of the next prediction, as the source announced it (0: none)
    trust: Trust | None = None  # how it was conditioned (None: not yet, planned on as blended)

    @property
    def end_step(self) -> int:
        """One past the last plannable step."""
        return self.start_step + self.demand.n_steps


@dataclass
class PlannerSettings:
    soc_target: float = 0.3          # -, final SOC at the end of the trip
    soc_drift: float = 0.01          # -, |measured - planned SOC| that triggers a replan
    replan_period: int = 60          # steps between periodic replans (0 = never)
    battery_timeout: float = 3.0     # s, battery state older than this: warn in diagnostics
    stale_limit: float = 10.0        # s, battery state older than this: no set-points from the old plan
    route_max_age: float = 0.0       # s, route prediction older than this is stale (0 = never)
    execution: Execution = Execution.DEMAND   # set-points decided at the measured demand, or as planned


@dataclass(frozen=True)
class SolveRequest:
    """One replan: from `step` (with the SOC measured there) to the end of `route`."""

    step: int               # absolute drive step the plan starts at
    soc: float              # -, measured SOC, clipped to the usable window
    target: float           # -, final SOC at the end of the route's horizon
    engine_on: bool         # engine running before `step` (no start cost)
    route: Route            # the route prediction it plans over (immutable once accepted)
    trigger: Trigger
    near: np.ndarray | None = None   # J per step boundary: where the optimum is expected (band search)
    last_gear: int = 0      # gear engaged before `step` (a shift costs `transmission.shift_fuel`), 0 = none


NEAR_END_TOLERANCE = 1e-3   # -, a plan this close to its target ended there (band search for its replans)
# -, SOC between the measured state and the trajectory the route's edges took the battery along beyond which
# they are evaluated again (battery.model: table; ~3 % of the resistance where it changes fastest)
BATTERY_REF_DRIFT = 0.005

# watchdog levels
FRESH, STALE_WARN, STALE_STOP = 0, 1, 2


@dataclass(frozen=True)
class RouteLimits:
    """What a planner accepts of a route: the vehicle, the time step (s) and the highest speed (m/s) of
    the LT-DP tables' speed axis (the same for every strategy, so they all accept the same routes)."""

    params: Params
    dt: float
    max_speed: float

    @classmethod
    def from_config(cls, params: Params, solver) -> "RouteLimits":
        """From solver.yaml, without building the tables."""
        return cls(params, float(solver["time_step"]), float(table_axes(solver)[1][-1]))


class PlannerCore:
    """Holds the current route, SOC and plan; decides when to replan."""

    def __init__(self, lookup: LookupDP | None, settings: PlannerSettings | None = None, planner=None,
                 controller=None, trust: TrustSettings | None = None, limits: "RouteLimits | None" = None):
        """lookup: the LT-DP (its tables also define the routes accepted). planner: another planner with
        the same `solve` (ECMS) instead of LT-DP; controller: a strategy deciding each step from the
        measured SOC and demand (A-ECMS, CD-CS): then no plans are made (see `decide`). Either of those
        runs without LT-DP tables: lookup None and `limits` (RouteLimits.from_config) instead. trust:
        solver.yaml's `prediction` settings (prediction_trust)."""
        if lookup is None and (limits is None or (planner is None and controller is None)):
            raise EmsDpError("PlannerCore without LT-DP needs another planner or a controller and RouteLimits")
        self.lookup = lookup
        self.limits = limits or RouteLimits(lookup.params, lookup.tables.dt, float(lookup.tables.speed[-1]))
        self.planner = planner or lookup
        self.controller = controller
        self._decided: tuple[int, SetPoint | None] | None = None
        self._edges = None           # (route, its LatticeEdges, the battery reference), used by solve_request only
        self._lattice = None         # (route, first step, its lattice_offsets): the route's lattice, likewise
        self._trip = (0.0, 0.0)       # m: (trip length, distance driven before the route's first sample)
        self._restart = True
        self._route_dist = np.zeros(1)   # m, from the route's first sample to each step
        self.params = self.limits.params
        self.settings = settings or PlannerSettings()
        self.executor = Executor(self.params, self.limits.dt)
        self.trust = PredictionTrust(self.limits.dt, trust)
        self.grade = GradeBias(self.params, self.limits.dt) if self.params is not None else None
        self.grade_bias = 0.0         # -, sin: the route source's grade bias, added to its slopes
        self.pace = SpeedBias(self.limits.dt)
        self.speed_bias = 0.0         # -, the route source's pace bias: its predictions re-timed by it
        self._retimed = 0.0           # the bias the blended predictions were re-timed with
        self.route: Route | None = None
        self.soc: float | None = None
        self.soc_stamp: float | None = None
        self.demand: DriverDemand | None = None
        self.plan: Plan | None = None
        self.plan_id = 0
        self.plan_route_stamp = 0.0
        self.plan_trigger = ""
        self.last_replan_step: int | None = None
        self.engine_on = False           # the engine ran in the last step decided
        self.best_effort_steps = 0       # steps decided at the most the drivetrain does (demand beyond it)
        self._route_pending = False
        self._target_pending = False

    # -- inputs ---------------------------------------------------------------------------------
    def accept_route(self, route: RouteUpdate) -> str | None:
        """Validate and take a route prediction; returns the rejection reason or None (next_update_step:
        see `route_due`)."""
        r = route
        why = check_route(r.speed, r.elevation, r.slope, float(r.time_step), self.limits.dt, float(r.start_time),
                          max_speed=self.limits.max_speed)
        if why:
            return why
        if not (math.isfinite(r.trip_distance) and r.trip_distance >= 0):
            return f"trip_remaining_distance must be finite and >= 0, got {r.trip_distance}"
        if r.start_step + len(r.speed) > MAX_TRIP_STEPS:
            return (f"start_step {r.start_step} + {len(r.speed)} samples is beyond the {MAX_TRIP_STEPS} steps a trip "
                    f"may have")
        old = self.route
        if old is not None and r.route_id == old.route_id:
            if r.stamp < old.stamp:
                return f"header stamp {r.stamp:.3f} s goes backwards (previous route prediction {old.stamp:.3f} s)"
            if r.start_time < old.start_time:
                return (f"start_time {r.start_time:.3f} s goes backwards (previous prediction started at "
                        f"{old.start_time:.3f} s)")
        speed = np.asarray(r.speed, dtype=float)
        elevation = np.asarray(r.elevation, dtype=float)
        slope = np.asarray(r.slope, dtype=float)
        try:
            drive = self._route_drive(r.route_id, speed, elevation, slope, float(r.time_step))
        except EmsDpError as exc:
            return str(exc)
        new_trip = old is not None and r.route_id != old.route_id
        if new_trip or old is None:
            self.trust.reset()
            self.executor.reset()
            self.pace.reset()
            self._retimed = 0.0
            if self.grade is not None:
                self.grade.reset()
        self.speed_bias = self.pace.bias(int(r.start_step))
        self.pace.record_route(int(r.start_step), speed)
        if abs(self.speed_bias - self._retimed) > RESTART:
            self.trust.forget_predictions()
            self._retimed = self.speed_bias
        if self.speed_bias:
            speed, slope, elevation = retime(speed, slope, elevation, self.speed_bias, float(r.time_step),
                                             self.limits.max_speed)
            drive = self._route_drive(r.route_id, speed, elevation, slope, float(r.time_step))
        if self.grade is not None:
            self.grade_bias = self.grade.bias(int(r.start_step))
            self.grade.record_route(int(r.start_step), drive.speed, drive.sin_slope,
                                    drive_elevation(drive, self.params))
            if self.grade_bias:
                slope_fixed = np.clip(drive.sin_slope + self.grade_bias, -MAX_SIN_SLOPE, MAX_SIN_SLOPE)
                drive = self._route_drive(r.route_id, speed, elevation, slope_fixed, float(r.time_step))
        blended = self.trust.blend(int(r.start_step), drive.speed, ends_trip=bool(r.ends_trip))
        if not np.array_equal(blended, drive.speed):
            drive = self._route_drive(r.route_id, blended, elevation, drive.sin_slope, float(r.time_step))
        demand = drive_demand(drive, self.params)
        self._track_trip(r.route_id, int(r.start_step), demand, float(r.trip_distance))
        if new_trip:
            # a new trip: the old plan, SOC, demand and time base mean nothing
            self.plan = None
            self.last_replan_step = None
            self.soc = None
            self.soc_stamp = None
            self.demand = None
            self._decided = None
        self.route = Route(route_id=int(r.route_id), start_step=int(r.start_step), start_time=float(r.start_time),
                           time_step=float(r.time_step), speed=drive.speed, sin_slope=drive.sin_slope,
                           ends_trip=bool(r.ends_trip), stamp=float(r.stamp), demand=demand,
                           trip_distance=float(r.trip_distance), elevation=elevation if elevation.size else None,
                           raw_speed=np.asarray(r.speed, dtype=float), next_update_step=int(r.next_update_step))
        self._route_pending = True
        return None

    def _route_drive(self, route_id: int, speed: np.ndarray, elevation: np.ndarray, slope: np.ndarray,
                     time_step: float):
        t = np.arange(speed.size) * time_step
        return make_drive(t, speed, elevation=elevation if elevation.size else None,
                          sin_slope=slope if slope.size else None, name=f"route {route_id}")

    def accept_demand(self, step: int, power: float, speed: float, stopped: bool,
                      air_density: float = 0.0, clock_step: int | None = None) -> str | None:
        """Validate and take the driver's demand for drive step `step` (W at the wheels, mean speed m/s,
        standstill, the measured air density kg/m^3 or 0 if not measured); returns the rejection reason or
        None. Steps go forward only, and not more than DEMAND_AHEAD_MAX beyond `clock_step` (the step
        the clock is in, if known)."""
        why = check_demand(power, speed, bool(stopped), air_density=air_density)
        if why:
            return why
        if not 0 <= step < MAX_TRIP_STEPS:
            return f"step {step} is beyond the {MAX_TRIP_STEPS} steps a trip may have"
        if clock_step is not None and step > clock_step + DEMAND_AHEAD_MAX:
            return f"step {step} is ahead of the clock's step {clock_step}"
        if self.demand is not None and step < self.demand.step:
            return f"step {step} goes backwards (the last demand was for step {self.demand.step})"
        self.demand = DriverDemand(step=int(step), power=float(power), speed=float(speed), stopped=bool(stopped),
                                   air_density=float(air_density))
        self.trust.record_speed(int(step), float(speed))
        self.pace.record_speed(int(step), float(speed))
        if self.grade is not None:
            self.grade.record_demand(int(step), float(power), float(speed))
        return None

    def route_due(self, step: int) -> bool:
        """Whether a prediction the current route announced for a step <= `step` has not arrived yet (a
        deterministic loop waits for it before deciding `step`)."""
        r = self.route
        return r is not None and 0 < r.next_update_step <= step

    def _conditioned(self) -> Route:
        """The current route conditioned on what was driven before its first step (once per route)."""
        r = self.route
        if r.trust is None:
            v, tr = self.trust.condition(r.start_step, r.speed, max_speed=self.limits.max_speed,
                                         ends_trip=r.ends_trip)
            if v is r.speed:
                r = dataclasses.replace(r, trust=tr)
            else:
                drive = self._route_drive(r.route_id, v, r.elevation if r.elevation is not None else np.empty(0),
                                          r.sin_slope, r.time_step)
                r = dataclasses.replace(r, speed=drive.speed, demand=drive_demand(drive, self.params), trust=tr)
            self.route = r
        return r

    def accept_soc(self, soc, stamp: float) -> str | None:
        """Validate and take a battery SOC (0..1) measured at clock time `stamp` (s)."""
        why = check_percentage(soc)
        if why:
            return why
        if self.soc_stamp is not None and stamp < self.soc_stamp:
            return f"header stamp {stamp:.3f} s is older than the previous {self.soc_stamp:.3f} s"
        self.soc = float(soc)
        self.soc_stamp = float(stamp)
        return None

    def step_at(self, stamp: float) -> int | None:
        """Drive step that begins at clock time `stamp` (s), from the route's time base."""
        r = self.route
        if r is None:
            return None
        return r.start_step + int(math.floor((stamp - r.start_time) / r.time_step + 0.5))

    def freshness(self, now: float) -> tuple[int, str]:
        """Watchdog on the inputs' header stamps against the clock `now` (s): (level, reason)."""
        st = self.settings
        if self.soc_stamp is not None:
            age = now - self.soc_stamp
            if age > st.stale_limit:
                return STALE_STOP, f"battery state stale: newest stamp is {age:.1f} s old (limit {st.stale_limit:g} s)"
        if self.route is not None and st.route_max_age > 0:
            age = now - self.route.stamp
            if age > 2 * st.route_max_age:
                return STALE_STOP, f"route prediction stale: {age:.1f} s old (limit {2 * st.route_max_age:g} s)"
            if age > st.route_max_age:
                return STALE_WARN, f"route prediction aging: {age:.1f} s old (max {st.route_max_age:g} s)"
        if self.soc_stamp is not None and now - self.soc_stamp > st.battery_timeout:
            return STALE_WARN, f"battery state late: newest stamp is {now - self.soc_stamp:.1f} s old"
        return FRESH, ""

    def update_settings(self, settings: PlannerSettings) -> None:
        """New settings, from now on; a new final-SOC target makes the next step replan (trigger parameter)
        (a controller takes it at once)."""
        if settings.soc_target != self.settings.soc_target and self.plan is not None:
            self._target_pending = True
        if self.controller is not None:
            self.controller.soc_target = settings.soc_target
        self.settings = settings

    # -- decisions --------------------------------------------------------------------------------
    def replan_trigger(self, step: int) -> Trigger | None:
        """Why a replan is due at `step` (from the SOC measured at its start), or None (always with a
        controller)."""
        if self.controller is not None:
            return None
        r = self.route
        if r is None or self.soc is None or not r.start_step <= step < r.end_step:
            return None
        if self.plan is None:
            return TRIGGER_INITIAL
        if self._route_pending:
            return TRIGGER_ROUTE
        if self._target_pending:
            return TRIGGER_PARAMETER
        i = step - self.plan.start_step
        if not 0 <= i < self.plan.n_steps:
            return TRIGGER_ROUTE
        if abs(self.soc - self.plan.soc[i]) > self.settings.soc_drift:
            return TRIGGER_SOC_DRIFT
        if self.settings.replan_period > 0 and self.last_replan_step is not None \
                and step - self.last_replan_step >= self.settings.replan_period:
            return TRIGGER_PERIODIC
        return None

    def horizon_target(self, step: int, soc: float) -> float:
        """Final-SOC target at the end of the route's horizon.

        If the route reaches the trip end, the trip's target. Otherwise the battery is spent in proportion
        to distance: target = soc - (soc - trip target) * horizon distance / remaining trip distance.
        With the trip distance unknown, the trip target applies at the horizon end (flagged by the node).
        """
        r = self.route
        tgt = self.settings.soc_target
        if r.ends_trip or r.trip_distance <= 0:
            return tgt
        i0 = step - r.start_step
        v = r.speed
        ds = 0.5 * (v[1:] + v[:-1]) * r.time_step
        passed = float(np.sum(ds[:i0]))
        horizon = float(np.sum(ds[i0:]))
        remaining = max(r.trip_distance - passed, horizon)
        if remaining <= 0:
            return tgt
        return max(tgt, soc - (soc - tgt) * horizon / remaining) if soc > tgt else tgt

    def request(self, step: int, soc: float, target: float | None = None, trigger: Trigger = Trigger.INITIAL
                ) -> "SolveRequest":
        """Everything a replan from `step` with measured `soc` needs, taken from the current state.

        target: final SOC at the route's end; default `horizon_target(step, soc)`.
        """
        soc = min(max(soc, self.params.e_min / self.params.e_cap), self.params.e_max / self.params.e_cap)
        tgt = self.horizon_target(step, soc) if target is None else target
        route = self._conditioned()
        return SolveRequest(step=step, soc=soc, target=tgt, engine_on=self.engine_running(step),
                            last_gear=self.executor.last_gear, route=route,
                            trigger=Trigger(trigger), near=self._near(step, soc, tgt))

    def _near(self, step: int, soc: float, target: float) -> np.ndarray | None:
        """The current LT-DP plan's battery energy from `step` to the route's end (J), moved to start at
        `soc` and to end shifted by the change of the target (linearly), as the band of a replan; None
        without such a plan, or if it did not end at its target (a free end: the optimum may lie anywhere)."""
        p, r = self.plan, self.route
        if p is None or p.solver != Solver.LTDP or r is None or p.start_step + p.n_steps != r.end_step:
            return None
        if abs(p.soc_final - p.soc_target_used) > NEAR_END_TOLERANCE:
            return None
        i = step - p.start_step
        e = p.soc[i:] * self.params.e_cap
        if i < 0 or e.size < 2:
            return None
        t = np.linspace(0.0, 1.0, e.size)
        cap = self.params.e_cap
        return e + (soc * cap - e[0]) * (1.0 - t) + (target - p.soc_target_used) * cap * t

    def begin_replan(self, step: int, trigger: Trigger) -> "SolveRequest":
        """The request for the replan `trigger` asks for at `step`, marked as started."""
        self.mark_solving(step)
        return self.request(step, self.soc, trigger=trigger)

    def solve_request(self, req: "SolveRequest") -> Plan:
        """Solve `req` (the plan's stats.prediction_trusted: whether its prediction was used as it is,
        see prediction_trust). Reads only `req` and the lookup DP, never this core's changing state, so a
        worker thread may run it while the core takes new inputs (one solve at a time: the DP's buffers
        are shared)."""
        plan = self._solve_request(req)
        trusted = req.route.trust is None or req.route.trust.exact
        plan.stats = dataclasses.replace(plan.stats, prediction_trusted=trusted)
        return plan

    def _solve_request(self, req: "SolveRequest") -> Plan:
        i = req.step - req.route.start_step
        demand = req.route.demand.slice(i)
        if self.planner is not self.lookup:
            return self.planner.solve(demand, req.soc, req.target, start_step=req.step, on_unreachable="nearest",
                                      engine_on=req.engine_on)
        # the route's edges once per route (the worker's cache: only the solving thread touches it); with the
        # battery over the SOC, again along the plan moved to the measured state when that is further than
        # BATTERY_REF_DRIFT from the trajectory they were evaluated along
        cached = self._edges
        if cached is None or cached[0] is not req.route or self._battery_drifted(cached, i, req.soc):
            self._edges = self._lattice = None      # the old route's edges go before the new ones are built
            self.lookup.forget()
            ref = self._battery_reference(req, demand, i)
            cached = self._edges = (req.route, self.lookup.edges(req.route.demand, ref), ref)
        # one lattice per route, through the state of its first solve: a replan starts between two of its
        # nodes and may follow the cost-to-go of the last solve (same lattice, same target) again
        if self._lattice is None or self._lattice[0] is not req.route or i < self._lattice[1]:
            shift = cached[1].shift[i:]
            self._lattice = (req.route, i, lattice_offsets(shift, req.soc * self.params.e_cap,
                                                           self.lookup.tables.energy_step))
        return self.lookup.solve(demand, req.soc, req.target, start_step=req.step, on_unreachable="nearest",
                                 engine_on=req.engine_on, near=req.near, edges=cached[1].slice(i),
                                 offsets=self._lattice[2][i - self._lattice[1]:], last_gear=req.last_gear)

    def _battery_drifted(self, cached, i: int, soc: float) -> bool:
        """Whether the measured SOC is further than BATTERY_REF_DRIFT from the trajectory the route's edges
        took the battery along (`battery.model: table`; never with the constant battery)."""
        ref = cached[2]
        return ref is not None and abs(soc * self.params.e_cap - float(ref[min(i, ref.size - 1)])) > \
            BATTERY_REF_DRIFT * self.params.e_cap

    def _battery_reference(self, req: "SolveRequest", demand, i: int) -> np.ndarray | None:
        """The battery energy (J, per step of the route) the route's edges take the battery along: the
        current plan moved to the measured state (`near`), or, with none, the plan of a cold solve along its
        own trajectory; None with the constant battery."""
        if not self.params.bat_model:
            return None
        if req.near is not None:
            e = np.asarray(req.near, float)
        else:
            e = self.lookup.solve(demand, req.soc, req.target, start_step=req.step, on_unreachable="nearest",
                                  engine_on=req.engine_on).soc * self.params.e_cap
        return np.concatenate([np.full(i, e[0]), e])

    def lattice_offsets(self, step: int) -> np.ndarray | None:
        """The route's lattice (shortest_path.lattice_offsets) from `step` to its end, as the LT-DP replans
        on it; None before the route's first solve. An exact solve of a replan on the same lattice:
        lookup.solve(..., offsets=lattice_offsets(step))."""
        lat, r = self._lattice, self.route
        if lat is None or r is None or lat[0] is not r or step - r.start_step < lat[1]:
            return None
        return lat[2][step - r.start_step - lat[1]:]

    def solve(self, step: int, soc: float, target: float | None = None) -> Plan:
        """Plan from `step` with measured `soc` to the end of the route, now (see `request`)."""
        return self.solve_request(self.request(step, soc, target))

    def is_current(self, req: "SolveRequest") -> bool:
        """Whether a finished request still belongs to the current trip (no new route id since)."""
        return self.route is not None and self.route.route_id == req.route.route_id

    def engine_running(self, step: int) -> bool:
        """Whether the engine ran in the step before `step` (its start costs fuel): as decided, or with
        planned set-points as the current plan ran it."""
        if self.settings.execution == Execution.DEMAND and self._decided is not None \
                and self._decided[0] == step - 1:
            return self.engine_on
        p = self.plan
        i = step - 1 - (p.start_step if p is not None else 0)
        return p is not None and 0 <= i < p.n_steps and bool(p.mode[i] == MODE_HYBRID)

    def mark_solving(self, step: int) -> None:
        """Record that a replan for `step` was started (clears the pending-route trigger)."""
        self._route_pending = False
        self._target_pending = False
        self.last_replan_step = step

    def install(self, plan: Plan, trigger: str, route_stamp: float) -> int:
        """Make `plan` current; returns its plan id."""
        self.plan_id += 1
        self.plan = plan
        self.plan_trigger = trigger
        self.plan_route_stamp = route_stamp
        return self.plan_id

    # -- outputs ----------------------------------------------------------------------------------
    def decide(self, step: int) -> SetPoint | None:
        """The set-point for `step` (made once per step). Execution `demand`: decided at the driver's
        demand for the step (accept_demand) against the current plan (execution.Executor), None before the
        step's demand, a SOC or a plan. Execution `plan`: the plan's own set-point (`setpoint`). A
        controller: its decision for the step's demand (the measured one, else the route's) and the
        measured SOC."""
        if self.controller is not None:
            return self._decide(step)
        if self.settings.execution == Execution.PLAN:
            return self.setpoint(step)
        if self._decided is not None and self._decided[0] == step:
            return self._decided[1]
        d = self.demand
        if self.plan is None or self.soc is None or d is None or d.step != step:
            return None
        out = self.executor.decide(self.plan, d, self.soc, self.engine_running(step), plan_id=self.plan_id,
                                   route_id=self.route.route_id if self.route else 0,
                                   trusted=self.plan.stats.prediction_trusted is not False)
        sp = out.setpoint if out is not None else None
        if sp is not None:
            self.engine_on = sp.mode == Mode.HYBRID
            self.best_effort_steps += out.best_effort
        self._decided = (step, sp)
        return sp

    def _predicted_air_density(self, step: int) -> float:
        """kg/m^3 at `step` as the route predicts it (where the demand carries no measurement); outside the
        route the configured atmosphere's at the default elevation."""
        r = self.route
        if r is not None and r.start_step <= step < r.end_step:
            return float(r.demand.air_density[step - r.start_step])
        return float(air_density(self.params.elevation_default, self.params))

    def setpoint(self, step: int) -> SetPoint | None:
        """Set-point for `step` from the current plan as planned (for the predicted demand), or None if the
        plan does not cover it. With a controller: as `decide`."""
        if self.controller is not None:
            return self._decide(step)
        p = self.plan
        if p is None or not p.start_step <= step < p.start_step + p.n_steps:
            return None
        i = step - p.start_step
        price = self.executor.price(p, i, float(p.soc[i]) * self.params.e_cap)
        return dataclasses.replace(p.setpoint(step), plan_id=self.plan_id,
                                   route_id=self.route.route_id if self.route else 0, equivalence_factor=price,
                                   decision=int(Decision.PLANNED))

    def _track_trip(self, route_id: int, start_step: int, demand: Demand, trip_distance: float) -> None:
        """Trip length and distance driven before the new route's first sample (m), for a controller's
        distance-based SOC reference; a new trip (route id) also restarts the controller. Keeps the new
        route's distance from its first sample to each step (m, `_route_dist`)."""
        dist = np.concatenate([[0.0], np.cumsum(demand.speed) * demand.dt])
        r, old = self.route, self._route_dist
        self._route_dist = dist
        if r is None or route_id != r.route_id:
            self._trip = (trip_distance or float(dist[-1]), 0.0)
            self._restart = True
            return
        total, before = self._trip
        if trip_distance > 0:
            before = total - trip_distance
        else:
            before += float(old[min(max(start_step - r.start_step, 0), old.size - 1)])
        self._trip = (total, before)

    def _decide(self, step: int) -> SetPoint | None:
        if self._decided is not None and self._decided[0] == step:
            return self._decided[1]
        r = self.route
        if r is None or self.soc is None or not r.start_step <= step < r.end_step:
            return None
        if self._restart:
            self.controller.reset(self.soc, self.settings.soc_target)
            self._restart = False
        i = step - r.start_step
        total, before = self._trip
        driven = before + float(self._route_dist[i])
        m = self.demand
        if m is not None and m.step == step:       # the driver's demand, as measured
            power, speed, stopped = m.power, m.speed, m.stopped
            rho = m.air_density if m.air_density > 0.0 else self._predicted_air_density(step)
        else:                                      # no demand input: the route's prediction of it
            d = r.demand
            power, speed, stopped = float(d.power[i]), float(d.speed[i]), bool(d.stopped[i])
            rho = float(d.air_density[i])
        sp = self.controller.decide(power, speed, stopped, self.soc, driven / total if total > 0 else 0.0,
                                    air_density=rho)
        out = None
        if sp is not None:
            gear, mode, t_ice, t_em = sp
            factor = getattr(self.controller, "factor", float("nan"))
            out = SetPoint(step=step, gear=gear, mode=Mode(mode), t_ice=t_ice, t_em=t_em, soc_predicted=self.soc,
                           plan_id=0, route_id=r.route_id, equivalence_factor=float(factor), demand_power=power,
                           decision=int(Decision.CONTROLLER))
        self._decided = (step, out)
        return out

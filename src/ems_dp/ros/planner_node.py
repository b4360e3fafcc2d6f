"""Planner node (managed / lifecycle): LT-DP replanning over the predicted route.

configure: load the vehicle + solver config, load or build the cached tables, warm the JIT.
activate:  subscribe to the route prediction, the battery state and the driver's demand; publish a
           set-point for every step (execution `demand`: decided at the step's demand against the last
           valid plan; `plan`: the planned one), the plan whenever it changes, and diagnostics.
cleanup:   drop the planner and everything configure created; a solve still running finishes unseen.
Every callback runs on the executor thread. A step's set-point is decided once the step's SOC and demand
are in; a replan it triggers is solved on one worker thread (numba releases the GIL, so set-points keep
flowing) from a snapshot of its inputs (planner_core.SolveRequest), takes effect from the next step,
and comes back as a task of the node's executor (any executor: the events executor has no guard
conditions), installed and published on the executor thread. With `deterministic` (default) the next
step's set-point waits for that replan, and a step's for the prediction its route announced for it
(RoutePrediction.next_update_step), each at most `max_wait` s: the lockstep DDS loop then makes exactly
the decisions of the in-process loop (closed_loop.run_inprocess). On a vehicle's clock (false) a
step is decided at once with the plan in place.
With `autostart` (default) the node configures and activates itself; a lifecycle manager can instead
drive the transitions through the standard lifecycle services.
"""
from __future__ import annotations

import dataclasses
import queue
import sys
import time
import traceback
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ems_dp_msgs.msg import DriverDemand, RoutePrediction, SetPoint
from ems_dp_msgs.msg import Plan as PlanMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import BatteryState

from ems_dp.contract import Execution, PlanStatus, RouteUpdate
from ems_dp.errors import EmsDpError
from ems_dp.plan import Band
from ems_dp.ros.interfaces import (
    QOS_LATCHED,
    QOS_STREAM,
    TOPIC_BATTERY,
    TOPIC_DEMAND,
    TOPIC_DIAGNOSTICS,
    TOPIC_PLAN,
    TOPIC_ROUTE,
    TOPIC_SETPOINT,
    plan_to_msg,
    qos_for,
    setpoint_to_msg,
    status,
    to_seconds,
    unmatched,
    view,
)
from ems_dp.ros.params import (
    CONFIG_PARAMS,
    choice,
    declare_config_params,
    declarer,
    float_range,
    int_range,
    load_node_config,
    min_subscribers,
    text,
)
from ems_dp.ros.runner import EXIT_FAILED, run_node
from ems_dp.runtime.planner_core import (
    FRESH,
    STALE_STOP,
    STALE_WARN,
    PlannerCore,
    PlannerSettings,
    RouteLimits,
    SolveRequest,
)
from ems_dp.runtime.prediction_trust import TrustSettings
from ems_dp.solvers.ltdp.table_cache import load_or_build
from ems_dp.solvers.strategies import CONTROLLERS, make_strategy
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.validation import check_soc_target

CONFIGURE_PARAMS = (*CONFIG_PARAMS, "cache_dir", "preallocate_steps", "strategy", "execution")
EXECUTIONS = tuple(e.value for e in Execution)
# the strategies an onboard planner can run (the standard DP takes seconds to minutes per solve: offline only)
NODE_STRATEGIES = ("ltdp", "ecms", "aecms", "cdcs")
SLOW_SOLVE = 10.0      # s (wall) a replan may run before the diagnostics warn (LT-DP: ~1.5 s on the 2 h drive)
LIVE_SETTINGS = ("soc_target", "soc_drift_threshold", "replan_period_steps", "battery_timeout", "stale_limit",
                 "route_max_age")


class PlannerNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("ems_planner", **kwargs)
        dp = declarer(self)
        # read at configure: changed only while unconfigured (refused otherwise, with the reason)
        declare_config_params(dp, read_only=False)
        dp("cache_dir", "", text("table cache directory ('' = $EMS_DP_CACHE_DIR or ~/.cache/ems_dp/tables)"))
        dp("preallocate_steps", 2000, int_range("route steps whose solver memory is reserved at configure", 0, 1000000))
        dp("strategy", "ltdp", text("energy management strategy: ltdp, ecms (plans, replanned); aecms, cdcs "
                                    "(a decision per step, no plans)", NODE_STRATEGIES))
        dp("execution", "demand", text("set-points decided at the driver's measured demand against the plan, or "
                                       "the planned ones (no demand input needed)", EXECUTIONS))
        # live: take effect at once (a new soc_target replans at the next step, trigger "parameter")
        dp("soc_target", 0.3, float_range("final SOC at the end of the trip", 0.0, 1.0))
        dp("soc_drift_threshold", 0.01, float_range("|measured - planned SOC| that triggers a replan", 0.0, 1.0))
        dp("replan_period_steps", 60, int_range("steps between periodic replans, 0 = off", 0, 1000000))
        dp("battery_timeout", 3.0, float_range("s; battery state older than this is reported late", 0.0, 3600.0))
        dp("stale_limit", 10.0,
           float_range("s; battery state older than this stops set-points from the old plan", 0.0, 3600.0))
        dp("route_max_age", 0.0, float_range("s; route prediction older than this is stale (0 = never)", 0.0, 1e7))
        dp("diagnostics_period", 1.0, float_range("s between diagnostics", 0.05, 60.0))
        dp("deterministic", True, text("wait for a triggered replan before the next step's set-point and for an "
                                       "announced prediction before its step (a lockstep simulation); false: "
                                       "decide at once with the plan in place (a vehicle's clock)"))
        dp("max_wait", 2.0, float_range("s (wall) a deterministic planner waits for a replan or an announced "
                                        "prediction before deciding without it", 0.0, 60.0))
        dp("min_subscribers", 0, min_subscribers("before the drive's first set-point (step 0), ems/setpoint (the "
                                                 "powertrain and a recorder: 2)"))
        dp("autostart", True, text("configure + activate at start (false: a lifecycle manager does)", read_only=True))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.core: PlannerCore | None = None
        self._strategy = ""
        self._execution = ""
        self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ltdp")
        self._results: queue.SimpleQueue = queue.SimpleQueue()
        self._config_id = 0        # bumped at cleanup: results of an older configuration are dropped
        self._solving: SolveRequest | None = None
        self._solving_since = 0.0  # monotonic s the running solve started at
        self._active = False
        self._matched = False      # ems/setpoint has its min_subscribers (checked before the first set-point)
        self._pub_sp = self._pub_plan = self._pub_diag = None
        self._plan_msg: PlanMsg | None = None     # the current plan, until it is published while active
        self._reset_counters()

    def _reset_counters(self) -> None:
        self._waiting_step: int | None = None      # the step whose set-point is owed
        self._waiting_since = 0.0                  # monotonic s since it is owed
        self._route_wait_since: float | None = None    # monotonic s since an announced route is due
        self._decided_step: int | None = None
        self._soc_step: int | None = None          # the step the newest SOC was measured at
        self._late = {"replan": 0, "route": 0}     # set-points decided after max_wait without them
        self._last_step: int | None = None
        self._solve_times: list[float] = []
        self._replans = 0
        self._band = {Band.USED: 0, Band.FALLBACK: 0}     # replans searched in a band / repeated on the lattice
        self._reused = 0                            # replans that followed the kept cost-to-go
        self._dropped = 0
        self._rejected = {"route": 0, "battery_state": 0, "driver_demand": 0}
        self._last_rejection = ""
        self._rejection_time = -1e18
        self._last_error = ""
        self._stale = (FRESH, "")
        self._last_batt_wall = None
        self._subs = []
        self._timer = None
        self._wait_timer = None

    def _settings(self) -> PlannerSettings:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        return PlannerSettings(soc_target=gp("soc_target"), soc_drift=gp("soc_drift_threshold"),
                               replan_period=gp("replan_period_steps"), battery_timeout=gp("battery_timeout"),
                               stale_limit=gp("stale_limit"), route_max_age=gp("route_max_age"),
                               execution=Execution(self._execution or "demand"))

    def _check_parameters(self, params) -> SetParametersResult:
        """Refuse a change of what configure read while configured (the ranges rclpy checks itself)."""
        late = [p.name for p in params if p.name in CONFIGURE_PARAMS]
        if late and self.core is not None:
            return SetParametersResult(successful=False, reason=(
                f"{', '.join(late)}: read at configure; deactivate and clean up the node first"))
        for p in params:
            if p.name == "soc_target" and self.core is not None and self.core.params is not None:
                why = check_soc_target(self.core.params, p.value)
                if why:
                    return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params) -> None:
        names = {p.name for p in params}
        if self.core is not None and names & set(LIVE_SETTINGS):
            self.core.update_settings(self._settings())
        if "diagnostics_period" in names and self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = self._diagnostics_timer()

    def _diagnostics_timer(self):
        # wall-clock timer: with use_sim_time a lockstep simulation runs the sim clock at ~200x
        return self.create_timer(self.get_parameter("diagnostics_period").value, self._diagnostics,
                                 clock=Clock(clock_type=ClockType.STEADY_TIME))

    # -- lifecycle ---------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        try:
            strategy = choice(self, "strategy", NODE_STRATEGIES)
            self._execution = choice(self, "execution", EXECUTIONS)
            vehicle, solver = load_node_config(self)
            params = build_params(vehicle)
            why = check_soc_target(params, gp("soc_target"))
            if why:
                raise EmsDpError(f"{why} ({vehicle.source})")
            t0 = time.perf_counter()
            lookup = planner = controller = None
            if strategy == "ltdp":      # (the other strategies need no tables)
                tables = load_or_build(vehicle, solver, params, cache_dir=gp("cache_dir") or None,
                                       log=lambda m: self.get_logger().info(m))
                lookup = make_strategy("ltdp", params, solver, tables)
                lookup.warm_up(gp("preallocate_steps"))
            trust = TrustSettings.from_config(solver)
            if strategy == "ecms":
                planner = make_strategy(strategy, params, solver)
                planner.warm_up()
            elif strategy in CONTROLLERS:
                controller = make_strategy(strategy, params, solver)
                controller.decide(1e3, 10.0, False, 0.5, 0.0, air_density=params.eng_rho_ref)     # JIT
            self.get_logger().info(f"strategy {strategy}: {'tables ready and ' if lookup else ''}JIT warm in "
                                   f"{time.perf_counter() - t0:.1f} s")
        except EmsDpError as exc:
            self.get_logger().error(f"cannot configure: {exc}")
            return TransitionCallbackReturn.FAILURE
        except Exception:  # noqa: BLE001 - a bug: say what it is instead of rclpy's bare "configure failed"
            self.get_logger().error(f"cannot configure:\n{traceback.format_exc()}")
            return TransitionCallbackReturn.FAILURE
        self.core = PlannerCore(lookup, self._settings(), planner=planner, controller=controller, trust=trust,
                                limits=RouteLimits.from_config(params, solver))
        self.core.executor.warm_up()
        self._strategy = strategy
        self._reset_counters()
        self._pub_sp = self.create_lifecycle_publisher(SetPoint, TOPIC_SETPOINT, qos_for(TOPIC_SETPOINT))
        self._pub_plan = self.create_lifecycle_publisher(PlanMsg, TOPIC_PLAN, QOS_LATCHED)
        self._pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._subs = [self.create_subscription(RoutePrediction, TOPIC_ROUTE, self._on_route, QOS_LATCHED),
                      self.create_subscription(BatteryState, TOPIC_BATTERY, self._on_battery, QOS_STREAM),
                      self.create_subscription(DriverDemand, TOPIC_DEMAND, self._on_demand, QOS_STREAM)]
        self._timer = self._diagnostics_timer()
        # a step owed while waiting (deterministic) is decided when max_wait runs out
        self._wait_timer = self.create_timer(0.01, self._try_decide, clock=Clock(clock_type=ClockType.STEADY_TIME))
        rc = super().on_activate(state)
        self._active = True
        if self._plan_msg is not None:      # made while inactive
            self._pub_plan.publish(self._plan_msg)
            self._plan_msg = None
        return rc

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        for s in self._subs:
            self.destroy_subscription(s)
        self._subs = []
        for t in (self._timer, self._wait_timer):
            if t:
                self.destroy_timer(t)
        self._timer = self._wait_timer = None
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._config_id += 1         # a solve still running belongs to this configuration: drop it
        self._solving = None
        self._plan_msg = None
        for pub in (self._pub_sp, self._pub_plan, self._pub_diag):
            if pub is not None:
                self.destroy_publisher(pub)
        self._pub_sp = self._pub_plan = self._pub_diag = None
        self.core = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._config_id += 1
        return TransitionCallbackReturn.SUCCESS

    def close(self) -> None:
        """Stop the solve worker (a running solve completes first); called by the runner at exit."""
        self._config_id += 1
        self._worker.shutdown(wait=True, cancel_futures=True)

    # -- callbacks ---------------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _future_stamp(self, stamp: float) -> str | None:
        """Why a header stamp (s) lies too far ahead of the clock (more than stale_limit), or None. A sim
        clock reads 0 until its first /clock message: nothing is ahead of it then."""
        now = self._now()
        if now > 0 and stamp - now > self.core.settings.stale_limit:
            return f"header stamp lies {stamp - now:.1f} s in the future"
        return None

    def _reject(self, what: str, why: str) -> None:
        self._rejected[what] += 1
        self._last_rejection = f"{what}: {why}"
        self._rejection_time = time.monotonic()
        self.get_logger().warn(f"rejected {what}: {why}", throttle_duration_sec=5.0)

    def _on_route(self, m: RoutePrediction) -> None:
        why = self._future_stamp(to_seconds(m.header.stamp))     # (one would make every later one "go backwards")
        if why:
            self._reject("route", why)
            return
        if self.core.route is not None and m.route_id != self.core.route.route_id:
            self._decided_step = self._soc_step = self._waiting_step = None     # a new trip counts from 0
        why = self.core.accept_route(RouteUpdate(
            m.route_id, m.start_step, m.start_time, m.time_step, view(m.speed), view(m.elevation), view(m.slope),
            m.ends_trip, to_seconds(m.header.stamp), m.trip_remaining_distance, int(m.next_update_step)))
        if why:
            self._reject("route", why)
            return
        self.get_logger().info(f"route {m.route_id}: {len(m.speed)} samples from step {m.start_step}")
        self._try_decide()

    def _on_battery(self, m: BatteryState) -> None:
        core = self.core
        stamp = to_seconds(m.header.stamp)
        now = self._now()
        age = now - stamp
        limit = core.settings.stale_limit
        if age > limit:
            self._reject("battery_state", f"header stamp is {age:.1f} s older than the clock "
                                          f"(stale_limit {limit:g} s)")
            return
        why = self._future_stamp(stamp)
        if why:
            self._reject("battery_state", why)
            return
        why = core.accept_soc(m.percentage, stamp)
        if why:
            self._reject("battery_state", why)
            return
        self._last_batt_wall = time.monotonic()
        self._stale = core.freshness(now)
        self._soc_step = core.step_at(stamp)
        self._try_decide()

    def _on_demand(self, m: DriverDemand) -> None:
        core = self.core
        if core.route is not None and m.route_id != core.route.route_id:
            self._reject("driver_demand", f"route_id {m.route_id} is not the route's {core.route.route_id}")
            return
        now = self._now()
        clock_step = core.step_at(now) if now > 0 else None    # (a sim clock reads 0 until its first /clock)
        why = core.accept_demand(int(m.step), m.wheel_power, m.speed, bool(m.stopped), m.air_density, clock_step)
        if why:
            self._reject("driver_demand", why)
            return
        self._try_decide()

    def _owed_step(self) -> int | None:
        """The step whose set-point is due: the newest one with its SOC (and, deciding at the measured
        demand, its demand) in, not yet decided."""
        core = self.core
        k = self._soc_step
        if k is None:
            return None
        needs_demand = core.settings.execution == Execution.DEMAND
        if needs_demand and (core.demand is None or core.demand.step != k):
            return None
        return None if k == self._decided_step else k

    def _try_decide(self) -> None:
        """Decide the owed step if everything it waits for is in (see the module doc)."""
        core = self.core
        if core is None or not self._active:
            return
        k = self._owed_step()
        if k is None or core.plan is None or (self._solving is not None and self._solving.step < k):
            self._collect_results()     # the decision may wait for it (else it waits for the set-point)
        if k is None:
            return
        # before the drive's first set-point only (the powertrain re-sends its first inputs until one comes):
        # a planner (re)started during a drive decides at once, as every step it owes runs on the fallback
        if not self._matched and k == 0:
            if unmatched((self._pub_sp,), self.get_parameter("min_subscribers").value):
                return
        self._matched = True
        if self._waiting_step != k:
            self._waiting_step, self._waiting_since = k, time.monotonic()
        late = time.monotonic() - self._waiting_since > self.get_parameter("max_wait").value
        wait = self.get_parameter("deterministic").value and not late
        if self._solving is not None and self._solving.step < k and (wait or core.plan is None):
            return      # the replan an earlier step triggered takes effect here
        if core.route_due(k):
            # waited for since the announced step was first due, not per step: a powertrain that moves on
            # after its own timeout (shorter than max_wait) would otherwise keep the wait from ever ending
            # once the announced prediction was lost (refused, dropped)
            if self._route_wait_since is None:
                self._route_wait_since = time.monotonic()
            if self.get_parameter("deterministic").value and \
                    time.monotonic() - self._route_wait_since <= self.get_parameter("max_wait").value:
                return
            self._late["route"] += 1
        else:
            self._route_wait_since = None
        if self._solving is not None and self._solving.step < k:
            self._late["replan"] += 1
        if core.plan is None and core.controller is None:
            if self._solving is None:       # the trip's first plan: the step waits for it
                self._start_replan(k)
            return
        self._last_step = k
        self._decided_step = k
        self._waiting_step = None
        self._publish_setpoint(k)
        self._collect_results()
        if self._solving is None:
            self._start_replan(k)

    def _start_replan(self, step: int) -> None:
        trigger = self.core.replan_trigger(step)
        if trigger:
            self._solving = self.core.begin_replan(step, trigger)
            self._solving_since = time.monotonic()
            self._worker.submit(self._solve, self.core, self._solving, self._config_id)

    def _solve(self, core: PlannerCore, req: SolveRequest, config_id: int) -> None:
        """Worker thread: solve, then hand the result to the executor thread (never publishes)."""
        c0 = time.thread_time()
        try:
            plan, error = core.solve_request(req), None
            plan.stats = dataclasses.replace(plan.stats, solve_cpu_s=time.thread_time() - c0)
        except Exception as exc:  # noqa: BLE001 - reported on the executor thread, the last plan stays
            plan, error = None, exc
        self._results.put((config_id, req, plan, error))
        executor = self.executor
        try:
            if executor is not None:
                executor.create_task(self._on_result)
        except Exception:  # noqa: BLE001 - the executor is shutting down: nobody waits for the result
            pass

    def _on_result(self) -> None:
        """Executor thread (the task a finished solve creates): install what finished, then decide."""
        self._collect_results()
        self._try_decide()

    def _collect_results(self) -> None:
        """Executor thread: install and publish the solves that finished, if they still apply. Every
        decision collects them, so a result never waits on its task alone: a task created from the solve
        thread that the executor ran late, or never, would leave the planner deciding nothing more
        (suspected in a chaos run in CI, whose restarted planner never planned; not reproduced). First where
        the decision may wait for one (no plan yet, or a replan an earlier step triggered), else after its
        set-point is out: installing and publishing a plan takes milliseconds, a step's slot in real time at
        200 steps/s five."""
        while True:
            try:
                config_id, req, plan, error = self._results.get_nowait()
            except queue.Empty:
                break
            if config_id != self._config_id or self.core is None:
                self._dropped += 1
                self.get_logger().info(f"dropped a finished replan ({req.trigger}) of a cleaned-up configuration")
                continue
            self._solving = None
            if error is not None:
                self._last_error = str(error)
                self.get_logger().error(f"replan failed ({req.trigger}): {error}")
                continue
            self._last_error = ""
            if not self.core.is_current(req):
                self._dropped += 1
                continue      # a new trip arrived while solving: this plan belongs to the old one
            self._install(plan, req)

    def _install(self, plan, req: SolveRequest) -> None:
        core = self.core
        plan_id = core.install(plan, req.trigger, req.route.stamp)
        self._solve_times.append(plan.solve_seconds)
        self._replans += 1
        band = plan.stats.band or Band.OFF
        if band != Band.OFF:
            self._band[band] += 1
        self._reused += bool(plan.stats.reused_cost_to_go)
        msg = plan_to_msg(plan, plan_id, core.route.route_id, req.trigger, time.time(), req.route.stamp,
                          core.executor.path_prices(plan))
        if self._active:
            self._pub_plan.publish(msg)
            self._plan_msg = None
        else:
            self._plan_msg = msg      # published at activation
        self.get_logger().info(f"plan {plan_id} ({req.trigger}) from step {plan.start_step}: "
                               f"{plan.n_steps} steps in {plan.solve_seconds * 1e3:.0f} ms "
                               f"(cpu {(plan.stats.solve_cpu_s or 0.0) * 1e3:.0f} ms, "
                               f"sweep {(plan.stats.sweep_s or 0.0) * 1e3:.0f} ms), "
                               f"fuel {plan.fuel_total * 1e3:.1f} g, status {plan.status}")

    def _publish_setpoint(self, step: int) -> None:
        if self._stale[0] >= STALE_STOP:
            return      # inputs too old: no set-points from an outdated plan
        sp = self.core.decide(step)
        if sp is None:
            return
        r = self.core.route
        self._pub_sp.publish(setpoint_to_msg(sp, r.start_time + (step - r.start_step) * r.time_step))

    def _diagnostics(self) -> None:
        core = self.core
        if core is None:
            return
        self._stale = core.freshness(self._now())
        quiet = time.monotonic() - self._last_batt_wall if self._last_batt_wall is not None else 0.0
        if self._stale[0] == FRESH and quiet > core.settings.battery_timeout:
            self._stale = (STALE_WARN, f"no battery state received for {quiet:.1f} s")
        st = self._solve_times
        plan = core.plan
        solving_for = time.monotonic() - self._solving_since if self._solving is not None else 0.0
        age = (self._last_step - plan.start_step) if (plan is not None and self._last_step is not None) else -1
        values = {"strategy": self._strategy, "execution": self._execution, "plan_id": core.plan_id,
                  "replans": self._replans, "best_effort_steps": core.best_effort_steps,
                  "late_for_replan": self._late["replan"], "late_for_route": self._late["route"],
                  "rejected_driver_demand": self._rejected["driver_demand"],
                  "prediction_trust": (f"alpha {core.route.trust.alpha:.2f} beta {core.route.trust.beta:.2f}"
                                       if core.route is not None and core.route.trust is not None else "none"),
                  "grade_bias": f"{core.grade_bias:.4f}", "speed_bias": f"{core.speed_bias:.4f}",
                  "band_searches": self._band[Band.USED], "band_fallbacks": self._band[Band.FALLBACK],
                  "cost_to_go_reused": self._reused,
                  "solving": self._solving is not None, "solving_for_s": f"{solving_for:.1f}",
                  "solve_time_last": f"{st[-1]:.4f}" if st else "nan",
                  "solve_time_p50": f"{np.percentile(st, 50):.4f}" if st else "nan",
                  "solve_time_p99": f"{np.percentile(st, 99):.4f}" if st else "nan",
                  "plan_age_steps": age, "current_step": self._last_step,
                  "rejected_route": self._rejected["route"],
                  "rejected_battery_state": self._rejected["battery_state"],
                  "last_rejection": self._last_rejection, "last_error": self._last_error,
                  "plan_status": plan.status if plan else "none",
                  "plan_message": plan.message if plan else "", "inputs": self._stale[1] or "fresh"}
        recent = time.monotonic() - self._rejection_time < 5.0
        if self._stale[0] >= STALE_STOP:
            level, text = DiagnosticStatus.ERROR, f"{self._stale[1]}: set-points stopped"
        elif self._last_error:
            level, text = DiagnosticStatus.ERROR, f"replan failed: {self._last_error}"
        elif solving_for > SLOW_SOLVE:
            level, text = DiagnosticStatus.WARN, f"replan ({self._solving.trigger}) running for {solving_for:.0f} s"
        elif recent:
            level, text = DiagnosticStatus.WARN, f"rejected {self._last_rejection}"
        elif self._stale[0] == STALE_WARN:
            level, text = DiagnosticStatus.WARN, self._stale[1]
        elif plan is None:
            level, text = DiagnosticStatus.WARN, "no plan yet (waiting for route and battery state)"
        elif plan.status != PlanStatus.OK:
            level, text = DiagnosticStatus.WARN, f"plan {plan.status}: {plan.message}"
        else:
            level, text = DiagnosticStatus.OK, "planning"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status("ems_dp: planner", level, text, values)]
        self._pub_diag.publish(arr)


def _autostart(node: PlannerNode) -> int | None:
    """Configure and activate unless `autostart` is false (then a lifecycle manager does)."""
    if not node.get_parameter("autostart").value:
        return None
    if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
        node.get_logger().error("configure failed")
        return EXIT_FAILED
    node.trigger_activate()
    return None


def main(args=None) -> int:
    return run_node(PlannerNode, "ems_planner", args, start=_autostart)


if __name__ == "__main__":
    sys.exit(main())

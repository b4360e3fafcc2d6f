"""Planner node (managed / lifecycle): LT-DP replanning over the predicted route.

configure: load the vehicle + solver config, load or build the cached tables, warm the JIT.
activate:  subscribe to the route prediction and the battery state; publish a set-point for every step
           (from the last valid plan), the plan whenever it changes, and diagnostics.
Replans run in a worker thread (numba releases the GIL), so set-points keep flowing during a solve.
With `autostart` (default) the node configures and activates itself; a lifecycle manager can instead
drive the transitions through the standard lifecycle services.
"""
from __future__ import annotations

import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import rclpy
import rclpy.executors
import rclpy.exceptions
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ems_dp_msgs.msg import Plan as PlanMsg
from ems_dp_msgs.msg import RoutePrediction, SetPoint
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import BatteryState

from ..config import PRESETS, load_solver_config, load_vehicle_config
from ..errors import EmsDpError
from ..model import build_params
from ..planner_core import PlannerCore, PlannerSettings
from ..shortest_path import LookupDP
from ..tables import load_or_build
from .interfaces import (QOS_LATCHED, QOS_STREAM, TOPIC_BATTERY, TOPIC_DIAGNOSTICS, TOPIC_PLAN,
                         TOPIC_ROUTE, TOPIC_SETPOINT, plan_to_msg, setpoint_to_msg, status, to_seconds,
                         view)


def _float(desc, lo, hi):
    return ParameterDescriptor(description=desc,
                               floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


def _int(desc, lo, hi):
    return ParameterDescriptor(description=desc, integer_range=[IntegerRange(from_value=lo, to_value=hi)])


class PlannerNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("ems_planner", **kwargs)
        self.declare_parameter("vehicle_config", "", ParameterDescriptor(description="vehicle YAML ('' = shipped)"))
        self.declare_parameter("physics_preset", "physical", ParameterDescriptor(
            description=f"physics preset on top of the vehicle YAML: {' | '.join(PRESETS)}"))
        self.declare_parameter("solver_config", "", ParameterDescriptor(description="solver YAML ('' = shipped)"))
        self.declare_parameter("cache_dir", "", ParameterDescriptor(description="table cache dir ('' = default)"))
        self.declare_parameter("soc_target", 0.3, _float("final SOC at the end of the trip", 0.0, 1.0))
        self.declare_parameter("soc_drift_threshold", 0.01,
                               _float("|measured - planned SOC| that triggers a replan", 0.0, 1.0))
        self.declare_parameter("replan_period_steps", 60, _int("steps between periodic replans, 0 = off", 0, 1000000))
        self.declare_parameter("battery_timeout", 3.0,
                               _float("s; battery state older than this is reported late", 0.0, 3600.0))
        self.declare_parameter("stale_limit", 10.0,
                               _float("s; battery state older than this stops set-points from the old plan", 0.0, 3600.0))
        self.declare_parameter("route_max_age", 0.0,
                               _float("s; route prediction older than this is stale (0 = never)", 0.0, 1e7))
        self.declare_parameter("preallocate_steps", 2000,
                               _int("route steps whose solver memory is reserved at configure", 0, 1000000))
        self.declare_parameter("diagnostics_period", 1.0, _float("s between diagnostics", 0.05, 60.0))
        self.declare_parameter("autostart", True, ParameterDescriptor(description="configure + activate at start"))
        self.core: PlannerCore | None = None
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ltdp")
        self._solving = False
        self._waiting_step: int | None = None
        self._last_step: int | None = None
        self._solve_times: list[float] = []
        self._replans = 0
        self._rejected = {"route": 0, "battery_state": 0}
        self._last_rejection = ""
        self._rejection_time = -1e18
        self._last_error = ""
        self._stale = (0, "")
        self._last_batt_wall = None
        self._subs = []
        self._timer = None

    # -- lifecycle ---------------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        try:
            vehicle = load_vehicle_config(gp("vehicle_config") or None, gp("physics_preset"))
            solver = load_solver_config(gp("solver_config") or None)
            params = build_params(vehicle)
            t0 = time.perf_counter()
            tables = load_or_build(vehicle, solver, params, cache_dir=gp("cache_dir") or None,
                                   log=lambda m: self.get_logger().info(m))
            lookup = LookupDP.from_config(tables, params, solver)
            lookup.warm_up(gp("preallocate_steps"))
            self.get_logger().info(f"tables ready and JIT warm in {time.perf_counter() - t0:.1f} s")
        except EmsDpError as exc:
            self.get_logger().error(f"cannot configure: {exc}")
            return TransitionCallbackReturn.FAILURE
        self.core = PlannerCore(lookup, PlannerSettings(soc_target=gp("soc_target"),
                                                        soc_drift=gp("soc_drift_threshold"),
                                                        replan_period=gp("replan_period_steps"),
                                                        battery_timeout=gp("battery_timeout"),
                                                        stale_limit=gp("stale_limit"),
                                                        route_max_age=gp("route_max_age")))
        self._pub_sp = self.create_lifecycle_publisher(SetPoint, TOPIC_SETPOINT, QOS_STREAM)
        self._pub_plan = self.create_lifecycle_publisher(PlanMsg, TOPIC_PLAN, QOS_LATCHED)
        self._pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._subs = [self.create_subscription(RoutePrediction, TOPIC_ROUTE, self._on_route, QOS_LATCHED),
                      self.create_subscription(BatteryState, TOPIC_BATTERY, self._on_battery, QOS_STREAM)]
        # wall-clock timer: with use_sim_time a lockstep simulation runs the sim clock at ~200x
        self._timer = self.create_timer(self.get_parameter("diagnostics_period").value, self._diagnostics,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        for s in self._subs:
            self.destroy_subscription(s)
        self._subs = []
        if self._timer:
            self.destroy_timer(self._timer)
            self._timer = None
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.destroy_publisher(self._pub_sp)
        self.destroy_publisher(self._pub_plan)
        self.core = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._pool.shutdown(wait=False, cancel_futures=True)
        return TransitionCallbackReturn.SUCCESS

    # -- callbacks ---------------------------------------------------------------------------------
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _reject(self, what: str, why: str) -> None:
        self._rejected[what] += 1
        self._last_rejection = f"{what}: {why}"
        self._rejection_time = time.monotonic()
        self.get_logger().warn(f"rejected {what}: {why}", throttle_duration_sec=5.0)

    def _on_route(self, m: RoutePrediction) -> None:
        with self._lock:
            why = self.core.accept_route(m.route_id, m.start_step, m.start_time, m.time_step, view(m.speed),
                                         view(m.elevation), view(m.slope), m.ends_trip, to_seconds(m.header.stamp),
                                         m.trip_remaining_distance)
        if why:
            self._reject("route", why)
        else:
            self.get_logger().info(f"route {m.route_id}: {len(m.speed)} samples from step {m.start_step}")

    def _on_battery(self, m: BatteryState) -> None:
        stamp = to_seconds(m.header.stamp)
        now = self._now()
        age = now - stamp
        with self._lock:
            limit = self.core.settings.stale_limit
            if age > limit:
                self._reject("battery_state", f"header stamp is {age:.1f} s older than the clock "
                                              f"(stale_limit {limit:g} s)")
                return
            if now > 0 and age < -limit:   # (a sim clock reads 0 until its first /clock message)
                self._reject("battery_state", f"header stamp lies {-age:.1f} s in the future")
                return
            why = self.core.accept_soc(m.percentage, stamp)
            if why:
                self._reject("battery_state", why)
                return
            self._last_batt_wall = time.monotonic()
            self._stale = self.core.freshness(now)
            step = self.core.step_at(stamp)
            if step is None:
                return
            self._last_step = step
            self._publish_setpoint(step)
            trigger = self.core.replan_trigger(step)
            if not trigger or self._solving:
                return
            self._solving = True
            self.core.mark_solving(step)
            route_stamp = self.core.route.stamp
            route_id = self.core.route.route_id
            soc = self.core.soc
        # outside the lock: a solve that is already done runs its callback right here
        fut = self._pool.submit(self._solve, step, soc)
        fut.add_done_callback(lambda f, tr=trigger, rs=route_stamp, ri=route_id: self._on_solved(f, tr, rs, ri))

    def _solve(self, step: int, soc: float):
        c0 = time.thread_time()
        plan = self.core.solve(step, soc)
        plan.stats["solve_cpu_s"] = time.thread_time() - c0
        return plan

    def _publish_setpoint(self, step: int) -> None:
        if self._stale[0] >= 2:
            return      # inputs too old: no set-points from an outdated plan
        sp = self.core.setpoint(step)
        if sp is None:
            self._waiting_step = step
            return
        r = self.core.route
        self._pub_sp.publish(setpoint_to_msg(sp, r.start_time + (step - r.start_step) * r.time_step))
        self._waiting_step = None

    def _on_solved(self, fut, trigger: str, route_stamp: float, route_id: int) -> None:
        # runs in the worker thread
        try:
            plan = fut.result()
        except Exception as exc:  # a failed solve keeps the last plan; say so
            with self._lock:
                self._solving = False
                self._last_error = str(exc)
            self.get_logger().error(f"replan failed ({trigger}): {exc}")
            return
        with self._lock:
            self._solving = False
            self._last_error = ""
            if self.core.route is None or self.core.route.route_id != route_id:
                return      # a new trip arrived while solving: this plan belongs to the old one
            plan_id = self.core.install(plan, trigger, route_stamp)
            self._solve_times.append(plan.solve_seconds)
            self._replans += 1
            msg = plan_to_msg(plan, plan_id, self.core.route.route_id, trigger, time.time(), route_stamp)
            self._pub_plan.publish(msg)
            if self._waiting_step is not None:
                self._publish_setpoint(self._waiting_step)
        self.get_logger().info(f"plan {plan_id} ({trigger}) from step {plan.start_step}: "
                               f"{plan.n_steps} steps in {plan.solve_seconds * 1e3:.0f} ms "
                               f"(cpu {plan.stats.get('solve_cpu_s', 0) * 1e3:.0f} ms, sweep {plan.stats.get('sweep_s', 0) * 1e3:.0f} ms), "
                               f"fuel {plan.fuel_total * 1e3:.1f} g, status {plan.status}")

    def _diagnostics(self) -> None:
        with self._lock:
            core = self.core
            if core is None:
                return
            self._stale = core.freshness(self._now())
            quiet = time.monotonic() - self._last_batt_wall if self._last_batt_wall is not None else 0.0
            if self._stale[0] == 0 and quiet > core.settings.battery_timeout:
                self._stale = (1, f"no battery state received for {quiet:.1f} s")
            st = self._solve_times
            plan = core.plan
            age = (self._last_step - plan.start_step) if (plan is not None and self._last_step is not None) else -1
            values = {"plan_id": core.plan_id, "replans": self._replans, "solving": self._solving,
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
            if self._stale[0] >= 2:
                level, text = DiagnosticStatus.ERROR, f"{self._stale[1]}: set-points stopped"
            elif self._last_error:
                level, text = DiagnosticStatus.ERROR, f"replan failed: {self._last_error}"
            elif recent:
                level, text = DiagnosticStatus.WARN, f"rejected {self._last_rejection}"
            elif self._stale[0] == 1:
                level, text = DiagnosticStatus.WARN, self._stale[1]
            elif plan is None:
                level, text = DiagnosticStatus.WARN, "no plan yet (waiting for route and battery state)"
            elif plan.status != "ok":
                level, text = DiagnosticStatus.WARN, f"plan {plan.status}: {plan.message}"
            else:
                level, text = DiagnosticStatus.OK, "planning"
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status("ems_dp: planner", level, text, values)]
        self._pub_diag.publish(arr)


def main(args=None) -> int:
    rclpy.init(args=args if args is not None else sys.argv)
    try:
        node = PlannerNode()
    except (rclpy.exceptions.InvalidParameterValueException, rclpy.exceptions.ParameterException) as exc:
        print(f"ems_planner: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    if node.get_parameter("autostart").value:
        if node.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            node.get_logger().error("configure failed")
            node.destroy_node()
            rclpy.try_shutdown()
            return 1
        node.trigger_activate()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node._pool.shutdown(wait=False, cancel_futures=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

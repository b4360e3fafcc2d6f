"""Test helper, run in its own process with the ROS environment: deactivates and cleans up the planner
node while a replan is being solved, and reports (JSON) what happened: exceptions, messages published
after the cleanup, what became of the solve, and whether the node plans again once reconfigured.

The solve is held on an event, not a sleep, so that the cleanup happens while it runs, every time.
"""
import json
import sys
import threading
import time

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ems_dp_msgs.msg import DriverDemand, Plan, RoutePrediction, SetPoint
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState

from ems_dp.contract import TOPIC_DIAGNOSTICS, TOPIC_PLAN, TOPIC_SETPOINT
from ems_dp.ros import planner_node
from ems_dp.ros.interfaces import QOS_LATCHED, QOS_STREAM, f64
from ems_dp.ros.planner_node import PlannerNode
from ems_dp.ros.runner import make_executor
from ems_dp.vehicle.route import load_drive


def route_msg(drive, route_id):
    m = RoutePrediction()
    m.route_id = route_id
    m.time_step = drive.dt
    m.speed = f64(drive.speed)
    m.slope = f64(drive.sin_slope)
    m.ends_trip = True
    return m


def battery_msg(t, soc):
    b = BatteryState()
    b.header.stamp = Time(sec=int(t), nanosec=0)
    b.percentage = float(soc)
    return b


def demand_msg(step, route_id=1):
    d = DriverDemand()
    d.header.stamp = Time(sec=int(step), nanosec=0)
    d.route_id, d.step, d.wheel_power, d.speed = route_id, step, 5000.0, 15.0
    return d


def spin_until(executor, cond, timeout):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)
    return cond()


def main():
    rclpy.init()
    drive = load_drive(sys.argv[1]).segment(200, 600)
    out = {"errors": []}
    node = PlannerNode(parameter_overrides=[Parameter("autostart", value=False), Parameter("use_sim_time", value=True),
                                            Parameter("soc_target", value=0.8)])
    probe = rclpy.create_node("ems_race_probe")
    got = {"plan": [], "setpoint": [], "diag": []}

    def on_diag(m):
        for st in m.status:
            if st.name == "ems_dp: planner":
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                got["diag"].append((level, st.message, {kv.key: kv.value for kv in st.values}))
    probe.create_subscription(Plan, TOPIC_PLAN, lambda m: got["plan"].append(time.monotonic()), QOS_LATCHED)
    probe.create_subscription(SetPoint, TOPIC_SETPOINT, lambda m: got["setpoint"].append(time.monotonic()), QOS_STREAM)
    probe.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, on_diag, 10)
    ex = make_executor(sys.argv[2] if len(sys.argv) > 2 else None)    # events or single
    ex.add_node(node)
    ex.add_node(probe)
    started, release = threading.Event(), threading.Event()

    def hold(core):
        real = core.solve_request

        def held(req):
            started.set()
            release.wait(30)
            return real(req)
        core.solve_request = held

    try:
        out["configure"] = node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        node.trigger_activate()
        hold(node.core)
        node._on_route(route_msg(drive, 1))
        node._on_battery(battery_msg(0, 0.9))          # initial plan: the worker starts and waits
        node._on_demand(demand_msg(0))
        out["solve_started"] = started.wait(10)
        spin_until(ex, lambda: False, 0.3)             # let DDS deliver whatever was sent so far
        # a replan that runs long is in the diagnostics: how long, and WARN past SLOW_SOLVE
        planner_node.SLOW_SOLVE = 0.2
        node._diagnostics()
        out["diag_while_solving"] = spin_until(ex, lambda: bool(got["diag"]), 10) and got["diag"][-1]
        out["deactivate"] = node.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
        out["cleanup"] = node.trigger_cleanup() == TransitionCallbackReturn.SUCCESS
        t_cleanup = time.monotonic()
        release.set()
        out["result_dropped"] = spin_until(ex, lambda: node._dropped >= 1, 30)
        spin_until(ex, lambda: False, 0.5)
        out["plans_after_cleanup"] = sum(t > t_cleanup for t in got["plan"])
        out["setpoints_after_cleanup"] = sum(t > t_cleanup for t in got["setpoint"])
        mine = {node.resolve_topic_name(t) for t in (TOPIC_PLAN, TOPIC_SETPOINT, TOPIC_DIAGNOSTICS)}
        out["publishers_left"] = [n for n, _ in node.get_publisher_names_and_types_by_node(node.get_name(), "/")
                                  if n in mine]
        # the node is usable again: configure, activate, plan
        out["reconfigure"] = node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        node.trigger_activate()
        # the finished solve's executor task does nothing now (as one run late, or never): the next decision
        # (the node's wait timer) installs it all the same
        node._on_result = lambda: None
        node._on_route(route_msg(drive, 2))
        node._on_battery(battery_msg(0, 0.9))
        node._on_demand(demand_msg(0, route_id=2))
        out["plans_again"] = spin_until(ex, lambda: len(got["plan"]) >= 1, 30)
        out["plan_id_after"] = node.core.plan_id if node.core else None
    except Exception as exc:  # noqa: BLE001 - the test asserts there is none
        out["errors"].append(f"{type(exc).__name__}: {exc}")
    finally:
        release.set()
        node.close()
        node.destroy_node()
        probe.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Test helper, run in its own process with the ROS environment, next to a running closed loop: sets
parameters through the parameter services, as `ros2 param set` does, and prints what was accepted or
refused and what changed in the loop afterwards, as JSON.

    ros_params_probe.py loop    planner, simulator and recorder (route of the whole trip)
    ros_params_probe.py route   route provider (route with a horizon, republished as the car drives)
"""
import json
import sys
import time

import rclpy
from ems_dp_msgs.msg import Plan, RoutePrediction, SetPoint
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from ems_dp.contract import TOPIC_PLAN, TOPIC_ROUTE, TOPIC_SETPOINT
from ems_dp.ros.interfaces import QOS_LATCHED, QOS_STREAM


class Probe:
    def __init__(self):
        self.node = rclpy.create_node("ems_params_probe")
        self.plans, self.routes, self.setpoints = [], [], []   # (wall time, message)
        stamp = lambda store: (lambda m: store.append((time.monotonic(), m)))  # noqa: E731
        self.node.create_subscription(Plan, TOPIC_PLAN, stamp(self.plans), QOS_LATCHED)
        self.node.create_subscription(RoutePrediction, TOPIC_ROUTE, stamp(self.routes), QOS_LATCHED)
        self.node.create_subscription(SetPoint, TOPIC_SETPOINT, stamp(self.setpoints), QOS_STREAM)
        self.clients = {}

    def spin(self, sec):
        end = time.monotonic() + sec
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def spin_until(self, cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.02)
        return cond()

    def _client(self, node):
        if node not in self.clients:
            c = AsyncParameterClient(self.node, node)
            if not c.wait_for_services(timeout_sec=30.0):
                raise RuntimeError(f"no parameter services for {node}")
            self.clients[node] = c
        return self.clients[node]

    def _wait(self, future, what):
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=10.0)
        if future.result() is None:
            raise RuntimeError(f"{what}: no answer")
        return future.result()

    def set(self, node, name, value):
        """(successful, reason) of one `ros2 param set`."""
        r = self._wait(self._client(node).set_parameters([Parameter(name, value=value)]), f"set {node} {name}")
        return bool(r.results[0].successful), r.results[0].reason

    def get(self, node, name):
        r = self._wait(self._client(node).get_parameters([name]), f"get {node} {name}")
        return parameter_value_to_python(r.values[0])

    def rate(self, sec):
        """Set-points per wall second over the next `sec` seconds."""
        n0 = len(self.setpoints)
        self.spin(sec)
        return (len(self.setpoints) - n0) / sec


def refused(result, *needles):
    ok, reason = result
    return (not ok) and all(n in reason for n in needles), reason


PLANNER, SIM, ROUTE, RECORDER = "ems_planner", "ems_powertrain_sim", "ems_route_provider", "ems_recorder"


def loop_checks(p, out):
    planner, sim, recorder = PLANNER, SIM, RECORDER

    # -- planner, live: a new final-SOC target replans at once, trigger "parameter"
    out["soc_target_set"] = p.set(planner, "soc_target", 0.5)
    n = len(p.plans)
    p.spin_until(lambda: any(m.trigger == "parameter" for _, m in p.plans[n:]), 20.0)
    new = [m for _, m in p.plans[n:] if m.trigger == "parameter"]
    out["parameter_plan"] = bool(new) and abs(new[0].soc_target - 0.5) < 1e-12
    out["soc_target_get"] = p.get(planner, "soc_target")
    # later plans keep the new target (periodic/drift replans do not fall back to the old one)
    p.spin(1.0)
    out["later_plans_target"] = sorted({round(m.soc_target, 6) for _, m in p.plans[n:]})
    # an integer for a float parameter, as `ros2 param set ... 20` sends it
    out["int_for_float"] = p.set(planner, "stale_limit", 20)
    out["int_for_float_get"] = p.get(planner, "stale_limit")
    out["out_of_range"] = refused(p.set(planner, "soc_target", 1.5))
    # inside the declared 0..1 but outside the vehicle's usable window: refused with the window named
    out["outside_window"] = refused(p.set(planner, "soc_target", 0.05), "usable SOC window [0.15, 0.95]")
    out["wrong_type"] = refused(p.set(planner, "soc_drift_threshold", "big"))
    # -- planner, read at configure: refused while configured; read-only: refused always
    out["configure_time"] = refused(p.set(planner, "vehicle_config", "/tmp/other.yaml"), "vehicle_config",
                                    "read at configure")
    out["configure_time_cache"] = refused(p.set(planner, "preallocate_steps", 10), "read at configure")
    out["planner_read_only"] = refused(p.set(planner, "autostart", False), "read-only")

    # -- simulator: drive definition read-only; stepping rate live
    out["sim_read_only"] = [refused(p.set(sim, name, value), "read-only")[0] for name, value in
                            (("drive_file", "/tmp/x.csv"), ("soc_initial", 0.5), ("duration", 10.0),
                             ("physics_preset", "paper"))]
    out["rate_before"] = p.rate(2.0)
    out["max_rate_set"] = p.set(sim, "max_rate", 200)          # an integer again
    p.spin(0.5)
    out["rate_after"] = p.rate(2.0)

    # -- recorder: what it writes is fixed at start; the flush period is live
    out["recorder_read_only"] = [refused(p.set(recorder, name, value), "read-only")[0] for name, value in
                                 (("compression", "lz4"), ("bag", "/tmp/b"), ("topics", ["ems/plan"]))]
    out["flush_set"] = p.set(recorder, "flush_period", 1)
    out["flush_get"] = p.get(recorder, "flush_period")


def route_checks(p, out):
    route = ROUTE
    # -- route provider: seed and horizon read-only; update period and noise live
    out["route_read_only"] = [refused(p.set(route, name, value), "read-only")[0] for name, value in
                              (("seed", 3), ("horizon", 10.0), ("drive_file", "/tmp/x.csv"))]
    out["update_period_set"] = p.set(route, "update_period", 7)
    out["noise_set"] = p.set(route, "noise_std", 3.0)
    n = len(p.routes)
    clean = p.routes[n - 1][1]           # published before the change: no noise
    p.spin_until(lambda: len(p.routes) >= n + 5, 30.0)
    new = [m for _, m in p.routes[n + 1:]]   # (one may have been on its way during the change)
    starts = [m.start_step for m in new]
    out["update_spacing"] = sorted({b - a for a, b in zip(starts, starts[1:])})
    # noise: the speeds of later routes differ from the clean one where they overlap (not at their first
    # sample, the speed the car has now)
    dev = []
    for m in new:
        k = m.start_step - clean.start_step
        a, b = list(m.speed[1:]), list(clean.speed[k + 1:])
        dev += [abs(x - y) for x, y in zip(a, b)]
    out["noise_max_dev"] = max(dev) if dev else None


def main():
    rclpy.init()
    p = Probe()
    out = {"driving": p.spin_until(lambda: len(p.setpoints) > 20 and p.plans and p.routes, 120.0)}
    (loop_checks if sys.argv[1] == "loop" else route_checks)(p, out)
    print(json.dumps(out, default=str))
    p.node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())

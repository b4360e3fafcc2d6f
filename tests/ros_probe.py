"""Test helper, run in its own process with the ROS environment: plays the powertrain towards a running
planner, injects bad and stale inputs, and prints what came back (set-points, plans, diagnostics) as JSON.
"""
import json
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ems_dp_msgs.msg import DriverDemand, Plan, RoutePrediction, SetPoint
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState

from ems_dp.contract import (
    TOPIC_BATTERY,
    TOPIC_CLOCK,
    TOPIC_DEMAND,
    TOPIC_DIAGNOSTICS,
    TOPIC_PLAN,
    TOPIC_ROUTE,
    TOPIC_SETPOINT,
)
from ems_dp.ros.interfaces import QOS_LATCHED, QOS_STREAM, f64
from ems_dp.vehicle.route import load_drive


def stamp(t):
    return Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)))


class Probe:
    def __init__(self, drive_file):
        self.node = rclpy.create_node("ems_probe")
        n = self.node
        self.pub_route = n.create_publisher(RoutePrediction, TOPIC_ROUTE, QOS_LATCHED)
        self.pub_batt = n.create_publisher(BatteryState, TOPIC_BATTERY, QOS_STREAM)
        self.pub_clock = n.create_publisher(Clock, TOPIC_CLOCK, 10)
        self.pub_demand = n.create_publisher(DriverDemand, TOPIC_DEMAND, QOS_STREAM)
        self.route_id, self.t0 = 7, 0.0
        self.setpoints, self.plans, self.diag = [], [], []
        n.create_subscription(SetPoint, TOPIC_SETPOINT, lambda m: self.setpoints.append(m), QOS_STREAM)
        n.create_subscription(Plan, TOPIC_PLAN, lambda m: self.plans.append(m), QOS_LATCHED)
        n.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, self._on_diag, 10)
        self.drive = load_drive(drive_file).segment(200, 300)

    def _on_diag(self, m):
        for s in m.status:
            if s.name == "ems_dp: planner":
                self.diag.append({"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else s.level,
                                  "message": s.message, **{kv.key: kv.value for kv in s.values}})

    def spin(self, sec):
        end = time.monotonic() + sec
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.02)

    def route(self, route_id=7, speed=None, slope=None, time_step=1.0, start_time=0.0, start_step=0, t=0.0,
              ends_trip=True):
        m = RoutePrediction()
        m.header.stamp = stamp(t)
        m.route_id = route_id
        m.start_step = start_step
        m.start_time = start_time
        m.time_step = time_step
        m.speed = f64(self.drive.speed if speed is None else speed)
        m.slope = f64(self.drive.sin_slope if slope is None else slope)
        m.ends_trip = ends_trip
        self.pub_route.publish(m)

    def battery(self, t, soc, clock=None, demand=True):
        """The battery state at clock time t and, as a powertrain sends it, the driver's demand for the
        step that starts then (5 kW at 15 m/s)."""
        self.pub_clock.publish(Clock(clock=stamp(t if clock is None else clock)))
        b = BatteryState()
        b.header.stamp = stamp(t)
        b.percentage = float(soc)
        self.pub_batt.publish(b)
        if demand:
            self.demand(int(round(t - self.t0)), t=t)

    def demand(self, step, power=5000.0, speed=15.0, stopped=False, route_id=None, t=0.0):
        d = DriverDemand()
        d.header.stamp = stamp(t)
        d.route_id = self.route_id if route_id is None else route_id
        d.step, d.wheel_power, d.speed, d.stopped = int(step), float(power), float(speed), bool(stopped)
        self.pub_demand.publish(d)

    def wait_setpoint(self, step, timeout=3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(m.step == step for m in self.setpoints):
                return True
            rclpy.spin_once(self.node, timeout_sec=0.02)
        return False

    def new_trip(self, route_id, speed, slope, t0, soc):
        """Start a new trip at clock time t0 from `soc`; returns the plans made for it."""
        self.route_id, self.t0 = route_id, t0
        self.pub_clock.publish(Clock(clock=stamp(t0)))      # (a route stamped ahead of the clock is refused)
        self.spin(0.2)
        self.route(route_id=route_id, speed=speed, slope=slope, start_time=t0, t=t0)
        self.spin(0.5)
        n_plans = len(self.plans)
        self.battery(t0, soc)
        self.wait_setpoint(0, 3.0)
        self.spin(0.5)
        return [m for m in self.plans[n_plans:] if m.route_id == route_id]

    def wait_diag(self, needle, timeout=4.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for d in self.diag:
                if needle in json.dumps(d):
                    return d
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return None


def main():
    rclpy.init()
    p = Probe(sys.argv[1])
    out = {}
    p.spin(1.0)
    p.route()
    # wait until the planner has the route and answers
    ok = False
    for _ in range(60):
        p.battery(0.0, 0.9)
        if p.wait_setpoint(0, 0.5):
            ok = True
            break
    out["started"] = ok
    for k in range(1, 10):
        p.battery(float(k), 0.9 - 0.0005 * k)
        p.wait_setpoint(k, 2.0)
    out["setpoints_before"] = sorted({m.step for m in p.setpoints})
    cases = {
        "route_nan": dict(speed=np.where(np.arange(301) == 3, np.nan, p.drive.speed)),
        "route_negative": dict(speed=np.where(np.arange(301) == 5, -1.0, p.drive.speed)),
        "route_length": dict(slope=p.drive.sin_slope[:-2]),
        "route_dt_zero": dict(time_step=0.0),
        "route_dt_negative": dict(time_step=-1.0),
        "route_too_fast": dict(speed=np.where(np.arange(301) == 7, 60.0, p.drive.speed)),
        "route_backwards": dict(t=-5.0),
        "route_future": dict(t=1e6),
    }
    needles = {"route_nan": "speed[3] is not finite", "route_negative": "speed[5] = -1 m/s is negative",
               "route_length": "slope has 299 samples, speed has 301",
               "route_dt_zero": "time_step must be finite and > 0",
               "route_dt_negative": "time_step must be finite and > 0", "route_too_fast": "speed[7] = 60 m/s is above",
               "route_backwards": "goes backwards", "route_future": "in the future"}
    for name, kw in cases.items():
        p.route(**kw)
        out[name] = p.wait_diag(needles[name]) is not None
        p.diag.clear()
    for name, (t, soc, needle) in {"battery_over": (10.0, 1.5, "percentage 1.5 is outside [0, 1]"),
                                   "battery_nan": (10.0, float("nan"), "percentage is not finite"),
                                   "battery_backwards": (5.0, 0.89, "is older than the previous")}.items():
        p.battery(t, soc, clock=10.0, demand=False)
        out[name] = p.wait_diag(needle) is not None
        p.diag.clear()
    for name, (kw, needle) in {
            "demand_nan": (dict(step=10, power=float("nan")), "wheel_power must be a finite number"),
            "demand_negative_speed": (dict(step=10, speed=-3.0), "speed -3 m/s is outside"),
            "demand_backwards": (dict(step=4), "step 4 goes backwards"),
            "demand_other_route": (dict(step=10, route_id=99), "route_id 99 is not the route's 7"),
            "demand_traction_at_standstill": (dict(step=10, stopped=True), "wheel_power 5000 W at standstill")}.items():
        p.demand(**kw)
        out[name] = p.wait_diag(needle) is not None
        p.diag.clear()
    # the planner keeps running on its last valid inputs
    for k in range(10, 20):
        p.battery(float(k), 0.895)
    out["continues"] = all(p.wait_setpoint(k, 2.0) for k in range(10, 20))
    # a stale battery state: the clock has moved on 60 s
    p.battery(20.0, 0.895, clock=80.0)
    d = p.wait_diag("older than the clock")
    out["stale_rejected"] = d is not None
    n_sp = len(p.setpoints)
    p.diag.clear()
    out["stale_stops_setpoints"] = p.wait_diag("set-points stopped", 4.0) is not None
    p.spin(0.5)
    out["no_setpoints_while_stale"] = len(p.setpoints) == n_sp
    # fresh again: set-points resume
    p.battery(80.0, 0.89)
    out["resumes"] = p.wait_setpoint(80, 3.0)
    # unreachable target: a new 30 s trip starting at SOC 0.16 cannot recharge to the target
    new = p.new_trip(8, p.drive.speed[:31], p.drive.sin_slope[:31], 100.0, 0.16)
    out["target_adjusted"] = (bool(new) and new[-1].status == Plan.STATUS_TARGET_ADJUSTED
                              and "unreachable" in new[-1].message)
    # a demand beyond the drivetrain: 0 -> 100 km/h in 3 s
    v = np.concatenate([np.zeros(3), np.linspace(0, 27.8, 4), np.full(20, 27.8)])
    new = p.new_trip(9, v, np.zeros(v.size), 200.0, 0.8)
    out["best_effort"] = bool(new) and new[-1].status == Plan.STATUS_BEST_EFFORT and any(
        f & Plan.FLAG_BEYOND_DRIVETRAIN for f in bytes(new[-1].flags))
    print(json.dumps(out))
    p.node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()

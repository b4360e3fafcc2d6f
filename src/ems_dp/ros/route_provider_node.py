"""Route provider node: publishes the predicted route (speed, slope, elevation) from a drive file or a bag.

Latched (transient-local), so a planner that starts or restarts later still gets it. Optional: a limited
`horizon` (s) that slides with the vehicle (re-published every `update_period` steps, following the
powertrain state), and prediction noise on the speed (AR(1), `noise_std` m/s, `seed`), so that the effect
of prediction error can be studied.
"""
from __future__ import annotations

import sys

import numpy as np
import rclpy
from ems_dp_msgs.msg import PowertrainState, RoutePrediction
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node

from ..cli import default_cycle
from ..config import load_solver_config
from ..errors import EmsDpError
from ..route import load_drive
from .interfaces import QOS_LATCHED, QOS_STREAM, TOPIC_ROUTE, TOPIC_STATE, f64, make_node, spin_until


def _f(desc, lo, hi):
    return ParameterDescriptor(description=desc, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


def route_from_bag(path: str):
    """(speed, slope, elevation or empty, time_step, route id) of the first full route prediction in a bag."""
    from ..bag import read_messages
    for _topic, m, _t in read_messages(path, topics=[TOPIC_ROUTE]):
        if len(m.slope):
            return (np.asarray(m.speed, float), np.asarray(m.slope, float), np.asarray(m.elevation, float),
                    float(m.time_step), int(m.route_id))
    raise EmsDpError(f"{path}: no route prediction with slope in the bag")


class RouteProviderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_route_provider", **kwargs)
        dp = self.declare_parameter
        dp("drive_file", "", ParameterDescriptor(description="drive CSV ('' = shipped drive)"))
        dp("bag", "", ParameterDescriptor(description="take the route from this recorded bag instead"))
        dp("start", 0.0, _f("segment start, s", 0.0, 1e6))
        dp("duration", 0.0, _f("segment duration, s (0 = to the end)", 0.0, 1e6))
        dp("route_id", 1, ParameterDescriptor(integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1)]))
        dp("horizon", 0.0, _f("prediction horizon, s (0 = whole trip)", 0.0, 1e6))
        dp("update_period", 10, ParameterDescriptor(description="steps between horizon updates",
                                                     integer_range=[IntegerRange(from_value=1, to_value=100000)]))
        dp("noise_std", 0.0, _f("speed prediction noise, m/s (AR(1))", 0.0, 20.0))
        dp("noise_correlation", 0.95, _f("AR(1) coefficient of the noise per step", 0.0, 0.9999))
        dp("seed", 0, ParameterDescriptor(integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1)]))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        dt = load_solver_config()["time_step"]
        if gp("bag"):
            self.speed, self.slope, self.elevation, self.dt, rid = route_from_bag(gp("bag"))
        else:
            d = load_drive(gp("drive_file") or default_cycle(), dt_expected=dt)
            d = d.segment(gp("start"), gp("duration") or None)
            self.speed, self.slope, self.dt = d.speed, d.sin_slope, d.dt
            # the altitude too where the drive knows it (the planner's air density)
            self.elevation = d.elevation if d.absolute_elevation else np.empty(0)
        # distance from each sample to the trip end (what the planner needs with a short horizon)
        ds = 0.5 * (self.speed[1:] + self.speed[:-1]) * self.dt
        self.to_go = np.concatenate([np.cumsum(ds[::-1])[::-1], [0.0]])
        self.route_id = gp("route_id")
        self.horizon = int(round(gp("horizon") / self.dt)) if gp("horizon") > 0 else 0
        self.update_period = gp("update_period")
        self.noise_std = gp("noise_std")
        self.rho = gp("noise_correlation")
        self.rng = np.random.default_rng(gp("seed"))
        self.pub = self.create_publisher(RoutePrediction, TOPIC_ROUTE, QOS_LATCHED)
        self.last_start = None
        if self.horizon:
            self.create_subscription(PowertrainState, TOPIC_STATE, self._on_state, QOS_STREAM)
        self.publish_from(0)

    def _noisy(self, v: np.ndarray) -> np.ndarray:
        if self.noise_std <= 0:
            return v
        e = np.empty_like(v)
        s = self.noise_std * np.sqrt(1 - self.rho ** 2)
        x = 0.0
        for i in range(len(v)):
            x = self.rho * x + self.rng.normal(0.0, s)
            e[i] = x
        e[0] = 0.0   # the current speed is known
        return np.maximum(v + e, 0.0)

    def publish_from(self, step: int) -> None:
        n = len(self.speed)
        end = n if not self.horizon else min(n, step + self.horizon + 1)
        m = RoutePrediction()
        m.header.stamp = self.get_clock().now().to_msg()
        m.route_id = self.route_id
        m.start_step = step
        m.start_time = step * self.dt
        m.time_step = self.dt
        m.speed = f64(self._noisy(self.speed[step:end]))
        m.slope = f64(self.slope[step:end])
        if self.elevation.size:
            m.elevation = f64(self.elevation[step:end])
        m.ends_trip = end == n
        m.trip_remaining_distance = float(self.to_go[step])
        self.pub.publish(m)
        self.last_start = step
        self.get_logger().info(f"route {self.route_id}: published steps {step}..{end - 1}")

    def _on_state(self, s: PowertrainState) -> None:
        if s.route_id != self.route_id or s.finished:
            return
        if s.step - self.last_start >= self.update_period and s.step < len(self.speed) - 1:
            self.publish_from(int(s.step))


def main(args=None) -> int:
    rclpy.init(args=args if args is not None else sys.argv)
    node = make_node(RouteProviderNode, "ems_route_provider")
    return spin_until(node)


if __name__ == "__main__":
    sys.exit(main())

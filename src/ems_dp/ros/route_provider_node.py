"""Route provider node: publishes the predicted route (speed, slope, elevation) from a drive file or a bag.

Latched (transient-local), so a planner that starts or restarts later still gets it. Optional: a limited
`horizon` (s) that slides with the vehicle (re-published every `update_period` steps, following the
powertrain state), and prediction noise on the speed (AR(1), `noise_std` m/s, `seed`), so that the effect
of prediction error can be studied.
"""
from __future__ import annotations

import sys

import numpy as np
from ems_dp_msgs.msg import PowertrainState, RoutePrediction
from rclpy.node import Node

from ..replay import route_from_bag
from ..prediction import ar1_noise
from ..route import distance_profile, load_drive, shipped_drive
from .interfaces import QOS_LATCHED, QOS_STREAM, TOPIC_ROUTE, TOPIC_STATE, f64
from .params import declare_config_params, declarer, float_range, int_range, load_node_config, text
from .runner import run_node


class RouteProviderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_route_provider", **kwargs)
        dp = declarer(self)
        declare_config_params(dp)
        dp("drive_file", "", text("drive CSV ('' = the shipped Vail-Golden drive)", read_only=True))
        dp("bag", "", text("take the route from this recorded bag instead", read_only=True))
        dp("start", 0.0, float_range("segment start, s", 0.0, 1e6, read_only=True))
        dp("duration", 0.0, float_range("segment duration, s (0 = to the end)", 0.0, 1e6, read_only=True))
        dp("route_id", 1, int_range("route id of the published predictions", 0, 2**31 - 1, read_only=True))
        dp("horizon", 0.0, float_range("prediction horizon, s (0 = whole trip)", 0.0, 1e6, read_only=True))
        dp("update_period", 10, int_range("steps between horizon updates", 1, 100000))
        dp("noise_std", 0.0, float_range("speed prediction noise, m/s (AR(1))", 0.0, 20.0))
        dp("noise_correlation", 0.95, float_range("AR(1) coefficient of the noise per step", 0.0, 0.9999))
        dp("seed", 0, int_range("noise seed", 0, 2**31 - 1, read_only=True))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        _vehicle, solver = load_node_config(self)
        if gp("bag"):
            d, self.route_id = route_from_bag(gp("bag"))
        else:
            d = load_drive(gp("drive_file") or shipped_drive(), dt_expected=solver["time_step"])
            d = d.segment(gp("start"), gp("duration") or None)
            self.route_id = gp("route_id")
        self.speed, self.slope, self.dt = d.speed, d.sin_slope, d.dt
        # the altitude too where the drive knows it (the planner's air density)
        self.elevation = d.elevation if d.absolute_elevation else np.empty(0)
        # distance from each sample to the trip end (what the planner needs with a short horizon)
        dist = distance_profile(self.speed, self.dt)
        self.to_go = dist[-1] - dist
        self.horizon = int(round(gp("horizon") / self.dt)) if gp("horizon") > 0 else 0
        self.rng = np.random.default_rng(gp("seed"))
        self.pub = self.create_publisher(RoutePrediction, TOPIC_ROUTE, QOS_LATCHED)
        self.last_start = None
        if self.horizon:
            self.create_subscription(PowertrainState, TOPIC_STATE, self._on_state, QOS_STREAM)
        self.publish_from(0)

    def _noisy(self, v: np.ndarray) -> np.ndarray:
        std = self.get_parameter("noise_std").value
        rho = self.get_parameter("noise_correlation").value
        return np.maximum(v + ar1_noise(len(v), std, rho, self.rng), 0.0)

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
        if s.step - self.last_start >= self.get_parameter("update_period").value and s.step < len(self.speed) - 1:
            self.publish_from(int(s.step))


def main(args=None) -> int:
    return run_node(RouteProviderNode, "ems_route_provider", args)


if __name__ == "__main__":
    sys.exit(main())

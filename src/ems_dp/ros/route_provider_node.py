"""Route provider node: publishes the predicted route (speed, slope, elevation) from a drive file or a bag.

Latched (transient-local), so a planner that starts or restarts later still gets it. What it predicts
is prediction.predict_route with the errors its parameters give: the trace itself or a
navigation-grade profile (`profile` segment_mean / speed_limit over `segment_length` m road segments),
a relative `speed_bias`, AR(1) speed noise (`noise_std` m/s, `seed`), a `grade_bias`, a limited
`horizon` (s). It re-publishes every `update_period` steps, following the powertrain state, from the
vehicle's step (all of these but the whole-trip, error-free route), and announces each next prediction's
step in `next_update_step`, so that a deterministic planner waits for it. With the same parameters
closed_loop.run_inprocess(prediction=PredictionError(...)) gets the same predictions.
"""
from __future__ import annotations

import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ems_dp_msgs.msg import PowertrainState, RoutePrediction
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node

from ems_dp.errors import EmsDpError
from ems_dp.recording.replay import route_from_bag
from ems_dp.ros.interfaces import (
    QOS_LATEST,
    QOS_ROUTE,
    TOPIC_DIAGNOSTICS,
    TOPIC_ROUTE,
    TOPIC_STATE,
    f64,
    status,
    wait_matched,
)
from ems_dp.ros.params import (
    choice,
    declare_config_params,
    declarer,
    float_range,
    int_range,
    load_node_config,
    min_subscribers,
    text,
)
from ems_dp.ros.runner import run_node
from ems_dp.vehicle.prediction import PROFILES, PredictionError, predict_route
from ems_dp.vehicle.route import load_drive, shipped_drive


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
        dp("update_period", 10, int_range("steps between predictions (with any error or a horizon)", 1, 100000))
        dp("noise_std", 0.0, float_range("speed prediction noise, m/s (AR(1))", 0.0, 20.0))
        dp("noise_correlation", 0.95, float_range("AR(1) coefficient of the noise per step", 0.0, 0.9999))
        dp("seed", 0, int_range("noise seed", 0, 2**31 - 1, read_only=True))
        dp("profile", "trace", text("speed profile predicted: the drive's trace, or navigation-grade road "
                                    "segments at their mean speed or a speed-limit-like speed", PROFILES))
        dp("segment_length", 500.0, float_range("m, road segment of the navigation-grade profiles", 10.0, 1e5))
        dp("speed_bias", 0.0, float_range("relative speed error of the prediction (+0.15: 15 % too fast)", -0.5, 1.0))
        dp("grade_bias", 0.0, float_range("grade (rise / run) added to the road's", -0.1, 0.1))
        dp("min_subscribers", 0, min_subscribers("before each prediction (at most match_timeout), ems/route"))
        dp("match_timeout", 60.0, float_range("wall s the wait for min_subscribers lasts at most", 0.0, 600.0))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        _vehicle, solver = load_node_config(self)
        choice(self, "profile", PROFILES)
        self.add_on_set_parameters_callback(self._check_parameters)
        if gp("bag"):
            d, self.route_id = route_from_bag(gp("bag"))
        else:
            d = load_drive(gp("drive_file") or shipped_drive(), dt_expected=solver["time_step"])
            d = d.segment(gp("start"), gp("duration") or None)
            self.route_id = gp("route_id")
        self.drive = d
        self.rng = np.random.default_rng(gp("seed"))
        self.max_speed = solver["tables"]["speed_max_kmh"] / 3.6
        self.pub = self.create_publisher(RoutePrediction, TOPIC_ROUTE, QOS_ROUTE)
        self.last_start = None
        self._last_step = None          # step of the last accepted powertrain state
        self._counts = {"routes_published": 0, "states": 0, "states_ignored": 0, "states_rejected": 0}
        self._last_rejection = ""
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(PowertrainState, TOPIC_STATE, self._on_state, QOS_LATEST)
        self.create_timer(1.0, self._diagnostics, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.publish_from(0)

    def _error(self, changed: dict | None = None) -> PredictionError:
        """The prediction error of the parameters (with `changed` {name: value} instead of theirs)."""
        changed = changed or {}
        gp = lambda n: changed[n] if n in changed else self.get_parameter(n).value  # noqa: E731
        try:
            return PredictionError(noise_std=gp("noise_std"), noise_correlation=gp("noise_correlation"),
                                   grade_bias=gp("grade_bias"), horizon=gp("horizon"),
                                   update_period=gp("update_period"), seed=gp("seed"), profile=gp("profile"),
                                   segment_length=gp("segment_length"), speed_bias=gp("speed_bias"))
        except EmsDpError as exc:
            raise EmsDpError(f"route provider parameters: {exc}") from None

    def _check_parameters(self, params) -> SetParametersResult:
        """A live change that makes no valid prediction error (an unknown `profile`) is refused here, not
        at the next renewal."""
        try:
            self._error({p.name: p.value for p in params})
        except (EmsDpError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc) or type(exc).__name__)
        return SetParametersResult(successful=True)

    def publish_from(self, step: int) -> None:
        err = self._error()
        r = predict_route(self.drive, step, err, self.rng, max_speed=self.max_speed)
        n = self.drive.n_steps
        m = RoutePrediction()
        m.header.stamp = self.get_clock().now().to_msg()
        m.route_id = self.route_id
        m.start_step = step
        m.start_time = step * self.drive.dt
        m.time_step = self.drive.dt
        m.speed = f64(r.speed)
        m.slope = f64(r.sin_slope)
        if r.elevation.size:
            m.elevation = f64(r.elevation)
        m.ends_trip = r.ends_trip
        m.trip_remaining_distance = float(r.trip_distance)
        nxt = step + err.update_period
        m.next_update_step = nxt if err.renews and nxt < n else 0
        self._wait_for_subscribers()
        self.pub.publish(m)
        self.last_start = step
        self._counts["routes_published"] += 1
        self.get_logger().info(f"route {self.route_id}: published steps {step}..{step + r.speed.size - 1}")

    def _wait_for_subscribers(self) -> None:
        """Hold the prediction until min_subscribers are matched (what a recorder has not matched never
        reaches the bag; the planner waits for an announced prediction anyway)."""
        why = wait_matched((self.pub,), self.get_parameter("min_subscribers").value,
                           self.get_parameter("match_timeout").value)
        if why:
            self.get_logger().error(f"{why} before match_timeout; publishing")

    def _on_state(self, s: PowertrainState) -> None:
        """Renew the prediction from the vehicle's step; states of other routes and finished drives are
        ignored, steps beyond the drive refused (counted, named in /diagnostics). Only the newest state is
        taken (QOS_LATEST), so steps may skip; a car behind the last prediction's start (after a state
        that named a step ahead of it) gets a new prediction from where it is."""
        self._counts["states"] += 1
        if s.route_id != self.route_id or s.finished:
            self._counts["states_ignored"] += 1
            return
        step, n = int(s.step), self.drive.n_steps
        if step > n:
            self._counts["states_rejected"] += 1
            self._last_rejection = f"powertrain_state: step {step} is beyond the drive's {n} steps"
            return
        self._last_step = step
        if not self._error().renews or step >= n:
            return
        if step - self.last_start >= self.get_parameter("update_period").value or step < self.last_start:
            self.publish_from(step)

    def _diagnostics(self) -> None:
        values = {**self._counts, "last_step": -1 if self._last_step is None else self._last_step,
                  "last_start": self.last_start, "last_rejection": self._last_rejection}
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: route_provider", DiagnosticStatus.OK, "publishing predictions", values)]
        self.pub_diag.publish(arr)


def main(args=None) -> int:
    return run_node(RouteProviderNode, "ems_route_provider", args)


if __name__ == "__main__":
    sys.exit(main())

"""Simulated powertrain node: forward model + PI driver following a drive file.

Each step it publishes the battery state (sensor_msgs/BatteryState, percentage 0..1), the powertrain
state and /clock, all stamped with the drive time at the step's start, then waits for that step's
set-point and advances the model.
- lockstep: waits up to `setpoint_timeout` (wall s) per step: deterministic, as fast as the planner allows
  (or at most `max_rate` steps per wall second, which leaves CPU to the planner on a small machine).
- realtime: steps at dt / speed_factor wall seconds; a set-point must arrive within the step.
A missing, late or invalid set-point runs the step on the built-in safe fallback rule (logged, counted).
At the end it publishes a final state with `finished`, writes `summary_file` (JSON) and exits.
"""
from __future__ import annotations

import json
import sys
import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ems_dp_msgs.msg import PowertrainState, SetPoint
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock as RosClock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState

from ..cli import default_cycle
from ..config import PRESETS, load_solver_config, load_vehicle_config
from ..errors import EmsDpError
from ..metrics import consumption
from ..model import build_params
from ..route import load_drive
from ..simulator_core import SimulatorCore
from .interfaces import (QOS_STREAM, TOPIC_BATTERY, TOPIC_CLOCK, TOPIC_DIAGNOSTICS, TOPIC_SETPOINT,
                         TOPIC_STATE, make_node, setpoint_from_msg, spin_until, status, to_time)


def _f(desc, lo, hi):
    return ParameterDescriptor(description=desc, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi)])


class PowertrainSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_powertrain_sim", **kwargs)
        dp = self.declare_parameter
        dp("drive_file", "", ParameterDescriptor(description="drive CSV ('' = shipped Vail-Golden drive)"))
        dp("start", 0.0, _f("segment start, s", 0.0, 1e6))
        dp("duration", 0.0, _f("segment duration, s (0 = to the end)", 0.0, 1e6))
        dp("soc_initial", 0.9, _f("initial SOC", 0.0, 1.0))
        dp("mode", "lockstep", ParameterDescriptor(description="lockstep | realtime"))
        dp("speed_factor", 1.0, _f("realtime: drive seconds per wall second", 0.01, 1000.0))
        dp("max_rate", 0.0, _f("lockstep: at most this many steps per wall second (0 = unlimited)", 0.0, 1e6))
        dp("setpoint_timeout", 0.5, _f("lockstep: wall s to wait for a step's set-point", 0.001, 60.0))
        dp("startup_timeout", 120.0, _f("wall s to wait for the first set-point", 0.0, 3600.0))
        dp("substeps", 10, ParameterDescriptor(description="internal steps per drive step",
                                                integer_range=[IntegerRange(from_value=1, to_value=1000)]))
        dp("route_id", 1, ParameterDescriptor(description="route id expected in set-points",
                                               integer_range=[IntegerRange(from_value=0, to_value=2**31 - 1)]))
        dp("vehicle_config", "", ParameterDescriptor(description="vehicle YAML ('' = shipped)"))
        dp("physics_preset", "physical", ParameterDescriptor(
            description=f"physics preset on top of the vehicle YAML: {' | '.join(PRESETS)}"))
        dp("summary_file", "", ParameterDescriptor(description="write a JSON summary here at the end"))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.mode = gp("mode")
        if self.mode not in ("lockstep", "realtime"):
            raise EmsDpError(f"parameter 'mode' must be lockstep or realtime, got {self.mode!r}")
        vehicle = load_vehicle_config(gp("vehicle_config") or None, gp("physics_preset"))
        solver = load_solver_config()
        self.params = build_params(vehicle)
        drive = load_drive(gp("drive_file") or default_cycle(), dt_expected=solver["time_step"])
        self.drive = drive.segment(gp("start"), gp("duration") or None)
        self.soc0 = gp("soc_initial")
        self.sim = SimulatorCore(self.params, self.drive, self.soc0, substeps=gp("substeps"))
        self.route_id = gp("route_id")
        self._cv = threading.Condition()
        self._setpoints: dict[int, dict] = {}
        self._late = 0
        self._wrong_route = 0
        self._wait_s: list[float] = []
        self.published = 0    # messages on each of /clock, powertrain state, battery state
        self.received = 0
        self.pub_batt = self.create_publisher(BatteryState, TOPIC_BATTERY, QOS_STREAM)
        self.pub_state = self.create_publisher(PowertrainState, TOPIC_STATE, QOS_STREAM)
        self.pub_clock = self.create_publisher(Clock, TOPIC_CLOCK, 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(SetPoint, TOPIC_SETPOINT, self._on_setpoint, QOS_STREAM)
        self.finished = threading.Event()
        self._last_reason = ""
        self.create_timer(1.0, self._diagnostics, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    def _on_setpoint(self, m: SetPoint) -> None:
        sp = setpoint_from_msg(m)
        with self._cv:
            if sp["route_id"] != self.route_id:
                self._wrong_route += 1
                return
            if sp["step"] < self.sim.step:
                self._late += 1
                return
            self._setpoints[sp["step"]] = sp
            self.received += 1
            self._cv.notify_all()

    def _publish(self, t: float) -> None:
        st = self.sim.state()
        stamp = to_time(t)
        b = BatteryState()
        b.header.stamp = stamp
        b.header.frame_id = "battery"
        b.percentage = float(st["soc"])
        b.voltage = float(self.params.v0)
        b.current = float(-st["battery_power"] / self.params.v0)   # BatteryState: negative = discharging
        b.capacity = float("nan")
        b.design_capacity = float(self.params.e_cap / self.params.v0 / 3600.0)  # Ah
        b.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        b.present = True
        s = PowertrainState()
        s.header.stamp = stamp
        s.route_id = self.route_id
        for k in ("step", "gear", "mode", "events", "fallback_steps"):
            setattr(s, k, int(st[k]))
        for k in ("speed", "speed_target", "distance", "soc", "fuel_used", "engine_speed", "engine_torque",
                  "motor_speed", "motor_torque", "friction_brake_torque", "battery_power"):
            setattr(s, k, float(st[k]))
        s.fallback = bool(st["fallback"])
        s.finished = bool(st["finished"])
        self.pub_clock.publish(Clock(clock=stamp))
        self.pub_state.publish(s)
        self.pub_batt.publish(b)
        self.published += 1

    def _wait_for(self, step: int, deadline: float) -> dict | None:
        with self._cv:
            while step not in self._setpoints:
                left = deadline - time.monotonic()
                if left <= 0 or not rclpy.ok():
                    return None
                self._cv.wait(left)
            sp = self._setpoints.pop(step)
            for k in [k for k in self._setpoints if k < step]:
                del self._setpoints[k]
            return sp

    def run(self) -> None:
        """Drive loop (own thread): publish, wait for the set-point, step."""
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        dt = self.drive.dt
        log = self.get_logger()
        t_wall0 = time.monotonic()
        # wait for the planner: re-publish the initial state until the first set-point comes
        first_deadline = time.monotonic() + gp("startup_timeout")
        sp0 = None
        while rclpy.ok() and time.monotonic() < first_deadline:
            self._publish(0.0)
            sp0 = self._wait_for(0, min(first_deadline, time.monotonic() + 0.5))
            if sp0 is not None:
                break
        if sp0 is None:
            log.warn("no set-point for step 0 before startup_timeout: starting on the fallback rule")
        log.info(f"driving {self.drive.n_steps} steps ({self.mode})")
        t_start = time.monotonic()
        while rclpy.ok() and not self.sim.done:
            k = self.sim.step
            if k == 0:
                sp = sp0
            else:
                self._publish(k * dt)
                t0 = time.monotonic()
                if self.mode == "lockstep":
                    deadline = t0 + gp("setpoint_timeout")
                else:
                    deadline = t_start + (k + 1) * dt / gp("speed_factor")
                sp = self._wait_for(k, deadline)
                self._wait_s.append(time.monotonic() - t0)
            rep = self.sim.run_step(sp)
            if rep.fallback:
                self._last_reason = f"step {k}: {rep.reason}"
                log.warn(f"step {k}: fallback rule ({rep.reason})", throttle_duration_sec=2.0)
            if self.mode == "realtime":
                pause = t_start + (k + 1) * dt / gp("speed_factor") - time.monotonic()
            else:
                rate = gp("max_rate")
                pause = t_start + (k + 1) / rate - time.monotonic() if rate > 0 else 0.0
            if pause > 0:
                time.sleep(pause)
        self._publish(self.sim.step * dt)
        wall = time.monotonic() - t_wall0
        self._write_summary(wall)
        self.finished.set()

    def _diagnostics(self) -> None:
        sim = self.sim
        values = {"step": sim.step, "fallback_steps": sim.fallback_steps, "missing_setpoints": sim.missing_setpoints,
                  "invalid_setpoints": sim.invalid_setpoints, "late_setpoints": self._late,
                  "wrong_route_setpoints": self._wrong_route, "last_fallback": self._last_reason,
                  "soc": f"{sim.model.soc:.4f}"}
        fb = sim.last is not None and sim.last.fallback
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: powertrain_sim", DiagnosticStatus.WARN if fb else DiagnosticStatus.OK,
                             f"fallback rule: {self._last_reason}" if fb else "following set-points", values)]
        self.pub_diag.publish(arr)

    def _write_summary(self, wall: float) -> None:
        m = self.sim.model
        res = consumption(self.params, self.drive.distance, self.soc0, m.soc, m.fuel)
        waits = sorted(self._wait_s)
        summary = {**res, "steps": self.sim.step, "fallback_steps": self.sim.fallback_steps,
                   "missing_setpoints": self.sim.missing_setpoints,
                   "invalid_setpoints": self.sim.invalid_setpoints, "late_setpoints": self._late,
                   "wall_s": wall, "distance_km": self.drive.distance / 1e3,
                   "setpoint_wait_p50_s": waits[len(waits) // 2] if waits else 0.0,
                   "setpoint_wait_max_s": waits[-1] if waits else 0.0, "mode": self.mode,
                   "published": {TOPIC_CLOCK: self.published, TOPIC_STATE: self.published,
                                 TOPIC_BATTERY: self.published},
                   "setpoints_received": self.received + self._late + self._wrong_route}
        self.get_logger().info("finished: " + json.dumps(summary))
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: powertrain_sim", DiagnosticStatus.OK if not self.sim.fallback_steps
                             else DiagnosticStatus.WARN, "drive finished", summary)]
        self.pub_diag.publish(arr)
        path = self.get_parameter("summary_file").value
        if path:
            with open(path, "w") as fh:
                json.dump(summary, fh)


def main(args=None) -> int:
    rclpy.init(args=args if args is not None else sys.argv)
    node = make_node(PowertrainSimNode, "ems_powertrain_sim")
    threading.Thread(target=node.run, daemon=True).start()
    return spin_until(node, done=node.finished.is_set, linger=0.5)


if __name__ == "__main__":
    sys.exit(main())

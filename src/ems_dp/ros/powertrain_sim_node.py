"""Simulated powertrain node: forward model + PI driver following a drive file.

Each step it publishes the battery state (sensor_msgs/BatteryState, percentage 0..1), the powertrain
state, /clock and the driver's demand for the step (ems_dp_msgs/DriverDemand: the trace's wheel power and
mean speed, what the powertrain must deliver), all stamped with the drive time at the step's start, then
waits for that step's set-point and advances the model.
- lockstep: waits up to `setpoint_timeout` (wall s) per step: deterministic, as fast as the planner allows
  (or at most `max_rate` steps per wall second, which leaves CPU to the planner on a small machine).
- realtime: steps at dt / speed_factor wall seconds; a set-point must arrive within the step.
A set-point that fails the physical checks is refused on arrival (counted and named in /diagnostics).
A missing, late or invalid set-point runs the step on the fallback (logged, counted): at the planner's
last price, steered to the SOC trajectory of its last plan (ems/plan, latched), or before any price the
CD-CS strategy depleting to `fallback_soc_target` (simulator_core's doc).
At the end it publishes a final state with `finished`, writes `summary_file` (JSON) and exits.
"""
from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from ems_dp_msgs.msg import DriverDemand, PowertrainState, SetPoint
from ems_dp_msgs.msg import Plan as PlanMsg
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState

from ems_dp.contract import SetPoint as SetPointData
from ems_dp.ros.interfaces import (
    QOS_STREAM,
    TOPIC_BATTERY,
    TOPIC_CLOCK,
    TOPIC_DEMAND,
    TOPIC_DIAGNOSTICS,
    TOPIC_PLAN,
    TOPIC_SETPOINT,
    TOPIC_STATE,
    demand_to_msg,
    qos_for,
    setpoint_from_msg,
    status,
    to_time,
    view,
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
from ems_dp.ros.runner import EXIT_FAILED, run_node
from ems_dp.runtime.loop_summary import LoopSummary
from ems_dp.runtime.simulator_core import SimulatorCore, plan_trajectory_error
from ems_dp.solvers.rule_based import ChargeDepletingSustaining
from ems_dp.vehicle.metrics import consumption
from ems_dp.vehicle.model import battery_terminal
from ems_dp.vehicle.params import build_params
from ems_dp.vehicle.route import load_drive, shipped_drive
from ems_dp.vehicle.validation import check_setpoint

MODES = ("lockstep", "realtime")
# steps: a set-point further ahead of the drive than this is refused (the planner sends the step it has
# the SOC of; a far-future step would only sit in memory)
SETPOINT_AHEAD_MAX = 100
PAUSE_SLICE = 0.1       # s, the longest the paced drive loop sleeps before it looks at its rate again


class PowertrainSimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_powertrain_sim", **kwargs)
        dp = declarer(self)
        declare_config_params(dp)
        dp("drive_file", "", text("drive CSV ('' = the shipped Vail-Golden drive)", read_only=True))
        dp("start", 0.0, float_range("segment start, s", 0.0, 1e6, read_only=True))
        dp("duration", 0.0, float_range("segment duration, s (0 = to the end)", 0.0, 1e6, read_only=True))
        dp("soc_initial", 0.9, float_range("initial SOC", 0.0, 1.0, read_only=True))
        dp("mode", "lockstep", text("stepping", MODES, read_only=True))
        dp("speed_factor", 1.0, float_range("realtime: drive seconds per wall second", 0.01, 1000.0))
        dp("max_rate", 0.0, float_range("lockstep: at most this many steps per wall second (0 = unlimited)", 0.0, 1e6))
        dp("setpoint_timeout", 0.5, float_range("lockstep: wall s to wait for a step's set-point", 0.001, 60.0))
        dp("startup_timeout", 120.0, float_range("wall s to wait for the first set-point", 0.0, 3600.0))
        dp("min_subscribers", 0, min_subscribers("before the drive starts (within startup_timeout), every stream "
                                                 "this node publishes"))
        dp("substeps", 10, int_range("internal steps per drive step", 1, 1000, read_only=True))
        dp("route_id", 1, int_range("route id expected in set-points", 0, 2**31 - 1, read_only=True))
        dp("summary_file", "", text("write a JSON summary here at the end", read_only=True))
        dp("fallback_soc_target", 0.3, float_range("SOC the fallback rule (CD-CS) depletes to, then sustains",
                                                   0.0, 1.0, read_only=True))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        self.mode = choice(self, "mode", MODES)
        vehicle, solver = load_node_config(self)
        self.params = build_params(vehicle)
        drive = load_drive(gp("drive_file") or shipped_drive(), dt_expected=solver["time_step"])
        self.drive = drive.segment(gp("start"), gp("duration") or None)
        self.soc0 = gp("soc_initial")
        self.sim = SimulatorCore(self.params, self.drive, self.soc0, substeps=gp("substeps"),
                                 fallback=ChargeDepletingSustaining.from_config(self.params, solver),
                                 fallback_soc_target=gp("fallback_soc_target"))
        self.route_id = gp("route_id")
        self._cv = threading.Condition()
        self._setpoints: dict[int, SetPointData] = {}
        self._late = 0
        self._overruns = 0     # realtime steps whose deadline had passed when the simulator reached them
        self._wrong_route = 0
        self._rejected = 0
        self._last_rejection = ""
        self._wait_s: list[float] = []
        self.published = 0    # messages on each of /clock, powertrain state, battery state
        self.received = 0
        self.demands_published = 0
        self.pub_batt = self.create_publisher(BatteryState, TOPIC_BATTERY, qos_for(TOPIC_BATTERY))
        self.pub_state = self.create_publisher(PowertrainState, TOPIC_STATE, qos_for(TOPIC_STATE))
        self.pub_clock = self.create_publisher(Clock, TOPIC_CLOCK, QOS_STREAM)   # (recorded: none overwritten)
        self.pub_demand = self.create_publisher(DriverDemand, TOPIC_DEMAND, qos_for(TOPIC_DEMAND))
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(SetPoint, TOPIC_SETPOINT, self._on_setpoint, QOS_STREAM)
        # the planner's last plan: its SOC trajectory steers the fallback (latched: a restarted simulator has it)
        self.create_subscription(PlanMsg, TOPIC_PLAN, self._on_plan, qos_for(TOPIC_PLAN))
        self.plans = 0
        self._rejected_plans = 0
        self.finished = threading.Event()
        self.exit_status = 0        # run_node returns it: 1 if the drive loop failed
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_reason = ""
        self.create_timer(1.0, self._diagnostics, clock=RosClock(clock_type=ClockType.STEADY_TIME))

    @property
    def invalid_setpoints(self) -> int:
        """Invalid set-points: refused on arrival, plus any the simulator core refused at its step."""
        return self.sim.invalid_setpoints + self._rejected

    def _on_setpoint(self, m: SetPoint) -> None:
        """Keep a valid set-point for its step; an invalid one is refused here (counted, named in the
        diagnostics) and never displaces a valid one of the same step."""
        sp = setpoint_from_msg(m)
        with self._cv:
            if sp.route_id != self.route_id:
                self._wrong_route += 1
                return
            k = self.sim.step
            if sp.step < k:
                self._late += 1
                return
            why = check_setpoint(sp.gear, int(sp.mode), sp.t_ice, sp.t_em, self.params)
            if why is None and sp.step > k + SETPOINT_AHEAD_MAX:
                why = f"step {sp.step} is more than {SETPOINT_AHEAD_MAX} steps ahead of the drive's {k}"
            if why is not None:
                self._rejected += 1
                self._last_rejection = f"set-point for step {sp.step}: {why}"
                return
            self._setpoints[sp.step] = sp
            self.received += 1
            self._cv.notify_all()

    def _on_plan(self, m: PlanMsg) -> None:
        """Take a plan's SOC trajectory for the fallback; a plan of another route or with an unusable
        trajectory is refused (counted, named in the diagnostics)."""
        soc = view(m.soc)
        why = (f"route_id {m.route_id} is not the drive's {self.route_id}" if m.route_id != self.route_id
               else plan_trajectory_error(int(m.start_step), soc, self.drive.n_steps))
        if why is not None:
            self._rejected_plans += 1
            self._last_rejection = f"plan {m.plan_id}: {why}"
            return
        self.sim.priced.follow(int(m.start_step), soc)
        self.plans += 1

    def _publish(self, t: float) -> None:
        st = self.sim.state()
        stamp = to_time(t)
        b = BatteryState()
        b.header.stamp = stamp
        b.header.frame_id = "battery"
        b.percentage = float(st.soc)
        voltage, current = battery_terminal(st.soc * self.params.e_cap, st.battery_power, self.params)
        b.voltage = float(voltage)                              # at the terminals
        b.current = float(-current)                             # BatteryState: negative = discharging
        b.capacity = float("nan")
        b.design_capacity = float(self.params.e_cap / self.params.v0 / 3600.0)  # Ah (v0: the mean OCV)
        b.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        b.present = True
        s = PowertrainState()
        s.header.stamp = stamp
        s.route_id = self.route_id
        for f in dataclasses.fields(st):
            if f.name != "time":                # (the header stamp)
                setattr(s, f.name, getattr(st, f.name))
        self.pub_clock.publish(Clock(clock=stamp))
        self.pub_state.publish(s)
        self.pub_batt.publish(b)
        if not self.sim.done:
            self.pub_demand.publish(demand_to_msg(self.sim.driver_demand(), self.route_id, t))
            self.demands_published += 1
        self.published += 1

    def _wait_for(self, step: int, deadline: float) -> SetPointData | None:
        with self._cv:
            while step not in self._setpoints:
                left = deadline - time.monotonic()
                if left <= 0 or self._stop.is_set():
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
        first_deadline = time.monotonic() + gp("startup_timeout")
        why = wait_matched((self.pub_clock, self.pub_state, self.pub_batt, self.pub_demand),
                           gp("min_subscribers"), first_deadline - time.monotonic(), self._stop)
        if why:
            log.error(f"{why} before startup_timeout")
        # wait for the planner: re-publish the initial state until the first set-point comes
        sp0 = None
        while not self._stop.is_set() and time.monotonic() < first_deadline:
            self._publish(0.0)
            sp0 = self._wait_for(0, min(first_deadline, time.monotonic() + 0.5))
            if sp0 is not None:
                break
        if sp0 is None:
            log.warn("no set-point for step 0 before startup_timeout: starting on the fallback rule")
        log.info(f"driving {self.drive.n_steps} steps ({self.mode})")
        # pacing (realtime: speed_factor, lockstep: max_rate) counts from an anchor that moves when the
        # live parameter changes, so a new rate applies from now on (no burst to catch up, no stall)
        anchor = (time.monotonic(), 0, None)

        def due(k: int, per_step: float) -> float:
            nonlocal anchor
            if anchor[2] != per_step:
                anchor = (time.monotonic(), k, per_step)
            return anchor[0] + (k + 1 - anchor[1]) * per_step

        while not self._stop.is_set() and not self.sim.done:
            k = self.sim.step
            if k == 0:
                sp = sp0
            else:
                self._publish(k * dt)
                t0 = time.monotonic()
                if self.mode == "lockstep":
                    deadline = t0 + gp("setpoint_timeout")
                else:
                    deadline = due(k, dt / gp("speed_factor"))
                    if deadline <= t0:      # the simulator itself is behind (a miss not the planner's)
                        self._overruns += 1
                sp = self._wait_for(k, deadline)
                self._wait_s.append(time.monotonic() - t0)
            rep = self.sim.run_step(sp)
            if rep.fallback:
                self._last_reason = f"step {k}: {rep.reason}"
                log.warn(f"step {k}: fallback rule ({rep.reason})", throttle_duration_sec=2.0)
            while not self._stop.is_set():      # in slices: a new rate (a live parameter) applies at once
                if self.mode == "realtime":
                    pause = due(k, dt / gp("speed_factor")) - time.monotonic()
                else:
                    rate = gp("max_rate")
                    if rate > 0:
                        pause = due(k, 1.0 / rate) - time.monotonic()
                    else:
                        pause, anchor = 0.0, (0.0, 0, None)
                if pause <= 0:
                    break
                self._stop.wait(min(pause, PAUSE_SLICE))
        if self._stop.is_set():
            return
        self._publish(self.sim.step * dt)
        wall = time.monotonic() - t_wall0
        self._write_summary(wall)
        self.finished.set()

    def _diagnostics(self) -> None:
        sim = self.sim
        values = {"step": sim.step, "fallback_steps": sim.fallback_steps,
                  "priced_fallback_steps": sim.priced_fallback_steps, "missing_setpoints": sim.missing_setpoints,
                  "plans": self.plans, "rejected_plans": self._rejected_plans,
                  "invalid_setpoints": self.invalid_setpoints, "late_setpoints": self._late,
                  "overruns": self._overruns,
                  "wrong_route_setpoints": self._wrong_route, "rejected_setpoints": self._rejected,
                  "last_rejection": self._last_rejection, "last_fallback": self._last_reason,
                  "soc": f"{sim.model.soc:.4f}"}
        fb = sim.last is not None and sim.last.fallback
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: powertrain_sim", DiagnosticStatus.WARN if fb else DiagnosticStatus.OK,
                             f"fallback rule: {self._last_reason}" if fb else "following set-points", values)]
        self.pub_diag.publish(arr)

    def _write_summary(self, wall: float) -> None:
        m = self.sim.model
        res = consumption(self.params, self.drive.distance, self.soc0, m.soc, m.fuel).to_dict()
        waits = sorted(self._wait_s)
        summary = LoopSummary(
            **res, steps=self.sim.step, fallback_steps=self.sim.fallback_steps,
            missing_setpoints=self.sim.missing_setpoints,
            invalid_setpoints=self.invalid_setpoints,
            late_setpoints=self._late, overruns=self._overruns, wall_s=wall, distance_km=self.drive.distance / 1e3,
            setpoint_wait_p50_s=waits[len(waits) // 2] if waits else 0.0,
            setpoint_wait_max_s=waits[-1] if waits else 0.0, mode=self.mode,
            published={**{self.resolve_topic_name(t): self.published
                          for t in (TOPIC_CLOCK, TOPIC_STATE, TOPIC_BATTERY)},
                       self.resolve_topic_name(TOPIC_DEMAND): self.demands_published},
            setpoints_received=self.received + self._late + self._wrong_route + self._rejected,
            unmet_traction_steps=self.sim.unmet_traction_steps, speed_max_error_mps=self.sim.speed_max_error,
            speed_rms_error_mps=self.sim.speed_rms_error, engine_starts=m.starts,
            gear_shifts=self.sim.gear_shifts).measured()
        self.get_logger().info("finished: " + json.dumps(summary))
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: powertrain_sim", DiagnosticStatus.OK if not self.sim.fallback_steps
                             else DiagnosticStatus.WARN, "drive finished", summary)]
        self.pub_diag.publish(arr)
        path = self.get_parameter("summary_file").value
        if path:
            with open(path, "w") as fh:
                json.dump(summary, fh)


    def start(self) -> None:
        """Start the drive loop in its own thread (the executor keeps serving set-points)."""
        self._thread = threading.Thread(target=self._drive, name="drive", daemon=True)
        self._thread.start()

    def _drive(self) -> None:
        """The drive loop; if it fails, the node says why in one line and ends with exit status 1 (a
        simulator whose drive has stopped must not look alive)."""
        try:
            self.run()
        except Exception as exc:  # noqa: BLE001 - reported, the process ends
            self.get_logger().error(f"drive loop failed at step {self.sim.step}: {type(exc).__name__}: {exc}")
            self.exit_status = EXIT_FAILED
            self.finished.set()

    def close(self) -> None:
        """Stop the drive loop (a signal before the drive ended) and wait for it."""
        self._stop.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(5.0)


def main(args=None) -> int:
    return run_node(PowertrainSimNode, "ems_powertrain_sim", args, start=PowertrainSimNode.start,
                    done=lambda node: node.finished.is_set())


if __name__ == "__main__":
    sys.exit(main())

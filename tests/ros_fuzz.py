"""Message and parameter fuzzer for the live ems_dp nodes (issue 23.1), run in its own process with the ROS
environment next to them; prints a JSON report as its last line.

    ros_fuzz.py planner DRIVE [--messages N] [--params N] [--seed S]
        a planner alone: the fuzzer plays the route provider and the powertrain (valid steps before, among
        and after N mutated RoutePrediction, BatteryState and DriverDemand messages)
    ros_fuzz.py sim [...]
        a closed loop (route provider, planner, simulator) is driving: N mutated SetPoints at the simulator
    ros_fuzz.py route [...]
        a route provider alone (horizon, renewing): the fuzzer plays the powertrain, N mutated
        PowertrainStates among valid ones

Then N parameter sets (through the parameter services, as `ros2 param set`: declared and unknown names,
every type, range edges, NaN, paths that do not exist) at each node the run names (--param-nodes), the
originals put back, and valid traffic again. Messages and values come from hypothesis strategies, seeded:
the same --seed publishes the same sequence. A longer run: --messages 100000 --params 10000.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from ems_dp_msgs.msg import DriverDemand, Plan, PowertrainState, RoutePrediction, SetPoint
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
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
    TOPIC_STATE,
)
from ems_dp.ros.interfaces import QOS_LATCHED, QOS_ROUTE, QOS_STREAM, f64
from ems_dp.ros.powertrain_sim_node import SETPOINT_AHEAD_MAX
from ems_dp.vehicle.route import load_drive

U32 = 2**32 - 1
NAN, INF = float("nan"), float("inf")
SPECIAL = [NAN, INF, -INF, 0.0, -0.0, 1e308, -1e308, 5e-324, -1.0, 1e9, -1e9]
floats = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True), st.floats(-50.0, 50.0))
u32 = st.one_of(st.sampled_from([0, 1, 2, U32, U32 - 1]), st.integers(0, U32))
u8 = st.integers(0, 255)


def stamp_of(t: float) -> Time:
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


# A message is a valid one of its kind (for the current step and clock) with 0..3 fields mutated (0: valid
# traffic among the mutated). Values that depend on the moment (stamps, steps) are drawn as offsets.
stamps = st.one_of(st.tuples(st.just("rel"), st.sampled_from([0.0, -1.0, 1.0, -30.0, 30.0, -1e9, 1e9])),
                   st.tuples(st.just("rel"), st.floats(-40.0, 40.0)),
                   st.tuples(st.just("abs"), st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, U32))))
steps = st.one_of(st.tuples(st.just("rel"), st.sampled_from([0, -1, 1, 2, 500, -10**6])),
                  st.tuples(st.just("abs"), u32))
ids = st.one_of(st.tuples(st.just("rel"), st.sampled_from([1, -1])), st.tuples(st.just("abs"), u32))


@st.composite
def arrays(draw):
    """An array spec: (length, fill, bad index fraction, bad value); see `make_array`."""
    if draw(st.integers(0, 299)) == 0:
        length = 10**6
    else:
        length = draw(st.one_of(st.sampled_from(["n", "n", "n-1", "n+1", 0, 1, 2]), st.integers(3, 2000)))
    fill = draw(st.sampled_from(["valid", "random", "zeros"]))
    bad = draw(st.none() | st.tuples(st.floats(0.0, 1.0), st.sampled_from([NAN, INF, -INF, -1.0, 1e300]) | floats))
    return length, fill, bad


def make_array(spec, valid: np.ndarray, lo: float, hi: float, rng) -> np.ndarray:
    length, fill, bad = spec
    n = valid.size
    length = {"n": n, "n-1": n - 1, "n+1": n + 1}.get(length, length)
    a = np.resize(valid, length).astype(float) if fill == "valid" else \
        rng.uniform(lo, hi, length) if fill == "random" else np.zeros(length)
    if bad is not None and length:
        a[min(int(bad[0] * length), length - 1)] = bad[1]
    return a


def fields(**strategies):
    """0..3 (field, value) mutations out of `strategies`."""
    return st.lists(st.one_of(*[st.tuples(st.just(k), v) for k, v in strategies.items()]), max_size=3)


ROUTE = fields(stamp=stamps, route_id=ids, start_step=steps, start_time=floats,
               time_step=st.sampled_from([0.0, -1.0, NAN, INF, 0.5, 1.0 + 1e-12, 2.0]) | floats,
               speed=arrays(), elevation=arrays() | st.none(), slope=arrays() | st.none(), ends_trip=st.booleans(),
               trip_remaining_distance=floats, next_update_step=u32)
BATTERY = fields(stamp=stamps, percentage=st.floats(0.0, 1.0) | floats, voltage=floats, current=floats)
DEMAND = fields(stamp=stamps, route_id=ids, step=steps, wheel_power=st.floats(-60e3, 60e3) | floats,
                speed=st.floats(0.0, 40.0) | floats, stopped=st.booleans(),
                air_density=st.sampled_from([0.0, 1.2, 0.8, 0.04, 2.1]) | floats)
SETPOINT = fields(stamp=stamps, route_id=ids, plan_id=u32, step=steps, gear=st.integers(0, 8) | u8,
                  mode=st.integers(0, 3) | u8, clutch_closed=st.booleans(), engine_on=st.booleans(),
                  engine_torque=st.floats(0.0, 120.0) | floats, motor_torque=st.floats(-200.0, 200.0) | floats,
                  soc_predicted=floats, equivalence_factor=floats, demand_power=floats, decision=st.integers(0, 3) | u8)
STATE = fields(stamp=stamps, route_id=ids, step=steps, speed=floats, distance=floats, soc=floats,
               fuel_used=floats, engine_speed=floats, motor_torque=floats, battery_power=floats, gear=u8, mode=u8,
               events=u8, fallback=st.booleans(), finished=st.booleans(), fallback_steps=u32)
PLAN = fields(stamp=stamps, route_id=ids, plan_id=u32, start_step=steps, soc=arrays(), status=u8,
              fuel_predicted=floats)
BATCH = 10      # messages per hypothesis example (its own overhead is ~0.5 ms)


def resolve(kind: str, value, now: float, k: int, route_id: int):
    """A drawn value of a field, with offsets applied to the current clock, step and route id."""
    if kind == "stamp":
        tag, v = value
        if tag == "abs":
            return Time(sec=v[0], nanosec=v[1])
        return stamp_of(max(min(now + v, 2**31 - 1), -2**31))
    if kind in ("step", "start_step"):
        tag, v = value
        return v if tag == "abs" else max(0, min(k + v, U32))
    if kind == "route_id":
        tag, v = value
        return v if tag == "abs" else max(0, min(route_id + v, U32))
    assert not isinstance(value, tuple), (kind, value)     # (a relative spec this function does not know)
    return value


class Fuzzer:
    def __init__(self, args):
        self.args = args
        self.node = rclpy.create_node("ems_fuzzer")
        self.ex = SingleThreadedExecutor()       # one, kept: rclpy.spin_once(node) adds and removes the node
        self.ex.add_node(self.node)
        self.diag: dict[str, dict] = {}           # node status name -> its last values
        self.rejections: dict[str, set] = {}      # status name -> distinct last_rejection texts
        self.node.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, self._on_diag, 100)
        self.out = {"messages": 0, "certainly_invalid": {}, "param_sets": {}, "errors": []}

    def _on_diag(self, m):
        for s in m.status:
            values = {kv.key: kv.value for kv in s.values}
            self.diag[s.name] = values
            if values.get("last_rejection"):
                self.rejections.setdefault(s.name, set()).add(values["last_rejection"])

    def spin(self, sec: float) -> None:
        end = time.monotonic() + sec
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return bool(cond())

    def invalid(self, what: str) -> None:
        self.out["certainly_invalid"][what] = self.out["certainly_invalid"].get(what, 0) + 1

    def run_hypothesis(self, strategy, n: int, each, offset: int = 0) -> None:
        """Call each(value) for n values drawn from `strategy`, seeded by --seed (+ offset); the wall time
        goes into the report's `phase_s`."""
        t0 = time.monotonic()
        @settings(max_examples=n, deadline=None, database=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @seed(self.args.seed + offset)
        @given(strategy)
        def draw(value):
            each(value)
        draw()
        self.out.setdefault("phase_s", []).append(round(time.monotonic() - t0, 1))

    def apply(self, m, muts, now: float, k: int, route_id: int, rng, arrays_valid=None):
        """Set the mutated fields of template message m; array fields ({name: (valid, lo, hi)}) built."""
        for f, val in muts:
            if f == "stamp":
                m.header.stamp = resolve(f, val, now, k, route_id)
            elif arrays_valid is not None and f in arrays_valid:
                setattr(m, f, f64(np.zeros(0) if val is None else make_array(val, *arrays_valid[f], rng)))
            else:
                setattr(m, f, resolve(f, val, now, k, route_id))
        return m

    def storm(self, kinds: dict, n: int, send) -> None:
        """n mutated messages, BATCH per hypothesis example: kinds {name: (weight, fields strategy)};
        send(kind, mutations, rng) builds and publishes one; every 100th message is followed by valid
        traffic (self.valid_traffic)."""
        names = [k for k, (w, _) in kinds.items() for _ in range(w)]
        spec = st.sampled_from(names).flatmap(lambda k: st.tuples(st.just(k), kinds[k][1]))
        batch = st.tuples(st.integers(0, U32), st.lists(spec, min_size=BATCH, max_size=BATCH))

        def each(b):
            rng = np.random.default_rng(b[0])
            for kind, muts in b[1]:
                if self.out["messages"] >= n:
                    return
                send(kind, muts, rng)
                self.out["messages"] += 1
                if self.out["messages"] % 100 == 0:
                    self.valid_traffic()
            self.ex.spin_once(timeout_sec=0.0)
        self.run_hypothesis(batch, -(-n // BATCH), each)

    def valid_traffic(self) -> None:
        self.ex.spin_once(timeout_sec=0.0)

    # ---- parameters --------------------------------------------------------------------------------
    def fuzz_parameters(self, target: str, n: int, offset: int) -> dict:
        """n parameter sets at node `target` through its services; every answer checked; the originals
        (of the writable ones) set back at the end."""
        client = AsyncParameterClient(self.node, target)
        if not client.wait_for_services(timeout_sec=30.0):
            raise RuntimeError(f"{target}: no parameter services")

        t_wait = [0.0]

        def wait(future, what):
            t = time.monotonic()
            # (polled: rclpy's spin_until_future_complete gets slower with every call, 1 -> 90 ms per request
            # over 1000 requests here)
            end = time.monotonic() + 20.0
            while not future.done() and time.monotonic() < end:
                self.ex.spin_once(timeout_sec=0.05)
            t_wait[0] += time.monotonic() - t
            if future.result() is None:
                raise RuntimeError(f"{target}: {what}: no answer within 20 s")
            return future.result()
        names = list(wait(client.list_parameters([], 0), "list").result.names)
        descs = {d.name: d for d in wait(client.describe_parameters(names), "describe").descriptors}
        originals = dict(zip(names, wait(client.get_parameters(names), "get").values))
        report = {"sets": 0, "accepted": 0, "refused": 0, "refused_without_reason": 0, "pinned_back": 0,
                  "errors": []}
        pins = set(self.args.pin) & set(names)
        paths = ["/nonexistent/vehicle.yaml", "/", "", "/dev/null", "/proc/self/status", "x" * 100000,
                 self.args.drive or "/etc/hostname", "../../../../etc/passwd", "\x00", "ä/ß.yaml"]
        value = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1), st.sampled_from([0, 1, -1, 2**31, 10**6]),
                          floats, st.sampled_from(paths), st.text(max_size=30),
                          st.lists(st.booleans(), max_size=5), st.lists(st.integers(-2**63, 2**63 - 1), max_size=5),
                          st.lists(st.floats(allow_nan=True), max_size=5), st.lists(st.text(max_size=8), max_size=5),
                          st.binary(max_size=8).map(lambda b: [bytes([x]) for x in b]))

        def edge(name):
            d = descs[name]
            r = list(d.floating_point_range) + list(d.integer_range)
            if not r:
                return st.nothing()
            lo, hi = r[0].from_value, r[0].to_value
            eps = 1 if d.integer_range else max(1e-9, 1e-9 * abs(hi - lo))
            return st.sampled_from([lo, hi, lo - eps, hi + eps, (lo + hi) / 2 if d.floating_point_range
                                    else (lo + hi) // 2])
        name = st.one_of(st.sampled_from(names), st.sampled_from(names), st.sampled_from(names),
                         st.text(min_size=1, max_size=20), st.sampled_from(["qos_overrides./ems/route.publisher.depth",
                                                                            "use_sim_time", "a.b.c", " "]))

        @st.composite
        def one_set(draw):
            k = draw(st.integers(1, 3))         # 1..3 parameters in one request
            out = []
            for _ in range(k):
                nm = draw(name)
                v = draw(st.one_of(value, edge(nm))) if nm in descs else draw(value)
                out.append((nm, v))
            return out

        def each(pairs):
            if report["errors"]:        # the node stopped answering: the rest would only time out
                return
            params = []
            for nm, v in pairs:
                try:
                    params.append(Parameter(nm, value=v))
                except (TypeError, ValueError):     # rclpy cannot even express it as a parameter
                    params.append(Parameter(nm, value=str(v)))
            try:
                res = wait(client.set_parameters(params), "set").results
            except RuntimeError as exc:
                report["errors"].append(str(exc))
                return
            report["sets"] += len(params)
            if len(res) != len(params):
                report["errors"].append(f"{len(res)} results for {len(params)} parameters")
            pinned = [nm for (nm, _), r in zip(pairs, res) if r.successful and nm in pins]
            if pinned:      # set, accepted, and put back at once (see --pin)
                try:
                    back = wait(client.set_parameters([Parameter.from_parameter_msg(_msg(nm, originals[nm]))
                                                       for nm in pinned]), "pin").results
                except RuntimeError as exc:
                    report["errors"].append(str(exc))
                    return
                report["pinned_back"] += len(pinned)
                report["errors"] += [f"{nm}: put back refused: {r.reason}" for nm, r in zip(pinned, back)
                                     if not r.successful]
            for r in res:
                if r.successful:
                    report["accepted"] += 1
                else:
                    report["refused"] += 1
                    if not r.reason.strip():
                        report["refused_without_reason"] += 1
        self.run_hypothesis(one_set(), n, each, offset)
        report["service_wait_s"] = round(t_wait[0], 1)
        # put back what can be set (what is read-only or read at configure never changed)
        writable = [Parameter.from_parameter_msg(_msg(nm, originals[nm])) for nm in names
                    if not descs[nm].read_only and originals[nm].type != ParameterType.PARAMETER_NOT_SET]
        res = wait(client.set_parameters(writable), "restore").results
        report["restore_refused"] = sorted(p.name + ": " + r.reason for p, r in zip(writable, res) if not r.successful
                                           and "read at configure" not in r.reason)
        after = dict(zip(names, wait(client.get_parameters(names), "get").values))
        report["not_restored"] = sorted(nm for nm in names if _py(after[nm]) != _py(originals[nm])
                                        and not descs[nm].read_only and not _same_nan(after[nm], originals[nm]))
        return report


def _msg(name, value):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    return ParameterMsg(name=name, value=value)


def _py(v):
    from rclpy.parameter import parameter_value_to_python
    x = parameter_value_to_python(v)
    return list(x) if isinstance(x, (list, tuple)) or hasattr(x, "tolist") else x


def _same_nan(a, b):
    x, y = _py(a), _py(b)
    return isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)


# ---- planner -----------------------------------------------------------------------------------------
class PlannerFuzz(Fuzzer):
    """The fuzzer as the planner's environment: route, clock, battery and demand of each valid step."""

    def __init__(self, args):
        super().__init__(args)
        n = self.node
        self.pub_route = n.create_publisher(RoutePrediction, TOPIC_ROUTE, QOS_LATCHED)
        self.pub_batt = n.create_publisher(BatteryState, TOPIC_BATTERY, QOS_STREAM)
        self.pub_clock = n.create_publisher(Clock, TOPIC_CLOCK, 10)
        self.pub_demand = n.create_publisher(DriverDemand, TOPIC_DEMAND, QOS_STREAM)
        self.setpoints: list[SetPoint] = []
        self.plans: list[Plan] = []
        n.create_subscription(SetPoint, TOPIC_SETPOINT, self.setpoints.append, QOS_STREAM)
        n.create_subscription(Plan, TOPIC_PLAN, self.plans.append, QOS_LATCHED)
        self.drive = load_drive(args.drive).segment(200, 300)
        self.route_id, self.t0, self.k = 7, 0.0, 0
        self.now = 0.0

    def valid_route(self, route_id: int, t0: float) -> None:
        self.pub_clock.publish(Clock(clock=stamp_of(t0)))       # (a route stamped ahead of the clock is refused)
        self.spin(0.2)
        m = RoutePrediction()
        m.header.stamp = stamp_of(t0)
        m.route_id, m.start_step, m.start_time, m.time_step = route_id, 0, t0, 1.0
        m.speed, m.slope, m.ends_trip = f64(self.drive.speed), f64(self.drive.sin_slope), True
        self.route_id, self.t0, self.k = route_id, t0, 0
        self.pub_route.publish(m)

    def valid_step(self, wait: float) -> bool:
        """Clock, battery state and demand of the next step of the valid trip; whether its set-point came."""
        k, t = self.k, self.t0 + self.k
        self.now = t
        self.pub_clock.publish(Clock(clock=stamp_of(t)))
        b = BatteryState()
        b.header.stamp = stamp_of(t)
        b.percentage = 0.9 - 0.0003 * k
        self.pub_batt.publish(b)
        d = DriverDemand()
        d.header.stamp = stamp_of(t)
        d.route_id, d.step = self.route_id, k
        d.wheel_power, d.speed = 5000.0, 15.0
        self.pub_demand.publish(d)
        self.k += 1
        return self.spin_until(lambda: any(m.step == k and m.route_id == self.route_id for m in self.setpoints[-50:]),
                               wait)

    def trip(self, route_id: int, t0: float, steps: int) -> list:
        """A new valid trip from clock time t0: the steps whose set-points came (each awaited)."""
        self.valid_route(route_id, t0)
        served = []
        start = time.monotonic()
        while not served and time.monotonic() - start < 60.0:   # until the planner has the route and answers
            self.k = 0
            if self.valid_step(1.0):
                served.append(0)
        for _ in range(1, steps):
            k = self.k
            if self.valid_step(5.0):
                served.append(k)
        return served

    def send(self, kind, muts, rng):
        now, k, rid, v = self.now, self.k, self.route_id, self.drive
        if kind == "route":
            m = RoutePrediction()
            m.header.stamp = stamp_of(self.t0)
            m.route_id, m.start_step, m.start_time, m.time_step = rid, 0, self.t0, 1.0
            m.speed, m.slope, m.ends_trip = f64(v.speed), f64(v.sin_slope), True
            self.apply(m, muts, now, k, rid, rng, {"speed": (v.speed, 0.0, 40.0),
                                                  "elevation": (v.elevation, 1500.0, 3500.0),
                                                  "slope": (v.sin_slope, -0.1, 0.1)})
            self.pub_route.publish(m)
        elif kind == "battery":
            m = BatteryState()
            m.header.stamp = stamp_of(now)
            m.percentage = 0.9 - 0.0003 * k
            self.apply(m, muts, now, k, rid, rng)
            if not 0.0 <= m.percentage <= 1.0:
                self.invalid("battery_state")
            self.pub_batt.publish(m)
        else:
            m = DriverDemand()
            m.header.stamp = stamp_of(now)
            m.route_id, m.step, m.wheel_power, m.speed = rid, max(k - 1, 0), 5000.0, 15.0
            self.apply(m, muts, now, k, rid, rng)
            if m.route_id != rid or not (math.isfinite(m.wheel_power) and math.isfinite(m.speed)) or m.speed < 0:
                self.invalid("driver_demand")
            self.pub_demand.publish(m)

    def valid_traffic(self) -> None:
        self.interleaved["sent"] += 1
        self.interleaved["served"] += self.valid_step(0.2)

    def run(self) -> dict:
        a = self.args
        out = self.out
        self.spin(1.0)
        out["served_before"] = self.trip(7, 0.0, 10)
        self.interleaved = out["interleaved"] = {"sent": 0, "served": 0}
        self.storm({"route": (1, ROUTE), "battery": (2, BATTERY), "demand": (2, DEMAND)}, a.messages, self.send)
        self.spin(2.0)
        for target in a.param_nodes:
            out["param_sets"][target] = self.fuzz_parameters(target, a.params, offset=1)
        # afterwards: a new valid trip, far later on the clock than anything accepted before, is served
        t_after = self.now + 10000.0
        out["served_after"] = self.trip(self.route_id + 1000, t_after, 10)
        self.spin(1.0)
        return out


# ---- simulator ---------------------------------------------------------------------------------------
class SimFuzz(Fuzzer):
    """Mutated set-points at a simulator that a real planner drives."""

    def __init__(self, args):
        super().__init__(args)
        self.pub_sp = self.node.create_publisher(SetPoint, TOPIC_SETPOINT, QOS_STREAM)
        self.pub_plan = self.node.create_publisher(Plan, TOPIC_PLAN, QOS_LATCHED)
        self.states: list[PowertrainState] = []
        self.node.create_subscription(PowertrainState, TOPIC_STATE, self.states.append, QOS_STREAM)

    def step(self) -> int:
        return self.states[-1].step if self.states else 0

    def send(self, kind, muts, rng):
        k = self.step()
        if kind == "plan":
            # a valid trajectory from here to the end of the drive (the planner's own plans follow them)
            m = Plan(route_id=1, plan_id=1, start_step=k)
            m.header.stamp = stamp_of(float(k))
            valid = np.linspace(0.9, 0.8, max(self.args.drive_steps - k + 1, 2))
            m.soc = f64(valid)
            self.apply(m, muts, float(k), k, 1, rng, {"soc": (valid, -1.0, 2.0)})
            soc = np.asarray(m.soc)
            if m.route_id == 1 and (soc.size < 2 or not np.all(np.isfinite(soc)) or soc.min() < 0 or soc.max() > 1):
                self.invalid("plan")
            self.pub_plan.publish(m)
            return
        m = SetPoint()
        m.header.stamp = stamp_of(float(k))
        m.route_id, m.step, m.gear, m.mode, m.plan_id = 1, k + 2, 3, SetPoint.MODE_ELECTRIC, 1
        self.apply(m, muts, float(k), k, 1, rng)
        # certainly refused: far beyond any step of the drive (this process's view of the step may lag)
        if m.route_id == 1 and m.step > SETPOINT_AHEAD_MAX + 10**6:
            self.invalid("setpoint")
        self.pub_sp.publish(m)

    def run(self) -> dict:
        a, out = self.args, self.out
        if not self.spin_until(lambda: self.step() >= 40, 120.0):
            raise RuntimeError("the loop did not drive 40 steps")
        out["storm_from_step"] = self.step()

        self.storm({"setpoint": (9, SETPOINT), "plan": (1, PLAN)}, a.messages, self.send)
        out["storm_to_step"] = self.step()
        for target in a.param_nodes:
            out["param_sets"][target] = self.fuzz_parameters(target, a.params, offset=1)
        out["params_to_step"] = self.step()
        self.spin_until(lambda: self.states and self.states[-1].finished, 600.0)
        self.spin(1.5)      # the last diagnostics
        st_ = self.states
        out["finished"] = bool(st_ and st_[-1].finished)
        out["steps"] = st_[-1].step if st_ else 0
        # valid traffic after: the planner's set-points drive every step from a few after the storm on
        after = [s for s in st_ if s.step > out["params_to_step"] + 5 and not s.finished]
        out["fallback_after"] = sum(s.fallback for s in after)
        out["fallback_last_100"] = sum(s.fallback for s in st_ if s.step >= out["steps"] - 100 and not s.finished)
        out["steps_after"] = len(after)
        return out


# ---- route provider ----------------------------------------------------------------------------------
class RouteFuzz(Fuzzer):
    """The fuzzer as the powertrain of a renewing route provider: valid states, mutated ones among them."""

    def __init__(self, args):
        super().__init__(args)
        self.pub_state = self.node.create_publisher(PowertrainState, TOPIC_STATE, QOS_STREAM)
        self.routes: list[RoutePrediction] = []
        self.node.create_subscription(RoutePrediction, TOPIC_ROUTE, self.routes.append, QOS_ROUTE)
        self.k = 0
        self.route_id = args.route_id

    def valid_state(self) -> None:
        s = PowertrainState()
        s.header.stamp = stamp_of(float(self.k))
        s.route_id, s.step, s.speed, s.soc = self.route_id, self.k, 15.0, 0.8
        self.pub_state.publish(s)
        self.k += 1

    def steps(self, n: int) -> list:
        """n valid states, one every 20 ms; the start steps of the routes that came meanwhile."""
        n0 = len(self.routes)
        for _ in range(n):
            self.valid_state()
            self.spin(0.02)
        self.spin(0.5)
        return [m.start_step for m in self.routes[n0:]]

    def send(self, kind, muts, rng):
        m = PowertrainState()
        m.header.stamp = stamp_of(float(self.k))
        m.route_id, m.step, m.speed, m.soc = self.route_id, max(self.k - 1, 0), 15.0, 0.8
        self.apply(m, muts, float(self.k), self.k, self.route_id, rng)
        if m.route_id == self.route_id and not m.finished and m.step > self.args.steps:
            self.invalid("powertrain_state")
        self.pub_state.publish(m)

    def valid_traffic(self) -> None:
        self.valid_state()

    def run(self) -> dict:
        a, out = self.args, self.out
        if not self.spin_until(lambda: self.routes, 60.0):
            raise RuntimeError("no route from the provider")
        out["routes_before"] = self.steps(40)

        self.storm({"state": (1, STATE)}, a.messages, self.send)
        self.spin(1.0)
        for target in a.param_nodes:
            out["param_sets"][target] = self.fuzz_parameters(target, a.params, offset=1)
        out["k_after"] = self.k
        out["routes_after"] = self.steps(40)
        self.spin(1.5)
        return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("target", choices=["planner", "sim", "route"])
    ap.add_argument("drive", nargs="?", default="")
    ap.add_argument("--messages", type=int, default=10000)
    ap.add_argument("--params", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--param-nodes", default="", help="comma-separated node names (default: the target's)")
    ap.add_argument("--route-id", type=int, default=1)
    ap.add_argument("--steps", type=int, default=600, help="route: the provider's drive length, steps")
    ap.add_argument("--drive-steps", type=int, default=4000, help="sim: the simulator's drive length, steps")
    ap.add_argument("--pin", default="", help="comma-separated parameters put back to their value at once after "
                                              "each accepted set (the simulator's max_rate: unlimited, the drive "
                                              "would end before the phase does)")
    a = ap.parse_args()
    default = {"planner": "ems_planner", "sim": "ems_powertrain_sim", "route": "ems_route_provider"}[a.target]
    a.param_nodes = [x for x in (a.param_nodes or default).split(",") if x]
    a.pin = [x for x in a.pin.split(",") if x]
    rclpy.init()
    f = {"planner": PlannerFuzz, "sim": SimFuzz, "route": RouteFuzz}[a.target](a)
    t0 = time.monotonic()
    try:
        out = f.run()
    except Exception as exc:  # noqa: BLE001 - reported in the JSON, the test fails on it
        out = f.out
        out["errors"].append(f"{type(exc).__name__}: {exc}")
    out["wall_s"] = round(time.monotonic() - t0, 1)
    out["diagnostics"] = f.diag
    out["rejections"] = {k: sorted(v)[:50] for k, v in f.rejections.items()}
    out["distinct_rejections"] = {k: len(v) for k, v in f.rejections.items()}
    print(json.dumps(out, default=str))
    f.node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

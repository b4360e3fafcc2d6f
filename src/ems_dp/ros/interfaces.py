"""QoS profiles and message <-> core conversions shared by the ems_dp nodes (topic names: contract.py)."""
from __future__ import annotations

import array
import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ems_dp_msgs.msg import DriverDemand, PowertrainState, RoutePrediction, SetPoint
from ems_dp_msgs.msg import Plan as PlanMsg
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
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
    Mode,
    PlanStatus,
)
from ems_dp.contract import DriverDemand as DriverDemandData
from ems_dp.contract import SetPoint as SetPointData
from ems_dp.plan import Plan

# topic -> (ROS type name, message class); what the recorder logs by default
TOPIC_TYPES = {
    TOPIC_ROUTE: ("ems_dp_msgs/msg/RoutePrediction", RoutePrediction),
    TOPIC_BATTERY: ("sensor_msgs/msg/BatteryState", BatteryState),
    TOPIC_SETPOINT: ("ems_dp_msgs/msg/SetPoint", SetPoint),
    TOPIC_DEMAND: ("ems_dp_msgs/msg/DriverDemand", DriverDemand),
    TOPIC_PLAN: ("ems_dp_msgs/msg/Plan", PlanMsg),
    TOPIC_STATE: ("ems_dp_msgs/msg/PowertrainState", PowertrainState),
    TOPIC_CLOCK: ("rosgraph_msgs/msg/Clock", Clock),
    TOPIC_DIAGNOSTICS: ("diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray),
}

# Latched: late joiners (a restarted planner, the recorder) get the last route / plan.
QOS_LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
# Streams (battery state, demand, set-points, powertrain state): every message matters (a step's demand,
# its set-point, the bag), so nothing is overwritten: a subscriber that falls behind (a starved recorder)
# holds the publisher back instead. With KEEP_LAST 50 a recorder starved by other processes lost 60 of
# 300 battery states in the middle of a drive.
QOS_STREAM = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_ALL)
# Routes: latched, and the last 10 kept for a subscriber that has not acknowledged them (a recorder that
# lags 10 steps behind a lockstep loop renewing every 10 steps would otherwise lose predictions)
QOS_ROUTE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
# A subscriber that needs only the newest message of a stream (the route provider following the car):
# a backlog (a state every step while it was busy) would only delay its parameter services
QOS_LATEST = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                        history=HistoryPolicy.KEEP_LAST)
# Each step's record (the powertrain state: what ran, and whether on the fallback) and the planner's
# set-points: their publishers keep the last RECORD_HISTORY for late joiners, so that a recorder restarted
# after a crash, or one that discovers a restarted planner a few seconds late, still gets those steps. Not
# more, and not on the planner's inputs (battery state, demand): a volatile subscriber that matches a
# writer with a long transient-local history (Fast DDS, Jazzy) waited 45-57 s for its first message when
# the history held ~4000 (a planner restarted at step 3840 of the 2 h drive drove the rest on the
# fallback, tests/ros_chaos.py --schedule planner@3840). The nodes' own subscriptions stay volatile.
RECORD_HISTORY = 300
QOS_RECORD = QoSProfile(depth=RECORD_HISTORY, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
TOPIC_QOS = {TOPIC_ROUTE: QOS_ROUTE, TOPIC_PLAN: QOS_LATCHED, TOPIC_STATE: QOS_RECORD, TOPIC_SETPOINT: QOS_RECORD}


def qos_for(topic: str) -> QoSProfile:
    """What the topic's publisher offers (and the recorder asks for)."""
    return TOPIC_QOS.get(topic, QOS_STREAM)


def record_qos(topic: str) -> QoSProfile:
    """The recorder's subscription: the topic's reliability and durability, history KEEP_ALL, so that a
    recorder that falls behind for a moment (a chunk being compressed) queues messages instead of letting
    the newest overwrite the oldest."""
    q = qos_for(topic)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=q.reliability, durability=q.durability)


def unmatched(publishers, need: int) -> str:
    """'' if every publisher has at least `need` subscribers matched, else which have how many. What a
    publisher sends before a subscriber (a recorder) is matched never reaches it, hence the nodes'
    `min_subscribers`."""
    short = [f"{p.topic_name} {p.get_subscription_count()}" for p in publishers if p.get_subscription_count() < need]
    return f"fewer than min_subscribers={need} matched: {', '.join(short)}" if short else ""


def wait_matched(publishers, need: int, timeout: float, stop=None) -> str:
    """Wait (at most `timeout` s, or until the threading.Event `stop`) until unmatched(...) is ''; returns
    what is still unmatched ('' once all are)."""
    end = time.monotonic() + timeout
    while (why := unmatched(publishers, need)) and time.monotonic() < end and not (stop and stop.is_set()):
        time.sleep(0.01)
    return why


def to_time(seconds: float) -> Time:
    sec = int(np.floor(seconds))
    return Time(sec=sec, nanosec=int(round((seconds - sec) * 1e9)) % 1_000_000_000)


def to_seconds(t: Time) -> float:
    return t.sec + t.nanosec * 1e-9


def f64(a) -> array.array:
    """numpy -> array('d') without a Python-level loop."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


def u8(a) -> array.array:
    out = array.array("B")
    out.frombytes(np.ascontiguousarray(a, dtype=np.uint8).tobytes())
    return out


def view(a) -> np.ndarray:
    """array.array / sequence field -> numpy view (float64 fields arrive as array.array)."""
    if isinstance(a, array.array):
        return np.frombuffer(a, dtype=np.float64 if a.typecode == "d" else np.uint8)
    return np.asarray(a)


def plan_to_msg(plan: Plan, plan_id: int, route_id: int, trigger: str, stamp: float, route_stamp: float,
                prices=None) -> PlanMsg:
    """prices: the equivalence factor along the plan (per step; None: left empty)."""
    m = PlanMsg()
    m.header.stamp = to_time(stamp)
    m.route_id = int(route_id)
    m.plan_id = int(plan_id)
    m.start_step = int(plan.start_step)
    m.time_step = float(plan.dt)
    m.status = PlanStatus(plan.status).code
    m.message = plan.message
    m.trigger = str(trigger)
    m.route_stamp = to_time(route_stamp)
    m.solve_time = float(plan.solve_seconds)
    m.soc_initial = float(plan.soc[0])
    m.soc_target = float(plan.soc_target)
    m.soc_target_used = float(plan.soc_target_used)
    m.fuel_predicted = float(plan.fuel_total)
    m.gear = u8(plan.gear)
    m.mode = u8(plan.mode)
    m.engine_torque = f64(plan.t_ice)
    m.motor_torque = f64(plan.t_em)
    m.soc = f64(plan.soc)
    m.fuel = f64(plan.fuel)
    m.flags = u8(plan.flags)
    if prices is not None:
        m.equivalence_factor = f64(prices)
    return m


def setpoint_to_msg(sp: SetPointData, stamp: float) -> SetPoint:
    m = SetPoint()
    m.header.stamp = to_time(stamp)
    m.route_id = int(sp.route_id)
    m.plan_id = int(sp.plan_id)
    m.step = int(sp.step)
    m.gear = int(sp.gear)
    m.mode = int(sp.mode)
    m.clutch_closed = sp.engine_on
    m.engine_on = sp.engine_on
    m.engine_torque = float(sp.t_ice)
    m.motor_torque = float(sp.t_em)
    m.soc_predicted = float(sp.soc_predicted)
    m.equivalence_factor = float(sp.equivalence_factor)
    m.demand_power = float(sp.demand_power)
    m.decision = int(sp.decision)
    return m


def setpoint_from_msg(m: SetPoint) -> SetPointData:
    """A received set-point; an unknown mode stays an int, for the simulator's check to refuse."""
    mode = int(m.mode)
    known = mode in Mode._value2member_map_
    return SetPointData(step=int(m.step), gear=int(m.gear), mode=Mode(mode) if known else mode,
                        t_ice=float(m.engine_torque), t_em=float(m.motor_torque), soc_predicted=float(m.soc_predicted),
                        plan_id=int(m.plan_id), route_id=int(m.route_id),
                        equivalence_factor=float(m.equivalence_factor), demand_power=float(m.demand_power),
                        decision=int(m.decision))


def demand_to_msg(d: DriverDemandData, route_id: int, stamp: float) -> DriverDemand:
    m = DriverDemand()
    m.header.stamp = to_time(stamp)
    m.route_id = int(route_id)
    m.step = int(d.step)
    m.wheel_power = float(d.power)
    m.speed = float(d.speed)
    m.stopped = bool(d.stopped)
    m.air_density = float(d.air_density)
    return m


def status(name: str, level: int, message: str, values: dict) -> DiagnosticStatus:
    s = DiagnosticStatus()
    s.level = level if isinstance(level, bytes) else bytes([level])  # byte field: OK = b"\x00"
    s.name = name
    s.message = message
    s.hardware_id = "ems_dp"
    s.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    return s

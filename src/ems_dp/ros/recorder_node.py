"""Recorder node: logs every ems_dp topic to a rosbag2-compatible MCAP bag.

Raw (serialized CDR) subscriptions, so nothing is decoded and re-encoded; chunked, compressed (zstd by
default); a chunk is closed at least every `flush_period` s, so a killed recorder loses at most that much
(`ems-dp bag repair` re-indexes such a bag); closed cleanly (index, summary, metadata.yaml) on SIGINT or
SIGTERM. Topics are the contract's relative names; the bag holds them resolved in the node's namespace.
"""
from __future__ import annotations

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.event_handler import SubscriptionEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from ems_dp.contract import TOPIC_DIAGNOSTICS
from ems_dp.errors import EmsDpError
from ems_dp.recording.bag import COMPRESSION, BagWriter, full_definition, qos_yaml
from ems_dp.ros.interfaces import TOPIC_TYPES, qos_for, record_qos, status
from ems_dp.ros.params import choice, declarer, float_range, int_range, text
from ems_dp.ros.runner import run_node


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_recorder", **kwargs)
        dp = declarer(self)
        dp("bag", "", text("bag directory to create ('' = bags/ems_dp_<time>)", read_only=True))
        dp("topics", list(TOPIC_TYPES), text(f"topics to record, of: {', '.join(TOPIC_TYPES)}", read_only=True))
        dp("chunk_size", 1 << 20, int_range("bytes per MCAP chunk", 1 << 10, 1 << 30, read_only=True))
        dp("compression", "zstd", text("chunk compression", tuple(COMPRESSION), read_only=True))
        dp("flush_period", 2.0, float_range("s between forced chunk closes (0 = only when full): "
                                            "what a killed recorder can lose", 0.0, 3600.0))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        unknown = [t for t in gp("topics") if t not in TOPIC_TYPES]
        if unknown:
            raise EmsDpError(f"parameter 'topics': unknown topic(s) {', '.join(unknown)} "
                             f"(known: {', '.join(TOPIC_TYPES)})")
        compression = choice(self, "compression", tuple(COMPRESSION))
        path = gp("bag") or time.strftime("bags/ems_dp_%Y%m%d_%H%M%S")
        try:
            self.writer = BagWriter(path, chunk_size=gp("chunk_size"), compression=compression)
        except (FileExistsError, OSError) as exc:
            raise EmsDpError(f"parameter 'bag': {exc}") from None
        self.counts: dict[str, int] = {}
        self.lost: dict[str, int] = {}        # messages DDS reports lost before the recorder took them
        self._lost_detection = True
        for topic in gp("topics"):
            type_name, cls = TOPIC_TYPES[topic]
            q = qos_for(topic)
            name = self.resolve_topic_name(topic)      # the bag holds the resolved (namespaced) name
            self.writer.add_topic(name, type_name, full_definition(type_name),
                                  qos_yaml(q.reliability == ReliabilityPolicy.RELIABLE,
                                           q.durability == DurabilityPolicy.TRANSIENT_LOCAL, q.depth,
                                           q.history == HistoryPolicy.KEEP_ALL))
            self.counts[name] = 0
            self.lost[name] = 0
            self._subscribe(cls, topic, name)
        self._pub_diag = self.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)
        self.create_timer(1.0, self._diagnostics, clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"recording {len(self.writer.topics)} topics to {path}")
        self._last_flush = time.monotonic()

    def _subscribe(self, cls, topic: str, name: str) -> None:
        def on_lost(info, t=name):
            self.lost[t] += int(info.total_count_change)
            self.get_logger().error(f"{t}: {info.total_count_change} message(s) lost before recording",
                                    throttle_duration_sec=2.0)
        try:
            events = SubscriptionEventCallbacks(message_lost=on_lost)
            self.create_subscription(cls, topic, lambda data, t=name: self._on_msg(t, data), record_qos(topic),
                                     raw=True, event_callbacks=events)
        except UnsupportedEventTypeError:     # an RMW without the message-lost event: record, say so
            self._lost_detection = False
            self.create_subscription(cls, topic, lambda data, t=name: self._on_msg(t, data), record_qos(topic),
                                     raw=True)

    def _diagnostics(self) -> None:
        lost = sum(self.lost.values())
        arr = DiagnosticArray()
        arr.status = [status("ems_dp: recorder", DiagnosticStatus.ERROR if lost else DiagnosticStatus.OK,
                             f"{lost} message(s) lost" if lost else "recording",
                             {"bag": str(self.writer.dir), "messages": sum(self.counts.values()),
                              "lost": lost, "lost_detection": self._lost_detection,
                              **{f"lost {t}": n for t, n in self.lost.items() if n}})]
        self._pub_diag.publish(arr)

    def _on_msg(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, data, time.time_ns())
        self.counts[topic] = self.counts.get(topic, 0) + 1
        period = self.get_parameter("flush_period").value
        if period > 0 and time.monotonic() - self._last_flush > period:
            self.writer.flush()
            self._last_flush = time.monotonic()

    def received_count(self) -> int:
        """Messages taken so far (run_node drains until this stops changing before the bag is closed)."""
        return sum(self.counts.values())

    def close(self) -> None:
        """Close the bag (index, summary, metadata.yaml with the lost-message counts); called at exit."""
        lost = sum(self.lost.values())
        self.writer.close({"messages_lost": lost, "messages_lost_by_topic": json.dumps(self.lost),
                           "lost_detection": self._lost_detection})
        log = self.get_logger().error if lost else self.get_logger().info
        log(f"bag closed: {self.writer.dir} ({sum(self.counts.values())} messages, {lost} lost)")


def main(args=None) -> int:
    # drain what is already queued before the bag is closed
    return run_node(RecorderNode, "ems_recorder", args)


if __name__ == "__main__":
    sys.exit(main())

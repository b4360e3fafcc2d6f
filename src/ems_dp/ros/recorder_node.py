"""Recorder node: logs every ems_dp topic to a rosbag2-compatible MCAP bag.

Raw (serialized CDR) subscriptions, so nothing is decoded and re-encoded; chunked, zstd-compressed;
a chunk is closed at least every `flush_period` s, so a killed recorder loses at most that much
(`ems-dp bag repair` re-indexes such a bag); closed cleanly (index, summary, metadata.yaml) on
SIGINT or SIGTERM.
"""
from __future__ import annotations

import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..bag import BagWriter, full_definition, qos_yaml
from .interfaces import TOPIC_TYPES, qos_for

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_recorder", **kwargs)
        self.declare_parameter("bag", "")
        self.declare_parameter("topics", list(TOPIC_TYPES))
        self.declare_parameter("chunk_size", 1 << 20)
        self.declare_parameter("compression", "zstd")
        self.declare_parameter("flush_period", 2.0)
        path = self.get_parameter("bag").value or time.strftime("bags/ems_dp_%Y%m%d_%H%M%S")
        self.writer = BagWriter(path, chunk_size=self.get_parameter("chunk_size").value,
                                compression=self.get_parameter("compression").value)
        self.counts: dict[str, int] = {}
        for topic in self.get_parameter("topics").value:
            if topic not in TOPIC_TYPES:
                self.get_logger().error(f"unknown topic {topic}: not recorded")
                continue
            type_name, cls = TOPIC_TYPES[topic]
            q = qos_for(topic)
            self.writer.add_topic(topic, type_name, full_definition(type_name),
                                  qos_yaml(q.reliability == ReliabilityPolicy.RELIABLE,
                                           q.durability == DurabilityPolicy.TRANSIENT_LOCAL, q.depth))
            self.create_subscription(cls, topic, lambda data, t=topic: self._on_msg(t, data), q, raw=True)
        self.get_logger().info(f"recording {len(self.writer.topics)} topics to {path}")
        # close a chunk every flush_period (wall s): a killed recorder loses at most that much
        self._last_flush = time.monotonic()
        self.flush_period = self.get_parameter("flush_period").value

    def _on_msg(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, data, time.time_ns())
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.flush_period > 0 and time.monotonic() - self._last_flush > self.flush_period:
            self.writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        self.writer.close()
        self.get_logger().info(f"bag closed: {self.writer.dir} ({sum(self.counts.values())} messages)")


def main(args=None) -> int:
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = {"flag": False}

    def _stop(signum, frame):
        stop["flag"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    node = RecorderNode()
    try:
        while not stop["flag"] and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
        # drain what is already queued
        end = time.monotonic() + 0.3
        while time.monotonic() < end and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.02)
    finally:
        node.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Recorder node: logs every ems_dp topic to a rosbag2-compatible MCAP bag.

Raw (serialized CDR) subscriptions, so nothing is decoded and re-encoded; chunked, compressed (zstd by
default); a chunk is closed at least every `flush_period` s, so a killed recorder loses at most that much
(`ems-dp bag repair` re-indexes such a bag); closed cleanly (index, summary, metadata.yaml) on SIGINT or
SIGTERM. Topics are the contract's relative names; the bag holds them resolved in the node's namespace.
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from ..bag import COMPRESSION, BagWriter, full_definition, qos_yaml
from ..errors import EmsDpError
from .interfaces import TOPIC_TYPES, qos_for
from .params import choice, float_range, int_range, text
from .runner import run_node


class RecorderNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ems_recorder", **kwargs)
        dp = self.declare_parameter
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
        for topic in gp("topics"):
            type_name, cls = TOPIC_TYPES[topic]
            q = qos_for(topic)
            name = self.resolve_topic_name(topic)      # the bag holds the resolved (namespaced) name
            self.writer.add_topic(name, type_name, full_definition(type_name),
                                  qos_yaml(q.reliability == ReliabilityPolicy.RELIABLE,
                                           q.durability == DurabilityPolicy.TRANSIENT_LOCAL, q.depth))
            self.create_subscription(cls, topic, lambda data, t=name: self._on_msg(t, data), q, raw=True)
        self.get_logger().info(f"recording {len(self.writer.topics)} topics to {path}")
        self._last_flush = time.monotonic()

    def _on_msg(self, topic: str, data: bytes) -> None:
        self.writer.write(topic, data, time.time_ns())
        self.counts[topic] = self.counts.get(topic, 0) + 1
        period = self.get_parameter("flush_period").value
        if period > 0 and time.monotonic() - self._last_flush > period:
            self.writer.flush()
            self._last_flush = time.monotonic()

    def close(self) -> None:
        """Close the bag (index, summary, metadata.yaml); called by the runner at exit."""
        self.writer.close()
        self.get_logger().info(f"bag closed: {self.writer.dir} ({sum(self.counts.values())} messages)")


def main(args=None) -> int:
    # drain what is already queued before the bag is closed
    return run_node(RecorderNode, "ems_recorder", args, linger=0.3)


if __name__ == "__main__":
    sys.exit(main())

"""Test helper, run in its own process with the ROS environment: exits 0 once /clock (in the namespace
given, if any) has passed argv[1] seconds, 1 after argv[2] wall seconds without."""
import sys
import time

import rclpy
from rosgraph_msgs.msg import Clock

from ems_dp.contract import TOPIC_CLOCK
from ems_dp.ros.interfaces import QOS_STREAM


def main() -> int:
    after, timeout = float(sys.argv[1]), float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("ems_wait_clock")
    seen = []
    node.create_subscription(Clock, TOPIC_CLOCK, lambda m: seen.append(m.clock.sec + m.clock.nanosec * 1e-9),
                             QOS_STREAM)
    end = time.monotonic() + timeout
    try:
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
            if seen and seen[-1] > after:
                return 0
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())

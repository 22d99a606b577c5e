"""A bare rclpy echo node (``python -m pcr_ros.bench.echo_node``): ``echo_in`` (PointStamped) is republished
on ``echo_out`` unchanged, with the QoS of the pcr nodes (best-effort keep-last 1 in, reliable out).

No GC control, no work: the floor of this machine's rclpy message path, measured beside the real
nodes by ``pcr bench jitter``.
"""

from __future__ import annotations

import sys


def main() -> int:
    import rclpy
    from geometry_msgs.msg import PointStamped
    from rclpy.executors import ExternalShutdownException

    from pcr_ros.node_common import input_qos, output_qos

    rclpy.init()
    try:
        node = rclpy.create_node("echo_node")
        pub = node.create_publisher(PointStamped, "echo_out", output_qos(1))
        node.create_subscription(PointStamped, "echo_in", pub.publish, input_qos(1))
        node.get_logger().info("ready")
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

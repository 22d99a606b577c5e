"""What ``ros2 topic pub --once <topic> geometry_msgs/msg/Point "{x: .., y: .., z: ..}"`` does in Jazzy
(ros2cli 0.32, ros2topic/verb/pub.py and ros2cli/node/direct.py), for a machine without the ``ros2``
CLI: a fresh process and node (``_ros2cli_<pid>``, no parameter services) that spins 0.5 s first
(DirectNode), a publisher with the ``default`` QoS preset (reliable, volatile, keep-last 10), a wait
for one matching subscription polled every 0.1 s, one publication, then 0.1 s alive (``--keep-alive``)
and exit. Usage: python ros2topic_pub_once.py TOPIC X Y Z [KEEP_ALIVE_S] (``--keep-alive``, default 0.1)
"""

import os
import sys
import time

import rclpy
from geometry_msgs.msg import Point
from rclpy.parameter import Parameter
from rclpy.qos import QoSPresetProfiles


def main(topic: str, x: float, y: float, z: float, keep_alive: float = 0.1) -> int:
    rclpy.init()
    node = rclpy.create_node(
        f"_ros2cli_{os.getpid()}",
        start_parameter_services=False,
        parameter_overrides=[
            Parameter("use_sim_time", value=False),
            Parameter("start_type_description_service", value=True),
        ],
        automatically_declare_parameters_from_overrides=True,
    )
    done = []
    timer = node.create_timer(0.5, lambda: done.append(True))
    while not done:
        rclpy.spin_once(node)
    node.destroy_timer(timer)
    pub = node.create_publisher(Point, topic, QoSPresetProfiles.get_from_short_key("default"))
    while pub.get_subscription_count() < 1:
        time.sleep(0.1)
    pub.publish(Point(x=x, y=y, z=z))
    time.sleep(keep_alive)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], *(float(v) for v in sys.argv[2:6])))

"""inverse_node's integral correction from ``platform_position_sampled`` over real DDS (the installed
executable in its own process): the probe plays the plant, answering each stamped target (waited for by
its stamp on tension_state) with a sample stamped with an instant inside that target's hold, and at the
same time a stamp-paired ``platform_position`` of the opposite error. The correction must follow the
samples against the path only (``LoopCorrection.measure_sampled``): parallel to their error, never to
the stamp-paired one's. Nothing is timed: each sample is sent after the answer it shows arrived."""

from __future__ import annotations

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_services import Ops, _correction_mm, _node

pytestmark = pytest.mark.ros

E = np.array([5e-4, -3e-4, 2e-4])  # the error of every sample against its (static) target, m


def _point(probe, topic_pub, p, stamp_ns: int):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped

    msg = PointStamped()
    msg.header.stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    msg.header.frame_id = "pcr_base"
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
    topic_pub.publish(msg)


def test_the_integral_steps_on_platform_position_sampled_not_on_platform_position(domain, probe, model):
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/path_feedback"
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    sampled = probe.node.create_publisher(PointStamped, f"{ns}/platform_position_sampled", qos)
    stamped = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    with _node(
        domain, ns, feedback_enabled=True, feedback_timeout=5.0, command_timeout=0.0, max_slew_rate=200.0
    ) as inv:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), inv.log
        assert probe.wait_for_subscriber(sampled) and probe.wait_for_subscriber(stamped), inv.log
        p = _targets(model, 1)[0]
        steps = 0
        for _ in range(40):
            key = ops.send(p)
            ops.answer(key)  # the command shows this target from here on
            ns_stamp = key[0] * 1_000_000_000 + key[1]
            _point(probe, stamped, p + 3 * E, ns_stamp)  # stamp-paired: superseded by the samples
            _point(probe, sampled, p - E, ns_stamp + 5_000_000)  # 5 ms into the target's hold
            steps += 1
            c = _correction_mm(ops.wait_diag(lambda lv, m, v: int(v["path_measurements"]) >= steps)[2])
            if np.abs(c).max() > 0.3:
                break
        _, _, v = ops.wait_diag(lambda lv, m, v: int(v["measurements"]) >= steps)
        c = _correction_mm(v) * 1e-3
        # a positive multiple of the samples' error (each step min(gain dt, 0.5) x E), rounded to 1 um
        assert np.abs(c).max() > 3e-4, (c, inv.log[-2000:])
        scale = float(c @ E) / float(E @ E)
        assert scale > 0, (c, E)
        np.testing.assert_allclose(c, scale * E, atol=1.5e-6)
        assert v["late_compiles"] == "0" and v["late_imports"] == "0", v.get("late_first")
        assert inv.stop() == 0

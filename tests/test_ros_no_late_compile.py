"""Nothing compiles or imports after start-up (issue 20): inverse_node, simulator_node and
trajectory_node run as processes over DDS; the probe drives every input path and parameter switch of
inverse_node after its start-up (point, stamped, pose, their sequences, a point right after a pose, a
pose after a pose, every mode, feedback on, a bounds change), then each node's /diagnostics must say
``late_compiles == 0`` and ``late_imports == 0`` (pcr_core.warmup.LateWork, armed by run_nodes), and
no target failed (an armed kernel refuses a specialisation it was not warmed up for: ``failed``)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id
from pcr_ros.inverse_node import STAMPED_PRIORITY_S

pytestmark = pytest.mark.ros

MODEL_PATH = os.environ.get("PCR_TEST_MODEL_PATH", "")
NS = "/nolate"
NODES = ("inverse_node", "simulator_node", "trajectory_node")


def _quat(angle_rad: float, axis=(0.0, 0.0, 1.0)):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    s = np.sin(angle_rad / 2)
    return (*(s * a), np.cos(angle_rad / 2))


def test_no_compile_and_no_import_after_start_up_on_any_input_path():
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Point, PointStamped, PoseStamped
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pcr_core import InverseModel

    model = InverseModel.load(MODEL_PATH or None)
    mid = 0.5 * (model.domain.lo + model.domain.hi)
    domain = random_domain_id()
    probe = Probe(domain, "nolate_probe")
    n = probe.node
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    diags, states = [], []
    n.create_subscription(DiagnosticArray, "/diagnostics", diags.append, qos)
    n.create_subscription(JointState, f"{NS}/tension_state", states.append, qos)
    pub_point = n.create_publisher(Point, f"{NS}/target", qos)
    pub_stamped = n.create_publisher(PointStamped, f"{NS}/target_stamped", qos)
    pub_pose = n.create_publisher(PoseStamped, f"{NS}/target_pose", qos)
    setp = n.create_client(SetParameters, f"{NS}/inverse_node/set_parameters")
    procs = [
        NodeProcess(
            "inverse_node",
            domain,
            {
                "model_path": MODEL_PATH,
                "mode": "ann",
                "diagnostics_period": 0.2,
                "command_timeout": 0.0,
                # every target answered at any load (a late compile is counted whatever the budget)
                "max_solve_time": 10.0,
            },
            namespace=NS,
        ),
        NodeProcess("simulator_node", domain, {"diagnostics_period": 0.2}, namespace=NS),
        # its setpoints go elsewhere (the probe's targets must not be silenced by stamped priority);
        # it still hears the simulator's measurements and the inverse's tension_state
        NodeProcess(
            "trajectory_node",
            domain,
            {"cycles": 0, "rate_hz": 50.0, "diagnostics_period": 0.2, "model_path": MODEL_PATH},
            namespace=NS,
            remaps={
                "target": "traj/target",
                "target_stamped": "traj/target_stamped",
                "target_pose": "traj/target_pose",
            },
        ),
    ]

    def latest(node: str) -> dict:
        for arr in reversed(diags):
            for st in arr.status:
                if st.name.startswith(f"{NS}/{node}"):
                    return {kv.key: kv.value for kv in st.values}
        return {}

    def answered(stamp) -> bool:
        return any((s.header.stamp.sec, s.header.stamp.nanosec) == (stamp.sec, stamp.nanosec) for s in states)

    def send(p, quat=None, stamped=True):
        """Publish one target; a stamped one (point or pose) is waited for by its stamp on
        tension_state, a plain Point by inverse_node's received count."""
        sent[0] += 1
        stamp = n.get_clock().now().to_msg()
        if quat is not None:
            msg = PoseStamped()
            msg.header.stamp, msg.header.frame_id = stamp, "pcr_base"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in p)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = (float(v) for v in quat)
            pub_pose.publish(msg)
        elif stamped:
            msg = PointStamped()
            msg.header.stamp, msg.header.frame_id = stamp, "pcr_base"
            msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
            pub_stamped.publish(msg)
        else:
            # stamped targets win for STAMPED_PRIORITY_S after the last one: a plain Point waits it out
            probe.spin_for(STAMPED_PRIORITY_S + 0.3)
            before = int(latest("inverse_node").get("received", "0"))
            pub_point.publish(Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))
            assert probe.spin_until(
                lambda: int(latest("inverse_node").get("received", "0")) > before, ANSWER_S
            )
            return
        assert probe.spin_until(lambda: answered(stamp), ANSWER_S), procs[0].log[-3000:]

    sent = [0]

    def set_params(**values):
        req = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        res = probe.call(setp, req, resend_after=10)
        assert all(r.successful for r in res.results), [r.reason for r in res.results]

    try:
        assert probe.spin_until(lambda: all(latest(x) for x in NODES), STARTUP_S), "\n".join(
            p.log[-2000:] for p in procs
        )
        for pub in (pub_point, pub_stamped, pub_pose):
            assert probe.wait_for_subscriber(pub)
        step = np.array([3e-4, 0.0, 0.0])
        tilt = _quat(0.02, (1.0, 0.0, 0.0))
        for mode in ("ann", "ann+refine", "physics"):
            set_params(mode=mode)
            send(mid, stamped=False)  # point, cold
            send(mid + step, stamped=False)  # point, tracking
            for k in range(3):  # a stamped sequence
                send(mid + k * step)
            send(mid, _quat(0.0))  # pose after a point
            send(mid + step, tilt)  # pose after a pose
            send(mid + 2 * step, tilt)  # and again (tracking)
            send(mid + step)  # a point right after a pose
            send(mid + 2 * step, tilt)
            send(mid, stamped=False)  # a plain point after a pose
            far = mid + np.array([0.003, 0.0, 0.0])
            send(far)  # a jump (ann+refine: from the ANN again)
        set_params(feedback_enabled=True)
        for k in range(3):
            send(mid + k * step)
        send(mid + step, tilt)
        set_params(tension_max=18.0)  # a bounds change
        send(mid)
        send(mid + step, tilt)
        set_params(mode="ann")
        send(mid)
        probe.spin_for(1.0)  # the measurements of the last answers reach the simulator and trajectory
        n_diag = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n_diag + 6, ANSWER_S)
        for node in NODES:
            d = latest(node)
            assert d.get("late_compiles") == "0" and d.get("late_imports") == "0", (node, d.get("late_first"))
        inv = latest("inverse_node")
        assert inv["failed"] == "0", procs[0].log[-3000:]
        assert int(inv["received"]) >= sent[0] >= 40
    finally:
        for p in procs:
            p.stop()
        probe.close()

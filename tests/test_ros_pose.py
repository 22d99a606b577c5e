"""Pose targets and a plant that is not the model, over DDS (installed node executables, separate
processes, an in-process probe on a random domain). Verdicts are on stamp-paired or settled
quantities, never on timing.

- physics mode answers a PoseStamped on ``target_pose`` with tensions whose re-simulated pose (the
  test's own forward solve) is the target: position within POSE_POSITION_TOL_M, angle within
  POSE_ANGLE_TOL_RAD (issue 10 acceptance: 0.05 mm, 1e-3 rad);
- malformed quaternions (non-finite, zero norm) are refused and counted, a good one after them answered;
- against config/plant_mismatch.yaml, the integral correction brings the settled error of a held
  target below INTEGRAL_SETTLED_FACTOR x the error without feedback (documented in docs/closed_loop.md).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id

pytestmark = pytest.mark.ros

MODEL_PATH = os.environ.get("PCR_TEST_MODEL_PATH", "")
MISMATCH = str(Path(__file__).resolve().parents[1] / "config" / "plant_mismatch.yaml")
POSE_POSITION_TOL_M = 5e-5
POSE_ANGLE_TOL_RAD = 1e-3
INTEGRAL_SETTLED_FACTOR = 0.1
TILT_RAD = math.radians(1.0)


@pytest.fixture(scope="module")
def probe():
    p = Probe(random_domain_id())
    yield p
    p.close()


@pytest.fixture(scope="module")
def robot():
    from pcr_core import InverseModel

    return InverseModel.load(MODEL_PATH or None).make_robot()


def _centre(robot):
    from pcr_core import InverseModel

    ws = InverseModel.load(MODEL_PATH or None).domain
    return np.array([0.0, 0.0, 0.5 * (ws.lo[2] + ws.hi[2])])


def _pose_msg(p, q, stamp_ns: int, frame="pcr_base"):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.stamp = Time(sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in p)
    m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = (
        float(v) for v in q
    )
    return m


class _Watch:
    """tension_state (keyed by stamp) and the inverse node's /diagnostics counts."""

    def __init__(self, probe, ns):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.states, self.counts = {}, {}
        probe.node.create_subscription(JointState, f"{ns}/tension_state", self._state, qos)
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", lambda a: self._diag(a, ns), 50)

    def _state(self, m):
        self.states[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = np.asarray(m.effort, float)

    def _diag(self, arr, ns):
        for st in arr.status:
            if st.name.startswith(f"{ns}/inverse_node"):
                self.counts = {kv.key: kv.value for kv in st.values}


def _pose_setup(probe, ns, robot):
    """(domain, watch, target_pose publisher, workspace centre) for a test in namespace ``ns``."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    pub = probe.node.create_publisher(
        PoseStamped, f"{ns}/target_pose", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    return probe.context.get_domain_id(), _Watch(probe, ns), pub, _centre(robot)


def test_pose_target_reaches_its_pose_in_physics_mode(probe, robot):
    from scipy.spatial.transform import Rotation

    from pcr_ros.trajectories import orientation_error, tilt_rotation

    ns = "/pose_physics"
    domain, watch, pub, c = _pose_setup(probe, ns, robot)
    poses = [
        (c + [0.002, -0.001, 0.0], tilt_rotation(TILT_RAD, 0.0)),
        (c + [-0.001, 0.002, 0.0005], tilt_rotation(0.7 * TILT_RAD, 2.0)),
        (c + [-0.001, 0.002, 0.0005], tilt_rotation(0.7 * TILT_RAD, 2.5)),
    ]  # orientation only moves
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "mode": "physics",
            "max_slew_rate": 0.0,
            "command_timeout": 0.0,
            "max_solve_time": 5.0,
        },
        namespace=ns,
    ) as inv:
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, STARTUP_S), inv.log
        for i, (p, R) in enumerate(poses):
            stamp = 10_000_000_000 + i
            q = 2.5 * Rotation.from_matrix(R).as_quat()  # not unit: the node normalises
            assert probe.spin_until(
                lambda: stamp in watch.states, ANSWER_S, step=lambda: pub.publish(_pose_msg(p, q, stamp))
            ), inv.log
            T = watch.states[stamp]
            lo, hi = robot.tension_bounds
            assert np.all(T >= lo) and np.all(T <= hi)
            eq = robot.solve(T)  # re-simulated, cold, in this process
            assert eq.converged
            assert np.linalg.norm(eq.position - p) <= POSE_POSITION_TOL_M, (eq.position, p)
            assert float(orientation_error(R, eq.rotation)) <= POSE_ANGLE_TOL_RAD
        assert inv.alive


def _every(period_s, action):
    """A spin_until step that runs ``action`` at most every ``period_s`` (first call at once)."""
    import time

    last = [-1e9]

    def step():
        now = time.monotonic()
        if now - last[0] >= period_s:
            last[0] = now
            action()

    return step


def test_malformed_quaternions_are_refused_and_counted(probe, robot):
    ns = "/pose_bad"
    domain, watch, pub, c = _pose_setup(probe, ns, robot)
    bad = [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (0.0, math.inf, 0.0, 1.0)]
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "mode": "physics",
            "diagnostics_period": 0.2,
            "command_timeout": 0.0,
            "max_solve_time": 5.0,  # the good pose answered at any load (the budget is wall time)
        },
        namespace=ns,
    ) as inv:
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, STARTUP_S), inv.log
        # inputs are latest-wins (keep-last 1): send each bad pose until the node has counted it
        for i, q in enumerate(bad):
            msg = _pose_msg(c, q, 20_000_000_000 + i)
            assert probe.spin_until(
                lambda: int(watch.counts.get("bad_orientation", 0)) > i,
                ANSWER_S,
                step=_every(0.3, lambda: pub.publish(msg)),
            ), watch.counts
        good = 20_000_000_100
        assert probe.spin_until(
            lambda: good in watch.states,
            ANSWER_S,
            step=_every(0.3, lambda: pub.publish(_pose_msg(c, (0.0, 0.0, 0.0, 1.0), good))),
        ), inv.log
        assert int(watch.counts.get("rejected", 0)) == 0 and int(watch.counts.get("unreachable", 0)) == 0
        assert not any(20_000_000_000 + i in watch.states for i in range(len(bad)))
        assert inv.alive


def _settled_error(probe, ns, robot, target, feedback: bool) -> float:
    """Hold ``target`` (re-published at 20 Hz, as a live setpoint stream) until platform_position has
    settled (last 40 measurements within 1e-7 m of each other); the settled distance to the target."""
    from geometry_msgs.msg import Point, PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    domain = probe.context.get_domain_id()
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    from std_msgs.msg import Float64MultiArray

    meas, commands = [], []
    probe.node.create_subscription(Float64MultiArray, f"{ns}/tensions", lambda m: commands.append(1), qos)
    # measurements count once the inverse has answered (before that the plant just sits slack)
    probe.node.create_subscription(
        PointStamped,
        f"{ns}/platform_position",
        lambda m: commands and meas.append((m.point.x, m.point.y, m.point.z)),
        qos,
    )
    pub = probe.node.create_publisher(Point, f"{ns}/target", qos)
    inv = NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "mode": "physics", "max_solve_time": 5.0, "feedback_enabled": feedback},
        namespace=ns,
    )
    sim = NodeProcess("simulator_node", domain, {"robot": MISMATCH, "marker_rate_hz": 0.0}, namespace=ns)
    last = [0.0]

    def step():
        import time

        now = time.monotonic()
        if now - last[0] >= 0.05:
            last[0] = now
            pub.publish(Point(x=float(target[0]), y=float(target[1]), z=float(target[2])))

    def settled():
        if len(meas) < 100:
            return False
        w = np.asarray(meas[-40:])
        return float(np.ptp(w, axis=0).max()) < 1e-7

    try:
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0, STARTUP_S), inv.log
        ok = probe.spin_until(settled, STARTUP_S, step=step)  # (the simulator's start-up included)
        assert ok, (len(meas), inv.log[-2000:], sim.log[-2000:])
        assert inv.alive and sim.alive
    finally:
        inv.stop()
        sim.stop()
    return float(np.linalg.norm(np.asarray(meas[-1]) - target))


def test_integral_correction_beats_the_plant_mismatch(probe, robot):
    target = _centre(robot) + [0.004, -0.003, 0.0]
    open_loop = _settled_error(probe, "/mismatch_open", robot, target, feedback=False)
    closed = _settled_error(probe, "/mismatch_integral", robot, target, feedback=True)
    print(
        f"settled error on the mismatched plant: no feedback {open_loop * 1e3:.4f} mm, integral "
        f"{closed * 1e3:.6f} mm"
    )
    assert open_loop > 1e-4, open_loop  # the mismatch is real (about 0.4 mm here)
    assert closed < INTEGRAL_SETTLED_FACTOR * open_loop, (closed, open_loop)

"""inverse_node and simulator_node as separate processes (their installed executables, found like
``ros2 run`` does), driven over real DDS by an in-process rclpy probe on a random domain.

Bounds: ``POSITION_TOL_M`` is the re-simulated position error allowed for targets inside the shipped
model's workspace (README "ROS 2 nodes" documents it next to the model's own accuracy).
"""

from __future__ import annotations

import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id
from pcr_ros.node_common import WARN_THROTTLE_S

pytestmark = pytest.mark.ros

MODEL_PATH = os.environ.get("PCR_TEST_MODEL_PATH", "")  # '' = the shipped model (what we ship is tested)
POSITION_TOL_M = 2e-3
#: max_solve_time (s) of the physics modes where a test is about the answer, not the budget: the
#: budget is wall time, and with every core busy a solve's wall time is many times its CPU time (a
#: target the default 0.1 s refuses as timed_out under load would never be answered)
UNHURRIED_SOLVE_S = 10.0


@pytest.fixture(scope="module")
def domain():
    return random_domain_id()


@pytest.fixture(scope="module")
def probe(domain):
    p = Probe(domain)
    yield p
    p.close()


@pytest.fixture(scope="module")
def model():
    from pcr_core import InverseModel

    return InverseModel.load(MODEL_PATH or None)


@pytest.fixture(scope="module")
def robot(model):
    return model.make_robot()


def _targets(model, n=6):
    """Targets well inside the training workspace: around the middle of its box."""
    lo, hi = model.domain.lo, model.domain.hi
    mid = 0.5 * (lo + hi)
    rng = np.random.default_rng(7)
    out = []
    while len(out) < n:
        p = mid + rng.uniform(-0.25, 0.25, 3) * (hi - lo)
        if model.in_workspace(p):
            out.append(p)
    return out


class Topics:
    """Probe-side publishers/subscriptions for one node namespace, recording what arrives."""

    def __init__(self, probe, ns):
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Point, PointStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        n = probe.node
        self.probe, self.ns = probe, ns
        self.tensions, self.states, self.positions, self.diagnostics = [], [], [], []
        self.pub_target = n.create_publisher(Point, f"{ns}/target", qos)
        self._qos, self._pub_tensions = qos, None
        n.create_subscription(Float64MultiArray, f"{ns}/tensions", self.tensions.append, qos)
        n.create_subscription(JointState, f"{ns}/tension_state", self.states.append, qos)
        n.create_subscription(PointStamped, f"{ns}/platform_position", self.positions.append, qos)
        n.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 100)

    @property
    def pub_tensions(self):
        """Created on first use: inverse_node reports any other publisher on its ``tensions``."""
        from std_msgs.msg import Float64MultiArray

        if self._pub_tensions is None:
            self._pub_tensions = self.probe.node.create_publisher(
                Float64MultiArray, f"{self.ns}/tensions", self._qos
            )
        return self._pub_tensions

    def target(self, p):
        from geometry_msgs.msg import Point

        self.pub_target.publish(Point(x=float(p[0]), y=float(p[1]), z=float(p[2])))

    def send_tensions(self, values):
        from std_msgs.msg import Float64MultiArray

        msg = Float64MultiArray()
        msg.data = [float(v) for v in values]
        self.pub_tensions.publish(msg)

    def latest_diag(self, node_name: str) -> dict:
        for arr in reversed(self.diagnostics):
            for st in arr.status:
                if st.name.startswith(f"{self.ns}/{node_name}"):
                    return {kv.key: kv.value for kv in st.values}
        return {}


def _answer(topics, p, timeout=ANSWER_S):
    """Publish target p until one tensions message arrives; return it as an array."""
    n0 = len(topics.tensions)
    last = [0.0]

    def step():
        if time.monotonic() - last[0] > 0.5:
            last[0] = time.monotonic()
            topics.target(p)

    assert topics.probe.spin_until(lambda: len(topics.tensions) > n0, timeout, step), "no tensions received"
    return np.asarray(topics.tensions[-1].data)


def _settled(topics, p, timeout=ANSWER_S):
    """Publish target p until the command stops changing (the slew ramp is over); return it.

    Paired by stamp, not by arrival: only ``tension_state`` messages stamped after p was sent count
    (an answer carries its target's receive time, a ramp step its own publication time, and a held
    command re-published while timed out keeps the stamp of the old target it answers, so a backlog
    of those is never taken for p's answer)."""
    _answer(topics, p, timeout)
    end = time.monotonic() + timeout
    sent = []  # clock times (ns) at which p was sent
    while time.monotonic() < end:
        sent.append(topics.probe.node.get_clock().now().nanoseconds)
        topics.target(p)
        topics.probe.spin_for(0.2)
        if len(sent) < 2:
            continue
        recent = [
            np.asarray(s.effort)
            for s in topics.states
            if s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec >= sent[-2]
        ]
        # (a physics re-solve of the same target may move the last bits)
        if len(recent) > 1 and all(np.abs(r - recent[-1]).max() <= 1e-6 for r in recent):
            topics.probe.spin_for(0.05)
            return recent[-1]
    raise AssertionError("the command did not settle")


def _assert_safe(msgs, lo=0.0, hi=20.0):
    for m in msgs:
        t = np.asarray(m.data)
        assert t.shape == (9,) and np.all(np.isfinite(t)), t
        assert np.all(t >= lo) and np.all(t <= hi), t


def test_inverse_node_answers_with_bounded_tensions_that_reach_the_target(domain, probe, model, robot):
    ns = "/inv_answer"
    with NodeProcess("inverse_node", domain, {"model_path": MODEL_PATH}, namespace=ns) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        for p in _targets(model):
            t = _settled(topics, p)  # after the slew ramp
            msg = topics.tensions[-1]
            assert [d.label for d in msg.layout.dim] == ["leg", "tendon"]
            assert t.shape == (9,) and np.all(np.isfinite(t)) and np.all((t >= 0) & (t <= 20)), t
            eq = robot.solve(t)
            assert eq.converged
            err = np.linalg.norm(eq.position - p)
            assert err <= POSITION_TOL_M, f"target {p}: re-simulated error {err * 1e3:.3f} mm"
        probe.spin_until(lambda: len(topics.states) >= len(topics.tensions), ANSWER_S)
        st = topics.states[-1]
        assert list(st.name) == [f"leg{i}_t{j}" for i in range(3) for j in range(3)]
        np.testing.assert_array_equal(st.effort, topics.tensions[-1].data)
        assert st.header.frame_id == "pcr_base"
        assert node.alive
        assert node.stop() == 0, node.log  # Ctrl-C: clean exit


def test_inverse_node_rejects_bad_targets_and_recovers(domain, probe, model):
    ns = "/inv_bad"
    with NodeProcess(
        "inverse_node", domain, {"model_path": MODEL_PATH, "diagnostics_period": 0.2}, namespace=ns
    ) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        good = _targets(model, 1)[0]
        held = _settled(topics, good)
        n_before = len(topics.tensions)
        invalid = [
            (math.nan, 0.0, 0.3),
            (0.0, math.inf, 0.3),
            (0.0, 0.0, -math.inf),
            (1e6, 0.0, 0.0),
            (0.0, -1e300, 0.3),
            (0.0, 0.0, 5.0),
        ]
        rest = np.asarray(model.make_robot().rest_position)
        unreachable = [rest + [0.0, 0.0, 0.05], rest + [0.08, 0.0, -0.02], rest + [0.0, -0.1, -0.05]]
        sent = 5 * (len(invalid) + len(unreachable))
        t_burst = time.monotonic()
        for _ in range(5):
            for p in invalid + unreachable:
                topics.target(p)
                probe.spin_for(0.005)  # paced: "latest wins" (depth 1) may still skip a few

        def refused(d):  # latest wins: a message overwritten before the node took it is skipped instead
            return int(d.get("unreachable", 0)) + int(d.get("rejected", 0)) + int(d.get("skipped", 0))

        # every bad target accounted for by the node, then: nothing but the held command was published
        assert probe.spin_until(lambda: refused(topics.latest_diag("inverse_node")) >= sent, ANSWER_S), (
            topics.latest_diag("inverse_node")
        )
        elapsed = time.monotonic() - t_burst
        for m in topics.tensions[n_before:]:  # only the held command (timeout hold) was re-published
            np.testing.assert_array_equal(m.data, held, "a bad target changed the command")
        assert node.alive, node.log
        t = _answer(topics, good)
        assert np.all(np.isfinite(t))
        _assert_safe(topics.tensions)
        d = topics.latest_diag("inverse_node")
        assert int(d["unreachable"]) >= 1 and int(d["rejected"]) >= 1, d  # both paths taken
        log = node.log
        warnings = len(re.findall(r"\[WARN\].*(rejected|unreachable) target", log))
        # throttled: at most one line per kind every WARN_THROTTLE_S (however long the burst took)
        most = 2 * (math.ceil(elapsed / WARN_THROTTLE_S) + 1)
        assert 1 <= warnings <= min(most, sent - 1), f"warnings not throttled ({warnings}):\n{log}"
        assert node.stop() == 0


def test_simulator_rejects_bad_tension_arrays_and_keeps_its_state(domain, probe, robot):
    ns = "/sim_bad"
    with NodeProcess("simulator_node", domain, {"diagnostics_period": 0.2}, namespace=ns) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_tensions), node.log
        good = np.array([3.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0])
        last = [0.0]

        def resend():
            if time.monotonic() - last[0] > 0.5:
                last[0] = time.monotonic()
                topics.send_tensions(good)

        assert probe.spin_until(lambda: topics.positions, ANSWER_S, resend), node.log
        p_good = topics.positions[-1].point
        expected = robot.solve(good).position
        np.testing.assert_allclose([p_good.x, p_good.y, p_good.z], expected, atol=1e-6)
        assert topics.positions[-1].header.frame_id == "pcr_base"
        # idle again (its diagnostics timer ran after the solve) before the burst of bad arrays
        assert probe.spin_until(
            lambda: topics.latest_diag("simulator_node").get("solved") not in (None, "0"), ANSWER_S
        )
        n_before = len(topics.positions)
        bad = [
            [1.0] * 8,
            [1.0] * 10,
            [],
            [math.nan] + [1.0] * 8,
            [1.0] * 8 + [math.inf],
            [-1.0] + [1.0] * 8,
            [1.0] * 4 + [25.0] + [1.0] * 4,
            [1e308] * 9,
        ]
        t_burst = time.monotonic()
        for _ in range(5):
            for b in bad:
                topics.send_tensions(b)
                probe.spin_for(0.005)

        def accounted(d):  # latest wins: an overwritten message is counted as skipped
            return int(d.get("rejected", 0)) + int(d.get("skipped", 0))

        # every bad array accounted for by the node, then: none moved the simulated robot
        assert probe.spin_until(
            lambda: accounted(topics.latest_diag("simulator_node")) >= 5 * len(bad), ANSWER_S
        ), topics.latest_diag("simulator_node")
        elapsed = time.monotonic() - t_burst
        assert len(topics.positions) == n_before, "a bad tension array moved the simulated robot"
        assert node.alive, node.log
        d = topics.latest_diag("simulator_node")
        assert int(d["rejected"]) >= 1, d
        other = np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0])
        # (best-effort input: re-sent until answered)
        assert probe.handshake(
            lambda: topics.send_tensions(other), lambda: len(topics.positions) > n_before, ANSWER_S
        )
        p = topics.positions[-1].point
        np.testing.assert_allclose([p.x, p.y, p.z], robot.solve(other).position, atol=1e-6)
        for m in topics.positions:
            assert all(math.isfinite(v) for v in (m.point.x, m.point.y, m.point.z))
        warnings = len(re.findall(r"\[WARN\].*rejected", node.log))
        # throttled: one line every WARN_THROTTLE_S at most (however long the burst took)
        assert 1 <= warnings <= math.ceil(elapsed / WARN_THROTTLE_S) + 1, node.log
        assert node.stop() == 0


def _set(probe, clients, **values):
    """SetParameters for one value, SetParametersAtomically for several (all or nothing)."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically
    from rclpy.parameter import Parameter

    single = len(values) == 1
    req = SetParameters.Request() if single else SetParametersAtomically.Request()
    req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    res = probe.call(clients[0] if single else clients[1], req, resend_after=10)
    return res.results if single else [res.result]


def _get(probe, client, *names):
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    res = probe.call(client, GetParameters.Request(names=list(names)), resend_after=10)
    return dict(zip(names, (parameter_value_to_python(v) for v in res.values)))


def test_inverse_node_listens_to_measurements_only_with_feedback(domain, probe):
    """platform_position / platform_position_sampled / platform_pose are subscribed while
    feedback_enabled, and follow the parameter at run time (no executor wake per measurement that
    nobody integrates)."""
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically

    ns = "/inv_listen"
    with NodeProcess("inverse_node", domain, {"model_path": MODEL_PATH}, namespace=ns) as node:

        def count():
            return (
                probe.node.count_subscribers(f"{ns}/platform_position"),
                probe.node.count_subscribers(f"{ns}/platform_position_sampled"),
                probe.node.count_subscribers(f"{ns}/platform_pose"),
            )

        # discovery done (the node's target subscription is seen), and no measurement subscription
        assert probe.spin_until(lambda: probe.node.count_subscribers(f"{ns}/target_stamped") == 1, 60), (
            node.log
        )
        probe.spin_for(0.3)
        assert count() == (0, 0, 0)
        setc = (
            probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters"),
            probe.node.create_client(SetParametersAtomically, f"{ns}/inverse_node/set_parameters_atomically"),
        )
        assert all(r.successful for r in _set(probe, setc, feedback_enabled=True))
        assert probe.spin_until(lambda: count() == (1, 1, 1), ANSWER_S), count()
        assert all(r.successful for r in _set(probe, setc, feedback_enabled=False))
        assert probe.spin_until(lambda: count() == (0, 0, 0), ANSWER_S), count()
        assert node.stop() == 0


def test_inverse_node_refuses_invalid_parameters_with_a_reason(domain, probe, model, robot, tmp_path):
    from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically

    ns = "/inv_params"
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 this is not a model" * 10)
    with NodeProcess("inverse_node", domain, {"model_path": MODEL_PATH}, namespace=ns) as node:
        topics = Topics(probe, ns)
        setc = (
            probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters"),
            probe.node.create_client(SetParametersAtomically, f"{ns}/inverse_node/set_parameters_atomically"),
        )
        getc = probe.node.create_client(GetParameters, f"{ns}/inverse_node/get_parameters")
        names = (
            "mode",
            "tension_min",
            "tension_max",
            "max_slew_rate",
            "qos_depth",
            "model_path",
            "integral_gain",
        )
        before = _get(probe, getc, *names)
        invalid = [
            {"mode": "bogus"},
            {"tension_min": 25.0},  # above the robot's bound / above tension_max
            {"tension_max": 50.0},  # within the declared range, beyond the robot's 20 N
            {"tension_min": 15.0, "tension_max": 10.0},
            {"max_slew_rate": -1.0},
            {"max_slew_rate": math.nan},
            {"max_slew_rate": "fast"},  # wrong type
            {"integral_gain": 1e9},
            {"qos_depth": 20},  # read-only
            {"model_path": str(tmp_path / "missing.npz")},
            {"model_path": str(corrupt)},
        ]
        for change in invalid:
            results = _set(probe, setc, **change)
            assert not any(r.successful for r in results), change
            assert all(r.reason for r in results if not r.successful), change
        assert _get(probe, getc, *names) == before
        assert node.alive, node.log
        # a valid change is applied, and obeyed
        assert all(r.successful for r in _set(probe, setc, tension_max=12.0))
        assert _get(probe, getc, "tension_max")["tension_max"] == 12.0
        for p in _targets(model, 3):
            _answer(topics, p)
        _assert_safe(topics.tensions, 0.0, 12.0)
        assert node.stop() == 0


@pytest.mark.parametrize(
    "override",
    ["mode:=bogus", "tension_max:=50.0", "max_slew_rate:=-5.0", "model_path:=/nonexistent/model.npz"],
)
def test_inverse_node_refuses_invalid_start_up_parameters(domain, override):
    name, value = override.split(":=")
    proc = NodeProcess(
        "inverse_node", domain, {name: value if name in ("mode", "model_path") else float(value)}
    )
    rc = proc.wait(300)  # generous: the imports before the check take minutes with every core busy
    assert rc == 2, proc.log
    assert name in proc.log or "model" in proc.log, proc.log
    proc.stop()


@pytest.mark.parametrize("mode", ["ann+refine", "physics"])
def test_inverse_node_physics_modes_reach_the_target(domain, probe, model, robot, mode):
    ns = "/inv_" + mode.replace("+", "_")
    params = {"model_path": MODEL_PATH, "mode": mode, "max_solve_time": UNHURRIED_SOLVE_S}
    with NodeProcess("inverse_node", domain, params, namespace=ns) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        for p in _targets(model, 3):
            t = _settled(topics, p)
            assert np.all((t >= 0) & (t <= 20))
            err = np.linalg.norm(robot.solve(t).position - p)
            assert err <= 1e-5, f"{mode}: {err * 1e3:.4f} mm"
        assert node.stop() == 0


def _cpu_latency_holders() -> list[int]:
    """Pids of the processes that hold /dev/cpu_dma_latency open (a PM QoS request each)."""
    from pcr_ros.node_common import CpuLatencyRequest

    pids = []
    for fd_dir in Path("/proc").glob("[0-9]*/fd"):
        try:
            if any(os.readlink(fd) == CpuLatencyRequest.PATH for fd in fd_dir.iterdir()):
                pids.append(int(fd_dir.parent.name))
        except OSError:  # gone, or not ours to read
            continue
    return pids


def test_inverse_node_physics_real_time_options(domain, probe, model, robot):
    """The 1 kHz settings (docs/ros.md, "Real-time behaviour"): qos_depth 10 queues a burst of
    targets instead of overwriting them, and cpu_dma_latency_us 0 is held while the node runs
    (reported in /diagnostics; refused with a reason without write access) and released when it ends."""
    from pcr_ros.node_common import CpuLatencyRequest

    before = CpuLatencyRequest.current_us()
    writable = os.access(CpuLatencyRequest.PATH, os.W_OK)
    ns = "/inv_rt"
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "mode": "physics",
            "qos_depth": 10,
            "cpu_dma_latency_us": 0,
            "max_slew_rate": 0.0,
            "diagnostics_period": 0.2,
            "max_solve_time": UNHURRIED_SOLVE_S,  # (every target of the burst answered, at any load)
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        p0 = _targets(model, 1)[0]
        _answer(topics, p0)
        assert probe.spin_until(lambda: "cpu_dma_latency" in topics.latest_diag("inverse_node"), ANSWER_S), (
            node.log
        )
        held = topics.latest_diag("inverse_node")["cpu_dma_latency"]
        if writable:
            assert held == "0 us held" and CpuLatencyRequest.current_us() == 0
        else:
            assert held.startswith("refused: ")
        # a burst of 8 targets published back to back: all answered, none skipped (a depth-1 queue
        # would keep only the newest of those that arrive while the node is busy)
        n0 = len(topics.tensions)
        burst = [p0 + np.array([1e-5 * k, 0.0, 0.0]) for k in range(1, 9)]
        for p in burst:
            topics.target(p)
        # paired by content, never by index (a re-publication of the previous answer may come first)
        answers = {}

        def all_answered():
            for m in topics.tensions[n0:]:
                t = np.asarray(m.data)
                key = t.tobytes()
                if key not in answers:
                    answers[key] = robot.solve(t).position
            return all(any(np.linalg.norm(x - p) <= 1e-6 for x in answers.values()) for p in burst)

        assert probe.spin_until(all_answered, ANSWER_S), (topics.latest_diag("inverse_node"), node.log)
        assert node.stop() == 0
    if writable:
        # released with the process: the system's value again, unless another process on this
        # machine holds a request of its own now or held one before (any other test run beside this)
        assert CpuLatencyRequest.current_us() == before or _cpu_latency_holders() or before == 0, (
            before,
            CpuLatencyRequest.current_us(),
        )


def test_inverse_node_physics_classifies_targets_outside_the_workspace(domain, probe, model, robot):
    """Physics mode: targets outside the reachable workspace are unreachable (classified by the
    workspace hull before solving), nothing is published for them, and good targets still work."""
    from pcr_core.workspace import load_default_workspace

    ws = load_default_workspace(robot)
    lo, hi = ws.bounds
    centre = 0.5 * (lo + hi)
    outside = [
        centre + [0.0, 0.0, 0.004 + (hi[2] - lo[2])],
        centre + [0.02 + (hi[0] - lo[0]), 0.0, 0.0],
        centre + [0.0, -0.02 - (hi[1] - lo[1]), 0.0],
    ]
    assert not ws.contains(np.array(outside), margin=1e-3).any()
    ns = "/inv_ws"
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "mode": "physics",
            "diagnostics_period": 0.2,
            "max_solve_time": UNHURRIED_SOLVE_S,  # (the good targets answered at any load)
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        good = _targets(model, 1)[0]
        held = _settled(topics, good)
        n_before = len(topics.tensions)

        def unreachable():
            return int(topics.latest_diag("inverse_node").get("unreachable", 0))

        for i, p in enumerate(outside):  # each re-sent until counted (latest wins may skip one)
            last = [0.0]

            def resend(p=p):
                if time.monotonic() - last[0] > 0.25:
                    last[0] = time.monotonic()
                    topics.target(p)

            assert probe.spin_until(lambda: unreachable() >= i + 1, ANSWER_S, resend), topics.latest_diag(
                "inverse_node"
            )
        for m in topics.tensions[n_before:]:  # only the held command was re-published
            np.testing.assert_array_equal(m.data, held, "an unreachable target produced a command")
        assert "outside the reachable workspace" in node.log, node.log
        t = _settled(topics, good + [0.0005, 0.0, 0.0])
        assert np.linalg.norm(robot.solve(t).position - (good + [0.0005, 0.0, 0.0])) <= 1e-5
        assert node.stop() == 0


def test_inverse_node_slew_rate_limit(domain, probe, model):
    """Every published step is at most max_slew_rate / hold_rate_hz (whatever the timing), commands
    are really limited, and a long pause banks no step."""
    ns = "/inv_slew"
    rate, hold = 2.0, 50.0  # N/s, Hz
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "max_slew_rate": rate, "hold_rate_hz": hold, "diagnostics_period": 0.2},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        # the steps are taken from zero: the probe must hear the first command (the node publishes
        # only to matched subscribers, and discovery is not symmetric under load)
        assert probe.wait_for_publisher(f"{ns}/tensions"), node.log
        a, b = _targets(model, 2)
        for i in range(20):
            _answer(topics, a if i % 2 else b)  # re-sent until answered
            probe.spin_for(0.05)
        t = np.array([m.data for m in topics.tensions])
        steps = np.abs(np.diff(np.vstack([np.zeros(9), t]), axis=0)).max(axis=1)
        assert steps.max() <= rate / hold + 1e-12, steps.max()
        free = [model.predict(a), model.predict(b)]
        assert min(np.abs(t[-1] - f).max() for f in free) > 0.1  # really limited, not converged
        probe.spin_until(
            lambda: int(topics.latest_diag("inverse_node").get("slew_limited", 0)) >= 15, ANSWER_S
        )
        assert int(topics.latest_diag("inverse_node")["slew_limited"]) >= 15
        assert node.stop() == 0


def test_inverse_node_slew_limit_holds_after_a_pause(domain, probe, model):
    """Issue 8: with max_slew_rate 1 N/s, one target, a pause, then a far target: no step > 0.1 N
    (idle time used to bank an unlimited step)."""
    ns = "/inv_pause"
    with NodeProcess(
        "inverse_node", domain, {"model_path": MODEL_PATH, "max_slew_rate": 1.0}, namespace=ns
    ) as node:
        topics = Topics(probe, ns)
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        a, b = _targets(model, 2)
        _answer(topics, a)
        probe.spin_for(3.0)  # the pause (held, then timed out: hold keeps re-publishing)
        n0 = len(topics.tensions)
        # the far target, re-sent, until the command has moved towards it on the ramp (at 1 N/s a
        # few ticks of the node, however long this machine makes them wait)
        assert probe.handshake(
            lambda: topics.target(b),
            lambda: np.abs(np.asarray(topics.tensions[-1].data) - topics.tensions[n0 - 1].data).max() > 0.2,
            ANSWER_S,
            period=0.25,
        ), node.log
        t = np.array([m.data for m in topics.tensions])
        steps = np.abs(np.diff(np.vstack([np.zeros(9), t]), axis=0)).max(axis=1)
        assert steps.max() <= 0.1, steps.max()
        assert np.abs(t[-1] - t[n0 - 1]).max() > 0.2  # it did move towards b, on the ramp
        assert node.stop() == 0


def test_simulator_measurement_noise(domain, probe, robot):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/sim_noise"
    std = 1e-4
    with NodeProcess("simulator_node", domain, {"noise_std": std, "seed": 3}, namespace=ns) as node:
        topics = Topics(probe, ns)
        poses = []
        probe.node.create_subscription(
            PoseStamped,
            f"{ns}/platform_pose",
            poses.append,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
        )
        assert probe.wait_for_subscriber(topics.pub_tensions), node.log
        t = np.array([2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0])
        assert probe.handshake(lambda: topics.send_tensions(t), lambda: topics.positions, ANSWER_S), node.log
        # 150 measurements of the same command (each solved again: a fresh noise sample), whatever the
        # pace: the next command goes out when the previous one is answered (latest wins would merge
        # commands sent faster than the node takes them), or after a second without an answer
        n = 150
        last = [len(topics.positions), time.monotonic()]

        def next_command():
            if len(topics.positions) > last[0] or time.monotonic() - last[1] > 1.0:
                last[:] = [len(topics.positions), time.monotonic()]
                topics.send_tensions(t)

        assert probe.spin_until(
            lambda: len(topics.positions) >= n and len(poses) >= n, STARTUP_S, next_command
        ), (len(topics.positions), len(poses), node.log)
        meas = np.array([[m.point.x, m.point.y, m.point.z] for m in topics.positions])
        true = robot.solve(t).position
        pose = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for m in poses])
        np.testing.assert_allclose(pose, np.broadcast_to(true, pose.shape), atol=1e-9)  # pose: noise-free
        dev = meas - true
        assert 0.7 * std < dev.std() < 1.3 * std, dev.std()
        assert np.abs(dev.mean(axis=0)).max() < 4 * std / np.sqrt(len(dev))
        assert node.stop() == 0

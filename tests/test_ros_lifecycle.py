"""The managed nodes (inverse_lifecycle_node, simulator_lifecycle_node) over real DDS, driven through
their lifecycle_msgs services as ``ros2 lifecycle get/set`` drives them (GetState; GetAvailableTransitions,
then ChangeState with the transition of that label).

Checked: every transition (configure, activate, deactivate, activate again, cleanup, configure again,
shutdown from active); an unconfigured or inactive node publishes nothing (no publisher in the graph,
no message for targets sent); deactivate ramps every tension to tension_min with no step above
``max_slew_rate`` x the DDS source-time interval since the previous publication (as
tests/test_ros_slew_time.py checks the running node); a configure that fails on a bad robot file
leaves the node unconfigured with the reason in the log and in /diagnostics, and a FAILURE result;
nothing compiles or imports after the first configure, a re-configure after cleanup included
(``late_compiles`` / ``late_imports`` of the lifecycle status, pcr_core.warmup.LateWork).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, Topics, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_slew_time import Timed, _violations

from pcr_ros.bench.harness import ANSWER_S, NodeProcess, executable

pytestmark = pytest.mark.ros


def command(name: str) -> list[str]:
    """The installed executable (what ``ros2 run pcr_ros <name>`` runs), else its module."""
    try:
        return [str(executable(name))]
    except FileNotFoundError:  # a venv set up before the executable existed: ./run.sh setup adds it
        return [sys.executable, "-m", f"pcr_ros.{name}"]


class Lifecycle:
    """lifecycle_msgs clients of one managed node (full name ``node``), used as ros2lifecycle does."""

    def __init__(self, probe, node: str):
        from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

        n = probe.node
        self.probe, self.node = probe, node
        self._change = n.create_client(ChangeState, f"{node}/change_state")
        self._get = n.create_client(GetState, f"{node}/get_state")
        self._available = n.create_client(GetAvailableTransitions, f"{node}/get_available_transitions")

    def get(self) -> str:
        """``ros2 lifecycle get``: the current state's label (a query: re-sent after 10 s unanswered,
        see ``Probe.call``)."""
        from lifecycle_msgs.srv import GetState

        return self.probe.call(
            self._get, GetState.Request(), timeout=120, resend_after=10
        ).current_state.label

    def available(self, label: str):
        """The available transition of that label (a lifecycle_msgs TransitionDescription; a query,
        re-sent after 10 s unanswered)."""
        from lifecycle_msgs.srv import GetAvailableTransitions

        res = self.probe.call(
            self._available, GetAvailableTransitions.Request(), timeout=120, resend_after=10
        )
        labels = [d.transition.label for d in res.available_transitions]
        assert label in labels, (label, labels)
        return next(d for d in res.available_transitions if d.transition.label == label)

    def start(self, label: str):
        """ChangeState to the available transition of that label, sent once, not waited for: its
        future (for a test that acts while the transition runs; ``set`` otherwise)."""
        from lifecycle_msgs.srv import ChangeState

        return self._change.call_async(ChangeState.Request(transition=self.available(label).transition))

    def set(self, label: str) -> bool:
        """``ros2 lifecycle set``: the available transition of that label, then ChangeState; its
        success.

        A ChangeState is never sent twice blindly: unanswered for 20 s, the node's state is asked. At
        the transition's goal, the answer was lost and the transition succeeded; still at the start
        state, the request was lost and is sent again; a transition state means it is still running."""
        from lifecycle_msgs.srv import ChangeState

        found = self.available(label)
        start, goal = found.start_state.label, found.goal_state.label
        deadline = time.monotonic() + 120
        while True:
            try:
                window = max(1.0, min(20.0, deadline - time.monotonic()))
                return self.probe.call(
                    self._change, ChangeState.Request(transition=found.transition), timeout=window
                ).success
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise
            while (state := self.get()) not in (start, goal):  # a transition state: still running
                assert time.monotonic() < deadline, (label, state)
                self.probe.spin_for(0.5)
            if state == goal:
                return True


def lifecycle_status(topics, node: str):
    """The latest '<ns>/<node>: lifecycle' status: (level, message, values), or None."""
    name = f"{topics.ns}/{node}: lifecycle"
    for arr in reversed(topics.diagnostics):
        for st in arr.status:
            if st.name == name:
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                return level, st.message, {kv.key: kv.value for kv in st.values}
    return None


def _quiet(topics, probe, target, seconds=1.0):
    """Send ``target`` for ``seconds``; True if no tensions / tension_state arrived and no publisher
    of them is in the graph."""
    n0, s0 = len(topics.tensions), len(topics.states)
    for _ in range(int(seconds / 0.1)):
        topics.target(target)
        probe.spin_for(0.1)
    graph = probe.node.count_publishers(f"{topics.ns}/tensions") + probe.node.count_publishers(
        f"{topics.ns}/tension_state"
    )
    return len(topics.tensions) == n0 and len(topics.states) == s0 and graph == 0


@contextlib.contextmanager
def managed_inverse(domain, probe, ns: str, params: dict):
    """inverse_lifecycle_node (the installed executable) in ``ns``, unconfigured: its process, the probe's
    Topics of ``ns``, its ``tensions`` with DDS source times (Timed) and its Lifecycle services."""
    from std_msgs.msg import Float64MultiArray

    with NodeProcess(
        "inverse_lifecycle_node", domain, params, namespace=ns, command=command("inverse_lifecycle_node")
    ) as node:
        yield (
            node,
            Topics(probe, ns),
            Timed(probe, Float64MultiArray, f"{ns}/tensions", "data"),
            Lifecycle(probe, f"{ns}/inverse_node"),
        )


def _settle_loaded(topics, probe, model, timeout=60.0):
    """Send targets until the command has settled with its largest tension above 2 N; return it."""
    for p in _targets(model, 6):
        last, same = None, 0
        for _ in range(int(timeout / 0.2)):
            topics.target(p)
            probe.spin_for(0.2)
            if topics.tensions:
                cur = np.asarray(topics.tensions[-1].data)
                same = same + 1 if last is not None and np.array_equal(cur, last) else 0
                last = cur
                if same >= 3:
                    break
        if last is not None and last.max() > 2.0:
            return p, last
    raise AssertionError("no target gave a settled command above 2 N")


def test_inverse_lifecycle_every_transition_and_the_release_at_the_slew_limit(domain, probe, model):
    ns = "/lc_inv"
    rate, hold, t_min = 40.0, 50.0, 0.5
    params = {
        "model_path": MODEL_PATH,
        "max_slew_rate": rate,
        "hold_rate_hz": hold,
        "tension_min": t_min,
        "startup_wait": 0.0,
        "command_timeout": 0.0,
        "diagnostics_period": 0.2,
    }
    with managed_inverse(domain, probe, ns, params) as (node, topics, timed, lc):
        target = _targets(model, 1)[0]
        assert lc.get() == "unconfigured", node.log
        assert probe.spin_until(lambda: lifecycle_status(topics, "inverse_node") is not None, ANSWER_S), (
            node.log
        )
        assert lifecycle_status(topics, "inverse_node")[2]["lifecycle_state"] == "unconfigured"
        assert _quiet(topics, probe, target)

        assert lc.set("configure"), node.log
        assert lc.get() == "inactive"
        # the rehearsal of activate (type supports loaded) left nothing behind
        assert probe.spin_until(lambda: probe.node.count_publishers(f"{ns}/tensions") == 0, ANSWER_S)
        assert _quiet(topics, probe, target), "an inactive node published"
        assert probe.spin_until(
            lambda: lifecycle_status(topics, "inverse_node")[2]["lifecycle_state"] == "inactive", ANSWER_S
        )

        assert lc.set("activate"), node.log
        assert lc.get() == "active"
        assert probe.wait_for_subscriber(topics.pub_target)
        _, loaded = _settle_loaded(topics, probe, model)
        n_before = len(timed)

        assert lc.set("deactivate"), node.log  # returns once the ramp is done
        assert lc.get() == "inactive"
        # the last ramp messages arrive (the ramp ended before the transition returned)
        probe.spin_until(lambda: np.array_equal(timed.rows[-1][1], np.full(9, t_min)), ANSWER_S)
        ramp = timed.rows[n_before - 1 :]  # from the settled command on
        np.testing.assert_array_equal(ramp[-1][1], np.full(9, t_min))  # released to tension_min
        # our reliable readers acknowledged the release before the writers went (lifecycle._await_delivery)
        assert probe.spin_until(
            lambda: lifecycle_status(topics, "inverse_node")[2]["lifecycle_state"] == "inactive", ANSWER_S
        )
        assert lifecycle_status(topics, "inverse_node")[2]["unacknowledged_deactivations"] == "0", node.log
        bad = _violations(ramp, rate, hold)
        assert not bad, (
            f"{len(bad)} of {len(ramp)} ramp steps over the limit (dt s, step N, allowed N): {bad}"
        )
        steps = int(np.ceil((loaded.max() - t_min) / (rate / hold)))
        assert len(ramp) - 1 >= steps, (len(ramp), steps, loaded)  # ramped, not stepped
        assert "released: every tension at tension_min" in node.log, node.log
        assert probe.spin_until(lambda: probe.node.count_publishers(f"{ns}/tensions") == 0, ANSWER_S)
        assert _quiet(topics, probe, target), "a deactivated node published"

        assert lc.set("activate") and lc.get() == "active"  # again: it answers again
        assert probe.wait_for_subscriber(topics.pub_target)
        n0 = len(topics.tensions)
        assert probe.spin_until(lambda: len(topics.tensions) > n0, ANSWER_S, lambda: topics.target(target))
        assert lc.set("deactivate") and lc.get() == "inactive"

        assert lc.set("cleanup") and lc.get() == "unconfigured"
        assert _quiet(topics, probe, target)
        assert lc.set("configure") and lc.get() == "inactive", node.log  # a re-configure
        assert lc.set("activate") and lc.get() == "active"
        assert probe.wait_for_subscriber(topics.pub_target)
        n0 = len(topics.tensions)
        assert probe.spin_until(lambda: len(topics.tensions) > n0, ANSWER_S, lambda: topics.target(target))
        # nothing compiled or imported after the first configure (activate, deactivate, cleanup and
        # the re-configure included)
        n_diag = len(topics.diagnostics)
        assert probe.spin_until(lambda: len(topics.diagnostics) > n_diag + 4, ANSWER_S)
        level, _, values = lifecycle_status(topics, "inverse_node")
        assert values["lifecycle_state"] == "active" and level == 0, values
        assert values["late_compiles"] == "0" and values["late_imports"] == "0", values["late_first"]
        assert topics.latest_diag("inverse_node")  # the node's own status while active

        n_before = len(timed)
        assert lc.set("shutdown"), node.log  # from active: released first
        assert lc.get() == "finalized"
        probe.spin_until(
            lambda: len(timed) > n_before and np.array_equal(timed.rows[-1][1], np.full(9, t_min)), ANSWER_S
        )
        assert len(timed) > n_before and np.array_equal(timed.rows[-1][1], np.full(9, t_min))
        assert not _violations(timed.rows[n_before - 1 :], rate, hold)
        assert _quiet(topics, probe, target)
        assert "Traceback" not in node.log, node.log
        assert node.stop() == 0, node.log


def test_configure_fails_on_a_bad_robot_file_with_the_reason(domain, probe, tmp_path):
    ns = "/lc_bad"
    robot_file = tmp_path / "robot.yaml"
    robot_file.write_text("preset: accurate\nlegs: [1, 2\n")  # not valid YAML
    with NodeProcess(
        "inverse_lifecycle_node",
        domain,
        {"model_path": MODEL_PATH, "robot": str(robot_file), "diagnostics_period": 0.2},
        namespace=ns,
        command=command("inverse_lifecycle_node"),
    ) as node:
        topics = Topics(probe, ns)
        lc = Lifecycle(probe, f"{ns}/inverse_node")
        assert lc.get() == "unconfigured", node.log
        assert lc.set("configure") is False  # the transition's result: FAILURE
        assert lc.get() == "unconfigured"
        assert probe.spin_until(lambda: "configure failed: cannot build robot" in node.log, ANSWER_S), (
            node.log
        )
        line = next(x for x in node.log.splitlines() if "configure failed" in x)
        assert str(robot_file) in line and "[ERROR]" in line, line
        assert "Traceback" not in node.log, node.log

        def failed():
            st = lifecycle_status(topics, "inverse_node")
            return st is not None and st[2]["configure_error"] != "none"

        assert probe.spin_until(failed, ANSWER_S)
        level, message, values = lifecycle_status(topics, "inverse_node")
        assert level == 2 and str(robot_file) in message, (level, message)
        assert (
            values["lifecycle_state"] == "unconfigured" and values["last_transition"] == "configure: failure"
        )
        assert probe.node.count_publishers(f"{ns}/tensions") == 0

        robot_file.write_text("preset: accurate\n")  # fixed on disk: the next configure succeeds
        assert lc.set("configure") and lc.get() == "inactive", node.log
        assert probe.spin_until(lambda: lifecycle_status(topics, "inverse_node")[0] == 0, ANSWER_S)
        assert lc.set("shutdown") and lc.get() == "finalized"
        assert node.stop() == 0, node.log


def test_simulator_lifecycle_transitions(domain, probe):
    ns = "/lc_sim"
    with NodeProcess(
        "simulator_lifecycle_node",
        domain,
        {"diagnostics_period": 0.2},
        namespace=ns,
        command=command("simulator_lifecycle_node"),
    ) as node:
        topics = Topics(probe, ns)
        lc = Lifecycle(probe, f"{ns}/simulator_node")
        tensions = np.full(9, 2.0)

        def answered(timeout=ANSWER_S):
            n0 = len(topics.positions)
            return probe.spin_until(
                lambda: len(topics.positions) > n0, timeout, lambda: topics.send_tensions(tensions)
            )

        assert lc.get() == "unconfigured", node.log
        assert not answered(1.0)
        assert lc.set("configure") and lc.get() == "inactive", node.log
        assert probe.spin_until(lambda: probe.node.count_publishers(f"{ns}/platform_position") == 0, ANSWER_S)
        assert not answered(1.0), "an inactive simulator published"
        assert lc.set("activate") and lc.get() == "active"
        assert answered(), node.log
        assert lc.set("deactivate") and lc.get() == "inactive"
        probe.spin_for(0.3)
        assert not answered(1.0)
        assert probe.node.count_publishers(f"{ns}/platform_position") == 0
        assert lc.set("cleanup") and lc.get() == "unconfigured"
        assert lc.set("configure") and lc.set("activate") and lc.get() == "active"
        assert answered(), node.log
        n_diag = len(topics.diagnostics)
        assert probe.spin_until(lambda: len(topics.diagnostics) > n_diag + 4, ANSWER_S)
        values = lifecycle_status(topics, "simulator_node")[2]
        assert values["late_compiles"] == "0" and values["late_imports"] == "0", values["late_first"]
        assert lc.set("shutdown") and lc.get() == "finalized"
        assert node.stop() == 0, node.log


def test_lifecycle_executables_keep_the_plain_nodes_names_and_parameters():
    """Same node names and PARAMS objects as the plain nodes: topics, services and parameter files
    stay the same."""
    from pcr_ros import inverse_lifecycle_node, inverse_node, simulator_lifecycle_node, simulator_node

    assert inverse_lifecycle_node.PARAMS is inverse_node.PARAMS
    assert simulator_lifecycle_node.PARAMS is simulator_node.PARAMS
    import inspect

    for cls in (inverse_lifecycle_node.InverseLifecycleNode, simulator_lifecycle_node.SimulatorLifecycleNode):
        default = inspect.signature(cls.__init__).parameters["node_name"].default
        assert default in ("inverse_node", "simulator_node"), default
    assert os.path.basename(command("inverse_lifecycle_node")[-1]).endswith("inverse_lifecycle_node")


def test_no_compile_and_no_import_on_any_input_path_after_a_re_configure(domain, probe, model):
    """As tests/test_ros_no_late_compile.py for the plain node, on the managed one after configure,
    cleanup and a second configure: point, stamped and pose targets in every mode (a mode switch
    reaches each) and feedback on; the kernels stay armed since the first configure, so a path that
    would need a new specialisation fails its target (``failed``) instead of compiling."""
    import math

    from geometry_msgs.msg import PointStamped, PoseStamped
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/lc_late"
    mid = 0.5 * (model.domain.lo + model.domain.hi)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    with NodeProcess(
        "inverse_lifecycle_node",
        domain,
        {"model_path": MODEL_PATH, "diagnostics_period": 0.2, "command_timeout": 0.0, "startup_wait": 0.0},
        namespace=ns,
        command=command("inverse_lifecycle_node"),
    ) as node:
        topics = Topics(probe, ns)
        lc = Lifecycle(probe, f"{ns}/inverse_node")
        n = probe.node
        pub_stamped = n.create_publisher(PointStamped, f"{ns}/target_stamped", qos)
        pub_pose = n.create_publisher(PoseStamped, f"{ns}/target_pose", qos)
        setp = n.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")
        for step in ("configure", "cleanup", "configure", "activate"):
            assert lc.set(step), (step, node.log)
        for pub in (topics.pub_target, pub_stamped, pub_pose):
            assert probe.wait_for_subscriber(pub)

        def answered(stamp):
            key = (stamp.sec, stamp.nanosec)
            return any((s.header.stamp.sec, s.header.stamp.nanosec) == key for s in topics.states)

        def send(p, tilt=None):
            stamp = n.get_clock().now().to_msg()
            if tilt is None:
                msg = PointStamped()
                msg.point.x, msg.point.y, msg.point.z = (float(c) for c in p)
                pub = pub_stamped
            else:
                msg = PoseStamped()
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in p)
                msg.pose.orientation.x, msg.pose.orientation.w = math.sin(tilt / 2), math.cos(tilt / 2)
                pub = pub_pose
            msg.header.stamp, msg.header.frame_id = stamp, "pcr_base"
            pub.publish(msg)
            assert probe.spin_until(lambda: answered(stamp), ANSWER_S), node.log[-3000:]

        def set_params(**values):
            req = SetParameters.Request(
                parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
            )
            assert all(r.successful for r in probe.call(setp, req, resend_after=10).results)

        d = np.array([3e-4, 0.0, 0.0])
        for mode in ("ann", "ann+refine", "physics"):
            set_params(mode=mode)
            send(mid)
            send(mid + d)
            send(mid, 0.0)
            send(mid + d, 0.02)
            send(mid + 2 * d, 0.02)
            send(mid + d)
            send(mid + np.array([0.003, 0.0, 0.0]))
        set_params(feedback_enabled=True, mode="ann")
        send(mid)
        send(mid + d, 0.02)
        n0 = len(topics.tensions)
        assert probe.spin_until(lambda: len(topics.tensions) > n0, 30, lambda: topics.target(mid))
        n_diag = len(topics.diagnostics)
        assert probe.spin_until(lambda: len(topics.diagnostics) > n_diag + 6, ANSWER_S)
        values = lifecycle_status(topics, "inverse_node")[2]
        assert values["late_compiles"] == "0" and values["late_imports"] == "0", values["late_first"]
        own = next(
            {kv.key: kv.value for kv in st.values}
            for arr in reversed(topics.diagnostics)
            for st in arr.status
            if st.name == f"{ns}/inverse_node: inverse"
        )
        assert own["failed"] == "0" and own["late_compiles"] == "0", node.log[-3000:]
        assert lc.set("deactivate") and lc.set("cleanup") and lc.set("shutdown")  # from unconfigured
        assert lc.get() == "finalized"
        assert node.stop() == 0, node.log

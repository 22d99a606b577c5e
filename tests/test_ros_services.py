"""inverse_node's operator services over real DDS, the installed executables in their own processes:
``~/release`` ramps every tension to tension_min at the slew limit (each step bounded by the DDS source
timestamps of the two publications) and holds there until the next accepted target; ``~/enable`` false
refuses and counts targets and releases the output, true resumes with the next target;
``~/reset_correction`` zeroes the loop's correction learned against a mismatched plant. Each action is
in /diagnostics (operator_state, counts) and in the log, and nothing compiles or imports late.

Targets are single stamped messages (reliable, never lost) waited for by their stamp on tension_state:
an answer carries its target's stamp only once the command has reached it, so nothing is timed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, Topics, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_safety import Diagnostics

from pcr_ros.bench.harness import ANSWER_S, NodeProcess

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
RATE, HOLD, T_MIN = 10.0, 50.0, 0.5  # N/s, Hz, N


class Ops:
    """The probe's side of one inverse_node: stamped targets, tension_state with DDS source
    timestamps, the three services and the node's /diagnostics."""

    def __init__(self, probe, ns):
        from geometry_msgs.msg import PointStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_srvs.srv import SetBool, Trigger

        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        n = probe.node
        self.probe, self.ns = probe, ns
        self.topics = Topics(probe, ns)  # /diagnostics
        self.diag = Diagnostics(self.topics, "inverse_node")
        self.states = []  # (source timestamp s, header stamp (sec, nanosec), effort)
        n.create_subscription(JointState, f"{ns}/tension_state", self._on_state, qos)
        self.pub = n.create_publisher(PointStamped, f"{ns}/target_stamped", qos)
        self.release = n.create_client(Trigger, f"{ns}/inverse_node/release")
        self.reset = n.create_client(Trigger, f"{ns}/inverse_node/reset_correction")
        self.enable = n.create_client(SetBool, f"{ns}/inverse_node/enable")

    def _on_state(self, msg, info):
        st = msg.header.stamp
        self.states.append((info["source_timestamp"] * 1e-9, (st.sec, st.nanosec), np.asarray(msg.effort)))

    def send(self, p):
        """One stamped target; returns its stamp key."""
        from geometry_msgs.msg import PointStamped

        msg = PointStamped()
        msg.header.stamp = self.probe.node.get_clock().now().to_msg()
        msg.header.frame_id = "pcr_base"
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
        self.pub.publish(msg)
        return (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def answer(self, key, timeout=60.0):
        """The command that answers the target ``key`` (published once the slew ramp reached it)."""
        found = lambda: [s for s in self.states if s[1] == key]  # noqa: E731
        assert self.probe.spin_until(lambda: found(), timeout), (key, self.diag.latest())
        return found()[0][2]

    def trigger(self, client):
        from std_srvs.srv import Trigger

        return self.probe.call(client, Trigger.Request())

    def set_enabled(self, on: bool):
        from std_srvs.srv import SetBool

        return self.probe.call(self.enable, SetBool.Request(data=on), resend_after=10)

    def values(self):
        return self.diag.latest()[2]

    def wait_diag(self, predicate, timeout=30.0):
        """The latest status once ``predicate(level, message, values)`` holds; judged only after the
        first status arrived (before it ``latest()`` is ``(None, "", {})``)."""

        def holds():
            level, message, values = self.diag.latest()
            return level is not None and predicate(level, message, values)

        assert self.probe.spin_until(holds, timeout), self.diag.latest()
        return self.diag.latest()


def _node(domain, ns, **params):
    p = {
        "model_path": MODEL_PATH,
        "max_slew_rate": RATE,
        "hold_rate_hz": HOLD,
        "tension_min": T_MIN,
        "diagnostics_period": 0.2,
        "startup_wait": 0.0,
    }
    p.update(params)
    return NodeProcess("inverse_node", domain, p, namespace=ns)


def _assert_ramp_to_min(states, since_s):
    """Every tension_state published after ``since_s`` (source time, s): steps bounded by the slew
    limit over the time between the two publications' DDS source timestamps (and by one
    hold_rate_hz tick), monotone down, ending at tension_min; returns the ramp's messages."""
    ramp = [s for s in states if s[0] > since_s]
    t = np.array([s[0] for s in ramp])
    e = np.array([s[2] for s in ramp])
    assert len(ramp) >= 5, len(ramp)
    d = np.abs(np.diff(e, axis=0)).max(axis=1)
    assert np.all(d <= RATE * np.diff(t) + 1e-9), (d, np.diff(t))
    assert d.max() <= RATE / HOLD + 1e-12, d.max()
    assert np.all(np.diff(e, axis=0) <= 1e-12)  # down only
    np.testing.assert_allclose(e[-1], T_MIN, atol=1e-12)
    return t, e


def test_release_ramps_to_tension_min_at_the_slew_limit_and_holds_until_the_next_target(domain, probe, model):
    ns = "/ops_release"
    with _node(domain, ns, command_timeout=0.5) as node:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), node.log
        p = _targets(model, 1)[0]
        held = ops.answer(ops.send(p))
        assert held.max() > T_MIN + 10 * RATE / HOLD, held  # a ramp of many steps
        since = ops.states[-1][0]
        res = ops.trigger(ops.release)
        assert res.success and "~/release" in res.message, res.message
        assert probe.spin_until(lambda: np.allclose(ops.states[-1][2], T_MIN, atol=1e-12), ANSWER_S), (
            ops.states[-1]
        )
        n_at_min = len(ops.states)
        # hold: the command timeout re-publishes tension_min at hold_rate_hz
        probe.spin_until(lambda: len(ops.states) - n_at_min >= 10, ANSWER_S)
        t, e = _assert_ramp_to_min(ops.states, since)
        assert len(ops.states) - n_at_min >= 10  # still published, all at tension_min (checked above)
        # at the slew limit: the largest drop takes at least drop / rate between source timestamps
        drop = (held - T_MIN).max()
        first = int(np.flatnonzero(np.abs(e - held).max(axis=1) > 0)[0])
        at_min = int(np.flatnonzero(np.abs(e - T_MIN).max(axis=1) <= 1e-12)[0])
        assert t[at_min] - t[max(first - 1, 0)] >= drop / RATE - 1.0 / HOLD - 1e-6
        level, message, v = ops.wait_diag(lambda lv, m, v: v.get("operator_state") == "released")
        assert level == 1 and "~/release" in message and v["releases"] == "1", (level, message)
        assert "~/release: ramping every tension to tension_min" in node.log
        # the next accepted target ends the release: its answer again (the same target, the same answer)
        again = ops.answer(ops.send(p))
        np.testing.assert_allclose(again, held, atol=1e-9)
        level, _, v = ops.wait_diag(lambda lv, m, v: v.get("operator_state") == "tracking")
        assert v["late_compiles"] == "0" and v["late_imports"] == "0", v.get("late_first")
        assert node.stop() == 0


def test_enable_false_refuses_and_counts_targets_and_releases_true_resumes_with_the_next(
    domain, probe, model
):
    ns = "/ops_enable"
    with _node(domain, ns, command_timeout=0.0) as node:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), node.log
        a, b = _targets(model, 2)
        held = ops.answer(ops.send(a))
        since = ops.states[-1][0]
        res = ops.set_enabled(False)
        assert res.success and "disabled" in res.message, res.message
        assert not ops.set_enabled(False).message.startswith("~/enable false: disabled")  # already
        refused = []
        for k in range(4):  # each waited for by its count (a keep-last reader may overwrite one)
            refused.append(ops.send(b if k % 2 else a))
            assert probe.spin_until(
                lambda: int(ops.values().get("refused_disabled", 0)) == k + 1, ANSWER_S
            ), ops.values()
        assert probe.spin_until(lambda: np.allclose(ops.states[-1][2], T_MIN, atol=1e-12), ANSWER_S), (
            ops.states[-1]
        )
        probe.spin_for(0.5)
        _assert_ramp_to_min(ops.states, since)
        assert not {s[1] for s in ops.states} & set(refused)  # no refused target was answered
        level, message, v = ops.wait_diag(lambda lv, m, v: v.get("operator_state") == "disabled, released")
        assert level == 1 and "~/enable false" in message, (level, message)
        assert v["enabled"] == "False" and v["disables"] == "1" and v["refused_disabled"] == "4", v
        assert v["rejected"] == "0" and v["unreachable"] == "0"  # refused as disabled, nothing else
        assert "refused_disabled target refused: inverse_node is disabled" in node.log
        assert "~/enable false: disabled" in node.log
        # enabled again: still at tension_min until the next target, which is answered as before
        n0 = len(ops.states)
        res = ops.set_enabled(True)
        assert res.success and "enabled" in res.message, res.message
        level, message, v = ops.wait_diag(lambda lv, m, v: v.get("enables") == "1")
        assert v["operator_state"] == "released" and v["enabled"] == "True", v
        probe.spin_for(0.5)
        assert all(np.allclose(s[2], T_MIN, atol=1e-12) for s in ops.states[n0:])
        again = ops.answer(ops.send(a))
        np.testing.assert_allclose(again, held, atol=1e-9)
        _, _, v = ops.wait_diag(lambda lv, m, v: v.get("operator_state") == "tracking")
        assert v["refused_disabled"] == "4" and "~/enable true: enabled" in node.log
        assert v["late_compiles"] == "0" and v["late_imports"] == "0", v.get("late_first")
        assert node.stop() == 0


def _correction_mm(v) -> np.ndarray:
    return np.array([float(x) for x in v["correction_mm"].strip("[]").split(",")])


def test_reset_correction_zeroes_the_loop_correction(domain, probe, model):
    """Against config/plant_mismatch.yaml (stiffer, gravity, payload) the integral correction grows;
    the service zeroes it, and without a new target it stays zero (one step per answered target)."""
    ns = "/ops_reset"
    inv = _node(
        domain, ns, feedback_enabled=True, feedback_timeout=5.0, command_timeout=0.0, max_slew_rate=200.0
    )
    sim = NodeProcess(
        "simulator_node",
        domain,
        {"robot": str(ROOT / "config" / "plant_mismatch.yaml"), "diagnostics_period": 0.2},
        namespace=ns,
    )
    try:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), inv.log
        assert probe.spin_until(lambda: ops.topics.latest_diag("simulator_node"), 120), sim.log
        p = _targets(model, 1)[0]
        for _ in range(40):  # one integration step per answered target
            ops.answer(ops.send(p))
            probe.spin_for(0.1)  # its measurement comes back
            if np.abs(_correction_mm(ops.values())).max() > 0.2:
                break
        probe.spin_for(1.0)  # the last target's measurement has stepped (or was a repeat): settled
        before = _correction_mm(ops.values())
        assert np.abs(before).max() > 0.2, (before, inv.log[-2000:])
        res = ops.trigger(ops.reset)
        assert res.success and "reset to zero" in res.message, res.message
        # the service publishes /diagnostics at once: the first status that counts the reset shows zero
        reset = lambda: [st[2] for st in ops.diag.all() if st[2].get("correction_resets") == "1"]  # noqa: E731
        assert probe.spin_until(lambda: reset(), ANSWER_S), ops.values()
        np.testing.assert_array_equal(_correction_mm(reset()[0]), 0.0)
        probe.spin_for(1.0)  # measurements keep coming (held command); no new target, no step
        v = ops.values()
        np.testing.assert_array_equal(_correction_mm(v), 0.0)
        assert "~/reset_correction: loop correction reset to zero" in inv.log
        assert v["late_compiles"] == "0" and v["late_imports"] == "0", v.get("late_first")
        assert inv.stop() == 0 and sim.stop() == 0
    finally:
        inv.stop()
        sim.stop()

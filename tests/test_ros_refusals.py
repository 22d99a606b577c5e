"""Refused means unchanged (issue 20), over real DDS with the installed executables: a refused stamped
input (wrong frame, zero quaternion, NaN position, too far; for the simulator wrong length, NaN, wrong
names, out of bounds) must not make stamped inputs win over the valid plain ones that keep arriving
(it used to silence them for 0.5 s each: a spurious timeout, with ``release`` a release to 0 N), and is
counted under its own kind; the diagnostics level follows the current window while the counts stay
cumulative; ``frame_id:=''`` is refused with a reason; a huge finite quaternion is normalised.

Assertions are on counts in /diagnostics and on stamp-paired answers, never on how fast this machine is.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, Topics, _settled, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_safety import Diagnostics

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess

pytestmark = pytest.mark.ros

#: A refused input every REFUSED_PERIOD s while valid plain inputs arrive every PLAIN_PERIOD s, for PHASE s.
REFUSED_PERIOD, PLAIN_PERIOD, PHASE = 0.1, 0.05, 1.5
COMMAND_TIMEOUT = 1.0  # s, the inverse node's (release on timeout)


def _count(diag, key) -> int:
    return int(diag.latest()[2].get(key, 0))


def _fresh(probe, diag, step=None) -> dict:
    """The counts of a /diagnostics published after this call (two statuses later)."""
    n = len(diag.all())
    assert probe.spin_until(lambda: len(diag.all()) > n + 1, ANSWER_S, step), diag.latest()
    return dict(diag.latest()[2])


class _Pacer:
    """A step for the spin loops: ``send()`` every PLAIN_PERIOD s; ``gap``: the longest time between
    two sends, s (a stall of this process is a real silence of the inputs, not the defect)."""

    def __init__(self, send):
        self.send, self.last, self.gap = send, None, 0.0

    def __call__(self):
        now = time.monotonic()
        if self.last is None or now - self.last >= PLAIN_PERIOD:
            if self.last is not None:
                self.gap = max(self.gap, now - self.last)
            self.last = now
            self.send()


def _run_phase(probe, plain: _Pacer, send_refused) -> None:
    """PHASE s of both streams: the valid plain inputs, a refused one every REFUSED_PERIOD s."""
    end = time.monotonic() + PHASE
    last = 0.0
    while time.monotonic() < end:
        plain()
        if time.monotonic() - last >= REFUSED_PERIOD:
            last = time.monotonic()
            send_refused()
        probe.spin_for(0.01)


# ------------------------------------------------------------------------------------ inverse_node
@pytest.fixture(scope="module")
def inverse(domain, probe, model):
    """One inverse_node for the refusal kinds: release on timeout (the worst effect of a spurious one),
    diagnostics every 0.2 s; a plain target answered once before."""
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/refused_inv"
    node = NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "command_timeout": COMMAND_TIMEOUT,
            "timeout_action": "release",
            "diagnostics_period": 0.2,
            "startup_wait": 0.0,
        },
        namespace=ns,
    )
    topics = Topics(probe, ns)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    topics.pub_stamped = probe.node.create_publisher(PointStamped, f"{ns}/target_stamped", qos)
    topics.pub_pose = probe.node.create_publisher(PoseStamped, f"{ns}/target_pose", qos)
    try:
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        assert probe.wait_for_subscriber(topics.pub_stamped) and probe.wait_for_subscriber(
            topics.pub_pose, 30
        )
        _settled(topics, _targets(model, 1)[0], 60)
        yield node, topics, Diagnostics(topics, "inverse_node")
    finally:
        node.stop()


def _stamped(x, frame="pcr_base"):
    from geometry_msgs.msg import PointStamped

    m = PointStamped()
    m.header.frame_id = frame
    m.point.x, m.point.y, m.point.z = (float(c) for c in x)
    return m


def _pose(x, q=(0.0, 0.0, 0.0, 1.0), frame="pcr_base", stamp=None):
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = frame
    if stamp is not None:
        m.header.stamp = stamp
    p, o = m.pose.position, m.pose.orientation
    p.x, p.y, p.z = (float(c) for c in x)
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    return m


#: kind -> (topic, message builder from a valid target, counter it must land in)
INVERSE_REFUSALS = {
    "stamped_wrong_frame": ("stamped", lambda p: _stamped(p, "world"), "rejected"),
    "stamped_nan": ("stamped", lambda p: _stamped([math.nan, p[1], p[2]]), "rejected"),
    "stamped_too_far": ("stamped", lambda p: _stamped(p + [0.0, 0.0, 5.0]), "rejected"),
    "pose_wrong_frame": ("pose", lambda p: _pose(p, frame="world"), "rejected"),
    "pose_zero_quaternion": ("pose", lambda p: _pose(p, (0.0, 0.0, 0.0, 0.0)), "bad_orientation"),
    "pose_nan_quaternion": ("pose", lambda p: _pose(p, (0.0, math.nan, 0.0, 1.0)), "bad_orientation"),
    "pose_nan_position": ("pose", lambda p: _pose([p[0], math.inf, p[2]]), "rejected"),
}


@pytest.mark.parametrize("kind", list(INVERSE_REFUSALS))
def test_inverse_node_refused_stamped_targets_change_nothing(inverse, probe, model, kind):
    node, topics, diag = inverse
    topic, build, counter = INVERSE_REFUSALS[kind]
    p = _targets(model, 1)[0]
    pub = topics.pub_stamped if topic == "stamped" else topics.pub_pose
    sent = int(PHASE / REFUSED_PERIOD)

    def refused(before):
        return _count(diag, counter) + _count(diag, "skipped") - int(before[counter]) - int(before["skipped"])

    # settled on p; the counts before; the phase; the counts after: with the valid plain targets
    # arriving all along (a silence of command_timeout is a real timeout, with release a release).
    # Run again (at most 5 times) if this process stalled the plain targets for half of that.
    for _ in range(5):
        _settled(topics, p)
        n0 = len(topics.tensions)
        keep = _Pacer(lambda: topics.target(p))
        before = _fresh(probe, diag, keep)
        _run_phase(probe, keep, lambda: pub.publish(build(p)))
        # latest wins may merge a few messages (counted as skipped), never all
        assert probe.spin_until(lambda: refused(before) >= sent // 2, ANSWER_S, keep), (
            kind,
            diag.latest(),
            node.log,
        )
        d = diag.latest()[2]
        if keep.gap < 0.5 * COMMAND_TIMEOUT:
            break
    else:
        raise AssertionError("the plain targets could not be sent at their pace (this machine is too loaded)")
    assert int(d[counter]) > int(before[counter]), (kind, d)
    # the valid plain targets were never ignored as "the same setpoints arriving stamped"
    assert int(d["unstamped_ignored"]) == int(before["unstamped_ignored"]), (kind, d)
    assert int(d["timeouts"]) == int(before["timeouts"]), (kind, d, node.log)
    assert d["timed_out_now"] == "False", d
    # no release: every command of the phase is the answer of the plain target (held: the same values)
    held = np.asarray(topics.tensions[n0 - 1].data)
    for m in topics.tensions[n0:]:
        np.testing.assert_array_equal(m.data, held, f"{kind} changed the command")
    # the level follows the window: WARN while refusals arrive, OK again after, counts cumulative
    assert probe.spin_until(lambda: diag.latest()[0] == 0, ANSWER_S, keep), diag.latest()
    assert int(diag.latest()[2][counter]) >= int(d[counter])
    assert node.alive, node.log


def test_inverse_node_normalises_a_huge_finite_quaternion(inverse, probe, model):
    """A quaternion of finite components whose norm overflows is the same rotation as its unit one:
    answered (paired with its target by stamp), not refused."""
    from builtin_interfaces.msg import Time

    node, topics, diag = inverse
    p = _targets(model, 1)[0]
    stamp = Time(sec=1234, nanosec=5678)
    bad_before = int(_fresh(probe, diag).get("bad_orientation", 0))
    assert probe.spin_until(
        lambda: any(s.header.stamp == stamp for s in topics.states),
        ANSWER_S,
        lambda: (
            topics.pub_pose.publish(_pose(p, (0.0, 0.0, 1e308, 1e308), stamp=stamp)),
            probe.spin_for(0.2),
        ),
    ), (diag.latest(), node.log)
    assert int(_fresh(probe, diag).get("bad_orientation", 0)) == bad_before, diag.latest()


@pytest.mark.parametrize("exe", ["inverse_node", "simulator_node"])
def test_an_empty_frame_id_is_refused_with_a_reason(domain, exe):
    proc = NodeProcess(exe, domain, {"frame_id": ""}, namespace=f"/empty_frame_{exe}")
    try:
        rc = proc.wait(STARTUP_S)
    finally:
        proc.stop()
    assert rc == 2, proc.log
    assert "frame_id must not be empty" in proc.log and "Traceback" not in proc.log, proc.log


def test_an_empty_frame_id_is_refused_at_run_time(inverse, probe):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    node, topics, diag = inverse
    setc = probe.node.create_client(SetParameters, f"{topics.ns}/inverse_node/set_parameters")
    req = SetParameters.Request(parameters=[Parameter("frame_id", value="").to_parameter_msg()])
    res = probe.call(setc, req, resend_after=10).results[0]
    assert not res.successful and "must not be empty" in res.reason, res


# ---------------------------------------------------------------------------------- simulator_node
@pytest.fixture(scope="module")
def simulator(domain, probe):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    ns = "/refused_sim"
    node = NodeProcess("simulator_node", domain, {"diagnostics_period": 0.2}, namespace=ns)
    topics = Topics(probe, ns)
    topics.pub_state = probe.node.create_publisher(
        JointState, f"{ns}/tension_state", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    try:
        assert probe.wait_for_subscriber(topics.pub_tensions), node.log
        assert probe.wait_for_subscriber(topics.pub_state)
        good = [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 2.0]
        assert probe.spin_until(
            lambda: topics.positions, ANSWER_S, lambda: (topics.send_tensions(good), probe.spin_for(0.3))
        ), node.log
        yield node, topics, Diagnostics(topics, "simulator_node"), good
    finally:
        node.stop()


def _state(effort, names=None):
    from sensor_msgs.msg import JointState

    from pcr_ros.messages import TENSION_NAMES

    m = JointState()
    m.header.frame_id = "pcr_base"
    m.name = list(TENSION_NAMES) if names is None else names
    m.effort = [float(e) for e in effort]
    return m


SIMULATOR_REFUSALS = {
    "wrong_length": lambda: _state([1.0] * 8, names=[]),
    "nan": lambda: _state([math.nan] + [1.0] * 8),
    "wrong_names": lambda: _state([1.0] * 9, names=[f"joint{i}" for i in range(9)]),
    "out_of_bounds": lambda: _state([1.0] * 4 + [25.0] + [1.0] * 4),
}


@pytest.mark.parametrize("kind", list(SIMULATOR_REFUSALS))
def test_simulator_refused_tension_states_change_nothing(simulator, probe, kind):
    node, topics, diag, good = simulator
    keep = _Pacer(lambda: topics.send_tensions(good))
    before = _fresh(probe, diag, keep)
    _run_phase(probe, keep, lambda: topics.pub_state.publish(SIMULATOR_REFUSALS[kind]()))
    sent = int(PHASE / REFUSED_PERIOD)

    def refused():
        return (
            _count(diag, "rejected")
            + _count(diag, "skipped")
            - int(before["rejected"])
            - int(before["skipped"])
        )

    assert probe.spin_until(lambda: refused() >= sent // 2, ANSWER_S, keep), (kind, diag.latest(), node.log)
    d = diag.latest()[2]
    assert int(d["rejected"]) > int(before["rejected"]), d
    assert int(d["unstamped_ignored"]) == int(before["unstamped_ignored"]), (kind, d)
    # the plain commands kept being taken (the same tensions again: counted as repeated)
    assert int(d["repeated"]) + int(d["solved"]) > int(before["repeated"]) + int(before["solved"]), d
    assert probe.spin_until(lambda: diag.latest()[0] == 0, ANSWER_S), (
        diag.latest()
    )  # the level follows the window
    assert int(diag.latest()[2]["rejected"]) >= int(d["rejected"])
    assert node.alive, node.log

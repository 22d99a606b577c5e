"""simulator_node's measurements over real DDS: a plant with a lag (config/plant_mismatch.yaml) runs on
its own clock, measured at ``plant_rate_hz`` only (a command changes the plant and publishes nothing);
with ``plant_rate_hz`` 0 it is measured once per command. Judged on the node's own counts between two
of its /diagnostics (exact, whatever the load) and on the stamps the probe receives: each measurement
carries the stamp of a command the probe sent, the latest applied before it (never going back); its
platform_position_sampled copy (the same point) is stamped that stamp plus the time the command had
acted on the plant at the instant shown: never negative, never more than the probe's own time from
sending that command to receiving the copy, and growing over the ticks that show one command."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from pcr_ros import messages
from pcr_ros.bench.harness import STARTUP_S, NodeProcess, Probe, random_domain_id

pytestmark = pytest.mark.ros

PLANT = Path(__file__).resolve().parents[1] / "config" / "plant_mismatch.yaml"
COMMANDS = 40  # commands the node must have solved between the two /diagnostics compared


@pytest.fixture(scope="module")
def domain():
    return random_domain_id()


@pytest.fixture(scope="module")
def probe(domain):
    p = Probe(domain, "plant_clock_probe")
    yield p
    p.close()


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _run(probe, domain: int, ns: str, plant_rate_hz: float):
    """Stamped commands, each different, at up to 100 Hz until the node has solved ``COMMANDS`` more
    between two of its /diagnostics; returns (those two diagnostics' values, the stamps (ns) sent since
    the first of them, the platform_pose and platform_position stamps (ns) received, in order, and the
    platform_position_sampled checks' inputs: (sent stamp ns -> monotonic send time, the platform_position
    (stamp ns, point), the platform_position_sampled (stamp ns, point, monotonic receive time)))."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    n = probe.node
    poses, positions, diags, points, sampled, sent_at = [], [], [], [], [], {}
    n.create_subscription(
        PoseStamped, f"{ns}/platform_pose", lambda m: poses.append(_ns(m.header.stamp)), qos
    )

    def on_position(m):
        positions.append(_ns(m.header.stamp))
        points.append((_ns(m.header.stamp), (m.point.x, m.point.y, m.point.z)))

    n.create_subscription(PointStamped, f"{ns}/platform_position", on_position, qos)
    n.create_subscription(
        PointStamped,
        f"{ns}/platform_position_sampled",
        lambda m: sampled.append((_ns(m.header.stamp), (m.point.x, m.point.y, m.point.z), time.monotonic())),
        qos,
    )
    n.create_subscription(JointState, f"{ns}/measured_tensions", lambda m: None, qos)

    def on_diag(arr):
        for st in arr.status:
            if st.name.startswith(f"{ns}/simulator_node"):
                diags.append({kv.key: kv.value for kv in st.values})

    n.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    pub = n.create_publisher(JointState, f"{ns}/tension_state", qos)
    sent, last_sent = [], [0.0]

    def send():
        if time.monotonic() - last_sent[0] < 0.01:
            return
        last_sent[0] = time.monotonic()
        k = len(sent)
        stamp = n.get_clock().now()
        sent.append(stamp.nanoseconds)
        sent_at[stamp.nanoseconds] = time.monotonic()
        tensions = 2.0 + 0.5 * np.sin(0.3 * k + np.arange(messages.N_TENSIONS))
        pub.publish(messages.joint_state_msg(tensions, stamp.to_msg(), "pcr_base"))

    def matched():  # solving our commands, and measured_tensions reach us (counted only then)
        d = diags[-1] if diags else {}
        return int(d.get("solved", 0)) > 0 and int(d.get("measured_published", 0)) > 0 and poses and positions

    sim = NodeProcess(
        "simulator_node",
        domain,
        {"robot": str(PLANT), "plant_rate_hz": plant_rate_hz, "diagnostics_period": 0.2},
        namespace=ns,
    )
    try:
        assert probe.wait_for_subscriber(pub, STARTUP_S), sim.log
        assert probe.spin_until(matched, STARTUP_S, send), (diags[-1:], sim.log[-2000:])
        first, i0 = diags[-1], len(sent)
        more = lambda: int(diags[-1]["solved"]) - int(first["solved"]) >= COMMANDS  # noqa: E731
        assert probe.spin_until(more, STARTUP_S, send), (diags[-1], sim.log[-2000:])
        last = diags[-1]
        probe.spin_for(0.2)  # the measurements in flight
        assert sim.alive and sim.stop() == 0, sim.log
    finally:
        sim.stop()
    return first, last, sent[i0:], poses, positions, (sent_at, points, sampled)


def _sampled_ages(sent, checks) -> list[tuple[int, float]]:
    """(command stamp ns, age s) of each platform_position_sampled since ``sent[0]``, paired with its
    platform_position by content (the same point, published together); the bounds of the docstring."""
    sent_at, points, sampled = checks
    stamp_of = {p: st for st, p in points}  # a point -> the stamp of the platform_position carrying it
    out = []
    for st, p, received in sampled:
        command = stamp_of.get(p)
        if command is None or command < sent[0]:
            continue
        age = 1e-9 * (st - command)
        assert 0.0 <= age <= received - sent_at[command], (age, received - sent_at[command])
        out.append((command, age))
    assert len(out) >= 0.9 * len([1 for st, _ in points if st >= sent[0]])
    return out


def _delta(first, last, key) -> int:
    return int(last[key]) - int(first[key])


def _stamps(sent, poses, positions):
    """The measurements stamped since ``sent[0]``: the same stamps on both topics (published together;
    the node stopped between the two of its last measurement at most), every one a command's that the
    probe sent, never going back."""
    tagged, also = [s for s in poses if s >= sent[0]], [s for s in positions if s >= sent[0]]
    n = min(len(tagged), len(also))
    assert tagged[:n] == also[:n] and abs(len(tagged) - len(also)) <= 1
    assert tagged and set(tagged) <= set(sent)
    assert np.all(np.diff(tagged) >= 0)
    return tagged


def test_a_lagged_plant_is_measured_on_its_clock_only(domain, probe):
    first, last, sent, poses, positions, checks = _run(probe, domain, "/clock_25", 25.0)
    assert last["measured_on"] == "plant clock (25 Hz)"
    solved, ticks = _delta(first, last, "solved"), _delta(first, last, "plant_ticks")
    assert solved >= COMMANDS and ticks > 0
    # every measurement is a tick of the plant's clock: no command published one
    assert _delta(first, last, "poses_published") == ticks == _delta(first, last, "measured_published")
    tagged = _stamps(sent, poses, positions)
    assert len(set(tagged)) < len(sent)  # commands at up to 100 Hz, measured at 25 Hz
    ages = _sampled_ages(sent, checks)
    for command in {c for c, _ in ages}:  # ticks showing one command: each later than the previous
        assert np.all(np.diff([a for c, a in ages if c == command]) > 0)


def test_without_a_plant_clock_each_command_is_measured_once(domain, probe):
    first, last, sent, poses, positions, checks = _run(probe, domain, "/clock_0", 0.0)
    assert last["measured_on"] == "each command" and last["plant_ticks"] == "0"
    solved = _delta(first, last, "solved")
    assert solved >= COMMANDS
    assert _delta(first, last, "poses_published") == solved == _delta(first, last, "measured_published")
    _stamps(sent, poses, positions)
    _sampled_ages(sent, checks)

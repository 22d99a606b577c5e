"""A stall of the node itself is no silence of its inputs (issue 20): the timeout judge
(``pcr_ros.safety.AwakeClock`` / ``Silence``) on exact clocks, then inverse_node and trajectory_node
SIGSTOPped for twice their input timeout while their inputs keep arriving (no timeout, nothing held or
released, the slew limit held: DDS source timestamps), against a real silence of the same length
(a timeout); simulator_node SIGSTOPped for longer than its stamped-command priority takes no plain
copy of a command after it. Assertions are on the nodes' own counts and on stamps, never on this
machine's speed.
"""

from __future__ import annotations

import contextlib
import gc
import math
import re
import signal
import time

import numpy as np
import pytest
from slew_checks import Timed, _violations, hear_the_first_command
from test_ros_nodes import MODEL_PATH, Topics, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_safety import Diagnostics

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess
from pcr_ros.robot_source import command_bounds
from pcr_ros.safety import AwakeClock, Silence


# ------------------------------------------------------------------------ the judge (fast tier)
def _ticks(clock, t0, t1, period):
    """Tick ``clock`` every ``period`` s in [t0, t1]; the tick times."""
    ts = t0 + period * np.arange(int(round((t1 - t0) / period)) + 1)
    for t in ts:
        clock.tick(float(t))
    return ts


def _clock(period=0.02, timeout=0.5, t0=0.0):
    """A clock ticked from ``t0`` and a silence on it."""
    c = AwakeClock(period, (timeout,))
    assert c.tick(t0) == 0.0  # the first tick starts it
    return c, Silence(c)


def test_the_stall_gap_is_half_the_shortest_timeout_at_least_two_periods():
    c = AwakeClock(0.02, (0.5, 0.3))
    assert c.max_gap == pytest.approx(0.15)
    c.judge(0.0, 0.5)  # 0 = off: not judged
    assert c.max_gap == pytest.approx(0.25)
    c.judge(0.01)
    assert c.max_gap == pytest.approx(0.04)  # two periods
    c.judge()
    assert c.max_gap == pytest.approx(0.04)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError):
            AwakeClock(bad)


def test_the_clock_starts_at_the_first_tick():
    """However long a node takes to start spinning, that is no stall."""
    c = AwakeClock(0.02, (0.5,))
    assert c.read(5.0) == 5.0
    assert c.tick(7.0) == 0.0 and c.stalls == 0 and c.read(7.0) == 7.0


def test_without_a_stall_awake_time_is_wall_time_and_a_silence_times_out_within_one_tick():
    period, timeout = 0.02, 0.5
    c, s = _clock(period, timeout, t0=10.0)
    assert s.seconds(10.0) == math.inf and not s.exceeds(timeout, 10.0)  # nothing heard yet
    s.heard(10.013)
    verdict = None
    rng = np.random.default_rng(3)
    t = 10.0
    while verdict is None:  # late ticks (up to max_gap) are no stall
        t += period + float(rng.uniform(0.0, c.max_gap - period))
        assert c.tick(t) == 0.0
        assert c.read(t) == pytest.approx(t)
        if s.exceeds(timeout, t):
            verdict = t
    assert c.stalls == 0 and c.longest_stall_s == 0.0
    assert 10.013 + timeout < verdict <= 10.013 + timeout + c.max_gap
    assert s.seconds(verdict) == pytest.approx(verdict - 10.013)
    assert not s.exceeds(0.0, verdict)  # 0 = off


def test_a_stall_is_no_silence_and_what_it_queued_is_taken_before_a_verdict():
    """The process stops 1 s (twice the timeout) right after an input; inputs queued meanwhile are
    taken after the first tick: no verdict there, and silence 0 after them."""
    period, timeout = 0.02, 0.5
    c, s = _clock(period, timeout)
    _ticks(c, 0.0, 1.0, period)
    s.heard(1.005)
    gap = c.tick(2.02)  # the next tick after the stall (due at 1.02)
    assert gap == pytest.approx(1.02) and c.stalls == 1 and c.longest_stall_s == pytest.approx(1.02)
    assert not s.exceeds(timeout, 2.02)
    assert s.seconds(2.02) == pytest.approx(1.0 + c.max_gap - 1.005)  # max_gap of it counts
    s.heard(2.021)  # what was queued
    assert s.seconds(2.05) == pytest.approx(0.029)


def test_a_real_silence_across_a_stall_still_times_out_after_timeout_minus_max_gap():
    period, timeout = 0.02, 0.5
    c, s = _clock(period, timeout)
    _ticks(c, 0.0, 1.0, period)
    s.heard(1.0)
    c.tick(2.5)  # a stall of 1.5 s, nothing queued
    assert not s.exceeds(timeout, 2.5)
    verdict = next(t for t in _ticks(c, 2.52, 4.0, period) if s.exceeds(timeout, t))
    assert 2.5 + timeout - c.max_gap < verdict <= 2.5 + timeout - c.max_gap + period + 1e-9


def test_an_input_before_the_first_tick_after_a_stall_is_judged_on_the_same_clock():
    """rclpy may run a subscription before the timer after a stall: the uncounted stall is discounted
    in every reading, and the awake time never goes back nor runs faster than wall time."""
    period, timeout = 0.02, 0.5
    c, s = _clock(period, timeout)
    c.tick(0.02)
    a = c.read(1.5)  # 1.48 s after the last tick: all but max_gap of it is a stall
    assert a == pytest.approx(0.02 + c.max_gap)
    s.heard(1.5)
    c.tick(1.51)
    assert c.read(1.51) == pytest.approx(a)  # continuous through the tick
    assert s.seconds(1.53) == pytest.approx(0.02)
    rng = np.random.default_rng(0)
    t, last = 1.51, c.read(1.51)
    for _ in range(2000):  # random ticks, stalls and readings
        t0 = t
        t += float(rng.uniform(0, 0.05) if rng.random() < 0.9 else rng.uniform(0, 2.0))
        if rng.random() < 0.7:
            c.tick(t)
        now = c.read(t)
        assert last - 1e-12 <= now <= last + (t - t0) + 1e-12
        last = now
    assert c.stalls > 0


# --------------------------------------------------------------------------- the nodes over DDS
STALL_S = 2.0  # SIGSTOP length: twice the nodes' input timeout below
TIMEOUT_S = 1.0
RATE_HZ = 50.0  # the inputs' rate


@contextlib.contextmanager
def _no_collector_pauses():
    """No full collection of this (large) test process's heap while the probe streams: a pause of the
    probe would be a real silence of the node's inputs."""
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()


def _stream(probe, seconds, publish):
    """``publish()`` at RATE_HZ for ``seconds`` (probe clock), spinning between."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        publish()
        probe.spin_for(1.0 / RATE_HZ)


def _fresh(probe, diag, pred=lambda values: True, step=None) -> dict:
    """The values of the first /diagnostics status newer than now that satisfies ``pred``."""
    n0 = len(diag.all())
    found = []

    def seen():
        found[:] = [v for _, _, v in diag.all()[n0:] if pred(v)][:1]
        return bool(found)

    assert probe.spin_until(seen, ANSWER_S, step), diag.all()[-1:]
    return found[0]


def _stopped(node, seconds, probe, publish) -> float:
    """SIGSTOP ``node`` for ``seconds`` while ``publish()`` keeps streaming, then SIGCONT; the monotonic
    time of the SIGCONT."""
    node.proc.send_signal(signal.SIGSTOP)
    try:
        _stream(probe, seconds, publish)
    finally:
        node.proc.send_signal(signal.SIGCONT)
    return time.monotonic()


#: the probe's longest feed gap that still tests a stopped node: its inputs kept arriving
FEED_GAP_S = 0.3
#: a publication to a stopped process was seen to block the probe for 1 s (Fast DDS's shared-memory
#: transport checks whether the reader of a full port is alive): an episode in which the probe itself
#: paused is no test of the node, and is run again, at most this many times in all
EPISODES = 3


class Feed:
    """``publish()`` with the monotonic time of each call: whether the probe itself paused."""

    def __init__(self, publish):
        self.publish, self.times = publish, []

    def __call__(self):
        self.times.append(time.monotonic())
        self.publish()

    def longest_gap(self, since: float) -> float:
        """The longest gap between calls from ``since`` (monotonic s) to now, s: the gap spanning
        ``since`` and the one up to now included."""
        t = [x for x in self.times if x >= since]
        before = [x for x in self.times if x < since]
        return float(np.diff(before[-1:] + t + [time.monotonic()]).max())


@pytest.mark.ros
def test_inverse_node_stopped_while_targets_arrive_is_no_timeout_a_real_silence_is(domain, probe, model):
    """Settled on target a; SIGSTOP for twice command_timeout while target b streams, SIGCONT: no
    timeout, nothing held or released, the stall counted; the step to b after the stall is one
    1 / hold_rate_hz step (every step from the first command checked in source time). Then a real
    silence of the same length: a timeout (release), judged within the silence's length."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    ns = "/stall_inverse"
    rate, hold = 20.0, 50.0
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "command_timeout": TIMEOUT_S,
            "timeout_action": "release",  # a spurious timeout would drop the load
            "max_slew_rate": rate,
            "hold_rate_hz": hold,
            "tension_min": 0.5,
            "diagnostics_period": 0.2,
            "startup_wait": 0.0,
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        timed = Timed(probe, Float64MultiArray, f"{ns}/tensions", "data")
        pub = probe.node.create_publisher(
            PointStamped, f"{ns}/target_stamped", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        assert probe.wait_for_subscriber(pub), node.log
        hear_the_first_command(probe, diag, timed, readers=2)  # Topics' and ours
        a, b = _targets(model, 2)

        def target(p):
            """Publishes p, stamped now."""

            def publish():
                m = PointStamped()
                m.header.frame_id = "pcr_base"
                m.header.stamp = probe.node.get_clock().now().to_msg()
                m.point.x, m.point.y, m.point.z = (float(c) for c in p)
                pub.publish(m)

            return publish

        def settled(unlike=None, like=None, n=10):
            """The last n commands are equal (the ramp is over), and not ``unlike`` / ``like``."""
            last = timed.rows[-1][1] if timed.rows else None
            return (
                len(timed) >= n
                and all(np.array_equal(r[1], last) for r in timed.rows[-n:])
                and (unlike is None or not np.array_equal(last, unlike))
                and (like is None or np.array_equal(last, like))
            )

        streams = (target(a), target(b))
        assert probe.spin_until(settled, ANSWER_S, lambda: _stream(probe, 0.1, streams[0])), node.log

        def stalled(v):  # a status after the stop: the node counted it
            return int(v["stalls"]) > int(d0["stalls"])

        for k in range(EPISODES):  # a to b, (b to a, a to b, if the probe paused: see FEED_GAP_S)
            here, there = streams[k % 2], Feed(streams[(k + 1) % 2])
            at_a = timed.rows[-1][1]  # (the command before the stop, whichever target it is)

            def more_b():
                _stream(probe, 0.1, there)

            with _no_collector_pauses():  # (its collection first, then the inputs stream again)
                # compared with the counts before the stop: the probe itself may pause on a loaded machine
                d0 = _fresh(probe, diag, step=lambda: _stream(probe, 0.1, here))
                n_stall, lines = len(timed), node.log.count("command timeout")
                resumed = _stopped(node, STALL_S, probe, there)
                assert probe.spin_until(lambda: settled(unlike=at_a), ANSWER_S, more_b), node.log
                d = _fresh(probe, diag, stalled, more_b)
            gap = there.longest_gap(resumed)
            if gap < FEED_GAP_S:
                break
        assert gap < FEED_GAP_S, f"the probe paused for {gap:.3f} s after the stop in every episode"
        at_b = timed.rows[-1][1]
        assert np.abs(at_b - at_a).max() > 2 * rate / hold, (at_a, at_b)  # b is a ramp away
        assert (d["timeouts"], d["held"]) == (d0["timeouts"], d0["held"]), (d0, d, node.log)
        assert node.log.count("command timeout") == lines, node.log
        assert float(d["longest_stall_s"]) >= 0.9 * STALL_S, d  # the node saw the stop
        assert re.search(r"\[WARN\].*stalls \(no timer tick for", node.log), node.log
        # the first command after the stall: one full 1 / hold_rate_hz step from a towards b (the time
        # since the previous publication bounds it, capped), the ramp going on from there
        first = next(r for r in timed.rows[n_stall:] if not np.array_equal(r[1], at_a))[1]
        assert np.abs(first - at_a).max() == pytest.approx(rate / hold, abs=1e-9), (first, at_a)
        assert np.all(np.abs(first - at_b) <= np.abs(at_a - at_b) + 1e-12)
        # a real silence of the same length, the node awake: a timeout, judged within that length
        probe.spin_for(STALL_S)
        timeouts = int(d["timeouts"]) + 1
        _fresh(probe, diag, lambda v: int(v["timeouts"]) == timeouts and v["timed_out_now"] == "True")
        silence = float(re.findall(r"command timeout: no valid target for ([0-9.e+-]+) s", node.log)[-1])
        assert TIMEOUT_S <= silence <= STALL_S, node.log  # (printed to 3 digits)
        assert probe.spin_until(lambda: settled(like=at_b), ANSWER_S, more_b), node.log
        assert "command timeout over" in node.log
        assert timed.heard_every_publication(), timed.seqs[:5]
        lo = command_bounds(model.make_robot(), 0.5, 20.0)[0]
        bad = _violations(timed.rows, rate, hold, start=lo)
        assert not bad, f"{len(bad)} of {len(timed)} over the limit (dt s, step N, allowed N): {bad[:5]}"
        assert node.stop() == 0


@pytest.mark.ros
def test_trajectory_node_stopped_while_feedback_arrives_is_no_broken_loop_a_real_silence_is(domain, probe):
    """The probe streams platform_position and tension_state (a motion-capture system and an inverse
    node); SIGSTOP trajectory_node for twice feedback_timeout, SIGCONT: no broken loop, the stall
    counted. Then platform_position stops for the same length: the loop is reported broken (and OK
    again when it returns)."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    ns = "/stall_traj"
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub_m = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    pub_s = probe.node.create_publisher(JointState, f"{ns}/tension_state", qos)
    topics = Topics(probe, ns)
    diag = Diagnostics(topics, "trajectory_node")
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            "cycles": 0,
            "period": 2.0,
            "rate_hz": RATE_HZ,
            "settle_time": 0.0,
            "feedback_timeout": TIMEOUT_S,
            "diagnostics_period": 0.2,
            "measurement_timeout": STARTUP_S,
        },
        namespace=ns,
    )

    setpoints = []  # the robot tracks: each measurement is the latest setpoint + 0.5 mm, its stamp
    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", setpoints.append, qos)

    def measurement():
        if setpoints:
            m = PointStamped()
            m.header = setpoints[-1].header
            p = setpoints[-1].point
            m.point.x, m.point.y, m.point.z = p.x + 0.0005, p.y, p.z
            pub_m.publish(m)

    def state():
        s = JointState()
        s.header.stamp = probe.node.get_clock().now().to_msg()
        pub_s.publish(s)

    def both_now():
        measurement()
        state()

    both = Feed(both_now)

    def fresh(pred):  # a status newer than now satisfies pred
        n0 = len(diag.all())
        return lambda: any(pred(lvl, msg, v) for lvl, msg, v in diag.all()[n0:])

    try:
        # both inputs heard (the node's own ages), the loop OK
        assert probe.spin_until(
            lambda: (
                (d := diag.latest())[1].startswith("running")
                and "tension_state_age_s" in d[2]
                and "loop broken" not in d[1]
            ),
            STARTUP_S,
            lambda: _stream(probe, 0.1, both),
        ), (diag.all()[-1:], traj.log)

        def stalled(v):  # a status after the stop: the node counted it
            return int(v["stalls"]) > int(d0["stalls"])

        for _ in range(EPISODES):
            with _no_collector_pauses():  # (its collection first, then the inputs stream again)
                # compared with the counts before the stop: the probe itself may pause on a loaded machine
                d0 = _fresh(probe, diag, step=lambda: _stream(probe, 0.1, both))
                lines = traj.log.count("loop broken")
                resumed = _stopped(traj, STALL_S, probe, both)
                # on for longer than the silence the judge allows after a stall (timeout - max_gap = 0.5 s)
                _stream(probe, 0.8 * TIMEOUT_S, both)
                d = _fresh(probe, diag, stalled, lambda: _stream(probe, 0.1, both))
            gap = both.longest_gap(resumed)
            if gap < FEED_GAP_S:
                break
        assert gap < FEED_GAP_S, f"the probe paused for {gap:.3f} s after the stop in every episode"
        assert d["feedback_timeouts"] == d0["feedback_timeouts"], (d0, d, traj.log[-2000:])
        assert traj.log.count("loop broken") == lines, traj.log
        assert float(d["longest_stall_s"]) >= 0.9 * STALL_S, d  # the node saw the stop
        # a real silence of platform_position, the node awake: the loop is broken within that length
        broken = fresh(lambda lvl, msg, v: lvl == 1 and "loop broken: no platform_position" in msg)
        _stream(probe, STALL_S, state)
        assert probe.spin_until(broken, ANSWER_S, lambda: _stream(probe, 0.1, state)), traj.log
        assert int(diag.latest()[2]["feedback_timeouts"]) == int(d["feedback_timeouts"]) + 1, diag.latest()
        silence = float(re.findall(r"loop broken: no platform_position for ([0-9.]+) s", traj.log)[-1])
        assert TIMEOUT_S <= silence <= STALL_S, traj.log
        back = fresh(lambda lvl, msg, v: lvl == 0 and msg.startswith("running") and "loop broken" not in msg)
        assert probe.spin_until(back, ANSWER_S, lambda: _stream(probe, 0.1, both)), traj.log
        assert "loop feedback back" in traj.log
    finally:
        rc = traj.stop()
    assert rc == 0, traj.log


SIM_STOP_S = 0.8  # > the 0.5 s stamped priority (the stall judge's half-timeout: 0.25 s), < 1 s


@pytest.mark.ros
def test_simulator_node_stopped_while_commands_arrive_takes_no_plain_copy(domain, probe):
    """The probe streams each command twice, as inverse_node does: stamped (tension_state) and plain
    (tensions). SIGSTOP simulator_node for longer than its 0.5 s stamped priority, SIGCONT: its queue
    holds both copies, the plain one first; a judge on wall time took that plain copy (a measurement
    stamped with the simulator's clock instead of the command's stamp). On the awake clock every
    measurement after the stall carries the stamp of a stamped command, and the stall is counted."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    ns = "/stall_sim"
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub_state = probe.node.create_publisher(JointState, f"{ns}/tension_state", qos)
    topics = Topics(probe, ns)
    diag = Diagnostics(topics, "simulator_node")
    sent = set()  # (sec, nanosec) of every stamped command
    k = [0]

    def both_now():
        k[0] += 1
        t = [1.0 + 0.5 * math.sin(0.05 * k[0] + i) for i in range(9)]
        s = JointState()
        s.header.stamp = probe.node.get_clock().now().to_msg()
        s.effort = t
        sent.add((s.header.stamp.sec, s.header.stamp.nanosec))
        pub_state.publish(s)
        topics.pub_tensions.publish(Float64MultiArray(data=t))

    both = Feed(both_now)
    sim = NodeProcess("simulator_node", domain, {"diagnostics_period": 0.2}, namespace=ns)
    try:
        assert probe.wait_for_subscriber(pub_state), sim.log
        assert probe.wait_for_subscriber(topics.pub_tensions), sim.log
        # the stamped copies win (plain ones ignored) and the measurements carry their stamps
        assert probe.spin_until(
            lambda: (
                int(diag.latest()[2].get("unstamped_ignored", 0)) > 0
                and any((p.header.stamp.sec, p.header.stamp.nanosec) in sent for p in topics.positions)
            ),
            STARTUP_S,
            lambda: _stream(probe, 0.1, both),
        ), sim.log
        for _ in range(EPISODES):  # (the stop is shorter than the probe's 1 s blocks, see FEED_GAP_S)
            with _no_collector_pauses():
                d0 = _fresh(probe, diag, step=lambda: _stream(probe, 0.1, both))
                n0 = len(topics.positions)
                resumed = _stopped(sim, SIM_STOP_S, probe, both)
                # a status after the stop and after what it queued (the overdue timers run first)
                _stream(probe, 0.5, both)
                d = _fresh(
                    probe,
                    diag,
                    lambda v: (
                        int(v["stalls"]) > int(d0["stalls"]) and int(v["received"]) > int(d0["received"]) + 10
                    ),
                    lambda: _stream(probe, 0.1, both),
                )
            gap = both.longest_gap(resumed)
            if gap < FEED_GAP_S:
                break
        assert gap < FEED_GAP_S, f"the probe paused for {gap:.3f} s after the stop in every episode"
        after = topics.positions[n0:]
        foreign = [p.header.stamp for p in after if (p.header.stamp.sec, p.header.stamp.nanosec) not in sent]
        assert after and not foreign, (len(after), foreign[:3], sim.log)
        assert float(d["longest_stall_s"]) >= 0.9 * SIM_STOP_S, d  # the node saw the stop
        assert int(d["unstamped_ignored"]) > int(d0["unstamped_ignored"]), (d0, d)
    finally:
        rc = sim.stop()
    assert rc == 0, sim.log

"""trajectory_node in its own process with the probe closing the loop (it answers each setpoint with a
measurement, sometimes a bad one); and topic remapping of simulator_node."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def probe():
    p = Probe(random_domain_id())
    yield p
    p.close()


def test_waypoints_trajectory_rejects_bad_measurements_and_reports(probe, tmp_path):
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    # the last one lies 5 mm above the default robot's workspace: named at start-up, never moved
    waypoints = np.array([[0.0, 0.0, 0.296], [0.004, 0.0, 0.296], [0.004, 0.004, 0.297], [0.0, 0.0, 0.305]])
    wp = tmp_path / "wp.yaml"
    wp.write_text("waypoints:\n" + "".join(f"  - [{x}, {y}, {z}]\n" for x, y, z in waypoints))
    ns = "/traj_wp"
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    offset = np.array([0.0005, 0.0, 0.0])  # the "robot" misses every setpoint by 0.5 mm in x
    targets, stats = [], []
    pub = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    count = [0]

    def answer(msg: PointStamped):
        p = msg.point
        targets.append([p.x, p.y, p.z])
        count[0] += 1
        m = PointStamped()
        m.header.stamp = msg.header.stamp  # the measurement answers this setpoint (stamp-paired)
        m.header.frame_id = "pcr_base"
        x, y, z = np.array([p.x, p.y, p.z]) + offset
        if count[0] % 10 == 5:
            x = math.nan  # bad measurement: must be ignored
        elif count[0] % 10 == 7:
            m.header.frame_id = "some_other_frame"  # wrong frame: must be ignored
            x += 1.0
        m.point.x, m.point.y, m.point.z = float(x), float(y), float(z)
        pub.publish(m)

    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", answer, qos)
    probe.node.create_subscription(Float64MultiArray, f"{ns}/tracking_stats", stats.append, qos)
    csv, png = tmp_path / "wp.csv", tmp_path / "wp.png"
    traj = NodeProcess(
        "trajectory_node",
        probe.context.get_domain_id(),
        {
            "shape": "waypoints",
            "waypoints_file": str(wp),
            "period": 1.5,
            "cycles": 2,
            "rate_hz": 40.0,
            "settle_time": 0.2,
            "output_csv": str(csv),
            "output_plot": str(png),
        },
        namespace=ns,
    )
    try:
        assert probe.spin_until(lambda: not traj.alive, STARTUP_S), traj.log
        probe.spin_for(0.3)
    finally:
        traj.stop()
    assert traj.proc.returncode == 0, traj.log
    pts = np.asarray(targets)
    assert np.all(np.isfinite(pts))
    # every setpoint lies on the closed polyline through the waypoints
    closed = np.vstack([waypoints, waypoints[:1]])
    d = np.min(
        [
            np.linalg.norm(np.cross(pts - a, b - a), axis=1) / np.linalg.norm(b - a)
            for a, b in zip(closed[:-1], closed[1:])
        ],
        axis=0,
    )
    assert d.max() < 1e-9
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 9], 0.0005, rtol=1e-6)  # paired error; bad measurements not counted
    assert set(rows[:, 1].astype(int)) == {0, 1}
    assert png.read_bytes()[:4] == b"\x89PNG"
    final = np.asarray(stats[-1].data)  # [rms, max, c0 rms, c0 max, c1 rms, c1 max] vs the latest setpoint
    assert final.shape == (6,)
    e = rows[:, 8]
    np.testing.assert_allclose(final[:2], [np.sqrt(np.mean(e**2)), e.max()], rtol=1e-6)
    assert "rejected measurement" in traj.log and "NaN" in traj.log
    unreachable = [line for line in traj.log.splitlines() if "is unreachable: the closest position" in line]
    assert len(unreachable) == 1 and "waypoint 4 [0.0, 0.0, 305.0] mm" in unreachable[0], traj.log
    assert "3 of 4 checked reachable" in traj.log, traj.log


def test_trajectory_node_without_measurements_gives_up_with_exit_code_1(probe):
    traj = NodeProcess(
        "trajectory_node",
        probe.context.get_domain_id(),
        {"measurement_timeout": 1.0, "cycles": 1},
        namespace="/traj_alone",
    )
    rc = traj.wait(STARTUP_S)
    assert rc == 1, traj.log
    assert "no platform_position" in traj.log
    traj.stop()


def test_simulator_topics_can_be_remapped(probe):
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got = []
    pub = probe.node.create_publisher(Float64MultiArray, "/remapped/command", qos)
    probe.node.create_subscription(PointStamped, "/remapped/measured", got.append, qos)
    sim = NodeProcess(
        "simulator_node",
        probe.context.get_domain_id(),
        {"frame_id": "robot_base"},
        remaps={"tensions": "/remapped/command", "platform_position": "/remapped/measured"},
    )
    try:
        assert probe.wait_for_subscriber(pub), sim.log
        msg = Float64MultiArray()
        msg.data = [2.0] + [0.0] * 8
        assert probe.spin_until(lambda: got, ANSWER_S, lambda: (pub.publish(msg), probe.spin_for(0.3))), (
            sim.log
        )
        assert got[-1].header.frame_id == "robot_base"
        assert got[-1].point.z < 0.3
    finally:
        assert sim.stop() == 0


class _Diag:
    """/diagnostics statuses of one node (name prefix), in arrival order: (level, message, values)."""

    def __init__(self, probe, prefix):
        from diagnostic_msgs.msg import DiagnosticArray

        self.prefix, self.got = prefix, []
        probe.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 100)

    def _on(self, arr):
        for st in arr.status:
            if st.name.startswith(self.prefix):
                level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
                self.got.append((level, st.message, {kv.key: kv.value for kv in st.values}))


def _answer_setpoints(probe, ns):
    """The probe closes the loop: every target_stamped is answered at once by a platform_position with
    its stamp, 0.5 mm off in x. Returns the count of answers."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    count = [0]

    def answer(msg):
        count[0] += 1
        m = PointStamped()
        m.header = msg.header
        m.point.x, m.point.y, m.point.z = msg.point.x + 0.0005, msg.point.y, msg.point.z
        pub.publish(m)

    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", answer, qos)
    return count


def test_diagnostics_cost_does_not_grow_with_the_samples(probe):
    """An endless run at 1 kHz: the time the node spends on the statistics of one /diagnostics message
    (its own ``summary_ms``) with 10x the samples stays what it was (it used to walk every sample:
    linear in their number); the statistics stay right (the probe's 0.5 mm offset)."""
    ns = "/traj_cost"
    count = _answer_setpoints(probe, ns)
    diag = _Diag(probe, f"{ns}/trajectory_node")
    traj = NodeProcess(
        "trajectory_node",
        probe.context.get_domain_id(),
        {"cycles": 0, "period": 2.0, "rate_hz": 1000.0, "settle_time": 0.1, "diagnostics_period": 0.1},
        namespace=ns,
    )

    def samples(entry):
        return int(entry[2]["samples"])

    def window(lo, hi):
        return [float(d[2]["summary_ms"]) for d in diag.got if lo <= samples(d) < hi]

    try:
        assert probe.spin_until(lambda: len(window(300, 10**9)) >= 10, 120), traj.log
        early = [d for d in diag.got if samples(d) >= 300][:10]
        n_early = samples(early[-1])
        assert probe.spin_until(lambda: len(window(10 * n_early, 10**9)) >= 10, 300), (n_early, traj.log)
    finally:
        rc = traj.stop()
    assert rc == 0, traj.log
    t_early = float(np.median([float(d[2]["summary_ms"]) for d in early]))
    late = window(10 * n_early, 10**9)[:10]
    assert float(np.median(late)) <= 2.0 * t_early + 0.2, (t_early, late, n_early)
    last = diag.got[-1][2]
    assert float(last["model_rms_mm"]) == pytest.approx(0.5, rel=1e-5)
    assert float(last["model_max_mm"]) == pytest.approx(0.5, rel=1e-5)  # the key msgs_doc names
    assert int(last["paired"]) > 10 * n_early and count[0] >= int(last["samples"])


def test_loop_reports_when_it_breaks_and_when_it_is_back(probe):
    """The three nodes: killing simulator_node (no more platform_position) turns trajectory_node's
    /diagnostics WARN within feedback_timeout, naming what stopped, and a new simulator_node makes it OK
    again; likewise killing inverse_node (no more tension_state)."""
    domain, ns = probe.context.get_domain_id(), "/traj_broken"
    diag = _Diag(probe, f"{ns}/trajectory_node")
    sim = NodeProcess("simulator_node", domain, namespace=ns)
    inv = NodeProcess("inverse_node", domain, namespace=ns)
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {"cycles": 0, "period": 4.0, "rate_hz": 50.0, "feedback_timeout": 0.5, "diagnostics_period": 0.2},
        namespace=ns,
    )
    procs = [sim, inv, traj]

    def seen(pred, since):
        return any(pred(d) for d in diag.got[since:])

    def healthy(d):
        return d[0] == 0 and d[1] == "running" and "tension_state_age_s" in d[2] and int(d[2]["samples"]) > 0

    def broken(what):
        return lambda d: d[0] == 1 and "loop broken" in d[1] and what in d[1]

    try:
        assert probe.spin_until(lambda: seen(healthy, 0), 240), (traj.log, sim.log, inv.log)
        for name, what in (("simulator_node", "no platform_position"), ("inverse_node", "no tension_state")):
            old = sim if name == "simulator_node" else inv
            mark = len(diag.got)
            old.proc.kill()  # a crash: no goodbye
            old.stop()
            assert probe.spin_until(lambda: seen(broken(what), mark), ANSWER_S), (
                name,
                diag.got[mark:],
                traj.log,
            )
            mark = len(diag.got)
            new = NodeProcess(name, domain, namespace=ns)
            procs.append(new)
            if name == "simulator_node":
                sim = new
            else:
                inv = new
            assert probe.spin_until(lambda: seen(healthy, mark), 240), (name, diag.got[mark:], new.log)
        assert int(diag.got[-1][2]["feedback_timeouts"]) >= 2
        assert "loop broken" in traj.log and "loop feedback back" in traj.log
    finally:
        for p in reversed(procs):
            p.stop()


def test_spinning_until_the_run_is_done_keeps_nothing_per_wake(probe):
    """run_nodes spins a finishing node (trajectory_node's ``finished``) without rclpy's
    spin_until_future_complete, which in Jazzy adds a done-callback to the future on every wake
    (ros2/rclpy#1374: an endless run grew by every message). 500 timer wakes: none left on the future,
    and the loop ends with the callback that completes it."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future

    from pcr_ros.runtime import _spin_until_done

    ctx = Context()
    rclpy.init(context=ctx, domain_id=probe.context.get_domain_id())
    try:
        node = rclpy.create_node("spin_until_done_probe", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        done, ticks, kept = Future(), [0], []

        def tick():
            ticks[0] += 1
            if ticks[0] == 499:
                kept.append(len(done._callbacks))  # what the waiting loop has attached to the future
            elif ticks[0] == 500:
                done.set_result(True)

        node.create_timer(0.001, tick)
        _spin_until_done(ex, done)
        assert ticks[0] == 500 and done.done()
        assert kept == [0]
    finally:
        rclpy.try_shutdown(context=ctx)


def test_a_platform_moving_along_the_path_between_setpoints_is_on_it(probe):
    """The probe is a robot that moves smoothly along the circle: each setpoint (stamp S) is answered by
    the path's position AGE s after S, as platform_position (stamped S: the setpoint held then is 0.094 mm
    away, AGE against half a setpoint period) and as platform_position_sampled (stamped S + AGE, the
    instant it shows), both published at S + AGE, not before (no measurement from the future).
    trajectory_node's error against the path is zero (to rounding), its stamp-paired error against the
    held setpoint is speed x (0.5 / rate_hz - AGE): each setpoint leads its stamp by half a period
    (``hold_lead``). While it runs, trajectory_node is SIGSTOPped for 30-60 ms again and again: its timer
    then ticks at the SIGCONT and again at the next period boundary, so two setpoints come closer than
    AGE and a sample is read back against the later one's (stamp, phase) (path_phase): exact only when
    every setpoint's stamp and phase are one instant (a load-made preemption between the two once gave
    0.026 mm)."""
    import random
    import signal
    import time
    from collections import deque

    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns, rate, period, size, age = "/traj_path", 50.0, 2.0, 0.01, 0.007
    centre = np.array([0.0, 0.0, 0.29])
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {
        t: probe.node.create_publisher(PointStamped, f"{ns}/{t}", qos)
        for t in ("platform_position", "platform_position_sampled")
    }
    lead = 0.5 / rate  # s: the setpoint is the path this long after its stamp (while running)
    due = deque()  # (publication time ns, topic, message), in stamp order
    moving_since, last_point = [None], [None]

    def answer(msg):
        xy = (msg.point.x, msg.point.y)
        if moving_since[0] is None and last_point[0] is not None and xy != last_point[0]:
            moving_since[0] = time.monotonic()  # running: the setpoints move
        last_point[0] = xy
        angle = math.atan2(msg.point.y - centre[1], msg.point.x - centre[0])
        angle += 2.0 * math.pi * (age - lead) / period  # the path at S + age
        point = centre + size * np.array([math.cos(angle), math.sin(angle), 0.0])
        s_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for topic, shift in (("platform_position", 0), ("platform_position_sampled", round(age * 1e9))):
            m = PointStamped()
            m.header.frame_id = msg.header.frame_id
            ns_ = s_ns + shift
            m.header.stamp.sec, m.header.stamp.nanosec = ns_ // 1_000_000_000, ns_ % 1_000_000_000
            m.point.x, m.point.y, m.point.z = (float(c) for c in point)
            due.append((s_ns + round(age * 1e9), topic, m))

    def publish_due():
        now = probe.node.get_clock().now().nanoseconds  # the setpoints' clock (both on system time)
        while due and due[0][0] <= now:
            _, topic, m = due.popleft()
            pubs[topic].publish(m)

    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", answer, qos)
    probe.node.create_timer(0.001, publish_due)
    diag = _Diag(probe, f"{ns}/trajectory_node")
    traj = NodeProcess(
        "trajectory_node",
        probe.context.get_domain_id(),
        {
            "shape": "circle",
            "centre": centre.tolist(),
            "size": size,
            "period": period,
            "cycles": 2,
            "rate_hz": rate,
            "settle_time": 0.2,
        },
        namespace=ns,
    )
    rng, pauses = random.Random(7), 0
    try:
        end = time.monotonic() + STARTUP_S + 2 * period
        while traj.alive and time.monotonic() < end:
            probe.spin_for(0.2)
            if moving_since[0] is not None and time.monotonic() - moving_since[0] > 0.3 and traj.alive:
                traj.proc.send_signal(signal.SIGSTOP)
                try:
                    time.sleep(rng.uniform(0.03, 0.06))
                finally:
                    traj.proc.send_signal(signal.SIGCONT)
                pauses += 1
        assert not traj.alive, traj.log
        probe.spin_for(0.3)
    finally:
        traj.stop()
    assert traj.proc.returncode == 0, traj.log
    assert pauses >= 8, pauses
    last = diag.got[-1][2]
    speed_mm = 2.0 * math.pi * size * 1e3 / period
    assert int(last["path_samples"]) >= 0.9 * int(last["paired"]) > 50
    assert float(last["path_rms_mm"]) <= 1e-5 and float(last["path_max_mm"]) <= 1e-5, last
    assert float(last["model_rms_mm"]) == pytest.approx(speed_mm * (lead - age), rel=0.01), last


def test_the_run_starts_once_the_measurements_show_the_loops_answer(probe):
    """Measurements that show no answer to the setpoints (their stamps are none of the setpoints' and
    no inverse_node answers: a plant still at rest, under load, before the inverse's first command
    came) keep trajectory_node settling however long they come; once they carry the setpoints'
    stamps it settles ``settle_time`` and runs, and no sample of the run is unpaired."""
    import json

    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/traj_answer"
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    answering = [False]

    def answer(msg):
        m = PointStamped()
        m.header.frame_id = msg.header.frame_id
        m.header.stamp = msg.header.stamp if answering[0] else probe.node.get_clock().now().to_msg()
        m.point = msg.point
        pub.publish(m)

    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", answer, qos)
    diag = _Diag(probe, f"{ns}/trajectory_node")
    traj = NodeProcess(
        "trajectory_node",
        probe.context.get_domain_id(),
        # a 2 s run: a 0.5 s one had no sample once (a loop of the ROS tests beside the CPU hogs, load
        # 7), probably all of it inside one stall of the probe or the node; at 50 Hz any run with 6 of
        # its 100 setpoints answered passes
        {"period": 2.0, "cycles": 1, "settle_time": 0.2, "feedback_timeout": 60.0, "diagnostics_period": 0.1},
        namespace=ns,
    )
    try:
        assert probe.spin_until(lambda: any(d[1] == "settling" for d in diag.got), STARTUP_S), traj.log
        n0 = len(diag.got)
        assert probe.spin_until(lambda: len(diag.got) >= n0 + 20, 60), traj.log  # 20 x settle_time at least
        assert {d[1] for d in diag.got[n0:]} == {"settling"}, diag.got[-1]
        assert all(int(d[2]["setpoints"]) == 0 for d in diag.got)
        answering[0] = True
        assert probe.spin_until(lambda: not traj.alive, STARTUP_S), traj.log
    finally:
        traj.stop()
    assert traj.proc.returncode == 0, traj.log
    summary = json.loads(traj.log.split("summary ", 1)[1].splitlines()[0])
    assert summary["samples"] > 5
    assert summary["paired"] == summary["samples"], summary

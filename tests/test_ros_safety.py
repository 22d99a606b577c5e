"""Safety behaviour of the nodes under faults (issue "a real-time loop you can trust"), each over real
DDS with the installed executables in their own processes: signals at any moment, best-effort
publishers, command timeout (hold / release), bounds changes while a command is held, saturation
counters, integrator wind-up and outliers, the physics time budget, trajectory_node's outputs on
Ctrl-C and its refusal to publish non-finite statistics.

Assertions are on counts, values and orders of events, never on how fast this machine is (where a
time appears it is a generous upper bound on a node-side decision, not a speed measurement).
"""

from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from slew_checks import Timed, _violations, hear_the_first_command
from test_ros_nodes import MODEL_PATH, Topics, _answer, _settled, _targets, domain, model, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess
from pcr_ros.robot_source import command_bounds

pytestmark = pytest.mark.ros


class Diagnostics:
    """All /diagnostics statuses of one node, in arrival order: (level, message, values)."""

    def __init__(self, topics, node_name):
        self.topics, self.prefix = topics, f"{topics.ns}/{node_name}"

    def all(self):
        out = []
        for arr in self.topics.diagnostics:
            for st in arr.status:
                if st.name.startswith(self.prefix):
                    out.append(
                        (
                            int.from_bytes(st.level, "little")
                            if isinstance(st.level, bytes)
                            else int(st.level),
                            st.message,
                            {kv.key: kv.value for kv in st.values},
                        )
                    )
        return out

    def latest(self):
        a = self.all()
        return a[-1] if a else (None, "", {})


# --------------------------------------------------------------------------------------- signals
def _catches_sigterm(pid: int) -> bool:
    """The process has a SIGTERM handler (Linux /proc SigCgt mask): pcr_ros code runs. Before that
    (the bare interpreter's start-up) a signal has its default action, which no Python code can
    change."""
    try:
        for line in open(f"/proc/{pid}/status"):
            if line.startswith("SigCgt:"):
                return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    except OSError:
        return False
    return False


@pytest.mark.parametrize("exe", ["inverse_node", "simulator_node", "trajectory_node"])
def test_sigint_and_sigterm_at_any_moment_exit_0_without_traceback(domain, exe):
    """During imports, construction and spinning; and two SIGINTs in a row (what ros2 launch sends on
    Ctrl-C: the terminal's, then its own)."""
    cases = [
        (signal.SIGTERM, 0.0),
        (signal.SIGINT, 0.3),
        (signal.SIGTERM, 1.0),
        (signal.SIGINT, None),
        (signal.SIGTERM, None),
        ("double", None),
    ]
    for sig, delay in cases:
        node = NodeProcess(
            exe,
            domain,
            {"measurement_timeout": 60.0} if exe == "trajectory_node" else {},
            namespace=f"/sig_{exe}",
        )
        try:
            if delay is None:  # after start-up: wait for its ready line
                end = time.monotonic() + STARTUP_S
                while "ready" not in node.log and node.alive and time.monotonic() < end:
                    time.sleep(0.05)
                assert "ready" in node.log, node.log
            else:  # start-up: `delay` s after pcr_ros code runs (its SIGTERM handler is installed)
                end = time.monotonic() + STARTUP_S
                while not _catches_sigterm(node.proc.pid) and node.alive and time.monotonic() < end:
                    time.sleep(0.01)
                time.sleep(delay)
            if sig == "double":
                node.proc.send_signal(signal.SIGINT)
                time.sleep(0.05)
                node.proc.send_signal(signal.SIGINT)
            else:
                node.proc.send_signal(sig)
            rc = node.proc.wait(timeout=120)
        finally:
            node.stop()
        log = node.log
        assert rc == 0, f"{exe} {sig} after {delay}: exit {rc}\n{log}"
        assert "Traceback" not in log and "KeyboardInterrupt" not in log, f"{exe} {sig} after {delay}:\n{log}"


# ---------------------------------------------------------------------------- best-effort input
def test_best_effort_publishers_are_heard(domain, probe, model):
    """Motion-capture drivers publish with the sensor-data QoS (best effort): commands and
    measurements from such publishers must reach the nodes."""
    from geometry_msgs.msg import Point
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import Float64MultiArray

    ns = "/best_effort"
    inv = NodeProcess("inverse_node", domain, {"model_path": MODEL_PATH}, namespace=ns)
    sim = NodeProcess("simulator_node", domain, {}, namespace=ns + "_sim")
    try:
        topics = Topics(probe, ns)
        sim_topics = Topics(probe, ns + "_sim")
        pub = probe.node.create_publisher(Point, f"{ns}/target", qos_profile_sensor_data)
        pub_t = probe.node.create_publisher(Float64MultiArray, f"{ns}_sim/tensions", qos_profile_sensor_data)
        assert probe.wait_for_subscriber(pub) and probe.wait_for_subscriber(pub_t), inv.log + sim.log
        p = _targets(model, 1)[0]
        assert probe.spin_until(
            lambda: topics.tensions,
            30,
            lambda: (pub.publish(Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))), probe.spin_for(0.2)),
        ), inv.log
        msg = Float64MultiArray()
        msg.data = [2.0] + [0.0] * 8
        assert probe.spin_until(
            lambda: sim_topics.positions, 30, lambda: (pub_t.publish(msg), probe.spin_for(0.2))
        ), sim.log
        assert inv.stop() == 0 and sim.stop() == 0
    finally:
        inv.stop()
        sim.stop()


# ------------------------------------------------------------------------------ command timeout
@pytest.mark.parametrize("action", ["hold", "release"])
def test_command_timeout(domain, probe, model, action):
    from std_msgs.msg import Float64MultiArray

    ns = f"/timeout_{action}"
    timeout, rate, hold = 0.3, 20.0, 50.0
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "command_timeout": timeout,
            "timeout_action": action,
            "max_slew_rate": rate,
            "hold_rate_hz": hold,
            "tension_min": 0.5,
            "diagnostics_period": 5.0,
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        timed = Timed(probe, Float64MultiArray, f"{ns}/tensions", "data")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        hear_the_first_command(probe, diag, timed, readers=2)  # Topics' and ours: every step is checked
        p = _targets(model, 1)[0]
        held = _settled(topics, p)
        n0 = len(topics.tensions)
        # targets stop: timeouts >= 1 is published at once (not at the 5 s diagnostics period); holding
        # is the contract of a one-shot target (OK, logged at INFO), a release drops the load (WARN)
        level = 0 if action == "hold" else 1
        # wait on timed_out_now itself: a hold is OK-level, so an earlier, recovered timeout of the
        # settling targets (a loaded machine) also shows level OK with timeouts >= 1
        assert probe.spin_until(
            lambda: (
                diag.latest()[0] == level
                and int(diag.latest()[2].get("timeouts", 0)) >= 1
                and diag.latest()[2].get("timed_out_now") == "True"
            ),
            ANSWER_S,
        ), (diag.all(), node.log)
        assert re.search(r"\[(INFO|WARN)\].*command timeout:", node.log).group(1) == (
            "INFO" if level == 0 else "WARN"
        )
        # re-published at hold_rate_hz while timed out (the release: until every tension is at
        # tension_min), however many of its ticks this machine lets run per second
        assert probe.spin_until(
            lambda: (
                len(topics.tensions) >= n0 + 9
                and (action == "hold" or np.allclose(topics.tensions[-1].data, 0.5, atol=1e-12))
            ),
            ANSWER_S,
        ), node.log
        t = np.array([m.data for m in topics.tensions[n0 - 1 :]])
        assert len(t) >= 10
        steps = np.abs(np.diff(t, axis=0)).max(axis=1)
        assert steps.max() <= rate / hold + 1e-12
        if action == "hold":
            np.testing.assert_array_equal(t[-1], held)
        else:
            np.testing.assert_allclose(t[-1], 0.5, atol=1e-12)  # every tension released to tension_min
            assert np.all(np.diff(t, axis=0) <= 1e-12)  # monotone ramp down
        # logged once per timeout: a loaded machine can already have let one gap of the settling
        # targets exceed the timeout (a real timeout, recovered), so count episodes, not lines
        assert node.log.count("command timeout:") == node.log.count("command timeout over") + 1
        _answer(topics, p)  # recovery on the next valid target
        # a hold is OK-level already: wait on timed_out_now (published at the recovery) and the log line
        assert probe.spin_until(
            lambda: (
                diag.latest()[0] == 0
                and diag.latest()[2].get("timed_out_now") == "False"
                and "command timeout over" in node.log
            ),
            ANSWER_S,
        ), (diag.all(), node.log)
        # every step in time, from the first command (the ramp from tension_min) to the recovery
        assert timed.heard_every_publication(), timed.seqs[:5]
        lo = command_bounds(model.make_robot(), 0.5, 20.0)[0]
        assert not _violations(timed.rows, rate, hold, start=lo)
        assert node.stop() == 0


def test_timeout_parameters_switched_at_run_time(domain, probe, model):
    """Every timeout parameter switched at run time, while tracking and while timed out: the timeout
    state follows the parameters, so each later timeout is detected, counted and logged again (switching
    the timeout off and on after an earlier timeout had produced none: the node never left that
    timeout). A switch
    that ends a timeout, or turns a release into a hold, holds the current command (never re-tensions);
    a switch to release releases at the slew limit."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray

    ns = "/timeout_switch"
    rate, hold = 20.0, 50.0
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "command_timeout": 0.0,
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
        setc = probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")
        timed = Timed(probe, Float64MultiArray, f"{ns}/tensions", "data")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        hear_the_first_command(probe, diag, timed, readers=2)  # Topics' and ours: every step is checked

        def set_param(name, value):
            req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
            try:
                ok = probe.call(setc, req, resend_after=10).results[0].successful
            except TimeoutError as exc:
                raise AssertionError(node.log) from exc
            assert ok, (name, value)

        def state(timed_out: bool, timeouts: int, level: int | None = None):
            """Wait until a /diagnostics status newer than now shows this timeout state."""
            n0 = len(diag.all())

            def seen():
                for lvl, _, values in diag.all()[n0:]:
                    if (
                        values.get("timed_out_now") == str(timed_out)
                        and int(values.get("timeouts", -1)) == timeouts
                        and (level is None or lvl == level)
                    ):
                        return True
                return False

            assert probe.spin_until(seen, ANSWER_S), (timed_out, timeouts, diag.all()[n0:], node.log)

        p = _targets(model, 1)[0]
        held = _settled(topics, p)
        probe.spin_for(0.6)  # timeouts off: a silence is no timeout
        state(False, 0)
        set_param("command_timeout", 0.3)  # the silence is longer: a timeout at once
        state(True, 1, level=0)
        set_param("command_timeout", 0.0)  # off: the timeout is over, the command held
        state(False, 1)
        set_param("command_timeout", 0.3)  # on again: a new timeout (counted, logged)
        state(True, 2, level=0)
        assert node.log.count("command timeout: no valid target") == 2, node.log
        n0 = len(topics.tensions)
        set_param("timeout_action", "release")  # timed out: releasing now, WARN
        state(True, 2, level=1)
        assert probe.spin_until(
            lambda: len(topics.tensions) > n0 + 5 and max(topics.tensions[-1].data) < held.max() - 0.3, 10.0
        ), node.log
        set_param("timeout_action", "hold")  # the release stops where it is
        state(True, 2, level=0)
        probe.spin_for(0.3)
        n1 = len(topics.tensions)
        assert probe.spin_until(lambda: len(topics.tensions) >= n1 + 10, ANSWER_S), node.log
        stopped = np.array([m.data for m in topics.tensions[n1:]])
        np.testing.assert_array_equal(stopped, np.repeat(stopped[:1], len(stopped), axis=0))
        assert 0.5 < stopped[0].max() < held.max()  # partly released, then held
        set_param("command_timeout", 100.0)  # longer than the silence: over, still holding
        state(False, 2)
        set_param("command_timeout", 0.3)
        state(True, 3, level=0)
        t = np.array([m.data for m in topics.tensions[n0 - 1 :]])
        steps = np.abs(np.diff(t, axis=0)).max(axis=1)
        assert steps.max() <= rate / hold + 1e-12  # every switch within the slew limit
        np.testing.assert_array_equal(t[-1], stopped[0])  # no switch re-tensioned
        _answer(topics, p)  # the next target ends the timeout
        state(False, 3)
        # release switched while tracking: the next timeout releases (WARN) where the previous one held
        # (INFO) from the same line of code (rclpy refused a second severity there: the node died)
        set_param("timeout_action", "release")
        state(True, 4, level=1)
        assert probe.spin_until(lambda: max(topics.tensions[-1].data) <= 0.5 + 1e-12, ANSWER_S), node.log
        assert node.alive and "Traceback" not in node.log, node.log
        # every step in time, from the first command (the ramp from tension_min) through every switch
        assert timed.heard_every_publication(), timed.seqs[:5]
        lo = command_bounds(model.make_robot(), 0.5, 20.0)[0]
        assert not _violations(timed.rows, rate, hold, start=lo)
        assert node.stop() == 0


# ------------------------------------------------------------------ bounds and saturation
def test_bounds_change_applies_to_the_held_command_at_once_and_clipping_is_counted(domain, probe, model):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    ns = "/bounds"
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "command_timeout": 0.0, "diagnostics_period": 0.2},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        setc = probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        p = _targets(model, 1)[0]
        held = _settled(topics, p)
        assert held.max() > 4.0, held
        new_max = float(np.round(0.5 * held.max(), 3))
        n0 = len(topics.tensions)
        req = SetParameters.Request(parameters=[Parameter("tension_max", value=new_max).to_parameter_msg()])
        assert probe.call(setc, req, resend_after=10).results[0].successful
        # no new target: the held command is re-published within the new bounds
        assert probe.spin_until(lambda: len(topics.tensions) > n0, ANSWER_S), node.log
        np.testing.assert_array_equal(topics.tensions[n0].data, np.minimum(held, new_max))
        # tension_min 16: every command saturates: counted, and a warning
        req = SetParameters.Request(
            parameters=[
                Parameter("tension_max", value=20.0).to_parameter_msg(),
                Parameter("tension_min", value=16.0).to_parameter_msg(),
            ]
        )
        assert all(r.successful for r in probe.call(setc, req, resend_after=10).results)
        # targets until 30 commands were clipped (latest wins may merge some of those sent back to back)
        assert probe.spin_until(
            lambda: int(diag.latest()[2].get("clipped", 0)) >= 30,
            ANSWER_S,
            lambda: (topics.target(p), probe.spin_for(0.03)),
        ), diag.latest()
        assert all(min(m.data) >= 16.0 for m in topics.tensions[-5:])
        assert re.search(r"\[WARN\].*clipped .* commands were clipped", node.log), node.log
        assert node.stop() == 0


# ------------------------------------------------------------------------------ integrator
def test_integrator_does_not_wind_up_without_targets_and_gates_outliers(domain, probe, model):
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    ns = "/windup"
    gain = 20.0
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "feedback_enabled": True,
            "integral_gain": gain,
            "command_timeout": 0.0,
            "diagnostics_period": 0.2,
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        pub = probe.node.create_publisher(
            PointStamped,
            f"{ns}/platform_position",
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        assert probe.wait_for_subscriber(topics.pub_target) and probe.wait_for_subscriber(pub)
        p = _targets(model, 1)[0]
        _answer(topics, p)

        def measure(x):
            m = PointStamped()
            m.header.frame_id = "pcr_base"
            m.point.x, m.point.y, m.point.z = (float(c) for c in x)
            pub.publish(m)

        for _ in range(150):  # 3 s of a measurement 3 mm off, at 50 Hz, and no new target
            measure(p + [0.003, 0.0, 0.0])
            probe.spin_for(0.02)
        measure(p + [1e300, 0.0, 0.0])
        measure(p + [0.0, 1e300, 0.0])
        # the last one is never overwritten: gated, counted in a /diagnostics after it
        probe.spin_until(lambda: int(diag.latest()[2].get("outliers", 0)) >= 1, ANSWER_S)
        d = diag.latest()[2]
        corr = np.array(eval(d["correction_mm"]))  # "[x, y, z]" in mm
        # at most one integration step per answered target (here: one target): |step| <= 0.5 x 3 mm
        assert np.abs(corr).max() <= 0.5 * 3.0 + 1e-9, corr
        assert int(d["outliers"]) >= 1, d  # the 1e300 measurements were gated (latest wins may merge them)
        assert node.stop() == 0


# --------------------------------------------------------------------------- physics budget
def test_physics_time_budget_classifies_slow_targets_unreachable(domain, probe, model):
    """Targets just outside the hull (inside its 0.5 mm slack), far apart: the inverse iterates towards
    the closest point; with a 1 ms budget such solves are cut short and counted as timed_out."""
    from pcr_core.workspace import ReachableWorkspace

    ws = ReachableWorkspace.load_or_compute(model.make_robot())
    c = ws.points.mean(axis=0)
    v = ws.points[ws.hull.vertices][::7][:12]
    slow = [p + 3e-4 * (p - c) / np.linalg.norm(p - c) for p in v]
    ns = "/budget"
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "mode": "physics", "max_solve_time": 0.001, "diagnostics_period": 0.2},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        i = [0]

        def send_next():
            topics.target(slow[i[0] % len(slow)])
            i[0] += 1
            probe.spin_for(0.05)

        assert probe.spin_until(lambda: int(diag.latest()[2].get("timed_out", 0)) >= 1, 60, send_next), (
            diag.latest(),
            node.log,
        )
        assert "max_solve_time" in node.log
        assert node.alive and node.stop() == 0


# ------------------------------------------------------------------------------- trajectory
def _answering_robot(probe, ns, offset=(0.0005, 0.0, 0.0), bad_every=0):
    """The probe plays the robot: every target_stamped is answered with a measurement carrying its stamp."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pub = probe.node.create_publisher(PointStamped, f"{ns}/platform_position", qos)
    count = [0]

    def answer(msg):
        count[0] += 1
        m = PointStamped()
        m.header = msg.header
        x, y, z = np.array([msg.point.x, msg.point.y, msg.point.z]) + offset
        if bad_every and count[0] % bad_every == 0:
            x = 1e200
        m.point.x, m.point.y, m.point.z = float(x), float(y), float(z)
        pub.publish(m)

    probe.node.create_subscription(PointStamped, f"{ns}/target_stamped", answer, qos)
    return count


def test_trajectory_node_writes_everything_on_sigint(domain, probe, tmp_path):
    ns = "/traj_sigint"
    count = _answering_robot(probe, ns, bad_every=25)
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            "cycles": 0,
            "period": 1.0,
            "rate_hz": 50.0,
            "settle_time": 0.2,
            "output_csv": str(csv),
            "output_plot": str(png),
        },
        namespace=ns,
    )
    try:
        assert probe.spin_until(lambda: count[0] >= 150, STARTUP_S), traj.log
        traj.proc.send_signal(signal.SIGINT)
        probe.spin_until(lambda: not traj.alive, STARTUP_S)
    finally:
        rc = traj.stop()
    assert rc == 0, traj.log
    assert "Traceback" not in traj.log
    # its closing lines come after the signal shut the context down: never through /rosout (issue 21)
    assert "Failed to publish log message to rosout" not in traj.log, traj.log
    assert not list(tmp_path.glob("*.partial"))  # the streamed samples were moved into place
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert len(rows) >= 100 and np.all(np.isfinite(rows))  # the probe answers with the setpoint's stamp
    np.testing.assert_allclose(rows[:, 9], 0.0005, rtol=1e-6)  # paired error = the probe's offset
    assert png.read_bytes()[:4] == b"\x89PNG"
    summary = [ln for ln in traj.log.splitlines() if "summary {" in ln]
    assert summary and '"interrupted": true' in summary[-1], traj.log
    assert f'"samples": {len(rows)}' in summary[-1]
    assert "outliers measurement" in traj.log  # the 1e200 measurements were refused


def test_trajectory_node_never_publishes_non_finite_statistics(domain, probe):
    """A run without a single sample (its only measurement, the one that starts it, comes before the
    first cycle): no tracking_stats and nothing non-finite in /diagnostics, exit code 1. The run
    starts only once the probe is discovered (that measurement) and hears the node (its /diagnostics
    and tracking_stats writers matched), and the verdict is the node's own last status (4 cycles)."""
    from geometry_msgs.msg import PointStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    ns = "/traj_alone_nan"
    stats = []
    stats_sub = probe.node.create_subscription(Float64MultiArray, f"{ns}/tracking_stats", stats.append, 10)
    measure = probe.node.create_publisher(
        PointStamped, f"{ns}/platform_position", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    )
    topics = Topics(probe, ns)
    diag = Diagnostics(topics, "trajectory_node")
    traj = NodeProcess(
        "trajectory_node",
        domain,
        # it waits for a measurement (as long as the probe may take to discover it on a loaded machine)
        {
            "cycles": 4,
            "period": 1.0,
            "settle_time": 0.0,
            "diagnostics_period": 0.2,
            "measurement_timeout": STARTUP_S,
        },
        namespace=ns,
    )
    try:
        assert probe.spin_until(
            lambda: diag.all() and stats_sub.get_publisher_count() and measure.get_subscription_count(),
            STARTUP_S,
        ), traj.log
        m = PointStamped()
        m.header.frame_id = "pcr_base"  # valid, 10 m from any setpoint: it starts the run, never a sample
        m.point.z = 10.0
        assert probe.handshake(
            lambda: measure.publish(m), lambda: any(msg.startswith("running") for _, msg, _ in diag.all())
        ), (diag.all()[-1:], traj.log)
        assert probe.spin_until(lambda: not traj.alive, STARTUP_S), traj.log
        # the node's last status, written before it exited: every cycle run, no sample
        assert probe.spin_until(lambda: diag.latest()[2].get("cycles_completed") == "4", ANSWER_S), diag.all()
    finally:
        rc = traj.stop()
    assert rc == 1, traj.log  # nothing tracked
    assert diag.latest()[2]["samples"] == "0", diag.latest()
    assert not stats  # no samples -> no statistic
    values = [v for _, _, d in diag.all() for v in d.values()]
    assert not any(v in ("nan", "inf", "-inf") for v in values), diag.all()
    assert "no samples" in traj.log or "nothing tracked" in traj.log

"""The slew limit in time and across restarts, and who else publishes (issue 20), over real DDS.

Steps are checked against the DDS source timestamps of the publications, every step from the node's
first command on (tests/slew_checks.py says how, and why within TOL_S).
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from slew_checks import (  # noqa: F401 (re-exported)
    TOL_S,
    Timed,
    _same,
    _violations,
    hear_the_first_command,
    plant_before_first_command,
    writers,
)
from test_ros_nodes import MODEL_PATH, Topics, _answer, _targets, domain, model, probe  # noqa: F401 (fixtures)
from test_ros_safety import Diagnostics

from pcr_ros.bench.harness import ANSWER_S, NodeProcess
from pcr_ros.robot_source import command_bounds

pytestmark = pytest.mark.ros


def _plant_report(held, c_first, commands, plant, n_cmd, odd, probe) -> str:
    """Why the plant carried something else before the restarted node's first command (a str: pytest
    shows it whole): each odd sample's time, values and what it equals among the commands heard."""
    s0, t_old = commands.rows[n_cmd][0], commands.rows[n_cmd - 1][0]
    fmt = lambda v: np.array2string(np.asarray(v), precision=8, max_line_width=200)  # noqa: E731
    lines = [
        f"held {fmt(held)}",
        f"first command {fmt(c_first)} at s0; the killed node's last at s0 - {s0 - t_old:.6f} s",
        f"writers on {plant.topic}: {len(writers(probe, plant.topic))}, plant samples {len(plant.rows)}",
    ]
    for t, x in odd[:6]:
        if x is None:
            lines.append("  no plant sample in the window carries the killed node's last command")
            continue
        equal = [(i - n_cmd, round(tc - s0, 6)) for i, (tc, c) in enumerate(commands.rows) if _same(x, c)]
        mix = all(_same(x[j], held[j]) or _same(x[j], c_first[j]) for j in range(len(x)))
        lines.append(
            f"  t = s0 - {s0 - t:.6f} s: {fmt(x)}; x - held {fmt(x - held)}; equals commands "
            f"(index from the first, t - s0) {equal[:5]}; element-wise held/first mix: {mix}"
        )
    return "\n".join(lines)


def _pose_msg(p, tilt_rad):
    from geometry_msgs.msg import PoseStamped

    m = PoseStamped()
    m.header.frame_id = "pcr_base"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(c) for c in p)
    m.pose.orientation.x = math.sin(0.5 * tilt_rad)
    m.pose.orientation.w = math.cos(0.5 * tilt_rad)
    return m


def test_slew_limit_holds_in_time_around_slow_solves_timeouts_and_switches(domain, probe, model):
    """Physics mode: pose targets take long solves (a ramp tick right after one used to publish a
    full step right after the previous publication); then a timeout with release, the recovery, a
    mode switch and a bounds switch. No publication steps more than the limit allows in its time."""
    from geometry_msgs.msg import PoseStamped
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    ns = "/slew_time"
    rate, hold = 200.0, 50.0
    with NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "mode": "physics",
            "max_slew_rate": rate,
            "hold_rate_hz": hold,
            "max_solve_time": 2.0,
            "command_timeout": 0.4,
            "timeout_action": "release",
            "diagnostics_period": 0.2,
            "startup_wait": 0.0,
        },
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        timed = Timed(probe, Float64MultiArray, f"{ns}/tensions", "data")
        pose = probe.node.create_publisher(
            PoseStamped, f"{ns}/target_pose", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        )
        setc = probe.node.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")
        assert probe.wait_for_subscriber(topics.pub_target) and probe.wait_for_subscriber(pose)
        hear_the_first_command(probe, diag, timed, readers=2)  # Topics' and ours
        a, b = _targets(model, 2)
        _answer(topics, a, 60)

        def drive(n):
            for i in range(n):  # far targets, alternately as points and as slightly tilted poses
                p = a if i % 2 else b
                if i % 4 < 2:
                    pose.publish(_pose_msg(p, math.radians(0.3)))
                else:
                    topics.target(p)
                probe.spin_for(0.12)

        def set_param(name, value):
            req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
            assert probe.call(setc, req, resend_after=10).results[0].successful, (name, value)

        drive(16)
        probe.spin_for(1.0)  # command timeout: the release ramps down
        assert probe.spin_until(lambda: int(diag.latest()[2].get("timeouts", 0)) >= 1, ANSWER_S), (
            diag.latest()
        )
        drive(8)  # recovery
        set_param("mode", "ann+refine")
        drive(8)
        set_param("mode", "physics")
        drive(4)
        set_param("tension_max", 19.5)  # a bounds switch (the commands stay below it: nothing clipped)
        drive(8)
        probe.spin_for(0.5)
        d = diag.latest()[2]
        assert int(d["slew_limited"]) >= 10, d  # the limit was really at work
        assert int(d["clipped"]) == 0, d
        assert len(timed) >= 50, len(timed)
        assert timed.heard_every_publication(), timed.seqs[:5]
        lo = command_bounds(model.make_robot(), 0.0, 20.0)[0]  # where the slew limit starts (no plant)
        bad = _violations(timed.rows, rate, hold, start=lo)
        assert not bad, f"{len(bad)} of {len(timed)} over the limit (dt s, step N, allowed N): {bad[:5]}"
        assert node.stop() == 0


def test_restarted_inverse_node_ramps_from_the_measured_tensions(domain, probe, model):
    """A holding plant (simulator_node, no lag) carries the killed inverse node's last command; the
    restarted node starts its ramp from the plant's measured_tensions: no step above the limit at the
    plant (measured_tensions' and tension_state's source timestamps)."""
    from sensor_msgs.msg import JointState

    ns = "/restart"
    rate, hold = 20.0, 50.0
    params = {
        "model_path": MODEL_PATH,
        "max_slew_rate": rate,
        "hold_rate_hz": hold,
        "command_timeout": 0.0,
        "startup_wait": 60.0,  # generous: discovery of the plant by a fresh process on a loaded machine
        "diagnostics_period": 0.2,
    }
    sim = NodeProcess("simulator_node", domain, {"plant_rate_hz": 100.0}, namespace=ns)
    first = NodeProcess("inverse_node", domain, params, namespace=ns)
    second = None
    try:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        plant = Timed(probe, JointState, f"{ns}/measured_tensions", "effort")
        commands = Timed(probe, JointState, f"{ns}/tension_state", "effort")
        assert probe.wait_for_subscriber(topics.pub_target), first.log + sim.log
        a, b = _targets(model, 2)
        held = None
        end = time.monotonic() + 60
        while time.monotonic() < end:  # settle on a: the plant carries the command (several N)
            topics.target(a)
            probe.spin_for(0.3)
            if len(commands) >= 2 and np.array_equal(commands.rows[-1][1], commands.rows[-2][1]):
                held = commands.rows[-1][1]
                if plant.rows and _same(plant.rows[-1][1], held):
                    break
        assert held is not None and held.max() > 2.0, (held, first.log)
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(10)
        first.stop()
        probe.spin_for(0.5)  # the plant holds (and what the killed node wrote has arrived)
        np.testing.assert_allclose(plant.rows[-1][1], held, atol=1e-9)
        restart = time.time()  # the source timestamps' clock: every later command is the new node's
        n_diag = len(diag.all())
        old_writers = writers(probe, commands.topic)
        second = NodeProcess("inverse_node", domain, params, namespace=ns)
        assert probe.spin_until(
            lambda: any(v.get("start") == "measured_tensions" for _, _, v in diag.all()[n_diag:]), 120
        ), second.log + sim.log
        # targets only once the new node's tension_state writer has matched every reader (Topics', ours,
        # the simulator's) and ours has matched it: its first command is heard here
        hear_the_first_command(probe, diag, commands, readers=3, since=n_diag, known=old_writers)

        def restarted() -> int:
            return sum(t >= restart for t, _ in commands.rows)

        assert probe.spin_until(
            lambda: restarted() > 30, 120, lambda: (topics.target(b), probe.spin_for(0.1))
        ), second.log + sim.log
        # every row in write order (source time), whatever order they were delivered in
        commands.sort()
        plant.sort()
        n_cmd = next(i for i, (t, _) in enumerate(commands.rows) if t >= restart)
        assert commands.heard_every_publication(since=n_cmd), commands.seqs[n_cmd : n_cmd + 5]
        # the restarted node's first command is a limited step from what the plant carried
        c_first = commands.rows[n_cmd][1]
        assert np.abs(c_first - held).max() <= rate / hold + 1e-9, (c_first, held)
        assert not _violations(commands.rows[n_cmd:], rate, hold)
        # at the plant: it carried `held` until the restarted node's first command (written at s0), and
        # it moves away from it no faster than the limit from then on (one capped step, then the rate;
        # the simulator may take two commands at once, which the total bounds too). Before s0 the
        # plant may still show the killed node's earlier commands (the last one had not arrived when it
        # was written, t_old); and the node writes each command on tensions just before
        # tension_state, and the simulator takes the plain copy while no tension_state came for 0.5 s:
        # a plant sample between the two writes carries the first command already
        s0, t_old = commands.rows[n_cmd][0], commands.rows[n_cmd - 1][0]
        old = [c for _, c in commands.rows[:n_cmd]]  # the killed node's commands, in write order
        assert _same(old[-1], held), (old[-1], held)
        odd = plant_before_first_command(plant.rows, old, c_first, t_old, s0)
        assert not odd, _plant_report(held, c_first, commands, plant, n_cmd, odd, probe)
        bad = [
            (t - s0, float(np.abs(x - held).max()))
            for t, x in plant.rows
            if t >= s0 and np.abs(x - held).max() > rate * (t - s0 + TOL_S + 1.0 / hold) + 1e-9
        ]
        assert not bad, bad[:5]
        assert "starting the slew ramp from the measured tensions" in second.log, second.log
        started = probe.spin_until(lambda: diag.latest()[2].get("start") == "measured_tensions", 10)
        assert started, diag.latest()
        assert second.stop() == 0 and sim.stop() == 0
    finally:
        first.stop()
        if second is not None:
            second.stop()
        sim.stop()


def test_without_measured_tensions_the_ramp_starts_from_tension_min_with_a_warning(domain, probe, model):
    ns = "/no_measured"
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "startup_wait": 0.5, "diagnostics_period": 0.2},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        _answer(topics, _targets(model, 1)[0], 30)
        assert "first step is unbounded relative to the actuator" in node.log, node.log
        assert probe.spin_until(lambda: diag.latest()[2].get("start", "").startswith("tension_min"), ANSWER_S)
        assert node.stop() == 0


def test_other_publishers_on_the_inputs_and_outputs_are_reported(domain, probe, model):
    """Two publishers on one input topic, then another node on tensions: WARN with a count, the
    publishers named; OK again once they are gone."""
    from geometry_msgs.msg import Point
    from std_msgs.msg import Float64MultiArray

    ns = "/publishers"
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "diagnostics_period": 0.2, "startup_wait": 0.0},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        diag = Diagnostics(topics, "inverse_node")
        assert probe.wait_for_subscriber(topics.pub_target), node.log
        _answer(topics, _targets(model, 1)[0], 30)
        assert probe.spin_until(lambda: diag.latest()[0] == 0, ANSWER_S), diag.latest()
        second = probe.node.create_publisher(Point, f"{ns}/target", 10)
        assert probe.spin_until(
            lambda: "2 publishers on " + f"{ns}/target" in diag.latest()[2].get("other_publishers", ""), 10
        ), diag.latest()
        assert diag.latest()[0] == 1 and int(diag.latest()[2]["publisher_conflicts"]) >= 1, diag.latest()
        assert "[WARN]" in node.log and "publishers" in node.log, node.log
        probe.node.destroy_publisher(second)
        assert probe.spin_until(lambda: diag.latest()[2].get("other_publishers") == "none", ANSWER_S), (
            diag.latest()
        )
        intruder = probe.node.create_publisher(Float64MultiArray, f"{ns}/tensions", 10)
        assert probe.spin_until(
            lambda: f"also on {ns}/tensions" in diag.latest()[2].get("other_publishers", ""), 10
        ), diag.latest()
        assert probe.node.get_name() in diag.latest()[2]["other_publishers"]
        probe.node.destroy_publisher(intruder)
        assert probe.spin_until(lambda: diag.latest()[0] == 0, ANSWER_S), diag.latest()
        assert node.stop() == 0

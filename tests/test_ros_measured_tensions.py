"""Measured tensions end to end over real DDS: simulator_node's plant publishes ``measured_tensions``
(its tendons' tensions after the actuator lag and the bias), inverse_node compares them with its
commands in /diagnostics (per tendon mean / RMS / max error, and the lag), and a measured tension
beyond the bounds + ``measured_tension_margin`` raises a WARN and is counted (the probe stands in for
the load cells there). Assertions are on settled windows and on physics bounds (a first-order lag
cannot lag less than tau ln 2), never on how fast this machine is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, _targets, domain, model, probe, robot  # noqa: F401 (fixtures)
from test_ros_services import Ops

from pcr_ros import messages
from pcr_ros.bench.harness import ANSWER_S, NodeProcess

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "config" / "plant_mismatch.yaml"
BIASED = [0, 4]  # config/plant_mismatch.yaml: +0.5 N on leg0_t0 and leg1_t1


def _vec(v, key):
    return np.array([float(x) for x in v[key].strip("[]").split(",")])


def _pair(domain, ns, inverse=None, simulator=None):
    inv_p = {"model_path": MODEL_PATH, "diagnostics_period": 0.5, "command_timeout": 0.3}
    inv_p.update(inverse or {})
    sim_p = {"robot": str(PLANT), "diagnostics_period": 0.5}
    sim_p.update(simulator or {})
    return (
        NodeProcess("inverse_node", domain, inv_p, namespace=ns),
        NodeProcess("simulator_node", domain, sim_p, namespace=ns),
    )


def test_the_plants_bias_shows_on_exactly_its_tendons(domain, probe, model, robot):
    ns = "/meas_bias"
    inv, sim = _pair(domain, ns)
    try:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), inv.log
        assert probe.spin_until(lambda: ops.topics.latest_diag("simulator_node"), 120), sim.log
        p = _targets(model, 1)[0]
        command = ops.answer(ops.send(p))
        others = [i for i in range(messages.N_TENSIONS) if i not in BIASED]

        def settled(level, message, v):  # a window of the held command, the lag's transient over
            if v.get("tension_error_max_N", "n/a") == "n/a" or int(v["measured_in_window"]) < 10:
                return False
            return _vec(v, "tension_error_max_N")[others].max() < 0.01

        _, _, v = ops.wait_diag(settled, 60)
        mean, rms = _vec(v, "tension_error_mean_N"), _vec(v, "tension_error_rms_N")
        # the plant's tendons carry command + bias (clipped to its bounds: the command is within them)
        hi = np.asarray(robot.tension_bounds[1], float)[BIASED]
        expected = np.minimum(command[BIASED] + 0.5, hi) - command[BIASED]
        np.testing.assert_allclose(mean[BIASED], expected, atol=0.01)
        np.testing.assert_allclose(rms[BIASED], expected, atol=0.01)
        assert np.abs(mean[others]).max() < 0.01 and rms[others].max() < 0.01, v
        print(f"biased plant: mean error {v['tension_error_mean_N']} N, lag {v['tension_lag_ms']} ms")
        assert int(v["measured_samples"]) >= 10 and v["measured_out_of_bounds"] == "0"
        assert v["late_compiles"] == "0" and v["late_imports"] == "0", v.get("late_first")
        assert inv.stop() == 0 and sim.stop() == 0
    finally:
        inv.stop()
        sim.stop()


def test_the_lag_of_a_first_order_actuator_is_reported(domain, probe, model):
    """Targets switching every 0.4 s with a 20 N/s slew limit through a 0.1 s actuator lag: the
    windows report a lag of at least tau ln 2 in the median (a first-order lag delays a step by
    tau ln 2 and a ramp by tau in the least-squares sense; transport only adds to it)."""
    ns = "/meas_lag"
    tau = 0.1
    inv, sim = _pair(domain, ns, {"max_slew_rate": 20.0}, {"actuator_time_constant": tau})
    try:
        ops = Ops(probe, ns)
        assert probe.wait_for_subscriber(ops.pub), inv.log
        assert probe.spin_until(lambda: ops.topics.latest_diag("simulator_node"), 120), sim.log
        a, b = _targets(model, 2)
        ops.answer(ops.send(a))
        for k in range(12):
            ops.send(b if k % 2 == 0 else a)
            probe.spin_for(0.4)
        probe.spin_for(1.0)
        lags = [st[2] for st in ops.diag.all() if st[2].get("tension_lag_ms", "n/a") != "n/a"]
        values = [float(v["tension_lag_ms"]) for v in lags]
        assert len(values) >= 3, [st[2].get("tension_lag_ms") for st in ops.diag.all()]
        # the median (10 ms: two candidate delays): a window or two of a loaded machine's scheduling is
        # not the actuator
        assert np.median(values) >= 1e3 * tau * np.log(2) - 10.0, values
        moving = [_vec(v, "tension_error_max_N").max() for v in lags if v["tension_error_max_N"] != "n/a"]
        assert max(moving) > 0.05, moving  # the lag shows as error while the commands move
        print(f"lag {tau * 1e3:g} ms actuator: {values} ms")
        assert inv.stop() == 0 and sim.stop() == 0
    finally:
        inv.stop()
        sim.stop()


def test_a_measured_tension_beyond_the_bounds_and_margin_warns_and_counts(domain, probe, model):
    """The probe is the load cell: in-bounds and within-margin samples are OK; one beyond the margin is
    counted, WARNs naming the tendon, and the level follows the window; a malformed sample is refused
    (counted) and changes nothing else."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    ns = "/meas_bounds"
    t_max, margin = 10.0, 0.5
    inv = NodeProcess(
        "inverse_node",
        domain,
        {
            "model_path": MODEL_PATH,
            "tension_max": t_max,
            "measured_tension_margin": margin,
            "diagnostics_period": 0.2,
            "startup_wait": 30.0,
        },
        namespace=ns,
    )
    try:
        ops = Ops(probe, ns)
        pub = probe.node.create_publisher(
            JointState,
            f"{ns}/measured_tensions",
            QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        )
        assert probe.wait_for_subscriber(pub), inv.log

        def load_cells(values):
            msg = JointState()
            msg.header.stamp = probe.node.get_clock().now().to_msg()
            msg.name = list(messages.TENSION_NAMES)
            msg.effort = [float(x) for x in values]
            pub.publish(msg)

        def count(key):
            return int(ops.values().get(key, 0))

        base = np.full(messages.N_TENSIONS, 2.0)
        # the first sample starts the slew ramp (start-up); the next ones are monitored
        assert probe.spin_until(
            lambda: ops.values().get("start") == "measured_tensions",
            60,
            lambda: (load_cells(base), probe.spin_for(0.2)),
        ), inv.log
        n0 = count("measured_samples")
        within = base.copy()
        within[5] = t_max + 0.9 * margin  # beyond the bounds, within the margin: no warning
        assert probe.spin_until(
            lambda: count("measured_samples") > n0, 30, lambda: (load_cells(within), probe.spin_for(0.2))
        )
        assert count("measured_out_of_bounds") == 0 and ops.diag.latest()[0] == 0, ops.diag.latest()
        bad = base.copy()
        bad[5] = t_max + 2 * margin
        load_cells(bad)
        level, message, v = ops.wait_diag(lambda lv, m, v: int(v.get("measured_out_of_bounds", 0)) >= 1)
        assert level == 1 and "measured tensions beyond the bounds + margin" in message, (level, message)
        assert int(v["measured_beyond_in_window"]) >= 1 or any(
            int(st[2].get("measured_beyond_in_window", 0)) for st in ops.diag.all()
        )
        assert f"{messages.TENSION_NAMES[5]}={t_max + 2 * margin:.4g} N not in" in inv.log
        # back in bounds: OK again in the next windows, the count stays
        n1 = count("measured_samples")
        assert probe.spin_until(
            lambda: count("measured_samples") > n1 + 2 and ops.diag.latest()[0] == 0,
            30,
            lambda: (load_cells(base), probe.spin_for(0.2)),
        ), ops.diag.latest()
        assert count("measured_out_of_bounds") == int(v["measured_out_of_bounds"])
        # a malformed sample: refused and counted, nothing else changes
        short = JointState()
        short.effort = [1.0] * (messages.N_TENSIONS - 1)
        n2, oob = count("measured_samples"), count("measured_out_of_bounds")
        pub.publish(short)
        assert probe.spin_until(lambda: count("measured_rejected") >= 1, ANSWER_S), ops.values()
        probe.spin_for(0.5)
        assert count("measured_samples") == n2 and count("measured_out_of_bounds") == oob
        assert "measured_rejected measured_tensions: expected" in inv.log
        assert ops.values()["late_compiles"] == "0" and ops.values()["late_imports"] == "0"
        assert inv.stop() == 0
    finally:
        inv.stop()

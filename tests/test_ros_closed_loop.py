"""Closed loop over DDS: trajectory_node -> inverse_node -> simulator_node -> trajectory_node, three
separate processes (installed executables), a 10 mm circle at 50 Hz for three periods.

Documented bounds (README "ROS 2 nodes") on the stamp-paired ("model") error, the measurement against
the setpoint that produced it, which does not depend on scheduling: RMS <= ANN_RMS_BOUND_M with the ANN
alone, <= INTEGRAL_RMS_BOUND_M and, in the last cycle, clearly below the ANN alone with the integral
correction, and <= PHYSICS_RMS_BOUND_M with the physics-consistent inverse. The error against the
latest setpoint (lag included) is checked for consistency only.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from test_ros_nodes import UNHURRIED_SOLVE_S

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id

pytestmark = pytest.mark.ros

MODEL_PATH = os.environ.get("PCR_TEST_MODEL_PATH", "")
RADIUS_M, RATE_HZ, PERIOD_S, CYCLES = 0.01, 50.0, 2.0, 3
ANN_RMS_BOUND_M = 1.5e-3  # ~ the shipped model's p95 re-simulated position error
INTEGRAL_RMS_BOUND_M = 0.5e-3
INTEGRAL_RATIO_BOUND = 0.6  # integral RMS / ANN-alone RMS
PHYSICS_RMS_BOUND_M = 1e-6  # the inverse and the simulator share the statics: exact up to tolerances
SETTLE_S = 2.0  # the integral loop holds its first setpoint this long before the cycles, s


@pytest.fixture(scope="module")
def probe():
    p = Probe(random_domain_id())
    yield p
    p.close()


def _loop(probe, tmp_path, ns, inverse_params, settle_time=0.5):
    from std_msgs.msg import Float64MultiArray

    domain = probe.context.get_domain_id()
    stats = []
    probe.node.create_subscription(Float64MultiArray, f"{ns}/tracking_stats", stats.append, 50)
    csv = tmp_path / f"{ns.strip('/')}.csv"
    inv = NodeProcess("inverse_node", domain, {"model_path": MODEL_PATH, **inverse_params}, namespace=ns)
    sim = NodeProcess("simulator_node", domain, {}, namespace=ns)
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            "shape": "circle",
            "size": RADIUS_M,
            "rate_hz": RATE_HZ,
            "period": PERIOD_S,
            "cycles": CYCLES,
            "settle_time": settle_time,
            "output_csv": str(csv),
            "model_path": MODEL_PATH,
            # the three start-ups run in parallel: at load 30 the others may need minutes
            "measurement_timeout": STARTUP_S,
        },
        namespace=ns,
    )
    try:
        done = probe.spin_until(lambda: not traj.alive, 2 * STARTUP_S)
        assert done, traj.log
        assert traj.proc.returncode == 0, traj.log + inv.log + sim.log
        assert inv.alive and sim.alive, inv.log + sim.log
        probe.spin_until(lambda: stats and len(stats[-1].data) == 2 * (CYCLES + 1), ANSWER_S)
    finally:
        rc_inv, rc_sim = inv.stop(), sim.stop()
        traj.stop()
    assert rc_inv == 0 and rc_sim == 0, inv.log + sim.log
    rows = np.loadtxt(csv, delimiter=",", skiprows=1)
    err = rows[:, 8]
    assert np.all(np.isfinite(rows[:, :9]))
    paired = np.isfinite(rows[:, 9])
    # measurements of answers come back paired; those of slew-ramp steps (after skipped targets under
    # load) carry the step's own stamp and are left out of the paired error
    assert paired.mean() >= 0.5, paired.mean()
    model = rows[paired, 9]
    assert np.all(rows[paired, 10] > 0)  # latency, ms
    # the target really was the 10 mm circle
    xy = rows[:, 2:4]
    centre = 0.5 * (xy.max(axis=0) + xy.min(axis=0))
    np.testing.assert_allclose(np.linalg.norm(xy - centre, axis=1), RADIUS_M, rtol=0.01)
    assert np.ptp(rows[:, 4]) < 1e-12  # horizontal circle
    expected = CYCLES * PERIOD_S * RATE_HZ
    # latest wins: under load some measurements are skipped (counted by the nodes), never duplicated;
    # how many depends on the machine's load, so only a floor for the statistics: 10 per cycle
    per_cycle = np.bincount(rows[:, 1].astype(int), minlength=CYCLES)
    assert len(per_cycle) == CYCLES and per_cycle.min() >= 10, per_cycle
    assert len(rows) <= 1.1 * expected, len(rows)
    rms = float(np.sqrt(np.mean(model**2)))
    last = float(np.sqrt(np.mean(model[rows[paired, 1] == CYCLES - 1] ** 2)))
    final = np.asarray(stats[-1].data)
    assert final.shape == (2 * (CYCLES + 1),)
    np.testing.assert_allclose(final[0], np.sqrt(np.mean(err**2)), rtol=1e-6)  # stats == the samples
    np.testing.assert_allclose(final[1], err.max(), rtol=1e-6)
    assert "paired (model) RMS" in traj.log and "latency p50" in traj.log
    print(
        f"{ns}: paired RMS {rms:.3g} m, last cycle {last:.3g} m, latest-setpoint RMS "
        f"{np.sqrt(np.mean(err**2)):.3g} m"
    )
    return {"rms": rms, "last_cycle_rms": last, "max": float(model.max()), "log": traj.log}


@pytest.fixture(scope="module")
def ann_loop(probe, tmp_path_factory):
    return _loop(probe, tmp_path_factory.mktemp("ann"), "/loop_ann", {})


def test_closed_loop_ann_tracks_the_circle(ann_loop):
    assert ann_loop["rms"] <= ANN_RMS_BOUND_M, ann_loop
    assert "tracking RMS" in ann_loop["log"]


def test_integral_correction_tightens_tracking(probe, tmp_path, ann_loop):
    """The integrator takes one step per answered target, so how fast it converges depends on how many
    measurements this machine lets through: it converges on the first setpoint (SETTLE_S) before the
    cycles, and the comparison with the ANN alone is on the last cycle (the settled loop)."""
    fb = _loop(probe, tmp_path, "/loop_integral", {"feedback_enabled": True}, settle_time=SETTLE_S)
    assert fb["rms"] <= INTEGRAL_RMS_BOUND_M, fb
    assert fb["last_cycle_rms"] < INTEGRAL_RATIO_BOUND * ann_loop["last_cycle_rms"], (fb, ann_loop)


def test_closed_loop_physics_inverse(probe, tmp_path):
    # (every setpoint's solve finishes, at any load: the budget is not what this test is about)
    res = _loop(probe, tmp_path, "/loop_physics", {"mode": "physics", "max_solve_time": UNHURRIED_SOLVE_S})
    assert res["rms"] <= PHYSICS_RMS_BOUND_M, res

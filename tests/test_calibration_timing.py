"""The open-loop circle on a simulated clock (scripts/calibration_run.py ``replay``): what the loop's
stamp-paired error is when nothing is late.

The real pieces the nodes run (the inverse facade in physics mode, the loop's velocity feed-forward, the
plant with its 30 ms lag from config/plant_mismatch.yaml), the robot the plant really is (its true
parameters written as a robot file), exact timing: every pose's error along the path is the zero-order
hold through the lag, speed x (tau - r exp(-age / tau)), to a hundredth of a millimetre. A feed-forward on
the wrong clock, a measurement carrying the wrong command's stamp or a lag stepped wrongly each move it by
a tenth of a millimetre or more.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from calibration_script import script  # noqa: F401 (the fixture)

ROOT = Path(__file__).resolve().parents[1]
PLANT = ROOT / "config" / "plant_mismatch.yaml"
#: the plant's true parameters (config/plant_mismatch.yaml) as a robot file: what a perfect fit returns
ORACLE = """\
preset: accurate
youngs_modulus: 1.2e+6
gravity: [0.0, 0.0, -9.81]
platform_mass: 0.05
legs:
  - tendons: [{angle_deg: 0, tension_bias: 0.5}, {angle_deg: 120}, {angle_deg: 240}]
  - tendons: [{angle_deg: 0}, {angle_deg: 120, tension_bias: 0.5}, {angle_deg: 240}]
  - tendons: [{angle_deg: 0}, {angle_deg: 120}, {angle_deg: 240}]
"""


@pytest.fixture(scope="module")
def oracle_inverse(script, tmp_path_factory):
    from pcr_core.workspace import compute_workspace

    path = tmp_path_factory.mktemp("oracle") / "oracle.yaml"
    path.write_text(ORACLE)
    workspace = compute_workspace(script.make_robot(str(path)), n_directions=60, n_random=200)
    return script.make_inverse(str(path), workspace=workspace)  # (a small hull: its check only)


def _run(script, inverse, period=4.0, **options):
    from pcr_core.plant import Plant

    inverse.reset()
    plant = Plant.from_file(PLANT, measurement_noise_std=0.0)
    return script.replay(inverse, plant, period=period, cycles=6.4 / period, **options)


def test_the_oracle_loop_error_is_the_hold_through_the_lag(script, oracle_inverse):
    """With the true model and exact timing, each pose's along-path error is the zero-order hold's
    (the feed-forward of tau cancels the lag on average), the error across the path is the circle's
    curvature only, and a measurement at a new command (age = one hold; simulator_node took one there
    before its measurements ran on the plant's clock) still shows the previous one."""
    run = _run(script, oracle_inverse, publish_on_command=True)
    assert run["refused"] == 0 and run["largest_step_n"] < 200.0 / 50.0  # inverse_node's slew step
    along = np.sum(run["error"] * run["tangent"], axis=1)
    predicted = script.zoh_lag_error(run["age"], run["speed"], 0.03, 1 / 50.0)
    assert np.abs(along - predicted).max() <= 1e-5
    across = run["error"] - along[:, None] * run["tangent"]
    assert np.sqrt(np.mean(np.sum(across**2, axis=1))) <= 3e-5
    at_command = np.isclose(run["age"], 1 / 50.0)
    assert at_command.sum() >= 20  # one per command after the first second
    assert np.all(along[at_command] > 1e-4)  # ahead by the hold's end: the largest error of each hold
    stats = script.replay_stats(run)
    hold_floor = run["speed"] * (1 / 50.0) / np.sqrt(12.0) * 1e3  # mm: the sawtooth of a hold
    assert stats["rms_mm"] > hold_floor


def test_without_the_measurement_at_each_command_the_floor_is_the_hold(script, oracle_inverse):
    """Poses on the plant's own clock only, at a rate not locked to the commands': the along-path mean
    is zero and the RMS is the hold's sawtooth, speed x hold / sqrt(12)."""
    run = _run(script, oracle_inverse, publish_on_command=False, plant_rate_hz=97.0)
    stats = script.replay_stats(run)
    floor = run["speed"] * (1 / 50.0) / np.sqrt(12.0) * 1e3
    assert abs(stats["along_mean_mm"]) <= 0.01
    assert stats["rms_mm"] == pytest.approx(floor, rel=0.1)


def test_as_simulator_node_measures_a_lagged_plant_only_its_clock_measures(script, oracle_inverse):
    """The plant with its lag, ticks at 100 Hz from 5 ms: every measurement is a tick (ages 5 and 15 ms
    into the 20 ms holds, none at a command), symmetric about the hold's middle: the along-path mean
    is near zero and the RMS below the hold's sawtooth with the measurement at each command."""
    run = _run(script, oracle_inverse)
    assert np.allclose(np.sort(np.unique(np.round(run["age"], 6))), [0.005, 0.015])
    stats = script.replay_stats(run)
    at_commands = script.replay_stats(_run(script, oracle_inverse, publish_on_command=True))
    assert abs(stats["along_mean_mm"]) <= 0.01 < at_commands["along_mean_mm"]
    assert stats["rms_mm"] < at_commands["rms_mm"]


def test_the_integral_adds_no_bias_on_the_fast_circle(script, oracle_inverse):
    """The true model, the circle twice as fast, measured on the plant's clock: without a mismatch the
    integral correction has nothing to remove, and stepping on the mean error since its previous step
    it adds nothing either (a step on the first measurement after each answer, 5 ms into the hold and
    behind the path, integrated that lag into a lead of about 0.15 mm)."""
    open_loop = script.replay_stats(_run(script, oracle_inverse, period=2.0))
    integral = script.replay_stats(_run(script, oracle_inverse, period=2.0, integral=True))
    assert abs(integral["along_mean_mm"]) <= 0.03, integral
    assert integral["rms_mm"] <= 1.05 * open_loop["rms_mm"], (integral, open_loop)


def test_against_the_path_at_the_instant_shown_the_hold_is_no_error(script, oracle_inverse):
    """The true model: against the path at each pose's instant (its command's stamp plus the time that
    command had acted, as trajectory_node takes it from platform_position_sampled) the error is the
    hold's ripple through the lag only, whatever the phase of the plant's ticks, with each setpoint
    leading its stamp by half a period (trajectory_node's ``hold_lead``); without that lead the platform
    is half a period behind the path (speed x hold / 2 along it)."""
    hold = 1 / 50.0
    for phase in (0.0, 0.0025, 0.005):
        run = _run(script, oracle_inverse, tick_phase=phase)
        stats = script.replay_stats(run)
        assert stats["path_rms_mm"] <= 0.02, (phase, stats)
        assert stats["rms_mm"] > 3 * stats["path_rms_mm"]  # the held setpoint: the hold's sawtooth
    late = _run(script, oracle_inverse, hold_lead=False)
    along = np.sum(late["path_error"] * late["tangent"], axis=1)
    assert np.mean(along) == pytest.approx(-late["speed"] * hold / 2, rel=0.1)

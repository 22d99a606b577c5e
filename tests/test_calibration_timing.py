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

import importlib.util
from pathlib import Path

import numpy as np
import pytest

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
def script():
    spec = importlib.util.spec_from_file_location("calibration_run", ROOT / "scripts" / "calibration_run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def oracle_inverse(script, tmp_path_factory):
    from pcr_core.workspace import compute_workspace

    path = tmp_path_factory.mktemp("oracle") / "oracle.yaml"
    path.write_text(ORACLE)
    workspace = compute_workspace(script.make_robot(str(path)), n_directions=60, n_random=200)
    return script.make_inverse(str(path), workspace=workspace)  # (a small hull: its check only)


def _run(script, inverse, **options):
    from pcr_core.plant import Plant

    inverse.reset()
    plant = Plant.from_file(PLANT, measurement_noise_std=0.0)
    return script.replay(inverse, plant, cycles=1.6, **options)


def test_the_oracle_loop_error_is_the_hold_through_the_lag(script, oracle_inverse):
    """With the true model and exact timing, each pose's along-path error is the zero-order hold's
    (the feed-forward of tau cancels the lag on average), the error across the path is the circle's
    curvature only, and the measurement at a new command (age = one hold) still shows the previous one."""
    run = _run(script, oracle_inverse)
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

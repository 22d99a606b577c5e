"""The over-ROS figure's error against the path (scripts/calibration_run.py ``circle_path_errors``):
trajectory_node's ``path_rms_mm`` measure again from what a circle run records, each sampled point
against the circle at the instant its stamp names.

A setpoint stream as trajectory_node makes it (the phase advancing on a jittered clock, a stall, each
setpoint led by half a period, the held first point before the run) and sampled points on the path at
their instants plus a known offset: the offset comes back exactly, which it does only when each
setpoint's phase, the lead and the pairing by stamp are all right.
"""

from __future__ import annotations

import numpy as np
import pytest
from calibration_script import script  # noqa: F401 (the fixture)

RATE_HZ, PERIOD, CYCLES = 50.0, 2.0, 3.0
CENTRE, SIZE = np.array([0.001, -0.002, 0.2965]), 0.01


def _stream(seed: int = 0, lead: bool = True):
    """(setpoint stamps ns, setpoints m, the running timeline [(stamp ns, phase)]) of a circle run: 20
    held first points, then setpoints every 20 ms +- 3 ms with one 150 ms stall, until phase CYCLES."""
    from pcr_ros.trajectories import path

    rng = np.random.default_rng(seed)
    t0 = 1_700_000_000 * 10**9
    stamps = [t0 + k * 20_000_000 for k in range(20)]
    points = [path("circle", 0.0, CENTRE, SIZE)] * 20
    timeline, t, phase = [], stamps[-1], 0.0
    shift = 0.5 / (RATE_HZ * PERIOD) if lead else 0.0
    while phase < CYCLES:
        dt = 0.150 if len(timeline) == 77 else 0.020 + rng.uniform(-0.003, 0.003)
        t, phase = t + int(dt * 1e9), (phase + dt / PERIOD) if timeline else 0.0
        if phase >= CYCLES:
            break
        stamps.append(t)
        points.append(path("circle", phase + shift, CENTRE, SIZE))
        timeline.append((t, phase))
    return np.array(stamps, dtype=np.int64), np.array(points), timeline


def test_a_known_offset_from_the_path_comes_back_exactly(script):
    from pcr_ros.trajectories import path
    from pcr_ros.trajectory_node import path_phase

    stamps, points, timeline = _stream()
    rng = np.random.default_rng(1)
    s_stamp = np.sort(rng.integers(stamps[0], stamps[-1] + 10**9, 900))  # before, during and after
    offset = np.array([3e-5, -2e-5, 1e-5])
    shown = np.full((len(s_stamp), 3), np.nan)
    expect = []
    for i, s in enumerate(s_stamp.tolist()):
        ph = path_phase(timeline, s, PERIOD, 1.0 / RATE_HZ)
        if ph is not None and ph < CYCLES:
            shown[i] = path("circle", ph, CENTRE, SIZE) + offset
            expect.append(i)
        else:
            shown[i] = CENTRE  # left out: not on the run's path
    got = script.circle_path_errors(stamps, points, s_stamp, shown, PERIOD, CYCLES)
    assert 700 < len(expect) < 900
    np.testing.assert_array_equal(got["stamp_ns"], s_stamp[expect])
    np.testing.assert_allclose(got["error"], np.tile(offset, (len(expect), 1)), atol=1e-12)
    np.testing.assert_allclose(got["centre"], CENTRE, atol=1e-12)
    assert got["radius"] == pytest.approx(SIZE, abs=1e-12)


def test_the_held_setpoint_is_charged_where_the_path_is_not(script):
    """The platform exactly on the held setpoint (a staircase) is off the path by up to a hold's
    travel: the measure sees the path, not the setpoint."""
    stamps, points, _ = _stream(seed=2)
    s_stamp = stamps[20:] + 10_000_000  # 10 ms into each hold, showing that hold's setpoint
    got = script.circle_path_errors(stamps, points, s_stamp, points[20:], PERIOD, CYCLES)
    # the setpoint leads its stamp by half a hold (10 ms): 10 ms into its hold it is on the path
    assert np.max(np.linalg.norm(got["error"], axis=1)) < 1e-12
    # at the start of its hold it is half a hold ahead: the chord of 10 ms along the circle
    shifted = script.circle_path_errors(stamps, points, stamps[20:], points[20:], PERIOD, CYCLES)
    chord = 2 * SIZE * np.sin(np.pi * 0.010 / PERIOD)
    np.testing.assert_allclose(np.linalg.norm(shifted["error"], axis=1), chord, rtol=1e-9)


def test_not_a_circle_or_not_moving_is_one_clear_error(script):
    stamps, points, _ = _stream()
    bent = points.copy()
    bent[40:, 2] += 1e-4
    with pytest.raises(ValueError, match="not on one horizontal circle"):
        script.circle_path_errors(stamps, bent, stamps, points, PERIOD, CYCLES)
    still = np.repeat(points[:1], len(points), axis=0)
    with pytest.raises(ValueError, match="never move"):
        script.circle_path_errors(stamps, still, stamps, points, PERIOD, CYCLES)

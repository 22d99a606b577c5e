"""The error against the path at the instant a measurement shows (pure pieces): the path's phase at a
stamp from the setpoints sent (trajectory_node.path_phase) and its statistics (TrackingLog.add_path)."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from pcr_ros.tracking_error import TrackingLog
from pcr_ros.trajectory_node import path_phase


def test_the_phase_at_a_stamp_is_the_latest_setpoint_advanced_by_the_time_since():
    timeline = deque([(1_000_000_000, 0.25), (1_020_000_000, 0.255), (1_100_000_000, 0.275)], maxlen=8)
    hold = 0.02
    assert path_phase(timeline, 999_999_999, 4.0, hold) is None  # before the first setpoint
    assert path_phase(timeline, 1_000_000_000, 4.0, hold) == pytest.approx(0.25)
    assert path_phase(timeline, 1_010_000_000, 4.0, hold) == pytest.approx(0.25 + 0.01 / 4.0)
    assert path_phase(timeline, 1_020_000_000, 4.0, hold) == pytest.approx(0.255)  # at a stamp: that one
    # the next setpoint came 80 ms late: no further than where it was due (one hold after the last)
    assert path_phase(timeline, 1_030_000_000, 4.0, hold) == pytest.approx(0.255 + 0.01 / 4.0)
    assert path_phase(timeline, 1_099_999_999, 4.0, hold) == pytest.approx(0.255 + hold / 4.0)
    assert path_phase(timeline, 1_100_000_000, 4.0, hold) == pytest.approx(0.275)  # then from it on
    assert path_phase(timeline, 1_105_000_000, 2.0, hold) == pytest.approx(0.275 + 0.005 / 2.0)


def test_path_errors_are_their_own_statistic():
    log = TrackingLog()
    assert "path_rms_m" not in log.summary() and "path_samples" not in log.summary()  # none: absent
    log.add(0.0, 0, np.zeros(3), np.array([0.001, 0.0, 0.0]), np.zeros(3), 0.01)
    assert log.add_path(np.array([3e-4, 4e-4, 0.0])) == pytest.approx(5e-4)
    log.add_path(np.array([0.0, 0.0, -1e-4]))
    s = log.summary()
    assert s["path_samples"] == 2
    assert s["path_rms_m"] == pytest.approx(np.sqrt((25e-8 + 1e-8) / 2))
    assert s["path_max_m"] == pytest.approx(5e-4)
    assert s["model_rms_m"] == pytest.approx(1e-3) and s["samples"] == 1  # the others untouched

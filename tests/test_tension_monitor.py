"""pcr_ros.tension_monitor without ROS: the operator gate's states, the command-to-measured error
statistics against a brute-force pairing, the lag of a known delay and of a first-order lag (the
plant's own law, pcr_core.plant.Plant), the bounds check and the command history's compaction."""

from __future__ import annotations

import bisect
import math

import numpy as np
import pytest

from pcr_core.plant import Plant
from pcr_ros.tension_monitor import LAG_STEP_S, OperatorGate, TensionMonitor, beyond

N = 9


def _commands(rng, t_end, period, lo=0.0, hi=10.0):
    """A piecewise-constant command changing every ``period`` s: (times, values)."""
    times = np.arange(0.0, t_end, period)
    return times, rng.uniform(lo, hi, (times.size, N))


def _in_force(times, values, t):
    """Brute force: the last command at or before t (the first before it)."""
    i = bisect.bisect_right(list(times), t) - 1
    return values[max(i, 0)]


def test_gate_release_holds_until_the_next_accepted_target():
    g = OperatorGate()
    assert g.state(None, at_min=False) == "tracking" and not g.held_off(None)
    g.release(1.0)  # the last accepted target was received at 1.0
    assert g.held_off(1.0) and g.state(1.0, at_min=False) == "releasing"
    assert g.state(1.0, at_min=True) == "released"
    assert not g.held_off(2.0)  # a newer target was accepted: tracking again
    assert not g.held_off(1.0)  # and it stays over
    g.release(None)  # before any target
    assert g.held_off(None) and not g.held_off(0.5)


def test_gate_disable_refuses_and_enable_resumes_with_the_next_target():
    g = OperatorGate()
    assert g.set_enabled(False, 3.0) and not g.set_enabled(False, 3.0)
    assert not g.enabled and g.held_off(3.0) and g.held_off(4.0)  # no target resumes while disabled
    assert g.state(3.0, at_min=True) == "disabled, released"
    assert g.state(3.0, at_min=False) == "disabled, releasing"
    assert g.set_enabled(True, 3.0) and g.enabled
    assert g.held_off(3.0) and g.state(3.0, at_min=True) == "released"  # still at tension_min
    assert not g.held_off(5.0) and g.state(5.0, at_min=False) == "tracking"


def test_error_statistics_match_a_brute_force_pairing():
    rng = np.random.default_rng(1)
    times, values = _commands(rng, 2.0, 0.05)
    mon = TensionMonitor(N)
    for t, v in zip(times, values):
        mon.command(t, v)
    ts = np.sort(rng.uniform(0.0, 2.0, 300))
    measured = rng.uniform(0.0, 10.0, (ts.size, N))
    for t, m in zip(ts, measured):
        assert mon.measure(t, m)
    s = mon.take()
    err = np.array([m - _in_force(times, values, t) for t, m in zip(ts, measured)])
    assert s.samples == ts.size
    np.testing.assert_allclose(s.mean, err.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(s.rms, np.sqrt((err**2).mean(axis=0)), atol=1e-12)
    np.testing.assert_allclose(s.max, np.abs(err).max(axis=0), atol=1e-12)
    assert mon.take().samples == 0  # a new window


@pytest.mark.parametrize("delay", [0.0, 0.04, 0.125, 0.3])
def test_a_pure_delay_and_a_bias_are_recovered(delay):
    rng = np.random.default_rng(2)
    times, values = _commands(rng, 3.0, 0.07)
    bias = np.zeros(N)
    bias[[0, 4]] = 0.5
    mon = TensionMonitor(N)
    for t, v in zip(times, values):
        mon.command(t, v)
    for t in np.arange(0.5, 3.0, 0.01):
        mon.measure(t, _in_force(times, values, t - delay) + bias)
    s = mon.take()
    assert s.lag_s == pytest.approx(delay, abs=LAG_STEP_S + 1e-9)
    if delay == 0.0:
        np.testing.assert_allclose(s.mean, bias, atol=1e-12)  # the bias is the mean error, nothing else
        np.testing.assert_allclose(s.max, bias, atol=1e-12)


@pytest.mark.parametrize("tau", [0.03, 0.1])
def test_the_lag_of_the_plants_first_order_actuator(tau):
    """Slew-limited ramps through Plant's first-order lag (its exact discretisation, the simulator's
    measured_tensions): the best pure delay lies between tau ln 2 (steps) and tau (ramps)."""
    plant = Plant("accurate", actuator_time_constant=tau, tension_bias=[0.5, 0, 0, 0, 0.5, 0, 0, 0, 0])
    lo = plant.lo
    mon = TensionMonitor(N)
    rng = np.random.default_rng(3)
    dt, rate = 0.01, 20.0  # s, N/s
    cmd = lo.copy()
    goal = lo + rng.uniform(1.0, 4.0, N)
    plant.step(0.0, cmd)
    for k in range(1, 301):
        t = k * dt
        if k % 60 == 0:
            goal = lo + rng.uniform(0.5, 5.0, N)
        m = plant.step(t)  # the load cells sample first, then the next command is written
        mon.measure(t, m.tensions)
        cmd = cmd + np.clip(goal - cmd, -rate * dt, rate * dt)
        plant.step(t, cmd)
        mon.command(t, cmd)
    s = mon.take()
    assert tau * math.log(2) - 2 * LAG_STEP_S <= s.lag_s <= tau + 2 * LAG_STEP_S, s.lag_s
    assert s.mean[0] > 0.3 and s.mean[4] > 0.3  # the biased tendons read high


def test_the_lag_is_kept_over_a_hold_after_the_motion():
    """The lag's sums span the recent windows: a held window after a moving one keeps its lag (it
    does not fall to 0 because the hold fits every delay equally)."""
    rng = np.random.default_rng(5)
    times, values = _commands(rng, 2.0, 0.07)
    mon = TensionMonitor(N)
    for t, v in zip(times, values):
        mon.command(t, v)
    for t in np.arange(0.5, 2.0, 0.01):
        mon.measure(t, _in_force(times, values, t - 0.1))
    assert mon.take().lag_s == pytest.approx(0.1, abs=LAG_STEP_S + 1e-9)
    for t in np.arange(2.6, 3.6, 0.01):  # held: the last command, settled
        mon.measure(t, values[-1])
    assert mon.take().lag_s == pytest.approx(0.1, abs=LAG_STEP_S + 1e-9)


def test_a_constant_command_shows_the_bias_on_exactly_its_tendons_and_no_lag():
    mon = TensionMonitor(N)
    cmd = np.full(N, 2.0)
    mon.command(0.0, cmd)
    bias = np.zeros(N)
    bias[[0, 4]] = 0.5
    for t in np.arange(0.0, 1.0, 0.01):
        mon.measure(t, cmd + bias)
        mon.command(t, cmd)  # held: re-published, the same command
    s = mon.take()
    assert s.lag_s is None
    np.testing.assert_allclose(s.rms, bias, atol=1e-12)
    v = s.values()
    assert v["tension_lag_ms"] == "n/a" and v["measured_in_window"] == 100
    assert v["tension_error_rms_N"] == str([0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])


def test_samples_before_any_command_are_not_paired_and_an_empty_window_has_no_statistic():
    mon = TensionMonitor(N)
    assert not mon.measure(1.0, np.ones(N), out_of_bounds=True)
    s = mon.take()
    assert mon.unpaired == 1 and s.samples == 0 and s.beyond == 1
    v = s.values()
    assert v["tension_error_rms_N"] == "n/a" and v["tension_lag_ms"] == "n/a"


def test_the_history_is_compacted_and_stays_exact_over_the_largest_delay():
    rng = np.random.default_rng(4)
    times, values = _commands(rng, 10.0, 0.002)  # 5000 commands through a 64-entry history
    mon = TensionMonitor(N, capacity=64)
    for t, v in zip(times, values):
        mon.command(t, v)
    # within the last 64 / 2 commands (64 ms) every lookup is exact
    for t in np.linspace(times[-1] - 0.06, times[-1] + 0.01, 50):
        np.testing.assert_array_equal(mon.command_at(t), _in_force(times, values, t))


def test_beyond_names_the_tendons_outside_the_bounds_plus_margin():
    lo, hi = np.zeros(N), np.full(N, 10.0)
    m = np.full(N, 5.0)
    m[2], m[7], m[8] = -0.6, 10.4, 10.6
    assert beyond(m, lo, hi, 0.5).tolist() == [2, 8]
    assert beyond(m, lo, hi, 0.0).tolist() == [2, 7, 8]
    assert beyond(m, lo, hi, 1.0).size == 0


def test_bad_sizes_are_refused():
    mon = TensionMonitor(N)
    with pytest.raises(ValueError):
        mon.command(0.0, np.zeros(N + 1))
    with pytest.raises(ValueError):
        TensionMonitor(0)

"""pcr_core.loop_correction: every rule of inverse_node's correction law (msgs_doc/README.md), exactly,
without ROS: times are passed in, so each test knows the dt of every step."""

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcr_core.loop_correction import (
    BETA_WEIGHT,
    MAX_INTEGRAL_STEP,
    PAIRING_HISTORY,
    CorrectionSettings,
    LoopCorrection,
    Step,
)

T = np.array([0.001, -0.002, 0.28])  # a target, m
SETTINGS = CorrectionSettings(
    feedback_enabled=True,
    integral_gain=20.0,
    integral_limit=0.01,
    feedback_timeout=0.5,
    measurement_gate=0.02,
    orientation_integral_limit=0.05,
    feedforward_time=0.0,
)


def settings(**changes):
    return dataclasses.replace(SETTINGS, **changes)


def started(s=SETTINGS, t=0.0):
    """A correction whose step clock runs: one target answered and its first measurement at ``t`` (no
    dt yet, nothing integrated)."""
    c = LoopCorrection(s)
    c.answered(T, key=("k", 0))
    assert c.measure(T, ("k", 0), t) is Step.FIRST
    assert not c.correction.any()
    return c


def test_pick_takes_the_node_parameters_by_name():
    params = {f.name: getattr(SETTINGS, f.name) for f in dataclasses.fields(SETTINGS)}
    params.update(mode="ann", tension_min=0.0)  # other parameters are ignored
    assert CorrectionSettings.pick(params) == SETTINGS


def test_integral_step_is_gain_times_dt_times_the_error():
    c = started()
    c.answered(T, key=("k", 1))
    e = np.array([1e-3, -2e-3, 0.5e-3])
    assert c.measure(T - e, ("k", 1), 0.02) is Step.INTEGRATED
    np.testing.assert_allclose(c.correction, 20.0 * 0.02 * e, rtol=1e-12)  # 0.4 x the error
    # the next target is sent corrected, the led (here: the plain) target is the fallback
    sent = c.correct(T, 0.03, stamped=True)
    np.testing.assert_allclose(sent.target, T + 0.4 * e, rtol=1e-12)
    np.testing.assert_array_equal(sent.fallback, T)


def test_gain_cap_limits_a_step_to_half_the_error():
    c = started()
    c.answered(T, key=("k", 1))
    e = np.array([2e-3, 0.0, -1e-3])
    assert c.measure(T - e, ("k", 1), 0.2) is Step.INTEGRATED  # 20 /s x 0.2 s = 4 -> capped
    np.testing.assert_allclose(c.correction, MAX_INTEGRAL_STEP * e, rtol=1e-12)
    assert MAX_INTEGRAL_STEP == 0.5


def test_anti_windup_clamps_each_axis_to_the_integral_limit():
    c = started()
    e = np.array([8e-3, -1e-3, 0.0])  # inside the 20 mm gate
    for i in range(1, 4):  # 0.5 x 8 mm = 4 mm per step on x: 4, 8, then 12 -> 10 mm
        c.answered(T, key=("k", i))
        assert c.measure(T - e, ("k", i), 0.1 * i) is Step.INTEGRATED
    np.testing.assert_allclose(c.correction, [0.01, -1.5e-3, 0.0], rtol=1e-12)


def test_measurement_gate_refuses_outliers_and_keeps_the_step_for_the_next_measurement():
    c = started()
    c.answered(T, key=("k", 1))
    far = T - np.array([0.0, 0.021, 0.0])  # 21 mm on one axis > 20 mm gate
    assert c.measure(far, ("k", 1), 0.02) is Step.OUTLIER
    assert not c.correction.any()
    e = np.array([0.0, 1e-3, 0.0])
    assert c.measure(T - e, ("k", 1), 0.02) is Step.INTEGRATED  # this answer's step was not used up
    np.testing.assert_allclose(c.correction, 0.4 * e, rtol=1e-12)


def test_one_step_per_answered_target_no_wind_up_on_a_static_target():
    c = started()
    c.answered(T, key=("k", 1))
    e = np.array([1e-3, 0.0, 0.0])
    assert c.measure(T - e, ("k", 1), 0.02) is Step.INTEGRATED
    for t in (0.03, 0.04, 0.05):
        assert c.measure(T - e, ("k", 1), t) is Step.REPEAT
    np.testing.assert_allclose(c.correction, 0.4 * e, rtol=1e-12)


def test_a_step_integrates_the_mean_error_since_the_previous_step():
    """Measurements after a step and before the next answer count in the next step, with the one that
    makes it: the mean of every error since the previous step (not the first after the answer alone)."""
    c = started()
    c.answered(T, key=("k", 1))
    e1, e2, e3 = np.array([1e-3, 0.0, 0.0]), np.array([0.0, 2e-3, 0.0]), np.array([3e-3, 0.0, -1e-3])
    assert c.measure(T - e1, ("k", 1), 0.01) is Step.INTEGRATED  # only e1 since the first step
    assert c.measure(T - e2, ("k", 1), 0.02) is Step.REPEAT  # counted in the next step's mean
    c.answered(T, key=("k", 2))
    assert c.measure(T - e3, ("k", 2), 0.03) is Step.INTEGRATED
    np.testing.assert_allclose(c.correction, 20.0 * 0.01 * e1 + 20.0 * 0.02 * (e2 + e3) / 2, rtol=1e-12)


def test_the_mean_is_unbiased_where_the_first_measurement_after_an_answer_is_not():
    """A moving path through a lag: two measurements per command, the first after each answer early in
    the hold (behind the path, -a), the second late (ahead, +a): the loop's mean error is zero. A step
    on the first measurement after each answer would integrate -a every time and drift (it did: 0.2 x
    a per step); the mean since the previous step stays at zero."""
    c = started()
    a = np.array([0.1e-3, -0.05e-3, 0.0])
    t = 0.0
    for k in range(1, 40):
        c.answered(T, key=("k", k))
        t += 0.01
        assert c.measure(T + a, ("k", k), t) is Step.INTEGRATED  # error -a (behind), the first after
        t += 0.01
        assert c.measure(T - a, ("k", k), t) is Step.REPEAT  # error +a (ahead)
        if k == 1:  # the first step saw -a alone (nothing before it since the clock started)
            first = c.correction.copy()
            np.testing.assert_allclose(first, -20.0 * 0.01 * a, rtol=1e-12)
    np.testing.assert_allclose(c.correction, first, atol=1e-18)  # every later step's mean: 0


def test_measurements_while_timed_out_or_slew_limited_leave_the_mean():
    c = started()
    c.answered(T, key=("k", 1))
    e, far = np.array([1e-3, 0.0, 0.0]), np.array([0.0, 5e-3, 0.0])
    assert c.measure(T - e, ("k", 1), 0.01) is Step.INTEGRATED
    assert c.measure(T - far, ("k", 1), 0.015) is Step.REPEAT  # in the mean ...
    assert c.measure(T - far, ("k", 1), 0.02, settled=False) is Step.FROZEN  # ... dropped with it
    assert c.measure(T - far, ("k", 1), 0.025, timed_out=True) is Step.TIMED_OUT
    c.answered(T, key=("k", 2))
    assert c.measure(T - e, ("k", 2), 0.03) is Step.INTEGRATED  # e alone
    np.testing.assert_allclose(c.correction, 20.0 * 0.01 * e + 20.0 * 0.02 * e, rtol=1e-12)


def test_a_stale_step_and_a_reset_drop_the_mean():
    c = started()
    e, far = np.array([1e-3, 0.0, 0.0]), np.array([0.0, 5e-3, 0.0])
    c.answered(T, key=("k", 1))
    assert c.measure(T - e, ("k", 1), 0.01) is Step.INTEGRATED
    before = c.correction.copy()
    assert c.measure(T - far, ("k", 1), 0.02) is Step.REPEAT
    c.answered(T, key=("k", 2))
    assert c.measure(T - far, ("k", 2), 0.9) is Step.STALE  # 0.89 s since the step: not integrated
    c.answered(T, key=("k", 3))
    assert c.measure(T - e, ("k", 3), 0.92) is Step.INTEGRATED  # e alone, dt 0.02 s
    np.testing.assert_allclose(c.correction, before + 0.4 * e, rtol=1e-12)
    assert c.measure(T - far, ("k", 3), 0.93) is Step.REPEAT
    c.reset()
    c.answered(T, key=("k", 4))
    assert c.measure(T - e, ("k", 4), 0.94) is Step.FIRST
    c.answered(T, key=("k", 5))
    assert c.measure(T - e, ("k", 5), 0.96) is Step.INTEGRATED  # e alone: the reset dropped `far`
    np.testing.assert_allclose(c.correction, 0.4 * e, rtol=1e-12)


def test_timeout_freeze_after_a_gap_longer_than_feedback_timeout():
    c = started()
    e = np.array([1e-3, 0.0, 0.0])
    c.answered(T, key=("k", 1))
    assert c.measure(T - e, ("k", 1), 0.6) is Step.STALE  # 0.6 s since the previous step > 0.5 s
    assert not c.correction.any()
    c.answered(T, key=("k", 2))
    assert c.measure(T - e, ("k", 2), 0.8) is Step.INTEGRATED  # the clock restarted at 0.6: dt 0.2 s
    np.testing.assert_allclose(c.correction, 0.5 * e, rtol=1e-12)


def test_no_step_while_timed_out_or_slew_limited():
    c = started()
    c.answered(T, key=("k", 1))
    e = np.array([0.0, 0.0, 1e-3])
    assert c.measure(T - e, ("k", 1), 0.02, timed_out=True) is Step.TIMED_OUT
    assert c.measure(T - e, ("k", 1), 0.03, settled=False) is Step.FROZEN
    assert not c.correction.any()
    assert c.measure(T - e, ("k", 1), 0.04) is Step.INTEGRATED  # dt from the last step (t = 0), capped
    np.testing.assert_allclose(c.correction, min(20.0 * 0.04, 0.5) * e, rtol=1e-12)


def test_back_calculation_halves_both_corrections():
    c = started()
    c.answered(T, key=("k", 1))
    c.measure(T - np.array([2e-3, 0.0, 0.0]), ("k", 1), 0.02)
    c.rotation_correction = np.array([0.0, 0.004, 0.0])
    assert c.unreachable()
    np.testing.assert_allclose(c.correction, [0.4e-3, 0.0, 0.0], rtol=1e-12)
    np.testing.assert_allclose(c.rotation_correction, [0.0, 0.002, 0.0], rtol=1e-12)
    assert not LoopCorrection(SETTINGS).unreachable()  # nothing to back off
    off = LoopCorrection(settings(feedback_enabled=False))
    off.correction = np.array([1e-3, 0.0, 0.0])
    assert not off.unreachable()
    np.testing.assert_array_equal(off.correction, [1e-3, 0.0, 0.0])


def test_new_limits_re_clamp_the_corrections_without_a_reset():
    c = started()
    c.correction = np.array([4e-3, -6e-3, 1e-3])
    c.rotation_correction = np.array([0.03, -0.04, 0.0])
    c.configure(settings(integral_limit=0.002, orientation_integral_limit=0.01))
    np.testing.assert_array_equal(c.correction, [0.002, -0.002, 0.001])
    np.testing.assert_array_equal(c.rotation_correction, [0.01, -0.01, 0.0])
    c.answered(T, key=("k", 1))
    assert c.measure(T, ("k", 1), 0.02) is Step.INTEGRATED  # the step clock kept running


@pytest.mark.parametrize("change", [dict(integral_gain=5.0), dict(feedback_enabled=False)])
def test_a_new_gain_or_switch_resets_the_corrections_and_the_step_clock(change):
    c = started()
    c.correction = np.array([1e-3, 0.0, 0.0])
    c.rotation_correction = np.array([0.0, 0.0, 0.01])
    c.configure(settings(**change))
    assert not c.correction.any() and not c.rotation_correction.any()
    c.configure(SETTINGS)
    c.answered(T, key=("k", 1))
    assert c.measure(T - 1e-3, ("k", 1), 0.02) is Step.FIRST  # no dt across the reset


def test_reset_keeps_the_pairing_history():
    c = started()
    c.answered(T, key=("k", 1))
    c.answered(T + 0.005, key=("k", 2))
    c.reset()
    np.testing.assert_array_equal(c.paired_target(("k", 1)), T)


def test_measurements_pair_with_the_target_of_their_stamp():
    c = started()
    T1, T2 = T, T + np.array([0.025, 0.0, 0.0])
    c.answered(T1, key=("k", 1))
    c.answered(T2, key=("k", 2))
    e = np.array([1e-3, 0.0, 0.0])
    # 26 mm from the latest target (T2: an outlier) but 1 mm from its own (T1): integrated against T1
    assert c.measure(T1 - e, ("k", 1), 0.03) is Step.INTEGRATED
    np.testing.assert_allclose(c.correction, 0.5 * e, rtol=1e-12)  # 20 x 0.03 s = 0.6 -> capped at 0.5
    # an unknown stamp is compared with the latest target
    np.testing.assert_array_equal(c.paired_target(("other", 7)), T2)


def test_pairing_history_forgets_the_oldest_stamp():
    c = LoopCorrection(SETTINGS)
    for i in range(PAIRING_HISTORY + 1):
        c.answered(T + i * 1e-6, key=i)
    np.testing.assert_array_equal(c.paired_target(0), c.last_target)  # forgotten -> latest
    np.testing.assert_array_equal(c.paired_target(1), T + 1e-6)
    c.answered(T, key=None)  # a target nobody pairs: no entry
    assert len(c._answered) == PAIRING_HISTORY


def test_feedback_off_integrates_nothing_and_sends_the_plain_target():
    c = LoopCorrection(settings(feedback_enabled=False))
    c.answered(T, key=1)
    assert c.measure(T - 1e-3, 1, 0.01) is Step.OFF
    assert c.measure_orientation(np.eye(3), 0.01) is Step.OFF
    sent = c.correct(T, 0.02, stamped=True, orientation=np.eye(3))
    np.testing.assert_array_equal(sent.target, T)
    assert sent.fallback is None
    np.testing.assert_array_equal(sent.orientation, np.eye(3))


def test_no_target_answered_yet():
    c = LoopCorrection(SETTINGS)
    assert c.measure(T, 1, 0.0) is Step.NO_TARGET
    c.answered(T, key=1)  # a position target: nothing to integrate the orientation against
    assert c.measure_orientation(np.eye(3), 0.01) is Step.NO_TARGET


def test_feed_forward_leads_by_feedforward_time_times_the_velocity():
    c = LoopCorrection(settings(feedback_enabled=False, feedforward_time=0.04))
    np.testing.assert_array_equal(c.correct(T, 1.00, stamped=True).target, T)  # no velocity yet
    moved = T + np.array([1e-4, 0.0, -2e-4])  # in 20 ms: 5 mm/s, -10 mm/s
    got = c.correct(moved, 1.02, stamped=True).target
    np.testing.assert_allclose(got, moved + 0.04 * np.array([5e-3, 0.0, -1e-2]), rtol=1e-9)


def test_feed_forward_lead_is_capped_and_skips_gaps_and_mixed_clocks():
    c = LoopCorrection(settings(feedback_enabled=False, feedforward_time=1.0))
    c.correct(T, 0.0, stamped=True)
    fast = T + np.array([0.004, 0.0, 0.0])  # 0.2 m/s x 1 s = 0.2 m lead -> capped at 10 mm
    np.testing.assert_allclose(c.correct(fast, 0.02, stamped=True).target, fast + [0.01, 0.0, 0.0])
    np.testing.assert_array_equal(c.correct(T, 0.6, stamped=True).target, T)  # 0.58 s gap > timeout
    np.testing.assert_array_equal(c.correct(fast, 0.61, stamped=False).target, fast)  # other clock
    np.testing.assert_array_equal(c.correct(fast, 0.61, stamped=False).target, fast)  # dt = 0


def test_feed_forward_and_correction_add_up_and_the_led_target_is_the_fallback():
    c = started(settings(feedforward_time=0.04))
    c.correction = np.array([1e-3, 0.0, 0.0])
    c.correct(T, 1.0, stamped=True)
    moved = T + np.array([0.0, 1e-4, 0.0])
    sent = c.correct(moved, 1.02, stamped=True)
    led = moved + np.array([0.0, 2e-4, 0.0])
    np.testing.assert_allclose(sent.fallback, led, rtol=1e-9)
    np.testing.assert_allclose(sent.target, led + [1e-3, 0.0, 0.0], rtol=1e-9)


def rot_z(angle):
    return Rotation.from_rotvec([0.0, 0.0, angle]).as_matrix()


def test_orientation_integrates_the_rotation_error_and_turns_the_next_target():
    c = LoopCorrection(SETTINGS)
    R_t = rot_z(0.01)
    c.answered(T, key=1, orientation=R_t)
    assert c.measure_orientation(np.eye(3), 0.0) is Step.FIRST
    c.answered(T, key=2, orientation=R_t)
    assert c.measure_orientation(np.eye(3), 0.02) is Step.INTEGRATED  # error log(R_t I^T) = 0.01 rad about z
    np.testing.assert_allclose(c.rotation_correction, [0.0, 0.0, 0.4 * 0.01], atol=1e-15, rtol=1e-9)
    assert c.measure_orientation(np.eye(3), 0.03) is Step.REPEAT  # one step per answered target
    sent = c.correct(T, 0.04, stamped=True, orientation=R_t)
    np.testing.assert_allclose(sent.orientation, rot_z(0.014), atol=1e-12)
    assert not c.correction.any()  # the position's correction is its own
    # the next step takes the mean since this one: the repeat's 0.01 rad and a measurement on target
    c.answered(T, key=3, orientation=R_t)
    assert c.measure_orientation(R_t, 0.04) is Step.INTEGRATED
    np.testing.assert_allclose(c.rotation_correction, [0.0, 0.0, 0.004 + 0.4 * 0.005], atol=1e-15, rtol=1e-9)


def test_orientation_correction_clamp_freeze_and_timeout():
    c = LoopCorrection(settings(orientation_integral_limit=0.003))
    R_t = rot_z(0.01)
    c.answered(T, key=1, orientation=R_t)
    c.measure_orientation(np.eye(3), 0.0)
    c.answered(T, key=2, orientation=R_t)
    assert c.measure_orientation(np.eye(3), 0.1, settled=False) is Step.FROZEN
    assert c.measure_orientation(np.eye(3), 0.1, timed_out=True) is Step.TIMED_OUT
    assert c.measure_orientation(np.eye(3), 0.1) is Step.INTEGRATED  # 0.5 x 0.01 rad -> clamped
    np.testing.assert_allclose(c.rotation_correction, [0.0, 0.0, 0.003], atol=1e-15)
    c.answered(T, key=3, orientation=R_t)
    assert c.measure_orientation(np.eye(3), 0.7) is Step.STALE  # 0.6 s since the previous step
    np.testing.assert_allclose(c.rotation_correction, [0.0, 0.0, 0.003], atol=1e-15)


# ----------------------------------------------------------------------- against the path
H = 0.02  # setpoint period, s (trajectory_node's default 50 Hz)
V = np.array([0.031, 0.0, 0.0])  # path velocity, m/s (the fast circle's speed)
BIAS = np.array([4e-4, -3e-4, 2e-4])  # what the plant adds to every command (a model error), m


def run_loop(*, lag: float, tick_phase: float | None, sampled: bool = True, seconds: float = 3.0):
    """The integral on a straight path at ``V`` on exact clocks: setpoints every ``H`` (stamped t_k, each
    the path at t_k + H / 2, as trajectory_node's ``hold_lead``), led by ``feedforward_time`` = ``lag``;
    the plant follows command + ``BIAS`` through a first-order ``lag`` (s; 0: a staircase). Measured at
    each command (``tick_phase`` None) or on a 100 Hz clock from ``tick_phase`` s; each measurement goes to
    :meth:`measure_sampled` (the instant it shows: t_k + its age) or, ``sampled`` False, to :meth:`measure`
    by its command's key. Returns the correction."""
    c = LoopCorrection(settings(feedforward_time=lag))
    n = int(seconds / H)
    events = [(k * H, 0, k) for k in range(n)]
    if tick_phase is not None:
        events += [(tick_phase + j * 0.01, 1, None) for j in range(int(seconds / 0.01))]
    events.sort(key=lambda e: (e[0], e[1]))
    p, command, shown = None, None, None
    t_prev = 0.0
    for t, kind, k in events:
        if command is not None and lag > 0:  # the lag between events, exactly
            p = command + (p - command) * np.exp(-(t - t_prev) / lag)
        t_prev = t
        if kind == 0:
            target = T + V * (k * H + H / 2)
            command = c.correct(target, k * H, stamped=True).target + BIAS
            c.answered(target, key=k, stamp_s=k * H)
            p = command.copy() if p is None or lag == 0 else p
            shown = k
            if tick_phase is not None:
                continue
        if shown is None:
            continue
        if sampled:
            c.measure_sampled(p, shown * H + (t - shown * H), t)
        else:
            c.measure(p, shown, t)
    return c.correction


@pytest.mark.parametrize("phase", [0.0, 0.0025, 0.005, 0.0075])
def test_a_smooth_plant_settles_at_zero_error_against_the_path(phase):
    """A lagged plant on a 100 Hz clock locked to the setpoints (two samples per hold at fixed phases):
    the correction cancels the plant's bias, so the platform follows the path (the hold's mean on it);
    the stamp-paired law settles a sampling bias of v (h/2 - the samples' mean age) off at most phases."""
    corr = run_loop(lag=0.03, tick_phase=phase)
    assert np.abs(corr + BIAS).max() < 1.5e-5, (corr + BIAS) * 1e3  # 0.015 mm; v h / 2 = 0.31 mm
    if phase != 0.005:  # (at 5 ms the two samples are symmetric in the hold: no bias either way)
        old = run_loop(lag=0.03, tick_phase=phase, sampled=False)
        assert np.abs(old + BIAS).max() > 4e-5, (old + BIAS) * 1e3


@pytest.mark.parametrize("phase", [None, 0.0, 0.0025, 0.0075])
def test_a_staircase_settles_at_zero_error_against_the_target(phase):
    """A plant with no lag holds each command (a staircase), measured at each command (age 0, one sample
    standing for its hold) or on a clock at two fixed phases: the error against the target itself, the
    bias cancelled exactly (against the path it would pull every step back by up to half a period)."""
    corr = run_loop(lag=0.0, tick_phase=phase)
    np.testing.assert_allclose(corr, -BIAS, atol=1e-9)


def _holds(c, samples_of, n=12):
    """Answer ``n`` targets moving at ``V`` (stamps k H) and feed each hold the samples
    ``samples_of(k)`` ((age s, position m) pairs) against the path; returns the last step."""
    step = None
    for k in range(n):
        c.answered(T + V * (k * H + H / 2), key=k, stamp_s=k * H)
        for age, p in samples_of(k):
            step = c.measure_sampled(p, k * H + age, k * H + age)
    return step


def test_beta_is_what_the_samples_show_of_the_plants_motion_within_a_hold():
    path = lambda k, a: T + V * (k * H + a)  # noqa: E731 (a platform on the path)
    held = lambda k, a: T + V * (k * H + H / 2)  # noqa: E731 (a staircase: the target all hold long)
    c = LoopCorrection(SETTINGS)
    _holds(c, lambda k: [(0.005, path(k, 0.005)), (0.015, path(k, 0.015))])
    # holds 1-10 completed (hold 0 has no velocity yet, hold 11 is open), each saying 1
    assert c.beta == pytest.approx(1 - (1 - BETA_WEIGHT) ** 10, abs=1e-9)
    np.testing.assert_allclose(c.correction, 0.0, atol=0.2 * np.abs(V).max() * H)  # from beta 0 up
    c = LoopCorrection(SETTINGS)
    _holds(c, lambda k: [(0.0, held(k, 0.0)), (0.01, held(k, 0.01))])
    assert c.beta == 0.0
    assert not c.correction.any()  # against the target itself: no error
    c = LoopCorrection(SETTINGS)  # one sample per hold (at each command): no evidence, beta stays 0
    _holds(c, lambda k: [(0.0, path(k, 0.0))])
    assert c.beta == 0.0
    c = LoopCorrection(SETTINGS)  # two samples 1 ms apart: less than a quarter of the hold, no evidence
    _holds(c, lambda k: [(0.0, path(k, 0.0)), (0.001, path(k, 0.001))])
    assert c.beta == 0.0


def test_samples_against_the_path_supersede_the_stamp_paired_input():
    c = LoopCorrection(SETTINGS)
    assert c.measure_sampled(T, 0.0, 0.0) is Step.NO_TARGET  # no stamped target yet
    _holds(c, lambda k: [(0.0, T + V * (k * H + H / 2))], n=3)
    assert c.measure(T, 2, 0.05) is Step.SUPERSEDED
    assert not c.correction.any()
    assert c.measure(T, 2, 0.04 + SETTINGS.feedback_timeout + 0.01) is not Step.SUPERSEDED

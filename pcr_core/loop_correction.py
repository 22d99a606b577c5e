"""The closed loop's correction of inverse targets: what inverse_node adds to a target before the inverse.

:class:`LoopCorrection` holds the law and its state, without ROS and without a clock (every time is
passed in, s, from one monotonic clock: its rules are exact under test). Positions in m and rotations
in the base frame; the contract is msgs_doc/README.md ("inverse_node", integral correction, orientation
feedback, anti-windup, velocity feed-forward):

- **Integral correction**: a measurement is paired by its key (the stamp of the target whose command
  produced it) with that target, any other key with the latest answered target, and its error is
  ``e = target - measured``. A step integrates ``e_mean``, the mean error of every measurement since
  the previous step (this one included): ``correction += min(integral_gain * dt, MAX_INTEGRAL_STEP) *
  e_mean`` (dt: time since the previous step), clamped per axis to ``±integral_limit`` (anti-windup,
  re-clamped when the limit changes). The target sent is ``target + correction``. On a moving path
  each measurement lies somewhere in its command's hold (behind the path early in the hold, ahead at
  its end); the mean over the interval is the time average a continuous integrator sees, where any
  single measurement (the first after an answer, say) carries the bias of its place in the hold.
- **Against the path** (:meth:`measure_sampled`: a measurement stamped with the instant it shows on
  the targets' clock, simulator_node's ``platform_position_sampled``): a sample belongs to the hold of
  the stamped target with the latest stamp at or before its instant (its age ``a`` = instant - that
  stamp, capped at the hold ``h`` = that stamp - the previous target's, ``v`` = (target - previous
  target) / ``h``). A held target stands for the path at the middle of its hold, so its error is
  ``e = target + beta v (a - h / 2) - measured``, stepped on by the law above (the mean since the
  previous step, one step per answered target). ``beta`` in [0, 1] is what the samples say about the
  plant: the running mean (weight ``BETA_WEIGHT`` per hold, from 0) of each completed hold's
  least-squares slope of its samples along ``v`` over their ages, divided by ``|v|``, from holds with
  two or more samples spread over at least a quarter of the hold. A smooth (lagged) plant moves with
  the path within a hold (``beta`` ~ 1: the error against the path at the sample's instant); a
  staircase (no lag, or only a delay) holds the target (``beta`` 0: the error against the target
  itself, whatever the phase its samples are taken at); a plant measured once per hold (at each
  command) gives no evidence and one sample stands for its whole hold (``beta`` stays 0: the law
  above). While these samples arrive (the last within ``feedback_timeout``), :meth:`measure`
  integrates nothing (``Step.SUPERSEDED``): a system that publishes only stamp-paired measurements
  keeps the law above.
- **Gate**: a measurement more than ``measurement_gate`` (per axis) from its target is an outlier
  (not counted in the mean).
- **One step per answered target**, at the first measurement after the answer; the measurements
  after a step and before the next answer only count in the next step's mean. No step while the loop
  is timed out or the command is still slew-limited on its way to the answer (frozen: the plant is not
  getting it yet; those measurements are dropped from the mean, with the ones before them), none when
  the previous step is older than ``feedback_timeout`` (timeout freeze, the mean dropped; the target a
  step integrates was answered after the previous step, so a stale target freezes it too).
- **Back-calculation**: a corrected target that was unreachable halves both corrections.
- **Reset** when ``feedback_enabled`` or ``integral_gain`` change (the caller resets on its own
  reasons too: inverse_node on mode, model and tension bounds).
- **Orientation** (pose targets): the rotation error ``log(R_target R_measured^T)`` (rotation vector,
  rad; against the last answered pose target's orientation) integrated by the same law (its own mean
  and steps), clamped per component to ``orientation_integral_limit``; the orientation sent is
  ``exp(rotation_correction) R_target``.
- **Velocity feed-forward** (``feedforward_time`` > 0): the target is led by
  ``feedforward_time * v``, ``v`` the finite difference of the last two targets (both stamped or both
  not; not across a gap longer than ``feedback_timeout``), the lead capped per axis at
  ``integral_limit``. Independent of ``feedback_enabled``.
"""

from __future__ import annotations

import bisect
import enum
from collections import OrderedDict
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

#: Largest fraction of the error integrated per step (a one-sample-delay integrator is stable below 1).
MAX_INTEGRAL_STEP = 0.5
#: Answered targets remembered for pairing measurements by key (stamp).
PAIRING_HISTORY = 1024


@dataclass(frozen=True)
class CorrectionSettings:
    """The law's settings; the names (and meaning) of inverse_node's parameters."""

    feedback_enabled: bool
    integral_gain: float  # 1/s
    integral_limit: float  # m, per axis (also the feed-forward's largest lead)
    feedback_timeout: float  # s
    measurement_gate: float  # m, per axis
    orientation_integral_limit: float  # rad, per rotation-vector component
    feedforward_time: float  # s (0 = off)

    @classmethod
    def pick(cls, values: Mapping) -> CorrectionSettings:
        """The settings among ``values`` (a mapping with these keys, e.g. a node's parameters)."""
        return cls(**{f.name: values[f.name] for f in fields(cls)})


class Step(enum.Enum):
    """What a measurement did to the correction."""

    INTEGRATED = "integrated"
    OFF = "off"  # feedback_enabled is off
    NO_TARGET = "no_target"  # no target answered yet
    OUTLIER = "outlier"  # farther than measurement_gate from its target
    TIMED_OUT = "timed_out"  # the caller's command timeout is on
    REPEAT = "repeat"  # this answered target had its step already: counted in the next step's mean
    FROZEN = "frozen"  # the command is still slew-limited (the mean so far is dropped)
    FIRST = "first"  # the first step starts the clock (no dt yet)
    STALE = "stale"  # the previous step is older than feedback_timeout (the mean is dropped)
    SUPERSEDED = "superseded"  # a stamp-paired measurement while samples against the path arrive


#: What a step of the clock is (the step clock restarts at it): the others leave it running.
_STEPS = (Step.FIRST, Step.STALE, Step.INTEGRATED)


class Corrected(NamedTuple):
    """What goes to the inverse: the corrected target (m) and orientation (3, 3 or None), and the
    fallback when the corrected one is outside the workspace (the led target; None without feedback)."""

    target: np.ndarray
    orientation: np.ndarray | None
    fallback: np.ndarray | None


class _MeanError:
    """The running mean of the errors (3,) since it was last taken (O(1) memory)."""

    def __init__(self):
        self.sum = np.zeros(3)
        self.n = 0

    def add(self, error: np.ndarray) -> None:
        self.sum += error
        self.n += 1

    def take(self) -> np.ndarray:
        """The mean so far (at least one error added); starts a new mean."""
        mean = self.sum / self.n
        self.clear()
        return mean

    def clear(self) -> None:
        self.sum[:] = 0.0
        self.n = 0


class _Hold:
    """The samples against the path of one answered target's hold: its stamp (s), the targets' velocity
    over it (m/s, or None) and its length (s, or None); the samples' ages (s) and positions (m) as
    running sums (O(1) memory however long the hold)."""

    def __init__(self, stamp: float, velocity, hold: float | None):
        self.stamp, self.velocity, self.hold = stamp, velocity, hold
        self.n = 0
        self.sum_a = self.sum_aa = self.sum_av = 0.0  # ages, squared ages, age x (position . v)
        self.sum_p = np.zeros(3)
        self.a_min, self.a_max = np.inf, -np.inf

    def add(self, age: float, point: np.ndarray) -> None:
        if self.hold is not None:
            age = min(age, self.hold)
        self.n += 1
        self.sum_a += age
        self.sum_aa += age * age
        self.sum_p += point
        if self.velocity is not None:
            self.sum_av += age * float(point @ self.velocity)
        self.a_min, self.a_max = min(self.a_min, age), max(self.a_max, age)

    def beta(self) -> float | None:
        """How much of the targets' motion the platform showed within this hold: the least-squares slope
        of its samples along the velocity over their ages, divided by the speed, clipped to [0, 1]; None
        when the samples cannot tell (fewer than two, spread over less than a quarter of the hold, or no
        velocity)."""
        v = self.velocity
        if v is None or self.n < 2 or self.a_max - self.a_min < 0.25 * self.hold:
            return None
        speed2 = float(v @ v)
        mean_a = self.sum_a / self.n
        var_a = self.sum_aa - self.n * mean_a * mean_a  # sum of (a - mean a)^2, s^2
        if speed2 <= 0.0 or var_a <= 0.0:
            return None
        cov = self.sum_av - mean_a * float(self.sum_p @ v)  # sum of (a - mean a) (p - mean p) . v
        return float(np.clip(cov / (speed2 * var_a), 0.0, 1.0))


#: Weight of the latest hold in the running estimate of ``beta`` (the plant's motion within a hold).
BETA_WEIGHT = 0.25


class LoopCorrection:
    """Integral correction (position and orientation) and velocity feed-forward of the loop's targets.

    Per target: :meth:`correct` before the inverse, then :meth:`answered` when it was answered or
    :meth:`unreachable` when the corrected target was not. Per measurement: :meth:`measure` (position)
    or :meth:`measure_orientation`. ``timed_out`` / ``settled`` are the caller's command state: its
    command timeout is on / the published command has reached the answer (not slew-limited).
    """

    def __init__(self, settings: CorrectionSettings):
        self.settings = settings
        self.correction = np.zeros(3)  # added to the target, m
        self.rotation_correction = np.zeros(3)  # rotation vector turning the target orientation, rad
        self.answers = 0  # targets answered
        self.last_target = None  # last answered target (uncorrected), m
        self.last_rotation = None  # its orientation (uncorrected; None for a position target)
        self._answered = OrderedDict()  # key (stamp) of an answered target -> that target
        self._last_step = None  # time of the previous position step, s
        self._last_rotation_step = None  # the same for the orientation
        self._stepped = 0  # value of ``answers`` at the last position step
        self._stepped_rotation = 0  # the same for the orientation
        self._mean = _MeanError()  # position errors since the previous step, m
        self._rotation_mean = _MeanError()  # rotation errors since the previous step, rad
        self._prev_target = None  # (target, time s, stamped) of the previous target (feed-forward)
        self._stamps: list[float] = []  # stamps (s) of answered stamped targets, in order (against the path)
        self._stamped: list[np.ndarray] = []  # those targets (uncorrected), m
        self._hold: _Hold | None = None  # the hold whose samples are coming in (against the path)
        self.beta = 0.0  # running estimate of the plant's motion within a hold (0 staircase, 1 path)
        self._last_sampled = None  # time the last sample against the path was received, s

    # ------------------------------------------------------------------------------ settings
    def configure(self, settings: CorrectionSettings) -> None:
        """New settings: reset on a new feedback_enabled / integral_gain, re-clamp to new limits."""
        old, self.settings = self.settings, settings
        if (old.feedback_enabled, old.integral_gain) != (settings.feedback_enabled, settings.integral_gain):
            self.reset()
        lim = settings.integral_limit
        self.correction = np.clip(self.correction, -lim, lim)
        lim = settings.orientation_integral_limit
        self.rotation_correction = np.clip(self.rotation_correction, -lim, lim)

    def reset(self) -> None:
        """Forget both corrections, the step clocks and the errors since the last steps (the pairing
        history stays)."""
        self.correction[:] = 0.0
        self.rotation_correction[:] = 0.0
        self._last_step = None
        self._last_rotation_step = None
        self._mean.clear()
        self._rotation_mean.clear()
        self._hold = None

    # ------------------------------------------------------------------------------- targets
    def lead(self, target: np.ndarray, t: float, stamped: bool) -> np.ndarray:
        """Velocity feed-forward of ``target`` (m) at time ``t`` (s: its stamp if ``stamped``, else its
        arrival); remembers it as the previous target."""
        prev, self._prev_target = self._prev_target, (target, t, stamped)
        s = self.settings
        if s.feedforward_time <= 0 or prev is None or prev[2] != stamped:
            return target
        dt = t - prev[1]
        if not 0 < dt <= s.feedback_timeout:
            return target
        lim = s.integral_limit
        return target + np.clip(s.feedforward_time * (target - prev[0]) / dt, -lim, lim)

    def correct(self, target: np.ndarray, t: float, stamped: bool, orientation=None) -> Corrected:
        """The target (m) and orientation to send to the inverse: led (:meth:`lead`), plus the corrections
        while feedback is on."""
        led = self.lead(target, t, stamped)
        if not self.settings.feedback_enabled:
            return Corrected(led, orientation, None)
        if orientation is not None and np.any(self.rotation_correction):
            orientation = Rotation.from_rotvec(self.rotation_correction).as_matrix() @ orientation
        return Corrected(led + self.correction, orientation, led)

    def answered(
        self, target: np.ndarray, key: Hashable = None, orientation=None, stamp_s: float | None = None
    ) -> None:
        """``target`` (uncorrected, m; with its ``orientation``, or None) was answered; measurements
        carrying ``key`` (its stamp; None: none will) pair with it, samples against the path by its stamp
        ``stamp_s`` (s, the targets' clock; None: unstamped). A stamp not after the previous one restarts
        the history of stamps (a new clock)."""
        self.last_target, self.last_rotation = target, orientation
        self.answers += 1
        if key is not None:
            self._answered[key] = target
            if len(self._answered) > PAIRING_HISTORY:
                self._answered.popitem(last=False)
        if stamp_s is not None:
            if self._stamps and stamp_s <= self._stamps[-1]:
                self._stamps.clear()
                self._stamped.clear()
                self._hold = None
            self._stamps.append(float(stamp_s))
            self._stamped.append(target)
            if len(self._stamps) > 2 * PAIRING_HISTORY:
                del self._stamps[:PAIRING_HISTORY], self._stamped[:PAIRING_HISTORY]

    def unreachable(self) -> bool:
        """The corrected target was unreachable: back-calculation, both corrections halved (True if there
        was a correction to halve)."""
        if not self.settings.feedback_enabled or not (
            np.any(self.correction) or np.any(self.rotation_correction)
        ):
            return False
        self.correction *= 0.5
        self.rotation_correction *= 0.5
        return True

    # -------------------------------------------------------------------------- measurements
    def paired_target(self, key: Hashable):
        """The answered target a measurement with ``key`` answers (else the latest; None before any)."""
        return self._answered.get(key, self.last_target)

    def measure(
        self,
        measured: np.ndarray,
        key: Hashable,
        now: float,
        *,
        timed_out: bool = False,
        settled: bool = True,
    ) -> Step:
        """A measured platform position (m) carrying ``key``, received at ``now`` (s)."""
        s = self.settings
        if not s.feedback_enabled:
            return Step.OFF
        if self._last_sampled is not None and now - self._last_sampled <= s.feedback_timeout:
            return Step.SUPERSEDED
        target = self.paired_target(key)
        if target is None:
            return Step.NO_TARGET
        error = target - measured
        if float(np.abs(error).max()) > s.measurement_gate:
            return Step.OUTLIER
        return self._integrate(error, now, timed_out, settled)

    def _integrate(self, error: np.ndarray, now: float, timed_out: bool, settled: bool) -> Step:
        """The position law for one accepted (gated) ``error`` (m) received at ``now`` (s)."""
        step, increment = self._step(
            self._mean, error, self._stepped, self._last_step, now, timed_out, settled
        )
        if step in _STEPS:
            self._last_step, self._stepped = now, self.answers
        if increment is not None:
            lim = self.settings.integral_limit
            self.correction = np.clip(self.correction + increment, -lim, lim)
        return step

    def measure_sampled(
        self,
        measured: np.ndarray,
        instant: float,
        now: float,
        *,
        timed_out: bool = False,
        settled: bool = True,
    ) -> Step:
        """A measured platform position (m) stamped with the ``instant`` it shows (s, the targets' clock),
        received at ``now`` (s): the law against the path (module docstring)."""
        s = self.settings
        if not s.feedback_enabled:
            return Step.OFF
        self._last_sampled = now
        i = bisect.bisect_right(self._stamps, instant) - 1
        if i < 0:
            return Step.NO_TARGET
        stamp, target = self._stamps[i], self._stamped[i]
        if float(np.abs(target - measured).max()) > s.measurement_gate:
            return Step.OUTLIER
        if timed_out or not settled:
            self._hold = None  # the plant is not tracking the answers: no evidence of its motion
        velocity = h = None  # the targets' velocity over the hold before this one, and the hold's length
        if i > 0 and 0.0 < stamp - self._stamps[i - 1] <= s.feedback_timeout:
            h = stamp - self._stamps[i - 1]
            velocity = (target - self._stamped[i - 1]) / h
        hold, age = self._hold, instant - stamp
        if hold is None or stamp > hold.stamp:  # a new hold: the one before it is complete
            beta = None if hold is None else hold.beta()
            if beta is not None:
                self.beta += BETA_WEIGHT * (beta - self.beta)
            hold = self._hold = _Hold(stamp, velocity, h)
        if stamp == hold.stamp:  # (not a late sample of an older hold)
            hold.add(age, np.asarray(measured, dtype=float))
        reference = target if velocity is None else target + self.beta * velocity * (min(age, h) - 0.5 * h)
        return self._integrate(reference - measured, now, timed_out, settled)

    def measure_orientation(
        self, R: np.ndarray, now: float, *, timed_out: bool = False, settled: bool = True
    ) -> Step:
        """A measured platform rotation (3, 3), base frame, received at ``now`` (s); integrated against the
        last answered pose target's orientation."""
        s = self.settings
        if not s.feedback_enabled:
            return Step.OFF
        if self.last_rotation is None:
            return Step.NO_TARGET
        error = Rotation.from_matrix(self.last_rotation @ R.T).as_rotvec()
        step, increment = self._step(
            self._rotation_mean,
            error,
            self._stepped_rotation,
            self._last_rotation_step,
            now,
            timed_out,
            settled,
        )
        if step in _STEPS:
            self._last_rotation_step, self._stepped_rotation = now, self.answers
        if increment is not None:
            lim = s.orientation_integral_limit
            self.rotation_correction = np.clip(self.rotation_correction + increment, -lim, lim)
        return step

    def _step(self, mean: _MeanError, error, stepped: int, prev, now: float, timed_out: bool, settled: bool):
        """The law for one accepted (gated) ``error``: (what it did, the correction's increment or None).
        ``mean`` holds the errors since the previous step (at ``prev`` s, after ``stepped`` answers)."""
        if timed_out or not settled:
            mean.clear()  # the plant is not tracking the answers: none of it is the loop's error
            return (Step.TIMED_OUT if timed_out else Step.FROZEN), None
        mean.add(error)
        if stepped == self.answers:
            return Step.REPEAT, None  # one step per answered target: no new target, no wind-up
        e_mean = mean.take()
        stale = self._stale(prev, now)
        if stale:
            return stale, None
        return Step.INTEGRATED, self._gain(now - prev) * e_mean

    def _stale(self, prev: float | None, now: float) -> Step | None:
        if prev is None:
            return Step.FIRST
        if now - prev > self.settings.feedback_timeout:
            return Step.STALE
        return None

    def _gain(self, dt: float) -> float:
        return min(self.settings.integral_gain * dt, MAX_INTEGRAL_STEP)

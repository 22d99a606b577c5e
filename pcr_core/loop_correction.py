"""The closed loop's correction of inverse targets: what inverse_node adds to a target before the inverse.

:class:`LoopCorrection` holds the law and its state, without ROS and without a clock (every time is
passed in, s, from one monotonic clock: its rules are exact under test). Positions in m and rotations
in the base frame; the contract is msgs_doc/README.md ("inverse_node", integral correction, orientation
feedback, anti-windup, velocity feed-forward):

- **Integral correction**: a measurement is paired by its key (the stamp of the target whose command
  produced it) with that target, any other key with the latest answered target; with
  ``e = target - measured``, ``correction += min(integral_gain * dt, MAX_INTEGRAL_STEP) * e`` (dt: time
  since the previous integration step), clamped per axis to ``±integral_limit`` (anti-windup,
  re-clamped when the limit changes). The target sent is ``target + correction``.
- **Gate**: a measurement more than ``measurement_gate`` (per axis) from its target is an outlier.
- **One step per answered target**, none while the loop is timed out or the command is still
  slew-limited on its way to the answer (frozen: the plant is not getting it yet), none when the
  previous step is older than ``feedback_timeout`` (timeout freeze; the target a step integrates was
  answered after the previous step, so a stale target freezes it too).
- **Back-calculation**: a corrected target that was unreachable halves both corrections.
- **Reset** when ``feedback_enabled`` or ``integral_gain`` change (the caller resets on its own
  reasons too: inverse_node on mode, model and tension bounds).
- **Orientation** (pose targets): the rotation error ``log(R_target R_measured^T)`` (rotation vector,
  rad) integrated by the same law, clamped per component to ``orientation_integral_limit``; the
  orientation sent is ``exp(rotation_correction) R_target``.
- **Velocity feed-forward** (``feedforward_time`` > 0): the target is led by
  ``feedforward_time * v``, ``v`` the finite difference of the last two targets (both stamped or both
  not; not across a gap longer than ``feedback_timeout``), the lead capped per axis at
  ``integral_limit``. Independent of ``feedback_enabled``.
"""

from __future__ import annotations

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
    REPEAT = "repeat"  # this answered target had its step already
    FROZEN = "frozen"  # the command is still slew-limited
    FIRST = "first"  # the first step starts the clock (no dt yet)
    STALE = "stale"  # the previous step is older than feedback_timeout


class Corrected(NamedTuple):
    """What goes to the inverse: the corrected target (m) and orientation (3, 3 or None), and the
    fallback when the corrected one is outside the workspace (the led target; None without feedback)."""

    target: np.ndarray
    orientation: np.ndarray | None
    fallback: np.ndarray | None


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
        self._prev_target = None  # (target, time s, stamped) of the previous target (feed-forward)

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
        """Forget both corrections and the step clocks (the pairing history stays)."""
        self.correction[:] = 0.0
        self.rotation_correction[:] = 0.0
        self._last_step = None
        self._last_rotation_step = None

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

    def answered(self, target: np.ndarray, key: Hashable = None, orientation=None) -> None:
        """``target`` (uncorrected, m; with its ``orientation``, or None) was answered; measurements
        carrying ``key`` (its stamp; None: none will) pair with it."""
        self.last_target, self.last_rotation = target, orientation
        self.answers += 1
        if key is not None:
            self._answered[key] = target
            if len(self._answered) > PAIRING_HISTORY:
                self._answered.popitem(last=False)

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
        target = self.paired_target(key)
        if target is None:
            return Step.NO_TARGET
        error = target - measured
        if float(np.abs(error).max()) > s.measurement_gate:
            return Step.OUTLIER
        blocked = self._blocked(self._stepped, timed_out, settled)
        if blocked:
            return blocked
        prev, self._last_step, self._stepped = self._last_step, now, self.answers
        stale = self._stale(prev, now)
        if stale:
            return stale
        lim = s.integral_limit
        self.correction = np.clip(self.correction + self._gain(now - prev) * error, -lim, lim)
        return Step.INTEGRATED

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
        blocked = self._blocked(self._stepped_rotation, timed_out, settled)
        if blocked:
            return blocked
        prev, self._last_rotation_step, self._stepped_rotation = self._last_rotation_step, now, self.answers
        stale = self._stale(prev, now)
        if stale:
            return stale
        error = Rotation.from_matrix(self.last_rotation @ R.T).as_rotvec()
        lim = s.orientation_integral_limit
        self.rotation_correction = np.clip(
            self.rotation_correction + self._gain(now - prev) * error, -lim, lim
        )
        return Step.INTEGRATED

    def _blocked(self, stepped: int, timed_out: bool, settled: bool) -> Step | None:
        if timed_out:
            return Step.TIMED_OUT
        if stepped == self.answers:
            return Step.REPEAT  # one step per answered target: no new target, no wind-up
        if not settled:
            return Step.FROZEN
        return None

    def _stale(self, prev: float | None, now: float) -> Step | None:
        if prev is None:
            return Step.FIRST
        if now - prev > self.settings.feedback_timeout:
            return Step.STALE
        return None

    def _gain(self, dt: float) -> float:
        return min(self.settings.integral_gain * dt, MAX_INTEGRAL_STEP)

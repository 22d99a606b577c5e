"""A plant that is not the model: the robot the controller drives, with effects its inverse ignores.

The inverse (ANN or physics) is built from one :class:`~pcr_core.closed_chain.ParallelRobot`; the
plant is another one (its own preset or configuration file), changed by the effects below, and
stepped in time (SI units, base frame; tension order as everywhere):

- ``stiffness_scale``: E multiplied (G = E / (2 (1 + nu)) follows, so both scale): one number for
  every leg, or one per leg (leg order of the robot file).
- ``gravity`` (m/s^2, 3-vector) and ``platform_mass`` (kg, platform + payload): loads the model may
  not have (``None`` keeps the robot's own values). Gravity acts on the legs too (their density).
- ``actuator_time_constant`` tau (s): each applied tension follows its command as a first-order lag,
  ``dT/dt = (T_cmd - T) / tau``, the command held constant between steps (exact discretisation,
  ``T <- T_cmd + (T - T_cmd) exp(-dt / tau)``). With tau = 0 the tension is the command.
- ``tension_bias`` (N, scalar or one per tendon, tension order): added to every applied tension (a
  miscalibrated load cell: the controller believes it commands T, the tendon carries T + bias); the
  sum is clipped to the plant robot's tension bounds.
- ``measurement_noise_std`` (m): Gaussian noise per axis on the measured position (seeded by ``seed``).
- ``measurement_delay`` (s): a measurement at time t reports the pose of the latest step at or
  before t - delay (the initial pose before that).

:meth:`Plant.step` advances to time t, applies a new command from t on and returns the measured
pose at t (the statics are solved warm-started from the previous equilibrium, a cold restart if that
fails). A measurement at the instant of a command cannot see it through a lag (tau > 0): the tensions
are continuous in time. Bad input raises :class:`~pcr_core.errors.PCRInputError` and changes nothing.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pcr_core.config import PLANT_KEYS, PRESETS, RobotConfig
from pcr_core.errors import PCRInputError


@dataclass
class Measurement:
    """What the plant reports at ``time_s`` (base frame, SI units)."""

    time_s: float
    position: np.ndarray  # (3,) measured platform position (noise included), m
    rotation: np.ndarray  # (3, 3) platform orientation at the measured instant
    true_position: np.ndarray  # (3,) the same without noise, m
    sample_time_s: float | None  # time of the step whose state is shown (<= time_s - delay); None = initial
    tag: object  # ``tag`` of the command that produced the state shown (e.g. its stamp;
    # through a lag, the one active just before sample_time_s)
    tensions: np.ndarray  # (n,) tensions the tendons carry now (lag, bias, clip applied), N
    converged: bool  # this step's statics converged (else the last equilibrium stays)
    solve_time_s: float


def _finite(name, value, lo=None, hi=None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise PCRInputError(f"{name} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
        rng = f" in [{lo}, {hi}]" if hi is not None else (f" >= {lo}" if lo is not None else "")
        raise PCRInputError(f"{name} must be a finite number{rng}, got {value!r}")
    return x


def _vector(name, value, n) -> np.ndarray:
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise PCRInputError(f"{name} must be {n} numbers, got {value!r}") from None
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise PCRInputError(f"{name} must be {n} finite numbers, got {value!r}")
    return v


def _leg_scales(value, n_legs: int) -> np.ndarray:
    """(n_legs,) stiffness scales from one number or one per leg, each in [1e-3, 1e3]."""
    if np.ndim(value) == 0:
        return np.full(n_legs, _finite("stiffness_scale", value, 1e-3, 1e3))
    v = _vector(f"stiffness_scale (one per leg, {n_legs} legs)", value, n_legs)
    for x in v:
        _finite("stiffness_scale", float(x), 1e-3, 1e3)
    return v


def _scaled_stiffness(config: RobotConfig, scales: np.ndarray) -> dict:
    """The config changes that multiply leg i's Young's modulus by ``scales[i]`` (none if all 1): the
    flat key for a flat robot scaled uniformly, else each leg's ``youngs_modulus`` entry."""
    if np.all(scales == 1.0):
        return {}
    if config.legs is None and np.all(scales == scales[0]):
        return {"youngs_modulus": config.youngs_modulus * float(scales[0])}
    raw = config.legs
    if raw is None:
        raw = tuple({"base_angle_deg": float(a)} for a in config.leg_angles_deg)
    legs = tuple(
        dict(leg, youngs_modulus=spec.youngs_modulus * float(k))
        for leg, spec, k in zip(raw, config.leg_specs(), scales)
    )
    return {"legs": legs}


def _robot_config(robot) -> RobotConfig:
    from pcr_core.closed_chain import ParallelRobot

    if isinstance(robot, ParallelRobot):
        return dataclasses.replace(robot.config)
    if isinstance(robot, RobotConfig):
        return dataclasses.replace(robot)
    if isinstance(robot, dict):
        return RobotConfig.from_dict(robot)
    if isinstance(robot, (str, Path)):
        if str(robot) in PRESETS:
            return RobotConfig.from_preset(str(robot))
        return RobotConfig.from_file(robot)
    raise PCRInputError(
        f"robot must be a preset {PRESETS}, a configuration file, a mapping, a RobotConfig "
        f"or a ParallelRobot; got {type(robot).__name__}"
    )


class Plant:
    """The simulated robot under control (see the module docstring for every effect)."""

    def __init__(
        self,
        robot="accurate",
        stiffness_scale: float = 1.0,
        gravity=None,
        platform_mass=None,
        actuator_time_constant: float = 0.0,
        tension_bias=0.0,
        measurement_noise_std: float = 0.0,
        measurement_delay: float = 0.0,
        seed: int = 0,
    ):
        from pcr_core.closed_chain import ParallelRobot

        config = _robot_config(robot)
        scales = _leg_scales(stiffness_scale, config.n_legs)
        #: float (every leg) or tuple of per-leg floats
        self.stiffness_scale = float(scales[0]) if np.all(scales == scales[0]) else tuple(scales.tolist())
        changes = _scaled_stiffness(config, scales)
        if gravity is not None:
            changes["gravity"] = tuple(_vector("gravity (m/s^2)", gravity, 3))
        if platform_mass is not None:
            changes["platform_mass"] = _finite("platform_mass (kg)", platform_mass, 0.0)
        if changes:
            config = dataclasses.replace(config, **changes)  # validates
        self.robot = robot if isinstance(robot, ParallelRobot) and not changes else ParallelRobot(config)
        self.actuator_time_constant = _finite("actuator_time_constant (s)", actuator_time_constant, 0.0, 60.0)
        self.measurement_noise_std = _finite("measurement_noise_std (m)", measurement_noise_std, 0.0, 0.1)
        self.measurement_delay = _finite("measurement_delay (s)", measurement_delay, 0.0, 60.0)
        self.lo, self.hi = (np.asarray(b, float) for b in self.robot.tension_bounds)
        n = self.robot.n_tensions
        bias = (
            np.full(n, _finite("tension_bias (N)", tension_bias))
            if np.ndim(tension_bias) == 0
            else _vector("tension_bias (N)", tension_bias, n)
        )
        if np.any(np.abs(bias) > self.hi - self.lo):
            raise PCRInputError(
                f"tension_bias must not exceed the tension range ({(self.hi - self.lo).min():g} N) "
                f"in magnitude, got {bias.tolist()}"
            )
        self.tension_bias = bias
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise PCRInputError(f"seed must be an integer >= 0, got {seed!r}")
        self.seed = int(seed)
        self.reset()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_file(cls, path, **overrides) -> "Plant":
        """Plant from a plant file (see :func:`read_plant_file`); ``overrides`` (keyword arguments of
        the constructor) win over the file."""
        robot, kwargs = read_plant_file(path)
        kwargs.update(overrides)
        return cls(robot, **kwargs)

    def to_dict(self) -> dict:
        """Every plant parameter (JSON-ready); ``robot`` is the plant robot's full configuration."""
        return {
            "robot": self.robot.config.to_dict(),
            "robot_fingerprint": self.robot.fingerprint(),
            "stiffness_scale": self.stiffness_scale,
            "gravity": list(self.robot.config.gravity),
            "platform_mass": self.robot.config.platform_mass,
            "actuator_time_constant": self.actuator_time_constant,
            "tension_bias": self.tension_bias.tolist(),
            "measurement_noise_std": self.measurement_noise_std,
            "measurement_delay": self.measurement_delay,
            "seed": self.seed,
        }

    @property
    def has_dynamics(self) -> bool:
        """True if the pose changes between commands (a lag or a delay): step it on a clock too."""
        return self.actuator_time_constant > 0 or self.measurement_delay > 0

    # ------------------------------------------------------------------ state
    def reset(self, tensions=None) -> None:
        """Back to rest: commanded and applied tensions = ``tensions`` (default the lower bound), no
        history, the noise generator re-seeded."""
        T = self.lo.copy() if tensions is None else self.robot.check_tensions(tensions)
        self.commanded = T.copy()
        self._lagged = T.copy()
        self.tensions = self._carried(T)
        self.equilibrium = self.robot.solve(self.tensions)
        if not self.equilibrium.converged:
            self.equilibrium = self.robot.solve(self.tensions)
        self.time_s = None
        self._tag = None
        self._history = deque()  # (t, position, rotation, tag), oldest first
        self._initial = (self.equilibrium.position.copy(), self.equilibrium.rotation.copy())
        self.rng = np.random.default_rng(self.seed)

    def _carried(self, lagged: np.ndarray) -> np.ndarray:
        return np.clip(lagged + self.tension_bias, self.lo, self.hi)

    def step(self, t: float, commanded_tensions=None, tag=None) -> Measurement:
        """Advance to time ``t`` (s, non-decreasing) under the held command, then command
        ``commanded_tensions`` (n,) N from ``t`` on (None keeps the held one); returns the measurement
        at ``t``. ``tag`` travels with the command (e.g. its stamp) and comes back with the
        measurement that shows it."""
        t = _finite("t (s)", t)
        if self.time_s is not None and t < self.time_s:
            raise PCRInputError(f"plant time must not go back: {t} s < {self.time_s} s")
        T_cmd = None if commanded_tensions is None else self.robot.check_tensions(commanded_tensions)
        tau = self.actuator_time_constant
        lagged = self._lagged
        if tau > 0 and self.time_s is not None:
            lagged = self.commanded + (lagged - self.commanded) * math.exp(-(t - self.time_s) / tau)
        shown_now = self._tag  # through a lag the state at t is still the previous command's
        if T_cmd is not None:
            self.commanded = T_cmd
            self._tag = tag
            if tau == 0:
                lagged = T_cmd
                shown_now = tag
        self._lagged = lagged
        self.time_s = t
        self.tensions = carried = self._carried(lagged)
        eq, elapsed = self._solve(carried)
        converged = eq is not None
        if converged:
            self.equilibrium = eq
        self._history.append((t, self.equilibrium.position, self.equilibrium.rotation, shown_now))
        sample_t, position, rotation, shown_tag = self._sample(t - self.measurement_delay)
        measured = position
        if self.measurement_noise_std > 0:
            measured = position + self.rng.normal(0.0, self.measurement_noise_std, 3)
        return Measurement(
            t, measured, rotation, position, sample_t, shown_tag, carried.copy(), converged, elapsed
        )

    def _solve(self, T: np.ndarray):
        eq = self.robot.solve(T, guess=self.equilibrium)
        elapsed = eq.solve_time_s
        if not eq.converged:
            eq = self.robot.solve(T)  # cold restart from the straight robot
            elapsed += eq.solve_time_s
        ok = eq.converged and np.all(np.isfinite(eq.position))
        return (eq if ok else None), elapsed

    def _sample(self, t_seen: float):
        """The latest history entry at or before ``t_seen`` (older entries are dropped)."""
        h = self._history
        while len(h) > 1 and h[1][0] <= t_seen:
            h.popleft()
        if h[0][0] <= t_seen:
            t, p, R, tag = h[0]
            return t, p, R, tag
        return None, self._initial[0], self._initial[1], None


def read_plant_file(path) -> tuple[RobotConfig, dict]:
    """(robot configuration, constructor keyword arguments) of a YAML/JSON plant file: ``robot`` (a
    preset, a robot file relative to this one, or a mapping of robot parameters; default accurate),
    the keys of :data:`PLANT_KEYS`, and any other robot parameter (applied to that robot). A plain
    robot file is a plant without effects. PCRInputError on anything else."""
    from pcr_core.io import read_mapping_file

    path = Path(path)
    data = read_mapping_file(path, "plant file")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise PCRInputError(f"plant file {path} must be a mapping of parameter names to values")
    data = dict(data)
    kwargs = {k: data.pop(k) for k in PLANT_KEYS if k in data}
    if "robot" not in data:  # the robot's parameters themselves (a robot file; its ``preset`` the base)
        return (RobotConfig.from_dict(data) if data else RobotConfig.from_preset("accurate")), kwargs
    robot = data.pop("robot")
    if isinstance(robot, str) and robot not in PRESETS:
        robot = path.parent / robot
    config = _robot_config(robot)
    if data:  # robot parameters at the top level override the named robot's
        merged = config.to_dict()
        merged.update(data)
        merged.pop("name", None)
        config = RobotConfig.from_dict(merged)
    return config, kwargs

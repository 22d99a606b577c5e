"""Robot parameters (SI units), presets and configuration files.

Base frame: z up, origin at the centre of the base. Leg i stands at base angle ``phi_i`` (deg) on a
circle of ``base_radius``; its rest frame has body z = world +z and body x radially outward.
The platform frame's origin is the platform centre; attachment i lies at ``platform_radius`` and
the same angle ``phi_i``. Tension order: :mod:`pcr_core.tensions` (leg-major, ``TENSION_NAMES``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field

from pcr_core.errors import PCRInputError
from pcr_core.io import read_mapping_file
from pcr_core.strain_basis import STRAIN_MODES
from pcr_core.tensions import N_LEGS, TENDONS_PER_LEG

#: the paper's discretisation (its Table II): order-0 bend x, bend y and elongation, 5 Gauss points
PAPER_ORDERS = {"bend_x": 0, "bend_y": 0, "elongation": 0}
#: all six modes; orders chosen by the convergence study in docs/model.md (platform position
#: converged to < 0.01 mm over the workspace)
ACCURATE_ORDERS = {"bend_x": 1, "bend_y": 1, "torsion": 1, "shear_x": 1, "shear_y": 1, "elongation": 1}


_VECTORS = ("leg_angles_deg", "tendon_angles_deg", "gravity", "external_force", "external_moment")


def _number(key, value, integer=False):
    """A finite number from a config value (numeric strings such as YAML's '1e6' accepted)."""
    if isinstance(value, bool) or value is None or isinstance(value, (list, dict, tuple)):
        raise PCRInputError(f"{key} must be a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise PCRInputError(f"{key} must be a number, got {value!r}") from None
    if not math.isfinite(x):
        raise PCRInputError(f"{key} must be finite, got {value!r}")
    if integer:
        if x != int(x):
            raise PCRInputError(f"{key} must be an integer, got {value!r}")
        return int(x)
    return x


def _coerce(key, value):
    """Type-check and convert one configuration entry (raises PCRInputError)."""
    if key == "name":
        return str(value)
    if key in _VECTORS:
        if not isinstance(value, (list, tuple)):
            raise PCRInputError(f"{key} must be a list of 3 numbers, got {value!r}")
        return tuple(_number(key, v) for v in value)
    if key == "orders":
        if not isinstance(value, dict):
            raise PCRInputError(f"orders must map strain modes {STRAIN_MODES} to integers, got {value!r}")
        return {str(m): _number(f"orders.{m}", o, integer=True) for m, o in value.items()}
    if key == "n_gauss":
        return _number(key, value, integer=True)
    return _number(key, value)


@dataclass
class RobotConfig:
    """All parameters of the three-leg tendon-driven PCR. Every field has the paper's default."""

    name: str = "accurate"
    # legs (SoRoSim defaults, Table I of the paper)
    leg_length: float = 0.3  # m
    rod_radius: float = 0.03  # m, solid circular section
    youngs_modulus: float = 1e6  # Pa
    poisson_ratio: float = 0.5  # G = E / (2 (1 + nu))
    density: float = 1000.0  # kg/m^3 (only with gravity)
    # geometry
    base_radius: float = 0.1  # m, leg base circle
    platform_radius: float = 0.1  # m, attachment circle in the platform frame
    leg_angles_deg: tuple = (0.0, 120.0, 240.0)
    # tendons: straight, parallel to the centreline, terminating at the tip
    tendon_offset: float = 0.02  # m
    tendon_angles_deg: tuple = (0.0, 120.0, 240.0)  # from body x about body z
    tension_min: float = 0.0  # N
    tension_max: float = 20.0  # N
    # loads (off by default)
    gravity: tuple = (0.0, 0.0, 0.0)  # m/s^2, base frame, e.g. (0, 0, -9.81)
    platform_mass: float = 0.0  # kg
    external_force: tuple = (0.0, 0.0, 0.0)  # N, on the platform centre, base frame
    external_moment: tuple = (0.0, 0.0, 0.0)  # N m, about the platform centre, base frame
    # discretisation
    orders: dict = field(default_factory=lambda: dict(ACCURATE_ORDERS))
    n_gauss: int = 5

    def __post_init__(self):
        self.validate()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_preset(cls, name: str = "accurate") -> "RobotConfig":
        presets = {
            "accurate": dict(name="accurate", orders=dict(ACCURATE_ORDERS), n_gauss=5),
            "paper": dict(name="paper", orders=dict(PAPER_ORDERS), n_gauss=5),
        }
        if name not in presets:
            raise PCRInputError(f"unknown preset {name!r}; choose one of {sorted(presets)}")
        return cls(**presets[name])

    @classmethod
    def from_dict(cls, data: dict) -> "RobotConfig":
        """Build from a mapping; a ``preset`` key selects the starting preset (default accurate)."""
        if not isinstance(data, dict):
            raise PCRInputError("a robot configuration must be a mapping of parameter names to values")
        data = dict(data)
        base = cls.from_preset(data.pop("preset", "accurate"))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise PCRInputError(f"unknown robot parameters {unknown}; known: {sorted(known)}")
        values = dataclasses.asdict(base)
        values.update({key: _coerce(key, value) for key, value in data.items()})
        return cls(**values)

    @classmethod
    def from_file(cls, path) -> "RobotConfig":
        """Load a YAML (.yaml/.yml) or JSON file of parameters (any non-empty subset; the rest default).

        An empty file is refused: it is almost always a mistake, and silently running the default
        robot in its place would hide it (use the ``accurate`` preset for the defaults)."""
        data = read_mapping_file(path, "robot configuration")
        if not data:
            raise PCRInputError(
                f"robot configuration {path} is empty: give at least one parameter "
                "(for the default robot use the preset 'accurate')"
            )
        return cls.from_dict(data)

    # ------------------------------------------------------------------ checks / export
    def validate(self) -> None:
        positive = ("leg_length", "rod_radius", "youngs_modulus", "density", "base_radius", "platform_radius")
        for key in positive:
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise PCRInputError(f"{key} must be a positive finite number, got {value!r}")
        if not -1.0 < self.poisson_ratio <= 0.5:
            raise PCRInputError(f"poisson_ratio must be in (-1, 0.5], got {self.poisson_ratio}")
        if not 0 <= self.tendon_offset < self.rod_radius:
            raise PCRInputError("tendon_offset must be in [0, rod_radius)")
        if len(self.leg_angles_deg) != N_LEGS or len(self.tendon_angles_deg) != TENDONS_PER_LEG:
            raise PCRInputError(f"the robot has {N_LEGS} legs with {TENDONS_PER_LEG} tendons each")
        if not (
            math.isfinite(self.tension_min)
            and math.isfinite(self.tension_max)
            and 0 <= self.tension_min < self.tension_max
        ):
            raise PCRInputError(
                "tension bounds must satisfy 0 <= tension_min < tension_max (tendons only pull)"
            )
        for key in ("gravity", "external_force", "external_moment"):
            vec = getattr(self, key)
            if len(vec) != 3 or not all(math.isfinite(v) for v in vec):
                raise PCRInputError(f"{key} must be 3 finite numbers")
        if not math.isfinite(self.platform_mass) or self.platform_mass < 0:
            raise PCRInputError("platform_mass must be >= 0")
        unknown = set(self.orders) - set(STRAIN_MODES)
        if unknown or any(int(v) < -1 for v in self.orders.values()):
            raise PCRInputError(f"orders must map modes {STRAIN_MODES} to integers >= -1, got {self.orders}")
        if sum(int(v) + 1 for v in self.orders.values() if int(v) >= 0) == 0:
            raise PCRInputError("at least one strain mode must be enabled")
        if int(self.n_gauss) < 1:
            raise PCRInputError("n_gauss must be >= 1")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for key, value in d.items():
            if isinstance(value, tuple):
                d[key] = list(value)
        d["orders"] = {m: int(self.orders[m]) for m in STRAIN_MODES if m in self.orders}
        return d

    def fingerprint(self) -> str:
        """SHA-256 of every parameter that changes the physics or its discretisation."""
        d = self.to_dict()
        d.pop("name")
        d["orders"] = {m: int(self.orders.get(m, -1)) for m in STRAIN_MODES}
        canon = json.dumps(d, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(canon.encode()).hexdigest()

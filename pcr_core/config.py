"""Robot parameters (SI units), presets and configuration files (the robot file).

Base frame: z up, origin at the centre of the base. Leg i stands at base angle ``phi_i`` (deg) on a
circle of ``base_radius``; its rest frame has body z = world +z and body x radially outward.
The platform frame's origin is the platform centre; attachment i lies at ``platform_radius`` and
the angle ``platform_angle_deg`` (default ``phi_i``). Tension order: leg-major, then each leg's
tendon list (``RobotConfig.tension_names``).

The flat keys describe the paper's family (identical legs, straight tendons, spherical joints); the
optional ``legs`` list (one mapping per leg, each key defaulting to the flat one; a leg's optional
``tendons`` list of mappings) describes any robot; :meth:`RobotConfig.leg_specs` resolves both
into frozen :class:`LegSpec` / :class:`TendonSpec` records, which is what the physics reads.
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

#: the paper's discretisation (its Table II): order-0 bend x, bend y and elongation, 5 Gauss points
PAPER_ORDERS = {"bend_x": 0, "bend_y": 0, "elongation": 0}
#: all six modes; orders chosen by the convergence study in docs/model.md (platform position
#: converged to < 0.01 mm over the workspace)
ACCURATE_ORDERS = {"bend_x": 1, "bend_y": 1, "torsion": 1, "shear_x": 1, "shear_y": 1, "elongation": 1}


_VECTORS = ("leg_angles_deg", "tendon_angles_deg", "gravity", "external_force", "external_moment")

#: platform joints: spherical (tip position tied to the platform, moment free) | fixed (tip frame
#: clamped to the platform in the leg's rest orientation)
PLATFORM_JOINTS = ("spherical", "fixed")

#: keys of one ``legs`` entry (each defaults to the flat key of the same meaning)
LEG_KEYS = (
    "base_angle_deg",
    "base_radius",
    "platform_angle_deg",
    "platform_radius",
    "length",
    "rod_radius",
    "youngs_modulus",
    "poisson_ratio",
    "density",
    "spacer_radius",
    "tendons",
)
#: keys of one ``tendons`` entry of a leg
TENDON_KEYS = (
    "angle_deg",
    "offset",
    "tip_offset",
    "helix_turns",
    "name",
    "tension_min",
    "tension_max",
    "tension_bias",
    "tension_gain",
)
#: per-tendon tension model: applied tension (N) = tension_gain * command + tension_bias
TENSION_BIAS_DEFAULT, TENSION_GAIN_DEFAULT = 0.0, 1.0


@dataclass(frozen=True)
class TendonSpec:
    """One resolved tendon (leg body frame, m, rad via ``angle_deg``, N).

    Path in the cross-section: radius ``rho(s) = offset + (tip_offset - offset) s / L`` at angle
    ``psi(s) = angle_deg * pi / 180 + 2 pi helix_turns s / L`` from body x about body z. The tension
    the tendon applies is ``tension_gain * command + tension_bias``; ``tension_min`` /
    ``tension_max`` bound the command."""

    name: str
    angle_deg: float
    offset: float
    tip_offset: float
    helix_turns: float
    tension_min: float
    tension_max: float
    tension_bias: float
    tension_gain: float

    @property
    def straight(self) -> bool:
        """Parallel to the centreline at a constant offset (the kernel's straight routing)."""
        return self.tip_offset == self.offset and self.helix_turns == 0.0


@dataclass(frozen=True)
class LegSpec:
    """One resolved leg: base at ``base_radius`` (cos, sin, 0) of ``base_angle_deg`` (base frame,
    body x radially outward, body z = +z), attachment at ``platform_radius`` (cos, sin, 0) of
    ``platform_angle_deg`` (platform frame); solid circular rod (m, Pa, kg/m^3); its tendons.
    ``spacer_radius`` (m, 0 = none): tendons held outside the rod by spacer disks of this radius (their
    mass and stiffness are not modelled); tendon offsets must stay below max(rod_radius, spacer_radius)."""

    base_angle_deg: float
    base_radius: float
    platform_angle_deg: float
    platform_radius: float
    length: float
    rod_radius: float
    youngs_modulus: float
    poisson_ratio: float
    density: float
    tendons: tuple
    spacer_radius: float = 0.0

    def physics(self) -> dict:
        """The leg's physical parameters (names excluded), for fingerprints and comparisons."""
        d = dataclasses.asdict(self)
        d["tendons"] = [{k: v for k, v in t.items() if k != "name"} for t in d["tendons"]]
        return d


def _entry(where, value, keys):
    if not isinstance(value, dict):
        raise PCRInputError(f"{where} must be a mapping of {list(keys)}, got {value!r}")
    unknown = sorted(set(map(str, value)) - set(keys))
    if unknown:
        raise PCRInputError(f"unknown keys {unknown} in {where}; known: {list(keys)}")
    return {str(k): v for k, v in value.items()}


def _coerce_legs(value):
    """The ``legs`` list, type-checked: a tuple of mappings with numbers (tendons: tuple of mappings)."""
    if not isinstance(value, (list, tuple)) or not value:
        raise PCRInputError(f"legs must be a non-empty list of mappings (one per leg), got {value!r}")
    legs = []
    for i, raw in enumerate(value):
        leg = _entry(f"legs[{i}]", raw, LEG_KEYS)
        out = {}
        for key, v in leg.items():
            if key != "tendons":
                out[key] = _number(f"legs[{i}].{key}", v)
                continue
            if not isinstance(v, (list, tuple)):
                raise PCRInputError(f"legs[{i}].tendons must be a list of mappings, got {v!r}")
            tendons = []
            for k, traw in enumerate(v):
                t = _entry(f"legs[{i}].tendons[{k}]", traw, TENDON_KEYS)
                tendons.append(
                    {
                        tk: (str(tv) if tk == "name" else _number(f"legs[{i}].tendons[{k}].{tk}", tv))
                        for tk, tv in t.items()
                    }
                )
            out["tendons"] = tuple(tendons)
        legs.append(out)
    return tuple(legs)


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
    if key == "legs":
        return None if value is None else _coerce_legs(value)
    if key == "platform_joint":
        if value not in PLATFORM_JOINTS:
            raise PCRInputError(f"platform_joint must be one of {list(PLATFORM_JOINTS)}, got {value!r}")
        return str(value)
    if key == "platform":
        if not isinstance(value, bool):
            raise PCRInputError(f"platform must be true or false, got {value!r}")
        return value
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
    """All parameters of a tendon-driven parallel (or single) continuum robot. Every field has the
    paper's default; the flat keys are the defaults of every ``legs`` entry."""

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
    # the general robot (module docstring); None: the flat keys' legs
    legs: tuple = None
    platform_joint: str = "spherical"
    platform: bool = True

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
        """Raise PCRInputError (one line naming the key) unless this is a valid robot."""
        positive = ("leg_length", "rod_radius", "youngs_modulus", "density")
        for key in positive:
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise PCRInputError(f"{key} must be a positive finite number, got {value!r}")
        for key in ("base_radius", "platform_radius"):
            value = getattr(self, key)
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise PCRInputError(f"{key} must be a finite number >= 0, got {value!r}")
        if not -1.0 < self.poisson_ratio <= 0.5:
            raise PCRInputError(f"poisson_ratio must be in (-1, 0.5], got {self.poisson_ratio}")
        if not (math.isfinite(self.tendon_offset) and self.tendon_offset >= 0):
            raise PCRInputError(f"tendon_offset must be a finite number >= 0, got {self.tendon_offset}")
        if self.legs is None and len(self.leg_angles_deg) < 1:
            raise PCRInputError("leg_angles_deg must list at least one leg")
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
        if self.platform_joint not in PLATFORM_JOINTS:
            raise PCRInputError(f"platform_joint must be one of {list(PLATFORM_JOINTS)}")
        if not isinstance(self.platform, bool):
            raise PCRInputError("platform must be true or false")
        self._check_legs(self.leg_specs())

    def _check_legs(self, legs) -> None:
        for i, leg in enumerate(legs):
            where = f"legs[{i}]" if self.legs is not None else "the flat leg keys"
            for key in ("length", "rod_radius", "youngs_modulus", "density"):
                if getattr(leg, key) <= 0:
                    raise PCRInputError(f"{where}: {key} must be > 0, got {getattr(leg, key)}")
            for key in ("base_radius", "platform_radius"):
                if getattr(leg, key) < 0:
                    raise PCRInputError(f"{where}: {key} must be >= 0, got {getattr(leg, key)}")
            if not -1.0 < leg.poisson_ratio <= 0.5:
                raise PCRInputError(f"{where}: poisson_ratio must be in (-1, 0.5], got {leg.poisson_ratio}")
            if not leg.spacer_radius >= 0:
                raise PCRInputError(f"{where}: spacer_radius must be >= 0, got {leg.spacer_radius}")
            reach = max(leg.rod_radius, leg.spacer_radius)
            bound = (
                f"rod_radius {leg.rod_radius} m"
                if reach == leg.rod_radius
                else f"spacer_radius {leg.spacer_radius} m"
            )
            for k, t in enumerate(leg.tendons):
                tw = f"{where} tendon {k} ({t.name})"
                # rho is linear in s, so its extremes are the two ends
                if not (0 <= t.offset < reach and 0 <= t.tip_offset < reach):
                    raise PCRInputError(
                        f"{tw}: offset {t.offset} m and tip_offset {t.tip_offset} m must lie in "
                        f"[0, {bound}) along the whole leg (tendons outside the rod: set the leg's "
                        "spacer_radius)"
                    )
                if not 0 <= t.tension_min < t.tension_max:
                    raise PCRInputError(
                        f"{tw}: tension bounds must satisfy 0 <= tension_min < tension_max (tendons only "
                        f"pull), got [{t.tension_min}, {t.tension_max}] N"
                    )
                if not t.tension_gain > 0:
                    raise PCRInputError(f"{tw}: tension_gain must be > 0, got {t.tension_gain}")
        names = self.tension_names
        if len(names) == 0:
            raise PCRInputError("the robot has no tendons: give at least one (tendons or tendon_angles_deg)")
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise PCRInputError(f"tendon names must be unique, repeated: {dup}")
        n = len(legs)
        if not self.platform:
            if n != 1:
                raise PCRInputError(
                    f"platform: false is a single continuum robot: give exactly one leg, got {n}"
                )
            return
        if self.platform_joint == "spherical" and n < 3:
            raise PCRInputError(
                f"spherical platform joints need at least 3 legs to hold the platform, got {n} "
                "(use platform_joint: fixed, or platform: false for one leg)"
            )
        base = [_circle(leg.base_radius, leg.base_angle_deg) for leg in legs]
        tip = [_circle(leg.platform_radius, leg.platform_angle_deg) for leg in legs]
        for i in range(n):
            for j in range(i):
                for what, pts in (("bases", base), ("platform attachments", tip)):
                    if math.dist(pts[i], pts[j]) < 1e-9:
                        raise PCRInputError(f"legs {j} and {i} coincide: their {what} are at the same point")

    # ------------------------------------------------------------------ the resolved robot
    def leg_specs(self) -> tuple:
        """The resolved legs (tuple of :class:`LegSpec`), every missing key taken from the flat ones:
        base angle 360 i / n deg, platform angle = the leg's base angle, tendons from
        ``tendon_angles_deg`` / ``tendon_offset`` / the flat tension bounds, names ``leg{i}_t{k}``."""
        raw = self.legs
        if raw is None:
            raw = tuple({"base_angle_deg": float(a)} for a in self.leg_angles_deg)
        n = len(raw)
        legs = []
        for i, leg in enumerate(raw):
            base_angle = float(leg.get("base_angle_deg", 360.0 * i / n))
            tendons = leg.get("tendons")
            if tendons is None:
                tendons = tuple({"angle_deg": float(a)} for a in self.tendon_angles_deg)
            specs = []
            for k, t in enumerate(tendons):
                offset = float(t.get("offset", self.tendon_offset))
                specs.append(
                    TendonSpec(
                        name=str(t.get("name", f"leg{i}_t{k}")),
                        angle_deg=float(t.get("angle_deg", 0.0)),
                        offset=offset,
                        tip_offset=float(t.get("tip_offset", offset)),
                        helix_turns=float(t.get("helix_turns", 0.0)),
                        tension_min=float(t.get("tension_min", self.tension_min)),
                        tension_max=float(t.get("tension_max", self.tension_max)),
                        tension_bias=float(t.get("tension_bias", TENSION_BIAS_DEFAULT)),
                        tension_gain=float(t.get("tension_gain", TENSION_GAIN_DEFAULT)),
                    )
                )
            legs.append(
                LegSpec(
                    base_angle_deg=base_angle,
                    base_radius=float(leg.get("base_radius", self.base_radius)),
                    platform_angle_deg=float(leg.get("platform_angle_deg", base_angle)),
                    platform_radius=float(leg.get("platform_radius", self.platform_radius)),
                    length=float(leg.get("length", self.leg_length)),
                    rod_radius=float(leg.get("rod_radius", self.rod_radius)),
                    youngs_modulus=float(leg.get("youngs_modulus", self.youngs_modulus)),
                    poisson_ratio=float(leg.get("poisson_ratio", self.poisson_ratio)),
                    density=float(leg.get("density", self.density)),
                    tendons=tuple(specs),
                    spacer_radius=float(leg.get("spacer_radius", 0.0)),
                )
            )
        return tuple(legs)

    @property
    def n_legs(self) -> int:
        return len(self.legs) if self.legs is not None else len(self.leg_angles_deg)

    @property
    def tendon_specs(self) -> tuple:
        """Every tendon (TendonSpec) in tension order (leg-major, then each leg's list)."""
        return tuple(t for leg in self.leg_specs() for t in leg.tendons)

    @property
    def tension_names(self) -> tuple:
        """Names of the tension vector's entries, in order (JointState names)."""
        return tuple(t.name for t in self.tendon_specs)

    @property
    def n_tensions(self) -> int:
        return len(self.tendon_specs)

    def to_dict(self) -> dict:
        """The parameters as plain data (``from_dict`` takes it back); the general keys only where
        they differ from their defaults, so every flat robot's dict is what it always was."""
        d = dataclasses.asdict(self)
        for key, value in d.items():
            if isinstance(value, tuple):
                d[key] = list(value)
        d["orders"] = {m: int(self.orders[m]) for m in STRAIN_MODES if m in self.orders}
        if self.legs is None:
            d.pop("legs")
        else:
            d["legs"] = [
                {k: ([dict(t) for t in v] if k == "tendons" else v) for k, v in leg.items()}
                for leg in self.legs
            ]
        if self.platform_joint == "spherical":
            d.pop("platform_joint")
        if self.platform:
            d.pop("platform")
        return d

    def fingerprint(self) -> str:
        """SHA-256 of every parameter that changes the physics or its discretisation.

        The general keys enter only where they change the robot: ``legs`` only if the resolved legs
        differ from those of the flat keys alone (names excluded), the joint and ``platform`` only if
        not the defaults, so every flat robot keeps the fingerprint it always had."""
        d = self.to_dict()
        d.pop("name")
        d["orders"] = {m: int(self.orders.get(m, -1)) for m in STRAIN_MODES}
        if "legs" in d:
            try:
                flat = dataclasses.replace(self, legs=None)
                same = [leg.physics() for leg in flat.leg_specs()] == [
                    leg.physics() for leg in self.leg_specs()
                ]
            except PCRInputError:
                same = False
            d["legs"] = None if same else [leg.physics() for leg in self.leg_specs()]
            if same:
                d.pop("legs")
        canon = json.dumps(d, sort_keys=True, separators=(",", ":"), default=float)
        return hashlib.sha256(canon.encode()).hexdigest()


def _circle(radius: float, angle_deg: float) -> tuple:
    a = math.radians(angle_deg)
    return (radius * math.cos(a), radius * math.sin(a), 0.0)


# ---------------------------------------------------------------------- robot specs (one resolver)
#: robot presets (:meth:`RobotConfig.from_preset`)
PRESETS = ("accurate", "paper")
#: keys of a plant file (:mod:`pcr_core.plant`) besides ``robot``; any other key is a robot parameter
PLANT_KEYS = (
    "stiffness_scale",
    "gravity",
    "platform_mass",
    "actuator_time_constant",
    "tension_bias",
    "measurement_noise_std",
    "measurement_delay",
    "seed",
)
_ROBOT_FIELDS = frozenset(f.name for f in dataclasses.fields(RobotConfig)) | {"preset"}
#: keys that make a mapping a plant file: ``robot`` and the plant keys that are no robot parameter
_PLANT_MARKERS = frozenset({"robot"} | (set(PLANT_KEYS) - _ROBOT_FIELDS))


@dataclass(frozen=True)
class RobotSpec:
    """A resolved robot spec: the robot's configuration, the plant effects a plant file adds
    (:class:`pcr_core.plant.Plant` keyword arguments; ``{}`` for anything else), what it was
    (``kind``: preset | robot file | plant file | mapping | robot), where from (``source``: the preset
    name or the file path) and, for a file, its text (recorded in datasets and models)."""

    config: RobotConfig
    plant: dict
    kind: str
    source: str
    text: str | None = None

    def record(self) -> dict:
        """What a dataset or model records of where its robot came from (the file's text included)."""
        out = {"kind": self.kind, "source": self.source}
        if self.text is not None:
            out.update(
                file_name=self.source.replace("\\", "/").rsplit("/", 1)[-1],
                sha256=hashlib.sha256(self.text.encode()).hexdigest(),
                text=self.text,
            )
        return out


def resolve_robot(spec, what: str = "robot", base_dir=None) -> RobotSpec:
    """The one reader of a robot spec (CLI ``--robot``, the nodes' ``robot`` parameter, the plant).

    ``spec``: a preset name (:data:`PRESETS`), a YAML/JSON robot file, a plant file (a mapping with a
    ``robot`` key or a plant-only key of :data:`PLANT_KEYS`: ``robot`` is a preset, a robot file
    relative to the plant file, or a mapping; its other robot keys override that robot's), a mapping
    of either, a :class:`RobotConfig`, a ``ParallelRobot`` or a :class:`RobotSpec`. Relative paths in
    a mapping are taken from ``base_dir`` (default: the working directory). ``what`` names the spec
    in the one-line :class:`PCRInputError` on anything else (e.g. ``--robot``)."""
    from pathlib import Path

    if isinstance(spec, RobotSpec):
        return spec
    if isinstance(spec, RobotConfig):
        return RobotSpec(dataclasses.replace(spec), {}, "robot", spec.name)
    config = getattr(spec, "config", None)
    if isinstance(config, RobotConfig):  # a ParallelRobot (not imported here: the statics load later)
        return RobotSpec(dataclasses.replace(config), {}, "robot", config.name)
    if isinstance(spec, dict):
        return _resolve_mapping(spec, "mapping", "mapping", None, Path(base_dir or "."))
    if not isinstance(spec, (str, Path)) or not str(spec):
        raise PCRInputError(
            f"{what} must be a preset ({', '.join(PRESETS)}), a robot or plant file or a mapping of "
            f"robot parameters, got {spec!r}"
        )
    if isinstance(spec, str) and spec in PRESETS:
        return RobotSpec(RobotConfig.from_preset(spec), {}, "preset", spec)
    path = Path(spec)
    if base_dir is not None and not path.is_absolute():
        path = Path(base_dir) / path
    if not path.is_file():
        raise PCRInputError(
            f"{what} {str(spec)!r} is neither a preset ({', '.join(PRESETS)}) nor an existing file"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PCRInputError(f"{what} {spec}: cannot read the file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise PCRInputError(f"{what} {spec}: not a YAML/JSON text file (binary content)") from None
    if not text.strip():
        raise PCRInputError(f"{what} {spec}: the file is empty (give at least 'preset: accurate')")
    data = read_mapping_file(path, "robot configuration")
    if not isinstance(data, dict):
        raise PCRInputError(f"{what} {spec}: a robot file must be a mapping of parameter names to values")
    return _resolve_mapping(data, "robot file", str(spec), text, path.parent)


def _resolve_mapping(data: dict, kind: str, source: str, text, base_dir) -> RobotSpec:
    if not data:
        raise PCRInputError(
            f"robot configuration {source} is empty: give at least one parameter "
            "(for the default robot use the preset 'accurate')"
        )
    if not _PLANT_MARKERS & set(map(str, data)):
        return RobotSpec(RobotConfig.from_dict(data), {}, kind, source, text)
    data = dict(data)
    plant = {k: data.pop(k) for k in PLANT_KEYS if k in data}
    robot = data.pop("robot", "accurate")
    inner = resolve_robot(robot, f"plant {source}: robot", base_dir=base_dir)
    if inner.plant:
        raise PCRInputError(f"plant {source}: its robot {robot!r} is itself a plant file (name a robot file)")
    config = inner.config
    if data:  # robot parameters at the top level override the named robot's
        merged = config.to_dict()
        merged.update(data)
        config = RobotConfig.from_dict(merged)
    return RobotSpec(config, plant, "plant file" if kind == "robot file" else kind, source, text)

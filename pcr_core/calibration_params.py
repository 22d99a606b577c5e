"""Calibration parameters named in the robot file's vocabulary, with bounds and scales.

A parameter list is comma-separated robot-file names (``pcr calibrate fit --params``):

- robot keys: ``platform_mass`` (kg), ``gravity`` (the vertical component g_z of the gravity vector,
  m/s^2, base frame; x and y kept);
- leg keys (:data:`pcr_core.config.LEG_KEYS`, e.g. ``youngs_modulus``, ``platform_radius``,
  ``base_radius``, ``length``, ``rod_radius``): a plain name is one value shared by every leg,
  ``name[*]`` one per leg, ``name[i]`` leg i only; ``leg_length`` is ``length`` shared;
- tendon keys (``offset``, ``angle_deg``, ``tension_bias``, ``tension_gain``, ``tip_offset``): a
  plain name is one value shared by every tendon, ``name[*]`` one per tendon in tension order,
  ``name[k]`` tendon k; ``tendon_offset`` is ``offset`` shared.

A shared parameter needs the robot's values equal (else the per-leg / per-tendon form is asked for).
Values are applied to an explicit ``legs`` list (the general schema), so the resolved robot is
the starting one with only the named keys changed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

from pcr_core.config import RobotConfig
from pcr_core.errors import PCRInputError

ROBOT_KEYS = ("platform_mass", "gravity")
LEG_FIT_KEYS = ("youngs_modulus", "platform_radius", "base_radius", "length", "rod_radius", "density")
TENDON_FIT_KEYS = ("tension_bias", "tension_gain", "offset", "angle_deg", "tip_offset")
ALIASES = {"tendon_offset": "offset", "leg_length": "length"}

#: (unit, resolution, relative, bounds). The resolution is the change a calibration should resolve
#: (the parameter's scale in the fit, and its identifiability threshold: a parameter whose standard
#: error exceeds it is not identifiable from the recording); ``relative``: a fraction of the starting
#: value. Bounds (lo, hi): absolute; with ``relative`` factors of the starting value.
_SPEC = {
    "platform_mass": ("kg", 0.005, False, (0.0, 10.0)),
    "gravity": ("m/s^2", 0.1, False, (-30.0, 30.0)),
    "youngs_modulus": ("Pa", 0.01, True, (0.1, 10.0)),
    "density": ("kg/m^3", 0.01, True, (0.1, 10.0)),
    "platform_radius": ("m", 0.001, False, (0.0, 10.0)),
    "base_radius": ("m", 0.001, False, (0.0, 10.0)),
    "length": ("m", 0.001, True, (0.5, 2.0)),
    "rod_radius": ("m", 0.001, True, (0.5, 2.0)),
    "tension_bias": ("N", 0.05, False, (-20.0, 20.0)),
    "tension_gain": ("", 0.01, False, (0.05, 20.0)),
    "offset": ("m", 0.0001, False, (0.0, 1.0)),
    "tip_offset": ("m", 0.0001, False, (0.0, 1.0)),
    "angle_deg": ("deg", 0.5, False, (-720.0, 720.0)),
}
_NAME = re.compile(r"^([a-z_]+)(?:\[(\*|\d+)\])?$")


@dataclass(frozen=True)
class Parameter:
    """One fitted number: ``name`` as written in reports (``tension_bias[3]``), ``key`` its
    robot-file key, ``level`` robot | leg | tendon, ``index`` the leg / tendon (None: shared),
    ``unit``, ``scale`` (its resolution, parameter units: see ``_SPEC``) and ``bounds`` (parameter units)."""

    name: str
    key: str
    level: str
    index: int | None
    unit: str
    scale: float
    bounds: tuple


def explicit_legs(config: RobotConfig) -> list[dict]:
    """The resolved legs as general-schema mappings (every key explicit), tension order kept."""
    legs = []
    for leg in config.leg_specs():
        d = dataclasses.asdict(leg)
        d["tendons"] = [dict(t) for t in d["tendons"]]
        legs.append(d)
    return legs


def _value_of(config: RobotConfig, key: str, level: str, index):
    legs = config.leg_specs()
    if level == "robot":
        return float(config.gravity[2]) if key == "gravity" else float(getattr(config, key))
    if level == "leg":
        values = [getattr(leg, key) for leg in legs]
        what = "legs"
    else:
        values = [getattr(t, key) for leg in legs for t in leg.tendons]
        what = "tendons"
    if index is not None:
        return float(values[index])
    if max(values) - min(values) > 1e-12 * max(1.0, max(abs(v) for v in values)):
        raise PCRInputError(
            f"--params {key}: the robot's {what} differ in {key} ({min(values):g} .. {max(values):g}); "
            f"fit one per {what[:-1]} with {key}[*]"
        )
    return float(values[0])


def parse_parameters(text: str, config: RobotConfig) -> list[Parameter]:
    """The parameters of a ``--params`` list for this robot (PCRInputError naming a bad entry)."""
    names = [s.strip() for s in str(text).split(",") if s.strip()]
    if not names:
        raise PCRInputError("--params needs at least one robot-file name, e.g. youngs_modulus,platform_mass")
    n_legs, n_tendons = config.n_legs, config.n_tensions
    out: list[Parameter] = []
    for raw in names:
        m = _NAME.match(raw)
        if not m:
            raise PCRInputError(f"--params {raw!r}: write name, name[*] or name[i]")
        key, idx = ALIASES.get(m.group(1), m.group(1)), m.group(2)
        if m.group(1) in ALIASES and idx is not None:
            raise PCRInputError(f"--params {raw!r}: {m.group(1)} is shared; per item write {key}[*]")
        if key in ROBOT_KEYS:
            level, count = "robot", 1
            if idx is not None:
                raise PCRInputError(f"--params {raw!r}: {key} is one value for the robot (no index)")
        elif key in LEG_FIT_KEYS:
            level, count = "leg", n_legs
        elif key in TENDON_FIT_KEYS:
            level, count = "tendon", n_tendons
        else:
            known = sorted((*ROBOT_KEYS, *LEG_FIT_KEYS, *TENDON_FIT_KEYS, *ALIASES))
            raise PCRInputError(f"--params {raw!r}: not a parameter the calibration fits; one of {known}")
        if idx is None:
            indices = [None]
        elif idx == "*":
            indices = list(range(count))
        else:
            if int(idx) >= count:
                raise PCRInputError(
                    f"--params {raw!r}: the robot has {count} {level}s (index 0..{count - 1})"
                )
            indices = [int(idx)]
        unit, scale, relative, (lo, hi) = _SPEC[key]
        for i in indices:
            v0 = _value_of(config, key, level, i)
            if relative:
                s, b = scale * abs(v0), (lo * v0, hi * v0)
            else:
                s, b = scale, (lo, hi)
            if key in ("offset", "tip_offset"):
                reach = max(config.leg_specs()[0].rod_radius, config.leg_specs()[0].spacer_radius)
                b = (0.0, 0.999 * reach)
            b = (min(b[0], v0), max(b[1], v0))
            name = key if i is None else f"{key}[{i}]"
            if m.group(1) in ALIASES:
                name = m.group(1)
            out.append(Parameter(name, key, level, i, unit, float(s), (float(b[0]), float(b[1]))))
    seen = set()
    for p in out:
        for item in _items(p, n_legs, n_tendons):
            if item in seen:
                raise PCRInputError(f"--params: {p.name} repeats a parameter already in the list")
            seen.add(item)
    return out


def _items(p: Parameter, n_legs: int, n_tendons: int):
    if p.level == "robot":
        return [(p.key, None)]
    count = n_legs if p.level == "leg" else n_tendons
    return [(p.key, i) for i in (range(count) if p.index is None else [p.index])]


def values_of(config: RobotConfig, params) -> list[float]:
    """The parameters' values (parameter units) in a robot."""
    return [_value_of(config, p.key, p.level, p.index) for p in params]


#: flat RobotConfig keys of the shared leg / tendon parameters (the defaults of every leg / tendon)
FLAT_KEYS = {
    "youngs_modulus": "youngs_modulus",
    "platform_radius": "platform_radius",
    "base_radius": "base_radius",
    "length": "leg_length",
    "rod_radius": "rod_radius",
    "density": "density",
    "offset": "tendon_offset",
}


def apply(config: RobotConfig, params, values) -> RobotConfig:
    """A robot with the parameters set to ``values`` (everything else as in ``config``). A shared
    parameter with a flat key sets that key (and every ``legs`` entry that states it); the others
    write an explicit ``legs`` list."""
    changes: dict = {}
    legs = None
    for p, v in zip(params, values):
        v = float(v)
        if not math.isfinite(v):
            raise PCRInputError(f"{p.name}: not a finite value ({v})")
        if p.level == "robot":
            changes[p.key] = (config.gravity[0], config.gravity[1], v) if p.key == "gravity" else v
            continue
        flat = FLAT_KEYS.get(p.key) if p.index is None else None
        if flat is not None:
            changes[flat] = v
            if config.legs is None:
                continue
        if legs is None:
            legs = explicit_legs(config) if config.legs is None else _stated_legs(config)
        if p.level == "leg":
            for i in range(len(legs)) if p.index is None else [p.index]:
                if flat is None or p.key in legs[i]:
                    legs[i][p.key] = v
        else:
            k = 0
            for leg in legs:
                for t in leg["tendons"]:
                    if (p.index is None or p.index == k) and (flat is None or p.key in t):
                        if p.key == "offset" and t.get("tip_offset") == t.get("offset"):
                            t["tip_offset"] = v  # a straight tendon stays straight
                        t[p.key] = v
                    k += 1
    if legs is not None and config.legs is None:  # the explicit legs carry the new flat values too
        for p, v in zip(params, values):
            if p.index is None and p.key in FLAT_KEYS:
                for leg in legs:
                    if p.level == "leg":
                        leg[p.key] = float(v)
                    else:
                        for t in leg["tendons"]:
                            if p.key == "offset" and t["tip_offset"] == t["offset"]:
                                t["tip_offset"] = float(v)
                            t[p.key] = float(v)
    if legs is not None:
        changes["legs"] = tuple({**leg, "tendons": tuple(leg["tendons"])} for leg in legs)
    return dataclasses.replace(config, **changes)


def _stated_legs(config: RobotConfig) -> list[dict]:
    """The robot's own ``legs`` entries (copies), each with an explicit tendon list."""
    resolved = explicit_legs(config)
    out = []
    for i, leg in enumerate(config.legs):
        d = {k: v for k, v in leg.items() if k != "tendons"}
        tendons = leg.get("tendons")
        d["tendons"] = [dict(t) for t in tendons] if tendons is not None else resolved[i]["tendons"]
        out.append(d)
    return out

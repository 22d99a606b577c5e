"""Typed, described, validated ROS parameters.

Each node lists its parameters as ``Param`` specs (one source of truth for declaration, run-time
validation, ``--help`` and msgs_doc). ``declare`` declares them with a ``ParameterDescriptor``
(type, description, numeric range, read-only flag); ``Validator`` rejects invalid values with a reason
from an on-set-parameters callback, so a bad ``ros2 param set`` changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

#: Python type of a parameter value -> rcl_interfaces ParameterType name.
_TYPE_NAMES = {
    bool: "PARAMETER_BOOL",
    int: "PARAMETER_INTEGER",
    float: "PARAMETER_DOUBLE",
    str: "PARAMETER_STRING",
    list: "PARAMETER_DOUBLE_ARRAY",
}


@dataclass(frozen=True)
class Param:
    """One parameter: name, default (its type is the parameter type), description with units."""

    name: str
    default: Any
    description: str
    range: tuple | None = None  # inclusive (lo, hi) for int / float
    choices: tuple | None = None  # allowed strings
    read_only: bool = False  # set at start-up only (e.g. QoS depth, robot)
    length: int | None = None  # a double array of this length (0 = any length; None = not an array)
    nonempty: bool = False  # a string that must not be empty (e.g. a frame id)

    @property
    def type(self) -> type:
        return list if self.length is not None else type(self.default)

    def normalize(self, value):
        """Value as stored by the node: float for doubles, list of float (or None) for arrays."""
        if self.length is not None:
            return None if value is None or len(value) == 0 else [float(x) for x in value]
        return float(value) if self.type is float else value

    def check(self, value) -> str | None:
        """Reason why ``value`` is invalid, or None."""
        t = self.type
        if t is list:
            if value is None or len(value) == 0:
                return None
            count = f"{self.length} " if self.length else ""
            try:
                arr = [float(x) for x in value]
            except (TypeError, ValueError):
                return f"{self.name} must be a list of {count}numbers, got {value!r}"
            if (self.length and len(arr) != self.length) or not all(math.isfinite(x) for x in arr):
                return f"{self.name} must be {count}finite numbers, got {list(value)!r}"
            return None
        if t is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, t) or (t is int and isinstance(value, bool)):
            return f"{self.name} must be {t.__name__}, got {type(value).__name__} {value!r}"
        if t is float and not math.isfinite(value):
            return f"{self.name} must be finite, got {value!r}"
        if self.range is not None and not (self.range[0] <= value <= self.range[1]):
            return f"{self.name}={value!r} outside [{self.range[0]}, {self.range[1]}]"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}={value!r} is not one of {', '.join(map(repr, self.choices))}"
        if self.nonempty and not value.strip():
            return f"{self.name} must not be empty, got {value!r}"
        return None

    def descriptor(self):
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

        d = ParameterDescriptor(
            name=self.name,
            type=getattr(ParameterType, _TYPE_NAMES[self.type]),
            description=self.description,
            read_only=self.read_only,
        )
        if self.choices is not None:
            d.additional_constraints = "one of: " + ", ".join(self.choices)
        if self.range is not None and self.type is float:
            d.floating_point_range = [
                FloatingPointRange(from_value=float(self.range[0]), to_value=float(self.range[1]), step=0.0)
            ]
        elif self.range is not None and self.type is int:
            d.integer_range = [
                IntegerRange(from_value=int(self.range[0]), to_value=int(self.range[1]), step=1)
            ]
        return d

    def doc_row(self) -> str:
        """Markdown table row: name | type | default | range | description."""
        if self.choices is not None:
            rng = " \\| ".join(f"`{c}`" for c in self.choices)
        elif self.range is not None:
            rng = f"[{self.range[0]:g}, {self.range[1]:g}]"
        else:
            rng = "-"
        ro = " (read-only: start-up only)" if self.read_only else ""
        if self.nonempty:
            rng = "non-empty"
        typ = f"double[{self.length or ''}]" if self.length is not None else self.type.__name__
        default = "unset" if self.default is None else f"`{self.default!r}`"
        return f"| `{self.name}` | {typ} | {default} | {rng} | {self.description}{ro} |"


def help_text(title: str, specs: Sequence[Param]) -> str:
    lines = [title, "", "ROS parameters (set with --ros-args -p name:=value):"]
    for p in specs:
        facts = [
            f"double[{p.length or ''}]" if p.length is not None else p.type.__name__,
            "unset" if p.default is None else f"default {p.default!r}",
        ]
        if p.choices:
            facts.append("one of " + "|".join(p.choices))
        elif p.range:
            facts.append(f"range [{p.range[0]:g}, {p.range[1]:g}]")
        if p.read_only:
            facts.append("read-only")
        lines.append(f"  {p.name} ({', '.join(facts)}): {p.description}")
    return "\n".join(lines)


def declare(node, specs: Iterable[Param]) -> dict:
    """Declare ``specs`` on ``node``; return {name: value} (start-up overrides applied, validated).

    Raises ``ValueError`` with the reason if a start-up value is invalid.
    """
    from rclpy.parameter import Parameter

    values = {}
    for p in specs:
        default = Parameter.Type.DOUBLE_ARRAY if p.length is not None and p.default is None else p.default
        try:
            value = node.declare_parameter(p.name, default, p.descriptor()).value
        except Exception as exc:  # rclpy's type/range exceptions for bad --ros-args overrides
            hint = ""
            if p.type is float and "'INTEGER'" in str(exc):  # 100 in a YAML file or -p is an integer
                hint = " (a double parameter: write the number with a decimal point, e.g. 100.0, not 100)"
            raise ValueError(f"parameter {p.name}: {exc}{hint}") from None
        reason = p.check(value)
        if reason:
            raise ValueError(reason)
        values[p.name] = p.normalize(value)
    return values


class Validator:
    """on-set-parameters callback: per-parameter checks, then ``cross_check(new_values)``.

    ``cross_check(values) -> str | None`` sees all current values with the proposed ones merged in
    (e.g. min < max, model file loads); returning a reason rejects the whole set. ``apply(values,
    changed)`` is called only after every check passed.
    """

    def __init__(
        self,
        node,
        specs: Sequence[Param],
        values: dict,
        cross_check: Callable[[dict], str | None] | None = None,
        apply: Callable[[dict, set], None] | None = None,
    ):
        self._specs = {p.name: p for p in specs}
        self.values = dict(values)
        self._cross_check = cross_check
        self._apply = apply
        self._node = node
        node.add_on_set_parameters_callback(self)

    def __call__(self, parameters):
        from rcl_interfaces.msg import SetParametersResult

        proposed = dict(self.values)
        changed = set()
        for prm in parameters:
            spec = self._specs.get(prm.name)
            if spec is None:  # not ours (e.g. use_sim_time): rclpy handles it
                continue
            reason = spec.check(prm.value)
            if reason is None and spec.read_only:
                reason = f"{spec.name} is read-only (set it at start-up)"
            if reason:
                return self._reject(reason)
            proposed[prm.name] = spec.normalize(prm.value)
            changed.add(prm.name)
        if changed and self._cross_check is not None:
            try:
                reason = self._cross_check(proposed)
            except Exception as exc:  # a validator must never take the node down
                reason = f"{type(exc).__name__}: {exc}"
            if reason:
                return self._reject(reason)
        if changed and self._apply is not None:
            self._apply(proposed, changed)
        self.values = proposed
        if changed:
            self._node.get_logger().info(
                "parameters set: " + ", ".join(f"{n}={proposed[n]!r}" for n in sorted(changed))
            )
        return SetParametersResult(successful=True)

    def _reject(self, reason: str):
        from rcl_interfaces.msg import SetParametersResult

        self._node.get_logger().warning(f"rejected parameter change: {reason}")
        return SetParametersResult(successful=False, reason=reason)

"""What every ``pcr`` sub-command shares: the robot flag, number lists, JSON output, the bench group.

A command module (listed in the ``pcr.commands`` entry-point group, see :mod:`pcr_core.cli.main`)
exposes ``register(subparsers)``; benchmarks hang below ``pcr bench`` through :func:`bench_subparsers`.
Nothing here imports torch or the ROS client library.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from pcr_core.bench.common import to_json
from pcr_core.errors import PCRInputError

#: presets accepted by ``--robot`` besides a file path
ROBOT_PRESETS = ("accurate", "paper")
DEFAULT_ROBOT = "accurate"


def bench_subparsers(subparsers):
    """The sub-parsers of ``pcr bench`` (created on first use), for ``pcr bench <name>`` commands."""
    parser = subparsers.choices.get("bench")
    if parser is None:
        parser = subparsers.add_parser("bench", help="benchmarks (JSON + readable table)")
        group = parser.add_subparsers(dest="bench_command", metavar="BENCH")
        group.required = True
        parser.pcr_commands = group
    return parser.pcr_commands


# ----------------------------------------------------------------------------------------- robot
def add_robot_arg(parser, default: str = DEFAULT_ROBOT, help_suffix: str = "") -> None:
    """The one robot flag: ``--robot accurate|paper|FILE`` (FILE: YAML/JSON robot parameters)."""
    parser.add_argument(
        "--robot",
        default=default,
        metavar="PRESET|FILE",
        help=f"robot preset ({' or '.join(ROBOT_PRESETS)}) or a YAML/JSON parameter file "
        f"(a 'preset' key in the file selects its base); default {default}{help_suffix}",
    )


def robot_from_arg(value: str | None, **kwargs):
    """``ParallelRobot`` for a ``--robot`` value: a preset name or an existing, non-empty file."""
    from pcr_core.closed_chain import ParallelRobot

    value = value or DEFAULT_ROBOT
    if value in ROBOT_PRESETS:
        return ParallelRobot.from_preset(value, **kwargs)
    path = Path(value)
    if not path.is_file():
        raise PCRInputError(
            f"--robot {value!r} is neither a preset ({', '.join(ROBOT_PRESETS)}) nor an existing file"
        )
    if not path.read_text().strip():
        raise PCRInputError(f"--robot {value}: the file is empty (give at least 'preset: accurate')")
    return ParallelRobot.from_file(path, **kwargs)


# -------------------------------------------------------------------------------------- numbers
def parse_floats(text: str, n: int, flag: str, unit: str, what: str = "values") -> list[float]:
    """``n`` finite comma-separated floats from ``text``; PCRInputError naming ``flag`` otherwise."""
    parts = [p for p in str(text).replace(" ", "").split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise PCRInputError(f"{flag} must be {n} comma-separated numbers ({unit}), got {text!r}") from None
    if len(values) != n:
        raise PCRInputError(f"{flag} needs {n} {what} ({unit}), got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise PCRInputError(f"{flag} must be finite numbers ({unit}), got {text!r}")
    return values


def at_least(flag: str, value, minimum) -> None:
    if value is not None and value < minimum:
        raise PCRInputError(f"{flag} must be >= {minimum}, got {value}")


# ------------------------------------------------------------------------ JSON (bench.common.to_json)
def print_json(obj) -> None:
    """Print ``obj`` as JSON on stdout."""
    sys.stdout.write(to_json(obj) + "\n")


def write_json(obj, path: str | Path) -> Path:
    """Write ``obj`` as JSON to ``path`` (parent folders created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(to_json(obj) + "\n")
    return path

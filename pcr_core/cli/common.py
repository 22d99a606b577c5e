"""What every ``pcr`` sub-command shares: the robot flag, number lists, JSON output, the bench group.

A command module (listed in the ``pcr.commands`` entry-point group, see :mod:`pcr_core.cli.main`)
exposes ``register(subparsers)``; benchmarks hang below ``pcr bench`` through :func:`bench_subparsers`.
Nothing here imports torch or the ROS client library.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

from pcr_core.bench.common import to_json
from pcr_core.config import PRESETS
from pcr_core.errors import PCRInputError

#: presets accepted by ``--robot`` besides a file path
ROBOT_PRESETS = PRESETS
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
def add_robot_arg(parser, default: str | None = DEFAULT_ROBOT, help_suffix: str = "") -> None:
    """The one robot flag: ``--robot accurate|paper|FILE`` (FILE: YAML/JSON robot parameters);
    ``default`` None: not given (the command says what it then uses in ``help_suffix``)."""
    shown = f"; default {default}" if default is not None else ""
    parser.add_argument(
        "--robot",
        default=default,
        metavar="PRESET|FILE",
        help=f"robot preset ({' or '.join(ROBOT_PRESETS)}), a YAML/JSON robot file (config/robots/; a "
        f"'preset' key in it selects its base) or a plant file (its robot){shown}{help_suffix}",
    )


def robot_spec_from_arg(value: str | None):
    """The resolved ``--robot`` value (:func:`pcr_core.config.resolve_robot`): a preset, a robot file
    or a plant file (its robot; the plant effects are the simulator's)."""
    from pcr_core.config import resolve_robot

    return resolve_robot(value or DEFAULT_ROBOT, "--robot")


def robot_from_arg(value: str | None, **kwargs):
    """``ParallelRobot`` for a ``--robot`` value (see :func:`robot_spec_from_arg`)."""
    from pcr_core.closed_chain import ParallelRobot

    return ParallelRobot(robot_spec_from_arg(value).config, **kwargs)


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
    """Write ``obj`` as JSON to ``path`` (parent folders created), atomically: a temporary file beside
    it renamed over it, so an interrupted write never leaves half a file."""
    text = to_json(obj) + "\n"
    return write_atomically(path, lambda tmp: tmp.write_text(text))


def write_atomically(path: str | Path, write) -> Path:
    """``write(tmp)`` to a temporary file beside ``path``, then rename it to ``path`` (parent folders
    created): an interrupted or failed write leaves no half file under ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


# ----------------------------------------------------------------------------------- output paths
#: picture formats an output file may end in (matplotlib's Agg and vector backends)
FIGURE_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def _writable_ancestor(path: Path, flag: str, value) -> None:
    """PCRInputError unless the nearest existing ancestor of ``path`` is a folder we can create in."""
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise PCRInputError(f"{flag} {value}: {parent} is a file, not a folder")
    try:  # the real test (permissions, read-only file systems): create and remove a file there
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise PCRInputError(f"{flag} {value}: cannot write in {parent} ({exc.strerror})") from None


def output_dir(value, flag: str = "--out") -> Path:
    """The folder an output flag names, checked before any work: an existing folder or a new one
    whose nearest existing ancestor is a writable folder. Nothing is created here."""
    path = Path(value)
    if path.exists() and not path.is_dir():
        raise PCRInputError(f"{flag} {value}: an existing file, not a folder (give a folder name)")
    _writable_ancestor(path / "x", flag, value)
    return path


def output_file(value, flag: str = "--out", default_name: str | None = None, suffixes=None) -> Path:
    """The file an output flag names, checked before any work.

    An existing folder (or a name ending in ``/``) means ``default_name`` inside it; ``suffixes``:
    the allowed file endings (e.g. FIGURE_SUFFIXES), so a name matplotlib would silently extend
    (``--out pic`` -> ``pic.png``) or refuse after the work is refused at once. Nothing is created.
    """
    path = Path(value)
    if default_name and (path.is_dir() or str(value).endswith(os.sep)):
        path = path / default_name
    if path.is_dir():
        raise PCRInputError(f"{flag} {value}: an existing folder, not a file")
    if suffixes and path.suffix.lower() not in suffixes:
        raise PCRInputError(
            f"{flag} {value}: the file name must end in {', '.join(suffixes)}"
            + (f" (or name a folder to write {default_name} in it)" if default_name else "")
        )
    _writable_ancestor(path, flag, value)
    return path

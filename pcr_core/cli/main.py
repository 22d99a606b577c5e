"""Entry point of the ``pcr`` console script.

Sub-commands are discovered through the entry-point group ``pcr.commands``: each entry point names a
``register(subparsers)`` function (``name = package.module:register`` in setup.py) that adds its
parsers; benchmarks go below ``pcr bench`` via :func:`pcr_core.cli.common.bench_subparsers`. A handler
is stored as ``func``, receives the parsed ``argparse.Namespace`` and returns the exit code. Command
modules must not import torch or ROS at module level (handlers import what they need), so
``pcr --help`` stays fast and physics-only installs work; pcr_core itself never imports ROS: the ROS
package registers its own commands (``pcr bench ros``) through the same group.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from importlib.metadata import entry_points

ENTRY_POINT_GROUP = "pcr.commands"

#: a number or a comma-separated list of numbers that starts with a minus sign
_NEGATIVE_LIST = re.compile(
    r"^-(\d+\.?\d*|\.\d+)(e[-+]?\d+)?(,\s*[-+]?(\d+\.?\d*|\.\d+)(e[-+]?\d+)?)*$", re.IGNORECASE
)


def command_entry_points():
    """The ``pcr.commands`` entry points, one per name (the first on sys.path wins), sorted by name."""
    found = {}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep)
    return [found[name] for name in sorted(found)]


def build_parser() -> argparse.ArgumentParser:
    from pcr_core import __version__

    parser = argparse.ArgumentParser(
        prog="pcr",
        description="Statics, learning and inverse models of a tendon-driven parallel continuum robot. "
        "Negative numbers: --target -0.004,0,0.297 and --target=-0.004,0,0.297 both work.",
    )
    parser.add_argument("--version", action="version", version=f"pcr {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    eps = command_entry_points()
    if not eps:
        parser.epilog = (
            "no commands registered: the package is not installed "
            "(./run.sh setup, or pip install -e . in a venv)"
        )
    for ep in eps:
        try:
            register = ep.load()
        except Exception as exc:  # a broken plug-in must not take the other commands down
            print(
                f"pcr: warning: commands of {ep.value} not available ({type(exc).__name__}: {exc})",
                file=sys.stderr,
            )
            continue
        register(sub)
    return parser


def join_negative_values(argv: list[str]) -> list[str]:
    """``--opt -1,2,3`` -> ``--opt=-1,2,3``: argparse would take a leading-minus list for an option."""
    out: list[str] = []
    for arg in argv:
        prev = out[-1] if out else ""
        if _NEGATIVE_LIST.match(arg) and prev.startswith("--") and "=" not in prev and len(prev) > 2:
            out[-1] = f"{prev}={arg}"
        else:
            out.append(arg)
    return out


def main(argv=None) -> int:
    from pcr_core.errors import PCRError

    argv = join_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = build_parser().parse_args(argv)
        try:
            rc = int(args.func(args) or 0)
        except PCRError as exc:
            print(f"pcr: error: {exc}", file=sys.stderr)
            rc = 2
        sys.stdout.flush()
        return rc
    except BrokenPipeError:
        # the reader went away (``pcr ... | head``): no traceback, nothing more to write
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a tool ended by a closed pipe
    except KeyboardInterrupt:
        print("pcr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""Entry point of the ``pcr`` console script.

Sub-command modules expose ``register(subparsers, bench_subparsers)``; they must not import torch
at module level (physics-only commands stay torch-free). A handler is stored as ``func`` and
receives the parsed ``argparse.Namespace``; it returns the process exit code.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: Modules that contribute sub-commands, in help order.
COMMAND_MODULES = (
    "pcr_core.cli.statics",
    "pcr_core.cli.workspace",
    "pcr_core.cli.learning",
    "pcr_core.cli.ros",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pcr",
        description="Statics, learning and inverse models of a tendon-driven parallel continuum robot.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    bench = sub.add_parser("bench", help="benchmarks (JSON + readable table)")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="BENCH")
    bench_sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # an area not installed / not written yet
            if exc.name != name:
                raise
            continue
        module.register(sub, bench_sub)
    return parser


def main(argv=None) -> int:
    from pcr_core.errors import PCRError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except PCRError as exc:
        print(f"pcr: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

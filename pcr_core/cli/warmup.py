"""``pcr warmup``: compile the numba kernels now (first run after an install), see pcr_core.warmup."""

from __future__ import annotations

import sys

from pcr_core.cli.common import print_json


def cmd_warmup(args) -> int:
    from pcr_core.warmup import compile_kernels_fresh, needs_compile

    needed = needs_compile()
    if args.if_needed and not needed:
        return 0
    say = None if args.json else (lambda msg: print(f"pcr warmup: {msg}", file=sys.stderr, flush=True))
    if say:
        say("compiling (minutes on 2 cores)" if needed else "compiled already; loading the cache once")
    times = compile_kernels_fresh(say)
    out = {"compiled": needed, "needs_compile_after": needs_compile(), **times}
    if args.json:
        print_json(out)
    else:
        print(f"kernels ready in {times['total_s']:.1f} s")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "warmup", help="compile the numba kernels ahead of the first run (minutes, once)"
    )
    p.add_argument("--json", action="store_true", help="print the timings as JSON")
    p.add_argument(
        "--if-needed",
        action="store_true",
        help="do nothing when the kernels were compiled since the sources last changed",
    )
    p.set_defaults(func=cmd_warmup)

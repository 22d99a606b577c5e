"""``pcr warmup``: compile the numba kernels now (first run after an install), see pcr_core.warmup."""
from __future__ import annotations

import sys

from pcr_core.cli.common import print_json


def cmd_warmup(args) -> int:
    from pcr_core.warmup import compile_kernels, uncached_kernels

    missing = uncached_kernels()
    say = None if args.json else (lambda msg: print(f"pcr warmup: {msg}", file=sys.stderr, flush=True))
    if say:
        say(f"{len(missing)} kernels to compile" if missing else "all kernels cached; loading them once")
    times = compile_kernels(say)
    out = {"compiled": missing, "uncached_after": uncached_kernels(), **times}
    if args.json:
        print_json(out)
    else:
        print(f"kernels ready in {times['total_s']:.1f} s ({len(missing)} compiled)")
    return 0 if not out["uncached_after"] else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("warmup", help="compile the numba kernels ahead of the first run (minutes, once)")
    p.add_argument("--json", action="store_true", help="print the timings as JSON")
    p.set_defaults(func=cmd_warmup)

"""What every benchmark shares: statistics of a timing array, JSON and table output, and the peers'
published figures we compare against (written here once).

The paper's reference numbers are :mod:`pcr_core.paper`; the machine record every result carries
(timings move 2-3x with load) and the load line every readable table ends with are
:mod:`pcr_core.machine`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

# ----------------------------------------------------------------------------------- peers' numbers
#: Peers' published figures. ``till_cpp5``: John Till's ContinuumRobotExamples
#: (github.com/JohnDTill/ContinuumRobotExamples), 01_Statics/03_CSG_IK_Speedup, the "overoptimized"
#: Cpp_5 (C++/Eigen; a continuum Stewart-Gough robot, 6 rods, 36 unknowns, shooting +
#: Levenberg-Marquardt, warm-started along a path of 1 mm steps): "about 4200Hz on the benchmark"
#: (CSG_IK_Speedup.tex, the author's desktop); 3384 Hz is the low end of the range quoted by
#: issue 9 for the same code.
PEERS = {
    "till_cpp5": {
        "rate_hz": (3384.0, 4200.0),
        "unknowns": 36,
        "source": "JohnDTill/ContinuumRobotExamples 01_Statics/03_CSG_IK_Speedup "
        "(CSG_IK_Speedup.tex: 'about 4200Hz'); range low end from issue 9",
    },
}


# ------------------------------------------------------------------------------------- statistics
#: every statistic :func:`timing_stats` can return
STAT_KEYS = ("n", "mean", "std", "median", "p95", "p99", "min", "max")


def timing_stats(
    values, scale: float = 1.0, unit: str = "", keys=("mean", "median", "p95", "max"), ddof: int = 0
) -> dict:
    """Statistics of a 1-D array of timings (or errors) times ``scale``.

    ``keys``: a subset of :data:`STAT_KEYS`; each becomes ``key`` or ``key_<unit>`` ("n" never has a
    unit). ``std`` uses ``ddof`` (0 if there is a single value). An empty array gives None for
    every statistic except ``n``.
    """
    v = np.asarray(values, dtype=float).ravel() * scale
    unknown = set(keys) - set(STAT_KEYS)
    if unknown:
        raise ValueError(f"unknown statistics {sorted(unknown)}; choose from {STAT_KEYS}")
    suffix = f"_{unit}" if unit else ""
    out = {}
    for k in keys:
        name = k if k == "n" else k + suffix
        if k == "n":
            out[name] = int(v.size)
        elif v.size == 0:
            out[name] = None
        elif k == "mean":
            out[name] = float(v.mean())
        elif k == "std":
            out[name] = float(v.std(ddof=ddof)) if v.size > ddof else 0.0
        elif k == "median":
            out[name] = float(np.median(v))
        elif k in ("p95", "p99"):
            out[name] = float(np.percentile(v, int(k[1:])))
        else:
            out[name] = float(getattr(v, k)())
    return out


# ------------------------------------------------------------------------------------------ output
def to_json(obj) -> str:
    """Indented, key-sorted JSON; numpy scalars and arrays become numbers and lists."""

    def default(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, Path):
            return str(o)
        return float(o)

    return json.dumps(obj, indent=2, sort_keys=True, default=default)


def emit(result: dict, table: str, as_json: bool = False, out=None, stream=None) -> str:
    """Print a benchmark result: JSON (``as_json``) or the readable ``table``; with ``out`` also
    write the JSON to that file. Returns the text printed."""
    text = to_json(result)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")
    shown = text if as_json else table
    print(shown, file=stream or sys.stdout)
    return shown


def format_rows(rows, head=None) -> str:
    """A left-aligned text table of equal-length rows of strings (``head`` underlined)."""
    rows = [[str(c) for c in r] for r in rows]
    allrows = ([list(head)] if head else []) + rows
    w = [max(len(r[i]) for r in allrows) for i in range(len(allrows[0]))]

    def line(r):
        return "  ".join(c.ljust(w[i]) for i, c in enumerate(r)).rstrip()

    out = [line(head), line(["-" * x for x in w])] if head else []
    return "\n".join(out + [line(r) for r in rows])


def check(value, limit, kind: str = "max") -> bool:
    """True if ``value`` meets ``limit`` (``kind`` "max": value <= limit; "min": value >= limit)."""
    if value is None:
        return False
    return bool(value <= limit if kind == "max" else value >= limit)

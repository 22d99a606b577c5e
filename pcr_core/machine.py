"""The machine a timing was taken on: Python, CPUs, processor and the load average.

Timings move 2-3x with machine load, so every timing record (benchmarks, the learning evaluation)
carries :func:`machine_info` and every readable table of timings ends with :func:`load_line`.
"""

from __future__ import annotations

import os
import platform


def load_average():
    """(1, 5, 15)-minute load averages, or None where the OS has none."""
    try:
        return tuple(float(x) for x in os.getloadavg())
    except (OSError, AttributeError):
        return None


def machine_info() -> dict:
    """Python version, CPU count, processor and the current load averages."""
    return {
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "loadavg": load_average(),
        "processor": platform.processor() or platform.machine(),
    }


def load_line(machine: dict | None = None) -> str:
    """One line for the end of a table: CPUs and the 1-minute load average."""
    m = machine or machine_info()
    load = m.get("loadavg")
    if not load:
        return f"machine: {m.get('cpu_count')} CPUs (load average not available)"
    return (
        f"machine: {m['cpu_count']} CPUs, load average {load[0]:.2f} (other processes may have been running)"
    )

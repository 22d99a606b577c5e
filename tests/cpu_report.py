"""Where the suite's time goes, robustly under load (not a test module): with PCR_TEST_CPU_REPORT=FILE,
each test's CPU seconds (user + sys of pytest and of its children waited for, node processes and
``pcr`` subprocesses included), wall seconds and the load average at its start are appended to FILE
as JSON lines, and the terminal summary lists the files by CPU seconds. On a shared machine wall
times move several-fold with the load; CPU seconds much less. Setup and teardown count with their
test (a module fixture's node with the first and the last test using it)."""

from __future__ import annotations

import json
import os
import resource
import time
from collections import defaultdict

import pytest

ENV = "PCR_TEST_CPU_REPORT"
_rows: list[dict] = []
_start = [0]  # FILE's size when this session started: a parallel run's controller reads its workers' rows


def pytest_sessionstart(session):
    if os.environ.get(ENV) and not os.environ.get("PYTEST_XDIST_WORKER"):
        try:
            _start[0] = os.path.getsize(os.environ[ENV])
        except OSError:
            _start[0] = 0


def _workers_rows() -> list[dict]:
    """The rows the pytest-xdist workers of this session appended to FILE (none in a serial run)."""
    try:
        with open(os.environ[ENV], encoding="utf-8") as f:
            f.seek(_start[0])
            return [json.loads(line) for line in f if line.strip()]
    except (OSError, ValueError):
        return []


def _cpu_s() -> tuple[float, float]:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not os.environ.get(ENV):
        yield
        return
    own0, children0 = _cpu_s()
    wall0, load = time.perf_counter(), os.getloadavg()[0]
    yield
    own1, children1 = _cpu_s()
    row = {
        "test": item.nodeid,
        "file": item.nodeid.split("::", 1)[0],
        "cpu_s": own1 - own0 + children1 - children0,
        "children_cpu_s": children1 - children0,
        "wall_s": time.perf_counter() - wall0,
        "load": load,
        "worker": os.environ.get("PYTEST_XDIST_WORKER", ""),
    }
    _rows.append(row)
    with open(os.environ[ENV], "a", encoding="utf-8") as f:
        f.write(json.dumps(row) + "\n")


def pytest_terminal_summary(terminalreporter):
    if not os.environ.get(ENV):
        return
    rows = _rows or _workers_rows()
    if not rows:
        return
    files = defaultdict(lambda: [0.0, 0.0, 0.0, 0])
    for row in rows:
        f = files[row["file"]]
        f[0] += row["cpu_s"]
        f[1] += row["children_cpu_s"]
        f[2] += row["wall_s"]
        f[3] += 1
    write = terminalreporter.write_line
    write(f"CPU seconds per test file ({ENV}={os.environ[ENV]}):")
    write(f"  {'cpu_s':>8} {'children':>8} {'wall_s':>8} {'tests':>5}  file")
    for name, (cpu, children, wall, n) in sorted(files.items(), key=lambda kv: -kv[1][0]):
        write(f"  {cpu:8.1f} {children:8.1f} {wall:8.1f} {n:5d}  {name}")
    total = [sum(f[i] for f in files.values()) for i in range(3)]
    write(f"  {total[0]:8.1f} {total[1]:8.1f} {total[2]:8.1f} {len(rows):5d}  (all)")

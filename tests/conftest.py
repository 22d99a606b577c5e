"""Optional dependencies: the light install (nodes + ANN inference) has no PyTorch; a colcon
workspace may have no pip venv. Test modules that import torch at the top are skipped, visibly,
when it is missing (``./run.sh test`` installs everything, so nothing is skipped there).

``colcon test`` runs pytest in the source folder, whose copy of pcr_core would come first on sys.path
(the current directory): numba keys its cache on the source file's path, so every kernel would compile
again there. Under colcon the suite imports the installed copy instead (its kernels compiled by
``colcon build``), in this process and in the subprocesses it starts."""

from __future__ import annotations

import atexit
import hashlib
import os
import re
import shutil
import sys
import tempfile
from importlib.machinery import PathFinder
from importlib.util import find_spec
from pathlib import Path

# PCR_TEST_CPU_REPORT=FILE: CPU seconds per test (JSON lines) and per test file (the summary)
from cpu_report import pytest_runtest_protocol, pytest_sessionstart, pytest_terminal_summary  # noqa: F401 (hooks)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def _installed_pcr_core() -> Path | None:
    """The folder holding an installed pcr_core of an ament prefix (a colcon install), or None.

    None when the source is chosen explicitly (ROOT on PYTHONPATH, or PCR_TEST_SOURCE=1), when pcr_core
    is only installed in editable mode (pip -e: it maps to ROOT) or not at all.
    """
    if os.environ.get("PCR_TEST_SOURCE") or str(ROOT) in os.environ.get("PYTHONPATH", "").split(os.pathsep):
        return None
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if not any((p / "share" / "pcr_ros" / "package.xml").is_file() for p in prefixes):
        return None
    elsewhere = [p for p in sys.path if p and Path(p).resolve() != ROOT]
    spec = PathFinder.find_spec("pcr_core", elsewhere)
    if spec is None or not spec.origin:
        return None
    folder = Path(spec.origin).absolute().parent.parent  # no resolve: symlinked files lead to ROOT
    return None if folder == ROOT else folder


#: Fast DDS's port formula (7400 + 250 * domain + offsets up to 11 + 2 * participant) leaves domains
#: 0..232 on a 16-bit port
MAX_DOMAIN_ID = 232
#: worker k of a parallel run (pytest-xdist) uses the domain ROS_DOMAIN_ID + DOMAIN_STRIDE * k
DOMAIN_STRIDE = 100


def worker_domain(base: int | None, worker: int, run_id: str = "") -> int:
    """The DDS domain of parallel worker ``worker`` (0, 1, ...): ``base + 100 * worker``, wrapped into
    0..232 (``base`` the caller's ROS_DOMAIN_ID; None: one from ``run_id``, in 20..99, the same for
    every worker of one run). Runs on one domain each (30, 41, ...) keep their serial domain on
    worker 0 and meet no other run's worker as long as they differ by anything but a multiple of
    100, modulo 233."""
    if base is None:
        digest = hashlib.sha256(run_id.encode()).digest() if run_id else os.urandom(8)
        base = 20 + int.from_bytes(digest[:8], "big") % 80
    return (base + DOMAIN_STRIDE * worker) % (MAX_DOMAIN_ID + 1)


def _own_domain() -> None:
    """Set ROS_DOMAIN_ID for this pytest process before any test module imports rclpy (the probes
    and the node processes started by the tests read it): each pytest-xdist worker in a domain of
    its own (:func:`worker_domain`), so two workers' nodes never discover each other; a serial run
    keeps ROS_DOMAIN_ID, or picks one for the whole session when it is unset."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    own = os.environ.get("ROS_DOMAIN_ID", "").strip()
    base = int(own) if own.isdigit() and int(own) <= MAX_DOMAIN_ID else None
    if base is not None and not worker:
        return
    k = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0
    os.environ["ROS_DOMAIN_ID"] = str(worker_domain(base, k, os.environ.get("PYTEST_XDIST_TESTRUNUID", "")))


_own_domain()

#: computed reachable workspaces (pcr_core.workspace.cached_workspace) go to a folder of this run, also
#: for the nodes it starts: a cache left by an earlier run never stands in for the computation the
#: tests cover (PCR_CACHE_DIR set by the caller is kept); the workers of a parallel run, which inherit the
#: controller's folder, each take a folder of their own inside it, as one serial run would have
_worker = os.environ.get("PYTEST_XDIST_WORKER", "")
if not os.environ.get("PCR_CACHE_DIR"):
    os.environ["PCR_CACHE_DIR"] = tempfile.mkdtemp(prefix="pcr_test_cache_")
    os.environ["PCR_TEST_OWN_CACHE"] = os.environ["PCR_CACHE_DIR"]
    atexit.register(shutil.rmtree, os.environ["PCR_CACHE_DIR"], ignore_errors=True)
elif _worker and os.environ["PCR_CACHE_DIR"] == os.environ.get("PCR_TEST_OWN_CACHE"):
    os.environ["PCR_CACHE_DIR"] = os.path.join(os.environ["PCR_CACHE_DIR"], _worker)
    os.makedirs(os.environ["PCR_CACHE_DIR"], exist_ok=True)

INSTALLED = _installed_pcr_core()
if INSTALLED is not None:
    sys.path[:] = [p for p in sys.path if p and Path(p).resolve() != ROOT]
    os.environ["PYTHONSAFEPATH"] = "1"  # `python -c` / `-m` in a subprocess with cwd=ROOT: not ROOT first
HAS_TORCH = find_spec("torch") is not None
_NEEDS_TORCH = re.compile(r"^(import torch|from torch\b)", re.MULTILINE)

#: modules that cannot even be imported without torch
collect_ignore = (
    []
    if HAS_TORCH
    else sorted(p.name for p in HERE.glob("test_*.py") if _NEEDS_TORCH.search(p.read_text(encoding="utf-8")))
)


def pytest_report_header(config):
    lines = []
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        workers = getattr(config.option, "numprocesses", None)
        line = f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '(per worker)')}"
        if workers:
            line += f"; worker k: ROS_DOMAIN_ID + {DOMAIN_STRIDE} k (mod {MAX_DOMAIN_ID + 1})"
        lines.append(line)
    if INSTALLED is not None:
        lines.append(f"pcr_core from the install {INSTALLED} (kernels compiled by the build), not {ROOT}")
    if collect_ignore:
        lines.append(f"torch not installed (pip install torch==2.13.0): skipped {', '.join(collect_ignore)}")
    return lines or None


#: the longest test files (wall time, measured with PCR_TEST_CPU_REPORT), which a parallel run starts
#: first so that no worker is left with one of them at the end; a scheduling hint only
LONG_FILES = ("test_ros_safety.py", "test_ros_any_robot.py", "test_ros_nodes.py", "test_ros_trajectory.py")


def pytest_collection_modifyitems(session, config, items):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    rank = {name: k for k, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order

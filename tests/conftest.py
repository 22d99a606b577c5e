"""Optional dependencies: the light install (nodes + ANN inference) has no PyTorch; a colcon
workspace may have no pip venv. Test modules that import torch at the top are skipped, visibly,
when it is missing (``./run.sh test`` installs everything, so nothing is skipped there).

``colcon test`` runs pytest in the source folder, whose copy of pcr_core would come first on sys.path
(the current directory): numba keys its cache on the source file's path, so every kernel would compile
again there. Under colcon the suite imports the installed copy instead (its kernels compiled by
``colcon build``), in this process and in the subprocesses it starts."""

from __future__ import annotations

import atexit
import os
import re
import shutil
import sys
import tempfile
from importlib.machinery import PathFinder
from importlib.util import find_spec
from pathlib import Path

# PCR_TEST_CPU_REPORT=FILE: CPU seconds per test (JSON lines) and per test file (the summary)
from cpu_report import pytest_runtest_protocol, pytest_terminal_summary  # noqa: F401 (hooks)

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


#: computed reachable workspaces (pcr_core.workspace.cached_workspace) go to a folder of this run, also
#: for the nodes it starts: a cache left by an earlier run never stands in for the computation the
#: tests cover (PCR_CACHE_DIR set by the caller is kept)
if not os.environ.get("PCR_CACHE_DIR"):
    os.environ["PCR_CACHE_DIR"] = tempfile.mkdtemp(prefix="pcr_test_cache_")
    atexit.register(shutil.rmtree, os.environ["PCR_CACHE_DIR"], ignore_errors=True)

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
    if INSTALLED is not None:
        lines.append(f"pcr_core from the install {INSTALLED} (kernels compiled by the build), not {ROOT}")
    if collect_ignore:
        lines.append(f"torch not installed (pip install torch==2.13.0): skipped {', '.join(collect_ignore)}")
    return lines or None

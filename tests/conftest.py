"""Optional dependencies: the light install (nodes + ANN inference) has no PyTorch; a colcon
workspace may have no pip venv. Test modules that import torch at the top are skipped, visibly,
when it is missing (``./run.sh test`` installs everything, so nothing is skipped there)."""

from __future__ import annotations

import re
from importlib.util import find_spec
from pathlib import Path

HERE = Path(__file__).resolve().parent
HAS_TORCH = find_spec("torch") is not None
_NEEDS_TORCH = re.compile(r"^(import torch|from torch\b)", re.MULTILINE)

#: modules that cannot even be imported without torch
collect_ignore = (
    []
    if HAS_TORCH
    else sorted(p.name for p in HERE.glob("test_*.py") if _NEEDS_TORCH.search(p.read_text(encoding="utf-8")))
)


def pytest_report_header(config):
    if collect_ignore:
        return f"torch not installed (pip install 'pcr_ros[train]'): skipped {', '.join(collect_ignore)}"
    return None

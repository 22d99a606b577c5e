"""The calibration scripts' shared set-up (scripts/calibration_env.sh, sourced by calibration_demo.sh,
calibration_figures.sh and calibration_ros_runs.sh): an OUT_DIR that holds an earlier run is refused
with one line and exit code 2 before anything runs or is written, and the shared helpers run
scripts/calibration_run.py with PCR_PYTHON from any working directory."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]


def _run(args, cwd, **env):
    return subprocess.run(
        args, cwd=cwd, capture_output=True, text=True, timeout=120, env={**os.environ, **env}
    )


@pytest.mark.parametrize(
    "script, args, taken",
    [
        ("calibration_ros_runs.sh", ["2", "{out}"], "{out}"),
        ("calibration_figures.sh", ["{out}"], "{out}/evaluate"),
    ],
)
def test_an_earlier_run_is_refused_in_one_line(tmp_path, script, args, taken):
    out = tmp_path / "runs"
    Path(taken.format(out=out)).mkdir(parents=True)
    marker = out / "kept.txt"
    marker.write_text("earlier run")
    before = sorted(p.name for p in out.rglob("*"))
    got = _run(["bash", str(ROOT / "scripts" / script), *(a.format(out=out) for a in args)], tmp_path)
    assert got.returncode == 2, got.stderr
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "exists; choose a new OUT_DIR" in lines[0], got.stderr
    assert lines[0].startswith(script.removesuffix(".sh") + ":")
    assert sorted(p.name for p in out.rglob("*")) == before and marker.read_text() == "earlier run"


def test_the_shared_helpers_run_the_script_with_pcr_python(tmp_path):
    env = ROOT / "scripts" / "calibration_env.sh"
    line = f'set -euo pipefail; source "{env}"; echo "$ROOT|$ROBOT"; calibration_run --help; say hi'
    got = _run(
        ["bash", "-c", line],
        tmp_path,
        PCR_PYTHON=sys.executable,
    )
    assert got.returncode == 0, got.stderr
    root, robot = got.stdout.splitlines()[0].split("|")
    assert Path(root) == ROOT and Path(robot) == ROOT / "config" / "calibrated_mismatch.yaml"
    assert "{record,evaluate,report,ann,timing}" in got.stdout
    assert re.search(r"^\[bash\] hi \(\d+s, load \d+\.\d+\)$", got.stderr, re.M), got.stderr

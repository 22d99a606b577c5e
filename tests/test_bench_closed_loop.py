"""``pcr bench closed-loop`` runs end to end (one short run) and reports what it claims; bad options are
refused (the CLI's entry function in this process: cli_run.pcr_inline). No accuracy or timing
thresholds here: the numbers live in the benchmark (docs/closed_loop.md)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_run import pcr_inline

pytestmark = pytest.mark.process

PCR = [sys.executable, "-m", "pcr_core.cli.main"]


def _pcr(*args, timeout=300):
    return subprocess.run(
        PCR + list(args),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
        cwd=Path(__file__).resolve().parents[1],
    )


def test_bench_closed_loop_short_run_json(tmp_path):
    res = _pcr(
        "bench",
        "closed-loop",
        "--plants",
        "mismatch",
        "--paths",
        "tilt_circle",
        "--controllers",
        "physics",
        "--cycles",
        "1",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout)
    (row,) = out["rows"]
    assert row["ok"] and row["plant"] == "mismatch" and row["path"] == "tilt_circle"
    assert row["samples"] > 0 and row["orientation_samples"] > 0
    assert 0 <= row["rms_m"] <= row["max_m"] and 0 <= row["orientation_rms_deg"] <= row["orientation_max_deg"]
    assert row["last_cycle_rms_m"] >= 0 and Path(row["csv"]).is_file()
    assert out["plots"] and all(Path(p).is_file() for p in out["plots"])
    assert len(out["environment"]["load_average_before"]) == 3
    assert json.loads((tmp_path / "closed_loop.json").read_text())["rows"][0]["controller"] == "physics"


@pytest.mark.parametrize(
    "args", [["--controllers", "pid"], ["--paths", "square"], ["--plants", "nowhere.yaml"], ["--cycles", "0"]]
)
def test_bench_closed_loop_refuses_bad_options(args, tmp_path):
    res = pcr_inline("bench", "closed-loop", "--out", str(tmp_path), *args)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "error" in res.stderr

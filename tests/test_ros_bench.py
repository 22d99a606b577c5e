"""``pcr bench ros`` runs end to end (short) and reports what it claims; bad options are refused (the
CLI's entry function in this process: cli_run.pcr_inline). No timing thresholds here: the numbers
live in the benchmark (README)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from cli_run import pcr_inline

pytestmark = [pytest.mark.ros, pytest.mark.process]

PCR = [sys.executable, "-m", "pcr_core.cli.main"]


def _pcr(*args, timeout=1800):  # generous: two node start-ups at load 30 take minutes
    return subprocess.run(
        PCR + list(args),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"),
        cwd=Path(__file__).resolve().parents[1],
    )


def test_bench_ros_short_run_json():
    res = _pcr("bench", "ros", "--rates", "200", "--duration", "0.5", "--sim-rate", "200", "--json")
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout)
    rows = out["inverse_latency"]
    assert [r["path"] for r in rows] == ["point", "stamped"]
    for r in rows:
        assert r["rate_hz"] == 200.0 and r["sent"] == 100
        assert r["received"] + r["dropped"] == r["sent"] and r["received"] > 0
        if r["median_ms"] is not None:
            assert 0 < r["median_ms"] <= r["p99_ms"] <= r["max_ms"]
        assert r["node_compute_ms"] is None or r["node_compute_ms"] > 0
    sim = out["simulator"]
    assert sim["in_process_warm_solve_hz"] > 0 and sim["node_commands"] == 100
    assert 0 < sim["node_answered"] <= sim["node_commands"]
    assert out["environment"]["cpus"] >= 1


@pytest.mark.parametrize("args", [["--rates", "fast"], ["--rates", "0"], ["--duration", "-1"]])
def test_bench_ros_refuses_bad_options(args):
    res = pcr_inline("bench", "ros", *args)
    assert res.returncode == 2 and "pcr: error" in res.stderr, res.stderr


def test_bench_jitter_short_run_json():
    res = _pcr("bench", "jitter", "--duration", "2", "--rate", "100", "--json")
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout)
    assert out["sent"] == 200 and out["rate_hz"] == 100.0
    assert set(out["streams"]) == {"inverse_node", "simulator_node", "echo"}
    for name, s in out["streams"].items():
        assert 0 < s["received"] <= out["sent"] + 1, (name, s)
        assert s["gap_ms_p50"] <= s["gap_ms_p99"] <= s["gap_ms_p999"] <= s["gap_ms_max"]
    for name in ("inverse_node", "simulator_node"):
        s = out["streams"][name]
        assert s["gc_pauses"] >= 0 and s["exit_code"] == 0 and s["rss_mb_end"] > 0
    assert out["machine_before"]["cpu_count"] >= 1


@pytest.mark.parametrize("args", [["--duration", "0"], ["--rate", "-5"], ["--mode", "magic"]])
def test_bench_jitter_refuses_bad_options(args):
    res = pcr_inline("bench", "jitter", *args)
    assert res.returncode == 2 and "error" in res.stderr, res.stderr

"""The physics CLI: ``pcr solve``, ``pcr describe``, ``pcr bench statics|convergence``.

A real subprocess for the torch-free check (the commands in turn in one fresh interpreter); the exit
codes and messages of bad input from the CLI's entry function in this process (cli_run.pcr_inline);
the benchmarks run in-process with tiny sizes to check their output structure only (numbers live in
the benchmark, not in tests).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_run import pcr_inline

from pcr_core import ParallelRobot
from pcr_core.cli.main import main

pytestmark = pytest.mark.process

#: the tensions of the solve compared with the library
T_SOLVE = [5.0, 0.0, 1.0, 0.0, 2.0, 0.0, 3.0, 0.0, 0.0]
#: the physics commands whose imports are checked
PHYSICS_COMMANDS = [
    ("solve", "--tensions", ",".join(map(str, T_SOLVE)), "--json"),
    ("describe", "--json"),
    ("describe", "--robot", "paper"),
    ("solve", "--tensions", "0,0,0,0,0,0,0,0,0", "--robot", "paper"),
]

#: runs the CLI's commands (argv lists, JSON) in turn in one fresh interpreter; after each one, its
#: exit code, stdout and whether torch (or rclpy) is imported by then: a command that imported one
#: shows in its own report (and in every later one)
WRAPPER = """
import contextlib, io, json, sys
from pcr_core.cli.main import main
reports = []
for argv in json.loads(sys.argv[1]):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(argv)
    reports.append({"rc": rc, "stdout": out.getvalue(), "torch": "torch" in sys.modules,
                    "rclpy": "rclpy" in sys.modules})
print(json.dumps(reports))
"""


@pytest.fixture(scope="module")
def physics_runs():
    """{command: report} of PHYSICS_COMMANDS, run in that order in one fresh interpreter."""
    proc = subprocess.run(
        [sys.executable, "-c", WRAPPER, json.dumps(PHYSICS_COMMANDS)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    reports = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(reports) == len(PHYSICS_COMMANDS), reports
    return dict(zip(PHYSICS_COMMANDS, reports))


def test_solve_json_matches_library_and_imports_no_torch(physics_runs):
    report = physics_runs[PHYSICS_COMMANDS[0]]
    assert {k: report[k] for k in ("rc", "torch", "rclpy")} == {"rc": 0, "torch": False, "rclpy": False}
    out = json.loads(report["stdout"])
    for key in ("position_m", "rotation", "converged", "iterations", "residual_norm", "solve_time_s"):
        assert key in out
    eq = ParallelRobot.from_preset("accurate").solve(T_SOLVE)
    np.testing.assert_allclose(out["position_m"], eq.position, atol=1e-12)
    np.testing.assert_allclose(out["rotation"], eq.rotation, atol=1e-12)
    assert out["converged"] is True


@pytest.mark.parametrize("command", PHYSICS_COMMANDS[1:], ids=" ".join)
def test_physics_commands_import_no_torch(physics_runs, command):
    report = physics_runs[command]
    assert report["rc"] == 0 and not report["torch"] and not report["rclpy"], report


@pytest.mark.parametrize(
    "tensions",
    ["1,2,3", "1,2,3,4,5,6,7,8,nan", "1,2,3,4,5,6,7,8,25", "1,2,3,4,5,6,7,8,-1", "1,2,3,4,5,6,7,8,x"],
)
def test_solve_bad_input_exits_2_with_message(tensions):
    proc = pcr_inline("solve", f"--tensions={tensions}")
    assert proc.returncode == 2
    assert proc.stderr.startswith("pcr: error:") and "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_solve_text_output_and_config_file(tmp_path, capsys):
    cfg = tmp_path / "robot.yaml"
    cfg.write_text("preset: paper\ntension_max: 15.0\n")
    assert main(["solve", "--tensions", "1,1,1,1,1,1,1,1,1", "--robot", str(cfg)]) == 0
    text = capsys.readouterr().out
    for label in (
        "position (m):",
        "rotation:",
        "converged:",
        "iterations:",
        "residual_norm:",
        "solve_time_s:",
    ):
        assert label in text
    assert main(["solve", "--tensions", "16,1,1,1,1,1,1,1,1", "--robot", str(cfg)]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert main(["describe", "--robot", str(bad)]) == 2
    assert "pcr: error:" in capsys.readouterr().err


def test_solve_not_converged_exits_nonzero(capsys):
    """One Newton step is not enough from rest at the bounds: reported, exit code 1."""
    assert main(["solve", "--tensions", "20,0,0,0,20,0,0,0,20", "--json", "--max-iter", "1"]) == 1
    captured = capsys.readouterr()
    assert json.loads(captured.out)["converged"] is False
    assert "did not converge" in captured.err
    assert main(["solve", "--tensions", "20,0,0,0,20,0,0,0,20", "--max-iter", "0"]) == 2


def test_describe_json(capsys):
    assert main(["describe", "--json", "--robot", "paper"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["config"]["orders"] == {"bend_x": 0, "bend_y": 0, "elongation": 0}
    assert d["derived"]["dof_total"] == 15
    assert d["fingerprint"] == ParallelRobot.from_preset("paper").fingerprint()


def test_bench_statics_structure(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert (
        main(
            ["bench", "statics", "--n", "3", "--batch-n", "20", "--json", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    res = json.loads(capsys.readouterr().out)
    assert res == json.loads(out.read_text())
    assert set(res["presets"]) == {"accurate", "paper"}
    for p in res["presets"].values():
        for solver in ("cold", "warm", "fsolve"):
            assert {"mean_ms", "std_ms", "median_ms", "p95_ms", "converged", "n"} <= set(p[solver])
            assert p[solver]["n"] == 3 and p[solver]["converged"] == 3
        assert p["fsolve"]["max_position_diff_m"] < 1e-6  # the baseline finds the same pose
        assert p["speedup_vs_fsolve"]["median"] > 0
    assert res["batch"]["n"] == 20 and res["batch"]["converged"] == 20
    assert [t["key"] for t in res["targets"]] == [
        "accurate_cold_median_ms",
        "accurate_warm_median_ms",
        "paper_cold_median_ms",
        "accurate_speedup_vs_fsolve",
        "accurate_batch_solves_per_s",
        "accurate_batch_scaling_share",
    ]
    assert res["batch"]["machine_scaling"] > 0 and res["batch"]["scaling_vs_one_thread"] > 0
    assert res["paper_reference_s"] == {"mean": 0.256, "std": 0.470}
    assert main(["bench", "statics", "--n", "2", "--batch-n", "4", "--no-progress"]) == 0
    table = capsys.readouterr().out
    assert "fsolve" in table and "targets:" in table and ("PASS" in table or "FAIL" in table)
    assert main(["bench", "statics", "--n", "0"]) == 2


def test_bench_statics_robots_in_turn(capsys):
    """--robot (repeatable): those robots instead of the presets, each against the first; no targets
    (they are the paper robot's); with --peer-cmd or a bad file: one line, exit 2."""
    six = str(Path(__file__).resolve().parents[1] / "config" / "robots" / "six_leg_one_tendon.yaml")
    args = ["bench", "statics", "--n", "2", "--batch-n", "4", "--json", "--no-progress"]
    assert main(args + ["--robot", "paper", "--robot", six]) == 0
    res = json.loads(capsys.readouterr().out)
    assert list(res["presets"]) == ["paper", "six_leg_one_tendon"]
    paper, six_leg = res["presets"].values()
    assert (paper["legs"], paper["tensions"], six_leg["legs"], six_leg["tensions"]) == (3, 9, 6, 6)
    assert paper["warm_vs_first"]["median"] == 1.0 and six_leg["warm_vs_first"]["median"] > 0
    assert six_leg["warm"]["converged"] == 2 and six_leg["cold"]["converged"] == 2
    assert res["targets"] == [] and res["all_pass"] is None and res["batch"]["preset"] == "paper"
    assert main(["bench", "statics", "--n", "2", "--batch-n", "4", "--no-progress", "--robot", six]) == 0
    assert "targets: none" in capsys.readouterr().out
    peer = f"{sys.executable} -c \"print('Solution rate: 2000 Hz')\""
    assert main(args + ["--robot", "paper", "--peer-cmd", peer]) == 2
    assert main(args + ["--robot", "no_such_robot.yaml"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--peer-cmd" in err[0] and "--robot" in err[1]


def test_bench_statics_peer_pairs(capsys):
    """--peer-cmd: any executable printing 'Solution rate: <Hz>' is alternated with our warm solves;
    the ratio is ours / peer per solve, its median over the pairs, and it joins the targets."""
    peer = f"{sys.executable} -c \"print('Solution rate: 2000 Hz')\""
    assert (
        main(
            ["bench", "statics", "--n", "2", "--batch-n", "4", "--json", "--no-progress", "--peer-cmd", peer]
        )
        == 0
    )
    m = json.loads(capsys.readouterr().out)["peer"]["measured"]
    assert len(m["runs"]) == 3 and all(r["peer_us"] == 500.0 for r in m["runs"])
    assert all(r["converged"] == r["solves"] >= m["steps"] for r in m["runs"])
    assert m["side_by_side"] == (len(os.sched_getaffinity(0)) >= 2)
    assert m["ratio_wall"] == pytest.approx(np.median([r["ours_wall_us"] / 500.0 for r in m["runs"]]))
    broken = f"{sys.executable} -c \"print('no rate')\""
    assert (
        main(["bench", "statics", "--n", "2", "--batch-n", "4", "--no-progress", "--peer-cmd", broken]) == 0
    )
    assert "gave no 'Solution rate'" in capsys.readouterr().out


def test_bench_statics_peer_robot_cold(capsys):
    """--peer-robot FILE --peer-tensions LIST: our side is the cold solve of that robot (a single
    robot file: its rod), reported against the cold target; bad tensions are one line, exit 2."""
    peer = f"{sys.executable} -c \"print('Solution rate: 100 Hz')\""
    robot = os.path.join(os.path.dirname(__file__), "..", "config", "robots", "till_helical.yaml")
    args = ["bench", "statics", "--n", "2", "--batch-n", "4", "--no-progress", "--peer-cmd", peer]
    assert main([*args, "--json", "--peer-robot", robot, "--peer-tensions", "15,0,0,0"]) == 0
    res = json.loads(capsys.readouterr().out)
    m = res["peer"]["measured"]
    assert m["ours"] == "till_helical cold" and m["converged"] and m["iterations"] >= 1
    assert len(m["runs"]) == 3 and all(r["converged"] == r["solves"] >= 20 for r in m["runs"])
    assert m["ratio_wall"] == pytest.approx(np.median([r["ours_wall_us"] / 1e4 for r in m["runs"]]))
    assert [t["value"] for t in res["targets"] if t["key"] == "peer_ratio_cold_wall"] == [m["ratio_wall"]]
    assert main([*args, "--peer-robot", robot, "--peer-tensions", "15,0,0"]) == 2
    assert "--peer-tensions needs 4 tensions" in capsys.readouterr().err
    assert main(["bench", "statics", "--peer-robot", robot, "--peer-tensions", "15,0,0,0"]) == 2


def test_bench_convergence_structure(capsys):
    assert main(["bench", "convergence", "--n", "2", "--json", "--no-progress"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["n_tensions"] == 2 + 17 and res["reference_converged"] == res["n_tensions"]
    cases = {r["case"]: r for r in res["position_vs_reference"]}
    assert any(c.startswith("paper") for c in cases) and any(c.startswith("accurate") for c in cases)
    for r in res["position_vs_reference"]:
        assert 0.0 <= r["median_mm"] <= r["max_mm"]
    orders = [r["order"] for r in res["bisshopp_drucker"]]
    assert orders == list(range(7))
    errs = [abs(r["alpha1"]["err_deflection"]) for r in res["bisshopp_drucker"]]
    assert errs[0] > 0.2 and errs[-1] < 2e-3


def test_render_writes_the_robot_picture(tmp_path, capsys):
    out = tmp_path / "robot.png"
    assert main(["render", "--tensions", "20,0,0,0,4,0,0,4,0", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    eq = ParallelRobot.from_preset("accurate").solve([20, 0, 0, 0, 4, 0, 0, 4, 0])
    assert f"{eq.position[0] * 1e3:.2f}" in capsys.readouterr().out
    assert main(["render", "--tensions", "1,2,3", "--out", str(tmp_path / "x.png")]) == 2
    assert not (tmp_path / "x.png").exists()

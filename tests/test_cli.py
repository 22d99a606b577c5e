"""The ``pcr`` command line as a user meets it: command discovery, the layering (pcr_core knows no ROS),
and the rough edges (negative numbers, units, broken pipes, early refusals). The CLI's answers (exit
code, stderr, files) come from its entry function in this process (cli_run.pcr_inline); real
processes (the installed console script) where the process is the point: start-up imports, pipes,
signals, and one command of each family as a user runs it."""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest
from cli_run import console_script, pcr_inline, pcr_process

from pcr_core.cli.main import ENTRY_POINT_GROUP, build_parser, join_negative_values, main

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(proc, *words):
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert err.startswith("pcr: error:") and "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


# ------------------------------------------------------------------------------ discovery, layering
def test_commands_come_from_the_entry_point_group():
    """setup.py's pcr.commands are the ones installed, and the parser has each one's commands."""
    text = (ROOT / "setup.py").read_text()
    declared = {
        line.split("=")[0].strip().strip('"')
        for line in text.split('"pcr.commands": [')[1].split("]")[0].splitlines()
        if "=" in line
    }
    installed = {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}
    assert declared and declared <= set(installed), (
        f"entry points {declared - set(installed)} not installed: re-run ./run.sh setup"
    )
    assert installed["ros"] == "pcr_ros.cli:register"  # the ROS package registers `pcr bench ros`
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name in (
        "solve",
        "describe",
        "workspace",
        "generate",
        "train",
        "evaluate",
        "inverse",
        "warmup",
        "bench",
    ):
        assert name in commands
    assert {"statics", "convergence", "inverse", "ann", "ros"} <= set(commands["bench"].pcr_commands.choices)


def _imports(path: Path):
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            yield str(node.args[0].value)


def test_pcr_core_never_imports_ros():
    offenders = [
        (str(p.relative_to(ROOT)), name)
        for p in (ROOT / "pcr_core").rglob("*.py")
        for name in _imports(p)
        if name.split(".")[0] in ("pcr_ros", "rclpy")
    ]
    assert offenders == []


def test_every_pcr_core_module_imports_without_ros():
    """Importing every module of pcr_core loads neither rclpy nor pcr_ros."""
    code = """
import importlib, pkgutil, sys, json
import pcr_core
mods = [m.name for m in pkgutil.walk_packages(pcr_core.__path__, "pcr_core.")]
for m in mods:
    try:
        importlib.import_module(m)
    except ModuleNotFoundError as exc:  # training modules need torch by design ([train] extra)
        if exc.name != "torch":
            raise
print(json.dumps({"n": len(mods), "loaded": sorted(k for k in ("rclpy", "pcr_ros") if k in sys.modules)}))
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["n"] > 10
    assert out["loaded"] == []


def test_version_and_help_are_fast_and_light():
    """--version from the entry function; --help from the installed console script (a real process:
    every command family discovered and registered at its start-up, nothing on stderr)."""
    proc = pcr_inline("--version")
    assert proc.returncode == 0 and proc.stdout.startswith("pcr ")
    from pcr_core import __version__

    assert __version__ in proc.stdout
    proc = pcr_process("--help")
    assert proc.returncode == 0 and "inverse" in proc.stdout and proc.stderr == ""


# ------------------------------------------------------------------------------------ arguments
def test_leading_minus_values_join_their_option():
    assert join_negative_values(["inverse", "--target", "-0.004,0,0.297", "--json"]) == [
        "inverse",
        "--target=-0.004,0,0.297",
        "--json",
    ]
    assert join_negative_values(["solve", "--tensions", "-1,2,3", "--max-iter", "3"]) == [
        "solve",
        "--tensions=-1,2,3",
        "--max-iter",
        "3",
    ]
    assert join_negative_values(["x", "--min-tension", "-5e-1"]) == ["x", "--min-tension=-5e-1"]
    assert join_negative_values(["x", "-h"]) == ["x", "-h"]
    assert join_negative_values(["x", "--json", "--target", "1,2,3"]) == ["x", "--json", "--target", "1,2,3"]


def test_inverse_physics_leading_minus_target_json():
    """The installed console script (the learning family's real process), a leading-minus target."""
    proc = pcr_process("inverse", "--target", "-0.004,-0.003,0.297", "--mode", "physics", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["target_m"] == [-0.004, -0.003, 0.297]
    assert out["reachable"] and out["error_mm"] < 1e-3
    assert all(k == k.lower() for k in out)


def test_solve_negative_tension_is_a_clear_error_not_an_option():
    one_line_error(pcr_inline("solve", "--tensions", "-1,0,0,0,0,0,0,0,0"), "tension")


@pytest.mark.parametrize("target", ["4,-3,297", "1e6,0,0.296"])
def test_target_in_millimetres_gets_a_units_hint(target):
    err = one_line_error(pcr_inline("inverse", "--target", target, "--mode", "physics"), "metres")
    if target == "4,-3,297":
        assert "--target 0.004,-0.003,0.297" in err
    else:  # a million metres is no millimetre typo: no conversion suggested
        assert "Millimetres" not in err and "far beyond the robot" in err


@pytest.mark.parametrize("mode", ["physics", "ann+refine", "ann"])
def test_far_target_refused_with_its_distance(mode):
    """As inverse_node (same facade): outside the workspace -> refused, saying how far outside."""
    err = one_line_error(pcr_inline("inverse", "--target", "0.1,0,0.296", "--mode", mode), "outside", mode)
    if mode != "ann":
        assert "mm outside the reachable workspace" in err


def test_workspace_min_tension_outside_the_box_is_refused_at_once(tmp_path):
    """The first through the installed console script (the workspace family's real process)."""
    for value, run in (("30", pcr_process), ("20", pcr_inline), ("-5", pcr_inline)):
        one_line_error(run("workspace", "--min-tension", value, "--out", str(tmp_path)), "--min-tension")
        assert not (tmp_path / "workspace.npz").exists()


def test_empty_robot_file_and_unknown_robot(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("\n")
    one_line_error(pcr_inline("describe", "--robot", str(empty)), "empty")
    one_line_error(pcr_inline("describe", "--robot", "nonsense"), "neither a preset")


def test_generate_workers_zero_refused(tmp_path):
    one_line_error(
        pcr_inline("generate", "--n", "10", "--workers", "0", "--out", str(tmp_path / "d"), "--no-progress"),
        "--workers",
    )
    assert not (tmp_path / "d").exists()


def test_evaluate_negative_fresh_refused_before_any_work(tmp_path):
    """Refused before the model is even loaded: the message is about --fresh, not the missing file."""
    one_line_error(
        pcr_inline(
            "evaluate",
            "--fresh",
            "-3",
            "--model",
            str(tmp_path / "missing.npz"),
            "--out",
            str(tmp_path / "e"),
        ),
        "--fresh",
    )
    assert not (tmp_path / "e").exists()


def test_garbage_model_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "garbage.npz"
    bad.write_bytes(b"this is not a model" * 20)
    err = one_line_error(pcr_inline("inverse", "--target", "0,0,0.297", "--model", str(bad)))
    assert "allow_pickle" not in err


def test_train_without_torch_names_the_extra(tmp_path):
    """A torch-less install: `pcr train` says which extra to install (torch hidden by a meta-path hook)."""
    code = """
import sys
class NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
sys.meta_path.insert(0, NoTorch())
from pcr_core.cli.main import main
sys.exit(main(sys.argv[1:]))
"""
    proc = subprocess.run(
        [sys.executable, "-c", code, "train", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    # any install (pip: pcr_ros / pcr-ros, colcon: pcr-ros, a clone on PYTHONPATH): the plain pip line and
    # the rosdep key work everywhere, whatever the distribution is called
    one_line_error(proc, "pip install torch==2.13.0", "python3-torch")


# ---------------------------------------------------------------------------------- broken pipes
@pytest.mark.parametrize("args", [["describe", "--json"], ["--help"]])
def test_output_into_a_closed_pipe_ends_quietly(args):
    """``pcr describe --json | head -0``: the reader is gone before the first write; no traceback."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(
            [*console_script(), *args],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
    finally:
        os.close(write_end)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == (0 if args == ["--help"] else 141)  # argparse's help ignores a gone reader


def _keys(obj):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield k
            yield from _keys(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _keys(v)


@pytest.mark.parametrize(
    "command",
    [
        ["solve", "--tensions", "1,1,1,1,1,1,1,1,1"],
        ["inverse", "--target", "0.001,0.002,0.297", "--mode", "physics"],
        ["inverse", "--target", "0.001,0.002,0.297", "--check"],
        ["workspace", "--n-directions", "20", "--n-random", "50"],
        ["warmup"],
        ["describe"],
    ],
)
def test_json_key_style_is_one_convention(command, tmp_path, capsys):
    """snake_case keys, units as lower-case suffixes (tensions_n, position_m, volume_mm3)."""
    if command[0] == "workspace":
        command = command + ["--out", str(tmp_path)]
    assert main(command + ["--json"]) == 0
    keys = set(_keys(json.loads(capsys.readouterr().out)))
    assert keys and all(re.fullmatch(r"[a-z0-9_]+", k) for k in keys), sorted(
        k for k in keys if k != k.lower()
    )
    if command[0] in ("solve", "inverse"):
        assert "tensions_n" in keys and "position_m" in keys


def test_warmup_compiles_once_and_notes_it(tmp_path, monkeypatch):
    """`pcr warmup` leaves a stamp of what it compiled; a changed kernel source invalidates it."""
    from pcr_core import warmup

    proc = pcr_process("warmup", "--json", timeout=900)  # the installed console script
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["needs_compile_after"] is False and out["total_s"] > 0
    assert not warmup.needs_compile()
    assert {p.name for p in warmup.kernel_sources()} >= {"closed_chain.py", "rod.py", "kernels.py"}
    # another fingerprint, the same module sources: a compile is due, no cache file is stale
    stamp = tmp_path / "stamp"
    stamp.write_text("0000\n" + json.dumps(warmup.source_hashes()) + "\n")
    monkeypatch.setattr(warmup, "stamp_path", lambda: stamp)
    assert warmup.needs_compile() and warmup.stale_cache_files(warmup.recorded_sources()) == []
    logs = []
    monkeypatch.setattr(
        warmup, "compile_kernels", lambda progress=None: stamp.write_text(warmup.kernels_fingerprint())
    )
    assert warmup.ensure_compiled(logs.append) is True and "compiling the numba kernels" in logs[0]
    assert warmup.ensure_compiled(logs.append) is False and len(logs) == 2, logs


#: words that belong to the project's tracker or this machine, not to a user's page
INTERNAL = re.compile(r"\bissues? ?#?\d+\b|/(?:work|root|home)/|shared/paper|shared/design", re.IGNORECASE)


def _groups() -> set:
    """The commands that are groups of verbs (bench, ros, calibrate): their verbs take the options."""
    choices = build_parser()._subparsers._group_actions[0].choices
    return {name for name, sub in choices.items() if getattr(sub, "pcr_commands", None) is not None}


def _all_help_texts():
    parser = build_parser()
    yield "pcr", parser.format_help()
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        yield name, sub.format_help()
        for bname, bsub in getattr(getattr(sub, "pcr_commands", None), "choices", {}).items():
            yield f"{name} {bname}", bsub.format_help()  # the verbs of a group (bench, ros)


def test_user_facing_text_has_no_internal_words():
    """README, docs, msgs_doc, the shipped parameter file and every `pcr ... --help` speak to users:
    no tracker numbers, no machine paths."""
    texts = {
        str(p.relative_to(ROOT)): p.read_text()
        for p in [
            ROOT / "README.md",
            *sorted((ROOT / "docs").glob("*.md")),
            *sorted((ROOT / "msgs_doc").glob("*.md")),
        ]
    }
    texts.update({p: (ROOT / p).read_text() for p in ("config/pcr_params.yaml", "launch/pcr.launch.py")})
    texts.update({f"pcr {k} --help": v for k, v in _all_help_texts()})
    found = {name: INTERNAL.findall(text) for name, text in texts.items() if INTERNAL.search(text)}
    assert not found, found


def test_documented_regeneration_command_reproduces_the_shipped_models_dataset(tmp_path):
    """The documented one command for the shipped default model (docs/learning.md): its
    `pcr generate` step, run now, gives the dataset the model records (bit-exact fingerprint, or the
    same content within dataset_file.CONTENT_ATOL when a solver change moved results in the last bits)."""
    import shlex

    from pcr_core import InverseModel
    from pcr_core.dataset_file import load_dataset
    from pcr_core.learning.evaluation import check_training_dataset

    doc = (ROOT / "docs" / "learning.md").read_text()
    block = (
        doc.split("### Regenerate the shipped default model", 1)[1]
        .split("```bash\n", 1)[1]
        .split("```", 1)[0]
    )
    steps = [
        shlex.split(s.strip().rstrip("\\").strip())
        for s in block.replace("&& \\\n", "\n").splitlines()
        if s.strip()
    ]
    assert [s[:2] for s in steps] == [["pcr", "generate"], ["pcr", "train"], ["pcr", "evaluate"]], steps
    assert "pcr_core/models/default" in steps[1]
    generate = steps[0][1:]
    out = generate[generate.index("--out") + 1]
    assert steps[1][2] == out  # train reads what generate wrote
    generate[generate.index("--out") + 1] = str(tmp_path / "data")
    model = InverseModel.load()
    recorded = model.metadata["dataset"]
    args = build_parser().parse_args(generate)
    assert (args.n, args.seed, args.mode, args.robot) == (
        recorded["n_samples"],
        recorded["seed"],
        recorded["mode"],
        recorded["preset"],
    )
    proc = pcr_inline(*generate, "--no-progress")
    assert proc.returncode == 0, proc.stderr
    how = check_training_dataset(model, load_dataset(tmp_path / "data"))
    assert how.startswith(("fingerprint", "content")), how


def test_node_compiles_first_with_a_log_line_and_honours_ctrl_c(tmp_path):
    """A node whose kernels are stale says so before anything else and compiles before ROS starts;
    Ctrl-C during the compile ends it at once, cleanly (no RCLError traceback)."""
    import signal

    pytest.importorskip("rclpy")
    from pcr_ros.bench.harness import executable

    env = dict(os.environ, PCR_WARMUP_STAMP=str(tmp_path / "stale.stamp"), ROS_DOMAIN_ID="231")
    proc = subprocess.Popen(
        [str(executable("simulator_node"))],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=ROOT,
    )
    first = proc.stdout.readline()
    assert "compiling the numba kernels" in first, first
    proc.send_signal(signal.SIGINT)
    rest = proc.communicate(timeout=60)[0]
    assert "Traceback" not in rest and "RCLError" not in rest, rest
    assert proc.returncode in (0, -signal.SIGINT, 130), (proc.returncode, rest)
    assert "ready" not in rest


@pytest.mark.parametrize("exe", ["inverse_node", "trajectory_node"])
def test_node_help_into_a_closed_pipe_ends_quietly(exe):
    pytest.importorskip("rclpy")
    from pcr_ros.bench.harness import executable

    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(
            [str(executable(exe)), "--help"],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
            cwd=ROOT,
        )
    finally:
        os.close(write_end)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr


def test_every_command_takes_json():
    """The README promises `--json` on every command."""
    parser = build_parser()
    missing = [
        name
        for name, text in _all_help_texts()
        if name != "pcr" and name not in _groups() and "--json" not in text
    ]
    assert not missing, missing
    assert {"bench", "ros", "calibrate"} <= _groups()
    assert parser.parse_args(["render", "--json"]).json

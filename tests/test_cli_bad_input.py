"""Bad input on the ``pcr`` command line (issue 20): unwritable outputs, unreadable, binary or empty
input files, a truncated recording, out-of-range numbers. Each is one clear line on stderr, exit
code 2, and nothing written. The exit code, stderr and the files left behind come from the CLI's
entry function in this process (cli_run.pcr_inline: warnings and log records on stderr as in a
fresh interpreter); the Dask case runs the installed console script, since Dask reads its
connect timeout from the environment once, when it is first imported."""

from __future__ import annotations

import json
import os
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest
from cli_run import pcr_inline as pcr
from cli_run import pcr_process

# a light install (colcon, pip without extras): pcr train says "needs PyTorch" before it reads its arguments
NO_TORCH = pytest.mark.skipif(find_spec("torch") is None, reason="torch not installed")
NO_DASK = pytest.mark.skipif(find_spec("distributed") is None, reason="dask[distributed] not installed")

pytestmark = pytest.mark.process

PNG = b"\x89PNG\r\n\x1a\n"


def one_line_error(proc, *words):
    """Exit code 2, exactly one stderr line starting 'pcr: error:' that holds every word."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert err.startswith("pcr: error:") and "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    for w in words:
        assert str(w) in err, err
    return err


def files_under(path: Path) -> set:
    return {p.relative_to(path) for p in path.rglob("*")}


def tracking_csv(path: Path) -> Path:
    t = np.linspace(0, 1, 21)
    target = np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), 0.295 + 0.002 * t]
    np.savetxt(
        path,
        np.c_[t, target, target + 1e-4],
        delimiter=",",
        comments="",
        header="time_s,target_x_m,target_y_m,target_z_m,measured_x_m,measured_y_m,measured_z_m",
    )
    return path


def tracking_bag(folder: Path, n: int = 200) -> Path:
    """A rosbag2 MCAP recording of ``n`` platform_position / tracking_error pairs (rosbags' writer,
    the one the recorder uses); returns its .mcap file."""
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import StoragePlugin, Writer

    from pcr_ros.messages import typestore

    store = typestore()
    types = store.types
    point_t, error_t = types["geometry_msgs/msg/PointStamped"], types["geometry_msgs/msg/Vector3Stamped"]
    writer = Writer(folder, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    c_pos = writer.add_connection("/platform_position", point_t.__msgtype__, typestore=store)
    c_err = writer.add_connection("/tracking_error", error_t.__msgtype__, typestore=store)
    for i in range(n):
        stamp = types["builtin_interfaces/msg/Time"](sec=1, nanosec=i * 1_000_000)
        header = types["std_msgs/msg/Header"](stamp=stamp, frame_id="pcr_base")
        pos = point_t(header=header, point=types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.29 + 1e-5 * i))
        err = error_t(header=header, vector=types["geometry_msgs/msg/Vector3"](x=1e-5, y=0.0, z=0.0))
        writer.write(c_pos, i * 1_000_000, store.serialize_cdr(pos, point_t.__msgtype__))
        writer.write(c_err, i * 1_000_000 + 1, store.serialize_cdr(err, error_t.__msgtype__))
    writer.close()
    return next(folder.glob("*.mcap"))


# ------------------------------------------------------------------------------ unwritable outputs
UNWRITABLE = {
    "render": lambda f, tmp: ["render", "--out", f / "robot.png"],
    "workspace": lambda f, tmp: ["workspace", "--out", f, "--n-directions", "8", "--n-random", "0"],
    "evaluate": lambda f, tmp: [
        "evaluate",
        "--out",
        f,
        "--fresh",
        "3",
        "--timing-samples",
        "1",
        "--batch",
        "10",
        "--no-progress",
    ],
    "generate": lambda f, tmp: ["generate", "--out", f, "--n", "4", "--workers", "1", "--no-progress"],
    "train": lambda f, tmp: ["train", tmp / "no_dataset", "--out", f / "model"],
    "bench statics": lambda f, tmp: ["bench", "statics", "--n", "1", "--batch-n", "1", "--out", f / "r.json"],
    "plot-run": lambda f, tmp: ["plot-run", tracking_csv(tmp / "run.csv"), "--out", f / "p.png"],
}


@pytest.mark.parametrize(
    "command", [pytest.param(c, marks=NO_TORCH) if c == "train" else c for c in sorted(UNWRITABLE)]
)
def test_unwritable_output_is_refused_before_any_work(command, tmp_path):
    """--out below (or onto) a regular file: one line naming the flag, and no file written anywhere."""
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder\n")
    args = UNWRITABLE[command](blocker, tmp_path)
    before = files_under(tmp_path)
    one_line_error(pcr(*args), "--out", blocker)
    assert files_under(tmp_path) == before
    assert blocker.read_text() == "not a folder\n"


def test_figure_out_folder_writes_inside_it_and_a_bare_name_is_refused(tmp_path):
    """--out DIR writes DIR/robot.png (never DIR.png); --out pic (no picture ending) is refused at once."""
    folder = tmp_path / "pics"
    folder.mkdir()
    res = pcr("render", "--out", folder, "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert Path(out["plot"]) == folder / "robot.png"
    assert (folder / "robot.png").read_bytes()[:8] == PNG
    assert not (tmp_path / "pics.png").exists()
    one_line_error(pcr("render", "--out", tmp_path / "pic"), "--out", ".png")
    assert files_under(tmp_path) == {Path("pics"), Path("pics/robot.png")}


def test_plot_run_out_folder(tmp_path):
    csv = tracking_csv(tmp_path / "run.csv")
    folder = tmp_path / "figs"
    folder.mkdir()
    res = pcr("plot-run", csv, "--out", folder, "--json")
    assert res.returncode == 0, res.stderr
    assert Path(json.loads(res.stdout)["plot"]) == folder / "run_tracking.png"
    assert (folder / "run_tracking.png").read_bytes()[:8] == PNG


# ------------------------------------------------------------------------------ unreadable inputs
def test_binary_robot_file_is_one_clear_line(tmp_path):
    binary = tmp_path / "robot.yaml"
    binary.write_bytes(bytes(range(256)) * 8)
    one_line_error(pcr("describe", "--robot", binary), "binary")


def test_model_path_that_is_a_folder_is_not_called_a_corrupt_npz(tmp_path):
    (tmp_path / "m" / "model.npz").mkdir(parents=True)
    err = one_line_error(pcr("inverse", "--target", "0,0,0.297", "--model", tmp_path / "m"), "a folder")
    assert "corrupt or truncated" not in err and "no zip archive" not in err and "does not exist" not in err


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file without read permission")
def test_unreadable_model_is_not_called_a_non_npz(tmp_path):
    from pcr_core import InverseModel
    from pcr_core.learning.model_file import resolve_model_path

    locked = tmp_path / "model.npz"
    locked.write_bytes(resolve_model_path(InverseModel.load(None).path).read_bytes())
    locked.chmod(0)
    err = one_line_error(pcr("inverse", "--target", "0,0,0.297", "--model", locked), "cannot read")
    assert "no zip archive" not in err


@pytest.mark.parametrize("command", [pytest.param("train", marks=NO_TORCH), "evaluate"])
def test_empty_folder_is_no_dataset(command, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    args = ["train", empty, "--out", out] if command == "train" else ["evaluate", "--data", empty]
    if command == "evaluate":
        args += ["--out", out, "--fresh", "1", "--no-plots"]
    one_line_error(pcr(*args), empty, "manifest.json")
    assert not out.exists()


def test_plot_run_empty_folder_truncated_mcap_and_unfinished_bag(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(pcr("plot-run", empty), "empty folder")
    mcap = tracking_bag(tmp_path / "bag")
    good = pcr("plot-run", mcap, "--out", tmp_path / "good.png", "--json")
    assert good.returncode == 0 and json.loads(good.stdout)["samples"] == 200, good.stderr
    # a recorder killed before close(): the .mcap without metadata.yaml is still read
    (tmp_path / "bag" / "metadata.yaml").unlink()
    unfinished = pcr("plot-run", tmp_path / "bag", "--out", tmp_path / "u.png", "--json")
    assert unfinished.returncode == 0 and json.loads(unfinished.stdout)["samples"] == 200, unfinished.stderr
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    for arg in (mcap, tmp_path / "bag"):
        one_line_error(pcr("plot-run", arg, "--out", tmp_path / "t.png"), "truncated")
    assert not (tmp_path / "t.png").exists()


# ------------------------------------------------------------------------------ numbers
def test_huge_target_is_one_line_without_a_numpy_warning():
    err = one_line_error(pcr("inverse", "--target", "1e308,0,0", "--mode", "physics"), "metres")
    assert "RuntimeWarning" not in err


def test_evaluate_fresh_zero_refused_before_any_work(tmp_path):
    one_line_error(pcr("evaluate", "--fresh", "0", "--out", tmp_path / "e"), "--fresh", ">= 1")
    assert not (tmp_path / "e").exists()


@NO_TORCH
@NO_DASK
def test_failed_generate_leaves_no_folder_and_numbers_are_checked_first(tmp_path, monkeypatch):
    """A scheduler that does not answer: the folders the run created are gone (no manifest of an
    unstarted dataset); --margin and the bench ann sizes are refused before any work."""
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT", "2s")  # Dask's own setting (30 s)
    out = tmp_path / "new" / "data"
    one_line_error(
        pcr_process(
            "generate", "--n", "4", "--out", out, "--scheduler", "tcp://127.0.0.1:1", "--no-progress"
        ),
        "tcp://127.0.0.1:1",
    )
    assert list(tmp_path.iterdir()) == []
    one_line_error(pcr("train", tmp_path / "none", "--margin", "nan", "--out", tmp_path / "m"), "--margin")
    for flag in ("--single", "--batch", "--physics"):
        one_line_error(pcr("bench", "ann", flag, "0"), flag, ">= 1")
    assert list(tmp_path.iterdir()) == []

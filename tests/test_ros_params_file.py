"""A node started with a missing, unreadable or broken ``--params-file``, or with a parameter of the
wrong type in it: one clear line on stderr and exit code 2, as every other start-up error (issue 20).
Real executables (found like ``ros2 run`` does), real rcl argument parsing."""

from __future__ import annotations

import subprocess

import pytest

from pcr_ros.bench.harness import executable, random_domain_id, ros_env

pytestmark = pytest.mark.ros


def start(name: str, *ros_args, timeout: float = 600):
    return subprocess.run(
        [str(executable(name)), "--ros-args", *map(str, ros_args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ros_env(random_domain_id()),
        stdin=subprocess.DEVNULL,
    )


def one_line_startup_error(proc, name: str, *words) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert "Traceback" not in err and "Traceback" not in proc.stdout, err
    lines = [line for line in err.splitlines() if line.startswith(f"{name}: error:")]
    assert len(lines) == 1 and len(err.splitlines()) == 1, err
    for w in words:
        assert str(w) in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("name", ["inverse_node", "simulator_node"])
def test_missing_params_file(name, tmp_path):
    missing = tmp_path / "missing.yaml"
    one_line_startup_error(start(name, "--params-file", missing), name, missing, "no such file")


def test_params_file_with_invalid_yaml(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("inverse_node:\n  ros__parameters:\n    mode: [ann\n    max_slew_rate: 100.0\n")
    one_line_startup_error(start("inverse_node", "--params-file", bad), "inverse_node", bad, "invalid YAML")


def test_params_file_that_is_a_folder_or_no_parameter_file(tmp_path):
    one_line_startup_error(start("inverse_node", "--params-file", tmp_path), "inverse_node", "folder")
    plain = tmp_path / "list.yaml"
    plain.write_text("- 1\n- 2\n")
    one_line_startup_error(
        start("inverse_node", "--params-file", plain), "inverse_node", "not a ROS parameter file"
    )


def test_params_file_with_a_parameter_of_the_wrong_type(tmp_path):
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text('inverse_node:\n  ros__parameters:\n    max_slew_rate: "fast"\n')
    one_line_startup_error(start("inverse_node", "--params-file", wrong), "inverse_node", "max_slew_rate")


def test_integer_for_a_double_parameter_says_how_to_write_it(tmp_path):
    """`max_slew_rate: 100` in YAML is an integer, which rclpy refuses for a double parameter."""
    f = tmp_path / "int.yaml"
    f.write_text("inverse_node:\n  ros__parameters:\n    max_slew_rate: 100\n")
    one_line_startup_error(
        start("inverse_node", "--params-file", f), "inverse_node", "max_slew_rate", "100.0"
    )

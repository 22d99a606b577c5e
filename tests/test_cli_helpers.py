"""The pure pieces behind the command-line checks (no subprocess, no DDS): output paths checked before
any work, params-file checks of a node's start-up, and the helpers of ``pcr ros send`` / ``echo``."""

from __future__ import annotations

from pathlib import Path

import pytest

from pcr_core.cli.common import FIGURE_SUFFIXES, output_dir, output_file
from pcr_core.errors import PCRInputError
from pcr_ros.runtime import StartupError, check_params_file, params_files


# ------------------------------------------------------------------------------ output paths
def test_output_file_in_a_new_folder_creates_nothing(tmp_path):
    out = output_file(tmp_path / "a" / "b" / "pic.png", suffixes=FIGURE_SUFFIXES)
    assert out == tmp_path / "a" / "b" / "pic.png" and list(tmp_path.iterdir()) == []


def test_output_file_folder_means_the_default_name_inside(tmp_path):
    assert output_file(tmp_path, default_name="robot.png") == tmp_path / "robot.png"
    assert output_file(f"{tmp_path}/new/", default_name="robot.png") == tmp_path / "new" / "robot.png"
    with pytest.raises(PCRInputError, match="an existing folder"):
        output_file(tmp_path)


@pytest.mark.parametrize("name", ["pic", "pic.txt", "pic.PNGX"])
def test_output_file_refuses_a_name_matplotlib_would_change(tmp_path, name):
    with pytest.raises(PCRInputError, match=r"must end in \.png"):
        output_file(tmp_path / name, suffixes=FIGURE_SUFFIXES)


def test_outputs_below_a_file_are_refused(tmp_path):
    blocker = tmp_path / "f"
    blocker.write_text("x")
    with pytest.raises(PCRInputError, match="is a file, not a folder"):
        output_file(blocker / "deeper" / "r.json")
    with pytest.raises(PCRInputError, match="an existing file, not a folder"):
        output_dir(blocker)
    with pytest.raises(PCRInputError, match="is a file, not a folder"):
        output_dir(blocker / "sub")
    assert output_dir(tmp_path / "new") == tmp_path / "new" and not (tmp_path / "new").exists()


# ------------------------------------------------------------------------------ params files
def test_params_files_only_inside_ros_args():
    argv = [
        "inverse_node",
        "--params-file",
        "app.yaml",
        "--ros-args",
        "--params-file",
        "a.yaml",
        "-p",
        "x:=1",
    ]
    argv += ["--", "--params-file", "app2.yaml", "--ros-args", "--params-file", "b.yaml"]
    assert params_files(argv) == ["a.yaml", "b.yaml"]
    with pytest.raises(StartupError, match="needs a file name"):
        params_files(["n", "--ros-args", "--params-file"])


@pytest.mark.parametrize(
    "text, reason",
    [
        ("inverse_node:\n  ros__parameters:\n    mode: [ann\n", "invalid YAML at line"),
        ("- 1\n- 2\n", "not a ROS parameter file"),
        ("inverse_node:\n  ros__parameters: 3\n", "not a ROS parameter file"),
    ],
)
def test_broken_params_file_reasons(tmp_path, text, reason):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(StartupError, match=reason):
        check_params_file(str(f))


def test_params_file_missing_folder_binary_and_valid(tmp_path):
    with pytest.raises(StartupError, match="no such file"):
        check_params_file(str(tmp_path / "missing.yaml"))
    with pytest.raises(StartupError, match="a folder"):
        check_params_file(str(tmp_path))
    binary = tmp_path / "b.yaml"
    binary.write_bytes(bytes(range(128, 256)))
    with pytest.raises(StartupError, match="binary"):
        check_params_file(str(binary))
    shipped = Path(__file__).resolve().parents[1] / "config" / "pcr_params.yaml"
    check_params_file(str(shipped))  # the shipped file passes
    good = tmp_path / "g.yaml"
    good.write_text(
        "/**:\n  ros__parameters:\n    qos_depth: 1\n/pcr:\n  inverse_node:\n    ros__parameters: {}\n"
    )
    check_params_file(str(good))


def test_params_file_unreadable_worded_like_every_other_file(tmp_path):
    """A missing file, a folder or a path through a file: the model reader's words (pcr_core.io),
    after ``--params-file``."""
    from pcr_core.errors import PCRInputError
    from pcr_core.io import read_npz

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    for bad in (tmp_path / "missing.yaml", tmp_path, plain / "p.yaml"):
        with pytest.raises(PCRInputError) as npz:
            read_npz(bad)
        with pytest.raises(StartupError) as yml:
            check_params_file(str(bad))
        assert str(yml.value) == "--params-file " + str(npz.value).replace(".npz file", "YAML file")
    assert str(yml.value) == f"--params-file {plain / 'p.yaml'}: cannot read the YAML file (Not a directory)"


# ------------------------------------------------------------------------------ pcr ros helpers
def test_namespace_and_topic_names():
    from pcr_ros.client import namespace, topic

    assert [namespace(n) for n in ("", None, "/", "pcr", "/pcr/", "a/b")] == [
        "/",
        "/",
        "/",
        "/pcr",
        "/pcr",
        "/a/b",
    ]
    assert (
        topic("/", "target_stamped") == "/target_stamped"
        and topic("/pcr", "tension_state") == "/pcr/tension_state"
    )


def test_refusal_reason_from_two_count_snapshots():
    from pcr_ros.client import refusal_reason

    before = {"received": "4", "rejected": "1", "unreachable": "0", "mode": "ann"}
    assert refusal_reason(before, dict(before, received="5")) is None
    assert refusal_reason(None, before) is None
    reason = refusal_reason(before, dict(before, received="5", unreachable="1"))
    assert reason.startswith("unreachable") and "[unreachable +1]" in reason
    both = refusal_reason(before, dict(before, rejected="3", timed_out="1"))
    assert "[rejected +2]" in both and "[timed_out +1]" in both


def test_message_to_dict_and_yaml_of_real_messages():
    pytest.importorskip("sensor_msgs")
    import yaml
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState

    from pcr_ros.client import message_class, message_to_dict, message_yaml

    js = JointState(name=["leg0_t0", "leg0_t1"], effort=[1.5, 2.25])
    js.header.stamp.sec, js.header.frame_id = 7, "pcr_base"
    d = message_to_dict(js)
    assert d["name"] == ["leg0_t0", "leg0_t1"] and d["effort"] == [1.5, 2.25] and d["position"] == []
    assert d["header"] == {"stamp": {"sec": 7, "nanosec": 0}, "frame_id": "pcr_base"}
    assert yaml.safe_load(message_yaml(js)) == d
    arr = DiagnosticArray(
        status=[DiagnosticStatus(name="/n: inverse", values=[KeyValue(key="k", value="1")])]
    )
    back = yaml.safe_load(message_yaml(arr))
    assert back["status"][0]["values"] == [{"key": "k", "value": "1"}]
    assert isinstance(back["status"][0]["level"], list)  # a byte field: its values, never raw bytes
    assert message_class("sensor_msgs/msg/JointState") is JointState
    import json

    from pcr_ros.client import message_json

    line = message_json(JointState(name=["a"], effort=[float("nan")], position=[float("inf"), 1.0]))
    assert (
        "\n" not in line
        and json.loads(line)["effort"] == [None]
        and json.loads(line)["position"] == [None, 1.0]
    )
    assert list(json.loads(line)) == ["header", "name", "position", "velocity", "effort"]  # field order
    from pcr_ros.client import RosCommandError

    with pytest.raises(RosCommandError, match="not installed"):
        message_class("no_such_pkg/msg/Nothing")


def test_write_atomically_leaves_no_half_file(tmp_path):
    from pcr_core.cli.common import write_atomically

    target = tmp_path / "r.json"
    target.write_text("old\n")

    def half_then_fail(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(target, half_then_fail)
    assert target.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["r.json"]
    assert (
        write_atomically(tmp_path / "new" / "x.txt", lambda p: p.write_text("new"))
        == tmp_path / "new" / "x.txt"
    )
    assert (tmp_path / "new" / "x.txt").read_text() == "new" and len(list((tmp_path / "new").iterdir())) == 1

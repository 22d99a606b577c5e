"""launch/hardware.launch.py: its arguments (without the launch packages), and the wiring it makes,
over real DDS with a stand-in for the tendon controller and the motion capture.

The stand-in controller subscribes ``/tendon_controller/commands`` (the launch file's default: a
forward_command_controller's ``~/commands``) and drives a mismatched plant (pcr_core.plant with
config/plant_mismatch.yaml: stiffer, gravity and a payload, an actuator lag, two biased tendons); the
stand-in mocap publishes the plant's pose at 100 Hz as a best-effort (sensor-data QoS) PoseStamped in
its own frame and with its own clock's stamps, like a mocap driver. inverse_lifecycle_node is started
with the parameters and remaps the launch file computes (``inverse_node_settings``, the function its
OpaqueFunction calls) and driven through its lifecycle services as the launch file's events do.
"""

from __future__ import annotations

import ast
import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest
from test_ros_lifecycle import Lifecycle, command
from test_ros_nodes import MODEL_PATH, Topics, _targets, domain, model, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S

ROOT = Path(__file__).resolve().parents[1]
HARDWARE = ROOT / "launch" / "hardware.launch.py"


def launch_module():
    """launch/hardware.launch.py as a module (its top level needs no launch package)."""
    spec = importlib.util.spec_from_file_location("hardware_launch", HARDWARE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _declared_and_used(path: Path) -> tuple[set, set]:
    """(keys of the file's ARGUMENTS dict, argument names its code reads: LaunchConfiguration("x"),
    _value("x"), arg["x"]) from its syntax tree."""
    tree = ast.parse(path.read_text())
    declared = set()
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "ARGUMENTS" for t in node.targets):
            declared = {k.value for k in node.value.keys}
    used = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") in ("LaunchConfiguration", "_value"):
            if node.args and isinstance(node.args[0], ast.Constant):
                used.add(node.args[0].value)
        if isinstance(node, ast.Subscript) and getattr(node.value, "id", "") == "arg":
            if isinstance(node.slice, ast.Constant):
                used.add(node.slice.value)
    return declared, used


@pytest.mark.parametrize("name", ["hardware.launch.py", "pcr.launch.py"])
def test_launch_files_declare_every_argument_they_read(name):
    """What ``ros2 launch pcr_ros <file> --show-args`` lists is what generate_launch_description
    declares: one DeclareLaunchArgument per ARGUMENTS entry; every argument the file reads must be one
    of them (an undeclared one would be missing from --show-args and fail at launch)."""
    path = ROOT / "launch" / name
    declared, used = _declared_and_used(path)
    assert declared and used, (declared, used)
    assert used <= declared, f"{name} reads undeclared arguments {sorted(used - declared)}"
    text = path.read_text()
    assert "DeclareLaunchArgument(" in text and "in ARGUMENTS.items()" in text


def test_hardware_launch_tables_match_the_node_and_the_docs():
    pytest.importorskip("rclpy")
    from pcr_ros.inverse_node import PARAMS

    mod = launch_module()
    args = mod.ARGUMENTS
    specs = {p.name: p for p in PARAMS}
    _, used = _declared_and_used(HARDWARE)
    # every argument does something: a remap, a parameter, or read by the code
    assert set(args) == used | set(mod.REMAPS.values()) | {a for a, _ in mod.PARAMETERS.values()}
    for param, (_, kind) in mod.PARAMETERS.items():
        assert param in specs, param
        assert kind == specs[param].type.__name__, (param, kind)
    source = (ROOT / "pcr_ros" / "inverse_node.py").read_text()
    for topic in mod.REMAPS:  # the node's own (relative) topic names
        assert f'"{topic}"' in source, topic
    assert args["commands_topic"][0] == "/tendon_controller/commands"
    assert args["autostart"][0] == "true"
    # an empty argument sets nothing; the others are typed and win over the params file
    defaults = {k: d for k, (d, _) in args.items()}
    parameters, remaps = mod.inverse_node_settings(dict(defaults, params_file="f.yaml", tension_max="18"))
    assert parameters == ["f.yaml", {"position_from_pose": True, "tension_max": 18.0}]
    assert remaps == [("tensions", "/tendon_controller/commands")]
    with pytest.raises(ValueError):
        mod.inverse_node_settings(dict(defaults, feedback="yes"))
    doc = (ROOT / "docs" / "hardware.md").read_text()
    missing = [a for a in args if f"`{a}:=" not in doc]
    assert not missing, f"docs/hardware.md does not describe {missing}"


def _inverse_status(topics) -> dict:
    """The values of the latest '<ns>/inverse_node: inverse' status (not the lifecycle one)."""
    for arr in reversed(topics.diagnostics):
        for st in arr.status:
            if st.name == f"{topics.ns}/inverse_node: inverse":
                return {kv.key: kv.value for kv in st.values}
    return {}


def _quat(R):
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat()  # x, y, z, w


@pytest.mark.ros
def test_hardware_wiring_converges_with_a_stand_in_controller_and_mocap(domain, probe, model):  # noqa: F811
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from std_msgs.msg import Float64MultiArray

    from pcr_core.plant import Plant

    ns, pose_topic, position_topic = "/hw", "/mocap/pcr_platform/pose", "/mocap/pcr_platform/position"
    mod = launch_module()
    values = {k: d for k, (d, _) in mod.ARGUMENTS.items()}
    values.update(
        namespace=ns,
        pose_topic=pose_topic,
        position_topic=position_topic,
        frame_id="world",
        feedback="true",
        startup_wait="0.0",
        model_path=MODEL_PATH,
    )
    parameters, remaps = mod.inverse_node_settings(values)
    assert len(parameters) == 1  # no params_file
    params = dict(parameters[0], diagnostics_period=0.2)
    commands_topic = values["commands_topic"]

    plant = Plant.from_file(ROOT / "config" / "plant_mismatch.yaml")
    target = _targets(model, 1)[0]
    # the error the loop must remove: the plant at rest under the model's uncorrected answer
    still = Plant.from_file(ROOT / "config" / "plant_mismatch.yaml")
    still.step(0.0, np.clip(model.predict(target), 0.0, 20.0))
    open_loop = float(np.linalg.norm(still.step(10.0).true_position - target))
    assert open_loop > 0.3e-3, open_loop  # the mismatch is real
    n = probe.node
    received, errors = [], []  # commands at the controller; (time s, |true position - target| m)

    def on_command(msg):  # the stand-in controller applies every command it gets
        received.append(np.asarray(msg.data))
        plant.step(time.monotonic(), received[-1])

    def mocap(frame="world"):
        m = plant.step(time.monotonic())
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = n.get_clock().now().to_msg(), frame
        p, q = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z = (float(c) for c in m.position)
        q.x, q.y, q.z, q.w = (float(c) for c in _quat(m.rotation))
        pose_pub.publish(msg)
        if received:
            errors.append((time.monotonic(), float(np.linalg.norm(m.true_position - target))))

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)  # forward_command_controller's
    n.create_subscription(Float64MultiArray, commands_topic, on_command, reliable)
    pose_pub = n.create_publisher(PoseStamped, pose_topic, qos_profile_sensor_data)  # best-effort
    topics = Topics(probe, ns)
    with NodeProcessFor(domain, params, ns, dict(remaps)) as node:
        lc = Lifecycle(probe, f"{ns}/inverse_node")
        assert lc.set("configure") and lc.set("activate"), node.log  # what autostart does
        timer_mocap = n.create_timer(0.01, mocap)
        timer_target = n.create_timer(0.05, lambda: topics.target(target))

        def converged():
            """12 s of the loop at least, and its last 2 s within the bounds asserted below (the
            loop's own time: at load 30 its ticks are fewer per second than here)"""
            if not errors or errors[-1][0] - errors[0][0] < 12.0:
                return False
            late = [e for t, e in errors if t > errors[-1][0] - 2.0]
            return max(late) < 0.1 * open_loop and max(late) < 0.1e-3

        try:
            assert probe.spin_until(lambda: len(received) > 0, STARTUP_S), node.log
            probe.spin_until(converged, STARTUP_S)
        finally:
            n.destroy_timer(timer_target)
            n.destroy_timer(timer_mocap)
        late = [e for t, e in errors if t > errors[-1][0] - 2.0]
        print(f"hardware loop: open loop {open_loop * 1e3:.3f} mm, closed {np.mean(late) * 1e3:.4f} mm")
        assert max(late) < 0.1 * open_loop and max(late) < 0.1e-3, (open_loop, late[-5:])
        d = _inverse_status(topics)
        assert int(d["measurements"]) > 100 and d["mode"] == "ann", d

        # remaps: the node's endpoints are on the launch file's topics, none on its own names
        pubs = {i.node_name: i for i in n.get_publishers_info_by_topic(commands_topic)}
        assert pubs["inverse_node"].qos_profile.reliability == ReliabilityPolicy.RELIABLE
        for topic in (pose_topic, position_topic):
            subs = [i for i in n.get_subscriptions_info_by_topic(topic) if i.node_name == "inverse_node"]
            assert subs and subs[0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, topic
        for own in ("tensions", "platform_pose", "platform_position"):
            ends = n.get_publishers_info_by_topic(f"{ns}/{own}") + n.get_subscriptions_info_by_topic(
                f"{ns}/{own}"
            )
            assert not [i for i in ends if i.node_name == "inverse_node"], own
        # the frame: a pose in another frame is refused (counted) and changes nothing
        before = int(_inverse_status(topics)["rejected"])
        for _ in range(5):
            mocap("pcr_base")
            probe.spin_for(0.05)
        assert probe.spin_until(lambda: int(_inverse_status(topics)["rejected"]) > before, ANSWER_S)
        assert "measurement in frame 'pcr_base', expected 'world'" in node.log, node.log
        assert lc.set("deactivate"), node.log
        # released to tension_min (0 N) before the transition returned: the last command is zeros
        probe.spin_until(lambda: not np.any(received[-1]), ANSWER_S)
        np.testing.assert_array_equal(received[-1], np.zeros(9))
        assert node.stop() == 0, node.log


def NodeProcessFor(domain, params, ns, remaps):  # noqa: N802 (a factory of the harness's process)
    from pcr_ros.bench.harness import NodeProcess

    return NodeProcess(
        "inverse_lifecycle_node",
        domain,
        params,
        namespace=ns,
        remaps=remaps,
        command=command("inverse_lifecycle_node"),
    )

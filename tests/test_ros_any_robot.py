"""The nodes for any robot (a robot is data): every message sized from the ``robot`` parameter.

Unit tier: the tension layout of each example robot (``dim`` leg/tendon when every leg has the same
number of tendons, else one flat ``tendon`` dim; the paper robot's bytes unchanged), the JointState
names, N-leg markers, per-tendon command bounds, the plant of any robot (bias per tendon, stiffness
per leg), and the choice of the inverse when no ANN is trained for the robot.

Over DDS (installed executables, three processes, the equivalent of ``ros2 launch pcr_ros
pcr.launch.py robot:=<file> mode:=physics cycles:=1 exit_when_done:=true``): the closed loop for every
example robot in config/robots/ (fixed joints, the single robot and Till's helical steel rod, whose
reachable set is a thin shell, included), with the stamp-paired RMS in the summary; a pose target on
a robot with too few tensions for a pose is rejected, with its reason; each bad robot file is
refused by every node in one line, exit code 2, nothing written; ``mode:=ann`` without an ANN for the
robot is refused with the training commands.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pcr_core import ParallelRobot, PCRInputError
from pcr_core.plant import Plant
from pcr_core.workspace import tangent_frame
from pcr_ros import messages
from pcr_ros.robot_source import command_bounds, load_plant, node_inverse_model, plant_params

ROOT = Path(__file__).resolve().parents[1]
ROBOT_FILES = sorted((ROOT / "config" / "robots").glob("*.yaml"))
#: the example robots whose reachable set is a thin shell (trajectory_node lays its path on it)
THIN_ROBOTS = ("till_helical",)
SINGLE = ROOT / "config" / "robots" / "single_four_tendon.yaml"
FOUR_LEG = ROOT / "config" / "robots" / "four_leg_two_tendon.yaml"
SIX_LEG = ROOT / "config" / "robots" / "six_leg_one_tendon.yaml"
PHYSICS_RMS_BOUND_M = 1e-6  # the inverse and the simulator share the statics: exact up to tolerances
NODES = ("inverse_node", "simulator_node", "trajectory_node")

#: a robot whose legs carry different numbers of tendons (3, 3, 2) and per-tendon bounds
UNEVEN = {
    "legs": [
        {"tendons": [{"angle_deg": 0}, {"angle_deg": 120}, {"angle_deg": 240, "tension_max": 12.0}]},
        {"tendons": [{"angle_deg": 0, "tension_min": 1.0}, {"angle_deg": 120}, {"angle_deg": 240}]},
        {"tendons": [{"angle_deg": 90, "name": "left"}, {"angle_deg": 270, "name": "right"}]},
    ]
}


@pytest.fixture(scope="module")
def uneven():
    from pcr_core.config import RobotConfig

    return ParallelRobot(RobotConfig.from_dict(UNEVEN))


# ------------------------------------------------------------------------------ messages (unit)
def test_paper_layout_and_bytes_are_unchanged():
    """The paper robot's layout built from the robot is the default one: same dims, same bytes."""
    paper = ParallelRobot.from_preset("paper")
    layout = messages.TensionLayout.of(paper)
    assert layout.names == messages.TENSION_NAMES and layout.n == 9
    dims = [(d.label, d.size, d.stride) for d in layout.msg_layout().dim]
    assert dims == [("leg", 3, 9), ("tendon", 3, 3)]
    t = np.linspace(0.5, 8.5, 9)
    assert messages.tension_wire(layout).encode(t.tolist()) == messages.tension_wire().encode(t.tolist())
    from builtin_interfaces.msg import Time

    stamp = Time(sec=3, nanosec=5)
    a = messages.tension_state_wire("pcr_base", layout).encode(t.tolist(), stamp, "pcr_base")
    b = messages.tension_state_wire("pcr_base").encode(t.tolist(), stamp, "pcr_base")
    assert a == b


@pytest.mark.parametrize("path", [FOUR_LEG, SIX_LEG], ids=lambda p: p.stem)
def test_layout_of_a_robot_with_equal_legs(path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    robot = ParallelRobot.from_file(path)
    layout = messages.TensionLayout.of(robot)
    k = robot.tendons_per_leg[0]
    assert [(d.label, d.size, d.stride) for d in layout.msg_layout().dim] == [
        ("leg", robot.n_legs, robot.n_tensions),
        ("tendon", k, k),
    ]
    t = np.arange(1.0, robot.n_tensions + 1)
    raw = messages.tension_wire(layout).encode(t.tolist())
    msg = deserialize_message(raw, Float64MultiArray) if isinstance(raw, bytes) else raw
    np.testing.assert_array_equal(messages.tension_array(msg, layout), t)
    with pytest.raises(messages.BadMessage, match=f"expected {robot.n_tensions} tensions, got 9"):
        messages.tension_array(messages.tensions_msg(np.ones(9)), layout)
    from builtin_interfaces.msg import Time

    raw = messages.tension_state_wire("f", layout).encode(t.tolist(), Time(sec=1), "f")
    state = deserialize_message(raw, JointState) if isinstance(raw, bytes) else raw
    assert tuple(state.name) == robot.tension_names
    np.testing.assert_array_equal(messages.joint_state_tensions(state, layout), t)
    # names in another order are reordered; the paper robot's names are refused
    state.name, state.effort = list(reversed(state.name)), list(reversed(state.effort))
    np.testing.assert_array_equal(messages.joint_state_tensions(state, layout), t)
    wrong = messages.joint_state_msg(np.ones(9), Time(), "f")
    with pytest.raises(messages.BadMessage, match=f"expected {robot.n_tensions} efforts"):
        messages.joint_state_tensions(wrong, layout)


def test_layout_of_uneven_legs_is_one_flat_dim(uneven):
    layout = messages.TensionLayout.of(uneven)
    assert not layout.uniform and layout.n == 8
    assert [(d.label, d.size, d.stride) for d in layout.msg_layout().dim] == [("tendon", 8, 8)]
    assert layout.names[-2:] == ("left", "right") and layout.describe() == "8 tensions (by leg 3 + 3 + 2)"
    lo, hi = uneven.tension_bounds
    with pytest.raises(messages.BadMessage, match=r"leg0_t2=13 N outside \[0, 12\] N"):
        messages.check_bounds(np.r_[1.0, 1.0, 13.0, np.ones(5)], lo, hi, layout=layout)


def test_markers_for_n_legs():
    from builtin_interfaces.msg import Time

    robot = ParallelRobot.from_file(SIX_LEG)
    eq = robot.solve(np.full(robot.n_tensions, 2.0))
    msg = messages.robot_markers_msg(robot.backbones(eq, 7), eq.position, Time(), "pcr_base")
    legs = [m for m in msg.markers if m.ns == "pcr_legs"]
    assert [m.id for m in legs] == list(range(6)) and all(len(m.points) == 7 for m in legs)
    assert [m.id for m in msg.markers if m.ns == "pcr_platform"] == [6]


@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.stem)
def test_the_solver_takes_every_example_robot(path):
    robot = ParallelRobot.from_file(path)
    lo, hi = robot.tension_bounds
    eq = robot.solve(lo + 0.1 * (hi - lo))
    assert eq.converged and eq.tip_forces.shape == eq.tip_moments.shape == (robot.n_legs, 3)


# --------------------------------------------------------------------------- bounds (unit)
def test_command_bounds_combine_the_robot_file_and_the_node(uneven):
    lo, hi = command_bounds(uneven, 0.0, 20.0)  # the node's defaults: the file's bounds
    np.testing.assert_array_equal((lo, hi), uneven.tension_bounds)
    lo, hi = command_bounds(uneven, 0.5, 15.0)  # intersected per tendon
    assert lo[3] == 1.0 and lo[0] == 0.5 and hi[2] == 12.0 and hi[0] == 15.0
    with pytest.raises(ValueError, match="leaves no tension for leg0_t2"):
        command_bounds(uneven, 12.0, 15.0)
    with pytest.raises(ValueError, match=r"within the robot's bounds \[0, 20\] N"):
        command_bounds(uneven, 0.0, 25.0)
    with pytest.raises(ValueError, match="must be < tension_max"):
        command_bounds(uneven, 5.0, 5.0)


# ----------------------------------------------------------------------------- plant (unit)
def test_plant_of_a_four_leg_robot_with_a_bias_per_tendon_and_a_stiffer_leg():
    robot = ParallelRobot.from_file(FOUR_LEG)
    T = np.full(8, 4.0)
    bias = np.zeros(8)
    bias[3] = 0.5
    plant = Plant(robot, tension_bias=bias)
    m = plant.step(0.0, T)
    np.testing.assert_allclose(m.tensions, T + bias)
    np.testing.assert_allclose(m.position, robot.solve(T + bias).position, atol=1e-10)
    with pytest.raises(PCRInputError, match="8 finite numbers"):
        Plant(robot, tension_bias=np.zeros(9))
    # one stiffer leg: its modulus only; equal tensions then compress the robot less
    stiff = Plant(robot, stiffness_scale=[2.0, 1.0, 1.0, 1.0])
    assert [r.material.youngs_modulus for r in stiff.robot.rods] == [2e6, 1e6, 1e6, 1e6]
    assert stiff.stiffness_scale == (2.0, 1.0, 1.0, 1.0)
    p_sym, p_stiff = robot.solve(T).position, stiff.step(0.0, T).position
    assert robot.rest_position[2] - p_stiff[2] < 0.9 * (robot.rest_position[2] - p_sym[2])
    with pytest.raises(PCRInputError, match="one per leg, 4 legs"):
        Plant(robot, stiffness_scale=[2.0, 1.0, 1.0])


def test_plant_stiffness_scales_a_file_with_per_leg_moduli():
    """paper.yaml gives each leg its own youngs_modulus: a uniform scale reaches every leg."""
    plant = Plant(ROOT / "config" / "robots" / "paper.yaml", stiffness_scale=1.2)
    assert [r.material.youngs_modulus for r in plant.robot.rods] == pytest.approx([1.2e6] * 3)
    flat = Plant("paper", stiffness_scale=[1.2, 1.2, 1.2])  # equal per-leg scales = the flat key
    assert flat.stiffness_scale == 1.2 and flat.robot.config.legs is None
    assert flat.robot.config.youngs_modulus == pytest.approx(1.2e6)


def test_a_plant_file_names_any_robot(tmp_path):
    plant_file = tmp_path / "plant.yaml"
    plant_file.write_text(
        f"robot: {FOUR_LEG}\nstiffness_scale: [1.0, 1.5, 1.0, 1.0]\n"
        "tension_bias: [0.2, 0, 0, 0, 0, 0, 0, 0]\nactuator_time_constant: 0.02\n"
    )
    v = {p.name: p.default for p in plant_params()}
    plant = load_plant(str(plant_file), v)
    assert plant.robot.n_tensions == 8 and plant.tension_bias[0] == 0.2
    assert plant.stiffness_scale == (1.0, 1.5, 1.0, 1.0) and plant.actuator_time_constant == 0.02
    v["stiffness_scale"] = 2.0  # the node's parameter multiplies the file's
    assert load_plant(str(plant_file), v).stiffness_scale == (2.0, 3.0, 2.0, 2.0)
    v["stiffness_scale"], v["tension_bias"] = 1.0, [0.1] * 9
    with pytest.raises(ValueError, match="tension_bias .* must be 8 finite numbers"):
        load_plant(str(plant_file), v)


# -------------------------------------------------------------------- inverse choice (unit)
def test_no_ann_for_the_robot_means_physics_and_a_model_for_another_robot_is_refused():
    from pcr_core import InverseModel

    shipped = InverseModel.load(None)
    model, robot, note = node_inverse_model("", str(FOUR_LEG))
    assert model is None and robot.n_tensions == 8
    assert "running mode physics" in note and "\n" not in note
    assert f"pcr generate --robot {FOUR_LEG}" in note and f"--robot {FOUR_LEG}" in note.split("pcr train")[1]
    with pytest.raises(ValueError, match=r"model_path .* was trained for robot"):
        node_inverse_model(shipped.path, str(FOUR_LEG))
    model, robot, note = node_inverse_model("", "")
    assert model is not None and note == "" and robot.fingerprint() == shipped.robot_fingerprint


# ------------------------------------------------------------------------------ over DDS
def _one_error_line(log: str, exe: str) -> str:
    errors = [line for line in log.splitlines() if line.startswith(f"{exe}: error:")]
    assert len(errors) == 1 and "Traceback" not in log, log
    return errors[0]


def _refused_by_every_node(robot: str, domain: int, out: Path) -> list[str]:
    """Start the three nodes on ``robot``; each must exit 2 with one line and write nothing."""
    from pcr_ros.bench.harness import NodeProcess

    out.mkdir(parents=True, exist_ok=True)
    traj = {
        "output_csv": str(out / "run.csv"),
        "output_plot": str(out / "run.png"),
        "bag_path": str(out / "bag"),
    }
    procs = [
        NodeProcess(exe, domain, {"robot": robot, **(traj if exe == "trajectory_node" else {})})
        for exe in NODES
    ]
    lines = []
    try:
        for p in procs:
            assert p.wait(120) == 2, p.log
            lines.append(_one_error_line(p.log, p.name))
    finally:
        for p in procs:
            p.stop()
    assert list(out.iterdir()) == []  # nothing written
    return lines


@pytest.fixture(scope="module")
def probe():
    from pcr_ros.bench.harness import Probe, random_domain_id

    p = Probe(random_domain_id(), "any_robot_probe")
    yield p
    p.close()


@pytest.mark.ros
@pytest.mark.parametrize("path", ROBOT_FILES, ids=lambda p: p.stem)
def test_closed_loop_on_every_example_robot(probe, tmp_path, path):
    """``robot:=<file> mode:=physics cycles:=1 exit_when_done:=true`` (a shorter, slower-sampled
    cycle than the launch default): the loop closes with the stamp-paired RMS within the physics
    bound, every message sized from the robot, nothing compiled late. paper.yaml is the shipped
    model's robot: there mode ann is taken at run time; every other robot has no ANN and refuses it
    with the training commands."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from visualization_msgs.msg import MarkerArray

    from pcr_ros.bench.harness import NodeProcess

    domain = probe.context.get_domain_id()
    from pcr_core import InverseModel

    robot = ParallelRobot.from_file(path)
    has_ann = robot.fingerprint() == InverseModel.load(None).robot_fingerprint
    ns = f"/any_{path.stem}"
    n = probe.node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    got = {"tensions": [], "state": [], "markers": [], "diag": []}
    n.create_subscription(Float64MultiArray, f"{ns}/tensions", got["tensions"].append, 50)
    n.create_subscription(JointState, f"{ns}/tension_state", got["state"].append, 50)
    n.create_subscription(MarkerArray, f"{ns}/robot_markers", got["markers"].append, 10)
    n.create_subscription(DiagnosticArray, "/diagnostics", got["diag"].append, qos)
    csv = tmp_path / "run.csv"
    common = {"robot": str(path)}
    inv = NodeProcess(
        "inverse_node", domain, {**common, "mode": "physics", "diagnostics_period": 0.5}, namespace=ns
    )
    sim = NodeProcess("simulator_node", domain, {**common, "diagnostics_period": 0.5}, namespace=ns)
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            **common,
            "cycles": 1,
            "exit_when_done": True,
            "period": 2.0,
            "rate_hz": 20.0,
            "settle_time": 0.3,
            # inverse_node computes the robot's workspace and warms up first: slow on a loaded machine
            "measurement_timeout": 240.0,
            "output_csv": str(csv),
        },
        namespace=ns,
    )

    def latest(node: str) -> dict:
        for arr in reversed(got["diag"]):
            for st in arr.status:
                if st.name.startswith(f"{ns}/{node}"):
                    return {kv.key: kv.value for kv in st.values}
        return {}

    try:
        assert probe.spin_until(lambda: not traj.alive, 360), traj.log + inv.log + sim.log
        assert traj.proc.returncode == 0, traj.log + inv.log + sim.log
        assert inv.alive and sim.alive, inv.log + sim.log
        # no ANN for this robot: switching to ann at run time is refused with the training commands;
        # the shipped model's robot takes it (and goes back to physics)
        setp = n.create_client(SetParameters, f"{ns}/inverse_node/set_parameters")

        def set_mode(mode):
            request = SetParameters.Request(parameters=[Parameter("mode", value=mode).to_parameter_msg()])
            return probe.call(setp, request, resend_after=10).results[0]

        res = set_mode("ann")
        if has_ann:
            assert res.successful, res.reason
            assert set_mode("physics").successful
        else:
            assert not res.successful and "pcr generate --robot" in res.reason
        n_diag = len(got["diag"])
        assert probe.spin_until(lambda: len(got["diag"]) >= n_diag + 4 and latest("simulator"), 30)
    finally:
        rc_inv, rc_sim = inv.stop(), sim.stop()
        traj.stop()
    assert rc_inv == 0 and rc_sim == 0, inv.log + sim.log
    # said once at start-up, for a robot with no ANN
    assert len(re.findall(r"no ANN is trained for robot", inv.log)) == (0 if has_ann else 1), inv.log
    # the summary carries the stamp-paired RMS; the CSV's paired errors are within the physics bound
    summary = [line for line in traj.log.splitlines() if "paired (model) RMS" in line]
    assert summary, traj.log
    rows = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    paired = np.isfinite(rows[:, 9])
    assert paired.sum() >= 10, rows.shape
    rms = float(np.sqrt(np.mean(rows[paired, 9] ** 2)))
    assert rms <= PHYSICS_RMS_BOUND_M, (rms, summary)
    assert latest("inverse")["unreachable"] == "0", latest("inverse")
    frame = tangent_frame(robot)
    assert frame.thin == (path.stem in THIN_ROBOTS), frame.thinness
    if frame.thin:
        # the 10 mm circle laid on the thin shell: a closed loop of reachable positions about the
        # equilibrium at the middle of the tension box, in the shell's tangent plane to first order
        assert "is a thin shell" in traj.log and "scaled to" not in traj.log, traj.log
        offsets = rows[:, 2:5] - frame.position
        radius = np.linalg.norm(offsets @ frame.plane_axes().T, axis=1)
        assert 0.007 <= radius.min() and radius.max() <= 0.013, (radius.min(), radius.max())
        assert np.abs(offsets @ frame.directions[:, 2]).max() <= 1e-3
    else:
        # the launch's 10 mm circle, scaled down (with a warning) where it fits nowhere
        radius = np.linalg.norm(rows[:, 2:4] - robot.rest_position[:2], axis=1)  # about the rest x, y
        np.testing.assert_allclose(radius, radius.mean(), atol=1e-9)  # the CSV keeps ~1e-11 m
        assert 1e-3 <= radius.mean() <= 0.0101 and np.ptp(rows[:, 4]) < 1e-12
        assert ("scaled to" in traj.log) == (radius.mean() < 0.0099), traj.log
    # every message sized from the robot
    assert got["tensions"] and got["state"] and got["markers"]
    assert all(len(m.data) == robot.n_tensions for m in got["tensions"])
    dims = [(d.label, d.size) for d in got["tensions"][-1].layout.dim]
    k = set(robot.tendons_per_leg)
    assert dims == (
        [("leg", robot.n_legs), ("tendon", k.pop())] if len(k) == 1 else [("tendon", robot.n_tensions)]
    )
    assert all(
        tuple(m.name) == robot.tension_names and len(m.effort) == robot.n_tensions for m in got["state"]
    )
    assert len(got["markers"][-1].markers) == robot.n_legs + 1
    for node in ("inverse", "simulator"):
        d = latest(node)
        assert d.get("late_compiles") == "0" and d.get("late_imports") == "0", (node, d.get("late_first"), d)
    assert latest("inverse")["failed"] == "0" and latest("inverse")["mode"] == "physics"
    print(
        f"{path.stem}: {robot.n_tensions} tensions, {int(paired.sum())} paired, RMS {rms:.3g} m; {summary[0]}"
    )


@pytest.mark.ros
def test_the_line_on_a_thin_shell_closes_the_loop(probe, tmp_path):
    """``shape:=line`` on Till's steel rod (a thin reachable shell): the line is laid on the shell
    (pcr_ros.path_placement, the forward equilibria of a loop of tensions), every setpoint reached
    (no unreachable, no failed solve) and the stamp-paired RMS within the physics bound."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from pcr_ros.bench.harness import NodeProcess

    path = ROOT / "config" / "robots" / "till_helical.yaml"
    robot = ParallelRobot.from_file(path)
    domain, ns, diag = probe.context.get_domain_id(), "/thin_line", []
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    probe.node.create_subscription(DiagnosticArray, "/diagnostics", diag.append, qos)
    csv, common = tmp_path / "line.csv", {"robot": str(path)}
    inv = NodeProcess(
        "inverse_node", domain, {**common, "mode": "physics", "diagnostics_period": 0.5}, namespace=ns
    )
    sim = NodeProcess("simulator_node", domain, common, namespace=ns)
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            **common,
            "shape": "line",
            "cycles": 1,
            "period": 2.0,
            "rate_hz": 20.0,
            "settle_time": 0.3,
            "measurement_timeout": 240.0,
            "output_csv": str(csv),
        },
        namespace=ns,
    )

    def latest() -> dict:
        for arr in reversed(diag):
            for st in arr.status:
                if st.name.startswith(f"{ns}/inverse"):
                    return {kv.key: kv.value for kv in st.values}
        return {}

    try:
        assert probe.spin_until(lambda: not traj.alive, 360), traj.log + inv.log + sim.log
        assert traj.proc.returncode == 0, traj.log + inv.log + sim.log
        n_diag = len(diag)
        assert probe.spin_until(lambda: len(diag) >= n_diag + 4 and latest(), 30)
    finally:
        inv.stop(), sim.stop(), traj.stop()
    assert "the line is laid on it" in traj.log and "scaled to" not in traj.log, traj.log
    rows = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    paired = np.isfinite(rows[:, 9])
    assert paired.sum() >= 10, rows.shape
    rms = float(np.sqrt(np.mean(rows[paired, 9] ** 2)))
    assert rms <= PHYSICS_RMS_BOUND_M, rms
    assert latest()["unreachable"] == "0" and latest()["failed"] == "0", latest()
    # the 10 mm line along the shell's first tangent axis (the one closest to base x)
    frame = tangent_frame(robot)
    offsets = rows[:, 2:5] - frame.position
    along = offsets @ frame.plane_axes().T
    assert 0.007 <= np.abs(along[:, 0]).max() <= 0.0101, np.abs(along[:, 0]).max()
    assert np.abs(along[:, 1]).max() <= 1e-3 and np.abs(offsets @ frame.directions[:, 2]).max() <= 1e-3
    print(f"till_helical line: {int(paired.sum())} paired, RMS {rms:.3g} m")


BAD_ROBOTS = {
    "unknown_key": "leg_lenght: 0.3\n",
    "nan": "leg_length: .nan\n",
    "offset_outside_the_rod": "legs:\n  - {tendons: [{offset: 0.02, tip_offset: 0.035}]}\n  - {}\n  - {}\n",
    "coinciding_legs": "leg_angles_deg: [0, 0, 120]\n",
}


@pytest.mark.ros
@pytest.mark.process
def test_bad_robot_files_are_refused_in_one_line_by_every_node(tmp_path):
    from pcr_ros.bench.harness import random_domain_id

    domain = random_domain_id()
    for name, text in BAD_ROBOTS.items():
        f = tmp_path / f"{name}.yaml"
        f.write_text(text)
        lines = _refused_by_every_node(str(f), domain, tmp_path / f"out_{name}")
        assert all(str(f) in line for line in lines), lines


@pytest.mark.ros
@pytest.mark.process
def test_explicit_ann_without_a_model_for_the_robot_is_refused_with_the_training_commands():
    from pcr_ros.bench.harness import NodeProcess, random_domain_id

    proc = NodeProcess("inverse_node", random_domain_id(), {"robot": str(FOUR_LEG), "mode": "ann"})
    try:
        assert proc.wait(120) == 2, proc.log
    finally:
        proc.stop()
    line = _one_error_line(proc.log, "inverse_node")
    assert "mode ann needs an ANN trained for robot" in line and "mode:=physics" in line
    assert (
        f"pcr generate --robot {FOUR_LEG}" in line and f"pcr train out/data/{FOUR_LEG.stem} --robot" in line
    )


@pytest.mark.ros
def test_a_pose_target_on_a_robot_with_too_few_tensions_is_rejected(probe):
    """single_four_tendon takes position targets only (four tensions, a pose needs six): each
    ``target_pose`` is counted ``rejected`` (not ``failed``), with one log line that says why and the
    reason in /diagnostics (``pose_targets``); nothing is published for it, and the position targets
    before and after are answered (paired with their answers by stamp)."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess

    robot = ParallelRobot.from_file(SINGLE)
    domain = probe.context.get_domain_id()
    ns, n = "/any_pose_refused", probe.node
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    states, diags = [], []
    n.create_subscription(JointState, f"{ns}/tension_state", states.append, qos)
    n.create_subscription(DiagnosticArray, "/diagnostics", diags.append, qos)
    pub_point = n.create_publisher(PointStamped, f"{ns}/target_stamped", qos)
    pub_pose = n.create_publisher(PoseStamped, f"{ns}/target_pose", qos)
    params = {"robot": str(SINGLE), "mode": "physics", "diagnostics_period": 0.2, "startup_wait": 0.0}
    inv = NodeProcess("inverse_node", domain, {**params, "max_solve_time": 10.0}, namespace=ns)

    def counts() -> dict:
        for arr in reversed(diags):
            for st in arr.status:
                if st.name.startswith(f"{ns}/inverse_node"):
                    return {kv.key: kv.value for kv in st.values}
        return {}

    def stamped(msg, sec: int):
        msg.header.frame_id, msg.header.stamp = "pcr_base", Time(sec=sec)
        return msg

    def point(p, sec: int) -> PointStamped:
        m = stamped(PointStamped(), sec)
        m.point.x, m.point.y, m.point.z = (float(c) for c in p)
        return m

    def answered(sec: int) -> bool:
        return any(s.header.stamp.sec == sec for s in states)

    p1 = robot.solve([2.0, 1.0, 0.5, 1.0]).position
    p2 = robot.solve([1.0, 2.0, 1.0, 0.5]).position
    try:
        assert probe.wait_for_subscriber(pub_point, STARTUP_S), inv.log
        assert probe.wait_for_subscriber(pub_pose), inv.log
        assert probe.handshake(lambda: pub_point.publish(point(p1, 1)), lambda: answered(1)), inv.log
        assert probe.spin_until(lambda: counts().get("pose_targets"), ANSWER_S), inv.log
        assert counts()["rejected"] == "0", counts()

        def pose_at(sec: int) -> PoseStamped:  # a reachable position, the rest orientation (identity)
            pose = stamped(PoseStamped(), sec)
            pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(c) for c in p1)
            pose.pose.orientation.w = 1.0
            return pose

        # the pose path proven (a refusal counted), then five more poses, each refused in turn
        assert probe.handshake(lambda: pub_pose.publish(pose_at(10)), lambda: int(counts()["rejected"]) >= 1)
        n_diag = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n_diag + 4, ANSWER_S)  # fresh counts
        first = int(counts()["rejected"])
        for k in range(5):  # one at a time (keep-last inputs: a burst would be skipped, not refused)
            pub_pose.publish(pose_at(11 + k))
            assert probe.spin_until(lambda: int(counts()["rejected"]) >= first + k + 1, ANSWER_S), inv.log
        assert probe.handshake(lambda: pub_point.publish(point(p2, 2)), lambda: answered(2)), inv.log
        n_diag = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n_diag + 4, ANSWER_S)  # fresh counts
        after = counts()
    finally:
        rc = inv.stop()
    assert rc == 0, inv.log
    assert int(after["rejected"]) == first + 5, (first, after)
    for key in ("failed", "unreachable", "timed_out", "bad_orientation"):
        assert after[key] == "0", (key, after)
    assert not any(10 <= s.header.stamp.sec < 16 for s in states)  # nothing published for a pose
    reason = "the robot has 4 tensions, too few for a pose (6 DOF) target: it can take position targets"
    assert after["pose_targets"].startswith(reason), after["pose_targets"]
    lines = [line for line in inv.log.splitlines() if "target_pose:" in line]
    assert lines and all(f"rejected target_pose: {reason}" in line for line in lines), inv.log
    assert "failed target" not in inv.log and "Traceback" not in inv.log, inv.log

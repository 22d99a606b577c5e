"""Calibration recordings (pcr_core.recordings): the settled, stamp-paired samples of a rosbag2 bag.

The closed-loop test records a real run (the three nodes over DDS, trajectory_node's ``bag_path``) on
a lagging mismatched plant and checks every kept sample against the plant's own statics; the others
write bags with rosbags' writer (real CDR messages, the recorder's format) whose right answer is
known by construction, and every bad input's one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from cli_run import run_inline

pytest.importorskip("rosbags")

from pcr_core.recordings import RecordingError, csv_header, read_bag, write_csv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
M = 9  # the shipped robot's tensions (the paper robot's layout)
T0 = 1_700_000_000_000_000_000  # ns, a wall-clock-like start


def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _header(store, ns: int):
    Time, Header = store.types["builtin_interfaces/msg/Time"], store.types["std_msgs/msg/Header"]
    return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="pcr_base")


def write_bag(path, commands=(), positions=(), poses=(), ns="/cal"):
    """A rosbag2 MCAP bag as the recorder writes it: ``commands`` [(log ns, stamp ns, tensions)],
    ``positions`` [(log ns, stamp ns, xyz)], ``poses`` [(log ns, stamp ns, xyz, xyzw)]."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = _store()
    T = store.types
    rows = []
    with Writer(Path(path), version=9, storage_plugin=StoragePlugin.MCAP) as w:
        if commands:
            c = w.add_connection(f"{ns}/tension_state", "sensor_msgs/msg/JointState", typestore=store)
            for log, stamp, t in commands:
                msg = T["sensor_msgs/msg/JointState"](
                    header=_header(store, stamp),
                    name=[f"t{i}" for i in range(len(t))],
                    position=np.zeros(0),
                    velocity=np.zeros(0),
                    effort=np.asarray(t, float),
                )
                rows.append((log, c, store.serialize_cdr(msg, msg.__msgtype__)))
        if positions:
            c = w.add_connection(f"{ns}/platform_position", "geometry_msgs/msg/PointStamped", typestore=store)
            for log, stamp, p in positions:
                msg = T["geometry_msgs/msg/PointStamped"](
                    header=_header(store, stamp), point=T["geometry_msgs/msg/Point"](*map(float, p))
                )
                rows.append((log, c, store.serialize_cdr(msg, msg.__msgtype__)))
        if poses:
            c = w.add_connection(f"{ns}/platform_pose", "geometry_msgs/msg/PoseStamped", typestore=store)
            for log, stamp, p, q in poses:
                pose = T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](*map(float, p)),
                    orientation=T["geometry_msgs/msg/Quaternion"](*map(float, q)),
                )
                msg = T["geometry_msgs/msg/PoseStamped"](header=_header(store, stamp), pose=pose)
                rows.append((log, c, store.serialize_cdr(msg, msg.__msgtype__)))
        for log, c, raw in sorted(rows, key=lambda r: r[0]):
            w.write(c, log, raw)
    return Path(path)


def dwell_recording(n_dwells=4, per_dwell=20, dt=0.02, lag=0.004, noise=0.0, seed=0):
    """Commands at 1 / dt Hz holding ``n_dwells`` tension vectors ``per_dwell`` messages each (stamps
    = their log times); each answered ``lag`` s later by a measurement carrying its stamp whose
    position is a known function of the dwell and of the time since the dwell began (a decaying
    transient), and the same pose with an orientation."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0.0, 10.0, (n_dwells, M))
    goal = rng.uniform(-0.01, 0.01, (n_dwells, 3)) + [0, 0, 0.29]
    cmds, pos, poses, truth = [], [], [], []
    for d in range(n_dwells):
        for k in range(per_dwell):
            t = T0 + int(1e9 * dt * (d * per_dwell + k))
            cmds.append((t, t, levels[d]))
            age = dt * k + lag
            p = goal[d] + 1e-3 * np.exp(-age / 0.03) + noise * rng.normal(size=3)
            q = np.array([0.0, 0.0, np.sin(0.05 * d), np.cos(0.05 * d)])
            pos.append((t + int(1e9 * lag), t, p))
            poses.append((t + int(1e9 * lag) + 1000, t, p, q))
            truth.append((d, k, age, p, q))
    return cmds, pos, poses, levels, goal, truth


def test_settled_samples_of_each_dwell_paired_by_stamp(tmp_path):
    cmds, pos, poses, levels, goal, truth = dwell_recording()
    bag = write_bag(tmp_path / "run.bag", cmds, pos, poses)  # a rosbag2 folder named like a ROS 1 bag
    s = read_bag(str(bag), M, settle_time=0.25)
    # one per dwell: the last measurement (age 19 * 0.02 + lag s), its own dwell's tensions and pose
    assert s["stamp"].shape == (4,) and s["tensions"].shape == (4, M) and s["position"].shape == (4, 3)
    np.testing.assert_array_equal(s["tensions"], levels)
    last = [r for r in truth if r[1] == 19]
    np.testing.assert_allclose(s["position"], [r[3] for r in last], atol=1e-12)
    np.testing.assert_allclose(s["quaternion"], [r[4] for r in last], atol=1e-12)
    np.testing.assert_allclose(s["stamp"], [1e-9 * cmds[20 * d + 19][1] for d in range(4)], atol=1e-9)
    # settled: age >= 0.25 s, i.e. k >= 13 (0.26 - 0.004 >= 0.25 - 1e-9): 7 per dwell, 1 kept
    n_settled = sum(1 for r in truth if r[2] >= 0.25)
    assert s["dropped"] == {"not_settled": 80 - n_settled, "dwell_repeats": n_settled - 4}
    every = read_bag(str(bag), M, settle_time=0.25, keep="all")
    assert len(every["stamp"]) == n_settled
    assert np.all(
        np.abs(every["position"] - goal.repeat(n_settled // 4, axis=0)) <= 1e-3 * np.exp(-0.25 / 0.03)
    )
    mean = read_bag(str(bag), M, settle_time=0.25, keep="mean")
    np.testing.assert_allclose(
        mean["position"], every["position"].reshape(4, -1, 3).mean(axis=1), atol=1e-15, rtol=0
    )
    # without a settle time every paired sample counts, transients included
    raw = read_bag(str(bag), M, settle_time=0.0, keep="all")
    assert len(raw["stamp"]) == 80 and raw["dropped"] == {}
    assert np.abs(raw["position"] - goal.repeat(20, axis=0)).max() > 5e-4


def test_a_pose_the_recorder_lost_costs_its_measurement_not_the_orientations(tmp_path):
    """A loaded recorder can lose a platform_pose: the dwell's orientation comes from its measurements
    that have one (the last of them, or their mean); only a dwell without any loses them all."""
    cmds, pos, poses, levels, goal, truth = dwell_recording()
    lost = [p for i, p in enumerate(poses) if i % 20 != 19]  # each dwell's last pose lost
    s = read_bag(str(write_bag(tmp_path / "a.bag", cmds, pos, lost)), M, settle_time=0.25)
    np.testing.assert_allclose(s["position"], [r[3] for r in truth if r[1] == 19], atol=1e-12)
    np.testing.assert_allclose(s["quaternion"], [r[4] for r in truth if r[1] == 18], atol=1e-12)
    mean = read_bag(str(write_bag(tmp_path / "b.bag", cmds, pos, lost)), M, settle_time=0.25, keep="mean")
    np.testing.assert_allclose(mean["quaternion"], [r[4] for r in truth if r[1] == 18], atol=1e-12)
    assert read_bag(str(tmp_path / "b.bag"), M, settle_time=0.25, keep="all")["quaternion"] is None
    none_in_dwell_1 = [p for i, p in enumerate(poses) if i // 20 != 1]
    s = read_bag(str(write_bag(tmp_path / "c.bag", cmds, pos, none_in_dwell_1)), M, settle_time=0.25)
    assert s["quaternion"] is None and s["position"].shape == (4, 3)


def test_unpaired_measurements_and_capture_time_pairing(tmp_path):
    """Measurements whose stamp is no command's are dropped as unpaired; a motion-capture recording
    (stamps = capture times on the same clock, none a command stamp) is paired by time."""
    cmds, pos, _, levels, goal, truth = dwell_recording()
    pos = pos + [(T0 + int(1e9 * (0.5 + 0.02 * i)) + 7, T0 + 7 + i, goal[1]) for i in range(5)]
    s = read_bag(str(write_bag(tmp_path / "a", cmds, pos)), M)
    assert s["dropped"]["unpaired"] == 5 and s["quaternion"] is None
    np.testing.assert_array_equal(s["tensions"], levels)
    mocap = [(log, log - 1_000_000, p) for log, _, p in pos[:80]]  # capture 1 ms before arrival
    s = read_bag(str(write_bag(tmp_path / "b", cmds, mocap)), M)
    np.testing.assert_array_equal(s["tensions"], levels)
    np.testing.assert_allclose(s["position"], [r[3] for r in truth if r[1] == 19], atol=1e-12)
    with pytest.raises(RecordingError, match="mismatched stamps: 0 of 80"):  # by stamp: none pairs
        read_bag(str(write_bag(tmp_path / "c", cmds, mocap)), M, pairing="stamp")
    with pytest.raises(RecordingError, match="mismatched stamps: 39 of 80"):  # a mixture
        read_bag(str(write_bag(tmp_path / "d", cmds, mocap[:41] + pos[41:80])), M)


@pytest.mark.parametrize(
    "case, match",
    [
        ("no_commands", "no tension_state messages"),
        ("no_measurements", "no platform_position or platform_pose messages"),
        ("other_clock", "mismatched stamps"),
        ("nan_measurement", "1 of 80 platform_position messages hold NaN/inf"),
        ("nan_command", "tension_state messages hold NaN/inf"),
        ("wrong_length", "carries 9 tensions per message, the robot has 6"),
        ("never_settles", "no settled sample"),
        ("empty_dir", "an empty folder"),
        ("missing", "no such bag folder"),
        ("truncated", "truncated or damaged"),
    ],
)
def test_bad_recordings_are_one_clear_line(tmp_path, case, match):
    cmds, pos, poses, *_ = dwell_recording()
    n = M
    if case == "no_commands":
        bag = write_bag(tmp_path / "b", (), pos)
    elif case == "no_measurements":
        bag = write_bag(tmp_path / "b", cmds, ())
    elif case == "other_clock":
        bag = write_bag(tmp_path / "b", cmds, [(log, s + 3_600_000_000_000, p) for log, s, p in pos])
    elif case == "nan_measurement":
        pos[33] = (pos[33][0], pos[33][1], [0.0, np.nan, 0.29])
        bag = write_bag(tmp_path / "b", cmds, pos)
    elif case == "nan_command":
        cmds[5] = (cmds[5][0], cmds[5][1], np.full(M, np.inf))
        bag = write_bag(tmp_path / "b", cmds, pos)
    elif case == "wrong_length":
        bag, n = write_bag(tmp_path / "b", cmds, pos), 6
    elif case == "never_settles":
        moving = [(log, s, np.full(M, 0.01 * i)) for i, (log, s, _) in enumerate(cmds)]
        bag = write_bag(tmp_path / "b", moving, pos)
    elif case == "empty_dir":
        (bag := tmp_path / "empty").mkdir()
    elif case == "missing":
        bag = tmp_path / "nothing"
    else:  # a recorder killed before closing: an .mcap cut short, no metadata.yaml
        good = write_bag(tmp_path / "good", cmds, pos)
        (bag := tmp_path / "cut").mkdir()
        data = next(good.glob("*.mcap")).read_bytes()
        (bag / "cut_0.mcap").write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match=match) as err:
        read_bag(str(bag), n)
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)


def test_csv_has_the_agreed_columns_and_round_trips(tmp_path):
    cmds, pos, poses, levels, *_ = dwell_recording()
    s = read_bag(str(write_bag(tmp_path / "b", cmds, pos, poses)), M)
    csv = write_csv(s, tmp_path / "out" / "samples.csv")
    header = csv.read_text().splitlines()[0].split(",")
    assert (
        header
        == csv_header(M, True)
        == ["stamp", *(f"t{i}" for i in range(M)), "x", "y", "z"]
        + [
            "qx",
            "qy",
            "qz",
            "qw",
        ]
    )
    a = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_allclose(a[:, 0], s["stamp"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(a[:, 1 : 1 + M], s["tensions"], rtol=1e-8)
    np.testing.assert_allclose(a[:, 1 + M : 4 + M], s["position"], rtol=1e-8)
    np.testing.assert_allclose(a[:, 4 + M :], s["quaternion"], rtol=1e-8, atol=1e-12)
    s["quaternion"] = None
    assert write_csv(s, tmp_path / "p.csv").read_text().splitlines()[0].endswith(",x,y,z")


@pytest.mark.process
def test_command_line_counts_and_refuses_in_one_line(tmp_path):
    cmds, pos, *_ = dwell_recording()
    bag = write_bag(tmp_path / "b", cmds, pos)
    from pcr_core.recordings import main

    run = lambda *a: run_inline(main, "pcr_core.recordings", *a)  # noqa: E731  (its entry function)
    res = run(str(bag), "--json", "--csv", str(tmp_path / "s.csv"))
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 4 and out["dropped"]["not_settled"] > 0 and Path(out["csv"]).is_file()
    (tmp_path / "empty").mkdir()
    res = run(str(tmp_path / "empty"))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and res.stderr.startswith("pcr: error:")
    assert "Traceback" not in res.stderr


# ------------------------------------------------------------------------- a real recorded loop
def wait_ready(node, timeout: float) -> bool:
    """True once the node process logged its ``ready:`` line (False if it ended or timed out)."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end and node.alive:
        if "ready:" in node.log:
            return True
        time.sleep(0.2)
    return "ready:" in node.log


@pytest.mark.ros
@pytest.mark.process
def test_reader_on_a_closed_loop_recorded_by_trajectory_node(tmp_path):
    """inverse_node (physics) -> simulator_node (mismatched plant: 30 ms lag, E + 20 %, gravity, two
    biased tendons) -> trajectory_node playing waypoints with a dwell, recording with bag_path. Every
    kept sample is a dwell's command and the plant's settled pose for it: the plant's own statics
    of that command (bias added) give the measured position."""
    pytest.importorskip("rclpy")
    from pcr_core.plant import Plant
    from pcr_ros.bench.harness import NodeProcess, random_domain_id
    from pcr_ros.recording import read_bag as read_topics

    plant_file = ROOT / "config" / "plant_mismatch.yaml"
    from pcr_core.closed_chain import ParallelRobot
    from pcr_core.workspace import load_default_workspace

    ws = load_default_workspace(ParallelRobot.from_preset("accurate"))  # the uncalibrated robot's
    points = ws.sample(4, np.random.default_rng(3), margin=-5e-4)
    repeats, rate = 25, 50.0  # 0.5 s per point at 50 Hz
    rows = np.repeat(points, repeats, axis=0)
    plan = tmp_path / "plan.csv"
    np.savetxt(plan, rows, delimiter=",", header="x,y,z", comments="")
    domain, ns, bag = random_domain_id(), "/calrec", tmp_path / "bag"
    nodes = [
        NodeProcess("simulator_node", domain, {"robot": str(plant_file)}, namespace=ns),
        NodeProcess("inverse_node", domain, {"mode": "physics"}, namespace=ns),
    ]
    for n in nodes:  # the plant publishes before any command: the loop starts once both are up
        assert wait_ready(n, 300), n.log
    traj = NodeProcess(
        "trajectory_node",
        domain,
        {
            "shape": "waypoints",
            "waypoints_file": str(plan),
            "period": len(rows) / rate,
            "rate_hz": rate,
            "cycles": 1,
            "bag_path": str(bag),
        },
        namespace=ns,
    )
    try:
        assert traj.wait(300) == 0, traj.log
    finally:
        traj.stop()
        for n in nodes:
            n.stop()
    s = read_bag(str(bag), M)
    topics = read_topics(bag)
    efforts = {tuple(m.effort) for _, m in topics[f"{ns}/tension_state"]}
    # each point's dwell gives a sample (the first point also its settling stage before the cycle:
    # one dwell with the cycle's first point; the closing return to it may add one more)
    assert len(points) <= len(s["stamp"]) <= len(points) + 1, s
    assert s["dropped"]["not_settled"] > 0 and s["dropped"]["dwell_repeats"] > 0
    assert all(tuple(t) in efforts for t in s["tensions"])  # a command inverse_node really sent
    assert np.all(np.diff(s["stamp"]) > 0)
    plant = Plant.from_file(plant_file, actuator_time_constant=0.0)
    for t, p, q in zip(s["tensions"], s["position"], s["quaternion"]):
        eq = plant.robot.solve(np.clip(t + plant.tension_bias, plant.lo, plant.hi))
        assert eq.converged
        # settled through the 30 ms lag: within 10 um of the plant's statics (steps are mm; a late
        # simulator tick under load leaves a few um of the lag's tail)
        assert np.linalg.norm(eq.position - p) < 1e-5, (eq.position, p)
        from scipy.spatial.transform import Rotation

        angle = (Rotation.from_matrix(eq.rotation).inv() * Rotation.from_quat(q)).magnitude()
        assert angle < 1e-4
    # the dwells are the plan's points: each sample near one of them (the uncalibrated inverse
    # misses by the plant's mismatch, ~1 mm), every point found
    d = np.linalg.norm(s["position"][:, None, :] - points[None], axis=2)
    assert d.min(axis=1).max() < 3e-3 and set(d.argmin(axis=1)) == set(range(len(points)))


def test_a_repeated_waypoint_row_is_a_dwell():
    """trajectory_node's waypoints: a row repeated k times holds its point for k / rows of the cycle
    (with period = rows / rate_hz, one setpoint per row); without repeats the path keeps its
    constant speed (time along the polyline proportional to length)."""
    from pcr_ros.trajectories import path

    pts = np.array([[0.0, 0.0, 0.29], [0.01, 0.0, 0.29], [0.0, 0.01, 0.29]])
    rows = np.repeat(pts, 5, axis=0)  # 15 rows: 3 moves, 12 holds
    s = (np.arange(15) + 0.5) / 15  # mid-slot phases
    got = path("waypoints", s, None, 0.0, waypoints=rows)
    held = np.all(got[:, None, :] == pts[None], axis=2).any(axis=1)
    assert held.sum() == 12  # 4 of each point's 5 slots on the point itself
    which = [int(np.flatnonzero(np.all(pts == g, axis=1))[0]) for g in got[held]]
    assert which == [0] * 4 + [1] * 4 + [2] * 4
    plain = path("waypoints", np.linspace(0, 1, 301), None, 0.0, waypoints=pts)
    step = np.linalg.norm(np.diff(plain, axis=0), axis=1)
    np.testing.assert_allclose(step[step > 0], step.max(), rtol=0.3)  # corners cut only
    lengths = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    corner = path("waypoints", lengths[0] / lengths.sum(), None, 0.0, waypoints=pts)
    np.testing.assert_allclose(corner, pts[1], atol=1e-15)  # time share = length share

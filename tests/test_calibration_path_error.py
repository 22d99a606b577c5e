"""The over-ROS figure's error against the path (scripts/calibration_run.py ``circle_path_errors``):
trajectory_node's ``path_rms_mm`` measure again from what a circle run records, each sampled point
against the circle at the instant its stamp names.

A setpoint stream as trajectory_node makes it (the phase advancing on a jittered clock, a stall, each
setpoint led by half a period, the held first point before the run) and sampled points on the path at
their instants plus a known offset: the offset comes back exactly, which it does only when each
setpoint's phase, the lead and the pairing by stamp are all right.

A 100 Hz circle run written as a bag (``report`` on an ``evaluate --rate-hz 100`` folder): its hold, on-time
test and path phase follow the rate the folder's report.json records, and the same bags read with a 50 Hz
hold give other figures.
"""

from __future__ import annotations

import numpy as np
import pytest
from calibration_script import script  # noqa: F401 (the fixture)

RATE_HZ, PERIOD, CYCLES = 50.0, 2.0, 3.0
CENTRE, SIZE = np.array([0.001, -0.002, 0.2965]), 0.01


def _stream(seed: int = 0, lead: bool = True):
    """(setpoint stamps ns, setpoints m, the running timeline [(stamp ns, phase)]) of a circle run: 20
    held first points, then setpoints every 20 ms +- 3 ms with one 150 ms stall, until phase CYCLES."""
    from pcr_ros.trajectories import path

    rng = np.random.default_rng(seed)
    t0 = 1_700_000_000 * 10**9
    stamps = [t0 + k * 20_000_000 for k in range(20)]
    points = [path("circle", 0.0, CENTRE, SIZE)] * 20
    timeline, t, phase = [], stamps[-1], 0.0
    shift = 0.5 / (RATE_HZ * PERIOD) if lead else 0.0
    while phase < CYCLES:
        dt = 0.150 if len(timeline) == 77 else 0.020 + rng.uniform(-0.003, 0.003)
        t, phase = t + int(dt * 1e9), (phase + dt / PERIOD) if timeline else 0.0
        if phase >= CYCLES:
            break
        stamps.append(t)
        points.append(path("circle", phase + shift, CENTRE, SIZE))
        timeline.append((t, phase))
    return np.array(stamps, dtype=np.int64), np.array(points), timeline


def test_a_known_offset_from_the_path_comes_back_exactly(script):
    from pcr_ros.trajectories import path
    from pcr_ros.trajectory_node import path_phase

    stamps, points, timeline = _stream()
    rng = np.random.default_rng(1)
    s_stamp = np.sort(rng.integers(stamps[0], stamps[-1] + 10**9, 900))  # before, during and after
    offset = np.array([3e-5, -2e-5, 1e-5])
    shown = np.full((len(s_stamp), 3), np.nan)
    expect = []
    for i, s in enumerate(s_stamp.tolist()):
        ph = path_phase(timeline, s, PERIOD, 1.0 / RATE_HZ)
        if ph is not None and ph < CYCLES:
            shown[i] = path("circle", ph, CENTRE, SIZE) + offset
            expect.append(i)
        else:
            shown[i] = CENTRE  # left out: not on the run's path
    got = script.circle_path_errors(stamps, points, s_stamp, shown, PERIOD, CYCLES)
    assert 700 < len(expect) < 900
    np.testing.assert_array_equal(got["stamp_ns"], s_stamp[expect])
    np.testing.assert_allclose(got["error"], np.tile(offset, (len(expect), 1)), atol=1e-12)
    np.testing.assert_allclose(got["centre"], CENTRE, atol=1e-12)
    assert got["radius"] == pytest.approx(SIZE, abs=1e-12)


def test_the_held_setpoint_is_charged_where_the_path_is_not(script):
    """The platform exactly on the held setpoint (a staircase) is off the path by up to a hold's
    travel: the measure sees the path, not the setpoint."""
    stamps, points, _ = _stream(seed=2)
    s_stamp = stamps[20:] + 10_000_000  # 10 ms into each hold, showing that hold's setpoint
    got = script.circle_path_errors(stamps, points, s_stamp, points[20:], PERIOD, CYCLES)
    # the setpoint leads its stamp by half a hold (10 ms): 10 ms into its hold it is on the path
    assert np.max(np.linalg.norm(got["error"], axis=1)) < 1e-12
    # at the start of its hold it is half a hold ahead: the chord of 10 ms along the circle
    shifted = script.circle_path_errors(stamps, points, stamps[20:], points[20:], PERIOD, CYCLES)
    chord = 2 * SIZE * np.sin(np.pi * 0.010 / PERIOD)
    np.testing.assert_allclose(np.linalg.norm(shifted["error"], axis=1), chord, rtol=1e-9)


def test_not_a_circle_or_not_moving_is_one_clear_error(script):
    stamps, points, _ = _stream()
    bent = points.copy()
    bent[40:, 2] += 1e-4
    with pytest.raises(ValueError, match="not on one horizontal circle"):
        script.circle_path_errors(stamps, bent, stamps, points, PERIOD, CYCLES)
    still = np.repeat(points[:1], len(points), axis=0)
    with pytest.raises(ValueError, match="never move"):
        script.circle_path_errors(stamps, still, stamps, points, PERIOD, CYCLES)


def _write_run(bag, rate_hz: float, period: float, offset: np.ndarray):
    """A circle run as ``evaluate`` records it at trajectory_node's ``rate_hz``, written with rosbags'
    writer (real CDR, the recorder's format): 20 held first points, then setpoints every 1 / rate_hz s
    (one 25 ms gap) led by half a period; each command arrives 3 or 7 ms after its stamp (in turn), its
    ``platform_pose`` 4 ms after that and a ``platform_position_sampled`` point half a period into its
    hold, both ``offset`` (m) off (the pose from the held setpoint, the sample from the path at its
    instant). Returns the number of running setpoint gaps."""
    from pathlib import Path

    from rosbags.rosbag2 import StoragePlugin, Writer

    from pcr_ros.messages import typestore
    from pcr_ros.trajectories import path
    from pcr_ros.trajectory_node import path_phase

    store, hold_ns = typestore(), int(round(1e9 / rate_hz))
    T = store.types

    def header(ns: int):
        stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="pcr_base")

    def point(ns: int, p):
        return T["geometry_msgs/msg/PointStamped"](header=header(ns), point=T["geometry_msgs/msg/Point"](*p))

    t0 = 1_700_000_000 * 10**9
    stamps = [t0 + k * hold_ns for k in range(20)]
    setpoints = [path("circle", 0.0, CENTRE, SIZE)] * 20
    timeline, t, phase = [], stamps[-1], 0.0
    while True:
        dt = 25_000_000 if len(timeline) == 150 else hold_ns
        t, phase = t + dt, (phase + 1e-9 * dt / period) if timeline else 0.0
        if phase >= CYCLES:
            break
        stamps.append(t)
        setpoints.append(path("circle", phase + 0.5 / (rate_hz * period), CENTRE, SIZE))
        timeline.append((t, phase))
    rows = []
    with Writer(Path(bag), version=9, storage_plugin=StoragePlugin.MCAP) as w:
        topics = {
            name: w.add_connection(f"/cal_run/{name}", kind, typestore=store)
            for name, kind in (
                ("target_stamped", "geometry_msgs/msg/PointStamped"),
                ("tension_state", "sensor_msgs/msg/JointState"),
                ("platform_pose", "geometry_msgs/msg/PoseStamped"),
                ("platform_position_sampled", "geometry_msgs/msg/PointStamped"),
            )
        }
        for k, (stamp, target) in enumerate(zip(stamps, setpoints)):
            arrival = stamp + (3_000_000 if k % 2 else 7_000_000)
            command = T["sensor_msgs/msg/JointState"](
                header=header(stamp), name=[], position=np.zeros(0), velocity=np.zeros(0), effort=np.ones(9)
            )
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](*(target + offset)),
                orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
            )
            pose = T["geometry_msgs/msg/PoseStamped"](header=header(stamp), pose=pose)
            rows += [
                (stamp, "target_stamped", point(stamp, target)),
                (arrival, "tension_state", command),
                (arrival + 4_000_000, "platform_pose", pose),
            ]
            if k >= 20:
                shown = stamp + hold_ns // 2
                on_path = path("circle", path_phase(timeline, shown, period, 1.0 / rate_hz), CENTRE, SIZE)
                sample = point(shown, on_path + offset)
                rows.append((arrival + 5_000_000, "platform_position_sampled", sample))
        for log, name, msg in sorted(rows, key=lambda r: r[0]):
            w.write(topics[name], log, store.serialize_cdr(msg, msg.__msgtype__))
    return len(timeline) - 1


def test_report_analyses_a_run_at_the_rate_its_folder_records(script, tmp_path, capsys):
    """``report`` on a 100 Hz default-circle run reads rate_hz 100 back from the folder's report.json:
    the offset comes back against the path, the commands 7 ms late are late (over half a 10 ms hold)
    and the 25 ms gap is a late setpoint. The same bags analysed with a 50 Hz hold (a folder without a
    recorded rate) get the path's phase wrong by a quarter hold, call every command on time and the gap
    not late: the test tells the two rates apart."""
    import json
    import shutil

    offset = np.array([2e-5, -1e-5, 1e-5])
    fast = tmp_path / "fast"
    fast.mkdir()
    gaps = _write_run(fast / "run_circle_bag", 100.0, 4.0, offset)
    (fast / "report.json").write_text(json.dumps({"rate_hz": 100.0}))
    slow = tmp_path / "slow"
    slow.mkdir()
    shutil.copytree(fast / "run_circle_bag", slow / "run_circle_bag")

    def report(out):
        capsys.readouterr()
        assert script.main(["report", "run", "--out", str(out)]) == 0
        return json.loads(capsys.readouterr().out)

    got = report(fast)
    c, off_mm = got["run"]["circle"], 1e3 * np.linalg.norm(offset)
    assert got["rate_hz"] == 100.0 and set(got["run"]) == {"circle"} and "figure" not in got
    assert c["recorded_path_rms_mm"] == pytest.approx(off_mm, abs=1e-4)
    assert c["recorded_path_max_mm"] == pytest.approx(off_mm, abs=1e-4)
    assert c["rms_mm"] == pytest.approx(off_mm, abs=1e-9)  # stamp-paired: the same at any rate
    assert c["on_time"] == pytest.approx(0.5, abs=0.01)
    assert c["setpoints_late"] == pytest.approx(1.0 / gaps)
    assert c["age_ms_p50"] == pytest.approx(4.0) and 3.0 <= c["transport_ms_p50"] <= 7.0

    wrong = report(slow)["run"]["circle"]  # no report.json: trajectory_node's default, 50 Hz
    assert wrong["recorded_path_rms_mm"] > off_mm + 0.05  # the path a quarter hold (2.5 ms) off
    assert wrong["on_time"] == 1.0 and wrong["setpoints_late"] == 0.0
    assert wrong["rms_mm"] == pytest.approx(off_mm, abs=1e-9)


@pytest.mark.parametrize("rate", ["0", "nan", "fast", "5000"])
def test_a_bad_rate_is_refused_before_anything_runs(script, tmp_path, capsys, rate):
    with pytest.raises(SystemExit) as stop:
        script.main(["evaluate", "x=", "--out", str(tmp_path / "out"), "--rate-hz", rate])
    assert stop.value.code == 2
    assert "a setpoint rate in [1, 2000] Hz" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_resuming_a_folder_at_another_rate_is_refused(script, tmp_path, capsys):
    """``evaluate --resume`` never mixes rates in one folder: one line, nothing run or written."""
    import json

    out = tmp_path / "runs"
    (out / "calibrated_circle_bag").mkdir(parents=True)
    (out / "report.json").write_text(json.dumps({"rate_hz": 100.0}))
    before = sorted(p.name for p in out.rglob("*"))
    with pytest.raises(SystemExit) as stop:
        script.main(["evaluate", "calibrated=", "--out", str(out), "--runs", "circle", "--resume"])
    assert "holds runs at rate_hz 100, not 50" in str(stop.value.code)
    assert sorted(p.name for p in out.rglob("*")) == before
    assert json.loads((out / "report.json").read_text()) == {"rate_hz": 100.0}

"""Runs recorded as rosbag2 MCAP: the recorder in a node writes what it receives over DDS; the bag
is read back with rosbags (topics, types, counts, stamps); ``pcr plot-run`` redraws a recorded run."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from cli_run import pcr_inline, pcr_process

pytest.importorskip("rclpy")
pytest.importorskip("rosbags")

from pcr_ros.bench.harness import Probe, random_domain_id  # noqa: E402
from pcr_ros.recording import RUN_TOPICS, BagRecorder, load_run, read_bag, samples_from_csv  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"
N = 25


def _message(msgtype: str, i: int, stamp):
    from pcr_ros.recording import _message_class

    msg = _message_class(msgtype)()
    if hasattr(msg, "header"):
        msg.header.stamp = stamp
        msg.header.frame_id = "pcr_base"
    if msgtype.endswith("/Point"):
        msg.x = 0.001 * i
    elif msgtype.endswith("/PointStamped"):
        msg.point.z = 0.29 + 1e-4 * i
    elif msgtype.endswith("/Vector3Stamped"):
        msg.vector.x = 1e-5 * i
    elif msgtype.endswith("/Float64MultiArray"):
        msg.data = [float(i)] * 9
    elif msgtype.endswith("/JointState"):
        msg.name = [f"t{k}" for k in range(9)]
        msg.effort = [float(i)] * 9
    return msg


@pytest.fixture(scope="module")
def probe():
    p = Probe(random_domain_id(), "pcr_recording_probe")
    yield p
    p.close()


@pytest.mark.ros
def test_recorder_writes_every_topic_with_types_counts_and_stamps(probe, tmp_path):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from pcr_ros.recording import _message_class

    bag = tmp_path / "run"
    rec_node = rclpy.create_node("pcr_recorder_test", namespace="/rec", context=probe.context)
    probe.executor.add_node(rec_node)
    recorder = BagRecorder(rec_node, bag)
    with pytest.raises(FileExistsError):
        BagRecorder(rec_node, bag)  # never overwrites a recording
    pub_node = rclpy.create_node("pcr_recording_publisher", namespace="/rec", context=probe.context)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {t: pub_node.create_publisher(_message_class(mt), t, qos) for t, mt in RUN_TOPICS.items()}
    assert probe.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 30.0)
    sent = {}
    for i in range(N):
        stamp = pub_node.get_clock().now().to_msg()
        for topic, mt in RUN_TOPICS.items():
            pubs[topic].publish(_message(mt, i, stamp))
            sent.setdefault(rec_node.resolve_topic_name(topic), []).append(stamp)
        probe.spin_for(0.005)
    # /diagnostics is absolute: any other node of this domain (another test's, alive or lingering)
    # publishes there too, so it is counted at least N and ours are picked out by their stamps below
    assert probe.spin_until(lambda: all(c >= N for c in recorder.counts.values()), 30.0), recorder.counts
    probe.spin_for(0.2)  # nothing of ours is still on its way (counted exactly below)
    counts = recorder.close()
    probe.executor.remove_node(rec_node)
    rec_node.destroy_node()
    pub_node.destroy_node()

    assert (bag / "metadata.yaml").is_file() and len(list(bag.glob("*.mcap"))) == 1
    msgs = read_bag(bag)
    expected_topics = {rec_node_name for rec_node_name in sent}
    assert set(msgs) == expected_topics == set(counts)
    assert "/diagnostics" in msgs and "/rec/tensions" in msgs  # absolute and namespaced names

    from rosbags.highlevel import AnyReader

    foreign = counts["/diagnostics"] - N
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert reader.message_count == N * len(RUN_TOPICS) + foreign
    ours = {(s.sec, s.nanosec) for s in sent["/diagnostics"]}
    for topic, mt in RUN_TOPICS.items():
        name = "/diagnostics" if topic.startswith("/") else f"/rec/{topic}"
        assert types[name] == mt
        got = msgs[name]
        if name == "/diagnostics":  # ours: empty status lists with the stamps we sent
            got = [
                (t, m)
                for t, m in got
                if not m.status and (m.header.stamp.sec, m.header.stamp.nanosec) in ours
            ]
        else:
            assert counts[name] == N, (name, counts[name])
        assert len(got) == N
        log_times = [t for t, _ in got]
        assert log_times == sorted(log_times)
        if hasattr(got[0][1], "header"):
            stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in got]
            assert stamps == [(s.sec, s.nanosec) for s in sent[name]]  # in order, none lost
            assert all(m.header.frame_id == "pcr_base" for _, m in got)
    assert [m.data.tolist() for _, m in msgs["/rec/tensions"]] == [[float(i)] * 9 for i in range(N)]

    run = load_run(bag)  # tracking_error paired with the platform_position of the same stamp
    assert len(run.time) == N and run.time[0] == 0.0
    np.testing.assert_allclose(run.measured[:, 2], 0.29 + 1e-4 * np.arange(N))
    np.testing.assert_allclose(run.error[:, 0], 1e-5 * np.arange(N), atol=1e-15)


@pytest.mark.process
def test_plot_run_from_csv_and_bad_input(tmp_path):
    t = np.linspace(0, 4, 81)
    target = np.c_[0.01 * np.cos(t), 0.01 * np.sin(t), 0.295 + 0.002 * t]
    measured = target + 1e-4
    err = np.linalg.norm(measured - target, axis=1)
    csv = tmp_path / "run.csv"
    np.savetxt(
        csv,
        np.c_[t, np.zeros_like(t), target, measured, err],
        delimiter=",",
        comments="",
        header="time_s,cycle,target_x_m,target_y_m,target_z_m,measured_x_m,measured_y_m,measured_z_m,error_m",
    )
    run = samples_from_csv(csv)
    np.testing.assert_allclose(run.error, 1e-4)
    res = pcr_process("plot-run", csv, "--json")  # the installed console script
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["samples"] == 81 and out["rms_mm"] == pytest.approx(np.sqrt(3) * 0.1, rel=1e-6)
    assert Path(out["plot"]).read_bytes()[:8] == PNG
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    for arg in (str(bad), str(tmp_path / "missing")):
        res = pcr_inline("plot-run", arg)  # the entry function in this process
        assert res.returncode == 2 and res.stderr.startswith("pcr: error:") and "Traceback" not in res.stderr


@pytest.mark.ros
def test_trajectory_node_records_the_closed_loop_run(probe, tmp_path):
    """The three nodes in separate processes; trajectory_node records the run (bag_path): every topic
    with its type; what the trajectory node itself published (targets, tracking errors) exactly as
    many times as its own summary says; the others present with ordered stamps."""
    from pcr_ros.bench.harness import NodeProcess

    domain = probe.context.get_domain_id()
    ns, bag, csv = "/bagrun", tmp_path / "run1", tmp_path / "run1.csv"
    nodes = [
        NodeProcess("inverse_node", domain, namespace=ns),
        NodeProcess("simulator_node", domain, namespace=ns),
    ]
    traj = None
    try:
        # the loop's nodes first (their start-up takes long on a loaded machine), and a generous
        # measurement_timeout: the run waits for the loop, not for a fixed time
        end = time.monotonic() + 240
        while not all("ready" in n.log for n in nodes) and time.monotonic() < end:
            assert all(n.alive for n in nodes), [n.log for n in nodes]
            time.sleep(0.2)
        traj = NodeProcess(
            "trajectory_node",
            domain,
            {
                "cycles": 1,
                "period": 2.0,
                "rate_hz": 40.0,
                "bag_path": str(bag),
                "output_csv": str(csv),
                "measurement_timeout": 120.0,
            },
            namespace=ns,
        )
        assert traj.wait(240) == 0, traj.log
    finally:
        if traj is not None:
            traj.stop()
        for n in nodes:
            n.stop()
    summary = json.loads(traj.log.split("summary ", 1)[1].splitlines()[0])
    msgs = read_bag(bag)
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
    expected = {("/diagnostics" if t.startswith("/") else f"{ns}/{t}"): mt for t, mt in RUN_TOPICS.items()}
    assert types == expected
    # every setpoint goes out as Point and PointStamped (also while settling: more than "setpoints")
    assert len(msgs[f"{ns}/target"]) == len(msgs[f"{ns}/target_stamped"]) >= summary["setpoints"] > 0
    assert (
        len(msgs[f"{ns}/tracking_error"])
        == summary["samples"]
        == len(np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2))
    )
    for topic in ("tensions", "tension_state", "platform_position", "platform_pose"):
        assert len(msgs[f"{ns}/{topic}"]) > 0, topic
    assert len(msgs["/diagnostics"]) > 0
    for topic, got in msgs.items():
        log_times = [t for t, _ in got]
        assert log_times == sorted(log_times), topic
        if topic.rsplit("/", 1)[-1] == "target_stamped":  # stamped when sent
            stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for _, m in got]
            assert stamps == sorted(stamps) and stamps[0] > 0, topic
    # a tracking error carries its measurement's stamp (which the loop carried from the command it
    # answers: a ramp step's own time, or an older target's, so not in sending order): paired by it
    measured = {(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in msgs[f"{ns}/platform_position"]}
    errors = [(m.header.stamp.sec, m.header.stamp.nanosec) for _, m in msgs[f"{ns}/tracking_error"]]
    assert errors and all(st in measured for st in errors), sorted(set(errors) - measured)[:5]
    run = load_run(bag)
    rows = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2)
    np.testing.assert_allclose(np.linalg.norm(run.error, axis=1), rows[:, 8], atol=1e-9)


def test_trajectory_csv_and_figure_round_trip(tmp_path):
    """The trajectory node's CSV (TrackingLog, all its columns) is what plot-run reads back; the
    node's own figure is the same four-view figure."""
    from pcr_ros.tracking_error import TrackingLog

    log = TrackingLog(tmp_path / "run.csv.partial")  # the node streams its samples like this
    t = np.linspace(0, 2, 41)
    for k, ti in enumerate(t):
        target = np.array([0.01 * np.cos(ti), 0.01 * np.sin(ti), 0.296 + 0.001 * ti])
        log.add(
            float(ti),
            k // 20,
            target,
            target + [1e-4, 0, -2e-4],
            paired=target + [5e-5, 0, 0],
            latency_s=0.002,
        )
    csv = log.write_csv(tmp_path / "run.csv")
    run = samples_from_csv(csv)
    np.testing.assert_allclose(run.error, np.tile([1e-4, 0, -2e-4], (41, 1)), atol=1e-9)  # %.9g CSV
    np.testing.assert_allclose(run.time, t, atol=1e-9)
    assert run.model_error is not None
    assert log.write_plot(tmp_path / "run.png").read_bytes()[:8] == PNG


def test_tracking_figure_names_no_line_hidden_under_another():
    """A legend entry per visible line: achieved on the target (and a paired error equal to the
    latest-setpoint error) is one line with one entry saying so; apart, each has its own."""
    from pcr_core.figures import pyplot
    from pcr_ros.recording import _hidden, _target_and_achieved

    t = np.linspace(0.0, 1.0, 50)
    y = np.sin(2 * np.pi * t)
    assert _hidden(y, y + 1e-4) and not _hidden(y, y + 0.1)
    fig, (on, off) = pyplot().subplots(1, 2)
    _target_and_achieved(on, t, y, t, y + 1e-5, np.full(50, 1e-5))
    _target_and_achieved(off, t, y, t, y + 0.2, np.full(50, 0.2))
    assert [x.get_text() for x in on.get_legend().get_texts()] == ["achieved = target (within 1e-05 mm)"]
    assert len(on.get_lines()) == 1
    assert [x.get_text() for x in off.get_legend().get_texts()] == ["target", "achieved"]
    # over time: the scale is the values' span, not the time axis (0.02 mm apart on a 0.04 mm span)
    z = pyplot().subplots(1, 1)[1]
    _target_and_achieved(z, t, np.full(50, 296.48), t, 296.48 + 0.02 * y, 0.02 * y)
    assert [x.get_text() for x in z.get_legend().get_texts()] == ["target", "achieved"]

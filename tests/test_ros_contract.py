"""Node-independent pieces of pcr_ros: parameter specs vs msgs_doc, message conversion, the tension
guard, trajectory shapes and waypoint files, tracking statistics. Fast; real code, no ROS graph."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pcr_ros import inverse_node, messages, simulator_node, trajectory_node
from pcr_ros.params import Param
from pcr_ros.safety import TensionGuard
from pcr_ros.tracking_error import LatencyHistogram, OrientationStats, TrackingLog
from pcr_ros.trajectories import SHAPES, load_waypoints, path

ROOT = Path(__file__).resolve().parents[1]
NODES = (inverse_node, simulator_node, trajectory_node)


@pytest.mark.parametrize("node", NODES, ids=lambda m: m.__name__.split(".")[-1])
def test_msgs_doc_lists_every_parameter_exactly(node):
    doc = (ROOT / "msgs_doc" / "README.md").read_text()
    for p in node.PARAMS:
        assert p.doc_row() in doc, f"msgs_doc/README.md is out of date for {p.name}:\n{p.doc_row()}"
        assert p.description and p.check(p.default) is None, p.name


@pytest.mark.parametrize("node", NODES, ids=lambda m: m.__name__.split(".")[-1])
def test_descriptors_carry_type_range_and_description(node):
    from rcl_interfaces.msg import ParameterType

    for p in node.PARAMS:
        d = p.descriptor()
        assert d.description == p.description and d.read_only == p.read_only
        if p.range is not None and p.type is float:
            r = d.floating_point_range[0]
            assert (r.from_value, r.to_value) == p.range
            assert d.type == ParameterType.PARAMETER_DOUBLE
        if p.range is not None and p.type is int:
            assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == p.range


def test_param_check_rejects_with_reasons():
    p = Param("rate", 50.0, "a rate, Hz", range=(1.0, 100.0))
    assert p.check(10.0) is None and p.check(10) is None
    assert "outside" in p.check(1000.0)
    assert "finite" in p.check(math.nan) and "finite" in p.check(math.inf)
    assert "must be float" in p.check("fast")
    assert "must be float" in p.check(True)
    c = Param("mode", "ann", "mode", choices=("ann", "physics"))
    assert "not one of" in c.check("magic")
    a = Param("centre", None, "centre", length=3)
    assert a.check(None) is None and a.check([0.0, 0.0, 0.3]) is None
    assert a.check([0.0, 0.3]) and a.check([0.0, math.nan, 0.3])


def test_tension_message_round_trip_and_layout():
    t = np.arange(9, dtype=float)
    msg = messages.tensions_msg(t)
    assert [d.label for d in msg.layout.dim] == ["leg", "tendon"]
    assert [(d.size, d.stride) for d in msg.layout.dim] == [(3, 9), (3, 3)]
    np.testing.assert_array_equal(messages.tension_array(msg), t)
    msg.data = [1.0] * 8
    with pytest.raises(messages.BadMessage, match="expected 9"):
        messages.tension_array(msg)
    msg.data = [1.0] * 8 + [math.nan]
    with pytest.raises(messages.BadMessage, match="NaN"):
        messages.tension_array(msg)
    lo, hi = np.zeros(9), np.full(9, 20.0)
    with pytest.raises(messages.BadMessage, match="leg2_t2"):
        messages.check_bounds(np.r_[np.ones(8), 25.0], lo, hi)
    with pytest.raises(messages.BadMessage, match="leg0_t0"):
        messages.check_bounds(np.r_[-1.0, np.ones(8)], lo, hi)
    assert messages.TENSION_NAMES[3] == "leg1_t0"


def _wire_cases(rng, frame, k):
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, PoseStamped
    from scipy.spatial.transform import Rotation
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    stamp = Time(sec=int(rng.integers(0, 2**31 - 1)), nanosec=int(rng.integers(0, 10**9)))
    t = rng.uniform(0.0, 20.0, 9) * 10.0 ** rng.integers(-12, 3)
    p, R = rng.normal(size=3), Rotation.random(random_state=k).as_matrix()
    return (
        ("tensions", messages.tension_wire(), messages.tensions_msg(t), Float64MultiArray, t.tolist(), None),
        (
            "tension_state",
            messages.tension_state_wire(frame),
            messages.joint_state_msg(t, stamp, frame),
            JointState,
            t.tolist(),
            stamp,
        ),
        (
            "point",
            messages.point_wire(frame),
            messages.point_stamped_msg(p, stamp, frame),
            PointStamped,
            p.tolist(),
            stamp,
        ),
        (
            "pose",
            messages.pose_wire(frame),
            messages.pose_stamped_msg(p, R, stamp, frame),
            PoseStamped,
            messages.pose_values(p, R),
            stamp,
        ),
    )


@pytest.mark.parametrize("frame", ["pcr_base", "a_much_longer_frame_name/with/slashes", ""])
def test_serialized_wires_equal_the_built_messages(frame):
    """The nodes publish tensions, tension_state, platform_position and platform_pose as bytes patched
    into a template (messages.Wire): deserialized, each equals the message built field by field."""
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(3)
    for k in range(5):
        for name, wire, built, typ, values, stamp in _wire_cases(rng, frame, k):
            raw = wire.encode(values, stamp, frame)
            assert isinstance(raw, bytes), name  # the serialized path, not the fallback
            assert deserialize_message(raw, typ) == built, name


def test_serialized_wires_are_the_bytes_a_publication_carries():
    """Over DDS (two nodes, one process): a built message published as usual arrives with the same
    length as the wire's bytes and equal to it once decoded; and the wire's bytes, published, arrive
    decoded as the built message."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.serialization import deserialize_message

    rng = np.random.default_rng(5)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(rng.integers(100, 200)))
    try:
        a, b = rclpy.create_node("wire_a", context=ctx), rclpy.create_node("wire_b", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(a)
        ex.add_node(b)
        for name, wire, built, typ, values, stamp in _wire_cases(rng, "pcr_base", 0):
            pub, got = a.create_publisher(typ, f"w_{name}", 10), []
            b.create_subscription(typ, f"w_{name}", got.append, 10, raw=True)
            for _ in range(100):
                if pub.get_subscription_count():
                    break
                ex.spin_once(timeout_sec=0.1)
            raw = wire.encode(values, stamp, "pcr_base")
            pub.publish(built)
            pub.publish(raw)
            for _ in range(100):
                if len(got) == 2:
                    break
                ex.spin_once(timeout_sec=0.1)
            assert len(got) == 2, name
            assert len(got[0]) == len(raw), name
            assert deserialize_message(got[0], typ) == deserialize_message(raw, typ) == built, name
            assert deserialize_message(got[1], typ) == built, name
    finally:
        rclpy.shutdown(context=ctx)


def test_point_conversion_rejects_non_finite():
    from geometry_msgs.msg import Point

    np.testing.assert_array_equal(messages.point_array(Point(x=1.0, y=2.0, z=3.0)), [1, 2, 3])
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(messages.BadMessage):
            messages.point_array(Point(x=0.0, y=bad, z=0.3))


@pytest.mark.parametrize(
    "euler", [[0.1, -0.2, 0.3], [3.0, 0.1, -0.2], [0.0, 3.1, 0.0], [0.0, 0.0, -3.1], [0.0, 0.0, 0.0]]
)
def test_pose_quaternion_from_rotation(euler):
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", euler).as_matrix()
    from builtin_interfaces.msg import Time

    msg = messages.pose_stamped_msg(np.array([0.0, 0.0, 0.3]), R, Time(sec=1), "pcr_base")
    assert msg.header.frame_id == "pcr_base" and msg.header.stamp.sec == 1
    q = msg.pose.orientation
    np.testing.assert_allclose(Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix(), R, atol=1e-12)


def test_guard_bounds_and_slew_rate():
    g = TensionGuard(np.zeros(9), np.full(9, 20.0), max_rate=100.0, now_s=0.0, max_interval=0.05)
    out, limited = g.limit(np.full(9, 50.0), 0.05)  # 5 N allowed after 50 ms from the slack start
    assert limited and np.allclose(out, 5.0)
    g.commit(out, 0.05)
    out, limited = g.limit(np.full(9, 6.0), 0.10)
    assert not limited and np.allclose(out, 6.0)
    g.configure(np.zeros(9), np.full(9, 4.0), 0.0)  # tighter bounds win over the slew history
    out, _ = g.limit(np.full(9, 6.0), 0.11)
    assert np.all(out <= 4.0)
    with pytest.raises(ValueError):
        g.configure(np.zeros(9), -np.ones(9), 1.0)


def test_guard_pause_banks_no_step():
    """Idle time does not accumulate: after a 10 s pause one step is still max_rate * max_interval."""
    g = TensionGuard(np.zeros(9), np.full(9, 20.0), max_rate=1.0, now_s=0.0, max_interval=0.02)
    out, limited = g.limit(np.full(9, 10.0), 10.0)
    assert limited and np.allclose(out, 0.02)
    g.commit(out, 10.0)
    out, _ = g.limit(np.full(9, 10.0), 10.01)  # 10 ms later: 0.01 N more
    assert np.allclose(out, 0.03)


@pytest.mark.parametrize("shape", [s for s in SHAPES if s != "waypoints"])
def test_shapes_are_closed_sized_and_centred(shape):
    c = np.array([0.001, -0.002, 0.29])
    s = np.linspace(0.0, 1.0, 401)
    p = path(shape, s, c, 0.01)
    assert p.shape == (401, 3) and np.all(np.isfinite(p))
    np.testing.assert_allclose(p[0], p[-1], atol=1e-12)
    np.testing.assert_allclose(p.mean(axis=0)[:2], c[:2], atol=2e-4)
    assert 0.004 < np.abs(p - c).max() <= 0.0100001 + 1e-12
    if shape == "circle":
        np.testing.assert_allclose(np.linalg.norm(p[:, :2] - c[:2], axis=1), 0.01)
        np.testing.assert_allclose(p[:, 2], c[2])


def test_waypoints_csv_yaml_and_bad_files(tmp_path):
    csv = tmp_path / "w.csv"
    csv.write_text("x,y,z\n0,0,0.3\n0.01,0,0.3\n0.01,0.01,0.3\n")
    yml = tmp_path / "w.yaml"
    yml.write_text("waypoints:\n  - [0, 0, 0.3]\n  - [0.01, 0, 0.3]\n  - [0.01, 0.01, 0.3]\n")
    a, b = load_waypoints(csv), load_waypoints(yml)
    np.testing.assert_array_equal(a, b)
    p = path("waypoints", np.linspace(0, 1, 9), None, 0.0, waypoints=a)
    np.testing.assert_allclose(p[0], a[0]) and np.testing.assert_allclose(p[-1], a[0])
    for text in ("0,0\n1,1\n", "0,0,nan\n0,0,1\n", "a,b,c\nx,y,z\n"):
        csv.write_text(text)
        with pytest.raises(ValueError):
            load_waypoints(csv)
    with pytest.raises(ValueError):
        load_waypoints(tmp_path / "missing.csv")


def test_tracking_log_without_samples_has_no_statistic():
    s = TrackingLog().summary()
    assert s == {"samples": 0, "paired": 0, "cycles": []}
    assert OrientationStats().summary() == {"orientation_samples": 0}
    assert math.isnan(LatencyHistogram().percentile(50))


def test_tracking_log_paired_errors_and_latency():
    log = TrackingLog()
    for i in range(4):  # the measurement answers the previous setpoint exactly (one period of lag)
        log.add(
            0.1 * i,
            0,
            np.array([0.001 * (i + 1), 0, 0]),
            np.array([0.001 * i, 0, 0]),
            paired=np.array([0.001 * i, 0, 0]),
            latency_s=0.002 * (i + 1),
        )
    log.add(0.5, 0, np.zeros(3), np.array([0.0, 0.0, 0.0005]))  # unpaired
    s = log.summary()
    assert s["samples"] == 5 and s["paired"] == 4
    assert s["model_max_m"] == 0.0 and s["max_m"] == pytest.approx(0.001)
    assert s["latency_ms_p50"] == pytest.approx(5.0, rel=0.01) and s["latency_ms_p99"] <= 8.0


def _stream(rng, n, cycles, spool=None):
    """A run of ``n`` random samples through TrackingLog; returns it and the arrays numpy sees."""
    log = TrackingLog(spool)
    t = np.cumsum(rng.uniform(0.001, 0.01, n))
    cyc = np.sort(rng.integers(0, cycles, n))
    target = rng.normal(0, 0.01, (n, 3)) + [0, 0, 0.29]
    measured = target + rng.normal(0, 1e-3, (n, 3))
    paired = target + rng.normal(0, 5e-4, (n, 3))
    has = rng.random(n) < 0.8
    lat = rng.lognormal(np.log(3.0), 0.6, n) * 1e-3  # s
    for i in range(n):
        log.add(t[i], int(cyc[i]), target[i], measured[i], paired[i] if has[i] else None, lat[i])
    e = np.linalg.norm(measured - target, axis=1)
    m = np.linalg.norm(measured - paired, axis=1)
    return log, dict(t=t, cyc=cyc, target=target, measured=measured, e=e, m=m, has=has, lat=lat * 1e3)


def test_streaming_statistics_match_numpy_on_the_same_data(tmp_path):
    """TrackingLog's running sums and latency histogram against numpy on the whole arrays: RMS / max
    overall and per cycle (latest and stamp-paired), the latency percentiles within the histogram's
    half-bin (0.5 %) of numpy's, and the streamed CSV holds every sample."""
    rng = np.random.default_rng(7)
    log, d = _stream(rng, 5000, 4, tmp_path / "run.csv.partial")
    s = log.summary()
    e, m, has = d["e"], d["m"], d["has"]
    assert s["samples"] == 5000 and s["paired"] == int(has.sum())
    np.testing.assert_allclose([s["rms_m"], s["max_m"]], [np.sqrt(np.mean(e**2)), e.max()], rtol=1e-12)
    np.testing.assert_allclose(
        [s["model_rms_m"], s["model_max_m"]], [np.sqrt(np.mean(m[has] ** 2)), m[has].max()], rtol=1e-12
    )
    for q in (50, 99):
        assert s[f"latency_ms_p{q}"] == pytest.approx(np.percentile(d["lat"][has], q), rel=0.005)
    assert [c["cycle"] for c in s["cycles"]] == sorted(set(d["cyc"].tolist()))
    for c in s["cycles"]:
        sel = d["cyc"] == c["cycle"]
        assert c["samples"] == int(sel.sum())
        np.testing.assert_allclose(c["rms_m"], np.sqrt(np.mean(e[sel] ** 2)), rtol=1e-12)
        np.testing.assert_allclose(c["model_max_m"], m[sel & has].max(), rtol=1e-12)
        assert log.cycle(c["cycle"]) == c
    assert log.summary(cycles=False) == {k: v for k, v in s.items() if k != "cycles"}
    rows = np.loadtxt(log.write_csv(tmp_path / "run.csv"), delimiter=",", skiprows=1)
    assert not (tmp_path / "run.csv.partial").exists()
    assert rows.shape == (5000, 11)
    np.testing.assert_allclose(rows[:, 8], e, rtol=1e-8)
    np.testing.assert_allclose(rows[has, 9], m[has], rtol=1e-8)
    assert np.isnan(rows[~has, 9]).all() and np.isnan(rows[~has, 10]).all()
    np.testing.assert_allclose(rows[:, 5:8], d["measured"], rtol=1e-8)


@pytest.mark.parametrize("n", [1, 2, 3, 7, 100, 1001])
def test_latency_percentiles_lie_between_the_order_statistics(n):
    """Whatever the sample count, the histogram's percentile lies between numpy's lower and higher
    order statistic, widened by half a 1 % bin; ties and the exact min / max come out exact."""
    rng = np.random.default_rng(n)
    x = rng.lognormal(np.log(2.0), 1.0, n)
    h = LatencyHistogram()
    for v in x:
        h.add(float(v))
    for q in (0, 1, 50, 90, 99, 100):
        lo, hi = np.percentile(x, q, method="lower"), np.percentile(x, q, method="higher")
        assert lo / 1.006 <= h.percentile(q) <= hi * 1.006, q
    assert h.percentile(0) == x.min() and h.percentile(100) == x.max()
    same = LatencyHistogram()
    for _ in range(5):
        same.add(4.2)
    assert same.percentile(50) == 4.2 and same.percentile(99) == 4.2


def test_orientation_statistics_match_numpy():
    from scipy.spatial.transform import Rotation

    from pcr_ros.trajectories import orientation_error

    rng = np.random.default_rng(3)
    R_t = Rotation.from_rotvec(rng.normal(0, 0.2, (300, 3))).as_matrix()
    R_m = R_t @ Rotation.from_rotvec(rng.normal(0, 0.01, (300, 3))).as_matrix()
    R_p = R_t @ Rotation.from_rotvec(rng.normal(0, 0.005, (300, 3))).as_matrix()
    has = rng.random(300) < 0.7
    o = OrientationStats()
    for i in range(300):
        o.add(R_t[i], R_m[i], R_p[i] if has[i] else None)
    s = o.summary()
    e = np.degrees(orientation_error(R_t, R_m))
    ep = np.degrees(orientation_error(R_p[has], R_m[has]))
    assert s["orientation_samples"] == 300
    np.testing.assert_allclose(
        [s["orientation_rms_deg"], s["orientation_max_deg"]], [np.sqrt(np.mean(e**2)), e.max()], rtol=1e-12
    )
    np.testing.assert_allclose(
        [s["orientation_model_rms_deg"], s["orientation_model_max_deg"]],
        [np.sqrt(np.mean(ep**2)), ep.max()],
        rtol=1e-12,
    )


def test_tracking_log_keeps_no_samples_in_memory(tmp_path):
    """The statistics' state does not grow with the samples (only with the cycles): 10x the samples
    in the same cycles leave the same memory behind (a few larger ints aside)."""
    import gc
    import sys

    def footprint(log):
        gc.collect()
        seen, todo, size = set(), [log], 0
        while todo:
            o = todo.pop()
            if id(o) in seen or isinstance(o, type):
                continue
            seen.add(id(o))
            size += sys.getsizeof(o)
            todo.extend(gc.get_referents(o))
        return size

    rng = np.random.default_rng(1)
    small, _ = _stream(rng, 200, 2, tmp_path / "a.partial")
    large, _ = _stream(rng, 2000, 2, tmp_path / "b.partial")
    small.flush(), large.flush()  # the file object's pending chunk is bounded, but not constant
    assert abs(footprint(large) - footprint(small)) < 200  # a kept sample would cost > 100 bytes


def test_tracking_log_statistics_and_outputs(tmp_path):
    log = TrackingLog(tmp_path / "t.csv.partial")
    for i in range(10):
        log.add(0.1 * i, i // 5, np.zeros(3), np.array([0.003 if i < 5 else 0.004, 0.0, 0.0]))
    s = log.summary()
    assert s["samples"] == 10 and math.isclose(s["max_m"], 0.004)
    assert math.isclose(s["rms_m"], math.sqrt((5 * 0.003**2 + 5 * 0.004**2) / 10))
    assert [c["cycle"] for c in s["cycles"]] == [0, 1]
    assert math.isclose(s["cycles"][0]["rms_m"], 0.003)
    assert s["paired"] == 0 and "model_rms_m" not in s and "latency_ms_p50" not in s
    png = log.write_plot(tmp_path / "t.png")  # from the spool, before the CSV is in place
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv = log.write_csv(tmp_path / "out" / "t.csv")
    assert np.loadtxt(csv, delimiter=",", skiprows=1).shape == (10, 11)
    spool_only = TrackingLog(tmp_path / "p.samples.partial")
    spool_only.add(0.0, 0, np.zeros(3), np.ones(3) * 1e-3)
    spool_only.discard()
    assert not (tmp_path / "p.samples.partial").exists()


def test_cpu_latency_request_holds_the_lowest_value_and_releases():
    """node_common.CpuLatencyRequest (parameter cpu_dma_latency_us): with write access to
    /dev/cpu_dma_latency the lowest value asked for is the system's limit while held, and the
    previous limit is back after release; without access the request is refused with a reason and
    nothing changes."""
    import os

    from pcr_ros.node_common import CpuLatencyRequest

    req = CpuLatencyRequest()
    assert req.request(-1) and req.stats() == {"cpu_dma_latency": "system setting"}
    before = CpuLatencyRequest.current_us()
    try:
        if not os.access(CpuLatencyRequest.PATH, os.W_OK):
            assert not req.request(5)
            assert req.stats()["cpu_dma_latency"].startswith("refused: ")
            assert CpuLatencyRequest.current_us() == before
            return
        assert req.request(7) and CpuLatencyRequest.current_us() == min(7, before)
        assert req.request(9) and req.value_us == 7  # a higher value keeps the held one
        assert req.request(3) and CpuLatencyRequest.current_us() == min(3, before)
        assert req.stats() == {"cpu_dma_latency": "3 us held"}
    finally:
        req.release()
    assert CpuLatencyRequest.current_us() == before


def test_nodes_take_a_robot_of_another_tension_layout():
    """A valid robot file with another tension layout (four legs x two tendons): the nodes' robot and
    the simulator's plant are sized from it (they used to refuse it); the paper robot keeps nine."""
    from pcr_ros.robot_source import load_plant, load_robot, plant_params

    path = str(ROOT / "config" / "robots" / "four_leg_two_tendon.yaml")
    v = {p.name: p.default for p in plant_params()}
    assert load_robot(path).n_tensions == 8
    assert load_plant(path, v).robot.n_tensions == 8 and load_plant(path, v).tension_bias.shape == (8,)
    assert load_robot(str(ROOT / "config" / "robots" / "paper.yaml")).n_tensions == 9

"""``pcr ros send`` / ``pcr ros echo`` (issue 21: a pip-only user without the ``ros2`` CLI) against a
real inverse_node process over DDS: the answer is the tension_state paired with the sent target by
stamp (not a step of the slew ramp), refusals are explained from the node's /diagnostics, no node
or no topic is one clear line. The verbs run through the CLI's entry function in this process
(cli_run.pcr_inline, on the test's domain); real processes (the installed console script) for one
send as a user runs it, what parsing imports, and the domain ids the middleware would end a
process for."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_run import environment, pcr_inline, pcr_process

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, Probe, random_domain_id, ros_env

pytestmark = [pytest.mark.ros, pytest.mark.process]

ROOT = Path(__file__).resolve().parents[1]
NS = "/cli_send"
NAMES = [f"leg{leg}_t{t}" for leg in range(3) for t in range(3)]
SLEW = 20.0  # N/s: a ramp of many 0.4 N steps at 50 Hz before the answer
#: ``pcr ros send --timeout``: discovery and the answer, generous (the default 10 s is a user's wait on
#: a quiet machine; with every core busy the discovery alone can take longer)
SEND_TIMEOUT = str(int(ANSWER_S))


@pytest.fixture(scope="module")
def domain():
    return random_domain_id()


@pytest.fixture(scope="module")
def model():
    from pcr_core import InverseModel

    return InverseModel.load(None)


@pytest.fixture(scope="module")
def node(domain):
    params = {"max_slew_rate": SLEW, "diagnostics_period": 0.2}
    with NodeProcess("inverse_node", domain, params, namespace=NS) as proc:
        probe = Probe(domain, "pcr_cli_probe")
        try:
            assert probe.spin_until(
                lambda: probe.node.count_subscribers(f"{NS}/target_stamped") > 0, STARTUP_S
            ), proc.log
        finally:
            probe.close()
        yield proc
        assert proc.alive, proc.log


def pcr(domain, *args):
    """``pcr ARGS`` through the CLI's entry function in this process, on DDS domain ``domain``."""
    env = ros_env(domain)
    with environment(**{k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}):
        return pcr_inline(*args)


def pcr_real(domain, *args):
    """``pcr ARGS`` as the installed console script in its own process, on DDS domain ``domain``."""
    return pcr_process(*args, timeout=ANSWER_S + 480, env=ros_env(domain))  # + its imports at load 30


def one_line_error(proc, *words) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    err = proc.stderr.strip()
    assert err.startswith("pcr: error:") and "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert w in err, err
    return err


def inside(model, offset=(0.0, 0.0, 0.0)) -> np.ndarray:
    p = 0.5 * (model.domain.lo + model.domain.hi) + np.asarray(offset)
    assert model.in_workspace(p)
    return p


def expected(model, p) -> np.ndarray:
    return np.clip(model.predict(p), 0.0, 20.0)  # inverse_node's bounds: [tension_min, tension_max]


def test_send_prints_the_answer_not_a_slew_step(domain, node, model):
    """The answer equals the node's settled command for the target (ANN, clipped), while the same
    run's tension_state carried ramp steps with other values first (seen by a probe)."""
    from sensor_msgs.msg import JointState

    probe = Probe(domain, "pcr_cli_watch")
    seen = []
    try:
        probe.node.create_subscription(JointState, f"{NS}/tension_state", seen.append, 100)
        assert probe.spin_until(lambda: probe.node.count_publishers(f"{NS}/tension_state") > 0, STARTUP_S)
        for offset in ((0.0, 0.0, 0.0), (0.004, -0.003, 0.0)):
            p = inside(model, offset)
            res = pcr(
                domain,
                "ros",
                "send",
                "--target",
                ",".join(map(repr, p.tolist())),
                "--namespace",
                NS,
                "--timeout",
                SEND_TIMEOUT,
                "--json",
            )
            assert res.returncode == 0, (res.stderr, node.log[-2000:])
            out = json.loads(res.stdout)
            assert out["names"] == NAMES and out["node"] == f"{NS}/inverse_node" and out["mode"] == "ann"
            np.testing.assert_allclose(out["tensions_n"], expected(model, p), atol=1e-9)
            stamp = (out["stamp"]["sec"], out["stamp"]["nanosec"])

            def paired():
                return [m for m in seen if (m.header.stamp.sec, m.header.stamp.nanosec) == stamp]

            # the probe hears the same publication (it may come later than the CLI's copy)
            assert probe.spin_until(paired, ANSWER_S), "the printed stamp is not one the node published"
            paired = paired()
            steps = seen[: seen.index(paired[0])]
            # the ramp towards this target: steps of its own stamps with other tensions came first
            assert steps and not np.allclose(steps[-1].effort, out["tensions_n"], atol=1e-6)
    finally:
        probe.close()


def test_send_text_output_and_pose(domain, node, model):
    """The text answer from the installed console script (a real process); the pose answer inline."""
    p = inside(model, (0.0, 0.002, 0.0))
    target = ",".join(map(repr, p.tolist()))
    res = pcr_real(domain, "ros", "send", "--target", target, "--namespace", NS, "--timeout", SEND_TIMEOUT)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.strip().splitlines()
    assert lines[0].startswith(f"tensions (N) from {NS}/inverse_node (mode ann)")
    rows = [line.split() for line in lines[1:10]]
    assert [r[0] for r in rows] == NAMES
    np.testing.assert_allclose([float(r[1]) for r in rows], expected(model, p), atol=1e-4)
    # a pose target on target_pose: mode ann answers the position and says the orientation was ignored
    res = pcr(
        domain,
        "ros",
        "send",
        "--target",
        target,
        "--orientation",
        "0,0,0,1",
        "--namespace",
        NS,
        "--timeout",
        SEND_TIMEOUT,
        "--json",
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    np.testing.assert_allclose(out["tensions_n"], expected(model, p), atol=1e-9)
    assert any("orientation was ignored" in n for n in out["notes"]), out


def test_refused_targets_say_why(domain, node, model):
    rest = np.array([0.0, 0.0, 0.3])
    far = one_line_error(
        pcr(domain, "ros", "send", "--target", "0.5,0,0.3", "--namespace", NS, "--timeout", SEND_TIMEOUT),
        "max_target_distance",
        "rejected +1",
    )
    assert NS in far
    outside = next(
        rest + np.array([dx, 0.0, -0.01])
        for dx in np.linspace(0.03, 0.15, 25)
        if not model.in_workspace(rest + np.array([dx, 0.0, -0.01]))
    )
    one_line_error(
        pcr(
            domain,
            "ros",
            "send",
            "--target",
            ",".join(map(repr, outside.tolist())),
            "--namespace",
            NS,
            "--timeout",
            SEND_TIMEOUT,
        ),
        "unreachable",
    )
    # refused here, never sent: not a quaternion
    one_line_error(
        pcr(domain, "ros", "send", "--target", "0,0,0.3", "--orientation", "0,0,0,0", "--namespace", NS),
        "--orientation",
    )


def test_send_without_a_node_is_one_line(domain, node):
    err = one_line_error(
        pcr(domain, "ros", "send", "--target", "0,0,0.297", "--namespace", "/nobody_here", "--timeout", "2"),
        "no inverse_node",
        "/nobody_here/target_stamped",
    )
    assert f"ROS_DOMAIN_ID={domain}" in err


def test_echo_once_yaml_and_json(domain, node):
    res = pcr(domain, "ros", "echo", "/diagnostics", "--once", "--timeout", SEND_TIMEOUT)
    assert res.returncode == 0, res.stderr
    text = res.stdout
    assert text.rstrip().endswith("---") and text.count("\n---") == 1
    msg = yaml.safe_load(text.split("\n---")[0])
    assert {"header", "status"} <= set(msg) and msg["status"][0]["name"] == f"{NS}/inverse_node: inverse"
    keys = {kv["key"] for kv in msg["status"][0]["values"]}
    assert {"received", "published", "rejected", "unreachable"} <= keys
    res = pcr(domain, "ros", "echo", "/diagnostics", "--once", "--json", "--timeout", SEND_TIMEOUT)
    assert res.returncode == 0, res.stderr
    assert len(res.stdout.strip().splitlines()) == 1  # one JSON object a line
    out = json.loads(res.stdout)
    assert out["status"][0]["hardware_id"] == "pcr_ros"


def test_echo_unknown_topic_is_one_line(domain, node):
    err = one_line_error(
        pcr(domain, "ros", "echo", "/no_such_topic", "--once", "--timeout", "10"),  # discovery at load 25+
        "no publisher of /no_such_topic",
    )
    assert "/diagnostics" in err  # the topics it did see


def test_ros_verbs_parse_without_importing_rclpy():
    """The core CLI starts without ROS: parsing `pcr ros send` / `echo` (and --help) imports no rclpy."""
    code = (
        "import sys; from pcr_core.cli.main import build_parser; p = build_parser(); "
        "p.parse_args(['ros', 'send', '--target', '0,0,0.3']); "
        "p.parse_args(['ros', 'echo', '/x', '--once']); "
        "print('rclpy' in sys.modules)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert res.returncode == 0 and res.stdout.strip() == "False", res.stderr


def test_bad_names_and_domain_are_one_line(domain):
    """Refused before any DDS traffic: an invalid topic or namespace, a domain id the middleware
    cannot map to ports (it would end the process from C++) or one that is no number."""
    one_line_error(
        pcr(domain, "ros", "echo", "a!b", "--once", "--timeout", "1"), "TOPIC", "no valid ROS name"
    )
    one_line_error(
        pcr(domain, "ros", "send", "--target", "0,0,0.3", "--namespace", "b@d", "--timeout", "1"),
        "--namespace",
    )
    for bad in ("999", "abc"):
        env = {**ros_env(domain), "ROS_DOMAIN_ID": bad}
        # its own process: were the check missing, the middleware would end it from C++
        res = pcr_process("ros", "echo", "/x", "--once", "--timeout", "1", timeout=120, env=env)
        one_line_error(res, f"ROS_DOMAIN_ID='{bad}'")

"""The README's ``ros2 topic pub --once /target ...`` example (issue 20: 1 of 6 targets was lost without
a trace): 20 fresh publisher processes emulating ros2topic exactly (tests/ros2topic_pub_once.py), one
target each; every one is answered (paired by content: in mode ann without slew limit the command is the
model's prediction for that target).

The likely cause (a race, so its rate depends on the machine's load): ros2topic publishes as soon as
*its* side has matched our subscription, before our side may have matched its writer; a best-effort
reader drops that sample for good, a reliable one (inverse_node's target readers now) asks for it again
once matched, if the writer is still alive. Measured here with the default ``--keep-alive 0.1`` (load
7-10 on 2 cores): best-effort readers 20 and 17 of 20, reliable readers 20 and 19 of 20; with
``--keep-alive 1.0`` 20 of 20 with either. This test runs the README's command with ``--keep-alive 1.0``
(what the README should say: a one-shot publisher must outlive the discovery of its writer).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_ros_nodes import MODEL_PATH, Topics, _targets, domain, model, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, NodeProcess, ros_env

pytestmark = pytest.mark.ros

EMULATOR = Path(__file__).with_name("ros2topic_pub_once.py")
N = 20


def test_ros2_topic_pub_once_is_answered_every_time(domain, probe, model):
    ns = "/pub_once"
    with NodeProcess(
        "inverse_node",
        domain,
        {"model_path": MODEL_PATH, "max_slew_rate": 0.0, "command_timeout": 0.0, "startup_wait": 0.0},
        namespace=ns,
    ) as node:
        topics = Topics(probe, ns)
        assert probe.spin_until(lambda: probe.node.count_subscribers(f"{ns}/target") == 1, STARTUP_S), (
            node.log
        )
        # the cause, deterministically: a best-effort reader drops for good the sample of a writer it
        # has not matched yet (ros2topic publishes once *its* side matched); a reliable one has it sent
        # again once matched. The node's target reader is reliable (with no best-effort publisher
        # around, it has no best-effort companion)
        from rclpy.qos import ReliabilityPolicy

        readers = probe.node.get_subscriptions_info_by_topic(f"{ns}/target")
        assert [r.qos_profile.reliability for r in readers] == [ReliabilityPolicy.RELIABLE], [
            (r.node_name, r.qos_profile.reliability) for r in readers
        ]
        targets = _targets(model, N)
        expected = [np.clip(model.predict(p), 0.0, 20.0) for p in targets]
        answered = []
        for p, want in zip(targets, expected):
            n0 = len(topics.tensions)
            proc = subprocess.run(
                [sys.executable, str(EMULATOR), f"{ns}/target", *(repr(float(c)) for c in p), "1.0"],
                env=ros_env(domain),
                capture_output=True,
                text=True,
                timeout=120,
            )
            assert proc.returncode == 0, proc.stderr

            def got(n0=n0, want=want):
                return any(np.allclose(m.data, want, rtol=0, atol=1e-9) for m in topics.tensions[n0:])

            # taken before the publisher exited (or lost for good): its answer may still take a while
            probe.spin_until(got, ANSWER_S / 4)
            answered.append(got())
        assert all(answered), f"{sum(answered)} of {N} answered: {answered}\n{node.log}"
        assert node.stop() == 0

"""inverse_lifecycle_node's deactivate delivers its release to a subscriber that was stalled while the
ramp ran (over real DDS, the installed executable in its own process). A motor driver (a reliable
reader in a process of its own, on UDPv4 with a small receive buffer) is stopped (SIGSTOP) before
deactivate, so it drops most of the 1200-step release ramp, and resumed once the ramp has ended,
while the transition waits for the reliable subscribers' acknowledgements
(``pcr_ros.lifecycle.DELIVERY_S``): the writer's history repairs it, and its last command is the
release, every tension at ``tension_min``. A DDS writer destroyed with samples in flight drops them:
without that wait (pcr_ros/lifecycle.py before 9b9ab00) the driver's last command was the one before
the ramp in 3 of 4 runs at load 6-10; with it, the release (a stress run had shown the loss at load
3-4.6). The verdict is on what the driver received, never on how fast."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_ros_lifecycle import _settle_loaded, lifecycle_status, managed_inverse
from test_ros_nodes import MODEL_PATH, Topics, domain, model, probe  # noqa: F401 (fixtures)

from pcr_ros.bench.harness import ANSWER_S, STARTUP_S, ros_env
from pcr_ros.lifecycle import DELIVERY_S

pytestmark = pytest.mark.ros

#: a reliable reader of ``tensions`` in its own process: one JSON line per message received
DRIVER = """
import json, sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
rclpy.init()
node = rclpy.create_node("stalled_driver")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
show = lambda m: print(json.dumps(list(m.data)), flush=True)
node.create_subscription(Float64MultiArray, sys.argv[1], show, qos)
print("ready", flush=True)
try:
    rclpy.spin(node)
except KeyboardInterrupt:
    pass
"""


#: the driver's transport: UDPv4 only (no shared memory: its ports' queues would keep the whole ramp),
#: with a small receive buffer: a stopped driver drops most of what comes meanwhile and must be
#: repaired from the writer's history
SMALL_UDP = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>small_udp</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>4096</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="stalled_driver" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>small_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
"""


#: the driver resumed this soon after the release was published, well inside the deactivate's wait
#: (``DELIVERY_S``); an episode in which the probe heard the end of the ramp later is run again
RESUMED_WITHIN_S = DELIVERY_S - 1.0
EPISODES = 3


class Driver:
    """The DRIVER process and the commands it printed (a reader thread collects its lines)."""

    def __init__(self, domain_id: int, topic: str, profile: str):
        env = ros_env(domain_id)
        env["FASTDDS_DEFAULT_PROFILES_FILE"] = env["FASTRTPS_DEFAULT_PROFILES_FILE"] = profile
        self.proc = subprocess.Popen(
            [sys.executable, "-c", DRIVER, topic],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines, self.commands = [], []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            if line.startswith("["):
                self.commands.append(np.asarray(json.loads(line), float))

    def close(self):
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGCONT)
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def test_a_driver_stalled_during_the_release_still_gets_its_last_command(domain, probe, model, tmp_path):
    ns = "/lc_delivery"
    t_min = 0.5
    params = {
        "model_path": MODEL_PATH,
        # a long release: ~1200 steps (about 10 N down to 0.5 N at 4 N/s, 500 Hz) at the stalled driver
        "max_slew_rate": 4.0,
        "hold_rate_hz": 500.0,
        "tension_min": t_min,
        "startup_wait": 0.0,
        "command_timeout": 0.0,
        "diagnostics_period": 0.2,
    }
    profile = tmp_path / "small_udp.xml"
    profile.write_text(SMALL_UDP)
    driver = Driver(domain, f"{ns}/tensions", str(profile))
    try:
        with managed_inverse(domain, probe, ns, params) as (node, topics, timed, lc):
            assert lc.set("configure"), node.log
            release = np.full(9, t_min)
            for _ in range(EPISODES):
                assert lc.set("activate"), node.log
                n0 = len(driver.commands)
                _settle_loaded(topics, probe, model)
                # the driver heard this episode's commands (its reader matched), then stalls
                assert probe.spin_until(lambda: len(driver.commands) > n0, STARTUP_S), (
                    driver.lines,
                    node.log,
                )
                os.kill(driver.proc.pid, signal.SIGSTOP)
                answer = lc.start("deactivate")
                released = lambda: len(timed) and np.array_equal(timed.rows[-1][1], release)  # noqa: E731
                assert probe.spin_until(released, ANSWER_S), node.log  # the ramp has ended (we heard it)
                # resumed while the transition waits for the acknowledgements
                os.kill(driver.proc.pid, signal.SIGCONT)
                late = time.time() - timed.rows[-1][0]  # since the release was published (its source time)
                assert probe.spin_until(answer.done, ANSWER_S) and answer.result().success, node.log
                assert lc.get() == "inactive"
                if late < RESUMED_WITHIN_S:
                    break
            assert late < RESUMED_WITHIN_S, (
                f"the driver was resumed {late:.2f} s after the release in every episode"
            )
            # the driver's last command is the release, though the writer is gone by now
            got = lambda: driver.commands and np.array_equal(driver.commands[-1], release)  # noqa: E731
            assert probe.spin_until(got, ANSWER_S), (
                len(driver.commands),
                driver.commands[-1:],
                node.log[-2000:],
            )
            assert len(driver.commands) < len(timed), "the driver dropped nothing: nothing was repaired"
            assert probe.spin_until(
                lambda: lifecycle_status(topics, "inverse_node")[2]["lifecycle_state"] == "inactive", ANSWER_S
            )
            # the count says what the log says; /diagnostics is not waited for (the probe, busy with this
            # 500 Hz stream, acknowledged it late in 2 of 3 runs when it was: a WARN for nothing)
            late = re.findall(r"deactivate: not every subscriber acknowledged .* on (.*) within", node.log)
            assert not any("/diagnostics" in t for t in late), late
            assert lifecycle_status(topics, "inverse_node")[2]["unacknowledged_deactivations"] == str(
                len(late)
            )
            assert node.stop() == 0, node.log
    finally:
        driver.close()

"""simulator_node: nine tendon tensions (N) -> platform pose, by the GVS forward statics of pcr_core.

Subscribes ``tensions`` (std_msgs/Float64MultiArray); each valid command is solved warm-started from
the previous equilibrium and published as ``platform_position`` (geometry_msgs/PointStamped, with the
optional measurement noise), ``platform_pose`` (geometry_msgs/PoseStamped, noise-free) and, at
``marker_rate_hz``, ``robot_markers`` (visualization_msgs/MarkerArray: leg backbones + platform).
Invalid arrays (wrong length, NaN/inf, outside the robot's tension bounds) and non-converged solves
are rejected with a throttled warning; the last state stays. The simulated robot is a
``pcr_core.plant.Plant``: its own robot (``robot``: a preset, a robot file or a plant file such as
config/plant_mismatch.yaml) and effects the model does not have (stiffness scale, gravity and payload,
actuator lag, tension bias, measurement delay; PLANT_PARAMS); a plant with a lag or a delay is also
stepped at ``plant_rate_hz`` between commands. Contract: msgs_doc/README.md.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from pcr_ros import messages as M
from pcr_ros.params import Param, Validator, declare
from pcr_ros.robot_source import load_plant, plant_params
from pcr_ros.runtime import StartupError, run_nodes

PARAMS = (
    Param("robot", "", "simulated robot: '' = the robot the shipped model was trained for (the 'accurate' "
          "preset if no model is installed), a preset (accurate, paper), a YAML/JSON robot config file or a "
          "plant file (robot + plant effects, e.g. config/plant_mismatch.yaml)", read_only=True),
    Param("frame_id", "pcr_base", "frame of all published poses and markers (robot base)"),
    Param("noise_std", 0.0, "standard deviation of the Gaussian noise added to platform_position "
          "(per axis), m", range=(0.0, 0.01)),
    Param("seed", 0, "seed of the measurement noise", range=(0, 2**31 - 1), read_only=True),
    Param("marker_rate_hz", 10.0, "largest publish rate of robot_markers, Hz (0 = off)", range=(0.0, 100.0)),
    Param("marker_points", 20, "points per leg backbone marker", range=(2, 200)),
    Param("qos_depth", 10, "queue depth of every topic (reliable, keep-last)", range=(1, 10000), read_only=True),
    Param("diagnostics_period", 1.0, "period of /diagnostics, s", range=(0.05, 60.0), read_only=True),
    *plant_params(),
)
TITLE = "simulator_node: std_msgs/Float64MultiArray tensions -> platform_position / platform_pose / robot_markers"
WARN_THROTTLE_S = 2.0


class SimulatorNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "simulator_node", **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            v = declare(self, PARAMS)
            self.plant = load_plant(v["robot"], v, v["noise_std"], v["seed"])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.robot = self.plant.robot
        self.params = Validator(self, PARAMS, v)
        self.lo, self.hi = (np.asarray(b, float) for b in self.robot.tension_bounds)
        self.eq = self.plant.equilibrium  # slack robot
        # warm up (compiles the kernels) so that the first command is not delayed
        self.robot.solve(self.lo, guess=self.eq)
        self.robot.backbones(self.eq, n_points=v["marker_points"])
        self._file_noise = self.plant.measurement_noise_std
        self.counts = dict(received=0, solved=0, rejected=0, not_converged=0, plant_ticks=0)
        self._times = []
        self._last_marker = -np.inf
        qos = QoSProfile(depth=v["qos_depth"], reliability=ReliabilityPolicy.RELIABLE)
        self.pub_position = self.create_publisher(PointStamped, "platform_position", qos)
        self.pub_pose = self.create_publisher(PoseStamped, "platform_pose", qos)
        self.pub_markers = self.create_publisher(MarkerArray, "robot_markers", 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, "tensions", self._on_tensions, qos)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        if self.plant.has_dynamics and v["plant_rate_hz"] > 0:
            self.create_timer(1.0 / v["plant_rate_hz"], self._plant_tick)
        self.get_logger().info(f"ready: robot {self.robot.fingerprint()[:12]}, slack platform at "
                               f"{np.round(self.eq.position, 4).tolist()} m; plant {self._plant_text()}")

    def _plant_text(self) -> str:
        p = self.plant
        return (f"stiffness x{p.stiffness_scale:g}, gravity {list(self.robot.config.gravity)} m/s^2, platform "
                f"{self.robot.config.platform_mass:g} kg, lag {p.actuator_time_constant:g} s, bias "
                f"{np.round(p.tension_bias, 3).tolist()} N, delay {p.measurement_delay:g} s, noise "
                f"{p.measurement_noise_std:g} m")

    def _reject(self, reason: str, key: str = "rejected"):
        self.counts[key] += 1
        self.get_logger().warn(f"{key}: {reason}; keeping the last state", throttle_duration_sec=WARN_THROTTLE_S)

    def _on_tensions(self, msg):
        self.counts["received"] += 1
        try:
            t = M.tension_array(msg)
            M.check_bounds(t, self.lo, self.hi)
        except M.BadMessage as exc:
            return self._reject(str(exc))
        self._step(t)

    def _plant_tick(self):
        """A plant with a lag or a delay moves between commands: step it on the clock."""
        self._step(None)

    def _step(self, t):
        """Advance the plant to now (command ``t`` from now on, None = hold) and publish what it shows."""
        t0 = time.perf_counter()
        self.plant.measurement_noise_std = self.params.values["noise_std"] or self._file_noise
        try:
            m = self.plant.step(time.monotonic(), t)
        except Exception as exc:  # never crash on a message
            return self._reject(f"{type(exc).__name__}: {exc}", "not_converged")
        self._times.append(time.perf_counter() - t0)
        if not m.converged:
            return self._reject("statics did not converge", "not_converged")
        self.eq = self.plant.equilibrium
        self.counts["solved" if t is not None else "plant_ticks"] += 1
        self._publish(m)

    def _publish(self, m):
        v = self.params.values
        stamp = self.get_clock().now().to_msg()
        self.pub_position.publish(M.point_stamped_msg(m.position, stamp, v["frame_id"]))
        self.pub_pose.publish(M.pose_stamped_msg(m.true_position, m.rotation, stamp, v["frame_id"]))
        eq = self.eq
        rate = v["marker_rate_hz"]
        now = time.monotonic()
        if rate > 0 and now - self._last_marker >= 1.0 / rate:
            self._last_marker = now
            legs = self.robot.backbones(eq, n_points=v["marker_points"])
            self.pub_markers.publish(M.robot_markers_msg(legs, eq.position, stamp, v["frame_id"]))

    def _diagnostics(self):
        times = np.asarray(self._times) * 1e3
        self._times = []
        c = self.counts
        bad = c["rejected"] or c["not_converged"]
        values = dict(c)
        values.update(solve_ms_mean=float(times.mean()) if times.size else 0.0,
                      solve_ms_max=float(times.max()) if times.size else 0.0,
                      solves_in_window=int(times.size),
                      position_m=str(np.round(self.eq.position, 6).tolist()))
        self.pub_diag.publish(M.diagnostic_array_msg(
            self.get_clock().now().to_msg(), f"{self.get_fully_qualified_name()}: simulator", "pcr_ros",
            "warn" if bad else "ok", "some commands were rejected (see counts)" if bad else "running", values))


def main(argv=None) -> int:
    return run_nodes([SimulatorNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

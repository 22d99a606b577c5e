"""simulator_node: nine tendon tensions (N) -> platform pose, by the GVS forward statics of pcr_core.

Subscribes ``tensions`` (std_msgs/Float64MultiArray) and ``tension_state`` (sensor_msgs/JointState,
effort = tensions: inverse_node's stamped copy of each command, preferred while it arrives); each valid
command is solved warm-started from the previous equilibrium and published as ``platform_position``
(geometry_msgs/PointStamped, header stamp = the command's stamp, i.e. the stamp of the target it
answers; receive time for a plain ``tensions``; with the optional measurement noise), ``platform_pose`` (geometry_msgs/PoseStamped, noise-free) and, at
``marker_rate_hz``, ``robot_markers`` (visualization_msgs/MarkerArray: leg backbones + platform).
Invalid arrays (wrong length, NaN/inf, outside the robot's tension bounds) and non-converged solves
are rejected with a throttled warning; the last state stays. Contract: msgs_doc/README.md.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from pcr_ros import messages
from pcr_ros import node_common
from pcr_ros.params import Param, Validator, declare
from pcr_ros.robot_source import default_robot
from pcr_ros.runtime import StartupError, run_nodes

PARAMS = (
    Param("robot", "", "simulated robot: '' = the robot the shipped model was trained for (the 'accurate' "
          "preset if no model is installed), a preset (accurate, paper) or a YAML/JSON config file",
          read_only=True),
    node_common.frame_param("frame of all published poses and markers (robot base)"),
    Param("noise_std", 0.0, "standard deviation of the Gaussian noise added to platform_position "
          "(per axis), m", range=(0.0, 0.01)),
    Param("seed", 0, "seed of the measurement noise", range=(0, 2**31 - 1), read_only=True),
    Param("marker_rate_hz", 10.0, "largest publish rate of robot_markers, Hz (0 = off)", range=(0.0, 100.0)),
    Param("marker_points", 20, "points per leg backbone marker", range=(2, 200)),
    node_common.qos_depth_param(),
    node_common.diagnostics_param(),
)
TITLE = "simulator_node: std_msgs/Float64MultiArray tensions -> platform_position / platform_pose / robot_markers"
#: While stamped commands (tension_state) arrive, plain ``tensions`` are the same commands a second time:
#: they are ignored until no tension_state came for this long, s.
STAMPED_PRIORITY_S = 0.5
COUNTS = ("received", "solved", "repeated", "rejected", "not_converged", "cold_restarts", "skipped",
          "unstamped_ignored")


class SimulatorNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "simulator_node", **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            v = declare(self, PARAMS)
            self.robot = default_robot(v["robot"])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.params = Validator(self, PARAMS, v)
        self.lo, self.hi = (np.asarray(b, float) for b in self.robot.tension_bounds)
        self.rng = np.random.default_rng(v["seed"])
        self.eq = self.robot.solve(self.lo)  # slack robot
        # warm up (compiles the kernels) so that the first command is not delayed
        self.robot.solve(self.lo, guess=self.eq)
        self.robot.backbones(self.eq, n_points=v["marker_points"])
        self.counts = dict.fromkeys(COUNTS, 0)
        self.report = node_common.Reporter(self, self.counts)
        self.times = node_common.Window()
        self.skips = {"tensions": node_common.SkipCounter(), "tension_state": node_common.SkipCounter()}
        self._last_marker = -np.inf
        self._last_stamped = -np.inf  # monotonic time of the last tension_state
        qin, qout = node_common.input_qos(v["qos_depth"]), node_common.output_qos(v["qos_depth"])
        self.pub_position = self.create_publisher(PointStamped, "platform_position", qout)
        self.pub_pose = self.create_publisher(PoseStamped, "platform_pose", qout)
        self.pub_markers = self.create_publisher(MarkerArray, "robot_markers", node_common.DIAGNOSTICS_DEPTH)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", node_common.DIAGNOSTICS_DEPTH)
        self.create_subscription(Float64MultiArray, "tensions", self._on_tensions, qin)
        self.create_subscription(JointState, "tension_state", self._on_state, qin)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.get_logger().info(f"ready: robot {self.robot.fingerprint()[:12]}, slack platform at "
                               f"{np.round(self.eq.position, 4).tolist()} m")

    def _on_tensions(self, msg, info):
        self.skips["tensions"].update(info)
        if time.monotonic() - self._last_stamped < STAMPED_PRIORITY_S:
            self.counts["unstamped_ignored"] += 1
            return
        self.counts["received"] += 1
        try:
            t = messages.tension_array(msg)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"{exc}; keeping the last state")
        self._command(t, self.get_clock().now().to_msg())

    def _on_state(self, msg, info):
        """A stamped command (inverse_node's tension_state): the stamp goes on to platform_position."""
        self.skips["tension_state"].update(info)
        self._last_stamped = time.monotonic()
        self.counts["received"] += 1
        try:
            t = messages.joint_state_tensions(msg)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"{exc}; keeping the last state")
        self._command(t, msg.header.stamp)

    def _command(self, t, stamp):
        try:
            messages.check_bounds(t, self.lo, self.hi)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"{exc}; keeping the last state")
        if np.array_equal(t, self.eq.tensions):  # the same command again (held, or sent twice)
            self.counts["repeated"] += 1
            return self._publish(self.eq, stamp)
        t0 = time.perf_counter()
        try:
            eq = self.robot.solve(t, guess=self.eq)
            if not eq.converged:
                self.counts["cold_restarts"] += 1
                eq = self.robot.solve(t)
        except Exception as exc:  # never crash on a message
            return self.report.reject("not_converged", f"{type(exc).__name__}: {exc}; keeping the last state")
        self.times.add(time.perf_counter() - t0)
        if not eq.converged or not np.all(np.isfinite(eq.position)):
            return self.report.reject("not_converged", f"statics did not converge (residual "
                                      f"{eq.residual_norm:.3g}); keeping the last state")
        self.eq = eq
        self.counts["solved"] += 1
        self._publish(eq, stamp)

    def _publish(self, eq, stamp):
        v = self.params.values
        measured = eq.position
        if v["noise_std"] > 0:
            measured = measured + self.rng.normal(0.0, v["noise_std"], 3)
        self.pub_position.publish(messages.point_stamped_msg(measured, stamp, v["frame_id"]))
        self.pub_pose.publish(messages.pose_stamped_msg(eq.position, eq.rotation, stamp, v["frame_id"]))
        rate = v["marker_rate_hz"]
        now = time.monotonic()
        if rate > 0 and now - self._last_marker >= 1.0 / rate:
            self._last_marker = now
            legs = self.robot.backbones(eq, n_points=v["marker_points"])
            self.pub_markers.publish(messages.robot_markers_msg(legs, eq.position, stamp, v["frame_id"]))

    def _diagnostics(self):
        c = self.counts
        c["skipped"] = sum(s.skipped for s in self.skips.values())
        bad = c["rejected"] or c["not_converged"]
        values = dict(c)
        n = len(self.times)
        values.update(self.times.take("solve_ms"))
        values.update(solves_in_window=n, position_m=str(np.round(self.eq.position, 6).tolist()))
        node_common.publish_diagnostics(self, self.pub_diag, "simulator", "warn" if bad else "ok",
                               "some commands were rejected (see counts)" if bad else "running", values)


def main(argv=None) -> int:
    return run_nodes([SimulatorNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

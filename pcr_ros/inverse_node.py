"""inverse_node: platform targets (m, base frame) -> nine tendon tensions (N).

Subscribes ``target`` (geometry_msgs/Point), ``target_stamped`` (geometry_msgs/PointStamped) and
``target_pose`` (geometry_msgs/PoseStamped: position + orientation; the physics modes meet both, mode
``ann`` maps the position only and counts ``orientation_ignored``; a non-finite or zero-norm quaternion
is refused and counted in ``bad_orientation``, others are normalised);
publishes ``tensions`` (std_msgs/Float64MultiArray, layout [leg 3, tendon 3]) and ``tension_state``
(sensor_msgs/JointState, effort = tensions, header stamp copied from a stamped target), and
``/diagnostics``. With ``feedback_enabled`` it integrates the error between the target and the measured
``platform_position`` (PointStamped) and adds it to the target, driving the model's residual error out.
Contract: msgs_doc/README.md.
"""
from __future__ import annotations

import time

import numpy as np

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from pcr_ros import messages as M
from pcr_ros.params import Param, Validator, declare
from pcr_ros.pose_tracking import pose_target
from pcr_ros.robot_source import has_physics_inverse, load_model, load_robot, load_workspace
from pcr_ros.runtime import StartupError, run_nodes
from pcr_ros.safety import TensionGuard

MODES = ("ann", "ann+refine", "physics")

PARAMS = (
    Param("model_path", "", "inverse model file (.npz or its directory); '' = the shipped default model"),
    Param("mode", "ann", "ann: ANN prediction; ann+refine: robot.inverse (physics consistent) started from "
          "the ANN guess (from the previous answer while the target moves less than 2 mm); physics: "
          "robot.inverse warm-started from the previous answer", choices=MODES),
    Param("robot", "", "robot for the physics modes: '' = the robot the model was trained for, a preset "
          "(accurate, paper) or a YAML/JSON config file", read_only=True),
    Param("frame_id", "pcr_base", "base frame of targets and measurements; stamped messages in another "
          "non-empty frame are rejected"),
    Param("tension_min", 0.0, "lowest tension ever published, N (within the robot's bounds)", range=(0.0, 1000.0)),
    Param("tension_max", 20.0, "highest tension ever published, N (within the robot's bounds)", range=(0.0, 1000.0)),
    Param("max_slew_rate", 200.0, "largest tension change rate, N/s (0 = no limit); the first command "
          "is limited from tension_min at node start", range=(0.0, 1.0e6)),
    Param("max_target_distance", 0.2, "targets farther than this from the robot's rest position are "
          "rejected as invalid, m", range=(0.0, 10.0)),
    Param("feedback_enabled", False, "integral correction from the measured platform_position"),
    Param("integral_gain", 20.0, "integral gain of the correction, 1/s (the step per measurement is capped at "
          "0.5 x the error, which keeps the loop stable at any measurement rate)", range=(0.0, 100.0)),
    Param("integral_limit", 0.01, "anti-windup: largest correction per axis, m", range=(0.0, 0.1)),
    Param("orientation_integral_limit", 0.05, "pose targets: anti-windup of the orientation correction "
          "(integrated from platform_pose like the position's), largest rotation-vector component, rad",
          range=(0.0, 0.5)),
    Param("feedforward_time", 0.0, "velocity feed-forward: the target is led by this time along its own "
          "velocity (finite difference of consecutive targets), s; set it to the loop's lag (actuator time "
          "constant + transport) to cancel the lag on moving targets (0 = off)", range=(0.0, 1.0)),
    Param("feedback_timeout", 0.5, "measurements older than this stop the integration, s", range=(0.01, 10.0)),
    Param("qos_depth", 10, "queue depth of every topic (reliable, keep-last)", range=(1, 10000), read_only=True),
    Param("diagnostics_period", 1.0, "period of /diagnostics, s", range=(0.05, 60.0), read_only=True),
)
TITLE = "inverse_node: geometry_msgs/Point targets -> nine tendon tensions (std_msgs/Float64MultiArray)"
WARN_THROTTLE_S = 2.0
#: Largest fraction of the error integrated per measurement (a one-sample-delay integrator is stable below 1).
MAX_INTEGRAL_STEP = 0.5
#: ann+refine: targets within this distance of the previous one warm-start from its answer, m.
WARM_RADIUS_M = 0.002
#: physics modes: targets farther than this outside the reachable-workspace hull are classified
#: unreachable without solving, m (the hull can fall slightly inside the true set between its
#: support points, hence the slack)
WORKSPACE_SLACK_M = 0.0005


class InverseNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "inverse_node", **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            v = declare(self, PARAMS)
            self.model = load_model(v["model_path"])
            self.robot = load_robot(v["robot"], self.model)
            self.model.check_robot(self.robot)
            reason = self._check(v)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if reason:
            raise StartupError(reason)
        self._pending_model = None
        self.guard = TensionGuard(np.full(M.N_TENSIONS, v["tension_min"]),
                                  np.full(M.N_TENSIONS, v["tension_max"]),
                                  v["max_slew_rate"], time.monotonic())
        self.rest = np.asarray(self.robot.rest_position, float)
        self.params = Validator(self, PARAMS, v, cross_check=self._check, apply=self._apply)
        self.counts = dict(received=0, published=0, rejected=0, unreachable=0, slew_limited=0,
                           failed=0, measurements=0, bad_orientation=0, orientation_ignored=0,
                           integral_frozen=0, correction_backoff=0)
        self._saturated = False
        self._times = []  # compute times of this diagnostics window, s
        self.last_target = None  # uncorrected, m
        self.last_tensions = None
        self._last_result = None  # physics mode warm start
        self.workspace = load_workspace(self.robot)  # classifies targets before the physics inverse
        self.integral = np.zeros(3)  # correction added to the target, m
        self._last_meas = None  # monotonic time of the previous measurement
        self.integral_rot = np.zeros(3)  # orientation correction (rotation vector, base frame), rad
        self.last_rotation = None  # orientation of the last answered pose target (uncorrected)
        self._last_pose_meas = None
        qos = QoSProfile(depth=v["qos_depth"], reliability=ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(Float64MultiArray, "tensions", qos)
        self.pub_state = self.create_publisher(JointState, "tension_state", qos)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Point, "target", self._on_point, qos)
        self.create_subscription(PointStamped, "target_stamped", self._on_stamped, qos)
        self.create_subscription(PoseStamped, "target_pose", self._on_pose, qos)
        self.create_subscription(PoseStamped, "platform_pose", self._on_pose_measurement, qos)
        self.create_subscription(PointStamped, "platform_position", self._on_measurement, qos)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.get_logger().info(
            f"ready: mode {v['mode']}, model {self.model.path}, tensions in "
            f"[{v['tension_min']:g}, {v['tension_max']:g}] N, slew {v['max_slew_rate']:g} N/s, "
            f"feedback {'on' if v['feedback_enabled'] else 'off'}")

    # ------------------------------------------------------------------------ parameters
    def _check(self, v: dict) -> str | None:
        lo, hi = (np.asarray(b, float) for b in self.robot.tension_bounds)
        if not v["tension_min"] < v["tension_max"]:
            return f"tension_min ({v['tension_min']:g}) must be < tension_max ({v['tension_max']:g})"
        if v["tension_min"] < lo.max() or v["tension_max"] > hi.min():
            return (f"[tension_min, tension_max] = [{v['tension_min']:g}, {v['tension_max']:g}] N must lie "
                    f"within the robot's bounds [{lo.max():g}, {hi.min():g}] N")
        if v["mode"] != "ann" and not has_physics_inverse(self.robot):
            return (f"mode {v['mode']!r} needs ParallelRobot.inverse (physics-consistent inverse), which "
                    "this pcr_core does not provide yet; use mode 'ann'")
        current = getattr(self, "params", None)
        if current is not None and v["model_path"] != current.values["model_path"]:
            model = load_model(v["model_path"])  # ValueError -> rejected with its reason
            model.check_robot(self.robot)
            self._pending_model = model
        return None

    def _apply(self, v: dict, changed: set) -> None:
        if "model_path" in changed and self._pending_model is not None:
            self.model, self._pending_model = self._pending_model, None
        self.guard.configure(np.full(M.N_TENSIONS, v["tension_min"]),
                             np.full(M.N_TENSIONS, v["tension_max"]), v["max_slew_rate"])
        if changed & {"mode", "model_path"}:
            self._last_result = None
        if changed & {"feedback_enabled", "integral_gain", "mode", "model_path"}:
            self.integral[:] = 0.0
            self._last_meas = None
            self.integral_rot[:] = 0.0
            self._last_pose_meas = None

    # -------------------------------------------------------------------------- targets
    def _on_point(self, msg):
        self._handle(msg, None)

    def _on_stamped(self, msg):
        frame = msg.header.frame_id
        if frame and frame != self.params.values["frame_id"]:
            self.counts["received"] += 1
            return self._reject(f"target in frame {frame!r}, expected "
                                f"{self.params.values['frame_id']!r} (no TF lookup here)")
        self._handle(msg.point, msg.header.stamp)

    def _on_pose(self, msg):
        """A pose target: position + orientation (the physics modes meet both)."""
        frame = msg.header.frame_id
        if frame and frame != self.params.values["frame_id"]:
            self.counts["received"] += 1
            return self._reject(f"target in frame {frame!r}, expected "
                                f"{self.params.values['frame_id']!r} (no TF lookup here)")
        try:
            _, R = pose_target(msg.pose)
        except M.BadMessage as exc:
            self.counts["received"] += 1
            return self._reject(str(exc), "bad_orientation")
        if self.params.values["mode"] == "ann":
            self.counts["orientation_ignored"] += 1  # the ANN maps positions only
            R = None
        self._handle(msg.pose.position, msg.header.stamp, R)

    def _reject(self, reason: str, key: str = "rejected"):
        self.counts[key] += 1
        self.get_logger().warn(f"{key} target: {reason}", throttle_duration_sec=WARN_THROTTLE_S)

    def _handle(self, point, stamp, orientation=None):
        t0 = time.perf_counter()
        self.counts["received"] += 1
        try:
            target = M.point_array(point)
        except M.BadMessage as exc:
            return self._reject(str(exc))
        v = self.params.values
        dist = float(np.linalg.norm(target - self.rest))
        if dist > v["max_target_distance"]:
            return self._reject(f"target {np.round(target, 4).tolist()} m is {dist:.3g} m from the rest "
                                f"position (max_target_distance {v['max_target_distance']:g} m)")
        try:
            tensions = self._solve(self._lead(target, stamp, v), v, self._corrected_rotation(orientation, v))
        except _Unreachable as exc:
            if v["feedback_enabled"] and (np.any(self.integral) or np.any(self.integral_rot)):
                self.integral *= 0.5  # back-calculation: the correction asked for the unreachable
                self.integral_rot *= 0.5
                self.counts["correction_backoff"] += 1
            return self._reject(str(exc), "unreachable")
        except Exception as exc:  # a solver failure must not take the node down
            return self._reject(f"{type(exc).__name__}: {exc}", "failed")
        if tensions.shape != (M.N_TENSIONS,) or not np.all(np.isfinite(tensions)):
            return self._reject("inverse returned a non-finite command", "failed")
        now = time.monotonic()
        safe, limited = self.guard.limit(tensions, now)
        self.guard.commit(safe, now)
        self.counts["slew_limited"] += int(limited)
        self._saturated = limited  # the plant does not get the answer: the integrator waits (anti-windup)
        self.last_target, self.last_tensions = target, safe
        self.last_rotation = orientation
        self.pub.publish(M.tensions_msg(safe))
        if self.pub_state.get_subscription_count():  # skip building it when nobody listens
            self.pub_state.publish(M.joint_state_msg(
                safe, stamp if stamp is not None else self.get_clock().now().to_msg(), v["frame_id"]))
        self.counts["published"] += 1
        self._times.append(time.perf_counter() - t0)

    def _lead(self, target: np.ndarray, stamp, v: dict) -> np.ndarray:
        """Velocity feed-forward: target + feedforward_time x its velocity (consecutive targets; the
        stamps' interval when stamped, else the arrival interval), the lead capped at integral_limit."""
        now = stamp.sec + 1e-9 * stamp.nanosec if stamp is not None else time.monotonic()
        prev, self._prev_target = getattr(self, "_prev_target", None), (target, now, stamp is not None)
        k = v["feedforward_time"]
        if k <= 0 or prev is None or prev[2] != (stamp is not None):
            return target
        dt = now - prev[1]
        if not 0 < dt <= v["feedback_timeout"]:
            return target
        lim = v["integral_limit"]
        return target + np.clip(k * (target - prev[0]) / dt, -lim, lim)

    def _corrected_rotation(self, R, v: dict):
        """Pose targets with feedback: the target orientation turned by the orientation correction."""
        if R is None or not v["feedback_enabled"] or not np.any(self.integral_rot):
            return R
        from scipy.spatial.transform import Rotation

        return Rotation.from_rotvec(self.integral_rot).as_matrix() @ R

    def _on_pose_measurement(self, msg):
        """Integral correction of the orientation (pose targets, feedback_enabled), from platform_pose:
        the same law as the position's on the rotation error log(R_target R_measured^T)."""
        v = self.params.values
        if not v["feedback_enabled"] or self.last_rotation is None:
            return
        frame = msg.header.frame_id
        if frame and frame != v["frame_id"]:
            return self._reject(f"platform_pose in frame {frame!r}, expected {v['frame_id']!r}")
        try:
            _, R = pose_target(msg.pose)
        except M.BadMessage as exc:
            return self._reject(f"platform_pose: {exc}")
        now = time.monotonic()
        prev, self._last_pose_meas = self._last_pose_meas, now
        if prev is None or now - prev > v["feedback_timeout"] or self._saturated:
            return
        from scipy.spatial.transform import Rotation

        error = Rotation.from_matrix(self.last_rotation @ R.T).as_rotvec()
        lim = v["orientation_integral_limit"]
        step = min(v["integral_gain"] * (now - prev), MAX_INTEGRAL_STEP)
        self.integral_rot = np.clip(self.integral_rot + step * error, -lim, lim)

    def _solve(self, target: np.ndarray, v: dict, orientation=None) -> np.ndarray:
        from pcr_core.learning.model import OutsideWorkspaceError

        corrected = target + self.integral if v["feedback_enabled"] else target
        mode = v["mode"]
        if mode == "ann":
            try:
                return self.model.predict(corrected)
            except OutsideWorkspaceError as exc:
                if corrected is target:
                    raise _Unreachable(str(exc)) from None
            try:  # the correction pushed it out: the uncorrected target is the best we can do
                return self.model.predict(target)
            except OutsideWorkspaceError as exc:
                raise _Unreachable(str(exc)) from None
        outside = float(self.workspace.signed_distance(corrected)[0])
        if outside > WORKSPACE_SLACK_M:
            raise _Unreachable(f"target {np.round(corrected, 4).tolist()} m is {outside * 1e3:.3g} mm outside "
                               "the reachable workspace")
        prev = self._last_result
        if mode == "ann+refine" and (prev is None or np.linalg.norm(corrected - prev.target) > WARM_RADIUS_M):
            guess = self.model.predict(corrected, outside="allow")  # a jump: start from the ANN
        else:  # tracking warm start: the previous InverseResult (tensions + equilibrium)
            guess = prev
        res = self.robot.inverse(corrected, guess=guess, orientation=orientation)
        if orientation is not None and guess is not None and not bool(res.reachable):
            # pose targets: a warm start can stop at the previous orientation (robot.inverse converges
            # on the position rows); one cold retry
            res = self.robot.inverse(corrected, orientation=orientation)
        if not bool(res.reachable):  # final error above the inverse's reach tolerance
            raise _Unreachable(f"target {np.round(corrected, 4).tolist()} m not reachable (closest point "
                               f"{float(res.error) * 1e3:.3g} mm, {np.degrees(float(res.rotation_error)):.3g} deg away)")
        self._last_result = res
        return np.asarray(res.tensions, float)

    # --------------------------------------------------------------------- measurements
    def _on_measurement(self, msg):
        v = self.params.values
        if not v["feedback_enabled"]:
            return
        self.counts["measurements"] += 1
        frame = msg.header.frame_id
        try:
            if frame and frame != v["frame_id"]:
                raise M.BadMessage(f"measurement in frame {frame!r}, expected {v['frame_id']!r}")
            measured = M.point_array(msg.point)
        except M.BadMessage as exc:
            return self._reject(str(exc))
        now = time.monotonic()
        prev, self._last_meas = self._last_meas, now
        if self.last_target is None or prev is None:
            return
        dt = now - prev
        if dt > v["feedback_timeout"]:
            return  # stale: restart integration at the next measurement
        if self._saturated:  # conditional integration: the last command was slew-limited
            self.counts["integral_frozen"] += 1
            return
        error = self.last_target - measured
        lim = v["integral_limit"]
        step = min(v["integral_gain"] * dt, MAX_INTEGRAL_STEP)
        self.integral = np.clip(self.integral + step * error, -lim, lim)

    # ---------------------------------------------------------------------- diagnostics
    def _diagnostics(self):
        times = np.asarray(self._times) * 1e3
        self._times = []
        c = self.counts
        level = "ok"
        message = "running"
        if c["rejected"] or c["unreachable"] or c["failed"]:
            level, message = "warn", "some targets were rejected (see counts)"
        values = dict(c)
        values.update(mode=self.params.values["mode"], model=self.model.path,
                      compute_ms_mean=float(times.mean()) if times.size else 0.0,
                      compute_ms_max=float(times.max()) if times.size else 0.0,
                      compute_ms_last=float(times[-1]) if times.size else 0.0,
                      messages_in_window=int(times.size),
                      correction_mm=str(np.round(self.integral * 1e3, 3).tolist()),
                      orientation_correction_deg=str(np.round(np.degrees(self.integral_rot), 4).tolist()))
        self.pub_diag.publish(M.diagnostic_array_msg(
            self.get_clock().now().to_msg(), f"{self.get_fully_qualified_name()}: inverse", "pcr_ros",
            level, message, values))



class _Unreachable(Exception):
    pass


def main(argv=None) -> int:
    return run_nodes([InverseNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

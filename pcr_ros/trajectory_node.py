"""trajectory_node: streams setpoints on ``target`` and measures how well ``platform_position`` tracks them.

Publishes ``target`` (geometry_msgs/Point, m, base frame) and ``target_stamped`` (PointStamped, the
same setpoint, stamped with the tick's instant: the path advances on these stamps) at ``rate_hz``
along a periodic path (circle, figure8, helix, line, waypoints; see pcr_ros.trajectories; placed by
pcr_ros.path_placement: on a robot whose reachable set is a thin shell the default circle, figure8,
helix and line are laid on the shell; waypoints are the user's, each unreachable one is named at
start-up). It holds the first setpoint until the first
measurement arrives (``wait_for_measurement``) and for ``settle_time``, then runs ``cycles`` periods. Each
``platform_position`` (geometry_msgs/PointStamped) is compared with the latest setpoint and, through
its header stamp, with the setpoint that produced it (pcr_ros.tracking_error); each
``platform_position_sampled`` (stamped with the instant it shows) with the path at that instant
(``path_rms_mm``: no charge for the hold of a setpoint; each setpoint leads its stamp by half a period,
``hold_lead``): ``tracking_error``
(geometry_msgs/Vector3Stamped, measured - latest setpoint, m) per sample, ``tracking_stats``
(std_msgs/Float64MultiArray: [overall rms, max, cycle0 rms, max, ...], m) after every cycle, and a
summary log line, CSV and PNG when the run ends: after the last cycle or on SIGINT/SIGTERM (written
after spinning stops, never in a callback); then the process exits (``exit_when_done``).
Pose paths (``shape:=tilt_circle``, or any shape with ``tilt_deg`` > 0) are published as
geometry_msgs/PoseStamped on ``target_pose`` instead of ``target``/``target_stamped``, and each
``platform_pose`` gives an orientation error (deg, the angle of R_target^T R) against the latest and
the stamp-paired setpoint, reported beside the position errors. Bounded in time and memory over an
endless run: the statistics are streaming and the samples go to the CSV as they come (never kept).
/diagnostics goes WARN while the loop is broken: no ``platform_position``, or (once seen) no
``tension_state`` from inverse_node, for ``feedback_timeout``. Contract: msgs_doc/README.md.
"""

from __future__ import annotations

import bisect
import json
import math
import time
from collections import OrderedDict, deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Vector3Stamped
from rclpy.executors import ExternalShutdownException
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pcr_core.workspace import tangent_frame
from pcr_ros import messages, node_common
from pcr_ros.params import Param, Validator, declare
from pcr_ros.path_placement import default_placement, unreachable_waypoints
from pcr_ros.pose_tracking import pose_stamped, pose_target
from pcr_ros.robot_source import PLACEMENT_WORKSPACE, default_robot, load_robot, load_workspace
from pcr_ros.runtime import StartupError, run_nodes
from pcr_ros.safety import AwakeClock, Silence
from pcr_ros.tracking_error import OrientationStats, TrackingLog
from pcr_ros.trajectories import POSE_SHAPES, load_waypoints, pose_path

PARAMS = (
    Param(
        "shape",
        "circle",
        "setpoint path (tilt_circle: position fixed at centre, the platform normal on "
        "a cone of half-angle tilt_deg, a pose path)",
        choices=POSE_SHAPES,
    ),
    Param(
        "tilt_deg",
        0.0,
        "tilt_circle: half-angle of the cone of the platform normal; other shapes: a "
        "constant tilt of the platform (> 0 makes the path a pose path on target_pose), deg",
        range=(0.0, 30.0),
    ),
    Param(
        "tilt_azimuth_deg",
        0.0,
        "direction of the tilt (tilt_circle: where it starts), deg from base x",
        range=(-360.0, 360.0),
    ),
    Param(
        "centre",
        None,
        "path centre (x, y, z), m, base frame; unset = x, y of the robot's rest position "
        "and z in the middle of the heights at which the whole path lies inside the inverse model's "
        "training workspace (the rest position itself is the top of the workspace)",
        length=3,
    ),
    Param("size", 0.01, "circle/helix radius, figure8 half-width, line amplitude, m", range=(0.0, 0.1)),
    Param("period", 4.0, "duration of one cycle, s", range=(0.1, 3600.0)),
    Param("cycles", 3, "cycles to run (0 = until stopped)", range=(0, 1000000)),
    Param("rate_hz", 50.0, "setpoint publish rate, Hz", range=(1.0, 2000.0)),
    Param(
        "hold_lead",
        True,
        "while running, each setpoint is the path half a setpoint period (0.5 / rate_hz) after its "
        "stamp: the held stream is centred on the path instead of half a period behind it",
    ),
    Param(
        "settle_time", 1.0, "hold the first setpoint this long before the first cycle, s", range=(0.0, 60.0)
    ),
    Param("wait_for_measurement", True, "hold the first setpoint until platform_position is received"),
    Param(
        "measurement_timeout",
        30.0,
        "give up (exit code 1) if no platform_position arrives within this time of start-up, s",
        range=(0.1, 3600.0),
    ),
    Param("helix_turns", 2, "helix: turns per cycle", range=(1, 100)),
    Param("helix_height", 0.01, "helix: height climbed and descended per cycle, m", range=(0.0, 0.1)),
    Param("line_direction", None, "line: direction (x, y, z); unset = x axis", length=3),
    Param(
        "waypoints_file",
        "",
        "waypoints: CSV (x,y,z rows, m) or YAML (list of [x, y, z]) file, base frame; never moved: each "
        "unreachable waypoint is one warning at start-up",
    ),
    node_common.frame_param("base frame; measurements in another non-empty frame are rejected"),
    Param(
        "measurement_gate",
        0.1,
        "measurements farther than this from the latest setpoint are rejected (outliers), m",
        range=(1e-4, 10.0),
    ),
    Param(
        "feedback_timeout",
        1.0,
        "/diagnostics WARN (and a warning) while no platform_position, or (once one came) no "
        "tension_state from inverse_node, arrived for this long after the first measurement; OK again "
        "when they return, s (keep it above 1 / rate_hz)",
        range=(0.01, 3600.0),
    ),
    Param(
        "output_csv",
        "",
        "write the samples to this CSV file at the end, also when stopped by a signal ('' = no); while "
        "running they are streamed to '<output_csv>.partial', moved into place at the end",
    ),
    Param(
        "output_plot",
        "",
        "write a PNG of target vs achieved path and error at the end, also when "
        "stopped by a signal ('' = no)",
    ),
    Param(
        "plot_title",
        "",
        "title of the output_plot figure, e.g. the controller that ran ('' = the path: shape, size, "
        "period, rate)",
    ),
    Param(
        "bag_path",
        "",
        "record the run to this new rosbag2 (MCAP) directory ('' = no; see pcr_ros.recording)",
        read_only=True,
    ),
    Param("exit_when_done", True, "end the process after the last cycle"),
    Param(
        "model_path",
        "",
        "inverse model whose workspace places the default centre ('' = the shipped model)",
        read_only=True,
    ),
    Param(
        "robot",
        "",
        "robot whose rest position and workspace place the default centre: '' = the model's robot, a "
        "preset (accurate, paper) or a YAML/JSON robot file; without a model trained for it, its "
        "reachable workspace (computed at start-up) places the path (on a thin reachable shell: laid on "
        "the shell); scaled down with a warning when it fits at no height",
        read_only=True,
    ),
    node_common.qos_depth_param(),
    node_common.diagnostics_param(),
)
TITLE = "trajectory_node: setpoints on target (geometry_msgs/Point), tracking error from platform_position"
#: Waypoints checked for reachability at most (the physics inverse, one solve per distinct point).
MAX_CHECKED_WAYPOINTS = 200
#: Setpoints remembered for stamp pairing (at 2 kHz: 2 s of history).
PAIRING_HISTORY = 4096
#: Results depth of tracking_error / tracking_stats (every sample and every cycle's statistics count).
RESULTS_DEPTH = 100


class TrajectoryNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "trajectory_node", **kwargs):
        super().__init__(node_name, **kwargs)
        try:
            v = declare(self, PARAMS)
            self._model = _try_model(v["model_path"])
            if v["robot"]:  # the model places the path only if it was trained for this robot
                robot = load_robot(v["robot"])
                if self._model is not None and self._model.robot_fingerprint != robot.fingerprint():
                    self._model = None
            else:
                robot = default_robot("") if self._model is None else self._model.make_robot()
            self.rest = np.asarray(robot.rest_position, float)
            # the robot's reachable workspace where no model's is (loaded now: never in a callback)
            self._workspace = None
            self._robot, self._frame = robot, None  # the frame: is the reachable set a thin shell?
            if self._model is None:
                self._workspace = load_workspace(robot, self.get_logger(), **PLACEMENT_WORKSPACE)
                self._frame = tangent_frame(robot)
            self._sampled = None  # the path on a thin shell (SampledPath), else None
            self._waypoints = None
            self._waypoints_checked = None  # the waypoints file last seen by _check_waypoints
            reason = self._check(v)
        except ValueError as exc:
            if not self.context.ok():  # a signal shut the context down under the declarations: the
                raise ExternalShutdownException() from None  # error is that, not a bad value (exit 0)
            raise StartupError(str(exc)) from None
        if reason:
            raise StartupError(reason)
        self.params = None
        self._apply(v, set())
        self.params = Validator(self, PARAMS, v, cross_check=self._check, apply=self._apply)
        self.log = TrackingLog()  # streaming statistics; samples spooled to a file (_open_spool)
        self.orientation = OrientationStats()
        self._spool_error = None
        self._sent_rot = OrderedDict()  # setpoint stamp (ns) -> rotation (pose paths), for pairing
        self.stage = "waiting" if v["wait_for_measurement"] else "settling"
        self.phase = 0.0  # cycles completed (fractional)
        self._t_stage = time.monotonic()
        self._answered_at = None  # when a measurement first showed the loop's answer (see _loop_settled)
        self._stamp_last = None  # ns, the setpoints' clock: the running phase's last advance
        self._t0 = None  # start of the first cycle
        self.target = self._setpoint(0.0)
        self._target_cycle = 0
        self._cycles_reported = 0
        self._sent = OrderedDict()  # setpoint stamp (ns) -> setpoint, for pairing measurements
        self._timeline = deque(maxlen=PAIRING_HISTORY)  # (stamp ns, phase) of the running setpoints
        self.counts = dict.fromkeys(
            ("rejected", "outliers", "unpaired", "skipped", "feedback_timeouts", "stalls"), 0
        )
        self._t_measured = None  # monotonic time of the last valid platform_position
        self._t_state = None  # ... of the last tension_state (inverse_node's answer)
        self._broken = ""  # what stopped, while the loop is broken ('' = fine)
        self.report = node_common.Reporter(self, self.counts)
        self.skips = node_common.SkipCounter()
        self.setpoints = 0  # published while running
        self.summary = None
        self.exit_code = 0
        self._closed = False
        if v["exit_when_done"]:
            self.finished = Future()
        qout = node_common.output_qos(v["qos_depth"])
        self.pub_target = node_common.publisher(self, Point, "target", qout)
        self.pub_target_stamped = node_common.publisher(self, PointStamped, "target_stamped", qout)
        self.pub_pose = node_common.publisher(self, PoseStamped, "target_pose", qout)
        node_common.subscription(
            self, PoseStamped, "platform_pose", self._on_pose, node_common.input_qos(v["qos_depth"])
        )
        self.pub_error = node_common.publisher(
            self, Vector3Stamped, "tracking_error", node_common.output_qos(RESULTS_DEPTH)
        )
        self.pub_stats = node_common.publisher(
            self, Float64MultiArray, "tracking_stats", node_common.output_qos(RESULTS_DEPTH)
        )
        self.pub_diag = node_common.publisher(
            self, DiagnosticArray, "/diagnostics", node_common.DIAGNOSTICS_DEPTH
        )
        node_common.subscription(
            self,
            PointStamped,
            "platform_position",
            self._on_measurement,
            node_common.input_qos(v["qos_depth"]),
        )
        node_common.subscription(
            self,
            PointStamped,
            "platform_position_sampled",
            self._on_sampled,
            node_common.input_qos(v["qos_depth"]),
        )
        node_common.subscription(
            self, JointState, "tension_state", self._on_state, node_common.input_qos(v["qos_depth"])
        )
        self.recorder = _recorder(self, v["bag_path"])
        # the timeouts are judged on the time the node was awake to hear its inputs (ticked by _tick)
        self._awake = AwakeClock(1.0 / v["rate_hz"], self._timeouts(v))
        self._measured_silence = Silence(self._awake)  # since the last valid platform_position
        self._state_silence = Silence(self._awake)  # since the last tension_state
        self._waiting_silence = Silence(self._awake)  # since start-up (measurement_timeout)
        self._waiting_silence.heard(self._t_stage)
        self.timer = self.create_timer(1.0 / v["rate_hz"], self._tick)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.get_logger().info(
            f"ready: {v['shape']} size {self._size * 1e3:g} mm about {np.round(self._centre, 4).tolist()} m, "
            f"period {v['period']:g} s, {v['cycles'] or 'endless'} cycles at {v['rate_hz']:g} Hz"
        )

    # ---------------------------------------------------------------------------- parameters
    def _check(self, v: dict) -> str | None:
        if v["shape"] == "waypoints":
            if not v["waypoints_file"]:
                return "shape 'waypoints' needs waypoints_file"
            self._pending_waypoints = load_waypoints(v["waypoints_file"])  # ValueError -> rejected
        if v["shape"] == "line" and v["line_direction"] is not None and not np.any(v["line_direction"]):
            return "line_direction must not be zero"
        if getattr(self, "params", None) is not None and v["rate_hz"] != self.params.values["rate_hz"]:
            return "rate_hz is fixed after start-up"
        return None

    @staticmethod
    def _timeouts(v: dict) -> tuple:
        """The input timeouts judged on the awake clock, s."""
        return (v["feedback_timeout"], v["measurement_timeout"])

    def _apply(self, v: dict, changed: set) -> None:
        if getattr(self, "_awake", None) is not None:
            self._awake.judge(*self._timeouts(v))
        if changed & {"output_csv", "output_plot"} and getattr(self, "stage", None) == "running":
            self._open_spool(v)
        if v["shape"] == "waypoints":
            self._waypoints = getattr(self, "_pending_waypoints", None)
            self._check_waypoints(v["waypoints_file"])
        self._direction = (1.0, 0.0, 0.0) if v["line_direction"] is None else tuple(v["line_direction"])
        self._size = v["size"]  # the path's size, m (the default centre may scale it down)
        self._height = v["helix_height"]  # the helix's height, m (scaled with the size)
        self._sampled = None
        if v["centre"] is not None:
            self._centre = np.asarray(v["centre"], float)
        else:
            self._centre = self._workspace_centre(v)

    def _check_waypoints(self, file: str) -> None:
        """At start-up, one WARN line per waypoint the robot cannot reach (which, how far off; the
        physics inverse, one solve per distinct point). A file set later is not checked (the solves
        would hold the setpoint stream): one WARN says so. The waypoints are the user's: never moved."""
        if file == self._waypoints_checked:
            return
        self._waypoints_checked = file
        log = self.get_logger()
        if self.params is not None:
            log.warn(
                f"waypoints {file}: not checked for reachability (set after start-up); inverse_node "
                "reports each unreachable target"
            )
            return
        pts = self._waypoints[:MAX_CHECKED_WAYPOINTS]
        lines = unreachable_waypoints(self._robot, pts)
        for line in lines:
            log.warn(f"{file}: {line}")
        rest = len(self._waypoints) - len(pts)
        log.info(
            f"waypoints {file}: {len(pts) - len(lines)} of {len(pts)} checked reachable"
            + (f" ({rest} rows after the first {MAX_CHECKED_WAYPOINTS} not checked)" if rest > 0 else "")
        )

    def _workspace_centre(self, v: dict) -> np.ndarray:
        """Default centre (pcr_ros.path_placement.default_placement): in the workspace (the model's
        training workspace, or the robot's reachable workspace without a model for it), scaled down
        where it fits at no height, or on the robot's thin reachable shell. Sets ``_size``,
        ``_height`` and ``_sampled``; logs the placement's notes."""
        place = default_placement(
            v["shape"],
            v["size"],
            self.rest,
            model=self._model,
            workspace=self._workspace,
            robot=self._robot,
            frame=self._frame,
            turns=v["helix_turns"],
            height=v["helix_height"],
            direction=self._direction,
        )
        for level, line in place.notes:
            (self.get_logger().info if level == "info" else self.get_logger().warn)(line)
        self._size, self._height, self._sampled = place.size, place.height, place.sampled
        return place.centre

    def _setpoint(self, phase: float, v: dict | None = None) -> np.ndarray:
        """Setpoint position (3,) m; the orientation (pose paths) goes to ``self.target_rotation``."""
        v = self.params.values if v is None else v
        p, self.target_rotation = self._path_pose(phase, v)
        return p if self._sampled is None else self._sampled(phase)

    def _path_pose(self, phase: float, v: dict):
        """The placed shape's position (3,) m and orientation at ``phase`` (cycles)."""
        return pose_path(
            v["shape"],
            phase,
            self._centre,
            self._size,
            tilt=np.radians(v["tilt_deg"]),
            tilt_azimuth=np.radians(v["tilt_azimuth_deg"]),
            turns=v["helix_turns"],
            height=self._height,
            direction=self._direction,
            waypoints=self._waypoints,
        )

    def _pose_path(self, v: dict | None = None) -> bool:
        """Pose paths go out on target_pose (position + orientation)."""
        v = self.params.values if v is None else v
        return v["shape"] == "tilt_circle" or v["tilt_deg"] > 0

    # --------------------------------------------------------------------------------- loop
    def _tick(self):
        if not self.context.ok():  # a signal shut the context down under the executor: no logging, no
            return  # publishing any more (rosout would fail), the run ends in close()
        v = self.params.values
        now = time.monotonic()
        # the setpoint's stamp and the phase it is taken at are one instant of one clock (the setpoints'):
        # path_phase() reads the path back from any (stamp, phase) pair of the timeline, so a pair whose
        # stamp was read later than its phase (a preemption in between) would shift the path it tells
        stamp = self.get_clock().now().to_msg()
        key = stamp.sec * 1_000_000_000 + stamp.nanosec
        node_common.tick_awake(self._awake, now, self.report, "feedback_timeout, measurement_timeout")
        if self.stage == "waiting" and self._waiting_silence.exceeds(v["measurement_timeout"], now):
            self.get_logger().error(
                f"no platform_position within {v['measurement_timeout']:g} s: is the "
                "simulator (or robot) running and connected?"
            )
            self.exit_code = 1
            return self._finish()
        if self.stage == "settling" and self._loop_settled(now, v):
            self.stage, self._t0, self._stamp_last = "running", now, key
            self._open_spool(v)
        if self.stage in ("settling", "running"):
            self._watch_feedback(now, v["feedback_timeout"])
        if self.stage == "running":
            # on the setpoints' clock, never backwards (a system clock stepped back: no advance that tick)
            self.phase += max(key - self._stamp_last, 0) * 1e-9 / v["period"]
            self._stamp_last = key
            if v["cycles"] and self.phase >= v["cycles"]:
                return self._finish()
            self._report_cycles(int(self.phase))
        if self.stage == "done":
            return
        lead = 0.5 / (v["rate_hz"] * v["period"]) if v["hold_lead"] and self.stage == "running" else 0.0
        self.target = self._setpoint(self.phase + lead)
        self._target_cycle = int(self.phase)
        if self._pose_path(v):
            self.pub_pose.publish(pose_stamped(self.target, self.target_rotation, stamp, v["frame_id"]))
            self._sent_rot[key] = self.target_rotation
            if len(self._sent_rot) > PAIRING_HISTORY:
                self._sent_rot.popitem(last=False)
        else:
            x, y, z = (float(c) for c in self.target)
            self.pub_target.publish(Point(x=x, y=y, z=z))
            msg = PointStamped()
            msg.header.stamp, msg.header.frame_id = stamp, v["frame_id"]
            msg.point.x, msg.point.y, msg.point.z = x, y, z
            self.pub_target_stamped.publish(msg)
        self._sent[key] = self.target
        if len(self._sent) > PAIRING_HISTORY:
            self._sent.popitem(last=False)
        if self.stage == "running":
            self.setpoints += 1
            self._timeline.append((key, self.phase))

    def _on_measurement(self, msg, info):
        if not self.context.ok():  # see _tick
            return
        self.skips.update(info)
        v = self.params.values
        measured = node_common.framed_point(msg, v["frame_id"], self.report, "measurement")
        if measured is None:
            return
        self._t_measured = time.monotonic()
        self._measured_silence.heard(self._t_measured)
        st = msg.header.stamp
        key = st.sec * 1_000_000_000 + st.nanosec
        if self._answered_at is None and (key in self._sent or self._t_state is not None):
            self._answered_at = self._t_measured  # it shows a command that answered our setpoints
        if self.stage == "waiting":
            self.stage, self._t_stage = "settling", self._t_measured
            return
        if self.stage != "running":
            return
        err = measured - self.target
        if float(np.linalg.norm(err)) > v["measurement_gate"]:
            return self.report.reject(
                "outliers",
                lambda: (
                    f"measurement {np.round(measured, 4).tolist()} m is more than measurement_gate "
                    f"{v['measurement_gate']:g} m from the setpoint"
                ),
            )
        paired = self._sent.get(key)
        latency = None
        if paired is None:
            self.counts["unpaired"] += 1
        else:
            latency = node_common.stamp_s(self.get_clock().now().to_msg()) - node_common.stamp_s(st)
        self.log.add(self._t_measured - self._t0, self._target_cycle, self.target, measured, paired, latency)
        out = Vector3Stamped()
        out.header.stamp = st  # the measurement's stamp: pairs each error with its platform_position
        out.header.frame_id = v["frame_id"]
        out.vector.x, out.vector.y, out.vector.z = (float(e) for e in err)
        self.pub_error.publish(out)

    def _loop_settled(self, now: float, v: dict) -> bool:
        """Settling is over: ``settle_time`` after the first measurement that shows the loop's answer
        (its stamp is a setpoint's, or it came after inverse_node's first ``tension_state``), not after
        the first measurement (under load the plant can still be at rest then, the inverse's answer
        not yet there); a loop whose measurements never show it (own stamps, no inverse_node) settles
        ``feedback_timeout`` later than the first measurement's ``settle_time``; without
        ``wait_for_measurement``, ``settle_time`` after start-up."""
        if now - self._t_stage < v["settle_time"]:
            return False
        if not v["wait_for_measurement"]:
            return True
        if self._answered_at is not None:
            return now - self._answered_at >= v["settle_time"]
        return now - self._t_stage >= v["settle_time"] + v["feedback_timeout"]

    def _on_sampled(self, msg, info=None):
        """platform_position_sampled (stamp = the instant it shows on the setpoints' clock): the error
        against the path at that instant (``path_error``), the platform between two setpoints included."""
        if self.stage != "running" or not self.context.ok():
            return
        v = self.params.values
        if not node_common.frame_ok(msg.header.frame_id, v["frame_id"]):
            return  # counted once, on its platform_position
        try:
            measured = messages.point_array(msg.point)
        except messages.BadMessage:
            return
        st = msg.header.stamp
        phase = path_phase(self._timeline, st.sec * 1_000_000_000 + st.nanosec, v["period"], 1 / v["rate_hz"])
        if phase is None or (v["cycles"] and phase >= v["cycles"]):
            return
        self.log.add_path(measured - self._path_at(phase, v))

    def _path_at(self, phase: float, v: dict) -> np.ndarray:
        """The path's position (3,) m at ``phase`` (cycles), without the setpoint's side effects."""
        if self._sampled is not None:
            return self._sampled(phase)
        return self._path_pose(phase, v)[0]

    def _on_pose(self, msg, info=None):
        """platform_pose on a pose path: orientation error vs the latest and the stamp-paired setpoint."""
        if self.stage != "running" or not self._pose_path() or not self.context.ok():
            return
        if not node_common.frame_ok(msg.header.frame_id, self.params.values["frame_id"]):
            return self.report.reject("rejected", lambda: f"platform_pose in frame {msg.header.frame_id!r}")
        try:
            _, R = pose_target(msg.pose)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"platform_pose: {exc}")
        st = msg.header.stamp
        paired = self._sent_rot.get(st.sec * 1_000_000_000 + st.nanosec)
        self.orientation.add(self.target_rotation, R, paired)

    def _on_state(self, msg, info=None):
        """tension_state: inverse_node answers (only its arrival matters: the loop is alive)."""
        self._t_state = time.monotonic()
        self._state_silence.heard(self._t_state)

    def _watch_feedback(self, now: float, timeout: float) -> None:
        """WARN (at once, and a warning) when measurements or the inverse's answers stop for longer than
        ``timeout``; OK (and an info line) when they are back."""
        broken = []  # (silences in awake time: a stall of this node is no silence of its inputs)
        if self._measured_silence.exceeds(timeout, now):
            broken.append(f"no platform_position for {self._measured_silence.seconds(now):.1f} s")
        if self._state_silence.exceeds(timeout, now):
            broken.append(f"no tension_state (inverse_node) for {self._state_silence.seconds(now):.1f} s")
        if bool(broken) == bool(self._broken):
            if broken:
                self._broken = "; ".join(broken)
            return
        self._broken = "; ".join(broken)
        if broken:
            self.counts["feedback_timeouts"] += 1
            self.get_logger().warning(
                f"loop broken: {self._broken} (feedback_timeout {timeout:g} s): is the simulator (or "
                "robot) and inverse_node running?"
            )
        else:
            self.get_logger().info("loop feedback back: platform_position and tension_state arrive again")
        self._diagnostics()

    def _report_cycles(self, completed: int):
        if completed <= self._cycles_reported:
            return
        self._cycles_reported = completed
        s = self.log.summary()
        c = self.log.cycle(completed - 1)
        if c is not None:
            paired = f", paired (model) RMS {c['model_rms_m'] * 1e3:.4f} mm" if "model_rms_m" in c else ""
            self.get_logger().info(
                f"cycle {c['cycle']}: tracking RMS {c['rms_m'] * 1e3:.3f} mm, "
                f"max {c['max_m'] * 1e3:.3f} mm{paired} ({c['samples']} samples)"
            )
        else:
            self.get_logger().warning(f"cycle {completed - 1}: no platform_position received")
        self._publish_stats(s, completed)

    def _publish_stats(self, s: dict, completed: int):
        """tracking_stats (only with samples: never NaN) and /diagnostics."""
        cycles = [c for c in s["cycles"] if c["cycle"] < completed]
        if s["samples"]:
            data = [s["rms_m"], s["max_m"]] + [x for c in cycles for x in (c["rms_m"], c["max_m"])]
            rows = len(data) // 2
            msg = Float64MultiArray()
            msg.layout.dim = [
                MultiArrayDimension(label="overall_then_cycles", size=rows, stride=2 * rows),
                MultiArrayDimension(label="rms_max_m", size=2, stride=2),
            ]
            msg.data = [float(x) for x in data]
            self.pub_stats.publish(msg)
        self._diagnostics(s, completed)

    def _diagnostics(self, s: dict | None = None, completed: int | None = None):
        if not self.context.ok():  # see _tick
            return
        t0 = time.perf_counter()
        s = self.log.summary(cycles=False) if s is None else s
        self.counts["skipped"] = self.skips.skipped
        now = time.monotonic()
        values = {
            "samples": s["samples"],
            "paired": s["paired"],
            "setpoints": self.setpoints,
            "cycles_completed": self._cycles_reported if completed is None else completed,
            "rejected_measurements": self.counts["rejected"],
            **self.counts,
        }
        for key in ("rms_m", "max_m", "model_rms_m", "model_max_m", "path_rms_m", "path_max_m"):
            if key in s:
                values[key[:-2] + "_mm"] = s[key] * 1e3  # rms_m -> rms_mm, model_max_m -> model_max_mm
        for key in ("path_samples", "latency_ms_p50", "latency_ms_p99"):
            if key in s:
                values[key] = s[key]
        if self._pose_path():
            values.update(self.orientation.summary())
        for key, t in (("measurement_age_s", self._t_measured), ("tension_state_age_s", self._t_state)):
            if t is not None:
                values[key] = now - t
        values["longest_stall_s"] = self._awake.longest_stall_s
        level, message = "ok", self.stage
        if self.stage == "running" and not s["samples"] and now - self._t0 > 1.0:
            level, message = "warn", "running: no samples (no platform_position within measurement_gate)"
        elif self._broken and self.stage in ("settling", "running"):
            level, message = "warn", f"{self.stage}: loop broken: {self._broken}"
        values["summary_ms"] = (time.perf_counter() - t0) * 1e3  # building this message's statistics
        node_common.publish_diagnostics(self, self.pub_diag, "tracking", level, message, values)

    def _finish(self):
        """The run is over (last cycle, measurement timeout): statistics now; files in ``close``."""
        v = self.params.values
        self.stage = "done"
        self.timer.cancel()
        self._report_cycles(v["cycles"])
        s = self.log.summary()
        self._publish_stats(s, v["cycles"])
        if not s["samples"]:
            self.get_logger().error("no platform_position received while running: nothing tracked")
            self.exit_code = 1
        if getattr(self, "finished", None) is not None and not self.finished.done():
            self.finished.set_result(True)

    def _open_spool(self, v: dict) -> None:
        """Stream the samples to a spool file from now on, if an output wants them (output_csv: its
        '.partial'; output_plot alone: a '.samples.partial' beside the PNG, deleted after the plot)."""
        if self.log.spooling or self._spool_error or not (v["output_csv"] or v["output_plot"]):
            return
        spool = f"{v['output_csv']}.partial" if v["output_csv"] else f"{v['output_plot']}.samples.partial"
        try:
            self.log.open_spool(spool)
        except OSError as exc:
            self._spool_error = str(exc)
            self.get_logger().error(f"cannot write outputs: {exc} (no CSV / PNG for this run)")

    def _write_outputs(self, s: dict, log) -> None:
        """The CSV (the spool moved into place) and the PNG (drawn from it); a spool nobody wants is
        deleted. An unwritable output: an error line and exit code 1."""
        v = self.params.values
        if self._spool_error:
            self.exit_code = 1
            return
        try:
            if self.log.spooling and len(self.log):
                if v["output_csv"]:
                    s["csv"] = str(self.log.write_csv(v["output_csv"]))
                if v["output_plot"]:
                    path = f"{v['shape']} {v['size'] * 1e3:g} mm, {v['period']:g} s, {v['rate_hz']:g} Hz"
                    title = f"{v['plot_title']}: {path}" if v["plot_title"] else path
                    s["plot"] = str(self.log.write_plot(v["output_plot"], title))
        except (OSError, ValueError) as exc:
            log.error(f"cannot write outputs: {exc}")
            self.exit_code = 1
        finally:
            if "csv" not in s:
                self.log.discard()

    def _close_logger(self):
        """The node's logger while its context is up; after a signal (the context is down, rosout
        cannot be published to) a logger of the same name + '.close' that only writes the console and
        the log file."""
        if self.context.ok():
            return self.get_logger()
        return get_logger(f"{self.get_logger().name}.close")

    def close(self) -> int:
        """After spinning stopped (end of run, Ctrl-C, SIGTERM): summary line, CSV and PNG. Exit code."""
        if self._closed:
            return self.exit_code
        self._closed = True
        v = self.params.values
        interrupted = self.stage != "done"
        if interrupted:
            self.stage = "done"
            if self.context.ok():  # after a signal nothing can be published any more
                self._report_cycles(int(self.phase))
        s = self.log.summary()
        s.update(
            shape=v["shape"],
            size_m=self._size,
            period_s=v["period"],
            rate_hz=v["rate_hz"],
            cycles_requested=v["cycles"],
            cycles_completed=int(self.phase),
            setpoints=self.setpoints,
            interrupted=interrupted,
        )
        if self._pose_path(v):
            s.update(self.orientation.summary(), tilt_deg=v["tilt_deg"])
        log = self._close_logger()
        if not s["samples"]:
            log.warning("no samples: no tracking statistic" + (" (stopped)" if interrupted else ""))
        else:
            if s["samples"] < 0.9 * self.setpoints:
                log.warning(
                    f"only {s['samples']} measurements for {self.setpoints} setpoints: targets refused "
                    "(see inverse_node diagnostics) or messages skipped"
                )
            paired = (
                f", paired (model) RMS {s['model_rms_m'] * 1e3:.4f} mm, max {s['model_max_m'] * 1e3:.4f} "
                f"mm, latency p50 {s['latency_ms_p50']:.2f} ms p99 {s['latency_ms_p99']:.2f} ms"
                if "model_rms_m" in s
                else ""
            )
            if "path_rms_m" in s:
                paired += f", vs the path RMS {s['path_rms_m'] * 1e3:.4f} mm ({s['path_samples']} samples)"
            log.info(
                f"done: {s['samples']} samples, tracking RMS {s['rms_m'] * 1e3:.3f} mm, max "
                f"{s['max_m'] * 1e3:.3f} mm{paired}; per cycle RMS [mm]: "
                + ", ".join(f"{c['rms_m'] * 1e3:.3f}" for c in s["cycles"])
            )
            if "orientation_rms_deg" in s:
                log.info(
                    f"orientation: {s['orientation_samples']} samples, RMS {s['orientation_rms_deg']:.4f} "
                    "deg, "
                    f"max {s['orientation_max_deg']:.4f} deg"
                    + (
                        f", paired RMS {s['orientation_model_rms_deg']:.4f} deg"
                        if "orientation_model_rms_deg" in s
                        else ""
                    )
                )
        self._write_outputs(s, log)
        if self.recorder is not None:
            log.info(f"recorded {sum(self.recorder.close().values())} messages to {self.recorder.path}")
            s["bag"] = str(self.recorder.path)
        log.info("summary " + json.dumps({k: s[k] for k in s if k != "cycles"}))
        self.summary = s
        return self.exit_code


def path_phase(timeline, stamp_ns: int, period: float, hold: float) -> float | None:
    """The path's phase (cycles) at ``stamp_ns`` (ns, the setpoints' clock) from ``timeline``, the
    (stamp ns, phase) of the setpoints sent while running, oldest first: the phase of the latest one at
    or before it, advanced by the time since at 1 / ``period`` (s), but by one setpoint period ``hold``
    (s) at most: where the next setpoint was due (a stream that came late told no more of the path).
    None before the first one."""
    i = bisect.bisect_right(timeline, (stamp_ns, math.inf)) - 1
    if i < 0:
        return None
    key, phase = timeline[i]
    return phase + min(1e-9 * (stamp_ns - key), hold) / period


def _recorder(node, path: str):
    """The run's rosbag2 recorder (``bag_path``), or None."""
    if not path:
        return None
    from pcr_ros.recording import BagRecorder

    try:
        return BagRecorder(node, path)
    except OSError as exc:  # an existing bag_path (never overwritten), an unwritable folder
        raise StartupError(f"bag_path: {exc}") from None


def _try_model(path: str):
    from pcr_ros.robot_source import load_model

    try:
        return load_model(path)
    except ValueError:
        if path:
            raise
        return None


def main(argv=None) -> int:
    return run_nodes([TrajectoryNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

"""trajectory_node: streams setpoints on ``target`` and measures how well ``platform_position`` tracks them.

Publishes ``target`` (geometry_msgs/Point, m, base frame) and ``target_stamped`` (PointStamped, the
same setpoint with its publication stamp) at ``rate_hz`` along a periodic path (circle, figure8, helix,
line, waypoints; see pcr_ros.trajectories). It holds the first setpoint until the first measurement
arrives (``wait_for_measurement``) and for ``settle_time``, then runs ``cycles`` periods. Each
``platform_position`` (geometry_msgs/PointStamped) is compared with the latest setpoint and, through
its header stamp, with the setpoint that produced it (pcr_ros.tracking): ``tracking_error``
(geometry_msgs/Vector3Stamped, measured - latest setpoint, m) per sample, ``tracking_stats``
(std_msgs/Float64MultiArray: [overall rms, max, cycle0 rms, max, ...], m) after every cycle, and a
summary log line, CSV and PNG when the run ends: after the last cycle or on SIGINT/SIGTERM (written
after spinning stops, never in a callback); then the process exits (``exit_when_done``).
Pose paths (``shape:=tilt_circle``, or any shape with ``tilt_deg`` > 0) are published as
geometry_msgs/PoseStamped on ``target_pose`` instead of ``target``/``target_stamped``, and each
``platform_pose`` gives an orientation error (deg, the angle of R_target^T R) against the latest and
the stamp-paired setpoint, reported beside the position errors. Contract: msgs_doc/README.md.
"""

from __future__ import annotations

import json
import time
from collections import OrderedDict

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Vector3Stamped
from rclpy.node import Node
from rclpy.task import Future
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from pcr_ros import messages, node_common
from pcr_ros.params import Param, Validator, declare
from pcr_ros.pose_tracking import OrientationLog, pose_stamped, pose_target
from pcr_ros.robot_source import default_robot
from pcr_ros.runtime import StartupError, run_nodes
from pcr_ros.tracking import TrackingLog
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
        "waypoints_file", "", "waypoints: CSV (x,y,z rows, m) or YAML (list of [x, y, z]) file, base frame"
    ),
    node_common.frame_param("base frame; measurements in another non-empty frame are rejected"),
    Param(
        "measurement_gate",
        0.1,
        "measurements farther than this from the latest setpoint are rejected (outliers), m",
        range=(1e-4, 10.0),
    ),
    Param(
        "output_csv",
        "",
        "write the samples to this CSV file at the end, also when stopped by a signal ('' = no)",
    ),
    Param(
        "output_plot",
        "",
        "write a PNG of target vs achieved path and error at the end, also when "
        "stopped by a signal ('' = no)",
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
    node_common.qos_depth_param(),
    node_common.diagnostics_param(),
)
TITLE = "trajectory_node: setpoints on target (geometry_msgs/Point), tracking error from platform_position"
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
            robot = default_robot("") if self._model is None else self._model.make_robot()
            self.rest = np.asarray(robot.rest_position, float)
            self._waypoints = None
            reason = self._check(v)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if reason:
            raise StartupError(reason)
        self.params = None
        self._apply(v, set())
        self.params = Validator(self, PARAMS, v, cross_check=self._check, apply=self._apply)
        self.log = TrackingLog()
        self.orientation_log = OrientationLog()
        self._sent_rot = OrderedDict()  # setpoint stamp (ns) -> rotation (pose paths), for pairing
        self.stage = "waiting" if v["wait_for_measurement"] else "settling"
        self.phase = 0.0  # cycles completed (fractional)
        self._t_stage = time.monotonic()
        self._t_last = None
        self._t0 = None  # start of the first cycle
        self.target = self._setpoint(0.0)
        self._target_cycle = 0
        self._cycles_reported = 0
        self._sent = OrderedDict()  # setpoint stamp (ns) -> setpoint, for pairing measurements
        self.counts = dict.fromkeys(("rejected", "outliers", "unpaired", "skipped"), 0)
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
        self.recorder = _recorder(self, v["bag_path"])
        self.timer = self.create_timer(1.0 / v["rate_hz"], self._tick)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.get_logger().info(
            f"ready: {v['shape']} size {v['size'] * 1e3:g} mm about {np.round(self._centre, 4).tolist()} m, "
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

    def _apply(self, v: dict, changed: set) -> None:
        if v["shape"] == "waypoints":
            self._waypoints = getattr(self, "_pending_waypoints", None)
        self._direction = (1.0, 0.0, 0.0) if v["line_direction"] is None else tuple(v["line_direction"])
        if v["centre"] is not None:
            self._centre = np.asarray(v["centre"], float)
        else:
            self._centre = self._workspace_centre(v)

    def _workspace_centre(self, v: dict) -> np.ndarray:
        """Default centre: rest x, y; z mid-way in the heights where the whole path is in the workspace."""
        if self._model is None or v["shape"] == "waypoints":
            return self.rest
        lo, hi = self._model.domain.lo[2], self._model.domain.hi[2]
        s = np.linspace(0.0, 1.0, 200, endpoint=False)
        ok = []
        for z in np.linspace(lo, hi, 41):
            c = np.array([self.rest[0], self.rest[1], z])
            pts, _ = pose_path(
                v["shape"],
                s,
                c,
                v["size"],
                turns=v["helix_turns"],
                height=v["helix_height"],
                direction=self._direction,
            )
            if bool(np.all(self._model.in_workspace(pts))):
                ok.append(z)
        if not ok:
            self.get_logger().warn(
                "no height puts the whole path inside the model's workspace; centring it "
                "on the rest position (targets outside will be refused by inverse_node)"
            )
            return self.rest
        return np.array([self.rest[0], self.rest[1], 0.5 * (min(ok) + max(ok))])

    def _setpoint(self, phase: float, v: dict | None = None) -> np.ndarray:
        """Setpoint position (3,) m; the orientation (pose paths) goes to ``self.target_rotation``."""
        v = self.params.values if v is None else v
        p, self.target_rotation = pose_path(
            v["shape"],
            phase,
            self._centre,
            v["size"],
            tilt=np.radians(v["tilt_deg"]),
            tilt_azimuth=np.radians(v["tilt_azimuth_deg"]),
            turns=v["helix_turns"],
            height=v["helix_height"],
            direction=self._direction,
            waypoints=self._waypoints,
        )
        return p

    def _pose_path(self, v: dict | None = None) -> bool:
        """Pose paths go out on target_pose (position + orientation)."""
        v = self.params.values if v is None else v
        return v["shape"] == "tilt_circle" or v["tilt_deg"] > 0

    # --------------------------------------------------------------------------------- loop
    def _tick(self):
        v = self.params.values
        now = time.monotonic()
        if self.stage == "waiting" and now - self._t_stage > v["measurement_timeout"]:
            self.get_logger().error(
                f"no platform_position within {v['measurement_timeout']:g} s: is the "
                "simulator (or robot) running and connected?"
            )
            self.exit_code = 1
            return self._finish()
        if self.stage == "settling" and now - self._t_stage >= v["settle_time"]:
            self.stage, self._t0, self._t_last = "running", now, now
        if self.stage == "running":
            self.phase += (now - self._t_last) / v["period"]
            self._t_last = now
            if v["cycles"] and self.phase >= v["cycles"]:
                return self._finish()
            self._report_cycles(int(self.phase))
        if self.stage == "done":
            return
        self.target = self._setpoint(self.phase)
        self._target_cycle = int(self.phase)
        stamp = self.get_clock().now().to_msg()
        key = stamp.sec * 1_000_000_000 + stamp.nanosec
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

    def _on_measurement(self, msg, info):
        self.skips.update(info)
        v = self.params.values
        frame = msg.header.frame_id
        if not node_common.frame_ok(frame, v["frame_id"]):
            return self.report.reject(
                "rejected", lambda: f"measurement in frame {frame!r}, expected {v['frame_id']!r}"
            )
        try:
            measured = messages.point_array(msg.point)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"measurement: {exc}")
        if self.stage == "waiting":
            self.stage, self._t_stage = "settling", time.monotonic()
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
        st = msg.header.stamp
        paired = self._sent.get(st.sec * 1_000_000_000 + st.nanosec)
        latency = None
        if paired is None:
            self.counts["unpaired"] += 1
        else:
            latency = node_common.stamp_s(self.get_clock().now().to_msg()) - node_common.stamp_s(st)
        self.log.add(time.monotonic() - self._t0, self._target_cycle, self.target, measured, paired, latency)
        out = Vector3Stamped()
        out.header.stamp = st  # the measurement's stamp: pairs each error with its platform_position
        out.header.frame_id = v["frame_id"]
        out.vector.x, out.vector.y, out.vector.z = (float(e) for e in err)
        self.pub_error.publish(out)

    def _on_pose(self, msg, info=None):
        """platform_pose on a pose path: orientation error vs the latest and the stamp-paired setpoint."""
        if self.stage != "running" or not self._pose_path():
            return
        if not node_common.frame_ok(msg.header.frame_id, self.params.values["frame_id"]):
            return self.report.reject("rejected", lambda: f"platform_pose in frame {msg.header.frame_id!r}")
        try:
            _, R = pose_target(msg.pose)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"platform_pose: {exc}")
        st = msg.header.stamp
        paired = self._sent_rot.get(st.sec * 1_000_000_000 + st.nanosec)
        self.orientation_log.add(
            time.monotonic() - self._t0, self._target_cycle, self.target_rotation, R, paired
        )

    def _report_cycles(self, completed: int):
        if completed <= self._cycles_reported:
            return
        self._cycles_reported = completed
        s = self.log.summary()
        just = [c for c in s["cycles"] if c["cycle"] == completed - 1]
        if just:
            c = just[0]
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
        s = self.log.summary() if s is None else s
        self.counts["skipped"] = self.skips.skipped
        values = {
            "samples": s["samples"],
            "paired": s["paired"],
            "setpoints": self.setpoints,
            "cycles_completed": self._cycles_reported if completed is None else completed,
            "rejected_measurements": self.counts["rejected"],
            **self.counts,
        }
        for key in ("rms_m", "max_m", "model_rms_m", "model_max_m"):
            if key in s:
                values[key.replace("_m", "_mm")] = s[key] * 1e3
        for key in ("latency_ms_p50", "latency_ms_p99"):
            if key in s:
                values[key] = s[key]
        level, message = "ok", self.stage
        if self.stage == "running" and not s["samples"] and time.monotonic() - self._t0 > 1.0:
            level, message = "warn", "running: no samples (no platform_position within measurement_gate)"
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

    def close(self) -> int:
        """After spinning stopped (end of run, Ctrl-C, SIGTERM): summary line, CSV and PNG. Exit code."""
        if self._closed:
            return self.exit_code
        self._closed = True
        v = self.params.values
        interrupted = self.stage != "done"
        if interrupted:
            self.stage = "done"
            self._report_cycles(int(self.phase))
        s = self.log.summary()
        s.update(
            shape=v["shape"],
            size_m=v["size"],
            period_s=v["period"],
            rate_hz=v["rate_hz"],
            cycles_requested=v["cycles"],
            cycles_completed=int(self.phase),
            setpoints=self.setpoints,
            interrupted=interrupted,
        )
        if self._pose_path(v):
            s.update(self.orientation_log.summary(), tilt_deg=v["tilt_deg"])
        log = self.get_logger()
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
        try:
            if v["output_csv"] and len(self.log):
                s["csv"] = str(self.log.write_csv(v["output_csv"]))
            if v["output_plot"] and len(self.log):
                s["plot"] = str(
                    self.log.write_plot(
                        v["output_plot"],
                        f"{v['shape']} {v['size'] * 1e3:g} mm, {v['period']:g} s, {v['rate_hz']:g} Hz",
                    )
                )
        except OSError as exc:
            log.error(f"cannot write outputs: {exc}")
            self.exit_code = 1
        if self.recorder is not None:
            log.info(f"recorded {sum(self.recorder.close().values())} messages to {self.recorder.path}")
            s["bag"] = str(self.recorder.path)
        log.info("summary " + json.dumps({k: s[k] for k in s if k != "cycles"}))
        self.summary = s
        return self.exit_code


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

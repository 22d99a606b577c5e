"""inverse_node: platform targets (m, base frame) -> the robot's tendon tensions (N, one per tendon).

Subscribes ``target`` (geometry_msgs/Point), ``target_stamped`` (geometry_msgs/PointStamped),
``target_pose`` (geometry_msgs/PoseStamped: position + orientation, met by the physics modes; mode ``ann``
maps the position only, counted ``orientation_ignored``; a non-finite or zero-norm quaternion is refused,
counted ``bad_orientation``, others are normalised) and, with ``feedback_enabled``, ``platform_position``
(PointStamped) and ``platform_pose`` (PoseStamped, the orientation correction of pose targets); publishes
``tensions``
(std_msgs/Float64MultiArray, layout [leg, tendon]), ``tension_state`` (sensor_msgs/JointState,
effort = tensions, header stamp = the stamp of the target the command answers: its age) and
``/diagnostics``. The inverse itself is ``pcr_core.inverse_modes.InverseSolver``; this node adds the
safety layer (bounds, slew limit, command timeout), the loop's correction of the targets
(``pcr_core.loop_correction.LoopCorrection``: integral correction, feed-forward) and the bookkeeping.
Operator services ``~/release``, ``~/reset_correction`` (std_srvs/Trigger), ``~/enable`` (std_srvs/SetBool);
``measured_tensions`` is compared with the commands after start-up (``pcr_ros.tension_monitor``).
Contract: msgs_doc/README.md.
"""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from pcr_core.inverse_modes import INVERSE_MODES, InverseSolver, Unreachable
from pcr_core.loop_correction import CorrectionSettings, LoopCorrection, Step
from pcr_ros import messages, node_common
from pcr_ros.params import Param, Validator
from pcr_ros.pose_tracking import pose_target
from pcr_ros.robot_source import (
    command_bounds,
    load_model,
    load_workspace,
    no_model_reason,
    node_inverse_model,
    overridden,
    pose_refusal,
)
from pcr_ros.runtime import StartupError, run_nodes, startup_values
from pcr_ros.safety import AwakeClock, Silence, TensionGuard
from pcr_ros.tension_monitor import OperatorGate, TensionMonitor, beyond

PARAMS = (
    Param("model_path", "", "inverse model file (.npz or its directory); '' = the shipped default model"),
    Param(
        "mode",
        "ann",
        "ann: ANN prediction; ann+refine: robot.inverse (physics consistent) started from "
        "the ANN guess (from the previous answer while the target moves less than 2 mm); physics: "
        "robot.inverse warm-started from the previous answer",
        choices=INVERSE_MODES,
    ),
    Param(
        "robot",
        "",
        "robot for the physics modes: '' = the robot the model was trained for, a preset "
        "(accurate, paper) or a YAML/JSON config file",
        read_only=True,
    ),
    node_common.frame_param(
        "base frame of targets and measurements; stamped messages in another non-empty frame are rejected"
    ),
    Param(
        "tension_min",
        0.0,
        "lowest tension ever published, N (within the robot's bounds)",
        range=(0.0, 1000.0),
    ),
    Param(
        "tension_max",
        20.0,
        "highest tension ever published, N (within the robot's bounds)",
        range=(0.0, 1000.0),
    ),
    Param(
        "max_slew_rate",
        200.0,
        "largest tension change rate, N/s (0 = no limit): one published step is at "
        "most max_slew_rate / hold_rate_hz, whatever the pause before it, and the rest is ramped at "
        "hold_rate_hz; the first command is limited from the measured_tensions (else tension_min, see "
        "startup_wait)",
        range=(0.0, 1.0e6),
    ),
    Param(
        "max_target_distance",
        0.2,
        "targets farther than this from the robot's rest position are rejected as invalid, m",
        range=(0.0, 10.0),
    ),
    Param(
        "max_solve_time",
        0.1,
        "physics modes: time budget of one inverse solve, s; a target not solved "
        "within it is unreachable (counted in timed_out)",
        range=(0.001, 10.0),
    ),
    Param(
        "command_timeout",
        0.5,
        "no valid target for this long -> timeout_action, s (0 = off)",
        range=(0.0, 3600.0),
    ),
    Param(
        "timeout_action",
        "hold",
        "hold: keep publishing the last tensions at hold_rate_hz; release: ramp "
        "every tension to tension_min at the slew limit",
        choices=("hold", "release"),
    ),
    Param(
        "hold_rate_hz",
        50.0,
        "rate of the slew ramp and of re-publication while timed out, Hz",
        range=(1.0, 1000.0),
        read_only=True,
    ),
    Param("feedback_enabled", False, "integral correction from the measured platform_position"),
    Param(
        "position_from_pose",
        False,
        "feedback: the position of platform_pose is a position measurement too (a motion-capture "
        "driver publishes PoseStamped only; launch/hardware.launch.py sets it); false: from "
        "platform_position only",
    ),
    Param(
        "integral_gain",
        20.0,
        "integral gain of the correction, 1/s (the step per measurement is capped at "
        "0.5 x the error, which keeps the loop stable at any measurement rate)",
        range=(0.0, 100.0),
    ),
    Param("integral_limit", 0.01, "anti-windup: largest correction per axis, m", range=(0.0, 0.1)),
    Param(
        "feedback_timeout",
        0.5,
        "the integrator runs only while the last target and the previous "
        "measurement are younger than this, s",
        range=(0.01, 10.0),
    ),
    Param(
        "measurement_gate",
        0.02,
        "measurements farther than this from the target are outliers (not integrated, counted), m",
        range=(1e-4, 1.0),
    ),
    Param(
        "orientation_integral_limit",
        0.05,
        "pose targets: anti-windup of the orientation correction "
        "(integrated from platform_pose like the position's), largest rotation-vector component, rad",
        range=(0.0, 0.5),
    ),
    Param(
        "feedforward_time",
        0.0,
        "velocity feed-forward: the target is led by this time along its own "
        "velocity (finite difference of consecutive targets), s; set it to the loop's lag (actuator time "
        "constant + transport) to cancel the lag on moving targets (0 = off)",
        range=(0.0, 1.0),
    ),
    Param(
        "startup_wait",
        1.0,
        "at start-up the slew ramp starts from the actuator's measured_tensions if they arrive "
        "within this time, s (commands wait for them); otherwise from tension_min, with a warning "
        "(0 = do not wait)",
        range=(0.0, 60.0),
        read_only=True,
    ),
    Param(
        "measured_tension_margin",
        1.0,
        "a measured_tensions value outside [tension_min - margin, tension_max + margin] is "
        "counted (measured_out_of_bounds) and raises a WARN, N",
        range=(0.0, 1000.0),
    ),
    node_common.qos_depth_param(),
    node_common.diagnostics_param(),
    node_common.cpu_latency_param(),
)
TITLE = "inverse_node: geometry_msgs/Point targets -> tendon tensions (std_msgs/Float64MultiArray)"
#: Stamped targets win: while target_stamped messages arrive (the last within this time, s), plain
#: ``target`` messages are ignored (trajectory_node publishes each setpoint on both).
STAMPED_PRIORITY_S = 0.5
#: Saturation warning: more than this fraction of one second's commands clipped by the bounds.
CLIP_WARN_FRACTION = 0.1

COUNTS = (
    "received",
    "published",
    "rejected",
    "unreachable",
    "timed_out",
    "failed",
    "unstamped_ignored",
    "clipped",
    "slew_limited",
    "held",
    "timeouts",
    "skipped",
    "measurements",
    "path_measurements",
    "outliers",
    "bad_orientation",
    "orientation_ignored",
    "measured_tensions",
    "publisher_conflicts",
    "integral_frozen",
    "correction_backoff",
    "stalls",
)
#: Operator services and the measured-tension monitor (``_make_services``, ``_make_tension_monitor``).
OPERATOR_COUNTS = (
    "releases",
    "correction_resets",
    "enables",
    "disables",
    "refused_disabled",
    "measured_samples",
    "measured_rejected",
    "measured_out_of_bounds",
)


class InverseNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "inverse_node", **kwargs):
        super().__init__(node_name, **kwargs)
        # the phases, in sequence (the managed node, pcr_ros.inverse_lifecycle_node, runs them as
        # lifecycle transitions)
        self._configure(self._declare())
        self._activate()

    # ------------------------------------------------------------------------ phases
    def _declare(self) -> dict:
        """Declare PARAMS; their start-up values (StartupError with the reason if one is invalid)."""
        return startup_values(self, PARAMS)

    def _configure(self, v: dict) -> None:
        """Configure: model, robot, workspace, the solver warmed up in every mode (every kernel path a
        message or a parameter switch can take), the safety guard, parameter validation and the counts.
        StartupError with the reason if the model or the robot is unusable. Publishes nothing."""
        try:
            # the model (None: no ANN for this robot) and the robot; all tension messages sized from it
            self.model, self.robot, no_ann = node_inverse_model(v["model_path"], v["robot"])
            self.layout = messages.TensionLayout.of(self.robot)
            if self.model is None and not overridden(self, "mode"):  # an explicit ann is refused (_check)
                v["mode"] = "physics"
                self.set_parameters([Parameter("mode", value="physics")])
            self._pending_model = None
            reason = self._check(v)
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        if reason:
            raise StartupError(reason)
        if no_ann:
            self.get_logger().info(no_ann)
        # every mode is reachable by a parameter switch: its workspace and kernels are loaded now
        self.workspace = load_workspace(self.robot, self.get_logger())
        self.solver = self._make_solver(v, INVERSE_MODES)
        now = time.monotonic()
        self.guard = TensionGuard(
            *command_bounds(self.robot, v["tension_min"], v["tension_max"]),
            v["max_slew_rate"],
            now,
            max_interval=1.0 / v["hold_rate_hz"],
        )
        self._rest = np.asarray(self.robot.rest_position, float).tolist()  # m
        self._no_pose = pose_refusal(self.robot)  # '' if the robot takes pose targets
        self.params = Validator(self, PARAMS, v, cross_check=self._check, apply=self._apply)
        node_common.CPU_LATENCY.request(v["cpu_dma_latency_us"], self.get_logger())
        self.counts = dict.fromkeys(COUNTS, 0)
        self.report = node_common.Reporter(self, self.counts)
        self.compute = node_common.Window()
        self.ages = node_common.Window()
        self.skips = {k: node_common.SkipCounter() for k in ("target", "target_stamped", "target_pose")}
        # integral correction, orientation correction and feed-forward (times: time.monotonic, s)
        self.control = LoopCorrection(CorrectionSettings.pick(v))

    def _activate(self) -> None:
        """Activate: the command state from scratch (the start-up wait for measured_tensions included),
        then publishers, subscriptions and timers: from here on targets are answered."""
        v = self.params.values
        now = time.monotonic()
        self.last_target = None  # uncorrected, m
        self.goal = None  # command the node is heading to (bounded answer), N
        self.command = None  # last published command, N
        self.goal_stamp = None  # stamp of the target that produced the goal
        self.t_target = None  # monotonic time of the last valid target
        self.timed_out = False
        # the timeouts are judged on the time the node was awake to hear its inputs (ticked by _tick)
        self._awake = AwakeClock(1.0 / v["hold_rate_hz"], (v["command_timeout"], STAMPED_PRIORITY_S))
        self._target_silence = Silence(self._awake)  # since the last valid target
        self._stamped_silence = Silence(self._awake)  # since the last accepted target_stamped / target_pose
        # start-up: commands wait (until this awake time) for measured_tensions to start the ramp from
        self._startup_deadline = self._awake.read(now) + v["startup_wait"]
        self._start = "waiting for measured_tensions"  # where the slew ramp started (/diagnostics)
        self._refusals_seen = 0  # refusal counts at the previous /diagnostics (the level's window)
        self._conflicts = ""  # other publishers found on our topics at the last check
        self._clip_window = [now, 0, 0]  # start, commands, clipped
        self._diagnostics_due = False  # a parameter switch changed the timeout state: report at the tick
        qin, qout = node_common.input_qos(v["qos_depth"]), node_common.output_qos(v["qos_depth"])
        self.pub = node_common.publisher(self, Float64MultiArray, "tensions", qout)
        self.pub_state = node_common.publisher(self, JointState, "tension_state", qout)
        self._wire_tensions, self._wire_state = (
            messages.tension_wire(self.layout),
            messages.tension_state_wire(v["frame_id"], self.layout),
        )
        self.pub_diag = node_common.publisher(
            self, DiagnosticArray, "/diagnostics", node_common.DIAGNOSTICS_DEPTH
        )
        depth = v["qos_depth"]  # targets: reliable (a one-shot target is never lost), see CommandInput
        self._inputs = [
            node_common.CommandInput(self, Point, "target", self._on_point, depth),
            node_common.CommandInput(self, PointStamped, "target_stamped", self._on_stamped, depth),
            node_common.CommandInput(self, PoseStamped, "target_pose", self._on_pose, depth),
        ]
        for target_input in self._inputs:  # best-effort publishers already there are heard at once
            target_input.refresh()
        self._measured_sub = node_common.subscription(
            self, JointState, "measured_tensions", self._on_measured_tensions, qin
        )
        self._feedback_subs = []
        self._listen_to_measurements(v["feedback_enabled"])
        self.create_timer(1.0 / v["hold_rate_hz"], self._tick)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.get_logger().info(
            f"ready: mode {v['mode']}, model {self.model.path if self.model else 'none'}, tensions in "
            f"[{v['tension_min']:g}, {v['tension_max']:g}] N, slew {v['max_slew_rate']:g} N/s, "
            f"command timeout {v['command_timeout']:g} s ({v['timeout_action']}), "
            f"feedback {'on' if v['feedback_enabled'] else 'off'}"
        )
        self._make_services()  # last: they act on the command state above
        self._make_tension_monitor()

    def _deactivate(self) -> None:
        """Deactivate (managed node): ramp every tension to tension_min at the slew limit, one step per
        1 / hold_rate_hz, each timed at its publication like every other step; nothing to do if no
        command was published. The caller then destroys what _activate made (no more publications)."""
        if self.command is None:
            return
        v = self.params.values
        self.last_target = None  # the ramp's steps answer no target: they carry their own stamps
        self.goal = self.guard.lo.copy()
        period = 1.0 / v["hold_rate_hz"]
        while not np.array_equal(self.command, self.goal) and self.context.ok():
            time.sleep(period)
            self._step(v)
        self.get_logger().info(f"released: every tension at tension_min {v['tension_min']:g} N")
        self._diagnostics()

    def _cleanup(self) -> None:
        """Cleanup (managed node): free what _configure made (model, robot, workspace, solver, guard,
        correction) and stop validating parameters against them."""
        self.remove_on_set_parameters_callback(self.params)
        self.params = None
        self.model = self.robot = self.workspace = self.solver = self._pending_model = None
        self.guard = self.control = None

    def _listen_to_measurements(self, on: bool) -> None:
        """platform_position / platform_pose are subscribed only while feedback_enabled (a measurement
        nobody integrates would still wake the executor at the measurement rate)."""
        if on and not self._feedback_subs:
            qin = node_common.input_qos(self.get_parameter("qos_depth").value)
            self._feedback_subs = [
                node_common.subscription(self, PointStamped, "platform_position", self._on_measurement, qin),
                node_common.subscription(
                    self, PointStamped, "platform_position_sampled", self._on_sampled, qin
                ),
                node_common.subscription(self, PoseStamped, "platform_pose", self._on_pose_measurement, qin),
            ]
        elif not on:
            for sub in self._feedback_subs:
                self.destroy_subscription(sub)
            self._feedback_subs = []

    # ------------------------------------------------------------------------ parameters
    def _make_solver(self, v: dict, modes=None) -> InverseSolver:
        """The solver of ``v``'s mode, warmed up (``modes``: also warm these, at start-up)."""
        solver = InverseSolver(v["mode"], self.model, self.robot, self.workspace, v["max_solve_time"])
        if self.model is None:  # physics only, warmed inside the robot's workspace (a mean of its points)
            modes = None if modes is None else ("physics",)
            solver.warm_up(self.workspace.points.mean(axis=0), modes)
            return solver
        lo, hi = self.model.domain.lo, self.model.domain.hi
        solver.warm_up(0.5 * (lo + hi), modes)  # no first-message stall, whatever the input path
        return solver

    def _check(self, v: dict) -> str | None:
        try:
            command_bounds(self.robot, v["tension_min"], v["tension_max"])
        except ValueError as exc:
            return str(exc)
        current = getattr(self, "params", None)
        model = self.model
        if current is not None and v["model_path"] != current.values["model_path"]:
            model = load_model(v["model_path"])  # ValueError -> rejected with its reason
            model.check_robot(self.robot)
            self._pending_model = model
        if model is None:  # no ANN for this robot
            return no_model_reason(v["mode"], v["robot"]) or None
        return None

    def _apply(self, v: dict, changed: set) -> None:
        if "model_path" in changed and self._pending_model is not None:
            self.model, self._pending_model = self._pending_model, None
        if changed & {"mode", "model_path", "max_solve_time"}:
            self.solver = self._make_solver(v)
        bounds = command_bounds(self.robot, v["tension_min"], v["tension_max"])
        self.guard.configure(*bounds, v["max_slew_rate"])
        if "feedback_enabled" in changed:
            self._listen_to_measurements(v["feedback_enabled"])
        if "command_timeout" in changed and getattr(self, "_awake", None) is not None:
            self._awake.judge(v["command_timeout"], STAMPED_PRIORITY_S)
        self.control.configure(CorrectionSettings.pick(v))  # resets on feedback / gain, re-clamps limits
        bounds = bool(changed & {"tension_min", "tension_max"})
        if bounds or changed & {"mode", "model_path"}:
            self.control.reset()
        if self.timed_out and changed & {"command_timeout", "timeout_action"}:
            self._timeout_switched(v, changed)
        if bounds and self.command is not None:
            # the held command obeys the new bounds at once (bounds win over the slew limit)
            self.goal = self.guard.clip(self.goal)
            if self.timed_out and v["timeout_action"] == "release":
                self.goal = self.guard.lo.copy()
            self._send(self.guard.clip(self.command), v)

    def _timeout_switched(self, v: dict, changed: set) -> None:
        """A timeout parameter switched while timed out (the timeout state follows the parameters, so a
        later timeout is detected, counted and logged again). ``command_timeout`` 0 (off) or longer than
        the silence so far: the timeout is over. ``timeout_action`` ``hold``: the command stays where it
        is (a release under way stops there; holding never re-tensions); ``release``: the next tick
        starts releasing. Either end holds the current command until the next valid target (the
        integrator starts over: the held command answers no current target)."""
        silence = self._target_silence.seconds(time.monotonic())
        timeout = v["command_timeout"]
        here = (self.goal if self.command is None else self.command).copy()  # the current command
        if "command_timeout" in changed and (timeout <= 0 or silence <= timeout):
            self.timed_out = False
            self.goal = here
            self.control.reset()
            self.get_logger().info(
                f"command timeout over: command_timeout now {timeout:g} s "
                f"({'off' if timeout <= 0 else f'no target for {silence:.3g} s'}); holding the current "
                "tensions until the next target"
            )
        elif "timeout_action" in changed:
            # one severity per call site (rclpy refuses a second one at the same line)
            if v["timeout_action"] == "hold":
                self.goal = here
                self.get_logger().info(
                    "command timeout: timeout_action now hold: holding the current tensions"
                )
            else:
                self.get_logger().warning(
                    "command timeout: timeout_action now release: releasing to tension_min"
                )
        self._diagnostics_due = True

    # -------------------------------------------------------------------------- targets
    def _on_point(self, msg, info):
        self.skips["target"].update(info)
        if self._stamped_silence.seconds(time.monotonic()) < STAMPED_PRIORITY_S:
            self.counts["unstamped_ignored"] += 1  # the same setpoints arrive stamped
            return
        self._handle(msg, None)

    def _on_stamped(self, msg, info):
        self.skips["target_stamped"].update(info)
        if self._frame_refused(msg.header.frame_id):
            return
        self._handle(msg.point, msg.header.stamp, stamped=True)

    def _frame_refused(self, frame: str) -> bool:
        """A stamped target in another non-empty frame: counted and refused (no TF look-up here)."""
        if node_common.frame_ok(frame, self.params.values["frame_id"]):
            return False
        self.counts["received"] += 1
        self.report.reject(
            "rejected",
            lambda: (
                f"target in frame {frame!r}, expected {self.params.values['frame_id']!r} (no TF lookup here)"
            ),
        )
        return True

    def _on_pose(self, msg, info=None):
        """A pose target: position + orientation (the physics modes meet both; the ANN the position).
        A non-finite position is ``rejected`` (in ``_handle``), a bad quaternion ``bad_orientation``."""
        self.skips["target_pose"].update(info)
        if self._frame_refused(msg.header.frame_id):
            return
        p = msg.pose.position
        if math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z):
            try:
                _, R = pose_target(msg.pose)
            except messages.BadMessage as exc:
                self.counts["received"] += 1
                return self.report.reject("bad_orientation", f"target_pose: {exc}")
            if self.params.values["mode"] == "ann":
                self.counts["orientation_ignored"] += 1  # the ANN maps positions only
                R = None
            elif self._no_pose:  # too few tensions for a pose: refused, nothing changes
                self.counts["received"] += 1
                return self.report.reject("rejected", f"target_pose: {self._no_pose}")
        else:
            R = None  # refused as "rejected" by _handle's position check, before any use of R
        self._handle(p, msg.header.stamp, R, stamped=True)

    def _on_measured_tensions(self, msg, info=None):
        """The actuator's applied tensions (load cells / motor driver, N): at start-up the slew ramp
        starts from them (a restarted node never steps the plant); ignored once started."""
        if self._startup_deadline is None:
            return
        self.counts["measured_tensions"] += 1
        try:
            t = messages.joint_state_tensions(msg, self.layout)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"measured_tensions: {exc}")
        self.guard.start_from(t, time.monotonic())
        self._startup_deadline = None
        self._start = "measured_tensions"
        self.get_logger().info(
            f"starting the slew ramp from the measured tensions {np.round(t, 3).tolist()} N"
        )
        if self.goal is not None:
            self._step(self.params.values)

    def _handle(self, point, stamp, orientation=None, stamped=False):
        t0 = time.perf_counter()
        now = time.monotonic()
        self.counts["received"] += 1
        if not self.gate.enabled:
            return self._refuse_disabled()
        try:
            target = messages.point_array(point)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"target: {exc}")
        v = self.params.values
        dist = math.dist(target.tolist(), self._rest)
        if dist > v["max_target_distance"]:
            return self.report.reject(
                "rejected",
                lambda: (
                    f"target {np.round(target, 4).tolist()} m is {dist:.3g} m from the rest position "
                    f"(max_target_distance {v['max_target_distance']:g} m)"
                ),
            )
        if stamped:  # stamped targets win over plain ones: only accepted messages count
            self._stamped_silence.heard(now)
        feedback = v["feedback_enabled"]
        t_lead = node_common.stamp_s(stamp) if stamp is not None else now  # the feed-forward's clock
        sent = self.control.correct(target, t_lead, stamp is not None, orientation)
        try:
            answer = self.solver.solve(sent.target, orientation=sent.orientation, fallback=sent.fallback)
        except Unreachable as exc:
            if not exc.timed_out and self.control.unreachable():  # back-calculation: corrections halved
                self.counts["correction_backoff"] += 1
            self.compute.add(time.perf_counter() - t0)  # refused solves take time too
            return self.report.reject(
                "timed_out" if exc.timed_out else "unreachable", f"target: {exc.reason}"
            )
        except Exception as exc:  # a solver failure must not take the node down
            self.compute.add(time.perf_counter() - t0)
            return self.report.reject("failed", f"target: {type(exc).__name__}: {exc}")
        tensions = answer.tensions
        # a sum of n values is finite iff every value is (an overflow would refuse, never pass)
        if tensions.shape != (self.layout.n,) or not math.isfinite(sum(tensions.tolist())):
            return self.report.reject("failed", "target: inverse returned a non-finite command")
        if self.timed_out:
            self.timed_out = False
            self.get_logger().info("command timeout over: tracking targets again")
            self._diagnostics()
        self.last_target, self.t_target = target, now
        self._target_silence.heard(now)
        if stamp is None and (feedback or self.pub_state.get_subscription_count()):
            stamp = self.get_clock().now().to_msg()  # a plain Point's answer: its receive time
        self.goal_stamp = stamp  # None: a plain Point nobody pairs (stamped in _send if that changes)
        key = None if stamp is None else (stamp.sec, stamp.nanosec)  # measurements carry it back
        self.control.answered(
            target, key, orientation, stamp_s=None if stamp is None else stamp.sec + 1e-9 * stamp.nanosec
        )
        self.goal = self.guard.clip(tensions)
        self._count_clipped(not (self.goal == tensions).all(), now)
        self._step(v)
        self.compute.add(time.perf_counter() - t0)

    def _count_clipped(self, clipped: bool, now: float) -> None:
        w = self._clip_window
        if now - w[0] >= 1.0:
            if w[1] and w[2] > CLIP_WARN_FRACTION * w[1]:
                self.report.warn(
                    "clipped",
                    f"{w[2]} of the last {w[1]} commands were clipped to "
                    f"[tension_min, tension_max] = [{self.guard.lo[0]:g}, {self.guard.hi[0]:g}] N",
                )
            w[:] = [now, 0, 0]
        w[1] += 1
        w[2] += int(clipped)
        self.counts["clipped"] += int(clipped)

    # -------------------------------------------------------------------- command output
    def _step(self, v: dict) -> None:
        """One slew-limited step from the published command towards the goal, published. The clock is
        read here, just before the publication (after any solve or diagnostics of the same callback),
        and the previous publication's after it was written (``_send``): the step is bounded by the
        time between the two publications. While the start-up waits for measured_tensions nothing is
        published (the goal waits)."""
        if self._startup_deadline is not None:
            return
        now = time.monotonic()
        safe, limited = self.guard.limit(self.goal, now)
        self.counts["slew_limited"] += int(limited)
        self._send(safe, v)

    def _send(self, command: np.ndarray, v: dict) -> None:
        """Publish ``command`` on the topics someone listens to (both are volatile: a message without
        a matched subscriber reaches nobody, so it is not built) and make it the slew limit's start,
        timed *after* the publications: the next step (timed before its own) is then bounded by less
        than the time between the two writes, whatever delays the process between a clock read and
        its write."""
        self.command = command
        values = command.tolist()
        self.monitor.command(self.get_clock().now().nanoseconds * 1e-9, command)  # its time: before the write
        if self.pub.get_subscription_count():
            self.pub.publish(self._wire_tensions.encode(values))
        if self.pub_state.get_subscription_count():
            # the target's stamp only on its answer (also when held); a step of the slew ramp or of the
            # release is no target's answer: it carries its own time, so it never pairs with a setpoint
            answer = (
                self.last_target is not None
                and (command == self.goal).all()
                and not (self.timed_out and v["timeout_action"] == "release")
                and not self._held_off()
            )
            if answer and self.goal_stamp is None:  # a plain Point answered before anyone listened
                self.goal_stamp = self.get_clock().now().to_msg()
            stamp = self.goal_stamp if answer else self.get_clock().now().to_msg()
            self.pub_state.publish(self._wire_state.encode(values, stamp, v["frame_id"]))
            self.ages.add(self.get_clock().now().nanoseconds * 1e-9 - node_common.stamp_s(stamp))
        self.guard.commit(command, time.monotonic())
        self.counts["published"] += 1

    def _tick(self):
        """hold_rate_hz: start-up, command timeout, the slew ramp towards the goal, re-publication while
        timed out."""
        v = self.params.values
        now = time.monotonic()
        node_common.tick_awake(self._awake, now, self.report, "command_timeout")
        if self._diagnostics_due:  # (after the switch: the parameters are the new ones now)
            self._diagnostics_due = False
            self._diagnostics()
        if self._startup_deadline is not None:
            if self._awake.read(now) < self._startup_deadline:
                return
            self._startup_deadline = None
            self._start = "tension_min (no measured_tensions)"
            self.get_logger().warning(
                f"no measured_tensions within startup_wait {v['startup_wait']:g} s: the slew ramp starts "
                f"from tension_min {v['tension_min']:g} N, so the first step is unbounded relative to "
                "the actuator's actual tensions"
            )
        if self._measured_sub is not None:  # started: the actuator's tensions are not needed any more
            self.destroy_subscription(self._measured_sub)
            self._measured_sub = None
        if self.goal is None:
            return
        if not self.timed_out and self._target_silence.exceeds(v["command_timeout"], now):
            silence = self._target_silence.seconds(now)
            self.timed_out = True
            self.counts["timeouts"] += 1
            hold = v["timeout_action"] == "hold"
            # holding is the contract of a one-shot target: INFO; a release drops the load: WARN (one
            # severity per call site: rclpy refuses a second one at the same line)
            what = (
                f"command timeout: no valid target for {silence:.3g} s (command_timeout "
                f"{v['command_timeout']:g} s): "
            )
            if hold:
                self.get_logger().info(what + "holding the last tensions")
            else:
                self.get_logger().warning(what + "releasing to tension_min")
            self._diagnostics()
        if self._held_off() or (self.timed_out and v["timeout_action"] == "release"):
            self.goal = self.guard.lo.copy()
        if self.command is None or not np.array_equal(self.command, self.goal):
            self._step(v)
        elif self.timed_out:
            self.counts["held"] += 1
            self._send(self.command, v)

    # --------------------------------------------------------------------- measurements
    def _on_measurement(self, msg, info):
        v = self.params.values
        if not v["feedback_enabled"]:
            return
        self.counts["measurements"] += 1
        measured = node_common.framed_point(msg, v["frame_id"], self.report, "measurement")
        if measured is None:
            return
        # paired by stamp with the target it answers (its stamp travelled target -> tension_state ->
        # simulator); an unknown stamp (another clock, no stamp) is compared with the latest target
        st = msg.header.stamp
        step = self.control.measure(
            measured,
            (st.sec, st.nanosec),
            time.monotonic(),
            timed_out=self.timed_out or self._held_off(),
            settled=np.array_equal(self.command, self.goal),
        )
        self._count_step(step, measured, v)

    def _count_step(self, step: Step, measured: np.ndarray, v: dict) -> None:
        """What a position measurement did, counted: an outlier refused (one throttled line), a step
        frozen while slew-limited (the plant is not getting the answer yet)."""
        if step is Step.OUTLIER:
            return self.report.reject(
                "outliers",
                lambda: (
                    f"measurement {np.round(measured, 4).tolist()} m is more than measurement_gate "
                    f"{v['measurement_gate']:g} m from the target: not integrated"
                ),
            )
        if step is Step.FROZEN:
            self.counts["integral_frozen"] += 1

    def _on_sampled(self, msg, info=None):
        """platform_position_sampled (feedback_enabled): the measured position stamped with the instant it
        shows on the targets' clock, integrated against the path (``LoopCorrection.measure_sampled``);
        while these arrive, platform_position is not integrated."""
        v = self.params.values
        if not v["feedback_enabled"]:
            return
        self.counts["path_measurements"] += 1
        measured = node_common.framed_point(msg, v["frame_id"], self.report, "platform_position_sampled")
        if measured is None:
            return
        st = msg.header.stamp
        step = self.control.measure_sampled(
            measured,
            st.sec + 1e-9 * st.nanosec,
            time.monotonic(),
            timed_out=self.timed_out or self._held_off(),
            settled=np.array_equal(self.command, self.goal),
        )
        self._count_step(step, measured, v)

    def _on_pose_measurement(self, msg, info=None):
        """Orientation correction of pose targets (feedback_enabled), from platform_pose: the position's
        law on the rotation error log(R_target R_measured^T) (rotation vector, base frame). With
        position_from_pose its position is also a measurement for the position law (_on_measurement)."""
        v = self.params.values
        if v["position_from_pose"]:  # a motion-capture pose: its position feeds the position law
            self._on_measurement(PointStamped(header=msg.header, point=msg.pose.position), info)
            if not node_common.frame_ok(msg.header.frame_id, v["frame_id"]):
                return  # refused once, counted there
        if not v["feedback_enabled"] or self.control.last_rotation is None:
            return
        if not node_common.frame_ok(msg.header.frame_id, v["frame_id"]):
            return self.report.reject("rejected", lambda: f"platform_pose in frame {msg.header.frame_id!r}")
        try:
            _, R = pose_target(msg.pose)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"platform_pose: {exc}")
        self.control.measure_orientation(
            R,
            time.monotonic(),
            timed_out=self.timed_out or self._held_off(),
            settled=np.array_equal(self.command, self.goal),
        )  # as the position's: one step per answered target, none while slew-limited

    # ---------------------------------------------------------------------- diagnostics
    def _check_publishers(self) -> str:
        """Other publishers on our topics (the ROS graph; Jazzy's message info has no publisher GID):
        more than one on a target topic, or anyone else on tensions / tension_state. '' if none.
        Also refreshes the target inputs' best-effort companions."""
        me = (self.get_name(), self.get_namespace())
        found = []
        for target_input in self._inputs:
            n = len(target_input.refresh())  # (and a best-effort companion while one publishes)
            if n > 1:
                found.append(f"{n} publishers on {target_input.topic_name}")
        for pub in (self.pub, self.pub_state):
            others = sorted(
                {
                    f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                    for i in self.get_publishers_info_by_topic(pub.topic_name)
                    if (i.node_name, i.node_namespace) != me
                }
            )
            if others:
                found.append(f"{', '.join(others)} also on {pub.topic_name}")
        return "; ".join(found)

    def _diagnostics(self):
        c = self.counts
        c["skipped"] = sum(s.skipped for s in self.skips.values())
        v = self.params.values
        self._conflicts = self._check_publishers()
        if self._conflicts:
            c["publisher_conflicts"] += 1
            self.report.warn(
                "publishers",
                f"{self._conflicts}: commands from several sources interleave (skipped is meaningless)",
            )
        refusals = c["rejected"] + c["unreachable"] + c["failed"] + c["timed_out"] + c["bad_orientation"]
        refused_now, self._refusals_seen = refusals > self._refusals_seen, refusals
        level, message = "ok", "running"
        if self.timed_out and v["timeout_action"] == "release":
            level, message = "warn", "command timeout (release)"
        elif self._conflicts:
            level, message = "warn", f"several publishers: {self._conflicts}"
        elif refused_now:
            level, message = "warn", "targets were refused in this window (see counts)"
        elif self.timed_out:
            message = "command timeout (hold): holding the last tensions"
        values = dict(c)
        n = len(self.compute)
        values.update(self.compute.take("compute_ms"))
        values.update(self.ages.take("command_age_ms"))
        values.update(
            mode=v["mode"],
            model=self.model.path if self.model else "none",
            messages_in_window=n,
            timed_out_now=self.timed_out,
            longest_stall_s=self._awake.longest_stall_s,
            tensions_subscribers=self.pub.get_subscription_count(),
            tension_state_subscribers=self.pub_state.get_subscription_count(),
            start=self._start,
            other_publishers=self._conflicts or "none",
            correction_mm=str(np.round(self.control.correction * 1e3, 3).tolist()),
            pose_targets=self._no_pose or "taken",
            orientation_correction_deg=str(
                np.round(np.degrees(self.control.rotation_correction), 4).tolist()
            ),
        )
        level, message = self._operator_diagnostics(values, level, message)
        node_common.publish_diagnostics(self, self.pub_diag, "inverse", level, message, values)

    # ------------------------------------------------ operator services and measured tensions
    def _make_services(self) -> None:
        """``~/release``, ``~/reset_correction`` (std_srvs/Trigger) and ``~/enable`` (std_srvs/SetBool)."""
        self.gate = OperatorGate()
        self.counts.update(dict.fromkeys(OPERATOR_COUNTS, 0))
        self._operator_services = [  # (not rclpy Node._services: the executor reads that list)
            self.create_service(Trigger, "~/release", self._srv_release),
            self.create_service(Trigger, "~/reset_correction", self._srv_reset_correction),
            self.create_service(SetBool, "~/enable", self._srv_enable),
        ]

    def _make_tension_monitor(self) -> None:
        """The measured-tension monitor (``pcr_ros.tension_monitor``) on its own ``measured_tensions``
        subscription, kept after start-up (the start-up one is dropped once started)."""
        self.monitor = TensionMonitor(self.layout.n)
        if self.command is not None:
            self.monitor.command(self.get_clock().now().nanoseconds * 1e-9, self.command)
        qin = node_common.input_qos(self.params.values["qos_depth"])
        self._monitor_sub = node_common.subscription(
            self, JointState, "measured_tensions", self._on_measured_monitor, qin
        )

    def _held_off(self) -> bool:
        """Disabled (``~/enable`` false) or released (``~/release``) and no target accepted since."""
        return self.gate.held_off(self.t_target)

    def _release_output(self) -> None:
        """The output ramps to tension_min at the slew limit (on the hold_rate_hz timer)."""
        if self.goal is not None:
            self.goal = self.guard.lo.copy()

    def _refuse_disabled(self) -> None:
        """A target while disabled: counted, nothing else changes."""
        self.report.reject(
            "refused_disabled", "target refused: inverse_node is disabled (~/enable false); output released"
        )

    def _operator_line(self, text: str, warn: bool = False) -> str:
        if warn:  # one severity per call site (rclpy refuses a call site that changes its severity)
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self._diagnostics()  # the action shows in /diagnostics at once
        return text

    def _srv_release(self, request, response):
        """Ramp every tension to tension_min at the slew limit; held there until the next accepted target."""
        self.counts["releases"] += 1
        self.gate.release(self.t_target)
        self._release_output()
        v = self.params.values
        response.success = True
        response.message = self._operator_line(
            f"~/release: ramping every tension to tension_min {v['tension_min']:g} N at the slew limit "
            f"{v['max_slew_rate']:g} N/s, held there until the next accepted target",
            warn=True,
        )
        return response

    def _srv_reset_correction(self, request, response):
        """Zero the loop's position and orientation corrections (``LoopCorrection.reset``)."""
        was_mm = np.round(self.control.correction * 1e3, 3).tolist()
        was_deg = np.round(np.degrees(self.control.rotation_correction), 4).tolist()
        self.control.reset()
        self.counts["correction_resets"] += 1
        response.success = True
        response.message = self._operator_line(
            f"~/reset_correction: loop correction reset to zero (was {was_mm} mm, {was_deg} deg)"
        )
        return response

    def _srv_enable(self, request, response):
        """False: refuse (and count) targets and release the output; true: resume with the next target."""
        on = bool(request.data)
        changed = self.gate.set_enabled(on, self.t_target)
        response.success = True
        if not changed:
            response.message = self._operator_line(
                f"~/enable {str(on).lower()}: already {'enabled' if on else 'disabled'}"
            )
            return response
        if on:
            self.counts["enables"] += 1
            text = "~/enable true: enabled; the output stays at tension_min until the next accepted target"
        else:
            self.counts["disables"] += 1
            self._release_output()
            text = (
                "~/enable false: disabled; targets are refused (refused_disabled) and every tension ramps "
                f"to tension_min {self.params.values['tension_min']:g} N at the slew limit"
            )
        response.message = self._operator_line(text, warn=not on)
        return response

    def _on_measured_monitor(self, msg, info=None):
        """A measured_tensions sample (N, stamped at its sample time) after start-up: compared with the
        commands, and checked against the bounds + measured_tension_margin."""
        if self._startup_deadline is not None:
            return  # starting: the start-up subscription takes it (no command to compare yet)
        try:
            t = messages.joint_state_tensions(msg, self.layout)
        except messages.BadMessage as exc:
            return self.report.reject("measured_rejected", f"measured_tensions: {exc}")
        self.counts["measured_samples"] += 1
        st = msg.header.stamp
        t_s = node_common.stamp_s(st) if st.sec or st.nanosec else self.get_clock().now().nanoseconds * 1e-9
        margin = self.params.values["measured_tension_margin"]
        out = beyond(t, self.guard.lo, self.guard.hi, margin)
        self.monitor.measure(t_s, t, out_of_bounds=bool(out.size))
        if out.size:
            self.counts["measured_out_of_bounds"] += 1
            lo, hi = self.guard.lo, self.guard.hi
            self.report.warn(
                "measured_out_of_bounds",
                lambda: (
                    "measured tensions beyond the bounds + measured_tension_margin "
                    f"{margin:g} N: "
                    + ", ".join(
                        f"{self.layout.names[i]}={t[i]:.4g} N not in [{lo[i] - margin:g}, {hi[i] + margin:g}]"
                        for i in out
                    )
                ),
            )

    def _operator_diagnostics(self, values: dict, level: str, message: str) -> tuple[str, str]:
        """The operator state and the measured-tension window into ``values``; the level they set."""
        stats = self.monitor.take()
        at_min = self.command is None or bool((self.command == self.guard.lo).all())
        state = self.gate.state(self.t_target, at_min)
        values.update(stats.values(), operator_state=state, enabled=self.gate.enabled)
        if stats.beyond:
            return "warn", f"measured tensions beyond the bounds + margin in this window ({stats.beyond})"
        if state != "tracking":
            how = "~/enable false" if not self.gate.enabled else "~/release"
            return "warn", f"{state} by the operator ({how})"
        return level, message


def main(argv=None) -> int:
    return run_nodes([InverseNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

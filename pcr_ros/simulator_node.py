"""simulator_node: the robot's tendon tensions (N) -> platform pose, by the GVS forward statics of pcr_core.

Subscribes ``tensions`` (std_msgs/Float64MultiArray) and ``tension_state`` (sensor_msgs/JointState,
effort = tensions: inverse_node's stamped copy of each command, preferred while it arrives); each valid
command is applied to the plant and solved warm-started from the previous equilibrium. A measurement
is ``platform_position`` (geometry_msgs/PointStamped, with the optional noise), ``platform_pose``
(geometry_msgs/PoseStamped, noise-free) and ``measured_tensions`` (sensor_msgs/JointState, effort = the
tensions the plant's tendons carry, N, after its lag and bias: what load cells report), taken at one
plant instant; the poses carry the stamp of the command whose effect they show (the stamp of the
target it answers; receive time for a plain ``tensions``), and ``platform_position_sampled`` the same
point stamped with the instant it shows (that stamp plus the time the command had acted on the
plant). When measurements are published: a plant
with a lag or a delay and ``plant_rate_hz`` > 0 runs on its own clock, stepped and measured at
``plant_rate_hz`` only (a command changes the plant at its arrival and publishes nothing, as a motion
capture samples on its own clock); otherwise one measurement per command (a plant without dynamics
also publishes ``measured_tensions`` at ``plant_rate_hz``). ``robot_markers``
(visualization_msgs/MarkerArray: leg backbones + platform) go with the poses, at most at ``marker_rate_hz``.
Every message is sized from the robot (``robot`` parameter: as many tensions as it has tendons, the
JointState names its ``tension_names``, one marker per leg). Invalid arrays (wrong length, NaN/inf,
outside the robot's per-tendon tension bounds) and non-converged solves
are rejected with a throttled warning; the last state stays. The simulated robot is a
``pcr_core.plant.Plant``: its own robot (``robot``: a preset, a robot file or a plant file such as
config/plant_mismatch.yaml) and effects the model does not have (stiffness scale, gravity and payload,
actuator lag, tension bias, measurement delay). Contract: msgs_doc/README.md.
"""

from __future__ import annotations

import time

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import MarkerArray

from pcr_ros import messages, node_common
from pcr_ros.params import Param, Validator
from pcr_ros.robot_source import load_plant, plant_params
from pcr_ros.runtime import StartupError, run_nodes, startup_values
from pcr_ros.safety import AwakeClock, Silence

PARAMS = (
    Param(
        "robot",
        "",
        "simulated robot: '' = the robot the shipped model was trained for (the 'accurate' "
        "preset if no model is installed), a preset (accurate, paper), a YAML/JSON robot config file or a "
        "plant file (robot + plant effects, e.g. config/plant_mismatch.yaml)",
        read_only=True,
    ),
    node_common.frame_param("frame of all published poses and markers (robot base)"),
    Param(
        "noise_std",
        0.0,
        "standard deviation of the Gaussian noise added to platform_position (per axis), m",
        range=(0.0, 0.01),
    ),
    Param("seed", 0, "seed of the measurement noise", range=(0, 2**31 - 1), read_only=True),
    Param("marker_rate_hz", 10.0, "largest publish rate of robot_markers, Hz (0 = off)", range=(0.0, 100.0)),
    Param("marker_points", 20, "points per leg backbone marker", range=(2, 200)),
    node_common.qos_depth_param(),
    node_common.diagnostics_param(),
    node_common.cpu_latency_param(),
    *plant_params(),
)
TITLE = (
    "simulator_node: std_msgs/Float64MultiArray tensions -> platform_position / platform_pose / robot_markers"
)
#: While stamped commands (tension_state) arrive, plain ``tensions`` are the same commands a second time:
#: they are ignored until no tension_state came for this long, s.
STAMPED_PRIORITY_S = 0.5
#: Period of the tick of the node's awake clock (the stamped priority is judged on it), s.
AWAKE_TICK_S = 0.05
COUNTS = (
    "received",
    "solved",
    "repeated",
    "rejected",
    "not_converged",
    "skipped",
    "unstamped_ignored",
    "plant_ticks",
    "measured_published",
    "poses_published",
    "stalls",
)


class SimulatorNode(Node):
    """See the module docstring; parameters: PARAMS."""

    def __init__(self, node_name: str = "simulator_node", **kwargs):
        super().__init__(node_name, **kwargs)
        # the phases, in sequence (the managed node, pcr_ros.simulator_lifecycle_node, runs them as
        # lifecycle transitions)
        self._configure(self._declare())
        self._activate()

    # ------------------------------------------------------------------------ phases
    def _declare(self) -> dict:
        """Declare PARAMS; their start-up values (StartupError with the reason if one is invalid)."""
        return startup_values(self, PARAMS)

    def _configure(self, v: dict) -> None:
        """Configure: the plant (robot and effects), the kernels warmed up, parameter validation and
        the counts. StartupError with the reason if the robot or plant file is unusable."""
        try:
            self.plant = load_plant(v["robot"], v, v["noise_std"], v["seed"])
        except ValueError as exc:
            raise StartupError(str(exc)) from None
        self.robot = self.plant.robot
        self.layout = messages.TensionLayout.of(self.robot)  # every tension message is sized from it
        self.params = Validator(self, PARAMS, v)
        node_common.CPU_LATENCY.request(v["cpu_dma_latency_us"], self.get_logger())
        self.lo, self.hi = (np.asarray(b, float) for b in self.robot.tension_bounds)
        self._file_noise = self.plant.measurement_noise_std
        self._last_m = None  # last plant measurement (re-published for a repeated command)
        self.eq = self.plant.equilibrium  # slack robot
        # warm up (compiles the kernels) so that the first command is not delayed
        self.robot.solve(self.lo, guess=self.eq)
        self.robot.backbones(self.eq, n_points=v["marker_points"])
        self.counts = dict.fromkeys(COUNTS, 0)
        self.report = node_common.Reporter(self, self.counts)
        self.times = node_common.Window()
        self.skips = {"tensions": node_common.SkipCounter(), "tension_state": node_common.SkipCounter()}

    def _activate(self) -> None:
        """Activate: publishers, subscriptions and timers: from here on commands are solved."""
        v = self.params.values
        self._last_marker = -np.inf
        # the stamped priority is judged on the time the node was awake to hear tension_state (a stall
        # of this process is no silence of its inputs: see pcr_ros.safety.AwakeClock)
        self._awake = AwakeClock(AWAKE_TICK_S, (STAMPED_PRIORITY_S,))
        self._stamped_silence = Silence(self._awake)  # since the last accepted tension_state
        self._refusals_seen = 0  # refusal counts at the previous /diagnostics
        qin, qout = node_common.input_qos(v["qos_depth"]), node_common.output_qos(v["qos_depth"])
        self.pub_position = node_common.publisher(self, PointStamped, "platform_position", qout)
        self.pub_pose = node_common.publisher(self, PoseStamped, "platform_pose", qout)
        self.pub_sampled = node_common.publisher(self, PointStamped, "platform_position_sampled", qout)
        self._wire_position, self._wire_pose = (
            messages.point_wire(v["frame_id"]),
            messages.pose_wire(v["frame_id"]),
        )
        self.pub_measured = node_common.publisher(self, JointState, "measured_tensions", qout)
        self._wire_measured = messages.tension_state_wire(v["frame_id"], self.layout)
        self.pub_markers = node_common.publisher(
            self, MarkerArray, "robot_markers", node_common.DIAGNOSTICS_DEPTH
        )
        self.pub_diag = node_common.publisher(
            self, DiagnosticArray, "/diagnostics", node_common.DIAGNOSTICS_DEPTH
        )
        node_common.subscription(self, Float64MultiArray, "tensions", self._on_tensions, qin)
        node_common.subscription(self, JointState, "tension_state", self._on_state, qin)
        self.create_timer(v["diagnostics_period"], self._diagnostics)
        self.create_timer(AWAKE_TICK_S, self._tick)
        # a plant with dynamics runs on its own clock: measured there only; one without still reports its
        # tensions on the clock and measures its pose at each command
        self._clocked = v["plant_rate_hz"] > 0 and self.plant.has_dynamics
        if v["plant_rate_hz"] > 0:
            tick = self._plant_tick if self.plant.has_dynamics else self._publish_measured
            self.create_timer(1.0 / v["plant_rate_hz"], tick)
        p = self.plant
        scale = p.stiffness_scale
        scale = f"{scale:g}" if isinstance(scale, float) else "(" + ", ".join(f"{k:g}" for k in scale) + ")"
        self.get_logger().info(
            f"ready: robot {self.robot.fingerprint()[:12]}{self._robot_label(v['robot'])}, slack platform at "
            f"{np.round(self.eq.position, 4).tolist()}"
            f" m; plant: stiffness x{scale}, gravity "
            f"{[float(g) for g in self.robot.config.gravity]} "
            f"m/s^2, platform {self.robot.config.platform_mass:g} kg, lag {p.actuator_time_constant:g} s, "
            "bias "
            f"{np.round(p.tension_bias, 3).tolist()} N, delay {p.measurement_delay:g} s"
        )

    def _deactivate(self) -> None:
        """Deactivate (managed node): nothing to release (the plant keeps its state); the caller then
        destroys what _activate made."""

    def _cleanup(self) -> None:
        """Cleanup (managed node): free what _configure made (the plant and its robot)."""
        self.remove_on_set_parameters_callback(self.params)
        self.params = None
        self.plant = self.robot = self.eq = self._last_m = None

    def _robot_label(self, spec: str) -> str:
        """'' for the paper robot's layout, else ' (<spec>: 8 tensions (4 legs x 2 tendons))'."""
        if self.layout.names == messages.PAPER_LAYOUT.names:
            return ""
        return f" ({spec or 'from model'}: {self.layout.describe()})"

    def _on_tensions(self, msg, info):
        self.skips["tensions"].update(info)
        if self._stamped_silence.seconds(time.monotonic()) < STAMPED_PRIORITY_S:
            self.counts["unstamped_ignored"] += 1
            return
        self.counts["received"] += 1
        try:
            t = messages.tension_array(msg, self.layout)
            messages.check_bounds(t, self.lo, self.hi, layout=self.layout)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"{exc}; keeping the last state")
        self._command(t, self.get_clock().now().to_msg())

    def _on_state(self, msg, info):
        """A stamped command (inverse_node's tension_state): the stamp goes on to platform_position.
        Only a valid one makes stamped commands win over plain ``tensions`` (a refused one changes
        nothing)."""
        self.skips["tension_state"].update(info)
        self.counts["received"] += 1
        try:
            t = messages.joint_state_tensions(msg, self.layout)
            messages.check_bounds(t, self.lo, self.hi, layout=self.layout)
        except messages.BadMessage as exc:
            return self.report.reject("rejected", f"{exc}; keeping the last state")
        self._stamped_silence.heard(time.monotonic())
        self._command(t, msg.header.stamp)

    def _command(self, t, stamp):
        """A valid command (the robot's number of finite tensions, within its bounds)."""
        if np.array_equal(t, self.plant.commanded):  # the same command again (held, or sent twice)
            self.counts["repeated"] += 1
            noisy = self.params.values["noise_std"] or self._file_noise
            if not self.plant.has_dynamics and not noisy and self._last_m is not None:  # nothing moves
                return self._publish(self._last_m, stamp, 0.0)  # not re-solved
        self._step(t, stamp)

    def _tick(self):
        """The awake clock's tick (a gap between two ticks is a stall of this process: counted)."""
        node_common.tick_awake(self._awake, time.monotonic(), self.report, "the stamped-command priority")

    def _plant_tick(self):
        """A plant with a lag or a delay moves between commands: step and measure it on its clock."""
        self._step(None, None)

    def _step(self, t, stamp):
        """Advance the plant to now (command ``t`` from now on, None = hold it: a tick of its clock) and,
        on a tick or for a plant measured at each command (not ``_clocked``), publish the measurement:
        the poses stamped with the stamp of the command they show (``stamp`` travels with ``t``)."""
        t0 = time.perf_counter()
        self.plant.measurement_noise_std = self.params.values["noise_std"] or self._file_noise
        sampled = self.get_clock().now().to_msg()  # the plant's time below, on the ROS clock
        now = time.monotonic()
        try:  # the tag: the command's stamp and when it reached the plant (platform_position_sampled)
            m = self.plant.step(now, t, tag=None if t is None else (stamp, now))
        except Exception as exc:  # never crash on a message
            return self.report.reject("not_converged", f"{type(exc).__name__}: {exc}; keeping the last state")
        self.times.add(time.perf_counter() - t0)
        measure = t is None or not self._clocked
        if measure:
            self._publish_measured(sampled)
        if not m.converged:
            return self.report.reject("not_converged", "statics did not converge; keeping the last state")
        self.eq = self.plant.equilibrium
        self.counts["solved" if t is not None else "plant_ticks"] += 1
        self._last_m = m
        if measure:
            self._publish(m, *self._shown(m))

    def _shown(self, m) -> tuple:
        """(stamp, age s) of measurement ``m``: the stamp of the command it shows and how long that
        command had acted on the plant at the instant shown; (now, None) for a state no command made
        (the slack start)."""
        if m.tag is None or m.sample_time_s is None:
            return self.get_clock().now().to_msg(), None
        stamp, applied = m.tag
        return stamp, max(0.0, m.sample_time_s - applied)

    def _publish_measured(self, sampled=None):
        """``measured_tensions``: what the plant's tendons carry (``Plant.tensions``: the command through
        the actuator lag, plus the bias, clipped to the bounds), N, stamped with the plant time they
        belong to (``sampled``: taken beside the plant step's clock, before its statics solve; None =
        now, a plant without dynamics), as a load cell stamps its sample."""
        if self.pub_measured.get_subscription_count():
            v = self.params.values
            stamp = sampled if sampled is not None else self.get_clock().now().to_msg()
            self.pub_measured.publish(
                self._wire_measured.encode(self.plant.tensions.tolist(), stamp, v["frame_id"])
            )
            self.counts["measured_published"] += 1

    def _publish(self, m, stamp, age: float | None):
        """The measurement ``m``'s platform_position and platform_pose (stamped ``stamp``), its
        platform_position_sampled (stamped ``stamp`` + ``age`` s: the instant shown on the stamps'
        clock; none for a state no command made, ``age`` None), the markers."""
        v = self.params.values
        eq = self.eq
        self.pub_position.publish(self._wire_position.encode(m.position.tolist(), stamp, v["frame_id"]))
        if age is not None:
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec + int(round(age * 1e9))
            shown = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            self.pub_sampled.publish(self._wire_position.encode(m.position.tolist(), shown, v["frame_id"]))
        self.pub_pose.publish(
            self._wire_pose.encode(messages.pose_values(m.true_position, m.rotation), stamp, v["frame_id"])
        )
        self.counts["poses_published"] += 1
        rate = v["marker_rate_hz"]
        now = time.monotonic()
        if rate > 0 and now - self._last_marker >= 1.0 / rate:
            self._last_marker = now
            legs = self.robot.backbones(eq, n_points=v["marker_points"])
            self.pub_markers.publish(messages.robot_markers_msg(legs, eq.position, stamp, v["frame_id"]))

    def _diagnostics(self):
        c = self.counts
        c["skipped"] = sum(s.skipped for s in self.skips.values())
        # the level follows this window (refusals since the previous /diagnostics); counts are cumulative
        refusals = c["rejected"] + c["not_converged"]
        bad, self._refusals_seen = refusals > self._refusals_seen, refusals
        values = dict(c)
        n = len(self.times)
        values.update(self.times.take("solve_ms"))
        values.update(solves_in_window=n, position_m=str(np.round(self.eq.position, 6).tolist()))
        values["longest_stall_s"] = self._awake.longest_stall_s
        rate = self.params.values["plant_rate_hz"]
        values["measured_on"] = f"plant clock ({rate:g} Hz)" if self._clocked else "each command"
        node_common.publish_diagnostics(
            self,
            self.pub_diag,
            "simulator",
            "warn" if bad else "ok",
            "commands were refused in this window (see counts)" if bad else "running",
            values,
        )


def main(argv=None) -> int:
    return run_nodes([SimulatorNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())

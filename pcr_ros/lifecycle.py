"""Managed (lifecycle) nodes: ``rclpy.lifecycle`` transitions run the phases of a plain node.

A plain node (inverse_node, simulator_node) builds itself in phases, run in sequence by its
constructor: ``_declare`` (parameters), ``_configure`` (robot, model, workspace, every kernel path
warmed up), ``_activate`` (publishers, subscriptions, timers), and for the managed node also
``_deactivate`` (what the node does before it goes quiet: inverse_node ramps every tension to
``tension_min`` at the slew limit) and ``_cleanup`` (frees what configure made). :class:`ManagedPhases`
maps them onto the ROS 2 lifecycle (``ros2 lifecycle set <node> configure|activate|deactivate|cleanup|
shutdown``):

* construction: parameters declared (an invalid start-up value ends the process, exit code 2, as for
  the plain node), nothing loaded; the node is *unconfigured*;
* configure: ``_configure``, then ``_activate`` rehearsed once (its entities destroyed at once, nothing
  published) so that nothing the first activate needs is imported later; an error (a bad robot file,
  a model that does not load, bounds outside the robot's) is logged with its reason (one line), the
  node stays unconfigured and the transition's result is FAILURE. Once a configure succeeded, the
  process's late-work watch (``pcr_core.warmup.LATE``) is armed: nothing compiles or imports after
  it, a re-configure after cleanup included;
* activate: ``_activate``; every entity it creates (and any made while active) is recorded;
* deactivate: ``_deactivate``, then those entities are destroyed: an inactive node publishes
  nothing (but its lifecycle status). Before its publishers go, each (but ``/diagnostics``) waits (at
  most ``DELIVERY_S`` for all together) until every reliable subscriber has acknowledged what it
  published: a DDS writer
  destroyed with samples in flight drops them, and the last ones are inverse_node's release to
  ``tension_min``. What was not acknowledged in time is a WARN in the log and counted
  (``unacknowledged_deactivations``);
* cleanup: ``_cleanup``; shutdown: deactivate and cleanup as needed, then *finalized*.

``/diagnostics`` carries, beside the node's own status (while active), a status ``<node>: lifecycle``
every ``diagnostics_period`` and at each transition, in every state: ``lifecycle_state``,
``transitions``, ``last_transition``, ``configure_error``, ``unacknowledged_deactivations``; ERROR
while the last configure failed.
"""

from __future__ import annotations

import gc
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.duration import Duration
from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from pcr_core.warmup import LATE
from pcr_ros import node_common
from pcr_ros.params import Validator
from pcr_ros.runtime import StartupError

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
#: how long deactivate waits, at most, for the reliable subscribers to acknowledge the last
#: publications (the release ramp's end) before its publishers are destroyed, s
DELIVERY_S = 3.0
#: publishers deactivate does not wait for: a status is superseded by the next one (the lifecycle
#: status goes on in every state), and a monitor slow to acknowledge (a busy rqt, a probe reading a
#: 500 Hz stream) must neither hold up a deactivate nor make it warn
NOT_AWAITED = frozenset({"/diagnostics"})
_NOW = Duration(seconds=0)  # wait_for_all_acked: only ask
#: what each entity kind is destroyed with (rclpy.node.Node)
_KINDS = (
    ("publishers", "destroy_publisher"),
    ("subscriptions", "destroy_subscription"),
    ("timers", "destroy_timer"),
    ("services", "destroy_service"),
    ("clients", "destroy_client"),
)


class ManagedPhases(LifecycleNodeMixin):
    """Lifecycle transitions -> the phases of the plain node class it precedes in the bases
    (``class X(ManagedPhases, InverseNode)``); ``SPECS``: that node's PARAMS, ``KIND``: the name of its
    own /diagnostics status."""

    SPECS = ()
    KIND = "node"

    def __init__(self, node_name: str, **kwargs):
        Node.__init__(self, node_name, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        values = self._declare()  # StartupError (exit 2) for an invalid start-up value
        self._idle = Validator(self, self.SPECS, values)  # per-parameter checks while unconfigured
        self.params = None
        self.lifecycle_state = "unconfigured"
        self._active = False  # between the start of activate and the end of deactivate's own work
        self._configured_once = False
        self._transitions = 0
        self._last_transition = "none"
        self._error = ""  # why the last configure failed ('' = it did not)
        self._unacknowledged = 0  # deactivations whose last publications were not all acknowledged
        self._permanent = None  # entities that existed before activate (kept by deactivate)
        self._lc_pub = node_common.publisher(
            self, DiagnosticArray, "/diagnostics", node_common.DIAGNOSTICS_DEPTH
        )
        self._lc_timer = self.create_timer(values["diagnostics_period"], self._lifecycle_diagnostics)
        self.get_logger().info(
            f"unconfigured: ros2 lifecycle set {self.get_fully_qualified_name()} configure, then activate"
        )

    # ------------------------------------------------------------------ transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self._configured_once:
            LATE.disarm()  # start-up goes on until the first configure is done (armed again below)
        try:
            v = self._current_values()
            self.remove_on_set_parameters_callback(self._idle)
            try:
                self._configure(v)
            except BaseException:
                self._drop_validator()
                self.add_on_set_parameters_callback(self._idle)
                raise
        except Exception as exc:  # StartupError / ValueError carry the reason; anything else its type
            known = isinstance(exc, (StartupError, ValueError))
            text = (str(exc) if known else f"{type(exc).__name__}: {exc}") or type(exc).__name__
            self._error = " ".join(text.split())  # one line
            self.get_logger().error(f"configure failed: {self._error}")
            return self._done("configure", FAILURE, "unconfigured")
        self._error = ""
        self._rehearse_activate()
        self._freeze_heap()
        if not self._configured_once:
            self._configured_once = True
            LATE.arm()  # from here on nothing compiles or imports (a re-configure included)
        self.get_logger().info("configured (inactive): ready to activate")
        return self._done("configure", SUCCESS, "inactive")

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._permanent = self._entities()
        self._active = True
        try:
            self._activate()
        except Exception as exc:
            self._active = False
            self._destroy_active()
            self.get_logger().error(f"activate failed: {type(exc).__name__}: {exc}")
            return self._done("activate", FAILURE, "inactive")
        self.get_logger().info("active")
        return self._done("activate", SUCCESS, "active")

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._quiesce()
        self.get_logger().info("deactivated (inactive): publishing nothing")
        return self._done("deactivate", SUCCESS, "inactive")

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._free()
        self.get_logger().info("cleaned up (unconfigured)")
        return self._done("cleanup", SUCCESS, "unconfigured")

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if state.label == "active":
            self._quiesce()
        if state.label in ("active", "inactive"):
            self._free()
        self.get_logger().info(f"shut down from {state.label} (finalized)")
        return self._done("shutdown", SUCCESS, "finalized")

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised (its callback's own errors are caught: this is the last resort): back
        to unconfigured with everything freed."""
        try:
            if self._active or self._permanent is not None:
                self._active = False
                self._destroy_active()
            if self.params is not None:
                self._free()
        except Exception as exc:
            self.get_logger().error(f"error processing: {type(exc).__name__}: {exc}")
            return self._done("error processing", FAILURE, "finalized")
        return self._done("error processing", SUCCESS, "unconfigured")

    # ------------------------------------------------------------------ helpers
    def _current_values(self) -> dict:
        """The parameters' current values, checked (ValueError with the reason)."""
        values = {}
        for p in self.SPECS:
            try:
                value = self.get_parameter(p.name).value
            except ParameterUninitializedException:  # an unset array (e.g. gravity)
                value = None
            reason = p.check(value)
            if reason:
                raise ValueError(reason)
            values[p.name] = p.normalize(value)
        return values

    def _rehearse_activate(self) -> None:
        """Run ``_activate`` once and destroy what it made (its log lines muted): the message type
        supports, serializers and anything else the first activate would import are loaded now, in
        configure, and nothing is published."""
        logger = self.get_logger()
        level = logger.get_effective_level()
        logger.set_level(LoggingSeverity.WARN)
        self._permanent = self._entities()
        self._active = True
        try:
            self._activate()
        finally:
            self._active = False
            self._destroy_active()
            logger.set_level(level)

    def _drop_validator(self) -> None:
        if isinstance(self.params, Validator):
            self.remove_on_set_parameters_callback(self.params)
        self.params = None

    def _quiesce(self) -> None:
        """The node's own deactivate work (inverse_node: the release ramp), then no more publications."""
        try:
            self._deactivate()
            self._await_delivery()
        finally:
            self._active = False
            self._destroy_active()

    def _await_delivery(self) -> None:
        """Wait until every reliable subscriber acknowledged what the publishers made since activate
        published, at most DELIVERY_S for all of them; a WARN (and the count) if some did not."""
        pending = [p for p in self._since_activate("publishers") if p.topic_name not in NOT_AWAITED]
        deadline = time.monotonic() + DELIVERY_S
        while True:  # polled: a blocking wait_for_all_acked holds up the writer's own repairs
            pending = [p for p in pending if not p.wait_for_all_acked(_NOW)]
            if not pending or time.monotonic() >= deadline:
                break
            time.sleep(0.01)
        late = [p.topic_name for p in pending]
        if late:
            self._unacknowledged += 1
            self.get_logger().warning(
                f"deactivate: not every subscriber acknowledged the last publications on {', '.join(late)} "
                f"within {DELIVERY_S:g} s (a subscriber stalled or gone); they may not have arrived"
            )

    def _free(self) -> None:
        self._cleanup()
        self._drop_validator()
        self.add_on_set_parameters_callback(self._idle)
        self._freeze_heap()

    def _entities(self) -> dict:
        return {kind: set(getattr(self, kind)) for kind, _ in _KINDS}

    def _destroy_active(self) -> None:
        """Destroy every entity made since activate began (publishers, subscriptions, timers, services,
        clients); the lifecycle services, the parameter services and the process timers stay."""
        for kind, destroy in _KINDS:
            for entity in self._since_activate(kind):
                getattr(self, destroy)(entity)
        self._permanent = None

    def _since_activate(self, kind: str) -> list:
        """The node's entities of ``kind`` (an attribute of _KINDS) made since activate began."""
        keep = self._permanent[kind] if self._permanent else set()
        return [e for e in getattr(self, kind) if e not in keep]

    @staticmethod
    def _freeze_heap() -> None:
        """What configure made (or cleanup freed) joins the frozen start-up heap, when the process's
        collector policy freezes it (node_common.GC)."""
        if node_common.GC.frozen:
            gc.unfreeze()
            gc.collect()
            gc.freeze()
            node_common.GC.frozen = gc.get_freeze_count()

    def _done(self, transition: str, result, state: str) -> TransitionCallbackReturn:
        self.lifecycle_state = state
        self._transitions += 1
        self._last_transition = f"{transition}: {'success' if result == SUCCESS else 'failure'}"
        self._lifecycle_diagnostics()
        return result

    def _lifecycle_diagnostics(self) -> None:
        values = {
            "lifecycle_state": self.lifecycle_state,
            "transitions": self._transitions,
            "last_transition": self._last_transition,
            "configure_error": self._error or "none",
            "unacknowledged_deactivations": self._unacknowledged,
        }
        level, message = ("error", f"configure failed: {self._error}") if self._error else ("ok", "")
        message = message or {
            "unconfigured": "unconfigured: waiting for configure",
            "inactive": "inactive: configured, publishing nothing",
            "active": f"active (see '{self.KIND}')",
            "finalized": "finalized",
        }.get(self.lifecycle_state, self.lifecycle_state)
        node_common.publish_diagnostics(self, self._lc_pub, "lifecycle", level, message, values)

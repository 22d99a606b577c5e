"""``pcr ros send`` and ``pcr ros echo``: talk to running nodes without the ``ros2`` CLI (which is not
on PyPI), for a pip-only install.

``send_target`` publishes one stamped target to inverse_node (``target_stamped``, or ``target_pose``
with an orientation) once its subscription is discovered, and waits for the ``tension_state`` whose
header stamp is that target's: the answer, not a step of the slew ramp (those carry their own
publication time, msgs_doc). A refused target publishes nothing: the node's ``/diagnostics`` counts
(``rejected``, ``unreachable``, ...) taken before and after the target say why. ``echo_topic`` prints
messages of a topic, its type looked up in the ROS graph.

Pure pieces (namespace and topic names, the refusal reason from two count snapshots, message -> dict)
are plain functions; rclpy is imported inside ``send_target`` / ``echo_topic`` only.
"""

from __future__ import annotations

import importlib
import os
import time
from dataclasses import dataclass, field

from pcr_core.errors import PCRError

#: inverse_node's /diagnostics counts that go up when it refuses a target, and what each means
REFUSALS = {
    "rejected": "refused (not finite, in another frame, or farther than max_target_distance from the "
    "rest position)",
    "bad_orientation": "refused: the orientation is no valid quaternion",
    "unreachable": "unreachable: outside the workspace (mode ann: the model's training workspace; the "
    "physics modes: the robot's reachable workspace)",
    "timed_out": "not answered: the physics solve ran out of max_solve_time",
    "failed": "not answered: the solver failed",
}
#: an unanswered target is sent again (fresh stamp) when a /diagnostics this long after the send
#: shows the node did not receive it (``received`` unchanged): a best-effort subscription drops a
#: message from a publisher it has not matched yet, although this publisher already matched it
RESEND_S = 0.3


#: largest DDS domain id the default RTPS port mapping allows (ROS 2 docs: 0-232; 0-101 on Linux
#: leaves the ephemeral ports alone)
MAX_DOMAIN_ID = 232


class RosCommandError(PCRError):
    """A ``pcr ros`` command could not do its job (no node, no answer, a refused target)."""


# ----------------------------------------------------------------------------------- pure helpers
def namespace(ns: str | None) -> str:
    """``''`` / ``'/'`` -> ``'/'``; ``'pcr'`` / ``'/pcr/'`` -> ``'/pcr'``."""
    ns = (ns or "").strip().strip("/")
    return "/" + ns


def topic(ns: str, name: str) -> str:
    """Absolute name of the relative topic ``name`` in namespace ``ns`` (see :func:`namespace`)."""
    return (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name


def refusal_reason(before: dict | None, after: dict | None) -> str | None:
    """Why a target was refused, from inverse_node's counts before and after it (None: no refusal
    counted in between). Counts are the DiagnosticStatus values (strings)."""
    if before is None or after is None:
        return None
    grown = []
    for key, text in REFUSALS.items():
        try:
            delta = int(float(after.get(key, 0))) - int(float(before.get(key, 0)))
        except ValueError:
            continue
        if delta > 0:
            grown.append(f"{text} [{key} +{delta}]")
    return "; ".join(grown) or None


def message_to_dict(msg):
    """A ROS message as plain Python data (dicts, lists, numbers, strings), field order kept."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_to_dict(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, (bytes, bytearray)):
        return list(msg)
    if hasattr(msg, "tolist"):  # array.array, numpy arrays
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [message_to_dict(m) for m in msg]
    return msg


def message_json(msg) -> str:
    """A ROS message as one line of strict JSON (field order kept; NaN / inf, which JSON has not,
    become null)."""
    import json
    import math

    def strict(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: strict(x) for k, x in v.items()}
        if isinstance(v, list):
            return [strict(x) for x in v]
        return v

    return json.dumps(strict(message_to_dict(msg)), allow_nan=False)


def message_yaml(msg) -> str:
    """A ROS message as YAML (the way ``ros2 topic echo`` shows it)."""
    import yaml

    return yaml.safe_dump(message_to_dict(msg), sort_keys=False, default_flow_style=False, width=100)


def message_class(msgtype: str):
    """The Python class of ``pkg/msg/Name``; RosCommandError if its package is not installed."""
    parts = msgtype.split("/")
    if len(parts) != 3:
        raise RosCommandError(f"cannot use message type {msgtype!r} (expected pkg/msg/Name)")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])
    except (ImportError, AttributeError):
        raise RosCommandError(
            f"message type {msgtype} is not installed here (pip install its package)"
        ) from None


# ----------------------------------------------------------------------------------- rclpy session
def spin_until_deadline(executor, done, deadline: float, step=None, period: float = 0.05) -> bool:
    """Spin ``executor`` until ``done()`` is true (True) or the monotonic ``deadline`` passes (False);
    ``step()`` between spins (e.g. to re-publish), each spin waiting at most ``period`` s. Also used by
    the test and benchmark harness (``pcr_ros.bench.harness.Probe``)."""
    while True:
        if done():
            return True
        if time.monotonic() >= deadline:
            return False
        if step is not None:
            step()
        executor.spin_once(timeout_sec=min(period, max(deadline - time.monotonic(), 0.0)))


def close_private_node(executor, node, context) -> None:
    """Stop ``executor``, destroy ``node`` and shut its private ``context`` down (also if one fails)."""
    import rclpy

    try:
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


class _Session:
    """One rclpy node on a private context (domain from ROS_DOMAIN_ID, as any ROS tool), no signal
    handlers of rclpy's (Ctrl-C stays a KeyboardInterrupt)."""

    def __init__(self, name: str):
        try:
            import rclpy
            from rclpy.context import Context
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.signals import SignalHandlerOptions
        except ImportError as exc:
            raise RosCommandError(
                f"pcr ros needs rclpy ({exc}): pip install 'pcr_ros[ros]' or source a ROS 2 Jazzy install"
            ) from None
        domain = os.environ.get("ROS_DOMAIN_ID", "").strip()
        if domain and not (domain.isdigit() and int(domain) <= MAX_DOMAIN_ID):
            # checked here: the middleware ends the process from C++ for a domain beyond its port range
            raise RosCommandError(f"ROS_DOMAIN_ID={domain!r} must be an integer in [0, {MAX_DOMAIN_ID}]")
        self.context = Context()
        try:
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(f"{name}_{os.getpid()}", context=self.context)
        except Exception as exc:  # rcl / the middleware refusing the environment (a domain id too high)
            rclpy.try_shutdown(context=self.context)
            raise RosCommandError(
                f"cannot start ROS 2 here (ROS_DOMAIN_ID={_domain()}): {_first_line(exc)}"
            ) from None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, done, deadline: float, step=None) -> bool:
        """Spin until ``done()`` is true (True) or the monotonic ``deadline`` passes (False)."""
        return spin_until_deadline(self.executor, done, deadline, step)

    def close(self) -> None:
        close_private_node(self.executor, self.node, self.context)


def _domain() -> str:
    return os.environ.get("ROS_DOMAIN_ID", "0") or "0"


def _first_line(exc: Exception) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _checked_name(node, name: str, what: str) -> str:
    """``name`` resolved in ``node``'s namespace; RosCommandError naming ``what`` if ROS refuses it."""
    try:
        return node.resolve_topic_name(name)
    except Exception as exc:  # rclpy's InvalidTopicNameException / RCLError
        raise RosCommandError(f"{what} {name!r} is no valid ROS name ({_first_line(exc)})") from None


# ----------------------------------------------------------------------------------- send
@dataclass
class Answer:
    """inverse_node's answer to one target: tensions (N) by name, the paired stamp, the wait (s,
    from the send of the copy it answers), the copies sent."""

    node: str
    target_m: list
    orientation_xyzw: list | None
    names: list
    tensions_n: list
    stamp: dict
    latency_s: float
    mode: str | None = None
    sends: int = 1
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {
            "node": self.node,
            "mode": self.mode,
            "target_m": self.target_m,
            "orientation_xyzw": self.orientation_xyzw,
            "names": self.names,
            "tensions_n": self.tensions_n,
            "stamp": self.stamp,
            "latency_s": self.latency_s,
            "sends": self.sends,
            "notes": self.notes,
        }


def send_target(
    target,
    orientation=None,
    ns: str = "/",
    timeout: float = 10.0,
    frame_id: str = "",
) -> Answer:
    """Send ``target`` (x, y, z m, base frame; with ``orientation`` (qx, qy, qz, qw) a pose) to the
    inverse_node of namespace ``ns`` and return its answer; RosCommandError with the reason when no
    node listens, the target is refused, or no answer comes within ``timeout`` s (all of it:
    discovery included)."""
    deadline = time.monotonic() + timeout
    ns = namespace(ns)
    session = _Session("pcr_ros_send")
    try:
        return _send(session, [float(v) for v in target], orientation, ns, deadline, timeout, frame_id)
    finally:
        session.close()


def _send(session, target, orientation, ns, deadline, timeout, frame_id) -> Answer:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    node = session.node
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    in_topic = topic(ns, "target_pose" if orientation is not None else "target_stamped")
    _checked_name(node, in_topic, "--namespace")
    state_topic = topic(ns, "tension_state")
    pub = node.create_publisher(PoseStamped if orientation is not None else PointStamped, in_topic, 10)
    states, diags = [], []
    node.create_subscription(JointState, state_topic, states.append, reliable)
    arrivals = []  # monotonic receive time of each /diagnostics message
    node.create_subscription(
        DiagnosticArray,
        "/diagnostics",
        lambda m: (diags.append(m), arrivals.append(time.monotonic())),
        reliable,
    )

    def found() -> bool:
        return pub.get_subscription_count() > 0 and node.count_publishers(state_topic) > 0

    if not session.spin_until(found, deadline):
        if pub.get_subscription_count() == 0:
            raise RosCommandError(
                f"no inverse_node subscribes to {in_topic} within {timeout:g} s (is it running, with "
                f"ROS_DOMAIN_ID={_domain()} and namespace {ns}?)"
            )
        raise RosCommandError(f"nothing publishes {state_topic} within {timeout:g} s (not an inverse_node?)")

    def listener() -> str | None:
        """The node subscribed to our input (its name is discovered after its endpoints)."""
        for i in node.get_subscriptions_info_by_topic(in_topic):
            if "_UNKNOWN_" not in i.node_name + i.node_namespace:
                return topic(i.node_namespace, i.node_name)
        return None

    session.spin_until(lambda: listener() is not None, min(deadline, time.monotonic() + 2.0))
    fqn = listener()
    # its DiagnosticStatus: '<fqn>: inverse' (any node of the namespace while the name is unknown)
    prefix = "" if ns == "/" else ns

    def ours(name: str) -> bool:
        if fqn is not None:
            return name == f"{fqn}: inverse"
        head, _, what = name.rpartition(": ")
        return what == "inverse" and head.rpartition("/")[0] == prefix

    seen = [-1, None]  # index in diags and counts of our node's latest status

    def counts():
        """Our node's latest counts (None before its first /diagnostics)."""
        for i in range(len(diags) - 1, seen[0], -1):
            for st in diags[i].status:
                if ours(st.name):
                    seen[:] = [i, {kv.key: kv.value for kv in st.values}]
                    return seen[1]
        return seen[1]

    def received(c) -> int:
        try:
            return int(float(c.get("received", 0)))
        except ValueError:
            return 0

    # the counts before the target: the node publishes /diagnostics every diagnostics_period
    session.spin_until(lambda: counts() is not None, min(deadline, time.monotonic() + 0.5 * timeout))
    before = counts()
    n_diag = len(diags)
    sent = {}  # (sec, nanosec) -> monotonic send time of each copy of the target
    n_states = [0]  # tension_state messages received before the last send

    def publish():
        stamp = node.get_clock().now().to_msg()
        if orientation is not None:
            msg = PoseStamped()
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = target
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = (float(q) for q in orientation)
        else:
            msg = PointStamped()
            msg.point.x, msg.point.y, msg.point.z = target
        msg.header.stamp, msg.header.frame_id = stamp, frame_id
        n_states[0] = len(states)
        sent[(stamp.sec, stamp.nanosec)] = time.monotonic()
        pub.publish(msg)

    publish()

    def answer():
        for m in states:
            key = (m.header.stamp.sec, m.header.stamp.nanosec)
            if key in sent:
                return m, key
        return None

    def refused():
        return len(diags) > n_diag and refusal_reason(before, counts())

    def resend():
        last = max(sent.values())
        if time.monotonic() - last < RESEND_S:
            return
        c = counts()
        if before is not None and c is not None:
            # a status published well after the send that has not counted it: the target was lost
            if seen[0] >= 0 and arrivals[seen[0]] > last + RESEND_S and received(c) <= received(before):
                publish()
        elif len(states) == n_states[0] and time.monotonic() - last > 1.0:
            publish()  # no /diagnostics to ask: nothing heard since the send (not even a slew step)

    session.spin_until(lambda: answer() or refused(), deadline, resend)
    got = answer()
    if got is None:
        reason = refused()
        if reason:
            raise RosCommandError(f"target {target} m {reason} (by {fqn or 'inverse_node'})")
        why = " (its /diagnostics says nothing refused)" if before is not None else ""
        raise RosCommandError(f"no answer from {fqn or 'inverse_node'} within {timeout:g} s{why}")
    msg, key = got
    # under load the node's name (discovered after its endpoints) and its first /diagnostics can come
    # after the answer: both are waited for within what is left of the deadline
    session.spin_until(lambda: listener() is not None and counts() is not None, deadline)
    fqn = fqn or listener()
    notes = []
    now = counts() or {}
    mode = (now or before or {}).get("mode")
    if orientation is not None and mode == "ann":
        notes.append("mode ann answers the position only: the orientation was ignored")
    if len(sent) > 1:
        notes.append(f"sent {len(sent)} times: the node's /diagnostics had not counted the earlier ones")
    return Answer(
        node=fqn or "",
        target_m=list(target),
        orientation_xyzw=None if orientation is None else [float(q) for q in orientation],
        names=list(msg.name),
        tensions_n=[float(v) for v in msg.effort],
        stamp={"sec": key[0], "nanosec": key[1]},
        latency_s=time.monotonic() - sent[key],
        mode=mode,
        sends=len(sent),
        notes=notes,
    )


def format_answer(a: Answer) -> str:
    """Readable answer: one line per tension with its name."""
    where = ", ".join(f"{v:g}" for v in a.target_m)
    head = f"tensions (N) from {a.node}" + (f" (mode {a.mode})" if a.mode else "")
    head += f" for target ({where}) m"
    if a.orientation_xyzw is not None:
        head += " orientation (" + ", ".join(f"{q:g}" for q in a.orientation_xyzw) + ")"
    lines = [head + f", answered in {a.latency_s * 1e3:.1f} ms:"]
    width = max((len(n) for n in a.names), default=0)
    lines += [f"  {n:<{width}}  {t:9.4f}" for n, t in zip(a.names, a.tensions_n)]
    lines += [f"note: {n}" for n in a.notes]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------- echo
def echo_topic(name: str, once: bool = False, timeout: float = 10.0, on_message=None) -> int:
    """Print messages of topic ``name`` (relative names are in the root namespace) through
    ``on_message(msg)``: one with ``once``, else until Ctrl-C. The type comes from the ROS graph;
    ``timeout`` s bound the wait for the topic and for its first message. Returns the count."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    deadline = time.monotonic() + timeout
    session = _Session("pcr_ros_echo")
    try:
        node = session.node
        full = _checked_name(node, name, "TOPIC")
        types = {}

        def seen() -> bool:
            types.update(dict(node.get_topic_names_and_types()))
            return full in types and node.count_publishers(full) > 0

        if not session.spin_until(seen, deadline):
            known = sorted(t for t in types if not t.startswith("/_"))
            raise RosCommandError(
                f"no publisher of {full} within {timeout:g} s (ROS_DOMAIN_ID={_domain()}; topics seen: "
                f"{', '.join(known) or 'none'})"
            )
        if len(types[full]) != 1:
            raise RosCommandError(f"{full} carries several types ({', '.join(types[full])}): cannot choose")
        cls = message_class(types[full][0])
        pubs = node.get_publishers_info_by_topic(full)
        # a best-effort subscription matches every publisher; reliable / transient-local only if all are
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
        latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
        qos = QoSProfile(
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        inbox = []
        node.create_subscription(cls, full, inbox.append, qos)
        count = 0
        if not session.spin_until(lambda: bool(inbox), deadline):
            raise RosCommandError(f"no message on {full} within {timeout:g} s")
        try:
            while True:
                while inbox:
                    on_message(inbox.pop(0))
                    count += 1
                    if once:
                        return count
                session.executor.spin_once(timeout_sec=0.1)
        except KeyboardInterrupt:  # the way to end an endless echo
            return count
    finally:
        session.close()

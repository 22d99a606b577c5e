"""Message conversion: numpy <-> ROS messages, tension layout, input checks (no node state here).

Units: metres, newtons, seconds. Frames: positions in the robot base frame (``frame_id`` parameter,
default ``pcr_base``). Tension order everywhere: leg-major, then each leg's tendon list (the robot's
``tension_names``; the paper robot's [leg0 t0, leg0 t1, leg0 t2, leg1 t0, ..., leg2 t2]). A node sizes
its tension messages from its robot with :class:`TensionLayout`; every function below that takes a
``layout`` defaults to the paper robot's (:data:`PAPER_LAYOUT`).
"""

from __future__ import annotations

import functools
import math
import struct

import numpy as np

from pcr_core.tension_vector import N_LEGS, N_TENSIONS, TENDONS_PER_LEG, TENSION_NAMES  # noqa: F401 (re-exported)


class TensionLayout:
    """The tension vector a node's messages carry: ``names`` (JointState names, tension order) and
    ``tendons_per_leg``. ``n`` tensions; the Float64MultiArray layout is ``dim`` [leg, tendon]
    (row-major, ``data[k * leg + tendon]``) when every leg has the same number k of tendons, else one
    flat ``tendon`` dim."""

    def __init__(self, names, tendons_per_leg):
        self.names = tuple(str(n) for n in names)
        self.tendons_per_leg = tuple(int(k) for k in tendons_per_leg)
        if sum(self.tendons_per_leg) != len(self.names) or not self.names:
            raise ValueError(
                f"tension layout: {len(self.names)} names for tendons per leg {list(self.tendons_per_leg)}"
            )
        self.n = len(self.names)
        self.n_legs = len(self.tendons_per_leg)
        self._names = list(self.names)
        self._msg_layout = None

    @classmethod
    def of(cls, robot) -> "TensionLayout":
        """The layout of a ParallelRobot (or anything with ``tension_names`` and ``tendons_per_leg``)."""
        return cls(robot.tension_names, robot.tendons_per_leg)

    @property
    def uniform(self) -> bool:
        """Every leg has the same number of tendons (the [leg, tendon] layout)."""
        return len(set(self.tendons_per_leg)) == 1

    def describe(self) -> str:
        """E.g. '9 tensions (3 legs x 3 tendons)' or '8 tensions (by leg 3 + 3 + 2)'."""
        k = self.tendons_per_leg
        if self.uniform:
            legs = f"{self.n_legs} legs x {k[0]} tendon{'s' if k[0] != 1 else ''}"
        else:
            legs = "by leg " + " + ".join(map(str, k))
        return f"{self.n} tensions ({legs})"

    def msg_layout(self):
        """std_msgs/MultiArrayLayout of the ``tensions`` message (built once, shared)."""
        if self._msg_layout is None:
            from std_msgs.msg import MultiArrayDimension, MultiArrayLayout

            if self.uniform:
                k = self.tendons_per_leg[0]
                dim = [
                    MultiArrayDimension(label="leg", size=self.n_legs, stride=self.n),
                    MultiArrayDimension(label="tendon", size=k, stride=k),
                ]
            else:
                dim = [MultiArrayDimension(label="tendon", size=self.n, stride=self.n)]
            self._msg_layout = MultiArrayLayout(dim=dim, data_offset=0)
        return self._msg_layout


#: the paper robot's layout (3 legs x 3 tendons): the default of every function here
PAPER_LAYOUT = TensionLayout(TENSION_NAMES, (TENDONS_PER_LEG,) * N_LEGS)


class BadMessage(ValueError):
    """A message that must be rejected (reason in the text); the node keeps its state."""


def point_array(msg) -> np.ndarray:
    """(3,) float array from a geometry_msgs Point (or anything with x, y, z); finite or BadMessage."""
    x, y, z = float(msg.x), float(msg.y), float(msg.z)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise BadMessage(f"target has NaN/inf coordinates: {[x, y, z]}")
    return np.array((x, y, z))


def tension_array(msg, layout: TensionLayout = PAPER_LAYOUT) -> np.ndarray:
    """(n,) float array from a std_msgs Float64MultiArray (n = ``layout.n``); length and finiteness
    checked (not bounds)."""
    t = np.asarray(msg.data, dtype=float)
    offset = int(getattr(getattr(msg, "layout", None), "data_offset", 0) or 0)
    if offset:
        t = t[offset:]
    if t.shape != (layout.n,):
        raise BadMessage(f"expected {layout.n} tensions, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise BadMessage(f"tensions contain NaN/inf: {np.round(t, 6).tolist()}")
    return t


def joint_state_tensions(msg, layout: TensionLayout = PAPER_LAYOUT) -> np.ndarray:
    """(n,) tensions from a sensor_msgs JointState's ``effort`` (in ``layout.names`` order; with
    ``name`` given in another order it is reordered); length, names and finiteness checked (not
    bounds)."""
    t = np.asarray(msg.effort, dtype=float)
    names = list(msg.name)
    want = layout._names
    if t.shape != (layout.n,):
        raise BadMessage(f"expected {layout.n} efforts (tensions), got {t.size}")
    if names and names != want:
        if sorted(names) != sorted(want):
            raise BadMessage(f"joint names must be {', '.join(want)}, got {names}")
        t = t[[names.index(n) for n in want]]
    if not np.all(np.isfinite(t)):
        raise BadMessage(f"tensions contain NaN/inf: {np.round(t, 6).tolist()}")
    return t


def check_bounds(
    t: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    what: str = "tensions",
    layout: TensionLayout = PAPER_LAYOUT,
) -> None:
    """BadMessage unless lo <= t <= hi elementwise (per-tendon bounds, N)."""
    bad = (t < lo) | (t > hi)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BadMessage(
            f"{what}: {layout.names[i]}={t[i]:.6g} N outside "
            f"[{lo[i]:g}, {hi[i]:g}] N ({int(bad.sum())} value(s) out of bounds)"
        )


def tension_layout(layout: TensionLayout = PAPER_LAYOUT):
    """MultiArrayLayout of the tensions: [leg, tendon] row-major (the paper robot's [leg (3), tendon
    (3)]: data[3 * leg + tendon]), or one flat ``tendon`` dim (see :class:`TensionLayout`)."""
    return layout.msg_layout()


def tensions_msg(t: np.ndarray, layout: TensionLayout = PAPER_LAYOUT):
    """Float64MultiArray with the tension layout (the layout object is built once and shared)."""
    from std_msgs.msg import Float64MultiArray

    msg = Float64MultiArray(layout=layout.msg_layout())
    msg.data = t.tolist()
    return msg


def joint_state_msg(t: np.ndarray, stamp, frame_id: str, layout: TensionLayout = PAPER_LAYOUT):
    """sensor_msgs/JointState: name = the layout's tension names, effort = tensions (N)."""
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = layout._names
    msg.effort = t.tolist()
    return msg


def point_stamped_msg(p: np.ndarray, stamp, frame_id: str):
    from geometry_msgs.msg import PointStamped

    msg = PointStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in p)
    return msg


def quaternion_xyzw(R: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    k = int(np.argmax([tr, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s
    q = np.asarray(q) / np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return float(q[0]), float(q[1]), float(q[2]), float(q[3])


def pose_stamped_msg(p: np.ndarray, rotation: np.ndarray, stamp, frame_id: str):
    return pose_values_msg(pose_values(p, rotation), stamp, frame_id)


def pose_values(p: np.ndarray, rotation: np.ndarray) -> list[float]:
    """[x, y, z, qx, qy, qz, qw]: a position (3,) m and a rotation matrix as the pose's seven numbers."""
    return [float(v) for v in p] + list(quaternion_xyzw(rotation))


def pose_values_msg(v, stamp, frame_id: str):
    """geometry_msgs/PoseStamped from [x, y, z, qx, qy, qz, qw] (:func:`pose_values`)."""
    from geometry_msgs.msg import PoseStamped

    msg = PoseStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    pos, q = msg.pose.position, msg.pose.orientation
    pos.x, pos.y, pos.z, q.x, q.y, q.z, q.w = (float(a) for a in v)
    return msg


def robot_markers_msg(
    backbones: np.ndarray,
    platform_position: np.ndarray,
    stamp,
    frame_id: str,
    rod_diameter: float = 0.01,
    platform_diameter: float = 0.05,
):
    """MarkerArray for RViz: one LINE_STRIP per leg backbone (``backbones`` (legs, points, 3) m: ids
    0 .. legs - 1) and a platform disc (id = legs)."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    colours = ((0.85, 0.33, 0.1), (0.0, 0.45, 0.74), (0.47, 0.67, 0.19))
    markers = []
    backbones = np.asarray(backbones, float)
    for i, pts in enumerate(backbones):
        m = Marker()
        m.header.stamp, m.header.frame_id = stamp, frame_id
        m.ns, m.id, m.type, m.action = "pcr_legs", i, Marker.LINE_STRIP, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = rod_diameter
        m.color.r, m.color.g, m.color.b = colours[i % len(colours)]
        m.color.a = 1.0
        m.points = [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in pts]
        markers.append(m)
    m = Marker()
    m.header.stamp, m.header.frame_id = stamp, frame_id
    m.ns, m.id, m.type, m.action = "pcr_platform", len(backbones), Marker.CYLINDER, Marker.ADD
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in platform_position)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = platform_diameter
    m.scale.z = 0.005
    m.color.r = m.color.g = m.color.b = 0.6
    m.color.a = 0.8
    markers.append(m)
    return MarkerArray(markers=markers)


def diagnostic_array_msg(stamp, name: str, hardware_id: str, level: str, message: str, values: dict):
    """diagnostic_msgs/DiagnosticArray with one status; level in {'ok', 'warn', 'error'}."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    lv = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}
    status = DiagnosticStatus(level=lv[level], name=name, message=message, hardware_id=hardware_id)
    status.values = [
        KeyValue(key=str(k), value=(f"{v:.6g}" if isinstance(v, float) else str(v)))
        for k, v in values.items()
    ]
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = stamp
    return arr


class Serialized:
    """A message of fixed shape published as bytes (``Publisher.publish`` takes serialized messages):
    ``build(values, stamp)`` (a builder above) runs once with sentinel values, and each
    :meth:`encode` patches the header stamp and the n float64 values into a copy of those bytes.

    What is saved is rclpy's message conversion (figures: docs/ros.md, "Real-time behaviour"). The template is
    written by rosbags' CDR codec (little-endian CDR, the bytes a Fast DDS publication carries: checked
    in the tests against a real subscription; ``rclpy.serialization`` pads empty double sequences that
    a publication does not). If the sentinels cannot be located unambiguously, or rosbags cannot
    encode the type, ``encode`` returns the built message instead.
    """

    _SEC, _NSEC = 0x5A17C0DE, 0x3C0FFEE5

    def __init__(self, build, n_values: int, stamped: bool):
        from builtin_interfaces.msg import Time

        self._build, self._n, self._stamped = build, int(n_values), bool(stamped)
        sentinels = [(-1.0) ** i * (1.0 + i / 7.0) * 1.234567891234567e-271 for i in range(self._n)]
        stamp = Time(sec=self._SEC, nanosec=self._NSEC) if stamped else None
        raw = _cdr(build(np.asarray(sentinels), stamp))
        self._template = None
        if raw is None:
            return
        values = struct.pack(f"<{self._n}d", *sentinels)
        self._values_at = _unique(raw, values)
        self._stamp_at = _unique(raw, struct.pack("<iI", self._SEC, self._NSEC)) if stamped else 0
        if self._values_at >= 0 and self._stamp_at >= 0:
            self._template = bytes(raw)
            self._fmt = struct.Struct(f"<{self._n}d")

    def encode(self, values, stamp=None):
        """The serialized message (bytes) with ``values`` (n,) and ``stamp`` (builtin_interfaces/Time)."""
        if self._template is None:
            return self._build(np.asarray(values, float), stamp)
        buf = bytearray(self._template)
        self._fmt.pack_into(buf, self._values_at, *values)
        if self._stamped:
            struct.pack_into("<iI", buf, self._stamp_at, stamp.sec, stamp.nanosec)
        return bytes(buf)


#: rclpy primitive field types -> numpy dtypes of rosbags' arrays
_DTYPES = {
    "double": np.float64,
    "float": np.float32,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "boolean": np.bool_,
    "octet": np.uint8,
    "char": np.uint8,
}


def _cdr(msg):
    """Little-endian CDR bytes of an rclpy message, written by rosbags (None if it cannot)."""
    try:
        store = typestore()
        name = _type_name(msg)
        return bytes(store.serialize_cdr(_to_rosbags(msg, store), name))
    except Exception:  # noqa: BLE001 - any failure: no template, messages are built
        return None


@functools.lru_cache(maxsize=1)
def typestore():
    """rosbags' Jazzy message definitions, loaded once per process (the wires' templates and the bag
    recorder share it; nodes build their wires at start-up, before the heap is frozen, see
    pcr_ros.node_common)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _type_name(msg) -> str:
    return f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"


def _to_rosbags(msg, store):
    """The rosbags message equal to an rclpy message (nested messages, sequences, primitives)."""
    fields = {}
    for field, ftype in msg.get_fields_and_field_types().items():
        value = getattr(msg, field)
        base = ftype.split("<", 1)[-1].split("[", 1)[0].rstrip(">").split(",")[0]
        if hasattr(value, "get_fields_and_field_types"):
            value = _to_rosbags(value, store)
        elif ("sequence<" in ftype or "[" in ftype) and base in _DTYPES:
            value = np.asarray(value, dtype=_DTYPES[base])
        elif isinstance(value, (list, tuple)):
            value = [_to_rosbags(v, store) if hasattr(v, "get_fields_and_field_types") else v for v in value]
        fields[field] = value
    return store.types[_type_name(msg)](**fields)


def _unique(raw: bytes, pattern: bytes) -> int:
    i = raw.find(pattern)
    return i if i >= 0 and raw.rfind(pattern) == i else -1


class Wire:
    """One published message kind sent serialized (:class:`Serialized`), a template per frame_id:
    ``build(values, stamp, frame_id)`` is a builder of this module. The template of ``frame_id`` is
    built at once (a node builds its wires in its constructor: nothing is allocated later unless the
    frame changes)."""

    def __init__(self, build, n_values: int, stamped: bool = True, frame_id: str = ""):
        self._build, self._n, self._stamped, self._templates = build, int(n_values), bool(stamped), {}
        self.encode(np.zeros(self._n), _ZERO_STAMP() if stamped else None, frame_id)

    def encode(self, values, stamp=None, frame_id: str = ""):
        t = self._templates.get(frame_id)
        if t is None:
            build = self._build
            t = self._templates[frame_id] = Serialized(
                lambda v, s: build(v, s, frame_id), self._n, self._stamped
            )
        return t.encode(values, stamp)


def _ZERO_STAMP():  # noqa: N802 - a constant built on demand (builtin_interfaces is a ROS import)
    from builtin_interfaces.msg import Time

    return Time()


def tension_wire(layout: TensionLayout = PAPER_LAYOUT) -> Wire:
    """``tensions`` (std_msgs/Float64MultiArray, the tension layout) sent serialized."""
    return Wire(lambda v, _s, _f: tensions_msg(v, layout), layout.n, stamped=False)


def tension_state_wire(frame_id: str, layout: TensionLayout = PAPER_LAYOUT) -> Wire:
    """``tension_state`` / ``measured_tensions`` (sensor_msgs/JointState) sent serialized."""
    return Wire(lambda v, s, f: joint_state_msg(v, s, f, layout), layout.n, frame_id=frame_id)


def point_wire(frame_id: str) -> Wire:
    """geometry_msgs/PointStamped sent serialized."""
    return Wire(point_stamped_msg, 3, frame_id=frame_id)


def pose_wire(frame_id: str) -> Wire:
    """geometry_msgs/PoseStamped sent serialized; values from :func:`pose_values`."""
    return Wire(pose_values_msg, 7, frame_id=frame_id)

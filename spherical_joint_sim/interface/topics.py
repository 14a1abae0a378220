"""The ROS interface in one place: topic names, message types, frames, QoS and message contents.

No rclpy here: the node and ``replay`` turn these plain values into rclpy objects, the MCAP recorder
writes them as rosbag2 metadata. Topic names are relative (remappable) except ``/clock`` and
``/diagnostics``. A sample's message contents are its float64 values per topic (``VALUE_FIELDS``,
``message_values``), which ``recording.cdr`` serializes for the node and the recorder alike; stamps
are integer nanoseconds of simulation time, so ``t = 0.001 * k`` gives exactly ``k`` ms (no float
drift).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Iterator

import numpy as np

from ..core.samples import Samples

# --- names -------------------------------------------------------------------------------------

WRENCH = "wrench"
BALL_POSE = "ball_pose"
SOCKET_POSE = "socket_pose"
EXCITATION = "excitation"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
MARKERS = "markers"

#: Topics a recording of a run holds, in the order they are written for each sample.
SAMPLE_TOPICS = (WRENCH, BALL_POSE, SOCKET_POSE)          # published for every output sample
RECORDED_TOPICS = SAMPLE_TOPICS + (EXCITATION,)

WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

#: Force and torque on the ball, expressed in the socket's body axes.
SOCKET_FRAME = "socket"
#: Poses and the excitation displacement, in world axes.
WORLD_FRAME = "world"


#: rclpy's Infinite duration [ns] (QoS durations and rosbag2's offered_qos_profiles).
INFINITE_NS = 2**63 - 1


# --- QoS as plain data -------------------------------------------------------------------------
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile in rmw's own words (``rmw_qos_*_to_str`` names, durations in ns).

    A duration of 0 is ``RMW_DURATION_UNSPECIFIED``: the rmw default, infinite for Fast DDS.
    """

    history: str = "keep_last"            # keep_last | keep_all | system_default
    depth: int = 100
    reliability: str = "reliable"         # reliable | best_effort | system_default
    durability: str = "volatile"          # volatile | transient_local | system_default
    deadline_ns: int = 0
    lifespan_ns: int = 0
    liveliness: str = "automatic"         # automatic | manual_by_topic | system_default
    liveliness_lease_duration_ns: int = 0
    avoid_ros_namespace_conventions: bool = False


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the interface."""

    name: str        # as the node creates it (relative unless it starts with '/')
    type: str        # ROS 2 type name, e.g. geometry_msgs/msg/WrenchStamped
    frame_id: str    # header.frame_id ('' for headerless types)
    qos: QosSpec
    direction: str   # 'out' (published by the node) or 'in' (subscribed)


#: Sample streams: reliable, volatile, 100 deep (0.1 s at 1 kHz) so a recorder can lag briefly.
SAMPLE_QOS = QosSpec()
#: rclcpp's ClockQoS: best effort, keep last 1.
CLOCK_QOS = QosSpec(depth=1, reliability="best_effort")
DIAGNOSTICS_QOS = QosSpec(depth=10)
#: Markers: a view, not data; the latest few are enough.
MARKERS_QOS = QosSpec(depth=10)

TOPICS: dict[str, TopicSpec] = {
    WRENCH: TopicSpec(WRENCH, WRENCH_STAMPED, SOCKET_FRAME, SAMPLE_QOS, "out"),
    BALL_POSE: TopicSpec(BALL_POSE, POSE_STAMPED, WORLD_FRAME, SAMPLE_QOS, "out"),
    SOCKET_POSE: TopicSpec(SOCKET_POSE, POSE_STAMPED, WORLD_FRAME, SAMPLE_QOS, "out"),
    EXCITATION: TopicSpec(EXCITATION, VECTOR3_STAMPED, WORLD_FRAME, SAMPLE_QOS, "in"),
    CLOCK: TopicSpec(CLOCK, CLOCK_TYPE, "", CLOCK_QOS, "out"),
    DIAGNOSTICS: TopicSpec(DIAGNOSTICS, DIAGNOSTIC_ARRAY, "", DIAGNOSTICS_QOS, "out"),
    MARKERS: TopicSpec(MARKERS, MARKER_ARRAY, WORLD_FRAME, MARKERS_QOS, "out"),
}


def with_reliability(spec: QosSpec, reliability: str) -> QosSpec:
    """``spec`` with another reliability (``node.qos_reliability``); 'reliable' or 'best_effort'."""
    if reliability not in ("reliable", "best_effort"):
        raise ValueError(f"reliability must be 'reliable' or 'best_effort', got {reliability!r}")
    return QosSpec(**{**spec.__dict__, "reliability": reliability})


def basename(topic: str) -> str:
    """Last name component: ``/spherical_joint_sim/ball_pose`` -> ``ball_pose``."""
    return topic.rstrip("/").rsplit("/", 1)[-1]


# --- time --------------------------------------------------------------------------------------
def stamp_ns(t) -> np.ndarray:
    """Simulation times [s] to integer nanoseconds (int64), rounded to the nearest ns."""
    return np.rint(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def split_stamp(ns) -> tuple[np.ndarray, np.ndarray]:
    """Integer ns to builtin_interfaces/Time (sec, nanosec); negative times keep nanosec >= 0."""
    ns = np.asarray(ns, dtype=np.int64)
    return ns // 1_000_000_000, ns % 1_000_000_000


def stamp_fields(ns) -> tuple[int, int]:
    """One time in integer ns as Python ints (sec, nanosec): what a message's Time fields take."""
    return divmod(int(ns), 1_000_000_000)


def join_stamp(stamp) -> int:
    """A message's builtin_interfaces/Time (``.sec``, ``.nanosec``) as integer ns."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


# --- frames ------------------------------------------------------------------------------------
def sample_frames(world: str = WORLD_FRAME, socket: str = SOCKET_FRAME) -> dict[str, str]:
    """header.frame_id of each recorded topic: the wrench in the socket's frame, poses and the
    excitation in the world frame (the node passes its namespaced frames, e.g. cell1/world)."""
    return {WRENCH: socket, BALL_POSE: world, SOCKET_POSE: world, EXCITATION: world}


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (np.cross costs ~70 us per call on small blocks)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def _rotate(v: np.ndarray, q: np.ndarray, inverse: bool) -> np.ndarray:
    """Rotate rows of v (N,3) by unit quaternions q (N,4) (x, y, z, w), or by their inverse."""
    q = q / np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    u, w = q[..., :3], q[..., 3:]
    if inverse:
        u = -u
    uv = _cross(u, v)
    return v + 2.0 * (w * uv + _cross(u, uv))


def to_socket_axes(v_world: np.ndarray, socket_orientation: np.ndarray) -> np.ndarray:
    """World-axes vectors to the socket's body axes (rotation by the inverse orientation)."""
    return _rotate(np.asarray(v_world, float), np.asarray(socket_orientation, float), True)


def from_socket_axes(v_socket: np.ndarray, socket_orientation: np.ndarray) -> np.ndarray:
    """Socket body-axes vectors back to world axes."""
    return _rotate(np.asarray(v_socket, float), np.asarray(socket_orientation, float), False)


# --- message contents --------------------------------------------------------------------------
#: Float64 fields of each sample topic in message (and CDR) order, after the header.
VALUE_FIELDS = {
    WRENCH: ("wrench.force.x", "wrench.force.y", "wrench.force.z",
             "wrench.torque.x", "wrench.torque.y", "wrench.torque.z"),
    BALL_POSE: ("pose.position.x", "pose.position.y", "pose.position.z",
                "pose.orientation.x", "pose.orientation.y", "pose.orientation.z",
                "pose.orientation.w"),
    SOCKET_POSE: ("pose.position.x", "pose.position.y", "pose.position.z",
                  "pose.orientation.x", "pose.orientation.y", "pose.orientation.z",
                  "pose.orientation.w"),
    EXCITATION: ("vector.x", "vector.y", "vector.z"),
}


def _rotate_row(v, q, inverse: bool) -> list[float]:
    """``_rotate`` for one row in plain floats (numpy costs ~50 us per call on one row)."""
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if inverse else 1.0
    ux, uy, uz, w = sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, q[3] / norm
    cx, cy, cz = uy * v[2] - uz * v[1], uz * v[0] - ux * v[2], ux * v[1] - uy * v[0]
    dx, dy, dz = uy * cz - uz * cy, uz * cx - ux * cz, ux * cy - uy * cx
    return [v[0] + 2.0 * (w * cx + dx), v[1] + 2.0 * (w * cy + dy), v[2] + 2.0 * (w * cz + dz)]


def message_values(samples: Samples) -> dict[str, np.ndarray]:
    """Per sample topic, the (N, k) float64 values in ``VALUE_FIELDS`` order (vectorised)."""
    q_socket = samples.socket_orientation
    if len(samples) == 1:
        q = q_socket[0].tolist()
        wrench = np.array([_rotate_row(samples.force[0].tolist(), q, True)
                           + _rotate_row(samples.torque[0].tolist(), q, True)])
    else:
        wrench = np.hstack([to_socket_axes(samples.force, q_socket),
                            to_socket_axes(samples.torque, q_socket)])
    return {
        WRENCH: wrench,
        BALL_POSE: np.hstack([samples.ball_position, samples.ball_orientation]),
        SOCKET_POSE: np.hstack([samples.socket_position, samples.socket_orientation]),
        EXCITATION: np.asarray(samples.excitation, dtype=np.float64),
    }


def _xyz(v, i: int) -> dict:
    return {"x": float(v[i]), "y": float(v[i + 1]), "z": float(v[i + 2])}


def _pose(v) -> dict:
    return {"position": _xyz(v, 0),
            "orientation": {"x": float(v[3]), "y": float(v[4]), "z": float(v[5]),
                            "w": float(v[6])}}


_BODIES = {
    WRENCH: lambda v: {"wrench": {"force": _xyz(v, 0), "torque": _xyz(v, 3)}},
    BALL_POSE: lambda v: {"pose": _pose(v)},
    SOCKET_POSE: lambda v: {"pose": _pose(v)},
    EXCITATION: lambda v: {"vector": _xyz(v, 0)},
}


def _message_dict(topic: str, stamp: int, values) -> dict:
    """Plain-dict message of a sample topic from its stamp [ns] and ``VALUE_FIELDS`` values."""
    sec, nanosec = stamp_fields(stamp)
    msg = {"header": {"stamp": {"sec": sec, "nanosec": nanosec},
                      "frame_id": TOPICS[topic].frame_id}}
    msg.update(_BODIES[topic](values))
    return msg


def sample_messages(samples: Samples, i: int) -> dict[str, dict]:
    """``{topic: message dict}`` for sample ``i`` of a block (wrench, ball_pose, socket_pose,
    excitation), with the ROS field names: for tools that take plain-dict messages (mcap_ros2's
    writer); the node and the recorder write CDR (``recording.cdr``)."""
    n = len(samples)
    if not -n <= i < n:
        raise IndexError(f"sample index {i} out of range for a block of {n} samples")
    one = Samples(**{f.name: getattr(samples, f.name)[i % n:i % n + 1] for f in fields(Samples)})
    rows = message_values(one)
    stamp = int(stamp_ns(one.t)[0])
    return {topic: _message_dict(topic, stamp, rows[topic][0].tolist()) for topic in RECORDED_TOPICS}


def iter_messages(samples: Samples) -> Iterator[dict[str, dict]]:
    """``sample_messages`` of every sample of a block, in order (its one user left is a test)."""
    return (sample_messages(samples, i) for i in range(len(samples)))


# --- markers (visualization_msgs/MarkerArray as plain data) -------------------------------------
MARKER_NS = "spherical_joint"
#: Marker ids within MARKER_NS.
BALL_MARKER, SOCKET_MARKER, FORCE_MARKER = 0, 1, 2
#: RGBA: ball free / in contact, the socket shell (translucent), the force arrow.
FREE_COLOR = (0.2, 0.7, 0.3, 1.0)
CONTACT_COLOR = (0.9, 0.2, 0.1, 1.0)
SHELL_COLOR = (0.6, 0.6, 0.7, 0.3)
FORCE_COLOR = (1.0, 0.8, 0.0, 1.0)


def marker_contents(ball_position, ball_orientation, socket_position, socket_orientation, force,
                    in_contact: bool, ball_radius: float, clearance: float, force_scale: float) -> list[dict]:
    """The three markers of one sample, in world axes: the ball (diameter 2 R2, coloured by the
    contact state), the socket's inner shell (diameter 2 (R2 + clearance), translucent) and the
    force on the ball as an arrow from the contact point, ``force_scale`` metres per newton.
    Each is a dict of Marker fields (id, type name, pose, scale, color, points)."""
    bx, by, bz = (float(v) for v in ball_position)
    sx, sy, sz = (float(v) for v in socket_position)
    d = (bx - sx, by - sy, bz - sz)
    norm = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
    n = tuple(c / norm for c in d) if norm > 0 else (0.0, 0.0, 0.0)
    start = (bx + ball_radius * n[0], by + ball_radius * n[1], bz + ball_radius * n[2])
    f = [float(v) * force_scale for v in force]
    end = (start[0] + f[0], start[1] + f[1], start[2] + f[2])
    shaft = 0.2 * ball_radius
    has_force = any(v != 0.0 for v in f)
    return [
        {"id": BALL_MARKER, "type": "sphere", "position": (bx, by, bz),
         "orientation": tuple(float(v) for v in ball_orientation), "scale": (2 * ball_radius,) * 3,
         "color": CONTACT_COLOR if in_contact else FREE_COLOR, "points": []},
        {"id": SOCKET_MARKER, "type": "sphere", "position": (sx, sy, sz),
         "orientation": tuple(float(v) for v in socket_orientation),
         "scale": (2 * (ball_radius + clearance),) * 3, "color": SHELL_COLOR, "points": []},
        {"id": FORCE_MARKER, "type": "arrow", "position": (0.0, 0.0, 0.0),
         "orientation": (0.0, 0.0, 0.0, 1.0), "scale": (shaft, 2 * shaft, 2 * shaft),
         "color": FORCE_COLOR[:3] + ((1.0,) if has_force else (0.0,)), "points": [start, end]},
    ]

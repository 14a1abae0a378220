"""The joint's visualization_msgs/MarkerArray as CDR without rclpy, for recordings of ``simulate``.

The contents are the node's (``interface.topics.marker_contents``: the ball, coloured by the contact
state, the socket's inner shell of radius R2 + clearance, the force on the ball as an arrow from the
contact point); rosbags' Jazzy types serialize them. A truss of N joints gives each joint its three
markers, ids ``3 k + id`` (k = 0 .. N-1), in one array. ``MarkerTrack`` picks the samples that get a
marker at ``node.marker_rate`` of simulated time, as the node does.
"""
from __future__ import annotations

import numpy as np

from ..interface import topics as T

__all__ = ["force_scale", "joint_markers", "MarkerSerializer", "MarkerTrack"]


def force_scale(ball_radius: float, link_stiffness: float, clearance: float) -> float:
    """Arrow length per newton [m/N]: one ball radius for the link force at one clearance (Ks delta),
    the scale of the node's markers."""
    reference = link_stiffness * clearance
    return ball_radius / reference if reference > 0 else 1e-3


def joint_markers(samples, i: int, scene) -> list[list[dict]]:
    """The markers of sample ``i`` of a block, per joint (one joint: the cell), as the node draws them."""
    scale = force_scale(scene["joint.ball_radius"], scene["ball.link_stiffness"], scene["joint.clearance"])
    return [T.marker_contents(samples.ball_position[i], samples.ball_orientation[i], samples.socket_position[i],
                              samples.socket_orientation[i], samples.force[i],
                              bool(samples.penetration[i] >= 0.0), scene["joint.ball_radius"],
                              scene["joint.clearance"], scale)]


class MarkerSerializer:
    """MarkerArray payloads (CDR, little endian) of the markers of each joint of one sample."""

    TYPES = {"sphere": "SPHERE", "arrow": "ARROW"}

    def __init__(self, frame_id: str):
        from ..interface.msgdefs import jazzy_typestore
        self.store = jazzy_typestore()
        self.types = self.store.types
        self.frame_id = frame_id

    def payload(self, stamp_ns: int, joints: list[list[dict]]) -> bytes:
        """``joints``: per joint the markers of ``topics.marker_contents``; the array's CDR bytes."""
        ty = self.types
        sec, nanosec = T.stamp_fields(stamp_ns)
        header = ty["std_msgs/msg/Header"](ty["builtin_interfaces/msg/Time"](sec, nanosec), self.frame_id)
        blank = ty["std_msgs/msg/Header"](ty["builtin_interfaces/msg/Time"](0, 0), "")    # (as rclpy's)
        Marker, V3, P = ty["visualization_msgs/msg/Marker"], ty["geometry_msgs/msg/Vector3"], ty["geometry_msgs/msg/Point"]
        markers = []
        for k, contents in enumerate(joints):
            for c in contents:
                pose = ty["geometry_msgs/msg/Pose"](P(*c["position"]), ty["geometry_msgs/msg/Quaternion"](*c["orientation"]))
                markers.append(Marker(
                    header=header, ns=T.MARKER_NS, id=3 * k + c["id"], type=getattr(Marker, self.TYPES[c["type"]]),
                    action=Marker.ADD, pose=pose, scale=V3(*c["scale"]),
                    color=ty["std_msgs/msg/ColorRGBA"](*c["color"]),
                    lifetime=ty["builtin_interfaces/msg/Duration"](0, 0), frame_locked=False,
                    points=[P(*p) for p in c["points"]], colors=[], texture_resource="",
                    texture=ty["sensor_msgs/msg/CompressedImage"](blank, "", np.empty(0, dtype=np.uint8)),
                    uv_coordinates=[], text="", mesh_resource="",
                    mesh_file=ty["visualization_msgs/msg/MeshFile"]("", np.empty(0, dtype=np.uint8)),
                    mesh_use_embedded_materials=False))
        message = ty[T.MARKER_ARRAY](markers)
        return bytes(self.store.serialize_cdr(message, T.MARKER_ARRAY))


class MarkerTrack:
    """Which samples get a marker: the first at t = 0, then the first at or after each 1/``rate`` of
    simulated time (the node's rule, without its wall-clock bound); 0 = none."""

    def __init__(self, rate: float):
        self.every_ns = int(round(1e9 / rate)) if rate > 0 else 0
        self.next_ns = 0

    def due(self, stamps_ns: np.ndarray) -> list[int]:
        """Indices into ``stamps_ns`` (a block's, in time order) of the samples that get a marker."""
        out = []
        if not self.every_ns:
            return out
        i = int(np.searchsorted(stamps_ns, self.next_ns))
        while i < len(stamps_ns):
            out.append(i)
            self.next_ns = int(stamps_ns[i]) + self.every_ns
            i = int(np.searchsorted(stamps_ns, self.next_ns, side="left"))
        return out

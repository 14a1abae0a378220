"""``markers``: visualization_msgs/MarkerArray of the joint (ball, socket shell, force arrow) from a
sample, for Foxglove's 3D panel and RViz. The contents are plain data (``topics.marker_contents``)."""
from __future__ import annotations

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ..interface import topics as T

_TYPES = {"sphere": Marker.SPHERE, "arrow": Marker.ARROW}


def force_scale(scene) -> float:
    """Arrow length per newton [m/N]: one ball radius for the link force at one clearance (Ks delta)."""
    reference = scene["ball.link_stiffness"] * scene["joint.clearance"]
    return scene["joint.ball_radius"] / reference if reference > 0 else 1e-3


class MarkerPublisher:
    """Builds the MarkerArray once (its three markers are updated in place) and publishes it."""

    def __init__(self, publisher, frame_id: str):
        self.publisher = publisher
        self.msg = MarkerArray()
        for marker_id in (T.BALL_MARKER, T.SOCKET_MARKER, T.FORCE_MARKER):
            m = Marker(ns=T.MARKER_NS, id=marker_id, action=Marker.ADD)
            m.header.frame_id = frame_id
            m.color = ColorRGBA()
            self.msg.markers.append(m)
        self.msg.markers[T.FORCE_MARKER].points = [Point(), Point()]

    def publish(self, samples, i: int, scene) -> None:
        """Markers of sample ``i`` of a block (stamped with its simulation time)."""
        contents = T.marker_contents(
            samples.ball_position[i], samples.ball_orientation[i], samples.socket_position[i],
            samples.socket_orientation[i], samples.force[i], bool(samples.penetration[i] >= 0.0),
            scene["joint.ball_radius"], scene["joint.clearance"], force_scale(scene))
        sec, nanosec = T.stamp_fields(T.stamp_ns(samples.t[i]))
        for m, c in zip(self.msg.markers, contents):
            m.header.stamp.sec, m.header.stamp.nanosec = sec, nanosec
            m.type = _TYPES[c["type"]]
            p, q = m.pose.position, m.pose.orientation
            p.x, p.y, p.z = c["position"]
            q.x, q.y, q.z, q.w = c["orientation"]
            m.scale.x, m.scale.y, m.scale.z = c["scale"]
            m.color.r, m.color.g, m.color.b, m.color.a = c["color"]
            for point, (x, y, z) in zip(m.points, c["points"]):
                point.x, point.y, point.z = x, y, z
        self.publisher.publish(self.msg)

"""rclpy objects from the interface's plain data: QoS profiles and message classes (node and replay)."""
from __future__ import annotations

import importlib

from rclpy.duration import Duration, Infinite
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from ..interface import topics as T
from ..interface.topics import INFINITE_NS


def _policy(enum, name: str):
    try:
        return enum.get_from_short_key(name)
    except KeyError:                            # 'unknown' and names this rclpy lacks
        return enum.SYSTEM_DEFAULT


def _duration(ns: int) -> Duration:
    return Infinite if ns >= INFINITE_NS else Duration(nanoseconds=ns)


def rclpy_qos(spec: T.QosSpec, default_depth: int = 10) -> QoSProfile:
    """An rclpy ``QoSProfile`` from a plain ``topics.QosSpec`` (node and replay share this)."""
    history = spec.history if spec.history in ("keep_last", "keep_all") else "keep_last"
    depth = spec.depth if spec.depth > 0 else default_depth
    return QoSProfile(
        history=_policy(HistoryPolicy, history), depth=depth,
        reliability=_policy(ReliabilityPolicy, spec.reliability),
        durability=_policy(DurabilityPolicy, spec.durability),
        deadline=_duration(spec.deadline_ns), lifespan=_duration(spec.lifespan_ns),
        liveliness=_policy(LivelinessPolicy, spec.liveliness),
        liveliness_lease_duration=_duration(spec.liveliness_lease_duration_ns),
        avoid_ros_namespace_conventions=spec.avoid_ros_namespace_conventions)


def message_class(type_name: str):
    """``geometry_msgs/msg/PoseStamped`` -> the Python message class."""
    try:
        package, kind, name = type_name.split("/")
        return getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise LookupError(f"message type {type_name!r} is not available here: {exc}") from None

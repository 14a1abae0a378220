"""QoS profiles in rosbag2's ``offered_qos_profiles`` YAML (metadata version 9), and back.

rosbag2 Jazzy writes the channel metadata ``offered_qos_profiles`` with yaml-cpp: a block list of
block maps, rmw's string names (``keep_last``, ``reliable``, ...) and durations as ``{sec, nsec}``.
``yaml.safe_dump`` of the same plain data gives the same text (a test pins it byte for byte).
"""
from __future__ import annotations

import yaml

from ..interface import topics as T

__all__ = ["qos_to_data", "qos_to_yaml", "qos_from_yaml"]

INFINITE_NS = T.INFINITE_NS

# rmw enum values, for rosbag2 metadata versions < 9 which store integers.
_HISTORY = ["system_default", "keep_last", "keep_all", "unknown"]
_RELIABILITY = ["system_default", "reliable", "best_effort", "unknown", "best_available"]
_DURABILITY = ["system_default", "transient_local", "volatile", "unknown", "best_available"]
_LIVELINESS = ["system_default", "automatic", "deprecated", "manual_by_topic", "unknown",
               "best_available"]


def _duration(ns: int) -> dict[str, int]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def qos_to_data(q: T.QosSpec) -> dict:
    """One profile as rosbag2 metadata version 9 nests it (plain data, rosbag2's key order)."""
    return {"history": q.history, "depth": int(q.depth), "reliability": q.reliability,
            "durability": q.durability, "deadline": _duration(q.deadline_ns),
            "lifespan": _duration(q.lifespan_ns), "liveliness": q.liveliness,
            "liveliness_lease_duration": _duration(q.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions)}


def qos_to_yaml(profiles: list[T.QosSpec]) -> str:
    """``offered_qos_profiles`` text exactly as rosbag2 Jazzy (version 9, yaml-cpp Dump) writes it
    (block style, no trailing newline)."""
    if not profiles:
        return ""
    return yaml.safe_dump([qos_to_data(q) for q in profiles], sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def qos_from_yaml(text: str) -> list[T.QosSpec]:
    """Parse ``offered_qos_profiles`` (rosbag2 version 9 strings or older integer enums)."""
    if not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise ValueError(f"offered_qos_profiles is not a YAML list: {text[:80]!r}")

    def name(value, names: list[str]) -> str:
        return names[value] if isinstance(value, int) and 0 <= value < len(names) else str(value)

    def ns(d) -> int:
        return min(INFINITE_NS, int(d["sec"]) * 1_000_000_000 + int(d["nsec"]))

    return [T.QosSpec(history=name(p["history"], _HISTORY), depth=int(p["depth"]),
                      reliability=name(p["reliability"], _RELIABILITY),
                      durability=name(p["durability"], _DURABILITY),
                      deadline_ns=ns(p["deadline"]), lifespan_ns=ns(p["lifespan"]),
                      liveliness=name(p["liveliness"], _LIVELINESS),
                      liveliness_lease_duration_ns=ns(p["liveliness_lease_duration"]),
                      avoid_ros_namespace_conventions=bool(p["avoid_ros_namespace_conventions"]))
            for p in items]

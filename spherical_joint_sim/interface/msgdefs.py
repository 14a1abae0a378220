"""Full ``ros2msg`` schema texts, exactly as rosbag2 Jazzy writes them, and their type hashes.

rosbag2 (``LocalMessageDefinitionSource::get_full_text``) concatenates the type's ``.msg`` file and,
depth first in sorted order, each dependency once, introduced by a line of 80 ``=`` and
``MSG: pkg/Name``. The ``.msg`` texts below are copies of the Jazzy files (geometry_msgs 5.3.6),
embedded so that recording needs no ROS share directory; ``test/test_recording.py`` compares the
full texts with those built from the installed files and checks that they define the same fields
as rosbags' Jazzy typestore.

The ``RIHS01_`` type description hashes (rosbag2's ``topic_type_hash``) of these types are kept
as values (``RECORDED_TYPE_HASHES``; a test holds them to rosbags'
``get_typestore(Stores.ROS2_JAZZY).hash_rihs01``); other types' come from rosbags. The texts are not taken from rosbags' ``generate_msgdef``: it writes a
different, equivalent text (comments and blank lines dropped, every type name fully qualified,
``float64 w 1``'s default value dropped, dependencies in order of first use rather than sorted),
which every reader here accepts (rosbags, mcap_ros2, our reader: they parse the fields) but which
is not what rosbag2 writes and what ``ros2 bag`` users diff against; the copies stay.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import Callable

_TYPE_RE = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
               "int32", "uint32", "int64", "uint64", "string"}
DELIMITER = "=" * 80 + "\n"


def _split(type_name: str) -> tuple[str, str]:
    match = _TYPE_RE.match(type_name)
    if match is None:
        raise ValueError(f"message type name {type_name!r} not understood")
    return match[1], match[2]


def msg_files_in(share: Path) -> Callable[[str], str]:
    """``type name -> .msg text`` read from one ``share`` directory (``<pkg>/msg/<Name>.msg``)."""
    def read(type_name: str) -> str:
        package, name = _split(type_name)
        path = Path(share) / package / "msg" / f"{name}.msg"
        try:
            return path.read_text()
        except OSError as exc:
            raise FileNotFoundError(f"no .msg definition of {type_name} at {path}: {exc}") from None
    return read


def _dependencies(text: str, package: str) -> list[str]:
    found = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        name = match[1]
        if name not in _PRIMITIVES:
            found.add(name if "/" in name else f"{package}/{name}")
    return sorted(found)


def full_text(type_name: str, msg_text: Callable[[str], str]) -> str:
    """rosbag2's full message definition of ``type_name`` (``.msg`` texts from ``msg_text``)."""
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"message definition of {type_name} nests too deep")
        text = msg_text(name)
        out = text
        for dep in _dependencies(text, _split(name)[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    return expand(type_name, 50)


#: The ``.msg`` files (Jazzy) the definitions are built from, by ``pkg/Name``.
_MSG_FILES: dict[str, str] = {
    'geometry_msgs/WrenchStamped': (
        '# A wrench with reference coordinate frame and timestamp\n'
        '\n'
        'std_msgs/Header header\n'
        'Wrench wrench\n'
    ),
    'geometry_msgs/Wrench': (
        '# This represents force in free space, separated into its linear and angular parts.\n'
        '\n'
        'Vector3  force\n'
        'Vector3  torque\n'
    ),
    'geometry_msgs/Vector3': (
        '# This represents a vector in free space.\n'
        '\n'
        '# This is semantically different than a point.\n'
        '# A vector is always anchored at the origin.\n'
        '# When a transform is applied to a vector, only the rotational component is applied.\n'
        '\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n'
    ),
    'geometry_msgs/PoseStamped': (
        '# A Pose with reference coordinate frame and timestamp\n'
        '\n'
        'std_msgs/Header header\n'
        'Pose pose\n'
    ),
    'geometry_msgs/Pose': (
        '# A representation of pose in free space, composed of position and orientation.\n'
        '\n'
        'Point position\n'
        'Quaternion orientation\n'
    ),
    'geometry_msgs/Point': (
        '# This contains the position of a point in free space\n'
        'float64 x\n'
        'float64 y\n'
        'float64 z\n'
    ),
    'geometry_msgs/Quaternion': (
        '# This represents an orientation in free space in quaternion form.\n'
        '\n'
        'float64 x 0\n'
        'float64 y 0\n'
        'float64 z 0\n'
        'float64 w 1\n'
    ),
    'geometry_msgs/Vector3Stamped': (
        '# This represents a Vector3 with reference coordinate frame and timestamp\n'
        '\n'
        '# Note that this follows vector semantics with it always anchored at the origin,\n'
        '# so the rotational elements of a transform are the only parts applied when transforming.\n'
        '\n'
        'std_msgs/Header header\n'
        'Vector3 vector\n'
    ),
    'std_msgs/Header': (
        '# Standard metadata for higher-level stamped data types.\n'
        '# This is generally used to communicate timestamped data\n'
        '# in a particular coordinate frame.\n'
        '\n'
        '# Two-integer timestamp that is expressed as seconds and nanoseconds.\n'
        'builtin_interfaces/Time stamp\n'
        '\n'
        '# Transform frame with which this data is associated.\n'
        'string frame_id\n'
    ),
    'builtin_interfaces/Time': (
        '# This message communicates ROS Time defined here:\n'
        '# https://design.ros2.org/articles/clock_and_time.html\n'
        '\n'
        '# The seconds component, valid over all int32 values.\n'
        'int32 sec\n'
        '\n'
        '# The nanoseconds component, valid in the range [0, 1e9), to be added to the seconds component. \n'
        '# e.g.\n'
        '# The time -1.7 seconds is represented as {sec: -2, nanosec: 3e8}\n'
        '# The time 1.7 seconds is represented as {sec: 1, nanosec: 7e8}\n'
        'uint32 nanosec\n'
    ),
    'rosgraph_msgs/Clock': (
        '# This message communicates the current time.\n'
        '#\n'
        '# For more information, see https://design.ros2.org/articles/clock_and_time.html.\n'
        'builtin_interfaces/Time clock\n'
    ),
}


def _embedded(type_name: str) -> str:
    try:
        return _MSG_FILES["/".join(_split(type_name))]
    except KeyError:
        raise LookupError(f"no embedded .msg definition of {type_name}") from None


#: Full ``ros2msg`` definition text per type (Jazzy), as rosbag2 writes it into schemas.
DEFINITIONS: dict[str, str] = {name: full_text(name, _embedded) for name in (
    'geometry_msgs/msg/WrenchStamped',
    'geometry_msgs/msg/PoseStamped',
    'geometry_msgs/msg/Vector3Stamped',
    'rosgraph_msgs/msg/Clock',
)}


#: The ``RIHS01_`` hashes of ``DEFINITIONS``' types, as rosbag2 Jazzy writes them. Kept as values so
#: that recording builds no typestore (~0.2 s a process); a test holds them to rosbags' ``hash_rihs01``
#: (and, where ROS is installed, to the type description files).
RECORDED_TYPE_HASHES: dict[str, str] = {
    "geometry_msgs/msg/WrenchStamped":
        "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/Vector3Stamped":
        "RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a",
    "rosgraph_msgs/msg/Clock":
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
}


@functools.cache
def jazzy_typestore():
    """rosbags' Jazzy typestore, built once per process (~0.2 s: only when it is asked for)."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


@functools.cache
def type_hash(type_name: str) -> str:
    """The ``RIHS01_`` type description hash of a Jazzy message type (``RECORDED_TYPE_HASHES``, else
    rosbags computes it)."""
    if type_name in RECORDED_TYPE_HASHES:
        return RECORDED_TYPE_HASHES[type_name]
    try:
        return jazzy_typestore().hash_rihs01(type_name)
    except KeyError:
        raise LookupError(f"no Jazzy message type {type_name}") from None


@functools.cache
def definition(type_name: str) -> str:
    """The ros2msg schema text of a type: rosbag2's own text for the types the recordings always
    carry (``DEFINITIONS``), else the one rosbags generates from its Jazzy store (every reader accepts
    it; it differs from rosbag2's in comments and qualified names, see above)."""
    if type_name in DEFINITIONS:
        return DEFINITIONS[type_name]
    try:
        return jazzy_typestore().generate_msgdef(type_name, ros_version=2)[0]
    except KeyError:
        raise LookupError(f"no Jazzy message type {type_name}") from None


def type_hashes() -> dict[str, str]:
    """``type_hash`` of every type in ``DEFINITIONS``."""
    return {name: type_hash(name) for name in DEFINITIONS}


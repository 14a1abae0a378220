"""The parameter bridge: the parameter table as ROS parameters, and ROS values back to Python.

Every name of ``core.parameters.PARAMETERS`` plus the node's ROS-only parameters (``ROS_ONLY``) is
declared with a descriptor (range, unit, read-only) and a value: no parameter is ever declared
without one, so GetParameters (``ros2 param dump``, rqt_reconfigure) answers for every name.

Only public rclpy API is used. The values come from rclpy (``declare_parameter`` applies the
``--params-file`` / ``-p`` overrides); the *names* given on the command line, needed to refuse a
misspelt one, are read from the arguments by :func:`override_names` (rclpy has no public reader
of its overrides, and ``automatically_declare_parameters_from_overrides`` fails on an empty list
``-p excitation.arma_ma:=[]``, which arrives untyped).
"""
from __future__ import annotations

import difflib
import re
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.parameters import (PARAMETERS, ParameterError, ParamSpec, coerce, flatten, load_yaml,
                               ros_parameters_from_file)
from ..core.scene import Scene

_ROS_TYPE = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
             "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
             "vec3": Parameter.Type.DOUBLE_ARRAY, "floats": Parameter.Type.DOUBLE_ARRAY}

#: Parameters rclpy itself declares or reads; not ours to check.
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PREFIXES = ("qos_overrides.",)

QOS_RELIABILITY = ("reliable", "best_effort")

#: Parameters only the ROS node has (the offline tools do not need them). Names as in the README;
#: once ``core.parameters.PARAMETERS`` holds a name, the table's entry is used and this one ignored.
#: ``node.world_frame: ''`` means the namespace-aware default (:func:`default_world_frame`).
_ROS_ONLY_SPECS = [
    ParamSpec("node.marker_rate", "float", 10.0,
              "rate of the visualization_msgs/MarkerArray on 'markers' (0 = off)", "Hz",
              low=0.0, high=1.0e4),
    ParamSpec("node.qos_reliability", "str", "reliable",
              "reliability of the sample topics (wrench, ball_pose, socket_pose, markers): reliable "
              "(every sample reaches a recorder or lockstep client) or best_effort (sensor-like)",
              choices=QOS_RELIABILITY),
    ParamSpec("node.world_frame", "str", "",
              "frame_id of the markers ('' = 'world' prefixed by the node's namespace, e.g. cell1/world)"),
    ParamSpec("node.socket_frame", "str", "",
              "frame_id of the wrench ('' = 'socket' prefixed by the node's namespace)"),
]
#: The node-only names, wherever their spec lives (``declare_all`` returns their values).
NODE_ONLY_NAMES = tuple(s.name for s in _ROS_ONLY_SPECS)
ROS_ONLY: dict[str, ParamSpec] = {s.name: s for s in _ROS_ONLY_SPECS if s.name not in PARAMETERS}
#: Everything the node declares.
TABLE: dict[str, ParamSpec] = {**PARAMETERS, **ROS_ONLY}


# ---- descriptors and values ----------------------------------------------------------------------
def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """The ROS parameter descriptor of a parameter (range, unit, read-only, choices)."""
    unit = f" [{spec.unit}]" if spec.unit else ""
    constraints = [spec.range_text()] if spec.choices or spec.low_open else []
    if spec.kind == "vec3":
        constraints.append("3 components [x, y, z]")
    constraints.append("changes take effect at the next step" if spec.runtime
                       else "read-only while running (restart to change)")
    d = ParameterDescriptor(description=spec.description + unit,
                            additional_constraints="; ".join(constraints),
                            read_only=not spec.runtime)
    if spec.kind == "float" and spec.low is not None and spec.high is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
    if spec.kind == "int" and spec.low is not None and spec.high is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high))]
    return d


def python_value(spec: ParamSpec, param: Parameter):
    """A ROS parameter's value for ``coerce``: arrays as lists, an untyped empty list as []."""
    if param.type_ == Parameter.Type.NOT_SET and spec.kind in ("vec3", "floats"):
        return []          # `arma_ma: []` in a params file arrives without a type
    value = param.value
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__len__") else value


def as_ros_type(spec: ParamSpec, param: Parameter) -> Parameter:
    """Integers given for a float parameter (``-p joint.clearance:=1``), integer or empty lists for a
    float list, become doubles; anything else is left for validation to refuse."""
    want = _ROS_TYPE[spec.kind]
    if param.type_ == want:
        return param
    if want == Parameter.Type.DOUBLE and param.type_ == Parameter.Type.INTEGER:
        return Parameter(param.name, want, float(param.value))
    if want == Parameter.Type.DOUBLE_ARRAY and param.type_ != Parameter.Type.NOT_SET:
        value = python_value(spec, param)
        if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
            return Parameter(param.name, want, [float(v) for v in value])
    return param


# ---- names -----------------------------------------------------------------------------------------
def did_you_mean(name: str, known: Iterable[str] = TABLE) -> str:
    """`` (did you mean 'joint.clearance'?)`` for a near miss, else ''."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown_message(name: str) -> str:
    return (f"{name} is not a parameter of this node{did_you_mean(name)}; "
            "the parameters are listed in docs/parameters.md")


def is_rclpy_parameter(name: str) -> bool:
    return name in RCLPY_PARAMETERS or name.startswith(RCLPY_PREFIXES)


def _ros_args(argv: Sequence[str]) -> list[list[str]]:
    """The ``--ros-args ... [--]`` groups of a command line."""
    groups, current = [], None
    for arg in argv:
        if arg == "--ros-args":
            current = []
            groups.append(current)
        elif arg == "--" and current is not None:
            current = None
        elif current is not None:
            current.append(arg)
    return groups


def _node_matches(key: str, fqn: str) -> bool:
    """rcl's node match of a params-file key: the fully qualified name (a key without a leading '/'
    is taken from the root, as rcl does), ``*`` one name token, ``**`` any number of them."""
    key = key if key.startswith("/") else "/" + key
    if "*" not in key:
        return key == fqn
    pattern = "".join("(/[^/]+)*" if part == "**" else "/" + re.escape(part).replace(r"\*", "[^/]+")
                      for part in key.split("/")[1:])
    return re.fullmatch(pattern, fqn) is not None


def override_names(argv: Sequence[str], fqn: str) -> dict[str, str]:
    """Parameter names set for node ``fqn`` on a command line (``--params-file F`` sections that
    apply to ``fqn``, ``-p n:=v``), each with where it was given. Files that cannot be read are
    left to rcl, which refuses them before the node exists."""
    names: dict[str, str] = {}
    for group in _ros_args(argv):
        it = iter(group)
        for arg in it:
            if arg == "--params-file":
                path = next(it, "")
                try:
                    with open(path) as stream:
                        doc = yaml.safe_load(stream)
                except (OSError, yaml.YAMLError):
                    continue
                for key, section in (doc or {}).items() if isinstance(doc, Mapping) else ():
                    if (isinstance(key, str) and isinstance(section, Mapping)
                            and isinstance(section.get("ros__parameters"), Mapping)
                            and _node_matches(key, fqn)):
                        for name in flatten(section["ros__parameters"]):
                            names.setdefault(name, f"parameters file {path}")
            elif arg in ("-p", "--param"):
                rule = next(it, "")
                names[rule.partition(":=")[0]] = f"-p {rule}"      # -p applies to every node
    return names


# ---- before rclpy.init ---------------------------------------------------------------------------
def _list_problem(value) -> str | None:
    """Why rcl refuses a list value (it needs items of one type: bool, int, float or str), or None."""
    if not isinstance(value, list) or not value:
        return None
    kinds = {type(v) for v in value}
    if len(kinds) == 1 and kinds <= {bool, int, float, str}:
        return None
    if kinds == {int, float}:
        shown = ", ".join(repr(float(v)) for v in value)
        return f"mixes integers and floats in a list {value!r}: write [{shown}]"
    return f"list {value!r} has items of different or unsupported types (rcl needs one of bool, int, float, str)"


def _file_problems(path: str) -> None:
    """ParameterError for a params file rcl would refuse (or that would give the node nothing).
    The file is read once; ``ros_parameters_from_file`` names what is wrong when no section is
    usable (the core matches the node's default name only; rcl also applies '/ns/name' and globs,
    so any ``ros__parameters`` map will do)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
        doc = load_yaml(text)
    except Exception:                           # missing, a directory, not UTF-8, not YAML: below
        text = doc = None
    sections = {key: section["ros__parameters"] for key, section in doc.items()
                if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"), Mapping)
                } if isinstance(doc, Mapping) else {}
    if not sections:
        if text is not None and not text.strip():
            raise ParameterError(f"parameters file {path!r} is empty")
        ros_parameters_from_file(path)          # raises, naming the problem
    for key, params in sections.items():
        for name, value in flatten(params).items():
            problem = _list_problem(value)
            if problem is not None:
                raise ParameterError(f"parameters file {path!r}: {key}: {name} {problem}")


def check_command_line(argv: Sequence[str]) -> None:
    """What rcl would refuse in ``rclpy.init`` with an RCLError traceback, as one ParameterError
    naming the file or parameter: a params file that is missing, not a file, not UTF-8 YAML,
    empty or without any ``ros__parameters`` section; a list that mixes types (``-p
    excitation.direction:=[0, 0.5, 1]``) in a file or a ``-p``."""
    for group in _ros_args(argv):
        it = iter(group)
        for arg in it:
            if arg == "--params-file":
                path = next(it, None)
                if path is None:
                    raise ParameterError("--params-file needs a file name")
                _file_problems(path)
            elif arg in ("-p", "--param"):
                rule = next(it, None)
                if rule is None or ":=" not in rule:
                    raise ParameterError(f"-p {rule or ''}: expected name:=value")
                name, _, text = rule.partition(":=")
                try:
                    value = load_yaml(text)
                except yaml.YAMLError as exc:
                    raise ParameterError(f"-p {rule}: the value is not valid YAML: {' '.join(str(exc).split())}") from None
                problem = _list_problem(value)
                if problem is not None:
                    raise ParameterError(f"-p {rule}: {name} {problem}")


# ---- declaring ------------------------------------------------------------------------------------
def default_world_frame(namespace: str, frame: str = "world") -> str:
    """``world`` at the root, ``cell1/world`` in namespace ``/cell1`` (two cells do not collide);
    likewise for the socket's frame."""
    ns = namespace.strip("/")
    return f"{ns}/{frame}" if ns else frame


def _read_override(node: Node, name: str, spec: ParamSpec) -> Parameter:
    """The value rclpy holds for ``name`` (override or the table's default), in whatever type it was
    given: declared with dynamic typing to read it, then undeclared (public API only)."""
    default = spec.default if spec.default != [] else None
    param = node.declare_parameter(name, default, ParameterDescriptor(dynamic_typing=True))
    node.undeclare_parameter(name)
    return param


def declare_all(node: Node, argv: Sequence[str] | None = None) -> tuple[Scene, dict[str, Any]]:
    """Declare every parameter of ``TABLE`` with its descriptor and its value (override or default);
    validate the scene as a whole. Returns the scene and the values of ``NODE_ONLY_NAMES`` (from
    ``ROS_ONLY`` or, once the table has them, from the scene).
    Raises ``ParameterError`` naming a misspelt or invalid parameter."""
    argv = sys.argv if argv is None else argv
    given = override_names(argv, node.get_fully_qualified_name())
    unknown = sorted(n for n in given if n not in TABLE and not is_rclpy_parameter(n))
    if unknown:
        raise ParameterError("; ".join(f"{n} (from {given[n]}) is not a parameter of this node"
                                       f"{did_you_mean(n)}" for n in unknown)
                             + " (the parameters are listed in docs/parameters.md)")
    raw = {name: _read_override(node, name, spec) for name, spec in TABLE.items()}
    values = {name: python_value(TABLE[name], as_ros_type(TABLE[name], p)) for name, p in raw.items()}
    scene = Scene.from_parameters({n: v for n, v in values.items() if n in PARAMETERS})
    effective = {**scene.values, **{name: coerce(ROS_ONLY[name], values[name]) for name in ROS_ONLY}}
    if not effective["node.world_frame"]:
        effective["node.world_frame"] = default_world_frame(node.get_namespace())
    if not effective["node.socket_frame"]:
        effective["node.socket_frame"] = default_world_frame(node.get_namespace(), "socket")
    ros = {name: effective[name] for name in NODE_ONLY_NAMES}
    # rclpy types a declared value from the value, and an empty list reads as a byte array: an
    # empty float list is declared as a double array and then set (public API), which rclpy only
    # allows on a parameter that is not read-only; the node's own check still refuses to change it.
    empty = [n for n in TABLE if effective[n] == [] and TABLE[n].kind in ("vec3", "floats")]
    node.declare_parameters("", [(name, effective[name], descriptor(TABLE[name]))
                                 for name in TABLE if name not in empty], ignore_override=True)
    for name in empty:
        d = descriptor(TABLE[name])
        d.read_only = False
        node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, d, ignore_override=True)
        result = node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])])[0]
        if not result.successful:
            raise ParameterError(f"{name}: could not be set to []: {result.reason}")
    return scene, ros


def split_changes(params: Sequence[Parameter]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run-time changes as (scene changes, ROS-only changes); ``ParameterError`` names the first
    parameter that is unknown (with a suggestion), read-only, or being deleted. rclpy's own
    parameters (``use_sim_time``) are left to rclpy."""
    scene, ros = {}, {}
    for p in params:
        spec = TABLE.get(p.name)
        if spec is None and is_rclpy_parameter(p.name):
            continue                                  # rclpy's own (use_sim_time): rclpy acts on it
        if spec is None:
            raise ParameterError(unknown_message(p.name))
        if p.type_ == Parameter.Type.NOT_SET:
            raise ParameterError(f"{p.name} cannot be deleted (every parameter of this node has a value)")
        if not spec.runtime:
            raise ParameterError(f"{p.name} cannot change while running (restart with the new value)")
        value = python_value(spec, p)
        if p.name in PARAMETERS:
            scene[p.name] = value
        else:
            ros[p.name] = coerce(spec, value)
    return scene, ros


def pre_set(params: Sequence[Parameter]) -> list[Parameter]:
    """Run-time sets: ints for floats (``ros2 param set ... joint.clearance 1``) become doubles."""
    return [as_ros_type(TABLE[p.name], p) if p.name in TABLE else p for p in params]

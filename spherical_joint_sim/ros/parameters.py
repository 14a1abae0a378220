"""The parameter bridge: the command line read once, the parameter table as ROS parameters, ROS
values back to Python.

``parse_command_line`` reads the node's ``--ros-args`` before ``rclpy.init``: every
``--params-file`` is read and checked once by the core (``core.parameters.read_parameters_file``,
the reader ``simulate --params`` uses too) and taken out of the arguments rcl gets, so rcl never
parses it; ``-p`` rules stay for rcl (``use_sim_time`` and the like are rclpy's) and are read here
as well. Once the node exists, ``declare_all`` takes, for its fully qualified name, the sections
that apply (``ParametersFile.values_for``) and the ``-p`` values in command-line order (later
wins), refuses unknown names with a suggestion, validates the scene as a whole and declares each
parameter once, with its descriptor and its value (public rclpy API only).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import yaml
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.parameters import (PARAMETERS, ParameterError, ParametersFile, ParamSpec, load_yaml,
                               mixed_list_problem, read_parameters_file)
from ..core.scene import Scene

_ROS_TYPE = {"float": Parameter.Type.DOUBLE, "int": Parameter.Type.INTEGER,
             "bool": Parameter.Type.BOOL, "str": Parameter.Type.STRING,
             "vec3": Parameter.Type.DOUBLE_ARRAY, "floats": Parameter.Type.DOUBLE_ARRAY}

#: Parameters rclpy itself declares or reads; not ours to check.
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
RCLPY_PREFIXES = ("qos_overrides.",)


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
        return []          # `arma_ma: []` arrives without a type
    value = param.value
    return list(value) if not isinstance(value, (str, bytes)) and hasattr(value, "__len__") else value


def as_ros_type(spec: ParamSpec, param: Parameter) -> Parameter:
    """Integers given for a float parameter (``ros2 param set ... joint.clearance 1``), integer or
    empty lists for a float list, become doubles; anything else is left for validation to refuse."""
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
def did_you_mean(name: str, known: Iterable[str] = PARAMETERS) -> str:
    """`` (did you mean 'joint.clearance'?)`` for a near miss, else ''."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def unknown_message(name: str) -> str:
    return (f"{name} is not a parameter of this node{did_you_mean(name)}; "
            "the parameters are listed in docs/parameters.md")


def is_rclpy_parameter(name: str) -> bool:
    return name in RCLPY_PARAMETERS or name.startswith(RCLPY_PREFIXES)


def _rcl_list_problem(value) -> str | None:
    """Why rcl refuses a ``-p`` list (it needs items of one type: bool, int, float or str), or None."""
    if not isinstance(value, list) or not value:
        return None
    kinds = {type(v) for v in value}
    if len(kinds) == 1 and kinds <= {bool, int, float, str}:
        return None
    return mixed_list_problem(value) or (f"list {value!r} has items of different or unsupported types "
                                         "(rcl needs one of bool, int, float, str)")


def _parse_rule(rule: str | None) -> tuple[str, Any]:
    """``-p name:=value`` as (name, value), the value read as rcl reads it (YAML 1.2 numbers)."""
    if rule is None or ":=" not in rule:
        raise ParameterError(f"-p {rule or ''}: expected name:=value")
    name, _, text = rule.partition(":=")
    try:
        value = load_yaml(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"-p {rule}: the value is not valid YAML: {' '.join(str(exc).split())}") from None
    problem = _rcl_list_problem(value)
    if problem is not None:
        raise ParameterError(f"-p {rule}: {name} {problem}")
    return name, "" if value is None else value


@dataclass
class NodeArguments:
    """The node's command line, read once: the parameters files (read and checked), the ``-p``
    rules in order, and ``rcl_args``, the arguments for ``rclpy.init`` (no parameters files)."""

    rcl_args: list[str]
    sources: list[ParametersFile | tuple[str, Any, str]] = field(default_factory=list)

    @property
    def files(self) -> list[ParametersFile]:
        return [s for s in self.sources if isinstance(s, ParametersFile)]

    def given(self, fqn: str) -> dict[str, tuple[Any, str]]:
        """Every parameter the command line gives node ``fqn``: name -> (value, where it was given),
        in command-line order (a later file or ``-p`` wins)."""
        values: dict[str, tuple[Any, str]] = {}
        for source in self.sources:
            if isinstance(source, ParametersFile):
                where = f"parameters file {source.path}"
                values.update((n, (v, where)) for n, v in source.values_for(fqn).items())
            else:
                name, value, rule = source
                values[name] = (value, f"-p {rule}")
        return values

    def unmatched_files(self, fqn: str) -> list[str]:
        """Why each parameters file gives node ``fqn`` nothing (its sections named), for a warning."""
        return [f"parameters file {f.path}: no section applies to node {fqn} (its sections: "
                f"{f.describe_sections()}); name one '{fqn.rsplit('/', 1)[-1]}', '{fqn}' or '/**'"
                for f in self.files if not f.matching(fqn)]


def parse_command_line(argv: Sequence[str]) -> NodeArguments:
    """Read the node's ``--ros-args ... [--]`` groups once (before ``rclpy.init``); ParameterError
    naming the file or parameter for what rcl would refuse with a traceback (a params file that is
    missing, not a regular file, not UTF-8 YAML, without any ``ros__parameters`` section; a ``-p``
    that is not ``name:=value`` or mixes types in a list) and for what the core refuses in any
    parameters file (repeated keys, deep nesting, integers and floats in one list)."""
    args = NodeArguments(rcl_args=[])
    it, in_ros_args = iter(argv), False
    for arg in it:
        if arg == "--ros-args":
            in_ros_args = True
        elif arg == "--" and in_ros_args:
            in_ros_args = False
        elif in_ros_args and arg == "--params-file":
            path = next(it, None)
            if path is None:
                raise ParameterError("--params-file needs a file name")
            args.sources.append(read_parameters_file(path))
            continue                                   # rcl never sees the file
        elif in_ros_args and arg in ("-p", "--param"):
            rule = next(it, None)
            name, value = _parse_rule(rule)
            args.sources.append((name, value, rule))
            args.rcl_args += [arg, rule]
            continue
        args.rcl_args.append(arg)
    return args


# ---- declaring ------------------------------------------------------------------------------------
def default_frame(namespace: str, frame: str = "world") -> str:
    """``world`` at the root, ``cell1/world`` in namespace ``/cell1`` (two cells do not collide);
    likewise for the socket's frame."""
    ns = namespace.strip("/")
    return f"{ns}/{frame}" if ns else frame


def declare_all(node: Node, args: NodeArguments) -> tuple[Scene, dict[str, str]]:
    """Declare every parameter of the table once, with its descriptor and its value (the command
    line's, else the default), after validating the scene as a whole. Returns the scene and the
    frames in effect (``node.world_frame``/``node.socket_frame``, '' resolved in the node's
    namespace). Raises ``ParameterError`` naming a misspelt or invalid parameter."""
    fqn = node.get_fully_qualified_name()
    given = args.given(fqn)
    unknown = sorted(n for n in given if n not in PARAMETERS and not is_rclpy_parameter(n))
    if unknown:
        raise ParameterError("; ".join(f"{n} (from {given[n][1]}) is not a parameter of this node"
                                       f"{did_you_mean(n)}" for n in unknown)
                             + " (the parameters are listed in docs/parameters.md)")
    for warning in args.unmatched_files(fqn):
        node.get_logger().warning(warning + ": its parameters are not applied")
    scene = Scene.from_parameters({n: v for n, (v, _) in given.items() if n in PARAMETERS})
    effective = dict(scene.values)
    for name, frame in (("node.world_frame", "world"), ("node.socket_frame", "socket")):
        effective[name] = effective[name] or default_frame(node.get_namespace(), frame)
    # rclpy types a declared value from the value, and an empty list reads as a byte array: an
    # empty float list is declared as a double array and then set (public API), which rclpy only
    # allows on a parameter that is not read-only; the node's own check still refuses to change it.
    empty = [n for n, s in PARAMETERS.items() if effective[n] == [] and s.kind in ("vec3", "floats")]
    node.declare_parameters("", [(name, effective[name], descriptor(spec)) for name, spec in PARAMETERS.items()
                                 if name not in empty], ignore_override=True)
    for name in empty:
        d = descriptor(PARAMETERS[name])
        d.read_only = False
        node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, d, ignore_override=True)
        result = node.set_parameters([Parameter(name, Parameter.Type.DOUBLE_ARRAY, [])])[0]
        if not result.successful:
            raise ParameterError(f"{name}: could not be set to []: {result.reason}")
    # rclpy's own parameters given in a file (rcl, which would have applied them, never reads it)
    own = [Parameter(n, value=v) for n, (v, where) in given.items()
           if is_rclpy_parameter(n) and where.startswith("parameters file") and node.has_parameter(n)]
    if own:
        node.set_parameters(own)
    return scene, {name: effective[name] for name in ("node.world_frame", "node.socket_frame")}


def scene_changes(params: Sequence[Parameter]) -> dict[str, Any]:
    """Run-time changes as dotted names and Python values; ``ParameterError`` names the first
    parameter that is unknown (with a suggestion), read-only, or being deleted. rclpy's own
    parameters (``use_sim_time``) are left to rclpy."""
    changes = {}
    for p in params:
        spec = PARAMETERS.get(p.name)
        if spec is None and is_rclpy_parameter(p.name):
            continue                                  # rclpy's own (use_sim_time): rclpy acts on it
        if spec is None:
            raise ParameterError(unknown_message(p.name))
        if p.type_ == Parameter.Type.NOT_SET:
            raise ParameterError(f"{p.name} cannot be deleted (every parameter of this node has a value)")
        if not spec.runtime:
            raise ParameterError(f"{p.name} cannot change while running (restart with the new value)")
        changes[p.name] = python_value(spec, p)
    return changes


def pre_set(params: Sequence[Parameter]) -> list[Parameter]:
    """Run-time sets: ints for floats (``ros2 param set ... joint.clearance 1``) become doubles."""
    return [as_ros_type(PARAMETERS[p.name], p) if p.name in PARAMETERS else p for p in params]


def ros_parameters(values: dict[str, Any]) -> list[Parameter]:
    """Dotted names and Python values as ROS parameters of the declared types (a rollback)."""
    return [as_ros_type(PARAMETERS[k], Parameter(k, value=v)) for k, v in values.items()]

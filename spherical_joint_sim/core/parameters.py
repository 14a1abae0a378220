"""The parameter table: every parameter's type, default, allowed range, unit and meaning.

One table (``PARAMETERS``) serves YAML files, ROS parameter overrides, sweep values and the node's
parameter descriptors; ``coerce`` checks one value against it. The file layout is a ROS 2 parameters
file (``node_name: ros__parameters:`` with nested maps, i.e. dotted names)::

    spherical_joint_sim:
      ros__parameters:
        joint:
          clearance: 1.0e-3
"""
from __future__ import annotations

import math
import os
import re
import stat
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from .. import NODE_NAME

class ParameterError(ValueError):
    """A parameter is unknown, of the wrong type or out of range. The message names it."""


@dataclass(frozen=True)
class ParamSpec:
    """Type, default, range and meaning of one parameter."""

    name: str
    kind: str                     # "float", "int", "bool", "str", "vec3", "floats"
    default: Any
    description: str
    unit: str = ""
    low: float | None = None      # inclusive lower bound (or exclusive if low_open)
    high: float | None = None     # inclusive upper bound
    low_open: bool = False
    choices: tuple[str, ...] = ()
    runtime: bool = False         # may change while the node runs (takes effect at the next step)
    max_len: int | None = None    # "floats": at most this many values

    def range_text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return "any value"
        lo = "-inf" if self.low is None else repr(self.low)
        hi = "inf" if self.high is None else repr(self.high)
        return f"{'(' if self.low_open else '['}{lo}, {hi}]"


CONTACT_LAWS = ("kelvin_voigt", "kelvin_voigt_clamped", "hunt_crossley")
FRICTION_LAWS = ("none", "paper", "coulomb")
#: [m/s] v_s, the stick band of the Coulomb law: with joint.friction_regularization below it the slip
#: sticks or departs where |v_t| < v_s (``physics.friction``). Named here so that validating a scene
#: and describing the parameter need no physics code.
STICK_SPEED = 3.0e-4


#: Largest ARMA order the generator accepts: its exact stationary start solves a Lyapunov equation
#: of that order (O(p^3); p = 1000 took 8 s, p = 2000 105 s and 584 MB).
MAX_ARMA_ORDER = 100


#: Most joints a truss may have.
MAX_TRUSS_CELLS = 1000
#: The joint parameters a truss may give per joint and scatter between joints: (name under joint.*,
#: unit, upper bound) (``Scene.per_joint``).
PER_JOINT_PARAMETERS = (("clearance", "m", 1.0), ("contact_stiffness", "N/m", 1.0e13),
                        ("contact_damping", "N s/m", 1.0e9), ("friction_coefficient", "", 10.0))


def _p(name, kind, default, description, unit="", **kw) -> ParamSpec:
    return ParamSpec(name, kind, default, description, unit, **kw)


PARAMETERS: dict[str, ParamSpec] = {s.name: s for s in [
    _p("model.dimension", "str", "spatial", "planar (x-y plane, spin about z) or spatial",
       choices=("planar", "spatial")),
    _p("model.contact_law", "str", "kelvin_voigt_clamped",
       "normal contact law: kelvin_voigt (eq. 1 as printed, can pull at separation), "
       "kelvin_voigt_clamped (eq. 1, never tensile), hunt_crossley (Kp lambda^n (1 + alpha dlambda/dt), never tensile)",
       choices=CONTACT_LAWS, runtime=True),
    _p("model.friction", "str", "coulomb",
       "friction law: none, paper (eq. 8-12: direction d x dphi/dt, not dissipative), "
       "coulomb (regularised Coulomb opposing the full slip velocity at the contact point)",
       choices=FRICTION_LAWS),
    _p("joint.clearance", "float", 1.0e-3, "delta = R1 - R2", "m", low=0.0, high=1.0, runtime=True),
    _p("joint.ball_radius", "float", 0.01, "R2", "m", low=0.0, high=10.0, low_open=True),
    _p("joint.contact_stiffness", "float", 5.0e5, "Kp (N/m^n for hunt_crossley)", "N/m",
       low=0.0, high=1.0e13, runtime=True),
    _p("joint.contact_damping", "float", 8.0, "Cp (kelvin_voigt laws)", "N s/m",
       low=0.0, high=1.0e9, runtime=True),
    _p("joint.contact_exponent", "float", 1.0, "n of the hunt_crossley law", "",
       low=1.0, high=3.0, runtime=True),
    _p("joint.hunt_crossley_damping", "float", 0.0, "alpha of the hunt_crossley law", "s/m",
       low=0.0, high=1.0e4, runtime=True),
    _p("joint.contact_damping_ratio", "float", 0.0,
       "zeta: when > 0, the paper's constant contact damping ratio, Cp = 2 zeta sqrt(Kp(n) m_c) (m_c = m, "
       "or m m1/(m+m1) with a dynamic socket) replaces joint.contact_damping (kelvin_voigt laws)", "",
       low=0.0, high=10.0, runtime=True),
    _p("joint.stiffness_variation", "float", 0.0,
       "eps: the paper's sine-shaped contact stiffness, Kp(n) = Kp (1 + eps r^k cos k(theta - theta0)), "
       "theta the contact direction's azimuth and r its x-y length in the socket's axes (0 = off)", "",
       low=0.0, high=0.99, runtime=True),
    _p("joint.stiffness_variation_order", "int", 2, "k: lobes of the stiffness variation over a turn", "",
       low=1, high=12, runtime=True),
    _p("joint.stiffness_variation_phase", "float", 0.0, "theta0: azimuth of a stiffest direction", "rad",
       low=-10.0, high=10.0, runtime=True),
    _p("joint.friction_coefficient", "float", 0.1, "mu_c, nominal friction coefficient (eq. 26)", "",
       low=0.0, high=10.0, runtime=True),
    _p("joint.friction_variation", "float", 0.0,
       "D of eq. 26: mu = mu_c + D R(u), R standard normal, drawn once per output interval", "",
       low=0.0, high=10.0, runtime=True),
    _p("joint.friction_regularization", "float", 1.0e-3,
       "slip speed below which friction is regularised (coulomb: |v_t|; paper: R2 |dphi/dt x n|); "
       f"below {STICK_SPEED:g} (coulomb): a stick state where |v_t| < {STICK_SPEED:g} instead of the creep, "
       "0 the exact Coulomb law (an event-driven solver.method); paper: > 0",
       "m/s", low=0.0, high=100.0, runtime=True),
    _p("ball.mass", "float", 0.05, "m, joint (ball) mass", "kg", low=0.0, high=1.0e6, low_open=True),
    _p("ball.inertia", "float", 1.0e-3,
       "I, rotational inertia of the ball and the link 2 that carries it, about the ball centre",
       "kg m^2", low=0.0, high=1.0e6, low_open=True),
    _p("ball.link_stiffness", "float", 1.0e4, "Ks, link 2 to ground (eq. 19)", "N/m",
       low=0.0, high=1.0e13, runtime=True),
    _p("ball.link_damping", "float", 2.0, "Cs, link 2 to ground (eq. 19)", "N s/m",
       low=0.0, high=1.0e9, runtime=True),
    _p("ball.initial_position", "vec3", [0.0, 0.0, 0.0], "r2(0), each component", "m", low=-1.0, high=1.0),
    _p("ball.initial_velocity", "vec3", [0.0, 0.0, 0.0], "dr2/dt(0), each component", "m/s",
       low=-100.0, high=100.0),
    _p("ball.initial_angular_velocity", "vec3", [0.0, 0.0, 0.0], "omega2(0), each component", "rad/s",
       low=-1.0e4, high=1.0e4),
    _p("socket.mode", "str", "prescribed",
       "prescribed: socket motion is the excitation (eq. 20-24); dynamic: mass m1 on its own link to a moving base",
       choices=("prescribed", "dynamic")),
    _p("socket.mass", "float", 0.1, "m1 (dynamic socket)", "kg", low=0.0, high=1.0e6, low_open=True),
    _p("socket.link_stiffness", "float", 1.0e4, "K1, socket link to base (dynamic socket)", "N/m",
       low=0.0, high=1.0e13, runtime=True),
    _p("socket.link_damping", "float", 2.0, "C1, socket link to base (dynamic socket)", "N s/m",
       low=0.0, high=1.0e9, runtime=True),
    _p("socket.angular_velocity", "vec3", [0.0, 0.0, 50.0], "constant spin of the socket, each component", "rad/s",
       low=-1.0e4, high=1.0e4),
    _p("excitation.source", "str", "harmonic", "harmonic, arma, topic or none",
       choices=("harmonic", "arma", "topic", "none")),
    _p("excitation.amplitude", "float", 1.5e-3, "A of A sin(w t) along the direction", "m",
       low=0.0, high=1.0, runtime=True),
    _p("excitation.frequency", "float", 800.0, "w of A sin(w t)", "rad/s", low=0.0, high=1.0e7, runtime=True),
    _p("excitation.direction", "vec3", [0.8, 0.0, 0.6], "unit vector of the excitation", "", low=-1.0, high=1.0),
    _p("excitation.arma_ar", "floats", [1.5, -0.9], "AR coefficients phi_1..phi_p of the ARMA generator", "",
       max_len=MAX_ARMA_ORDER),
    _p("excitation.arma_ma", "floats", [0.3], "MA coefficients theta_1..theta_q of the ARMA generator", "",
       max_len=MAX_ARMA_ORDER),
    _p("excitation.arma_sigma", "float", 1.0e-4, "standard deviation of the ARMA white noise", "m",
       low=0.0, high=1.0),
    _p("excitation.arma_rate", "float", 0.0,
       "rate of the ARMA series (its samples, linear between them); 0 = node.rate. Set it to keep the "
       "excitation's band when node.rate changes (the ARMA coefficients are per sample)", "Hz",
       low=0.0, high=1.0e6),
    _p("excitation.seed", "int", 1, "seed of the random excitation and random friction", "",
       low=0, high=2**63 - 1),
    _p("solver.method", "str", "dop853",
       "integration method: a name of spherical_joint_sim.integrators.METHODS (docs/integration.md; "
       "checked when a run is built)"),
    _p("solver.time_step", "float", 1.0e-6, "step of fixed-step methods; initial step of adaptive ones", "s",
       low=0.0, high=1.0, low_open=True),
    _p("solver.rtol", "float", 5.0e-9, "relative tolerance of adaptive methods", "",
       low=0.0, high=1.0, low_open=True),
    _p("solver.atol", "float", 5.0e-12, "absolute tolerance of adaptive methods (state units)", "",
       low=0.0, high=1.0, low_open=True),
    _p("solver.max_step", "float", 0.0, "largest step of adaptive methods (0: the output interval)", "s",
       low=0.0, high=1.0),
    _p("truss.cells", "int", 1,
       "N, the joints of the truss chain (1: the cell): base -(K1, C1)- socket 1, ball k -(KL, CL)- socket k+1, "
       "ball N -(Ks, Cs)- ground; joint k joins ball k and socket k", "", low=1, high=MAX_TRUSS_CELLS),
    _p("truss.link_stiffness", "float", 1.0e4, "KL, the link between ball k and socket k+1", "N/m",
       low=0.0, high=1.0e13, runtime=True),
    _p("truss.link_damping", "float", 2.0, "CL, the link between ball k and socket k+1", "N s/m",
       low=0.0, high=1.0e9, runtime=True),
    *[_p(f"truss.joints.{name}", "floats", [],
         f"per joint: joint k's {name.replace('_', ' ')} (empty: every joint takes joint.{name}; else truss.cells "
         "values, joint 1 first)", unit, low=0.0, high=high, runtime=True, max_len=MAX_TRUSS_CELLS)
      for name, unit, high in PER_JOINT_PARAMETERS],
    *[_p(f"truss.scatter.{name}", "float", 0.0,
         f"scatter of the {name.replace('_', ' ')} between joints (wear and ageing: the paper's 'localized joint "
         f"parameters'): each joint's value times a lognormal factor with this standard deviation of its log and "
         "mean 1, drawn from truss.scatter.seed", "", low=0.0, high=2.0)
      for name, _, _ in PER_JOINT_PARAMETERS],
    _p("truss.scatter.seed", "int", 0, "seed of the scatter between joints (one stream per quantity)", "",
       low=0, high=2**63 - 1),
    _p("node.rate", "float", 1000.0, "output sample and publish rate", "Hz", low=0.0, high=1.0e6, low_open=True),
    _p("node.realtime", "bool", True, "pace to the wall clock (true) or run as fast as possible with /clock"),
    _p("node.record", "str", "", "MCAP path to record to ('' = off)"),
    _p("node.input_timeout", "float", 0.5,
       "excitation topic: after this long without a message the input decays to zero (documented fallback)",
       "s", low=0.0, high=1.0e6, low_open=True, runtime=True),
    _p("node.marker_rate", "float", 10.0,
       "rate of the visualization_msgs/MarkerArray on 'markers' (at most this many per simulated and per "
       "wall second; 0 = off)", "Hz", low=0.0, high=1.0e4),
    _p("node.qos_reliability", "str", "reliable",
       "reliability of the sample topics (wrench, ball_pose, socket_pose) and markers: reliable or best_effort",
       choices=("reliable", "best_effort")),
    _p("node.world_frame", "str", "",
       "frame_id of the poses, the excitation and the markers ('' = 'world' prefixed by the node's "
       "namespace, e.g. cell1/world)"),
    _p("node.socket_frame", "str", "",
       "frame_id of the wrench, the socket's body axes ('' = 'socket' prefixed by the node's namespace)"),
]}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _shown(value: Any, limit: int = 60) -> str:
    """``repr`` of a value for a message, cut to ``limit`` characters (a 400-digit integer, a
    5000-item list)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10 ** limit:
        return f"an integer of {len(str(abs(value)))} digits"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + " ..."


def _float(name: str, value: int | float) -> float:
    """A number as a float; ParameterError for an integer beyond the float range (400 digits)."""
    try:
        return float(value)
    except OverflowError:
        raise ParameterError(f"{name} = {_shown(value)} is out of range: beyond the float range "
                             f"(+-{sys.float_info.max:.3g})") from None


def coerce(spec: ParamSpec, value: Any) -> Any:
    """Check one value against its spec; return it in canonical Python form or raise ParameterError."""
    name = spec.name
    if spec.kind == "float":
        if not _is_number(value):
            raise ParameterError(f"{name}: expected a number [{spec.unit}], got {value!r} ({type(value).__name__})")
        value = _float(name, value)
        if not math.isfinite(value):
            raise ParameterError(f"{name}: must be finite, got {value!r}")
        too_low = spec.low is not None and (value <= spec.low if spec.low_open else value < spec.low)
        too_high = spec.high is not None and value > spec.high
        if too_low or too_high:
            raise ParameterError(f"{name} = {value!r} is out of range: allowed {spec.range_text()} {spec.unit}".rstrip())
        return value
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{name}: expected an integer, got {value!r} ({type(value).__name__})")
        if (spec.low is not None and value < spec.low) or (spec.high is not None and value > spec.high):
            raise ParameterError(f"{name} = {_shown(value)} is out of range: allowed {spec.range_text()}")
        return int(value)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"{name}: expected true or false, got {value!r} ({type(value).__name__})")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ParameterError(f"{name}: expected a string, got {value!r} ({type(value).__name__})")
        if spec.choices and value not in spec.choices:
            raise ParameterError(f"{name} = {value!r} is not allowed: {spec.range_text()}")
        return value
    if spec.kind in ("vec3", "floats"):
        if not isinstance(value, (list, tuple)) or not all(_is_number(v) for v in value):
            raise ParameterError(f"{name}: expected a list of numbers, got {_shown(value)}")
        out = [_float(name, v) for v in value]
        if not all(math.isfinite(v) for v in out):
            raise ParameterError(f"{name}: all components must be finite, got {value!r}")
        if spec.kind == "vec3" and len(out) != 3:
            raise ParameterError(f"{name}: expected 3 components [x, y, z], got {len(out)}: {value!r}")
        if spec.max_len is not None and len(out) > spec.max_len:
            raise ParameterError(f"{name}: at most {spec.max_len} values, got {len(out)}")
        outside = [v for v in out if (spec.low is not None and v < spec.low) or (spec.high is not None and v > spec.high)]
        if outside:
            raise ParameterError(f"{name} = {value!r} is out of range: each component must lie in "
                                 f"{spec.range_text()} {spec.unit}".rstrip())
        return out
    raise AssertionError(f"unknown kind {spec.kind} of {name}")


#: One parameter's value, as the table types it: float, int, bool, str, or a list of floats (vec3, floats).
ParameterValue = float | int | bool | str | list[float]
#: The one shape a scene's parameters travel in (files once read, MCAP metadata, CLI, sweeps, analysis):
#: a flat map of dotted names, ``{'joint.clearance': 0.001, ...}``.
Parameters = dict[str, ParameterValue]


def flatten(tree: Mapping[str, Any], prefix: str = "") -> Parameters:
    """Nested maps -> dotted names (``{'joint': {'clearance': x}}`` -> ``{'joint.clearance': x}``).

    A map that is flat already comes back equal; a name given twice (``joint: {clearance: ..}`` beside
    ``joint.clearance``) is a ParameterError, not a silent choice."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ParameterError(f"parameter name {key!r} under {prefix or 'the top level'!r} is not a string")
        name = f"{prefix}{key}"
        items = flatten(value, name + ".").items() if isinstance(value, Mapping) else [(name, value)]
        for leaf, v in items:
            if leaf in flat:
                raise ParameterError(f"parameter {leaf} is given twice")
            flat[leaf] = v
    return flat


def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted names -> nested maps (inverse of :func:`flatten`; the layout of a parameters file)."""
    tree: dict[str, Any] = {}
    for name, value in flat.items():
        node = tree
        *groups, leaf = name.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[leaf] = list(value) if isinstance(value, (list, tuple)) else value
    return tree


class _Yaml12Loader(yaml.SafeLoader):
    """SafeLoader that reads 1e-3 and 5.0e5 as floats, as ROS 2's parameter parser does (YAML 1.2)."""


_Yaml12Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


class _ParametersLoader(_Yaml12Loader):
    """Refuses what a parameters file has no use for and what would silently drop or hang:

    * aliases (``*name``): nested aliases expand exponentially (a 426-byte file grew past 1.7 GB);
    * a key given twice in one map (YAML would keep the last one: a second ``joint:`` group would
      replace the first one's other keys);
    * nesting deeper than ``MAX_NESTING`` levels (the composer recurses: ~3000 levels ended in a
      RecursionError)."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(f"line {event.start_mark.line + 1}: YAML aliases (*{event.anchor}) are "
                                 "not supported in a parameters file")
        self._depth += 1
        try:
            if self._depth > MAX_NESTING:
                mark = self.peek_event().start_mark
                raise yaml.YAMLError(f"line {mark.line + 1}: nested deeper than {MAX_NESTING} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        self.flatten_mapping(node)
        first_line: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                seen = key in first_line
            except TypeError:                   # unhashable: the base class names it
                continue
            if seen:
                raise yaml.YAMLError(f"line {key_node.start_mark.line + 1}: key {key!r} is given twice in "
                                     f"one map (first on line {first_line[key] + 1}); each name may "
                                     "appear once")
            first_line[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep)


#: Largest parameters file read [bytes]: ours is ~2 kB.
MAX_PARAMS_FILE_BYTES = 1 << 20
#: Deepest nesting of maps and lists a parameters file may have (ours has 4).
MAX_NESTING = 32
#: What a file of each kind is called when it is refused as a parameters file.
_NOT_REGULAR = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                (stat.S_ISSOCK, "a socket"))


def load_yaml(text: str):
    """A parameter value or file in YAML 1.2 number syntax, without aliases or repeated keys."""
    return yaml.load(text, Loader=_ParametersLoader)


def _read_regular_file(path: Path, limit: int) -> bytes:
    """At most ``limit`` + 1 bytes of a regular file; ParameterError for anything else (a FIFO or
    standard input would block, a device such as /dev/zero never ends, whatever its st_size says)."""
    name = repr(str(path))
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ParameterError(f"parameters file {name} does not exist") from None
    except OSError as exc:
        raise ParameterError(f"parameters file {name} cannot be read: {exc.strerror}") from None
    try:
        mode = os.fstat(fd).st_mode
        for test, kind in _NOT_REGULAR:
            if test(mode):
                raise ParameterError(f"parameters file {name} is {kind}, not a regular file")
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, limit + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise ParameterError(f"parameters file {name} cannot be read: {exc.strerror}") from None
    finally:
        os.close(fd)
    if size > limit:
        raise ParameterError(f"parameters file {name} is larger than {limit} bytes")
    return b"".join(chunks)


def mixed_list_problem(value) -> str | None:
    """Why ROS refuses a list value (rcl's parser needs items of one type), for the one mix the
    table would otherwise take (integers with floats); other lists are left to ``coerce``."""
    if isinstance(value, list) and {type(v) for v in value} == {int, float}:
        shown = ", ".join(repr(float(v)) for v in value)
        return f"mixes integers and floats in a list {_shown(value)}: write [{shown}]"
    return None


def node_key_matches(key: str, fqn: str) -> bool:
    """Whether a parameters file's node key applies to the node ``fqn`` (``/ns/name``): a plain
    name (``spherical_joint_sim``) under any namespace; a key with a '/' by its fully qualified
    name (taken from the root without a leading '/', as rcl does), ``*`` standing for one name
    token and ``**`` for any number of them (``/**``: every node)."""
    if "/" not in key and "*" not in key:
        return fqn.rsplit("/", 1)[-1] == key
    key = key if key.startswith("/") else "/" + key
    pattern = "".join("(/[^/]+)*" if part == "**" else "/" + re.escape(part).replace(r"\*", "[^/]+")
                      for part in key.split("/")[1:])
    return re.fullmatch(pattern, fqn) is not None


@dataclass(frozen=True)
class ParametersFile:
    """A ROS 2 parameters file, read and checked once: its node sections in file order (the node
    key, nested namespace keys joined by '/'), each with its parameters as dotted names."""

    path: str
    sections: tuple[tuple[str, dict[str, Any]], ...]

    def matching(self, fqn: str) -> list[str]:
        """The keys of the sections that apply to node ``fqn``, in file order."""
        return [key for key, _ in self.sections if node_key_matches(key, fqn)]

    def values_for(self, fqn: str) -> dict[str, Any]:
        """The parameters the file gives node ``fqn``: every matching section, later ones
        overriding earlier ones (file order, as rcl applies them)."""
        values: dict[str, Any] = {}
        for key, params in self.sections:
            if node_key_matches(key, fqn):
                values.update(params)
        return values

    def describe_sections(self) -> str:
        return ", ".join(repr(key) for key, _ in self.sections)


def _node_sections(tree: Mapping, path: str, prefix: str = ""):
    """(node key, flat parameters) of every ``ros__parameters`` map below ``tree``."""
    for key, value in tree.items():
        if not isinstance(key, str):
            raise ParameterError(f"parameters file {path!r}: key {key!r} is not a name")
        if key == "ros__parameters":
            if not isinstance(value, Mapping):
                raise ParameterError(f"parameters file {path!r}: '{prefix}.ros__parameters' is not a map")
            params = flatten(value)
            for name, v in params.items():
                problem = mixed_list_problem(v)
                if problem is not None:
                    raise ParameterError(f"parameters file {path!r}: {prefix}: {name} {problem}")
            yield prefix, params
        elif isinstance(value, Mapping):
            yield from _node_sections(value, path, f"{prefix}/{key}" if prefix else key)
        elif value is not None:
            where = f"{prefix}/{key}" if prefix else key
            raise ParameterError(f"parameters file {path!r}: '{where}' is outside any 'ros__parameters' "
                                 f"map (expected '{NODE_NAME}: ros__parameters: ...')")


def read_parameters_file(path: str | Path) -> ParametersFile:
    """Read and check a ROS 2 parameters file once (ParameterError naming the file and what is
    wrong): a regular file of at most ``MAX_PARAMS_FILE_BYTES``, UTF-8, YAML 1.2 numbers, no
    aliases or repeated keys, at least one ``ros__parameters`` map."""
    path = Path(path)
    name = repr(str(path))
    data = _read_regular_file(path, MAX_PARAMS_FILE_BYTES)
    try:
        doc = load_yaml(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ParameterError(f"parameters file {name} is not UTF-8 text (byte {exc.start})") from None
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise ParameterError(f"parameters file {name} is not valid YAML: {detail}") from None
    except (ValueError, RecursionError) as exc:   # an integer beyond Python's 4300 digits
        raise ParameterError(f"parameters file {name} cannot be read as YAML: {' '.join(str(exc).split())}") from None
    expected = f"'{NODE_NAME}: ros__parameters: ...'"
    if doc is None:
        raise ParameterError(f"parameters file {name} is empty (expected {expected})")
    if not isinstance(doc, Mapping):
        raise ParameterError(f"parameters file {name}: expected {expected}, got a {type(doc).__name__}")
    sections = tuple(_node_sections(doc, str(path)))
    if not sections:
        raise ParameterError(f"parameters file {name} has no 'ros__parameters' section (expected {expected}; "
                             f"top-level keys: {sorted(map(str, doc))})")
    return ParametersFile(str(path), sections)


def ros_parameters_from_file(path: str | Path, node_name: str = NODE_NAME) -> dict[str, Any]:
    """The parameters a ROS 2 parameters file gives node ``node_name`` in the root namespace, as
    dotted names: the sections the node would apply (``ParametersFile.values_for``, so the node and
    the offline tools read every file alike); ParameterError when none applies."""
    file = read_parameters_file(path)
    fqn = node_name if node_name.startswith("/") else "/" + node_name
    if not file.matching(fqn):
        raise ParameterError(f"parameters file {str(path)!r} has no '{node_name}: ros__parameters:' section "
                             f"(nor '/**' or another key that applies to {fqn}); its sections: "
                             f"{file.describe_sections()}")
    return file.values_for(fqn)


def parameter_table_markdown() -> str:
    """The parameter reference (docs/parameters.md is this text; a test keeps them equal)."""
    lines = ["# Parameters", "",
             "Generated from `spherical_joint_sim.core.parameters.PARAMETERS` by "
             "`python -c 'from spherical_joint_sim.core.parameters import parameter_table_markdown as t; print(t(), end=\"\")'`.",
             "Runtime: may change while the node runs (`ros2 param set`), effective at the next step.", "",
             "| name | type | default | unit | allowed | runtime | meaning |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for s in PARAMETERS.values():
        bounded = s.kind in ("float", "int") or (s.kind == "vec3" and s.low is not None)
        allowed = s.range_text() if bounded or s.choices else ""
        if s.max_len is not None:
            allowed = f"at most {s.max_len} values"
        lines.append(f"| `{s.name}` | {s.kind} | `{s.default!r}` | {s.unit} | {allowed} | "
                     f"{'yes' if s.runtime else ''} | {s.description} |")
    return "\n".join(lines) + "\n"

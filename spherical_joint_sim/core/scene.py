"""Scene: the validated, frozen parameter set of one truss-cell run.

A ``Scene`` is built once by a factory (``from_yaml``, ``from_parameters``) from the parameter table
(:mod:`.parameters`) and never changes; ``with_values`` returns a new one. Checks that involve more
than one parameter live here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np
import yaml

from .. import NODE_NAME
from .arma import check_arma_coefficients
from .parameters import (PARAMETERS, PER_JOINT_PARAMETERS, ParameterError, Parameters, coerce, flatten,
                         nest, ros_parameters_from_file)


def _check_unit(name: str, vec: list[float]) -> None:
    norm = math.sqrt(sum(v * v for v in vec))
    if abs(norm - 1.0) > 1e-6:
        raise ParameterError(f"{name} = {vec!r} is not a unit vector (norm {norm:.9g}); give it normalised")


#: A ball farther into the socket wall than this many clearances (and than its own radius) is out of
#: every contact law's range: a run that gets there has diverged, and a scene may not start there.
PENETRATION_LIMIT_CLEARANCES = 100.0


def penetration_limit(v: Mapping[str, Any]) -> float:
    """The penetration lambda [m] beyond which a run has diverged (``PENETRATION_LIMIT_CLEARANCES``)."""
    return max(PENETRATION_LIMIT_CLEARANCES * v["joint.clearance"], v["joint.ball_radius"])


def _check_scene(v: Mapping[str, Any]) -> None:
    """Checks that involve more than one parameter."""
    _check_unit("excitation.direction", v["excitation.direction"])
    cells = v["truss.cells"]
    for name, _, _ in PER_JOINT_PARAMETERS:
        listed = v[f"truss.joints.{name}"]
        if listed and len(listed) != cells:
            raise ParameterError(f"truss.joints.{name} has {len(listed)} values for truss.cells = {cells}: "
                                 f"give one per joint, or none (every joint takes joint.{name})")
    start = math.sqrt(sum(c * c for c in v["ball.initial_position"])) - v["joint.clearance"]
    if v["joint.contact_stiffness"] > 0.0 and start > penetration_limit(v):
        raise ParameterError(
            f"ball.initial_position = {v['ball.initial_position']!r} starts the ball {start:.3g} m into the socket "
            f"wall ({start / max(v['joint.clearance'], 1e-12):.3g} clearances; joint.clearance = {v['joint.clearance']:g} "
            f"m): a run diverges beyond {penetration_limit(v):.3g} m; start it inside the socket (|r| <= the clearance)")
    if v["model.dimension"] == "planar":
        for name in ("excitation.direction", "ball.initial_position", "ball.initial_velocity"):
            if v[name][2] != 0.0:
                raise ParameterError(f"{name} = {v[name]!r}: a planar scene (model.dimension: planar) "
                                     "lies in the x-y plane, the z component must be 0")
        for name in ("ball.initial_angular_velocity", "socket.angular_velocity"):
            if v[name][0] != 0.0 or v[name][1] != 0.0:
                raise ParameterError(f"{name} = {v[name]!r}: a planar scene keeps only the spin about z, "
                                     "the x and y components must be 0")
    if v["model.friction"] == "paper" and v["joint.friction_regularization"] == 0.0:
        raise ParameterError("joint.friction_regularization = 0.0: the printed friction law (model.friction: "
                             "paper) needs a regularisation > 0 (its direction is 0/0 at zero relative spin "
                             "and nothing locates its switch); the stick state is the coulomb law's")
    if v["excitation.source"] == "arma":
        check_arma_coefficients(v["excitation.arma_ar"], v["excitation.arma_ma"])


@dataclass(frozen=True)
class Scene:
    """A validated parameter set: ``scene['joint.clearance']``."""

    values: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "values", MappingProxyType(dict(self.values)))

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    # ---- factories -------------------------------------------------------------------------
    @classmethod
    def from_parameters(cls, params: Mapping[str, Any] | None = None) -> "Scene":
        """From a nested ``ros__parameters`` map or a flat dotted-name map; missing names take defaults."""
        flat = flatten(params or {})
        unknown = sorted(set(flat) - set(PARAMETERS))
        if unknown:
            raise ParameterError("unknown parameter(s): " + ", ".join(unknown)
                                 + " (known: see spherical_joint_sim.core.parameters.PARAMETERS or docs/parameters.md)")
        values = {name: coerce(spec, flat[name]) if name in flat else _copy(spec.default)
                  for name, spec in PARAMETERS.items()}
        _check_scene(values)
        return cls(values)

    @classmethod
    def from_yaml(cls, path: str | Path, node_name: str = NODE_NAME) -> "Scene":
        """From a ROS 2 parameters file (the one ``--ros-args --params-file`` takes)."""
        try:
            return cls.from_parameters(ros_parameters_from_file(path, node_name))
        except ParameterError as exc:
            if str(path) in str(exc):
                raise
            raise ParameterError(f"{path}: {exc}") from None

    @classmethod
    def default(cls) -> "Scene":
        return cls.from_parameters({})

    def with_values(self, changes: Mapping[str, Any]) -> "Scene":
        """A new scene with some parameters changed (dotted names), validated as a whole."""
        merged = dict(self.values)
        for name, value in flatten(changes).items():
            if name not in PARAMETERS:
                raise ParameterError(f"unknown parameter: {name}")
            merged[name] = coerce(PARAMETERS[name], value)
        _check_scene(merged)
        return Scene(merged)

    # ---- views -----------------------------------------------------------------------------
    def to_parameters(self) -> Parameters:
        """Every parameter as the one flat map of dotted names (``core.parameters.Parameters``), values in
        the table's types (lists copied): what recordings, sweeps and the analysis carry."""
        return {name: _copy(value) for name, value in self.values.items()}

    def to_yaml(self, node_name: str = NODE_NAME) -> str:
        """The scene as a ROS 2 parameters file (nested maps under ``ros__parameters``)."""
        return yaml.safe_dump({node_name: {"ros__parameters": nest(self.values)}}, sort_keys=False)

    @property
    def planar(self) -> bool:
        return self["model.dimension"] == "planar"

    @property
    def dynamic_socket(self) -> bool:
        return self["socket.mode"] == "dynamic"

    @property
    def has_friction(self) -> bool:
        """False when friction can never act: law 'none', or mu_c = D = 0 in every joint."""
        return (self["model.friction"] != "none"
                and (bool(np.any(self.per_joint("friction_coefficient") > 0.0))
                     or self["joint.friction_variation"] > 0.0))

    @property
    def joints(self) -> int:
        """N, the joints of the truss (1: the cell)."""
        return self["truss.cells"]

    def per_joint(self, name: str) -> np.ndarray:
        """Joint k's value of ``joint.<name>`` (a name of ``PER_JOINT_PARAMETERS``), k = 1..N: the
        ``truss.joints.<name>`` list or else ``joint.<name>``, times its seeded lognormal scatter
        (``truss.scatter.<name>``: exp(s z - s^2/2), z standard normal, mean 1; one stream per
        quantity from ``truss.scatter.seed``, so one scatter does not move another)."""
        index = [n for n, _, _ in PER_JOINT_PARAMETERS].index(name)
        listed = self[f"truss.joints.{name}"]
        values = np.array(listed, dtype=float) if listed else np.full(self.joints, float(self[f"joint.{name}"]))
        spread = self[f"truss.scatter.{name}"]
        if spread > 0.0:
            rng = np.random.default_rng(np.random.SeedSequence(self["truss.scatter.seed"], spawn_key=(index,)))
            values = values * np.exp(spread * rng.standard_normal(self.joints) - 0.5 * spread * spread)
        return values

    @property
    def sample_interval(self) -> float:
        return 1.0 / self["node.rate"]


def _copy(value: Any) -> Any:
    return list(value) if isinstance(value, list) else value


def default_params_file() -> Path:
    """``config/truss_cell.yaml``: of this checkout, else of the installed package's share directory
    (the ament index, as ``ros2 run`` finds it; else ``<prefix>/share`` of a pip install)."""
    here = Path(__file__).resolve().parents[2] / "config" / "truss_cell.yaml"
    if here.exists():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory("spherical_joint_sim"))
    except (ImportError, LookupError, OSError):        # OSError: AMENT_PREFIX_PATH unset
        import sys
        share = Path(sys.prefix) / "share" / "spherical_joint_sim"
    return share / "config" / "truss_cell.yaml"

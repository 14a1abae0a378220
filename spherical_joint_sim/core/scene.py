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

import yaml

from .. import NODE_NAME
from .arma import check_arma_coefficients
from .parameters import (PARAMETERS, STICK_SPEED, ParameterError, Parameters, coerce, flatten,
                         nest, ros_parameters_from_file)


def _check_unit(name: str, vec: list[float]) -> None:
    norm = math.sqrt(sum(v * v for v in vec))
    if abs(norm - 1.0) > 1e-6:
        raise ParameterError(f"{name} = {vec!r} is not a unit vector (norm {norm:.9g}); give it normalised")


def _check_scene(v: Mapping[str, Any]) -> None:
    """Checks that involve more than one parameter."""
    _check_unit("excitation.direction", v["excitation.direction"])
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
    if (v["model.friction"] == "coulomb" and v["joint.friction_regularization"] < STICK_SPEED
            and v["solver.method"] == "paper_euler"):
        raise ParameterError(f"joint.friction_regularization = {v['joint.friction_regularization']!r} "
                             f"(below {STICK_SPEED:g} m/s: the Coulomb law with a stick state) needs "
                             "a method that locates stick and slip as events: solver.method dop853, dopri5 "
                             "or rodas4, not paper_euler")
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
        """False when friction can never act: law 'none', or mu_c = D = 0."""
        return (self["model.friction"] != "none"
                and (self["joint.friction_coefficient"] > 0.0 or self["joint.friction_variation"] > 0.0))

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

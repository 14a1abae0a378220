"""Physics of the spherical joint and the jointed truss (no rclpy, no I/O).

``contact`` (eq. 1-5), ``friction`` (eq. 6-13), ``layout`` (the per-joint constants, data and state
layout tables), ``truss_cell`` (one joint's eq. 19-23 kernels, reduced state), ``truss`` (the chain of
joints as one state equation), ``model`` (a scene turned into kernel inputs), ``linear`` (the truss
linearised about rest: its modes).
"""
from .model import TrussModel, rotation_quaternions

__all__ = ["TrussModel", "rotation_quaternions"]

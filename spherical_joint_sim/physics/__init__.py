"""Physics of the spherical joint and the truss cell (no rclpy, no I/O).

``contact`` (eq. 1-5), ``friction`` (eq. 6-13), ``truss_cell`` (eq. 19-23 kernels, reduced state),
``model`` (a scene turned into kernel inputs).
"""
from .model import TrussCellModel, rotation_quaternions

__all__ = ["TrussCellModel", "rotation_quaternions"]

"""Contact dynamics of a spherical joint with clearance and friction in a jointed truss cell.

Data flow: parameters -> :mod:`scene` -> :mod:`physics` -> :mod:`integrators` -> :mod:`simulation`
(``Samples``) -> ROS messages | MCAP | CSV -> :mod:`identification`.
The physics never imports rclpy; only :mod:`node` and :mod:`replay` do.
"""

__version__ = "0.1.0"
#: The node name, the parameters file top-level key and the diagnostics hardware id.
NODE_NAME = "spherical_joint_sim"

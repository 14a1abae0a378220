"""Names and versions a recording of this package carries beyond the MCAP container itself
(shared by the writer and the reader)."""
from __future__ import annotations

from .. import __version__

#: Metadata record with the run's parameters (key ``parameters``, JSON) and the package version.
METADATA_NAME = "spherical_joint_sim"
#: Metadata record of one run-time parameter change: keys ``log_time`` (integer ns, the change is in
#: force from then on) and ``parameters`` (JSON, flat dotted names -> new values). One per change.
PARAMETER_CHANGE = "spherical_joint_sim.parameter_change"
#: rosbag2's BagMetadata version written into the ``rosbag2`` metadata record.
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
PACKAGE_VERSION = __version__
#: The MCAP header's ``library`` field.
LIBRARY = f"spherical_joint_sim {PACKAGE_VERSION} (MCAP as rosbag2 jazzy mcap storage)"

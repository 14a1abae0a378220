"""ament_python package: ``ros2 run spherical_joint_sim node`` and ``spherical-joint-sim``."""
import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "spherical_joint_sim"
# The version is written once, in the package (package.xml repeats it for ROS; a test keeps them equal).
VERSION = re.search(r'^__version__ = "([^"]+)"', (Path(__file__).parent / PACKAGE / "__init__.py").read_text(),
                    re.M).group(1)

setup(
    name=PACKAGE,
    version=VERSION,
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        # `ros2 run spherical_joint_sim node|replay` (colcon and pip alike: not on PATH)
        (f"lib/{PACKAGE}", ["scripts/node", "scripts/replay"]),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.24",
        "scipy>=1.10",
        "numba>=0.59",
        "PyYAML>=6",
        "matplotlib>=3.7",
        "mcap>=1.1",
        "rosbags>=0.10",
        "ros-jazzy-rclpy[fastrtps]",
        "ros-jazzy-common-interfaces",
    ],
    extras_require={
        "test": ["pytest>=7", "colcon-common-extensions", "statsmodels>=0.14", "mcap-ros2-support>=0.5",
                 "dask[distributed]>=2024.1"],
        "cluster": ["dask[distributed]>=2024.1"],
        "bench": ["exudyn"],
    },
    zip_safe=True,
    maintainer="spherical_joint_sim maintainers",
    maintainer_email="maintainers@users.noreply.sphericaljointsim.example",
    description="Spherical joint with clearance and friction in a jointed truss cell (ROS 2 Jazzy).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "spherical-joint-sim = spherical_joint_sim.cli:main",
        ],
    },
)

"""The ``node`` and ``replay`` subcommands: the ROS programs, imported only when they run."""
from __future__ import annotations

import importlib
import sys


def run_ros_program(name: str, module: str, words: list[str]) -> int:
    """``main`` of ``module`` with the words after ``spherical-joint-sim NAME``; one line and exit 2
    when rclpy or the message packages are missing."""
    try:
        main = importlib.import_module(module).main
    except ImportError as exc:
        print(f"spherical-joint-sim {name}: needs ROS 2 Jazzy's rclpy and message packages: {exc}",
              file=sys.stderr)
        return 2
    return int(main([f"spherical-joint-sim {name}", *words]) or 0)

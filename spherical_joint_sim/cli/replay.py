"""``spherical-joint-sim replay run.mcap [--rate F] ...``: republish a recording (``ros2 run spherical_joint_sim replay``)."""
from __future__ import annotations

import argparse

from ._ros import run_ros_program

HELP = "republish a recording's messages with their recorded timing and QoS (replay -h for its options)"


def add_arguments(parser) -> None:
    """Every word after ``replay`` goes to replay's own parser (``-h`` included)."""
    parser.prefix_chars = "\0"
    parser.add_argument("words", nargs=argparse.REMAINDER, metavar="ARGS",
                        help="replay's arguments: run.mcap [--rate F] [--clock] [--loop] ...")


def run(args) -> int:
    return run_ros_program("replay", "spherical_joint_sim.ros.replay", args.words)

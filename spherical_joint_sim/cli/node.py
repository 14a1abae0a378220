"""``spherical-joint-sim node [--ros-args ...]``: the ROS 2 node (what ``ros2 run spherical_joint_sim node`` runs)."""
from __future__ import annotations

import argparse

from ._ros import run_ros_program

HELP = ("run the ROS 2 node; arguments as for ros2 run, e.g. "
        "--ros-args --params-file config/truss_cell.yaml -p node.realtime:=false")


def add_arguments(parser) -> None:
    """Every word after ``node`` (``--ros-args ...`` included) goes to the node: none of them is an
    option of this subparser (``-h`` alone prints this help)."""
    parser.prefix_chars = "\0"
    parser.add_argument("words", nargs=argparse.REMAINDER, metavar="ARGS",
                        help="the node's arguments, e.g. --ros-args -p node.realtime:=false")
    parser.set_defaults(_parser=parser)


def run(args) -> int:
    if args.words in (["-h"], ["--help"]):
        args._parser.print_help()
        return 0
    return run_ros_program("node", "spherical_joint_sim.ros.node", args.words)

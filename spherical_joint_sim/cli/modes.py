"""``modes``: the natural frequencies and mode shapes of the truss linearised about rest
(``physics.linear``), joints open and closed: the reference the identification of a recording is held to.
"""
from __future__ import annotations

import json
import sys

import numpy as np

HELP = ("natural frequencies [rad/s, Hz], damping ratios and mode shapes of the truss linearised about rest, "
        "with its joints open (balls on their links only) and closed (the contact springs in)")


def add_arguments(parser) -> None:
    parser.add_argument("--params", required=True, help="ROS 2 parameters file (as simulate takes)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter (repeatable)")
    parser.add_argument("--state", choices=("open", "closed", "both"), default="both",
                        help="which linearisation (default: both)")
    parser.add_argument("--count", type=int, default=12, metavar="N",
                        help="modes listed per state, lowest first (default 12; 0: all)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of the tables")


def _shape_words(shape: np.ndarray, labels) -> str:
    """The two bodies that move most in a mode, with their share (sign: in or out of phase)."""
    order = np.argsort(-np.abs(shape))[:2]
    peak = abs(shape[order[0]]) or 1.0
    return ", ".join(f"{labels[i]} {shape[i] / peak:+.2f}" for i in order)


def run(args) -> int:
    from ..core.parameters import ParameterError
    from ..core.scene import Scene
    from ..physics import linear
    from .simulate import parse_overrides
    if args.count < 0:
        raise ParameterError(f"--count = {args.count}: must be 0 (all) or more")
    scene = Scene.from_yaml(args.params)
    if args.set:
        scene = scene.with_values(parse_overrides(args.set))
    states = ("open", "closed") if args.state == "both" else (args.state,)
    result = {"joints": scene.joints, "directions": 2 if scene.planar else 3, "states": {}}
    for state in states:
        chain = linear.chain_matrices(scene, closed=state == "closed")
        found = linear.modes(chain)
        shown = found if args.count == 0 else found[:args.count]
        result["states"][state] = {
            "dofs": list(chain.labels), "count": len(found),
            "modes": [{"frequency": m.frequency, "hz": m.hz, "damping_ratio": m.damping_ratio,
                       "shape": m.shape.tolist()} for m in shown]}
    if args.json:
        json.dump(result, sys.stdout, indent=1)
        print()
        return 0
    print(f"truss of {scene.joints} joint(s), socket {scene['socket.mode']}, linearised about rest; "
          f"each mode once per direction ({result['directions']} directions, the links are isotropic)")
    for state in states:
        block = result["states"][state]
        words = ("open: the balls on their links only (a ball free in its clearance; a free ball-socket "
                 "pair moves rigidly at 0 rad/s)" if state == "open" else
                 "closed: the contact springs Kp and dampers Cp between each ball and its socket")
        print(f"\njoints {words}; {block['count']} modes" +
              (f", the lowest {len(block['modes'])} listed" if len(block["modes"]) < block["count"] else ""))
        print(f"{'mode':>4}  {'rad/s':>12}  {'Hz':>10}  {'zeta':>8}  shape (largest two, relative)")
        for i, m in enumerate(block["modes"], 1):
            print(f"{i:>4}  {m['frequency']:>12.6g}  {m['hz']:>10.5g}  {m['damping_ratio']:>8.4f}  "
                  f"{_shape_words(np.array(m['shape']), block['dofs'])}")
    return 0

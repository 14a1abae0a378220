"""The regularised Coulomb law's approach to the exact one (not a test): the default scene's first
``--ms`` milliseconds at several ``joint.friction_regularization`` values, each one's largest distance
[m] from the exact law's ball positions (v_reg = 0), and the jump across the stick band's edge.

    python tools/stick_convergence.py
    python tools/stick_convergence.py --ms 50 --vreg 1e-3 1e-4 1e-5

(README, "Sticking", quotes its figures; ``test/test_exact_coulomb.py`` asserts the ratios.)
"""
from __future__ import annotations

import argparse

import numpy as np

from spherical_joint_sim.core.parameters import STICK_SPEED
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import Simulation


def motion(v_reg: float, samples: int) -> np.ndarray:
    scene = Scene.default().with_values({"joint.friction_regularization": v_reg})
    return Simulation(scene).step(samples).ball_position


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ms", type=int, default=20, help="simulated milliseconds (1 kHz samples)")
    ap.add_argument("--vreg", type=float, nargs="+", default=[1e-3, 1e-4, 1e-5, 1e-6])
    args = ap.parse_args()
    exact = motion(0.0, args.ms)
    for v_reg in args.vreg:
        print(f"v_reg {v_reg:g} m/s: off the exact law by {np.max(np.abs(motion(v_reg, args.ms) - exact)):.2g} m")
    below, above = motion(0.99 * STICK_SPEED, args.ms), motion(1.01 * STICK_SPEED, args.ms)
    print(f"across the band's edge ({0.99 * STICK_SPEED:g} against {1.01 * STICK_SPEED:g} m/s): "
          f"{np.max(np.abs(below - above)):.2g} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

#!/usr/bin/env python3
"""The default scene's cost in two checkouts, interleaved: before/after figures on a noisy machine.

    python tools/bench_checkouts.py OTHER_CHECKOUT [THIS_CHECKOUT] [--pairs 6] [--reps 7]

Each round runs, in a fresh process per checkout (its own package on sys.path, its own kernel
cache), the fastest of ``--reps`` runs of ``Simulation.step(n)`` over 1 s simulated of that
checkout's ``config/truss_cell.yaml``, in CPU time, A B A B ...; prints each pair and the median of
the pair ratios. Works with this layout and with the flat one before it (``spherical_joint_sim.scene``).
Make the other checkout with ``git worktree add /some/dir COMMIT``.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = r'''
import json, os, sys, time
root = sys.argv[1]; reps = int(sys.argv[2])
sys.path.insert(0, root)
if os.path.isdir(os.path.join(root, "spherical_joint_sim", "core")):
    from spherical_joint_sim.core.scene import Scene
else:
    from spherical_joint_sim.scene import Scene
import spherical_joint_sim
assert spherical_joint_sim.__file__.startswith(root), spherical_joint_sim.__file__
from spherical_joint_sim.simulation import Simulation
scene = Scene.from_yaml(os.path.join(root, "config", "truss_cell.yaml"))
sim = Simulation(scene)
sim.step(10)                                   # compile or load the kernels
n = int(round(scene["node.rate"]))
best, steps = [], 0
for _ in range(reps):
    sim.reset()
    t0 = time.process_time()
    sim.step(n)
    best.append(1e3 * (time.process_time() - t0))
    steps = sim.method.stats()["steps"]
print(json.dumps({"ms_per_s": min(best), "steps": steps}))
'''


def one(root: Path, reps: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(root.resolve()), str(reps)], capture_output=True,
                         text=True, cwd=root, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", type=Path, help="the checkout to compare with (e.g. the commit before)")
    ap.add_argument("this", type=Path, nargs="?", default=Path(__file__).resolve().parents[1])
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--reps", type=int, default=7)
    args = ap.parse_args(argv)
    ratios = []
    for i in range(args.pairs):
        a, b = one(args.other, args.reps), one(args.this, args.reps)
        ratios.append(b["ms_per_s"] / a["ms_per_s"])
        print(f"pair {i + 1}: {args.other.name} {a['ms_per_s']:.3f} ms ({a['steps']} steps), "
              f"{args.this.name} {b['ms_per_s']:.3f} ms ({b['steps']} steps), ratio {ratios[-1]:.3f}")
    print(f"median ratio this / other: {statistics.median(ratios):.3f} (ms CPU per simulated second, "
          f"fastest of {args.reps} per run)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

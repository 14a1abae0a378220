"""Error and wall time against solver.rtol (not a test): the figures behind docs/integration.md.

    /tmp/venv/bin/python tools/bench_tolerance.py                       # reference scene
    /tmp/venv/bin/python tools/bench_tolerance.py --set model.friction=none
    /tmp/venv/bin/python tools/bench_tolerance.py --rtol 5e-9 --set node.rate=10 --no-error   # landing on samples

Per rtol (atol = rtol * 1e-3, as in ``spherical-joint-sim bench``): steps and right-hand sides per
simulated second, wall time per simulated second (fastest of --repeats runs of ``Simulation.step``
over --duration, numba cache warm), and the pointwise error / clearance against ``accuracy.reference``
over its horizon (at most 50 ms). Runs on this checkout's code, also on older commits
(``git worktree add /tmp/old 6ab72ed && python tools/bench_tolerance.py`` from there, with this file
copied in).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from spherical_joint_sim.analysis import accuracy  # noqa: E402
from spherical_joint_sim.cli.simulate import parse_overrides  # noqa: E402
from spherical_joint_sim.core.scene import Scene  # noqa: E402
from spherical_joint_sim.simulation import Simulation, simulate  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", default=None, help="parameters file (default: config/truss_cell.yaml)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override")
    parser.add_argument("--rtol", type=float, nargs="+", default=[1e-6, 1e-7, 1e-8, 5e-9, 2e-9, 1e-9, 1e-10])
    parser.add_argument("--duration", type=float, default=1.0, help="simulated time of the timed runs [s]")
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--no-error", action="store_true", help="timing only (no reference runs)")
    args = parser.parse_args()
    params = args.params or Path(__file__).resolve().parents[1] / "config" / "truss_cell.yaml"
    scene = Scene.from_yaml(params).with_values(parse_overrides(args.set))
    ref = None if args.no_error else accuracy.reference(scene, 0.05)
    if ref is not None:
        print(f"reference horizon {ref.horizon * 1e3:.0f} ms (tolerances agree to {ref.agreement:.1e})")
    print(f"{'rtol':>8} {'steps/s':>9} {'rhs/s':>9} {'ms/sim s':>9} {'error':>9}")
    for rtol in args.rtol:
        sc = scene.with_values({"solver.rtol": rtol, "solver.atol": rtol * 1e-3})
        error = float("nan") if ref is None else ref.error(simulate(sc, ref.horizon))
        Simulation(sc).step(2)                                   # compile / load the cache
        best = float("inf")
        for _ in range(args.repeats):
            sim = Simulation(sc)
            n = int(round(args.duration / sim.dt))
            t0 = time.perf_counter()
            sim.step(n)
            best = min(best, time.perf_counter() - t0)
        st = sim.method.stats()
        print(f"{rtol:8.0e} {st['steps'] / args.duration:9.0f} {st['rhs_evals'] / args.duration:9.0f} "
              f"{1e3 * best / args.duration:9.2f} {error:9.1e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

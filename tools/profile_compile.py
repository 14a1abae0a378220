"""Cold compile of the kernels a scene needs, per kernel: run in a fresh process with an empty cache.

    python tools/profile_compile.py [--params config/truss_cell.yaml] [--set NAME=VALUE ...]

Prints the wall and CPU time of the first step (everything compiled from scratch, cache empty) and
the compile time numba reports for each dispatcher (``numba.core.event`` "numba:compile"; a kernel's
time includes the kernels it calls that were not compiled before). The empty cache is a temporary
directory, removed at the end.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", default=str(ROOT / "config" / "truss_cell.yaml"))
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="sjs-cold-") as cache:
        os.environ["SPHERICAL_JOINT_SIM_CACHE_DIR"] = cache
        return profile(args)


def profile(args) -> int:
    t0 = time.perf_counter()
    from numba.core import event
    from spherical_joint_sim.cli.simulate import parse_overrides
    from spherical_joint_sim.core.scene import Scene
    from spherical_joint_sim.simulation import Simulation
    t_import = time.perf_counter() - t0
    scene = Scene.from_yaml(args.params).with_values(parse_overrides(args.set))
    rec = event.RecordingListener()
    event.register("numba:compile", rec)
    t1, c1 = time.perf_counter(), time.process_time()
    Simulation(scene).step(2)
    t_first, c_first = time.perf_counter() - t1, time.process_time() - c1
    starts = {}
    times = {}
    for ts, ev in rec.buffer:
        key = ev.data["dispatcher"].py_func.__module__.rsplit(".", 1)[-1] + "." + ev.data["dispatcher"].py_func.__name__
        if ev.is_start:
            starts[id(ev.data["dispatcher"]), str(ev.data["args"])] = ts
        else:
            k = (id(ev.data["dispatcher"]), str(ev.data["args"]))
            times[key] = times.get(key, 0.0) + ts - starts.pop(k, ts)
    print(f"imports {t_import:.2f} s, first step (cold compile) {t_first:.2f} s wall, {c_first:.2f} s CPU")
    for name, t in sorted(times.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"  {t:7.2f} s  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

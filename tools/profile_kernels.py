"""Where the compiled kernels spend their time (not a test): run under ``perf record``.

    perf record -F 2000 -o /tmp/perf.data /tmp/venv/bin/python tools/profile_kernels.py [--seconds 20]
    perf report -i /tmp/perf.data --no-children --sort dso,symbol

Runs the default scene (or --set overrides) for --seconds of wall time with numba's on-disk cache
off (functions loaded from the cache have no symbols), then writes /tmp/perf-<pid>.map, the symbol
map perf reads for JIT code, from the address of every compiled function.
"""
from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from pathlib import Path

import numba.core.dispatcher as _dispatcher

_dispatcher.Dispatcher.enable_caching = lambda self: None        # fresh compile: symbols available
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from numba.core.registry import CPUDispatcher  # noqa: E402

from spherical_joint_sim.cli.simulate import parse_overrides  # noqa: E402
from spherical_joint_sim.core.scene import Scene  # noqa: E402
from spherical_joint_sim.simulation import Simulation  # noqa: E402


def write_perf_map() -> Path:
    """/tmp/perf-<pid>.map: each compiled function's address, its extent up to the next one."""
    entries = {}
    for obj in gc.get_objects():
        if not isinstance(obj, CPUDispatcher):
            continue
        for cres in obj.overloads.values():
            lib = cres.library
            for fn in lib._final_module.functions:
                if not fn.is_declaration:
                    addr = lib.get_pointer_to_function(fn.name)
                    if addr:
                        entries[addr] = fn.name
    path = Path(f"/tmp/perf-{os.getpid()}.map")
    addrs = sorted(entries)
    with path.open("w") as f:
        for a, b in zip(addrs, addrs[1:] + [addrs[-1] + 4096]):
            f.write(f"{a:x} {min(b - a, 1 << 20):x} {entries[a]}\n")
    return path


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override")
    parser.add_argument("--seconds", type=float, default=20.0, help="wall time of the profiled loop")
    args = parser.parse_args()
    scene = Scene.from_yaml(Path(__file__).resolve().parents[1] / "config" / "truss_cell.yaml")
    scene = scene.with_values(parse_overrides(args.set))
    Simulation(scene).step(5)
    t0 = time.time()
    while time.time() - t0 < args.seconds:
        Simulation(scene).step(1000)
    print(f"symbol map: {write_perf_map()}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

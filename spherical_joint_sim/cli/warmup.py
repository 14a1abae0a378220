"""``warmup``: compile the integration kernels (and simulate's CSV formatter) into this machine's cache
now, not at the first run.

One cache serves every install of the same sources on the machine (a venv, a colcon workspace);
``tools/setup.sh`` runs this, so that the first ``simulate`` or node start loads instead of compiling.
"""
from __future__ import annotations

import time

HELP = "compile the integration kernels into this machine's cache (once per installed version)"


def add_arguments(parser) -> None:
    parser.add_argument("--params", default=None,
                        help="parameters file whose scene is compiled (default: the package's config)")
    parser.add_argument("--methods", default="dop853,paper_euler", metavar="LIST",
                        help="comma-separated solver.method names to compile, or 'all' "
                             "(default: dop853,paper_euler: the default method and the paper's)")


def run(args) -> int:
    from ..core import jit
    from ..core.parameters import ParameterError
    from ..core.scene import Scene, default_params_file
    from ..simulation import Simulation
    scene = Scene.from_yaml(args.params or default_params_file())
    if not jit.JIT_ENABLED:
        print("SPHERICAL_JOINT_SIM_NO_JIT is set: nothing to compile")
        return 0
    from ..integrators import METHODS
    methods = list(METHODS) if args.methods == "all" else [m.strip() for m in args.methods.split(",")]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ParameterError(f"--methods: unknown {', '.join(unknown)}: one of {', '.join(METHODS)} or all")
    for method in methods:                    # one kernel set per method serves every scene
        sim = Simulation(scene.with_values({"solver.method": method}))
        cold = not jit.is_warm(sim.kernel_family)
        t0 = time.perf_counter()
        sim.current_sample()
        sim.step(2)
        state = "compiled" if cold else "already in the cache, loaded"
        print(f"{method} kernels: {state} in {time.perf_counter() - t0:.1f} s")
    import numpy as np
    from ..core.csvfile import format_rows
    t0 = time.perf_counter()
    format_rows(np.ones((1, 1)))              # simulate's CSV formatter (~2 s of CPU cold)
    print(f"CSV writer kernel: ready in {time.perf_counter() - t0:.1f} s")
    print(f"cache: {jit.cache_dir()}")
    return 0

"""``warmup``: compile the integration kernels into this machine's cache now, not at the first run.

One cache serves every install of the same sources on the machine (a venv, a colcon workspace);
``tools/setup.sh`` runs this, so that the first ``simulate`` or node start loads instead of compiling.
"""
from __future__ import annotations

import time

HELP = "compile the integration kernels into this machine's cache (once per installed version)"


def add_arguments(parser) -> None:
    parser.add_argument("--params", default=None,
                        help="parameters file whose scene is compiled (default: the package's config)")


def run(args) -> int:
    from ..core import jit
    from ..core.parameters import ParameterError
    from ..core.scene import Scene, default_params_file
    from ..simulation import Simulation
    try:
        scene = Scene.from_yaml(args.params or default_params_file())
    except ParameterError as exc:
        print(f"spherical-joint-sim warmup: {exc}")
        return 2
    if not jit.JIT_ENABLED:
        print("SPHERICAL_JOINT_SIM_NO_JIT is set: nothing to compile")
        return 0
    for method in ("dop853", "paper_euler"):      # the two kernel families: every scene and method
        sim = Simulation(scene.with_values({"solver.method": method}))
        cold = not jit.is_warm(sim.kernel_family)
        t0 = time.perf_counter()
        sim.current_sample()
        sim.step(2)
        state = "compiled" if cold else "already in the cache, loaded"
        print(f"{sim.kernel_family} kernels: {state} in {time.perf_counter() - t0:.1f} s")
    print(f"cache: {jit.cache_dir()}")
    return 0

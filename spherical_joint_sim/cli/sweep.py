"""``spherical-joint-sim sweep``: a sweep, Monte Carlo runs over a parameter grid (paper Figs. 6-8)."""
from __future__ import annotations

import argparse
import sys

HELP = "sweep: N seeded runs per grid point of varied parameters, statistics table, CSV/JSON/PNG"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--params", required=True, metavar="FILE", help="ROS 2 parameters file")
    parser.add_argument("--vary", action="append", required=True, metavar="NAME=a:b:n",
                        help="varied parameter (dotted name): n values from a to b, or NAME=v1,v2,...; "
                             "repeat for a grid")
    parser.add_argument("--log", action="store_true", help="geometric spacing for a:b:n")
    parser.add_argument("--runs", type=int, default=10, help="runs per grid point (default 10)")
    parser.add_argument("--duration", type=float, default=0.5, help="simulated time per run [s]")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter of the file for every run")
    parser.add_argument("--keep-excitation", action="store_true",
                        help="use the file's excitation.source (default: arma in sweeps)")
    parser.add_argument("--seed", type=int, default=None, help="base seed (default: excitation.seed)")
    parser.add_argument("--no-modes", action="store_true", help="skip the per-run modal identification")
    parser.add_argument("--max-order", type=int, default=12, help="largest AR order of the identification")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask distributed scheduler (needs the 'cluster' extra)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes (default: cores)")
    parser.add_argument("--progress", choices=["auto", "on", "off"], default="auto",
                        help="progress bar on stderr (auto: when stderr is a terminal)")


def run(args: argparse.Namespace) -> int:
    from ..core.parameters import ParameterError
    from ..core.scene import Scene
    from ..analysis.sweep import Sweep, parse_vary, write_outputs
    from .simulate import parse_overrides

    try:
        if args.workers is not None and args.workers < 1:
            raise ValueError(f"--workers must be >= 1 (local worker processes), got {args.workers}")
        if not args.max_order >= 1:
            raise ValueError(f"--max-order must be >= 1, got {args.max_order}")
        scene = Scene.from_yaml(args.params).with_values(parse_overrides(args.set))
        axes = [parse_vary(v, args.log) for v in args.vary]
        fixed = {} if args.keep_excitation else {"excitation.source": "arma"}
        identify = None if args.no_modes else {"max_order": args.max_order}
        sweep = Sweep(scene.to_parameters(), axes, runs=args.runs, duration=args.duration,
                      base_seed=args.seed, fixed=fixed, identify=identify)
        sweep.validate()
        if args.scheduler:
            from ..analysis.sweep import dask_client
            dask_client()
    except (ParameterError, ValueError, OSError, ImportError) as exc:
        print(f"spherical-joint-sim sweep: {exc}", file=sys.stderr)
        return 2
    progress = {"on": True, "off": False}.get(args.progress, sys.stderr.isatty())
    try:
        result = sweep.run(workers=args.workers, scheduler=args.scheduler, progress=progress)
    except OSError as exc:
        if not args.scheduler:
            raise
        print(f"spherical-joint-sim sweep: --scheduler {args.scheduler}: {exc}", file=sys.stderr)
        return 2
    paths = write_outputs(result, args.out)
    names = [a.name for a in axes]
    print(f"{len(sweep.tasks)} runs ({len(result.points)} points x {args.runs}) of {args.duration} s "
          f"in {result.elapsed:.1f} s wall ({result.config['executor']})")
    head = " ".join(f"{n:>16}" for n in names)
    print(f"{head} {'peak F [N]':>12} {'95 % interval':>17} {'RMS F [N]':>11} {'contacts':>9} "
          f"{'omega1 [rad/s]':>15}")
    for p in result.points:
        vals = " ".join(f"{p[n]:16.6g}" for n in names)
        ci = f"{p['peak_force_ci_low']:.4g}..{p['peak_force_ci_high']:.4g}"
        print(f"{vals} {p['peak_force_mean']:12.4g} {ci:>17} {p['rms_force_mean']:11.4g} "
              f"{p['contacts_mean']:9.1f} {p['frequency_1_mean']:15.5g}")
    print("(95 % intervals: bootstrap percentile over the runs)")
    print("wrote " + ", ".join(paths.values()))
    return 0

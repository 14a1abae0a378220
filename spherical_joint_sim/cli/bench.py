"""``bench [--scenes reference,planar] [--duration 1] [--out DIR]``: speed against error of every method."""
from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..core.parameters import ParameterError
from ..core.scene import Scene, default_params_file

HELP = "speed against error of every method, beside SciPy and Exudyn (JSON, markdown, PNG)"
SCENES = ("reference", "planar")


def add_arguments(parser) -> None:
    parser.add_argument("--scenes", default=",".join(SCENES),
                        help="comma-separated: reference (the parameters file as given), planar "
                             "(frictionless planar peers' scene)")
    parser.add_argument("--params", default=None, metavar="FILE",
                        help="parameters file of the reference scene (default: config/truss_cell.yaml)")
    parser.add_argument("--duration", type=float, default=1.0, metavar="S",
                        help="simulated time of our methods' runs and of the statistics [s]")
    parser.add_argument("--peer-duration", type=float, default=0.2, metavar="S",
                        help="simulated time of the SciPy / Exudyn runs [s] (at least the error horizon)")
    parser.add_argument("--horizon", type=float, default=0.05, metavar="S",
                        help="longest horizon of the pointwise error [s]")
    parser.add_argument("--out", default="bench", metavar="DIR", help="output directory")
    parser.add_argument("--quick", action="store_true", help="fewer settings (smoke test)")
    parser.add_argument("--windows", default=None, metavar="A:B,C:D",
                        help="instead of the work-precision bench: the default method's cost per simulated "
                             "second in windows of one long run of the reference scene, e.g. 0:10,25:35,290:300 "
                             "(writes windows.json and windows.md)")
    parser.add_argument("--no-compile-probe", action="store_true",
                        help="skip measuring numba compile time from an empty cache (a child process)")


def run(args) -> int:
    from ..analysis import bench
    names = [s.strip() for s in args.scenes.split(",") if s.strip()]
    unknown = [n for n in names if n not in SCENES]
    if unknown or not names:
        print(f"error: --scenes {args.scenes!r}: unknown {unknown}; choose from {', '.join(SCENES)}", file=sys.stderr)
        return 2
    if not args.duration > 0 or not args.peer_duration > 0 or not args.horizon > 0:
        print("error: --duration, --peer-duration and --horizon must be positive", file=sys.stderr)
        return 2
    try:
        base = Scene.from_yaml(args.params or default_params_file())
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    scenes = {"reference": base, "planar": bench.planar_scene(base)}
    command = "spherical-joint-sim " + " ".join(shlex.quote(a) for a in args._argv)
    if args.windows:
        import json
        try:
            windows = bench.parse_windows(args.windows)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        rows = bench.horizon_windows(base, windows)
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "windows.json").write_text(json.dumps({"command": command, "rows": rows}, indent=1))
        text = bench.windows_markdown(rows, base, command.strip())
        (out / "windows.md").write_text(text)
        print(text, end="")
        return 0
    result = bench.run({n: scenes[n] for n in names}, Path(args.out), args.duration, args.peer_duration,
                       args.horizon, args.quick, command.strip(), compile_probe=not args.no_compile_probe)
    out = Path(args.out).resolve()
    print(f"wrote {out / 'bench.json'}, {out / 'bench.md'}, {out / 'work_precision.png'}")
    for k, v in result["speedups"].items():
        print(f"  default vs {k}: x{v['speedup']:.0f} ({v['peer']})")
    return 0

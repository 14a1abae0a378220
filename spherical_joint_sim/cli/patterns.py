"""``spherical-joint-sim patterns run.{mcap,csv}``: the contact pattern of a run (paper Figs. 4-5).

Prints contacts per second, time in contact and the four frequency components the paper names
(contact oscillation, link oscillation, contact frequency, contact asymptote) beside their theory,
and draws Fig. 4 (relative displacement against the clearance, with a zoom on a few impacts).
Without a file, ``--params FILE --duration S`` simulates the run first.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HELP = "contact pattern of a run: contacts, time in contact, the paper's four frequency components, Fig. 4"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", nargs="?", help="MCAP recording or the CSV of simulate "
                                                "(omit it to simulate --params for --duration)")
    parser.add_argument("--params", metavar="FILE", help="parameters file: the run's (needed for a CSV) "
                                                         "or the scene to simulate")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated time [s] when no file is given")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter of --params (when simulating)")
    parser.add_argument("--start", type=float, default=None, metavar="S", help="from this time on [s]")
    parser.add_argument("--end", type=float, default=None, metavar="S", help="up to this time [s]")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the contact pattern (Fig. 4 style)")
    parser.add_argument("--zoom", type=int, default=4, help="contacts shown in the zoom (default 4)")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of a table")


def _fail(message: str, code: int = 2) -> int:
    print(f"spherical-joint-sim patterns: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    from ..analysis.patterns import contact_pattern
    from ..analysis.plots import draw_contact_pattern
    from ..core.parameters import ParameterError
    from ..core.scene import Scene
    if args.zoom < 1:
        return _fail(f"--zoom must be >= 1, got {args.zoom}")
    for name in ("start", "end", "duration"):
        v = getattr(args, name)
        if v is not None and not np.isfinite(v):
            return _fail(f"--{name} must be a finite time [s], got {v}")
    if args.start is not None and args.end is not None and not args.end > args.start:
        return _fail(f"--end {args.end:g} must be later than --start {args.start:g}")
    from ._paths import distinct_outputs, plot_path
    try:
        plot_path("--plot", args.plot)
        distinct_outputs({"--plot": args.plot}, {"the recording": args.path, "--params": args.params})
    except ParameterError as exc:
        return _fail(str(exc))
    scene = None
    if args.params:
        try:
            scene = Scene.from_yaml(args.params)
            if args.set:
                from .simulate import parse_overrides
                scene = scene.with_values(parse_overrides(args.set))
        except (ParameterError, OSError) as exc:
            return _fail(f"--params {args.params}: {exc}")
    if args.path is None:
        if scene is None or args.duration is None:
            return _fail("give a recording (run.mcap or run.csv) or --params FILE --duration S to simulate")
        if not args.duration > 0:
            return _fail(f"--duration must be positive [s], got {args.duration}")
        from ..analysis.runs import Run, window
        from ..simulation import simulate
        s = simulate(scene, args.duration)
        run_ = window(Run(s.t, s.ball_position, s.socket_position, s.excitation, s.force,
                          scene.to_parameters(), "simulation"), args.start, args.end)
        label = f"simulated {args.duration:g} s of {args.params}"
    else:
        path = Path(args.path)
        if not path.is_file():
            return _fail(f"{path}: no such file")
        from ..analysis.runs import CsvError, load_run
        from ..recording import NotMcapError
        try:
            run_ = load_run(path, args.start, args.end)
        except Exception as exc:                    # a damaged or foreign file: say which and why
            bad_input = isinstance(exc, (NotMcapError, CsvError))
            return _fail(f"{path}: cannot read the recording: {exc}", 2 if bad_input else 1)
        label = str(path)
    params = scene.to_parameters() if scene is not None else run_.parameters
    from ..analysis.runs import clearance_in_force, clearance_of
    clearance = clearance_in_force(run_, params)
    if clearance is None:
        return _fail(f"{label}: the file carries no joint.clearance (a CSV): pass --params FILE")
    if run_.socket_position is None:
        return _fail(f"{label}: no socket position in the file (socket_pose)", 1)
    try:
        cp = contact_pattern(run_.t, run_.ball_position, run_.socket_position, clearance, params)
    except ValueError as exc:
        return _fail(f"{label}: {exc}", 1)
    cp.notes[:0] = list(run_.notes)
    if args.plot:
        p = params or {}
        start = clearance_of(run_, params)           # (the figure draws the start's clearance)
        title = (f"contact pattern: clearance {start * 1e3:g} mm, {p.get('excitation.source', '?')} "
                 f"excitation, mu {p.get('joint.friction_coefficient', float('nan')):g}")
        try:
            draw_contact_pattern(run_.t, run_.ball_position, run_.socket_position, run_.force, start,
                                 args.plot, title, args.zoom, "; ".join(cp.notes) or None)
        except OSError as exc:
            return _fail(f"--plot {args.plot}: {exc.strerror or exc}")
    if args.json:
        doc = {"source": label, **cp.to_dict()}
        if args.plot:
            doc["plot"] = str(args.plot)
        print(json.dumps(doc, indent=2))
    else:
        print(label)
        print(cp.summary())
        if args.plot:
            print(f"contact pattern plot: {args.plot}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m spherical_joint_sim.cli.patterns ...`` (the same as the subcommand)."""
    from . import OneLineParser
    parser = OneLineParser(prog="spherical-joint-sim patterns", description=HELP)
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

"""``simulate --params FILE --duration S --out run.{csv,mcap}``: the node's run without DDS."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ..core.samples import CSV_HEADER
from ..core.scene import ParameterError, Scene
from ..core.progress import ProgressBar
from ..simulation import Simulation
from ._signals import sigterm_raises

HELP = "run a scene offline and write its samples (CSV, or MCAP with the node's topics)"


def add_arguments(parser) -> None:
    parser.add_argument("--params", required=True, metavar="FILE",
                        help="ROS 2 parameters file (e.g. config/truss_cell.yaml)")
    parser.add_argument("--duration", required=True, type=float, metavar="S", help="simulated time [s]")
    parser.add_argument("--out", required=True, metavar="PATH", help="output file: .csv or .mcap")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a parameter (YAML value), e.g. --set joint.clearance=2e-4")
    parser.add_argument("--plot", metavar="PNG", help="also draw the contact pattern (Fig. 4 style)")
    parser.add_argument("--progress", action="store_true", help="progress bar even when not a terminal")


def parse_overrides(items: list[str]) -> dict:
    from ..core.scene import load_yaml
    changes = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE")
        changes[name.strip()] = load_yaml(text)
    return changes


def open_writer(path: Path, scene: Scene):
    """A writer with ``write(samples)`` and ``close()`` for the file's extension."""
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return CsvWriter(path)
    if suffix == ".mcap":
        from ..recording import McapRecorder
        return McapRecorder(path, scene.to_parameters())
    raise ValueError(f"--out {str(path)!r}: unknown file type {suffix!r} (use .csv or .mcap)")


class CsvWriter:
    """Streams rows ``CSV_HEADER`` (one per output sample)."""

    def __init__(self, path: Path):
        self._file = open(path, "w", newline="")
        self._file.write(CSV_HEADER + "\n")

    def write(self, samples) -> None:
        np.savetxt(self._file, samples.csv_rows(), delimiter=",", fmt="%.17g")

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def flush(self) -> None:
        self._file.flush()


def run(args) -> int:
    try:
        scene = Scene.from_yaml(args.params)
        if args.set:
            scene = scene.with_values(parse_overrides(args.set))
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not args.duration > 0:
        print(f"error: --duration must be positive, got {args.duration}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        writer = open_writer(out, scene)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sim = Simulation(scene)
    progress = ProgressBar("simulate", enabled=True if args.progress else None)
    keep = [] if args.plot else None
    n = 0
    try:
        with sigterm_raises():
            for block in sim.run(args.duration, progress=progress):
                writer.write(block)
                n += len(block)
                if keep is not None:
                    keep.append(block)
    except KeyboardInterrupt:                   # (finally closes the file)
        print(f"interrupted at t = {sim.t:.6g} s: wrote {n} samples to {out.resolve()}", file=sys.stderr)
        return 130
    finally:
        writer.close()
    print(f"wrote {n} samples ({args.duration} s at {scene['node.rate']:g} Hz, "
          f"method {scene['solver.method']}) to {out.resolve()}")
    if keep is not None:
        from ..analysis.plots import contact_pattern
        from ..core.samples import Samples
        contact_pattern(Samples.concatenate(keep), scene, args.plot)
        print(f"contact pattern plot: {Path(args.plot).resolve()}")
    return 0

"""``simulate --params FILE --duration S --out run.{csv,mcap}``: the node's run without DDS."""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from ..core.csvfile import format_rows
from ..core.samples import csv_header
from ..core.parameters import ParameterError
from ..core.scene import Scene
from ..integrators import IntegrationError
from ..core.progress import ProgressBar
from ..simulation import Simulation
from ._paths import distinct_outputs, plot_path
from ._signals import stop_signals_raise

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


#: Longest run ``simulate`` accepts [s] (a bound, so that a typo such as 1e300 does not run forever).
MAX_DURATION = 1.0e8


def parse_overrides(items: list[str]) -> dict:
    """``--set NAME=VALUE`` items (VALUE in YAML) as a dotted-name map; ParameterError names a bad one."""
    import yaml
    from ..core.parameters import load_yaml
    changes = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            raise ParameterError(f"--set {item!r}: expected NAME=VALUE, e.g. --set joint.clearance=2e-4")
        try:
            changes[name.strip()] = load_yaml(text)
        except yaml.YAMLError as exc:
            raise ParameterError(f"--set {item!r}: the value is not valid YAML ({' '.join(str(exc).split())})") from None
    return changes


def check_duration(duration: float, sample_interval: float) -> None:
    """--duration: finite, at least one sample interval, at most MAX_DURATION."""
    if not (duration >= sample_interval and duration <= MAX_DURATION):
        raise ParameterError(f"--duration {duration!r}: expected a number of seconds from one sample "
                             f"interval ({sample_interval:g} s, 1 / node.rate) to {MAX_DURATION:g}")


def open_writer(path: Path, scene: Scene):
    """A writer with ``write(samples)`` and ``close()`` for the file's extension."""
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return CsvWriter(path, scene.joints)
    if suffix == ".mcap" and scene.joints > 1:
        raise ValueError(f"--out {str(path)!r}: recordings of a truss (truss.cells = {scene.joints}) are not "
                         "written yet; use a .csv")
    if suffix == ".mcap":
        return McapWriter(path, scene)
    raise ValueError(f"--out {str(path)!r}: unknown file type {suffix!r} (use .csv or .mcap)")


class McapWriter:
    """The node's topics into an MCAP (``recording.McapRecorder``): every sample's wrench, poses and
    excitation, and at ``node.marker_rate`` of simulated time the joint's MarkerArray on ``/markers``
    (``recording.markers``: the node's contents), each written in time order."""

    def __init__(self, path: Path, scene: Scene):
        from ..interface import topics as T
        from ..recording import McapRecorder
        from ..recording.markers import MarkerSerializer, MarkerTrack
        self.scene, self.track = scene, MarkerTrack(scene["node.marker_rate"])
        topics = {base: "/" + base for base in T.RECORDED_TOPICS}
        if self.track.every_ns:
            topics[T.MARKERS] = "/" + T.MARKERS
        self.recorder = McapRecorder(path, scene.to_parameters(), topics=topics)
        self.markers = MarkerSerializer(T.WORLD_FRAME) if self.track.every_ns else None

    def write(self, samples) -> None:
        from ..interface import topics as T
        from ..recording.markers import joint_markers
        stamps = T.stamp_ns(samples.t)
        start = 0
        for i in self.track.due(stamps):
            self.recorder.write(_rows(samples, start, i + 1))
            self.recorder.write_message(T.MARKERS, int(stamps[i]),
                                        self.markers.payload(int(stamps[i]), joint_markers(samples, i, self.scene)))
            start = i + 1
        if start < len(samples):
            self.recorder.write(_rows(samples, start, len(samples)))

    def close(self) -> None:
        self.recorder.close()

    @property
    def samples_on_disk(self) -> int:
        return self.recorder.samples_on_disk


def _rows(samples, a: int, b: int):
    """Samples ``a`` to ``b`` - 1 of a block (the whole block when that is all of it)."""
    if a == 0 and b == len(samples):
        return samples
    from dataclasses import fields, replace
    return replace(samples, **{f.name: getattr(samples, f.name)[a:b] for f in fields(samples)})


class CsvWriter:
    """Streams rows under ``csv_header(joints)`` (one per output sample), a block per write (formatted first, then
    written in one call). Each value is decimal digits that read back to the same float64: the shortest
    such digits for ~99.8 % of values, up to 17 significant digits otherwise, never an inexact one
    (:func:`spherical_joint_sim.core.csvfile.format_rows`); Python ``repr``'s layout (``0.00015``,
    ``1.5e-05``, ``0.0``). Unbuffered (``os.write``): ``rows`` counts the complete rows on disk, also
    after a write error (a full disk), and closing never fails on data left in a buffer."""

    def __init__(self, path: Path, joints: int = 1):
        self.path = path
        self.rows = 0
        try:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot create {path}: {exc.strerror}") from None
        try:
            self._write(csv_header(joints).encode("ascii") + b"\n", header=True)
        except OSError:
            self.close()
            raise

    def write(self, samples) -> None:
        self._write(format_rows(samples.csv_rows()))

    def _write(self, data: bytes, header: bool = False) -> None:
        view, done = memoryview(data), 0
        try:
            while done < len(view):
                done += os.write(self._fd, view[done:])
        except OSError as exc:
            self.rows += bytes(view[:done]).count(b"\n") - (1 if header and done == len(view) else 0)
            raise OSError(exc.errno, f"writing {self.path}: {exc.strerror}") from None
        self.rows += 0 if header else data.count(b"\n")

    def close(self) -> None:
        if self._fd is not None:
            fd, self._fd = self._fd, None
            os.close(fd)

    def flush(self) -> None:
        pass

    @property
    def samples_on_disk(self) -> int:
        return self.rows


def run(args) -> int:
    """ParameterError, IntegrationError and OSError reach the CLI's one-line error path (exit 2)."""
    scene = Scene.from_yaml(args.params)
    if args.set:
        scene = scene.with_values(parse_overrides(args.set))
    check_duration(args.duration, scene.sample_interval)
    out = Path(args.out)
    if out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is a directory")
    plot_path("--plot", args.plot)
    distinct_outputs({"--out": args.out, "--plot": args.plot}, {"--params": args.params})
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        writer = open_writer(out, scene)
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    sim = Simulation(scene)
    progress = ProgressBar("simulate", enabled=True if args.progress else None)
    keep = [] if args.plot else None
    from ..analysis.patterns import ContactSampling
    samplings = [ContactSampling(c, scene["node.rate"], dict(scene.values)) for c in scene.per_joint("clearance")]
    written = 0                                 # samples whose write returned (a block is one write)
    try:
        with stop_signals_raise():
            for block in sim.run(args.duration, progress=progress):
                writer.write(block)
                written += len(block)
                for k, sampling in enumerate(samplings):      # (each joint of a truss)
                    joint = block.joint(k)
                    sampling.add(joint.ball_position, joint.socket_position)
                if keep is not None:
                    keep.append(block)
    except KeyboardInterrupt:                   # (finally closes the file)
        _close(writer, out)
        print(f"interrupted at t = {sim.t:.6g} s: wrote {writer.samples_on_disk} samples to {out.resolve()}",
              file=sys.stderr)
        return 130
    except IntegrationError as exc:
        _close(writer, out)
        raise IntegrationError(f"{_drive_beyond_the_joint(scene)}{exc} (samples before it in {out}: {written})") \
            from None
    except OSError as exc:
        _close(writer, out)
        raise OSError(exc.errno, _kept(exc, writer, out)) from None
    try:
        writer.close()
    except OSError as exc:
        raise OSError(exc.errno, _kept(exc, writer, out)) from None
    print(f"wrote {written} samples ({args.duration} s at {scene['node.rate']:g} Hz, "
          f"method {scene['solver.method']}) to {out.resolve()}")
    unresolved = min(samplings, key=lambda s: s.median if s.median == s.median else math.inf).note
    if keep is not None:
        from ..analysis.plots import contact_pattern
        from ..core.samples import Samples
        try:
            contact_pattern(Samples.concatenate(keep), scene, args.plot, note=unresolved)
        except OSError as exc:
            raise OSError(exc.errno, f"--plot {args.plot}: {exc.strerror} (the samples are in {out})") from None
        print(f"contact pattern plot: {Path(args.plot).resolve()}")
    if unresolved:                              # last: an error above stays the one line on stderr
        print(f"spherical-joint-sim simulate: warning: {unresolved}", file=sys.stderr)
    return 0


def _drive_beyond_the_joint(scene: Scene) -> str:
    """When a failed run's harmonic amplitude exceeds what the joint carries at rest (the node's limit
    for a held input, ``ros.inputs.input_limit``), the words that name it, to put before the error."""
    from ..ros.inputs import input_limit
    amplitude, limit = float(scene["excitation.amplitude"]), input_limit(scene)
    if scene["excitation.source"] != "harmonic" or amplitude <= limit:
        return ""
    return (f"excitation.amplitude = {amplitude:g} m is {amplitude / limit:.3g} x the largest displacement this "
            f"joint carries at rest ({limit * 1e3:.3g} mm: the clearance, half a clearance of penetration and the "
            "link springs' deflection under that contact force), far outside the contact law's range; use a "
            "smaller excitation.amplitude. The integration stopped: ")


def _kept(exc: OSError, writer, out: Path) -> str:
    """The one line of a write error: what failed, and how many samples the file keeps."""
    what = exc.strerror or str(exc)
    if str(out) not in what:
        what = f"writing {out}: {what}"
    tail = "" if out.suffix.lower() != ".csv" else "; a row cut short is left out when it is read"
    return f"{what} ({writer.samples_on_disk} samples kept in {out}{tail})"


def _close(writer, out: Path) -> None:
    """Close after an error: a failing close (disk full) is reported, not raised over the first error."""
    try:
        writer.close()
    except OSError as exc:
        print(f"spherical-joint-sim simulate: closing {out}: {exc.strerror or exc}", file=sys.stderr)

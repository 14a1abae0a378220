"""A run for the offline analysis: read from the MCAP a recording writes or the CSV ``simulate`` writes.

Both give a :class:`Run` with the sample times and the ball/socket positions; what a file does not hold
is None (a CSV has no excitation and no parameters; its columns are
:data:`spherical_joint_sim.core.samples.CSV_HEADER`). A window ``start <= t <= end`` [s, on the file's
own time axis: the simulation time of ``simulate``'s files, the log time of a recording] selects part
of the run.
"""
from __future__ import annotations

import inspect
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..core.samples import CSV_HEADER

TIME_TOLERANCE = 1e-9        # [s]: the stamps' resolution (integer nanoseconds)

__all__ = ["Run", "load_run", "read_csv", "window", "clearance_of"]


@dataclass(frozen=True)
class Run:
    """Arrays of one run, (N,) or (N, 3); None where the file has no such series."""

    t: np.ndarray                          # [s]
    ball_position: np.ndarray              # r2 [m]
    socket_position: np.ndarray | None     # r1 [m]
    excitation: np.ndarray | None          # socket (prescribed) or base (dynamic) displacement [m]
    force: np.ndarray | None               # contact + friction force on the ball [N]
    parameters: dict | None                # the run's flat dotted-name parameters, if the file has them
    source: str                            # 'mcap' or 'csv'
    truncated: bool = False
    notes: list = field(default_factory=list)   # what the reader had to assume or cut

    def __len__(self) -> int:
        return int(self.t.size)


def read_csv(path) -> Run:
    """The CSV of ``simulate`` (header ``CSV_HEADER``; extra columns are ignored)."""
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
    need = CSV_HEADER.split(",")
    missing = [c for c in need[:7] if c not in header]
    if missing:
        raise ValueError(f"not a simulate CSV: columns {', '.join(missing)} missing "
                         f"(expected the header {CSV_HEADER})")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"cannot parse the CSV rows: {exc}") from None
    if data.shape[1] != len(header):
        raise ValueError(f"the CSV rows have {data.shape[1]} columns, its header {len(header)}")
    col = {name: data[:, i] for i, name in enumerate(header)}
    vec = lambda a, b, c: np.column_stack([col[a], col[b], col[c]])   # noqa: E731
    socket = vec("socket_x", "socket_y", "socket_z")
    force = vec("fx", "fy", "fz") if {"fx", "fy", "fz"} <= col.keys() else None
    return Run(col["t"], vec("ball_x", "ball_y", "ball_z"), socket, None, force, None, "csv",
               notes=["CSV: no excitation column; the socket position stands in for the input "
                      "(it is the excitation for a prescribed socket)"])


def _read_mcap(path, start, end) -> tuple[Run, bool]:
    from ..recording import read_run
    takes_window = {"start", "end"} <= set(inspect.signature(read_run).parameters)
    rec = read_run(path, start=start, end=end) if takes_window else read_run(path)
    from ..core.parameters import flatten
    force = getattr(rec, "force", None)
    params = flatten(dict(rec.parameters)) if rec.parameters else None
    run = Run(np.asarray(rec.t, dtype=float), rec.ball_position, rec.socket_position, rec.excitation,
              None if force is None else np.asarray(force), params, "mcap",
              bool(getattr(rec, "truncated", False)))
    return run, takes_window


def window(run: Run, start: float | None = None, end: float | None = None) -> Run:
    """The samples with start <= t <= end (None: from the first / to the last); a time within
    ``TIME_TOLERANCE`` of a bound counts as on it (0.7 written as text reads back as 0.70000000000000007)."""
    if start is None and end is None:
        return run
    keep = np.ones(run.t.size, dtype=bool)
    if start is not None:
        keep &= run.t >= start - TIME_TOLERANCE
    if end is not None:
        keep &= run.t <= end + TIME_TOLERANCE
    cut = {k: (None if v is None else np.asarray(v)[keep])
           for k, v in (("t", run.t), ("ball_position", run.ball_position),
                        ("socket_position", run.socket_position), ("excitation", run.excitation),
                        ("force", run.force))}
    span = f"{run.t[0]:.6g}..{run.t[-1]:.6g} s" if run.t.size else "empty"
    lo = "start" if start is None else f"{start:g}"
    hi = "end" if end is None else f"{end:g}"
    return replace(run, **cut, notes=run.notes + [f"window {lo} .. {hi} s of the file's {span}: "
                                                  f"{int(keep.sum())} samples"])


def load_run(path, start: float | None = None, end: float | None = None) -> Run:
    """A run from ``.csv`` (``simulate``) or an MCAP recording, windowed to start <= t <= end [s]."""
    path = Path(path)
    if start is not None and end is not None and not end > start:
        raise ValueError(f"--end {end:g} must be later than --start {start:g}")
    if path.suffix.lower() == ".csv":
        run = read_csv(path)
        return window(run, start, end)
    run, windowed = _read_mcap(path, start, end)
    return run if windowed else window(run, start, end)


def clearance_of(run: Run, parameters: dict | None = None) -> float | None:
    """joint.clearance [m] from the given parameters, else from the recording's, else None."""
    for p in (parameters, run.parameters):
        if p and "joint.clearance" in p:
            return float(p["joint.clearance"])
    return None

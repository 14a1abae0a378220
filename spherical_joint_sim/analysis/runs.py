"""A run for the offline analysis: read from the MCAP a recording writes or the CSV ``simulate`` writes.

Both give a :class:`Run` with the sample times and the ball/socket positions; what a file does not hold
is None (a CSV has no excitation and no parameters; its columns are
:data:`spherical_joint_sim.core.samples.CSV_HEADER`). A window ``start <= t <= end`` [s, on the file's
own time axis: the simulation time of ``simulate``'s files, the log time of a recording] selects part
of the run.
"""
from __future__ import annotations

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


PIECE_SAMPLES = 100_000      # a long recording is read in time pieces of about this many ball_pose samples
                             # (1e6 samples, the command line's imports loaded: 299 MB peak RSS, one read
                             # 433 MB, about the same time; 50 000: 271 MB)


def _span(path) -> tuple[float, float, int] | None:
    """(first, last log time [s], ball_pose messages) from the summary; None without a usable one."""
    from mcap.reader import make_reader
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
        stats = summary.statistics
        count = sum(stats.channel_message_counts.get(c.id, 0) for c in summary.channels.values()
                    if c.topic.rsplit("/", 1)[-1] == "ball_pose")
        return stats.message_start_time / 1e9, stats.message_end_time / 1e9, int(count)
    except Exception:                         # no summary (a cut-off file) or a foreign one: one read
        return None


def _pieces(path, start, end) -> tuple[list[tuple[float | None, float | None]], int | None]:
    """Time windows that tile start..end, and the file's ball_pose message count (None without a
    summary). Several windows when the summary says the window holds more than ``PIECE_SAMPLES``
    samples (each is read alone, so the reader's own arrays, ~230 B a sample of every topic, exist for
    one piece at a time), else the one window asked for."""
    span = _span(path)
    if span is None:
        return [(start, end)], None
    first, last, count = span
    lo = first if start is None else max(start, first)
    hi = last if end is None else min(end, last)
    n = int(np.ceil(count * (hi - lo) / (last - first) / PIECE_SAMPLES)) if hi > lo and last > first else 1
    if n <= 1:
        return [(start, end)], count
    cuts = np.linspace(lo, hi, n + 1)
    return [(start if i == 0 else float(cuts[i]), end if i == n - 1 else float(cuts[i + 1]))
            for i in range(n)], count


def _read_whole(path, start, end, names) -> tuple[dict, dict | None, bool]:
    """One read_run, its series copied one at a time with the reader's run already dropped: its
    positions are column views of (N, 7) pose arrays (force of an (N, 6) wrench) that a view would
    keep alive, and a copy of each at once would double them."""
    from ..recording import read_run
    rec = read_run(path, start=start, end=end)
    views = {name: getattr(rec, name, None) for name in names}
    params, truncated = rec.parameters, bool(getattr(rec, "truncated", False))
    del rec
    own = {}
    for name in names:
        view = views.pop(name)
        own[name] = None if view is None else np.array(view, dtype=float, order="C")
        del view
    return own, params, truncated


def _read_pieces(path, pieces, capacity, names) -> tuple[dict, dict | None, bool] | None:
    """The pieces' samples in arrays allocated once for ``capacity`` samples (pages never written are
    not resident); None when the log times are out of order (pieces would reorder them) or a series
    is missing from some pieces: the caller then reads the window in one piece."""
    from ..recording import read_run
    own, params, truncated, n, last = None, None, False, 0, -np.inf
    for lo, hi in pieces:
        rec = read_run(path, start=lo, end=hi)
        t = np.asarray(rec.t, dtype=float)
        if np.any(np.diff(t) < 0) or (t.size and t[0] < last):
            return None
        keep = t > last                                    # the sample on the cut came with the piece before
        m = int(keep.sum())
        if own is None:
            params = rec.parameters
            own = {name: None if getattr(rec, name, None) is None
                   else np.empty((capacity,) + np.shape(getattr(rec, name))[1:]) for name in names}
        if n + m > capacity:                               # more samples than the summary counted
            capacity = 2 * (n + m)
            own = {k: None if v is None else np.concatenate([v[:n], np.empty((capacity - n,) + v.shape[1:])])
                   for k, v in own.items()}
        for name in names:
            a = getattr(rec, name, None)
            if (a is None) != (own[name] is None):          # a series in some pieces only: one read
                return None
            if a is not None:
                own[name][n:n + m] = np.asarray(a)[keep]
        truncated = truncated or bool(getattr(rec, "truncated", False))
        n += m
        last = float(t[-1]) if t.size else last
        del rec
    return {k: None if v is None else v[:n] for k, v in own.items()}, params, truncated


def _read_mcap(path, start, end, force: bool = True) -> Run:
    """The run's t, ball and socket positions, excitation (and force) as contiguous arrays of their own.

    A long window is read piece by piece (``_pieces``, ``_read_pieces``): a piece's window includes
    both its ends, a sample on a cut is taken once, and ``read_run`` returns a window equal to the same
    slice of a full read, so the pieces put together are the full read (test_analyze_cli.py checks)."""
    from ..core.parameters import flatten
    names = ("t", "ball_position", "socket_position", "excitation") + (("force",) if force else ())
    pieces, capacity = _pieces(path, start, end)
    got = _read_pieces(path, pieces, capacity, names) if len(pieces) > 1 else None
    if got is None:
        got = _read_whole(path, start, end, names)
    own, params, truncated = got
    return Run(own["t"], own["ball_position"], own["socket_position"], own["excitation"], own.get("force"),
               flatten(dict(params)) if params else None, "mcap", truncated)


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


def load_run(path, start: float | None = None, end: float | None = None, *, force: bool = True) -> Run:
    """A run from ``.csv`` (``simulate``) or an MCAP recording, windowed to start <= t <= end [s].

    ``force=False``: an MCAP's force series is not kept (``Run.force`` None; the analysis needs none)."""
    path = Path(path)
    if start is not None and end is not None and not end > start:
        raise ValueError(f"--end {end:g} must be later than --start {start:g}")
    if path.suffix.lower() == ".csv":
        run = read_csv(path)
        return window(run, start, end)
    return _read_mcap(path, start, end, force)


def clearance_of(run: Run, parameters: dict | None = None) -> float | None:
    """joint.clearance [m] from the given parameters, else from the recording's, else None."""
    for p in (parameters, run.parameters):
        if p and "joint.clearance" in p:
            return float(p["joint.clearance"])
    return None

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
from typing import Iterator

import numpy as np

from ..core.samples import CSV_HEADER
from ..interface import topics as T

TIME_TOLERANCE = 1e-9        # [s]: the stamps' resolution (integer nanoseconds)

__all__ = ["Run", "RunPieces", "load_run", "read_csv", "window", "clearance_of"]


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


CSV_NOTE = ("CSV: no excitation column; the socket position stands in for the input "
            "(it is the excitation for a prescribed socket)")


def read_csv(path) -> Run:
    """The CSV of ``simulate`` (header ``CSV_HEADER``; extra columns are ignored), whole."""
    return next(csv_blocks(path, None, force=True))        # rows None: one block, the whole file


def csv_blocks(path, rows: int | None, force: bool = False) -> Iterator[Run]:
    """The CSV of ``simulate`` as :class:`Run` s of ``rows`` rows each (None: one), in file order.
    Only the columns a :class:`Run` keeps are parsed: t, ball and socket, and the force with ``force``
    (the rest of a row is not checked then)."""
    from itertools import islice
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
        need = CSV_HEADER.split(",")
        missing = [c for c in need[:7] if c not in header]
        if missing:
            raise ValueError(f"not a simulate CSV: columns {', '.join(missing)} missing "
                             f"(expected the header {CSV_HEADER})")
        names = need[:7] + (["fx", "fy", "fz"] if force and {"fx", "fy", "fz"} <= set(header) else [])
        use = [header.index(n) for n in names]
        first = True
        while True:
            lines = list(islice(f, rows)) if rows else f.readlines()
            if not lines and not first:
                return
            first = False
            try:
                data = (np.loadtxt(lines, delimiter=",", ndmin=2, usecols=use) if lines
                        else np.empty((0, len(use))))
            except ValueError as exc:
                raise ValueError(f"cannot parse the CSV rows: {exc}") from None
            col = {name: data[:, i] for i, name in enumerate(names)}
            vec = lambda a, b, c: np.column_stack([col[a], col[b], col[c]])   # noqa: E731
            force_series = vec("fx", "fy", "fz") if "fx" in col else None
            yield Run(col["t"], vec("ball_x", "ball_y", "ball_z"), vec("socket_x", "socket_y", "socket_z"),
                      None, force_series, None, "csv", notes=[CSV_NOTE])
            if not rows:
                return


PIECE_SAMPLES = 50_000       # a long recording is read in time pieces of about this many ball_pose samples
                             # (peak RSS of analyze on 1e6 samples, taken once with tools/bench_analyze.py
                             # and this value edited, not rerun: 129 MB; 100 000: 152 MB; 25 000: 126 MB
                             # and 10 % more time)


def _span(path) -> tuple[float, float, int] | None:
    """(first, last log time [s], ball_pose messages) from the summary; None without a usable one."""
    from ..recording.reader import read_summary
    try:
        got = read_summary(path)
    except Exception:                         # a foreign or damaged file: one read (it says what is wrong)
        return None
    if got is None:                           # no summary (a cut-off file): one read
        return None
    stats, channels = got
    count = sum(stats.channel_message_counts.get(c, 0) for c, info in channels.items()
                if T.basename(info.topic) == T.BALL_POSE)
    return stats.message_start_time / 1e9, stats.message_end_time / 1e9, int(count)


def _pieces(path, start, end) -> tuple[list[tuple[float | None, float | None]], int | None]:
    """Time windows that tile start..end, and the file's ball_pose message count (None without a
    summary). Several windows when the summary says the window holds more than ``PIECE_SAMPLES``
    samples (each is read alone, so the reader's own arrays of every topic exist for one piece at a
    time), else the one window asked for."""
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


_TOPICS = {"ball_position": T.BALL_POSE, "socket_position": T.SOCKET_POSE, "excitation": T.EXCITATION,
           "force": T.WRENCH}        # the topic each series comes from


def _read_whole(path, start, end, names) -> tuple[dict, dict | None, bool]:
    """One read_run of the topics of ``names``, its series copied one at a time with the reader's run
    already dropped: its positions are column views of (N, 7) pose arrays (force of an (N, 6) wrench)
    that a view would keep alive, and a copy of each at once would double them."""
    from ..recording import read_run
    rec = read_run(path, start=start, end=end, topics=tuple(_TOPICS[n] for n in names if n in _TOPICS))
    views = {name: getattr(rec, name, None) for name in names}
    params, truncated = rec.parameters, bool(getattr(rec, "truncated", False))
    del rec
    own = {}
    for name in names:
        view = views.pop(name)
        own[name] = None if view is None else np.array(view, dtype=float, order="C")
        del view
    return own, params, truncated


class _Uneven(ValueError):
    """Pieces that cannot be put together in order: log times out of order across them, or a series
    present in some pieces only."""


def _own_pieces(path, pieces, names) -> Iterator[tuple[dict, dict | None, bool]]:
    """(series, parameters, truncated) of each time piece, read by ``_read_whole``; a piece's window
    includes both its ends, so a sample on a cut is taken with the piece before it only."""
    last, present = -np.inf, None
    for lo, hi in pieces:
        own, params, truncated = _read_whole(path, lo, hi, names)
        t = own["t"]
        if np.any(np.diff(t) < 0) or (t.size and t[0] < last):
            raise _Uneven(f"{path}: log times out of order across the pieces of a read")
        if present is None:
            present = {name: own[name] is not None for name in names}
        if any((own[name] is not None) != present[name] for name in names):
            raise _Uneven(f"{path}: a series in some pieces of the read only")
        k = int(np.searchsorted(t, last, side="right"))     # the sample on the cut came with the piece before
        last = float(t[-1]) if t.size else last
        yield {name: None if v is None else v[k:] for name, v in own.items()}, params, truncated


def _read_pieces(path, pieces, capacity, names) -> tuple[dict, dict | None, bool] | None:
    """The pieces' samples in arrays allocated once for ``capacity`` samples (pages never written are
    not resident); None when the pieces are uneven (``_Uneven``): the caller then reads the window in
    one piece."""
    own, params, truncated, n = None, None, False, 0
    try:
        for got, p, cut in _own_pieces(path, pieces, names):
            m = len(got["t"])
            if own is None:
                params = p
                own = {k: None if v is None else np.empty((capacity,) + v.shape[1:]) for k, v in got.items()}
            if n + m > capacity:                           # more samples than the summary counted
                capacity = 2 * (n + m)
                own = {k: None if v is None else np.concatenate([v[:n], np.empty((capacity - n,) + v.shape[1:])])
                       for k, v in own.items()}
            for k, v in got.items():
                if v is not None:
                    own[k][n:n + m] = v
            truncated = truncated or cut
            n += m
    except _Uneven:
        return None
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
    cut, kept = _cut(run, start, end)
    return replace(cut, notes=run.notes + [window_note(start, end, run.t[:1], run.t[-1:], kept)])


def _cut(run: Run, start, end) -> tuple[Run, int]:
    """(the samples with start <= t <= end, their count), notes unchanged."""
    keep = np.ones(run.t.size, dtype=bool)
    if start is not None:
        keep &= run.t >= start - TIME_TOLERANCE
    if end is not None:
        keep &= run.t <= end + TIME_TOLERANCE
    cut = {k: (None if v is None else np.asarray(v)[keep])
           for k, v in (("t", run.t), ("ball_position", run.ball_position),
                        ("socket_position", run.socket_position), ("excitation", run.excitation),
                        ("force", run.force))}
    return replace(run, **cut), int(keep.sum())


def window_note(start, end, first: np.ndarray, last: np.ndarray, kept: int) -> str:
    """What ``window`` says it did: the window, the file's span (its first and last time, empty
    arrays for an empty file) and the samples kept."""
    span = f"{first[0]:.6g}..{last[0]:.6g} s" if first.size else "empty"
    lo = "start" if start is None else f"{start:g}"
    hi = "end" if end is None else f"{end:g}"
    return f"window {lo} .. {hi} s of the file's {span}: {kept} samples"


def _check_window(start, end) -> None:
    if start is not None and end is not None and not end > start:
        raise ValueError(f"--end {end:g} must be later than --start {start:g}")


def load_run(path, start: float | None = None, end: float | None = None, *, force: bool = True) -> Run:
    """A run from ``.csv`` (``simulate``) or an MCAP recording, windowed to start <= t <= end [s].

    ``force=False``: an MCAP's force series is not kept (``Run.force`` None; the analysis needs none)."""
    path = Path(path)
    _check_window(start, end)
    if path.suffix.lower() == ".csv":
        run = read_csv(path)
        return window(run, start, end)
    return _read_mcap(path, start, end, force)


class RunPieces:
    """A run read in time pieces, again on each iteration: each piece a :class:`Run` of arrays of its
    own, about ``PIECE_SAMPLES`` samples, in time order (a sample on a cut between pieces is in the
    first of them only), so that whoever iterates holds one piece at a time whatever the run's length.
    A CSV is read in blocks of ``PIECE_SAMPLES`` rows; a run that comes in one piece (an MCAP without a
    summary: nothing tells where to cut it, or a short one) is read once and kept. ``parameters``,
    ``truncated`` and ``notes`` are set by the first iteration. No force series (the analysis needs none).

    ``socket_as_input``: where the file has no excitation series (a CSV), the socket position stands in
    for it (it is the excitation for a prescribed socket)."""

    NAMES = ("t", "ball_position", "socket_position", "excitation")

    def __init__(self, path, start: float | None = None, end: float | None = None, *,
                 socket_as_input: bool = False):
        self.path = Path(path)
        _check_window(start, end)
        self.start, self.end = start, end
        self.socket_as_input = socket_as_input
        self.parameters, self.truncated, self.notes = None, False, []
        self._names = self.NAMES
        self._windows = self._whole = None
        self._excitation = None                      # does the file have an excitation series?

    def only(self, names) -> "RunPieces":
        """The same pieces with only the series ``names`` (the others None), so that fewer topics are
        decoded: the passes of an analysis after its first. ``excitation`` brings the socket position
        along where it stands in for a missing excitation."""
        from copy import copy
        narrow = copy(self)
        wanted = set(names) | ({"socket_position"} if "excitation" in names and self.socket_as_input
                               and not self._excitation else set())
        narrow._names = tuple(n for n in self.NAMES if n in wanted)
        return narrow

    def __iter__(self) -> Iterator[Run]:
        if self._whole is not None:
            yield self._whole
            return
        if self.path.suffix.lower() == ".csv":
            yield from self._csv_pieces()
            return
        from ..core.parameters import flatten
        if self._windows is None:
            self._windows = _pieces(self.path, self.start, self.end)[0]
        for own, params, truncated in _own_pieces(self.path, self._windows, self._names):
            self.parameters = flatten(dict(params)) if params else None
            self.truncated = self.truncated or truncated
            if "excitation" in self._names:
                self._excitation = own["excitation"] is not None
            piece = self._input(Run(own["t"], own["ball_position"], own.get("socket_position"),
                                    own.get("excitation"), None, self.parameters, "mcap", truncated))
            if len(self._windows) == 1:
                self._whole = piece
            yield piece

    def _csv_pieces(self) -> Iterator[Run]:
        """A CSV in blocks of ``PIECE_SAMPLES`` rows, windowed; the notes ``window`` would give."""
        first = last = np.empty(0)
        kept = 0
        for block in csv_blocks(self.path, PIECE_SAMPLES):
            if block.t.size:
                first = first if first.size else block.t[:1]
                last = block.t[-1:]
            piece, n = _cut(block, self.start, self.end)
            kept += n
            if n:
                yield self._input(piece)
        self.notes = [CSV_NOTE] + ([] if self.start is None and self.end is None else
                                   [window_note(self.start, self.end, first, last, kept)])

    def _input(self, run: Run) -> Run:
        if self.socket_as_input and run.excitation is None:
            return replace(run, excitation=run.socket_position)
        return run


def clearance_of(run: Run, parameters: dict | None = None) -> float | None:
    """joint.clearance [m] from the given parameters, else from the recording's, else None."""
    for p in (parameters, run.parameters):
        if p and "joint.clearance" in p:
            return float(p["joint.clearance"])
    return None

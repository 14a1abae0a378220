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

__all__ = ["Run", "RunPieces", "CsvError", "load_run", "read_csv", "window", "clearance_of",
           "clearance_in_force", "values_in_force"]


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
    notes: list = field(default_factory=list)   # what the reader had to assume, cut or skip
    #: run-time parameter changes of a recording (``recording.ParameterChange``), in time order
    parameter_changes: tuple = ()

    def __len__(self) -> int:
        return int(self.t.size)


CSV_NOTE = ("CSV: no excitation column; the socket position stands in for the input "
            "(it is the excitation for a prescribed socket)")


class CsvError(ValueError):
    """The file is no CSV of ``simulate``: its header, a row, or a value that is not a finite number."""


def read_csv(path) -> Run:
    """The CSV of ``simulate`` (header ``CSV_HEADER``; extra columns are ignored), whole."""
    return next(csv_blocks(path, None, force=True))        # rows None: one block, the whole file


def csv_blocks(path, rows: int | None, force: bool = False) -> Iterator[Run]:
    """The CSV of ``simulate`` as :class:`Run` s of ``rows`` rows each (None: one), in file order.
    Only the columns a :class:`Run` keeps are parsed: t, ball and socket, and the force with ``force``
    (the rest of a row is not checked then). A last row without its line end (a write cut off, e.g. by
    a full disk) is left out, and said: that block is ``truncated`` with a note. CsvError names the
    line of a row that does not parse or holds a value that is not finite."""
    from itertools import islice
    path = Path(path)
    with open(path) as f:
        header = f.readline().strip().split(",")
        need = CSV_HEADER.split(",")
        missing = [c for c in need[:7] if c not in header]
        if missing:
            raise CsvError(f"not a simulate CSV: columns {', '.join(missing)} missing "
                           f"(expected the header {CSV_HEADER})")
        names = need[:7] + (["fx", "fy", "fz"] if force and {"fx", "fy", "fz"} <= set(header) else [])
        use = [header.index(n) for n in names]
        first, line = True, 2                       # the file's line number of the block's first row
        while True:
            lines = list(islice(f, rows)) if rows else f.readlines()
            if not lines and not first:
                return
            first = False
            notes, cut = [CSV_NOTE], False
            if lines and not lines[-1].endswith("\n"):       # only the file's last line can lack it
                cut = True
                notes.append(f"CSV cut off in line {line + len(lines) - 1} (a row without its line end, "
                             f"e.g. a full disk): read up to line {line + len(lines) - 2}, its last "
                             "complete row")
                lines = lines[:-1]
            data = _parse_rows(lines, use, names, line)
            line += len(lines) + cut
            col = {name: data[:, i] for i, name in enumerate(names)}
            vec = lambda a, b, c: np.column_stack([col[a], col[b], col[c]])   # noqa: E731
            force_series = vec("fx", "fy", "fz") if "fx" in col else None
            yield Run(col["t"], vec("ball_x", "ball_y", "ball_z"), vec("socket_x", "socket_y", "socket_z"),
                      None, force_series, None, "csv", truncated=cut, notes=notes)
            if not rows or cut:
                return


def _parse_rows(lines: list[str], use: list[int], names: list[str], line: int) -> np.ndarray:
    """The columns ``use`` of CSV rows as floats; CsvError names the first line that does not parse
    or holds a value that is not a finite number (``line``: the file's line of the first row)."""
    if not lines:
        return np.empty((0, len(use)))
    try:
        data = np.loadtxt(lines, delimiter=",", ndmin=2, usecols=use)
    except ValueError:
        for k, text in enumerate(lines):
            try:
                np.loadtxt([text], delimiter=",", ndmin=2, usecols=use)
            except ValueError as exc:
                raise CsvError(f"line {line + k} does not parse as a row of numbers ({exc}): "
                               f"{text.strip()[:80]!r}") from None
        raise
    bad = ~np.isfinite(data)
    if bad.any():
        k, c = (int(i[0]) for i in np.nonzero(bad))
        raise CsvError(f"line {line + k}: {names[c]} is {float(data[k, c])!r}, not a finite number "
                       "(simulate writes finite samples only)")
    return data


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


@dataclass
class _Read:
    """One ``read_run`` of a window: its series (arrays of their own), what it says of the file."""

    series: dict
    parameters: dict | None
    changes: tuple
    truncated: bool
    notes: list


def _read_whole(path, start, end, names) -> _Read:
    """One read_run of the topics of ``names``, its series copied one at a time with the reader's run
    already dropped: its positions are column views of (N, 7) pose arrays (force of an (N, 6) wrench)
    that a view would keep alive, and a copy of each at once would double them."""
    from ..recording import read_run
    rec = read_run(path, start=start, end=end, topics=tuple(_TOPICS[n] for n in names if n in _TOPICS))
    views = {name: getattr(rec, name, None) for name in names}
    got = _Read({}, rec.parameters, rec.parameter_changes, bool(rec.truncated), reader_notes(rec))
    del rec
    for name in names:
        view = views.pop(name)
        got.series[name] = None if view is None else np.array(view, dtype=float, order="C")
        del view
    return got


def reader_notes(rec) -> list[str]:
    """What a ``RecordedRun`` says it skipped, repaired, could not match or saw change, as notes."""
    notes = [f"recording: {r}" for r in rec.repairs]
    for c in rec.lost:
        span = (f"{c.start_time / 1e9:.6g}..{c.end_time / 1e9:.6g} s" if c.start_time >= 0 and c.end_time >= 0
                else "its span unknown")
        count = "" if c.messages is None else f", {c.messages} messages"
        notes.append(f"recording: a damaged chunk was skipped (byte {c.file_offset}, {span}{count}): {c.reason}")
    notes += [f"recording: {n} samples have no {topic} message (NaN there)" for topic, n in rec.missing.items()]
    notes += [f"recording: {n} {topic} messages match no ball_pose sample (left out)"
              for topic, n in rec.unmatched.items()]
    for change in rec.parameter_changes:
        values = ", ".join(f"{k} = {v!r}" for k, v in change.values.items())
        notes.append(f"recording: parameters changed at t = {change.time:.6g} s: {values} (the values in "
                     "force are used)")
    return notes


def _own_pieces(path, pieces, names) -> Iterator[_Read]:
    """Each time piece read by ``_read_whole``, made to fit the pieces before it: a piece's window
    includes both its ends, so a sample on a cut is taken with the piece before it only (and any
    sample at or before the last one given, were a file to hold such); a series the first piece has
    and a later one lacks comes as NaN (what one read of the whole window gives there: no message),
    one the first piece lacked is left out with a note. So the pieces put together are one read."""
    last, widths = -np.inf, None
    for lo, hi in pieces:
        got = _read_whole(path, lo, hi, names)
        own, t = got.series, got.series["t"]
        if t.size > 1 and np.any(np.diff(t) < 0):
            order = np.argsort(t, kind="stable")
            own = {k: None if v is None else v[order] for k, v in own.items()}
        if widths is None:
            widths = {k: None if v is None else v.shape[1:] for k, v in own.items()}
        for name, shape in widths.items():
            if shape is not None and own[name] is None:
                own[name] = np.full((len(own["t"]),) + shape, np.nan)
            elif shape is None and own[name] is not None:
                got.notes.append(f"recording: {name} appears only after the first piece of the read: "
                                 "left out")
                own[name] = None
        k = int(np.searchsorted(own["t"], last, side="right"))   # the sample on the cut came before
        last = float(own["t"][-1]) if own["t"].size else last
        got.series = {name: None if v is None else v[k:] for name, v in own.items()}
        yield got


def _read_pieces(path, pieces, capacity, names) -> _Read:
    """The pieces' samples in arrays allocated once for ``capacity`` samples (pages never written are
    not resident)."""
    own, first, n, notes = None, None, 0, []
    for got in _own_pieces(path, pieces, names):
        m = len(got.series["t"])
        if own is None:
            first = got
            own = {k: None if v is None else np.empty((capacity,) + v.shape[1:]) for k, v in got.series.items()}
        if n + m > capacity:                           # more samples than the summary counted
            capacity = 2 * (n + m)
            own = {k: None if v is None else np.concatenate([v[:n], np.empty((capacity - n,) + v.shape[1:])])
                   for k, v in own.items()}
        for k, v in got.series.items():
            if v is not None:
                own[k][n:n + m] = v
        first.truncated = first.truncated or got.truncated
        notes += [x for x in got.notes if x not in notes]
        n += m
    first.series = {k: None if v is None else v[:n] for k, v in own.items()}
    first.notes = notes
    return first


def _read_mcap(path, start, end, force: bool = True) -> Run:
    """The run's t, ball and socket positions, excitation (and force) as contiguous arrays of their own.

    A long window is read piece by piece (``_pieces``, ``_read_pieces``): a piece's window includes
    both its ends, a sample on a cut is taken once, and ``read_run`` returns a window equal to the same
    slice of a full read, so the pieces put together are the full read (test_analyze_cli.py checks)."""
    names = ("t", "ball_position", "socket_position", "excitation") + (("force",) if force else ())
    pieces, capacity = _pieces(path, start, end)
    got = _read_pieces(path, pieces, capacity, names) if len(pieces) > 1 else _read_whole(path, start, end, names)
    own = got.series
    return Run(own["t"], own["ball_position"], own["socket_position"], own["excitation"], own.get("force"),
               got.parameters, "mcap", got.truncated, got.notes, got.changes)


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
    ``parameter_changes``, ``truncated`` and ``notes`` (what the reader skipped, repaired or saw change)
    are set by the first iteration. No force series (the analysis needs none).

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
        self.parameter_changes = ()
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
        if self._windows is None:
            self._windows = _pieces(self.path, self.start, self.end)[0]
        notes = []
        for got in _own_pieces(self.path, self._windows, self._names):
            own = got.series
            self.parameters, self.parameter_changes = got.parameters, got.changes
            self.truncated = self.truncated or got.truncated
            notes += [x for x in got.notes if x not in notes]
            if "excitation" in self._names:
                self._excitation = own["excitation"] is not None
            piece = self._input(Run(own["t"], own["ball_position"], own.get("socket_position"),
                                    own.get("excitation"), None, self.parameters, "mcap", got.truncated,
                                    [], got.changes))
            if len(self._windows) == 1:
                self._whole = piece
            yield piece
        self.notes = notes

    def _csv_pieces(self) -> Iterator[Run]:
        """A CSV in blocks of ``PIECE_SAMPLES`` rows, windowed; the notes ``window`` would give."""
        first = last = np.empty(0)
        kept, cut = 0, []
        for block in csv_blocks(self.path, PIECE_SAMPLES):
            if block.t.size:
                first = first if first.size else block.t[:1]
                last = block.t[-1:]
            if block.truncated:
                self.truncated = True
                cut = [n for n in block.notes if n != CSV_NOTE]
            piece, n = _cut(block, self.start, self.end)
            kept += n
            if n:
                yield self._input(piece)
        self.notes = [CSV_NOTE] + cut + ([] if self.start is None and self.end is None else
                                         [window_note(self.start, self.end, first, last, kept)])

    def _input(self, run: Run) -> Run:
        if self.socket_as_input and run.excitation is None:
            return replace(run, excitation=run.socket_position)
        return run


def clearance_of(run: Run, parameters: dict | None = None) -> float | None:
    """joint.clearance [m] at the start: from the given parameters, else from the recording's, else None."""
    for p in (parameters, run.parameters):
        if p and "joint.clearance" in p:
            return float(p["joint.clearance"])
    return None


def values_in_force(run: Run, name: str, start_value: float | None):
    """The value of parameter ``name`` in force at each sample of ``run``: ``start_value`` until the
    recording's first change of it, then each change from its time on. A float when it does not change within the run, else an (N,) array; None without a start value."""
    changes = [(c.time, float(c.values[name])) for c in run.parameter_changes if name in c.values]
    if start_value is None:
        return None
    if not changes or (run.t.size and changes[0][0] > run.t[-1]):
        return float(start_value)
    times = np.array([-np.inf] + [t for t, _ in changes])
    values = np.array([float(start_value)] + [v for _, v in changes])
    at = np.searchsorted(times, run.t, side="right") - 1
    out = values[at]
    return float(out[0]) if out.size and np.all(out == out[0]) else out


def clearance_in_force(run: Run, parameters: dict | None = None):
    """joint.clearance [m] in force at each sample: ``clearance_of`` at the start, changed where the
    recording says the run changed it (``values_in_force``); None when unknown."""
    return values_in_force(run, "joint.clearance", clearance_of(run, parameters))

"""Records: modal identification (eq. 27-29) of a Samples block, a recording, or their pieces.

The excitation (socket or base displacement) is the input F_t, the ball position the output X_t.
``RecordSurvey`` reads the record once (sample count, time steps, which rows have an excitation value,
the series' statistics); its ``identify`` chooses the rows and whether the input is used, checks the
time stamps (resampled linearly onto a uniform grid when they jitter by more than ``RTOL`` of the
step) and fits a ``ModalModel`` on the record's pieces, read again for each pass. ``identify_record``
is both steps.
"""
from __future__ import annotations

import functools
from typing import Callable

import numpy as np

from ..streaming import StepStats
from .forcing import forcing_of
from .model import ModalModel, ModalResults
from .series import PIECE, Series, SeriesStats, _as_2d


RTOL = 0.01                 # time stamps within this share of the median step count as uniform


class RecordSurvey:
    """A record read once for what its fit must know first, then fitted (``identify``) in a few more
    passes over its pieces, each in memory independent of its length.

    ``record``: anything with ``t``, ``ball_position`` and ``excitation`` fields (a
    :class:`~spherical_joint_sim.core.samples.Samples` block, a recording's ``RecordedRun``, an
    ``analysis.runs.Run``), or an iterable of such pieces in time order that yields them again on
    each iteration (``analysis.runs.RunPieces``: a recording read again from its file). The pass
    learns the sample count, the time stamps' steps (their median: the sample interval), which rows
    have an excitation value and its extremes, and, on the rows the fit will most likely take, the
    series' statistics (``SeriesStats``: one pass less when they hold). ``watch`` is called with each
    piece on the way (the command line counts contacts with it)."""

    def __init__(self, record, watch: Callable | None = None):
        self.pieces = [record] if hasattr(record, "t") else record
        self.n = 0
        self.t_first = self.t_last = None              # [s] of the whole record
        self.width = None
        self._steps = StepStats()
        self._input = _InputRows()
        self._stats, self._stats_from = None, None     # SeriesStats of rows self._stats_from.. on
        for piece in self.pieces:
            if watch is not None:
                watch(piece)
            t = np.asarray(piece.t, dtype=float)
            if not t.size:
                continue
            y = _as_2d("output", piece.ball_position)
            exc = _excitation(piece)
            if exc is not None and exc.shape[1] != y.shape[1]:
                raise ValueError(f"excitation has {exc.shape[1]} components but ball_position has {y.shape[1]}")
            self._steps.add(t)
            self._input.add(exc, t.size)
            self._guess(y, exc)
            if self.t_first is None:
                self.t_first, self.width = float(t[0]), y.shape[1]
            self.t_last = float(t[-1])
            self.n += t.size

    def _guess(self, y: np.ndarray, exc: np.ndarray | None) -> None:
        """Statistics of the rows from the first with an excitation value on (from the first row when
        the record has none): what the fit takes unless the input has gaps or the stamps jitter."""
        if self._stats_from is None:
            ok = np.nonzero(np.all(np.isfinite(exc), axis=1))[0] if exc is not None else [0]
            if not len(ok):
                return
            self._stats_from = self.n + int(ok[0])
            self._stats = SeriesStats(y.shape[1], True)
        k = max(self._stats_from - self.n, 0)
        self._stats.add(y[k:], None if exc is None else exc[k:])

    def identify(self, *, use_input: bool | None = None, parameters: dict | None = None,
                 where: str = "the recording's parameters", **options) -> "ModalResults":
        """Modal identification of the record: the input is the excitation (socket or base
        displacement) when it moves and ``use_input`` is not False; otherwise the fit is output-only.
        The record's forcing (``forcing.forcing_of``: a harmonic source in ``parameters``, flat dotted
        names from ``where``, or a narrow-band input) labels its stable poles forced instead of modes.
        ``options`` go to :class:`ModalModel`."""
        notes = []
        first, stop = 0, self.n                        # the rows fitted
        rows = self._input
        has_input = rows.present and rows.finite > 0
        if has_input and rows.finite < self.n:
            if rows.finite == rows.last + 1 - rows.first:     # missing only at the ends: trim to the input
                first, stop = rows.first, rows.last + 1
                notes.append(f"trimmed to the {stop - first} samples that have an excitation value")
            else:
                has_input = False
                notes.append("excitation series has gaps: not used as input")
        moving = has_input and float(np.max(rows.hi - rows.lo)) > 0
        if use_input and not moving:
            raise ValueError("the record has no moving excitation series to use as input")
        take_input = bool(moving) if use_input is None else bool(use_input)
        if stop - first < 3:
            raise ValueError(f"too few samples: {stop - first} time stamps")
        source = self._narrowed(take_input)
        times = functools.partial(_times, source, first, stop)
        steps = self._steps if (first, stop) == (0, self.n) else StepStats.of(times())
        if steps.lo <= 0:
            raise ValueError("time stamps are not strictly increasing")
        dt = steps.median(times)
        jitter = max(steps.hi - dt, dt - steps.lo)
        note, grid = None, None
        if jitter > RTOL * dt:
            grid = (steps.t_first, dt, int(np.floor((steps.t_last - steps.t_first) / dt)) + 1)
            note = (f"resampled linearly to a uniform {dt:.6g} s grid (time stamps jitter by up to "
                    f"{jitter / dt:.1%})")
        guessed = (grid is None and self._stats_from == first and stop == self.n
                   and (not take_input or self._stats.u.finite))
        series = Series(functools.partial(_fitted, source, first, stop, take_input, grid),
                        stop - first if grid is None else grid[2], self.width, take_input,
                        self._stats if guessed else None)
        results = ModalModel(series, dt=dt, **options).fit()
        if note:
            for c in results.channels:
                c.preprocessing.insert(0, note)
        if not take_input:
            notes.append("output only (no moving excitation series used as input)")
        for c in results.channels:
            c.preprocessing[:0] = notes
        return results.with_forcing(forcing_of(parameters, results.channels[0].input_spectrum, dt, where))

    def _narrowed(self, with_input: bool):
        """The pieces for the passes after the survey: only t, the output and (``with_input``) the
        excitation, when the pieces can be read so (``RunPieces.only``: fewer topics decoded)."""
        names = ("t", "ball_position") + (("excitation",) if with_input else ())
        return self.pieces.only(names) if hasattr(self.pieces, "only") else self.pieces


def _excitation(piece) -> np.ndarray | None:
    exc = getattr(piece, "excitation", None)
    return None if exc is None else np.asarray(exc, dtype=float).reshape(len(piece.t), -1)


class _InputRows:
    """Which rows of a record have an excitation value (every component finite), and its extremes."""

    def __init__(self):
        self.present = False                   # some piece has an excitation series
        self.n = self.finite = 0
        self.first = self.last = None          # first and last row with a value
        self.lo = self.hi = None               # per component, over the rows with a value

    def add(self, exc: np.ndarray | None, m: int) -> None:
        if exc is not None:
            self.present = True
            ok = np.all(np.isfinite(exc), axis=1)
            rows = np.nonzero(ok)[0]
            if rows.size:
                self.first = self.n + int(rows[0]) if self.first is None else self.first
                self.last = self.n + int(rows[-1])
                self.finite += rows.size
                lo, hi = exc[ok].min(axis=0), exc[ok].max(axis=0)
                self.lo = lo if self.lo is None else np.minimum(self.lo, lo)
                self.hi = hi if self.hi is None else np.maximum(self.hi, hi)
        self.n += m


def _rows(pieces, first: int, stop: int, with_input: bool):
    """(t, output (m, d), excitation (m, d) or None) of rows first <= i < stop of a record's pieces, at
    most ``PIECE`` rows at a time."""
    at = 0
    for piece in pieces:
        m = len(piece.t)
        lo, hi = max(first - at, 0), min(stop - at, m)
        at += m
        if lo < hi:
            t, y = np.asarray(piece.t, dtype=float), _as_2d("output", piece.ball_position)
            u = _excitation(piece) if with_input else None
            for a in range(lo, hi, PIECE):
                b = min(a + PIECE, hi)
                yield t[a:b], y[a:b], None if u is None else u[a:b]
        if at >= stop:
            return


def _times(pieces, first: int, stop: int):
    """The time stamps of rows first <= i < stop, piece by piece."""
    return (t for t, _, _ in _rows(pieces, first, stop, False))


def _fitted(pieces, first: int, stop: int, with_input: bool, grid: tuple | None):
    """(y, u) pieces of rows first <= i < stop, resampled onto ``grid`` (t0, dt, n) when given."""
    rows = _rows(pieces, first, stop, with_input)
    return _resampled(rows, *grid) if grid else ((y, u) for _, y, u in rows)


def _resampled(rows, t0: float, dt: float, n: int):
    """(y, u) of the rows interpolated linearly (``np.interp``, per column) onto t0 + dt k, k < n, a piece
    at a time: the last sample of a piece is carried to the next one, across the cut."""
    k, last = 0, None
    for t, y, u in rows:
        if last is not None:
            t, y = np.r_[last[0], t], np.vstack([last[1], y])
            u = None if u is None else np.vstack([last[2], u])
        last = (t[-1:], y[-1:], None if u is None else u[-1:])
        grid = t0 + dt * np.arange(k, min(n, int(np.floor((t[-1] - t0) / dt)) + 2))
        grid = grid[grid <= t[-1]]
        if grid.size:
            yield _interp(grid, t, y), None if u is None else _interp(grid, t, u)
            k += grid.size
    if k < n and last is not None:          # grid points past the last stamp (rounding): its values
        grid = t0 + dt * np.arange(k, n)
        yield _interp(grid, *last[:2]), None if last[2] is None else _interp(grid, last[0], last[2])


def _interp(grid, t, s) -> np.ndarray:
    return np.column_stack([np.interp(grid, t, s[:, k]) for k in range(s.shape[1])])


def identify_record(record, *, use_input: bool | None = None, parameters: dict | None = None,
                    **options) -> "ModalResults":
    """Modal identification of anything with ``t``, ``ball_position`` and ``excitation`` fields, or of
    its pieces (see :class:`RecordSurvey`, which this is: survey, then ``identify``); ``parameters``
    (the record's, flat dotted names) tell a harmonic run."""
    return RecordSurvey(record).identify(use_input=use_input, parameters=parameters, **options)

"""Series and spectra: the samples a fit reads, piece by piece, and what sets its preprocessing.

The series is read piece by piece in a few passes (``Series``; a recording is read again from its file
for each), every step an accumulator of ``streaming`` (mean and principal direction, Welch spectra, the
decimation filters) or the QR factor of ``least_squares``, so memory is flat in the record's length
(``tools/bench_analyze.py`` measures the whole command on a recording). The first pass gathers
``SeriesStats``; from them ``model`` takes the principal direction of the motion
(``principal_direction``) and the motion band (``band_edge`` of the Welch PSD) that sets the
decimation (``smooth_factor``) before eq. 27a is fitted.
"""
from __future__ import annotations

from typing import Callable, Iterable, Iterator

import numpy as np

from ..streaming import ColumnStats, Welch


PIECE = 1 << 16             # rows of an array series handed on at a time (bounded temporaries)


def _as_2d(name: str, x) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] not in (1, 2, 3):
        raise ValueError(f"{name} must have shape (N,) or (N, 1..3), got {np.shape(x)}")
    return arr


class Series:
    """Output samples (n, d) and input samples (n, d) or none, uniform in time, as pieces: iterating
    yields (y, u) pairs of arrays of m rows in time order (u None without an input), the same on every
    iteration (a recording is read again). ``pieces`` is a callable returning that iterable.

    ``stats``: the statistics of the first pass, when whoever made the series already has them
    (``RecordSurvey`` gathers them while it reads a recording the first time)."""

    def __init__(self, pieces: Callable[[], Iterable], n: int, width: int, has_input: bool,
                 stats: "SeriesStats | None" = None):
        self._pieces = pieces
        self.n, self.width, self.has_input = int(n), int(width), bool(has_input)
        self.stats = stats

    def __iter__(self) -> Iterator[tuple[np.ndarray, np.ndarray | None]]:
        return iter(self._pieces())

    @classmethod
    def of_arrays(cls, output, input=None, piece: int = PIECE) -> "Series":
        y = _as_2d("output", output)
        u = None if input is None else _as_2d("input", input)
        if u is not None and u.shape[0] != y.shape[0]:
            raise ValueError(f"input has {u.shape[0]} samples but output has {y.shape[0]}")
        if u is not None and u.shape[1] != y.shape[1]:
            raise ValueError(f"input has {u.shape[1]} components but output has {y.shape[1]}")

        def pieces():
            for a in range(0, y.shape[0], piece):
                yield y[a:a + piece], None if u is None else u[a:a + piece]
        return cls(pieces, y.shape[0], y.shape[1], u is not None)


class SeriesStats:
    """What the first pass over a series learns: the output's column statistics (mean, extremes, the
    centred factor), the input's (mean, extremes) and the output's cross spectra (for the motion
    band)."""

    def __init__(self, width: int, has_input: bool):
        self.y = ColumnStats(width)
        self.u = ColumnStats(width, factor=False) if has_input else None
        self.welch = Welch(None, width)

    def add(self, y: np.ndarray, u: np.ndarray | None) -> None:
        self.y.add(y)
        self.welch.add(y)
        if self.u is not None and u is None:              # rows without an input: no input statistics
            self.u.finite = False
        elif self.u is not None:
            self.u.add(u)

    @classmethod
    def of(cls, series: Series) -> "SeriesStats":
        stats = cls(series.width, series.has_input)
        for y, u in series:
            stats.add(y, u)
        return stats


def principal_direction(r: np.ndarray) -> np.ndarray:
    """Unit vector of the largest motion from the R factor of the centred series (x - mean = Q R: the
    same right singular vectors); sign: largest entry > 0."""
    _, _, vt = np.linalg.svd(r)
    v = vt[0]
    return v if v[np.argmax(np.abs(v))] >= 0 else -v


def motion_band(y: np.ndarray, dt: float, band_db: float) -> float:
    """``band_edge`` of the Welch PSD of y (segments of up to 4096 samples)."""
    return band_edge(*welch_psd(y, dt, nperseg=min(np.size(y), Welch.LONGEST)), band_db)


def band_edge(f: np.ndarray, p: np.ndarray, band_db: float) -> float:
    """Highest frequency [Hz] at which the PSD p(f) stands out.

    Standing out: within ``band_db`` of the peak and more than 10 dB above the noise floor (the
    median PSD of the upper half of the frequency range).
    """
    if not np.any(p > 0):
        return 0.0
    floor = float(np.median(p[p.size // 2:]))
    above = np.nonzero(p >= max(p.max() * 10.0 ** (-band_db / 10.0), 10.0 * floor))[0]
    return float(f[above[-1]]) if above.size else float(f[-1])   # flat spectrum: the whole band


def welch_nperseg(n: int) -> int:
    """Segments of ``welch_psd`` for n samples: an eighth of the record, 64..4096, at most n."""
    return int(min(np.clip(n // 8, 64, Welch.LONGEST), n))


def welch_psd(y: np.ndarray, dt: float, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (f [Hz], PSD [units^2/Hz]) of the series (each segment's mean removed);
    segments of ``nperseg`` samples (default ``welch_nperseg``), Hann window, 50 % overlap."""
    y = np.asarray(y, dtype=float)
    acc = Welch(int(min(nperseg, y.size)) if nperseg else welch_nperseg(y.size))
    acc.add(y)
    return acc.psd(1.0 / dt)


def smooth_factor(q: int) -> int:
    """Largest integer <= q whose prime factors are all <= 7 (decimated in stages of <= 10)."""
    q = max(int(q), 1)
    while True:
        rest = q
        for p in (2, 3, 5, 7):
            while rest % p == 0:
                rest //= p
        if rest == 1:
            return q
        q -= 1

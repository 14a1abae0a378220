"""Accumulators fed a series piece by piece: the analysis of a recording in memory flat in its length.

Each one keeps what it needs of the pieces seen so far (a filter's state and a block of samples, a
running sum, a triangular factor, a few samples of history), never the series, so a pass over a
recording of any length costs the same memory. Fed a series as one piece or as many, each gives the
same result, and the same as its whole-array counterpart (numpy, scipy) to rounding;
``test/test_streaming.py`` compares them, with piece boundaries that fall anywhere.

- ``ColumnStats``: count, mean, extremes and the R factor of the centred columns of (m, d) pieces;
- ``Welch``: ``scipy.signal.welch``'s density, with the cross spectra of several columns;
- ``Decimator``: ``scipy.signal.decimate(x, q, ftype='iir', zero_phase=True)`` in stages of <= 10;
- ``Median``: ``numpy.median`` of a stream of positive floats, exact, in one pass or a few;
- ``StepStats``: the steps between consecutive time stamps: extremes and median.
"""
from __future__ import annotations

import functools
from typing import Callable, Iterable, Iterator

import numpy as np
import scipy.fft
from scipy import signal

__all__ = ["ColumnStats", "Welch", "Decimator", "Median", "StepStats", "steps", "decimation_stages",
           "decimated_length"]


class ColumnStats:
    """Count, mean, min, max and (``factor``) the R factor of the centred columns of (m, d) pieces.

    The factor is that of the QR factorisation of [1 | x - x_0] (x_0 the first row), built a block at a
    time: its lower-right (d, d) block is the R of the centred x (Householder on the column of ones
    removes the mean), so the principal direction and the columns' standard deviations follow without
    a second pass for the mean. A piece with a non-finite value is not taken: ``finite`` turns False."""

    def __init__(self, width: int, factor: bool = True):
        self.width, self.factor = width, factor
        self.n = 0
        self.finite = True
        self._sum = np.zeros(width)
        self._min = np.full(width, np.inf)
        self._max = np.full(width, -np.inf)
        self._origin = None
        self._r = np.zeros((0, width + 1))

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float).reshape(len(x), self.width)
        if not len(x):
            return
        if not np.all(np.isfinite(x)):
            self.finite = False
            return
        if self._origin is None:
            self._origin = x[0].copy()
        self.n += len(x)
        self._sum += x.sum(axis=0)
        np.minimum(self._min, x.min(axis=0), out=self._min)
        np.maximum(self._max, x.max(axis=0), out=self._max)
        if not self.factor:
            return
        block = np.empty((len(x), self.width + 1))
        block[:, 0] = 1.0
        np.subtract(x, self._origin, out=block[:, 1:])
        self._r = np.linalg.qr(np.vstack([self._r, block]), mode="r")

    @property
    def mean(self) -> np.ndarray:
        return self._sum / self.n

    @property
    def ptp(self) -> np.ndarray:
        """max - min of each column (0 where a column is constant)."""
        return self._max - self._min

    @property
    def centred_r(self) -> np.ndarray:
        """(d, d) R factor of the centred columns (x - mean = Q R)."""
        r = np.zeros((self.width + 1, self.width + 1))
        r[:self._r.shape[0]] = self._r
        return r[1:, 1:]

    @property
    def std(self) -> np.ndarray:
        """Standard deviation (ddof 0) of each column: the column norms of the centred R."""
        return np.sqrt(np.sum(self.centred_r ** 2, axis=0) / self.n)


class Welch:
    """One-sided Welch power spectral density as ``scipy.signal.welch(x, fs, nperseg=nperseg)`` gives
    it (periodic Hann window, 50 % overlap, each segment's mean removed, segments from the first
    sample on, a partial one at the end left out), of (m,) or (m, width) pieces. With several columns it
    keeps their cross spectra, so that ``psd(fs, w)`` is the spectrum of the projection x @ w for any w.

    ``nperseg`` None: ``min(n, 4096)`` for a series of n samples, n known only at the end (the first
    4096 samples are held until then)."""

    LONGEST = 4096

    def __init__(self, nperseg: int | None = None, width: int = 1):
        self.nperseg = nperseg
        self.width = width
        self.segments = 0
        self._sums = None
        self._pending = np.empty((0, width))

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=float).reshape(len(x), self.width)
        buf = np.concatenate([self._pending, x]) if len(self._pending) else x
        nper = self.nperseg or self.LONGEST
        step = nper - nper // 2
        count = (len(buf) - nper) // step + 1 if len(buf) >= nper else 0
        if count:
            if self.nperseg is None:
                self.nperseg = nper
            segments = np.lib.stride_tricks.sliding_window_view(buf, nper, axis=0)[::step][:count]
            self._accumulate(segments)
        self._pending = buf[count * step:].copy()

    def _accumulate(self, segments: np.ndarray) -> None:
        """segments: (count, width, nperseg)."""
        nper = segments.shape[-1]
        window = _hann(nper)
        spectra = scipy.fft.rfft((segments - segments.mean(axis=-1, keepdims=True)) * window, axis=-1)
        sums = np.einsum("sif,sjf->fij", spectra, spectra.conj())
        self._sums = sums if self._sums is None else self._sums + sums
        self.segments += len(segments)

    def psd(self, fs: float, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(f [Hz], PSD [units^2/Hz]) of the series (width 1) or of its projection on w."""
        if not self.segments:                        # a series shorter than nperseg: one segment of it
            if not len(self._pending):
                raise ValueError("no samples for a spectrum")
            self.nperseg = len(self._pending)
            self._accumulate(self._pending.T[None])
            self._pending = self._pending[:0]
        nper = self.nperseg
        s = self._sums[:, 0, 0] if w is None else np.einsum("i,fij,j->f", w, self._sums, w)
        p = s.real * (1.0 / (fs * np.sum(_hann(nper) ** 2))) / self.segments
        p[1:-1 if nper % 2 == 0 else None] *= 2.0
        return scipy.fft.rfftfreq(nper, 1.0 / fs), p


@functools.cache
def _hann(n: int) -> np.ndarray:
    return signal.get_window("hann", n)


# ---------------------------------------------------------------------------------------------
# decimation
# ---------------------------------------------------------------------------------------------
def decimation_stages(q: int) -> list[int]:
    """The factors of q, largest first, each <= 10 (q's prime factors must be <= 7)."""
    stages, rest = [], int(q)
    while rest > 1:
        s = next(s for s in range(min(rest, 10), 1, -1) if rest % s == 0)
        stages.append(s)
        rest //= s
    return stages


def decimated_length(n: int, q: int) -> int:
    """Samples left of n after ``Decimator(q)`` (every s-th kept, stage after stage)."""
    for s in decimation_stages(q):
        n = -(-n // s)
    return n


class Decimator:
    """``scipy.signal.decimate(x, s, ftype='iir', zero_phase=True)`` for each stage s of q, on x fed piece by
    piece; ``add`` and ``finish`` return the decimated samples as they are settled."""

    def __init__(self, q: int):
        self.stages = [_ZeroPhaseStage(s) for s in decimation_stages(q)]

    def add(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        for stage in self.stages:
            x = stage.add(x)
        return x

    def finish(self) -> np.ndarray:
        x = np.empty(0)
        for stage in self.stages:
            x = np.concatenate([stage.add(x), stage.finish()])
        return x


class _ZeroPhaseStage:
    """``sosfiltfilt(cheby1(8, 0.05, 0.8 / s, output='sos'), x)[::s]`` (scipy's decimate for one stage:
    odd extension of ``padlen`` samples at both ends) on x fed piece by piece.

    The forward pass carries its state across pieces (the same samples as one call). The backward pass
    runs over blocks of ``BLOCK`` samples at fixed offsets, each started ``lookahead`` samples after its
    end from sosfiltfilt's own start state for that sample: by then the filter has forgotten its start
    to below 1e-26 (max |pole| ** lookahead), so the block equals sosfiltfilt's to rounding. The last
    block starts at the end, as sosfiltfilt does. Memory: a block, its lookahead and a piece."""

    BLOCK = 1 << 16

    def __init__(self, s: int):
        self.s = s
        self.sos, self.padlen, self.lookahead = _lowpass(s)
        self.zi = signal.sosfilt_zi(self.sos)
        self.n = 0                          # samples of x fed
        self._head = np.empty(0)            # x until padlen + 1 samples have come (the left extension)
        self._tail = np.empty(0)            # the last padlen + 1 samples of x (the right extension)
        self._state = None                  # the forward pass's
        self._forward = np.empty(0)         # forward output from extended index self._done on
        self._done = 0                      # extended index of the first sample not yet settled

    def add(self, x: np.ndarray) -> np.ndarray:
        if not len(x):
            return np.empty(0)
        self.n += len(x)
        self._tail = np.concatenate([self._tail, x])[-(self.padlen + 1):]
        if self._state is None:
            self._head = np.concatenate([self._head, x])
            if len(self._head) <= self.padlen:
                return np.empty(0)
            x, self._head = self._head, None
            left = 2.0 * x[0] - x[self.padlen:0:-1]
            self._state = self.zi * left[0]
            self._filter(left)
        self._filter(x)
        out = []
        while len(self._forward) >= self.BLOCK + self.lookahead:
            block = self._backward(self._forward[:self.BLOCK + self.lookahead])[:self.BLOCK]
            out.append(self._keep(block))
            self._forward = self._forward[self.BLOCK:]
            self._done += self.BLOCK
        return np.concatenate(out) if out else np.empty(0)

    def finish(self) -> np.ndarray:
        if self._state is None:
            raise ValueError(f"The length of the input vector x must be greater than padlen, which is "
                             f"{self.padlen}.")
        x = self._tail
        self._filter(2.0 * x[-1] - x[-2:-(self.padlen + 2):-1])
        return self._keep(self._backward(self._forward))

    def _filter(self, x: np.ndarray) -> None:
        y, self._state = signal.sosfilt(self.sos, x, zi=self._state)
        self._forward = np.concatenate([self._forward, y])

    def _backward(self, y: np.ndarray) -> np.ndarray:
        out, _ = signal.sosfilt(self.sos, y[::-1], zi=self.zi * y[-1])
        return out[::-1]

    def _keep(self, block: np.ndarray) -> np.ndarray:
        """The samples of x (not the extensions) at multiples of s, of a block starting at self._done."""
        first = max(self.padlen - self._done, 0)
        first += (self.padlen - self._done - first) % self.s
        stop = min(len(block), self.padlen + self.n - self._done)
        return block[first:stop:self.s].copy()


@functools.cache
def _lowpass(s: int) -> tuple[np.ndarray, int, int]:
    """(sos, padlen, lookahead) of decimate's stage s: its Chebyshev I filter, sosfiltfilt's default
    padlen for it, and the samples after which max |pole| ** k < exp(-60)."""
    sos = signal.cheby1(8, 0.05, 0.8 / s, output="sos")
    ntaps = 2 * sos.shape[0] + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    radius = np.abs(signal.sos2zpk(sos)[1]).max()
    return sos, 3 * ntaps, int(np.ceil(-60.0 / np.log(radius)))


# ---------------------------------------------------------------------------------------------
# time stamps
# ---------------------------------------------------------------------------------------------
def steps(times: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
    """np.diff of the concatenated t pieces, piece by piece (the step across a cut with the piece
    after it)."""
    last = None
    for t in times:
        t = np.asarray(t, dtype=float)
        if not t.size:
            continue
        yield np.diff(t) if last is None else np.diff(np.r_[last, t])
        last = t[-1]


class StepStats:
    """The steps between consecutive time stamps of t pieces: the smallest and largest, the first and
    last stamp, and their median (``Median``: exact, reading the stamps again if one pass leaves it
    open)."""

    def __init__(self):
        self.lo, self.hi = np.inf, -np.inf
        self.t_first = self.t_last = None
        self._median = Median()

    def add(self, t: np.ndarray) -> None:
        t = np.asarray(t, dtype=float)
        if not t.size:
            return
        s = np.diff(t) if self.t_last is None else np.diff(np.r_[self.t_last, t])
        if self.t_first is None:
            self.t_first = float(t[0])
        self.t_last = float(t[-1])
        if s.size:
            self.lo, self.hi = min(self.lo, float(s.min())), max(self.hi, float(s.max()))
            self._median.add(s)

    @classmethod
    def of(cls, times: Iterable[np.ndarray]) -> "StepStats":
        stats = cls()
        for t in times:
            stats.add(t)
        return stats

    def median(self, times: Callable[[], Iterable[np.ndarray]]) -> float:
        """The median step (numpy.median's); ``times()``: the same t pieces again, if a pass is needed."""
        while self._median.value is None and not self._median.end_pass():
            for s in steps(times()):
                self._median.add(s)
        return self._median.value


class Median:
    """``numpy.median`` of a stream of positive floats, exactly, in memory bounded by ``CAP`` counts.

    The bit patterns of positive doubles sort as their values. A pass counts the values exactly (while
    they take at most ``CAP`` distinct values: one pass for a recording's steps, which take a few) and
    by the leading bits of their pattern, 16 more than the prefixes found so far, among the values that
    share those; the prefixes that hold the middle ranks are refined by the next pass (at most four
    passes). Feed a pass with ``add``; ``end_pass()`` is True once the median is known (``value``),
    else feed the same values again."""

    CAP = 1 << 16

    def __init__(self):
        self.value = None
        self.count = None                  # values in a pass (known after the first)
        self._bits = 0                     # length of the prefixes found
        self._where = None                 # middle rank -> (its prefix, values below the prefix)
        self._start()

    def _start(self) -> None:
        self._n = 0
        self._exact = (np.empty(0), np.empty(0, dtype=np.int64))
        self._coarse = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))

    def add(self, values: np.ndarray) -> None:
        values = np.asarray(values, dtype=float).ravel()
        self._n += values.size
        if self._where is not None:
            prefixes = sorted({p for p, _ in self._where.values()})
            values = values[np.isin(_prefix(values, self._bits), prefixes)]
        if self._exact is not None:
            self._exact = _merge_counts(self._exact, values)
            if self._exact[0].size > self.CAP * (1 if self._where is None else len(self._where)):
                self._exact = None                   # too many distinct values: refine by prefix
        if self._bits + 16 < 64:
            self._coarse = _merge_counts(self._coarse, _prefix(values, self._bits + 16))

    def end_pass(self) -> bool:
        if self.count is None:
            self.count = self._n
        if not self.count:
            raise ValueError("median of no values")
        ranks = sorted({(self.count - 1) // 2, self.count // 2})
        where = self._where or {r: (None, 0) for r in ranks}
        if self._exact is not None:
            keys, counts = self._exact
            picked = [_rank(keys, counts, _prefix(keys, self._bits), *where[r], r)[0] for r in ranks]
            self.value = float(np.mean(picked))
            return True
        keys, counts = self._coarse
        self._where = {r: _rank(keys, counts, keys >> 16, *where[r], r) for r in ranks}
        self._bits += 16
        self._start()
        return False


def _prefix(values: np.ndarray, bits: int) -> np.ndarray:
    """The leading ``bits`` bits of the float64 patterns (0 bits: 0 for all)."""
    return values.view(np.int64) >> (64 - bits) if bits else np.zeros(values.size, dtype=np.int64)


def _rank(keys, counts, prefixes, prefix, below: int, rank: int) -> tuple:
    """(the key holding ``rank``, values below that key) among the sorted ``keys`` whose prefix is
    ``prefix`` (None: all), ``below`` values lying below that prefix."""
    inside = slice(None) if prefix is None else prefixes == prefix
    keys, counts = keys[inside], counts[inside]
    at = below + np.cumsum(counts)
    i = int(np.searchsorted(at, rank, side="right"))
    return keys[i], int(at[i] - counts[i])


def _merge_counts(counted: tuple[np.ndarray, np.ndarray], values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distinct keys, counts) of the values counted so far and ``values``."""
    keys, inverse = np.unique(np.concatenate([counted[0], values]), return_inverse=True)
    weights = np.concatenate([counted[1], np.ones(values.size, dtype=np.int64)])
    return keys, np.bincount(inverse, weights=weights, minlength=keys.size).astype(np.int64)

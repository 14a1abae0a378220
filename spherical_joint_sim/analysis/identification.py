"""Modal identification from time series with ARX / ARMAX / ARMA models (paper eq. 27-29).

Model (eq. 27a, with the input F_t and the output X_t of the paper)::

    X_t = sum_i a_i X_{t-i} + sum_j b_j F_{t-j} + A_t + sum_k c_k A_{t-k}

``arx`` drops the c_k, ``arma`` (output only, no input series) drops the b_j, ``ar`` drops both.
The transfer function is H(B) = phi12(B)/phi11(B) (eq. 28); the characteristic roots lambda_k of
phi11 (the inverses of statsmodels' lag-polynomial roots) give the natural frequencies and damping
ratios with the impulse invariance relation (eq. 29)::

    omega_k = sqrt(ln(l) ln(conj l)) / dt,   zeta_k = -ln(l conj l) / (2 sqrt(ln(l) ln(conj l)))

Estimation is by linear least squares (ARX, as statsmodels' ``ARDL``); the MA part is estimated by the
two-stage Hannan-Rissanen method (a long ARX/AR gives innovation estimates that enter as regressors).
The whole order scan comes from one factorisation: every order is fitted on the same samples and its
regressors, ordered y_{t-1}, u_t, y_{t-2}, u_{t-1}, e_{t-1}, ..., are the first columns of the largest
order's, so one QR of [X | y] (built and reduced ``ROW_BLOCK`` rows at a time, never formed whole) gives
each order's least-squares solution and residual sum of squares from its leading block of R; the
solution is lstsq's (the same minimum-norm truncation when X is rank deficient, as under a sine input).
The residuals are FIR filters of the series. The series is read piece by piece in a few passes
(``Series``; a recording is read again from its file for each), every step an accumulator of
``streaming`` (mean and principal direction, Welch spectra, the decimation filters) or the QR factor,
so memory is flat in the record's length (``tools/bench_analyze.py`` measures the whole command on a
recording). Why by hand: statsmodels has no transfer-function ARMAX (its ARIMA/SARIMAX ``exog`` is
regression with ARMA errors), and its ``ARDL`` and ``hannan_rissanen`` were slower on the order scan
when this was written (3-7x, by a comparison not kept); statsmodels is the tests' oracle, not a runtime
dependency.

Why not a low-order pure AR: a displacement sampled under white forcing is ARMA(2n, 2n-1), and an
AR(2n) fitted to it biases the damping by tens of percent. We therefore fit ARMA/ARMAX models, scan
the order, choose it by an information criterion, and keep only poles that *stabilise* across
neighbouring orders (same frequency within ``freq_tol`` and damping within ``damping_tol`` at
``min_stable`` consecutive orders); spurious poles of noise and of the low-pass filter move with the
order and are dropped.

Preprocessing (reported in ``Results.preprocessing``):

* 3-D series are projected onto the principal direction of the output motion (first right singular
  vector of the centred output; the input is projected onto the same direction), or one axis is
  taken (``axis='x'|'y'|'z'``), or every moving axis is fitted and the modes merged (``axis='all'``:
  modes within ``freq_tol`` are averaged, the count of axes that found them is kept).
* the mean is removed;
* oversampled data are low-pass filtered (zero-phase Chebyshev I, order 8, the input and the output
  with the same filter) and decimated so that the band holding the motion (output power within
  ``band_db`` of its peak, or ``max_frequency``) ends at half the new Nyquist frequency. Poles far
  above that band are reported as out of band, not as modes.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import os
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Iterable, Iterator

import numpy as np
from scipy import signal

from ..core.arma import characteristic_roots
from .streaming import ColumnStats, Decimator, StepStats, Welch, decimated_length

__all__ = ["Mode", "ModalModel", "ModalResults", "Series", "RecordSurvey", "identify_record", "poles_to_modes",
           "eq29"]

AXES = {"x": 0, "y": 1, "z": 2}
STRUCTURES = ("auto", "arx", "armax", "ar", "arma")
CRITERIA = ("bic", "aic", "hqic")


def eq29(lam: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Natural frequency [rad/s] and damping ratio of discrete poles lambda (eq. 29a, 29b)."""
    lam = np.asarray(lam, dtype=complex)
    prod = np.real(np.log(lam) * np.log(np.conj(lam)))
    root = np.sqrt(prod)
    omega = root / dt
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = -np.log(np.real(lam * np.conj(lam))) / (2.0 * root)
    return omega, zeta


@dataclass(frozen=True)
class Mode:
    """One identified mode: natural frequency [rad/s], damping ratio, discrete pole, evidence."""

    frequency: float                 # omega_n [rad/s] (eq. 29a)
    damping_ratio: float             # zeta (eq. 29b)
    pole: complex = 0j               # lambda_k at the fitted sample interval
    stable_orders: int = 1           # consecutive model orders that found it
    axes: tuple[str, ...] = ()       # which axes / projections found it

    @property
    def frequency_hz(self) -> float:
        return self.frequency / (2.0 * np.pi)

    def to_dict(self) -> dict:
        return {"frequency": float(self.frequency), "frequency_hz": float(self.frequency_hz),
                "damping_ratio": float(self.damping_ratio), "stable_orders": int(self.stable_orders),
                "axes": list(self.axes)}


def poles_to_modes(poles: np.ndarray, dt: float, max_damping: float = 0.5,
                   max_frequency: float = np.inf) -> list[tuple[float, float, complex]]:
    """Underdamped (complex, upper half-plane) poles as (omega, zeta, lambda), sorted by omega."""
    poles = np.asarray(poles, dtype=complex)
    out = []
    for lam in poles:
        if lam.imag <= 1e-10 * max(1.0, abs(lam)) or abs(lam) >= 1.0 or abs(lam) == 0.0:
            continue
        omega, zeta = eq29(np.array([lam]), dt)
        omega, zeta = float(omega[0]), float(zeta[0])
        if 0.0 < zeta < max_damping and omega <= max_frequency:
            out.append((omega, zeta, complex(lam)))
    return sorted(out)


# ---------------------------------------------------------------------------------------------
# preprocessing
# ---------------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------------
# least-squares fits
# ---------------------------------------------------------------------------------------------
ROW_BLOCK = 4096            # rows of the regressor built at a time: memory is independent of the record
                            # (4096 was the fastest of 1024..32768 on one thread; 2.2 MB at 66 columns)


@dataclass
class _Fit:
    na: int
    nb: int
    nc: int
    ar: np.ndarray
    b: np.ndarray
    c: np.ndarray
    sigma2: float
    nobs: int
    series: tuple = (None, None, None, 0)    # (y, u, e, start) of a fit on arrays (shared, not copied)

    @property
    def k(self) -> int:
        return self.na + self.nb + self.nc

    @property
    def resid(self) -> np.ndarray:
        """y[start:] minus its one-step prediction (computed on demand by FIR filtering); only for a fit
        on arrays (``_ls_scan``): a streamed fit keeps no series."""
        y, u, e, start = self.series
        if y is None:
            raise ValueError("a fit streamed piece by piece keeps no series to take residuals of")
        return _Residuals(self.ar, self.b, self.c).add(y, u, e)[start:]


class _Residuals:
    """y_t - sum_i ar_i y_{t-i} - sum_j b_j u_{t-j} - sum_k c_k e_{t-k} of (y, u, e) pieces fed in order:
    each sum an FIR filter of its series whose state is carried across pieces (no matrix; exact for t
    >= the longest lag)."""

    def __init__(self, ar, b, c):
        self._taps = (np.r_[0.0, ar], np.asarray(b, dtype=float), np.r_[0.0, c] if np.size(c) else np.empty(0))
        self._state = [np.zeros(max(h.size - 1, 0)) for h in self._taps]

    def add(self, y, u=None, e=None) -> np.ndarray:
        pred = np.zeros(len(y))
        for k, x in enumerate((y, u, e)):
            if x is None or not self._taps[k].size:
                continue
            part, self._state[k] = signal.lfilter(self._taps[k], [1.0], x, zi=self._state[k])
            pred += part
        return y - pred


def _columns(na: int, nb: int, nc: int) -> list[tuple[int, int]]:
    """Regressor columns as (series, lag), series 0 = y, 1 = u, 2 = e, interleaved by lag so that the
    columns of an order scan (nb = na or 0, nc = na - 1 or 0) are a prefix of those of the largest order:
    y_{t-1}, u_t, y_{t-2}, u_{t-1}, e_{t-1}, y_{t-3}, ..."""
    cols = []
    for k in range(1, max(na, nb, nc + 1) + 1):
        if k <= na:
            cols.append((0, k))
        if k <= nb:
            cols.append((1, k - 1))
        if 2 <= k <= nc + 1:
            cols.append((2, k - 1))
    return cols


class _LaggedQR:
    """R of the QR factorisation of [X | y[start:]], X the lagged regressors ``cols`` for t >= start, of
    (y, u, e) pieces fed in order.

    Tall-skinny QR by blocks of ``ROW_BLOCK`` rows at fixed offsets from ``start`` (R of [R_prev; next
    rows]), whatever the pieces: Householder-stable like a least-squares solver on the whole matrix,
    which is never formed. Memory: one block and the longest lag of history."""

    def __init__(self, cols: list[tuple[int, int]], start: int):
        self.cols, self.start = cols, start
        self.n = 0                                    # samples fed
        self._k = len(cols) + 1
        self._lag = max((lag for _, lag in cols), default=0)
        self._r = np.zeros((0, self._k))
        self._next = start                            # first row not yet reduced
        self._history = None                          # (y, u, e) from sample self._base on
        self._base = 0

    def add(self, y, u=None, e=None) -> None:
        new = (y, u, e)
        self._history = new if self._history is None else tuple(
            None if h is None else np.concatenate([h, x]) for h, x in zip(self._history, new))
        self.n += len(y)
        while self._next + ROW_BLOCK <= self.n:
            self._reduce(self._next + ROW_BLOCK)
        drop = self._next - self._lag - self._base
        if drop > 0:
            self._history = tuple(None if h is None else h[drop:] for h in self._history)
            self._base += drop

    def _reduce(self, b: int) -> None:
        a, off, have = self._next, self._base, self._r.shape[0]
        block = np.empty((have + b - a, self._k))
        block[:have] = self._r
        rows = block[have:]
        for j, (s, lag) in enumerate(self.cols):
            rows[:, j] = self._history[s][a - lag - off: b - lag - off]
        rows[:, -1] = self._history[0][a - off: b - off]
        self._r = np.linalg.qr(block, mode="r")
        self._next = b

    def finish(self) -> np.ndarray:
        if self._next < self.n:
            self._reduce(self.n)
        r = self._r
        if r.shape[0] < self._k:                       # fewer rows than columns
            r = np.vstack([r, np.zeros((self._k - r.shape[0], self._k))])
        return r


_THREAD_FUNCTIONS = [(f"{prefix}_get_num_threads{suffix}", f"{prefix}_set_num_threads{suffix}")
                     for prefix in ("scipy_openblas", "openblas") for suffix in ("64_", "_64_", "")]


@functools.cache
def _openblas_thread_controls() -> tuple[tuple, ...]:
    """(get, set) of the thread count of each OpenBLAS loaded in this process (numpy's and scipy's
    wheels each bundle one), found by name in /proc/self/maps; empty where that is not possible.
    Looked up once: both are loaded by the time this module is imported (it imports scipy.signal)."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.rsplit("/", 1)[-1]
                            and ".so" in line})
    except OSError:
        return ()
    controls = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path, mode=getattr(os, "RTLD_NOLOAD", 0) | os.RTLD_LAZY)
        except OSError:
            continue
        pair = next(((getattr(lib, g), getattr(lib, s)) for g, s in _THREAD_FUNCTIONS
                     if hasattr(lib, g) and hasattr(lib, s)), None)
        if pair is not None:
            pair[0].restype, pair[1].argtypes = ctypes.c_int, [ctypes.c_int]
            controls.append(pair)
    return tuple(controls)


@contextlib.contextmanager
def one_blas_thread():
    """BLAS/LAPACK on one thread inside the block (restored after). The order scan is hundreds of QR
    calls on blocks of ``ROW_BLOCK`` rows: OpenBLAS's threads gain nothing there, and on a machine whose
    cores are busy they made the scan 5-50x slower than one thread (measured on a shared 2-core box)."""
    controls = _openblas_thread_controls()
    saved = [get() for get, _ in controls]
    for _, put in controls:
        put(1)
    try:
        yield
    finally:
        for (_, put), n in zip(controls, saved):
            put(n)


def _solve_prefix(r: np.ndarray, p: int, nobs: int) -> tuple[np.ndarray, float]:
    """Least squares on the first p regressor columns from the factor of [X | y]: (theta, residual sum
    of squares). The same solution as ``numpy.linalg.lstsq(X_p, y, rcond=None)`` (X_p = Q R_p, so the
    singular values and the minimum-norm truncated solution are R_p's; rcond is lstsq's default for the
    full X_p)."""
    rp, qy = r[:p, :p], r[:p, -1]
    theta, *_ = np.linalg.lstsq(rp, qy, rcond=np.finfo(float).eps * max(nobs, p))
    rss = float(r[p:, -1] @ r[p:, -1]) + float(np.sum((rp @ theta - qy) ** 2))
    return theta, rss


def _unpack(theta, cols, nobs, rss, series) -> _Fit:
    parts = {0: [], 1: [], 2: []}
    for (s, lag), value in zip(cols, theta):
        parts[s].append((lag, value))
    ar, b, c = (np.array([v for _, v in sorted(parts[s])]) for s in (0, 1, 2))
    return _Fit(ar.size, b.size, c.size, ar, b, c, rss / nobs, nobs, series or (None, None, None, 0))


class _OrderScan:
    """Least-squares fits at several orders (na, nb, nc) on the same samples t >= start, from one
    factorisation of (y, u, e) pieces fed in order: the columns of each order must be a prefix of those
    of the largest (an order scan with nb, nc tied to na is; see ``_columns``)."""

    def __init__(self, orders: list[tuple[int, int, int]], start: int):
        big = max(orders, key=lambda o: len(_columns(*o)))
        self._cols = _columns(*big)
        for o in orders:
            own = _columns(*o)
            if own != self._cols[:len(own)]:
                raise ValueError(f"order {o} is not nested in {big}")
        self.orders, self.start = orders, start
        self._qr = _LaggedQR(self._cols, start)

    def add(self, y, u=None, e=None) -> None:
        self._qr.add(y, u, e)

    def fits(self, series: tuple | None = None) -> list[_Fit]:
        """The fits, once every piece is in; ``series``: the arrays they were made on, if any (resid)."""
        r = self._qr.finish()
        nobs = self._qr.n - self.start
        out = []
        for o in self.orders:
            own = _columns(*o)
            theta, rss = _solve_prefix(r, len(own), nobs)
            out.append(_unpack(theta, own, nobs, rss, series))
        return out


def _ls_scan(y, u, e, orders, start) -> list[_Fit]:
    """``_OrderScan`` of whole arrays (the fits keep them for their residuals)."""
    scan = _OrderScan(orders, start)
    with one_blas_thread():
        scan.add(y, u, e)
        return scan.fits((y, u, e, start))


# ---------------------------------------------------------------------------------------------
# model and results
# ---------------------------------------------------------------------------------------------
class ModalModel:
    """Specification of a modal identification (statsmodels style: all options here, ``fit()`` runs).

    Parameters
    ----------
    output : (N,) or (N, 3) ball displacement X_t [m], or a :class:`Series` holding output and input
        (then ``input`` is None): a recording read piece by piece, never whole.
    input : same length, socket (prescribed) or base (dynamic) displacement F_t [m], or None for
        output-only identification (pure ARMA on the output).
    dt : sample interval [s] of the series.
    structure : model structure: ``auto`` (``armax`` with an input, ``arma`` without), ``arx``,
        ``armax``, ``ar``, ``arma``. Kept as ``ModalModel.structure``; a results object keeps its
        model as ``ModalResults.model`` (so ``results.model.structure`` is e.g. ``"armax"``).
    axis : ``principal`` (default), ``x``, ``y``, ``z`` or ``all`` (per axis, modes merged).
    max_order : largest AR order 2n scanned (the smallest is 2).
    criterion : ``bic`` (default), ``aic`` or ``hqic`` for the order choice.
    decimate : ``auto`` (from the motion band), 1 (off) or an integer factor.
    max_frequency : [Hz] upper end of the band of interest (sets the decimation); default from data.
    band_db : in ``auto``, the motion band is where the output PSD is within this many dB of its peak.
    min_stable, freq_tol, damping_tol : stabilisation check across consecutive orders.
    max_damping : poles with a larger damping ratio are not reported as modes.

    ``fit()`` reads the series in passes, each keeping only running statistics (memory flat in the
    series' length): its statistics (mean, principal direction, motion band; skipped when the series
    comes with them), then the decimated series for Hannan-Rissanen's long ARX and the spectra, then
    again for the order scan (one pass for both in models without MA part).
    """

    def __init__(self, output, input=None, dt: float = 1.0, *, structure: str = "auto",
                 axis: str = "principal", max_order: int = 16, criterion: str = "bic",
                 decimate: str | int = "auto", max_frequency: float | None = None,
                 band_db: float = 40.0, min_stable: int = 3, freq_tol: float = 0.01,
                 damping_tol: float = 0.2, max_damping: float = 0.5):
        if isinstance(output, Series):
            if input is not None:
                raise ValueError("a Series carries its own input: pass input=None")
            self.series = output
        else:
            self.series = Series.of_arrays(output, input)
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive sample interval [s], got {dt}")
        self.dt = float(dt)
        if structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
        has_input = self.series.has_input
        if structure == "auto":
            structure = "armax" if has_input else "arma"
        if structure in ("arx", "armax") and not has_input:
            raise ValueError(f"structure {structure!r} needs an input series; use 'arma' or 'ar' for "
                             "output-only data")
        self.structure = structure
        self._uses_input = structure in ("arx", "armax")   # output-only asked for: the input plays no part
        width = self.series.width
        if axis not in ("principal", "all", *AXES):
            raise ValueError(f"axis must be 'principal', 'all', 'x', 'y' or 'z', got {axis!r}")
        if axis in AXES and AXES[axis] >= width:
            raise ValueError(f"axis {axis!r} not in an output with {width} component(s)")
        self.axis = axis
        if int(max_order) < 2:
            raise ValueError(f"max_order must be >= 2, got {max_order}")
        self.max_order = int(max_order)
        if criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {criterion!r}")
        self.criterion = criterion
        if decimate != "auto" and (isinstance(decimate, bool) or int(decimate) < 1):
            raise ValueError(f"decimate must be 'auto' or an integer >= 1, got {decimate!r}")
        self.decimate = decimate if decimate == "auto" else int(decimate)
        self.max_frequency = None if max_frequency is None else float(max_frequency)
        self.band_db = float(band_db)
        self.min_stable = int(min_stable)
        self.freq_tol = float(freq_tol)
        self.damping_tol = float(damping_tol)
        self.max_damping = float(max_damping)

    @property
    def input(self) -> Series | None:
        """The series whose input the fit uses; None for an output-only fit."""
        return self.series if self._uses_input else None

    # ---------------------------------------------------------------------------------------
    def _channels(self, stats: SeriesStats) -> list[tuple[str, np.ndarray, list[str]]]:
        """(label, weights: the channel is the series @ weights, notes) for each fitted projection."""
        width = self.series.width
        unit = np.eye(width)
        if width == 1:
            return [("x", unit[0], [])]
        if self.axis in AXES:
            return [(self.axis, unit[AXES[self.axis]], [f"axis {self.axis} taken"])]
        if self.axis == "principal":
            v = principal_direction(stats.y.centred_r)
            return [("principal", v, ["projected onto the principal direction of the output motion "
                                       f"({', '.join(f'{c:+.3f}' for c in v)})"])]
        std = stats.y.std
        still = np.zeros(width, dtype=bool) if self.input is None else stats.u.ptp == 0.0
        notes, out = [], []
        for name, i in AXES.items():
            if i >= width:
                continue
            if std[i] < 0.05 * std.max() or still[i]:
                notes.append(f"axis {name} skipped (output below 5 % of the largest axis or no input)")
                continue
            out.append((name, unit[i], [f"axis {name} fitted"]))
        return [(name, w, notes + own) for name, w, own in out]

    def _decimation(self, n: int, motion: float | None = None) -> tuple[int, float, str]:
        """(factor, band [Hz], why) for n samples; ``motion``: the output's ``band_edge`` [Hz], needed
        when the factor is chosen from the data (``decimate='auto'`` without ``max_frequency``)."""
        fs = 1.0 / self.dt
        if self.decimate != "auto":
            q = smooth_factor(self.decimate)
            return q, (fs / q) / 4.0, f"decimation factor {q} requested"
        if self.max_frequency is not None:
            band, why = self.max_frequency, f"band of interest up to {self.max_frequency:.4g} Hz requested"
        else:
            band = motion
            why = (f"output PSD above {band:.4g} Hz is more than {self.band_db:g} dB below its peak "
                   "or less than 10 dB above the noise floor")
        q = int(np.floor(fs / (4.0 * band))) if band > 0 else 1
        keep = 40 * self.max_order          # short records: keep enough samples for the order scan
        if q > 1 and n // q < keep:
            q = max(1, n // keep)
            why += f"; limited to keep at least {keep} samples"
        return smooth_factor(q), band, why

    def _motion(self, stats: SeriesStats, w: np.ndarray) -> float | None:
        if self.decimate != "auto" or self.max_frequency is not None:
            return None
        return band_edge(*stats.welch.psd(1.0 / self.dt, w), self.band_db)

    def fit(self) -> "ModalResults":
        """Scan orders 2..max_order, choose by the criterion, keep modes stable across orders."""
        with one_blas_thread():
            stats = self.series.stats or SeriesStats.of(self.series)
            if not stats.y.finite:
                raise ValueError("output has non-finite samples")
            if self.input is not None and not stats.u.finite:
                raise ValueError("input has non-finite samples")
            channels = self._channels(stats)
            if not channels:
                raise ValueError("no axis to fit: every output axis is still or has no input")
            # one decimation for every channel (the smallest factor: the widest motion band), so that
            # the results' dt, decimation and poles hold for all of them
            q, band, why = min((self._decimation(stats.y.n, self._motion(stats, w)) for _, w, _ in channels),
                               key=lambda d: d[0])
            if len(channels) > 1:
                why += " (the widest band of the fitted axes)"
            fits = [_ChannelPasses(self, label, w, list(notes), q, band, why, stats)
                    for label, w, notes in channels]
            for stage in (1, 2):
                active = [c for c in fits if c.begin(stage)]
                if not active:
                    break
                for y, u in self.series:
                    for c in active:
                        c.add(y, u)
                for c in active:
                    c.finish()
        return ModalResults(self, [c.result for c in fits])


class _ChannelPasses:
    """One channel's fit, over the passes after the statistics: its checks and notes, then per pass its
    decimators and what the decimated samples feed. Pass 1: the spectra and, for models with an MA part,
    the long ARX/AR of Hannan-Rissanen's first stage; pass 2 (those models only): its residuals (the
    innovation estimates) and the order scan. Without an MA part the order scan is in pass 1."""

    def __init__(self, model: ModalModel, label, w, notes, q, band, why, stats: SeriesStats):
        self.model, self.label, self.w, self.q = model, label, w, q
        n_raw = stats.y.n
        self.mean_u = None
        if model.input is not None:
            if not np.any(stats.u.ptp[w != 0]):
                raise ValueError("input series is constant: nothing to identify a transfer function "
                                 "from (use output-only identification)")
            self.mean_u = stats.u.mean @ w
        if not np.any(stats.y.ptp[w != 0]):
            raise ValueError(f"output ({label}) has no motion: every sample is equal")
        self.mean_y = stats.y.mean @ w
        notes.append("mean removed")
        if q > 1:
            if n_raw // q < 64:
                raise ValueError(f"too few samples: {n_raw} samples decimated by {q} leave {n_raw // q}")
            notes.append(f"low-pass (zero-phase Chebyshev I order 8 at {0.4 / (q * model.dt):.4g} Hz) and "
                         f"decimated by {q}: {why}")
        else:
            notes.append(f"not decimated ({why})" if model.decimate == "auto" else "not decimated")
        dt = model.dt * q
        band_edge = min(0.8 * 0.5 / dt, 1.6 * band if model.decimate == "auto" else np.inf)
        n = decimated_length(n_raw, q)
        self.uses_u = model.structure in ("arx", "armax")
        self.uses_c = model.structure in ("armax", "arma")
        long_order = min(max(2 * model.max_order, 20), max(n // 15, 4))   # Hannan-Rissanen stage 1
        per_order_params = (2 if self.uses_u else 1) + (1 if self.uses_c else 0)
        # at least ~8 samples per estimated parameter at the largest order
        max_order = min(model.max_order, (n // 8 - long_order) // per_order_params if self.uses_c
                        else n // (8 * per_order_params))
        if max_order < 2:
            raise ValueError(f"too few samples: {n} samples (after decimation by {q}) cannot support "
                             f"even order 2 of a {model.structure} model (need about {10 * (3 + long_order)})")
        if max_order < model.max_order:
            notes.append(f"max_order lowered to {max_order} for {n} samples")
        self.long_order = long_order
        self.start = (long_order if self.uses_c else 0) + max_order   # same samples for every order (fair IC)
        self.orders = [(na, na if self.uses_u else 0, (na - 1) if self.uses_c else 0)
                       for na in range(2, max_order + 1)]
        self.result = ChannelFit(label, notes, q, dt, n_raw, n, band_edge, {}, model)
        self._stage = 0

    def begin(self, stage: int) -> bool:
        """Set up for pass ``stage``; False when the channel has nothing to do in it."""
        if stage == 2 and not self.uses_c:
            return False
        self._stage = stage
        self._decimators = (Decimator(self.q), Decimator(self.q) if self.mean_u is not None else None)
        if stage == 1:
            nper = welch_nperseg(self.result.n_samples)
            self._spectra = (Welch(nper), Welch(nper) if self.mean_u is not None else None)
        if stage == 1 and self.uses_c:                     # the long ARX/AR
            order = self.long_order
            self._scan = _OrderScan([(order, order + 1 if self.uses_u else 0, 0)], order)
        else:
            self._scan = _OrderScan(self.orders, self.start)
        self._fed = 0
        return True

    def add(self, y3: np.ndarray, u3: np.ndarray | None) -> None:
        dy, du = self._decimators
        y = dy.add(y3 @ self.w - self.mean_y)
        self._take(y, None if du is None else du.add(u3 @ self.w - self.mean_u))

    def finish(self) -> None:
        dy, du = self._decimators
        self._take(dy.finish(), None if du is None else du.finish())
        res = self.result
        if self._stage == 1:
            res.output_spectrum = self._spectra[0].psd(1.0 / res.dt)
            res.input_spectrum = None if self._spectra[1] is None else self._spectra[1].psd(1.0 / res.dt)
        if self._stage == 1 and self.uses_c:
            long = self._scan.fits()[0]
            self._innovations = _Residuals(long.ar, long.b, long.c)
        else:
            res.fits = {f.na: f for f in self._scan.fits()}
        self._decimators = self._spectra = self._scan = None

    def _take(self, y: np.ndarray, u: np.ndarray | None) -> None:
        """Decimated samples of the channel's output and input, in order."""
        if not len(y):
            return
        uu = u if self.uses_u else None
        if self._stage == 1:
            self._spectra[0].add(y)
            if u is not None:
                self._spectra[1].add(u)
        if self._stage == 1 and self.uses_c:
            self._scan.add(y, uu)
        elif self.uses_c:                                  # the innovations: 0 for the first long_order
            e = self._innovations.add(y, uu)
            e[:max(self.long_order - self._fed, 0)] = 0.0
            self._scan.add(y, uu, e)
        else:
            self._scan.add(y, uu)
        self._fed += len(y)


@dataclass
class ChannelFit:
    """Order scan on one projection/axis."""

    label: str
    preprocessing: list[str]
    decimation: int
    dt: float
    n_samples_raw: int
    n_samples: int
    band_edge: float                  # [Hz] modes above are out of band
    fits: dict                        # order -> _Fit
    model: ModalModel
    output_spectrum: tuple | None = None   # Welch (f [Hz], PSD [m^2/Hz]) of the fitted output (centred, decimated)
    input_spectrum: tuple | None = None    # the same of the fitted input, None for output-only fits

    def spectrum(self) -> tuple[np.ndarray, np.ndarray]:
        """Welch PSD of the fitted output: (f [Hz], PSD [m^2/Hz]), one-sided, Hann, 50 % overlap,
        segments of ``welch_nperseg(n_samples)``."""
        return self.output_spectrum

    def model_spectrum(self, f: np.ndarray, na: int | None = None) -> np.ndarray:
        """One-sided output PSD [m^2/Hz] of the fitted model at order na (default: the chosen one) at f [Hz].

        ARMA/AR: sigma^2 |C/A|^2 2 dt. ARX/ARMAX: the same noise part plus |B/A|^2 times the Welch PSD
        of the fitted input. The responses are ``scipy.signal.freqz``'s. (statsmodels'
        ``arma_periodogram`` is not used: it returns |h|^2 / sqrt(2 pi), which put the model 2.5x above
        the Welch spectrum of its own data.)
        """
        fit = self.fits[self.order if na is None else na]
        w = 2.0 * np.pi * np.asarray(f, dtype=float) * self.dt          # [rad/sample]
        a = np.r_[1.0, -fit.ar]
        _, h = signal.freqz(np.r_[1.0, fit.c], a, worN=w)
        psd = np.abs(h) ** 2 * fit.sigma2 * 2.0 * self.dt
        if fit.nb and self.input_spectrum is not None:
            # b_j multiplies F_{t-j}, j = 0..nb-1: B(z) = b_0 + b_1 z^-1 + ...
            _, g = signal.freqz(fit.b, a, worN=w)
            fu, pu = self.input_spectrum
            psd = psd + np.abs(g) ** 2 * np.interp(f, fu, pu)
        return psd

    def criterion(self, fit: _Fit) -> float:
        n = fit.nobs
        pen = {"aic": 2.0, "bic": np.log(n), "hqic": 2.0 * np.log(np.log(n))}[self.model.criterion]
        return n * np.log(fit.sigma2) + pen * fit.k

    @cached_property
    def criteria(self) -> dict:
        return {na: self.criterion(f) for na, f in self.fits.items()}

    @cached_property
    def order(self) -> int:
        return min(self.criteria, key=self.criteria.get)

    def poles(self, na: int) -> np.ndarray:
        return characteristic_roots(self.fits[na].ar)

    def candidates(self, na: int) -> list[tuple[float, float, complex]]:
        return poles_to_modes(self.poles(na), self.dt, self.model.max_damping,
                              2 * np.pi * self.band_edge)

    @cached_property
    def stabilisation(self) -> dict:
        """order -> list of (omega, zeta) of all underdamped in-band poles (the stabilisation diagram)."""
        return {na: [(w, z) for w, z, _ in self.candidates(na)] for na in self.fits}

    def _matches(self, w, z, na) -> bool:
        m = self.model
        return any(abs(w2 - w) <= m.freq_tol * w and abs(z2 - z) <= m.damping_tol * z
                   for w2, z2 in self.stabilisation.get(na, []))

    def run_length(self, w, z, na) -> int:
        """Consecutive orders around na (inclusive) that have a matching pole."""
        count = 1
        k = na - 1
        while k in self.fits and self._matches(w, z, k):
            count, k = count + 1, k - 1
        k = na + 1
        while k in self.fits and self._matches(w, z, k):
            count, k = count + 1, k + 1
        return count

    @cached_property
    def modes(self) -> list[Mode]:
        out = []
        for w, z, lam in self.candidates(self.order):
            run = self.run_length(w, z, self.order)
            if run >= self.model.min_stable:
                out.append(Mode(w, z, lam, run, (self.label,)))
        return out

    @cached_property
    def rejected(self) -> list[Mode]:
        """Underdamped poles at the chosen order that failed the stabilisation check."""
        kept = {m.pole for m in self.modes}
        return [Mode(w, z, lam, self.run_length(w, z, self.order), (self.label,))
                for w, z, lam in self.candidates(self.order) if lam not in kept]


class ModalResults:
    """Result of :meth:`ModalModel.fit`: modes, chosen order, preprocessing, per-order statistics."""

    def __init__(self, model: ModalModel, channels: list[ChannelFit]):
        self.model = model
        self.channels = channels

    @property
    def order(self) -> int:
        return max(c.order for c in self.channels)

    @property
    def dt(self) -> float:
        return self.channels[0].dt

    @property
    def decimation(self) -> int:
        return self.channels[0].decimation

    @property
    def n_samples(self) -> int:
        return self.channels[0].n_samples

    @property
    def n_samples_raw(self) -> int:
        return self.channels[0].n_samples_raw

    @property
    def preprocessing(self) -> list[str]:
        notes = []
        for c in self.channels:
            notes.extend(n for n in c.preprocessing if n not in notes)
        return notes

    @property
    def fit_(self) -> _Fit:
        """Least-squares fit at the chosen order of the first channel."""
        c = self.channels[0]
        return c.fits[c.order]

    @property
    def ar(self) -> np.ndarray:
        return self.fit_.ar

    @property
    def sigma2(self) -> float:
        return self.fit_.sigma2

    @cached_property
    def poles(self) -> np.ndarray:
        c = self.channels[0]
        return c.poles(c.order)

    @cached_property
    def modes(self) -> list[Mode]:
        """Stable modes sorted by frequency; with several axes, modes within freq_tol are merged."""
        if len(self.channels) == 1:
            return list(self.channels[0].modes)
        pool = sorted((m for c in self.channels for m in c.modes), key=lambda m: m.frequency)
        groups: list[list[Mode]] = []
        for m in pool:
            if groups and abs(m.frequency - groups[-1][0].frequency) <= 2 * self.model.freq_tol * m.frequency:
                groups[-1].append(m)
            else:
                groups.append([m])
        return [Mode(float(np.mean([m.frequency for m in g])), float(np.mean([m.damping_ratio for m in g])),
                     g[0].pole, min(m.stable_orders for m in g), tuple(a for m in g for a in m.axes))
                for g in groups]

    def to_dict(self) -> dict:
        return {"modes": [m.to_dict() for m in self.modes],
                "structure": self.model.structure, "order": int(self.order), "criterion": self.model.criterion,
                "dt": self.dt, "decimation": int(self.decimation), "n_samples": int(self.n_samples),
                "n_samples_raw": int(self.n_samples_raw), "preprocessing": self.preprocessing,
                "rejected": [{"frequency": m.frequency, "damping_ratio": m.damping_ratio,
                              "stable_orders": m.stable_orders} for c in self.channels for m in c.rejected]}

    def summary(self) -> str:
        """Table of modes and the preprocessing, as a string."""
        m = self.model
        lines = [f"Modal identification: {m.structure.upper()} model, order {self.order} by {m.criterion.upper()}"
                 f" (scanned 2..{max(max(c.fits) for c in self.channels)})",
                 f"samples: {self.n_samples_raw} -> {self.n_samples} (decimation {self.decimation}), "
                 f"dt = {self.dt:.6g} s",
                 "preprocessing:"]
        lines += [f"  - {n}" for n in self.preprocessing]
        lines.append(f"{'mode':>4} {'omega [rad/s]':>14} {'f [Hz]':>10} {'zeta':>9} {'stable':>7}")
        for i, mode in enumerate(self.modes, 1):
            lines.append(f"{i:>4} {mode.frequency:14.5g} {mode.frequency_hz:10.5g} "
                         f"{mode.damping_ratio:9.4f} {mode.stable_orders:>7d}")
        if not self.modes:
            lines.append("  (no mode stable across orders)")
        rej = [r for c in self.channels for r in c.rejected]
        if rej:
            lines.append(f"rejected (not stable over {m.min_stable} orders): " +
                         ", ".join(f"{r.frequency:.4g} rad/s zeta {r.damping_ratio:.3f}" for r in rej))
        return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# records (Samples blocks, recordings)
# ---------------------------------------------------------------------------------------------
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

    def identify(self, *, use_input: bool | None = None, **options) -> "ModalResults":
        """Modal identification of the record: the input is the excitation (socket or base
        displacement) when it moves and ``use_input`` is not False; otherwise the fit is output-only.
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
        return results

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


def identify_record(record, *, use_input: bool | None = None, **options) -> "ModalResults":
    """Modal identification of anything with ``t``, ``ball_position`` and ``excitation`` fields, or of
    its pieces (see :class:`RecordSurvey`, which this is: survey, then ``identify``)."""
    return RecordSurvey(record).identify(use_input=use_input, **options)


# ---------------------------------------------------------------------------------------------
# when nothing is found: why, and what to do
# ---------------------------------------------------------------------------------------------
NARROW_BAND = 0.8          # share of the power within +-10 % of the peak frequency
SHORT_RECORD = 5000        # samples after decimation (on the default scene with ARMA input, 1 s and
                           # 3 s at 1 kHz found no stable mode, 10 s did)
FEW_CONTACTS = 20


def band_concentration(f: np.ndarray, p: np.ndarray) -> tuple[float, float]:
    """(share of the power of the Welch PSD p(f) within +-10 % of its peak frequency, the power centroid
    of that band [rad/s], finer than the Welch bins)."""
    if p.size < 3 or not np.any(p[1:] > 0):
        return 0.0, float("nan")
    k = int(np.argmax(p[1:]) + 1)
    near = np.abs(f - f[k]) <= 0.1 * f[k]
    centre = float(np.sum(f[near] * p[near]) / np.sum(p[near]))     # power centroid of the peak
    return float(p[near].sum() / p[1:].sum()), 2 * np.pi * centre


def why_no_modes(results: ModalResults | None, *, input_series=None, dt: float | None = None,
                 duration: float | None = None, contacts: int | None = None,
                 contact_fraction: float | None = None, parameters: dict | None = None) -> list[str]:
    """Likely reasons (each with what to do) that no mode stabilised; never empty.

    Checks, in order: a narrow-band input (or, output-only, a narrow-band response), a short record,
    too few contacts (or permanent contact), and otherwise the candidates that moved with the order.
    """
    p = parameters or {}
    out = []
    ch = results.channels[0] if results is not None else None
    spectrum, what = None, ""
    if ch is not None and ch.input_spectrum is not None:
        spectrum, what = ch.input_spectrum, "input: the excitation"
    elif input_series is not None and dt:
        spectrum, what = welch_psd(input_series, dt), "input: the excitation"
    elif ch is not None:
        spectrum, what = ch.output_spectrum, "response (output only): the ball displacement"
    if spectrum is not None:
        share, w = band_concentration(*spectrum)
        if share >= NARROW_BAND:
            src = p.get("excitation.source")
            source = f" (excitation.source: {src})" if src else ""
            out.append(f"narrow-band {what}{source} has {share:.0%} of its power within +-10 % of "
                       f"{w:.4g} rad/s. A sine-driven response is periodic: the fitted poles sit at the "
                       "forcing frequency and its harmonics and move with the order, so no natural "
                       "frequency stands out. Do: excite broadband (--set excitation.source=arma when "
                       "simulating, or an ARMA/noise input on the node's excitation topic), or analyse "
                       "a free decay (excitation.source: none with ball.initial_velocity).")
    if results is not None and results.n_samples < SHORT_RECORD:
        span = f"{duration:.3g} s, " if duration else ""
        out.append(f"short record: {span}{results.n_samples} samples after decimation (the order scan "
                   f"rarely stabilises below about {SHORT_RECORD}). Do: record longer (e.g. --duration 10) "
                   "or analyse a longer window.")
    if contacts is not None:
        ks, m = p.get("ball.link_stiffness"), p.get("ball.mass")
        link = f" (sqrt(Ks/m) = {np.sqrt(ks / m):.4g} rad/s)" if ks and m else ""
        if contacts < FEW_CONTACTS and (contact_fraction is None or contact_fraction < 0.9):
            out.append(f"few contacts: {contacts} in the record. The joint's contact dynamics are hardly "
                       f"excited; without contacts the ball is a linear oscillator on its link{link}. Do: "
                       "a larger excitation amplitude or a smaller clearance.")
        elif contact_fraction is not None and contact_fraction >= 0.9:
            out.append(f"permanent contact: in contact {contact_fraction:.0%} of the time; ball and socket "
                       "move together, the response follows the input.")
    elif parameters is None:
        out.append("contacts unknown: the file carries no joint.clearance (a CSV); pass --params FILE "
                   "to count them.")
    if not out and results is not None:
        rej = [r for c in results.channels for r in c.rejected]
        near = ", ".join(f"{r.frequency:.4g} rad/s ({r.stable_orders} orders)" for r in rej[:4]) or "none"
        out.append(f"the candidate poles moved with the model order (candidates: {near}; "
                   f"{results.model.min_stable} consecutive orders needed). Do: a larger --max-order, "
                   "another --structure (arma, arx), or a longer record.")
    return out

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
The residuals are FIR filters of the series. Memory is a few copies of the series whatever the record
length (``tools/bench_analyze.py`` times the whole command on a recording). Why by hand: statsmodels
has no transfer-function ARMAX (its ARIMA/SARIMAX ``exog`` is regression with ARMA errors), and its
``ARDL`` and ``hannan_rissanen`` were slower on the order scan when this was written (3-7x, by a
comparison not kept); statsmodels is the tests' oracle, not a runtime dependency.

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

import numpy as np
from scipy import signal

from ..core.arma import characteristic_roots

__all__ = ["Mode", "ModalModel", "ModalResults", "poles_to_modes", "eq29"]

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
def _as_2d(name: str, x) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[1] not in (1, 2, 3):
        raise ValueError(f"{name} must have shape (N,) or (N, 1..3), got {np.shape(x)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite samples")
    return arr


def principal_direction(x: np.ndarray) -> np.ndarray:
    """Unit vector of the largest motion of the centred series x (N, d); sign: largest entry > 0."""
    mean = x.mean(axis=0)
    r = np.zeros((0, x.shape[1]))
    with one_blas_thread():                  # SVD of the R of the centred x (same right singular vectors)
        for a in range(0, x.shape[0], ROW_BLOCK):
            r = np.linalg.qr(np.vstack([r, x[a:a + ROW_BLOCK] - mean]), mode="r")
        _, _, vt = np.linalg.svd(r)
    v = vt[0]
    return v if v[np.argmax(np.abs(v))] >= 0 else -v


def motion_band(y: np.ndarray, dt: float, band_db: float) -> float:
    """Highest frequency [Hz] at which the Welch PSD of y stands out.

    Standing out: within ``band_db`` of the peak and more than 10 dB above the noise floor (the
    median PSD of the upper half of the frequency range).
    """
    nper = int(min(y.size, 4096))
    f, p = signal.welch(y, fs=1.0 / dt, nperseg=nper)
    if not np.any(p > 0):
        return 0.0
    floor = float(np.median(p[p.size // 2:]))
    above = np.nonzero(p >= max(p.max() * 10.0 ** (-band_db / 10.0), 10.0 * floor))[0]
    return float(f[above[-1]]) if above.size else float(f[-1])   # flat spectrum: the whole band


def welch_psd(y: np.ndarray, dt: float, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (f [Hz], PSD [units^2/Hz]) of the centred series; segments of ``nperseg``
    samples (default: an eighth of the record, 64..4096), Hann window, 50 % overlap."""
    y = np.asarray(y, dtype=float)
    n = nperseg or int(np.clip(y.size // 8, 64, 4096))
    return signal.welch(y - y.mean(), fs=1.0 / dt, nperseg=int(min(n, y.size)))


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


def _stages(q: int) -> list[int]:
    stages, rest = [], smooth_factor(q)
    while rest > 1:
        s = next(s for s in range(min(rest, 10), 1, -1) if rest % s == 0)
        stages.append(s)
        rest //= s
    return stages


def decimate_pair(y: np.ndarray, u: np.ndarray | None, q: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Zero-phase low-pass + keep every q-th sample, in stages of at most 10 (same filter on both)."""
    for s in _stages(q):
        y = signal.decimate(y, s, ftype="iir", zero_phase=True)
        if u is not None:
            u = signal.decimate(u, s, ftype="iir", zero_phase=True)
    return y, u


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
    series: tuple = (None, None, None, 0)    # (y, u, e, start) the fit was made on (shared, not copied)

    @property
    def k(self) -> int:
        return self.na + self.nb + self.nc

    @property
    def resid(self) -> np.ndarray:
        """y[start:] minus its one-step prediction (computed on demand by FIR filtering)."""
        y, u, e, start = self.series
        return _residual(y, u, e, self.ar, self.b, self.c, start)


def _residual(y, u, e, ar, b, c, start) -> np.ndarray:
    """y_t - sum_i ar_i y_{t-i} - sum_j b_j u_{t-j} - sum_k c_k e_{t-k}, for t >= start (no matrix:
    each sum is an FIR filter of its series, exact for t >= the longest lag <= start)."""
    pred = signal.lfilter(np.r_[0.0, ar], [1.0], y)
    if u is not None and b.size:
        pred += signal.lfilter(b, [1.0], u)
    if e is not None and c.size:
        pred += signal.lfilter(np.r_[0.0, c], [1.0], e)
    return y[start:] - pred[start:]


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


def _triangular_factor(y, u, e, cols, start) -> np.ndarray:
    """R of the QR factorisation of [X | y[start:]], X the lagged regressors ``cols`` for t >= start.

    Tall-skinny QR by blocks of ``ROW_BLOCK`` rows (R of [R_prev; next rows]): Householder-stable like a
    least-squares solver on the whole matrix, which is never formed (memory: one block)."""
    series = (y, u, e)
    n, k = y.size, len(cols) + 1
    r = np.zeros((0, k))
    for a in range(start, n, ROW_BLOCK):
        b = min(a + ROW_BLOCK, n)
        block = np.empty((r.shape[0] + b - a, k))
        block[:r.shape[0]] = r
        rows = block[r.shape[0]:]
        for j, (s, lag) in enumerate(cols):
            rows[:, j] = series[s][a - lag: b - lag]
        rows[:, -1] = y[a:b]
        r = np.linalg.qr(block, mode="r")
    if r.shape[0] < k:                                   # fewer rows than columns
        r = np.vstack([r, np.zeros((k - r.shape[0], k))])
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


def _unpack(theta, cols, y, u, e, start, nobs, rss) -> _Fit:
    parts = {0: [], 1: [], 2: []}
    for (s, lag), value in zip(cols, theta):
        parts[s].append((lag, value))
    ar, b, c = (np.array([v for _, v in sorted(parts[s])]) for s in (0, 1, 2))
    return _Fit(ar.size, b.size, c.size, ar, b, c, rss / nobs, nobs, (y, u, e, start))


def _ls_fit(y, u, e, na, nb, nc, start) -> _Fit:
    """One least-squares fit (no order scan): na lags of y, nb of u (from lag 0), nc of e."""
    return _ls_scan(y, u, e, [(na, nb if u is not None else 0, nc if e is not None else 0)], start)[0]


def _ls_scan(y, u, e, orders, start) -> list[_Fit]:
    """Least-squares fits at several orders (na, nb, nc) on the same samples t >= start, from one
    factorisation: the columns of each order must be a prefix of those of the largest (an order scan
    with nb, nc tied to na is; see ``_columns``)."""
    big = max(orders, key=lambda o: len(_columns(*o)))
    cols = _columns(*big)
    with one_blas_thread():
        r = _triangular_factor(y, u, e, cols, start)
    nobs = y.size - start
    fits = []
    for o in orders:
        own = _columns(*o)
        if own != cols[:len(own)]:
            raise ValueError(f"order {o} is not nested in {big}")
        theta, rss = _solve_prefix(r, len(own), nobs)
        fits.append(_unpack(theta, own, y, u, e, start, nobs, rss))
    return fits


def _innovations(y, u, order) -> np.ndarray:
    """Residuals of a long ARX/AR (Hannan-Rissanen stage 1), zero for the first ``order`` samples."""
    fit = _ls_fit(y, u, None, order, order + 1 if u is not None else 0, 0, order)
    e = np.zeros_like(y)
    e[order:] = fit.resid
    return e


# ---------------------------------------------------------------------------------------------
# model and results
# ---------------------------------------------------------------------------------------------
class ModalModel:
    """Specification of a modal identification (statsmodels style: all options here, ``fit()`` runs).

    Parameters
    ----------
    output : (N,) or (N, 3) ball displacement X_t [m].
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
    """

    def __init__(self, output, input=None, dt: float = 1.0, *, structure: str = "auto",
                 axis: str = "principal", max_order: int = 16, criterion: str = "bic",
                 decimate: str | int = "auto", max_frequency: float | None = None,
                 band_db: float = 40.0, min_stable: int = 3, freq_tol: float = 0.01,
                 damping_tol: float = 0.2, max_damping: float = 0.5):
        self.output = _as_2d("output", output)
        self.input = None if input is None else _as_2d("input", input)
        if self.input is not None and self.input.shape[0] != self.output.shape[0]:
            raise ValueError(f"input has {self.input.shape[0]} samples but output has {self.output.shape[0]}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive sample interval [s], got {dt}")
        self.dt = float(dt)
        if structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {structure!r}")
        if structure == "auto":
            structure = "armax" if self.input is not None else "arma"
        if structure in ("arx", "armax") and self.input is None:
            raise ValueError(f"structure {structure!r} needs an input series; use 'arma' or 'ar' for "
                             "output-only data")
        if structure in ("ar", "arma"):
            self.input = None                       # output-only asked for: the input plays no part
        self.structure = structure
        if axis not in ("principal", "all", *AXES):
            raise ValueError(f"axis must be 'principal', 'all', 'x', 'y' or 'z', got {axis!r}")
        if axis in AXES and AXES[axis] >= self.output.shape[1]:
            raise ValueError(f"axis {axis!r} not in an output with {self.output.shape[1]} component(s)")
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

    # ---------------------------------------------------------------------------------------
    def _channels(self) -> list[tuple[str, np.ndarray, np.ndarray | None, list[str]]]:
        """(label, output series, input series, notes) for each fitted projection."""
        y3, u3 = self.output, self.input
        notes: list[str] = []
        if y3.shape[1] == 1:
            return [("x", y3[:, 0], None if u3 is None else u3[:, 0], notes)]
        if self.axis in AXES:
            i = AXES[self.axis]
            return [(self.axis, y3[:, i], None if u3 is None else u3[:, i], [f"axis {self.axis} taken"])]
        if self.axis == "principal":
            v = principal_direction(y3)
            notes.append("projected onto the principal direction of the output motion "
                         f"({', '.join(f'{c:+.3f}' for c in v)})")
            return [("principal", y3 @ v, None if u3 is None else u3 @ v, notes)]
        std = y3.std(axis=0)
        ustd = None if u3 is None else u3.std(axis=0)
        out = []
        for name, i in AXES.items():
            if i >= y3.shape[1]:
                continue
            if std[i] < 0.05 * std.max() or (ustd is not None and ustd[i] == 0.0):
                notes.append(f"axis {name} skipped (output below 5 % of the largest axis or no input)")
                continue
            out.append((name, y3[:, i], None if u3 is None else u3[:, i], [f"axis {name} fitted"]))
        return [(name, y, u, notes + own) for name, y, u, own in out]

    def _decimation(self, y: np.ndarray) -> tuple[int, float, str]:
        fs = 1.0 / self.dt
        if self.decimate != "auto":
            q = smooth_factor(self.decimate)
            return q, (fs / q) / 4.0, f"decimation factor {q} requested"
        if self.max_frequency is not None:
            band, why = self.max_frequency, f"band of interest up to {self.max_frequency:.4g} Hz requested"
        else:
            band = motion_band(y, self.dt, self.band_db)
            why = (f"output PSD above {band:.4g} Hz is more than {self.band_db:g} dB below its peak "
                   "or less than 10 dB above the noise floor")
        q = int(np.floor(fs / (4.0 * band))) if band > 0 else 1
        keep = 40 * self.max_order          # short records: keep enough samples for the order scan
        if q > 1 and y.size // q < keep:
            q = max(1, y.size // keep)
            why += f"; limited to keep at least {keep} samples"
        return smooth_factor(q), band, why

    def fit(self) -> "ModalResults":
        """Scan orders 2..max_order, choose by the criterion, keep modes stable across orders."""
        per_channel = []
        channels = self._channels()
        if not channels:
            raise ValueError("no axis to fit: every output axis is still or has no input")
        # one decimation for every channel (the smallest factor: the widest motion band), so that the
        # results' dt, decimation and poles hold for all of them
        q, band, why = min((self._decimation(y - y.mean()) for _, y, _, _ in channels), key=lambda d: d[0])
        if len(channels) > 1:
            why += " (the widest band of the fitted axes)"
        with one_blas_thread():
            for label, y, u, notes in channels:
                per_channel.append(self._fit_channel(label, y, u, list(notes), q, band, why))
        return ModalResults(self, per_channel)

    def _fit_channel(self, label, y, u, notes, q, band, why) -> "ChannelFit":
        n_raw = y.size
        y = y - y.mean()
        if u is not None:
            u = u - u.mean()
            if not np.any(u):
                raise ValueError("input series is constant: nothing to identify a transfer function "
                                 "from (use output-only identification)")
        if not np.any(y):
            raise ValueError(f"output ({label}) has no motion: every sample is equal")
        notes.append("mean removed")
        if q > 1:
            if n_raw // q < 64:
                raise ValueError(f"too few samples: {n_raw} samples decimated by {q} leave {n_raw // q}")
            y, u = decimate_pair(y, u, q)
            notes.append(f"low-pass (zero-phase Chebyshev I order 8 at {0.4 / (q * self.dt):.4g} Hz) and "
                         f"decimated by {q}: {why}")
        else:
            notes.append(f"not decimated ({why})" if self.decimate == "auto" else "not decimated")
        dt = self.dt * q
        band_edge = min(0.8 * 0.5 / dt, 1.6 * band if self.decimate == "auto" else np.inf)
        n = y.size
        uses_u = self.structure in ("arx", "armax")
        uses_c = self.structure in ("armax", "arma")
        long_order = min(max(2 * self.max_order, 20), max(n // 15, 4))   # Hannan-Rissanen stage 1
        per_order_params = (2 if uses_u else 1) + (1 if uses_c else 0)
        # at least ~8 samples per estimated parameter at the largest order
        max_order = min(self.max_order, (n // 8 - long_order) // per_order_params if uses_c
                        else n // (8 * per_order_params))
        if max_order < 2:
            raise ValueError(f"too few samples: {n} samples (after decimation by {q}) cannot support "
                             f"even order 2 of a {self.structure} model (need about {10 * (3 + long_order)})")
        if max_order < self.max_order:
            notes.append(f"max_order lowered to {max_order} for {n} samples")
        uu = u if uses_u else None
        e = _innovations(y, uu, long_order) if uses_c else None
        start = (long_order if uses_c else 0) + max_order   # same samples for every order (fair IC)
        orders = [(na, na if uses_u else 0, (na - 1) if uses_c else 0) for na in range(2, max_order + 1)]
        fits = {f.na: f for f in _ls_scan(y, uu, e, orders, start)}
        return ChannelFit(label, notes, q, dt, n_raw, n, band_edge, fits, self, y, u)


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
    output: np.ndarray | None = None  # the fitted output series (centred, decimated) [m]
    input: np.ndarray | None = None   # the fitted input series, None for output-only fits [m]

    def spectrum(self, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Welch PSD of the fitted output: (f [Hz], PSD [m^2/Hz]), one-sided, Hann, 50 % overlap."""
        return welch_psd(self.output, self.dt, nperseg)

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
        if fit.nb and self.input is not None:
            # b_j multiplies F_{t-j}, j = 0..nb-1: B(z) = b_0 + b_1 z^-1 + ...
            _, g = signal.freqz(fit.b, a, worN=w)
            fu, pu = welch_psd(self.input, self.dt)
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
def uniform_series(t, *series, rtol: float = 0.01):
    """Sample interval of t and the series on a uniform grid (linear resampling if t jitters).

    Returns ``(dt, [series...], note)``; note is None when t was already uniform within rtol.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 3:
        raise ValueError(f"too few samples: {t.size} time stamps")
    steps = np.diff(t)
    if np.any(steps <= 0):
        raise ValueError("time stamps are not strictly increasing")
    dt = float(np.median(steps))
    if np.max(np.abs(steps - dt)) <= rtol * dt:
        return dt, [None if s is None else np.asarray(s, dtype=float) for s in series], None
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
    out = []
    for s in series:
        if s is None:
            out.append(None)
            continue
        s = np.asarray(s, dtype=float).reshape(t.size, -1)
        out.append(np.column_stack([np.interp(grid, t, s[:, k]) for k in range(s.shape[1])]))
    return dt, out, f"resampled linearly to a uniform {dt:.6g} s grid (time stamps jitter by " \
                    f"up to {np.max(np.abs(steps - dt)) / dt:.1%})"


def identify_record(record, *, use_input: bool | None = None, **options) -> ModalResults:
    """Modal identification of anything with ``t``, ``ball_position`` and ``excitation`` fields.

    ``record`` is a :class:`~spherical_joint_sim.core.samples.Samples` block or a recording's
    ``RecordedRun``. The input is the excitation (socket or base displacement) when it moves and
    ``use_input`` is not False; otherwise the fit is output-only. ``options`` go to :class:`ModalModel`.
    """
    t = np.asarray(record.t, dtype=float)
    y = np.asarray(record.ball_position, dtype=float)
    exc = getattr(record, "excitation", None)
    notes = []
    if exc is not None:
        exc = np.asarray(exc, dtype=float)
        finite = np.all(np.isfinite(exc), axis=1)
        if finite.any() and not finite.all():
            first, last = np.nonzero(finite)[0][[0, -1]]
            if finite[first:last + 1].all():     # missing only at the ends: trim to the input
                t, y, exc = t[first:last + 1], y[first:last + 1], exc[first:last + 1]
                notes.append(f"trimmed to the {last + 1 - first} samples that have an excitation value")
            else:
                exc = None
                notes.append("excitation series has gaps: not used as input")
        elif not finite.any():
            exc = None
    moving = exc is not None and exc.size and np.ptp(exc, axis=0).max() > 0
    if use_input and not moving:
        raise ValueError("the record has no moving excitation series to use as input")
    take_input = bool(moving) if use_input is None else bool(use_input)
    dt, (y, u), note = uniform_series(t, y, exc if take_input else None)
    model = ModalModel(y, u, dt, **options)
    results = model.fit()
    if note:
        for c in results.channels:
            c.preprocessing.insert(0, note)
    if not take_input:
        notes.append("output only (no moving excitation series used as input)")
    for c in results.channels:
        c.preprocessing[:0] = notes
    return results


# ---------------------------------------------------------------------------------------------
# when nothing is found: why, and what to do
# ---------------------------------------------------------------------------------------------
NARROW_BAND = 0.8          # share of the power within +-10 % of the peak frequency
SHORT_RECORD = 5000        # samples after decimation (on the default scene with ARMA input, 1 s and
                           # 3 s at 1 kHz found no stable mode, 10 s did)
FEW_CONTACTS = 20


def band_concentration(y: np.ndarray, dt: float) -> tuple[float, float]:
    """(share of the Welch power within +-10 % of the peak frequency, the power centroid of that band
    [rad/s], finer than the Welch bins)."""
    f, p = welch_psd(y, dt)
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
    series, what = (None, "")
    if ch is not None and ch.input is not None:
        series, what, sdt = ch.input, "input: the excitation", ch.dt
    elif input_series is not None and dt:
        series, what, sdt = np.asarray(input_series, dtype=float), "input: the excitation", dt
    elif ch is not None:
        series, what, sdt = ch.output, "response (output only): the ball displacement", ch.dt
    if series is not None and np.ptp(series) > 0:
        share, w = band_concentration(series, sdt)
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

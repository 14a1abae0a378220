"""Least squares for eq. 27a: every order of the scan from one blocked QR factorisation.

Estimation is by linear least squares (ARX, as statsmodels' ``ARDL``); the MA part is estimated by the
two-stage Hannan-Rissanen method (a long ARX/AR gives innovation estimates that enter as regressors;
``model`` runs the two stages). The whole order scan comes from one factorisation: every order is
fitted on the same samples and its regressors, ordered y_{t-1}, u_t, y_{t-2}, u_{t-1}, e_{t-1}, ...,
are the first columns of the largest order's, so one QR of [X | y] (built and reduced ``ROW_BLOCK``
rows at a time, never formed whole) gives each order's least-squares solution and residual sum of
squares from its leading block of R; the solution is lstsq's (the same minimum-norm truncation when X
is rank deficient, as under a sine input). The residuals are FIR filters of the series. The scan runs
BLAS/LAPACK on one thread (``one_blas_thread``).

Why by hand: statsmodels has no transfer-function ARMAX (its ARIMA/SARIMAX ``exog`` is regression with
ARMA errors), and its ``ARDL`` and ``hannan_rissanen`` were slower on the order scan when this was
written (3-7x, by a comparison not kept, not rerun); statsmodels is the tests' oracle, not a runtime
dependency.
"""
from __future__ import annotations

import contextlib
import ctypes
import functools
import os
from dataclasses import dataclass

import numpy as np
from scipy import signal


ROW_BLOCK = 4096            # rows of the regressor built at a time: memory is independent of the record
                            # (4096 x 66 columns x 8 B = 2.2 MB; 4096 was the fastest of 1024..32768 on
                            # one thread, timed once, not rerun)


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
    cores are busy they made the scan 5-50x slower than one thread (measured once on a shared 2-core
    box, not rerun)."""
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

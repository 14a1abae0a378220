"""The modal model (paper eq. 27-29): ``ModalModel``, its passes over the series, its results.

``ModalModel`` fits eq. 27a in the structure asked for, over a scan of orders (``least_squares``), and
turns the chosen order's AR roots into modes (eq. 28-29, ``modes``); ``ChannelFit`` holds one
projection's scan, ``ModalResults`` the modes of all.

Why not a low-order pure AR: a displacement sampled under white forcing is ARMA(2n, 2n-1), and an
AR(2n) fitted to it biases the damping by tens of percent. We therefore fit ARMA/ARMAX models, scan
the order, choose it by an information criterion, and keep only poles that *stabilise* across
neighbouring orders (same frequency within ``freq_tol`` and damping within ``damping_tol`` at
``min_stable`` consecutive orders); spurious poles of noise and of the low-pass filter move with the
order and are dropped.

Preprocessing (reported in ``ModalResults.preprocessing``):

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

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import signal

from ...core.arma import characteristic_roots
from ..streaming import Decimator, Welch, decimated_length
from .least_squares import _Fit, _OrderScan, _Residuals, one_blas_thread
from .modes import Mode, poles_to_modes
from .series import Series, SeriesStats, band_edge, principal_direction, smooth_factor, welch_nperseg


AXES = {"x": 0, "y": 1, "z": 2}
STRUCTURES = ("auto", "arx", "armax", "ar", "arma")
CRITERIA = ("bic", "aic", "hqic")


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

    def _match(self, w, z, na) -> tuple[float, float] | None:
        """The pole of order na nearest in frequency to (w, z) within the tolerances, or None."""
        m = self.model
        near = [(abs(w2 - w), w2, z2) for w2, z2 in self.stabilisation.get(na, [])
                if abs(w2 - w) <= m.freq_tol * w and abs(z2 - z) <= m.damping_tol * z]
        return min(near)[1:] if near else None

    def _matches(self, w, z, na) -> bool:
        return self._match(w, z, na) is not None

    def run_poles(self, w, z, na) -> list[tuple[float, float]]:
        """(omega, zeta) of the matching pole at each of the consecutive orders around na (inclusive)
        that have one, in order: the stabilisation run of the pole (w, z) of order na."""
        below, above = [], []
        k = na - 1
        while k in self.fits and (hit := self._match(w, z, k)) is not None:
            below.append(hit)
            k -= 1
        k = na + 1
        while k in self.fits and (hit := self._match(w, z, k)) is not None:
            above.append(hit)
            k += 1
        return below[::-1] + [(w, z)] + above

    def run_length(self, w, z, na) -> int:
        """Consecutive orders around na (inclusive) that have a matching pole."""
        return len(self.run_poles(w, z, na))

    @cached_property
    def modes(self) -> list[Mode]:
        """Poles of the chosen order stable over ``min_stable`` consecutive orders, each with the scatter
        (sample standard deviation) of its frequency and damping ratio over those orders."""
        out = []
        for w, z, lam in self.candidates(self.order):
            run = np.array(self.run_poles(w, z, self.order))
            if len(run) >= self.model.min_stable:
                w_std, z_std = run.std(axis=0, ddof=1)
                out.append(Mode(w, z, lam, len(run), (self.label,), float(w_std), float(z_std)))
        return out

    @cached_property
    def rejected(self) -> list[Mode]:
        """Underdamped poles at the chosen order that failed the stabilisation check."""
        kept = {m.pole for m in self.modes}
        return [Mode(w, z, lam, self.run_length(w, z, self.order), (self.label,))
                for w, z, lam in self.candidates(self.order) if lam not in kept]


class _Forwarded:
    """A read-only attribute that is the attribute of the same name of ``of(obj)``."""

    def __init__(self, of):
        self.of = of

    def __set_name__(self, owner, name):
        self.name = name

    def __get__(self, obj, owner=None):
        return self if obj is None else getattr(self.of(obj), self.name)

    def __set__(self, obj, value):
        raise AttributeError(f"{self.name} is read-only")


class ModalResults:
    """Result of :meth:`ModalModel.fit`: modes, chosen order, preprocessing, per-order statistics.

    ``forcing`` (a :class:`~.forcing.Forcing`, set by ``with_forcing``): the record was driven
    narrow-band (a sine). Its stable poles are then no natural modes: those on the forcing's lines
    are ``forced``, the others ``response_lines`` (lines of the nonlinear response), and ``modes`` is
    empty."""

    def __init__(self, model: ModalModel, channels: list[ChannelFit], forcing=None):
        self.model = model
        self.channels = channels
        self.forcing = forcing

    def with_forcing(self, forcing) -> "ModalResults":
        """The same fit with the record's forcing known (None: broadband, every stable pole a mode)."""
        return ModalResults(self.model, self.channels, forcing)

    @property
    def order(self) -> int:
        return max(c.order for c in self.channels)

    # the channels share one preprocessing: these are the first channel's (read-only)
    dt = _Forwarded(lambda res: res.channels[0])                   # [s]
    decimation = _Forwarded(lambda res: res.channels[0])
    n_samples = _Forwarded(lambda res: res.channels[0])
    n_samples_raw = _Forwarded(lambda res: res.channels[0])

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

    ar = _Forwarded(lambda res: res.fit_)                          # of the fit at the chosen order
    sigma2 = _Forwarded(lambda res: res.fit_)

    @cached_property
    def poles(self) -> np.ndarray:
        c = self.channels[0]
        return c.poles(c.order)

    @cached_property
    def stable(self) -> list[Mode]:
        """Every pole stable across orders, sorted by frequency; with several axes, those within freq_tol
        are merged (their scatter: the per-axis scatter and the spread between the axes)."""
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
                     g[0].pole, min(m.stable_orders for m in g), tuple(a for m in g for a in m.axes),
                     _pooled_std([m.frequency for m in g], [m.frequency_std for m in g]),
                     _pooled_std([m.damping_ratio for m in g], [m.damping_ratio_std for m in g]))
                for g in groups]

    @cached_property
    def modes(self) -> list[Mode]:
        """The natural modes: the stable poles, none when the record was driven narrow-band."""
        return [] if self.forcing is not None else list(self.stable)

    @cached_property
    def forced(self) -> list[tuple[Mode, object]]:
        """(stable pole, the forcing line it sits on) of a narrow-band driven record."""
        if self.forcing is None:
            return []
        return [(m, line) for m in self.stable if (line := self.forcing.line_of(m.frequency)) is not None]

    @cached_property
    def response_lines(self) -> list[Mode]:
        """Stable poles of a narrow-band driven record on no forcing line (sub-harmonics, combinations
        of the nonlinear response): no natural modes either, the input has no power there."""
        if self.forcing is None:
            return []
        on = {id(m) for m, _ in self.forced}
        return [m for m in self.stable if id(m) not in on]

    def to_dict(self) -> dict:
        doc = {"modes": [m.to_dict() for m in self.modes],
               "structure": self.model.structure, "order": int(self.order), "criterion": self.model.criterion,
               "dt": self.dt, "decimation": int(self.decimation), "n_samples": int(self.n_samples),
               "n_samples_raw": int(self.n_samples_raw), "preprocessing": self.preprocessing,
               "rejected": [{"frequency": m.frequency, "damping_ratio": m.damping_ratio,
                             "stable_orders": m.stable_orders} for c in self.channels for m in c.rejected]}
        doc["excitation"] = None if self.forcing is None else self.forcing.to_dict()
        doc["forced"] = [{**m.to_dict(), "line": line.to_dict()} for m, line in self.forced]
        doc["response_lines"] = [m.to_dict() for m in self.response_lines]
        return doc

    def summary(self) -> str:
        """Table of modes (with their scatter over the stable orders), forced lines and the
        preprocessing, as a string."""
        m = self.model
        lines = [f"Modal identification: {m.structure.upper()} model, order {self.order} by {m.criterion.upper()}"
                 f" (scanned 2..{max(max(c.fits) for c in self.channels)})",
                 f"samples: {self.n_samples_raw} -> {self.n_samples} (decimation {self.decimation}), "
                 f"dt = {self.dt:.6g} s",
                 "preprocessing:"]
        lines += [f"  - {n}" for n in self.preprocessing]
        lines.append(_ROW_HEAD)
        lines += [_row(str(i), mode) for i, mode in enumerate(self.modes, 1)]
        if not self.stable:
            lines.append("  (no mode stable across orders)")
        elif not self.modes:
            lines.append(f"  (no natural mode: {self.forcing.describe()}; a narrow-band drive identifies none)")
        if self.modes:
            lines.append("  +-: scatter (standard deviation) over the stable orders"
                         + (" and the fitted axes" if len(self.channels) > 1 else ""))
        if self.forced:
            lines.append("forced lines (stable poles on the forcing's lines, not natural modes):")
            lines += [_row("-", mode) + f"  {line.describe(self.forcing.frequency)}" for mode, line in self.forced]
        if self.response_lines:
            lines.append("response lines (stable, on no forcing line: the nonlinear response, not natural modes):")
            lines += [_row("-", mode) for mode in self.response_lines]
        rej = [r for c in self.channels for r in c.rejected]
        if rej:
            lines.append(f"rejected (not stable over {m.min_stable} orders): " +
                         ", ".join(f"{r.frequency:.4g} rad/s zeta {r.damping_ratio:.3f}" + self._on_line(r)
                                   for r in rej))
        return "\n".join(lines)

    def _on_line(self, mode: Mode) -> str:
        line = None if self.forcing is None else self.forcing.line_of(mode.frequency)
        return "" if line is None else f" (forcing, harmonic {line.harmonic})"


_ROW_HEAD = (f"{'mode':>4} {'omega [rad/s]':>14} {'+-':>8} {'f [Hz]':>10} {'zeta':>9} {'+-':>7} "
             f"{'stable':>7}")


def _row(label: str, mode: Mode) -> str:
    def pm(x: float, width: int) -> str:
        return f"{x:{width}.2g}" if np.isfinite(x) else f"{'-':>{width}}"
    return (f"{label:>4} {mode.frequency:14.5g} {pm(mode.frequency_std, 8)} {mode.frequency_hz:10.5g} "
            f"{mode.damping_ratio:9.4f} {pm(mode.damping_ratio_std, 7)} {mode.stable_orders:>7d}")


def _pooled_std(means: list[float], stds: list[float]) -> float:
    """Scatter of a quantity found on several axes: the axes' own scatter and the spread of their means."""
    own = [s ** 2 for s in stds if np.isfinite(s)]
    spread = float(np.var(means, ddof=1)) if len(means) > 1 else 0.0
    return float(np.sqrt((np.mean(own) if own else 0.0) + spread)) if own or len(means) > 1 else float("nan")

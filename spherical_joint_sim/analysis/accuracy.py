"""Accuracy: reference solutions, the error measures every benchmark and accuracy test uses, and the
confidence intervals of the project's statistics (:func:`mean_interval`, used by the sweep and the
contact patterns as well).

* **Pointwise error** ``max_k |r_ball(t_k) - r_ref(t_k)| / clearance`` over a short horizon. The cell
  with impacts can be chaotic (a 1e-9 difference grew ~1000x within 50 ms on a stiff scene), so the
  horizon is where the reference itself is trustworthy: the first ``horizon`` seconds on which two
  reference runs at different tight tolerances agree to ``agree`` (1e-9) of the clearance.
* **Long-run statistics** that converge although trajectories do not: RMS and peak contact force,
  contacts per second (onsets seen at the output rate), RMS ball displacement and the response
  spectrum (Welch PSD of the ball displacement along the excitation). Confidence intervals come from
  batch means (the run cut into ``batches`` equal pieces, Student t), and chi-square bands for the PSD.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from ..core.samples import Samples, contact_force, contact_onsets
from ..core.scene import Scene
from ..simulation import simulate

REFERENCE_TOLERANCES = (1e-12, 1e-13)        # solver.rtol of the two reference runs (dop853)
AGREE = 1e-9                                  # of the clearance


def length_scale(scene: Scene) -> float:
    """The clearance, or (clearance 0) the excitation amplitude, or 1 um: errors are relative to it."""
    if scene["joint.clearance"] > 0.0:
        return scene["joint.clearance"]
    return scene["excitation.amplitude"] if scene["excitation.amplitude"] > 0.0 else 1e-6


def reference_scene(scene: Scene, rtol: float = REFERENCE_TOLERANCES[0]) -> Scene:
    """The reference mode: ``dop853`` at a tight tolerance, steps bounded by a tenth of the contact period."""
    w = np.sqrt((scene["joint.contact_stiffness"] + scene["ball.link_stiffness"]) / scene["ball.mass"])
    return scene.with_values({"solver.method": "dop853", "solver.rtol": rtol, "solver.atol": rtol * 1e-3,
                              "solver.max_step": min(1e-4, 0.6 / w) if w > 0 else 1e-4})


def pointwise_error(samples: Samples, ref: Samples, scale: float, horizon: float | None = None) -> float:
    """max |r_ball - r_ref| / scale over the common samples with t <= horizon."""
    n = min(len(samples), len(ref))
    if not np.allclose(samples.t[:n], ref.t[:n], rtol=0, atol=1e-12):
        raise ValueError("pointwise_error: the runs do not share their sample times")
    keep = slice(0, n) if horizon is None else slice(0, int(np.searchsorted(ref.t[:n], horizon * (1 + 1e-12), "right")))
    d = samples.ball_position[keep] - ref.ball_position[keep]
    return float(np.max(np.linalg.norm(d, axis=1)) / scale) if d.size else 0.0


@dataclass(frozen=True)
class Reference:
    """A reference run and the horizon on which it is trusted."""

    samples: Samples
    horizon: float            # [s]: the two reference tolerances agree to ``agree`` of scale up to here
    scale: float              # [m]
    agreement: float          # max difference / scale of the two reference runs over the horizon

    def error(self, samples: Samples) -> float:
        return pointwise_error(samples, self.samples, self.scale, self.horizon)


def reference(scene: Scene, duration: float, max_horizon: float = 0.05, agree: float = AGREE) -> Reference:
    """Two tight-tolerance runs; the horizon is the first time their difference exceeds ``agree``."""
    scale = length_scale(scene)
    a = simulate(reference_scene(scene, REFERENCE_TOLERANCES[0]), min(duration, max_horizon))  # only to
    b = simulate(reference_scene(scene, REFERENCE_TOLERANCES[1]), duration)                  # trust b
    diff = np.linalg.norm(a.ball_position - b.ball_position[:len(a)], axis=1) / scale
    bad = np.nonzero(diff > agree)[0]
    last = (bad[0] - 1) if bad.size else len(diff) - 1
    horizon = float(min(a.t[max(last, 0)], max_horizon))
    within = a.t <= horizon * (1 + 1e-12)
    return Reference(b, horizon, scale, float(diff[within].max()) if within.any() else 0.0)


# ---- long-run statistics ------------------------------------------------------------------------
def onsets(samples: Samples) -> np.ndarray:
    """Indices where contact begins (seen at the output rate; ``samples.contact_onsets``)."""
    return contact_onsets(samples.penetration)


BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0          # fixed: a sweep's table is the same on every executor and every rerun


def mean_interval(values, level: float = 0.95, nonnegative: bool = False) -> tuple[float, float]:
    """Confidence interval (low, high) of the mean of ``values`` (NaN, NaN with fewer than 2 values).

    Default: Student t (``scipy.stats.t.interval`` with the standard error of the mean).
    ``nonnegative``: for a quantity that cannot be negative (a force magnitude, a count, a frequency),
    the bootstrap percentile interval (``scipy.stats.bootstrap``, method 'percentile',
    ``BOOTSTRAP_RESAMPLES`` resamples, seed ``BOOTSTRAP_SEED``), which lies within the range of the
    values and so never below zero. With few values (3-5) it is narrower than the t interval (it
    undercovers); a t interval can extend below zero instead. Equal values give a zero-width interval.
    """
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        return float("nan"), float("nan")
    mean = float(v.mean())
    if np.all(v == v[0]):
        return mean, mean
    if nonnegative:
        res = stats.bootstrap((v,), np.mean, confidence_level=level, n_resamples=BOOTSTRAP_RESAMPLES,
                              method="percentile", random_state=np.random.default_rng(BOOTSTRAP_SEED))
        return float(res.confidence_interval.low), float(res.confidence_interval.high)
    lo, hi = stats.t.interval(level, v.size - 1, loc=mean, scale=stats.sem(v))
    return float(lo), float(hi)


def _batch_ci(values: np.ndarray, level: float) -> tuple[float, float]:
    """(mean, half-width of its Student t interval) of batch means."""
    values = np.asarray(values, dtype=float)
    mean = float(values.mean())
    lo, hi = mean_interval(values, level)
    return mean, (hi - lo) / 2.0 if np.isfinite(hi) else float("nan")


def statistics(samples: Samples, direction=None, skip: float = 0.0, batches: int = 10,
               level: float = 0.95) -> dict:
    """Long-run statistics with confidence half-widths (batch means), after ``skip`` seconds.

    Returns {name: (value, half_width)} for rms_force [N], peak_force [N] (mean of batch maxima),
    contacts_per_second, rms_displacement [m], dominant_frequency [rad/s]; plus 'psd' (w [rad/s],
    PSD [m^2 s/rad], lower, upper band) of the displacement along ``direction``."""
    keep = samples.t >= skip
    t = samples.t[keep]
    if t.size < 4 * batches:
        raise ValueError(f"statistics: {t.size} samples after skip={skip} s are too few for {batches} batches")
    dt = float(np.median(np.diff(t)))
    f = contact_force(samples)[keep]
    pos = samples.ball_position[keep]
    d = np.asarray(direction if direction is not None else [1.0, 0.0, 0.0], dtype=float)
    x = pos @ (d / np.linalg.norm(d))
    on = np.zeros(t.size, dtype=bool)
    idx = onsets(samples)
    idx = idx[samples.t[idx] >= skip] - int(np.argmax(keep))
    on[idx] = True
    parts = np.array_split(np.arange(t.size), batches)
    per = {
        "rms_force": [np.sqrt(np.mean(f[k] ** 2)) for k in parts],
        "peak_force": [f[k].max() for k in parts],
        "contacts_per_second": [on[k].sum() / (k.size * dt) for k in parts],
        "rms_displacement": [np.sqrt(np.mean(x[k] ** 2)) for k in parts],
    }
    out = {name: _batch_ci(v, level) for name, v in per.items()}
    nper = max(16, t.size // batches)
    fr, pxx = signal.welch(x - x.mean(), fs=1.0 / dt, nperseg=min(nper, t.size))
    segs = max(1, 2 * t.size // nper - 1)                    # 50 % overlap
    lo = 2 * segs / stats.chi2.ppf(0.5 + level / 2, 2 * segs)
    hi = 2 * segs / stats.chi2.ppf(0.5 - level / 2, 2 * segs)
    w = 2 * np.pi * fr
    psd = pxx / (2 * np.pi)
    out["psd"] = (w, psd, psd * lo, psd * hi)
    peak = int(np.argmax(psd[1:]) + 1) if psd.size > 1 else 0
    out["dominant_frequency"] = (float(w[peak]), float(w[1] - w[0]) if w.size > 1 else float("nan"))
    return out


def compare_statistics(stat: dict, ref: dict) -> dict:
    """Relative differences |s - s_ref| / |s_ref| of the scalar statistics, and the spectrum's
    relative L2 difference (log-free, over the band where the reference PSD is above 1e-6 of its peak)."""
    out = {}
    for name, value in stat.items():
        if name == "psd":
            continue
        v, r = value[0], ref[name][0]
        out[name] = abs(v - r) / abs(r) if r != 0 else abs(v - r)
    w, p, _, _ = stat["psd"]
    wr, pr, _, _ = ref["psd"]
    if w.shape == wr.shape:
        band = pr > 1e-6 * pr.max()
        out["psd"] = float(np.linalg.norm(p[band] - pr[band]) / np.linalg.norm(pr[band]))
    return out

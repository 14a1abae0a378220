"""Contact patterns of a run (the paper's Figs. 4-5): contacts, time in contact, four frequency components.

The paper (section "Joint Contact Pattern Analysis") names four frequency components of the relative
displacement U = |r2 - r1| of a run:

1. **contact oscillation**, the highest, set by the contact parameters: sqrt(Kc/m). Measured here from
   the contact durations: a contact of a linear spring-dashpot lasts about half a period of
   sqrt((Kc + Ks)/m), so pi / (mean contact duration) estimates it. Only resolved when a contact lasts
   several samples (a note says when it does not).
2. **link oscillation** before contact, sqrt(Ks/m). Measured from the free flight between contacts: the
   least-squares fit a = -w^2 r - c v of the ball's acceleration (central differences) on its position
   and velocity over the out-of-contact samples gives w (needs a fine sample rate).
3. **contact frequency**, the number of contacts per unit time (onsets of U >= delta, eq. 4).
4. **contact asymptote**, the lowest, "primarily determined by the joint friction", absent at small
   clearance and longer when mu falls from 0.1 to 0.06. The figure is not in the reference text; we read
   the dashed line as the stretches where U stays on the clearance line: *sustained contacts*, the
   ball held against the wall (sliding with friction) for much longer than one impact lasts. Measured
   as the contacts longer than ``SUSTAINED`` x the impact duration pi / sqrt((Kc + Ks)/m): their count,
   their mean duration (the asymptote's length) and their share of the time. A first attempt (the
   turning rate of the contact direction) followed the excitation frequency and did not change
   without friction, so it was dropped.

All measures come with 95 % intervals from batch means (the run cut into ``batches`` equal pieces,
bootstrap percentile, which cannot go below zero; :func:`spherical_joint_sim.analysis.accuracy.mean_interval`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .accuracy import mean_interval

__all__ = ["ContactPattern", "contact_pattern", "contact_intervals", "SUSTAINED", "RESOLVED", "ContactSampling",
           "unresolved_contacts"]

SUSTAINED = 5.0       # a contact longer than 5 impact durations is sustained (an 'asymptote')
RESOLVED = 5          # a contact is resolved when it lasts at least this many samples (median)
FREE_FLIGHT = 10      # free-flight samples the link oscillation's fit needs


def impact_duration(parameters: dict | None) -> float:
    """pi / sqrt((Kc + Ks) / m_c) [s]: half a period of the contact spring on the ball (m_c = m; with a
    dynamic socket the reduced mass m m1 / (m + m1)); NaN without the parameters."""
    p = parameters or {}
    try:
        m, kc, ks = (float(p[k]) for k in ("ball.mass", "joint.contact_stiffness", "ball.link_stiffness"))
    except KeyError:
        return math.nan
    if p.get("socket.mode") == "dynamic" and float(p.get("socket.mass", 0.0)) > 0:
        m = m * float(p["socket.mass"]) / (m + float(p["socket.mass"]))
    return math.pi / math.sqrt((kc + ks) / m) if m > 0 and kc + ks > 0 else math.nan


def unresolved_contacts(median_samples: float, rate: float, parameters: dict | None = None) -> str | None:
    """A note when the median contact lasts fewer than ``RESOLVED`` samples at ``rate`` [Hz], naming the
    rate (1, 2, 5 x 10^k Hz) at which the shorter of the measured and the impact duration
    (``impact_duration``) lasts ``RESOLVED`` samples; None when resolved (or no contact)."""
    if not (median_samples > 0) or median_samples >= RESOLVED:
        return None
    shortest = np.nanmin([median_samples / rate, impact_duration(parameters)])
    need = RESOLVED / shortest
    decade = 10.0 ** math.floor(math.log10(need))
    good = next(f * decade for f in (1, 2, 5, 10) if f * decade >= need)
    return (f"contacts last {median_samples:.0f} sample(s) (median) at {rate:.6g} Hz, fewer than {RESOLVED}: "
            "the samples do not resolve a contact (its oscillation, peak force and penetration are "
            f"missed, and slow beats in the plot can be aliasing); --set node.rate={good:.0f} resolves one "
            f"by {RESOLVED} samples or more")


class ContactSampling:
    """Contact lengths in samples, counted block by block (``add``): ``median`` of the finished
    contacts (and the one still open at the end) and ``note``, ``unresolved_contacts``'s."""

    def __init__(self, clearance: float, rate: float, parameters: dict | None = None):
        self.clearance, self.rate, self.parameters = float(clearance), float(rate), parameters
        self._counts = np.zeros(64, dtype=np.int64)     # counts[k]: contacts of k samples (the last bin: more)
        self._open = 0                                   # samples of the contact running at the block's end

    def add(self, ball: np.ndarray, socket: np.ndarray | None) -> None:
        rel = np.asarray(ball) - (0.0 if socket is None else np.asarray(socket))
        inside = np.linalg.norm(rel, axis=1) >= self.clearance
        if not inside.size:
            return
        starts, ends = contact_intervals(inside)
        lengths = ends - starts
        if starts.size and starts[0] == 0:               # continues the contact open at the last block's end
            lengths[0] += self._open
        elif self._open:
            self._count([self._open])
        self._open = int(lengths[-1]) if ends.size and ends[-1] == inside.size else 0
        self._count(lengths[:-1] if self._open else lengths)

    def _count(self, lengths) -> None:
        np.add.at(self._counts, np.minimum(np.asarray(lengths, dtype=np.int64), self._counts.size - 1), 1)

    @property
    def median(self) -> float:
        counts = self._counts.copy()
        if self._open:
            counts[min(self._open, counts.size - 1)] += 1
        total = counts.sum()
        if not total:
            return math.nan
        return float(np.searchsorted(np.cumsum(counts), (total + 1) / 2.0))

    @property
    def note(self) -> str | None:
        return unresolved_contacts(self.median, self.rate, self.parameters)


def contact_intervals(inside: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first index, one past the last index) of each run of True samples."""
    inside = np.asarray(inside, dtype=bool)
    edges = np.diff(np.r_[0, inside.astype(np.int8), 0])
    return np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]


@dataclass
class ContactPattern:
    """Measures of one run; (value, low, high) triples are the estimate and its 95 % interval."""

    duration: float                       # [s] analysed
    samples: int
    dt: float                             # [s] sample interval
    clearance: float                      # [m]
    contacts: int
    contacts_per_second: tuple            # (value, low, high) [1/s]
    contact_fraction: tuple               # time in contact / duration
    mean_contact_duration: tuple          # [s]
    contact_oscillation: tuple            # pi / mean contact duration [rad/s]
    link_oscillation: float               # [rad/s] free-flight fit, NaN without free flight
    sustained_threshold: float            # [s] a contact longer than this is sustained
    sustained_contacts: int               # contacts longer than the threshold (the asymptotes)
    sustained_duration: tuple             # [s] mean duration of the sustained contacts
    sustained_fraction: float             # share of the time spent in sustained contacts
    max_penetration: float                # [m]
    theory: dict = field(default_factory=dict)   # sqrt(Kc/m), sqrt((Kc+Ks)/m), sqrt(Ks/m) [rad/s]
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        def clean(v):
            if isinstance(v, tuple):
                return [clean(x) for x in v]
            return None if isinstance(v, float) and not math.isfinite(v) else v
        return {k: clean(v) for k, v in self.__dict__.items()}

    def summary(self) -> str:
        def tri(v, fmt=".4g", unit=""):
            lo = "-" if not np.isfinite(v[1]) else format(v[1], fmt)
            hi = "-" if not np.isfinite(v[2]) else format(v[2], fmt)
            return f"{format(v[0], fmt)}{unit}  [95 %: {lo} .. {hi}]"
        th = self.theory
        lines = [f"contact pattern: {self.duration:.4g} s, {self.samples} samples at {1 / self.dt:.6g} Hz, "
                 f"clearance {self.clearance * 1e3:.4g} mm",
                 f"  contacts                    {self.contacts}",
                 f"  contact frequency           {tri(self.contacts_per_second, '.4g', ' 1/s')}",
                 f"  time in contact             {tri(self.contact_fraction, '.3f')}",
                 f"  mean contact duration       {tri(tuple(1e3 * x for x in self.mean_contact_duration), '.3g', ' ms')}",
                 f"  max penetration             {self.max_penetration * 1e6:.4g} um",
                 "frequency components [rad/s]:       measured                      theory"]
        lines.append(f"  1 contact oscillation       {tri(self.contact_oscillation, '.4g'):<34} "
                     f"sqrt(Kc/m) = {th.get('sqrt(Kc/m)', float('nan')):.4g}, "
                     f"sqrt((Kc+Ks)/m) = {th.get('sqrt((Kc+Ks)/m)', float('nan')):.4g}")
        link = (f"{self.link_oscillation:.4g}" if np.isfinite(self.link_oscillation)
                else "- (not measured: see the note)")
        lines.append(f"  2 link oscillation          {link:<34} "
                     f"sqrt(Ks/m) = {th.get('sqrt(Ks/m)', float('nan')):.4g}")
        lines.append(f"  3 contact frequency         {2 * np.pi * self.contacts_per_second[0]:<34.4g} "
                     "(2 pi x contacts per second)")
        if self.sustained_contacts:
            rate = 2 * np.pi * self.sustained_contacts / self.duration
            lines.append(f"  4 contact asymptote         {rate:<34.4g} "
                         f"{self.sustained_contacts} sustained contacts (> {self.sustained_threshold * 1e3:.3g} ms), "
                         f"mean {1e3 * self.sustained_duration[0]:.4g} ms, "
                         f"{self.sustained_fraction:.0%} of the time")
        else:
            lines.append(f"  4 contact asymptote         none (no contact lasts over "
                         f"{self.sustained_threshold * 1e3:.3g} ms)")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _batch_stat(values_per_batch, level=0.95) -> tuple:
    v = np.asarray([x for x in values_per_batch if np.isfinite(x)], dtype=float)
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    lo, hi = mean_interval(v, level, nonnegative=True)      # every measure here is >= 0
    return (float(v.mean()), lo, hi)


def contact_pattern(t, ball, socket, clearance, parameters: dict | None = None,
                    batches: int = 10) -> ContactPattern:
    """Measures of a run from its times [s], ball and socket positions (N, 3) [m] and the clearance [m]
    (one, or the one in force at each sample when the run changed it); ``parameters``: flat dotted
    names."""
    t = np.asarray(t, dtype=float)
    ball = np.asarray(ball, dtype=float)
    socket = np.zeros_like(ball) if socket is None else np.asarray(socket, dtype=float)
    if t.size < 4 * batches:
        raise ValueError(f"too few samples: {t.size}, need at least {4 * batches} for {batches} batches")
    p = dict(parameters) if parameters else {}
    dt = float(np.median(np.diff(t)))
    d = ball - socket
    u = np.linalg.norm(d, axis=1)
    pen = u - clearance
    inside = pen >= 0.0
    starts, ends = contact_intervals(inside)      # starts: the contact onsets (eq. 4)
    lengths = (ends - starts) * dt                 # [s] (samples in contact x dt)
    notes = []
    if np.ndim(clearance):
        notes.append(f"the clearance changed during the run ({np.min(clearance) * 1e3:.4g} to "
                     f"{np.max(clearance) * 1e3:.4g} mm): contacts are counted against the one in force")
        clearance = float(np.asarray(clearance)[0])
    parts = np.array_split(np.arange(t.size), batches)
    span = [(k.size * dt) for k in parts]
    begun = [(starts >= k[0]) & (starts <= k[-1]) for k in parts]     # the contacts begun in each batch
    per_rate = [np.count_nonzero(b) / s for b, s in zip(begun, span)]
    per_frac = [inside[k].mean() for k in parts]
    per_len = [lengths[b].mean() if b.any() else math.nan for b in begun]
    mean_len = _batch_stat(per_len)
    osc = tuple(math.pi / x if x and np.isfinite(x) else math.nan
                for x in (mean_len[0], mean_len[2], mean_len[1]))
    unresolved = unresolved_contacts(float(np.median(ends - starts)), 1 / dt, p) if lengths.size else None
    if unresolved:
        notes.append(unresolved)
    m, kc, ks = (float(p[k]) if k in p else math.nan
                 for k in ("ball.mass", "joint.contact_stiffness", "ball.link_stiffness"))
    theory = {}
    if np.isfinite(m) and m > 0:
        theory = {"sqrt(Kc/m)": math.sqrt(kc / m), "sqrt((Kc+Ks)/m)": math.sqrt((kc + ks) / m),
                  "sqrt(Ks/m)": math.sqrt(ks / m)}
    link = _free_flight_frequency(t, ball, inside, dt)
    if not np.isfinite(link):
        notes.append(f"link oscillation not measured: fewer than {FREE_FLIGHT} samples of free flight (each "
                     f"with both neighbours out of contact) at {1 / dt:.6g} Hz, or no oscillation in them")
    impact = (math.pi / theory["sqrt((Kc+Ks)/m)"]) if theory else (
        float(np.median(lengths)) if lengths.size else math.nan)
    threshold = SUSTAINED * max(impact, dt)
    long = lengths > threshold
    sustained = (float(lengths[long].mean()), *mean_interval(lengths[long], 0.95, nonnegative=True)) \
        if long.any() else (math.nan, math.nan, math.nan)
    sfrac = float(lengths[long].sum() / (t.size * dt))
    if not starts.size:
        notes.append("no contact in the run: the clearance is never closed")
    return ContactPattern(float(t[-1] - t[0] + dt), int(t.size), dt, float(clearance), int(starts.size),
                          _batch_stat(per_rate), _batch_stat(per_frac), mean_len, osc, link, threshold,
                          int(np.count_nonzero(long)), sustained, sfrac, float(max(pen.max(), 0.0)),
                          theory, notes)


def _free_flight_frequency(t, ball, inside, dt) -> float:
    """sqrt(w2) of the least-squares fit a = -w2 r - c v over the free-flight samples [rad/s].

    a and v from central differences of the ball position; only samples whose neighbours are out of
    contact too. Between contacts the ball is on its link alone, so this measures the link oscillation
    as the motion shows it (close to sqrt(Ks/m) when sampled finely; biased at coarse sampling)."""
    if ball.shape[0] < 5:
        return math.nan
    free = ~inside
    mid = free[1:-1] & free[:-2] & free[2:]
    if np.count_nonzero(mid) < FREE_FLIGHT:
        return math.nan
    r = ball[1:-1][mid]
    v = ((ball[2:] - ball[:-2]) / (2 * dt))[mid]
    a = ((ball[2:] - 2 * ball[1:-1] + ball[:-2]) / dt ** 2)[mid]
    X = np.column_stack([-r.ravel(), -v.ravel()])
    (w2, _), *_ = np.linalg.lstsq(X, a.ravel(), rcond=None)
    return float(math.sqrt(w2)) if w2 > 0 else math.nan

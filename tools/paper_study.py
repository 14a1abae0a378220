#!/usr/bin/env python3
"""Regenerate the paper study: ``docs/paper_findings.md`` and its figures, from the current code.

    python tools/paper_study.py [--quick] [--workers 2] [--out docs]

One row per statement of the paper on Figs. 4-8: the statement, the configuration run, the measured
numbers with 95 % intervals, and the verdict. Contact patterns (Figs. 4-5) are single harmonic runs
(the paper's Fig. 4 case) sampled at 20 kHz, intervals from batch means within the run; contact
forces and frequencies (Figs. 6-8) are sweeps of seeded ARMA runs (10 per point, as the paper),
intervals bootstrap percentile over the runs. Verdicts: *reproduced* when the stated direction holds
and the intervals of the compared ends do not overlap; *opposite* when the other direction holds that
clearly; *not resolved* when the intervals overlap. ``--quick`` runs 3 runs per point and shorter
records (a smoke test; its numbers are not the page's).
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from spherical_joint_sim.analysis.accuracy import BOOTSTRAP_SEED  # noqa: E402
from spherical_joint_sim.analysis.patterns import contact_pattern  # noqa: E402
from spherical_joint_sim.analysis.plots import draw_contact_pattern  # noqa: E402
from spherical_joint_sim.analysis.sweep import Axis, Sweep, plot_sweep  # noqa: E402
from spherical_joint_sim.core.scene import Scene  # noqa: E402
from spherical_joint_sim.simulation import simulate  # noqa: E402

FIG8_RATE = 8000.0      # [Hz] output rate of the Fig. 8 runs: above sqrt(Kc/m) (Nyquist 25 krad/s) for the
                        # higher modes; the ARMA series stays at 1 kHz (excitation.arma_rate), where its band is
PRINTED = {"model.contact_law": "kelvin_voigt", "model.friction": "paper"}
PRINTED_CONTACT = {"model.contact_law": "kelvin_voigt"}          # eq. 1 as printed, Coulomb friction
PRINTED_FRICTION = {"model.friction": "paper"}                   # eq. 8-12 as printed, clamped contact
PHYSICAL = {}                                        # the file's defaults: kelvin_voigt_clamped, coulomb
# The paper's two stated assumptions: a constant contact damping ratio (zeta 0.025 gives the file's
# Cp = 8 N s/m at Kp 5e5 and m 0.05) and a sine-shaped stiffness over the contact direction (two lobes,
# +-30 %); the paper gives no numbers for either.
PAPER_ASSUMPTIONS = {"joint.contact_damping_ratio": 0.025, "joint.stiffness_variation": 0.3,
                     "joint.stiffness_variation_order": 2}
ROWS: list[dict] = []
FIGURE_NOTES: list[str] = []      # said below the figures: what a figure leaves out


def log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def fmt(v, digits=4) -> str:
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}g}"


def tri(v, digits=4, scale=1.0) -> str:
    """'value [low, high]'"""
    return f"{fmt(v[0] * scale, digits)} [{fmt(v[1] * scale, digits)}, {fmt(v[2] * scale, digits)}]"


def verdict(a: tuple, b: tuple, increases: bool) -> str:
    """Compare the ends a (low setting) and b (high setting) of a stated trend."""
    if not (np.isfinite(a[0]) and np.isfinite(b[0])):
        return "not measured"
    up = b[1] > a[2]
    down = b[2] < a[1]
    if (up and increases) or (down and not increases):
        return "reproduced"
    if up or down:
        return "opposite"
    return "not resolved (intervals overlap)"


def note_failed(res, figure: str, runs: int) -> None:
    """Name the points of a sweep where every run diverged: the figure has no mark there."""
    others = [a.name for a in res.axes[1:]]
    groups: dict[str, list[str]] = {}
    for p in res.points:
        if p.get("failed_runs", 0) >= runs:
            key = ", ".join(f"{n} {p[n]:g}" for n in others)
            groups.setdefault(key, []).append(f"{p['joint.clearance']:.2g}")
    if groups:
        where = "; ".join(f"{', '.join(xs)} m" + (f" ({key})" if key else "") for key, xs in groups.items())
        FIGURE_NOTES.append(f"`{figure}`: every run diverged at clearance {where}: no mark there (the curves "
                            "start or stop short of the axis).")


def row(fig, statement, config, measured, result):
    ROWS.append({"fig": fig, "statement": statement, "config": config, "measured": measured, "result": result})
    log(f"Fig. {fig}: {result}: {measured}")


# ---- Figs. 4-5: contact patterns ------------------------------------------------------------------
def pattern(base: Scene, duration: float, **changes):
    sc = base.with_values(changes)
    s = simulate(sc, duration)
    return contact_pattern(s.t, s.ball_position, s.socket_position, sc["joint.clearance"], sc.to_parameters()), s, sc


def rebound(s, clearance) -> tuple:
    """Mean over the free-flight stretches of the largest gap clearance - U [m] (the oscillation
    amplitude after breaking the contact), with a bootstrap interval."""
    from spherical_joint_sim.analysis.accuracy import mean_interval
    from spherical_joint_sim.analysis.patterns import contact_intervals
    u = np.linalg.norm(s.ball_position - s.socket_position, axis=1)
    starts, ends = contact_intervals(u < clearance)
    gaps = np.array([clearance - u[a:b].min() for a, b in zip(starts, ends) if b - a > 2])
    if gaps.size < 2:
        return (math.nan, math.nan, math.nan)
    return (float(gaps.mean()), *mean_interval(gaps, nonnegative=True))


def contact_patterns(base: Scene, figures: Path, duration: float) -> None:
    cfg = "prescribed socket, harmonic 800 rad/s, 1.5 mm, delta 1 mm, physical laws, node.rate 20 kHz"
    std, s, sc = pattern(base, duration)
    draw_contact_pattern(s.t, s.ball_position, s.socket_position, s.force, sc["joint.clearance"],
                         figures / "fig4.png", "Fig. 4 case: clearance 1 mm, harmonic 800 rad/s, mu 0.1")
    small, s2, sc2 = pattern(base, duration, **{"joint.clearance": 1e-4})
    draw_contact_pattern(s2.t, s2.ball_position, s2.socket_position, s2.force, sc2["joint.clearance"],
                         figures / "fig4_small_clearance.png", "clearance 0.1 mm, harmonic 800 rad/s, mu 0.1")
    th = std.theory
    row("4", "The highest frequency (circle 1) is the contact oscillation, set by sqrt(Kc/m)", cfg,
        f"pi / mean contact duration = {tri(std.contact_oscillation)} rad/s; sqrt(Kc/m) = "
        f"{th['sqrt(Kc/m)']:.4g}, sqrt((Kc+Ks)/m) = {th['sqrt((Kc+Ks)/m)']:.4g} rad/s",
        "partly: it is the highest component, at "
        f"{std.contact_oscillation[0] / th['sqrt(Kc/m)']:.0%} of sqrt(Kc/m) (the moving socket shortens "
        "contacts)" if std.contact_oscillation[0] > max(std.link_oscillation, 2 * np.pi * std.contacts_per_second[0])
        else "not reproduced: not the highest component")
    row("4", "Before contact the ball oscillates at the link frequency sqrt(Ks/m) (circle 2)", cfg,
        f"free-flight fit {fmt(std.link_oscillation)} rad/s; sqrt(Ks/m) = {th['sqrt(Ks/m)']:.4g} rad/s",
        "reproduced" if abs(std.link_oscillation / th["sqrt(Ks/m)"] - 1) < 0.02 else "not reproduced")
    wc = 2 * np.pi * std.contacts_per_second[0]
    row("4", "The contact frequency (contacts per unit time) is the second lowest component (circle 3)", cfg,
        f"{tri(std.contacts_per_second)} contacts/s = {wc:.4g} rad/s; link {fmt(std.link_oscillation)} rad/s; "
        f"excitation 800 rad/s",
        "not reproduced: contacts follow the excitation (two walls per period), above the link frequency"
        if wc > std.link_oscillation else "reproduced")
    row("4", "The contact asymptote (lowest) disappears at small clearance", cfg + "; delta 1 mm vs 0.1 mm",
        f"sustained contacts (> {std.sustained_threshold * 1e3:.3g} ms): {std.sustained_contacts} "
        f"({std.sustained_fraction:.0%} of the time) at 1 mm, {small.sustained_contacts} "
        f"({small.sustained_fraction:.0%}) at 0.1 mm",
        "reproduced" if std.sustained_contacts > 0 and small.sustained_fraction < 0.5 * std.sustained_fraction
        else "not reproduced (our reading of the asymptote: sustained contacts)")
    lo_mu, _, _ = pattern(base, duration, **{"joint.friction_coefficient": 0.06})
    row("4", "Reducing mu from 0.1 to 0.06 gives a longer contact asymptote", cfg + "; mu 0.1 vs 0.06",
        f"mean sustained contact {tri(std.sustained_duration, 3, 1e3)} ms (n = {std.sustained_contacts}) at "
        f"mu 0.1, {tri(lo_mu.sustained_duration, 3, 1e3)} ms (n = {lo_mu.sustained_contacts}) at 0.06; time in "
        f"sustained contact {std.sustained_fraction:.0%} vs {lo_mu.sustained_fraction:.0%}",
        "reproduced in direction (single run each)" if lo_mu.sustained_fraction > std.sustained_fraction
        and (not np.isfinite(std.sustained_duration[0]) or lo_mu.sustained_duration[0] > std.sustained_duration[0])
        else "not reproduced")
    amps = [pattern(base, duration, **{"excitation.amplitude": a}) for a in (1.25e-3, 1.5e-3, 3e-3)]
    row("4", "Larger excitation amplitude: more frequent contacts and deeper penetration (higher force)",
        cfg + "; A = 1.25 / 1.5 / 3 mm",
        "contacts/s " + " / ".join(tri(c.contacts_per_second, 3) for c, _, _ in amps) + "; max penetration "
        + " / ".join(f"{c.max_penetration * 1e6:.3g}" for c, _, _ in amps) + " um; peak |F| "
        + " / ".join(f"{np.linalg.norm(s_.force, axis=1).max():.3g}" for _, s_, _ in amps) + " N",
        ("contacts: " + (verdict(amps[0][0].contacts_per_second, amps[2][0].contacts_per_second, True)
                         if amps[0][0].contacts_per_second[0] < amps[1][0].contacts_per_second[0]
                         < amps[2][0].contacts_per_second[0] else "not monotonic"))
        + ("; penetration grows" if amps[2][0].max_penetration > amps[1][0].max_penetration
           > amps[0][0].max_penetration else "; penetration does not grow"))
    res = {w: pattern(base, duration, **{"excitation.frequency": w}) for w in (447.2, 800.0, 1500.0)}
    peaks = {w: np.linalg.norm(s_.force, axis=1)[s_.t > 0.05].max() for w, (_, s_, _) in res.items()}
    row("4", "Excitation at a natural frequency (sqrt(Ks/m)) raises the contact force (resonance)",
        cfg + "; w = 447 / 800 / 1500 rad/s",
        "peak |F| after 50 ms " + " / ".join(f"{peaks[w]:.4g}" for w in peaks) + " N",
        "reproduced" if peaks[447.2] > max(peaks[800.0], peaks[1500.0]) else "not reproduced")
    ks = [pattern(base, duration, **{"ball.link_stiffness": k})[0] for k in (5e3, 1e4, 2e4)]
    row("5a", "Stiffer link: higher contact frequency", cfg + "; Ks = 5e3 / 1e4 / 2e4 N/m",
        "contacts/s " + " / ".join(tri(c.contacts_per_second, 3) for c in ks),
        verdict(ks[0].contacts_per_second, ks[2].contacts_per_second, True))
    kc = [pattern(base, duration, **{"joint.contact_stiffness": k}) for k in (2.5e5, 5e5, 1e6)]
    reb = [rebound(s_, sc_["joint.clearance"]) for _, s_, sc_ in kc]
    row("5a", "Stiffer contact: larger oscillation after breaking the contact", cfg + "; Kc = 2.5e5 / 5e5 / 1e6 N/m",
        "mean largest gap between contacts " + " / ".join(tri(r, 3, 1e6) for r in reb) + " um",
        verdict(reb[0], reb[2], True))
    damp = [pattern(base, duration, **ch)[0] for ch in
            ({}, {"ball.link_damping": 8.0, "joint.contact_damping": 32.0})]
    row("5b", "More damping (link and contact) weakens the contacts and lowers the contact frequency",
        cfg + "; Cs, Cp = 2, 8 vs 8, 32 N s/m",
        f"contacts/s {tri(damp[0].contacts_per_second, 3)} vs {tri(damp[1].contacts_per_second, 3)}; "
        f"max penetration {damp[0].max_penetration * 1e6:.3g} vs {damp[1].max_penetration * 1e6:.3g} um",
        verdict(damp[0].contacts_per_second, damp[1].contacts_per_second, False))
    four = [ks[0], ks[2], kc[0][0], kc[2][0], damp[1]]
    row("5", "The contact asymptote does not change in these four cases", "the five runs above",
        "time in sustained contact " + " / ".join(f"{c.sustained_fraction:.0%}" for c in four)
        + f" (standard case {std.sustained_fraction:.0%})",
        "reproduced" if max(c.sustained_fraction for c in four) - min(c.sustained_fraction for c in four) < 0.1
        else "not reproduced (it changes)")


# ---- Figs. 6-8: sweeps ---------------------------------------------------------------------------
def sweep(base_params, axes, runs, duration, workers, fixed=None, identify=None):
    fixed = {"excitation.source": "arma", **(fixed or {})}
    sw = Sweep(base_params, axes, runs=runs, duration=duration, fixed=fixed, identify=identify)
    sw.validate()
    t0 = time.perf_counter()
    res = sw.run(workers=workers)
    log(f"  sweep {', '.join(a.name for a in axes)} ({len(sw.tasks)} runs) in {time.perf_counter() - t0:.1f} s")
    return res


def point_ci(res, metric, **where) -> tuple:
    for p in res.points:
        if all(math.isclose(p[k], v, rel_tol=1e-9) for k, v in where.items()):
            return (p[f"{metric}_mean"], p[f"{metric}_ci_low"], p[f"{metric}_ci_high"])
    raise KeyError(where)


def contact_points(res, **where) -> list[dict]:
    """The points (sorted by clearance) where every run touched (at least one contact; permanent contact
    counts one): a minimum of the force is looked for there, not where the clearance exceeds the
    excitation and the force is zero."""
    pts = [p for p in res.points if all(math.isclose(p[k], v, rel_tol=1e-9) for k, v in where.items())]
    ok = [p for p in pts if min(r["contacts"] for r in res.runs if r["point"] == p["point"]) >= 1]
    return sorted(ok, key=lambda p: p["joint.clearance"])


def minimum_location(res, metric, **where) -> tuple:
    """Clearance of the smallest mean over the points with contacts in every run, and a bootstrap
    percentile interval (the runs of every point resampled, 400 draws)."""
    pts = contact_points(res, **where)
    if len(pts) < 3:
        return (math.nan, math.nan, math.nan)
    xs = np.array([p["joint.clearance"] for p in pts])
    per = [np.array([r[metric] for r in res.runs if r["point"] == p["point"]]) for p in pts]
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    best = xs[int(np.argmin([v.mean() for v in per]))]
    draws = [xs[int(np.argmin([rng.choice(v, v.size).mean() for v in per]))] for _ in range(400)]
    return float(best), float(np.percentile(draws, 2.5)), float(np.percentile(draws, 97.5))


def socket_of(label: str) -> str:
    return "" if "socket" in label else "prescribed socket, "


def force_sweeps(base: Scene, figures: Path, runs: int, duration: float, workers: int, quick: bool) -> None:
    params = base.to_parameters()
    n = 6 if quick else 16
    clearances = tuple(float(v) for v in np.geomspace(1e-5, 2e-3, n))
    cfg = f"ARMA excitation, {runs} runs x {duration} s per point"
    # Fig. 6: stiffness and damping
    r6a = sweep(params, [Axis("joint.contact_stiffness", (1e5, 5e5, 2e6), log=True),
                         Axis("ball.link_stiffness", (5e3, 1e4, 2e4))], runs, duration, workers)
    plot_sweep(r6a, figures / "fig6a.png")
    a, b = point_ci(r6a, "peak_force", **{"joint.contact_stiffness": 1e5, "ball.link_stiffness": 1e4}), \
        point_ci(r6a, "peak_force", **{"joint.contact_stiffness": 2e6, "ball.link_stiffness": 1e4})
    row("6a", "Contact force increases with contact stiffness", cfg + ", prescribed socket, physical laws; Ks 1e4",
        f"peak |F| {tri(a)} N at Kp 1e5, {tri(b)} N at 2e6", verdict(a, b, True))
    rpa = sweep(params, [Axis("joint.contact_stiffness", (1e5, 2e6), log=True)], runs, duration, workers,
                fixed=PAPER_ASSUMPTIONS)
    a, b = (point_ci(rpa, "peak_force", **{"joint.contact_stiffness": k}) for k in (1e5, 2e6))
    row("6a", "Contact force increases with contact stiffness",
        cfg + ", prescribed socket, the paper's assumptions (damping ratio 0.025, stiffness +-30 % over direction); Ks 1e4",
        f"peak |F| {tri(a)} N at Kp 1e5, {tri(b)} N at 2e6", verdict(a, b, True))
    for label, extra in (("physical laws", {}), ("printed contact law (eq. 1)", PRINTED_CONTACT),
                         ("printed friction law (eq. 8-12)", PRINTED_FRICTION),
                         ("dynamic socket, physical laws", {"socket.mode": "dynamic"}),
                         ("the paper's assumptions (damping ratio, stiffness over direction)", PAPER_ASSUMPTIONS)):
        r = r6a if not extra else sweep(params, [Axis("ball.link_stiffness", (5e3, 2e4))], runs, duration,
                                        workers, fixed=extra)
        where = {"joint.contact_stiffness": 5e5} if not extra else {}
        a, b = (point_ci(r, "peak_force", **where, **{"ball.link_stiffness": k}) for k in (5e3, 2e4))
        row("6a", "Contact force increases with link stiffness", f"{cfg}, {socket_of(label)}{label}; Kp 5e5",
            f"peak |F| {tri(a)} N at Ks 5e3, {tri(b)} N at 2e4", verdict(a, b, True))
    r6b = sweep(params, [Axis("joint.contact_damping", (2.0, 8.0, 32.0)), Axis("ball.link_damping", (1.0, 4.0))],
                runs, duration, workers)
    plot_sweep(r6b, figures / "fig6b.png")
    a, b = (point_ci(r6b, "peak_force", **{"joint.contact_damping": c, "ball.link_damping": 1.0}) for c in (2.0, 32.0))
    row("6b", "Contact force decreases with contact damping", cfg + ", prescribed socket, physical laws; Cs 1",
        f"peak |F| {tri(a)} N at Cp 2, {tri(b)} N at 32", verdict(a, b, False))
    a, b = (point_ci(r6b, "rms_force", **{"joint.contact_damping": 8.0, "ball.link_damping": c}) for c in (1.0, 4.0))
    row("6b", "Contact force decreases with link damping", cfg + ", prescribed socket, physical laws; Cp 8",
        f"RMS |F| {tri(a)} N at Cs 1, {tri(b)} N at 4", verdict(a, b, False))
    # Fig. 7: clearance, friction, stiffness
    for label, extra, name in (("physical laws", {}, "fig7.png"),
                               ("printed contact law (eq. 1)", PRINTED_CONTACT, "fig7_printed_contact.png"),
                               ("printed friction law (eq. 8-12)", PRINTED_FRICTION, "fig7_printed_friction.png"),
                               ("dynamic socket, physical laws", {"socket.mode": "dynamic"}, "fig7_dynamic.png"),
                               ("the paper's assumptions (damping ratio, stiffness over direction)", PAPER_ASSUMPTIONS,
                                "fig7_paper_assumptions.png")):
        r7 = sweep(params, [Axis("joint.clearance", clearances, log=True),
                            Axis("joint.friction_coefficient", (0.06, 0.1))], runs, duration, workers, fixed=extra)
        plot_sweep(r7, figures / name)
        note_failed(r7, name, runs)
        mu = {"joint.friction_coefficient": 0.1}
        c0 = clearances[0]
        cmin = minimum_location(r7, "peak_force", **mu)
        first = point_ci(r7, "peak_force", **{"joint.clearance": c0}, **mu)
        at_min = point_ci(r7, "peak_force", **{"joint.clearance": cmin[0]}, **mu) if np.isfinite(cmin[0]) \
            else (math.nan,) * 3
        after = [p for p in contact_points(r7, **mu) if p["joint.clearance"] > cmin[0]]
        top = max(after, key=lambda p: p["peak_force_mean"]) if after else None
        cbig = (top["peak_force_mean"], top["peak_force_ci_low"], top["peak_force_ci_high"]) if top else (math.nan,) * 3
        v1, v2 = verdict(first, at_min, False), verdict(at_min, cbig, True)
        last = contact_points(r7, **mu)
        row("7", "Small clearances: force falls as the clearance grows; large: it rises (a minimum)",
            f"{cfg}, {socket_of(label)}{label}; mu 0.1, delta 1e-5..2e-3 m",
            f"peak |F| {tri(first)} N at {c0:.2g} m, minimum {tri(at_min)} N at {cmin[0]:.2g} m "
            f"[{cmin[1]:.2g}, {cmin[2]:.2g}], then up to {tri(cbig)} N"
            + (f" at {top['joint.clearance']:.2g} m" if top else "")
            + (f"; no contacts in some runs beyond {last[-1]['joint.clearance']:.2g} m" if last else ""),
            "reproduced" if v1 == v2 == "reproduced" else f"fall: {v1}; rise: {v2}")
        m06 = minimum_location(r7, "peak_force", **{"joint.friction_coefficient": 0.06})
        row("7", "The minimum shifts to the left (smaller clearance) when friction decreases",
            f"{cfg}, {socket_of(label)}{label}; mu 0.1 vs 0.06",
            f"minimum at {cmin[0]:.2g} m [{cmin[1]:.2g}, {cmin[2]:.2g}] (mu 0.1), {m06[0]:.2g} m "
            f"[{m06[1]:.2g}, {m06[2]:.2g}] (mu 0.06)",
            verdict(cmin, m06, False) if (cmin[1], cmin[2]) != (m06[1], m06[2]) else "not resolved")
    r7k = sweep(params, [Axis("joint.clearance", clearances, log=True),
                         Axis("joint.contact_stiffness", (2.5e5, 2e6), log=True)], runs, duration, workers)
    lo, hi = (minimum_location(r7k, "peak_force", **{"joint.contact_stiffness": k})
              for k in (2.5e5, 2e6))
    row("7", "The minimum shifts to the right when the contact stiffness increases",
        f"{cfg}, prescribed socket, physical laws; Kp 2.5e5 vs 2e6",
        f"minimum at {lo[0]:.2g} m [{lo[1]:.2g}, {lo[2]:.2g}] (Kp 2.5e5), {hi[0]:.2g} m [{hi[1]:.2g}, {hi[2]:.2g}] (2e6)",
        verdict(lo, hi, True))


def frequency_sweep(base: Scene, figures: Path, runs: int, duration: float, workers: int, quick: bool) -> None:
    """Longer runs than the force sweeps: the per-run ARMAX needs more samples to stabilise a mode."""
    params = base.to_parameters()
    duration = 4 * duration
    n = 5 if quick else 8
    clearances = tuple(float(v) for v in np.geomspace(1e-5, 2e-3, n))
    soft = {"socket.mode": "dynamic", "socket.link_stiffness": 1e3}
    soft["node.rate"] = FIG8_RATE
    soft["excitation.arma_rate"] = 1000.0
    r8 = sweep(params, [Axis("joint.clearance", clearances, log=True)], runs, duration, workers,
               fixed=soft, identify={"max_order": 20})
    plot_sweep(r8, figures / "fig8.png")
    m, m1, ks = base["ball.mass"], base["socket.mass"], base["ball.link_stiffness"]
    a = point_ci(r8, "frequency_1", **{"joint.clearance": clearances[0]})
    found = [p for p in r8.points if p["frequency_1_n"] >= runs / 2]
    far = max(found, key=lambda p: p["joint.clearance"]) if found else None
    b = (far["frequency_1_mean"], far["frequency_1_ci_low"], far["frequency_1_ci_high"]) if far else (math.nan,) * 3
    na = [p["frequency_1_n"] for p in r8.points]
    w_paper, w_both, w_ball = math.sqrt(ks / (m + m1)), math.sqrt((ks + 1e3) / (m + m1)), math.sqrt(ks / m)
    low = "sqrt(Ks/(m+m1))" if abs(a[0] - w_paper) < abs(a[0] - w_both) else "sqrt((Ks+K1)/(m+m1))"
    row("8", "The first natural frequency goes from sqrt(Ks/(m+m1)) at small clearance to sqrt(Ks/m) at large",
        f"dynamic socket, K1 = 1e3 N/m, ARMA base excitation, {runs} runs x {duration} s at "
        f"{FIG8_RATE:g} Hz, ARMAX per run",
        f"omega_1 {tri(a)} rad/s at {clearances[0]:.2g} m, {tri(b)} rad/s at "
        f"{far['joint.clearance'] if far else math.nan:.2g} m (the largest clearance where half the runs gave a "
        f"mode); sqrt(Ks/(m+m1)) = {w_paper:.4g}, sqrt((Ks+K1)/(m+m1)) = {w_both:.4g}, sqrt(Ks/m) = "
        f"{w_ball:.4g}; runs with a mode per point (clearance ascending): {', '.join(str(x) for x in na)}",
        verdict(a, b, True) + f"; the low end is {low} (the bodies move together on both links); beyond, the "
        "ball is not excited without contacts and no mode is found")
    higher = [(p, [k for k in (2, 3, 4) if p[f"frequency_{k}_n"] >= 3]) for p in r8.points]
    higher = [(p, ks) for p, ks in higher if ks]
    counts = "; ".join(f"{p['joint.clearance']:.2g} m: " + "/".join(str(p[f'frequency_{k}_n']) for k in (2, 3, 4))
                       for p in r8.points)
    if len(higher) >= 2:
        (lo_c, lo_k), (hi_c, hi_k) = higher[0], higher[-1]
        a2 = point_ci(r8, "frequency_2", **{"joint.clearance": lo_c["joint.clearance"]})
        b2 = point_ci(r8, "frequency_2", **{"joint.clearance": hi_c["joint.clearance"]})
        modes = lambda p, ks: ", ".join(f"omega_{k} {fmt(p[f'frequency_{k}_mean'])}" for k in ks)   # noqa: E731
        c_lo = [p["contacts_mean"] / duration for p in (lo_c, hi_c)]
        row("8", "The higher modes (2nd-4th) follow the contact frequency and fall as the clearance grows",
            "as above (identified modes above the first; points where at least 3 runs gave one)",
            f"at {lo_c['joint.clearance']:.2g} m: {modes(lo_c, lo_k)} rad/s (omega_2 {tri(a2)}); at "
            f"{hi_c['joint.clearance']:.2g} m: {modes(hi_c, hi_k)} rad/s (omega_2 {tri(b2)}); contacts per second "
            f"there {c_lo[0]:.3g} and {c_lo[1]:.3g}; sqrt(Kc/m) = {math.sqrt(base['joint.contact_stiffness'] / m):.4g} "
            f"rad/s; runs with a 2nd/3rd/4th mode per clearance: {counts}",
            verdict(a2, b2, False))
    else:
        row("8", "The higher modes (2nd-4th) follow the contact frequency and fall as the clearance grows",
            "as above", f"a higher mode in at least 3 runs at fewer than two clearances (runs with a 2nd/3rd/4th "
            f"mode per clearance: {counts})", "not measured")


def arma_scene_mode(figures: Path, runs: int, duration: float, workers: int) -> None:
    """The documented random-excitation scene (config/truss_cell_arma.yaml) for the record length its
    header states: the first mode of each seeded run, against the paper's bounds."""
    import re
    path = ROOT / "config" / "truss_cell_arma.yaml"
    stated = float(re.search(r"--duration (\S+)", path.read_text()).group(1))
    duration = min(duration, stated)
    scene = Scene.from_yaml(path)
    params = scene.to_parameters()
    r = sweep(params, [Axis("joint.clearance", (scene["joint.clearance"],))], runs, duration, workers,
              identify={})
    m, m1, ks, k1 = (scene[k] for k in ("ball.mass", "socket.mass", "ball.link_stiffness", "socket.link_stiffness"))
    lo, hi, both = math.sqrt(ks / (m + m1)), math.sqrt(ks / m), math.sqrt((ks + k1) / (m + m1))
    w = point_ci(r, "frequency_1", **{"joint.clearance": scene["joint.clearance"]})
    z = point_ci(r, "damping_1", **{"joint.clearance": scene["joint.clearance"]})
    n = r.points[0]["frequency_1_n"]
    inside = np.isfinite(w[0]) and lo < w[1] and w[2] < hi
    row("8", "The first natural frequency lies between sqrt(Ks/(m+m1)) and sqrt(Ks/m)",
        f"config/truss_cell_arma.yaml: dynamic socket, ARMA base excitation, {runs} runs x {duration:g} s at "
        f"{scene['node.rate']:g} Hz, analyze's identification per run",
        f"omega_1 {tri(w)} rad/s, zeta_1 {tri(z, 3)} ({n} of {runs} runs gave a mode); sqrt(Ks/(m+m1)) = {lo:.4g}, "
        f"sqrt(Ks/m) = {hi:.4g}, sqrt((Ks+K1)/(m+m1)) = {both:.4g} rad/s",
        ("reproduced" if inside else "not reproduced")
        + "; ball and socket move together on both links (near sqrt((Ks+K1)/(m+m1)))")


def _config_name(config: str) -> str:
    """The modelling choices of a row's configuration, without the run counts and settings."""
    import re
    parts = [p.strip() for p in re.sub(r" \([^)]*\)", "", config).split(",")]
    keep = [p.split(";")[0] for p in parts if any(w in p for w in ("socket", "law", "assumptions", "damping ratio"))]
    return ", ".join(keep) or config


def write_page(out: Path, command: str, elapsed: float, quick: bool, commit: str) -> None:
    lines = ["# Paper findings: what this model reproduces (Figs. 4-8)", "",
             f"Generated by `{command}` at commit {commit} in {elapsed:.0f} s wall on this 2-core machine"
             + (" (**--quick: smoke-test numbers**)" if quick else "") + ". Every number below comes from that run; "
             "rerun the command to regenerate this page and `docs/figures/`.", "",
             "Configurations: `config/truss_cell.yaml` (the paper's standard case) with the changes named in "
             "each row. *Physical laws* are the file's defaults (`kelvin_voigt_clamped`, `coulomb`); *printed "
             "contact law* is eq. 1 as printed (`kelvin_voigt`, can pull), *printed friction law* eq. 8-12 as printed "
             "(`paper`: its direction ignores the translational slip, so it can pump energy into the motion: see "
             "the forces in its rows). Contact patterns "
             "(Figs. 4-5): one harmonic run of the Fig. 4 case sampled at 20 kHz; intervals from batch means "
             "within the run. Forces and frequencies (Figs. 6-8): seeded ARMA runs (`excitation.arma_*` of the "
             "file), intervals bootstrap percentile over the runs (never below zero); the location of a minimum "
             "has a bootstrap interval from resampling the runs of every point.", "",
             "Verdicts: *reproduced* = the stated direction holds and the 95 % intervals of the compared ends do "
             "not overlap; *opposite* = the other direction holds as clearly; *not resolved* = they overlap.", "",
             "A run that diverges (the ball more than 100 clearances, and its own radius, outside the socket: "
             "only the printed friction law does that here) is counted as failed and left out of its point's "
             "statistics (`failed_runs` in the sweep's points.csv); a point whose runs all failed shows '-'.", "",
             "*The paper's assumptions*: its constant contact damping ratio (`joint.contact_damping_ratio` "
             "0.025, which gives the file's Cp = 8 N s/m at Kp 5e5) and its sine-shaped contact stiffness over "
             "the contact direction (`joint.stiffness_variation` 0.3, two lobes); the paper gives no numbers "
             "for either, these are ours.", "",
             "| Fig. | statement (paper) | configuration | measured (95 % interval) | result |",
             "|---|---|---|---|---|"]
    def cell(text: str) -> str:
        return str(text).replace("|", "\\|")
    for r in ROWS:
        lines.append("| " + " | ".join(cell(r[k]) for k in ("fig", "statement", "config", "measured", "result")) + " |")
    lines += ["", "## Which modelling choice decides a statement", "",
              "The statements run in more than one configuration, with the verdict of each: where the verdict "
              "changes with the configuration, that choice decides it; where it does not, none of the choices "
              "tried here does.", ""]
    by_statement: dict[tuple, list] = {}
    for r in ROWS:
        by_statement.setdefault((r["fig"], r["statement"]), []).append(r)
    for (fig, statement), rows in by_statement.items():
        if len(rows) < 2:
            continue
        verdicts = {r["result"].split(" (")[0] for r in rows}
        lines.append(f"* Fig. {fig}, *{statement}*: " + "; ".join(
            f"{_config_name(r['config'])}: {r['result'].split(' (')[0]}" for r in rows)
            + (" -> the configuration decides it." if len(verdicts) > 1 else " -> the same in every configuration."))
    lines += ["", "## Figures", "",
              "All made by the command above.", "",
              "![Fig. 4 case](figures/fig4.png)", "", "Fig. 4 case (clearance 1 mm): U = |r2 - r1| against the "
              "clearance, and a zoom on four contacts with the joint force.", "",
              "![clearance 0.1 mm](figures/fig4_small_clearance.png)", "",
              "![Fig. 6a](figures/fig6a.png) ![Fig. 6b](figures/fig6b.png)", "",
              "Fig. 7 (contact force against clearance, mu 0.06 and 0.1): physical laws, printed contact law, "
              "printed friction law, dynamic socket, the paper's assumptions:", "",
              "![Fig. 7, physical laws](figures/fig7.png) ![Fig. 7, printed contact law](figures/fig7_printed_contact.png)",
              "![Fig. 7, printed friction law](figures/fig7_printed_friction.png) "
              "![Fig. 7, dynamic socket](figures/fig7_dynamic.png)",
              "![Fig. 7, the paper's assumptions](figures/fig7_paper_assumptions.png)", "",
              *([f"* {n}" for n in FIGURE_NOTES] + [""] if FIGURE_NOTES else []),
              "![Fig. 8](figures/fig8.png)", "",
              "## How the contact-pattern components are measured", "",
              "`spherical-joint-sim patterns run.mcap` (module `spherical_joint_sim/analysis/patterns.py`) prints "
              "them for any run: contact oscillation = pi / mean contact duration; link oscillation = the "
              "free-flight fit a = -w^2 r - c v; contact frequency = contacts per second; contact asymptote = "
              "sustained contacts (longer than 5 impact durations pi / sqrt((Kc+Ks)/m)). The last is our reading "
              "of the paper's dashed line (its figures are not in the reference text).", ""]
    out.write_text("\n".join(lines) + "\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 runs per point, short records (smoke test)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(ROOT / "docs"), help="docs directory (paper_findings.md, figures/)")
    ap.add_argument("--only", choices=["patterns", "forces", "frequencies"], action="append",
                    help="run only these parts (default: all)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    base = Scene.from_yaml(ROOT / "config" / "truss_cell.yaml")
    runs, duration = (3, 0.2) if args.quick else (10, 0.5)
    parts = args.only or ["patterns", "forces", "frequencies"]
    t0 = time.perf_counter()
    if "patterns" in parts:
        log("Figs. 4-5: contact patterns")
        contact_patterns(base.with_values({"node.rate": 20000.0}), figures, 0.2 if args.quick else 0.5)
    if "forces" in parts:
        log("Figs. 6-7: contact forces")
        force_sweeps(base, figures, runs, duration, args.workers, args.quick)
    if "frequencies" in parts:
        log("Fig. 8: first natural frequency")
        frequency_sweep(base, figures, runs, duration, args.workers, args.quick)
        log("Fig. 8: the random-excitation scene")
        arma_scene_mode(figures, runs, 5.0 if args.quick else 60.0, args.workers)
    elapsed = time.perf_counter() - t0
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True).stdout.strip() or "unknown"
    except OSError:
        commit = "unknown"
    command = "python tools/paper_study.py" + (" --quick" if args.quick else "") + \
        "".join(f" --only {p}" for p in (args.only or []))
    write_page(out / "paper_findings.md", command, elapsed, args.quick, commit)
    log(f"wrote {out / 'paper_findings.md'} and {figures} in {elapsed:.0f} s")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    sys.exit(main())

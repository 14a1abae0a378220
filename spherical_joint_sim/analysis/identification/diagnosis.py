"""When nothing is found: why, and what to do (``why_no_modes``, which ``analyze`` reports).

The checks, in order: a narrow-band input (the results' ``forcing``, or ``band_concentration`` of
the input's or the response's Welch PSD at least ``NARROW_BAND``), a record shorter than
``SHORT_RECORD`` samples after decimation, fewer than ``FEW_CONTACTS`` contacts or permanent contact,
and otherwise the candidate poles (eq. 29) that moved with the model order.
"""
from __future__ import annotations

import numpy as np

from .forcing import NARROW_BAND, band_concentration
from .model import ModalResults
from .series import welch_psd


#: What to run for natural modes instead: the random-excitation scene (its first mode at ~359 rad/s).
RUN_INSTEAD = ("run the random-excitation scene: spherical-joint-sim simulate --params config/truss_cell_arma.yaml "
               "--duration 10 --out arma.mcap, then spherical-joint-sim analyze arma.mcap (the file is also in the "
               "package's share/spherical_joint_sim/config: a dynamic socket under ARMA base excitation), or "
               "analyse a free decay (excitation.source: none with ball.initial_velocity).")
SHORT_RECORD = 5000        # samples after decimation (the ARMA scene's 10 s at 10 kHz leave 11112; its
                           # mode was found in 5 s, not in 1 s)
FEW_CONTACTS = 20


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
    forcing = getattr(results, "forcing", None)
    if forcing is not None:
        out.append(f"narrow-band input: {forcing.describe()}. "
                   "A sine-driven response is periodic: its stable poles sit on the forcing frequency and its "
                   "harmonics (the forced lines), and the input has no power anywhere else, so a harmonic run "
                   f"identifies no natural mode. Do: {RUN_INSTEAD}")
    elif spectrum is not None:
        share, w = band_concentration(*spectrum)
        if share >= NARROW_BAND:
            src = p.get("excitation.source")
            source = f" (excitation.source: {src})" if src else ""
            out.append(f"narrow-band {what}{source} has {share:.0%} of its power within +-10 % of "
                       f"{w:.4g} rad/s. A sine-driven response is periodic: the fitted poles sit at the "
                       "forcing frequency and its harmonics and move with the order, so no natural "
                       "frequency stands out. Do: excite broadband (an ARMA/noise input on the node's "
                       f"excitation topic), or {RUN_INSTEAD}")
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
    elif parameters is None or "joint.clearance" not in parameters:
        out.append("contacts unknown: the file carries no joint.clearance (a CSV); pass --params FILE "
                   "to count them.")
    if not out and results is not None and p.get("socket.mode") == "prescribed":
        out.append("prescribed socket: the input (the socket's displacement) reaches the ball only through its "
                   "impacts, a strongly nonlinear path, and the fitted poles move with the "
                   "order (the default scene under ARMA input found none at 1, 3, 10 and 30 s). Do: a dynamic "
                   f"socket, whose base excitation moves ball and socket together: {RUN_INSTEAD}")
    if not out and results is not None:
        rej = [r for c in results.channels for r in c.rejected]
        near = ", ".join(f"{r.frequency:.4g} rad/s ({r.stable_orders} orders)" for r in rej[:4]) or "none"
        out.append(f"the candidate poles moved with the model order (candidates: {near}; "
                   f"{results.model.min_stable} consecutive orders needed). Do: a larger --max-order, "
                   "another --structure (arma, arx), or a longer record.")
    return out

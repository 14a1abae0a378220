"""``spherical-joint-sim analyze run.{mcap,csv}``: natural frequencies and damping ratios (eq. 27-29).

When no mode stabilises the command says why (narrow-band input, short record, few contacts) and what
to do, instead of an empty table.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

HELP = "ARMA eigenvalue analysis of a recording: natural frequencies [rad/s, Hz] and damping ratios"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="MCAP recording (ball_pose, excitation/socket_pose) or the CSV of simulate")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of a table")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the response spectrum with the modes")
    parser.add_argument("--start", type=float, default=None, metavar="S",
                        help="analyse from this time on [s, the file's time axis] (start <= t)")
    parser.add_argument("--end", type=float, default=None, metavar="S",
                        help="analyse up to this time [s] (t <= end)")
    parser.add_argument("--params", metavar="FILE", default=None,
                        help="parameters file of the run (a CSV carries none: clearance and theory)")
    parser.add_argument("--axis", default="principal", choices=["principal", "x", "y", "z", "all"],
                        help="project onto the principal direction (default), take one axis, or fit all")
    parser.add_argument("--max-order", type=int, default=16, help="largest AR order scanned (default 16)")
    parser.add_argument("--structure", "--model", dest="structure", default="auto",
                        choices=["auto", "arx", "armax", "ar", "arma"],
                        help="model structure; auto: ARMAX with the excitation as input, ARMA on the "
                             "output without one")
    parser.add_argument("--output-only", action="store_true", help="ignore the excitation series")
    parser.add_argument("--criterion", default="bic", choices=["bic", "aic", "hqic"])
    parser.add_argument("--decimate", default="auto", help="'auto', 1 (off) or an integer factor")
    parser.add_argument("--max-frequency", type=float, default=None, metavar="HZ",
                        help="upper end of the band of interest [Hz] (sets the decimation)")


def _fail(message: str, code: int = 1) -> int:
    print(f"spherical-joint-sim analyze: {message}", file=sys.stderr)
    return code


def load_parameters(path) -> dict:
    """Flat dotted-name values of a parameters file (ParameterError on a bad one)."""
    from ..core.scene import Scene
    return dict(Scene.from_yaml(path).values)


def run(args: argparse.Namespace) -> int:
    path = Path(args.path)
    if not path.is_file():
        return _fail(f"{path}: no such file", 2)
    for name in ("start", "end"):
        value = getattr(args, name)
        if value is not None and not np.isfinite(value):
            return _fail(f"--{name} must be a finite time [s], got {value}", 2)
    if args.max_frequency is not None and not (np.isfinite(args.max_frequency) and args.max_frequency > 0):
        return _fail(f"--max-frequency must be a positive frequency [Hz], got {args.max_frequency}", 2)
    if not args.max_order >= 1:
        return _fail(f"--max-order must be >= 1, got {args.max_order}", 2)
    if args.start is not None and args.end is not None and not args.end > args.start:
        return _fail(f"--end {args.end:g} must be later than --start {args.start:g}", 2)
    decimate = args.decimate if args.decimate == "auto" else _int(args.decimate)
    if decimate is None:
        return _fail(f"--decimate must be 'auto' or an integer >= 1, got {args.decimate!r}", 2)
    from ..core.parameters import ParameterError
    from ._paths import distinct_outputs, plot_path
    try:
        plot_path("--plot", args.plot)
        distinct_outputs({"--plot": args.plot}, {"the recording": str(path), "--params": args.params})
    except ParameterError as exc:
        return _fail(str(exc), 2)
    params = None
    if args.params:
        try:
            params = load_parameters(args.params)
        except (ParameterError, OSError) as exc:
            return _fail(f"--params {args.params}: {exc}", 2)
    from ..analysis.identification import RecordSurvey, why_no_modes
    from ..analysis.runs import RunPieces

    from ..analysis.runs import CsvError
    from ..recording import NotMcapError
    source = RunPieces(path, args.start, args.end, socket_as_input=True)
    contacts = _Contacts(params)
    try:
        survey = RecordSurvey(source, watch=contacts)      # the first read: pieces, never the whole run
    except (NotMcapError, CsvError) as exc:        # not a recording at all: the user's mistake
        return _fail(f"{path}: cannot read the recording: {exc}", 2)
    except Exception as exc:                       # a damaged or foreign file: say which and why
        return _fail(f"{path}: cannot read the recording: {exc}")
    if survey.n == 0:
        if args.start is not None or args.end is not None:
            return _fail(f"{path}: no samples in the window --start {args.start} --end {args.end}")
        return _fail(f"{path}: no ball_pose messages")
    if survey.n < 64:
        return _fail(f"{path}: too few samples: {survey.n} ball_pose messages, need at least 64")
    where = f"--params {args.params}" if params else "the recording's parameters"
    params = params or source.parameters
    try:
        res = survey.identify(use_input=False if args.output_only else None, parameters=params, where=where,
                              structure=args.structure, axis=args.axis, max_order=args.max_order,
                              criterion=args.criterion, decimate=decimate, max_frequency=args.max_frequency)
    except ValueError as exc:
        return _fail(f"{path}: {exc}")
    for c in res.channels:
        c.preprocessing[:0] = list(source.notes)
        if source.truncated:
            c.preprocessing.insert(0, "recording is truncated (no summary section); read up to the damage")
    duration = survey.t_last - survey.t_first
    reasons = []
    if not res.modes:
        reasons = why_no_modes(res, duration=duration, contacts=contacts.onsets,
                               contact_fraction=contacts.fraction, parameters=params)
    if args.plot:
        try:
            plot_spectrum(res, args.plot, reasons)
        except OSError as exc:
            return _fail(f"--plot {args.plot}: {exc.strerror or exc}", 2)
    if args.json:
        doc = {"file": str(path), **res.to_dict(), "why_no_modes": reasons, "contacts": contacts.onsets}
        if args.plot:
            doc["plot"] = str(args.plot)
        print(json.dumps(doc, indent=2))
    else:
        print(f"{path}")
        print(res.summary())
        if reasons:
            print("why no mode was found:")
            for r in reasons:
                print(f"  - {r}")
        if args.plot:
            print(f"spectrum plot: {args.plot}")
    return 0


class _Contacts:
    """Contacts of a run, counted piece by piece as the first read goes (``RecordSurvey``'s watch):
    ``onsets`` and ``fraction`` (of the samples in contact), None without a clearance (from ``params``
    or the recording's) or a socket position. The clearance is the one in force at each sample (a
    recording may hold run-time changes of it)."""

    def __init__(self, params: dict | None):
        self.params = params
        self.onsets = None
        self._before, self._inside, self._samples = False, 0, 0

    @property
    def fraction(self) -> float | None:
        return None if self.onsets is None else self._inside / self._samples

    def __call__(self, piece) -> None:
        from ..analysis.runs import clearance_in_force
        from ..core.samples import contact_onsets
        clearance = clearance_in_force(piece, self.params)
        if clearance is None or piece.socket_position is None or not len(piece.t):
            return
        pen = _penetration(piece.ball_position, piece.socket_position, clearance)
        self.onsets = (self.onsets or 0) + int(contact_onsets(pen, self._before).size)
        self._inside += int(np.count_nonzero(pen >= 0.0))
        self._samples += pen.size
        self._before = bool(pen[-1] >= 0.0)


def _penetration(ball, socket, clearance, block: int = 65536) -> np.ndarray:
    """|r2 - r1| - clearance [m] (a clearance per sample, or one), in blocks (no (N, 3) temporaries on a
    long run)."""
    pen = np.empty(len(ball))
    for a in range(0, len(ball), block):
        c = clearance[a:a + block] if np.ndim(clearance) else clearance
        pen[a:a + block] = np.linalg.norm(ball[a:a + block] - socket[a:a + block], axis=1) - c
    return pen


def _int(text: str) -> int | None:
    try:
        value = int(text)
    except ValueError:
        return None
    return value if value >= 1 else None


def plot_spectrum(res, out: str, reasons: list[str] | None = None) -> None:
    """Welch spectrum of the fitted series with the identified model's spectrum and the modes.

    Each mode is a dashed vertical line numbered just inside the top of the axes (below the title);
    the numbers' frequency and damping go into the legend (no text over the curves). Forced lines (a
    harmonic run's poles on the forcing's lines) and response lines are dotted grey lines, named in the
    legend. Without a mode the plot says so."""
    from ..analysis.plots import pyplot
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 5.5))
    top = 0.0
    for i, c in enumerate(res.channels):
        f, p = c.spectrum()
        keep = f > 0
        ax.semilogy(f[keep], p[keep], lw=1.2, color=f"C{2 * i}", label=f"ball displacement ({c.label}), Welch")
        model = c.model_spectrum(f[keep])
        ax.semilogy(f[keep], model, lw=1.0, ls="-.", color=f"C{2 * i + 1}",
                    label=f"{c.model.structure.upper()}({c.order}) model spectrum ({c.label})")
        top = max(top, f[-1])
    ymin, ymax = ax.get_ylim()
    for i, m in enumerate(res.modes, 1):
        ax.axvline(m.frequency_hz, color="C3", ls="--", lw=0.9,
                   label=f"mode {i}: {m.frequency:.4g} rad/s ({m.frequency_hz:.4g} Hz), zeta {m.damping_ratio:.3f}")
        ax.annotate(str(i), (m.frequency_hz, 1.0), xycoords=("data", "axes fraction"), xytext=(3, -3),
                    textcoords="offset points", ha="left", va="top", fontsize=8, color="C3")
    for m, line in res.forced:
        ax.axvline(m.frequency_hz, color="0.45", ls=":", lw=1.0,
                   label=f"forced: {m.frequency:.4g} rad/s, {line.describe(res.forcing.frequency)}")
    for m in res.response_lines:
        ax.axvline(m.frequency_hz, color="0.7", ls=":", lw=1.0,
                   label=f"response line: {m.frequency:.4g} rad/s (on no forcing line; not a natural mode)")
    bottom = 0.0
    if not res.modes:                     # said below the axes, where it cannot hide a curve
        text = "No mode stable across orders"
        if res.forcing is not None:
            text = (f"No natural mode: {res.forcing.describe()} identifies none; its stable poles are "
                    "forced lines (dotted)")
        elif reasons:
            text += ": " + "; ".join(r.split(". ")[0] for r in reasons[:2])
        text = _wrap(text + ". See the analyze output for what to do.", 110)
        bottom = 0.035 * (text.count("\n") + 2)
        fig.text(0.5, 0.01, text, ha="center", va="bottom", fontsize=8, color="C3")
    ax.set_xlim(0, top)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD of the ball displacement [m$^2$/Hz]")
    ax.set_title(f"modal identification: {res.model.structure.upper()} order {res.order} by "
                 f"{res.model.criterion.upper()}, dt {res.dt:.3g} s (decimation {res.decimation})", fontsize=9)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _wrap(text: str, width: int) -> str:
    import textwrap
    return "\n".join(textwrap.wrap(text, width))

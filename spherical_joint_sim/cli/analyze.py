"""``spherical-joint-sim analyze run.mcap``: natural frequencies and damping ratios (eq. 27-29)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HELP = "ARMA eigenvalue analysis of a recording: natural frequencies [rad/s, Hz] and damping ratios"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="MCAP recording with ball_pose (and excitation/socket_pose)")
    parser.add_argument("--json", action="store_true", help="print a JSON document instead of a table")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the response spectrum with the modes")
    parser.add_argument("--axis", default="principal", choices=["principal", "x", "y", "z", "all"],
                        help="project onto the principal direction (default), take one axis, or fit all")
    parser.add_argument("--max-order", type=int, default=16, help="largest AR order scanned (default 16)")
    parser.add_argument("--model", default="auto", choices=["auto", "arx", "armax", "ar", "arma"],
                        help="auto: ARMAX with the excitation as input, ARMA on the output without one")
    parser.add_argument("--output-only", action="store_true", help="ignore the excitation series")
    parser.add_argument("--criterion", default="bic", choices=["bic", "aic", "hqic"])
    parser.add_argument("--decimate", default="auto", help="'auto', 1 (off) or an integer factor")
    parser.add_argument("--max-frequency", type=float, default=None, metavar="HZ",
                        help="upper end of the band of interest [Hz] (sets the decimation)")


def _fail(message: str, code: int = 1) -> int:
    print(f"spherical-joint-sim analyze: {message}", file=sys.stderr)
    return code


def run(args: argparse.Namespace) -> int:
    path = Path(args.path)
    if not path.is_file():
        return _fail(f"{path}: no such file", 2)
    from ..analysis.identification import identify_record
    from ..recording import read_run

    try:
        rec = read_run(path)
    except Exception as exc:                       # a damaged or foreign file: say which and why
        return _fail(f"{path}: cannot read the recording: {exc}")
    if rec.ball_position is None or len(rec.t) == 0:
        return _fail(f"{path}: no ball_pose messages (topics: {', '.join(sorted(rec.topics)) or 'none'})")
    if len(rec.t) < 64:
        return _fail(f"{path}: too few samples: {len(rec.t)} ball_pose messages, need at least 64")
    decimate = args.decimate if args.decimate == "auto" else _int(args.decimate)
    if decimate is None:
        return _fail(f"--decimate must be 'auto' or an integer >= 1, got {args.decimate!r}", 2)
    try:
        res = identify_record(rec, use_input=False if args.output_only else None, model=args.model,
                              axis=args.axis, max_order=args.max_order, criterion=args.criterion,
                              decimate=decimate, max_frequency=args.max_frequency)
    except ValueError as exc:
        return _fail(f"{path}: {exc}")
    if getattr(rec, "truncated", False):
        for c in res.channels:
            c.preprocessing.insert(0, "recording is truncated (no summary section); read up to the damage")
    if args.plot:
        plot_spectrum(res, args.plot)
    if args.json:
        doc = {"file": str(path), **res.to_dict()}
        if args.plot:
            doc["plot"] = str(args.plot)
        print(json.dumps(doc, indent=2))
    else:
        print(f"{path}")
        print(res.summary())
        if args.plot:
            print(f"spectrum plot: {args.plot}")
    return 0


def _int(text: str) -> int | None:
    try:
        value = int(text)
    except ValueError:
        return None
    return value if value >= 1 else None


def plot_spectrum(res, out: str) -> None:
    """Welch spectrum of the series that were fitted (the model's own projection of its uniform,
    trimmed output) with the identified modes marked."""
    from ..analysis.plots import pyplot
    plt = pyplot()
    from scipy import signal

    dt = res.model.dt
    series = {label: y for label, y, _, _ in res.model._channels()}
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, s in series.items():
        f, p = signal.welch(s - s.mean(), fs=1.0 / dt, nperseg=int(min(len(s), 4096)))
        ax.semilogy(f[1:], p[1:], lw=1, label=f"ball displacement ({label})")
    for i, m in enumerate(res.modes, 1):
        ax.axvline(m.frequency_hz, color="C3", ls="--", lw=0.8)
        ax.annotate(f"{i}: {m.frequency_hz:.4g} Hz, zeta {m.damping_ratio:.3f}", (m.frequency_hz, 0.95),
                    xycoords=("data", "axes fraction"), rotation=90, va="top", ha="right", fontsize=7)
    top = max([m.frequency_hz for m in res.modes] + [0.0])
    ax.set_xlim(0, min(0.5 / dt, max(3.0 * top, 0.5 / (res.decimation * dt))))
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("PSD [m^2/Hz]")
    ax.set_title(f"{res.model.model.upper()} order {res.order}, decimation {res.decimation}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)

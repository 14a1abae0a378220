"""PNG plots from samples (matplotlib, headless)."""
from __future__ import annotations

import numpy as np

from ..core.samples import Samples
from ..core.scene import Scene


def pyplot():
    """matplotlib.pyplot on the headless Agg backend (PNG files, no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def contact_pattern(samples: Samples, scene: Scene, path, zoom: int = 4, note: str | None = None) -> None:
    """Fig. 4 style plot of a simulated run (``simulate --plot``): see :func:`draw_contact_pattern`."""
    title = (f"contact pattern: clearance {scene['joint.clearance'] * 1e3:g} mm, "
             f"{scene['excitation.source']} excitation, mu {scene['joint.friction_coefficient']:g}, "
             f"sampled at {scene['node.rate']:g} Hz")
    draw_contact_pattern(samples.t, samples.ball_position, samples.socket_position, samples.force,
                         scene["joint.clearance"], path, title, zoom, note)


def _zoom_window(t, inside, zoom: int) -> tuple[float, float]:
    """A window holding ``zoom`` consecutive contacts from the middle of the run (whole run if fewer)."""
    from .patterns import contact_intervals
    on, _ = contact_intervals(inside)
    if on.size <= zoom:
        return float(t[0]), float(t[-1])
    k = max(0, on.size // 2 - zoom // 2)
    first, last = on[k], on[min(k + zoom, on.size - 1)]
    pad = max(2, (last - first) // (4 * zoom))
    return float(t[max(first - pad, 0)]), float(t[min(last + pad, t.size - 1)])


def draw_contact_pattern(t, ball, socket, force, clearance: float, path, title: str = "contact pattern",
                         zoom: int = 4, note: str | None = None) -> None:
    """The paper's Fig. 4: relative displacement U = |r2 - r1| against the clearance over the run, and a
    zoom on ``zoom`` consecutive contacts (contact intervals shaded) with the joint force, so that
    single impacts can be seen. ``note`` (e.g. that the samples do not resolve a contact) is written
    in red below the axes."""
    plt = pyplot()
    t = np.asarray(t, dtype=float)
    rel = np.linalg.norm(np.asarray(ball) - (0.0 if socket is None else np.asarray(socket)), axis=1)
    inside = rel >= clearance
    a, b = _zoom_window(t, inside, zoom)
    fig = plt.figure(figsize=(10, 7))
    grid = fig.add_gridspec(3, 1, height_ratios=(1.0, 1.3, 0.9))
    ax0 = fig.add_subplot(grid[0])
    ax0.plot(t * 1e3, rel * 1e3, lw=0.5, color="C0", label="U = |r2 - r1|")
    ax0.axhline(clearance * 1e3, color="C3", ls="--", lw=0.9, label=f"clearance {clearance * 1e3:.3g} mm")
    ax0.axvspan(a * 1e3, b * 1e3, color="k", alpha=0.1, lw=0, label="zoomed below")
    ax0.set_ylabel("U [mm]")
    ax0.set_xlabel("t [ms]")
    ax0.set_xlim(t[0] * 1e3, t[-1] * 1e3)
    ax0.legend(loc="upper right", fontsize=7, ncol=3)
    ax1 = fig.add_subplot(grid[1])
    ax2 = fig.add_subplot(grid[2], sharex=ax1)
    sel = (t >= a) & (t <= b)
    ts = t[sel] * 1e3
    ax1.plot(ts, rel[sel] * 1e3, "-", lw=1.0, ms=2, color="C0", marker="." if sel.sum() < 400 else None)
    ax1.axhline(clearance * 1e3, color="C3", ls="--", lw=0.9)
    from .patterns import contact_intervals
    starts, ends = contact_intervals(inside[sel])
    for s0, e0 in zip(starts, ends):
        for ax in (ax1, ax2):
            ax.axvspan(ts[s0], ts[min(e0, ts.size - 1)], color="C3", alpha=0.12, lw=0)
    ax1.set_ylabel("U [mm]")
    ax1.set_title(f"zoom: {len(starts)} contact interval(s) shaded (U >= clearance)", fontsize=8)
    if force is not None:
        ax2.plot(ts, np.linalg.norm(np.asarray(force), axis=1)[sel], lw=1.0, color="C2")
    ax2.set_ylabel("|joint force| [N]")
    ax2.set_xlabel("t [ms]")
    ax2.set_xlim(ts[0], ts[-1])
    fig.suptitle(title, fontsize=10)
    bottom = 0.0
    if note:
        import textwrap
        text = "\n".join(textwrap.wrap("Warning: " + note, 130))
        bottom = 0.022 * (text.count("\n") + 2)
        fig.text(0.5, 0.008, text, ha="center", va="bottom", fontsize=8, color="C3")
    fig.tight_layout(rect=(0, bottom, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)

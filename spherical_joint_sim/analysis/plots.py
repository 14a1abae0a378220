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


def contact_pattern(samples: Samples, scene: Scene, path) -> None:
    """Fig. 4 style: relative displacement |r2 - r1| against the clearance, and the joint force."""
    plt = pyplot()
    rel = np.linalg.norm(samples.ball_position - samples.socket_position, axis=1)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6))
    ax1.plot(samples.t * 1e3, rel * 1e3, lw=0.8, label="|r2 - r1|")
    ax1.axhline(scene["joint.clearance"] * 1e3, color="r", ls="--", lw=0.8, label="clearance")
    ax1.set_ylabel("relative displacement [mm]")
    ax1.legend(loc="upper right")
    ax2.plot(samples.t * 1e3, np.linalg.norm(samples.force, axis=1), lw=0.8)
    ax2.set_ylabel("|joint force| [N]")
    ax2.set_xlabel("t [ms]")
    fig.suptitle(f"contact pattern: clearance {scene['joint.clearance'] * 1e3:g} mm, "
                 f"{scene['excitation.source']} excitation, mu {scene['joint.friction_coefficient']:g}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)

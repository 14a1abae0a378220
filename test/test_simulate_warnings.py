"""What ``simulate`` says besides writing its samples: a sampling that does not resolve a contact, a
drive the joint cannot carry."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from spherical_joint_sim.analysis.patterns import contact_intervals


@pytest.mark.slow
def test_simulate_warns_when_its_samples_do_not_resolve_a_contact(tmp_path, default_params_file, subprocess_env):
    """The README's first command at the file's 1 kHz warns (stderr and plot) and names the rate; at
    that rate the same run's contacts last at least RESOLVED samples (median) and nothing is said."""
    import re
    from spherical_joint_sim.analysis.patterns import RESOLVED
    from spherical_joint_sim.recording import read_run
    sim = [sys.executable, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
           "--duration", "1"]
    coarse = subprocess.run([*sim, "--out", str(tmp_path / "a.mcap"), "--plot", str(tmp_path / "a.png")],
                            capture_output=True, text=True, env=subprocess_env, timeout=120)
    assert coarse.returncode == 0 and "warning: contacts last 1 sample(s)" in coarse.stderr
    rate = re.search(r"--set node.rate=(\d+)", coarse.stderr).group(1)
    fine = subprocess.run([*sim, "--out", str(tmp_path / "b.mcap"), "--set", f"node.rate={rate}"],
                          capture_output=True, text=True, env=subprocess_env, timeout=120)
    assert fine.returncode == 0 and "warning" not in fine.stderr
    run = read_run(tmp_path / "b.mcap")
    starts, ends = contact_intervals(np.linalg.norm(run.ball_position - run.socket_position, axis=1) >= 1e-3)
    assert starts.size > 100 and np.median(ends - starts) >= RESOLVED


def test_an_amplitude_beyond_the_joint_is_named_first(tmp_path, default_params_file, subprocess_env):
    """--set excitation.amplitude=0.5 (0.5 m against a 1 mm clearance): the one error line names the
    amplitude and the joint's limit (26.5 mm for this scene: 1 + 0.5 mm + 250 N / 1e4 N/m) before the
    integrator's own diagnosis; exit 2, no traceback."""
    proc = subprocess.run([sys.executable, "-m", "spherical_joint_sim", "simulate", "--params",
                           str(default_params_file), "--duration", "0.01", "--out", str(tmp_path / "a.mcap"),
                           "--set", "excitation.amplitude=0.5"], capture_output=True, text=True,
                          env=subprocess_env, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("spherical-joint-sim simulate: excitation.amplitude = 0.5 m")
    assert "26.5 mm" in lines[0] and "smaller excitation.amplitude" in lines[0]
    assert (tmp_path / "a.mcap").exists()                       # the readable recording it leaves

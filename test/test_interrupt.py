"""SIGINT and SIGTERM stop ``simulate`` within a second on any scene and leave a readable recording
(issue 22): the compiled loops return to Python between bounded slices of work, also inside one long
output interval, and the command handles SIGINT even when it inherited it ignored."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from spherical_joint_sim.recording import read_run

pytestmark = pytest.mark.slow


def _start(tmp_path, subprocess_env, default_params_file, args, ignore_sigint: bool):
    out = tmp_path / "run.mcap"
    cmd = [sys.executable, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
           "--out", str(out), *args]
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    proc = subprocess.Popen(cmd, env=subprocess_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=pre)
    return proc, out


def _wait_for_samples(proc, out, timeout=60.0):
    """Until the recording holds a first chunk (kernels loaded, the run under way)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise AssertionError(f"simulate ended early: {proc.communicate()}")
        if out.exists() and out.stat().st_size > 20_000:
            return
        time.sleep(0.1)
    raise AssertionError("simulate wrote nothing within a minute")


@pytest.mark.parametrize("sig, ignored", [(signal.SIGINT, False), (signal.SIGINT, True), (signal.SIGTERM, False)],
                         ids=["SIGINT", "SIGINT inherited ignored", "SIGTERM"])
@pytest.mark.parametrize("scene", [["--duration", "2000"],
                                   ["--duration", "2000", "--set", "node.rate=0.02", "--set", "node.marker_rate=0"]],
                         ids=["1 kHz", "one 50 s interval"])
def test_a_signal_stops_simulate_within_a_second(tmp_path, subprocess_env, default_params_file, sig, ignored, scene):
    proc, out = _start(tmp_path, subprocess_env, default_params_file, scene, ignored)
    try:
        if "node.rate=0.02" in scene:
            time.sleep(4.0)                        # inside the first 50 s interval (no samples before it ends)
        else:
            _wait_for_samples(proc, out)
        t0 = time.monotonic()
        proc.send_signal(sig)
        stdout, stderr = proc.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, (stdout, stderr)
    assert took < 1.0, took
    assert "interrupted at" in stderr
    run = read_run(out)                             # readable, the samples written before the signal
    assert len(run.t) >= 1

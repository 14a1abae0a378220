"""``spherical-joint-sim analyze``: on simulated recordings, through the real command line."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

KS, M, CS = 1.0e4, 0.05, 2.0          # the defaults of config/truss_cell.yaml


def cli(args, env, check=True):
    proc = subprocess.run([sys.executable, "-m", "spherical_joint_sim", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=120)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def free_decay(tmp_path_factory, default_params_file):
    """Ball released with a velocity in a socket it never touches: a free linear oscillator."""
    import os
    env = dict(os.environ, PYTHONPATH=str(default_params_file.parents[1]))
    out = tmp_path_factory.mktemp("analyze") / "decay.mcap"
    cli(["simulate", "--params", default_params_file, "--duration", "0.3", "--out", out,
         "--set", "excitation.source=none", "--set", "joint.clearance=0.5",
         "--set", "ball.initial_velocity=[0.05, 0.02, 0.0]", "--set", "node.rate=4000"], env)
    return out, env


def test_free_decay_frequency_and_damping(free_decay):
    path, env = free_decay
    doc = json.loads(cli(["analyze", path, "--json"], env).stdout)
    omega = np.sqrt(KS / M)
    zeta = CS / (2 * np.sqrt(KS * M))
    assert len(doc["modes"]) == 1, doc
    assert doc["modes"][0]["frequency"] == pytest.approx(omega, rel=0.01)
    assert doc["modes"][0]["damping_ratio"] == pytest.approx(zeta, rel=0.15)
    for key in ("order", "dt", "decimation", "n_samples", "preprocessing"):
        assert key in doc
    assert doc["n_samples_raw"] == 1201
    assert doc["dt"] == pytest.approx(doc["decimation"] / 4000.0)
    assert any("output only" in p for p in doc["preprocessing"])


def test_table_and_plot(free_decay, tmp_path):
    path, env = free_decay
    png = tmp_path / "spectrum.png"
    out = cli(["analyze", path, "--plot", png, "--axis", "x"], env).stdout
    assert "omega [rad/s]" in out and "f [Hz]" in out and "zeta" in out and "axis x taken" in out
    assert f"{np.sqrt(KS / M):.3g}"[:3] in out
    assert png.stat().st_size > 5000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_missing_file(tmp_path, subprocess_env):
    proc = cli(["analyze", tmp_path / "nope.mcap"], subprocess_env, check=False)
    assert proc.returncode == 2 and "nope.mcap: no such file" in proc.stderr


def test_mcap_without_ball_pose(tmp_path, subprocess_env):
    from mcap.writer import Writer
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        cid = w.register_channel("/chatter", "cdr", sid)
        w.add_message(cid, log_time=1, publish_time=1, data=b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00")
        w.finish()
    proc = cli(["analyze", path], subprocess_env, check=False)
    assert proc.returncode == 1 and "ball_pose" in proc.stderr and "chatter" in proc.stderr


def test_too_few_samples(tmp_path, default_params_file, subprocess_env):
    path = tmp_path / "short.mcap"
    cli(["simulate", "--params", default_params_file, "--duration", "0.01", "--out", path], subprocess_env)
    proc = cli(["analyze", path], subprocess_env, check=False)
    assert proc.returncode == 1 and "too few samples" in proc.stderr

"""``spherical-joint-sim simulate``: CSV output, overrides and clear errors."""
from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from spherical_joint_sim.cli import main
from spherical_joint_sim.core.samples import CSV_HEADER
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import simulate


def test_simulate_writes_one_row_per_sample(tmp_path, default_params_file, capsys):
    out = tmp_path / "run.csv"
    png = tmp_path / "pattern.png"
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.02",
                 "--out", str(out), "--plot", str(png)]) == 0
    assert str(out.resolve()) in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0] == CSV_HEADER
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (21, 13)
    assert np.allclose(data[:, 0], np.arange(21) * 1e-3)
    ref = simulate(Scene.from_yaml(default_params_file), 0.02)
    assert np.array_equal(data[:, 1:4], ref.ball_position)
    assert np.array_equal(data[:, 7:10], ref.force)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_set_overrides_a_parameter(tmp_path, default_params_file):
    out = tmp_path / "run.csv"
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.005",
                 "--set", "node.rate=2000", "--out", str(out)]) == 0
    assert np.loadtxt(out, delimiter=",", skiprows=1).shape == (11, 13)


def test_bad_parameter_is_named(tmp_path, default_params_file, capsys):
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.01",
                 "--set", "joint.clearance=-1", "--out", str(tmp_path / "x.csv")]) == 2
    assert "joint.clearance = -1.0 is out of range" in capsys.readouterr().err
    assert main(["simulate", "--params", str(tmp_path / "nope.yaml"), "--duration", "0.01",
                 "--out", str(tmp_path / "x.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.01",
                 "--out", str(tmp_path / "x.txt")]) == 2
    assert "unknown file type" in capsys.readouterr().err


def test_module_entry_point(tmp_path, default_params_file, python, subprocess_env):
    out = tmp_path / "run.csv"
    res = subprocess.run([python, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
                          "--duration", "0.003", "--out", str(out)], env=subprocess_env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert out.read_text().startswith(CSV_HEADER)


def test_sigterm_leaves_a_complete_file(tmp_path, default_params_file, python, subprocess_env):
    """A long run stopped by SIGTERM exits 130 and its CSV holds whole rows only."""
    import signal
    import time
    out = tmp_path / "long.csv"
    proc = subprocess.Popen([python, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
                             "--duration", "600", "--out", str(out)], env=subprocess_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and (not out.exists() or out.stat().st_size < 200_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted at t =" in err
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape[1] == 13 and data.shape[0] > 100
    assert np.all(np.diff(data[:, 0]) > 0)


@pytest.mark.parametrize("suffix", [".csv", ".mcap"])
def test_full_disk_says_how_many_samples_the_file_keeps(tmp_path, default_params_file, python, subprocess_env,
                                                        suffix):
    """A write error in the middle of a run (here the file-size limit, as a full disk would): one line
    that names the file and the samples it keeps, the number a read of it gives back (it said
    '(1 samples written)' while 276 were kept)."""
    import resource
    from spherical_joint_sim.analysis.runs import load_run
    out = tmp_path / f"small{suffix}"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (200_000, 200_000))     # (Python ignores SIGXFSZ)

    res = subprocess.run([python, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
                          "--duration", "2", "--out", str(out)], env=subprocess_env, capture_output=True,
                         text=True, timeout=300, preexec_fn=limit)
    err = [line for line in res.stderr.splitlines() if "compil" not in line]
    assert res.returncode == 2 and len(err) == 1, res.stderr
    kept = int(re.search(r"\((\d+) samples kept in ", err[0]).group(1))
    assert str(out) in err[0] and "File too large" in err[0]
    run = load_run(out)
    assert kept == len(run.t) > 100
    assert run.truncated == (suffix == ".csv")           # the MCAP got its summary; the CSV a cut row


def test_simulate_records_the_markers_of_the_node(tmp_path, default_params_file):
    """simulate's MCAP holds the node's topics, markers too: a MarkerArray at node.marker_rate (10 Hz)
    of simulated time, which rosbags (an independent reader) decodes into the message the node's
    MarkerPublisher serializes with rclpy for the same sample, field for field (the bytes differ
    only in CDR padding, which rclpy leaves uninitialised)."""
    import dataclasses
    from pathlib import Path
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from spherical_joint_sim.recording import read_run
    from spherical_joint_sim.ros.markers import MarkerPublisher
    out = tmp_path / "run.mcap"
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.35", "--out", str(out)]) == 0
    reader = AnyReader([Path(out)])
    reader.open()
    (conn,) = [c for c in reader.connections if c.topic == "/markers"]
    assert conn.msgtype == "visualization_msgs/msg/MarkerArray"
    got = [(t, raw, reader.deserialize(raw, conn.msgtype)) for _, t, raw in reader.messages([conn])]
    assert [t for t, _, _ in got] == [0, 100_000_000, 200_000_000, 300_000_000]
    scene = Scene.from_yaml(default_params_file)
    s = simulate(scene, 0.35)
    run = read_run(out)
    np.testing.assert_array_equal(run.ball_position, s.ball_position)

    class Sink:
        def publish(self, msg):
            self.bytes = serialize_message(msg)

    node_side = MarkerPublisher(Sink(), "world")
    for k, (t, raw, msg) in enumerate(got):
        i = 100 * k
        assert [m.id for m in msg.markers] == [0, 1, 2] and msg.markers[0].header.frame_id == "world"
        np.testing.assert_allclose([msg.markers[0].pose.position.x, msg.markers[0].pose.position.y],
                                   s.ball_position[i, :2])
        assert msg.markers[1].scale.x == 2 * (scene["joint.ball_radius"] + scene["joint.clearance"])
        block = dataclasses.replace(s, **{f.name: getattr(s, f.name)[i:i + 1] for f in dataclasses.fields(s)})
        node_side.publish(block, 0, scene)
        assert repr(reader.deserialize(node_side.publisher.bytes, conn.msgtype)) == repr(msg)
    reader.close()
    off = tmp_path / "off.mcap"
    assert main(["simulate", "--params", str(default_params_file), "--duration", "0.05", "--out", str(off),
                 "--set", "node.marker_rate=0"]) == 0
    assert "/markers" not in read_run(off).topics

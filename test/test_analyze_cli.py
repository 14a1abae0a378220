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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_too_few_samples(tmp_path, default_params_file, subprocess_env):
    path = tmp_path / "short.mcap"
    cli(["simulate", "--params", default_params_file, "--duration", "0.01", "--out", path], subprocess_env)
    proc = cli(["analyze", path], subprocess_env, check=False)
    assert proc.returncode == 1 and "too few samples" in proc.stderr


@pytest.fixture(scope="module")
def default_run(tmp_path_factory, default_params_file):
    """The README's default recording (harmonic excitation, 1 s) as MCAP and as CSV."""
    import os
    env = dict(os.environ, PYTHONPATH=str(default_params_file.parents[1]))
    out = tmp_path_factory.mktemp("default")
    for name in ("run.mcap", "run.csv"):
        cli(["simulate", "--params", default_params_file, "--duration", "1", "--out", out / name], env)
    return out, env


@pytest.mark.slow
def test_default_recording_explains_why_no_mode(default_run, tmp_path):
    out, env = default_run
    png = tmp_path / "why.png"
    text = cli(["analyze", out / "run.mcap", "--plot", png], env).stdout
    assert "(no mode stable across orders)" in text
    assert "why no mode was found:" in text
    assert "narrow-band input" in text and "excitation.source: harmonic" in text
    assert "--params config/truss_cell_arma.yaml" in text     # was --set excitation.source=arma: no mode
    assert png.stat().st_size > 5000
    doc = json.loads(cli(["analyze", out / "run.mcap", "--json"], env).stdout)
    assert doc["modes"] == [] and any("narrow-band" in r for r in doc["why_no_modes"])


@pytest.mark.slow
def test_reads_the_csv_of_simulate_and_a_window(default_run, default_params_file):
    out, env = default_run
    doc = json.loads(cli(["analyze", out / "run.csv", "--json", "--start", "0.2", "--end", "0.7"], env).stdout)
    assert doc["n_samples_raw"] == 501                         # 0.2 <= t <= 0.7 at 1 kHz
    assert any("CSV: no excitation column" in p for p in doc["preprocessing"])
    assert any("window 0.2 .. 0.7 s" in p for p in doc["preprocessing"])
    assert any("--params" in r for r in doc["why_no_modes"])  # a CSV has no clearance
    with_params = json.loads(cli(["analyze", out / "run.csv", "--json", "--params", default_params_file],
                                 env).stdout)
    assert not any("contacts unknown" in r for r in with_params["why_no_modes"])
    # the file's clearance counts the CSV's contacts as the recording's own counts the MCAP's (the
    # note above was hidden because the parameters came nested and no contact was counted)
    whole = json.loads(cli(["analyze", out / "run.mcap", "--json"], env).stdout)
    assert with_params["contacts"] == whole["contacts"] and whole["contacts"] > 100
    mcap = json.loads(cli(["analyze", out / "run.mcap", "--json", "--start", "0.2", "--end", "0.7"], env).stdout)
    assert mcap["n_samples_raw"] == 501


@pytest.mark.slow
def test_harmonic_run_lists_its_forced_lines_not_modes(tmp_path, default_params_file, subprocess_env):
    """Issue 21's reproducer: at clearance 0.5 mm the 800 rad/s sine and its fifth harmonic (4000 rad/s,
    folded at 1 kHz to 2 pi 1000 - 4000 = 2283 rad/s) were listed as modes. Now: no natural mode, the
    forcing named, the lines under their own key, the random-excitation scene suggested."""
    path = tmp_path / "h.mcap"
    cli(["simulate", "--params", default_params_file, "--duration", "7.183", "--set", "joint.clearance=5e-4",
         "--out", path], subprocess_env)
    doc = json.loads(cli(["analyze", path, "--json"], subprocess_env).stdout)
    assert doc["modes"] == []
    assert doc["excitation"]["kind"] == "harmonic" and doc["excitation"]["frequency"] == 800.0
    lines = {m["line"]["harmonic"]: m for m in doc["forced"]}
    assert lines and all(abs(m["frequency"] - m["line"]["frequency"]) <= 40.0 for m in doc["forced"])
    assert 1 in lines and lines[1]["frequency"] == pytest.approx(800.0, rel=0.05)
    assert any("800 rad/s" in r and "config/truss_cell_arma.yaml" in r for r in doc["why_no_modes"])
    for key in ("structure", "order", "dt", "decimation", "n_samples", "preprocessing", "rejected"):
        assert key in doc
    text = cli(["analyze", path], subprocess_env).stdout
    assert "no natural mode: harmonic excitation at 800 rad/s" in text and "forced lines" in text
    assert "the forcing frequency" in text


@pytest.mark.parametrize("args, match", [
    (["--start", "0.5", "--end", "0.2"], "--end 0.2 must be later than --start 0.5"),
    (["--start", "nan"], "--start must be a finite time"),
    (["--decimate", "x"], "--decimate"),
    (["--params", "/nonexistent.yaml"], "--params /nonexistent.yaml"),
])
def test_bad_options_exit_2(default_run, args, match):
    out, env = default_run
    proc = cli(["analyze", out / "run.mcap", *args], env, check=False)
    assert proc.returncode == 2 and match in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.fixture(scope="module")
def synthetic_recording(tmp_path_factory):
    """30 000 synthetic samples at 1 kHz in blocks, as simulate writes them (chunks of 0.5 s)."""
    from spherical_joint_sim.recording import McapRecorder
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    path = tmp_path_factory.mktemp("pieces") / "run.mcap"
    with McapRecorder(path, {"joint": {"clearance": 1e-3}}) as rec:
        for s in range(0, 30_000, 2500):
            rec.write(synthetic_samples(2500, start=s))
    return path


@pytest.mark.parametrize("start, end", [(None, None), (3.21, 17.0), (None, 9.9995), (12.0, None),
                                        (0.0, 29.999)])
def test_long_run_read_in_pieces_equals_one_read(synthetic_recording, monkeypatch, start, end):
    """load_run reads a long window in time pieces; put together they are read_run's one read, sample
    for sample (a sample on a cut between pieces taken once), and only the window is asked for."""
    from spherical_joint_sim.analysis import runs
    from spherical_joint_sim.recording import read_run
    whole = read_run(synthetic_recording, start=start, end=end)
    calls = []

    def spy(path, start=None, end=None, **options):
        calls.append((start, end))
        return read_run(path, start=start, end=end, **options)

    monkeypatch.setattr(runs, "PIECE_SAMPLES", 4000)
    monkeypatch.setattr("spherical_joint_sim.recording.read_run", spy)
    run = runs.load_run(synthetic_recording, start, end, force=False)
    assert len(calls) >= 2
    assert calls[0][0] == start and calls[-1][1] == end                 # the window asked for, tiled
    assert all(b == a for (_, b), (a, _) in zip(calls, calls[1:]))
    inner = [x for c in calls for x in c if x is not None]
    assert all((start is None or x >= start) and (end is None or x <= end) for x in inner)
    for name in ("t", "ball_position", "socket_position", "excitation"):
        got = getattr(run, name)
        np.testing.assert_array_equal(got, getattr(whole, name))
        assert got.flags.c_contiguous                                   # no view of the reader's pose rows
    assert run.force is None and run.parameters == {"joint.clearance": 1e-3}
    full = runs.load_run(synthetic_recording, start, end)            # force kept by default
    np.testing.assert_array_equal(full.force, whole.force)


def test_params_file_gives_a_csv_its_clearance(tmp_path, default_params_file):
    """analyze --params FILE: the file's parameters come as the one flat map, so the contacts of a CSV
    are counted (they were not: a nested map has no 'joint.clearance', and the note that says the
    contacts are unknown was suppressed because parameters were given)."""
    from spherical_joint_sim.analysis.identification.diagnosis import why_no_modes
    from spherical_joint_sim.analysis.runs import RunPieces
    from spherical_joint_sim.cli.analyze import _Contacts, load_parameters
    from spherical_joint_sim.cli.simulate import CsvWriter
    from spherical_joint_sim.recording.synthetic import synthetic_samples
    params = load_parameters(default_params_file)
    assert params["joint.clearance"] == 1e-3 and "joint" not in params
    path = tmp_path / "run.csv"
    writer = CsvWriter(path)
    s = synthetic_samples(400)
    s.ball_position[:] = 0.0
    s.socket_position[:] = 0.0
    s.ball_position[100:110, 0] = 2e-3                    # two contacts: 10 samples, then 5
    s.ball_position[300:305, 1] = -1.5e-3
    writer.write(s)
    writer.close()
    contacts = _Contacts(params)
    for piece in RunPieces(path, socket_as_input=True):
        contacts(piece)
    assert contacts.onsets == 2 and contacts.fraction == 15 / 400
    assert any("contacts unknown" in r for r in why_no_modes(None, parameters={"joint": {"clearance": 1e-3}}))

"""Sweeps: seed derivation, grid, statistics, local processes vs a Dask LocalCluster, CSV columns."""
from __future__ import annotations

import csv
import math
import json
import subprocess
import sys

import numpy as np
import pytest

from spherical_joint_sim.core.arma import ArmaProcess, rng_streams
from spherical_joint_sim.core.samples import Samples
from spherical_joint_sim.analysis.sweep import (Axis, Sweep, contact_count, derive_seed, make_tasks, parse_vary,
                                       run_metrics, summarize, write_outputs)


def oscillator_run(parameters, duration):
    """Cheap injected run function: a ball on a spring pushed by the ARMA socket motion through a
    one-sided contact, with a random contact stiffness factor from the friction stream (eq. 26 style)."""
    ex_rng, fr_rng = rng_streams(parameters["excitation.seed"])
    n = int(round(duration * 1000)) + 1
    socket = ArmaProcess([1.5, -0.9], [0.3], 1e-4, ex_rng).draw(n)
    mu = 1.0 + 0.1 * fr_rng.standard_normal(n)
    delta, k = parameters["joint.clearance"], 1e5
    x = v = 0.0
    xs, fs, pen = np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(n):
        lam = abs(x - socket[i]) - delta
        f = -k * mu[i] * lam * np.sign(x - socket[i]) if lam >= 0 else 0.0
        v += 1e-3 * (f - 1e3 * x - 0.5 * v) / 0.05
        x += 1e-3 * v
        xs[i], fs[i], pen[i] = x, f, lam
    z = np.zeros((n, 3))
    vec = lambda a: np.column_stack([a, np.zeros(n), np.zeros(n)])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return Samples(t=np.arange(n) * 1e-3, ball_position=vec(xs), ball_orientation=quat, ball_velocity=z,
                   ball_angular_velocity=z, socket_position=vec(socket), socket_orientation=quat,
                   force=vec(fs), torque=z, excitation=vec(socket), penetration=pen, energy=np.zeros(n))


BASE = {"joint.clearance": 1e-4, "excitation.seed": 5}


def test_derive_seed_deterministic_distinct():
    seeds = {derive_seed(5, p, r) for p in range(20) for r in range(10)}
    assert len(seeds) == 200
    assert derive_seed(5, 3, 7) == derive_seed(5, 3, 7)
    assert derive_seed(5, 3, 7) != derive_seed(6, 3, 7)
    assert 0 <= derive_seed(0, 0, 0) < 2 ** 63
    expected = np.random.SeedSequence(5, spawn_key=(3, 7)).generate_state(1, np.uint64)[0] >> np.uint64(1)
    assert derive_seed(5, 3, 7) == int(expected)
    with pytest.raises(ValueError, match="point"):
        derive_seed(1, -1, 0)


def test_parse_vary():
    a = parse_vary("joint.clearance=1e-5:2e-3:20")
    assert a.name == "joint.clearance" and len(a.values) == 20
    assert a.values[0] == 1e-5 and a.values[-1] == pytest.approx(2e-3)
    g = parse_vary("joint.clearance=1e-5:1e-3:3", log=True)
    assert g.values == pytest.approx((1e-5, 1e-4, 1e-3))
    assert parse_vary("ball.mass=0.1,0.2").values == (0.1, 0.2)
    for bad in ("joint.clearance", "x=1:2", "x=1:2:0", "x=a,b", "x=-1:1:3"):
        with pytest.raises(ValueError, match="--vary"):
            parse_vary(bad, log=bad.startswith("x=-1"))


def test_tasks_grid_order_and_seeds():
    axes = [Axis("joint.clearance", (1e-4, 2e-4)), Axis("joint.friction_coefficient", (0.06, 0.1, 0.2))]
    tasks = make_tasks(BASE, axes, runs=2, duration=0.1, base_seed=9)
    assert len(tasks) == 12
    assert [t.point for t in tasks[:6]] == [0, 0, 1, 1, 2, 2]
    assert tasks[2].values == {"joint.clearance": 1e-4, "joint.friction_coefficient": 0.1}
    assert tasks[5].parameters["excitation.seed"] == derive_seed(9, 2, 1)
    # a point's seeds do not depend on the rest of the grid
    other = make_tasks(BASE, axes[:1], runs=2, duration=0.1, base_seed=9)
    assert other[1].seed == tasks[1].seed


def test_metrics_contact_count_and_summary():
    assert contact_count(np.array([-1, 0, 1, -1, -1, 2, -1])) == 2
    assert contact_count(np.array([0.0, -1, 1])) == 2
    s = summarize([1.0, 2.0, 3.0, np.nan])
    assert s["mean"] == 2.0 and s["std"] == 1.0 and s["n"] == 3
    assert s["ci_high"] - 2.0 == pytest.approx(4.302652729911275 / np.sqrt(3))
    samples = oscillator_run({**BASE, "excitation.seed": 1}, 0.2)
    m = run_metrics(samples)
    assert m["peak_force"] == pytest.approx(np.abs(samples.force[:, 0]).max())
    assert m["contacts"] == contact_count(samples.penetration) > 0


def _sweep(runs=3):
    return Sweep(BASE, [Axis("joint.clearance", (5e-5, 1e-4, 2e-4))], runs=runs, duration=0.2,
                 fixed={}, identify={"max_order": 8}, function=oscillator_run)


@pytest.fixture(scope="module")
def in_process():
    return _sweep().run(workers=1)


@pytest.mark.slow
def test_local_processes_equal_in_process(in_process):
    pooled = _sweep().run(workers=2, chunk=2)
    assert _numbers(pooled.runs) == _numbers(in_process.runs)
    assert _numbers(pooled.points) == _numbers(in_process.points)


def _real_sweep(default_params_file):
    """The real simulation (random ARMA excitation and random friction D > 0), tiny grid."""
    from spherical_joint_sim.core.scene import Scene
    scene = Scene.from_yaml(default_params_file).with_values({"joint.friction_variation": 0.02})
    return Sweep(scene.to_parameters(), [Axis("joint.clearance", (2e-4, 1e-3))], runs=2, duration=0.05,
                 identify={"max_order": 8})


@pytest.mark.slow
def test_dask_local_cluster_equals_local_bit_for_bit(in_process, default_params_file):
    distributed = pytest.importorskip("distributed")
    local_fake = _sweep().run(workers=2)
    local_real = _real_sweep(default_params_file).run(workers=2)
    with distributed.LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1,
                                  dashboard_address=None, processes=True) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        on_dask = _sweep().run(scheduler=cluster.scheduler_address)
        real_on_dask = _real_sweep(default_params_file).run(scheduler=cluster.scheduler_address)
    assert _numbers(on_dask.runs) == _numbers(local_fake.runs) == _numbers(in_process.runs)
    assert _numbers(on_dask.points) == _numbers(in_process.points)
    assert _numbers(real_on_dask.runs) == _numbers(local_real.runs)
    assert len({r["peak_force"] for r in local_real.runs if r["point"] == 0}) == 2   # seeds differ


def _numbers(rows):
    """Every value but the wall time, as exact reprs (bit-for-bit comparison, NaN equal to NaN)."""
    return [{k: repr(v) for k, v in r.items() if k != "wall_time"} for r in rows]


def test_statistics_follow_runs(in_process):
    res = in_process
    assert len(res.points) == 3 and all(p["runs"] == 3 for p in res.points)
    for p in res.points:
        peaks = [r["peak_force"] for r in res.runs if r["point"] == p["point"]]
        assert p["peak_force_mean"] == pytest.approx(np.mean(peaks))
        assert p["peak_force_ci_low"] <= p["peak_force_mean"] <= p["peak_force_ci_high"]
    assert len({r["seed"] for r in res.runs}) == 9
    # runs differ (random excitation and friction), identification found the link mode somewhere
    assert len({r["peak_force"] for r in res.runs}) == 9
    assert any(np.isfinite(r["frequency_1"]) for r in res.runs)


def test_outputs_csv_columns_json_png(in_process, tmp_path):
    paths = write_outputs(in_process, tmp_path / "out")
    with open(paths["points"]) as f:
        rows = list(csv.DictReader(f))
    cols = list(rows[0])
    assert cols[:3] == ["point", "joint.clearance", "runs"]
    for m in ("peak_force", "rms_force", "contacts", "contact_fraction", "frequency_1", "damping_1"):
        for s in ("mean", "std", "ci_low", "ci_high"):
            assert f"{m}_{s}" in cols
    assert float(rows[1]["peak_force_mean"]) == in_process.points[1]["peak_force_mean"]
    with open(paths["runs"]) as f:
        runs = list(csv.DictReader(f))
    assert len(runs) == 9 and list(runs[0])[:4] == ["point", "run", "seed", "joint.clearance"]
    doc = json.loads(open(paths["json"]).read())
    assert doc["config"]["runs"] == 3 and len(doc["points"]) == 3
    assert open(paths["plot"], "rb").read(4) == b"\x89PNG"


@pytest.mark.slow
def test_sweep_cli_real_simulation(tmp_path, default_params_file, subprocess_env):
    """The command on the real simulation: tiny grid, table on stdout, files in DIR."""
    out = tmp_path / "sweep"
    proc = subprocess.run(
        [sys.executable, "-m", "spherical_joint_sim", "sweep", "--params", str(default_params_file),
         "--vary", "joint.clearance=1e-4:1e-3:2", "--runs", "2", "--duration", "0.05",
         "--out", str(out), "--workers", "1", "--progress", "on"],
        capture_output=True, text=True, env=subprocess_env, timeout=180)
    assert proc.returncode == 0, proc.stderr
    assert "joint.clearance" in proc.stdout and "peak F [N]" in proc.stdout
    assert "4/4 runs" in proc.stderr
    with open(out / "points.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["joint.clearance"]) for r in rows] == [1e-4, 1e-3]
    assert all(float(r["peak_force_mean"]) >= 0 for r in rows)


@pytest.mark.slow
def test_sweep_cli_errors(tmp_path, default_params_file, subprocess_env):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "spherical_joint_sim", "sweep", "--params",
                               str(default_params_file), "--out", str(tmp_path), *args],
                              capture_output=True, text=True, env=subprocess_env, timeout=60)
    p = run("--vary", "joint.clearnce=1e-4:1e-3:2")
    assert p.returncode == 2 and "joint.clearnce" in p.stderr
    p = run("--vary", "joint.clearance=-1:1e-3:2")
    assert p.returncode == 2 and "joint.clearance" in p.stderr
    p = run("--vary", "joint.clearance=1e-4", "--runs", "0")
    assert p.returncode == 2 and "--runs must be >= 1" in p.stderr


def test_reference_frequencies_for_fig8():
    params = {"ball.link_stiffness": 1e4, "ball.mass": 0.05, "socket.mass": 0.1,
              "socket.link_stiffness": 1e4, "socket.mode": "dynamic", "excitation.seed": 1}
    refs = Sweep(params, [Axis("joint.clearance", (1e-4,))], runs=1, duration=0.1).references()
    assert refs["sqrt(Ks/m)"] == pytest.approx(np.sqrt(1e4 / 0.05))
    assert refs["sqrt(Ks/(m+m1))"] == pytest.approx(np.sqrt(1e4 / 0.15))
    assert refs["sqrt((Ks+K1)/(m+m1))"] == pytest.approx(np.sqrt(2e4 / 0.15))
    assert Sweep(params, [Axis("ball.mass", (0.1,))], runs=1, duration=0.1).references() == {}


def test_contact_onsets_are_one_definition():
    """The sweep's count, the statistics' onsets and the node's streaming count agree (a block may
    start in contact: the sample before decides)."""
    from spherical_joint_sim.core.samples import contact_onsets
    pen = np.array([0.0, -1, 1, 2, -1, -1, 3, -1])
    assert contact_onsets(pen).tolist() == [0, 2, 6] and contact_count(pen) == 3
    assert sum(contact_onsets(b, bool(prev >= 0)).size for b, prev in ((pen[:3], -1.0), (pen[3:], pen[2]))) == 3


def test_sweep_plot_panels_units_and_intervals(in_process, tmp_path):
    """Axis label with the parameter table's unit, no panel without numbers, no interval below zero."""
    from spherical_joint_sim.analysis.sweep import axis_label, plotted_metrics
    assert axis_label("joint.clearance") == "joint.clearance [m]"
    assert axis_label("joint.friction_coefficient") == "joint.friction_coefficient"
    assert "frequency_1" in [m for m, _ in plotted_metrics(in_process)]
    no_modes = Sweep(BASE, [Axis("joint.clearance", (5e-5, 1e-4, 2e-4))], runs=3, duration=0.2,
                                  fixed={}, identify=None, function=oscillator_run).run(workers=1)
    assert [m for m, _ in plotted_metrics(no_modes)] == ["peak_force", "rms_force", "contacts"]
    write_outputs(no_modes, tmp_path)
    assert (tmp_path / "sweep.png").stat().st_size > 5000
    for res in (in_process, no_modes):
        for p in res.points:
            for m in ("peak_force", "rms_force", "contacts", "contact_fraction"):
                assert p[f"{m}_ci_low"] >= 0.0 and p[f"{m}_ci_low"] <= p[f"{m}_mean"] <= p[f"{m}_ci_high"]


def test_scheduler_without_dask_names_the_extra(monkeypatch, capsys, tmp_path, default_params_file):
    """--scheduler without Dask: one line naming the extra, exit 2, nothing run."""
    import builtins
    from spherical_joint_sim.cli import main
    real_import = builtins.__import__
    monkeypatch.setattr(builtins, "__import__", lambda name, *a, **k: (_ for _ in ()).throw(
        ImportError(name)) if name.startswith("distributed") else real_import(name, *a, **k))
    code = main(["sweep", "--params", str(default_params_file), "--vary", "joint.clearance=1e-4,2e-4",
                 "--runs", "1", "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"])
    assert code == 2 and not (tmp_path / "points.csv").exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'spherical_joint_sim[cluster]'" in err[0] and "--scheduler" in err[0]


def test_unreachable_scheduler_is_one_line(monkeypatch, capsys, tmp_path, default_params_file):
    """A scheduler that cannot be reached: one line naming --scheduler, exit 2 (no traceback)."""
    from spherical_joint_sim.analysis import sweep as sweep_module
    from spherical_joint_sim.cli import main

    def client(address):
        raise OSError(f"Timed out trying to connect to {address} after 30 s")
    monkeypatch.setattr(sweep_module, "dask_client", lambda: (client, None))
    code = main(["sweep", "--params", str(default_params_file), "--vary", "joint.clearance=1e-4,2e-4",
                 "--runs", "1", "--duration", "0.01", "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert err[0].startswith("spherical-joint-sim sweep: --scheduler tcp://127.0.0.1:1: Timed out")


def test_a_run_that_diverges_is_counted_not_fatal(tmp_path):
    """Monte Carlo sweeps go on when one configuration diverges: its runs are counted as failed and
    left out of the statistics (the printed friction law at a large socket spin does diverge)."""
    from spherical_joint_sim.analysis.sweep import Axis, Sweep
    from spherical_joint_sim.core.scene import Scene
    base = Scene.default().to_parameters()
    sweep = Sweep(base, [Axis("socket.angular_velocity", ([0.0, 0.0, 50.0], [0.0, 0.0, 1e4]))], runs=2,
                  duration=0.3, fixed={"model.friction": "paper", "excitation.source": "harmonic"})
    res = sweep.run(workers=1)
    calm, wild = res.points
    assert calm["failed_runs"] == 0 and wild["failed_runs"] == 2
    assert all("diverged" in r["failed"] for r in res.runs if r["point"] == wild["point"])
    assert math.isnan(wild["peak_force_mean"]) and calm["peak_force_mean"] > 0


def test_paper_study_names_the_points_where_every_run_diverged():
    """tools/paper_study.py: a sweep point whose runs all failed has no mark in its figure; the page
    names those clearances per curve instead of leaving them out silently."""
    import importlib.util
    from types import SimpleNamespace
    from spherical_joint_sim.analysis.sweep import Axis
    from pathlib import Path
    tool = Path(__file__).resolve().parents[1] / "tools" / "paper_study.py"
    spec = importlib.util.spec_from_file_location("paper_study", tool)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    mu = "joint.friction_coefficient"
    pts = [{"joint.clearance": c, mu: f, "failed_runs": failed}
           for c, f, failed in ((1e-5, 0.06, 3), (1e-5, 0.1, 3), (3e-5, 0.06, 3), (3e-5, 0.1, 1), (1e-4, 0.1, 0))]
    res = SimpleNamespace(points=pts, axes=[Axis("joint.clearance", (1e-5, 3e-5, 1e-4)), Axis(mu, (0.06, 0.1))])
    study.note_failed(res, "fig7_x.png", runs=3)
    assert study.FIGURE_NOTES == ["`fig7_x.png`: every run diverged at clearance 1e-05, 3e-05 m "
                                  f"({mu} 0.06); 1e-05 m ({mu} 0.1): no mark there (the curves start or stop "
                                  "short of the axis)."]
    study.note_failed(SimpleNamespace(points=pts[4:], axes=res.axes), "fig7_y.png", runs=3)
    assert len(study.FIGURE_NOTES) == 1

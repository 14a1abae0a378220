"""The benchmark command: its files, its rows, its error measures."""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from spherical_joint_sim.analysis import bench
from spherical_joint_sim.analysis import accuracy
from spherical_joint_sim.cli import main
from spherical_joint_sim.core.samples import Samples
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import simulate


@pytest.fixture(scope="module")
def base(default_params_file) -> Scene:
    return Scene.from_yaml(default_params_file)


def test_bench_writes_json_markdown_and_plot(tmp_path, base, monkeypatch):
    monkeypatch.setattr(bench, "SCIPY", {"DOP853": (1e-6,), "LSODA": (1e-6,)})
    result = bench.run({"planar": bench.planar_scene(base)}, tmp_path, duration=0.06, peer_duration=0.03,
                       horizon=0.03, quick=True, compile_probe=False)
    for name in ("bench.json", "bench.md", "work_precision.png"):
        assert (tmp_path / name).stat().st_size > 0
    rows = json.loads((tmp_path / "bench.json").read_text())["rows"]
    ours = [r for r in rows if r["family"] == "ours" and r["method"] == "dop853"]
    assert ours and all(np.isfinite(r["error"]) and r["wall_per_second"] > 0 for r in ours)
    assert all(r["compile_s"] >= 0 for r in ours)
    assert {r["method"] for r in rows if r["family"] == "scipy"} == {"DOP853", "LSODA"}
    assert any(r["method"] == "paper_euler" and "largest stable" in r["setting"] for r in rows)
    exudyn_rows = [r for r in rows if r["family"] == "exudyn"]
    if bench.exudyn_available():                               # measured rows, each with its error
        assert len(exudyn_rows) >= 2 and any(np.isfinite(r["error"]) for r in exudyn_rows)
        assert all(np.isfinite(r["error"]) or r["note"] for r in exudyn_rows)
    else:                                                      # one row that says why, with no numbers
        assert len(exudyn_rows) == 1 and exudyn_rows[0]["note"] == "exudyn not installed"
        assert not np.isfinite(exudyn_rows[0]["wall_per_second"]) and not np.isfinite(exudyn_rows[0]["error"])
    md = (tmp_path / "bench.md").read_text()
    assert "| planar | ours:dop853 |" in md and "reference horizon" in md
    assert "planar/scipy" in result["speedups"]


def test_cli_rejects_unknown_scene(tmp_path, capsys):
    assert main(["bench", "--scenes", "moon", "--out", str(tmp_path)]) == 2
    assert "moon" in capsys.readouterr().err


def test_reference_horizon_and_pointwise_error(base):
    scene = bench.planar_scene(base)
    ref = accuracy.reference(scene, 0.03, max_horizon=0.03)
    assert 0 < ref.horizon <= 0.03 and ref.agreement <= accuracy.AGREE
    loose = simulate(scene.with_values({"solver.method": "dop853", "solver.rtol": 1e-5, "solver.atol": 1e-8}), 0.03)
    assert ref.error(ref.samples) == 0.0
    assert 0 < ref.error(loose) < 1.0


def test_statistics_have_confidence_intervals(base):
    s = simulate(base.with_values({"node.rate": 5000.0, "solver.method": "dop853"}), 0.3)
    st = accuracy.statistics(s, base["excitation.direction"], skip=0.02, batches=6)
    for name in ("rms_force", "peak_force", "contacts_per_second", "rms_displacement"):
        value, half = st[name]
        assert value > 0 and 0 < half < value
    w, psd, lo, hi = st["psd"]
    assert np.all(lo <= psd) and np.all(psd <= hi)      # (the band's meaning: test_psd_band_covers_...)
    assert accuracy.compare_statistics(st, st)["rms_force"] == 0.0
    louder = accuracy.statistics(replace(s, force=1.1 * s.force), base["excitation.direction"], skip=0.02,
                                 batches=6)
    dev = accuracy.compare_statistics(louder, st)
    assert dev["rms_force"] == pytest.approx(0.1) and dev["peak_force"] == pytest.approx(0.1)
    assert dev["rms_displacement"] == 0.0


def test_psd_band_covers_the_true_spectrum():
    """The chi-square band of the Welch PSD holds the true PSD of white noise at about the stated level
    (95 %), and the stated level is what sets its width."""
    rng = np.random.default_rng(3)
    n, dt, sigma = 40_000, 1e-4, 2e-6
    x = sigma * rng.standard_normal(n)
    z = np.zeros((n, 3))
    samples = Samples(t=np.arange(n) * dt, ball_position=np.column_stack([x, z[:, :2]]),
                      ball_orientation=np.tile([0.0, 0, 0, 1], (n, 1)), ball_velocity=z,
                      ball_angular_velocity=z, socket_position=z, socket_orientation=np.tile([0.0, 0, 0, 1], (n, 1)),
                      force=z + 1.0 + rng.random((n, 3)), torque=z, excitation=z, penetration=-np.ones(n),
                      energy=np.zeros(n))
    true = sigma ** 2 * dt / np.pi                    # one-sided PSD per rad/s of white noise
    for level, (low, high) in ((0.95, (0.90, 0.99)), (0.5, (0.4, 0.6))):
        w, psd, lo, hi = accuracy.statistics(samples, batches=20, level=level)["psd"]
        inner = slice(1, -1)                           # DC and Nyquist bins have half the dof
        covered = np.mean((lo[inner] <= true) & (true <= hi[inner]))
        assert low <= covered <= high, (level, covered)


def test_mean_interval_t_and_bootstrap():
    from scipy import stats
    v = np.array([0.1, 0.2, 5.0])
    lo, hi = accuracy.mean_interval(v)
    assert (lo, hi) == pytest.approx(stats.t.interval(0.95, 2, loc=v.mean(), scale=stats.sem(v)))
    assert lo < 0                                         # what the t interval does to a skewed positive sample
    blo, bhi = accuracy.mean_interval(v, nonnegative=True)
    assert v.min() <= blo <= v.mean() <= bhi <= v.max()
    assert accuracy.mean_interval([2.0, 2.0]) == (2.0, 2.0)
    assert all(np.isnan(accuracy.mean_interval([1.0])))


def test_windows_of_a_long_run(tmp_path):
    """bench --windows: the default method's cost per simulated second in windows of one run."""
    from spherical_joint_sim.analysis import bench as B
    assert B.parse_windows("0:1,2:3.5") == [(0.0, 1.0), (2.0, 3.5)]
    for bad in ("1:0", "0:1,0.5:2", "a:b", "3"):
        with pytest.raises(ValueError, match="--windows"):
            B.parse_windows(bad)
    rows = B.horizon_windows(Scene.default(), [(0.0, 0.05), (0.1, 0.15)], block=0.02)
    assert [r["window"] for r in rows] == ["0-0.05 s", "0.1-0.15 s"]
    assert all(r["cpu_ms_per_s"] > 0 and r["steps_per_s"] > 0 for r in rows) and rows[0]["ratio_to_first"] == 1.0
    assert main(["bench", "--windows", "0:0.02", "--out", str(tmp_path)]) == 0
    assert "CPU ms / sim s" in (tmp_path / "windows.md").read_text() and (tmp_path / "windows.json").exists()


def test_work_precision_legend_covers_no_curve_and_no_line_name():
    """The legend sits below the axes: outside the data area, apart from the 'real time' labels."""
    rows = [bench.Row(scene, "ours", "dop853", f"rtol={r:g}", 1.0, w, error=e)
            for scene in ("planar", "reference") for r, w, e in ((1e-6, 3e-3, 1e-3), (1e-9, 5e-3, 1e-7))]
    rows += [bench.Row("reference", "scipy", "DOP853", "rtol=1e-10", 0.2, 4.0, error=1e-7)]
    fig = bench.work_precision_figure(rows, ("dop853", "rtol=1e-09"))
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        box, legend = ax.get_window_extent(renderer), ax.get_legend().get_window_extent(renderer)
        assert legend.y1 <= box.y0                       # below the axes
        names = [t for t in ax.texts if "real time" in t.get_text()]
        assert len(names) == 2 and not any(t.get_window_extent(renderer).overlaps(legend) for t in names)

"""The benchmark command: its files, its rows, its error measures."""
from __future__ import annotations

import json

import numpy as np
import pytest

from spherical_joint_sim.analysis import bench
from spherical_joint_sim.analysis import accuracy as errors
from spherical_joint_sim.cli import main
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
    assert any(r["family"] == "exudyn" for r in rows)          # a result or a 'not installed' note
    md = (tmp_path / "bench.md").read_text()
    assert "| planar | ours:dop853 |" in md and "reference horizon" in md
    assert "planar/scipy" in result["speedups"]


def test_cli_rejects_unknown_scene(tmp_path, capsys):
    assert main(["bench", "--scenes", "moon", "--out", str(tmp_path)]) == 2
    assert "moon" in capsys.readouterr().err


def test_reference_horizon_and_pointwise_error(base):
    scene = bench.planar_scene(base)
    ref = errors.reference(scene, 0.03, max_horizon=0.03)
    assert 0 < ref.horizon <= 0.03 and ref.agreement <= errors.AGREE
    loose = simulate(scene.with_values({"solver.method": "dop853", "solver.rtol": 1e-5, "solver.atol": 1e-8}), 0.03)
    assert ref.error(ref.samples) == 0.0
    assert 0 < ref.error(loose) < 1.0


def test_statistics_have_confidence_intervals(base):
    s = simulate(base.with_values({"node.rate": 5000.0, "solver.method": "dop853"}), 0.3)
    st = errors.statistics(s, base["excitation.direction"], skip=0.02, batches=6)
    for name in ("rms_force", "peak_force", "contacts_per_second", "rms_displacement"):
        value, half = st[name]
        assert value > 0 and 0 < half < value
    w, psd, lo, hi = st["psd"]
    assert np.all(lo <= psd) and np.all(psd <= hi)
    assert errors.compare_statistics(st, st)["rms_force"] == 0.0

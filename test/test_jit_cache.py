"""The numba cache is keyed on the compiled sources, so a physics change never runs stale kernels."""
from __future__ import annotations

import pytest

import shutil

from spherical_joint_sim.core import jit as _jit


def test_cache_dir_changes_with_kernel_sources(tmp_path, monkeypatch):
    pkg = tmp_path / "spherical_joint_sim"
    shutil.copytree(_jit.Path(_jit.__file__).parents[1], pkg, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(_jit, "__file__", str(pkg / "core" / "jit.py"))
    before = _jit.source_hash()
    (pkg / "cli" / "simulate.py").write_text("# not compiled\n")
    assert _jit.source_hash() == before
    contact = pkg / "physics" / "contact.py"
    contact.write_text(contact.read_text() + "\n# changed\n")
    changed = _jit.source_hash()
    assert changed != before
    csv = pkg / "core" / "csvfile.py"            # a kernel outside physics/ and integrators/
    csv.write_text(csv.read_text() + "\n# changed\n")
    assert _jit.source_hash() != changed


def test_unwritable_user_cache_falls_back_to_temp(tmp_path, monkeypatch):
    blocked = tmp_path / "file-not-dir"
    blocked.write_text("")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocked))
    path = _jit.cache_dir()
    assert path.is_dir() and not str(path).startswith(str(blocked))


def test_stale_caches_of_other_sources_are_pruned(tmp_path):
    """Old hash-keyed cache directories go after STALE_DAYS unused; the current and recent ones stay."""
    import os
    import time
    parent = tmp_path / "spherical_joint_sim"
    current, recent, stale, other = (parent / n for n in ("numba-cur", "numba-recent", "numba-stale", "keep-me"))
    for d in (current, recent, stale, other):
        d.mkdir(parents=True)
        (d / "x.nbi").write_bytes(b"0")
    old = time.time() - (_jit.STALE_DAYS + 1) * 86400.0
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    os.utime(current, (old, old))           # the current one is never removed, however old
    assert _jit.prune_stale_caches(current) == [stale]
    assert current.exists() and recent.exists() and other.exists() and not stale.exists()


PROBE = '''
from spherical_joint_sim.core.jit import njit


@njit
def twice(x):
    return 2.0 * x
'''

RUN_PROBE = '''
import sys
sys.path.insert(0, sys.argv[1])
import spherical_joint_sim
assert spherical_joint_sim.__file__.startswith(sys.argv[1]), spherical_joint_sim.__file__
from spherical_joint_sim.physics._cache_probe import twice
from spherical_joint_sim.core import jit
assert twice(2.0) == 4.0
print(sum(twice.stats.cache_hits.values()), sum(twice.stats.cache_misses.values()))
'''


@pytest.mark.slow
def test_two_installs_of_the_same_sources_share_one_cache(tmp_path):
    """A second install location (a colcon workspace after the venv) loads the first one's kernels
    instead of compiling: the cache is keyed by the sources' content, not by their path."""
    import subprocess
    import sys
    src = _jit.Path(_jit.__file__).parents[1]
    installs = []
    for name in ("venv", "colcon"):
        pkg = tmp_path / name / "spherical_joint_sim"
        shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"))
        (pkg / "physics" / "_cache_probe.py").write_text(PROBE)
        installs.append(pkg.parent)
    env = {k: v for k, v in _jit.os.environ.items() if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR")}
    env["SPHERICAL_JOINT_SIM_CACHE_DIR"] = str(tmp_path / "cache")
    runs = [subprocess.run([sys.executable, "-c", RUN_PROBE, str(root)], capture_output=True, text=True,
                           env=env, cwd=tmp_path, timeout=120) for root in installs]
    for r in runs:
        assert r.returncode == 0, r.stderr
    (hits1, misses1), (hits2, misses2) = (map(int, r.stdout.split()) for r in runs)
    assert (hits1, misses1) == (0, 1)                                 # the first install compiled
    assert (hits2, misses2) == (1, 0)                                 # the second loaded its kernel
    caches = list((tmp_path / "cache" / "spherical_joint_sim").glob("numba-*"))
    assert len(caches) == 1, caches                                   # one cache directory for both


def test_the_test_suites_cache_follows_xdg_cache_home(tmp_path):
    """conftest's kernel cache: its own override first, then under XDG_CACHE_HOME, else the temp dir."""
    import tempfile
    from conftest import test_cache_root
    xdg = str(tmp_path / "xdg")
    assert test_cache_root({"XDG_CACHE_HOME": xdg}) == str(tmp_path / "xdg" / "spherical_joint_sim-tests")
    assert test_cache_root({"XDG_CACHE_HOME": xdg, "SPHERICAL_JOINT_SIM_TEST_CACHE_DIR": "/x"}) == "/x"
    assert test_cache_root({}) == str(_jit.Path(tempfile.gettempdir()) / "spherical_joint_sim-tests")


def test_profile_compile_leaves_no_temporary_directory(tmp_path, subprocess_env):
    """tools/profile_compile.py compiles into an empty temporary cache and removes it (run as plain
    Python here: the same directory handling, no minute of compiling)."""
    import subprocess
    import sys
    env = dict(subprocess_env, TMPDIR=str(tmp_path), SPHERICAL_JOINT_SIM_NO_JIT="1")
    proc = subprocess.run([sys.executable, str(_jit.PACKAGE_ROOT.parent / "tools" / "profile_compile.py")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "first step (cold compile)" in proc.stdout
    assert list(tmp_path.iterdir()) == []


def test_compile_notice_quotes_this_machines_last_compile(tmp_path, monkeypatch):
    """A fresh cache (new kernel sources) has no compile of its own yet: the notice's estimate is then
    this machine's last cold compile (of another version), and only without one the nominal figure."""
    monkeypatch.setenv("SPHERICAL_JOINT_SIM_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(_jit, "cache_key", lambda: "old")
    _jit._cache_dir_at.cache_clear()
    assert _jit.expected_compile_seconds("dop853") == _jit.EXPECTED_COMPILE_S["dop853"]
    _jit.mark_warm("dop853", 41.3)
    monkeypatch.setattr(_jit, "cache_key", lambda: "new")
    _jit._cache_dir_at.cache_clear()
    assert not _jit.is_warm("dop853")
    assert _jit.expected_compile_seconds("dop853") == 41.3
    assert _jit.expected_compile_seconds("paper_euler") == _jit.EXPECTED_COMPILE_S["paper_euler"]
    _jit._cache_dir_at.cache_clear()

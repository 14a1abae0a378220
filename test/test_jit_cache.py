"""The numba cache is keyed on the compiled sources, so a physics change never runs stale kernels."""
from __future__ import annotations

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
    assert _jit.source_hash() != before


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

"""One switch for compiled code: numba ``njit`` with an on-disk cache, or plain Python.

Set ``SPHERICAL_JOINT_SIM_NO_JIT=1`` to run every kernel as plain Python (debugging, coverage).

numba invalidates a cached function only when *its own* file changes, not when a kernel it calls
(in another module) does: an integrator cached before a change of ``physics/`` would keep running
the old physics. So the cache lives in a directory keyed on a hash of the compiled sources (this file,
``physics/`` and ``integrators/``: ``<user cache>/spherical_joint_sim/numba-<hash>``); any change of
them starts a fresh cache. A
``NUMBA_CACHE_DIR`` set by the user is respected as the parent directory.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

JIT_ENABLED = os.environ.get("SPHERICAL_JOINT_SIM_NO_JIT", "") in ("", "0")


KERNEL_SOURCES = ("core/jit.py", "physics", "integrators")


def source_hash() -> str:
    """Hash of the sources numba compiles (path and content)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    files = [root / KERNEL_SOURCES[0]] + [p for d in KERNEL_SOURCES[1:] for p in (root / d).rglob("*.py")]
    for path in sorted(files):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


STALE_DAYS = 30   # caches of other kernel sources unused this long are removed


def cache_dir() -> Path:
    """The cache directory; the system temporary directory when the user cache is not writable.

    Marks it as used (its mtime) and removes sibling caches of other kernel sources (older versions,
    other checkouts) that nobody has used for ``STALE_DAYS`` days: each is ~10 MB."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    name = Path("spherical_joint_sim") / f"numba-{source_hash()}"
    for parent in (Path(base), Path(tempfile.gettempdir())):
        path = parent / name
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                os.utime(path)
                prune_stale_caches(path)
                return path
        except OSError:
            continue
    return Path(tempfile.gettempdir()) / name


def prune_stale_caches(current: Path, max_age_days: float = STALE_DAYS) -> list[Path]:
    """Remove the ``numba-*`` siblings of ``current`` not used for ``max_age_days``; returns them."""
    import shutil
    import time
    cutoff = time.time() - max_age_days * 86400.0
    removed = []
    for other in current.parent.glob("numba-*"):
        try:
            if other != current and other.is_dir() and other.stat().st_mtime < cutoff:
                shutil.rmtree(other)
                removed.append(other)
        except OSError:        # in use, removed meanwhile, or not ours to remove: leave it
            continue
    return removed


if JIT_ENABLED:
    import numba
    import numba.core.config

    numba.core.config.CACHE_DIR = str(cache_dir())

    def _has_nrt_option() -> bool:
        """numba's ``_nrt`` option is underscored (private; numba 0.68 has it): should a release drop it,
        the kernels keep numba's reference counting and run ~20 % slower, but they run."""
        try:
            from numba.core.cpu import CPUTargetOptions
        except ImportError:
            return False
        return hasattr(CPUTargetOptions, "_nrt")

    _NRT_OPTION = _has_nrt_option()

    def njit(fn=None, **kwargs):
        """``numba.njit(cache=True, error_model="numpy", _nrt=False)`` unless told otherwise.

        * ``error_model="numpy"``: a float division by zero gives inf/nan (IEEE) instead of raising,
          which spares a test and a branch at every division of the kernels (they guard their
          divisions themselves, and the integrators report non-finite states).
        * ``_nrt=False``: no reference counting of arrays. The kernels never allocate; they work in
          arrays their Python caller owns, so the atomic incref/decref numba otherwise puts on array
          arguments and views (measured: ~6 per right-hand-side call, about 6 % of a run) buy
          nothing. A kernel that must allocate passes ``_nrt=True``.
        * ``fastmath={"contract"}``: a * b + c may become one fused multiply-add (one rounding
          instead of two); nothing else of IEEE arithmetic is relaxed (NaN, inf, signed zeros and
          the order of operations stay). About 7 % faster on the reference scene."""
        kwargs.setdefault("cache", True)
        kwargs.setdefault("error_model", "numpy")
        if _NRT_OPTION:
            kwargs.setdefault("_nrt", False)
        kwargs.setdefault("fastmath", {"contract"})
        if fn is None:
            return lambda f: numba.njit(**kwargs)(f)
        return numba.njit(**kwargs)(fn)
else:  # pragma: no cover - exercised by setting the environment variable
    def njit(fn=None, **kwargs):
        if fn is None:
            return lambda f: f
        return fn

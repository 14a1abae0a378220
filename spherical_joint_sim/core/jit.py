"""One switch for compiled code: numba ``njit`` with an on-disk cache, or plain Python.

Set ``SPHERICAL_JOINT_SIM_NO_JIT=1`` to run every kernel as plain Python (debugging, coverage).

The cache is one per machine, not one per install. numba files a cached function under a
directory derived from its source file's *path*, so every install of the same sources (a venv, a
colcon workspace, a test's temporary install) compiled again and kept its own copy. Our own cache
locator (:class:`ContentCacheLocator`) files the package's kernels under

    <cache root>/spherical_joint_sim/numba-<key>/<module path>/

with ``key`` a hash of the compiled sources' content (this file and every module that uses ``njit``),
the numba and Python versions: the same sources share one cache wherever they are installed, and
any change of them starts a fresh one (numba itself would not notice a change in another module
that a cached kernel inlines). numba's index adds the CPU name and features to each entry. The
cache root is ``SPHERICAL_JOINT_SIM_CACHE_DIR``, else ``NUMBA_CACHE_DIR``, else the user cache
(``XDG_CACHE_HOME`` or ``~/.cache``); the system temporary directory when none is writable. Other
code's numba caches are left to numba's own locators.
"""
from __future__ import annotations

import functools
import hashlib
import os
import sys
import tempfile
from pathlib import Path

JIT_ENABLED = os.environ.get("SPHERICAL_JOINT_SIM_NO_JIT", "") in ("", "0")

PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def kernel_sources() -> list[Path]:
    """The modules numba compiles: this file and every package module that uses ``njit``."""
    here = Path(__file__).resolve()
    return sorted({here} | {p for p in here.parents[1].rglob("*.py") if b"njit" in p.read_bytes()})


def source_hash() -> str:
    """Hash of the sources numba compiles (relative path and content)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha1()
    for path in kernel_sources():
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=None)
def cache_key() -> str:
    """The cache directory's key: the kernel sources, numba's and Python's versions."""
    try:
        import numba
        numba_version = numba.__version__
    except ImportError:          # pragma: no cover - numba is a dependency
        numba_version = "none"
    h = hashlib.sha1(f"{source_hash()} numba {numba_version} py {sys.version_info[:2]}".encode())
    return h.hexdigest()[:16]


STALE_DAYS = 30   # caches of other kernel sources unused this long are removed


def cache_root() -> Path:
    """Where the caches live (see the module docstring)."""
    base = (os.environ.get("SPHERICAL_JOINT_SIM_CACHE_DIR") or os.environ.get("NUMBA_CACHE_DIR")
            or os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return Path(base)


def cache_dir() -> Path:
    """The cache directory; the system temporary directory when the cache root is not writable.

    Marks it as used (its mtime) and removes sibling caches of other kernel sources (older versions,
    other checkouts) that nobody has used for ``STALE_DAYS`` days: each is ~10 MB. Once per process
    and cache root."""
    return _cache_dir_at(str(cache_root()))


@functools.lru_cache(maxsize=None)
def _cache_dir_at(root: str) -> Path:
    for path in (Path(root) / "spherical_joint_sim" / f"numba-{cache_key()}", _temp_cache()):
        try:
            path.mkdir(parents=True, exist_ok=True)
            if os.access(path, os.W_OK):
                os.utime(path)
                prune_stale_caches(path)
                return path
        except OSError:
            continue
    return _temp_cache()


def _temp_cache() -> Path:
    """The fallback: not named like the package, so that it cannot shadow it for a Python started
    in the temporary directory (a bare ``/tmp/spherical_joint_sim`` is a namespace package there)."""
    return Path(tempfile.gettempdir()) / f"spherical_joint_sim-cache-{os.getuid()}" / f"numba-{cache_key()}"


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
    from numba.core import caching as _caching

    class ContentCacheLocator(_caching._CacheLocator):
        """numba cache locator for this package's kernels: keyed by content, not by install path."""

        def __init__(self, py_func, py_file, relative: Path):
            self._lineno = py_func.__code__.co_firstlineno
            self._cache_path = str(cache_dir() / relative.parent / relative.stem)

        def get_cache_path(self):
            return self._cache_path

        def get_source_stamp(self):
            return cache_key()

        def get_disambiguator(self):
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                relative = Path(py_file).resolve().relative_to(PACKAGE_ROOT)
            except ValueError:
                return None                        # not ours: numba's own locators take it
            self = cls(py_func, py_file, relative)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    _impl = getattr(_caching, "CacheImpl", None) or getattr(_caching, "_CacheImpl")
    if ContentCacheLocator not in _impl._locator_classes:
        _impl._locator_classes = [ContentCacheLocator] + list(_impl._locator_classes)

    def _has_nrt_option() -> bool:
        """numba's ``_nrt`` option is underscored (private; numba 0.68 has it): should a release drop it,
        the kernels keep numba's reference counting and run ~20 % slower, but they run."""
        try:
            from numba.core.cpu import CPUTargetOptions
        except ImportError:
            return False
        return hasattr(CPUTargetOptions, "_nrt")

    #: The options every kernel is compiled with (``njit`` and the literal switch's overloads).
    KERNEL_OPTIONS = {"error_model": "numpy", "fastmath": {"contract"}}
    if _has_nrt_option():
        KERNEL_OPTIONS["_nrt"] = False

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
        kwargs = {"cache": True, **KERNEL_OPTIONS, **kwargs}
        if fn is None:
            return lambda f: numba.njit(**kwargs)(f)
        return numba.njit(**kwargs)(fn)
else:  # pragma: no cover - exercised by setting the environment variable
    def njit(fn=None, **kwargs):
        if fn is None:
            return lambda f: f
        return fn


# ---- saying what happens: a cold start compiles ----------------------------------------------
#: Cold compile [s] of one kernel family on a 2-core machine (tools/profile_compile.py measures it);
#: the notice quotes it until this machine has measured its own.
#: Nominal wall time [s] of a cold compile, for the notice before it, when this machine has measured
#: none yet: on a shared 2-core machine a cold dop853 took 34-56 s (the README's first hour), 72 and
#: 97 s while other jobs ran (``python tools/profile_compile.py --set solver.method=dop853``: 68 s of CPU
#: in the 97 s); paper_euler 12.7 s (9 s of CPU). dopri5 and rodas4 scaled from dop853's.
EXPECTED_COMPILE_S = {"dop853": 60.0, "dopri5": 50.0, "rodas4": 60.0, "paper_euler": 10.0}


def _warm_marker(family: str) -> Path:
    return cache_dir() / f"warm-{family}"


def is_warm(family: str) -> bool:
    """Whether the kernels of ``family`` (a method name: each compiles its own scheme) were compiled
    into this cache already (always true without the JIT)."""
    return not JIT_ENABLED or _warm_marker(family).exists()


def _machine_marker(family: str) -> Path:
    """This machine's last cold compile of ``family``, beside the caches of every version (a new version
    compiles afresh: its notice then quotes what the last one took here)."""
    return cache_dir().parent / f"last-compile-{family}"


def expected_compile_seconds(family: str) -> float:
    """This cache's cold compile of ``family`` if it measured one, else this machine's last one (of
    another version), else the nominal figure ``EXPECTED_COMPILE_S``."""
    for marker in (_warm_marker(family), _machine_marker(family)):
        try:
            return float(marker.read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue
    return EXPECTED_COMPILE_S.get(family, 60.0)


def mark_warm(family: str, seconds: float) -> None:
    """Record that ``family`` is compiled into this cache, and how long it took (also as this machine's
    last compile of it)."""
    for marker in (_warm_marker(family), _machine_marker(family)):
        try:
            marker.write_text(f"{seconds:.1f}\n")
        except OSError:
            pass


# ---- compile only the branch a run takes ----------------------------------------------------
if JIT_ENABLED:
    from numba import literally, types as _types
    from numba.extending import overload as _overload

    def switch_on_literal(stub, implementations: dict):
        """``stub(key, ...)`` in compiled code becomes ``implementations[key](key, ...)`` chosen when the
        caller is compiled (``key`` an integer literal: the caller calls ``literally(key)``), so only
        the chosen implementation is compiled; the others cost nothing. Plain Python: ``stub`` itself
        (it must dispatch at run time)."""
        # numba wants the typing function's parameters to be the stub's: build it with them
        import inspect
        names = list(inspect.signature(stub).parameters)
        source = (f"def typed({', '.join(names)}):\n"
                  f"    if isinstance({names[0]}, IntegerLiteral):\n"
                  f"        return implementations[{names[0]}.literal_value]\n")
        scope = {"IntegerLiteral": _types.IntegerLiteral, "implementations": implementations}
        exec(source, scope)
        _overload(stub, jit_options=KERNEL_OPTIONS)(scope["typed"])
        return stub
else:  # pragma: no cover - exercised by setting the environment variable
    def literally(value):
        return value

    def switch_on_literal(stub, implementations: dict):
        return stub

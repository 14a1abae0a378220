"""One switch for compiled code: numba ``njit`` with an on-disk cache, or plain Python.

Set ``SPHERICAL_JOINT_SIM_NO_JIT=1`` to run every kernel as plain Python (debugging, coverage).
"""
from __future__ import annotations

import os

JIT_ENABLED = os.environ.get("SPHERICAL_JOINT_SIM_NO_JIT", "") in ("", "0")

if JIT_ENABLED:
    import numba

    def njit(fn=None, **kwargs):
        """``numba.njit(cache=True, fastmath=False)`` unless told otherwise."""
        kwargs.setdefault("cache", True)
        if fn is None:
            return lambda f: numba.njit(**kwargs)(f)
        return numba.njit(**kwargs)(fn)
else:  # pragma: no cover - exercised by setting the environment variable
    def njit(fn=None, **kwargs):
        if fn is None:
            return lambda f: f
        return fn

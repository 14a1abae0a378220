"""SIGTERM handled like Ctrl-C, so ``finally`` blocks close files on either."""
from __future__ import annotations

import contextlib
import signal


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM."""


@contextlib.contextmanager
def sigterm_raises():
    def handler(signum, frame):
        raise Terminated(f"signal {signum}")
    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:          # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)

"""SIGINT and SIGTERM stop a run the same way (KeyboardInterrupt), so ``finally`` blocks close files.

SIGINT is handled even when the process inherited it ignored (a background job of a
non-interactive shell starts with SIGINT ignored, and Python then installs no handler): a user's
or a supervisor's Ctrl-C must stop the run, and the compiled loops return to Python often enough
(``integrators.base.WorkSlices``) for it to land within a fraction of a second.
"""
from __future__ import annotations

import contextlib
import signal


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM."""


@contextlib.contextmanager
def stop_signals_raise():
    def on_term(signum, frame):
        raise Terminated(f"signal {signum}")
    try:
        previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
                    signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
    except ValueError:          # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

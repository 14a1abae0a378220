"""Integration methods behind one interface (SciPy ``OdeSolver`` style).

``Method.advance(t, y, t_end, data, deadline)`` owns the checks and calls the subclass's
``_advance_impl``, which moves the state array ``y`` in place from ``t`` to exactly ``t_end`` (the next
output sample) with the run's per-run data ``data`` (``physics.truss_cell.D_*``). The compiled code
runs in bounded slices (``WorkSlices``): between them the interpreter handles signals, and a
``deadline`` (a ``time.monotonic()`` value) that has passed stops the call early: ``y`` is then the
state at ``stopped_at`` and a call from there to the same ``t_end`` continues exactly. Methods register themselves in
``METHODS`` by name; callers pass a name or a class. A method is built from the model and a small
frozen ``SolverOptions`` record; it keeps no scene. Statistics have one route: the ``counters``
array, which the compiled kernels increment in place and the properties read.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

# the counters array (int64[N_COUNTERS]), shared with the compiled drivers
C_STEPS, C_EVALS, C_REJ, C_EVENTS, C_STATUS, C_JAC = 0, 1, 2, 3, 4, 5
N_COUNTERS = 8


class IntegrationError(RuntimeError):
    """The state became non-finite or a method could not reach the requested time."""


@dataclass(frozen=True)
class SolverOptions:
    """The ``solver.*`` settings a method reads."""

    time_step: float = 1.0e-6    # step of fixed-step methods; first trial step of adaptive ones [s]
    rtol: float = 5.0e-9
    atol: float = 5.0e-12
    max_step: float = 0.0        # 0: bounded by the output interval only [s]

    @classmethod
    def from_scene(cls, scene) -> "SolverOptions":
        return cls(time_step=scene["solver.time_step"], rtol=scene["solver.rtol"],
                   atol=scene["solver.atol"], max_step=scene["solver.max_step"])


class WorkSlices:
    """How much work one call into compiled code may do (a budget the kernels count down), adapted
    so that a call that uses it all takes about ``seconds`` of wall time: the interpreter gets control
    back that often (Ctrl-C, deadlines, other threads' Python), at ~10 us of overhead per call."""

    def __init__(self, seconds: float = 0.02, start: int = 4000, low: int = 16, high: int = 10**8):
        self.seconds, self.budget, self.low, self.high = seconds, start, low, high

    def used_all(self, elapsed: float) -> None:
        """A call ran out of budget after ``elapsed`` s: aim the next budget at ``seconds``."""
        ratio = self.seconds / elapsed if elapsed > 0.0 else 4.0
        self.budget = int(min(self.high, max(self.low, self.budget * min(4.0, max(0.25, ratio)))))


def past(deadline: float | None) -> bool:
    """Whether a ``time.monotonic()`` deadline has passed (None: never)."""
    return deadline is not None and time.monotonic() >= deadline


class Method:
    """Base class: one instance integrates one model."""

    name: str = ""
    order: int = 0
    description: str = ""
    #: whether it locates contact and stick/slip switches as events (a stick state needs it)
    locates_events: bool = True

    def __init__(self, model, options: SolverOptions | None = None):
        self.model = model
        self.counters = np.zeros(N_COUNTERS, dtype=np.int64)
        self.slices = WorkSlices()
        #: where the last call stopped when its deadline passed first (None: it reached t_end)
        self.stopped_at: float | None = None
        self.configure(options if options is not None else SolverOptions())

    def configure(self, options: SolverOptions) -> None:
        """Take the method's settings (and forget where an interrupted call stopped)."""
        self.options = options

    def rebind(self, model, options: SolverOptions) -> None:
        """Go on with a rebuilt model of the same state layout (run-time parameter changes)."""
        self.model = model
        self.configure(options)

    def reset(self) -> None:
        """Forget everything carried from step to step (statistics, step size, mode): a new run."""
        self.counters[:] = 0
        self.configure(self.options)

    @property
    def steps(self) -> int:
        return int(self.counters[C_STEPS])

    @property
    def rhs_evals(self) -> int:
        return int(self.counters[C_EVALS])

    @property
    def rejected(self) -> int:
        return int(self.counters[C_REJ])

    def advance(self, t: float, y: np.ndarray, t_end: float, data: np.ndarray,
                deadline: float | None = None) -> bool:
        """Move y from t to t_end in place; True when there. False when ``deadline`` passed first:
        y is then the state at ``stopped_at``, from where a call to the same t_end goes on."""
        if not t_end > t:
            raise ValueError(f"advance: t_end = {t_end!r} must be after t = {t!r}")
        self.stopped_at = None
        return self._advance_impl(float(t), y, float(t_end), data, deadline)

    def advance_many(self, k0: int, dt: float, y: np.ndarray, n: int, data: np.ndarray,
                     deadline: float | None = None) -> np.ndarray:
        """States at t = (k0 + 1 + i) dt, advancing y from k0 dt (the run loop's fast path when
        nothing changes per output interval): n rows, or fewer when ``deadline`` passed first (y is
        then the state at ``stopped_at`` inside the next interval). This default calls ``advance`` per
        interval; methods override it to run the whole block in compiled code."""
        Y = np.empty((n, y.size))
        for i in range(n):
            if not self.advance((k0 + i) * dt, y, (k0 + 1 + i) * dt, data, deadline):
                return Y[:i]
            Y[i] = y
        return Y

    def diagnose(self, data: np.ndarray | None = None) -> str:
        """A hint for the user when integration failed (override per method)."""
        return "reduce solver.time_step or use another method"

    def stats(self) -> dict:
        return {"method": self.name, "steps": self.steps, "rhs_evals": self.rhs_evals,
                "rejected_steps": self.rejected}

    def _advance_impl(self, t: float, y: np.ndarray, t_end: float, data: np.ndarray,
                      deadline: float | None) -> bool:
        """Advance y in place, counting in ``counters``; as ``advance``. Raises IntegrationError when
        the state became non-finite (each method checks it where it knows it cheapest)."""
        raise NotImplementedError

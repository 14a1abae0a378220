"""Integration methods behind one interface (SciPy ``OdeSolver`` style).

``Method.advance(t, y, t_end, data)`` owns the checks and calls the subclass's ``_advance_impl``,
which moves the state array ``y`` in place from ``t`` to exactly ``t_end`` (the next output sample)
with the run's per-run data ``data`` (``physics.truss_cell.D_*``). Methods register themselves in
``METHODS`` by name; callers pass a name or a class. A method is built from the model and a small
frozen ``SolverOptions`` record; it keeps no scene. Statistics have one route: the ``counters``
array, which the compiled kernels increment in place and the properties read.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

METHODS: dict[str, type["Method"]] = {}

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


def register(cls: type["Method"]) -> type["Method"]:
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a name to be registered")
    METHODS[cls.name] = cls
    return cls


def load_methods() -> dict[str, type["Method"]]:
    """``METHODS``, with the method modules imported (they register themselves; they load numba)."""
    from . import adaptive, paper_euler  # noqa: F401  (register)
    return METHODS


def get_method(method: "str | type[Method]") -> type["Method"]:
    if isinstance(method, type) and issubclass(method, Method):
        return method
    try:
        return load_methods()[method]
    except KeyError:
        raise ValueError(f"solver.method = {method!r} is not allowed: one of "
                         + ", ".join(repr(m) for m in METHODS)) from None


class Method:
    """Base class: one instance integrates one model."""

    name: str = ""
    order: int = 0
    description: str = ""

    def __init__(self, model, options: SolverOptions | None = None):
        self.model = model
        self.counters = np.zeros(N_COUNTERS, dtype=np.int64)
        self.configure(options if options is not None else SolverOptions())

    def configure(self, options: SolverOptions) -> None:
        """Take the method's settings; called again on run-time parameter changes."""
        self.options = options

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

    def advance(self, t: float, y: np.ndarray, t_end: float, data: np.ndarray) -> None:
        if not t_end > t:
            raise ValueError(f"advance: t_end = {t_end!r} must be after t = {t!r}")
        self._advance_impl(float(t), y, float(t_end), data)

    def advance_many(self, k0: int, dt: float, y: np.ndarray, n: int, data: np.ndarray) -> np.ndarray:
        """States at t = (k0 + 1 + i) dt, i < n, advancing y from k0 dt (the run loop's fast path when
        nothing changes per output interval). This default calls ``advance`` per interval; methods
        override it to run the whole block in compiled code."""
        Y = np.empty((n, y.size))
        for i in range(n):
            self.advance((k0 + i) * dt, y, (k0 + 1 + i) * dt, data)
            Y[i] = y
        return Y

    def diagnose(self, data: np.ndarray | None = None) -> str:
        """A hint for the user when integration failed (override per method)."""
        return "reduce solver.time_step or use another method"

    def stats(self) -> dict:
        return {"method": self.name, "steps": self.steps, "rhs_evals": self.rhs_evals,
                "rejected_steps": self.rejected}

    def _advance_impl(self, t: float, y: np.ndarray, t_end: float, data: np.ndarray) -> None:
        """Advance y in place, counting in ``counters``. Raises IntegrationError when the state
        became non-finite (each method checks it where it knows it cheapest)."""
        raise NotImplementedError

"""Integration methods behind one interface (SciPy ``OdeSolver`` style).

``Method.advance(t, y, t_end)`` owns the checks and the statistics and calls the subclass's
``_advance_impl``, which moves the state array ``y`` in place from ``t`` to exactly ``t_end``
(the next output sample) and returns (steps, rhs_evals, rejected_steps). Methods register
themselves in ``METHODS`` by name; callers pass a name or a class.
"""
from __future__ import annotations

import numpy as np

from ..physics import TrussCellModel
from ..core.scene import Scene

METHODS: dict[str, type["Method"]] = {}


class IntegrationError(RuntimeError):
    """The state became non-finite or a method could not reach the requested time."""


def register(cls: type["Method"]) -> type["Method"]:
    if not cls.name:
        raise TypeError(f"{cls.__name__} needs a name to be registered")
    METHODS[cls.name] = cls
    return cls


def get_method(method: "str | type[Method]") -> type["Method"]:
    if isinstance(method, type) and issubclass(method, Method):
        return method
    try:
        return METHODS[method]
    except KeyError:
        raise ValueError(f"solver.method = {method!r} is not allowed: one of "
                         + ", ".join(repr(m) for m in METHODS)) from None


class Method:
    """Base class: one instance integrates one model."""

    name: str = ""
    order: int = 0
    description: str = ""

    def __init__(self, model: TrussCellModel, scene: Scene | None = None):
        self.model = model
        self.scene = scene if scene is not None else model.scene
        self.steps = 0
        self.rhs_evals = 0
        self.rejected = 0
        self.configure(self.scene)

    def configure(self, scene: Scene) -> None:
        """Read the method's settings (``solver.*``); called again on run-time parameter changes."""

    def reset(self) -> None:
        """Forget everything carried from step to step (statistics, step size, mode): a new run."""
        self.steps = self.rhs_evals = self.rejected = 0
        self.configure(self.scene)

    def advance(self, t: float, y: np.ndarray, t_end: float) -> None:
        if not t_end > t:
            raise ValueError(f"advance: t_end = {t_end!r} must be after t = {t!r}")
        steps, evals, rejected = self._advance_impl(float(t), y, float(t_end))
        self.steps += int(steps)
        self.rhs_evals += int(evals)
        self.rejected += int(rejected)

    def advance_many(self, k0: int, dt: float, y: np.ndarray, n: int) -> np.ndarray:
        """States at t = (k0 + 1 + i) dt, i < n, advancing y from k0 dt (the run loop's fast path when
        nothing changes per output interval). This default calls ``advance`` per interval; methods
        override it to run the whole block in compiled code."""
        Y = np.empty((n, y.size))
        for i in range(n):
            self.advance((k0 + i) * dt, y, (k0 + 1 + i) * dt)
            Y[i] = y
        return Y

    def diagnose(self) -> str:
        """A hint for the user when integration failed (override per method)."""
        return "reduce solver.time_step or use another method"

    def stats(self) -> dict:
        return {"method": self.name, "steps": self.steps, "rhs_evals": self.rhs_evals,
                "rejected_steps": self.rejected}

    def _advance_impl(self, t: float, y: np.ndarray, t_end: float) -> tuple[int, int, int]:
        """Advance y in place; (steps, evaluations, rejected). Raises IntegrationError when the
        state became non-finite (each method checks it where it knows it cheapest)."""
        raise NotImplementedError

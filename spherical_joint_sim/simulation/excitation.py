"""Excitation sources: what moves the socket (prescribed) or the base (dynamic socket).

* ``harmonic``: A sin(w t) along ``excitation.direction``, evaluated in closed form by the kernels.
* ``arma``: a displacement series x_k at the output times t_k = k dt from the ARMA generator
  (:mod:`spherical_joint_sim.core.arma`) along the direction, linear between samples.
* ``topic``: the last received vector, held (the node sets it); see :class:`HeldInput`.
* ``none``: no motion.

A source is made anew for every run (``Simulation.reset``). It gives, for output interval k (t_k to t_k+1), the straight segment the kernels follow, or
``None`` when the motion is in closed form.
"""
from __future__ import annotations

import numpy as np

from ..core.scene import Scene


class Harmonic:
    sampled = False

    def __init__(self, scene: Scene):
        self.scene = scene

    def segment(self, k: int):
        return None


class NoExcitation(Harmonic):
    """The kernels' excitation terms are zero (the model sets them so for every non-harmonic source)."""


class ArmaSeries:
    """Displacement x_k dir from the ARMA generator, streamed (memory does not grow with the run)."""

    sampled = True

    def __init__(self, scene: Scene, rng: np.random.Generator):
        from ..core.arma import ArmaProcess
        self._process = ArmaProcess(scene["excitation.arma_ar"], scene["excitation.arma_ma"],
                                    scene["excitation.arma_sigma"], rng=rng)
        self.direction = np.asarray(scene["excitation.direction"], dtype=float)
        self._buffer = np.empty(0)
        self._first = 0          # index of _buffer[0]

    def value(self, k: int) -> np.ndarray:
        """x_k dir; k only moves forward by small amounts (buffer refilled in blocks)."""
        if k < self._first:
            raise ValueError("ArmaSeries.value: samples are streamed forward only")
        while k - self._first >= self._buffer.size:
            keep = self._buffer[-1:]
            self._first += self._buffer.size - keep.size
            self._buffer = np.concatenate([keep, self._process.draw(4096)])
        return self._buffer[k - self._first] * self.direction

    def segment(self, k: int):
        return self.value(k), self.value(k + 1)


class HeldInput:
    """Topic input: the last value, held; zero until the first message."""

    sampled = True

    def __init__(self, scene: Scene):
        self.value = np.zeros(3)

    def set(self, value) -> None:
        self.value = np.asarray(value, dtype=float).copy()

    def decay(self, factor: float) -> None:
        """Stale input: the held value shrinks by ``factor`` (the node's documented fallback)."""
        self.value = self.value * factor

    def segment(self, k: int):
        return self.value, self.value


def make_source(scene: Scene, rng: np.random.Generator):
    source = scene["excitation.source"]
    if source == "harmonic":
        return Harmonic(scene)
    if source == "arma":
        return ArmaSeries(scene, rng)
    if source == "topic":
        return HeldInput(scene)
    return NoExcitation(scene)

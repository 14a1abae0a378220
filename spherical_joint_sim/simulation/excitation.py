"""Excitation sources: what moves the socket (prescribed) or the base (dynamic socket).

* ``harmonic``: A sin(w t) along ``excitation.direction``, evaluated in closed form by the kernels.
* ``arma``: a displacement series x_k at the output times t_k = k dt from the ARMA generator
  (:mod:`spherical_joint_sim.core.arma`) along the direction, linear between samples.
* ``topic``: the last received vector, held (the node sets it); see :class:`HeldInput`.
* ``none``: no motion.

The source is chosen in one place (:func:`make_source`) and made anew for every run
(``Simulation.reset``). Each source writes its own kernel inputs into the run's data array
(``physics.layout.D_EX*`` of joint 1's row, the excitation ``c + v (t - t0) + a sin(w t)``): ``start`` at the
beginning of a run and after a run-time parameter change, ``write_interval`` before each output
interval of a sampled source.
"""
from __future__ import annotations

import numpy as np

from ..core.scene import Scene
from ..physics import truss_cell as tc


def _write(D: np.ndarray, c=0.0, v=0.0, t0: float = 0.0, a=0.0, w: float = 0.0) -> None:
    """The excitation c + v (t - t0) + a sin(w t) into the run's data: row 0, joint 1's (the excitation
    moves the first socket, or its base)."""
    data = D[0]
    data[tc.D_EXC:tc.D_EXC + 3] = c
    data[tc.D_EXV:tc.D_EXV + 3] = v
    data[tc.D_EXT0] = t0
    data[tc.D_EXA:tc.D_EXA + 3] = a
    data[tc.D_EXW] = w
    data[tc.D_PHT], data[tc.D_PHS], data[tc.D_PHC] = 0.0, 0.0, 1.0   # phase reference t_r = 0 for this w


class Source:
    """No motion (``excitation.source: none``); the base of the sampled and closed-form sources."""

    #: True when the source writes a new segment before every output interval
    sampled = False

    def configure(self, scene: Scene) -> None:
        """Take run-time parameter changes (the runtime ``excitation.*`` parameters)."""

    def start(self, data: np.ndarray) -> None:
        _write(data)

    def write_interval(self, k: int, dt: float, data: np.ndarray) -> None:
        """Kernel inputs for output interval k (t_k = k dt to t_k+1)."""


class Harmonic(Source):
    """A sin(w t) dir, in closed form."""

    def __init__(self, scene: Scene):
        self.configure(scene)

    def configure(self, scene: Scene) -> None:
        self.amplitude = scene["excitation.amplitude"] * np.asarray(scene["excitation.direction"], dtype=float)
        self.frequency = scene["excitation.frequency"]

    def start(self, data: np.ndarray) -> None:
        _write(data, a=self.amplitude, w=self.frequency)


class _Segments(Source):
    """A sampled source: straight from x_k at t_k to x_k+1 at t_k+1."""

    sampled = True

    def write_interval(self, k: int, dt: float, data: np.ndarray) -> None:
        x0, x1 = self.segment(k)
        _write(data, c=x0, v=(np.asarray(x1, dtype=float) - x0) / dt, t0=k * dt)

    def segment(self, k: int):
        raise NotImplementedError


class ArmaSeries(_Segments):
    """Displacement x_j dir from the ARMA generator, streamed (memory does not grow with the run).

    The series has its own rate (``excitation.arma_rate``, default the output rate): x_j at
    t_j = j / rate, linear between them, so the excitation's band stays where its coefficients put
    it when ``node.rate`` changes. An output interval is one straight segment between the series'
    values at its ends: exact when the output rate is a whole multiple of the series' rate."""

    def __init__(self, scene: Scene, rng: np.random.Generator):
        from ..core.arma import ArmaProcess
        self._process = ArmaProcess(scene["excitation.arma_ar"], scene["excitation.arma_ma"],
                                    scene["excitation.arma_sigma"], rng=rng)
        self.direction = np.asarray(scene["excitation.direction"], dtype=float)
        rate = scene["excitation.arma_rate"] or scene["node.rate"]
        self._per_output = rate / scene["node.rate"]      # series samples per output interval
        self._buffer = np.empty(0)
        self._first = 0          # index of _buffer[0]
        self._end_k, self._end = -1, None   # the last segment's end (k + 1, x_k+1)

    def value(self, k: int) -> np.ndarray:
        """x_k dir; k only moves forward by small amounts (buffer refilled in blocks)."""
        if k < self._first:
            raise ValueError("ArmaSeries.value: samples are streamed forward only")
        while k - self._first >= self._buffer.size:
            keep = self._buffer[-1:]
            self._first += self._buffer.size - keep.size
            self._buffer = np.concatenate([keep, self._process.draw(4096)])
        return self._buffer[k - self._first] * self.direction

    def at_output(self, k: int) -> np.ndarray:
        """The excitation at output time t_k: the series' value there (interpolated between samples)."""
        if self._per_output == 1.0:
            return self.value(k)
        s = k * self._per_output
        j = int(np.floor(s + 1e-9))
        frac = s - j
        if frac <= 1e-9:
            return self.value(j)
        return (1.0 - frac) * self.value(j) + frac * self.value(j + 1)

    def segment(self, k: int):
        """(x_k, x_k+1): the start is the previous interval's end when the run goes on (no second
        interpolation per interval)."""
        x0 = self._end if k == self._end_k else self.at_output(k)
        self._end_k, self._end = k + 1, self.at_output(k + 1)
        return x0, self._end


class HeldInput(_Segments):
    """Topic input: the last value, held; zero until the first message."""

    def __init__(self):
        self.value = np.zeros(3)

    def set(self, value) -> None:
        self.value = np.asarray(value, dtype=float).copy()

    def decay(self, factor: float) -> None:
        """Stale input: the held value shrinks by ``factor`` (the node's documented fallback)."""
        self.value = self.value * factor

    def segment(self, k: int):
        return self.value, self.value


def make_source(scene: Scene, rng: np.random.Generator) -> Source:
    """The source ``excitation.source`` names: the one place it is decided."""
    source = scene["excitation.source"]
    if source == "harmonic":
        return Harmonic(scene)
    if source == "arma":
        return ArmaSeries(scene, rng)
    if source == "topic":
        return HeldInput()
    return Source()

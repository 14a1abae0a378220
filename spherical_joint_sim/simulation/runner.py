"""The run loop: a scene advanced to fixed output times t_k = k / node.rate, yielding ``Samples``.

Per output interval the excitation source writes its segment (sampled sources) and the loop draws
the random friction coefficient mu = mu_c + D R(u) (eq. 26; once per output interval, R standard
normal, mu clipped at 0) into the run's data, then the integration method advances the state
exactly to the next sample.
The first sample is the initial state at t = 0. The node and ``simulate`` share this loop, so the
same parameters give the same samples.
"""
from __future__ import annotations

import logging
import time
from typing import Callable, Iterator

import numpy as np

from ..core.arma import rng_streams
from .excitation import HeldInput, make_source
from ..integrators import IntegrationError, SolverOptions, get_method
from ..physics import TrussCellModel
from ..physics import truss_cell as tc
from ..core.samples import Samples
from ..core import jit
from ..core.parameters import PARAMETERS, ParameterError
from ..core.scene import Scene


log = logging.getLogger(__name__)

#: A run has diverged when the ball is farther outside the socket than this many clearances, and
#: than its own radius: no contact law keeps a penetration like that.
DIVERGED_CLEARANCES = 100.0


class DivergenceError(IntegrationError):
    """The state stayed finite but left every physical bound (the ball far outside the socket)."""


class Simulation:
    """One run of a scene: the one owner of the scene, the state, the per-run data and the time.

    The model (constants compiled from the scene) and the method (with its ``SolverOptions``) are
    built here and told about run-time parameter changes by ``update``; neither keeps a scene."""

    def __init__(self, scene: Scene, method=None, reduce: bool = True):
        self.scene = scene
        self._reduce = reduce
        self.model = TrussCellModel(scene, reduce=reduce)
        self.method = get_method(method or scene["solver.method"])(self.model, SolverOptions.from_scene(scene))
        self.dt = scene.sample_interval
        self._compiled = False             # the kernels' first call (compile or cache load) is ahead
        self.reset()

    # ---- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0 and the initial state, with the same random streams and a fresh integrator."""
        self.method.reset()
        ex_rng, self._friction_rng = rng_streams(self.scene["excitation.seed"])
        self.source = make_source(self.scene, ex_rng)
        self.data = self.model.new_data()           # per-run kernel inputs (truss_cell.D_*)
        self.source.start(self.data)
        self.source.write_interval(0, self.dt, self.data)   # the t = 0 sample sees the first segment's start
        self.k = 0
        self.y = self.model.initial_state()

    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def varies_per_interval(self) -> bool:
        return self.source.sampled or self._random_friction

    @property
    def _random_friction(self) -> bool:
        return self.model.layout.rotation and self.scene["joint.friction_variation"] > 0.0

    def set_input(self, displacement) -> None:
        """Excitation topic input (``excitation.source: topic``), held until the next call."""
        self._held().set(displacement)

    def decay_input(self, periods: int) -> None:
        """Stale topic input: the held value decays to zero with time constant ``node.input_timeout``
        over ``periods`` output intervals (the node calls it when no message came for that long)."""
        self._held().decay(np.exp(-periods * self.dt / self.scene["node.input_timeout"]))

    def _held(self) -> HeldInput:
        if not isinstance(self.source, HeldInput):
            raise ValueError("topic input needs excitation.source: topic, "
                             f"not {self.scene['excitation.source']!r}")
        return self.source

    def check_update(self, changes: dict) -> Scene:
        """The scene ``update`` would make, or ParameterError naming what cannot change now."""
        for name in changes:
            spec = PARAMETERS.get(name)
            if spec is None:
                raise ParameterError(f"unknown parameter: {name}")
            if not spec.runtime:
                raise ParameterError(f"{name} cannot change while running (restart with the new value)")
        scene = self.scene.with_values(changes)
        if scene.has_friction and not self.model.layout.rotation:
            named = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
            raise ParameterError(f"{named}: this run started frictionless, so its model has no "
                                 "rotational states for friction to act on; restart with friction")
        return scene

    def update(self, changes: dict) -> Scene:
        """Run-time parameter changes (only those marked runtime); effective from the next interval."""
        scene = self.check_update(changes)
        self.scene = scene
        self.model.set_constants(scene)
        self.method.configure(SolverOptions.from_scene(scene))
        self.source.configure(scene)
        self.source.start(self.data)
        self.data[tc.D_MU] = self.model.friction_coefficient
        return scene

    # ---- stepping ------------------------------------------------------------------------------
    def _advance_interval(self) -> None:
        k = self.k
        self.source.write_interval(k, self.dt, self.data)
        if self._random_friction:        # eq. 26, drawn once per output interval, clipped at 0
            mu = self.model.friction_coefficient + \
                self.scene["joint.friction_variation"] * self._friction_rng.standard_normal()
            self.data[tc.D_MU] = max(mu, 0.0)
        self.method.advance(k * self.dt, self.y, (k + 1) * self.dt, self.data)
        self.k = k + 1

    @property
    def kernel_family(self) -> str:
        """The compiled kernels this run needs: its method's (one set serves every scene)."""
        return self.method.name       # each method compiles only its own scheme's kernels

    def _ensure_compiled(self) -> None:
        """Before the first kernel call: when this cache has not compiled the kernels yet, say so
        (logging, warning level: the CLI prints it on stderr, the node in its log), compile them on a
        throwaway run of the same scene and say when it is done. A warm start only checks a marker."""
        self._compiled = True
        family = self.kernel_family
        if jit.is_warm(family):
            return
        log.warning("compiling the %s integration kernels for this machine: once per installed "
                    "version, about %.0f s (cache: %s)", family, jit.expected_compile_seconds(family),
                    jit.cache_dir())
        t0 = time.perf_counter()
        probe = Simulation(self.scene, method=type(self.method), reduce=self._reduce)
        probe._compiled = True
        try:
            probe.current_sample()
            probe.step(2)
        except Exception:       # the scene itself fails: the real run reports it
            return
        seconds = time.perf_counter() - t0
        jit.mark_warm(family, seconds)
        log.warning("kernels compiled in %.1f s; later starts load them from the cache", seconds)

    def current_sample(self) -> Samples:
        """The sample at the current time, without advancing."""
        if not self._compiled:
            self._ensure_compiled()
        return self._samples(np.array([self.t]), self.y[None, :].copy(),
                             self._outputs(np.array([self.t]), self.y[None, :]))

    def use_method(self, method) -> None:
        """Go on with another integration method (a name or class), e.g. ``rodas4`` after the
        default found the scene stiff: same model, state, data and time; a fresh step size."""
        self.method = get_method(method)(self.model, SolverOptions.from_scene(self.scene))
        self._compiled = False

    def step(self, n: int = 1) -> Samples:
        """Advance n output intervals; the n samples at their ends.

        All or nothing: when the method fails (IntegrationError, DivergenceError) the state, the
        run's data and the time are those before the call, so the caller may retry (another
        method, another input) or stop. (Random draws made meanwhile are not taken back.)"""
        if not self._compiled:
            self._ensure_compiled()
        k, y, data = self.k, self.y.copy(), self.data.copy()
        try:
            return self._step(n)
        except IntegrationError:
            self.k, self.y, self.data[:] = k, y, data
            raise

    def _step(self, n: int) -> Samples:
        ts = (self.k + 1 + np.arange(n)) * self.dt
        if self.varies_per_interval:   # excitation segment or mu change per interval: outputs per sample
            Y = np.empty((n, self.y.size))
            out = np.empty((n, tc.N_OUT))
            for i in range(n):
                self._advance_interval()
                Y[i] = self.y
                tc.outputs(ts[i:i + 1], Y[i:i + 1], self.model.p, self.data, out[i:i + 1])
        else:   # nothing changes per interval: the method runs the whole block (compiled fast path)
            Y = self.method.advance_many(self.k, self.dt, self.y, n, self.data)
            self.k += n
            out = self._outputs(ts, Y)
        self._check_bounded(ts, out)
        return self._samples(ts, Y, out)

    def _check_bounded(self, ts, out) -> None:
        """Stop a run whose ball left the socket by ``DIVERGED_CLEARANCES`` clearances or whose
        outputs are not finite, instead of producing numbers nobody should read."""
        lam = out[:, tc.O_LAMBDA]
        bad = ~np.isfinite(out).all(axis=1)
        if self.scene["joint.contact_stiffness"] > 0.0:   # without a contact spring the ball may roam
            bound = max(DIVERGED_CLEARANCES * self.scene["joint.clearance"], self.scene["joint.ball_radius"])
            bad |= ~(lam <= bound)
        if bad.any():
            i = int(np.argmax(bad))
            force = np.linalg.norm(out[i, tc.O_FORCE:tc.O_FORCE + 3])
            raise DivergenceError(
                f"the run diverged at t = {ts[i]:.9g} s: the ball is {lam[i]:.3g} m outside the socket, "
                f"force {force:.3g} N (bound: {DIVERGED_CLEARANCES:g} clearances and the ball's radius, "
                "finite numbers). Check the excitation, spins and contact parameters, or use another "
                "solver.method")

    def run(self, duration: float, chunk: int = 4096,
            progress: Callable[[float, float], None] | None = None) -> Iterator[Samples]:
        """Samples from the current time (included) to t + duration, in blocks of at most ``chunk``."""
        if not duration > 0:
            raise ValueError(f"duration must be positive, got {duration!r}")
        n_total = int(round(duration / self.dt))
        if n_total < 1:
            raise ValueError(f"duration {duration!r} s is shorter than one sample interval ({self.dt} s)")
        yield self.current_sample()
        done = 0
        while done < n_total:
            n = min(chunk, n_total - done)
            block = self.step(n)
            done += n
            if progress is not None:
                progress(done * self.dt, n_total * self.dt)
            yield block

    # ---- outputs -------------------------------------------------------------------------------
    def _outputs(self, ts, Y) -> np.ndarray:
        out = np.empty((ts.shape[0], tc.N_OUT))
        tc.outputs(ts, np.ascontiguousarray(Y), self.model.p, self.data, out)
        return out

    def _samples(self, ts, Y, out) -> Samples:
        m, L = self.model, self.model.layout
        return Samples(
            t=ts,
            ball_position=m.full_vectors(Y, L.r2),
            ball_orientation=m.ball_orientation(ts, Y),
            ball_velocity=m.full_vectors(Y, L.v2),
            ball_angular_velocity=m.ball_angular_velocity(Y),
            socket_position=out[:, tc.O_SOCKET:tc.O_SOCKET + 3].copy(),
            socket_orientation=m.socket_orientation(ts),
            force=out[:, tc.O_FORCE:tc.O_FORCE + 3].copy(),
            torque=out[:, tc.O_TORQUE:tc.O_TORQUE + 3].copy(),
            excitation=out[:, tc.O_EXCITATION:tc.O_EXCITATION + 3].copy(),
            penetration=out[:, tc.O_LAMBDA].copy(),
            energy=out[:, tc.O_ENERGY].copy(),
        )


    def fork(self) -> "Simulation":
        """An independent copy of this run as it stands: state, time, per-run data, the method's
        step-to-step state, the excitation source (an ARMA generator's filter state and random
        stream) and the friction stream (eq. 26), so the copy steps to the same numbers as this run
        would; stepping either leaves the other as it was (the node tries run-time changes on one).
        The scene is frozen and shared."""
        import copy
        return copy.deepcopy(self, {id(self.scene): self.scene})

def simulate(scene: Scene, duration: float, method=None, reduce: bool = True) -> Samples:
    """All samples of a run of ``duration`` seconds from t = 0 (t = 0 included)."""
    return Samples.concatenate(list(Simulation(scene, method, reduce=reduce).run(duration)))

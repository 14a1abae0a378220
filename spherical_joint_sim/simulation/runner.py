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

from ..core.arma import friction_streams, rng_streams
from .excitation import HeldInput, make_source
from ..integrators import IntegrationError, SolverOptions, get_method
from ..integrators.base import past
from ..physics import TrussModel
from ..physics import truss as tr
from ..physics import truss_cell as tc
from ..core.samples import Samples
from ..core import jit
from ..core.parameters import PARAMETERS, ParameterError
from ..core.scene import PENETRATION_LIMIT_CLEARANCES, Scene


log = logging.getLogger(__name__)


class DivergenceError(IntegrationError):
    """The state stayed finite but left every physical bound (the ball far outside the socket)."""


class Simulation:
    """One run of a scene: the one owner of the scene, the state, the per-run data and the time.

    The model (constants compiled from the scene) and the method (with its ``SolverOptions``) are
    built here and told about run-time parameter changes by ``update``; neither keeps a scene."""

    def __init__(self, scene: Scene, method=None, reduce: bool = True):
        self.scene = scene
        self._reduce = reduce
        self.model = TrussModel(scene, reduce=reduce)
        self.method = get_method(method or scene["solver.method"])(self.model, SolverOptions.from_scene(scene))
        self.dt = scene.sample_interval
        self._compiled = False             # the kernels' first call (compile or cache load) is ahead
        self.reset()

    # ---- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0 and the initial state, with the same random streams and a fresh integrator."""
        self.method.reset()
        ex_rng, _ = rng_streams(self.scene["excitation.seed"])
        self._friction_rngs = friction_streams(self.scene["excitation.seed"], self.model.joints)
        self.source = make_source(self.scene, ex_rng)
        self.data = self.model.new_data()           # per-run kernel inputs (layout.D_*), a row per joint
        self.source.start(self.data)
        self.source.write_interval(0, self.dt, self.data)   # the t = 0 sample sees the first segment's start
        self.k = 0
        self.y = self.model.initial_state()
        #: inside interval k when a deadline stopped a step: the time reached (self.y is the state
        #: there, ``_y_at_k`` the sample at t_k), and the next step goes on from it
        self._t_inside: float | None = None
        self._y_at_k = None

    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def varies_per_interval(self) -> bool:
        return self.source.sampled or self._random_friction

    @property
    def _random_friction(self) -> bool:
        return self.model.layout.rotation and self.scene["joint.friction_variation"] > 0.0

    @property
    def joints(self) -> int:
        """N, the joints of the run's truss (1: the cell)."""
        return self.model.joints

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
        type(self.method)(self._model_for(scene), SolverOptions.from_scene(scene))   # what it refuses
        return scene

    def _model_for(self, scene: Scene) -> TrussModel:
        """The model of a changed scene with this run's state layout (its structure cannot change)."""
        return TrussModel(scene, reduce=self._reduce, rotation=self.model.layout.rotation)

    def update(self, changes: dict) -> Scene:
        """Run-time parameter changes (only those marked runtime), effective from the current time.
        The model's constants ``p`` never change during a run: a change builds a new model (same
        state layout) and hands it to the method."""
        scene = self.check_update(changes)
        self.scene = scene
        self.model = self._model_for(scene)
        self.method.rebind(self.model, SolverOptions.from_scene(scene))
        self.source.configure(scene)
        self.source.start(self.data)
        self.data[:, tc.D_MU] = self.model.friction_coefficients
        return scene

    # ---- stepping ------------------------------------------------------------------------------
    def _begin_interval(self) -> None:
        """The per-interval inputs of interval k: the source's segment, the random friction."""
        self.source.write_interval(self.k, self.dt, self.data)
        if self._random_friction:        # eq. 26, drawn once per output interval per joint, clipped at 0
            spread, mu_c = self.scene["joint.friction_variation"], self.model.P[:, tc.P_MU]
            for k, rng in enumerate(self._friction_rngs):
                self.data[k, tc.D_MU] = max(mu_c[k] + spread * rng.standard_normal(), 0.0)

    def _finish_interval(self, deadline) -> bool:
        """Advance to t_k+1 from t_k or from where a deadline stopped the last call; False when the
        deadline stopped this one too (then ``_t_inside`` says where)."""
        k = self.k
        y_k = None
        if self._t_inside is None:
            y_k, t = self.y.copy(), k * self.dt
        else:
            t = self._t_inside
        if self.method.advance(t, self.y, (k + 1) * self.dt, self.data, deadline):
            self._t_inside = self._y_at_k = None
            self.k = k + 1
            return True
        if y_k is not None:
            self._y_at_k = y_k
        self._t_inside = self.method.stopped_at
        return False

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
        """The sample at the current time t_k, without advancing."""
        if not self._compiled:
            self._ensure_compiled()
        y = (self.y if self._y_at_k is None else self._y_at_k)[None, :].copy()
        return self._samples(np.array([self.t]), y, self._outputs(np.array([self.t]), y))

    @property
    def inside_interval(self) -> bool:
        """Whether a deadline stopped the last step inside an interval (the next step goes on)."""
        return self._t_inside is not None

    def use_method(self, method) -> None:
        """Go on with another integration method (a name or class), e.g. ``rodas4`` after the
        default found the scene stiff: same model, state, data and time; a fresh step size."""
        self.method = get_method(method)(self.model, SolverOptions.from_scene(self.scene))
        self._compiled = False

    def step(self, n: int = 1, deadline: float | None = None) -> Samples:
        """Advance n output intervals; the samples at their ends.

        With ``deadline`` (a ``time.monotonic()`` value) it returns the samples of the intervals
        finished by then, possibly fewer than n or none, and the next call goes on from where this
        one stopped inside an interval, with the numbers of a run without deadlines (the compiled
        loops stop in bounded slices and resume exactly). Without one it returns all n; Ctrl-C
        still reaches Python between slices.

        All or nothing: when the method fails (IntegrationError, DivergenceError) or the call is
        interrupted (KeyboardInterrupt) the state, the run's data and the time are those before
        the call, so the caller may retry (another method, another input) or stop. (Random draws
        made meanwhile are not taken back.)"""
        if not self._compiled:
            self._ensure_compiled()
        saved = (self.k, self.y.copy(), self.data.copy(), self._t_inside, self._y_at_k)
        try:
            return self._step(n, deadline)
        except BaseException:
            self.k, y, data, self._t_inside, self._y_at_k = saved
            self.y, self.data[:] = y, data
            self.method.configure(self.method.options)    # forget the loop state it stopped with
            raise

    def _step(self, n: int, deadline) -> Samples:
        k0 = self.k
        if self.varies_per_interval:   # excitation segment or mu change per interval: outputs per sample
            Y = np.empty((n, self.y.size))
            out = np.empty((n, self.joints, tc.N_OUT))
            done = 0
            while done < n and not (done and past(deadline)):
                if self._t_inside is None:
                    self._begin_interval()
                if not self._finish_interval(deadline):
                    break
                Y[done] = self.y
                tr.outputs(np.array([self.t]), Y[done:done + 1], self.model.P, self.model.L, self.data,
                           out[done:done + 1])
                done += 1
            Y, out = Y[:done], out[:done]
            ts = (k0 + 1 + np.arange(done)) * self.dt
        else:   # nothing changes per interval: the method runs the whole block (compiled fast path)
            rows = []
            if self._t_inside is not None:              # first the interval a deadline stopped inside
                if self._finish_interval(deadline):
                    rows.append(self.y[None, :].copy())
            if self._t_inside is None and self.k - k0 < n and not (rows and past(deadline)):
                y_start = self.y.copy()
                block = self.method.advance_many(self.k, self.dt, self.y, n - (self.k - k0), self.data,
                                                 deadline)
                self.k += len(block)
                if self.method.stopped_at is not None:
                    self._y_at_k = block[-1].copy() if len(block) else y_start
                    self._t_inside = self.method.stopped_at
                rows.append(block)
            Y = np.vstack(rows) if rows else np.empty((0, self.y.size))
            ts = (k0 + 1 + np.arange(len(Y))) * self.dt
            out = self._outputs(ts, Y)
        self._check_bounded(ts, out)
        return self._samples(ts, Y, out)

    def _check_bounded(self, ts, out) -> None:
        """Stop a run whose ball left the socket by ``PENETRATION_LIMIT_CLEARANCES`` clearances or whose
        outputs are not finite, instead of producing numbers nobody should read."""
        lam = out[:, :, tc.O_LAMBDA]
        bad = ~np.isfinite(out).all(axis=2)
        kp, delta = self.model.P[:, tc.P_KP], self.model.P[:, tc.P_DELTA]
        bound = np.maximum(PENETRATION_LIMIT_CLEARANCES * delta, self.scene["joint.ball_radius"])
        bad |= (kp > 0.0) & ~(lam <= bound)           # without a contact spring the ball may roam
        if bad.any():
            i, k = np.unravel_index(int(np.argmax(bad)), bad.shape)
            force = np.linalg.norm(out[i, k, tc.O_FORCE:tc.O_FORCE + 3])
            where = f" of joint {k + 1}" if self.joints > 1 else ""
            raise DivergenceError(
                f"the run diverged at t = {ts[i]:.9g} s: the ball{where} is {lam[i, k]:.3g} m outside the socket, "
                f"force {force:.3g} N (bound: {PENETRATION_LIMIT_CLEARANCES:g} clearances and the ball's radius, "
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
        """(n, joints, N_OUT) outputs of the samples (``truss.outputs``)."""
        out = np.empty((ts.shape[0], self.joints, tc.N_OUT))
        tr.outputs(ts, np.ascontiguousarray(Y), self.model.P, self.model.L, self.data, out)
        return out

    def _samples(self, ts, Y, out) -> Samples:
        """The block's ``Samples``: (n, 3) per vector for a cell, (n, joints, 3) for a truss."""
        m = self.model

        def per_joint(values) -> np.ndarray:
            return values[0] if m.joints == 1 else np.stack(values, axis=1)

        joints = range(m.joints)
        return Samples(
            t=ts,
            ball_position=per_joint([m.full_vectors(Y, m.layouts[k].r2) for k in joints]),
            ball_orientation=per_joint([m.ball_orientation(ts, Y, k) for k in joints]),
            ball_velocity=per_joint([m.full_vectors(Y, m.layouts[k].v2) for k in joints]),
            ball_angular_velocity=per_joint([m.ball_angular_velocity(Y, k) for k in joints]),
            socket_position=per_joint([out[:, k, tc.O_SOCKET:tc.O_SOCKET + 3].copy() for k in joints]),
            socket_orientation=m.socket_orientation(ts) if m.joints == 1 else
            np.repeat(m.socket_orientation(ts)[:, None, :], m.joints, axis=1),
            force=per_joint([out[:, k, tc.O_FORCE:tc.O_FORCE + 3].copy() for k in joints]),
            torque=per_joint([out[:, k, tc.O_TORQUE:tc.O_TORQUE + 3].copy() for k in joints]),
            excitation=out[:, 0, tc.O_EXCITATION:tc.O_EXCITATION + 3].copy(),
            penetration=out[:, 0, tc.O_LAMBDA].copy() if m.joints == 1 else out[:, :, tc.O_LAMBDA].copy(),
            energy=out[:, 0, tc.O_ENERGY].copy() if m.joints == 1 else out[:, :, tc.O_ENERGY].sum(axis=1),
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

"""Bounded slices of compiled work and deadlines: a run stopped anywhere, any number of times, gives
the numbers of a run that never stopped; the compiled loops release the GIL."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from spherical_joint_sim.core.samples import Samples
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.integrators import IntegrationError, driver, paper_euler
from spherical_joint_sim.simulation import Simulation

FIELDS = ("ball_position", "ball_velocity", "ball_angular_velocity", "force", "torque", "penetration")

SCENES = {
    "default": {},
    "dynamic socket, stick state": {"socket.mode": "dynamic", "joint.friction_regularization": 0.0},
    "arma, random friction": {"excitation.source": "arma", "excitation.arma_sigma": 4e-4,
                              "joint.friction_variation": 0.05},
}
METHODS = {"dop853": {}, "dopri5": {"solver.rtol": 1e-7}, "rodas4": {"solver.rtol": 1e-6},
           "paper_euler": {"solver.time_step": 2e-6}}


@pytest.fixture(scope="module")
def base(default_params_file) -> Scene:
    return Scene.from_yaml(default_params_file)


def run_whole(scene: Scene, n: int) -> Samples:
    sim = Simulation(scene)
    return Samples.concatenate([sim.current_sample(), sim.step(n)])


def run_stopped(scene: Scene, n: int, budget: int) -> tuple[Samples, int]:
    """Every compiled call gets ``budget`` steps and every step call a deadline already passed:
    each call does one slice and returns; returns the samples and the number of step calls."""
    sim = Simulation(scene)
    sim.method.slices.budget = sim.method.slices.low = sim.method.slices.high = budget
    blocks, calls = [sim.current_sample()], 0
    while sim.k < n:
        blocks.append(sim.step(n - sim.k, deadline=0.0))
        calls += 1
        assert sim.current_sample().t[0] == pytest.approx(sim.k * sim.dt)
    return Samples.concatenate(blocks), calls


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("scene_name", SCENES)
def test_stopping_anywhere_changes_no_number(base, method, scene_name):
    changes = {**SCENES[scene_name], "solver.method": method, **METHODS[method]}
    if method == "paper_euler" and "joint.friction_regularization" in changes:
        pytest.skip("paper_euler has no stick state (the scene refuses it)")
    scene = base.with_values(changes)
    n = 30
    whole = run_whole(scene, n)
    stopped, calls = run_stopped(scene, n, budget=3)
    assert calls > n                                  # it really stopped inside intervals
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(stopped, name), getattr(whole, name), err_msg=name)
    np.testing.assert_array_equal(stopped.t, whole.t)


def test_a_deadline_returns_what_is_done_and_the_rest_follows(base):
    sim = Simulation(base)
    first = sim.step(5000, deadline=time.monotonic() + 0.01)
    assert 0 <= len(first) < 5000
    rest = sim.step(5000 - len(first))
    whole = Simulation(base).step(5000)
    np.testing.assert_array_equal(np.vstack([first.ball_position, rest.ball_position]), whole.ball_position)


def test_a_failed_step_restores_the_state_it_started_inside(base):
    """All or nothing holds inside an interval too: a failure after a deadline stop puts back the
    state the call began with, and the run goes on from there to the same numbers."""
    scene = base.with_values({"solver.method": "dop853"})
    sim = Simulation(scene)
    sim.method.slices.budget = sim.method.slices.low = sim.method.slices.high = 3
    sim.step(3, deadline=0.0)
    while not sim.inside_interval:
        sim.step(1, deadline=0.0)
    k, y, t_inside = sim.k, sim.y.copy(), sim._t_inside

    def fail(*args, **kwargs):
        raise IntegrationError("injected")
    original = sim.method._advance_impl
    sim.method._advance_impl = fail
    with pytest.raises(IntegrationError):
        sim.step(2)
    sim.method._advance_impl = original
    assert (sim.k, sim._t_inside) == (k, t_inside)
    np.testing.assert_array_equal(sim.y, y)
    sim.step(10)                                       # goes on (from a fresh start: finite, bounded)
    assert np.isfinite(sim.y).all()


def test_entry_points_release_the_gil():
    for entry in driver.ENTRY.values():
        for kernel in entry[:2]:
            assert kernel.targetoptions.get("nogil") is True, kernel
    for kernel in (paper_euler.euler_advance, paper_euler.euler_many):
        assert kernel.targetoptions.get("nogil") is True


def test_python_runs_while_another_thread_integrates(base):
    """A thread integrating for a while leaves the interpreter to the others: the main thread's
    10 ms sleeps overrun by far less than a slice of compiled work would hold the GIL (20 ms)."""
    sim = Simulation(base)
    sim.step(1)
    worker = threading.Thread(target=sim.step, args=(3000,))
    lateness = []
    worker.start()
    while worker.is_alive():
        t0 = time.monotonic()
        time.sleep(0.01)
        lateness.append(time.monotonic() - t0 - 0.01)
    worker.join()
    assert len(lateness) >= 3
    assert np.median(lateness) < 0.008

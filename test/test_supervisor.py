"""The supervisor below the node (no rclpy): ``Simulation.fork``, the fault ladder, the trial of a
run-time change on a fork, the start-up check, the stiff time scales it names."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spherical_joint_sim.core.parameters import ParameterError
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import Simulation
from spherical_joint_sim.simulation.supervisor import Supervisor, finite_rows, stiff_parameters


def _scene(default_params_file, **changes) -> Scene:
    return Scene.from_yaml(default_params_file).with_values({k.replace("__", "."): v for k, v in changes.items()})


@pytest.mark.parametrize("changes", [{}, {"excitation__source": "arma", "joint__friction_variation": 0.05}],
                         ids=["harmonic", "arma, random friction"])
def test_fork_steps_to_the_runs_numbers_and_leaves_it_alone(default_params_file, changes):
    """A fork copies state, time, method, excitation source and friction stream: both step to the
    numbers of an uninterrupted run (ARMA and eq. 26 draws included), stepping one leaves the other."""
    scene = _scene(default_params_file, **changes)
    reference = Simulation(scene).step(60)
    sim = Simulation(scene)
    first = sim.step(20)
    fork = sim.fork()
    ahead = fork.step(40)                       # the fork runs ahead first ...
    assert sim.t == pytest.approx(0.02) and fork.t == pytest.approx(0.06)
    rest = sim.step(40)                         # ... and the run still gives its own numbers
    for got in (ahead, rest):
        np.testing.assert_array_equal(got.ball_position, reference.ball_position[20:])
        np.testing.assert_array_equal(got.excitation, reference.excitation[20:])
    np.testing.assert_array_equal(first.force, reference.force[:20])
    assert fork.scene is sim.scene and fork.data is not sim.data and fork.y is not sim.y


def test_trial_refuses_a_diverging_change_and_leaves_the_run(default_params_file):
    """A weak socket: excitation.amplitude 0.5 m throws the ball out on the fork, so the change is
    refused with the reason; the run itself is untouched and steps on; a harmless change passes."""
    scene = _scene(default_params_file, joint__contact_stiffness=10.0, joint__contact_damping=0.0,
                   ball__link_stiffness=1.0)
    sup = Supervisor(Simulation(scene))
    sup.step(10)
    y = sup.sim.y.copy()
    with pytest.raises(ParameterError, match=r"excitation.amplitude = 0.5 cannot be integrated .*diverged"):
        sup.trial(sup.sim.fork(), {"excitation.amplitude": 0.5}, periods=200, seconds=30.0)
    np.testing.assert_array_equal(sup.sim.y, y)
    assert sup.sim.scene["excitation.amplitude"] == scene["excitation.amplitude"]
    sup.trial(sup.sim.fork(), {"excitation.amplitude": 1e-3}, periods=20, seconds=30.0)
    assert len(sup.step(5)) == 5


def test_start_check_refuses_what_the_method_refuses_outright(default_params_file):
    """paper_euler above its stability limit is refused before anything runs (simulate's message);
    a scene that only fails while integrated (dop853 at amplitude 1 m) is left to the ladder."""
    sup = Supervisor(Simulation(_scene(default_params_file, solver__method="paper_euler", solver__time_step=1e-3)))
    with pytest.raises(ParameterError, match="solver.time_step = 0.001 s is above the stability limit"):
        sup.check_start()
    Supervisor(Simulation(_scene(default_params_file))).check_start()
    Supervisor(Simulation(_scene(default_params_file, excitation__amplitude=1.0))).check_start(seconds=5.0)


def test_ladder_falls_back_to_the_stiff_method(default_params_file):
    """Kp 1e13 and Cp 1e9 stop dop853 at t = 3 ms: the step is retried with rodas4, which stays,
    and the event is reported; ``reset`` returns to the scene's method."""
    faults = []
    sup = Supervisor(Simulation(_scene(default_params_file, joint__contact_stiffness=1e13,
                                       joint__contact_damping=1e9)), on_fault=faults.append)
    samples = [sup.step(1) for _ in range(5)]
    assert all(s is not None and len(s) == 1 for s in samples) and sup.error is None
    assert sup.on_stiff_fallback and sup.sim.method.name == "rodas4" and sup.faults["stiff_fallbacks"] == 1
    assert len(faults) == 1 and "retrying with the stiff method rodas4" in faults[0]
    sup.reset()
    assert sup.sim.method.name == "dop853" and sup.sim.t == 0.0 and sup.faults["stiff_fallbacks"] == 0


def test_a_change_that_fails_later_is_rolled_back(default_params_file):
    """A queued change is applied between steps; when the run then diverges, the change is rolled
    back (on_rollback gets the previous values) and the period integrates with them."""
    rolled = []
    scene = _scene(default_params_file, joint__contact_stiffness=10.0, joint__contact_damping=0.0,
                   ball__link_stiffness=1.0)
    sup = Supervisor(Simulation(scene), on_rollback=rolled.append)
    sup.step(20)
    sup.queue({"excitation.amplitude": 0.5})
    assert sup.check({"joint.clearance": 2e-3})["excitation.amplitude"] == 0.5   # validated after the queue
    assert sup.apply_pending() == {"excitation.amplitude": 0.5} and sup.apply_pending() == {}
    produced = 0
    while not rolled and produced < 5000:
        produced += len(sup.step(50) or ())
    assert rolled == [{"excitation.amplitude": scene["excitation.amplitude"]}]
    assert sup.faults["rolled_back_changes"] == 1 and sup.error is None
    assert sup.sim.scene["excitation.amplitude"] == scene["excitation.amplitude"]


def test_a_divergence_with_nothing_to_undo_is_the_error_state(default_params_file):
    faults = []
    scene = _scene(default_params_file, joint__contact_stiffness=1.0, joint__contact_damping=0.0,
                   ball__link_stiffness=1.0, ball__initial_velocity=[10.0, 0.0, 0.0])
    sup = Supervisor(Simulation(scene), on_fault=faults.append)
    good = sup.step(50)
    assert good is not None and 0 < len(good) < 50 and np.isfinite(good.ball_position).all()
    assert sup.error.startswith("diverged") and "ERROR state" in faults[-1]
    assert sup.step(1) is None                  # nothing in the ERROR state
    sup.reset()
    assert sup.error is None and len(sup.step(3)) == 3


def test_non_finite_samples_are_never_handed_out(default_params_file, monkeypatch):
    sim = Simulation(_scene(default_params_file))
    sup = Supervisor(sim, on_fault=lambda text: None)
    step = sim.step

    def poisoned(n, deadline=None):
        block = step(n, deadline)
        block.force[1, 0] = math.nan
        return block

    monkeypatch.setattr(sim, "step", poisoned)
    samples = sup.step(4)
    assert len(samples) == 3 and finite_rows(samples).all() and sup.faults["non_finite_dropped"] == 1


def test_stiff_parameters_name_the_fastest_time_scale(default_params_file):
    stiff = stiff_parameters(_scene(default_params_file, joint__contact_stiffness=1e13))
    assert stiff.startswith("contact period") and "joint.contact_stiffness = 1e+13" in stiff
    shaken = stiff_parameters(_scene(default_params_file, excitation__amplitude=1.0))
    assert shaken.startswith("friction relaxation") and "excitation.amplitude = 1" in shaken


def test_a_failure_is_not_lost_when_the_deadline_cuts_the_retry(default_params_file):
    """Steps collapse (clearance 1 nm, Kp 1e13: rodas4 after ~2e5 steps of 1e-11 s): the block of 50
    fails and is retried period by period; that retry stopping at the deadline must leave the
    failure standing (taken as integrated, it restarted the method's loop every call and the run
    crawled on for good, > 1.8e6 steps in 12 s without an error)."""
    import time
    scene = _scene(default_params_file, joint__clearance=1e-9, joint__contact_stiffness=1e13, solver__method="rodas4")
    sup = Supervisor(Simulation(scene))
    end = time.monotonic() + 60.0
    while sup.error is None and time.monotonic() < end:
        sup.step(50, time.monotonic() + 0.025)
    assert sup.error is not None and "steps collapsed" in sup.error

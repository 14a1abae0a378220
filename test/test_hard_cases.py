"""Hard cases: each must stay finite, gain no energy when passive, keep penetration bounded, and end
in a clear IntegrationError or a smaller step, never a silent blow-up."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spherical_joint_sim.integrators import IntegrationError
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import Simulation

ADAPTIVE = ["dop853", "dopri5", "rodas4"]


@pytest.fixture(scope="module")
def base(default_params_file) -> Scene:
    return Scene.from_yaml(default_params_file)


def passive(scene: Scene, **extra) -> Scene:
    """No excitation (static socket, no spin), the ball thrown at the wall: energy may only fall."""
    return scene.with_values({"excitation.source": "none", "socket.angular_velocity": [0.0, 0.0, 0.0],
                              "ball.initial_velocity": [0.5, 0.2, 0.0],
                              "ball.initial_angular_velocity": [0.0, 0.0, 30.0], **extra})


def run(scene: Scene, n: int, method: str, **solver):
    sim = Simulation(scene.with_values({"solver.method": method, **solver}))
    samples = sim.step(n)
    assert np.all(np.isfinite(samples.ball_position)) and np.all(np.isfinite(samples.force))
    return sim, samples


def assert_no_energy_gain(samples, rel=1e-6):
    e = samples.energy
    gain = np.max(np.diff(e)) if e.size > 1 else 0.0
    assert gain <= rel * e.max(), f"energy rose by {gain:.3g} J (max {e.max():.3g} J)"


def impact_penetration(scene: Scene, speed: float) -> float:
    """Undamped spring impact: v sqrt(m / Kp) (damping and the link only lower it)."""
    return speed * math.sqrt(scene["ball.mass"] / scene["joint.contact_stiffness"])


@pytest.mark.parametrize("method", ADAPTIVE)
def test_contact_stiffness_1e9(base, method):
    scene = passive(base, **{"joint.contact_stiffness": 1e9})
    sim, s = run(scene, 30, method)
    assert sim.method.events >= 2                          # it did hit the wall
    assert s.penetration.max() <= 1.05 * impact_penetration(scene, 0.6)
    assert_no_energy_gain(s)


def test_contact_stiffness_1e9_paper_euler_refuses(base):
    sim = Simulation(passive(base, **{"joint.contact_stiffness": 1e9, "solver.method": "paper_euler"}))
    with pytest.raises(IntegrationError, match=r"solver.time_step .* stability limit .* largest stable step"):
        sim.step(1)


@pytest.mark.parametrize("clearance", [1e-7, 0.0])
@pytest.mark.parametrize("method", ["dop853", "rodas4"])
def test_tiny_and_zero_clearance(base, clearance, method):
    scene = passive(base, **{"joint.clearance": clearance})
    sim, s = run(scene, 30, method)
    assert s.penetration.max() <= 1.05 * impact_penetration(scene, 0.6) + clearance
    assert_no_energy_gain(s)
    driven = base.with_values({"joint.clearance": clearance})
    _, d = run(driven, 20, method)
    assert d.penetration.max() < 2 * driven["excitation.amplitude"]


@pytest.mark.parametrize("method", ADAPTIVE)
def test_grazing_amplitude_equals_clearance(base, method):
    """The socket touches the resting ball tangentially at every peak: zero force, nothing moves."""
    scene = base.with_values({"excitation.amplitude": base["joint.clearance"], "model.friction": "none"})
    _, s = run(scene, 20, method)
    assert s.penetration.max() <= 1e-12
    assert np.max(np.abs(s.ball_position)) < 1e-12


@pytest.mark.parametrize("law", ["paper", "coulomb"])
def test_zero_relative_spin(base, law):
    """sigma = 0/0 (no relative spin, paper) and v_t = 0/0 (pure normal impact, coulomb): regularised."""
    scene = base.with_values({"model.friction": law, "socket.angular_velocity": [0.0, 0.0, 0.0],
                              "excitation.direction": [1.0, 0.0, 0.0]})
    _, s = run(scene, 20, "dop853")
    assert np.max(np.abs(s.torque)) == 0.0                 # nothing to turn the ball
    assert np.max(np.abs(s.ball_position[:, 1:])) == 0.0   # and nothing pushes it off the axis


def test_friction_cancels_spin_then_chatters(base):
    """Socket held off-centre: the ball is pressed into the wall; friction stops its spin, then the
    slip chatters around zero inside the regularisation. Passive: energy may only fall."""
    scene = base.with_values({"excitation.source": "topic", "socket.angular_velocity": [0.0, 0.0, 0.0],
                              "ball.initial_angular_velocity": [0.0, 0.0, 20.0], "ball.inertia": 1e-5,
                              "joint.friction_coefficient": 0.5, "solver.method": "dop853"})
    sim = Simulation(scene)
    sim.set_input([1.2e-3, 0.0, 0.0])
    s = sim.step(200)
    assert np.all(np.isfinite(s.ball_angular_velocity))
    spin = s.ball_angular_velocity[:, 2]
    assert abs(spin[-1]) < 0.01 * 20.0                      # the spin was cancelled
    assert np.all(s.penetration[-100:] > 0.0)               # settled into steady contact
    assert_no_energy_gain(s)


@pytest.mark.parametrize("method", ["dop853", "rodas4"])
def test_high_contact_damping_tension_and_clamp(base, method):
    """Cp = 300 N s/m: the printed law pulls the ball back at separation (tensile normal force);
    kelvin_voigt_clamped never does. Both stay finite and passive."""
    hi = {"joint.contact_damping": 300.0, "node.rate": 20000.0}
    normal = {}
    for law in ("kelvin_voigt", "kelvin_voigt_clamped"):
        _, s = run(base.with_values({"model.contact_law": law, **hi}), 400, method)
        d = s.ball_position - s.socket_position
        n = d / np.linalg.norm(d, axis=1, keepdims=True)
        normal[law] = np.einsum("ij,ij->i", s.force, n)      # > 0: the force pulls the ball outwards
        _, p = run(passive(base, **{"model.contact_law": law, **hi}), 400, method)
        assert_no_energy_gain(p)
    assert normal["kelvin_voigt"].max() > 1e-3
    assert normal["kelvin_voigt_clamped"].max() <= 1e-12


def test_step_far_above_stability_limit(base):
    scene = base.with_values({"solver.method": "paper_euler", "solver.time_step": 1e-4})
    with pytest.raises(IntegrationError, match=r"paper_euler.*0.0001 s.*stability limit.*1.96e-05 s"):
        Simulation(scene).step(5)
    for method in ADAPTIVE:
        sim = Simulation(scene.with_values({"solver.method": method}))
        sim.step(5)
        assert sim.method.rejected > 0                      # the 1e-4 s first trial was cut down
        assert np.all(np.isfinite(sim.y))


@pytest.mark.slow
def test_a_million_contacts(base):
    """A ball bouncing elastically across a 0.1 mm gap, ~6000 contacts per simulated second, until
    10^6 contacts: energy stays put (elastic), penetration stays at the impact bound, no NaN."""
    scene = base.with_values({
        "model.dimension": "planar", "model.friction": "none", "model.contact_law": "kelvin_voigt",
        "excitation.direction": [1.0, 0.0, 0.0], "socket.angular_velocity": [0.0, 0.0, 0.0],
        "excitation.source": "none", "ball.link_stiffness": 0.0, "ball.link_damping": 0.0,
        "joint.contact_damping": 0.0, "joint.contact_stiffness": 1e8, "joint.clearance": 1e-4,
        "ball.initial_velocity": [2.0, 0.0, 0.0], "solver.method": "dop853", "solver.rtol": 1e-8,
        "solver.atol": 1e-14, "node.rate": 100.0})
    sim = Simulation(scene)
    e0 = 0.5 * scene["ball.mass"] * 2.0 ** 2
    peak_pen = 0.0
    e_hi = e_lo = e0
    while sim.method.events < 2_000_000:                    # onset + separation per contact
        s = sim.step(500)
        assert np.all(np.isfinite(s.ball_position))
        peak_pen = max(peak_pen, s.penetration.max())
        e_hi, e_lo = max(e_hi, s.energy.max()), min(e_lo, s.energy.min())
        assert sim.t < 400.0
    assert peak_pen <= 1.001 * impact_penetration(scene, 2.0)
    assert e_hi <= e0 * (1 + 1e-3) and e_lo >= e0 * (1 - 1e-2)


def test_a_failed_step_leaves_the_run_where_it_was_and_another_method_goes_on():
    """Simulation.step is all or nothing: an IntegrationError leaves state, data and time as before
    the call, so the node can retry with a stiffer method (use_method) instead of dying."""
    scene = Scene.default().with_values({"solver.method": "paper_euler", "solver.time_step": 1e-3})
    sim = Simulation(scene)
    y0, data0 = sim.y.copy(), sim.data.copy()
    with pytest.raises(IntegrationError):
        sim.step(5)
    assert sim.k == 0 and np.array_equal(sim.y, y0) and np.array_equal(sim.data, data0)
    sim.use_method("dop853")
    block = sim.step(5)
    assert sim.k == 5 and np.all(np.isfinite(block.force))
    np.testing.assert_array_equal(block.force, Simulation(scene.with_values({"solver.method": "dop853"})).step(5).force)

"""The truss-cell physics against physics checked independently of the code.

Closed forms (free vibration, restitution of the Kelvin-Voigt law), energy balance, symmetry under
rotations, the reduced models against the full one, and the friction laws' geometry.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from kernel_helpers import kernel_model
from spherical_joint_sim.physics import truss_cell as tc
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import Simulation, simulate

FREE = {"excitation.source": "none", "socket.angular_velocity": [0.0, 0.0, 0.0]}


def scene(**changes) -> Scene:
    values = dict(FREE)
    values.update({k.replace("__", "."): v for k, v in changes.items()})
    return Scene.default().with_values(values)


# ---- closed forms ---------------------------------------------------------------------------------

def test_free_vibration_without_contact_matches_closed_form():
    """Large clearance: the ball on link 2 is a damped oscillator at sqrt(Ks/m) with zeta = Cs/(2 sqrt(Ks m))."""
    m, ks, cs, x0, v0 = 0.05, 1.0e4, 2.0, 1.0e-3, 0.3
    s = scene(joint__clearance=0.5, ball__mass=m, ball__link_stiffness=ks, ball__link_damping=cs,
              ball__initial_position=[x0, 0.0, 0.0], ball__initial_velocity=[v0, 0.0, 0.0],
              model__friction="none", solver__time_step=2e-8, node__rate=2000.0)
    r = simulate(s, 0.05)
    wn = math.sqrt(ks / m)
    zeta = cs / (2 * math.sqrt(ks * m))
    wd = wn * math.sqrt(1 - zeta ** 2)
    t = r.t
    exact = np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + (v0 + zeta * wn * x0) / wd * np.sin(wd * t))
    amp = math.hypot(x0, v0 / wn)
    assert np.max(np.abs(r.ball_position[:, 0] - exact)) < 1e-3 * amp
    assert np.max(np.abs(r.ball_position[:, 1:])) == 0.0
    assert np.all(r.penetration < 0) and np.all(r.force == 0.0)


@pytest.mark.parametrize("direction", [[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
def test_restitution_of_kelvin_voigt_law(direction):
    """A free ball hits the wall at v0 and leaves at e v0, e = exp(-zeta pi / sqrt(1 - zeta^2))."""
    m, kp, cp, v0, delta = 0.05, 5.0e5, 8.0, 0.1, 1.0e-3
    d = np.array(direction)
    s = scene(joint__clearance=delta, ball__mass=m, ball__link_stiffness=0.0, ball__link_damping=0.0,
              joint__contact_stiffness=kp, joint__contact_damping=cp, model__contact_law="kelvin_voigt",
              model__friction="none", ball__initial_velocity=list(v0 * d), solver__time_step=2e-8,
              node__rate=1000.0)
    r = simulate(s, 0.016)          # wall at 10 ms, contact ~1 ms, then free flight back
    zeta = cp / (2 * math.sqrt(kp * m))
    e = math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))
    v_out = r.ball_velocity[-1]
    assert r.penetration[-1] < 0
    assert np.dot(v_out, d) == pytest.approx(-e * v0, rel=2e-4)
    assert np.linalg.norm(v_out - np.dot(v_out, d) * d) < 1e-9


def test_clamped_law_never_pulls_and_paper_law_does():
    """High contact damping: eq. 1 as printed turns tensile before separation, the clamped law does not."""
    base = dict(joint__clearance=1e-3, ball__link_stiffness=0.0, ball__link_damping=0.0,
                joint__contact_damping=150.0, model__friction="none",
                ball__initial_velocity=[0.5, 0.0, 0.0], solver__time_step=1e-8, node__rate=200000.0)
    r_kv = simulate(scene(model__contact_law="kelvin_voigt", **base), 0.0035)
    r_cl = simulate(scene(model__contact_law="kelvin_voigt_clamped", **base), 0.0035)
    # force on the ball along +x is a pull toward the wall (tensile contact)
    assert r_kv.force[:, 0].max() > 1.0
    assert r_cl.force[:, 0].max() <= 0.0
    # both rebound; the clamped ball keeps more speed (the damper can't hold it back)
    assert r_cl.ball_velocity[-1, 0] < r_kv.ball_velocity[-1, 0] < 0


# ---- energy -----------------------------------------------------------------------------------------

def passive_probe(**changes) -> Scene:
    """A ball circling along the socket wall, spinning, socket at rest: contact kept by the centripetal force."""
    values = dict(joint__clearance=1e-3, ball__link_stiffness=0.0, ball__link_damping=0.0,
                  joint__contact_damping=0.0, ball__inertia=1e-2,
                  ball__initial_position=[1.02e-3, 0.0, 0.0], ball__initial_velocity=[0.0, -1.0, 0.0],
                  ball__initial_angular_velocity=[0.0, 0.0, 50.0], solver__time_step=1e-7,
                  node__rate=2000.0)
    values.update(changes)
    return scene(**values)


def test_dissipative_friction_never_gains_energy():
    r = simulate(passive_probe(model__friction="coulomb", joint__contact_damping=1.0,
                               ball__link_damping=0.5, ball__inertia=1e-4), 0.03)
    assert np.all(r.penetration[1:] > -5e-4)            # it stays near the wall for a while
    rise = np.diff(r.energy)
    assert rise.max() <= 1e-9 * r.energy[0]
    assert r.energy[-1] < 0.99 * r.energy[0]


def test_paper_friction_law_can_gain_energy():
    """Regression: eq. 8-12 take the direction from the spin alone, so they pump energy into translation."""
    r = simulate(passive_probe(model__friction="paper"), 0.03)
    assert r.energy[-1] > 1.01 * r.energy[0]


def test_energy_conserved_to_first_order_without_damping_and_friction():
    """Undamped, frictionless impacts: paper_euler's energy drift halves with the step (first order)."""
    def drift(h):
        s = scene(joint__clearance=1e-3, joint__contact_damping=0.0, ball__link_damping=0.0,
                  ball__link_stiffness=0.0, solver__method="paper_euler",
                  model__friction="none", ball__initial_velocity=[0.3, 0.2, -0.1],
                  ball__initial_position=[0.0, 5e-4, 0.0], solver__time_step=h, node__rate=1000.0)
        r = simulate(s, 0.04)
        assert np.sum(np.diff(np.sign(r.penetration)) > 0) >= 2     # several impacts
        return abs(r.energy[-1] - r.energy[0]) / r.energy[0]
    d1, d2 = drift(1e-7), drift(5e-8)
    assert d1 < 1e-2
    assert d1 / d2 == pytest.approx(2.0, rel=0.15)


# ---- symmetry and reduced models -----------------------------------------------------------------------

def _rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@pytest.mark.parametrize("friction", ["coulomb", "paper"])
def test_rotating_the_scene_rotates_the_response(friction):
    R = _rotation([0.3, -0.5, 0.8], 1.1)
    # a fixed-step method: an adaptive one picks other steps in rotated axes (error norms are per component)
    base = Scene.default().with_values({"model.friction": friction, "solver.method": "paper_euler",
                                        "solver.time_step": 1e-6,
                                        "ball.initial_angular_velocity": [5.0, -3.0, 2.0]})
    rot = base.with_values({k: list(R @ np.array(base[k])) for k in (
        "excitation.direction", "socket.angular_velocity", "ball.initial_angular_velocity")})
    a, b = simulate(base, 0.03), simulate(rot, 0.03)
    assert np.sum(a.penetration >= 0) > 5
    scale = base["joint.clearance"]
    assert np.max(np.abs(a.ball_position @ R.T - b.ball_position)) < 1e-8 * scale
    assert np.max(np.abs(a.force @ R.T - b.force)) < 1e-6 * np.abs(a.force).max()
    assert np.max(np.abs(a.torque @ R.T - b.torque)) < 1e-6 * np.abs(a.torque).max()


@pytest.mark.parametrize("friction", ["coulomb", "paper", "none"])
@pytest.mark.parametrize("socket", ["prescribed", "dynamic"])
def test_planar_scene_equals_spatial_model_in_the_plane(friction, socket):
    planar = Scene.default().with_values({
        "model.dimension": "planar", "model.friction": friction, "socket.mode": socket,
        "excitation.direction": [0.6, 0.8, 0.0], "socket.angular_velocity": [0.0, 0.0, 40.0],
        "ball.initial_angular_velocity": [0.0, 0.0, -10.0], "solver.time_step": 1e-6,
        "solver.method": "paper_euler",   # fixed steps: the models, not step-size control, are compared
        "excitation.amplitude": 1.5e-3 if socket == "prescribed" else 4e-3})
    spatial = planar.with_values({"model.dimension": "spatial"})
    reduced = Simulation(planar)
    assert reduced.model.n_states < Simulation(spatial).model.n_states
    a, b = simulate(planar, 0.03), simulate(spatial, 0.03)
    assert np.sum(a.penetration >= 0) > 5
    for field in ("ball_position", "socket_position", "force", "torque", "ball_angular_velocity",
                  "ball_orientation", "energy"):
        x, y = getattr(a, field), getattr(b, field)
        # the orientation is an angle in the plane and a quaternion in space: equal to rounding
        tol = 1e-9 if field == "ball_orientation" else 1e-12
        assert np.max(np.abs(x - y)) <= tol * max(1.0, np.abs(y).max()), field
    assert np.all(b.ball_position[:, 2] == 0.0)


def test_frictionless_scene_drops_rotation_and_matches_the_full_model():
    s = Scene.default().with_values({"joint.friction_coefficient": 0.0, "solver.method": "paper_euler",
                                     "ball.initial_angular_velocity": [1.0, 2.0, 3.0]})
    reduced, full = Simulation(s), Simulation(s, reduce=False)
    assert reduced.model.n_states == 6 and full.model.n_states == 13
    a, b = simulate(s, 0.03), simulate(s, 0.03, reduce=False)
    assert np.sum(a.penetration >= 0) > 5
    for field in ("ball_position", "force", "torque", "ball_angular_velocity", "energy"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.max(np.abs(a.ball_orientation - b.ball_orientation)) < 1e-6


# ---- friction geometry ------------------------------------------------------------------------------

def _joint(scene_, y, t=0.0):
    model, data = kernel_model(scene_)
    j = tc.joint_state(t, y, model.p, model.L[0], data[0])
    return model, np.array([j.fx, j.fy, j.fz]), np.array([j.tx, j.ty, j.tz]), j.lam


def _contact_state(model, d, w2, v2=(0.0, 0.0, 0.0)):
    y = model.initial_state()
    L = model.layout
    y[L.r2] = d
    y[L.v2] = v2
    y[L.w2] = w2
    return y


def test_paper_friction_is_perpendicular_to_d_and_spin_with_magnitude_mu_fc():
    s = Scene.default().with_values({"model.friction": "paper", "excitation.source": "none",
                                     "model.contact_law": "kelvin_voigt",
                                     "socket.angular_velocity": [1.0, -2.0, 30.0]})
    model, data = kernel_model(s)
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        d = n * (s["joint.clearance"] + 2e-4)
        w2 = rng.normal(size=3) * 40
        y = _contact_state(model, d, w2)
        _, f, torque, lam = _joint(s, y)
        fc = s["joint.contact_stiffness"] * lam                    # at rest: |F_c| = Kp lambda
        ff = f + fc * n                                             # remove the normal force
        dw = w2 - np.array(s["socket.angular_velocity"])
        assert abs(ff @ n) < 1e-9 * fc
        assert abs(ff @ dw) < 1e-9 * fc * np.linalg.norm(dw)
        # magnitude mu |F_c| up to the regularisation (v_reg / R2 = 0.1 rad/s against tens of rad/s)
        assert np.linalg.norm(ff) == pytest.approx(0.1 * fc, rel=1e-4)
        assert torque @ dw < 0                                      # opposes the relative spin
        assert np.allclose(torque, s["joint.ball_radius"] * np.cross(n, ff), rtol=0, atol=1e-12)


def test_coulomb_friction_opposes_slip_and_is_regularised_at_zero_slip():
    s = Scene.default().with_values({"excitation.source": "none", "model.contact_law": "kelvin_voigt",
                                     "socket.angular_velocity": [0.0, 0.0, 0.0]})
    model, data = kernel_model(s)
    n = np.array([0.0, 0.6, 0.8])
    d = n * (s["joint.clearance"] + 1e-4)
    fc = s["joint.contact_stiffness"] * 1e-4
    # pure spin: slip of the contact point is w x R2 n; friction opposes it
    w2 = np.array([10.0, 0.0, 0.0])
    _, f, torque, _ = _joint(s, _contact_state(model, d, w2))
    ff = f + fc * n
    slip = np.cross(w2, s["joint.ball_radius"] * n)
    assert ff @ slip < 0 and abs(ff @ n) < 1e-9 * fc
    assert np.linalg.norm(ff) == pytest.approx(0.1 * fc, rel=1e-4)
    assert torque @ w2 < 0
    # zero slip (sigma 0/0 for the printed law): finite and zero, no NaN
    _, f0, t0, _ = _joint(s, _contact_state(model, d, np.zeros(3)))
    assert np.all(np.isfinite(f0)) and np.allclose(f0, -fc * n) and np.all(t0 == 0)
    # rolling without slip: ball translates and spins so that the contact point is at rest
    v = np.array([1e-3, 0.0, 0.0]) - (np.array([1e-3, 0.0, 0.0]) @ n) * n
    w_roll = np.cross(v, n) / s["joint.ball_radius"]
    _, fr, _, _ = _joint(s, _contact_state(model, d, w_roll, v))
    assert np.linalg.norm(fr + fc * n) < 1e-9 * fc


def test_paper_law_at_zero_relative_spin_is_finite_and_zero():
    s = Scene.default().with_values({"model.friction": "paper", "excitation.source": "none",
                                     "socket.angular_velocity": [0.0, 0.0, 5.0]})
    model, data = kernel_model(s)
    d = np.array([1.1e-3, 0.0, 0.0])
    _, f, torque, _ = _joint(s, _contact_state(model, d, np.array([0.0, 0.0, 5.0])))
    assert np.all(np.isfinite(f)) and f[1] == 0 and f[2] == 0 and np.all(torque == 0)
    # spin along n only (d x dphi = 0 too)
    _, f, torque, _ = _joint(s, _contact_state(model, d, np.array([7.0, 0.0, 5.0])))
    assert np.all(np.isfinite(f)) and np.linalg.norm(f[1:]) < 1e-12 and np.linalg.norm(torque) < 1e-12


def test_zero_clearance_centred_ball_is_finite():
    s = Scene.default().with_values({"joint.clearance": 0.0, "excitation.source": "none"})
    model, data = kernel_model(s)
    dy = model.rhs(0.0, model.initial_state(), data)
    assert np.all(np.isfinite(dy))


# ---- convergence of the baseline -----------------------------------------------------------------------

def test_paper_euler_converges_at_first_order():
    """Free vibration (closed form): error halves when the step halves."""
    m, ks, x0 = 0.05, 1.0e4, 1.0e-3
    wn = math.sqrt(ks / m)
    zeta = 2.0 / (2 * math.sqrt(ks * m))
    wd = wn * math.sqrt(1 - zeta ** 2)

    def err(h):
        s = scene(joint__clearance=0.5, ball__initial_position=[x0, 0.0, 0.0], model__friction="none",
                  solver__method="paper_euler", solver__time_step=h, node__rate=100.0)
        r = simulate(s, 0.02)
        t = r.t
        exact = np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + zeta * wn * x0 / wd * np.sin(wd * t))
        return np.max(np.abs(r.ball_position[:, 0] - exact))
    e1, e2, e3 = err(4e-6), err(2e-6), err(1e-6)
    assert e1 / e2 == pytest.approx(2.0, rel=0.1)
    assert e2 / e3 == pytest.approx(2.0, rel=0.1)


def test_paper_euler_converges_with_contacts():
    def run(h):
        s = Scene.default().with_values({"solver.method": "paper_euler", "solver.time_step": h})
        return simulate(s, 0.01).ball_position
    ref = run(2.5e-8)
    e1 = np.max(np.abs(run(4e-7) - ref))
    e2 = np.max(np.abs(run(2e-7) - ref))
    assert 1.6 < e1 / e2 < 2.5


@pytest.mark.parametrize("law", ["kelvin_voigt_clamped", "hunt_crossley"])
@pytest.mark.parametrize("socket", ["prescribed", "dynamic"])
@pytest.mark.parametrize("seed", [0, 1])
def test_passive_scenes_never_gain_energy(law, socket, seed):
    """Random initial motion, socket and base at rest, default (Coulomb) friction: E(t) never rises."""
    rng = np.random.default_rng(seed)
    s = scene(model__contact_law=law, socket__mode=socket, joint__hunt_crossley_damping=0.2,
              ball__link_stiffness=2e3, ball__initial_velocity=list(rng.normal(size=3) * 0.4),
              ball__initial_angular_velocity=list(rng.normal(size=3) * 30), solver__time_step=1e-7,
              node__rate=5000.0)
    r = simulate(s, 0.02)
    assert np.sum(r.penetration >= 0) > 3
    assert np.diff(r.energy).max() <= 1e-9 * r.energy[0]
    assert r.energy[-1] < r.energy[0]


def test_reduced_models_agree_with_the_default_adaptive_method():
    """With dop853 the reduced and full models take different steps; they agree to its tolerance."""
    s = Scene.default().with_values({"model.dimension": "planar", "excitation.direction": [0.6, 0.8, 0.0],
                                     "socket.angular_velocity": [0.0, 0.0, 40.0]})
    a = simulate(s, 0.02)
    b = simulate(s.with_values({"model.dimension": "spatial"}), 0.02)
    assert np.sum(a.penetration >= 0) > 5
    assert np.max(np.abs(a.ball_position - b.ball_position)) < 1e-6 * s["joint.clearance"]


@pytest.mark.parametrize("method", ["dop853", "paper_euler"])
def test_reset_replays_a_fresh_run(method):
    """Simulation.reset forgets the integrator's step size and mode and restarts the random streams."""
    s = Scene.default().with_values({"solver.method": method, "joint.friction_variation": 0.02})
    fresh = Simulation(s).step(30)
    sim = Simulation(s)
    sim.step(17)
    sim.reset()
    again = sim.step(30)
    assert np.array_equal(fresh.ball_position, again.ball_position)
    assert np.array_equal(fresh.force, again.force)


def test_default_scene_keeps_relative_spin_over_a_run(default_params_file):
    """Friction needs relative spin (eq. 8-12): the default inertia and socket spin keep it for seconds."""
    s = Scene.from_yaml(default_params_file)
    r = simulate(s, 5.0)
    rel = np.linalg.norm(r.ball_angular_velocity - np.array(s["socket.angular_velocity"]), axis=1)
    assert rel[0] == 50.0
    assert 30.0 < rel[1000] < 49.0          # friction acts (spin changes) ...
    assert rel[5000] > 15.0                 # ... and has not cancelled the relative spin after 5 s
    assert np.abs(r.torque).max() > 0


def test_excitation_phase_polynomials_match_libm():
    """tc.harmonic: angle addition + Taylor polynomials within 1 rad of the reference, libm beyond."""
    w = 800.0
    data = tc.new_data(0.0)[0]
    data[tc.D_EXW] = w
    rng = np.random.default_rng(3)
    for t_ref in (0.0, 0.0123, 7.3, 3600.0):
        tc.set_phase_reference(t_ref, data)
        s0, c0 = math.sin(w * t_ref), math.cos(w * t_ref)
        for t in t_ref + rng.uniform(-1.5, 1.5, 200) / w:
            d = w * (t - t_ref)
            s, c = tc.harmonic(t, data)
            if abs(d) <= tc.PHASE_SPAN:        # the polynomials against libm's sin d, cos d
                assert abs(s - (s0 * math.cos(d) + c0 * math.sin(d))) < 4e-16
                assert abs(c - (c0 * math.cos(d) - s0 * math.sin(d))) < 4e-16
            else:
                assert (s, c) == (math.sin(w * t), math.cos(w * t))
            if t_ref < 1.0:                    # near t = 0: within the rounding of w t (~2 ulp of 10)
                assert abs(s - math.sin(w * t)) < 4e-15 and abs(c - math.cos(w * t)) < 4e-15
        assert tc.harmonic(t_ref, data) == (s0, c0)


def test_friction_switched_on_at_run_time_in_a_frictionless_run_is_refused(default_params_file):
    """A run that started with mu_c = D = 0 has no rotational states: switching friction on would be
    accepted and silently do nothing, so it is refused with the parameter's name."""
    from spherical_joint_sim.core.parameters import ParameterError
    sim = Simulation(Scene.from_yaml(default_params_file).with_values({"joint.friction_coefficient": 0.0}))
    sim.step(5)
    with pytest.raises(ParameterError, match="joint.friction_coefficient = 0.3.*frictionless"):
        sim.update({"joint.friction_coefficient": 0.3})
    sim.update({"joint.contact_damping": 4.0})              # other run-time changes still apply
    full = Simulation(Scene.from_yaml(default_params_file))
    full.update({"joint.friction_coefficient": 0.3})        # with rotational states it is accepted


# ---- the paper's contact assumptions: constant damping ratio, direction-dependent stiffness ----
def _free_ball(**changes):
    """A free ball (no link spring or damper, no excitation, no friction) sent from the socket centre
    along x at 0.1 m/s: one impact on the wall at the clearance, then free flight back."""
    values = {"model.contact_law": "kelvin_voigt", "model.friction": "none", "excitation.source": "none",
              "ball.link_stiffness": 0.0, "ball.link_damping": 0.0, "ball.initial_velocity": [0.1, 0.0, 0.0],
              "socket.angular_velocity": [0.0, 0.0, 0.0], "solver.rtol": 1e-11, "solver.atol": 1e-14}
    values.update(changes)
    return Scene.default().with_values(values)


@pytest.mark.parametrize("zeta", [0.05, 0.2, 0.5])
@pytest.mark.parametrize("kp", [5e5, 4e6])
def test_constant_damping_ratio_gives_the_closed_form_restitution(zeta, kp):
    """Cp = 2 zeta sqrt(Kp m): a Kelvin-Voigt impact is a damped half oscillation, so the ball leaves
    with e = exp(-zeta pi / sqrt(1 - zeta^2)) times its speed, whatever Kp and joint.contact_damping."""
    scene = _free_ball(**{"joint.contact_damping_ratio": zeta, "joint.contact_stiffness": kp,
                          "joint.contact_damping": 123.0})
    out = simulate(scene, 0.02)
    e = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    assert out.ball_velocity[-1, 0] == pytest.approx(-e * 0.1, rel=1e-7)
    assert np.abs(out.ball_velocity[-1, 1:]).max() < 1e-12


def test_constant_damping_ratio_uses_the_reduced_contact_mass_with_a_dynamic_socket():
    """With a dynamic socket free to move (no socket link) the impact is a two-body damped oscillation
    of the reduced mass m m1 / (m + m1): the relative velocity comes out reversed and scaled by e."""
    zeta = 0.2
    scene = _free_ball(**{"joint.contact_damping_ratio": zeta, "socket.mode": "dynamic",
                          "socket.link_stiffness": 0.0, "socket.link_damping": 0.0})
    out = simulate(scene, 0.02)
    e = math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
    sim = Simulation(scene)
    sim.step(20)
    L = sim.model.layout
    relative = sim.y[L.v2][0] - sim.y[L.v1][0]
    assert relative == pytest.approx(-e * 0.1, rel=1e-7)
    assert out.ball_velocity[-1, 0] < 0.0


def _stiffness(scene, n, t=0.0):
    model, _ = kernel_model(scene)
    n = np.asarray(n, dtype=float) / np.linalg.norm(n)
    return tc.contact_coefficients(t, n[0], n[1], n[2], 1.0, model.p)[0]


def test_stiffness_variation_is_symmetric_about_its_phase_and_has_k_lobes():
    theta0, k, eps = 0.4, 3, 0.5
    s = Scene.default().with_values({"joint.stiffness_variation": eps, "joint.stiffness_variation_order": k,
                                     "joint.stiffness_variation_phase": theta0,
                                     "socket.angular_velocity": [0.0, 0.0, 0.0]})
    kp = s["joint.contact_stiffness"]
    for alpha in np.linspace(0.0, math.pi, 7):
        up = _stiffness(s, [math.cos(theta0 + alpha), math.sin(theta0 + alpha), 0.0])
        down = _stiffness(s, [math.cos(theta0 - alpha), math.sin(theta0 - alpha), 0.0])
        turned = _stiffness(s, [math.cos(theta0 + alpha + 2 * math.pi / k), math.sin(theta0 + alpha + 2 * math.pi / k), 0.0])
        assert up == pytest.approx(down, rel=1e-12) and up == pytest.approx(turned, rel=1e-12)
        assert up == pytest.approx(kp * (1 + eps * math.cos(k * alpha)), rel=1e-12)
    assert _stiffness(s, [0.0, 0.0, 1.0]) == kp                       # along the axis: no azimuth, no variation
    assert _stiffness(s.with_values({"joint.stiffness_variation": 0.0}), [1.0, 2.0, 0.0]) == kp


def test_stiffness_variation_turns_with_the_socket():
    """The variation belongs to the socket: after it turned by w t, the stiffest direction turned too."""
    w = 50.0
    s = Scene.default().with_values({"joint.stiffness_variation": 0.5, "joint.stiffness_variation_order": 2,
                                     "socket.angular_velocity": [0.0, 0.0, w]})
    t = 0.013
    for theta in (0.0, 0.7, 2.0):
        now = _stiffness(s, [math.cos(theta + w * t), math.sin(theta + w * t), 0.3], t)
        assert now == pytest.approx(_stiffness(s, [math.cos(theta), math.sin(theta), 0.3], 0.0), rel=1e-12)


def test_stiffness_variation_mirror_symmetric_runs():
    """Planar, frictionless, socket at rest: excitations mirrored about the stiffest direction give
    mirrored motions (the stiffness is symmetric about theta0)."""
    theta0, beta = 0.3, 0.5
    base = {"model.dimension": "planar", "model.friction": "none", "socket.angular_velocity": [0.0, 0.0, 0.0],
            "joint.stiffness_variation": 0.6, "joint.stiffness_variation_order": 3,
            "joint.stiffness_variation_phase": theta0, "joint.contact_damping_ratio": 0.1,
            "solver.rtol": 1e-11, "solver.atol": 1e-14}
    runs = [simulate(Scene.default().with_values({**base, "excitation.direction":
                                                  [math.cos(theta0 + sgn * beta), math.sin(theta0 + sgn * beta), 0.0]}), 0.03)
            for sgn in (1, -1)]
    c, s = math.cos(2 * theta0), math.sin(2 * theta0)
    mirror = np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(runs[0].ball_position @ mirror.T, runs[1].ball_position, atol=1e-9)
    np.testing.assert_allclose(runs[0].force @ mirror.T, runs[1].force, atol=1e-6)
    assert np.max(runs[0].penetration) > 0.0                         # the runs did hit the wall


def test_contact_assumptions_reduced_model_equals_full_model():
    s = Scene.default().with_values({"model.dimension": "planar", "excitation.direction": [0.6, 0.8, 0.0],
                                     "joint.stiffness_variation": 0.4, "joint.contact_damping_ratio": 0.1})
    a, b = simulate(s, 0.03), simulate(s, 0.03, reduce=False)
    np.testing.assert_allclose(a.ball_position, b.ball_position, atol=1e-9 * s["joint.clearance"] * 1e3)
    np.testing.assert_allclose(a.force, b.force, rtol=1e-6, atol=1e-6)

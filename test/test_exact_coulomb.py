"""The Coulomb law with a stick state (``joint.friction_regularization`` below the band speed v_s;
0: exact Coulomb): stick, slip and depart as events.

Checked against a closed form (a block-like ball on a rotating socket wall: the belt-driven
stick-slip oscillator), as the limit of the regularised law, for energy and the friction cone, and on
the default scene's permanent-contact phase, where a small regularisation used to stop the default
method."""
from __future__ import annotations

import math

import numpy as np
import pytest

from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.integrators import IntegrationError
from spherical_joint_sim.physics import friction
from spherical_joint_sim.physics import truss_cell as tc
from spherical_joint_sim.simulation import Simulation

EXACT = {"joint.friction_regularization": 0.0}


class BeltStickSlip:
    """A planar ball pressed against the wall of a socket that turns slowly about z, so the wall
    slides past the contact point at V like a conveyor belt. The ball's inertia is huge (it does not
    roll: a block), the link has no damping. Along the wall (u = -y) the ball is a block on a spring,
    m u'' = -k u + F_t, k = Ks + F_n / U (the link and the normal force tilting with u), F_n held by a
    socket displaced by s along x. From rest, with V = u_b w / 2 (u_b = mu F_n / k, w^2 = k / m):

    * slip until u' = V: u = u_b (1 - cos w t), t1 = asin(1/2) / w;
    * stick, carried by the wall: u = u1 + V (t - t1), until the spring needs more than mu F_n, at
      u = u_b, t2 = t1 + (u_b - u1) / V;
    * slip again: u = u_b + (V / w) sin w (t - t2) (it touches zero slip again after a full period,
      a tangency the test stops short of).
    """

    m, Ks, Kp, mu, R2, delta, Fn = 0.05, 1e4, 5e5, 0.3, 0.01, 0.5, 13.0

    def __init__(self):
        self.e = self.Fn / self.Ks                        # the ball's rest offset along x
        self.s = self.delta + self.e * (self.Ks + self.Kp) / self.Kp
        U = self.s - self.e
        k = self.Ks + self.Fn / U
        self.w = math.sqrt(k / self.m)
        self.ub = self.mu * self.Fn / k
        self.V = 0.5 * self.ub * self.w
        self.spin = self.V / (U + self.R2)
        self.t1 = math.asin(0.5) / self.w
        self.u1 = self.ub * (1.0 - math.cos(self.w * self.t1))
        self.t2 = self.t1 + (self.ub - self.u1) / self.V
        self.t_end = self.t2 + 1.5 * math.pi / self.w

    def scene(self, **extra) -> Scene:
        return Scene.default().with_values({
            "model.dimension": "planar", "excitation.direction": [1.0, 0.0, 0.0],
            "excitation.source": "topic", "socket.angular_velocity": [0.0, 0.0, self.spin],
            "ball.inertia": 1e3, "ball.link_damping": 0.0, "ball.link_stiffness": self.Ks,
            "ball.mass": self.m, "joint.contact_stiffness": self.Kp, "joint.friction_coefficient": self.mu,
            "joint.clearance": self.delta, "joint.ball_radius": self.R2,
            "ball.initial_position": [self.e, 0.0, 0.0], "node.rate": 20000.0, **extra})

    def run(self, **extra):
        sim = Simulation(self.scene(**extra))
        sim.set_input([self.s, 0.0, 0.0])
        return sim, sim.step(int(self.t_end * 20000.0))

    def u(self, t):
        return np.where(t < self.t1, self.ub * (1.0 - np.cos(self.w * t)),
                        np.where(t < self.t2, self.u1 + self.V * (t - self.t1),
                                 self.ub + self.V / self.w * np.sin(self.w * (t - self.t2))))


@pytest.fixture(scope="module")
def belt():
    return BeltStickSlip()


def tangential_and_normal(samples):
    d = samples.ball_position - samples.socket_position
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    fn = np.einsum("ij,ij->i", samples.force, n)
    ft = samples.force - fn[:, None] * n
    return np.linalg.norm(ft, axis=1), np.abs(fn)


@pytest.mark.parametrize("method", ["dop853", "dopri5", "rodas4"])
def test_belt_stick_slip_follows_the_closed_form(belt, method):
    sim, s = belt.run(**EXACT, **{"solver.method": method})
    u = -s.ball_position[:, 1]
    err = np.max(np.abs(u - belt.u(s.t)))
    assert err < 1e-3 * belt.ub, f"max |u - closed form| = {err / belt.ub:.3g} u_b"
    assert sim.method.events == 3                         # stick at t1, depart and slip at t2
    stuck = (s.t > belt.t1 + 1e-4) & (s.t < belt.t2 - 1e-4)
    v = np.gradient(u, s.t)
    assert np.max(np.abs(v[stuck] - belt.V)) < 1e-3 * belt.V   # carried by the wall
    ft, fn = tangential_and_normal(s)
    assert np.all(ft <= belt.mu * fn * (1 + 1e-9))        # inside the cone, on it while slipping


def test_regularised_law_misses_the_stick_the_exact_law_finds(belt):
    """The same scene with today's v_reg = 1e-3 m/s creeps instead of sticking: the closed form
    tells the two laws apart (so the test above is not met by any friction)."""
    _, s = belt.run()
    err = np.max(np.abs(-s.ball_position[:, 1] - belt.u(s.t)))
    assert err > 1e-2 * belt.ub


def test_regularised_law_converges_to_the_exact_law():
    """Default scene, 20 ms: as v_reg falls, the motion approaches the exact law's, through the
    regularised creep (1e-3, 3.01e-4 m/s) and then the stick band (2.99e-4 m/s and below: the
    regularised law outside |v_t| < v_s, a stick inside), with no jump at the band's edge larger
    than the creep's own effect."""
    base = Scene.default()

    def motion(v_reg):
        return Simulation(base.with_values({"joint.friction_regularization": v_reg})).step(20).ball_position

    exact = motion(0.0)
    x = {v: motion(v) for v in (1e-3, 3.01e-4, 2.99e-4, 1e-4, 1e-5)}
    off = {v: np.max(np.abs(x[v] - exact)) for v in x}
    assert off[1e-4] < 0.3 * off[1e-3]
    assert off[1e-5] < 0.1 * off[1e-4]
    assert off[1e-5] < 1e-8                              # of motions of ~2 mm
    assert np.max(np.abs(x[3.01e-4] - x[2.99e-4])) < 0.5 * off[1e-3]


def pressed_ball(v_reg, inertia, n):
    """The ball pressed into a still wall (the socket held 0.2 mm past contact), spinning at 20 rad/s
    about z, mu = 0.5: ``n`` samples."""
    scene = Scene.default().with_values({
        "joint.friction_regularization": v_reg, "excitation.source": "topic",
        "socket.angular_velocity": [0.0, 0.0, 0.0], "ball.initial_angular_velocity": [0.0, 0.0, 20.0],
        "ball.inertia": inertia, "joint.friction_coefficient": 0.5})
    sim = Simulation(scene)
    sim.set_input([1.2e-3, 0.0, 0.0])
    return scene, sim.step(n)


def test_stiff_regularised_friction_is_named_and_the_stick_band_runs():
    """A ball with almost no rotational inertia pressed into a still wall: kappa = 1/m + R2^2/I is
    huge, the regularised law at v_reg = 1e-3 m/s stops dop853 and the message says what to do; below
    the band speed the same scene runs."""
    with pytest.raises(IntegrationError, match=r"regularised friction is stiffer than the contact: "
                                               r"joint.friction_regularization = 0.001 m/s; use .* below 0.0003"):
        pressed_ball(1e-3, 1e-7, 50)
    for v_reg in (1e-4, 0.0):
        _, s = pressed_ball(v_reg, 1e-7, 50)
        assert np.all(np.isfinite(s.ball_position)) and np.diff(s.energy).max() <= 1e-9 * s.energy[0]


@pytest.mark.parametrize("socket", ["prescribed", "dynamic"])
def test_exact_law_never_gains_energy(socket):
    """Passive: socket at rest, the ball thrown spinning at the wall; sticks and impulses only take
    energy out."""
    scene = Scene.default().with_values({
        **EXACT, "socket.mode": socket, "excitation.source": "none",
        "socket.angular_velocity": [0.0, 0.0, 0.0], "ball.initial_velocity": [0.5, 0.2, 0.1],
        "ball.initial_angular_velocity": [10.0, -20.0, 30.0], "ball.inertia": 1e-5,
        "joint.friction_coefficient": 0.5, "node.rate": 5000.0})
    sim = Simulation(scene)
    s = sim.step(200)
    assert sim.method.events >= 3 and np.sum(s.penetration >= 0.0) >= 4   # it hit the wall
    assert np.diff(s.energy).max() <= 1e-9 * s.energy[0]
    assert s.energy[-1] < 0.9 * s.energy[0]


def slip_on_a_still_wall(samples, radius):
    """|v_t| of the ball's contact point (the socket neither moves nor turns)."""
    d = samples.ball_position - samples.socket_position
    n = d / np.linalg.norm(d, axis=1, keepdims=True)
    v = samples.ball_velocity + np.cross(samples.ball_angular_velocity, radius * n)
    return np.linalg.norm(v - np.einsum("ij,ij->i", v, n)[:, None] * n, axis=1)


@pytest.mark.parametrize("v_reg, late_slip", [(0.0, 1e-12), (1e-3, 1e-3)])
def test_exact_law_sticks_where_the_regularised_law_creeps(v_reg, late_slip):
    """The ball pressed into a still wall, spinning: friction stops the slip, and then the exact law
    holds it at zero (the ball may still roll) while the regularised one leaves it creeping below v_reg."""
    scene, s = pressed_ball(v_reg, 1e-5, 200)
    late = s.t > 0.1
    assert np.all(s.penetration[late] > 0.0)
    slip = slip_on_a_still_wall(s, scene["joint.ball_radius"])
    assert slip[0] > 0.01 and np.max(slip[late]) < late_slip
    if v_reg > 0.0:
        assert np.max(slip[late]) > 1e-8                   # it creeps
    assert np.diff(s.energy).max() <= 1e-9 * s.energy[0]


@pytest.fixture(scope="module")
def permanent_contact():
    """The default scene's state after 30 s, in its permanent-contact phase (slip ~0.06 m/s,
    passing near zero hundreds of times a second)."""
    sim = Simulation(Scene.default())
    sim.step(30000)
    return sim.k, sim.y.copy()


def continue_from(state, n, **values):
    sim = Simulation(Scene.default().with_values(values))
    sim.step(1)                                           # the source's segment written
    sim.k, sim.y = state[0], state[1].copy()
    before = sim.method.counters.copy()
    s = sim.step(n)
    return sim, s, sim.method.counters - before


def test_exact_law_runs_the_permanent_contact_phase(permanent_contact):
    """From the 30 s state: the exact law sticks (events), keeps the friction inside its cone, and
    takes no more steps than the regularised law (its step is set by accuracy); v_reg = 1e-6, which
    made the default method stop as stiff before the stick band, runs, within 1 % of the regularised
    law's distance from the exact one."""
    _, reg, c_reg = continue_from(permanent_contact, 50)
    _, ex, c_ex = continue_from(permanent_contact, 50, **EXACT)
    assert c_ex[3] > 20                                  # stick, depart, slip events in 50 ms
    assert c_ex[0] <= 1.3 * c_reg[0]
    ft, fn = tangential_and_normal(ex)
    assert np.all(ft <= Scene.default()["joint.friction_coefficient"] * fn * (1 + 1e-9))
    assert np.max(np.abs(ex.ball_position - reg.ball_position)) < 1e-4
    _, sharp, c_sharp = continue_from(permanent_contact, 50, **{"joint.friction_regularization": 1e-6})
    sharp_off = np.max(np.abs(sharp.ball_position - ex.ball_position))
    assert sharp_off < 1e-7 and sharp_off < 0.01 * np.max(np.abs(reg.ball_position - ex.ball_position))
    assert c_sharp[0] <= 1.3 * c_reg[0]


def test_a_stick_does_not_outlive_a_jump_of_the_socket_velocity():
    """ARMA excitation: the prescribed socket is piecewise linear, its velocity jumps at every sample
    and with it the slip of a stuck contact. The mode is re-derived there: the stick law gains no more
    energy than the regularised law (a held stick kept the jumped slip: peak 1.1 J against 0.12 J)."""
    def peak(v_reg):
        sim = Simulation(Scene.default().with_values({"joint.friction_regularization": v_reg,
                                                      "excitation.source": "arma",
                                                      "joint.friction_coefficient": 1.0}))
        return sim.step(2000).energy.max()
    assert peak(0.0) < 1.5 * peak(1e-3)


@pytest.mark.parametrize("v_reg", [1e-3, 1e-4, 0.0])
def test_friction_never_gains_energy_at_a_reversal_through_the_band(v_reg):
    """Undamped ball on its link, sliding along a still wall and sampled every microsecond: at the
    reversal the link pulls harder than mu F_n, so the slip passes through the band into DEPART, whose
    force must not push the slip it meets (E rose by 2.2e-7 E0 per sample before the projection)."""
    scene = Scene.default().with_values({
        "joint.friction_regularization": v_reg, "excitation.source": "topic", "model.dimension": "planar",
        "excitation.direction": [1.0, 0.0, 0.0], "socket.angular_velocity": [0.0, 0.0, 0.0],
        "ball.inertia": 1e3, "ball.link_damping": 0.0, "joint.contact_damping": 0.0,
        "joint.friction_coefficient": 0.1, "ball.initial_velocity": [0.0, 0.05, 0.0],
        "ball.initial_position": [2e-4, 0.0, 0.0], "node.rate": 1e6})
    sim = Simulation(scene)
    sim.set_input([1.204e-3, 0.0, 0.0])
    s = sim.step(4000)
    assert np.all(s.penetration > 0.0)
    assert np.diff(s.energy).max() <= 1e-9 * s.energy[0]
    if v_reg < friction.STICK_SPEED:
        assert sim.method.events >= 2                     # it went through the band


def test_zero_clearance_with_the_stick_state_stays_finite():
    """joint.clearance 0: the ball starts at the socket centre, where there is no contact direction."""
    s = Simulation(Scene.default().with_values({"joint.clearance": 0.0, **EXACT})).step(20)
    assert np.all(np.isfinite(s.ball_position)) and np.all(np.isfinite(s.force))


def test_no_friction_events_without_friction():
    """mu = 0 (what joint.friction_variation's clip at 0 gives) in a contact with |v_t| < v_s: there
    is nothing to stick with, so no zero-length SLIP <-> DEPART events (there were 4 a step)."""
    scene = Scene.default().with_values({
        **EXACT, "excitation.source": "topic", "socket.angular_velocity": [0.0, 0.0, 0.0],
        "joint.friction_coefficient": 0.01})
    sim = Simulation(scene)
    sim.set_input([1.2e-3, 0.0, 0.0])
    sim.step(300)
    before = sim.method.counters.copy()
    sim.source.write_interval(sim.k, sim.dt, sim.data)
    sim.data[:, tc.D_MU] = 0.0
    sim.method.advance(sim.t, sim.y, sim.t + sim.dt, sim.data)
    assert (sim.method.counters - before)[3] == 0

"""The truss of N joints (issue 23), from physics checked independently: the linear chain's closed
forms (matrix exponential, the discrete chain's dispersion), energy, mirror symmetry, simultaneous
events, reduced against full models, per-joint random streams and scatter, the banded Jacobian."""
from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from spherical_joint_sim.core.parameters import ParameterError
from spherical_joint_sim.core.samples import Samples, csv_header
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.integrators import driver, explicit_rk, rosenbrock
from spherical_joint_sim.physics import layout as lt
from spherical_joint_sim.physics import linear
from spherical_joint_sim.physics import truss_cell as tc
from spherical_joint_sim.simulation import Simulation

from kernel_helpers import held_modes


@pytest.fixture(scope="module")
def base(default_params_file) -> Scene:
    return Scene.from_yaml(default_params_file)


def run(scene: Scene, n: int, method=None, y0=None) -> Samples:
    sim = Simulation(scene, method=method)
    if y0 is not None:
        sim.y[:] = y0
    return Samples.concatenate([sim.current_sample(), sim.step(n)])


LINEAR_FREE = {"model.friction": "none", "excitation.source": "none", "socket.mode": "dynamic"}


# ---- the linear chain: closed forms ------------------------------------------------------------------
def _state_of_dofs(sim: Simulation, chain: linear.Chain, x: np.ndarray, v: np.ndarray, axis: int) -> np.ndarray:
    """The simulator's state with the chain's DOFs (one direction, ``axis``) at x, v."""
    y = sim.model.initial_state() * 0.0
    for i, name in enumerate(chain.labels):
        body, k = name.split()
        lay = sim.model.layouts[int(k) - 1]
        r, vel = (lay.r2, lay.v2) if body == "ball" else (lay.r1, lay.v1)
        y[r.start + axis] = x[i]
        y[vel.start + axis] = v[i]
    return y


def _dofs_of(samples: Samples, chain: linear.Chain, axis: int) -> np.ndarray:
    """(n, dofs) the chain's DOFs from a run's samples."""
    cols = []
    for name in chain.labels:
        body, k = name.split()
        vec = samples.ball_position if body == "ball" else samples.socket_position
        cols.append(vec[:, int(k) - 1, axis])
    return np.column_stack(cols)


def test_a_chain_without_contact_follows_its_matrix_exponential(base):
    """N = 3, clearance 0.4 m (never reached): the simulated truss is the open linear chain (links only,
    with their dampers); its exact solution is expm of the state matrix of M, K, C."""
    scene = base.with_values({**LINEAR_FREE, "truss.cells": 3, "joint.clearance": 0.4,
                              "ball.initial_velocity": [0.3, -0.2, 0.1]})
    chain = linear.chain_matrices(scene, closed=False)
    sim = Simulation(scene)
    samples = Samples.concatenate([sim.current_sample(), sim.step(40)])
    n = len(chain.labels)
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(chain.M, chain.K), -np.linalg.solve(chain.M, chain.C)]])
    for axis, v0 in enumerate([0.3, -0.2, 0.1]):
        z0 = np.r_[np.zeros(n), [v0 if name.startswith("ball") else 0.0 for name in chain.labels]]
        exact = np.array([(scipy.linalg.expm(A * t) @ z0)[:n] for t in samples.t])
        got = _dofs_of(samples, chain, axis)
        assert np.max(np.abs(got - exact)) < 1e-9 * np.max(np.abs(exact)), axis


def _bonded_uniform(base: Scene, joints: int) -> Scene:
    """Every mass m and every spring K alike, no dampers: joints bonded (zero clearance, eq. 1 as printed,
    which pulls: the contact is the spring Kp in both directions)."""
    K, m = 2.0e4, 0.05
    return base.with_values({**LINEAR_FREE, "truss.cells": joints, "joint.clearance": 0.0,
                             "model.contact_law": "kelvin_voigt", "joint.contact_stiffness": K,
                             "joint.contact_damping": 0.0, "ball.mass": m, "socket.mass": m,
                             "ball.link_stiffness": K, "ball.link_damping": 0.0, "socket.link_stiffness": K,
                             "socket.link_damping": 0.0, "truss.link_stiffness": K, "truss.link_damping": 0.0})


def test_the_bonded_chain_has_the_discrete_chains_dispersion(base):
    """2N equal masses between 2N + 1 equal springs, fixed at both ends (the base and the ground):
    omega_j = 2 sqrt(K/m) sin(j pi / (2 (2N + 1))). ``modes`` gives them, and the simulated truss started
    in mode j oscillates as shape_j cos(omega_j t) (lowest and highest mode)."""
    joints = 3
    scene = _bonded_uniform(base, joints)
    chain = linear.chain_matrices(scene, closed=True)
    found = linear.modes(chain)
    dofs = 2 * joints
    closed_form = 2.0 * math.sqrt(2.0e4 / 0.05) * np.sin(np.arange(1, dofs + 1) * math.pi / (2 * (dofs + 1)))
    np.testing.assert_allclose([m.frequency for m in found], closed_form, rtol=1e-10)
    for j in (0, dofs - 1):
        shape = found[j].shape / np.max(np.abs(found[j].shape)) * 2e-4     # 0.2 mm at most
        sim = Simulation(scene)
        y0 = _state_of_dofs(sim, chain, shape, np.zeros(dofs), axis=0)
        y0 += _state_of_dofs(sim, chain, np.zeros(dofs), 1e-9 * np.ones(dofs), axis=1)  # off the centre line
        samples = run(scene, 30, y0=y0)
        expected = np.outer(np.cos(found[j].frequency * samples.t), shape)
        got = _dofs_of(samples, chain, 0)
        assert np.max(np.abs(got - expected)) < 1e-7 * 2e-4, j       # (37 rad of phase for the highest)


def test_modes_of_one_cell_are_the_papers_bounds(base):
    """Joints open, dynamic socket: the socket on K1 and the ball on Ks, sqrt(K1/m1) and sqrt(Ks/m) (the
    paper's bounds of Fig. 8 are sqrt(Ks/(m + m1)) and sqrt(Ks/m))."""
    scene = base.with_values({"socket.mode": "dynamic"})
    found = linear.modes(linear.chain_matrices(scene, closed=False))
    np.testing.assert_allclose(sorted(m.frequency for m in found),
                               [math.sqrt(1e4 / 0.1), math.sqrt(1e4 / 0.05)], rtol=1e-12)


# ---- energy -------------------------------------------------------------------------------------------
def test_a_passive_truss_never_gains_energy(base):
    """Dissipative laws (clamped contact, Coulomb friction, link dampers), no excitation: the energy of
    the truss only falls, through many contacts of every joint."""
    scene = base.with_values({"truss.cells": 4, "excitation.source": "none", "socket.mode": "dynamic",
                              "socket.angular_velocity": [0.0, 0.0, 0.0],     # (a turning socket drives)
                              "ball.initial_velocity": [0.4, 0.2, -0.3], "ball.initial_angular_velocity": [0, 0, 30]})
    samples = run(scene, 100)
    assert (np.diff(samples.penetration, axis=0) != 0).any()
    contacts = ((samples.penetration[1:] >= 0) & (samples.penetration[:-1] < 0)).sum(axis=0)
    assert (contacts > 0).all(), contacts
    gain = np.diff(samples.energy)
    assert gain.max() <= 1e-12 * samples.energy[0], gain.max()


def test_a_conservative_truss_keeps_its_energy_through_contacts(base):
    """N = 10, no dampers, Cp = 0, no friction, eq. 1 as printed (a spring while lambda >= 0: conservative):
    energy kept to 1e-6 relative over 1 s (issue 23's target), through thousands of located contacts."""
    scene = base.with_values({"truss.cells": 10, "model.friction": "none", "model.contact_law": "kelvin_voigt",
                              "joint.contact_damping": 0.0, "ball.link_damping": 0.0, "socket.link_damping": 0.0,
                              "truss.link_damping": 0.0, "excitation.source": "none", "socket.mode": "dynamic",
                              "ball.initial_velocity": [0.3, 0.1, -0.2]})
    sim = Simulation(scene)
    samples = Samples.concatenate([sim.current_sample(), sim.step(1000)])
    assert sim.method.events > 1000
    drift = np.max(np.abs(samples.energy - samples.energy[0])) / samples.energy[0]
    assert drift < 1e-6, drift


# ---- symmetry, simultaneous events ------------------------------------------------------------------------
def test_a_mirrored_truss_runs_mirrored(base):
    """Mirror x -> -x: positions and forces (polar) flip their x; spins and torques (axial) flip y and z.
    The socket's spin (0, 0, 50) becomes (0, 0, -50), the excitation direction (-0.8, 0, 0.6)."""
    scene = base.with_values({"truss.cells": 3, "ball.initial_velocity": [0.05, 0.1, -0.02],
                              "ball.initial_angular_velocity": [1.0, -2.0, 3.0]})
    mirrored = scene.with_values({"excitation.direction": [-0.8, 0.0, 0.6], "socket.angular_velocity": [0.0, 0.0, -50.0],
                                  "ball.initial_velocity": [-0.05, 0.1, -0.02],
                                  "ball.initial_angular_velocity": [1.0, 2.0, -3.0]})
    a, b = run(scene, 20), run(mirrored, 20)
    polar, axial = np.array([-1.0, 1.0, 1.0]), np.array([1.0, -1.0, -1.0])
    for name, flip in (("ball_position", polar), ("socket_position", polar), ("force", polar),
                       ("ball_angular_velocity", axial), ("torque", axial)):
        x, y = getattr(a, name), getattr(b, name) * flip
        assert np.max(np.abs(x - y)) <= 1e-9 * np.max(np.abs(x)), name


def _twin_cells(scene: Scene) -> Simulation:
    """Two copies of the cell in one state vector, each joint's socket on the excitation and its ball on
    the ground (a layout table the chain does not make, which the kernels take as it is): their contact
    events fall at the same instants."""
    sim = Simulation(scene.with_values({"truss.cells": 2}))
    sim.model.L[:, lt.L_BASE] = -1
    sim.model.L[:, lt.L_ANCHOR] = -1
    sim.model.P[1] = sim.model.P[0]
    sim.data[1] = sim.data[0]
    return sim


@pytest.mark.parametrize("method", ["dop853", "rodas4"])
def test_simultaneous_events_of_two_joints(base, method):
    """Two identical joints switch at the same instants: each is located and handled (the second as a
    zero-length event), and each joint's run is the cell's."""
    scene = base.with_values({"socket.mode": "dynamic", "solver.method": method, "solver.rtol": 1e-8,
                              "excitation.frequency": 320.0})     # near sqrt(K1/m1): the socket hits the ball
    cell = run(scene, 30)
    sim = _twin_cells(scene)
    twins = Samples.concatenate([sim.current_sample(), sim.step(30)])
    cell_sim = Simulation(scene)
    cell_sim.step(30)
    assert sim.method.events == 2 * cell_sim.method.events > 10
    for k in range(2):
        np.testing.assert_allclose(twins.ball_position[:, k], cell.ball_position, rtol=0, atol=1e-9 * 1e-3)


# ---- reduced and full models, methods ---------------------------------------------------------------------
@pytest.mark.parametrize("changes", [
    {"model.dimension": "planar", "excitation.direction": [0.8, 0.6, 0.0]},
    {"model.friction": "none", "ball.initial_angular_velocity": [1.0, 2.0, 3.0]},
    {"model.friction": "none", "socket.mode": "dynamic", "excitation.amplitude": 4e-3},
], ids=["planar", "frictionless", "frictionless, dynamic socket"])
def test_a_reduced_truss_equals_the_full_one(base, changes):
    """As the cell's tests: fixed steps (paper_euler), so that the models, not the step-size control,
    are compared; the reduced truss carries fewer states and gives the full truss's numbers."""
    scene = base.with_values({"truss.cells": 3, "solver.method": "paper_euler", "solver.time_step": 1e-6,
                              **changes})
    reduced = Simulation(scene)
    full = Simulation(scene, reduce=False)
    assert reduced.model.n_states < full.model.n_states
    a = Samples.concatenate([reduced.current_sample(), reduced.step(20)])
    b = Samples.concatenate([full.current_sample(), full.step(20)])
    assert (a.penetration >= 0).sum() > 5
    for field in ("ball_position", "socket_position", "force", "torque", "energy"):
        x, y = getattr(a, field), getattr(b, field)
        assert np.max(np.abs(x - y)) <= 1e-12 * max(1.0, np.abs(y).max()), field


@pytest.mark.parametrize("method, changes", [("rodas4", {"solver.rtol": 1e-8}), ("dopri5", {"solver.rtol": 1e-9}),
                                             ("paper_euler", {"solver.time_step": 2e-7})])
def test_every_method_runs_a_truss(base, method, changes):
    """Against dop853 at a tight tolerance over 10 ms: rodas4 (banded Jacobian), dopri5, paper_euler."""
    scene = base.with_values({"truss.cells": 3, "socket.mode": "dynamic", "excitation.amplitude": 3e-3})
    ref = run(scene.with_values({"solver.rtol": 1e-11, "solver.atol": 1e-14}), 10)
    got = run(scene.with_values({"solver.method": method, **changes}), 10)
    bound = 2e-3 if method == "paper_euler" else 1e-5
    assert np.max(np.abs(got.ball_position - ref.ball_position)) / 1e-3 < bound


# ---- kernels: the banded Jacobian, the error norm ----------------------------------------------------------
def test_the_banded_jacobian_is_the_dense_one(base):
    scene = base.with_values({"truss.cells": 5, "socket.mode": "dynamic"})
    sim = Simulation(scene)
    sim.step(5)
    m, y, n = sim.model, sim.y.copy(), sim.model.n_states
    modes = held_modes(m, -1.0, 1.0)
    for k in range(m.joints):                           # the joints' own modes at this state
        modes[k, 0], modes[k, 1] = tc.gap(sim.t, y, m.P[k], m.L[k], sim.data[k]) >= 0 and 1.0 or -1.0, 1.0
    f0 = m.rhs(sim.t, y, sim.data)
    dense, ft1 = np.zeros((n, n)), np.zeros(n)
    rosenbrock.jacobian(sim.t, y, f0, m.P, m.L, sim.data, modes, dense, ft1, np.zeros(n), np.zeros(n))
    kl, ku = rosenbrock.bandwidths(m.L, m.layout.nd)
    band, ft2 = np.zeros((kl + ku + 1, n)), np.zeros(n)
    evals = rosenbrock.band_jacobian(sim.t, y, f0, m.P, m.L, sim.data, modes, band, ku, ft2, np.zeros(n), np.zeros(n))
    assert evals <= 3 * max(m.L[:, lt.L_SIZE]) + 1 < n + 1
    unpacked = np.zeros((n, n))
    for c in range(n):
        for i in range(max(0, c - ku), min(n, c + kl + 1)):
            unpacked[i, c] = band[ku + i - c, c]
    np.testing.assert_array_equal(unpacked, dense)        # same differences, same quotients
    assert np.all(dense[np.abs(np.subtract.outer(np.arange(n), np.arange(n))) > max(kl, ku)] == 0.0)


def test_the_band_lu_solves_like_numpy():
    rng = np.random.default_rng(1)
    n, kl, ku = 40, 5, 7
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - kl), min(n, i + ku + 1)):
            A[i, j] = rng.normal()
    A += np.diag(rng.uniform(0.1, 0.5, n))               # pivoting needed (weak diagonal)
    AB = np.zeros((2 * kl + ku + 1, n))
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            AB[kl + ku + i - j, j] = A[i, j]
    piv = np.zeros(n, dtype=np.int64)
    assert rosenbrock.band_lu_factor(AB, kl, ku, piv)
    b = rng.normal(size=n)
    x = b.copy()
    rosenbrock.band_lu_solve(AB, kl, ku, piv, x)
    np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)


def test_one_joints_error_is_not_diluted_by_the_others(base):
    """The error norm is the largest joint's scaled RMS: an error in one joint of ten reads as it would
    in that joint alone, not sqrt(10) smaller."""
    m = Simulation(base.with_values({"truss.cells": 10})).model
    y = np.zeros(m.n_states)
    v = np.zeros(m.n_states)
    lay = m.layouts[6]
    v[lay.r2.start] = 3e-9
    whole = explicit_rk._scaled_rms(v, y, y, 1e-9, 1e-12, m.L)
    alone = math.sqrt((3e-9 / 1e-12) ** 2 / lay.size)
    assert whole == pytest.approx(alone, rel=1e-14)


# ---- scene: per-joint values, scatter, streams, bad input ---------------------------------------------------
def test_scatter_is_reproducible_and_has_its_spread(base):
    a = base.with_values({"truss.cells": 400, "truss.scatter.clearance": 0.2, "truss.scatter.seed": 3})
    b = base.with_values({"truss.cells": 400, "truss.scatter.clearance": 0.2, "truss.scatter.seed": 3,
                          "truss.scatter.contact_stiffness": 0.5})
    c = base.with_values({"truss.cells": 400, "truss.scatter.clearance": 0.2, "truss.scatter.seed": 4})
    np.testing.assert_array_equal(a.per_joint("clearance"), b.per_joint("clearance"))   # one stream per quantity
    assert not np.array_equal(a.per_joint("clearance"), c.per_joint("clearance"))
    logs = np.log(a.per_joint("clearance") / 1e-3)
    assert np.std(logs) == pytest.approx(0.2, rel=0.1)
    assert np.mean(a.per_joint("clearance")) == pytest.approx(1e-3, rel=0.05)            # mean 1
    np.testing.assert_array_equal(base.with_values({"truss.cells": 400}).per_joint("clearance"), 1e-3)


def test_per_joint_lists_and_a_one_joint_truss(base):
    """A list of one value per joint sets each joint's constants; ``truss.cells: 1`` with lists equal to
    the cell's values is the cell, sample for sample."""
    listed = base.with_values({"truss.cells": 3, "truss.joints.clearance": [1e-3, 5e-4, 2e-3],
                               "truss.joints.friction_coefficient": [0.1, 0.0, 0.3]})
    m = Simulation(listed).model
    np.testing.assert_array_equal(m.P[:, lt.P_DELTA], [1e-3, 5e-4, 2e-3])
    np.testing.assert_array_equal(m.P[:, lt.P_MU], [0.1, 0.0, 0.3])
    one = base.with_values({"truss.cells": 1, "truss.joints.clearance": [1e-3],
                            "truss.joints.contact_stiffness": [5e5]})
    a, b = run(base, 50), run(one, 50)
    np.testing.assert_array_equal(a.ball_position, b.ball_position)
    np.testing.assert_array_equal(a.force, b.force)


def test_each_joint_draws_its_own_friction_and_joint_one_the_cells(base):
    scene = base.with_values({"joint.friction_variation": 0.05})
    truss = Simulation(scene.with_values({"truss.cells": 3}))
    cell = Simulation(scene)
    mus = []
    for _ in range(5):
        truss.step(1)
        cell.step(1)
        mus.append((truss.data[:, tc.D_MU].copy(), cell.data[0, tc.D_MU]))
    assert all(m[0][0] == m[1] for m in mus)                      # joint 1's stream is the cell's
    assert len({round(m[0][1], 12) for m in mus}) == 5 and not np.allclose([m[0][1] for m in mus], [m[0][2] for m in mus])


@pytest.mark.parametrize("changes, words", [
    ({"truss.joints.clearance": [1e-3, 1e-3]}, ["truss.joints.clearance", "2 values", "truss.cells = 3"]),
    ({"truss.cells": 0}, ["truss.cells", "out of range"]),
    ({"truss.scatter.clearance": -0.1}, ["truss.scatter.clearance", "out of range"]),
    ({"truss.joints.contact_stiffness": [1e5, -1.0, 1e5]}, ["truss.joints.contact_stiffness", "out of range"]),
])
def test_bad_truss_values_are_refused_with_their_name(base, changes, words):
    with pytest.raises(ParameterError) as err:
        base.with_values({"truss.cells": 3, **changes})
    for w in words:
        assert w in str(err.value), str(err.value)


def test_a_truss_csv_has_every_joints_columns(base, tmp_path):
    from spherical_joint_sim.cli import main
    out = tmp_path / "t.csv"
    params = tmp_path / "p.yaml"
    params.write_text(base.with_values({"truss.cells": 3}).to_yaml())
    assert main(["simulate", "--params", str(params), "--duration", "0.005", "--out", str(out)]) == 0
    lines = out.read_text().splitlines()
    assert lines[0] == csv_header(3) and lines[0].split(",")[:2] == ["t", "j1_ball_x"]
    assert lines[0].split(",")[25] == "j3_ball_x" and len(lines[0].split(",")) == 37
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    samples = run(base.with_values({"truss.cells": 3}), 5)
    np.testing.assert_array_equal(rows, samples.csv_rows())
    assert csv_header(1) == "t,ball_x,ball_y,ball_z,socket_x,socket_y,socket_z,fx,fy,fz,tx,ty,tz"

"""Integration methods: tableau identities, the mode-held field, observed order, events, fast path."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from spherical_joint_sim.integrators import METHODS, IntegrationError, driver, switched
from spherical_joint_sim.integrators.base import C_JAC
from spherical_joint_sim.integrators.tableaus import DOP853, DOPRI5, RODAS4
from kernel_helpers import kernel_model, new_counters
from spherical_joint_sim.physics import truss_cell as tc
from spherical_joint_sim.core.scene import Scene
from spherical_joint_sim.simulation import Simulation

ADAPTIVE = ["dop853", "dopri5", "rodas4"]


@pytest.fixture(scope="module")
def base(default_params_file) -> Scene:
    return Scene.from_yaml(default_params_file)


def planar(scene: Scene, **extra) -> Scene:
    """A frictionless planar prescribed-socket variant of a scene (the peers' scene)."""
    return scene.with_values({"model.dimension": "planar", "model.friction": "none",
                              "excitation.direction": [1.0, 0.0, 0.0],
                              "socket.angular_velocity": [0.0, 0.0, 0.0], **extra})


# ---- tableaus ---------------------------------------------------------------------------------
@pytest.mark.parametrize("tab", [DOP853, DOPRI5], ids=["DOP853", "DOPRI5"])
def test_explicit_tableau_identities(tab):
    B, C = tab.B, tab.C
    A = np.zeros((len(C), len(C)))
    A[:, :tab.A.shape[1]] = tab.A
    np.testing.assert_allclose(A.sum(axis=1), C, atol=1e-14)          # row sums = nodes
    assert np.allclose(np.triu(A), 0.0)                               # explicit
    for k in range(tab.order):                                        # quadrature conditions
        assert math.isclose(B @ C[:len(B)] ** k, 1.0 / (k + 1), rel_tol=1e-12, abs_tol=1e-14), k
    # order-3 tree: b . A c = 1/6
    assert math.isclose(B @ (A[:len(B), :len(B)] @ C[:len(B)]), 1.0 / 6.0, rel_tol=1e-12)
    assert math.isclose(B @ (C[:len(B)] * (A[:len(B), :len(B)] @ C[:len(B)])), 1.0 / 8.0, rel_tol=1e-12)


def test_error_estimators_vanish_on_constants():
    assert abs(DOP853.E3.sum()) < 1e-14 and abs(DOP853.E5.sum()) < 1e-14
    assert abs(DOPRI5.E.sum()) < 1e-14


def test_rodas4_is_stiffly_accurate():
    np.testing.assert_array_equal(RODAS4.B[:4], RODAS4.A[5, :4])
    assert RODAS4.A[5, 4] == 1.0 and RODAS4.B[4] == 1.0 and RODAS4.B[5] == 1.0
    np.testing.assert_array_equal(RODAS4.E, [0, 0, 0, 0, 0, 1])
    # back from the transformed form: Gamma^-1 = I / gamma - G, alpha = A Gamma, b = m Gamma
    gamma = np.linalg.inv(np.eye(6) / RODAS4.gamma - RODAS4.G)
    alpha = RODAS4.A @ gamma
    np.testing.assert_allclose(alpha.sum(axis=1)[:5], RODAS4.C[:5], atol=1e-9)   # nodes
    b = RODAS4.B @ gamma
    assert b.sum() == pytest.approx(1.0, abs=1e-9)                                 # order 1
    full = alpha + gamma                                                             # alpha + Gamma
    assert b @ full.sum(axis=1) == pytest.approx(0.5, abs=1e-9)                      # order 2
    np.testing.assert_allclose(gamma.sum(axis=1)[:4], RODAS4.D[:4], atol=1e-9)   # d_i = sum_j gamma_ij


def test_registry_names(base):
    for name in ADAPTIVE + ["paper_euler"]:
        assert name in METHODS
        Simulation(base.with_values({"solver.method": name}))


# ---- the mode-held field equals the physics kernel in its own mode -------------------------------
@pytest.mark.parametrize("changes", [
    {},
    {"model.contact_law": "kelvin_voigt"},
    {"model.contact_law": "hunt_crossley", "joint.contact_exponent": 1.5, "joint.hunt_crossley_damping": 0.3},
    {"model.friction": "paper", "ball.initial_angular_velocity": [1.0, 2.0, 3.0]},
    {"model.friction": "none"},
    {"socket.mode": "dynamic"},
    {"model.dimension": "planar", "excitation.direction": [1.0, 0.0, 0.0]},
], ids=["clamped-coulomb", "kv", "hunt-crossley", "paper", "frictionless", "dynamic", "planar"])
def test_rhs_mode_matches_truss_cell(base, changes):
    model, data = kernel_model(base.with_values(changes))
    rng = np.random.default_rng(3)
    out_a = np.empty(model.n_states)
    out_b = np.empty(model.n_states)
    nd = model.layout.nd
    hits = 0
    for _ in range(300):
        y = model.initial_state()
        y[:nd] = rng.uniform(-1.2e-3, 1.2e-3, nd)
        y[nd:2 * nd] = rng.uniform(-1.0, 1.0, nd)
        if model.layout.dynamic:
            y[2 * nd:4 * nd] = rng.uniform(-1e-3, 1e-3, 2 * nd)
        if model.layout.rotation:
            y[model.layout.w2] = rng.uniform(-5, 5, model.layout.nr)
        t = rng.uniform(0, 0.01)
        tc.rhs(t, y, model.p, data, out_a)
        sl, sp = switched.signs_of(t, y, model.p, data)
        switched.rhs_mode(t, y, model.p, data, sl, sp, out_b)
        np.testing.assert_allclose(out_b, out_a, rtol=1e-12, atol=1e-9)
        hits += sl > 0
    assert 30 < hits < 270, hits      # both modes were exercised



def _rows(W):
    """The driver's named work rows: stages K, ytmp, ynew, fnew, h|lambda|, dense output F."""
    d = driver
    return (W[d.ROW_K:d.ROW_K + d.N_STAGES], W[d.ROW_YTMP], W[d.ROW_YNEW], W[d.ROW_FNEW],
            W[d.ROW_HLAM, 0:1], W[d.ROW_DENSE:d.ROW_DENSE + d.N_DENSE])


# ---- observed order on a smooth scene (no contact) --------------------------------------------
def _smooth_scene(base):
    """Dynamic socket on a harmonically moving base, clearance never reached: linear, non-autonomous."""
    return base.with_values({"socket.mode": "dynamic", "joint.clearance": 0.5, "excitation.amplitude": 1e-3,
                             "ball.initial_velocity": [0.2, -0.1, 0.05]})


def _fixed_steps(scheme, model, data, y0, n_steps, T, held=None):
    """y(T) after n fixed steps of a scheme's kernel (the mode of y0, or ``held`` = (s_lam, s_phi))."""
    st, W, piv, gs = driver.work_arrays(model.n_states)
    cnt = new_counters()
    y = y0.copy()
    h = T / n_steps
    sl, sp = held if held else switched.signs_of(0.0, y, model.p, data)
    f0 = np.empty_like(y)
    for k in range(n_steps):
        switched.rhs_mode(k * h, y, model.p, data, sl, sp, f0)
        cnt[C_JAC] = 0
        driver.ENTRY[scheme][2](k * h, y, f0, h, model.p, data, sl, sp, 1e-6, 1e-9, W, piv, cnt)
        y[:] = W[driver.ROW_YNEW]
    return y


SCHEMES = [(driver.DOP853, 8, (5, 10), (4, 8)), (driver.DOPRI5, 5, (20, 40), (32, 64)),
           (driver.RODAS4, 4, (40, 80), (16, 32))]


@pytest.mark.parametrize("scheme,order,free_steps,contact_steps", SCHEMES, ids=["dop853", "dopri5", "rodas4"])
def test_observed_order(base, scheme, order, free_steps, contact_steps):
    """No contact: the smooth linear non-autonomous cell (order >= nominal; DOPRI5 is superconvergent
    there). Inside contact with friction (mode held, nonlinear): the nominal order."""
    model, data = kernel_model(_smooth_scene(base))
    y0 = model.initial_state()
    T = 0.01
    ref = solve_ivp(model.rhs, (0, T), y0, method="DOP853", rtol=1e-13, atol=1e-17, args=(data,)).y[:6, -1]
    e1, e2 = (np.max(np.abs(_fixed_steps(scheme, model, data, y0, n, T)[:6] - ref)) for n in free_steps)
    assert math.log2(e1 / e2) > order - 0.3, (e1, e2)

    model, data = kernel_model(base.with_values({"excitation.source": "none"}))
    y0 = model.initial_state()
    y0[:6] = [1.2e-3, 2e-4, 0.0, -0.3, 0.2, 0.0]
    y0[6:9] = [1.0, -2.0, 3.0]
    T = 1e-3

    def held(t, y):
        out = np.empty_like(y)
        switched.rhs_mode(t, y, model.p, data, 1.0, 1.0, out)
        return out

    ref = solve_ivp(held, (0, T), y0, method="DOP853", rtol=3e-14, atol=1e-18).y[:6, -1]
    e1, e2 = (np.max(np.abs(_fixed_steps(scheme, model, data, y0, n, T, (1.0, 1.0))[:6] - ref))
              for n in contact_steps)
    assert math.log2(e1 / e2) == pytest.approx(order, abs=0.5), (e1, e2)


def test_paper_euler_first_order(base):
    scene = _smooth_scene(base).with_values({"solver.method": "paper_euler", "node.rate": 1000.0})
    model, data = kernel_model(scene)
    ref = solve_ivp(model.rhs, (0, 0.01), model.initial_state(), method="DOP853", rtol=1e-13, atol=1e-17,
                    args=(data,)).y[:6, -1]
    errs = []
    for h in (1e-6, 5e-7):
        sim = Simulation(scene.with_values({"solver.time_step": h}))
        sim.step(10)
        errs.append(np.max(np.abs(sim.y[:6] - ref)))
    assert math.log2(errs[0] / errs[1]) == pytest.approx(1.0, abs=0.15)


def test_dense_output_endpoints(base):
    """DOP853's continuous extension reproduces both ends of its step."""
    from spherical_joint_sim.integrators.explicit_rk import dop853_dense, dop853_dense_prepare, dop853_step
    model, data = kernel_model(base)
    y = model.initial_state()
    y[0], y[3] = 1.1e-3, 0.4
    st, W, piv, gs = driver.work_arrays(model.n_states)
    K, ytmp, ynew, fnew, hlam, F = _rows(W)
    f0 = np.empty_like(y)
    switched.rhs_mode(0.0, y, model.p, data, 1.0, 1.0, f0)
    dop853_step(0.0, y, f0, 1e-4, model.p, data, 1.0, 1.0, 1e-8, 1e-11, K, ytmp, ynew, fnew, hlam)
    dop853_dense_prepare(0.0, y, 1e-4, model.p, data, 1.0, 1.0, K, ytmp, ynew, F)
    out = np.empty_like(y)
    dop853_dense(1.0, y, F, out, y.size)
    np.testing.assert_allclose(out, ynew, rtol=1e-13, atol=1e-16)
    dop853_dense(0.0, y, F, out, y.size)
    np.testing.assert_array_equal(out, y)


@pytest.mark.parametrize("law", ["kelvin_voigt", "kelvin_voigt_clamped", "hunt_crossley"])
def test_rates_start_with_the_switching_functions(base, law):
    """locate takes the end values of its sampling from rates(): they must be switching()'s, also at
    the socket centre (U = 0) with zero clearance."""
    scene = base.with_values({"model.contact_law": law, "joint.hunt_crossley_damping": 0.4,
                              "joint.clearance": 0.0})
    model, data = kernel_model(scene)
    rng = np.random.default_rng(5)
    f = np.empty(model.n_states)
    for k in range(20):
        y = model.initial_state()
        if k:
            y[:6] = rng.normal(size=6) * [1e-3, 1e-3, 1e-3, 0.3, 0.3, 0.3]
        t = 0.0 if k == 0 else float(rng.uniform(0, 0.01))   # k = 0: ball and socket at the centre
        switched.rhs_mode(t, y, model.p, data, 1.0, 1.0, f)
        assert switched.rates(t, y, f, model.p, data)[:3] == pytest.approx(
            switched.switching(t, y, model.p, data), rel=1e-12, abs=1e-300)   # fused multiply-adds may differ


def test_dop853_written_out_equals_the_tableau_loop(base):
    """The stage-by-stage DOP853 step and its dense output equal the generic tableau evaluation."""
    from spherical_joint_sim.integrators import explicit_rk as rk
    model, data = kernel_model(base)
    y = model.initial_state()
    y[0], y[1], y[3], y[4] = 1.05e-3, 2e-4, 0.4, -0.3          # in contact, friction active
    p, h, n = model.p, 1e-4, y.size
    f0 = np.empty(n)
    switched.rhs_mode(0.0, y, p, data, 1.0, 1.0, f0)
    st, W, piv, gs = driver.work_arrays(n)
    Kw, ytmp, ynew_w, fnew, hlam, Fw = _rows(W)
    err = rk.dop853_step(0.0, y, f0, h, p, data, 1.0, 1.0, 1e-9, 1e-12, Kw, ytmp, ynew_w, fnew, hlam)
    rk.dop853_dense_prepare(0.0, y, h, p, data, 1.0, 1.0, Kw, ytmp, ynew_w, Fw)
    # generic: every tableau entry, numpy
    K = np.zeros((16, n))
    K[0] = f0
    for s in range(1, 12):
        switched.rhs_mode(DOP853.C[s] * h, y + h * DOP853.A[s, :s] @ K[:s], p, data, 1.0, 1.0, K[s])
    ynew = y + h * DOP853.B @ K[:12]
    switched.rhs_mode(h, ynew, p, data, 1.0, 1.0, K[12])
    for s in range(3):
        switched.rhs_mode(DOP853.C_EXTRA[s] * h, y + h * DOP853.A_EXTRA[s, :13 + s] @ K[:13 + s], p, data,
                          1.0, 1.0, K[13 + s])
    scale = 1e-12 + 1e-9 * np.maximum(np.abs(y), np.abs(ynew))
    e5 = np.sum((DOP853.E5 @ K[:13] / scale) ** 2)
    e3 = np.sum((DOP853.E3 @ K[:13] / scale) ** 2)
    np.testing.assert_allclose(ynew_w, ynew, rtol=1e-14, atol=1e-18)
    np.testing.assert_allclose(Kw, K, rtol=1e-12, atol=1e-12 * np.abs(K).max())
    # the estimates are sums that cancel to ~1e-9 of their terms: rounding shows at ~1e-9 relative
    assert err == pytest.approx(h * e5 / math.sqrt((e5 + 0.01 * e3) * n), rel=1e-6)
    dy = ynew - y
    F = np.vstack([dy, h * K[0] - dy, 2 * dy - h * (K[12] + K[0]), h * DOP853.D @ K])
    np.testing.assert_allclose(Fw, F, rtol=1e-10, atol=1e-12 * np.abs(F).max())


# ---- accuracy against a reference, events ------------------------------------------------------
def _reference(scene, n):
    model, data = kernel_model(scene)
    ts = np.arange(1, n + 1) / scene["node.rate"]
    sol = solve_ivp(model.rhs, (0, ts[-1]), model.initial_state(), method="DOP853", rtol=1e-13,
                    atol=1e-17, t_eval=ts, max_step=2e-5, args=(data,))
    return sol.y.T


@pytest.mark.parametrize("method", ADAPTIVE)
def test_accuracy_follows_tolerance(base, method):
    n = 20
    ref = _reference(base, n)
    errs = []
    for rtol in (1e-6, 1e-9):
        sim = Simulation(base.with_values({"solver.method": method, "solver.rtol": rtol, "solver.atol": rtol * 1e-3}))
        Y = sim.step(n).ball_position
        errs.append(np.max(np.abs(Y - ref[:, :3])) / base["joint.clearance"])
    assert errs[1] < 1e-6 and errs[1] < errs[0] / 30, errs


def test_fast_path_matches_interval_loop(base):
    """Blocks (advance_many, what simulate uses) and one interval at a time (the node) agree bit for bit."""
    scene = base.with_values({"solver.method": "dop853"})
    block = Simulation(scene).step(40)
    one = Simulation(scene)
    single = np.array([one.step(1).ball_position[0] for _ in range(40)])
    np.testing.assert_array_equal(block.ball_position, single)
    loop = Simulation(scene)
    for k in range(40):
        loop.method.advance(k * loop.dt, loop.y, (k + 1) * loop.dt, loop.data)
    np.testing.assert_array_equal(loop.y[:3], block.ball_position[-1])


@pytest.mark.parametrize("method", ADAPTIVE)
def test_grazing_contact_inside_one_step_is_found(base, method):
    """Amplitude a hair above the clearance, the ball at rest: each contact lasts ~1e-5 s while the
    free steps grow to the output interval. Every one must be seen (onset + separation events)."""
    eps = 1e-4
    scene = planar(base, **{"joint.clearance": 1e-3, "excitation.amplitude": 1e-3 * (1 + eps),
                            "solver.method": method, "solver.rtol": 1e-8, "solver.atol": 1e-12,
                            "ball.link_damping": 0.0})
    sim = Simulation(scene)
    samples = sim.step(40)
    w = scene["excitation.frequency"]
    n_contacts = int(0.04 * w / math.pi + 0.5)           # one per half period (|sin| peaks)
    assert sim.method.events >= 2 * n_contacts - 1
    assert np.any(np.abs(samples.ball_velocity[:, 0]) > 0)  # the grazes pushed the ball
    duration = 2 * math.sqrt(2 * eps) / w
    assert duration < 1e-4                              # shorter than the steps it hides in


def test_adaptive_reduces_a_huge_first_step(base):
    sim = Simulation(base.with_values({"solver.method": "dop853", "solver.time_step": 0.5}))
    sim.step(10)
    assert sim.method.rejected > 0 and np.all(np.isfinite(sim.y))


def test_stiff_scene_explicit_stops_with_advice(base):
    """Kp 1e13, Cp 1e9: an explicit method would crawl (39 M steps for 20 ms); it stops and names rodas4."""
    scene = base.with_values({"solver.method": "dop853", "joint.contact_stiffness": 1e13,
                              "joint.contact_damping": 1e9})
    sim = Simulation(scene)
    with pytest.raises(IntegrationError, match=r"solver.rtol.*stiff.*rodas4"):
        sim.step(20)
    assert sim.method.steps < 200_000


# ---- ownership: the scene lives in the Simulation alone -----------------------------------------
def test_the_registry_is_the_one_list_of_methods(base):
    """``METHODS`` is the only list of method names: the parameter table keeps no copy (it used to,
    held equal to the registry by a test), and a run naming another method stops with one line
    that names the parameter and the registry's methods."""
    from spherical_joint_sim.core.parameters import PARAMETERS, ParameterError
    assert PARAMETERS["solver.method"].choices == ()
    assert list(METHODS) == ["dop853", "dopri5", "rodas4", "paper_euler"]
    with pytest.raises(ParameterError, match="solver.method = 'rk45' is not allowed: one of 'dop853', "
                                             "'dopri5', 'rodas4', 'paper_euler'"):
        Simulation(base.with_values({"solver.method": "rk45"}))


def test_runtime_update_reaches_model_and_data_and_survives_reset(base):
    """Simulation owns the scene; the model keeps only its compiled constants and the method its
    options, so an update cannot leave a stale copy behind (it used to in the method)."""
    sim = Simulation(base)
    sim.step(3)
    sim.update({"joint.clearance": 5e-4, "joint.friction_coefficient": 0.2})
    assert not hasattr(sim.model, "scene") and not hasattr(sim.method, "scene")
    assert sim.model.p[tc.P_DELTA] == 5e-4 and sim.data[tc.D_MU] == 0.2
    fresh = Simulation(base.with_values({"joint.clearance": 5e-4, "joint.friction_coefficient": 0.2}))
    sim.reset()
    np.testing.assert_array_equal(sim.model.p, fresh.model.p)
    np.testing.assert_array_equal(sim.data, fresh.data)
    assert sim.method.options == fresh.method.options
    np.testing.assert_array_equal(sim.step(5).force, fresh.step(5).force)


def test_tableau_literals_are_scipys():
    """The DOP853/DOPRI5 literals (kept so that start-up needs no scipy.integrate) equal SciPy's arrays."""
    from scipy.integrate import RK45
    from scipy.integrate._ivp import dop853_coefficients as d8
    from spherical_joint_sim.integrators import tableau_data as t
    for ours, scipys in [(t.DOP853_A, d8.A), (t.DOP853_B, d8.B), (t.DOP853_C, d8.C), (t.DOP853_E3, d8.E3),
                         (t.DOP853_E5, d8.E5), (t.DOP853_D, d8.D), (t.DOPRI5_A, RK45.A), (t.DOPRI5_B, RK45.B),
                         (t.DOPRI5_C, RK45.C), (t.DOPRI5_E, RK45.E), (t.DOPRI5_P, RK45.P)]:
        np.testing.assert_array_equal(ours, np.asarray(scipys, dtype=float))


def test_rodas4_costs_the_same_late_in_a_run():
    """The same motion 100 s later (a whole number of excitation periods, so the excitation's phase
    is the same) takes RODAS4 about as many steps: its df/dt difference does not grow with |t|
    (it was 1.5e-8 |t| wide, and at t = 100 s the method took ~20x the steps)."""
    scene = Scene.default().with_values({"solver.method": "rodas4", "solver.rtol": 1e-7})
    w = scene["excitation.frequency"]
    steps = []
    for t0 in (0.0, 2.0 * math.pi / w * round(100.0 * w / (2.0 * math.pi))):
        sim = Simulation(scene)
        y = sim.y.copy()
        sim.method.advance(t0, y, t0 + 0.02, sim.data)
        steps.append(sim.method.steps)
    assert steps[1] < 1.3 * steps[0], steps

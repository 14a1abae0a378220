"""Modal identification (eq. 27-29) on an exactly discretised linear 2-DOF spring-mass-damper."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from spherical_joint_sim.analysis.identification import ModalModel, eq29, poles_to_modes

DT = 1.0 / 2000.0


def two_dof():
    """ground -Ks- ball m -Kc- socket m1 -K1- base; inputs: base displacement, force on m, force on m1."""
    m, m1, ks, k1, kc, cs, c1, cc = 1.0, 2.0, 1.0e4, 2.0e4, 3.0e4, 10.0, 20.0, 10.0
    M = np.diag([m, m1])
    K = np.array([[ks + kc, -kc], [-kc, kc + k1]])
    C = np.array([[cs + cc, -cc], [-cc, cc + c1]])
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
    B = np.zeros((4, 3))
    B[3, 0], B[2, 1], B[3, 2] = k1 / m1, 1.0 / m, 1.0 / m1
    s = np.linalg.eigvals(A)
    s = s[s.imag > 0]
    s = s[np.argsort(np.abs(s))]
    return A, B, np.abs(s), -s.real / np.abs(s)


A, B, OMEGA, ZETA = two_dof()


def simulate(u: np.ndarray) -> np.ndarray:
    """Exact zero-order-hold response of the ball displacement to held inputs u (N, 3)."""
    ad, bd, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 3))), DT, method="zoh")
    y = np.zeros(u.shape[0])
    for j in range(3):
        num, den = signal.ss2tf(ad, bd[:, j:j + 1], np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1)))
        y += signal.lfilter(num[0], den, u[:, j])
    return y


def assert_modes(modes, freq_rel=0.01, damp_rel=0.15):
    assert len(modes) == 2, [(m.frequency, m.damping_ratio) for m in modes]   # no spurious mode
    for mode, w, z in zip(modes, OMEGA, ZETA):
        assert mode.frequency == pytest.approx(w, rel=freq_rel)
        assert mode.damping_ratio == pytest.approx(z, rel=damp_rel)


@pytest.fixture(scope="module")
def base_driven():
    rng = np.random.default_rng(2024)
    n = 60_000
    u = np.zeros((n, 3))
    u[:, 0] = 1e-4 * rng.standard_normal(n)
    y = simulate(u)
    return u[:, 0], y, rng


@pytest.fixture(scope="module")
def force_driven():
    rng = np.random.default_rng(7)
    n = 200_000
    u = np.zeros((n, 3))
    u[:, 1:] = rng.standard_normal((n, 2))
    return simulate(u), rng


def test_eq29_on_known_pole():
    s = -0.05 * 100 + 1j * 100 * np.sqrt(1 - 0.05 ** 2)
    omega, zeta = eq29(np.exp(np.array([s]) * DT), DT)
    assert omega[0] == pytest.approx(100.0, rel=1e-12)
    assert zeta[0] == pytest.approx(0.05, rel=1e-10)


def test_poles_to_modes_drops_real_and_unstable_poles():
    lam = np.exp((-5 + 100j) * DT)
    poles = np.array([lam, np.conj(lam), 0.9, -0.5, 1.01 * np.exp(0.3j)])
    modes = poles_to_modes(poles, DT)
    assert len(modes) == 1 and modes[0][0] == pytest.approx(abs(-5 + 100j))


@pytest.mark.slow
def test_input_output_armax(base_driven):
    u, y, _ = base_driven
    res = ModalModel(y, u, DT).fit()
    assert res.model.structure == "armax"
    assert_modes(res.modes, damp_rel=0.02)
    assert res.decimation > 1 and any("decimated" in p for p in res.preprocessing)
    assert res.dt == pytest.approx(DT * res.decimation)


@pytest.mark.slow
def test_input_output_with_measurement_noise(base_driven):
    u, y, rng = base_driven
    noisy = y + 0.05 * y.std() * rng.standard_normal(y.size)
    for model in ("armax", "arx"):
        res = ModalModel(noisy, u, DT, structure=model, max_order=20).fit()
        assert_modes(res.modes)


@pytest.mark.slow
def test_output_only_arma(force_driven):
    y, rng = force_driven
    res = ModalModel(y + 0.02 * y.std() * rng.standard_normal(y.size), None, DT).fit()
    assert res.model.structure == "arma"
    assert_modes(res.modes)
    d = res.to_dict()
    assert [m["frequency"] for m in d["modes"]] == sorted(m["frequency"] for m in d["modes"])
    assert d["decimation"] == res.decimation and d["n_samples"] == res.n_samples


def test_low_order_pure_ar_is_biased(force_driven):
    """The known pitfall that motivates the ARMA/ARMAX fit: AR(4) on ARMA(4,3) data."""
    y, _ = force_driven
    res = ModalModel(y, None, DT, structure="ar", max_order=4, min_stable=1, decimate=4).fit()
    c = res.channels[0]
    modes = c.candidates(4)
    errors = [min(abs(z / ZETA[i] - 1) for w, z, _ in modes if abs(w / OMEGA[i] - 1) < 0.1)
              if any(abs(w / OMEGA[i] - 1) < 0.1 for w, _, _ in modes) else np.inf for i in range(2)]
    assert max(errors) > 0.15


@pytest.mark.slow
def test_spurious_poles_rejected_by_stabilisation(base_driven):
    u, y, rng = base_driven
    noisy = y + 0.2 * y.std() * rng.standard_normal(y.size)
    res = ModalModel(noisy, u, DT, structure="arx", max_order=20).fit()
    assert_modes(res.modes)
    # the stabilisation diagram holds more underdamped poles than the modes kept
    c = res.channels[0]
    assert max(len(v) for v in c.stabilisation.values()) > 2


@pytest.mark.slow
def test_three_d_principal_direction_and_per_axis(base_driven):
    u, y, rng = base_driven
    direction = np.array([0.6, 0.8, 0.0])
    y3 = np.outer(y, direction) + 1e-3 * y.std() * rng.standard_normal((y.size, 3))
    u3 = np.outer(u, direction)
    res = ModalModel(y3, u3, DT).fit()
    assert any("principal direction" in p and "+0.600" in p and "+0.800" in p for p in res.preprocessing)
    assert_modes(res.modes, damp_rel=0.05)
    res_all = ModalModel(y3, u3, DT, axis="all").fit()
    assert [c.label for c in res_all.channels] == ["x", "y"]
    assert any("axis z skipped" in p for p in res_all.preprocessing)
    assert_modes(res_all.modes)


@pytest.mark.slow
def test_summary_is_a_table(base_driven):
    u, y, _ = base_driven
    text = ModalModel(y, u, DT).fit().summary()
    assert "omega [rad/s]" in text and "zeta" in text and "decimat" in text
    assert f"{OMEGA[0]:.5g}" in text


@pytest.mark.parametrize("kwargs, match", [
    ({"output": np.zeros(1000)}, "no motion"),
    ({"output": np.random.default_rng(0).standard_normal(40)}, "too few samples"),
    ({"output": np.ones((10, 4))}, "shape"),
    ({"output": np.r_[np.nan, np.ones(10)]}, "non-finite"),
    ({"output": np.ones(10), "input": np.ones(9)}, "9 samples"),
    ({"output": np.ones(10), "structure": "arx"}, "needs an input"),
    ({"output": np.ones(10), "axis": "w"}, "axis"),
    ({"output": np.ones(10), "criterion": "x"}, "criterion"),
    ({"output": np.ones(10), "decimate": 0}, "decimate"),
    ({"output": np.ones(10), "dt": -1.0}, "dt"),
])
def test_bad_input_refused(kwargs, match):
    kwargs.setdefault("dt", DT)
    with pytest.raises(ValueError, match=match):
        ModalModel(**kwargs).fit()


@pytest.mark.slow
def test_output_only_model_ignores_a_given_input(force_driven):
    """model='arma' with an input: output-only, as asked (a constant input is no error then)."""
    y, rng = force_driven
    noisy = y + 0.02 * y.std() * rng.standard_normal(y.size)
    res = ModalModel(noisy, np.ones(y.size), DT, structure="arma").fit()
    assert res.model.input is None
    assert_modes(res.modes)


@pytest.mark.slow
def test_all_axes_share_one_decimation(force_driven):
    """axis='all': one decimation (the widest axis band) for every axis, so dt and poles are common."""
    y, rng = force_driven
    slow = signal.sosfiltfilt(signal.butter(6, 20.0, fs=1 / DT, output="sos"), y)   # a narrower band
    out = np.column_stack([y, slow]) + 1e-3 * y.std() * rng.standard_normal((y.size, 2))
    from spherical_joint_sim.analysis.identification import motion_band
    model = ModalModel(out, None, DT, axis="all")
    factors = {model._decimation(c.size, motion_band(c - c.mean(), DT, model.band_db))[0] for c in out.T}
    assert len(factors) == 2                         # the axes alone would be decimated differently
    res = model.fit()
    assert {c.decimation for c in res.channels} == {min(factors)} == {res.decimation}
    assert {c.dt for c in res.channels} == {res.dt}


@pytest.mark.slow
def test_model_spectrum_matches_the_welch_spectrum(base_driven, force_driven):
    """The identified model's output spectrum (what analyze --plot draws) agrees with the data's own
    Welch spectrum: median ratio near 1 with and without input."""
    u, y, rng = base_driven
    for res in (ModalModel(y + 0.05 * y.std() * rng.standard_normal(y.size), u, DT).fit(),
                ModalModel(force_driven[0], None, DT).fit()):
        c = res.channels[0]
        f, p = c.spectrum()
        keep = f > 0
        ratio = c.model_spectrum(f[keep]) / p[keep]
        assert 0.8 < np.median(ratio) < 1.25, (res.model.structure, np.median(ratio))


@pytest.mark.slow
def test_why_no_modes_names_a_narrow_band_input():
    from spherical_joint_sim.analysis.identification import why_no_modes
    t = np.arange(4000) * DT
    u = 1e-3 * np.sin(800.0 * t)
    y = signal.lfilter([0.0, 0.1], [1.0, -1.6, 0.81], u) + 1e-9 * np.random.default_rng(1).standard_normal(t.size)
    res = ModalModel(y, u, DT, decimate=1).fit()
    reasons = why_no_modes(res, duration=2.0, contacts=500, contact_fraction=0.3,
                           parameters={"excitation.source": "harmonic"})
    assert any("narrow-band input" in r and "config/truss_cell_arma.yaml" in r and "800" in r[:200]
               for r in reasons), reasons
    assert any("short record" in r for r in reasons)                    # 4000 < 5000 samples
    assert not any("few contacts" in r for r in reasons)
    few = why_no_modes(res, contacts=3, contact_fraction=0.01, parameters={"ball.link_stiffness": 1e4,
                                                                           "ball.mass": 0.05})
    assert any("few contacts: 3" in r and "447.2" in r for r in few), few


# ---------------------------------------------------------------------------------------------
# the order scan's fast path: one blocked QR factorisation for every order
# ---------------------------------------------------------------------------------------------
def lagged_regressors(y, u, e, na, nb, nc, start):
    """The regressor matrix written out as eq. 27a reads (y lags 1..na, u lags 0..nb-1, e lags 1..nc)."""
    n = y.size
    cols = [y[start - k: n - k] for k in range(1, na + 1)]
    cols += [u[start - k: n - k] for k in range(nb)]
    cols += [e[start - k: n - k] for k in range(1, nc + 1)]
    return np.column_stack(cols), y[start:]


@pytest.mark.parametrize("structure", ["armax", "arx", "arma", "ar"])
def test_order_scan_equals_lstsq_at_every_order(structure, monkeypatch):
    """Each order's coefficients and residual variance from the one factorisation equal numpy's lstsq
    on that order's own regressor matrix (blocks smaller than the record, so several are stacked)."""
    from spherical_joint_sim.analysis.identification import least_squares as ident
    monkeypatch.setattr(ident, "ROW_BLOCK", 1000)
    rng = np.random.default_rng(5)
    n, start, top = 12_345, 30, 9
    u = signal.lfilter([1.0], [1.0, -0.6], rng.standard_normal(n))
    y = signal.lfilter([0.0, 0.2, 0.1], [1.0, -1.5, 0.8], u) + 0.05 * rng.standard_normal(n)
    e = rng.standard_normal(n)
    uses_u, uses_c = structure in ("arx", "armax"), structure in ("armax", "arma")
    orders = [(na, na if uses_u else 0, na - 1 if uses_c else 0) for na in range(2, top + 1)]
    fits = ident._ls_scan(y, u if uses_u else None, e if uses_c else None, orders, start)
    for fit, (na, nb, nc) in zip(fits, orders):
        X, target = lagged_regressors(y, u, e, na, nb, nc, start)
        theta, *_ = np.linalg.lstsq(X, target, rcond=None)
        resid = target - X @ theta
        assert (fit.na, fit.nb, fit.nc, fit.nobs) == (na, nb, nc, n - start)
        np.testing.assert_allclose(np.r_[fit.ar, fit.b, fit.c], theta, rtol=1e-9, atol=1e-11)
        assert fit.sigma2 == pytest.approx(resid @ resid / resid.size, rel=1e-10)
        np.testing.assert_allclose(fit.resid, resid, rtol=0, atol=1e-10 * np.abs(target).max())


def test_order_scan_on_a_rank_deficient_input_is_lstsq_minimum_norm():
    """A sine input makes its lags linearly dependent (rank 2): the scan gives lstsq's truncated,
    minimum-norm solution, not the blow-up of a triangular solve."""
    from spherical_joint_sim.analysis.identification import _ls_scan
    t = np.arange(5000) * DT
    u = np.sin(800.0 * t)
    y = signal.lfilter([0.0, 0.1], [1.0, -1.6, 0.81], u) + 1e-6 * np.random.default_rng(1).standard_normal(t.size)
    orders = [(na, na, 0) for na in range(2, 8)]
    for fit, (na, nb, nc) in zip(_ls_scan(y, u, None, orders, 10), orders):
        X, target = lagged_regressors(y, u, None, na, nb, nc, 10)
        theta, *_ = np.linalg.lstsq(X, target, rcond=None)
        np.testing.assert_allclose(np.r_[fit.ar, fit.b], theta, rtol=1e-6, atol=1e-8)
        assert np.abs(np.r_[fit.ar, fit.b]).max() < 1e3


@pytest.mark.slow
def test_long_record_recovers_the_2dof_modes_in_bounded_memory():
    """1e6 samples of the exactly discretised 2-DOF system at 200 Hz (the second mode, 37 Hz, at 0.37
    of the Nyquist frequency: nothing to decimate), fitted on all of them (regressors of 1e6 rows and
    up to 49 columns: 0.4 GB if formed): both modes within 1 % / 15 %, and the fit's own memory a
    few copies of the series, not the regressor matrix."""
    import tracemalloc
    dt = 1.0 / 200.0
    ad, bd, *_ = signal.cont2discrete((A, B[:, :1], np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    num, den = signal.ss2tf(ad, bd, np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1)))
    rng = np.random.default_rng(11)
    n = 1_000_000
    u = 1e-4 * rng.standard_normal(n)
    y = signal.lfilter(num[0], den, u)
    y += 0.02 * y.std() * rng.standard_normal(n)
    tracemalloc.start()
    res = ModalModel(y, u, dt, decimate=1).fit()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert res.n_samples == n and res.decimation == 1 and max(res.channels[0].fits) == 16
    assert_modes(res.modes)
    assert peak < 120e6, f"{peak / 1e6:.0f} MB"        # the series are 8 MB each


def test_one_blas_thread_sets_one_thread_and_restores():
    """Inside the block every OpenBLAS found runs one thread; after it, the counts are as before (also
    when the block is entered again: the libraries are looked up once)."""
    from spherical_joint_sim.analysis.identification import _openblas_thread_controls, one_blas_thread
    controls = _openblas_thread_controls()
    before = [get() for get, _ in controls]
    for _ in range(2):
        with one_blas_thread():
            assert all(get() == 1 for get, _ in controls)
        assert [get() for get, _ in controls] == before
    assert _openblas_thread_controls() is controls


# ---------------------------------------------------------------------------------------------
# forced lines apart from natural modes; the scatter of a mode over the orders
# ---------------------------------------------------------------------------------------------
def test_forcing_lines_are_the_harmonics_folded_at_the_recordings_nyquist():
    """At 1 kHz (ws = 2 pi 1000 = 6283.19 rad/s, Nyquist 3141.6 rad/s) the lines of 800 rad/s are
    800, 1600, 2400 (below Nyquist), 3200 -> 6283.19 - 3200 = 3083.19 and 4000 -> 2283.19 (aliased)."""
    from spherical_joint_sim.analysis.identification import Forcing
    f = Forcing("harmonic", 800.0, "test", 1e-3)
    lines = {ln.harmonic: ln for ln in f.lines()}
    assert [lines[k].frequency for k in (1, 2, 3)] == pytest.approx([800.0, 1600.0, 2400.0])
    assert not any(lines[k].aliased for k in (1, 2, 3))
    assert lines[4].frequency == pytest.approx(2e3 * np.pi - 3200.0) and lines[4].aliased
    assert lines[5].frequency == pytest.approx(2e3 * np.pi - 4000.0) and lines[5].aliased
    assert f.line_of(776.9).harmonic == 1                  # within 5 % of w0 = 40 rad/s
    assert f.line_of(2289.3).harmonic == 5
    assert f.line_of(683.2).harmonic == 7                  # 5600 -> 6283.19 - 5600
    assert f.line_of(550.0) is None and f.line_of(447.2) is None


def test_forcing_from_the_parameters_or_a_narrow_band_input():
    from spherical_joint_sim.analysis.identification import forcing_of, welch_psd
    harmonic = {"excitation.source": "harmonic", "excitation.frequency": 800.0, "excitation.amplitude": 1.5e-3}
    f = forcing_of(harmonic, None, DT)
    assert f.kind == "harmonic" and f.frequency == 800.0 and "excitation.frequency: 800" in f.evidence
    assert forcing_of({**harmonic, "excitation.amplitude": 0.0}, None, DT) is None    # no drive at all
    assert forcing_of({"excitation.source": "arma"}, None, DT) is None
    t = np.arange(20000) * DT
    rng = np.random.default_rng(3)
    sine = welch_psd(np.sin(650.0 * t) + 1e-3 * rng.standard_normal(t.size), DT)
    f = forcing_of(None, sine, DT)                         # a CSV, or a topic input: its spectrum tells
    assert f.kind == "narrow-band" and f.frequency == pytest.approx(650.0, rel=0.01)
    assert forcing_of({"excitation.source": "arma"}, welch_psd(rng.standard_normal(t.size), DT), DT) is None
    assert forcing_of({"excitation.source": "arma"}, sine, DT) is None       # random, however narrow its band
    assert forcing_of({"excitation.source": "topic"}, sine, DT).kind == "narrow-band"


@pytest.mark.slow
def test_a_forced_record_lists_its_stable_poles_as_forced_lines_not_modes(base_driven):
    """with_forcing: no natural mode; a stable pole on a line is forced (with its harmonic), one on no
    line a response line. The JSON keeps every key and adds the two lists and the excitation."""
    from spherical_joint_sim.analysis.identification import Forcing
    u, y, _ = base_driven
    res = ModalModel(y, u, DT).fit()
    forced = res.with_forcing(Forcing("harmonic", OMEGA[0], "test", DT))
    assert res.modes and forced.modes == [] and len(forced.stable) == 2
    assert [(m.frequency, line.harmonic) for m, line in forced.forced] == [(res.modes[0].frequency, 1)]
    assert [m.frequency for m in forced.response_lines] == [res.modes[1].frequency]
    doc, plain = forced.to_dict(), res.to_dict()
    assert set(plain) <= set(doc) and doc["modes"] == []
    assert doc["excitation"]["frequency"] == OMEGA[0] and doc["forced"][0]["line"]["harmonic"] == 1
    assert plain["excitation"] is None and plain["forced"] == plain["response_lines"] == []
    text = forced.summary()
    assert "no natural mode" in text and "forced lines" in text and "the forcing frequency" in text


@pytest.mark.slow
def test_each_mode_carries_its_scatter_over_the_stable_orders(base_driven):
    """The uncertainty: the sample standard deviation of the pole over the orders that found it, in
    the modes, the JSON and the table; small against the mode and covering its error here."""
    u, y, rng = base_driven
    res = ModalModel(y + 0.05 * y.std() * rng.standard_normal(y.size), u, DT).fit()
    assert_modes(res.modes)
    c = res.channels[0]
    for mode, w in zip(res.modes, OMEGA):
        run = np.array(c.run_poles(mode.frequency, mode.damping_ratio, c.order))
        assert len(run) == mode.stable_orders >= 3
        assert mode.frequency_std == pytest.approx(run[:, 0].std(ddof=1))
        assert mode.damping_ratio_std == pytest.approx(run[:, 1].std(ddof=1))
        assert 0 < mode.frequency_std < 0.01 * mode.frequency
    doc = res.to_dict()
    assert all(m["frequency_std"] > 0 and m["damping_ratio_std"] > 0 for m in doc["modes"])
    assert "+-" in res.summary() and "scatter" in res.summary()


def scene_modes(changes: dict, duration: float, base: str = "truss_cell.yaml"):
    """Simulate config/<base> with ``changes`` and identify its record as analyze does (the scene's
    parameters tell its excitation). Returns (scene, samples, results)."""
    from pathlib import Path
    from spherical_joint_sim.analysis.identification import identify_record
    from spherical_joint_sim.core.scene import Scene
    from spherical_joint_sim.simulation import simulate
    scene = Scene.from_yaml(Path(__file__).resolve().parents[1] / "config" / base).with_values(changes)
    samples = simulate(scene, duration)
    return scene, samples, identify_record(samples, parameters=dict(scene.values))


def two_dof_closed_form(m, m1, ks, cs, k1, c1, kp, cp):
    """Natural frequencies [rad/s] and damping ratios of the ball (m on Ks, Cs to ground) joined by a
    linear joint (Kp, Cp) to the socket (m1 on K1, C1 to the base), both moving along one line.

    With x the ball's and x1 the socket's displacement, the free motion (base at rest) is
        m x'' + (Cs + Cp) x' + (Ks + Kp) x - Cp x1' - Kp x1 = 0
        m1 x1'' + (C1 + Cp) x1' + (K1 + Kp) x1 - Cp x' - Kp x = 0,
    so x = X e^(st) needs det [[m s^2 + (Cs+Cp) s + Ks+Kp, -(Cp s + Kp)], [-(Cp s + Kp), m1 s^2 +
    (C1+Cp) s + K1+Kp]] = 0, the quartic a4 s^4 + a3 s^3 + a2 s^2 + a1 s + a0 below. Each pair of
    complex roots s gives omega = |s| and zeta = -Re(s) / |s|."""
    a4 = m * m1
    a3 = m * (c1 + cp) + m1 * (cs + cp)
    a2 = m * (k1 + kp) + m1 * (ks + kp) + (cs + cp) * (c1 + cp) - cp ** 2
    a1 = (cs + cp) * (k1 + kp) + (ks + kp) * (c1 + cp) - 2 * cp * kp
    a0 = (ks + kp) * (k1 + kp) - kp ** 2
    s = np.roots([a4, a3, a2, a1, a0])
    s = np.sort_complex(s[s.imag > 0])
    s = s[np.argsort(np.abs(s))]
    return np.abs(s), -s.real / np.abs(s)


@pytest.mark.slow
def test_linear_scene_modes_match_the_closed_form():
    """A scene without contact events is linear: zero clearance with the printed law (eq. 1, which also
    pulls) makes the joint a spring-damper Kp, Cp along the line of motion, no friction; ARMA base
    excitation drives ball and socket along the excitation's direction. Its two modes are those of
    ``two_dof_closed_form``: frequencies within 1 %, damping within 10 %, nothing else."""
    kp, cp = 2.0e4, 2.0
    scene, _, res = scene_modes({"joint.clearance": 0.0, "model.contact_law": "kelvin_voigt",
                                 "model.friction": "none", "socket.mode": "dynamic", "excitation.source": "arma",
                                 "joint.contact_stiffness": kp, "joint.contact_damping": cp}, 20.0)
    omega, zeta = two_dof_closed_form(*(scene[k] for k in ("ball.mass", "socket.mass", "ball.link_stiffness",
                                                           "ball.link_damping", "socket.link_stiffness",
                                                           "socket.link_damping")), kp, cp)
    assert res.forcing is None
    assert len(res.modes) == 2, res.summary()
    for mode, w, z in zip(res.modes, omega, zeta):
        assert mode.frequency == pytest.approx(w, rel=0.01)
        assert mode.damping_ratio == pytest.approx(z, rel=0.10)


@pytest.mark.slow
def test_free_ball_without_contact_matches_its_oscillator():
    """No contact at all (the clearance never closes): the ball is the oscillator m on Ks, Cs, released
    with a velocity: omega = sqrt(Ks/m), zeta = Cs / (2 sqrt(Ks m)), within 1 % and 10 %."""
    scene, samples, res = scene_modes({"joint.clearance": 0.5, "excitation.source": "none",
                                       "ball.initial_velocity": [0.05, 0.02, 0.0], "node.rate": 4000.0}, 0.3)
    ks, m, cs = scene["ball.link_stiffness"], scene["ball.mass"], scene["ball.link_damping"]
    assert np.linalg.norm(samples.ball_position - samples.socket_position, axis=1).max() < 0.5
    assert len(res.modes) == 1, res.summary()
    assert res.modes[0].frequency == pytest.approx(np.sqrt(ks / m), rel=0.01)
    assert res.modes[0].damping_ratio == pytest.approx(cs / (2 * np.sqrt(ks * m)), rel=0.10)


@pytest.mark.slow
def test_arma_scene_first_mode_lies_between_the_papers_bounds():
    """config/truss_cell_arma.yaml, recorded for the length its header states (at most 30 s): contacts
    (more than 100 per second, each resolved by at least 5 samples), a dynamic socket, and a first mode
    between sqrt(Ks/(m+m1)) and sqrt(Ks/m) (paper, Fig. 8), whose scatter is reported."""
    import re
    from pathlib import Path
    from spherical_joint_sim.analysis.patterns import contact_intervals
    text = (Path(__file__).resolve().parents[1] / "config" / "truss_cell_arma.yaml").read_text()
    duration = float(re.search(r"simulate --params config/truss_cell_arma.yaml --duration (\S+)", text).group(1))
    assert duration <= 30.0
    scene, samples, res = scene_modes({}, duration, "truss_cell_arma.yaml")
    assert scene["socket.mode"] == "dynamic" and scene["excitation.source"] == "arma"
    u = np.linalg.norm(samples.ball_position - samples.socket_position, axis=1)
    starts, ends = contact_intervals(u >= scene["joint.clearance"])
    assert starts.size > 100 * duration and np.median(ends - starts) >= 5
    m, m1, ks = scene["ball.mass"], scene["socket.mass"], scene["ball.link_stiffness"]
    assert res.modes, res.summary()
    first = res.modes[0]
    assert np.sqrt(ks / (m + m1)) < first.frequency < np.sqrt(ks / m), res.summary()
    assert 0 < first.frequency_std < 0.01 * first.frequency


@pytest.mark.slow
def test_why_no_modes_of_a_prescribed_socket_points_to_the_arma_scene(base_driven):
    """No mode stable (min_stable above every run), long record, contacts: with a prescribed socket the
    reason names it and the random-excitation scene; with a dynamic one, the moving candidates."""
    from spherical_joint_sim.analysis.identification import why_no_modes
    u, y, _ = base_driven
    res = ModalModel(y, u, DT, min_stable=100).fit()
    assert not res.modes
    kw = dict(duration=30.0, contacts=500, contact_fraction=0.3)
    prescribed = why_no_modes(res, parameters={"socket.mode": "prescribed"}, **kw)
    assert len(prescribed) == 1 and "prescribed socket" in prescribed[0]
    assert "config/truss_cell_arma.yaml" in prescribed[0]
    dynamic = why_no_modes(res, parameters={"socket.mode": "dynamic"}, **kw)
    assert len(dynamic) == 1 and "moved with the model order" in dynamic[0]

"""ARMA excitation generator: statistics against statsmodels' theory, streaming, validation."""
from __future__ import annotations

import numpy as np
import pytest
from statsmodels.tsa.stattools import acf as sample_acf

from spherical_joint_sim.core.arma import ArmaProcess, characteristic_roots, rng_streams


# The theory is statsmodels' (the test oracle; not a runtime dependency of the package).
def _statsmodels(proc):
    from statsmodels.tsa.arima_process import ArmaProcess as SmArma
    return SmArma(ar=np.r_[1.0, -proc.ar], ma=np.r_[1.0, proc.ma])


def theoretical_acf(proc, nlags: int) -> np.ndarray:
    """Autocorrelation at lags 0..nlags."""
    return np.asarray(_statsmodels(proc).acf(int(nlags) + 1))


def theoretical_variance(proc) -> float:
    """Stationary variance of x_t [m^2]."""
    return float(_statsmodels(proc).acovf(1)[0]) * proc.sigma ** 2

CASES = {
    "ar2": ([1.6, -0.81], []),
    "ma3": ([], [0.5, -0.3, 0.2]),
    "arma21": ([1.2, -0.5], [0.7]),
    "arma13": ([0.6], [0.4, 0.3, 0.2]),
}


def bartlett_se(rho: np.ndarray, k: int, n: int) -> float:
    """Bartlett's large-sample standard error of the sample autocorrelation at lag k."""
    m = rho.size - 1
    full = np.r_[rho[::-1], rho[1:]]            # rho at lags -m..m

    def r(j):
        return full[j + m] if abs(j) <= m else 0.0

    s = sum(r(j) ** 2 + r(j + k) * r(j - k) - 4 * r(k) * r(j) * r(j + k) + 2 * r(j) ** 2 * r(k) ** 2
            for j in range(-m, m + 1))
    return float(np.sqrt(max(s, 0.0) / n))


@pytest.mark.parametrize("name", sorted(CASES))
def test_sample_acf_matches_theory(name):
    ar, ma = CASES[name]
    n = 100_000
    proc = ArmaProcess(ar, ma, 2e-4, np.random.default_rng(12345))
    x = proc.draw(n)
    lags = 20
    est = sample_acf(x, nlags=lags, fft=True)
    theory = theoretical_acf(proc, lags)
    long_theory = theoretical_acf(proc, 400)
    assert theory.shape == (lags + 1,) and theory[0] == pytest.approx(1.0)
    for k in range(1, lags + 1):
        se = bartlett_se(long_theory, k, n)
        assert abs(est[k] - theory[k]) < 4.5 * se + 1e-3, (name, k, est[k], theory[k], se)
    # variance in physical units [m^2]
    assert x.var() == pytest.approx(theoretical_variance(proc), rel=0.08)


def test_stationary_from_first_sample():
    """Exact initial state: across seeds the first samples already have the stationary variance."""
    ar, ma = [1.6, -0.81], [0.3]
    firsts = np.array([ArmaProcess(ar, ma, 1.0, np.random.default_rng(s)).draw(2) for s in range(3000)])
    var = theoretical_variance(ArmaProcess(ar, ma, 1.0, np.random.default_rng(0)))
    assert firsts[:, 0].var() == pytest.approx(var, rel=0.12)
    assert firsts[:, 1].var() == pytest.approx(var, rel=0.12)
    rho1 = theoretical_acf(ArmaProcess(ar, ma, 1.0, np.random.default_rng(0)), 1)[1]
    assert np.mean(firsts[:, 0] * firsts[:, 1]) / var == pytest.approx(rho1, abs=0.05)


@pytest.mark.parametrize("name", sorted(CASES))
def test_streaming_equals_one_draw(name):
    ar, ma = CASES[name]
    a = ArmaProcess(ar, ma, 1e-3, np.random.default_rng(7))
    b = ArmaProcess(ar, ma, 1e-3, np.random.default_rng(7))
    np.testing.assert_array_equal(np.concatenate([a.draw(3), a.draw(5), a.draw(0), a.draw(1)]), b.draw(9))


def test_white_noise_and_zero_sigma():
    x = ArmaProcess([], [], 0.5, np.random.default_rng(1)).draw(50_000)
    assert x.std() == pytest.approx(0.5, rel=0.02)
    assert np.all(ArmaProcess([0.5], [0.2], 0.0, np.random.default_rng(1)).draw(10) == 0.0)


def test_rng_streams_split_is_deterministic_and_independent():
    e1, f1 = rng_streams(42)
    e2, f2 = rng_streams(42)
    a, b = e1.standard_normal(5), f1.standard_normal(5)
    np.testing.assert_array_equal(a, e2.standard_normal(5))
    np.testing.assert_array_equal(b, f2.standard_normal(5))
    assert not np.allclose(a, b)
    ss = np.random.SeedSequence(42).spawn(2)
    np.testing.assert_array_equal(a, np.random.default_rng(ss[0]).standard_normal(5))
    with pytest.raises(ValueError, match="excitation.seed"):
        rng_streams(-1)


def test_characteristic_roots_are_inverse_lag_roots():
    from statsmodels.tsa.arima_process import ArmaProcess as SmArma
    ar = [1.2, -0.5]
    lam = np.sort_complex(characteristic_roots(ar))
    inv = np.sort_complex(1.0 / SmArma(ar=np.r_[1, -np.array(ar)]).arroots)
    np.testing.assert_allclose(lam, inv)


@pytest.mark.parametrize("ar, ma, sigma, match", [
    ([1.0], [], 1.0, r"excitation.arma_ar.*not stationary.*1\+0j"),
    ([0.5, 0.6], [], 1.0, r"excitation.arma_ar.*not stationary"),
    ([1.8, -1.0], [], 1.0, r"\|root\| = 1 "),
    ([float("nan")], [], 1.0, r"excitation.arma_ar.*non-finite"),
    (["a"], [], 1.0, r"excitation.arma_ar.*numbers"),
    ([[0.1, 0.2]], [], 1.0, r"excitation.arma_ar.*flat"),
    ([], [float("inf")], 1.0, r"excitation.arma_ma.*non-finite"),
    ([0.5], [], -1.0, r"excitation.arma_sigma"),
    ([0.5], [], "x", r"excitation.arma_sigma"),
])
def test_bad_coefficients_refused(ar, ma, sigma, match):
    with pytest.raises(ValueError, match=match):
        ArmaProcess(ar, ma, sigma, np.random.default_rng(0))


def test_bad_rng_and_n():
    with pytest.raises(TypeError, match="Generator"):
        ArmaProcess([0.5], [], 1.0, 3)
    with pytest.raises(ValueError, match="draw"):
        ArmaProcess([0.5], [], 1.0, np.random.default_rng(0)).draw(-1)


def test_scene_refuses_non_stationary_arma_by_name():
    from spherical_joint_sim.core.parameters import ParameterError
    from spherical_joint_sim.core.scene import Scene
    with pytest.raises(ParameterError, match=r"excitation.arma_ar.*not stationary"):
        Scene.from_parameters({"excitation": {"source": "arma", "arma_ar": [0.5, 0.6]}})


def test_arma_series_keeps_its_rate_when_the_output_rate_changes():
    """excitation.arma_rate: the same series (seed, coefficients, 1 kHz) drives a run sampled at 1 kHz
    and at 4 kHz; at the common times the excitation is the same, and between them it is linear
    (the t = 0 sample included: it shows the series' first value, where the first segment starts)."""
    from spherical_joint_sim.core.scene import Scene
    from spherical_joint_sim.simulation import simulate
    base = Scene.default().with_values({"excitation.source": "arma", "excitation.arma_rate": 1000.0,
                                        "model.friction": "none"})
    slow = simulate(base.with_values({"node.rate": 1000.0}), 0.05)
    fast = simulate(base.with_values({"node.rate": 4000.0}), 0.05)
    np.testing.assert_allclose(fast.excitation[::4], slow.excitation, rtol=1e-12, atol=1e-18)
    mid = 0.5 * (slow.excitation[:-1] + slow.excitation[1:])
    np.testing.assert_allclose(fast.excitation[2::4], mid, rtol=1e-12, atol=1e-18)
    own = simulate(base.with_values({"node.rate": 1000.0, "excitation.arma_rate": 0.0}), 0.05)
    np.testing.assert_array_equal(own.excitation, slow.excitation)      # 0 = node.rate, as before

"""Tests of cstrctl.validation: correlation tests against loops, their error rates, fit
statistics and the validation of models that follow the NARX contract."""

import json
import math

import numpy as np
import pytest
from scipy import signal, stats

import cstrctl.validation._signals as validation  # the module of _FFT_MIN_LAGS
from cstrctl.data import IdentificationConfig, IODataset, generate_identification_data
from cstrctl.excitation import random_steps
from cstrctl.plant import CSTR
from cstrctl.validation import (
    CORRELATION_TESTS,
    VERDICTS,
    CorrelationTest,
    CorrelationTestResult,
    correlation,
    correlation_min_samples,
    correlation_tests,
    fit_statistics,
    min_residuals,
    validate_model,
)
from cstrctl.validation.verdict import LOW_LAG, MIN_EFFECT, MIN_POWER, VERDICT_PARTS

DT = 0.2
X0 = np.array([30.25, 21.4764])  # steady state at w1 = 1


# ------------------------------------------------------------- reference implementations
def phi_loop(a, b, tau):
    """sum_t (a(t) - abar)(b(t + tau) - bbar) / sqrt(...), one t at a time."""
    n = len(a)
    abar = sum(a) / n
    bbar = sum(b) / n
    num = 0.0
    for t in range(n):
        if 0 <= t + tau < n:
            num += (a[t] - abar) * (b[t + tau] - bbar)
    saa = sum((x - abar) ** 2 for x in a)
    sbb = sum((x - bbar) ** 2 for x in b)
    return num / math.sqrt(saa * sbb)


def e_eu_loop(e, u, tau):
    """e(t) against e(t-1-tau) u(t-1-tau), written out as in Billings and Voon (1986)."""
    n = len(e)
    p = [e[t] * u[t] for t in range(n)]
    pbar = sum(p) / n
    ebar = sum(e) / n
    num = 0.0
    for t in range(1 + tau, n):
        num += (e[t] - ebar) * (p[t - 1 - tau] - pbar)
    spp = sum((x - pbar) ** 2 for x in p)
    see = sum((x - ebar) ** 2 for x in e)
    return num / math.sqrt(spp * see)


def reference_tests(e, u, y, max_lag):
    """All seven tests from the definitions, with Python lists and loops."""
    e, u, y = list(e), list(u), list(y)
    u2 = [x * x for x in u]
    e2 = [x * x for x in e]
    ye = [a * b for a, b in zip(y, e, strict=True)]
    two = range(-max_lag, max_lag + 1)
    one = range(0, max_lag + 1)
    return {
        "ee": [phi_loop(e, e, t) for t in one],
        "ue": [phi_loop(u, e, t) for t in two],
        "e_eu": [e_eu_loop(e, u, t) for t in one],
        "u2_e": [phi_loop(u2, e, t) for t in two],
        "u2_e2": [phi_loop(u2, e2, t) for t in two],
        "ye_e2": [phi_loop(ye, e2, t) for t in two],
        "ye_u2": [phi_loop(ye, u2, t) for t in two],
    }


# ---------------------------------------------------------------- stand-in models
class LinearARX:
    """A least-squares ARX model following the NARX contract (a stand-in for NARXModel).

    y(t) = c + sum_i a_i y(t-i) + sum_j b_j u(t-nk-j), i = 1..na, j = 1..nb.
    """

    def __init__(self, n_output_lags=2, n_input_lags=2, input_delay=0):
        self.n_output_lags = n_output_lags
        self.n_input_lags = n_input_lags
        self.input_delay = input_delay

    def fit(self, u, y, dt):
        u, y = np.ravel(u), np.ravel(y)
        na, nb, nk = self.n_output_lags, self.n_input_lags, self.input_delay
        m = max(na, nb + nk)
        n = y.size
        cols = [y[m - i:n - i] for i in range(1, na + 1)]
        cols += [u[m - nk - j:n - nk - j] for j in range(1, nb + 1)]
        X = np.column_stack([*cols, np.ones(n - m)])
        theta, *_ = np.linalg.lstsq(X, y[m:], rcond=None)
        self.a_, self.b_, self.c_ = theta[:na], theta[na:na + nb], theta[-1]
        self.max_lag_, self.dt_ = m, float(dt)
        return self

    def _next(self, y_lags, u, j):
        """Prediction of y[j] from y_lags[:, i] = y[j-1-i] and the measured inputs."""
        nk = self.input_delay
        out = self.c_ + y_lags @ self.a_
        for i, b in enumerate(self.b_):
            out = out + b * u[j - 1 - nk - i]
        return out

    def predict_k_step(self, u, y, k):
        u, y = np.ravel(u).astype(float), np.ravel(y).astype(float)
        na, m = self.n_output_lags, self.max_lag_
        yhat = y.copy()
        first = m + k - 1
        if y.size <= first:
            return yhat
        s0 = np.arange(first, y.size) - k + 1  # first predicted sample of each window
        buf = np.empty((s0.size, na + k))
        for i in range(na):
            buf[:, i] = y[s0 - na + i]
        for step in range(k):
            y_lags = buf[:, na + step - 1::-1][:, :na]  # y[j-1], y[j-2], ...
            buf[:, na + step] = self._next(y_lags, u, s0 + step)
        yhat[first:] = buf[:, -1]
        return yhat

    def predict_one_step(self, u, y):
        return self.predict_k_step(u, y, 1)

    def simulate(self, u, y_init):
        u = np.ravel(u).astype(float)
        na, m = self.n_output_lags, self.max_lag_
        yhat = np.empty(u.size)
        yhat[:m] = y_init
        for t in range(m, u.size):
            yhat[t] = self._next(yhat[t - na:t][::-1], u, t)
        return yhat


class OracleModel:
    """The true plant's noise-free output as 'prediction' (residual = measurement noise)."""

    def __init__(self, y_true, dt=DT, max_lag=2):
        self.y_true = np.ravel(y_true)
        self.dt_ = dt
        self.max_lag_ = max_lag

    def _out(self, y, start):
        yhat = self.y_true.copy()
        yhat[:start] = np.ravel(y)[:start]
        return yhat

    def predict_one_step(self, u, y):
        return self._out(y, self.max_lag_)

    def predict_k_step(self, u, y, k):
        return self._out(y, self.max_lag_ + k - 1)

    def simulate(self, u, y_init):
        yhat = self.y_true.copy()
        yhat[:self.max_lag_] = y_init
        return yhat


def simulate_batch(U, *, substeps=4, process_noise=0.0, rng=None):
    """The CSTR for a batch of input records (rows), fixed-step RK4 with 4 substeps per
    sample (1e-9 from CSTR.simulate, checked below): y[:, k] = Cb(k dt)."""
    plant = CSTR()
    n_rec, n = U.shape
    x = np.tile(X0, (n_rec, 1))
    Y = np.empty((n_rec, n))
    h = DT / substeps
    for k in range(n):
        Y[:, k] = x[:, 1]
        u = U[:, k]
        for _ in range(substeps):
            k1 = plant.rhs(0, x, u)
            k2 = plant.rhs(0, x + 0.5 * h * k1, u)
            k3 = plant.rhs(0, x + 0.5 * h * k2, u)
            k4 = plant.rhs(0, x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if process_noise:
            x[:, 1] += process_noise * rng.standard_normal(n_rec)
    return Y


@pytest.fixture(scope="module")
def standard_record():
    return generate_identification_data(IdentificationConfig(n_samples=2000, seed=1))


# ------------------------------------------------------------ fast == obviously correct
@pytest.mark.parametrize("fft", [False, True])
def test_correlation_matches_loop(fft, monkeypatch):
    if fft:
        monkeypatch.setattr(validation, "_FFT_MIN_LAGS", 1)
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 4, 200)
    b = 0.3 * np.roll(a, 3) + rng.standard_normal(200) + 5.0
    lags = np.arange(-30, 31)
    fast = correlation(a, b, lags)
    slow = [phi_loop(list(a), list(b), int(t)) for t in lags]
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-12)
    assert correlation(a, a, [0])[0] == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("fft", [False, True])
def test_all_tests_match_loops(fft, monkeypatch):
    if fft:
        monkeypatch.setattr(validation, "_FFT_MIN_LAGS", 1)
    rng = np.random.default_rng(1)
    n, max_lag = 300, 25
    u = random_steps(n, DT, hold_min=0.4, hold_max=2.0, rng=rng)
    # residuals with some structure, so the values are not all near zero
    e = 0.01 * rng.standard_normal(n) + 0.004 * (u - 2.0) ** 2 * np.roll(u, 1)
    y = 21.0 + 0.2 * signal.lfilter([0.1], [1, -0.9], u - 2.0) + e
    result = correlation_tests(e, u, y=y, max_lag=max_lag)
    ref = reference_tests(e, u, y, max_lag)
    assert result.names == CORRELATION_TESTS
    for name in CORRELATION_TESTS:
        np.testing.assert_allclose(result[name].values, ref[name], rtol=0, atol=1e-12,
                                   err_msg=name)
    assert result["ee"].values[0] == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_array_equal(result["ee"].lags, np.arange(0, 26))
    np.testing.assert_array_equal(result["e_eu"].lags, np.arange(0, 26))
    np.testing.assert_array_equal(result["ue"].lags, np.arange(-25, 26))


def test_band_counts_and_exclusions():
    rng = np.random.default_rng(2)
    n = 1000
    result = correlation_tests(rng.standard_normal(n), rng.uniform(0, 4, n),
                               y=20 + rng.standard_normal(n), confidence=0.99)
    assert result.z == pytest.approx(2.5758293, abs=1e-6)
    assert result.band == pytest.approx(2.5758293 / math.sqrt(n), abs=1e-9)
    for t in result:
        out = t.counted & (np.abs(t.values) > t.band)
        np.testing.assert_array_equal(t.lags_outside, t.lags[out])
        # three parts, each at alpha / 3: the count, the low lags, every lag
        rejects = (t.n_outside > t.threshold, t.max_abs_low > t.low_band,
                   t.max_abs > t.max_band)
        assert t.rejected_by == tuple(p for p, r in zip(VERDICT_PARTS, rejects, strict=True) if r)
        assert (t.verdict == "failed") == any(rejects) == (t.p_value <= result.alpha)
        assert t.p_value == min(1.0, 3 * min(t.p_count, t.p_low, t.p_max))
        assert t.n_samples == n and t.verdict in VERDICTS
    # lag 0 of phi_ee (= 1) and of phi_(ye)'e2' is shown but never counted
    assert not result["ee"].counted[0] and result["ee"].n_counted == 25
    assert not result["ye_e2"].counted[25] and result["ye_e2"].n_counted == 50
    assert 0 not in result["ee"].lags_outside


def test_binomial_threshold_is_the_binomial_quantile():
    rng = np.random.default_rng(3)
    result = correlation_tests(rng.standard_normal(500), rng.standard_normal(500),
                               alpha=0.01)
    t = result["ee"]
    assert t.null == "binomial"
    assert t.threshold == stats.binom.ppf(1 - 0.01 / 3, 25, 0.05)  # the count's alpha / 3
    assert t.p_count == pytest.approx(stats.binom.sf(t.n_outside - 1, 25, 0.05))


def test_white_bands_are_sidak_bands():
    """Tests whose signals are white under the null: exact Sidak bands and p-values."""
    rng = np.random.default_rng(4)
    n = 800
    e = rng.standard_normal(n)
    result = correlation_tests(e, rng.uniform(0, 4, n), alpha=0.05)
    for name, n_low in (("ee", LOW_LAG), ("e_eu", LOW_LAG + 1)):
        t = result[name]
        assert t.null == "binomial" and np.count_nonzero(t.low) == n_low
        level = 0.05 / 3
        per_lag = 1 - (1 - level) ** (1 / n_low)
        assert t.low_band == pytest.approx(stats.norm.isf(per_lag / 2) / math.sqrt(n))
        per_lag = 1 - (1 - level) ** (1 / t.n_counted)
        assert t.max_band == pytest.approx(stats.norm.isf(per_lag / 2) / math.sqrt(n))
        s = math.sqrt(n) * t.max_abs_low
        assert t.p_low == pytest.approx(1 - (1 - 2 * stats.norm.sf(s)) ** n_low)
    np.testing.assert_array_equal(result["ee"].lags[result["ee"].low], [1, 2, 3])
    np.testing.assert_array_equal(result["ue"].lags[result["ue"].low], np.arange(-3, 4))


# ------------------------------------------------------------------ error rates
def _null_trials(n_inputs, n_per_input, n, seed):
    """Correlation tests of white Gaussian residuals independent of a coloured input.

    Each input record (random steps held 1-4 s) is used with `n_per_input` independent
    residual records: the tests' rates hold conditionally on the input, and the
    Monte-Carlo null of the input's tests is then computed once per input.
    """
    rng = np.random.default_rng(seed)
    results = []
    for _ in range(n_inputs):
        u = random_steps(n, DT, hold_min=1.0, hold_max=4.0, rng=rng)
        yhat = 21.0 + signal.lfilter([0.05], [1, -0.95], u - 2.0)  # any function of u
        for _ in range(n_per_input):
            e = 0.01 * rng.standard_normal(n)
            results.append(correlation_tests(e, u, y=yhat + e))
    return results


@pytest.fixture(scope="module")
def null_results():
    return _null_trials(100, 3, 1000, seed=10)


def test_per_lag_exceedance_rate_is_nominal(null_results):
    """Each test's per-lag rate is 5 %, within 4 standard errors over the trials."""
    n = null_results[0].n_samples
    z = null_results[0].z
    for name in CORRELATION_TESTS:
        t0 = null_results[0][name]
        taus = np.abs(t0.lags[t0.counted])
        # the sum over N - |tau| pairs has variance (N - |tau|) / N**2: exact expectation
        expected = np.mean(2 * stats.norm.sf(z * np.sqrt(n / (n - taus))))
        rates = np.array([r[name].n_outside / r[name].n_counted for r in null_results])
        se = rates.std(ddof=1) / math.sqrt(rates.size)  # valid for correlated lags too
        assert abs(rates.mean() - expected) <= 4 * se + 1e-3, (name, rates.mean(), se)
        assert 0.04 < expected <= 0.05


def test_verdict_false_rejection_rate_at_most_alpha(null_results):
    n_trials = len(null_results)
    # reject 'rate <= alpha' only if the count is beyond the 99.9 % binomial quantile
    limit = stats.binom.ppf(0.999, n_trials, 0.05)
    for name in CORRELATION_TESTS:
        rejections = sum(r[name].verdict == "failed" for r in null_results)
        assert rejections <= limit, (name, rejections, limit)
    overall = sum(r.verdict == "failed" for r in null_results)
    assert overall <= limit
    assert all(r.n_samples >= r.min_samples for r in null_results)  # so none insufficient


def test_plain_binomial_verdict_would_be_wrong_for_coloured_inputs(null_results):
    """Why phi_ue uses the correlated null: neighbouring lags leave the band together."""
    q = stats.binom.ppf(0.95, 51, 0.05)
    naive = np.mean([r["ue"].n_outside > q for r in null_results])
    assert null_results[0]["ue"].null == "correlated"
    assert null_results[0]["ue"].threshold > q
    assert naive > 0.09  # measured 0.17 over 4000 trials (benchmarks/bench_validation.py)


# ------------------------------------------- the verdict: power, low lags, short records
def _ar1(phi, n, rng, burn=200):
    return 0.01 * signal.lfilter([1.0], [1.0, -phi], rng.standard_normal(n + burn))[burn:]


@pytest.fixture(scope="module")
def fixed_input():
    """One input record (holds 1-4 s): its Monte-Carlo null is computed once per length."""
    return random_steps(1000, DT, hold_min=1.0, hold_max=4.0, rng=60)


def test_ar1_residuals_are_rejected(fixed_input):
    """Power against truth: AR(1) residuals with phi = 0.3 at N = 1000 (phi_ee(1) = 0.3,
    13 standard errors out); the count alone rejects them in about a third of records."""
    rng = np.random.default_rng(61)
    results = [correlation_tests(e, fixed_input, y=21.0 + e)
               for e in (_ar1(0.3, 1000, rng) for _ in range(20))]
    assert all(r["ee"].verdict == "failed" and "low lags" in r["ee"].rejected_by
               for r in results)
    assert all(r.verdict == "failed" for r in results)


def test_lag1_lag2_case_of_the_best_model_fails(fixed_input):
    """Issue 10: on its 360-sample test record the 5-s model's residual has
    phi_ee(1) = 0.20 and phi_ee(2) = 0.13, the only lags outside the band: 2 of 25,
    within the count's bound (3 at alpha, 4 at alpha / 3), and it used to pass. An MA(2)
    residual with those correlations (seed chosen to reproduce them) must fail."""
    theta = [0.18525133, 0.13689767]  # MA(2) with rho(1) = 0.20, rho(2) = 0.13
    w = np.random.default_rng(1192).standard_normal(362)
    e = 0.01 * signal.lfilter([1.0, *theta], [1.0], w)[2:]
    u = fixed_input[:360]
    result = correlation_tests(e, u, y=21.0 + e)
    t = result["ee"]
    np.testing.assert_allclose(t.values[1:3], [0.20, 0.13], atol=0.005)
    np.testing.assert_array_equal(t.lags_outside, [1, 2])
    assert t.n_outside <= stats.binom.ppf(0.95, 25, 0.05) <= t.threshold  # the old pass
    assert t.verdict == "failed" and not t.passed
    assert t.rejected_by[0] == "low lags" and t.p_low <= 0.05 / 3
    assert result.verdict == "failed" and "ee" in result.failed
    assert "FAIL (low lags" in result.summary()


def test_minimum_samples_has_the_stated_power(fixed_input):
    """At N_min of ee the test detects AR(1) residuals with phi = MIN_EFFECT = 0.2 with
    probability at least MIN_POWER = 0.8 (measured 0.81 over 4000 trials)."""
    n = correlation_min_samples(test="ee")
    assert n == 341
    c = stats.norm.isf((1 - (1 - 0.05 / 3) ** (1 / 3)) / 2)  # Sidak, 3 low lags
    # phi_ee(1) ~ N(0.2 - 1.8 / N, 0.96 / N) reaches c with probability 0.8 at N_min
    mean, sd = MIN_EFFECT - (1 + 4 * MIN_EFFECT) / n, math.sqrt((1 - MIN_EFFECT**2) / n)
    assert stats.norm.sf(c / math.sqrt(n), mean, sd) == pytest.approx(MIN_POWER, abs=2e-3)
    rng = np.random.default_rng(62)
    u = fixed_input[:n]
    rejected = [correlation_tests(e, u)["ee"].verdict == "failed"
                for e in (_ar1(MIN_EFFECT, n, rng) for _ in range(100))]
    # 100 trials at power >= 0.8: fewer than 70 rejections has probability < 0.01
    assert sum(rejected) >= stats.binom.ppf(0.01, 100, 0.8)


@pytest.mark.parametrize("test, expected", [
    ("ee", 341), ("e_eu", 358), ("ye_e2", 382), ("ue", 391), ("u2_e2", 391), (None, 504),
])
def test_minimum_samples_values(test, expected):
    assert correlation_min_samples(test=test) == expected
    assert correlation_min_samples(test=test, max_lag=3) == expected  # only |tau| <= 3
    assert correlation_min_samples(test=test, alpha=0.01) > expected


def test_short_records_are_insufficient_not_passed(fixed_input):
    """White residuals: below a test's N_min its verdict is 'insufficient data', from
    N_min on 'passed'; the overall verdict needs the family-wise minimum (504)."""
    rng = np.random.default_rng(63)
    e = 0.01 * rng.standard_normal(1000)
    n_ee, n_all = correlation_min_samples(test="ee"), correlation_min_samples()
    below = correlation_tests(e[:n_ee - 1], fixed_input[:n_ee - 1], y=21 + e[:n_ee - 1])
    assert below["ee"].verdict == "insufficient data" and not below["ee"].passed
    assert below["ee"].min_samples == n_ee and below["ee"].n_samples == n_ee - 1
    assert below.verdict == "insufficient data" and not below.passed
    assert below.failed == () and set(below.insufficient) == set(CORRELATION_TESTS)
    assert "insufficient data (N < 341)" in below.summary()
    middle = correlation_tests(e[:400], fixed_input[:400], y=21 + e[:400])
    assert middle.n_passed == 7 and middle.verdict == "insufficient data"
    assert middle.min_samples == n_all
    enough = correlation_tests(e[:n_all], fixed_input[:n_all], y=21 + e[:n_all])
    assert enough.verdict == "passed" and enough.passed and enough.n_passed == 7
    # a rejection is a failure whatever N: the short AR(1) record fails
    ar = _ar1(0.6, 120, rng)
    short = correlation_tests(ar, fixed_input[:120])
    assert short["ee"].verdict == "failed" and short.verdict == "failed"


@pytest.mark.slow
@pytest.mark.parametrize("n", [360, 3000])
def test_false_rejection_rate_at_other_lengths(n):
    """As test_verdict_false_rejection_rate_at_most_alpha, near N_min and longer."""
    results = _null_trials(100, 4, n, seed=11)
    limit = stats.binom.ppf(0.999, len(results), 0.05)
    for name in CORRELATION_TESTS:
        assert sum(r[name].verdict == "failed" for r in results) <= limit, name
    assert sum(r.verdict == "failed" for r in results) <= limit


# ------------------------------------------------------ adequate and inadequate models
def test_adequate_model_passes(standard_record):
    """The true plant output with white measurement noise: residual = noise."""
    rng = np.random.default_rng(20)
    y_true = standard_record.y[:, 0]
    u = standard_record.u[:, 0]
    passed = []
    for _ in range(40):
        noise = 0.01 * rng.standard_normal(y_true.size)
        passed.append(correlation_tests(noise, u, y=y_true + noise).passed)
    # family-wise level 0.05: at least 95 % should pass; allow the binomial 0.1 % tail
    assert sum(passed) >= stats.binom.ppf(0.001, 40, 0.95)


def test_validate_model_on_the_oracle(standard_record):
    rng = np.random.default_rng(21)
    noisy = standard_record.with_noise(0.01, rng)
    model = OracleModel(standard_record.y[:, 0])
    result = validate_model(model, {"training": noisy}, k=7)
    assert result.correlation["training"].passed
    for kind in ("one_step", "k_step", "free_run"):
        s = result.statistics("training", kind)
        assert s.rmse == pytest.approx(0.01, rel=0.1)
        assert s.r2 > 0.999
    p = result.predictions["training"]["k_step"]
    assert p.t[0] == pytest.approx((2 + 7 - 1) * DT)
    assert p.y.size == 2000 - 8


def test_validation_on_a_noisy_copy():
    """Item 4: measurement noise on y. A linear plant with white equation noise and its
    exact ARX pass on the record; on a copy with white noise on y (sigma 0.01, as much
    as the equation noise) the one-step residual is w(t) + v(t) - 0.9 v(t-1), with
    phi_ee(1) = -0.9 / 2.81: ee fails, and the result records the noise level."""
    rng = np.random.default_rng(47)
    n = 3000
    u = random_steps(n, DT, hold_min=0.2, hold_max=2.0, rng=rng)
    w = 0.01 * rng.standard_normal(n)
    y = np.zeros(n)
    for t in range(1, n):
        y[t] = 0.9 * y[t - 1] + 0.2 * u[t - 1] + w[t]
    record = IODataset(u=u, y=y, dt=DT)
    model = LinearARX(n_output_lags=1, n_input_lags=1).fit(u, y, DT)
    noisy = record.with_noise(0.01, rng)
    result = validate_model(model, {"test": record, "test_noisy": noisy})
    assert result.noise_std == {"test": 0.0, "test_noisy": 0.01}
    clean, measured = result.correlation["test"], result.correlation["test_noisy"]
    assert clean.verdict == "passed" and clean.n_samples == n - 1
    assert measured.verdict == "failed" and measured["ee"].verdict == "failed"
    assert measured["ee"].values[1] == pytest.approx(-0.9 / 2.81, abs=0.05)
    assert "test_noisy: one-step residuals (measurement noise sigma = 0.01)" \
        in result.summary()
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["noise_std"]["test_noisy"] == 0.01
    assert d["correlation"]["test_noisy"]["verdict"] == "failed"


def test_rk4_batch_matches_plant_simulate():
    u = random_steps(300, DT, hold_min=0.2, hold_max=2.0, rng=0)
    x = CSTR().simulate(X0, u, DT)
    np.testing.assert_allclose(simulate_batch(u[None, :])[0], x[:300, 1], atol=1e-7)


@pytest.fixture(scope="module")
def arx_trials():
    """Linear ARX (na = nb = 2) fits of the nonlinear plant on fast random steps.

    Excitation: levels uniform in [0, 4] held 0.2-2 s (1-10 samples). The plant is slow
    (time constants 18-55 s) against Ts = 0.2 s, so between switches the one-step map is
    nearly linear; the ARX's fixed input gain misses the state-dependent gain
    (Cb1 - Cb)/h only when the input moves. The residual's nonlinear part lives at the
    switches, so the tests' power grows with their number: MATLAB's 5-20 s holds, or
    1-4 s, leave too few in 2000 samples (1-4 s: about 1/3 of trials rejected).
    """
    rng = np.random.default_rng(30)
    n_trials, n = 20, 2000
    U = np.array([random_steps(n, DT, hold_min=0.2, hold_max=2.0, rng=rng)
                  for _ in range(n_trials)])
    Y = simulate_batch(U)
    results = []
    for u, y in zip(U, Y, strict=True):
        model = LinearARX().fit(u, y, DT)
        e = y - model.predict_one_step(u, y)
        m = model.max_lag_
        results.append(correlation_tests(e[m:], u[m:], y=y[m:]))
    return results


def test_linear_arx_fails_a_nonlinear_test(arx_trials):
    failed = [any(not r[n].passed for n in ("e_eu", "u2_e", "u2_e2")) for r in arx_trials]
    assert np.mean(failed) >= 0.9  # measured: 20/20 here (see benchmarks/bench_validation.py)


def test_arx_stand_in_follows_the_contract():
    rng = np.random.default_rng(31)
    u = rng.uniform(0, 4, 300)
    y = np.zeros(300)
    for t in range(2, 300):
        y[t] = 1.2 * y[t - 1] - 0.35 * y[t - 2] + 0.2 * u[t - 1] + 0.1 * u[t - 2]
    model = LinearARX().fit(u, y, DT)
    np.testing.assert_allclose(model.predict_one_step(u, y), y, atol=1e-9)
    np.testing.assert_allclose(model.predict_k_step(u, y, 5), y, atol=1e-9)
    np.testing.assert_allclose(model.simulate(u, y[:2]), y, atol=1e-8)
    result = validate_model(model, IODataset(u=u, y=y + 1e-3 * rng.standard_normal(300),
                                             dt=DT))
    assert result.datasets == ("data",)


# ---------------------------------------------------------------- fit statistics
def test_fit_statistics_against_formulas():
    rng = np.random.default_rng(40)
    y = rng.standard_normal(500) + 3.0
    yhat = y + 0.3 * rng.standard_normal(500) + 0.05
    s = fit_statistics(y, yhat)
    err = y - yhat
    assert s.rmse == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-12)
    assert s.nrmse == pytest.approx(s.rmse / np.std(y), rel=1e-12)
    fit = 100 * (1 - np.linalg.norm(err) / np.linalg.norm(y - y.mean()))
    assert s.fit_percent == pytest.approx(fit, rel=1e-12)
    assert s.r2 == pytest.approx(1 - np.sum(err**2) / np.sum((y - y.mean()) ** 2), rel=1e-12)
    assert s.r2 == pytest.approx(1 - s.nrmse**2, rel=1e-12)
    assert s.max_error == pytest.approx(np.abs(err).max())
    assert s.mean_error == pytest.approx(err.mean())
    perfect = fit_statistics(y, y)
    assert (perfect.rmse, perfect.fit_percent, perfect.r2) == (0.0, 100.0, 1.0)
    mean_only = fit_statistics(y, np.full_like(y, y.mean()))
    assert mean_only.nrmse == pytest.approx(1.0) and mean_only.fit_percent == pytest.approx(0)


def test_validation_of_train_and_test_records():
    rng = np.random.default_rng(41)
    u_all = random_steps(1600, DT, hold_min=0.2, hold_max=2.0, rng=rng)
    y_all = simulate_batch(u_all[None, :])[0] + 1e-3 * rng.standard_normal(1600)
    train = IODataset(u=u_all[:1200], y=y_all[:1200], dt=DT)
    test = IODataset(u=u_all[1200:], y=y_all[1200:], dt=DT)
    model = LinearARX().fit(train.u, train.y, DT)
    result = validate_model(model, {"training": train, "test": test}, k=7)
    assert result.datasets == ("training", "test")
    one = result.statistics("test", "one_step")
    k7 = result.statistics("test", "k_step")
    free = result.statistics("test", "free_run")
    assert one.rmse < k7.rmse  # errors accumulate with the horizon
    assert one.n_samples == 400 - 2 and k7.n_samples == 400 - 8
    assert free.n_samples == 400 - 2
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["statistics"]["test"]["k_step"]["rmse"] == pytest.approx(k7.rmse)
    text = result.summary()
    assert "7-step-ahead" in text and "free-run" in text and "phi_e(eu)" in text


def test_round_trip_and_summary():
    rng = np.random.default_rng(42)
    result = correlation_tests(rng.standard_normal(400), rng.uniform(0, 4, 400),
                               y=rng.standard_normal(400), max_lag=10)
    back = CorrelationTestResult.from_dict(
        json.loads(json.dumps(result.to_dict(), allow_nan=False)))
    assert back.names == result.names and back.passed == result.passed
    for a, b in zip(back, result, strict=True):
        np.testing.assert_array_equal(a.values, b.values)
        np.testing.assert_array_equal(a.lags_outside, b.lags_outside)
        assert (a.threshold, a.p_value, a.passed) == (b.threshold, b.p_value, b.passed)
    assert "phi_u2'e2" in result.summary() and "overall" in result.summary()
    with pytest.raises(KeyError, match="no correlation test"):
        result["nope"]


@pytest.mark.parametrize("phi, n, verdict", [
    (0.0, 600, "passed"), (0.5, 600, "failed"), (0.0, 200, "insufficient data"),
])
def test_verdict_round_trip(phi, n, verdict, fixed_input):
    """Each verdict, N and the parts survive to_dict -> JSON -> from_dict."""
    e = _ar1(phi, n, np.random.default_rng(44))
    result = correlation_tests(e, fixed_input[:n], y=21.0 + e)
    assert result.verdict == verdict
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["verdict"] == verdict and d["n_samples"] == n and d["passed"] == result.passed
    assert all(t["n_samples"] == n and t["verdict"] in VERDICTS for t in d["tests"])
    back = CorrelationTestResult.from_dict(d)
    assert (back.verdict, back.min_samples, back.passed, back.failed, back.insufficient) \
        == (result.verdict, result.min_samples, result.passed, result.failed,
            result.insufficient)
    assert back.summary() == result.summary()
    fields = ("verdict", "n_samples", "min_samples", "low_lag", "low_band", "max_band",
              "p_count", "p_low", "p_max", "p_value", "alpha", "threshold", "null",
              "rejected_by", "passed", "verdict_text")
    for a, b in zip(back, result, strict=True):
        assert [getattr(a, f) for f in fields] == [getattr(b, f) for f in fields]
        np.testing.assert_array_equal(a.counted, b.counted)
        assert CorrelationTest.from_dict(b.to_dict()).to_dict() == b.to_dict()


@pytest.mark.parametrize("make, match", [
    (lambda d: {**d, "verdict": "pass"}, r"`verdict` must be one of \('passed'"),
    (lambda d: {**d, "tests": [{**d["tests"][0], "verdict": "ok"}]},
     r"`verdict` must be one of .*got 'ok'"),
])
def test_from_dict_errors(make, match):
    rng = np.random.default_rng(45)
    d = correlation_tests(rng.standard_normal(400), rng.uniform(0, 4, 400)).to_dict()
    with pytest.raises(ValueError, match=match):
        CorrelationTestResult.from_dict(make(d))


@pytest.mark.parametrize("kwargs, exc, match", [
    ({"test": "nope"}, ValueError, r"`test` must be one of \('ee', 'ue'.*got 'nope'"),
    ({"test": "ye_u2", "with_output": False}, ValueError, r"`test` must be one of"),
    ({"alpha": 1.5}, ValueError, r"`alpha` must lie strictly between 0 and 1"),
    ({"alpha": "0.05"}, TypeError, r"`alpha` must be a real number"),
    ({"max_lag": 0}, ValueError, r"`max_lag` must be an integer >= 1"),
    ({"max_lag": 2.0}, TypeError, r"`max_lag` must be an integer"),
])
def test_correlation_min_samples_errors(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        correlation_min_samples(**kwargs)


def test_plots_are_labelled(standard_record):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(43)
    result = validate_model(OracleModel(standard_record.y[:, 0]),
                            {"training": standard_record.with_noise(0.01, rng),
                             "test": standard_record.with_noise(0.01, rng)})
    fig = result.plot_correlations("test")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 7
    assert all(ax.get_xlabel() and ax.get_ylabel() and ax.get_title() for ax in axes)
    tests = result.correlation["test"]
    for ax, t in zip(axes, tests, strict=True):  # each panel names its test's verdict
        assert ax.get_title().endswith(f" - {t.verdict_text}")
    assert fig.get_suptitle().endswith(tests.verdict_text)
    plt.close(fig)
    # a failed and an insufficient verdict, as they read in the titles
    rng = np.random.default_rng(46)
    e = _ar1(0.0, 300, rng)
    e[1:] += 0.6 * e[:-1]
    short = correlation_tests(e, standard_record.u[:300, 0], y=standard_record.y[:300, 0])
    fig = short.plot()
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert "FAIL (low lags" in titles[0]
    assert any("insufficient data (N < 391)" in title for title in titles)
    plt.close(fig)
    for kind in ("one_step", "k_step", "free_run"):
        fig = result.plot(kind)
        assert len(fig.axes) == 4
        assert all(ax.get_ylabel() for ax in fig.axes)
        assert fig.axes[0].get_legend() is not None
        plt.close(fig)


# -------------------------------------------------------------------- bad inputs
_RNG = np.random.default_rng(50)
_E = _RNG.standard_normal(200)
_U = _RNG.uniform(0, 4, 200)
_NAN = _E.copy()
_NAN[7] = np.nan


@pytest.mark.parametrize("args, kwargs, exc, match", [
    ((_E, _U[:150]), {}, ValueError, r"`u` must have the same length as `residuals`"),
    ((_E, _U), {"y": _U[:10]}, ValueError, r"`y` must have the same length"),
    ((_E[:50], _U[:50]), {}, ValueError, r"at least 4 \(max_lag \+ 1\) = 104 samples"),
    ((_E, _U), {"max_lag": 60}, ValueError, r"at least .* = 244 samples"),
    ((_NAN, _U), {}, ValueError, r"`residuals` must be finite"),
    ((_E, np.where(_U > 3, np.inf, _U)), {}, ValueError, r"`u` must be finite"),
    ((np.zeros(200), _U), {}, ValueError, r"`residuals` must not be constant"),
    ((_E, np.full(200, 2.0)), {}, ValueError, r"`u` must not be constant"),
    ((_E, np.where(_U > 2, 1.0, -1.0)), {}, ValueError, r"`u\*\*2` must not be constant"),
    ((_E, _U), {"y": np.ones(200)}, ValueError, r"`y` must not be constant"),
    ((_E, _U), {"y": 1 / _E}, ValueError, r"`y \* residuals` must not be constant"),
    ((_E, _U), {"max_lag": 2.5}, TypeError, r"`max_lag` must be an integer"),
    ((_E, _U), {"max_lag": 0}, ValueError, r"`max_lag` must be an integer >= 1"),
    ((_E, _U), {"confidence": 1.0}, ValueError, r"`confidence` must lie strictly"),
    ((_E, _U), {"alpha": 0}, ValueError, r"`alpha` must lie strictly"),
    ((_E.reshape(50, 4), _U), {}, ValueError, r"`residuals` must have shape"),
])
def test_correlation_tests_errors(args, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        correlation_tests(*args, **kwargs)


@pytest.mark.parametrize("args, exc, match", [
    ((_E, _U[:20], [0]), ValueError, r"`a` and `b` must have the same length"),
    ((_E, _U, [0, 200]), ValueError, r"\|tau\| < n_samples = 200"),
    ((_E, _U, [0.5]), TypeError, r"`lags` must be a 1-D array of integers"),
    ((_E, np.ones(200), [0]), ValueError, r"`b` must not be constant"),
])
def test_correlation_errors(args, exc, match):
    with pytest.raises(exc, match=match):
        correlation(*args)


@pytest.mark.parametrize("y, yhat, match", [
    (_E, _E[:-1], r"`yhat` must have the same length as `y`"),
    (np.ones(10), np.ones(10), r"`y` must not be constant"),
    (_E, _NAN, r"`yhat` must be finite"),
    ([1.0], [1.0], r"at least 2 samples"),
])
def test_fit_statistics_errors(y, yhat, match):
    with pytest.raises(ValueError, match=match):
        fit_statistics(y, yhat)


class _Diverging(OracleModel):
    def simulate(self, u, y_init):
        out = super().simulate(u, y_init)
        out[100:] = np.inf
        return out


class _NaNOneStep(OracleModel):
    def predict_one_step(self, u, y):
        out = super().predict_one_step(u, y)
        out[50] = np.nan
        return out


class _WrongShape(OracleModel):
    def predict_one_step(self, u, y):
        return super().predict_one_step(u, y)[:-1]


def test_diverging_free_run_is_reported_not_raised(standard_record):
    result = validate_model(_Diverging(standard_record.y[:, 0]),
                            standard_record.with_noise(0.01, 0))
    free = result.predictions["data"]["free_run"]
    assert free.diverged and free.statistics.rmse == math.inf
    assert not result.predictions["data"]["one_step"].diverged
    assert "diverged" in result.summary()
    d = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert d["statistics"]["data"]["free_run"]["rmse"] is None


def test_validate_model_errors(standard_record):
    y = standard_record.y[:, 0]
    with pytest.raises(TypeError, match=r"NARX contract .* lacks predict_k_step, simulate"):
        validate_model(type("M", (), {"max_lag_": 2, "predict_one_step": None})(),
                       standard_record)
    with pytest.raises(TypeError, match=r"must be an IODataset"):
        validate_model(OracleModel(y), {"training": np.zeros(10)})
    with pytest.raises(ValueError, match=r"empty mapping"):
        validate_model(OracleModel(y), {})
    with pytest.raises(ValueError, match=r"dt = 0.3 s\) must equal the model's dt_"):
        validate_model(OracleModel(y), IODataset(u=standard_record.u,
                                                 y=standard_record.y, dt=0.3))
    with pytest.raises(ValueError, match=r"longer than max_lag_ \+ k - 1 = 8"):
        validate_model(OracleModel(y[:8]), IODataset(u=standard_record.u[:8],
                                                     y=standard_record.y[:8], dt=DT))
    with pytest.raises(ValueError, match=r"predict_one_step returned NaN or inf"):
        validate_model(_NaNOneStep(y), standard_record)
    with pytest.raises(ValueError, match=r"predict_one_step must return shape"):
        validate_model(_WrongShape(y), standard_record.with_noise(0.01, 0))
    with pytest.raises(ValueError, match=r"`k` must be an integer >= 1"):
        validate_model(OracleModel(y), standard_record, k=0)


@pytest.mark.parametrize("call, kwargs, match", [
    ("correlation_tests", {"max_lag": 1001},
     r"`max_lag` must be an integer 1 <= n <= 1000 \(larger values cannot run"),
    ("correlation_tests", {"max_lag": 10**12}, r"`max_lag` must be an integer 1 <= n <= 1000"),
    ("correlation_tests", {"max_lag": 100},
     r"= 404 samples for max_lag = 100; got 200; max_lag may be at most 49 for these 200"),
    ("validate_model", {"k": 10_001}, r"`k` must be an integer 1 <= n <= 10000"),
    ("validate_model", {"k": 10**9}, r"`k` must be an integer 1 <= n <= 10000"),
    ("validate_model", {"max_lag": 10**6}, r"`max_lag` must be an integer 1 <= n <= 1000"),
])
def test_bounds_that_protect_the_machine(call, kwargs, match, standard_record):
    with pytest.raises(ValueError, match=match):
        if call == "correlation_tests":
            correlation_tests(_E, _U, **kwargs)
        else:
            validate_model(OracleModel(standard_record.y[:, 0]), standard_record, **kwargs)


def test_plot_kind_is_checked(standard_record):
    result = validate_model(OracleModel(standard_record.y[:, 0]),
                            standard_record.with_noise(0.01, 0))
    with pytest.raises(ValueError, match=r"`kind` must be one of \('one_step'"):
        result.plot("two_step")
    with pytest.raises(KeyError, match=r"no record 'test'; the records are \('data',\)"):
        result.plot_correlations("test")


def test_import_does_not_draw():
    """Computing apart from drawing: cstrctl.validation does not import matplotlib."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import cstrctl

    root = str(Path(cstrctl.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    code = ("import sys, cstrctl.validation; "
            "print(sorted(m for m in ('matplotlib', 'sklearn') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, check=True,
                         capture_output=True, text=True).stdout
    assert out.strip() == "[]"


# ---------------------------------------------------------------------------- CLI
def test_cli_validate(tmp_path, capsys):
    import warnings

    from cstrctl.cli import main
    from cstrctl.narx import NARXModel

    train = generate_identification_data(IdentificationConfig(n_samples=400, seed=5))
    test = generate_identification_data(IdentificationConfig(n_samples=300, seed=6))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = NARXModel(hidden_layer_size=2, init_max_iter=5, max_nfev=3,
                          random_state=0).fit(train)
    model.save(tmp_path / "model.npz")
    train.save(tmp_path / "train.npz")
    test.save(tmp_path / "test.npz")
    out_json = tmp_path / "validation.json"
    code = main(["validate", "--model", str(tmp_path / "model.npz"), "--data",
                 str(tmp_path / "train.npz"), str(tmp_path / "test.npz"), "--k", "5",
                 "--json", str(out_json)])
    assert code == 0
    out = capsys.readouterr().out
    assert "5-step-ahead" in out and "phi_u2'e2" in out and "overall" in out
    d = json.loads(out_json.read_text())
    assert set(d["statistics"]) == {"train", "test"} and d["k"] == 5
    assert d["correlation"]["test"]["n_samples"] == 300 - 2

    code = main(["validate", "--model", str(tmp_path / "missing.npz"), "--data",
                 str(tmp_path / "test.npz")])
    assert code == 2
    assert "cstrctl validate: error" in capsys.readouterr().err


@pytest.mark.parametrize("max_lag", [1, 5, 25, 40])
def test_min_residuals_is_the_shortest_record_the_tests_accept(max_lag):
    n = min_residuals(max_lag)
    rng = np.random.default_rng(max_lag)
    e, u = rng.standard_normal(n), rng.uniform(0, 4, n)
    assert len(correlation_tests(e, u, max_lag=max_lag)) == 5  # the tests without y
    with pytest.raises(ValueError, match=f"= {n} samples"):
        correlation_tests(e[:-1], u[:-1], max_lag=max_lag)

"""Power study of the correlation tests' verdict: which rule rejects structured residuals.

Run ``nice python benchmarks/bench_verdict_power.py`` from the repository root (about
ten minutes on a shared 2-core machine; ``--quick`` for a smoke run, ``--trials``,
``--null-trials`` and ``--min-n-trials`` for more, ``--best`` to add the fitted best
recipe, ``--all-rules`` for more rule variants). Prints

1. false rejections of an adequate model for every rule, per test and overall, at each
   N, against the binomial 99 % upper limit of a rate of ``alpha``;
2. power: the rejection rate of the overall verdict for every rule and scenario;
3. which tests fail, for the package's rule, at N = 1000;
4. the minimum N: power of the package's rule on AR(1) residuals with ``phi = 0.2``
   around :func:`cstrctl.validation.correlation_min_samples`.

Every rule is computed from the same :func:`cstrctl.validation.correlation_tests`
values; each test's verdict is at level ``alpha = 0.05`` and the overall verdict rejects
when any test's p-value is at most ``alpha / n_tests`` (Bonferroni), as in the package.
Rules with several parts split ``alpha`` equally between them (the test's p-value is
``k min(p_parts)``). The package's rule (``count+low3+max``) is recomputed here from its
parts with this file's own nulls, beside the package's verdicts (``package``).

Parts of a rule (``sqrt(N) phi(tau)`` is standard normal per lag under the null):

* ``count`` -- the number of counted lags outside the band ``+-z/sqrt(N)``, against its
  binomial or Monte-Carlo null (the rule of cstrctl before issue 10);
* ``lowM`` -- ``max sqrt(N) |phi(tau)|`` over the counted lags with ``|tau| <= M``;
* ``max`` -- the same over every counted lag;
* ``Q`` -- the portmanteau ``Q = N (N + 2) sum phi(tau)**2 / (N - |tau|)`` over every
  counted lag: Ljung-Box on ``phi_ee`` (what statsmodels' ``acorr_ljungbox`` computes),
  and its analogue for the cross-correlation tests.

For tests whose both signals are white under the null (``ee``, ``e_eu``, ``ye_e2``) the
nulls are exact (binomial, Sidak, chi-squared); for tests with a coloured input signal
(``ue``, ``u2_e``, ``u2_e2``, ``ye_u2``) they come from 10 000 draws of ``N(0, R)``,
``R_ij = rho(tau_i - tau_j)`` with ``rho`` the coloured signal's autocorrelation, as in
:mod:`cstrctl.validation._nulls`.

Scenarios (each trial one record; the shorter N are its first N samples):

* ``white`` -- adequate model: white Gaussian residuals, random steps held 1-4 s at
  0.2 s, as in the null tests of ``tests/test_validation.py``;
* ``AR(1) phi``, ``MA(1) theta`` -- the same input, structured residuals; ``slow mode``
  -- white plus an AR(1) component of coefficient 0.98 with 10 % of the variance
  (structure spread over every lag);
* ``ARX(2,2) CSTR`` -- one-step residuals of a least-squares linear ARX of the CSTR
  (fitted once on 20 000 noise-free samples, holds 1-4 s), on new records;
* ``NARX nb=4, 5 s`` -- the best recipe's network (7 tanh, 2 output lags, 5-s sample
  time) with 4 input lags instead of 40 (too short an input memory), fitted once on
  the best recipe's record, on new MATLAB-style records (``--best``: 40 lags);
* ``... sigma=0.01`` -- the same with white measurement noise on ``Cb``, and the exact
  plant as a one-step predictor (true level ``h``, measured ``Cb``): the best possible
  model of the process, whose residual with output noise is ``v(t) - a v(t-1)``.
"""

from __future__ import annotations

import argparse
import functools
import math
import time
import warnings

import numpy as np
from _cstr_reference import DT, arx_regressors, rk4, simulate_states
from scipy import signal, stats
from threadpoolctl import threadpool_limits

from cstrctl.data import IdentificationConfig, decimate_io, generate_identification_data
from cstrctl.excitation import random_steps
from cstrctl.narx import BEST_DATA, BEST_PARAMS, NARXModel
from cstrctl.plant import CSTR
from cstrctl.validation import (
    CORRELATION_TESTS,
    correlation,
    correlation_min_samples,
    correlation_tests,
)
from cstrctl.validation.verdict import MIN_EFFECT, MIN_POWER

ALPHA = 0.05
N_DRAWS = 10_000
NULL_SEED = 20240610
PARTS = ("count", "low1", "low3", "low5", "max", "Q")
#: The rules of the main table; the package's rule (count+low3+max) is its last column,
#: recomputed here from the parts as a check of cstrctl.validation.
RULES = {
    "count": ("count",),
    "count+low3": ("count", "low3"),
    "max": ("max",),
    "Q": ("Q",),
    "count+Q": ("count", "Q"),
    "count+low3+max": ("count", "low3", "max"),
}
#: More variants, printed with --all-rules.
MORE_RULES = {
    "count+low1": ("count", "low1"),
    "count+low5": ("count", "low5"),
    "count+max": ("count", "max"),
    "low3+max": ("low3", "max"),
}
# the coloured signal of each test with a coloured null (see cstrctl.validation.billings)
COLOURED = {"ue": "u", "u2_e": "u2", "u2_e2": "u2", "ye_u2": "u2"}


# ------------------------------------------------------------------ the candidate rules
def _low_mask(lags, m):
    return np.abs(lags) <= m


@functools.lru_cache(maxsize=1)
def _standard_draws(n_lags):
    return np.random.default_rng(NULL_SEED).standard_normal((N_DRAWS, n_lags))


@functools.lru_cache(maxsize=64)
def _mc_null(rho_key, lags_key):
    """Sorted null draws of every part's statistic for Z ~ N(0, R) over the lags."""
    rho, lags = np.asarray(rho_key), np.asarray(lags_key)
    R = rho[np.abs(lags[:, None] - lags[None, :])]
    w, V = np.linalg.eigh(R)
    root = V * np.sqrt(np.clip(w, 0.0, None))
    z = _standard_draws(lags.size) @ root.T
    az = np.abs(z)
    out = {"max": np.sort(az.max(axis=1)), "Q": np.sort((z**2).sum(axis=1))}
    for m in (1, 3, 5):
        out[f"low{m}"] = np.sort(az[:, _low_mask(lags, m)].max(axis=1))
    return out


def _mc_sf(draws, value):
    """P(statistic >= value) from sorted draws."""
    return (draws.size - np.searchsorted(draws, value, side="left")) / draws.size


def part_pvalues(test, n, rho):
    """p-value of each part of the rules for one CorrelationTest.

    `rho` is the autocorrelation of the test's coloured signal (lags 0..span), or None.
    """
    lags = test.lags[test.counted]
    r = test.values[test.counted]
    s = math.sqrt(n) * np.abs(r)
    q = float(np.sum(n * (n + 2) * r**2 / (n - np.abs(lags))))
    p = {"count": count_pvalue(test)}
    if rho is None:
        for m in (1, 3, 5):
            low = _low_mask(lags, m)
            p[f"low{m}"] = float(-np.expm1(low.sum() * np.log1p(
                -2 * stats.norm.sf(s[low].max()))))
        p["max"] = float(-np.expm1(lags.size * np.log1p(-2 * stats.norm.sf(s.max()))))
        p["Q"] = float(stats.chi2.sf(q, lags.size))
        return p
    key = tuple(np.round(rho, 3).tolist())
    null = _mc_null(key, tuple(lags.tolist()))  # R depends on lag differences only
    for m in (1, 3, 5):
        p[f"low{m}"] = _mc_sf(null[f"low{m}"], s[_low_mask(lags, m)].max())
    p["max"] = _mc_sf(null["max"], s.max())
    p["Q"] = _mc_sf(null["Q"], q)
    return p


def count_pvalue(test):
    """P(C >= n_outside) of the count of lags outside the band (the package's)."""
    return float(test.p_count)


def verdicts(e, u, y):
    """Per rule: (set of tests rejected at alpha, overall rejected); the package's
    verdicts under 'package', 'insufficient' the tests reported as insufficient data."""
    result = correlation_tests(e, u, y=y, alpha=ALPHA)
    n = result.n_samples
    span = 2 * result.max_lag
    rhos = {"u": correlation(u, u, np.arange(span + 1)),
            "u2": correlation(u**2, u**2, np.arange(span + 1))}
    parts = {}
    for t in result:
        rho = rhos[COLOURED[t.name]] if t.null == "correlated" else None
        if rho is not None:
            rho = rho[:int(np.ptp(t.lags[t.counted])) + 1]
        parts[t.name] = part_pvalues(t, n, rho)
    out = {}
    n_tests = len(result)
    for rule, used in {**RULES, **MORE_RULES}.items():
        p = {name: min(1.0, len(used) * min(pp[k] for k in used))
             for name, pp in parts.items()}
        out[rule] = ({name for name, v in p.items() if v <= ALPHA},
                     any(v <= ALPHA / n_tests for v in p.values()))
    out["package"] = (set(result.failed), result.verdict == "failed")
    out["insufficient"] = (set(result.insufficient),
                           result.verdict == "insufficient data")
    return out


# ------------------------------------------------------------------------- scenarios
def arx_fit(u, y, na=2, nb=2):
    X, target, _ = arx_regressors(u, y, na, nb)
    theta, *_ = np.linalg.lstsq(X, target, rcond=None)
    return theta


def arx_residuals(theta, u, y, na=2, nb=2):
    X, target, m = arx_regressors(u, y, na, nb)
    return target - X @ theta, u[m:], target


class Synthetic:
    """White, AR(1) or MA(1) residuals with the null tests' input (holds 1-4 s)."""

    def __init__(self, kind, coef=0.0, per_input=4):
        self.kind, self.coef, self.per_input = kind, coef, per_input
        self.label = {"white": "white (adequate)", "ar": f"AR(1) phi={coef:g}",
                      "ma": f"MA(1) theta={coef:g}",
                      "slow": f"slow mode {100 * coef:g} % var"}[kind]

    def records(self, n_trials, n, rng):
        for i in range(n_trials):
            if i % self.per_input == 0:  # the tests' rates hold conditionally on u
                u = random_steps(n, DT, hold_min=1.0, hold_max=4.0, rng=rng)
                yhat = 21.0 + signal.lfilter([0.05], [1, -0.95], u - 2.0)
            w = rng.standard_normal(n + 200)
            if self.kind == "ar":
                w = signal.lfilter([1.0], [1.0, -self.coef], w)
            elif self.kind == "ma":
                w = signal.lfilter([1.0, self.coef], [1.0], w)
            elif self.kind == "slow":  # a missed slow mode: AR(1) 0.98, small variance
                slow = signal.lfilter([1.0], [1.0, -0.98], rng.standard_normal(n + 200))
                w = math.sqrt(1 - self.coef) * w + math.sqrt(self.coef * (1 - 0.98**2)) * slow
            e = 0.01 * w[200:]
            yield e, u, yhat + e


class ARXScenario:
    label = "ARX(2,2) CSTR"

    def __init__(self, noise=0.0):
        rng = np.random.default_rng(5)
        u = random_steps(20_000, DT, hold_min=1.0, hold_max=4.0, rng=rng)
        self.theta = arx_fit(u, simulate_states(u[None])[0, :, 1])
        self.noise = noise
        if noise:
            self.label = f"ARX(2,2) CSTR sigma={noise:g}"

    def records(self, n_trials, n, rng):
        U = np.array([random_steps(n + 2, DT, hold_min=1.0, hold_max=4.0, rng=rng)
                      for _ in range(n_trials)])
        Y = simulate_states(U)[:, :, 1] + self.noise * rng.standard_normal(U.shape)
        for u, y in zip(U, Y, strict=True):
            yield arx_residuals(self.theta, u, y)


class ExactPlant:
    """The plant as one-step predictor: RK4 from (true h, measured Cb), noisy Cb."""

    def __init__(self, noise):
        self.noise = noise
        self.label = f"exact plant sigma={noise:g}"

    def records(self, n_trials, n, rng):
        plant = CSTR()
        U = np.array([random_steps(n + 1, DT, hold_min=1.0, hold_max=4.0, rng=rng)
                      for _ in range(n_trials)])
        X = simulate_states(U)
        Y = X[:, :, 1] + self.noise * rng.standard_normal(U.shape)
        start = np.stack([X[:, :-1, 0], Y[:, :-1]], axis=-1).reshape(-1, 2)
        pred = rk4(plant, start, U[:, :-1].ravel(), DT / 4, 4)[:, 1].reshape(n_trials, n)
        for u, y, yhat in zip(U, Y, pred, strict=True):
            yield y[1:] - yhat, u[1:], y[1:]


class NARXScenario:
    """A NARX at 5 s with 4 input lags (the best recipe has 40), fitted once."""

    def __init__(self, n_input_lags=4, noise=0.0, model=None):
        if model is None:
            train = generate_identification_data(IdentificationConfig(**BEST_DATA))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model = NARXModel(**{**BEST_PARAMS, "n_input_lags": n_input_lags},
                                  random_state=0).fit(train)
        self.model, self.noise = model, noise
        self.label = f"NARX nb={model.n_input_lags}, 5 s" + \
            (f" sigma={noise:g}" if noise else "")

    def records(self, n_trials, n, rng):
        m = self.model.max_lag_
        factor = self.model.sample_time_multiple
        for _ in range(n_trials):
            seed = int(rng.integers(1_000_000))
            data = generate_identification_data(IdentificationConfig(
                n_samples=factor * (n + m), seed=seed))
            u, y = decimate_io(data.u[:, 0], data.y[:, 0], factor)
            y = y + self.noise * rng.standard_normal(y.size)
            e = y - self.model.predict_one_step(u, y)
            yield e[m:], u[m:], y[m:]


# --------------------------------------------------------------------------- running
def run(scenario, n_trials, sizes, seed):
    """Rejection rates {N: {rule: (per-test rates dict, overall rate)}}."""
    rng = np.random.default_rng(seed)
    keys = (*RULES, *MORE_RULES, "package", "insufficient")
    counts = {n: {rule: [dict.fromkeys(CORRELATION_TESTS, 0), 0] for rule in keys}
              for n in sizes}
    for e, u, y in scenario.records(n_trials, max(sizes), rng):
        for n in sizes:
            for rule, (rejected, overall) in verdicts(e[:n], u[:n], y[:n]).items():
                for name in rejected:
                    counts[n][rule][0][name] += 1
                counts[n][rule][1] += overall
    return {n: {rule: ({k: v / n_trials for k, v in c[0].items()}, c[1] / n_trials)
                for rule, c in per.items()} for n, per in counts.items()}


def print_false_rejections(rates, n_trials, rules):
    limit = stats.binom.ppf(0.99, n_trials, ALPHA) / n_trials
    print(f"1. False rejections of an adequate model (white residuals, random steps 1-4 s "
          f"at 0.2 s), {n_trials} trials per N.\n   Cell: largest per-test rate over "
          f"the 7 tests / overall rate; alpha = {ALPHA}, binomial 99 % upper limit "
          f"{limit:.3f}.")
    print(f"   {'N':>6}" + "".join(f"{r:>16}" for r in rules))
    worst = {}
    for n, per in rates.items():
        cells = []
        for rule in rules:
            tests, overall = per[rule]
            worst[rule] = max(worst.get(rule, 0.0), *tests.values(), overall)
            cells.append(f"{max(tests.values()):.3f}/{overall:.3f}")
        print(f"   {n:>6}" + "".join(f"{c:>16}" for c in cells))
    print("   every rate within the limit: " + ", ".join(
        f"{r} {'yes' if worst[r] <= limit else 'NO'}" for r in rules))


def print_power(results, sizes, title, rules):
    print(f"\n{title}")
    print(f"   {'scenario':<27}{'N':>6}" + "".join(f"{r:>15}" for r in rules)
          + f"{'insufficient':>14}")
    for label, rates in results.items():
        for n in sizes:
            print(f"   {label:<27}{n:>6}"
                  + "".join(f"{rates[n][r][1]:>15.2f}" for r in rules)
                  + f"{rates[n]['insufficient'][1]:>14.2f}")


def print_per_test(results, n):
    print(f"\n3. Which tests fail (the package's rule, per-test verdicts at alpha), "
          f"N = {n}")
    print(f"   {'scenario':<27}" + "".join(f"{t:>8}" for t in CORRELATION_TESTS)
          + f"{'overall':>9}")
    for label, rates in results.items():
        tests, overall = rates[n]["package"]
        print(f"   {label:<27}" + "".join(f"{tests[t]:>8.2f}" for t in CORRELATION_TESTS)
              + f"{overall:>9.2f}")


def print_minimum_n(n_trials):
    """Power of the package's rule on AR(1) phi = 0.2 around the minimum N."""
    n_ee, n_all = correlation_min_samples(test="ee"), correlation_min_samples()
    sizes = sorted({150, 200, 250, 300, n_ee, 360, 400, 450, n_all, 600, 800})
    print(f"\n4. Minimum N: AR(1) residuals with phi = {MIN_EFFECT}, {n_trials} trials per "
          f"N, one input record (holds 1-4 s).\n   N_min solves 0.2 sqrt(N) - 1.8 / sqrt(N)"
          f" = c + 0.8416 sqrt(0.96), c the Sidak critical value of the low lags: ee "
          f"{n_ee} (level alpha/3), overall {n_all} (alpha/21).")
    print(f"   {'N':>6}{'ee failed':>11}{'overall failed':>16}   power >= {MIN_POWER}?")
    rng = np.random.default_rng(40)
    u_all = random_steps(max(sizes), DT, hold_min=1.0, hold_max=4.0, rng=rng)
    for n in sizes:
        u = u_all[:n]
        ee = overall = 0
        for _ in range(n_trials):
            e = signal.lfilter([1.0], [1.0, -MIN_EFFECT], rng.standard_normal(n + 200))[200:]
            r = correlation_tests(e, u, y=21.0 + e)
            ee += r["ee"].verdict == "failed"
            overall += r.verdict == "failed"
        mark = " <- N_min of ee" if n == n_ee else " <- N_min overall" if n == n_all else ""
        print(f"   {n:>6}{ee / n_trials:>11.3f}{overall / n_trials:>16.3f}   "
              f"ee {'yes' if ee / n_trials >= MIN_POWER else 'no '}, overall "
              f"{'yes' if overall / n_trials >= MIN_POWER else 'no '}{mark}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=100,
                        help="trials per scenario and N for the power (default 100)")
    parser.add_argument("--null-trials", type=int, default=1000,
                        help="trials per N for the false rejections (default 1000)")
    parser.add_argument("--min-n-trials", type=int, default=400,
                        help="trials per N for the minimum N (default 400)")
    parser.add_argument("--sizes", default="120,360,1000,3000,10000",
                        help="record lengths N, comma-separated")
    parser.add_argument("--quick", action="store_true", help="smoke run (few trials)")
    parser.add_argument("--skip-models", action="store_true",
                        help="only the synthetic residuals (no CSTR models)")
    parser.add_argument("--best", action="store_true",
                        help="also the best recipe (40 input lags; about 2 min to fit)")
    parser.add_argument("--all-rules", action="store_true",
                        help="also the rule variants (low1, low5, count+max, low3+max)")
    args = parser.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    trials, null_trials, min_n_trials = (10, 40, 40) if args.quick else \
        (args.trials, args.null_trials, args.min_n_trials)
    rules = [*RULES, *(MORE_RULES if args.all_rules else ()), "package"]
    started = time.perf_counter()
    # A threaded BLAS on a loaded machine makes each small matrix product and
    # eigendecomposition of the Monte-Carlo nulls several times slower.
    with threadpool_limits(1):
        null = run(Synthetic("white", per_input=10), null_trials, sizes, seed=1)
        print_false_rejections(null, null_trials, rules)

        results = {}
        for k, sc in enumerate([Synthetic("ar", 0.1), Synthetic("ar", 0.2),
                                Synthetic("ar", 0.3), Synthetic("ma", 0.2),
                                Synthetic("slow", 0.1)]):
            results[sc.label] = run(sc, trials, sizes, seed=10 + k)
        if not args.skip_models:
            narx = NARXScenario()
            scenarios = [ARXScenario(), narx, ARXScenario(0.01),
                         NARXScenario(noise=0.01, model=narx.model), ExactPlant(0.01)]
            if args.best:
                best = NARXScenario(n_input_lags=BEST_PARAMS["n_input_lags"])
                scenarios += [best, NARXScenario(noise=0.01, model=best.model)]
            for k, sc in enumerate(scenarios):
                results[sc.label] = run(sc, trials, sizes, seed=20 + k)
        print_power(results, sizes, f"2. Power: rejection rate of the overall verdict "
                    f"(family-wise alpha = {ALPHA}), {trials} trials per cell; last "
                    f"column: overall verdict 'insufficient data' (package)", rules)
        print_per_test({"white (adequate)": null, **results},
                       1000 if 1000 in sizes else sizes[-1])
        print_minimum_n(min_n_trials)
    print(f"\n(total {time.perf_counter() - started:.0f} s)")


if __name__ == "__main__":
    main()

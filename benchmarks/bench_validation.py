"""Benchmark of cstrctl.validation: speed of the correlation tests and their error rates.

Run ``python benchmarks/bench_validation.py`` (about a minute on an idle 2-core machine;
``--quick`` for a smoke run). Prints

1. the time of :func:`correlation_tests` on N = 100 000 samples, 25 lags (median of
   repeats, wall and CPU), first call (Monte-Carlo null computed) and repeated call on
   the same input (cached), against one FFT correlation per test as a baseline;
2. error rates under the null hypothesis (white Gaussian residuals independent of a
   random-step input held 1-4 s): per-lag exceedance and per-test false-rejection
   rates, with the rate a plain Binomial(n_lags, 0.05) threshold would give;
3. power: rejection rates of a least-squares linear ARX (na = nb = 2) of the nonlinear
   CSTR, noise-free, for input holds 0.2-2 s, 1-4 s and 5-20 s; and a control, an ARX
   of a linear second-order plant with white equation noise, which must pass.

A rejection is a verdict ``'failed'`` (every record here is longer than the minimum N,
so none is ``'insufficient data'``). How the verdict's rule was chosen, and its power
against structured residuals at N = 120..10 000, is ``bench_verdict_power.py``.
"""

import argparse
import statistics
import time

import numpy as np
from _cstr_reference import DT, arx_regressors, simulate_states
from scipy import signal, stats

from cstrctl.excitation import random_steps
from cstrctl.validation import CORRELATION_TESTS, correlation_tests


def timed(fn, repeats):
    wall, cpu = [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu)


def bench_speed(repeats):
    print("1. Speed: correlation_tests, N = 100 000, max_lag = 25")
    rng = np.random.default_rng(0)
    n = 100_000
    u = random_steps(n, DT, hold_min=1.0, hold_max=4.0, rng=rng)
    e = 0.01 * rng.standard_normal(n)
    y = 21.0 + signal.lfilter([0.05], [1, -0.95], u - 2.0) + e
    first = []
    for seed in range(repeats):  # a new input each time: the null is not cached
        ui = random_steps(n, DT, hold_min=1.0, hold_max=4.0, rng=seed + 100)
        first.append(timed(lambda ui=ui: correlation_tests(e, ui, y=y), 1))
    w_first = statistics.median(f[0] for f in first)
    c_first = statistics.median(f[1] for f in first)
    correlation_tests(e, u, y=y)
    w_bv, c_bv = timed(lambda: correlation_tests(e, u), repeats)
    w_all, c_all = timed(lambda: correlation_tests(e, u, y=y), repeats)

    def fft_baseline():  # one full FFT cross-correlation per test (7 tests)
        for _ in range(7):
            signal.correlate(e - e.mean(), u - u.mean(), mode="full", method="fft")

    w_fft, c_fft = timed(fft_baseline, repeats)
    print(f"   5 Billings-Voon tests, cached null : {1e3 * w_bv:7.1f} ms wall, "
          f"{1e3 * c_bv:7.1f} ms CPU")
    print(f"   all 7 tests, cached null           : {1e3 * w_all:7.1f} ms wall, "
          f"{1e3 * c_all:7.1f} ms CPU")
    print(f"   all 7 tests, new input (MC null)   : {1e3 * w_first:7.1f} ms wall, "
          f"{1e3 * c_first:7.1f} ms CPU")
    print(f"   baseline, 7 full FFT correlations  : {1e3 * w_fft:7.1f} ms wall, "
          f"{1e3 * c_fft:7.1f} ms CPU  (ratio baseline / ours, cached: "
          f"{w_fft / w_all:.1f}x)")


def bench_null(n_trials, n):
    print(f"\n2. Null hypothesis: white residuals, random steps held 1-4 s, N = {n}, "
          f"{n_trials} trials (a new input each)")
    rng = np.random.default_rng(1)
    per_lag = {k: [] for k in CORRELATION_TESTS}
    rejected = dict.fromkeys(CORRELATION_TESTS, 0)
    naive = dict.fromkeys(CORRELATION_TESTS, 0)
    overall = 0
    for _ in range(n_trials):
        u = random_steps(n, DT, hold_min=1.0, hold_max=4.0, rng=rng)
        e = 0.01 * rng.standard_normal(n)
        y = 21.0 + signal.lfilter([0.05], [1, -0.95], u - 2.0) + e
        r = correlation_tests(e, u, y=y)
        overall += r.verdict == "failed"
        for t in r:
            per_lag[t.name].append(t.n_outside / t.n_counted)
            rejected[t.name] += t.verdict == "failed"
            naive[t.name] += t.n_outside > stats.binom.ppf(0.95, t.n_counted, 0.05)
    margin = 3 * np.sqrt(0.05 * 0.95 / n_trials)
    print(f"   {'test':<8}{'per-lag rate':>14}{'(s.e.)':>9}{'false rej.':>12}"
          f"{'null':>12}{'plain binomial':>16}")
    for name in CORRELATION_TESTS:
        rates = np.array(per_lag[name])
        se = rates.std(ddof=1) / np.sqrt(rates.size)
        print(f"   {name:<8}{rates.mean():>14.4f}{se:>9.4f}{rejected[name] / n_trials:>12.3f}"
              f"{r[name].null:>12}{naive[name] / n_trials:>16.3f}")
    print(f"   overall (Bonferroni) false rejection: {overall / n_trials:.3f}; "
          f"nominal 0.05 (+- {margin:.3f} at 3 s.e.)")


def arx_residuals(u, y, na=2, nb=2):
    X, target, m = arx_regressors(u, y, na, nb)
    theta, *_ = np.linalg.lstsq(X, target, rcond=None)
    return u[m:], target, target - X @ theta


def report_power(label, results):
    n = len(results)
    rates = {name: sum(r[name].verdict == "failed" for r in results) / n
             for name in CORRELATION_TESTS}
    nl = sum(any(r[k].verdict == "failed" for k in ("e_eu", "u2_e", "u2_e2"))
             for r in results) / n
    overall = sum(r.verdict == "failed" for r in results) / n
    cells = " ".join(f"{name}={rate:.2f}" for name, rate in rates.items())
    print(f"   {label:<34} {cells}\n   {'':<34} any of e_eu/u2_e/u2_e2: {nl:.2f}, "
          f"overall (Bonferroni): {overall:.2f}")


def bench_power(n_trials, n):
    print(f"\n3. Power: linear ARX(2, 2) of the CSTR, noise-free, N = {n}, {n_trials} trials "
          "(rejection rates per test)")
    rng = np.random.default_rng(2)
    for hold in ((0.2, 2.0), (1.0, 4.0), (5.0, 20.0)):
        U = np.array([random_steps(n, DT, hold_min=hold[0], hold_max=hold[1], rng=rng)
                      for _ in range(n_trials)])
        Y = simulate_states(U)[:, :, 1]
        results = []
        for u, y in zip(U, Y, strict=True):
            uu, yy, e = arx_residuals(u, y)
            results.append(correlation_tests(e, uu, y=yy))
        report_power(f"random steps in [0, 4], holds {hold[0]:g}-{hold[1]:g} s", results)
    results = []
    for _ in range(n_trials):  # control: a linear plant, ARX-structured white noise
        u = random_steps(n, DT, hold_min=0.2, hold_max=2.0, rng=rng)
        v = 1e-3 * rng.standard_normal(n)
        y = 21.0 + signal.lfilter([0, 0.02, 0.01], [1, -1.6, 0.64], u - 2.0) \
            + signal.lfilter([1], [1, -1.6, 0.64], v)
        uu, yy, e = arx_residuals(u, y)
        results.append(correlation_tests(e, uu, y=yy))
    report_power("control: linear plant + white noise", results)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few trials (smoke run)")
    args = parser.parse_args()
    bench_speed(3 if args.quick else 9)
    bench_null(100 if args.quick else 2000, 1000)
    bench_power(10 if args.quick else 100, 2000)


if __name__ == "__main__":
    main()

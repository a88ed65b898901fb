"""The correlation tests of Billings and Voon (1986) and Billings and Zhu (1994).

:func:`correlation` is the mean-removed, normalised cross-correlation of two records;
:func:`correlation_tests` runs the five tests of Billings and Voon on one-step residuals
``e`` and input ``u`` (and the two output-based tests of Billings and Zhu using
``(y e)'``), each with a verdict whose false-rejection rate is known and which is
"insufficient data" rather than "passed" on a record too short for the test to have
power, and returns a :class:`CorrelationTestResult` of :class:`CorrelationTest`
(docs/design.md section 5). :func:`correlation_min_samples` says how long a record must
be. The rule of the verdict and the result objects are in
:mod:`cstrctl.validation.verdict`, the null distributions in
:mod:`cstrctl.validation._nulls`, the figure in :mod:`cstrctl.plotting.validation`.
"""

from __future__ import annotations

import math
import numbers

import numpy as np
from scipy import stats

from cstrctl._validate import check_int
from cstrctl.validation._nulls import _null
from cstrctl.validation._signals import _centred, _normalised, _signal
from cstrctl.validation.verdict import (
    LOW_LAG,
    VERDICT_PARTS,
    CorrelationTest,
    CorrelationTestResult,
    _combined,
    _power_min_samples,
)

__all__ = [
    "CORRELATION_TESTS",
    "correlation",
    "correlation_min_samples",
    "correlation_tests",
    "min_residuals",
]

#: Names of the correlation tests, in report order: the five of Billings and Voon (1986),
#: then the two output-based tests of Billings and Zhu (1994).
CORRELATION_TESTS = ("ee", "ue", "e_eu", "u2_e", "u2_e2", "ye_e2", "ye_u2")


def _check_level(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"`{name}` must be a real number; got {type(value).__name__}.")
    value = float(value)
    if not 0 < value < 1:
        raise ValueError(f"`{name}` must lie strictly between 0 and 1; got {value}.")
    return value


def min_residuals(max_lag):
    """Fewest samples :func:`correlation_tests` accepts for lags up to `max_lag`.

    Below this the tests cannot run at all; :func:`correlation_min_samples` is the (larger)
    length at which they have power.

    Parameters
    ----------
    max_lag : int
        Largest lag of the tests.

    Returns
    -------
    int
        ``4 (max_lag + 1)``.
    """
    return 4 * (max_lag + 1)


# ---------------------------------------------------------------------- correlation
def correlation(a, b, lags):
    """Mean-removed, normalised cross-correlation of two records.

    Parameters
    ----------
    a, b : array_like, shape (n_samples,) or (n_samples, 1)
        Records of equal length, finite and not constant.
    lags : array_like of int
        Lags ``tau``, each with ``|tau| < n_samples``.

    Returns
    -------
    ndarray, shape (len(lags),)
        ``phi_ab(tau) = sum_t (a(t) - abar)(b(t + tau) - bbar) /
        sqrt(sum (a - abar)**2 sum (b - bbar)**2)``, the sum over the ``n_samples - |tau|``
        pairs that exist (the biased estimator: ``|phi| <= 1`` and ``phi_aa(0) = 1``).

    Raises
    ------
    ValueError
        If the lengths differ, a record is constant or not finite, or a lag is too long.

    Examples
    --------
    >>> a = np.array([1.0, 2.0, 0.0, 3.0, 1.0])
    >>> correlation(a, a, [0, 1]).round(4)
    array([ 1.    , -0.7615])
    """
    a = _signal("a", a)
    b = _signal("b", b)
    if a.size != b.size:
        raise ValueError(f"`a` and `b` must have the same length; got {a.size} and {b.size}.")
    lags = np.atleast_1d(np.asarray(lags))
    if lags.ndim != 1 or not np.issubdtype(lags.dtype, np.integer):
        raise TypeError(f"`lags` must be a 1-D array of integers; got dtype {lags.dtype} "
                        f"and shape {lags.shape}.")
    if lags.size and np.abs(lags).max() >= a.size:
        raise ValueError(f"`lags` must satisfy |tau| < n_samples = {a.size}; got "
                         f"max |tau| = {np.abs(lags).max()}.")
    return _normalised(_centred("a", a), _centred("b", b), lags.astype(np.int64))


def _test_lags(max_lag, with_output):
    """Per test: reported lags, lag shift of the computation, and the counted mask."""
    two_sided = np.arange(-max_lag, max_lag + 1)
    one_sided = np.arange(0, max_lag + 1)
    lags = {"ee": (one_sided, 0, one_sided != 0), "ue": (two_sided, 0, None),
            "e_eu": (one_sided, 1, None), "u2_e": (two_sided, 0, None),
            "u2_e2": (two_sided, 0, None)}
    if with_output:
        lags["ye_e2"] = (two_sided, 0, two_sided != 0)
        lags["ye_u2"] = (two_sided, 0, None)
    return {name: (tau, shift, np.ones(tau.size, dtype=bool) if counted is None else counted)
            for name, (tau, shift, counted) in lags.items()}


def _n_low(lags, counted):
    return int(np.count_nonzero(counted & (np.abs(lags) <= LOW_LAG)))


def correlation_min_samples(*, max_lag=25, alpha=0.05, with_output=True, test=None):
    """Fewest samples for which :func:`correlation_tests` may report "passed".

    Below it a record is too short for the test to have power: a test that does not
    reject there is reported as "insufficient data" (see *Notes* of
    :func:`correlation_tests`; docs/design.md section 5).

    Parameters
    ----------
    max_lag : int, default=25
        Largest lag of the tests (only lags ``|tau| <= 3`` matter, so any
        ``max_lag >= 3`` gives the same answer).
    alpha : float, default=0.05
        Level of each test's verdict.
    with_output : bool, default=True
        Whether the two output-based tests are run (``y`` given): they are part of the
        family of the overall verdict.
    test : str, optional
        One of :data:`CORRELATION_TESTS`: that test's minimum at level `alpha`. By
        default the minimum of the overall verdict (every test at ``alpha / n_tests``).

    Returns
    -------
    int
        The minimum ``N`` (samples at the model's sample time).

    Raises
    ------
    ValueError
        If `test` is not one of the tests run, `alpha` is not in (0, 1) or `max_lag` is
        not in ``1..1000``.
    TypeError
        If `max_lag` is not an integer or `alpha` not a real number.

    Examples
    --------
    >>> correlation_min_samples(test="ee"), correlation_min_samples(test="ue")
    (341, 391)
    >>> correlation_min_samples(), correlation_min_samples(with_output=False)
    (504, 484)
    """
    max_lag = check_int("max_lag", max_lag, minimum=1, maximum=1000)
    alpha = _check_level("alpha", alpha)
    specs = _test_lags(max_lag, bool(with_output))
    if test is not None:
        if test not in specs:
            raise ValueError(f"`test` must be one of {tuple(specs)}; got {test!r}.")
        lags, _, counted = specs[test]
        return _power_min_samples(_n_low(lags, counted), alpha / len(VERDICT_PARTS))
    level = alpha / (len(specs) * len(VERDICT_PARTS))
    return max(_power_min_samples(_n_low(lags, counted), level)
               for lags, _, counted in specs.values())


def correlation_tests(residuals, u, *, y=None, max_lag=25, confidence=0.95, alpha=0.05):
    """Billings-Voon (1986) and Billings-Zhu (1994) correlation tests of a model.

    Parameters
    ----------
    residuals : array_like, shape (n_samples,) or (n_samples, 1)
        One-step-ahead prediction errors ``e(t) = y(t) - yhat(t)``.
    u : array_like, shape (n_samples,) or (n_samples, 1)
        The input, aligned with `residuals` (``u[t]`` applied at time ``t``).
    y : array_like, shape (n_samples,) or (n_samples, 1), optional
        The measured output, aligned with `residuals`; adds the two output-based tests
        ``ye_e2`` and ``ye_u2`` of Billings and Zhu (1994).
    max_lag : int, default=25
        Lags ``-max_lag..max_lag`` (``0..max_lag`` for ``ee`` and ``e_eu``); at most
        1000, and at most ``n_samples // 4 - 1``.
    confidence : float, default=0.95
        Confidence level of the band ``+-z/sqrt(N)``, ``z = Phi^{-1}((1 + confidence)/2)``.
    alpha : float, default=0.05
        Level of each test's verdict.

    Returns
    -------
    CorrelationTestResult

    Raises
    ------
    ValueError
        If `max_lag` is not in ``1..1000``; if the records differ in length, are shorter
        than ``4 (max_lag + 1)`` samples, contain NaN or inf, or a correlated signal
        (``e``, ``u``, ``u**2``, ``e**2``, ``e u``, ``y``, ``y e``) is constant; if
        `confidence` or `alpha` is not in (0, 1).
    TypeError
        If `max_lag` is not an integer.

    Notes
    -----
    With ``N`` samples and the mean-removed, normalised correlation

    .. math:: \\phi_{ab}(\\tau) = \\frac{\\sum_t (a(t) - \\bar a)(b(t+\\tau) - \\bar b)}
              {\\sqrt{\\sum_t (a(t) - \\bar a)^2 \\sum_t (b(t) - \\bar b)^2}}

    (sum over the ``N - |tau|`` existing pairs), an adequate model gives (Billings and
    Voon 1986; docs/design.md section 5):

    ===========  ============================================  ================================
    name         correlation                                   expected
    ===========  ============================================  ================================
    ``ee``       ``phi_ee(tau)``                               ``delta(tau)``, 1..L
    ``ue``       ``phi_ue(tau)``                               0, ``-L..L``
    ``e_eu``     ``e(t)`` against ``e(t-1-tau) u(t-1-tau)``    0, ``0..L``
    ``u2_e``     ``phi_u2'e(tau)``                             0, ``-L..L``
    ``u2_e2``    ``phi_u2'e2'(tau)``                           0, ``-L..L``
    ``ye_e2``    ``phi_(ye)'e2'(tau)``                         ``k delta(tau)``, ``0<|tau|<=L``
    ``ye_u2``    ``phi_(ye)'u2'(tau)``                         0, ``-L..L``
    ===========  ============================================  ================================

    ``e_eu`` is ``phi_ab(tau + 1)`` with ``a = e u`` and ``b = e``; the products
    ``e u``, ``u**2``, ``e**2`` and ``y e`` are formed from the raw signals and then
    mean-removed like every argument of ``phi`` (``u2' = u**2 - mean(u**2)``). The last
    two rows are the output-based tests of Billings and Zhu (1994), ``(ye)'`` the
    mean-removed product of output and residual. ``phi_ee(0) = 1`` by construction and
    the lag-0 value of ``ye_e2`` is not zero for an adequate model: both are shown but
    not counted.

    **Band and per-lag rate.** Under the null hypothesis (``e`` white, independent of
    ``u``) each ``Z = sqrt(N) phi(tau)`` is asymptotically standard normal, so a lag
    falls outside ``+-z/sqrt(N)`` with probability ``p = 1 - confidence`` (0.05). The
    sum over ``N - |tau|`` pairs makes the variance ``(N - |tau|)/N**2``, slightly below
    ``1/N``: the band is a little conservative at long lags.

    **Verdict.** A few lags outside the band are expected even for a perfect model (2.5
    of 50 at 95 %), so "any lag outside = fail" rejects an adequate model most of the
    time; and counting the lags outside ignores where they sit, so a residual with
    ``phi_ee(1) = 0.20`` and ``phi_ee(2) = 0.13`` on 360 samples (2 lags outside of 25,
    3 tolerated) used to pass. Each test therefore has three parts, each at level
    ``alpha / 3`` under its null distribution:

    1. *count*: the number ``C`` of counted lags outside the band exceeds
       ``threshold``, the smallest ``q`` with ``P(C > q) <= alpha / 3`` (structure
       spread over many lags, such as a missed slow mode);
    2. *low lags*: the largest ``|phi(tau)|`` over the low lags ``|tau| <= 3``
       (:data:`LOW_LAG`; lags 1-3 of ``ee``) exceeds ``low_band``, the ``1 - alpha/3``
       quantile of ``max |Z| / sqrt(N)`` over those lags (missing dynamics show at the
       lowest lags: an AR(1) residual of coefficient ``phi`` has ``phi_ee(1) = phi``);
    3. *max*: the largest ``|phi(tau)|`` over every counted lag exceeds ``max_band``,
       likewise (one lag far outside, wherever it sits: the residual of a linear ARX of
       this plant, whose least-squares fit whitens the lowest lags).

    The test fails when a part rejects; its ``p_value = min(1, 3 min(p_count, p_low,
    p_max))``, so its false-rejection rate is at most ``alpha`` (Bonferroni). The
    choice was made by the power study ``benchmarks/bench_verdict_power.py``: the count
    alone rejects AR(1) residuals with ``phi = 0.2`` in 7 % of 3000-sample records,
    this rule in all of them (and 60-70 % at N = 360); a Ljung-Box portmanteau
    statistic over the 25-51 lags has half the power of the low-lag part at N = 360 and
    exceeds its level at N = 120.

    *The null distributions.* If the lag estimates are independent -- ``ee``, ``e_eu``
    and ``ye_e2``, where both correlated signals are white under the null hypothesis
    (``null='binomial'``) -- ``C`` is ``Binomial(n_lags, p)`` and each maximum that of
    independent half-normals (Sidak). When one signal is coloured -- ``u`` in ``ue``,
    ``u2'`` in ``u2_e``, ``u2_e2`` and ``ye_u2`` -- the estimates at lags ``tau_i`` and
    ``tau_j`` have correlation ``rho(tau_i - tau_j)``, the autocorrelation of the
    coloured signal (Bartlett's formula with the other signal white), and neighbouring
    lags leave the band together: for random steps held 1-4 s at 0.2 s the binomial
    threshold then rejects 17 % of adequate models instead of 5 %. These tests
    (``null='correlated'``) take the three statistics jointly for ``Z ~ N(0, R)``,
    ``R_ij = rho(tau_i - tau_j)`` with ``rho`` estimated from the data (rounded to
    1e-3), from 10 000 Monte-Carlo draws with a fixed seed (reproducible; cached per
    input record).

    **Insufficient data.** A record too short for the test to have power is not
    reported as passed: a test that does not reject is ``'insufficient data'`` when
    ``N`` is below ``min_samples``, the N at which its low-lag part detects AR(1)
    residuals with coefficient 0.2 (:data:`MIN_EFFECT`, ``phi_ee(1) = 0.2``) with
    probability 0.8 (:data:`MIN_POWER`). With ``c`` the Sidak critical value of the
    test's low lags at ``alpha / 3`` (an upper bound of the correlated one) and
    ``phi_ee(1)`` of mean ``0.2 - 1.8 / N`` (Kendall 1954) and standard deviation
    ``sqrt(0.96 / N)``, ``N_min`` solves ``0.2 sqrt(N) - 1.8 / sqrt(N) = c + 0.8416
    sqrt(0.96)``. With the defaults it is 341 for ``ee`` (measured power 0.81), 358 for
    ``e_eu``, 382 for ``ye_e2`` and 391 for the two-sided tests; the overall verdict,
    each test at ``alpha / 7``, needs 504 (484 without ``y``; measured power 0.89);
    see :func:`correlation_min_samples`. A rejection is a failure whatever ``N``: its
    level holds at every N.

    *Power.* The more a coloured signal is correlated over the lags, the more lags may
    lie outside by chance: for MATLAB's random steps held 5-20 s at 0.2 s the
    ``ue``-type tests tolerate about a third of their lags. Inputs that switch often
    (holds 0.2-2 s) give the tests their power; see ``benchmarks/bench_validation.py``.
    The products ``u**2`` and ``e u`` are formed from the raw input as docs/design.md
    (section 5) defines them; with ``mean(u) = 2`` they largely repeat ``ue`` and
    ``ee`` (``e u = 2 e + e (u - 2)``).

    The overall verdict :attr:`CorrelationTestResult.verdict` fails when a test has
    ``p_value <= alpha / n_tests`` (Bonferroni), a family-wise level ``alpha``.

    **Differences from peers.** SysIdentPy's residual helpers compute the
    autocorrelation of ``e`` as ``np.correlate(e, e)`` normalised by its lag-0 value,
    without removing the mean (a residual bias then lifts every lag), compute
    cross-correlations only for ``tau >= 0`` with the means and norms taken over each
    lag's overlap, and draw the band ``+-1.96/sqrt(2N - 1)``: narrower than the
    standard deviation ``1/sqrt(N)`` of the estimate by ``sqrt(2)``, so about 17 %
    (not 5 %) of the lags of a white residual fall outside it; they report no verdict.
    statsmodels' ``acorr_ljungbox`` gives the Ljung-Box statistic of ``phi_ee`` only.
    Here every argument is mean-removed over the whole record (a bias is reported by
    :class:`FitStatistics` instead), the band is ``z/sqrt(N)``, and the verdict allows
    for chance exceedances, for correlated lags and for where the lags outside sit.

    References
    ----------
    S. A. Billings and W. S. F. Voon, "Correlation based model validity tests for
    non-linear models", Int. J. Control 44(1), 235-244, 1986.
    S. A. Billings and Q. M. Zhu, "Nonlinear model validation using correlation tests",
    Int. J. Control 60(6), 1107-1120, 1994.
    G. M. Ljung and G. E. P. Box, "On a measure of lack of fit in time series models",
    Biometrika 65(2), 297-303, 1978.
    M. G. Kendall, "Note on bias in the estimation of autocorrelation", Biometrika
    41(3/4), 403-404, 1954.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> u = rng.uniform(0.0, 4.0, 2000)
    >>> e = 0.01 * rng.standard_normal(2000)
    >>> result = correlation_tests(e, u)
    >>> result.names
    ('ee', 'ue', 'e_eu', 'u2_e', 'u2_e2')
    >>> result["ee"].values[0], round(result.band, 4)
    (np.float64(1.0), 0.0438)
    >>> result.verdict, result["ee"].n_samples
    ('passed', 2000)
    >>> short = correlation_tests(e[-300:], u[-300:])
    >>> short.verdict, short["ee"].verdict
    ('insufficient data', 'insufficient data')
    """
    e = _signal("residuals", residuals)
    u = _signal("u", u)
    if u.size != e.size:
        raise ValueError(f"`u` must have the same length as `residuals` "
                         f"(n_samples = {e.size}); got {u.size}.")
    if y is not None:
        y = _signal("y", y)
        if y.size != e.size:
            raise ValueError(f"`y` must have the same length as `residuals` "
                             f"(n_samples = {e.size}); got {y.size}.")
    # The correlated null draws 10 000 x (2 max_lag + 1) normals and factors a matrix of
    # that order: about 5 s and 0.5 GB at max_lag = 1000, eight times the time beyond.
    max_lag = check_int("max_lag", max_lag, minimum=1, maximum=1000)
    confidence = _check_level("confidence", confidence)
    alpha = _check_level("alpha", alpha)
    n = e.size
    if n < min_residuals(max_lag):
        longest = f"; max_lag may be at most {n // 4 - 1} for these {n} samples" \
            if n >= min_residuals(1) else ""
        raise ValueError(f"`residuals` must have at least 4 (max_lag + 1) = "
                         f"{min_residuals(max_lag)} samples for max_lag = {max_lag}; got {n}"
                         f"{longest}.")

    z = float(stats.norm.ppf(0.5 * (1.0 + confidence)))
    band = z / math.sqrt(n)
    p_lag = 1.0 - confidence

    ec = _centred("residuals", e)
    uc = _centred("u", u)
    u2c = _centred("u**2", u**2)
    e2c = _centred("residuals**2", e**2)
    euc = _centred("residuals * u", e * u)
    # name: (a, b, coloured signal of the null or None)
    signals = {"ee": (ec, ec, None), "ue": (uc, ec, uc), "e_eu": (euc, ec, None),
               "u2_e": (u2c, ec, u2c), "u2_e2": (u2c, e2c, u2c)}
    if y is not None:
        _centred("y", y)
        yec = _centred("y * residuals", y * e)
        signals["ye_e2"] = (yec, e2c, None)
        signals["ye_u2"] = (yec, u2c, u2c)
    specs = _test_lags(max_lag, y is not None)

    level = alpha / len(VERDICT_PARTS)
    root_n = math.sqrt(n)
    tests = []
    for name, (lags, shift, counted) in specs.items():
        a, b, coloured = signals[name]
        values = _normalised(a, b, lags + shift)
        outside = counted & (np.abs(values) > band)
        low = np.abs(lags[counted]) <= LOW_LAG
        null = _null(coloured, lags[counted], low, z, p_lag)
        sf = null.count_sf
        n_outside = int(np.count_nonzero(outside))
        tolerated = [q for q in range(sf.size - 1) if _combined(sf[q + 1]) <= alpha]
        threshold = tolerated[0] if tolerated else int(counted.sum())
        abs_counted = np.abs(values[counted])
        p_count = float(sf[n_outside])
        p_low = null.low_sf(root_n * float(abs_counted[low].max()))
        p_max = null.every_sf(root_n * float(abs_counted.max()))
        p_value = _combined(min(p_count, p_low, p_max))
        min_samples = _power_min_samples(int(np.count_nonzero(low)), level)
        verdict = "failed" if p_value <= alpha else \
            "insufficient data" if n < min_samples else "passed"
        tests.append(CorrelationTest(
            name=name, lags=lags, values=values, band=band, counted=counted,
            lags_outside=lags[outside], threshold=threshold, low_lag=LOW_LAG,
            low_band=null.low_isf(level) / root_n, max_band=null.every_isf(level) / root_n,
            p_count=p_count, p_low=p_low, p_max=p_max, p_value=p_value, alpha=alpha,
            null=null.kind, n_samples=n, min_samples=min_samples, verdict=verdict))
    family = level / len(tests)
    min_overall = max(_power_min_samples(int(np.count_nonzero(t.low)), family) for t in tests)
    if any(t.p_value <= alpha / len(tests) for t in tests):
        verdict = "failed"
    else:
        verdict = "insufficient data" if n < min_overall else "passed"
    return CorrelationTestResult(tests=tuple(tests), n_samples=n, max_lag=max_lag,
                                 confidence=confidence, z=z, alpha=alpha,
                                 min_samples=min_overall, verdict=verdict)

"""Model validation: Billings-Voon correlation tests, fit statistics and validation figures.

Two kinds of evidence that a model of the CSTR is good enough:

* :func:`correlation_tests` -- the five correlation tests of Billings and Voon (1986) on
  one-step residuals ``e`` and input ``u``, and the two output-based tests of Billings
  and Zhu (1994) using ``(y e)'``, each with a verdict whose false-rejection rate is
  known (see *Notes* of :func:`correlation_tests`).
* :func:`fit_statistics` and :func:`validate_model` -- RMSE, NRMSE, FIT %, R2 and the
  maximum error of one-step, k-step and free-run predictions of a model on training
  and test records, with the paper's figures 4 and 5 (prediction against plant output,
  and the prediction error).

The model only has to follow the NARX contract (``max_lag_``, ``predict_one_step``,
``predict_k_step``, ``simulate``; ``dt_`` if the record's sample time is to be
checked), so a linear ARX or any other model can be validated the same way.
"""

from __future__ import annotations

import functools
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from cstrctl._validate import as_float_array, check_int

__all__ = [
    "CORRELATION_TESTS",
    "PREDICTION_KINDS",
    "CorrelationTest",
    "CorrelationTestResult",
    "FitStatistics",
    "Prediction",
    "ValidationResult",
    "correlation",
    "correlation_tests",
    "fit_statistics",
    "validate_model",
]

#: Names of the correlation tests, in report order: the five of Billings and Voon (1986),
#: then the two output-based tests of Billings and Zhu (1994).
CORRELATION_TESTS = ("ee", "ue", "e_eu", "u2_e", "u2_e2", "ye_e2", "ye_u2")

_LABELS = {
    "ee": r"$\phi_{ee}(\tau)$",
    "ue": r"$\phi_{ue}(\tau)$",
    "e_eu": r"$\phi_{e(eu)}(\tau)$",
    "u2_e": r"$\phi_{u^{2\prime}e}(\tau)$",
    "u2_e2": r"$\phi_{u^{2\prime}e^{2}}(\tau)$",
    "ye_e2": r"$\phi_{(ye)^{\prime}e^{2\prime}}(\tau)$",
    "ye_u2": r"$\phi_{(ye)^{\prime}u^{2\prime}}(\tau)$",
}
_TEXT = {
    "ee": "phi_ee",
    "ue": "phi_ue",
    "e_eu": "phi_e(eu)",
    "u2_e": "phi_u2'e",
    "u2_e2": "phi_u2'e2",
    "ye_e2": "phi_(ye)'e2'",
    "ye_u2": "phi_(ye)'u2'",
}
_NONLINEAR = ("e_eu", "u2_e", "u2_e2", "ye_e2", "ye_u2")

#: From this many lags on, the lagged sums are computed by FFT instead of one sum of
#: products per lag (exact, and faster for the usual 25-50 lags).
_FFT_MIN_LAGS = 500
#: Draws of the Monte-Carlo null distribution of the number of lags outside the band,
#: for tests whose lag estimates are correlated under the null hypothesis.
_NULL_DRAWS = 10000
_NULL_SEED = 19860101


# --------------------------------------------------------------------------- helpers
def _signal(name, value):
    return as_float_array(name, value, shape=(None,), allow_column=True)


def _centred(name, x):
    """``x - mean(x)``, or ValueError if `x` is constant (the correlation is undefined)."""
    xc = x - x.mean()
    scale = np.abs(x).max()
    if np.ptp(x) <= 8 * np.finfo(float).eps * scale or not np.any(xc):
        raise ValueError(f"`{name}` must not be constant (its correlation is undefined); "
                         f"got all values equal to {x[0]:.6g}.")
    return xc


def _dot(a, b):
    """``sum a * b`` by numpy's own SIMD loop: a threaded BLAS dot of 1e5 elements can be
    a hundred times slower on a loaded machine (thread contention)."""
    return float(np.einsum("i,i->", a, b))


def _lagged_sums(a, b, lags):
    """``s[i] = sum_t a[t] b[t + lags[i]]`` over the overlap of the two records."""
    n = a.size
    if lags.size >= _FFT_MIN_LAGS:
        from scipy import signal

        full = signal.correlate(b, a, mode="full", method="fft")
        return full[lags + n - 1]
    out = np.empty(lags.size)
    for i, tau in enumerate(lags.tolist()):
        out[i] = _dot(a[:n - tau], b[tau:]) if tau >= 0 else _dot(a[-tau:], b[:n + tau])
    return out


def _normalised(ac, bc, lags):
    return _lagged_sums(ac, bc, lags) / math.sqrt(_dot(ac, ac) * _dot(bc, bc))


def _check_level(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"`{name}` must be a real number; got {type(value).__name__}.")
    value = float(value)
    if not 0 < value < 1:
        raise ValueError(f"`{name}` must lie strictly between 0 and 1; got {value}.")
    return value


def _min_samples(max_lag):
    """Fewest samples :func:`correlation_tests` accepts for lags up to `max_lag`."""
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


# ----------------------------------------------------------------- null distribution
@functools.lru_cache(maxsize=8)
def _standard_draws(n_draws, n_lags):
    """Fixed-seed standard normal draws (float32), shared by every Monte-Carlo null."""
    draws = np.random.default_rng(_NULL_SEED).standard_normal((n_draws, n_lags))
    draws = draws.astype(np.float32)
    draws.setflags(write=False)
    return draws


@functools.lru_cache(maxsize=128)
def _correlated_count_sf(rho_key, lags_key, z, n_draws):
    """``P(C >= k)``, k = 0..n, for the number C of |Z_i| > z with Z ~ N(0, R).

    ``R_ij = rho(|tau_i - tau_j|)``: the null correlation of the lag estimates. Monte
    Carlo with a fixed seed, so verdicts are reproducible; cached because the same
    input record is usually validated against several models.
    """
    rho = np.asarray(rho_key)
    lags = np.asarray(lags_key)
    R = rho[np.abs(lags[:, None] - lags[None, :])]
    try:
        root = np.linalg.cholesky(R)
    except np.linalg.LinAlgError:  # rounding made R semidefinite: clip its spectrum
        w, V = np.linalg.eigh(R)
        root = V * np.sqrt(np.clip(w, 0.0, None))
        root /= np.sqrt(np.maximum((root**2).sum(axis=1, keepdims=True), 1e-300))
    z_draws = _standard_draws(n_draws, lags.size) @ root.T.astype(np.float32)
    counts = np.count_nonzero(np.abs(z_draws) > np.float32(z), axis=1)
    hist = np.bincount(counts, minlength=lags.size + 1)
    sf = hist[::-1].cumsum()[::-1] / n_draws
    sf.setflags(write=False)
    return sf


def _count_sf(coloured, counted_lags, z, p_lag):
    """Survival function of the null count of lags outside the band, and its kind."""
    from scipy import stats

    n = counted_lags.size
    if coloured is None:
        return stats.binom.sf(np.arange(n + 1) - 1, n, p_lag), "binomial"
    span = int(counted_lags.max() - counted_lags.min())
    rho = _normalised(coloured, coloured, np.arange(span + 1))
    rho_key = tuple(np.round(rho, 3).tolist())
    if max(abs(r) for r in rho_key[1:]) == 0.0:
        return stats.binom.sf(np.arange(n + 1) - 1, n, p_lag), "binomial"
    lags_key = tuple((counted_lags - counted_lags.min()).tolist())
    return _correlated_count_sf(rho_key, lags_key, float(z), _NULL_DRAWS), "correlated"


# -------------------------------------------------------------------- test results
@dataclass(frozen=True, kw_only=True, eq=False)
class CorrelationTest:
    """One correlation test: the correlation at each lag, the band and the verdict.

    Attributes
    ----------
    name : str
        One of :data:`CORRELATION_TESTS`.
    lags : ndarray of int, shape (n_lags,)
        Lags ``tau`` (samples).
    values : ndarray, shape (n_lags,)
        The correlation at each lag.
    band : float
        Half-width of the confidence band, ``z / sqrt(N)``.
    counted : ndarray of bool, shape (n_lags,)
        Lags that enter the verdict (all but lag 0 of ``ee`` and ``ye_e2``, which is not
        zero for an adequate model).
    lags_outside : ndarray of int
        Counted lags whose correlation lies outside the band.
    threshold : int
        The most lags outside the band the test tolerates at level ``alpha``.
    p_value : float
        Probability, under the null hypothesis, of at least ``n_outside`` lags outside.
    passed : bool
        ``n_outside <= threshold`` (equivalently ``p_value > alpha``).
    null : {'binomial', 'correlated'}
        How the null distribution of the count was obtained (see
        :func:`correlation_tests`).
    """

    name: str
    lags: np.ndarray
    values: np.ndarray
    band: float
    counted: np.ndarray
    lags_outside: np.ndarray
    threshold: int
    p_value: float
    passed: bool
    null: str

    @property
    def label(self) -> str:
        """Mathtext label for plots, e.g. ``$\\phi_{ee}(\\tau)$``."""
        return _LABELS[self.name]

    @property
    def text(self) -> str:
        """Plain-text name, e.g. ``phi_e(eu)``."""
        return _TEXT[self.name]

    @property
    def n_outside(self) -> int:
        """Number of counted lags outside the band."""
        return int(self.lags_outside.size)

    @property
    def n_counted(self) -> int:
        """Number of lags that enter the verdict."""
        return int(np.count_nonzero(self.counted))

    @property
    def max_abs(self) -> float:
        """Largest ``|correlation|`` over the counted lags."""
        return float(np.abs(self.values[self.counted]).max())

    def to_dict(self):
        """JSON-serialisable dict (arrays as lists)."""
        return {
            "name": self.name, "lags": self.lags.tolist(), "values": self.values.tolist(),
            "band": self.band, "counted": self.counted.tolist(),
            "lags_outside": self.lags_outside.tolist(), "n_outside": self.n_outside,
            "n_counted": self.n_counted, "threshold": self.threshold,
            "p_value": self.p_value, "passed": self.passed, "null": self.null,
        }

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`."""
        return cls(name=str(d["name"]), lags=np.asarray(d["lags"], dtype=np.int64),
                   values=np.asarray(d["values"], dtype=float), band=float(d["band"]),
                   counted=np.asarray(d["counted"], dtype=bool),
                   lags_outside=np.asarray(d["lags_outside"], dtype=np.int64),
                   threshold=int(d["threshold"]), p_value=float(d["p_value"]),
                   passed=bool(d["passed"]), null=str(d["null"]))


@dataclass(frozen=True, kw_only=True, eq=False)
class CorrelationTestResult:
    """The correlation tests of one residual record, with their verdicts.

    Attributes
    ----------
    tests : tuple of CorrelationTest
        In the order of :data:`CORRELATION_TESTS` (the Billings-Zhu tests only if the
        output was given). Index the result by name: ``result["e_eu"]``.
    n_samples : int
        Residual samples ``N``.
    max_lag : int
    confidence : float
        Confidence level of the band (0.95: a lag of a white residual falls outside with
        probability 0.05).
    z : float
        Normal quantile of the band, ``Phi^{-1}((1 + confidence) / 2)`` (1.96 at 95 %).
    alpha : float
        Level of each test's verdict (its false-rejection rate is at most ``alpha``).
    passed : bool
        Overall verdict at family-wise level ``alpha``: every test has
        ``p_value > alpha / n_tests`` (Bonferroni), so an adequate model fails the whole
        set with probability at most ``alpha``.
    """

    tests: tuple
    n_samples: int
    max_lag: int
    confidence: float
    z: float
    alpha: float
    passed: bool

    @property
    def band(self) -> float:
        """Half-width of the band, ``z / sqrt(N)``."""
        return self.z / math.sqrt(self.n_samples)

    @property
    def names(self) -> tuple:
        """Test names, in order."""
        return tuple(t.name for t in self.tests)

    def __getitem__(self, name):
        for t in self.tests:
            if t.name == name:
                return t
        raise KeyError(f"no correlation test {name!r}; the tests are {self.names}.")

    def __iter__(self):
        return iter(self.tests)

    def __len__(self):
        return len(self.tests)

    @property
    def failed(self) -> tuple:
        """Names of the tests whose verdict (at level ``alpha``) is a rejection."""
        return tuple(t.name for t in self.tests if not t.passed)

    @property
    def nonlinear_failed(self) -> bool:
        """Whether any test of a nonlinear effect (all but ``ee`` and ``ue``) rejected."""
        return any(not self[n].passed for n in _NONLINEAR if n in self.names)

    def summary(self):
        """A table: per test the lags outside the band, the tolerated count and verdict."""
        lines = [f"Correlation tests: N = {self.n_samples}, band +-{self.z:.3f}/sqrt(N) = "
                 f"+-{self.band:.4f} ({100 * self.confidence:g} %), verdicts at "
                 f"alpha = {self.alpha:g}",
                 f"{'test':<14}{'lags':>9}{'outside':>9}{'allowed':>9}{'max|phi|':>10}"
                 f"{'p':>8}  verdict"]
        for t in self.tests:
            lags = t.lags[t.counted]
            span = f"{lags.min()}..{lags.max()}"
            lines.append(f"{t.text:<14}{span:>9}{t.n_outside:>9}{t.threshold:>9}"
                         f"{t.max_abs:>10.4f}{t.p_value:>8.3f}  "
                         f"{'pass' if t.passed else 'FAIL'}")
        lines.append(f"overall (Bonferroni, family-wise alpha = {self.alpha:g}): "
                     f"{'pass' if self.passed else 'FAIL'}")
        return "\n".join(lines)

    def __str__(self):
        return self.summary()

    def plot(self, fig=None, *, title=None):
        """One panel per test: the correlation at each lag with the band.

        Parameters
        ----------
        fig : matplotlib.figure.Figure, optional
            Figure to draw in (cleared); a new one when omitted.
        title : str, optional
            Figure title.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        n = len(self.tests)
        ncols = 2 if n > 3 else 1
        nrows = math.ceil(n / ncols)
        if fig is None:
            fig = plt.figure(figsize=(5.5 * ncols, 2.2 * nrows + 0.6), layout="constrained")
        else:
            fig.clear()
        axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
        for ax, t in zip(axes, self.tests, strict=False):
            colour = np.where(np.abs(t.values) > t.band, "tab:red", "tab:blue")
            colour[~t.counted] = "0.6"
            ax.vlines(t.lags, 0.0, t.values, colors=colour, lw=1.5)
            ax.scatter(t.lags, t.values, c=colour, s=10, zorder=3)
            ax.axhline(0.0, color="k", lw=0.6)
            ax.axhline(t.band, color="k", ls="--", lw=0.9,
                       label=f"{100 * self.confidence:g} % band")
            ax.axhline(-t.band, color="k", ls="--", lw=0.9)
            verdict = "pass" if t.passed else "FAIL"
            ax.set_title(f"{t.label}: {t.n_outside}/{t.n_counted} outside "
                         f"(allowed {t.threshold}) - {verdict}", fontsize=9)
            ax.set_xlabel(r"lag $\tau$ (samples)")
            ax.set_ylabel("correlation (-)")
            lim = max(1.5 * t.band, 1.1 * t.max_abs)
            ax.set_ylim(-lim, lim)
        for ax in axes[n:]:
            ax.set_visible(False)
        axes[0].legend(loc="upper right", fontsize=8)
        fig.suptitle(title or f"Correlation tests (N = {self.n_samples}): "
                     f"{'pass' if self.passed else 'FAIL'}")
        return fig

    def to_dict(self):
        """JSON-serialisable dict."""
        return {"n_samples": self.n_samples, "max_lag": self.max_lag,
                "confidence": self.confidence, "z": self.z, "alpha": self.alpha,
                "passed": self.passed, "tests": [t.to_dict() for t in self.tests]}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`."""
        return cls(tests=tuple(CorrelationTest.from_dict(t) for t in d["tests"]),
                   n_samples=int(d["n_samples"]), max_lag=int(d["max_lag"]),
                   confidence=float(d["confidence"]), z=float(d["z"]),
                   alpha=float(d["alpha"]), passed=bool(d["passed"]))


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
        Lags ``-max_lag..max_lag`` (``0..max_lag`` for ``ee`` and ``e_eu``).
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
        If the records differ in length, are shorter than ``4 (max_lag + 1)`` samples,
        contain NaN or inf, or a correlated signal (``e``, ``u``, ``u**2``, ``e**2``,
        ``e u``, ``y``, ``y e``) is constant; if `confidence` or `alpha` is not in (0, 1).
    TypeError
        If `max_lag` is not an integer.

    Notes
    -----
    With ``N`` samples and the mean-removed, normalised correlation

    .. math:: \\phi_{ab}(\\tau) = \\frac{\\sum_t (a(t) - \\bar a)(b(t+\\tau) - \\bar b)}
              {\\sqrt{\\sum_t (a(t) - \\bar a)^2 \\sum_t (b(t) - \\bar b)^2}}

    (sum over the ``N - |tau|`` existing pairs), an adequate model gives (Billings and
    Voon 1986; DESIGN.md section 5):

    ===========  ======================================  =====================
    name         correlation                             expected
    ===========  ======================================  =====================
    ``ee``       ``phi_ee(tau)``                         ``delta(tau)``, 1..L
    ``ue``       ``phi_ue(tau)``                         0, ``-L..L``
    ``e_eu``     ``e(t)`` against ``e(t-1-tau) u(t-1-tau)``  0, ``0..L``
    ``u2_e``     ``phi_u2'e(tau)``, ``u2' = u**2 - mean(u**2)``  0, ``-L..L``
    ``u2_e2``    ``phi_u2'e2'(tau)``                     0, ``-L..L``
    ``ye_e2``    ``phi_(ye)'e2'(tau)``                   ``k delta(tau)``, ``0 < |tau| <= L``
    ``ye_u2``    ``phi_(ye)'u2'(tau)``                   0, ``-L..L``
    ===========  ======================================  =====================

    ``e_eu`` is ``phi_ab(tau + 1)`` with ``a = e u`` and ``b = e``; the products
    ``e u``, ``u**2``, ``e**2`` and ``y e`` are formed from the raw signals and then
    mean-removed like every argument of ``phi``. The last two rows are the output-based
    tests of Billings and Zhu (1994), ``(ye)'`` the mean-removed product of output and
    residual. ``phi_ee(0) = 1`` by construction and the lag-0 value of ``ye_e2`` is not
    zero for an adequate model: both are shown but not counted.

    **Band and per-lag rate.** Under the null hypothesis (``e`` white, independent of
    ``u``) each ``sqrt(N) phi(tau)`` is asymptotically standard normal, so a lag falls
    outside ``+-z/sqrt(N)`` with probability ``p = 1 - confidence`` (0.05). The sum over
    ``N - |tau|`` pairs makes the variance ``(N - |tau|)/N**2``, slightly below ``1/N``:
    the band is a little conservative at long lags.

    **Verdict.** A few lags outside the band are expected even for a perfect model (2.5
    of 50 at 95 %), so "any lag outside = fail" rejects an adequate model most of the
    time. Each test instead rejects when the number ``C`` of counted lags outside the
    band exceeds ``threshold``, the smallest ``q`` with ``P(C > q) <= alpha`` under the
    null hypothesis; ``p_value = P(C >= n_outside)``. Hence each test's false-rejection
    rate is at most ``alpha``.

    *The null distribution of C.* If the lag estimates are independent, ``C`` is
    ``Binomial(n_lags, p)`` (``null='binomial'``: ``ee``, ``e_eu`` and ``ye_e2``, where
    both correlated signals are white under the null hypothesis). When one signal is
    coloured -- ``u`` in ``ue``, ``u2'`` in ``u2_e``, ``u2_e2`` and ``ye_u2`` -- the
    estimates at lags ``tau_i`` and ``tau_j`` have correlation ``rho(tau_i - tau_j)``,
    the autocorrelation of the coloured signal (Bartlett's formula with the other signal
    white), and neighbouring lags leave the band together. For random steps held 1-4 s
    at 0.2 s the binomial threshold then rejects 17 % of adequate models instead of 5 %.
    These tests (``null='correlated'``) take the distribution of ``C`` for
    ``Z ~ N(0, R)``, ``R_ij = rho(tau_i - tau_j)`` with ``rho`` estimated from the data
    (rounded to 1e-3), from 10 000 Monte-Carlo draws with a fixed seed (reproducible;
    cached per input record).

    *Power.* The more a coloured signal is correlated over the lags, the more lags may
    lie outside by chance: for MATLAB's random steps held 5-20 s the ``ue``-type tests
    tolerate about 17 of 51, and a linear ARX of the CSTR is rejected in only 5 % of
    records. Inputs that switch often (holds 0.2-2 s) give the tests their power; see
    ``benchmarks/bench_validation.py``. The products ``u**2`` and ``e u`` are formed
    from the raw input as DESIGN.md defines them; with ``mean(u) = 2`` they largely
    repeat ``ue`` and ``ee`` (``e u = 2 e + e (u - 2)``).

    The overall verdict :attr:`CorrelationTestResult.passed` requires every
    ``p_value > alpha / n_tests`` (Bonferroni), a family-wise level ``alpha``.

    **Differences from peers.** SysIdentPy's residual helpers compute the
    autocorrelation of ``e`` as ``np.correlate(e, e)`` normalised by its lag-0 value,
    without removing the mean (a residual bias then lifts every lag), compute
    cross-correlations only for ``tau >= 0`` with the means and norms taken over each
    lag's overlap, and draw the band ``+-1.96/sqrt(2N - 1)``: narrower than the
    standard deviation ``1/sqrt(N)`` of the estimate by ``sqrt(2)``, so about 17 %
    (not 5 %) of the lags of a white residual fall outside it; they report no verdict.
    Here every argument is mean-removed over the whole record (a bias is reported by
    :class:`FitStatistics` instead), the band is ``z/sqrt(N)``, and the verdict allows
    for chance exceedances and for correlated lags.

    References
    ----------
    S. A. Billings and W. S. F. Voon, "Correlation based model validity tests for
    non-linear models", Int. J. Control 44(1), 235-244, 1986.
    S. A. Billings and Q. M. Zhu, "Nonlinear model validation using correlation tests",
    Int. J. Control 60(6), 1107-1120, 1994.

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
    max_lag = check_int("max_lag", max_lag, minimum=1)
    confidence = _check_level("confidence", confidence)
    alpha = _check_level("alpha", alpha)
    n = e.size
    if n < _min_samples(max_lag):
        raise ValueError(f"`residuals` must have at least 4 (max_lag + 1) = "
                         f"{_min_samples(max_lag)} samples for max_lag = {max_lag}; got {n}.")

    from scipy import stats

    z = float(stats.norm.ppf(0.5 * (1.0 + confidence)))
    band = z / math.sqrt(n)
    p_lag = 1.0 - confidence

    ec = _centred("residuals", e)
    uc = _centred("u", u)
    u2c = _centred("u**2", u**2)
    e2c = _centred("residuals**2", e**2)
    euc = _centred("residuals * u", e * u)
    two_sided = np.arange(-max_lag, max_lag + 1)
    one_sided = np.arange(0, max_lag + 1)
    # name: (a, b, reported lags, lag shift of the computation, lag 0 counted, coloured)
    specs = {
        "ee": (ec, ec, one_sided, 0, False, None),
        "ue": (uc, ec, two_sided, 0, True, uc),
        "e_eu": (euc, ec, one_sided, 1, True, None),
        "u2_e": (u2c, ec, two_sided, 0, True, u2c),
        "u2_e2": (u2c, e2c, two_sided, 0, True, u2c),
    }
    if y is not None:
        _centred("y", y)
        yec = _centred("y * residuals", y * e)
        specs["ye_e2"] = (yec, e2c, two_sided, 0, False, None)
        specs["ye_u2"] = (yec, u2c, two_sided, 0, True, u2c)

    tests = []
    for name, (a, b, lags, shift, count_zero, coloured) in specs.items():
        values = _normalised(a, b, lags + shift)
        counted = np.ones(lags.size, dtype=bool) if count_zero else lags != 0
        outside = counted & (np.abs(values) > band)
        sf, null = _count_sf(coloured, lags[counted], z, p_lag)
        n_outside = int(np.count_nonzero(outside))
        threshold = int(np.flatnonzero(sf[1:] <= alpha)[0]) if np.any(sf[1:] <= alpha) \
            else int(counted.sum())
        tests.append(CorrelationTest(
            name=name, lags=lags, values=values, band=band, counted=counted,
            lags_outside=lags[outside], threshold=threshold, p_value=float(sf[n_outside]),
            passed=n_outside <= threshold, null=null))
    passed = all(t.p_value > alpha / len(tests) for t in tests)
    return CorrelationTestResult(tests=tuple(tests), n_samples=n, max_lag=max_lag,
                                 confidence=confidence, z=z, alpha=alpha, passed=passed)


# -------------------------------------------------------------------- fit statistics
@dataclass(frozen=True, kw_only=True)
class FitStatistics:
    """Goodness of fit of a prediction ``yhat`` of a record ``y``.

    Attributes
    ----------
    rmse : float
        ``sqrt(mean((y - yhat)**2))`` (units of ``y``).
    nrmse : float
        ``rmse / std(y)`` (population standard deviation; 0 is perfect, 1 is as good as
        predicting the mean).
    fit_percent : float
        ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` (MATLAB's ``compare``; 100 is
        perfect), equal to ``100 (1 - nrmse)``.
    r2 : float
        ``1 - sum((y - yhat)**2) / sum((y - mean(y))**2)``, equal to ``1 - nrmse**2``.
    max_error : float
        ``max |y - yhat|``.
    mean_error : float
        ``mean(y - yhat)``, the bias (the correlation tests remove it).
    n_samples : int
        Samples compared.
    """

    rmse: float
    nrmse: float
    fit_percent: float
    r2: float
    max_error: float
    mean_error: float
    n_samples: int

    def to_dict(self):
        """JSON-serialisable dict; the infinite errors of a diverged prediction as None."""
        d = {"rmse": self.rmse, "nrmse": self.nrmse, "fit_percent": self.fit_percent,
             "r2": self.r2, "max_error": self.max_error, "mean_error": self.mean_error}
        d = {k: v if math.isfinite(v) else None for k, v in d.items()}
        return {**d, "n_samples": self.n_samples}

    def summary(self):
        """One line: RMSE, NRMSE, FIT %, R2 and max error."""
        return (f"RMSE {self.rmse:.4g}  NRMSE {self.nrmse:.4f}  FIT {self.fit_percent:.2f} %"
                f"  R2 {self.r2:.5f}  max|e| {self.max_error:.4g}  (N = {self.n_samples})")


def fit_statistics(y, yhat):
    """RMSE, NRMSE, FIT %, R2, maximum and mean error of a prediction.

    Parameters
    ----------
    y : array_like, shape (n_samples,) or (n_samples, 1)
        Measured output (not constant).
    yhat : array_like, shape (n_samples,) or (n_samples, 1)
        Prediction of `y`.

    Returns
    -------
    FitStatistics

    Raises
    ------
    ValueError
        If the lengths differ, a record is empty or not finite, or `y` is constant.

    Examples
    --------
    >>> s = fit_statistics([1.0, 2.0, 3.0, 4.0], [1.1, 1.9, 3.2, 3.8])
    >>> round(s.rmse, 4), round(s.fit_percent, 2), round(s.r2, 4), round(s.max_error, 4)
    (0.1581, 85.86, 0.98, 0.2)
    """
    y = _signal("y", y)
    yhat = _signal("yhat", yhat)
    if yhat.size != y.size:
        raise ValueError(f"`yhat` must have the same length as `y` (n_samples = {y.size}); "
                         f"got {yhat.size}.")
    if y.size < 2:
        raise ValueError(f"`y` must have at least 2 samples; got {y.size}.")
    yc = _centred("y", y)
    err = y - yhat
    ss_res = _dot(err, err)
    ss_tot = _dot(yc, yc)
    rmse = math.sqrt(ss_res / y.size)
    ratio = math.sqrt(ss_res / ss_tot)
    return FitStatistics(rmse=rmse, nrmse=ratio, fit_percent=100.0 * (1.0 - ratio),
                         r2=1.0 - ss_res / ss_tot, max_error=float(np.abs(err).max()),
                         mean_error=float(err.mean()), n_samples=int(y.size))


# ------------------------------------------------------------------ model validation
#: Prediction kinds of :func:`validate_model`, in report order.
PREDICTION_KINDS = ("one_step", "k_step", "free_run")
_KIND_TEXT = {"one_step": "one-step-ahead", "k_step": "{k}-step-ahead",
              "free_run": "free-run simulation"}


@dataclass(frozen=True, kw_only=True, eq=False)
class Prediction:
    """Predictions of one kind on one record, over the samples where they are defined.

    Attributes
    ----------
    kind : {'one_step', 'k_step', 'free_run'}
    k : int or None
        Horizon (samples) of a k-step prediction (1 for one-step, None for free run).
    t : ndarray, shape (n,)
        Sample times (s) of the compared samples.
    y, yhat : ndarray, shape (n,)
        Measured output and prediction at those times (the first ``max_lag_ + k - 1``
        samples of each segment, copied from ``y`` by the model, are left out).
    statistics : FitStatistics
    """

    kind: str
    k: int | None
    t: np.ndarray
    y: np.ndarray
    yhat: np.ndarray
    statistics: FitStatistics

    @property
    def residuals(self) -> np.ndarray:
        """``y - yhat``."""
        return self.y - self.yhat

    @property
    def diverged(self) -> bool:
        """Whether the prediction left the finite numbers (its statistics are infinite)."""
        return not math.isfinite(self.statistics.rmse)

    @property
    def description(self) -> str:
        """E.g. ``'7-step-ahead'``."""
        return _KIND_TEXT[self.kind].format(k=self.k)


@dataclass(frozen=True, kw_only=True, eq=False)
class ValidationResult:
    """Fit statistics, predictions and correlation tests of a model on named records.

    Attributes
    ----------
    predictions : dict
        ``predictions[dataset][kind]`` is a :class:`Prediction`; ``kind`` one of
        ``'one_step'``, ``'k_step'``, ``'free_run'``.
    correlation : dict
        ``correlation[dataset]``: :class:`CorrelationTestResult` of the one-step
        residuals with the input and the output.
    k : int
        Horizon of the k-step predictions (samples).
    dt : float
        Sample time (s).
    """

    predictions: dict
    correlation: dict
    k: int
    dt: float
    metadata: dict = field(default_factory=dict)

    @property
    def datasets(self) -> tuple:
        """Record names, in order."""
        return tuple(self.predictions)

    def statistics(self, dataset, kind):
        """The :class:`FitStatistics` of one record and prediction kind."""
        return self.predictions[dataset][kind].statistics

    def summary(self):
        """Tables of fit statistics and correlation-test verdicts per record."""
        lines = [f"Model validation (dt = {self.dt:g} s, k = {self.k})",
                 f"{'record':<12}{'prediction':<22}{'RMSE':>10}{'NRMSE':>9}{'FIT %':>8}"
                 f"{'R2':>9}{'max|e|':>10}{'bias':>11}{'N':>7}"]
        for name, preds in self.predictions.items():
            for p in preds.values():
                s = p.statistics
                if p.diverged:
                    lines.append(f"{name:<12}{p.description:<22}  diverged (NaN, inf or "
                                 f"overflow), N = {s.n_samples}")
                    continue
                lines.append(f"{name:<12}{p.description:<22}{s.rmse:>10.4g}{s.nrmse:>9.4f}"
                             f"{s.fit_percent:>8.2f}{s.r2:>9.5f}{s.max_error:>10.4g}"
                             f"{s.mean_error:>11.3g}{s.n_samples:>7}")
        for name, result in self.correlation.items():
            lines += ["", f"{name}: one-step residuals", result.summary()]
        return "\n".join(lines)

    def __str__(self):
        return self.summary()

    def to_dict(self):
        """JSON-serialisable dict: statistics and correlation tests (no time series)."""
        return {
            "dt": self.dt, "k": self.k, "metadata": self.metadata,
            "statistics": {name: {kind: p.statistics.to_dict() for kind, p in preds.items()}
                           for name, preds in self.predictions.items()},
            "correlation": {name: r.to_dict() for name, r in self.correlation.items()},
        }

    def plot(self, kind="one_step", *, fig=None):
        """Prediction against plant output (top) and prediction error (bottom).

        The paper's figures 4 (training data) and 5 (test data) for ``kind='one_step'``;
        the same for ``'k_step'`` and ``'free_run'``. One column per record.

        Parameters
        ----------
        kind : {'one_step', 'k_step', 'free_run'}, default='one_step'
        fig : matplotlib.figure.Figure, optional
            Figure to draw in (cleared); a new one when omitted.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        if kind not in PREDICTION_KINDS:
            raise ValueError(f"`kind` must be one of {PREDICTION_KINDS}; got {kind!r}.")
        names = self.datasets
        if fig is None:
            fig = plt.figure(figsize=(5.5 * len(names), 5.0), layout="constrained")
        else:
            fig.clear()
        axes = fig.subplots(2, len(names), squeeze=False, sharex="col",
                            gridspec_kw={"height_ratios": [2, 1]})
        for j, name in enumerate(names):
            p = self.predictions[name][kind]
            top, bottom = axes[0, j], axes[1, j]
            top.plot(p.t, p.y, color="k", lw=1.0, label="plant output")
            top.plot(p.t, p.yhat, color="tab:orange", lw=1.0, ls="--",
                     label=f"model, {p.description}")
            top.set_ylabel(r"$C_b$ (mol/l)")
            top.set_title(f"{name} data: {p.description} "
                          f"(FIT {p.statistics.fit_percent:.1f} %)", fontsize=10)
            top.legend(loc="best", fontsize=8)
            bottom.plot(p.t, p.residuals, color="tab:red", lw=0.8)
            bottom.axhline(0.0, color="k", lw=0.6)
            bottom.set_ylabel("error (mol/l)")
            bottom.set_xlabel("time (s)")
        fig.suptitle(f"Model validation: {_KIND_TEXT[kind].format(k=self.k)} prediction")
        return fig

    def plot_correlations(self, dataset=None, *, fig=None):
        """The correlation tests of one record's one-step residuals (first by default)."""
        name = self.datasets[0] if dataset is None else dataset
        if name not in self.correlation:
            raise KeyError(f"no record {name!r}; the records are {self.datasets}.")
        return self.correlation[name].plot(
            fig, title=f"Correlation tests, {name} data, one-step residuals "
                       f"(N = {self.correlation[name].n_samples})")


def _check_model(model):
    missing = [a for a in ("max_lag_", "predict_one_step", "predict_k_step", "simulate")
               if not hasattr(model, a)]
    if missing:
        raise TypeError(f"`model` must follow the NARX contract (max_lag_, "
                        f"predict_one_step, predict_k_step, simulate); "
                        f"{type(model).__name__} lacks {', '.join(missing)}.")
    return check_int("model.max_lag_", model.max_lag_, minimum=0)


def _records(name, data, model_dt):
    """The continuous segments of a dataset as ``(t, u, y)`` at the model's sample time."""
    if not all(hasattr(data, a) for a in ("u", "y", "dt")):
        raise TypeError(f"`datasets[{name!r}]` must be an IODataset (with u, y, dt); "
                        f"got {type(data).__name__}.")
    segments = data.segments() if hasattr(data, "segments") else [data]
    factor = 1
    if model_dt is not None:
        ratio = float(model_dt) / float(data.dt)
        factor = round(ratio)
        if factor < 1 or not math.isclose(ratio, factor, rel_tol=1e-9):
            raise ValueError(f"the sample time of `datasets[{name!r}]` (dt = {data.dt} s) "
                             f"must equal the model's dt_ = {model_dt} s or divide it by "
                             f"an integer.")
    out = []
    offset = 0
    for seg in segments:
        u = _signal(f"datasets[{name!r}].u", seg.u)
        y = _signal(f"datasets[{name!r}].y", seg.y)
        if u.size != y.size:
            raise ValueError(f"`datasets[{name!r}]`: u and y must have the same length; "
                             f"got {u.size} and {y.size}.")
        if factor > 1:
            from cstrctl.narx import decimate_io

            u, y = decimate_io(u, y, factor)
        t = float(data.dt) * (offset + factor * np.arange(y.size))
        offset += seg.u.shape[0]
        out.append((t, u, y))
    return out, float(data.dt) * factor


def _predict(model, kind, k, u, y, m):
    if kind == "one_step":
        yhat, start, what = model.predict_one_step(u, y), m, "predict_one_step"
    elif kind == "k_step":
        yhat, start, what = model.predict_k_step(u, y, k), m + k - 1, "predict_k_step"
    else:
        yhat, start, what = model.simulate(u, y[:m]), m, "simulate"
    yhat = np.asarray(yhat, dtype=float)
    if yhat.shape != y.shape:
        raise ValueError(f"model.{what} must return shape {y.shape}; got {yhat.shape}.")
    if kind == "one_step" and not np.all(np.isfinite(yhat[start:])):
        raise ValueError(f"model.{what} returned NaN or inf predictions.")
    return yhat, start


def _statistics(y, yhat):
    """:func:`fit_statistics`, or infinite errors when a prediction diverged."""
    with np.errstate(over="ignore", invalid="ignore"):
        if np.all(np.isfinite(yhat)) and np.all(np.isfinite((y - yhat) ** 2)):
            return fit_statistics(y, yhat)
    inf = math.inf
    return FitStatistics(rmse=inf, nrmse=inf, fit_percent=-inf, r2=-inf, max_error=inf,
                         mean_error=math.nan, n_samples=int(y.size))


def validate_model(model, datasets, *, k=7, max_lag=25, confidence=0.95, alpha=0.05):
    """Fit statistics, predictions and correlation tests of a model on one or more records.

    Parameters
    ----------
    model : object
        Follows the NARX contract: ``max_lag_``, ``predict_one_step(u, y)``,
        ``predict_k_step(u, y, k)``, ``simulate(u, y_init)``; if it has ``dt_``, each
        record's sample time must equal it or divide it by an integer (the record is
        then resampled with :func:`cstrctl.narx.decimate_io`).
    datasets : IODataset or mapping of str to IODataset
        The records, e.g. ``{"training": train, "test": test}``; a single dataset is
        named ``"data"``. A record with several segments (plant restarts) is predicted
        segment by segment and the compared samples are pooled.
    k : int, default=7
        Horizon of the k-step-ahead predictions (samples at the model's sample time;
        the controller's ``N2 = 7``).
    max_lag, confidence, alpha
        Passed to :func:`correlation_tests`, which runs on the one-step residuals.

    Returns
    -------
    ValidationResult

    Raises
    ------
    TypeError
        If `model` lacks part of the contract or a record is not a dataset.
    ValueError
        If a record is too short or at another sample time, or a one-step prediction is
        not finite. A k-step or free-run prediction that diverges (NaN, inf or overflow)
        is a result, not an error: its statistics are infinite
        (:attr:`Prediction.diverged`).

    Notes
    -----
    Predictions are compared with ``y`` from ``start = max_lag_ + k - 1`` on (one-step:
    ``k = 1``; free run: ``start = max_lag_``), the first samples being initial
    conditions copied from ``y``. The correlation tests use the one-step residuals
    ``e = y - yhat`` with the input and output at the same times; across segments they
    are concatenated, which adds at most ``max_lag`` spurious pairs per boundary.
    """
    m = _check_model(model)
    k = check_int("k", k, minimum=1)
    if isinstance(datasets, Mapping):
        if not datasets:
            raise ValueError("`datasets` must name at least one record; got an empty mapping.")
        named = dict(datasets)
    else:
        named = {"data": datasets}
    model_dt = getattr(model, "dt_", None)
    predictions, correlation = {}, {}
    dt = None
    for name, data in named.items():
        segments, dt = _records(name, data, model_dt)
        usable = [s for s in segments if s[2].size > m + k - 1]
        if not usable:
            raise ValueError(f"`datasets[{name!r}]` must have a segment longer than "
                             f"max_lag_ + k - 1 = {m + k - 1} samples; the longest has "
                             f"{max(s[2].size for s in segments)}.")
        per_kind = {}
        for kind in PREDICTION_KINDS:
            ts, ys, yhats, us = [], [], [], []
            for t, u, y in usable:
                yhat, start = _predict(model, kind, k, u, y, m)
                ts.append(t[start:])
                ys.append(y[start:])
                yhats.append(yhat[start:])
                us.append(u[start:])
            t, y, yhat = np.concatenate(ts), np.concatenate(ys), np.concatenate(yhats)
            per_kind[kind] = Prediction(
                kind=kind, k={"one_step": 1, "k_step": k, "free_run": None}[kind], t=t, y=y,
                yhat=yhat, statistics=_statistics(y, yhat))
            if kind == "one_step":
                correlation[name] = correlation_tests(
                    y - yhat, np.concatenate(us), y=y, max_lag=max_lag,
                    confidence=confidence, alpha=alpha)
        predictions[name] = per_kind
    return ValidationResult(predictions=predictions, correlation=correlation, k=k, dt=dt,
                            metadata={"model": type(model).__name__,
                                      "max_lag_": m})

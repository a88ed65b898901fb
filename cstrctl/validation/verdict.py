"""The verdict of a correlation test: its parts, its minimum N and the result objects.

A test of :func:`cstrctl.validation.correlation_tests` is ``'failed'`` when one of three
parts rejects at level ``alpha / 3`` -- the number of lags outside the band, the largest
correlation at the low lags ``|tau| <= 3``, the largest at any lag -- and otherwise
``'passed'`` or, on a record too short for the test to have power, ``'insufficient
data'`` (docs/design.md section 5; the rule was chosen by the power study
``benchmarks/bench_verdict_power.py``). :class:`CorrelationTest` and
:class:`CorrelationTestResult` carry the verdicts with everything needed to check them;
the figure is drawn by :mod:`cstrctl.plotting.validation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from cstrctl.plotting.validation import correlation_tests_plot
from cstrctl.validation._nulls import _sidak_isf

__all__ = [
    "LOW_LAG",
    "MIN_EFFECT",
    "MIN_POWER",
    "VERDICTS",
    "VERDICT_PARTS",
    "CorrelationTest",
    "CorrelationTestResult",
]

#: Verdicts of a correlation test, and of a set of them (docs/design.md section 5).
VERDICTS = ("passed", "failed", "insufficient data")

#: The parts of each test's verdict, each at level ``alpha / 3``: the number of lags
#: outside the band, the largest correlation at the low lags, at any lag.
VERDICT_PARTS = ("count", "low lags", "max")

#: The low lags of a test are its counted lags with ``|tau| <= LOW_LAG`` (samples).
LOW_LAG = 3

#: A test may pass only on records long enough to detect a correlation of
#: ``MIN_EFFECT`` at a low lag with probability ``MIN_POWER`` (AR(1) residuals with
#: coefficient 0.2 have ``phi_ee(1) = 0.2``).
MIN_EFFECT = 0.2
MIN_POWER = 0.8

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


# ---------------------------------------------------------------------- the verdict
def _combined(p_part):
    """A part's p-value as the test's: Bonferroni over the parts of a verdict."""
    return min(1.0, len(VERDICT_PARTS) * p_part)


def _power_min_samples(n_low, level):
    """The N at which the low-lag part (at `level`, over `n_low` lags) detects AR(1)
    residuals with coefficient :data:`MIN_EFFECT` with probability :data:`MIN_POWER`.

    For AR(1) residuals with coefficient ``rho`` the mean-removed ``phi_ee(1)`` has mean
    ``rho - (1 + 4 rho) / N`` (Kendall 1954) and standard deviation
    ``sqrt((1 - rho**2) / N)`` (Bartlett 1946). Lag 1 alone then reaches the power
    when ``sqrt(N) rho - (1 + 4 rho) / sqrt(N) = c + Phi^{-1}(MIN_POWER) sqrt(1 - rho**2)``,
    a quadratic in ``sqrt(N)``, with ``c`` the Sidak critical value of ``n_low``
    independent lags, which bounds that of correlated lags from above (Sidak's
    inequality): the same N serves every null.
    """
    rho = MIN_EFFECT
    rhs = _sidak_isf(level, n_low) + stats.norm.ppf(MIN_POWER) * math.sqrt(1 - rho**2)
    root_n = (rhs + math.sqrt(rhs**2 + 4 * rho * (1 + 4 * rho))) / (2 * rho)
    return math.ceil(root_n**2)


# -------------------------------------------------------------------- test results
@dataclass(frozen=True, kw_only=True, eq=False)
class CorrelationTest:
    """One correlation test: the correlation at each lag, the bands and the verdict.

    Parameters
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
        The most lags outside the band the count part tolerates (at ``alpha / 3``).
    low_lag : int
        The low lags are the counted lags with ``|tau| <= low_lag`` (:data:`LOW_LAG`).
    low_band : float
        Half-width of the low-lag band: the low-lag part rejects when a low lag's
        ``|phi|`` exceeds it (at ``alpha / 3``).
    max_band : float
        Half-width of the band of every counted lag: the max part rejects when any
        ``|phi|`` exceeds it (at ``alpha / 3``).
    p_count, p_low, p_max : float
        Null probabilities of at least ``n_outside`` lags outside the band, of a low-lag
        ``max |phi|`` at least as large as observed, and of a ``max |phi|`` over every
        counted lag at least as large.
    p_value : float
        The test's p-value, ``min(1, 3 min(p_count, p_low, p_max))`` (Bonferroni over
        the three parts).
    alpha : float
        Level of the verdict.
    null : {'binomial', 'correlated'}
        How the null distributions were obtained (see :func:`correlation_tests`).
    n_samples : int
        Residual samples ``N``.
    min_samples : int
        Fewest samples for which the test may pass (see :func:`correlation_min_samples`).
    verdict : {'passed', 'failed', 'insufficient data'}
        ``'failed'`` if a part rejects (``p_value <= alpha``), whatever ``N``;
        otherwise ``'insufficient data'`` if ``n_samples < min_samples``, else
        ``'passed'``.
    """

    name: str
    lags: np.ndarray
    values: np.ndarray
    band: float
    counted: np.ndarray
    lags_outside: np.ndarray
    threshold: int
    low_lag: int
    low_band: float
    max_band: float
    p_count: float
    p_low: float
    p_max: float
    p_value: float
    alpha: float
    null: str
    n_samples: int
    min_samples: int
    verdict: str

    @property
    def label(self) -> str:
        """Mathtext label for plots, e.g. ``$\\phi_{ee}(\\tau)$``."""
        return _LABELS[self.name]

    @property
    def text(self) -> str:
        """Plain-text name, e.g. ``phi_e(eu)``."""
        return _TEXT[self.name]

    @property
    def passed(self) -> bool:
        """Whether the verdict is ``'passed'`` (False for insufficient data)."""
        return self.verdict == "passed"

    @property
    def n_outside(self) -> int:
        """Number of counted lags outside the band."""
        return int(self.lags_outside.size)

    @property
    def n_counted(self) -> int:
        """Number of lags that enter the verdict."""
        return int(np.count_nonzero(self.counted))

    @property
    def low(self) -> np.ndarray:
        """Mask of the low lags (counted, ``|tau| <= low_lag``), shape (n_lags,)."""
        return self.counted & (np.abs(self.lags) <= self.low_lag)

    @property
    def max_abs(self) -> float:
        """Largest ``|correlation|`` over the counted lags."""
        return float(np.abs(self.values[self.counted]).max())

    @property
    def max_abs_low(self) -> float:
        """Largest ``|correlation|`` over the low lags."""
        return float(np.abs(self.values[self.low]).max())

    @property
    def rejected_by(self) -> tuple:
        """The parts of the verdict that reject (of :data:`VERDICT_PARTS`)."""
        p = (self.p_count, self.p_low, self.p_max)
        return tuple(part for part, pi in zip(VERDICT_PARTS, p, strict=True)
                     if _combined(pi) <= self.alpha)

    @property
    def verdict_text(self) -> str:
        """E.g. ``'pass'``, ``'FAIL (low lags)'``, ``'insufficient data (N < 391)'``."""
        if self.verdict == "failed":
            return f"FAIL ({', '.join(self.rejected_by)})"
        if self.verdict == "insufficient data":
            return f"insufficient data (N < {self.min_samples})"
        return "pass"

    def to_dict(self):
        """JSON-serialisable dict (arrays as lists).

        Returns
        -------
        dict
            The fields, plus ``n_outside``, ``n_counted``, ``passed`` and
            ``rejected_by``.
        """
        return {
            "name": self.name, "lags": self.lags.tolist(), "values": self.values.tolist(),
            "band": self.band, "counted": self.counted.tolist(),
            "lags_outside": self.lags_outside.tolist(), "n_outside": self.n_outside,
            "n_counted": self.n_counted, "threshold": self.threshold,
            "low_lag": self.low_lag, "low_band": self.low_band, "max_band": self.max_band,
            "p_count": self.p_count, "p_low": self.p_low, "p_max": self.p_max,
            "p_value": self.p_value, "alpha": self.alpha, "null": self.null,
            "n_samples": self.n_samples, "min_samples": self.min_samples,
            "verdict": self.verdict, "passed": self.passed,
            "rejected_by": list(self.rejected_by),
        }

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            As returned by :meth:`to_dict` (after a JSON round trip).

        Returns
        -------
        CorrelationTest

        Raises
        ------
        ValueError
            If the verdict is not one of :data:`VERDICTS`.
        """
        verdict = _checked_verdict(d["verdict"])
        return cls(name=str(d["name"]), lags=np.asarray(d["lags"], dtype=np.int64),
                   values=np.asarray(d["values"], dtype=float), band=float(d["band"]),
                   counted=np.asarray(d["counted"], dtype=bool),
                   lags_outside=np.asarray(d["lags_outside"], dtype=np.int64),
                   threshold=int(d["threshold"]), low_lag=int(d["low_lag"]),
                   low_band=float(d["low_band"]), max_band=float(d["max_band"]),
                   p_count=float(d["p_count"]), p_low=float(d["p_low"]),
                   p_max=float(d["p_max"]), p_value=float(d["p_value"]),
                   alpha=float(d["alpha"]), null=str(d["null"]),
                   n_samples=int(d["n_samples"]), min_samples=int(d["min_samples"]),
                   verdict=verdict)



def _checked_verdict(value):
    """`value` as one of :data:`VERDICTS` (a file's verdict), else ValueError."""
    verdict = str(value)
    if verdict not in VERDICTS:
        raise ValueError(f"`verdict` must be one of {VERDICTS}; got {verdict!r}.")
    return verdict

@dataclass(frozen=True, kw_only=True, eq=False)
class CorrelationTestResult:
    """The correlation tests of one residual record, with their verdicts.

    Parameters
    ----------
    tests : tuple of CorrelationTest
        In the order of :data:`CORRELATION_TESTS` (the Billings-Zhu tests only if the
        output was given). Index the result by name: ``result["e_eu"]``.
    n_samples : int
        Residual samples ``N``.
    max_lag : int
        Largest lag tested (samples).
    confidence : float
        Confidence level of the band (0.95: a lag of a white residual falls outside with
        probability 0.05).
    z : float
        Normal quantile of the band, ``Phi^{-1}((1 + confidence) / 2)`` (1.96 at 95 %).
    alpha : float
        Level of each test's verdict (its false-rejection rate is at most ``alpha``).
    min_samples : int
        Fewest samples for which the overall verdict may pass
        (:func:`correlation_min_samples` of this set of tests).
    verdict : {'passed', 'failed', 'insufficient data'}
        Overall verdict at family-wise level ``alpha``: ``'failed'`` if a test has
        ``p_value <= alpha / n_tests`` (Bonferroni, so an adequate model fails the whole
        set with probability at most ``alpha``); otherwise ``'insufficient data'`` if
        ``n_samples < min_samples``, else ``'passed'``.
    """

    tests: tuple
    n_samples: int
    max_lag: int
    confidence: float
    z: float
    alpha: float
    min_samples: int
    verdict: str

    @property
    def passed(self) -> bool:
        """Whether the overall verdict is ``'passed'`` (False for insufficient data)."""
        return self.verdict == "passed"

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
        """Names of the tests whose verdict (at level ``alpha``) is ``'failed'``."""
        return tuple(t.name for t in self.tests if t.verdict == "failed")

    @property
    def insufficient(self) -> tuple:
        """Names of the tests whose verdict is ``'insufficient data'``."""
        return tuple(t.name for t in self.tests if t.verdict == "insufficient data")

    @property
    def n_passed(self) -> int:
        """Number of tests whose verdict is ``'passed'``."""
        return sum(t.passed for t in self.tests)

    @property
    def nonlinear_failed(self) -> bool:
        """Whether any test of a nonlinear effect (all but ``ee`` and ``ue``) failed."""
        return any(n in self.failed for n in _NONLINEAR)

    @property
    def verdict_text(self) -> str:
        """E.g. ``'pass'``, ``'FAIL (ee, ue)'``, ``'insufficient data (N < 504)'``."""
        if self.verdict == "failed":
            level = self.alpha / len(self.tests)
            return f"FAIL ({', '.join(t.name for t in self.tests if t.p_value <= level)})"
        if self.verdict == "insufficient data":
            return f"insufficient data (N < {self.min_samples})"
        return "pass"

    def summary(self):
        """A table: per test the lags outside the band, the low-lag and largest
        correlations against their bands, the p-value, the minimum N and the verdict.

        Returns
        -------
        str
        """
        t0 = self.tests[0]
        lines = [f"Correlation tests: N = {self.n_samples}, band +-{self.z:.3f}/sqrt(N) = "
                 f"+-{self.band:.4f} ({100 * self.confidence:g} %); each test at "
                 f"alpha = {self.alpha:g}, split over the count, the lags "
                 f"|tau| <= {t0.low_lag} and every lag",
                 f"{'test':<14}{'lags':>9}{'outside':>9}{'allowed':>8}"
                 f"{'|tau|<=' + str(t0.low_lag) + ' (band)':>20}{'max|phi| (band)':>18}"
                 f"{'p':>9}{'N_min':>7}  verdict"]
        for t in self.tests:
            lags = t.lags[t.counted]
            span = f"{lags.min()}..{lags.max()}"
            low = f"{t.max_abs_low:.4f} ({t.low_band:.3f})"
            every = f"{t.max_abs:.4f} ({t.max_band:.3f})"
            lines.append(f"{t.text:<14}{span:>9}{t.n_outside:>9}{t.threshold:>8}{low:>20}"
                         f"{every:>18}{t.p_value:>9.2g}{t.min_samples:>7}  {t.verdict_text}")
        lines.append(f"overall (Bonferroni, family-wise alpha = {self.alpha:g}, "
                     f"N_min = {self.min_samples}): {self.verdict_text}")
        return "\n".join(lines)

    def __str__(self):
        return self.summary()

    def plot(self, fig=None, *, title=None):
        """One panel per test: the correlation at each lag with the bands and verdict.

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
        return correlation_tests_plot(self, fig, title=title)

    def to_dict(self):
        """JSON-serialisable dict.

        Returns
        -------
        dict
            The fields, ``passed``, and each test as :meth:`CorrelationTest.to_dict`.
        """
        return {"n_samples": self.n_samples, "max_lag": self.max_lag,
                "confidence": self.confidence, "z": self.z, "alpha": self.alpha,
                "min_samples": self.min_samples, "verdict": self.verdict,
                "passed": self.passed, "tests": [t.to_dict() for t in self.tests]}

    @classmethod
    def from_dict(cls, d):
        """Inverse of :meth:`to_dict`.

        Parameters
        ----------
        d : dict
            As returned by :meth:`to_dict` (after a JSON round trip).

        Returns
        -------
        CorrelationTestResult

        Raises
        ------
        ValueError
            If a verdict is not one of :data:`VERDICTS`.
        """
        verdict = _checked_verdict(d["verdict"])
        return cls(tests=tuple(CorrelationTest.from_dict(t) for t in d["tests"]),
                   n_samples=int(d["n_samples"]), max_lag=int(d["max_lag"]),
                   confidence=float(d["confidence"]), z=float(d["z"]),
                   alpha=float(d["alpha"]), min_samples=int(d["min_samples"]),
                   verdict=verdict)

"""Figures of the model validation: correlation tests and predictions against the plant.

:func:`correlation_tests_plot` draws a :class:`~cstrctl.validation.CorrelationTestResult`
(one panel per test: the bands of the three parts of its verdict and the verdict, see
docs/design.md section 5); :func:`validation_plot` draws the
predictions of a :class:`~cstrctl.validation.ValidationResult` against the plant output
with their error (the paper's figures 4 and 5), and :func:`validation_correlations_plot`
the correlation tests of one of its records. The results are read duck typed; matplotlib
is imported only when drawing.
"""

from __future__ import annotations

import math

import numpy as np

from cstrctl._constants import PREDICTION_KINDS
from cstrctl.plotting._display import envelope

__all__ = ["correlation_tests_plot", "validation_correlations_plot", "validation_plot"]


def correlation_tests_plot(result, fig=None, *, title=None):
    """One panel per test: the correlation at each lag, the bands and the verdict.

    Lags outside the band are red, the lags that do not enter the verdict grey. Each
    panel draws the three parts of the verdict -- the band that counts lags outside,
    the low-lag band over ``|tau| <= low_lag`` and the band of the largest lag -- and
    its title the count and the verdict (``pass``, ``FAIL (part, ...)`` or
    ``insufficient data (N < N_min)``).

    Parameters
    ----------
    result : CorrelationTestResult
        The tests to draw (see :func:`cstrctl.validation.correlation_tests`).
    fig : matplotlib.figure.Figure, optional
        Figure to draw in (cleared); a new one when omitted.
    title : str, optional
        Figure title; by default the number of samples and the overall verdict.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    n = len(result.tests)
    ncols = 2 if n > 3 else 1
    nrows = math.ceil(n / ncols)
    if fig is None:
        fig = plt.figure(figsize=(5.5 * ncols, 2.2 * nrows + 0.6), layout="constrained")
    else:
        fig.clear()
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, t in zip(axes, result.tests, strict=False):
        colour = np.where(np.abs(t.values) > t.band, "tab:red", "tab:blue")
        colour[~t.counted] = "0.6"
        ax.vlines(t.lags, 0.0, t.values, colors=colour, lw=1.5)
        ax.scatter(t.lags, t.values, c=colour, s=10, zorder=3)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.axhline(t.band, color="k", ls="--", lw=0.9,
                   label=f"{100 * result.confidence:g} % band (count)")
        ax.axhline(-t.band, color="k", ls="--", lw=0.9)
        low = t.lags[t.low]
        span = [low.min() - 0.5, low.max() + 0.5]
        ax.plot(span, [t.low_band] * 2, color="tab:green", ls=":", lw=1.5,
                label=rf"low lags $|\tau| \leq {t.low_lag}$")
        ax.plot(span, [-t.low_band] * 2, color="tab:green", ls=":", lw=1.5)
        ax.axhline(t.max_band, color="tab:purple", ls="-.", lw=0.9, label="any lag (max)")
        ax.axhline(-t.max_band, color="tab:purple", ls="-.", lw=0.9)
        ax.set_title(f"{t.label}: {t.n_outside}/{t.n_counted} outside "
                     f"(allowed {t.threshold}) - {t.verdict_text}", fontsize=9)
        ax.set_xlabel(r"lag $\tau$ (samples)")
        ax.set_ylabel("correlation (-)")
        lim = max(1.15 * t.max_band, 1.1 * t.max_abs)
        ax.set_ylim(-lim, lim)
    for ax in axes[n:]:
        ax.set_visible(False)
    axes[0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title or f"Correlation tests (N = {result.n_samples}): "
                 f"{result.verdict_text}")
    return fig


def validation_plot(result, kind="one_step", *, fig=None):
    """Prediction against plant output (top) and prediction error (bottom).

    The paper's figures 4 (training data) and 5 (test data) for ``kind='one_step'``;
    the same for ``'k_step'`` and ``'free_run'``. One column per record.

    Parameters
    ----------
    result : ValidationResult
        The validation to draw (see :func:`cstrctl.validation.validate_model`).
    kind : {'one_step', 'k_step', 'free_run'}, default='one_step'
        Which prediction to draw.
    fig : matplotlib.figure.Figure, optional
        Figure to draw in (cleared); a new one when omitted.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ValueError
        If `kind` is not one of the prediction kinds.
    """
    if kind not in PREDICTION_KINDS:
        raise ValueError(f"`kind` must be one of {PREDICTION_KINDS}; got {kind!r}.")
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    names = result.datasets
    if fig is None:
        fig = plt.figure(figsize=(5.5 * len(names), 5.0), layout="constrained")
    else:
        fig.clear()
    axes = fig.subplots(2, len(names), squeeze=False, sharex="col",
                        gridspec_kw={"height_ratios": [2, 1]})
    for j, name in enumerate(names):
        p = result.predictions[name][kind]
        top, bottom = axes[0, j], axes[1, j]
        # long records drawn by their min-max envelope (_display.py): the same look
        top.plot(*envelope(p.t, p.y), color="k", lw=1.0, label="plant output")
        top.plot(*envelope(p.t, p.yhat), color="tab:orange", lw=1.0, ls="--",
                 label=f"model, {p.description}")
        top.set_ylabel(r"$C_b$ (mol/l)")
        top.set_title(f"{name} data: {p.description} "
                      f"(FIT {p.statistics.fit_percent:.1f} %)", fontsize=10)
        top.legend(loc="best", fontsize=8)
        bottom.plot(*envelope(p.t, p.residuals), color="tab:red", lw=0.8)
        bottom.axhline(0.0, color="k", lw=0.6)
        bottom.set_ylabel("error (mol/l)")
        bottom.set_xlabel("time (s)")
    description = result.predictions[names[0]][kind].description  # e.g. '7-step-ahead'
    fig.suptitle(f"Model validation: {description} prediction")
    return fig


def validation_correlations_plot(result, dataset=None, *, fig=None):
    """The correlation tests of one record's one-step residuals (first by default).

    Parameters
    ----------
    result : ValidationResult
        The validation whose correlation tests to draw.
    dataset : str, optional
        Record name (one of ``result.datasets``); the first record when omitted.
    fig : matplotlib.figure.Figure, optional
        Figure to draw in (cleared); a new one when omitted.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    KeyError
        If `result` has no record `dataset`.
    """
    name = result.datasets[0] if dataset is None else dataset
    if name not in result.correlation:
        raise KeyError(f"no record {name!r}; the records are {result.datasets}.")
    return correlation_tests_plot(
        result.correlation[name], fig,
        title=f"Correlation tests, {name} data, one-step residuals "
              f"(N = {result.correlation[name].n_samples}): "
              f"{result.correlation[name].verdict_text}")

"""Assertions on identified models: prediction errors and white one-step residuals.

Both helpers go through :func:`cstrctl.validation.validate_model`, so a model is judged
exactly as the workflow's validation stage judges it: at its own sample time (a finer
record is resampled), segment by segment, with the verdicts of the correlation tests.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from cstrctl.testing._checks import check_bound, check_level, check_positive_int
from cstrctl.validation import (
    CORRELATION_TESTS,
    PREDICTION_KINDS,
    min_residuals,
    validate_model,
)

__all__ = ["assert_prediction_error", "assert_residuals_white"]

#: What a rejection of each correlation test usually means, and what to try.
_MEANING = {
    "ee": "the residuals are correlated with their own past, usually missing dynamics: "
          "add output lags or input memory (more input lags, input_blocks)",
    "ue": "the residuals are correlated with the input, so input dynamics are missing: "
          "add input lags or input memory, or check the input delay",
    "e_eu": "the residuals depend on past residuals times inputs: a nonlinear term is "
            "missing: more hidden units or more lags",
    "u2_e": "the residuals depend on the squared input: a nonlinear effect of the input "
            "is missing: more hidden units or input lags",
    "u2_e2": "the size of the residuals depends on the squared input: the model misses a "
             "nonlinear effect of the input in part of the input range",
    "ye_e2": "(Billings-Zhu output test) the output times the residual predicts the "
             "squared residual: nonlinear dynamics are missing: more hidden units or "
             "output lags",
    "ye_u2": "(Billings-Zhu output test) the output times the residual is correlated with "
             "the squared input: a nonlinear effect of the input is missing",
}
_GENERIC_MEANING = "the residuals are not independent of the signals of this test"

#: Lags listed in a message before it is cut with "...".
_MAX_LAGS_SHOWN = 12

_CONTRACT = ("max_lag_", "predict_one_step", "predict_k_step", "simulate")


def _check_model_and_data(model, data):
    missing = [a for a in _CONTRACT if not hasattr(model, a)]
    if missing:
        raise TypeError(f"`model` must follow the NARX contract ({', '.join(_CONTRACT)}); "
                        f"{type(model).__name__} lacks {', '.join(missing)}.")
    if not all(hasattr(data, a) for a in ("u", "y", "dt")):
        raise TypeError(f"`data` must be an IODataset (with u, y and dt); got "
                        f"{type(data).__name__}.")


def _check_tests(tests):
    """The selected test names as a tuple, or None for every test."""
    if tests is None:
        return None
    names = (tests,) if isinstance(tests, str) else tests
    if not isinstance(names, Iterable):
        raise TypeError(f"`tests` must be a test name or a sequence of them; got "
                        f"{type(tests).__name__}.")
    names = tuple(names)
    unknown = [n for n in names if n not in CORRELATION_TESTS]
    if unknown or not names:
        raise ValueError(f"`tests` must name one or more of {CORRELATION_TESTS}; got "
                         f"{tests!r}.")
    return tuple(dict.fromkeys(names))


def _n_residuals(model, data):
    """``(N, factor)``: the one-step residuals :func:`validate_model` will test.

    Each segment of `data` is resampled to the model's sample time (``factor`` samples
    per model sample, a trailing incomplete block dropped) and loses its first
    ``max_lag_`` samples, which are initial conditions.
    """
    m = int(model.max_lag_)
    model_dt = getattr(model, "dt_", None)
    factor = 1
    if model_dt is not None:
        ratio = float(model_dt) / float(data.dt)
        factor = round(ratio)
        if factor < 1 or not math.isclose(ratio, factor, rel_tol=1e-9):
            raise ValueError(f"the sample time of `data` (dt = {data.dt:g} s) must equal the "
                             f"model's dt_ = {model_dt:g} s or divide it by an integer.")
    segments = data.segments() if hasattr(data, "segments") else [data]
    n = sum(max(0, len(seg.y) // factor - m) for seg in segments)
    return n, factor


def _lags_text(lags):
    shown = ", ".join(str(v) for v in lags[:_MAX_LAGS_SHOWN].tolist())
    return shown + (", ..." if lags.size > _MAX_LAGS_SHOWN else "")


def _failure_line(test, confidence, level):
    meaning = _MEANING.get(test.name, _GENERIC_MEANING)
    # a Monte-Carlo null gives p = 0 when no draw reached the count
    p = f"p = {test.p_value:.2g}" if test.p_value > 0 else "p ~ 0"
    why = []
    if "count" in test.rejected_by:
        why.append(f"{test.n_outside} of {test.n_counted} lags outside the "
                   f"{100 * confidence:g} % band +-{test.band:.4f} (lags "
                   f"{_lags_text(test.lags_outside)}), more than the {test.threshold} allowed")
    if "low lags" in test.rejected_by:
        why.append(f"max |phi| {test.max_abs_low:.3f} at the lowest lags |tau| <= "
                   f"{test.low_lag} exceeds {test.low_band:.3f}")
    if "max" in test.rejected_by:
        why.append(f"max |phi| {test.max_abs:.3f} over all lags exceeds {test.max_band:.3f}")
    return (f"{test.text} has {'; '.join(why)} (a white residual does this with "
            f"probability <= {level:.2g}; {p}): {meaning}.")


def assert_residuals_white(model, data, *, tests=None, alpha=0.05, max_lag=25,
                           confidence=0.95):
    """Assert that a model's one-step residuals pass the correlation tests.

    The residuals ``e = y - yhat`` of the one-step predictions of `model` on `data` are
    tested with :func:`cstrctl.validation.correlation_tests` (Billings and Voon 1986;
    Billings and Zhu 1994), and each selected test's own verdict is used.

    Parameters
    ----------
    model : object
        Follows the NARX contract (``max_lag_``, ``predict_one_step``,
        ``predict_k_step``, ``simulate``; ``dt_`` if it runs at a multiple of the
        record's sample time), e.g. a fitted :class:`cstrctl.narx.NARXModel`.
    data : IODataset
        The record, usually a separate test record (the plugin's ``cstrctl_test_data``).
    tests : str or sequence of str, optional
        Names from :data:`cstrctl.validation.CORRELATION_TESTS` (``'ee'``, ``'ue'``,
        ``'e_eu'``, ``'u2_e'``, ``'u2_e2'``, ``'ye_e2'``, ``'ye_u2'``); all of them by
        default.
    alpha : float, default=0.05
        Family-wise level: an adequate model (white residuals independent of the input)
        fails the assertion with probability at most `alpha`.
    max_lag : int, default=25
        Lags ``-max_lag..max_lag`` of the correlations.
    confidence : float, default=0.95
        Confidence level of each test's band ``+-z/sqrt(N)``.

    Returns
    -------
    CorrelationTestResult
        Every test at level ``alpha / n_selected``, for further checks.

    Raises
    ------
    AssertionError
        If a selected test rejects, naming each failing test with the lags outside the
        band, the number allowed, its p-value and what the failure usually means; or
        if the record gives fewer one-step residuals than the tests need
        (``4 (max_lag + 1)``): "insufficient data", never a pass.
    TypeError
        If `model` lacks part of the contract, `data` is not a dataset, or `max_lag`
        is not an integer.
    ValueError
        If `tests` names an unknown test, `alpha` or `confidence` is not in (0, 1),
        `max_lag` < 1, or the record's sample time does not divide the model's (checked
        before the length, so a wrong record is not reported as a short one).

    See Also
    --------
    cstrctl.validation.correlation_tests : the tests and their null distributions.

    Notes
    -----
    Each selected test is run at level ``alpha / n_selected`` (Bonferroni) and the
    assertion fails if any of them rejects, which for all seven tests is the overall
    verdict :attr:`CorrelationTestResult.passed` at level `alpha`. A test rejects when
    more lags lie outside the band than an adequate model leaves outside with
    probability ``alpha / n_selected``: a few lags outside are expected by chance.

    Examples
    --------
    A NARX model fitted to a noise-free record leaves structured residuals:

    >>> import numpy as np
    >>> from cstrctl.data import IODataset
    >>> from cstrctl.narx import NARXModel
    >>> rng = np.random.default_rng(0)
    >>> u = np.repeat(rng.uniform(-1, 1, 100), 10)
    >>> y = np.zeros(u.size)
    >>> for t in range(1, u.size):
    ...     y[t] = 0.8 * y[t - 1] + 0.3 * np.tanh(u[t - 1])
    >>> data = IODataset(u=u, y=y, dt=1.0)
    >>> model = NARXModel(n_output_lags=1, n_input_lags=1, hidden_layer_size=2,
    ...                   random_state=0).fit(data)
    >>> try:
    ...     assert_residuals_white(model, data, tests=["ee"])
    ... except AssertionError as exc:
    ...     print(str(exc).splitlines()[1].split(" (")[0])
      - phi_ee has 9 of 25 lags outside the 95 % band +-0.0620
    """
    __tracebackhide__ = True  # pytest shows the caller's line, not this one
    names = _check_tests(tests)
    alpha = check_level("alpha", alpha)
    confidence = check_level("confidence", confidence)
    max_lag = check_positive_int("max_lag", max_lag)
    _check_model_and_data(model, data)
    n, factor = _n_residuals(model, data)
    need = min_residuals(max_lag)
    if n < need:
        resampled = (f", resampled by {factor} to the model's dt_ = {model.dt_:g} s"
                     if factor > 1 else "")
        raise AssertionError(
            f"insufficient data: the correlation tests need at least "
            f"4 (max_lag + 1) = {need} one-step residuals for "
            f"max_lag = {max_lag}, and the record gives {n} ({len(data.y)} samples of "
            f"{data.dt:g} s{resampled}, less max_lag_ = {model.max_lag_} initial samples "
            f"per segment). With so few samples the tests cannot tell white residuals "
            f"from structured ones: use a longer record or a smaller max_lag.")
    n_family = len(names) if names is not None else len(CORRELATION_TESTS)
    level = alpha / n_family
    result = validate_model(model, data, k=1, max_lag=max_lag, confidence=confidence,
                            alpha=level).correlation["data"]
    selected = names if names is not None else result.names
    failed = [result[name] for name in selected if result[name].verdict == "failed"]
    short = [result[name] for name in selected if result[name].verdict == "insufficient data"]
    if not failed and not short:
        return result
    if not failed:
        raise AssertionError(
            f"insufficient data: {len(short)} of {len(selected)} correlation tests did not "
            f"reject, but on N = {result.n_samples} residuals they have too little power "
            f"to call the residuals white ("
            + ", ".join(f"{t.name} needs N >= {t.min_samples}" for t in short)
            + "): use a longer record (at the model's sample time).\n\n" + result.summary())
    lines = [f"the one-step residuals of {type(model).__name__} are not white: "
             f"{len(failed)} of {len(selected)} correlation tests fail (N = "
             f"{result.n_samples} residuals, lags up to {max_lag}, family-wise alpha = "
             f"{alpha:g}: each test at alpha / {n_family} = {level:.2g}):"]
    lines += [f"  - {_failure_line(t, confidence, level)}" for t in failed]
    raise AssertionError("\n".join(lines) + "\n\n" + result.summary())


_KIND_HINTS = {
    "one_step": "The model misses even one step ahead: check that the record is at the "
                "model's sample time and that its lags are right, then train longer "
                "(max_nfev) or use more hidden units.",
    "k_step": "The error grows over the {k} steps ({horizon:g} s): train on multi-step "
              "errors (loss='k_step', horizon={k}) or give the model the input memory "
              "that the slow level needs (more input lags, input_blocks).",
    "free_run": "A model fed its own outputs drifts when it lacks the slow dynamics (the "
                "level h, which only the input history shows): give it input memory "
                "(more input lags, input_blocks, a longer sample time) or train it on "
                "the simulation error (loss='free_run').",
}


def assert_prediction_error(model, data, *, kind="free_run", k=7, max_nrmse):
    """Assert that a model's one-step, k-step or free-run NRMSE is small enough.

    Parameters
    ----------
    model : object
        Follows the NARX contract (``max_lag_``, ``predict_one_step``,
        ``predict_k_step``, ``simulate``; ``dt_`` if it runs at a multiple of the
        record's sample time), e.g. a fitted :class:`cstrctl.narx.NARXModel`.
    data : IODataset
        The record, usually a separate test record (the plugin's ``cstrctl_test_data``).
    kind : {'free_run', 'k_step', 'one_step'}, default='free_run'
        Which prediction: the simulation fed with its own outputs, the prediction `k`
        samples ahead, or one sample ahead.
    k : int, default=7
        Horizon of ``kind='k_step'`` in samples at the model's sample time (the
        controller's ``N2 = 7``); not used by the other kinds.
    max_nrmse : float
        Largest accepted ``NRMSE = RMSE / std(y)`` (0 is perfect, 1 is no better than
        predicting the mean of ``y``).

    Returns
    -------
    FitStatistics
        RMSE, NRMSE, FIT %, R2, maximum and mean error of the prediction.

    Raises
    ------
    AssertionError
        If the NRMSE exceeds `max_nrmse` or the prediction diverged (NaN, inf or
        overflow), with the statistics, the one-step NRMSE for comparison and what
        the failure usually means.
    TypeError
        If `model` lacks part of the contract, `data` is not a dataset, or `k` is not
        an integer.
    ValueError
        If `kind` is unknown, `k` < 1, `max_nrmse` is negative or not finite, or the
        record is too short for the model's lags or at a sample time that does not
        divide the model's.

    Notes
    -----
    The predictions and their statistics are those of
    :func:`cstrctl.validation.validate_model`: compared from sample
    ``max_lag_ + k - 1`` of each segment on (free run: ``max_lag_``), the earlier
    samples being initial conditions copied from ``y``.

    Examples
    --------
    >>> import numpy as np
    >>> from cstrctl.data import IODataset
    >>> from cstrctl.narx import NARXModel
    >>> rng = np.random.default_rng(0)
    >>> u = np.repeat(rng.uniform(-1, 1, 60), 10)
    >>> y = np.zeros(u.size)
    >>> for t in range(1, u.size):
    ...     y[t] = 0.8 * y[t - 1] + 0.3 * np.tanh(u[t - 1])
    >>> data = IODataset(u=u, y=y, dt=1.0)
    >>> model = NARXModel(n_output_lags=1, n_input_lags=1, hidden_layer_size=2,
    ...                   random_state=0).fit(data)
    >>> stats = assert_prediction_error(model, data, kind="free_run", max_nrmse=0.01)
    >>> bool(stats.nrmse < 0.01)
    True
    """
    __tracebackhide__ = True  # pytest shows the caller's line, not this one
    if kind not in PREDICTION_KINDS:
        raise ValueError(f"`kind` must be one of {PREDICTION_KINDS}; got {kind!r}.")
    k = check_positive_int("k", k)
    max_nrmse = check_bound("max_nrmse", max_nrmse)
    _check_model_and_data(model, data)
    # the correlation tests that validate_model also runs are not wanted here: the
    # shortest lag keeps their cost and their minimum record length (8 samples) small
    result = validate_model(model, data, k=k, max_lag=1)
    prediction = result.predictions["data"][kind]
    s = prediction.statistics
    if not prediction.diverged and s.nrmse <= max_nrmse:
        return s
    what = prediction.description
    name = type(model).__name__
    if prediction.diverged:
        head = (f"the {what} prediction of {name} diverged (NaN, inf or overflow) on the "
                f"record (N = {s.n_samples} samples at dt = {result.dt:g} s): the model is "
                f"unstable when fed its own predictions.")
    else:
        head = (f"{what} NRMSE {s.nrmse:.4g} of {name} exceeds max_nrmse = {max_nrmse:g} "
                f"(N = {s.n_samples} samples at dt = {result.dt:g} s; RMSE {s.rmse:.4g}, "
                f"FIT {s.fit_percent:.1f} %, max |e| {s.max_error:.4g}, bias "
                f"{s.mean_error:.3g}; NRMSE = RMSE / std(y): 0 is perfect, 1 is no better "
                f"than predicting the mean).")
    parts = [head]
    if kind != "one_step":
        one_step = result.statistics("data", "one_step").nrmse
        parts.append(f"Its one-step NRMSE is {one_step:.4g}"
                     + (", so fix the one-step fit first." if one_step > max_nrmse
                        else "."))
    parts.append(_KIND_HINTS[kind].format(k=k, horizon=k * result.dt))
    raise AssertionError(" ".join(parts))

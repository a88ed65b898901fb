"""Model validation: Billings-Voon correlation tests, fit statistics and validation results.

Two kinds of evidence that a model of the CSTR is good enough:

* :func:`correlation_tests` -- the five correlation tests of Billings and Voon (1986) on
  one-step residuals ``e`` and input ``u``, and the two output-based tests of Billings
  and Zhu (1994) using ``(y e)'``, each with a verdict whose false-rejection rate is
  known, which is "insufficient data" rather than "passed" on a record too short for
  the test to have power (see *Notes* of :func:`correlation_tests` and
  docs/design.md section 5; :func:`correlation_min_samples` gives the minimum N).
* :func:`fit_statistics` and :func:`validate_model` -- RMSE, NRMSE, FIT %, R2 and the
  maximum error of one-step, k-step and free-run predictions of a model on training
  and test records, with the paper's figures 4 and 5 (prediction against plant output,
  and the prediction error).

The parts, in the order they import each other:

* ``_signals`` -- checked records and their lagged sums of products;
* ``_nulls`` -- null distributions of the three parts of a verdict (exact binomial and
  Sidak, or seeded and cached Monte Carlo for input-correlated tests);
* ``verdict`` -- the rule of the verdict, :data:`VERDICTS`, :class:`CorrelationTest` and
  :class:`CorrelationTestResult`;
* ``billings`` -- :func:`correlation`, :func:`correlation_tests` and
  :func:`correlation_min_samples`;
* ``statistics`` -- :class:`FitStatistics` and :func:`fit_statistics`;
* ``model`` -- :class:`Prediction`, :class:`ValidationResult` and :func:`validate_model`;
* ``steady_state`` -- :class:`SteadyStateCheck`, :func:`check_steady_states` and
  :func:`control_region_inputs`, the
  model's steady states against the plant's on held inputs (the static map a controller
  leans on; a model can free-run well on a record and rest at the wrong output).

The figures are drawn by :mod:`cstrctl.plotting.validation`; importing this package does
not import matplotlib.
"""

from cstrctl.validation.billings import (
    CORRELATION_TESTS,
    correlation,
    correlation_min_samples,
    correlation_tests,
    min_residuals,
)
from cstrctl.validation.model import (
    PREDICTION_KINDS,
    Prediction,
    ValidationResult,
    validate_model,
)
from cstrctl.validation.statistics import FitStatistics, fit_statistics
from cstrctl.validation.steady_state import (
    SteadyStateCheck,
    check_steady_states,
    control_region_inputs,
)
from cstrctl.validation.verdict import (
    VERDICTS,
    CorrelationTest,
    CorrelationTestResult,
)

__all__ = [
    "CORRELATION_TESTS",
    "PREDICTION_KINDS",
    "VERDICTS",
    "CorrelationTest",
    "CorrelationTestResult",
    "FitStatistics",
    "Prediction",
    "SteadyStateCheck",
    "ValidationResult",
    "check_steady_states",
    "control_region_inputs",
    "correlation",
    "correlation_min_samples",
    "correlation_tests",
    "fit_statistics",
    "min_residuals",
    "validate_model",
]

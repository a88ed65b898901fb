"""The tasks of a sweep, run in the engines' worker processes: one model fit, one closed loop.

A task takes plain values (a case's inputs, the base run configuration as canonical JSON
and the case's changes to it, a model as the bytes of its ``.npz`` file) and returns
plain values (the model's bytes, one row of the results table), so that any engine can
ship them; the base and the models reach each Dask worker once. Everything a task builds
comes from the workflow's own factories (:func:`~cstrctl.workflow.make_record`,
:func:`~cstrctl.workflow.model_records`, :func:`~cstrctl.workflow.fit_model`,
:func:`~cstrctl.workflow.make_controllers`, :func:`~cstrctl.workflow.make_scenarios`), on
the NOMINAL plant; only the plant that
:func:`~cstrctl.simulation.run_closed_loop` simulates carries the case's mismatch. BLAS
and OpenMP run one thread inside a task (threadpoolctl), so a task gives the same numbers
in every process and engine, and the engine's workers are the only parallelism.
Configurations, scenarios and models are kept per process once built (a worker runs many
cases of few settings).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import tempfile
import time
import warnings

import numpy as np
from threadpoolctl import ThreadpoolController

from cstrctl._constants import MISMATCH_PARAMETERS
from cstrctl.metrics import ClosedLoopMetrics
from cstrctl.narx import NARXModel
from cstrctl.plant import CSTR
from cstrctl.simulation import run_closed_loop
from cstrctl.sweep.design import apply_changes
from cstrctl.workflow import (
    RunConfig,
    fit_model,
    make_controllers,
    make_record,
    make_scenarios,
    model_records,
)

__all__ = ["METRIC_DTYPES", "TIMING_COLUMNS", "failed_row", "fit_or_error", "fit_task",
           "run_case"]

#: Metric columns of every row and their pandas dtypes: the fields of
#: :class:`~cstrctl.metrics.ClosedLoopMetrics` (reachability judged on the TRUE plant's
#: steady-state map, as every closed loop of the package does), what the sweep takes from
#: the record (``n_samples``, ``h_max``, the true plant's ``peak_cb``, ``ms_per_step``),
#: the task's ``wall_s``, ``n_warnings``, ``status`` (``ok``, ``error``: the case raised,
#: ``lost``: the engine gave up) and ``error``.
METRIC_DTYPES = {
    "iae": "float64", "ise": "float64", "itae": "float64", "max_overshoot": "float64",
    "max_settling_time": "float64", "n_unsettled": "Int64", "max_abs_offset": "float64",
    "tv_u": "float64", "time_on_bound": "float64", "n_failed": "Int64", "u_min": "float64",
    "u_max": "float64", "solve_ms_median": "float64", "solve_ms_p95": "float64",
    "max_settling_time_reachable": "float64", "n_unsettled_reachable": "Int64",
    "n_unreachable": "Int64", "max_abs_offset_reachable": "float64",
    "n_saturated_reachable": "Int64", "iae_reachable": "float64", "n_bad_samples": "Int64",
    "longest_bad_burst": "Int64",
    "n_samples": "Int64", "h_max": "float64", "peak_cb": "float64", "ms_per_step": "float64",
    "wall_s": "float64", "n_warnings": "Int64", "status": "string", "error": "string",
}
#: Columns that measure time, not behaviour: the only ones that differ between engines.
TIMING_COLUMNS = ("solve_ms_median", "solve_ms_p95", "ms_per_step", "wall_s")
#: The metrics a case's row takes from ClosedLoopMetrics: every field but the segments.
_METRIC_FIELDS = tuple(f.name for f in dataclasses.fields(ClosedLoopMetrics)
                       if f.name != "segments")


@functools.cache
def _threadpools():
    """The BLAS/OpenMP pools of this process (inspected once: it costs milliseconds)."""
    return ThreadpoolController()


@functools.lru_cache(maxsize=8)
def _base(base_json):
    return RunConfig.from_dict(json.loads(base_json))


@functools.lru_cache(maxsize=256)
def _config(base_json, changes=()):
    return apply_changes(_base(base_json), changes)


@functools.lru_cache(maxsize=256)
def _scenario(base_json, changes, name):
    config = _config(base_json, changes)
    plant = CSTR(config.plant)
    return make_scenarios(config.replace(scenarios={"names": (name,)}), plant)[name]


@functools.lru_cache(maxsize=16)
def _model(key, data):
    """A model from the bytes of its ``.npz`` file (NARXModel.load reads files only)."""
    fd, path = tempfile.mkstemp(prefix=f"cstrctl-model-{key}-", suffix=".npz")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        return NARXModel.load(path)
    finally:
        os.unlink(path)


@functools.lru_cache(maxsize=256)
def _peak(params):
    try:
        return float(CSTR(params).peak().Cb)
    except (ValueError, RuntimeError):
        return math.nan


def fit_task(config_json):
    """Fit the NNMPC's model of a run configuration, as ``cstrctl run`` does.

    Parameters
    ----------
    config_json : str
        The run configuration (canonical JSON of ``RunConfig.to_dict()``); the model is
        ``config.models.nnmpc``, trained on :func:`~cstrctl.workflow.model_records`.

    Returns
    -------
    bytes
        The model's ``.npz`` file (:meth:`NARXModel.save`).
    """
    config = _base(config_json)
    name = config.models.nnmpc
    with _threadpools().limit(limits=1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train, _ = model_records(config, name, make_record(config, "data"))
        model = fit_model(config, name, train)
    fd, path = tempfile.mkstemp(prefix="cstrctl-model-", suffix=".npz")
    os.close(fd)
    try:
        model.save(path)
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        os.unlink(path)


def fit_or_error(config_json):
    """:func:`fit_task`, with a failure returned instead of raised.

    Parameters
    ----------
    config_json : str
        The run configuration (canonical JSON).

    Returns
    -------
    data : bytes or None
        The model's ``.npz`` file, None if the fit raised.
    error : str or None
        ``"Type: message"`` if the fit raised.
    """
    try:
        return fit_task(config_json), None
    except Exception as exc:  # the NNMPC cases of this model are recorded as errors
        return None, f"{type(exc).__name__}: {exc}"


def _true_plant(nominal, case):
    """The simulated plant: the nominal parameters times the case's factors."""
    factors = {p: case[f"mismatch.{p}"] for p in MISMATCH_PARAMETERS}
    changes = {p: getattr(nominal, p) * f for p, f in factors.items() if f != 1.0}
    return nominal.replace(**changes) if changes else nominal, factors


def _case_scenario(sc, true, factors, nominal_plant_changed):
    """The scenario on the true plant: disturbance values scaled, started at rest on it."""
    changes = {}
    if factors["Cb1"] != 1.0 and sc.cb1_steps:
        changes["cb1_steps"] = tuple((t, v * factors["Cb1"]) for t, v in sc.cb1_steps)
    if factors["w2"] != 1.0 and sc.w2_steps:
        changes["w2_steps"] = tuple((t, v * factors["w2"]) for t, v in sc.w2_steps)
    if nominal_plant_changed and sc.name != "matlab-demo":
        # a plant left at rest under u(-1) sits at its own steady state
        changes["x0"] = tuple(CSTR(true).steady_states(sc.u_prev)[0].x)
    return sc.with_changes(**changes) if changes else sc


def _empty_metrics():
    return {name: (None if dtype in ("Int64", "string") else math.nan)
            for name, dtype in METRIC_DTYPES.items()}


def run_case(case, base_json, changes=(), model=None):
    """Run one case's closed loop and return its row; a case that raises is recorded.

    Parameters
    ----------
    case : dict
        The case's inputs (:data:`cstrctl.sweep.design.INPUT_COLUMNS` and the run
        configuration's axes).
    base_json : str
        The sweep's base run configuration (canonical JSON of ``RunConfig.to_dict()``).
    changes : tuple of (str, object), default=()
        The case's run configuration axes (:func:`cstrctl.sweep.design.apply_changes`);
        the controllers and the model are built on the configuration's nominal plant.
    model : tuple of (str, bytes), optional
        The NNMPC's model: its key and its ``.npz`` file.

    Returns
    -------
    dict
        The case's inputs and every metric column (:data:`METRIC_DTYPES`); ``status``
        ``"error"`` and the message in ``error`` if the case raised.
    """
    start = time.perf_counter()
    row = {**case, **_empty_metrics()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            row.update(_closed_loop(case, base_json, changes, model))
            row["status"], row["error"] = "ok", ""
        except Exception as exc:  # recorded, the sweep goes on
            row["status"], row["error"] = "error", f"{type(exc).__name__}: {exc}"
    row["n_warnings"] = len(caught)
    row["wall_s"] = time.perf_counter() - start
    return row


def _closed_loop(case, base_json, changes, model):
    config = _config(base_json, changes)
    nominal = CSTR(config.plant)
    true_params, factors = _true_plant(config.plant, case)
    true = CSTR(true_params) if true_params is not config.plant else nominal
    models = {}
    if case["controller"] == "nnmpc":
        if model is None:
            raise ValueError("the NNMPC case has no model (the sweep passes the fitted one).")
        models[config.models.nnmpc] = _model(*model)
    controller = make_controllers(config, nominal, models)[case["controller"]]()
    sc = _scenario(base_json, changes, case["scenario"]).with_changes(
        seed=case["seed"], noise_std=case["noise_std"])
    sc = _case_scenario(sc, true_params, factors, true_params is not config.plant)
    with _threadpools().limit(limits=1):
        result = run_closed_loop(true, controller, sc)
    metrics = result.metrics()
    out = {name: getattr(metrics, name) for name in _METRIC_FIELDS}
    out.update(n_samples=result.n_samples, h_max=float(np.max(result.h)),
               peak_cb=_peak(true_params), ms_per_step=1e3 * float(np.mean(result.solve_time)))
    return out


def failed_row(case, status, message):
    """The row of a case that gave no closed loop.

    Parameters
    ----------
    case : dict
        The case's inputs.
    status : {'error', 'lost'}
        ``'error'``: the case cannot run (its model could not be fitted); ``'lost'``: the
        engine gave up on it (``--resume`` runs it again).
    message : str
        Why.

    Returns
    -------
    dict
    """
    return {**case, **_empty_metrics(), "status": status, "error": str(message)}

"""The stages of a run and the factories they share with the ``cstrctl`` commands.

Each stage reads the :class:`~cstrctl.workflow.RunConfig` of a
:class:`~cstrctl.workflow.RunResult` and fills in its part (see ``docs/design.md``,
section 2): the records (:func:`make_record`), the fitted models (:func:`fit_model`), the
sweep, the validation, and every controller (:func:`make_controllers`) on every scenario
(:func:`make_scenarios`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
import typing
import warnings

import numpy as np
import sklearn.base
from sklearn.exceptions import ConvergenceWarning
from threadpoolctl import threadpool_limits
from tqdm.auto import tqdm

from cstrctl._constants import CONTROLLERS
from cstrctl._parallel import run_tasks
from cstrctl._validate import check_int, int_seed
from cstrctl.controllers import (
    NNMPC,
    IdealNMPC,
    LinearMPC,
    OpenLoop,
    PIController,
    ReachabilityWarning,
)
from cstrctl.data import concatenate_records, generate_identification_data
from cstrctl.narx import SweepResult, hidden_size_sweep
from cstrctl.plant import CSTR, SteadyStateMap
from cstrctl.simulation import run_closed_loop, scenario
from cstrctl.validation import check_steady_states, control_region_inputs, validate_model
from cstrctl.workflow.settings import MAX_CONTROL_FITS, NOISY_TEST_STREAM

__all__ = ["N_WORKERS", "STAGES", "FitSelection", "control_records", "fit_model",
           "fit_until_at_rest", "make_controllers", "make_record", "make_scenarios",
           "model_records", "noisy_test_record", "run_sweep", "stage_closed_loop",
           "stage_data", "stage_identification", "stage_validation"]

#: The stages of a run, in order (the report is written after them).
STAGES = ("stage_data", "stage_identification", "stage_validation", "stage_closed_loop")

_log = logging.getLogger("cstrctl.workflow")

#: Processes of the identification and closed-loop stages, this one included (the others
#: joblib's loky workers; one BLAS thread each); 1 runs their tasks in this process, one
#: after the other (:func:`cstrctl._parallel.run_tasks`).
N_WORKERS = 2


class _Progress:
    """One tqdm bar over the work units of a run (quiet when disabled)."""

    def __init__(self, total, enabled):
        self._bar = tqdm(total=total, disable=not enabled, desc="cstrctl run", unit="step",
                         leave=True, dynamic_ncols=True)

    def stage(self, text):
        self._bar.set_description(text, refresh=True)

    def advance(self, n=1):
        self._bar.update(n)

    def close(self):
        self._bar.close()


def _n_units(config):
    s = config.scenarios
    n_scenarios = len(s.names) + len(s.mismatch) + len(s.custom)
    return 1 + 4 + 1 + n_scenarios * len(CONTROLLERS) + 1


def _quiet(function, *args, **kwargs):
    """Call a fitting function without ConvergenceWarnings on the console."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return function(*args, **kwargs)


# ------------------------------------------------------------------- factories
def make_record(config, name):
    """Simulate one identification record of the run.

    Parameters
    ----------
    config : RunConfig
    name : {'data', 'test_data', 'best_data', 'control_data'}
        The record's section.

    Returns
    -------
    IODataset
    """
    return generate_identification_data(getattr(config, name))


def noisy_test_record(config, test):
    """The test record with white measurement noise, or None when none is configured.

    Parameters
    ----------
    config : RunConfig
        ``config.validation.noise_std`` is the noise's standard deviation (mol/l), drawn
        from ``SeedSequence(config.test_data.seed, spawn_key=(NOISY_TEST_STREAM,))``
        (:data:`cstrctl.workflow.settings.NOISY_TEST_STREAM`).
    test : IODataset
        The run's test record (``make_record(config, "test_data")``).

    Returns
    -------
    IODataset or None
        A copy of `test` with the noise on ``y`` (``noise_std`` in its metadata); None
        when ``noise_std`` is 0.
    """
    std = config.validation.noise_std
    if std == 0:
        return None
    seed = np.random.SeedSequence(config.test_data.seed, spawn_key=(NOISY_TEST_STREAM,))
    return test.with_noise(std, np.random.default_rng(seed))


def control_records(config, data):
    """Training records of the control model and its held-out validation record.

    Parameters
    ----------
    config : RunConfig
    data : IODataset
        The run's training record (before its split).

    Returns
    -------
    train : IODataset
        `data` and the long-hold record ``config.control_data`` joined as two segments.
    validation : IODataset
        Another long-hold record, a fifth as long, with the next seed.
    """
    long_hold = config.control_data
    train = [data, generate_identification_data(long_hold)]
    validation = generate_identification_data(dataclasses.replace(
        long_hold, n_samples=long_hold.n_samples // 5, seed=long_hold.seed + 1))
    return concatenate_records(train), validation


def model_records(config, name, data):
    """The training and validation records of one of the run's models.

    Parameters
    ----------
    config : RunConfig
    name : {'paper', 'best', 'control'}
        The model.
    data : IODataset
        The run's training record (``make_record(config, "data")``).

    Returns
    -------
    train, validation : IODataset
        ``'paper'``: `data` split in time order; ``'best'``: the best recipe's record
        (simulated here) split in time order; ``'control'``: :func:`control_records`.
    """
    fraction = config.validation.validation_fraction
    if name == "paper":
        return data.split(fraction)
    if name == "best":
        return make_record(config, "best_data").split(fraction)
    return control_records(config, data)


def fit_model(config, name, train):
    """Fit one of the run's NARX models (``config.models.<name>``) to `train`.

    Parameters
    ----------
    config : RunConfig
        The run's configuration, with all its scenarios: for the control model their
        setpoints decide the control region (:func:`operating_inputs`).
    name : {'paper', 'best', 'control'}
        The model's section.
    train : IODataset
        Training record at the data's sample time.

    Returns
    -------
    NARXModel
        The control model: the first of up to ``config.models.control_fits`` fits whose
        steady states agree with the plant's on the control region
        (:func:`fit_until_at_rest`), else the first fit. The other models, and the
        control model with ``control_fits = 1`` or without a control region: one fit.
    """
    spec = getattr(config.models, name)
    if name != "control" or config.models.control_fits == 1:
        return _fit(spec.model(), train)
    plant = CSTR(config.plant)
    grid = operating_inputs(config, plant)
    if grid is None:  # no setpoint the plant can rest at: no control region to check
        return _fit(spec.model(), train)
    return fit_until_at_rest(spec.model(), train, plant, grid,
                             config.models.control_fits).model


class FitSelection(typing.NamedTuple):
    """The fit :func:`fit_until_at_rest` kept.

    Parameters
    ----------
    model : NARXModel
        The fit kept.
    check : SteadyStateCheck
        Its steady-state check.
    n_fits : int
        Fits made, the kept one included.
    """

    model: object
    check: object
    n_fits: int


def fit_until_at_rest(model, train, plant, u_grid, n_fits, *, quiet=True):
    """`model` fitted from other initial weights until one fit's steady states agree with
    the plant's.

    Parameters
    ----------
    model : NARXModel
        Unfitted; left unchanged. An int ``random_state`` ``r`` seeds the fits ``r``,
        ``r + n_init``, ``r + 2 n_init``, ... (each fit's ``n_init`` initialisations its
        own); None draws afresh for each fit; a RandomState instance is fitted once (a
        copy of it would draw the same weights again).
    train : IODataset
        Training record.
    plant : CSTR
        The plant whose steady states the model's must match.
    u_grid : array_like
        Inputs held (:func:`cstrctl.validation.check_steady_states`).
    n_fits : int
        Fits at most, 1 to :data:`~cstrctl.workflow.settings.MAX_CONTROL_FITS`.
    quiet : bool, default=True
        Silence the fits' ConvergenceWarnings (False: they reach the caller).

    Returns
    -------
    FitSelection
        The first fit whose check passes, else the first fit (its check's failure is
        the caller's to report), with its check and the number of fits made. The fit's
        ``random_state`` says which one it is.
    """
    check_int("n_fits", n_fits, minimum=1, maximum=MAX_CONTROL_FITS)
    first = None
    for i, seed in enumerate(_fit_seeds(model, n_fits)):
        trial = sklearn.base.clone(model).set_params(random_state=seed)
        fitted = _fit(trial, train) if quiet else trial.fit(train)
        check = check_steady_states(fitted, plant, u_grid)
        _log.debug("control model fit %d of %d (random_state %s): steady states %s",
                   i + 1, n_fits, seed, check.verdict)
        if check.verdict == "passed":
            return FitSelection(fitted, check, i + 1)
        first = (fitted, check) if first is None else first
    return FitSelection(*first, i + 1)


def _fit_seeds(model, n_fits):
    """``random_state`` of each fit of :func:`fit_until_at_rest`."""
    seed = model.random_state
    if seed is None:
        return [None] * n_fits
    if int_seed(seed) is None:  # a RandomState instance: its copies draw alike
        return [seed]
    return [int_seed(seed) + i * model.n_init for i in range(n_fits)]


def run_sweep(config, train, validation):
    """The hidden-size sweep of ``config.sweep``.

    Parameters
    ----------
    config : RunConfig
    train, validation : IODataset
        The blocks of the training record.

    Returns
    -------
    SweepResult
    """
    return _sweep_result(config, _map(_sweep_tasks(config, train, validation), 1))


class _Task(typing.NamedTuple):
    """One task of :func:`_map`: ``function(*args)``."""

    function: typing.Callable
    args: tuple


class _SweepPoint(typing.NamedTuple):
    """The arguments of :func:`_sweep_point`: one grid point of the sweep."""

    train: object
    validation: object
    lags: tuple
    hidden: int
    k: int
    criterion: str
    random_state: int
    params: dict


def _sweep_tasks(config, train, validation):
    """One task per grid point of the sweep (lag orders, then hidden sizes)."""
    s = config.sweep
    return [_Task(_sweep_point, _SweepPoint(train, validation, lags, hidden, s.k,
                                            s.criterion, s.random_state,
                                            dict(s.model.params)))
            for lags in s.lag_orders for hidden in s.hidden_sizes]


def _sweep_point(train, validation, lags, hidden, k, criterion, random_state, params):
    """The sweep's row of one lag order and hidden size."""
    return _quiet(hidden_size_sweep, train, validation, hidden_sizes=(hidden,),
                  lag_orders=(lags,), k=k, criterion=criterion, random_state=random_state,
                  **params).rows[0]


def _sweep_result(config, rows):
    """The rows of the grid points, as :func:`hidden_size_sweep` returns them together."""
    s = config.sweep
    return SweepResult(rows=tuple(rows), criterion=s.criterion,
                       model_params=dict(s.model.params))


def make_controllers(config, plant, models):
    """The controllers of a run, by name, as factories of fresh objects.

    Parameters
    ----------
    config : RunConfig
    plant : CSTR
        The plant (``CSTR(config.plant)``).
    models : dict
        ``{name: NARXModel}``; the NNMPC predicts with ``models[config.models.nnmpc]``
        (only needed when its factory is called).

    Returns
    -------
    dict
        ``{controller: factory}`` for every name of :data:`cstrctl._constants.CONTROLLERS`;
        each factory is a picklable callable (it holds the controller's settings, not the
        run's configuration), so a worker process can build the controller.
    """
    dt, p = config.data.dt, config.plant
    settings = {"nnmpc": config.nnmpc, "lmpc": config.lmpc, "pi": config.pi.kwargs(),
                "nmpc": config.nmpc, "open-loop": (p.u_min, p.u_max)}
    return {name: _ControllerFactory(name, plant, dt, settings[name], models,
                                     config.models.nnmpc)
            for name in CONTROLLERS}


@dataclasses.dataclass(frozen=True, eq=False)
class _ControllerFactory:
    """A fresh controller of one name each call (see :func:`make_controllers`)."""

    name: str
    plant: CSTR
    dt: float
    settings: object
    models: dict
    nnmpc_model: str

    def __call__(self):
        if self.name == "nnmpc":
            return NNMPC(self.models[self.nnmpc_model], self.settings)
        if self.name == "lmpc":
            return LinearMPC(self.plant, self.settings)
        if self.name == "pi":
            return PIController.simc(self.plant, dt=self.dt, **self.settings)
        if self.name == "nmpc":
            return IdealNMPC(self.plant, self.settings)
        u_min, u_max = self.settings
        return OpenLoop(dt=self.dt, u_min=u_min, u_max=u_max)


def make_scenarios(config, plant):
    """The configured scenarios, with the run's seed, sample time, plant and duration,
    then the mismatch scenarios (:meth:`ScenarioSettings.mismatch_scenarios`) and the
    run's own (:meth:`ScenarioSettings.custom_scenarios`).

    Parameters
    ----------
    config : RunConfig
    plant : CSTR
        The plant; the named scenarios are placed inside its reachable range
        (:func:`cstrctl.scenarios.scenario` with ``plant``).

    Returns
    -------
    dict
        ``{name: Scenario}``: the named scenarios, the ``"mismatch <label>"`` ones, then
        the custom ones.
    """
    out = {}
    dt = config.data.dt
    n_samples = config.scenarios.n_samples(dt)
    for name in config.scenarios.names:
        changes = {"seed": config.scenarios.seed, "dt": dt}
        if n_samples is not None:
            changes["n_samples"] = n_samples
        out[name] = scenario(name, plant=plant, **changes)
    out.update(config.scenarios.mismatch_scenarios(plant, dt))
    out.update(config.scenarios.custom_scenarios(plant, dt))
    return out


# ----------------------------------------------------------------------- stages
def stage_data(result, progress):
    """Steady-state map, the training record (split in time order), the test record and
    its noisy copy.

    Parameters
    ----------
    result : RunResult
        Filled in: ``steady_state_map``, ``data``, ``train``, ``validation``, ``test``,
        ``test_noisy`` (:func:`noisy_test_record`).
    progress : object
        The run's progress bar (``stage(text)``, ``advance()``).
    """
    c = result.config
    progress.stage("steady states, data")
    result.steady_state_map = SteadyStateMap.from_plant(CSTR(c.plant))
    result.data = make_record(c, "data")
    result.train, result.validation = model_records(c, "paper", result.data)
    result.test = make_record(c, "test_data")
    result.test_noisy = noisy_test_record(c, result.test)
    progress.advance()


def stage_identification(result, progress):
    """Fit the paper's network, sweep the hidden size, fit the best and the control model.

    The fits are independent: they run as tasks on :data:`N_WORKERS` processes (this one
    and loky workers; the longest first), each with the seed of its configuration, so
    the models are the ones fitted one after the other.

    Parameters
    ----------
    result : RunResult
        Filled in: ``models``, ``sweep`` and the records of the best and control models.
    progress : object
        The run's progress bar.
    """
    c = result.config
    progress.stage("NARX: paper network, hidden-size sweep, best recipe, control model")
    fraction = c.validation.validation_fraction
    sweep = _sweep_tasks(c, result.train, result.validation)
    tasks = [(_fit, (c.models.paper.model(), result.train)), *sweep,
             (_fit_best, (c.models.best.model(), c.best_data, fraction)),
             (_fit_control, (c, result.data))]
    # on workers the two long fits go first, then the sweep's largest networks
    n = len(sweep)
    first = [n + 2, n + 1, *sorted(range(1, n + 1), key=lambda i: -tasks[i].args.hidden), 0]
    labels = ["fit paper", *(f"sweep {task.args.lags} {task.args.hidden} hidden"
                             for task in sweep),
              "fit best (and its record)", "fit control (and its records)"]
    out = _map(tasks, N_WORKERS, first=first, labels=labels)
    result.models["paper"] = out[0]
    result.sweep = _sweep_result(c, out[1:n + 1])
    result.best_train, result.best_validation, result.models["best"] = out[n + 1]
    result.control_train, result.control_validation, result.models["control"] = out[n + 2]
    progress.advance(4)


def _fit(model, train):
    """`model` fitted to `train` (without ConvergenceWarnings)."""
    return _quiet(model.fit, train)


def _fit_best(model, record, fraction):
    """The best recipe's record (simulated here), its split and `model` fitted to it."""
    train, validation = generate_identification_data(record).split(fraction)
    return train, validation, _fit(model, train)


def _fit_control(config, data):
    """The control model's records (:func:`control_records`) and the model fitted to them
    (:func:`fit_model`)."""
    train, validation = control_records(config, data)
    return train, validation, fit_model(config, "control", train)


def _map(tasks, n_workers, first=None, labels=None):
    """``[function(*args) for function, args in tasks]`` on up to `n_workers` processes,
    this one included (:func:`cstrctl._parallel.run_tasks`), every task with one BLAS
    thread.

    One BLAS thread makes a task's numbers independent of the number of workers and of
    the machine's cores (a network's fit amplifies the round-off of a threaded sum), and
    saves the CPU time that idle BLAS threads spend waiting on a loaded machine. This
    process and the loky workers (reused from stage to stage) take the tasks in the order
    of the indices `first` (the longest first); the results keep the order of `tasks`.
    With one worker, or one task, the tasks run in this process in their order. Each
    task's wall and CPU seconds go to the ``cstrctl.workflow`` log at DEBUG level, named
    by `labels` (``benchmarks/bench_run.py`` prints them).
    """
    n = min(n_workers, len(tasks), os.cpu_count() or 1)
    order = None if first is None or n <= 1 else list(first)
    out = run_tasks([(_one_thread, task) for task in tasks], n, order=order)
    for i, (task, (_, wall, cpu)) in enumerate(zip(tasks, out, strict=True)):
        name = task[0].__name__ if labels is None else labels[i]
        _log.debug("task %s: %.2f s, %.2f s CPU", name, wall, cpu)
    return [value for value, _, _ in out]


def _one_thread(function, args):
    """``function(*args)`` with one BLAS thread, its wall and its CPU seconds."""
    wall, cpu = time.perf_counter(), time.process_time()
    with threadpool_limits(limits=1):
        value = function(*args)
    return value, time.perf_counter() - wall, time.process_time() - cpu


def stage_validation(result, progress):
    """One-step, k-step and free-run predictions and the correlation tests, every record.

    Each model is validated on its own training and validation blocks and on the common
    test record (resampled to the model's sample time when it is coarser), then, apart,
    on the noisy copy of the test record; then its steady states against the plant's on
    the inputs of the control region (:func:`operating_inputs`).

    Parameters
    ----------
    result : RunResult
        Filled in: ``identification``, ``identification_noisy`` (empty without a
        noisy record) and ``steady_states``.
    progress : object
        The run's progress bar.
    """
    progress.stage("validation")
    kwargs = result.config.validation.kwargs()
    own = {"paper": (result.train, result.validation),
           "best": (result.best_train, result.best_validation),
           "control": (result.control_train, result.control_validation)}
    for name, model in result.models.items():
        train, validation = own[name]
        records = {"training": train, "validation": validation, "test": result.test}
        result.identification[name] = validate_model(model, records, **kwargs)
    if result.test_noisy is not None:  # apart, so the noise-free results are untouched
        for name, model in result.models.items():
            result.identification_noisy[name] = validate_model(
                model, {"test_noisy": result.test_noisy}, **kwargs)
    plant = CSTR(result.config.plant)
    grid = operating_inputs(result.config, plant)
    if grid is not None:
        result.steady_states = {name: check_steady_states(model, plant, grid)
                                for name, model in result.models.items()}
    progress.advance()


#: Inputs of the steady-state check (:func:`operating_inputs`).
N_STEADY_STATE_INPUTS = 21


def operating_inputs(config, plant):
    """The inputs of the steady-state check: where the plant rests at or above the lowest
    setpoint of the run's scenarios (the control region, both branches of the map).

    Parameters
    ----------
    config : RunConfig
    plant : CSTR
        The run's plant.

    Returns
    -------
    ndarray, shape (N_STEADY_STATE_INPUTS,) or None
        :func:`cstrctl.validation.control_region_inputs` of the lowest setpoint; None
        without scenarios or when the plant rests below the lowest setpoint everywhere.
    """
    setpoints = [float(np.min(sc.reference_signal()))
                 for sc in make_scenarios(config, plant).values()]
    if not setpoints:
        return None
    return control_region_inputs(plant, min(setpoints), N_STEADY_STATE_INPUTS)


def stage_closed_loop(result, progress):
    """Every controller on every scenario.

    The closed loops are independent: they run as tasks on :data:`N_WORKERS` processes
    (this one and loky workers; the NNMPC's and the ideal NMPC's first, the slowest),
    each with a fresh controller from :func:`make_controllers`.

    Parameters
    ----------
    result : RunResult
        Filled in: ``closed_loop``.
    progress : object
        The run's progress bar.
    """
    plant = CSTR(result.config.plant)
    factories = make_controllers(result.config, plant, result.models)
    scenarios = make_scenarios(result.config, plant)
    progress.stage("closed loop: every scenario and controller")
    pairs = [(name, controller) for name in scenarios for controller in CONTROLLERS]
    slow = ("nnmpc", "nmpc")
    first = sorted(range(len(pairs)), key=lambda i: pairs[i][1] not in slow)
    out = _map([(_closed_loop, (plant, factories[controller], scenarios[name]))
                for name, controller in pairs], N_WORKERS, first=first,
               labels=[f"closed loop {controller}" for _, controller in pairs])
    runs = dict(zip(pairs, out, strict=True))
    for name in scenarios:
        result.closed_loop[name] = {controller: runs[name, controller]
                                    for controller in CONTROLLERS}
    progress.advance(len(pairs))


def _closed_loop(plant, factory, sc):
    """One closed loop with a fresh controller of `factory`.

    The controller's :class:`~cstrctl.controllers.ReachabilityWarning` messages (a
    setpoint limited by its peak guard) go into ``metadata["warnings"]`` instead of the
    console, so that the run reports them with its other warnings, once, at its end
    (:func:`cstrctl.workflow.outputs.run_warnings`); other warnings pass through.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ReachabilityWarning)
        result = run_closed_loop(plant, factory(), sc)
    limited = []
    for w in caught:
        if issubclass(w.category, ReachabilityWarning):
            limited.append(str(w.message))
        else:  # shown once per place, as the warning filters would have done
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno,
                                   registry=_PASSED_ON)
    result.metadata["warnings"] = limited
    return result


#: The registry of the warnings :func:`_closed_loop` passes on (once per place).
_PASSED_ON = {}

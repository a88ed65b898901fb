"""The stages of a run and the factories they share with the ``cstrctl`` commands.

Each stage reads the :class:`~cstrctl.workflow.RunConfig` of a
:class:`~cstrctl.workflow.RunResult` and fills in its part (see ``docs/design.md``,
section 2): the records (:func:`make_record`), the fitted models (:func:`fit_model`), the
sweep, the validation, and every controller (:func:`make_controllers`) on every scenario
(:func:`make_scenarios`).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from tqdm.auto import tqdm

from cstrctl._constants import CONTROLLERS
from cstrctl.controllers import NNMPC, IdealNMPC, LinearMPC, OpenLoop, PIController
from cstrctl.data import concatenate_records, generate_identification_data
from cstrctl.narx import hidden_size_sweep
from cstrctl.plant import CSTR, SteadyStateMap
from cstrctl.simulation import run_closed_loop, scenario
from cstrctl.validation import validate_model
from cstrctl.workflow.settings import NOISY_TEST_STREAM

__all__ = ["STAGES", "control_records", "fit_model", "make_controllers", "make_record",
           "make_scenarios", "model_records", "noisy_test_record", "run_sweep",
           "stage_closed_loop", "stage_data", "stage_identification", "stage_validation"]

#: The stages of a run, in order (the report is written after them).
STAGES = ("stage_data", "stage_identification", "stage_validation", "stage_closed_loop")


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
    name : {'paper', 'best', 'control'}
        The model's section.
    train : IODataset
        Training record at the data's sample time.

    Returns
    -------
    NARXModel
    """
    return _quiet(getattr(config.models, name).model().fit, train)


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
    s = config.sweep
    return _quiet(hidden_size_sweep, train, validation, hidden_sizes=s.hidden_sizes,
                  lag_orders=s.lag_orders, k=s.k, criterion=s.criterion,
                  random_state=s.random_state, **s.model.params)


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
        ``{controller: factory}`` for every name of :data:`cstrctl._constants.CONTROLLERS`.
    """
    dt, p = config.data.dt, config.plant

    def nnmpc():
        return NNMPC(models[config.models.nnmpc], config.nnmpc)

    return {
        "nnmpc": nnmpc,
        "lmpc": lambda: LinearMPC(plant, config.lmpc),
        "pi": lambda: PIController.simc(plant, dt=dt, **config.pi.kwargs()),
        "nmpc": lambda: IdealNMPC(plant, config.nmpc),
        "open-loop": lambda: OpenLoop(dt=dt, u_min=p.u_min, u_max=p.u_max),
    }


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

    Parameters
    ----------
    result : RunResult
        Filled in: ``models``, ``sweep`` and the records of the best and control models.
    progress : object
        The run's progress bar.
    """
    c = result.config
    progress.stage("NARX: paper network")
    result.models["paper"] = fit_model(c, "paper", result.train)
    progress.advance()
    progress.stage("NARX: hidden-size sweep")
    result.sweep = run_sweep(c, result.train, result.validation)
    progress.advance()
    progress.stage("NARX: best recipe")
    result.best_train, result.best_validation = model_records(c, "best", result.data)
    result.models["best"] = fit_model(c, "best", result.best_train)
    progress.advance()
    progress.stage("NARX: control model")
    result.control_train, result.control_validation = model_records(c, "control", result.data)
    result.models["control"] = fit_model(c, "control", result.control_train)
    progress.advance()


def stage_validation(result, progress):
    """One-step, k-step and free-run predictions and the correlation tests, every record.

    Each model is validated on its own training and validation blocks and on the common
    test record (resampled to the model's sample time when it is coarser), then, apart,
    on the noisy copy of the test record.

    Parameters
    ----------
    result : RunResult
        Filled in: ``identification`` and ``identification_noisy`` (empty without a
        noisy record).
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
    progress.advance()


def stage_closed_loop(result, progress):
    """Every controller on every scenario.

    Parameters
    ----------
    result : RunResult
        Filled in: ``closed_loop``.
    progress : object
        The run's progress bar.
    """
    plant = CSTR(result.config.plant)
    factories = make_controllers(result.config, plant, result.models)
    for name, sc in make_scenarios(result.config, plant).items():
        result.closed_loop[name] = {}
        for controller in CONTROLLERS:
            progress.stage(f"closed loop: {name}, {controller}")
            result.closed_loop[name][controller] = run_closed_loop(
                plant, factories[controller](), sc)
            progress.advance()

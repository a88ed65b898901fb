"""The control model's fits until one rests where the plant does
(:func:`cstrctl.workflow.stages.fit_until_at_rest`, ``[models] control_fits``).

The check is scripted here (its own truth tests are tests/test_validation_steady_state.py);
the fits are real, small networks, compared with independent fits of the same seeds.
"""

from __future__ import annotations

import types
import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning

from cstrctl import CSTR
from cstrctl.data import IODataset
from cstrctl.narx import NARXModel
from cstrctl.reports._identification import _fits_text
from cstrctl.workflow import RunConfig, stages

# the small fits stop at their iteration limits
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


def _record():
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-1, 1, 60), 10)
    y = np.zeros(u.size)
    for t in range(1, u.size):
        y[t] = 0.8 * y[t - 1] + 0.3 * np.tanh(u[t - 1])
    return IODataset(u=u, y=y, dt=1.0)


def _model(random_state):
    return NARXModel(1, 1, hidden_layer_size=2, init_max_iter=50, max_nfev=20,
                     random_state=random_state)


@pytest.fixture
def scripted(monkeypatch):
    """Replace the check by one that answers the verdicts of ``scripted.verdicts`` in turn
    and records the seeds of the models it was given."""
    script = types.SimpleNamespace(verdicts=[], seeds=[])

    def check(model, plant, grid):
        script.seeds.append(model.random_state)
        return types.SimpleNamespace(verdict=script.verdicts[len(script.seeds) - 1])

    monkeypatch.setattr(stages, "check_steady_states", check)
    return script


def _same_weights(a, b):
    return all(np.array_equal(x, y) for x, y in
               zip(a.regressor_.coefs_ + a.regressor_.intercepts_,
                   b.regressor_.coefs_ + b.regressor_.intercepts_, strict=True))


@pytest.mark.parametrize(("seed", "verdicts", "kept"), [
    (0, ["passed"], 0),
    (5, ["failed", "failed", "passed"], 7),
    (np.int64(2), ["failed", "passed", "passed"], 3),
])
def test_the_first_fit_that_passes_is_kept(scripted, seed, verdicts, kept):
    scripted.verdicts = verdicts
    data = _record()
    kept_fit = stages.fit_until_at_rest(_model(seed), data, None, [0.0], n_fits=4)
    assert scripted.seeds == list(range(seed, kept + 1))   # no fit after the one kept
    assert kept_fit.model.random_state == kept and kept_fit.n_fits == kept - seed + 1
    assert kept_fit.check.verdict == "passed"
    assert _same_weights(kept_fit.model, _model(kept).fit(data))  # that seed's own fit


@pytest.mark.parametrize("n_fits", [1, 3])
def test_without_a_pass_the_first_fit_is_kept(scripted, n_fits):
    scripted.verdicts = ["failed"] * n_fits
    data = _record()
    kept = stages.fit_until_at_rest(_model(4), data, None, [0.0], n_fits=n_fits)
    assert scripted.seeds == list(range(4, 4 + n_fits)) and kept.n_fits == n_fits
    assert kept.model.random_state == 4 and _same_weights(kept.model, _model(4).fit(data))
    assert kept.check.verdict == "failed"


def test_the_fits_of_several_initialisations_do_not_overlap(scripted):
    # a fit of n_init = 2 tries the seeds r and r + 1: the next fit starts at r + 2
    scripted.verdicts = ["failed", "failed", "passed"]
    model = _model(1).set_params(n_init=2)
    kept = stages.fit_until_at_rest(model, _record(), None, [0.0], n_fits=3)
    assert scripted.seeds == [1, 3, 5] and kept.model.random_state == 5


def test_an_unseeded_model_draws_afresh_for_each_fit(scripted, monkeypatch):
    scripted.verdicts = ["failed", "passed"]
    fits = []
    fit = stages._fit
    monkeypatch.setattr(stages, "_fit", lambda model, train: fits.append(fit(model, train))
                        or fits[-1])
    kept = stages.fit_until_at_rest(_model(None), _record(), None, [0.0], n_fits=2)
    assert scripted.seeds == [None, None] and kept.model.random_state is None
    assert kept.model is fits[1] and not _same_weights(*fits)


def test_a_random_state_instance_is_fitted_once(scripted):
    # a copy of the generator would draw the same initial weights again
    scripted.verdicts = ["failed"]
    rng = np.random.RandomState(0)
    kept = stages.fit_until_at_rest(_model(rng), _record(), None, [0.0], n_fits=4)
    assert len(scripted.seeds) == 1 and kept.n_fits == 1


def test_the_unfitted_model_is_left_as_it_was(scripted):
    scripted.verdicts = ["failed", "passed"]
    unfitted = _model(1)
    stages.fit_until_at_rest(unfitted, _record(), None, [0.0], n_fits=2)
    assert unfitted.random_state == 1 and not hasattr(unfitted, "regressor_")


@pytest.mark.parametrize("n_fits", [0, -1, 21, 2.0, True])
def test_the_number_of_fits_is_checked(scripted, n_fits):
    with pytest.raises((TypeError, ValueError), match="n_fits"):
        stages.fit_until_at_rest(_model(0), _record(), None, [0.0], n_fits=n_fits)
    assert scripted.seeds == []


@pytest.mark.parametrize(("quiet", "warned"), [(True, False), (False, True)])
def test_the_fits_warnings_reach_the_caller_unless_quiet(scripted, quiet, warned):
    scripted.verdicts = ["failed", "passed"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stages.fit_until_at_rest(_model(0), _record(), None, [0.0], n_fits=2, quiet=quiet)
    assert any(issubclass(w.category, ConvergenceWarning) for w in caught) == warned


# ------------------------------------------------- fit_model: which models are checked
@pytest.fixture
def fits(monkeypatch):
    """fit_until_at_rest and the plain fit replaced by recorders of what they get."""
    calls = []
    monkeypatch.setattr(stages, "fit_until_at_rest",
                        lambda model, train, plant, grid, n_fits:
                        calls.append(("checked", plant, grid, n_fits))
                        or stages.FitSelection(model, None, 1))
    monkeypatch.setattr(stages, "_fit", lambda model, train: calls.append(("once",)) or model)
    return calls


def test_fit_model_checks_the_control_model_on_the_runs_control_region(fits):
    config = RunConfig().replace(models={"control_fits": 3})
    stages.fit_model(config, "control", None)
    (kind, plant, grid, n_fits), = fits
    assert kind == "checked" and n_fits == 3 and plant.params == config.plant
    np.testing.assert_array_equal(grid, stages.operating_inputs(config, CSTR(config.plant)))


@pytest.mark.parametrize(("name", "changes"), [
    ("paper", {}), ("best", {}),                   # reported as they are
    ("control", {"models": {"control_fits": 1}}),  # told to fit once
])
def test_fit_model_fits_once_otherwise(fits, name, changes):
    stages.fit_model(RunConfig().replace(**changes), name, None)
    assert fits == [("once",)]


def test_fit_model_fits_once_without_a_control_region(fits, monkeypatch):
    # no scenario setpoint the plant can rest at: nothing to check against
    monkeypatch.setattr(stages, "operating_inputs", lambda config, plant: None)
    stages.fit_model(RunConfig(), "control", None)
    assert fits == [("once",)]


@pytest.mark.parametrize("value", [0, -1, 21, 2.0, True, "4"])
def test_control_fits_must_be_a_count(value):
    with pytest.raises((TypeError, ValueError), match="control_fits"):
        RunConfig().replace(models={"control_fits": value})


# ------------------------------------------------------- what the report says of it
@pytest.mark.parametrize(("kept", "n_init", "verdict", "says"), [
    (3, 1, "passed", "The run kept its fit 4 of at most 4 (random_state 3; [models] "
                     "control_fits), the first that rests where the plant does"),
    (6, 3, "passed", "The run kept its fit 3 of at most 4 (random_state 6;"),
    (0, 1, "passed", "Its first fit (random_state 0) passed, of at most 4."),
    (0, 1, "failed", "None of its 4 fits (from random_state 0 on) rests where the plant does"),
])
def test_the_report_says_which_fit_was_kept(kept, n_init, verdict, says):
    text = _fits_text(types.SimpleNamespace(random_state=np.int64(kept), n_init=n_init),
                      RunConfig(), types.SimpleNamespace(verdict=verdict))
    assert says in text


@pytest.mark.parametrize(("changes", "seed"), [({"models": {"control_fits": 1}}, 0),
                                               ({}, None)])
def test_the_report_says_nothing_of_a_single_or_an_unseeded_fit(changes, seed):
    assert _fits_text(types.SimpleNamespace(random_state=seed, n_init=1),
                      RunConfig().replace(**changes),
                      types.SimpleNamespace(verdict="failed")) == ""

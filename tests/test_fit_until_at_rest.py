"""The control model's fits until one rests where the plant does
(:func:`cstrctl.workflow.stages.fit_until_at_rest`, ``[models] control_fits``).

The check is scripted here (its own truth tests are tests/test_validation_steady_state.py);
the fits are real, small networks, compared with independent fits of the same seeds.
"""

from __future__ import annotations

import types

import numpy as np
import pytest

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
    (2, ["failed", "passed", "passed"], 3),
])
def test_the_first_fit_that_passes_is_kept(scripted, seed, verdicts, kept):
    scripted.verdicts = verdicts
    data = _record()
    model = stages.fit_until_at_rest(_model(seed), data, None, [0.0], n_fits=4)
    assert scripted.seeds == list(range(seed, kept + 1))   # no fit after the one kept
    assert model.random_state == kept
    assert _same_weights(model, _model(kept).fit(data))    # the fit of that seed itself


@pytest.mark.parametrize("n_fits", [1, 3])
def test_without_a_pass_the_first_fit_is_kept(scripted, n_fits):
    scripted.verdicts = ["failed"] * n_fits
    data = _record()
    model = stages.fit_until_at_rest(_model(4), data, None, [0.0], n_fits=n_fits)
    assert scripted.seeds == list(range(4, 4 + n_fits))
    assert model.random_state == 4 and _same_weights(model, _model(4).fit(data))


def test_an_unseeded_model_stays_unseeded(scripted):
    scripted.verdicts = ["failed", "passed"]
    model = stages.fit_until_at_rest(_model(None), _record(), None, [0.0], n_fits=2)
    assert scripted.seeds == [None, None] and model.random_state is None


def test_the_unfitted_model_is_left_as_it_was(scripted):
    scripted.verdicts = ["failed", "passed"]
    unfitted = _model(1)
    stages.fit_until_at_rest(unfitted, _record(), None, [0.0], n_fits=2)
    assert unfitted.random_state == 1 and not hasattr(unfitted, "regressor_")


# ------------------------------------------------- fit_model: which models are checked
@pytest.fixture
def fits(monkeypatch):
    """fit_until_at_rest and the plain fit replaced by recorders of what they get."""
    calls = []
    monkeypatch.setattr(stages, "fit_until_at_rest",
                        lambda model, train, plant, grid, n_fits:
                        calls.append(("checked", plant, grid, n_fits)) or model)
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
@pytest.mark.parametrize(("kept", "verdict", "says"), [
    (3, "passed", "from the initial weights of random_state 0 to 3 and kept the first fit "
                  "that rests where the plant does (at most 4 fits"),
    (0, "passed", "Its first fit (random_state 0) passed, of at most 4."),
    (0, "failed", "None of its 4 fits (random_state 0 to 3) rests where the plant does"),
])
def test_the_report_says_which_fit_was_kept(kept, verdict, says):
    text = _fits_text(types.SimpleNamespace(random_state=kept), RunConfig(),
                      types.SimpleNamespace(verdict=verdict))
    assert says in text


def test_the_report_says_nothing_of_a_single_fit():
    config = RunConfig().replace(models={"control_fits": 1})
    assert _fits_text(types.SimpleNamespace(random_state=0), config,
                      types.SimpleNamespace(verdict="failed")) == ""

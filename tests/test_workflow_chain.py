"""One model from identification to control: the run's models as files, the validation on
noisy data, and the report's account of which model controls (issue 10, items 4, 5, 7).

The stages that fit the run's models are replaced by small fits on the quick run's
records (as tests/test_workflow.py replaces expensive calls), so the tests are fast; the
quick run itself is checked in tests/test_cli_control.py (slow).
"""

from __future__ import annotations

import functools
import json
import types
import warnings

import numpy as np
import pytest

from cstrctl import reports, workflow
from cstrctl.data import decimate_io
from cstrctl.narx import NARXModel
from cstrctl.workflow import RunConfig

#: Small stand-ins for the run's models, one of each kind: the paper's structure, a model
#: at a coarser sample time, and the control model's input block means at 0.2 s.
TINY = {"paper": {"n_output_lags": 2, "n_input_lags": 2},
        "best": {"n_output_lags": 2, "n_input_lags": 4, "sample_time_multiple": 5},
        "control": {"n_output_lags": 2, "n_input_lags": 2, "input_blocks": (4, 10),
                    "predict_increment": True}}


def _tiny_models(result, progress):
    """A stage that fits TINY on the training record instead of the run's recipes."""
    with warnings.catch_warnings():  # short fits on purpose
        warnings.simplefilter("ignore")
        for name, params in TINY.items():
            result.models[name] = NARXModel(**params, hidden_layer_size=3, init_max_iter=60,
                                            max_nfev=15, random_state=0).fit(result.train)
    result.best_train, result.best_validation = result.train, result.validation
    result.control_train, result.control_validation = result.train, result.validation


def _stages(monkeypatch, *names):
    monkeypatch.setattr(workflow, "_tiny_models", _tiny_models, raising=False)
    monkeypatch.setattr(workflow, "STAGES", names)


def _config(**changes):
    return RunConfig().quick().replace(scenarios={"names": ("steps",), "duration": 4.0},
                                       **changes)


# ------------------------------------------------------------ models are artefacts
def test_run_writes_every_model_and_the_summary_names_them(tmp_path, monkeypatch):
    _stages(monkeypatch, "stage_data", "_tiny_models")
    result = {}
    original = workflow.build_report

    def keep(res, *args):  # run() passes the summary the findings page is drawn from
        result["run"] = res
        return original(res, *args)

    monkeypatch.setattr("cstrctl.workflow.outputs.build_report", keep)
    summary = workflow.run(_config(), tmp_path, progress=False)
    models = result["run"].models
    assert summary["models"] == {name: f"models/{name}.npz" for name in TINY}
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["models"] == summary["models"]
    assert sorted(p.name for p in (tmp_path / "models").iterdir()) == \
        sorted(f"{name}.npz" for name in TINY)
    assert {str(tmp_path / path) for path in summary["models"].values()} <= \
        set(summary["files"])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".cstrctl-run-")]
    test = result["run"].test
    for name, path in summary["models"].items():
        loaded, model = NARXModel.load(tmp_path / path), models[name]
        # the same parameters (the file keeps input blocks as groups: ((4, 10),))
        assert {**loaded.get_params(), "input_blocks": loaded._blocks()} == \
            {**model.get_params(), "input_blocks": model._blocks()}
        assert (loaded.dt_, loaded.max_lag_) == (model.dt_, model.max_lag_)
        u, y = decimate_io(test.u, test.y, model.sample_time_multiple)
        m = model.max_lag_
        assert np.array_equal(loaded.predict_one_step(u, y), model.predict_one_step(u, y))
        assert np.array_equal(loaded.predict_k_step(u, y, 7), model.predict_k_step(u, y, 7))
        assert np.array_equal(loaded.simulate(u, y[:m]), model.simulate(u, y[:m]))
        H = model.n_input_history_
        for a, b in zip(loaded.predict_horizon(y[:m], u[:H], u[H:H + 7]),
                        model.predict_horizon(y[:m], u[:H], u[H:H + 7]), strict=True):
            assert np.array_equal(a, b)


def test_interrupted_run_leaves_no_models(tmp_path, monkeypatch):
    _stages(monkeypatch, "stage_data", "_tiny_models")

    def fail(self, folder, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(reports.Report, "write", fail)
    with pytest.raises(OSError, match="disk full"):
        workflow.run(_config(), tmp_path / "out", progress=False)
    assert list((tmp_path / "out").iterdir()) == []


def test_cli_run_names_the_models(tmp_path, monkeypatch, capsys):
    from cstrctl import cli

    _stages(monkeypatch, "stage_data", "_tiny_models")
    assert cli.main(["run", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2 figures and the models (models/paper.npz, models/best.npz, " \
           "models/control.npz)" in out


# ----------------------------------------------------------- the noisy test record
@pytest.mark.parametrize(("seed", "std"), [(1, 0.01), (4, 0.05)])
def test_noisy_test_record_is_the_test_record_with_noise_of_its_own(seed, std):
    config = _config(test_data={"seed": seed}, validation={"noise_std": std})
    test = workflow.make_record(config, "test_data")
    noisy = workflow.noisy_test_record(config, test)
    noise = np.ravel(noisy.y - test.y)
    assert np.array_equal(noisy.u, test.u) and noisy.dt == test.dt
    assert noisy.metadata["noise_std"] == std
    assert np.std(noise) == pytest.approx(std, rel=0.05)
    assert abs(np.mean(noise)) < 4 * std / np.sqrt(noise.size)
    assert abs(np.corrcoef(noise[1:], noise[:-1])[0, 1]) < 4 / np.sqrt(noise.size)
    again = workflow.noisy_test_record(config, test)
    assert np.array_equal(again.y, noisy.y)  # seeded
    # a stream of its own: not the test record's generator, nor a scenario's streams
    for rng in [np.random.default_rng(seed), *[np.random.default_rng(s) for s in
                                               np.random.SeedSequence(seed).spawn(2)]]:
        assert not np.allclose(rng.normal(0.0, std, noise.size), noise)
    other = workflow.noisy_test_record(_config(test_data={"seed": seed + 1},
                                               validation={"noise_std": std}), test)
    assert not np.allclose(other.y, noisy.y)


def test_no_noisy_record_when_its_noise_is_zero():
    config = _config(validation={"noise_std": 0.0})
    assert workflow.noisy_test_record(config, workflow.make_record(config, "test_data")) \
        is None
    assert not any("noisy" in key for key in config.seeds())
    assert "noisy test record: test_data.seed, stream 101" in _config().seeds()


@pytest.mark.parametrize(("value", "match"), [
    (-0.01, r"`validation.noise_std` must be a finite number >= 0; got -0.01"),
    (float("inf"), r"`validation.noise_std` must be a finite number >= 0"),
    ("0.01", r"`validation.noise_std` must be a number; got '0.01'"),
])
def test_bad_noise_std_names_the_key(value, match):
    with pytest.raises(workflow.ConfigError, match=match):
        RunConfig.from_dict({"validation": {"noise_std": value}})


@pytest.fixture(scope="module")
def validated():
    """Two runs of the data and validation stages (with the tiny models), with and without
    the noisy record: ``{noise_std: RunResult}``."""
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        _stages(mp, "stage_data", "_tiny_models", "stage_validation")
        for std in (0.01, 0.0):
            out[std] = workflow.execute(_config(validation={"noise_std": std}))
    return out


NOISY_KEYS = ("noise_std_noisy_test", "nrmse_one_step_noisy_test", "nrmse_k_step_noisy_test",
              "nrmse_free_run_noisy_test", "billings_noisy_test", "billings_noisy_test_passed")


def test_every_model_is_validated_on_the_noisy_record(validated):
    result = validated[0.01]
    summary = workflow.summary_dict(result)["identification"]
    assert set(result.identification_noisy) == set(TINY) == set(summary)
    for name, entry in summary.items():
        assert set(NOISY_KEYS) <= set(entry)
        assert entry["noise_std_noisy_test"] == 0.01
        tests = entry["billings_noisy_test"]
        assert list(tests) == list(entry["billings"])
        model = result.models[name]
        n_test = result.test.n_samples // model.sample_time_multiple - model.max_lag_
        for test in tests.values():
            assert test["verdict"] in ("passed", "failed", "insufficient data")
            assert test["n_samples"] == n_test
        # the noise is in the record the model read: the one-step error grows
        assert entry["nrmse_one_step_noisy_test"] > entry["nrmse_one_step_test"]
        noisy = result.identification_noisy[name].predictions["test_noisy"]["one_step"]
        clean = result.identification[name].predictions["test"]["one_step"]
        assert np.std(noisy.y - clean.y) == pytest.approx(0.01, rel=0.1)
    json.dumps(summary, allow_nan=False)
    text = result.summary()
    assert text.count("with noise 0.01") == len(TINY)
    assert "with noise" not in validated[0.0].summary()


def test_noise_free_numbers_do_not_change_with_the_noisy_record(validated):
    with_noise = workflow.summary_dict(validated[0.01])
    without = workflow.summary_dict(validated[0.0])
    for name, entry in with_noise["identification"].items():
        clean = {k: v for k, v in entry.items() if k not in NOISY_KEYS}
        assert clean == without["identification"][name]
        assert not set(NOISY_KEYS) & set(without["identification"][name])
    assert not validated[0.0].identification_noisy
    assert np.array_equal(validated[0.01].test.y, validated[0.0].test.y)
    for name in TINY:
        for kind in ("one_step", "k_step", "free_run"):
            a = validated[0.01].identification[name].predictions["test"][kind]
            b = validated[0.0].identification[name].predictions["test"][kind]
            assert np.array_equal(a.yhat, b.yhat)


# -------------------------------------------------- the report: which model controls
def _page(report, name):
    (page,) = [p for n, p, _ in report._pages if n == name]
    return page


def test_identification_table_gives_structure_errors_and_verdicts(validated):
    result = validated[0.01]
    page = _page(reports.run_report(result), "identification-statistics")
    _, header, rows = page.args
    assert header[:5] == ["model", "dt (s)", "structure", "weights", "record"]
    assert header[-3:] == ["correlation tests\nnoise-free", "correlation tests\nnoise sigma 0.01",
                           "steady states\nmax |e| (mol/l)"]
    assert len(rows) == 3 * len(TINY)
    for i, name in enumerate(TINY):
        model, val = result.models[name], result.identification[name]
        first, *others = rows[3 * i:3 * i + 3]
        assert first[:4] == [name, model.dt_, reports.structure_cell(model),
                             model.regressor_.n_params_]
        assert all(row[:4] == [""] * 4 for row in others)
        assert [row[4] for row in rows[3 * i:3 * i + 3]] == ["training", "validation", "test"]
        for row in rows[3 * i:3 * i + 3]:
            assert row[5:8] == [val.statistics(row[4], kind).nrmse
                                for kind in ("one_step", "k_step", "free_run")]
            n = val.correlation[row[4]].n_samples
            assert row[8].endswith(f" of 7; N {n}")
        assert others[-1][9].endswith(
            f"N {result.identification_noisy[name].correlation['test_noisy'].n_samples}")
        assert first[9] == others[0][9] == ""
        # the steady-state check on the model's first row only
        assert first[10] == reports.steady_state_cell(result.steady_states[name])
        assert first[10].startswith(("pass, ", "FAIL "))
        assert all(row[10] == "" for row in others)
    assert reports.structure_cell(result.models["control"]) == \
        "8-3-1, na=2 nb=2 nk=0 + 4 block means, one_step loss"


def _test(passed=True, **fields):
    return types.SimpleNamespace(passed=passed, n_outside=3, n_counted=25, threshold=4,
                                 **fields)


@pytest.mark.parametrize(("test", "verdict", "n"), [
    (_test(True), "passed", 500),
    (_test(False), "failed", 500),
    (_test(True, verdict="passed", n_samples=480), "passed", 480),
    (_test(False, verdict="insufficient data", n_samples=90), "insufficient data", 90),
])
def test_verdict_and_n_before_and_after_the_verdict_rule(test, verdict, n):
    """`verdict` and a test's own `n_samples` when the tests give them, else `passed` and
    the record's length."""
    tests = types.SimpleNamespace(n_samples=500)
    assert reports.correlation_verdict(test) == verdict
    assert reports.correlation_n_samples(test, tests) == n


def test_tests_cells_count_each_verdict():
    from cstrctl.reports._identification import _test_cell, _tests_cell

    class Tests(list):
        n_samples = 500

    tests = Tests([_test(True), _test(False), _test(False, verdict="insufficient data",
                                                    n_samples=90)])
    assert _tests_cell(tests) == "1 pass, 1 FAIL, 1 insufficient data of 3; N 90-500"
    assert _tests_cell(Tests([_test(True), _test(True)])) == "2 pass of 2; N 500"
    assert _test_cell(tests[0], 500) == "3/25 (<= 4) pass"
    assert _test_cell(tests[1], 500) == "3/25 (<= 4) FAIL"
    assert _test_cell(tests[2], 500) == "insufficient data, N 90"


def test_billings_table_has_the_noisy_rows_and_n(validated):
    result = validated[0.01]
    _, header, rows = _page(reports.run_report(result), "billings-tests").args
    assert header[:3] == ["model", "record", "N"] and len(header) == 3 + 7
    assert [row[1] for row in rows] == ["training", "test", "test, noise 0.01"] * len(TINY)
    no_noise = _page(reports.run_report(validated[0.0]), "billings-tests").args[2]
    assert [row[1] for row in no_noise] == ["training", "test"] * len(TINY)


def test_the_report_says_which_model_controls_and_what_the_verdicts_mean(validated):
    result = validated[0.01]
    report = reports.run_report(result)
    assert report.names.index("which-model-controls") == \
        report.names.index("billings-tests") + 1
    text = " ".join(_page(report, "which-model-controls").args[1])
    structure = reports.structure_text("control", result.models["control"])
    assert f"predicts with the control model, a {structure.split(': ', 1)[1]}" in text
    nrmse = result.identification["control"].statistics("test", "k_step").nrmse
    assert f"{nrmse:.4g} 7 steps (1.4 s) ahead" in text
    assert "Noise-free test record" in text and "sigma 0.01 mol/l" in text
    assert "whether it matters at the sensor's resolution" in text
    quiet = " ".join(_page(reports.run_report(validated[0.0]),
                           "which-model-controls").args[1])
    assert "Noise-free test record" in quiet and "Noisy test record" not in quiet


def test_closed_loop_pages_name_the_nnmpc_model(validated):
    result = validated[0.01]
    result = workflow.RunResult(config=result.config, models=result.models,
                                identification=result.identification)
    quiet = types.SimpleNamespace(stage=lambda text: None, advance=lambda n=1: None)
    workflow.stage_closed_loop(result, quiet)
    report = reports.run_report(result)
    line = reports.nnmpc_model_line(result.config, result.models)
    assert line == "NNMPC prediction model: " + \
        reports.structure_text("control", result.models["control"])
    assert "dt=0.2 s" in line
    for key in ("fig7-8", "controllers"):
        page = _page(report, f"closed-loop-steps-{key}")
        assert isinstance(page, functools.partial) and line in page.args[3]
    assert line in _page(report, "closed-loop-metrics").keywords["notes"]
    paper = result.config.replace(models={"nnmpc": "paper"})
    assert "paper: 4-3-1 NARX" in reports.nnmpc_model_line(paper, result.models)
    assert reports.nnmpc_model_line(result.config, {}) == ""


def _described(input_blocks=None, input_tanks=None, loss="one_step", horizon=7):
    return types.SimpleNamespace(dt_=0.2, input_blocks=input_blocks, input_filters=None,
                                 input_tanks=input_tanks, loss=loss, horizon=horizon)


@pytest.mark.parametrize(("name", "model", "says", "not_says"), [
    ("control", _described(input_tanks=((275.0, 0.1),)),
     ["sample time (0.2 s) and its tank filter of the input, the level's own mass balance",
      "input holds up to 100 s"], ["block means", "step prediction errors",
                                   "chosen in the configuration"]),
    ("control", _described(input_blocks=(20, 50), loss="k_step", horizon=25),
     ["sample time (0.2 s), its input memory (block means", "1..25-step prediction errors",
      "input holds up to 100 s"], ["chosen in the configuration", "tank"]),
    ("control", _described(),
     ["It runs at the controller's sample time (0.2 s). Its records"],
     ["block means", "step prediction errors"]),
    ("paper", _described(),
     ["It is chosen in the configuration ([models] nnmpc = 'paper')"], ["long-hold"]),
])
def test_why_says_what_the_model_is(name, model, says, not_says):
    from cstrctl.reports._identification import _why

    text = _why(name, model, RunConfig())
    assert all(s in text for s in says), text
    assert not any(s in text for s in not_says), text


@pytest.mark.parametrize(("params", "memory"), [
    ({"input_tanks": ((275.0, 0.1),), "tank_length": 400}, "1 tank filter"),
    ({"input_tanks": ((50.0, 0.1), (100.0, 0.0)), "tank_length": 400}, "2 tank filters"),
    ({"input_blocks": (3, 10)}, "3 block means"),
    ({"input_filters": (20.0,), "filter_length": 100}, "1 low-pass filter"),
    ({"input_blocks": (2, 5), "input_tanks": ((50.0, 0.1),), "tank_length": 400},
     "2 block means + 1 tank filter"),
])
def test_the_structure_names_each_input_memory(params, memory):
    from cstrctl.reports._identification import structure_cell

    model = NARXModel(n_output_lags=1, n_input_lags=1, hidden_layer_size=3, **params)
    n_memory = sum(int(p.split()[0]) for p in memory.split(" + "))
    assert structure_cell(model) == \
        f"{2 + n_memory}-3-1, na=1 nb=1 nk=0 + {memory}, one_step loss"

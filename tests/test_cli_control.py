"""Tests of the ``cstrctl control`` and ``cstrctl bench`` subcommands."""

import json
import types
import warnings

import numpy as np
import pytest

from cstrctl._constants import DEFAULT_METHOD, MODEL_PRESETS
from cstrctl.cli import build_parser, main
from cstrctl.narx import NARXModel
from cstrctl.scenarios import PRESETS
from cstrctl.simulation import ClosedLoopResult
from cstrctl.workflow import RunConfig


def test_control_prints_the_metrics(capsys, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    record, figure = tmp_path / "run.npz", tmp_path / "run.png"
    code = main(["control", "--scenario", "steps", "--controller", "pi", "--save",
                 str(record), "--plot", str(figure)])
    assert code == 0
    out = capsys.readouterr().out
    assert "scenario steps, controller PI (SIMC tau_c=2 s" in out
    assert "IAE 49.68" in out and "TV(u) 17.5" in out
    result = ClosedLoopResult.load(record)
    assert result.metrics().iae == pytest.approx(49.684, abs=1e-3)
    assert figure.stat().st_size > 0


def test_bench_writes_json(capsys, tmp_path):
    path = tmp_path / "bench.json"
    code = main(["bench", "--controllers", "pi", "open-loop", "--scenarios", "steps",
                 "--json", str(path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "ms median" in out and "PI (SIMC, tau_c=2 s)" in out and "open loop" in out
    data = json.loads(path.read_text())
    pi = data["metrics"]["steps"]["PI (SIMC, tau_c=2 s)"]
    assert pi["iae"] == pytest.approx(49.684, abs=1e-3)
    assert pi["solve_ms_median"] > 0 and len(pi["segments"]) == 6
    assert data["metrics"]["steps"]["open loop"]["tv_u"] == 0.0
    assert "versions" in data["metadata"]


@pytest.mark.parametrize("argv", [
    ["control", "--controller", "pid"],
    ["bench", "--controllers", "pid"],
])
def test_bad_choices_exit(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_scenario_is_a_cli_choice(name):
    args = build_parser().parse_args(["control", "--scenario", name])
    assert args.scenario == name


def test_control_runs_the_falling_branch(capsys):
    code = main(["control", "--scenario", "falling-branch", "--controller", "open-loop"])
    assert code == 0
    assert "scenario falling-branch" in capsys.readouterr().out


def test_control_help_lists_controllers(capsys):
    with pytest.raises(SystemExit):
        main(["control", "--help"])
    out = capsys.readouterr().out
    for name in ("nnmpc", "lmpc", "pi", "nmpc", "open-loop", "--model"):
        assert name in out


# ---------------------------------------------- the same controllers as `cstrctl run`
def _run_of_the_workflow(name, models=None):
    from cstrctl.plant import CSTR
    from cstrctl.simulation import run_closed_loop
    from cstrctl.workflow import RunConfig, make_controllers, make_scenarios

    config = RunConfig()
    plant = CSTR(config.plant)
    controller = make_controllers(config, plant, models or {})[name]()
    return run_closed_loop(plant, controller, make_scenarios(config, plant)["steps"])


def test_control_uses_the_runs_controller_and_method(tmp_path):
    record = tmp_path / "nmpc.npz"
    assert main(["control", "--controller", "nmpc", "--save", str(record)]) == 0
    result = ClosedLoopResult.load(record)
    expected = _run_of_the_workflow("nmpc")
    assert RunConfig().nmpc.method == DEFAULT_METHOD
    assert result.metrics().iae == expected.metrics().iae
    assert (result.u == expected.u).all()


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    from cstrctl.data import IdentificationConfig, generate_identification_data
    from cstrctl.narx import PAPER_PARAMS, NARXModel

    data = generate_identification_data(IdentificationConfig(n_samples=2000, seed=0))
    model = NARXModel(**{**PAPER_PARAMS, "max_nfev": 20, "init_max_iter": 50},
                      random_state=0)
    with warnings.catch_warnings():  # a short fit on purpose
        warnings.simplefilter("ignore")
        model.fit(data)
    path = tmp_path_factory.mktemp("model") / "small.npz"
    model.save(path)
    return model, path


def test_control_with_a_model_file_is_the_runs_nnmpc(small_model, tmp_path):
    _, path = small_model
    record = tmp_path / "nnmpc.npz"
    assert main(["control", "--model", str(path), "--save", str(record)]) == 0
    expected = _run_of_the_workflow("nnmpc", {"control": NARXModel.load(path)})
    result = ClosedLoopResult.load(record)
    assert (result.u == expected.u).all() and result.controller == expected.controller


def test_control_without_a_model_fits_the_runs_control_model(small_model, monkeypatch,
                                                               capsys):
    import cstrctl.cli._commands._setup as setup

    fitted = []

    def fit_model(config, name, train):
        fitted.append((name, config, train.segment_starts))
        return small_model[0]

    monkeypatch.setattr(setup, "make_record", lambda config, name: ("record", name))
    monkeypatch.setattr(setup, "model_records", lambda config, name, data: (
        types.SimpleNamespace(segment_starts=(name, data)), None))
    monkeypatch.setattr(setup, "fit_model", fit_model)
    assert main(["control", "--scenario", "steps", "--method", "trf", "--seed", "3"]) == 0
    # the run's configuration whole: its scenarios decide the region the fit is checked on
    (name, config, starts), = fitted
    assert name == "control" and config == RunConfig()
    assert starts == ("control", ("record", "data"))
    captured = capsys.readouterr()
    assert "fitting the run's control model" in captured.err
    assert main(["bench", "--scenarios", "steps", "--controllers", "nnmpc"]) == 0
    assert fitted[1][1] == RunConfig()
    assert "controller NNMPC" in captured.out


def test_fit_presets_are_the_runs_models(tmp_path, monkeypatch):
    from cstrctl.data import IdentificationConfig, generate_identification_data

    data = tmp_path / "d.npz"
    generate_identification_data(IdentificationConfig(n_samples=300)).save(data)
    received = []

    class Stop(Exception):
        pass

    def fit(self, train, y=None, *, dt=None):
        received.append(self.get_params())
        raise Stop

    monkeypatch.setattr(NARXModel, "fit", fit)
    for preset in MODEL_PRESETS:
        with pytest.raises(Stop):
            main(["fit", "--data", str(data), "--out", str(tmp_path / "m.npz"),
                  "--preset", preset])
        assert received[-1] == getattr(RunConfig().models, preset).model().get_params()
    with pytest.raises(Stop):
        main(["fit", "--data", str(data), "--out", str(tmp_path / "m.npz"), "--preset",
              "control", "--hidden", "5", "--seed", "3"])
    assert (received[-1]["hidden_layer_size"], received[-1]["random_state"]) == (5, 3)
    assert received[-1]["input_tanks"] == ((275.0, 0.1),)


@pytest.fixture
def scripted_check(monkeypatch):
    """The steady-state check of the fits replaced: ``verdicts`` in turn, the seeds of the
    models it was given recorded in ``seeds``."""
    from cstrctl.workflow import stages

    script = types.SimpleNamespace(verdicts=[], seeds=[])

    def check(model, plant, grid):
        script.seeds.append(model.random_state)
        return types.SimpleNamespace(verdict=script.verdicts[len(script.seeds) - 1],
                                     u=np.asarray(grid), problems=lambda: ["it is off"])

    monkeypatch.setattr(stages, "check_steady_states", check)
    return script


def _small_record(tmp_path):
    from cstrctl.data import IdentificationConfig, generate_identification_data

    data = tmp_path / "d.npz"
    generate_identification_data(IdentificationConfig(n_samples=300)).save(data)
    return data


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_fit_with_fits_keeps_the_first_that_rests_where_the_plant_does(tmp_path,
                                                                       scripted_check,
                                                                       capsys):
    data, out = _small_record(tmp_path), tmp_path / "m.npz"
    scripted_check.verdicts = ["failed", "failed", "passed"]
    assert main(["fit", "--data", str(data), "--out", str(out), "--preset", "paper",
                 "--hidden", "2", "--seed", "5", "--fits", "4"]) == 0
    assert scripted_check.seeds == [5, 6, 7] and NARXModel.load(out).random_state == 7
    printed = capsys.readouterr().out
    assert "fit 3 of at most 4 (random_state 7) rests where the plant does on w1 0.32-4.00" \
        in printed and "(3 fits and their checks)" in printed
    scripted_check.seeds.clear()
    scripted_check.verdicts = ["failed", "failed"]
    assert main(["fit", "--data", str(data), "--out", str(out), "--preset", "paper",
                 "--hidden", "2", "--fits", "2"]) == 0
    assert "none of 2 fits rests where the plant does on w1 0.32-4.00 l/s; kept the first " \
        "(random_state 0): it is off" in capsys.readouterr().out
    assert main(["fit", "--data", str(data), "--out", str(out), "--fits", "0"]) == 2
    assert "`--fits` must be an integer >= 1" in capsys.readouterr().err


@pytest.mark.parametrize(("preset", "options", "n_checks"), [
    ("control", [], 4),                   # the run's [models] control_fits
    ("paper", [], 0), ("best", [], 0),    # one fit, unchecked
    ("control", ["--fits", "1"], 0),
])
def test_fit_checks_as_the_run_does(tmp_path, scripted_check, monkeypatch, preset, options,
                                    n_checks):
    scripted_check.verdicts = ["failed"] * 4
    # the fit itself is not what this test is about
    monkeypatch.setattr(NARXModel, "fit", lambda self, train, y=None, *, dt=None: self)
    monkeypatch.setattr(NARXModel, "save", lambda self, path: None)
    with pytest.raises(AttributeError):  # the fake fit has no result to print
        main(["fit", "--data", str(_small_record(tmp_path)), "--out", str(tmp_path / "m"),
              "--preset", preset, *options])
    assert len(scripted_check.seeds) == n_checks


def test_fit_takes_the_runs_config_and_quick(tmp_path, monkeypatch):
    from cstrctl.cli._commands import fit as fit_command
    from cstrctl.workflow import RunConfig as Config

    seen = []

    class Stop(Exception):
        pass

    def grid(config, plant):
        seen.append((config, plant.params))
        raise Stop

    monkeypatch.setattr(fit_command.stages, "operating_inputs", grid)
    toml = tmp_path / "run.toml"
    toml.write_text("[plant]\nk1 = 1.1\n[models]\ncontrol_fits = 2\n")
    data = _small_record(tmp_path)
    for options, config in ((["--config", str(toml)], Config.from_dict(
            {"plant": {"k1": 1.1}, "models": {"control_fits": 2}})),
                            (["--quick"], Config().quick())):
        with pytest.raises(Stop):
            main(["fit", "--data", str(data), "--out", str(tmp_path / "m.npz"), "--preset",
                  "control", *options])
        assert seen[-1] == (config, config.plant)


def test_method_default_is_the_librarys(capsys):
    with pytest.raises(SystemExit):
        main(["control", "--help"])
    out = capsys.readouterr().out
    assert f"the run's: {DEFAULT_METHOD}" in out.replace("\n", " ").replace("  ", " ")


# ------------------------------- the CLI and the run agree (one quick run, conftest.py)
def _quick_summary(quick_run):
    out, _ = quick_run
    return out, json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_control_and_bench_with_the_runs_model_give_the_runs_iae(quick_run, tmp_path):
    out, summary = _quick_summary(quick_run)
    expected = summary["closed_loop"]["steps"]["nnmpc"]["iae"]
    model = out / summary["models"]["control"]
    record = tmp_path / "loop.npz"
    assert main(["control", "--quick", "--scenario", "steps", "--model", str(model),
                 "--save", str(record)]) == 0
    assert ClosedLoopResult.load(record).metrics().iae == pytest.approx(expected, rel=1e-3)
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--scenarios", "steps", "--controllers", "nnmpc",
                 "--model", str(model), "--json", str(path)]) == 0
    bench = json.loads(path.read_text())["metrics"]["steps"]
    assert bench[f"NNMPC ({DEFAULT_METHOD})"]["iae"] == pytest.approx(expected, rel=1e-3)


@pytest.mark.slow
def test_control_without_a_model_fits_the_runs_model_and_gives_its_iae(quick_run, tmp_path,
                                                                        capsys):
    _, summary = _quick_summary(quick_run)
    record = tmp_path / "loop.npz"
    assert main(["control", "--quick", "--scenario", "steps", "--save", str(record)]) == 0
    assert "fitting the run's control model" in capsys.readouterr().err
    assert ClosedLoopResult.load(record).metrics().iae == pytest.approx(
        summary["closed_loop"]["steps"]["nnmpc"]["iae"], rel=1e-3)


@pytest.mark.slow
def test_the_runs_model_files_reproduce_its_summary(quick_run):
    from cstrctl import CSTR
    from cstrctl.validation import check_steady_states, validate_model
    from cstrctl.workflow import make_record, noisy_test_record, stages

    out, summary = _quick_summary(quick_run)
    assert summary["models"] == {name: f"models/{name}.npz" for name in MODEL_PRESETS}
    config = RunConfig().quick()
    test = make_record(config, "test_data")
    records = {"test": test, "test_noisy": noisy_test_record(config, test)}
    for name, path in summary["models"].items():
        model = NARXModel.load(out / path)
        entry = summary["identification"][name]
        for record, suffix in (("test", "test"), ("test_noisy", "noisy_test")):
            val = validate_model(model, {record: records[record]},
                                 **config.validation.kwargs())
            for kind in ("one_step", "k_step", "free_run"):
                assert val.statistics(record, kind).nrmse == pytest.approx(
                    entry[f"nrmse_{kind}_{suffix}"], rel=1e-12, abs=0), (name, record, kind)
            key = "billings" if record == "test" else "billings_noisy_test"
            assert {t.name: t.n_outside for t in val.correlation[record]} == \
                {t: v["n_outside"] for t, v in entry[key].items()}
        # the steady-state check of the file's model, on the run's grid
        plant = CSTR(config.plant)
        check = check_steady_states(model, plant, stages.operating_inputs(config, plant))
        assert check.to_dict() == entry["steady_state"]
        assert entry["random_state"] == model.random_state


@pytest.mark.slow
def test_the_quick_runs_control_model_is_its_first_fit_that_rests_where_the_plant_does(
        quick_run):
    from threadpoolctl import threadpool_limits

    from cstrctl import CSTR
    from cstrctl.validation import check_steady_states
    from cstrctl.workflow import make_record, stages

    _, summary = _quick_summary(quick_run)
    entry = summary["identification"]["control"]
    config = RunConfig().quick()
    first, kept = config.models.control.params["random_state"], entry["random_state"]
    assert entry["steady_state"]["verdict"] == "passed"
    assert first <= kept < first + config.models.control_fits
    train, _ = stages.control_records(config, make_record(config, "data"))
    plant = CSTR(config.plant)
    grid = stages.operating_inputs(config, plant)
    for seed in range(first, kept):  # each earlier fit, as the run fits it, fails
        with threadpool_limits(limits=1):
            model = stages._fit(config.models.control.model().set_params(random_state=seed),
                                train)
        assert check_steady_states(model, plant, grid).verdict == "failed", seed


@pytest.mark.parametrize("command", ["control", "bench"])
def test_control_and_bench_take_the_runs_config_and_quick(command, tmp_path, capsys):
    toml = tmp_path / "run.toml"
    toml.write_text("[pi]\ntau_c = 3.0\n[scenarios]\nduration = 30.0\n")
    path = tmp_path / ("loop.npz" if command == "control" else "bench.json")
    argv = {"control": ["control", "--controller", "pi", "--save", str(path)],
            "bench": ["bench", "--controllers", "pi", "--json", str(path)]}[command]
    for extra, n_samples, label in ((["--config", str(toml)], 150, "tau_c=3 s"),
                                    (["--quick"], 200, "tau_c=2 s"),
                                    (["--config", str(toml), "--quick"], 200, "tau_c=3 s")):
        assert main(argv + extra) == 0, capsys.readouterr().err
        if command == "control":
            result = ClosedLoopResult.load(path)
            assert result.y.shape[0] == n_samples and label in result.controller
        else:
            (name, metrics), = json.loads(path.read_text())["metrics"]["steps"].items()
            assert label in name and metrics["segments"][-1]["stop"] == n_samples


@pytest.mark.parametrize("argv", [["control", "--scenario", "nope"],
                                  ["bench", "--scenarios", "steps", "nope"]])
def test_unknown_scenarios_stop_with_the_known_ones(argv, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "invalid choice 'nope'" in err and "'steps'" in err and "'mismatch k1 x1.1'" in err


_CUSTOM = """
[[scenarios.custom]]
name = "my steps"
setpoints = [21.0, 20.5, 21.2]
hold = [10.0, 10.0, 20.0]
noise_std = 0.01

[[scenarios.custom]]
name = "lost samples"
setpoints = [20.8]
hold = 30.0
bad_samples = [20, 21, 22]
"""


def test_control_and_bench_run_the_configs_own_scenarios(tmp_path, capsys):
    toml = tmp_path / "run.toml"
    toml.write_text(_CUSTOM)
    path = tmp_path / "loop.npz"
    assert main(["control", "--config", str(toml), "--scenario", "my steps", "--controller",
                 "pi", "--save", str(path)]) == 0, capsys.readouterr().err
    result = ClosedLoopResult.load(path)
    assert result.y.shape[0] == 200
    assert list(dict.fromkeys(result.r)) == [21.0, 20.5, 21.2]
    json_path = tmp_path / "bench.json"
    assert main(["bench", "--config", str(toml), "--scenarios", "lost samples", "steps",
                 "--controllers", "pi", "--json", str(json_path)]) == 0
    metrics = json.loads(json_path.read_text())["metrics"]
    assert list(metrics) == ["steps", "lost samples"]
    (entry,) = metrics["lost samples"].values()
    assert entry["n_bad_samples"] == 3


def test_control_with_a_bad_config_stops_with_its_key(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text("[mpc]\nN3 = 7\n")
    assert main(["control", "--config", str(toml)]) == 2
    assert "unknown configuration key `mpc.N3`" in capsys.readouterr().err

"""Scenarios written as tables: ``Scenario.from_dict`` and a run's ``[[scenarios.custom]]``.

Every key and value is checked before any work, with the key named in full; the start
at rest is a steady state of the simulated plant; the run's seed, sample time and
duration reach the tables as they reach the presets.
"""

import pathlib
import re

import numpy as np
import pytest

from cstrctl.plant import CSTR, CSTRParams
from cstrctl.scenarios import SCENARIO_KEYS, Scenario, mismatch_scenario, scenario
from cstrctl.workflow import ConfigError, RunConfig, load_config, stages

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: The README's example of a run's own scenarios (README, "Your own plant parameters").
README_TOML = next(block for block in re.findall(r"```toml\n(.*?)```",
                                                 (ROOT / "README.md").read_text(), re.S)
                   if "[[scenarios.custom]]" in block)


def _rest(plant, x0, u):
    return np.abs(plant.rhs(0.0, np.array(x0), u)).max()


@pytest.mark.parametrize("params", [CSTRParams(), CSTRParams(Cb1=26.0, k1=1.2, w2=0.12),
                                    CSTRParams(k2=1.1, u_min=0.2)])
@pytest.mark.parametrize("holds", [30.0, [10.0, 20.0, 5.0]])
def test_a_table_is_the_staircase_of_its_setpoints(params, holds):
    table = {"name": "mine", "setpoints": [21.0, 19.9, 20.5], "hold": holds}
    s = Scenario.from_dict(table, plant=CSTR(params), dt=0.5)
    each = np.broadcast_to(np.asarray(holds, dtype=float), (3,))
    assert s.n_samples == round(each.sum() / 0.5) and s.dt == 0.5
    expected = np.concatenate([np.full(round(h / 0.5), r)
                               for r, h in zip(table["setpoints"], each, strict=True)])
    assert np.array_equal(s.reference, expected)
    # at rest at the first setpoint, on the rising branch (the lower of the two inputs)
    plant = CSTR(params)
    assert s.x0[1] == pytest.approx(21.0, abs=1e-9) and _rest(plant, s.x0, s.u_prev) < 1e-9
    assert s.u_prev == min(plant.inputs_for_concentration(21.0))


@pytest.mark.parametrize("dt", [0.2, 0.3, 0.5])
@pytest.mark.parametrize("hold", [20.0, 7.1, 0.25, 0.1])
def test_tables_presets_and_mismatch_scenarios_build_one_staircase(dt, hold):
    setpoints = [21.0, 19.9, 20.5]
    n = max(round(hold / dt), 1)  # each hold at least one sample
    expected = np.concatenate([np.full(n, r) for r in setpoints])
    table = {"name": "mine", "setpoints": setpoints}
    built = [Scenario.from_dict({**table, "hold": hold}, dt=dt),
             Scenario.from_dict({**table, "hold": [hold] * 3}, dt=dt),
             mismatch_scenario({"k1": 1.1}, setpoints=setpoints, hold=hold, dt=dt)]
    for s in built:
        assert np.array_equal(s.reference, expected) and s.n_samples == expected.size
    # a preset's staircase (steps: six setpoints of 20 s) by the same rule
    steps = scenario("steps", dt=dt)
    each = max(round(20.0 / dt), 1)
    assert np.array_equal(steps.reference,
                          np.repeat(steps.reference[::each][:6], each)[:steps.n_samples])
    assert np.unique(steps.reference[:each]).size == 1


def test_the_start_rests_on_the_simulated_plant():
    s = Scenario.from_dict({"name": "m", "setpoints": [20.5], "plant_mismatch": {"k1": 1.2}})
    true = s.true_plant(CSTR())
    assert true.params.k1 == pytest.approx(1.2) and _rest(true, s.x0, s.u_prev) < 1e-9
    s = Scenario.from_dict({"name": "u", "setpoints": [20.5], "u_prev": 2.5})
    assert s.u_prev == 2.5 and s.x0 == tuple(CSTR().steady_states(2.5)[0].x)
    s = Scenario.from_dict({"name": "x", "setpoints": [23.0], "x0": [30.0, 22.0]})
    assert (s.x0, s.u_prev) == ((30.0, 22.0), 1.0)   # unreachable setpoints are allowed


def test_every_field_reaches_the_scenario():
    table = {"name": "all", "setpoints": [21.0, 20.0], "hold": 10.0, "x0": [20.0, 21.0],
             "u_prev": 0.7, "noise_std": 0.03, "seed": 5, "cb1_steps": [[5.0, 24.0]],
             "w2_steps": [[8.0, 0.12]], "plant_mismatch": {"Cb2": 1.1},
             "bad_samples": [3, 4], "bad_sample_rate": 0.01, "bad_value": "inf",
             "description": "every key"}
    assert set(table) == set(SCENARIO_KEYS)
    s = Scenario.from_dict(table, seed=9)
    assert (s.x0, s.u_prev, s.noise_std, s.seed) == ((20.0, 21.0), 0.7, 0.03, 5)
    assert s.cb1_steps == ((5.0, 24.0),) and s.w2_steps == ((8.0, 0.12),)
    assert s.mismatch == {"Cb2": 1.1} and s.bad_samples == (3, 4)
    assert (s.bad_sample_rate, s.bad_value, s.description) == (0.01, "inf", "every key")
    assert Scenario.from_dict({"name": "s", "setpoints": [21.0]}, seed=9).seed == 9


def test_readme_example_runs_as_written(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("[plant]\nCb1 = 26.0\n" + README_TOML)
    config = load_config(path)
    assert RunConfig.from_dict(config.to_dict()) == config
    plant = CSTR(config.plant)
    scs = stages.make_scenarios(config, plant)
    assert list(scs)[-2:] == ["ramp down", "feed drop, lost samples"]
    ramp, feed = scs["ramp down"], scs["feed drop, lost samples"]
    assert ramp.n_samples == 800 and ramp.noise_std == 0.01
    assert list(dict.fromkeys(ramp.reference)) == [21.5, 21.0, 20.5, 20.0]
    assert feed.cb1_steps == ((30.0, 25.0),) and feed.bad_samples == (100, 101, 102)
    assert feed.bad_sample_mask().sum() == 3 and feed.reachable(plant).all()
    # --quick cuts them to 40 s as every other scenario
    quick = stages.make_scenarios(config.quick(), plant)
    assert all(sc.n_samples == 200 for sc in quick.values())


def test_only_custom_scenarios():
    config = RunConfig.from_dict({"scenarios": {
        "names": [], "mismatch": [], "custom": [{"name": "one", "setpoints": [20.0]}]}})
    assert list(stages.make_scenarios(config, CSTR())) == ["one"]


def _custom(**table):
    return {"scenarios": {"custom": [{"name": "mine", "setpoints": [21.0], **table}]}}


@pytest.mark.parametrize("mapping, match", [
    (_custom(hold="long"), r"`scenarios.custom\[0\].hold` must be a real number"),
    (_custom(hold=[1.0, 2.0]), r"`scenarios.custom\[0\].hold` must be one number or one "
                               r"per setpoint \(1\); got 2"),
    (_custom(hold=-1.0), r"`scenarios.custom\[0\].hold` must be a finite number > 0"),
    (_custom(hold=1e9), r"`scenarios.custom\[0\].hold` must add up to at most"),
    (_custom(setpoints=[21.0, "x"]), r"`scenarios.custom\[0\].setpoints` must be a list of "
                                     r"numbers"),
    (_custom(setpoints=[]), r"`scenarios.custom\[0\].setpoints` must hold at least one"),
    (_custom(setpoints=[21.0, -2.0]), r"`scenarios.custom\[0\].setpoints\[1\]` must be a "
                                      r"finite number > 0"),
    (_custom(setpoints=[23.0]), r"`scenarios.custom\[0\].setpoints\[0\]` = 23 cannot be held "
                                r"at rest .* give `scenarios.custom\[0\].u_prev` or"),
    (_custom(colour="red"), r"unknown scenario key `scenarios.custom\[0\].colour`; known "
                            r"keys: name, setpoints, hold"),
    (_custom(x0=[1.0]), r"`scenarios.custom\[0\].x0` must have shape \(2,\)"),
    (_custom(x0=5), r"`scenarios.custom\[0\].x0` must be a list \[h, Cb\]"),
    (_custom(noise_std=-0.1), r"`scenarios.custom\[0\].noise_std` must be a finite number"),
    (_custom(seed=-1), r"`scenarios.custom\[0\].seed` must be an integer >= 0"),
    (_custom(cb1_steps=[[1.0]]), r"`scenarios.custom\[0\].cb1_steps` must be a sequence of "
                                 r"\(time, new value\) pairs"),
    (_custom(w2_steps=5), r"`scenarios.custom\[0\].w2_steps` must be a list of \[time, "
                          r"value\] pairs"),
    (_custom(plant_mismatch={"k3": 1.1}), r"`scenarios.custom\[0\].plant_mismatch` names "
                                          r"must be among"),
    (_custom(plant_mismatch={"k1": 2.0}), r"`scenarios.custom\[0\].plant_mismatch\['k1'\]` "
                                          r"must lie in the open interval"),
    (_custom(plant_mismatch=1.1), r"`scenarios.custom\[0\].plant_mismatch` must be a table"),
    (_custom(bad_samples=[0]), r"`scenarios.custom\[0\].bad_samples entry` must be an "
                               r"integer >= 1"),
    (_custom(bad_samples=[10_000]), r"`scenarios.custom\[0\].bad_samples` entries must be "
                                    r"< n_samples=100"),
    (_custom(bad_sample_rate=1.0), r"`scenarios.custom\[0\].bad_sample_rate` must lie in"),
    (_custom(bad_value="zero"), r"`scenarios.custom\[0\].bad_value` must be one of"),
    (_custom(description=3), r"`scenarios.custom\[0\].description` must be a string"),
    (_custom(name=""), r"`scenarios.custom\[0\].name` must be a non-empty string"),
    (_custom(name="steps"), r"`scenarios.custom\[0\].name` = 'steps' is already the name of "
                            r"a preset or mismatch scenario"),
    (_custom(name="mismatch k1 x1.1"), r"already the name of a preset or mismatch"),
    ({"scenarios": {"custom": [{"setpoints": [21.0]}]}},
     r"`scenarios.custom\[0\].name` is required"),
    ({"scenarios": {"custom": [{"name": "a"}]}}, r"`scenarios.custom\[0\].setpoints` is "
                                                 r"required"),
    ({"scenarios": {"custom": [{"name": "a", "setpoints": [21.0]},
                               {"name": "a", "setpoints": [20.0]}]}},
     r"`scenarios.custom\[1\].name` = 'a' is already the name of another one"),
    ({"scenarios": {"custom": ["steps"]}}, r"`scenarios.custom\[0\]` must be a table"),
    ({"scenarios": {"custom": {"name": "a"}}}, r"`scenarios.custom` must be a list"),
    ({"scenarios": {"names": [], "mismatch": []}}, r"all empty: the run needs at least one"),
    # checked on the run's plant: this plant's peak is below the setpoint
    ({"plant": {"Cb1": 22.0}, **_custom()}, r"`scenarios.custom\[0\].setpoints\[0\]` = 21 "
                                            r"cannot be held at rest"),
    # and with the run's duration
    ({"scenarios": {"duration": 10.0, "custom": [{"name": "b", "setpoints": [21.0],
                                                  "bad_samples": [60]}]}},
     r"`scenarios.custom\[0\].bad_samples` entries must be < n_samples=50"),
])
def test_bad_tables_stop_the_run_naming_the_key(mapping, match):
    with pytest.raises(ConfigError, match=match):
        RunConfig.from_dict(mapping)


def test_a_bad_table_in_a_file_names_the_file_and_the_key(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[[scenarios.custom]]\nname = "a"\nsetpoints = [21.0]\nhold = "x"\n')
    with pytest.raises(ConfigError, match=r"run.toml: `scenarios.custom\[0\].hold`"):
        load_config(path)


@pytest.mark.parametrize("table, error, match", [
    ([("name", "a")], TypeError, r"a scenario must be a table"),
    ({"name": 3, "setpoints": [21.0]}, TypeError, r"`name` must be a non-empty string"),
    ({"name": "a", "setpoints": 21.0}, TypeError, r"`setpoints` must be a list of numbers"),
    ({"name": "a", "setpoints": [True]}, TypeError, r"`setpoints` must be a list of numbers"),
])
def test_from_dict_errors(table, error, match):
    with pytest.raises(error, match=match):
        Scenario.from_dict(table)


@pytest.mark.parametrize("mismatch", [{"k1": 1.05}, {"Cb1": 1.05, "w2": 1.1}])
def test_selecting_a_custom_scenario_keeps_its_plant_mismatch(mismatch):
    from cstrctl.cli._commands._setup import select_scenarios

    config = RunConfig.from_dict({"scenarios": {"custom": [
        {"name": "ramp", "setpoints": [21.0, 20.0], "hold": 20, "plant_mismatch": mismatch},
        {"name": "other", "setpoints": [20.5]}]}})
    chosen = select_scenarios(config, ["steps", "ramp"], "--scenarios")
    assert chosen.scenarios.names == ("steps",)
    assert [dict(t)["name"] for t in chosen.scenarios.custom] == ["ramp"]
    built = chosen.scenarios.custom_scenarios(CSTR(), 0.2)["ramp"]
    assert dict(built.plant_mismatch) == mismatch
    with pytest.raises(ValueError, match=r"`--scenarios`: invalid choice 'nope'"):
        select_scenarios(config, ["nope"], "--scenarios")
